//! The processes of the transport baselines (`ringleader bench-peer`, started by `bench`): a
//! sender or a receiver of one transport and one fan-out, with the fleet's payloads, the fleet's
//! wait strategy and the fleet's pacing. Receivers record now − stamp, as the fleet's processes
//! do, into `DIR/latency/<peer>.json`.

use common::ipc::{self, names, Limits, WaitStrategy};
use common::latency::HopRecorder;
use common::messages::{
    monotonic_ns, sleep_until_ns, Command, LeaderState, PlantStateHeader, RobotState,
};
use common::process::RunError;
use common::wake::{self, source, Ringer, WakeCtx};
use iceoryx2::prelude::Node;
use serde::{Deserialize, Serialize};

pub use crate::report::{TimerReport, TimerTicks};
use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Transport {
    Iceoryx2,
    UnixSocket,
    Udp,
}

impl Transport {
    pub const ALL: [Transport; 3] = [Transport::Iceoryx2, Transport::UnixSocket, Transport::Udp];

    pub fn as_str(self) -> &'static str {
        match self {
            Transport::Iceoryx2 => "iceoryx2",
            Transport::UnixSocket => "unix_socket",
            Transport::Udp => "udp",
        }
    }
}

/// The two shapes of the fleet's traffic.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pattern {
    /// One sender, N receivers: the leader's broadcast (`LeaderState`, 72 B).
    OneToMany,
    /// N senders, one receiver: the commands to the plant (`Command`, 136 B).
    ManyToOne,
    /// One sender, one receiver, at the plant's rate: `plant/state`, N + 1 `RobotState`s behind
    /// a `PlantStateHeader` (5.7 KB at 100 followers), where copying starts to cost.
    PlantState,
    /// The floor: one sender, one receiver, the broadcast's payload at the camera's rate, with
    /// the fleet's wake mechanism and placement (the leader's CPU and a follower's). No hop of
    /// the fleet can be cheaper than this hand-off.
    Floor,
}

impl Pattern {
    pub const ALL: [Pattern; 3] = [Pattern::OneToMany, Pattern::ManyToOne, Pattern::PlantState];

    pub fn hop(self) -> &'static str {
        match self {
            Pattern::OneToMany => "one_to_many",
            Pattern::ManyToOne => "many_to_one",
            Pattern::PlantState => "plant_state",
            Pattern::Floor => "floor",
        }
    }

    /// The fleet process whose CPUs a peer of this pattern takes: the placement of the hop it
    /// stands in for.
    pub fn stands_for(self, role: Role, index: usize) -> String {
        let follower = format!("follower-{}", index + 1);
        match (self, role) {
            (Pattern::OneToMany | Pattern::Floor, Role::Sender) => "leader".into(),
            (Pattern::OneToMany | Pattern::Floor, Role::Receiver) => follower,
            (Pattern::ManyToOne, Role::Sender) => follower,
            (Pattern::ManyToOne, Role::Receiver) => "plant".into(),
            (Pattern::PlantState, Role::Sender) | (_, Role::Timer) => "plant".into(),
            (Pattern::PlantState, Role::Receiver) => "tracker".into(),
        }
    }

    /// Bytes on the wire with N followers.
    pub fn payload_bytes(self, n: usize) -> usize {
        match self {
            Pattern::OneToMany | Pattern::Floor => core::mem::size_of::<LeaderState>(),
            Pattern::ManyToOne => core::mem::size_of::<Command>(),
            Pattern::PlantState => {
                core::mem::size_of::<PlantStateHeader>()
                    + (n + 1) * core::mem::size_of::<RobotState>()
            }
        }
    }

    /// Where the publish stamp sits in the payload, as in the fleet's own message. The frame
    /// (or tick) number is the first word of all three.
    fn stamp_offset(self) -> usize {
        match self {
            Pattern::OneToMany | Pattern::Floor => core::mem::offset_of!(LeaderState, stamp_ns),
            Pattern::ManyToOne => core::mem::offset_of!(Command, stamp_ns),
            Pattern::PlantState => core::mem::offset_of!(PlantStateHeader, stamp_ns),
        }
    }

    pub fn senders(self, n: usize) -> usize {
        match self {
            Pattern::OneToMany | Pattern::PlantState | Pattern::Floor => 1,
            Pattern::ManyToOne => n,
        }
    }

    pub fn receivers(self, n: usize) -> usize {
        match self {
            Pattern::OneToMany => n,
            Pattern::ManyToOne | Pattern::PlantState | Pattern::Floor => 1,
        }
    }
}

