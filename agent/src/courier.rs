//! Realtime bundles for one peer, put by a thread of their own (docs/hosts.md, "A frozen peer").
//!
//! The low-latency transport writes a put on the caller's thread, and a peer that reads nothing
//! (a frozen machine, a pulled cable without a TCP reset) fills the TCP buffers until the write
//! waits, for as long as the peer does not read: its lease cannot close the link, since the
//! close waits for the same write. Put on the agent's own thread, that wait held every other
//! host's bundles too (measured). So in a realtime run each peer gets a courier: the agent
//! hands it a bundle without waiting, and a bundle the courier's queue cannot take is dropped
//! and counted, since a realtime plant takes whatever commands arrived and a follower the
//! newest pose. A courier held in one put for long is a stalled peer, which the first host's agent
//! tells the station ([`STALLED_AFTER`]). Zenoh's own dropping congestion control (on its
//! queued transport) is not used: it got stuck dropping every message of a live link here, as
//! in zenoh#1738.

use common::messages::monotonic_ns;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use zenoh::pubsub::Publisher;
use zenoh::Wait;

/// Bundles waiting for one peer's link before the next is dropped.
pub const QUEUE: usize = 64;

/// A courier held in one put for this long has a stalled peer.
pub const STALLED_AFTER: std::time::Duration = std::time::Duration::from_secs(1);

pub struct Courier {
    queue: Option<SyncSender<Vec<u8>>>,
    thread: Option<JoinHandle<()>>,
    /// Bundles put on Zenoh.
    put: Arc<AtomicU64>,
    /// Bundles the queue could not take.
    dropped: u64,
    /// When the put under way started (CLOCK_MONOTONIC ns), 0 between puts.
    busy_since: Arc<AtomicU64>,
    /// The first put that failed, which ends the courier.
    failed: Arc<Mutex<Option<String>>>,
}

/// What became of a bundle handed to a courier.
#[derive(Debug, PartialEq, Eq)]
pub enum Handed {
    Queued,
    Dropped,
}

impl Courier {
    /// A thread that puts, in order, every bundle handed over, on `publisher`.
    pub fn start(publisher: Publisher<'static>, peer: &str) -> std::io::Result<Courier> {
        let (queue, bundles) = sync_channel::<Vec<u8>>(QUEUE);
        let put = Arc::new(AtomicU64::new(0));
        let failed = Arc::new(Mutex::new(None));
        let busy_since = Arc::new(AtomicU64::new(0));
        let (count, fail, busy) = (put.clone(), failed.clone(), busy_since.clone());
        let thread = std::thread::Builder::new()
            .name(format!("to-{peer}"))
            .spawn(move || {
                let mut carry = None;
                while let Some(bundle) = carry.take().or_else(|| bundles.recv().ok()) {
                    let bundle = coalesce(bundle, &bundles, &mut carry);
                    busy.store(monotonic_ns().max(1), Ordering::Relaxed);
                    let done = publisher.put(bundle).wait();
                    busy.store(0, Ordering::Relaxed);
                    if let Err(e) = done {
                        let what = format!("putting on {}: {e}", publisher.key_expr());
                        *fail.lock().unwrap_or_else(|p| p.into_inner()) = Some(what);
                        return;
                    }
                    count.fetch_add(1, Ordering::Relaxed);
                }
            })?;
        Ok(Courier {
            queue: Some(queue),
            thread: Some(thread),
            put,
            dropped: 0,
            busy_since,
            failed,
        })
    }

    /// Hands `bundle` over without waiting; an error names the put that ended the courier.
    pub fn hand(&mut self, bundle: Vec<u8>) -> Result<Handed, String> {
        let queue = self.queue.as_ref().ok_or("the courier has stopped")?;
        match queue.try_send(bundle) {
            Ok(()) => Ok(Handed::Queued),
            Err(TrySendError::Full(_)) => {
                self.dropped += 1;
                Ok(Handed::Dropped)
            }
            Err(TrySendError::Disconnected(_)) => Err(self
                .failed
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .clone()
                .unwrap_or_else(|| "the courier has stopped".into())),
        }
    }

    pub fn put(&self) -> u64 {
        self.put.load(Ordering::Relaxed)
    }

    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Whether the put under way has waited [`STALLED_AFTER`] for the peer.
    pub fn stalled(&self) -> bool {
        stalled_at(self.busy_since.load(Ordering::Relaxed), monotonic_ns())
    }

