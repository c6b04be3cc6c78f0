//! The plant process: the world. It owns the true state, applies the robots' commands under the
//! watchdog and limits, and paces the fleet: by absolute wall-clock deadlines in realtime, by
//! waiting for the tracker and every live controller in lockstep (DESIGN.md, "Clocks").

pub mod stats;
pub mod world;

use common::control::V2;
use common::ipc::{self, ctx, names, Inbox, Outbox, Svc};
use common::messages::*;
use common::process::{files, RunContext, RunError};
use common::scenario::ClockMode;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use stats::*;
use std::io::Write;
use std::path::Path;
use std::time::{Duration, Instant};
use world::CommandGate;
use world::World;

struct Ports {
    state: Publisher<Svc, [RobotState], PlantStateHeader>,
    state_event: iceoryx2::port::notifier::Notifier<Svc>,
    trigger: iceoryx2::port::notifier::Notifier<Svc>,
    ack: Inbox<TrackerAck>,
    cmds: Vec<iceoryx2::port::subscriber::Subscriber<Svc, Command, ()>>,
    cmd_services: Vec<ipc::PubFactory<Command>>,
    /// Wake the plant when a command arrives: lockstep waits for them, realtime takes each one
    /// as it comes (so that it holds it, and measures it, at once) and applies it at the tick.
    cmd_listeners: Vec<iceoryx2::port::listener::Listener<Svc>>,
    /// Realtime: the next tick's deadline, beside the command listeners in one WaitSet.
    tick_timer: ipc::DeadlineTimer,
    start: iceoryx2::port::listener::Listener<Svc>,
    pause: Outbox<PauseAt>,
    resume: Inbox<PauseAt>,
    fleet_events: iceoryx2::port::listener::Listener<Svc>,
}

/// What the lockstep plant waits on, with the guards that tell which one fired.
struct Waits<'w, 'a> {
    waitset: &'w WaitSet<Svc>,
    ack: WaitSetGuard<'w, 'a, Svc>,
    cmds: Vec<WaitSetGuard<'w, 'a, Svc>>,
    tick: WaitSetGuard<'w, 'a, Svc>,
    resume: WaitSetGuard<'w, 'a, Svc>,
    fleet: WaitSetGuard<'w, 'a, Svc>,
}

impl Waits<'_, '_> {
    /// Sleeps until something arrives or `deadline`; consumes the wake-ups. False on SIGTERM.
    fn wait(&self, ports: &Ports, deadline: Instant) -> Result<bool, RunError> {
        let timeout = deadline.saturating_duration_since(Instant::now());
        self.wait_for(ports, timeout, &mut false)
    }

    /// As `wait`, and sets `tick_due` when the realtime tick timer has expired.
    fn wait_for(
        &self,
        ports: &Ports,
        timeout: Duration,
        tick_due: &mut bool,
    ) -> Result<bool, RunError> {
        Ok(ipc::wait_once(self.waitset, timeout, |id| {
            if id.has_event_from(&self.tick) {
                *tick_due |= ports.tick_timer.expired();
            }
            for (i, g) in self.cmds.iter().enumerate() {
                if id.has_event_from(g) {
                    let _ = ports.cmd_listeners[i].try_wait(|_| {});
                }
            }
            if id.has_event_from(&self.ack) {
                let _ = ports.ack.clear_events();
            }
            if id.has_event_from(&self.resume) {
                let _ = ports.resume.clear_events();
            }
            if id.has_event_from(&self.fleet) {
                let _ = ports.fleet_events.try_wait(|_| {});
            }
        })?)
    }
}

