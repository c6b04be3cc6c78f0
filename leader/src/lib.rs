//! The leader process: eq. (2)–(5). It alone learns the curve, from the station's mission
//! (Assumption 1); it answers each camera frame with a command and broadcasts its state to the
//! followers.

use common::control::{leader_control, CurveSpec, LeaderGains};
use common::doorbell::Rang;
use common::ipc::{self, names};
use common::messages::*;
use common::process::{RunContext, RunError};
use common::wake::{self, source, Ringer};
use std::path::Path;

pub use common::mission::{mission_of, mission_to_law};

/// One leader step: the broadcast and the command that answer a pose.
pub fn step(
    law: Option<&(CurveSpec, LeaderGains)>,
    pose: &Pose,
    heartbeat: u64,
) -> (LeaderState, Command) {
    let usable = pose.valid != 0 && all_finite(&[pose.q, pose.v]);
    let broadcast = LeaderState {
        frame: pose.frame,
        t_capture: pose.t_capture,
        stamp_ns: monotonic_ns(),
        heartbeat,
        q: pose.q,
        v: pose.v,
        valid: usable as u32,
        _pad: 0,
    };
    let mut cmd = Command {
        frame: pose.frame,
        seq: pose.frame,
        pose_stamp_ns: pose.stamp_ns,
        robot: 0,
        ..Default::default()
    };
    if let (true, Some((curve, gains))) = (usable, law) {
        let t = leader_control(curve, gains, vec2(pose.q), vec2(pose.v));
        cmd.u = arr2(t.u);
        cmd.tracking = arr2(t.tracking);
        cmd.damping = arr2(t.damping);
        cmd.circulation = arr2(t.circulation);
        cmd.valid = 1;
    }
    cmd.stamp_ns = monotonic_ns();
    (broadcast, cmd)
}

pub fn run(run_dir: &Path) -> Result<(), RunError> {
    let rc = RunContext::open_as(run_dir, common::id::ProcessId::Leader)?;
    let lim = rc.limits;
    let n = rc.scenario.robot_count();
    let node = ipc::create_node(&rc.config, "leader")?;
    let mission = common::services::mission().subscriber(&node, &lim)?;
    let pose = common::services::pose(0).subscriber(&node, &lim)?;
    // The broadcast's event wakes observers (external clients); followers are rung.
    let broadcast = common::services::leader_state().outbox(&node, &lim)?;
    let cmd = common::services::cmd(0).publisher(&node, &lim)?;
    let plant = Ringer::open(&rc.wake, &node, "plant")?;
    let followers = (1..n)
        .map(|i| Ringer::open(&rc.wake, &node, &ipc::robot_name(i)))
        .collect::<Result<Vec<_>, _>>()?;

    let mut hops = common::latency::HopRecorder::bridged(&rc.bridged_hops());
    wake::with_waker(&rc.wake, &node, "leader", |waker| {
        wake::announce_ready(&rc.wake, &node, ipc::ready_id_of_robot(0))?;
        let mut rang = Rang::default();
        let mut law: Option<(CurveSpec, LeaderGains)> = None;
        let mut heartbeat = 0u64;
        let mut last_frame: Option<u64> = None;
        let lockstep = rc.scenario.clock == common::scenario::ClockMode::Lockstep;
        // The mission is in the history when the leader starts late; later ones ring.
        rang.set(source::STATION);
        while !ipc::termination_requested() {
            if rang.has(source::STATION) {
                ipc::drain(&mission, names::MISSION, |m| match mission_to_law(&m) {
                    Ok(l) => {
                        tracing::info!(curve = ?l.0, "mission received");
                        law = Some(l);
                    }
                    Err(e) => tracing::warn!("mission refused: {e}"),
                })?;
            }
            rang.clear_all();
            let mut latest: Option<Pose> = None;
            let now = monotonic_ns();
            // In lockstep one pose comes per ring.
            ipc::drain_until(
                &pose,
                "robot/0/pose",
                |p| {
                    hops.record_at("tracker_to_robot", p.stamp_ns, now);
                    if p.robot == 0 && last_frame.is_none_or(|f| p.frame > f) {
                        latest = Some(p);
                    }
                },
                |_| lockstep,
            )?;
            if let Some(p) = latest {
                heartbeat += 1;
                let (b, c) = step(law.as_ref(), &p, heartbeat);
                // Followers first: they are the ones waiting on this frame.
                broadcast.send(b)?;
                for f in &followers {
                    f.ring(source::LEADER)?;
                }
                ipc::ctx(cmd.send_copy(c), || "sending robot/0/cmd".into())?;
                plant.ring(source::robot(0))?;
                last_frame = Some(p.frame);
            }
            waker.wait(1, None, &mut rang)?;
        }
        Ok::<_, RunError>(())
    })??;
    let _ = hops.write(run_dir, "leader");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mission_round_trips_and_rejects_garbage() {
        let curve = CurveSpec::Ellipse {
            center: [1.0, 2.0],
            semi_axes: [3.0, 4.0],
        };
        let g = LeaderGains {
            k: 1.0,
            b: 2.0,
            omega: -3.0,
        };
        assert_eq!(mission_to_law(&mission_of(&curve, &g)), Ok((curve, g)));
        let mut bad = mission_of(&curve, &g);
        bad.k = f64::NAN;
        assert!(mission_to_law(&bad).is_err());
        bad = mission_of(&curve, &g);
        bad.kind = 9;
        assert!(mission_to_law(&bad).is_err());
    }

    #[test]
    fn without_a_mission_or_a_pose_the_leader_holds() {
        let p = Pose {
            frame: 3,
            valid: 1,
            ..Default::default()
        };
        let (b, c) = step(None, &p, 1);
        assert_eq!((b.valid, c.valid, c.frame), (1, 0, 3));
        let law = mission_to_law(&mission_of(
            &CurveSpec::Circle {
                center: [0.0, 0.0],
                radius: 200.0,
            },
            &LeaderGains {
                k: 5e-5,
                b: 5.0,
                omega: 20.0,
            },
        ))
        .expect("valid");
        let dropped = Pose { valid: 0, ..p };
        let (b, c) = step(Some(&law), &dropped, 2);
        assert_eq!((b.valid, c.valid), (0, 0));
        let nan = Pose {
            q: [f64::NAN, 0.0],
            ..p
        };
        assert_eq!(step(Some(&law), &nan, 3).1.valid, 0);
        let (_, c) = step(
            Some(&law),
            &Pose {
                q: [200.0, 0.0],
                ..p
            },
            4,
        );
        assert_eq!(c.valid, 1);
        assert!((c.u[1] + 20.0).abs() < 1e-12);
    }
}
