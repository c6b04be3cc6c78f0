//! End-to-end: a fleet over emulated hosts (docs/hosts.md): every host its own iceoryx2 domain
//! and its own agent, the hosts linked by Zenoh alone; checked from what the robots did and
//! from what each agent carried.

use std::path::{Path, PathBuf};
use tests::*;

/// The shipped three-host preset: paper-simulation.toml, then its `[[hosts]]`.
fn three_hosts() -> String {
    preset("paper-simulation-3-hosts.toml")
}

fn link<'a>(
    r: &'a common::report::BridgeReport,
    service: &str,
    direction: &str,
) -> &'a common::report::BridgeLink {
    r.links
        .iter()
        .find(|l| l.service == service && l.direction == direction)
        .unwrap_or_else(|| {
            panic!(
                "{}: no {direction} link of {service}: {:?}",
                r.host, r.links
            )
        })
}

/// Runs `one` (one host) and `split` (the same over hosts) in `dir` and asserts that their
/// trajectory.csv are byte-identical; returns the two run folders.
fn same_trajectory(dir: &TestDir, one: &str, split: &str) -> (PathBuf, PathBuf) {
    let (a, b) = (dir.run_dir("one"), dir.run_dir("split"));
    run_scenario(&dir.file("one.toml", one), &a, &[]).expect_success();
    run_scenario(&dir.file("split.toml", split), &b, &[]).expect_success();
    let ta = std::fs::read_to_string(a.join("trajectory.csv")).expect("one host's trajectory");
    let tb = std::fs::read_to_string(b.join("trajectory.csv")).expect("the split's trajectory");
    assert!(ta.len() > 1000);
    if let Some(d) = first_difference(&ta, &tb) {
        panic!(
            "over hosts and on one host differ at {d}\n--- one host\n{}--- over hosts\n{}",
            warnings(&a),
            warnings(&b)
        );
    }
    (a, b)
}

/// What a link refused, for any reason but a cut.
fn refused(l: &common::report::BridgeLink) -> u64 {
    let c = l.counters;
    c.dropped_size + c.dropped_version + c.dropped_nan + c.dropped_unknown_robot + c.dropped_foreign
}

#[test]
fn the_host_presets_are_paper_simulation_with_hosts() {
    let base = preset("paper-simulation.toml");
    for name in [
        "paper-simulation-3-hosts.toml",
        "paper-simulation-leader-apart.toml",
    ] {
        let split = preset(name);
        assert!(
            split.starts_with(&base),
            "{name} must begin with paper-simulation.toml unchanged"
        );
        assert!(split[base.len()..].contains("[[hosts]]"), "{name}");
    }
}

/// Contract: a lockstep run split over three hosts writes the same trajectory.csv, byte for
/// byte, as the same scenario on one host; every command of a remote robot crossed the bridge
/// and nothing was refused; nothing is left on any host.
#[test]
fn a_lockstep_fleet_across_three_hosts_is_byte_identical_to_one_host() {
    let dir = TestDir::new("hosts-lockstep");
    let one = set(&preset("paper-simulation.toml"), "", "duration", "20.0");
    let one = set(&one, "summary", "settle_after", "10.0");
    let split = set(&three_hosts(), "", "duration", "20.0");
    let split = set(&split, "summary", "settle_after", "10.0");
    let (a, b) = same_trajectory(&dir, &one, &split);
    let sum = summary(&b);
    let hosts: Vec<&str> = sum["hosts"]
        .as_array()
        .expect("summary.json has the hosts")
        .iter()
        .filter_map(|h| h["host"].as_str())
        .collect();
    assert_eq!(hosts, ["base", "shelf-a", "shelf-b"]);
    assert_eq!(summary(&a)["hosts"].as_array().map(Vec::len), Some(0));
    // Each host had a domain of its own.
    let prefixes: Vec<String> = [
        "iceoryx2.toml",
        "iceoryx2-shelf-a.toml",
        "iceoryx2-shelf-b.toml",
    ]
    .iter()
    .map(|f| std::fs::read_to_string(b.join("config").join(f)).expect(f))
    .collect();
    assert!(prefixes[0] != prefixes[1] && prefixes[1] != prefixes[2]);
    let frames = 20_000; // 20 s at the 1 kHz camera
    let base = bridge_report(&b, "base");
    for (host, robots) in [("shelf-a", 1..=4), ("shelf-b", 5..=8)] {
        let shelf = bridge_report(&b, host);
        for r in robots {
            let cmd = format!("robot/{r}/cmd");
            let sent = link(&shelf, &cmd, "out").counters;
            let got = base
                .links
                .iter()
                .find(|l| l.service == cmd && l.direction == "in" && l.peer == host)
                .unwrap_or_else(|| panic!("base has no inbound {cmd} from {host}"))
                .counters;
            assert_eq!(sent.forwarded, frames, "{host} {cmd}: {sent:?}");
            assert_eq!(got.forwarded, frames, "base {cmd}: {got:?}");
            let pose = link(&shelf, &format!("robot/{r}/pose"), "in").counters;
            assert_eq!(pose.forwarded, frames, "{host} robot/{r}/pose: {pose:?}");
        }
        let leader = link(&shelf, "leader/state", "in").counters;
        assert_eq!(leader.forwarded, frames, "{host} leader/state");
        // Far fewer puts than messages: a bundle per wake-up and peer.
        assert!(
            shelf.bundles_sent < 4 * frames,
            "{host}: {} bundles",
            shelf.bundles_sent
        );
        for l in shelf.links.iter().chain(&base.links) {
            assert_eq!(refused(l), 0, "{} refused messages: {l:?}", shelf.host);
        }
        assert_eq!(
            shelf.bundles_put_here, shelf.bundles_sent,
            "{host} has no courier in lockstep"
        );
    }
    // The base has couriers, but in lockstep each shelf answers every frame before the next,
    // so its agent puts on its own thread, bar what start-up may hand over.
    assert!(
        base.bundles_put_here * 100 >= base.bundles_sent * 99,
        "base: {} of {} bundles put on the agent's thread",
        base.bundles_put_here,
        base.bundles_sent
    );
    assert_clean(&a);
    assert_clean(&b);
}

