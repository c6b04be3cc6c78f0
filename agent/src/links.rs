//! The bridged links of one host, from the scenario's `[[hosts]]` (`bridge::route`). What this
//! host sends to another goes as one bundle per wake-up: the sealed messages of every service
//! it writes for that host, then the rings, on one Zenoh key per pair of hosts
//! (`to/<host>/from/<host>`). A bundle is one put, however many robots it carries; each message
//! in it is sealed for its own service's key, so the checks are those of a message on its own.

use bridge::route::{Crossing, Service};
use bridge::wire::{Header, HEADER_LEN};
use bridge::{
    link::SimClock, BridgeError, Collector, Count, Counters, Delivery, HostKey, Opener, RunKeys,
    Sealer, Wire,
};
use common::ipc::{Limits, Svc};
use common::messages::{Command, FleetHeader, Neighbours, Pose, ProcessEntry, RingNote};
use common::services::{self, Topic};
use iceoryx2::node::Node;
use std::collections::HashMap;

/// Everything one host's agent knows of the fleet's hosts.
#[derive(Clone)]
pub struct Hosts {
    pub names: Vec<String>,
    pub here: usize,
    pub keys: Vec<HostKey>,
    pub run: RunKeys,
    pub robots: usize,
    /// The newest frame this agent carried: what its own observations are dated in.
    pub clock: bridge::link::SimClock,
}

impl Hosts {
    pub fn here_name(&self) -> &str {
        &self.names[self.here]
    }

    /// The key of the bundles from host `from` to host `to`.
    pub fn bundle_key(
        &self,
        to: usize,
        from: usize,
    ) -> Result<zenoh::key_expr::KeyExpr<'static>, BridgeError> {
        self.run
            .to_host(&self.names[to], &format!("from/{}", self.names[from]))
    }

    /// The key a message of `route` to host `to` is sealed for.
    fn sealed_key(&self, to: usize, route: Route) -> Result<String, BridgeError> {
        let service = match route {
            Route::Service(s) => s.name(),
            Route::Ring => format!("{}/{}", common::ipc::names::RELAY, self.here_name()),
        };
        Ok(self.run.to_host(&self.names[to], &service)?.to_string())
    }

    /// The sealer of this host's messages of `route` to host `to`.
    pub fn sealer(&self, to: usize, route: Route) -> Result<Sealer, BridgeError> {
        Ok(Sealer::new(
            self.here as u16,
            self.keys[self.here].clone(),
            &self.sealed_key(to, route)?,
        ))
    }

    /// The opener of host `from`'s messages of `route` to this host.
    pub fn opener(&self, from: usize, route: Route) -> Result<Opener, BridgeError> {
        let key = Hosts {
            here: from,
            ..self.clone()
        }
        .sealed_key(self.here, route)?;
        let robot = match route {
            Route::Service(s) => s.robot(),
            Route::Ring => None,
        };
        Ok(Opener::new(
            from as u16,
            self.keys[from].clone(),
            &key,
            self.robots,
            robot,
        ))
    }
}

/// What a bundled message is: a service's sample, or a ring.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Route {
    Service(Service),
    Ring,
}

/// The route of the message at the start of `msg`, from its kind and its robot field: only to
/// pick the opener, which then checks everything (a wrong robot fails its tag or its key).
pub fn route_of(header: &Header, msg: &[u8]) -> Option<Route> {
    let body = &msg[HEADER_LEN.min(msg.len())..];
    fn robot<T: Wire>(body: &[u8]) -> Option<usize> {
        (body.len() == core::mem::size_of::<T>())
            .then(|| bytemuck::pod_read_unaligned::<T>(body).robot())
            .flatten()
            .map(|r| r as usize)
    }
    Some(match header.kind {
        k if k == Pose::KIND => Route::Service(Service::Pose(robot::<Pose>(body)?)),
        k if k == Neighbours::KIND => {
            Route::Service(Service::Neighbours(robot::<Neighbours>(body)?))
        }
        k if k == Command::KIND => Route::Service(Service::Cmd(robot::<Command>(body)?)),
        k if k == common::messages::LeaderState::KIND => Route::Service(Service::LeaderState),
        k if k == common::messages::Mission::KIND => Route::Service(Service::Mission),
        k if k == RingNote::KIND => Route::Ring,
        bridge::wire::FLEET_KIND => Route::Service(Service::Fleet),
        _ => return None,
    })
}

