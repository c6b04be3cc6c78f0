//! The station's recorder: a thread with its own iceoryx2 node that subscribes to every topic of
//! the run, sleeps on a WaitSet (woken in lockstep by the plant's nudges on `recorder/wait`, in
//! realtime by every `plant/state`, and by `station/fleet`), copies what it drains into batches for the MCAP writer thread
//! (`file.rs`), and publishes its progress on `recorder/progress`.
//!
//! Completeness: the subscribers have safe overflow (the oldest sample goes when a buffer is
//! full), so in lockstep the plant keeps within `ipc::RECORDER_MAX_LAG` ticks of the recorder's
//! progress, below every buffer: nothing can be lost. In realtime nobody waits for the recorder;
//! it counts what it missed from the sequence numbers (gaps in `plant/state` ticks and in each
//! robot's pose frames while the tracker kept running), and the summary reports them.

use crate::file::{Job, Received, Writer};
use crate::RecordError;
use common::ipc::{self, names, Outbox, Svc};
use common::messages::*;
use common::process::RunError;
pub use common::report::{DroppedTotals, ReceivedCounts, RecordingReport};
use common::scenario::{ClockMode, Scenario};
use iceoryx2::port::subscriber::Subscriber;
use serde::Serialize;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;

/// Samples known to be missing from the recording.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Dropped {
    /// `plant/state` ticks skipped.
    pub plant_state: u64,
    /// Pose frames skipped on a robot's pose topic while the tracker process ran unchanged.
    pub poses: u64,
}

impl Dropped {
    pub fn total(&self) -> u64 {
        self.plant_state + self.poses
    }
}

#[derive(Debug, Clone, Default, Serialize)]
pub struct RecorderReport {
    pub received: ReceivedCounts,
    pub dropped: Dropped,
}

/// Counts gaps in sequence numbers that should have none.
#[derive(Debug, Clone, Default)]
pub struct GapCounter {
    last: Option<u64>,
}

impl GapCounter {
    /// The number of values skipped before `value` (0 for the first, or when it goes back).
    pub fn observe(&mut self, value: u64) -> u64 {
        let gap = match self.last {
            None => value,
            Some(l) if value > l => value - l - 1,
            Some(_) => 0,
        };
        self.last = Some(self.last.map_or(value, |l| l.max(value)));
        gap
    }

    /// Forgets the sequence (its producer restarted): the next value counts no gap.
    pub fn reset(&mut self) {
        self.last = None;
    }

    pub fn restart_at(&mut self, value: u64) {
        self.last = Some(value);
    }
}

struct Ports {
    state: Subscriber<Svc, [RobotState], PlantStateHeader>,
    state_event: iceoryx2::port::listener::Listener<Svc>,
    poses: Vec<Subscriber<Svc, Pose, ()>>,
    neighbours: Vec<Subscriber<Svc, Neighbours, ()>>,
    leader: Subscriber<Svc, LeaderState, ()>,
    commands: Vec<Subscriber<Svc, Command, ()>>,
    fleet: Subscriber<Svc, [ProcessEntry], FleetHeader>,
    fleet_event: iceoryx2::port::listener::Listener<Svc>,
    progress: Outbox<RecorderProgress>,
    plant_waits: iceoryx2::port::listener::Listener<Svc>,
}

impl Ports {
    fn open(node: &iceoryx2::node::Node<Svc>, s: &Scenario) -> Result<Self, RunError> {
        let lim = ipc::Limits::new(s.robot_count());
        let n = s.robot_count();
        let state_svc = ipc::open_plant_state(node, &lim)?;
        let fleet_svc = ipc::open_fleet(node, &lim)?;
        Ok(Self {
            state: ipc::ctx(state_svc.subscriber_builder().create(), || {
                "recorder: subscriber on plant/state".into()
            })?,
            state_event: ipc::listener(node, &lim, names::PLANT_STATE, lim.event_one_to_one())?,
            poses: (0..n)
                .map(|i| common::services::pose(i).subscriber(node, &lim))
                .collect::<Result<_, _>>()?,
            neighbours: (1..n)
                .map(|i| common::services::neighbours(i).subscriber(node, &lim))
                .collect::<Result<_, _>>()?,
            leader: common::services::leader_state().subscriber(node, &lim)?,
            commands: (0..n)
                .map(|i| common::services::cmd(i).subscriber(node, &lim))
                .collect::<Result<_, _>>()?,
            fleet: ipc::ctx(fleet_svc.subscriber_builder().create(), || {
                "recorder: subscriber on station/fleet".into()
            })?,
            fleet_event: ipc::fleet_listener(node, &lim)?,
            progress: common::services::recorder_progress().outbox(node, &lim)?,
            plant_waits: ipc::listener(node, &lim, names::RECORDER_WAIT, lim.event_one_to_one())?,
        })
    }
}

