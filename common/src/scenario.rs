//! Scenario files (docs/scenario.md), in two stages: a raw serde model that refuses
//! unknown keys, then a validated, resolved `Scenario` that every process uses.

use crate::control::{Barrier, CurveSpec, FollowerGains, LeaderGains, Ring};
use crate::id::ProcessId;
pub use crate::ipc::WaitStrategy;
use crate::placement::{Cpus, Layout, Placement};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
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

/// A number for every follower, or one per follower.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PerFollower {
    One(f64),
    Each(Vec<f64>),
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
    pub faults: Vec<RawFault>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawClock {
    pub mode: Option<String>,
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
    pub velocity: Option<String>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCurve {
    pub kind: Option<String>,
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
    pub wait: Option<String>,
    pub spin_us: Option<f64>,
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawPlacement {
    pub cpus: Option<RawCpus>,
    pub layout: Option<String>,
}

/// `"auto"` or a list of CPU numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum RawCpus {
    Word(String),
    List(Vec<i64>),
}

#[derive(Debug, Clone, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFault {
    pub at: f64,
    pub target: String,
    pub action: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClockMode {
    Lockstep,
    Realtime,
}

impl ClockMode {
    pub fn as_str(self) -> &'static str {
        match self {
            ClockMode::Lockstep => "lockstep",
            ClockMode::Realtime => "realtime",
        }
    }
}