/// iceoryx2 samples sealed into a bundle, whatever the message type.
pub trait Collect {
    fn collect(&mut self, out: &mut Vec<u8>) -> Result<usize, BridgeError>;
    fn counters(&self) -> Counters;
}

impl<T: Wire + Copy + 'static> Collect for Collector<T> {
    fn collect(&mut self, out: &mut Vec<u8>) -> Result<usize, BridgeError> {
        Collector::collect(self, out)
    }
    fn counters(&self) -> Counters {
        Collector::counters(self)
    }
}

/// Zenoh → iceoryx2, whatever the message type.
pub trait Deliver {
    fn deliver(&mut self, bytes: &[u8]) -> Result<bool, BridgeError>;
    fn counters(&self) -> Counters;
}

impl<T: Wire + Copy + 'static> Deliver for Delivery<T> {
    fn deliver(&mut self, bytes: &[u8]) -> Result<bool, BridgeError> {
        Ok(Delivery::deliver(self, bytes)?.is_some())
    }
    fn counters(&self) -> Counters {
        Delivery::counters(self)
    }
}

/// One service this host writes for host `to`.
pub struct Out {
    pub service: Service,
    pub to: usize,
    pub link: Box<dyn Collect>,
    /// What the last pass collected, before it goes into the bundle in sending order.
    pub pending: Vec<u8>,
}

/// The order the writers publish in, which is the order the agent delivers in: the station's
/// mission and `station/fleet` before the frame; the tracker's views, then the followers'
/// poses, then the leader's; the leader's broadcast, computed from its pose; the commands,
/// computed from the broadcast. So a process that reads a message on another host, woken or
/// not, finds there every message its writer published before it, as on one host (found with
/// the leader on a host of its own: with its pose sent first, one follower there answered
/// without its view and one was never woken for its pose; docs/hosts.md, "Bundles").
fn send_order(s: &Service) -> u8 {
    match s {
        Service::Mission => 0,
        Service::Fleet => 1,
        Service::Neighbours(_) => 2,
        Service::Pose(r) if *r > 0 => 3,
        Service::Pose(_) => 4,
        Service::LeaderState => 5,
        Service::Cmd(_) => 6,
    }
}

/// The services this host writes for others, in sending order.
pub fn outbounds(
    crossings: &[Crossing],
    hosts: &Hosts,
    node: &Node<Svc>,
    lim: &Limits,
) -> Result<Vec<Out>, BridgeError> {
    let mut out = vec![];
    for c in crossings.iter().filter(|c| c.from == hosts.here) {
        for &to in &c.to {
            let sealer = hosts.sealer(to, Route::Service(c.service))?;
            out.push(Out {
                service: c.service,
                to,
                link: collector(c.service, node, lim, sealer, &hosts.clock)?,
                pending: vec![],
            });
        }
    }
    out.sort_by_key(|o| send_order(&o.service));
    Ok(out)
}

fn collector(
    service: Service,
    node: &Node<Svc>,
    lim: &Limits,
    sealer: Sealer,
    clock: &SimClock,
) -> Result<Box<dyn Collect>, BridgeError> {
    fn open<T: Wire + Copy + 'static>(
        topic: Topic<T>,
        (node, lim): (&Node<Svc>, &Limits),
        sealer: Sealer,
        clock: &SimClock,
    ) -> Result<Box<dyn Collect>, BridgeError> {
        let c = Collector::open(node, lim, &topic, sealer)?;
        Ok(Box::new(c.with_clock(clock.clone())))
    }
    let at = (node, lim);
    match service {
        Service::Pose(r) => open(services::pose(r), at, sealer, clock),
        Service::Neighbours(r) => open(services::neighbours(r), at, sealer, clock),
        Service::Cmd(r) => open(services::cmd(r), at, sealer, clock),
        Service::LeaderState => open(services::leader_state(), at, sealer, clock),
        Service::Mission => open(services::mission(), at, sealer, clock),
        Service::Fleet => Ok(Box::new(FleetCollector::open(node, lim, sealer)?)),
    }
}

