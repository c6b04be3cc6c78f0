//! Service names, limits and the iceoryx2 set-up shared by every process of a run.
//!
//! Data moves on publish-subscribe services; what wakes a process is its doorbell
//! (`crate::wake`). The broadcasts that outside observers follow (`plant/state`, `leader/state`,
//! `station/fleet`) also keep an event service of the same name, which the fleet notifies but
//! does not listen to. All limits derive from the scenario alone, so that every process opens
//! every service with the same settings whatever order they start in; the station creates them
//! all before it starts a process (`RunServices`).

use crate::messages::*;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use std::path::{Path, PathBuf};

pub type Svc = ipc::Service;

#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// iceoryx2 (or the OS under it) refused a set-up step; its own error is the source.
    #[error("{what}")]
    Setup {
        what: String,
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
}

impl IpcError {
    /// The last OS error, for the set-up steps ringleader makes itself (timerfd).
    fn os(what: &str) -> Self {
        IpcError::Setup {
            what: what.into(),
            source: Box::new(std::io::Error::last_os_error()),
        }
    }
}

/// Wraps an iceoryx2 error with what was being done, keeping it as the source.
pub fn ctx<T, E: std::error::Error + Send + Sync + 'static>(
    r: Result<T, E>,
    what: impl FnOnce() -> String,
) -> Result<T, IpcError> {
    r.map_err(|e| IpcError::Setup {
        what: what(),
        source: Box::new(e),
    })
}

pub mod names {
    pub const PLANT_STATE: &str = "plant/state";
    pub const TRACKER_ACK: &str = "tracker/ack";
    pub const LEADER_STATE: &str = "leader/state";
    pub const MISSION: &str = "mission";
    pub const FLEET: &str = "station/fleet";
    pub const PAUSE: &str = "plant/pause";
    pub const RESUME: &str = "station/resume";
    pub const CONTROL: &str = "station/control";
    pub const CONTROL_REPLY: &str = "station/control-reply";
    /// The recorder's progress (pub-sub and event), lockstep runs with a recording only.
    pub const RECORDER_PROGRESS: &str = "recorder/progress";
    /// Event: the lockstep plant waits for the recorder's progress.
    pub const RECORDER_WAIT: &str = "recorder/wait";
    /// Rings for processes on other hosts, read by the host's agent.
    pub const RELAY: &str = "agent/rings";
    /// Host faults, from the station to the first host's agent, and its answers.
    pub const AGENT_CONTROL: &str = "agent/control";
    pub const AGENT_CONTROL_REPLY: &str = "agent/control-reply";

    pub fn pose(robot: usize) -> String {
        format!("robot/{robot}/pose")
    }
    pub fn neighbours(robot: usize) -> String {
        format!("robot/{robot}/neighbours")
    }
    pub fn cmd(robot: usize) -> String {
        format!("robot/{robot}/cmd")
    }
}

/// Process name of robot `id`: `leader` for 0, `follower-<id>` otherwise.
pub fn robot_name(id: usize) -> String {
    crate::id::ProcessId::robot(id).to_string()
}

/// Ready ids: 0 plant, 1 tracker, 2 + robot id for the robots.
pub fn ready_id_of_robot(robot: usize) -> usize {
    2 + robot
}
/// The ready id of the first host's agent: once it is ready, every other host's agent is too.
pub fn ready_id_of_agent(robots: usize) -> usize {
    2 + robots
}
pub const READY_PLANT: usize = 0;
pub const READY_TRACKER: usize = 1;

/// How many extra observers (station, recorders, external clients) every service admits.
pub const OBSERVERS: usize = 8;

/// How many ticks a lockstep plant may run ahead of the recorder's progress. Every topic carries
/// at most one message per tick, so the recorder never has more than this many unread messages
/// on any subscriber: below the per-robot buffer (16) and the `plant/state` buffer (64).
pub const RECORDER_MAX_LAG: u64 = 12;
/// Event ids on `recorder/wait`: "half the lag is used, drain now" and "the plant waits for
/// your progress".
pub const RECORDER_NUDGE: usize = 0;
pub const RECORDER_WAITING: usize = 1;

/// Limits derived from the fleet size.
#[derive(Debug, Clone, Copy)]
pub struct Limits {
    pub robots: usize,
}

impl Limits {
    pub fn new(robots: usize) -> Self {
        Self { robots }
    }
    fn nodes(&self) -> usize {
        self.robots + 4 + OBSERVERS
    }
}

