use clap::Parser;
use std::path::PathBuf;

/// The world of a ringleader run: N+1 double integrators at a fixed tick.
/// Normally started by `ringleader run`.
#[derive(Parser)]
#[command(version)]
struct Args {
    /// The run folder (holds fleet.resolved.toml and config/iceoryx2.toml).
    #[arg(long)]
    run: PathBuf,
}

fn main() {
    let args = Args::parse();
    common::process::init_tracing();
    if let Err(e) = plant::run(&args.run) {
        common::process::report("plant", &e);
        std::process::exit(e.exit_code());
    }
}
