//! The paper's claims (Lin, Sanchez-Porras & Liu 2015), each checked end to end on the real
//! binaries, one process per robot, from what the robots did (`trajectory.csv`) and what the
//! station measured (`summary.json`). docs/paper-claims.md states each check
//! and the figure it measured. Fleets are short in simulated time and run in lockstep.

use common::scenario::Scenario;
use common::trajectory::Trajectory;
use serde_json::Value;
use std::f64::consts::TAU;
use std::sync::OnceLock;
use tests::*;

/// What a finished run left, read into memory (its folder is removed once it passed).
struct Fleet {
    sum: Value,
    traj: Trajectory,
    s: Scenario,
}

fn fly(name: &str, text: &str) -> Fleet {
    let dir = TestDir::new(name);
    let sc = dir.file(&format!("{name}.toml"), text);
    let run = dir.run_dir("run");
    run_scenario(&sc, &run, &[]).expect_success();
    assert_clean(&run);
    Fleet {
        sum: summary(&run),
        traj: trajectory(&run),
        s: scenario_of_run(&run),
    }
}

fn num(v: &Value, path: &[&str]) -> f64 {
    let mut x = v;
    for p in path {
        x = &x[*p];
    }
    x.as_f64()
        .unwrap_or_else(|| panic!("{path:?} is not a number: {x}"))
}

fn with(text: &str, changes: &[(&str, &str, &str)]) -> String {
    changes
        .iter()
        .fold(text.to_string(), |t, (section, key, value)| {
            set(&t, section, key, value)
        })
}

/// The paper's simulation (Section 4, Figs. 5–8) as shipped: a perfect 1 kHz camera, so the
/// fleet equals the sampled-data loop and can be held against the independent reference.
/// 30 s hold the transient (the leader reaches the curve at about 4 s) and 15 settled seconds.
fn simulation() -> &'static Fleet {
    static RUN: OnceLock<Fleet> = OnceLock::new();
    RUN.get_or_init(|| {
        let text = with(
            &preset("paper-simulation.toml"),
            &[
                ("", "duration", "30.0"),
                ("summary", "settle_after", "15.0"),
            ],
        );
        fly("claims-sim", &text)
    })
}

/// The paper's experiment (Figs. 9–12) as shipped, whole: 300 s at its 30 Hz camera.
fn experiment() -> &'static Fleet {
    static RUN: OnceLock<Fleet> = OnceLock::new();
    RUN.get_or_init(|| fly("claims-exp", &preset("paper-experiment.toml")))
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Every breach of r_d the plant saw, at every tick, named: pair, time, depth.
fn breaches(f: &Fleet) -> Vec<String> {
    let r_d = f.s.barrier.safe_distance;
    f.sum["plant"]["below_safe_distance"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|e| {
            format!(
                "followers {} and {} from {:.3} s to {:.3} s, closest {:.3} cm ({:.3} cm inside r_d)",
                e["a"],
                e["b"],
                num(e, &["t_start"]),
                num(e, &["t_end"]),
                num(e, &["min_distance"]),
                r_d - num(e, &["min_distance"])
            )
        })
        .collect()
}

fn assert_no_pair_closer_than_r_d_over_the_whole_run(f: &Fleet) {
    let r_d = f.s.barrier.safe_distance;
    let b = breaches(f);
    assert!(
        b.is_empty(),
        "{} breach(es) of r_d = {r_d} cm:\n{}",
        b.len(),
        b.join("\n")
    );
    // The plant looks at every tick from t = 0, the transient included.
    let plant_min = num(&f.sum["plant"], &["min_pairwise", "distance"]);
    assert!(plant_min >= r_d, "closest approach {plant_min} cm");
    assert_eq!(f.sum["plant"]["steps_below_safe_distance"], 0);
    // And the logged steps, from the trajectory itself.
    let mut logged = f64::INFINITY;
    for st in &f.traj.steps {
        for i in 1..st.len() {
            for j in i + 1..st.len() {
                logged = logged.min(dist(st[i].q, st[j].q));
            }
        }
    }
    assert!(logged >= r_d, "closest logged approach {logged} cm");
}