/// The hosts this one exchanges any service with.
pub fn peers(crossings: &[Crossing], here: usize) -> Vec<usize> {
    let mut out: Vec<usize> = crossings
        .iter()
        .flat_map(|c| {
            if c.from == here {
                c.to.clone()
            } else if c.to.contains(&here) {
                vec![c.from]
            } else {
                vec![]
            }
        })
        .collect();
    out.sort_unstable();
    out.dedup();
    out
}

/// What this host accepts from host `from`: a delivery per service whose writer runs there.
pub enum Slot {
    Service(Box<dyn Deliver>),
    Rings {
        opener: Box<Opener>,
        counters: Counters,
    },
}

/// Every route this host accepts from host `from`.
pub fn slots_from(
    crossings: &[Crossing],
    hosts: &Hosts,
    from: usize,
    node: &Node<Svc>,
    lim: &Limits,
) -> Result<HashMap<Route, Slot>, BridgeError> {
    let mut slots = HashMap::new();
    for c in crossings
        .iter()
        .filter(|c| c.from == from && c.to.contains(&hosts.here))
    {
        let route = Route::Service(c.service);
        let opener = hosts.opener(from, route)?;
        slots.insert(
            route,
            Slot::Service(delivery(c.service, node, lim, opener, &hosts.clock)?),
        );
    }
    slots.insert(
        Route::Ring,
        Slot::Rings {
            opener: Box::new(hosts.opener(from, Route::Ring)?),
            counters: Counters::default(),
        },
    );
    Ok(slots)
}

fn delivery(
    service: Service,
    node: &Node<Svc>,
    lim: &Limits,
    opener: Opener,
    clock: &SimClock,
) -> Result<Box<dyn Deliver>, BridgeError> {
    fn open<T: Wire + Copy + 'static>(
        topic: Topic<T>,
        (node, lim): (&Node<Svc>, &Limits),
        opener: Opener,
        clock: &SimClock,
    ) -> Result<Box<dyn Deliver>, BridgeError> {
        let d = Delivery::open(node, lim, &topic, opener)?;
        Ok(Box::new(d.with_clock(clock.clone())))
    }
    let at = (node, lim);
    match service {
        Service::Pose(r) => open(services::pose(r), at, opener, clock),
        Service::Neighbours(r) => open(services::neighbours(r), at, opener, clock),
        Service::Cmd(r) => open(services::cmd(r), at, opener, clock),
        Service::LeaderState => open(services::leader_state(), at, opener, clock),
        Service::Mission => open(services::mission(), at, opener, clock),
        Service::Fleet => Ok(Box::new(FleetDelivery::open(node, lim, opener)?)),
    }
}

/// Where a ring from host `from` goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RingTo {
    /// A process of this host, by name.
    Here(String),
    /// A process of a third host: the first host sends it on (`route`'s star).
    Onward,
}

/// Where a ring from host `from` may go: to one of this host's processes, or the station on the
/// first host; at the first host also on to a process of a third host.
pub fn ring_target<C>(
    n: &RingNote,
    s: &common::scenario::Scenario<C>,
    (here, from): (usize, usize),
) -> Option<RingTo> {
    if n.target == RingNote::STATION {
        return (here == 0).then(|| RingTo::Here(common::wake::STATION.to_string()));
    }
    let i = n.target as usize;
    if i >= s.robot_count() + 2 {
        return None;
    }
    let p = common::id::ProcessId::of_member_index(i);
    match s.host_index_of(p)? {
        h if h == here => Some(RingTo::Here(p.to_string())),
        h if here == 0 && h != from => Some(RingTo::Onward),
        _ => None,
    }
}

