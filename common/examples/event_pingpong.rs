//! Two-process ping-pong on 40-byte messages: how long a round trip takes with each way the
//! fleet can wait for a message, beside the floors (docs/wait-strategy.md).
//!
//! ```sh
//! cargo run --release -p common --example event_pingpong -- --mode event --rounds 20000
//! ```
//!
//! The process started by hand is "ping": it re-executes itself with `--partner` to start
//! "pong", sends a stamped message, waits for the echo and records the round trip in an HDR
//! histogram. Modes:
//!
//! - `event`, `hybrid`, `poll`: the fleet's path. `common::ipc::Outbox::send` (publish, then
//!   notify) and `Inbox` on a WaitSet through `ipc::wait_once`, with `WaitStrategy::Event`,
//!   `Hybrid { spin_us }` or `Poll` set by `ipc::set_wait_strategy`.
//! - `spin-sub`: a hybrid that spins on `Subscriber::has_samples` (shared memory only, no
//!   syscall) for `spin_us` before it sleeps on the WaitSet, where `hybrid` spins on the WaitSet
//!   itself (an `epoll_wait` per turn). A prototype for `common::ipc`.
//! - `listener`: the same services, but each side blocks in `Listener::timed_wait` on its one
//!   listener, without a WaitSet (what the WaitSet adds).
//! - `busy`: publish without notifying; the subscriber is polled in a tight loop (no syscall at
//!   all): the floor of iceoryx2.
//! - `unix`: a blocking `recv` on a unix datagram socket pair: the floor of a kernel wake-up.
//! - `doorbell`: publish without notifying, then ring the partner's doorbell (a futex in shared
//!   memory, `common::doorbell`); each side sleeps on its own doorbell: the fleet's default.
//!
//! Each run has its own iceoryx2 prefix and root under /tmp, and removes both when it ends: no
//! file with its prefix stays in /dev/shm.

use clap::{Parser, ValueEnum};
use common::doorbell::{Bell, BellConfig, Doorbell, Rang};
use common::ipc::{self, Inbox, Limits, Outbox, WaitStrategy};
use common::messages::monotonic_ns;
use hdrhistogram::Histogram;
use iceoryx2::prelude::ZeroCopySend;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode};
use std::time::{Duration, Instant};

/// The message: 40 bytes, as small as the fleet's smallest.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("PingPong")]
struct Msg {
    seq: u64,
    stamp_ns: u64,
    pad: [u64; 3],
}

const _: () = assert!(core::mem::size_of::<Msg>() == 40);

/// Tells the partner to exit.
const END: u64 = u64::MAX;
/// Either side gives up when nothing arrives for this long (generous, for valgrind).
const SILENCE: Duration = Duration::from_secs(30);
const PING: &str = "pingpong/ping";
const PONG: &str = "pingpong/pong";

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Mode {
    /// iceoryx2 publish + notify; WaitSet, WaitStrategy::Event
    Event,
    /// iceoryx2 publish + notify; WaitSet, WaitStrategy::Hybrid { spin_us }
    Hybrid,
    /// iceoryx2 publish + notify; WaitSet polled without sleeping, WaitStrategy::Poll
    Poll,
    /// iceoryx2 publish + notify; spin on Subscriber::has_samples (no syscall) for spin_us,
    /// then the WaitSet as `event` (a prototype, not in common::ipc)
    SpinSub,
    /// iceoryx2 publish + notify; Listener::timed_wait, no WaitSet
    Listener,
    /// iceoryx2 publish only; the subscriber busy-polled (no events, no syscalls)
    Busy,
    /// blocking unix datagram socket pair
    Unix,
    /// iceoryx2 publish + a ring of the partner's doorbell (common::doorbell, a futex in
    /// shared memory); sleep on its own doorbell after `spin_us` of polling it — the fleet's
    /// default path
    Doorbell,
}

