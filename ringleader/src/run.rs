//! `ringleader run`: one run of a scenario, to its end, and its report.

use crate::args::{parse_clock, parse_cpus, parse_layout, CpuList};
use common::process::RunError;
use common::scenario::{ClockMode, Overrides};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct RunArgs {
    /// Scenario file (TOML), e.g. scenarios/paper-simulation.toml.
    scenario: PathBuf,
    /// Run folder [default: runs/<name>-<UTC time>].
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override clock.mode.
    #[arg(long, value_parser = parse_clock)]
    clock: Option<ClockMode>,
    /// Override clock.speed (realtime: simulated seconds per wall second).
    #[arg(long, allow_negative_numbers = true)]
    speed: Option<f64>,
    /// Override duration (simulated seconds).
    #[arg(long, allow_negative_numbers = true)]
    duration: Option<f64>,
    /// No progress bar.
    #[arg(long)]
    quiet: bool,
    /// Write RUN_DIR/recording.mcap (every topic, for Foxglove); as `[record] mcap = true`.
    #[arg(long)]
    record: bool,
    /// Override placement.cpus: the CPUs the fleet runs on, as taskset writes them (0,1 or
    /// 0-3).
    #[arg(long, value_parser = parse_cpus)]
    cpus: Option<CpuList>,
    /// Override placement.layout: together, plant-apart, split or free.
    #[arg(long, value_parser = parse_layout)]
    placement: Option<common::placement::Layout>,
}

pub fn exec(a: RunArgs) -> Result<(), RunError> {
    let opts = station::RunOptions {
        scenario: a.scenario,
        out: a.out,
        overrides: Overrides {
            duration: a.duration,
            clock: a.clock,
            speed: a.speed,
            record: a.record,
            cpus: a.cpus.map(|c| c.0),
            layout: a.placement,
        },
        progress: !a.quiet,
    };
    let o = station::run(&opts)?;
    print!("{}", o.table);
    match &o.figures {
        Ok(_) => println!(
            "figures    {}",
            o.run_dir.join(figures::FIGURES_DIR).display()
        ),
        Err(e) => println!("figures    not drawn: {e}"),
    }
    println!("outputs in {}", o.run_dir.display());
    Ok(())
}
