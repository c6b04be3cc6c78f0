//! Hosts on other machines (docs/hosts.md, "Real hosts"): the station hands the run to agents
//! that stand by there (`ringleader agent --name NAME --connect EP`), and takes back what they
//! wrote at the end (`bridge::join`).

use bridge::join::{self, Answer, Files, Finish, FleetKey, Invitation};
use bridge::{zctx, HostKey, RunKeys};
use common::domain::Domain;
use common::process::{files, RunError};
use common::scenario::Scenario;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::Wait;

/// How long an agent has to answer an invitation or a finish order.
const ANSWER_WITHIN: Duration = Duration::from_secs(10);
/// How long an agent has to end its host's part and send back its files.
const FINISH_WITHIN: Duration = Duration::from_secs(30);

/// The station's side of the hosts on other machines.
pub struct Remote {
    session: zenoh::Session,
    run: RunKeys,
    names: Vec<String>,
    /// Every host's key of this run, by host index (derived from the fleet key).
    keys: Vec<HostKey>,
    fleet: FleetKey,
    _handovers: Vec<zenoh::query::Queryable<()>>,
    links: LinkWatch,
    /// The hosts whose agents took the run.
    took: Vec<bool>,
}

/// The links of a run's hosts as the station sees them: each run agent's liveliness token and
/// the first host's agent's word that a host takes none of its bundles. Followed for hosts on
/// other machines, and for emulated hosts (docs/hosts.md, "A frozen peer").
pub struct LinkWatch {
    names: Vec<String>,
    /// Every appearance and going of a run agent's liveliness token, and every stall notice of
    /// the first host's agent, in order: a link that flaps between two looks is still seen.
    changes: Arc<Mutex<Vec<Seen>>>,
    _presence: [zenoh::pubsub::Subscriber<()>; 2],
    /// Hosts killed by a fault: their token's going is no failure.
    killed: Vec<bool>,
    /// Each host's link at the last `changes`.
    linked: Vec<Link>,
}

impl LinkWatch {
    /// Watches the hosts `names` of run `run` on `session`; `first` is the first host's key,
    /// under which its agent seals its stall notices.
    pub fn open(
        session: &zenoh::Session,
        run: &RunKeys,
        first: HostKey,
        names: Vec<String>,
    ) -> Result<Self, RunError> {
        let changes: Arc<Mutex<Vec<Seen>>> = Default::default();
        let queue = |token: Token| {
            let q = changes.clone();
            move |host: &str, there: bool| {
                if let Ok(mut q) = q.lock() {
                    q.push((host.to_string(), token, there));
                }
            }
        };
        let presence = [
            bridge::exec::watch_agents(session, run, queue(Token::Agent))?,
            join::watch_stalls(session, run, first, queue(Token::Stalled))?,
        ];
        let n = names.len();
        Ok(LinkWatch {
            names,
            changes,
            _presence: presence,
            killed: vec![false; n],
            linked: vec![Link::default(); n],
        })
    }

    /// The hosts whose link went or came back since the last call, as (host, up); a host
    /// killed by a fault is not one. A link goes when the agent's token goes (its session
    /// closes, or its link breaks: Zenoh's lease, 10 s, without a keep-alive) or the first
    /// host's agent says the host takes none of its bundles, and comes back when both are over.
    pub fn changes(&mut self) -> Vec<(usize, bool)> {
        let seen = match self.changes.lock() {
            Ok(mut q) => std::mem::take(&mut *q),
            Err(_) => return vec![],
        };
        transitions(seen, &self.names, &self.killed, &mut self.linked)
    }

    /// Host `h` is killed by a fault: its token's going is the kill's.
    pub fn killed(&mut self, h: usize) {
        if let Some(k) = self.killed.get_mut(h) {
            *k = true;
        }
    }

    /// Whether host `h`, not killed, had its link down at the last `changes`.
    fn is_down(&self, h: usize) -> bool {
        !self.killed[h] && !self.linked[h].up()
    }

    /// The hosts but the first whose link was down at the last `changes`.
    pub fn down_hosts(&self) -> Vec<usize> {
        (1..self.names.len()).filter(|&h| self.is_down(h)).collect()
    }
}

