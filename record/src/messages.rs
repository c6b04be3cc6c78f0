//! ringleader's own MCAP messages (`ringleader.*`): one struct per message kind, which the
//! writer serialises, the replay deserialises and the channel's JSON schema is derived from
//! (`file::Topic::schema`; doc comments become the schema's descriptions), so that a field cannot
//! be in the messages and not in the schema, or the other way round.
//!
//! The raw topics keep the wire types' units: cm, cm/s, cm/s², simulated s. A recorded `stamp_ns`
//! is the publisher's CLOCK_MONOTONIC ns at publication; the replay stamps what it republishes
//! afresh.

use common::latency::Percentiles;
use common::messages::*;
use common::report::{FaultSummary, Summary};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// A planar vector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "ringleader.Vector2")]
pub struct Vector2 {
    pub x: f64,
    pub y: f64,
}

impl From<[f64; 2]> for Vector2 {
    fn from(a: [f64; 2]) -> Self {
        Vector2 { x: a[0], y: a[1] }
    }
}

/// One robot of a plant state; its index in `robots` is its id.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "ringleader.RobotState")]
pub struct RobotStateJson {
    /// Robot id, 0 = leader.
    pub robot: u32,
    /// cm.
    pub x: f64,
    /// cm.
    pub y: f64,
    /// cm/s.
    pub vx: f64,
    /// cm/s.
    pub vy: f64,
    /// cm/s², the input applied over the tick that starts here.
    pub ux: f64,
    /// cm/s².
    pub uy: f64,
    /// Bits: 1 waiting, 2 braking, 4 u saturated, 8 v saturated, 16 process down.
    pub status: u32,
}

/// `/plant/state`: the plant's state at every tick.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "ringleader.PlantState")]
pub struct PlantStateJson {
    /// Plant tick.
    pub tick: u64,
    /// Simulated s.
    pub t: f64,
    /// CLOCK_MONOTONIC ns at publication.
    pub stamp_ns: u64,
    /// The last state of the run.
    pub finished: bool,
    /// Index = robot id.
    pub robots: Vec<RobotStateJson>,
}

impl PlantStateJson {
    pub fn of(h: &PlantStateHeader, robots: &[RobotState]) -> Self {
        PlantStateJson {
            tick: h.tick,
            t: h.t,
            stamp_ns: h.stamp_ns,
            finished: h.finished != 0,
            robots: robots
                .iter()
                .map(|r| RobotStateJson {
                    robot: r.robot,
                    x: r.q[0],
                    y: r.q[1],
                    vx: r.v[0],
                    vy: r.v[1],
                    ux: r.u[0],
                    uy: r.u[1],
                    status: r.status,
                })
                .collect(),
        }
    }

    /// The wire types again, stamped `stamp_ns`.
    pub fn to_wire(&self, stamp_ns: u64) -> (PlantStateHeader, Vec<RobotState>) {
        let robots: Vec<RobotState> = self
            .robots
            .iter()
            .map(|r| RobotState {
                q: [r.x, r.y],
                v: [r.vx, r.vy],
                u: [r.ux, r.uy],
                status: r.status,
                robot: r.robot,
            })
            .collect();
        let header = PlantStateHeader {
            tick: self.tick,
            t: self.t,
            stamp_ns,
            robots: robots.len() as u32,
            finished: self.finished as u32,
        };
        (header, robots)
    }
}

/// `/robot/<id>/pose`: the camera's measurement of one robot, every frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "ringleader.Pose")]
pub struct PoseJson {
    /// Camera frame.
    pub frame: u64,
    /// Simulated s of the capture.
    pub t_capture: f64,
    /// CLOCK_MONOTONIC ns at publication.
    pub stamp_ns: u64,
    /// Robot id.
    pub robot: u32,
    /// False: the frame missed the robot.
    pub valid: bool,
    /// cm, measured.
    pub x: f64,
    /// cm, measured.
    pub y: f64,
    /// cm/s.
    pub vx: f64,
    /// cm/s.
    pub vy: f64,
}

impl From<&Pose> for PoseJson {
    fn from(p: &Pose) -> Self {
        PoseJson {
            frame: p.frame,
            t_capture: p.t_capture,
            stamp_ns: p.stamp_ns,
            robot: p.robot,
            valid: p.valid != 0,
            x: p.q[0],
            y: p.q[1],
            vx: p.v[0],
            vy: p.v[1],
        }
    }
}

impl PoseJson {
    /// The wire type again, stamped `stamp_ns`.
    pub fn to_wire(&self, stamp_ns: u64) -> Pose {
        Pose {
            frame: self.frame,
            t_capture: self.t_capture,
            stamp_ns,
            q: [self.x, self.y],
            v: [self.vx, self.vy],
            robot: self.robot,
            valid: self.valid as u32,
        }
    }
}

/// `/robot/<id>/neighbours`: a follower's range-sensor view, every frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "ringleader.Neighbours")]
pub struct NeighboursJson {
    /// Camera frame.
    pub frame: u64,
    /// CLOCK_MONOTONIC ns at publication.
    pub stamp_ns: u64,
    /// Robot id.
    pub robot: u32,
    /// False: no view this frame.
    pub valid: bool,
    /// Followers within R_d.
    pub count: u32,
    /// Followers within R_d that did not fit.
    pub overflow: u32,
    /// q_self − q_other, cm, in robot-id order; the first `count` (at most MAX_NEIGHBOURS).
    pub rel: Vec<Vector2>,
}

