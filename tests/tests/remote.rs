//! End-to-end: hosts on "other machines" (docs/hosts.md, "Real hosts"): agents started by hand
//! with `ringleader agent --name NAME --connect EP`, each with a work folder of its own that
//! shares nothing with the station's run folder, take a run of `ringleader run --agents remote`
//! and hand back what their hosts wrote. Here the machines are this one; only Zenoh, the fleet
//! key and the folders they are given connect them.

use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::time::{Duration, Instant};
use tests::*;

/// An agent standing by, stopped (SIGTERM) when dropped.
struct Standby {
    child: Child,
    work: PathBuf,
}

impl Standby {
    fn start(dir: &TestDir, name: &str, port: u16, key: &Path) -> Self {
        Self::start_on(dir, name, &format!("tcp/127.0.0.1:{port}"), key, None)
    }

    /// Standing by for runs of the station at `connect`, on `machine` when given.
    fn start_on(
        dir: &TestDir,
        name: &str,
        connect: &str,
        key: &Path,
        machine: Option<&Machine>,
    ) -> Self {
        let work = dir.run_dir(&format!("work-{name}"));
        let mut c = match machine {
            Some(m) => m.command(&bin_dir().join("ringleader")),
            None => ringleader(),
        };
        let child = c
            .env("RUST_LOG", "warn")
            .args(["agent", "--name", name, "--connect", connect])
            .arg("--fleet-key")
            .arg(key)
            .arg("--work")
            .arg(&work)
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.run_dir(&format!("{name}.log"))).expect("a log"))
            .spawn()
            .expect("start an agent");
        Standby { child, work }
    }

    /// SIGTERM, and its exit status once it has ended (within 20 s).
    fn stop(&mut self) -> Option<std::process::ExitStatus> {
        // SAFETY: signals our own child.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        let deadline = Instant::now() + Duration::from_secs(20);
        while Instant::now() < deadline {
            if let Ok(Some(status)) = self.child.try_wait() {
                return Some(status);
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }
}

impl Drop for Standby {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// A machine of its own for a standing-by agent, as far as this one can be split: a network
/// namespace whose one link to this machine is a veth pair with an address at each end, and,
/// for what runs in it, a mount namespace with a private `/dev/shm`. Removed when dropped.
struct Machine {
    ns: String,
    /// The station's address on the link, which the agent connects to.
    station: String,
}

fn ip(args: &[&str]) {
    let out = std::process::Command::new("ip")
        .args(args)
        .output()
        .expect("ip runs");
    assert!(
        out.status.success(),
        "ip {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

impl Machine {
    /// Machine `k` (1 or 2) of this test process; None where namespaces are not allowed.
    fn new(k: u32) -> Option<Self> {
        if !namespaces_allowed() {
            return None;
        }
        let pid = std::process::id();
        // RFC 2544's network-testing block, by pid: parallel test runs take other links.
        let net = format!("198.{}.{}", 18 + (pid / 256) % 2, pid % 256);
        let m = Machine {
            ns: format!("rlt{pid}m{k}"),
            station: format!("{net}.{}", 4 * k + 1),
        };
        let (ns, out, inside) = (&m.ns, format!("{}o", m.ns), format!("{}i", m.ns));
        ip(&["netns", "add", ns]);
        ip(&["link", "add", &out, "type", "veth", "peer", "name", &inside]);
        ip(&["link", "set", &inside, "netns", ns]);
        ip(&["addr", "add", &format!("{}/30", m.station), "dev", &out]);
        ip(&["link", "set", &out, "up"]);
        let addr = format!("{net}.{}/30", 4 * k + 2);
        ip(&["-n", ns, "addr", "add", &addr, "dev", &inside]);
        ip(&["-n", ns, "link", "set", &inside, "up"]);
        ip(&["-n", ns, "link", "set", "lo", "up"]);
        Some(m)
    }

    /// `program` started on this machine.
    fn command(&self, program: &Path) -> std::process::Command {
        let mut c = std::process::Command::new("ip");
        c.args([
            "netns",
            "exec",
            &self.ns,
            "unshare",
            "--mount",
            "--propagation",
        ]);
        c.args(["private", "--", "sh", "-c"]);
        c.arg(r#"mount -t tmpfs tmpfs /dev/shm && exec "$@""#);
        c.arg("sh").arg(program);
        c
    }
}

impl Drop for Machine {
    fn drop(&mut self) {
        // The veth pair goes with the namespace.
        let _ = std::process::Command::new("ip")
            .args(["netns", "del", &self.ns])
            .status();
    }
}

/// The namespaces of this test process's machines still named.
fn machines_left() -> Vec<String> {
    let prefix = format!("rlt{}m", std::process::id());
    files_in(Path::new("/run/netns"))
        .into_iter()
        .filter(|n| n.starts_with(&prefix))
        .collect()
}

fn free_port() -> u16 {
    std::net::TcpListener::bind(("127.0.0.1", 0))
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

/// The fleet key, the station's port and the two shelves of the three-host preset standing by
/// with that key, as each machine of a fleet would be set up.
struct Shelves {
    key: PathBuf,
    port: u16,
    a: Standby,
    b: Standby,
}

impl Shelves {
    fn stand_by(dir: &TestDir) -> Self {
        let key = keygen(dir, "fleet.key");
        let port = free_port();
        let a = Standby::start(dir, "shelf-a", port, &key);
        let b = Standby::start(dir, "shelf-b", port, &key);
        Shelves { key, port, a, b }
    }
}

fn remote_args(port: u16, key: &Path) -> Vec<String> {
    vec![
        "--agents".into(),
        "remote".into(),
        "--listen".into(),
        format!("tcp/127.0.0.1:{port}"),
        "--fleet-key".into(),
        key.display().to_string(),
    ]
}

/// `f` with the station's arguments for a run on the standing-by agents, and `extra`.
fn with_remote_args<T>(port: u16, key: &Path, extra: &[&str], f: impl FnOnce(&[&str]) -> T) -> T {
    let mut args = remote_args(port, key);
    args.extend(extra.iter().map(|s| s.to_string()));
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    f(&args)
}

fn run_remote(scenario: &Path, run: &Path, port: u16, key: &Path, extra: &[&str]) -> Ran {
    with_remote_args(port, key, extra, |args| run_scenario(scenario, run, args))
}

/// As `run_remote`, without waiting for the run's end.
fn spawn_remote(scenario: &Path, run: &Path, port: u16, key: &Path, extra: &[&str]) -> Child {
    with_remote_args(port, key, extra, |args| spawn_run(scenario, run, args))
}

/// What makes a run of the station realtime.
const REALTIME: &[&str] = &["--clock", "realtime"];

/// The three-host preset with a partition of shelf-a from 2 to 5 s and a kill of shelf-b at 3 s.
fn with_host_faults() -> String {
    three_hosts(9.0, 1.0)
        + &faults_toml(&[
            (2.0, "host:shelf-a", "partition"),
            (3.0, "host:shelf-b", "kill"),
            (5.0, "host:shelf-a", "heal"),
        ])
}

fn files_in(dir: &Path) -> Vec<String> {
    std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().to_string())
        .collect()
}

/// Contract: two agents standing by take a lockstep run with host faults; the trajectory is
/// byte-identical to the same scenario over emulated hosts; what their hosts wrote (logs,
/// latency, the agents' reports) is in the station's run folder and nothing is left in theirs;
/// they take a second run; SIGTERM ends them; nothing is left anywhere.
#[test]
fn agents_standing_by_take_runs_and_hand_back_what_their_hosts_wrote() {
    let dir = TestDir::new("remote-runs");
    let Shelves {
        key,
        port,
        mut a,
        mut b,
    } = Shelves::stand_by(&dir);
    let scenario = dir.file("faults.toml", &with_host_faults());
    let (remote, emulated) = (dir.run_dir("remote"), dir.run_dir("emulated"));
    let ran = run_remote(&scenario, &remote, port, &key, &[]).expect_success();
    run_scenario(&scenario, &emulated, &[]).expect_success();
    let tr = std::fs::read(remote.join("trajectory.csv")).expect("the remote run's trajectory");
    let te = std::fs::read(emulated.join("trajectory.csv")).expect("the emulated run's");
    assert!(
        tr == te,
        "remote and emulated hosts differ\n{}",
        ran.describe()
    );
    // shelf-a holds followers 1–4, shelf-b (killed at 3 s) 5–8.
    for f in [
        "latency/follower-1.json",
        "latency/follower-4.json",
        "logs/follower-1.log",
        "logs/follower-8.log",
        "logs/agent-shelf-a.log",
        "logs/agent-shelf-b.log",
        "bridge/shelf-a.json",
        "bridge/base.json",
    ] {
        assert!(remote.join(f).exists(), "{f} did not come back");
    }
    assert!(
        !remote.join("bridge/shelf-b.json").exists(),
        "a killed host's agent wrote its report"
    );
    let shelf_a = bridge_report(&remote, "shelf-a");
    assert!(shelf_a.links.iter().any(|l| l.counters.forwarded > 0));
    let faults: Vec<String> = host_faults(&remote).into_iter().map(|f| f.1).collect();
    assert_eq!(faults, ["partition", "kill", "heal"]);
    // A partition cuts bundles, not Zenoh's link; the end of the run closes none.
    for run in [&remote, &emulated] {
        assert_eq!(links_closed(run, "base"), ["shelf-b"], "in {run:?}");
    }
    for s in [&a, &b] {
        assert_eq!(
            files_in(&s.work),
            Vec::<String>::new(),
            "left in {:?}",
            s.work
        );
    }
    // The same agents take the next run.
    let again = three_hosts(2.0, 1.0);
    let second = dir.run_dir("second");
    run_remote(&dir.file("again.toml", &again), &second, port, &key, &[]).expect_success();
    assert!(second.join("latency/follower-8.json").exists());
    for s in [&mut a, &mut b] {
        let status = s.stop();
        assert!(
            status.is_some_and(|st| st.success()),
            "a standing-by agent ended with {status:?}"
        );
    }
    for run in [&remote, &emulated, &second] {
        assert_clean(run);
    }
    for s in [&a, &b] {
        assert_eq!(files_in(&s.work), Vec::<String>::new());
    }
}

/// Contract: agents standing by on machines of their own (here each in a network namespace
/// whose one link to the station's is a veth pair, with a private `/dev/shm`), connecting to
/// the station at an address that is not loopback, the station listening on every address as
/// the README's steps have it, take a lockstep run with host faults: the trajectory is
/// byte-identical to the same scenario over emulated hosts, shelf-a's followers ran on its
/// machine, what the hosts wrote came back, the kill closed the only link that closed, and
/// nothing is left on any machine. Where namespaces are not allowed, the same on loopback.
#[test]
fn agents_on_machines_of_their_own_take_a_run() {
    let dir = TestDir::new("remote-machines");
    let key = keygen(&dir, "fleet.key");
    let port = free_port();
    let machines = [Machine::new(1), Machine::new(2)];
    let on = |name: &str, m: &Option<Machine>| {
        let at = m.as_ref().map_or("127.0.0.1", |m| &m.station);
        let connect = format!("tcp/{at}:{port}");
        Standby::start_on(&dir, name, &connect, &key, m.as_ref())
    };
    let (a, b) = (on("shelf-a", &machines[0]), on("shelf-b", &machines[1]));
    let scenario = dir.file("faults.toml", &with_host_faults());
    let (remote, emulated) = (dir.run_dir("remote"), dir.run_dir("emulated"));
    let listen = format!("tcp/0.0.0.0:{port}");
    let key_arg = key.display().to_string();
    let args = [
        "--agents",
        "remote",
        "--listen",
        &listen,
        "--fleet-key",
        &key_arg,
    ];
    let station = spawn_run(&scenario, &remote, &args);
    wait_until_running(&remote);
    if machines[0].is_some() {
        let ns = |pid: u32, kind: &str| std::fs::read_link(format!("/proc/{pid}/ns/{kind}")).ok();
        let follower_1 = pid_of(&remote, "follower-1");
        for kind in ["net", "mnt"] {
            let (f, agent) = (ns(follower_1, kind), ns(a.child.id(), kind));
            assert!(
                f.is_some() && f == agent,
                "{kind}: follower-1 {f:?}, shelf-a {agent:?}"
            );
            assert_ne!(
                f,
                ns(std::process::id(), kind),
                "{kind}: follower-1 is in ours"
            );
        }
    }
    let out = station.wait_with_output().expect("the run ends");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    run_scenario(&scenario, &emulated, &[]).expect_success();
    let tr = std::fs::read(remote.join("trajectory.csv")).expect("the remote run's trajectory");
    let te = std::fs::read(emulated.join("trajectory.csv")).expect("the emulated run's");
    assert!(tr == te, "remote and emulated hosts differ\n{err}");
    let faults: Vec<String> = host_faults(&remote).into_iter().map(|f| f.1).collect();
    assert_eq!(faults, ["partition", "kill", "heal"]);
    assert_eq!(links_closed(&remote, "base"), ["shelf-b"]);
    for f in [
        "latency/follower-1.json",
        "logs/follower-8.log",
        "bridge/shelf-a.json",
    ] {
        assert!(remote.join(f).exists(), "{f} did not come back");
    }
    for s in [&a, &b] {
        wait_until_empty(&s.work);
        let shm = PathBuf::from(format!("/proc/{}/root/dev/shm", s.child.id()));
        assert_eq!(files_in(&shm), Vec::<String>::new(), "left in {shm:?}");
    }
    drop((a, b, machines));
    assert_eq!(machines_left(), Vec::<String>::new());
    for run in [&remote, &emulated] {
        assert_clean(run);
    }
}

/// The pid of process `name` of a run, from `pids.json`.
fn pid_of(run: &Path, name: &str) -> u32 {
    let text = std::fs::read_to_string(run.join("pids.json")).expect("pids.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("pids.json is JSON");
    let p = v["processes"].as_array().into_iter().flatten();
    p.filter(|p| p["name"] == name)
        .find_map(|p| p["pid"].as_u64())
        .unwrap_or_else(|| panic!("no pid of {name} in {text}")) as u32
}

/// Contract: a host whose agent holds another fleet key, or has no agent at all, fails the
/// run within its timeout, naming the host; nothing started is left. A missing fleet key says
/// how to make one.
#[test]
fn a_foreign_or_missing_remote_agent_is_named() {
    let dir = TestDir::new("remote-refused");
    let key = keygen(&dir, "fleet.key");
    let other = keygen(&dir, "other.key");
    let port = free_port();
    let _a = Standby::start(&dir, "shelf-a", port, &key);
    let mut b = Standby::start(&dir, "shelf-b", port, &other);
    let scenario = dir.file("three.toml", &preset("paper-simulation-3-hosts.toml"));
    let foreign = dir.run_dir("foreign");
    let ran = run_remote(&scenario, &foreign, port, &key, &["--agents-timeout", "20"]);
    assert_eq!(ran.code(), Some(4), "{}", ran.describe());
    assert!(
        ran.stderr().contains("shelf-b") && ran.stderr().contains("fleet key"),
        "{}",
        ran.describe()
    );
    assert_clean(&foreign);
    b.stop();
    let missing = dir.run_dir("missing");
    let ran = run_remote(&scenario, &missing, port, &key, &["--agents-timeout", "2"]);
    assert_eq!(ran.code(), Some(4), "{}", ran.describe());
    assert!(
        ran.stderr()
            .contains("no agent stood by for host shelf-b within 2 s"),
        "{}",
        ran.describe()
    );
    assert!(!ran.stderr().contains("shelf-a"), "{}", ran.describe());
    assert_clean(&missing);
    let nokey = dir.run_dir("nokey");
    let ran = run_remote(&scenario, &nokey, port, &dir.run_dir("absent.key"), &[]);
    assert_eq!(ran.code(), Some(1), "{}", ran.describe());
    assert!(
        ran.stderr().contains("ringleader keygen"),
        "{}",
        ran.describe()
    );
    assert!(
        !nokey.exists(),
        "a run folder was made before the key was read"
    );
}

/// Waits until the run has logged simulated time (its fleet runs on every host).
fn wait_until_running(run: &Path) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while std::fs::read_to_string(run.join("trajectory.csv")).map_or(0, |t| t.lines().count()) < 50
    {
        assert!(Instant::now() < deadline, "{} never started", run.display());
        std::thread::sleep(Duration::from_millis(50));
    }
}

fn wait_until_empty(work: &Path) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while !files_in(work).is_empty() {
        assert!(
            Instant::now() < deadline,
            "{} still holds {:?}",
            work.display(),
            files_in(work)
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The three-host preset for `duration` simulated seconds, written to `name`.
fn preset_file(dir: &TestDir, name: &str, duration: f64) -> PathBuf {
    dir.file(name, &three_hosts(duration, 1.0))
}

/// Contract: a SIGKILLed station leaves nothing on the hosts that stood by: their agents see
/// its first host go, give it their grace, end their part, remove it; `clean` removes the
/// station's part. A host lost in a realtime run (its agent SIGKILLed) is a partition of it
/// that never heals: its robots come to rest, the others go on, the run ends; restarted, the agent
/// removes what its host had left. Nothing is left anywhere.
#[test]
fn a_killed_station_or_a_lost_host_leaves_nothing() {
    let dir = TestDir::new("remote-killed");
    let Shelves {
        key,
        port,
        a,
        mut b,
    } = Shelves::stand_by(&dir);
    let killed = dir.run_dir("killed");
    let long = preset_file(&dir, "long.toml", 60.0);
    let mut station = spawn_remote(&long, &killed, port, &key, REALTIME);
    wait_until_running(&killed);
    station.kill().expect("SIGKILL the station");
    station.wait().expect("the station is reaped");
    for s in [&a, &b] {
        wait_until_empty(&s.work);
    }
    let mut c = ringleader();
    c.args(["clean", "--run"]).arg(&killed);
    run_cmd(c, Some(&killed)).expect_success();
    assert_clean(&killed);
    // A host lost in a run.
    let lost = dir.run_dir("lost");
    let short = preset_file(&dir, "short.toml", 12.0);
    let station = spawn_remote(&short, &lost, port, &key, REALTIME);
    wait_until_running(&lost);
    b.child.kill().expect("SIGKILL shelf-b's agent");
    let out = station.wait_with_output().expect("the run ends");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let faults = host_faults(&lost);
    assert_eq!(faults.len(), 1, "{faults:?}");
    let (host, action, origin, record) = &faults[0];
    assert_eq!(
        (&**host, &**action, &**origin),
        ("shelf-b", "partition", "unplanned")
    );
    assert!(record["all_at_rest_at"].is_number(), "{record}");
    // Restarted, shelf-b's agent removes what its host left before it stands by.
    let b2 = Standby::start(&dir, "shelf-b", port, &key);
    wait_until_empty(&b2.work);
    wait_until_empty(&a.work);
    assert_clean(&lost);
}

/// The pid of the run agent a standing-by agent started (its only child while it runs one).
fn run_agent_of(standby: &Standby) -> i32 {
    let tasks = PathBuf::from(format!("/proc/{}/task", standby.child.id()));
    let children = || -> Vec<i32> {
        let entries = std::fs::read_dir(&tasks).into_iter().flatten().flatten();
        entries
            .filter_map(|t| std::fs::read_to_string(t.path().join("children")).ok())
            .flat_map(|c| {
                c.split_whitespace()
                    .filter_map(|p| p.parse().ok())
                    .collect::<Vec<_>>()
            })
            .collect()
    };
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        if let [pid] = children()[..] {
            return pid;
        }
        assert!(Instant::now() < deadline, "no run agent under the standby");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Contract: a host whose machine freezes (its agent SIGSTOPped: it reads nothing, sends
/// nothing, and its link gives no TCP reset) holds nobody else in a realtime run. The other
/// shelf's followers are commanded at every step throughout; the frozen host, which takes none
/// of its bundles, is an unplanned partition while it lasts: its robots brake and come to rest.
/// When it takes them again it is a heal, and its robots rejoin the ring within 5 s.
#[test]
fn a_frozen_host_holds_nobody_else_and_heals() {
    let dir = TestDir::new("remote-frozen");
    let Shelves { key, port, a, b } = Shelves::stand_by(&dir);
    let run = dir.run_dir("frozen");
    let scenario = preset_file(&dir, "frozen.toml", 20.0);
    let station = spawn_remote(&scenario, &run, port, &key, REALTIME);
    wait_until_logged(&run, 3.0);
    let (freeze, resume) = frozen_for(&run, run_agent_of(&a), 7);
    let out = station.wait_with_output().expect("the run ends");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    check_cut_off_while_frozen(&run, (freeze, resume), (&SHELF_A, &SHELF_B), &[]);
    drop((a, b));
    assert_clean(&run);
}

/// Contract: in lockstep, where every frame waits for every robot, a remote host that freezes
/// ends the run, naming it (exit 4), while it is still frozen: the first host's agent, held by
/// no put (its courier is), tells the station that the host takes nothing, rather than the run
/// going on without the host's robots (or, as before, without anybody's: the agent's own put
/// held every host's bundles and the run raced to its end, exit 0). Once the host runs again
/// and the agents are ended, nothing is left on any host.
#[test]
fn a_frozen_host_ends_a_lockstep_run_naming_it() {
    let dir = TestDir::new("remote-frozen-lockstep");
    let Shelves {
        key,
        port,
        mut a,
        mut b,
    } = Shelves::stand_by(&dir);
    let run = dir.run_dir("frozen");
    let scenario = preset_file(&dir, "frozen.toml", 120.0);
    let mut station = spawn_remote(&scenario, &run, port, &key, &[]);
    wait_until_logged(&run, 3.0);
    let frozen = Frozen::new(run_agent_of(&a));
    let ended = exits_within(&mut station, Duration::from_secs(60));
    drop(frozen);
    let out = station.wait_with_output().expect("the run ends");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(ended, "the run did not end while shelf-a was frozen\n{err}");
    assert_eq!(out.status.code(), Some(4), "{err}");
    assert!(err.contains("host shelf-a is lost"), "{err}");
    for s in [&mut a, &mut b] {
        let status = s.stop();
        assert!(status.is_some(), "a standing-by agent did not end");
        assert_eq!(
            files_in(&s.work),
            Vec::<String>::new(),
            "left in {:?}",
            s.work
        );
    }
    assert_clean(&run);
}

/// Contract: a host still frozen when a realtime run ends holds up neither the end nor what the
/// other hosts hand back: the station sends the lost host no orders (none would be answered)
/// and the first host's agent writes its report without waiting on it. Before, each of the
/// host's processes cost two orders of 10 s, and the first host's agent, waiting in an
/// undeclaration to the frozen peer, was SIGKILLed before it wrote its report.
#[test]
fn a_host_frozen_at_the_end_holds_up_nothing() {
    let dir = TestDir::new("remote-frozen-end");
    let Shelves {
        key,
        port,
        mut a,
        mut b,
    } = Shelves::stand_by(&dir);
    let run = dir.run_dir("frozen-end");
    let scenario = preset_file(&dir, "frozen-end.toml", 10.0);
    let station = spawn_remote(&scenario, &run, port, &key, REALTIME);
    wait_until_logged(&run, 3.0);
    let out = ends_while_frozen(station, run_agent_of(&a));
    let err = String::from_utf8_lossy(&out.stderr);
    let faults = host_faults(&run);
    assert_eq!(faults.len(), 1, "{faults:?}");
    assert_eq!(
        (&*faults[0].0, &*faults[0].1, &*faults[0].2),
        ("shelf-a", "partition", "unplanned")
    );
    for f in ["bridge/base.json", "bridge/shelf-b.json"] {
        assert!(run.join(f).exists(), "{f} did not come back\n{err}");
    }
    for s in [&mut a, &mut b] {
        assert!(s.stop().is_some(), "a standing-by agent did not end");
        assert_eq!(
            files_in(&s.work),
            Vec::<String>::new(),
            "left in {:?}",
            s.work
        );
    }
    assert_clean(&run);
}
