//! Bundles for one peer, put by a thread of their own when a put might wait (docs/hosts.md, "A
//! frozen peer").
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
//!
//! The hand-over costs a wake-up of the courier per bundle, on the path of every frame. So a
//! bundle that cannot wait is put on the caller's thread instead ([`Courier::send`]): nothing
//! handed over is still to be put, and fewer than [`UNANSWERED`] bytes went to the peer since
//! it was last heard from ([`Heard`]), which the kernel takes whether the peer reads or not.

use common::messages::monotonic_ns;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{sync_channel, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use zenoh::pubsub::Publisher;
use zenoh::Wait;

/// Bundles waiting for one peer's link before the next is dropped.
pub const QUEUE: usize = 64;

/// A courier held in one put for this long has a stalled peer.
pub const STALLED_AFTER: std::time::Duration = std::time::Duration::from_secs(1);

/// Bytes put on the caller's thread since the peer was last heard from, at most. A TCP
/// connection takes this much without its peer reading or acknowledging: Linux gives an
/// established connection a send buffer of twice ten segments at least (`tcp_sndbuf_expand`,
/// tens of KB; the bridge sets no buffer size in Zenoh), and the peer's receive buffer starts at 128 KB
/// (`net.ipv4.tcp_rmem`). A frame's bundle to a shelf of four followers is about 3.3 KB, and
/// the shelf answers every frame.
pub const UNANSWERED: usize = 8 * 1024;

/// How many bundles each host has sent this one, counted by the receiving side: a peer that
/// sends is one whose Zenoh thread runs, and so reads what it is sent.
pub struct Heard(Vec<AtomicU64>);

impl Heard {
    pub fn new(hosts: usize) -> Self {
        Heard((0..hosts).map(|_| AtomicU64::new(0)).collect())
    }

    pub fn note(&self, from: usize) {
        if let Some(h) = self.0.get(from) {
            h.fetch_add(1, Ordering::Relaxed);
        }
    }

    pub(crate) fn count(&self, from: usize) -> u64 {
        self.0.get(from).map_or(0, |h| h.load(Ordering::Relaxed))
    }
}

pub struct Courier {
    queue: Option<SyncSender<Vec<u8>>>,
    thread: Option<JoinHandle<()>>,
    publisher: Arc<Publisher<'static>>,
    /// Bundles handed over and not yet put (or dropped).
    pending: Arc<AtomicUsize>,
    /// The peer, and what it had sent when [`Courier::unanswered`] was last reset.
    peer: (usize, Arc<Heard>, u64),
    /// Bytes put on the caller's thread since the peer was last heard from.
    unanswered: usize,
    /// Bundles put on the caller's thread.
    put_here: u64,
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
    /// Put on the caller's thread.
    Put,
    Queued,
    Dropped,
}

impl Courier {
    /// A thread that puts, in order, every bundle handed over, on `publisher`, for the peer
    /// `(index, name)` whose bundles `heard` counts.
    pub fn start(
        publisher: Publisher<'static>,
        (index, name): (usize, &str),
        heard: Arc<Heard>,
    ) -> std::io::Result<Courier> {
        let (queue, bundles) = sync_channel::<Vec<u8>>(QUEUE);
        let publisher = Arc::new(publisher);
        let put = Arc::new(AtomicU64::new(0));
        let pending = Arc::new(AtomicUsize::new(0));
        let failed = Arc::new(Mutex::new(None));
        let busy_since = Arc::new(AtomicU64::new(0));
        let (count, left, fail, busy) = (
            put.clone(),
            pending.clone(),
            failed.clone(),
            busy_since.clone(),
        );
        let p = publisher.clone();
        let thread = std::thread::Builder::new()
            .name(format!("to-{name}"))
            .spawn(move || {
                let mut carry = None;
                while let Some(bundle) = carry.take().or_else(|| bundles.recv().ok()) {
                    let (bundle, n) = coalesce(bundle, &bundles, &mut carry);
                    busy.store(monotonic_ns().max(1), Ordering::Relaxed);
                    let done = p.put(bundle).wait();
                    busy.store(0, Ordering::Relaxed);
                    if let Err(e) = done {
                        let what = format!("putting on {}: {e}", p.key_expr());
                        *fail.lock().unwrap_or_else(|p| p.into_inner()) = Some(what);
                        return;
                    }
                    count.fetch_add(1, Ordering::Relaxed);
                    // Released after the put: a put on the owner's thread that sees none
                    // pending goes on the link behind this one.
                    left.fetch_sub(n, Ordering::Release);
                }
            })?;
        let at = heard.count(index);
        Ok(Courier {
            queue: Some(queue),
            thread: Some(thread),
            publisher,
            pending,
            peer: (index, heard, at),
            unanswered: 0,
            put_here: 0,
            put,
            dropped: 0,
            busy_since,
            failed,
        })
    }

    /// Puts `bundle` on this thread when that cannot wait for the peer (see [`UNANSWERED`])
    /// and nothing handed over is still to be put, so that bundles keep their order; hands it
    /// over otherwise. An error names the put that failed.
    pub fn send(&mut self, bundle: Vec<u8>) -> Result<Handed, String> {
        let (index, heard, at) = &mut self.peer;
        let now = heard.count(*index);
        if now != *at {
            *at = now;
            self.unanswered = 0;
        }
        let room = self.unanswered + bundle.len() <= UNANSWERED;
        if !room || self.queue.is_none() || self.pending.load(Ordering::Acquire) != 0 {
            return self.hand(bundle);
        }
        self.unanswered += bundle.len();
        self.publisher
            .put(bundle)
            .wait()
            .map_err(|e| format!("putting on {}: {e}", self.publisher.key_expr()))?;
        self.put.fetch_add(1, Ordering::Relaxed);
        self.put_here += 1;
        Ok(Handed::Put)
    }

    /// Hands `bundle` over without waiting; an error names the put that ended the courier.
    pub fn hand(&mut self, bundle: Vec<u8>) -> Result<Handed, String> {
        let queue = self.queue.as_ref().ok_or("the courier has stopped")?;
        self.pending.fetch_add(1, Ordering::Relaxed);
        match queue.try_send(bundle) {
            Ok(()) => Ok(Handed::Queued),
            Err(TrySendError::Full(_)) => {
                self.pending.fetch_sub(1, Ordering::Relaxed);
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

    /// Bundles put on the caller's thread; the rest of [`Courier::put`] the courier put.
    pub fn put_here(&self) -> u64 {
        self.put_here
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
/// bundle delimits itself), and how many bundles that is; the first that does not fit is left
/// in `carry`.
fn coalesce(
    mut first: Vec<u8>,
    queued: &std::sync::mpsc::Receiver<Vec<u8>>,
    carry: &mut Option<Vec<u8>>,
) -> (Vec<u8>, usize) {
    let mut n = 1;
    while let Ok(next) = queued.try_recv() {
        if first.len() + next.len() > COALESCE_UP_TO {
            *carry = Some(next);
            break;
        }
        first.extend_from_slice(&next);
        n += 1;
    }
    (first, n)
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

    /// A frame's bundle to a shelf of four followers, about (see [`UNANSWERED`]).
    const FRAME_TO_A_SHELF: usize = 3300;

    /// A courier to host 1, whose bundles `heard` counts.
    fn courier(session: &zenoh::Session, heard: Heard) -> Courier {
        Courier::start(publisher(session), (1, "nobody"), Arc::new(heard)).expect("courier")
    }

    fn session_and_sink() -> (zenoh::Session, Arc<Mutex<Vec<u8>>>, impl Drop) {
        let session = zenoh::open(bridge::config(&[], &[]).expect("config"))
            .wait()
            .expect("session");
        let got = Arc::new(Mutex::new(Vec::new()));
        let sink = got.clone();
        let sub = session
            .declare_subscriber("ringleader/test/courier")
            .callback(move |s| {
                sink.lock()
                    .expect("sink")
                    .extend(s.payload().to_bytes().iter().copied())
            })
            .wait()
            .expect("subscriber");
        (session, got, sub)
    }

    /// Put here while the peer answers, handed over once UNANSWERED bytes went unanswered,
    /// and here again only when the peer is heard from and the courier has put all it was
    /// handed: every byte arrives, in order.
    #[test]
    fn bundles_are_put_here_while_the_peer_answers_and_in_order_when_it_does_not() {
        let (session, got, _sub) = session_and_sink();
        let heard = Arc::new(Heard::new(2));
        let mut c =
            Courier::start(publisher(&session), (1, "nobody"), heard.clone()).expect("courier");
        let size = UNANSWERED / 4;
        let mut sent = vec![];
        let mut send = |c: &mut Courier, k: u8| {
            sent.extend(std::iter::repeat_n(k, size));
            c.send(vec![k; size]).expect("send")
        };
        for k in 0..4 {
            assert_eq!(send(&mut c, k), Handed::Put, "bundle {k}");
        }
        assert_eq!(
            send(&mut c, 4),
            Handed::Queued,
            "UNANSWERED bytes went unanswered"
        );
        heard.note(0);
        assert_eq!(send(&mut c, 5), Handed::Queued, "another host is no answer");
        heard.note(1);
        // Heard from, but 4 and 5 may still be queued: 6 goes behind them until they are put.
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
        while c.pending.load(Ordering::Acquire) != 0 {
            assert!(
                std::time::Instant::now() < deadline,
                "the courier put nothing"
            );
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        assert_eq!(send(&mut c, 6), Handed::Put);
        assert_eq!(
            c.send(vec![7; UNANSWERED + 1]),
            Ok(Handed::Queued),
            "too large to put here"
        );
        sent.extend(std::iter::repeat_n(7, UNANSWERED + 1));
        c.finish();
        assert_eq!(*got.lock().expect("got"), sent);
        assert_eq!(c.dropped(), 0);
        assert_eq!(c.put_here(), 5, "0 to 3 and 6");
        assert!(
            (7..=8).contains(&c.put()),
            "{} puts: 4 to 5 in one or two",
            c.put()
        );
    }

    /// While a bundle handed over is still queued, the next is handed over too, even with the
    /// peer heard from, so that it cannot overtake it.
    #[test]
    fn a_bundle_never_overtakes_one_handed_over() {
        let (session, _got, _sub) = session_and_sink();
        let mut c = courier(&session, Heard::new(2));
        c.finish();
        let (tx, _held) = sync_channel::<Vec<u8>>(QUEUE);
        c.queue = Some(tx);
        assert_eq!(c.hand(vec![1]), Ok(Handed::Queued));
        assert_eq!(c.send(vec![2]), Ok(Handed::Queued));
        assert_eq!(c.pending.load(Ordering::Acquire), 2);
    }

    #[test]
    fn a_courier_puts_every_bundle_in_order_and_then_ends() {
        let (session, got, _sub) = session_and_sink();
        let mut c = courier(&session, Heard::new(2));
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
        let mut c = courier(&session, Heard::new(2));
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
        let (first, n) = coalesce(vec![0; 1], &rx, &mut carry);
        assert_eq!(n, 4);
        assert_eq!(first.len(), 1 + 10 + 20 + big);
        assert_eq!((first[0], first[1], first[11], first[31]), (0, 1, 2, 3));
        let (next, n) = coalesce(
            carry.take().expect("the one that did not fit"),
            &rx,
            &mut carry,
        );
        assert_eq!(n, 2);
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

    /// A courier's stall is the put under way on its thread, read from the time it started: a
    /// put started STALLED_AFTER ago is one, none under way is none, and a stalled courier is
    /// not waited for when it finishes.
    #[test]
    fn a_courier_is_stalled_while_its_put_has_waited_stalled_after() {
        let (session, _got, _sub) = session_and_sink();
        let mut c = courier(&session, Heard::new(2));
        assert!(!c.stalled(), "no put under way");
        let waited = STALLED_AFTER.as_nanos() as u64 + 1_000_000;
        c.busy_since
            .store(monotonic_ns() - waited, Ordering::Relaxed);
        assert!(c.stalled());
        c.finish();
        assert!(
            c.thread.is_some(),
            "a stalled courier is left to end with the process"
        );
        c.busy_since.store(0, Ordering::Relaxed);
        c.finish();
        assert!(c.thread.is_none());
    }

    /// UNANSWERED is what a put on the agent's thread may carry with no answer: at least two
    /// frames' bundles to a shelf of four followers (about 3.3 KB each, so that lockstep never
    /// falls back to the courier), and no more than a TCP connection on this machine takes
    /// while its peer reads nothing (measured here on loopback, the peer never reading).
    #[test]
    fn unanswered_holds_two_frames_and_fits_in_what_the_kernel_takes_unread() {
        use std::io::Write;
        let (session, _got, _sub) = session_and_sink();
        let mut c = courier(&session, Heard::new(2));
        for frame in 0..2 {
            let sent = c.send(vec![0; FRAME_TO_A_SHELF]);
            assert_eq!(sent, Ok(Handed::Put), "frame {frame}");
        }
        let listener = std::net::TcpListener::bind("127.0.0.1:0").expect("listener");
        let mut to =
            std::net::TcpStream::connect(listener.local_addr().expect("addr")).expect("connect");
        let (_unread, _) = listener.accept().expect("accept");
        to.set_nonblocking(true).expect("non-blocking");
        let mut taken = 0;
        loop {
            match to.write(&[0; 1024]) {
                Ok(n) => taken += n,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => break,
                Err(e) => panic!("writing to a peer that does not read: {e}"),
            }
            assert!(taken < 1 << 30, "the kernel took a GiB unread");
        }
        assert!(taken >= UNANSWERED, "{taken} bytes taken unread");
    }

    /// Dropped without `finish`, a courier still puts what it was handed before it goes.
    #[test]
    fn a_dropped_courier_puts_what_it_was_handed_first() {
        let (session, got, _sub) = session_and_sink();
        {
            let mut c = courier(&session, Heard::new(2));
            for k in 0..20u8 {
                assert_eq!(c.hand(vec![k; 1000]), Ok(Handed::Queued));
            }
        }
        let want: Vec<u8> = (0..20u8).flat_map(|k| [k; 1000]).collect();
        assert_eq!(*got.lock().expect("got"), want);
    }

    /// A courier that fell behind catches up in few puts: ten frames' bundles to a shelf go in
    /// one, and no put comes near the low-latency transport's 64 KiB, over which it closes the
    /// link.
    #[test]
    fn a_courier_behind_catches_up_in_few_puts_each_under_the_transports_limit() {
        let (tx, rx) = sync_channel::<Vec<u8>>(QUEUE);
        for _ in 0..QUEUE - 1 {
            tx.try_send(vec![0; FRAME_TO_A_SHELF]).expect("room");
        }
        let (mut carry, mut puts, mut bundles) = (Some(vec![0; FRAME_TO_A_SHELF]), 0, 0);
        while let Some(first) = carry.take() {
            let (put, n) = coalesce(first, &rx, &mut carry);
            assert!(n >= 10 || carry.is_none(), "put {puts}: {n} bundles");
            assert!(put.len() <= 56 * 1024, "put {puts}: {} bytes", put.len());
            (puts, bundles) = (puts + 1, bundles + n);
        }
        assert_eq!(bundles, QUEUE);
        assert!(puts <= QUEUE.div_ceil(10), "{puts} puts");
    }

    /// "Up to" the limit: a bundle that fills a put to exactly COALESCE_UP_TO goes with it.
    #[test]
    fn a_put_may_fill_to_the_limit_exactly() {
        let (tx, rx) = sync_channel::<Vec<u8>>(QUEUE);
        tx.try_send(vec![1; 100]).expect("room");
        tx.try_send(vec![2; 1]).expect("room");
        let mut carry = None;
        let (put, n) = coalesce(vec![0; COALESCE_UP_TO - 100], &rx, &mut carry);
        assert_eq!((put.len(), n), (COALESCE_UP_TO, 2));
        assert_eq!(carry, Some(vec![2]));
    }
}
