//! Starting and reaping a fleet's processes, shared by whoever launches them: the station on
//! its own host, an agent on another (docs/hosts.md, "The agent launches its host's processes").

use crate::id::ProcessId;
use crate::process::{files, RunError};
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Child, Command, ExitStatus, Stdio};

/// The binary and arguments of a fleet's process.
pub fn member_command(id: ProcessId, run_dir: &Path) -> (String, Vec<String>) {
    let mut args = vec!["--run".to_string(), run_dir.display().to_string()];
    let binary = match id {
        ProcessId::Follower(i) => {
            args.push("--id".into());
            args.push(i.to_string());
            "follower".to_string()
        }
        other => other.to_string(),
    };
    (binary, args)
}

/// The arguments of `ringleader agent` for host `host` of run `run_dir`, waiting `timeout`
/// seconds for its peers: the station's emulated hosts and a standing-by agent start it alike.
pub fn agent_args(run_dir: &Path, host: &str, timeout: f64) -> Vec<String> {
    [
        "agent",
        "--run",
        &run_dir.display().to_string(),
        "--host",
        host,
        "--timeout",
        &timeout.to_string(),
    ]
    .map(String::from)
    .to_vec()
}

/// Where and how a launched process runs.
#[derive(Debug, Clone, Default)]
pub struct Confine {
    /// The CPUs it may run on; None: wherever the kernel puts it.
    pub cpus: Option<Vec<usize>>,
    /// SCHED_BATCH: a woken process does not preempt the one that woke it (lockstep).
    pub batch: bool,
}

/// Starts `exe` in a process group of its own, output to `log` (appended), killed when its
/// launcher dies: the robots must not outlive a station or an agent that was SIGKILLed.
pub fn spawn(exe: &Path, args: &[String], log: &Path, how: &Confine) -> Result<Child, RunError> {
    if !exe.exists() {
        return Err(RunError::ChildFailed(format!(
            "{} not found next to ringleader (build the whole workspace: cargo build --release)",
            exe.display()
        )));
    }
    let out = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .map_err(RunError::io(format!("opening {}", log.display())))?;
    let err = out
        .try_clone()
        .map_err(RunError::io("duplicating a log file"))?;
    let set = how.cpus.as_deref().map(crate::placement::cpu_set);
    let batch = how.batch;
    let mut cmd = Command::new(exe);
    cmd.args(args)
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err)
        .process_group(0);
    // SAFETY: only async-signal-safe calls between fork and exec.
    unsafe {
        let parent = std::process::id() as libc::pid_t;
        cmd.pre_exec(move || {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            // The launcher may have died before prctl took effect.
            if libc::getppid() != parent {
                libc::_exit(1);
            }
            // Failures are seen by the launcher afterwards (affinity_of), which warns.
            if let Some(set) = &set {
                libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set);
            }
            if batch {
                let param = libc::sched_param { sched_priority: 0 };
                libc::sched_setscheduler(0, libc::SCHED_BATCH, &param);
            }
            Ok(())
        });
    }
    cmd.spawn()
        .map_err(RunError::io(format!("starting {}", exe.display())))
}

/// Where the fleet's binaries live: next to `ringleader` itself, on every host.
pub fn bin_dir() -> Result<std::path::PathBuf, RunError> {
    let exe = std::env::current_exe().map_err(RunError::io("locating the ringleader binary"))?;
    exe.parent()
        .map(Path::to_path_buf)
        .ok_or_else(|| RunError::Io {
            what: format!("the ringleader binary {} has no folder", exe.display()),
            source: std::io::ErrorKind::NotFound.into(),
        })
}

/// `RUN_DIR/logs/<process>.log`.
pub fn log_path(run_dir: &Path, name: &str) -> std::path::PathBuf {
    run_dir.join(files::LOGS).join(format!("{name}.log"))
}

/// What wait4 says a process used.
#[derive(Debug, Clone, Copy, Default)]
pub struct Used {
    pub cpu_seconds: f64,
    pub peak_rss_kib: u64,
    pub voluntary_switches: u64,
    pub involuntary_switches: u64,
}

impl Used {
    pub fn of(ru: &libc::rusage) -> Self {
        let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        Used {
            cpu_seconds: tv(ru.ru_utime) + tv(ru.ru_stime),
            peak_rss_kib: ru.ru_maxrss.max(0) as u64,
            voluntary_switches: ru.ru_nvcsw.max(0) as u64,
            involuntary_switches: ru.ru_nivcsw.max(0) as u64,
        }
    }
}

/// Reaps `pid` if it has exited (waits for it with `block`), with what it used.
pub fn reap(pid: u32, block: bool) -> Option<(ExitStatus, Used)> {
    use std::os::unix::process::ExitStatusExt;
    let mut status = 0;
    // SAFETY: rusage is plain data that wait4 fills in.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let flags = if block { 0 } else { libc::WNOHANG };
    loop {
        // SAFETY: waits only on the caller's own child.
        let r = unsafe { libc::wait4(pid as i32, &mut status, flags, &mut ru) };
        if r == -1 && std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
            continue;
        }
        return (r == pid as i32).then(|| (ExitStatus::from_raw(status), Used::of(&ru)));
    }
}

/// True when `pid` has exited and waits to be reaped.
pub fn exited(pid: u32) -> bool {
    // SAFETY: siginfo_t is plain data that waitid fills in; WNOWAIT leaves the child unreaped.
    unsafe {
        let mut info: libc::siginfo_t = std::mem::zeroed();
        libc::waitid(
            libc::P_PID,
            pid,
            &mut info,
            libc::WEXITED | libc::WNOHANG | libc::WNOWAIT,
        ) == 0
            && info.si_pid() == pid as i32
    }
}

/// The CPU `pid` last ran on (`/proc/<pid>/stat`, field 39).
pub fn last_cpu(pid: u32) -> Option<usize> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) may hold spaces; the fields after it are plain.
    let after = stat.rsplit_once(')')?.1;
    after.split_whitespace().nth(36)?.parse().ok()
}

/// A set of CPUs as one bit per CPU (the first 64), for `ExecOrder` and `ProcessReport`.
pub fn cpu_mask(cpus: &[usize]) -> u64 {
    cpus.iter()
        .filter(|&&c| c < 64)
        .fold(0, |m, &c| m | (1u64 << c))
}

pub fn cpus_of_mask(mask: u64) -> Vec<usize> {
    (0..64).filter(|c| mask & (1u64 << c) != 0).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_follower_is_started_with_its_id_and_the_others_by_name() {
        let run = Path::new("/tmp/r");
        let (bin, args) = member_command(ProcessId::Follower(3), run);
        assert_eq!(bin, "follower");
        assert_eq!(args, ["--run", "/tmp/r", "--id", "3"]);
        let (bin, args) = member_command(ProcessId::Tracker, run);
        assert_eq!(bin, "tracker");
        assert_eq!(args, ["--run", "/tmp/r"]);
    }

    #[test]
    fn a_cpu_mask_round_trips_and_drops_cpus_past_63() {
        assert_eq!(cpu_mask(&[0, 2, 63, 64]), 1 | 4 | (1 << 63));
        assert_eq!(cpus_of_mask(cpu_mask(&[1, 5])), vec![1, 5]);
        assert!(cpus_of_mask(0).is_empty());
    }
}
