//! `ringleader replay RECORDING`: republishes a recording's `plant/state`, poses and leader
//! broadcast on iceoryx2, in a fresh domain of its own, paced by the messages' log time
//! (simulated time) at `--speed` simulated seconds per wall second, so that viewers and external
//! clients can watch a run again. The run folder gets `config/iceoryx2.toml` and
//! `scenario.resolved.toml` as a run's does.

use crate::file::Topic;
use crate::messages::{LeaderStateJson, PlantStateJson, PoseJson};
use crate::RecordError;
use common::domain::Domain;
use common::ipc::{self, names, Outbox, Svc};
use common::messages::*;
use common::process::RunError;
use common::scenario::{Overrides, Scenario};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::PortFactory;
use serde::de::DeserializeOwned;
use std::collections::HashMap;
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

/// A message decoded as `T`, or the error naming its topic, log time and the field that does
/// not decode.
fn decode<T: DeserializeOwned>(path: &Path, message: &mcap::Message) -> Result<T, RunError> {
    let mut de = serde_json::Deserializer::from_slice(&message.data);
    serde_path_to_error::deserialize(&mut de)
        .map_err(|e| {
            let field = e.path().to_string();
            // serde_path_to_error writes "." for the root and "?" where it lost track.
            let field = if field == "." || field == "?" {
                String::new()
            } else {
                field
            };
            (field, e.into_inner())
        })
        .and_then(|v| de.end().map(|()| v).map_err(|e| (String::new(), e)))
        .map_err(|(field, source)| {
            RecordError::Message {
                path: path.to_path_buf(),
                topic: message.channel.topic.clone(),
                log_time: message.log_time,
                field,
                source,
            }
            .into()
        })
}

/// What the replay republishes, back as the wire types.
enum Replayed {
    State(PlantStateHeader, Vec<RobotState>),
    Pose(Pose),
    Leader(LeaderState),
}

impl Replayed {
    /// The message on `topic`, stamped now (None: a topic the replay does not republish).
    fn decode(
        path: &Path,
        topic: Topic,
        message: &mcap::Message,
    ) -> Result<Option<Self>, RunError> {
        let now = monotonic_ns();
        Ok(Some(match topic {
            Topic::PlantState => {
                let (h, robots) = decode::<PlantStateJson>(path, message)?.to_wire(now);
                Replayed::State(h, robots)
            }
            Topic::Pose(_) => Replayed::Pose(decode::<PoseJson>(path, message)?.to_wire(now)),
            Topic::LeaderState => {
                Replayed::Leader(decode::<LeaderStateJson>(path, message)?.to_wire(now))
            }
            _ => return Ok(None),
        }))
    }
}

struct Ports {
    state: Publisher<Svc, [RobotState], PlantStateHeader>,
    state_event: iceoryx2::port::notifier::Notifier<Svc>,
    state_service: ipc::StateFactory,
    poses: Vec<Outbox<Pose>>,
    leader: Outbox<LeaderState>,
}

impl Ports {
    fn open(node: &iceoryx2::node::Node<Svc>, s: &Scenario) -> Result<Self, RunError> {
        let lim = ipc::Limits::new(s.robot_count());
        let n = s.robot_count();
        let state_service = ipc::open_plant_state(node, &lim)?;
        Ok(Ports {
            state: ipc::ctx(
                state_service
                    .publisher_builder()
                    .initial_max_slice_len(n)
                    .create(),
                || "replay: publisher on plant/state".into(),
            )?,
            state_event: ipc::notifier(node, &lim, names::PLANT_STATE, lim.event_one_to_one())?,
            state_service,
            poses: (0..n)
                .map(|i| common::services::pose(i).outbox(node, &lim))
                .collect::<Result<_, _>>()?,
            leader: common::services::leader_state().outbox(node, &lim)?,
        })
    }

    /// Waits for a first subscriber on `plant/state`; false when a signal ended the wait.
    fn wait_for_subscriber(&self, run_dir: &Path) -> bool {
        tracing::info!(
            config = %ipc::config_file(run_dir).display(),
            "waiting for a subscriber on plant/state"
        );
        while self.state_service.dynamic_config().number_of_subscribers() == 0 {
            if !sleep_until(Instant::now() + Duration::from_millis(50)) {
                return false;
            }
        }
        true
    }

