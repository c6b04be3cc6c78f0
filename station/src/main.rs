use clap::{Parser, Subcommand};
use common::ipc::WaitStrategy;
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
        /// Override placement.cpus: the CPUs the fleet runs on, as taskset writes them (0,1 or
        /// 0-3).
        #[arg(long, value_parser = parse_cpus)]
        cpus: Option<CpuList>,
        /// Override placement.layout: together, plant-apart, split or free.
        #[arg(long, value_parser = parse_layout)]
        placement: Option<common::placement::Layout>,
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
    /// Measure a realtime fleet hop by hop, beside bare iceoryx2, Unix sockets and UDP.
    Bench {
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
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// A process of the benchmark's transport baselines (started by `bench`).
    #[command(hide = true)]
    BenchPeer {
        #[arg(long)]
        spec: String,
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
    /// Draw the paper's figures of a finished run again, into RUN_DIR/figures/ (PNG and SVG).
    Plot {
        /// A run folder, as `ringleader run` leaves it.
        run_dir: PathBuf,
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

fn parse_wait(s: &str) -> Result<WaitStrategy, String> {
    s.parse()
}

fn fail(e: &common::process::RunError) -> i32 {
    common::process::report("ringleader", e);
    e.exit_code()
}

/// A `--cpus` list (one clap value, not many).
#[derive(Debug, Clone)]
struct CpuList(Vec<usize>);

fn parse_cpus(s: &str) -> Result<CpuList, String> {
    common::placement::parse_cpu_list(s).map(CpuList)
}

fn parse_layout(s: &str) -> Result<common::placement::Layout, String> {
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
            cpus,
            placement,
        } => {
            let opts = station::RunOptions {
                scenario,
                out,
                overrides: Overrides {
                    duration,
                    clock,
                    speed,
                    record,
                    cpus: cpus.map(|c| c.0),
                    layout: placement,
                },
                progress: !quiet,
            };
            match station::run(&opts) {
                Ok(o) => {
                    print!("{}", o.table);
                    match &o.figures {
                        Ok(_) => println!(
                            "figures    {}",
                            o.run_dir.join(station::figures::FIGURES_DIR).display()
                        ),
                        Err(e) => println!("figures    not drawn: {e}"),
                    }
                    println!("outputs in {}", o.run_dir.display());
                    exit_code::OK
                }
                Err(e) => {
                    common::process::report("ringleader", &e);
                    e.exit_code()
                }
            }
        }
        Cmd::Bench {
            followers,
            duration,
            baseline_duration,
            plant_hz,
            camera_hz,
            wait,
            spin_us,
            placement,
            cpus,
            out,
            sweep,
            sizes,
            quiet,
        } => {
            let wait = match (wait, spin_us) {
                (WaitStrategy::Hybrid { .. }, None) => WaitStrategy::Hybrid {
                    spin_us: WaitStrategy::DEFAULT_SPIN_US,
                },
                (w, Some(us)) => w.with_spin(us).unwrap_or(w),
                (w, None) => w,
            };
            let opts = station::bench::BenchOptions {
                followers,
                duration,
                baseline_duration: baseline_duration.unwrap_or(duration),
                plant_hz,
                camera_hz,
                wait,
                layout: placement,
                cpus: cpus.map(|c| c.0),
                out: out.unwrap_or_else(|| station::default_run_dir("bench")),
                progress: !quiet,
            };
            let result = if sweep {
                station::bench::sweep::sweep(&opts, &sizes)
                    .map(|r| station::bench::sweep::table(&r))
            } else {
                station::bench::bench(&opts).map(|r| station::bench::table(&r))
            };
            match result {
                Ok(table) => {
                    print!("{table}");
                    println!("outputs in {}", opts.out.display());
                    exit_code::OK
                }
                Err(e) => fail(&e),
            }
        }
        Cmd::BenchPeer { spec } => match serde_json::from_str(&spec) {
            Ok(spec) => match station::bench::peer::run(&spec) {
                Ok(()) => exit_code::OK,
                Err(e) => fail(&e),
            },
            Err(e) => {
                eprintln!("ringleader bench-peer: bad --spec: {e}");
                exit_code::CONFIG_INVALID
            }
        },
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
        Cmd::Plot { run_dir } => match station::figures::draw_all(&run_dir) {
            Ok(files) => {
                println!(
                    "drew {} files in {}",
                    files.len(),
                    run_dir.join(station::figures::FIGURES_DIR).display()
                );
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
