//! Launching and supervising the fleet: one OS process per robot, each in its own process group,
//! stopped with SIGTERM, a grace period, then SIGKILL; and the run's iceoryx2 resources removed
//! afterwards, whatever happened.

pub use common::domain::{cleanup_dead_nodes, CleanupReport, Domain};
use common::id::ProcessId;
use common::launch::{self, Confine, Used};
use common::messages::{exec_op, process_report, ExecOrder, ProcessReport};
use common::process::{files, RunError};
use std::os::unix::process::ExitStatusExt;
use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::sync::Arc;
use std::time::{Duration, Instant};

pub use common::launch::bin_dir;

/// How a member is named: its log file, its line in `pids.json` and in errors. A run's members
/// are its processes (`ProcessId`); the benchmark's peers are named by role (`String`).
pub trait MemberId: Clone + PartialEq + std::fmt::Display {}
impl<T: Clone + PartialEq + std::fmt::Display> MemberId for T {}

/// One process of the fleet.
pub struct Member<K = ProcessId> {
    pub id: K,
    pub binary: String,
    pub args: Vec<String>,
    /// Started at least once.
    pub launched: bool,
    /// The host whose agent launches it (docs/hosts.md); None: the station does.
    pub host: Option<usize>,
    /// Its index in the fleet, which names it in an order to an agent.
    pub member_index: u32,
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

pub use common::launch::last_cpu;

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

impl<K> Member<K> {
    pub fn alive(&self) -> bool {
        self.launched && self.exit.is_none()
    }

    fn finish(&mut self, st: ExitStatus, used: Used) {
        let wall = self.started.elapsed().as_secs_f64();
        self.finish_with(st, used, wall);
    }

    fn finish_with(&mut self, st: ExitStatus, used: Used, wall: f64) {
        self.exit = Some(st);
        self.usage = Some(Usage {
            cpu_seconds: used.cpu_seconds,
            wall_seconds: wall,
            cpu_percent: 100.0 * used.cpu_seconds / wall.max(1e-9),
            peak_rss_kib: used.peak_rss_kib,
            voluntary_switches: used.voluntary_switches,
            involuntary_switches: used.involuntary_switches,
        });
    }

    /// An exit its host's agent reported.
    fn finish_remote(&mut self, r: &ProcessReport) {
        let used = Used {
            cpu_seconds: r.cpu_seconds,
            peak_rss_kib: r.peak_rss_kib,
            voluntary_switches: r.voluntary_switches,
            involuntary_switches: r.involuntary_switches,
        };
        self.last_cpu = usize::try_from(r.last_cpu).ok();
        self.finish_with(ExitStatus::from_raw(r.status), used, r.wall_seconds);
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
    /// The line to the agents that launch the members of other hosts.
    remote: Option<Arc<bridge::exec::ExecClient>>,
}

/// How long an order to an agent waits for its answer: a launch may first wait for the
/// station's session to learn of the agent.
const ORDER_TIMEOUT: Duration = Duration::from_secs(10);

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
            remote: None,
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
            launched: false,
            host: None,
            member_index: u32::MAX,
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

    /// Hands the members for which `host_of` names a host to that host's agent.
    pub fn launch_through(
        &mut self,
        client: Arc<bridge::exec::ExecClient>,
        host_of: impl Fn(&K) -> Option<(usize, u32)>,
    ) {
        for m in &mut self.members {
            if let Some((h, member)) = host_of(&m.id) {
                m.host = Some(h);
                m.member_index = member;
            }
        }
        self.remote = Some(client);
    }

    fn cpus_of(&self, index: usize) -> Option<Vec<usize>> {
        let name = self.members[index].id.to_string();
        self.plan.as_ref().and_then(|p| p.cpus_of(&name))
    }

