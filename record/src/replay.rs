//! `ringleader replay RECORDING`: republishes a recording's `plant/state`, poses and leader
//! broadcast on iceoryx2, in a fresh domain of its own, paced by the messages' log time
//! (simulated time) at `--speed` simulated seconds per wall second, so that viewers and external
//! clients can watch a run again. The run folder gets `config/iceoryx2.toml` and
//! `scenario.resolved.toml` as a run's does.

use crate::file;
use crate::RecordError;
use common::domain::Domain;
use common::ipc::{self, names, Outbox, Svc};
use common::messages::*;
use common::process::RunError;
use common::scenario::{Overrides, Scenario};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::PortFactory;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct ReplayOptions {
    pub recording: PathBuf,
    pub run_dir: Option<PathBuf>,
    pub speed: f64,
    /// Start at once instead of waiting for a first subscriber on `plant/state`.
    pub no_wait: bool,
}

#[derive(Debug, Clone, Default)]
pub struct ReplayReport {
    pub run_dir: PathBuf,
    pub plant_states: u64,
    pub poses: u64,
    pub leader_states: u64,
    pub simulated_seconds: f64,
    pub interrupted: bool,
}

fn bad(path: &Path, what: impl std::fmt::Display) -> RunError {
    RecordError::Unreadable {
        path: path.to_path_buf(),
        what: what.to_string(),
    }
    .into()
}

/// The resolved scenario a recording carries as an attachment.
fn scenario_of(path: &Path, buf: &[u8]) -> Result<(Scenario, String), RunError> {
    let summary = mcap::read::Summary::read(buf)
        .map_err(|e| bad(path, format!("not a readable MCAP file: {e}")))?
        .ok_or_else(|| bad(path, "no summary section (was the recording finished?)"))?;
    for index in &summary.attachment_indexes {
        if index.name == common::process::files::RESOLVED_SCENARIO {
            let a = mcap::read::attachment(buf, index).map_err(|e| bad(path, e))?;
            let text = String::from_utf8_lossy(&a.data).to_string();
            let s = Scenario::parse(&text, path, &Overrides::default())?;
            return Ok((s, text));
        }
    }
    Err(bad(
        path,
        "no scenario.resolved.toml attachment: not a ringleader recording",
    ))
}

fn num(v: &Value, k: &str) -> f64 {
    v.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN)
}
fn int(v: &Value, k: &str) -> u64 {
    v.get(k).and_then(Value::as_u64).unwrap_or(0)
}
fn flag(v: &Value, k: &str) -> u32 {
    v.get(k).and_then(Value::as_bool).unwrap_or(false) as u32
}

/// A `/plant/state` message back as the wire types; None when it is malformed.
pub fn plant_state_of(v: &Value) -> Option<(PlantStateHeader, Vec<RobotState>)> {
    let robots: Vec<RobotState> = v
        .get("robots")?
        .as_array()?
        .iter()
        .map(|r| RobotState {
            q: [num(r, "x"), num(r, "y")],
            v: [num(r, "vx"), num(r, "vy")],
            u: [num(r, "ux"), num(r, "uy")],
            status: int(r, "status") as u32,
            robot: int(r, "robot") as u32,
        })
        .collect();
    let header = PlantStateHeader {
        tick: v.get("tick")?.as_u64()?,
        t: v.get("t")?.as_f64()?,
        stamp_ns: monotonic_ns(),
        robots: robots.len() as u32,
        finished: flag(v, "finished"),
    };
    Some((header, robots))
}

pub fn pose_of(v: &Value) -> Option<Pose> {
    Some(Pose {
        frame: v.get("frame")?.as_u64()?,
        t_capture: num(v, "t_capture"),
        stamp_ns: monotonic_ns(),
        q: [num(v, "x"), num(v, "y")],
        v: [num(v, "vx"), num(v, "vy")],
        robot: v.get("robot")?.as_u64()? as u32,
        valid: flag(v, "valid"),
    })
}

pub fn leader_state_of(v: &Value) -> Option<LeaderState> {
    Some(LeaderState {
        frame: v.get("frame")?.as_u64()?,
        t_capture: num(v, "t_capture"),
        stamp_ns: monotonic_ns(),
        heartbeat: int(v, "heartbeat"),
        q: [num(v, "x"), num(v, "y")],
        v: [num(v, "vx"), num(v, "vy")],
        valid: flag(v, "valid"),
        _pad: 0,
    })
}

struct Ports {
    state: Publisher<Svc, [RobotState], PlantStateHeader>,
    state_event: iceoryx2::port::notifier::Notifier<Svc>,
    state_service: ipc::StateFactory,
    poses: Vec<Outbox<Pose>>,
    leader: Outbox<LeaderState>,
}

/// Sleeps until `deadline` in slices, so that SIGINT/SIGTERM end the wait. False on a signal.
fn sleep_until(deadline: Instant) -> bool {
    loop {
        if ipc::termination_requested() {
            return false;
        }
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return true;
        }
        std::thread::sleep(left.min(Duration::from_millis(100)));
    }
}

