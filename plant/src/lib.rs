//! The plant process: the world. It owns the true state, applies the robots' commands under the
//! watchdog and limits, and paces the fleet: by absolute wall-clock deadlines in realtime, by
//! waiting for the tracker and every live controller in lockstep (docs/design.md, "Clocks").
//!
//! It sleeps on its doorbell (`common::wake`): in lockstep it asks to be woken by the last
//! answer of a frame, not by each one; the tracker's acknowledgement is implied by the answers,
//! and the tracker rings only when it could not publish the frame.

pub mod stats;
pub mod world;

use common::control::V2;
use common::doorbell::{Rang, Woke};
use common::ipc::{self, ctx, names, Svc};
use common::messages::*;
use common::process::{files, RunContext, RunError};
use common::scenario::{CameraSchedule, ClockMode};
use common::wake::{self, source, Ringer, Waker};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use stats::*;
use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};
use world::CommandGate;
use world::World;

/// Realtime: how often the plant reads every robot's commands, not only the robots that rang,
/// so that what came without a ring (a foreign publisher on a dead robot's service) is read and
/// refused. At every tick, as before, the 200 reads of a 200-follower fleet made each tick start
/// 68 µs late (p50) instead of 7 µs, and took half of the plant's CPU left by the collision
/// check (docs/hosts.md, "Speed").
const SWEEP_PERIOD_S: f64 = 0.01;

struct Ports {
    state: Publisher<Svc, [RobotState], PlantStateHeader>,
    /// Wakes observers of `plant/state` (external clients, the recorder); the fleet does not
    /// listen to it.
    state_event: iceoryx2::port::notifier::Notifier<Svc>,
    ack: Subscriber<Svc, TrackerAck, ()>,
    cmds: Vec<Subscriber<Svc, Command, ()>>,
    cmd_services: Vec<ipc::PubFactory<Command>>,
    pause: Publisher<Svc, PauseAt, ()>,
    resume: Subscriber<Svc, PauseAt, ()>,
    tracker: Ringer,
    station: Ringer,
}

impl Ports {
    fn open(rc: &RunContext, node: &Node<Svc>) -> Result<Self, RunError> {
        let lim = rc.limits;
        let n = rc.scenario.robot_count();
        let state_svc = ipc::open_plant_state(node, &lim)?;
        let cmd_services = (0..n)
            .map(|i| common::services::cmd(i).open(node, &lim))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Ports {
            state: ctx(
                state_svc
                    .publisher_builder()
                    .initial_max_slice_len(n)
                    .create(),
                || "publisher on plant/state".to_string(),
            )?,
            state_event: ipc::notifier(node, &lim, names::PLANT_STATE, lim.event_one_to_one())?,
            ack: common::services::tracker_ack().subscriber(node, &lim)?,
            cmds: cmd_services
                .iter()
                .map(|f| {
                    ctx(f.subscriber_builder().create(), || {
                        "subscriber on robot/<id>/cmd".into()
                    })
                })
                .collect::<Result<_, _>>()?,
            cmd_services,
            pause: common::services::pause().publisher(node, &lim)?,
            resume: common::services::resume().subscriber(node, &lim)?,
            tracker: Ringer::open(&rc.wake, node, "tracker")?,
            station: Ringer::open(&rc.wake, node, wake::STATION)?,
        })
    }
}

pub fn run(run_dir: &Path) -> Result<(), RunError> {
    let rc = RunContext::open_as(run_dir, common::id::ProcessId::Plant)?;
    let node = ipc::create_node(&rc.config, "plant")?;
    let ports = Ports::open(&rc, &node)?;
    let fleet = ipc::FleetView::open(&node, &rc.limits, rc.scenario.robot_count())?;
    let recorder = match (rc.scenario.clock, rc.scenario.record_mcap) {
        (ClockMode::Lockstep, true) => Some(RecorderGate::open(
            &node,
            &rc.limits,
            Duration::from_secs_f64(rc.scenario.lockstep_timeout),
        )?),
        _ => None,
    };
    wake::with_waker(&rc.wake, &node, "plant", |waker| {
        wake::announce_ready(&rc.wake, &node, ipc::READY_PLANT)?;
        tracing::info!(
            robots = rc.scenario.robot_count(),
            clock = rc.scenario.clock.as_str(),
            "plant ready, waiting for the station"
        );
        let mut plant = Plant {
            rc: &rc,
            ports: &ports,
            waker,
            rang: Rang::default(),
            auth: Publishers::new(&rc.config),
            fleet,
            alive: vec![],
            hand_pause: false,
            unresponsive: vec![false; rc.scenario.robot_count()],
            recorder,
        };
        if !plant.await_start()? {
            return Ok(());
        }
        plant.tick_loop()
    })?
}

