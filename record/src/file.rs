//! `RUN_DIR/recording.mcap`: what the recorder received, as JSON messages with JSON schemas,
//! plus Foxglove's well-known `foxglove.SceneUpdate` and `foxglove.FrameTransforms` so that the
//! robots show up in Foxglove's 3D panel without any set-up (docs/recording.md).
//!
//! Every message's `log_time` is **simulated** time in nanoseconds (t × 1e9), so that Foxglove's
//! timeline is the simulation's; its `publish_time` is the CLOCK_MONOTONIC stamp the publisher
//! put in the message (`stamp_ns`; 0 where there is none). Raw topics keep the wire types' units
//! (cm, cm/s, cm/s², simulated s); the Foxglove topics are in metres.
//!
//! The encoding runs on its own thread, fed through a bounded channel by the recorder thread that
//! drains iceoryx2, so compressing a chunk never stalls the draining.

use crate::RecordError;
use common::control::CurveSpec;
use common::ipc;
use common::messages::*;
use common::process::RunError;
use common::scenario::Scenario;
use serde::Serialize;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc;

pub const FILE: &str = "recording.mcap";

/// Scene and transforms are written at this simulated rate (or every tick, for slower plants).
pub const SCENE_HZ: u64 = 50;

/// A sample as the recorder received it.
#[derive(Debug, Clone)]
pub enum Received {
    State {
        header: PlantStateHeader,
        robots: Vec<RobotState>,
    },
    Pose(Pose),
    Neighbours(Box<Neighbours>),
    Leader(LeaderState),
    Command(Command),
    Fleet {
        header: FleetHeader,
        entries: Vec<ProcessEntry>,
    },
}

/// What the writer thread is asked to do.
pub enum Job {
    Samples(Vec<Received>),
    /// Messages made by the station (faults, latency) on `topic`, each at its simulated time.
    Events {
        topic: Topic,
        messages: Vec<(f64, Value)>,
    },
    /// Answers how many messages are in the file so far.
    Count(mpsc::SyncSender<u64>),
    /// Writes the summary message and the attachments, then closes the file.
    Finish {
        summary: Option<(f64, Value)>,
        attachments: Vec<(String, String, Vec<u8>)>,
    },
}

/// The channels of a recording. Raw topics mirror the iceoryx2 service names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Topic {
    PlantState,
    Pose(usize),
    Neighbours(usize),
    LeaderState,
    Command(usize),
    Fleet,
    Faults,
    Latency,
    Summary,
    Scene,
    SceneCurve,
    Transforms,
}

impl Topic {
    pub fn name(self) -> String {
        match self {
            Topic::PlantState => "/plant/state".into(),
            Topic::Pose(i) => format!("/{}", ipc::names::pose(i)),
            Topic::Neighbours(i) => format!("/{}", ipc::names::neighbours(i)),
            Topic::LeaderState => "/leader/state".into(),
            Topic::Command(i) => format!("/{}", ipc::names::cmd(i)),
            Topic::Fleet => "/station/fleet".into(),
            Topic::Faults => "/faults".into(),
            Topic::Latency => "/latency".into(),
            Topic::Summary => "/summary".into(),
            Topic::Scene => "/scene".into(),
            Topic::SceneCurve => "/scene/curve".into(),
            Topic::Transforms => "/tf".into(),
        }
    }

    /// The schema's name: ringleader's own under `ringleader.`, Foxglove's under `foxglove.`.
    pub fn schema_name(self) -> &'static str {
        match self {
            Topic::PlantState => "ringleader.PlantState",
            Topic::Pose(_) => "ringleader.Pose",
            Topic::Neighbours(_) => "ringleader.Neighbours",
            Topic::LeaderState => "ringleader.LeaderState",
            Topic::Command(_) => "ringleader.Command",
            Topic::Fleet => "ringleader.Fleet",
            Topic::Faults => "ringleader.Fault",
            Topic::Latency => "ringleader.Latency",
            Topic::Summary => "ringleader.Summary",
            Topic::Scene | Topic::SceneCurve => "foxglove.SceneUpdate",
            Topic::Transforms => "foxglove.FrameTransforms",
        }
    }

    /// Every topic of a fleet of `robots` robots (robot 0 is the leader).
    pub fn all(robots: usize) -> Vec<Topic> {
        let mut v = vec![Topic::PlantState, Topic::LeaderState, Topic::Fleet];
        v.extend((0..robots).map(Topic::Pose));
        v.extend((1..robots).map(Topic::Neighbours));
        v.extend((0..robots).map(Topic::Command));
        v.extend([
            Topic::Faults,
            Topic::Latency,
            Topic::Summary,
            Topic::Scene,
            Topic::SceneCurve,
            Topic::Transforms,
        ]);
        v
    }
}

