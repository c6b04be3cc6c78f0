//! Scenario files (docs/scenario.md), in two stages: a raw serde model that refuses
//! unknown keys, then a validated, resolved `Scenario` that every process uses.
//!
//! Each section of the raw model resolves itself (`RawClock::resolve`, `RawPlant::resolve`, …);
//! `Scenario::from_raw` calls them in the file's order. Every default is defined once, in
//! [`defaults`]; a test checks docs/scenario.md's table of defaults against it.

use crate::control::{Barrier, CurveSpec, FollowerGains, LeaderGains, Ring};
use crate::id::ProcessId;
pub use crate::ipc::WaitStrategy;
use crate::placement::{Cpus, Layout, Placement};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    #[error("cannot read scenario {path}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("scenario {path} is not valid TOML for ringleader: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("{field} {message}")]
    Invalid { field: String, message: String },
}

fn invalid(field: impl Into<String>, message: impl Into<String>) -> ScenarioError {
    ScenarioError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

/// Every default of a scenario field, defined once. `Scenario::from_raw` takes its defaults from
/// here, and the test `the_documented_defaults_are_the_code_s` checks the table "Fields and
/// defaults" of docs/scenario.md against these constants.
pub mod defaults {
    use super::{ClockMode, CurveKind, RawBox, VelocityMode, WaitStrategy};
    use crate::placement::Placement;

    pub const NAME: &str = "scenario";
    pub const DURATION: f64 = 60.0;
    pub const SEED: u64 = 1;

    pub const CLOCK_MODE: ClockMode = ClockMode::Lockstep;
    pub const SPEED: f64 = 1.0;
    pub const LOCKSTEP_TIMEOUT: f64 = 2.0;

    pub const PLANT_RATE_HZ: f64 = 1000.0;
    pub const COMMAND_TIMEOUT: f64 = 0.2;
    pub const BRAKE: f64 = 5.0;

    // tracker.rate_hz defaults to plant.rate_hz.
    pub const LATENCY: f64 = 0.0;
    pub const NOISE_STD: f64 = 0.0;
    pub const DROPOUT: f64 = 0.0;
    pub const VELOCITY: VelocityMode = VelocityMode::Ideal;

    pub const CURVE_KIND: CurveKind = CurveKind::Circle;
    pub const CURVE_CENTER: [f64; 2] = [0.0, 0.0];
    pub const CURVE_RADIUS: f64 = 200.0;

    pub const LEADER_K: f64 = 5e-5;
    pub const LEADER_B: f64 = 5.0;
    pub const LEADER_OMEGA: f64 = 20.0;
    pub const LEADER_START: [f64; 2] = [5.0, 3.0];

    pub const FOLLOWER_COUNT: i64 = 8;
    pub const FOLLOWER_K1: f64 = 6.0;
    pub const FOLLOWER_K2: f64 = 6.0;
    pub const FOLLOWER_B: f64 = 2.0;
    pub const FOLLOWER_OMEGA: f64 = 100.0;
    pub const FOLLOWER_CENTRIPETAL: f64 = 0.0;
    pub const START_BOX: RawBox = RawBox {
        min: [-150.0, -150.0],
        max: [150.0, 150.0],
    };
    pub const LEADER_TIMEOUT: f64 = 0.5;

    pub const R_OUTER: f64 = 60.0;
    pub const R_INNER: f64 = 20.0;

    pub const AVOIDANCE_K: f64 = 20.0;
    pub const SENSING_RANGE: f64 = 25.0;
    pub const SAFE_DISTANCE: f64 = 10.0;

    pub const TRAJECTORY_INTERVAL: f64 = 0.1;
    pub const MCAP: bool = false;

    /// `summary.settle_after` defaults to `duration / SETTLE_AFTER_DIVISOR`.
    pub const SETTLE_AFTER_DIVISOR: f64 = 2.0;

    /// Doorbell, no spin; `hybrid` spins `WaitStrategy::DEFAULT_SPIN_US` unless told.
    pub const WAIT: WaitStrategy = WaitStrategy::DEFAULT;

    pub const PLACEMENT: Placement = Placement::default_for_all();

    /// Without `[[hosts]]`, one host of this name runs the whole fleet and the station.
    pub const HOST_NAME: &str = "local";
}

/// A number for every follower, or one per follower.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PerFollower {
    One(f64),
    Each(Vec<f64>),
}

/// An enumeration a scenario spells as one word per value (`clock.mode = "lockstep"`).
pub trait Keyword: Copy + std::str::FromStr<Err = String> {
    fn word(self) -> &'static str;
}

/// A keyword field of the raw model (`clock.mode`, `ipc.wait`, …): the value its word names, or
/// the word and why it names none. The refusal waits for validation, which names the field
/// (`clock.mode unknown clock mode "fast", …`): serde's own would name the key without its section.
#[derive(Debug, Clone, PartialEq)]
pub enum RawWord<T> {
    Known(T),
    Unknown { word: String, error: String },
}

impl<T: Keyword> RawWord<T> {
    fn resolve(&self, field: &str) -> Result<T, ScenarioError> {
        match self {
            RawWord::Known(t) => Ok(*t),
            RawWord::Unknown { error, .. } => Err(invalid(field, error.clone())),
        }
    }
}

impl<'de, T: Keyword> Deserialize<'de> for RawWord<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let word = String::deserialize(d)?;
        Ok(match word.parse() {
            Ok(t) => RawWord::Known(t),
            Err(error) => RawWord::Unknown { word, error },
        })
    }
}

impl<T: Keyword> Serialize for RawWord<T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            RawWord::Known(t) => s.serialize_str(t.word()),
            RawWord::Unknown { word, .. } => s.serialize_str(word),
        }
    }
}

/// The value of an optional keyword field: the file's, or `default` when it has none.
fn keyword<T: Keyword>(
    value: &Option<RawWord<T>>,
    field: &str,
    default: T,
) -> Result<T, ScenarioError> {
    value.as_ref().map_or(Ok(default), |w| w.resolve(field))
}

/// `unknown clock mode "fast", expected "lockstep" or "realtime"`.
fn unknown_word(what: &str, word: &str, expected: &[&str]) -> String {
    let quoted: Vec<String> = expected.iter().map(|w| format!("\"{w}\"")).collect();
    let list = match quoted.split_last() {
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
        None => String::new(),
    };
    format!("unknown {what} \"{word}\", expected {list}")
}

/// An enumeration with one spelling per value, in one table: the enum, `as_str`, `FromStr`
/// (refusing any other word with the accepted ones), `Display` and `Keyword`.
macro_rules! keyword_enum {
    (
        $(#[$meta:meta])*
        pub enum $ty:ident ($what:literal) {
            $($(#[$vmeta:meta])* $variant:ident = $word:literal,)+
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq)]
        pub enum $ty {
            $($(#[$vmeta])* $variant,)+
        }

        impl $ty {
            pub const ALL: &'static [$ty] = &[$($ty::$variant),+];

            pub fn as_str(self) -> &'static str {
                match self {
                    $($ty::$variant => $word,)+
                }
            }
        }

        impl std::str::FromStr for $ty {
            type Err = String;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                Self::ALL
                    .iter()
                    .copied()
                    .find(|v| v.as_str() == s)
                    .ok_or_else(|| unknown_word($what, s, &[$($word),+]))
            }
        }

        impl std::fmt::Display for $ty {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.as_str())
            }
        }

        impl Keyword for $ty {
            fn word(self) -> &'static str {
                self.as_str()
            }
        }
    };
}

keyword_enum! {
    pub enum ClockMode ("clock mode") {
        Lockstep = "lockstep",
        Realtime = "realtime",
    }
}

keyword_enum! {
    pub enum VelocityMode ("mode") {
        /// The true velocity, as if the camera measured it perfectly.
        Ideal = "ideal",
        /// Differences of consecutive measured positions, as a real camera.
        Difference = "difference",
    }
}

keyword_enum! {
    /// `curve.kind`: which `CurveSpec` the `[curve]` section describes.
    pub enum CurveKind ("curve") {
        Circle = "circle",
        Ellipse = "ellipse",
    }
}

keyword_enum! {
    pub enum FaultAction ("action") {
        Kill = "kill",
        Stop = "stop",
        Continue = "continue",
        Restart = "restart",
        /// Cuts a host's link to the others (`host:NAME` only).
        Partition = "partition",
        /// Restores a partitioned host's link (`host:NAME` only).
        Heal = "heal",
    }
}

impl FaultAction {
    /// Its code on `station/control` and `agent/control` (`messages::control_action`).
    pub fn control_code(self) -> u32 {
        use crate::messages::control_action as c;
        match self {
            FaultAction::Kill => c::KILL,
            FaultAction::Stop => c::STOP,
            FaultAction::Continue => c::CONTINUE,
            FaultAction::Restart => c::RESTART,
            FaultAction::Partition => c::PARTITION,
            FaultAction::Heal => c::HEAL,
        }
    }

    /// The action a control code names, if it names one.
    pub fn of_control_code(code: u32) -> Option<Self> {
        Self::ALL.iter().copied().find(|a| a.control_code() == code)
    }

    /// Whether it acts on a host rather than a process.
    pub fn is_link(self) -> bool {
        matches!(self, FaultAction::Partition | FaultAction::Heal)
    }
}

impl Keyword for WaitStrategy {
    fn word(self) -> &'static str {
        self.as_str()
    }
}

