//! The benchmark's reports, typed on both sides: `bench.json`, `sweep.json` and the timer
//! loop's `timer.json` (docs/benchmark.md, "bench.json").
//!
//! A ratio over nothing measured is NaN, which serde_json writes as `null`; the ratios read it
//! back as NaN, so that a report always reads back as it was written.

use common::latency::Percentiles;
use common::process::RunError;
use serde::{Deserialize, Deserializer, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// `bench.json`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BenchReport {
    pub config: BenchConfig,
    /// The fleet's hops, as in every run's summary.
    pub hops: BTreeMap<String, Percentiles>,
    /// A two-process hand-off with the fleet's wake mechanism and placement, in this run.
    pub floor: Percentiles,
    /// Every hop over the floor: `<hop>_p50` and `<hop>_p99`.
    #[serde(deserialize_with = "nan_map")]
    pub over_floor: BTreeMap<String, f64>,
    /// The bare timer loop at the plant's rate, on the plant's CPU, for as long as the fleet.
    pub timer: TimerReport,
    /// The fleet's deadline misses over the timer loop's (NaN when the loop missed none).
    #[serde(deserialize_with = "nan")]
    pub deadline_misses_over_timer: f64,
    /// leader_to_follower p50 against dora-rs's (a reference figure, see `DORA_*`).
    pub dora: DoraComparison,
    /// Per transport: both fan-outs together, then each alone.
    pub baselines: BTreeMap<String, Baseline>,
    /// Ratios of p50 and p99, measured side by side in this invocation.
    #[serde(deserialize_with = "nan_map")]
    pub ratios: BTreeMap<String, f64>,
    pub processes: Vec<ProcessFigures>,
    pub deadline_misses: u64,
    pub ticks: u64,
    pub tick_lateness: Option<Percentiles>,
    pub fleet_run_dir: String,
    /// `--hosts` > 1: bare Zenoh 1 → hosts − 1 in this invocation.
    pub zenoh: Option<ZenohBaseline>,
}

/// Bare Zenoh pub-sub, one publisher session to one session per other host, over TCP on
/// 127.0.0.1, at the camera's rate: the baseline of a bridged hop.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ZenohBaseline {
    pub receivers: usize,
    /// Messages published; each goes to every receiver.
    pub sent: u64,
    /// Messages that reached no receiver before the measurement ended.
    pub lost: u64,
    pub latency: Percentiles,
}

impl BenchReport {
    pub fn load(path: &Path) -> Result<Self, RunError> {
        load(path)
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct BenchConfig {
    pub followers: usize,
    pub duration_s: f64,
    pub baseline_duration_s: f64,
    pub plant_hz: u32,
    pub camera_hz: u32,
    pub wait: String,
    pub spin_us: Option<u32>,
    /// The placement every process of the bench ran with.
    pub layout: String,
    pub cpus: String,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DoraComparison {
    /// NaN when the fleet recorded no leader_to_follower hop.
    #[serde(deserialize_with = "nan")]
    pub leader_to_follower_p50_us: f64,
    pub dora_p50_free_us: f64,
    pub dora_p50_one_vcpu_us: f64,
    /// How many times below dora's figures the fleet's hop is.
    #[serde(deserialize_with = "nan")]
    pub times_below_free: f64,
    #[serde(deserialize_with = "nan")]
    pub times_below_one_vcpu: f64,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Baseline {
    /// The two fan-outs of the fleet's small messages together (1 → N and N → 1).
    #[serde(flatten)]
    pub all: Percentiles,
    pub one_to_many: Percentiles,
    pub many_to_one: Percentiles,
    /// `plant/state`-sized messages (N + 1 robots), one to one at the plant's rate.
    pub plant_state: Percentiles,
    pub plant_state_bytes: usize,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProcessFigures {
    pub name: String,
    pub cpu_percent: f64,
    pub peak_rss_kib: u64,
    #[serde(default)]
    pub cpus: String,
    #[serde(default)]
    pub wakeups_per_frame: f64,
}

impl From<&common::report::ProcessUsage> for ProcessFigures {
    fn from(u: &common::report::ProcessUsage) -> Self {
        ProcessFigures {
            name: u.name.clone(),
            cpu_percent: u.cpu_percent,
            peak_rss_kib: u.peak_rss_kib,
            cpus: u.cpus.clone(),
            wakeups_per_frame: u.wakeups_per_frame,
        }
    }
}

/// What the bare timer loop measured (`timer.json`, written by its peer process).
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct TimerReport {
    pub ticks: u64,
    pub deadline_misses: u64,
    pub tick_lateness: Percentiles,
    /// It ran SCHED_FIFO, as the realtime plant does where permitted.
    pub sched_fifo: bool,
}

impl TimerReport {
    pub fn load(path: &Path) -> Result<Self, RunError> {
        load(path)
    }
}

/// `sweep.json`: the fleet sizes measured so far and the `bench.json` of each.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SweepReport {
    pub sizes: Vec<usize>,
    pub runs: Vec<BenchReport>,
}

impl SweepReport {
    pub fn load(path: &Path) -> Result<Self, RunError> {
        load(path)
    }
}

/// Writes `report` to `path` as the benchmark's other tools read it: pretty JSON.
pub fn write<T: Serialize>(report: &T, path: &Path) -> Result<(), RunError> {
    let name = path.display().to_string();
    let json = serde_json::to_string_pretty(report).map_err(RunError::json(name.clone()))?;
    std::fs::write(path, json).map_err(RunError::io(format!("writing {name}")))
}

fn load<T: for<'de> Deserialize<'de>>(path: &Path) -> Result<T, RunError> {
    let name = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(RunError::io(format!("reading {name}")))?;
    serde_json::from_str(&text).map_err(RunError::json(name))
}

fn nan<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

fn nan_map<'de, D: Deserializer<'de>>(d: D) -> Result<BTreeMap<String, f64>, D::Error> {
    let m = BTreeMap::<String, Option<f64>>::deserialize(d)?;
    Ok(m.into_iter()
        .map(|(k, v)| (k, v.unwrap_or(f64::NAN)))
        .collect())
}
