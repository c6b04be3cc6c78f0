//! What the figures show, computed from a run's files. Pure functions, unit-tested; the drawing
//! code only maps their output to pixels.

use common::control::CurveSpec;
use common::messages::status::PROCESS_DOWN;
use common::report::{FaultKind, Summary};
use common::scenario::{Scenario, HOST_TARGET_PREFIX};
use common::trajectory::Trajectory;
use hdrhistogram::Histogram;

/// One point of a time series; `down` marks steps at which the robot's process (either robot's,
/// for a pair) was down or frozen, so the figure can grey them out.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub t: f64,
    pub value: f64,
    pub down: bool,
}

fn distance(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// ρ_i(t) = |q_i − q_ℓ| for every follower i = 1 … N (Figs. 7 and 11).
pub fn follower_distances(traj: &Trajectory) -> Vec<Vec<Sample>> {
    let n = traj.robots().saturating_sub(1);
    let mut out = vec![Vec::with_capacity(traj.steps.len()); n];
    for st in &traj.steps {
        let Some(leader) = st.first() else { continue };
        for (i, f) in st.iter().enumerate().skip(1).take(n) {
            out[i - 1].push(Sample {
                t: leader.t,
                value: distance(f.q, leader.q),
                down: f.status & PROCESS_DOWN != 0,
            });
        }
    }
    out
}

/// |q_i − q_j| for every follower pair i < j (Figs. 8 and 12), keyed by the followers' ids.
pub fn pairwise_distances(traj: &Trajectory) -> Vec<((usize, usize), Vec<Sample>)> {
    let n = traj.robots().saturating_sub(1);
    let mut out: Vec<((usize, usize), Vec<Sample>)> = (1..=n)
        .flat_map(|i| (i + 1..=n).map(move |j| (i, j)))
        .map(|p| (p, Vec::with_capacity(traj.steps.len())))
        .collect();
    for st in &traj.steps {
        if st.len() <= n {
            continue;
        }
        for ((i, j), series) in &mut out {
            let (a, b) = (&st[*i], &st[*j]);
            series.push(Sample {
                t: a.t,
                value: distance(a.q, b.q),
                down: (a.status | b.status) & PROCESS_DOWN != 0,
            });
        }
    }
    out
}

/// The smallest pairwise follower distance at each logged step (the bold line of Figs. 8/12).
pub fn min_over_pairs(pairs: &[((usize, usize), Vec<Sample>)]) -> Vec<(f64, f64)> {
    let Some((_, first)) = pairs.first() else {
        return vec![];
    };
    (0..first.len())
        .map(|k| {
            let min = pairs
                .iter()
                .filter_map(|(_, s)| s.get(k))
                .map(|s| s.value)
                .fold(f64::INFINITY, f64::min);
            (first[k].t, min)
        })
        .collect()
}

/// Splits a series into runs of equal `down`, as polylines. Consecutive runs share their
/// boundary point so the drawn line stays continuous where the colour changes.
pub fn runs_by_status(samples: &[Sample]) -> Vec<(bool, Vec<(f64, f64)>)> {
    let mut out: Vec<(bool, Vec<(f64, f64)>)> = vec![];
    for s in samples {
        let p = (s.t, s.value);
        match out.last_mut() {
            Some((down, pts)) if *down == s.down => pts.push(p),
            Some((_, pts)) => {
                let last = pts.last().copied();
                out.push((s.down, last.into_iter().chain([p]).collect()));
            }
            None => out.push((s.down, vec![p])),
        }
    }
    out
}

/// At most about `2 × buckets` points: in each bucket the smallest and largest value, in time
/// order. Unlike taking every k-th point, this keeps the extremes (a follower's closest approach,
/// an overshoot) that the figure is there to show.
pub fn min_max_decimate(points: &[(f64, f64)], buckets: usize) -> Vec<(f64, f64)> {
    if buckets == 0 || points.len() <= 2 * buckets + 2 {
        return points.to_vec();
    }
    let mut out = Vec::with_capacity(2 * buckets + 2);
    out.push(points[0]);
    let inner = &points[1..points.len() - 1];
    let per = inner.len().div_ceil(buckets);
    for chunk in inner.chunks(per) {
        let (mut lo, mut hi) = (0, 0);
        for (k, p) in chunk.iter().enumerate() {
            if p.1 < chunk[lo].1 {
                lo = k;
            }
            if p.1 > chunk[hi].1 {
                hi = k;
            }
        }
        out.push(chunk[lo.min(hi)]);
        if lo != hi {
            out.push(chunk[lo.max(hi)]);
        }
    }
    out.push(points[points.len() - 1]);
    out
}

/// The parts of a polyline with lo ≤ y ≤ hi, cut exactly where it crosses the band's edges.
/// plotters does not clip lines to the plotting area, so anything drawn must already be inside.
pub fn clip_to_band(points: &[(f64, f64)], lo: f64, hi: f64) -> Vec<Vec<(f64, f64)>> {
    let inside = |y: f64| (lo..=hi).contains(&y);
    let cross = |a: (f64, f64), b: (f64, f64), y: f64| {
        let s = (y - a.1) / (b.1 - a.1);
        (a.0 + s * (b.0 - a.0), y)
    };
    let mut out: Vec<Vec<(f64, f64)>> = vec![];
    let mut current: Vec<(f64, f64)> = vec![];
    for (k, &p) in points.iter().enumerate() {
        let prev = k.checked_sub(1).map(|j| points[j]);
        match (prev, inside(p.1)) {
            (None, true) => current.push(p),
            (None, false) => {}
            (Some(a), true) => {
                if !inside(a.1) {
                    current.push(cross(a, p, if a.1 > hi { hi } else { lo }));
                }
                current.push(p);
            }
            (Some(a), false) => {
                let edge = |y| if y > hi { hi } else { lo };
                if inside(a.1) {
                    current.push(cross(a, p, edge(p.1)));
                    out.push(std::mem::take(&mut current));
                } else if (a.1 > hi) != (p.1 > hi) {
                    // Jumped across the whole band between two samples.
                    out.push(vec![cross(a, p, edge(a.1)), cross(a, p, edge(p.1))]);
                }
            }
        }
    }
    if !current.is_empty() {
        out.push(current);
    }
    out.retain(|s| !s.is_empty());
    out
}

/// Widens the x or the y range about its centre so that one centimetre is as long on both
/// axes of a plotting area of `px` pixels (the paper's plane figures have equal aspect).
pub fn equal_aspect(x: (f64, f64), y: (f64, f64), px: (u32, u32)) -> ((f64, f64), (f64, f64)) {
    let (w, h) = (f64::from(px.0.max(1)), f64::from(px.1.max(1)));
    let (sx, sy) = ((x.1 - x.0).max(1e-9), (y.1 - y.0).max(1e-9));
    let scale = (sx / w).max(sy / h);
    let (cx, cy) = ((x.0 + x.1) / 2.0, (y.0 + y.1) / 2.0);
    let (hx, hy) = (scale * w / 2.0, scale * h / 2.0);
    ((cx - hx, cx + hx), (cy - hy, cy + hy))
}

/// `n` + 1 points around the curve, the last equal to the first.
pub fn curve_points(curve: &CurveSpec, n: usize) -> Vec<(f64, f64)> {
    let (c, (a, b)) = match *curve {
        CurveSpec::Circle { center, radius } => (center, (radius, radius)),
        CurveSpec::Ellipse { center, semi_axes } => (center, (semi_axes[0], semi_axes[1])),
    };
    circle_points(c, (a, b), n)
}

/// Points of the ellipse with centre `c` and semi-axes `ab` (a circle when equal).
pub fn circle_points(c: [f64; 2], ab: (f64, f64), n: usize) -> Vec<(f64, f64)> {
    (0..=n)
        .map(|k| {
            let th = k as f64 * std::f64::consts::TAU / n.max(1) as f64;
            (c[0] + ab.0 * th.cos(), c[1] + ab.1 * th.sin())
        })
        .collect()
}

/// The leader's sense of circulation around `center` from time `from` on: the sign of
/// Σ (q − c) × v (positive counter-clockwise), as the summary reports it.
pub fn turning(traj: &Trajectory, center: [f64; 2], from: f64) -> Option<&'static str> {
    let sum: f64 = traj
        .steps
        .iter()
        .filter_map(|st| st.first())
        .filter(|l| l.t >= from)
        .map(|l| (l.q[0] - center[0]) * l.v[1] - (l.q[1] - center[1]) * l.v[0])
        .sum();
    if sum > 0.0 {
        Some("counter-clockwise")
    } else if sum < 0.0 {
        Some("clockwise")
    } else {
        None
    }
}

