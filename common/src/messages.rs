//! Wire types. Every hot-path message is `#[repr(C)]`, `Copy` and `ZeroCopySend` with a stable
//! `type_name`, so that any language that can lay out a C struct can join a fleet (docs/wire-types.md,
//! "Wire types"). Vectors are `[f64; 2]` in cm, cm/s or cm/s²; times are simulated seconds.

use iceoryx2::prelude::ZeroCopySend;
use nalgebra::Vector2;

/// Robot status bits carried in `RobotState::status`.
pub mod status {
    /// No command has reached the plant yet; the robot is held at rest.
    pub const WAITING: u32 = 1 << 0;
    /// The last fresh command is older than `plant.command_timeout`; the brake fallback applies.
    pub const BRAKING: u32 = 1 << 1;
    /// The command was scaled down to `plant.u_max` this tick.
    pub const U_SATURATED: u32 = 1 << 2;
    /// The velocity of this state was scaled down to `plant.v_max` by the step that produced it.
    pub const V_SATURATED: u32 = 1 << 3;
    /// The robot's controller process is down (killed, exited), frozen (SIGSTOP) or cut off
    /// (its host is partitioned), as the station knows it. The robot is still in the world: an obstacle the others sense.
    pub const PROCESS_DOWN: u32 = 1 << 4;
}

/// What the station knows of each process of the fleet, in `station/fleet` (a slice of
/// `ProcessEntry`, index = robot id, then the tracker at index N+1).
pub mod liveness {
    pub const RUNNING: u8 = 0;
    pub const STOPPED: u8 = 1;
    pub const DOWN: u8 = 2;
    /// Alive, but on a partitioned host: nothing it sends reaches the station's host.
    pub const CUT: u8 = 3;
    /// The highest value: anything above it is not a liveness.
    pub const LAST: u8 = CUT;
}

/// One process in `station/fleet`: the pid the station launched (0 when unknown) and its state.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(C)]
#[type_name("ProcessEntry")]
pub struct ProcessEntry {
    pub pid: u32,
    /// `liveness::*`
    pub liveness: u32,
}

/// User header of `station/fleet`.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(C)]
#[type_name("FleetHeader")]
pub struct FleetHeader {
    /// Increases with every change.
    pub epoch: u64,
    /// The plant tick at which the change took effect (lockstep), or the last tick seen.
    pub tick: u64,
}

/// The lockstep plant pauses at `tick` for the station to apply faults (`plant/pause`), and
/// the station answers on `station/resume` once every fault of that tick has taken effect.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("PauseAt")]
pub struct PauseAt {
    pub tick: u64,
    pub t: f64,
    /// Fleet epoch after the faults (station → plant), 0 from the plant.
    pub epoch: u64,
}

/// `agent/rings`: a ring for a process on another host. A process rings one of another host
/// through its own host's agent, which carries the ring there after the data published before
/// it (docs/hosts.md, "Rings across hosts").
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(C)]
#[type_name("RingNote")]
pub struct RingNote {
    /// Whom to ring: `RingNote::STATION`, or a fleet member's index (plant 0, tracker 1, robot
    /// `r` at `2 + r`).
    pub target: u32,
    /// The doorbell source id the ringer used (`wake::source`).
    pub source: u32,
    /// 1 for an urgent ring, 0 for a counted one.
    pub urgent: u32,
    pub _pad: u32,
}

impl RingNote {
    pub const STATION: u32 = u32::MAX;
}

/// The station's order to the agent of another host about one of that host's processes
/// (docs/hosts.md, "The agent launches its host's processes"). It crosses Zenoh only, sealed
/// with the first host's key, so that no one but the station orders an agent.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(C)]
#[type_name("ExecOrder")]
pub struct ExecOrder {
    /// Matches the answer to the order.
    pub id: u64,
    /// `exec_op`.
    pub op: u32,
    /// The process, as a fleet member's index (plant 0, tracker 1, robot `r` at `2 + r`).
    pub member: u32,
    /// The signal of `exec_op::SIGNAL`.
    pub signal: i32,
    /// `exec_op::LAUNCH`: 1 to start it under SCHED_BATCH (lockstep).
    pub batch: u32,
    /// `exec_op::LAUNCH`: the CPUs it may run on, one bit per CPU; 0 for any.
    pub cpus: u64,
}

