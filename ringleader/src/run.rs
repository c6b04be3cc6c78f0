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
    /// Where the hosts' agents run: `local` (emulated hosts, started here) or `remote` (agents
    /// standing by on other machines, `ringleader agent --name NAME --connect EP`).
    #[arg(long, value_enum, default_value_t = AgentsAt::Local)]
    agents: AgentsAt,
    /// With --agents remote: where the first host's agent listens for the other hosts'
    /// (repeatable) [default: tcp/0.0.0.0:7447].
    #[arg(long)]
    listen: Vec<String>,
    /// With --agents remote: the fleet key [default: $RINGLEADER_FLEET_KEY, else
    /// ~/.config/ringleader/fleet.key].
    #[arg(long)]
    fleet_key: Option<PathBuf>,
    /// With --agents remote: seconds to wait for every host's agent to stand by.
    #[arg(long, default_value_t = 60.0, value_parser = crate::agent::positive_seconds)]
    agents_timeout: f64,
    /// Hold the kernel's CPU latency request (PM QoS, /dev/cpu_dma_latency; root) at this many
    /// µs while the run lasts: no CPU of this machine idles in a state slower to wake from. 0:
    /// idle CPUs poll rather than halt (docs/hosts.md, "Speed").
    #[arg(long)]
    cpu_latency_us: Option<u32>,
}

#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum AgentsAt {
    Local,
    Remote,
}

pub fn exec(a: RunArgs) -> Result<(), RunError> {
    let remote = remote_hosts(&a)?;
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
        remote,
        cpu_latency_us: a.cpu_latency_us,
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

fn remote_hosts(a: &RunArgs) -> Result<Option<station::hosts::RemoteHosts>, RunError> {
    if a.agents == AgentsAt::Local {
        if !a.listen.is_empty() || a.fleet_key.is_some() {
            return Err(RunError::Usage(
                "--listen and --fleet-key go with --agents remote".into(),
            ));
        }
        return Ok(None);
    }
    let key = crate::agent::load_fleet_key(a.fleet_key.clone())?;
    let listen = if a.listen.is_empty() {
        vec!["tcp/0.0.0.0:7447".to_string()]
    } else {
        a.listen.clone()
    };
    for l in &listen {
        bridge::config::endpoint(l)?;
    }
    Ok(Some(station::hosts::RemoteHosts {
        listen,
        fleet_key: key,
        wait: std::time::Duration::from_secs_f64(a.agents_timeout),
    }))
}
