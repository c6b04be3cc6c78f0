//! The station's supervision loop: it owns the fleet's state, hears about process events, the
//! lockstep plant's pauses and hand-made fault requests, and applies every fault.
//!
//! Lockstep faults are exact: the plant pauses at the fault's tick, the station applies it and
//! waits until it has taken effect (the process is reaped, stopped, continued, or restarted and
//! ready), publishes the fleet's new state on `station/fleet`, and only then lets the plant go
//! on. Nothing in what the robots do depends on a wall-clock timeout.

use crate::fleet::{cleanup_dead_nodes, Fleet};
use common::ipc::{self, names, Inbox, Outbox, Svc};
use common::messages::*;
use common::process::RunError;
use common::scenario::{fault_target_index, ClockMode, FaultAction, Scenario};
use iceoryx2::port::publisher::Publisher;
use serde::Serialize;
use std::path::Path;
use std::time::{Duration, Instant};

/// One fault, as the station applied or observed it.
#[derive(Debug, Clone, Serialize)]
pub struct FaultRecord {
    pub target: String,
    pub action: String,
    /// `scenario`, `hand` (ringleader kill …) or `unplanned` (the process died by itself or was
    /// killed outside ringleader).
    pub origin: String,
    /// Scheduled time, for scenario faults.
    pub scheduled_at: Option<f64>,
    /// Simulated time at which it took effect (lockstep: the exact tick).
    pub injected_at: f64,
    /// Simulated time at which the station knew of it (= injected_at for its own faults).
    pub detected_at: f64,
    /// Wall milliseconds the station took to apply it (restart: until the new process was ready).
    pub apply_ms: f64,
}

pub struct Outcome {
    pub faults: Vec<FaultRecord>,
}

struct Ports {
    mission: Outbox<Mission>,
    ready: iceoryx2::port::listener::Listener<Svc>,
    start: iceoryx2::port::notifier::Notifier<Svc>,
    state: iceoryx2::port::subscriber::Subscriber<Svc, [RobotState], PlantStateHeader>,
    fleet: Publisher<Svc, [ProcessEntry], FleetHeader>,
    fleet_event: iceoryx2::port::notifier::Notifier<Svc>,
    pause: Inbox<PauseAt>,
    resume: Outbox<PauseAt>,
    control: Inbox<ControlRequest>,
    reply: Outbox<ControlReply>,
}

const APPLIED: u32 = 0;
const REFUSED: u32 = 1;

impl Ports {
    /// Answers a hand-made fault request.
    fn answer(&self, r: &ControlRequest, t: f64, result: u32) -> Result<(), RunError> {
        self.reply.send(ControlReply {
            id: r.id,
            t,
            result,
            _pad: 0,
        })?;
        Ok(())
    }
}

struct State<'a> {
    s: &'a Scenario,
    run_dir: &'a Path,
    config: &'a iceoryx2::config::Config,
    fleet: Fleet,
    liveness: Vec<u8>,
    epoch: u64,
    faults: Vec<FaultRecord>,
    next_scheduled: usize,
    hand: Vec<ControlRequest>,
    sim_t: f64,
    tick: u64,
}

/// The process names of a fleet, in member order: plant, tracker, leader, follower-1 ….
pub fn member_names(followers: usize) -> Vec<String> {
    let mut v = vec!["plant".to_string(), "tracker".to_string()];
    v.extend((0..=followers).map(ipc::robot_name));
    v
}