/// The plant while it runs: its ports, its doorbell and what it knows of the fleet.
struct Plant<'r, 'w, 'a> {
    rc: &'r RunContext,
    ports: &'r Ports,
    waker: &'w mut Waker<'a>,
    /// What has rung and is not handled yet.
    rang: Rang,
    auth: Publishers,
    fleet: ipc::FleetView,
    alive: Vec<u8>,
    /// The station asked for a pause at the next tick (a hand-made fault, lockstep).
    hand_pause: bool,
    /// Robots that let a lockstep frame time out although the station reports them running
    /// (frozen or deaf behind its back): the plant stops waiting for them until they answer
    /// again, so that one of them costs one `clock.lockstep_timeout`, not one per frame.
    unresponsive: Vec<bool>,
    recorder: Option<RecorderGate>,
}

impl Plant<'_, '_, '_> {
    /// Sleeps on the doorbell; false once the process has been asked to terminate.
    fn sleep(&mut self, wake_at: u32, deadline: Option<u64>) -> Result<(bool, Woke), RunError> {
        let woke = self.waker.wait(wake_at, deadline, &mut self.rang)?;
        Ok((!ipc::termination_requested(), woke))
    }

    /// What the station said since it last rang: `station/fleet` and, in lockstep, a request to
    /// pause at the next tick. Read only when it rang (its ring is how it says anything).
    fn station_news(&mut self) -> Result<(), RunError> {
        // A ring that came while the plant was busy is in the bell, not yet in `rang`.
        self.waker.take(&mut self.rang)?;
        if !self.rang.take(source::STATION) {
            return Ok(());
        }
        if let Some(a) = self.fleet.refresh_if_changed()? {
            self.alive = a;
        }
        let mut hand = false;
        ipc::drain(&self.ports.resume, names::RESUME, |m| {
            hand |= m.tick == HAND_PAUSE;
        })?;
        self.hand_pause |= hand;
        Ok(())
    }

    /// Forgets what rang, except the station's news, which `station_news` reads.
    fn forget_rings(&mut self) {
        let station = self.rang.has(source::STATION);
        self.rang.clear_all();
        if station {
            self.rang.set(source::STATION);
        }
    }

    /// Waits for the station's go: every process has opened its ports by then.
    fn await_start(&mut self) -> Result<bool, RunError> {
        while !self.rang.has(source::START) {
            if !self.sleep(1, None)?.0 {
                return Ok(false);
            }
        }
        self.rang.clear(source::START);
        Ok(true)
    }

    fn tick_loop(&mut self) -> Result<(), RunError> {
        let s = &self.rc.scenario;
        let mut sim = Sim::new(self.rc)?;
        let total = s.total_ticks();
        let period_ns = 1e9 * s.dt() / s.speed;
        let mut lateness =
            common::latency::new_histogram().map_err(|source| RunError::Histogram {
                what: "the lateness histogram",
                source,
            })?;
        // Scheduled faults happen at exact ticks: the plant pauses there for the station.
        let fault_ticks: std::collections::BTreeSet<u64> =
            s.faults.iter().map(|f| s.ticks(f.at)).collect();
        let sweep_every = ((s.plant.rate_hz as f64 * SWEEP_PERIOD_S).round() as u64).max(1);
        self.alive = self.fleet.refresh()?;
        // A SCHED_FIFO process that spins would take a core from the fleet.
        if s.clock == ClockMode::Realtime && s.wait.spin_within(Duration::MAX).is_zero() {
            common::process::realtime_priority();
        }
        let t0 = Instant::now();
        let t0_ns = monotonic_ns();
        sim.report.tick_start_ns = (s.clock == ClockMode::Realtime).then_some(t0_ns);
        let mut tick: u64 = 0;
        loop {
            if ipc::termination_requested() {
                sim.write_outputs(self.rc, t0.elapsed(), &lateness)?;
                return Err(RunError::PeerLost(format!(
                    "terminated at tick {tick} of {total}, before the end of the scenario"
                )));
            }
            if s.clock == ClockMode::Realtime {
                let deadline_ns = t0_ns + (period_ns * tick as f64) as u64;
                let Some(started_ns) = self.await_tick(&mut sim, deadline_ns)? else {
                    continue;
                };
                let late = started_ns.saturating_sub(deadline_ns);
                let _ = lateness.record(late.max(1));
                if late as f64 > period_ns {
                    sim.report.deadline_misses += 1;
                }
            }
            let t = tick as f64 * s.dt();
            self.station_news()?;
            if s.clock == ClockMode::Lockstep && (fault_ticks.contains(&tick) || self.hand_pause) {
                self.hand_pause = false;
                match self.pause_for_station(tick, t)? {
                    Some(again) => self.hand_pause |= again,
                    None => continue,
                }
                self.station_news()?;
            }
            sim.mark_processes(&self.alive);
            if let Some(gate) = self.recorder.as_mut() {
                gate.admit(tick, &mut sim.report)?;
            }
            let finished = tick == total;
            publish_state(self.ports, &sim.world, tick, t, finished)?;
            if finished {
                if s.clock == ClockMode::Realtime {
                    // What rang since the last read is counted, as at every other tick.
                    self.read_rang(&mut sim, false)?;
                }
                // The final state is logged with the input that would be held over the next tick.
                sim.world.inputs(tick);
                sim.log(tick)?;
                break;
            }
            self.exchange(&mut sim, tick, tick.is_multiple_of(sweep_every))?;
            sim.world.inputs(tick);
            sim.observe(tick);
            sim.log(tick)?;
            sim.world.integrate();
            if let Some(i) = sim.world.robots.iter().position(|r| {
                !(r.q.x.is_finite() && r.q.y.is_finite() && r.v.x.is_finite() && r.v.y.is_finite())
            }) {
                sim.write_outputs(self.rc, t0.elapsed(), &lateness)?;
                return Err(RunError::Diverged { robot: i, t });
            }
            tick += 1;
        }
        sim.write_outputs(self.rc, t0.elapsed(), &lateness)?;
        tracing::info!(ticks = total, "plant finished");
        Ok(())
    }

    fn tracker_up(&self) -> bool {
        self.alive.get(self.rc.scenario.robot_count()) == Some(&liveness::RUNNING)
    }

    /// The camera's part of tick `tick`: the tracker captures and publishes, and in lockstep the
    /// plant waits for the answers to the frame published now. In realtime, `sweep` reads every
    /// robot's commands, not only the ones that rang.
    fn exchange(&mut self, sim: &mut Sim, tick: u64, sweep: bool) -> Result<(), RunError> {
        let schedule: CameraSchedule = self.rc.scenario.camera();
        let tracker_up = self.tracker_up();
        if tracker_up && schedule.needs_tracker(tick) {
            self.ports.tracker.ring(source::PLANT)?;
        }
        let frame = schedule.frame_published_at(tick).filter(|_| tracker_up);
        match self.rc.scenario.clock {
            ClockMode::Lockstep => {
                if !tracker_up || !schedule.needs_tracker(tick) {
                    sim.apply_accepted(tick);
                    return Ok(());
                }
                match frame {
                    // Only a capture: the tracker must have read this state before the plant
                    // runs further ahead than plant/state's buffer.
                    None => {
                        self.wait_for_ack(sim, tick)?;
                        sim.apply_accepted(tick);
                    }
                    Some(f) => self.collect_answers(sim, tick, f)?,
                }
            }
            ClockMode::Realtime => {
                // What rang since the plant last read, and at a sweep every robot: both after
                // the tick's state is out, not between its deadline and its publication.
                self.read_rang(sim, sweep)?;
                sim.apply_accepted(tick);
                if frame.is_some() {
                    sim.report.frames_published += 1;
                }
            }
        }
        Ok(())
    }

    /// Realtime: reads what rang since the last read, from the bell too, and every robot at a
    /// `sweep`; then forgets the rings but the station's.
    fn read_rang(&mut self, sim: &mut Sim, sweep: bool) -> Result<(), RunError> {
        self.waker.take(&mut self.rang)?;
        self.receive_rang(sim, sweep)?;
        self.forget_rings();
        Ok(())
    }

    /// Reads the robots that rang, or every robot when `all`, after an urgent ring (the
    /// station's news may change who runs) or when the bell overflowed.
    fn receive_rang(&mut self, sim: &mut Sim, all: bool) -> Result<(), RunError> {
        let all = all || self.rang.urgent || self.rang.has(common::doorbell::OVERFLOW);
        for i in 0..self.ports.cmds.len() {
            if self.rang.take(source::robot(i)) || all {
                self.receive_from(sim, i)?;
            }
        }
        Ok(())
    }

    /// Reads robot `i`'s command service.
    fn receive_from(&mut self, sim: &mut Sim, i: usize) -> Result<(), RunError> {
        receive_commands(
            self.ports,
            sim,
            &mut self.auth,
            &self.fleet,
            (i, None),
            |_| {},
        )
    }

    /// Realtime: sleeps until the tick's absolute CLOCK_MONOTONIC deadline, taking each command
    /// as it arrives meanwhile. Returns when it woke for the deadline (the tick's start), or
    /// None when woken by SIGTERM before it.
    fn await_tick(&mut self, sim: &mut Sim, deadline_ns: u64) -> Result<Option<u64>, RunError> {
        loop {
            // Each command wakes the plant (docs/hot-path.md: waiting for all of
            // them saved nothing measurable and made robot_to_plant report the last one's time).
            let (running, woke) = self.sleep(1, Some(deadline_ns))?;
            let now = monotonic_ns();
            if !running {
                return Ok(None);
            }
            if woke == Woke::TimedOut || now >= deadline_ns {
                // What rang meanwhile is read in `exchange`, after the tick's state is out: a
                // plant that woke late behind a backlog of commands publishes first.
                return Ok(Some(now));
            }
            // A restarted robot's new pid comes in the station's news, before its commands.
            self.station_news()?;
            self.receive_rang(sim, false)?;
            self.forget_rings();
        }
    }

    /// Lockstep: hands tick `tick` to the station and sleeps until it has applied every fault due
    /// there. No wall-clock timeout decides anything here; only the station's answer does.
    /// Returns None on SIGTERM, else whether another pause was asked for meanwhile.
    fn pause_for_station(&mut self, tick: u64, t: f64) -> Result<Option<bool>, RunError> {
        ctx(
            self.ports.pause.send_copy(PauseAt { tick, t, epoch: 0 }),
            || "sending plant/pause".to_string(),
        )?;
        self.ports.station.ring_urgent(source::PAUSE)?;
        let mut again = false;
        loop {
            let mut resumed = false;
            ipc::drain(&self.ports.resume, names::RESUME, |m| {
                resumed |= m.tick == tick;
                again |= m.tick == HAND_PAUSE;
            })?;
            if resumed {
                // The station published the fleet's new state before it resumed: read it
                // whether or not its ring came while the plant slept (on another CPU the
                // station may answer before the plant has looked even once).
                self.rang.set(source::STATION);
                return Ok(Some(again));
            }
            if !self.sleep(1, None)?.0 {
                return Ok(None);
            }
            self.forget_rings();
        }
    }

    /// Lockstep: waits until every robot the station reports running has answered frame `f`,
    /// or the tracker says it published another frame (a restarted tracker has none of the
    /// frames captured before it started).
    fn collect_answers(&mut self, sim: &mut Sim, tick: u64, f: u64) -> Result<(), RunError> {
        let n = self.ports.cmds.len();
        let mut answered = vec![false; n];
        let timeout = Duration::from_secs_f64(self.rc.scenario.lockstep_timeout);
        let deadline = monotonic_ns() + timeout.as_nanos() as u64;
        // The frame was published: an answer to it came (else the tracker rings).
        let mut published = false;
        loop {
            // Take what rang, then read it: a ring taken is read before the next sleep, and
            // every ring after the take counts towards that sleep's threshold.
            self.station_news()?;
            // Every answer rings, so only the robots that rang need a look; all of them after
            // an urgent ring (the station's news may change who runs) or an overflowed id.
            let look_at_all = self.rang.urgent || self.rang.has(common::doorbell::OVERFLOW);
            self.rang.urgent = false;
            for (i, done) in answered.iter_mut().enumerate() {
                if self.rang.take(source::robot(i)) || look_at_all {
                    let mut heard = false;
                    receive_commands(
                        self.ports,
                        sim,
                        &mut self.auth,
                        &self.fleet,
                        (i, Some(f)),
                        |frame| {
                            heard = true;
                            *done |= frame == f;
                        },
                    )?;
                    if heard && std::mem::take(&mut self.unresponsive[i]) {
                        tracing::info!(robot = i, "answers again; the plant waits for it again");
                    }
                    published |= *done;
                }
            }
            // The tracker acknowledges a frame only when it could not publish it.
            if self.rang.take(source::TRACKER) && self.ack_for(tick)?.is_some_and(|o| o != f) {
                break;
            }
            let pending = (0..n).filter(|&i| self.awaited(i, &answered)).count();
            if pending == 0 {
                break;
            }
            if monotonic_ns() >= deadline {
                self.timed_out(sim, &answered, f);
                break;
            }
            if !self.sleep(pending as u32, Some(deadline))?.0 {
                break;
            }
        }
        if published {
            sim.report.frames_published += 1;
        }
        sim.apply_accepted(tick);
        Ok(())
    }

    /// Whether the plant still waits for robot `i`'s answer.
    fn awaited(&self, i: usize, answered: &[bool]) -> bool {
        !answered[i] && !self.unresponsive[i] && self.alive.get(i) == Some(&liveness::RUNNING)
    }

    /// Last resort for a robot that died, froze or went deaf behind the station's back: its
    /// command is held, then the watchdog brakes it, and the plant waits for it no more until
    /// it answers again.
    fn timed_out(&mut self, sim: &mut Sim, answered: &[bool], f: u64) {
        for i in 0..answered.len() {
            if self.awaited(i, answered) {
                tracing::warn!(
                    robot = i,
                    frame = f,
                    "no answer within clock.lockstep_timeout; not waited for until it answers again"
                );
                sim.gate.counters.lockstep_timeouts += 1;
                self.unresponsive[i] = true;
            }
        }
    }

    /// The frame the tracker reports for `tick`, if its acknowledgement is here.
    fn ack_for(&mut self, tick: u64) -> Result<Option<u64>, RunError> {
        let mut answer = None;
        ipc::drain(&self.ports.ack, names::TRACKER_ACK, |a| {
            if a.tick == tick {
                answer = Some(a.frame);
            }
        })?;
        Ok(answer)
    }

    /// Waits for the tracker's acknowledgement of `tick`. Stops waiting as soon as the station
    /// reports the tracker down.
    fn wait_for_ack(&mut self, sim: &mut Sim, tick: u64) -> Result<(), RunError> {
        let timeout = Duration::from_secs_f64(self.rc.scenario.lockstep_timeout);
        let deadline = monotonic_ns() + timeout.as_nanos() as u64;
        loop {
            self.station_news()?;
            if self.ack_for(tick)?.is_some() {
                return Ok(());
            }
            if !self.tracker_up() {
                return Ok(());
            }
            if monotonic_ns() >= deadline {
                tracing::warn!(
                    tick,
                    "tracker did not acknowledge within clock.lockstep_timeout"
                );
                sim.gate.counters.lockstep_timeouts += 1;
                return Ok(());
            }
            if !self.sleep(1, Some(deadline))?.0 {
                return Ok(());
            }
            // Commands that rang meanwhile are read at the next frame.
            self.rang.urgent = false;
        }
    }
}