    pub fn spawn(&mut self, index: usize) -> Result<(), RunError> {
        let cpus = self.cpus_of(index);
        let how = Confine {
            cpus: cpus.clone(),
            batch: self.policy == Policy::Batch,
        };
        let (pid, got) = match self.members[index].host {
            Some(h) => self.launch_remote(index, h, &how)?,
            None => {
                let m = &self.members[index];
                let log = self.log_dir.join(format!("{}.log", m.id));
                let exe = self.bin_dir.join(&m.binary);
                let pid = launch::spawn(&exe, &m.args, &log, &how)?.id();
                let got = common::placement::affinity_of(pid as i32).unwrap_or_default();
                (pid, got)
            }
        };
        let m = &mut self.members[index];
        m.pid = Some(pid);
        m.cpus = got;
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
        m.launched = true;
        m.exit = None;
        m.stopped = false;
        m.exited_unseen = false;
        m.started = Instant::now();
        Ok(())
    }

    /// Asks host `h`'s agent to launch member `index`: its pid and CPUs.
    fn launch_remote(
        &self,
        index: usize,
        h: usize,
        how: &Confine,
    ) -> Result<(u32, Vec<usize>), RunError> {
        let order = ExecOrder {
            op: exec_op::LAUNCH,
            batch: how.batch as u32,
            cpus: how.cpus.as_deref().map_or(0, launch::cpu_mask),
            ..self.order_of(index)
        };
        let id = &self.members[index].id;
        let r = self
            .order(h, order)
            .map_err(|e| RunError::PeerLost(format!("launching {id} on host {h}'s agent: {e}")))?;
        if r.kind != process_report::LAUNCHED {
            return Err(RunError::ChildFailed(format!(
                "host {h}'s agent did not launch {id}; see its log in logs/"
            )));
        }
        Ok((r.pid, launch::cpus_of_mask(r.cpus)))
    }

    fn order_of(&self, index: usize) -> ExecOrder {
        ExecOrder {
            member: self.members[index].member_index,
            ..Default::default()
        }
    }

    fn order(&self, h: usize, order: ExecOrder) -> Result<ProcessReport, bridge::BridgeError> {
        match &self.remote {
            Some(c) => c.order(h, order, ORDER_TIMEOUT),
            None => Err(bridge::BridgeError::NoKey(h)),
        }
    }

    /// Sends member `index` (on host `h`) an order; its answer, or None when the agent cannot
    /// be reached (a killed host), which is logged.
    fn order_remote(&self, index: usize, h: usize, op: u32, signal: i32) -> Option<ProcessReport> {
        let order = ExecOrder {
            op,
            signal,
            ..self.order_of(index)
        };
        match self.order(h, order) {
            Ok(r) if r.kind != process_report::REFUSED => Some(r),
            Ok(_) => None,
            Err(e) => {
                tracing::warn!(process = %self.members[index].id, error = %e, "an order to an agent failed");
                None
            }
        }
    }

    /// Takes the exits the agents reported since the last call.
    fn absorb_exits(&mut self) {
        let Some(c) = &self.remote else { return };
        for (h, r) in c.take_exits() {
            let m = self
                .members
                .iter_mut()
                .find(|m| m.host == Some(h) && m.pid == Some(r.pid) && m.exit.is_none());
            if let Some(m) = m {
                m.finish_remote(&r);
                m.exited_unseen = true;
            }
        }
    }

    /// Member `index` of host `h` is gone with its agent (a killed host): reaped if it came
    /// to the station (a subreaper, on an emulated host), else taken as SIGKILLed.
    fn forget_remote(&mut self, index: usize) {
        let m = &mut self.members[index];
        match m.pid.and_then(|pid| launch::reap(pid, true)) {
            Some((st, used)) => m.finish(st, used),
            None => m.finish(ExitStatus::from_raw(libc::SIGKILL), Used::default()),
        }
    }

    /// What an order to member `index` answered, applied: a stop, a continue or an exit.
    fn note_report(&mut self, index: usize, r: Option<ProcessReport>) {
        let m = &mut self.members[index];
        match r.map(|r| (r.kind, r)) {
            Some((process_report::STOPPED, _)) => m.stopped = true,
            Some((process_report::CONTINUED, _)) => m.stopped = false,
            Some((process_report::EXITED, r)) => {
                m.finish_remote(&r);
                m.exited_unseen = true;
            }
            _ => {}
        }
    }

