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
    /// The pairs below r_d at the last pass, each with the pass that last saw it there.
    open: std::collections::HashMap<(usize, usize), (BelowSafeDistance, u64)>,
    pass: u64,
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
            pass: 0,
            events: vec![],
            steps_below: 0,
            min: None,
            min_after_settle: None,
        }
    }

    /// Followers are robots 1..; the leader is not part of the avoidance law (eq. 9).
    pub fn observe(&mut self, t: f64, q: &[[f64; 2]]) {
        let sd2 = self.safe_distance * self.safe_distance;
        self.pass += 1;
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
                    self.below(a, b, t, d2.sqrt());
                }
            }
        }
        // Only the pairs below r_d touch the map: a lookup for each of the 19 900 pairs of 200
        // followers, while any pair was below, was 79% of the plant's CPU (docs/hosts.md).
        let pass = self.pass;
        let closed = self.open.extract_if(|_, e| e.1 != pass);
        self.events.extend(closed.map(|(_, e)| e.0));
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

    /// Pair (a, b) is `d` apart, below r_d, at time `t`.
    fn below(&mut self, a: usize, b: usize, t: f64, d: f64) {
        self.steps_below += 1;
        let (e, seen) = self.open.entry((a, b)).or_insert((
            BelowSafeDistance {
                a,
                b,
                t_start: t,
                t_end: t,
                steps: 0,
                min_distance: d,
            },
            0,
        ));
        *seen = self.pass;
        e.t_end = t;
        e.steps += 1;
        e.min_distance = e.min_distance.min(d);
    }

    pub fn finish(&mut self) {
        let mut rest: Vec<_> = self.open.drain().map(|(_, e)| e.0).collect();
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

    #[test]
    fn a_pair_that_parts_closes_while_another_stays_below() {
        let mut s = Safety::new(10.0, 0.0);
        // Followers 1 and 2 are 3 apart for two passes, 1 and 3 are 6 apart for all four,
        // 2 and 3 are 9 apart while 2 is close, and then 2 leaves; robot 0 is the leader.
        let near = [[500.0, 0.0], [0.0, 0.0], [3.0, 0.0], [-6.0, 0.0]];
        let far = [[500.0, 0.0], [0.0, 0.0], [300.0, 0.0], [-6.0, 0.0]];
        for (t, q) in [(0.0, near), (0.1, near), (0.2, far), (0.3, far)] {
            s.observe(t, &q);
        }
        s.observe(0.4, &near);
        s.finish();
        let got: Vec<_> = s
            .events
            .iter()
            .map(|e| (e.a, e.b, e.t_start, e.t_end, e.steps, e.min_distance))
            .collect();
        assert_eq!(
            got,
            [
                (1, 2, 0.0, 0.1, 2, 3.0),
                (1, 3, 0.0, 0.4, 5, 6.0),
                (2, 3, 0.0, 0.1, 2, 9.0),
                (1, 2, 0.4, 0.4, 1, 3.0),
                (2, 3, 0.4, 0.4, 1, 9.0),
            ]
        );
        assert_eq!(s.steps_below, 2 * 3 + 2 + 3);
        assert_eq!(
            s.min.as_ref().map(|m| (m.a, m.b, m.distance)),
            Some((1, 2, 3.0))
        );
    }
}
