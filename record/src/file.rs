//! `RUN_DIR/recording.mcap`: what the recorder received, as JSON messages with JSON schemas,
//! plus Foxglove's well-known `foxglove.SceneUpdate` and `foxglove.FrameTransforms` so that the
//! robots show up in Foxglove's 3D panel without any set-up (docs/recording.md).
//!
//! Every message's `log_time` is **simulated** time in nanoseconds (t × 1e9), so that Foxglove's
//! timeline is the simulation's; its `publish_time` is the CLOCK_MONOTONIC stamp the publisher
//! put in the message (`stamp_ns`; 0 where there is none). Raw topics keep the wire types' units
//! (cm, cm/s, cm/s², simulated s); the Foxglove topics are in metres.
//!
//! The encoding runs on its own thread, fed through a bounded channel by the recorder thread that
//! drains iceoryx2, so compressing a chunk never stalls the draining.

use crate::foxglove;
use crate::messages::*;
use crate::RecordError;
use common::ipc;
use common::messages::*;
use common::process::RunError;
use common::scenario::Scenario;
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeMap;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc;

pub const FILE: &str = "recording.mcap";

/// Scene and transforms are written at this simulated rate (or every tick, for slower plants).
pub const SCENE_HZ: u64 = 50;

/// A sample as the recorder received it.
#[derive(Debug, Clone)]
pub enum Received {
    State {
        header: PlantStateHeader,
        robots: Vec<RobotState>,
    },
    Pose(Pose),
    Neighbours(Box<Neighbours>),
    Leader(LeaderState),
    Command(Command),
    Fleet {
        header: FleetHeader,
        entries: Vec<ProcessEntry>,
    },
}

/// What the writer thread is asked to do.
pub enum Job {
    Samples(Vec<Received>),
    /// Messages made by the station (faults, latency) on `topic`, each at its simulated time.
    Events {
        topic: Topic,
        messages: Vec<(f64, Value)>,
    },
    /// Answers how many messages are in the file so far.
    Count(mpsc::SyncSender<u64>),
    /// Writes the summary message and the attachments, then closes the file.
    Finish {
        summary: Option<(f64, Value)>,
        attachments: Vec<(String, String, Vec<u8>)>,
    },
}

/// The channels of a recording. Raw topics mirror the iceoryx2 service names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Topic {
    PlantState,
    Pose(usize),
    Neighbours(usize),
    LeaderState,
    Command(usize),
    Fleet,
    Faults,
    Latency,
    Summary,
    Scene,
    SceneCurve,
    Transforms,
}

impl Topic {
    pub fn name(self) -> String {
        match self {
            Topic::PlantState => "/plant/state".into(),
            Topic::Pose(i) => format!("/{}", ipc::names::pose(i)),
            Topic::Neighbours(i) => format!("/{}", ipc::names::neighbours(i)),
            Topic::LeaderState => "/leader/state".into(),
            Topic::Command(i) => format!("/{}", ipc::names::cmd(i)),
            Topic::Fleet => "/station/fleet".into(),
            Topic::Faults => "/faults".into(),
            Topic::Latency => "/latency".into(),
            Topic::Summary => "/summary".into(),
            Topic::Scene => "/scene".into(),
            Topic::SceneCurve => "/scene/curve".into(),
            Topic::Transforms => "/tf".into(),
        }
    }

    /// The JSON schema of the topic's messages, derived from their type; its title is the
    /// schema's name (ringleader's own under `ringleader.`, Foxglove's under `foxglove.`).
    pub fn schema(self) -> Value {
        match self {
            Topic::PlantState => schema_of::<PlantStateJson>(),
            Topic::Pose(_) => schema_of::<PoseJson>(),
            Topic::Neighbours(_) => schema_of::<NeighboursJson>(),
            Topic::LeaderState => schema_of::<LeaderStateJson>(),
            Topic::Command(_) => schema_of::<CommandJson>(),
            Topic::Fleet => schema_of::<FleetJson>(),
            Topic::Faults => schema_of::<FaultJson>(),
            Topic::Latency => schema_of::<LatencyJson>(),
            Topic::Summary => schema_of::<SummaryJson>(),
            Topic::Scene | Topic::SceneCurve => schema_of::<foxglove::SceneUpdate>(),
            Topic::Transforms => schema_of::<foxglove::FrameTransforms>(),
        }
    }

