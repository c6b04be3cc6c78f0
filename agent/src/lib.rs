//! A host's agent (docs/hosts.md): it bridges exactly the services that cross hosts between its
//! host's iceoryx2 domain and Zenoh, so that the controllers only ever see iceoryx2.
//!
//! Out: the main thread sleeps on the agent's doorbell. A process of this host that rings one of
//! another host publishes a `RingNote` on `agent/rings` and rings the agent
//! (`wake::Ringer::Relay`). The agent then seals what the host's writers published for each
//! other host, then the rings, into one bundle per peer (`links`), and puts it on Zenoh, so that
//! a reader woken on its host finds the data already there.
//!
//! In: Zenoh's receive callback opens each bundle from a peer, checks every message against the
//! opener of its route, publishes it on this host's service and rings whom a ring names
//! (`inbound`). Neither side polls.

mod control;
mod courier;
mod inbound;
mod launcher;
pub mod links;
mod namespace;
mod presence;
pub mod standby;
#[cfg(test)]
mod testing;

use bridge::{zctx, BridgeError, HostKey, RunKeys, Sealer};
use common::doorbell::Rang;
use common::ipc::{self, names};
use common::messages::RingNote;
use common::process::{files, RunContext, RunError};
use common::report::{BridgeLink, BridgeReport};
use common::scenario::FleetScenario;
use common::wake::{self, WakeCtx};
use links::{Hosts, Out};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::time::Duration;
use zenoh::pubsub::Publisher;
use zenoh::Wait;

#[derive(Debug, Clone)]
pub struct AgentOptions {
    pub run_dir: PathBuf,
    /// This host's name in the scenario's `[[hosts]]`.
    pub host: String,
    /// Zenoh endpoints to listen on (`tcp/0.0.0.0:7447`).
    pub listen: Vec<String>,
    /// Zenoh endpoints of other agents to connect to.
    pub connect: Vec<String>,
    /// The network namespace to enter first (`ip netns`; emulated hosts).
    pub netns: Option<String>,
    /// How long to wait for the agents of the hosts this one exchanges services with.
    pub timeout: Duration,
}

/// What goes to one other host: a bundle per wake-up, on one key.
struct Dest {
    to: usize,
    put: Put,
    rings: Sealer,
    buf: Vec<u8>,
    bundles: u64,
    rings_sent: u64,
    /// Bundles not sent because the link to this host was cut (a partition).
    bundles_cut: u64,
    /// Whether the station was last told that this host's courier is stalled (first host only).
    stalled: bool,
    /// Since when a stalled host's courier has not been stalled.
    calm_since: Option<std::time::Instant>,
}