impl From<&Neighbours> for NeighboursJson {
    fn from(n: &Neighbours) -> Self {
        let count = (n.count as usize).min(MAX_NEIGHBOURS);
        NeighboursJson {
            frame: n.frame,
            stamp_ns: n.stamp_ns,
            robot: n.robot,
            valid: n.valid != 0,
            count: n.count,
            overflow: n.overflow,
            rel: n.rel[..count].iter().map(|r| Vector2::from(*r)).collect(),
        }
    }
}

/// `/leader/state`: the leader's broadcast.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "ringleader.LeaderState")]
pub struct LeaderStateJson {
    /// Camera frame.
    pub frame: u64,
    /// Simulated s of the capture.
    pub t_capture: f64,
    /// CLOCK_MONOTONIC ns at publication.
    pub stamp_ns: u64,
    /// Increases with every broadcast.
    pub heartbeat: u64,
    /// False: the leader had no pose.
    pub valid: bool,
    /// cm.
    pub x: f64,
    /// cm.
    pub y: f64,
    /// cm/s.
    pub vx: f64,
    /// cm/s.
    pub vy: f64,
}

impl From<&LeaderState> for LeaderStateJson {
    fn from(l: &LeaderState) -> Self {
        LeaderStateJson {
            frame: l.frame,
            t_capture: l.t_capture,
            stamp_ns: l.stamp_ns,
            heartbeat: l.heartbeat,
            valid: l.valid != 0,
            x: l.q[0],
            y: l.q[1],
            vx: l.v[0],
            vy: l.v[1],
        }
    }
}

impl LeaderStateJson {
    /// The wire type again, stamped `stamp_ns`.
    pub fn to_wire(&self, stamp_ns: u64) -> LeaderState {
        LeaderState {
            frame: self.frame,
            t_capture: self.t_capture,
            stamp_ns,
            heartbeat: self.heartbeat,
            q: [self.x, self.y],
            v: [self.vx, self.vy],
            valid: self.valid as u32,
            _pad: 0,
        }
    }
}

/// `/robot/<id>/cmd`: a robot's answer to a frame, with the terms of its input beside their sum.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "ringleader.Command")]
pub struct CommandJson {
    /// The camera frame answered.
    pub frame: u64,
    /// Sequence number.
    pub seq: u64,
    /// CLOCK_MONOTONIC ns at publication.
    pub stamp_ns: u64,
    /// `stamp_ns` of the pose answered.
    pub pose_stamp_ns: u64,
    /// Robot id.
    pub robot: u32,
    /// False: no usable input, the previous command held.
    pub valid: bool,
    /// cm/s², before the plant's limits.
    pub u: Vector2,
    /// cm/s², to the curve (leader) or the region (follower).
    pub tracking: Vector2,
    /// cm/s².
    pub damping: Vector2,
    /// cm/s², followers only.
    pub avoidance: Vector2,
    /// cm/s².
    pub circulation: Vector2,
    /// cm/s², followers only.
    pub centripetal: Vector2,
}

impl From<&Command> for CommandJson {
    fn from(c: &Command) -> Self {
        CommandJson {
            frame: c.frame,
            seq: c.seq,
            stamp_ns: c.stamp_ns,
            pose_stamp_ns: c.pose_stamp_ns,
            robot: c.robot,
            valid: c.valid != 0,
            u: c.u.into(),
            tracking: c.tracking.into(),
            damping: c.damping.into(),
            avoidance: c.avoidance.into(),
            circulation: c.circulation.into(),
            centripetal: c.centripetal.into(),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum Liveness {
    Running,
    Stopped,
    Down,
}

// The fleet's fields are in alphabetical order: these messages were first written from JSON
// maps, which sort their keys, and the same order keeps their bytes as they were.

/// One process of the fleet.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "ringleader.Process")]
pub struct ProcessJson {
    pub liveness: Liveness,
    /// leader, follower-<i>, tracker.
    pub name: String,
    /// 0: unknown.
    pub pid: u32,
}

/// `/station/fleet`: the fleet's processes, at every change.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "ringleader.Fleet")]
pub struct FleetJson {
    /// Increases with every change.
    pub epoch: u64,
    /// The robots by id, then the tracker.
    pub processes: Vec<ProcessJson>,
    /// Plant tick of the change.
    pub tick: u64,
}

impl FleetJson {
    pub fn of(h: &FleetHeader, entries: &[ProcessEntry]) -> Self {
        let robots = entries.len().saturating_sub(1);
        let processes = entries
            .iter()
            .enumerate()
            .map(|(i, e)| ProcessJson {
                liveness: match e.liveness.min(u8::MAX as u32) as u8 {
                    liveness::RUNNING => Liveness::Running,
                    liveness::STOPPED => Liveness::Stopped,
                    _ => Liveness::Down,
                },
                name: if i == robots {
                    common::id::ProcessId::Tracker.to_string()
                } else {
                    common::ipc::robot_name(i)
                },
                pid: e.pid,
            })
            .collect();
        FleetJson {
            epoch: h.epoch,
            processes,
            tick: h.tick,
        }
    }
}

// The station's reports are typed in `common::report`, which derives their schemas too; the
// recording test also checks that their messages decode as those types and lose nothing doing so.

/// `/faults`: one fault as in `summary.json` → `faults[]`.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(transparent)]
#[schemars(title = "ringleader.Fault")]
pub struct FaultJson(pub FaultSummary);

/// `/latency`: `summary.json` → `latency`, per hop.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(transparent)]
#[schemars(title = "ringleader.Latency")]
pub struct LatencyJson(pub BTreeMap<String, Percentiles>);

/// `/summary`: the whole `summary.json`.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
#[serde(transparent)]
#[schemars(title = "ringleader.Summary")]
pub struct SummaryJson(pub Summary);
