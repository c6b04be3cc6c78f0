//! The run's summary: what a reviewer checks against the paper (DESIGN.md, "Running").

use common::control::{cross_z, V2};
use common::scenario::Scenario;
use common::trajectory::Trajectory;
use serde::Serialize;
use serde_json::Value;

#[derive(Debug, Clone, Serialize)]
pub struct LeaderSummary {
    /// Distance to the curve after `settle_after`, cm.
    pub curve_distance_rms: f64,
    pub curve_distance_max: f64,
    /// |v| after settling, cm/s, against ω_ℓ/b_ℓ (Proposition 2).
    pub speed_mean: f64,
    pub speed_min: f64,
    pub speed_max: f64,
    pub speed_target: f64,
    pub speed_error_max_percent: f64,
    pub circulation: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct FollowerSummary {
    pub robot: usize,
    pub name: String,
    /// Fraction of logged steps with r_inner ≤ ρ ≤ r_outer, over the whole run and after settling.
    pub inside_ring_fraction: f64,
    pub inside_ring_fraction_after_settle: f64,
    /// First logged time inside the ring, s.
    pub entered_ring_at: Option<f64>,
    /// From this time on it never left the ring, s.
    pub stays_inside_from: Option<f64>,
    /// ρ = |q_i − q_ℓ| after settling, cm.
    pub rho_min: f64,
    pub rho_max: f64,
    /// Around the leader, after settling.
    pub circulation: String,
}

#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub clock: String,
    pub seed: u64,
    pub duration: f64,
    pub settle_after: f64,
    pub followers_count: usize,
    pub run_dir: String,
    pub leader: LeaderSummary,
    pub followers: Vec<FollowerSummary>,
    /// From the plant, which sees every tick.
    pub plant: Value,
    pub cleanup: Value,
}

fn direction(signed: f64) -> String {
    if signed < 0.0 {
        "clockwise".into()
    } else if signed > 0.0 {
        "counter-clockwise".into()
    } else {
        "none".into()
    }
}

pub fn summarise(s: &Scenario, traj: &Trajectory, plant: Value, run_dir: &str) -> Summary {
    let center = s.curve.center();
    let target = s.leader.omega.abs() / s.leader.b;
    let settled: Vec<&Vec<common::trajectory::Row>> = traj
        .steps
        .iter()
        .filter(|st| st[0].t >= s.settle_after)
        .collect();

    let (mut d2, mut dmax, mut smean, mut smin, mut smax, mut lcirc) =
        (0.0, 0.0_f64, 0.0, f64::INFINITY, 0.0_f64, 0.0);
    for st in &settled {
        let l = &st[0];
        let q = V2::new(l.q[0], l.q[1]);
        let v = V2::new(l.v[0], l.v[1]);
        let d = s.curve.distance(q);
        d2 += d * d;
        dmax = dmax.max(d);
        let sp = v.norm();
        smean += sp;
        smin = smin.min(sp);
        smax = smax.max(sp);
        lcirc += cross_z(q - center, v);
    }
    let m = settled.len().max(1) as f64;
    let leader = LeaderSummary {
        curve_distance_rms: (d2 / m).sqrt(),
        curve_distance_max: dmax,
        speed_mean: smean / m,
        speed_min: if smin.is_finite() { smin } else { 0.0 },
        speed_max: smax,
        speed_target: target,
        speed_error_max_percent: 100.0 * ((smax - target).abs().max((smin - target).abs()))
            / target,
        circulation: direction(lcirc),
    };

    let (r_in, r_out) = (s.ring.r_inner, s.ring.r_outer);
    let followers = (1..traj.robots())
        .map(|i| {
            let (mut inside, mut inside_settled, mut entered, mut stays) =
                (0usize, 0usize, None, None);
            let (mut rmin, mut rmax, mut circ) = (f64::INFINITY, 0.0_f64, 0.0);
            for st in &traj.steps {
                let (l, f) = (&st[0], &st[i]);
                let d = V2::new(f.q[0] - l.q[0], f.q[1] - l.q[1]);
                let rho = d.norm();
                let ok = (r_in..=r_out).contains(&rho);
                if ok {
                    inside += 1;
                    entered.get_or_insert(f.t);
                    stays.get_or_insert(f.t);
                } else {
                    stays = None;
                }
                if f.t >= s.settle_after {
                    inside_settled += ok as usize;
                    rmin = rmin.min(rho);
                    rmax = rmax.max(rho);
                    circ += cross_z(d, V2::new(f.v[0] - l.v[0], f.v[1] - l.v[1]));
                }
            }
            FollowerSummary {
                robot: i,
                name: common::ipc::robot_name(i),
                inside_ring_fraction: inside as f64 / traj.steps.len().max(1) as f64,
                inside_ring_fraction_after_settle: inside_settled as f64 / m,
                entered_ring_at: entered,
                stays_inside_from: stays,
                rho_min: if rmin.is_finite() { rmin } else { 0.0 },
                rho_max: rmax,
                circulation: direction(circ),
            }
        })
        .collect();

    Summary {
        scenario: s.name.clone(),
        clock: s.clock.as_str().to_string(),
        seed: s.seed,
        duration: s.duration,
        settle_after: s.settle_after,
        followers_count: s.follower_count(),
        run_dir: run_dir.to_string(),
        leader,
        followers,
        plant,
        cleanup: Value::Null,
    }
}