pub mod exec_op {
    pub const LAUNCH: u32 = 0;
    /// Signal its process group.
    pub const SIGNAL: u32 = 1;
    /// SIGKILL, and answer once it is reaped.
    pub const KILL: u32 = 2;
    /// SIGSTOP, and answer once the kernel reports it stopped.
    pub const STOP: u32 = 3;
    /// SIGCONT, and answer once the kernel reports it running.
    pub const CONTINUE: u32 = 4;
    pub const LAST: u32 = CONTINUE;
}

/// What an agent says about one process of its host: the answer to an `ExecOrder` (same `id`),
/// or, with `id` 0, that the process exited.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(C)]
#[type_name("ProcessReport")]
pub struct ProcessReport {
    pub id: u64,
    /// `process_report`.
    pub kind: u32,
    pub member: u32,
    pub pid: u32,
    /// `EXITED`: the raw wait status.
    pub status: i32,
    /// `EXITED`: the CPU it last ran on, −1 if unknown.
    pub last_cpu: i32,
    pub _pad: u32,
    /// `EXITED`: from wait4.
    pub cpu_seconds: f64,
    pub wall_seconds: f64,
    pub peak_rss_kib: u64,
    pub voluntary_switches: u64,
    pub involuntary_switches: u64,
    /// `LAUNCHED`: the CPUs it may run on, one bit per CPU.
    pub cpus: u64,
}

pub mod process_report {
    pub const LAUNCHED: u32 = 0;
    pub const SIGNALLED: u32 = 1;
    pub const STOPPED: u32 = 2;
    pub const CONTINUED: u32 = 3;
    pub const EXITED: u32 = 4;
    /// The order could not be carried out (not this host's process, not running, …).
    pub const REFUSED: u32 = 5;
    pub const LAST: u32 = REFUSED;
}

/// `PauseAt::tick` of the station's request to pause at the next tick (a fault made by hand).
pub const HAND_PAUSE: u64 = u64::MAX;

pub mod control_action {
    pub const KILL: u32 = 0;
    pub const STOP: u32 = 1;
    pub const CONTINUE: u32 = 2;
    pub const RESTART: u32 = 3;
    /// Host faults (`host:NAME`): cut and restore the host's link.
    pub const PARTITION: u32 = 4;
    pub const HEAL: u32 = 5;
}

/// A fault asked for by hand (`ringleader kill|stop|continue|restart`), on `station/control`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("ControlRequest")]
pub struct ControlRequest {
    pub id: u64,
    /// `leader`, `follower-<i>`, `tracker` or `host:NAME` (on `agent/control`: the host's
    /// name), NUL-padded ASCII.
    pub target: [u8; 32],
    pub action: u32,
    pub _pad: u32,
}

impl ControlRequest {
    /// The target as its sender wrote it.
    pub fn target_text(&self) -> String {
        let end = self
            .target
            .iter()
            .position(|b| *b == 0)
            .unwrap_or(self.target.len());
        String::from_utf8_lossy(&self.target[..end]).to_string()
    }

    /// `name` as a request carries it, NUL-padded; None when it does not fit.
    pub fn target_field(name: &str) -> Option<[u8; 32]> {
        let mut field = [0u8; 32];
        field
            .get_mut(..name.len())?
            .copy_from_slice(name.as_bytes());
        Some(field)
    }
}

/// The station's answer on `station/control-reply`: 0 applied, otherwise refused.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("ControlReply")]
pub struct ControlReply {
    pub id: u64,
    /// Simulated time at which it took effect.
    pub t: f64,
    pub result: u32,
    pub _pad: u32,
}

