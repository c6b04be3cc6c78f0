//! End-to-end: faults of hosts (docs/faults.md, "Faults of hosts"): a partition of 5 s and the
//! kill of a host in one run, scheduled in lockstep and by hand in realtime, checked from what
//! the robots did in trajectory.csv, from the agents' reports and from what is left.

use common::messages::status::{BRAKING, PROCESS_DOWN, WAITING};
use std::path::Path;
use tests::*;

const PARTITIONED: [usize; 3] = [1, 2, 3];
const KILLED: [usize; 3] = [4, 5, 6];
const UNTOUCHED: [usize; 2] = [7, 8];
/// When the faults fire (s): shelf-a is cut off from PARTITION to HEAL, shelf-b dies at KILL.
const PARTITION: f64 = 10.0;
const KILL: f64 = 12.0;
const HEAL: f64 = 15.0;
const DURATION: f64 = 22.0;
/// The bound on a rejoin after a heal (s).
const REJOIN_WITHIN: f64 = 5.0;
/// At rest: slower than this, cm/s (the brake's decay never reaches zero).
const AT_REST: f64 = 0.5;

/// paper-simulation over four hosts: the base station, and followers 1–3, 4–6 and 7–8 on
/// three shelves.
fn four_hosts() -> String {
    let mut s = set(
        &preset("paper-simulation.toml"),
        "",
        "duration",
        &format!("{DURATION:?}"),
    );
    s = set(&s, "summary", "settle_after", "5.0");
    for (name, processes) in [
        ("base", "\"plant\", \"tracker\", \"leader\""),
        ("shelf-a", "\"follower-1\", \"follower-2\", \"follower-3\""),
        ("shelf-b", "\"follower-4\", \"follower-5\", \"follower-6\""),
        ("shelf-c", "\"follower-7\", \"follower-8\""),
    ] {
        s += &format!("\n[[hosts]]\nname = \"{name}\"\nprocesses = [{processes}]\n");
    }
    s
}

fn scheduled_faults() -> String {
    faults_toml(&[
        (PARTITION, "host:shelf-a", "partition"),
        (KILL, "host:shelf-b", "kill"),
        (HEAL, "host:shelf-a", "heal"),
    ])
}

/// What a run with a partition of shelf-a at `partition`, a heal at `heal` and a kill of
/// shelf-b at `kill` must show in its trajectory, whatever the clock.
fn check_trajectory(run: &Path, (partition, kill, heal): (f64, f64, f64)) {
    let s = scenario_of_run(run);
    let traj = trajectory(run);
    let (timeout, ring) = (s.plant.command_timeout, s.ring.r_inner..=s.ring.r_outer);
    // Cut off and killed robots: the plant's watchdog brakes them once their commands stop,
    // and they come to rest within the outage.
    for (robots, from, to) in [(PARTITIONED, partition, heal), (KILLED, kill, DURATION)] {
        for st in steps(&traj, from + timeout + 0.15, to) {
            for r in robots {
                assert!(
                    st[r].status & BRAKING != 0 && st[r].status & PROCESS_DOWN != 0,
                    "robot {r} at {} s: status {:#x}, not braking and marked down",
                    st[0].t,
                    st[r].status
                );
            }
        }
        let last = steps(&traj, from, to).last().expect("steps in the outage");
        for r in robots {
            assert!(
                speed(&last[r]) < AT_REST,
                "robot {r} still moves at {} cm/s at {} s",
                speed(&last[r]),
                last[0].t
            );
        }
    }
    // The healed robots are commanded again and back in the ring within 5 s of the heal.
    for r in PARTITIONED {
        let back = back_in_ring(&traj, r, (heal, DURATION), &ring);
        assert!(
            back.is_some_and(|t| t - heal <= REJOIN_WITHIN),
            "follower-{r} back in the ring at {back:?}, heal at {heal} s"
        );
    }
    // The other shelf's followers keep the ring while the others are cut off or dead:
    // commanded at every step, and within 1 cm of the ring unless avoidance acts on them (a
    // braked robot left behind, or a returning one after the heal, may push one off the edge).
    for st in steps(&traj, partition, DURATION) {
        for r in UNTOUCHED {
            assert_eq!(
                st[r].status & (BRAKING | WAITING | PROCESS_DOWN),
                0,
                "follower-{r} at {} s",
                st[0].t
            );
        }
    }
    let strayed = strays_from_ring(&traj, &s, &UNTOUCHED, (partition, DURATION), 1.0);
    assert!(strayed.is_none(), "{strayed:?}");
}