/// Fig. 5 and Proposition 1: the overshoot where the leader reaches the curve, computed here
/// from a trajectory: the farthest the leader gets past a circle of radius r after first
/// reaching it, before it comes back to its start's side.
fn circle_overshoot(traj: &Trajectory, center: [f64; 2], r: f64) -> (f64, f64) {
    let side = |q: [f64; 2]| dist(q, center) > r;
    let start = side(traj.steps[0][0].q);
    let reach = traj
        .steps
        .iter()
        .position(|st| side(st[0].q) != start)
        .expect("the leader reaches the curve");
    let mut best = (0.0, 0.0);
    for st in &traj.steps[reach..] {
        if side(st[0].q) == start {
            break;
        }
        let d = (dist(st[0].q, center) - r).abs();
        if d > best.0 {
            best = (d, st[0].t);
        }
    }
    best
}

#[test]
fn fig_5_the_leader_overshoots_the_curve_as_the_independent_loop_does() {
    let f = simulation();
    let (r, c) = (200.0, [0.0, 0.0]);
    let reference = reference::run(&f.s);
    // The fleet is the sampled-data loop (lockstep_matches_sampled_data_loop), here too.
    let worst = max_position_difference(&f.traj, &reference);
    assert!(worst <= 1e-6, "fleet and loop differ by {worst} cm");
    let (fleet, at) = circle_overshoot(&f.traj, c, r);
    let (loop_, loop_at) = circle_overshoot(&reference, c, r);
    assert!(
        (fleet - loop_).abs() <= 1e-6 && at == loop_at,
        "fleet {fleet} cm at {at} s, loop {loop_} cm at {loop_at} s"
    );
    // An overshoot of the transient, not the steady orbit 0.005 cm outside C (the tracking
    // term supplies the centripetal acceleration, control.rs): a hundred times that at least.
    assert!(fleet >= 0.5, "overshoot {fleet} cm");
    // The summary reports the same figure from the same data.
    let l = &f.sum["leader"];
    assert!((num(l, &["overshoot"]) - fleet).abs() < 1e-9, "{l}");
    assert_eq!(num(l, &["overshoot_at"]), at, "{l}");
    eprintln!(
        "Fig. 5: reaches C at {} s, overshoot {fleet:.3} cm at {at} s ({:.2}% of its start's distance); fleet − loop ≤ {worst:e} cm",
        num(l, &["reached_curve_at"]),
        num(l, &["overshoot_percent"])
    );
}

#[test]
fn fig_5_the_overshoot_is_adjusted_by_the_damping_and_the_tracking_gain() {
    // "The percentage of overshoot is adjustable by tuning b_ℓ and k_ℓ": the independent loop
    // alone (a leader ignores its followers), more damping less overshoot, a stiffer tracking
    // term more. Linearised about C the radial motion has ζ = b/(2·√(8kr²)): 0.625 for the
    // paper's gains, 1.25 (no oscillation) for b = 10.
    let base = with(
        &preset("paper-simulation.toml"),
        &[
            ("", "duration", "20.0"),
            ("summary", "settle_after", "10.0"),
            ("followers", "count", "1"),
            ("followers", "b", "2.0"),
        ],
    );
    let overshoot = |changes: &[(&str, &str, &str)]| {
        let s = Scenario::parse(
            &with(&base, changes),
            std::path::Path::new("b"),
            &Default::default(),
        )
        .expect("valid");
        circle_overshoot(&reference::run(&s), [0.0, 0.0], 200.0).0
    };
    let by_b: Vec<f64> = ["2.5", "5.0", "10.0"]
        .iter()
        .map(|b| overshoot(&[("leader", "b", b)]))
        .collect();
    let by_k: Vec<f64> = ["2.5e-5", "5e-5", "1e-4"]
        .iter()
        .map(|k| overshoot(&[("leader", "k", k)]))
        .collect();
    assert!(
        by_b[0] > by_b[1] && by_b[1] > by_b[2],
        "b 2.5, 5, 10: {by_b:?}"
    );
    assert!(
        by_k[0] < by_k[1] && by_k[1] < by_k[2],
        "k 2.5e-5, 5e-5, 1e-4: {by_k:?}"
    );
    eprintln!("Fig. 5 overshoot, cm: b = 2.5, 5, 10 → {by_b:?}; k = 2.5e-5, 5e-5, 1e-4 → {by_k:?}");
}