/// iceoryx2 configuration of one run: its own prefix and root, so runs never see each other.
pub fn run_config(prefix: &str, root: &Path) -> Result<Config, IpcError> {
    let mut c = Config::default();
    c.global.prefix = ctx(FileName::new(prefix.as_bytes()), || {
        format!("prefix {prefix}")
    })?;
    let mut root_s = root.to_string_lossy().to_string();
    if !root_s.ends_with('/') {
        root_s.push('/');
    }
    let p = ctx(iceoryx2::prelude::Path::new(root_s.as_bytes()), || {
        format!("root path {root_s}")
    })?;
    c.global.set_root_path(&p);
    Ok(c)
}

/// The run's iceoryx2 config file, where `iox2` finds it when started from the run folder.
pub fn config_file(run_dir: &Path) -> PathBuf {
    run_dir.join("config").join("iceoryx2.toml")
}

/// The iceoryx2 config of host `index` of `[[hosts]]` (named `name`): the run's own for the
/// first host (the station's), `config/iceoryx2-<name>.toml` for the others, each a domain of
/// its own.
pub fn host_config_file(run_dir: &Path, index: usize, name: &str) -> PathBuf {
    if index == 0 {
        config_file(run_dir)
    } else {
        run_dir.join("config").join(format!("iceoryx2-{name}.toml"))
    }
}

pub fn write_config_file(run_dir: &Path, prefix: &str, root: &Path) -> std::io::Result<()> {
    write_config_at(&config_file(run_dir), prefix, root)
}

pub fn write_config_at(path: &Path, prefix: &str, root: &Path) -> std::io::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let mut root_s = root.to_string_lossy().to_string();
    if !root_s.ends_with('/') {
        root_s.push('/');
    }
    std::fs::write(
        path,
        format!(
            "# iceoryx2 settings of this run; `iox2 node list` from this folder shows the fleet.\n[global]\nprefix = \"{prefix}\"\nroot-path = \"{root_s}\"\n"
        ),
    )
}

pub fn load_config(run_dir: &Path) -> Result<Config, IpcError> {
    load_config_at(&config_file(run_dir))
}

pub fn load_config_at(path: &Path) -> Result<Config, IpcError> {
    let text = path.to_string_lossy().to_string();
    let fp = ctx(FilePath::new(text.as_bytes()), || {
        format!("config path {text}")
    })?;
    ctx(Config::from_file(&fp), || format!("reading {text}"))
}

pub fn create_node(config: &Config, name: &str) -> Result<Node<Svc>, IpcError> {
    let node_name = ctx(NodeName::new(name), || format!("node name {name}"))?;
    ctx(
        NodeBuilder::new()
            .config(config)
            .name(&node_name)
            .create::<Svc>(),
        || format!("creating node {name}"),
    )
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ctx(ServiceName::new(name), || format!("service name {name}"))
}

/// Shape of a pub-sub service.
#[derive(Debug, Clone, Copy)]
pub struct PubSubSpec {
    pub max_publishers: usize,
    pub max_subscribers: usize,
    pub buffer: usize,
    pub history: usize,
}

/// Shape of an event service.
#[derive(Debug, Clone, Copy)]
pub struct EventSpec {
    pub max_notifiers: usize,
    pub max_listeners: usize,
    pub max_event_id: usize,
}

impl Limits {
    /// `robot/<id>/{pose,neighbours,cmd}`: one writer, the robot and observers read.
    pub fn per_robot(&self) -> PubSubSpec {
        PubSubSpec {
            max_publishers: 1,
            max_subscribers: 2 + OBSERVERS,
            buffer: 16,
            history: 0,
        }
    }
    /// `leader/state`: one writer, every follower reads.
    pub fn broadcast(&self) -> PubSubSpec {
        PubSubSpec {
            max_publishers: 1,
            max_subscribers: self.robots + OBSERVERS,
            buffer: 16,
            history: 0,
        }
    }
    /// `plant/state`: the tracker, the station and observers read. Its buffer holds the states
    /// between two camera triggers that a late tracker has not read yet.
    pub fn plant_state(&self) -> PubSubSpec {
        PubSubSpec {
            max_publishers: 1,
            max_subscribers: 2 + OBSERVERS,
            buffer: 64,
            history: 0,
        }
    }
    /// `agent/rings`: every process of the host may ring one elsewhere; its agent reads. A
    /// frame rings each remote robot a few times, and the agent drains the buffer at each ring.
    pub fn relay(&self) -> PubSubSpec {
        PubSubSpec {
            max_publishers: self.robots + 4 + OBSERVERS,
            max_subscribers: 2,
            buffer: 4 * self.robots + 64,
            history: 0,
        }
    }
    pub fn mission(&self) -> PubSubSpec {
        PubSubSpec {
            max_publishers: 1,
            max_subscribers: 1 + OBSERVERS,
            buffer: 2,
            history: 1,
        }
    }
    pub fn event_one_to_one(&self) -> EventSpec {
        EventSpec {
            max_notifiers: 2,
            max_listeners: 2 + OBSERVERS,
            max_event_id: 8,
        }
    }
    pub fn event_one_to_many(&self) -> EventSpec {
        EventSpec {
            max_notifiers: 2,
            max_listeners: self.robots + OBSERVERS,
            max_event_id: 8,
        }
    }
    /// `station/control`: hand-made fault requests from any number of `ringleader` commands.
    pub fn control(&self) -> PubSubSpec {
        PubSubSpec {
            max_publishers: OBSERVERS,
            max_subscribers: 2,
            buffer: 16,
            history: 0,
        }
    }
    pub fn control_reply(&self) -> PubSubSpec {
        PubSubSpec {
            max_publishers: 1,
            max_subscribers: OBSERVERS,
            buffer: 16,
            history: 0,
        }
    }
}

