//! Two Zenoh sessions in one process, over `tcp/127.0.0.1:<free port>` without scouting, each
//! with its own iceoryx2 domain, as two hosts of a fleet would be. Every wait is bounded, and
//! nothing waits on a sleep: the sessions' readiness is Zenoh's matching status, and "did not
//! arrive" is shown by a later message on the same link arriving first.

mod support;

use bridge::wire::{Header, VERSION};
use bridge::Count as _;
use bridge::{free_tcp_endpoint, HostKey, Inbound, Opener, Outbound, RunKeys, Sealer};
use common::domain::Domain;
use common::ipc::{self, Limits, Svc};
use common::messages::Command;
use common::services;
use iceoryx2::node::Node;
use std::time::Duration;
use support::sessions;
use zenoh::{Session, Wait};

const WAIT: Duration = Duration::from_secs(10);
/// Robots of the test fleet: the leader and two followers.
const ROBOTS: usize = 3;

/// One emulated host's iceoryx2 domain, removed when the test ends.
struct IoxHost {
    domain: Domain,
    config: iceoryx2::config::Config,
    node: Option<Node<Svc>>,
}

impl IoxHost {
    fn new(name: &str) -> Self {
        let domain = Domain::fresh();
        let config = ipc::run_config(&domain.prefix, &domain.root).expect("iceoryx2 config");
        let node = ipc::create_node(&config, name).expect("node");
        IoxHost {
            domain,
            config,
            node: Some(node),
        }
    }

    fn node(&self) -> &Node<Svc> {
        self.node.as_ref().expect("node lives until drop")
    }
}

impl Drop for IoxHost {
    fn drop(&mut self) {
        drop(self.node.take());
        self.domain.remove_all(&self.config);
    }
}

fn command(robot: u32, seq: u64) -> Command {
    Command {
        frame: seq,
        seq,
        stamp_ns: 42,
        u: [1.25, -0.5],
        tracking: [0.25, 0.75],
        pose_stamp_ns: 41,
        robot,
        valid: 1,
        ..Command::default()
    }
}

/// A raw Zenoh publisher on `key`, ready: a subscriber on the other session matches it.
fn raw_publisher(
    session: &Session,
    key: &zenoh::key_expr::KeyExpr<'static>,
) -> zenoh::pubsub::Publisher<'static> {
    let p = session
        .declare_publisher(key.clone())
        .wait()
        .expect("publisher");
    assert!(
        bridge::link::wait_matched(&p, WAIT).expect("matching"),
        "no subscriber on {key}"
    );
    p
}

fn put(p: &zenoh::pubsub::Publisher<'_>, bytes: Vec<u8>) {
    p.put(bytes).wait().expect("put");
}

#[test]
fn a_command_crosses_and_arrives_equal() {
    let (base, shelf) = sessions();
    let (plant_host, robot_host) = (IoxHost::new("base"), IoxHost::new("shelf"));
    let lim = Limits::new(ROBOTS);
    let keys = RunKeys::new("cross").expect("run id");
    let topic = services::cmd(1);
    let key = keys.topic(&topic).expect("key");
    let shelf_key = HostKey::generate();
    let opener = Opener::new(1, shelf_key.clone(), key.as_str(), ROBOTS, Some(1));
    let mut inbound =
        Inbound::open(plant_host.node(), &lim, &topic, &base, key.clone(), opener).expect("in");
    let plant = topic
        .subscriber(plant_host.node(), &lim)
        .expect("plant reads");
    let sealer = Sealer::new(1, shelf_key, key.as_str());
    let mut outbound =
        Outbound::open(robot_host.node(), &lim, &topic, &shelf, key, sealer).expect("out");
    let robot = topic
        .publisher(robot_host.node(), &lim)
        .expect("robot writes");
    assert!(outbound.wait_matched(WAIT).expect("matching"));

    let sent = command(1, 5);
    robot.send_copy(sent).expect("robot publishes");
    assert_eq!(outbound.pump().expect("forward"), 1);
    assert_eq!(inbound.pump_until(1, WAIT).expect("deliver"), 1);
    let got = plant.receive().expect("receive").map(|s| *s.payload());
    assert_eq!(got, Some(sent));
    assert_eq!(outbound.counters().forwarded, 1);
    let c = inbound.counters();
    assert_eq!((c.forwarded, c.dropped()), (1, 0), "{c:?}");
}