#[test]
fn fig_8_no_two_followers_come_closer_than_r_d_over_the_whole_simulation() {
    let f = simulation();
    assert_no_pair_closer_than_r_d_over_the_whole_run(f);
    eprintln!(
        "Fig. 8: closest {:.2} cm at {} s (followers {} and {})",
        num(&f.sum["plant"], &["min_pairwise", "distance"]),
        num(&f.sum["plant"], &["min_pairwise", "t"]),
        f.sum["plant"]["min_pairwise"]["a"],
        f.sum["plant"]["min_pairwise"]["b"]
    );
}

#[test]
fn fig_12_no_two_followers_come_closer_than_r_d_over_the_whole_experiment() {
    let f = experiment();
    assert_no_pair_closer_than_r_d_over_the_whole_run(f);
    eprintln!(
        "Fig. 12: closest {:.2} cm at {:.2} s",
        num(&f.sum["plant"], &["min_pairwise", "distance"]),
        num(&f.sum["plant"], &["min_pairwise", "t"])
    );
}

/// Figs. 7 and 11: when each follower first enters the ring, and how far it strays from it
/// after that. The deepest a follower can go past an edge is bounded by the actuator: arriving
/// at the speed limit and braking at the input limit it travels v_max²/(2·u_max) past it.
fn enters_the_ring_and_keeps_to_it(f: &Fleet) -> Vec<(usize, f64, f64)> {
    let (r_in, r_out) = (f.s.ring.r_inner, f.s.ring.r_outer);
    let (v, u) = (
        f.s.plant.v_max.expect("v_max"),
        f.s.plant.u_max.expect("u_max"),
    );
    let reach = v * v / (2.0 * u);
    let mut out = vec![];
    for fl in f.sum["followers"].as_array().expect("followers") {
        let i = fl["robot"].as_u64().expect("robot") as usize;
        let entered = fl["entered_ring_at"]
            .as_f64()
            .unwrap_or_else(|| panic!("follower {i} never enters the ring: {fl}"));
        assert!(
            entered < f.s.settle_after,
            "follower {i} enters only at {entered} s"
        );
        // From the trajectory: the first logged step inside, and the worst excursion after it.
        let rho = |st: &Vec<common::trajectory::Row>| dist(st[i].q, st[0].q);
        let first = f
            .traj
            .steps
            .iter()
            .position(|st| (r_in..=r_out).contains(&rho(st)))
            .expect("inside once");
        assert_eq!(f.traj.steps[first][0].t, entered);
        let worst = f.traj.steps[first..]
            .iter()
            .map(|st| (r_in - rho(st)).max(rho(st) - r_out).max(0.0))
            .fold(0.0, f64::max);
        assert!(
            worst <= reach,
            "follower {i} strays {worst} cm out of the ring after entering it (bound {reach} cm)"
        );
        out.push((i, entered, worst));
    }
    out
}

#[test]
fn fig_7_every_follower_enters_the_ring_within_the_transient_and_keeps_to_it() {
    let got = enters_the_ring_and_keeps_to_it(simulation());
    eprintln!("Fig. 7 (follower, enters at s, strays cm): {got:?}");
}