/// Which publishers may command which robot: only one of the process the station launched for
/// it (its pid in `station/fleet`). With `max_publishers(1)` a second process cannot even open a
/// publisher while the robot runs; this closes the gap while a killed robot's slot is free.
struct Publishers {
    config: iceoryx2::config::Config,
    /// Per robot: the last publisher looked at, the verdict, and the fleet epoch it was made in.
    verdicts: Vec<Option<(iceoryx2::identifiers::UniquePublisherId, bool, u64)>>,
}

impl Publishers {
    fn new(config: &iceoryx2::config::Config) -> Self {
        Self {
            config: config.clone(),
            verdicts: Default::default(),
        }
    }

    fn allowed(
        &mut self,
        robot: usize,
        publisher: iceoryx2::identifiers::UniquePublisherId,
        service: &ipc::PubFactory<Command>,
        fleet: &ipc::FleetView,
    ) -> bool {
        let expected = fleet.pid(robot);
        if expected == 0 {
            // Started by hand, without a station: nobody to check against.
            return true;
        }
        if self.verdicts.len() <= robot {
            self.verdicts.resize(robot + 1, None);
        }
        if let Some((id, ok, epoch)) = self.verdicts[robot] {
            // A refusal is looked at again once the station has news (a restart's new pid).
            if id == publisher && (ok || epoch == fleet.epoch()) {
                return ok;
            }
        }
        let mut node = None;
        service.dynamic_config().list_publishers(|d| {
            if d.publisher_id == publisher {
                node = Some(d.node_id);
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        });
        let pid = node
            .and_then(|id| Node::<Svc>::state_of(&self.config, id).ok().flatten())
            .and_then(|st| match st {
                NodeState::Alive(v) => {
                    use iceoryx2::node::NodeView;
                    v.details().as_ref().map(|d| d.process_id().value() as u32)
                }
                _ => None,
            });
        let ok = pid == Some(expected);
        if !ok {
            tracing::warn!(robot, expected, found = ?pid, "commands from a process the station did not launch for this robot; refused");
        }
        self.verdicts[robot] = Some((publisher, ok, fleet.epoch()));
        ok
    }
}

/// Reads robot `i`'s command service through the publisher check and the command gate, up to
/// and including an answer to frame `until` (lockstep: nothing newer can be there) or to the
/// end of the queue. `on_answer` gets the frame of every command robot `i`'s own process sent,
/// accepted or not: a refused answer (non-finite, say) is still an answer, so lockstep never
/// waits for another.
fn receive_commands(
    ports: &Ports,
    sim: &mut Sim,
    auth: &mut Publishers,
    fleet: &ipc::FleetView,
    (i, until): (usize, Option<u64>),
    mut on_answer: impl FnMut(u64),
) -> Result<(), RunError> {
    let now = monotonic_ns();
    while let Some(sample) = ctx(ports.cmds[i].receive(), || {
        format!("receiving robot/{i}/cmd")
    })? {
        if !auth.allowed(
            i,
            sample.header().publisher_id(),
            &ports.cmd_services[i],
            fleet,
        ) {
            sim.gate.counters.rejected_foreign += 1;
            continue;
        }
        let c = *sample.payload();
        let own = c.robot as usize == i;
        let across = |hop| common::latency::across(hop, sim.bridged[i]);
        if own {
            sim.hops
                .record_at(across("robot_to_plant"), c.stamp_ns, now);
        }
        let accepted = sim.gate.accept(i, &c).is_some();
        if accepted && c.valid != 0 {
            sim.hops
                .record_at(across("sensor_to_actuation"), c.pose_stamp_ns, now);
        }
        if accepted || own {
            on_answer(c.frame);
            if own && until.is_some_and(|f| c.frame >= f) {
                break;
            }
        }
    }
    Ok(())
}

/// Lockstep with a recording: the plant publishes tick k only once the station's recorder has
/// read up to tick k − `RECORDER_MAX_LAG`, so the recorder's subscribers (safe overflow: the
/// oldest sample goes when a buffer is full) never drop anything. The recorder does not wake on
/// every state: the plant nudges it (`recorder/wait`, event `RECORDER_NUDGE`) once half the lag
/// is used up, and waits (event `RECORDER_WAITING`, answered on `recorder/progress`) only when
/// all of it is. The recorder publishes its progress after every pass without a wake-up.
struct RecorderGate {
    progress: iceoryx2::port::subscriber::Subscriber<Svc, RecorderProgress, ()>,
    progress_event: iceoryx2::port::listener::Listener<Svc>,
    wait: iceoryx2::port::notifier::Notifier<Svc>,
    /// Newest progress: every plant/state up to this tick is recorded.
    recorded: Option<u64>,
    /// The progress at the last nudge: one nudge per progress.
    nudged_at: Option<Option<u64>>,
    timeout: Duration,
}

impl RecorderGate {
    fn open(
        node: &iceoryx2::node::Node<Svc>,
        lim: &ipc::Limits,
        timeout: Duration,
    ) -> Result<Self, RunError> {
        Ok(Self {
            progress: common::services::recorder_progress().subscriber(node, lim)?,
            progress_event: ipc::listener(
                node,
                lim,
                names::RECORDER_PROGRESS,
                lim.event_one_to_one(),
            )?,
            wait: ipc::notifier(node, lim, names::RECORDER_WAIT, lim.event_one_to_one())?,
            recorded: None,
            nudged_at: None,
            timeout,
        })
    }