#[derive(Debug, Parser)]
#[command(about = "Two-process round trip of 40-byte messages per wait strategy")]
struct Args {
    #[arg(long, value_enum, default_value = "event")]
    mode: Mode,
    /// Measured round trips.
    #[arg(long, default_value_t = 20_000)]
    rounds: u64,
    /// Round trips before the measured ones.
    #[arg(long, default_value_t = 1_000)]
    warmup: u64,
    /// Spin time of `--mode hybrid`, in µs.
    #[arg(long, default_value_t = WaitStrategy::DEFAULT_SPIN_US)]
    spin_us: u32,
    /// Pause between two round trips, in µs (0: back to back).
    #[arg(long, default_value_t = 0)]
    gap_us: u64,
    /// Pin ping to this CPU (sched_setaffinity).
    #[arg(long)]
    pin_ping: Option<usize>,
    /// Pin pong to this CPU.
    #[arg(long)]
    pin_pong: Option<usize>,
    /// Start the partner under this command, e.g. "strace -c -f -o /tmp/pong.strace".
    #[arg(long)]
    partner_wrap: Option<String>,
    /// One line of key=value results instead of the table.
    #[arg(long)]
    terse: bool,
    /// Internal: run as the partner ("pong").
    #[arg(long, hide = true)]
    partner: bool,
    #[arg(long, hide = true)]
    prefix: Option<String>,
    #[arg(long, hide = true)]
    root: Option<PathBuf>,
    /// Internal: the partner's end of the socket pair.
    #[arg(long, hide = true)]
    fd: Option<i32>,
}

type Res<T> = Result<T, String>;

fn main() -> ExitCode {
    let args = Args::parse();
    let result = if args.partner {
        pong(&args)
    } else {
        ping(&args)
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!(
                "event_pingpong ({}): {e}",
                if args.partner { "pong" } else { "ping" }
            );
            ExitCode::FAILURE
        }
    }
}

fn strategy(args: &Args) -> WaitStrategy {
    match args.mode {
        Mode::Hybrid => WaitStrategy::Hybrid {
            spin_us: args.spin_us,
        },
        Mode::Poll => WaitStrategy::Poll,
        _ => WaitStrategy::Event,
    }
}

fn pin(cpu: Option<usize>) -> Res<()> {
    let Some(cpu) = cpu else { return Ok(()) };
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(format!("CPU {cpu} is out of range"));
    }
    // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it (cpu checked).
    let rc = unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc != 0 {
        return Err(format!(
            "pinning to CPU {cpu}: {}",
            std::io::Error::last_os_error()
        ));
    }
    Ok(())
}

/// A private iceoryx2 domain: prefix and root unique to this run.
struct Domain {
    prefix: String,
    root: PathBuf,
}

impl Domain {
    fn fresh() -> Self {
        let nanos = monotonic_ns();
        let id = format!("{:x}{:x}", std::process::id(), nanos & 0xffff_ffff);
        Domain {
            prefix: format!("pp{id}_"),
            root: PathBuf::from(format!("/tmp/event-pingpong-{id}/")),
        }
    }

    /// Removes what iceoryx2 leaves by design (the global_mgmt segment) and the root; returns
    /// what it found besides, which would be a leak.
    fn clean(&self) -> Vec<PathBuf> {
        let mut left = vec![];
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    if !e.file_name().to_string_lossy().ends_with("global_mgmt") {
                        left.push(e.path());
                    }
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        fn walk(p: &Path, out: &mut Vec<PathBuf>) {
            if let Ok(rd) = std::fs::read_dir(p) {
                for e in rd.flatten() {
                    if e.path().is_dir() {
                        walk(&e.path(), out);
                    } else {
                        out.push(e.path());
                    }
                }
            }
        }
        walk(&self.root, &mut left);
        let _ = std::fs::remove_dir_all(&self.root);
        left
    }
}

struct Usage {
    cpu_us: f64,
    voluntary_cs: i64,
    involuntary_cs: i64,
}