/// What summary.json and the agents' reports say of the host faults.
fn check_reports(run: &Path, origin: &str) {
    let sum = summary(run);
    let host_faults = sum["host_faults"]
        .as_array()
        .expect("summary.json → host_faults");
    let seen: Vec<(&str, &str)> = host_faults
        .iter()
        .map(|h| {
            (
                h["host"].as_str().unwrap_or(""),
                h["action"].as_str().unwrap_or(""),
            )
        })
        .collect();
    assert_eq!(
        seen,
        [
            ("shelf-a", "partition"),
            ("shelf-b", "kill"),
            ("shelf-a", "heal")
        ]
    );
    for h in host_faults {
        assert_eq!(h["origin"], origin, "{h}");
        assert_eq!(h["robots"].as_array().map(Vec::len), Some(3), "{h}");
        let revives = h["action"] == "heal";
        for key in ["all_braking_at", "all_at_rest_at"] {
            assert_eq!(h[key].is_number(), !revives, "{key} of {h}");
        }
        assert_eq!(h["all_rejoined_at"].is_number(), revives, "{h}");
    }
    // One record per robot of the host, named with it.
    let per_robot = sum["faults"]
        .as_array()
        .map_or(0, |f| f.iter().filter(|f| f["host"].is_string()).count());
    assert_eq!(per_robot, 9);
    // The first host's agent dropped what it had for shelf-a while cut; shelf-b's agent died
    // with its host and wrote nothing.
    let base = bridge_report(run, "base");
    let cut: u64 = base
        .links
        .iter()
        .filter(|l| l.peer == "shelf-a")
        .map(|l| l.counters.dropped_cut)
        .sum();
    assert!(
        cut > 0,
        "nothing dropped while shelf-a was cut: {:?}",
        base.links
    );
    assert!(!run.join("bridge/shelf-b.json").exists());
    let hosts: Vec<&str> = sum["hosts"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|h| h["host"].as_str())
        .collect();
    assert_eq!(hosts, ["base", "shelf-a", "shelf-c"]);
}

/// Contract: in lockstep, a partition of 5 s and the kill of a host in one run: the cut-off
/// and the dead robots brake and come to rest, the other shelf keeps the ring, the healed
/// robots rejoin within 5 s, the summary tells per host what happened, and nothing is left on
/// any host.
#[test]
fn a_partition_and_a_host_kill_in_one_lockstep_run() {
    let dir = TestDir::new("host-faults-lockstep");
    let run = dir.run_dir("run");
    let text = format!("{}{}", four_hosts(), scheduled_faults());
    let ran = run_scenario(&dir.file("faults.toml", &text), &run, &[]).expect_success();
    assert!(
        ran.stdout()
            .contains("host fault shelf-a partition (scenario) at 10.00 s"),
        "{}",
        ran.describe()
    );
    check_trajectory(&run, (PARTITION, KILL, HEAL));
    check_reports(&run, "scenario");
    assert_clean(&run);
}

fn by_hand(run: &Path, action: &str, target: &str) -> Ran {
    let mut c = ringleader();
    c.args([action, target, "--run"]).arg(run);
    run_cmd(c, Some(run))
}

/// The time a hand-made fault took effect, from the command's answer ("… at t = 10.003 s").
fn took_effect(r: Ran) -> f64 {
    let out = r.expect_success().stdout();
    out.rsplit("t = ")
        .next()
        .and_then(|t| t.trim().trim_end_matches('s').trim().parse().ok())
        .unwrap_or_else(|| panic!("no time in {out}"))
}

/// Contract: the same faults by hand into a realtime run (`ringleader partition|heal|kill
/// host:NAME`) do the same; a host fault that does not apply is refused with a reason.
#[test]
fn host_faults_by_hand_in_a_realtime_run() {
    let dir = TestDir::new("host-faults-hand");
    let run = dir.run_dir("run");
    let child = spawn_run(
        &dir.file("hand.toml", &four_hosts()),
        &run,
        &["--clock", "realtime"],
    );
    wait_until_logged(&run, PARTITION);
    let stop = by_hand(&run, "stop", "host:shelf-a");
    assert_eq!(stop.out.status.code(), Some(2), "{}", stop.describe());
    assert!(
        stop.stderr().contains("kill, partition and heal"),
        "{}",
        stop.describe()
    );
    let base = by_hand(&run, "partition", "host:base");
    assert!(
        base.stderr().contains("station's host"),
        "{}",
        base.describe()
    );
    let partition = took_effect(by_hand(&run, "partition", "host:shelf-a"));
    let again = by_hand(&run, "partition", "host:shelf-a");
    assert!(
        !again.out.status.success(),
        "a second partition is refused: {}",
        again.describe()
    );
    wait_until_logged(&run, partition + 2.0);
    let kill = took_effect(by_hand(&run, "kill", "host:shelf-b"));
    wait_until_logged(&run, partition + 5.0);
    let heal = took_effect(by_hand(&run, "heal", "host:shelf-a"));
    let out = child.wait_with_output().expect("the run ends");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    check_trajectory(&run, (partition, kill, heal));
    check_reports(&run, "hand");
    assert_clean(&run);
}