/// An agent whose peers never appear fails after its timeout, naming the missing host, and
/// leaves nothing; a bad `--host`, a bad endpoint and an endpoint in use are named at once.
#[test]
fn agents_name_what_is_wrong_and_clean_up() {
    let dir = TestDir::new("hosts-agent-errors");
    let split = set(&three_hosts(), "", "duration", "1.0");
    let split = set(&split, "summary", "settle_after", "0.5");
    let run = dir.run_dir("run");
    run_scenario(&dir.file("three.toml", &split), &run, &[]).expect_success();
    let agent = |args: &[&str]| {
        let mut c = ringleader();
        c.arg("agent").arg("--run").arg(&run).args(args);
        run_cmd(c, None)
    };
    let port = std::net::TcpListener::bind(("127.0.0.1", 0)).expect("a free port");
    let taken = format!("tcp/{}", port.local_addr().expect("its address"));
    let free = {
        let l = std::net::TcpListener::bind(("127.0.0.1", 0)).expect("a free port");
        format!("tcp/{}", l.local_addr().expect("its address"))
    };
    let alone = agent(&["--host", "shelf-a", "--connect", &free, "--timeout", "2"]);
    assert_eq!(alone.code(), Some(4), "{}", alone.describe());
    assert!(
        alone.stderr().contains("no agent of host base"),
        "{}",
        alone.describe()
    );
    let unknown = agent(&["--host", "shelf-z", "--timeout", "2"]);
    assert_eq!(unknown.code(), Some(2), "{}", unknown.describe());
    assert!(unknown.stderr().contains("shelf-z") && unknown.stderr().contains("shelf-a"));
    let garbage = agent(&["--host", "base", "--listen", "127.0.0.1", "--timeout", "2"]);
    assert_eq!(garbage.code(), Some(2), "{}", garbage.describe());
    assert!(garbage
        .stderr()
        .contains("\"127.0.0.1\" is not a Zenoh endpoint"));
    let in_use = agent(&["--host", "base", "--listen", &taken, "--timeout", "2"]);
    assert_ne!(in_use.code(), Some(0), "{}", in_use.describe());
    assert!(in_use.stderr().contains(&taken), "{}", in_use.describe());
    drop(port);
    assert_clean(&run);
}

