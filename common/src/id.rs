//! Who a process of the fleet is: one name for each, spelled one way everywhere (process names,
//! fault targets, log files, doorbells, `pids.json`, `summary.json`).

use std::fmt;
use std::str::FromStr;

/// A process of a fleet. Robots are numbered as the paper numbers them: the leader is robot 0,
/// followers 1 … N.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ProcessId {
    Plant,
    Tracker,
    Leader,
    /// Follower i, i ≥ 1.
    Follower(usize),
}

impl ProcessId {
    /// Robot `id`'s process: the leader for 0, follower `id` otherwise.
    pub fn robot(id: usize) -> ProcessId {
        if id == 0 {
            ProcessId::Leader
        } else {
            ProcessId::Follower(id)
        }
    }

    /// The robot this process is (0 the leader), if it is one.
    pub fn robot_id(self) -> Option<usize> {
        match self {
            ProcessId::Leader => Some(0),
            ProcessId::Follower(i) => Some(i),
            ProcessId::Plant | ProcessId::Tracker => None,
        }
    }

    /// Its index among the station's members (and its ready id): plant 0, tracker 1, robot
    /// `r` at `2 + r`.
    pub fn member_index(self) -> usize {
        match self {
            ProcessId::Plant => 0,
            ProcessId::Tracker => 1,
            ProcessId::Leader => 2,
            ProcessId::Follower(i) => 2 + i,
        }
    }

    /// The process of member index `i`.
    pub fn of_member_index(i: usize) -> ProcessId {
        match i {
            0 => ProcessId::Plant,
            1 => ProcessId::Tracker,
            r => ProcessId::robot(r - 2),
        }
    }

    /// Whether this process exists in a fleet of `followers` followers.
    pub fn in_fleet(self, followers: usize) -> bool {
        match self {
            ProcessId::Follower(i) => (1..=followers).contains(&i),
            _ => true,
        }
    }
}

impl fmt::Display for ProcessId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ProcessId::Plant => f.write_str("plant"),
            ProcessId::Tracker => f.write_str("tracker"),
            ProcessId::Leader => f.write_str("leader"),
            ProcessId::Follower(i) => write!(f, "follower-{i}"),
        }
    }
}

/// A name that is not `plant`, `tracker`, `leader` or `follower-<i>` (i ≥ 1, written without a
/// sign or leading zeros).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("\"{0}\" is not a process name (plant, tracker, leader or follower-<i>)")]
pub struct NotAProcess(pub String);

impl FromStr for ProcessId {
    type Err = NotAProcess;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "plant" => Ok(ProcessId::Plant),
            "tracker" => Ok(ProcessId::Tracker),
            "leader" => Ok(ProcessId::Leader),
            _ => s
                .strip_prefix("follower-")
                // One spelling per follower: "follower-01" or "follower-+1" would name follower 1
                // twice in a fault list or a log folder.
                .filter(|i| i.bytes().all(|b| b.is_ascii_digit()) && !i.starts_with('0'))
                .and_then(|i| i.parse::<usize>().ok())
                .map(ProcessId::Follower)
                .ok_or_else(|| NotAProcess(s.to_string())),
        }
    }
}

impl serde::Serialize for ProcessId {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for ProcessId {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = <std::borrow::Cow<'de, str>>::deserialize(d)?;
        s.parse().map_err(serde::de::Error::custom)
    }
}

/// As serde writes it: a string, one spelling per process.
impl schemars::JsonSchema for ProcessId {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "ProcessId".into()
    }

    fn schema_id() -> std::borrow::Cow<'static, str> {
        "common::id::ProcessId".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "type": "string",
            "description": "A process of the fleet: plant, tracker, leader or follower-<i> (i ≥ 1).",
            "pattern": PATTERN,
        })
    }
}

/// Every spelling `FromStr` takes, and no other.
pub const PATTERN: &str = "^(plant|tracker|leader|follower-[1-9][0-9]*)$";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_process_reads_back_as_itself() {
        for p in [
            ProcessId::Plant,
            ProcessId::Tracker,
            ProcessId::Leader,
            ProcessId::Follower(1),
            ProcessId::Follower(100),
        ] {
            assert_eq!(p.to_string().parse::<ProcessId>(), Ok(p));
        }
        assert_eq!(ProcessId::Follower(7).to_string(), "follower-7");
    }

    #[test]
    fn other_spellings_are_refused() {
        for s in [
            "follower-0",
            "follower-01",
            "follower-+1",
            "follower-",
            "follower-1 ",
            "Leader",
            "follower",
            "",
        ] {
            assert_eq!(s.parse::<ProcessId>(), Err(NotAProcess(s.into())), "{s:?}");
        }
    }

    #[test]
    fn robots_are_numbered_as_the_paper_does() {
        assert_eq!(ProcessId::robot(0), ProcessId::Leader);
        assert_eq!(ProcessId::robot(3), ProcessId::Follower(3));
        assert_eq!(ProcessId::Follower(3).robot_id(), Some(3));
        assert_eq!(ProcessId::Leader.robot_id(), Some(0));
        assert_eq!(ProcessId::Tracker.robot_id(), None);
        assert!(ProcessId::Follower(3).in_fleet(3));
        assert!(!ProcessId::Follower(4).in_fleet(3));
        assert!(ProcessId::Plant.in_fleet(0));
    }
}