    /// Puts what is queued, then ends the thread; a courier held by a stalled peer is left to
    /// end with the process, since its put returns only when the peer reads again.
    pub fn finish(&mut self) {
        drop(self.queue.take());
        if self.stalled() {
            return;
        }
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

impl Drop for Courier {
    fn drop(&mut self) {
        self.finish();
    }
}

/// What one put may carry: bundles queued behind `first` go with it up to this size, under the
/// low-latency transport's 64 KiB, so that a courier that fell behind catches up in a few puts
/// rather than one per bundle (the agent's own thread, putting directly, gathered a larger
/// bundle whenever it was late).
const COALESCE_UP_TO: usize = 48 * 1024;

/// `first` and the bundles queued behind it that fit, one after the other (each message in a
/// bundle delimits itself); the first that does not fit is left in `carry`.
fn coalesce(
    mut first: Vec<u8>,
    queued: &std::sync::mpsc::Receiver<Vec<u8>>,
    carry: &mut Option<Vec<u8>>,
) -> Vec<u8> {
    while let Ok(next) = queued.try_recv() {
        if first.len() + next.len() > COALESCE_UP_TO {
            *carry = Some(next);
            break;
        }
        first.extend_from_slice(&next);
    }
    first
}

fn stalled_at(busy_since: u64, now: u64) -> bool {
    busy_since != 0 && now.saturating_sub(busy_since) >= STALLED_AFTER.as_nanos() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn publisher(session: &zenoh::Session) -> Publisher<'static> {
        let key = zenoh::key_expr::KeyExpr::try_from("ringleader/test/courier").expect("key");
        bridge::link::declare_publisher(session, key).expect("publisher")
    }

    #[test]
    fn a_courier_puts_every_bundle_in_order_and_then_ends() {
        let session = zenoh::open(bridge::config(&[], &[]).expect("config"))
            .wait()
            .expect("session");
        let got = Arc::new(Mutex::new(Vec::new()));
        let sink = got.clone();
        let _sub = session
            .declare_subscriber("ringleader/test/courier")
            .callback(move |s| {
                sink.lock()
                    .expect("sink")
                    .extend(s.payload().to_bytes().iter().copied())
            })
            .wait()
            .expect("subscriber");
        let mut c = Courier::start(publisher(&session), "nobody").expect("courier");
        for k in 0..10u8 {
            assert_eq!(c.hand(vec![k]), Ok(Handed::Queued));
        }
        c.finish();
        assert_eq!(*got.lock().expect("got"), (0..10u8).collect::<Vec<_>>());
        assert!((1..=10).contains(&c.put()), "{} puts", c.put());
        assert_eq!(c.dropped(), 0);
        assert!(c.hand(vec![0]).is_err(), "a finished courier takes nothing");
    }

    /// A peer that takes nothing: the queue fills, and what it cannot hold is dropped and
    /// counted at once (the receiving end here is held and never read).
    #[test]
    fn a_full_queue_drops_and_counts() {
        let session = zenoh::open(bridge::config(&[], &[]).expect("config"))
            .wait()
            .expect("session");
        let mut c = Courier::start(publisher(&session), "nobody").expect("courier");
        c.finish();
        let (tx, _held) = sync_channel::<Vec<u8>>(QUEUE);
        c.queue = Some(tx);
        for _ in 0..QUEUE {
            assert_eq!(c.hand(vec![0; 8]), Ok(Handed::Queued));
        }
        assert_eq!(c.hand(vec![0; 8]), Ok(Handed::Dropped));
        assert_eq!(c.hand(vec![0; 8]), Ok(Handed::Dropped));
        assert_eq!(c.dropped(), 2);
    }

    #[test]
    fn queued_bundles_go_together_up_to_the_limit_and_in_order() {
        let (tx, rx) = sync_channel::<Vec<u8>>(QUEUE);
        let big = COALESCE_UP_TO / 2;
        for b in [
            vec![1; 10],
            vec![2; 20],
            vec![3; big],
            vec![4; big],
            vec![5; 5],
        ] {
            tx.try_send(b).expect("room");
        }
        let mut carry = None;
        let first = coalesce(vec![0; 1], &rx, &mut carry);
        assert_eq!(first.len(), 1 + 10 + 20 + big);
        assert_eq!((first[0], first[1], first[11], first[31]), (0, 1, 2, 3));
        let next = coalesce(
            carry.take().expect("the one that did not fit"),
            &rx,
            &mut carry,
        );
        assert_eq!(next.len(), big + 5);
        assert_eq!((next[0], next[big]), (4, 5));
        assert!(carry.is_none());
    }

    #[test]
    fn a_put_that_waits_stalled_after_is_a_stall_and_none_under_way_is_none() {
        let after = STALLED_AFTER.as_nanos() as u64;
        let t = 5 * after;
        assert!(!stalled_at(0, t), "no put under way");
        assert!(!stalled_at(t - after + 1, t));
        assert!(stalled_at(t - after, t));
        assert!(
            !stalled_at(t + 1, t),
            "a start after now (another CPU's clock) is no stall"
        );
    }
}
