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
        source: zenoh::Error,
    },
    #[error(transparent)]
    Ipc(#[from] common::ipc::IpcError),
    #[error("\"{endpoint}\" is not a Zenoh endpoint")]
    Endpoint {
        endpoint: String,
        #[source]
        source: zenoh::Error,
    },
    #[error("run id \"{0}\" cannot be part of a Zenoh key: it needs 1 to 64 of a-z, A-Z, 0-9, '-' and '_'")]
    RunId(String),
    #[error("\"{key}\" is not a Zenoh key expression")]
    Key {
        key: String,
        #[source]
        source: zenoh::Error,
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
        source,
    })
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
