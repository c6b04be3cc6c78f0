//! Bare Zenoh 1 → N latency on this machine, the baseline of a bridged hop:
//!
//! ```sh
//! cargo run --release -p bridge --example zenoh_latency -- [RATE_HZ] [SECONDS] [N…]
//! ```
//!
//! Defaults: 1000 Hz for 2 s, N = 1 and 4, over `tcp/127.0.0.1:<free port>`. Zenoh runs on one
//! thread, as in every ringleader process (`bridge::runtime`), unless `ZENOH_RUNTIME` is set:
//! `ZENOH_RUNTIME='(rx: (worker_threads: 2))'` gives Zenoh's own default pools.

use bridge::latency::one_to_n;
use std::time::Duration;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    bridge::runtime::fold_into_one_thread();
    let args: Vec<String> = std::env::args().skip(1).collect();
    let rate: u32 = args.first().map_or(Ok(1000), |a| a.parse())?;
    let seconds: f64 = args.get(1).map_or(Ok(2.0), |a| a.parse())?;
    let sizes: Vec<usize> = if args.len() > 2 {
        args[2..]
            .iter()
            .map(|a| a.parse())
            .collect::<Result<_, _>>()?
    } else {
        vec![1, 4]
    };
    println!("bare zenoh 1 -> N, {rate} Hz for {seconds} s, one-way, same machine");
    for n in sizes {
        let ep = bridge::free_tcp_endpoint()?;
        let m = one_to_n(&ep, n, rate, Duration::from_secs_f64(seconds))?;
        let us = |q: f64| m.histogram.value_at_quantile(q) as f64 / 1000.0;
        println!(
            "N = {n:>3}: {} samples, {} lost, p50 {:.1} µs, p90 {:.1} µs, p99 {:.1} µs, max {:.1} µs",
            m.histogram.len(),
            m.lost(),
            us(0.5),
            us(0.9),
            us(0.99),
            m.histogram.max() as f64 / 1000.0
        );
    }
    Ok(())
}
