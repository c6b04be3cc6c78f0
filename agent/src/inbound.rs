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
        // The agent rings the processes of its own host only.
        let wake = WakeCtx {
            away: Default::default(),
            ..rc.wake.clone()
        };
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