impl Remote {
    /// A client session through the first host's agent at `endpoint`, serving each remote
    /// host the files of the run it needs.
    /// `first_gone` says whether the first host's agent has exited (then it never listens).
    pub fn open(
        endpoint: &str,
        (s, run_dir): (&Scenario, &Path),
        fleet: FleetKey,
        first_gone: &mut dyn FnMut() -> bool,
    ) -> Result<Self, RunError> {
        let session = open_client(endpoint, first_gone)?;
        let run = RunKeys::new(&Domain::of_run(run_dir)?.id())?;
        let names: Vec<String> = s.hosts.iter().map(|h| h.name.clone()).collect();
        let keys = names
            .iter()
            .map(|n| {
                Ok(HostKey::from_bytes(common::run_folder::read_host_key(
                    run_dir, n,
                )?))
            })
            .collect::<Result<Vec<_>, RunError>>()?;
        let mut handovers = vec![];
        for name in names.iter().skip(1) {
            let handed = handed_files(run_dir, name)?;
            let first = keys[0].clone();
            let ke = join::handover_key(&run, name)?;
            let q = session
                .declare_queryable(ke.clone())
                .callback(move |q| {
                    if let Err(e) = join::reply(&q, &first, &handed) {
                        tracing::warn!(error = %e, "a handover not sent");
                    }
                })
                .wait();
            handovers.push(zctx(q, || format!("declaring {ke}"))?);
        }
        let links = LinkWatch::open(&session, &run, keys[0].clone(), names.clone())?;
        let took = vec![false; names.len()];
        Ok(Remote {
            session,
            run,
            names,
            keys,
            fleet,
            _handovers: handovers,
            links,
            took,
        })
    }

    /// Waits up to `wait` until every remote host's agent stands by, then invites each to the
    /// run; its agent waits `agent_timeout` seconds for the others.
    pub fn hand_over(
        &mut self,
        wait: Duration,
        agent_timeout: f64,
        listen: &[String],
    ) -> Result<(), RunError> {
        self.wait_standing_by(wait, listen)?;
        for (h, name) in self.names.iter().enumerate().skip(1) {
            let ke = join::standby_key(name)?;
            let inv = Invitation {
                ringleader: join::RINGLEADER.into(),
                wire: bridge::wire::VERSION,
                run_id: self.run.run_id().into(),
                host: name.clone(),
                first: self.names[0].clone(),
                timeout: agent_timeout,
            };
            let payload = join::seal(self.fleet.key(), ke.as_str(), &inv);
            let answer: Answer =
                join::ask(&self.session, &ke, payload, self.fleet.key(), ANSWER_WITHIN).map_err(
                    |e| {
                        RunError::PeerLost(format!(
                            "host {name}'s agent stands by but did not take the run ({e}); does it hold this station's fleet key?"
                        ))
                    },
                )?;
            if let Some(why) = answer.refused {
                return Err(RunError::PeerLost(format!(
                    "host {name}'s agent refused the run: {why}"
                )));
            }
            self.took[h] = true;
            tracing::info!(host = %name, ringleader = %answer.ringleader, "host took the run");
        }
        Ok(())
    }

    fn wait_standing_by(&self, wait: Duration, listen: &[String]) -> Result<(), RunError> {
        let deadline = Instant::now() + wait;
        loop {
            let there = self.standing_by()?;
            let missing: Vec<&str> = self
                .names
                .iter()
                .skip(1)
                .filter(|n| !there.contains(n))
                .map(String::as_str)
                .collect();
            if missing.is_empty() {
                return Ok(());
            }
            if Instant::now() >= deadline {
                let at = listen.first().map_or("tcp/HOST:PORT", String::as_str);
                return Err(RunError::PeerLost(format!(
                    "no agent stood by for host{} {} within {:.0} s: on each, start `ringleader agent --name {} --connect {at}` (with this machine's address for 0.0.0.0) and the same fleet key",
                    if missing.len() > 1 { "s" } else { "" },
                    missing.join(", "),
                    wait.as_secs_f64(),
                    missing[0],
                )));
            }
            std::thread::sleep(Duration::from_millis(200));
        }
    }

    /// The hosts whose agents stand by now (their machine and agent are there).
    fn standing_by(&self) -> Result<Vec<String>, RunError> {
        let all = join::standby_all()?;
        let replies = zctx(
            self.session
                .liveliness()
                .get(all.clone())
                .timeout(Duration::from_secs(1))
                .wait(),
            || format!("asking who stands by on {all}"),
        )?;
        let mut there = vec![];
        while let Ok(r) = replies.recv() {
            if let Ok(s) = r.result() {
                there.extend(s.key_expr().as_str().rsplit('/').next().map(String::from));
            }
        }
        Ok(there)
    }

