//! Faults of hosts (docs/faults.md, "Faults of hosts"): `kill` of a host's agent and everything
//! it runs, and `partition` and `heal` of its link, which the first host's agent cuts and
//! restores when the station asks on `agent/control`.

use common::doorbell::Rang;
use common::ipc::{self, Inbox, Svc};
use common::messages::{monotonic_ns, ControlReply, ControlRequest};
use common::process::RunError;
use common::scenario::{FaultAction, HostState};
use common::wake::{self, source, Ringer, WakeCtx, Waker};
use iceoryx2::port::publisher::Publisher;
use std::time::{Duration, Instant};

/// How long the first host's agent may take to cut or restore a link: it does so on its next
/// wake-up.
const ANSWER_WITHIN: Duration = Duration::from_secs(5);

/// The station's line to the first host's agent.
pub struct AgentLine {
    requests: Publisher<Svc, ControlRequest, ()>,
    replies: Inbox<ControlReply>,
    agent: Ringer,
    next_id: u64,
}

impl AgentLine {
    /// Opens the line once the agents are ready (the agent's doorbell exists then); None on
    /// one host.
    pub fn open(
        wake: &WakeCtx,
        node: &iceoryx2::node::Node<Svc>,
        agents: &crate::hosts::Agents,
    ) -> Result<Option<Self>, RunError> {
        if agents.is_empty() {
            return Ok(None);
        }
        let lim = &wake.limits;
        Ok(Some(AgentLine {
            requests: common::services::agent_control().publisher(node, lim)?,
            replies: common::services::agent_control_reply().inbox(node, lim)?,
            agent: Ringer::open_here(wake, node, wake::AGENT)?,
            next_id: 1,
        }))
    }

    /// Asks the agent to cut (partition) or restore (heal) the link of `host`, and waits until
    /// it has.
    pub fn ask(
        &mut self,
        (waker, rang): (&mut Waker, &mut Rang),
        host: &str,
        action: FaultAction,
    ) -> Result<(), RunError> {
        // Host names are at most `scenario::MAX_HOST_NAME` (32) bytes: they fit.
        let target = ControlRequest::target_field(host).unwrap_or_default();
        let id = self.next_id;
        self.next_id += 1;
        ipc::ctx(
            self.requests.send_copy(ControlRequest {
                id,
                target,
                action: action.control_code(),
                _pad: 0,
            }),
            || "sending agent/control".into(),
        )?;
        self.agent.ring_urgent(source::CONTROL)?;
        self.await_answer(waker, rang, id, host)
    }

    fn await_answer(
        &self,
        waker: &mut Waker,
        rang: &mut Rang,
        id: u64,
        host: &str,
    ) -> Result<(), RunError> {
        let deadline = Instant::now() + ANSWER_WITHIN;
        loop {
            let mut answer = None;
            self.replies.drain(|r| {
                if r.id == id {
                    answer = Some(r.result);
                }
            })?;
            match answer {
                Some(0) => return Ok(()),
                Some(_) => {
                    return Err(RunError::ChildFailed(format!(
                        "the first host's agent refused to cut or restore the link of host {host}; see its log"
                    )))
                }
                None => {}
            }
            if Instant::now() > deadline || ipc::termination_requested() {
                return Err(RunError::PeerLost(format!(
                    "the first host's agent did not answer within {} s about host {host}",
                    ANSWER_WITHIN.as_secs()
                )));
            }
            rang.clear(source::AGENT);
            waker.wait(1, Some(monotonic_ns() + 100_000_000), rang)?;
        }
    }
}

/// What the station knows of a host during a run: what the scenario's and hand-made faults
/// left of it (`planned`), and whether its link is lost (its agent's token gone, or it takes no
/// bundle: a frozen machine, a pulled cable). It is cut off while either holds, so a scheduled
/// heal that comes while the link is lost does not bring it back, and the link's return does
/// not end a scheduled partition.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HostCondition {
    pub planned: HostState,
    pub lost: bool,
}

/// What a fault of a host does now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Effect {
    /// Cut, restore or kill, and record it.
    Apply,
    /// Nothing: the host stays cut off, for this reason.
    Held(&'static str),
}

impl HostCondition {
    pub const UP: HostCondition = HostCondition {
        planned: HostState::Up,
        lost: false,
    };

    /// Whether a fault may act on one of the host's processes (the station reaches them).
    pub fn reachable(self) -> bool {
        self.planned.reachable() && !self.lost
    }

