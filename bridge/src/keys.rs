//! Zenoh key expressions of the bridged services: `ringleader/<run-id>/<service>`, the service
//! being its iceoryx2 name from `common::services` (`robot/3/cmd`, `leader/state`). The run id
//! keeps parallel runs on the same endpoints apart, as the iceoryx2 prefix does on one host.

use crate::BridgeError;
use common::services::Topic;
use zenoh::key_expr::KeyExpr;

/// The first chunk of every key of ringleader.
pub const ROOT: &str = "ringleader";

/// The keys of one run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RunKeys {
    run: String,
}

impl RunKeys {
    /// The keys of run `run_id` (a run's `Domain::id()`, 8 hex digits, or any 1 to 64 of
    /// a-z, A-Z, 0-9, '-', '_': one key chunk without wildcards or separators).
    pub fn new(run_id: &str) -> Result<Self, BridgeError> {
        let ok = |c: char| c.is_ascii_alphanumeric() || c == '-' || c == '_';
        if run_id.is_empty() || run_id.len() > 64 || !run_id.chars().all(ok) {
            return Err(BridgeError::RunId(run_id.to_string()));
        }
        Ok(RunKeys {
            run: run_id.to_string(),
        })
    }

    pub fn run_id(&self) -> &str {
        &self.run
    }

    /// The key of the service named `service` in this run.
    pub fn service(&self, service: &str) -> Result<KeyExpr<'static>, BridgeError> {
        let key = format!("{ROOT}/{}/{service}", self.run);
        KeyExpr::try_from(key.clone()).map_err(|source| BridgeError::Key {
            key,
            source: source.into(),
        })
    }

    /// The key of the service named `service` as sent to host `host` alone: a service read on
    /// several hosts goes to each on its own key, so that the sender knows when each has
    /// subscribed (`link::wait_matched`).
    pub fn to_host(&self, host: &str, service: &str) -> Result<KeyExpr<'static>, BridgeError> {
        self.service(&format!("to/{host}/{service}"))
    }

    /// The key of `topic` in this run.
    pub fn topic<T>(&self, topic: &Topic<T>) -> Result<KeyExpr<'static>, BridgeError> {
        self.service(&topic.name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::services;

    #[test]
    fn keys_are_the_service_names_under_the_run() {
        let k = RunKeys::new("0a1b2c3d").expect("run id");
        assert_eq!(k.run_id(), "0a1b2c3d");
        let key = k.topic(&services::cmd(3)).expect("key");
        assert_eq!(key.as_str(), "ringleader/0a1b2c3d/robot/3/cmd");
        let key = k.topic(&services::leader_state()).expect("key");
        assert_eq!(key.as_str(), "ringleader/0a1b2c3d/leader/state");
        let key = k.topic(&services::neighbours(7)).expect("key");
        assert_eq!(key.as_str(), "ringleader/0a1b2c3d/robot/7/neighbours");
    }

    #[test]
    fn run_ids_that_would_widen_the_key_are_refused() {
        for bad in [
            "",
            "*",
            "**",
            "a/b",
            "a$b",
            "a?b",
            "a#b",
            "a b",
            &"x".repeat(65),
        ] {
            assert!(RunKeys::new(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn two_runs_never_share_a_key() {
        let a = RunKeys::new("run-a").expect("a");
        let b = RunKeys::new("run-b").expect("b");
        let ka = a.topic(&services::pose(1)).expect("key");
        let kb = b.topic(&services::pose(1)).expect("key");
        assert!(!ka.intersects(&kb));
    }
}