pub type PubFactory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Svc, T, ()>;
pub type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Svc>;
pub type StateFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    Svc,
    [RobotState],
    PlantStateHeader,
>;

pub fn open_pubsub<T: core::fmt::Debug + ZeroCopySend + 'static>(
    node: &Node<Svc>,
    limits: &Limits,
    name: &str,
    spec: PubSubSpec,
) -> Result<PubFactory<T>, IpcError> {
    let sn = service_name(name)?;
    ctx(
        node.service_builder(&sn)
            .publish_subscribe::<T>()
            .max_publishers(spec.max_publishers)
            .max_subscribers(spec.max_subscribers)
            .subscriber_max_buffer_size(spec.buffer)
            .history_size(spec.history)
            .max_nodes(limits.nodes())
            .enable_safe_overflow(true)
            .open_or_create(),
        || format!("opening service {name}"),
    )
}

pub fn open_plant_state(node: &Node<Svc>, limits: &Limits) -> Result<StateFactory, IpcError> {
    let spec = limits.plant_state();
    let sn = service_name(names::PLANT_STATE)?;
    ctx(
        node.service_builder(&sn)
            .publish_subscribe::<[RobotState]>()
            .user_header::<PlantStateHeader>()
            .max_publishers(spec.max_publishers)
            .max_subscribers(spec.max_subscribers)
            .subscriber_max_buffer_size(spec.buffer)
            .history_size(spec.history)
            .max_nodes(limits.nodes())
            .enable_safe_overflow(true)
            .open_or_create(),
        || format!("opening service {}", names::PLANT_STATE),
    )
}

pub fn open_event(
    node: &Node<Svc>,
    limits: &Limits,
    name: &str,
    spec: EventSpec,
) -> Result<EventFactory, IpcError> {
    let sn = service_name(name)?;
    ctx(
        node.service_builder(&sn)
            .event()
            .max_notifiers(spec.max_notifiers)
            .max_listeners(spec.max_listeners)
            .event_id_max_value(spec.max_event_id)
            .max_nodes(limits.nodes())
            .open_or_create(),
        || format!("opening event service {name}"),
    )
}

/// Every service of a run, created with the run's settings before any process starts. The
/// station holds them for the whole run: the processes then only open services, and never race
/// each other to create one (an opener gives up with `HangsInCreation` when a creator on a
/// busy CPU takes longer than iceoryx2's creation timeout).
pub struct RunServices {
    _held: Vec<Box<dyn std::any::Any>>,
}

impl RunServices {
    /// `recorder`: also the lockstep recorder's services.
    pub fn create(node: &Node<Svc>, lim: &Limits, recorder: bool) -> Result<Self, IpcError> {
        let n = lim.robots;
        let mut held: Vec<Box<dyn std::any::Any>> = vec![
            Box::new(open_plant_state(node, lim)?),
            Box::new(open_event(
                node,
                lim,
                names::PLANT_STATE,
                lim.event_one_to_one(),
            )?),
            Box::new(open_fleet(node, lim)?),
            Box::new(open_event(
                node,
                lim,
                names::FLEET,
                lim.event_one_to_many(),
            )?),
            Box::new(crate::services::leader_state().open(node, lim)?),
            Box::new(open_event(
                node,
                lim,
                names::LEADER_STATE,
                lim.event_one_to_many(),
            )?),
            Box::new(crate::services::mission().open(node, lim)?),
            Box::new(crate::services::tracker_ack().open(node, lim)?),
            Box::new(crate::services::pause().open(node, lim)?),
            Box::new(crate::services::resume().open(node, lim)?),
            Box::new(crate::services::control().open(node, lim)?),
            Box::new(crate::services::control_reply().open(node, lim)?),
            Box::new(open_event(
                node,
                lim,
                names::CONTROL_REPLY,
                lim.event_one_to_many(),
            )?),
        ];
        for i in 0..n {
            held.push(Box::new(crate::services::pose(i).open(node, lim)?));
            held.push(Box::new(crate::services::cmd(i).open(node, lim)?));
            if i > 0 {
                held.push(Box::new(crate::services::neighbours(i).open(node, lim)?));
            }
        }
        if recorder {
            held.push(Box::new(
                crate::services::recorder_progress().open(node, lim)?,
            ));
            for name in [names::RECORDER_PROGRESS, names::RECORDER_WAIT] {
                held.push(Box::new(open_event(
                    node,
                    lim,
                    name,
                    lim.event_one_to_one(),
                )?));
            }
        }
        Ok(Self { _held: held })
    }
}

