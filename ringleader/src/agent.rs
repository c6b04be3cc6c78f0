//! `ringleader agent`: one host's agent, which bridges the services that cross hosts between the
//! host's iceoryx2 domain and Zenoh (docs/hosts.md). `ringleader run` starts one per host of a
//! scenario with `[[hosts]]`.

use common::process::RunError;
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args)]
pub struct AgentArgs {
    /// The run folder (fleet.resolved.toml, config/, the host keys).
    #[arg(long)]
    run: PathBuf,
    /// This host's name in the scenario's [[hosts]].
    #[arg(long)]
    host: String,
    /// A Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long)]
    listen: Vec<String>,
    /// The Zenoh endpoint of another host's agent, e.g. tcp/10.0.0.2:7447 (repeatable).
    #[arg(long)]
    connect: Vec<String>,
    /// Enter this network namespace (`ip netns`), and a mount namespace with a private /dev/shm
    /// and iceoryx2 root, before anything else (emulated hosts, made by `ringleader run`).
    #[arg(long)]
    netns: Option<String>,
    /// Seconds to wait for the agents of the other hosts.
    #[arg(long, default_value_t = 30.0, value_parser = positive_seconds)]
    timeout: f64,
}

fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("{s:?} is not a positive number of seconds")),
    }
}

pub fn exec(a: AgentArgs) -> Result<(), RunError> {
    agent::run(&agent::AgentOptions {
        run_dir: a.run,
        host: a.host,
        listen: a.listen,
        connect: a.connect,
        netns: a.netns,
        timeout: Duration::from_secs_f64(a.timeout),
    })
}
