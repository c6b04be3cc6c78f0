//! Launching and supervising the fleet: one OS process per robot, each in its own process group,
//! stopped with SIGTERM, a grace period, then SIGKILL; and the run's iceoryx2 resources removed
//! afterwards, whatever happened.

pub use common::domain::{cleanup_dead_nodes, CleanupReport, Domain};
use common::id::ProcessId;
use common::process::{files, RunError};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// How a member is named: its log file, its line in `pids.json` and in errors. A run's members
/// are its processes (`ProcessId`); the benchmark's peers are named by role (`String`).
pub trait MemberId: Clone + PartialEq + std::fmt::Display {}
impl<T: Clone + PartialEq + std::fmt::Display> MemberId for T {}

/// One process of the fleet.
pub struct Member<K = ProcessId> {
    pub id: K,
    pub binary: String,
    pub args: Vec<String>,
    pub child: Option<Child>,
    pub pid: Option<u32>,
    pub exit: Option<ExitStatus>,
    pub started: Instant,
    /// CPU time and peak RSS of the last incarnation, from wait4.
    pub usage: Option<Usage>,
    /// Frozen by a `stop` fault and not continued since.
    pub stopped: bool,
    /// Exited and reaped outside `poll`; `poll` reports it once.
    pub exited_unseen: bool,
    /// The CPUs it may run on, read back after it started.
    pub cpus: Vec<usize>,
    /// The CPU it last ran on, read when the run ended.
    pub last_cpu: Option<usize>,
}

#[derive(Debug, Clone, Copy, Default, serde::Serialize)]
pub struct Usage {
    pub cpu_seconds: f64,
    pub wall_seconds: f64,
    pub cpu_percent: f64,
    pub peak_rss_kib: u64,
    /// Times it slept and was woken (each voluntary switch ends in a wake-up).
    pub voluntary_switches: u64,
    /// Times the scheduler took the CPU from it.
    pub involuntary_switches: u64,
}

/// The CPU `pid` last ran on (`/proc/<pid>/stat`, field 39).
pub fn last_cpu(pid: u32) -> Option<usize> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) may hold spaces; the fields after it are plain.
    let after = stat.rsplit_once(')')?.1;
    after.split_whitespace().nth(36)?.parse().ok()
}

/// Blocks until `pid` reports the state `flag` asks for. Returns the exit status when the
/// process ended instead (it is reaped then).
fn wait_state(pid: i32, flag: i32, is: fn(i32) -> bool) -> Option<ExitStatus> {
    use std::os::unix::process::ExitStatusExt;
    loop {
        let mut status = 0;
        // SAFETY: waits on our own child.
        let r = unsafe { libc::waitpid(pid, &mut status, flag) };
        if r != pid {
            return None;
        }
        if libc::WIFEXITED(status) || libc::WIFSIGNALED(status) {
            return Some(ExitStatus::from_raw(status));
        }
        if is(status) {
            return None;
        }
    }
}

/// True when `pid` has exited and waits to be reaped.
fn exited(pid: u32) -> bool {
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

/// Reaps `pid` if it has exited, with its resource usage.
fn reap(pid: u32, block: bool) -> Option<(ExitStatus, libc::rusage)> {
    use std::os::unix::process::ExitStatusExt;
    let mut status = 0;
    // SAFETY: rusage is plain data that wait4 fills in.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    let flags = if block { 0 } else { libc::WNOHANG };
    loop {
        // SAFETY: waits only on our own child.
        let r = unsafe { libc::wait4(pid as i32, &mut status, flags, &mut ru) };
        if r == -1 && std::io::Error::last_os_error().kind() == std::io::ErrorKind::Interrupted {
            continue;
        }
        return (r == pid as i32).then(|| (ExitStatus::from_raw(status), ru));
    }
}

impl<K> Member<K> {
    pub fn alive(&self) -> bool {
        self.child.is_some() && self.exit.is_none()
    }

    fn finish(&mut self, st: ExitStatus, ru: libc::rusage) {
        let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
        let cpu = tv(ru.ru_utime) + tv(ru.ru_stime);
        let wall = self.started.elapsed().as_secs_f64();
        self.exit = Some(st);
        self.usage = Some(Usage {
            cpu_seconds: cpu,
            wall_seconds: wall,
            cpu_percent: 100.0 * cpu / wall.max(1e-9),
            peak_rss_kib: ru.ru_maxrss.max(0) as u64,
            voluntary_switches: ru.ru_nvcsw.max(0) as u64,
            involuntary_switches: ru.ru_nivcsw.max(0) as u64,
        });
    }
}

/// How the members of a fleet are scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Policy {
    Normal,
    /// SCHED_BATCH: a woken process does not preempt the one that woke it. Lockstep: the chain
    /// is sequential, so preempting the waker only adds context switches.
    Batch,
}