/// A publisher and the notifier that wakes its readers.
pub struct Outbox<T: core::fmt::Debug + ZeroCopySend + 'static> {
    pub name: String,
    pub publisher: Publisher<Svc, T, ()>,
    pub notifier: Notifier<Svc>,
}

impl<T: core::fmt::Debug + ZeroCopySend + Copy + 'static> Outbox<T> {
    pub fn open(
        node: &Node<Svc>,
        limits: &Limits,
        name: &str,
        spec: PubSubSpec,
        event: EventSpec,
    ) -> Result<Self, IpcError> {
        let ps = open_pubsub::<T>(node, limits, name, spec)?;
        let ev = open_event(node, limits, name, event)?;
        Ok(Self {
            name: name.to_string(),
            publisher: ctx(ps.publisher_builder().create(), || {
                format!("publisher on {name}")
            })?,
            notifier: ctx(ev.notifier_builder().create(), || {
                format!("notifier on {name}")
            })?,
        })
    }

    /// Publishes without waking anyone.
    pub fn publish_quiet(&self, value: T) -> Result<(), IpcError> {
        ctx(self.publisher.send_copy(value), || {
            format!("sending on {}", self.name)
        })?;
        Ok(())
    }

    pub fn notify(&self) -> Result<(), IpcError> {
        ctx(self.notifier.notify(), || {
            format!("notifying {}", self.name)
        })?;
        Ok(())
    }

    pub fn send(&self, value: T) -> Result<(), IpcError> {
        self.publish_quiet(value)?;
        self.notify()
    }
}

/// A subscriber and the listener that wakes on it.
pub struct Inbox<T: core::fmt::Debug + ZeroCopySend + 'static> {
    pub name: String,
    pub subscriber: Subscriber<Svc, T, ()>,
    pub listener: Listener<Svc>,
}

impl<T: core::fmt::Debug + ZeroCopySend + Copy + 'static> Inbox<T> {
    pub fn open(
        node: &Node<Svc>,
        limits: &Limits,
        name: &str,
        spec: PubSubSpec,
        event: EventSpec,
    ) -> Result<Self, IpcError> {
        let ps = open_pubsub::<T>(node, limits, name, spec)?;
        let ev = open_event(node, limits, name, event)?;
        Ok(Self {
            name: name.to_string(),
            subscriber: ctx(ps.subscriber_builder().create(), || {
                format!("subscriber on {name}")
            })?,
            listener: ctx(ev.listener_builder().create(), || {
                format!("listener on {name}")
            })?,
        })
    }

    /// Consumes pending wake-ups, so the WaitSet does not fire again at once.
    pub fn clear_events(&self) -> Result<(), IpcError> {
        ctx(self.listener.try_wait(|_| {}), || {
            format!("draining events of {}", self.name)
        })?;
        Ok(())
    }

    /// Every sample received since the last call, oldest first.
    pub fn drain(&self, f: impl FnMut(T)) -> Result<(), IpcError> {
        drain(&self.subscriber, &self.name, f)
    }
}

/// Every sample a subscriber holds, oldest first, copied out.
pub fn drain<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
    subscriber: &Subscriber<Svc, T, ()>,
    name: &str,
    mut f: impl FnMut(T),
) -> Result<(), IpcError> {
    while let Some(s) = ctx(subscriber.receive(), || format!("receiving on {name}"))? {
        f(*s.payload());
    }
    Ok(())
}

/// As `drain`, but stops after the first sample for which `last` is true: in lockstep nothing
/// newer than the frame waited for can be queued, so the receive that would find the queue
/// empty is saved.
pub fn drain_until<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
    subscriber: &Subscriber<Svc, T, ()>,
    name: &str,
    mut f: impl FnMut(T),
    mut last: impl FnMut(&T) -> bool,
) -> Result<(), IpcError> {
    while let Some(s) = ctx(subscriber.receive(), || format!("receiving on {name}"))? {
        let v = *s.payload();
        f(v);
        if last(&v) {
            break;
        }
    }
    Ok(())
}

