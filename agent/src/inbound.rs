//! What the agent receives: each peer host's bundles, split, each message checked by the opener
//! of its route and published on this host's service, each ring delivered to its process, in the
//! order they were sent. It runs in Zenoh's receive callback, so that a message costs no
//! hand-over to another thread (measured: that hand-over was a wake-up per bundle on the path).

use crate::control::Cuts;
use crate::courier::Heard;
use crate::links::{self, Hosts, RingTo, Route, Slot};
use bridge::wire::next_in_bundle;
use bridge::{Count, Counters};
use common::ipc;
use common::messages::RingNote;
use common::process::{RunContext, RunError};
use common::report::BridgeLink;
use common::scenario::FleetScenario;
use common::wake::{self, Ringer, WakeCtx};
use std::collections::HashMap;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};

/// What comes from one peer host.
struct Origin {
    slots: HashMap<Route, Slot>,
    /// Bundles or messages that could not be framed or routed.
    unrouted: Counters,
}

/// The receiving half of an agent: its own iceoryx2 node, the deliveries per peer, and the
/// doorbells it rings.
pub struct Inbound {
    node: iceoryx2::node::Node<ipc::Svc>,
    s: FleetScenario,
    here: usize,
    origins: HashMap<usize, Origin>,
    wake: WakeCtx,
    bells: HashMap<String, Ringer>,
    /// Woken when delivering fails, so that the agent stops, and when a ring is to go on.
    agent: Ringer,
    /// The first host's: rings from one host for a process of another, for this agent to send
    /// on (`agent/rings`).
    onward: Option<iceoryx2::port::publisher::Publisher<ipc::Svc, RingNote, ()>>,
    onward_pending: bool,
    failed: Option<RunError>,
}

/// The inbound half, owned by whichever Zenoh callback runs.
///
/// The iceoryx2 node and every port and doorbell opened from it are single-threaded (`ipc::Svc`
/// counts references without atomics), so they are not `Send`. They are all created together,
/// kept together in one `Inbound` and only ever touched under this mutex, one thread at a time;
/// nothing of them is shared outside it. That is what `Send` requires of them.
pub struct Shared {
    cell: Mutex<Option<Exclusive>>,
    pub failed: AtomicBool,
    cuts: Arc<Cuts>,
    heard: Arc<Heard>,
}

struct Exclusive(Inbound);

// SAFETY: see `Shared`: an `Inbound` and everything that shares its reference counts move
// between threads only as a whole, and are used by one thread at a time under the mutex.
unsafe impl Send for Exclusive {}

impl Inbound {
    pub fn open(run_dir: &Path, hosts: &Hosts, peers: &[usize]) -> Result<Self, RunError> {
        let rc = RunContext::open_on(run_dir, hosts.here)?;
        let crossings = bridge::route::crossings(&rc.scenario);
        let node = ipc::create_node(&rc.config, &format!("agent-{}-in", hosts.here_name()))?;
        let mut origins = HashMap::new();
        for &from in peers {
            let slots = links::slots_from(&crossings, hosts, from, &node, &rc.limits)?;
            let unrouted = Counters::default();
            origins.insert(from, Origin { slots, unrouted });
        }
        // The agent rings the processes of its own host only: every bell is opened `here`.
        let wake = rc.wake.clone();
        let agent = Ringer::open_here(&wake, &node, wake::AGENT)?;
        let onward = (hosts.here == 0)
            .then(|| common::services::relay().publisher(&node, &rc.limits))
            .transpose()?;
        Ok(Inbound {
            node,
            s: rc.scenario,
            here: hosts.here,
            origins,
            wake,
            bells: HashMap::new(),
            agent,
            onward,
            onward_pending: false,
            failed: None,
        })
    }

    /// Delivers one bundle from host `from`. A failure is kept and wakes the agent.
    fn on_bundle(&mut self, from: usize, bytes: &[u8]) -> bool {
        if self.failed.is_some() {
            return false;
        }
        match self
            .unbundle(from, bytes)
            .and_then(|()| self.wake_for_onward())
        {
            Ok(()) => true,
            Err(e) => {
                self.failed = Some(e);
                let _ = self.agent.ring_urgent(wake::source::SIGNAL);
                false
            }
        }
    }