/// Contract: faults on followers of other hosts and on the leader give, in lockstep, the same
/// trajectory.csv over three hosts as on one: kills, freezes and restarts reach the remote
/// processes, a restarted remote follower rejoins through its agent, and the remote followers
/// learn of the leader's death from `station/fleet`, bridged, and brake as on one host.
#[test]
fn lockstep_faults_across_hosts_are_byte_identical_to_one_host() {
    let dir = TestDir::new("hosts-faults");
    let base = preset("paper-simulation.toml");
    let hosts = three_hosts()[base.len()..].to_string();
    let mut one = set(&base, "", "duration", "16.0");
    one = set(&one, "summary", "settle_after", "8.0");
    one = set(&one, "tracker", "rate_hz", "100");
    one += &faults_toml(&[
        (5.0, "follower-3", "kill"),
        (6.0, "follower-5", "stop"),
        (8.0, "follower-5", "continue"),
        (9.0, "follower-3", "restart"),
        (10.0, "leader", "kill"),
        (13.0, "leader", "restart"),
    ]);
    let split = format!("{one}\n{hosts}");
    let (a, b) = same_trajectory(&dir, &one, &split);
    let faults = summary(&b)["faults"].as_array().map(Vec::len);
    assert_eq!(faults, Some(6));
    let shelf = bridge_report(&b, "shelf-a");
    assert!(link(&shelf, "station/fleet", "in").counters.forwarded >= 6);
    assert_clean(&a);
    assert_clean(&b);
}

/// Contract: the leader may run on a robot of its own. Over three hosts (base: plant and
/// tracker; the leader's with two followers; a shelf with six) a lockstep run with the leader
/// killed and restarted and a follower killed and restarted writes the same trajectory.csv as
/// one host; the mission reached the leader's host at its start and at its restart; the
/// leader's broadcast went to the first host only, which sent it on to the shelf, with the rings
/// it wakes, and the recorder there had every one; its followers tell local broadcasts from
/// bridged ones; nothing was refused.
#[test]
fn a_leader_on_a_host_of_its_own_is_byte_identical_to_one_host() {
    let dir = TestDir::new("hosts-leader-apart");
    let mut one = set(&preset("paper-simulation.toml"), "", "duration", "12.0");
    one = set(&one, "summary", "settle_after", "6.0");
    one = set(&one, "tracker", "rate_hz", "100");
    one += &faults_toml(&[
        (3.0, "leader", "kill"),
        (5.0, "leader", "restart"),
        (6.0, "follower-4", "kill"),
        (8.0, "follower-4", "restart"),
    ]);
    let base = preset("paper-simulation.toml");
    let hosts = preset("paper-simulation-leader-apart.toml")[base.len()..].to_string();
    // The recorder runs with the station: the leader's broadcast must reach the first host.
    let split = set(&format!("{one}{hosts}"), "record", "mcap", "true");
    let (a, b) = same_trajectory(&dir, &one, &split);
    let (base, bot, shelf) = (
        bridge_report(&b, "base"),
        bridge_report(&b, "leader-bot"),
        bridge_report(&b, "shelf"),
    );
    assert_eq!(link(&bot, "mission", "in").counters.forwarded, 2);
    let sent = link(&bot, "leader/state", "out").counters.forwarded;
    let at_base = link(&base, "leader/state", "in").counters.forwarded;
    let onward = link(&base, "leader/state", "out").counters.forwarded;
    let at_shelf = link(&shelf, "leader/state", "in").counters.forwarded;
    // 12 s at 100 Hz, less the two seconds the leader was dead.
    assert!(sent > 900 && sent < 1100, "{sent} broadcasts");
    assert_eq!((at_base, onward, at_shelf), (sent, sent, sent));
    let recorded = summary(&b)["recording"]["received"]["leader_state"].as_u64();
    assert_eq!(recorded, Some(sent), "the recorder's leader/state");
    assert!(
        !shelf.links.iter().any(|l| l.peer == "leader-bot"),
        "the shelf exchanged with the leader's host directly: {:?}",
        shelf.links
    );
    for r in [&base, &bot, &shelf] {
        for l in &r.links {
            assert_eq!(refused(l), 0, "{} refused messages: {l:?}", r.host);
        }
    }
    let latency = &summary(&b)["latency"];
    let count = |hop: &str| latency[hop]["count"].as_u64().unwrap_or(0);
    assert!(count("leader_to_follower.local") > 0, "{latency}");
    assert!(count("leader_to_follower.bridged") > 0, "{latency}");
    assert_eq!(
        count("leader_to_follower.local") + count("leader_to_follower.bridged"),
        count("leader_to_follower")
    );
    assert_clean(&a);
    assert_clean(&b);
}