/// Subscriber-only access (no wake-ups), e.g. the neighbours beside a pose.
pub fn subscriber<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<Svc>,
    limits: &Limits,
    name: &str,
    spec: PubSubSpec,
) -> Result<Subscriber<Svc, T, ()>, IpcError> {
    let ps = open_pubsub::<T>(node, limits, name, spec)?;
    ctx(ps.subscriber_builder().create(), || {
        format!("subscriber on {name}")
    })
}

pub fn publisher<T: core::fmt::Debug + ZeroCopySend + Copy + 'static>(
    node: &Node<Svc>,
    limits: &Limits,
    name: &str,
    spec: PubSubSpec,
) -> Result<Publisher<Svc, T, ()>, IpcError> {
    let ps = open_pubsub::<T>(node, limits, name, spec)?;
    ctx(ps.publisher_builder().create(), || {
        format!("publisher on {name}")
    })
}

pub fn notifier(
    node: &Node<Svc>,
    limits: &Limits,
    name: &str,
    spec: EventSpec,
) -> Result<Notifier<Svc>, IpcError> {
    let ev = open_event(node, limits, name, spec)?;
    ctx(ev.notifier_builder().create(), || {
        format!("notifier on {name}")
    })
}

pub fn listener(
    node: &Node<Svc>,
    limits: &Limits,
    name: &str,
    spec: EventSpec,
) -> Result<Listener<Svc>, IpcError> {
    let ev = open_event(node, limits, name, spec)?;
    ctx(ev.listener_builder().create(), || {
        format!("listener on {name}")
    })
}

pub fn attach<'w, 'a>(
    waitset: &'w WaitSet<Svc>,
    listener: &'a Listener<Svc>,
    what: &str,
) -> Result<WaitSetGuard<'w, 'a, Svc>, IpcError> {
    ctx(waitset.attach_notification(listener), || {
        format!("attaching {what} to a WaitSet")
    })
}

pub fn new_waitset() -> Result<WaitSet<Svc>, IpcError> {
    ctx(WaitSetBuilder::new().create::<Svc>(), || {
        "creating a WaitSet".to_string()
    })
}

/// True once SIGTERM or SIGINT has reached this process (or a WaitSet reported it).
pub fn termination_requested() -> bool {
    // `install_termination_handler` replaced iceoryx2's handler for both signals, so this flag
    // is the whole answer: a load, where asking iceoryx2 would take a lock on every call.
    TERMINATION.load(std::sync::atomic::Ordering::Relaxed)
}

static TERMINATION: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn on_termination(_signal: libc::c_int) {
    TERMINATION.store(true, std::sync::atomic::Ordering::Relaxed);
    // A process asleep on its doorbell wakes for it (a futex wait is restarted after a signal,
    // and the signal may come just before the wait starts).
    crate::doorbell::ring_own_bell(crate::wake::source::SIGNAL);
}

extern "C" fn on_child(_signal: libc::c_int) {
    crate::doorbell::ring_own_bell(crate::wake::source::CHILD);
}

/// Rings the process's own doorbell when a child changes state (the station reaps at once).
pub fn install_child_handler() {
    // SAFETY: sigaction with a zeroed struct, an empty mask and a handler that only rings the
    // doorbell (atomics and a futex syscall, async-signal-safe). SA_NOCLDSTOP: stops and
    // continues are the station's own doing.
    unsafe {
        let mut sa: libc::sigaction = std::mem::zeroed();
        sa.sa_sigaction = on_child as *const () as libc::sighandler_t;
        libc::sigemptyset(&mut sa.sa_mask);
        sa.sa_flags = libc::SA_NOCLDSTOP | libc::SA_RESTART;
        libc::sigaction(libc::SIGCHLD, &sa, std::ptr::null_mut());
    }
}

/// Takes SIGTERM and SIGINT over from iceoryx2's signal handler, once, at process start.
/// iceoryx2 keeps only the last signal it caught, SIGCONT included, so a SIGCONT delivered with a
/// SIGTERM (the station sends both when it stops the fleet, and pending signals arrive in
/// numeric order, SIGTERM first) would erase the request, and the process would be SIGKILLed
/// after the grace period without writing its outputs. This handler only sets a flag; without
/// SA_RESTART it still interrupts the WaitSet's sleep.
pub fn install_termination_handler() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        // iceoryx2 installs its handlers the first time it is asked; ours must come after.
        let _ = iceoryx2_bb_posix::signal::SignalHandler::termination_requested();
        // SAFETY: sigaction with a zeroed struct, an empty mask and a handler that only stores
        // to an atomic, which is async-signal-safe.
        unsafe {
            let mut sa: libc::sigaction = std::mem::zeroed();
            sa.sa_sigaction = on_termination as *const () as libc::sighandler_t;
            libc::sigemptyset(&mut sa.sa_mask);
            sa.sa_flags = 0;
            libc::sigaction(libc::SIGTERM, &sa, std::ptr::null_mut());
            libc::sigaction(libc::SIGINT, &sa, std::ptr::null_mut());
        }
    });
}