    /// The condition after `action`, and what it does, or why it cannot apply now.
    /// `unplanned`: the link's own loss (a partition) or return (a heal), or the agent's death
    /// (a kill, which ends the host as a planned one does).
    pub fn after(
        self,
        action: FaultAction,
        unplanned: bool,
    ) -> Result<(HostCondition, Effect), &'static str> {
        if self.planned == HostState::Dead {
            return Err("the host was killed before");
        }
        if !unplanned || action == FaultAction::Kill {
            let next = HostCondition {
                planned: self.planned.after(action)?,
                ..self
            };
            return Ok(match action {
                FaultAction::Heal if self.lost => (
                    next,
                    Effect::Held("its link is lost: it heals when the link comes back"),
                ),
                _ => (next, Effect::Apply),
            });
        }
        let next = HostCondition {
            lost: action == FaultAction::Partition,
            ..self
        };
        match (action, self.lost) {
            (FaultAction::Partition, false) => Ok((next, Effect::Apply)),
            (FaultAction::Heal, true) if self.planned == HostState::Cut => Ok((
                next,
                Effect::Held("its link is back, and a partition still cuts it"),
            )),
            (FaultAction::Heal, true) => Ok((next, Effect::Apply)),
            (FaultAction::Partition, true) => Err("its link is lost already"),
            (FaultAction::Heal, false) => Err("its link is not lost"),
            _ => Err("a link is lost or comes back, nothing else"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use FaultAction::{Heal, Kill, Partition};

    /// The conditions and effects of a sequence of (action, unplanned) from `UP`; a refused
    /// fault leaves the condition as it was.
    fn run(faults: &[(FaultAction, bool)]) -> Vec<Result<(bool, bool, Effect), &'static str>> {
        let mut c = HostCondition::UP;
        faults
            .iter()
            .map(|&(a, unplanned)| {
                c.after(a, unplanned).map(|(next, effect)| {
                    c = next;
                    (c.reachable(), c.lost, effect)
                })
            })
            .collect()
    }

    #[test]
    fn a_scheduled_partition_and_heal_alone_cut_and_restore() {
        use Effect::Apply;
        let got = run(&[(Partition, false), (Heal, false)]);
        assert_eq!(got, [Ok((false, false, Apply)), Ok((true, false, Apply))]);
    }

    #[test]
    fn a_scheduled_heal_while_the_link_is_lost_leaves_the_host_cut_off_until_it_comes_back() {
        use Effect::{Apply, Held};
        let got = run(&[
            (Partition, true),  // the link is lost
            (Partition, false), // a scheduled partition
            (Heal, false),      // its heal, while the link is still lost
            (Heal, true),       // the link comes back
        ]);
        let held = "its link is lost: it heals when the link comes back";
        assert_eq!(
            got,
            [
                Ok((false, true, Apply)),
                Ok((false, true, Apply)),
                Ok((false, true, Held(held))),
                Ok((true, false, Apply)),
            ]
        );
    }

    #[test]
    fn a_link_that_comes_back_during_a_scheduled_partition_does_not_end_it() {
        use Effect::{Apply, Held};
        let got = run(&[
            (Partition, false),
            (Partition, true),
            (Heal, true),
            (Heal, false),
        ]);
        let held = "its link is back, and a partition still cuts it";
        assert_eq!(
            got,
            [
                Ok((false, false, Apply)),
                Ok((false, true, Apply)),
                Ok((false, false, Held(held))),
                Ok((true, false, Apply)),
            ]
        );
    }

    #[test]
    fn what_does_not_fit_is_refused_and_a_killed_host_takes_nothing() {
        assert_eq!(run(&[(Heal, true)]), [Err("its link is not lost")]);
        assert_eq!(run(&[(Heal, false)]), [Err("the host is not partitioned")]);
        let twice = run(&[(Partition, true), (Partition, true)]);
        assert_eq!(twice[1], Err("its link is lost already"));
        let killed = run(&[
            (Partition, true),
            (Kill, false),
            (Heal, true),
            (Heal, false),
        ]);
        assert_eq!(killed[1], Ok((false, true, Effect::Apply)));
        assert_eq!(killed[2], Err("the host was killed before"));
        assert_eq!(killed[3], Err("the host was killed before"));
    }

    #[test]
    fn an_agents_death_kills_its_host_whatever_its_link() {
        use Effect::Apply;
        let dead = Err("the host was killed before");
        // The agent exits while all is well, or after its link was seen to close.
        assert_eq!(
            run(&[(Kill, true), (Heal, true), (Kill, true)]),
            [Ok((false, false, Apply)), dead, dead]
        );
        assert_eq!(
            run(&[(Partition, true), (Kill, true), (Heal, true)]),
            [Ok((false, true, Apply)), Ok((false, true, Apply)), dead]
        );
        // During a scheduled partition too, and nothing planned revives it.
        assert_eq!(
            run(&[(Partition, false), (Kill, true), (Heal, false)]),
            [Ok((false, false, Apply)), Ok((false, false, Apply)), dead]
        );
    }
}