impl State<'_> {
    /// The `station/fleet` index of a member: robots by id, the tracker last; None for the plant.
    fn liveness_index(&self, member: usize) -> Option<usize> {
        match member {
            0 => None,
            1 => Some(self.s.robot_count()),
            m => Some(m - 2),
        }
    }

    fn set_liveness(&mut self, member: usize, value: u8) {
        if let Some(i) = self.liveness_index(member) {
            self.liveness[i] = value;
        }
    }

    /// `value`, or DOWN when the process exited meanwhile.
    fn set_liveness_unless_gone(&mut self, member: usize, value: u8) {
        let alive = self.fleet.members[member].alive();
        self.set_liveness(member, if alive { value } else { liveness::DOWN });
    }

    fn publish_fleet(&mut self, ports: &Ports) -> Result<(), RunError> {
        self.epoch += 1;
        let mut sample = ipc::ctx(ports.fleet.loan_slice_uninit(self.liveness.len()), || {
            "loan station/fleet".into()
        })?;
        *sample.user_header_mut() = FleetHeader {
            epoch: self.epoch,
            tick: self.tick,
        };
        let live = &self.liveness;
        let n = self.s.robot_count();
        let members = &self.fleet.members;
        let sample = sample.write_from_fn(|i| ProcessEntry {
            // robots by id are members 2…, the tracker is member 1
            pid: members[if i == n { 1 } else { i + 2 }].pid.unwrap_or(0),
            liveness: live[i] as u32,
        });
        ipc::ctx(sample.send(), || "send station/fleet".into())?;
        ipc::ctx(ports.fleet_event.notify(), || "notify station/fleet".into())?;
        Ok(())
    }

    fn write_pids(&self) {
        crate::write_pids(self.run_dir, &self.fleet);
    }

    /// Applies one fault and waits until it has taken effect.
    fn apply(
        &mut self,
        ports: &Ports,
        member: usize,
        action: FaultAction,
        origin: &str,
        scheduled_at: Option<f64>,
    ) -> Result<(), RunError> {
        let started = Instant::now();
        let name = self.fleet.members[member].name.clone();
        match action {
            FaultAction::Kill => {
                self.fleet.kill_and_reap(member);
                cleanup_dead_nodes(self.config);
                self.set_liveness(member, liveness::DOWN);
            }
            FaultAction::Stop => {
                self.fleet.stop_and_wait(member);
                self.set_liveness_unless_gone(member, liveness::STOPPED);
            }
            FaultAction::Continue => {
                self.fleet.continue_and_wait(member);
                self.set_liveness_unless_gone(member, liveness::RUNNING);
            }
            FaultAction::Restart => {
                self.fleet.kill_and_reap(member);
                // The dead node's ports must go before the new process opens its own, or a
                // single-publisher service would refuse it.
                cleanup_dead_nodes(self.config);
                self.fleet.spawn(member)?;
                self.write_pids();
                wait_ready(ports, &mut self.fleet, member)?;
                if member == 2 {
                    // A restarted leader needs its mission again (Assumption 1).
                    ports
                        .mission
                        .send(leader::mission_of(&self.s.curve, &self.s.leader))?;
                }
                self.set_liveness(member, liveness::RUNNING);
            }
        }
        let apply_ms = started.elapsed().as_secs_f64() * 1e3;
        tracing::warn!(process = %name, ?action, t = self.sim_t, origin, "fault applied");
        self.faults.push(FaultRecord {
            target: name,
            action: action_name(action).to_string(),
            origin: origin.to_string(),
            scheduled_at,
            injected_at: self.sim_t,
            detected_at: self.sim_t,
            apply_ms,
        });
        Ok(())
    }

    /// Scenario faults due at the current time (lockstep: at exactly this tick).
    fn apply_scheduled(
        &mut self,
        ports: &Ports,
        exact_tick: Option<u64>,
    ) -> Result<bool, RunError> {
        let mut any = false;
        while let Some(f) = self.s.faults.get(self.next_scheduled).cloned() {
            let due = match exact_tick {
                Some(t) => self.s.ticks(f.at) <= t,
                None => f.at <= self.sim_t,
            };
            if !due {
                break;
            }
            self.next_scheduled += 1;
            if let Some(m) = self.fleet.by_name(&f.target) {
                self.apply(ports, m, f.action, "scenario", Some(f.at))?;
                any = true;
            }
        }
        Ok(any)
    }

    fn apply_hand(&mut self, ports: &Ports) -> Result<bool, RunError> {
        let requests = std::mem::take(&mut self.hand);
        for r in &requests {
            let target = target_of(r);
            let member = self.fleet.by_name(&target);
            let action = action_of(r.action);
            let result = match (member, action) {
                (Some(m), Some(a)) => {
                    self.apply(ports, m, a, "hand", None)?;
                    APPLIED
                }
                _ => REFUSED,
            };
            ports.answer(r, self.sim_t, result)?;
        }
        Ok(!requests.is_empty())
    }

    /// A process that exited without the station asking: a fault too, unless it is the plant.
    fn observe_exits(&mut self, ports: &Ports) -> Result<(), RunError> {
        let exited = self.fleet.poll();
        let mut changed = false;
        for i in exited {
            let m = &self.fleet.members[i];
            if i == 0 {
                if m.exit.is_some_and(|e| e.success()) {
                    continue;
                }
                return Err(RunError::ChildFailed(format!(
                    "the plant failed ({}); see {}/logs/plant.log",
                    crate::describe(m.exit),
                    self.run_dir.display()
                )));
            }
            let name = m.name.clone();
            tracing::warn!(process = %name, t = self.sim_t, "process exited ({}); treated as a fault", crate::describe(m.exit));
            cleanup_dead_nodes(self.config);
            self.set_liveness(i, liveness::DOWN);
            self.faults.push(FaultRecord {
                target: name,
                action: "exit".into(),
                origin: "unplanned".into(),
                scheduled_at: None,
                injected_at: self.sim_t,
                detected_at: self.sim_t,
                apply_ms: 0.0,
            });
            changed = true;
        }
        if changed {
            self.publish_fleet(ports)?;
        }
        Ok(())
    }
}

