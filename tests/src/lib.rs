//! The end-to-end harness: unique run folders, the real binaries started as separate processes,
//! and everything they printed shown when an assertion fails. Also the independent
//! single-process implementation of the sampled-data loop (docs/design.md) that lockstep must equal.

pub mod reference;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicUsize, Ordering};

/// Where the release binaries are (`cargo build --release` puts them there).
pub fn bin_dir() -> PathBuf {
    if let Ok(d) = std::env::var("RINGLEADER_BIN_DIR") {
        return PathBuf::from(d);
    }
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../target/release");
    for b in ["ringleader", "plant", "tracker", "leader", "follower"] {
        assert!(
            dir.join(b).exists(),
            "{} is missing: build the workspace first with `cargo build --release`",
            dir.join(b).display()
        );
    }
    dir
}

/// The Python with the packages of `tests/requirements.txt` (`scripts/test` makes `.venv` and
/// sets `RINGLEADER_PYTHON`).
pub fn python() -> Command {
    let py = std::env::var("RINGLEADER_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|_| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python"));
    assert!(
        py.exists(),
        "{} is missing: run the tests with `scripts/test`, which installs tests/requirements.txt",
        py.display()
    );
    Command::new(py)
}

/// The iox2 CLI (`scripts/test` installs iceoryx2-cli 0.10.0 into `.tools/` and sets
/// `RINGLEADER_IOX2_DIR`). `iox2` finds its subcommands (`iox2-node` …) on PATH, so PATH starts
/// with that folder.
pub fn iox2() -> Command {
    let dir = std::env::var("RINGLEADER_IOX2_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|_| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.tools/bin"));
    assert!(
        dir.join("iox2").exists() && dir.join("iox2-node").exists(),
        "{} has no iox2: run the tests with `scripts/test`, which installs iceoryx2-cli",
        dir.display()
    );
    let path = std::env::var_os("PATH").unwrap_or_default();
    let mut paths = vec![dir.clone()];
    paths.extend(std::env::split_paths(&path));
    let mut c = Command::new(dir.join("iox2"));
    c.env(
        "PATH",
        std::env::join_paths(paths).expect("PATH entries without ':'"),
    );
    c
}

pub fn ringleader() -> Command {
    let mut c = Command::new(bin_dir().join("ringleader"));
    c.env("RUST_LOG", "warn");
    c
}

/// A fresh folder for one test, removed when the test passes.
pub struct TestDir {
    pub path: PathBuf,
    keep: bool,
}

impl TestDir {
    pub fn new(name: &str) -> Self {
        static N: AtomicUsize = AtomicUsize::new(0);
        let path = std::env::temp_dir().join(format!(
            "ringleader-tests/{name}-{}-{}",
            std::process::id(),
            N.fetch_add(1, Ordering::SeqCst)
        ));
        let _ = std::fs::remove_dir_all(&path);
        std::fs::create_dir_all(&path).expect("create test folder");
        TestDir { path, keep: false }
    }

    pub fn file(&self, name: &str, text: &str) -> PathBuf {
        let p = self.path.join(name);
        std::fs::write(&p, text).expect("write test file");
        p
    }

    pub fn run_dir(&self, name: &str) -> PathBuf {
        self.path.join(name)
    }
}

impl Drop for TestDir {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.keep = true;
            eprintln!("test folder kept for inspection: {}", self.path.display());
        }
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// A finished command, printed whole when a check on it fails.
pub struct Ran {
    pub cmd: String,
    pub out: Output,
    pub run_dir: Option<PathBuf>,
}

impl Ran {
    pub fn stdout(&self) -> String {
        String::from_utf8_lossy(&self.out.stdout).to_string()
    }
    pub fn stderr(&self) -> String {
        String::from_utf8_lossy(&self.out.stderr).to_string()
    }
    pub fn describe(&self) -> String {
        let mut s = format!(
            "command: {}\nstatus: {}\n--- stdout\n{}\n--- stderr\n{}\n",
            self.cmd,
            self.out.status,
            self.stdout(),
            self.stderr()
        );
        if let Some(d) = &self.run_dir {
            if let Ok(rd) = std::fs::read_dir(d.join("logs")) {
                for e in rd.flatten() {
                    let text = std::fs::read_to_string(e.path()).unwrap_or_default();
                    let tail: Vec<&str> = text.lines().rev().take(15).collect();
                    s += &format!("--- {}\n", e.path().display());
                    for l in tail.iter().rev() {
                        s += l;
                        s.push('\n');
                    }
                }
            }
        }
        s
    }
    pub fn expect_success(self) -> Self {
        assert!(
            self.out.status.success(),
            "command failed\n{}",
            self.describe()
        );
        self
    }
    pub fn code(&self) -> Option<i32> {
        self.out.status.code()
    }
}