    /// The schema's name: its title.
    pub fn schema_name(self) -> String {
        self.schema()["title"]
            .as_str()
            .unwrap_or_default()
            .to_string()
    }

    /// Every topic of a fleet of `robots` robots (robot 0 is the leader).
    pub fn all(robots: usize) -> Vec<Topic> {
        let mut v = vec![Topic::PlantState, Topic::LeaderState, Topic::Fleet];
        v.extend((0..robots).map(Topic::Pose));
        v.extend((1..robots).map(Topic::Neighbours));
        v.extend((0..robots).map(Topic::Command));
        v.extend([
            Topic::Faults,
            Topic::Latency,
            Topic::Summary,
            Topic::Scene,
            Topic::SceneCurve,
            Topic::Transforms,
        ]);
        v
    }
}

/// Every subschema inline: Foxglove's own JSON schemas have no `$ref`s, and a reader need not
/// resolve any. For serialisation: the schema says what the writer writes, so a key is required
/// unless it may be skipped (`skip_serializing_if`), even where the reader would default it.
fn schema_of<T: schemars::JsonSchema>() -> Value {
    schemars::generate::SchemaSettings::draft2020_12()
        .for_serialize()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
        .into_root_schema_for::<T>()
        .to_value()
}

/// Simulated seconds → MCAP log time in ns (negative or non-finite times → 0).
pub fn log_time_ns(t: f64) -> u64 {
    if t.is_finite() && t > 0.0 {
        (t * 1e9).round() as u64
    } else {
        0
    }
}

// ---------------------------------------------------------------------------------------------
// The writer thread.

struct Channels {
    ids: BTreeMap<Topic, u16>,
    sequence: BTreeMap<u16, u32>,
}

struct McapOut {
    writer: mcap::Writer<BufWriter<std::fs::File>>,
    channels: Channels,
    messages: u64,
    s: Scenario,
    scene_every: u64,
    curve_every: u64,
    dt: f64,
    latency_ticks: u64,
    decimation: u64,
}

fn encode<T: Serialize>(topic: Topic, message: &T) -> Result<Vec<u8>, RunError> {
    serde_json::to_vec(message).map_err(|source| {
        RecordError::Encode {
            topic: topic.name(),
            source,
        }
        .into()
    })
}

fn mcap_err(what: &str) -> impl FnOnce(mcap::McapError) -> RunError + '_ {
    move |source| {
        RecordError::Mcap {
            what: what.into(),
            source,
        }
        .into()
    }
}

impl McapOut {
    fn create(path: &Path, s: &Scenario) -> Result<Self, RunError> {
        let file = std::fs::File::create(path)
            .map_err(RunError::io(format!("creating {}", path.display())))?;
        let mut writer = mcap::WriteOptions::new()
            .profile("")
            .library(format!("ringleader {}", env!("CARGO_PKG_VERSION")))
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            .compression_threads(0)
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(mcap_err("starting the file"))?;
        let mut ids = BTreeMap::new();
        let mut schemas: BTreeMap<String, u16> = BTreeMap::new();
        for topic in Topic::all(s.robot_count()) {
            let schema = topic.schema();
            let name = schema["title"].as_str().unwrap_or_default().to_string();
            let schema_id = match schemas.get(&name) {
                Some(id) => *id,
                None => {
                    let data = encode(topic, &schema)?;
                    let id = writer
                        .add_schema(&name, "jsonschema", &data)
                        .map_err(mcap_err("adding a schema"))?;
                    schemas.insert(name, id);
                    id
                }
            };
            let id = writer
                .add_channel(schema_id, &topic.name(), "json", &BTreeMap::new())
                .map_err(mcap_err("adding a channel"))?;
            ids.insert(topic, id);
        }
        let camera = s.camera();
        Ok(Self {
            writer,
            channels: Channels {
                ids,
                sequence: BTreeMap::new(),
            },
            messages: 0,
            scene_every: (s.plant.rate_hz as u64 / SCENE_HZ).max(1),
            curve_every: s.plant.rate_hz as u64,
            dt: s.dt(),
            latency_ticks: camera.latency_ticks,
            decimation: camera.decimation,
            s: s.clone(),
        })
    }

