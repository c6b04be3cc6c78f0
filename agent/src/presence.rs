//! Whether the peer agents are there, from Zenoh's liveliness: every agent holds a token, and
//! every agent watches the tokens of the run's others. A token goes when its session closes or
//! its link to this one breaks, so a link that Zenoh closed (a killed host, a message over the
//! transport's limit) is noticed, logged and reported, not only felt as silence.

use bridge::{zctx, BridgeError, RunKeys};
use common::report::LinkEvent;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::Wait;

pub struct Presence {
    _token: LivelinessToken,
    _watch: Subscriber<()>,
    events: Arc<Mutex<Vec<LinkEvent>>>,
}

impl Presence {
    pub fn declare(
        session: &zenoh::Session,
        run: &RunKeys,
        here: &str,
    ) -> Result<Self, BridgeError> {
        let token_key = run.service(&format!("agents/{here}"))?;
        let token = session.liveliness().declare_token(token_key.clone()).wait();
        let token = zctx(token, || {
            format!("declaring the liveliness token {token_key}")
        })?;
        let events = Arc::new(Mutex::new(vec![]));
        let (seen, started, me) = (events.clone(), Instant::now(), here.to_string());
        let watch = bridge::exec::watch_agents(session, run, move |peer, up| {
            // Once this agent is asked to stop the run is ending, and its peers go with it.
            if peer == me || common::ipc::termination_requested() {
                return;
            }
            if up {
                tracing::info!(peer, "the agent of host {peer} is there");
            } else {
                tracing::warn!(peer, "the link to host {peer} closed");
            }
            if let Ok(mut e) = seen.lock() {
                e.push(LinkEvent {
                    peer: peer.to_string(),
                    up,
                    at_s: started.elapsed().as_secs_f64(),
                });
            }
        })?;
        Ok(Presence {
            _token: token,
            _watch: watch,
            events,
        })
    }

    /// Every appearance and disappearance of a peer so far, in order.
    pub fn events(&self) -> Vec<LinkEvent> {
        self.events.lock().map(|e| e.clone()).unwrap_or_default()
    }
}