    /// Ticks state `tick` would be ahead of the recorder's progress.
    fn lag(&self, tick: u64) -> u64 {
        match self.recorded {
            None => tick + 1,
            Some(r) => tick.saturating_sub(r),
        }
    }

    fn refresh(&mut self) -> Result<(), RunError> {
        ipc::drain(&self.progress, names::RECORDER_PROGRESS, |p| {
            self.recorded = Some(self.recorded.map_or(p.tick, |r| r.max(p.tick)));
        })?;
        Ok(())
    }

    fn notify(&self, event: usize) -> Result<(), RunError> {
        ctx(
            self.wait.notify_with_custom_event_id(EventId::new(event)),
            || "notifying recorder/wait".into(),
        )?;
        Ok(())
    }

    /// Waits until tick `tick` may be published. Gives up after `clock.lockstep_timeout` (the
    /// recorder then counts what it missed) or on SIGTERM (the main loop stops).
    fn admit(&mut self, tick: u64, report: &mut PlantReport) -> Result<(), RunError> {
        if self.lag(tick) < ipc::RECORDER_MAX_LAG / 2 {
            return Ok(());
        }
        self.refresh()?;
        if self.lag(tick) >= ipc::RECORDER_MAX_LAG / 2 && self.nudged_at != Some(self.recorded) {
            self.notify(ipc::RECORDER_NUDGE)?;
            self.nudged_at = Some(self.recorded);
        }
        if self.lag(tick) <= ipc::RECORDER_MAX_LAG {
            return Ok(());
        }
        report.recorder_waits += 1;
        let deadline = Instant::now() + self.timeout;
        // Wake-ups left from an earlier wait are stale.
        ctx(self.progress_event.try_wait(|_| {}), || {
            "draining recorder/progress events".into()
        })?;
        loop {
            // The recorder answers with its progress after its next pass.
            self.notify(ipc::RECORDER_WAITING)?;
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                report.recorder_timeouts += 1;
                tracing::warn!(
                    tick,
                    recorded = ?self.recorded,
                    "the recorder did not keep up within clock.lockstep_timeout; going on"
                );
                return Ok(());
            }
            ctx(
                self.progress_event
                    .timed_wait(|_| {}, left.min(Duration::from_millis(100))),
                || "waiting for recorder/progress".into(),
            )?;
            self.refresh()?;
            if self.lag(tick) <= ipc::RECORDER_MAX_LAG || ipc::termination_requested() {
                return Ok(());
            }
        }
    }
}

