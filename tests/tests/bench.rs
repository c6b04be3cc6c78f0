//! `ringleader bench`: a short realtime fleet and its baselines, checked from `bench.json`.
//! No timing is asserted (the machines are shared); counts, fields and cleanup are.

use std::path::Path;
use tests::*;

const HOP_FIELDS: [&str; 6] = ["count", "p50_us", "p90_us", "p99_us", "p999_us", "max_us"];

fn assert_percentiles(v: &serde_json::Value, what: &str) {
    for f in HOP_FIELDS {
        let x = v[f]
            .as_f64()
            .unwrap_or_else(|| panic!("{what}.{f} missing in {v}"));
        // Latencies are recorded from 1 ns up, and every hop carried messages.
        assert!(x.is_finite() && x > 0.0, "{what}.{f} = {x}");
    }
    let p = |f: &str| v[f].as_f64().unwrap_or(f64::NAN);
    assert!(
        p("p50_us") <= p("p90_us")
            && p("p90_us") <= p("p99_us")
            && p("p99_us") <= p("p999_us")
            && p("p999_us") <= p("max_us"),
        "{what}: percentiles out of order: {v}"
    );
}

fn bench_dirs(out: &Path) -> Vec<std::path::PathBuf> {
    let mut dirs = vec![out.join("fleet"), out.join("beside").join("timer")];
    for t in ["iceoryx2", "unix_socket", "udp"] {
        for p in ["one_to_many", "many_to_one"] {
            dirs.push(out.join("baselines").join(t).join(p));
        }
    }
    dirs
}

#[test]
fn bench_measures_every_hop_and_every_baseline() {
    let dir = TestDir::new("bench");
    let out = dir.run_dir("b");
    let mut c = ringleader();
    c.args([
        "bench",
        "--followers",
        "2",
        "--duration",
        "1",
        "--baseline-duration",
        "0.5",
        "--camera-hz",
        "50",
        "--quiet",
        "--out",
    ])
    .arg(&out);
    let ran = run_cmd(c, Some(&out.join("fleet"))).expect_success();
    let table = ran.stdout();
    for word in [
        "sensor_to_actuation",
        "iceoryx2 1→2",
        "udp 2→1",
        "unix_socket 1→2",
        "ratios",
        "deadlines",
        "plant",
    ] {
        assert!(table.contains(word), "table lacks {word}:\n{table}");
    }

    let text = std::fs::read_to_string(out.join("bench.json")).expect("bench.json");
    let b: serde_json::Value = serde_json::from_str(&text).expect("bench.json is JSON");
    for hop in [
        "plant_to_tracker",
        "tracker_to_robot",
        "leader_to_follower",
        "robot_to_plant",
        "sensor_to_actuation",
    ] {
        assert_percentiles(&b["hops"][hop], hop);
        assert!(b["hops"][hop]["count"].as_u64() > Some(0), "{hop} empty");
    }
    // 50 frames in 1 s: every follower hears every broadcast of the leader that frame produced.
    assert!(b["hops"]["leader_to_follower"]["count"].as_u64() <= Some(2 * 50));
    // 0.5 s at 50 Hz = 25 messages per sender; no message may be lost on any transport.
    for t in ["iceoryx2", "unix_socket", "udp"] {
        let base = &b["baselines"][t];
        assert_percentiles(base, t);
        assert_percentiles(&base["one_to_many"], &format!("{t}.one_to_many"));
        assert_percentiles(&base["many_to_one"], &format!("{t}.many_to_one"));
        assert_eq!(
            base["one_to_many"]["count"], 50,
            "{t}: 25 messages × 2 receivers"
        );
        assert_eq!(
            base["many_to_one"]["count"], 50,
            "{t}: 2 senders × 25 messages"
        );
        assert_eq!(base["count"], 100, "{t}: both fan-outs together");
        assert_percentiles(&base["plant_state"], &format!("{t}.plant_state"));
        assert_eq!(
            base["plant_state"]["count"], 500,
            "{t}: 0.5 s at the plant's 1 kHz"
        );
        assert_eq!(
            base["plant_state_bytes"],
            32 + 3 * 56,
            "{t}: header and 3 robots"
        );
    }
    let names: Vec<&str> = b["processes"]
        .as_array()
        .expect("processes")
        .iter()
        .map(|p| {
            // Every process worked, and none used more than the machine's cores.
            let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
            assert!(
                p["cpu_percent"]
                    .as_f64()
                    .is_some_and(|c| c > 0.0 && c <= 100.0 * cores),
                "{p}"
            );
            assert!(p["peak_rss_kib"].as_u64().is_some_and(|r| r > 0), "{p}");
            p["name"].as_str().expect("name")
        })
        .collect();
    for want in ["plant", "tracker", "leader", "follower-1", "follower-2"] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    assert_eq!(b["ticks"], 1000);
    assert!(
        b["deadline_misses"].as_u64() <= Some(1000),
        "{}",
        b["deadline_misses"]
    );
    // The ratio is the one it names, from the figures beside it.
    let ratio = b["ratios"]["leader_to_follower_p99_over_iceoryx2_one_to_many_p99"]
        .as_f64()
        .expect("ratio");
    let hop = b["hops"]["leader_to_follower"]["p99_us"]
        .as_f64()
        .expect("hop p99");
    let bare = b["baselines"]["iceoryx2"]["one_to_many"]["p99_us"]
        .as_f64()
        .expect("baseline p99");
    assert!(
        (ratio - hop / bare).abs() <= 1e-12 * ratio,
        "{ratio} vs {hop} / {bare}"
    );
    // One host: nothing crossed, so there is no Zenoh baseline and no free bridge.
    assert!(b["zenoh"].is_null() && b["free_bridge"].is_null(), "{text}");
    for d in bench_dirs(&out) {
        assert_clean(&d);
    }
}

