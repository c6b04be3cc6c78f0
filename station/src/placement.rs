//! The station's side of `[placement]`: it checks the CPUs against the machine, chooses them
//! for `auto` so that runs at the same time each get their own, and keeps a claim on them while
//! the run lasts (`/tmp/ringleader/claims/<run id>`: the station's pid and the CPUs).

use common::placement::{self, Cpus, Placement, Plan};
use common::process::RunError;
use common::scenario::ScenarioError;
use std::path::PathBuf;

/// Where runs record the CPUs they hold; `RINGLEADER_CLAIMS` names another folder (runs that
/// should share a pool of CPUs, or tests that must not see other runs).
fn claims_dir() -> PathBuf {
    std::env::var_os("RINGLEADER_CLAIMS")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/tmp/ringleader/claims"))
}

/// Removes the CPU claim a killed station of run `run_id` left (`ringleader clean`).
pub fn release_stale(run_id: &str) {
    remove_claim(&claims_dir().join(run_id));
}

/// A run's hold on its CPUs; removed when dropped.
#[derive(Debug)]
pub struct Claim {
    path: PathBuf,
    pub plan: Plan,
}

impl Drop for Claim {
    fn drop(&mut self) {
        remove_claim(&self.path);
    }
}

/// Removes the claim only: the claims folder stays, so that a station creating its claim there
/// at the same moment never finds the folder gone between creating and locking it.
fn remove_claim(path: &std::path::Path) {
    let _ = std::fs::remove_file(path);
}

/// CPUs the runs alive now have claimed, one entry per run and CPU.
fn claimed(dir: &std::path::Path) -> Vec<usize> {
    let mut out = vec![];
    let Ok(rd) = std::fs::read_dir(dir) else {
        return out;
    };
    for e in rd.flatten() {
        let Ok(text) = std::fs::read_to_string(e.path()) else {
            continue;
        };
        let mut words = text.split_whitespace();
        let pid: i32 = words.next().and_then(|w| w.parse().ok()).unwrap_or(0);
        // SAFETY: signal 0 only asks whether the process exists.
        let alive = pid > 0 && unsafe { libc::kill(pid, 0) } == 0;
        if !alive {
            // A station that was SIGKILLed left it.
            let _ = std::fs::remove_file(e.path());
            continue;
        }
        if let Some(list) = words.next().and_then(|w| placement::parse_cpu_list(w).ok()) {
            out.extend(list);
        }
    }
    out
}

/// Checks the placement against this machine and chooses the run's CPUs.
pub fn plan(p: &Placement, run_id: &str) -> Result<Claim, RunError> {
    let online = placement::online_cpus();
    let allowed = placement::affinity_of(0).unwrap_or_else(|| online.clone());
    if let Cpus::List(list) = &p.cpus {
        if let Some(c) = list.iter().find(|c| !online.contains(c)) {
            return Err(RunError::Scenario(ScenarioError::Invalid {
                field: p.cpus_field.into(),
                message: format!(
                    "names CPU {c}, which this machine does not have (online: {})",
                    placement::format_cpu_list(&online)
                ),
            }));
        }
        if let Some(c) = list.iter().find(|c| !allowed.contains(c)) {
            tracing::warn!(
                "{} names CPU {c}, which this process may not use (allowed: {}); the run goes on where the kernel lets it",
                p.cpus_field,
                placement::format_cpu_list(&allowed)
            );
        }
    }
    let usable: Vec<usize> = allowed
        .iter()
        .copied()
        .filter(|c| online.contains(c))
        .collect();
    let dir = claims_dir();
    let _ = std::fs::create_dir_all(&dir);
    // Two stations starting at once must not both take the free CPU.
    let _lock = ClaimsLock::take(&dir);
    let plan = placement::choose(p, &usable, &claimed(&dir));
    let path = dir.join(run_id);
    if !plan.cpus.is_empty() {
        let _ = std::fs::write(
            &path,
            format!(
                "{} {}\n",
                std::process::id(),
                placement::format_cpu_list(&plan.cpus)
            ),
        );
    }
    Ok(Claim { path, plan })
}

/// An exclusive `flock` on the claims folder while a station reads and writes its claim.
struct ClaimsLock {
    _file: Option<std::fs::File>,
}

impl ClaimsLock {
    fn take(dir: &std::path::Path) -> Self {
        let file = std::fs::File::open(dir).ok();
        if let Some(f) = &file {
            use std::os::fd::AsRawFd;
            // SAFETY: flock on a descriptor we own; released when the file is closed.
            unsafe { libc::flock(f.as_raw_fd(), libc::LOCK_EX) };
        }
        ClaimsLock { _file: file }
    }
}