/// Indices of the logged steps shown as snapshots (Figs. 6 and 10): the start, three moments of
/// the transient (1/60, 1/20 and 1/6 of the run), the middle and the end. A short run gives
/// fewer distinct steps; duplicates are dropped.
pub fn snapshot_steps(times: &[f64]) -> Vec<usize> {
    let (Some(&t0), Some(&t1)) = (times.first(), times.last()) else {
        return vec![];
    };
    let mut out: Vec<usize> = [0.0, 1.0 / 60.0, 1.0 / 20.0, 1.0 / 6.0, 0.5, 1.0]
        .iter()
        .map(|f| {
            let target = t0 + f * (t1 - t0);
            // The first logged step at or after the target (times are increasing).
            times
                .partition_point(|&t| t < target - 1e-9)
                .min(times.len() - 1)
        })
        .collect();
    out.dedup();
    out
}

/// A vertical marker on the time axes: one or more faults at (nearly) the same time.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultMarker {
    pub t: f64,
    pub label: String,
}

/// A fault as the figures need it: when it took effect, on what, and what was done.
#[derive(Debug, Clone, PartialEq)]
pub struct FaultEvent {
    pub t: f64,
    /// As the scenario names it: `follower-3`, `host:shelf-a`.
    pub target: String,
    pub action: FaultKind,
}

