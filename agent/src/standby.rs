//! An agent on a real host (docs/hosts.md, "Real hosts"): `ringleader agent --name NAME
//! --connect EP` stands by for a station, takes a run when invited (`bridge::join`), runs the
//! host's agent for it as a child (`ringleader agent --run … --host …`, as on an emulated
//! host), sends back what the host wrote, removes it, and stands by again.

use bridge::join::{self, Answer, Files, Finish, FleetKey, Invitation};
use bridge::{zctx, HostKey, RunKeys};
use common::ipc;
use common::process::{files, RunError};
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;
use zenoh::query::Query;
use zenoh::Wait;

#[derive(Debug, Clone)]
pub struct StandbyOptions {
    pub name: String,
    /// The station's endpoints (its first host's agent listens there during a run).
    pub connect: Vec<String>,
    pub fleet_key: FleetKey,
    /// Where this host keeps a run's folder while it runs.
    pub work: PathBuf,
}

/// How long the host's agent has to end, once asked, before it is killed.
const END_GRACE: Duration = Duration::from_secs(10);
/// The largest file sent back (a log beyond it is cut to its last bytes).
const FILE_CAP: usize = 16 << 20;

enum Event {
    Invite(Query),
    Finish(Query),
    /// The run's first host's agent withdrew its token: the station's side of the run is gone,
    /// or the link to it broke.
    BaseGone(String),
    /// Its token is back: the link came back.
    BaseBack(String),
}

/// How long a run whose first host is gone is kept, in case its link comes back.
const LINK_GRACE: Duration = Duration::from_secs(15);

/// The run this host is taking part in.
struct Job {
    run: RunKeys,
    dir: PathBuf,
    pid: u32,
    /// Set by the waiting thread once the host's agent has been reaped.
    exit: Arc<(Mutex<Option<std::process::ExitStatus>>, Condvar)>,
    first_key: HostKey,
    own_key: HostKey,
    _finish: zenoh::query::Queryable<()>,
    _base: zenoh::pubsub::Subscriber<()>,
}

pub fn standby(o: &StandbyOptions) -> Result<(), RunError> {
    // Orphans of a killed agent come here and are reaped, so nothing of a run outlives it.
    // SAFETY: prctl with an integer argument has no memory effects.
    unsafe { libc::prctl(libc::PR_SET_CHILD_SUBREAPER, 1) };
    let ke = join::standby_key(&o.name)?;
    let connect = o
        .connect
        .iter()
        .map(|e| bridge::config::endpoint(e))
        .collect::<Result<Vec<_>, _>>()?;
    let session = zctx(zenoh::open(bridge::config(&[], &connect)?).wait(), || {
        format!("opening the Zenoh session to {}", o.connect.join(", "))
    })?;
    sweep(o);
    let (tx, rx) = mpsc::channel();
    let to = tx.clone();
    let _queryable = zctx(
        session
            .declare_queryable(ke.clone())
            .callback(move |q| {
                let _ = to.send(Event::Invite(q));
            })
            .wait(),
        || format!("declaring {ke}"),
    )?;
    let _token = zctx(
        session.liveliness().declare_token(ke.clone()).wait(),
        || format!("declaring the liveliness token {ke}"),
    )?;
    tracing::info!(host = %o.name, station = %o.connect.join(", "), "standing by");
    eprintln!(
        "ringleader agent {}: standing by for a station at {}",
        o.name,
        o.connect.join(", ")
    );
    let mut job: Option<Job> = None;
    // When the run whose first host went is given up, unless its link comes back first.
    let mut give_up: Option<std::time::Instant> = None;
    while !ipc::termination_requested() {
        if give_up.is_some_and(|t| std::time::Instant::now() >= t) {
            give_up = None;
            if let Some(j) = job.take() {
                tracing::warn!(run = %j.run.run_id(), "the run's first host did not come back; ending this host's part");
                end(o, &j, false);
                remove_dir(&j.dir);
            }
        }
        // Woken by Zenoh's callbacks; the timeout only lets a SIGTERM or the grace end it.
        let ev = match rx.recv_timeout(Duration::from_millis(500)) {
            Ok(ev) => ev,
            Err(mpsc::RecvTimeoutError::Timeout) => continue,
            Err(mpsc::RecvTimeoutError::Disconnected) => break,
        };
        let ours = |run: &str| job.as_ref().is_some_and(|j| j.run.run_id() == run);
        match ev {
            Event::Invite(q) => on_invite(o, &session, &q, &mut job, &tx),
            Event::Finish(q) => on_finish(o, &q, &mut job),
            Event::BaseGone(run) if ours(&run) => {
                tracing::warn!(%run, "the run's first host is gone; waiting {} s for it", LINK_GRACE.as_secs());
                give_up = Some(std::time::Instant::now() + LINK_GRACE);
            }
            Event::BaseBack(run) if ours(&run) && give_up.is_some() => {
                tracing::info!(%run, "the run's first host is back");
                give_up = None;
            }
            Event::BaseGone(_) | Event::BaseBack(_) => {}
        }
    }
    if let Some(j) = job.take() {
        end(o, &j, false);
        remove_dir(&j.dir);
    }
    Ok(())
}

