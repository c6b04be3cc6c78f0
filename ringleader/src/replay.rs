//! `ringleader replay`: a recording played back onto iceoryx2.

use common::process::{exit_code, RunError};
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ReplayArgs {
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
}

/// Exit code 1 when interrupted, after saying how far it got.
pub fn exec(a: ReplayArgs) -> Result<i32, RunError> {
    let opts = record::replay::ReplayOptions {
        recording: a.recording,
        run_dir: a.run,
        speed: a.speed,
        no_wait: a.no_wait,
    };
    let r = record::replay::replay(&opts)?;
    println!(
        "replayed {} plant states, {} poses, {} leader broadcasts up to t = {:.3} s{} (iceoryx2 config in {})",
        r.plant_states,
        r.poses,
        r.leader_states,
        r.simulated_seconds,
        if r.interrupted { ", interrupted" } else { "" },
        common::ipc::config_file(&r.run_dir).display()
    );
    Ok(if r.interrupted {
        exit_code::FAILURE
    } else {
        exit_code::OK
    })
}