fn action_name(a: FaultAction) -> &'static str {
    match a {
        FaultAction::Kill => "kill",
        FaultAction::Stop => "stop",
        FaultAction::Continue => "continue",
        FaultAction::Restart => "restart",
    }
}

pub fn action_of(code: u32) -> Option<FaultAction> {
    match code {
        control_action::KILL => Some(FaultAction::Kill),
        control_action::STOP => Some(FaultAction::Stop),
        control_action::CONTINUE => Some(FaultAction::Continue),
        control_action::RESTART => Some(FaultAction::Restart),
        _ => None,
    }
}

pub fn target_of(r: &ControlRequest) -> String {
    let end = r
        .target
        .iter()
        .position(|b| *b == 0)
        .unwrap_or(r.target.len());
    String::from_utf8_lossy(&r.target[..end]).to_string()
}

/// Waits for one member's ready announcement (its ready id is its member index).
fn wait_ready(ports: &Ports, fleet: &mut Fleet, member: usize) -> Result<(), RunError> {
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let mut ready = false;
        ipc::ctx(
            ports.ready.timed_wait(
                |a| ready |= a.id.as_value() == member,
                Duration::from_millis(100),
            ),
            || "waiting for a restarted process".into(),
        )?;
        if ready {
            return Ok(());
        }
        if fleet.poll_one(member) {
            return Err(RunError::ChildFailed(format!(
                "{} exited while restarting",
                fleet.members[member].name
            )));
        }
        if Instant::now() > deadline || ipc::termination_requested() {
            return Err(RunError::ChildFailed(format!(
                "{} was not ready within 30 s of its restart",
                fleet.members[member].name
            )));
        }
    }
}

