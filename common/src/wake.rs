//! How the processes of a run wake each other: every process has one doorbell, and every input
//! rings it with an id that names the source (`source`). Two mechanisms serve the same topology,
//! chosen by `[ipc] wait`:
//! - `doorbell` (default): the futex bell of `crate::doorbell`, woken only by the ring that
//!   completes what its owner waits for;
//! - the WaitSet path (`event`, `hybrid`, `poll`): an iceoryx2 event service `doorbell/<process>`
//!   whose listener sits on a WaitSet (beside a timerfd for nanosecond deadlines). Every
//!   notification wakes the owner; it goes back to sleep until what it waits for is complete.
//!
//! Data always travels on iceoryx2 publish-subscribe services; a ring only says "look".

use crate::doorbell::{self, BellConfig, Doorbell, Rang, Woke};
use crate::ipc::{self, ctx, IpcError, Limits, Svc, WaitStrategy};
use crate::messages::{monotonic_ns, RingNote};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use std::cell::RefCell;
use std::collections::{HashMap, HashSet};
use std::rc::{Rc, Weak};
use std::sync::Arc;
use std::time::Duration;

/// Event ids that name who rang. Robots and ready announcements are offset by their id.
pub mod source {
    /// The process's own signal handler (SIGTERM, SIGINT; SIGCHLD in the station).
    pub const SIGNAL: usize = 0;
    /// The station: `station/fleet` changed, a lockstep resume, the mission.
    pub const STATION: usize = 1;
    /// The station's go for the plant's first tick.
    pub const START: usize = 2;
    /// The plant: a state for the tracker.
    pub const PLANT: usize = 3;
    /// The tracker: a pose (robots) or an acknowledgement the plant must read (plant).
    pub const TRACKER: usize = 4;
    /// The leader's broadcast (followers).
    pub const LEADER: usize = 5;
    /// A hand-made fault request (station).
    pub const CONTROL: usize = 6;
    /// The lockstep plant paused for faults (station).
    pub const PAUSE: usize = 7;
    /// A child process changed state (station, from its SIGCHLD handler).
    pub const CHILD: usize = 8;
    /// A process of the agent's host rang one of another host (agent; `agent/rings` says whom).
    pub const RELAY: usize = 9;
    /// The first host's agent answered a host fault (station).
    pub const AGENT: usize = 10;
    const OFFSET: usize = 16;

    /// Robot `id`'s command (plant).
    pub fn robot(id: usize) -> usize {
        OFFSET + id
    }
    /// A process announcing that its ports are open (station), by ready id.
    pub fn ready(id: usize) -> usize {
        OFFSET + id
    }
    /// The largest id a fleet of `robots` uses.
    pub fn max(robots: usize) -> usize {
        OFFSET + robots + 4
    }
}

/// A process's doorbell name: `plant`, `tracker`, `leader`, `follower-<i>`, `station`.
pub fn bell_file_name(process: &str) -> String {
    format!("doorbell-{process}")
}

fn event_service_name(process: &str) -> String {
    format!("doorbell/{process}")
}

/// What every process of a run needs to wake others and be woken.
#[derive(Debug, Clone)]
pub struct WakeCtx {
    pub config: iceoryx2::config::Config,
    pub bells: BellConfig,
    pub strategy: WaitStrategy,
    pub limits: Limits,
    /// Processes that run on other hosts: a ring for one goes through this host's agent.
    pub away: Arc<HashSet<String>>,
}

impl WakeCtx {
    pub fn new(config: &iceoryx2::config::Config, limits: Limits, strategy: WaitStrategy) -> Self {
        Self {
            config: config.clone(),
            bells: BellConfig::of(config),
            strategy,
            limits,
            away: Arc::default(),
        }
    }

    /// The same, on a host where `away` run elsewhere (their rings go to the host's agent).
    pub fn with_away(self, away: impl IntoIterator<Item = String>) -> Self {
        Self {
            away: Arc::new(away.into_iter().collect()),
            ..self
        }
    }

    fn event_service(
        &self,
        node: &Node<Svc>,
        process: &str,
    ) -> Result<ipc::EventFactory, IpcError> {
        let robots = self.limits.robots;
        ipc::open_event(
            node,
            &self.limits,
            &event_service_name(process),
            ipc::EventSpec {
                // Every process of the fleet, the station and hand-fault clients may ring.
                max_notifiers: robots + 4 + ipc::OBSERVERS,
                max_listeners: 2,
                max_event_id: source::max(robots),
            },
        )
    }
}

/// Something another process rings.
pub enum Ringer {
    Bell(Box<doorbell::Bell>),
    Event {
        notifier: Box<Notifier<Svc>>,
        name: String,
    },
    /// A process on another host, rung through this host's agent.
    Relay {
        port: Rc<RelayPort>,
        target: u32,
    },
}