// ---------------------------------------------------------------------------------------------
// JSON schemas (draft 2020-12 subset Foxglove reads: type, properties, items).

fn number(description: &str) -> Value {
    json!({"type": "number", "description": description})
}
fn integer(description: &str) -> Value {
    json!({"type": "integer", "description": description})
}
fn boolean(description: &str) -> Value {
    json!({"type": "boolean", "description": description})
}
fn string(description: &str) -> Value {
    json!({"type": "string", "description": description})
}
fn array(items: Value, description: &str) -> Value {
    json!({"type": "array", "items": items, "description": description})
}
fn object(title: &str, fields: &[(&str, Value)]) -> Value {
    let properties: serde_json::Map<String, Value> = fields
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    let required: Vec<&str> = fields.iter().map(|(k, _)| *k).collect();
    json!({"title": title, "type": "object", "properties": properties, "required": required})
}
fn vec2(title: &str, unit: &str) -> Value {
    object(title, &[("x", number(unit)), ("y", number(unit))])
}
fn free_object(title: &str, description: &str) -> Value {
    json!({"title": title, "type": "object", "description": description})
}

fn time_schema() -> Value {
    json!({"type": "object", "title": "time", "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}})
}
fn duration_schema() -> Value {
    json!({"type": "object", "title": "duration", "properties": {
        "sec": {"type": "integer"},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}})
}
fn vector3(title: &str) -> Value {
    object(
        title,
        &[("x", number("")), ("y", number("")), ("z", number(""))],
    )
}
fn quaternion() -> Value {
    object(
        "foxglove.Quaternion",
        &[
            ("x", number("")),
            ("y", number("")),
            ("z", number("")),
            ("w", number("")),
        ],
    )
}
fn color() -> Value {
    object(
        "foxglove.Color",
        &[
            ("r", number("0 to 1")),
            ("g", number("0 to 1")),
            ("b", number("0 to 1")),
            ("a", number("0 to 1")),
        ],
    )
}
fn fox_pose() -> Value {
    object(
        "foxglove.Pose",
        &[
            ("position", vector3("foxglove.Vector3")),
            ("orientation", quaternion()),
        ],
    )
}

/// The JSON schema of a topic's messages. Foxglove's are the subset of the well-known schemas
/// (same names, same field names and types) that ringleader fills in.
pub fn schema(topic: Topic) -> Value {
    let state_fields = [
        ("robot", integer("robot id, 0 = leader")),
        ("x", number("cm")),
        ("y", number("cm")),
        ("vx", number("cm/s")),
        ("vy", number("cm/s")),
        (
            "ux",
            number("cm/s², input applied over the tick that starts here"),
        ),
        ("uy", number("cm/s²")),
        (
            "status",
            integer("bits: 1 waiting, 2 braking, 4 u saturated, 8 v saturated, 16 process down"),
        ),
    ];
    match topic {
        Topic::PlantState => object(
            "ringleader.PlantState",
            &[
                ("tick", integer("plant tick")),
                ("t", number("simulated s")),
                ("stamp_ns", integer("CLOCK_MONOTONIC ns at publication")),
                ("finished", boolean("the last state of the run")),
                (
                    "robots",
                    array(
                        object("ringleader.RobotState", &state_fields),
                        "index = robot id",
                    ),
                ),
            ],
        ),
        Topic::Pose(_) => object(
            "ringleader.Pose",
            &[
                ("frame", integer("camera frame")),
                ("t_capture", number("simulated s")),
                ("stamp_ns", integer("CLOCK_MONOTONIC ns")),
                ("robot", integer("robot id")),
                ("valid", boolean("false: the frame missed the robot")),
                ("x", number("cm, measured")),
                ("y", number("cm, measured")),
                ("vx", number("cm/s")),
                ("vy", number("cm/s")),
            ],
        ),
        Topic::Neighbours(_) => object(
            "ringleader.Neighbours",
            &[
                ("frame", integer("camera frame")),
                ("stamp_ns", integer("CLOCK_MONOTONIC ns")),
                ("robot", integer("robot id")),
                ("valid", boolean("false: no view this frame")),
                ("count", integer("followers within R_d")),
                ("overflow", integer("followers within R_d that did not fit")),
                (
                    "rel",
                    array(
                        vec2("ringleader.Vector2", "cm"),
                        "q_self − q_other, cm, robot-id order",
                    ),
                ),
            ],
        ),
        Topic::LeaderState => object(
            "ringleader.LeaderState",
            &[
                ("frame", integer("camera frame")),
                ("t_capture", number("simulated s")),
                ("stamp_ns", integer("CLOCK_MONOTONIC ns")),
                ("heartbeat", integer("increases with every broadcast")),
                ("valid", boolean("false: the leader had no pose")),
                ("x", number("cm")),
                ("y", number("cm")),
                ("vx", number("cm/s")),
                ("vy", number("cm/s")),
            ],
        ),
        Topic::Command(_) => {
            let v = |d: &str| vec2("ringleader.Vector2", d);
            object(
                "ringleader.Command",
                &[
                    ("frame", integer("answered camera frame")),
                    ("seq", integer("sequence number")),
                    ("stamp_ns", integer("CLOCK_MONOTONIC ns")),
                    ("pose_stamp_ns", integer("stamp of the answered pose")),
                    ("robot", integer("robot id")),
                    (
                        "valid",
                        boolean("false: no usable input, previous command held"),
                    ),
                    ("u", v("cm/s², before the plant's limits")),
                    ("tracking", v("cm/s², curve (leader) or region (follower)")),
                    ("damping", v("cm/s²")),
                    ("avoidance", v("cm/s², followers only")),
                    ("circulation", v("cm/s²")),
                    ("centripetal", v("cm/s², followers only")),
                ],
            )
        }
        Topic::Fleet => object(
            "ringleader.Fleet",
            &[
                ("epoch", integer("increases with every change")),
                ("tick", integer("plant tick of the change")),
                (
                    "processes",
                    array(
                        object(
                            "ringleader.Process",
                            &[
                                ("name", string("leader, follower-<i>, tracker")),
                                ("pid", integer("0 unknown")),
                                ("liveness", string("running, stopped, down")),
                            ],
                        ),
                        "robots by id, then the tracker",
                    ),
                ),
            ],
        ),
        Topic::Faults => free_object(
            "ringleader.Fault",
            "one fault as in summary.json faults[]: target, action, origin, injected_at …",
        ),
        Topic::Latency => free_object(
            "ringleader.Latency",
            "per hop {count, p50_us, p90_us, p99_us, p999_us, max_us}, as in summary.json",
        ),
        Topic::Summary => free_object("ringleader.Summary", "summary.json"),
        Topic::Scene | Topic::SceneCurve => {
            let sphere = object(
                "foxglove.SpherePrimitive",
                &[
                    ("pose", fox_pose()),
                    ("size", vector3("foxglove.Vector3")),
                    ("color", color()),
                ],
            );
            let line = object(
                "foxglove.LinePrimitive",
                &[
                    ("type", integer("0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST")),
                    ("pose", fox_pose()),
                    ("thickness", number("")),
                    ("scale_invariant", boolean("")),
                    ("points", array(vector3("foxglove.Point3"), "")),
                    ("color", color()),
                    ("colors", array(color(), "")),
                    ("indices", array(json!({"type": "integer"}), "")),
                ],
            );
            let text = object(
                "foxglove.TextPrimitive",
                &[
                    ("pose", fox_pose()),
                    ("billboard", boolean("")),
                    ("font_size", number("")),
                    ("scale_invariant", boolean("")),
                    ("color", color()),
                    ("text", string("")),
                ],
            );
            let entity = object(
                "foxglove.SceneEntity",
                &[
                    ("timestamp", time_schema()),
                    ("frame_id", string("")),
                    ("id", string("")),
                    ("lifetime", duration_schema()),
                    ("frame_locked", boolean("")),
                    ("spheres", array(sphere, "")),
                    ("lines", array(line, "")),
                    ("texts", array(text, "")),
                ],
            );
            let deletion = object(
                "foxglove.SceneEntityDeletion",
                &[
                    ("timestamp", time_schema()),
                    ("type", integer("0 MATCHING_ID, 1 ALL")),
                    ("id", string("")),
                ],
            );
            object(
                "foxglove.SceneUpdate",
                &[
                    ("deletions", array(deletion, "")),
                    ("entities", array(entity, "")),
                ],
            )
        }
        Topic::Transforms => object(
            "foxglove.FrameTransforms",
            &[(
                "transforms",
                array(
                    object(
                        "foxglove.FrameTransform",
                        &[
                            ("timestamp", time_schema()),
                            ("parent_frame_id", string("")),
                            ("child_frame_id", string("")),
                            ("translation", vector3("foxglove.Vector3")),
                            ("rotation", quaternion()),
                        ],
                    ),
                    "",
                ),
            )],
        ),
    }
}

// ---------------------------------------------------------------------------------------------
// Messages.

/// Simulated seconds → MCAP log time in ns (negative or non-finite times → 0).
pub fn log_time_ns(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

#[derive(Serialize)]
struct XY {
    x: f64,
    y: f64,
}
fn xy(a: [f64; 2]) -> XY {
    XY { x: a[0], y: a[1] }
}

#[derive(Serialize)]
struct RobotStateJson {
    robot: u32,
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
    ux: f64,
    uy: f64,
    status: u32,
}

#[derive(Serialize)]
struct PlantStateJson {
    tick: u64,
    t: f64,
    stamp_ns: u64,
    finished: bool,
    robots: Vec<RobotStateJson>,
}

pub fn plant_state_json(h: &PlantStateHeader, robots: &[RobotState]) -> Vec<u8> {
    let m = PlantStateJson {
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
    };
    to_json(&m)
}

#[derive(Serialize)]
struct PoseJson {
    frame: u64,
    t_capture: f64,
    stamp_ns: u64,
    robot: u32,
    valid: bool,
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
}

pub fn pose_json(p: &Pose) -> Vec<u8> {
    to_json(&PoseJson {
        frame: p.frame,
        t_capture: p.t_capture,
        stamp_ns: p.stamp_ns,
        robot: p.robot,
        valid: p.valid != 0,
        x: p.q[0],
        y: p.q[1],
        vx: p.v[0],
        vy: p.v[1],
    })
}

#[derive(Serialize)]
struct NeighboursJson {
    frame: u64,
    stamp_ns: u64,
    robot: u32,
    valid: bool,
    count: u32,
    overflow: u32,
    rel: Vec<XY>,
}

pub fn neighbours_json(n: &Neighbours) -> Vec<u8> {
    let count = (n.count as usize).min(MAX_NEIGHBOURS);
    to_json(&NeighboursJson {
        frame: n.frame,
        stamp_ns: n.stamp_ns,
        robot: n.robot,
        valid: n.valid != 0,
        count: n.count,
        overflow: n.overflow,
        rel: n.rel[..count].iter().map(|r| xy(*r)).collect(),
    })
}

#[derive(Serialize)]
struct LeaderJson {
    frame: u64,
    t_capture: f64,
    stamp_ns: u64,
    heartbeat: u64,
    valid: bool,
    x: f64,
    y: f64,
    vx: f64,
    vy: f64,
}

pub fn leader_json(l: &LeaderState) -> Vec<u8> {
    to_json(&LeaderJson {
        frame: l.frame,
        t_capture: l.t_capture,
        stamp_ns: l.stamp_ns,
        heartbeat: l.heartbeat,
        valid: l.valid != 0,
        x: l.q[0],
        y: l.q[1],
        vx: l.v[0],
        vy: l.v[1],
    })
}

#[derive(Serialize)]
struct CommandJson {
    frame: u64,
    seq: u64,
    stamp_ns: u64,
    pose_stamp_ns: u64,
    robot: u32,
    valid: bool,
    u: XY,
    tracking: XY,
    damping: XY,
    avoidance: XY,
    circulation: XY,
    centripetal: XY,
}

pub fn command_json(c: &Command) -> Vec<u8> {
    to_json(&CommandJson {
        frame: c.frame,
        seq: c.seq,
        stamp_ns: c.stamp_ns,
        pose_stamp_ns: c.pose_stamp_ns,
        robot: c.robot,
        valid: c.valid != 0,
        u: xy(c.u),
        tracking: xy(c.tracking),
        damping: xy(c.damping),
        avoidance: xy(c.avoidance),
        circulation: xy(c.circulation),
        centripetal: xy(c.centripetal),
    })
}

pub fn fleet_json(h: &FleetHeader, entries: &[ProcessEntry]) -> Vec<u8> {
    let robots = entries.len().saturating_sub(1);
    let processes: Vec<Value> = entries
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let name = if i == robots {
                common::id::ProcessId::Tracker.to_string()
            } else {
                ipc::robot_name(i)
            };
            let liveness = match e.liveness.min(u8::MAX as u32) as u8 {
                liveness::RUNNING => "running",
                liveness::STOPPED => "stopped",
                _ => "down",
            };
            json!({"name": name, "pid": e.pid, "liveness": liveness})
        })
        .collect();
    to_json(&json!({"epoch": h.epoch, "tick": h.tick, "processes": processes}))
}

fn to_json<T: Serialize>(v: &T) -> Vec<u8> {
    // Serialising plain structs of numbers cannot fail; non-finite floats become null.
    serde_json::to_vec(v).unwrap_or_else(|_| b"{}".to_vec())
}

fn stamp(t: f64) -> Value {
    let ns = log_time_ns(t);
    json!({"sec": ns / 1_000_000_000, "nsec": ns % 1_000_000_000})
}

const IDENTITY: [f64; 4] = [0.0, 0.0, 0.0, 1.0];

fn pose_at(x: f64, y: f64, z: f64) -> Value {
    json!({"position": {"x": x, "y": y, "z": z},
           "orientation": {"x": IDENTITY[0], "y": IDENTITY[1], "z": IDENTITY[2], "w": IDENTITY[3]}})
}

fn rgba(c: [f64; 4]) -> Value {
    json!({"r": c[0], "g": c[1], "b": c[2], "a": c[3]})
}

const CM: f64 = 0.01;
const LEADER_COLOUR: [f64; 4] = [0.9, 0.2, 0.15, 1.0];
const FOLLOWER_COLOUR: [f64; 4] = [0.15, 0.45, 0.95, 1.0];
const BRAKING_COLOUR: [f64; 4] = [1.0, 0.6, 0.0, 1.0];
const DOWN_COLOUR: [f64; 4] = [0.5, 0.5, 0.5, 1.0];
const RING_COLOUR: [f64; 4] = [0.2, 0.8, 0.3, 0.8];
const CURVE_COLOUR: [f64; 4] = [0.6, 0.6, 0.6, 1.0];

fn circle_points(cx: f64, cy: f64, rx: f64, ry: f64, n: usize) -> Vec<Value> {
    (0..n)
        .map(|k| {
            let a = std::f64::consts::TAU * k as f64 / n as f64;
            json!({"x": (cx + rx * a.cos()) * CM, "y": (cy + ry * a.sin()) * CM, "z": 0.0})
        })
        .collect()
}

fn line_loop(points: Vec<Value>, colour: [f64; 4], thickness_px: f64) -> Value {
    json!({"type": 1, "pose": pose_at(0.0, 0.0, 0.0), "thickness": thickness_px,
           "scale_invariant": true, "points": points, "color": rgba(colour),
           "colors": [], "indices": []})
}

fn robot_colour(id: usize, status_bits: u32) -> [f64; 4] {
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

/// `/scene` at one plant state: a sphere and a label per robot (coloured by role, orange while
/// braking, grey while its process is down) and the ring [r₂, r₁] around the leader, in metres
/// in frame `world`.
pub fn scene_json(s: &Scenario, t: f64, robots: &[RobotState]) -> Vec<u8> {
    let ts = stamp(t);
    let mut entities = vec![];
    for r in robots {
        let id = r.robot as usize;
        let (x, y) = (r.q[0] * CM, r.q[1] * CM);
        let d = s.barrier.safe_distance * CM;
        entities.push(json!({
            "timestamp": ts, "frame_id": "world", "id": ipc::robot_name(id),
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false,
            "spheres": [{"pose": pose_at(x, y, 0.0), "size": {"x": d, "y": d, "z": d},
                         "color": rgba(robot_colour(id, r.status))}],
            "lines": [],
            "texts": [{"pose": pose_at(x, y, d), "billboard": true, "font_size": 12.0,
                       "scale_invariant": true, "color": rgba([1.0, 1.0, 1.0, 1.0]),
                       "text": ipc::robot_name(id)}],
        }));
    }
    if let Some(l) = robots.first() {
        let (cx, cy) = (l.q[0], l.q[1]);
        let (r1, r2) = (s.ring.r_outer, s.ring.r_inner);
        entities.push(json!({
            "timestamp": ts, "frame_id": "world", "id": "ring",
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false,
            "spheres": [], "texts": [],
            "lines": [line_loop(circle_points(cx, cy, r1, r1, 48), RING_COLOUR, 1.5),
                      line_loop(circle_points(cx, cy, r2, r2, 48), RING_COLOUR, 1.5)],
        }));
    }
    to_json(&json!({"deletions": [], "entities": entities}))
}

/// `/scene/curve`: the leader's curve (which only the leader knows), in metres.
pub fn curve_json(s: &Scenario, t: f64) -> Vec<u8> {
    let (c, rx, ry) = match s.curve {
        CurveSpec::Circle { center, radius } => (center, radius, radius),
        CurveSpec::Ellipse { center, semi_axes } => (center, semi_axes[0], semi_axes[1]),
    };
    to_json(&json!({"deletions": [], "entities": [{
        "timestamp": stamp(t), "frame_id": "world", "id": "curve",
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false,
        "spheres": [], "texts": [],
        "lines": [line_loop(circle_points(c[0], c[1], rx, ry, 128), CURVE_COLOUR, 2.0)],
    }]}))
}

/// `/tf`: a frame per robot (`leader`, `follower-<i>`) in `world`, in metres.
pub fn transforms_json(t: f64, robots: &[RobotState]) -> Vec<u8> {
    let ts = stamp(t);
    let transforms: Vec<Value> = robots
        .iter()
        .map(|r| {
            json!({"timestamp": ts, "parent_frame_id": "world",
                   "child_frame_id": ipc::robot_name(r.robot as usize),
                   "translation": {"x": r.q[0] * CM, "y": r.q[1] * CM, "z": 0.0},
                   "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}})
        })
        .collect();
    to_json(&json!({ "transforms": transforms }))
}

// ---------------------------------------------------------------------------------------------
// The writer thread.

struct Channels {
    ids: BTreeMap<Topic, u16>,
    sequence: BTreeMap<u16, u32>,
}

struct McapOut {
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    channels: Channels,
    messages: u64,
    s: Scenario,
    scene_every: u64,
    curve_every: u64,
    dt: f64,
    latency_ticks: u64,
    decimation: u64,
}

fn mcap_err(what: &str) -> impl FnOnce(mcap::McapError) -> RunError + '_ {
    move |source| {
        RecordError::Mcap {
            what: what.into(),
            source,
        }
        .into()
    }
}

impl McapOut {
    fn create(path: &Path, s: &Scenario) -> Result<Self, RunError> {
        let file = std::fs::File::create(path)
            .map_err(RunError::io(format!("creating {}", path.display())))?;
        let mut writer = mcap::WriteOptions::new()
            .profile("")
            .library(format!("ringleader {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .compression_threads(0)
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(mcap_err("starting the file"))?;
        let mut ids = BTreeMap::new();
        let mut schemas: BTreeMap<&'static str, u16> = BTreeMap::new();
        for topic in Topic::all(s.robot_count()) {
            let name = topic.schema_name();
            let schema_id = match schemas.get(name) {
                Some(id) => *id,
                None => {
                    let data = serde_json::to_vec(&schema(topic)).unwrap_or_default();
                    let id = writer
                        .add_schema(name, "jsonschema", &data)
                        .map_err(mcap_err("adding a schema"))?;
                    schemas.insert(name, id);
                    id
                }
            };
            let id = writer
                .add_channel(schema_id, &topic.name(), "json", &BTreeMap::new())
                .map_err(mcap_err("adding a channel"))?;
            ids.insert(topic, id);
        }
        let camera = s.camera();
        Ok(Self {
            writer,
            channels: Channels {
                ids,
                sequence: BTreeMap::new(),
            },
            messages: 0,
            scene_every: (s.plant.rate_hz as u64 / SCENE_HZ).max(1),
            curve_every: s.plant.rate_hz as u64,
            dt: s.dt(),
            latency_ticks: camera.latency_ticks,
            decimation: camera.decimation,
            s: s.clone(),
        })
    }

    fn write(
        &mut self,
        topic: Topic,
        t: f64,
        publish_ns: u64,
        data: &[u8],
    ) -> Result<(), RunError> {
        let Some(&channel_id) = self.channels.ids.get(&topic) else {
            // A robot id outside the fleet (a foreign publisher): not part of the recording.
            return Ok(());
        };
        let seq = self.channels.sequence.entry(channel_id).or_insert(0);
        *seq = seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: log_time_ns(t),
            publish_time: publish_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(mcap_err("writing a message"))?;
        self.messages += 1;
        Ok(())
    }

    /// Simulated time at which frame `frame` reached the robots.
    fn frame_published_t(&self, frame: u64) -> f64 {
        (frame * self.decimation + self.latency_ticks) as f64 * self.dt
    }

    fn sample(&mut self, r: Received) -> Result<(), RunError> {
        match r {
            Received::State { header, robots } => {
                self.write(
                    Topic::PlantState,
                    header.t,
                    header.stamp_ns,
                    &plant_state_json(&header, &robots),
                )?;
                let finished = header.finished != 0;
                if header.tick.is_multiple_of(self.curve_every) || finished {
                    let data = curve_json(&self.s, header.t);
                    self.write(Topic::SceneCurve, header.t, header.stamp_ns, &data)?;
                }
                if header.tick.is_multiple_of(self.scene_every) || finished {
                    let data = scene_json(&self.s, header.t, &robots);
                    self.write(Topic::Scene, header.t, header.stamp_ns, &data)?;
                    let data = transforms_json(header.t, &robots);
                    self.write(Topic::Transforms, header.t, header.stamp_ns, &data)?;
                }
            }
            Received::Pose(p) => {
                let t = self.frame_published_t(p.frame);
                self.write(Topic::Pose(p.robot as usize), t, p.stamp_ns, &pose_json(&p))?;
            }
            Received::Neighbours(n) => {
                let t = self.frame_published_t(n.frame);
                let data = neighbours_json(&n);
                self.write(Topic::Neighbours(n.robot as usize), t, n.stamp_ns, &data)?;
            }
            Received::Leader(l) => {
                let t = self.frame_published_t(l.frame);
                self.write(Topic::LeaderState, t, l.stamp_ns, &leader_json(&l))?;
            }
            Received::Command(c) => {
                let t = self.frame_published_t(c.frame);
                let data = command_json(&c);
                self.write(Topic::Command(c.robot as usize), t, c.stamp_ns, &data)?;
            }
            Received::Fleet { header, entries } => {
                let t = header.tick as f64 * self.dt;
                self.write(Topic::Fleet, t, 0, &fleet_json(&header, &entries))?;
            }
        }
        Ok(())
    }

    fn finish(
        mut self,
        summary: Option<(f64, Value)>,
        attachments: Vec<(String, String, Vec<u8>)>,
    ) -> Result<u64, RunError> {
        if let Some((t, v)) = summary {
            self.write(Topic::Summary, t, monotonic_ns(), &to_json(&v))?;
        }
        let end = log_time_ns(self.s.duration);
        for (name, media_type, data) in attachments {
            self.writer
                .attach(&mcap::Attachment {
                    log_time: end,
                    create_time: end,
                    name,
                    media_type,
                    data: std::borrow::Cow::Owned(data),
                })
                .map_err(mcap_err("writing an attachment"))?;
        }
        let mut meta = BTreeMap::new();
        meta.insert("scenario".to_string(), self.s.name.clone());
        meta.insert("clock".to_string(), self.s.clock.as_str().to_string());
        meta.insert("seed".to_string(), self.s.seed.to_string());
        meta.insert("robots".to_string(), self.s.robot_count().to_string());
        meta.insert(
            "log_time".to_string(),
            "simulated ns (t × 1e9); publish_time = CLOCK_MONOTONIC ns".to_string(),
        );
        meta.insert(
            "units".to_string(),
            "raw topics cm, cm/s, cm/s²; /scene and /tf metres".into(),
        );
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "ringleader".into(),
                metadata: meta,
            })
            .map_err(mcap_err("writing metadata"))?;
        self.writer
            .finish()
            .map_err(mcap_err("finishing the file"))?;
        Ok(self.messages)
    }
}

/// The writer thread's handle.
pub struct Writer {
    pub jobs: mpsc::SyncSender<Job>,
    thread: std::thread::JoinHandle<Result<u64, RunError>>,
    pub path: PathBuf,
}

/// How many batches may wait for the writer before the recorder thread blocks (and with it, in
/// lockstep, the plant).
const QUEUE: usize = 4096;

impl Writer {
    pub fn start(run_dir: &Path, s: &Scenario) -> Result<Self, RunError> {
        let path = run_dir.join(FILE);
        let mut out = McapOut::create(&path, s)?;
        let (jobs, queue) = mpsc::sync_channel::<Job>(QUEUE);
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || -> Result<u64, RunError> {
                while let Ok(job) = queue.recv() {
                    match job {
                        Job::Samples(v) => {
                            for r in v {
                                out.sample(r)?;
                            }
                        }
                        Job::Events { topic, messages } => {
                            for (t, v) in messages {
                                out.write(topic, t, 0, &to_json(&v))?;
                            }
                        }
                        Job::Count(reply) => {
                            let _ = reply.send(out.messages);
                        }
                        Job::Finish {
                            summary,
                            attachments,
                        } => return out.finish(summary, attachments),
                    }
                }
                // Every sender went away without a Finish (the run failed): close the file so
                // that what was recorded stays readable.
                out.finish(None, vec![])
            })
            .map_err(RunError::io("starting the MCAP writer thread"))?;
        Ok(Self { jobs, thread, path })
    }

    /// Messages in the file so far.
    pub fn count(&self) -> Result<u64, RunError> {
        let (tx, rx) = mpsc::sync_channel(1);
        self.send(Job::Count(tx))?;
        rx.recv().map_err(|_| RecordError::WriterStopped.into())
    }

    pub fn send(&self, job: Job) -> Result<(), RunError> {
        self.jobs
            .send(job)
            .map_err(|_| RecordError::WriterStopped.into())
    }

    /// Closes the file; returns the number of messages in it.
    pub fn finish(
        self,
        summary: Option<(f64, Value)>,
        attachments: Vec<(String, String, Vec<u8>)>,
    ) -> Result<u64, RunError> {
        let sent = self.send(Job::Finish {
            summary,
            attachments,
        });
        drop(self.jobs);
        let result = self
            .thread
            .join()
            .map_err(|_| RunError::from(RecordError::WriterPanicked))?;
        sent.and(result)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_time_is_simulated_nanoseconds() {
        assert_eq!(log_time_ns(0.0), 0);
        assert_eq!(log_time_ns(1.5), 1_500_000_000);
        assert_eq!(log_time_ns(0.001), 1_000_000);
        assert_eq!(log_time_ns(-1.0), 0);
        assert_eq!(log_time_ns(f64::NAN), 0);
    }

    #[test]
    fn plant_state_encodes_every_robot_with_its_fields() {
        let h = PlantStateHeader {
            tick: 7,
            t: 0.007,
            stamp_ns: 123,
            robots: 2,
            finished: 0,
        };
        let robots = [
            RobotState {
                q: [1.0, -2.0],
                v: [0.5, 0.25],
                u: [3.0, 4.0],
                status: status::BRAKING,
                robot: 0,
            },
            RobotState {
                robot: 1,
                ..Default::default()
            },
        ];
        let v: Value = serde_json::from_slice(&plant_state_json(&h, &robots)).expect("JSON");
        assert_eq!(v["tick"], 7);
        assert_eq!(v["finished"], false);
        assert_eq!(v["robots"][0]["x"], 1.0);
        assert_eq!(v["robots"][0]["uy"], 4.0);
        assert_eq!(v["robots"][0]["status"], status::BRAKING);
        assert_eq!(v["robots"][1]["robot"], 1);
        // Every field the schema requires is there.
        let schema = schema(Topic::PlantState);
        for k in schema["required"].as_array().expect("required") {
            assert!(v.get(k.as_str().expect("name")).is_some(), "{k} missing");
        }
    }

    #[test]
    fn neighbours_carry_only_the_sensed_entries() {
        let mut n = Neighbours {
            count: 2,
            robot: 3,
            valid: 1,
            ..Default::default()
        };
        n.rel[0] = [1.0, 2.0];
        n.rel[1] = [-3.0, 4.0];
        n.rel[2] = [9.0, 9.0];
        let v: Value = serde_json::from_slice(&neighbours_json(&n)).expect("JSON");
        assert_eq!(v["rel"].as_array().map(Vec::len), Some(2));
        assert_eq!(v["rel"][1]["x"], -3.0);
        n.count = 1000;
        let v: Value = serde_json::from_slice(&neighbours_json(&n)).expect("JSON");
        assert_eq!(v["rel"].as_array().map(Vec::len), Some(MAX_NEIGHBOURS));
    }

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
        let v: Value = serde_json::from_slice(&scene_json(&s, 2.5, &robots)).expect("JSON");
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
        let tf: Value = serde_json::from_slice(&transforms_json(2.5, &robots)).expect("JSON");
        assert_eq!(tf["transforms"][1]["child_frame_id"], "follower-1");
        assert_eq!(tf["transforms"][1]["translation"]["x"], 1.0);
    }

    #[test]
    fn every_topic_has_a_named_object_schema() {
        for t in Topic::all(3) {
            let s = schema(t);
            assert_eq!(s["type"], "object", "{t:?}");
            assert_eq!(s["title"], t.schema_name(), "{t:?}");
            assert!(t.name().starts_with('/'));
        }
        let names: Vec<String> = Topic::all(3).iter().map(|t| t.name()).collect();
        assert!(names.contains(&"/robot/2/neighbours".to_string()));
        assert!(!names.contains(&"/robot/0/neighbours".to_string()));
        assert_eq!(
            names.len(),
            names
                .iter()
                .collect::<std::collections::BTreeSet<_>>()
                .len()
        );
    }
}
