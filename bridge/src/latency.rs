//! Bare Zenoh publish-subscribe latency, 1 → N, on one machine: the floor under any bridged hop,
//! as the bare iceoryx2 1 → N baseline is under `leader_to_follower` (docs/benchmark.md). One
//! publisher session listens on the endpoint; N subscriber sessions, one per would-be host,
//! connect to it; each message carries its CLOCK_MONOTONIC send stamp and each receiver records
//! now − stamp.

use crate::link::declare_publisher;
use crate::{config, zctx, BridgeError, RunKeys};
use common::messages::{monotonic_ns, sleep_until_ns};
use hdrhistogram::Histogram;
use std::sync::atomic::{AtomicBool, Ordering};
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
    /// (sequence number, one-way latency in ns) of every message every receiver got.
    samples: Mutex<Vec<(u64, u64)>>,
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
                lock(&self.samples).push((seq, age.max(1)));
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

/// Every message of a measurement: message k was due at `first_due_ns + k × period_ns`.
#[derive(Debug, Clone)]
pub struct Series {
    pub first_due_ns: u64,
    pub period_ns: u64,
    pub sent: u64,
    pub receivers: usize,
    /// (k, one-way latency in ns) of every message every receiver got.
    pub samples: Vec<(u64, u64)>,
}

impl Series {
    /// The messages due in `[from_ns, to_ns)`, as a measurement of their own.
    pub fn within(&self, from_ns: u64, to_ns: u64) -> Result<OneToN, BridgeError> {
        let due = |k: u64| self.first_due_ns + k * self.period_ns;
        let inside = |k: u64| (from_ns..to_ns).contains(&due(k));
        let mut histogram = common::latency::new_histogram()?;
        for &(_, age) in self.samples.iter().filter(|(k, _)| inside(*k)) {
            let _ = histogram.record(age);
        }
        Ok(OneToN {
            histogram,
            sent: (0..self.sent).filter(|&k| inside(k)).count() as u64,
            receivers: self.receivers,
        })
    }

    fn whole(&self) -> Result<OneToN, BridgeError> {
        self.within(0, u64::MAX)
    }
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
    let period = 1_000_000_000 / u64::from(rate_hz.max(1));
    let count = (duration.as_nanos() as u64 / period).max(1);
    measure(endpoint, receivers, rate_hz, || {}, |k| k < count)?.whole()
}

/// As [`one_to_n`], from when the sessions are warm until `stop` is set (or `limit` has
/// passed): a baseline that runs beside something else, windowed afterwards
/// ([`Series::within`]). `warm` is called once the sessions are warm, just before the first
/// message is due, so that what it runs beside can wait to start until it is sending.
pub fn one_to_n_until(
    endpoint: &EndPoint,
    receivers: usize,
    rate_hz: u32,
    (stop, limit): (&AtomicBool, Duration),
    warm: impl FnOnce(),
) -> Result<Series, BridgeError> {
    let period = 1_000_000_000 / u64::from(rate_hz.max(1));
    let count = (limit.as_nanos() as u64 / period).max(1);
    measure(endpoint, receivers, rate_hz, warm, |k| {
        k < count && !stop.load(Ordering::Relaxed)
    })
}

/// Publishes message k at its due time while `go_on(k)`, to `receivers` warmed-up sessions,
/// calling `warm` once they are warm.
fn measure(
    endpoint: &EndPoint,
    receivers: usize,
    rate_hz: u32,
    warm: impl FnOnce(),
    go_on: impl Fn(u64) -> bool,
) -> Result<Series, BridgeError> {
    let shared = std::sync::Arc::new(Shared {
        samples: Mutex::new(Vec::new()),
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
    let first_due_ns = monotonic_ns() + period;
    warm();
    let mut sent = 0;
    while go_on(sent) {
        sleep_until_ns(first_due_ns + sent * period);
        let put = publisher.put(message(monotonic_ns(), sent)).wait();
        zctx(put, || "putting a latency sample".into())?;
        sent += 1;
    }
    let all = sent * receivers as u64;
    shared.wait_for(Instant::now() + Duration::from_secs(1), |s| {
        s.received >= all
    });
    drop(sinks);
    let samples = std::mem::take(&mut *lock(&shared.samples));
    Ok(Series {
        first_due_ns,
        period_ns: period,
        sent,
        receivers,
        samples,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_window_keeps_the_messages_due_within_it() {
        // Messages due at 100, 110, … 140 ns, two receivers; one missed messages 1 and 3.
        let s = Series {
            first_due_ns: 100,
            period_ns: 10,
            sent: 5,
            receivers: 2,
            samples: vec![
                (0, 7),
                (0, 8),
                (1, 70),
                (2, 9),
                (2, 9),
                (3, 900),
                (4, 5),
                (4, 6),
            ],
        };
        let w = s.within(110, 140).expect("window");
        assert_eq!((w.sent, w.histogram.len(), w.lost()), (3, 4, 2));
        assert_eq!(w.histogram.max(), 900);
        assert_eq!(s.whole().expect("all").histogram.len(), 8);
    }
}