fn usage(who: i32) -> Usage {
    // SAFETY: getrusage writes into the struct we own.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(who, &mut ru) };
    let tv = |t: libc::timeval| t.tv_sec as f64 * 1e6 + t.tv_usec as f64;
    Usage {
        cpu_us: tv(ru.ru_utime) + tv(ru.ru_stime),
        voluntary_cs: ru.ru_nvcsw,
        involuntary_cs: ru.ru_nivcsw,
    }
}

/// CPU ns and context switches since `before`, for the END answer.
fn spent_since(before: &Usage) -> [u64; 3] {
    let now = usage(libc::RUSAGE_SELF);
    [
        ((now.cpu_us - before.cpu_us) * 1000.0).max(0.0) as u64,
        (now.voluntary_cs - before.voluntary_cs).max(0) as u64,
        (now.involuntary_cs - before.involuntary_cs).max(0) as u64,
    ]
}

fn histogram() -> Res<Histogram<u64>> {
    common::latency::new_histogram().map_err(|e| format!("histogram: {e}"))
}

fn ping(args: &Args) -> Res<()> {
    if args.rounds == 0 {
        return Err("--rounds must be at least 1".into());
    }
    let domain = Domain::fresh();
    let result = ping_in(args, &domain);
    let left = domain.clean();
    let hist = result?;
    if !left.is_empty() {
        return Err(format!("left behind: {left:?}"));
    }
    let _ = hist;
    Ok(())
}

/// The partner process; killed and reaped if ping gives up before `reap`.
struct Partner(Option<Child>);