    /// The remote hosts whose link went or came back since the last call
    /// ([`LinkWatch::changes`]).
    pub fn link_changes(&mut self) -> Vec<(usize, bool)> {
        self.links.changes()
    }

    /// The hosts that took the run and whose link is down at the last `link_changes`.
    pub fn lost_hosts(&self) -> Vec<usize> {
        (1..self.names.len())
            .filter(|&h| self.took[h] && self.links.is_down(h))
            .collect()
    }

    /// A `kill` of host `h`: its agent kills its host's agent and processes at once.
    pub fn kill(&mut self, h: usize) {
        self.links.killed(h);
        if let Err(e) = self.finish(h, true) {
            tracing::warn!(host = %self.names[h], "the kill of a remote host: {}", common::process::chain(&e));
        }
    }

    fn finish(&self, h: usize, kill: bool) -> Result<Files, RunError> {
        let ke = join::finish_key(&self.run, &self.names[h])?;
        let payload = join::seal(&self.keys[0], ke.as_str(), &Finish { kill });
        let within = if kill { ANSWER_WITHIN } else { FINISH_WITHIN };
        Ok(join::ask(
            &self.session,
            &ke,
            payload,
            &self.keys[h],
            within,
        )?)
    }

    /// Ends every remote host's part of the run and writes what each sends back into
    /// `run_dir`; a host that does not answer is named in a warning.
    pub fn finish_all(&self, run_dir: &Path) {
        // A host whose agent no longer stands by (its machine or agent lost) cannot answer.
        let there = self.standing_by().unwrap_or_else(|_| self.names.clone());
        for (h, name) in self.names.iter().enumerate().skip(1) {
            if !self.took[h] {
                continue;
            }
            if !there.contains(name) {
                tracing::warn!(host = %name, "the host's agent is gone: its files stay there");
                continue;
            }
            if self.links.is_down(h) {
                // Frozen, or cut off: it would not answer; its agent ends its part when the
                // first host's is gone.
                tracing::warn!(host = %name, "the host is lost to the run: its files stay there");
                continue;
            }
            match self.finish(h, false) {
                Ok(back) => write_back(run_dir, name, &back),
                Err(e) => tracing::warn!(
                    host = %name,
                    "the host's files did not come back: {}",
                    common::process::chain(&e)
                ),
            }
        }
    }
}

/// Which a change is of: a host's run agent's liveliness token, or the first host's agent's
/// word that the host takes none of its bundles (`bridge::join::Stall`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Token {
    Agent,
    Stalled,
}

/// A token change: (host name, which token, there).
type Seen = (String, Token, bool);

/// A host's link is up while its agent's token is there and it is not stalled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Link {
    agent: bool,
    stalled: bool,
}

impl Default for Link {
    fn default() -> Self {
        Link {
            agent: true,
            stalled: false,
        }
    }
}

impl Link {
    fn up(self) -> bool {
        self.agent && !self.stalled
    }
}

/// The changes of link among `seen`, against and into `linked`: a host of the run other than
/// the first, not killed, whose link goes up or down.
fn transitions(
    seen: Vec<Seen>,
    names: &[String],
    killed: &[bool],
    linked: &mut [Link],
) -> Vec<(usize, bool)> {
    let mut out = vec![];
    for (name, token, there) in seen {
        let Some(h) = names.iter().skip(1).position(|n| *n == name).map(|i| i + 1) else {
            continue;
        };
        if killed[h] {
            continue;
        }
        let was = linked[h].up();
        match token {
            Token::Agent => linked[h].agent = there,
            Token::Stalled => linked[h].stalled = there,
        }
        if linked[h].up() != was {
            out.push((h, !was));
        }
    }
    out
}

