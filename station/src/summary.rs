//! The run's summary: what a reviewer checks against the paper (docs/outputs.md, "Reading the summary").

use common::control::V2;
use common::id::ProcessId;
use common::report::{FaultRecord, PlantSummary};
pub use common::report::{
    FaultSummary, FollowerSummary, HostFaultSummary, LeaderSummary, SpeedFailure, SpeedOrdering,
    Summary, Window,
};
use common::scenario::Scenario;
use common::trajectory::Trajectory;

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

/// A robot's watchdog state at a logged change: (robot, t, braking, waiting, process down).
type Change = (usize, f64, bool, bool, bool);

/// The faults of a run against the plant's status changes and the trajectory: when each was
/// noticed and when its robot was back.
struct Outages<'a> {
    s: &'a Scenario,
    traj: &'a Trajectory,
    faults: &'a [FaultRecord],
    changes: Vec<Change>,
    /// Times are compared to within half a tick: they come from different processes and files.
    eps: f64,
}

impl Outages<'_> {
    /// The index of the next fault on fault k's target.
    fn same_after(&self, k: usize) -> Option<usize> {
        self.faults[k + 1..]
            .iter()
            .position(|g| g.target == self.faults[k].target)
            .map(|p| k + 1 + p)
    }

    /// The robot's (braking, waiting, down) state just before time t.
    fn state_before(&self, r: usize, t: f64) -> (bool, bool, bool) {
        self.changes
            .iter()
            .rfind(|c| c.0 == r && c.1 < t - self.eps)
            .map_or((false, true, false), |c| (c.2, c.3, c.4))
    }

    /// The changes of robot r from `from` to `to`, within half a tick at both ends.
    fn changes_of(&self, r: usize, from: f64, to: f64) -> impl Iterator<Item = &Change> {
        let eps = self.eps;
        self.changes
            .iter()
            .filter(move |c| c.0 == r && c.1 >= from - eps && c.1 <= to + eps)
    }

    /// The watchdog noticed: a change into braking, within fault k's own horizon.
    fn braking_at(&self, k: usize) -> Option<f64> {
        let f = &self.faults[k];
        let horizon = self
            .same_after(k)
            .map_or(self.s.duration, |g| self.faults[g].injected_at);
        let r = f.target.robot_id().filter(|_| !f.action.revives())?;
        let mut braking = self.state_before(r, f.injected_at).0;
        self.changes_of(r, f.injected_at, horizon)
            .find(|c| {
                let into = c.2 && !braking;
                braking = c.2;
                into
            })
            .map(|c| c.1)
    }

    /// When fault k's robot was back, after the fault that ends this outage: this one if it
    /// revives, else the next on the target.
    fn rejoined_at(&self, k: usize) -> Option<f64> {
        let revive = if self.faults[k].action.revives() {
            Some(k)
        } else {
            self.same_after(k)
                .filter(|&g| self.faults[g].action.revives())
        }?;
        let g = &self.faults[revive];
        let robot = g.target.robot_id();
        let commanding = match robot {
            Some(r) => self.commanded_again(r, revive)?,
            None => g.injected_at,
        };
        match robot {
            Some(r) if r > 0 => self.back_in_ring(r, commanding),
            _ => Some(commanding),
        }
    }

    /// The first time robot r was commanded again after fault g revived it.
    fn commanded_again(&self, r: usize, g: usize) -> Option<f64> {
        let revived = self.faults[g].injected_at;
        let bound = self
            .same_after(g)
            .map_or(self.s.duration, |h| self.faults[h].injected_at);
        self.changes_of(r, revived, bound)
            .find(|c| !c.2 && !c.3 && !c.4)
            .map(|c| c.1)
            .or_else(|| {
                // No change after the revival: the robot was commanded all along if its state
                // was clear then.
                let (b, w, d) = self.state_before(r, revived + 2.0 * self.eps);
                (!b && !w && !d).then_some(revived)
            })
    }

    /// The first logged time from `from` on that follower r is inside the ring.
    fn back_in_ring(&self, r: usize, from: f64) -> Option<f64> {
        let ring = self.s.ring.r_inner..=self.s.ring.r_outer;
        self.traj
            .steps
            .iter()
            .filter(|st| st[0].t >= from - self.eps)
            .find(|st| {
                let (l, q) = (&st[0], &st[r]);
                ring.contains(&((q.q[0] - l.q[0]).powi(2) + (q.q[1] - l.q[1]).powi(2)).sqrt())
            })
            .map(|st| st[0].t)
    }
}

pub fn fault_summaries(
    s: &Scenario,
    traj: &Trajectory,
    plant: &PlantSummary,
    faults: &[FaultRecord],
) -> Vec<FaultSummary> {
    let outages = Outages {
        s,
        traj,
        faults,
        changes: plant
            .report
            .status_changes
            .iter()
            .map(|c| (c.robot, c.t, c.braking, c.waiting, c.process_down))
            .collect(),
        eps: 0.5 * s.dt(),
    };
    let end = s.duration;
    faults
        .iter()
        .enumerate()
        .map(|(k, f)| {
            let rejoined_at = outages.rejoined_at(k);
            FaultSummary {
                record: f.clone(),
                braking_at: outages.braking_at(k),
                rejoined_at,
                during: window(s, traj, f.injected_at, rejoined_at.unwrap_or(end)),
                after: rejoined_at.and_then(|r| window(s, traj, r, end)),
            }
        })
        .collect()
}

/// The faults of hosts, each once: the station records one per robot of the host, one after
/// the other, with the host's name.
pub fn host_fault_summaries(
    s: &Scenario,
    traj: &Trajectory,
    faults: &[FaultSummary],
) -> Vec<HostFaultSummary> {
    let mut out: Vec<HostFaultSummary> = vec![];
    let mut groups: Vec<Vec<&FaultSummary>> = vec![];
    for f in faults.iter().filter(|f| f.record.host.is_some()) {
        let same = |g: &&FaultSummary| {
            (&g.record.host, g.record.action, g.record.injected_at)
                == (&f.record.host, f.record.action, f.record.injected_at)
        };
        match groups.last_mut() {
            Some(g) if g.first().is_some_and(same) => g.push(f),
            _ => groups.push(vec![f]),
        }
    }
    for g in &groups {
        let r = &g[0].record;
        let host = r.host.clone().unwrap_or_default();
        let horizon = groups
            .iter()
            .map(|h| &h[0].record)
            .filter(|h| h.host == r.host && h.injected_at > r.injected_at)
            .map(|h| h.injected_at)
            .fold(s.duration, f64::min);
        let robots: Vec<ProcessId> = g.iter().map(|f| f.record.target).collect();
        let latest = |at: &dyn Fn(&FaultSummary) -> Option<f64>| {
            g.iter()
                .map(|f| at(f))
                .try_fold(f64::NEG_INFINITY, |m, t| t.map(|t| m.max(t)))
        };
        let braking = |f: &FaultSummary| f.braking_at.or_else(|| braking_already(traj, f));
        let ends = !r.action.revives();
        out.push(HostFaultSummary {
            host,
            action: r.action,
            origin: r.origin,
            scheduled_at: r.scheduled_at,
            injected_at: r.injected_at,
            all_braking_at: latest(&braking).filter(|_| ends),
            all_at_rest_at: ends
                .then(|| at_rest_from(traj, &robots, r.injected_at, horizon))
                .flatten(),
            all_rejoined_at: latest(&|f| f.rejoined_at).filter(|_| !ends),
            robots,
        });
    }
    out
}

/// The fault's own time, for a robot that the watchdog was braking already when it came (its
/// commands had stopped before, as a frozen host's robots' do in lockstep before its link is
/// seen lost): the watchdog noticed nothing new (`braking_at`), yet the robot is braking.
fn braking_already(traj: &Trajectory, f: &FaultSummary) -> Option<f64> {
    let (r, at) = (f.record.target.robot_id()?, f.record.injected_at);
    let st = traj.steps.iter().find(|st| st[0].t >= at - 1e-9)?;
    (st.get(r)?.status & common::messages::status::BRAKING != 0).then_some(at)
}