pub fn run(run_dir: &Path) -> Result<(), RunError> {
    let rc = RunContext::open(run_dir)?;
    let s = &rc.scenario;
    let lim = rc.limits;
    let node = ipc::create_node(&rc.config, "plant")?;
    let n = s.robot_count();

    let state_svc = ipc::open_plant_state(&node, &lim)?;
    let cmd_services = (0..n)
        .map(|i| ipc::open_pubsub::<Command>(&node, &lim, &names::cmd(i), lim.per_robot()))
        .collect::<Result<Vec<_>, _>>()?;
    let ports = Ports {
        state: ctx(
            state_svc
                .publisher_builder()
                .initial_max_slice_len(n)
                .create(),
            || "publisher on plant/state".to_string(),
        )?,
        state_event: ipc::notifier(&node, &lim, names::PLANT_STATE, lim.event_one_to_one())?,
        trigger: ipc::notifier(&node, &lim, names::TRACKER_TRIGGER, lim.event_one_to_one())?,
        ack: Inbox::open(
            &node,
            &lim,
            names::TRACKER_ACK,
            lim.per_robot(),
            lim.event_one_to_one(),
        )?,
        cmds: cmd_services
            .iter()
            .map(|f| {
                ctx(f.subscriber_builder().create(), || {
                    "subscriber on robot/<id>/cmd".into()
                })
            })
            .collect::<Result<_, _>>()?,
        cmd_services,
        cmd_listeners: (0..n)
            .map(|i| ipc::listener(&node, &lim, &names::cmd(i), lim.event_one_to_one()))
            .collect::<Result<_, _>>()?,
        tick_timer: ipc::DeadlineTimer::new()?,
        start: ipc::listener(&node, &lim, names::START, lim.event_one_to_one())?,
        pause: Outbox::open(
            &node,
            &lim,
            names::PAUSE,
            lim.per_robot(),
            lim.event_one_to_one(),
        )?,
        resume: Inbox::open(
            &node,
            &lim,
            names::RESUME,
            lim.per_robot(),
            lim.event_one_to_one(),
        )?,
        fleet_events: ipc::fleet_listener(&node, &lim)?,
    };
    let mut fleet = ipc::FleetView::open(&node, &lim, n)?;

    let waitset = ipc::new_waitset()?;
    let attach = |l, what| ipc::attach(&waitset, l, what);
    let start_guard = attach(&ports.start, "start")?;
    let waits = Waits {
        waitset: &waitset,
        ack: attach(&ports.ack.listener, "ack")?,
        cmds: ports
            .cmd_listeners
            .iter()
            .map(|l| attach(l, "cmd"))
            .collect::<Result<Vec<_>, _>>()?,
        resume: attach(&ports.resume.listener, "resume")?,
        fleet: attach(&ports.fleet_events, "fleet")?,
        tick: ctx(waitset.attach_notification(&ports.tick_timer), || {
            "attaching the tick timer to a WaitSet".to_string()
        })?,
    };

    ipc::announce_ready(&node, &lim, ipc::READY_PLANT)?;
    tracing::info!(
        robots = n,
        clock = s.clock.as_str(),
        "plant ready, waiting for the station"
    );

    // Wait for the station's go: every process has opened its ports by then.
    let mut started = false;
    while !started {
        let running = ipc::wait_once(&waitset, Duration::from_secs(1), |id| {
            if id.has_event_from(&start_guard) {
                started = true;
            }
        })?;
        if !running {
            return Ok(());
        }
    }
    let _ = ports.start.try_wait(|_| {});

    let mut sim = Sim::new(&rc)?;
    let schedule = s.camera();
    let total = s.total_ticks();
    let period = Duration::from_secs_f64(s.dt() / s.speed);
    let lockstep_timeout = Duration::from_secs_f64(s.lockstep_timeout);
    let mut lateness = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)
        .map_err(|e| RunError::Other(format!("histogram: {e}")))?;
    // Scheduled faults happen at exact ticks: the plant pauses there for the station.
    let fault_ticks: std::collections::BTreeSet<u64> =
        s.faults.iter().map(|f| s.ticks(f.at)).collect();
    let tracker_index = n;
    let mut alive = fleet.refresh()?;
    let mut auth = Publishers::new(&rc.config);
    let mut hand_pause = false;
    let mut recorder = match (s.clock, s.record_mcap) {
        (ClockMode::Lockstep, true) => Some(RecorderGate::open(&node, &lim, lockstep_timeout)?),
        _ => None,
    };

    // A SCHED_FIFO process that spins (wait = hybrid or poll) would take a core from the fleet.
    if s.clock == ClockMode::Realtime && s.wait == ipc::WaitStrategy::Event {
        realtime_priority();
    }
    let t0 = Instant::now();
    let t0_ns = monotonic_ns();
    let mut tick: u64 = 0;
    loop {
        if ipc::termination_requested() {
            sim.write_outputs(&rc, t0.elapsed(), &lateness)?;
            return Err(RunError::PeerLost(format!(
                "terminated at tick {tick} of {total}, before the end of the scenario"
            )));
        }
        if s.clock == ClockMode::Realtime {
            let deadline_ns = t0_ns + (period.as_nanos() as f64 * tick as f64) as u64;
            if !await_tick(&ports, &waits, &mut sim, &mut auth, &fleet, deadline_ns)? {
                continue;
            }
            let late = monotonic_ns().saturating_sub(deadline_ns);
            let _ = lateness.record(late.max(1));
            if late > period.as_nanos() as u64 {
                sim.report.deadline_misses += 1;
            }
        }
        let t = tick as f64 * s.dt();
        if s.clock == ClockMode::Lockstep {
            // A hand-made fault asks the plant to pause at the next tick.
            ports.resume.drain(|m| {
                if m.tick == HAND_PAUSE {
                    hand_pause = true;
                }
            })?;
            if fault_ticks.contains(&tick) || hand_pause {
                match pause_for_station(&ports, &waits, tick, t)? {
                    Some(again) => hand_pause = again,
                    None => continue,
                }
            }
        }
        if let Some(a) = fleet.refresh_if_changed()? {
            alive = a;
        }
        sim.mark_processes(&alive);

        if let Some(gate) = recorder.as_mut() {
            gate.admit(tick, &mut sim.report)?;
        }
        let finished = tick == total;
        publish_state(&ports, &sim.world, tick, t, finished)?;
        if finished {
            // The final state is logged with the input that would be held over the next tick.
            sim.world.inputs(tick);
            sim.log(tick)?;
            break;
        }

        let tracker_up = alive.get(tracker_index) == Some(&liveness::RUNNING);
        let mut frame = schedule.frame_published_at(tick).filter(|_| tracker_up);
        if tracker_up && schedule.needs_tracker(tick) {
            ctx(ports.trigger.notify(), || "trigger tracker".into())?;
        }
        match s.clock {
            ClockMode::Lockstep => {
                if tracker_up && schedule.needs_tracker(tick) {
                    // Collect answers to the frame the tracker really published, if any.
                    frame = wait_for_ack(
                        &waits,
                        &ports,
                        &mut fleet,
                        tracker_index,
                        tick,
                        lockstep_timeout,
                        &mut sim,
                    )?;
                }
                if let Some(f) = frame {
                    sim.report.frames_published += 1;
                    collect_answers(
                        &mut sim,
                        &ports,
                        &waits,
                        &mut fleet,
                        &mut auth,
                        &mut alive,
                        tick,
                        f,
                        lockstep_timeout,
                    )?;
                }
            }
            ClockMode::Realtime => {
                for i in 0..n {
                    receive_commands(&ports, &mut sim, &mut auth, &fleet, i, |_| {})?;
                }
                sim.apply_accepted(tick);
                if frame.is_some() {
                    sim.report.frames_published += 1;
                }
            }
        }

        sim.world.inputs(tick);
        sim.observe(tick);
        sim.log(tick)?;
        sim.world.integrate();
        if let Some(i) = sim.world.robots.iter().position(|r| {
            !(r.q.x.is_finite() && r.q.y.is_finite() && r.v.x.is_finite() && r.v.y.is_finite())
        }) {
            sim.write_outputs(&rc, t0.elapsed(), &lateness)?;
            return Err(RunError::Other(format!(
                "robot {i}'s state diverged at t = {t} s (not finite); stiff gains need plant.u_max and plant.v_max"
            )));
        }
        tick += 1;
    }
    sim.write_outputs(&rc, t0.elapsed(), &lateness)?;
    tracing::info!(ticks = total, "plant finished");
    Ok(())
}