impl std::str::FromStr for ClockMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "lockstep" => Ok(ClockMode::Lockstep),
            "realtime" => Ok(ClockMode::Realtime),
            other => Err(format!(
                "unknown clock mode \"{other}\", expected \"lockstep\" or \"realtime\""
            )),
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum VelocityMode {
    /// The true velocity, as if the camera measured it perfectly.
    Ideal,
    /// Differences of consecutive measured positions, as a real camera.
    Difference,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultAction {
    Kill,
    Stop,
    Continue,
    Restart,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Fault {
    pub at: f64,
    pub target: String,
    pub action: FaultAction,
}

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

    pub fn from_raw(raw: RawScenario, ov: &Overrides) -> Result<Scenario, ScenarioError> {
        let name = raw.name.clone().unwrap_or_else(|| "scenario".to_string());
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
        {
            return Err(invalid(
                "name",
                format!(
                    "\"{name}\" must be non-empty and use only letters, digits, '-', '_' and '.'"
                ),
            ));
        }
        let duration = positive("duration", ov.duration.or(raw.duration).unwrap_or(60.0))?;
        let seed = raw.seed.unwrap_or(1);

        let clock = raw.clock.clone().unwrap_or_default();
        let mode = match (ov.clock, clock.mode.as_deref()) {
            (Some(m), _) => m,
            (None, None) => ClockMode::Lockstep,
            (None, Some(s)) => s.parse().map_err(|e: String| invalid("clock.mode", e))?,
        };
        let speed = positive("clock.speed", ov.speed.or(clock.speed).unwrap_or(1.0))?;
        let lockstep_timeout = positive(
            "clock.lockstep_timeout",
            clock.lockstep_timeout.unwrap_or(2.0),
        )?;

        let p = raw.plant.clone().unwrap_or_default();
        let plant_rate = rate("plant.rate_hz", p.rate_hz.unwrap_or(1000.0))?;
        let plant = PlantSpec {
            rate_hz: plant_rate,
            u_max: p.u_max.map(|x| positive("plant.u_max", x)).transpose()?,
            v_max: p.v_max.map(|x| positive("plant.v_max", x)).transpose()?,
            command_timeout: positive("plant.command_timeout", p.command_timeout.unwrap_or(0.2))?,
            brake: non_negative("plant.brake", p.brake.unwrap_or(5.0))?,
        };
        let duration_ticks = whole_ticks("duration", duration, plant_rate)?;
        if duration_ticks == 0 {
            return Err(invalid(
                "duration",
                format!("{duration} s is shorter than one plant tick (1/{plant_rate} s)"),
            ));
        }
        tick_count("plant.command_timeout", plant.command_timeout, plant_rate)?;
        if lockstep_timeout > MAX_WALL_SECONDS {
            return Err(invalid(
                "clock.lockstep_timeout",
                format!("{lockstep_timeout} s is longer than the {MAX_WALL_SECONDS:e} s a process can wait"),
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

        let t = raw.tracker.clone().unwrap_or_default();
        let tracker_rate = rate("tracker.rate_hz", t.rate_hz.unwrap_or(plant_rate as f64))?;
        if plant_rate % tracker_rate != 0 {
            return Err(invalid(
                "tracker.rate_hz",
                format!(
                    "{tracker_rate} Hz must divide plant.rate_hz = {plant_rate} Hz, so frames fall on plant ticks"
                ),
            ));
        }
        let latency = non_negative("tracker.latency", t.latency.unwrap_or(0.0))?;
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
        let dropout = non_negative("tracker.dropout", t.dropout.unwrap_or(0.0))?;
        if dropout >= 1.0 {
            return Err(invalid(
                "tracker.dropout",
                format!("is a probability in [0, 1), got {dropout}"),
            ));
        }
        let velocity = match t.velocity.as_deref().unwrap_or("ideal") {
            "ideal" => VelocityMode::Ideal,
            "difference" => VelocityMode::Difference,
            other => {
                return Err(invalid(
                    "tracker.velocity",
                    format!("unknown mode \"{other}\", expected \"ideal\" or \"difference\""),
                ))
            }
        };
        let tracker = TrackerSpec {
            rate_hz: tracker_rate,
            latency,
            noise_std: non_negative("tracker.noise_std", t.noise_std.unwrap_or(0.0))?,
            dropout,
            velocity,
        };

        let c = raw.curve.clone().unwrap_or_default();
        let center = finite2("curve.center", c.center.unwrap_or([0.0, 0.0]))?;
        let curve = match c.kind.as_deref().unwrap_or("circle") {
            "circle" => {
                if c.semi_axes.is_some() {
                    return Err(invalid(
                        "curve.semi_axes",
                        "is for kind = \"ellipse\"; a circle takes radius",
                    ));
                }
                CurveSpec::Circle {
                    center,
                    radius: positive("curve.radius", c.radius.unwrap_or(200.0))?,
                }
            }
            "ellipse" => {
                if c.radius.is_some() {
                    return Err(invalid(
                        "curve.radius",
                        "is for kind = \"circle\"; an ellipse takes semi_axes = [a, b]",
                    ));
                }
                let ax = c.semi_axes.ok_or_else(|| {
                    invalid("curve.semi_axes", "is required for kind = \"ellipse\"")
                })?;
                CurveSpec::Ellipse {
                    center,
                    semi_axes: [
                        positive("curve.semi_axes[0]", ax[0])?,
                        positive("curve.semi_axes[1]", ax[1])?,
                    ],
                }
            }
            other => {
                return Err(invalid(
                    "curve.kind",
                    format!("unknown curve \"{other}\", expected \"circle\" or \"ellipse\""),
                ))
            }
        };

        let l = raw.leader.clone().unwrap_or_default();
        let leader = LeaderGains {
            k: positive("leader.k", l.k.unwrap_or(5e-5))?,
            b: positive("leader.b", l.b.unwrap_or(5.0))?,
            omega: finite("leader.omega", l.omega.unwrap_or(20.0))?,
        };
        let leader_start = finite2("leader.start", l.start.unwrap_or([5.0, 3.0]))?;

        let f = raw.followers.clone().unwrap_or_default();
        let count = f.count.unwrap_or(8);
        if count < 1 {
            return Err(invalid(
                "followers.count",
                format!("must be at least 1, got {count}"),
            ));
        }
        if count > 4096 {
            return Err(invalid(
                "followers.count",
                format!("{count} is more than 4096"),
            ));
        }
        let n = count as usize;
        let k1 = positive("followers.k1", f.k1.unwrap_or(6.0))?;
        let k2 = positive("followers.k2", f.k2.unwrap_or(6.0))?;
        let b = per_follower("followers.b", f.b.as_ref(), 2.0, n)?;
        for (i, x) in b.iter().enumerate() {
            positive(&format!("followers.b[{i}]"), *x)?;
        }
        let omega = per_follower("followers.omega", f.omega.as_ref(), 100.0, n)?;
        let centripetal = per_follower("followers.centripetal", f.centripetal.as_ref(), 0.0, n)?;
        let starts: Vec<[f64; 2]> = match (&f.start, &f.start_box) {
            (Some(_), Some(_)) => {
                return Err(invalid(
                    "followers.start",
                    "and followers.start_box exclude each other; give one",
                ))
            }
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
                list.clone()
            }
            (None, bx) => {
                let bx = bx.clone().unwrap_or(RawBox {
                    min: [-150.0, -150.0],
                    max: [150.0, 150.0],
                });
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
                (0..n)
                    .map(|_| {
                        [
                            rng.gen_range(bx.min[0]..bx.max[0]),
                            rng.gen_range(bx.min[1]..bx.max[1]),
                        ]
                    })
                    .collect()
            }
        };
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

        let leader_timeout = positive("followers.leader_timeout", f.leader_timeout.unwrap_or(0.5))?;

        let r = raw.region.clone().unwrap_or_default();
        let ring = Ring {
            r_outer: positive("region.r_outer", r.r_outer.unwrap_or(60.0))?,
            r_inner: positive("region.r_inner", r.r_inner.unwrap_or(20.0))?,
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

        let a = raw.avoidance.clone().unwrap_or_default();
        let barrier = Barrier {
            k: non_negative("avoidance.k", a.k.unwrap_or(20.0))?,
            sensing_range: positive("avoidance.sensing_range", a.sensing_range.unwrap_or(25.0))?,
            safe_distance: positive("avoidance.safe_distance", a.safe_distance.unwrap_or(10.0))?,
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

        let rec = raw.record.clone().unwrap_or_default();
        let trajectory_interval = positive(
            "record.trajectory_interval",
            rec.trajectory_interval.unwrap_or(0.1),
        )?;
        if whole_ticks(
            "record.trajectory_interval",
            trajectory_interval,
            plant_rate,
        )? == 0
        {
            return Err(invalid(
                "record.trajectory_interval",
                format!(
                    "{trajectory_interval} s is shorter than one plant tick (1/{plant_rate} s)"
                ),
            ));
        }
        let record_mcap = ov.record || rec.mcap.unwrap_or(false);

        let s = raw.summary.clone().unwrap_or_default();
        let mut settle_after = non_negative(
            "summary.settle_after",
            s.settle_after.unwrap_or(duration / 2.0),
        )?;
        // A shorter run asked for on the command line still gets a settled half to check.
        if settle_after >= duration && ov.duration.is_some() {
            settle_after = duration / 2.0;
        }
        if settle_after >= duration {
            return Err(invalid(
                "summary.settle_after",
                format!("{settle_after} s must be before the end of the run ({duration} s)"),
            ));
        }

        let ipc = raw.ipc.clone().unwrap_or_default();
        let wait: WaitStrategy = ipc
            .wait
            .as_deref()
            .unwrap_or("doorbell")
            .parse()
            .map_err(|e: String| invalid("ipc.wait", e))?;
        let wait = match (wait, ipc.spin_us) {
            (w, None) => w,
            (w, Some(us)) => {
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
                if us.fract() != 0.0 || us > 1_000_000.0 {
                    return Err(invalid(
                        "ipc.spin_us",
                        format!("must be a whole number of µs up to 1e6, got {us}"),
                    ));
                }
                w.with_spin(us as u32).unwrap_or(w)
            }
        };

        let mut faults = Vec::new();
        for (i, fault) in raw.faults.iter().enumerate() {
            let field = format!("faults[{i}]");
            non_negative(&format!("{field}.at"), fault.at)?;
            if fault.at > duration {
                return Err(invalid(
                    format!("{field}.at"),
                    format!("{} s is after the end of the run ({duration} s)", fault.at),
                ));
            }
            let action = match fault.action.as_str() {
                "kill" => FaultAction::Kill,
                "stop" => FaultAction::Stop,
                "continue" => FaultAction::Continue,
                "restart" => FaultAction::Restart,
                other => {
                    return Err(invalid(
                        format!("{field}.action"),
                        format!(
                            "unknown action \"{other}\", expected kill, stop, continue or restart"
                        ),
                    ))
                }
            };
            if fault_target_index(&fault.target, n).is_none() {
                return Err(invalid(
                    format!("{field}.target"),
                    format!(
                        "\"{}\" is not a process of this fleet (leader, follower-1 … follower-{n}, tracker)",
                        fault.target
                    ),
                ));
            }
            faults.push(Fault {
                at: fault.at,
                target: fault.target.clone(),
                action,
            });
        }
        faults.sort_by(|a, b| a.at.total_cmp(&b.at));

        Ok(Scenario {
            name,
            duration,
            seed,
            clock: mode,
            speed,
            lockstep_timeout,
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
            placement: placement(&raw, ov)?,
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
        let each = |f: &dyn Fn(&FollowerSpec) -> f64| {
            PerFollower::Each(self.followers.iter().map(f).collect())
        };
        let (kind, radius, semi_axes, center) = match self.curve {
            CurveSpec::Circle { center, radius } => ("circle", Some(radius), None, center),
            CurveSpec::Ellipse { center, semi_axes } => ("ellipse", None, Some(semi_axes), center),
        };
        RawScenario {
            name: Some(self.name.clone()),
            duration: Some(self.duration),
            seed: Some(self.seed),
            clock: Some(RawClock {
                mode: Some(self.clock.as_str().to_string()),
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
                velocity: Some(
                    match self.tracker.velocity {
                        VelocityMode::Ideal => "ideal",
                        VelocityMode::Difference => "difference",
                    }
                    .to_string(),
                ),
            }),
            curve: Some(RawCurve {
                kind: Some(kind.to_string()),
                center: Some(center),
                radius,
                semi_axes,
            }),
            leader: Some(RawLeader {
                k: Some(self.leader.k),
                b: Some(self.leader.b),
                omega: Some(self.leader.omega),
                start: Some(self.leader_start),
            }),
            followers: Some(RawFollowers {
                count: Some(self.followers.len() as i64),
                k1: Some(self.followers[0].gains.k1),
                k2: Some(self.followers[0].gains.k2),
                b: Some(each(&|f| f.gains.b)),
                omega: Some(each(&|f| f.gains.omega)),
                centripetal: Some(each(&|f| f.gains.centripetal)),
                start_box: None,
                start: Some(self.followers.iter().map(|f| f.start).collect()),
                leader_timeout: Some(self.leader_timeout),
            }),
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
                wait: Some(self.wait.as_str().to_string()),
                spin_us: self.wait.spin_us().map(f64::from),
            }),
            placement: Some(RawPlacement {
                cpus: Some(match &self.placement.cpus {
                    Cpus::Auto => RawCpus::Word("auto".into()),
                    Cpus::List(l) => RawCpus::List(l.iter().map(|c| *c as i64).collect()),
                }),
                layout: Some(self.placement.layout.as_str().to_string()),
            }),
            faults: self
                .faults
                .iter()
                .map(|f| RawFault {
                    at: f.at,
                    target: f.target.clone(),
                    action: match f.action {
                        FaultAction::Kill => "kill",
                        FaultAction::Stop => "stop",
                        FaultAction::Continue => "continue",
                        FaultAction::Restart => "restart",
                    }
                    .to_string(),
                })
                .collect(),
        }
    }
}

/// The liveness index of a fault target: the robot id for `leader` (0) and `follower-<i>`
/// (1 ≤ i ≤ n), n + 1 for `tracker`.
/// `[placement]` and its overrides (`--cpus`, `--placement`). Whether the machine has the CPUs
/// is for the station to check, on the machine that runs the fleet.
fn placement(raw: &RawScenario, ov: &Overrides) -> Result<Placement, ScenarioError> {
    let p = raw.placement.clone().unwrap_or_default();
    let default = Placement::default_for_all();
    let layout = match (ov.layout, p.layout.as_deref()) {
        (Some(l), _) => l,
        (None, Some(l)) => l
            .parse()
            .map_err(|e: String| invalid("placement.layout", e))?,
        (None, None) => default.layout,
    };
    let (field, cpus) = match (&ov.cpus, &p.cpus) {
        (Some(l), _) => ("--cpus", Cpus::List(l.clone())),
        (None, None) => ("placement.cpus", default.cpus),
        (None, Some(RawCpus::Word(w))) if w == "auto" => ("placement.cpus", Cpus::Auto),
        (None, Some(RawCpus::Word(w))) => {
            return Err(invalid(
                "placement.cpus",
                format!("\"{w}\" is neither \"auto\" nor a list of CPU numbers"),
            ))
        }
        (None, Some(RawCpus::List(l))) => {
            let cpus = l
                .iter()
                .map(|&c| usize::try_from(c))
                .collect::<Result<Vec<_>, _>>()
                .map_err(|_| invalid("placement.cpus", format!("{l:?} has a negative CPU")))?;
            ("placement.cpus", Cpus::List(cpus))
        }
    };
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

/// The index of a fault target in a fleet of `n` followers: its robot id, or n + 1 for the
/// tracker. The plant is not a fault target: without it there is no world to fault.
pub fn fault_target_index(target: &str, n: usize) -> Option<usize> {
    match target.parse().ok()? {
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
        let s = parse("").expect("defaults are valid");
        assert_eq!(s.followers.len(), 8);
        assert_eq!(s.clock, ClockMode::Lockstep);
        assert_eq!(s.plant.rate_hz, 1000);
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

    #[test]
    fn fault_targets_are_recognised() {
        assert_eq!(fault_target_index("leader", 3), Some(0));
        assert_eq!(fault_target_index("follower-3", 3), Some(3));
        assert_eq!(fault_target_index("tracker", 3), Some(4));
        assert_eq!(fault_target_index("follower-4", 3), None);
        assert_eq!(fault_target_index("follower-0", 3), None);
        assert_eq!(fault_target_index("follower-+1", 3), None);
        assert_eq!(
            fault_target_index("follower-01", 3),
            None,
            "one spelling per process"
        );
        assert_eq!(fault_target_index("plant", 3), None);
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
