//! Every pub-sub service of a run, defined once: its name, its payload type and its settings,
//! so that the two ends of a link cannot open different things. `plant/state` and
//! `station/fleet`, which carry a header and a slice, are `ipc::open_plant_state` and
//! `ipc::open_fleet`.

use crate::ipc::{self, EventSpec, Inbox, IpcError, Limits, Outbox, PubFactory, PubSubSpec, Svc};
use crate::messages::*;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::{Node, ZeroCopySend};
use std::marker::PhantomData;

/// A pub-sub service carrying `T`, with the event service of the same name that wakes outside
/// observers where it has one.
pub struct Topic<T> {
    pub name: String,
    shape: fn(&Limits) -> PubSubSpec,
    event: fn(&Limits) -> EventSpec,
    payload: PhantomData<fn() -> T>,
}

impl<T: core::fmt::Debug + ZeroCopySend + Copy + 'static> Topic<T> {
    fn new(
        name: impl Into<String>,
        shape: fn(&Limits) -> PubSubSpec,
        event: fn(&Limits) -> EventSpec,
    ) -> Self {
        Topic {
            name: name.into(),
            shape,
            event,
            payload: PhantomData,
        }
    }

    pub fn spec(&self, lim: &Limits) -> PubSubSpec {
        (self.shape)(lim)
    }

    pub fn open(&self, node: &Node<Svc>, lim: &Limits) -> Result<PubFactory<T>, IpcError> {
        ipc::open_pubsub::<T>(node, lim, &self.name, self.spec(lim))
    }

    pub fn publisher(
        &self,
        node: &Node<Svc>,
        lim: &Limits,
    ) -> Result<Publisher<Svc, T, ()>, IpcError> {
        ipc::publisher(node, lim, &self.name, self.spec(lim))
    }

    pub fn subscriber(
        &self,
        node: &Node<Svc>,
        lim: &Limits,
    ) -> Result<Subscriber<Svc, T, ()>, IpcError> {
        ipc::subscriber(node, lim, &self.name, self.spec(lim))
    }

    /// A publisher and the notifier of the event service beside it.
    pub fn outbox(&self, node: &Node<Svc>, lim: &Limits) -> Result<Outbox<T>, IpcError> {
        Outbox::open(node, lim, &self.name, self.spec(lim), (self.event)(lim))
    }

    /// A subscriber and the listener of the event service beside it.
    pub fn inbox(&self, node: &Node<Svc>, lim: &Limits) -> Result<Inbox<T>, IpcError> {
        Inbox::open(node, lim, &self.name, self.spec(lim), (self.event)(lim))
    }
}

/// `robot/<id>/pose`: the tracker writes, the robot (and observers) read.
pub fn pose(robot: usize) -> Topic<Pose> {
    Topic::new(
        ipc::names::pose(robot),
        Limits::per_robot,
        Limits::event_one_to_one,
    )
}

/// `robot/<id>/neighbours`: a follower's range-sensor view, read beside its pose.
pub fn neighbours(robot: usize) -> Topic<Neighbours> {
    Topic::new(
        ipc::names::neighbours(robot),
        Limits::per_robot,
        Limits::event_one_to_one,
    )
}

/// `robot/<id>/cmd`: the robot writes, the plant reads.
pub fn cmd(robot: usize) -> Topic<Command> {
    Topic::new(
        ipc::names::cmd(robot),
        Limits::per_robot,
        Limits::event_one_to_one,
    )
}

/// `leader/state`: the leader's broadcast to every follower.
pub fn leader_state() -> Topic<LeaderState> {
    Topic::new(
        ipc::names::LEADER_STATE,
        Limits::broadcast,
        Limits::event_one_to_many,
    )
}

/// `mission`: the curve and gains, from the station to the leader alone (Assumption 1).
pub fn mission() -> Topic<Mission> {
    Topic::new(
        ipc::names::MISSION,
        Limits::mission,
        Limits::event_one_to_one,
    )
}

/// `tracker/ack`: a lockstep tick that published no frame, for the plant.
pub fn tracker_ack() -> Topic<TrackerAck> {
    Topic::new(
        ipc::names::TRACKER_ACK,
        Limits::per_robot,
        Limits::event_one_to_one,
    )
}

/// `plant/pause`: the lockstep plant stops at a tick for the station.
pub fn pause() -> Topic<PauseAt> {
    Topic::new(
        ipc::names::PAUSE,
        Limits::per_robot,
        Limits::event_one_to_one,
    )
}

/// `station/resume`: the station lets the plant go on.
pub fn resume() -> Topic<PauseAt> {
    Topic::new(
        ipc::names::RESUME,
        Limits::per_robot,
        Limits::event_one_to_one,
    )
}

/// `station/control`: faults by hand, from any number of `ringleader` commands.
pub fn control() -> Topic<ControlRequest> {
    Topic::new(
        ipc::names::CONTROL,
        Limits::control,
        Limits::event_one_to_many,
    )
}

/// `station/control-reply`: the station's answer to each request.
pub fn control_reply() -> Topic<ControlReply> {
    Topic::new(
        ipc::names::CONTROL_REPLY,
        Limits::control_reply,
        Limits::event_one_to_many,
    )
}

/// `recorder/progress`: how far a lockstep run's recorder has read.
pub fn recorder_progress() -> Topic<RecorderProgress> {
    Topic::new(
        ipc::names::RECORDER_PROGRESS,
        Limits::per_robot,
        Limits::event_one_to_one,
    )
}

/// `agent/rings`: rings for processes on other hosts, for the host's agent.
pub fn relay() -> Topic<RingNote> {
    Topic::new(ipc::names::RELAY, Limits::relay, Limits::event_one_to_one)
}

/// `agent/control`: the station asks the first host's agent to cut or restore a host's link
/// (`control_action::PARTITION`, `HEAL`; the target is the host's name).
pub fn agent_control() -> Topic<ControlRequest> {
    Topic::new(
        ipc::names::AGENT_CONTROL,
        Limits::per_robot,
        Limits::event_one_to_one,
    )
}

/// `agent/control-reply`: the agent's answer, once the link is as asked.
pub fn agent_control_reply() -> Topic<ControlReply> {
    Topic::new(
        ipc::names::AGENT_CONTROL_REPLY,
        Limits::per_robot,
        Limits::event_one_to_one,
    )
}