/// The children of a run. Dropping it stops and reaps every one of them.
pub struct Fleet<K: MemberId = ProcessId> {
    pub members: Vec<Member<K>>,
    bin_dir: PathBuf,
    log_dir: PathBuf,
    /// Where each member runs (`[placement]`); None: wherever the kernel puts it.
    plan: Option<common::placement::Plan>,
    /// The scheduling policy members start under.
    policy: Policy,
    /// Affinity was asked for and did not take (a restricted cgroup): warned once.
    affinity_warned: bool,
}

/// Where the sibling binaries live: next to `ringleader` itself.
pub fn bin_dir() -> Result<PathBuf, RunError> {
    let exe = std::env::current_exe().map_err(RunError::io("locating the ringleader binary"))?;
    exe.parent()
        .map(Path::to_path_buf)
        .ok_or_else(|| RunError::Io {
            what: format!("the ringleader binary {} has no folder", exe.display()),
            source: std::io::ErrorKind::NotFound.into(),
        })
}

impl<K: MemberId> Fleet<K> {
    pub fn new(run_dir: &Path) -> Result<Self, RunError> {
        let log_dir = run_dir.join(files::LOGS);
        std::fs::create_dir_all(&log_dir)
            .map_err(RunError::io(format!("creating {}", log_dir.display())))?;
        Ok(Fleet {
            members: vec![],
            bin_dir: bin_dir()?,
            log_dir,
            plan: None,
            policy: Policy::Normal,
            affinity_warned: false,
        })
    }

    /// Places every member started from now on as `plan` says, under `policy`.
    pub fn place(&mut self, plan: common::placement::Plan, policy: Policy) {
        self.plan = Some(plan);
        self.policy = policy;
    }

    pub fn add(&mut self, id: K, binary: &str, args: Vec<String>) {
        self.members.push(Member {
            id,
            binary: binary.to_string(),
            args,
            child: None,
            pid: None,
            exit: None,
            started: Instant::now(),
            usage: None,
            stopped: false,
            exited_unseen: false,
            cpus: vec![],
            last_cpu: None,
        });
    }

