use clap::{Parser, Subcommand};
use common::process::exit_code;
use common::scenario::{ClockMode, FaultAction, Overrides};
use std::path::PathBuf;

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
    Run {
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
    },
    /// Republish a recording's plant/state, poses and leader broadcast on iceoryx2, paced by
    /// its simulated time, for viewers and clients (it waits for a first plant/state subscriber).
    Replay {
        /// RUN_DIR/recording.mcap of a run made with --record.
        recording: PathBuf,
        /// Folder for the replay's config/iceoryx2.toml [default: runs/<name>-replay-<UTC time>].
        #[arg(long)]
        run: Option<PathBuf>,
        /// Simulated seconds per wall second.
        #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
        speed: f64,
        /// Start at once, without waiting for a subscriber.
        #[arg(long)]
        no_wait: bool,
    },
    /// SIGKILL a process of a running fleet (leader, follower-<i>, tracker).
    Kill {
        target: String,
        #[arg(long)]
        run: PathBuf,
    },
    /// SIGSTOP (freeze) a process of a running fleet.
    Stop {
        target: String,
        #[arg(long)]
        run: PathBuf,
    },
    /// SIGCONT a frozen process of a running fleet.
    Continue {
        target: String,
        #[arg(long)]
        run: PathBuf,
    },
    /// Start a process of a running fleet again (killing it first if it still runs).
    Restart {
        target: String,
        #[arg(long)]
        run: PathBuf,
    },
    /// List the fleet's processes, their pids and their health.
    Status {
        #[arg(long)]
        run: PathBuf,
    },
    /// Stop what a run left behind (e.g. after the station was SIGKILLed) and remove its
    /// iceoryx2 files.
    Clean {
        #[arg(long)]
        run: PathBuf,
    },
}

fn hand(run: &std::path::Path, target: &str, action: FaultAction) -> i32 {
    match station::control::request(run, target, action) {
        Ok(r) => {
            println!("{target}: {action:?} took effect at t = {:.3} s", r.t);
            exit_code::OK
        }
        Err(e) => {
            common::process::report("ringleader", &e);
            e.exit_code()
        }
    }
}

fn parse_clock(s: &str) -> Result<ClockMode, String> {
    s.parse()
}

fn main() {
    let cli = Cli::parse();
    common::process::init_tracing();
    let code = match cli.command {
        Cmd::Run {
            scenario,
            out,
            clock,
            speed,
            duration,
            quiet,
            record,
        } => {
            let opts = station::RunOptions {
                scenario,
                out,
                overrides: Overrides {
                    duration,
                    clock,
                    speed,
                    record,
                },
                progress: !quiet,
            };
            match station::run(&opts) {
                Ok(o) => {
                    print!("{}", o.table);
                    println!("outputs in {}", o.run_dir.display());
                    exit_code::OK
                }
                Err(e) => {
                    common::process::report("ringleader", &e);
                    e.exit_code()
                }
            }
        }
        Cmd::Replay {
            recording,
            run,
            speed,
            no_wait,
        } => {
            let opts = station::replay::ReplayOptions {
                recording,
                run_dir: run,
                speed,
                no_wait,
            };
            match station::replay::replay(&opts) {
                Ok(r) => {
                    println!(
                        "replayed {} plant states, {} poses, {} leader broadcasts up to t = {:.3} s{} (iceoryx2 config in {})",
                        r.plant_states,
                        r.poses,
                        r.leader_states,
                        r.simulated_seconds,
                        if r.interrupted { ", interrupted" } else { "" },
                        common::ipc::config_file(&r.run_dir).display()
                    );
                    if r.interrupted {
                        exit_code::FAILURE
                    } else {
                        exit_code::OK
                    }
                }
                Err(e) => {
                    common::process::report("ringleader", &e);
                    e.exit_code()
                }
            }
        }
        Cmd::Kill { target, run } => hand(&run, &target, FaultAction::Kill),
        Cmd::Stop { target, run } => hand(&run, &target, FaultAction::Stop),
        Cmd::Continue { target, run } => hand(&run, &target, FaultAction::Continue),
        Cmd::Restart { target, run } => hand(&run, &target, FaultAction::Restart),
        Cmd::Status { run } => match station::control::status(&run) {
            Ok(t) => {
                print!("{t}");
                exit_code::OK
            }
            Err(e) => {
                common::process::report("ringleader", &e);
                e.exit_code()
            }
        },
        Cmd::Clean { run } => match station::clean(&run) {
            Ok(r) => {
                println!(
                    "cleaned {}: {} dead nodes, {} shared-memory files, {} files under the iceoryx2 root",
                    run.display(),
                    r.dead_nodes_cleaned,
                    r.shm_files_removed,
                    r.root_files_removed
                );
                exit_code::OK
            }
            Err(e) => {
                common::process::report("ringleader", &e);
                e.exit_code()
            }
        },
    };
    std::process::exit(code);
}
