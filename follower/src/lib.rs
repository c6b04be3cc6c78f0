//! A follower process: eq. (6)–(13). It knows only the leader's broadcast and its own sensing
//! (Assumption 2): its pose from the camera and its range-sensor view of the followers within R_d.
//! It answers frame f once it holds its pose, its view and the leader's broadcast of frame f.

use common::control::{follower_control, Barrier, FollowerGains, Ring, V2};
use common::ipc::{self, names, Inbox, Outbox};
use common::messages::*;
use common::process::{RunContext, RunError};
use std::collections::VecDeque;
use std::path::Path;
use std::time::Duration;

/// The follower's law with its gains, as a plain struct (no I/O).
#[derive(Debug, Clone, Copy)]
pub struct Follower {
    pub id: usize,
    pub gains: FollowerGains,
    pub ring: Ring,
    pub barrier: Barrier,
}

impl Follower {
    /// The command that answers frame `pose.frame`.
    pub fn step(&self, pose: &Pose, leader: &LeaderState, view: Option<&Neighbours>) -> Command {
        let mut cmd = Command {
            frame: pose.frame,
            seq: pose.frame,
            pose_stamp_ns: pose.stamp_ns,
            robot: self.id as u32,
            ..Default::default()
        };
        let mut rel: Vec<V2> = Vec::new();
        if let Some(v) = view.filter(|v| v.valid != 0) {
            let count = (v.count as usize).min(MAX_NEIGHBOURS);
            if all_finite(&v.rel[..count]) {
                rel.extend(v.rel[..count].iter().map(|r| vec2(*r)));
            }
        }
        let usable = pose.valid != 0
            && leader.valid != 0
            && leader.frame == pose.frame
            && all_finite(&[pose.q, pose.v, leader.q, leader.v]);
        if usable {
            let t = follower_control(
                &self.gains,
                &self.ring,
                &self.barrier,
                vec2(pose.q),
                vec2(pose.v),
                vec2(leader.q),
                vec2(leader.v),
                &rel,
            );
            cmd.u = arr2(t.u);
            cmd.tracking = arr2(t.tracking);
            cmd.damping = arr2(t.damping);
            cmd.avoidance = arr2(t.avoidance);
            cmd.circulation = arr2(t.circulation);
            cmd.centripetal = arr2(t.centripetal);
            cmd.valid = 1;
        }
        cmd.stamp_ns = monotonic_ns();
        cmd
    }

    /// Without a leader to follow: brake in place with the follower's own damping, rather than
    /// chase a ghost.
    pub fn brake(&self, pose: &Pose) -> Command {
        let usable = pose.valid != 0 && all_finite(&[pose.v]);
        let u = [-self.gains.b * pose.v[0], -self.gains.b * pose.v[1]];
        Command {
            frame: pose.frame,
            seq: pose.frame,
            robot: self.id as u32,
            u: if usable { u } else { [0.0; 2] },
            damping: if usable { u } else { [0.0; 2] },
            pose_stamp_ns: pose.stamp_ns,
            valid: usable as u32,
            stamp_ns: monotonic_ns(),
            ..Default::default()
        }
    }
}

/// What a follower does with a frame for which no broadcast has come.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Silence {
    /// The broadcast may still come: wait for it.
    Wait,
    /// Answer without moving the command (the plant keeps the last one).
    Hold,
    /// The leader has been silent longer than `followers.leader_timeout`: brake in place.
    Brake,
}

/// `leader_may_come`: lockstep and the station reports the leader running, so its broadcast of
/// this frame is certain to come. Otherwise the age of the newest broadcast decides.
pub fn on_silence(leader_may_come: bool, lockstep: bool, age: f64, leader_timeout: f64) -> Silence {
    if leader_may_come {
        Silence::Wait
    } else if age > leader_timeout {
        Silence::Brake
    } else if lockstep {
        Silence::Hold
    } else {
        Silence::Wait
    }
}

/// Matches poses, views and broadcasts by frame; they arrive in any order.
#[derive(Default)]
pub struct FrameMatcher {
    poses: VecDeque<Pose>,
    views: VecDeque<Neighbours>,
    leader: Option<LeaderState>,
    last_answered: Option<u64>,
    /// Capture time of the newest valid broadcast.
    leader_seen: Option<f64>,
}

const KEEP: usize = 8;

impl FrameMatcher {
    pub fn pose(&mut self, p: Pose) {
        self.poses.push_back(p);
        if self.poses.len() > KEEP {
            self.poses.pop_front();
        }
    }
    pub fn view(&mut self, v: Neighbours) {
        self.views.push_back(v);
        if self.views.len() > KEEP {
            self.views.pop_front();
        }
    }
    pub fn leader(&mut self, l: LeaderState) {
        if self.leader.is_none_or(|x| l.frame >= x.frame) {
            self.leader = Some(l);
            if l.valid != 0 && l.t_capture.is_finite() {
                self.leader_seen = Some(l.t_capture);
            }
        }
    }