#[test]
fn bad_messages_are_dropped_and_counted_never_delivered() {
    let (base, shelf) = sessions();
    let plant_host = IoxHost::new("base");
    let lim = Limits::new(ROBOTS);
    let keys = RunKeys::new("bad").expect("run id");
    let topic = services::cmd(1);
    let key = keys.topic(&topic).expect("key");
    let shelf_key = HostKey::generate();
    let opener = Opener::new(1, shelf_key.clone(), key.as_str(), ROBOTS, Some(1));
    let mut inbound =
        Inbound::open(plant_host.node(), &lim, &topic, &base, key.clone(), opener).expect("in");
    let plant = topic
        .subscriber(plant_host.node(), &lim)
        .expect("plant reads");
    let sealer = Sealer::new(1, shelf_key, key.as_str());
    let p = raw_publisher(&shelf, &key);

    let nan = Command {
        u: [f64::NAN, 0.0],
        ..command(1, 1)
    };
    put(&p, sealer.seal(&nan));
    let mut short = sealer.seal(&command(1, 2));
    short.pop();
    put(&p, short);
    put(&p, sealer.seal(&command(7, 3)));
    let mut newer = Header::of::<Command>(1);
    newer.version = VERSION + 1;
    put(&p, sealer.seal_as(&command(1, 4), newer));
    put(
        &p,
        b"not ringleader at all, but long enough for a header".to_vec(),
    );
    // The good one last: once it is delivered, every bad one before it has been handled.
    put(&p, sealer.seal(&command(1, 6)));

    assert_eq!(inbound.pump_until(1, WAIT).expect("deliver"), 1);
    let c = inbound.counters();
    assert_eq!(c.dropped_nan, 1, "{c:?}");
    assert_eq!(c.dropped_size, 1, "{c:?}");
    assert_eq!(c.dropped_unknown_robot, 1, "{c:?}");
    assert_eq!(c.dropped_version, 2, "{c:?}");
    assert_eq!((c.forwarded, c.dropped_foreign), (1, 0), "{c:?}");
    let got = plant.receive().expect("receive").map(|s| s.payload().seq);
    assert_eq!(got, Some(6));
    assert!(plant.receive().expect("receive").is_none());
}

#[test]
fn commands_from_a_session_that_does_not_host_the_robot_are_refused() {
    // Hosts: 0 base (the plant), 1 shelf-a (follower-1, session `shelf`), 2 shelf-b (follower-2,
    // whose agent is not connected). `shelf` tries to command follower-2.
    let (base, shelf) = sessions();
    let plant_host = IoxHost::new("base");
    let lim = Limits::new(ROBOTS);
    let keys = RunKeys::new("foreign").expect("run id");
    let (key_a, key_b) = (HostKey::generate(), HostKey::generate());
    let (own, other) = (services::cmd(1), services::cmd(2));
    let own_key = keys.topic(&own).expect("key");
    let other_key = keys.topic(&other).expect("key");
    let open_own = Opener::new(1, key_a.clone(), own_key.as_str(), ROBOTS, Some(1));
    let open_other = Opener::new(2, key_b, other_key.as_str(), ROBOTS, Some(2));
    let mut in_own = Inbound::open(
        plant_host.node(),
        &lim,
        &own,
        &base,
        own_key.clone(),
        open_own,
    )
    .expect("in");
    let mut in_other = Inbound::open(
        plant_host.node(),
        &lim,
        &other,
        &base,
        other_key.clone(),
        open_other,
    )
    .expect("in");
    let plant = other
        .subscriber(plant_host.node(), &lim)
        .expect("plant reads");

    let p_other = raw_publisher(&shelf, &other_key);
    let honest = Sealer::new(1, key_a.clone(), other_key.as_str());
    put(&p_other, honest.seal(&command(2, 1)));
    let liar = Sealer::new(2, key_a.clone(), other_key.as_str());
    put(&p_other, liar.seal(&command(2, 2)));
    // On the same link, after the forged ones: when it has arrived, so have they.
    let p_own = raw_publisher(&shelf, &own_key);
    put(
        &p_own,
        Sealer::new(1, key_a, own_key.as_str()).seal(&command(1, 3)),
    );
    assert_eq!(in_own.pump_until(1, WAIT).expect("own"), 1);

    assert_eq!(in_other.pump(Duration::ZERO).expect("other"), 0);
    let c = in_other.counters();
    assert_eq!(
        (c.dropped_foreign, c.forwarded, c.dropped()),
        (2, 0, 2),
        "{c:?}"
    );
    assert!(plant.receive().expect("receive").is_none());
}