/// Which publishers may command which robot: only one of the process the station launched for
/// it (its pid in `station/fleet`). With `max_publishers(1)` a second process cannot even open a
/// publisher while the robot runs; this closes the gap while a killed robot's slot is free.
struct Publishers {
    config: iceoryx2::config::Config,
    verdicts:
        std::collections::HashMap<(usize, iceoryx2::identifiers::UniquePublisherId), (bool, u64)>,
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
        if let Some((ok, epoch)) = self.verdicts.get(&(robot, publisher)) {
            // A refusal is looked at again once the station has news (a restart's new pid).
            if *ok || *epoch == fleet.epoch() {
                return *ok;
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
        self.verdicts
            .insert((robot, publisher), (ok, fleet.epoch()));
        ok
    }
}

/// Reads robot `i`'s command service through the publisher check and the command gate.
/// `on_answer` gets the frame of every command robot `i`'s own process sent, accepted or not:
/// a refused answer (non-finite, say) is still an answer, so lockstep never waits for another.
fn receive_commands(
    ports: &Ports,
    sim: &mut Sim,
    auth: &mut Publishers,
    fleet: &ipc::FleetView,
    i: usize,
    mut on_answer: impl FnMut(u64),
) -> Result<(), RunError> {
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
        if own {
            sim.hops.record("robot_to_plant", c.stamp_ns);
        }
        if sim.gate.accept(i, &c).is_some() {
            if c.valid != 0 {
                sim.hops.record("sensor_to_actuation", c.pose_stamp_ns);
            }
            on_answer(c.frame);
        } else if own {
            on_answer(c.frame);
        }
    }
    Ok(())
}

