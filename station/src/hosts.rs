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

/// How a run reaches hosts on other machines (`ringleader run --agents remote`).
#[derive(Debug, Clone)]
pub struct RemoteHosts {
    /// Where the first host's agent listens for the other hosts' agents.
    pub listen: Vec<String>,
    pub fleet_key: [u8; 32],
    /// How long to wait for every host's agent to stand by.
    pub wait: Duration,
}

/// The agents of a run: none on one host, else one per host (member `i` runs host `i`); with
/// remote hosts only the first host's agent is a member, the others stand by elsewhere.
pub struct Agents {
    pub fleet: Fleet<String>,
    /// Every host's domain, the first host's first.
    pub domains: Vec<(Domain, iceoryx2::config::Config)>,
    /// Where the first host's agent listens for the station.
    endpoint: String,
    /// The run folder, when the hosts have network namespaces (`crate::netns`) to remove.
    netns_of: Option<std::path::PathBuf>,
    /// Hosts on other machines: how to reach them, then the line to them once handed over.
    remote: Option<(RemoteHosts, Option<crate::remote::Remote>)>,
    /// Emulated hosts' links (opened by `exec_client`).
    emulated: Option<crate::remote::LinkWatch>,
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
    pub fn prepare(
        s: &Scenario,
        run_dir: &Path,
        run: &Domain,
        remote: Option<&RemoteHosts>,
    ) -> Result<Self, RunError> {
        let domains = run.install_hosts(run_dir, s)?;
        let mut fleet = Fleet::new(run_dir)?;
        if s.is_one_host() {
            let endpoint = String::new();
            return Ok(Agents {
                fleet,
                domains,
                endpoint,
                netns_of: None,
                remote: None,
                emulated: None,
            });
        }
        let names = s.hosts.iter().map(|h| h.name.as_str());
        let id = run.id();
        match remote {
            Some(r) => {
                let fleet_key = bridge::join::FleetKey::from_bytes(r.fleet_key);
                common::run_folder::write_host_keys(run_dir, names, |h| {
                    *fleet_key.host_key(&id, h).bytes()
                })?
            }
            None => common::run_folder::write_host_keys(run_dir, names, |_| rand::random())?,
        }
        let port = free_port()?;
        let endpoint = format!("tcp/127.0.0.1:{port}");
        let nets = match remote {
            Some(_) => None,
            None => crate::netns::create(run_dir, &id, s.hosts.len()),
        };
        let mut links = links_of(nets.as_deref(), s.hosts.len(), port);
        let mut timeout = AGENT_TIMEOUT;
        if let Some(r) = remote {
            links.truncate(1);
            for l in &r.listen {
                links[0].extend(["--listen".to_string(), l.clone()]);
            }
            timeout += r.wait.as_secs_f64();
        }
        for (i, h) in s.hosts.iter().enumerate().take(links.len()) {
            let mut args = common::launch::agent_args(run_dir, &h.name, timeout);
            args.extend(links[i].clone());
            fleet.add(format!("agent-{}", h.name), "ringleader", args);
        }
        let netns_of = nets.map(|_| run_dir.to_path_buf());
        Ok(Agents {
            fleet,
            domains,
            endpoint,
            netns_of,
            remote: remote.map(|r| (r.clone(), None)),
            emulated: None,
        })
    }

    /// How long the first host's agent may take to be ready: with remote hosts, their agents
    /// must first stand by.
    pub fn ready_within(&self) -> Duration {
        let wait = self.remote.as_ref().map_or(Duration::ZERO, |(r, _)| r.wait);
        Duration::from_secs_f64(AGENT_TIMEOUT + 10.0) + wait
    }

    /// Hands the run to the agents standing by on other machines, if any; after `spawn`.
    pub fn hand_over(&mut self, s: &Scenario, run_dir: &Path) -> Result<(), RunError> {
        let Agents {
            fleet,
            endpoint,
            remote,
            ..
        } = &mut *self;
        let Some((r, line)) = remote.as_mut() else {
            return Ok(());
        };
        let fleet_key = bridge::join::FleetKey::from_bytes(r.fleet_key);
        let opened = crate::remote::Remote::open(endpoint, (s, run_dir), fleet_key, &mut || {
            fleet.poll_one(0)
        });
        let remote = match opened {
            Ok(o) => line.insert(o),
            // An agent that could not listen where it was asked to says why in its log.
            Err(e) => return Err(self.failed(run_dir).unwrap_or(e)),
        };
        // Kept if a host refuses: those that took the run are finished at the stop.
        remote.hand_over(r.wait, AGENT_TIMEOUT, &r.listen)
    }

    /// Whether the hosts but the first are on other machines (`--agents remote`).
    pub fn remote(&self) -> bool {
        self.remote.is_some()
    }

    /// Hosts whose link is down now (cut off, or frozen): emulated ones, or remote ones that
    /// took the run.
    pub fn lost_hosts(&mut self) -> Vec<usize> {
        if let Some(w) = self.emulated.as_ref() {
            return w.down_hosts();
        }
        self.remote_line()
            .map(|r| r.lost_hosts())
            .unwrap_or_default()
    }

