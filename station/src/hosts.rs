//! The hosts of a fleet on this machine (emulated hosts, docs/hosts.md): a domain, a key and an
//! agent per host, all started by the station. The first host's agent listens on a free
//! loopback port and every other host's agent connects to it, so each hop between hosts is one
//! Zenoh link; the processes of a host see only that host's iceoryx2 domain.

use crate::fleet::Fleet;
use common::domain::Domain;
use common::process::RunError;
use common::scenario::Scenario;
use std::path::Path;
use std::time::Duration;

/// Seconds an agent waits for the agents of the hosts it exchanges services with.
pub const AGENT_TIMEOUT: f64 = 30.0;

/// The agents of a run: none on one host, else one per host (member `i` runs host `i`).
pub struct Agents {
    pub fleet: Fleet<String>,
    /// Every host's domain, the first host's first.
    pub domains: Vec<(Domain, iceoryx2::config::Config)>,
    /// Where the first host's agent listens for the station.
    endpoint: String,
    /// The run folder, when the hosts have network namespaces (`crate::netns`) to remove.
    netns_of: Option<std::path::PathBuf>,
}

impl Drop for Agents {
    fn drop(&mut self) {
        if let Some(run_dir) = self.netns_of.take() {
            if self.fleet.members.iter().any(|m| m.alive()) {
                self.fleet.stop_all(Duration::from_secs(3));
            }
            crate::netns::remove(&run_dir);
        }
    }
}

impl Agents {
    /// Writes each host's domain config and key; the agents start with `spawn`.
    pub fn prepare(s: &Scenario, run_dir: &Path, run: &Domain) -> Result<Self, RunError> {
        let domains = run.install_hosts(run_dir, s)?;
        let mut fleet = Fleet::new(run_dir)?;
        if s.is_one_host() {
            let endpoint = String::new();
            return Ok(Agents {
                fleet,
                domains,
                endpoint,
                netns_of: None,
            });
        }
        common::run_folder::write_host_keys(run_dir, s.hosts.iter().map(|h| h.name.as_str()))?;
        let port = free_port()?;
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let nets = crate::netns::create(run_dir, &run.id(), s.hosts.len());
        let links = links_of(nets.as_deref(), s.hosts.len(), port);
        for (i, h) in s.hosts.iter().enumerate() {
            let mut args = vec![
                "agent".to_string(),
                "--run".into(),
                run_dir.display().to_string(),
                "--host".into(),
                h.name.clone(),
                "--timeout".into(),
                AGENT_TIMEOUT.to_string(),
            ];
            args.extend(links[i].clone());
            fleet.add(format!("agent-{}", h.name), "ringleader", args);
        }
        let netns_of = nets.map(|_| run_dir.to_path_buf());
        Ok(Agents {
            fleet,
            domains,
            endpoint,
            netns_of,
        })
    }

    /// Whether the hosts but the first run in network namespaces of their own.
    pub fn namespaced(&self) -> bool {
        self.netns_of.is_some()
    }

    /// The station's line to the agents, which launch the processes of their hosts; None on
    /// one host. `on_exit` rings the station when an agent reports an exit.
    pub fn exec_client(
        &self,
        s: &Scenario,
        run_dir: &Path,
    ) -> Result<Option<bridge::exec::ExecClient>, RunError> {
        if self.is_empty() {
            return Ok(None);
        }
        let keys = s
            .hosts
            .iter()
            .map(|h| {
                let key = common::run_folder::read_host_key(run_dir, &h.name)?;
                Ok((h.name.clone(), bridge::HostKey::from_bytes(key)))
            })
            .collect::<Result<Vec<_>, RunError>>()?;
        let run = bridge::RunKeys::new(&Domain::of_run(run_dir)?.id())?;
        let ring = || common::doorbell::ring_own_bell(common::wake::source::CHILD);
        Ok(Some(bridge::exec::ExecClient::open(
            &self.endpoint,
            &run,
            &keys,
            ring,
        )?))
    }

    pub fn is_empty(&self) -> bool {
        self.fleet.members.is_empty()
    }

    pub fn spawn(&mut self) -> Result<(), RunError> {
        for i in 0..self.fleet.members.len() {
            self.fleet.spawn(i)?;
        }
        Ok(())
    }

    /// The pid of the first host's agent: the writer of every remote robot's commands there.
    pub fn base_pid(&self) -> Option<u32> {
        self.fleet.members.first().and_then(|m| m.pid)
    }

    /// An agent that has exited, as an error naming its host and its log.
    pub fn failed(&mut self, run_dir: &Path) -> Option<RunError> {
        let i = self.fleet.poll().into_iter().next()?;
        let m = &self.fleet.members[i];
        Some(RunError::PeerLost(format!(
            "{} exited ({}); see {}/logs/{}.log",
            m.id,
            crate::describe(m.exit),
            run_dir.display(),
            m.id
        )))
    }

    /// Removes what dead nodes left in every host's domain (a restarted process must not trip
    /// over its predecessor's ports, whichever host it runs on).
    pub fn cleanup_dead_nodes(&self) {
        // A host in a namespace of its own has a private /dev/shm and iceoryx2 root: its agent
        // cleans up there.
        let hosts = if self.namespaced() {
            1
        } else {
            self.domains.len()
        };
        for (_, config) in self.domains.iter().take(hosts) {
            common::domain::cleanup_dead_nodes(config);
        }
    }

    /// A `kill` of host `h`: its agent dies at once, as the machine would.
    pub fn kill(&mut self, h: usize) {
        if h < self.fleet.members.len() {
            self.fleet.kill_and_reap(h);
        }
    }

    /// Removes host `h`'s iceoryx2 files once everything it ran is dead.
    pub fn remove_domain(&self, h: usize) {
        if let Some((d, config)) = self.domains.get(h) {
            common::domain::cleanup_dead_nodes(config);
            d.remove_checked(config, "a killed host");
        }
    }

    pub fn stop(&mut self) {
        self.fleet.stop_all(Duration::from_secs(3));
    }

    /// Removes every host's iceoryx2 files; only once no process of the run is alive.
    pub fn remove_domains(&self) -> common::domain::CleanupReport {
        let mut total = common::domain::CleanupReport::default();
        for (d, config) in &self.domains {
            total.add(&d.remove_checked(config, "the run"));
        }
        total
    }
}

/// A free port on loopback for the first host's agent.
fn free_port() -> Result<u16, RunError> {
    Ok(std::net::TcpListener::bind(("127.0.0.1", 0))
        .and_then(|l| l.local_addr())
        .map_err(RunError::io(
            "finding a free port for the first host's agent",
        ))?
        .port())
}

/// Each agent's Zenoh arguments: the first listens on loopback (for the station) and, with
/// namespaces, on its end of each host's link; every other connects to it there, from inside
/// its namespace.
fn links_of(nets: Option<&[crate::netns::HostNet]>, hosts: usize, port: u16) -> Vec<Vec<String>> {
    let at = |addr: &str| format!("tcp/{addr}:{port}");
    let mut base = vec!["--listen".to_string(), at("127.0.0.1")];
    let mut out = vec![];
    for k in 1..hosts {
        match nets.and_then(|n| n.get(k - 1)) {
            Some(n) => {
                base.extend(["--listen".to_string(), at(&n.outside)]);
                out.push(vec![
                    "--connect".into(),
                    at(&n.outside),
                    "--netns".into(),
                    n.name.clone(),
                ]);
            }
            None => out.push(vec!["--connect".into(), at("127.0.0.1")]),
        }
    }
    out.insert(0, base);
    out
}