/// Keeps a termination request the WaitSet consumed and reported.
fn note_wait_result(r: iceoryx2::waitset::WaitSetRunResult) {
    if r == iceoryx2::waitset::WaitSetRunResult::TerminationRequest {
        TERMINATION.store(true, std::sync::atomic::Ordering::Relaxed);
    }
}

/// How a process waits for what wakes it (scenario `[ipc] wait`, `ringleader bench --wait`).
///
/// The wake-up of a blocked process, not the copy, dominates the latency of small messages on
/// these machines, so the strategy is a trade between latency and CPU. `Doorbell` is the
/// default; the other three are the WaitSet path (an iceoryx2 event service per process, whose
/// listener is a Unix datagram socket on an epoll WaitSet), kept to compare against.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitStrategy {
    /// Sleep on the process's doorbell, a futex in shared memory (`crate::doorbell`), after at
    /// most `spin_us` of polling it.
    Doorbell { spin_us: u32 },
    /// Sleep on the WaitSet (epoll) until an event arrives: no CPU while idle.
    Event,
    /// Poll the WaitSet without sleeping for up to `spin_us`, then sleep as `Event` does. It
    /// catches answers that come soon after the wait starts (request–response) at the price of
    /// up to `spin_us` of CPU per wait.
    Hybrid { spin_us: u32 },
    /// Poll the WaitSet without ever sleeping: the latency floor, and a core per process. For
    /// measurements with fewer processes than cores only.
    Poll,
}

impl Default for WaitStrategy {
    fn default() -> Self {
        WaitStrategy::DEFAULT
    }
}

impl WaitStrategy {
    /// The default: the doorbell, without polling first.
    pub const DEFAULT: WaitStrategy = WaitStrategy::Doorbell { spin_us: 0 };
    /// `hybrid`'s spin when the scenario gives none.
    pub const DEFAULT_SPIN_US: u32 = 50;

    /// How long to poll before sleeping, in a wait of at most `timeout`.
    pub fn spin_within(self, timeout: std::time::Duration) -> std::time::Duration {
        match self {
            WaitStrategy::Event => std::time::Duration::ZERO,
            WaitStrategy::Hybrid { spin_us } | WaitStrategy::Doorbell { spin_us } => {
                std::time::Duration::from_micros(spin_us as u64).min(timeout)
            }
            WaitStrategy::Poll => timeout,
        }
    }

    pub fn as_str(self) -> &'static str {
        match self {
            WaitStrategy::Doorbell { .. } => "doorbell",
            WaitStrategy::Event => "event",
            WaitStrategy::Hybrid { .. } => "hybrid",
            WaitStrategy::Poll => "poll",
        }
    }

    /// The spin budget this strategy was given, for those that have one.
    pub fn spin_us(self) -> Option<u32> {
        match self {
            WaitStrategy::Doorbell { spin_us } | WaitStrategy::Hybrid { spin_us } => Some(spin_us),
            _ => None,
        }
    }

    /// The strategy `name` with a spin budget (for those that take one).
    pub fn with_spin(self, spin_us: u32) -> Option<Self> {
        match self {
            WaitStrategy::Doorbell { .. } => Some(WaitStrategy::Doorbell { spin_us }),
            WaitStrategy::Hybrid { .. } => Some(WaitStrategy::Hybrid { spin_us }),
            _ => None,
        }
    }

    /// True for the futex doorbell, false for the WaitSet path.
    pub fn uses_doorbell(self) -> bool {
        matches!(self, WaitStrategy::Doorbell { .. })
    }

    fn encode(self) -> u64 {
        match self {
            WaitStrategy::Event => 0,
            WaitStrategy::Hybrid { spin_us } => (1 << 32) | spin_us as u64,
            WaitStrategy::Poll => 2 << 32,
            WaitStrategy::Doorbell { spin_us } => (3 << 32) | spin_us as u64,
        }
    }

    fn decode(v: u64) -> Self {
        match v >> 32 {
            1 => WaitStrategy::Hybrid { spin_us: v as u32 },
            2 => WaitStrategy::Poll,
            3 => WaitStrategy::Doorbell { spin_us: v as u32 },
            _ => WaitStrategy::Event,
        }
    }
}