#[test]
fn fig_11_every_follower_of_the_experiment_enters_the_ring_and_keeps_to_it() {
    let got = enters_the_ring_and_keeps_to_it(experiment());
    eprintln!("Fig. 11 (follower, enters at s, strays cm): {got:?}");
}

/// Proposition 5: laps around the leader after settling, from the unwrapped angle of
/// q_i − q_ℓ at every logged step, in the sense of ω_fi (positive ω clockwise), against the
/// designed circulation: speed ω_fi/b_fi relative to the leader (Proposition 2's argument
/// applied to eq. 20) at the follower's mean radius. Neighbours that ride together share one
/// speed (followers 6 and 7 of the simulation on r₁), hence 25 %.
fn laps_in_the_sense_of_omega(f: &Fleet) -> Vec<(usize, f64, f64)> {
    let settled: Vec<&Vec<common::trajectory::Row>> = f
        .traj
        .steps
        .iter()
        .filter(|st| st[0].t >= f.s.settle_after)
        .collect();
    let seconds = settled.last().expect("settled steps")[0].t - settled[0][0].t;
    let mut out = vec![];
    for (k, spec) in f.s.followers.iter().enumerate() {
        let i = k + 1;
        let (mut angle, mut last, mut rho_sum) = (0.0, None::<f64>, 0.0);
        for st in &settled {
            let d = [st[i].q[0] - st[0].q[0], st[i].q[1] - st[0].q[1]];
            let a = d[1].atan2(d[0]);
            if let Some(l) = last {
                let mut step = a - l;
                while step > std::f64::consts::PI {
                    step -= TAU;
                }
                while step < -std::f64::consts::PI {
                    step += TAU;
                }
                angle += step;
            }
            last = Some(a);
            rho_sum += dist(st[i].q, st[0].q);
        }
        let laps = angle / TAU;
        let rho = rho_sum / settled.len() as f64;
        let designed = -spec.gains.omega / spec.gains.b * seconds / (TAU * rho);
        assert!(
            laps * designed > 0.0 && (laps - designed).abs() <= 0.25 * designed.abs(),
            "follower {i}: {laps:.3} laps in {seconds} s, designed {designed:.3} (ω = {}, b = {}, ρ ≈ {rho:.1} cm)",
            spec.gains.omega,
            spec.gains.b
        );
        let reported = num(&f.sum["followers"][k], &["laps_after_settle"]);
        assert!((reported - laps).abs() < 1e-9, "summary says {reported}");
        out.push((i, laps, designed));
    }
    out
}

#[test]
fn proposition_5_followers_lap_the_leader_clockwise_in_the_simulation() {
    let got = laps_in_the_sense_of_omega(simulation());
    assert!(got.iter().all(|(_, laps, _)| *laps < 0.0));
    eprintln!("Proposition 5, simulation (follower, laps, designed): {got:?}");
}

#[test]
fn proposition_5_followers_lap_the_leader_counter_clockwise_in_the_experiment() {
    let got = laps_in_the_sense_of_omega(experiment());
    // ω_f = −1.5: counter-clockwise while the leader goes clockwise (Fig. 10).
    assert!(got.iter().all(|(_, laps, _)| *laps > 0.0));
    assert!(num(&experiment().sum["leader"], &["laps_after_settle"]) < 0.0);
    eprintln!("Proposition 5, experiment (follower, laps, designed): {got:?}");
}

/// Recomputes Assumption 4 from the trajectory: at each settled logged step, is the leader
/// slower than every follower? Returns (fraction that holds, first failure (t, robot)).
fn assumption_4(f: &Fleet) -> (f64, Option<(f64, usize)>) {
    let speed = |r: &common::trajectory::Row| (r.v[0] * r.v[0] + r.v[1] * r.v[1]).sqrt();
    let settled: Vec<_> = f
        .traj
        .steps
        .iter()
        .filter(|st| st[0].t >= f.s.settle_after)
        .collect();
    let mut holds = 0;
    let mut first = None;
    for st in &settled {
        let slowest = st[1..]
            .iter()
            .min_by(|a, b| speed(a).total_cmp(&speed(b)))
            .expect("followers");
        if speed(&st[0]) < speed(slowest) {
            holds += 1;
        } else if first.is_none() {
            first = Some((st[0].t, slowest.robot));
        }
    }
    (holds as f64 / settled.len() as f64, first)
}

