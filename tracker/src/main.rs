use clap::Parser;
use std::path::PathBuf;

/// The camera and range sensors of a ringleader run. Normally started by `ringleader run`.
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
    if let Err(e) = tracker::run(&args.run) {
        common::process::report("tracker", &e);
        std::process::exit(e.exit_code());
    }
}