    /// Every message of one bundle in order. A message that cannot be framed ends the bundle
    /// (what follows it cannot be found); one without a route is counted and skipped.
    fn unbundle(&mut self, from: usize, mut bytes: &[u8]) -> Result<(), RunError> {
        let Some(origin) = self.origins.get_mut(&from) else {
            return Ok(());
        };
        while !bytes.is_empty() {
            let (header, len) = match next_in_bundle(bytes) {
                Ok(x) => x,
                Err(e) => {
                    tracing::debug!(error = %e, "a bundle that cannot be framed; its rest is dropped");
                    origin.unrouted.count(e.dropped());
                    return Ok(());
                }
            };
            let (msg, rest) = bytes.split_at(len);
            bytes = rest;
            match links::route_of(&header, msg).and_then(|r| origin.slots.get_mut(&r)) {
                Some(Slot::Service(d)) => {
                    d.deliver(msg)?;
                }
                Some(Slot::Rings { opener, counters }) => {
                    let at = (self.here, from);
                    match open_ring(opener, counters, msg, &self.s, at) {
                        Some((RingTo::Here(target), note)) => {
                            ring(&mut self.bells, (&self.wake, &self.node), &target, &note)?;
                        }
                        Some((RingTo::Onward, note)) => {
                            send_on(self.onward.as_ref(), &note)?;
                            self.onward_pending = true;
                        }
                        None => {}
                    }
                }
                None => origin.unrouted.dropped_unknown_robot += 1,
            }
        }
        Ok(())
    }

    /// Wakes this agent's sending side once per bundle that had rings to send on.
    fn wake_for_onward(&mut self) -> Result<(), RunError> {
        if std::mem::take(&mut self.onward_pending) {
            self.agent.ring(wake::source::RELAY)?;
        }
        Ok(())
    }

    /// What each inbound link delivered and refused.
    pub fn report(&self, hosts: &Hosts) -> Vec<BridgeLink> {
        let mut out = vec![];
        for (from, o) in &self.origins {
            let peer = hosts.names[*from].as_str();
            for (route, slot) in &o.slots {
                let (service, counters) = match (route, slot) {
                    (Route::Service(svc), Slot::Service(d)) => (svc.name(), d.counters()),
                    (_, Slot::Rings { counters, .. }) => (ipc::names::RELAY.to_string(), *counters),
                    (Route::Ring, Slot::Service(d)) => {
                        (ipc::names::RELAY.to_string(), d.counters())
                    }
                };
                out.push(BridgeLink::of(service, "in", peer, counters));
            }
            out.push(BridgeLink::of("bundle".into(), "in", peer, o.unrouted));
        }
        out.sort_by(|a, b| (&a.peer, &a.service).cmp(&(&b.peer, &b.service)));
        out
    }
}

impl Shared {
    pub fn new(inbound: Inbound, (cuts, heard): (Arc<Cuts>, Arc<Heard>)) -> Arc<Self> {
        Arc::new(Shared {
            cell: Mutex::new(Some(Exclusive(inbound))),
            failed: AtomicBool::new(false),
            cuts,
            heard,
        })
    }

    /// Zenoh's callback for a bundle from host `from`.
    pub fn on_bundle(&self, from: usize, bytes: &[u8]) {
        let Ok(mut cell) = self.cell.lock() else {
            return;
        };
        if let Some(Exclusive(inbound)) = cell.as_mut() {
            if self.cuts.is_cut(from) {
                inbound.count_cut(from);
                return;
            }
            self.heard.note(from);
            if !inbound.on_bundle(from, bytes) {
                self.failed.store(true, Ordering::SeqCst);
            }
        }
    }

    /// Takes the inbound half back once no callback can run any more.
    pub fn take(&self) -> Option<Inbound> {
        let mut cell = self.cell.lock().ok()?;
        cell.take().map(|Exclusive(i)| i)
    }
}

impl Inbound {
    /// A bundle from a host whose link is cut: dropped whole.
    fn count_cut(&mut self, from: usize) {
        if let Some(o) = self.origins.get_mut(&from) {
            o.unrouted.dropped_cut += 1;
        }
    }

    /// The error that stopped delivery, if one did.
    pub fn take_failure(&mut self) -> Option<RunError> {
        self.failed.take()
    }
}