#[test]
fn proposition_4_assumption_4_holds_throughout_the_settled_simulation() {
    let f = simulation();
    let (fraction, first) = assumption_4(f);
    let a4 = &f.sum["assumption_4"];
    assert_eq!(
        (fraction, first),
        (1.0, None),
        "the leader is not slower than every follower: {a4}"
    );
    assert_eq!(num(a4, &["holds_fraction_after_settle"]), 1.0, "{a4}");
    // The margin: the leader cruises at ω_ℓ/b_ℓ = 4 cm/s, the slowest follower is several times
    // faster.
    eprintln!(
        "Assumption 4, simulation: leader ≤ {:.2} cm/s, followers ≥ {:.2} cm/s after settling; whole run {:.1}% (at rest at t = 0 it fails)",
        num(a4, &["leader_speed_max_after_settle"]),
        num(a4, &["follower_speed_min_after_settle"]),
        100.0 * num(a4, &["holds_fraction"])
    );
}

#[test]
fn proposition_4_assumption_4_fails_in_the_experiment_and_the_summary_says_when() {
    // The experiment's leader cruises at 1 cm/s, its followers at 2 cm/s relative to it: a
    // follower running against the leader's motion moves at about 1 cm/s, no faster than the
    // leader, and camera noise does the rest. The followers keep to the ring anyway
    // (fig_11_…): the condition is sufficient, not necessary.
    let f = experiment();
    let (fraction, first) = assumption_4(f);
    let a4 = &f.sum["assumption_4"];
    assert!(fraction < 1.0, "it holds throughout: {a4}");
    assert!(
        (num(a4, &["holds_fraction_after_settle"]) - fraction).abs() < 1e-12,
        "{a4}"
    );
    let (t, robot) = first.expect("a failure");
    assert_eq!(num(a4, &["first_failure_after_settle", "t"]), t, "{a4}");
    assert_eq!(
        a4["first_failure_after_settle"]["robot"].as_u64(),
        Some(robot as u64),
        "{a4}"
    );
    eprintln!(
        "Assumption 4, experiment: holds at {:.1}% of settled steps, fails {} times, first at {t} s (follower {robot}); leader ≤ {:.2} cm/s, followers ≥ {:.2} cm/s",
        100.0 * fraction,
        a4["failures_after_settle"],
        num(a4, &["leader_speed_max_after_settle"]),
        num(a4, &["follower_speed_min_after_settle"])
    );
}

/// The paper's simulation around a leader parked at rest on C with ω_ℓ = 0: every term of
/// eq. (2) is zero there, so it never moves. `follower_omega` replaces ω_fi.
fn stationary_leader(name: &str, follower_omega: &str) -> Fleet {
    let text = with(
        &preset("paper-simulation.toml"),
        &[
            ("", "duration", "20.0"),
            ("summary", "settle_after", "10.0"),
            ("leader", "omega", "0.0"),
            ("leader", "start", "[200.0, 0.0]"),
            ("followers", "omega", follower_omega),
        ],
    );
    let f = fly(name, &text);
    for st in &f.traj.steps {
        assert_eq!(st[0].q, [200.0, 0.0], "the leader moved at {} s", st[0].t);
    }
    assert_eq!(f.sum["leader"]["circulation"], "none");
    f
}