/// Lockstep: hands tick `tick` to the station and sleeps until it has applied every fault due
/// there. No wall-clock timeout decides anything here; only the station's answer does.
/// Returns None on SIGTERM, else whether another pause was asked for meanwhile.
fn pause_for_station(
    ports: &Ports,
    waits: &Waits,
    tick: u64,
    t: f64,
) -> Result<Option<bool>, RunError> {
    ports.pause.send(PauseAt { tick, t, epoch: 0 })?;
    let mut again = false;
    loop {
        let mut resumed = false;
        ports.resume.drain(|m| {
            resumed |= m.tick == tick;
            again |= m.tick == HAND_PAUSE;
        })?;
        if resumed {
            return Ok(Some(again));
        }
        if !waits.wait(ports, Instant::now() + Duration::from_secs(1))? {
            return Ok(None);
        }
    }
}

/// Lockstep: waits until every robot the station reports running has answered frame `f`.
#[allow(clippy::too_many_arguments)]
fn collect_answers(
    sim: &mut Sim,
    ports: &Ports,
    waits: &Waits,
    fleet: &mut ipc::FleetView,
    auth: &mut Publishers,
    alive: &mut Vec<u8>,
    tick: u64,
    f: u64,
    timeout: Duration,
) -> Result<(), RunError> {
    let n = ports.cmds.len();
    let mut answered = vec![false; n];
    let deadline = Instant::now() + timeout;
    loop {
        for (i, done) in answered.iter_mut().enumerate() {
            receive_commands(ports, sim, auth, fleet, i, |frame| *done |= frame == f)?;
        }
        if let Some(a) = fleet.refresh_if_changed()? {
            *alive = a;
        }
        let pending: Vec<usize> = (0..n)
            .filter(|&i| !answered[i] && alive.get(i) == Some(&liveness::RUNNING))
            .collect();
        if pending.is_empty() {
            break;
        }
        if Instant::now() >= deadline {
            // Last resort for a robot that died behind the station's back and was not yet
            // reported: its command is held, then the watchdog brakes it.
            for i in pending {
                tracing::warn!(
                    robot = i,
                    frame = f,
                    "no answer within clock.lockstep_timeout"
                );
                sim.gate.counters.lockstep_timeouts += 1;
            }
            break;
        }
        if !waits.wait(ports, deadline)? {
            break;
        }
    }
    sim.apply_accepted(tick);
    Ok(())
}