fn open_ring(
    opener: &bridge::Opener,
    counters: &mut Counters,
    msg: &[u8],
    s: &FleetScenario,
    at: (usize, usize),
) -> Option<(RingTo, RingNote)> {
    let note: RingNote = match opener.open(msg) {
        Ok(n) => n,
        Err(e) => {
            tracing::debug!(error = %e, "bridged ring dropped");
            counters.count(e.dropped());
            return None;
        }
    };
    let Some(target) = links::ring_target(&note, s, at) else {
        counters.dropped_unknown_robot += 1;
        return None;
    };
    counters.forwarded += 1;
    Some((target, note))
}

/// Hands a ring for a third host to this agent's sending side, as a process of this host would;
/// what it wakes for has been delivered here already, so it goes on in the same bundle.
fn send_on(
    onward: Option<&iceoryx2::port::publisher::Publisher<ipc::Svc, RingNote, ()>>,
    note: &RingNote,
) -> Result<(), RunError> {
    let Some(onward) = onward else {
        return Ok(());
    };
    ipc::ctx(onward.send_copy(*note), || {
        format!("agent: sending a ring on, on {}", ipc::names::RELAY)
    })?;
    Ok(())
}

fn ring(
    bells: &mut HashMap<String, Ringer>,
    (wake, node): (&WakeCtx, &iceoryx2::node::Node<ipc::Svc>),
    target: &str,
    note: &RingNote,
) -> Result<(), RunError> {
    if !bells.contains_key(target) {
        bells.insert(target.to_string(), Ringer::open_here(wake, node, target)?);
    }
    if let Some(bell) = bells.get(target) {
        if note.urgent == 1 {
            bell.ring_urgent(note.source as usize)?;
        } else {
            bell.ring(note.source as usize)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::{hosts, RunFolder};
    use bridge::route::Service;
    use common::id::ProcessId;
    use common::messages::{monotonic_ns, Command};
    use common::wake::source;

    const SHELF_A: usize = 1;

    fn command(robot: u32, seq: u64) -> Command {
        Command {
            robot,
            seq,
            ..bytemuck::Zeroable::zeroed()
        }
    }

    fn ring_for(p: ProcessId, from_robot: usize) -> RingNote {
        RingNote {
            target: p.member_index() as u32,
            source: source::robot(from_robot) as u32,
            ..bytemuck::Zeroable::zeroed()
        }
    }

    /// What shelf-a seals for the first host, one message after another.
    #[derive(Default)]
    struct Bundle(Vec<u8>);

    impl Bundle {
        fn cmd(mut self, c: Command) -> Self {
            let route = Route::Service(Service::Cmd(c.robot as usize));
            let sealer = hosts(SHELF_A).sealer(0, route).expect("sealer");
            sealer.seal_into(&c, &mut self.0);
            self
        }
        fn ring(mut self, n: RingNote) -> Self {
            let sealer = hosts(SHELF_A).sealer(0, Route::Ring).expect("sealer");
            sealer.seal_into(&n, &mut self.0);
            self
        }
        fn raw(mut self, bytes: &[u8]) -> Self {
            self.0.extend_from_slice(bytes);
            self
        }
    }

    /// The first host's inbound half, from both shelves, with a node of the test's own.
    /// Fields drop in order: the node before its run folder's domain is removed.
    struct Base {
        node: iceoryx2::node::Node<ipc::Svc>,
        rc: RunContext,
        run: RunFolder,
    }

    impl Base {
        fn new() -> Self {
            let run = RunFolder::new();
            let rc = RunContext::open_on(&run.dir, 0).expect("run context");
            let node = ipc::create_node(run.config(), "inbound-test").expect("node");
            Base { node, rc, run }
        }
        fn inbound(&self) -> Inbound {
            Inbound::open(&self.run.dir, &hosts(0), &[1, 2]).expect("inbound")
        }
        fn reader(
            &self,
            robot: usize,
        ) -> iceoryx2::port::subscriber::Subscriber<ipc::Svc, Command, ()> {
            common::services::cmd(robot)
                .subscriber(&self.node, &self.rc.limits)
                .expect("reader")
        }
        /// Waits up to a second on `process`'s doorbell, for `wake_at` counted rings or an
        /// urgent one, for what `f` rings.
        fn rung_by(&self, process: &str, wake_at: u32, f: impl FnOnce()) -> common::doorbell::Rang {
            wake::with_waker(&self.rc.wake, &self.node, process, |w| {
                f();
                let mut rang = common::doorbell::Rang::default();
                w.wait(wake_at, Some(monotonic_ns() + 1_000_000_000), &mut rang)
                    .expect("wait");
                rang
            })
            .expect("doorbell")
        }
    }

    fn seqs(reader: &iceoryx2::port::subscriber::Subscriber<ipc::Svc, Command, ()>) -> Vec<u64> {
        let mut got = vec![];
        ipc::drain(reader, "a command", |c| got.push(c.seq)).expect("receive");
        got
    }

    /// What the inbound link of `service` from `peer` counted.
    fn counted(report: &[BridgeLink], service: &str, peer: &str) -> Counters {
        report
            .iter()
            .find(|l| l.service == service && l.peer == peer)
            .map(|l| l.counters)
            .unwrap_or_else(|| panic!("no link {service} from {peer} in {report:?}"))
    }

    #[test]
    fn a_bundle_is_delivered_in_order_and_its_ring_rung() {
        let base = Base::new();
        let mut inbound = base.inbound();
        let (one, two) = (base.reader(1), base.reader(2));
        let bundle = Bundle::default()
            .cmd(command(1, 1))
            .cmd(command(2, 1))
            .cmd(command(1, 2))
            .ring(ring_for(ProcessId::Plant, 2));
        let rang = base.rung_by(
            "plant",
            1,
            || assert!(inbound.on_bundle(SHELF_A, &bundle.0)),
        );
        assert!(rang.has(source::robot(2)) && !rang.urgent, "{rang:?}");
        assert_eq!((seqs(&one), seqs(&two)), (vec![1, 2], vec![1]));
        let report = inbound.report(&hosts(0));
        assert_eq!(counted(&report, "robot/1/cmd", "shelf-a").forwarded, 2);
        assert_eq!(counted(&report, "robot/2/cmd", "shelf-a").forwarded, 1);
        assert_eq!(counted(&report, ipc::names::RELAY, "shelf-a").forwarded, 1);
        let unrouted = counted(&report, "bundle", "shelf-a");
        assert_eq!(unrouted.dropped(), 0, "{unrouted:?}");
    }

    /// A message that cannot be framed ends its bundle: what came before it is delivered, what
    /// follows it is lost and the bundle counted; the next bundle is delivered again.
    #[test]
    fn what_cannot_be_framed_ends_its_bundle_and_the_next_is_delivered() {
        let base = Base::new();
        let mut inbound = base.inbound();
        let one = base.reader(1);
        let mut bad_magic = Bundle::default().cmd(command(2, 1)).0;
        bad_magic[0] ^= 0xff;
        let broken = Bundle::default()
            .cmd(command(1, 1))
            .raw(&bad_magic)
            .cmd(command(1, 2));
        assert!(inbound.on_bundle(SHELF_A, &broken.0));
        let short = Bundle::default().cmd(command(1, 3)).raw(&[0; 5]);
        assert!(inbound.on_bundle(SHELF_A, &short.0));
        assert!(inbound.on_bundle(SHELF_A, &Bundle::default().cmd(command(1, 4)).0));
        assert_eq!(seqs(&one), [1, 3, 4]);
        let report = inbound.report(&hosts(0));
        let unrouted = counted(&report, "bundle", "shelf-a");
        assert_eq!(
            (
                unrouted.dropped_version,
                unrouted.dropped_size,
                unrouted.dropped()
            ),
            (1, 1, 2),
            "{unrouted:?}"
        );
        assert_eq!(counted(&report, "robot/2/cmd", "shelf-a").forwarded, 0);
    }

    /// shelf-a may not write robot 3's commands (follower-3 runs at shelf-b), and may ring no
    /// process the fleet does not have; a bundle from a host that is no peer is ignored.
    #[test]
    fn what_has_no_route_from_its_sender_is_counted_and_not_delivered() {
        let base = Base::new();
        let mut inbound = base.inbound();
        let three = base.reader(3);
        let stranger = RingNote {
            target: 99,
            ..ring_for(ProcessId::Plant, 1)
        };
        let bundle = Bundle::default().cmd(command(3, 1)).ring(stranger);
        assert!(inbound.on_bundle(SHELF_A, &bundle.0));
        assert!(inbound.on_bundle(7, &Bundle::default().cmd(command(1, 1)).0));
        assert_eq!(seqs(&three), Vec::<u64>::new());
        let report = inbound.report(&hosts(0));
        let unrouted = counted(&report, "bundle", "shelf-a");
        assert_eq!(unrouted.dropped_unknown_robot, 1, "{unrouted:?}");
        let rings = counted(&report, ipc::names::RELAY, "shelf-a");
        assert_eq!((rings.forwarded, rings.dropped_unknown_robot), (0, 1));
        assert_eq!(counted(&report, "robot/3/cmd", "shelf-b").forwarded, 0);
    }

    /// At the first host, a ring from shelf-a for follower-3 (at shelf-b) goes on through this
    /// agent's sending side, which is woken for it once per bundle.
    #[test]
    fn a_ring_for_a_third_hosts_process_goes_on_and_wakes_the_agent() {
        let base = Base::new();
        let mut inbound = base.inbound();
        let onward = common::services::relay()
            .subscriber(&base.node, &base.rc.limits)
            .expect("relay reader");
        let note = ring_for(ProcessId::Follower(3), 1);
        let bundle = Bundle::default().ring(note).ring(note);
        let rang = base.rung_by(wake::AGENT, 1, || {
            assert!(inbound.on_bundle(SHELF_A, &bundle.0))
        });
        assert!(rang.has(source::RELAY), "{rang:?}");
        let mut sent_on = vec![];
        ipc::drain(&onward, ipc::names::RELAY, |n| sent_on.push(n)).expect("receive");
        assert_eq!(sent_on, [note, note]);
        assert!(!inbound.onward_pending, "the wake-up was sent");
    }

    /// A bundle from a host whose link is cut is dropped whole and does not count as heard.
    #[test]
    fn a_cut_hosts_bundle_is_dropped_whole_and_not_heard() {
        let base = Base::new();
        let cuts = Arc::new(Cuts::new(3));
        let heard = Arc::new(Heard::new(3));
        let shared = Shared::new(base.inbound(), (cuts.clone(), heard.clone()));
        let one = base.reader(1);
        let bundle = Bundle::default().cmd(command(1, 1)).cmd(command(1, 2));
        cuts.set(SHELF_A, true);
        shared.on_bundle(SHELF_A, &bundle.0);
        assert_eq!((seqs(&one), heard.count(SHELF_A)), (vec![], 0));
        cuts.set(SHELF_A, false);
        shared.on_bundle(SHELF_A, &Bundle::default().cmd(command(1, 3)).0);
        assert_eq!((seqs(&one), heard.count(SHELF_A)), (vec![3], 1));
        assert!(!shared.failed.load(Ordering::SeqCst));
        let inbound = shared.take().expect("inbound");
        let report = inbound.report(&hosts(0));
        let unrouted = counted(&report, "bundle", "shelf-a");
        assert_eq!(unrouted.dropped_cut, 1, "{unrouted:?}");
        assert_eq!(counted(&report, "robot/1/cmd", "shelf-a").forwarded, 1);
        assert!(shared.take().is_none(), "taken once");
    }

    /// A ring sent urgent is rung urgent: it wakes its process whatever that waits for.
    #[test]
    fn an_urgent_ring_stays_urgent() {
        let base = Base::new();
        let mut inbound = base.inbound();
        let note = RingNote {
            urgent: 1,
            ..ring_for(ProcessId::Plant, 1)
        };
        let bundle = Bundle::default().ring(note);
        let rang = base.rung_by(
            "plant",
            2,
            || assert!(inbound.on_bundle(SHELF_A, &bundle.0)),
        );
        assert!(rang.urgent && rang.has(source::robot(1)), "{rang:?}");
    }

    /// Once delivering has failed, an `Inbound` delivers nothing more, and hands its error to
    /// the agent once.
    #[test]
    fn after_a_failure_nothing_is_delivered_and_the_error_is_handed_over_once() {
        let base = Base::new();
        let mut inbound = base.inbound();
        let one = base.reader(1);
        inbound.failed = Some(RunError::Usage("a failed delivery".into()));
        assert!(!inbound.on_bundle(SHELF_A, &Bundle::default().cmd(command(1, 1)).0));
        assert_eq!(seqs(&one), Vec::<u64>::new());
        let failure = inbound.take_failure().map(|e| e.to_string());
        assert!(failure.is_some_and(|e| e.contains("a failed delivery")));
        assert!(inbound.take_failure().is_none(), "handed over once");
    }
}