/// Largest |v| and largest |v_⊥| (along q_i − q_ℓ) of any follower over [from, to).
fn speeds(f: &Fleet, from: f64, to: f64) -> (f64, f64) {
    let (mut speed, mut radial): (f64, f64) = (0.0, 0.0);
    for st in f
        .traj
        .steps
        .iter()
        .filter(|st| st[0].t >= from && st[0].t < to)
    {
        for r in &st[1..] {
            let d = [r.q[0] - st[0].q[0], r.q[1] - st[0].q[1]];
            let n = (d[0] * d[0] + d[1] * d[1]).sqrt();
            speed = speed.max((r.v[0] * r.v[0] + r.v[1] * r.v[1]).sqrt());
            radial = radial.max(((r.v[0] * d[0] + r.v[1] * d[1]) / n).abs());
        }
    }
    (speed, radial)
}

#[test]
fn proposition_3_followers_converge_around_a_stationary_leader_and_avoid_each_other() {
    // Proposition 3 with the simulation's circulating followers (ω_f = 100): they converge to
    // the ring and Ω is avoided over the whole run.
    let f = stationary_leader("claims-still", "100.0");
    assert_no_pair_closer_than_r_d_over_the_whole_run(&f);
    let got = enters_the_ring_and_keeps_to_it(&f);
    // The proof's v_⊥ → 0 sets the circulation aside; here followers at different radii
    // circulate at different angular speeds, keep meeting within R_d, and each meeting is a
    // radial push: v_⊥ does not vanish (docs/deviations.md). Measured, not asserted.
    let (_, radial) = speeds(&f, f.s.settle_after, f.s.duration);
    eprintln!(
        "Proposition 3, still leader: (follower, enters at s, strays cm) {got:?}; |v_⊥| up to {radial:.2} cm/s after settling"
    );
}

#[test]
fn proposition_3_without_circulation_followers_come_to_rest_in_the_ring_and_the_breach_is_named() {
    // Proposition 3 as its proof treats it, without u_c (ω_f = 0): the followers converge to
    // the ring and come to rest (v_⊥ → 0, Barbalat). But Ω is not avoided here: two followers
    // rushing into the ring pass the barrier while the input limit (u_max) clips the avoidance,
    // and the paper's gradient is zero inside r_d, so nothing pushes them apart again. The test
    // names every breach and holds the plant's report against the trajectory; if the barrier
    // ever holds here, docs/deviations.md is stale and this test says so.
    let f = stationary_leader("claims-still-no-circulation", "0.0");
    let got = enters_the_ring_and_keeps_to_it(&f);
    let (early, _) = speeds(&f, 4.0, 6.0);
    let (late, _) = speeds(&f, f.s.duration - 2.0, f.s.duration);
    assert!(
        late < 0.1 && late < 0.1 * early,
        "followers still move at {late} cm/s (at {early} cm/s at 4–6 s)"
    );
    let named = breaches(&f);
    assert!(
        !named.is_empty(),
        "no breach of r_d: the barrier held; update docs/deviations.md and docs/paper-claims.md (Proposition 3)"
    );
    let r_d = f.s.barrier.safe_distance;
    for e in f.sum["plant"]["below_safe_distance"]
        .as_array()
        .expect("events")
    {
        let (a, b) = (
            e["a"].as_u64().expect("a") as usize,
            e["b"].as_u64().expect("b") as usize,
        );
        let (t0, t1, closest) = (
            num(e, &["t_start"]),
            num(e, &["t_end"]),
            num(e, &["min_distance"]),
        );
        for st in f
            .traj
            .steps
            .iter()
            .filter(|st| st[0].t >= t0 && st[0].t <= t1)
        {
            let d = dist(st[a].q, st[b].q);
            assert!(
                d < r_d && d >= closest,
                "at {} s followers {a} and {b} are {d} cm apart: {e}",
                st[0].t
            );
        }
    }
    eprintln!(
        "Proposition 3 without circulation: (follower, enters at s, strays cm) {got:?}; at rest ({late:.3} cm/s at the end); breaches: {}",
        named.join("; ")
    );
}

