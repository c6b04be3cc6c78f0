//! What the bridge's test files share.

use bridge::{config, free_tcp_endpoint};
use zenoh::{Session, Wait};

/// Session `a` listens, `b` connects to it; nothing else is reachable.
pub fn sessions() -> (Session, Session) {
    let ep = free_tcp_endpoint().expect("free port");
    let a = zenoh::open(config(std::slice::from_ref(&ep), &[]).expect("config"))
        .wait()
        .expect("listening session");
    let b = zenoh::open(config(&[], std::slice::from_ref(&ep)).expect("config"))
        .wait()
        .expect("connecting session");
    (a, b)
}