#[test]
fn two_runs_on_the_same_endpoints_do_not_see_each_other() {
    let (base, shelf) = sessions();
    let (host_x, host_y) = (IoxHost::new("x"), IoxHost::new("y"));
    let lim = Limits::new(ROBOTS);
    let topic = services::cmd(1);
    let (run_x, run_y) = (
        RunKeys::new("run-x").expect("x"),
        RunKeys::new("run-y").expect("y"),
    );
    let (kx, ky) = (
        run_x.topic(&topic).expect("key"),
        run_y.topic(&topic).expect("key"),
    );
    // The same host key in both runs: only the run id tells them apart.
    let shelf_key = HostKey::generate();
    let ox = Opener::new(1, shelf_key.clone(), kx.as_str(), ROBOTS, Some(1));
    let oy = Opener::new(1, shelf_key.clone(), ky.as_str(), ROBOTS, Some(1));
    let mut in_y = Inbound::open(host_y.node(), &lim, &topic, &base, ky.clone(), oy).expect("y");
    let mut in_x = Inbound::open(host_x.node(), &lim, &topic, &base, kx.clone(), ox).expect("x");
    let read_x = topic.subscriber(host_x.node(), &lim).expect("x reads");
    let read_y = topic.subscriber(host_y.node(), &lim).expect("y reads");
    let (px, py) = (raw_publisher(&shelf, &kx), raw_publisher(&shelf, &ky));

    put(
        &px,
        Sealer::new(1, shelf_key.clone(), kx.as_str()).seal(&command(1, 10)),
    );
    put(
        &py,
        Sealer::new(1, shelf_key, ky.as_str()).seal(&command(1, 20)),
    );
    assert_eq!(in_x.pump_until(1, WAIT).expect("x"), 1);
    assert_eq!(in_y.pump_until(1, WAIT).expect("y"), 1);

    let seqs = |sub: &iceoryx2::port::subscriber::Subscriber<Svc, Command, ()>| {
        let mut seen = vec![];
        while let Some(s) = sub.receive().expect("receive") {
            seen.push(s.payload().seq);
        }
        seen
    };
    assert_eq!((seqs(&read_x), seqs(&read_y)), (vec![10], vec![20]));
    let (cx, cy) = (in_x.counters(), in_y.counters());
    assert_eq!((cx.forwarded, cx.dropped()), (1, 0), "{cx:?}");
    assert_eq!((cy.forwarded, cy.dropped()), (1, 0), "{cy:?}");
    // Nothing else is queued on either: run x's message never reached run y's key.
    assert_eq!(in_y.pump(Duration::ZERO).expect("y"), 0);
    assert_eq!(in_x.pump(Duration::ZERO).expect("x"), 0);
    assert_eq!((in_x.counters(), in_y.counters()), (cx, cy));
}

#[test]
fn the_latency_baseline_measures_every_receiver() {
    let ep = free_tcp_endpoint().expect("free port");
    let m = bridge::latency::one_to_n(&ep, 2, 1000, Duration::from_millis(200)).expect("measured");
    assert_eq!(m.sent, 200);
    assert_eq!(m.lost(), 0, "{} of {}", m.histogram.len(), m.sent * 2);
    assert!(m.histogram.value_at_quantile(0.5) > 0);
}
