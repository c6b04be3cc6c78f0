//! `/scene`, `/scene/curve` and `/tf`: the subsets of Foxglove's well-known `foxglove.SceneUpdate`
//! and `foxglove.FrameTransforms` that ringleader fills in (same schema names, field names and
//! types), so that the robots show up in Foxglove's 3D panel without any set-up. In metres, in
//! frame `world`.
//!
//! Every struct's fields are in alphabetical order: these messages were first written from JSON
//! maps, which sort their keys, and the same order keeps their bytes as they were.

use common::control::CurveSpec;
use common::ipc;
use common::messages::{status, RobotState};
use common::scenario::Scenario;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "time")]
pub struct Time {
    #[schemars(range(max = 999_999_999))]
    pub nsec: u32,
    pub sec: u64,
}

impl Time {
    /// Simulated seconds as Foxglove's time, at the MCAP log time's resolution.
    pub fn at(t: f64) -> Self {
        let ns = crate::file::log_time_ns(t);
        Time {
            nsec: (ns % 1_000_000_000) as u32,
            sec: ns / 1_000_000_000,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "duration")]
pub struct Duration {
    #[schemars(range(max = 999_999_999))]
    pub nsec: u32,
    pub sec: i64,
}

/// Zero: an entity lasts until the next update replaces it.
const FOREVER: Duration = Duration { nsec: 0, sec: 0 };

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.Vector3")]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.Point3")]
pub struct Point3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.Quaternion")]
pub struct Quaternion {
    pub w: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

const IDENTITY: Quaternion = Quaternion {
    w: 1.0,
    x: 0.0,
    y: 0.0,
    z: 0.0,
};

/// Each component 0 to 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.Color")]
pub struct Color {
    pub a: f64,
    pub b: f64,
    pub g: f64,
    pub r: f64,
}

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { a, b, g, r }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.Pose")]
pub struct Pose {
    pub orientation: Quaternion,
    pub position: Vector3,
}

fn pose_at(x: f64, y: f64, z: f64) -> Pose {
    Pose {
        orientation: IDENTITY,
        position: Vector3 { x, y, z },
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.SpherePrimitive")]
pub struct SpherePrimitive {
    pub color: Color,
    pub pose: Pose,
    /// Diameters along each axis.
    pub size: Vector3,
}

/// `LinePrimitive.type`.
const LINE_LOOP: u8 = 1;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.LinePrimitive")]
pub struct LinePrimitive {
    pub color: Color,
    /// Per-point colours (none: `color` for every point).
    pub colors: Vec<Color>,
    /// Indices into `points` (none: every point in order).
    pub indices: Vec<u32>,
    pub points: Vec<Point3>,
    pub pose: Pose,
    /// True: `thickness` is in pixels.
    pub scale_invariant: bool,
    pub thickness: f64,
    /// 0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST.
    #[serde(rename = "type")]
    pub line_type: u8,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.TextPrimitive")]
pub struct TextPrimitive {
    pub billboard: bool,
    pub color: Color,
    pub font_size: f64,
    pub pose: Pose,
    pub scale_invariant: bool,
    pub text: String,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.SceneEntity")]
pub struct SceneEntity {
    pub frame_id: String,
    pub frame_locked: bool,
    pub id: String,
    pub lifetime: Duration,
    pub lines: Vec<LinePrimitive>,
    pub spheres: Vec<SpherePrimitive>,
    pub texts: Vec<TextPrimitive>,
    pub timestamp: Time,
}

impl SceneEntity {
    fn in_world(id: String, timestamp: Time) -> Self {
        SceneEntity {
            frame_id: WORLD.into(),
            frame_locked: false,
            id,
            lifetime: FOREVER,
            lines: vec![],
            spheres: vec![],
            texts: vec![],
            timestamp,
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.SceneEntityDeletion")]
pub struct SceneEntityDeletion {
    pub id: String,
    pub timestamp: Time,
    /// 0 MATCHING_ID, 1 ALL.
    #[serde(rename = "type")]
    pub deletion_type: u8,
}

/// `/scene` and `/scene/curve`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.SceneUpdate")]
pub struct SceneUpdate {
    /// Never any: every update replaces the entities by id.
    pub deletions: Vec<SceneEntityDeletion>,
    pub entities: Vec<SceneEntity>,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.FrameTransform")]
pub struct FrameTransform {
    pub child_frame_id: String,
    pub parent_frame_id: String,
    pub rotation: Quaternion,
    pub timestamp: Time,
    pub translation: Vector3,
}

/// `/tf`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
#[schemars(title = "foxglove.FrameTransforms")]
pub struct FrameTransforms {
    pub transforms: Vec<FrameTransform>,
}

const WORLD: &str = "world";
const CM: f64 = 0.01;
const LEADER_COLOUR: Color = rgba(0.9, 0.2, 0.15, 1.0);
const FOLLOWER_COLOUR: Color = rgba(0.15, 0.45, 0.95, 1.0);
const BRAKING_COLOUR: Color = rgba(1.0, 0.6, 0.0, 1.0);
const DOWN_COLOUR: Color = rgba(0.5, 0.5, 0.5, 1.0);
const RING_COLOUR: Color = rgba(0.2, 0.8, 0.3, 0.8);
const CURVE_COLOUR: Color = rgba(0.6, 0.6, 0.6, 1.0);
const LABEL_COLOUR: Color = rgba(1.0, 1.0, 1.0, 1.0);

/// `n` points of the ellipse about (cx, cy) with semi-axes (rx, ry), all in cm.
fn ellipse_points(cx: f64, cy: f64, rx: f64, ry: f64, n: usize) -> Vec<Point3> {
    (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            Point3 {
                x: (cx + rx * a.cos()) * CM,
                y: (cy + ry * a.sin()) * CM,
                z: 0.0,
            }
        })
        .collect()
}

fn line_loop(points: Vec<Point3>, color: Color, thickness_px: f64) -> LinePrimitive {
    LinePrimitive {
        color,
        colors: vec![],
        indices: vec![],
        points,
        pose: pose_at(0.0, 0.0, 0.0),
        scale_invariant: true,
        thickness: thickness_px,
        line_type: LINE_LOOP,
    }
}

fn robot_colour(id: usize, status_bits: u32) -> Color {
    if status_bits & status::PROCESS_DOWN != 0 {
        DOWN_COLOUR
    } else if status_bits & status::BRAKING != 0 {
        BRAKING_COLOUR
    } else if id == 0 {
        LEADER_COLOUR
    } else {
        FOLLOWER_COLOUR
    }
}

fn robot_entity(s: &Scenario, timestamp: Time, r: &RobotState) -> SceneEntity {
    let id = r.robot as usize;
    let (x, y) = (r.q[0] * CM, r.q[1] * CM);
    let d = s.barrier.safe_distance * CM;
    SceneEntity {
        spheres: vec![SpherePrimitive {
            color: robot_colour(id, r.status),
            pose: pose_at(x, y, 0.0),
            size: Vector3 { x: d, y: d, z: d },
        }],
        texts: vec![TextPrimitive {
            billboard: true,
            color: LABEL_COLOUR,
            font_size: 12.0,
            pose: pose_at(x, y, d),
            scale_invariant: true,
            text: ipc::robot_name(id),
        }],
        ..SceneEntity::in_world(ipc::robot_name(id), timestamp)
    }
}

/// `/scene` at one plant state: a sphere and a label per robot (coloured by role, orange while
/// braking, grey while its process is down) and the ring [r₂, r₁] around the leader.
pub fn scene(s: &Scenario, t: f64, robots: &[RobotState]) -> SceneUpdate {
    let timestamp = Time::at(t);
    let mut entities: Vec<SceneEntity> = robots
        .iter()
        .map(|r| robot_entity(s, timestamp, r))
        .collect();
    if let Some(l) = robots.first() {
        let (cx, cy) = (l.q[0], l.q[1]);
        let (r1, r2) = (s.ring.r_outer, s.ring.r_inner);
        entities.push(SceneEntity {
            lines: vec![
                line_loop(ellipse_points(cx, cy, r1, r1, 48), RING_COLOUR, 1.5),
                line_loop(ellipse_points(cx, cy, r2, r2, 48), RING_COLOUR, 1.5),
            ],
            ..SceneEntity::in_world("ring".into(), timestamp)
        });
    }
    SceneUpdate {
        deletions: vec![],
        entities,
    }
}

/// `/scene/curve`: the leader's curve (which only the leader knows).
pub fn curve(s: &Scenario, t: f64) -> SceneUpdate {
    let (c, rx, ry) = match s.curve {
        CurveSpec::Circle { center, radius } => (center, radius, radius),
        CurveSpec::Ellipse { center, semi_axes } => (center, semi_axes[0], semi_axes[1]),
    };
    let points = ellipse_points(c[0], c[1], rx, ry, 128);
    SceneUpdate {
        deletions: vec![],
        entities: vec![SceneEntity {
            lines: vec![line_loop(points, CURVE_COLOUR, 2.0)],
            ..SceneEntity::in_world("curve".into(), Time::at(t))
        }],
    }
}

/// `/tf`: a frame per robot (`leader`, `follower-<i>`) in `world`.
pub fn transforms(t: f64, robots: &[RobotState]) -> FrameTransforms {
    let timestamp = Time::at(t);
    FrameTransforms {
        transforms: robots
            .iter()
            .map(|r| FrameTransform {
                child_frame_id: ipc::robot_name(r.robot as usize),
                parent_frame_id: WORLD.into(),
                rotation: IDENTITY,
                timestamp,
                translation: Vector3 {
                    x: r.q[0] * CM,
                    y: r.q[1] * CM,
                    z: 0.0,
                },
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::Value;
    use std::path::Path;

    #[test]
    fn scene_is_in_metres_with_one_entity_per_robot_and_the_ring() {
        let s = Scenario::parse(
            "[followers]\ncount = 2\n",
            Path::new("x"),
            &Default::default(),
        )
        .expect("valid");
        let robots: Vec<RobotState> = (0..3)
            .map(|i| RobotState {
                q: [100.0 * i as f64, -50.0],
                robot: i,
                ..Default::default()
            })
            .collect();
        let v = serde_json::to_value(scene(&s, 2.5, &robots)).expect("JSON");
        let e = v["entities"].as_array().expect("entities");
        assert_eq!(e.len(), 4);
        assert_eq!(e[2]["id"], "follower-2");
        assert_eq!(e[2]["spheres"][0]["pose"]["position"]["x"], 2.0);
        assert_eq!(e[2]["spheres"][0]["pose"]["position"]["y"], -0.5);
        assert_eq!(e[0]["timestamp"]["sec"], 2);
        assert_eq!(e[0]["timestamp"]["nsec"], 500_000_000);
        assert_eq!(e[3]["id"], "ring");
        // The outer ring's first point is r₁ to the right of the leader.
        let p = &e[3]["lines"][0]["points"][0];
        assert!((p["x"].as_f64().expect("x") - s.ring.r_outer * 0.01).abs() < 1e-12);
        let tf: Value = serde_json::to_value(transforms(2.5, &robots)).expect("JSON");
        assert_eq!(tf["transforms"][1]["child_frame_id"], "follower-1");
        assert_eq!(tf["transforms"][1]["translation"]["x"], 1.0);
    }
}