    /// Hosts whose link went or came back since the last call, as (host, up): remote hosts,
    /// and emulated ones once `exec_client` has opened the line.
    pub fn link_changes(&mut self) -> Vec<(usize, bool)> {
        if let Some(w) = self.emulated.as_mut() {
            return w.changes();
        }
        self.remote_line()
            .map(crate::remote::Remote::link_changes)
            .unwrap_or_default()
    }

    fn remote_line(&mut self) -> Option<&mut crate::remote::Remote> {
        self.remote.as_mut().and_then(|(_, l)| l.as_mut())
    }

    /// The hosts whose iceoryx2 domains are on this machine.
    fn local_hosts(&self) -> usize {
        if self.namespaced() || self.remote.is_some() {
            1
        } else {
            self.domains.len()
        }
    }

    /// Whether the hosts but the first run in network namespaces of their own.
    pub fn namespaced(&self) -> bool {
        self.netns_of.is_some()
    }

    /// The station's line to the agents, which launch the processes of their hosts; None on
    /// one host. `on_exit` rings the station when an agent reports an exit. Over emulated
    /// hosts, their links are followed on the same session as remote hosts' are: a host that
    /// takes none of its bundles, or whose agent's token goes, is cut off until it is back
    /// (docs/hosts.md, "A frozen peer").
    pub fn exec_client(
        &mut self,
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
        let client = bridge::exec::ExecClient::open(&self.endpoint, &run, &keys, ring)?;
        if self.remote.is_none() {
            let names = keys.iter().map(|(n, _)| n.clone()).collect();
            let first = keys[0].1.clone();
            let w = crate::remote::LinkWatch::open(client.session(), &run, first, names)?;
            self.emulated = Some(w);
        }
        Ok(Some(client))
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

    /// An agent that has exited, as an error naming its host, its log and the error it gave.
    pub fn failed(&mut self, run_dir: &Path) -> Option<RunError> {
        let h = self.exited().into_iter().next()?;
        Some(RunError::PeerLost(self.exit_of(h, run_dir)))
    }

    /// The hosts whose agents have exited since the last call (an agent's index is its host's).
    pub fn exited(&mut self) -> Vec<usize> {
        self.fleet.poll()
    }

    /// Whether host `h`'s agent ended by a signal (killed, or crashed on one), not by itself.
    pub fn killed_by_signal(&self, h: usize) -> bool {
        use std::os::unix::process::ExitStatusExt;
        self.fleet.members[h]
            .exit
            .is_some_and(|e| e.signal().is_some())
    }

    /// How host `h`'s agent ended: its exit, the error it gave and its log.
    pub fn exit_of(&self, h: usize, run_dir: &Path) -> String {
        let m = &self.fleet.members[h];
        let log = run_dir.join(format!("logs/{}.log", m.id));
        let said = last_error_in(&log).map_or(String::new(), |e| format!(": {e}"));
        format!(
            "{} exited ({}){said}; see {}",
            m.id,
            crate::describe(m.exit),
            log.display()
        )
    }

    /// Removes what dead nodes left in every host's domain (a restarted process must not trip
    /// over its predecessor's ports, whichever host it runs on).
    pub fn cleanup_dead_nodes(&self) {
        // A host in a namespace of its own, or on another machine, has a private /dev/shm and
        // iceoryx2 root: its agent cleans up there.
        for (_, config) in self.domains.iter().take(self.local_hosts()) {
            common::domain::cleanup_dead_nodes(config);
        }
    }

    /// A `kill` of host `h`: its agent dies at once, as the machine would.
    pub fn kill(&mut self, h: usize) {
        if let Some(w) = self.emulated.as_mut() {
            w.killed(h);
        }
        if let Some(r) = self.remote_line().filter(|_| h > 0) {
            r.kill(h);
        } else if h < self.fleet.members.len() {
            self.fleet.kill_and_reap(h);
        }
    }

    /// Removes host `h`'s iceoryx2 files once everything it ran is dead.
    pub fn remove_domain(&self, h: usize) {
        if let Some((d, config)) = self.domains.get(h).filter(|_| h < self.local_hosts()) {
            common::domain::cleanup_dead_nodes(config);
            d.remove_checked(config, "a killed host");
        }
    }

    /// Ends every agent; hosts on other machines first, through the first host's agent,
    /// sending back what they wrote into `run_dir`.
    pub fn stop(&mut self, run_dir: &Path) {
        if let Some(r) = self.remote_line() {
            r.finish_all(run_dir);
        }
        self.fleet.stop_all(Duration::from_secs(3));
    }

    /// Removes every host's iceoryx2 files; only once no process of the run is alive.
    pub fn remove_domains(&self) -> common::domain::CleanupReport {
        let mut total = common::domain::CleanupReport::default();
        // A remote host's domain is on its machine, and its agent removes it there.
        let here = if self.remote.is_some() {
            1
        } else {
            self.domains.len()
        };
        for (d, config) in self.domains.iter().take(here) {
            total.add(&d.remove_checked(config, "the run"));
        }
        total
    }
}

/// The error a ringleader process printed last in its log (`ringleader: error: …`).
fn last_error_in(log: &Path) -> Option<String> {
    let text = std::fs::read_to_string(log).ok()?;
    let line = text
        .lines()
        .rev()
        .find(|l| l.starts_with("ringleader: error: "))?;
    Some(line.trim_start_matches("ringleader: error: ").to_string())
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