/// How a peer's bundles are put: with a courier, so that a peer that takes nothing holds no one
/// else, in realtime and at the first host, which every other host exchanges with (the agent
/// still puts on its own thread while that cannot wait, `Courier::send`); on the agent's
/// thread at the other hosts in lockstep, where a frame waits for the first host anyway.
enum Put {
    Direct(Publisher<'static>),
    Courier(courier::Courier),
}

pub fn run(o: &AgentOptions) -> Result<(), RunError> {
    if let Some(netns) = &o.netns {
        namespace::enter(netns, &host_root(o)?)?;
    }
    let result = serve(o);
    remove_domain_if_unused(o);
    result
}

/// An agent that ends with no process of its host left removes the host's iceoryx2 files: on
/// a host of its own nobody else would. With a process still alive (the station, on the first
/// host of an emulated fleet) whoever outlives it removes them.
fn remove_domain_if_unused(o: &AgentOptions) {
    remove_host_domain(&o.run_dir, &o.host);
}

/// Removes host `host`'s iceoryx2 files in run `run_dir` if no process uses them any more.
pub fn remove_host_domain(run_dir: &Path, host: &str) {
    let Ok(s) = FleetScenario::load_fleet(&run_dir.join(files::FLEET_SCENARIO)) else {
        return;
    };
    let Some(here) = s.hosts.iter().position(|h| h.name == host) else {
        return;
    };
    let path = ipc::host_config_file(run_dir, here, host);
    let Ok(config) = ipc::load_config_at(&path) else {
        return;
    };
    if common::domain::cleanup_dead_nodes(&config).1 == 0 {
        common::domain::Domain::of_config(&config).remove_all(&config);
    }
}

/// This host's iceoryx2 root folder.
fn host_root(o: &AgentOptions) -> Result<PathBuf, RunError> {
    let s = FleetScenario::load_fleet(&o.run_dir.join(files::FLEET_SCENARIO))?;
    let here = hosts_of(&s, o)?.here;
    let config = ipc::load_config_at(&ipc::host_config_file(&o.run_dir, here, &o.host))?;
    Ok(common::domain::Domain::of_config(&config).root)
}

fn serve(o: &AgentOptions) -> Result<(), RunError> {
    let s = FleetScenario::load_fleet(&o.run_dir.join(files::FLEET_SCENARIO))?;
    let hosts = hosts_of(&s, o)?;
    let here = hosts.here;
    let rc = RunContext::open_on(&o.run_dir, here)?;
    // The agent rings the processes of its own host only.
    let wake = WakeCtx {
        away: Default::default(),
        ..rc.wake.clone()
    };
    let crossings = bridge::route::crossings(&s);
    let session = open_session(o)?;
    let mut presence = presence::Presence::declare(&session, &hosts, &o.host)?;
    // Declared before the peers are awaited: once the first host's agent is ready, the station
    // can launch this host's processes.
    let launcher =
        launcher::Launcher::start(&session, &hosts, (o.run_dir.clone(), rc.config.clone()), &s)?;
    let node = ipc::create_node(&rc.config, &format!("agent-{}", o.host))?;
    let relay = common::services::relay().subscriber(&node, &rc.limits)?;
    let mut outs = links::outbounds(&crossings, &hosts, &node, &rc.limits)?;
    let peers = links::peers(&crossings, here);
    let mut dests = dests(&peers, &hosts, &session)?;
    let cuts = std::sync::Arc::new(control::Cuts::new(hosts.names.len()));
    let heard = std::sync::Arc::new(courier::Heard::new(hosts.names.len()));
    let inbound = inbound::Shared::new(
        inbound::Inbound::open(&o.run_dir, &hosts, &peers)?,
        (cuts.clone(), heard.clone()),
    );
    // Every other host exchanges its services with the first only: host faults are cut there.
    let control = (here == 0)
        .then(|| control::Control::open(&wake, &node))
        .transpose()?;
    let mut subscribers = vec![];
    for &from in &peers {
        let key = hosts.bundle_key(here, from)?;
        let shared = inbound.clone();
        let sub = session
            .declare_subscriber(key.clone())
            .callback(move |sample| shared.on_bundle(from, &sample.payload().to_bytes()))
            .wait();
        subscribers.push(zctx(sub, || format!("subscribing to {key}"))?);
    }
    wait_for_peers(&dests, &hosts, o.timeout)?;
    if s.clock == common::scenario::ClockMode::Realtime || here == 0 {
        dests = dests
            .into_iter()
            .map(|d| d.by_courier(&hosts, &heard))
            .collect::<Result<_, _>>()?;
    }
    tracing::info!(host = %o.host, services = outs.len(), "agent linked to its peers");
    let looped = wake::with_waker(&wake, &node, wake::AGENT, |waker| {
        if here == 0 {
            wake::announce_ready(&wake, &node, ipc::ready_id_of_agent(s.robot_count()))?;
        }
        let mut rang = Rang::default();
        let mut notes = vec![];
        let mut stall_seq = 0;
        loop {
            waker.wait(1, None, &mut rang)?;
            rang.clear_all();
            if ipc::termination_requested() || inbound.failed.load(Ordering::SeqCst) {
                return Ok::<_, RunError>(());
            }
            if let Some(c) = &control {
                c.serve(&hosts, &cuts)?;
            }
            notes.clear();
            ipc::drain(&relay, names::RELAY, |n| notes.push(n))?;
            send(&mut outs, &notes, &mut dests, (&s, here, &cuts))?;
            if here == 0 {
                tell_stalls(&mut dests, &session, &hosts, &mut stall_seq)?;
            }
        }
    });
    // Taken back under its mutex: a callback still to come finds nothing to deliver to.
    let mut received = inbound.take();
    let stalled = dests
        .iter()
        .any(|d| matches!(&d.put, Put::Courier(c) if c.stalled()));
    for d in &mut dests {
        if let Put::Courier(c) = &mut d.put {
            c.finish();
        }
    }
    let failure = received.as_mut().and_then(inbound::Inbound::take_failure);
    let mut links_in = received
        .as_ref()
        .map(|i| i.report(&hosts))
        .unwrap_or_default();
    drop(received);
    if let Some(l) = &launcher {
        let orders = l.counters();
        links_in.push(BridgeLink::of(
            "exec".into(),
            "in",
            hosts.names[0].as_str(),
            orders,
        ));
    }
    if !stalled && ipc::termination_requested() {
        presence.leave(&session);
    }
    let events = presence.events();
    write_report(&o.run_dir, &hosts, (&outs, &dests), (links_in, events))?;
    drop(launcher);
    if stalled {
        // Every undeclaration and the session's close are sent to each peer, the stalled one
        // too, and would wait there for as long as it takes nothing (found: the report was
        // never written, the station SIGKILLed the agent). The process is about to end.
        std::mem::forget((subscribers, presence, dests, session));
    }
    looped??;
    failure.map_or(Ok(()), Err)
}

/// Checks `--host` against the scenario and reads every host's key.
fn hosts_of(s: &FleetScenario, o: &AgentOptions) -> Result<Hosts, RunError> {
    let names: Vec<String> = s.hosts.iter().map(|h| h.name.clone()).collect();
    let here = names.iter().position(|n| *n == o.host).ok_or_else(|| {
        common::scenario::ScenarioError::Invalid {
            field: "hosts".into(),
            message: format!(
                "--host {} is not one of this scenario's hosts ({})",
                o.host,
                names.join(", ")
            ),
        }
    })?;
    let keys = names
        .iter()
        .map(|n| common::run_folder::read_host_key(&o.run_dir, n).map(HostKey::from_bytes))
        .collect::<Result<Vec<_>, _>>()?;
    let id = common::domain::Domain::of_run(&o.run_dir)?.id();
    Ok(Hosts {
        names,
        here,
        keys,
        run: RunKeys::new(&id)?,
        robots: s.robot_count(),
        clock: Default::default(),
    })
}

fn open_session(o: &AgentOptions) -> Result<zenoh::Session, RunError> {
    let parse = |eps: &[String]| {
        eps.iter()
            .map(|e| bridge::config::endpoint(e))
            .collect::<Result<Vec<_>, _>>()
    };
    let config = bridge::config(&parse(&o.listen)?, &parse(&o.connect)?)?;
    let session = zenoh::open(config).wait();
    Ok(zctx(session, || {
        format!(
            "opening the Zenoh session of host {} (listen [{}], connect [{}])",
            o.host,
            o.listen.join(", "),
            o.connect.join(", ")
        )
    })?)
}

fn dests(
    peers: &[usize],
    hosts: &Hosts,
    session: &zenoh::Session,
) -> Result<Vec<Dest>, BridgeError> {
    peers
        .iter()
        .map(|&to| {
            Ok(Dest {
                to,
                put: Put::Direct(bridge::link::declare_publisher(
                    session,
                    hosts.bundle_key(to, hosts.here)?,
                )?),
                rings: hosts.sealer(to, links::Route::Ring)?,
                buf: vec![],
                bundles: 0,
                rings_sent: 0,
                bundles_cut: 0,
                stalled: false,
                calm_since: None,
            })
        })
        .collect()
}

/// Waits until every host this one sends to has subscribed: until then a put reaches no one.
/// A host whose agent does not appear within `timeout` is named.
fn wait_for_peers(dests: &[Dest], hosts: &Hosts, timeout: Duration) -> Result<(), RunError> {
    let deadline = std::time::Instant::now() + timeout;
    let mut missing = vec![];
    for d in dests {
        let left = deadline.saturating_duration_since(std::time::Instant::now());
        let Put::Direct(publisher) = &d.put else {
            continue;
        };
        if !bridge::link::wait_matched(publisher, left)? {
            missing.push(hosts.names[d.to].clone());
        }
    }
    if missing.is_empty() {
        return Ok(());
    }
    Err(BridgeError::Timeout(format!(
        "host {}: no agent of host {} within {:.0} s",
        hosts.here_name(),
        missing.join(", "),
        timeout.as_secs_f64()
    ))
    .into())
}

/// Sends what this host's writers published for other hosts, then the rings, one bundle per
/// host; a bundle for a host whose link is cut is dropped.
fn send(
    outs: &mut [Out],
    notes: &[RingNote],
    dests: &mut [Dest],
    (s, here, cuts): (&FleetScenario, usize, &control::Cuts),
) -> Result<(), RunError> {
    // Collected in the reverse of the sending order, which is the order they were written in:
    // once a message is collected, every one written before it is in its queue and is
    // collected in this pass too, so no bundle carries a message ahead of its predecessors.
    for o in outs.iter_mut().rev() {
        o.pending.clear();
        o.link.collect(&mut o.pending)?;
    }
    for o in outs.iter_mut() {
        if let Some(d) = dests.iter_mut().find(|d| d.to == o.to) {
            d.buf.extend_from_slice(&o.pending);
            if d.buf.len() >= MAX_BUNDLE {
                d.flush(cuts)?;
            }
        }
    }
    for n in notes {
        // Every other host exchanges with the first alone (`bridge::route`), which sends on.
        let to = if n.target == RingNote::STATION || here != 0 {
            Some(0)
        } else {
            s.host_index_of(common::id::ProcessId::of_member_index(n.target as usize))
        };
        let Some(d) = to.and_then(|to| dests.iter_mut().find(|d| d.to == to)) else {
            tracing::warn!(
                ?n,
                "a ring for a process of a host this one exchanges nothing with; dropped"
            );
            continue;
        };
        d.rings.seal_into(n, &mut d.buf);
        d.rings_sent += 1;
    }
    for d in dests.iter_mut() {
        d.flush(cuts)?;
    }
    Ok(())
}

/// Tells the station (`bridge::join::Stall`) when a host's courier stalls and when it takes
/// bundles again, so that a peer that takes nothing is treated as one whose link closed
/// (docs/hosts.md, "A frozen peer").
fn tell_stalls(
    dests: &mut [Dest],
    session: &zenoh::Session,
    hosts: &Hosts,
    seq: &mut u64,
) -> Result<(), RunError> {
    for d in dests.iter_mut() {
        let now = matches!(&d.put, Put::Courier(c) if c.stalled());
        let stalled = if d.stalled && !now {
            let since = *d.calm_since.get_or_insert_with(std::time::Instant::now);
            since.elapsed() < TAKES_AGAIN_AFTER
        } else {
            d.calm_since = None;
            now
        };
        if stalled == d.stalled {
            continue;
        }
        let name = &hosts.names[d.to];
        if stalled {
            tracing::warn!(peer = %name, "host {name} has taken no bundle for {:?}", courier::STALLED_AFTER);
        } else {
            tracing::info!(peer = %name, "host {name} takes its bundles again");
        }
        *seq += 1;
        let key = bridge::join::stall_key(&hosts.run, name)?;
        let notice = bridge::join::Stall { stalled, seq: *seq };
        let sealed = bridge::join::seal(&hosts.keys[0], key.as_str(), &notice);
        zctx(session.put(key.clone(), sealed).wait(), || {
            format!("putting on {key}")
        })?;
        d.stalled = stalled;
    }
    Ok(())
}

/// A stalled host takes its bundles again once its courier has not been stalled for this long,
/// longer than a stall takes to be seen: a frozen peer's kernel may still take one more put,
/// and the next one then waits again (seen: a frozen emulated host healed for 0.3 s, then cut
/// off again).
const TAKES_AGAIN_AFTER: std::time::Duration = std::time::Duration::from_millis(1500);

/// Bundles are cut at about this size (one service's backlog may follow the cut). Zenoh's
/// low-latency transport sends a message whole in one batch of at most 64 KiB and closes the
/// link on a larger one: measured with 200 followers on 4 hosts, a backlog of two frames for
/// 67 followers made one bundle too large, and that shelf received nothing after it.
const MAX_BUNDLE: usize = 32 * 1024;

impl Dest {
    /// Puts what is gathered for this host, if anything.
    fn flush(&mut self, cuts: &control::Cuts) -> Result<(), RunError> {
        if self.buf.is_empty() {
            return Ok(());
        }
        if cuts.is_cut(self.to) {
            self.buf.clear();
            self.bundles_cut += 1;
            return Ok(());
        }
        let bytes = std::mem::take(&mut self.buf);
        match &mut self.put {
            Put::Direct(p) => {
                zctx(p.put(bytes).wait(), || {
                    format!("putting on {}", p.key_expr())
                })?;
                self.bundles += 1;
            }
            Put::Courier(c) => {
                c.send(bytes).map_err(BridgeError::Put)?;
            }
        }
        Ok(())
    }

