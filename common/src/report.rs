//! The reports one process writes and another reads, typed on both sides: a renamed field is a
//! compile error, not a silent 0 or NaN somewhere else.

use crate::id::ProcessId;
use crate::latency::Percentiles;
use crate::scenario::FaultAction;
use schemars::JsonSchema;
use serde::{Deserialize, Deserializer, Serialize};

/// JSON has no NaN: serde_json writes a non-finite number as `null` (a diverged run's distances,
/// say), and the readers take `null` back as NaN rather than refuse the whole report. Such a
/// field's schema says so: `#[schemars(with = "Option<f64>")]`, a number or null.
fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct BelowSafeDistance {
    pub a: usize,
    pub b: usize,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub t_start: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub t_end: f64,
    pub steps: u64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub min_distance: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, Default, JsonSchema)]
pub struct MinPair {
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub distance: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub t: f64,
    pub a: usize,
    pub b: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize, Default, JsonSchema)]
pub struct RobotCounters {
    pub u_saturated_ticks: u64,
    pub v_saturated_ticks: u64,
    pub braking_ticks: u64,
    pub waiting_ticks: u64,
}

#[derive(Debug, Clone, Serialize, Deserialize, Default, JsonSchema)]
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
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct StatusChange {
    pub robot: usize,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub t: f64,
    pub braking: bool,
    pub waiting: bool,
    pub process_down: bool,
}

/// `plant-report.json`, and `summary.json` → `plant` with the processes beside it. Fields a
/// reader does not find take their defaults, so an older file still reads.
#[derive(Debug, Clone, Serialize, Deserialize, Default, JsonSchema)]
#[serde(default)]
pub struct PlantReport {
    pub clock: String,
    pub ticks: u64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub simulated_seconds: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub wall_seconds: f64,
    /// Simulated seconds per wall second over the tick loop.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub speedup: f64,
    pub deadline_misses: u64,
    pub tick_lateness: Option<Percentiles>,
    /// Realtime: CLOCK_MONOTONIC (ns) of tick 0's deadline; tick k's is this plus k periods.
    /// What lets a baseline measured beside the fleet (`ringleader bench`) take the plant's
    /// ticks' window.
    #[serde(default)]
    pub tick_start_ns: Option<u64>,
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
#[derive(Debug, Clone, Serialize, Deserialize, Default, PartialEq, JsonSchema)]
#[serde(default)]
pub struct ProcessUsage {
    pub name: String,
    pub pid: Option<u32>,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub cpu_percent: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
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
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub wakeups_per_frame: f64,
}

/// `summary.json` → `plant`: the plant's report and what every process cost.
#[derive(Debug, Clone, Serialize, Deserialize, Default, JsonSchema)]
pub struct PlantSummary {
    #[serde(flatten)]
    pub report: PlantReport,
    #[serde(default)]
    pub processes: Vec<ProcessUsage>,
}

/// What happened to a process: a fault the station applied, or an exit it only saw.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum FaultKind {
    Kill,
    Stop,
    Continue,
    Restart,
    /// Its host was partitioned: nothing it sends reaches the station's host.
    Partition,
    /// Its host's partition ended.
    Heal,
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
            FaultKind::Partition => "partition",
            FaultKind::Heal => "heal",
            FaultKind::Exit => "exit",
        }
    }

    /// Whether it ends an outage of its target.
    pub fn revives(self) -> bool {
        matches!(
            self,
            FaultKind::Continue | FaultKind::Restart | FaultKind::Heal
        )
    }
}

impl From<FaultAction> for FaultKind {
    fn from(a: FaultAction) -> Self {
        match a {
            FaultAction::Kill => FaultKind::Kill,
            FaultAction::Stop => FaultKind::Stop,
            FaultAction::Continue => FaultKind::Continue,
            FaultAction::Restart => FaultKind::Restart,
            FaultAction::Partition => FaultKind::Partition,
            FaultAction::Heal => FaultKind::Heal,
        }
    }
}