struct Pass {
    batch: Vec<Received>,
    report: RecorderReport,
    state_ticks: GapCounter,
    pose_frames: Vec<GapCounter>,
    /// The tracker's (pid, liveness) as `station/fleet` last said; a change resets the pose
    /// gap counters (a restarted or resumed tracker does not publish the frames it missed).
    tracker: Option<(u32, u32)>,
    newest_tick: Option<u64>,
    /// The newest tick published on `recorder/progress`.
    published: Option<u64>,
}

impl Pass {
    fn new(s: &Scenario) -> Self {
        Pass {
            batch: vec![],
            report: RecorderReport::default(),
            state_ticks: GapCounter::default(),
            pose_frames: vec![GapCounter::default(); s.robot_count()],
            tracker: None,
            newest_tick: None,
            published: None,
        }
    }

    /// Hands the batch drained to the writer, then tells the plant how far the recording is
    /// (and, when it waits, that it may go on).
    fn hand_over(
        &mut self,
        p: &Ports,
        jobs: &mpsc::SyncSender<Job>,
        plant_waits: bool,
    ) -> Result<(), RunError> {
        if !self.batch.is_empty() {
            let batch = std::mem::take(&mut self.batch);
            // Blocks while the writer is QUEUE batches behind: then so does the lockstep plant.
            if jobs.send(Job::Samples(batch)).is_err() {
                return Err(RecordError::WriterStopped.into());
            }
        }
        if self.newest_tick != self.published {
            if let Some(tick) = self.newest_tick {
                p.progress.publish_quiet(RecorderProgress { tick })?;
                self.published = Some(tick);
            }
        }
        if plant_waits {
            p.progress.notify()?;
        }
        Ok(())
    }

    /// Drains every subscriber: `plant/state` first, so that every message of a tick before the
    /// newest state read is drained too (in lockstep, all of tick k is out before state k + 1).
    fn drain(&mut self, p: &Ports) -> Result<(), RunError> {
        while let Some(sample) = ipc::ctx(p.state.receive(), || "recorder: plant/state".into())? {
            let header = *sample.user_header();
            self.report.dropped.plant_state += self.state_ticks.observe(header.tick);
            self.report.received.plant_state += 1;
            self.newest_tick = Some(self.newest_tick.map_or(header.tick, |t| t.max(header.tick)));
            self.batch.push(Received::State {
                header,
                robots: sample.payload().to_vec(),
            });
        }
        while let Some(sample) = ipc::ctx(p.fleet.receive(), || "recorder: station/fleet".into())? {
            let header = *sample.user_header();
            let entries = sample.payload().to_vec();
            if let Some(t) = entries.last() {
                let tracker = Some((t.pid, t.liveness));
                if tracker != self.tracker {
                    self.tracker = tracker;
                    self.pose_frames.iter_mut().for_each(GapCounter::reset);
                }
            }
            self.report.received.fleet += 1;
            self.batch.push(Received::Fleet { header, entries });
        }
        for (i, sub) in p.poses.iter().enumerate() {
            let counter = &mut self.pose_frames[i];
            let (report, batch) = (&mut self.report, &mut self.batch);
            ipc::drain(sub, &names::pose(i), |pose| {
                report.dropped.poses += match counter.last {
                    // The first frame a tracker publishes need not be frame 0.
                    None => {
                        counter.restart_at(pose.frame);
                        0
                    }
                    Some(_) => counter.observe(pose.frame),
                };
                report.received.poses += 1;
                batch.push(Received::Pose(pose));
            })?;
        }
        for (k, sub) in p.neighbours.iter().enumerate() {
            let (report, batch) = (&mut self.report, &mut self.batch);
            ipc::drain(sub, &names::neighbours(k + 1), |n| {
                report.received.neighbours += 1;
                batch.push(Received::Neighbours(Box::new(n)));
            })?;
        }
        {
            let (report, batch) = (&mut self.report, &mut self.batch);
            ipc::drain(&p.leader, names::LEADER_STATE, |l| {
                report.received.leader_state += 1;
                batch.push(Received::Leader(l));
            })?;
        }
        for (i, sub) in p.commands.iter().enumerate() {
            let (report, batch) = (&mut self.report, &mut self.batch);
            ipc::drain(sub, &names::cmd(i), |c| {
                report.received.commands += 1;
                batch.push(Received::Command(c));
            })?;
        }
        Ok(())
    }
}

/// The running recorder: its thread and the MCAP writer it feeds.
pub struct Recorder {
    stop: Arc<AtomicBool>,
    thread: std::thread::JoinHandle<Result<RecorderReport, RunError>>,
    pub writer: Writer,
}

