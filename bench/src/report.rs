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
    /// The bare timer loop at the plant's rate, on the plant's CPU, run beside the fleet and
    /// cut to the plant's ticks: the same seconds, the same machine.
    pub timer: TimerReport,
    /// The same loop on its own after the fleet, for the baselines' seconds.
    #[serde(default)]
    pub timer_apart: Option<TimerReport>,
    /// The fleet's deadline misses over the timer loop's (NaN when the loop missed none).
    #[serde(deserialize_with = "nan")]
    pub deadline_misses_over_timer: f64,
    /// The goal: the fleet missed no more than [`crate::DEADLINE_MISSES_GOAL`] times as many ticks as
    /// the loop beside it (none, when the loop missed none).
    #[serde(default)]
    pub deadline_misses_goal_met: bool,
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
    /// `--hosts` > 1: bare Zenoh 1 → hosts − 1 beside the fleet, cut to the plant's ticks.
    pub zenoh: Option<ZenohBaseline>,
    /// The same on its own after the fleet, for the baselines' seconds.
    #[serde(default)]
    pub zenoh_apart: Option<ZenohBaseline>,
    /// `--hosts` > 1: what a bridged `leader_to_follower` would take if the bridge cost
    /// nothing but the bare hops it is made of.
    #[serde(default)]
    pub free_bridge: Option<FreeBridge>,
}

/// A bridged `leader_to_follower` is three hops in a row, each with a bare baseline in the
/// same invocation: the leader's sample to its host's agent (the floor, a hand-off 1 → 1), the
/// agent's put to the shelf (bare Zenoh beside the fleet), and the shelf's agent's delivery to
/// its followers (iceoryx2 1 → N). Their p50s added are the median of a bridge that did no
/// work of its own; p99s are not added, since the p99 of a sum is not the sum of the p99s.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FreeBridge {
    #[serde(deserialize_with = "nan")]
    pub p50_us: f64,
    /// `p50_us` over bare Zenoh's p50: the least a bridged hop's p50 can be over Zenoh's.
    #[serde(deserialize_with = "nan")]
    pub over_zenoh_p50: f64,
    /// The bridged `leader_to_follower` p50 over `p50_us`: what the bridge's own work costs.
    #[serde(deserialize_with = "nan")]
    pub bridged_over_free_p50: f64,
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

/// Every tick of the bare timer loop (`timer-ticks.json`): tick k's deadline is
/// `first_deadline_ns + k × period_ns`, and it woke `lateness_ns[k]` after it. Beside the
/// fleet, the bench keeps only the ticks within the plant's own.
#[derive(Debug, Clone, Serialize, Deserialize, Default)]
pub struct TimerTicks {
    pub first_deadline_ns: u64,
    pub period_ns: u64,
    pub lateness_ns: Vec<u64>,
    pub sched_fifo: bool,
}

impl TimerTicks {
    pub fn load(path: &Path) -> Result<Self, RunError> {
        load(path)
    }

    /// The ticks whose deadline is in `[from_ns, from_ns + ticks × period)`, as a report; a
    /// loop that did not cover all of the window reports the ticks it did.
    pub fn within(&self, from_ns: u64, ticks: u64) -> Result<TimerReport, RunError> {
        let p = self.period_ns.max(1);
        let skip = from_ns.saturating_sub(self.first_deadline_ns).div_ceil(p);
        let end = from_ns.saturating_add(ticks.saturating_mul(p));
        let kept = self
            .lateness_ns
            .iter()
            .enumerate()
            .skip(usize::try_from(skip).unwrap_or(usize::MAX))
            .take_while(|(k, _)| self.first_deadline_ns + *k as u64 * p < end)
            .map(|(_, &late)| late);
        let mut h = common::latency::new_histogram().map_err(|source| RunError::Histogram {
            what: "the timer's lateness",
            source,
        })?;
        let mut misses = 0;
        for late in kept {
            let _ = h.record(late.max(1));
            misses += u64::from(late > p);
        }
        Ok(TimerReport {
            ticks: h.len(),
            deadline_misses: misses,
            tick_lateness: Percentiles::of(&h),
            sched_fifo: self.sched_fifo,
        })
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_timer_window_keeps_the_ticks_due_within_it() {
        // Deadlines 1000, 1010, … 1040 ns; a 10 ns period, so 30 ns late is a miss.
        let t = TimerTicks {
            first_deadline_ns: 1000,
            period_ns: 10,
            lateness_ns: vec![100, 2, 30, 4, 500],
            sched_fifo: true,
        };
        // [1015, 1035): the ticks due at 1020 and 1030.
        let r = t.within(1015, 2).expect("window");
        assert_eq!((r.ticks, r.deadline_misses), (2, 1));
        assert_eq!(r.tick_lateness.max_us, 0.030);
        assert!(r.sched_fifo);
        // A window past the loop's last tick keeps what the loop covered.
        assert_eq!(t.within(1030, 10).expect("window").ticks, 2);
        let all = t.within(1000, 5).expect("window");
        assert_eq!((all.ticks, all.deadline_misses), (5, 3));
    }
}