    pub fn spawn(&mut self, index: usize) -> Result<(), RunError> {
        let m = &mut self.members[index];
        let exe = self.bin_dir.join(&m.binary);
        if !exe.exists() {
            return Err(RunError::ChildFailed(format!(
                "{} not found next to ringleader (build the whole workspace: cargo build --release)",
                exe.display()
            )));
        }
        let log_path = self.log_dir.join(format!("{}.log", m.id));
        let log = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&log_path)
            .map_err(RunError::io(format!("opening {}", log_path.display())))?;
        let log2 = log
            .try_clone()
            .map_err(RunError::io("duplicating a log file"))?;
        let cpus = self
            .plan
            .as_ref()
            .and_then(|p| p.cpus_of(&m.id.to_string()));
        let set = cpus.as_deref().map(common::placement::cpu_set);
        let policy = self.policy;
        let mut cmd = Command::new(&exe);
        cmd.args(&m.args)
            .stdin(Stdio::null())
            .stdout(log)
            .stderr(log2)
            .process_group(0);
        // SAFETY: only async-signal-safe calls between fork and exec. The robots must not
        // outlive a station that was SIGKILLed.
        unsafe {
            let station = std::process::id() as libc::pid_t;
            cmd.pre_exec(move || {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                // The station may have died before prctl took effect.
                if libc::getppid() != station {
                    libc::_exit(1);
                }
                // Failures are seen by the station afterwards (affinity_of), which warns.
                if let Some(set) = &set {
                    libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), set);
                }
                if policy == Policy::Batch {
                    let param = libc::sched_param { sched_priority: 0 };
                    libc::sched_setscheduler(0, libc::SCHED_BATCH, &param);
                }
                Ok(())
            });
        }
        let child = cmd
            .spawn()
            .map_err(RunError::io(format!("starting {}", exe.display())))?;
        m.pid = Some(child.id());
        m.cpus = common::placement::affinity_of(child.id() as i32).unwrap_or_default();
        if let (Some(want), false) = (&cpus, self.affinity_warned) {
            if *want != m.cpus {
                tracing::warn!(
                    process = %m.id,
                    asked = %common::placement::format_cpu_list(want),
                    got = %common::placement::format_cpu_list(&m.cpus),
                    "the CPU affinity could not be set (a restricted cgroup?); the run goes on where the kernel puts its processes"
                );
                self.affinity_warned = true;
            }
        }
        m.child = Some(child);
        m.exit = None;
        m.stopped = false;
        m.exited_unseen = false;
        m.started = Instant::now();
        Ok(())
    }

    /// Reaps children that have exited; returns the indices that just did.
    pub fn poll(&mut self) -> Vec<usize> {
        let mut out = vec![];
        for (i, m) in self.members.iter_mut().enumerate() {
            if m.exited_unseen {
                m.exited_unseen = false;
                out.push(i);
                continue;
            }
            if m.exit.is_some() {
                continue;
            }
            if let Some(pid) = m.pid {
                if exited(pid) {
                    // Its /proc entry goes when it is reaped.
                    m.last_cpu = last_cpu(pid);
                }
                if let Some((st, ru)) = reap(pid, false) {
                    m.finish(st, ru);
                    out.push(i);
                }
            }
        }
        out
    }

    pub fn signal(&self, index: usize, sig: i32) {
        if let (Some(pid), true) = (self.members[index].pid, self.members[index].alive()) {
            // The child leads its own process group; signal the group.
            // SAFETY: kill has no memory effects.
            unsafe { libc::kill(-(pid as i32), sig) };
        }
    }

    /// SIGTERM to everyone still alive, `grace` to exit, then SIGKILL; every child is reaped.
    pub fn stop_all(&mut self, grace: Duration) {
        for m in &mut self.members {
            if m.alive() {
                m.last_cpu = m.pid.and_then(last_cpu);
            }
        }
        for i in 0..self.members.len() {
            self.signal(i, libc::SIGCONT);
            self.signal(i, libc::SIGTERM);
        }
        let deadline = Instant::now() + grace;
        while self.members.iter().any(Member::alive) && Instant::now() < deadline {
            self.poll();
            std::thread::sleep(Duration::from_millis(10));
        }
        for i in 0..self.members.len() {
            self.signal(i, libc::SIGKILL);
        }
        for m in &mut self.members {
            if m.exit.is_none() {
                if let Some((st, ru)) = m.pid.and_then(|pid| reap(pid, true)) {
                    m.finish(st, ru);
                }
            }
        }
    }

    /// SIGKILL and reap: when it returns, the process is gone.
    pub fn kill_and_reap(&mut self, index: usize) {
        if !self.members[index].alive() {
            return;
        }
        self.signal(index, libc::SIGCONT);
        self.signal(index, libc::SIGKILL);
        let m = &mut self.members[index];
        if let Some((st, ru)) = m.pid.and_then(|pid| reap(pid, true)) {
            m.finish(st, ru);
        }
    }

    /// SIGSTOP, and wait until the kernel reports the process stopped. A process already
    /// stopped is left as it is: the kernel would not report a second stop.
    pub fn stop_and_wait(&mut self, index: usize) {
        if !self.members[index].alive() || self.members[index].stopped {
            return;
        }
        self.signal(index, libc::SIGSTOP);
        if let Some(pid) = self.members[index].pid {
            let exit = wait_state(pid as i32, libc::WUNTRACED, |s| libc::WIFSTOPPED(s));
            self.note_wait(index, exit, true);
        }
    }

    /// SIGCONT, and wait until the kernel reports the process running again. A process that
    /// is not stopped is left as it is.
    pub fn continue_and_wait(&mut self, index: usize) {
        if !self.members[index].alive() || !self.members[index].stopped {
            return;
        }
        self.signal(index, libc::SIGCONT);
        if let Some(pid) = self.members[index].pid {
            let exit = wait_state(pid as i32, libc::WCONTINUED, |s| libc::WIFCONTINUED(s));
            self.note_wait(index, exit, false);
        }
    }

    fn note_wait(&mut self, index: usize, exit: Option<ExitStatus>, stopped: bool) {
        let m = &mut self.members[index];
        match exit {
            Some(st) => {
                m.exit = Some(st);
                m.exited_unseen = true;
            }
            None => m.stopped = stopped,
        }
    }

    /// Reaps member `index` alone if it has exited.
    pub fn poll_one(&mut self, index: usize) -> bool {
        let m = &mut self.members[index];
        if m.exit.is_some() {
            return true;
        }
        match m.pid.and_then(|pid| reap(pid, false)) {
            Some((st, ru)) => {
                m.finish(st, ru);
                m.exited_unseen = true;
                true
            }
            None => false,
        }
    }

    pub fn by_id(&self, id: K) -> Option<usize> {
        self.members.iter().position(|m| m.id == id)
    }
}

impl<K: MemberId> Drop for Fleet<K> {
    fn drop(&mut self) {
        if self.members.iter().any(Member::alive) {
            self.stop_all(Duration::from_secs(2));
        }
    }
}
