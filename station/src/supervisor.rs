//! The station's supervision loop: it owns the fleet's state, hears about process events, the
//! lockstep plant's pauses and hand-made fault requests, and applies every fault.
//!
//! Lockstep faults are exact: the plant pauses at the fault's tick, the station applies it and
//! waits until it has taken effect (the process is reaped, stopped, continued, or restarted and
//! ready), publishes the fleet's new state on `station/fleet`, and only then lets the plant go
//! on. Nothing in what the robots do depends on a wall-clock timeout.

use crate::fleet::{Fleet, Policy};
use crate::host_faults::{Effect, HostCondition};
use common::doorbell::Rang;
use common::id::ProcessId;
use common::ipc::{self, names, Outbox, Svc};
use common::messages::*;
use common::process::RunError;
use common::scenario::{
    check_action_fits, parse_fault_target, ClockMode, FaultAction, FaultTarget, Scenario,
};
use common::wake::{self, source, Ringer, WakeCtx, Waker};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::path::Path;
use std::time::{Duration, Instant};

pub use common::report::{FaultKind, FaultOrigin, FaultRecord};

pub struct Outcome {
    pub faults: Vec<FaultRecord>,
}

struct Ports {
    mission: Publisher<Svc, Mission, ()>,
    state: iceoryx2::port::subscriber::Subscriber<Svc, [RobotState], PlantStateHeader>,
    fleet: Publisher<Svc, [ProcessEntry], FleetHeader>,
    /// Wakes observers of `station/fleet` (the recorder, clients); the fleet's processes are
    /// rung instead.
    fleet_event: iceoryx2::port::notifier::Notifier<Svc>,
    pause: Subscriber<Svc, PauseAt, ()>,
    resume: Publisher<Svc, PauseAt, ()>,
    control: Subscriber<Svc, ControlRequest, ()>,
    reply: Outbox<ControlReply>,
    /// Every process's doorbell, in member order (plant, tracker, leader, follower-1 …).
    bells: Vec<Ringer>,
}

const APPLIED: u32 = 0;
const REFUSED: u32 = 1;

/// How long before its agent's exit is seen an unplanned partition of an emulated host may be
/// that same death: the kernel closes a killed agent's sockets at once, and the first host's
/// agent can report the closed link (wall milliseconds) before the station reaps the agent.
const DEATH_CLOSES_LINK_WITHIN: Duration = Duration::from_millis(500);

impl Ports {
    fn open(s: &Scenario, node: &Node<Svc>, wake: &WakeCtx) -> Result<Self, RunError> {
        let lim = wake.limits;
        let state_svc = ipc::open_plant_state(node, &lim)?;
        let fleet_svc = ipc::open_fleet(node, &lim)?;
        Ok(Ports {
            mission: common::services::mission().publisher(node, &lim)?,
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
            fleet_event: ipc::notifier(node, &lim, names::FLEET, lim.event_one_to_many())?,
            pause: common::services::pause().subscriber(node, &lim)?,
            resume: common::services::resume().publisher(node, &lim)?,
            control: common::services::control().subscriber(node, &lim)?,
            reply: common::services::control_reply().outbox(node, &lim)?,
            bells: member_ids(s.follower_count())
                .iter()
                .map(|m| Ringer::open(wake, node, &m.to_string()))
                .collect::<Result<_, _>>()?,
        })
    }

    fn plant(&self) -> &Ringer {
        &self.bells[0]
    }

    /// Hands the leader its curve (Assumption 1: to the leader alone).
    fn send_mission(&self, s: &Scenario) -> Result<(), RunError> {
        ipc::ctx(
            self.mission
                .send_copy(common::mission::mission_of(&s.curve, &s.leader)),
            || "sending the mission".into(),
        )?;
        self.bells[2].ring_urgent(source::STATION)?;
        Ok(())
    }

