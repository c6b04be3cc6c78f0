//! The two halves of a bridged service: [`Outbound`] forwards what the writer publishes on its
//! host's iceoryx2 service to Zenoh; [`Inbound`] takes it from Zenoh on a reader's host, checks
//! it ([`Opener`]) and publishes it on that host's iceoryx2 service, where the reader sees an
//! ordinary local writer. Each counts what it forwarded and what it refused, by reason.

use crate::wire::{Dropped, Opener, Sealer, Wire};
use crate::{zctx, BridgeError};
use common::ipc::{Limits, Svc};
use common::services::Topic;
use iceoryx2::node::Node;
use iceoryx2::port::{
    publisher::Publisher as IoxPublisher, subscriber::Subscriber as IoxSubscriber,
};
use std::time::{Duration, Instant};
use zenoh::handlers::FifoChannelHandler;
use zenoh::key_expr::KeyExpr;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::Sample;
use zenoh::{Session, Wait};

/// The simulated time of the newest frame a bridge carried, either way (from the poses'
/// capture times): what an agent's own observations, such as a link closing, are dated in, so
/// that they read on the run's clock whatever the host's wall clock says. Shared by every half
/// of one agent; an atomic maximum per pose, uncontended.
#[derive(Clone, Debug)]
pub struct SimClock(std::sync::Arc<std::sync::atomic::AtomicU64>);

impl Default for SimClock {
    fn default() -> Self {
        SimClock(std::sync::Arc::new(f64::NAN.to_bits().into()))
    }
}

impl SimClock {
    /// Notes a carried frame's time; an older one (a late message) leaves it as it is.
    pub fn note(&self, t: f64) {
        use std::sync::atomic::Ordering::Relaxed;
        let _ = self.0.fetch_update(Relaxed, Relaxed, |now| {
            let now = f64::from_bits(now);
            (t.is_finite() && (now.is_nan() || t > now)).then_some(t.to_bits())
        });
    }

    /// The newest frame's time so far; None before the first.
    pub fn now(&self) -> Option<f64> {
        let t = f64::from_bits(self.0.load(std::sync::atomic::Ordering::Relaxed));
        t.is_finite().then_some(t)
    }
}

/// What one half of a bridged service did: the report's own type, so the two cannot drift.
pub type Counters = common::report::LinkCounters;

/// Counting a refusal by its reason.
pub trait Count {
    fn count(&mut self, d: Dropped);
    /// Every message refused, for whatever reason.
    fn dropped(&self) -> u64;
}

impl Count for Counters {
    fn count(&mut self, d: Dropped) {
        let c = match d {
            Dropped::Size => &mut self.dropped_size,
            Dropped::Version => &mut self.dropped_version,
            Dropped::Nan => &mut self.dropped_nan,
            Dropped::UnknownRobot => &mut self.dropped_unknown_robot,
            Dropped::Foreign => &mut self.dropped_foreign,
        };
        *c += 1;
    }

    fn dropped(&self) -> u64 {
        self.refused() + self.dropped_cut + self.dropped_full
    }
}

/// The iceoryx2 end of a bridged service on its writer's host: what the writer publishes,
/// sealed for one key.
pub struct Collector<T: Wire + Copy + 'static> {
    name: String,
    subscriber: IoxSubscriber<Svc, T, ()>,
    sealer: Sealer,
    counters: Counters,
    clock: Option<SimClock>,
}

impl<T: Wire + Copy + 'static> Collector<T> {
    /// Reads `topic` on `node`, to be sealed by `sealer`.
    pub fn open(
        node: &Node<Svc>,
        limits: &Limits,
        topic: &Topic<T>,
        sealer: Sealer,
    ) -> Result<Self, BridgeError> {
        Ok(Collector {
            name: topic.name.clone(),
            subscriber: topic.subscriber(node, limits)?,
            sealer,
            counters: Counters::default(),
            clock: None,
        })
    }

    /// Notes the time of every frame it collects on `clock`.
    pub fn with_clock(self, clock: SimClock) -> Self {
        Collector {
            clock: Some(clock),
            ..self
        }
    }

    /// Appends the oldest sample the subscriber holds, sealed, to `out`; false when none.
    pub fn next_into(&mut self, out: &mut Vec<u8>) -> Result<bool, BridgeError> {
        let sample = common::ipc::ctx(self.subscriber.receive(), || {
            format!("receiving on {}", self.name)
        })?;
        let Some(sample) = sample else {
            return Ok(false);
        };
        self.sealer.seal_into(sample.payload(), out);
        note(&self.clock, sample.payload());
        self.counters.forwarded += 1;
        Ok(true)
    }

    /// Appends every sample the subscriber holds, oldest first; returns how many.
    pub fn collect(&mut self, out: &mut Vec<u8>) -> Result<usize, BridgeError> {
        let mut n = 0;
        while self.next_into(out)? {
            n += 1;
        }
        Ok(n)
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }
}