/// One robot's true state in `plant/state` (a slice of these, index = robot id).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("RobotState")]
pub struct RobotState {
    pub q: [f64; 2],
    pub v: [f64; 2],
    /// The input applied over the tick that ended at this state (after limits and fallback; zero
    /// at tick 0). `status` is of that tick too. trajectory.csv logs the input of the tick that
    /// starts at the state instead.
    pub u: [f64; 2],
    pub status: u32,
    pub robot: u32,
}

/// User header of `plant/state`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("PlantStateHeader")]
pub struct PlantStateHeader {
    pub tick: u64,
    pub t: f64,
    /// CLOCK_MONOTONIC nanoseconds when the sample was published.
    pub stamp_ns: u64,
    pub robots: u32,
    /// 1 when the plant has reached the end of the scenario and this is the last state.
    pub finished: u32,
}

/// What the camera saw of one robot, on `robot/<id>/pose`.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(C)]
#[type_name("Pose")]
pub struct Pose {
    pub frame: u64,
    /// Simulated time at which the frame was captured.
    pub t_capture: f64,
    pub stamp_ns: u64,
    pub q: [f64; 2],
    pub v: [f64; 2],
    pub robot: u32,
    /// 0 when the frame missed this robot (dropout) or no velocity estimate exists yet.
    pub valid: u32,
}

pub const MAX_NEIGHBOURS: usize = 32;

/// A follower's range-sensor view (Assumption 3), on `robot/<id>/neighbours`.
/// `rel[j] = q_self − q_other` for the first `count` followers within R_d, in robot-id order.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable)]
#[repr(C)]
#[type_name("Neighbours")]
pub struct Neighbours {
    pub frame: u64,
    pub stamp_ns: u64,
    pub rel: [[f64; 2]; MAX_NEIGHBOURS],
    pub robot: u32,
    pub count: u32,
    /// Robots within R_d that did not fit in `rel`.
    pub overflow: u32,
    /// 0 when the frame missed this robot itself, so no view could be formed.
    pub valid: u32,
}

impl Default for Neighbours {
    fn default() -> Self {
        Self {
            frame: 0,
            stamp_ns: 0,
            rel: [[0.0; 2]; MAX_NEIGHBOURS],
            robot: 0,
            count: 0,
            overflow: 0,
            valid: 0,
        }
    }
}

/// The leader's broadcast on `leader/state`: its state as it knows it from the camera.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(C)]
#[type_name("LeaderState")]
pub struct LeaderState {
    pub frame: u64,
    pub t_capture: f64,
    pub stamp_ns: u64,
    pub heartbeat: u64,
    pub q: [f64; 2],
    pub v: [f64; 2],
    pub valid: u32,
    pub _pad: u32,
}

/// A controller's answer to a frame, on `robot/<id>/cmd`. The terms are carried beside their sum
/// so that a recording explains itself.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(C)]
#[type_name("Command")]
pub struct Command {
    pub frame: u64,
    pub seq: u64,
    pub stamp_ns: u64,
    /// The control input, before the plant's limits.
    pub u: [f64; 2],
    /// Leader: curve tracking. Follower: region (eq. 7–8).
    pub tracking: [f64; 2],
    pub damping: [f64; 2],
    /// Follower only: eq. (9)–(10).
    pub avoidance: [f64; 2],
    /// eq. (3) for the leader, eq. (13) for a follower.
    pub circulation: [f64; 2],
    /// Follower only: Remark 2 compensation.
    pub centripetal: [f64; 2],
    /// `stamp_ns` of the pose this command answers: the plant measures sensor-to-actuation.
    pub pose_stamp_ns: u64,
    pub robot: u32,
    /// 0: the controller had no usable input for this frame; the plant keeps the previous command.
    pub valid: u32,
}