/// The table printed at the end of `ringleader run`.
pub fn table(sum: &Summary, s: &Scenario) -> String {
    let p = &sum.plant;
    let g = |k: &str| p.get(k).cloned().unwrap_or(Value::Null);
    let min = |k: &str| {
        p.get(k)
            .and_then(|m| m.get("distance"))
            .and_then(Value::as_f64)
            .map_or("-".to_string(), |d| format!("{d:.2} cm"))
    };
    let mut out = String::new();
    let l = &sum.leader;
    out += &format!(
        "run {}  ({} clock, {} followers, {} s simulated, settled after {} s)\n",
        sum.scenario, sum.clock, sum.followers_count, sum.duration, sum.settle_after
    );
    out += &format!(
        "leader     curve distance rms {:.3} cm, max {:.3} cm; speed {:.3} cm/s (target ω/b = {:.3}, worst {:.2}%); {}\n",
        l.curve_distance_rms, l.curve_distance_max, l.speed_mean, l.speed_target, l.speed_error_max_percent, l.circulation
    );
    out += &format!(
        "{:<12} {:>8} {:>8} {:>9} {:>9} {:>8} {:>8}  {}\n",
        "follower", "in ring", "settled", "enters", "stays", "ρ min", "ρ max", "circulation"
    );
    for f in &sum.followers {
        let t = |x: Option<f64>| x.map_or("never".to_string(), |v| format!("{v:.1} s"));
        out += &format!(
            "{:<12} {:>7.1}% {:>7.1}% {:>9} {:>9} {:>8.2} {:>8.2}  {}\n",
            f.name,
            100.0 * f.inside_ring_fraction,
            100.0 * f.inside_ring_fraction_after_settle,
            t(f.entered_ring_at),
            t(f.stays_inside_from),
            f.rho_min,
            f.rho_max,
            f.circulation
        );
    }
    out += &format!(
        "ring [{}, {}] cm; min follower distance {} (after settling {}), r_d = {} cm; {} steps below r_d\n",
        s.ring.r_inner,
        s.ring.r_outer,
        min("min_pairwise"),
        min("min_pairwise_after_settle"),
        s.barrier.safe_distance,
        g("steps_below_safe_distance")
    );
    let speed = g("speedup").as_f64().unwrap_or(0.0);
    out += &format!(
        "timing     wall {:.2} s, {:.2}× real time, {} deadline misses",
        g("wall_seconds").as_f64().unwrap_or(0.0),
        speed,
        g("deadline_misses")
    );
    if let Some(lat) = p.get("tick_lateness").filter(|v| !v.is_null()) {
        out += &format!(
            ", tick lateness p50 {:.0} µs p99 {:.0} µs max {:.0} µs",
            lat["p50_us"].as_f64().unwrap_or(0.0),
            lat["p99_us"].as_f64().unwrap_or(0.0),
            lat["max_us"].as_f64().unwrap_or(0.0)
        );
    }
    out.push('\n');
    out
}