/// The `--listen` endpoint of run `run`'s first host's agent, once it runs.
fn base_endpoint(run: &Path) -> Option<String> {
    processes_of(run).iter().find_map(|p| {
        let words: Vec<&str> = p.split_whitespace().collect();
        let agent = words.windows(2).any(|w| w == ["--host", "base"]);
        let at = words.iter().position(|w| *w == "--listen")?;
        agent.then(|| {
            words
                .get(at + 1)
                .map(|e| e.trim_end_matches(')').to_string())
        })?
    })
}

/// Contract: a Zenoh session that is not the agent of the host running a robot cannot deliver
/// that robot's commands: bundles it forges on the key a shelf sends on (with another key, or
/// claiming the shelf) are refused and counted by the first host's agent, and the run is not
/// moved by them.
#[test]
fn a_foreign_zenoh_session_cannot_command_a_robot() {
    use bridge::wire::{Header, Sealer};
    use common::messages::Command;
    use zenoh::Wait;
    let dir = TestDir::new("hosts-intruder");
    let split = set(&three_hosts(), "", "duration", "6.0");
    let split = set(&split, "summary", "settle_after", "3.0");
    let split = set(&split, "clock", "mode", "\"realtime\"");
    let run = dir.run_dir("run");
    let child = spawn_run(&dir.file("three.toml", &split), &run, &[]);
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    let endpoint = loop {
        if let Some(e) = base_endpoint(&run) {
            break e;
        }
        assert!(
            std::time::Instant::now() < deadline,
            "no agent of base appeared"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    let run_id = common::domain::Domain::of_run(&run)
        .expect("the run's iceoryx2 config")
        .id();
    let ep = bridge::config::endpoint(&endpoint).expect("the agent's endpoint");
    let session = zenoh::open(bridge::config(&[], &[ep]).expect("config"))
        .wait()
        .expect("the intruder's session");
    let key = format!("ringleader/{run_id}/to/base/from/shelf-a");
    let publisher = bridge::link::declare_publisher(
        &session,
        zenoh::key_expr::KeyExpr::try_from(key).expect("key"),
    )
    .expect("publisher");
    assert!(
        bridge::link::wait_matched(&publisher, std::time::Duration::from_secs(10))
            .expect("matching")
    );
    let wild = Command {
        frame: u64::MAX / 2,
        seq: u64::MAX / 2,
        u: [1e6, 1e6],
        robot: 1,
        valid: 1,
        ..Default::default()
    };
    let sealed_for = format!("ringleader/{run_id}/to/base/robot/1/cmd");
    // Claims to be shelf-a (host 1) without its key; then says it is host 2 with any key.
    let forger = Sealer::new(1, bridge::HostKey::generate(), &sealed_for);
    let honest_stranger = Sealer::new(2, bridge::HostKey::generate(), &sealed_for);
    for _ in 0..50 {
        let mut bundle = forger.seal(&wild);
        bundle.extend(honest_stranger.seal_as(&wild, Header::of::<Command>(2)));
        publisher.put(bundle).wait().expect("put");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    drop(publisher);
    drop(session);
    forge_orders(&run, &endpoint, &run_id);
    let out = child.wait_with_output().expect("the run ends");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let base = bridge_report(&run, "base");
    let cmd = base
        .links
        .iter()
        .find(|l| l.service == "robot/1/cmd" && l.direction == "in")
        .expect("robot 1's commands come from shelf-a")
        .counters;
    assert_eq!(cmd.dropped_foreign, 100, "{cmd:?}");
    // Nothing of it was delivered: the first host published no more than shelf-a sent (in
    // realtime the last commands may still be under way when the first host's agent stops).
    let sent = link(&bridge_report(&run, "shelf-a"), "robot/1/cmd", "out").counters;
    assert!(
        cmd.forwarded <= sent.forwarded && cmd.forwarded > 0,
        "{cmd:?} against {sent:?}"
    );
    // shelf-a's agent carried out the station's orders and the probe, and counted the forgery.
    let orders = link(&bridge_report(&run, "shelf-a"), "exec", "in").counters;
    assert_eq!(orders.dropped_foreign, 1, "{orders:?}");
    assert!(
        orders.forwarded >= 5,
        "4 launches and the probe at least: {orders:?}"
    );
    // The forged kill of follower-1 did nothing: no fault, no exit.
    let faults = summary(&run)["faults"]
        .as_array()
        .cloned()
        .unwrap_or_default();
    assert!(faults.is_empty(), "{faults:?}");
    assert_clean(&run);
}

/// Orders to shelf-a's agent from a client session, as the station's: one sealed with the first
/// host's key (read from the run folder) is answered, which shows that the orders reach the
/// agent; a kill of follower-1 sealed with any other key gets no answer and kills nothing.
fn forge_orders(run: &Path, endpoint: &str, run_id: &str) {
    use bridge::wire::Sealer;
    use common::messages::{exec_op, process_report, ExecOrder, ProcessReport};
    use zenoh::Wait;
    let ep = bridge::config::endpoint(endpoint).expect("the agent's endpoint");
    let session = zenoh::open(bridge::config::client(&[ep]).expect("config"))
        .wait()
        .expect("the intruder's client session");
    let key = format!("ringleader/{run_id}/exec/shelf-a");
    let key_of = |host| {
        bridge::HostKey::from_bytes(
            common::run_folder::read_host_key(run, host).expect("a host's key"),
        )
    };
    let run_keys = bridge::RunKeys::new(run_id).expect("run id");
    let seals = bridge::exec::Seals::new(
        &run_keys,
        (1, "shelf-a"),
        (&key_of("base"), &key_of("shelf-a")),
    )
    .expect("seals");
    let ask = |sealer: &Sealer, order: ExecOrder| -> Vec<ProcessReport> {
        let replies = session
            .get(key.as_str())
            .payload(sealer.seal(&order))
            .timeout(std::time::Duration::from_secs(2))
            .wait()
            .expect("query");
        let mut out = vec![];
        while let Ok(r) = replies.recv() {
            if let Ok(sample) = r.result() {
                let bytes = sample.payload().to_bytes();
                out.push(
                    seals
                        .report_opener
                        .open(&bytes)
                        .expect("the agent's answer opens"),
                );
            }
        }
        out
    };
    let probe = ExecOrder {
        id: 1,
        op: exec_op::SIGNAL,
        member: 3,
        signal: 0,
        ..Default::default()
    };
    let honest = seals.orders.clone();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    // Refused ("not running") until shelf-a's agent has launched follower-1.
    let answered = loop {
        let got = ask(&honest, probe);
        let signalled = got.iter().any(|r| r.kind == process_report::SIGNALLED);
        if signalled || std::time::Instant::now() > deadline {
            break got;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    assert!(
        answered.iter().any(|r| r.kind == process_report::SIGNALLED),
        "an order under the first host's key reaches shelf-a's agent: {answered:?}"
    );
    let kill = ExecOrder {
        op: exec_op::KILL,
        ..probe
    };
    let forger = Sealer::new(0, bridge::HostKey::generate(), &key);
    assert!(ask(&forger, kill).is_empty(), "a forged order is answered");
}

/// Waits until run `run` has logged its first step.
fn wait_until_started(run: &Path) {
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(60);
    while std::fs::metadata(run.join("trajectory.csv")).map_or(0, |m| m.len()) == 0 {
        assert!(
            std::time::Instant::now() < deadline,
            "the run never started"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// Starts the three-host preset (300 s) in the background and waits until it runs.
fn start_three_hosts(dir: &TestDir) -> (std::process::Child, std::path::PathBuf) {
    let run = dir.run_dir("run");
    let child = spawn_run(&dir.file("three.toml", &three_hosts()), &run, &[]);
    wait_until_started(&run);
    (child, run)
}

/// The pid of run `run`'s agent of `host`.
fn agent_pid(run: &Path, host: &str) -> i32 {
    let pattern = format!("--host {host} ");
    processes_of(run)
        .iter()
        .find(|p| p.contains(" agent ") && p.contains(&pattern))
        .and_then(|p| p.split_whitespace().nth(1)?.parse().ok())
        .unwrap_or_else(|| panic!("no agent of {host}: {:?}", processes_of(run)))
}

/// In lockstep an agent killed during the run fails it, naming the agent, and every host is
/// cleaned up (in realtime it is its host's death: tests/host_faults.rs).
#[test]
fn a_killed_agent_fails_the_run_and_every_host_is_cleaned() {
    let dir = TestDir::new("hosts-agent-killed");
    let (child, run) = start_three_hosts(&dir);
    // SAFETY: signals a process of this test's own run.
    unsafe { libc::kill(agent_pid(&run, "shelf-b"), libc::SIGKILL) };
    let out = child.wait_with_output().expect("ringleader exits");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(4), "PEER_LOST expected\n{err}");
    assert!(
        err.contains("agent-shelf-b"),
        "the error names the agent: {err}"
    );
    assert_clean(&run);
}

/// A SIGKILLed station takes its agents and every host's processes with it (PR_SET_PDEATHSIG);
/// `ringleader clean` then removes every host's shared memory.
#[test]
fn clean_after_a_killed_station_removes_every_hosts_files() {
    let dir = TestDir::new("hosts-station-killed");
    let (mut child, run) = start_three_hosts(&dir);
    child.kill().expect("SIGKILL the station");
    let _ = child.wait();
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    while !processes_of(&run).is_empty() {
        assert!(
            std::time::Instant::now() < deadline,
            "processes outlived the station: {:?}",
            processes_of(&run)
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let run_id = common::domain::Domain::of_run(&run)
        .expect("the run's iceoryx2 config")
        .id();
    // The station claimed its CPUs in the default folder; this test's clean looks there too.
    let claim = std::path::Path::new("/tmp/ringleader/claims").join(&run_id);
    assert!(
        claim.exists(),
        "the killed station's claim {}",
        claim.display()
    );
    let mut clean = ringleader();
    clean.args(["clean", "--run"]).arg(&run);
    run_cmd(clean, None).expect_success();
    assert_clean(&run);
    assert!(
        !claim.exists(),
        "clean leaves the CPU claim {}",
        claim.display()
    );
}

/// The parent of a live process (`/proc/<pid>/stat`, field 4).
fn parent_of(pid: u32) -> Option<u32> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    stat.rsplit_once(')')?
        .1
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()
}

/// Contract: the agent of a host launches that host's processes for the station: every follower
/// of a shelf is a child of that shelf's agent, the plant, the tracker and the leader are the
/// station's, and what a shelf's process used (from the agent's wait4) reaches the summary.
#[test]
fn each_agent_launches_its_hosts_processes() {
    let dir = TestDir::new("hosts-launch");
    let split = set(&three_hosts(), "", "duration", "4.0");
    let split = set(&split, "summary", "settle_after", "2.0");
    let split = set(&split, "clock", "mode", "\"realtime\"");
    let run = dir.run_dir("run");
    let child = spawn_run(&dir.file("three.toml", &split), &run, &[]);
    wait_until_started(&run);
    let pids: common::report::Pids =
        serde_json::from_str(&std::fs::read_to_string(run.join("pids.json")).expect("pids.json"))
            .expect("pids.json reads back");
    let shelf_a = agent_pid(&run, "shelf-a") as u32;
    let shelf_b = agent_pid(&run, "shelf-b") as u32;
    for p in &pids.processes {
        let want = match p.name.strip_prefix("follower-").map(|i| i.parse::<usize>()) {
            Some(Ok(i)) if i <= 4 => shelf_a,
            Some(Ok(_)) => shelf_b,
            _ => pids.station,
        };
        let pid = p.pid.unwrap_or_else(|| panic!("{} has no pid", p.name));
        assert_eq!(
            parent_of(pid),
            Some(want),
            "the parent of {} ({pid})",
            p.name
        );
    }
    // Where the machine allows it, each shelf has a network and a mount namespace of its own
    // (so its /dev/shm is private), and its processes are in them.
    let ns = |pid: u32, kind: &str| std::fs::read_link(format!("/proc/{pid}/ns/{kind}")).ok();
    let follower = |i: usize| pids.processes[2 + i].pid.expect("a follower's pid");
    if namespaces_allowed() {
        for kind in ["net", "mnt"] {
            let (station, a, b) = (ns(pids.station, kind), ns(shelf_a, kind), ns(shelf_b, kind));
            assert!(
                station.is_some() && a != station && b != station && a != b,
                "{kind}: {station:?} {a:?} {b:?}"
            );
            assert_eq!(
                ns(follower(1), kind),
                a,
                "follower-1 is in shelf-a's {kind} namespace"
            );
            assert_eq!(
                ns(follower(8), kind),
                b,
                "follower-8 is in shelf-b's {kind} namespace"
            );
        }
    }
    let out = child.wait_with_output().expect("the run ends");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sum = summary(&run);
    let used = sum["plant"]["processes"]
        .as_array()
        .and_then(|ps| ps.iter().find(|p| p["name"] == "follower-5"))
        .cloned()
        .expect("follower-5 in summary.json → plant.processes");
    assert!(
        used["cpu_seconds"].as_f64().is_some_and(|c| c > 0.0),
        "{used}"
    );
    assert!(
        used["peak_rss_kib"].as_u64().is_some_and(|k| k > 1024),
        "{used}"
    );
    assert_clean(&run);
}