/// Contract: in realtime an emulated host that freezes (its agent SIGSTOPped) is cut off as a
/// remote one is: the first host's agent tells the station that the host takes none of its
/// bundles, the station reports an unplanned partition of it, its robots brake and come to rest
/// while the other shelf's are commanded at every step, and once it runs again it heals and its
/// robots rejoin the ring within 5 s. Before, the stall was only counted (`dropped_full`).
#[test]
fn a_frozen_emulated_host_is_cut_off_in_realtime_and_heals() {
    let dir = TestDir::new("host-frozen-realtime");
    let run = dir.run_dir("frozen");
    let scenario = dir.file("frozen.toml", &three_hosts(20.0, 1.0));
    let station = spawn_run(&scenario, &run, &["--clock", "realtime"]);
    wait_until_logged(&run, 3.0);
    let (freeze, resume) = frozen_for(&run, emulated_agent(&run, "shelf-a"), 7);
    let out = station.wait_with_output().expect("the run ends");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    check_cut_off_while_frozen(&run, (freeze, resume), (&SHELF_A, &SHELF_B), &[]);
    // The base's agent put bundles on its own thread while its peers answered, and handed the
    // frozen shelf's to its courier once that shelf had gone unanswered.
    let base = bridge_report(&run, "base");
    assert!(
        base.bundles_put_here > 0 && base.bundles_put_here < base.bundles_sent,
        "base: {} of {} bundles put on the agent's thread",
        base.bundles_put_here,
        base.bundles_sent
    );
    assert_clean(&run);
}

/// Contract: a host cut off because its link is lost (its agent frozen) stays cut off through
/// a scheduled partition and the heal of it that come while it is still frozen, and heals when
/// its link comes back, its robots then rejoining within 5 s. Before, the scheduled partition was
/// refused (the host was cut off already), its heal showed the frozen host up again, and the
/// link's return was refused (the host was not cut off).
#[test]
fn a_scheduled_heal_while_a_host_is_frozen_waits_for_its_link() {
    let dir = TestDir::new("host-frozen-scheduled");
    let run = dir.run_dir("frozen");
    let text = three_hosts(20.0, 1.0)
        + &faults_toml(&[
            (7.0, "host:shelf-a", "partition"),
            (9.0, "host:shelf-a", "heal"),
        ]);
    let scenario = dir.file("frozen.toml", &text);
    let station = spawn_run(&scenario, &run, &["--clock", "realtime"]);
    wait_until_logged(&run, 3.0);
    let (freeze, resume) = frozen_for(&run, emulated_agent(&run, "shelf-a"), 9);
    let out = station.wait_with_output().expect("the run ends");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        resume > 9.5,
        "running again at {resume} s, before the scheduled heal"
    );
    let faults = host_faults(&run);
    let lost = faults
        .iter()
        .find(|f| f.2 == "unplanned")
        .map(|f| &f.3["injected_at"]);
    assert!(
        lost.and_then(|t| t.as_f64()).is_some_and(|t| t < 7.0),
        "the link was to be lost before the scheduled partition: {faults:?}"
    );
    check_cut_off_while_frozen(&run, (freeze, resume), (&SHELF_A, &SHELF_B), &["partition"]);
    assert_clean(&run);
}