/// What a reader of `plant/state` does with it at the least: reads every robot's position.
fn touch(states: &[RobotState]) -> f64 {
    states.iter().map(|r| r.q[0] + r.q[1]).sum()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Role {
    Sender,
    Receiver,
    /// The bare timer loop (`timer_loop`), beside no one.
    Timer,
}

/// Everything one peer needs, passed as JSON on its command line.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct PeerSpec {
    pub transport: Transport,
    pub pattern: Pattern,
    pub role: Role,
    pub index: usize,
    /// N: followers in the fleet this baseline stands beside.
    pub peers: usize,
    pub rate_hz: u32,
    pub count: u64,
    /// Senders: CLOCK_MONOTONIC time of the first message.
    pub start_ns: u64,
    pub dir: PathBuf,
    pub wait: String,
    pub spin_us: u32,
    /// Senders over sockets: the receivers' addresses.
    pub targets: Vec<String>,
    /// The CPUs this peer runs on (those of the fleet process it stands in for), if placed.
    #[serde(default)]
    pub cpus: Option<Vec<usize>>,
}

impl PeerSpec {
    pub fn wait_strategy(&self) -> Result<WaitStrategy, RunError> {
        let w: WaitStrategy = self.wait.parse().map_err(RunError::Usage)?;
        Ok(w.with_spin(self.spin_us).unwrap_or(w))
    }

    pub fn name(&self) -> String {
        let role = match self.role {
            Role::Sender => "sender",
            Role::Receiver => "receiver",
            Role::Timer => "timer",
        };
        format!("{role}-{}", self.index)
    }
}

/// The file a receiver writes once it can receive; it holds its address.
pub fn ready_file(dir: &Path, index: usize) -> PathBuf {
    dir.join("ready").join(format!("receiver-{index}"))
}

/// Where the timer loop writes its `TimerReport`.
pub fn timer_file(dir: &Path) -> PathBuf {
    dir.join("timer.json")
}

/// Where the timer loop writes its `TimerTicks`.
pub fn timer_ticks_file(dir: &Path) -> PathBuf {
    dir.join("timer-ticks.json")
}

/// The frame number that tells receivers a sender is done.
const END: u64 = u64::MAX;
/// A receiver gives up when nothing arrives for this long.
const SILENCE: Duration = Duration::from_secs(10);

/// What a receiver has seen: each sender's END, the age of every other message, and when the
/// last one came.
struct Tally {
    hop: &'static str,
    hops: HopRecorder,
    ends: usize,
    last: Instant,
}

impl Tally {
    fn new(hop: &'static str) -> Self {
        Self {
            hop,
            hops: HopRecorder::default(),
            ends: 0,
            last: Instant::now(),
        }
    }

    /// Counts one message; true when it carries data (not a sender's END).
    fn message(&mut self, frame: u64, stamp_ns: u64) -> bool {
        self.last = Instant::now();
        if frame == END {
            self.ends += 1;
            false
        } else {
            self.hops.record(self.hop, stamp_ns);
            true
        }
    }

    fn check_silence(&self) -> Result<(), RunError> {
        if self.last.elapsed() > SILENCE {
            return Err(RunError::PeerLost("no message for 10 s".into()));
        }
        Ok(())
    }
}

fn service_one_to_many() -> &'static str {
    "bench/one_to_many"
}

fn service_many_to_one(i: usize) -> String {
    format!("bench/many_to_one/{i}")
}

pub fn run(spec: &PeerSpec) -> Result<(), RunError> {
    let wait = spec.wait_strategy()?;
    ipc::set_wait_strategy(wait);
    if let Some(cpus) = &spec.cpus {
        let set = common::placement::cpu_set(cpus);
        // SAFETY: sets this process's own affinity from a set we own.
        unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) };
    }
    std::fs::create_dir_all(spec.dir.join("ready"))
        .map_err(RunError::io("creating the ready folder"))?;
    match (spec.transport, spec.role) {
        (_, Role::Timer) => timer(spec),
        (Transport::Iceoryx2, Role::Sender) => iceoryx2_sender(spec),
        (Transport::Iceoryx2, Role::Receiver) => iceoryx2_receiver(spec),
        (_, Role::Sender) => socket_sender(spec),
        (_, Role::Receiver) => socket_receiver(spec, wait),
    }
}