    /// Lets the lockstep plant go on after `p` (or asks it to pause: `HAND_PAUSE`).
    fn resume(&self, p: PauseAt) -> Result<(), RunError> {
        ipc::ctx(self.resume.send_copy(p), || "sending station/resume".into())?;
        self.plant().ring_urgent(source::STATION)?;
        Ok(())
    }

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

struct State<'a, 'w, 'x> {
    s: &'a Scenario,
    waker: &'w mut Waker<'x>,
    /// What has rung and is not handled yet.
    rang: Rang,
    run_dir: &'a Path,
    fleet: Fleet,
    liveness: Vec<u8>,
    epoch: u64,
    faults: Vec<FaultRecord>,
    next_scheduled: usize,
    hand: Vec<ControlRequest>,
    sim_t: f64,
    tick: u64,
    agents: &'a mut crate::hosts::Agents,
    /// What faults and the links left of each host.
    host_states: Vec<HostCondition>,
    /// Per host, when (wall, run's time) an unplanned partition that is not healed cut it.
    link_lost: Vec<Option<(Instant, f64)>>,
    line: Option<crate::host_faults::AgentLine>,
}

/// Host `host`'s unplanned partition at `cut` and its unplanned kill recorded last, at
/// `killed`, become one kill injected at `cut` (its `detected_at` stays `killed`).
fn fold_partition_into_kill(faults: &mut Vec<FaultRecord>, host: &str, (cut, killed): (f64, f64)) {
    let of_host = |r: &FaultRecord, kind| {
        r.host.as_deref() == Some(host) && r.action == kind && r.origin == FaultOrigin::Unplanned
    };
    faults.retain(|r| !(of_host(r, FaultKind::Partition) && r.injected_at == cut));
    for r in faults.iter_mut().rev() {
        if !(of_host(r, FaultKind::Kill) && r.injected_at == killed) {
            break;
        }
        r.injected_at = cut;
    }
}

/// The process names of a fleet, in member order: plant, tracker, leader, follower-1 ….
pub fn member_ids(followers: usize) -> Vec<ProcessId> {
    [ProcessId::Plant, ProcessId::Tracker]
        .into_iter()
        .chain((0..=followers).map(ProcessId::robot))
        .collect()
}

