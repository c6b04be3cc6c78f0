//! The frame every ringleader process shares: logging, the run context and exit codes.

use crate::ipc::{self, IpcError, Limits};
use crate::scenario::{FleetScenario, ScenarioError};
use std::path::{Path, PathBuf};

/// Exit codes of every ringleader binary (docs/cli.md, "Exit codes").
pub mod exit_code {
    pub const OK: i32 = 0;
    /// Anything not covered below.
    pub const FAILURE: i32 = 1;
    /// The scenario or the command line is invalid.
    pub const CONFIG_INVALID: i32 = 2;
    /// iceoryx2 could not be set up (services, ports, nodes).
    pub const IPC_SETUP_FAILED: i32 = 3;
    /// A process this one depends on went away.
    pub const PEER_LOST: i32 = 4;
    /// A child of the station failed.
    pub const CHILD_FAILED: i32 = 5;
}

#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error("{0}")]
    PeerLost(String),
    #[error("{0}")]
    ChildFailed(String),
    #[error("{what}")]
    Io {
        what: String,
        #[source]
        source: std::io::Error,
    },
    #[error(transparent)]
    Trajectory(#[from] crate::trajectory::TrajectoryError),
    /// A report or a file of the run that could not be written or read back as JSON.
    #[error("{what}")]
    Json {
        what: String,
        #[source]
        source: serde_json::Error,
    },
    /// A latency histogram that could not be made (its bounds are ringleader's own).
    #[error("{what}")]
    Histogram {
        what: &'static str,
        #[source]
        source: hdrhistogram::CreationError,
    },
    /// An argument that names what this run does not have: a follower, a fleet size, an empty
    /// run folder. The scenario's own checks are `Scenario`.
    #[error("{0}")]
    Usage(String),
    /// A robot's state stopped being finite: the plant stops rather than publish it.
    #[error(
        "robot {robot}'s state diverged at t = {t} s (not finite); stiff gains need plant.u_max and plant.v_max"
    )]
    Diverged { robot: usize, t: f64 },
    /// A fault by hand that the station refused.
    #[error("the station refused to {action} {target}")]
    Refused { action: String, target: String },
    /// A peer broke the protocol of a link (a datagram of the wrong size, a reply out of turn).
    #[error("{0}")]
    Protocol(String),
    /// A stage's own typed error (recording, figures, benchmark), with its exit code.
    #[error(transparent)]
    Stage(StageError),
    /// SIGINT or SIGTERM: the run was stopped on request, and cleaned up.
    #[error("interrupted {0}")]
    Interrupted(&'static str),
}

impl RunError {
    pub fn io(what: impl Into<String>) -> impl FnOnce(std::io::Error) -> RunError {
        let what = what.into();
        move |source| RunError::Io { what, source }
    }

    pub fn json(what: impl Into<String>) -> impl FnOnce(serde_json::Error) -> RunError {
        let what = what.into();
        move |source| RunError::Json { what, source }
    }

    pub fn exit_code(&self) -> i32 {
        match self {
            RunError::Scenario(_) => exit_code::CONFIG_INVALID,
            RunError::Ipc(_) => exit_code::IPC_SETUP_FAILED,
            RunError::PeerLost(_) => exit_code::PEER_LOST,
            RunError::ChildFailed(_) => exit_code::CHILD_FAILED,
            RunError::Stage(e) => e.exit_code,
            RunError::Io { .. }
            | RunError::Trajectory(_)
            | RunError::Json { .. }
            | RunError::Histogram { .. }
            | RunError::Usage(_)
            | RunError::Diverged { .. }
            | RunError::Refused { .. }
            | RunError::Protocol(_)
            | RunError::Interrupted(_) => exit_code::FAILURE,
        }
    }
}

/// The typed error of a crate above `common` (say `record::RecordError`), carried through a
/// `RunError` with its exit code and its chain of sources intact.
#[derive(Debug)]
pub struct StageError {
    exit_code: i32,
    error: Box<dyn std::error::Error + Send + Sync>,
}