/// The faults of `summary.json` → `faults[]`, at the time each took effect; a host's fault
/// once (`host_faults[]`), not once per robot.
pub fn faults_of_summary(summary: &Summary) -> Vec<FaultEvent> {
    let processes = summary
        .faults
        .iter()
        .filter(|f| f.record.host.is_none())
        .map(|f| FaultEvent {
            t: f.record.injected_at,
            target: f.record.target.to_string(),
            action: f.record.action,
        });
    let hosts = summary.host_faults.iter().map(|h| FaultEvent {
        t: h.injected_at,
        target: format!("{HOST_TARGET_PREFIX}{}", h.host),
        action: h.action,
    });
    processes.chain(hosts).collect()
}

/// The scenario's scheduled faults, for a run without a summary.
pub fn faults_of_schedule<C>(s: &Scenario<C>) -> Vec<FaultEvent> {
    s.faults
        .iter()
        .map(|f| FaultEvent {
            t: f.at,
            target: s.fault_target_name(f.target),
            action: f.action.into(),
        })
        .collect()
}

/// One marker per group of faults less than `merge_within` seconds after the group's first, so
/// that a kill and the restart 0.1 s later read as one label ("follower-7 kill, restart")
/// instead of two labels printed over each other.
pub fn fault_markers(events: &[FaultEvent], merge_within: f64) -> Vec<FaultMarker> {
    let mut sorted: Vec<&FaultEvent> = events.iter().collect();
    sorted.sort_by(|a, b| a.t.total_cmp(&b.t));
    // (time of the group's first fault, [(target, [action, …]), …])
    type Group<'a> = (f64, Vec<(&'a str, Vec<FaultKind>)>);
    let mut groups: Vec<Group> = vec![];
    for e in sorted {
        let group = match groups.last_mut() {
            Some(g) if e.t - g.0 < merge_within => g,
            _ => {
                groups.push((e.t, vec![]));
                match groups.last_mut() {
                    Some(g) => g,
                    None => continue,
                }
            }
        };
        match group.1.iter_mut().find(|(target, _)| *target == e.target) {
            Some((_, actions)) => actions.push(e.action),
            None => group.1.push((&e.target, vec![e.action])),
        }
    }
    groups
        .into_iter()
        .map(|(t, targets)| FaultMarker {
            t,
            label: targets
                .iter()
                .map(|(target, actions)| {
                    let actions: Vec<&str> = actions.iter().map(|a| a.as_str()).collect();
                    format!("{target} {}", actions.join(", "))
                })
                .collect::<Vec<_>>()
                .join("; "),
        })
        .collect()
}

/// A latency histogram bin: [lo, hi) µs and the number of messages in it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bin {
    pub lo_us: f64,
    pub hi_us: f64,
    pub count: u64,
}