impl State<'_, '_, '_> {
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
        // The plant accepts a robot's commands from the process that writes them on its host:
        // for a robot on another host, the plant host's agent.
        let bridged = |m: usize| {
            let away = self.s.host_index_of(members[m].id).is_some_and(|h| h != 0);
            away.then(|| self.agents.base_pid()).flatten()
        };
        let sample = sample.write_from_fn(|i| {
            // robots by id are members 2…, the tracker is member 1
            let m = if i == n { 1 } else { i + 2 };
            ProcessEntry {
                pid: bridged(m).or(members[m].pid).unwrap_or(0),
                liveness: live[i] as u32,
            }
        });
        ipc::ctx(sample.send(), || "send station/fleet".into())?;
        ipc::ctx(ports.fleet_event.notify(), || "notify station/fleet".into())?;
        for (m, bell) in ports.bells.iter().enumerate() {
            if self.fleet.members[m].alive() {
                bell.ring_urgent(source::STATION)?;
            }
        }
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
        origin: FaultOrigin,
        scheduled_at: Option<f64>,
    ) -> Result<(), RunError> {
        let started = Instant::now();
        let id = self.fleet.members[member].id;
        match action {
            FaultAction::Kill => {
                self.fleet.kill_and_reap(member);
                self.agents.cleanup_dead_nodes();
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
                self.agents.cleanup_dead_nodes();
                self.fleet.spawn(member)?;
                self.write_pids();
                // The new pid before the new process's first command: the plant admits
                // commands only from the pid the station launched for a robot.
                self.set_liveness(member, liveness::DOWN);
                self.publish_fleet(ports)?;
                wait_ready(self.waker, &mut self.rang, &mut self.fleet, member)?;
                if member == 2 {
                    // A restarted leader needs its mission again (Assumption 1).
                    ports.send_mission(self.s)?;
                }
                self.set_liveness(member, liveness::RUNNING);
            }
            // `check_action_fits` keeps these to hosts.
            FaultAction::Partition | FaultAction::Heal => return Ok(()),
        }
        let apply_ms = started.elapsed().as_secs_f64() * 1e3;
        tracing::warn!(process = %id, ?action, t = self.sim_t, %origin, "fault applied");
        self.record(id, action.into(), (origin, scheduled_at), apply_ms, None);
        Ok(())
    }

    /// Records a fault that took effect now (the station's own: detected as injected).
    fn record(
        &mut self,
        target: ProcessId,
        action: FaultKind,
        (origin, scheduled_at): (FaultOrigin, Option<f64>),
        apply_ms: f64,
        host: Option<String>,
    ) {
        self.faults.push(FaultRecord {
            target,
            action,
            origin,
            scheduled_at,
            injected_at: self.sim_t,
            detected_at: self.sim_t,
            apply_ms,
            host,
        });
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
            any |= self.apply_to(
                ports,
                f.target,
                f.action,
                (FaultOrigin::Scenario, Some(f.at)),
            )?;
        }
        Ok(any)
    }

    /// Applies a fault to its target if what earlier faults left of the target's host allows
    /// it; returns whether it did.
    fn apply_to(
        &mut self,
        ports: &Ports,
        target: FaultTarget,
        action: FaultAction,
        (origin, scheduled_at): (FaultOrigin, Option<f64>),
    ) -> Result<bool, RunError> {
        let refused = |why: &str| {
            let name = self.s.fault_target_name(target);
            tracing::warn!(target = %name, %action, %origin, why, "fault not applied");
            Ok(false)
        };
        match target {
            FaultTarget::Host(h) => {
                let unplanned = origin == FaultOrigin::Unplanned;
                match self.host_states[h].after(action, unplanned) {
                    Ok((next, Effect::Apply)) => {
                        self.apply_host(h, action, (origin, scheduled_at))?;
                        self.host_states[h] = next;
                        Ok(true)
                    }
                    Ok((next, Effect::Held(why))) => {
                        let name = &self.s.hosts[h].name;
                        tracing::warn!(host = %name, %action, %origin, why, "the host stays cut off");
                        self.host_states[h] = next;
                        Ok(false)
                    }
                    Err(why) => refused(why),
                }
            }
            FaultTarget::Process(p) => {
                let host = self.s.host_index_of(p).unwrap_or(0);
                match self.fleet.by_id(p) {
                    _ if !self.host_states[host].reachable() => {
                        refused("its host is partitioned or killed")
                    }
                    Some(m) => self
                        .apply(ports, m, action, origin, scheduled_at)
                        .map(|()| true),
                    None => refused("not a process of this fleet"),
                }
            }
        }
    }

    /// A fault of host `h`: every robot it runs gets a record of its own, marked with the host.
    fn apply_host(
        &mut self,
        h: usize,
        action: FaultAction,
        (origin, scheduled_at): (FaultOrigin, Option<f64>),
    ) -> Result<(), RunError> {
        let started = Instant::now();
        let name = self.s.hosts[h].name.clone();
        let members = self.members_of(h);
        let alive: Vec<usize> = members
            .iter()
            .copied()
            .filter(|&m| self.fleet.members[m].alive())
            .collect();
        match action {
            FaultAction::Kill => {
                self.agents.kill(h);
                for &m in &members {
                    match self.fleet.members[m].host {
                        Some(_) => self.fleet.lost_with_host(m),
                        None => self.fleet.kill_and_reap(m),
                    }
                    self.set_liveness(m, liveness::DOWN);
                }
                self.agents.cleanup_dead_nodes();
                self.agents.remove_domain(h);
            }
            _ => {
                if let Some(line) = self.line.as_mut() {
                    line.ask((&mut *self.waker, &mut self.rang), &name, action)?;
                }
                for &m in &alive {
                    let value = match action {
                        FaultAction::Partition => liveness::CUT,
                        _ if self.fleet.members[m].stopped => liveness::STOPPED,
                        _ => liveness::RUNNING,
                    };
                    self.set_liveness_unless_gone(m, value);
                }
            }
        }
        let apply_ms = started.elapsed().as_secs_f64() * 1e3;
        tracing::warn!(host = %name, %action, t = self.sim_t, %origin, "host fault applied");
        for m in alive {
            let id = self.fleet.members[m].id;
            let host = Some(name.clone());
            self.record(id, action.into(), (origin, scheduled_at), apply_ms, host);
        }
        Ok(())
    }

    fn apply_hand(&mut self, ports: &Ports) -> Result<bool, RunError> {
        let requests = std::mem::take(&mut self.hand);
        for r in &requests {
            let fault = self.hand_fault(r);
            let applied = match fault {
                Some((t, a)) => self.apply_to(ports, t, a, (FaultOrigin::Hand, None))?,
                None => false,
            };
            ports.answer(r, self.sim_t, if applied { APPLIED } else { REFUSED })?;
        }
        Ok(!requests.is_empty())
    }

    /// What a hand-made request asks for, when it names a target and an action that fit.
    fn hand_fault(&self, r: &ControlRequest) -> Option<(FaultTarget, FaultAction)> {
        let hosts = &self.s.hosts;
        let target = parse_fault_target(&r.target_text(), self.s.follower_count(), hosts).ok()?;
        let action = FaultAction::of_control_code(r.action)?;
        check_action_fits(target, action, hosts).ok()?;
        Some((target, action))
    }

    /// A host whose link was lost: a partition of it, healed when the link comes back (its
    /// robots brake, then rejoin, as after a scheduled one); in lockstep over remote hosts,
    /// where a frame would wait for the lost host, the end of the run, naming it. (An emulated
    /// host's robots cost a lockstep run one `lockstep_timeout`, as frozen processes do.)
    fn observe_links(&mut self, ports: &Ports) -> Result<bool, RunError> {
        let mut changed = false;
        for (h, up) in self.agents.link_changes() {
            let name = &self.s.hosts[h].name;
            if self.s.clock == ClockMode::Lockstep && self.agents.remote() {
                if up {
                    continue;
                }
                self.forget_lost_hosts();
                return Err(RunError::PeerLost(format!(
                    "host {name} is lost to this lockstep run: its agent's Zenoh liveliness token \
                     is gone, or it has taken no bundle for a second (a frozen machine or a \
                     pulled cable); see its agent's log there"
                )));
            }
            tracing::warn!(host = %name, up, t = self.sim_t, "the link to a host changed");
            let action = if up {
                FaultAction::Heal
            } else {
                FaultAction::Partition
            };
            let target = FaultTarget::Host(h);
            let applied = self.apply_to(ports, target, action, (FaultOrigin::Unplanned, None))?;
            if applied {
                self.link_lost[h] = (!up).then(|| (Instant::now(), self.sim_t));
            }
            changed |= applied;
        }
        Ok(changed)
    }

    /// An agent that exited without the station asking. In realtime, that of a host but the
    /// first, killed by a signal, is the host's death, as a process's exit is a fault: an
    /// unplanned kill of the host (its robots brake; its processes went with their agent). An
    /// agent that ended by itself gave up on an error, which must not pass for a fault of the
    /// simulated world; the first host's agent carries everything that crosses; and a lockstep
    /// frame would wait for the dead host's robots (as for a remote host lost to a lockstep
    /// run): each of these ends the run, naming the agent.
    fn observe_agents(&mut self, ports: &Ports) -> Result<bool, RunError> {
        let mut changed = false;
        for h in self.agents.exited() {
            let how = self.agents.exit_of(h, self.run_dir);
            let signalled = self.agents.killed_by_signal(h);
            if h == 0 || self.s.clock == ClockMode::Lockstep || !signalled {
                return Err(RunError::PeerLost(how));
            }
            let name = &self.s.hosts[h].name;
            tracing::warn!(host = %name, t = self.sim_t, "{how}: taken as the death of host {name}");
            let target = FaultTarget::Host(h);
            let why = (FaultOrigin::Unplanned, None);
            let closed = self.link_lost[h].take();
            if self.apply_to(ports, target, FaultAction::Kill, why)? {
                changed = true;
                if let Some((when, t)) = closed {
                    if when.elapsed() < DEATH_CLOSES_LINK_WITHIN {
                        self.merge_closed_link_into_kill(h, t);
                    }
                }
            }
        }
        Ok(changed)
    }

    /// The unplanned partition of host `h` at `t` was its agent's death seen first: the
    /// host's kill just recorded takes its place and its time, and is detected now.
    fn merge_closed_link_into_kill(&mut self, h: usize, t: f64) {
        let name = &self.s.hosts[h].name;
        fold_partition_into_kill(&mut self.faults, name, (t, self.sim_t));
        tracing::info!(host = %name, t, "the link closed as its agent died: one kill");
    }

    /// The members that host `h` runs.
    fn members_of(&self, h: usize) -> Vec<usize> {
        (0..self.fleet.members.len())
            .filter(|&m| self.s.host_index_of(self.fleet.members[m].id) == Some(h))
            .collect()
    }

    /// The processes of hosts whose link is down are taken as gone before the run ends
    /// (normally, or because a remote host is lost to a lockstep run): an order to a frozen
    /// host would wait for an answer that does not come, once per order. An emulated host's
    /// agent, woken (SIGCONT) and stopped with the others, takes its processes with it.
    fn forget_lost_hosts(&mut self) {
        for h in self.agents.lost_hosts() {
            for m in self.members_of(h) {
                self.fleet.lost_far_away(m);
            }
        }
    }

    /// A process that exited without the station asking: a fault too, unless it is the plant.
    /// What the hosts' agents and links did first; one new `station/fleet` for all of it.
    fn observe_exits(&mut self, ports: &Ports) -> Result<(), RunError> {
        let mut changed = self.observe_agents(ports)?;
        changed |= self.observe_links(ports)?;
        let exited = self.fleet.poll();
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
            // At the last tick the other processes end as the plant does, and their exits can
            // be reaped before the plant's: that is the run's end, not a fault.
            let last_tick = self.s.duration - 0.5 / f64::from(self.s.plant.rate_hz);
            if m.exit.is_some_and(|e| e.success()) && self.sim_t >= last_tick {
                continue;
            }
            let id = m.id;
            tracing::warn!(process = %id, t = self.sim_t, "process exited ({}); treated as a fault", crate::describe(m.exit));
            self.agents.cleanup_dead_nodes();
            self.set_liveness(i, liveness::DOWN);
            self.record(
                id,
                FaultKind::Exit,
                (FaultOrigin::Unplanned, None),
                0.0,
                None,
            );
            changed = true;
        }
        if changed {
            self.publish_fleet(ports)?;
        }
        Ok(())
    }
}

