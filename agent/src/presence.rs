//! Whether the peer agents are there, from Zenoh's liveliness: every agent holds a token, and
//! every agent watches the tokens of the run's others. A token goes when its session closes or
//! its link to this one breaks, so a link that Zenoh closed (a killed host, a message over the
//! transport's limit) is noticed, logged and reported, not only felt as silence.
//!
//! An agent that ends its part of the run in order (asked to stop) says so first with a second
//! token, `leaving/<host>`, so that its going is not reported as a closed link: a remote host
//! is finished before the first host's agent is asked to stop, and every one of its runs would
//! otherwise report the link to each remote host closed at its end.

use bridge::{zctx, BridgeError};
use common::report::LinkEvent;
use std::collections::HashSet;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::Wait;

pub struct Presence {
    _token: LivelinessToken,
    _watch: Subscriber<()>,
    _leaving_watch: Subscriber<()>,
    leaving_token: Option<LivelinessToken>,
    leaving_key: zenoh::key_expr::KeyExpr<'static>,
    events: Arc<Mutex<Vec<LinkEvent>>>,
}

impl Presence {
    pub fn declare(
        session: &zenoh::Session,
        hosts: &crate::links::Hosts,
        here: &str,
    ) -> Result<Self, BridgeError> {
        let run = &hosts.run;
        let token_key = run.service(&format!("agents/{here}"))?;
        let token = session.liveliness().declare_token(token_key.clone()).wait();
        let token = zctx(token, || {
            format!("declaring the liveliness token {token_key}")
        })?;
        let leaving: Arc<Mutex<HashSet<String>>> = Default::default();
        let marked = leaving.clone();
        let leaving_watch =
            bridge::exec::watch_liveliness(session, run, "leaving", move |peer, up| {
                if let Ok(mut l) = marked.lock() {
                    if up {
                        l.insert(peer.to_string());
                    }
                }
            })?;
        let events = Arc::new(Mutex::new(vec![]));
        let (seen, started, me) = (events.clone(), Instant::now(), here.to_string());
        let clock = hosts.clock.clone();
        let watch = bridge::exec::watch_agents(session, run, move |peer, up| {
            // Once this agent is asked to stop the run is ending, and its peers go with it.
            if peer == me || common::ipc::termination_requested() {
                return;
            }
            if !up && leaving.lock().is_ok_and(|l| l.contains(peer)) {
                tracing::info!(peer, "the agent of host {peer} ended its part of the run");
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
                    t: clock.now(),
                });
            }
        })?;
        Ok(Presence {
            _token: token,
            _watch: watch,
            _leaving_watch: leaving_watch,
            leaving_token: None,
            leaving_key: run.service(&format!("leaving/{here}"))?,
            events,
        })
    }

    /// Tells the peers that this agent ends its part in order, before its token goes (both go
    /// over the same link, in this order).
    pub fn leave(&mut self, session: &zenoh::Session) {
        let token = session
            .liveliness()
            .declare_token(self.leaving_key.clone())
            .wait();
        match token {
            Ok(t) => self.leaving_token = Some(t),
            Err(e) => tracing::warn!("declaring {}: {e}", self.leaving_key),
        }
    }

    /// Every appearance and disappearance of a peer so far, in order.
    pub fn events(&self) -> Vec<LinkEvent> {
        self.events.lock().map(|e| e.clone()).unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::hosts;

    /// `base` and `shelf-a` over a real Zenoh link, each with its presence declared.
    fn pair() -> [(zenoh::Session, Presence); 2] {
        let ep = bridge::free_tcp_endpoint().expect("a port");
        let open = |listen: &[_], connect: &[_]| {
            zenoh::open(bridge::config(listen, connect).expect("config"))
                .wait()
                .expect("session")
        };
        let base = open(std::slice::from_ref(&ep), &[]);
        let shelf = open(&[], &[ep]);
        let (hb, hs) = (hosts(0), hosts(1));
        let pb = Presence::declare(&base, &hb, "base").expect("base's presence");
        let ps = Presence::declare(&shelf, &hs, "shelf-a").expect("shelf-a's presence");
        [(base, pb), (shelf, ps)]
    }

    /// The peers and directions of `p`'s events, once it has `n` of them (or after 10 s).
    fn events_once(p: &Presence, n: usize) -> Vec<(String, bool)> {
        let deadline = Instant::now() + std::time::Duration::from_secs(10);
        while p.events().len() < n && Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        p.events().into_iter().map(|e| (e.peer, e.up)).collect()
    }

    #[test]
    fn a_peer_that_goes_without_leaving_is_a_closed_link() {
        let [(_base, pb), (shelf, ps)] = pair();
        let up = ("shelf-a".to_string(), true);
        assert_eq!(events_once(&pb, 1), vec![up.clone()]);
        assert_eq!(events_once(&ps, 1), vec![("base".to_string(), true)]);
        drop((ps, shelf));
        let events = events_once(&pb, 2);
        assert_eq!(events, vec![up, ("shelf-a".to_string(), false)]);
        assert!(pb.events().windows(2).all(|w| w[0].at_s <= w[1].at_s));
    }

    #[test]
    fn a_peer_that_leaves_first_is_no_closed_link() {
        let [(_base, pb), (shelf, mut ps)] = pair();
        assert_eq!(events_once(&pb, 1), vec![("shelf-a".to_string(), true)]);
        ps.leave(&shelf);
        // The leaving token travels ahead of the token's going, over the same link.
        drop((ps, shelf));
        std::thread::sleep(std::time::Duration::from_millis(500));
        assert_eq!(events_once(&pb, 1), vec![("shelf-a".to_string(), true)]);
    }
}