    /// The newest pose not answered yet, and how long the leader has been silent at it.
    pub fn unanswered(&self) -> Option<(Pose, f64)> {
        let p = *self.poses.back()?;
        if self.last_answered.is_some_and(|f| p.frame <= f) {
            return None;
        }
        Some((p, p.t_capture - self.leader_seen.unwrap_or(0.0)))
    }

    pub fn answered(&mut self, frame: u64) {
        self.last_answered = Some(frame);
    }

    /// The newest unanswered frame for which pose and broadcast are both here.
    pub fn ready(&mut self) -> Option<(Pose, LeaderState, Option<Neighbours>)> {
        let l = self.leader?;
        if self.last_answered.is_some_and(|f| l.frame <= f) {
            return None;
        }
        let p = *self.poses.iter().rev().find(|p| p.frame == l.frame)?;
        let v = self
            .views
            .iter()
            .rev()
            .find(|v| v.frame == l.frame)
            .copied();
        self.last_answered = Some(l.frame);
        Some((p, l, v))
    }
}

pub fn run(run_dir: &Path, id: usize) -> Result<(), RunError> {
    let rc = RunContext::open(run_dir)?;
    let s = &rc.scenario;
    if id == 0 || id > s.follower_count() {
        return Err(RunError::Other(format!(
            "--id {id} is not a follower of this fleet (1 … {})",
            s.follower_count()
        )));
    }
    let me = Follower {
        id,
        gains: s.followers[id - 1].gains,
        ring: s.ring,
        barrier: s.barrier,
    };
    let lim = rc.limits;
    let name = ipc::robot_name(id);
    let node = ipc::create_node(&rc.config, &name)?;
    // Normally the leader's broadcast wakes us: the tracker publishes our pose before the
    // leader's, quietly. It wakes us on our pose only when the leader may be silent.
    let pose = Inbox::<Pose>::open(
        &node,
        &lim,
        &names::pose(id),
        lim.per_robot(),
        lim.event_one_to_one(),
    )?;
    let mut fleet = ipc::FleetView::open(&node, &lim, s.robot_count())?;
    let fleet_events = ipc::fleet_listener(&node, &lim)?;
    let lockstep = s.clock == common::scenario::ClockMode::Lockstep;
    let leader_timeout = s.leader_timeout;
    let view = ipc::subscriber::<Neighbours>(&node, &lim, &names::neighbours(id), lim.per_robot())?;
    let leader = Inbox::<LeaderState>::open(
        &node,
        &lim,
        names::LEADER_STATE,
        lim.broadcast(),
        lim.event_one_to_many(),
    )?;
    let cmd = Outbox::<Command>::open(
        &node,
        &lim,
        &names::cmd(id),
        lim.per_robot(),
        lim.event_one_to_one(),
    )?;

    let waitset = ipc::new_waitset()?;
    let lg = ipc::ctx(waitset.attach_notification(&leader.listener), || {
        "attach leader".into()
    })?;
    let pg = ipc::ctx(waitset.attach_notification(&pose.listener), || {
        "attach pose".into()
    })?;
    let fg = ipc::ctx(waitset.attach_notification(&fleet_events), || {
        "attach fleet".into()
    })?;
    ipc::announce_ready(&node, &lim, ipc::ready_id_of_robot(id))?;

    let mut matcher = FrameMatcher::default();
    let mut hops = common::latency::HopRecorder::default();
    let mut running = true;
    while running {
        running = ipc::wait_once(&waitset, Duration::from_secs(1), |wid| {
            if wid.has_event_from(&lg) {
                let _ = leader.clear_events();
            }
            if wid.has_event_from(&pg) {
                let _ = pose.clear_events();
            }
            if wid.has_event_from(&fg) {
                let _ = fleet_events.try_wait(|_| {});
            }
        })?;
        fleet.refresh_if_changed()?;
        pose.drain(|p| {
            hops.record("tracker_to_robot", p.stamp_ns);
            if p.robot as usize == id {
                matcher.pose(p);
            }
        })?;
        loop {
            match ipc::ctx(view.receive(), || "receiving neighbours".into())? {
                Some(v) if v.robot as usize == id => matcher.view(*v),
                Some(_) => {}
                None => break,
            }
        }
        leader.drain(|l| {
            hops.record("leader_to_follower", l.stamp_ns);
            matcher.leader(l)
        })?;
        if let Some((p, l, v)) = matcher.ready() {
            cmd.send(me.step(&p, &l, v.as_ref()))?;
        } else if let Some((p, age)) = matcher.unanswered() {
            let leader_may_come = lockstep && fleet.is_running(0);
            match on_silence(leader_may_come, lockstep, age, leader_timeout) {
                Silence::Wait => {}
                Silence::Hold => {
                    matcher.answered(p.frame);
                    cmd.send(Command {
                        frame: p.frame,
                        seq: p.frame,
                        robot: id as u32,
                        valid: 0,
                        stamp_ns: monotonic_ns(),
                        ..Default::default()
                    })?;
                }
                Silence::Brake => {
                    matcher.answered(p.frame);
                    cmd.send(me.brake(&p))?;
                }
            }
        }
    }
    let _ = hops.write(run_dir, &name);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn follower() -> Follower {
        Follower {
            id: 1,
            gains: FollowerGains {
                k1: 6.0,
                k2: 6.0,
                b: 2.0,
                omega: 100.0,
                centripetal: 1.0,
            },
            ring: Ring {
                r_outer: 60.0,
                r_inner: 20.0,
            },
            barrier: Barrier {
                k: 20.0,
                sensing_range: 25.0,
                safe_distance: 10.0,
            },
        }
    }

    #[test]
    fn frames_are_answered_once_both_inputs_are_here_in_any_order() {
        let mut m = FrameMatcher::default();
        m.pose(Pose {
            frame: 1,
            valid: 1,
            ..Default::default()
        });
        assert!(m.ready().is_none());
        m.leader(LeaderState {
            frame: 1,
            valid: 1,
            ..Default::default()
        });
        assert_eq!(m.ready().map(|r| r.0.frame), Some(1));
        assert!(m.ready().is_none(), "answered once");
        m.leader(LeaderState {
            frame: 2,
            valid: 1,
            ..Default::default()
        });
        assert!(m.ready().is_none());
        m.pose(Pose {
            frame: 2,
            valid: 1,
            ..Default::default()
        });
        assert_eq!(m.ready().map(|r| r.0.frame), Some(2));
    }

    #[test]
    fn a_silent_leader_is_waited_for_then_braked_for() {
        // lockstep with the leader running: its broadcast is certain to come
        assert_eq!(on_silence(true, true, 10.0, 0.5), Silence::Wait);
        // leader down: hold until the timeout, then brake
        assert_eq!(on_silence(false, true, 0.2, 0.5), Silence::Hold);
        assert_eq!(on_silence(false, true, 0.6, 0.5), Silence::Brake);
        // realtime: wait for the broadcast until it is stale
        assert_eq!(on_silence(false, false, 0.2, 0.5), Silence::Wait);
        assert_eq!(on_silence(false, false, 0.6, 0.5), Silence::Brake);
        let f = follower();
        let p = Pose {
            frame: 9,
            v: [3.0, -1.0],
            valid: 1,
            ..Default::default()
        };
        let c = f.brake(&p);
        assert_eq!((c.u, c.valid, c.frame), ([-6.0, 2.0], 1, 9));
        let mut m = FrameMatcher::default();
        m.leader(LeaderState {
            frame: 1,
            t_capture: 1.0,
            valid: 1,
            ..Default::default()
        });
        m.pose(Pose {
            frame: 5,
            t_capture: 1.7,
            valid: 1,
            ..Default::default()
        });
        let (p, age) = m.unanswered().expect("frame 5 is open");
        assert_eq!(p.frame, 5);
        assert!((age - 0.7).abs() < 1e-12);
        m.answered(5);
        assert!(m.unanswered().is_none());
    }

    #[test]
    fn a_dropped_pose_or_a_garbage_view_never_moves_the_robot_wrongly() {
        let f = follower();
        let l = LeaderState {
            frame: 4,
            valid: 1,
            ..Default::default()
        };
        let p = Pose {
            frame: 4,
            q: [40.0, 0.0],
            valid: 0,
            robot: 1,
            ..Default::default()
        };
        assert_eq!(f.step(&p, &l, None).valid, 0);
        let p = Pose { valid: 1, ..p };
        let mut view = Neighbours {
            frame: 4,
            valid: 1,
            count: 1,
            ..Default::default()
        };
        view.rel[0] = [f64::NAN, 0.0];
        let c = f.step(&p, &l, Some(&view));
        assert_eq!(c.valid, 1);
        assert!(all_finite(&[c.u]));
        assert_eq!(c.avoidance, [0.0, 0.0]);
        // a count beyond the capacity is clamped, not trusted
        let view = Neighbours {
            frame: 4,
            valid: 1,
            count: 10_000,
            ..Default::default()
        };
        assert_eq!(f.step(&p, &l, Some(&view)).valid, 1);
    }
}
