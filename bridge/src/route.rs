//! Which bridged services cross between which hosts, from the scenario's `[[hosts]]`: a
//! service crosses when one of its readers runs on another host than its single writer. Only
//! the sending host may send it, which is what the receiving side checks.
//!
//! The hosts form a star around the first host, the station's, as robots around a base
//! station's access point: every other host exchanges with the first alone. A service written
//! off the first host for readers on a third (the leader's broadcast, when the leader runs on a
//! robot of its own) goes to the first host, whose agent sends it on; so cutting a host's link
//! at the first host cuts it off from every host (docs/hosts.md, "What runs where").

use common::id::ProcessId;
use common::scenario::Scenario;

/// A hot-path service the bridge can carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Service {
    /// `robot/<id>/pose`: tracker → robot.
    Pose(usize),
    /// `robot/<id>/neighbours`: tracker → follower.
    Neighbours(usize),
    /// `robot/<id>/cmd`: robot → plant.
    Cmd(usize),
    /// `leader/state`: leader → followers.
    LeaderState,
    /// `station/fleet`: station → every process.
    Fleet,
    /// `mission`: station → leader.
    Mission,
}

impl Service {
    /// Its iceoryx2 name, as `common::services` opens it.
    pub fn name(self) -> String {
        use common::services;
        match self {
            Service::Pose(r) => services::pose(r).name,
            Service::Neighbours(r) => services::neighbours(r).name,
            Service::Cmd(r) => services::cmd(r).name,
            Service::LeaderState => services::leader_state().name,
            Service::Fleet => common::ipc::names::FLEET.to_string(),
            Service::Mission => services::mission().name,
        }
    }

    /// The robot whose service it is.
    pub fn robot(self) -> Option<usize> {
        match self {
            Service::Pose(r) | Service::Neighbours(r) | Service::Cmd(r) => Some(r),
            Service::LeaderState | Service::Fleet | Service::Mission => None,
        }
    }

    /// Its one writer (None: the station, on the first host), and its readers, in a fleet of
    /// `n` followers (None: the station's host, where the recorder and external clients read).
    pub fn ends(self, n: usize) -> (Option<ProcessId>, Vec<Option<ProcessId>>) {
        let (writer, readers) = self.processes(n);
        let mut readers: Vec<Option<ProcessId>> = readers.into_iter().map(Some).collect();
        if self == Service::LeaderState {
            readers.push(None);
        }
        (writer, readers)
    }

    fn processes(self, n: usize) -> (Option<ProcessId>, Vec<ProcessId>) {
        match self {
            Service::Pose(r) | Service::Neighbours(r) => {
                (Some(ProcessId::Tracker), vec![ProcessId::robot(r)])
            }
            Service::Cmd(r) => (Some(ProcessId::robot(r)), vec![ProcessId::Plant]),
            Service::LeaderState => (
                Some(ProcessId::Leader),
                (1..=n).map(ProcessId::Follower).collect(),
            ),
            Service::Fleet => (
                None,
                [ProcessId::Plant, ProcessId::Tracker]
                    .into_iter()
                    .chain((0..=n).map(ProcessId::robot))
                    .collect(),
            ),
            Service::Mission => (None, vec![ProcessId::Leader]),
        }
    }
}

/// A service that crosses hosts: sent by host `from` (indices into `[[hosts]]`), received by
/// each host of `to`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Crossing {
    pub service: Service,
    pub from: usize,
    pub to: Vec<usize>,
}

/// Every bridged service of the fleet, crossing or not.
pub fn services(n: usize) -> Vec<Service> {
    let mut all = vec![Service::LeaderState, Service::Fleet, Service::Mission];
    for r in 0..=n {
        all.push(Service::Pose(r));
        if r > 0 {
            all.push(Service::Neighbours(r));
        }
        all.push(Service::Cmd(r));
    }
    all
}

