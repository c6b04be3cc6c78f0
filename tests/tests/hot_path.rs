//! End-to-end: where the processes run (placement), how they wake each other (doorbells or the
//! WaitSet path), and that a process which does not wake cannot hang a lockstep fleet.

use std::path::Path;
use std::time::{Duration, Instant};
use tests::*;

/// The paper's simulation, shortened, with a 100 Hz camera.
fn short(duration: f64) -> String {
    let t = preset("paper-simulation.toml");
    let t = set(&t, "", "duration", &format!("{duration:?}"));
    let t = set(
        &t,
        "summary",
        "settle_after",
        &format!("{:?}", duration / 2.0),
    );
    set(&t, "tracker", "rate_hz", "100")
}

fn processes(run: &Path) -> Vec<serde_json::Value> {
    summary(run)["plant"]["processes"]
        .as_array()
        .cloned()
        .expect("plant.processes")
}

fn online() -> Vec<usize> {
    common::placement::online_cpus()
}

/// Contract: the trajectory does not depend on how the processes wake each other: the doorbell
/// run == the WaitSet-path run, byte for byte.
#[test]
fn doorbells_and_the_waitset_path_give_the_same_trajectory() {
    let dir = TestDir::new("mechanisms");
    let text = set(&short(10.0), "tracker", "noise_std", "0.2");
    let bell = dir.file("bell.toml", &set(&text, "ipc", "wait", "\"doorbell\""));
    let events = dir.file("events.toml", &set(&text, "ipc", "wait", "\"event\""));
    let (a, b) = (dir.run_dir("bell"), dir.run_dir("events"));
    run_scenario(&bell, &a, &[]).expect_success();
    run_scenario(&events, &b, &[]).expect_success();
    let ta = std::fs::read(a.join("trajectory.csv")).expect("a");
    let tb = std::fs::read(b.join("trajectory.csv")).expect("b");
    assert!(ta.len() > 10_000);
    assert!(ta == tb, "doorbell and WaitSet runs differ");
    assert_clean(&a);
    assert_clean(&b);
}

/// In lockstep each process is woken once per frame: the plant by the last answer (not by
/// each of the nine), the tracker by the plant, each robot by the frame it answers.
#[test]
fn each_process_is_woken_once_per_frame_in_lockstep() {
    let dir = TestDir::new("wakeups");
    let text = set(&short(10.0), "tracker", "rate_hz", "1000");
    let sc = dir.file("s.toml", &text);
    let run = dir.run_dir("run");
    let ran = run_scenario(&sc, &run, &[]).expect_success();
    assert!(
        ran.stdout().contains("wake-ups   per frame:"),
        "{}",
        ran.describe()
    );
    let frames = summary(&run)["plant"]["frames_published"]
        .as_u64()
        .expect("frames");
    assert_eq!(frames, 10_000);
    for p in processes(&run) {
        let name = p["name"].as_str().expect("name");
        let w = p["wakeups_per_frame"].as_f64().expect("wakeups_per_frame");
        let v = p["voluntary_switches"].as_u64().expect("switches");
        // Start-up and shut-down add a few dozen wake-ups to the 10 000 of the frames.
        assert!(
            (0.99..1.05).contains(&w),
            "{name} woken {w} times per frame ({v} in all)"
        );
    }
    assert_clean(&run);
}

