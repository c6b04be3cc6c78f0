//! What the plant measures every tick, because only it sees every tick: collisions between
//! followers (the barrier can be crossed, docs/design.md), saturation, watchdog fallbacks, and in
//! realtime the tick lateness against absolute deadlines.

use common::messages::status;

pub use common::report::{
    BelowSafeDistance, CommandCounters, MinPair, PlantReport, RobotCounters, StatusChange,
};

/// Tracks every follower pair below r_d, tick by tick.
pub struct Safety {
    safe_distance: f64,
    settle_after: f64,
    open: std::collections::HashMap<(usize, usize), BelowSafeDistance>,
    pub events: Vec<BelowSafeDistance>,
    pub steps_below: u64,
    pub min: Option<MinPair>,
    pub min_after_settle: Option<MinPair>,
}

impl Safety {
    pub fn new(safe_distance: f64, settle_after: f64) -> Self {
        Self {
            safe_distance,
            settle_after,
            open: Default::default(),
            events: vec![],
            steps_below: 0,
            min: None,
            min_after_settle: None,
        }
    }

    /// Followers are robots 1..; the leader is not part of the avoidance law (eq. 9).
    pub fn observe(&mut self, t: f64, q: &[[f64; 2]]) {
        let sd2 = self.safe_distance * self.safe_distance;
        let mut best = (f64::INFINITY, 0, 0);
        for a in 1..q.len() {
            for b in (a + 1)..q.len() {
                let dx = q[a][0] - q[b][0];
                let dy = q[a][1] - q[b][1];
                let d2 = dx * dx + dy * dy;
                if d2 < best.0 {
                    best = (d2, a, b);
                }
                if d2 < sd2 {
                    let d = d2.sqrt();
                    self.steps_below += 1;
                    let e = self.open.entry((a, b)).or_insert(BelowSafeDistance {
                        a,
                        b,
                        t_start: t,
                        t_end: t,
                        steps: 0,
                        min_distance: d,
                    });
                    e.t_end = t;
                    e.steps += 1;
                    e.min_distance = e.min_distance.min(d);
                } else if self.open.is_empty() {
                    // The common case: no pair is below r_d, and no map lookup is needed.
                } else if let Some(e) = self.open.remove(&(a, b)) {
                    self.events.push(e);
                }
            }
        }
        if best.0.is_finite() {
            let m = MinPair {
                distance: best.0.sqrt(),
                t,
                a: best.1,
                b: best.2,
            };
            if self.min.as_ref().is_none_or(|x| m.distance < x.distance) {
                self.min = Some(m.clone());
            }
            if t >= self.settle_after
                && self
                    .min_after_settle
                    .as_ref()
                    .is_none_or(|x| m.distance < x.distance)
            {
                self.min_after_settle = Some(m);
            }
        }
    }

    pub fn finish(&mut self) {
        let mut rest: Vec<_> = self.open.drain().map(|(_, e)| e).collect();
        self.events.append(&mut rest);
        self.events.sort_by(|x, y| {
            x.t_start
                .total_cmp(&y.t_start)
                .then(x.a.cmp(&y.a))
                .then(x.b.cmp(&y.b))
        });
    }
}

pub fn count_status(counters: &mut [RobotCounters], statuses: impl Iterator<Item = u32>) {
    for (c, s) in counters.iter_mut().zip(statuses) {
        if s & status::U_SATURATED != 0 {
            c.u_saturated_ticks += 1;
        }
        if s & status::V_SATURATED != 0 {
            c.v_saturated_ticks += 1;
        }
        if s & status::BRAKING != 0 {
            c.braking_ticks += 1;
        }
        if s & status::WAITING != 0 {
            c.waiting_ticks += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_step_below_the_safe_distance_is_counted() {
        let mut s = Safety::new(10.0, 1.0);
        s.observe(0.0, &[[0.0, 0.0], [0.0, 0.0], [20.0, 0.0]]);
        s.observe(0.5, &[[0.0, 0.0], [0.0, 0.0], [5.0, 0.0]]);
        s.observe(1.0, &[[0.0, 0.0], [0.0, 0.0], [4.0, 0.0]]);
        s.observe(1.5, &[[0.0, 0.0], [0.0, 0.0], [30.0, 0.0]]);
        s.finish();
        assert_eq!(s.steps_below, 2);
        assert_eq!(s.events.len(), 1);
        assert_eq!((s.events[0].t_start, s.events[0].t_end), (0.5, 1.0));
        assert_eq!(s.events[0].min_distance, 4.0);
        assert_eq!(s.min.as_ref().map(|m| m.distance), Some(4.0));
        assert_eq!(s.min_after_settle.as_ref().map(|m| m.distance), Some(4.0));
    }
}