    fn write(
        &mut self,
        topic: Topic,
        t: f64,
        publish_ns: u64,
        data: &[u8],
    ) -> Result<(), RunError> {
        let Some(&channel_id) = self.channels.ids.get(&topic) else {
            // A robot id outside the fleet (a foreign publisher): not part of the recording.
            return Ok(());
        };
        let seq = self.channels.sequence.entry(channel_id).or_insert(0);
        *seq = seq.wrapping_add(1);
        let header = mcap::records::MessageHeader {
            channel_id,
            sequence: *seq,
            log_time: log_time_ns(t),
            publish_time: publish_ns,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(mcap_err("writing a message"))?;
        self.messages += 1;
        Ok(())
    }

    /// Simulated time at which frame `frame` reached the robots.
    fn frame_published_t(&self, frame: u64) -> f64 {
        (frame * self.decimation + self.latency_ticks) as f64 * self.dt
    }

    /// Writes `message` as JSON.
    fn write_json<T: Serialize>(
        &mut self,
        topic: Topic,
        t: f64,
        publish_ns: u64,
        message: &T,
    ) -> Result<(), RunError> {
        let data = encode(topic, message)?;
        self.write(topic, t, publish_ns, &data)
    }

    fn sample(&mut self, r: Received) -> Result<(), RunError> {
        match r {
            Received::State { header, robots } => self.plant_state(&header, &robots)?,
            Received::Pose(p) => {
                let t = self.frame_published_t(p.frame);
                let topic = Topic::Pose(p.robot as usize);
                self.write_json(topic, t, p.stamp_ns, &PoseJson::from(&p))?;
            }
            Received::Neighbours(n) => {
                let t = self.frame_published_t(n.frame);
                let topic = Topic::Neighbours(n.robot as usize);
                self.write_json(topic, t, n.stamp_ns, &NeighboursJson::from(&*n))?;
            }
            Received::Leader(l) => {
                let t = self.frame_published_t(l.frame);
                let message = LeaderStateJson::from(&l);
                self.write_json(Topic::LeaderState, t, l.stamp_ns, &message)?;
            }
            Received::Command(c) => {
                let t = self.frame_published_t(c.frame);
                let topic = Topic::Command(c.robot as usize);
                self.write_json(topic, t, c.stamp_ns, &CommandJson::from(&c))?;
            }
            Received::Fleet { header, entries } => {
                let t = header.tick as f64 * self.dt;
                self.write_json(Topic::Fleet, t, 0, &FleetJson::of(&header, &entries))?;
            }
        }
        Ok(())
    }

    /// `/plant/state`, and at their rates the curve, the scene and the transforms drawn from it.
    fn plant_state(
        &mut self,
        header: &PlantStateHeader,
        robots: &[RobotState],
    ) -> Result<(), RunError> {
        let (t, stamp) = (header.t, header.stamp_ns);
        let message = PlantStateJson::of(header, robots);
        self.write_json(Topic::PlantState, t, stamp, &message)?;
        let finished = header.finished != 0;
        if header.tick.is_multiple_of(self.curve_every) || finished {
            let curve = foxglove::curve(&self.s, t);
            self.write_json(Topic::SceneCurve, t, stamp, &curve)?;
        }
        if header.tick.is_multiple_of(self.scene_every) || finished {
            let scene = foxglove::scene(&self.s, t, robots);
            self.write_json(Topic::Scene, t, stamp, &scene)?;
            let transforms = foxglove::transforms(t, robots);
            self.write_json(Topic::Transforms, t, stamp, &transforms)?;
        }
        Ok(())
    }

    fn finish(
        mut self,
        summary: Option<(f64, Value)>,
        attachments: Vec<(String, String, Vec<u8>)>,
    ) -> Result<u64, RunError> {
        if let Some((t, v)) = summary {
            self.write_json(Topic::Summary, t, monotonic_ns(), &v)?;
        }
        let end = log_time_ns(self.s.duration);
        for (name, media_type, data) in attachments {
            self.writer
                .attach(&mcap::Attachment {
                    log_time: end,
                    create_time: end,
                    name,
                    media_type,
                    data: std::borrow::Cow::Owned(data),
                })
                .map_err(mcap_err("writing an attachment"))?;
        }
        let mut meta = BTreeMap::new();
        meta.insert("scenario".to_string(), self.s.name.clone());
        meta.insert("clock".to_string(), self.s.clock.as_str().to_string());
        meta.insert("seed".to_string(), self.s.seed.to_string());
        meta.insert("robots".to_string(), self.s.robot_count().to_string());
        meta.insert(
            "log_time".to_string(),
            "simulated ns (t × 1e9); publish_time = CLOCK_MONOTONIC ns".to_string(),
        );
        meta.insert(
            "units".to_string(),
            "raw topics cm, cm/s, cm/s²; /scene and /tf metres".into(),
        );
        self.writer
            .write_metadata(&mcap::records::Metadata {
                name: "ringleader".into(),
                metadata: meta,
            })
            .map_err(mcap_err("writing metadata"))?;
        self.writer
            .finish()
            .map_err(mcap_err("finishing the file"))?;
        Ok(self.messages)
    }
}

/// The writer thread's handle.
pub struct Writer {
    pub jobs: mpsc::SyncSender<Job>,
    thread: std::thread::JoinHandle<Result<u64, RunError>>,
    pub path: PathBuf,
}

/// How many batches may wait for the writer before the recorder thread blocks (and with it, in
/// lockstep, the plant).
const QUEUE: usize = 4096;

impl Writer {
    pub fn start(run_dir: &Path, s: &Scenario) -> Result<Self, RunError> {
        let path = run_dir.join(FILE);
        let mut out = McapOut::create(&path, s)?;
        let (jobs, queue) = mpsc::sync_channel::<Job>(QUEUE);
        let thread = std::thread::Builder::new()
            .name("mcap-writer".into())
            .spawn(move || -> Result<u64, RunError> {
                while let Ok(job) = queue.recv() {
                    match job {
                        Job::Samples(v) => {
                            for r in v {
                                out.sample(r)?;
                            }
                        }
                        Job::Events { topic, messages } => {
                            for (t, v) in messages {
                                out.write_json(topic, t, 0, &v)?;
                            }
                        }
                        Job::Count(reply) => {
                            let _ = reply.send(out.messages);
                        }
                        Job::Finish {
                            summary,
                            attachments,
                        } => return out.finish(summary, attachments),
                    }
                }
                // Every sender went away without a Finish (the run failed): close the file so
                // that what was recorded stays readable.
                out.finish(None, vec![])
            })
            .map_err(RunError::io("starting the MCAP writer thread"))?;
        Ok(Self { jobs, thread, path })
    }

