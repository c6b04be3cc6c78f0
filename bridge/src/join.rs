//! Real hosts (docs/hosts.md, "Real hosts"): how a station hands a run to agents on other
//! machines, and takes back what they wrote.
//!
//! An agent started as `ringleader agent --name NAME --connect EP` stands by: it holds a
//! liveliness token on `ringleader/standby/NAME` and answers invitations there. Every machine of
//! a fleet holds the same fleet key (`ringleader keygen`, copied by the user, as an SSH key is);
//! a run's host keys derive from it and the run id, so no key ever crosses the network.
//!
//! - Invitation (station → agent, a query on `standby/NAME`, sealed under the fleet key): the
//!   run id, the host, and both sides' versions. The answer, sealed the same way, accepts or
//!   refuses with a reason (another version, busy with another run).
//! - Handover (agent → station, a query on `<run>/handover/NAME`): the files of the run the host
//!   needs (fleet scenario, domains), sealed under the first host's key of the run.
//! - Finish (station → agent, on `<run>/finish/NAME`, under the first host's key): end the run,
//!   or kill it at once (a `kill` fault of the host); the answer carries what the host wrote
//!   (logs, latency, the agent's report), sealed under the host's key.
//!
//! Every answer is a blob cut into sealed chunks of at most `CHUNK` bytes, one Zenoh reply each:
//! the low-latency transport closes a link on a message over 64 KiB.

use crate::keys::ROOT;
use crate::wire::HostKey;
use crate::{zctx, BridgeError};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;
use std::time::{Duration, Instant};
use zenoh::key_expr::KeyExpr;
use zenoh::query::{ConsolidationMode, Query};
use zenoh::Wait;

/// This ringleader's version: both sides of a run must run the same.
pub const RINGLEADER: &str = env!("CARGO_PKG_VERSION");
/// The largest chunk of an answer.
pub const CHUNK: usize = 16 * 1024;

/// The secret every machine of a fleet shares.
#[derive(Debug, Clone)]
pub struct FleetKey(HostKey);

impl FleetKey {
    pub fn from_bytes(bytes: [u8; 32]) -> Self {
        FleetKey(HostKey::from_bytes(bytes))
    }

    /// Host `host`'s key in run `run_id`.
    pub fn host_key(&self, run_id: &str, host: &str) -> HostKey {
        self.0.derive(&format!("host/{run_id}/{host}"))
    }

    pub fn key(&self) -> &HostKey {
        &self.0
    }
}

/// `$RINGLEADER_FLEET_KEY`, else `~/.config/ringleader/fleet.key`.
pub fn default_fleet_key_path() -> PathBuf {
    fleet_key_path(
        std::env::var_os("RINGLEADER_FLEET_KEY"),
        std::env::var_os("HOME"),
    )
}

/// The fleet key's path given `$RINGLEADER_FLEET_KEY` and `$HOME` (the working folder without
/// either).
fn fleet_key_path(
    explicit: Option<std::ffi::OsString>,
    home: Option<std::ffi::OsString>,
) -> PathBuf {
    if let Some(p) = explicit {
        return PathBuf::from(p);
    }
    let home = home.map_or_else(|| PathBuf::from("."), PathBuf::from);
    home.join(".config/ringleader/fleet.key")
}

fn key(text: String) -> Result<KeyExpr<'static>, BridgeError> {
    KeyExpr::try_from(text.clone()).map_err(|source| BridgeError::Key {
        key: text,
        source: source.into(),
    })
}

/// Where host `name`'s agent stands by. A name that would widen the key is refused.
pub fn standby_key(name: &str) -> Result<KeyExpr<'static>, BridgeError> {
    crate::keys::RunKeys::new(name).map_err(|_| BridgeError::HostName(name.to_string()))?;
    key(format!("{ROOT}/standby/{name}"))
}

/// Every standing-by agent's key.
pub fn standby_all() -> Result<KeyExpr<'static>, BridgeError> {
    key(format!("{ROOT}/standby/*"))
}

pub fn handover_key(run: &crate::RunKeys, host: &str) -> Result<KeyExpr<'static>, BridgeError> {
    run.service(&format!("handover/{host}"))
}

pub fn finish_key(run: &crate::RunKeys, host: &str) -> Result<KeyExpr<'static>, BridgeError> {
    run.service(&format!("finish/{host}"))
}

