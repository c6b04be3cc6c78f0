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
    use crate::testing::{hosts, three_hosts, Scratch};
    use bridge::wire::next_in_bundle;
    use common::messages::{LeaderState, Mission};

    fn command(robot: u32) -> Command {
        let mut c: Command = bytemuck::Zeroable::zeroed();
        c.robot = robot;
        c.seq = 7;
        c
    }

    /// The documented keys: `to/<host>/<service>` for a message, `to/<host>/from/<host>` for a
    /// bundle, and a ring's under the ringing host's relay.
    #[test]
    fn keys_name_the_receiving_host_the_service_and_a_rings_sender() {
        let h = hosts(1);
        assert_eq!(h.here_name(), "shelf-a");
        let cmd = Route::Service(Service::Cmd(2));
        assert_eq!(
            h.sealed_key(0, cmd).expect("key"),
            "ringleader/0a1b2c3d/to/base/robot/2/cmd"
        );
        assert_eq!(
            h.sealed_key(0, Route::Ring).expect("key"),
            "ringleader/0a1b2c3d/to/base/agent/rings/shelf-a"
        );
        assert_eq!(
            h.bundle_key(0, 1).expect("key").as_str(),
            "ringleader/0a1b2c3d/to/base/from/shelf-a"
        );
    }

    /// What host 1 seals for host 0 opens there under the same route from host 1, and under no
    /// other route or sender.
    #[test]
    fn a_message_sealed_at_one_host_opens_at_its_peer_on_its_route_only() {
        let (shelf, base) = (hosts(1), hosts(0));
        let cmd = Route::Service(Service::Cmd(2));
        let sealed = shelf.sealer(0, cmd).expect("sealer").seal(&command(2));
        let open = |from, route| {
            base.opener(from, route)
                .expect("opener")
                .open::<Command>(&sealed)
        };
        assert_eq!(open(1, cmd), Ok(command(2)));
        assert!(open(2, cmd).is_err(), "another host");
        assert!(
            open(1, Route::Service(Service::Cmd(3))).is_err(),
            "another robot's service"
        );
        // A ring's key names its sender: host 1's opens as host 1's only.
        let note = RingNote {
            target: 0,
            source: 1,
            urgent: 0,
            _pad: 0,
        };
        let ring = shelf.sealer(0, Route::Ring).expect("sealer").seal(&note);
        let open_ring = |from| {
            base.opener(from, Route::Ring)
                .expect("opener")
                .open::<RingNote>(&ring)
        };
        assert_eq!(open_ring(1), Ok(note));
        assert!(open_ring(2).is_err());
    }

    /// The route of each kind of message, from its header and its robot field.
    #[test]
    fn every_message_kind_is_routed_to_its_service_and_robot() {
        let sealer = hosts(0).sealer(1, Route::Ring).expect("sealer");
        let route = |bytes: &[u8]| {
            let (header, len) = next_in_bundle(bytes).expect("framed");
            assert_eq!(len, bytes.len());
            route_of(&header, bytes)
        };
        let mut pose: Pose = bytemuck::Zeroable::zeroed();
        pose.robot = 3;
        let mut view: Neighbours = bytemuck::Zeroable::zeroed();
        view.robot = 4;
        let leader: LeaderState = bytemuck::Zeroable::zeroed();
        let mission: Mission = bytemuck::Zeroable::zeroed();
        let note: RingNote = bytemuck::Zeroable::zeroed();
        let service = |s| Some(Route::Service(s));
        assert_eq!(route(&sealer.seal(&pose)), service(Service::Pose(3)));
        assert_eq!(route(&sealer.seal(&view)), service(Service::Neighbours(4)));
        assert_eq!(route(&sealer.seal(&command(2))), service(Service::Cmd(2)));
        assert_eq!(route(&sealer.seal(&leader)), service(Service::LeaderState));
        assert_eq!(route(&sealer.seal(&mission)), service(Service::Mission));
        assert_eq!(route(&sealer.seal(&note)), Some(Route::Ring));
        let mut fleet = vec![];
        let entries = [ProcessEntry {
            pid: 1,
            liveness: 0,
        }; 7];
        sealer.seal_fleet_into(&FleetHeader { epoch: 1, tick: 2 }, &entries, &mut fleet);
        assert_eq!(route(&fleet), service(Service::Fleet));
        // A robot's message without its whole body names no robot; an unknown kind no route.
        let sealed = sealer.seal(&pose);
        let (header, _) = next_in_bundle(&sealed).expect("framed");
        assert_eq!(route_of(&header, &sealed[..sealed.len() - 1]), None);
        let unknown = Header { kind: 99, ..header };
        assert_eq!(route_of(&unknown, &sealed), None);
    }

    /// A ring from a peer goes to a process of this host, to the station at the first host, or
    /// (the first host only) on to a third host's process; nowhere else.
    #[test]
    fn a_ring_goes_to_this_hosts_process_or_on_through_the_first_host() {
        let s = three_hosts();
        let to = |target: common::id::ProcessId| RingNote {
            target: target.member_index() as u32,
            ..bytemuck::Zeroable::zeroed()
        };
        let station = RingNote {
            target: RingNote::STATION,
            ..bytemuck::Zeroable::zeroed()
        };
        let f = common::id::ProcessId::Follower;
        let here = |p: &str| Some(RingTo::Here(p.to_string()));
        assert_eq!(
            ring_target(&station, &s, (0, 1)),
            here(common::wake::STATION)
        );
        assert_eq!(ring_target(&station, &s, (1, 0)), None);
        assert_eq!(ring_target(&to(f(1)), &s, (1, 0)), here("follower-1"));
        assert_eq!(
            ring_target(&to(common::id::ProcessId::Plant), &s, (0, 1)),
            here("plant")
        );
        assert_eq!(ring_target(&to(f(3)), &s, (0, 1)), Some(RingTo::Onward));
        assert_eq!(
            ring_target(&to(f(3)), &s, (0, 2)),
            None,
            "back to its own host"
        );
        assert_eq!(ring_target(&to(f(3)), &s, (1, 0)), None, "not this host's");
        let beyond = RingNote {
            target: (s.robot_count() + 2) as u32,
            ..bytemuck::Zeroable::zeroed()
        };
        assert_eq!(ring_target(&beyond, &s, (0, 1)), None);
    }

    #[test]
    fn the_first_host_exchanges_with_every_host_and_the_others_with_it_alone() {
        let c = bridge::route::crossings(&three_hosts());
        assert_eq!(peers(&c, 0), [1, 2]);
        assert_eq!(peers(&c, 1), [0]);
        assert_eq!(peers(&c, 2), [0]);
    }

    /// Through iceoryx2: what a writer of host 1 publishes is collected, sealed, and delivered
    /// at host 0 equal; a message that does not open is counted and not delivered.
    #[test]
    fn a_collected_command_is_delivered_equal_and_a_bad_one_counted() {
        let scratch = Scratch::new();
        let node = common::ipc::create_node(&scratch.1, "links-test").expect("node");
        let lim = Limits::new(5);
        let (shelf, base) = (hosts(1), hosts(0));
        let route = Route::Service(Service::Cmd(2));
        let sealer = shelf.sealer(0, route).expect("sealer");
        let mut collect =
            collector(Service::Cmd(2), &node, &lim, sealer, &shelf.clock).expect("collector");
        let writer = services::cmd(2).publisher(&node, &lim).expect("writer");
        for seq in [1, 2] {
            writer
                .send_copy(Command { seq, ..command(2) })
                .expect("send");
        }
        let mut bundle = vec![];
        assert_eq!(collect.collect(&mut bundle).expect("collect"), 2);
        assert_eq!(collect.counters().forwarded, 2);
        // A robot's command service takes one publisher: at host 0 it is the delivery's.
        drop(writer);
        let opener = base.opener(1, route).expect("opener");
        let mut deliver =
            delivery(Service::Cmd(2), &node, &lim, opener, &base.clock).expect("delivery");
        let reader = services::cmd(2).subscriber(&node, &lim).expect("reader");
        let (_, len) = next_in_bundle(&bundle).expect("framed");
        let (first, second) = bundle.split_at(len);
        assert!(deliver.deliver(first).expect("deliver"));
        let mut bad = second.to_vec();
        bad[HEADER_LEN] ^= 1;
        let refused = !deliver.deliver(&bad).expect("deliver");
        assert!(refused, "a flipped bit fails the tag");
        let counters = deliver.counters();
        assert_eq!(
            (counters.forwarded, counters.dropped_foreign),
            (1, 1),
            "{counters:?}"
        );
        let mut got = vec![];
        while let Some(s) = reader.receive().expect("receive") {
            got.push(*s);
        }
        assert_eq!(
            got,
            [Command {
                seq: 1,
                ..command(2)
            }]
        );
        drop((collect, deliver, reader, node));
    }

    /// A host sends what its writers publish for another host, in the order they publish it.
    #[test]
    fn a_host_collects_what_its_writers_publish_for_other_hosts_in_sending_order() {
        let scratch = Scratch::new();
        let node = common::ipc::create_node(&scratch.1, "links-out").expect("node");
        let lim = Limits::new(5);
        let c = bridge::route::crossings(&three_hosts());
        let outs = |here| -> Vec<(Service, usize)> {
            outbounds(&c, &hosts(here), &node, &lim)
                .expect("outbounds")
                .iter()
                .map(|o| (o.service, o.to))
                .collect()
        };
        assert_eq!(outs(1), [(Service::Cmd(1), 0), (Service::Cmd(2), 0)]);
        assert_eq!(outs(2), [(Service::Cmd(3), 0)]);
        let base = outs(0);
        assert_eq!(base.len(), 2 + 3 + 3 + 2, "{base:?}");
        assert_eq!(&base[..2], [(Service::Fleet, 1), (Service::Fleet, 2)]);
        assert_eq!(base.last(), Some(&(Service::LeaderState, 2)));
        let orders: Vec<u8> = base.iter().map(|(s, _)| send_order(s)).collect();
        assert!(orders.is_sorted(), "{base:?}");
    }

    /// A host accepts from a peer exactly the services whose writer runs there, and its rings.
    #[test]
    fn a_host_accepts_from_a_peer_the_services_written_there_and_its_rings() {
        let scratch = Scratch::new();
        let node = common::ipc::create_node(&scratch.1, "links-in").expect("node");
        let lim = Limits::new(5);
        let c = bridge::route::crossings(&three_hosts());
        let routes = |here, from| -> Vec<Route> {
            let slots = slots_from(&c, &hosts(here), from, &node, &lim).expect("slots");
            let mut r: Vec<Route> = slots.into_keys().collect();
            r.sort_by_key(|r| format!("{r:?}"));
            r
        };
        let svc = Route::Service;
        assert_eq!(
            routes(0, 1),
            [Route::Ring, svc(Service::Cmd(1)), svc(Service::Cmd(2))]
        );
        let mut shelf_b = vec![
            Route::Ring,
            svc(Service::Fleet),
            svc(Service::LeaderState),
            svc(Service::Neighbours(3)),
            svc(Service::Pose(3)),
        ];
        shelf_b.sort_by_key(|r| format!("{r:?}"));
        assert_eq!(routes(2, 0), shelf_b);
    }

    /// `station/fleet` opened at a shelf is published there as the station published it, and
    /// what a collector takes from the service is sealed again equal; a bad one is counted.
    #[test]
    fn station_fleet_is_delivered_and_collected_equal() {
        let scratch = Scratch::new();
        let node = common::ipc::create_node(&scratch.1, "links-fleet").expect("node");
        let route = Route::Service(Service::Fleet);
        let (base, shelf) = (hosts(0), hosts(1));
        let lim = Limits::new(base.robots);
        let sealer = base.sealer(1, route).expect("sealer");
        let opener = || shelf.opener(0, route).expect("opener");
        let mut collect = FleetCollector::open(&node, &lim, sealer.clone()).expect("collector");
        let mut deliver = FleetDelivery::open(&node, &lim, opener()).expect("delivery");
        let header = FleetHeader { epoch: 3, tick: 40 };
        // The station's list: one entry per robot and one for the tracker.
        let entries: Vec<ProcessEntry> = (0..base.robots as u32 + 1)
            .map(|i| ProcessEntry {
                pid: 10 + i,
                liveness: i % 3,
            })
            .collect();
        let mut sealed = vec![];
        sealer.seal_fleet_into(&header, &entries, &mut sealed);
        assert!(deliver.deliver(&sealed).expect("deliver"));
        let refused = !deliver
            .deliver(&sealed[..sealed.len() - 8])
            .expect("deliver");
        assert!(refused, "one entry short");
        assert_eq!(
            (
                deliver.counters().forwarded,
                deliver.counters().dropped_size
            ),
            (1, 1)
        );
        let mut again = vec![];
        assert_eq!(collect.collect(&mut again).expect("collect"), 1);
        assert_eq!(collect.counters().forwarded, 1);
        assert_eq!(opener().open_fleet(&again), Ok((header, entries)));
    }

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