fn note<T: Wire>(clock: &Option<SimClock>, msg: &T) {
    if let (Some(c), Some(t)) = (clock, msg.sim_time()) {
        c.note(t);
    }
}

/// iceoryx2 → Zenoh for one service of the host's writer, a put per message.
pub struct Outbound<T: Wire + Copy + 'static> {
    collector: Collector<T>,
    publisher: Publisher<'static>,
    buf: Vec<u8>,
}

impl<T: Wire + Copy + 'static> Outbound<T> {
    /// Reads `topic` on `node` and publishes it on `key`, sealed by `sealer`.
    pub fn open(
        node: &Node<Svc>,
        limits: &Limits,
        topic: &Topic<T>,
        session: &Session,
        key: KeyExpr<'static>,
        sealer: Sealer,
    ) -> Result<Self, BridgeError> {
        Ok(Outbound {
            collector: Collector::open(node, limits, topic, sealer)?,
            publisher: declare_publisher(session, key)?,
            buf: vec![],
        })
    }

    /// Forwards every sample the iceoryx2 subscriber holds, oldest first; returns how many.
    pub fn pump(&mut self) -> Result<usize, BridgeError> {
        let mut sent = 0;
        while self.collector.next_into(&mut self.buf)? {
            let bytes = std::mem::take(&mut self.buf);
            zctx(self.publisher.put(bytes).wait(), || {
                format!("putting on {}", self.publisher.key_expr())
            })?;
            sent += 1;
        }
        Ok(sent)
    }

    /// Whether a subscriber on another session matches within `timeout`: a put before that
    /// reaches no one.
    pub fn wait_matched(&self, timeout: Duration) -> Result<bool, BridgeError> {
        wait_matched(&self.publisher, timeout)
    }

    pub fn counters(&self) -> Counters {
        self.collector.counters()
    }
}

/// The iceoryx2 end of a bridged service on a reader's host: what comes from Zenoh is opened,
/// checked, and published on the host's service, where the reader sees an ordinary writer.
pub struct Delivery<T: Wire + Copy + 'static> {
    name: String,
    publisher: IoxPublisher<Svc, T, ()>,
    opener: Opener,
    counters: Counters,
    clock: Option<SimClock>,
}

impl<T: Wire + Copy + 'static> Delivery<T> {
    /// Publishes on `topic` on `node` what `opener` accepts.
    pub fn open(
        node: &Node<Svc>,
        limits: &Limits,
        topic: &Topic<T>,
        opener: Opener,
    ) -> Result<Self, BridgeError> {
        Ok(Delivery {
            name: topic.name.clone(),
            publisher: topic.publisher(node, limits)?,
            opener,
            counters: Counters::default(),
            clock: None,
        })
    }

    /// Notes the time of every frame it delivers on `clock`.
    pub fn with_clock(self, clock: SimClock) -> Self {
        Delivery {
            clock: Some(clock),
            ..self
        }
    }

    /// Publishes the message in `bytes` if it passes every check, and returns it; counts it
    /// either way.
    pub fn deliver(&mut self, bytes: &[u8]) -> Result<Option<T>, BridgeError> {
        match self.opener.open::<T>(bytes) {
            Ok(msg) => {
                common::ipc::ctx(self.publisher.send_copy(msg), || {
                    format!("sending on {}", self.name)
                })?;
                note(&self.clock, &msg);
                self.counters.forwarded += 1;
                Ok(Some(msg))
            }
            Err(e) => {
                tracing::debug!(service = %self.name, error = %e, "bridged sample dropped");
                self.counters.count(e.dropped());
                Ok(None)
            }
        }
    }

    pub fn counters(&self) -> Counters {
        self.counters
    }
}

/// Zenoh → iceoryx2 for one service whose writer runs on another host, read by the caller
/// from Zenoh's queue (tests and benchmarks; the agent reads every key on one channel).
pub struct Inbound<T: Wire + Copy + 'static> {
    subscriber: Subscriber<FifoChannelHandler<Sample>>,
    delivery: Delivery<T>,
}