/// The tracker's acknowledgement to the plant (lockstep): it has handled `tick`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("TrackerAck")]
pub struct TrackerAck {
    pub tick: u64,
    /// The frame published at this tick, or `NO_FRAME`.
    pub frame: u64,
}

pub const NO_FRAME: u64 = u64::MAX;

/// The station's recorder to the lockstep plant, on `recorder/progress`: it has read every
/// `plant/state` up to `tick` and, after that, drained every other topic, so every message of a
/// tick before `tick` is in the recording. The lockstep plant keeps within
/// `ipc::RECORDER_MAX_LAG` ticks of it, so no subscriber buffer of the recorder ever overflows.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("RecorderProgress")]
pub struct RecorderProgress {
    pub tick: u64,
}

pub mod curve_kind {
    pub const CIRCLE: u32 = 0;
    pub const ELLIPSE: u32 = 1;
}

/// The mission from the station to the leader alone (Assumption 1), on `mission`.
#[derive(
    Debug, Clone, Copy, PartialEq, Default, ZeroCopySend, bytemuck::Pod, bytemuck::Zeroable,
)]
#[repr(C)]
#[type_name("Mission")]
pub struct Mission {
    pub center: [f64; 2],
    /// Circle: [r, r]. Ellipse: [a, b].
    pub semi_axes: [f64; 2],
    pub k: f64,
    pub b: f64,
    pub omega: f64,
    pub kind: u32,
    pub _pad: u32,
}

pub fn vec2(a: [f64; 2]) -> Vector2<f64> {
    Vector2::new(a[0], a[1])
}

pub fn arr2(v: Vector2<f64>) -> [f64; 2] {
    [v.x, v.y]
}

/// CLOCK_MONOTONIC in nanoseconds, the publish stamp of every message.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the timespec we own; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps to an absolute CLOCK_MONOTONIC time in nanoseconds, so that lateness never accumulates
/// over a paced loop; a signal only ends the sleep early.
pub fn sleep_until_ns(target: u64) {
    let ts = libc::timespec {
        tv_sec: (target / 1_000_000_000) as libc::time_t,
        tv_nsec: (target % 1_000_000_000) as libc::c_long,
    };
    // SAFETY: clock_nanosleep reads the timespec we own.
    unsafe {
        libc::clock_nanosleep(
            libc::CLOCK_MONOTONIC,
            libc::TIMER_ABSTIME,
            &ts,
            std::ptr::null_mut(),
        );
    }
}

