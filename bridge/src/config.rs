//! Zenoh configuration of a bridge: a peer that listens and connects only where it is told.
//! Multicast scouting would find (and be found by) any Zenoh process on the LAN, and gossip would
//! connect peers the scenario did not name, so both are off: the fleet's hosts are exactly the
//! endpoints given.

use crate::{zctx, BridgeError};
use zenoh::config::EndPoint;

/// A peer configuration listening on `listen` and connecting to `connect`, and nothing else.
pub fn config(listen: &[EndPoint], connect: &[EndPoint]) -> Result<zenoh::Config, BridgeError> {
    with_mode("peer", listen, connect)
}

/// A client of the peer at `connect`: the station's session, which reaches every agent through
/// the first host's (a peer routes for its clients).
pub fn client(connect: &[EndPoint]) -> Result<zenoh::Config, BridgeError> {
    with_mode("client", &[], connect)
}

fn with_mode(
    mode: &str,
    listen: &[EndPoint],
    connect: &[EndPoint],
) -> Result<zenoh::Config, BridgeError> {
    let mut c = zenoh::Config::default();
    let list = |eps: &[EndPoint]| {
        let quoted: Vec<String> = eps.iter().map(|e| format!("\"{e}\"")).collect();
        format!("[{}]", quoted.join(", "))
    };
    let settings = [
        ("mode", format!("\"{mode}\"")),
        ("listen/endpoints", list(listen)),
        ("connect/endpoints", list(connect)),
        ("scouting/multicast/enabled", "false".into()),
        ("scouting/gossip/enabled", "false".into()),
        // A listen endpoint that cannot be bound is a set-up error, not a retry loop.
        ("listen/exit_on_failure", "true".into()),
        // The low-latency transport writes a message on the caller's thread instead of handing
        // it to a batching task; it needs QoS off, on both ends.
        ("transport/unicast/lowlatency", "true".into()),
        ("transport/unicast/qos/enabled", "false".into()),
    ];
    for (key, value) in settings {
        zctx(c.insert_json5(key, &value), || {
            format!("config {key} = {value}")
        })?;
    }
    Ok(c)
}

/// Parses `tcp/127.0.0.1:7447` and the like.
pub fn endpoint(text: &str) -> Result<EndPoint, BridgeError> {
    text.parse()
        .map_err(|source: zenoh::Error| BridgeError::Endpoint {
            endpoint: text.to_string(),
            source: source.into(),
        })
}

/// `tcp/127.0.0.1:<port>` on a port the OS just handed out, for tests and benchmarks on one
/// machine. The port is free when this returns; another process could take it before Zenoh
/// binds it, which a test then reports as a listen error, never as a hang.
pub fn free_tcp_endpoint() -> Result<EndPoint, BridgeError> {
    let port = std::net::TcpListener::bind(("127.0.0.1", 0))
        .and_then(|l| l.local_addr())
        .map_err(BridgeError::FreePort)?
        .port();
    endpoint(&format!("tcp/127.0.0.1:{port}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_config_has_only_the_given_endpoints_and_no_scouting() {
        let a = endpoint("tcp/127.0.0.1:7001").expect("endpoint");
        let b = endpoint("tcp/127.0.0.1:7002").expect("endpoint");
        let c = config(std::slice::from_ref(&a), std::slice::from_ref(&b)).expect("config");
        let get = |k: &str| c.get_json(k).expect(k);
        assert_eq!(get("mode"), "\"peer\"");
        assert_eq!(get("listen/endpoints"), "[\"tcp/127.0.0.1:7001\"]");
        assert_eq!(get("connect/endpoints"), "[\"tcp/127.0.0.1:7002\"]");
        assert_eq!(get("scouting/multicast/enabled"), "false");
        assert_eq!(get("scouting/gossip/enabled"), "false");
    }

    #[test]
    fn a_bad_endpoint_is_named() {
        let e = endpoint("127.0.0.1")
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("127.0.0.1"), "{e}");
    }

    #[test]
    fn free_endpoints_are_tcp_on_loopback() {
        let e = free_tcp_endpoint().expect("a free port").to_string();
        assert!(e.starts_with("tcp/127.0.0.1:"), "{e}");
    }
}
