//! The processes of this host, launched, signalled and reaped for the station (docs/hosts.md,
//! "The agent launches its host's processes"). The station's orders come as Zenoh queries,
//! each answered once it has taken effect: a stop once the kernel reports the process stopped,
//! a kill once it is reaped, so that a lockstep fault is as exact as on the station's own host.
//! A reaper thread waits on every child and puts the report of each exit.
//!
//! The children die with the agent (`PR_SET_PDEATHSIG`): a `kill` of the host takes them all.

use crate::links::Hosts;
use bridge::exec::{order_key, report_key, Seals};
use bridge::zctx;
use common::id::ProcessId;
use common::launch::{self, Confine};
use common::messages::{exec_op, process_report, ExecOrder, ProcessReport};
use common::process::RunError;
use common::scenario::FleetScenario;
use std::collections::HashMap;
use std::path::PathBuf;
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long an order waits for the kernel to report what it asked for.
const SETTLE: Duration = Duration::from_secs(5);

struct Live {
    member: u32,
    started: Instant,
}

#[derive(Default)]
struct Table {
    live: HashMap<u32, Live>,
    /// Exits reaped and not yet asked for by a `KILL` or `STOP` waiting on them.
    done: HashMap<u32, ProcessReport>,
}

struct Shared {
    run_dir: PathBuf,
    /// This host's iceoryx2 domain, cleaned of a process's ports once it is reaped (in a
    /// namespace of its own nobody else can).
    config: iceoryx2::config::Config,
    s: FleetScenario,
    here: usize,
    seals: Seals,
    table: Mutex<Table>,
    changed: Condvar,
    /// Orders carried out (`forwarded`) and refused by their checks, by reason.
    orders: Mutex<bridge::Counters>,
    exits: zenoh::pubsub::Publisher<'static>,
}

/// Serves the station's orders while it lives; dropping it kills what is left.
pub struct Launcher {
    shared: Arc<Shared>,
    _queryable: zenoh::query::Queryable<()>,
}

impl Launcher {
    /// On every host but the first (whose processes the station runs itself).
    pub fn start(
        session: &zenoh::Session,
        hosts: &Hosts,
        (run_dir, config): (PathBuf, iceoryx2::config::Config),
        s: &FleetScenario,
    ) -> Result<Option<Self>, RunError> {
        let here = hosts.here;
        if here == 0 {
            return Ok(None);
        }
        let name = hosts.here_name();
        let seals = Seals::new(
            &hosts.run,
            (here, name),
            (&hosts.keys[0], &hosts.keys[here]),
        )?;
        let rkey = report_key(&hosts.run, name)?;
        let exits = bridge::link::declare_publisher(session, rkey)?;
        let shared = Arc::new(Shared {
            run_dir,
            config,
            s: s.clone(),
            here,
            seals,
            table: Mutex::new(Table::default()),
            changed: Condvar::new(),
            orders: Mutex::new(bridge::Counters::default()),
            exits,
        });
        let reaper = shared.clone();
        std::thread::Builder::new()
            .name("reaper".into())
            .spawn(move || reaper.reap_forever())
            .map_err(RunError::io("starting the agent's reaper thread"))?;
        // One thread carries out every order, for as long as the agent lives: an order may
        // wait for the kernel, which Zenoh's receive thread must not, and a child's
        // PR_SET_PDEATHSIG fires when the thread that forked it ends, not the process.
        let (orders, inbox) = std::sync::mpsc::channel::<zenoh::query::Query>();
        let serving = shared.clone();
        std::thread::Builder::new()
            .name("orders".into())
            .spawn(move || {
                for query in inbox {
                    serving.answer(query);
                }
            })
            .map_err(RunError::io("starting the agent's order thread"))?;
        let key = order_key(&hosts.run, name)?;
        let orders = std::sync::Mutex::new(orders);
        let q = session
            .declare_queryable(key.clone())
            .callback(move |query| {
                if let Ok(tx) = orders.lock() {
                    let _ = tx.send(query);
                }
            })
            .wait();
        let queryable = zctx(q, || format!("declaring {key}"))?;
        Ok(Some(Launcher {
            shared,
            _queryable: queryable,
        }))
    }
}

impl Launcher {
    /// What came on the host's order key: `forwarded` carried out, the rest refused unopened.
    pub fn counters(&self) -> bridge::Counters {
        self.shared.orders.lock().map(|c| *c).unwrap_or_default()
    }
}

