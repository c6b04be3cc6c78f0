//! A follower process: eq. (6)–(13). It knows only the leader's broadcast and its own sensing
//! (Assumption 2): its pose from the camera and its range-sensor view of the followers within R_d.
//! It answers frame f once it holds its pose, its view and the leader's broadcast of frame f.

use common::control::{follower_control, Barrier, FollowerGains, Ring, V2};
use common::doorbell::Rang;
use common::ipc::{self, names, Svc};
use common::messages::*;
use common::process::{RunContext, RunError};
use common::scenario::ClockMode;
use common::wake::{self, source, Ringer};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::collections::VecDeque;
use std::path::Path;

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
        let mut rel = [V2::zeros(); MAX_NEIGHBOURS];
        let mut count = 0;
        if let Some(v) = view.filter(|v| v.valid != 0) {
            let n = (v.count as usize).min(MAX_NEIGHBOURS);
            if all_finite(&v.rel[..n]) {
                for (slot, r) in rel.iter_mut().zip(&v.rel[..n]) {
                    *slot = vec2(*r);
                }
                count = n;
            }
        }
        let rel = &rel[..count];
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
                rel,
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

    /// The frame of the newest broadcast not answered yet.
    pub fn leader_frame(&self) -> Option<u64> {
        let l = self.leader?;
        self.last_answered
            .is_none_or(|f| l.frame > f)
            .then_some(l.frame)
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

    /// The oldest pose that came after the last answer and before `frame`: in lockstep every
    /// frame is answered in turn, so one is a frame this follower will never answer.
    pub fn skipped_before(&self, frame: u64) -> Option<u64> {
        self.poses
            .iter()
            .map(|p| p.frame)
            .filter(|&f| f < frame && self.last_answered.is_none_or(|a| f > a))
            .min()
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

/// A follower's ports.
struct Ports {
    pose: Subscriber<Svc, Pose, ()>,
    view: Subscriber<Svc, Neighbours, ()>,
    leader: Subscriber<Svc, LeaderState, ()>,
    cmd: Publisher<Svc, Command, ()>,
    plant: Ringer,
}

impl Ports {
    fn open(rc: &RunContext, node: &Node<Svc>, id: usize) -> Result<Self, RunError> {
        let lim = rc.limits;
        Ok(Ports {
            pose: common::services::pose(id).subscriber(node, &lim)?,
            view: common::services::neighbours(id).subscriber(node, &lim)?,
            leader: common::services::leader_state().subscriber(node, &lim)?,
            cmd: common::services::cmd(id).publisher(node, &lim)?,
            plant: Ringer::open(&rc.wake, node, "plant")?,
        })
    }

    fn send(&self, c: Command) -> Result<(), RunError> {
        ipc::ctx(self.cmd.send_copy(c), || "sending the command".into())?;
        self.plant.ring(source::robot(c.robot as usize))?;
        Ok(())
    }
}

pub fn run(run_dir: &Path, id: usize) -> Result<(), RunError> {
    let rc = RunContext::open_as(run_dir, common::id::ProcessId::Follower(id))?;
    let s = &rc.scenario;
    if id == 0 || id > s.follower_count() {
        return Err(RunError::Usage(format!(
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
    let name = ipc::robot_name(id);
    let node = ipc::create_node(&rc.config, &name)?;
    let ports = Ports::open(&rc, &node, id)?;
    let mut fleet = ipc::FleetView::open(&node, &rc.limits, s.robot_count())?;
    let mut hops = common::latency::HopRecorder::bridged(&rc.bridged_hops());
    wake::with_waker(&rc.wake, &node, &name, |waker| {
        wake::announce_ready(&rc.wake, &node, ipc::ready_id_of_robot(id))?;
        let mut matcher = FrameMatcher::default();
        let mut rang = Rang::default();
        // Realtime: a leader may fall silent without anyone ringing; look again after
        // leader_timeout (wall seconds at the run's speed).
        let recheck_ns = (1e9 * s.leader_timeout / s.speed) as u64;
        let lockstep = s.clock == ClockMode::Lockstep;
        fleet.refresh()?;
        while !ipc::termination_requested() {
            let deadline = (!lockstep).then(|| monotonic_ns() + recheck_ns);
            waker.wait(1, deadline, &mut rang)?;
            // The station rings when station/fleet changes.
            if rang.has(source::STATION) {
                fleet.refresh_if_changed()?;
            }
            rang.clear_all();
            read_inputs(&ports, &mut matcher, &mut hops, (id, lockstep))?;
            answer(&me, &ports, &mut matcher, fleet.is_running(0), s)?;
        }
        Ok::<_, RunError>(())
    })??;
    let _ = hops.write(run_dir, &name);
    Ok(())
}

/// Drains the leader's broadcast, then the follower's pose and range view into the matcher. In
/// lockstep the queues hold nothing newer than the broadcast's frame, so each stops there.
fn read_inputs(
    ports: &Ports,
    matcher: &mut FrameMatcher,
    hops: &mut common::latency::HopRecorder,
    (id, lockstep): (usize, bool),
) -> Result<(), RunError> {
    let now = monotonic_ns();
    ipc::drain(&ports.leader, names::LEADER_STATE, |l| {
        hops.record_at("leader_to_follower", l.stamp_ns, now);
        matcher.leader(l)
    })?;
    let target = matcher.leader_frame().filter(|_| lockstep);
    let reached = |frame: u64| target.is_some_and(|f| frame >= f);
    ipc::drain_until(
        &ports.pose,
        "pose",
        |p| {
            hops.record_at("tracker_to_robot", p.stamp_ns, now);
            if p.robot as usize == id {
                matcher.pose(p);
            }
        },
        |p| reached(p.frame),
    )?;
    ipc::drain_until(
        &ports.view,
        "neighbours",
        |v| {
            if v.robot as usize == id {
                matcher.view(v);
            }
        },
        |v| reached(v.frame),
    )?;
    Ok(())
}

/// Answers the newest frame it can: with the law when pose and broadcast match, else as the
/// leader's silence says.
fn answer(
    me: &Follower,
    ports: &Ports,
    matcher: &mut FrameMatcher,
    leader_running: bool,
    s: &common::scenario::FleetScenario,
) -> Result<(), RunError> {
    let lockstep = s.clock == ClockMode::Lockstep;
    // Only lockstep answers every frame in turn; in realtime answering the newest is the rule.
    let skipped = lockstep
        .then(|| matcher.leader_frame())
        .flatten()
        .and_then(|f| matcher.skipped_before(f).map(|k| (k, f)));
    if let Some((p, l, v)) = matcher.ready() {
        if let Some((frame, answered)) = skipped {
            // Lockstep answers every frame; a gap means the broadcast of `frame` never came
            // (or came after a newer one), and the plant timed this robot out there.
            tracing::warn!(
                robot = me.id,
                frame,
                answered,
                "frame never answered: no broadcast of it was here before a newer one"
            );
        }
        return ports.send(me.step(&p, &l, v.as_ref()));
    }
    let Some((p, age)) = matcher.unanswered() else {
        return Ok(());
    };
    match on_silence(lockstep && leader_running, lockstep, age, s.leader_timeout) {
        Silence::Wait => Ok(()),
        Silence::Hold => {
            matcher.answered(p.frame);
            ports.send(Command {
                frame: p.frame,
                seq: p.frame,
                robot: me.id as u32,
                valid: 0,
                stamp_ns: monotonic_ns(),
                ..Default::default()
            })
        }
        Silence::Brake => {
            matcher.answered(p.frame);
            ports.send(me.brake(&p))
        }
    }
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
    fn a_frame_left_behind_by_a_newer_broadcast_is_named() {
        let mut m = FrameMatcher::default();
        let pose = |frame| Pose {
            frame,
            valid: 1,
            ..Default::default()
        };
        m.pose(pose(0));
        m.pose(pose(1));
        m.leader(LeaderState {
            frame: 1,
            valid: 1,
            ..Default::default()
        });
        assert_eq!(m.skipped_before(1), Some(0), "frame 0 had no broadcast");
        assert_eq!(m.ready().map(|r| r.0.frame), Some(1));
        m.pose(pose(2));
        assert_eq!(m.skipped_before(2), None, "answered in turn");
        assert_eq!(m.skipped_before(3), Some(2));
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