/// Calls `send(frame)` at `start + k / rate` for k in 0..count, then `send(END)`.
fn paced(
    spec: &PeerSpec,
    mut send: impl FnMut(u64) -> Result<(), RunError>,
) -> Result<(), RunError> {
    let period = 1_000_000_000 / spec.rate_hz.max(1) as u64;
    // A sender that started after the common start joins at the next slot instead of sending
    // its missed messages in a burst, which would overflow the receivers' queues.
    let late = monotonic_ns().saturating_sub(spec.start_ns);
    let start = spec.start_ns + late.div_ceil(period) * period;
    for k in 0..spec.count {
        sleep_until_ns(start + k * period);
        if ipc::termination_requested() {
            return Ok(());
        }
        send(k)?;
    }
    sleep_until_ns(start + spec.count * period);
    send(END)
}

fn write_ready(spec: &PeerSpec, address: &str) -> Result<(), RunError> {
    let path = ready_file(&spec.dir, spec.index);
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, address).map_err(RunError::io("writing the ready file"))?;
    std::fs::rename(&tmp, &path).map_err(RunError::io("writing the ready file"))
}

fn finish(spec: &PeerSpec, hops: &HopRecorder) -> Result<(), RunError> {
    hops.write(&spec.dir, &spec.name())
        .map_err(RunError::io("writing the latency histogram"))
}

/// A receiver's doorbell name: `receiver-<i>` of the pattern's domain.
fn receiver_bell(i: usize) -> String {
    format!("receiver-{i}")
}

fn wake_ctx(spec: &PeerSpec) -> Result<(Node<ipc::Svc>, WakeCtx), RunError> {
    let config = ipc::load_config(&spec.dir)?;
    let lim = Limits::new(spec.peers + 1);
    let node = ipc::create_node(&config, &spec.name())?;
    Ok((node, WakeCtx::new(&config, lim, spec.wait_strategy()?)))
}

/// Publishes, then rings each receiver, as the fleet's processes do.
fn iceoryx2_sender(spec: &PeerSpec) -> Result<(), RunError> {
    let (node, wake) = wake_ctx(spec)?;
    let receivers: Vec<Ringer> = (0..spec.pattern.receivers(spec.peers))
        .map(|i| Ringer::open(&wake, &node, &receiver_bell(i)))
        .collect::<Result<_, _>>()?;
    let ring_all = || -> Result<(), RunError> {
        for r in &receivers {
            r.ring(source::robot(spec.index))?;
        }
        Ok(())
    };
    match spec.pattern {
        Pattern::OneToMany | Pattern::Floor => send_broadcasts(spec, &node, &wake.limits, ring_all),
        Pattern::ManyToOne => send_commands(spec, &node, &wake.limits, ring_all),
        Pattern::PlantState => send_plant_states(spec, &node, &wake.limits, ring_all),
    }
}

/// The leader's broadcast: a `LeaderState` per frame.
fn send_broadcasts(
    spec: &PeerSpec,
    node: &Node<ipc::Svc>,
    lim: &Limits,
    ring_all: impl Fn() -> Result<(), RunError>,
) -> Result<(), RunError> {
    let out = ipc::publisher::<LeaderState>(node, lim, service_one_to_many(), lim.broadcast())?;
    paced(spec, |frame| {
        ipc::ctx(
            out.send_copy(LeaderState {
                frame,
                stamp_ns: monotonic_ns(),
                valid: 1,
                ..Default::default()
            }),
            || "sending the broadcast".to_string(),
        )?;
        ring_all()
    })
}

/// One robot's commands to the plant: a `Command` per frame on its own service.
fn send_commands(
    spec: &PeerSpec,
    node: &Node<ipc::Svc>,
    lim: &Limits,
    ring_all: impl Fn() -> Result<(), RunError>,
) -> Result<(), RunError> {
    let out =
        ipc::publisher::<Command>(node, lim, &service_many_to_one(spec.index), lim.per_robot())?;
    paced(spec, |frame| {
        ipc::ctx(
            out.send_copy(Command {
                frame,
                seq: frame,
                stamp_ns: monotonic_ns(),
                robot: spec.index as u32,
                valid: 1,
                ..Default::default()
            }),
            || "sending a command".to_string(),
        )?;
        ring_all()
    })
}