impl std::fmt::Display for FaultKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Who asked for a fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FaultRecord {
    pub target: ProcessId,
    pub action: FaultKind,
    pub origin: FaultOrigin,
    /// Scheduled time, for scenario faults.
    pub scheduled_at: Option<f64>,
    /// Simulated time at which it took effect (lockstep: the exact tick).
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub injected_at: f64,
    /// Simulated time at which the station knew of it (= injected_at for its own faults).
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub detected_at: f64,
    /// Wall milliseconds the station took to apply it (restart: until the new process was ready).
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub apply_ms: f64,
    /// The host, when the fault was one of a host (`host:NAME`) and this is one of its robots.
    pub host: Option<String>,
}

/// `summary.json` → `host_faults[]`: a fault of a host (`host:NAME`) and what its robots did.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct HostFaultSummary {
    pub host: String,
    pub action: FaultKind,
    pub origin: FaultOrigin,
    pub scheduled_at: Option<f64>,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub injected_at: f64,
    /// The host's robots (the agent and the host's other processes are not robots).
    pub robots: Vec<ProcessId>,
    /// Kill, partition: when the last of them was braking (None: one never was).
    pub all_braking_at: Option<f64>,
    /// Kill, partition: from when on every one of them was at rest (speed below
    /// `REST_SPEED`) until the host's next fault or the end (None: not all came to rest).
    pub all_at_rest_at: Option<f64>,
    /// Heal: when the last of them was back in the ring (None: one never was).
    pub all_rejoined_at: Option<f64>,
}

/// Speed below which a robot counts as at rest, cm/s: the brake's exponential decay never
/// reaches zero.
pub const REST_SPEED: f64 = 0.5;

// summary.json (docs/outputs.md, "Reading the summary"): written by the station, read by the
// figures, the bench and the tests.

#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct LeaderSummary {
    /// Distance to the curve after `settle_after`, cm.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub curve_distance_rms: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub curve_distance_max: f64,
    /// |v| after settling, cm/s, against ω_ℓ/b_ℓ (Proposition 2).
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub speed_mean: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub speed_min: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub speed_max: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub speed_target: f64,
    /// Worst |speed − target| after settling, % of the target; none for a target of 0 (ω_ℓ = 0).
    pub speed_error_max_percent: Option<f64>,
    /// Sense of the net angular progress around the curve's centre after settling.
    pub circulation: String,
    /// Turns around the curve's centre after settling, from the unwrapped angle of q − c
    /// (negative: clockwise). Logged steps must be less than half a turn apart.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub laps_after_settle: f64,
    /// First logged time the leader is on the curve or past it, seen from its start, s.
    pub reached_curve_at: Option<f64>,
    /// Fig. 5: the farthest the leader goes past the curve after reaching it, before it comes
    /// back to its start's side (or the run ends), cm, when, and as % of the start's distance
    /// to the curve. None when it starts on the curve or never reaches it.
    pub overshoot: Option<f64>,
    pub overshoot_at: Option<f64>,
    pub overshoot_percent: Option<f64>,
}

/// Proposition 4's condition, Assumption 4: the leader slower than every follower, |v_ℓ| < |v_i|,
/// measured at the logged steps among the followers whose process runs.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct SpeedOrdering {
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub holds_fraction: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub holds_fraction_after_settle: f64,
    pub failures_after_settle: usize,
    pub first_failure: Option<SpeedFailure>,
    pub first_failure_after_settle: Option<SpeedFailure>,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub leader_speed_max_after_settle: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub follower_speed_min_after_settle: f64,
}