pub fn replay(opts: &ReplayOptions) -> Result<ReplayReport, RunError> {
    if !(opts.speed.is_finite() && opts.speed > 0.0) {
        return Err(common::scenario::ScenarioError::Invalid {
            field: "--speed".into(),
            message: format!("must be a positive number, got {}", opts.speed),
        }
        .into());
    }
    let path = &opts.recording;
    let buf = std::fs::read(path).map_err(RunError::io(format!("reading {}", path.display())))?;
    let (s, resolved) = scenario_of(path, &buf)?;
    let run_dir = opts
        .run_dir
        .clone()
        .unwrap_or_else(|| common::run_folder::default_run_dir(&format!("{}-replay", s.name)));
    common::run_folder::prepare_run_dir(&run_dir)?;
    std::fs::write(
        run_dir.join(common::process::files::RESOLVED_SCENARIO),
        resolved,
    )
    .map_err(RunError::io("writing the resolved scenario"))?;
    let (domain, config) = Domain::install(&run_dir)?;
    let result = publish_all(opts, &s, &buf, &config, &run_dir);
    domain.remove_checked(&config, "the replay");
    result
}

fn publish_all(
    opts: &ReplayOptions,
    s: &Scenario,
    buf: &[u8],
    config: &iceoryx2::config::Config,
    run_dir: &Path,
) -> Result<ReplayReport, RunError> {
    let lim = ipc::Limits::new(s.robot_count());
    let n = s.robot_count();
    let node = ipc::create_node(config, "replay")?;
    let state_service = ipc::open_plant_state(&node, &lim)?;
    let ports = Ports {
        state: ipc::ctx(
            state_service
                .publisher_builder()
                .initial_max_slice_len(n)
                .create(),
            || "replay: publisher on plant/state".into(),
        )?,
        state_event: ipc::notifier(&node, &lim, names::PLANT_STATE, lim.event_one_to_one())?,
        state_service,
        poses: (0..n)
            .map(|i| common::services::pose(i).outbox(&node, &lim))
            .collect::<Result<_, _>>()?,
        leader: common::services::leader_state().outbox(&node, &lim)?,
    };
    let mut report = ReplayReport {
        run_dir: run_dir.to_path_buf(),
        ..Default::default()
    };
    if !opts.no_wait {
        tracing::info!(
            config = %ipc::config_file(run_dir).display(),
            "waiting for a subscriber on plant/state"
        );
        while ports.state_service.dynamic_config().number_of_subscribers() == 0 {
            if !sleep_until(Instant::now() + Duration::from_millis(50)) {
                report.interrupted = true;
                return Ok(report);
            }
        }
    }

    let stream = mcap::MessageStream::new(buf)
        .map_err(|e| bad(&opts.recording, format!("not a readable MCAP file: {e}")))?;
    let started = Instant::now();
    let mut first: Option<u64> = None;
    let plant_state = file::Topic::PlantState.name();
    let leader_state = file::Topic::LeaderState.name();
    for message in stream {
        let message = message.map_err(|e| bad(&opts.recording, e))?;
        let topic = message.channel.topic.as_str();
        let is_pose = topic.starts_with("/robot/") && topic.ends_with("/pose");
        if topic != plant_state && topic != leader_state && !is_pose {
            continue;
        }
        let Ok(v) = serde_json::from_slice::<Value>(&message.data) else {
            continue;
        };
        let t0 = *first.get_or_insert(message.log_time);
        let due =
            Duration::from_secs_f64(message.log_time.saturating_sub(t0) as f64 / 1e9 / opts.speed);
        if !sleep_until(started + due) {
            report.interrupted = true;
            break;
        }
        report.simulated_seconds = message.log_time as f64 / 1e9;
        if topic == plant_state {
            let Some((header, robots)) = plant_state_of(&v) else {
                continue;
            };
            let sample = ipc::ctx(ports.state.loan_slice_uninit(robots.len()), || {
                "replay: loan plant/state".into()
            })?;
            let mut sample = sample;
            *sample.user_header_mut() = header;
            let sample = sample.write_from_fn(|i| robots[i]);
            ipc::ctx(sample.send(), || "replay: send plant/state".into())?;
            ipc::ctx(ports.state_event.notify(), || {
                "replay: notify plant/state".into()
            })?;
            report.plant_states += 1;
        } else if topic == leader_state {
            if let Some(l) = leader_state_of(&v) {
                ports.leader.send(l)?;
                report.leader_states += 1;
            }
        } else if let Some(p) = pose_of(&v) {
            if let Some(outbox) = ports.poses.get(p.robot as usize) {
                outbox.send(p)?;
                report.poses += 1;
            }
        }
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recorded_messages_decode_back_to_the_wire_types() {
        let h = PlantStateHeader {
            tick: 12,
            t: 0.012,
            stamp_ns: 5,
            robots: 1,
            finished: 1,
        };
        let r = RobotState {
            q: [1.25, -3.5],
            v: [0.1, 0.2],
            u: [7.0, -8.0],
            status: status::U_SATURATED,
            robot: 0,
        };
        let v: Value = serde_json::from_slice(&file::plant_state_json(&h, &[r])).expect("JSON");
        let (h2, robots) = plant_state_of(&v).expect("decodes");
        assert_eq!((h2.tick, h2.t, h2.finished, h2.robots), (12, 0.012, 1, 1));
        assert_eq!(robots, vec![r]);
        let p = Pose {
            frame: 3,
            t_capture: 0.003,
            stamp_ns: 1,
            q: [4.0, 5.0],
            v: [6.0, 7.0],
            robot: 2,
            valid: 1,
        };
        let back =
            pose_of(&serde_json::from_slice(&file::pose_json(&p)).expect("JSON")).expect("decodes");
        assert_eq!(
            (back.frame, back.q, back.v, back.robot, back.valid),
            (3, p.q, p.v, 2, 1)
        );
        assert!(plant_state_of(&serde_json::json!({"tick": 1})).is_none());
    }
}