    /// Bundles put on Zenoh (a courier's once it has finished).
    fn sent(&self) -> u64 {
        match &self.put {
            Put::Direct(_) => self.bundles,
            Put::Courier(c) => c.put(),
        }
    }

    fn put_here(&self) -> u64 {
        match &self.put {
            Put::Direct(_) => self.bundles,
            Put::Courier(c) => c.put_here(),
        }
    }

    fn dropped_full(&self) -> u64 {
        match &self.put {
            Put::Direct(_) => 0,
            Put::Courier(c) => c.dropped(),
        }
    }

    /// This peer's bundles by courier from here on (a realtime run, once the peer is there).
    fn by_courier(
        self,
        hosts: &Hosts,
        heard: &std::sync::Arc<courier::Heard>,
    ) -> Result<Dest, RunError> {
        let Put::Direct(publisher) = self.put else {
            return Ok(self);
        };
        let peer = &hosts.names[self.to];
        let c = courier::Courier::start(publisher, (self.to, peer), heard.clone())
            .map_err(RunError::io(format!("starting the courier to {peer}")))?;
        Ok(Dest {
            put: Put::Courier(c),
            ..self
        })
    }
}

/// `RUN_DIR/bridge/<host>.json`: what each link carried and refused.
fn write_report(
    run_dir: &Path,
    hosts: &Hosts,
    (outs, dests): (&[Out], &[Dest]),
    (links_in, link_events): (Vec<BridgeLink>, Vec<common::report::LinkEvent>),
) -> Result<(), RunError> {
    let name = |h: usize| hosts.names[h].as_str();
    let mut links: Vec<BridgeLink> = outs
        .iter()
        .map(|o| BridgeLink::of(o.service.name(), "out", name(o.to), o.link.counters()))
        .collect();
    for d in dests {
        let rings = bridge::Counters {
            forwarded: d.rings_sent,
            ..Default::default()
        };
        links.push(BridgeLink::of(
            names::RELAY.into(),
            "out",
            name(d.to),
            rings,
        ));
        let cut = bridge::Counters {
            dropped_cut: d.bundles_cut,
            dropped_full: d.dropped_full(),
            ..Default::default()
        };
        links.push(BridgeLink::of("bundle".into(), "out", name(d.to), cut));
    }
    links.extend(links_in);
    let report = BridgeReport {
        host: hosts.here_name().to_string(),
        bundles_sent: dests.iter().map(Dest::sent).sum(),
        bundles_put_here: dests.iter().map(Dest::put_here).sum(),
        links,
        link_events,
    };
    let dir = run_dir.join(files::BRIDGE_DIR);
    std::fs::create_dir_all(&dir).map_err(RunError::io(format!("creating {}", dir.display())))?;
    let path = dir.join(format!("{}.json", report.host));
    let json =
        serde_json::to_string_pretty(&report).map_err(RunError::json("the bridge report"))?;
    std::fs::write(&path, json).map_err(RunError::io(format!("writing {}", path.display())))
}