impl StageError {
    pub fn new<E: Failure + Send + Sync + 'static>(error: E) -> Self {
        StageError {
            exit_code: error.exit_code(),
            error: Box::new(error),
        }
    }

    /// The stage's error itself, for a caller that handles one kind.
    pub fn downcast_ref<E: std::error::Error + 'static>(&self) -> Option<&E> {
        self.error.downcast_ref()
    }
}

impl std::fmt::Display for StageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.error.fmt(f)
    }
}

impl std::error::Error for StageError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.error.source()
    }
}

/// An error that ends a program: the exit code it maps to (docs/cli.md, "Exit codes").
pub trait Failure: std::error::Error {
    fn exit_code(&self) -> i32;
}

impl Failure for RunError {
    fn exit_code(&self) -> i32 {
        RunError::exit_code(self)
    }
}

/// The error and every cause under it, joined by ": ", as `{:#}` prints it for anyhow.
pub fn chain(err: &dyn std::error::Error) -> String {
    let mut msg = err.to_string();
    let mut src = err.source();
    while let Some(s) = src {
        msg.push_str(&format!(": {s}"));
        src = s.source();
    }
    msg
}

/// Prints the whole error chain.
pub fn report(program: &str, err: &dyn std::error::Error) {
    eprintln!("{program}: error: {}", chain(err));
}

/// Logs to stderr, filtered by RUST_LOG (default `info`). iceoryx2 logs through `tracing` too,
/// at the level of IOX2_LOG_LEVEL (default warn). Also installs the SIGTERM/SIGINT handler.
/// Without `RUST_LOG`: our info, and only Zenoh's warnings (its info lines, a session's id and
/// its closing, would fill every log of a run over hosts).
const DEFAULT_LOG: &str = "info,zenoh=warn,zenoh_transport=warn,zenoh_link_tcp=warn,\
    zenoh_link_commons=warn,zenoh_runtime=warn,zenoh_config=warn,zenoh_protocol=warn";

pub fn init_tracing() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new(DEFAULT_LOG));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Warn);
    ipc::install_termination_handler();
}

/// Raises this process's soft limit of open files to its hard limit. iceoryx2 holds a file
/// descriptor per listener, shared-memory segment and connection: at 100 followers the tracker
/// holds about 1 600 and the plant 1 100, above the usual soft limit of 1 024. Children inherit it.
pub fn raise_fd_limit() -> u64 {
    // SAFETY: getrlimit/setrlimit read and write the struct we own.
    unsafe {
        let mut l = libc::rlimit {
            rlim_cur: 0,
            rlim_max: 0,
        };
        if libc::getrlimit(libc::RLIMIT_NOFILE, &mut l) != 0 {
            return u64::MAX;
        }
        if l.rlim_cur < l.rlim_max {
            let want = libc::rlimit {
                rlim_cur: l.rlim_max,
                rlim_max: l.rlim_max,
            };
            if libc::setrlimit(libc::RLIMIT_NOFILE, &want) == 0 {
                return want.rlim_cur;
            }
        }
        l.rlim_cur
    }
}

/// About how many file descriptors the busiest process of a fleet of `robots` holds (the
/// tracker: 1 568 measured at 101 robots).
pub fn fds_needed(robots: usize) -> u64 {
    16 * robots as u64 + 64
}

/// The SCHED_FIFO priority of the realtime plant.
pub const FIFO_PRIORITY: i32 = 10;

/// Tightens a realtime loop's wake-ups: no timer slack (50 µs by default), and SCHED_FIFO
/// priority [`FIFO_PRIORITY`] when the system allows it, so that the fleet's other processes
/// never delay a tick. The caller sleeps between ticks, so it cannot starve them. True when
/// FIFO was granted.
pub fn realtime_priority() -> bool {
    realtime_priority_at(FIFO_PRIORITY)
}

/// As [`realtime_priority`], at `priority`.
pub fn realtime_priority_at(priority: i32) -> bool {
    // SAFETY: plain syscalls on this process with valid arguments.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1, 0, 0, 0);
        let param = libc::sched_param {
            sched_priority: priority,
        };
        let fifo = libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) == 0;
        if fifo {
            tracing::info!("SCHED_FIFO priority {priority}");
        } else {
            tracing::info!("SCHED_FIFO not permitted; normal priority");
        }
        fifo
    }
}