/// Where a process that has not announced itself is: its scheduler state and the kernel
/// function it sleeps in (`/proc/<pid>/stat`, `/proc/<pid>/wchan`), so that a start that hangs
/// says where.
fn where_stuck(pid: u32) -> String {
    let state = std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| Some(s.rsplit_once(')')?.1.split_whitespace().next()?.to_string()))
        .unwrap_or_else(|| "gone".into());
    let wchan = std::fs::read_to_string(format!("/proc/{pid}/wchan")).unwrap_or_default();
    format!(
        "pid {pid}, state {state}, in {}",
        if wchan.is_empty() { "-" } else { &wchan }
    )
}

/// How long a process may take from its start to its ready announcement. Generous: a machine
/// whose page cache was just dropped pages every binary in again, and a CI run once saw the
/// plant and the tracker wait over 30 s in disk reads (`submit_bio_wait`) before their first
/// line. A process that is truly hung is still named, with where it waits.
const READY_WITHIN: Duration = Duration::from_secs(90);

/// Waits for one member's ready announcement (its ready id is its member index).
fn wait_ready(
    waker: &mut Waker,
    rang: &mut Rang,
    fleet: &mut Fleet,
    member: usize,
) -> Result<(), RunError> {
    let deadline = Instant::now() + READY_WITHIN;
    loop {
        if rang.has(source::ready(member)) {
            rang.clear(source::ready(member));
            return Ok(());
        }
        if fleet.poll_one(member) {
            return Err(RunError::ChildFailed(format!(
                "{} exited while restarting",
                fleet.members[member].id
            )));
        }
        if Instant::now() > deadline || ipc::termination_requested() {
            return Err(RunError::ChildFailed(format!(
                "{} was not ready within {} s of its restart",
                fleet.members[member].id,
                READY_WITHIN.as_secs()
            )));
        }
        waker.wait(1, Some(monotonic_ns() + 100_000_000), rang)?;
    }
}

