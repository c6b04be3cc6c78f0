//! Faults of hosts (docs/faults.md, "Faults of hosts"): `kill` of a host's agent and everything
//! it runs, and `partition` and `heal` of its link, which the first host's agent cuts and
//! restores when the station asks on `agent/control`.

use common::doorbell::Rang;
use common::ipc::{self, Inbox, Svc};
use common::messages::{monotonic_ns, ControlReply, ControlRequest};
use common::process::RunError;
use common::scenario::FaultAction;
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