fn on_invite(
    o: &StandbyOptions,
    session: &zenoh::Session,
    q: &Query,
    job: &mut Option<Job>,
    tx: &mpsc::Sender<Event>,
) {
    let ke = q.key_expr().as_str().to_string();
    let bytes = q
        .payload()
        .map(|p| p.to_bytes().to_vec())
        .unwrap_or_default();
    let inv: Invitation = match join::open(o.fleet_key.key(), &ke, &bytes) {
        Ok(i) => i,
        Err(e) => {
            tracing::warn!(error = %e, "an invitation refused (another fleet key?)");
            return;
        }
    };
    let refused = match job {
        Some(j) => Some(format!(
            "host {} is busy with run {}",
            o.name,
            j.run.run_id()
        )),
        None => version_refusal(&o.name, &inv).or_else(|| match take_run(o, session, &inv, tx) {
            Ok(j) => {
                *job = Some(j);
                None
            }
            Err(e) => Some(format!(
                "host {} could not take run {}: {}",
                o.name,
                inv.run_id,
                common::process::chain(&e)
            )),
        }),
    };
    if let Some(why) = &refused {
        tracing::error!("{why}");
    } else {
        tracing::info!(run = %inv.run_id, "run taken");
    }
    let answer = Answer {
        ringleader: join::RINGLEADER.into(),
        refused,
    };
    if let Err(e) = join::reply(q, o.fleet_key.key(), &answer) {
        tracing::warn!(error = %e, "the answer to an invitation not sent");
    }
}

/// Why host `name` refuses `inv` for its versions: both sides of a run must run the same
/// ringleader and wire version.
fn version_refusal(name: &str, inv: &Invitation) -> Option<String> {
    (inv.ringleader != join::RINGLEADER || inv.wire != bridge::wire::VERSION).then(|| {
        format!(
            "host {name} runs ringleader {} (wire {}), the station {} (wire {})",
            join::RINGLEADER,
            bridge::wire::VERSION,
            inv.ringleader,
            inv.wire
        )
    })
}

/// Fetches the run's files, writes the host's run folder and starts the host's agent.
fn take_run(
    o: &StandbyOptions,
    session: &zenoh::Session,
    inv: &Invitation,
    tx: &mpsc::Sender<Event>,
) -> Result<Job, RunError> {
    let run = RunKeys::new(&inv.run_id)?;
    let first_key = o.fleet_key.host_key(&inv.run_id, &inv.first);
    let own_key = o.fleet_key.host_key(&inv.run_id, &o.name);
    let handed: Files = join::ask(
        session,
        &join::handover_key(&run, &o.name)?,
        vec![],
        &first_key,
        Duration::from_secs(10),
    )?;
    let dir = o.work.join(&inv.run_id);
    write_run_folder(o, &dir, inv, &handed)?;
    let child = start_agent(o, &dir, inv.timeout)?;
    let pid = child.id();
    let exit = Arc::new((Mutex::new(None), Condvar::new()));
    wait_in_thread(child, exit.clone());
    let fin = tx.clone();
    let fkey = join::finish_key(&run, &o.name)?;
    let finish = session
        .declare_queryable(fkey.clone())
        .callback(move |q| {
            let _ = fin.send(Event::Finish(q));
        })
        .wait();
    let finish = zctx(finish, || format!("declaring {fkey}"))?;
    let gone = tx.clone();
    let id = inv.run_id.clone();
    let bkey = run.service(&format!("agents/{}", inv.first))?;
    let base = session
        .liveliness()
        .declare_subscriber(bkey.clone())
        .callback(move |s| {
            let _ = gone.send(match s.kind() {
                zenoh::sample::SampleKind::Delete => Event::BaseGone(id.clone()),
                zenoh::sample::SampleKind::Put => Event::BaseBack(id.clone()),
            });
        })
        .wait();
    let base = zctx(base, || format!("watching {bkey}"))?;
    Ok(Job {
        run,
        dir,
        pid,
        exit,
        first_key,
        own_key,
        _finish: finish,
        _base: base,
    })
}