/// Where the first host's agent tells the station that host `host` takes none of its bundles,
/// or takes them again.
pub fn stall_key(run: &crate::RunKeys, host: &str) -> Result<KeyExpr<'static>, BridgeError> {
    run.service(&format!("stalled/{host}"))
}

/// The first host's agent's word on a host that stopped taking its bundles (a frozen machine,
/// a pulled cable): sealed under the first host's key, numbered so that a replay is refused.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stall {
    pub stalled: bool,
    /// One more than the last notice about any host.
    pub seq: u64,
}

/// Follows the first host's agent's [`Stall`]s: `on_change(host, stalled)` runs in Zenoh's
/// thread for each that opens under `first` (the first host's key) and is newer than the last.
/// A put, not a liveliness token: a token's declaration goes to every peer, the stalled one
/// too, and waits on its link.
pub fn watch_stalls(
    session: &zenoh::Session,
    run: &crate::RunKeys,
    first: HostKey,
    on_change: impl Fn(&str, bool) + Send + Sync + 'static,
) -> Result<zenoh::pubsub::Subscriber<()>, BridgeError> {
    let all = run.service("stalled/*")?;
    let last = std::sync::Mutex::new(0u64);
    let watch = session
        .declare_subscriber(all.clone())
        .callback(move |sample| {
            let ke = sample.key_expr().as_str();
            let Some(host) = ke.rsplit('/').next() else {
                return;
            };
            match open::<Stall>(&first, ke, &sample.payload().to_bytes()) {
                Ok(s) => {
                    let Ok(mut last) = last.lock() else { return };
                    if s.seq > *last {
                        *last = s.seq;
                        on_change(host, s.stalled);
                    }
                }
                Err(e) => tracing::warn!(error = %e, "a stall notice refused"),
            }
        })
        .wait();
    zctx(watch, || format!("subscribing to {all}"))
}

/// The station's invitation to a standing-by agent.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Invitation {
    pub ringleader: String,
    pub wire: u16,
    pub run_id: String,
    pub host: String,
    /// The run's first host: the station's, whose key seals the handover and the orders.
    pub first: String,
    /// Seconds the agent waits for the other hosts' agents once it has the run.
    pub timeout: f64,
}

/// An agent's answer to an invitation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Answer {
    pub ringleader: String,
    /// Why the agent refused the run, if it did.
    pub refused: Option<String>,
}

/// The station's order to end a host's part of the run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Finish {
    /// Kill the host's agent and processes at once (a `kill` of the host) and send nothing
    /// back yet; else end them and send back what they wrote.
    pub kill: bool,
}

/// Files by their path in the run folder.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Files {
    pub files: Vec<(String, Vec<u8>)>,
}

#[derive(Debug, Serialize, Deserialize)]
struct Chunk {
    index: u32,
    total: u32,
    data: Vec<u8>,
}

/// `value` encoded (postcard) and sealed under `key` for `key_expr`.
pub fn seal<T: Serialize>(key: &HostKey, key_expr: &str, value: &T) -> Vec<u8> {
    // postcard fails only on types serde cannot describe (none here) or a full buffer (an
    // allocating one never is).
    let body = postcard::to_allocvec(value).unwrap_or_default();
    key.seal_bytes(key_expr, &body)
}

/// The value `seal` made, if its tag verifies under `key` and it decodes.
pub fn open<T: DeserializeOwned>(
    key: &HostKey,
    key_expr: &str,
    bytes: &[u8],
) -> Result<T, BridgeError> {
    let body = key
        .open_bytes(key_expr, bytes)
        .ok_or_else(|| BridgeError::Join(format!("a message on {key_expr} fails its tag")))?;
    postcard::from_bytes(body)
        .map_err(|e| BridgeError::Join(format!("a message on {key_expr} does not decode: {e}")))
}

/// Answers `query` with `value`, in sealed chunks.
pub fn reply<T: Serialize>(query: &Query, key: &HostKey, value: &T) -> Result<(), BridgeError> {
    let ke = query.key_expr().clone();
    let blob = postcard::to_allocvec(value).unwrap_or_default();
    let total = blob.len().div_ceil(CHUNK).max(1) as u32;
    for index in 0..total {
        let from = index as usize * CHUNK;
        let data = blob[from.min(blob.len())..(from + CHUNK).min(blob.len())].to_vec();
        let chunk = seal(key, ke.as_str(), &Chunk { index, total, data });
        zctx(query.reply(ke.clone(), chunk).wait(), || {
            format!("answering on {ke}")
        })?;
    }
    Ok(())
}

