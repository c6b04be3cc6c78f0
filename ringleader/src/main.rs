//! The `ringleader` command: one module per subcommand, each a call into the crate that does
//! the job (`station`, `bench`, `record`, `figures`).

mod agent;
mod args;
mod bench;
mod hand;
mod plot;
mod replay;
mod run;

use clap::{Parser, Subcommand};
use common::process::{exit_code, Failure};
use common::scenario::FaultAction;

/// ringleader: a team of robots as a real multi-process system (Lin, Sanchez-Porras & Liu 2015).
#[derive(Parser)]
#[command(version, about)]
struct Cli {
    #[command(subcommand)]
    command: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Launch the fleet of a scenario, run it to its end and report.
    Run(run::RunArgs),
    /// Republish a recording's plant/state, poses and leader broadcast on iceoryx2, paced by
    /// its simulated time, for viewers and clients (it waits for a first plant/state subscriber).
    Replay(replay::ReplayArgs),
    /// Measure a realtime fleet hop by hop, beside bare iceoryx2, Unix sockets and UDP.
    Bench(bench::BenchArgs),
    /// A process of the benchmark's transport baselines (started by `bench`).
    #[command(hide = true)]
    BenchPeer(bench::PeerArgs),
    /// SIGKILL a process of a running fleet (leader, follower-<i>, tracker), or a host
    /// (host:NAME): its agent and everything it runs.
    Kill(hand::TargetArgs),
    /// SIGSTOP (freeze) a process of a running fleet.
    Stop(hand::TargetArgs),
    /// SIGCONT a frozen process of a running fleet.
    Continue(hand::TargetArgs),
    /// Start a process of a running fleet again (killing it first if it still runs).
    Restart(hand::TargetArgs),
    /// Cut a host's link to the others (host:NAME) until `heal`.
    Partition(hand::TargetArgs),
    /// Restore a partitioned host's link (host:NAME).
    Heal(hand::TargetArgs),
    /// List the fleet's processes, their pids and their health.
    Status(hand::RunDirArgs),
    /// Draw the paper's figures of a finished run again, into RUN_DIR/figures/ (PNG and SVG).
    Plot(plot::PlotArgs),
    /// A host's agent: bridges the services that cross hosts over Zenoh (started by `run` for
    /// a scenario with [[hosts]]; on a real host, `--name NAME --connect EP` stands by).
    Agent(agent::AgentArgs),
    /// Write a new fleet key: the secret every machine of a fleet over real hosts shares.
    Keygen(agent::KeygenArgs),
    /// Stop what a run left behind (e.g. after the station was SIGKILLed) and remove its
    /// iceoryx2 files.
    Clean(hand::RunDirArgs),
}

/// The exit code of a subcommand's outcome; an error is reported with its whole chain first.
fn exit<E: Failure>(outcome: Result<i32, E>) -> i32 {
    outcome.unwrap_or_else(|e| {
        common::process::report("ringleader", &e);
        e.exit_code()
    })
}

fn ok<E>(r: Result<(), E>) -> Result<i32, E> {
    r.map(|()| exit_code::OK)
}

fn main() {
    // Before any thread starts: Zenoh reads it once, and the environment is not guarded. Every
    // subcommand that opens Zenoh (agents, the station, the bench's bare baseline) runs it alike.
    bridge::runtime::fold_into_one_thread();
    let cli = Cli::parse();
    common::process::init_tracing();
    let code = match cli.command {
        Cmd::Run(a) => exit(ok(run::exec(a))),
        Cmd::Replay(a) => exit(replay::exec(a)),
        Cmd::Bench(a) => exit(ok(bench::exec(a))),
        Cmd::BenchPeer(a) => exit(bench::exec_peer(a)),
        Cmd::Kill(a) => exit(ok(hand::exec(a, FaultAction::Kill))),
        Cmd::Stop(a) => exit(ok(hand::exec(a, FaultAction::Stop))),
        Cmd::Continue(a) => exit(ok(hand::exec(a, FaultAction::Continue))),
        Cmd::Restart(a) => exit(ok(hand::exec(a, FaultAction::Restart))),
        Cmd::Partition(a) => exit(ok(hand::exec(a, FaultAction::Partition))),
        Cmd::Heal(a) => exit(ok(hand::exec(a, FaultAction::Heal))),
        Cmd::Status(a) => exit(ok(hand::status(a))),
        Cmd::Plot(a) => exit(ok(plot::exec(a))),
        Cmd::Clean(a) => exit(ok(hand::clean(a))),
        Cmd::Agent(a) => exit(ok(agent::exec(a))),
        Cmd::Keygen(a) => exit(ok(agent::keygen(a))),
    };
    std::process::exit(code);
}