/// Every WARN and ERROR line of a run's process logs, named by log: what a failed comparison
/// prints, so that a CI log alone says which process saw what.
pub fn warnings(run_dir: &Path) -> String {
    let mut out = String::new();
    let Ok(rd) = std::fs::read_dir(run_dir.join("logs")) else {
        return out;
    };
    let mut logs: Vec<PathBuf> = rd.flatten().map(|e| e.path()).collect();
    logs.sort();
    for log in logs {
        let text = std::fs::read_to_string(&log).unwrap_or_default();
        let name = log.file_name().map(|n| n.to_string_lossy().to_string());
        for l in text
            .lines()
            .filter(|l| l.contains(" WARN ") || l.contains(" ERROR "))
            .take(20)
        {
            out += &format!("{}: {l}\n", name.as_deref().unwrap_or("?"));
        }
    }
    out
}

/// The first line where two texts differ, with its number, or None when they are equal.
pub fn first_difference(a: &str, b: &str) -> Option<String> {
    let (mut la, mut lb) = (a.lines(), b.lines());
    for n in 1.. {
        match (la.next(), lb.next()) {
            (None, None) => return None,
            (x, y) if x == y => continue,
            (x, y) => return Some(format!("line {n}:\n  {x:?}\n  {y:?}")),
        }
    }
    None
}

pub fn run_cmd(mut c: Command, run_dir: Option<&Path>) -> Ran {
    let cmd = format!("{c:?}");
    let out = c.output().expect("start ringleader");
    Ran {
        cmd,
        out,
        run_dir: run_dir.map(Path::to_path_buf),
    }
}

/// `ringleader run SCENARIO --out RUN --quiet ARGS…`.
pub fn run_scenario(scenario: &Path, run_dir: &Path, args: &[&str]) -> Ran {
    let mut c = ringleader();
    c.arg("run")
        .arg(scenario)
        .arg("--out")
        .arg(run_dir)
        .arg("--quiet")
        .args(args);
    run_cmd(c, Some(run_dir))
}

/// Starts `ringleader run SCENARIO --out RUN --quiet ARGS…` in the background, its output piped.
pub fn spawn_run(scenario: &Path, run_dir: &Path, args: &[&str]) -> std::process::Child {
    ringleader()
        .arg("run")
        .arg(scenario)
        .arg("--out")
        .arg(run_dir)
        .arg("--quiet")
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start ringleader")
}

/// The simulated time of the last logged step of a running run.
pub fn logged_until(run: &Path) -> f64 {
    let text = std::fs::read_to_string(run.join("trajectory.csv")).unwrap_or_default();
    text.lines()
        .rev()
        .find_map(|l| l.split(',').next()?.parse().ok())
        .unwrap_or(0.0)
}