    fn publish(&self, m: Replayed, report: &mut ReplayReport) -> Result<(), RunError> {
        match m {
            Replayed::State(header, robots) => {
                let mut sample = ipc::ctx(self.state.loan_slice_uninit(robots.len()), || {
                    "replay: loan plant/state".into()
                })?;
                *sample.user_header_mut() = header;
                let sample = sample.write_from_fn(|i| robots[i]);
                ipc::ctx(sample.send(), || "replay: send plant/state".into())?;
                ipc::ctx(self.state_event.notify(), || {
                    "replay: notify plant/state".into()
                })?;
                report.plant_states += 1;
            }
            Replayed::Leader(l) => {
                self.leader.send(l)?;
                report.leader_states += 1;
            }
            Replayed::Pose(p) => {
                // A robot outside the recorded fleet has no topic to go to.
                if let Some(outbox) = self.poses.get(p.robot as usize) {
                    outbox.send(p)?;
                    report.poses += 1;
                }
            }
        }
        Ok(())
    }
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
    let node = ipc::create_node(config, "replay")?;
    let ports = Ports::open(&node, s)?;
    let mut report = ReplayReport {
        run_dir: run_dir.to_path_buf(),
        ..Default::default()
    };
    if !opts.no_wait && !ports.wait_for_subscriber(run_dir) {
        report.interrupted = true;
        return Ok(report);
    }
    play(opts, s, buf, &ports, &mut report)?;
    Ok(report)
}

/// Publishes the recording's messages, each when its log time is due at `opts.speed`.
fn play(
    opts: &ReplayOptions,
    s: &Scenario,
    buf: &[u8],
    ports: &Ports,
    report: &mut ReplayReport,
) -> Result<(), RunError> {
    let started = Instant::now();
    let mut first: Option<u64> = None;
    for message in replayed(&opts.recording, s.robot_count(), buf)? {
        let (log_time, message) = message?;
        let t0 = *first.get_or_insert(log_time);
        let due = Duration::from_secs_f64(log_time.saturating_sub(t0) as f64 / 1e9 / opts.speed);
        if !sleep_until(started + due) {
            report.interrupted = true;
            break;
        }
        report.simulated_seconds = log_time as f64 / 1e9;
        ports.publish(message, report)?;
    }
    Ok(())
}