/// A logged step at which a follower was not faster than the leader.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct SpeedFailure {
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub t: f64,
    pub robot: usize,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub leader_speed: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub follower_speed: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct FollowerSummary {
    pub robot: usize,
    pub name: String,
    /// Fraction of logged steps with r_inner ≤ ρ ≤ r_outer, over the whole run and after settling.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub inside_ring_fraction: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub inside_ring_fraction_after_settle: f64,
    /// First logged time inside the ring, s.
    pub entered_ring_at: Option<f64>,
    /// From this time on it never left the ring, s.
    pub stays_inside_from: Option<f64>,
    /// ρ = |q_i − q_ℓ| after settling, cm.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub rho_min: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub rho_max: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub rho_mean: f64,
    /// Sense of the net angular progress around the leader after settling.
    pub circulation: String,
    /// Proposition 5: turns around the leader after settling, from the unwrapped angle of
    /// q_i − q_ℓ (negative: clockwise). Logged steps must be less than half a turn apart.
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub laps_after_settle: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Summary {
    pub scenario: String,
    pub clock: String,
    pub seed: u64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub duration: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub settle_after: f64,
    pub followers_count: usize,
    pub run_dir: String,
    pub leader: LeaderSummary,
    pub followers: Vec<FollowerSummary>,
    /// Proposition 4's condition, measured.
    pub assumption_4: SpeedOrdering,
    /// Every fault: when it was injected, detected, and when the robot rejoined, with ring
    /// occupancy and minimum distance among the living followers during the outage and after.
    pub faults: Vec<FaultSummary>,
    /// Every fault of a host, with what its robots did, from `faults`.
    pub host_faults: Vec<HostFaultSummary>,
    /// From the plant, which sees every tick, and what every process cost.
    pub plant: PlantSummary,
    /// Per hop: count, p50/p90/p99/p99.9/max in µs, from every process's histograms.
    pub latency: std::collections::BTreeMap<String, Percentiles>,
    pub cleanup: crate::domain::CleanupReport,
    /// Per host of `[[hosts]]` after the first, and the first: what its agent carried and
    /// refused (`bridge/<host>.json`); empty on one host.
    #[serde(default)]
    pub hosts: Vec<BridgeReport>,
    /// `--cpu-latency-us`: the CPU latency request (µs) held while the run lasted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    #[schemars(with = "u32")]
    pub cpu_latency_us: Option<u32>,
    /// `--record`: `{path, bytes, messages, dropped, received}` of `recording.mcap`.
    #[serde(skip_serializing_if = "Option::is_none")]
    // Absent, never null: the schema does not require it, and has no null for it.
    #[schemars(with = "RecordingReport")]
    pub recording: Option<RecordingReport>,
}

#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct Window {
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub from: f64,
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub to: f64,
    /// Fraction of (living follower, logged step) pairs inside [r_inner, r_outer].
    #[serde(deserialize_with = "nan_if_null")]
    #[schemars(with = "Option<f64>")]
    pub living_in_ring_fraction: f64,
    /// Closest two living followers came at a logged step, cm.
    pub living_min_pairwise: Option<f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct FaultSummary {
    #[serde(flatten)]
    pub record: FaultRecord,
    /// When the plant's watchdog started braking the robot (its commands had stopped).
    pub braking_at: Option<f64>,
    /// When the robot was back: commanded again (leader, tracker) or back inside the ring
    /// (followers), after the restart or continue that ended this outage.
    pub rejoined_at: Option<f64>,
    pub during: Option<Window>,
    pub after: Option<Window>,
}

/// What the recorder drained, and what it knows it missed.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct ReceivedCounts {
    pub plant_state: u64,
    pub poses: u64,
    pub neighbours: u64,
    pub leader_state: u64,
    pub commands: u64,
    pub fleet: u64,
}

/// `summary.json` → `recording`: the file, what it holds and what it knows it misses. The message
/// count includes the `/summary` message written last.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct RecordingReport {
    pub path: String,
    pub messages: u64,
    pub dropped: DroppedTotals,
    pub received: ReceivedCounts,
    /// Lockstep: ticks at which the plant waited for the recorder, and waits that gave up.
    pub recorder_waits: u64,
    pub recorder_timeouts: u64,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq, JsonSchema)]
pub struct DroppedTotals {
    pub total: u64,
    pub plant_state: u64,
    pub poses: u64,
}

/// `pids.json`: who runs a run, for `ringleader status`, `kill`, … and `clean`. Rewritten at each
/// start and restart.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct Pids {
    pub station: u32,
    pub processes: Vec<PidEntry>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PidEntry {
    /// A process of the run (`plant`, `follower-3`, …), or a benchmark peer (`sender-0`).
    pub name: String,
    /// None until it was started.
    pub pid: Option<u32>,
}