/// `before_start` runs once every process is ready and before the plant's first tick: the
/// recorder starts there, so that the processes forked before it do not inherit its memory (a
/// child's peak RSS counts the station's pages at fork time).
pub fn supervise(
    s: &Scenario,
    run_dir: &Path,
    config: &iceoryx2::config::Config,
    (progress, plan): (bool, &common::placement::Plan),
    agents: &mut crate::hosts::Agents,
    before_start: &mut dyn FnMut() -> Result<(), RunError>,
) -> Result<(Fleet, Outcome), RunError> {
    let wake = WakeCtx::new(config, ipc::Limits::new(s.robot_count()), s.wait)
        .with_away(common::process::away(s, 0));
    let node = ipc::create_node(config, "station")?;
    let _services = ipc::RunServices::create(
        &node,
        &wake.limits,
        s.record_mcap && s.clock == ClockMode::Lockstep,
    )?;
    let ports = Ports::open(s, &node, &wake)?;
    let mut fleet = Fleet::new(run_dir)?;
    let policy = match s.clock {
        ClockMode::Lockstep => Policy::Batch,
        ClockMode::Realtime => Policy::Normal,
    };
    fleet.place(plan.clone(), policy);
    for id in member_ids(s.follower_count()) {
        let (binary, args) = common::launch::member_command(id, run_dir);
        fleet.add(id, &binary, args);
    }
    ipc::install_child_handler();
    wake::with_waker(&wake, &node, wake::STATION, |waker| {
        let mut st = State {
            s,
            waker,
            rang: Rang::default(),
            run_dir,
            fleet,
            liveness: vec![liveness::RUNNING; s.robot_count() + 1],
            epoch: 0,
            faults: vec![],
            next_scheduled: 0,
            hand: vec![],
            sim_t: 0.0,
            tick: 0,
            agents,
            host_states: vec![HostCondition::UP; s.hosts.len()],
            link_lost: vec![None; s.hosts.len()],
            line: None,
        };
        st.start_agents()?;
        st.launch_through_agents()?;
        st.line = crate::host_faults::AgentLine::open(&wake, &node, st.agents)?;
        st.start_fleet()?;
        before_start()?;
        ports.send_mission(s)?;
        ports.plant().ring_urgent(source::START)?;
        tracing::info!(processes = st.fleet.members.len(), "fleet started");
        st.supervise_loop(&ports, progress)?;
        Ok((st.fleet, Outcome { faults: st.faults }))
    })?
}

