//! End to end, for issue 10's defects: the status bits and the plant's counters as the real
//! binaries write them, Assumption 1 (a follower is never given the curve), a restarted
//! tracker's noise stream, and bad input a new user would try.

use common::messages::status::{BRAKING, PROCESS_DOWN, U_SATURATED, V_SATURATED, WAITING};
use common::trajectory::Trajectory;
use serde_json::Value;
use std::path::{Path, PathBuf};
use tests::*;

fn run_ok(dir: &TestDir, name: &str, text: &str) -> PathBuf {
    let sc = dir.file(&format!("{name}.toml"), text);
    let run = dir.run_dir(name);
    run_scenario(&sc, &run, &[]).expect_success();
    assert_clean(&run);
    run
}

fn counter(sum: &Value, robot: usize, name: &str) -> u64 {
    sum["plant"]["robots"][robot][name]
        .as_u64()
        .unwrap_or_else(|| panic!("plant.robots[{robot}].{name} missing"))
}

/// Rows of `robot` with `bit` set, over the ticks the plant counts (all but the final state).
fn rows_with(traj: &Trajectory, robot: usize, bit: u32) -> u64 {
    let n = traj.steps.len() - 1;
    traj.steps[..n]
        .iter()
        .filter(|st| st[robot].status & bit != 0)
        .count() as u64
}