impl std::str::FromStr for WaitStrategy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "doorbell" => Ok(WaitStrategy::default()),
            "event" => Ok(WaitStrategy::Event),
            "hybrid" => Ok(WaitStrategy::Hybrid {
                spin_us: WaitStrategy::DEFAULT_SPIN_US,
            }),
            "poll" => Ok(WaitStrategy::Poll),
            other => Err(format!(
                "unknown wait strategy \"{other}\", expected \"doorbell\", \"event\", \"hybrid\" or \"poll\""
            )),
        }
    }
}

static WAIT_STRATEGY: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);

/// Sets how every later `wait_once` of this process waits (once, at start-up).
pub fn set_wait_strategy(w: WaitStrategy) {
    WAIT_STRATEGY.store(w.encode(), std::sync::atomic::Ordering::Relaxed);
}

pub fn wait_strategy() -> WaitStrategy {
    WaitStrategy::decode(WAIT_STRATEGY.load(std::sync::atomic::Ordering::Relaxed))
}

/// Sleeps on the WaitSet until something fires or `timeout` passes, calling `on` for each fired
/// attachment, the way this process's `WaitStrategy` says. Returns false once the process has
/// been asked to terminate (SIGTERM, SIGINT). Any other signal that interrupts the wait
/// (SIGCONT after a SIGSTOP fault, SIGCHLD) is not a reason to stop, even though the WaitSet
/// reports it as `Interrupt`.
pub fn wait_once(
    waitset: &WaitSet<Svc>,
    timeout: std::time::Duration,
    mut on: impl FnMut(WaitSetAttachmentId<Svc>),
) -> Result<bool, IpcError> {
    let spin = wait_strategy().spin_within(timeout);
    if !spin.is_zero() {
        let until = std::time::Instant::now() + spin;
        loop {
            let mut fired = false;
            note_wait_result(ctx(
                waitset.wait_and_process_once_with_timeout(
                    |id| {
                        fired = true;
                        on(id);
                        CallbackProgression::Continue
                    },
                    std::time::Duration::ZERO,
                ),
                || "polling the WaitSet".to_string(),
            )?);
            if fired || termination_requested() {
                return Ok(!termination_requested());
            }
            let now = std::time::Instant::now();
            if now >= until {
                break;
            }
            std::hint::spin_loop();
        }
        if spin >= timeout {
            return Ok(!termination_requested());
        }
    }
    note_wait_result(ctx(
        waitset.wait_and_process_once_with_timeout(
            |id| {
                on(id);
                CallbackProgression::Continue
            },
            timeout - spin,
        ),
        || "waiting on the WaitSet".to_string(),
    )?);
    Ok(!termination_requested())
}

/// A CLOCK_MONOTONIC timer that a WaitSet can wait on beside its listeners, with nanosecond
/// deadlines: the WaitSet's own timeouts are whole milliseconds (epoll), too coarse for a
/// 1 kHz plant.
#[derive(Debug)]
pub struct DeadlineTimer {
    fd: iceoryx2_bb_posix::file_descriptor::FileDescriptor,
}

impl iceoryx2_bb_posix::file_descriptor::FileDescriptorBased for DeadlineTimer {
    fn file_descriptor(&self) -> &iceoryx2_bb_posix::file_descriptor::FileDescriptor {
        &self.fd
    }
}

impl iceoryx2_bb_posix::file_descriptor_set::SynchronousMultiplexing for DeadlineTimer {}

impl DeadlineTimer {
    pub fn new() -> Result<Self, IpcError> {
        // SAFETY: timerfd_create has no memory effects; the fd is owned (closed on drop) below.
        let raw = unsafe {
            libc::timerfd_create(
                libc::CLOCK_MONOTONIC,
                libc::TFD_NONBLOCK | libc::TFD_CLOEXEC,
            )
        };
        let fd = iceoryx2_bb_posix::file_descriptor::FileDescriptor::new(raw)
            .ok_or_else(|| IpcError::os("creating a timerfd"))?;
        Ok(Self { fd })
    }

    fn raw(&self) -> i32 {
        use iceoryx2_bb_posix::file_descriptor::FileDescriptorBased;
        // SAFETY: only used for timerfd syscalls while self (the owner) lives.
        unsafe { self.file_descriptor().native_handle() }
    }

