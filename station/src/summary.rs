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
    /// Every fault: when it was injected, detected, and when the robot rejoined, with ring
    /// occupancy and minimum distance among the living followers during the outage and after.
    pub faults: Vec<FaultSummary>,
    /// From the plant, which sees every tick.
    pub plant: Value,
    /// Per hop: count, p50/p90/p99/p99.9/max in µs, from every process's histograms.
    pub latency: Value,
    pub cleanup: Value,
    /// `--record`: `{path, bytes, messages, dropped, received}` of `recording.mcap`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub recording: Option<Value>,
}

#[derive(Debug, Clone, Serialize)]
pub struct Window {
    pub from: f64,
    pub to: f64,
    /// Fraction of (living follower, logged step) pairs inside [r_inner, r_outer].
    pub living_in_ring_fraction: f64,
    /// Closest two living followers came at a logged step, cm.
    pub living_min_pairwise: Option<f64>,
}

#[derive(Debug, Clone, Serialize)]
pub struct FaultSummary {
    #[serde(flatten)]
    pub record: crate::supervisor::FaultRecord,
    /// When the plant's watchdog started braking the robot (its commands had stopped).
    pub braking_at: Option<f64>,
    /// When the robot was back: commanded again (leader, tracker) or back inside the ring
    /// (followers), after the restart or continue that ended this outage.
    pub rejoined_at: Option<f64>,
    pub during: Option<Window>,
    pub after: Option<Window>,
}

fn window(s: &Scenario, traj: &Trajectory, from: f64, to: f64) -> Option<Window> {
    let (r_in, r_out) = (s.ring.r_inner, s.ring.r_outer);
    let (mut inside, mut total, mut min) = (0usize, 0usize, f64::INFINITY);
    for st in traj
        .steps
        .iter()
        .filter(|st| st[0].t >= from && st[0].t <= to)
    {
        let l = &st[0];
        let living: Vec<&common::trajectory::Row> = st[1..]
            .iter()
            .filter(|r| r.status & common::messages::status::PROCESS_DOWN == 0)
            .collect();
        for (k, f) in living.iter().enumerate() {
            let rho = ((f.q[0] - l.q[0]).powi(2) + (f.q[1] - l.q[1]).powi(2)).sqrt();
            total += 1;
            inside += (r_in..=r_out).contains(&rho) as usize;
            for g in &living[k + 1..] {
                min = min.min(((f.q[0] - g.q[0]).powi(2) + (f.q[1] - g.q[1]).powi(2)).sqrt());
            }
        }
    }
    (total > 0).then(|| Window {
        from,
        to,
        living_in_ring_fraction: inside as f64 / total as f64,
        living_min_pairwise: min.is_finite().then_some(min),
    })
}

fn robot_of(target: &str) -> Option<usize> {
    if target == "leader" {
        Some(0)
    } else {
        target
            .strip_prefix("follower-")
            .and_then(|i| i.parse().ok())
    }
}