fn speed(v: [f64; 2]) -> f64 {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

/// The paper's simulation for `seconds`, logged at every tick, with a 100 Hz camera.
fn every_tick(seconds: f64) -> String {
    let t = preset("paper-simulation.toml");
    let t = set(&t, "", "duration", &format!("{seconds:?}"));
    let t = set(
        &t,
        "summary",
        "settle_after",
        &format!("{:?}", seconds / 2.0),
    );
    let t = set(&t, "tracker", "rate_hz", "100");
    set(&t, "record", "trajectory_interval", "0.001")
}

#[test]
fn the_v_saturated_bit_and_every_counter_agree_with_trajectory_csv_tick_by_tick() {
    // The transient runs at the speed limit (100 cm/s) and the input limit: both bits appear,
    // and each counter is the number of ticks whose row has its bit.
    let dir = TestDir::new("bits");
    let run = run_ok(&dir, "run", &every_tick(3.0));
    let (traj, sum) = (trajectory(&run), summary(&run));
    assert_eq!(traj.steps.len(), 3001, "one row per tick");
    let v_max = 100.0;
    let mut v_saturated_robots = 0;
    for robot in 0..traj.robots() {
        for (name, bit) in [
            ("v_saturated_ticks", V_SATURATED),
            ("u_saturated_ticks", U_SATURATED),
            ("braking_ticks", BRAKING),
            ("waiting_ticks", WAITING),
        ] {
            assert_eq!(
                counter(&sum, robot, name),
                rows_with(&traj, robot, bit),
                "robot {robot}: {name}"
            );
        }
        v_saturated_robots += (counter(&sum, robot, "v_saturated_ticks") > 0) as usize;
        // The bit says the row's velocity was cut to v_max, and only then is it at v_max.
        for st in &traj.steps {
            let r = &st[robot];
            let at_limit = (speed(r.v) - v_max).abs() < 1e-9;
            assert_eq!(
                r.status & V_SATURATED != 0,
                at_limit,
                "robot {robot} at {} s: |v| = {}, status {}",
                r.t,
                speed(r.v),
                r.status
            );
            assert!(speed(r.v) <= v_max + 1e-9);
        }
    }
    assert!(
        v_saturated_robots >= traj.robots() / 2,
        "{v_saturated_robots} robots ever at v_max"
    );
    // Lockstep: every robot answers frame 0 before the first tick, so none ever waits, and
    // none brakes; each robot's one status change is out of "waiting" at t = 0.
    let changes = sum["plant"]["status_changes"].as_array().expect("changes");
    assert_eq!(changes.len(), traj.robots(), "{changes:?}");
    for (i, c) in changes.iter().enumerate() {
        assert_eq!(
            (
                c["robot"].as_u64(),
                c["t"].as_f64(),
                &c["waiting"],
                &c["braking"]
            ),
            (
                Some(i as u64),
                Some(0.0),
                &Value::Bool(false),
                &Value::Bool(false)
            )
        );
    }
}

#[test]
fn a_killed_follower_brakes_after_command_timeout_and_the_counters_say_so() {
    // follower-2 killed at t = 1 s (tick 1000, a 100 Hz frame). Its last command answered the
    // frame of tick 990; with command_timeout 0.2 s (200 ticks) it holds through tick 1190
    // and the brake takes over at tick 1191: 3000 − 1191 = 1809 braking ticks.
    let dir = TestDir::new("counters");
    let text =
        every_tick(3.0) + "\n[[faults]]\nat = 1.0\ntarget = \"follower-2\"\naction = \"kill\"\n";
    let run = run_ok(&dir, "run", &text);
    let (traj, sum) = (trajectory(&run), summary(&run));
    assert_eq!(counter(&sum, 2, "braking_ticks"), 1809);
    assert_eq!(rows_with(&traj, 2, BRAKING), 1809);
    assert_eq!(rows_with(&traj, 2, PROCESS_DOWN), 2000);
    for robot in [0, 1, 3, 4, 5, 6, 7, 8] {
        assert_eq!(counter(&sum, robot, "braking_ticks"), 0, "robot {robot}");
    }
    let of_2: Vec<(f64, bool, bool)> = sum["plant"]["status_changes"]
        .as_array()
        .expect("changes")
        .iter()
        .filter(|c| c["robot"] == 2)
        .map(|c| {
            (
                c["t"].as_f64().expect("t"),
                c["braking"] == true,
                c["process_down"] == true,
            )
        })
        .collect();
    assert_eq!(
        of_2,
        vec![(0.0, false, false), (1.0, false, true), (1.191, true, true)]
    );
    let f = &sum["faults"][0];
    assert_eq!(f["braking_at"].as_f64(), Some(1.191), "{f}");
}

#[test]
fn a_follower_is_never_given_the_curve() {
    // Assumption 1: the curve is the leader's alone. The fleet's processes read
    // fleet.resolved.toml, which holds no curve; the leader learns it from the mission.
    let dir = TestDir::new("assumption-1");
    let text = preset("paper-simulation.toml")
        .replace("center = [0.0, 0.0]", "center = [37.125, -21.5]")
        .replace("radius = 200.0", "radius = 173.25");
    let text = set(&text, "", "duration", "8.0");
    let text = set(&text, "summary", "settle_after", "4.0");
    let text = set(&text, "tracker", "rate_hz", "100");
    let run = run_ok(&dir, "run", &text);
    let fleet = std::fs::read_to_string(run.join("fleet.resolved.toml")).expect("fleet file");
    for secret in ["curve", "37.125", "-21.5", "173.25", "circle"] {
        assert!(
            !fleet.contains(secret),
            "fleet.resolved.toml holds {secret:?}:\n{fleet}"
        );
    }
    let parsed = common::scenario::FleetScenario::parse_fleet(&fleet, Path::new("f"))
        .expect("the fleet file parses");
    assert_eq!(parsed.curve, common::scenario::Withheld);
    // The station's own file has it, and the leader did track that curve: 4 s after its
    // start it is on its way to the circle centred at (37.125, −21.5), not to one at the origin.
    let full = std::fs::read_to_string(run.join("scenario.resolved.toml")).expect("resolved");
    assert!(full.contains("173.25") && full.contains("37.125"), "{full}");
    let traj = trajectory(&run);
    let last = &traj.steps.last().expect("rows")[0];
    let from_centre = ((last.q[0] - 37.125).powi(2) + (last.q[1] + 21.5).powi(2)).sqrt();
    assert!(
        (from_centre - 173.25).abs() < 1.0,
        "leader {from_centre} cm from the curve's centre"
    );
    // A follower handed a file with the curve refuses to start (exit code 2, CONFIG_INVALID).
    std::fs::copy(
        run.join("scenario.resolved.toml"),
        run.join("fleet.resolved.toml"),
    )
    .expect("copy");
    for (program, extra) in [
        ("follower", &["--id", "1"][..]),
        ("plant", &[][..]),
        ("tracker", &[][..]),
        ("leader", &[][..]),
    ] {
        let mut c = std::process::Command::new(bin_dir().join(program));
        c.arg("--run").arg(&run).args(extra);
        let ran = run_cmd(c, None);
        assert_eq!(ran.code(), Some(2), "{}", ran.describe());
        assert!(
            ran.stderr().contains("curve must not be in a fleet file"),
            "{}",
            ran.describe()
        );
    }
}

/// The paper's simulation with a noisy camera at 100 Hz and no latency, for 6 s.
fn noisy(velocity: &str) -> String {
    let t = preset("paper-simulation.toml");
    let t = set(&t, "", "duration", "6.0");
    let t = set(&t, "summary", "settle_after", "3.0");
    let t = set(&t, "tracker", "rate_hz", "100");
    let t = set(&t, "tracker", "noise_std", "0.3");
    let t = set(&t, "tracker", "dropout", "0.0");
    set(&t, "tracker", "velocity", velocity)
}

const TRACKER_RESTART: &str =
    "\n[[faults]]\nat = 3.0\ntarget = \"tracker\"\naction = \"restart\"\n";

#[test]
fn a_restarted_tracker_continues_its_noise_stream() {
    // Contract: run with a tracker restart == run without it, byte for byte. In lockstep the
    // restart happens while the plant is paused at tick 3000, before that tick's frame; the new
    // tracker draws frame 300's noise from where (seed, frame, robot) puts it, as the old one
    // would have.
    let dir = TestDir::new("tracker-restart");
    let a = run_ok(&dir, "a", &noisy("\"ideal\""));
    let b = run_ok(&dir, "b", &(noisy("\"ideal\"") + TRACKER_RESTART));
    assert_eq!(summary(&b)["faults"][0]["target"], "tracker");
    let (ta, tb) = (
        std::fs::read(a.join("trajectory.csv")).expect("a"),
        std::fs::read(b.join("trajectory.csv")).expect("b"),
    );
    assert!(ta == tb, "a tracker restart changed the run");
}

#[test]
fn after_a_tracker_restart_velocity_by_differences_withholds_one_frame() {
    // With velocity by differences a restarted tracker has one position per robot and no
    // difference: it withholds that frame (every robot holds its command once) instead of
    // reporting the robots at rest. Without the restart nothing is ever held.
    let dir = TestDir::new("tracker-restart-diff");
    let a = run_ok(&dir, "a", &noisy("\"difference\""));
    let b = run_ok(&dir, "b", &(noisy("\"difference\"") + TRACKER_RESTART));
    let held = |run: &Path| summary(run)["plant"]["commands"]["held"].as_u64();
    assert_eq!(held(&a), Some(0));
    assert_eq!(held(&b), Some(9), "leader and 8 followers, once each");
    // Up to the restart the runs are the same.
    let (ta, tb) = (trajectory(&a), trajectory(&b));
    for (sa, sb) in ta
        .steps
        .iter()
        .zip(&tb.steps)
        .take_while(|(s, _)| s[0].t < 3.0)
    {
        assert_eq!(sa, sb);
    }
}

fn refused(name: &str, scenario: &str, expect: &str) {
    let dir = TestDir::new(name);
    let sc = dir.file("bad.toml", scenario);
    let run = dir.run_dir("run");
    let ran = run_scenario(&sc, &run, &[]);
    assert_eq!(ran.code(), Some(2), "{}", ran.describe());
    assert!(ran.stderr().contains(expect), "{}", ran.describe());
    assert!(!ran.stderr().contains("panicked"), "{}", ran.describe());
    assert!(!run.exists(), "a refused scenario created its run folder");
}

#[test]
fn a_duration_whose_ticks_overflow_is_refused_by_name() {
    refused(
        "overflow",
        "duration = 1e300\n",
        "duration 1e300 s is 1e303 plant ticks",
    );
}

#[test]
fn a_latency_no_frame_outlives_is_refused_by_name() {
    refused(
        "latency",
        "[tracker]\nlatency = 1e9\n",
        "tracker.latency 1e9 s is not shorter than the run",
    );
}

#[test]
fn other_times_whose_ticks_or_clock_overflow_are_refused_by_name() {
    refused(
        "timeout",
        "[plant]\ncommand_timeout = 1e300\n",
        "plant.command_timeout",
    );
    refused(
        "interval",
        "[record]\ntrajectory_interval = 1e300\n",
        "record.trajectory_interval",
    );
    refused(
        "lockstep-timeout",
        "[clock]\nlockstep_timeout = 1e300\n",
        "clock.lockstep_timeout",
    );
    refused("speed", "[clock]\nspeed = 1e-300\n", "clock.speed");
}
