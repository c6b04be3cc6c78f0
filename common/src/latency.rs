//! Per-hop latency: every message carries its CLOCK_MONOTONIC publish stamp; each receiver
//! records now − stamp into an HDR histogram per hop, writes it to `RUN_DIR/latency/<process>.json`
//! when it exits, and the station merges them into the summary.

use crate::messages::monotonic_ns;
use hdrhistogram::serialization::{Deserializer, Serializer, V2Serializer};
use hdrhistogram::Histogram;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The hops, in the order of a frame's life.
pub const HOPS: [&str; 5] = [
    "plant_to_tracker",
    "tracker_to_robot",
    "leader_to_follower",
    "robot_to_plant",
    "sensor_to_actuation",
];

/// In a fleet over hosts, a hop's messages that crossed hosts through the agents are recorded
/// as `<hop>.bridged`; the merge then gives `<hop>` (all), `<hop>.local` and `<hop>.bridged`.
pub const BRIDGED: &str = ".bridged";
pub const LOCAL: &str = ".local";

/// The name hop `hop` is recorded under: its own, or its bridged one when the message crossed
/// hosts.
pub fn across(hop: &'static str, bridged: bool) -> &'static str {
    if !bridged {
        return hop;
    }
    match hop {
        "tracker_to_robot" => "tracker_to_robot.bridged",
        "leader_to_follower" => "leader_to_follower.bridged",
        "robot_to_plant" => "robot_to_plant.bridged",
        "sensor_to_actuation" => "sensor_to_actuation.bridged",
        other => other,
    }
}

#[derive(Debug, Clone, Serialize, Deserialize, Default, PartialEq, schemars::JsonSchema)]
#[serde(default)]
pub struct Percentiles {
    pub count: u64,
    pub p50_us: f64,
    pub p90_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

impl Percentiles {
    pub fn of(h: &Histogram<u64>) -> Self {
        let us = |ns: u64| ns as f64 / 1000.0;
        Percentiles {
            count: h.len(),
            p50_us: us(h.value_at_quantile(0.5)),
            p90_us: us(h.value_at_quantile(0.9)),
            p99_us: us(h.value_at_quantile(0.99)),
            p999_us: us(h.value_at_quantile(0.999)),
            max_us: us(h.max()),
        }
    }
}

/// A latency histogram as every report keeps one: 1 ns … 60 s, 3 significant digits.
pub fn new_histogram() -> Result<Histogram<u64>, hdrhistogram::CreationError> {
    Histogram::new_with_bounds(1, 60_000_000_000, 3)
}

fn histogram() -> Option<Histogram<u64>> {
    new_histogram().ok()
}

#[derive(Default)]
pub struct HopRecorder {
    /// A process records one to three hops: a short list beats a map on the hot path.
    hops: Vec<(&'static str, Histogram<u64>)>,
    /// The hops whose messages this process reads from another host (a follower off the
    /// tracker's host reads its pose across, and off the leader's its broadcast).
    bridged: Vec<&'static str>,
}

impl HopRecorder {
    /// A recorder for a process whose hops `bridged` cross hosts.
    pub fn bridged(bridged: &[&'static str]) -> Self {
        HopRecorder {
            hops: vec![],
            bridged: bridged.to_vec(),
        }
    }

    /// Records the age of a message stamped `stamp_ns`; a missing or future stamp is ignored.
    pub fn record(&mut self, hop: &'static str, stamp_ns: u64) {
        self.record_at(hop, stamp_ns, monotonic_ns());
    }

    /// As `record`, with the reading time given (one clock read for a batch of messages).
    pub fn record_at(&mut self, hop: &'static str, stamp_ns: u64, now: u64) {
        if stamp_ns == 0 || stamp_ns > now {
            return;
        }
        let hop = across(hop, self.bridged.contains(&hop));
        let at = match self
            .hops
            .iter()
            .position(|(name, _)| std::ptr::eq(*name, hop) || *name == hop)
        {
            Some(at) => at,
            None => match histogram() {
                Some(h) => {
                    self.hops.push((hop, h));
                    self.hops.len() - 1
                }
                None => return,
            },
        };
        self.hops[at].1.saturating_record((now - stamp_ns).max(1));
    }

    /// Writes `RUN_DIR/latency/<process>.json`: each hop's histogram, V2-serialised, in hex.
    pub fn write(&self, run_dir: &Path, process: &str) -> std::io::Result<()> {
        let dir = run_dir.join("latency");
        std::fs::create_dir_all(&dir)?;
        let mut out = BTreeMap::new();
        for (hop, h) in &self.hops {
            let mut bytes = Vec::new();
            if V2Serializer::new().serialize(h, &mut bytes).is_ok() {
                out.insert(
                    hop.to_string(),
                    bytes.iter().map(|b| format!("{b:02x}")).collect::<String>(),
                );
            }
        }
        let json = serde_json::to_string(&out).map_err(std::io::Error::other)?;
        std::fs::write(dir.join(format!("{process}.json")), json)
    }
}

fn unhex(s: &str) -> Option<Vec<u8>> {
    if !s.len().is_multiple_of(2) {
        return None;
    }
    (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(s.get(i..i + 2)?, 16).ok())
        .collect()
}

/// Merges every process's histograms of a run, hop by hop.
pub fn merge(run_dir: &Path) -> BTreeMap<String, Percentiles> {
    merged_histograms(run_dir)
        .iter()
        .map(|(k, h)| (k.clone(), Percentiles::of(h)))
        .collect()
}

/// The percentiles of several hops' histograms taken together.
pub fn combined<'a>(hists: impl IntoIterator<Item = &'a Histogram<u64>>) -> Percentiles {
    let mut all = match histogram() {
        Some(h) => h,
        None => return Percentiles::default(),
    };
    for h in hists {
        let _ = all.add(h);
    }
    Percentiles::of(&all)
}

/// Every process's histograms of a run, merged hop by hop (values in ns); unreadable files are
/// skipped, as in the summary.
pub fn merged_histograms(run_dir: &Path) -> BTreeMap<String, Histogram<u64>> {
    let mut merged: BTreeMap<String, Histogram<u64>> = BTreeMap::new();
    let Ok(rd) = std::fs::read_dir(run_dir.join("latency")) else {
        return merged;
    };
    for e in rd.flatten() {
        let Ok(text) = std::fs::read_to_string(e.path()) else {
            continue;
        };
        let Ok(map) = serde_json::from_str::<BTreeMap<String, String>>(&text) else {
            continue;
        };
        for (hop, hex) in map {
            let Some(bytes) = unhex(&hex) else { continue };
            let Ok(h) = Deserializer::new().deserialize::<u64, _>(&mut bytes.as_slice()) else {
                continue;
            };
            add_into(&mut merged, hop, &h);
        }
    }
    split_bridged(merged)
}

fn add_into(merged: &mut BTreeMap<String, Histogram<u64>>, hop: String, h: &Histogram<u64>) {
    match merged.get_mut(&hop) {
        Some(m) => {
            let _ = m.add(h);
        }
        None => {
            merged.insert(hop, h.clone());
        }
    }
}

/// A hop with bridged messages: `<hop>` becomes all of them, and what was recorded under it
/// alone `<hop>.local`.
fn split_bridged(mut merged: BTreeMap<String, Histogram<u64>>) -> BTreeMap<String, Histogram<u64>> {
    let bridged: Vec<(String, Histogram<u64>)> = merged
        .iter()
        .filter_map(|(k, h)| Some((k.strip_suffix(BRIDGED)?.to_string(), h.clone())))
        .collect();
    for (hop, h) in bridged {
        if let Some(local) = merged.get(&hop).cloned() {
            merged.insert(format!("{hop}{LOCAL}"), local);
        }
        add_into(&mut merged, hop, &h);
    }
    merged
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histograms_round_trip_through_files_and_merge() {
        let dir = std::env::temp_dir().join(format!("rl-latency-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let now = monotonic_ns();
        let mut a = HopRecorder::default();
        a.record("robot_to_plant", now - 10_000);
        a.record("robot_to_plant", now - 20_000);
        a.record("robot_to_plant", 0);
        a.record("robot_to_plant", now + 1_000_000_000);
        let mut b = HopRecorder::default();
        b.record("robot_to_plant", now - 30_000);
        b.record("plant_to_tracker", now - 5_000);
        a.write(&dir, "a").expect("write a");
        b.write(&dir, "b").expect("write b");
        let m = merge(&dir);
        assert_eq!(
            m["robot_to_plant"].count, 3,
            "zero and future stamps are ignored"
        );
        assert!(m["robot_to_plant"].max_us >= 30.0);
        assert_eq!(m["plant_to_tracker"].count, 1);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn bridged_messages_are_told_from_local_ones_and_counted_in_the_hop() {
        let dir = std::env::temp_dir().join(format!("rl-lat-bridged-{}", std::process::id()));
        let now = 1_000_000_000;
        // A follower on another host: 200 µs; one on the tracker's host: 10 µs, twice.
        let mut remote = HopRecorder::bridged(&["tracker_to_robot"]);
        remote.record_at("tracker_to_robot", now - 200_000, now);
        let mut local = HopRecorder::bridged(&["leader_to_follower"]);
        local.record_at("tracker_to_robot", now - 10_000, now);
        local.record_at("tracker_to_robot", now - 10_000, now);
        // The plant: one command bridged, the leader's not.
        let mut plant = HopRecorder::default();
        plant.record_at(across("robot_to_plant", true), now - 300_000, now);
        plant.record_at(across("robot_to_plant", false), now - 5_000, now);
        plant.record_at(across("plant_to_tracker", true), now - 5_000, now);
        for (r, name) in [
            (&remote, "follower-1"),
            (&local, "follower-2"),
            (&plant, "plant"),
        ] {
            r.write(&dir, name).expect("write");
        }
        let m = merge(&dir);
        let count = |k: &str| m.get(k).map(|p| p.count);
        assert_eq!(count("tracker_to_robot"), Some(3));
        assert_eq!(count("tracker_to_robot.local"), Some(2));
        assert_eq!(count("tracker_to_robot.bridged"), Some(1));
        assert!((m["tracker_to_robot.bridged"].p50_us - 200.0).abs() < 1.0);
        assert!((m["tracker_to_robot.local"].max_us - 10.0).abs() < 0.1);
        assert_eq!(count("robot_to_plant"), Some(2));
        assert_eq!(count("robot_to_plant.bridged"), Some(1));
        // A hop that never crosses hosts keeps its one name.
        assert_eq!(count("plant_to_tracker"), Some(1));
        assert_eq!(count("plant_to_tracker.bridged"), None);
        assert_eq!(count("plant_to_tracker.local"), None);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