/// Contract: `bench --hosts 3` runs the fleet over three emulated hosts and measures bare Zenoh
/// 1 → 2 in the same invocation; the bridged hops are told from the local ones, each against
/// that baseline.
#[test]
fn bench_over_hosts_sets_bridged_hops_against_bare_zenoh() {
    let dir = TestDir::new("bench-hosts");
    let out = dir.run_dir("b");
    let mut c = ringleader();
    c.args([
        "bench",
        "--followers",
        "3",
        "--hosts",
        "3",
        "--duration",
        "1",
        "--baseline-duration",
        "0.5",
        "--camera-hz",
        "50",
        "--quiet",
        "--out",
    ])
    .arg(&out);
    let ran = run_cmd(c, Some(&out.join("fleet"))).expect_success();
    let table = ran.stdout();
    for word in [
        "zenoh 1→2 (bare)",
        "leader_to_follower.bridged",
        "over zenoh",
    ] {
        assert!(table.contains(word), "table lacks {word}:\n{table}");
    }
    let scenario = std::fs::read_to_string(out.join("bench-scenario.toml")).expect("scenario");
    assert!(
        scenario.contains("name = \"shelf-2\"\nprocesses = [\"follower-3\"]"),
        "{scenario}"
    );
    let text = std::fs::read_to_string(out.join("bench.json")).expect("bench.json");
    let b: serde_json::Value = serde_json::from_str(&text).expect("bench.json is JSON");
    // Beside the fleet, cut to the plant's second of ticks (50 messages at 50 Hz); then on
    // its own for half a second (25).
    for (key, sent) in [("zenoh", 50), ("zenoh_apart", 25)] {
        let z = &b[key];
        assert_eq!(z["receivers"], 2, "{key}");
        assert_eq!(z["sent"], sent, "{key}");
        assert_eq!(z["lost"], 0, "{key}");
        let count = 2 * sent;
        assert_eq!(z["latency"]["count"], count, "{key}: {sent} × 2 receivers");
        assert_percentiles(&z["latency"], key);
    }
    // Followers 1–3 are all on shelves: their leader_to_follower is bridged, and the leader's
    // own tracker_to_robot is local.
    let hops = &b["hops"];
    let count = |k: &str| hops[k]["count"].as_u64().unwrap_or(0);
    assert!(count("leader_to_follower.bridged") > 0);
    assert_eq!(
        count("leader_to_follower.bridged"),
        count("leader_to_follower")
    );
    assert!(count("tracker_to_robot.local") > 0 && count("tracker_to_robot.bridged") > 0);
    assert_eq!(
        count("tracker_to_robot"),
        count("tracker_to_robot.local") + count("tracker_to_robot.bridged")
    );
    let bridged = hops["leader_to_follower.bridged"]["p99_us"]
        .as_f64()
        .expect("p99");
    for key in ["zenoh", "zenoh_apart"] {
        let zenoh = &b[key];
        let ratio = b["ratios"][format!("leader_to_follower_bridged_p99_over_{key}_p99")]
            .as_f64()
            .expect("ratio");
        let bare = zenoh["latency"]["p99_us"].as_f64().expect("zenoh p99");
        assert!(
            (ratio - bridged / bare).abs() <= 1e-12 * ratio,
            "{key}: {ratio} vs {bridged} / {bare}"
        );
    }
    // A free bridge: the p50s of the floor, Zenoh beside the fleet and iceoryx2 1 → N, added.
    let p50 = |v: &serde_json::Value| v["p50_us"].as_f64().expect("p50_us");
    let free = p50(&b["floor"])
        + p50(&b["zenoh"]["latency"])
        + p50(&b["baselines"]["iceoryx2"]["one_to_many"]);
    let f = &b["free_bridge"];
    assert!((p50(f) - free).abs() <= 1e-9 * free, "{f} vs {free}");
    let over = f["over_zenoh_p50"].as_f64().expect("over_zenoh_p50");
    assert!(
        (over - free / p50(&b["zenoh"]["latency"])).abs() <= 1e-12 * over,
        "{f}"
    );
    let cost = f["bridged_over_free_p50"]
        .as_f64()
        .expect("bridged_over_free_p50");
    let bridged_p50 = p50(&hops["leader_to_follower.bridged"]);
    assert!((cost - bridged_p50 / free).abs() <= 1e-12 * cost, "{f}");
    assert!(table.contains("a free bridge"), "{table}");
    for d in bench_dirs(&out) {
        assert_clean(&d);
    }
    // More hosts than a fleet can fill is refused, naming the flag.
    let mut c = ringleader();
    c.args([
        "bench",
        "--followers",
        "2",
        "--hosts",
        "4",
        "--quiet",
        "--out",
    ])
    .arg(dir.run_dir("bad"));
    let bad = run_cmd(c, None);
    assert_eq!(bad.out.status.code(), Some(2), "{}", bad.describe());
    assert!(bad.stderr().contains("--hosts 4"), "{}", bad.describe());
}