/// `plant/state` as the plant publishes it: loaned, written in place, stamped, sent, rung.
fn send_plant_states(
    spec: &PeerSpec,
    node: &Node<ipc::Svc>,
    lim: &Limits,
    ring_all: impl Fn() -> Result<(), RunError>,
) -> Result<(), RunError> {
    let robots = spec.peers + 1;
    let svc = ipc::open_plant_state(node, lim)?;
    let publisher = ipc::ctx(
        svc.publisher_builder()
            .initial_max_slice_len(robots)
            .create(),
        || "publisher on plant/state".to_string(),
    )?;
    paced(spec, |tick| {
        let mut sample = ipc::ctx(publisher.loan_slice_uninit(robots), || {
            "loan plant/state".to_string()
        })?;
        *sample.user_header_mut() = PlantStateHeader {
            tick,
            t: tick as f64 / spec.rate_hz.max(1) as f64,
            stamp_ns: monotonic_ns(),
            robots: robots as u32,
            finished: 0,
        };
        let sample = sample.write_from_fn(|i| RobotState {
            q: [i as f64, tick as f64],
            robot: i as u32,
            ..Default::default()
        });
        ipc::ctx(sample.send(), || "send plant/state".to_string())?;
        ring_all()
    })
}

/// Sleeps on its doorbell (or the WaitSet path), woken by every message, and drains.
fn iceoryx2_receiver(spec: &PeerSpec) -> Result<(), RunError> {
    let (node, wake) = wake_ctx(spec)?;
    let lim = wake.limits;
    let mut tally = Tally::new(spec.pattern.hop());
    let senders = spec.pattern.senders(spec.peers);
    wake::with_waker(&wake, &node, &receiver_bell(spec.index), |waker| {
        let mut rang = common::doorbell::Rang::default();
        let mut wait = |tally: &Tally| -> Result<bool, RunError> {
            waker.wait(1, Some(monotonic_ns() + 1_000_000_000), &mut rang)?;
            rang.clear_all();
            tally.check_silence()?;
            Ok(!ipc::termination_requested())
        };
        match spec.pattern {
            Pattern::OneToMany | Pattern::Floor => {
                let sub = ipc::subscriber::<LeaderState>(
                    &node,
                    &lim,
                    service_one_to_many(),
                    lim.broadcast(),
                )?;
                write_ready(spec, names::LEADER_STATE)?;
                while tally.ends < 1 && wait(&tally)? {
                    ipc::drain(&sub, "broadcast", |m| {
                        tally.message(m.frame, m.stamp_ns);
                    })?;
                }
            }
            Pattern::ManyToOne => {
                let subs = (0..spec.peers)
                    .map(|i| {
                        ipc::subscriber::<Command>(
                            &node,
                            &lim,
                            &service_many_to_one(i),
                            lim.per_robot(),
                        )
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                write_ready(spec, "commands")?;
                while tally.ends < senders && wait(&tally)? {
                    for sub in &subs {
                        ipc::drain(sub, "command", |m| {
                            tally.message(m.frame, m.stamp_ns);
                        })?;
                    }
                }
            }
            Pattern::PlantState => {
                let svc = ipc::open_plant_state(&node, &lim)?;
                let subscriber = ipc::ctx(svc.subscriber_builder().create(), || {
                    "subscriber on plant/state".to_string()
                })?;
                write_ready(spec, names::PLANT_STATE)?;
                let mut sink = 0.0;
                while tally.ends < 1 && wait(&tally)? {
                    while let Some(s) =
                        ipc::ctx(subscriber.receive(), || "receiving plant/state".to_string())?
                    {
                        let h = *s.user_header();
                        if tally.message(h.tick, h.stamp_ns) {
                            sink += touch(s.payload());
                        }
                    }
                }
                std::hint::black_box(sink);
            }
        }
        Ok::<_, RunError>(())
    })??;
    finish(spec, &tally.hops)
}

/// The machine's own timer floor: a loop on absolute CLOCK_MONOTONIC deadlines at the plant's
/// rate, sleeping as the realtime plant does (its doorbell with a deadline, or the WaitSet with
/// a timerfd), on its CPU and SCHED_FIFO as it is, with nothing to do. It runs `count` ticks, or
/// until SIGTERM (beside the fleet, where the bench stops it when the fleet has ended).
pub fn timer_loop(spec: &PeerSpec) -> Result<TimerTicks, RunError> {
    let (node, wake) = wake_ctx(spec)?;
    let period = 1_000_000_000 / spec.rate_hz.max(1) as u64;
    // One above the plant: beside the fleet, on the plant's CPU, the plant's own ticks must
    // not delay the loop that measures what the machine allows.
    let sched_fifo = common::process::realtime_priority_at(common::process::FIFO_PRIORITY + 1);
    let first_deadline_ns = monotonic_ns() + period;
    // A tick is 8 bytes: an hour at 1 kHz is 29 MB, reserved as the loop goes.
    let mut lateness_ns = Vec::with_capacity(spec.count.min(1 << 16) as usize);
    wake::with_waker(&wake, &node, "timer", |waker| {
        let mut rang = common::doorbell::Rang::default();
        for k in 0..spec.count {
            let deadline = first_deadline_ns + k * period;
            while monotonic_ns() < deadline {
                waker.wait(1, Some(deadline), &mut rang)?;
                if ipc::termination_requested() {
                    return Ok(());
                }
            }
            lateness_ns.push(monotonic_ns() - deadline);
        }
        Ok::<_, RunError>(())
    })??;
    Ok(TimerTicks {
        first_deadline_ns,
        period_ns: period,
        lateness_ns,
        sched_fifo,
    })
}

/// Runs the timer loop and writes what it measured: `timer.json` (every tick) and
/// `timer-ticks.json` (each tick's lateness, for a window).
fn timer(spec: &PeerSpec) -> Result<(), RunError> {
    let ticks = timer_loop(spec)?;
    let all = ticks.within(ticks.first_deadline_ns, ticks.lateness_ns.len() as u64)?;
    crate::report::write(&ticks, &timer_ticks_file(&spec.dir))?;
    crate::report::write(&all, &timer_file(&spec.dir))
}

enum Socket {
    Unix(std::os::unix::net::UnixDatagram),
    Udp(std::net::UdpSocket),
}

impl Socket {
    fn raw_fd(&self) -> i32 {
        match self {
            Socket::Unix(s) => s.as_raw_fd(),
            Socket::Udp(s) => s.as_raw_fd(),
        }
    }
}

fn abstract_address(name: &str) -> Result<std::os::unix::net::SocketAddr, RunError> {
    use std::os::linux::net::SocketAddrExt;
    std::os::unix::net::SocketAddr::from_abstract_name(name.as_bytes())
        .map_err(RunError::io(format!("unix socket address {name}")))
}

fn socket_sender(spec: &PeerSpec) -> Result<(), RunError> {
    let mut payload = vec![0u8; spec.pattern.payload_bytes(spec.peers)];
    let at = spec.pattern.stamp_offset();
    match spec.transport {
        Transport::UnixSocket => {
            let sock = std::os::unix::net::UnixDatagram::unbound()
                .map_err(RunError::io("creating a unix datagram socket"))?;
            let targets = spec
                .targets
                .iter()
                .map(|t| abstract_address(t))
                .collect::<Result<Vec<_>, _>>()?;
            paced(spec, |frame| {
                payload[0..8].copy_from_slice(&frame.to_ne_bytes());
                payload[at..at + 8].copy_from_slice(&monotonic_ns().to_ne_bytes());
                for t in &targets {
                    sock.send_to_addr(&payload, t)
                        .map_err(RunError::io("sending on the unix socket"))?;
                }
                Ok(())
            })
        }
        _ => {
            let sock = std::net::UdpSocket::bind("127.0.0.1:0")
                .map_err(RunError::io("binding a UDP socket"))?;
            let targets = spec
                .targets
                .iter()
                .map(|t| {
                    t.parse::<std::net::SocketAddr>()
                        .map_err(|e| RunError::Usage(format!("UDP address {t}: {e}")))
                })
                .collect::<Result<Vec<_>, _>>()?;
            paced(spec, |frame| {
                payload[0..8].copy_from_slice(&frame.to_ne_bytes());
                payload[at..at + 8].copy_from_slice(&monotonic_ns().to_ne_bytes());
                for t in &targets {
                    sock.send_to(&payload, t)
                        .map_err(RunError::io("sending on the UDP socket"))?;
                }
                Ok(())
            })
        }
    }
}

/// One datagram into `buf`, waiting the way `wait` says; None when `timeout` passes first.
fn receive(
    sock: &Socket,
    buf: &mut [u8],
    wait: WaitStrategy,
    timeout: Duration,
) -> Result<Option<usize>, RunError> {
    let fd = sock.raw_fd();
    let try_now = |buf: &mut [u8], flags: i32| -> Result<Option<usize>, RunError> {
        // SAFETY: recv writes at most buf.len() bytes into buf, which we own.
        let n = unsafe { libc::recv(fd, buf.as_mut_ptr().cast(), buf.len(), flags) };
        if n >= 0 {
            return Ok(Some(n as usize));
        }
        let e = std::io::Error::last_os_error();
        match e.kind() {
            std::io::ErrorKind::WouldBlock
            | std::io::ErrorKind::TimedOut
            | std::io::ErrorKind::Interrupted => Ok(None),
            _ => Err(RunError::Io {
                what: "receiving on the socket".into(),
                source: e,
            }),
        }
    };
    let spin = wait.spin_within(timeout);
    if !spin.is_zero() {
        let until = Instant::now() + spin;
        loop {
            if let Some(n) = try_now(buf, libc::MSG_DONTWAIT)? {
                return Ok(Some(n));
            }
            if Instant::now() >= until || ipc::termination_requested() {
                break;
            }
            std::hint::spin_loop();
        }
        if spin >= timeout {
            return Ok(None);
        }
    }
    // Blocks up to the socket's SO_RCVTIMEO (1 s).
    try_now(buf, 0)
}

fn socket_receiver(spec: &PeerSpec, wait: WaitStrategy) -> Result<(), RunError> {
    let (sock, address) = match spec.transport {
        Transport::UnixSocket => {
            let name = format!(
                "ringleader-bench-{}-{}-{}",
                std::process::id(),
                spec.pattern.hop(),
                spec.index
            );
            let s = std::os::unix::net::UnixDatagram::bind_addr(&abstract_address(&name)?)
                .map_err(RunError::io(format!("binding unix socket {name}")))?;
            s.set_read_timeout(Some(Duration::from_secs(1)))
                .map_err(RunError::io("setting SO_RCVTIMEO"))?;
            (Socket::Unix(s), name)
        }
        _ => {
            let s = std::net::UdpSocket::bind("127.0.0.1:0")
                .map_err(RunError::io("binding a UDP socket"))?;
            s.set_read_timeout(Some(Duration::from_secs(1)))
                .map_err(RunError::io("setting SO_RCVTIMEO"))?;
            let a = s
                .local_addr()
                .map_err(RunError::io("reading the UDP address"))?;
            (Socket::Udp(s), a.to_string())
        }
    };
    write_ready(spec, &address)?;
    let senders = spec.pattern.senders(spec.peers);
    let at = spec.pattern.stamp_offset();
    let size = spec.pattern.payload_bytes(spec.peers);
    let mut buf = vec![0u8; size + 64];
    let mut sink = 0.0;
    let mut tally = Tally::new(spec.pattern.hop());
    while tally.ends < senders && !ipc::termination_requested() {
        match receive(&sock, &mut buf, wait, Duration::from_secs(1))? {
            Some(n) if n == size => {
                let word = |o: usize| {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&buf[o..o + 8]);
                    u64::from_ne_bytes(b)
                };
                // Every message counts; plant/state-sized ones are also read, robot by robot.
                if tally.message(word(0), word(at)) && spec.pattern == Pattern::PlantState {
                    // Read every robot's position, as the iceoryx2 reader does in place.
                    let header = core::mem::size_of::<PlantStateHeader>();
                    for r in buf[header..n].chunks_exact(core::mem::size_of::<RobotState>()) {
                        let f = |o: usize| {
                            let mut b = [0u8; 8];
                            b.copy_from_slice(&r[o..o + 8]);
                            f64::from_ne_bytes(b)
                        };
                        sink += f(0) + f(8);
                    }
                }
            }
            Some(n) => {
                return Err(RunError::Protocol(format!(
                    "a datagram of {n} bytes, expected {size}"
                )))
            }
            None => tally.check_silence()?,
        }
    }
    std::hint::black_box(sink);
    finish(spec, &tally.hops)
}