impl<T: Wire + Copy + 'static> Inbound<T> {
    /// Receives `key`, accepts what `opener` accepts, and publishes it on `topic` on `node`.
    pub fn open(
        node: &Node<Svc>,
        limits: &Limits,
        topic: &Topic<T>,
        session: &Session,
        key: KeyExpr<'static>,
        opener: Opener,
    ) -> Result<Self, BridgeError> {
        let delivery = Delivery::open(node, limits, topic, opener)?;
        let subscriber = zctx(session.declare_subscriber(key.clone()).wait(), || {
            format!("subscribing to {key}")
        })?;
        Ok(Inbound {
            subscriber,
            delivery,
        })
    }

    /// Waits up to `timeout` for a sample, then handles it and every sample already queued
    /// behind it; returns how many were delivered. Refused samples are counted, not returned.
    pub fn pump(&mut self, timeout: Duration) -> Result<usize, BridgeError> {
        let first = zctx(self.subscriber.recv_timeout(timeout), || {
            format!("receiving {}", self.subscriber.key_expr())
        })?;
        let Some(first) = first else {
            return Ok(0);
        };
        let mut delivered = self.deliver(&first)?;
        while let Some(s) = zctx(self.subscriber.try_recv(), || {
            format!("receiving {}", self.subscriber.key_expr())
        })? {
            delivered += self.deliver(&s)?;
        }
        Ok(delivered)
    }

    /// Pumps until `n` samples were delivered in all or `timeout` has passed; returns how many.
    pub fn pump_until(&mut self, n: usize, timeout: Duration) -> Result<usize, BridgeError> {
        let deadline = Instant::now() + timeout;
        let mut delivered = 0;
        while delivered < n {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            delivered += self.pump(left)?;
        }
        Ok(delivered)
    }

    fn deliver(&mut self, sample: &Sample) -> Result<usize, BridgeError> {
        let bytes = sample.payload().to_bytes();
        Ok(self.delivery.deliver(&bytes)?.is_some() as usize)
    }

    pub fn counters(&self) -> Counters {
        self.delivery.counters()
    }
}

pub fn declare_publisher(
    session: &Session,
    key: KeyExpr<'static>,
) -> Result<Publisher<'static>, BridgeError> {
    // Express: a hot-path message goes out at once rather than waiting to fill a batch. Block:
    // Zenoh's default drops a message its queue cannot take within 1 ms, which a loaded machine
    // does (measured: 1 to 8% of a 1 kHz stream); a lost command stalls a lockstep frame until
    // `clock.lockstep_timeout`, so a full queue is waited for and shows as latency instead.
    // A realtime agent puts from a courier thread per peer instead (agent::courier).
    let publisher = session
        .declare_publisher(key.clone())
        .express(true)
        .congestion_control(CongestionControl::Block)
        .wait();
    zctx(publisher, || format!("declaring a publisher on {key}"))
}

/// Whether `publisher` has a matching subscriber within `timeout`, woken by Zenoh's matching
/// listener rather than by polling.
pub fn wait_matched(publisher: &Publisher<'_>, timeout: Duration) -> Result<bool, BridgeError> {
    let key = publisher.key_expr().to_string();
    let listener = zctx(publisher.matching_listener().wait(), || {
        format!("matching listener on {key}")
    })?;
    // Read after the listener exists, so a match in between is not missed.
    let now = zctx(publisher.matching_status().wait(), || {
        format!("matching status of {key}")
    })?;
    if now.matching() {
        return Ok(true);
    }
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let status = zctx(listener.recv_timeout(left), || {
            format!("matching status of {key}")
        })?;
        match status {
            Some(s) if s.matching() => return Ok(true),
            Some(_) if !left.is_zero() => continue,
            _ => return Ok(false),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::SimClock;

    #[test]
    fn the_sim_clock_keeps_the_newest_frame_shared_by_its_clones() {
        let clock = SimClock::default();
        assert_eq!(clock.now(), None);
        let other = clock.clone();
        other.note(2.5);
        assert_eq!(clock.now(), Some(2.5));
        // A late message, or one that says nothing a time can be, leaves it as it is.
        for t in [1.0, f64::NAN, f64::INFINITY] {
            clock.note(t);
            assert_eq!(clock.now(), Some(2.5), "after {t}");
        }
        clock.note(0.0);
        other.note(2.501);
        assert_eq!(clock.now(), Some(2.501));
    }
}