#[test]
fn sweep_runs_each_size_and_plots() {
    let dir = TestDir::new("bench-sweep");
    let out = dir.run_dir("s");
    let mut c = ringleader();
    c.args([
        "bench",
        "--sweep",
        "--sizes",
        "1,3",
        "--duration",
        "0.5",
        "--baseline-duration",
        "0.2",
        "--wait",
        "hybrid",
        "--spin-us",
        "20",
        "--quiet",
        "--out",
    ])
    .arg(&out);
    let ran = run_cmd(c, None).expect_success();
    assert!(ran.stdout().contains("sweep"), "{}", ran.describe());
    let text = std::fs::read_to_string(out.join("sweep.json")).expect("sweep.json");
    let s: serde_json::Value = serde_json::from_str(&text).expect("JSON");
    assert_eq!(s["sizes"], serde_json::json!([1, 3]));
    let runs = s["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 2);
    for (run, n) in runs.iter().zip([1, 3]) {
        assert_eq!(run["config"]["followers"], n);
        assert_eq!(run["config"]["wait"], "hybrid");
        assert_eq!(run["config"]["spin_us"], 20);
        assert_eq!(
            run["baselines"]["iceoryx2"]["one_to_many"]["count"],
            10 * n,
            "0.2 s at 50 Hz to {n} receivers"
        );
        assert_eq!(run["baselines"]["udp"]["plant_state"]["count"], 200);
        assert_eq!(
            run["processes"].as_array().map(Vec::len),
            Some(n + 3),
            "plant, tracker, leader and {n} followers"
        );
        for d in bench_dirs(&out.join(format!("n-{n}"))) {
            assert_clean(&d);
        }
    }
    let png = std::fs::read(out.join("sweep.png")).expect("sweep.png");
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
}

#[test]
fn bench_refuses_bad_flags_by_name() {
    for (args, names) in [
        (vec!["--camera-hz", "70"], "--camera-hz"),
        (vec!["--followers", "0"], "--followers"),
        (vec!["--duration", "-1"], "--duration"),
        (vec!["--wait", "spin"], "spin"),
        (vec!["--sizes", "1,x"], "--sizes"),
    ] {
        let dir = TestDir::new("bench-bad");
        let mut c = ringleader();
        c.arg("bench")
            .args(&args)
            .arg("--out")
            .arg(dir.run_dir("b"));
        let ran = run_cmd(c, None);
        assert_eq!(ran.code(), Some(2), "{args:?}\n{}", ran.describe());
        assert!(ran.stderr().contains(names), "{args:?}\n{}", ran.describe());
        assert!(!ran.stderr().contains("panicked"), "{}", ran.describe());
    }
}

#[test]
fn an_interrupted_bench_stops_its_peers_and_cleans_up() {
    let dir = TestDir::new("bench-int");
    let out = dir.run_dir("b");
    let mut child = ringleader()
        .args([
            "bench",
            "--followers",
            "2",
            "--duration",
            "1",
            "--baseline-duration",
            "30",
            "--quiet",
            "--out",
        ])
        .arg(&out)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start ringleader bench");
    // The first baseline writes pids.json once all its peers run.
    let first = out.join("baselines/iceoryx2/one_to_many");
    let start = std::time::Instant::now();
    while !first.join("pids.json").exists() {
        assert!(
            start.elapsed() < std::time::Duration::from_secs(60),
            "the first baseline never started"
        );
        assert!(
            child.try_wait().expect("try_wait").is_none(),
            "bench ended early"
        );
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    // SAFETY: kill has no memory effects.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out_ = child.wait_with_output().expect("bench ends");
    let stderr = String::from_utf8_lossy(&out_.stderr);
    assert!(!out_.status.success(), "an interrupted bench must fail");
    assert!(stderr.contains("interrupted"), "{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(
        start.elapsed() < std::time::Duration::from_secs(30),
        "it waited for the 30 s baseline instead of stopping"
    );
    assert!(
        !out.join("bench.json").exists(),
        "no report for a run cut short"
    );
    assert_clean(&out.join("fleet"));
    assert_clean(&first);
}

/// The bench's floor (a hand-off 1 → 1 with the fleet's mechanism and placement) and bare timer
/// loop run in the same invocation; every hop is reported over the floor, and the placement and
/// the wake mechanism are the bench's own dimensions (here the WaitSet path, no affinity).
#[test]
fn bench_measures_the_floor_and_the_timer_loop_beside_the_fleet() {
    let dir = TestDir::new("bench-floor");
    let out = dir.run_dir("b");
    let mut c = ringleader();
    c.args([
        "bench",
        "--followers",
        "2",
        "--duration",
        "1",
        "--baseline-duration",
        "0.5",
        "--wait",
        "event",
        "--placement",
        "free",
        "--quiet",
        "--out",
    ])
    .arg(&out);
    let ran = run_cmd(c, Some(&out.join("fleet"))).expect_success();
    let table = ran.stdout();
    for word in [
        "over the floor",
        "floor: a hand-off 1→1",
        "bare timer loop",
        "dora-rs",
    ] {
        assert!(table.contains(word), "table lacks {word}:\n{table}");
    }
    let text = std::fs::read_to_string(out.join("bench.json")).expect("bench.json");
    let b: serde_json::Value = serde_json::from_str(&text).expect("bench.json is JSON");
    assert_eq!(b["config"]["wait"], "event");
    assert_eq!(b["config"]["layout"], "free");
    assert_eq!(b["config"]["cpus"], "");
    assert_percentiles(&b["floor"], "floor");
    assert_eq!(b["floor"]["count"], 25, "0.5 s at 50 Hz, one receiver");
    // The timer loop ran beside the fleet and is cut to the plant's ticks; then on its own.
    assert_eq!(b["ticks"], 1000, "1 s at the plant's 1 kHz");
    assert_eq!(b["timer"]["ticks"], 1000, "the plant's ticks");
    assert_eq!(b["timer_apart"]["ticks"], 500, "0.5 s at 1 kHz");
    assert_percentiles(&b["timer"]["tick_lateness"], "timer");
    assert!(out.join("beside/timer/timer-ticks.json").is_file());
    let num = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    for hop in ["leader_to_follower", "sensor_to_actuation"] {
        for q in ["p50", "p99"] {
            let want =
                num(&b["hops"][hop][format!("{q}_us")]) / num(&b["floor"][format!("{q}_us")]);
            let got = num(&b["over_floor"][format!("{hop}_{q}")]);
            assert!(
                (got - want).abs() <= 1e-9 * want.abs(),
                "{hop} {q}: {got} vs {want}"
            );
        }
    }
    let l2f = num(&b["hops"]["leader_to_follower"]["p50_us"]);
    assert_eq!(num(&b["dora"]["leader_to_follower_p50_us"]), l2f);
    let below = num(&b["dora"]["times_below_free"]);
    assert!((below - 119.0 / l2f).abs() <= 1e-9 * below, "{below}");
    let (fleet, timer) = (
        num(&b["deadline_misses"]),
        num(&b["timer"]["deadline_misses"]),
    );
    let over = num(&b["deadline_misses_over_timer"]);
    assert!(
        (timer == 0.0 && over.is_nan()) || (over - fleet / timer).abs() <= 1e-9 * over,
        "{over} vs {fleet} / {timer}"
    );
    assert_eq!(
        b["deadline_misses_goal_met"].as_bool(),
        Some(fleet <= 1.2 * timer),
        "{fleet} against {timer}"
    );
    for p in b["processes"].as_array().expect("processes") {
        assert!(
            p["wakeups_per_frame"].as_f64().is_some_and(|w| w > 0.0),
            "{p}"
        );
    }
    assert_clean(&out.join("fleet"));
    assert_clean(&out.join("baselines").join("floor"));
}