fn publish_state(
    ports: &Ports,
    world: &World,
    tick: u64,
    t: f64,
    finished: bool,
) -> Result<(), RunError> {
    let n = world.robots.len();
    let mut sample = ctx(ports.state.loan_slice_uninit(n), || {
        "loan plant/state".into()
    })?;
    *sample.user_header_mut() = PlantStateHeader {
        tick,
        t,
        stamp_ns: monotonic_ns(),
        robots: n as u32,
        finished: finished as u32,
    };
    let sample = sample.write_from_fn(|i| world.wire_state(i));
    ctx(sample.send(), || "send plant/state".into())?;
    ctx(ports.state_event.notify(), || "notify plant/state".into())?;
    Ok(())
}

struct Sim {
    world: World,
    report: PlantReport,
    safety: Safety,
    csv: std::io::BufWriter<std::fs::File>,
    log_every: u64,
    dt: f64,
    gate: CommandGate,
    hops: common::latency::HopRecorder,
    /// Robot i's commands cross hosts (it runs elsewhere than the plant).
    bridged: Vec<bool>,
    last_flush: Instant,
    last_status: Vec<u32>,
}

impl Sim {
    fn new(rc: &RunContext) -> Result<Self, RunError> {
        let s = &rc.scenario;
        let path = rc.run_dir.join(files::TRAJECTORY);
        let file = std::fs::File::create(&path)
            .map_err(RunError::io(format!("creating {}", path.display())))?;
        let mut csv = std::io::BufWriter::with_capacity(1 << 20, file);
        let _ = writeln!(csv, "t,robot,x,y,vx,vy,ux,uy,status");
        Ok(Sim {
            world: World::new(s),
            report: PlantReport {
                clock: s.clock.as_str().to_string(),
                robots: vec![RobotCounters::default(); s.robot_count()],
                ..Default::default()
            },
            safety: Safety::new(s.barrier.safe_distance, s.settle_after),
            csv,
            log_every: s.ticks(s.trajectory_interval).max(1),
            dt: s.dt(),
            gate: CommandGate::new(s.robot_count()),
            hops: Default::default(),
            bridged: (0..s.robot_count())
                .map(|i| s.host_index_of(common::id::ProcessId::robot(i)) != Some(rc.host))
                .collect(),
            last_flush: Instant::now(),
            last_status: vec![status::WAITING; s.robot_count()],
        })
    }