    /// Reaps children that have exited; returns the indices that just did.
    pub fn poll(&mut self) -> Vec<usize> {
        self.absorb_exits();
        let mut out = vec![];
        for (i, m) in self.members.iter_mut().enumerate() {
            if m.exited_unseen {
                m.exited_unseen = false;
                out.push(i);
                continue;
            }
            if m.exit.is_some() || m.host.is_some() {
                continue;
            }
            if let Some(pid) = m.pid {
                if launch::exited(pid) {
                    // Its /proc entry goes when it is reaped.
                    m.last_cpu = last_cpu(pid);
                }
                if let Some((st, used)) = launch::reap(pid, false) {
                    m.finish(st, used);
                    out.push(i);
                }
            }
        }
        out
    }

    pub fn signal(&self, index: usize, sig: i32) {
        if let (Some(h), true) = (self.members[index].host, self.members[index].alive()) {
            self.order_remote(index, h, exec_op::SIGNAL, sig);
            return;
        }
        if let (Some(pid), true) = (self.members[index].pid, self.members[index].alive()) {
            // The child leads its own process group; signal the group.
            // SAFETY: kill has no memory effects.
            unsafe { libc::kill(-(pid as i32), sig) };
        }
    }

    /// SIGTERM to everyone still alive, `grace` to exit, then SIGKILL; every child is reaped.
    pub fn stop_all(&mut self, grace: Duration) {
        for m in &mut self.members {
            if m.alive() && m.host.is_none() {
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
            if self.members[i].host.is_some() {
                self.kill_and_reap(i);
            }
            self.signal(i, libc::SIGKILL);
        }
        for m in &mut self.members {
            if m.exit.is_none() && m.launched {
                if let Some((st, used)) = m.pid.and_then(|pid| launch::reap(pid, true)) {
                    m.finish(st, used);
                }
            }
        }
    }

    /// SIGKILL and reap: when it returns, the process is gone.
    pub fn kill_and_reap(&mut self, index: usize) {
        if !self.members[index].alive() {
            return;
        }
        if let Some(h) = self.members[index].host {
            match self.order_remote(index, h, exec_op::KILL, 0) {
                Some(r) if r.kind == process_report::EXITED => {
                    self.members[index].finish_remote(&r)
                }
                _ => self.forget_remote(index),
            }
            return;
        }
        self.signal(index, libc::SIGCONT);
        self.signal(index, libc::SIGKILL);
        let m = &mut self.members[index];
        if let Some((st, used)) = m.pid.and_then(|pid| launch::reap(pid, true)) {
            m.finish(st, used);
        }
    }

    /// Member `index` runs on a host on another machine that is lost to the run (its link
    /// gone, or frozen): taken as gone, with no order sent there (none would be answered).
    pub fn lost_far_away(&mut self, index: usize) {
        let m = &mut self.members[index];
        if m.alive() {
            m.finish(ExitStatus::from_raw(libc::SIGKILL), Used::default());
        }
    }

    /// Member `index` died with its host's agent: it is taken as gone, and reaped if it can be.
    pub fn lost_with_host(&mut self, index: usize) {
        if self.members[index].alive() {
            self.forget_remote(index);
        }
    }

    /// SIGSTOP, and wait until the kernel reports the process stopped. A process already
    /// stopped is left as it is: the kernel would not report a second stop.
    pub fn stop_and_wait(&mut self, index: usize) {
        if !self.members[index].alive() || self.members[index].stopped {
            return;
        }
        if let Some(h) = self.members[index].host {
            let r = self.order_remote(index, h, exec_op::STOP, 0);
            return self.note_report(index, r);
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
        if let Some(h) = self.members[index].host {
            let r = self.order_remote(index, h, exec_op::CONTINUE, 0);
            return self.note_report(index, r);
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
        self.absorb_exits();
        let m = &mut self.members[index];
        if m.exit.is_some() {
            return true;
        }
        if m.host.is_some() {
            return false;
        }
        match m.pid.and_then(|pid| launch::reap(pid, false)) {
            Some((st, used)) => {
                m.finish(st, used);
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