impl Drop for Partner {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn spawn_partner(args: &Args, domain: &Domain, fd: Option<i32>) -> Res<Partner> {
    let exe = std::env::current_exe().map_err(|e| format!("finding this program: {e}"))?;
    let mut cmd = match &args.partner_wrap {
        Some(w) => {
            let mut parts = w.split_whitespace();
            let Some(first) = parts.next() else {
                return Err("--partner-wrap is empty".into());
            };
            let mut c = Command::new(first);
            c.args(parts).arg(&exe);
            c
        }
        None => Command::new(&exe),
    };
    cmd.arg("--partner")
        .arg("--mode")
        .arg(mode_name(args.mode))
        .arg("--spin-us")
        .arg(args.spin_us.to_string())
        .arg("--prefix")
        .arg(&domain.prefix)
        .arg("--root")
        .arg(&domain.root);
    if let Some(cpu) = args.pin_pong {
        cmd.arg("--pin-pong").arg(cpu.to_string());
    }
    if let Some(fd) = fd {
        cmd.arg("--fd").arg(fd.to_string());
    }
    cmd.spawn()
        .map(|c| Partner(Some(c)))
        .map_err(|e| format!("starting the partner {}: {e}", exe.display()))
}

fn mode_name(m: Mode) -> String {
    m.to_possible_value()
        .map(|v| v.get_name().to_string())
        .unwrap_or_default()
}

/// Waits for the partner and fails when it did.
fn reap(mut partner: Partner) -> Res<()> {
    let Some(mut child) = partner.0.take() else {
        return Ok(());
    };
    let st = child
        .wait()
        .map_err(|e| format!("waiting for the partner: {e}"))?;
    if st.success() {
        Ok(())
    } else {
        Err(format!("the partner ended with {st}"))
    }
}

/// What ping measured besides the round trips themselves.
struct Spent {
    wall: Duration,
    /// Ping's own usage before the first round trip and after the last.
    before: Usage,
    after: Usage,
    /// What the partner spent over the same round trips: CPU ns, voluntary and involuntary
    /// context switches, sent back with its answer to END.
    theirs: [u64; 3],
}

fn ping_in(args: &Args, domain: &Domain) -> Res<Histogram<u64>> {
    pin(args.pin_ping)?;
    ipc::set_wait_strategy(strategy(args));
    let mut hist = histogram()?;
    let spent = match args.mode {
        Mode::Unix => ping_unix(args, domain, &mut hist)?,
        mode => ping_iceoryx2(args, domain, mode, &mut hist)?,
    };
    print_results(args, &hist, &spent);
    Ok(hist)
}

/// The round trips over a unix datagram socket pair, whose other end the partner inherits.
fn ping_unix(args: &Args, domain: &Domain, hist: &mut Histogram<u64>) -> Res<Spent> {
    let (mine, partner_end) =
        UnixDatagram::pair().map_err(|e| format!("creating a socket pair: {e}"))?;
    let fd = partner_end.as_raw_fd();
    // The partner inherits its end across exec.
    // SAFETY: fcntl on a descriptor we own.
    unsafe { libc::fcntl(fd, libc::F_SETFD, 0) };
    let child = spawn_partner(args, domain, Some(fd))?;
    drop(partner_end);
    mine.set_read_timeout(Some(SILENCE))
        .map_err(|e| format!("SO_RCVTIMEO: {e}"))?;
    let mut out = Msg::default();
    let mut buf = [0u8; 64];
    let mut round_trip = |m: &Msg| -> Res<Msg> {
        mine.send(as_bytes(m)).map_err(|e| format!("send: {e}"))?;
        let n = mine.recv(&mut buf).map_err(|e| format!("recv: {e}"))?;
        from_bytes(&buf[..n])
    };
    // From the first round trip on, after the partner's set-up.
    let before = usage(libc::RUSAGE_SELF);
    let started = Instant::now();
    for k in 0..args.warmup + args.rounds {
        gap(args.gap_us);
        out.seq = k;
        out.stamp_ns = monotonic_ns();
        let back = round_trip(&out)?;
        if back.seq != k {
            return Err(format!("echo {} for {k}", back.seq));
        }
        if k >= args.warmup {
            record(hist, out.stamp_ns)?;
        }
    }
    let wall = started.elapsed();
    let after = usage(libc::RUSAGE_SELF);
    out.seq = END;
    let theirs = round_trip(&out)?.pad;
    reap(child)?;
    Ok(Spent {
        wall,
        before,
        after,
        theirs,
    })
}

/// The round trips over iceoryx2, woken as `mode` says.
fn ping_iceoryx2(
    args: &Args,
    domain: &Domain,
    mode: Mode,
    hist: &mut Histogram<u64>,
) -> Res<Spent> {
    let config = ipc::run_config(&domain.prefix, &domain.root).map_err(|e| e.to_string())?;
    let node = ipc::create_node(&config, "ping").map_err(|e| e.to_string())?;
    let lim = Limits::new(1);
    let out = Outbox::<Msg>::open(&node, &lim, PING, lim.per_robot(), lim.event_one_to_one())
        .map_err(|e| e.to_string())?;
    let inbox = Inbox::<Msg>::open(&node, &lim, PONG, lim.per_robot(), lim.event_one_to_one())
        .map_err(|e| e.to_string())?;
    let waitset = ipc::new_waitset().map_err(|e| e.to_string())?;
    let _guard = ipc::attach(&waitset, &inbox.listener, PONG).map_err(|e| e.to_string())?;
    let doorbells = (mode == Mode::Doorbell)
        .then(|| bells(&domain.prefix, "doorbell-ping", "doorbell-pong"))
        .transpose()?;
    let wake = match &doorbells {
        Some((mine, theirs)) => Wake::Bell { mine, theirs },
        None => Wake::Set(&waitset),
    };
    let child = spawn_partner(args, domain, None)?;
    let round_trip = |m: Msg| -> Res<Msg> {
        send(mode, &wake, &out, m)?;
        receive(mode, args.spin_us as u64, &wake, &inbox)
    };
    // The partner says hello once its ports exist.
    let hello = receive(mode, args.spin_us as u64, &wake, &inbox)?;
    if hello.seq != END - 1 {
        return Err(format!("unexpected hello {}", hello.seq));
    }
    let mut m = Msg::default();
    // From the first round trip on, after the partner's set-up.
    let before = usage(libc::RUSAGE_SELF);
    let started = Instant::now();
    for k in 0..args.warmup + args.rounds {
        gap(args.gap_us);
        m.seq = k;
        m.stamp_ns = monotonic_ns();
        let back = round_trip(m)?;
        if back.seq != k {
            return Err(format!("echo {} for {k}", back.seq));
        }
        if k >= args.warmup {
            record(hist, m.stamp_ns)?;
        }
    }
    let wall = started.elapsed();
    let after = usage(libc::RUSAGE_SELF);
    m.seq = END;
    let theirs = round_trip(m)?.pad;
    reap(child)?;
    Ok(Spent {
        wall,
        before,
        after,
        theirs,
    })
}

/// The round trips' percentiles and what they cost both sides, as a table or one line.
fn print_results(args: &Args, hist: &Histogram<u64>, spent: &Spent) {
    let Spent {
        wall,
        before,
        after: mine,
        theirs,
    } = spent;
    let total = (args.warmup + args.rounds) as f64;
    let us = |q: f64| hist.value_at_quantile(q) as f64 / 1000.0;
    let ping_cpu = (mine.cpu_us - before.cpu_us) / total;
    let pong_cpu = theirs[0] as f64 / 1000.0 / total;
    let wall_per = wall.as_secs_f64() * 1e6 / total;
    let mode = match args.mode {
        Mode::Hybrid | Mode::SpinSub | Mode::Doorbell => {
            format!("{}{}", mode_name(args.mode), args.spin_us)
        }
        m => mode_name(m),
    };
    if args.terse {
        println!(
            "mode={mode} rounds={} p50={:.1} p90={:.1} p99={:.1} p999={:.1} max={:.1} mean={:.1} wall_per_rt={:.1} cpu_ping_per_rt={:.1} cpu_pong_per_rt={:.1} vcs_ping={} ivcs_ping={} vcs_pong={} ivcs_pong={}",
            args.rounds,
            us(0.5),
            us(0.9),
            us(0.99),
            us(0.999),
            hist.max() as f64 / 1000.0,
            hist.mean() / 1000.0,
            wall_per,
            ping_cpu,
            pong_cpu,
            mine.voluntary_cs - before.voluntary_cs,
            mine.involuntary_cs - before.involuntary_cs,
            theirs[1],
            theirs[2],
        );
        return;
    }
    println!(
        "{mode}: {} round trips of {} B (after {} warm-up)",
        args.rounds,
        core::mem::size_of::<Msg>(),
        args.warmup
    );
    println!(
        "  round trip µs: p50 {:.1}  p90 {:.1}  p99 {:.1}  p99.9 {:.1}  max {:.1}  mean {:.1}",
        us(0.5),
        us(0.9),
        us(0.99),
        us(0.999),
        hist.max() as f64 / 1000.0,
        hist.mean() / 1000.0
    );
    println!(
        "  per round trip: wall {wall_per:.1} µs, CPU ping {ping_cpu:.1} µs, pong {pong_cpu:.1} µs"
    );
    println!(
        "  context switches: ping {} voluntary / {} involuntary, pong {} / {}",
        mine.voluntary_cs - before.voluntary_cs,
        mine.involuntary_cs - before.involuntary_cs,
        theirs[1],
        theirs[2]
    );
}

fn pong(args: &Args) -> Res<()> {
    pin(args.pin_pong)?;
    ipc::set_wait_strategy(strategy(args));
    match args.mode {
        Mode::Unix => {
            let Some(fd) = args.fd else {
                return Err("--fd is missing".into());
            };
            // SAFETY: the parent handed us this descriptor across exec; nothing else owns it.
            let sock = UnixDatagram::from(unsafe { OwnedFd::from_raw_fd(fd) });
            sock.set_read_timeout(Some(SILENCE))
                .map_err(|e| format!("SO_RCVTIMEO: {e}"))?;
            let mut buf = [0u8; 64];
            let before = usage(libc::RUSAGE_SELF);
            loop {
                let n = sock.recv(&mut buf).map_err(|e| format!("recv: {e}"))?;
                let mut m = from_bytes(&buf[..n])?;
                if m.seq == END {
                    m.pad = spent_since(&before);
                    sock.send(as_bytes(&m)).map_err(|e| format!("send: {e}"))?;
                    return Ok(());
                }
                sock.send(&buf[..n]).map_err(|e| format!("send: {e}"))?;
            }
        }
        mode => {
            let (Some(prefix), Some(root)) = (&args.prefix, &args.root) else {
                return Err("--prefix and --root are missing".into());
            };
            let config = ipc::run_config(prefix, root).map_err(|e| e.to_string())?;
            let node = ipc::create_node(&config, "pong").map_err(|e| e.to_string())?;
            let lim = Limits::new(1);
            let inbox =
                Inbox::<Msg>::open(&node, &lim, PING, lim.per_robot(), lim.event_one_to_one())
                    .map_err(|e| e.to_string())?;
            let out =
                Outbox::<Msg>::open(&node, &lim, PONG, lim.per_robot(), lim.event_one_to_one())
                    .map_err(|e| e.to_string())?;
            let waitset = ipc::new_waitset().map_err(|e| e.to_string())?;
            let _guard = ipc::attach(&waitset, &inbox.listener, PING).map_err(|e| e.to_string())?;
            let doorbells = (mode == Mode::Doorbell)
                .then(|| bells(prefix, "doorbell-pong", "doorbell-ping"))
                .transpose()?;
            let wake = match &doorbells {
                Some((mine, theirs)) => Wake::Bell { mine, theirs },
                None => Wake::Set(&waitset),
            };
            send(
                mode,
                &wake,
                &out,
                Msg {
                    seq: END - 1,
                    ..Default::default()
                },
            )?;
            let before = usage(libc::RUSAGE_SELF);
            loop {
                let mut m = receive(mode, args.spin_us as u64, &wake, &inbox)?;
                if m.seq == END {
                    m.pad = spent_since(&before);
                    send(mode, &wake, &out, m)?;
                    return Ok(());
                }
                send(mode, &wake, &out, m)?;
            }
        }
    }
}

/// How a side is woken: its WaitSet (the iceoryx2 event modes) or its doorbell.
enum Wake<'a> {
    Set(&'a iceoryx2::prelude::WaitSet<ipc::Svc>),
    Bell {
        mine: &'a Doorbell,
        theirs: &'a Bell,
    },
}

/// Both doorbells of a side: its own and its partner's.
fn bells(domain_prefix: &str, me: &str, partner: &str) -> Res<(Doorbell, Bell)> {
    use iceoryx2::prelude::SemanticString;
    let prefix =
        iceoryx2::prelude::FileName::new(domain_prefix.as_bytes()).map_err(|e| format!("{e:?}"))?;
    let cfg = BellConfig::new(&prefix);
    let mine = Doorbell::create(&cfg, me).map_err(|e| e.to_string())?;
    let theirs = Bell::open(&cfg, partner).map_err(|e| e.to_string())?;
    Ok((mine, theirs))
}

fn send(mode: Mode, wake: &Wake, out: &Outbox<Msg>, m: Msg) -> Res<()> {
    match (mode, wake) {
        (Mode::Busy, _) => out.publish_quiet(m),
        (Mode::Doorbell, Wake::Bell { theirs, .. }) => {
            let r = out.publish_quiet(m);
            theirs.ring(0);
            r
        }
        _ => out.send(m),
    }
    .map_err(|e| e.to_string())
}

/// The next message on `inbox`, waiting as `mode` says: as the fleet's processes do, wait,
/// consume the wake-up, then read the subscriber.
fn receive(mode: Mode, spin_us: u64, wake: &Wake, inbox: &Inbox<Msg>) -> Res<Msg> {
    let since = Instant::now();
    loop {
        match wake {
            Wake::Bell { mine, .. } => {
                if let Some(s) = inbox.subscriber.receive().map_err(|e| format!("{e:?}"))? {
                    return Ok(*s.payload());
                }
                let mut rang = Rang::default();
                mine.wait(
                    1,
                    Some(monotonic_ns() + 1_000_000_000),
                    Duration::from_micros(spin_us),
                    &mut rang,
                )
                .map_err(|e| e.to_string())?;
            }
            Wake::Set(waitset) => {
                wait_on_set(mode, spin_us, waitset, inbox)?;
                if let Some(s) = inbox.subscriber.receive().map_err(|e| format!("{e:?}"))? {
                    return Ok(*s.payload());
                }
                if mode == Mode::Busy {
                    std::hint::spin_loop();
                }
            }
        }
        if since.elapsed() > SILENCE {
            return Err(format!("nothing on {} for {SILENCE:?}", inbox.name));
        }
    }
}

/// One wait of the iceoryx2 event modes; returns with the wake-up consumed, so that the next
/// wait does not return at once.
fn wait_on_set(
    mode: Mode,
    spin_us: u64,
    waitset: &iceoryx2::prelude::WaitSet<ipc::Svc>,
    inbox: &Inbox<Msg>,
) -> Res<()> {
    match mode {
        Mode::Busy => Ok(()),
        Mode::SpinSub => {
            let until = Instant::now() + Duration::from_micros(spin_us);
            while Instant::now() < until {
                if inbox
                    .subscriber
                    .has_samples()
                    .map_err(|e| format!("{e:?}"))?
                {
                    // The notification came too (or is on its way): consume it.
                    return inbox.clear_events().map_err(|e| e.to_string());
                }
                std::hint::spin_loop();
            }
            sleep_on_set(waitset, inbox)
        }
        Mode::Listener => inbox
            .listener
            .timed_wait(|_| {}, Duration::from_secs(1))
            .map(|_| ())
            .map_err(|e| format!("{e:?}")),
        _ => sleep_on_set(waitset, inbox),
    }
}

/// Sleeps on the WaitSet for up to a second, then consumes the wake-up if there was one.
fn sleep_on_set(waitset: &iceoryx2::prelude::WaitSet<ipc::Svc>, inbox: &Inbox<Msg>) -> Res<()> {
    let mut woke = false;
    if !ipc::wait_once(waitset, Duration::from_secs(1), |_| woke = true)
        .map_err(|e| e.to_string())?
    {
        return Err("terminated".into());
    }
    if woke {
        inbox.clear_events().map_err(|e| e.to_string())?;
    }
    Ok(())
}

fn gap(us: u64) {
    if us > 0 {
        std::thread::sleep(Duration::from_micros(us));
    }
}

fn record(hist: &mut Histogram<u64>, stamp_ns: u64) -> Res<()> {
    let rt = monotonic_ns().saturating_sub(stamp_ns).max(1);
    hist.record(rt).map_err(|e| format!("histogram: {e}"))
}

fn as_bytes(m: &Msg) -> &[u8] {
    // SAFETY: Msg is repr(C) plain old data without padding (5 × u64).
    unsafe {
        std::slice::from_raw_parts((m as *const Msg).cast::<u8>(), core::mem::size_of::<Msg>())
    }
}

fn from_bytes(b: &[u8]) -> Res<Msg> {
    if b.len() != core::mem::size_of::<Msg>() {
        return Err(format!("a datagram of {} bytes", b.len()));
    }
    // SAFETY: length checked; every bit pattern is a valid Msg; read_unaligned copes with any
    // alignment of the buffer.
    Ok(unsafe { std::ptr::read_unaligned(b.as_ptr().cast::<Msg>()) })
}