pub fn fault_summaries(
    s: &Scenario,
    traj: &Trajectory,
    plant: &Value,
    faults: &[crate::supervisor::FaultRecord],
) -> Vec<FaultSummary> {
    let changes: Vec<(usize, f64, bool, bool, bool)> = plant["status_changes"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|c| {
            Some((
                c["robot"].as_u64()? as usize,
                c["t"].as_f64()?,
                c["braking"].as_bool()?,
                c["waiting"].as_bool()?,
                c["process_down"].as_bool()?,
            ))
        })
        .collect();
    let end = s.duration;
    // Times are compared to within half a tick: they come from different processes and files.
    let eps = 0.5 * s.dt();
    faults
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let robot = robot_of(&f.target);
            let same_after = |k: usize| {
                faults[k + 1..]
                    .iter()
                    .find(|g| g.target == faults[k].target)
            };
            let next_same = same_after(k);
            let horizon = next_same.map_or(end, |g| g.injected_at);
            let revives = matches!(f.action.as_str(), "restart" | "continue");
            // The robot's (braking, waiting, down) state just before time t.
            let state_before = |r: usize, t: f64| {
                changes
                    .iter()
                    .rfind(|c| c.0 == r && c.1 < t - eps)
                    .map_or((false, true, false), |c| (c.2, c.3, c.4))
            };
            // The watchdog noticed: a change into braking, within this fault's own horizon.
            let braking_at = robot.filter(|_| !revives).and_then(|r| {
                let mut braking = state_before(r, f.injected_at).0;
                changes
                    .iter()
                    .filter(|c| c.0 == r && c.1 >= f.injected_at - eps && c.1 <= horizon + eps)
                    .find(|c| {
                        let into = c.2 && !braking;
                        braking = c.2;
                        into
                    })
                    .map(|c| c.1)
            });
            // The fault that ends this outage: this one if it revives, else the next on the target.
            let revive = if revives {
                Some(k)
            } else {
                next_same
                    .filter(|g| matches!(g.action.as_str(), "restart" | "continue"))
                    .and_then(|_| {
                        faults[k + 1..]
                            .iter()
                            .position(|g| g.target == f.target)
                            .map(|p| k + 1 + p)
                    })
            };
            let rejoined_at = revive.and_then(|gi| {
                let g = &faults[gi];
                let bound = same_after(gi).map_or(end, |h| h.injected_at);
                let commanding = match robot {
                    Some(r) => changes
                        .iter()
                        .filter(|c| c.0 == r && c.1 >= g.injected_at - eps && c.1 <= bound + eps)
                        .find(|c| !c.2 && !c.3 && !c.4)
                        .map(|c| c.1)
                        .or_else(|| {
                            // No change after the revival: the robot was commanded all along
                            // if its state was clear then.
                            let (b, w, d) = state_before(r, g.injected_at + 2.0 * eps);
                            (!b && !w && !d).then_some(g.injected_at)
                        })?,
                    None => g.injected_at,
                };
                match robot {
                    Some(r) if r > 0 => traj
                        .steps
                        .iter()
                        .filter(|st| st[0].t >= commanding - eps)
                        .find(|st| {
                            let (l, q) = (&st[0], &st[r]);
                            let rho =
                                ((q.q[0] - l.q[0]).powi(2) + (q.q[1] - l.q[1]).powi(2)).sqrt();
                            (s.ring.r_inner..=s.ring.r_outer).contains(&rho)
                        })
                        .map(|st| st[0].t),
                    _ => Some(commanding),
                }
            });
            let to = rejoined_at.unwrap_or(end);
            FaultSummary {
                record: f.clone(),
                braking_at,
                rejoined_at,
                during: window(s, traj, f.injected_at, to),
                after: rejoined_at.and_then(|r| window(s, traj, r, end)),
            }
        })
        .collect()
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

pub fn summarise(
    s: &Scenario,
    traj: &Trajectory,
    plant: Value,
    faults: &[crate::supervisor::FaultRecord],
    run_dir: &str,
) -> Summary {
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
        faults: fault_summaries(s, traj, &plant, faults),
        plant,
        latency: Value::Null,
        cleanup: Value::Null,
        recording: None,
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
    for fs in &sum.faults {
        let t = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.2} s"));
        let r = &fs.record;
        out += &format!(
            "fault      {} {} ({}) at {:.2} s; watchdog brakes {}; rejoined {}{}\n",
            r.target,
            r.action,
            r.origin,
            r.injected_at,
            t(fs.braking_at),
            t(fs.rejoined_at),
            fs.during.as_ref().map_or(String::new(), |w| format!(
                "; during: {:.1}% of living followers in ring, min distance {}",
                100.0 * w.living_in_ring_fraction,
                w.living_min_pairwise
                    .map_or("-".into(), |d| format!("{d:.2} cm"))
            ))
        );
    }
    if let Some(m) = sum.latency.as_object().filter(|m| !m.is_empty()) {
        let parts: Vec<String> = common::latency::HOPS
            .iter()
            .filter_map(|h| {
                let p = m.get(*h)?;
                Some(format!(
                    "{h} p50 {:.0} / p99 {:.0} µs",
                    p["p50_us"].as_f64().unwrap_or(0.0),
                    p["p99_us"].as_f64().unwrap_or(0.0)
                ))
            })
            .collect();
        out += &format!("latency    {}\n", parts.join(", "));
    }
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