/// The run folder of this host: the handed files (only those a host needs) and the run's host
/// keys, derived here from the fleet key.
fn write_run_folder(
    o: &StandbyOptions,
    dir: &Path,
    inv: &Invitation,
    handed: &Files,
) -> Result<(), RunError> {
    if dir.exists() {
        return Err(RunError::Usage(format!(
            "{} exists already: a run id seen before",
            dir.display()
        )));
    }
    let allowed = [
        files::FLEET_SCENARIO.to_string(),
        "config/iceoryx2.toml".into(),
        format!("config/iceoryx2-{}.toml", o.name),
    ];
    for (path, bytes) in &handed.files {
        if !allowed.contains(path) {
            return Err(RunError::Usage(format!(
                "the station handed over {path:?}, not a file of a host's run folder"
            )));
        }
        let to = dir.join(path);
        if let Some(parent) = to.parent() {
            std::fs::create_dir_all(parent)
                .map_err(RunError::io(format!("creating {}", parent.display())))?;
        }
        std::fs::write(&to, bytes).map_err(RunError::io(format!("writing {}", to.display())))?;
    }
    let s = common::scenario::FleetScenario::load_fleet(&dir.join(files::FLEET_SCENARIO))?;
    if !s.hosts.iter().any(|h| h.name == o.name) {
        return Err(RunError::Usage(format!(
            "the run's scenario has no host {}",
            o.name
        )));
    }
    common::run_folder::write_host_keys(dir, s.hosts.iter().map(|h| h.name.as_str()), |h| {
        *o.fleet_key.host_key(&inv.run_id, h).bytes()
    })?;
    std::fs::create_dir_all(dir.join(files::LOGS))
        .map_err(RunError::io(format!("creating {}/logs", dir.display())))
}

fn start_agent(
    o: &StandbyOptions,
    dir: &Path,
    timeout: f64,
) -> Result<std::process::Child, RunError> {
    let exe = std::env::current_exe().map_err(RunError::io("locating the ringleader binary"))?;
    let mut args = common::launch::agent_args(dir, &o.name, timeout);
    for c in &o.connect {
        args.extend(["--connect".to_string(), c.clone()]);
    }
    let log = common::launch::log_path(dir, &format!("agent-{}", o.name));
    common::launch::spawn(&exe, &args, &log, &Default::default())
}

fn wait_in_thread(
    mut child: std::process::Child,
    exit: Arc<(Mutex<Option<std::process::ExitStatus>>, Condvar)>,
) {
    std::thread::spawn(move || {
        let status = child.wait().ok();
        let (lock, cv) = &*exit;
        if let Ok(mut e) = lock.lock() {
            *e = status;
            cv.notify_all();
        }
    });
}

fn on_finish(o: &StandbyOptions, q: &Query, job: &mut Option<Job>) {
    let Some(j) = job.as_ref() else { return };
    let ke = q.key_expr().as_str().to_string();
    let bytes = q
        .payload()
        .map(|p| p.to_bytes().to_vec())
        .unwrap_or_default();
    let finish: Finish = match join::open(&j.first_key, &ke, &bytes) {
        Ok(f) => f,
        Err(e) => {
            tracing::warn!(error = %e, "a finish order refused");
            return;
        }
    };
    end(o, j, finish.kill);
    let files = if finish.kill {
        Files::default()
    } else {
        collect(&j.dir, &o.name)
    };
    if let Err(e) = join::reply(q, &j.own_key, &files) {
        tracing::warn!(error = %e, "the run's files not sent back");
    }
    if !finish.kill {
        tracing::info!(run = %j.run.run_id(), files = files.files.len(), "run finished and sent back");
        if let Some(j) = job.take() {
            remove_dir(&j.dir);
        }
    }
}

/// Ends the host's agent (SIGKILL with `kill`, else SIGTERM and SIGKILL after `END_GRACE`),
/// reaps every process of the run that was orphaned here, and removes the host's iceoryx2 files.
fn end(o: &StandbyOptions, j: &Job, kill: bool) {
    let (lock, cv) = &*j.exit;
    let signal = |sig| {
        let done = lock.lock().map(|e| e.is_some()).unwrap_or(true);
        if !done {
            // SAFETY: signals our own child, not yet reaped (its pid is still ours).
            unsafe { libc::kill(j.pid as i32, sig) };
        }
    };
    signal(if kill { libc::SIGKILL } else { libc::SIGTERM });
    let wait = |d| {
        lock.lock()
            .ok()
            .and_then(|g| cv.wait_timeout_while(g, d, |e| e.is_none()).ok())
            .is_some_and(|(g, _)| g.is_some())
    };
    if !wait(END_GRACE) {
        tracing::warn!(host = %o.name, "the host's agent did not end in time; killed");
        signal(libc::SIGKILL);
        wait(Duration::from_secs(5));
    }
    reap_orphans(Duration::from_secs(5));
    crate::remove_host_domain(&j.dir, &o.name);
}

