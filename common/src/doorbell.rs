//! The doorbell: one wake-up path into each process, shared by all of its inputs.
//!
//! A process that waits for several inputs used to sit on an iceoryx2 WaitSet with one listener
//! per input, and every notification was a Unix datagram (`sendto` on one side, `epoll_wait` and
//! `recvfrom` on the other). Measured on this project's 2-vCPU machines, the wake-up, not the
//! copy, is what a frame costs. A doorbell is a futex in shared memory: ringing it is a few
//! atomic operations, and a `FUTEX_WAKE` only when its owner sleeps *and* has asked to be woken
//! by this ring. Every ring names its source (a bit per source), so the owner knows which inputs
//! to read.
//!
//! The owner can ask to sleep until `n` counted rings have come (`Doorbell::wait`): the lockstep
//! plant waiting for N answers is woken once, by the last, instead of N times. Urgent rings (the
//! station, a signal, the tracker's "no frame") wake it whatever the count. Waits take an
//! absolute CLOCK_MONOTONIC deadline with nanosecond resolution (`FUTEX_WAIT_BITSET`), which is
//! what the realtime plant's tick needs.
//!
//! The bell's state lives in an iceoryx2-cal dynamic storage (POSIX shared memory named with the
//! run's prefix, so the run's clean-up removes it with everything else). The owner creates it or
//! adopts the one a dead predecessor left, so that ringers keep their mapping across a restart;
//! an owner that exits cleanly marks the bell closed, and ringers then open the new one.

use iceoryx2::prelude::{SemanticString, ZeroCopySend};
use iceoryx2_bb_concurrency::atomic::{AtomicU32, AtomicU64};
use iceoryx2_cal::dynamic_storage::posix_shared_memory::Storage;
use iceoryx2_cal::dynamic_storage::{
    DynamicStorage, DynamicStorageBuilder, DynamicStorageOpenError,
};
use iceoryx2_cal::named_concept::{NamedConceptBuilder, NamedConceptConfiguration};
use std::cell::RefCell;
use std::sync::atomic::{AtomicPtr, Ordering::SeqCst};
use std::time::{Duration, Instant};

/// Distinct sources a bell tells apart; a source id at or above it rings `OVERFLOW`, which tells
/// the owner to look at every input.
pub const SOURCES: usize = 64 * WORDS;
const WORDS: usize = 64;
pub const OVERFLOW: usize = SOURCES - 1;

/// `wake_at` of an owner that is not waiting: no counted ring wakes it.
const NOT_WAITING: u32 = u32::MAX;

#[derive(Debug, ZeroCopySend)]
#[repr(C)]
pub struct BellState {
    /// The futex word: bumped whenever a ring must wake the sleeping owner.
    seq: AtomicU32,
    /// How many counted rings wake the owner (`NOT_WAITING` while it is awake).
    wake_at: AtomicU32,
    /// Counted rings since the owner last took them.
    count: AtomicU32,
    /// Set by an urgent ring; wakes the owner whatever the count.
    urgent: AtomicU32,
    /// 1 once the owner has gone for good (clean exit): ringers open the bell again.
    closed: AtomicU32,
    /// Pid of the owner, 0 before one has adopted the bell.
    owner: AtomicU32,
    /// Rings and futex wakes, for the run's report.
    rings: AtomicU64,
    wakes: AtomicU64,
    /// Bit w: word w of `bits` may hold rings.
    summary: AtomicU64,
    bits: [AtomicU64; WORDS],
}

impl BellState {
    fn ring(&self, source: usize, urgent: bool) -> bool {
        let s = source.min(OVERFLOW);
        let (w, b) = (s / 64, s % 64);
        self.bits[w].fetch_or(1 << b, SeqCst);
        self.summary.fetch_or(1 << w, SeqCst);
        self.rings.fetch_add(1, SeqCst);
        let wake = if urgent {
            self.urgent.store(1, SeqCst);
            self.wake_at.load(SeqCst) != NOT_WAITING
        } else {
            let n = self.count.fetch_add(1, SeqCst).wrapping_add(1);
            n >= self.wake_at.load(SeqCst)
        };
        if wake {
            // The owner may be between its last check and its futex wait: bumping the word
            // makes that wait return at once.
            self.seq.fetch_add(1, SeqCst);
            self.wakes.fetch_add(1, SeqCst);
            futex_wake(&self.seq);
        }
        wake
    }

    fn due(&self, wake_at: u32) -> bool {
        self.urgent.load(SeqCst) != 0 || self.count.load(SeqCst) >= wake_at
    }

