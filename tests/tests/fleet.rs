//! End-to-end: the real binaries, one process per robot, checked from what the robots did.

use std::path::Path;
use tests::*;

fn f(v: &serde_json::Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number in the summary: {x}"))
}

/// A perfect camera: frames every tick, no latency, no noise, true velocities.
fn perfect_camera(text: &str) -> String {
    let t = set(text, "tracker", "rate_hz", "1000");
    let t = set(&t, "tracker", "latency", "0.0");
    let t = set(&t, "tracker", "noise_std", "0.0");
    let t = set(&t, "tracker", "dropout", "0.0");
    set(&t, "tracker", "velocity", "\"ideal\"")
}

/// Contract: fleet in lockstep with a perfect camera == the single-process sampled-data loop
/// (docs/design.md), to 1e-6 cm in position, at every logged step, for every robot.
#[test]
fn lockstep_matches_sampled_data_loop() {
    let dir = TestDir::new("exact");
    let text = perfect_camera(&preset("paper-simulation.toml"));
    let text = set(&text, "", "duration", "20.0");
    let text = set(&text, "summary", "settle_after", "10.0");
    let sc = dir.file("exact.toml", &text);
    let run = dir.run_dir("run");
    run_scenario(&sc, &run, &[]).expect_success();
    let fleet = trajectory(&run);
    let reference = reference::run(&scenario_of_run(&run));
    let worst = max_position_difference(&fleet, &reference);
    assert!(worst <= 1e-6, "fleet and loop differ by {worst} cm");
    assert_eq!(fleet.robots(), 9);
    assert_clean(&run);
}

/// Contract: run A == run B, byte for byte, with the same scenario and seed, with camera noise,
/// latency and dropouts on.
#[test]
fn lockstep_runs_are_byte_identical_with_noise() {
    let dir = TestDir::new("determinism");
    let text = preset("paper-experiment.toml");
    let text = set(&text, "", "duration", "60.0");
    let text = set(&text, "summary", "settle_after", "30.0");
    let text = set(&text, "tracker", "dropout", "0.05");
    let text = set(&text, "tracker", "noise_std", "0.3");
    let sc = dir.file("noisy.toml", &text);
    let (a, b) = (dir.run_dir("a"), dir.run_dir("b"));
    run_scenario(&sc, &a, &[]).expect_success();
    run_scenario(&sc, &b, &[]).expect_success();
    let ta = std::fs::read(a.join("trajectory.csv")).expect("a");
    let tb = std::fs::read(b.join("trajectory.csv")).expect("b");
    assert!(ta.len() > 1000);
    assert!(
        ta == tb,
        "trajectories differ between two runs of the same seed"
    );
    // A different seed gives a different run: the noise is really there.
    let sc2 = dir.file("noisy2.toml", &set(&text, "", "seed", "99"));
    let c = dir.run_dir("c");
    run_scenario(&sc2, &c, &[]).expect_success();
    assert!(std::fs::read(c.join("trajectory.csv")).expect("c") != ta);
    for r in [&a, &b, &c] {
        assert_clean(r);
    }
}

fn check_leader(sum: &serde_json::Value, max_distance: f64, speed_tol: f64, direction: &str) {
    let l = &sum["leader"];
    assert!(
        f(l, &["curve_distance_max"]) <= max_distance,
        "leader off the curve: {l}"
    );
    let target = f(l, &["speed_target"]);
    assert!(
        (f(l, &["speed_mean"]) - target).abs() <= speed_tol * target,
        "leader speed: {l}"
    );
    assert_eq!(l["circulation"], direction, "{l}");
}

fn check_followers(sum: &serde_json::Value, r_in: f64, r_out: f64, tol: f64, direction: &str) {
    for fl in sum["followers"].as_array().expect("followers") {
        let (lo, hi) = (f(fl, &["rho_min"]), f(fl, &["rho_max"]));
        assert!(
            lo >= r_in - tol && hi <= r_out + tol,
            "follower left the ring: {fl}"
        );
        assert_eq!(fl["circulation"], direction, "{fl}");
    }
}