/// The services that cross hosts in `s`, each leg of the star once; none on one host.
pub fn crossings<C>(s: &Scenario<C>) -> Vec<Crossing> {
    let n = s.follower_count();
    // One look-up table: a fleet has up to 4099 processes and three times as many services.
    let placed: std::collections::HashMap<ProcessId, usize> = s
        .hosts
        .iter()
        .enumerate()
        .flat_map(|(i, h)| h.processes.iter().map(move |&p| (p, i)))
        .collect();
    let host = |p: Option<ProcessId>| p.map_or(Some(0), |p| placed.get(&p).copied());
    let mut out = vec![];
    for service in services(n) {
        let (writer, readers) = service.ends(n);
        let Some(from) = host(writer) else {
            continue;
        };
        let mut to: Vec<usize> = readers.into_iter().filter_map(host).collect();
        to.sort_unstable();
        to.dedup();
        to.retain(|&h| h != from);
        if to.is_empty() {
            continue;
        }
        if from == 0 {
            out.push(Crossing { service, from, to });
            continue;
        }
        out.push(Crossing {
            service,
            from,
            to: vec![0],
        });
        let onward: Vec<usize> = to.into_iter().filter(|&h| h != 0).collect();
        if !onward.is_empty() {
            out.push(Crossing {
                service,
                from: 0,
                to: onward,
            });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use common::scenario::Overrides;
    use std::path::Path;

    fn scenario(text: &str) -> Scenario {
        Scenario::parse(text, Path::new("t.toml"), &Overrides::default()).expect("valid")
    }

    #[test]
    fn one_host_has_no_crossings() {
        assert!(crossings(&scenario("[followers]\ncount = 3\n")).is_empty());
    }

    #[test]
    fn the_services_of_remote_robots_cross_and_nothing_else() {
        let s = scenario(
            "[followers]\ncount = 3\n[[hosts]]\nname = \"base\"\nprocesses = [\"plant\"]\n[[hosts]]\nname = \"shelf\"\nprocesses = [\"follower-2\", \"follower-3\"]\n",
        );
        let c = crossings(&s);
        let of = |service| c.iter().find(|x| x.service == service).cloned();
        for r in [2, 3] {
            let down = Some(Crossing {
                service: Service::Pose(r),
                from: 0,
                to: vec![1],
            });
            assert_eq!(of(Service::Pose(r)), down);
            let view = Some(Crossing {
                service: Service::Neighbours(r),
                from: 0,
                to: vec![1],
            });
            assert_eq!(of(Service::Neighbours(r)), view);
            let up = Some(Crossing {
                service: Service::Cmd(r),
                from: 1,
                to: vec![0],
            });
            assert_eq!(of(Service::Cmd(r)), up);
        }
        let leader = Some(Crossing {
            service: Service::LeaderState,
            from: 0,
            to: vec![1],
        });
        assert_eq!(of(Service::LeaderState), leader);
        let fleet = Some(Crossing {
            service: Service::Fleet,
            from: 0,
            to: vec![1],
        });
        assert_eq!(of(Service::Fleet), fleet);
        assert_eq!(c.len(), 8, "{c:?}");
        assert_eq!(Service::Cmd(3).name(), "robot/3/cmd");
    }

    /// The leader on a robot of its own (host 1), followers on it and on host 2: its broadcast
    /// goes to the first host only, which sends it on to host 2; its mission, pose and command
    /// go between it and the first host; no leg joins two hosts but the first.
    #[test]
    fn a_leader_off_the_first_host_reaches_a_third_through_the_first() {
        let s = scenario(
            "[followers]\ncount = 2\n[[hosts]]\nname = \"base\"\nprocesses = [\"plant\"]\n[[hosts]]\nname = \"bot\"\nprocesses = [\"leader\", \"follower-1\"]\n[[hosts]]\nname = \"shelf\"\nprocesses = [\"follower-2\"]\n",
        );
        let c = crossings(&s);
        let legs = |service| -> Vec<(usize, Vec<usize>)> {
            c.iter()
                .filter(|x| x.service == service)
                .map(|x| (x.from, x.to.clone()))
                .collect()
        };
        assert_eq!(
            legs(Service::LeaderState),
            [(1, vec![0]), (0, vec![2])],
            "{c:?}"
        );
        assert_eq!(legs(Service::Mission), [(0, vec![1])]);
        assert_eq!(legs(Service::Pose(0)), [(0, vec![1])]);
        assert_eq!(legs(Service::Cmd(0)), [(1, vec![0])]);
        assert_eq!(legs(Service::Fleet), [(0, vec![1, 2])]);
        assert_eq!(legs(Service::Cmd(2)), [(2, vec![0])]);
        assert!(
            c.iter().all(|x| x.from == 0 || x.to == [0]),
            "a leg between two hosts but the first: {c:?}"
        );
        assert_eq!(Service::Mission.name(), "mission");
    }

    /// The recorder and external clients read `leader/state` on the first host: a leader on a
    /// robot of its own sends it there even when all its followers are with it.
    #[test]
    fn the_leaders_broadcast_goes_to_the_first_host_without_followers_there() {
        let s = scenario(
            "[followers]\ncount = 2\n[[hosts]]\nname = \"base\"\nprocesses = [\"plant\"]\n[[hosts]]\nname = \"bot\"\nprocesses = [\"leader\", \"follower-1\", \"follower-2\"]\n",
        );
        let c = crossings(&s);
        let leader: Vec<_> = c
            .iter()
            .filter(|x| x.service == Service::LeaderState)
            .collect();
        let expected = Crossing {
            service: Service::LeaderState,
            from: 1,
            to: vec![0],
        };
        assert_eq!(leader, [&expected], "{c:?}");
        // Only the broadcast has the station's host among its readers.
        for service in services(2) {
            let (_, readers) = service.ends(2);
            let station_reads = readers.contains(&None);
            assert_eq!(
                station_reads,
                service == Service::LeaderState,
                "{service:?}"
            );
        }
    }

    #[test]
    fn every_robot_service_names_its_robot_and_the_others_none() {
        for r in [0, 1, 7] {
            assert_eq!(Service::Pose(r).robot(), Some(r));
            assert_eq!(Service::Neighbours(r).robot(), Some(r));
            assert_eq!(Service::Cmd(r).robot(), Some(r));
        }
        for s in [Service::LeaderState, Service::Fleet, Service::Mission] {
            assert_eq!(s.robot(), None, "{s:?}");
        }
    }

    /// The leader has a pose and commands but no neighbour view (the tracker sends views to
    /// followers only).
    #[test]
    fn the_services_are_a_pose_and_a_command_per_robot_and_a_view_per_follower() {
        let all = services(3);
        assert_eq!(all.len(), 3 + 2 * 4 + 3, "{all:?}");
        assert!(!all.contains(&Service::Neighbours(0)), "{all:?}");
        for r in 0..=3 {
            assert!(all.contains(&Service::Pose(r)) && all.contains(&Service::Cmd(r)));
            assert_eq!(all.contains(&Service::Neighbours(r)), r > 0);
        }
    }
}