/// Reaps children that came to this subreaper until there are none, or `within` has passed.
fn reap_orphans(within: Duration) {
    let deadline = std::time::Instant::now() + within;
    loop {
        let mut status = 0;
        // SAFETY: reaps any child of ours; the waiting thread's own child is reaped already.
        let r = unsafe { libc::waitpid(-1, &mut status, libc::WNOHANG) };
        if r > 0 {
            continue;
        }
        if r < 0 || std::time::Instant::now() >= deadline {
            return;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// What the host wrote that the station takes back.
fn collect(dir: &Path, host: &str) -> Files {
    let mut out = Files::default();
    for sub in [files::LOGS, "latency", files::BRIDGE_DIR] {
        let Ok(entries) = std::fs::read_dir(dir.join(sub)) else {
            continue;
        };
        for e in entries.flatten() {
            let path = format!("{sub}/{}", e.file_name().to_string_lossy());
            if !join::returnable(&path, host) {
                continue;
            }
            if let Ok(mut bytes) = std::fs::read(e.path()) {
                if bytes.len() > FILE_CAP {
                    bytes.drain(..bytes.len() - FILE_CAP);
                }
                out.files.push((path, bytes));
            }
        }
    }
    out.files.sort();
    out
}

/// Removes what a run left in the work folder when this agent was killed with it: the run's
/// iceoryx2 files on this host (once no process uses them) and its folder.
fn sweep(o: &StandbyOptions) {
    for e in std::fs::read_dir(&o.work).into_iter().flatten().flatten() {
        let dir = e.path();
        if dir.join(files::FLEET_SCENARIO).exists() {
            tracing::warn!(dir = %dir.display(), "removing what an earlier run left");
            crate::remove_host_domain(&dir, &o.name);
            remove_dir(&dir);
        }
    }
}

fn remove_dir(dir: &Path) {
    if let Err(e) = std::fs::remove_dir_all(dir) {
        tracing::warn!(dir = %dir.display(), error = %e, "the run folder not removed");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn invitation(ringleader: &str, wire: u16) -> Invitation {
        Invitation {
            ringleader: ringleader.into(),
            wire,
            run_id: "r1".into(),
            host: "shelf-a".into(),
            first: "base".into(),
            timeout: 30.0,
        }
    }

    #[test]
    fn another_version_on_the_other_side_is_refused_naming_both() {
        let same = invitation(join::RINGLEADER, bridge::wire::VERSION);
        assert_eq!(version_refusal("shelf-a", &same), None);
        let older = invitation("0.0.1", bridge::wire::VERSION);
        let why = version_refusal("shelf-a", &older).expect("refused");
        assert!(
            why.contains("0.0.1") && why.contains(join::RINGLEADER),
            "{why}"
        );
        let wire = invitation(join::RINGLEADER, bridge::wire::VERSION + 1);
        let why = version_refusal("shelf-a", &wire).expect("refused");
        assert!(
            why.contains(&format!("wire {}", bridge::wire::VERSION + 1)),
            "{why}"
        );
    }

    #[test]
    fn what_comes_back_is_the_hosts_logs_latency_and_report_only() {
        let dir = std::env::temp_dir().join(format!("rl-collect-{}", std::process::id()));
        for (path, text) in [
            ("logs/follower-1.log", "log"),
            ("latency/follower-1.json", "{}"),
            ("bridge/shelf-a.json", "{}"),
            ("bridge/base.json", "{}"),
            ("config/keys/base.key", "secret"),
            (files::FLEET_SCENARIO, "x"),
        ] {
            let p = dir.join(path);
            std::fs::create_dir_all(p.parent().expect("a folder")).expect("folder");
            std::fs::write(p, text).expect("write");
        }
        let got: Vec<String> = collect(&dir, "shelf-a")
            .files
            .into_iter()
            .map(|f| f.0)
            .collect();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(
            got,
            [
                "bridge/shelf-a.json",
                "latency/follower-1.json",
                "logs/follower-1.log"
            ]
        );
    }
}