/// The first logged time from which every one of `robots` is at rest until `to`.
fn at_rest_from(traj: &Trajectory, robots: &[ProcessId], from: f64, to: f64) -> Option<f64> {
    let ids: Vec<usize> = robots.iter().filter_map(|p| p.robot_id()).collect();
    let mut since = None;
    for st in traj
        .steps
        .iter()
        .filter(|st| st[0].t >= from && st[0].t <= to)
    {
        let still = ids.iter().all(|&r| {
            st.get(r)
                .is_some_and(|q| q.v[0].hypot(q.v[1]) < common::report::REST_SPEED)
        });
        since = match (still, since) {
            (true, None) => Some(st[0].t),
            (true, s) => s,
            (false, _) => None,
        };
    }
    since
}

/// Net turns of a sequence of vectors around their origin: the angle unwrapped step by step
/// (each step taken as the shorter way round), over 2π. Negative is clockwise.
fn laps(points: impl Iterator<Item = V2>) -> f64 {
    let mut last: Option<f64> = None;
    let mut total = 0.0;
    for p in points {
        if p.norm_squared() == 0.0 {
            continue;
        }
        let a = p.y.atan2(p.x);
        if let Some(l) = last {
            // The step to [−π, π]: the shorter way round.
            let step = a - l;
            total += step - std::f64::consts::TAU * (step / std::f64::consts::TAU).round();
        }
        last = Some(a);
    }
    total / std::f64::consts::TAU
}

/// Fig. 5's transient, as `LeaderSummary` reports it.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Transient {
    reached_curve_at: Option<f64>,
    overshoot: Option<f64>,
    overshoot_at: Option<f64>,
    overshoot_percent: Option<f64>,
}

/// Where the leader first reaches the curve, and how far past it it then goes (Fig. 5).
fn overshoot(s: &Scenario, traj: &Trajectory) -> Transient {
    let side = |r: &common::trajectory::Row| {
        let f = s.curve.implicit(V2::new(r.q[0], r.q[1])).0;
        if f > 0.0 {
            1
        } else if f < 0.0 {
            -1
        } else {
            0
        }
    };
    let Some(first) = traj.steps.first().map(|st| &st[0]) else {
        return Transient::default();
    };
    let start_side = side(first);
    let start_distance = s.curve.distance(V2::new(first.q[0], first.q[1]));
    let Some(reach) = traj.steps.iter().position(|st| side(&st[0]) != start_side) else {
        return Transient::default();
    };
    let reached_curve_at = Some(traj.steps[reach][0].t);
    if start_side == 0 {
        return Transient {
            reached_curve_at,
            ..Transient::default()
        };
    }
    let mut best: Option<(f64, f64)> = None;
    for st in &traj.steps[reach..] {
        let l = &st[0];
        if side(l) == start_side {
            break;
        }
        let d = s.curve.distance(V2::new(l.q[0], l.q[1]));
        if best.is_none_or(|b| d > b.0) {
            best = Some((d, l.t));
        }
    }
    Transient {
        reached_curve_at,
        overshoot: best.map(|b| b.0),
        overshoot_at: best.map(|b| b.1),
        overshoot_percent: best.map(|b| 100.0 * b.0 / start_distance),
    }
}

fn speed_ordering(s: &Scenario, traj: &Trajectory) -> SpeedOrdering {
    let speed = |r: &common::trajectory::Row| V2::new(r.v[0], r.v[1]).norm();
    let (mut holds, mut holds_settled, mut settled) = (0usize, 0usize, 0usize);
    let (mut failures_settled, mut first, mut first_settled) = (0usize, None, None);
    let (mut leader_max, mut follower_min) = (0.0_f64, f64::INFINITY);
    for st in &traj.steps {
        let l = &st[0];
        let after = l.t >= s.settle_after;
        let vl = speed(l);
        // The slowest living follower decides.
        let slowest = st[1..]
            .iter()
            .filter(|r| r.status & common::messages::status::PROCESS_DOWN == 0)
            .map(|r| (r.robot, speed(r)))
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let ok = slowest.is_none_or(|(_, vi)| vl < vi);
        holds += ok as usize;
        if after {
            settled += 1;
            holds_settled += ok as usize;
            leader_max = leader_max.max(vl);
            if let Some((_, vi)) = slowest {
                follower_min = follower_min.min(vi);
            }
        }
        if let (false, Some((robot, vi))) = (ok, slowest) {
            let failure = SpeedFailure {
                t: l.t,
                robot,
                leader_speed: vl,
                follower_speed: vi,
            };
            if after {
                failures_settled += 1;
                first_settled.get_or_insert(failure.clone());
            }
            first.get_or_insert(failure);
        }
    }
    SpeedOrdering {
        holds_fraction: holds as f64 / traj.steps.len().max(1) as f64,
        holds_fraction_after_settle: holds_settled as f64 / settled.max(1) as f64,
        failures_after_settle: failures_settled,
        first_failure: first,
        first_failure_after_settle: first_settled,
        leader_speed_max_after_settle: leader_max,
        follower_speed_min_after_settle: if follower_min.is_finite() {
            follower_min
        } else {
            0.0
        },
    }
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
    plant: PlantSummary,
    faults: &[FaultRecord],
    run_dir: &str,
) -> Summary {
    let settled: Vec<&Vec<common::trajectory::Row>> = traj
        .steps
        .iter()
        .filter(|st| st[0].t >= s.settle_after)
        .collect();
    let faults = fault_summaries(s, traj, &plant, faults);
    Summary {
        scenario: s.name.clone(),
        clock: s.clock.as_str().to_string(),
        seed: s.seed,
        duration: s.duration,
        settle_after: s.settle_after,
        followers_count: s.follower_count(),
        run_dir: run_dir.to_string(),
        leader: leader_summary(s, traj, &settled),
        followers: (1..traj.robots())
            .map(|i| follower_summary(s, traj, &settled, i))
            .collect(),
        assumption_4: speed_ordering(s, traj),
        host_faults: host_fault_summaries(s, traj, &faults),
        faults,
        plant,
        latency: Default::default(),
        cleanup: Default::default(),
        hosts: vec![],
        cpu_latency_us: None,
        recording: None,
    }
}

/// The leader against its curve and its speed target (Propositions 1 and 2), after settling.
fn leader_summary(
    s: &Scenario,
    traj: &Trajectory,
    settled: &[&Vec<common::trajectory::Row>],
) -> LeaderSummary {
    let center = s.curve.center();
    let target = s.leader.omega.abs() / s.leader.b;
    let (mut d2, mut dmax, mut smean, mut smin, mut smax) =
        (0.0, 0.0_f64, 0.0, f64::INFINITY, 0.0_f64);
    for st in settled {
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
    }
    let m = settled.len().max(1) as f64;
    let smin = if smin.is_finite() { smin } else { 0.0 };
    let leader_laps = laps(
        settled
            .iter()
            .map(|st| V2::new(st[0].q[0], st[0].q[1]) - center),
    );
    let transient = overshoot(s, traj);
    LeaderSummary {
        curve_distance_rms: (d2 / m).sqrt(),
        curve_distance_max: dmax,
        speed_mean: smean / m,
        speed_min: smin,
        speed_max: smax,
        speed_target: target,
        speed_error_max_percent: (target > 0.0)
            .then(|| 100.0 * ((smax - target).abs().max((smin - target).abs())) / target),
        circulation: direction(leader_laps),
        laps_after_settle: leader_laps,
        reached_curve_at: transient.reached_curve_at,
        overshoot: transient.overshoot,
        overshoot_at: transient.overshoot_at,
        overshoot_percent: transient.overshoot_percent,
    }
}

/// Follower i against its ring around the leader (Propositions 3 and 5).
fn follower_summary(
    s: &Scenario,
    traj: &Trajectory,
    settled: &[&Vec<common::trajectory::Row>],
    i: usize,
) -> FollowerSummary {
    let (r_in, r_out) = (s.ring.r_inner, s.ring.r_outer);
    let m = settled.len().max(1) as f64;
    let (mut inside, mut inside_settled, mut entered, mut stays) = (0usize, 0usize, None, None);
    let (mut rmin, mut rmax, mut rsum) = (f64::INFINITY, 0.0_f64, 0.0);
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
            rsum += rho;
        }
    }
    let turns = laps(
        settled
            .iter()
            .map(|st| V2::new(st[i].q[0] - st[0].q[0], st[i].q[1] - st[0].q[1])),
    );
    FollowerSummary {
        robot: i,
        name: common::ipc::robot_name(i),
        inside_ring_fraction: inside as f64 / traj.steps.len().max(1) as f64,
        inside_ring_fraction_after_settle: inside_settled as f64 / m,
        entered_ring_at: entered,
        stays_inside_from: stays,
        rho_min: if rmin.is_finite() { rmin } else { 0.0 },
        rho_max: rmax,
        rho_mean: rsum / m,
        circulation: direction(turns),
        laps_after_settle: turns,
    }
}