    /// Applies the commands the gate let through since the last tick.
    fn apply_accepted(&mut self, tick: u64) {
        for (i, u) in self.gate.take() {
            self.world.set_command(i, u, tick);
        }
    }

    /// Marks robots whose process is down or frozen, and logs every change of a robot's
    /// process state or watchdog state.
    fn mark_processes(&mut self, alive: &[u8]) {
        for (i, r) in self.world.robots.iter_mut().enumerate() {
            r.down = alive.get(i).is_some_and(|a| *a != liveness::RUNNING);
        }
    }

    fn observe(&mut self, tick: u64) {
        let t = tick as f64 * self.dt;
        let q: Vec<[f64; 2]> = self.world.robots.iter().map(|r| [r.q.x, r.q.y]).collect();
        self.safety.observe(t, &q);
        const TRACKED: u32 = status::WAITING | status::BRAKING | status::PROCESS_DOWN;
        for (i, r) in self.world.robots.iter().enumerate() {
            let (old, new) = (self.last_status[i] & TRACKED, r.status & TRACKED);
            if old != new {
                self.report.status_changes.push(StatusChange {
                    robot: i,
                    t,
                    braking: new & status::BRAKING != 0,
                    waiting: new & status::WAITING != 0,
                    process_down: new & status::PROCESS_DOWN != 0,
                });
                self.last_status[i] = r.status;
            }
        }
        count_status(
            &mut self.report.robots,
            self.world.robots.iter().map(|r| r.status),
        );
    }