/// `before_start` runs once every process is ready and before the plant's first tick: the
/// recorder starts there, so that the processes forked before it do not inherit its memory (a
/// child's peak RSS counts the station's pages at fork time).
pub fn supervise(
    s: &Scenario,
    run_dir: &Path,
    config: &iceoryx2::config::Config,
    progress: bool,
    before_start: &mut dyn FnMut() -> Result<(), RunError>,
) -> Result<(Fleet, Outcome), RunError> {
    let lim = ipc::Limits::new(s.robot_count());
    let node = ipc::create_node(config, "station")?;
    let state_svc = ipc::open_plant_state(&node, &lim)?;
    let fleet_svc = ipc::open_fleet(&node, &lim)?;
    let ports = Ports {
        mission: Outbox::open(
            &node,
            &lim,
            names::MISSION,
            lim.mission(),
            lim.event_one_to_one(),
        )?,
        ready: ipc::listener(&node, &lim, names::READY, lim.event_ready())?,
        start: ipc::notifier(&node, &lim, names::START, lim.event_one_to_one())?,
        state: ipc::ctx(state_svc.subscriber_builder().create(), || {
            "subscriber on plant/state".into()
        })?,
        fleet: ipc::ctx(
            fleet_svc
                .publisher_builder()
                .initial_max_slice_len(s.robot_count() + 1)
                .create(),
            || "publisher on station/fleet".into(),
        )?,
        fleet_event: ipc::notifier(&node, &lim, names::FLEET, lim.event_one_to_many())?,
        pause: Inbox::open(
            &node,
            &lim,
            names::PAUSE,
            lim.per_robot(),
            lim.event_one_to_one(),
        )?,
        resume: Outbox::open(
            &node,
            &lim,
            names::RESUME,
            lim.per_robot(),
            lim.event_one_to_one(),
        )?,
        control: Inbox::open(
            &node,
            &lim,
            names::CONTROL,
            lim.control(),
            lim.event_control(),
        )?,
        reply: Outbox::open(
            &node,
            &lim,
            names::CONTROL_REPLY,
            lim.control_reply(),
            lim.event_one_to_many(),
        )?,
    };

    let mut fleet = Fleet::new(run_dir)?;
    let run_arg = run_dir.display().to_string();
    for name in member_names(s.follower_count()) {
        let mut args = vec!["--run".to_string(), run_arg.clone()];
        let binary = match name.as_str() {
            "plant" | "tracker" | "leader" => name.clone(),
            f => {
                args.push("--id".into());
                args.push(f.trim_start_matches("follower-").to_string());
                "follower".to_string()
            }
        };
        fleet.add(&name, &binary, args);
    }
    let mut st = State {
        s,
        run_dir,
        config,
        fleet,
        liveness: vec![liveness::RUNNING; s.robot_count() + 1],
        epoch: 0,
        faults: vec![],
        next_scheduled: 0,
        hand: vec![],
        sim_t: 0.0,
        tick: 0,
    };
    for i in 0..st.fleet.members.len() {
        st.fleet.spawn(i)?;
    }
    st.write_pids();

    let waitset = ipc::new_waitset()?;
    let rg = ipc::attach(&waitset, &ports.ready, "ready")?;
    let pg = ipc::attach(&waitset, &ports.pause.listener, "pause")?;
    let cg = ipc::attach(&waitset, &ports.control.listener, "control")?;

    // Ready: every process has opened its ports, so nothing it publishes from now on is lost.
    let expected = st.fleet.members.len();
    let mut seen = vec![false; expected];
    let ready_deadline =
        Instant::now() + Duration::from_secs(30) + Duration::from_millis(200 * expected as u64);
    while seen.iter().any(|x| !x) {
        let running = ipc::wait_once(&waitset, Duration::from_millis(200), |id| {
            if id.has_event_from(&rg) {
                let _ = ports.ready.try_wait(|a| {
                    if let Some(x) = seen.get_mut(a.id.as_value()) {
                        *x = true;
                    }
                });
            }
            // Not yet: hand requests wait in their queue until the fleet runs.
            if id.has_event_from(&cg) {
                let _ = ports.control.clear_events();
            }
            if id.has_event_from(&pg) {
                let _ = ports.pause.clear_events();
            }
        })?;
        if !running {
            return Err(RunError::Other(
                "interrupted while the fleet was starting".into(),
            ));
        }
        if let Some(i) = st.fleet.poll().into_iter().next() {
            let m = &st.fleet.members[i];
            return Err(RunError::ChildFailed(format!(
                "{} exited while starting ({}); see {}/logs/{}.log",
                m.name,
                crate::describe(m.exit),
                run_dir.display(),
                m.name
            )));
        }
        if Instant::now() > ready_deadline {
            let missing: Vec<&str> = (0..expected)
                .filter(|i| !seen[*i])
                .map(|i| st.fleet.members[i].name.as_str())
                .collect();
            return Err(RunError::ChildFailed(format!(
                "not ready in time: {}",
                missing.join(", ")
            )));
        }
    }

    before_start()?;
    // Assumption 1: the curve goes to the leader alone.
    ports
        .mission
        .send(leader::mission_of(&s.curve, &s.leader))?;
    ipc::ctx(ports.start.notify(), || "starting the plant".into())?;
    tracing::info!(processes = expected, "fleet started");

    let bar = crate::progress_bar(s, progress);
    let started = Instant::now();
    loop {
        let timeout = match s.clock {
            ClockMode::Lockstep => Duration::from_millis(250),
            // Wake in time for the next scheduled fault.
            ClockMode::Realtime => s
                .faults
                .get(st.next_scheduled)
                .map(|f| Duration::from_secs_f64(((f.at - st.sim_t) / s.speed).clamp(0.0, 0.25)))
                .unwrap_or(Duration::from_millis(250)),
        };
        let mut woke_pause = false;
        let running = ipc::wait_once(&waitset, timeout, |id| {
            if id.has_event_from(&pg) {
                woke_pause = true;
                let _ = ports.pause.clear_events();
            }
            if id.has_event_from(&cg) {
                let _ = ports.control.clear_events();
            }
            if id.has_event_from(&rg) {
                let _ = ports.ready.try_wait(|_| {});
            }
        })?;
        if !running {
            bar.abandon_with_message("interrupted");
            return Err(RunError::Other("interrupted".into()));
        }
        while let Some(sample) = ipc::ctx(ports.state.receive(), || "receiving plant/state".into())?
        {
            let h = sample.user_header();
            st.sim_t = h.t;
            st.tick = h.tick;
        }
        st.observe_exits(&ports)?;
        if st.fleet.members[0].exit.is_some_and(|e| e.success()) {
            let mut late = std::mem::take(&mut st.hand);
            ports.control.drain(|r| late.push(r))?;
            for r in late {
                ports.answer(&r, st.sim_t, REFUSED)?;
            }
            bar.finish_and_clear();
            st.fleet.stop_all(Duration::from_secs(3));
            return Ok((st.fleet, Outcome { faults: st.faults }));
        }

        // Read every wake: requests that came during start-up are still queued.
        {
            let mut requests = vec![];
            ports.control.drain(|r| requests.push(r))?;
            let fresh = !requests.is_empty();
            for r in requests {
                let valid = fault_target_index(&target_of(&r), s.follower_count()).is_some()
                    && action_of(r.action).is_some();
                if !valid {
                    tracing::warn!(target = %target_of(&r), action = r.action, "hand fault refused");
                    ports.answer(&r, st.sim_t, REFUSED)?;
                    continue;
                }
                st.hand.push(r);
            }
            if fresh && !st.hand.is_empty() {
                match s.clock {
                    // The plant pauses at its next tick; the fault is applied there.
                    ClockMode::Lockstep => ports.resume.send(PauseAt {
                        tick: HAND_PAUSE,
                        t: st.sim_t,
                        epoch: 0,
                    })?,
                    ClockMode::Realtime => {
                        if st.apply_hand(&ports)? {
                            st.publish_fleet(&ports)?;
                        }
                    }
                }
            }
        }

        match s.clock {
            ClockMode::Lockstep => {
                if woke_pause {
                    let mut pauses = vec![];
                    ports.pause.drain(|p| pauses.push(p))?;
                    for p in pauses {
                        st.sim_t = p.t;
                        st.tick = p.tick;
                        let a = st.apply_scheduled(&ports, Some(p.tick))?;
                        let b = st.apply_hand(&ports)?;
                        if a || b {
                            st.publish_fleet(&ports)?;
                        }
                        ports.resume.send(PauseAt {
                            tick: p.tick,
                            t: p.t,
                            epoch: st.epoch,
                        })?;
                    }
                }
            }
            ClockMode::Realtime => {
                if st.apply_scheduled(&ports, None)? {
                    st.publish_fleet(&ports)?;
                }
            }
        }

        bar.set_position((st.sim_t * 10.0) as u64);
        if s.clock == ClockMode::Lockstep {
            let el = started.elapsed().as_secs_f64();
            bar.set_message(format!("{:.1}× real time", st.sim_t / el.max(1e-9)));
        }
    }
}
