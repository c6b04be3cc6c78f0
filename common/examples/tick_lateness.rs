//! How late a bare 1 kHz absolute-deadline timer loop wakes on this machine, with nothing else
//! of ringleader running: the floor under the plant's deadline misses.
//!
//! `cargo run --release -p common --example tick_lateness -- [SECONDS] [--fifo]`

use common::messages::{monotonic_ns, sleep_until_ns};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let fifo = args.iter().any(|a| a == "--fifo");
    let seconds: u64 = match args.iter().find(|a| !a.starts_with("--")) {
        None => 30,
        Some(s) => match s.parse() {
            Ok(v) if v > 0 => v,
            _ => {
                eprintln!("tick_lateness: SECONDS must be a positive whole number, got {s}");
                std::process::exit(2);
            }
        },
    };
    // SAFETY: plain syscalls on this process with valid arguments.
    let fifo_ok = unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1, 0, 0, 0);
        let p = libc::sched_param { sched_priority: 10 };
        fifo && libc::sched_setscheduler(0, libc::SCHED_FIFO, &p) == 0
    };
    let ticks = seconds * 1000;
    let t0 = monotonic_ns();
    let mut h = common::latency::new_histogram().unwrap_or_else(|_| std::process::exit(1));
    let mut late_1ms = 0;
    for k in 1..=ticks {
        let deadline = t0 + k * 1_000_000;
        sleep_until_ns(deadline);
        let late = monotonic_ns().saturating_sub(deadline);
        if late > 1_000_000 {
            late_1ms += 1;
        }
        h.saturating_record(late.max(1));
    }
    let us = |q: f64| h.value_at_quantile(q) as f64 / 1000.0;
    println!(
        "{ticks} ticks at 1 kHz{}: {late_1ms} more than 1 ms late; lateness p50 {:.0} µs, p99 {:.0} µs, p99.9 {:.0} µs, max {:.0} µs",
        if fifo_ok { ", SCHED_FIFO" } else { "" },
        us(0.5),
        us(0.99),
        us(0.999),
        h.max() as f64 / 1000.0
    );
}