impl Pids {
    /// The pids of `run_dir`; an error names the file when it is missing (a run not started yet) or does not parse.
    pub fn read(run_dir: &std::path::Path) -> Result<Pids, crate::process::RunError> {
        let path = run_dir.join(crate::process::files::PIDS);
        let text = std::fs::read_to_string(&path).map_err(crate::process::RunError::io(
            format!("reading {}", path.display()),
        ))?;
        serde_json::from_str(&text)
            .map_err(crate::process::RunError::json(path.display().to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_non_finite_number_written_as_null_reads_back_as_nan() {
        let w = Window {
            from: 1.0,
            to: f64::INFINITY,
            living_in_ring_fraction: f64::NAN,
            living_min_pairwise: None,
        };
        let json = serde_json::to_string(&w).unwrap();
        assert!(json.contains("\"to\":null"), "{json}");
        let back: Window = serde_json::from_str(&json).unwrap();
        assert_eq!(back.from, 1.0);
        assert!(back.to.is_nan() && back.living_in_ring_fraction.is_nan());
        assert!(serde_json::from_str::<Window>(
            r#"{"from":"x","to":1,"living_in_ring_fraction":0,"living_min_pairwise":null}"#
        )
        .is_err());
    }
}

/// What one host's agent carried (`bridge/<host>.json`, and the summary's `hosts`).
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct BridgeReport {
    pub host: String,
    /// Zenoh puts: one bundle per wake-up and peer host, however many messages it holds.
    pub bundles_sent: u64,
    /// Of those, the puts made on the agent's own thread rather than by a courier (every put
    /// of a host that has none; docs/hosts.md, "A frozen peer").
    #[serde(default)]
    pub bundles_put_here: u64,
    pub links: Vec<BridgeLink>,
    /// When each peer's agent appeared and when its link closed, from Zenoh's liveliness.
    pub link_events: Vec<LinkEvent>,
}

impl BridgeReport {
    /// The closings of links to peers, in order.
    pub fn links_closed(&self) -> impl Iterator<Item = &LinkEvent> {
        self.link_events.iter().filter(|e| !e.up)
    }
}

/// A peer agent appeared (`up`) or its link closed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct LinkEvent {
    pub peer: String,
    pub up: bool,
    /// Wall seconds after this agent started.
    pub at_s: f64,
    /// Simulated time, s: that of the newest frame this agent had carried then, either way
    /// (None: it had carried none yet, as when its peers first appear).
    #[serde(default)]
    pub t: Option<f64>,
}

/// One bridged service between this host and `peer`, one way.
#[derive(Debug, Clone, Serialize, Deserialize, JsonSchema)]
pub struct BridgeLink {
    /// The iceoryx2 service (`robot/3/cmd`, `leader/state`, `agent/rings`).
    pub service: String,
    /// `out` (this host's writer to `peer`) or `in` (from `peer`'s writer).
    pub direction: String,
    pub peer: String,
    #[serde(flatten)]
    pub counters: LinkCounters,
}

impl BridgeLink {
    pub fn of(service: String, direction: &str, peer: &str, counters: LinkCounters) -> Self {
        Self {
            service,
            direction: direction.into(),
            peer: peer.into(),
            counters,
        }
    }
}

impl LinkCounters {
    /// Messages the checks refused, for whatever reason (not those dropped while cut).
    pub fn refused(&self) -> u64 {
        self.dropped_size
            + self.dropped_version
            + self.dropped_nan
            + self.dropped_unknown_robot
            + self.dropped_foreign
    }
}

/// Messages forwarded, and those refused by reason (docs/hosts.md, "The checks").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct LinkCounters {
    pub forwarded: u64,
    pub dropped_size: u64,
    pub dropped_version: u64,
    pub dropped_nan: u64,
    pub dropped_unknown_robot: u64,
    pub dropped_foreign: u64,
    /// Dropped by the first host's agent while the link was cut (a `partition` of the host).
    pub dropped_cut: u64,
    /// Bundles a realtime agent dropped because the peer was not taking them: its queue of
    /// bundles waiting for the link was full (docs/hosts.md, "A frozen peer").
    #[serde(default)]
    pub dropped_full: u64,
}
