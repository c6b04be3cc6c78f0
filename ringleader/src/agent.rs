//! `ringleader agent`: one host's agent, which bridges the services that cross hosts between the
//! host's iceoryx2 domain and Zenoh (docs/hosts.md). `ringleader run` starts one per host of a
//! scenario with `[[hosts]]`; on a real host, `ringleader agent --name NAME --connect EP`
//! stands by for a station's runs (`run --agents remote`).

use common::process::RunError;
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("mode").required(true).args(["run", "name"])))]
pub struct AgentArgs {
    /// The run folder (fleet.resolved.toml, config/, the host keys): an emulated host's agent,
    /// started by `ringleader run`.
    #[arg(long, requires = "host")]
    run: Option<PathBuf>,
    /// This host's name in the scenario's [[hosts]] (with --run).
    #[arg(long, requires = "run")]
    host: Option<String>,
    /// Stand by on a real host as host NAME of the scenarios a station runs with
    /// `--agents remote`, one run after the other, until SIGTERM or Ctrl-C.
    #[arg(long, conflicts_with_all = ["run", "listen", "netns"], requires = "connect")]
    name: Option<String>,
    /// The fleet key every machine of the fleet shares (`ringleader keygen`), with --name
    /// [default: $RINGLEADER_FLEET_KEY, else ~/.config/ringleader/fleet.key].
    #[arg(long, requires = "name")]
    fleet_key: Option<PathBuf>,
    /// Where a standing-by agent keeps a run's folder while it runs (removed after).
    #[arg(long, requires = "name")]
    work: Option<PathBuf>,
    /// A Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long)]
    listen: Vec<String>,
    /// The Zenoh endpoint of another host's agent, e.g. tcp/10.0.0.2:7447 (repeatable); with
    /// --name, the station's (`run --agents remote --listen`).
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

pub fn positive_seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("{s:?} is not a positive number of seconds")),
    }
}

pub fn exec(a: AgentArgs) -> Result<(), RunError> {
    if let Some(name) = a.name {
        let key = load_fleet_key(a.fleet_key)?;
        let work = a
            .work
            .unwrap_or_else(|| std::env::temp_dir().join(format!("ringleader-agent-{name}")));
        return agent::standby::standby(&agent::standby::StandbyOptions {
            name,
            connect: a.connect,
            fleet_key: bridge::join::FleetKey::from_bytes(key),
            work,
        });
    }
    let (Some(run_dir), Some(host)) = (a.run, a.host) else {
        return Err(RunError::Usage("give --run and --host, or --name".into()));
    };
    agent::run(&agent::AgentOptions {
        run_dir,
        host,
        listen: a.listen,
        connect: a.connect,
        netns: a.netns,
        timeout: Duration::from_secs_f64(a.timeout),
    })
}

/// The fleet key at `path`, or at the default path; a missing one says how to make it.
pub fn load_fleet_key(path: Option<PathBuf>) -> Result<[u8; 32], RunError> {
    let path = path.unwrap_or_else(bridge::join::default_fleet_key_path);
    common::run_folder::read_key_file(&path, "a fleet key").map_err(|e| with_keygen_hint(e, &path))
}

fn with_keygen_hint(e: RunError, path: &std::path::Path) -> RunError {
    match e {
        RunError::Io { what, source } if source.kind() == std::io::ErrorKind::NotFound => {
            RunError::Usage(format!(
                "{what}: not found; make one with `ringleader keygen --out {}` and copy it to every machine of the fleet",
                path.display()
            ))
        }
        e => e,
    }
}

#[derive(clap::Args)]
pub struct KeygenArgs {
    /// Where to write it [default: $RINGLEADER_FLEET_KEY, else ~/.config/ringleader/fleet.key].
    #[arg(long)]
    out: Option<PathBuf>,
}

/// Writes a new fleet key (never over an existing one).
pub fn keygen(a: KeygenArgs) -> Result<(), RunError> {
    let path = a.out.unwrap_or_else(bridge::join::default_fleet_key_path);
    if path.exists() {
        return Err(RunError::Usage(format!(
            "{} exists already; remove it first to replace the fleet's key",
            path.display()
        )));
    }
    common::run_folder::write_key_file(&path, &rand::random())?;
    println!(
        "fleet key written to {} (mode 0600): copy it to the same place on every machine of the fleet",
        path.display()
    );
    Ok(())
}