pub fn wait_until_logged(run: &Path, t: f64) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while logged_until(run) < t {
        assert!(
            std::time::Instant::now() < deadline,
            "the run never reached {t} s"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// A process stopped with SIGSTOP, continued when dropped (also when a check panics, so that a
/// failing test leaves no frozen process behind).
pub struct Frozen(i32);

impl Frozen {
    pub fn new(pid: i32) -> Self {
        // SAFETY: signals a process of this test's own tree.
        unsafe { libc::kill(pid, libc::SIGSTOP) };
        Frozen(pid)
    }
}

impl Drop for Frozen {
    fn drop(&mut self) {
        // SAFETY: as above.
        unsafe { libc::kill(self.0, libc::SIGCONT) };
    }
}

/// Freezes process `pid` (SIGSTOP) for `secs` of wall time, then lets it go on: the simulated
/// times logged when it was frozen and when it was continued.
pub fn frozen_for(run: &Path, pid: i32, secs: u64) -> (f64, f64) {
    let frozen = Frozen::new(pid);
    let freeze = logged_until(run);
    std::thread::sleep(std::time::Duration::from_secs(secs));
    let resume = logged_until(run);
    drop(frozen);
    (freeze, resume)
}

/// Whether `child` exits within `limit` (it is not reaped).
pub fn exits_within(child: &mut std::process::Child, limit: std::time::Duration) -> bool {
    let deadline = std::time::Instant::now() + limit;
    while std::time::Instant::now() < deadline {
        if let Ok(Some(_)) = child.try_wait() {
            return true;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    false
}

/// Freezes `pid` (a host's agent) until `station`'s run has ended, then lets it go on, and
/// checks that the run ended in order without waiting on it: within 45 s, a liveness bound,
/// not a speed one (the runs that use it have 7 s left; an end that waits took minutes).
pub fn ends_while_frozen(mut station: std::process::Child, pid: i32) -> std::process::Output {
    let frozen = Frozen::new(pid);
    let ended = exits_within(&mut station, std::time::Duration::from_secs(45));
    drop(frozen);
    let out = station.wait_with_output().expect("the run ends");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(ended, "the run's end waited on the frozen host\n{err}");
    assert!(out.status.success(), "{err}");
    out
}

/// A robot's speed in one logged row (cm/s).
pub fn speed(r: &common::trajectory::Row) -> f64 {
    r.v[0].hypot(r.v[1])
}

/// Robot `r`'s distance from the leader (robot 0) at one logged step (cm).
pub fn rho(st: &[common::trajectory::Row], r: usize) -> f64 {
    (st[r].q[0] - st[0].q[0]).hypot(st[r].q[1] - st[0].q[1])
}

/// The logged steps with `from < t < to`.
pub fn steps(
    traj: &common::trajectory::Trajectory,
    from: f64,
    to: f64,
) -> impl DoubleEndedIterator<Item = &Vec<common::trajectory::Row>> {
    traj.steps
        .iter()
        .filter(move |st| st[0].t > from + 1e-9 && st[0].t < to - 1e-9)
}

/// The first logged time in `from < t < to` at which follower `r` is commanded (no waiting,
/// braking or down bit) and within `ring` of the leader: back after a fault.
pub fn back_in_ring(
    traj: &common::trajectory::Trajectory,
    r: usize,
    (from, to): (f64, f64),
    ring: &std::ops::RangeInclusive<f64>,
) -> Option<f64> {
    use common::messages::status::{BRAKING, PROCESS_DOWN, WAITING};
    steps(traj, from, to)
        .find(|st| {
            st[r].status & (BRAKING | WAITING | PROCESS_DOWN) == 0 && ring.contains(&rho(st, r))
        })
        .map(|st| st[0].t)
}

/// How long after avoidance last acted on a follower it may still be off the ring's band (s):
/// a generous bound on the region force's way back (in the runs seen, a follower was off the
/// band for one or two logged steps, always with a robot within R_d).
pub const AVOIDED_WITHIN: f64 = 2.0;

/// The distance from follower `r` to the nearest other follower (the leader sits at the
/// ring's centre, outside any follower's sensing range once the ring holds).
pub fn nearest_other(st: &[common::trajectory::Row], r: usize) -> f64 {
    st.iter()
        .skip(1)
        .filter(|o| o.robot != st[r].robot)
        .map(|o| (o.q[0] - st[r].q[0]).hypot(o.q[1] - st[r].q[1]))
        .fold(f64::INFINITY, f64::min)
}

/// The first logged step in `from < t < to` at which one of `robots` is more than `tol` off
/// the ring with no other follower within the sensing range R_d in the last
/// [`AVOIDED_WITHIN`] seconds, described. Followers ride the ring's edges, where the region
/// force starts; avoidance (eq. 9–10) may push one over an edge, as it should, and the region
/// force must bring it back. Nothing else may take it off.
pub fn strays_from_ring(
    traj: &common::trajectory::Trajectory,
    s: &common::scenario::Scenario,
    robots: &[usize],
    (from, to): (f64, f64),
    tol: f64,
) -> Option<String> {
    let band = s.ring.r_inner - tol..=s.ring.r_outer + tol;
    let mut near_since = vec![f64::NEG_INFINITY; robots.len()];
    for st in steps(traj, from, to) {
        let t = st[0].t;
        for (k, &r) in robots.iter().enumerate() {
            if nearest_other(st, r) < s.barrier.sensing_range {
                near_since[k] = t;
            }
            if !band.contains(&rho(st, r)) && t - near_since[k] > AVOIDED_WITHIN {
                return Some(format!(
                    "follower-{r} at {t} s is {} cm from the leader, outside [{}, {}] cm, with no \
                     robot within R_d = {} cm since {} s",
                    rho(st, r),
                    band.start(),
                    band.end(),
                    s.barrier.sensing_range,
                    near_since[k]
                ));
            }
        }
    }
    None
}

/// The host faults of a finished run: (host, action, origin) and each record.
pub fn host_faults(run: &Path) -> Vec<(String, String, String, serde_json::Value)> {
    summary(run)["host_faults"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|h| {
            let f = |k: &str| h[k].as_str().unwrap_or("").to_string();
            (f("host"), f("action"), f("origin"), h.clone())
        })
        .collect()
}

/// `[[faults]]` tables for a scenario, one per (at, target, action).
pub fn faults_toml(faults: &[(f64, &str, &str)]) -> String {
    faults
        .iter()
        .map(|(at, target, action)| {
            format!("\n[[faults]]\nat = {at:?}\ntarget = \"{target}\"\naction = \"{action}\"\n")
        })
        .collect()
}

/// The robots of shelf-a and shelf-b in the three-host preset.
pub const SHELF_A: [usize; 4] = [1, 2, 3, 4];
pub const SHELF_B: [usize; 4] = [5, 6, 7, 8];

/// A fleet key made by `ringleader keygen` in the test's folder, as `name`.
pub fn keygen(dir: &TestDir, name: &str) -> PathBuf {
    let key = dir.run_dir(name);
    let mut c = ringleader();
    c.args(["keygen", "--out"]).arg(&key);
    run_cmd(c, None).expect_success();
    key
}

/// What `host`'s agent carried (`bridge/<host>.json`).
pub fn bridge_report(run: &Path, host: &str) -> common::report::BridgeReport {
    let path = run.join(format!("bridge/{host}.json"));
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("{path:?}: {e}"))
}

/// The peers whose link `host`'s agent saw close, in order (`bridge/<host>.json`).
pub fn links_closed(run: &Path, host: &str) -> Vec<String> {
    let report = bridge_report(run, host);
    report.links_closed().map(|e| e.peer.clone()).collect()
}

/// What a realtime run whose shelf-a was frozen (its agent SIGSTOPped) from `freeze` to
/// `resume` s of simulated time must show: shelf-a cut off while frozen and healed after (an
/// unplanned partition and heal), `frozen` robots braked to rest while cut off and back in the
/// ring within 5 s of the heal, and `others` commanded at every logged step throughout.
/// `planned`: the actions of the scenario's faults the run must have recorded besides.
pub fn check_cut_off_while_frozen(
    run: &Path,
    (freeze, resume): (f64, f64),
    (frozen, others): (&[usize], &[usize]),
    planned: &[&str],
) {
    use common::messages::status::{BRAKING, PROCESS_DOWN, WAITING};
    let all = host_faults(run);
    let (faults, scheduled): (Vec<_>, Vec<_>) = all.iter().partition(|f| f.2 == "unplanned");
    let kinds: Vec<_> = faults.iter().map(|f| (&*f.0, &*f.1)).collect();
    assert_eq!(
        kinds,
        [("shelf-a", "partition"), ("shelf-a", "heal")],
        "{all:?}"
    );
    let actions: Vec<&str> = scheduled.iter().map(|f| &*f.1).collect();
    assert_eq!(actions, planned, "{all:?}");
    let at = |k: usize| faults[k].3["injected_at"].as_f64().unwrap_or(f64::NAN);
    let (cut, heal) = (at(0), at(1));
    assert!(
        cut > freeze && cut < resume,
        "frozen from {freeze} s to {resume} s, cut off at {cut} s"
    );
    assert!(
        heal > resume,
        "running again at {resume} s, healed at {heal} s"
    );
    let s = scenario_of_run(run);
    let traj = trajectory(run);
    let ring = s.ring.r_inner..=s.ring.r_outer;
    for st in steps(&traj, freeze, heal + 2.0) {
        for &r in others {
            assert_eq!(
                st[r].status & (BRAKING | WAITING | PROCESS_DOWN),
                0,
                "follower-{r} of shelf-b at {} s, shelf-a frozen from {freeze} s to {resume} s",
                st[0].t
            );
        }
    }
    for st in steps(&traj, freeze + s.plant.command_timeout + 0.15, resume) {
        for &r in frozen {
            assert_ne!(st[r].status & BRAKING, 0, "follower-{r} at {} s", st[0].t);
        }
    }
    let last = steps(&traj, freeze, resume)
        .next_back()
        .expect("steps while frozen");
    for &r in frozen {
        let v = speed(&last[r]);
        assert!(v < 0.5, "follower-{r} moves at {v} cm/s at {} s", last[0].t);
        let back = back_in_ring(&traj, r, (heal, f64::INFINITY), &ring);
        assert!(
            back.is_some_and(|t| t - heal <= 5.0),
            "follower-{r} back in the ring at {back:?}, healed at {heal} s"
        );
    }
}

pub fn summary(run_dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(run_dir.join("summary.json")).expect("summary.json exists");
    let sum: serde_json::Value = serde_json::from_str(&text).expect("summary.json is JSON");
    // The readers in the workspace (figures, bench) read it through the type: it must read back.
    if let Err(e) = serde_json::from_str::<common::report::Summary>(&text) {
        panic!("summary.json does not read back as common::report::Summary: {e}");
    }
    // Every test's run also checks this: the processes that end with the run, reaped before the
    // plant, are not faults (a race the station once lost at random).
    let end = sum["duration"].as_f64().unwrap_or(f64::INFINITY);
    for f in sum["faults"].as_array().into_iter().flatten() {
        let at_end = f["injected_at"].as_f64().is_some_and(|t| t >= end - 1e-9);
        assert!(
            !(f["origin"] == "unplanned" && at_end),
            "the run's own end was reported as a fault: {f}"
        );
    }
    sum
}

pub fn trajectory(run_dir: &Path) -> common::trajectory::Trajectory {
    common::trajectory::Trajectory::load(&run_dir.join("trajectory.csv"))
        .expect("trajectory.csv parses")
}

pub fn scenario_of_run(run_dir: &Path) -> common::scenario::Scenario {
    common::scenario::Scenario::load(
        &run_dir.join("scenario.resolved.toml"),
        &common::scenario::Overrides::default(),
    )
    .expect("resolved scenario is valid")
}

/// What a run may leave behind, and must not: live processes, shared memory, iceoryx2 files, on
/// every host's domain (`config/iceoryx2*.toml`).
pub fn leftovers(run_dir: &Path) -> Vec<String> {
    let mut left = domain_leftovers(&run_dir.join("config/iceoryx2.toml"));
    for e in std::fs::read_dir(run_dir.join("config"))
        .into_iter()
        .flatten()
        .flatten()
    {
        let n = e.file_name().to_string_lossy().to_string();
        if n.starts_with("iceoryx2-") && n.ends_with(".toml") {
            left.extend(domain_leftovers(&e.path()));
        }
    }
    left.extend(processes_of(run_dir));
    left.extend(network_namespaces_of(run_dir));
    if let Ok(text) = std::fs::read_to_string(run_dir.join("pids.json")) {
        let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_default();
        for p in v["processes"].as_array().into_iter().flatten() {
            if let Some(pid) = p["pid"].as_u64() {
                if process_alive(pid as i32) {
                    left.push(format!("process {} (pid {pid}) is alive", p["name"]));
                }
            }
        }
    }
    left
}

/// The network namespaces of the run's hosts (`ip netns`: `rl<run id>h<k>`) still named.
pub fn network_namespaces_of(run_dir: &Path) -> Vec<String> {
    let Ok(d) = common::domain::Domain::of_run(run_dir) else {
        return vec![];
    };
    let prefix = format!("rl{}h", d.id());
    std::fs::read_dir("/run/netns")
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .filter(|n| n.starts_with(&prefix))
        .map(|n| format!("network namespace {n} still exists"))
        .collect()
}

/// Whether this machine lets a run give each host a network namespace: root, with `ip`.
pub fn namespaces_allowed() -> bool {
    // SAFETY: geteuid has no preconditions.
    let root = unsafe { libc::geteuid() } == 0;
    root && std::process::Command::new("ip")
        .arg("-V")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// Live processes whose command line names `run_dir` (the fleet, the agents).
pub fn processes_of(run_dir: &Path) -> Vec<String> {
    let needle = run_dir.display().to_string();
    let mut out = vec![];
    for e in std::fs::read_dir("/proc").into_iter().flatten().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let cmdline = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        let args: Vec<String> = cmdline
            .split(|b| *b == 0)
            .map(|a| String::from_utf8_lossy(a).to_string())
            .collect();
        if args.contains(&needle) && process_alive(pid) {
            out.push(format!("process {pid} ({}) is alive", args.join(" ")));
        }
    }
    out
}

/// The shared memory and iceoryx2 root left of the domain that `config` describes.
fn domain_leftovers(config: &Path) -> Vec<String> {
    let mut left = vec![];
    let cfg = std::fs::read_to_string(config).unwrap_or_default();
    let field = |k: &str| {
        cfg.lines()
            .find(|l| l.starts_with(k))
            .and_then(|l| l.split('"').nth(1))
            .map(str::to_string)
    };
    if let Some(prefix) = field("prefix") {
        for e in std::fs::read_dir("/dev/shm")
            .into_iter()
            .flatten()
            .flatten()
        {
            let n = e.file_name().to_string_lossy().to_string();
            if n.starts_with(&prefix) {
                left.push(format!("/dev/shm/{n}"));
            }
        }
    } else {
        left.push(format!("no {} in the run folder", config.display()));
    }
    if let Some(root) = field("root-path") {
        if Path::new(&root).exists() {
            left.push(format!("iceoryx2 root {root} still exists"));
        }
    }
    left
}

/// Alive and not a zombie.
pub fn process_alive(pid: i32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => stat
            .rsplit(')')
            .next()
            .and_then(|rest| rest.split_whitespace().next())
            .is_some_and(|state| state != "Z" && state != "X"),
        Err(_) => false,
    }
}

pub fn assert_clean(run_dir: &Path) {
    let left = leftovers(run_dir);
    assert!(
        left.is_empty(),
        "the run left things behind:\n{}",
        left.join("\n")
    );
}

/// Largest |Δq| between two trajectories, row by row; panics if their shapes differ.
pub fn max_position_difference(
    a: &common::trajectory::Trajectory,
    b: &common::trajectory::Trajectory,
) -> f64 {
    assert_eq!(
        a.steps.len(),
        b.steps.len(),
        "different numbers of logged steps"
    );
    let mut worst: f64 = 0.0;
    for (sa, sb) in a.steps.iter().zip(&b.steps) {
        assert_eq!(sa.len(), sb.len());
        for (ra, rb) in sa.iter().zip(sb) {
            assert_eq!((ra.t, ra.robot), (rb.t, rb.robot));
            let d = ((ra.q[0] - rb.q[0]).powi(2) + (ra.q[1] - rb.q[1]).powi(2)).sqrt();
            worst = worst.max(d);
        }
    }
    worst
}

/// The three-host preset (scenarios/paper-simulation-3-hosts.toml) for `duration` simulated
/// seconds, its checks after settling from `settle_after`.
pub fn three_hosts(duration: f64, settle_after: f64) -> String {
    let s = set(
        &preset("paper-simulation-3-hosts.toml"),
        "",
        "duration",
        &format!("{duration:?}"),
    );
    set(&s, "summary", "settle_after", &format!("{settle_after:?}"))
}

/// Test scenarios derive from the shipped presets, with some lines replaced.
pub fn preset(name: &str) -> String {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name);
    std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

/// Replaces the value of `key` inside `[section]` (or at the top when section is "").
pub fn set(toml_text: &str, section: &str, key: &str, value: &str) -> String {
    let mut out = vec![];
    let mut current = String::new();
    let mut done = false;
    for line in toml_text.lines() {
        let t = line.trim_start();
        if t.starts_with('[') {
            if !done && current == section {
                out.push(format!("{key} = {value}"));
                done = true;
            }
            current = t
                .trim_matches(|c| c == '[' || c == ']')
                .split(']')
                .next()
                .unwrap_or("")
                .to_string();
        }
        let is_key = t.starts_with(&format!("{key} ")) || t.starts_with(&format!("{key}="));
        if !done && current == section && is_key {
            out.push(format!("{key} = {value}"));
            done = true;
            continue;
        }
        out.push(line.to_string());
    }
    if !done {
        if current != section {
            out.push(format!("[{section}]"));
        }
        out.push(format!("{key} = {value}"));
    }
    out.join("\n") + "\n"
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::trajectory::{Row, Trajectory};

    fn row(t: f64, robot: usize, q: [f64; 2]) -> Row {
        Row {
            t,
            robot,
            q,
            v: [0.0; 2],
            u: [0.0; 2],
            status: 0,
        }
    }

    /// The leader at the origin, follower 1 at `rho1(t)` on the x axis, follower 2 at `q2(t)`:
    /// only follower 1 is checked, follower 2 is its neighbour.
    fn run_of(rho1: impl Fn(f64) -> f64, q2: impl Fn(f64) -> [f64; 2]) -> Trajectory {
        let steps = (1..50)
            .map(|k| {
                let t = k as f64 * 0.1;
                vec![
                    row(t, 0, [0.0, 0.0]),
                    row(t, 1, [rho1(t), 0.0]),
                    row(t, 2, q2(t)),
                ]
            })
            .collect();
        Trajectory { steps }
    }

    fn preset_scenario() -> common::scenario::Scenario {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-simulation.toml");
        common::scenario::Scenario::load(&path, &Default::default()).expect("the preset loads")
    }

    /// Contract: off the ring by more than the tolerance is a stray unless another follower
    /// came within R_d in the last AVOIDED_WITHIN seconds; within the tolerance is none.
    #[test]
    fn a_follower_off_the_ring_strays_unless_avoidance_acted_on_it_lately() {
        let s = preset_scenario();
        assert_eq!((s.ring.r_inner, s.ring.r_outer), (20.0, 60.0));
        assert_eq!(s.barrier.sensing_range, 25.0);
        let dip = |from: f64| {
            move |t: f64| {
                if t >= from && t < from + 0.5 {
                    17.0
                } else {
                    30.0
                }
            }
        };
        let far = |_t: f64| [0.0, 100.0];
        let check = |traj: &Trajectory| strays_from_ring(traj, &s, &[1], (0.0, 5.0), 2.0);
        // Alone, 3 cm inside r₁ against a tolerance of 2: named, with where and when.
        let alone = check(&run_of(dip(1.0), far)).expect("a stray");
        assert!(alone.starts_with("follower-1 at 1 s is 17 cm"), "{alone}");
        // 1.5 cm inside: within the tolerance.
        assert_eq!(check(&run_of(|_| 18.5, far)), None);
        // Past r₂ as well.
        let out = check(&run_of(|t| if t > 2.0 { 62.5 } else { 30.0 }, far));
        assert!(
            out.as_ref().is_some_and(|w| w.contains("62.5 cm")),
            "{out:?}"
        );
        // Follower 2 at (0, 20), 26 cm from follower 1 at 17 cm: outside R_d = 25, a stray.
        assert!(check(&run_of(dip(1.0), |_| [0.0, 20.0])).is_some());
        // Follower 2 at (0, 10) while follower 1 dips: 19.7 cm apart, avoidance acts.
        let beside = |t: f64| if t < 1.6 { [0.0, 10.0] } else { [0.0, 100.0] };
        assert_eq!(check(&run_of(dip(1.0), beside)), None);
        // Follower 2 10 cm from follower 1 until 1 s, then gone: a dip 1.5 s later is still
        // avoidance's; one 2.5 s later is a stray.
        let left = |t: f64| if t < 1.05 { [30.0, 10.0] } else { [0.0, 100.0] };
        assert_eq!(check(&run_of(dip(2.5), left)), None);
        let late = check(&run_of(dip(3.5), left)).expect("a stray");
        assert!(late.contains("since 1 s"), "{late}");
        // Steps outside (from, to) are not looked at.
        let traj = run_of(dip(1.0), far);
        assert_eq!(strays_from_ring(&traj, &s, &[1], (2.0, 5.0), 2.0), None);
    }
}