/// `station/fleet` on the station's host, sealed into bundles: a slice, so not a `Collector`.
struct FleetCollector {
    subscriber: iceoryx2::port::subscriber::Subscriber<Svc, [ProcessEntry], FleetHeader>,
    sealer: Sealer,
    counters: Counters,
}

impl FleetCollector {
    fn open(node: &Node<Svc>, lim: &Limits, sealer: Sealer) -> Result<Self, BridgeError> {
        let svc = common::ipc::open_fleet(node, lim)?;
        let subscriber = common::ipc::ctx(svc.subscriber_builder().create(), || {
            "agent: subscriber on station/fleet".into()
        })?;
        Ok(FleetCollector {
            subscriber,
            sealer,
            counters: Counters::default(),
        })
    }
}

impl Collect for FleetCollector {
    fn collect(&mut self, out: &mut Vec<u8>) -> Result<usize, BridgeError> {
        let mut n = 0;
        while let Some(sample) = common::ipc::ctx(self.subscriber.receive(), || {
            "agent: receiving station/fleet".into()
        })? {
            self.sealer
                .seal_fleet_into(sample.user_header(), sample.payload(), out);
            self.counters.forwarded += 1;
            n += 1;
        }
        Ok(n)
    }
    fn counters(&self) -> Counters {
        self.counters
    }
}

/// `station/fleet` published on a host without the station, as the station published it.
struct FleetDelivery {
    publisher: iceoryx2::port::publisher::Publisher<Svc, [ProcessEntry], FleetHeader>,
    opener: Opener,
    counters: Counters,
}

impl FleetDelivery {
    fn open(node: &Node<Svc>, lim: &Limits, opener: Opener) -> Result<Self, BridgeError> {
        let svc = common::ipc::open_fleet(node, lim)?;
        let publisher = common::ipc::ctx(
            svc.publisher_builder()
                .initial_max_slice_len(lim.robots + 1)
                .create(),
            || "agent: publisher on station/fleet".into(),
        )?;
        Ok(FleetDelivery {
            publisher,
            opener,
            counters: Counters::default(),
        })
    }
}

impl Deliver for FleetDelivery {
    fn deliver(&mut self, bytes: &[u8]) -> Result<bool, BridgeError> {
        let (header, entries) = match self.opener.open_fleet(bytes) {
            Ok(x) => x,
            Err(e) => {
                tracing::debug!(error = %e, "bridged station/fleet dropped");
                self.counters.count(e.dropped());
                return Ok(false);
            }
        };
        let mut sample = common::ipc::ctx(self.publisher.loan_slice_uninit(entries.len()), || {
            "agent: loan station/fleet".into()
        })?;
        *sample.user_header_mut() = header;
        let sample = sample.write_from_fn(|i| entries[i]);
        common::ipc::ctx(sample.send(), || "agent: send station/fleet".into())?;
        self.counters.forwarded += 1;
        Ok(true)
    }
    fn counters(&self) -> Counters {
        self.counters
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn services_go_out_in_the_order_their_writers_publish_them() {
        let before = |a: Service, b: Service| send_order(&a) < send_order(&b);
        // The station's news comes before the frame it applies to.
        assert!(before(Service::Mission, Service::Neighbours(1)));
        assert!(before(Service::Fleet, Service::Neighbours(1)));
        // The tracker: every view, then the followers' poses, then the leader's.
        assert!(before(Service::Neighbours(8), Service::Pose(1)));
        assert!(before(Service::Pose(8), Service::Pose(0)));
        // The broadcast is computed from the leader's pose, the commands from the broadcast.
        assert!(before(Service::Pose(0), Service::LeaderState));
        assert!(before(Service::LeaderState, Service::Cmd(0)));
        assert!(before(Service::LeaderState, Service::Cmd(1)));
    }
}