    /// Takes every ring so far into `into`.
    fn take(&self, into: &mut Rang) {
        self.count.store(0, SeqCst);
        into.urgent |= self.urgent.swap(0, SeqCst) != 0;
        let mut summary = self.summary.swap(0, SeqCst);
        while summary != 0 {
            let w = summary.trailing_zeros() as usize;
            summary &= summary - 1;
            into.words[w] |= self.bits[w].swap(0, SeqCst);
        }
    }
}

/// The sources that rang since the owner last looked.
#[derive(Clone)]
pub struct Rang {
    words: [u64; WORDS],
    /// An urgent ring came.
    pub urgent: bool,
}

impl Default for Rang {
    fn default() -> Self {
        Self {
            words: [0; WORDS],
            urgent: false,
        }
    }
}

impl std::fmt::Debug for Rang {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Rang")
            .field("sources", &self.sources().collect::<Vec<_>>())
            .field("urgent", &self.urgent)
            .finish()
    }
}

impl Rang {
    /// Did `source` ring? (Also true when it overflowed onto `OVERFLOW`.)
    pub fn has(&self, source: usize) -> bool {
        let s = source.min(OVERFLOW);
        self.words[s / 64] & (1 << (s % 64)) != 0
            || (source >= OVERFLOW && self.words[OVERFLOW / 64] & (1 << (OVERFLOW % 64)) != 0)
    }

    pub fn set(&mut self, source: usize) {
        let s = source.min(OVERFLOW);
        self.words[s / 64] |= 1 << (s % 64);
    }

    /// Forgets `source` (once its input has been read).
    pub fn clear(&mut self, source: usize) {
        let s = source.min(OVERFLOW);
        self.words[s / 64] &= !(1 << (s % 64));
    }

    pub fn clear_all(&mut self) {
        *self = Rang::default();
    }

    /// True when `source` rang; forgets it.
    pub fn take(&mut self, source: usize) -> bool {
        let had = self.has(source);
        self.clear(source);
        had
    }

    pub fn is_empty(&self) -> bool {
        !self.urgent && self.words.iter().all(|w| *w == 0)
    }

    pub fn sources(&self) -> impl Iterator<Item = usize> + '_ {
        self.words.iter().enumerate().flat_map(|(w, bits)| {
            (0..64)
                .filter(move |b| bits & (1 << b) != 0)
                .map(move |b| w * 64 + b)
        })
    }
}

#[derive(Debug, thiserror::Error)]
pub enum DoorbellError {
    #[error("doorbell name {0:?} is not a valid file name")]
    Name(String),
    #[error("creating or adopting doorbell {name}: {source:?}")]
    Create {
        name: String,
        source: iceoryx2_cal::dynamic_storage::DynamicStorageOpenOrCreateError,
    },
    #[error("opening doorbell {name}: {source:?}")]
    Open {
        name: String,
        source: DynamicStorageOpenError,
    },
    #[error("waiting on doorbell {name}: {source}")]
    Wait {
        name: String,
        source: std::io::Error,
    },
}

/// Where a run's doorbells live: its iceoryx2 prefix, so the run's clean-up finds them.
#[derive(Debug, Clone)]
pub struct BellConfig {
    storage: <Storage<BellState> as iceoryx2_cal::named_concept::NamedConceptMgmt>::Configuration,
}

impl BellConfig {
    pub fn new(prefix: &iceoryx2::prelude::FileName) -> Self {
        let storage = Default::default();
        let storage = NamedConceptConfiguration::prefix(storage, prefix);
        let suffix = iceoryx2::prelude::FileName::new(b".bell").expect("a valid suffix");
        Self {
            storage: NamedConceptConfiguration::suffix(storage, &suffix),
        }
    }

    pub fn of(config: &iceoryx2::config::Config) -> Self {
        Self::new(&config.global.prefix)
    }
}

fn file_name(name: &str) -> Result<iceoryx2::prelude::FileName, DoorbellError> {
    iceoryx2::prelude::FileName::new(name.as_bytes()).map_err(|_| DoorbellError::Name(name.into()))
}

fn builder<'b>(
    cfg: &BellConfig,
    name: &str,
) -> Result<<Storage<BellState> as DynamicStorage<BellState>>::Builder<'b>, DoorbellError> {
    Ok(
        <Storage<BellState> as DynamicStorage<BellState>>::Builder::new(&file_name(name)?)
            .config(&cfg.storage)
            .has_ownership(false)
            // Another process may be between creating and initialising it.
            .timeout(OPEN_TIMEOUT)
            .initializer(|state, _| {
                state.write(BellState {
                    seq: AtomicU32::new(0),
                    wake_at: AtomicU32::new(NOT_WAITING),
                    count: AtomicU32::new(0),
                    urgent: AtomicU32::new(0),
                    closed: AtomicU32::new(0),
                    owner: AtomicU32::new(0),
                    rings: AtomicU64::new(0),
                    wakes: AtomicU64::new(0),
                    summary: AtomicU64::new(0),
                    bits: std::array::from_fn(|_| AtomicU64::new(0)),
                });
                true
            }),
    )
}