impl Drop for Launcher {
    fn drop(&mut self) {
        let pids: Vec<u32> = self.shared.lock().live.keys().copied().collect();
        for pid in &pids {
            signal(*pid, libc::SIGCONT);
            signal(*pid, libc::SIGKILL);
        }
        let deadline = Instant::now() + SETTLE;
        let mut t = self.shared.lock();
        while !t.live.is_empty() && Instant::now() < deadline {
            t = match self
                .shared
                .changed
                .wait_timeout(t, Duration::from_millis(100))
            {
                Ok((t, _)) => t,
                Err(_) => return,
            };
        }
    }
}

/// Signals `pid`'s process group (each child leads its own).
fn signal(pid: u32, sig: i32) {
    // SAFETY: kill has no memory effects.
    unsafe { libc::kill(-(pid as i32), sig) };
}

fn refused(o: &ExecOrder, why: &str) -> ProcessReport {
    tracing::warn!(order = ?o, why, "order refused");
    ProcessReport {
        id: o.id,
        kind: process_report::REFUSED,
        member: o.member,
        ..Default::default()
    }
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Table> {
        self.table.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn answer(&self, query: zenoh::query::Query) {
        let Some(payload) = query.payload() else {
            return;
        };
        let order = match self
            .seals
            .order_opener
            .open::<ExecOrder>(&payload.to_bytes())
        {
            Ok(o) => o,
            Err(e) => {
                tracing::warn!(error = %e, "an order refused");
                self.tally(|c| bridge::Count::count(c, e.dropped()));
                return;
            }
        };
        self.tally(|c| c.forwarded += 1);
        let report = self.carry_out(&order);
        let bytes = self.seals.reports.seal(&report);
        if let Err(e) = query.reply(query.key_expr().clone(), bytes).wait() {
            tracing::warn!(error = %e, "answering an order");
        }
    }

    fn tally(&self, f: impl FnOnce(&mut bridge::Counters)) {
        if let Ok(mut c) = self.orders.lock() {
            f(&mut c);
        }
    }

    /// The member's pid, if it is a process of this host and alive.
    fn pid_of(&self, member: u32) -> Option<u32> {
        let t = self.lock();
        t.live
            .iter()
            .find(|(_, l)| l.member == member)
            .map(|(pid, _)| *pid)
    }

    fn carry_out(&self, o: &ExecOrder) -> ProcessReport {
        let members = 2 + self.s.robot_count();
        let id = ProcessId::of_member_index(o.member as usize);
        if o.member as usize >= members || self.s.host_index_of(id) != Some(self.here) {
            return refused(o, "not a process of this host");
        }
        if o.op == exec_op::LAUNCH {
            return match self.launch(o, id) {
                Ok(r) => r,
                Err(e) => refused(o, &e.to_string()),
            };
        }
        let Some(pid) = self.pid_of(o.member) else {
            return refused(o, "not running");
        };
        let report = |kind| ProcessReport {
            id: o.id,
            kind,
            member: o.member,
            pid,
            ..Default::default()
        };
        match o.op {
            exec_op::SIGNAL => {
                signal(pid, o.signal);
                report(process_report::SIGNALLED)
            }
            exec_op::KILL => {
                signal(pid, libc::SIGCONT);
                signal(pid, libc::SIGKILL);
                self.exit_of(o, pid)
            }
            exec_op::STOP => {
                signal(pid, libc::SIGSTOP);
                match settle(pid, libc::WSTOPPED) {
                    true => report(process_report::STOPPED),
                    false => self.exit_of(o, pid),
                }
            }
            _ => {
                signal(pid, libc::SIGCONT);
                match settle(pid, libc::WCONTINUED) {
                    true => report(process_report::CONTINUED),
                    false => self.exit_of(o, pid),
                }
            }
        }
    }

    fn launch(&self, o: &ExecOrder, id: ProcessId) -> Result<ProcessReport, RunError> {
        if self.pid_of(o.member).is_some() {
            return Err(RunError::ChildFailed(format!("{id} is already running")));
        }
        let (binary, args) = launch::member_command(id, &self.run_dir);
        let exe = launch::bin_dir()?.join(binary);
        let how = Confine {
            cpus: (o.cpus != 0).then(|| launch::cpus_of_mask(o.cpus)),
            batch: o.batch == 1,
        };
        let log = launch::log_path(&self.run_dir, &id.to_string());
        let mut t = self.lock();
        let pid = launch::spawn(&exe, &args, &log, &how)?.id();
        t.live.insert(
            pid,
            Live {
                member: o.member,
                started: Instant::now(),
            },
        );
        drop(t);
        self.changed.notify_all();
        let cpus = common::placement::affinity_of(pid as i32).unwrap_or_default();
        tracing::info!(process = %id, pid, "launched");
        Ok(ProcessReport {
            id: o.id,
            kind: process_report::LAUNCHED,
            member: o.member,
            pid,
            cpus: launch::cpu_mask(&cpus),
            ..Default::default()
        })
    }

    /// Waits until the reaper has reaped `pid`, and answers `o` with its exit.
    fn exit_of(&self, o: &ExecOrder, pid: u32) -> ProcessReport {
        let deadline = Instant::now() + SETTLE;
        let mut t = self.lock();
        loop {
            if let Some(r) = t.done.remove(&pid) {
                return ProcessReport { id: o.id, ..r };
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                drop(t);
                return refused(o, "not reaped in time");
            }
            t = match self.changed.wait_timeout(t, left) {
                Ok((t, _)) => t,
                Err(p) => p.into_inner().0,
            };
        }
    }

    /// Reaps every child as it exits, for as long as the agent lives.
    fn reap_forever(&self) {
        loop {
            let Some(pid) = self.next_exit() else {
                return;
            };
            let last_cpu = launch::last_cpu(pid);
            // Under the lock: a child launched and gone at once is in `live` before it is
            // reaped (`launch` holds the lock from fork to insert).
            let mut t = self.lock();
            let Some((status, used)) = launch::reap(pid, false) else {
                continue;
            };
            let Some(live) = t.live.remove(&pid) else {
                continue;
            };
            use std::os::unix::process::ExitStatusExt;
            let report = ProcessReport {
                id: 0,
                kind: process_report::EXITED,
                member: live.member,
                pid,
                status: status.into_raw(),
                last_cpu: last_cpu.map_or(-1, |c| c as i32),
                _pad: 0,
                cpu_seconds: used.cpu_seconds,
                wall_seconds: live.started.elapsed().as_secs_f64(),
                peak_rss_kib: used.peak_rss_kib,
                voluntary_switches: used.voluntary_switches,
                involuntary_switches: used.involuntary_switches,
                cpus: 0,
            };
            // Before anyone hears of the exit: a restart must find the old ports gone.
            common::domain::cleanup_dead_nodes(&self.config);
            t.done.insert(pid, report);
            drop(t);
            self.changed.notify_all();
            tracing::info!(pid, status = %status, "a process of this host exited");
            if let Err(e) = self.exits.put(self.seals.reports.seal(&report)).wait() {
                tracing::warn!(error = %e, "putting an exit report");
            }
        }
    }

    /// Blocks until a child has exited (leaving it unreaped), or until there is a child to wait
    /// for. None when waiting fails for another reason than having no child.
    fn next_exit(&self) -> Option<u32> {
        loop {
            // SAFETY: siginfo_t is plain data that waitid fills in; WNOWAIT leaves it unreaped.
            let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
            let r =
                unsafe { libc::waitid(libc::P_ALL, 0, &mut info, libc::WEXITED | libc::WNOWAIT) };
            if r == 0 {
                // SAFETY: waitid filled in a child's siginfo.
                return Some(unsafe { info.si_pid() } as u32);
            }
            match std::io::Error::last_os_error().raw_os_error() {
                Some(libc::EINTR) => continue,
                Some(libc::ECHILD) => {
                    let t = self.lock();
                    let _unused = self.changed.wait_while(t, |t| t.live.is_empty());
                }
                _ => return None,
            }
        }
    }
}

/// Waits until the kernel reports `pid` in the state `flag` asks for (WSTOPPED, WCONTINUED);
/// false when it exited instead.
fn settle(pid: u32, flag: i32) -> bool {
    loop {
        // SAFETY: as in `next_exit`.
        let mut info: libc::siginfo_t = unsafe { std::mem::zeroed() };
        let r = unsafe {
            libc::waitid(
                libc::P_PID,
                pid,
                &mut info,
                flag | libc::WEXITED | libc::WNOWAIT,
            )
        };
        if r != 0 {
            if std::io::Error::last_os_error().raw_os_error() == Some(libc::EINTR) {
                continue;
            }
            return false;
        }
        match info.si_code {
            libc::CLD_STOPPED | libc::CLD_CONTINUED | libc::CLD_TRAPPED => {
                // Consumes the state change, so that the next order does not see it again.
                // SAFETY: as above.
                unsafe { libc::waitid(libc::P_PID, pid, &mut info, flag | libc::WNOHANG) };
                return true;
            }
            _ => return false,
        }
    }
}