/// A process's way to its host's agent: one publisher on `agent/rings` and the agent's doorbell,
/// shared by every `Ringer::Relay` of the node.
pub struct RelayPort {
    publisher: iceoryx2::port::publisher::Publisher<Svc, RingNote, ()>,
    agent: Ringer,
}

thread_local! {
    static RELAYS: RefCell<HashMap<String, Weak<RelayPort>>> = RefCell::default();
}

impl RelayPort {
    fn of(wake: &WakeCtx, node: &Node<Svc>) -> Result<Rc<Self>, IpcError> {
        let key = format!("{}{:?}", wake.config.global.prefix, node.id());
        if let Some(p) = RELAYS.with(|r| r.borrow().get(&key).and_then(Weak::upgrade)) {
            return Ok(p);
        }
        let port = Rc::new(RelayPort {
            publisher: crate::services::relay().publisher(node, &wake.limits)?,
            agent: Ringer::open_here(wake, node, AGENT)?,
        });
        RELAYS.with(|r| r.borrow_mut().insert(key, Rc::downgrade(&port)));
        Ok(port)
    }

    fn ring(&self, target: u32, source: usize, urgent: bool) -> Result<(), IpcError> {
        let note = RingNote {
            target,
            source: source as u32,
            urgent: urgent as u32,
            _pad: 0,
        };
        ctx(self.publisher.send_copy(note), || {
            format!("sending on {}", ipc::names::RELAY)
        })?;
        self.agent.ring(source::RELAY)
    }
}

/// The `RingNote::target` of a process name.
pub fn relay_target(process: &str) -> Option<u32> {
    if process == STATION {
        return Some(RingNote::STATION);
    }
    let p: crate::id::ProcessId = process.parse().ok()?;
    u32::try_from(p.member_index()).ok()
}

impl Ringer {
    /// Opens `process`'s doorbell; it need not exist yet. A process on another host is rung
    /// through this host's agent.
    pub fn open(wake: &WakeCtx, node: &Node<Svc>, process: &str) -> Result<Self, IpcError> {
        if wake.away.contains(process) {
            let target = relay_target(process).ok_or_else(|| IpcError::Setup {
                what: format!("ringing {process} on another host: not a process of the fleet"),
                source: "unknown process".into(),
            })?;
            let port = RelayPort::of(wake, node)?;
            return Ok(Ringer::Relay { port, target });
        }
        Self::open_here(wake, node, process)
    }

    /// Opens the doorbell of `process` on this host.
    pub fn open_here(wake: &WakeCtx, node: &Node<Svc>, process: &str) -> Result<Self, IpcError> {
        if wake.strategy.uses_doorbell() {
            let name = bell_file_name(process);
            return ctx(doorbell::Bell::open(&wake.bells, &name), || {
                format!("opening {name}")
            })
            .map(|b| Ringer::Bell(Box::new(b)));
        }
        let svc = wake.event_service(node, process)?;
        Ok(Ringer::Event {
            notifier: Box::new(ctx(svc.notifier_builder().create(), || {
                format!("notifier on {}", event_service_name(process))
            })?),
            name: event_service_name(process),
        })
    }

    /// A counted ring: the owner may sleep until the last of several such comes.
    pub fn ring(&self, source: usize) -> Result<(), IpcError> {
        match self {
            Ringer::Bell(b) => {
                b.ring(source);
                Ok(())
            }
            Ringer::Event { .. } => self.notify(source),
            Ringer::Relay { port, target } => port.ring(*target, source, false),
        }
    }

    /// A ring that wakes the owner whatever it waits for.
    pub fn ring_urgent(&self, source: usize) -> Result<(), IpcError> {
        match self {
            Ringer::Bell(b) => {
                b.ring_urgent(source);
                Ok(())
            }
            Ringer::Event { .. } => self.notify(source),
            Ringer::Relay { port, target } => port.ring(*target, source, true),
        }
    }

    fn notify(&self, source: usize) -> Result<(), IpcError> {
        if let Ringer::Event { notifier, name } = self {
            ctx(
                notifier.notify_with_custom_event_id(EventId::new(source)),
                || format!("ringing {name}"),
            )?;
        }
        Ok(())
    }
}

/// The owner's side of a process's doorbell.
pub enum Waker<'a> {
    Bell {
        bell: Box<Doorbell>,
        spin: Duration,
    },
    Events {
        waitset: &'a WaitSet<Svc>,
        listener: &'a Listener<Svc>,
        bell: WaitSetGuard<'a, 'a, Svc>,
        timer: &'a ipc::DeadlineTimer,
        timer_guard: WaitSetGuard<'a, 'a, Svc>,
    },
}

/// Deadlines nearer than this are kept by the timerfd in the WaitSet path; the WaitSet's own
/// timeouts are whole milliseconds.
const PRECISE_WITHIN: Duration = Duration::from_millis(50);