    fn log(&mut self, tick: u64) -> Result<(), RunError> {
        if !tick.is_multiple_of(self.log_every) {
            return Ok(());
        }
        let t = tick as f64 * self.dt;
        for (i, r) in self.world.robots.iter().enumerate() {
            let u: V2 = r.applied;
            writeln!(
                self.csv,
                "{t},{i},{},{},{},{},{},{},{}",
                r.q.x, r.q.y, r.v.x, r.v.y, u.x, u.y, r.status
            )
            .map_err(RunError::io("writing trajectory.csv"))?;
        }
        // Readers may follow the file during a run.
        if self.last_flush.elapsed() > Duration::from_secs(1) {
            self.csv
                .flush()
                .map_err(RunError::io("writing trajectory.csv"))?;
            self.last_flush = Instant::now();
        }
        Ok(())
    }

    fn write_outputs(
        &mut self,
        rc: &RunContext,
        wall: Duration,
        lateness: &hdrhistogram::Histogram<u64>,
    ) -> Result<(), RunError> {
        self.csv
            .flush()
            .map_err(RunError::io("writing trajectory.csv"))?;
        self.safety.finish();
        let s = &rc.scenario;
        let r = &mut self.report;
        r.ticks = s.total_ticks();
        r.simulated_seconds = s.duration;
        r.wall_seconds = wall.as_secs_f64();
        r.speedup = s.duration / wall.as_secs_f64().max(1e-9);
        r.tick_lateness =
            (s.clock == ClockMode::Realtime).then(|| common::latency::Percentiles::of(lateness));
        r.min_pairwise = self.safety.min.clone();
        r.min_pairwise_after_settle = self.safety.min_after_settle.clone();
        r.steps_below_safe_distance = self.safety.steps_below;
        r.below_safe_distance = std::mem::take(&mut self.safety.events);
        r.commands = self.gate.counters.clone();
        let _ = self.hops.write(&rc.run_dir, "plant");
        let json = serde_json::to_string_pretty(&r).map_err(RunError::json("the plant report"))?;
        std::fs::write(rc.run_dir.join(files::PLANT_REPORT), json)
            .map_err(RunError::io("writing plant-report.json"))?;
        Ok(())
    }
}