/// `--cpus` puts every process where it says, and the summary and `status` say so.
#[test]
fn the_fleet_runs_on_the_cpus_it_is_given() {
    let cpu = *online().last().expect("a CPU");
    let dir = TestDir::new("cpus");
    let sc = dir.file("s.toml", &short(30.0));
    let run = dir.run_dir("run");
    let cpus = cpu.to_string();
    // Realtime, so that `status` finds the fleet running.
    let child = spawn_run(
        &sc,
        &run,
        &["--cpus", &cpus, "--clock", "realtime", "--speed", "10"],
    );
    let deadline = Instant::now() + Duration::from_secs(30);
    while !run.join("trajectory.csv").exists() {
        assert!(Instant::now() < deadline, "the run never started");
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut status = ringleader();
    status.args(["status", "--run"]).arg(&run);
    let st = run_cmd(status, Some(&run)).expect_success();
    let out = child.wait_with_output().expect("run ends");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let leader = st
        .stdout()
        .lines()
        .find(|l| l.starts_with("leader"))
        .unwrap_or_default()
        .to_string();
    let fields: Vec<&str> = leader.split_whitespace().collect();
    assert_eq!(fields.get(4), Some(&cpus.as_str()), "{}", st.describe());
    assert_eq!(fields.get(5), Some(&cpus.as_str()), "{}", st.describe());
    let procs = processes(&run);
    assert_eq!(procs.len(), 11);
    for p in procs {
        assert_eq!(p["cpus"].as_str(), Some(cpus.as_str()), "{p}");
        assert_eq!(p["last_cpu"].as_u64(), Some(cpu as u64), "{p}");
    }
    assert!(String::from_utf8_lossy(&out.stdout).contains(&format!("on CPU {cpu}")));
    assert_clean(&run);
}

/// With `cpus = "auto"` (the default) two runs at once each take a CPU of their own.
#[test]
fn two_runs_at_once_take_different_cpus() {
    if online().len() < 2 {
        eprintln!("one CPU only: nothing to check");
        return;
    }
    let dir = TestDir::new("two-cpus");
    let sc = dir.file("s.toml", &short(200.0));
    let (a, b) = (dir.run_dir("a"), dir.run_dir("b"));
    // A claims folder of their own: the other tests' fleets hold CPUs too.
    let claims = dir.run_dir("claims");
    let start = |run: &Path| {
        ringleader()
            .env("RINGLEADER_CLAIMS", &claims)
            .args(["run", "--quiet", "--out"])
            .arg(run)
            .arg(&sc)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .expect("start ringleader")
    };
    let (ca, cb) = (start(&a), start(&b));
    for c in [ca, cb] {
        let out = c.wait_with_output().expect("run ends");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let cpu_of = |run: &Path| processes(run)[0]["cpus"].as_str().map(String::from);
    let (x, y) = (cpu_of(&a), cpu_of(&b));
    assert!(x.is_some() && x != y, "both runs on {x:?}");
    let left = std::fs::read_dir(&claims).map_or(0, |d| d.count());
    assert_eq!(left, 0, "claims left behind in {}", claims.display());
    assert_clean(&a);
    assert_clean(&b);
}

/// A CPU list naming CPUs the machine does not have, or none, is refused with the field named.
#[test]
fn cpu_lists_the_machine_cannot_serve_are_refused_by_name() {
    let dir = TestDir::new("bad-cpus");
    let sc = dir.file("s.toml", &short(2.0));
    let missing = (online().iter().max().copied().unwrap_or(0) + 1).to_string();
    let ran = run_scenario(&sc, &dir.run_dir("a"), &["--cpus", &missing]);
    assert_eq!(ran.code(), Some(2), "{}", ran.describe());
    assert!(
        ran.stderr().contains("--cpus") && ran.stderr().contains("does not have"),
        "{}",
        ran.describe()
    );
    let ran = run_scenario(&sc, &dir.run_dir("b"), &["--cpus", ""]);
    assert_eq!(ran.code(), Some(2), "{}", ran.describe());
    assert!(ran.stderr().contains("--cpus"), "{}", ran.describe());
    let text = set(&short(2.0), "placement", "cpus", &format!("[{missing}]"));
    let ran = run_scenario(&dir.file("c.toml", &text), &dir.run_dir("c"), &[]);
    assert_eq!(ran.code(), Some(2), "{}", ran.describe());
    assert!(
        ran.stderr().contains("placement.cpus"),
        "{}",
        ran.describe()
    );
    for d in ["a", "b", "c"] {
        assert!(
            !dir.run_dir(d).join("pids.json").exists(),
            "{d} started a fleet"
        );
    }
}

/// A follower frozen behind the station's back (SIGSTOP from outside: nobody rings that it is
/// gone) costs the lockstep fleet one `clock.lockstep_timeout`, not one per frame; it is braked
/// meanwhile, and answers again once continued.
#[test]
fn a_follower_frozen_behind_the_stations_back_costs_one_lockstep_timeout() {
    let dir = TestDir::new("deaf");
    // Long enough in wall time for `status` to see follower-4 braked while frozen.
    let text = set(&short(300.0), "clock", "lockstep_timeout", "0.3");
    let sc = dir.file("s.toml", &text);
    let run = dir.run_dir("run");
    let child = spawn_run(&sc, &run, &[]);
    let deadline = Instant::now() + Duration::from_secs(30);
    // The plant creates trajectory.csv when its first tick begins: every process is ready.
    while !run.join("trajectory.csv").exists() {
        assert!(Instant::now() < deadline, "the run never started");
        std::thread::sleep(Duration::from_millis(2));
    }
    let pids: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("pids.json")).expect("pids"))
            .expect("json");
    assert_eq!(pids["processes"][3 + 3]["name"], "follower-4");
    let pid = pids["processes"][3 + 3]["pid"].as_i64().expect("pid") as i32;
    // SAFETY: signals a process of this test's own run.
    unsafe { libc::kill(pid, libc::SIGSTOP) };
    let plant_log = run.join("logs/plant.log");
    while !std::fs::read_to_string(&plant_log)
        .unwrap_or_default()
        .contains("lockstep_timeout")
    {
        assert!(
            Instant::now() < deadline,
            "the plant never gave up on follower-4"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // Keep it frozen while the fleet runs on without it for a simulated second, held at rest
    // by the plant's fallback (it is frozen before its first command, or braked after one).
    loop {
        let (t, line) = robot_status(&run, "follower-4");
        if t >= 1.0 && (line.contains("waiting") || line.contains("braking")) {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the fleet did not go on: {t} s, {line}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // SAFETY: as above.
    unsafe { libc::kill(pid, libc::SIGCONT) };
    let out = child.wait_with_output().expect("run ends");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sum = summary(&run);
    assert_eq!(
        sum["plant"]["commands"]["lockstep_timeouts"].as_u64(),
        Some(1),
        "{}",
        sum["plant"]["commands"]
    );
    let last = trajectory(&run).steps.last().cloned().expect("rows");
    assert_eq!(
        last[4].status & 3,
        0,
        "follower-4 is commanded again at the end"
    );
    assert_clean(&run);
}

/// What `ringleader status` says: the simulated time, and the line of process `name`.
fn robot_status(run: &Path, name: &str) -> (f64, String) {
    let mut status = ringleader();
    status.args(["status", "--run"]).arg(run);
    let out = run_cmd(status, Some(run)).stdout();
    let t = out
        .lines()
        .find_map(|l| l.strip_prefix("simulated time "))
        .and_then(|r| r.trim_end_matches(" s").parse().ok())
        .unwrap_or(0.0);
    let line = out
        .lines()
        .find(|l| l.starts_with(name))
        .unwrap_or_default();
    (t, line.to_string())
}
