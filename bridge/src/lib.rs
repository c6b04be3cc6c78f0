//! The bridge between hosts: the services that cross hosts, carried between a host's iceoryx2
//! domain and Zenoh (docs/hosts.md). Controllers never see Zenoh; only a host's agent links
//! this crate, and it is the only crate that links `zenoh`.
//!
//! - [`config`]: a Zenoh peer configuration with explicit endpoints and no scouting.
//! - [`keys`]: the key expression of every bridged service, scoped by run.
//! - [`wire`]: the checked encoding (header, origin tag, the messages' own bytes).
//! - [`route`]: which services cross between which hosts, from the scenario's `[[hosts]]`.
//! - [`link`]: iceoryx2 → Zenoh ([`link::Outbound`]) and Zenoh → iceoryx2 ([`link::Inbound`]),
//!   with the checks and their counters.
//! - [`runtime`]: Zenoh's thread pools folded into one thread for an agent.
//! - [`latency`]: bare Zenoh 1 → N latency, the baseline of a bridged hop.

pub mod config;
pub mod exec;
pub mod join;
pub mod keys;
pub mod latency;
pub mod link;
pub mod route;
pub mod runtime;
pub mod wire;

pub use config::{config, free_tcp_endpoint};
pub use keys::RunKeys;
pub use link::{Collector, Count, Counters, Delivery, Inbound, Outbound};
pub use wire::{DecodeError, HostKey, Opener, Sealer, Wire};

/// What can go wrong in the bridge's set-up or in moving a message; a message refused by its
/// checks is no error (it is counted, see [`link::Counters`]).
#[derive(Debug, thiserror::Error)]
pub enum BridgeError {
    #[error("zenoh: {what}")]
    Zenoh {
        what: String,
        #[source]
        source: ZenohCause,
    },
    #[error(transparent)]
    Ipc(#[from] common::ipc::IpcError),
    #[error("\"{endpoint}\" is not a Zenoh endpoint")]
    Endpoint {
        endpoint: String,
        #[source]
        source: ZenohCause,
    },
    #[error("run id \"{0}\" cannot be part of a Zenoh key: it needs 1 to 64 of a-z, A-Z, 0-9, '-' and '_'")]
    RunId(String),
    #[error("\"{key}\" is not a Zenoh key expression")]
    Key {
        key: String,
        #[source]
        source: ZenohCause,
    },
    #[error("no free TCP port on 127.0.0.1")]
    FreePort(#[source] std::io::Error),
    #[error("host {0} has no key in this keyring")]
    NoKey(usize),
    #[error("{0}")]
    Timeout(String),
    /// A put that failed on another thread, named there.
    #[error("{0}")]
    Put(String),
    #[error("host name \"{0}\" cannot be part of a Zenoh key: it needs 1 to 64 of a-z, A-Z, 0-9, '-' and '_'")]
    HostName(String),
    #[error("{0}")]
    Join(String),
    #[error("latency histogram")]
    Histogram(#[from] hdrhistogram::CreationError),
}

/// Wraps a Zenoh error with what was being done, keeping it as the source.
pub fn zctx<T>(r: zenoh::Result<T>, what: impl FnOnce() -> String) -> Result<T, BridgeError> {
    r.map_err(|source| BridgeError::Zenoh {
        what: what(),
        source: source.into(),
    })
}

/// A Zenoh error, shown by its message alone: Zenoh's own display ends with the file and line
/// of its source that raised it (`… at /root/.cargo/registry/…/endpoint.rs:615.`), which tells
/// a user nothing and names a path of the machine that built ringleader.
#[derive(Debug)]
pub struct ZenohCause(pub zenoh::Error);

impl From<zenoh::Error> for ZenohCause {
    fn from(e: zenoh::Error) -> Self {
        ZenohCause(e)
    }
}

impl std::fmt::Display for ZenohCause {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&without_location(&self.0.to_string()))
    }
}

impl std::error::Error for ZenohCause {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        self.0.source()
    }
}

/// `text` without Zenoh's ` at <file>.rs:<line>.`, wherever it stands (Zenoh nests the text of
/// one error in another's, each with its place).
fn without_location(text: &str) -> String {
    let (mut out, mut rest) = (String::new(), text);
    while let Some(i) = rest.find(" at ") {
        let after = &rest[i + 4..];
        let end = after
            .find(|c: char| c.is_whitespace() || c == ']')
            .unwrap_or(after.len());
        let place = &after[..end];
        let place = place.strip_suffix('.').unwrap_or(place);
        let located = place
            .rsplit_once(".rs:")
            .is_some_and(|(_, line)| !line.is_empty() && line.bytes().all(|b| b.is_ascii_digit()));
        let kept = if located { i } else { i + 4 };
        out.push_str(&rest[..kept]);
        rest = if located { &after[end..] } else { after };
    }
    out + rest
}

impl common::process::Failure for BridgeError {
    fn exit_code(&self) -> i32 {
        match self {
            BridgeError::Endpoint { .. }
            | BridgeError::RunId(_)
            | BridgeError::HostName(_)
            | BridgeError::Key { .. } => common::process::exit_code::CONFIG_INVALID,
            BridgeError::Timeout(_) => common::process::exit_code::PEER_LOST,
            _ => common::process::exit_code::FAILURE,
        }
    }
}

impl From<BridgeError> for common::process::RunError {
    fn from(e: BridgeError) -> Self {
        common::process::RunError::Stage(common::process::StageError::new(e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_zenoh_error_is_shown_without_the_place_in_zenohs_source() {
        let shown = config::endpoint("nonsense").expect_err("not an endpoint");
        let text = common::process::chain(&shown);
        assert!(
            text.starts_with("\"nonsense\" is not a Zenoh endpoint: "),
            "{text}"
        );
        assert!(text.contains("<protocol>/<address>"), "{text}");
        assert!(!text.contains(".rs:"), "{text}");
        let what = "Endpoints must be of the form <protocol>/<address>";
        assert_eq!(
            without_location(&format!("{what} at /a/b/endpoint.rs:615.")),
            what
        );
        let nested =
            "listener: [1.2.3.4:7: Cannot assign (os error 99) at /r/tcp.rs:61.] at /r/u.rs:287.";
        assert_eq!(
            without_location(nested),
            "listener: [1.2.3.4:7: Cannot assign (os error 99)]"
        );
        assert_eq!(without_location("met at noon"), "met at noon");
        assert_eq!(without_location("x at y.rs:12a."), "x at y.rs:12a.");
    }
}