    /// Messages in the file so far.
    pub fn count(&self) -> Result<u64, RunError> {
        let (tx, rx) = mpsc::sync_channel(1);
        self.send(Job::Count(tx))?;
        rx.recv().map_err(|_| RecordError::WriterStopped.into())
    }

    pub fn send(&self, job: Job) -> Result<(), RunError> {
        self.jobs
            .send(job)
            .map_err(|_| RecordError::WriterStopped.into())
    }

    /// Closes the file; returns the number of messages in it.
    pub fn finish(
        self,
        summary: Option<(f64, Value)>,
        attachments: Vec<(String, String, Vec<u8>)>,
    ) -> Result<u64, RunError> {
        let sent = self.send(Job::Finish {
            summary,
            attachments,
        });
        drop(self.jobs);
        let result = self
            .thread
            .join()
            .map_err(|_| RunError::from(RecordError::WriterPanicked))?;
        sent.and(result)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::report::{
        FaultKind, FaultOrigin, FaultRecord, FaultSummary, LeaderSummary, SpeedOrdering,
    };

    #[test]
    fn log_time_is_simulated_nanoseconds() {
        assert_eq!(log_time_ns(0.0), 0);
        assert_eq!(log_time_ns(1.5), 1_500_000_000);
        assert_eq!(log_time_ns(0.001), 1_000_000);
        assert_eq!(log_time_ns(-1.0), 0);
        assert_eq!(log_time_ns(f64::NAN), 0);
    }

    fn robot(id: u32) -> RobotState {
        RobotState {
            q: [1.0 + id as f64, -2.0],
            v: [0.5, 0.25],
            u: [3.0, 4.0],
            status: status::BRAKING,
            robot: id,
        }
    }

    #[test]
    fn plant_state_encodes_every_robot_with_its_fields() {
        let h = PlantStateHeader {
            tick: 7,
            t: 0.007,
            stamp_ns: 123,
            robots: 2,
            finished: 0,
        };
        let robots = [robot(0), robot(1)];
        let v = serde_json::to_value(PlantStateJson::of(&h, &robots)).expect("JSON");
        assert_eq!(v["tick"], 7);
        assert_eq!(v["finished"], false);
        assert_eq!(v["robots"][0]["x"], 1.0);
        assert_eq!(v["robots"][0]["uy"], 4.0);
        assert_eq!(v["robots"][0]["status"], status::BRAKING);
        assert_eq!(v["robots"][1]["robot"], 1);
        crate::check::conforms(&v, &Topic::PlantState.schema(), "").expect("conforms");
    }

    #[test]
    fn neighbours_carry_only_the_sensed_entries() {
        let mut n = Neighbours {
            count: 2,
            robot: 3,
            valid: 1,
            ..Default::default()
        };
        n.rel[0] = [1.0, 2.0];
        n.rel[1] = [-3.0, 4.0];
        n.rel[2] = [9.0, 9.0];
        let v = serde_json::to_value(NeighboursJson::from(&n)).expect("JSON");
        assert_eq!(v["rel"].as_array().map(Vec::len), Some(2));
        assert_eq!(v["rel"][1]["x"], -3.0);
        n.count = 1000;
        let v = serde_json::to_value(NeighboursJson::from(&n)).expect("JSON");
        assert_eq!(v["rel"].as_array().map(Vec::len), Some(MAX_NEIGHBOURS));
    }

    #[test]
    fn every_topic_keeps_its_schema_name_and_has_an_object_schema() {
        let names: BTreeMap<String, String> = Topic::all(3)
            .into_iter()
            .map(|t| {
                let s = t.schema();
                assert_eq!(s["type"], "object", "{t:?}");
                assert!(t.name().starts_with('/'));
                (t.name(), t.schema_name())
            })
            .collect();
        assert_eq!(names.len(), Topic::all(3).len(), "topic names are unique");
        // Foxglove layouts and the Python reader name these; they must not change.
        let expected = [
            ("/plant/state", "ringleader.PlantState"),
            ("/robot/0/pose", "ringleader.Pose"),
            ("/robot/2/pose", "ringleader.Pose"),
            ("/robot/1/neighbours", "ringleader.Neighbours"),
            ("/robot/2/neighbours", "ringleader.Neighbours"),
            ("/leader/state", "ringleader.LeaderState"),
            ("/robot/0/cmd", "ringleader.Command"),
            ("/robot/2/cmd", "ringleader.Command"),
            ("/station/fleet", "ringleader.Fleet"),
            ("/faults", "ringleader.Fault"),
            ("/latency", "ringleader.Latency"),
            ("/summary", "ringleader.Summary"),
            ("/scene", "foxglove.SceneUpdate"),
            ("/scene/curve", "foxglove.SceneUpdate"),
            ("/tf", "foxglove.FrameTransforms"),
        ];
        for (topic, schema) in expected {
            assert_eq!(
                names.get(topic).map(String::as_str),
                Some(schema),
                "{topic}"
            );
        }
        assert!(!names.contains_key("/robot/0/neighbours"));
        let schema = Topic::Scene.schema().to_string();
        assert!(!schema.contains("$ref"), "subschemas inline: {schema}");
    }

    fn a_fault() -> FaultSummary {
        FaultSummary {
            record: FaultRecord {
                target: common::id::ProcessId::Follower(1),
                action: FaultKind::Kill,
                origin: FaultOrigin::Scenario,
                scheduled_at: Some(0.01),
                injected_at: 0.01,
                detected_at: 0.01,
                apply_ms: 0.5,
                host: None,
            },
            braking_at: None,
            rejoined_at: None,
            during: None,
            after: None,
        }
    }

    fn a_summary(faults: Vec<FaultSummary>) -> common::report::Summary {
        common::report::Summary {
            scenario: "test".into(),
            clock: "lockstep".into(),
            seed: 1,
            duration: 0.02,
            settle_after: 0.0,
            followers_count: 2,
            run_dir: "/tmp/x".into(),
            leader: LeaderSummary {
                curve_distance_rms: 0.0,
                curve_distance_max: 0.0,
                speed_mean: 4.0,
                speed_min: 4.0,
                speed_max: 4.0,
                speed_target: 4.0,
                speed_error_max_percent: Some(0.0),
                circulation: "clockwise".into(),
                laps_after_settle: 0.0,
                reached_curve_at: None,
                overshoot: None,
                overshoot_at: None,
                overshoot_percent: None,
            },
            followers: vec![],
            assumption_4: SpeedOrdering {
                holds_fraction: 1.0,
                holds_fraction_after_settle: 1.0,
                failures_after_settle: 0,
                first_failure: None,
                first_failure_after_settle: None,
                leader_speed_max_after_settle: 4.0,
                follower_speed_min_after_settle: 5.0,
            },
            faults,
            host_faults: vec![],
            plant: Default::default(),
            latency: [("plant_to_tracker".to_string(), Default::default())].into(),
            cleanup: Default::default(),
            hosts: vec![],
            cpu_latency_us: None,
            recording: Some(Default::default()),
        }
    }

    /// One message of every kind a recorder receives, for robots 0..3.
    fn one_of_each() -> Vec<Received> {
        let robots: Vec<RobotState> = (0..3).map(robot).collect();
        let mut v = vec![];
        for tick in 0..3 {
            v.push(Received::State {
                header: PlantStateHeader {
                    tick,
                    t: tick as f64 * 0.001,
                    stamp_ns: 10 + tick,
                    robots: 3,
                    finished: (tick == 2) as u32,
                },
                robots: robots.clone(),
            });
        }
        for i in 0..3 {
            v.push(Received::Pose(Pose {
                robot: i,
                valid: 1,
                ..Default::default()
            }));
            v.push(Received::Command(Command {
                robot: i,
                ..Default::default()
            }));
        }
        for i in 1..3 {
            let mut n = Neighbours {
                robot: i,
                count: 1,
                ..Default::default()
            };
            n.rel[0] = [1.0, 2.0];
            v.push(Received::Neighbours(Box::new(n)));
        }
        v.push(Received::Leader(LeaderState::default()));
        let entries = [0, 1, 2, 0].map(|liveness| ProcessEntry { pid: 100, liveness });
        v.push(Received::Fleet {
            header: FleetHeader { epoch: 1, tick: 1 },
            entries: entries.to_vec(),
        });
        v
    }

    #[test]
    fn every_message_written_has_exactly_the_keys_of_its_schema() {
        let dir = std::env::temp_dir().join(format!("rl-record-check-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let s = Scenario::parse(
            "[followers]\ncount = 2\n",
            Path::new("x"),
            &Default::default(),
        )
        .expect("valid");
        let writer = Writer::start(&dir, &s).expect("writer");
        writer.send(Job::Samples(one_of_each())).expect("samples");
        let faults = vec![a_fault()];
        let fault = serde_json::to_value(&faults[0]).expect("JSON");
        writer
            .send(Job::Events {
                topic: Topic::Faults,
                messages: vec![(0.01, fault)],
            })
            .expect("faults");
        let summary = a_summary(faults);
        let latency = serde_json::to_value(&summary.latency).expect("JSON");
        writer
            .send(Job::Events {
                topic: Topic::Latency,
                messages: vec![(0.02, latency)],
            })
            .expect("latency");
        let summary = serde_json::to_value(&summary).expect("JSON");
        let path = writer.path.clone();
        writer
            .finish(Some((0.02, summary)), vec![])
            .expect("finish");

        let checked = crate::check::recording(&path).expect("every message conforms");
        std::fs::remove_dir_all(&dir).expect("clean up");
        let topics: Vec<String> = Topic::all(3).iter().map(|t| t.name()).collect();
        for topic in &topics {
            assert!(
                checked.get(topic).is_some_and(|&n| n > 0),
                "{topic}: {checked:?}"
            );
        }
        assert_eq!(checked.len(), topics.len(), "{checked:?}");
    }

    #[test]
    fn a_key_in_the_message_and_not_in_the_schema_is_found_and_named() {
        let schema = Topic::Command(0).schema();
        let mut v = serde_json::to_value(CommandJson::from(&Command::default())).expect("JSON");
        crate::check::conforms(&v, &schema, "").expect("conforms");
        v["u"]["z"] = 0.0.into();
        let e = crate::check::conforms(&v, &schema, "").expect_err("an extra key");
        assert!(e.contains(".u") && e.contains("\"z\""), "{e}");
        v["u"].as_object_mut().expect("u").remove("z");
        v.as_object_mut().expect("object").remove("seq");
        let e = crate::check::conforms(&v, &schema, "").expect_err("a missing key");
        assert!(e.contains("\"seq\"") && e.contains("missing"), "{e}");
        v["seq"] = "one".into();
        let e = crate::check::conforms(&v, &schema, "").expect_err("a wrong type");
        assert!(e.contains(".seq"), "{e}");
    }

    /// The keys a schema declares and does not require, all the way down.
    fn optional_keys(schema: &Value, path: &str, out: &mut Vec<String>) {
        if let Some(properties) = schema["properties"].as_object() {
            let required: Vec<&Value> = schema["required"]
                .as_array()
                .into_iter()
                .flatten()
                .collect();
            for (k, s) in properties {
                if !required.contains(&&Value::from(k.as_str())) {
                    out.push(format!("{path}.{k}"));
                }
                optional_keys(s, &format!("{path}.{k}"), out);
            }
        }
        optional_keys_in(&schema["additionalProperties"], &format!("{path}.*"), out);
        optional_keys_in(&schema["items"], &format!("{path}[]"), out);
        for key in ["oneOf", "anyOf"] {
            for s in schema[key].as_array().into_iter().flatten() {
                optional_keys(s, path, out);
            }
        }
    }

    fn optional_keys_in(schema: &Value, path: &str, out: &mut Vec<String>) {
        if schema.is_object() {
            optional_keys(schema, path, out);
        }
    }

    #[test]
    fn every_key_is_required_but_the_summary_s_options() {
        for t in Topic::all(3) {
            let mut optional = vec![];
            optional_keys(&t.schema(), "", &mut optional);
            let expected: &[&str] = match t {
                // Written only with `--cpu-latency-us`, and with `--record`.
                Topic::Summary => &[".cpu_latency_us", ".recording"],
                _ => &[],
            };
            assert_eq!(optional, expected, "{t:?}");
        }
    }

    #[test]
    fn the_reports_schemas_are_derived_and_inline() {
        for t in [Topic::Faults, Topic::Latency, Topic::Summary] {
            let schema = t.schema();
            let text = schema.to_string();
            assert!(
                !text.contains("$ref") && !text.contains("$defs"),
                "{t:?}: {text}"
            );
            assert!(
                schema["properties"].is_object() || schema["additionalProperties"].is_object(),
                "{t:?}: {text}"
            );
        }
        let summary = Topic::Summary.schema();
        // A doc comment of `common::report` is a description.
        assert!(summary["properties"]["assumption_4"]["description"]
            .as_str()
            .is_some_and(|d| d.contains("Proposition 4")));
        // NaN is written as null.
        assert_eq!(
            summary["properties"]["duration"]["type"],
            serde_json::json!(["number", "null"])
        );
        // Flattened: the plant's report beside its processes.
        let plant = &summary["properties"]["plant"]["properties"];
        assert!(plant["ticks"].is_object() && plant["processes"].is_object());
        let fault = Topic::Faults.schema();
        assert!(fault["properties"]["injected_at"].is_object());
        assert_eq!(
            fault["properties"]["target"]["pattern"],
            common::id::PATTERN
        );
    }

    fn fails_naming(v: &Value, schema: &Value, what: &[&str]) {
        let e = crate::check::conforms(v, schema, "").expect_err("does not conform");
        for w in what {
            assert!(e.contains(w), "{w:?} not in {e}");
        }
    }

    #[test]
    fn a_report_that_is_not_its_schema_is_found_and_named() {
        let schema = Topic::Summary.schema();
        let mut summary = a_summary(vec![a_fault()]);
        let v = serde_json::to_value(&summary).expect("JSON");
        crate::check::conforms(&v, &schema, "").expect("conforms");
        // Non-finite numbers are written as null; without a recording there is no key for it.
        summary.leader.curve_distance_rms = f64::NAN;
        summary.plant.report.speedup = f64::INFINITY;
        summary.recording = None;
        let v = serde_json::to_value(&summary).expect("JSON");
        assert!(v["leader"]["curve_distance_rms"].is_null() && v.get("recording").is_none());
        crate::check::conforms(&v, &schema, "").expect("conforms");

        let mut extra = v.clone();
        extra["plant"]["commands"]["surprise"] = 1.into();
        fails_naming(
            &extra,
            &schema,
            &[".plant.commands", "\"surprise\"", "not in"],
        );
        let mut extra = v.clone();
        extra["faults"][0]["during_too"] = Value::Null;
        fails_naming(&extra, &schema, &[".faults[0]", "\"during_too\""]);

        let mut missing = v.clone();
        missing["assumption_4"]
            .as_object_mut()
            .expect("object")
            .remove("holds_fraction");
        fails_naming(
            &missing,
            &schema,
            &[".assumption_4", "\"holds_fraction\"", "missing"],
        );
        let mut missing = v.clone();
        missing.as_object_mut().expect("object").remove("cleanup");
        fails_naming(
            &missing,
            &schema,
            &["the message", "\"cleanup\"", "missing"],
        );

        let mut wrong = v.clone();
        wrong["plant"]["ticks"] = "many".into();
        fails_naming(&wrong, &schema, &[".plant.ticks"]);
        let mut wrong = v.clone();
        wrong["latency"]["plant_to_tracker"]["p99_us"] = true.into();
        fails_naming(&wrong, &schema, &[".latency.plant_to_tracker.p99_us"]);
        let mut wrong = v.clone();
        wrong["cleanup"]["shm_files_left"] = (-1).into();
        fails_naming(&wrong, &schema, &[".cleanup.shm_files_left"]);
        let mut wrong = v.clone();
        wrong["recording"] = Value::Null;
        fails_naming(&wrong, &schema, &[".recording"]);

        let schema = Topic::Faults.schema();
        let v = serde_json::to_value(a_fault()).expect("JSON");
        crate::check::conforms(&v, &schema, "").expect("conforms");
        let mut extra = v.clone();
        extra["severity"] = 3.into();
        fails_naming(&extra, &schema, &["the message", "\"severity\""]);
        let mut missing = v.clone();
        missing
            .as_object_mut()
            .expect("object")
            .remove("injected_at");
        fails_naming(&missing, &schema, &["\"injected_at\"", "missing"]);
        let mut wrong = v.clone();
        wrong["action"] = "explode".into();
        fails_naming(&wrong, &schema, &[".action", "explode"]);
        wrong["action"] = "exit".into();
        crate::check::conforms(&wrong, &schema, "").expect("exit is an action");
        wrong["target"] = "follower-01".into();
        fails_naming(&wrong, &schema, &[".target", "follower-01"]);
        wrong["target"] = "follower-12".into();
        wrong["during"] = serde_json::json!({"from": 1.0, "to": null, "living_in_ring_fraction": "all", "living_min_pairwise": null});
        fails_naming(&wrong, &schema, &[".during.living_in_ring_fraction"]);

        let schema = Topic::Latency.schema();
        let v = serde_json::json!({"plant_to_tracker": {"count": 1, "p50_us": 1.0, "p90_us": 1.0, "p99_us": 1.0, "p999_us": 1.0, "max_us": 1.0}});
        crate::check::conforms(&v, &schema, "").expect("conforms");
        let mut missing = v.clone();
        missing["plant_to_tracker"]
            .as_object_mut()
            .expect("object")
            .remove("count");
        fails_naming(
            &missing,
            &schema,
            &[".plant_to_tracker", "\"count\"", "missing"],
        );
    }
}