#[test]
fn proposition_3_holds_with_a_leader_circulating_counter_clockwise() {
    // ω_ℓ < 0: "counterclockwise if ω_ℓ < 0" (below eq. 5). The followers keep their own sense.
    let text = with(
        &preset("paper-simulation.toml"),
        &[
            ("", "duration", "30.0"),
            ("summary", "settle_after", "15.0"),
            ("leader", "omega", "-20.0"),
        ],
    );
    let f = fly("claims-ccw", &text);
    let l = &f.sum["leader"];
    assert_eq!(l["circulation"], "counter-clockwise", "{l}");
    // 15 s at ω/b = 4 cm/s on the 200 cm circle.
    let designed = 4.0 * 15.0 / (TAU * 200.0);
    assert!(
        (num(l, &["laps_after_settle"]) - designed).abs() < 0.01 * designed,
        "{l}"
    );
    assert!(num(l, &["curve_distance_max"]) < 0.01, "{l}");
    assert_no_pair_closer_than_r_d_over_the_whole_run(&f);
    let entered = enters_the_ring_and_keeps_to_it(&f);
    let laps = laps_in_the_sense_of_omega(&f);
    assert!(laps.iter().all(|(_, l, _)| *l < 0.0), "{laps:?}");
    eprintln!(
        "Proposition 3, counter-clockwise leader: {:.3} laps; followers {entered:?}, laps {laps:?}",
        num(l, &["laps_after_settle"])
    );
}

#[test]
fn remark_2_compensation_keeps_followers_off_the_outer_circle_and_remark_3_without_it_they_ride_it()
{
    // The same fleet with compensation c = 1 (Remark 2) and without (Remark 3), 60 s: the
    // followers without it take about 40 s to drift out to r₁.
    let base = with(
        &preset("paper-simulation.toml"),
        &[
            ("", "duration", "60.0"),
            ("summary", "settle_after", "40.0"),
        ],
    );
    let with_c = fly(
        "claims-remark2",
        &set(&base, "followers", "centripetal", "1.0"),
    );
    let without = fly(
        "claims-remark3",
        &set(&base, "followers", "centripetal", "0.0"),
    );
    let rho = |f: &Fleet| -> Vec<f64> {
        f.sum["followers"]
            .as_array()
            .expect("followers")
            .iter()
            .map(|fl| num(fl, &["rho_mean"]))
            .collect()
    };
    let (r_in, r_out) = (with_c.s.ring.r_inner, with_c.s.ring.r_outer);
    let outer_band = r_out - 0.05 * (r_out - r_in);
    let (a, b) = (rho(&with_c), rho(&without));
    // Remark 3: without compensation every follower rides the outer circle.
    assert!(
        b.iter().all(|r| *r >= outer_band),
        "without compensation: mean ρ {b:?}"
    );
    // Remark 2: with it the fleet keeps off the outer circle on average, and the radii differ
    // by follower (they depend on b_fi through the spin-up, docs/deviations.md).
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let spread = |v: &[f64]| {
        v.iter().cloned().fold(f64::MIN, f64::max) - v.iter().cloned().fold(f64::MAX, f64::min)
    };
    assert!(
        mean(&a) <= mean(&b) - 10.0,
        "with compensation mean ρ {a:?}, without {b:?}"
    );
    assert!(
        spread(&a) >= 0.5 * (r_out - r_in),
        "with compensation {a:?}"
    );
    assert!(
        spread(&b) <= 0.05 * (r_out - r_in),
        "without compensation {b:?}"
    );
    let riding = a.iter().filter(|r| **r >= outer_band).count();
    eprintln!(
        "Remark 2 (c = 1) mean ρ per follower {a:.2?} (mean {:.2}, {riding} of 8 on the outer circle); Remark 3 (c = 0) {b:.2?} (mean {:.2})",
        mean(&a),
        mean(&b)
    );
}