    /// Fires once at `deadline_ns` (CLOCK_MONOTONIC), or at once if it has passed.
    pub fn arm_at(&self, deadline_ns: u64) -> Result<(), IpcError> {
        let spec = libc::itimerspec {
            it_interval: libc::timespec {
                tv_sec: 0,
                tv_nsec: 0,
            },
            it_value: libc::timespec {
                tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
                // A zero it_value would disarm the timer.
                tv_nsec: ((deadline_ns % 1_000_000_000).max(1)) as libc::c_long,
            },
        };
        // SAFETY: the itimerspec lives across the call; the old value is not asked for.
        let rc = unsafe {
            libc::timerfd_settime(
                self.raw(),
                libc::TFD_TIMER_ABSTIME,
                &spec,
                std::ptr::null_mut(),
            )
        };
        if rc != 0 {
            return Err(IpcError::os("arming the timerfd"));
        }
        Ok(())
    }

    /// True when the deadline has passed; consumes the expiry so the WaitSet stops firing.
    pub fn expired(&self) -> bool {
        let mut count: u64 = 0;
        // SAFETY: reads 8 bytes into a u64 we own; the fd is non-blocking.
        let n = unsafe { libc::read(self.raw(), (&mut count as *mut u64).cast(), 8) };
        n == 8 && count > 0
    }
}

pub type FleetFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    Svc,
    [ProcessEntry],
    FleetHeader,
>;

/// `station/fleet`: the station's word on which processes run (`liveness::*`, index = robot id,
/// then the tracker). It keeps its last sample for late joiners, such as a restarted robot.
pub fn open_fleet(node: &Node<Svc>, limits: &Limits) -> Result<FleetFactory, IpcError> {
    let sn = service_name(names::FLEET)?;
    ctx(
        node.service_builder(&sn)
            .publish_subscribe::<[ProcessEntry]>()
            .user_header::<FleetHeader>()
            .max_publishers(1)
            .max_subscribers(limits.robots + 4 + OBSERVERS)
            .subscriber_max_buffer_size(4)
            .history_size(1)
            .max_nodes(limits.nodes())
            .enable_safe_overflow(true)
            .open_or_create(),
        || format!("opening service {}", names::FLEET),
    )
}

/// A reader's view of `station/fleet`.
pub struct FleetView {
    subscriber: Subscriber<Svc, [ProcessEntry], FleetHeader>,
    current: Vec<u8>,
    pids: Vec<u32>,
    epoch: u64,
}

/// The listener that wakes a reader of `station/fleet` when it changes.
pub fn fleet_listener(node: &Node<Svc>, limits: &Limits) -> Result<Listener<Svc>, IpcError> {
    listener(node, limits, names::FLEET, limits.event_one_to_many())
}

impl FleetView {
    /// `robots` robots plus the tracker; everyone counts as running until the station says
    /// otherwise.
    pub fn open(node: &Node<Svc>, limits: &Limits, robots: usize) -> Result<Self, IpcError> {
        let svc = open_fleet(node, limits)?;
        Ok(Self {
            subscriber: ctx(svc.subscriber_builder().create(), || {
                "subscriber on station/fleet".into()
            })?,
            current: vec![liveness::RUNNING; robots + 1],
            pids: vec![0; robots + 1],
            epoch: 0,
        })
    }

    /// The pid the station launched for `index`, 0 when unknown.
    pub fn pid(&self, index: usize) -> u32 {
        self.pids.get(index).copied().unwrap_or(0)
    }

    pub fn epoch(&self) -> u64 {
        self.epoch
    }

    /// The newest state, if it changed since the last call.
    pub fn refresh_if_changed(&mut self) -> Result<Option<Vec<u8>>, IpcError> {
        let mut changed = false;
        while let Some(s) = ctx(self.subscriber.receive(), || {
            "receiving station/fleet".into()
        })? {
            let h = *s.user_header();
            if h.epoch > self.epoch && s.payload().len() == self.current.len() {
                self.epoch = h.epoch;
                for (k, e) in s.payload().iter().enumerate() {
                    self.current[k] = e.liveness.min(u8::MAX as u32) as u8;
                    self.pids[k] = e.pid;
                }
                changed = true;
            }
        }
        Ok(changed.then(|| self.current.clone()))
    }

    pub fn refresh(&mut self) -> Result<Vec<u8>, IpcError> {
        self.refresh_if_changed()?;
        Ok(self.current.clone())
    }

    pub fn is_running(&self, index: usize) -> bool {
        self.current.get(index) == Some(&liveness::RUNNING)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_recorder_lag_fits_every_buffer_it_reads() {
        // Each topic carries at most one message per tick; the lockstep plant keeps within
        // RECORDER_MAX_LAG ticks of the recorder, so its subscribers never overflow.
        for robots in [2, 9, 101] {
            let lim = Limits::new(robots);
            for spec in [lim.per_robot(), lim.broadcast(), lim.plant_state()] {
                assert!(RECORDER_MAX_LAG < spec.buffer as u64, "{spec:?}");
            }
        }
    }
}