/// The messages of the recording `buf` (read from `path`, of a fleet of `robots`) that the replay
/// republishes, decoded, in the file's order, with their log times.
fn replayed<'a>(
    path: &'a Path,
    robots: usize,
    buf: &'a [u8],
) -> Result<impl Iterator<Item = Result<(u64, Replayed), RunError>> + 'a, RunError> {
    let topics: HashMap<String, Topic> = Topic::all(robots)
        .into_iter()
        .map(|t| (t.name(), t))
        .collect();
    let stream = mcap::MessageStream::new(buf)
        .map_err(|e| bad(path, format!("not a readable MCAP file: {e}")))?;
    Ok(stream.filter_map(move |message| {
        let message = match message {
            Ok(m) => m,
            Err(e) => return Some(Err(bad(path, e))),
        };
        let topic = *topics.get(&message.channel.topic)?;
        Replayed::decode(path, topic, &message)
            .map(|r| r.map(|r| (message.log_time, r)))
            .transpose()
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;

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
        let json = serde_json::to_vec(&PlantStateJson::of(&h, &[r])).expect("JSON");
        let back: PlantStateJson = serde_json::from_slice(&json).expect("decodes");
        let (h2, robots) = back.to_wire(9);
        assert_eq!(
            (h2.tick, h2.t, h2.finished, h2.robots, h2.stamp_ns),
            (12, 0.012, 1, 1, 9)
        );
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
        let json = serde_json::to_vec(&PoseJson::from(&p)).expect("JSON");
        let back = serde_json::from_slice::<PoseJson>(&json)
            .expect("decodes")
            .to_wire(1);
        assert_eq!(back, p);
    }

    /// A recording of `/plant/state` and `/robot/1/pose` with these messages, at log times 1, 2 …
    fn recording_of(messages: &[(&str, &str)]) -> Vec<u8> {
        let mut w = mcap::Writer::new(std::io::Cursor::new(Vec::new())).expect("writer");
        let mut channels = BTreeMap::new();
        for topic in ["/plant/state", "/robot/1/pose", "/scene"] {
            let schema = w.add_schema("x", "jsonschema", b"{}").expect("schema");
            let id = w
                .add_channel(schema, topic, "json", &BTreeMap::new())
                .expect("channel");
            channels.insert(topic, id);
        }
        for (k, (topic, data)) in messages.iter().enumerate() {
            let header = mcap::records::MessageHeader {
                channel_id: channels[topic],
                sequence: k as u32,
                log_time: k as u64 + 1,
                publish_time: 0,
            };
            w.write_to_known_channel(&header, data.as_bytes())
                .expect("message");
        }
        w.finish().expect("finish");
        w.into_inner().into_inner()
    }

    fn replay_of(buf: &[u8]) -> Result<Vec<u64>, RunError> {
        replayed(Path::new("broken.mcap"), 2, buf)?
            .map(|m| m.map(|(log_time, _)| log_time))
            .collect()
    }

    const STATE: &str = r#"{"tick":0,"t":0.0,"stamp_ns":1,"finished":false,"robots":[
        {"robot":0,"x":1.0,"y":2.0,"vx":0.0,"vy":0.0,"ux":0.0,"uy":0.0,"status":0},
        {"robot":1,"x":1.0,"y":2.0,"vx":0.0,"vy":0.0,"ux":0.0,"uy":0.0,"status":0}]}"#;
    const POSE: &str = r#"{"frame":0,"t_capture":0.0,"stamp_ns":1,"robot":1,"valid":true,
        "x":1.0,"y":2.0,"vx":0.0,"vy":0.0}"#;

    #[test]
    fn a_whole_recording_replays_and_other_topics_are_passed_over() {
        let buf = recording_of(&[
            ("/plant/state", STATE),
            ("/scene", "not read"),
            ("/robot/1/pose", POSE),
        ]);
        assert_eq!(replay_of(&buf).expect("replays"), [1, 3]);
    }

    /// The error for a recording whose second message is `broken`, as the chain prints it.
    fn error_for(topic: &str, broken: &str) -> String {
        let buf = recording_of(&[("/plant/state", STATE), (topic, broken)]);
        let e = replay_of(&buf).expect_err("a broken message");
        let mut text = e.to_string();
        let mut source = std::error::Error::source(&e);
        while let Some(s) = source {
            text += &format!(": {s}");
            source = s.source();
        }
        text
    }

    #[test]
    fn a_broken_message_is_an_error_naming_its_topic_log_time_and_field() {
        // The first robot keeps vx; the second loses it.
        let missing = {
            let (a, b) = STATE.split_at(STATE.find(r#""vx""#).expect("vx") + 1);
            format!("{a}{}", b.replacen(r#""vx":0.0,"#, "", 1))
        };
        let e = error_for("/plant/state", &missing);
        assert!(
            e.contains("broken.mcap")
                && e.contains("/plant/state")
                && e.contains("log time 2 ns")
                && e.contains("robots[1]")
                && e.contains("missing field `vx`"),
            "{e}"
        );
        let wrong = POSE.replace(r#""x":1.0"#, r#""x":"one""#);
        let e = error_for("/robot/1/pose", &wrong);
        assert!(e.contains("/robot/1/pose") && e.contains("at `x`:"), "{e}");
        // A number that was not finite is written as null: no NaN comes back.
        let null = POSE.replace(r#""vy":0.0"#, r#""vy":null"#);
        let e = error_for("/robot/1/pose", &null);
        assert!(e.contains("at `vy`:"), "{e}");
        let e = error_for("/robot/1/pose", r#"{"frame":0,"#);
        assert!(
            e.contains("the /robot/1/pose message at log time 2 ns does not decode: EOF"),
            "{e}"
        );
        let extra = POSE.replace(r#""valid":true"#, r#""valid":true,"z":0"#);
        let e = error_for("/robot/1/pose", &extra);
        assert!(e.contains("unknown field `z`"), "{e}");
    }
}