/// Figs. 5–8 on real processes: the leader on the circle at ω/b, every follower in the ring,
/// no two followers closer than r_d after settling, everyone clockwise.
#[test]
fn paper_simulation_reproduces_figures_5_to_8() {
    let dir = TestDir::new("paper-sim");
    let run = dir.run_dir("run");
    let sc = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-simulation.toml");
    let ran = run_scenario(&sc, &run, &[]).expect_success();
    let sum = summary(&run);
    check_leader(&sum, 0.5, 0.01, "clockwise");
    // within 1% at every logged step, not only on average
    assert!(
        f(&sum["leader"], &["speed_error_max_percent"]) <= 1.0,
        "{}",
        sum["leader"]
    );
    check_followers(&sum, 20.0, 60.0, 0.5, "clockwise");
    let after = f(&sum["plant"], &["min_pairwise_after_settle", "distance"]);
    assert!(
        after >= 10.0,
        "followers closer than r_d after settling: {after}"
    );
    // Fig. 8 holds over the whole run, the transient included (paper_claims.rs names any
    // breach); the plant's minimum and its count of steps below r_d agree.
    let whole = f(&sum["plant"], &["min_pairwise", "distance"]);
    assert!(
        whole >= 10.0,
        "followers closer than r_d in the transient: {whole}"
    );
    let below = sum["plant"]["steps_below_safe_distance"]
        .as_u64()
        .expect("count");
    let events = sum["plant"]["below_safe_distance"]
        .as_array()
        .expect("events");
    let event_steps: u64 = events
        .iter()
        .map(|e| e["steps"].as_u64().unwrap_or(0))
        .sum();
    assert_eq!(below, event_steps);
    assert_eq!(below == 0, whole >= 10.0);
    // The plant's timing adds up: 300 s in 300 000 ticks, at simulated / wall seconds.
    let p = &sum["plant"];
    assert_eq!(
        (p["ticks"].as_u64(), f(p, &["simulated_seconds"])),
        (Some(300_000), 300.0)
    );
    let speedup = f(p, &["speedup"]);
    assert!(
        (speedup * f(p, &["wall_seconds"]) - 300.0).abs() < 1e-6 * 300.0,
        "{p}"
    );
    assert!(ran.stdout().contains("real time"), "{}", ran.describe());
    assert_clean(&run);
}

/// Figs. 9–12 with a webcam-like tracker: noise, latency, dropouts, velocity by differences.
#[test]
fn paper_experiment_reproduces_figures_9_to_12() {
    let dir = TestDir::new("paper-exp");
    let run = dir.run_dir("run");
    let sc = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper-experiment.toml");
    run_scenario(&sc, &run, &[]).expect_success();
    let sum = summary(&run);
    // Camera noise of 1 mm differentiated at 30 Hz shakes the leader; it still holds the circle.
    check_leader(&sum, 1.5, 0.05, "clockwise");
    // Without compensation the followers ride the outer circle (Remark 3).
    check_followers(&sum, 20.0, 40.0, 1.5, "counter-clockwise");
    assert!(f(&sum["plant"], &["min_pairwise_after_settle", "distance"]) >= 10.0);
    assert_clean(&run);
}

/// The leader also tracks an ellipse, f = ((x−cx)/a)² + ((y−cy)/b)² − 1.
#[test]
fn leader_tracks_an_ellipse() {
    let dir = TestDir::new("ellipse");
    let text = preset("paper-simulation.toml");
    let text = set(&text, "", "duration", "120.0");
    let text = set(&text, "summary", "settle_after", "80.0");
    let text = set(&text, "tracker", "rate_hz", "100");
    let text = set(&text, "curve", "kind", "\"ellipse\"");
    let text = text.replace("radius = 200.0", "semi_axes = [200.0, 120.0]");
    let text = set(&text, "leader", "k", "8e4");
    let sc = dir.file("ellipse.toml", &text);
    let run = dir.run_dir("run");
    run_scenario(&sc, &run, &[]).expect_success();
    let sum = summary(&run);
    let l = &sum["leader"];
    assert!(f(l, &["curve_distance_max"]) <= 0.5, "{l}");
    assert_eq!(l["circulation"], "clockwise");
    check_followers(&sum, 20.0, 60.0, 0.5, "clockwise");
    assert_clean(&run);
}