/// Waits for the tracker's answer to `tick`; returns the frame it published then. Stops
/// waiting as soon as the station reports the tracker down.
fn wait_for_ack(
    waits: &Waits,
    ports: &Ports,
    fleet: &mut ipc::FleetView,
    tracker_index: usize,
    tick: u64,
    timeout: Duration,
    sim: &mut Sim,
) -> Result<Option<u64>, RunError> {
    let deadline = Instant::now() + timeout;
    loop {
        let mut answer = None;
        ports.ack.drain(|a| {
            if a.tick == tick {
                answer = Some(a.frame);
            }
        })?;
        if let Some(f) = answer {
            return Ok((f != NO_FRAME).then_some(f));
        }
        fleet.refresh_if_changed()?;
        if !fleet.is_running(tracker_index) {
            return Ok(None);
        }
        if Instant::now() >= deadline {
            tracing::warn!(
                tick,
                "tracker did not acknowledge within clock.lockstep_timeout"
            );
            sim.gate.counters.lockstep_timeouts += 1;
            return Ok(None);
        }
        if !waits.wait(ports, deadline)? {
            return Ok(None);
        }
    }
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
            progress: ipc::subscriber(node, lim, names::RECORDER_PROGRESS, lim.per_robot())?,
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

/// Realtime: sleeps until the tick's absolute CLOCK_MONOTONIC deadline, taking each command as it
/// arrives meanwhile. Returns false when woken by SIGTERM before the deadline.
fn await_tick(
    ports: &Ports,
    waits: &Waits,
    sim: &mut Sim,
    auth: &mut Publishers,
    fleet: &ipc::FleetView,
    deadline_ns: u64,
) -> Result<bool, RunError> {
    ports.tick_timer.arm_at(deadline_ns)?;
    loop {
        let mut due = false;
        // The timer ends the wait; the timeout only bounds a lost timer expiry.
        let running = waits.wait_for(ports, Duration::from_secs(1), &mut due)?;
        for i in 0..ports.cmds.len() {
            receive_commands(ports, sim, auth, fleet, i, |_| {})?;
        }
        if !running {
            return Ok(false);
        }
        if due || monotonic_ns() >= deadline_ns {
            return Ok(true);
        }
    }
}

/// Tightens the plant's wake-ups for realtime: no timer slack (50 µs by default), and SCHED_FIFO
/// when the system allows it, so that followers and the tracker never delay a tick. The plant
/// sleeps between ticks, so it cannot starve them.
fn realtime_priority() {
    // SAFETY: plain syscalls on this process with valid arguments.
    unsafe {
        libc::prctl(libc::PR_SET_TIMERSLACK, 1, 0, 0, 0);
        let param = libc::sched_param { sched_priority: 10 };
        if libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) != 0 {
            tracing::info!("SCHED_FIFO not permitted; the plant runs at normal priority");
        } else {
            tracing::info!("plant runs SCHED_FIFO priority 10");
        }
    }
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
        r.tick_lateness = (s.clock == ClockMode::Realtime).then(|| Percentiles::of(lateness));
        r.min_pairwise = self.safety.min.clone();
        r.min_pairwise_after_settle = self.safety.min_after_settle.clone();
        r.steps_below_safe_distance = self.safety.steps_below;
        r.below_safe_distance = std::mem::take(&mut self.safety.events);
        r.commands = self.gate.counters.clone();
        let _ = self.hops.write(&rc.run_dir, "plant");
        let json = serde_json::to_string_pretty(&r)
            .map_err(|e| RunError::Other(format!("plant report: {e}")))?;
        std::fs::write(rc.run_dir.join(files::PLANT_REPORT), json)
            .map_err(RunError::io("writing plant-report.json"))?;
        Ok(())
    }
}