impl State<'_, '_, '_> {
    /// Starts the host agents, if any, and waits until the first host's is ready: then every
    /// agent has subscribed to what it receives, and nothing published from then on is lost.
    fn start_agents(&mut self) -> Result<(), RunError> {
        if self.agents.is_empty() {
            return Ok(());
        }
        self.agents.spawn()?;
        self.agents.hand_over(self.s, self.run_dir)?;
        let ready = source::ready(ipc::ready_id_of_agent(self.s.robot_count()));
        let within = self.agents.ready_within();
        let deadline = Instant::now() + within;
        while !self.rang.has(ready) {
            if let Some(e) = self.agents.failed(self.run_dir) {
                return Err(e);
            }
            if Instant::now() > deadline {
                return Err(RunError::PeerLost(format!(
                    "the agents were not ready within {:.0} s; see {}/logs/agent-*.log",
                    within.as_secs_f64(),
                    self.run_dir.display()
                )));
            }
            self.waker
                .wait(1, Some(monotonic_ns() + 200_000_000), &mut self.rang)?;
            if ipc::termination_requested() {
                return Err(RunError::Interrupted("while the agents were starting"));
            }
        }
        self.rang.clear(ready);
        Ok(())
    }

    /// From now on the processes of every host but the first are launched, signalled and reaped
    /// by their host's agent. The station becomes their subreaper: a process whose agent was
    /// killed comes to it, on an emulated host, and is reaped there.
    fn launch_through_agents(&mut self) -> Result<(), RunError> {
        let Some(client) = self.agents.exec_client(self.s, self.run_dir)? else {
            return Ok(());
        };
        // SAFETY: prctl with an integer argument has no memory effects.
        unsafe { libc::prctl(libc::PR_SET_CHILD_SUBREAPER, 1) };
        let s = self.s;
        self.fleet
            .launch_through(std::sync::Arc::new(client), |id| {
                let h = s.host_index_of(*id).filter(|&h| h != 0)?;
                Some((h, id.member_index() as u32))
            });
        Ok(())
    }

    /// Starts every process and waits until each has opened its ports, so that nothing it
    /// publishes from then on is lost.
    fn start_fleet(&mut self) -> Result<(), RunError> {
        for i in 0..self.fleet.members.len() {
            self.fleet.spawn(i)?;
        }
        self.write_pids();
        let expected = self.fleet.members.len();
        let deadline = Instant::now() + READY_WITHIN + Duration::from_millis(200 * expected as u64);
        loop {
            let missing: Vec<usize> = (0..expected)
                .filter(|i| !self.rang.has(source::ready(*i)))
                .collect();
            if missing.is_empty() {
                return Ok(());
            }
            if let Some(i) = self.fleet.poll().into_iter().next() {
                let m = &self.fleet.members[i];
                return Err(RunError::ChildFailed(format!(
                    "{} exited while starting ({}); see {}/logs/{}.log",
                    m.id,
                    crate::describe(m.exit),
                    self.run_dir.display(),
                    m.id
                )));
            }
            if Instant::now() > deadline {
                let names: Vec<String> = missing
                    .iter()
                    .map(|i| {
                        let m = &self.fleet.members[*i];
                        format!(
                            "{} ({})",
                            m.id,
                            m.pid.map_or("not started".into(), where_stuck)
                        )
                    })
                    .collect();
                return Err(RunError::ChildFailed(format!(
                    "not ready in time: {}",
                    names.join(", ")
                )));
            }
            self.waker
                .wait(1, Some(monotonic_ns() + 200_000_000), &mut self.rang)?;
            if ipc::termination_requested() {
                return Err(RunError::Interrupted("while the fleet was starting"));
            }
        }
    }

    /// How long the loop may sleep: in realtime, no later than the next scheduled fault.
    fn sleep_for(&self) -> Duration {
        let s = self.s;
        match s.clock {
            ClockMode::Lockstep => Duration::from_millis(250),
            ClockMode::Realtime => s
                .faults
                .get(self.next_scheduled)
                .map(|f| Duration::from_secs_f64(((f.at - self.sim_t) / s.speed).clamp(0.0, 0.25)))
                .unwrap_or(Duration::from_millis(250)),
        }
    }

    fn supervise_loop(&mut self, ports: &Ports, progress: bool) -> Result<(), RunError> {
        let s = self.s;
        let bar = crate::progress_bar(s, progress);
        let started = Instant::now();
        loop {
            let deadline = monotonic_ns() + self.sleep_for().as_nanos() as u64;
            self.waker.wait(1, Some(deadline), &mut self.rang)?;
            self.rang.clear_all();
            if ipc::termination_requested() {
                bar.abandon_with_message("interrupted");
                return Err(RunError::Interrupted("during the run"));
            }
            while let Some(sample) =
                ipc::ctx(ports.state.receive(), || "receiving plant/state".into())?
            {
                let h = sample.user_header();
                self.sim_t = h.t;
                self.tick = h.tick;
            }
            self.observe_exits(ports)?;
            if self.fleet.members[0].exit.is_some_and(|e| e.success()) {
                let mut late = std::mem::take(&mut self.hand);
                ipc::drain(&ports.control, names::CONTROL, |r| late.push(r))?;
                for r in late {
                    ports.answer(&r, self.sim_t, REFUSED)?;
                }
                bar.finish_and_clear();
                self.forget_lost_hosts();
                self.fleet.stop_all(Duration::from_secs(3));
                return Ok(());
            }
            self.take_hand_requests(ports)?;
            match s.clock {
                ClockMode::Lockstep => self.handle_pauses(ports)?,
                ClockMode::Realtime => {
                    if self.apply_scheduled(ports, None)? {
                        self.publish_fleet(ports)?;
                    }
                }
            }
            bar.set_position((self.sim_t * 10.0) as u64);
            if s.clock == ClockMode::Lockstep {
                let el = started.elapsed().as_secs_f64();
                bar.set_message(format!("{:.1}× real time", self.sim_t / el.max(1e-9)));
            }
        }
    }

    /// Reads hand-made fault requests (also those that came during start-up) and applies
    /// them: at once in realtime, at the plant's next tick in lockstep.
    fn take_hand_requests(&mut self, ports: &Ports) -> Result<(), RunError> {
        let mut requests = vec![];
        ipc::drain(&ports.control, names::CONTROL, |r| requests.push(r))?;
        let fresh = !requests.is_empty();
        for r in requests {
            if self.hand_fault(&r).is_none() {
                tracing::warn!(target = %r.target_text(), action = r.action, "hand fault refused");
                ports.answer(&r, self.sim_t, REFUSED)?;
                continue;
            }
            self.hand.push(r);
        }
        if fresh && !self.hand.is_empty() {
            match self.s.clock {
                ClockMode::Lockstep => ports.resume(PauseAt {
                    tick: HAND_PAUSE,
                    t: self.sim_t,
                    epoch: 0,
                })?,
                ClockMode::Realtime => {
                    if self.apply_hand(ports)? {
                        self.publish_fleet(ports)?;
                    }
                }
            }
        }
        Ok(())
    }

    /// Lockstep: applies every fault of the tick the plant paused at, then resumes it.
    fn handle_pauses(&mut self, ports: &Ports) -> Result<(), RunError> {
        let mut pauses = vec![];
        ipc::drain(&ports.pause, names::PAUSE, |p| pauses.push(p))?;
        for p in pauses {
            self.sim_t = p.t;
            self.tick = p.tick;
            let a = self.apply_scheduled(ports, Some(p.tick))?;
            let b = self.apply_hand(ports)?;
            if a || b {
                self.publish_fleet(ports)?;
            }
            ports.resume(PauseAt {
                tick: p.tick,
                t: p.t,
                epoch: self.epoch,
            })?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(
        robot: usize,
        action: FaultKind,
        origin: FaultOrigin,
        at: f64,
        host: &str,
    ) -> FaultRecord {
        FaultRecord {
            target: ProcessId::robot(robot),
            action,
            origin,
            scheduled_at: None,
            injected_at: at,
            detected_at: at,
            apply_ms: 0.0,
            host: Some(host.into()),
        }
    }

    fn kinds(faults: &[FaultRecord]) -> Vec<(usize, FaultKind, f64, f64)> {
        let id = |r: &FaultRecord| r.target.robot_id().unwrap_or(usize::MAX);
        faults
            .iter()
            .map(|r| (id(r), r.action, r.injected_at, r.detected_at))
            .collect()
    }

    #[test]
    fn a_closed_link_and_the_agent_s_death_read_as_one_kill_at_the_close() {
        use FaultKind::{Kill, Partition};
        use FaultOrigin::{Scenario, Unplanned};
        let mut faults = vec![
            rec(1, Partition, Scenario, 2.0, "shelf-a"),
            rec(5, Partition, Unplanned, 4.4, "shelf-b"),
            rec(1, Partition, Unplanned, 4.4, "shelf-a"),
            rec(2, Partition, Unplanned, 4.4, "shelf-a"),
            rec(1, Kill, Unplanned, 4.45, "shelf-a"),
            rec(2, Kill, Unplanned, 4.45, "shelf-a"),
        ];
        fold_partition_into_kill(&mut faults, "shelf-a", (4.4, 4.45));
        assert_eq!(
            kinds(&faults),
            [
                (1, Partition, 2.0, 2.0),
                (5, Partition, 4.4, 4.4),
                (1, Kill, 4.4, 4.45),
                (2, Kill, 4.4, 4.45),
            ]
        );
    }

    #[test]
    fn only_the_kill_recorded_last_takes_the_close_s_time() {
        use FaultKind::{Kill, Partition};
        use FaultOrigin::{Hand, Unplanned};
        let mut faults = vec![
            rec(6, Kill, Hand, 4.45, "shelf-b"),
            rec(1, Partition, Unplanned, 4.4, "shelf-a"),
            rec(5, Kill, Unplanned, 4.45, "shelf-b"),
            rec(1, Kill, Unplanned, 4.45, "shelf-a"),
        ];
        fold_partition_into_kill(&mut faults, "shelf-a", (4.4, 4.45));
        assert_eq!(
            kinds(&faults),
            [
                (6, Kill, 4.45, 4.45),
                (5, Kill, 4.45, 4.45),
                (1, Kill, 4.4, 4.45)
            ]
        );
    }
}
