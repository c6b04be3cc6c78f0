//! The world as the plant integrates it: N+1 double integrators (eq. 1) under a zero-order hold,
//! with actuator and speed limits and the command watchdog (docs/design.md, "The sampled-data loop").

use crate::stats::CommandCounters;
use common::control::{saturate, V2};
use common::messages::{all_finite, status, Command, RobotState};
use common::scenario::Scenario;

#[derive(Debug, Clone, Copy)]
pub struct Robot {
    pub q: V2,
    pub v: V2,
    /// The latest fresh command and the tick it arrived at.
    pub command: Option<(V2, u64)>,
    /// What was applied over the last tick.
    pub applied: V2,
    pub status: u32,
    /// The speed limit scaled v down in the step that produced it. Kept apart from `status`,
    /// which `inputs` rebuilds every tick, so that the bit reaches the state's readers
    /// (plant/state, trajectory.csv, the counters) with the velocity it describes.
    pub v_limited: bool,
    /// The station reports the robot's process down or frozen.
    pub down: bool,
}

pub struct World {
    pub robots: Vec<Robot>,
    pub dt: f64,
    pub u_max: Option<f64>,
    pub v_max: Option<f64>,
    pub timeout_ticks: u64,
    pub brake: f64,
}

impl World {
    pub fn new<C>(s: &Scenario<C>) -> Self {
        let mut starts = vec![s.leader_start];
        starts.extend(s.followers.iter().map(|f| f.start));
        let robots = starts
            .into_iter()
            .map(|q| Robot {
                q: V2::new(q[0], q[1]),
                v: V2::zeros(),
                command: None,
                applied: V2::zeros(),
                status: status::WAITING,
                v_limited: false,
                down: false,
            })
            .collect();
        World {
            robots,
            dt: s.dt(),
            u_max: s.plant.u_max,
            v_max: s.plant.v_max,
            // "older than command_timeout": a command exactly that old still holds.
            timeout_ticks: s.ticks(s.plant.command_timeout),
            brake: s.plant.brake,
        }
    }

    pub fn set_command(&mut self, robot: usize, u: V2, tick: u64) {
        self.robots[robot].command = Some((u, tick));
    }

    /// Step 1 of the loop: the input each robot gets over tick `tick`, after the watchdog and
    /// the actuator limit.
    pub fn inputs(&mut self, tick: u64) {
        for r in &mut self.robots {
            let (raw, st) = match r.command {
                None => (-self.brake * r.v, status::WAITING),
                Some((_, at)) if tick - at > self.timeout_ticks => {
                    (-self.brake * r.v, status::BRAKING)
                }
                Some((u, _)) => (u, 0),
            };
            let (u, hit) = saturate(raw, self.u_max);
            r.applied = u;
            r.status = st
                | if hit { status::U_SATURATED } else { 0 }
                | if r.v_limited { status::V_SATURATED } else { 0 }
                | if r.down { status::PROCESS_DOWN } else { 0 };
        }
    }

    /// Steps 2–3: exact integration of eq. (1) under the zero-order hold, then the speed limit.
    pub fn integrate(&mut self) {
        let dt = self.dt;
        for r in &mut self.robots {
            let u = r.applied;
            r.q += r.v * dt + 0.5 * u * dt * dt;
            r.v += u * dt;
            let (v, hit) = saturate(r.v, self.v_max);
            r.v = v;
            r.v_limited = hit;
            // plant/state publishes this state before the next `inputs`: its V_SATURATED bit
            // must already describe the new velocity.
            r.status = if hit {
                r.status | status::V_SATURATED
            } else {
                r.status & !status::V_SATURATED
            };
        }
    }

    pub fn wire_state(&self, i: usize) -> RobotState {
        let r = &self.robots[i];
        RobotState {
            q: [r.q.x, r.q.y],
            v: [r.v.x, r.v.y],
            u: [r.applied.x, r.applied.y],
            status: r.status,
            robot: i as u32,
        }
    }
}

/// The plant's side of the safe command path: robot k's service must carry robot k's finite,
/// new commands. Everything else is dropped and counted.
pub struct CommandGate {
    last_seq: Vec<Option<u64>>,
    pending: Vec<Option<V2>>,
    pub counters: CommandCounters,
}

impl CommandGate {
    pub fn new(robots: usize) -> Self {
        Self {
            last_seq: vec![None; robots],
            pending: vec![None; robots],
            counters: CommandCounters::default(),
        }
    }

