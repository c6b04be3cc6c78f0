//! `ringleader bench` (and the hidden `bench-peer`, a process of its baselines).

use crate::args::{parse_cpus, parse_layout, parse_wait, CpuList};
use common::ipc::WaitStrategy;
use common::process::{exit_code, RunError};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Followers in the fleet (and the fan-out of the baselines).
    #[arg(long, default_value_t = 8)]
    followers: usize,
    /// Seconds of the realtime fleet run.
    #[arg(long, default_value_t = 10.0, allow_negative_numbers = true)]
    duration: f64,
    /// Seconds of each baseline (3 transports × 2 fan-outs) [default: --duration].
    #[arg(long, allow_negative_numbers = true)]
    baseline_duration: Option<f64>,
    #[arg(long, default_value_t = 1000)]
    plant_hz: u32,
    #[arg(long, default_value_t = 50)]
    camera_hz: u32,
    /// How every process waits: doorbell (a futex per process), or the WaitSet path:
    /// event (sleep on the WaitSet), hybrid (spin, then sleep), poll (spin; a core per
    /// process).
    #[arg(long, default_value = "doorbell", value_parser = parse_wait)]
    wait: WaitStrategy,
    /// Spin budget before sleeping, in µs [default: 50 for hybrid, 0 for doorbell].
    #[arg(long)]
    spin_us: Option<u32>,
    /// Where the fleet and every baseline run: together, plant-apart, split or free.
    #[arg(long, default_value = "together", value_parser = parse_layout)]
    placement: common::placement::Layout,
    /// The CPUs they run on [default: chosen as for `run`].
    #[arg(long, value_parser = parse_cpus)]
    cpus: Option<CpuList>,
    /// Output folder [default: runs/bench-<UTC time>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Run the whole benchmark for each fleet size of --sizes.
    #[arg(long)]
    sweep: bool,
    /// Fleet sizes of --sweep.
    #[arg(long, value_delimiter = ',', default_value = "1,8,32,100")]
    sizes: Vec<usize>,
    /// Run the fleet over this many emulated hosts (the first with the plant, the tracker and
    /// the leader, the followers dealt out over the others), and add a bare Zenoh 1 → N−1
    /// baseline.
    #[arg(long, default_value_t = 1)]
    hosts: usize,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Hold the kernel's CPU latency request (/dev/cpu_dma_latency, root) at this many µs for
    /// the whole bench, as `run --cpu-latency-us` does.
    #[arg(long)]
    cpu_latency_us: Option<u32>,
}

#[derive(clap::Args)]
pub struct PeerArgs {
    #[arg(long)]
    spec: String,
}

pub fn exec(a: BenchArgs) -> Result<(), RunError> {
    let wait = match (a.wait, a.spin_us) {
        (WaitStrategy::Hybrid { .. }, None) => WaitStrategy::Hybrid {
            spin_us: WaitStrategy::DEFAULT_SPIN_US,
        },
        (w, Some(us)) => w.with_spin(us).unwrap_or(w),
        (w, None) => w,
    };
    let opts = bench::BenchOptions {
        followers: a.followers,
        duration: a.duration,
        baseline_duration: a.baseline_duration.unwrap_or(a.duration),
        plant_hz: a.plant_hz,
        camera_hz: a.camera_hz,
        wait,
        layout: a.placement,
        cpus: a.cpus.map(|c| c.0),
        out: a.out.unwrap_or_else(|| station::default_run_dir("bench")),
        progress: !a.quiet,
        hosts: a.hosts,
        cpu_latency_us: a.cpu_latency_us,
    };
    let table = if a.sweep {
        bench::sweep::table(&bench::sweep::sweep(&opts, &a.sizes)?)
    } else {
        bench::table(&bench::bench(&opts)?)
    };
    print!("{table}");
    println!("outputs in {}", opts.out.display());
    Ok(())
}

/// A baseline process; a spec that does not parse is a usage error of whoever started it.
pub fn exec_peer(a: PeerArgs) -> Result<i32, RunError> {
    match serde_json::from_str(&a.spec) {
        Ok(spec) => bench::peer::run(&spec).map(|()| exit_code::OK),
        Err(e) => {
            eprintln!("ringleader bench-peer: bad --spec: {e}");
            Ok(exit_code::CONFIG_INVALID)
        }
    }
}