/// The table printed at the end of `ringleader run`.
pub fn table(sum: &Summary, s: &Scenario) -> String {
    let mut out = String::new();
    leader_lines(&mut out, sum);
    follower_lines(&mut out, sum);
    safety_lines(&mut out, sum, s);
    fault_lines(&mut out, sum);
    host_fault_lines(&mut out, sum);
    timing_lines(&mut out, sum);
    hosts_line(&mut out, sum);
    out
}

/// The run's line and the leader's (Propositions 1 and 2, Fig. 5).
fn leader_lines(out: &mut String, sum: &Summary) {
    let l = &sum.leader;
    *out += &format!(
        "run {}  ({} clock, {} followers, {} s simulated, settled after {} s)\n",
        sum.scenario, sum.clock, sum.followers_count, sum.duration, sum.settle_after
    );
    *out += &format!(
        "leader     curve distance rms {:.3} cm, max {:.3} cm; speed {:.3} cm/s (target ω/b = {:.3}, worst {}); {} ({:.2} laps)\n",
        l.curve_distance_rms,
        l.curve_distance_max,
        l.speed_mean,
        l.speed_target,
        l.speed_error_max_percent
            .map_or("-".to_string(), |e| format!("{e:.2}%")),
        l.circulation,
        l.laps_after_settle
    );
    if let (Some(o), Some(at), Some(pc)) = (l.overshoot, l.overshoot_at, l.overshoot_percent) {
        *out += &format!(
            "           reaches the curve at {:.1} s, overshoots it by {o:.2} cm at {at:.1} s ({pc:.1}% of its start's distance)\n",
            l.reached_curve_at.unwrap_or(at)
        );
    }
}

/// One row per follower: its ring (Propositions 3 and 5).
fn follower_lines(out: &mut String, sum: &Summary) {
    *out += &format!(
        "{:<12} {:>8} {:>8} {:>9} {:>9} {:>8} {:>8} {:>7}  {}\n",
        "follower",
        "in ring",
        "settled",
        "enters",
        "stays",
        "ρ min",
        "ρ max",
        "laps",
        "circulation"
    );
    for f in &sum.followers {
        let t = |x: Option<f64>| x.map_or("never".to_string(), |v| format!("{v:.1} s"));
        *out += &format!(
            "{:<12} {:>7.1}% {:>7.1}% {:>9} {:>9} {:>8.2} {:>8.2} {:>7.2}  {}\n",
            f.name,
            100.0 * f.inside_ring_fraction,
            100.0 * f.inside_ring_fraction_after_settle,
            t(f.entered_ring_at),
            t(f.stays_inside_from),
            f.rho_min,
            f.rho_max,
            f.laps_after_settle,
            f.circulation
        );
    }
}

/// Assumption 4, the ring and r_d, and every breach of r_d.
fn safety_lines(out: &mut String, sum: &Summary, s: &Scenario) {
    let p = &sum.plant.report;
    let min = |m: &Option<common::report::MinPair>| {
        m.as_ref()
            .map_or("-".to_string(), |m| format!("{:.2} cm", m.distance))
    };
    let a4 = &sum.assumption_4;
    *out += &format!(
        "assumption 4 (v_ℓ < v_i) holds at {:.1}% of logged steps after settling (leader ≤ {:.2} cm/s, followers ≥ {:.2} cm/s){}\n",
        100.0 * a4.holds_fraction_after_settle,
        a4.leader_speed_max_after_settle,
        a4.follower_speed_min_after_settle,
        a4.first_failure_after_settle.as_ref().map_or(String::new(), |f| format!(
            "; fails {} times, first at {:.1} s ({} at {:.2} cm/s, leader {:.2} cm/s)",
            a4.failures_after_settle,
            f.t,
            common::ipc::robot_name(f.robot),
            f.follower_speed,
            f.leader_speed
        ))
    );
    *out += &format!(
        "ring [{}, {}] cm; min follower distance {} (after settling {}), r_d = {} cm; {} steps below r_d\n",
        s.ring.r_inner,
        s.ring.r_outer,
        min(&p.min_pairwise),
        min(&p.min_pairwise_after_settle),
        s.barrier.safe_distance,
        p.steps_below_safe_distance
    );
    // Every breach of r_d, named: the transient the barrier cannot always prevent.
    for e in &p.below_safe_distance {
        *out += &format!(
            "below r_d  {} and {} from {:.3} s to {:.3} s, closest {:.2} cm ({:.2} cm inside r_d)\n",
            common::ipc::robot_name(e.a),
            common::ipc::robot_name(e.b),
            e.t_start,
            e.t_end,
            e.min_distance,
            s.barrier.safe_distance - e.min_distance
        );
    }
}

/// A time of the fault lines, or "-" for none.
fn t(x: Option<f64>) -> String {
    x.map_or("-".to_string(), |v| format!("{v:.2} s"))
}