/// Re-bins an HDR histogram (values in ns) into `per_decade` logarithmic bins per decade of µs,
/// the natural view of latencies that span µs to ms.
pub fn log_bins(h: &Histogram<u64>, per_decade: u32) -> Vec<Bin> {
    let per = f64::from(per_decade.max(1));
    let mut bins: Vec<Bin> = vec![];
    for v in h.iter_recorded() {
        let us = (v.value_iterated_to() as f64 / 1000.0).max(1e-3);
        let k = (us.log10() * per).floor();
        let (lo, hi) = (10f64.powf(k / per), 10f64.powf((k + 1.0) / per));
        match bins.last_mut() {
            Some(b) if (b.lo_us - lo).abs() < 1e-12 * lo.max(1.0) => b.count += v.count_at_value(),
            _ => bins.push(Bin {
                lo_us: lo,
                hi_us: hi,
                count: v.count_at_value(),
            }),
        }
    }
    bins
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use common::id::ProcessId;
    use common::trajectory::Row;

    fn row(t: f64, robot: usize, q: [f64; 2], status: u32) -> Row {
        Row {
            t,
            robot,
            q,
            v: [0.0; 2],
            u: [0.0; 2],
            status,
        }
    }

    /// Leader at the origin, followers 1 … 3 at (3, 0), (0, 4), (−3, 0); follower 2 down at t = 1.
    fn traj() -> Trajectory {
        let step = |t: f64, down: u32| {
            vec![
                row(t, 0, [0.0, 0.0], 0),
                row(t, 1, [3.0, 0.0], 0),
                row(t, 2, [0.0, 4.0], down),
                row(t, 3, [-3.0, 0.0], 0),
            ]
        };
        Trajectory {
            steps: vec![step(0.0, 0), step(1.0, PROCESS_DOWN | 2)],
        }
    }

    #[test]
    fn follower_distances_are_rho_to_the_leader() {
        let d = follower_distances(&traj());
        assert_eq!(d.len(), 3);
        assert_eq!(d[0][0].value, 3.0);
        assert_eq!(d[1][1].value, 4.0);
        assert!(!d[1][0].down && d[1][1].down);
        assert_eq!(d[2][1].t, 1.0);
    }

    #[test]
    fn pairwise_distances_cover_every_pair_once() {
        let p = pairwise_distances(&traj());
        let keys: Vec<(usize, usize)> = p.iter().map(|(k, _)| *k).collect();
        assert_eq!(keys, vec![(1, 2), (1, 3), (2, 3)]);
        assert_eq!(p[0].1[0].value, 5.0);
        assert_eq!(p[1].1[0].value, 6.0);
        // A pair is down when either follower is.
        assert!(p[0].1[1].down && !p[1].1[1].down && p[2].1[1].down);
        assert_eq!(min_over_pairs(&p), vec![(0.0, 5.0), (1.0, 5.0)]);
    }

    #[test]
    fn runs_by_status_share_boundary_points() {
        let s = |t: f64, down| Sample { t, value: t, down };
        let runs = runs_by_status(&[s(0.0, false), s(1.0, false), s(2.0, true), s(3.0, false)]);
        assert_eq!(runs.len(), 3);
        assert_eq!(runs[0], (false, vec![(0.0, 0.0), (1.0, 1.0)]));
        assert_eq!(runs[1], (true, vec![(1.0, 1.0), (2.0, 2.0)]));
        assert_eq!(runs[2], (false, vec![(2.0, 2.0), (3.0, 3.0)]));
    }

    #[test]
    fn decimation_keeps_the_extremes_and_the_ends() {
        let pts: Vec<(f64, f64)> = (0..10_000)
            .map(|k| (k as f64, (k as f64 * 0.01).sin()))
            .chain([(10_000.0, -5.0), (10_001.0, 0.0)])
            .collect();
        let d = min_max_decimate(&pts, 100);
        assert!(d.len() <= 202, "{} points", d.len());
        assert_eq!(d.first(), pts.first());
        assert_eq!(d.last(), pts.last());
        assert!(d.contains(&(10_000.0, -5.0)), "the spike survives");
        assert!(d.windows(2).all(|w| w[0].0 < w[1].0), "time order kept");
        let short = vec![(0.0, 1.0), (1.0, 2.0)];
        assert_eq!(min_max_decimate(&short, 100), short);
    }

    #[test]
    fn clipping_cuts_at_the_band_edges() {
        let pts = [
            (0.0, 0.0),
            (1.0, 10.0),
            (2.0, 0.0),
            (3.0, -10.0),
            (4.0, 0.0),
        ];
        let segs = clip_to_band(&pts, -5.0, 5.0);
        assert_eq!(segs.len(), 3);
        assert_eq!(segs[0], vec![(0.0, 0.0), (0.5, 5.0)]);
        assert_eq!(segs[1], vec![(1.5, 5.0), (2.0, 0.0), (2.5, -5.0)]);
        assert_eq!(segs[2], vec![(3.5, -5.0), (4.0, 0.0)]);
        // A jump over the whole band keeps the part that crossed it.
        let jump = clip_to_band(&[(0.0, 10.0), (1.0, -10.0)], -5.0, 5.0);
        assert_eq!(jump, vec![vec![(0.25, 5.0), (0.75, -5.0)]]);
        assert!(clip_to_band(&[(0.0, 10.0), (1.0, 20.0)], -5.0, 5.0).is_empty());
    }

    #[test]
    fn equal_aspect_gives_one_scale_on_both_axes() {
        let ((x0, x1), (y0, y1)) = equal_aspect((0.0, 100.0), (0.0, 100.0), (800, 400));
        assert!(((x1 - x0) / 800.0 - (y1 - y0) / 400.0).abs() < 1e-12);
        assert_eq!((y0, y1), (0.0, 100.0));
        assert_eq!((x0, x1), (-50.0, 150.0));
        let ((x0, x1), (y0, y1)) = equal_aspect((0.0, 400.0), (0.0, 100.0), (400, 400));
        assert_eq!((x0, x1, y0, y1), (0.0, 400.0, -150.0, 250.0));
    }

    #[test]
    fn curves_are_closed_and_on_the_curve() {
        let c = CurveSpec::Circle {
            center: [113.0, 216.0],
            radius: 50.0,
        };
        let pts = curve_points(&c, 90);
        assert_eq!(pts.len(), 91);
        for p in &pts {
            assert!(((p.0 - 113.0).hypot(p.1 - 216.0) - 50.0).abs() < 1e-9);
        }
        let e = curve_points(
            &CurveSpec::Ellipse {
                center: [0.0, 0.0],
                semi_axes: [200.0, 120.0],
            },
            4,
        );
        assert!((e[1].0).abs() < 1e-9 && (e[1].1 - 120.0).abs() < 1e-9);
    }

    #[test]
    fn turning_is_the_sign_of_the_angular_momentum() {
        // On the unit circle with v = (y, −x): clockwise.
        let step = |t: f64, th: f64, sign: f64| {
            vec![Row {
                t,
                robot: 0,
                q: [th.cos(), th.sin()],
                v: [sign * th.sin(), -sign * th.cos()],
                u: [0.0; 2],
                status: 0,
            }]
        };
        let cw = Trajectory {
            steps: (0..10)
                .map(|k| step(k as f64, k as f64 * 0.3, 1.0))
                .collect(),
        };
        assert_eq!(turning(&cw, [0.0, 0.0], 0.0), Some("clockwise"));
        let ccw = Trajectory {
            steps: (0..10)
                .map(|k| step(k as f64, k as f64 * 0.3, -1.0))
                .collect(),
        };
        assert_eq!(turning(&ccw, [0.0, 0.0], 0.0), Some("counter-clockwise"));
        assert_eq!(turning(&ccw, [0.0, 0.0], 100.0), None);
    }

    #[test]
    fn snapshots_span_the_run() {
        let times: Vec<f64> = (0..=3000).map(|k| k as f64 * 0.1).collect();
        let s = snapshot_steps(&times);
        let ts: Vec<f64> = s.iter().map(|&k| times[k]).collect();
        assert_eq!(ts.len(), 6);
        assert_eq!(ts[0], 0.0);
        assert!((ts[1] - 5.0).abs() < 0.11 && (ts[4] - 150.0).abs() < 0.11);
        assert_eq!(ts[5], 300.0);
        assert_eq!(snapshot_steps(&[0.0]), vec![0]);
        assert!(snapshot_steps(&[]).is_empty());
    }

    fn fault(target: &str, action: FaultKind, t: f64) -> common::report::FaultSummary {
        common::report::FaultSummary {
            record: common::report::FaultRecord {
                target: target.parse().expect("a process name"),
                action,
                origin: common::report::FaultOrigin::Scenario,
                scheduled_at: Some(t),
                injected_at: t,
                detected_at: t,
                apply_ms: 1.0,
                host: None,
            },
            braking_at: None,
            rejoined_at: None,
            during: None,
            after: None,
        }
    }

    /// A run's summary with nothing in it but `faults`.
    pub(crate) fn summary(faults: Vec<common::report::FaultSummary>) -> Summary {
        use common::report::*;
        Summary {
            scenario: "test".into(),
            clock: "lockstep".into(),
            seed: 1,
            duration: 60.0,
            settle_after: 30.0,
            followers_count: 8,
            run_dir: String::new(),
            leader: LeaderSummary {
                curve_distance_rms: 0.0,
                curve_distance_max: 0.0,
                speed_mean: 0.0,
                speed_min: 0.0,
                speed_max: 0.0,
                speed_target: 0.0,
                speed_error_max_percent: None,
                circulation: "none".into(),
                laps_after_settle: 0.0,
                reached_curve_at: None,
                overshoot: None,
                overshoot_at: None,
                overshoot_percent: None,
            },
            followers: vec![],
            assumption_4: SpeedOrdering {
                holds_fraction: 1.0,
                holds_fraction_after_settle: 1.0,
                failures_after_settle: 0,
                first_failure: None,
                first_failure_after_settle: None,
                leader_speed_max_after_settle: 0.0,
                follower_speed_min_after_settle: 0.0,
            },
            faults,
            host_faults: vec![],
            plant: PlantSummary::default(),
            latency: Default::default(),
            cleanup: Default::default(),
            hosts: vec![],
            cpu_latency_us: None,
            recording: None,
        }
    }

    #[test]
    fn fault_markers_come_from_the_summary_and_merge_close_faults() {
        let summary = summary(vec![
            fault("follower-3", FaultKind::Kill, 30.0),
            fault("follower-7", FaultKind::Kill, 55.0),
            fault("follower-7", FaultKind::Restart, 55.1),
            fault("leader", FaultKind::Stop, 55.2),
        ]);
        let events = faults_of_summary(&summary);
        assert_eq!(events.len(), 4);
        assert_eq!(events[1].target, "follower-7");
        let m = fault_markers(&events, 0.5);
        assert_eq!(
            m,
            vec![
                FaultMarker {
                    t: 30.0,
                    label: "follower-3 kill".into()
                },
                FaultMarker {
                    t: 55.0,
                    label: "follower-7 kill, restart; leader stop".into()
                },
            ]
        );
        assert!(faults_of_summary(&self::summary(vec![])).is_empty());
    }

    #[test]
    fn scheduled_faults_stand_in_for_a_missing_summary() {
        let mut s = Scenario::parse("", std::path::Path::new("t.toml"), &Default::default())
            .expect("the default scenario");
        s.faults = vec![common::scenario::Fault {
            at: 12.5,
            target: common::scenario::FaultTarget::Process(ProcessId::Leader),
            action: common::scenario::FaultAction::Continue,
        }];
        assert_eq!(
            faults_of_schedule(&s),
            vec![FaultEvent {
                t: 12.5,
                target: "leader".into(),
                action: FaultKind::Continue,
            }]
        );
    }

    #[test]
    fn latency_bins_count_every_message() {
        let mut h = common::latency::new_histogram().expect("histogram");
        for ns in [10_000u64, 11_000, 12_000, 100_000, 5_000_000] {
            h.record(ns).expect("record");
        }
        let bins = log_bins(&h, 10);
        assert_eq!(bins.iter().map(|b| b.count).sum::<u64>(), 5);
        assert!(bins.windows(2).all(|w| w[0].hi_us <= w[1].lo_us + 1e-9));
        let first = bins[0];
        assert!(first.lo_us <= 10.0 && first.hi_us > 12.0 && first.count == 3);
        assert!(bins.iter().any(|b| b.lo_us <= 5000.0 && b.hi_us > 5000.0));
    }
}