/// Contract: in realtime an emulated host whose agent dies without the station asking (here
/// SIGKILLed by hand, as a machine that loses its power) is that host's death, as a process's
/// exit is a fault: the station reports an unplanned kill of it, its robots brake, are marked
/// down and come to rest, the other shelf's are commanded at every step, the run ends in order
/// and nothing of the dead host is left. Before, the run failed (exit 4). The link's close may
/// reach the station a moment before the agent's exit: that is the same death, one kill (before,
/// some runs read an unplanned partition, then the kill).
#[test]
fn an_agent_that_dies_in_a_realtime_run_is_its_hosts_death() {
    let dir = TestDir::new("host-agent-dies");
    let run = dir.run_dir("dies");
    let scenario = dir.file("dies.toml", &three_hosts(14.0, 1.0));
    let station = spawn_run(&scenario, &run, &["--clock", "realtime"]);
    wait_until_logged(&run, 4.0);
    // SAFETY: signals a process of this test's own run.
    unsafe { libc::kill(emulated_agent(&run, "shelf-a"), libc::SIGKILL) };
    let out = station.wait_with_output().expect("the run ends");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let faults = host_faults(&run);
    let kinds: Vec<_> = faults.iter().map(|f| (&*f.0, &*f.1, &*f.2)).collect();
    let kill = ("shelf-a", "kill", "unplanned");
    assert_eq!(kinds, [kill], "{faults:?}");
    let killed = &faults[faults.len() - 1].3;
    let at = killed["injected_at"].as_f64().unwrap_or(f64::NAN);
    assert!((4.0..14.0).contains(&at), "killed at {at} s");
    assert_eq!(
        killed["robots"].as_array().map(Vec::len),
        Some(4),
        "{killed}"
    );
    assert!(killed["all_at_rest_at"].is_number(), "{killed}");
    let s = scenario_of_run(&run);
    let traj = trajectory(&run);
    for st in steps(&traj, at + s.plant.command_timeout + 0.15, f64::INFINITY) {
        for r in SHELF_A {
            let down = BRAKING | PROCESS_DOWN;
            assert_eq!(st[r].status & down, down, "follower-{r} at {} s", st[0].t);
        }
    }
    for st in steps(&traj, at, f64::INFINITY) {
        for r in SHELF_B {
            let off = st[r].status & (BRAKING | WAITING | PROCESS_DOWN);
            assert_eq!(off, 0, "follower-{r} of shelf-b at {} s", st[0].t);
        }
    }
    let last = traj.steps.last().expect("logged steps");
    for r in SHELF_A {
        assert!(
            speed(&last[r]) < AT_REST,
            "follower-{r} at {} cm/s",
            speed(&last[r])
        );
    }
    assert!(!run.join("bridge/shelf-a.json").exists());
    // The first host's agent saw the link close, dated on the run's clock: in realtime the
    // station's and the agent's sightings of one event are wall milliseconds apart, and 0.5 s
    // leaves room for a loaded machine. Before, only the agent's uptime was reported.
    let base = bridge_report(&run, "base");
    let closed: Vec<_> = base.links_closed().collect();
    assert_eq!(closed.len(), 1, "{:?}", base.link_events);
    let seen = closed[0].t.unwrap_or(f64::NAN);
    assert!(
        closed[0].peer == "shelf-a" && (seen - at).abs() < 0.5,
        "link closed {closed:?}, host killed at {at} s"
    );
    assert_clean(&run);
}

/// Contract: an emulated host still frozen when a realtime run ends holds up neither the end nor
/// the reports of the other hosts, as a remote one does not: the station sends it no orders
/// (none would be answered) and stops its agent with the others, which takes its processes
/// with it. Before, each of the host's processes cost orders of 10 s: the run's end took 4 min.
#[test]
fn an_emulated_host_frozen_at_the_end_holds_up_nothing() {
    let dir = TestDir::new("host-frozen-end");
    let run = dir.run_dir("frozen-end");
    let scenario = dir.file("frozen-end.toml", &three_hosts(10.0, 1.0));
    let station = spawn_run(&scenario, &run, &["--clock", "realtime"]);
    wait_until_logged(&run, 3.0);
    let out = ends_while_frozen(station, emulated_agent(&run, "shelf-a"));
    let err = String::from_utf8_lossy(&out.stderr);
    let faults = host_faults(&run);
    let kinds: Vec<_> = faults.iter().map(|f| (&*f.0, &*f.1, &*f.2)).collect();
    assert_eq!(kinds, [("shelf-a", "partition", "unplanned")], "{faults:?}");
    for f in ["bridge/base.json", "bridge/shelf-b.json"] {
        assert!(run.join(f).exists(), "{f} was not written\n{err}");
    }
    assert_clean(&run);
}

