//! Host faults at the first host's agent (docs/faults.md, "Faults of hosts"): every other host
//! exchanges its services with the first host only, so cutting what this agent sends to a host
//! and what it accepts from it cuts that host off, both ways, as a pulled cable would. The
//! station asks on `agent/control`, and is answered once the cut holds, so that a lockstep
//! partition takes effect at its exact tick.

use crate::links::Hosts;
use common::ipc::{Inbox, Outbox};
use common::messages::{ControlReply, ControlRequest};
use common::process::RunError;
use common::scenario::FaultAction;
use common::wake::{self, Ringer, WakeCtx};
use std::sync::atomic::{AtomicBool, Ordering};

/// Which hosts' links are cut, by host index; read by the sending loop and Zenoh's callback.
pub struct Cuts(Vec<AtomicBool>);

impl Cuts {
    pub fn new(hosts: usize) -> Self {
        Cuts((0..hosts).map(|_| AtomicBool::new(false)).collect())
    }

    pub fn is_cut(&self, host: usize) -> bool {
        self.0.get(host).is_some_and(|c| c.load(Ordering::SeqCst))
    }

    pub(crate) fn set(&self, host: usize, cut: bool) {
        if let Some(c) = self.0.get(host) {
            c.store(cut, Ordering::SeqCst);
        }
    }
}

/// The station's requests and the agent's answers.
pub struct Control {
    requests: Inbox<ControlRequest>,
    replies: Outbox<ControlReply>,
    station: Ringer,
}

const APPLIED: u32 = 0;
const REFUSED: u32 = 1;

impl Control {
    pub fn open(
        wake: &WakeCtx,
        node: &iceoryx2::node::Node<common::ipc::Svc>,
    ) -> Result<Self, RunError> {
        let lim = &wake.limits;
        Ok(Control {
            requests: common::services::agent_control().inbox(node, lim)?,
            replies: common::services::agent_control_reply().outbox(node, lim)?,
            station: Ringer::open_here(wake, node, wake::STATION)?,
        })
    }

    /// Applies every pending request, then answers each.
    pub fn serve(&self, hosts: &Hosts, cuts: &Cuts) -> Result<(), RunError> {
        let mut pending = vec![];
        self.requests.drain(|r| pending.push(r))?;
        for r in &pending {
            let result = match apply(r, hosts, cuts) {
                Ok(()) => APPLIED,
                Err(why) => {
                    tracing::warn!(request = ?r, why, "host fault refused");
                    REFUSED
                }
            };
            self.replies.send(ControlReply {
                id: r.id,
                t: 0.0,
                result,
                _pad: 0,
            })?;
        }
        if !pending.is_empty() {
            self.station.ring_urgent(wake::source::AGENT)?;
        }
        Ok(())
    }
}

fn apply(r: &ControlRequest, hosts: &Hosts, cuts: &Cuts) -> Result<(), &'static str> {
    let end = r
        .target
        .iter()
        .position(|&b| b == 0)
        .unwrap_or(r.target.len());
    let name = std::str::from_utf8(&r.target[..end]).map_err(|_| "the host is not UTF-8")?;
    let host = hosts
        .names
        .iter()
        .position(|n| n == name)
        .filter(|&h| h != hosts.here)
        .ok_or("not another host of this fleet")?;
    let cut = match FaultAction::of_control_code(r.action) {
        Some(FaultAction::Partition) => true,
        Some(FaultAction::Heal) => false,
        _ => return Err("an agent cuts and restores links only"),
    };
    cuts.set(host, cut);
    tracing::warn!(
        host = name,
        cut,
        "link to host {}",
        if cut { "cut" } else { "restored" }
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testing::hosts;
    use common::messages::control_action;

    fn request(target: &[u8], action: u32) -> ControlRequest {
        let mut r = ControlRequest {
            id: 9,
            action,
            ..Default::default()
        };
        r.target[..target.len()].copy_from_slice(target);
        r
    }

    #[test]
    fn a_partition_cuts_another_hosts_link_and_a_heal_restores_it() {
        let (base, cuts) = (hosts(0), Cuts::new(3));
        let apply = |t: &[u8], a| apply(&request(t, a), &base, &cuts);
        assert_eq!(apply(b"shelf-b", control_action::PARTITION), Ok(()));
        assert_eq!((cuts.is_cut(1), cuts.is_cut(2)), (false, true));
        assert_eq!(apply(b"shelf-a", control_action::PARTITION), Ok(()));
        assert_eq!(apply(b"shelf-b", control_action::HEAL), Ok(()));
        assert_eq!((cuts.is_cut(1), cuts.is_cut(2)), (true, false));
        // A name that fills the whole field, with no NUL after it, is read whole: no host.
        assert!(apply(&[b'x'; 32], control_action::HEAL).is_err());
        assert!(!cuts.is_cut(3), "a host the fleet lacks is never cut");
    }

    #[test]
    fn what_an_agent_cannot_apply_is_refused_and_cuts_nothing() {
        let (base, cuts) = (hosts(0), Cuts::new(3));
        let apply = |t: &[u8], a| apply(&request(t, a), &base, &cuts);
        for (target, action, why) in [
            (
                &b"base"[..],
                control_action::PARTITION,
                "not another host of this fleet",
            ),
            (
                b"shelf-c",
                control_action::PARTITION,
                "not another host of this fleet",
            ),
            (
                b"shelf",
                control_action::PARTITION,
                "not another host of this fleet",
            ),
            (
                b"shelf-a",
                control_action::KILL,
                "an agent cuts and restores links only",
            ),
            (b"shelf-a", 99, "an agent cuts and restores links only"),
            (
                &[0xff, 0xfe][..],
                control_action::PARTITION,
                "the host is not UTF-8",
            ),
        ] {
            assert_eq!(apply(target, action), Err(why), "{target:?} {action}");
        }
        assert!((0..3).all(|h| !cuts.is_cut(h)));
    }
}