/// A client session of the first host's agent, which has just been started: its loopback port
/// is tried every 20 ms until it listens, for up to `ANSWER_WITHIN` or until the agent has
/// exited, so that Zenoh does not log a refused connection for each try.
fn open_client(
    endpoint: &str,
    first_gone: &mut dyn FnMut() -> bool,
) -> Result<zenoh::Session, RunError> {
    let addr = endpoint
        .strip_prefix("tcp/")
        .and_then(|a| a.parse::<std::net::SocketAddr>().ok());
    let deadline = Instant::now() + ANSWER_WITHIN;
    while let Some(a) = addr {
        if std::net::TcpStream::connect_timeout(&a, Duration::from_millis(100)).is_ok()
            || Instant::now() >= deadline
        {
            break;
        }
        if first_gone() {
            return Err(RunError::PeerLost(
                "the first host's agent has exited".into(),
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let config = bridge::config::client(&[bridge::config::endpoint(endpoint)?])?;
    Ok(zctx(zenoh::open(config).wait(), || {
        format!("opening the station's Zenoh session to {endpoint}")
    })?)
}

/// The files of the run folder a remote host needs: the fleet scenario and the domains.
fn handed_files(run_dir: &Path, name: &str) -> Result<Files, RunError> {
    let mut out = Files::default();
    for path in [
        files::FLEET_SCENARIO.to_string(),
        "config/iceoryx2.toml".into(),
        format!("config/iceoryx2-{name}.toml"),
    ] {
        let bytes = std::fs::read(run_dir.join(&path)).map_err(RunError::io(format!(
            "reading {}",
            run_dir.join(&path).display()
        )))?;
        out.files.push((path, bytes));
    }
    Ok(out)
}

/// Writes what host `name` sent back; a path it may not write is refused and named.
fn write_back(run_dir: &Path, name: &str, back: &Files) {
    for (path, bytes) in &back.files {
        if !join::returnable(path, name) {
            tracing::warn!(host = %name, path = %path, "a file sent back refused");
            continue;
        }
        let to = run_dir.join(path);
        let written = to
            .parent()
            .map_or(Ok(()), std::fs::create_dir_all)
            .and_then(|()| std::fs::write(&to, bytes));
        if let Err(e) = written {
            tracing::warn!(path = %to.display(), error = %e, "a file sent back not written");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flap_between_two_looks_is_a_loss_and_a_return_and_the_first_host_or_a_killed_one_is_none()
    {
        let names: Vec<String> = ["base", "shelf-a", "shelf-b"].map(String::from).to_vec();
        let mut linked = vec![Link::default(); 3];
        let ev = |v: &[(&str, bool)]| {
            v.iter()
                .map(|(n, u)| (n.to_string(), Token::Agent, *u))
                .collect()
        };
        // shelf-a went and came back between two looks; base and strangers are not hosts here.
        let seen = ev(&[
            ("shelf-a", false),
            ("base", false),
            ("x", false),
            ("shelf-a", true),
        ]);
        assert_eq!(
            transitions(seen, &names, &[false; 3], &mut linked),
            [(1, false), (1, true)]
        );
        // A token seen again while there changes nothing.
        assert_eq!(
            transitions(ev(&[("shelf-a", true)]), &names, &[false; 3], &mut linked),
            []
        );
        // A killed host's going is the kill's, not a loss.
        let killed = [false, false, true];
        assert_eq!(
            transitions(ev(&[("shelf-b", false)]), &names, &killed, &mut linked),
            []
        );
        assert_eq!(
            transitions(ev(&[("shelf-b", false)]), &names, &[false; 3], &mut linked),
            [(2, false)]
        );
        let up: Vec<bool> = linked.iter().map(|l| l.up()).collect();
        assert_eq!(up, [true, true, false]);
    }

    /// A stalled host is down until it takes its bundles again, and a host that is both gone
    /// and stalled is up only once both are over.
    #[test]
    fn a_stall_is_a_loss_until_it_ends_and_counts_beside_the_agents_token() {
        let names: Vec<String> = ["base", "shelf-a"].map(String::from).to_vec();
        let mut linked = vec![Link::default(); 2];
        let ev = |v: &[(Token, bool)]| {
            v.iter()
                .map(|(t, there)| ("shelf-a".to_string(), *t, *there))
                .collect()
        };
        let mut saw = |v: &[(Token, bool)]| transitions(ev(v), &names, &[false; 2], &mut linked);
        assert_eq!(saw(&[(Token::Stalled, true)]), [(1, false)]);
        assert_eq!(saw(&[(Token::Stalled, false)]), [(1, true)]);
        // Stalled, then its agent gone: the stall's end is no return.
        assert_eq!(
            saw(&[(Token::Stalled, true), (Token::Agent, false)]),
            [(1, false)]
        );
        assert_eq!(saw(&[(Token::Stalled, false)]), []);
        assert_eq!(saw(&[(Token::Agent, true)]), [(1, true)]);
    }
}
