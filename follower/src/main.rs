use clap::Parser;
use std::path::PathBuf;

/// One follower robot's controller, eq. (6)–(13). Normally started by `ringleader run`.
#[derive(Parser)]
#[command(version)]
struct Args {
    /// The run folder (holds fleet.resolved.toml and config/iceoryx2.toml).
    #[arg(long)]
    run: PathBuf,
    /// Robot id, 1 … N.
    #[arg(long)]
    id: usize,
}

fn main() {
    let args = Args::parse();
    common::process::init_tracing();
    if let Err(e) = follower::run(&args.run, args.id) {
        common::process::report(&format!("follower-{}", args.id), &e);
        std::process::exit(e.exit_code());
    }
}