/// Asks `ke` with `payload` and returns the one answer, reassembled from its chunks sealed
/// under `key`. Until someone answers on `ke` a query finds no one; it is asked again, every
/// 50 ms, until `timeout`.
pub fn ask<T: DeserializeOwned>(
    session: &zenoh::Session,
    ke: &KeyExpr<'static>,
    payload: Vec<u8>,
    key: &HostKey,
    timeout: Duration,
) -> Result<T, BridgeError> {
    let deadline = Instant::now() + timeout;
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        let replies = zctx(
            session
                .get(ke.clone())
                .payload(payload.clone())
                .consolidation(ConsolidationMode::None)
                .timeout(left.max(Duration::from_millis(1)))
                .wait(),
            || format!("asking {ke}"),
        )?;
        let mut chunks: Vec<Option<Vec<u8>>> = vec![];
        while let Ok(reply) = replies.recv() {
            let Ok(sample) = reply.result() else { continue };
            let c: Chunk = match open(key, ke.as_str(), &sample.payload().to_bytes()) {
                Ok(c) => c,
                Err(e) => {
                    tracing::warn!(error = %e, "an answer refused");
                    continue;
                }
            };
            if chunks.is_empty() {
                chunks = vec![None; c.total.min(1 << 16) as usize];
            }
            if let Some(slot) = chunks.get_mut(c.index as usize) {
                *slot = Some(c.data);
            }
            if chunks.iter().all(Option::is_some) {
                let blob: Vec<u8> = chunks.into_iter().flatten().flatten().collect();
                return postcard::from_bytes(&blob).map_err(|e| {
                    BridgeError::Join(format!("the answer on {ke} does not decode: {e}"))
                });
            }
        }
        if Instant::now() >= deadline {
            let got = chunks.iter().filter(|c| c.is_some()).count();
            return Err(BridgeError::Timeout(format!(
                "no whole answer on {ke} within {:.1} s ({got} of {} parts)",
                timeout.as_secs_f64(),
                chunks.len()
            )));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Whether `path`, a file an agent sent back, is one the station takes: `logs/*.log`,
/// `latency/*.json` or `bridge/<host>.json`, a plain name, nothing that climbs out.
pub fn returnable(path: &str, host: &str) -> bool {
    let Some((dir, name)) = path.split_once('/') else {
        return false;
    };
    let plain = !name.is_empty()
        && name.len() <= 128
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_.".contains(c))
        && !name.starts_with('.');
    plain
        && match dir {
            "logs" => name.ends_with(".log"),
            "latency" => name.ends_with(".json"),
            "bridge" => name == format!("{host}.json"),
            _ => false,
        }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn host_keys_derive_alike_from_one_fleet_key_and_differ_by_run_and_host() {
        let (a, b) = (FleetKey::from_bytes([7; 32]), FleetKey::from_bytes([7; 32]));
        let k = |f: &FleetKey, run: &str, host: &str| *f.host_key(run, host).bytes();
        assert_eq!(k(&a, "r1", "shelf-a"), k(&b, "r1", "shelf-a"));
        assert_ne!(k(&a, "r1", "shelf-a"), k(&a, "r2", "shelf-a"));
        assert_ne!(k(&a, "r1", "shelf-a"), k(&a, "r1", "shelf-b"));
        assert_ne!(
            k(&a, "r1", "shelf-a"),
            k(&FleetKey::from_bytes([8; 32]), "r1", "shelf-a")
        );
        assert_ne!(&k(&a, "r1", "shelf-a"), a.key().bytes());
    }

    #[test]
    fn a_sealed_message_opens_under_its_key_and_key_expression_only() {
        let key = HostKey::from_bytes([1; 32]);
        let inv = Invitation {
            ringleader: RINGLEADER.into(),
            wire: crate::wire::VERSION,
            run_id: "r1".into(),
            host: "shelf-a".into(),
            first: "base".into(),
            timeout: 30.0,
        };
        let bytes = seal(&key, "ringleader/standby/shelf-a", &inv);
        let back: Invitation = open(&key, "ringleader/standby/shelf-a", &bytes).expect("opens");
        assert_eq!(back, inv);
        let other = HostKey::from_bytes([2; 32]);
        assert!(open::<Invitation>(&other, "ringleader/standby/shelf-a", &bytes).is_err());
        assert!(open::<Invitation>(&key, "ringleader/standby/shelf-b", &bytes).is_err());
        let mut flipped = bytes.clone();
        flipped[0] ^= 1;
        assert!(open::<Invitation>(&key, "ringleader/standby/shelf-a", &flipped).is_err());
        assert!(open::<Invitation>(&key, "ringleader/standby/shelf-a", &bytes[..10]).is_err());
        assert!(open::<Invitation>(&key, "ringleader/standby/shelf-a", &[]).is_err());
    }

    #[test]
    fn standby_keys_refuse_names_that_would_widen_them() {
        assert_eq!(
            standby_key("shelf-a").expect("key").as_str(),
            "ringleader/standby/shelf-a"
        );
        for bad in ["", "*", "a/b", "**", "a b"] {
            assert!(standby_key(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn only_logs_latency_and_the_hosts_own_report_come_back() {
        for ok in [
            "logs/follower-5.log",
            "latency/follower-5.json",
            "bridge/shelf-b.json",
            "logs/agent-shelf-b.log",
        ] {
            assert!(returnable(ok, "shelf-b"), "{ok}");
        }
        for bad in [
            "bridge/base.json",
            "summary.json",
            "trajectory.csv",
            "logs/../summary.json",
            "logs/a/b.log",
            "/etc/passwd",
            "logs/.hidden.log",
            "logs/x.txt",
            "latency/x.log",
            "logs/",
            "config/keys/base.key",
        ] {
            assert!(!returnable(bad, "shelf-b"), "{bad}");
        }
    }

    #[test]
    fn the_fleet_key_is_where_the_environment_says_else_under_home() {
        let path =
            |e: Option<&str>, h: Option<&str>| fleet_key_path(e.map(Into::into), h.map(Into::into));
        assert_eq!(
            path(Some("/k/fleet.key"), Some("/home/u")),
            PathBuf::from("/k/fleet.key")
        );
        assert_eq!(
            path(None, Some("/home/u")),
            PathBuf::from("/home/u/.config/ringleader/fleet.key")
        );
        assert_eq!(
            path(None, None),
            PathBuf::from("./.config/ringleader/fleet.key")
        );
        // Whatever this process's environment says, the default names a file.
        assert!(default_fleet_key_path().file_name().is_some());
    }

    #[test]
    fn a_runs_keys_of_a_host_differ_by_purpose_and_host() {
        let run = crate::RunKeys::new("0a1b2c3d").expect("run");
        let k = |f: fn(&crate::RunKeys, &str) -> Result<KeyExpr<'static>, BridgeError>, h| {
            f(&run, h).expect("key").to_string()
        };
        assert_eq!(
            k(handover_key, "shelf-a"),
            "ringleader/0a1b2c3d/handover/shelf-a"
        );
        assert_eq!(
            k(finish_key, "shelf-a"),
            "ringleader/0a1b2c3d/finish/shelf-a"
        );
        assert_eq!(
            k(stall_key, "shelf-a"),
            "ringleader/0a1b2c3d/stalled/shelf-a"
        );
        assert_ne!(k(stall_key, "shelf-a"), k(stall_key, "shelf-b"));
        assert_eq!(standby_all().expect("key").as_str(), "ringleader/standby/*");
    }

    /// Two sessions over a real Zenoh link: a notice opens under the first host's key only, and
    /// one no newer than the last (a replay) is refused.
    #[test]
    fn stall_notices_need_the_first_hosts_key_and_a_newer_number() {
        let ep = crate::free_tcp_endpoint().expect("a port");
        let watcher = zenoh::open(crate::config(std::slice::from_ref(&ep), &[]).expect("config"))
            .wait()
            .expect("watcher");
        let sender = zenoh::open(crate::config(&[], &[ep]).expect("config"))
            .wait()
            .expect("sender");
        let run = crate::RunKeys::new("0a1b2c3d").expect("run");
        let first = HostKey::from_bytes([5; 32]);
        let (tx, rx) = std::sync::mpsc::channel();
        let tx = std::sync::Mutex::new(tx);
        let _watch = watch_stalls(&watcher, &run, first.clone(), move |host, stalled| {
            let _ = tx.lock().map(|t| t.send((host.to_string(), stalled)));
        })
        .expect("watch");
        let ke = stall_key(&run, "shelf-a").expect("key");
        let publisher = crate::link::declare_publisher(&sender, ke.clone()).expect("publisher");
        assert!(crate::link::wait_matched(&publisher, Duration::from_secs(10)).expect("match"));
        let put = |key: &HostKey, stalled, seq| {
            let notice = seal(key, ke.as_str(), &Stall { stalled, seq });
            publisher.put(notice).wait().expect("put");
        };
        put(&first, true, 1);
        put(&first, false, 1); // a replay of number 1
        put(&HostKey::from_bytes([6; 32]), false, 2); // not the first host's
        put(&first, false, 2);
        put(&first, true, 2); // no newer than the last
        put(&first, true, 7);
        let seen: Vec<_> = (0..3)
            .map(|_| rx.recv_timeout(Duration::from_secs(10)).expect("a notice"))
            .collect();
        let a = |stalled| ("shelf-a".to_string(), stalled);
        assert_eq!(seen, vec![a(true), a(false), a(true)]);
        assert!(
            rx.recv_timeout(Duration::from_millis(200)).is_err(),
            "nothing more"
        );
    }

    /// A peer session listening on a free port, and a client session connected to it.
    fn server_and_client() -> (zenoh::Session, zenoh::Session) {
        let ep = crate::free_tcp_endpoint().expect("a port");
        let server = zenoh::open(crate::config(std::slice::from_ref(&ep), &[]).expect("config"))
            .wait()
            .expect("server");
        let client = zenoh::open(crate::config::client(&[ep]).expect("config"))
            .wait()
            .expect("client");
        (server, client)
    }

    /// An ask made before anyone answers on its key is asked again until someone does.
    #[test]
    fn an_ask_before_anyone_answers_is_asked_again() {
        let (server, client) = server_and_client();
        let key = HostKey::from_bytes([3; 32]);
        let ke = standby_key("shelf-a").expect("key");
        let asked = Instant::now();
        let late = std::thread::spawn({
            let (key, ke) = (key.clone(), ke.clone());
            move || {
                std::thread::sleep(Duration::from_millis(300));
                let answer = Answer {
                    ringleader: RINGLEADER.into(),
                    refused: None,
                };
                server
                    .declare_queryable(ke)
                    .callback(move |q| {
                        let _ = reply(&q, &key, &answer);
                    })
                    .wait()
                    .map(|q| (q, server))
            }
        });
        let back: Answer =
            ask(&client, &ke, vec![], &key, Duration::from_secs(10)).expect("an answer");
        assert!(asked.elapsed() >= Duration::from_millis(300));
        assert_eq!(back.refused, None);
        drop(late.join().expect("joined").expect("queryable"));
    }

    /// The whole round trip over a real Zenoh link: an answer of many chunks comes back whole.
    #[test]
    fn an_answer_of_many_chunks_arrives_whole() {
        let (server, client) = server_and_client();
        let key = HostKey::from_bytes([3; 32]);
        let ke = standby_key("shelf-a").expect("key");
        let files = Files {
            files: vec![
                (
                    "logs/a.log".into(),
                    (0..100_000u32).map(|i| i as u8).collect(),
                ),
                ("latency/b.json".into(), b"{}".to_vec()),
            ],
        };
        let (k2, f2) = (key.clone(), files.clone());
        let _q = server
            .declare_queryable(ke.clone())
            .callback(move |q| {
                let _ = reply(&q, &k2, &f2);
            })
            .wait()
            .expect("queryable");
        let back: Files =
            ask(&client, &ke, vec![], &key, Duration::from_secs(10)).expect("an answer");
        assert_eq!(back, files);
        // Sealed under another key: refused, and the ask times out naming the key.
        let wrong = HostKey::from_bytes([4; 32]);
        let e = ask::<Files>(&client, &ke, vec![], &wrong, Duration::from_millis(300))
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(e.contains("ringleader/standby/shelf-a"), "{e}");
    }
}