/// The owner's side: the one process that sleeps on this bell.
#[derive(Debug)]
pub struct Doorbell {
    /// Keeps the mapping (and, as owner, removes the bell when dropped).
    _storage: Storage<BellState>,
    /// `storage.get()`, looked up once: it lives as long as `storage`.
    state: *const BellState,
    name: String,
}

/// The bell a signal handler rings (the process's own), or null.
static OWN_BELL: AtomicPtr<BellState> = AtomicPtr::new(std::ptr::null_mut());

/// How a wait ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Woke {
    /// Enough counted rings, or an urgent one.
    Rung,
    /// The deadline passed first.
    TimedOut,
}

impl Doorbell {
    /// Creates the bell `name`, or adopts the one a predecessor of this process left (a ringer
    /// may also have created it first). Rings sent before this call are kept.
    pub fn create(cfg: &BellConfig, name: &str) -> Result<Self, DoorbellError> {
        let storage =
            builder(cfg, name)?
                .open_or_create()
                .map_err(|source| DoorbellError::Create {
                    name: name.into(),
                    source,
                })?;
        storage.acquire_ownership();
        let s = storage.get();
        s.wake_at.store(NOT_WAITING, SeqCst);
        s.closed.store(0, SeqCst);
        s.owner.store(std::process::id(), SeqCst);
        let state = s as *const BellState;
        Ok(Self {
            _storage: storage,
            state,
            name: name.into(),
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    fn state(&self) -> &BellState {
        // SAFETY: `state` points into `storage`'s mapping, which lives as long as self.
        unsafe { &*self.state }
    }

    /// Makes this the bell that `ring_own_bell` (the signal handlers) rings.
    pub fn answer_signals(&self) {
        OWN_BELL.store(self.state() as *const _ as *mut _, SeqCst);
    }

    /// Takes the rings so far without waiting.
    pub fn take(&self, into: &mut Rang) {
        self.state().take(into);
    }

    /// Sleeps until `wake_at` counted rings have come since the last take (at least one), an
    /// urgent ring comes, or `deadline` (CLOCK_MONOTONIC ns) passes; then takes the rings into
    /// `into`. `spin` bounds a polling phase before the sleep (zero: none).
    pub fn wait(
        &self,
        wake_at: u32,
        deadline: Option<u64>,
        spin: Duration,
        into: &mut Rang,
    ) -> Result<Woke, DoorbellError> {
        let s = self.state();
        let wake_at = wake_at.clamp(1, NOT_WAITING - 1);
        if !spin.is_zero() && !s.due(wake_at) {
            let until = Instant::now() + spin;
            while !s.due(wake_at) && Instant::now() < until {
                std::hint::spin_loop();
            }
        }
        let woke = loop {
            if s.due(wake_at) {
                break Woke::Rung;
            }
            if deadline.is_some_and(|d| crate::messages::monotonic_ns() >= d) {
                break Woke::TimedOut;
            }
            s.wake_at.store(wake_at, SeqCst);
            let seq = s.seq.load(SeqCst);
            if s.due(wake_at) {
                break Woke::Rung;
            }
            let r = futex_wait(&s.seq, seq, deadline);
            s.wake_at.store(NOT_WAITING, SeqCst);
            match r {
                Ok(()) => {}
                Err(e) if e.raw_os_error() == Some(libc::EINTR) => {
                    // A signal: its handler rang the bell if it matters.
                }
                Err(e) if e.raw_os_error() == Some(libc::EAGAIN) => {}
                Err(e) if e.raw_os_error() == Some(libc::ETIMEDOUT) => {}
                Err(source) => {
                    return Err(DoorbellError::Wait {
                        name: self.name.clone(),
                        source,
                    })
                }
            }
        };
        s.wake_at.store(NOT_WAITING, SeqCst);
        s.take(into);
        Ok(woke)
    }

    /// Rings and futex wakes since the bell was created (all owners).
    pub fn counters(&self) -> (u64, u64) {
        (
            self.state().rings.load(SeqCst),
            self.state().wakes.load(SeqCst),
        )
    }
}

impl Drop for Doorbell {
    fn drop(&mut self) {
        let me = self.state() as *const _ as *mut BellState;
        let _ = OWN_BELL.compare_exchange(me, std::ptr::null_mut(), SeqCst, SeqCst);
        // Ringers holding this mapping open the next owner's bell instead of ringing into the
        // removed one.
        self.state().closed.store(1, SeqCst);
    }
}

/// Rings the process's own bell from a signal handler: atomic operations and one futex
/// syscall, all async-signal-safe.
pub fn ring_own_bell(source: usize) {
    let p = OWN_BELL.load(SeqCst);
    if !p.is_null() {
        // SAFETY: OWN_BELL points into the owner's live mapping; the owner clears it before
        // the mapping goes.
        unsafe { (*p).ring(source, true) };
    }
}

/// A ringer's side: a handle on another process's bell.
#[derive(Debug)]
pub struct Bell {
    cfg: BellConfig,
    name: String,
    storage: RefCell<Storage<BellState>>,
    /// `storage.get()`, looked up again whenever `storage` is replaced.
    state: std::cell::Cell<*const BellState>,
    /// A closed bell is opened again at most this often.
    retry_at: std::cell::Cell<Option<Instant>>,
}

const REOPEN_EVERY: Duration = Duration::from_millis(20);

/// How long opening a bell waits for the process creating it to finish.
const OPEN_TIMEOUT: Duration = Duration::from_secs(5);

impl Bell {
    /// Opens the bell `name`, creating it (without owning it) when its owner has not yet.
    pub fn open(cfg: &BellConfig, name: &str) -> Result<Self, DoorbellError> {
        let storage =
            builder(cfg, name)?
                .open_or_create()
                .map_err(|source| DoorbellError::Create {
                    name: name.into(),
                    source,
                })?;
        let state = std::cell::Cell::new(storage.get() as *const BellState);
        Ok(Self {
            cfg: cfg.clone(),
            name: name.into(),
            storage: RefCell::new(storage),
            state,
            retry_at: Default::default(),
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    /// A counted ring: wakes the owner when it is the `wake_at`-th since the owner looked.
    pub fn ring(&self, source: usize) {
        self.ring_as(source, false);
    }

    /// Wakes the owner whatever the count.
    pub fn ring_urgent(&self, source: usize) {
        self.ring_as(source, true);
    }

    fn state(&self) -> &BellState {
        // SAFETY: `state` points into the mapping `storage` holds; both change together.
        unsafe { &*self.state.get() }
    }

    fn ring_as(&self, source: usize, urgent: bool) {
        if self.state().closed.load(SeqCst) != 0 {
            self.reopen();
        }
        self.state().ring(source, urgent);
    }

    /// The owner left cleanly and removed the bell: use its successor's, if there is one yet.
    fn reopen(&self) {
        let now = Instant::now();
        if self.retry_at.get().is_some_and(|t| now < t) {
            return;
        }
        self.retry_at.set(Some(now + REOPEN_EVERY));
        let opened = builder(&self.cfg, &self.name).and_then(|b| {
            b.open(iceoryx2_bb_posix::file::AccessMode::ReadWrite)
                .map_err(|source| DoorbellError::Open {
                    name: self.name.clone(),
                    source,
                })
        });
        if let Ok(s) = opened {
            if s.get().closed.load(SeqCst) == 0 {
                self.state.set(s.get() as *const BellState);
                *self.storage.borrow_mut() = s;
            }
        }
    }

    /// The pid of the bell's owner, 0 before it has one.
    pub fn owner(&self) -> u32 {
        self.state().owner.load(SeqCst)
    }
}

fn futex_wake(word: &AtomicU32) {
    // SAFETY: the futex word is a live, aligned u32 in shared memory; FUTEX_WAKE only reads it.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAKE,
            1,
            std::ptr::null::<libc::timespec>(),
            std::ptr::null::<u32>(),
            0,
        );
    }
}

/// Sleeps while `*word == expected`, until `deadline` (CLOCK_MONOTONIC ns) when given.
fn futex_wait(word: &AtomicU32, expected: u32, deadline: Option<u64>) -> std::io::Result<()> {
    let ts = deadline.map(|d| libc::timespec {
        tv_sec: (d / 1_000_000_000) as libc::time_t,
        tv_nsec: (d % 1_000_000_000) as libc::c_long,
    });
    let ts_ptr = ts
        .as_ref()
        .map_or(std::ptr::null(), |t| t as *const libc::timespec);
    // SAFETY: the word is a live, aligned u32 in shared memory and the timespec outlives the
    // call. FUTEX_WAIT_BITSET takes an absolute CLOCK_MONOTONIC time (no FUTEX_CLOCK_REALTIME).
    let r = unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            libc::FUTEX_WAIT_BITSET,
            expected,
            ts_ptr,
            std::ptr::null::<u32>(),
            libc::FUTEX_BITSET_MATCH_ANY,
        )
    };
    if r == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::monotonic_ns;

    fn cfg(tag: &str) -> BellConfig {
        let prefix = format!("rltest{}{tag}_", std::process::id());
        BellConfig::new(&iceoryx2::prelude::FileName::new(prefix.as_bytes()).expect("prefix"))
    }

    #[test]
    fn a_counted_wait_wakes_on_the_last_ring_and_names_every_source() {
        let c = cfg("a");
        let owner = Doorbell::create(&c, "plant").expect("create");
        let c2 = c.clone();
        let t = std::thread::spawn(move || {
            let ringer = Bell::open(&c2, "plant").expect("open");
            for s in [20, 21, 22] {
                std::thread::sleep(Duration::from_millis(5));
                ringer.ring(s);
            }
        });
        let mut rang = Rang::default();
        let woke = owner
            .wait(
                3,
                Some(monotonic_ns() + 5_000_000_000),
                Duration::ZERO,
                &mut rang,
            )
            .expect("wait");
        t.join().expect("ringer");
        assert_eq!(woke, Woke::Rung);
        assert_eq!(rang.sources().collect::<Vec<_>>(), vec![20, 21, 22]);
        let (rings, wakes) = owner.counters();
        assert_eq!(rings, 3);
        assert!(wakes <= 1, "woken {wakes} times for three rings");
    }

    #[test]
    fn an_urgent_ring_wakes_whatever_the_count() {
        let c = cfg("b");
        let owner = Doorbell::create(&c, "plant").expect("create");
        let c2 = c.clone();
        let t = std::thread::spawn(move || {
            let ringer = Bell::open(&c2, "plant").expect("open");
            std::thread::sleep(Duration::from_millis(5));
            ringer.ring(7);
            ringer.ring_urgent(1);
        });
        let mut rang = Rang::default();
        let woke = owner
            .wait(
                100,
                Some(monotonic_ns() + 5_000_000_000),
                Duration::ZERO,
                &mut rang,
            )
            .expect("wait");
        t.join().expect("ringer");
        assert_eq!(woke, Woke::Rung);
        assert!(rang.urgent && rang.has(1) && rang.has(7) && !rang.has(2));
    }

    #[test]
    fn a_deadline_ends_the_wait_on_time_and_rings_before_it_are_kept() {
        let c = cfg("c");
        let ringer = Bell::open(&c, "tracker").expect("a ringer may come first");
        ringer.ring(3);
        let owner = Doorbell::create(&c, "tracker").expect("adopt");
        let mut rang = Rang::default();
        let start = monotonic_ns();
        let woke = owner
            .wait(2, Some(start + 20_000_000), Duration::ZERO, &mut rang)
            .expect("wait");
        let waited = monotonic_ns() - start;
        assert_eq!(woke, Woke::TimedOut);
        assert!(rang.has(3), "the early ring is kept: {rang:?}");
        assert!(waited >= 20_000_000, "woke {waited} ns after the start");
    }

    #[test]
    fn a_restarted_owner_adopts_the_bell_its_ringers_hold() {
        let c = cfg("d");
        let first = Doorbell::create(&c, "f1").expect("create");
        let ringer = Bell::open(&c, "f1").expect("open");
        // A SIGKILLed owner leaves its bell behind: forget it without the clean-exit mark.
        std::mem::forget(first);
        let second = Doorbell::create(&c, "f1").expect("adopt");
        ringer.ring(5);
        let mut rang = Rang::default();
        second.take(&mut rang);
        assert!(rang.has(5));
        // A clean exit marks the bell closed; the ringer finds the successor's.
        drop(second);
        let third = Doorbell::create(&c, "f1").expect("again");
        ringer.ring(6);
        let mut rang = Rang::default();
        third.take(&mut rang);
        assert!(rang.has(6), "{rang:?}");
    }

    #[test]
    fn sources_beyond_the_capacity_ring_the_overflow_bit() {
        let c = cfg("e");
        let owner = Doorbell::create(&c, "p").expect("create");
        let ringer = Bell::open(&c, "p").expect("open");
        ringer.ring(SOURCES + 10);
        let mut rang = Rang::default();
        owner.take(&mut rang);
        assert!(rang.has(OVERFLOW) && rang.has(SOURCES + 99));
    }
}