/// The pid of the agent of emulated host `host` of the run in `run`, found by its command line.
fn emulated_agent(run: &Path, host: &str) -> i32 {
    let run = run.to_string_lossy();
    let wanted = ["agent", "--run", &run, "--host", host];
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    loop {
        let found = std::fs::read_dir("/proc")
            .into_iter()
            .flatten()
            .flatten()
            .find_map(|e| {
                let pid: i32 = e.file_name().to_str()?.parse().ok()?;
                let cmdline = std::fs::read(e.path().join("cmdline")).ok()?;
                let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
                let has = wanted.windows(2).all(|w| {
                    args.windows(2)
                        .any(|a| a[0] == w[0].as_bytes() && a[1] == w[1].as_bytes())
                });
                has.then_some(pid)
            });
        if let Some(pid) = found {
            return pid;
        }
        assert!(std::time::Instant::now() < deadline, "no agent of {host}");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Contract: in lockstep a host that freezes (its agent SIGSTOPped: it reads and sends nothing)
/// holds nobody else. The first host's agent puts each host's bundles by a courier, so the other
/// shelf's followers are commanded at every step throughout; the frozen host's robots cost the
/// fleet one `clock.lockstep_timeout`, as a frozen process does on one host, and are braked
/// while the run goes on. Before, the first host's agent was held in its put to the frozen
/// host, the other shelf's robots were starved with it, and the run raced to its end without
/// any. The station reports it as in realtime: an unplanned partition once the first host's
/// agent says the host takes none of its bundles, and a heal once it takes them again, after
/// which its robots rejoin the ring within 5 s (before 2026-12-21 the station did not follow an
/// emulated host's link in lockstep: nothing was reported, and the robots answered as soon as
/// the host ran again).
#[test]
fn a_frozen_host_holds_nobody_else_in_lockstep() {
    let dir = TestDir::new("host-frozen-lockstep");
    let run = dir.run_dir("frozen");
    let station = spawn_run(&dir.file("frozen.toml", &three_hosts(40.0, 5.0)), &run, &[]);
    wait_until_logged(&run, 5.0);
    let (freeze, resume) = frozen_for(&run, emulated_agent(&run, "shelf-a"), 8);
    let out = station.wait_with_output().expect("the run ends");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let faults = host_faults(&run);
    let kinds: Vec<_> = faults.iter().map(|f| (&*f.0, &*f.1, &*f.2)).collect();
    let (cut, healed) = (
        ("shelf-a", "partition", "unplanned"),
        ("shelf-a", "heal", "unplanned"),
    );
    assert_eq!(kinds, [cut, healed], "{faults:?}");
    let at = |k: usize| faults[k].3["injected_at"].as_f64().unwrap_or(f64::NAN);
    assert!(
        at(0) > freeze && at(0) < resume && at(1) > resume,
        "frozen from {freeze} s to {resume} s: {faults:?}"
    );
    let lost = &faults[0].3;
    assert!(
        lost["all_braking_at"].is_number() && lost["all_at_rest_at"].is_number(),
        "{lost}"
    );
    let sc = scenario_of_run(&run);
    // The frame after the freeze waits one lockstep_timeout (2 s), and the next one again for a
    // robot that had still answered it (its agent stopped between two of its deliveries); from
    // then on the run goes on without the frozen host's robots.
    assert!(
        resume > freeze + 1.0,
        "the run stood still while shelf-a was frozen ({freeze} s to {resume} s)"
    );
    let traj = trajectory(&run);
    for st in steps(&traj, freeze, f64::INFINITY) {
        for r in [5, 6, 7, 8] {
            assert_eq!(
                st[r].status & (BRAKING | WAITING | PROCESS_DOWN),
                0,
                "follower-{r} of shelf-b at {} s, shelf-a frozen from {freeze} s to {resume} s",
                st[0].t
            );
        }
    }
    for st in steps(&traj, freeze + sc.plant.command_timeout + 0.15, resume) {
        for r in [1, 2, 3, 4] {
            assert_ne!(st[r].status & BRAKING, 0, "follower-{r} at {} s", st[0].t);
        }
    }
    let ring = sc.ring.r_inner..=sc.ring.r_outer;
    // Cut off until the heal, which the first host's agent gives once the host has taken its
    // bundles for a while again (agent::TAKES_AGAIN_AFTER, wall time: in lockstep some
    // simulated seconds after the resume).
    let heal = at(1);
    for r in [1, 2, 3, 4] {
        let back = back_in_ring(&traj, r, (heal, f64::INFINITY), &ring);
        assert!(
            back.is_some_and(|t| t - heal <= REJOIN_WITHIN),
            "follower-{r} back in the ring at {back:?}, healed at {heal} s (running again at \
             {resume} s)"
        );
    }
    assert_clean(&run);
}

/// Contract: a partition of the leader's own host cuts it off from every host, the shelf's
/// too, though the leader's broadcast for the shelf passes the first host (docs/hosts.md, "What
/// runs where"). In lockstep, with the leader and followers 1–2 on `leader-bot` and followers
/// 3–8 on `shelf`: the cut-off robots brake and come to rest; the shelf's followers, told by
/// the station that the leader is cut off, hold and then brake themselves and come to rest,
/// never marked down; not one broadcast reaches the shelf while the leader's host is cut; and
/// after the heal every robot is commanded again within 5 s and the followers are back in the
/// ring.
#[test]
fn a_partition_of_the_leaders_host_cuts_it_off_from_every_host() {
    let dir = TestDir::new("host-faults-leader");
    let run = dir.run_dir("run");
    let mut text = set(
        &preset("paper-simulation-leader-apart.toml"),
        "",
        "duration",
        &format!("{DURATION:?}"),
    );
    text = set(&text, "summary", "settle_after", "5.0");
    text = set(&text, "tracker", "rate_hz", "100");
    text += &faults_toml(&[
        (PARTITION, "host:leader-bot", "partition"),
        (HEAL, "host:leader-bot", "heal"),
    ]);
    run_scenario(&dir.file("leader.toml", &text), &run, &[]).expect_success();
    let s = scenario_of_run(&run);
    let traj = trajectory(&run);
    let ring = s.ring.r_inner..=s.ring.r_outer;
    for st in steps(&traj, PARTITION + s.plant.command_timeout + 0.15, HEAL) {
        for r in 0..=2 {
            assert!(
                st[r].status & BRAKING != 0 && st[r].status & PROCESS_DOWN != 0,
                "robot {r} at {} s: status {:#x}, not braking and marked down",
                st[0].t,
                st[r].status
            );
        }
        // The shelf's followers hold (the plant brakes them) until leader_timeout, then brake
        // themselves: commanded, never down.
        let holding = st[0].t < PARTITION + s.leader_timeout + 0.15;
        for r in 3..=8 {
            let not = if holding {
                PROCESS_DOWN
            } else {
                BRAKING | PROCESS_DOWN
            };
            assert_eq!(st[r].status & not, 0, "follower-{r} at {} s", st[0].t);
        }
    }
    let last = steps(&traj, PARTITION, HEAL)
        .last()
        .expect("steps in the outage");
    for (r, row) in last.iter().enumerate() {
        assert!(speed(row) < AT_REST, "robot {r} at {} cm/s", speed(row));
    }
    let commanded = |r: usize| {
        steps(&traj, HEAL, DURATION)
            .find(|st| st[r].status & (BRAKING | WAITING | PROCESS_DOWN) == 0)
            .map(|st| st[0].t)
    };
    for r in 0..=8 {
        let back = if r == 0 {
            commanded(0)
        } else {
            back_in_ring(&traj, r, (HEAL, DURATION), &ring)
        };
        assert!(
            back.is_some_and(|t| t - HEAL <= REJOIN_WITHIN),
            "robot {r} back at {back:?}, heal at {HEAL} s"
        );
    }
    // The first host sent every broadcast it took from the leader's host on to the shelf, and
    // none passed while the link was cut: the leader, given no pose, broadcast nothing, and
    // what the first host had for it was dropped.
    let report = |host: &str| -> common::report::BridgeReport {
        let path = run.join("bridge").join(format!("{host}.json"));
        serde_json::from_str(&std::fs::read_to_string(&path).expect("a bridge report"))
            .expect("a bridge report")
    };
    let (base, bot, shelf) = (report("base"), report("leader-bot"), report("shelf"));
    let link = |r: &common::report::BridgeReport, service: &str, direction: &str, peer: &str| {
        r.links
            .iter()
            .find(|l| l.service == service && l.direction == direction && l.peer == peer)
            .map_or(Default::default(), |l| l.counters)
    };
    let sent = link(&bot, "leader/state", "out", "base").forwarded;
    let flow = [
        link(&base, "leader/state", "in", "leader-bot").forwarded,
        link(&base, "leader/state", "out", "shelf").forwarded,
        link(&shelf, "leader/state", "in", "base").forwarded,
    ];
    assert_eq!(flow, [sent; 3]);
    // 22 s at 100 Hz, of which 5 s cut off.
    assert!((1600..=1750).contains(&sent), "{sent} broadcasts");
    assert!(link(&base, "bundle", "out", "leader-bot").dropped_cut > 0);
    assert_clean(&run);
}