impl Keyword for Layout {
    fn word(self) -> &'static str {
        self.as_str()
    }
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawScenario {
    pub name: Option<String>,
    pub duration: Option<f64>,
    pub seed: Option<u64>,
    pub clock: Option<RawClock>,
    pub plant: Option<RawPlant>,
    pub tracker: Option<RawTracker>,
    pub curve: Option<RawCurve>,
    pub leader: Option<RawLeader>,
    pub followers: Option<RawFollowers>,
    pub region: Option<RawRegion>,
    pub avoidance: Option<RawAvoidance>,
    pub record: Option<RawRecord>,
    pub summary: Option<RawSummary>,
    pub ipc: Option<RawIpc>,
    pub placement: Option<RawPlacement>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub hosts: Vec<RawHost>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<RawFault>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawClock {
    pub mode: Option<RawWord<ClockMode>>,
    pub speed: Option<f64>,
    pub lockstep_timeout: Option<f64>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlant {
    pub rate_hz: Option<f64>,
    pub u_max: Option<f64>,
    pub v_max: Option<f64>,
    pub command_timeout: Option<f64>,
    pub brake: Option<f64>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawTracker {
    pub rate_hz: Option<f64>,
    pub latency: Option<f64>,
    pub noise_std: Option<f64>,
    pub dropout: Option<f64>,
    pub velocity: Option<RawWord<VelocityMode>>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCurve {
    pub kind: Option<RawWord<CurveKind>>,
    pub center: Option<[f64; 2]>,
    pub radius: Option<f64>,
    pub semi_axes: Option<[f64; 2]>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLeader {
    pub k: Option<f64>,
    pub b: Option<f64>,
    pub omega: Option<f64>,
    pub start: Option<[f64; 2]>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawBox {
    pub min: [f64; 2],
    pub max: [f64; 2],
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFollowers {
    pub count: Option<i64>,
    pub k1: Option<f64>,
    pub k2: Option<f64>,
    pub b: Option<PerFollower>,
    pub omega: Option<PerFollower>,
    pub centripetal: Option<PerFollower>,
    pub start_box: Option<RawBox>,
    pub start: Option<Vec<[f64; 2]>>,
    pub leader_timeout: Option<f64>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRegion {
    pub r_outer: Option<f64>,
    pub r_inner: Option<f64>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawAvoidance {
    pub k: Option<f64>,
    pub sensing_range: Option<f64>,
    pub safe_distance: Option<f64>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRecord {
    pub trajectory_interval: Option<f64>,
    pub mcap: Option<bool>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSummary {
    pub settle_after: Option<f64>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawIpc {
    pub wait: Option<RawWord<WaitStrategy>>,
    pub spin_us: Option<f64>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlacement {
    pub cpus: Option<RawCpus>,
    pub layout: Option<RawWord<Layout>>,
}

/// `"auto"` or a list of CPU numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RawCpus {
    Word(String),
    List(Vec<i64>),
}

impl RawCpus {
    fn of(cpus: &Cpus) -> RawCpus {
        match cpus {
            Cpus::Auto => RawCpus::Word("auto".into()),
            Cpus::List(l) => RawCpus::List(l.iter().map(|c| *c as i64).collect()),
        }
    }
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFault {
    pub at: f64,
    pub target: String,
    pub action: RawWord<FaultAction>,
}

/// One `[[hosts]]` entry: a machine and the processes it runs.
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawHost {
    pub name: String,
    pub processes: Vec<String>,
}

/// A machine of the fleet and every process it runs (in `ProcessId` order). The first host
/// also runs the station and every process no `[[hosts]]` entry lists.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Host {
    pub name: String,
    pub processes: Vec<ProcessId>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    pub at: f64,
    pub target: FaultTarget,
    pub action: FaultAction,
}

/// What a fault acts on: one process, or a host (by index in `hosts`) and all it runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultTarget {
    Process(ProcessId),
    Host(usize),
}

/// How a fault names a host: `host:NAME`.
pub const HOST_TARGET_PREFIX: &str = "host:";

#[derive(Debug, Clone, PartialEq)]
pub struct PlantSpec {
    pub rate_hz: u32,
    pub u_max: Option<f64>,
    pub v_max: Option<f64>,
    pub command_timeout: f64,
    pub brake: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct TrackerSpec {
    pub rate_hz: u32,
    pub latency: f64,
    pub noise_std: f64,
    pub dropout: f64,
    pub velocity: VelocityMode,
}

#[derive(Debug, Clone, PartialEq)]
pub struct FollowerSpec {
    pub gains: FollowerGains,
    pub start: [f64; 2],
}

/// What the plant, the tracker and the robots hold in place of the curve: nothing. Assumption 1:
/// the curve is the leader's alone, and the leader learns it from the station's `mission`, never
/// from a file. A process built on `FleetScenario` cannot name the curve (no field holds it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Withheld;

/// The scenario as every process but the station reads it (`fleet.resolved.toml`).
pub type FleetScenario = Scenario<Withheld>;

/// A validated scenario with every default and every seeded start resolved. The station's holds
/// the curve (`Scenario`); the one the fleet's processes read does not (`FleetScenario`).
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario<C = CurveSpec> {
    pub name: String,
    pub duration: f64,
    pub seed: u64,
    pub clock: ClockMode,
    pub speed: f64,
    /// Wall-clock seconds the lockstep plant waits for a controller before it treats it as dead
    /// for that tick.
    pub lockstep_timeout: f64,
    pub plant: PlantSpec,
    pub tracker: TrackerSpec,
    pub curve: C,
    pub leader: LeaderGains,
    pub leader_start: [f64; 2],
    pub followers: Vec<FollowerSpec>,
    /// Simulated seconds without a fresh leader broadcast after which followers brake in place.
    pub leader_timeout: f64,
    pub ring: Ring,
    pub barrier: Barrier,
    pub trajectory_interval: f64,
    /// Write `RUN_DIR/recording.mcap` (`[record] mcap = true` or `ringleader run --record`).
    pub record_mcap: bool,
    pub settle_after: f64,
    pub faults: Vec<Fault>,
    /// How every process of the run waits for its inputs.
    pub wait: WaitStrategy,
    /// Where the processes run.
    pub placement: Placement,
    /// The machines of the fleet, at least one; every process of the fleet is on exactly one.
    pub hosts: Vec<Host>,
}

/// Overrides from the command line, applied before validation.
#[derive(Debug, Clone, Default)]
pub struct Overrides {
    pub duration: Option<f64>,
    pub clock: Option<ClockMode>,
    pub speed: Option<f64>,
    /// `--record`: write the MCAP recording whatever the file says.
    pub record: bool,
    /// `--cpus`.
    pub cpus: Option<Vec<usize>>,
    /// `--placement`.
    pub layout: Option<Layout>,
}

fn finite(field: &str, x: f64) -> Result<f64, ScenarioError> {
    if x.is_finite() {
        Ok(x)
    } else {
        Err(invalid(field, format!("must be a finite number, got {x}")))
    }
}

fn positive(field: &str, x: f64) -> Result<f64, ScenarioError> {
    finite(field, x)?;
    if x > 0.0 {
        Ok(x)
    } else {
        Err(invalid(field, format!("must be positive, got {x}")))
    }
}

fn non_negative(field: &str, x: f64) -> Result<f64, ScenarioError> {
    finite(field, x)?;
    if x >= 0.0 {
        Ok(x)
    } else {
        Err(invalid(field, format!("must not be negative, got {x}")))
    }
}

fn finite2(field: &str, x: [f64; 2]) -> Result<[f64; 2], ScenarioError> {
    if x[0].is_finite() && x[1].is_finite() {
        Ok(x)
    } else {
        Err(invalid(
            field,
            format!("must be two finite numbers, got [{}, {}]", x[0], x[1]),
        ))
    }
}

fn rate(field: &str, x: f64) -> Result<u32, ScenarioError> {
    positive(field, x)?;
    if x.fract() != 0.0 || x > 1e7 {
        return Err(invalid(
            field,
            format!("must be a whole number of Hz up to 1e7, got {x}"),
        ));
    }
    Ok(x as u32)
}

/// The most plant ticks any time of a run may span. f64 holds every whole number up to 2^53
/// exactly, so tick times k·dt and tick counts derived from seconds stay exact, and sums of two
/// tick counts cannot overflow a u64. (`duration = 1e300` would otherwise saturate the tick
/// count at u64::MAX, and the run would never end.)
pub const MAX_TICKS: u64 = 1 << 53;

/// The longest wall-clock span, s, a process may be asked to wait or to pace a run over: it is
/// added to the monotonic clock (`Instant`, `Duration`), which must not overflow. About 31 years.
pub const MAX_WALL_SECONDS: f64 = 1e9;

/// The most followers a scenario may have.
pub const MAX_FOLLOWERS: i64 = 4096;

/// The longest spin, µs, `ipc.spin_us` may ask for.
const MAX_SPIN_US: f64 = 1_000_000.0;

/// A number for an error message: plain, or in exponent form when that is shorter to read.
fn show(x: f64) -> String {
    if x != 0.0 && !(1e-4..1e9).contains(&x.abs()) {
        format!("{x:e}")
    } else {
        format!("{x}")
    }
}

/// A time as a count of plant ticks (rounded), refused when the count does not fit a run.
fn tick_count(field: &str, seconds: f64, rate_hz: u32) -> Result<u64, ScenarioError> {
    let ticks = (seconds * rate_hz as f64).round();
    if ticks > MAX_TICKS as f64 {
        return Err(invalid(
            field,
            format!(
                "{} s is {ticks:e} plant ticks at plant.rate_hz = {rate_hz}, more than a run can count (2^53 = {MAX_TICKS})",
                show(seconds)
            ),
        ));
    }
    Ok(ticks as u64)
}

/// A time that must be a whole number of plant ticks.
fn whole_ticks(field: &str, seconds: f64, rate_hz: u32) -> Result<u64, ScenarioError> {
    tick_count(field, seconds, rate_hz)?;
    let ticks = seconds * rate_hz as f64;
    let rounded = ticks.round();
    if (ticks - rounded).abs() > 1e-6 * rounded.max(1.0) {
        return Err(invalid(
            field,
            format!(
                "{seconds} s is not a whole number of plant ticks at plant.rate_hz = {rate_hz}"
            ),
        ));
    }
    Ok(rounded as u64)
}

fn per_follower(
    field: &str,
    value: Option<&PerFollower>,
    default: f64,
    n: usize,
) -> Result<Vec<f64>, ScenarioError> {
    let values = match value {
        None => vec![default; n],
        Some(PerFollower::One(x)) => vec![*x; n],
        Some(PerFollower::Each(list)) => {
            if list.len() != n {
                return Err(invalid(
                    field,
                    format!(
                        "has {} values, expected {n} (followers.count) or a single number",
                        list.len()
                    ),
                ));
            }
            list.clone()
        }
    };
    for (i, x) in values.iter().enumerate() {
        finite(&format!("{field}[{i}]"), *x)?;
    }
    Ok(values)
}

/// `name`: it names the run folder.
fn resolve_name(name: Option<&str>) -> Result<String, ScenarioError> {
    let name = name.unwrap_or(defaults::NAME);
    if name.is_empty()
        || !name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
    {
        return Err(invalid(
            "name",
            format!("\"{name}\" must be non-empty and use only letters, digits, '-', '_' and '.'"),
        ));
    }
    Ok(name.to_string())
}

/// `[clock]`, resolved.
#[derive(Clone, Copy)]
struct Clock {
    mode: ClockMode,
    speed: f64,
    lockstep_timeout: f64,
}

impl RawClock {
    /// `[clock]` and its overrides (`--clock`, `--speed`).
    fn resolve(&self, ov: &Overrides) -> Result<Clock, ScenarioError> {
        let mode = match ov.clock {
            Some(m) => m,
            None => keyword(&self.mode, "clock.mode", defaults::CLOCK_MODE)?,
        };
        let speed = ov.speed.or(self.speed).unwrap_or(defaults::SPEED);
        let lockstep_timeout = self.lockstep_timeout.unwrap_or(defaults::LOCKSTEP_TIMEOUT);
        Ok(Clock {
            mode,
            speed: positive("clock.speed", speed)?,
            lockstep_timeout: positive("clock.lockstep_timeout", lockstep_timeout)?,
        })
    }
}

impl RawPlant {
    fn resolve(&self) -> Result<PlantSpec, ScenarioError> {
        let command_timeout = self.command_timeout.unwrap_or(defaults::COMMAND_TIMEOUT);
        Ok(PlantSpec {
            rate_hz: rate(
                "plant.rate_hz",
                self.rate_hz.unwrap_or(defaults::PLANT_RATE_HZ),
            )?,
            u_max: self.u_max.map(|x| positive("plant.u_max", x)).transpose()?,
            v_max: self.v_max.map(|x| positive("plant.v_max", x)).transpose()?,
            command_timeout: positive("plant.command_timeout", command_timeout)?,
            brake: non_negative("plant.brake", self.brake.unwrap_or(defaults::BRAKE))?,
        })
    }
}

/// The times of the run against the plant's tick and the monotonic clock; returns the run's
/// length in ticks.
fn check_times(duration: f64, clock: &Clock, plant: &PlantSpec) -> Result<u64, ScenarioError> {
    let plant_rate = plant.rate_hz;
    let duration_ticks = whole_ticks("duration", duration, plant_rate)?;
    if duration_ticks == 0 {
        return Err(invalid(
            "duration",
            format!("{duration} s is shorter than one plant tick (1/{plant_rate} s)"),
        ));
    }
    tick_count("plant.command_timeout", plant.command_timeout, plant_rate)?;
    let Clock {
        mode,
        speed,
        lockstep_timeout,
    } = *clock;
    if lockstep_timeout > MAX_WALL_SECONDS {
        return Err(invalid(
            "clock.lockstep_timeout",
            format!(
                "{lockstep_timeout} s is longer than the {MAX_WALL_SECONDS:e} s a process can wait"
            ),
        ));
    }
    // Realtime paces the run on the monotonic clock, one tick every dt/speed wall seconds; the
    // plant computes that period in every mode.
    let period = 1.0 / plant_rate as f64 / speed;
    if !(1e-9..=MAX_WALL_SECONDS).contains(&period) {
        return Err(invalid(
            "clock.speed",
            format!(
                "{speed} makes a plant tick last {period:e} wall seconds in realtime, outside the clock's 1 ns … {MAX_WALL_SECONDS:e} s"
            ),
        ));
    }
    if mode == ClockMode::Realtime && duration / speed > MAX_WALL_SECONDS {
        return Err(invalid(
            "duration",
            format!(
                "{duration} s at clock.speed = {speed} lasts {:e} wall seconds in realtime, longer than the {MAX_WALL_SECONDS:e} s the clock can pace",
                duration / speed
            ),
        ));
    }
    Ok(duration_ticks)
}

impl RawTracker {
    /// `[tracker]`, for a run of `duration` s (`duration_ticks` plant ticks).
    fn resolve(
        &self,
        plant_rate: u32,
        duration: f64,
        duration_ticks: u64,
    ) -> Result<TrackerSpec, ScenarioError> {
        let tracker_rate = rate("tracker.rate_hz", self.rate_hz.unwrap_or(plant_rate as f64))?;
        if !plant_rate.is_multiple_of(tracker_rate) {
            return Err(invalid(
                "tracker.rate_hz",
                format!(
                    "{tracker_rate} Hz must divide plant.rate_hz = {plant_rate} Hz, so frames fall on plant ticks"
                ),
            ));
        }
        let latency = non_negative("tracker.latency", self.latency.unwrap_or(defaults::LATENCY))?;
        let latency_ticks = whole_ticks("tracker.latency", latency, plant_rate)?;
        // Frame 0 reaches the robots `latency` after the start; the run's last commands are
        // applied one tick before its end.
        if latency_ticks >= duration_ticks {
            return Err(invalid(
                "tracker.latency",
                format!(
                    "{} s is not shorter than the run (duration = {duration} s): no frame would ever reach a robot",
                    show(latency)
                ),
            ));
        }
        let dropout = non_negative("tracker.dropout", self.dropout.unwrap_or(defaults::DROPOUT))?;
        if dropout >= 1.0 {
            return Err(invalid(
                "tracker.dropout",
                format!("is a probability in [0, 1), got {dropout}"),
            ));
        }
        let velocity = keyword(&self.velocity, "tracker.velocity", defaults::VELOCITY)?;
        let noise_std = self.noise_std.unwrap_or(defaults::NOISE_STD);
        Ok(TrackerSpec {
            rate_hz: tracker_rate,
            latency,
            noise_std: non_negative("tracker.noise_std", noise_std)?,
            dropout,
            velocity,
        })
    }
}

impl RawCurve {
    fn resolve(&self) -> Result<CurveSpec, ScenarioError> {
        let center = finite2(
            "curve.center",
            self.center.unwrap_or(defaults::CURVE_CENTER),
        )?;
        match keyword(&self.kind, "curve.kind", defaults::CURVE_KIND)? {
            CurveKind::Circle => {
                if self.semi_axes.is_some() {
                    return Err(invalid(
                        "curve.semi_axes",
                        "is for kind = \"ellipse\"; a circle takes radius",
                    ));
                }
                let radius = self.radius.unwrap_or(defaults::CURVE_RADIUS);
                Ok(CurveSpec::Circle {
                    center,
                    radius: positive("curve.radius", radius)?,
                })
            }
            CurveKind::Ellipse => {
                if self.radius.is_some() {
                    return Err(invalid(
                        "curve.radius",
                        "is for kind = \"circle\"; an ellipse takes semi_axes = [a, b]",
                    ));
                }
                let ax = self.semi_axes.ok_or_else(|| {
                    invalid("curve.semi_axes", "is required for kind = \"ellipse\"")
                })?;
                Ok(CurveSpec::Ellipse {
                    center,
                    semi_axes: [
                        positive("curve.semi_axes[0]", ax[0])?,
                        positive("curve.semi_axes[1]", ax[1])?,
                    ],
                })
            }
        }
    }
}

impl RawLeader {
    /// The leader's gains and start.
    fn resolve(&self) -> Result<(LeaderGains, [f64; 2]), ScenarioError> {
        let gains = LeaderGains {
            k: positive("leader.k", self.k.unwrap_or(defaults::LEADER_K))?,
            b: positive("leader.b", self.b.unwrap_or(defaults::LEADER_B))?,
            omega: finite("leader.omega", self.omega.unwrap_or(defaults::LEADER_OMEGA))?,
        };
        let start = finite2("leader.start", self.start.unwrap_or(defaults::LEADER_START))?;
        Ok((gains, start))
    }
}

impl RawFollowers {
    /// The followers, and `leader_timeout`.
    fn resolve(&self, seed: u64) -> Result<(Vec<FollowerSpec>, f64), ScenarioError> {
        let n = self.count()?;
        let k1 = positive("followers.k1", self.k1.unwrap_or(defaults::FOLLOWER_K1))?;
        let k2 = positive("followers.k2", self.k2.unwrap_or(defaults::FOLLOWER_K2))?;
        let b = per_follower("followers.b", self.b.as_ref(), defaults::FOLLOWER_B, n)?;
        for (i, x) in b.iter().enumerate() {
            positive(&format!("followers.b[{i}]"), *x)?;
        }
        let omega = per_follower(
            "followers.omega",
            self.omega.as_ref(),
            defaults::FOLLOWER_OMEGA,
            n,
        )?;
        let centripetal = per_follower(
            "followers.centripetal",
            self.centripetal.as_ref(),
            defaults::FOLLOWER_CENTRIPETAL,
            n,
        )?;
        let starts = self.starts(n, seed)?;
        let followers = (0..n)
            .map(|i| FollowerSpec {
                gains: FollowerGains {
                    k1,
                    k2,
                    b: b[i],
                    omega: omega[i],
                    centripetal: centripetal[i],
                },
                start: starts[i],
            })
            .collect();
        let leader_timeout = self.leader_timeout.unwrap_or(defaults::LEADER_TIMEOUT);
        let leader_timeout = positive("followers.leader_timeout", leader_timeout)?;
        Ok((followers, leader_timeout))
    }

    fn count(&self) -> Result<usize, ScenarioError> {
        let count = self.count.unwrap_or(defaults::FOLLOWER_COUNT);
        if count < 1 {
            return Err(invalid(
                "followers.count",
                format!("must be at least 1, got {count}"),
            ));
        }
        if count > MAX_FOLLOWERS {
            return Err(invalid(
                "followers.count",
                format!("{count} is more than {MAX_FOLLOWERS}"),
            ));
        }
        Ok(count as usize)
    }

    /// The starts of the `n` followers: the file's list, or drawn from the start box.
    fn starts(&self, n: usize, seed: u64) -> Result<Vec<[f64; 2]>, ScenarioError> {
        match (&self.start, &self.start_box) {
            (Some(_), Some(_)) => Err(invalid(
                "followers.start",
                "and followers.start_box exclude each other; give one",
            )),
            (Some(list), None) => {
                if list.len() != n {
                    return Err(invalid(
                        "followers.start",
                        format!(
                            "has {} positions, expected {n} (followers.count)",
                            list.len()
                        ),
                    ));
                }
                for (i, s) in list.iter().enumerate() {
                    finite2(&format!("followers.start[{i}]"), *s)?;
                }
                Ok(list.clone())
            }
            (None, bx) => box_starts(bx.as_ref().unwrap_or(&defaults::START_BOX), n, seed),
        }
    }
}

/// `n` starts drawn uniformly from `bx`, seeded.
fn box_starts(bx: &RawBox, n: usize, seed: u64) -> Result<Vec<[f64; 2]>, ScenarioError> {
    finite2("followers.start_box.min", bx.min)?;
    finite2("followers.start_box.max", bx.max)?;
    if !(bx.min[0] < bx.max[0] && bx.min[1] < bx.max[1]) {
        return Err(invalid(
            "followers.start_box",
            "needs min below max on both axes",
        ));
    }
    // The uniform draw needs a finite width (rand panics on an overflowing range).
    if !((bx.max[0] - bx.min[0]).is_finite() && (bx.max[1] - bx.min[1]).is_finite()) {
        return Err(invalid(
            "followers.start_box",
            "is wider than a finite number can say",
        ));
    }
    // Its own stream of the scenario seed, so that tracker noise never shifts starts.
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(1);
    Ok((0..n)
        .map(|_| {
            [
                rng.gen_range(bx.min[0]..bx.max[0]),
                rng.gen_range(bx.min[1]..bx.max[1]),
            ]
        })
        .collect())
}

impl RawRegion {
    fn resolve(&self) -> Result<Ring, ScenarioError> {
        let ring = Ring {
            r_outer: positive("region.r_outer", self.r_outer.unwrap_or(defaults::R_OUTER))?,
            r_inner: positive("region.r_inner", self.r_inner.unwrap_or(defaults::R_INNER))?,
        };
        if ring.r_outer <= ring.r_inner {
            return Err(invalid(
                "region.r_outer",
                format!(
                    "must be larger than region.r_inner ({} ≤ {})",
                    ring.r_outer, ring.r_inner
                ),
            ));
        }
        Ok(ring)
    }
}

impl RawAvoidance {
    fn resolve(&self) -> Result<Barrier, ScenarioError> {
        let sensing_range = self.sensing_range.unwrap_or(defaults::SENSING_RANGE);
        let safe_distance = self.safe_distance.unwrap_or(defaults::SAFE_DISTANCE);
        let barrier = Barrier {
            k: non_negative("avoidance.k", self.k.unwrap_or(defaults::AVOIDANCE_K))?,
            sensing_range: positive("avoidance.sensing_range", sensing_range)?,
            safe_distance: positive("avoidance.safe_distance", safe_distance)?,
        };
        if barrier.sensing_range <= barrier.safe_distance {
            return Err(invalid(
                "avoidance.sensing_range",
                format!(
                    "must be larger than avoidance.safe_distance ({} ≤ {})",
                    barrier.sensing_range, barrier.safe_distance
                ),
            ));
        }
        Ok(barrier)
    }
}

impl RawRecord {
    /// `trajectory_interval`, and whether to write the MCAP recording (`--record` too).
    fn resolve(&self, plant_rate: u32, ov: &Overrides) -> Result<(f64, bool), ScenarioError> {
        let field = "record.trajectory_interval";
        let interval = self
            .trajectory_interval
            .unwrap_or(defaults::TRAJECTORY_INTERVAL);
        let interval = positive(field, interval)?;
        if whole_ticks(field, interval, plant_rate)? == 0 {
            return Err(invalid(
                field,
                format!("{interval} s is shorter than one plant tick (1/{plant_rate} s)"),
            ));
        }
        Ok((interval, ov.record || self.mcap.unwrap_or(defaults::MCAP)))
    }
}

impl RawSummary {
    /// `settle_after`, for a run of `duration` s.
    fn resolve(&self, duration: f64, ov: &Overrides) -> Result<f64, ScenarioError> {
        let half = duration / defaults::SETTLE_AFTER_DIVISOR;
        let mut settle_after =
            non_negative("summary.settle_after", self.settle_after.unwrap_or(half))?;
        // A shorter run asked for on the command line still gets a settled half to check.
        if settle_after >= duration && ov.duration.is_some() {
            settle_after = half;
        }
        if settle_after >= duration {
            return Err(invalid(
                "summary.settle_after",
                format!("{settle_after} s must be before the end of the run ({duration} s)"),
            ));
        }
        Ok(settle_after)
    }
}

impl RawIpc {
    fn resolve(&self) -> Result<WaitStrategy, ScenarioError> {
        let w = keyword(&self.wait, "ipc.wait", defaults::WAIT)?;
        let Some(us) = self.spin_us else {
            return Ok(w);
        };
        let Some(w) = w.with_spin(0) else {
            return Err(invalid(
                "ipc.spin_us",
                format!(
                    "is the spin budget of wait = \"doorbell\" or \"hybrid\"; this scenario waits by \"{}\"",
                    w.as_str()
                ),
            ));
        };
        if matches!(w, WaitStrategy::Hybrid { .. }) {
            positive("ipc.spin_us", us)?;
        }
        non_negative("ipc.spin_us", us)?;
        if us.fract() != 0.0 || us > MAX_SPIN_US {
            return Err(invalid(
                "ipc.spin_us",
                format!("must be a whole number of µs up to 1e6, got {us}"),
            ));
        }
        Ok(w.with_spin(us as u32).unwrap_or(w))
    }
}

impl RawPlacement {
    /// `[placement]` and its overrides (`--cpus`, `--placement`). Whether the machine has the
    /// CPUs is for the station to check, on the machine that runs the fleet.
    fn resolve(&self, ov: &Overrides) -> Result<Placement, ScenarioError> {
        let layout = match ov.layout {
            Some(l) => l,
            None => keyword(&self.layout, "placement.layout", defaults::PLACEMENT.layout)?,
        };
        let (field, cpus) = self.cpus(ov)?;
        if let Cpus::List(l) = &cpus {
            crate::placement::check_cpus(l).map_err(|e| invalid(field, e))?;
            if l.len() < layout.min_cpus() {
                return Err(invalid(
                    field,
                    format!(
                        "names {} CPU(s); layout \"{}\" needs at least {}",
                        l.len(),
                        layout.as_str(),
                        layout.min_cpus()
                    ),
                ));
            }
        }
        Ok(Placement {
            cpus,
            layout,
            cpus_field: field,
        })
    }

    /// The CPUs, and the field (or flag) that named them.
    fn cpus(&self, ov: &Overrides) -> Result<(&'static str, Cpus), ScenarioError> {
        let field = "placement.cpus";
        match (&ov.cpus, &self.cpus) {
            (Some(l), _) => Ok(("--cpus", Cpus::List(l.clone()))),
            (None, None) => Ok((field, defaults::PLACEMENT.cpus)),
            (None, Some(RawCpus::Word(w))) if w == "auto" => Ok((field, Cpus::Auto)),
            (None, Some(RawCpus::Word(w))) => Err(invalid(
                field,
                format!("\"{w}\" is neither \"auto\" nor a list of CPU numbers"),
            )),
            (None, Some(RawCpus::List(l))) => {
                let cpus = l
                    .iter()
                    .map(|&c| usize::try_from(c))
                    .collect::<Result<Vec<_>, _>>()
                    .map_err(|_| invalid(field, format!("{l:?} has a negative CPU")))?;
                Ok((field, Cpus::List(cpus)))
            }
        }
    }
}

impl RawFault {
    /// `faults[i]`, in a run of `duration` s with `n` followers on `hosts`.
    fn resolve(
        &self,
        i: usize,
        duration: f64,
        n: usize,
        hosts: &[Host],
    ) -> Result<Fault, ScenarioError> {
        let field = format!("faults[{i}]");
        non_negative(&format!("{field}.at"), self.at)?;
        if self.at > duration {
            return Err(invalid(
                format!("{field}.at"),
                format!("{} s is after the end of the run ({duration} s)", self.at),
            ));
        }
        let action = self.action.resolve(&format!("{field}.action"))?;
        let target = parse_fault_target(&self.target, n, hosts)
            .map_err(|m| invalid(format!("{field}.target"), m))?;
        check_action_fits(target, action, hosts)
            .map_err(|m| invalid(format!("{field}.action"), m))?;
        Ok(Fault {
            at: self.at,
            target,
            action,
        })
    }
}

/// A fault's target as a user writes it: a process of the fleet, or `host:NAME` for a host
/// other than the station's.
pub fn parse_fault_target(text: &str, n: usize, hosts: &[Host]) -> Result<FaultTarget, String> {
    if let Some(name) = text.strip_prefix(HOST_TARGET_PREFIX) {
        let names: Vec<&str> = hosts.iter().map(|h| h.name.as_str()).collect();
        return match names.iter().position(|h| *h == name) {
            Some(0) => Err(format!(
                "\"{text}\" is the station's host: a fault on it would end the run (fault its processes instead)"
            )),
            Some(h) => Ok(FaultTarget::Host(h)),
            None => Err(format!(
                "\"{name}\" is not a host of this scenario (hosts: {})",
                names.join(", ")
            )),
        };
    }
    text.parse::<ProcessId>()
        .ok()
        .filter(|t| fault_target_index(*t, n).is_some())
        .map(FaultTarget::Process)
        .ok_or_else(|| {
            let hosts = if hosts.len() > 1 { ", host:NAME" } else { "" };
            format!(
                "\"{text}\" is not a process of this fleet (leader, follower-1 … follower-{n}, tracker{hosts})"
            )
        })
}

/// A host takes kill, partition and heal; a process everything but partition and heal.
pub fn check_action_fits(
    target: FaultTarget,
    action: FaultAction,
    hosts: &[Host],
) -> Result<(), String> {
    match target {
        FaultTarget::Host(h) if !matches!(action, FaultAction::Kill) && !action.is_link() => {
            Err(format!(
                "{action} does not apply to a host ({HOST_TARGET_PREFIX}{} takes kill, partition and heal)",
                hosts[h].name
            ))
        }
        FaultTarget::Process(p) if action.is_link() => Err(format!(
            "{action} applies to a host ({HOST_TARGET_PREFIX}NAME), not to the process {p}"
        )),
        _ => Ok(()),
    }
}

/// What a host is, as its faults leave it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HostState {
    Up,
    /// Partitioned: nothing crosses its link until a heal.
    Cut,
    /// Killed: its agent and every process it ran are gone for the rest of the run.
    Dead,
}

impl HostState {
    /// The state after `action` on the host itself, or why it cannot apply now.
    pub fn after(self, action: FaultAction) -> Result<HostState, &'static str> {
        match (self, action) {
            (HostState::Dead, _) => Err("the host was killed before"),
            (_, FaultAction::Kill) => Ok(HostState::Dead),
            (HostState::Up, FaultAction::Partition) => Ok(HostState::Cut),
            (HostState::Cut, FaultAction::Heal) => Ok(HostState::Up),
            (HostState::Cut, _) => Err("the host is partitioned already"),
            _ => Err("the host is not partitioned"),
        }
    }

    /// Whether a fault may act on one of the host's processes: only while the station can
    /// reach them (a restarted process announces itself over the link).
    pub fn reachable(self) -> bool {
        self == HostState::Up
    }
}

/// `[[faults]]`, in the order they fire: each in turn must fit what earlier faults left of its
/// host.
fn resolve_faults(
    raw: &[RawFault],
    duration: f64,
    n: usize,
    hosts: &[Host],
) -> Result<Vec<Fault>, ScenarioError> {
    let mut faults = raw
        .iter()
        .enumerate()
        .map(|(i, f)| f.resolve(i, duration, n, hosts).map(|f| (i, f)))
        .collect::<Result<Vec<_>, _>>()?;
    faults.sort_by(|a, b| a.1.at.total_cmp(&b.1.at));
    let mut states = vec![HostState::Up; hosts.len()];
    for (i, f) in &faults {
        let fail = |m: String| invalid(format!("faults[{i}]"), m);
        match f.target {
            FaultTarget::Host(h) => {
                states[h] = states[h].after(f.action).map_err(|why| {
                    fail(format!(
                        "{} of host {} at {} s: {why}",
                        f.action, hosts[h].name, f.at
                    ))
                })?;
            }
            FaultTarget::Process(p) => {
                let h = hosts
                    .iter()
                    .position(|h| h.processes.contains(&p))
                    .unwrap_or(0);
                if !states[h].reachable() {
                    return Err(fail(format!(
                        "{} of {p} at {} s: its host {} is {} then",
                        f.action,
                        f.at,
                        hosts[h].name,
                        if states[h] == HostState::Dead {
                            "killed"
                        } else {
                            "partitioned"
                        }
                    )));
                }
            }
        }
    }
    Ok(faults.into_iter().map(|(_, f)| f).collect())
}

/// The longest host name: it is a chunk of every Zenoh key of the host and part of its iceoryx2
/// prefix, which iceoryx2 keeps short.
pub const MAX_HOST_NAME: usize = 32;

/// `hosts[i].name`: a Zenoh key chunk and part of an iceoryx2 prefix, so no wildcards, slashes,
/// upper case (prefixes become file names) or anything a shell would quote.
fn check_host_name(field: &str, name: &str) -> Result<(), ScenarioError> {
    let allowed = |c: char| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-';
    if name.is_empty() || name.len() > MAX_HOST_NAME || !name.chars().all(allowed) {
        return Err(invalid(
            field,
            format!(
                "\"{name}\" must be 1 to {MAX_HOST_NAME} characters of a-z, 0-9 and '-': it becomes part of Zenoh keys and iceoryx2 prefixes"
            ),
        ));
    }
    Ok(())
}

impl RawHost {
    /// `hosts[i]`'s processes, in a fleet of `n` followers; `placed` maps every process already
    /// listed to the index of its host, and gains this host's.
    fn resolve(
        &self,
        i: usize,
        n: usize,
        placed: &mut std::collections::BTreeMap<ProcessId, usize>,
    ) -> Result<Vec<ProcessId>, ScenarioError> {
        if self.processes.is_empty() {
            return Err(invalid(
                format!("hosts[{i}].processes"),
                format!(
                    "of host \"{}\" is empty: a host runs at least one process",
                    self.name
                ),
            ));
        }
        let mut processes = Vec::with_capacity(self.processes.len());
        for (j, word) in self.processes.iter().enumerate() {
            let field = format!("hosts[{i}].processes[{j}]");
            let Some(p) = word.parse::<ProcessId>().ok().filter(|p| p.in_fleet(n)) else {
                return Err(invalid(
                    field,
                    format!(
                        "\"{word}\" is not a process of this fleet (plant, tracker, leader, follower-1 … follower-{n})"
                    ),
                ));
            };
            if let Some(&other) = placed.get(&p) {
                let where_ = if other == i {
                    "twice on this host".to_string()
                } else {
                    format!("on hosts[{other}] too: a process runs on one host")
                };
                return Err(invalid(field, format!("\"{p}\" is listed {where_}")));
            }
            placed.insert(p, i);
            processes.push(p);
        }
        Ok(processes)
    }
}

/// `[[hosts]]`, in a fleet of `n` followers: every process on exactly one host, the ones no
/// entry lists on the first. No entry: one host, `defaults::HOST_NAME`, runs everything.
fn resolve_hosts(raw: &[RawHost], n: usize) -> Result<Vec<Host>, ScenarioError> {
    let mut placed = std::collections::BTreeMap::new();
    let mut hosts: Vec<Host> = Vec::with_capacity(raw.len().max(1));
    for (i, h) in raw.iter().enumerate() {
        check_host_name(&format!("hosts[{i}].name"), &h.name)?;
        if let Some(j) = hosts.iter().position(|o| o.name == h.name) {
            return Err(invalid(
                format!("hosts[{i}].name"),
                format!("\"{}\" is the name of hosts[{j}] already", h.name),
            ));
        }
        let processes = h.resolve(i, n, &mut placed)?;
        hosts.push(Host {
            name: h.name.clone(),
            processes,
        });
    }
    if hosts.is_empty() {
        hosts.push(Host {
            name: defaults::HOST_NAME.to_string(),
            processes: vec![],
        });
    }
    let everyone = [ProcessId::Plant, ProcessId::Tracker]
        .into_iter()
        .chain((0..=n).map(ProcessId::robot));
    hosts[0]
        .processes
        .extend(everyone.filter(|p| !placed.contains_key(p)));
    // One order, whatever the file's, so a resolved file reads back equal.
    for h in &mut hosts {
        h.processes.sort();
    }
    Ok(hosts)
}

impl Scenario {
    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path, overrides: &Overrides) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(&text, path, overrides)
    }

    pub fn parse(
        text: &str,
        path: &Path,
        overrides: &Overrides,
    ) -> Result<Scenario, ScenarioError> {
        let raw: RawScenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        Self::from_raw(raw, overrides)
    }

    /// Validates every section, in the file's order, and fills in every default.
    pub fn from_raw(raw: RawScenario, ov: &Overrides) -> Result<Scenario, ScenarioError> {
        let name = resolve_name(raw.name.as_deref())?;
        let duration = ov.duration.or(raw.duration).unwrap_or(defaults::DURATION);
        let duration = positive("duration", duration)?;
        let seed = raw.seed.unwrap_or(defaults::SEED);
        let clock = raw.clock.unwrap_or_default().resolve(ov)?;
        let plant = raw.plant.unwrap_or_default().resolve()?;
        let duration_ticks = check_times(duration, &clock, &plant)?;
        let tracker =
            raw.tracker
                .unwrap_or_default()
                .resolve(plant.rate_hz, duration, duration_ticks)?;
        let curve = raw.curve.unwrap_or_default().resolve()?;
        let (leader, leader_start) = raw.leader.unwrap_or_default().resolve()?;
        let (followers, leader_timeout) = raw.followers.unwrap_or_default().resolve(seed)?;
        let ring = raw.region.unwrap_or_default().resolve()?;
        let barrier = raw.avoidance.unwrap_or_default().resolve()?;
        let (trajectory_interval, record_mcap) =
            raw.record.unwrap_or_default().resolve(plant.rate_hz, ov)?;
        let settle_after = raw.summary.unwrap_or_default().resolve(duration, ov)?;
        let wait = raw.ipc.unwrap_or_default().resolve()?;
        let placement = raw.placement.unwrap_or_default().resolve(ov)?;
        let hosts = resolve_hosts(&raw.hosts, followers.len())?;
        let faults = resolve_faults(&raw.faults, duration, followers.len(), &hosts)?;
        Ok(Scenario {
            name,
            duration,
            seed,
            clock: clock.mode,
            speed: clock.speed,
            lockstep_timeout: clock.lockstep_timeout,
            plant,
            tracker,
            curve,
            leader,
            leader_start,
            followers,
            leader_timeout,
            ring,
            barrier,
            trajectory_interval,
            record_mcap,
            settle_after,
            faults,
            wait,
            placement,
            hosts,
        })
    }

    /// The same scenario without the curve, as `fleet.resolved.toml` gives it to the fleet.
    pub fn without_curve(self) -> FleetScenario {
        Scenario {
            name: self.name,
            duration: self.duration,
            seed: self.seed,
            clock: self.clock,
            speed: self.speed,
            lockstep_timeout: self.lockstep_timeout,
            plant: self.plant,
            tracker: self.tracker,
            curve: Withheld,
            leader: self.leader,
            leader_start: self.leader_start,
            followers: self.followers,
            leader_timeout: self.leader_timeout,
            ring: self.ring,
            barrier: self.barrier,
            trajectory_interval: self.trajectory_interval,
            record_mcap: self.record_mcap,
            settle_after: self.settle_after,
            faults: self.faults,
            wait: self.wait,
            placement: self.placement,
            hosts: self.hosts,
        }
    }
}

impl FleetScenario {
    /// Reads the file the station writes for the fleet (`fleet.resolved.toml`).
    pub fn load_fleet(path: &Path) -> Result<FleetScenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse_fleet(&text, path)
    }

    /// Parses a fleet file. One that holds a `[curve]` is refused: a process that reads it must
    /// not be given the curve (Assumption 1).
    pub fn parse_fleet(text: &str, path: &Path) -> Result<FleetScenario, ScenarioError> {
        let raw: RawScenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
        if raw.curve.is_some() {
            return Err(invalid(
                "curve",
                "must not be in a fleet file: only the leader learns the curve, from the station's mission (Assumption 1)",
            ));
        }
        Ok(Scenario::from_raw(raw, &Overrides::default())?.without_curve())
    }
}

impl<C> Scenario<C> {
    pub fn follower_count(&self) -> usize {
        self.followers.len()
    }

    pub fn robot_count(&self) -> usize {
        self.followers.len() + 1
    }

    pub fn dt(&self) -> f64 {
        1.0 / self.plant.rate_hz as f64
    }

    pub fn total_ticks(&self) -> u64 {
        (self.duration * self.plant.rate_hz as f64).round() as u64
    }

    pub fn ticks(&self, seconds: f64) -> u64 {
        (seconds * self.plant.rate_hz as f64).round() as u64
    }

    /// The index in `hosts` of the host that runs `p`, if `p` is a process of this fleet.
    /// A fault target as a user writes it: `follower-3`, `host:shelf-a`.
    pub fn fault_target_name(&self, t: FaultTarget) -> String {
        match t {
            FaultTarget::Process(p) => p.to_string(),
            FaultTarget::Host(h) => format!("{HOST_TARGET_PREFIX}{}", self.hosts[h].name),
        }
    }

    pub fn host_index_of(&self, p: ProcessId) -> Option<usize> {
        self.hosts.iter().position(|h| h.processes.contains(&p))
    }

    /// The host that runs `p`, if `p` is a process of this fleet.
    pub fn host_of(&self, p: ProcessId) -> Option<&Host> {
        self.host_index_of(p).map(|i| &self.hosts[i])
    }

    /// The host of the station: the first.
    pub fn station_host(&self) -> &Host {
        &self.hosts[0]
    }

    /// Whether the whole fleet runs on one machine, as it does without `[[hosts]]`.
    pub fn is_one_host(&self) -> bool {
        self.hosts.len() == 1
    }

    pub fn camera(&self) -> CameraSchedule {
        CameraSchedule {
            decimation: (self.plant.rate_hz / self.tracker.rate_hz) as u64,
            latency_ticks: self.ticks(self.tracker.latency),
        }
    }
}

impl Scenario {
    /// The scenario as a raw file with every default and seeded start written out, so that
    /// every process of a run reads the very same numbers.
    pub fn to_resolved_toml(&self) -> String {
        toml::to_string(&self.to_raw()).unwrap_or_else(|e| format!("# could not serialise: {e}\n"))
    }

    /// `to_resolved_toml` without `[curve]`: the file the plant, the tracker, the leader and the
    /// followers read (Assumption 1; the leader takes the curve from the mission).
    pub fn to_fleet_toml(&self) -> String {
        let raw = RawScenario {
            curve: None,
            ..self.to_raw()
        };
        toml::to_string(&raw).unwrap_or_else(|e| format!("# could not serialise: {e}\n"))
    }

    fn to_raw(&self) -> RawScenario {
        RawScenario {
            name: Some(self.name.clone()),
            duration: Some(self.duration),
            seed: Some(self.seed),
            clock: Some(RawClock {
                mode: Some(RawWord::Known(self.clock)),
                speed: Some(self.speed),
                lockstep_timeout: Some(self.lockstep_timeout),
            }),
            plant: Some(RawPlant {
                rate_hz: Some(self.plant.rate_hz as f64),
                u_max: self.plant.u_max,
                v_max: self.plant.v_max,
                command_timeout: Some(self.plant.command_timeout),
                brake: Some(self.plant.brake),
            }),
            tracker: Some(RawTracker {
                rate_hz: Some(self.tracker.rate_hz as f64),
                latency: Some(self.tracker.latency),
                noise_std: Some(self.tracker.noise_std),
                dropout: Some(self.tracker.dropout),
                velocity: Some(RawWord::Known(self.tracker.velocity)),
            }),
            curve: Some(self.raw_curve()),
            leader: Some(RawLeader {
                k: Some(self.leader.k),
                b: Some(self.leader.b),
                omega: Some(self.leader.omega),
                start: Some(self.leader_start),
            }),
            followers: Some(self.raw_followers()),
            region: Some(RawRegion {
                r_outer: Some(self.ring.r_outer),
                r_inner: Some(self.ring.r_inner),
            }),
            avoidance: Some(RawAvoidance {
                k: Some(self.barrier.k),
                sensing_range: Some(self.barrier.sensing_range),
                safe_distance: Some(self.barrier.safe_distance),
            }),
            record: Some(RawRecord {
                trajectory_interval: Some(self.trajectory_interval),
                mcap: Some(self.record_mcap),
            }),
            summary: Some(RawSummary {
                settle_after: Some(self.settle_after),
            }),
            ipc: Some(RawIpc {
                wait: Some(RawWord::Known(self.wait)),
                spin_us: self.wait.spin_us().map(f64::from),
            }),
            placement: Some(RawPlacement {
                cpus: Some(RawCpus::of(&self.placement.cpus)),
                layout: Some(RawWord::Known(self.placement.layout)),
            }),
            hosts: self.raw_hosts(),
            faults: self
                .faults
                .iter()
                .map(|f| RawFault {
                    at: f.at,
                    target: self.fault_target_name(f.target),
                    action: RawWord::Known(f.action),
                })
                .collect(),
        }
    }

    fn raw_curve(&self) -> RawCurve {
        let (kind, radius, semi_axes, center) = match self.curve {
            CurveSpec::Circle { center, radius } => (CurveKind::Circle, Some(radius), None, center),
            CurveSpec::Ellipse { center, semi_axes } => {
                (CurveKind::Ellipse, None, Some(semi_axes), center)
            }
        };
        RawCurve {
            kind: Some(RawWord::Known(kind)),
            center: Some(center),
            radius,
            semi_axes,
        }
    }

    /// `[[hosts]]` as written back: nothing for the implicit single host, so a scenario without
    /// the section resolves to the very file it always did.
    fn raw_hosts(&self) -> Vec<RawHost> {
        if let [only] = self.hosts.as_slice() {
            if only.name == defaults::HOST_NAME {
                return vec![];
            }
        }
        self.hosts
            .iter()
            .map(|h| RawHost {
                name: h.name.clone(),
                processes: h.processes.iter().map(ProcessId::to_string).collect(),
            })
            .collect()
    }

    fn raw_followers(&self) -> RawFollowers {
        let each = |f: &dyn Fn(&FollowerSpec) -> f64| {
            PerFollower::Each(self.followers.iter().map(f).collect())
        };
        RawFollowers {
            count: Some(self.followers.len() as i64),
            k1: Some(self.followers[0].gains.k1),
            k2: Some(self.followers[0].gains.k2),
            b: Some(each(&|f| f.gains.b)),
            omega: Some(each(&|f| f.gains.omega)),
            centripetal: Some(each(&|f| f.gains.centripetal)),
            start_box: None,
            start: Some(self.followers.iter().map(|f| f.start).collect()),
            leader_timeout: Some(self.leader_timeout),
        }
    }
}

/// The index of a fault target in a fleet of `n` followers: its robot id (0 for `leader`, i for
/// `follower-<i>`, 1 ≤ i ≤ n), or n + 1 for the tracker. The plant is not a fault target: without
/// it there is no world to fault.
pub fn fault_target_index(target: ProcessId, n: usize) -> Option<usize> {
    match target {
        ProcessId::Tracker => Some(n + 1),
        ProcessId::Plant => None,
        p => p.robot_id().filter(|_| p.in_fleet(n)),
    }
}

/// When the camera captures and when each frame reaches the robots, in plant ticks. The plant and
/// the tracker both derive it from the scenario, so lockstep needs no extra handshake to agree.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CameraSchedule {
    pub decimation: u64,
    pub latency_ticks: u64,
}

impl CameraSchedule {
    pub fn is_capture(&self, tick: u64) -> bool {
        tick.is_multiple_of(self.decimation)
    }

    /// The frame that reaches the robots at `tick`, if one does. Frame f is captured at tick
    /// f·decimation and published `latency_ticks` later.
    pub fn frame_published_at(&self, tick: u64) -> Option<u64> {
        let c = tick.checked_sub(self.latency_ticks)?;
        if c.is_multiple_of(self.decimation) {
            Some(c / self.decimation)
        } else {
            None
        }
    }

    pub fn capture_tick(&self, frame: u64) -> u64 {
        frame * self.decimation
    }

    /// Ticks at which the plant must hand its state to the tracker.
    pub fn needs_tracker(&self, tick: u64) -> bool {
        self.is_capture(tick) || self.frame_published_at(tick).is_some()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse(text, Path::new("test.toml"), &Overrides::default())
    }

    fn err(text: &str) -> String {
        match parse(text) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn an_empty_file_takes_every_default() {
        use defaults::*;
        let s = parse("").expect("defaults are valid");
        assert_eq!(s.followers.len(), 8);
        assert_eq!(s.clock, ClockMode::Lockstep);
        assert_eq!(s.plant.rate_hz, 1000);
        assert_eq!(
            (s.name.as_str(), s.duration, s.seed),
            (NAME, DURATION, SEED)
        );
        assert_eq!((s.clock, s.speed), (CLOCK_MODE, SPEED));
        assert_eq!(s.lockstep_timeout, LOCKSTEP_TIMEOUT);
        let plant = PlantSpec {
            rate_hz: PLANT_RATE_HZ as u32,
            u_max: None,
            v_max: None,
            command_timeout: COMMAND_TIMEOUT,
            brake: BRAKE,
        };
        assert_eq!(s.plant, plant);
        let tracker = TrackerSpec {
            rate_hz: plant.rate_hz,
            latency: LATENCY,
            noise_std: NOISE_STD,
            dropout: DROPOUT,
            velocity: VELOCITY,
        };
        assert_eq!(s.tracker, tracker);
        let curve = CurveSpec::Circle {
            center: CURVE_CENTER,
            radius: CURVE_RADIUS,
        };
        assert_eq!(s.curve, curve);
        let leader = LeaderGains {
            k: LEADER_K,
            b: LEADER_B,
            omega: LEADER_OMEGA,
        };
        assert_eq!((s.leader, s.leader_start), (leader, LEADER_START));
        assert_eq!(s.followers.len() as i64, FOLLOWER_COUNT);
        let gains = FollowerGains {
            k1: FOLLOWER_K1,
            k2: FOLLOWER_K2,
            b: FOLLOWER_B,
            omega: FOLLOWER_OMEGA,
            centripetal: FOLLOWER_CENTRIPETAL,
        };
        for f in &s.followers {
            assert_eq!(f.gains, gains);
            for axis in 0..2 {
                assert!((START_BOX.min[axis]..START_BOX.max[axis]).contains(&f.start[axis]));
            }
        }
        assert_eq!(s.leader_timeout, LEADER_TIMEOUT);
        assert_eq!((s.ring.r_outer, s.ring.r_inner), (R_OUTER, R_INNER));
        let barrier = (
            s.barrier.k,
            s.barrier.sensing_range,
            s.barrier.safe_distance,
        );
        assert_eq!(barrier, (AVOIDANCE_K, SENSING_RANGE, SAFE_DISTANCE));
        assert_eq!(
            (s.trajectory_interval, s.record_mcap),
            (TRAJECTORY_INTERVAL, MCAP)
        );
        assert_eq!(s.settle_after, DURATION / SETTLE_AFTER_DIVISOR);
        assert_eq!((s.faults.len(), s.wait), (0, WAIT));
        assert_eq!(s.placement, PLACEMENT);
    }

    #[test]
    fn wait_strategies_parse_and_round_trip() {
        assert_eq!(
            parse("").expect("default").wait,
            WaitStrategy::Doorbell { spin_us: 0 }
        );
        let s = parse("[ipc]\nwait = \"doorbell\"\nspin_us = 20\n").expect("doorbell");
        assert_eq!(s.wait, WaitStrategy::Doorbell { spin_us: 20 });
        assert_eq!(parse(&s.to_resolved_toml()).expect("resolved").wait, s.wait);
        let s = parse("[ipc]\nwait = \"hybrid\"\nspin_us = 80\n").expect("hybrid");
        assert_eq!(s.wait, WaitStrategy::Hybrid { spin_us: 80 });
        let again = parse(&s.to_resolved_toml()).expect("resolved file parses");
        assert_eq!(again.wait, s.wait);
        assert_eq!(
            parse("[ipc]\nwait = \"hybrid\"\n").expect("hybrid").wait,
            WaitStrategy::Hybrid {
                spin_us: WaitStrategy::DEFAULT_SPIN_US
            }
        );
        assert_eq!(
            parse("[ipc]\nwait = \"poll\"\n").expect("poll").wait,
            WaitStrategy::Poll
        );
        let e = err("[ipc]\nwait = \"spin\"\n");
        assert!(e.contains("ipc.wait") && e.contains("spin"), "{e}");
        let e = err("[ipc]\nwait = \"event\"\nspin_us = 10\n");
        assert!(e.contains("ipc.spin_us"), "{e}");
        let e = err("[ipc]\nwait = \"hybrid\"\nspin_us = 0.5\n");
        assert!(e.contains("ipc.spin_us"), "{e}");
        let e = err("[ipc]\nwait = \"hybrid\"\nspin_us = -3\n");
        assert!(e.contains("ipc.spin_us"), "{e}");
        let e = err("[ipc]\nwait = \"hybrid\"\nspin_us = 0\n");
        assert!(e.contains("ipc.spin_us"), "{e}");
    }

    #[test]
    fn placements_parse_and_bad_cpu_lists_are_named() {
        let s = parse("").expect("default");
        assert_eq!(s.placement, crate::placement::Placement::default_for_all());
        let s = parse("[placement]\ncpus = [1, 0]\nlayout = \"split\"\n").expect("split");
        assert_eq!(s.placement.cpus, Cpus::List(vec![1, 0]));
        assert_eq!(s.placement.layout, Layout::Split);
        assert_eq!(
            parse(&s.to_resolved_toml()).expect("resolved").placement,
            s.placement
        );
        for (text, says) in [
            ("[placement]\ncpus = []\n", "empty"),
            ("[placement]\ncpus = [0, 0]\n", "twice"),
            ("[placement]\ncpus = [-1]\n", "negative"),
            ("[placement]\ncpus = \"some\"\n", "auto"),
            (
                "[placement]\ncpus = [0]\nlayout = \"plant-apart\"\n",
                "at least 2",
            ),
            ("[placement]\nlayout = \"spread\"\n", "unknown layout"),
        ] {
            let e = err(text);
            assert!(e.contains("placement.") && e.contains(says), "{text}: {e}");
        }
        let e = Scenario::parse(
            "",
            Path::new("x"),
            &Overrides {
                cpus: Some(vec![]),
                ..Default::default()
            },
        )
        .expect_err("an empty --cpus");
        assert!(e.to_string().contains("--cpus"), "{e}");
    }

    #[test]
    fn unknown_keys_are_refused_by_name() {
        let e = err("[plant]\nrate_hz = 1000\nfrobnicate = 3\n");
        assert!(e.contains("frobnicate"), "{e}");
        let e = err("colour = \"red\"\n");
        assert!(e.contains("colour"), "{e}");
    }

    #[test]
    fn ring_must_have_outer_above_inner() {
        let e = err("[region]\nr_outer = 20.0\nr_inner = 20.0\n");
        assert!(e.contains("region.r_outer"), "{e}");
        let e = err("[region]\nr_outer = 10.0\nr_inner = 20.0\n");
        assert!(e.contains("region.r_outer"), "{e}");
    }

    #[test]
    fn negative_rates_are_refused() {
        let e = err("[plant]\nrate_hz = -1000\n");
        assert!(e.contains("plant.rate_hz") && e.contains("positive"), "{e}");
        let e = err("[tracker]\nrate_hz = -30\n");
        assert!(e.contains("tracker.rate_hz"), "{e}");
    }

    #[test]
    fn nan_is_refused_by_field() {
        let e = err("[leader]\nk = nan\n");
        assert!(e.contains("leader.k"), "{e}");
        let e = err("[followers]\nb = [1.0, 2.0, nan, 1.0, 1.0, 1.0, 1.0, 1.0]\n");
        assert!(e.contains("followers.b[2]"), "{e}");
        let e = err("[leader]\nstart = [nan, 0.0]\n");
        assert!(e.contains("leader.start"), "{e}");
    }

    #[test]
    fn per_follower_lists_must_match_the_count() {
        let e = err("[followers]\ncount = 3\nb = [1.0, 2.0]\n");
        assert!(e.contains("followers.b has 2 values, expected 3"), "{e}");
        let e = err("[followers]\ncount = 2\nstart = [[0.0, 0.0]]\n");
        assert!(e.contains("followers.start"), "{e}");
    }

    #[test]
    fn zero_followers_are_refused() {
        let e = err("[followers]\ncount = 0\n");
        assert!(e.contains("followers.count"), "{e}");
    }

    #[test]
    fn a_missing_file_names_the_path() {
        let e = Scenario::load(
            Path::new("/nonexistent/ringleader.toml"),
            &Overrides::default(),
        )
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
        assert!(e.contains("/nonexistent/ringleader.toml"), "{e}");
    }

    #[test]
    fn tracker_rate_must_divide_plant_rate() {
        let e = err("[tracker]\nrate_hz = 70\n");
        assert!(e.contains("tracker.rate_hz"), "{e}");
    }

    #[test]
    fn latency_must_fall_on_a_tick() {
        let e = err("[plant]\nrate_hz = 100\n[tracker]\nrate_hz = 50\nlatency = 0.0155\n");
        assert!(e.contains("tracker.latency"), "{e}");
    }

    #[test]
    fn unknown_enumerations_are_named() {
        assert!(err("[clock]\nmode = \"fast\"\n").contains("clock.mode"));
        assert!(err("[tracker]\nvelocity = \"kalman\"\n").contains("tracker.velocity"));
        assert!(err("[curve]\nkind = \"square\"\n").contains("curve.kind"));
        assert!(
            err("[[faults]]\nat = 1.0\ntarget = \"follower-9\"\naction = \"kill\"\n")
                .contains("faults[0].target")
        );
        assert!(
            err("[[faults]]\nat = 1.0\ntarget = \"leader\"\naction = \"smash\"\n")
                .contains("faults[0].action")
        );
    }

    #[test]
    fn numbers_or_lists_and_seeded_boxes_resolve() {
        let s = parse("seed = 7\n[followers]\ncount = 3\nb = 2.5\nomega = [1.0, 2.0, 3.0]\n")
            .expect("valid");
        assert!(s.followers.iter().all(|f| f.gains.b == 2.5));
        assert_eq!(s.followers[2].gains.omega, 3.0);
        let again = parse("seed = 7\n[followers]\ncount = 3\nb = 2.5\nomega = [1.0, 2.0, 3.0]\n")
            .expect("valid");
        assert_eq!(s.followers[1].start, again.followers[1].start);
        let other = parse("seed = 8\n[followers]\ncount = 3\n").expect("valid");
        assert_ne!(s.followers[0].start, other.followers[0].start);
        for f in &s.followers {
            assert!(f.start[0].abs() <= 150.0 && f.start[1].abs() <= 150.0);
        }
    }

    #[test]
    fn overrides_replace_file_values() {
        let s = Scenario::parse(
            "duration = 300.0\n[clock]\nmode = \"lockstep\"\n",
            Path::new("x"),
            &Overrides {
                duration: Some(5.0),
                clock: Some(ClockMode::Realtime),
                speed: Some(4.0),
                record: false,
                ..Default::default()
            },
        )
        .expect("valid");
        assert_eq!(
            (s.duration, s.clock, s.speed),
            (5.0, ClockMode::Realtime, 4.0)
        );
        assert!(Scenario::parse(
            "",
            Path::new("x"),
            &Overrides {
                duration: Some(-1.0),
                ..Default::default()
            }
        )
        .is_err());
    }

    #[test]
    fn the_resolved_file_reads_back_identically() {
        let s = parse(
            "seed = 3\n[curve]\nkind = \"ellipse\"\nsemi_axes = [200.0, 120.0]\n[followers]\ncount = 4\n[[faults]]\nat = 2.0\ntarget = \"follower-2\"\naction = \"kill\"\n",
        )
        .expect("valid");
        let back = parse(&s.to_resolved_toml()).expect("resolved file is valid");
        assert_eq!(s, back);
    }

    #[test]
    fn recording_is_off_unless_the_file_or_the_command_line_asks() {
        assert!(!parse("").expect("valid").record_mcap);
        let on = parse("[record]\nmcap = true\n").expect("valid");
        assert!(on.record_mcap);
        assert!(parse(&on.to_resolved_toml()).expect("valid").record_mcap);
        let forced = Scenario::parse(
            "[record]\nmcap = false\n",
            Path::new("x"),
            &Overrides {
                record: true,
                ..Default::default()
            },
        )
        .expect("valid");
        assert!(forced.record_mcap);
        assert!(err("[record]\nmcap = 1\n").contains("mcap"));
        assert!(err("[record]\nmcapp = true\n").contains("mcapp"));
    }

    #[test]
    fn camera_schedule_delays_frames_by_whole_ticks() {
        let c = CameraSchedule {
            decimation: 33,
            latency_ticks: 50,
        };
        assert!(c.is_capture(0) && c.is_capture(66) && !c.is_capture(1));
        assert_eq!(c.frame_published_at(49), None);
        assert_eq!(c.frame_published_at(50), Some(0));
        assert_eq!(c.frame_published_at(83), Some(1));
        assert!(c.needs_tracker(33) && c.needs_tracker(83) && !c.needs_tracker(84));
        let perfect = CameraSchedule {
            decimation: 1,
            latency_ticks: 0,
        };
        assert_eq!(perfect.frame_published_at(17), Some(17));
    }

    fn target_index(target: &str, n: usize) -> Option<usize> {
        fault_target_index(target.parse().ok()?, n)
    }

    #[test]
    fn fault_targets_are_recognised() {
        assert_eq!(target_index("leader", 3), Some(0));
        assert_eq!(target_index("follower-3", 3), Some(3));
        assert_eq!(target_index("tracker", 3), Some(4));
        assert_eq!(target_index("follower-4", 3), None);
        assert_eq!(target_index("follower-0", 3), None);
        assert_eq!(target_index("follower-+1", 3), None);
        assert_eq!(
            target_index("follower-01", 3),
            None,
            "one spelling per process"
        );
        assert_eq!(target_index("plant", 3), None);
    }

    #[test]
    fn a_duration_whose_ticks_overflow_is_refused_by_name() {
        // 1e300 s would saturate the tick count at u64::MAX: a run that never ends.
        let e = err("duration = 1e300\n");
        assert!(e.contains("duration") && e.contains("2^53"), "{e}");
        // Just past 2^53 ticks at 1 kHz, and the largest duration that still fits.
        let e = err("duration = 9007199254741.0\n[summary]\nsettle_after = 1.0\n");
        assert!(e.starts_with("duration "), "{e}");
        let s = parse("duration = 9007199254740.0\n[summary]\nsettle_after = 1.0\n")
            .expect("2^53 − 992 ticks fit");
        assert_eq!(s.total_ticks(), 9_007_199_254_740_000);
        let e = Scenario::parse(
            "",
            Path::new("x"),
            &Overrides {
                duration: Some(1e300),
                ..Default::default()
            },
        )
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
        assert!(e.starts_with("duration "), "the command line too: {e}");
    }

    #[test]
    fn a_latency_no_frame_outlives_is_refused_by_name() {
        let e = err("[tracker]\nlatency = 1e9\n");
        assert!(
            e.contains("tracker.latency") && e.contains("no frame would ever reach a robot"),
            "{e}"
        );
        // Equal to the run: frame 0 would arrive on the last state, after the last command.
        let e = err("duration = 2.0\n[tracker]\nlatency = 2.0\n");
        assert!(e.contains("tracker.latency"), "{e}");
        let s = parse("duration = 2.0\n[tracker]\nlatency = 1.999\n").expect("one tick early");
        assert_eq!(s.camera().latency_ticks, s.total_ticks() - 1);
        let e = err("[tracker]\nlatency = 1e300\n");
        assert!(e.contains("tracker.latency") && e.contains("2^53"), "{e}");
    }

    #[test]
    fn every_time_whose_ticks_or_wall_clock_overflow_is_refused_by_name() {
        for (text, field) in [
            (
                "[plant]\ncommand_timeout = 1e300\n",
                "plant.command_timeout",
            ),
            (
                "[record]\ntrajectory_interval = 1e300\n",
                "record.trajectory_interval",
            ),
            (
                "[clock]\nlockstep_timeout = 1e300\n",
                "clock.lockstep_timeout",
            ),
            (
                "[clock]\nlockstep_timeout = 2e9\n",
                "clock.lockstep_timeout",
            ),
            // A realtime tick shorter than the clock's nanosecond, or a run longer than the
            // clock can pace: the plant computes the period in every clock mode.
            ("[clock]\nspeed = 1e300\n", "clock.speed"),
            ("[clock]\nspeed = 1e-300\n", "clock.speed"),
            ("[clock]\nspeed = 1e-13\n", "clock.speed"),
            (
                "duration = 1000.0\n[clock]\nmode = \"realtime\"\nspeed = 1e-7\n",
                "duration",
            ),
            (
                "[followers]\nstart_box = { min = [-1e308, 0.0], max = [1e308, 1.0] }\n",
                "followers.start_box",
            ),
        ] {
            let e = err(text);
            assert!(e.starts_with(&format!("{field} ")), "{text}: {e}");
        }
        // The edges that still run: 1 ns ticks at 1 kHz, and a 1e9 s wait.
        assert!(parse("[clock]\nspeed = 1e6\n").is_ok());
        assert!(parse("[clock]\nlockstep_timeout = 1e9\n").is_ok());
    }

    #[test]
    fn times_shorter_than_one_tick_are_refused_by_name() {
        let e = err("duration = 1e-12\n");
        assert!(
            e.contains("duration") && e.contains("one plant tick"),
            "{e}"
        );
        let e = err("[record]\ntrajectory_interval = 1e-9\n");
        assert!(e.contains("record.trajectory_interval"), "{e}");
    }

    #[test]
    fn the_fleet_file_holds_no_curve_and_a_fleet_file_with_one_is_refused() {
        let text = "seed = 3\n[followers]\ncount = 2\n";
        let a = parse(&format!(
            "{text}[curve]\ncenter = [12.5, -7.25]\nradius = 171.0\n"
        ))
        .expect("valid");
        let b = parse(&format!(
            "{text}[curve]\nkind = \"ellipse\"\nsemi_axes = [90.0, 40.0]\n"
        ))
        .expect("valid");
        // What the fleet reads is the same whatever the curve: nothing in it depends on C.
        assert_eq!(a.to_fleet_toml(), b.to_fleet_toml());
        assert!(
            !a.to_fleet_toml().contains("curve"),
            "{}",
            a.to_fleet_toml()
        );
        assert!(!a.to_fleet_toml().contains("171"), "{}", a.to_fleet_toml());
        let fleet = FleetScenario::parse_fleet(&a.to_fleet_toml(), Path::new("f")).expect("valid");
        assert_eq!(fleet, a.clone().without_curve());
        assert_eq!(fleet.curve, Withheld);
        // The station's file has the curve: a process of the fleet refuses to read it.
        let e = FleetScenario::parse_fleet(&a.to_resolved_toml(), Path::new("f"))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.starts_with("curve ") && e.contains("Assumption 1"), "{e}");
    }
}

#[cfg(test)]
mod hosts {
    use super::*;

    fn parse(text: &str) -> Result<Scenario, ScenarioError> {
        Scenario::parse(text, Path::new("test.toml"), &Overrides::default())
    }

    fn err(text: &str) -> String {
        match parse(text) {
            Ok(_) => panic!("accepted:\n{text}"),
            Err(e) => e.to_string(),
        }
    }

    const FLEET: &str = "[followers]\ncount = 4\n";

    fn host(name: &str, processes: &[&str]) -> String {
        let list: Vec<String> = processes.iter().map(|p| format!("\"{p}\"")).collect();
        format!(
            "[[hosts]]\nname = \"{name}\"\nprocesses = [{}]\n",
            list.join(", ")
        )
    }

    fn every_process(n: usize) -> Vec<ProcessId> {
        let mut all = vec![ProcessId::Plant, ProcessId::Tracker, ProcessId::Leader];
        all.extend((1..=n).map(ProcessId::Follower));
        all
    }

    #[test]
    fn without_hosts_one_host_runs_everything_and_the_files_do_not_change() {
        let s = parse(FLEET).expect("valid");
        let local = Host {
            name: defaults::HOST_NAME.into(),
            processes: every_process(4),
        };
        assert_eq!(s.hosts, vec![local.clone()]);
        assert!(s.is_one_host());
        assert_eq!(s.station_host(), &local);
        for p in every_process(4) {
            assert_eq!(s.host_index_of(p), Some(0), "{p}");
        }
        assert_eq!(s.host_of(ProcessId::Follower(5)), None);
        assert!(!s.to_resolved_toml().contains("hosts"));
        assert!(!s.to_fleet_toml().contains("hosts"));
        // The implicit host spelt out is the same scenario, and writes the same files.
        let all: Vec<String> = every_process(4).iter().map(|p| p.to_string()).collect();
        let all: Vec<&str> = all.iter().map(String::as_str).collect();
        let spelt = parse(&format!("{FLEET}{}", host("local", &all))).expect("valid");
        assert_eq!(spelt, s);
        assert_eq!(spelt.to_resolved_toml(), s.to_resolved_toml());
    }

    #[test]
    fn hosts_resolve_with_the_unlisted_on_the_first() {
        let text = format!(
            "{FLEET}{}{}",
            host("base", &["plant", "leader"]),
            host("shelf-a", &["follower-3", "follower-1"])
        );
        let s = parse(&text).expect("valid");
        let base = [ProcessId::Plant, ProcessId::Tracker, ProcessId::Leader];
        let mut base = base.to_vec();
        base.extend([ProcessId::Follower(2), ProcessId::Follower(4)]);
        assert_eq!(s.hosts[0].processes, base);
        assert_eq!(
            s.hosts[1].processes,
            [ProcessId::Follower(1), ProcessId::Follower(3)]
        );
        assert_eq!(
            s.host_of(ProcessId::Follower(3)).map(|h| h.name.as_str()),
            Some("shelf-a")
        );
        assert_eq!(s.host_index_of(ProcessId::Tracker), Some(0));
        assert_eq!(s.station_host().name, "base");
        assert!(!s.is_one_host());
        let back = parse(&s.to_resolved_toml()).expect("resolved file is valid");
        assert_eq!(back, s);
        let fleet = FleetScenario::parse_fleet(&s.to_fleet_toml(), Path::new("f")).expect("fleet");
        assert_eq!(fleet.hosts, s.hosts);
    }

    #[test]
    fn a_single_named_host_is_kept() {
        let s = parse(&format!("{FLEET}{}", host("base", &["plant"]))).expect("valid");
        assert_eq!(s.hosts.len(), 1);
        assert_eq!(s.hosts[0].processes, every_process(4));
        assert!(s.to_resolved_toml().contains("name = \"base\""));
        assert_eq!(parse(&s.to_resolved_toml()).expect("valid"), s);
    }

    #[test]
    fn an_unknown_process_is_refused_by_field() {
        for word in ["follower-5", "follower-0", "station", "Leader", ""] {
            let e = err(&format!(
                "{FLEET}{}{}",
                host("a", &["plant"]),
                host("b", &["leader", word])
            ));
            assert!(
                e.starts_with("hosts[1].processes[1] ")
                    && e.contains("not a process of this fleet"),
                "{word}: {e}"
            );
        }
    }

    #[test]
    fn a_process_on_two_hosts_is_refused_by_field() {
        let e = err(&format!(
            "{FLEET}{}{}",
            host("a", &["plant", "follower-2"]),
            host("b", &["leader", "tracker", "follower-2"])
        ));
        assert!(
            e.starts_with("hosts[1].processes[2] ") && e.contains("hosts[0]"),
            "{e}"
        );
        let e = err(&format!("{FLEET}{}", host("a", &["leader", "leader"])));
        assert!(
            e.starts_with("hosts[0].processes[1] ") && e.contains("twice"),
            "{e}"
        );
    }

    #[test]
    fn an_empty_host_is_refused_by_field() {
        let e = err(&format!(
            "{FLEET}{}{}",
            host("a", &["plant"]),
            host("b", &[])
        ));
        assert!(
            e.starts_with("hosts[1].processes ") && e.contains("empty"),
            "{e}"
        );
    }

    #[test]
    fn duplicate_host_names_are_refused_by_field() {
        let e = err(&format!(
            "{FLEET}{}{}{}",
            host("a", &["plant"]),
            host("b", &["leader"]),
            host("a", &["tracker"])
        ));
        assert!(
            e.starts_with("hosts[2].name ") && e.contains("hosts[0]"),
            "{e}"
        );
    }

    #[test]
    fn bad_host_names_are_refused_with_what_is_allowed() {
        let long = "a".repeat(MAX_HOST_NAME + 1);
        for name in [
            "",
            "Base",
            "shelf_a",
            "a/b",
            "a*",
            "**",
            "a b",
            "é",
            long.as_str(),
        ] {
            let e = err(&format!("{FLEET}{}", host(name, &["plant"])));
            assert!(
                e.starts_with("hosts[0].name ") && e.contains("a-z, 0-9 and '-'"),
                "{name:?}: {e}"
            );
        }
        let longest = "a".repeat(MAX_HOST_NAME);
        for name in ["base", "shelf-a", "0", longest.as_str()] {
            parse(&format!("{FLEET}{}", host(name, &["plant"]))).expect(name);
        }
    }

    fn fault(at: f64, target: &str, action: &str) -> String {
        format!("[[faults]]\nat = {at:?}\ntarget = \"{target}\"\naction = \"{action}\"\n")
    }

    /// Four followers over the station's host and two shelves, then `faults`.
    fn shelves(faults: &[String]) -> String {
        format!(
            "{FLEET}{}{}{}{}",
            host("base", &["plant"]),
            host("shelf-a", &["follower-1", "follower-2"]),
            host("shelf-b", &["follower-3"]),
            faults.concat()
        )
    }

    #[test]
    fn host_faults_resolve_to_the_host_s_index_and_read_back() {
        let s = parse(&shelves(&[
            fault(5.0, "host:shelf-a", "partition"),
            fault(6.0, "follower-3", "stop"),
            fault(7.0, "host:shelf-a", "heal"),
            fault(8.0, "host:shelf-b", "kill"),
        ]))
        .expect("valid");
        let targets: Vec<(FaultTarget, FaultAction)> =
            s.faults.iter().map(|f| (f.target, f.action)).collect();
        assert_eq!(
            targets,
            [
                (FaultTarget::Host(1), FaultAction::Partition),
                (
                    FaultTarget::Process(ProcessId::Follower(3)),
                    FaultAction::Stop
                ),
                (FaultTarget::Host(1), FaultAction::Heal),
                (FaultTarget::Host(2), FaultAction::Kill),
            ]
        );
        let again = parse(&s.to_resolved_toml()).expect("the resolved file is valid");
        assert_eq!(again.faults, s.faults);
        assert_eq!(s.fault_target_name(FaultTarget::Host(2)), "host:shelf-b");
    }

    #[test]
    fn host_faults_that_cannot_apply_are_refused_by_field() {
        let cases = [
            (
                vec![fault(1.0, "host:shelf-z", "kill")],
                "faults[0].target",
                "not a host of this scenario (hosts: base, shelf-a, shelf-b)",
            ),
            (
                vec![fault(1.0, "host:base", "partition")],
                "faults[0].target",
                "the station's host",
            ),
            (
                vec![fault(1.0, "host:shelf-a", "stop")],
                "faults[0].action",
                "kill, partition and heal",
            ),
            (
                vec![fault(1.0, "host:shelf-a", "restart")],
                "faults[0].action",
                "kill, partition and heal",
            ),
            (
                vec![fault(1.0, "follower-1", "partition")],
                "faults[0].action",
                "applies to a host",
            ),
            (
                vec![fault(1.0, "host:shelf-a", "heal")],
                "faults[0]",
                "not partitioned",
            ),
            (
                vec![
                    fault(1.0, "host:shelf-a", "partition"),
                    fault(2.0, "host:shelf-a", "partition"),
                ],
                "faults[1]",
                "partitioned already",
            ),
            (
                vec![
                    fault(3.0, "follower-3", "restart"),
                    fault(2.0, "host:shelf-b", "kill"),
                ],
                "faults[0]",
                "its host shelf-b is killed then",
            ),
            (
                vec![
                    fault(1.0, "host:shelf-a", "partition"),
                    fault(2.0, "follower-2", "kill"),
                ],
                "faults[1]",
                "its host shelf-a is partitioned then",
            ),
            (
                vec![
                    fault(1.0, "host:shelf-b", "kill"),
                    fault(2.0, "host:shelf-b", "kill"),
                ],
                "faults[1]",
                "killed before",
            ),
        ];
        for (faults, field, why) in cases {
            let e = err(&shelves(&faults));
            assert!(e.contains(field) && e.contains(why), "{faults:?}: {e}");
        }
        // On one host there is no host to name.
        let e = err(&format!("{FLEET}{}", fault(1.0, "host:local", "kill")));
        assert!(e.contains("the station's host"), "{e}");
    }

    #[test]
    fn unknown_keys_in_a_host_are_refused() {
        let e = err(&format!(
            "{FLEET}[[hosts]]\nname = \"a\"\nprocesses = [\"plant\"]\naddress = \"x\"\n"
        ));
        assert!(e.contains("address"), "{e}");
        let e = err(&format!("{FLEET}[[hosts]]\nprocesses = [\"plant\"]\n"));
        assert!(e.contains("name"), "{e}");
    }
}

/// docs/scenario.md's table "Fields and defaults", checked against `defaults`.
#[cfg(test)]
mod documented_defaults {
    use super::defaults::*;
    use super::{RawCpus, WaitStrategy};
    use serde::Serialize;

    /// A default as the table gives it: a TOML value, words (a default derived from another
    /// field), or none.
    #[derive(Debug)]
    enum Shown {
        Value(toml::Value),
        Text(String),
        Absent,
    }

    fn value<T: Serialize>(x: T) -> Shown {
        Shown::Value(toml::Value::try_from(x).expect("a default serialises"))
    }

    fn text(t: impl Into<String>) -> Shown {
        Shown::Text(t.into())
    }

    /// Every field the table lists, with the code's default.
    fn code() -> Vec<(&'static str, Shown)> {
        let spins = format!(
            "{} (doorbell), {} (hybrid)",
            WAIT.spin_us().unwrap_or(0),
            WaitStrategy::DEFAULT_SPIN_US
        );
        vec![
            ("name", value(NAME)),
            ("duration", value(DURATION)),
            ("seed", value(SEED)),
            ("clock.mode", value(CLOCK_MODE.as_str())),
            ("clock.speed", value(SPEED)),
            ("clock.lockstep_timeout", value(LOCKSTEP_TIMEOUT)),
            ("plant.rate_hz", value(PLANT_RATE_HZ)),
            ("plant.u_max", Shown::Absent),
            ("plant.v_max", Shown::Absent),
            ("plant.command_timeout", value(COMMAND_TIMEOUT)),
            ("plant.brake", value(BRAKE)),
            ("tracker.rate_hz", text("plant.rate_hz")),
            ("tracker.latency", value(LATENCY)),
            ("tracker.noise_std", value(NOISE_STD)),
            ("tracker.dropout", value(DROPOUT)),
            ("tracker.velocity", value(VELOCITY.as_str())),
            ("curve.kind", value(CURVE_KIND.as_str())),
            ("curve.center", value(CURVE_CENTER)),
            ("curve.radius", value(CURVE_RADIUS)),
            ("curve.semi_axes", Shown::Absent),
            ("leader.k", value(LEADER_K)),
            ("leader.b", value(LEADER_B)),
            ("leader.omega", value(LEADER_OMEGA)),
            ("leader.start", value(LEADER_START)),
            ("followers.count", value(FOLLOWER_COUNT)),
            ("followers.k1", value(FOLLOWER_K1)),
            ("followers.k2", value(FOLLOWER_K2)),
            ("followers.b", value(FOLLOWER_B)),
            ("followers.omega", value(FOLLOWER_OMEGA)),
            ("followers.centripetal", value(FOLLOWER_CENTRIPETAL)),
            ("followers.start_box", value(START_BOX)),
            ("followers.start", Shown::Absent),
            ("followers.leader_timeout", value(LEADER_TIMEOUT)),
            ("region.r_outer", value(R_OUTER)),
            ("region.r_inner", value(R_INNER)),
            ("avoidance.k", value(AVOIDANCE_K)),
            ("avoidance.sensing_range", value(SENSING_RANGE)),
            ("avoidance.safe_distance", value(SAFE_DISTANCE)),
            ("record.trajectory_interval", value(TRAJECTORY_INTERVAL)),
            ("record.mcap", value(MCAP)),
            (
                "summary.settle_after",
                text(format!("duration / {SETTLE_AFTER_DIVISOR}")),
            ),
            ("ipc.wait", value(WAIT.as_str())),
            ("ipc.spin_us", text(spins)),
            ("placement.cpus", value(RawCpus::of(&PLACEMENT.cpus))),
            ("placement.layout", value(PLACEMENT.layout.as_str())),
            (
                "[[hosts]]",
                text(format!("one host, \"{HOST_NAME}\", runs every process")),
            ),
            ("[[faults]]", Shown::Absent),
        ]
    }

    fn toml_value(text: &str) -> Option<toml::Value> {
        let mut table: toml::Table = toml::from_str(&format!("v = {text}")).ok()?;
        table.remove("v")
    }

    /// The rows of the table: a row may give several fields (`leader.k`, `leader.b`, …) and as
    /// many comma-separated defaults.
    fn doc() -> Vec<(String, Shown)> {
        let page = include_str!("../../docs/scenario.md");
        let table = page
            .split("\n## Fields and defaults\n")
            .nth(1)
            .and_then(|rest| rest.split("\n## ").next())
            .expect("docs/scenario.md has a section \"Fields and defaults\"");
        let mut rows = vec![];
        for line in table.lines().filter(|l| l.starts_with("| `")) {
            let cells: Vec<&str> = line.split('|').map(str::trim).collect();
            let fields: Vec<String> = cells[1]
                .split(", ")
                .map(|f| f.trim_matches('`').to_string())
                .collect();
            let default = cells[2].replace('`', "");
            if fields.len() == 1 {
                let shown = match toml_value(&default) {
                    Some(v) => Shown::Value(v),
                    None if default == "—" || default.starts_with("none") => Shown::Absent,
                    None => Shown::Text(default),
                };
                rows.push((fields[0].clone(), shown));
                continue;
            }
            let Some(toml::Value::Array(values)) = toml_value(&format!("[{default}]")) else {
                panic!("{line}: the defaults of several fields are a list of TOML values");
            };
            assert_eq!(values.len(), fields.len(), "{line}");
            rows.extend(fields.into_iter().zip(values.into_iter().map(Shown::Value)));
        }
        rows
    }

    /// Numbers compare as numbers (`1000` is `1000.0`), everything else literally.
    fn same(a: &toml::Value, b: &toml::Value) -> bool {
        use toml::Value::{Array, Float, Integer, Table};
        match (a, b) {
            (Integer(_) | Float(_), Integer(_) | Float(_)) => number(a) == number(b),
            (Array(a), Array(b)) => a.len() == b.len() && a.iter().zip(b).all(|(a, b)| same(a, b)),
            (Table(a), Table(b)) => {
                a.len() == b.len() && a.iter().all(|(k, v)| b.get(k).is_some_and(|w| same(v, w)))
            }
            _ => a == b,
        }
    }

    fn number(v: &toml::Value) -> Option<f64> {
        match v {
            toml::Value::Integer(i) => Some(*i as f64),
            toml::Value::Float(x) => Some(*x),
            _ => None,
        }
    }

    fn agree(doc: &Shown, code: &Shown) -> bool {
        match (doc, code) {
            (Shown::Value(a), Shown::Value(b)) => same(a, b),
            (Shown::Text(a), Shown::Text(b)) => a == b,
            (Shown::Absent, Shown::Absent) => true,
            _ => false,
        }
    }

    #[test]
    fn the_documented_defaults_are_the_code_s() {
        let doc = doc();
        let code = code();
        for (field, shown) in &doc {
            let Some((_, default)) = code.iter().find(|(f, _)| f == field) else {
                panic!("docs/scenario.md gives a default for {field}, which the code has not");
            };
            assert!(
                agree(shown, default),
                "docs/scenario.md: {field} defaults to {shown:?}, the code to {default:?}"
            );
        }
        for (field, _) in &code {
            let times = doc.iter().filter(|(f, _)| f == field).count();
            assert_eq!(times, 1, "docs/scenario.md lists {field} {times} times");
        }
    }

    #[test]
    fn a_wrong_default_in_the_table_is_caught() {
        let wrong = |text: &str| Shown::Value(toml_value(text).expect("TOML"));
        assert!(!agree(&wrong("61.0"), &value(DURATION)));
        assert!(agree(&wrong("60"), &value(DURATION)));
        assert!(!agree(&wrong("\"realtime\""), &value(CLOCK_MODE.as_str())));
        assert!(!agree(
            &wrong("{ min = [-150.0, -150.0], max = [150.0, 151.0] }"),
            &value(START_BOX)
        ));
        let code = code();
        let settle = code.iter().find(|(f, _)| *f == "summary.settle_after");
        assert!(!agree(&text("duration / 3"), &settle.expect("listed").1));
    }
}