/// Runs `f` with `process`'s doorbell: creates (or adopts) it, makes it the one signal handlers
/// ring, and removes it when `f` returns.
pub fn with_waker<R>(
    wake: &WakeCtx,
    node: &Node<Svc>,
    process: &str,
    f: impl FnOnce(&mut Waker<'_>) -> R,
) -> Result<R, IpcError> {
    if let WaitStrategy::Doorbell { spin_us } = wake.strategy {
        let name = bell_file_name(process);
        let bell = ctx(Doorbell::create(&wake.bells, &name), || {
            format!("creating {name}")
        })?;
        bell.answer_signals();
        let mut w = Waker::Bell {
            bell: Box::new(bell),
            spin: Duration::from_micros(spin_us as u64),
        };
        return Ok(f(&mut w));
    }
    let svc = wake.event_service(node, process)?;
    let listener = ctx(svc.listener_builder().create(), || {
        format!("listener on {}", event_service_name(process))
    })?;
    let timer = ipc::DeadlineTimer::new()?;
    let waitset = ipc::new_waitset()?;
    let bell = ipc::attach(&waitset, &listener, "the doorbell")?;
    let timer_guard = ctx(waitset.attach_notification(&timer), || {
        "attaching a timerfd to the WaitSet".to_string()
    })?;
    let mut w = Waker::Events {
        waitset: &waitset,
        listener: &listener,
        bell,
        timer: &timer,
        timer_guard,
    };
    Ok(f(&mut w))
}

impl Waker<'_> {
    /// Sleeps until `wake_at` counted rings have come (the WaitSet path: any ring), an urgent
    /// ring or a signal comes, or `deadline` (CLOCK_MONOTONIC ns) passes. Adds what rang to
    /// `rang`. The caller checks `ipc::termination_requested()` afterwards.
    pub fn wait(
        &mut self,
        wake_at: u32,
        deadline: Option<u64>,
        rang: &mut Rang,
    ) -> Result<Woke, IpcError> {
        match self {
            Waker::Bell { bell, spin } => ctx(bell.wait(wake_at, deadline, *spin, rang), || {
                format!("waiting on {}", bell.name())
            }),
            Waker::Events { .. } => self.wait_events(deadline, rang),
        }
    }

    /// Takes what has rung, without waiting.
    pub fn take(&mut self, rang: &mut Rang) -> Result<(), IpcError> {
        match self {
            Waker::Bell { bell, .. } => {
                bell.take(rang);
                Ok(())
            }
            Waker::Events { listener, .. } => {
                ctx(listener.try_wait(|a| rang.set(a.id.as_value())), || {
                    "reading the doorbell".to_string()
                })?;
                Ok(())
            }
        }
    }

    fn wait_events(&mut self, deadline: Option<u64>, rang: &mut Rang) -> Result<Woke, IpcError> {
        let Waker::Events {
            waitset,
            listener,
            bell,
            timer,
            timer_guard,
        } = self
        else {
            unreachable!("only called for the WaitSet path")
        };
        let left = deadline.map(|d| Duration::from_nanos(d.saturating_sub(monotonic_ns())));
        if left.is_some_and(|l| l.is_zero()) {
            return Ok(Woke::TimedOut);
        }
        let precise = left.is_some_and(|l| l < PRECISE_WITHIN);
        if let (true, Some(d)) = (precise, deadline) {
            timer.arm_at(d)?;
        }
        // Without a deadline the wait ends by a ring or a signal; the timeout only bounds a lost
        // wake-up.
        let timeout = left.map_or(Duration::from_secs(1), |l| {
            if precise {
                l + Duration::from_millis(2)
            } else {
                l
            }
        });
        let (mut fired, mut expired) = (false, false);
        ipc::wait_once(waitset, timeout, |id| {
            if id.has_event_from(bell) {
                fired = true;
            }
            if id.has_event_from(timer_guard) {
                expired |= timer.expired();
            }
        })?;
        if fired {
            ctx(listener.try_wait(|a| rang.set(a.id.as_value())), || {
                "reading the doorbell".to_string()
            })?;
        }
        let timed_out = expired || deadline.is_some_and(|d| monotonic_ns() >= d);
        Ok(if fired || !timed_out {
            Woke::Rung
        } else {
            Woke::TimedOut
        })
    }
}

/// Creates the doorbells of `processes` before any of them starts (their owners adopt them), so
/// that no two processes race to create one.
pub fn create_bells(
    wake: &WakeCtx,
    node: &Node<Svc>,
    processes: &[String],
) -> Result<Vec<Ringer>, IpcError> {
    processes
        .iter()
        .map(|p| Ringer::open(wake, node, p))
        .collect()
}

/// Tells the station that this process has opened all its ports (ready ids: `ipc::READY_*`,
/// `ipc::ready_id_of_robot`).
pub fn announce_ready(wake: &WakeCtx, node: &Node<Svc>, ready_id: usize) -> Result<(), IpcError> {
    Ringer::open(wake, node, STATION)?.ring_urgent(source::ready(ready_id))
}

/// The station's doorbell.
pub const STATION: &str = "station";

/// The doorbell of a host's agent.
pub const AGENT: &str = "agent";