fn fault_lines(out: &mut String, sum: &Summary) {
    // A host's fault reads once, for all its robots (summary.json keeps one record per robot).
    for fs in sum.faults.iter().filter(|f| f.record.host.is_none()) {
        let r = &fs.record;
        *out += &format!(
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
}

fn host_fault_lines(out: &mut String, sum: &Summary) {
    for h in &sum.host_faults {
        let what = if h.action.revives() {
            format!("all back in the ring {}", t(h.all_rejoined_at))
        } else {
            format!(
                "all braking {}, all at rest {}",
                t(h.all_braking_at),
                t(h.all_at_rest_at)
            )
        };
        *out += &format!(
            "host fault {} {} ({}) at {:.2} s, {} robots: {what}\n",
            h.host,
            h.action,
            h.origin,
            h.injected_at,
            h.robots.len()
        );
    }
}

/// What each host's agent carried: messages in and out, Zenoh puts, and what it refused.
fn hosts_line(out: &mut String, sum: &Summary) {
    if sum.hosts.is_empty() {
        return;
    }
    let parts: Vec<String> = sum
        .hosts
        .iter()
        .map(|h| {
            let (mut sent, mut got, mut refused, mut cut, mut full) = (0, 0, 0, 0, 0);
            for l in &h.links {
                let c = l.counters;
                cut += c.dropped_cut;
                full += c.dropped_full;
                match l.direction.as_str() {
                    "out" => sent += c.forwarded,
                    _ => got += c.forwarded,
                }
                refused += c.refused();
            }
            let mut cut = if cut > 0 {
                format!(", {cut} bundles dropped while cut")
            } else {
                String::new()
            };
            if full > 0 {
                cut += &format!(", {full} bundles dropped that a peer did not take");
            }
            for e in h.links_closed() {
                cut += &match e.t {
                    Some(t) => format!(", link to {} closed at {t:.2} s", e.peer),
                    None => format!(
                        ", link to {} closed {:.1} s after the agent started",
                        e.peer, e.at_s
                    ),
                };
            }
            format!(
                "{} {sent} out in {} bundles, {got} in, {refused} refused{cut}",
                h.host, h.bundles_sent
            )
        })
        .collect();
    *out += &format!("hosts      {}\n", parts.join("; "));
}

/// Over hosts: each hop that crossed, its local messages against its bridged ones.
fn bridged_line(out: &mut String, sum: &Summary) {
    use common::latency::{BRIDGED, LOCAL};
    let pair = |p: Option<&common::latency::Percentiles>| {
        p.map_or("-".to_string(), |p| {
            format!("{:.0} / {:.0}", p.p50_us, p.p99_us)
        })
    };
    let parts: Vec<String> = common::latency::HOPS
        .iter()
        .filter_map(|h| {
            let bridged = sum.latency.get(&format!("{h}{BRIDGED}"))?;
            let local = sum.latency.get(&format!("{h}{LOCAL}"));
            Some(format!(
                "{h} local {}, bridged {} µs",
                pair(local),
                pair(Some(bridged))
            ))
        })
        .collect();
    if !parts.is_empty() {
        *out += &format!("hops       p50 / p99: {}\n", parts.join("; "));
    }
}

/// The hops' latency, and what the run cost in wall time.
fn timing_lines(out: &mut String, sum: &Summary) {
    let p = &sum.plant.report;
    if !sum.latency.is_empty() {
        let parts: Vec<String> = common::latency::HOPS
            .iter()
            .filter_map(|h| {
                let p = sum.latency.get(*h)?;
                Some(format!("{h} p50 {:.0} / p99 {:.0} µs", p.p50_us, p.p99_us))
            })
            .collect();
        *out += &format!("latency    {}\n", parts.join(", "));
        bridged_line(out, sum);
    }
    *out += &format!(
        "timing     wall {:.2} s, {:.2}× real time, {} deadline misses",
        p.wall_seconds, p.speedup, p.deadline_misses
    );
    if let Some(lat) = &p.tick_lateness {
        *out += &format!(
            ", tick lateness p50 {:.0} µs p99 {:.0} µs max {:.0} µs",
            lat.p50_us, lat.p99_us, lat.max_us
        );
    }
    out.push('\n');
}

#[cfg(test)]
mod tests {
    //! Made-up trajectories whose answers are known by hand.
    use super::*;
    use crate::supervisor::{FaultOrigin, FaultRecord};
    use common::messages::status::{BRAKING, PROCESS_DOWN};
    use common::scenario::Overrides;
    use common::trajectory::Row;
    use serde_json::{json, Value};

    /// A plant report from the JSON the plant would write (absent fields: their defaults).
    fn plant_of(v: Value) -> PlantSummary {
        serde_json::from_value(v).expect("a plant report")
    }
    use std::path::Path;

    fn scenario(extra: &str) -> Scenario {
        let text = format!(
            "duration = 100.0\n[followers]\ncount = 2\n[summary]\nsettle_after = 5.0\n{extra}"
        );
        Scenario::parse(&text, Path::new("t"), &Overrides::default()).expect("valid")
    }

    fn row(t: f64, robot: usize, q: [f64; 2], v: [f64; 2], status: u32) -> Row {
        Row {
            t,
            robot,
            q,
            v,
            u: [0.0; 2],
            status,
        }
    }

    /// One logged step: the leader, then each follower at `rho`·(cos a, sin a) from it.
    fn step(t: f64, leader: [f64; 2], followers: &[(f64, f64)]) -> Vec<Row> {
        let mut st = vec![row(t, 0, leader, [0.0; 2], 0)];
        for (i, (rho, a)) in followers.iter().enumerate() {
            let q = [leader[0] + rho * a.cos(), leader[1] + rho * a.sin()];
            st.push(row(t, i + 1, q, [0.0; 2], 0));
        }
        st
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn ring_fractions_entry_and_stay_times_count_the_edges_as_inside() {
        // Logged at t = 0 … 9, settled from t = 5; ring [20, 60] cm, edges included.
        let rho1 = [70.0, 50.0, 50.0, 65.0, 40.0, 30.0, 30.0, 30.0, 30.0, 30.0];
        let rho2 = [
            10.0, 20.0, 60.0, 60.0001, 25.0, 25.0, 22.0, 25.0, 28.0, 19.99,
        ];
        let traj = Trajectory {
            steps: (0..10)
                .map(|k| step(k as f64, [100.0, 0.0], &[(rho1[k], 0.0), (rho2[k], 1.0)]))
                .collect(),
        };
        let sum = summarise(&scenario(""), &traj, plant_of(json!({})), &[], "run");
        let (f1, f2) = (&sum.followers[0], &sum.followers[1]);
        assert!(close(f1.inside_ring_fraction, 0.8), "{f1:?}");
        assert!(close(f1.inside_ring_fraction_after_settle, 1.0), "{f1:?}");
        assert_eq!(
            (f1.entered_ring_at, f1.stays_inside_from),
            (Some(1.0), Some(4.0))
        );
        assert!(close(f1.rho_min, 30.0) && close(f1.rho_max, 30.0) && close(f1.rho_mean, 30.0));
        // Follower 2: inside at t = 1, 2 (on r₂ and on r₁), out by 0.1 µm at 3, in at 4 … 8,
        // out at 9: it never stays.
        assert!(close(f2.inside_ring_fraction, 0.7), "{f2:?}");
        assert!(close(f2.inside_ring_fraction_after_settle, 0.8), "{f2:?}");
        assert_eq!(
            (f2.entered_ring_at, f2.stays_inside_from),
            (Some(1.0), None)
        );
        assert!(
            close(f2.rho_min, 19.99) && close(f2.rho_max, 28.0),
            "{f2:?}"
        );
        assert!(close(
            f2.rho_mean,
            (25.0 + 22.0 + 25.0 + 28.0 + 19.99) / 5.0
        ));
        // A follower that never gets in.
        let never = Trajectory {
            steps: (0..10)
                .map(|k| step(k as f64, [0.0, 0.0], &[(80.0, 0.0), (5.0, 0.0)]))
                .collect(),
        };
        let sum = summarise(&scenario(""), &never, plant_of(json!({})), &[], "run");
        assert_eq!(sum.followers[0].entered_ring_at, None);
        assert_eq!(sum.followers[1].stays_inside_from, None);
        assert_eq!(sum.followers[0].inside_ring_fraction, 0.0);
    }

    #[test]
    fn laps_unwrap_the_angle_around_a_moving_leader() {
        // After settling (t ≥ 5) follower 1 turns 0.5 rad clockwise per step, follower 2 0.3 rad
        // counter-clockwise, around a leader that itself moves: 29 steps after the first settled
        // one.
        let traj = Trajectory {
            steps: (0..35)
                .map(|k| {
                    let a = k as f64;
                    step(
                        a,
                        [3.0 * a, -2.0 * a],
                        &[(40.0, -0.5 * a), (30.0, 1.0 + 0.3 * a)],
                    )
                })
                .collect(),
        };
        let sum = summarise(&scenario(""), &traj, plant_of(json!({})), &[], "run");
        let tau = std::f64::consts::TAU;
        let (f1, f2) = (&sum.followers[0], &sum.followers[1]);
        assert!(close(f1.laps_after_settle, -29.0 * 0.5 / tau), "{f1:?}");
        assert_eq!(f1.circulation, "clockwise");
        assert!(close(f2.laps_after_settle, 29.0 * 0.3 / tau), "{f2:?}");
        assert_eq!(f2.circulation, "counter-clockwise");
        // A follower that swings ±1 rad around the leader makes no progress whatever its
        // velocity says.
        let swing = Trajectory {
            steps: (0..20)
                .map(|k| {
                    let a = if k % 2 == 0 { 1.0 } else { -1.0 };
                    let mut st = step(k as f64, [0.0, 0.0], &[(40.0, a), (40.0, 0.0)]);
                    st[1].v = [-50.0, 0.0];
                    st
                })
                .collect(),
        };
        let sum = summarise(&scenario(""), &swing, plant_of(json!({})), &[], "run");
        assert!(
            sum.followers[0].laps_after_settle.abs() < 0.2,
            "{:?}",
            sum.followers[0]
        );
        assert_eq!(sum.followers[1].circulation, "none");
    }

    #[test]
    fn laps_skip_a_step_on_the_leader_and_take_each_step_the_short_way_round() {
        let tau = std::f64::consts::TAU;
        let at = |a: f64| V2::new(a.cos(), a.sin());
        // 0.2, a step on the leader itself (no angle), 0.6, then 0.4 rad more: 0.8 rad.
        let pts = [at(0.2), V2::zeros(), at(0.6), at(1.0)];
        assert!(close(laps(pts.into_iter()), 0.8 / tau));
        // From 3 rad to −3 rad is 0.283 rad counter-clockwise across ±π, not 6 rad clockwise;
        // then 0.5 rad more.
        let pts = [at(3.0), at(-3.0), at(-2.5)];
        assert!(close(laps(pts.into_iter()), (tau - 6.0 + 0.5) / tau));
        assert_eq!(laps(std::iter::empty()), 0.0);
    }

    #[test]
    fn the_leader_summary_measures_distance_speed_and_sense_on_a_circle() {
        // Circle r = 100 at (10, 20). After settling: the leader 0.5 cm outside, then 1 cm
        // inside, going clockwise a quarter turn at |v| = 5 cm/s; target ω/b = 4 cm/s.
        let s = scenario("[curve]\ncenter = [10.0, 20.0]\nradius = 100.0\n");
        let c = [10.0, 20.0];
        let at = |rho: f64, a: f64| [c[0] + rho * a.cos(), c[1] + rho * a.sin()];
        let half_pi = std::f64::consts::FRAC_PI_2;
        let traj = Trajectory {
            steps: vec![
                vec![row(0.0, 0, at(50.0, 0.0), [0.0, 0.0], 0)],
                vec![row(5.0, 0, at(100.5, 0.0), [3.0, -4.0], 0)],
                vec![row(6.0, 0, at(99.0, -half_pi / 2.0), [4.0, 3.0], 0)],
                vec![row(7.0, 0, at(100.0, -half_pi), [0.0, 5.0], 0)],
            ],
        };
        let sum = summarise(&s, &traj, plant_of(json!({})), &[], "run");
        let l = &sum.leader;
        assert!(close(l.curve_distance_max, 1.0), "{l:?}");
        assert!(
            close(l.curve_distance_rms, ((0.25 + 1.0) / 3.0f64).sqrt()),
            "{l:?}"
        );
        assert!(
            close(l.speed_mean, 5.0) && close(l.speed_target, 4.0),
            "{l:?}"
        );
        assert!(close(l.speed_error_max_percent.expect("target > 0"), 25.0));
        assert!(close(l.laps_after_settle, -0.25), "{l:?}");
        assert_eq!(l.circulation, "clockwise");
        // A still leader (ω = 0) has no relative speed error to report, and no sense.
        let still =
            scenario("[curve]\ncenter = [10.0, 20.0]\nradius = 100.0\n[leader]\nomega = 0.0\n");
        let parked = Trajectory {
            steps: vec![vec![row(6.0, 0, at(100.0, 1.0), [0.0, 0.0], 0)]; 3],
        };
        let l = summarise(&still, &parked, plant_of(json!({})), &[], "run").leader;
        assert_eq!((l.speed_target, l.speed_error_max_percent), (0.0, None));
        assert_eq!(l.circulation, "none");
    }

    #[test]
    fn the_leader_summary_measures_the_distance_to_an_ellipse_between_scan_nodes() {
        // Points on the normal through p(θ) at |δ| from the ellipse a = 4, b = 2.
        let s =
            scenario("[curve]\nkind = \"ellipse\"\nsemi_axes = [4.0, 2.0]\n[leader]\nk = 8e4\n");
        let (a, b) = (4.0_f64, 2.0_f64);
        let at = |th: f64, delta: f64| {
            let n = V2::new(th.cos() / a, th.sin() / b).normalize();
            let p = V2::new(a * th.cos(), b * th.sin()) + delta * n;
            [p.x, p.y]
        };
        let traj = Trajectory {
            steps: vec![
                vec![row(5.0, 0, at(0.35, 0.3), [0.0; 2], 0)],
                vec![row(6.0, 0, at(2.2, -0.4), [0.0; 2], 0)],
            ],
        };
        let l = summarise(&s, &traj, plant_of(json!({})), &[], "run").leader;
        assert!(close(l.curve_distance_max, 0.4), "{l:?}");
        assert!(
            close(l.curve_distance_rms, ((0.09 + 0.16) / 2.0f64).sqrt()),
            "{l:?}"
        );
    }

    #[test]
    fn the_overshoot_is_the_farthest_excursion_past_the_curve_after_reaching_it() {
        // Start 90 cm inside a circle of r = 100; reach it at t = 3, out to 104 at t = 4 and
        // again at 5 (the first time counts), back inside at t = 6 (where the excursion ends);
        // a later excursion does not count.
        let s = scenario("[curve]\nradius = 100.0\n");
        let rho = [10.0, 50.0, 90.0, 101.0, 104.0, 104.0, 99.0, 105.0, 100.0];
        let traj = Trajectory {
            steps: rho
                .iter()
                .enumerate()
                .map(|(k, r)| vec![row(k as f64, 0, [*r, 0.0], [0.0; 2], 0)])
                .collect(),
        };
        let l = summarise(&s, &traj, plant_of(json!({})), &[], "run").leader;
        assert_eq!(l.reached_curve_at, Some(3.0));
        assert!(close(l.overshoot.expect("overshoot"), 4.0), "{l:?}");
        assert_eq!(l.overshoot_at, Some(4.0));
        assert!(
            close(l.overshoot_percent.expect("%"), 400.0 / 90.0),
            "{l:?}"
        );
        let sum = summarise(&s, &traj, plant_of(json!({})), &[], "run");
        assert!(
            table(&sum, &s).contains("\n           reaches the curve at 3.0 s, overshoots it by 4.00 cm at 4.0 s (4.4% of its start's distance)\n"),
            "{}",
            table(&sum, &s)
        );
        // From outside, inwards: the overshoot is inside.
        let inwards = Trajectory {
            steps: [150.0, 120.0, 97.0, 98.5, 100.2]
                .iter()
                .enumerate()
                .map(|(k, r)| vec![row(k as f64, 0, [0.0, *r], [0.0; 2], 0)])
                .collect(),
        };
        let l = summarise(&s, &inwards, plant_of(json!({})), &[], "run").leader;
        assert_eq!((l.reached_curve_at, l.overshoot_at), (Some(2.0), Some(2.0)));
        assert!(close(l.overshoot.expect("overshoot"), 3.0), "{l:?}");
        assert!(close(l.overshoot_percent.expect("%"), 6.0), "{l:?}");
        // Never reaching the curve, or starting on it: no overshoot.
        let short = Trajectory {
            steps: vec![vec![row(0.0, 0, [10.0, 0.0], [0.0; 2], 0)]; 3],
        };
        assert_eq!(
            summarise(&s, &short, plant_of(json!({})), &[], "run")
                .leader
                .overshoot,
            None
        );
        let on = Trajectory {
            steps: vec![
                vec![row(0.0, 0, [100.0, 0.0], [0.0; 2], 0)],
                vec![row(1.0, 0, [0.0, 100.5], [0.0; 2], 0)],
            ],
        };
        let l = summarise(&s, &on, plant_of(json!({})), &[], "run").leader;
        assert_eq!((l.reached_curve_at, l.overshoot), (Some(1.0), None));
    }

    #[test]
    fn assumption_4_is_measured_at_every_logged_step_among_living_followers() {
        // The leader at 2 cm/s (at rest at t = 0), followers at 3 cm/s; follower 2 slows to
        // 1 cm/s at t = 6 and 7, and is down (not counted) at t = 8 at 0.5 cm/s.
        let traj = Trajectory {
            steps: (0..10)
                .map(|k| {
                    let t = k as f64;
                    let vl = if k == 0 { 0.0 } else { 2.0 };
                    let v2 = match k {
                        0 => 0.0,
                        6 | 7 => 1.0,
                        8 => 0.5,
                        _ => 3.0,
                    };
                    vec![
                        row(t, 0, [0.0, 0.0], [vl, 0.0], 0),
                        row(t, 1, [30.0, 0.0], [0.0, if k == 0 { 0.0 } else { 3.0 }], 0),
                        row(
                            t,
                            2,
                            [-30.0, 0.0],
                            [0.0, v2],
                            if k == 8 { PROCESS_DOWN } else { 0 },
                        ),
                    ]
                })
                .collect(),
        };
        let a4 = summarise(&scenario(""), &traj, plant_of(json!({})), &[], "run").assumption_4;
        assert!(close(a4.holds_fraction, 0.7), "{a4:?}");
        assert!(close(a4.holds_fraction_after_settle, 0.6), "{a4:?}");
        assert_eq!(a4.failures_after_settle, 2);
        assert_eq!(
            a4.first_failure,
            Some(SpeedFailure {
                t: 0.0,
                robot: 1,
                leader_speed: 0.0,
                follower_speed: 0.0
            })
        );
        assert_eq!(
            a4.first_failure_after_settle,
            Some(SpeedFailure {
                t: 6.0,
                robot: 2,
                leader_speed: 2.0,
                follower_speed: 1.0
            })
        );
        assert!(close(a4.leader_speed_max_after_settle, 2.0));
        assert!(close(a4.follower_speed_min_after_settle, 1.0));
    }

    fn fault(target: &str, action: &str, at: f64) -> FaultRecord {
        FaultRecord {
            target: target.parse().expect("a process name"),
            action: serde_json::from_value(json!(action)).expect("an action"),
            origin: FaultOrigin::Scenario,
            scheduled_at: Some(at),
            injected_at: at,
            detected_at: at,
            apply_ms: 1.0,
            host: None,
        }
    }

    #[test]
    fn fault_windows_count_the_living_followers_and_find_the_rejoin() {
        // Follower 2 is killed at 3 s; the watchdog brakes it at 3.2 s; it is restarted at 6 s
        // and commanded again at once; it is back inside the ring at 7 s. Follower 1 sits in the
        // ring at ρ = 30 throughout; follower 2 drifts at ρ = 80 until t = 7, then ρ = 40.
        let s = scenario("");
        let traj = Trajectory {
            steps: (0..=10)
                .map(|k| {
                    let t = k as f64;
                    let down = (3.0..6.0).contains(&t);
                    let rho2 = if t < 7.0 { 80.0 } else { 40.0 };
                    let mut st = step(t, [0.0, 0.0], &[(30.0, 0.0), (rho2, 0.0)]);
                    if down {
                        st[2].status = PROCESS_DOWN;
                    }
                    st
                })
                .collect(),
        };
        let plant = json!({"status_changes": [
            {"robot": 1, "t": 0.0, "braking": false, "waiting": false, "process_down": false},
            {"robot": 2, "t": 0.0, "braking": false, "waiting": false, "process_down": false},
            {"robot": 2, "t": 3.0, "braking": false, "waiting": false, "process_down": true},
            {"robot": 2, "t": 3.2, "braking": true, "waiting": false, "process_down": true},
            {"robot": 2, "t": 6.0, "braking": false, "waiting": false, "process_down": false},
        ]});
        let faults = [
            fault("follower-2", "kill", 3.0),
            fault("follower-2", "restart", 6.0),
        ];
        let fs = fault_summaries(&s, &traj, &plant_of(plant.clone()), &faults);
        assert_eq!(fs.len(), 2);
        let (kill, restart) = (&fs[0], &fs[1]);
        assert_eq!(kill.braking_at, Some(3.2));
        assert_eq!(restart.braking_at, None, "a restart brakes nothing");
        assert_eq!(
            (kill.rejoined_at, restart.rejoined_at),
            (Some(7.0), Some(7.0))
        );
        // During [3, 7]: steps 3 … 7. Living: follower 1 at each (5 in), follower 2 at 6 (out)
        // and 7 (in): 6 of 7 inside. Closest living pair: 80 − 30 = 50 at t = 6, 10 at t = 7.
        let during = kill.during.as_ref().expect("window");
        assert_eq!((during.from, during.to), (3.0, 7.0));
        assert!(
            close(during.living_in_ring_fraction, 6.0 / 7.0),
            "{during:?}"
        );
        assert_eq!(during.living_min_pairwise, Some(10.0));
        // After: [7, 10], both in, 10 cm apart.
        let after = kill.after.as_ref().expect("after");
        assert!(close(after.living_in_ring_fraction, 1.0));
        assert_eq!(after.living_min_pairwise, Some(10.0));
        // A kill that is never revived: no rejoin, the window runs to the end.
        let fs = fault_summaries(&s, &traj, &plant_of(plant.clone()), &faults[..1]);
        assert_eq!(fs[0].rejoined_at, None);
        assert_eq!(fs[0].during.as_ref().map(|w| w.to), Some(100.0));
    }

    #[test]
    fn a_host_fault_reads_once_with_its_last_robot_s_times() {
        // Both followers are on shelf-a, partitioned at 3 s and healed at 9 s. The watchdog
        // brakes them at 3.2 and 3.4 s. Follower 1 moves at 10 cm/s until 4 s, then at 0.3;
        // follower 2 at 0.2, but at 1.0 at 6 s: both are at rest from 7 s on. After the heal
        // follower 1 is back at 9.5 s and follower 2 never.
        let s = scenario("");
        let traj = Trajectory {
            steps: (0..=12)
                .map(|k| {
                    let t = k as f64;
                    let mut st = step(t, [0.0, 0.0], &[(30.0, 0.0), (40.0, 1.0)]);
                    st[1].v = [if t <= 4.0 { 10.0 } else { 0.3 }, 0.0];
                    st[2].v = [0.0, if t == 6.0 { 1.0 } else { 0.2 }];
                    st
                })
                .collect(),
        };
        let of = |target: &str,
                  action: &str,
                  at: f64,
                  (braking, rejoined): (Option<f64>, Option<f64>)| {
            FaultSummary {
                record: FaultRecord {
                    host: Some("shelf-a".into()),
                    ..fault(target, action, at)
                },
                braking_at: braking,
                rejoined_at: rejoined,
                during: None,
                after: None,
            }
        };
        let faults = [
            fault_summary_of(fault("leader", "stop", 1.0)),
            of("follower-1", "partition", 3.0, (Some(3.2), None)),
            of("follower-2", "partition", 3.0, (Some(3.4), None)),
            of("follower-1", "heal", 9.0, (None, Some(9.5))),
            of("follower-2", "heal", 9.0, (None, None)),
        ];
        let h = host_fault_summaries(&s, &traj, &faults);
        assert_eq!(h.len(), 2, "{h:?}");
        let (cut, healed) = (&h[0], &h[1]);
        assert_eq!(
            (cut.host.as_str(), cut.action, cut.injected_at),
            ("shelf-a", common::report::FaultKind::Partition, 3.0)
        );
        assert_eq!(cut.robots, [ProcessId::Follower(1), ProcessId::Follower(2)]);
        assert_eq!(
            (cut.all_braking_at, cut.all_at_rest_at, cut.all_rejoined_at),
            (Some(3.4), Some(7.0), None)
        );
        assert_eq!(healed.action, common::report::FaultKind::Heal);
        assert_eq!(
            (
                healed.all_braking_at,
                healed.all_at_rest_at,
                healed.all_rejoined_at
            ),
            (None, None, None)
        );
        // With follower 2 back at 10 s, the heal's rejoin is the later of the two.
        let mut faults = faults;
        faults[4].rejoined_at = Some(10.0);
        assert_eq!(
            host_fault_summaries(&s, &traj, &faults)[1].all_rejoined_at,
            Some(10.0)
        );
        // Follower 2 braked since 2 s, before the partition (the watchdog noticed nothing new
        // at it): every robot is braking by 3.2 s. Not braking, it never was: none.
        faults[2].braking_at = None;
        let mut braked = traj.clone();
        for st in &mut braked.steps {
            st[2].status = if st[0].t >= 2.0 { BRAKING } else { 0 };
        }
        let all = |t: &Trajectory| host_fault_summaries(&s, t, &faults)[0].all_braking_at;
        assert_eq!((all(&braked), all(&traj)), (Some(3.2), None));
    }

    fn fault_summary_of(record: FaultRecord) -> FaultSummary {
        FaultSummary {
            record,
            braking_at: None,
            rejoined_at: None,
            during: None,
            after: None,
        }
    }

    fn change(robot: usize, t: f64, braking: bool, down: bool) -> Value {
        json!({"robot": robot, "t": t, "braking": braking, "waiting": false, "process_down": down})
    }

    #[test]
    fn a_leader_stopped_and_continued_rejoins_when_commanded_again() {
        // The leader frozen at 2 s, braked by the watchdog at 2.2 s, continued at 4 s and
        // commanded at once: a leader rejoins when commanded (it has no ring to get back to).
        let s = scenario("");
        let traj = Trajectory {
            steps: (0..=10)
                .map(|k| step(k as f64, [0.0, 0.0], &[(30.0, 0.0), (30.0, 2.0)]))
                .collect(),
        };
        let plant = json!({"status_changes": [
            change(0, 0.0, false, false),
            change(0, 2.0, false, true),
            change(0, 2.2, true, true),
            change(0, 4.0, false, false),
        ]});
        let faults = [
            fault("leader", "stop", 2.0),
            fault("leader", "continue", 4.0),
        ];
        let fs = fault_summaries(&s, &traj, &plant_of(plant.clone()), &faults);
        assert_eq!(
            (fs[0].braking_at, fs[0].rejoined_at),
            (Some(2.2), Some(4.0))
        );
        assert_eq!((fs[1].braking_at, fs[1].rejoined_at), (None, Some(4.0)));
        let during = fs[0].during.as_ref().expect("window");
        assert_eq!((during.from, during.to), (2.0, 4.0));
        // Two followers 30 cm from the leader, 2 rad apart: 2·30·sin(1) cm.
        let d = 60.0 * 1.0f64.sin();
        assert!(
            close(during.living_min_pairwise.expect("pair"), d),
            "{during:?}"
        );
        assert_eq!(
            fs[0].after.as_ref().map(|w| (w.from, w.to)),
            Some((4.0, 100.0))
        );
    }

    #[test]
    fn a_dead_tracker_brakes_no_robot_of_its_own_and_rejoins_at_its_restart() {
        let s = scenario("");
        let traj = Trajectory {
            steps: (0..=10)
                .map(|k| step(k as f64, [0.0, 0.0], &[(30.0, 0.0), (40.0, 3.0)]))
                .collect(),
        };
        let faults = [
            fault("tracker", "kill", 1.0),
            fault("tracker", "restart", 3.0),
        ];
        let fs = fault_summaries(&s, &traj, &plant_of(json!({"status_changes": []})), &faults);
        assert_eq!((fs[0].braking_at, fs[0].rejoined_at), (None, Some(3.0)));
        assert_eq!((fs[1].braking_at, fs[1].rejoined_at), (None, Some(3.0)));
        assert_eq!(
            fs[0].during.as_ref().map(|w| (w.from, w.to)),
            Some((1.0, 3.0))
        );
    }

    #[test]
    fn a_follower_killed_twice_has_each_outage_bounded_by_the_next_fault() {
        // follower-1: killed at 1 s (braked 1.2 s), restarted at 3 s (commanded from 3.0 s,
        // back in the ring at 4 s), killed for good at 5 s (braked 5.2 s). Its down change of
        // the first kill comes from the plant 0.3 ms early, within half a tick: the same time.
        let s = scenario("");
        let traj = Trajectory {
            steps: (0..=10)
                .map(|k| {
                    let rho1 = if (1..4).contains(&k) { 90.0 } else { 30.0 };
                    step(k as f64, [0.0, 0.0], &[(rho1, 0.0), (40.0, 3.0)])
                })
                .collect(),
        };
        let plant = json!({"status_changes": [
            change(1, 0.0, false, false),
            change(1, 0.9997, false, true),
            change(1, 1.2, true, true),
            change(1, 3.0, false, false),
            change(1, 5.0, false, true),
            change(1, 5.2, true, true),
        ]});
        let faults = [
            fault("follower-1", "kill", 1.0),
            fault("follower-1", "restart", 3.0),
            fault("follower-1", "kill", 5.0),
        ];
        let fs = fault_summaries(&s, &traj, &plant_of(plant.clone()), &faults);
        let got: Vec<(Option<f64>, Option<f64>)> =
            fs.iter().map(|f| (f.braking_at, f.rejoined_at)).collect();
        assert_eq!(
            got,
            vec![(Some(1.2), Some(4.0)), (None, Some(4.0)), (Some(5.2), None)]
        );
        assert_eq!(fs[2].during.as_ref().map(|w| w.to), Some(100.0));
        assert!(fs[2].after.is_none());
        // During the first outage follower 1 is out of the ring at 1, 2, 3 and in at 4; the
        // rows are not marked down, so it counts as living: 1 + 4 of 8 inside.
        let w = fs[0].during.as_ref().expect("window");
        assert!(close(w.living_in_ring_fraction, 5.0 / 8.0), "{w:?}");
    }

    #[test]
    fn a_restart_with_no_status_change_rejoins_at_once_if_the_robot_was_commanded() {
        // A hand restart of follower-2 whose new process answered within the same tick: the
        // plant saw no change (its state was clear before), so the robot was commanded all
        // along; it is in the ring, so it rejoined at the restart. Without any change at all
        // the robot counts as waiting (the plant's initial state), and it never rejoined.
        let s = scenario("");
        let traj = Trajectory {
            steps: (0..=10)
                .map(|k| step(k as f64, [0.0, 0.0], &[(30.0, 0.0), (40.0, 3.0)]))
                .collect(),
        };
        let clear = json!({"status_changes": [change(2, 0.0, false, false)]});
        let faults = [fault("follower-2", "restart", 6.0)];
        let fs = fault_summaries(&s, &traj, &plant_of(clear.clone()), &faults);
        assert_eq!(fs[0].rejoined_at, Some(6.0));
        let none = fault_summaries(&s, &traj, &plant_of(json!({})), &faults);
        assert_eq!(none[0].rejoined_at, None);
        assert!(none[0].after.is_none());
    }

    /// The leader at (50, −20) throughout, follower 1 at `rho1(k)` and follower 2 at 40 cm,
    /// logged at t = 0 … 10.
    fn away_from_the_origin(rho1: impl Fn(usize) -> f64) -> Trajectory {
        Trajectory {
            steps: (0..=10)
                .map(|k| step(k as f64, [50.0, -20.0], &[(rho1(k), 0.5), (40.0, 3.0)]))
                .collect(),
        }
    }

    fn outcomes(
        plant: Value,
        faults: &[FaultRecord],
        traj: &Trajectory,
    ) -> Vec<(Option<f64>, Option<f64>)> {
        fault_summaries(&scenario(""), traj, &plant_of(plant), faults)
            .iter()
            .map(|f| (f.braking_at, f.rejoined_at))
            .collect()
    }

    #[test]
    fn changes_within_half_a_tick_of_a_fault_count_as_at_the_fault() {
        // Times come from the plant and from the station: half a tick (0.5 ms) is the same
        // moment. A brake 0.2 ms or exactly 0.5 ms before the kill is the kill's; one 0.3 ms
        // after the next fault still belongs to this outage.
        let traj = away_from_the_origin(|_| 30.0);
        let kill = [fault("follower-1", "kill", 1.0)];
        for early in [0.9998, 0.9995] {
            let plant = json!({"status_changes": [
                change(1, 0.0, false, false),
                change(1, early, true, true),
            ]});
            assert_eq!(outcomes(plant, &kill, &traj), vec![(Some(early), None)]);
        }
        let plant = json!({"status_changes": [
            change(1, 0.0, false, false),
            change(1, 1.0, false, true),
            change(1, 3.0003, true, true),
        ]});
        let faults = [
            fault("follower-1", "kill", 1.0),
            fault("follower-1", "restart", 3.0),
        ];
        assert_eq!(outcomes(plant, &faults, &traj)[0], (Some(3.0003), None));
    }

    #[test]
    fn a_robot_already_braking_when_frozen_gives_the_watchdog_nothing_new() {
        // Braking since 1.7 s (its commands had stopped, e.g. no camera), then frozen at 2 s.
        let plant = json!({"status_changes": [
            change(1, 0.0, false, false),
            change(1, 1.7, true, false),
            change(1, 2.0, true, true),
        ]});
        let traj = away_from_the_origin(|_| 30.0);
        let stop = [fault("follower-1", "stop", 2.0)];
        assert_eq!(outcomes(plant, &stop, &traj), vec![(None, None)]);
    }

    #[test]
    fn the_rejoin_of_a_follower_is_its_own_and_is_found_past_other_faults() {
        // follower-1 killed at 1 s, follower-2 at 2 s, follower-1 restarted at 3 s and
        // commanded from 4.5 s; the leader's own changes (commanded at 3.2 s) are not its.
        // Follower 1 is out of the ring until t = 3, in from 4: back at the first step after
        // 4.5 s, t = 5.
        let plant = json!({"status_changes": [
            change(1, 0.0, false, false),
            change(2, 0.0, false, false),
            change(1, 1.0, false, true),
            change(2, 2.0, false, true),
            change(0, 3.2, false, false),
            change(1, 3.0, true, false),
            change(1, 4.5, false, false),
        ]});
        let traj = away_from_the_origin(|k| if k <= 3 { 80.0 } else { 30.0 });
        let faults = [
            fault("follower-1", "kill", 1.0),
            fault("follower-2", "kill", 2.0),
            fault("follower-1", "restart", 3.0),
        ];
        let got = outcomes(plant, &faults, &traj);
        assert_eq!(got[0].1, Some(5.0), "{got:?}");
        assert_eq!(got[1].1, None, "follower-2 is never revived: {got:?}");
        assert_eq!(got[2].1, Some(5.0), "{got:?}");
    }

    #[test]
    fn a_revived_leader_rejoins_at_its_first_fully_clear_state() {
        // Restarted at 3 s: waiting for its first command at 3.0, braking at 3.3 (not waiting,
        // not down), commanded at 3.6.
        let traj = away_from_the_origin(|_| 30.0);
        let restart = [fault("leader", "restart", 3.0)];
        let plant = json!({"status_changes": [
            change(0, 0.0, false, false),
            {"robot": 0, "t": 3.0, "braking": false, "waiting": true, "process_down": false},
            change(0, 3.3, true, false),
            change(0, 3.6, false, false),
        ]});
        assert_eq!(outcomes(plant, &restart, &traj), vec![(None, Some(3.6))]);
        // Commanded 0.2 ms before the restart's recorded time: that is the restart's tick.
        let plant = json!({"status_changes": [
            change(0, 0.0, true, false),
            change(0, 2.9998, false, false),
        ]});
        assert_eq!(outcomes(plant, &restart, &traj), vec![(None, Some(2.9998))]);
        // Commanded 0.3 ms after the next fault on it: still within this revival.
        let faults = [
            fault("leader", "restart", 3.0),
            fault("leader", "kill", 5.0),
        ];
        let plant = json!({"status_changes": [
            change(0, 0.0, true, false),
            {"robot": 0, "t": 3.0, "braking": false, "waiting": true, "process_down": false},
            change(0, 5.0003, false, false),
        ]});
        assert_eq!(outcomes(plant, &faults, &traj)[0], (None, Some(5.0003)));
        // Not commanded before the next fault at 6.5 s (only at 7 s): no rejoin.
        let faults = [
            fault("leader", "restart", 6.0),
            fault("leader", "stop", 6.5),
        ];
        let plant = json!({"status_changes": [
            change(0, 0.0, false, false),
            {"robot": 0, "t": 6.0002, "braking": false, "waiting": true, "process_down": false},
            change(0, 7.0, false, false),
        ]});
        assert_eq!(outcomes(plant, &faults, &traj)[0], (None, None));
    }

    #[test]
    fn a_follower_rejoins_when_it_is_back_within_the_ring_around_the_leader() {
        // The leader at (0, −50); follower 1 restarted at 2 s and commanded at once, 80 cm
        // from the leader until t = 2, then 25 cm straight above it (at (0, −25)).
        let traj = Trajectory {
            steps: (0..=10)
                .map(|k| {
                    let rho = if k <= 2 { 80.0 } else { 25.0 };
                    step(
                        k as f64,
                        [0.0, -50.0],
                        &[(rho, std::f64::consts::FRAC_PI_2), (40.0, 0.0)],
                    )
                })
                .collect(),
        };
        let plant = json!({"status_changes": [
            change(1, 0.0, false, false),
            change(1, 1.0, false, true),
            change(1, 2.0, false, false),
        ]});
        let faults = [
            fault("follower-1", "kill", 1.0),
            fault("follower-1", "restart", 2.0),
        ];
        assert_eq!(
            outcomes(plant, &faults, &traj),
            vec![(None, Some(3.0)), (None, Some(3.0))]
        );
    }

    #[test]
    fn a_fault_after_the_last_logged_step_has_no_window() {
        let traj = away_from_the_origin(|_| 30.0);
        let fs = fault_summaries(
            &scenario(""),
            &traj,
            &plant_of(json!({})),
            &[fault("follower-1", "kill", 99.5)],
        );
        assert!(fs[0].during.is_none(), "{:?}", fs[0].during);
    }

    #[test]
    fn the_table_names_every_breach_of_r_d() {
        let s = scenario("");
        let traj = Trajectory {
            steps: vec![step(0.0, [0.0, 0.0], &[(30.0, 0.0), (30.0, 1.0)])],
        };
        let plant = json!({
            "steps_below_safe_distance": 100,
            "min_pairwise": {"distance": 9.25, "t": 1.55, "a": 1, "b": 2},
            "below_safe_distance": [
                {"a": 1, "b": 2, "t_start": 1.5, "t_end": 1.6, "steps": 100, "min_distance": 9.25}
            ],
        });
        let sum = summarise(&s, &traj, plant_of(plant), &[], "run");
        let table = table(&sum, &s);
        assert!(
            table.contains("below r_d  follower-1 and follower-2 from 1.500 s to 1.600 s, closest 9.25 cm (0.75 cm inside r_d)"),
            "{table}"
        );
        assert!(table.contains("min follower distance 9.25 cm"), "{table}");
        assert!(table.contains("100 steps below r_d"), "{table}");
    }

    #[test]
    fn the_table_prints_every_figure_of_the_summary() {
        // The leader goes clockwise on the 200 cm circle at 4 cm/s = ω/b, 0.01 rad per step;
        // follower 1 sits 30 cm to its right at 14 cm/s; follower 2 70 cm out until t = 3, then
        // 40 cm above it at 8 cm/s, stopping at t = 7 (slower than the leader once).
        let s = scenario("");
        let traj = Trajectory {
            steps: (0..10)
                .map(|k| {
                    let t = k as f64;
                    let th = -0.01 * t;
                    let lq = [200.0 * th.cos(), 200.0 * th.sin()];
                    let lv = [4.0 * th.sin(), -4.0 * th.cos()];
                    let off2 = if k < 3 { [70.0, 0.0] } else { [0.0, 40.0] };
                    let v2 = if k == 7 {
                        [0.0, 0.0]
                    } else {
                        [2.0 * lv[0], 2.0 * lv[1]]
                    };
                    vec![
                        row(t, 0, lq, lv, 0),
                        row(t, 1, [lq[0] + 30.0, lq[1]], [lv[0], lv[1] - 10.0], 0),
                        row(t, 2, [lq[0] + off2[0], lq[1] + off2[1]], v2, 0),
                    ]
                })
                .collect(),
        };
        let plant = json!({
            "steps_below_safe_distance": 100,
            "min_pairwise": {"distance": 9.25, "t": 1.55, "a": 1, "b": 2},
            "below_safe_distance": [],
            "wall_seconds": 2.5,
            "speedup": 40.0,
            "deadline_misses": 3,
            "tick_lateness": {"p50_us": 12.0, "p99_us": 345.6, "max_us": 1000.0},
            "status_changes": [
                {"robot": 2, "t": 0.0, "braking": false, "waiting": false, "process_down": false},
                {"robot": 2, "t": 1.2, "braking": true, "waiting": false, "process_down": false},
            ],
        });
        let mut sum = summarise(
            &s,
            &traj,
            plant_of(plant),
            &[fault("follower-2", "kill", 1.0)],
            "run",
        );
        sum.latency =
            serde_json::from_value(json!({"plant_to_tracker": {"p50_us": 8.0, "p99_us": 57.0}}))
                .expect("latency");
        let table = table(&sum, &s);
        let lines: Vec<&str> = table.lines().collect();
        assert_eq!(
            lines[0],
            "run scenario  (lockstep clock, 2 followers, 100 s simulated, settled after 5 s)"
        );
        // 4 settled steps of 0.01 rad: −0.04/2π = −0.0064 laps.
        assert_eq!(
            lines[1],
            "leader     curve distance rms 0.000 cm, max 0.000 cm; speed 4.000 cm/s (target ω/b = 4.000, worst 0.00%); clockwise (-0.01 laps)"
        );
        let words = |l: &str| l.split_whitespace().map(str::to_string).collect::<Vec<_>>();
        assert_eq!(
            words(lines[2]),
            words("follower in ring settled enters stays ρ min ρ max laps circulation")
        );
        assert_eq!(
            words(lines[3]),
            words("follower-1 100.0% 100.0% 0.0 s 0.0 s 30.00 30.00 0.00 none")
        );
        // In the ring from t = 3: 7 of 10 steps, all 5 settled ones.
        assert_eq!(
            words(lines[4]),
            words("follower-2 70.0% 100.0% 3.0 s 3.0 s 40.00 40.00 0.00 none")
        );
        assert_eq!(
            lines[5],
            "assumption 4 (v_ℓ < v_i) holds at 80.0% of logged steps after settling (leader ≤ 4.00 cm/s, followers ≥ 0.00 cm/s); fails 1 times, first at 7.0 s (follower-2 at 0.00 cm/s, leader 4.00 cm/s)"
        );
        assert_eq!(
            lines[6],
            "ring [20, 60] cm; min follower distance 9.25 cm (after settling -), r_d = 10 cm; 100 steps below r_d"
        );
        // During the outage (t = 1 … 9) both followers count as living: 9 + 7 of 18 steps in
        // the ring; they are 40 cm apart at t = 1, 2 and 50 cm after.
        assert_eq!(
            lines[7],
            "fault      follower-2 kill (scenario) at 1.00 s; watchdog brakes 1.20 s; rejoined -; during: 88.9% of living followers in ring, min distance 40.00 cm"
        );
        assert_eq!(lines[8], "latency    plant_to_tracker p50 8 / p99 57 µs");
        assert_eq!(
            lines[9],
            "timing     wall 2.50 s, 40.00× real time, 3 deadline misses, tick lateness p50 12 µs p99 346 µs max 1000 µs"
        );
        assert_eq!(lines.len(), 10, "{table}");
    }
}