/// Starts the recorder and returns once its subscribers exist, so that it misses nothing the
/// fleet publishes afterwards.
pub fn start(s: &Scenario, run_dir: &Path) -> Result<Recorder, RunError> {
    let writer = Writer::start(run_dir, s)?;
    let config = ipc::load_config(run_dir)?;
    let stop = Arc::new(AtomicBool::new(false));
    let (ready_tx, ready_rx) = mpsc::sync_channel::<Result<(), RunError>>(1);
    let jobs = writer.jobs.clone();
    let scenario = s.clone();
    let stop_flag = stop.clone();
    let thread = std::thread::Builder::new()
        .name("recorder".into())
        .spawn(move || record(&config, &scenario, jobs, &stop_flag, ready_tx))
        .map_err(RunError::io("starting the recorder thread"))?;
    match ready_rx.recv() {
        Ok(Ok(())) => Ok(Recorder {
            stop,
            thread,
            writer,
        }),
        Ok(Err(e)) => {
            let _ = thread.join();
            Err(e)
        }
        Err(_) => Err(RecordError::RecorderNotReady.into()),
    }
}

impl Recorder {
    /// Drains what is left and stops the thread; the writer stays open for the summary.
    pub fn stop(self) -> Result<(RecorderReport, Writer), RunError> {
        self.stop.store(true, Ordering::SeqCst);
        let report = self
            .thread
            .join()
            .map_err(|_| RunError::from(RecordError::RecorderPanicked))??;
        Ok((report, self.writer))
    }
}

/// `r`, or its error sent to the starter, which reports it and discards what the recorder thread
/// returns.
fn set_up<T, E: Into<RunError>>(
    r: Result<T, E>,
    ready: &mpsc::SyncSender<Result<(), RunError>>,
) -> Result<T, RunError> {
    r.map_err(|e| {
        let _ = ready.send(Err(e.into()));
        RecordError::RecorderNotReady.into()
    })
}

/// The recorder thread: sets up, says it is ready, then drains and hands over until `stop`.
fn record(
    config: &iceoryx2::config::Config,
    s: &Scenario,
    jobs: mpsc::SyncSender<Job>,
    stop: &AtomicBool,
    ready: mpsc::SyncSender<Result<(), RunError>>,
) -> Result<RecorderReport, RunError> {
    let (_node, ports) = set_up(
        ipc::create_node(config, "recorder")
            .map_err(RunError::from)
            .and_then(|node| Ports::open(&node, s).map(|p| (node, p))),
        &ready,
    )?;
    let waitset = set_up(ipc::new_waitset(), &ready)?;
    // Lockstep: the plant nudges the recorder on recorder/wait every few ticks, which costs the
    // machine far fewer wake-ups than one per plant/state. Realtime: every state wakes it.
    let state_guard = match s.clock {
        ClockMode::Realtime => Some(set_up(
            ipc::attach(&waitset, &ports.state_event, "recorder: plant/state"),
            &ready,
        )?),
        ClockMode::Lockstep => None,
    };
    let wait_guard = set_up(
        ipc::attach(&waitset, &ports.plant_waits, "recorder: recorder/wait"),
        &ready,
    )?;
    let fleet_guard = set_up(
        ipc::attach(&waitset, &ports.fleet_event, "recorder: station/fleet"),
        &ready,
    )?;
    let _ = ready.send(Ok(()));

    let mut pass = Pass::new(s);
    loop {
        let stopping = stop.load(Ordering::SeqCst);
        let mut plant_waits = false;
        // SIGINT/SIGTERM: the station ends the run and stops the recorder; keep draining.
        ipc::wait_once(&waitset, Duration::from_millis(50), |id| {
            if state_guard.as_ref().is_some_and(|g| id.has_event_from(g)) {
                let _ = ports.state_event.try_wait(|_| {});
            }
            if id.has_event_from(&wait_guard) {
                let _ = ports.plant_waits.try_wait(|e| {
                    plant_waits |= e.id.as_value() == ipc::RECORDER_WAITING;
                });
            }
            if id.has_event_from(&fleet_guard) {
                let _ = ports.fleet_event.try_wait(|_| {});
            }
        })?;
        pass.drain(&ports)?;
        pass.hand_over(&ports, &jobs, plant_waits)?;
        if stopping {
            return Ok(pass.report);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_are_the_values_skipped() {
        let mut g = GapCounter::default();
        assert_eq!(g.observe(0), 0);
        assert_eq!(g.observe(1), 0);
        assert_eq!(g.observe(4), 2);
        assert_eq!(g.observe(3), 0, "going back is no gap");
        assert_eq!(g.observe(5), 0);
        g.reset();
        g.restart_at(100);
        assert_eq!(g.observe(101), 0);
        let mut first = GapCounter::default();
        assert_eq!(first.observe(3), 3, "ticks start at 0");
    }
}
