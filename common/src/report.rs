//! The reports one process writes and another reads, typed on both sides: a renamed field is a
//! compile error, not a silent 0 or NaN somewhere else.

use crate::id::ProcessId;
use crate::latency::Percentiles;
use crate::scenario::FaultAction;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BelowSafeDistance {
    pub a: usize,
    pub b: usize,
    pub t_start: f64,
    pub t_end: f64,
    pub steps: u64,
    pub min_distance: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct MinPair {
    pub distance: f64,
    pub t: f64,
    pub a: usize,
    pub b: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct RobotCounters {
    pub u_saturated_ticks: u64,
    pub v_saturated_ticks: u64,
    pub braking_ticks: u64,
    pub waiting_ticks: u64,
}

#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct CommandCounters {
    pub accepted: u64,
    pub held: u64,
    pub stale: u64,
    pub rejected_non_finite: u64,
    pub rejected_wrong_robot: u64,
    /// From a process the station did not launch for that robot.
    pub rejected_foreign: u64,
    pub lockstep_timeouts: u64,
}

/// A robot's process or watchdog state changed at `t` (the state it has from then on).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct StatusChange {
    pub robot: usize,
    pub t: f64,
    pub braking: bool,
    pub waiting: bool,
    pub process_down: bool,
}

/// `plant-report.json`, and `summary.json` → `plant` with the processes beside it. Fields a
/// reader does not find take their defaults, so an older file still reads.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
#[serde(default)]
pub struct PlantReport {
    pub clock: String,
    pub ticks: u64,
    pub simulated_seconds: f64,
    pub wall_seconds: f64,
    /// Simulated seconds per wall second over the tick loop.
    pub speedup: f64,
    pub deadline_misses: u64,
    pub tick_lateness: Option<Percentiles>,
    pub frames_published: u64,
    pub min_pairwise: Option<MinPair>,
    pub min_pairwise_after_settle: Option<MinPair>,
    pub steps_below_safe_distance: u64,
    pub below_safe_distance: Vec<BelowSafeDistance>,
    pub robots: Vec<RobotCounters>,
    pub commands: CommandCounters,
    pub status_changes: Vec<StatusChange>,
    /// Lockstep with a recording: ticks at which the plant waited for the recorder, and waits
    /// that gave up after `clock.lockstep_timeout` (the recording may then miss messages).
    pub recorder_waits: u64,
    pub recorder_timeouts: u64,
}

/// What a process of the fleet cost, as the station measured it when it reaped it.
#[derive(Debug, Clone, Serialize, Deserialize, Default, PartialEq)]
#[serde(default)]
pub struct ProcessUsage {
    pub name: String,
    pub pid: Option<u32>,
    pub cpu_percent: f64,
    pub cpu_seconds: f64,
    pub peak_rss_kib: u64,
    /// The CPUs it was allowed to run on (its affinity, read back after it started).
    pub cpus: String,
    /// The CPU it last ran on, read when the run ended.
    pub last_cpu: Option<usize>,
    /// Times it slept and was woken, and times the scheduler took the CPU from it (getrusage).
    pub voluntary_switches: u64,
    pub involuntary_switches: u64,
    /// Wake-ups (voluntary switches) per camera frame published.
    pub wakeups_per_frame: f64,
}

/// `summary.json` → `plant`: the plant's report and what every process cost.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct PlantSummary {
    #[serde(flatten)]
    pub report: PlantReport,
    #[serde(default)]
    pub processes: Vec<ProcessUsage>,
}

/// What happened to a process: a fault the station applied, or an exit it only saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FaultKind {
    Kill,
    Stop,
    Continue,
    Restart,
    /// The process ended without the station asking (an `unplanned` fault).
    Exit,
}

impl FaultKind {
    pub fn as_str(self) -> &'static str {
        match self {
            FaultKind::Kill => "kill",
            FaultKind::Stop => "stop",
            FaultKind::Continue => "continue",
            FaultKind::Restart => "restart",
            FaultKind::Exit => "exit",
        }
    }

    /// Whether it ends an outage of its target.
    pub fn revives(self) -> bool {
        matches!(self, FaultKind::Continue | FaultKind::Restart)
    }
}

impl From<FaultAction> for FaultKind {
    fn from(a: FaultAction) -> Self {
        match a {
            FaultAction::Kill => FaultKind::Kill,
            FaultAction::Stop => FaultKind::Stop,
            FaultAction::Continue => FaultKind::Continue,
            FaultAction::Restart => FaultKind::Restart,
        }
    }
}

impl std::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Who asked for a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FaultOrigin {
    /// The scenario's `[[faults]]`.
    Scenario,
    /// `ringleader kill …` from another terminal.
    Hand,
    /// Nobody: the process died by itself or was killed outside ringleader.
    Unplanned,
}

impl std::fmt::Display for FaultOrigin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            FaultOrigin::Scenario => "scenario",
            FaultOrigin::Hand => "hand",
            FaultOrigin::Unplanned => "unplanned",
        })
    }
}

/// One fault, as the station applied or observed it (`summary.json` → `faults[]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FaultRecord {
    pub target: ProcessId,
    pub action: FaultKind,
    pub origin: FaultOrigin,
    /// Scheduled time, for scenario faults.
    pub scheduled_at: Option<f64>,
    /// Simulated time at which it took effect (lockstep: the exact tick).
    pub injected_at: f64,
    /// Simulated time at which the station knew of it (= injected_at for its own faults).
    pub detected_at: f64,
    /// Wall milliseconds the station took to apply it (restart: until the new process was ready).
    pub apply_ms: f64,
}