/// File names inside a run folder.
pub mod files {
    /// The whole scenario, curve included: the station's, and `ringleader plot`'s.
    pub const RESOLVED_SCENARIO: &str = "scenario.resolved.toml";
    /// The scenario without the curve: what every process of the fleet reads (Assumption 1).
    pub const FLEET_SCENARIO: &str = "fleet.resolved.toml";
    pub const TRAJECTORY: &str = "trajectory.csv";
    pub const PLANT_REPORT: &str = "plant-report.json";
    pub const SUMMARY: &str = "summary.json";
    /// The station's and every child's pid (`crate::report::Pids`).
    pub const PIDS: &str = "pids.json";
    pub const LOGS: &str = "logs";
    /// Each host agent's `BridgeReport`, `bridge/<host>.json`.
    pub const BRIDGE_DIR: &str = "bridge";
}

/// What a child process of a run needs: the resolved scenario without the curve, and the run's
/// iceoryx2 config.
pub struct RunContext {
    pub run_dir: PathBuf,
    pub scenario: FleetScenario,
    /// The index in `[[hosts]]` of the host this process runs on (0: the station's).
    pub host: usize,
    pub config: iceoryx2::config::Config,
    pub limits: Limits,
    /// How this run's processes wake each other.
    pub wake: crate::wake::WakeCtx,
}

/// The processes that a ring from host `host` reaches through its agent: those of the other
/// hosts, and the station unless it runs here.
pub fn away<C>(s: &crate::scenario::Scenario<C>, host: usize) -> Vec<String> {
    let mut out: Vec<String> = s
        .hosts
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != host)
        .flat_map(|(_, h)| h.processes.iter().map(|p| p.to_string()))
        .collect();
    if host != 0 {
        out.push(crate::wake::STATION.to_string());
    }
    out
}

impl RunContext {
    /// The run as the first host (the station's) sees it.
    pub fn open(run_dir: &Path) -> Result<Self, RunError> {
        Self::open_on(run_dir, 0)
    }

    /// The run as process `me` sees it: the iceoryx2 domain of the host that runs it.
    pub fn open_as(run_dir: &Path, me: crate::id::ProcessId) -> Result<Self, RunError> {
        let scenario = FleetScenario::load_fleet(&run_dir.join(files::FLEET_SCENARIO))?;
        Self::with_scenario(run_dir, scenario.host_index_of(me).unwrap_or(0), scenario)
    }

    /// The run as host `host` of `[[hosts]]` sees it.
    pub fn open_on(run_dir: &Path, host: usize) -> Result<Self, RunError> {
        let scenario = FleetScenario::load_fleet(&run_dir.join(files::FLEET_SCENARIO))?;
        Self::with_scenario(run_dir, host, scenario)
    }

    /// The hops a robot of this host reads from another host: its pose off the tracker's host,
    /// the leader's broadcast off the leader's (`latency::across`).
    pub fn bridged_hops(&self) -> Vec<&'static str> {
        use crate::id::ProcessId;
        let away = |p| self.scenario.host_index_of(p).unwrap_or(0) != self.host;
        [
            (ProcessId::Tracker, "tracker_to_robot"),
            (ProcessId::Leader, "leader_to_follower"),
        ]
        .into_iter()
        .filter(|&(p, _)| away(p))
        .map(|(_, hop)| hop)
        .collect()
    }

    fn with_scenario(
        run_dir: &Path,
        host: usize,
        scenario: FleetScenario,
    ) -> Result<Self, RunError> {
        let _ = raise_fd_limit();
        let name = scenario.hosts.get(host).map_or("", |h| h.name.as_str());
        let config = ipc::load_config_at(&ipc::host_config_file(run_dir, host, name))?;
        let limits = Limits::new(scenario.robot_count());
        ipc::set_wait_strategy(scenario.wait);
        let wake = crate::wake::WakeCtx::new(&config, limits, scenario.wait)
            .with_away(away(&scenario, host));
        Ok(Self {
            run_dir: run_dir.to_path_buf(),
            scenario,
            host,
            config,
            limits,
            wake,
        })
    }
}