/// Realtime: the plant on absolute deadlines at 4× speed, the camera at 100 Hz; the same checks
/// with tolerances a few times looser.
#[test]
fn realtime_fleet_keeps_the_paper_checks_at_speed_4() {
    let dir = TestDir::new("realtime");
    let text = preset("paper-simulation.toml");
    let text = set(&text, "tracker", "rate_hz", "100");
    let text = set(&text, "summary", "settle_after", "30.0");
    let sc = dir.file("rt.toml", &text);
    let run = dir.run_dir("run");
    run_scenario(
        &sc,
        &run,
        &["--clock", "realtime", "--speed", "4", "--duration", "60"],
    )
    .expect_success();
    let sum = summary(&run);
    assert_eq!(sum["clock"], "realtime");
    check_leader(&sum, 2.0, 0.04, "clockwise");
    // Within 2 cm of the ring unless avoidance acts: a realtime run's trajectory is not the
    // same from run to run, and in the ones looked at every dip past r₁ came with another
    // follower within R_d (CI saw one of 2.3 cm).
    let s = scenario_of_run(&run);
    let followers: Vec<usize> = (1..=s.follower_count()).collect();
    let strayed = strays_from_ring(
        &trajectory(&run),
        &s,
        &followers,
        (s.settle_after, s.duration),
        2.0,
    );
    assert!(strayed.is_none(), "{strayed:?}");
    for fl in sum["followers"].as_array().expect("followers") {
        assert_eq!(fl["circulation"], "clockwise", "{fl}");
    }
    assert!(f(&sum["plant"], &["min_pairwise_after_settle", "distance"]) >= 10.0 - 2.0);
    // Timing is reported, not bounded (these machines are shared), but it must be consistent:
    // the percentiles are ordered, and the share of ticks that started more than a period
    // (250 µs at 4×) late agrees with where the period falls among them.
    let p = &sum["plant"];
    let lat = |q: &str| f(p, &["tick_lateness", q]);
    let (p50, p90, p99, max) = (lat("p50_us"), lat("p90_us"), lat("p99_us"), lat("max_us"));
    assert!(
        0.0 < p50 && p50 <= p90 && p90 <= p99 && p99 <= lat("p999_us") && lat("p999_us") <= max,
        "{p}"
    );
    assert!(max <= 1e6 * f(p, &["wall_seconds"]), "{p}");
    let ticks = p["ticks"].as_u64().expect("ticks") as f64;
    let misses = p["deadline_misses"].as_u64().expect("deadline_misses") as f64 / ticks;
    let period_us = 1e6 / (1000.0 * 4.0);
    // HDR percentiles hold 3 significant digits: 1 % margins.
    if p50 > 1.01 * period_us {
        assert!(
            misses >= 0.5,
            "p50 {p50} µs but {misses} of ticks missed: {p}"
        );
    }
    if p90 < 0.99 * period_us {
        assert!(
            misses <= 0.1,
            "p90 {p90} µs but {misses} of ticks missed: {p}"
        );
    }
    if max < 0.99 * period_us {
        assert_eq!(misses, 0.0, "{p}");
    }
    let speed = f(&sum["plant"], &["speedup"]);
    assert!((speed - 4.0).abs() < 0.4, "realtime at 4× ran at {speed}×");
    // Every hop of a frame's life is measured, from the messages' CLOCK_MONOTONIC stamps.
    for hop in common::latency::HOPS {
        let h = &sum["latency"][hop];
        assert!(h["count"].as_u64().unwrap_or(0) > 100, "{hop}: {h}");
        let (p50, p99, max) = (f(h, &["p50_us"]), f(h, &["p99_us"]), f(h, &["max_us"]));
        assert!(0.0 < p50 && p50 <= p99 && p99 <= max, "{hop}: {h}");
    }
    assert_clean(&run);
}

/// Two runs at once, in different folders, each with its own correct result.
#[test]
fn two_runs_at_once_do_not_see_each_other() {
    let dir = TestDir::new("isolation");
    let base = perfect_camera(&preset("paper-simulation.toml"));
    let base = set(&base, "", "duration", "8.0");
    let base = set(&base, "summary", "settle_after", "4.0");
    let sa = dir.file("a.toml", &set(&base, "", "seed", "11"));
    let sb = dir.file(
        "b.toml",
        &set(&set(&base, "", "seed", "12"), "followers", "count", "5").replace(
            "b = [1.75, 2.25, 2.75, 3.25, 3.75, 4.25, 4.75, 1.75]",
            "b = 2.5",
        ),
    );
    let (ra, rb) = (dir.run_dir("a"), dir.run_dir("b"));
    let (ra2, rb2) = (ra.clone(), rb.clone());
    let ta = std::thread::spawn(move || run_scenario(&sa, &ra2, &[]));
    let tb = std::thread::spawn(move || run_scenario(&sb, &rb2, &[]));
    ta.join().expect("a").expect_success();
    tb.join().expect("b").expect_success();
    for run in [&ra, &rb] {
        let fleet = trajectory(run);
        let worst = max_position_difference(&fleet, &reference::run(&scenario_of_run(run)));
        assert!(
            worst <= 1e-6,
            "{}: differs from its own loop by {worst}",
            run.display()
        );
        assert_clean(run);
    }
    assert_eq!(trajectory(&ra).robots(), 9);
    assert_eq!(trajectory(&rb).robots(), 6);
}