/// True when every component is finite: messages from other processes are checked before use.
pub fn all_finite(values: &[[f64; 2]]) -> bool {
    values.iter().all(|v| v[0].is_finite() && v[1].is_finite())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_conversions_round_trip() {
        let a = [1.5, -2.25];
        assert_eq!(arr2(vec2(a)), a);
        let v = Vector2::new(-0.1, 3e9);
        assert_eq!(vec2(arr2(v)), v);
    }

    #[test]
    fn non_finite_values_are_detected() {
        assert!(all_finite(&[[0.0, 1.0], [2.0, -3.0]]));
        assert!(!all_finite(&[[0.0, f64::NAN]]));
        assert!(!all_finite(&[[f64::INFINITY, 0.0]]));
    }

    /// `(field, offset)` of a wire type, checked against `offset_of!`.
    macro_rules! layout {
        ($t:ty, size $size:expr, $($field:ident @ $off:expr),+ $(,)?) => {{
            assert_eq!(core::mem::size_of::<$t>(), $size, "size of {}", stringify!($t));
            assert_eq!(core::mem::align_of::<$t>(), 8, "alignment of {}", stringify!($t));
            $(assert_eq!(
                core::mem::offset_of!($t, $field),
                $off,
                "{}::{}",
                stringify!($t),
                stringify!($field)
            );)+
        }};
    }

    #[test]
    fn wire_layouts_match_the_docs() {
        // External clients mirror these layouts (docs/wire-types.md: keep both in step, and
        // examples/python/watch_fleet.py for RobotState and PlantStateHeader).
        layout!(RobotState, size 56, q @ 0, v @ 16, u @ 32, status @ 48, robot @ 52);
        layout!(
            PlantStateHeader, size 32,
            tick @ 0, t @ 8, stamp_ns @ 16, robots @ 24, finished @ 28,
        );
        layout!(
            Pose, size 64,
            frame @ 0, t_capture @ 8, stamp_ns @ 16, q @ 24, v @ 40, robot @ 56, valid @ 60,
        );
        layout!(
            Neighbours, size 544,
            frame @ 0, stamp_ns @ 8, rel @ 16, robot @ 528, count @ 532, overflow @ 536,
            valid @ 540,
        );
        layout!(
            LeaderState, size 72,
            frame @ 0, t_capture @ 8, stamp_ns @ 16, heartbeat @ 24, q @ 32, v @ 48, valid @ 64,
            _pad @ 68,
        );
        layout!(
            Command, size 136,
            frame @ 0, seq @ 8, stamp_ns @ 16, u @ 24, tracking @ 40, damping @ 56, avoidance @ 72,
            circulation @ 88, centripetal @ 104, pose_stamp_ns @ 120, robot @ 128, valid @ 132,
        );
        layout!(TrackerAck, size 16, tick @ 0, frame @ 8);
        layout!(FleetHeader, size 16, epoch @ 0, tick @ 8);
        layout!(PauseAt, size 24, tick @ 0, t @ 8, epoch @ 16);
        layout!(ControlRequest, size 48, id @ 0, target @ 8, action @ 40, _pad @ 44);
        layout!(ControlReply, size 24, id @ 0, t @ 8, result @ 16, _pad @ 20);
        layout!(
            Mission, size 64,
            center @ 0, semi_axes @ 16, k @ 32, b @ 40, omega @ 48, kind @ 56, _pad @ 60,
        );
        layout!(RecorderProgress, size 8, tick @ 0);
        layout!(
            ExecOrder, size 32,
            id @ 0, op @ 8, member @ 12, signal @ 16, batch @ 20, cpus @ 24,
        );
        layout!(
            ProcessReport, size 80,
            id @ 0, kind @ 8, member @ 12, pid @ 16, status @ 20, last_cpu @ 24, _pad @ 28,
            cpu_seconds @ 32, wall_seconds @ 40, peak_rss_kib @ 48, voluntary_switches @ 56,
            involuntary_switches @ 64, cpus @ 72,
        );
        // ProcessEntry holds only u32s.
        assert_eq!(core::mem::size_of::<ProcessEntry>(), 8);
        assert_eq!(core::mem::align_of::<ProcessEntry>(), 4);
        assert_eq!(core::mem::offset_of!(ProcessEntry, liveness), 4);
    }

    #[test]
    fn wire_type_names_are_the_rust_names() {
        // SAFETY: calling type_name has no precondition; its contract (the same layout everywhere)
        // is what wire_layouts_match_the_docs checks.
        let names = unsafe {
            [
                RobotState::type_name(),
                PlantStateHeader::type_name(),
                Pose::type_name(),
                Neighbours::type_name(),
                LeaderState::type_name(),
                Command::type_name(),
                TrackerAck::type_name(),
                ProcessEntry::type_name(),
                FleetHeader::type_name(),
                PauseAt::type_name(),
                ControlRequest::type_name(),
                ControlReply::type_name(),
                Mission::type_name(),
                RecorderProgress::type_name(),
            ]
        };
        assert_eq!(
            names,
            [
                "RobotState",
                "PlantStateHeader",
                "Pose",
                "Neighbours",
                "LeaderState",
                "Command",
                "TrackerAck",
                "ProcessEntry",
                "FleetHeader",
                "PauseAt",
                "ControlRequest",
                "ControlReply",
                "Mission",
                "RecorderProgress",
            ]
        );
    }
}
