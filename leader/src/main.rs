use clap::Parser;
use std::path::PathBuf;

/// The leader robot's controller, eq. (2)–(5). Normally started by `ringleader run`.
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
    if let Err(e) = leader::run(&args.run) {
        common::process::report("leader", &e);
        std::process::exit(e.exit_code());
    }
}