    /// Checks a command read from robot `i`'s service; returns it when it is well-formed and
    /// new (a `valid = 0` answer counts as an answer that keeps the previous command).
    pub fn accept(&mut self, i: usize, c: &Command) -> Option<Command> {
        if c.robot as usize != i {
            self.counters.rejected_wrong_robot += 1;
            tracing::warn!(
                service = i,
                claimed = c.robot,
                "command names another robot; dropped"
            );
            return None;
        }
        if self.last_seq[i].is_some_and(|s| c.seq <= s) {
            self.counters.stale += 1;
            return None;
        }
        if !all_finite(&[c.u]) {
            self.counters.rejected_non_finite += 1;
            tracing::warn!(robot = i, "command is not finite; dropped");
            return None;
        }
        self.last_seq[i] = Some(c.seq);
        if c.valid == 0 {
            self.counters.held += 1;
        } else {
            self.counters.accepted += 1;
            self.pending[i] = Some(V2::new(c.u[0], c.u[1]));
        }
        Some(*c)
    }

    /// The fresh commands accepted since the last call.
    pub fn take(&mut self) -> Vec<(usize, V2)> {
        self.pending
            .iter_mut()
            .enumerate()
            .filter_map(|(i, p)| p.take().map(|u| (i, u)))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::scenario::Overrides;
    use std::path::Path;

    fn world(extra: &str) -> World {
        let text = format!("[followers]\ncount = 1\nstart = [[0.0, 0.0]]\n{extra}");
        let s = Scenario::parse(&text, Path::new("t"), &Overrides::default()).expect("valid");
        World::new(&s)
    }

    #[test]
    fn zero_order_hold_is_exact_for_constant_input() {
        let mut w = world("[plant]\nrate_hz = 10\n");
        w.set_command(1, V2::new(2.0, 0.0), 0);
        for k in 0..10 {
            w.inputs(k);
            w.set_command(1, V2::new(2.0, 0.0), k);
            w.integrate();
        }
        // q = ½ a t² and v = a t after 1 s
        assert!((w.robots[1].q.x - 1.0).abs() < 1e-12);
        assert!((w.robots[1].v.x - 2.0).abs() < 1e-12);
    }

    #[test]
    fn a_robot_without_a_command_is_braked_too() {
        // No command has reached robot 1 yet; if it moves (pushed, say) the brake slows it.
        let mut w = world("[plant]\nbrake = 5.0\n");
        w.robots[1].v = V2::new(10.0, -4.0);
        w.inputs(0);
        assert_eq!(w.robots[1].applied, V2::new(-50.0, 20.0));
        assert_eq!(w.robots[1].status, status::WAITING);
    }

    #[test]
    fn stale_commands_fall_back_to_the_brake() {
        let mut w = world("[plant]\nrate_hz = 100\ncommand_timeout = 0.05\nbrake = 5.0\n");
        w.robots[1].v = V2::new(10.0, 0.0);
        w.set_command(1, V2::new(1.0, 0.0), 0);
        w.inputs(5);
        assert_eq!(w.robots[1].applied, V2::new(1.0, 0.0));
        w.inputs(6);
        assert_eq!(w.robots[1].status & status::BRAKING, status::BRAKING);
        assert_eq!(w.robots[1].applied, V2::new(-50.0, 0.0));
    }

    #[test]
    fn the_gate_drops_foreign_non_finite_and_old_commands() {
        let mut g = CommandGate::new(3);
        let cmd = |robot: u32, seq: u64, u: [f64; 2]| Command {
            robot,
            seq,
            frame: seq,
            u,
            valid: 1,
            ..Default::default()
        };
        assert!(g.accept(1, &cmd(1, 5, [1.0, 2.0])).is_some());
        assert!(
            g.accept(1, &cmd(2, 6, [1.0, 2.0])).is_none(),
            "names another robot"
        );
        assert!(
            g.accept(1, &cmd(1, 5, [1.0, 2.0])).is_none(),
            "same sequence number"
        );
        assert!(
            g.accept(1, &cmd(1, 4, [1.0, 2.0])).is_none(),
            "older sequence number"
        );
        // valid = 0: an answer that keeps the previous command, counted as held.
        let hold = Command {
            valid: 0,
            ..cmd(1, 6, [9.0, 9.0])
        };
        assert_eq!(g.accept(1, &hold).map(|c| c.seq), Some(6));
        assert!(g.accept(1, &cmd(1, 7, [f64::NAN, 0.0])).is_none());
        assert!(g.accept(1, &cmd(1, 8, [f64::INFINITY, 0.0])).is_none());
        assert!(g.accept(2, &cmd(2, 1, [0.5, 0.0])).is_some());
        let c = &g.counters;
        assert_eq!(
            (
                c.accepted,
                c.rejected_wrong_robot,
                c.stale,
                c.rejected_non_finite
            ),
            (2, 1, 2, 2)
        );
        assert_eq!(c.held, 1);
        assert_eq!(
            g.take(),
            vec![(1, V2::new(1.0, 2.0)), (2, V2::new(0.5, 0.0))]
        );
        assert!(g.take().is_empty());
    }

    /// The plant's tick as `plant::run` orders it: inputs, then the readers of the tick (the
    /// counters and trajectory.csv), then the step, then plant/state.
    fn tick(w: &mut World, k: u64, counters: &mut [crate::stats::RobotCounters]) -> Vec<u32> {
        w.inputs(k);
        crate::stats::count_status(counters, w.robots.iter().map(|r| r.status));
        let logged = w.robots.iter().map(|r| r.status).collect();
        w.integrate();
        logged
    }

    #[test]
    fn limits_scale_input_and_speed() {
        let mut w = world("[plant]\nrate_hz = 10\nu_max = 1.0\nv_max = 0.5\n");
        w.set_command(1, V2::new(30.0, 40.0), 0);
        w.inputs(0);
        assert!((w.robots[1].applied - V2::new(0.6, 0.8)).norm() < 1e-12);
        assert_ne!(w.robots[1].status & status::U_SATURATED, 0);
        for _ in 0..20 {
            w.integrate();
        }
        assert!((w.robots[1].v.norm() - 0.5).abs() < 1e-12);
    }

    #[test]
    fn the_v_saturated_bit_reaches_the_logged_status_the_counters_and_plant_state() {
        // u = 2 cm/s² at 10 Hz: v = 0.2, 0.4, then 0.6 is cut to v_max = 0.5 by the step of
        // tick 2 and by every step after it. The state of tick k carries the bit when the step
        // that produced it (tick k − 1) cut it: ticks 3 … 9 of 10.
        let mut w = world("[plant]\nrate_hz = 10\nv_max = 0.5\n");
        let mut counters = vec![crate::stats::RobotCounters::default(); 2];
        let mut logged = vec![];
        for k in 0..10 {
            w.set_command(1, V2::new(2.0, 0.0), k);
            logged.push(tick(&mut w, k, &mut counters)[1]);
            // What plant/state publishes after the step: the bit of the velocity it carries.
            let published = w.wire_state(1).status & status::V_SATURATED != 0;
            assert_eq!(published, k >= 2, "plant/state after tick {k}");
        }
        let with_bit: Vec<u64> = (0..10)
            .filter(|&k| logged[k as usize] & status::V_SATURATED != 0)
            .collect();
        assert_eq!(with_bit, vec![3, 4, 5, 6, 7, 8, 9]);
        assert_eq!(counters[1].v_saturated_ticks, 7);
        assert_eq!(counters[1].u_saturated_ticks, 0);
        // The leader never moved: its bit never shows.
        assert_eq!(counters[0].v_saturated_ticks, 0);
        // Once the robot slows below the limit, the bit goes with the step that ends it.
        w.set_command(1, V2::new(-2.0, 0.0), 10);
        assert_ne!(tick(&mut w, 10, &mut counters)[1] & status::V_SATURATED, 0);
        assert_eq!(w.wire_state(1).status & status::V_SATURATED, 0);
        w.set_command(1, V2::new(-2.0, 0.0), 11);
        assert_eq!(tick(&mut w, 11, &mut counters)[1] & status::V_SATURATED, 0);
        assert_eq!(counters[1].v_saturated_ticks, 8);
    }

    #[test]
    fn the_counters_count_waiting_braking_and_saturated_ticks() {
        // 10 Hz, command_timeout 0.2 s = 2 ticks: robot 1's only command (at tick 0) holds over
        // ticks 0, 1, 2 and the brake takes over at tick 3; the leader never commands and waits
        // all 10 ticks. u = 50 > u_max = 10: saturated while the command holds.
        let mut w =
            world("[plant]\nrate_hz = 10\nu_max = 10.0\ncommand_timeout = 0.2\nbrake = 1.0\n");
        let mut counters = vec![crate::stats::RobotCounters::default(); 2];
        w.set_command(1, V2::new(50.0, 0.0), 0);
        let mut braking_from = None;
        for k in 0..10 {
            let st = tick(&mut w, k, &mut counters)[1];
            if st & status::BRAKING != 0 && braking_from.is_none() {
                braking_from = Some(k);
            }
        }
        assert_eq!(braking_from, Some(3));
        assert_eq!(
            (
                counters[1].u_saturated_ticks,
                counters[1].braking_ticks,
                counters[1].waiting_ticks
            ),
            (3, 7, 0)
        );
        assert_eq!(
            (counters[0].waiting_ticks, counters[0].braking_ticks),
            (10, 0)
        );
        // Braking is u = −b_brake·v: v = 3 cm/s after three ticks at 10 cm/s², then it decays.
        assert!((w.robots[1].v.x - 3.0 * 0.9f64.powi(7)).abs() < 1e-9);
    }
}
