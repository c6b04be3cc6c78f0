//! `ringleader kill|stop|continue|restart|partition|heal|status`: faults by hand into a live run, and its
//! processes' health.

use common::process::RunError;
use common::scenario::FaultAction;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct TargetArgs {
    /// leader, follower-<i>, tracker, or host:NAME (kill, partition, heal).
    target: String,
    #[arg(long)]
    run: PathBuf,
}

#[derive(clap::Args)]
pub struct RunDirArgs {
    #[arg(long)]
    pub run: PathBuf,
}

pub fn exec(a: TargetArgs, action: FaultAction) -> Result<(), RunError> {
    let r = station::hand::request(&a.run, &a.target, action)?;
    println!("{}: {action:?} took effect at t = {:.3} s", a.target, r.t);
    Ok(())
}

pub fn status(a: RunDirArgs) -> Result<(), RunError> {
    print!("{}", station::hand::status(&a.run)?);
    Ok(())
}

/// `ringleader clean`: what a run left behind (e.g. after its station was SIGKILLed).
pub fn clean(a: RunDirArgs) -> Result<(), RunError> {
    let r = station::clean(&a.run)?;
    println!(
        "cleaned {}: {} dead nodes, {} shared-memory files, {} files under the iceoryx2 root",
        a.run.display(),
        r.dead_nodes_cleaned,
        r.shm_files_removed,
        r.root_files_removed
    );
    Ok(())
}
