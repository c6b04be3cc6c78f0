//! Bare Zenoh publish-subscribe latency, 1 → N, on one machine: the floor under any bridged hop,
//! as the bare iceoryx2 1 → N baseline is under `leader_to_follower` (docs/benchmark.md). One
//! publisher session listens on the endpoint; N subscriber sessions, one per would-be host,
//! connect to it; each message carries its CLOCK_MONOTONIC send stamp and each receiver records
//! now − stamp.

use crate::link::declare_publisher;
use crate::{config, zctx, BridgeError, RunKeys};
use common::messages::{monotonic_ns, sleep_until_ns};
use hdrhistogram::Histogram;
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};
use zenoh::config::EndPoint;
use zenoh::Wait;

/// As long as a bridged `Pose` with its header, so the figure is for a realistic size.
pub const PAYLOAD: usize = 96;
const WARM_UP: u64 = u64::MAX;

/// What one measurement saw: the one-way latency of every message each receiver got, in ns.
#[derive(Debug)]
pub struct OneToN {
    pub histogram: Histogram<u64>,
    /// Messages published (each goes to every receiver).
    pub sent: u64,
    pub receivers: usize,
}

impl OneToN {
    /// Messages that did not reach a receiver before the measurement ended.
    pub fn lost(&self) -> u64 {
        (self.sent * self.receivers as u64).saturating_sub(self.histogram.len())
    }
}

#[derive(Default)]
struct Seen {
    ready: Vec<bool>,
    received: u64,
}

struct Shared {
    histogram: Mutex<Histogram<u64>>,
    seen: Mutex<Seen>,
    changed: Condvar,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    // A receiver callback that panicked leaves numbers, not broken invariants.
    m.lock().unwrap_or_else(|p| p.into_inner())
}

impl Shared {
    fn on_sample(&self, receiver: usize, bytes: &[u8]) {
        let now = monotonic_ns();
        let word = |i: usize| {
            let b: Option<[u8; 8]> = bytes.get(i * 8..i * 8 + 8).and_then(|s| s.try_into().ok());
            b.map(u64::from_le_bytes)
        };
        let (Some(stamp), Some(seq)) = (word(0), word(1)) else {
            return;
        };
        let mut seen = lock(&self.seen);
        if seq == WARM_UP {
            seen.ready[receiver] = true;
        } else {
            // A stamp from the future cannot happen on one clock; it is skipped, not recorded as 0.
            if let Some(age) = now.checked_sub(stamp) {
                let _ = lock(&self.histogram).record(age.max(1));
            }
            seen.received += 1;
        }
        self.changed.notify_all();
    }

    /// Waits until `done` holds or `deadline` passes; returns whether it holds.
    fn wait_for(&self, deadline: Instant, done: impl Fn(&Seen) -> bool) -> bool {
        let mut seen = lock(&self.seen);
        while !done(&seen) {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            seen = match self.changed.wait_timeout(seen, left) {
                Ok((g, _)) => g,
                Err(p) => p.into_inner().0,
            };
        }
        true
    }
}

fn message(stamp: u64, seq: u64) -> Vec<u8> {
    let mut m = vec![0u8; PAYLOAD];
    m[..8].copy_from_slice(&stamp.to_le_bytes());
    m[8..16].copy_from_slice(&seq.to_le_bytes());
    m
}

/// Publishes at `rate_hz` for `duration` to `receivers` sessions over `endpoint` and returns
/// every one-way latency. Sessions are set up and warmed up (each receiver has seen a message)
/// before the clock starts; a set-up that does not complete within 10 s is an error.
pub fn one_to_n(
    endpoint: &EndPoint,
    receivers: usize,
    rate_hz: u32,
    duration: Duration,
) -> Result<OneToN, BridgeError> {
    let shared = std::sync::Arc::new(Shared {
        histogram: Mutex::new(Histogram::new_with_bounds(1, 60_000_000_000, 3)?),
        seen: Mutex::new(Seen {
            ready: vec![false; receivers],
            received: 0,
        }),
        changed: Condvar::new(),
    });
    let run = RunKeys::new(&format!(
        "latency-{}-{}",
        std::process::id(),
        monotonic_ns()
    ))?;
    let key = run.service("bench/zenoh")?;
    let source = zctx(
        zenoh::open(config(std::slice::from_ref(endpoint), &[])?).wait(),
        || format!("opening the publisher's session on {endpoint}"),
    )?;
    let mut sinks = Vec::with_capacity(receivers);
    for i in 0..receivers {
        let session = zctx(
            zenoh::open(config(&[], std::slice::from_ref(endpoint))?).wait(),
            || format!("opening receiver {i}'s session to {endpoint}"),
        )?;
        let to = shared.clone();
        let sub = session
            .declare_subscriber(key.clone())
            .callback(move |s| to.on_sample(i, &s.payload().to_bytes()))
            .wait();
        sinks.push((zctx(sub, || format!("subscribing receiver {i}"))?, session));
    }
    let publisher = declare_publisher(&source, key)?;
    warm_up(&shared, &publisher)?;
    let period = 1_000_000_000 / u64::from(rate_hz.max(1));
    let count = (duration.as_nanos() as u64 / period).max(1);
    let start = monotonic_ns() + period;
    for seq in 0..count {
        sleep_until_ns(start + seq * period);
        let put = publisher.put(message(monotonic_ns(), seq)).wait();
        zctx(put, || "putting a latency sample".into())?;
    }
    let all = count * receivers as u64;
    shared.wait_for(Instant::now() + Duration::from_secs(1), |s| {
        s.received >= all
    });
    drop(sinks);
    let histogram = lock(&shared.histogram).clone();
    Ok(OneToN {
        histogram,
        sent: count,
        receivers,
    })
}

/// Sends warm-up messages every 10 ms until each receiver has seen one: the subscriptions
/// travel to the publisher on their own, and a put before a receiver's arrives misses it.
fn warm_up(shared: &Shared, publisher: &zenoh::pubsub::Publisher<'_>) -> Result<(), BridgeError> {
    let deadline = Instant::now() + Duration::from_secs(10);
    loop {
        let put = publisher.put(message(monotonic_ns(), WARM_UP)).wait();
        zctx(put, || "putting a warm-up sample".into())?;
        let step = (Instant::now() + Duration::from_millis(10)).min(deadline);
        if shared.wait_for(step, |s| s.ready.iter().all(|&r| r)) {
            return Ok(());
        }
        if Instant::now() >= deadline {
            return Err(BridgeError::Timeout(
                "latency receivers not all reached within 10 s".into(),
            ));
        }
    }
}
