//! Costs of the hot path's building blocks, in one process: an iceoryx2 send_copy, a receive
//! that finds a sample, one that finds none, and a doorbell ring.
use common::ipc::{self, Limits};
use common::messages::*;
use std::time::Instant;

fn main() {
    let dir = std::env::temp_dir().join(format!("ipc-costs-{}", std::process::id()));
    let prefix = format!("rlcost{}_", std::process::id() % 100000);
    let cfg = ipc::run_config(&prefix, &dir).expect("config");
    let node = ipc::create_node(&cfg, "costs").expect("node");
    let lim = Limits::new(9);
    let publ = ipc::publisher::<Pose>(&node, &lim, "x/pose", lim.per_robot()).expect("pub");
    let sub = ipc::subscriber::<Pose>(&node, &lim, "x/pose", lim.per_robot()).expect("sub");
    let n = 200_000;
    let t = Instant::now();
    for i in 0..n {
        publ.send_copy(Pose {
            frame: i,
            ..Default::default()
        })
        .expect("send");
        let s = sub.receive().expect("recv").expect("a sample");
        std::hint::black_box(s.payload().frame);
    }
    let both = t.elapsed().as_nanos() as f64 / n as f64;
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(sub.receive().expect("recv").is_none());
    }
    let empty = t.elapsed().as_nanos() as f64 / n as f64;
    let notifier = ipc::notifier(&node, &lim, "x/event", lim.event_one_to_one()).expect("notifier");
    let t = Instant::now();
    for _ in 0..n {
        notifier.notify().expect("notify");
    }
    let notify = t.elapsed().as_nanos() as f64 / n as f64;
    println!("notify with no listener: {notify:.0} ns");
    let bells = common::doorbell::BellConfig::of(&cfg);
    let owner = common::doorbell::Doorbell::create(&bells, "doorbell-costs").expect("bell");
    let ring = common::doorbell::Bell::open(&bells, "doorbell-costs").expect("ring");
    let mut rang = common::doorbell::Rang::default();
    let t = Instant::now();
    for i in 0..n {
        ring.ring(16 + (i % 9) as usize);
        if i % 9 == 8 {
            owner.take(&mut rang);
        }
    }
    let bell = t.elapsed().as_nanos() as f64 / n as f64;
    let t = Instant::now();
    for _ in 0..n {
        std::hint::black_box(monotonic_ns());
    }
    let clock = t.elapsed().as_nanos() as f64 / n as f64;
    println!("send_copy + receive (1 sample): {both:.0} ns; receive of nothing: {empty:.0} ns; ring: {bell:.0} ns; clock read: {clock:.0} ns");
    drop(owner);
    let _ = std::fs::remove_dir_all(&dir);
}
