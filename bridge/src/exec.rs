//! The station's line to the agents that launch the processes of the other hosts (docs/hosts.md,
//! "The agent launches its host's processes"): an `ExecOrder` is a Zenoh query on
//! `ringleader/<run>/exec/<host>`, answered with a `ProcessReport`; an agent puts the report of
//! every exit of its host on `ringleader/<run>/exits/<host>`.
//!
//! Orders are sealed with the first host's key, which only the station and the agents hold, so
//! a foreign session cannot start or kill a robot; reports are sealed with their host's key.

use crate::keys::RunKeys;
use crate::wire::{HostKey, Opener, Sealer};
use crate::{zctx, BridgeError};
use common::messages::{ExecOrder, ProcessReport};
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use zenoh::key_expr::KeyExpr;
use zenoh::Wait;

pub fn order_key(run: &RunKeys, host: &str) -> Result<KeyExpr<'static>, BridgeError> {
    run.service(&format!("exec/{host}"))
}

pub fn report_key(run: &RunKeys, host: &str) -> Result<KeyExpr<'static>, BridgeError> {
    run.service(&format!("exits/{host}"))
}

/// How orders to one host are sealed and its reports opened.
pub struct Seals {
    pub orders: Sealer,
    pub order_opener: Opener,
    pub reports: Sealer,
    pub report_opener: Opener,
}

impl Seals {
    /// For host `host` named `name`: orders under the first host's key, reports under its own.
    pub fn new(
        run: &RunKeys,
        (host, name): (usize, &str),
        keys: (&HostKey, &HostKey),
    ) -> Result<Self, BridgeError> {
        let (first, own) = keys;
        let order = order_key(run, name)?.to_string();
        let report = report_key(run, name)?.to_string();
        Ok(Seals {
            orders: Sealer::new(0, first.clone(), &order),
            order_opener: Opener::new(0, first.clone(), &order, 0, None),
            reports: Sealer::new(host as u16, own.clone(), &report),
            report_opener: Opener::new(host as u16, own.clone(), &report, 0, None),
        })
    }
}

struct Line {
    name: String,
    key: KeyExpr<'static>,
    seals: Seals,
}

/// The station's side: one Zenoh client session through the first host's agent.
pub struct ExecClient {
    session: zenoh::Session,
    /// By host index; None for the first host, whose processes the station runs itself.
    lines: Vec<Option<Line>>,
    exits: Arc<Mutex<Vec<(usize, ProcessReport)>>>,
    _subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// Each agent's liveliness token, by host name: true while it is there.
    present: Present,
    _presence: zenoh::pubsub::Subscriber<()>,
    next_id: AtomicU64,
}

impl ExecClient {
    /// The station's session through the first host's agent, for what else it follows there.
    pub fn session(&self) -> &zenoh::Session {
        &self.session
    }

    /// Connects to `endpoint` (the first host's agent). `on_exit` runs in Zenoh's thread after
    /// each exit report is queued: the station rings its own doorbell there.
    pub fn open(
        endpoint: &str,
        run: &RunKeys,
        hosts: &[(String, HostKey)],
        on_exit: impl Fn() + Send + Sync + Clone + 'static,
    ) -> Result<Self, BridgeError> {
        let config = crate::config::client(&[crate::config::endpoint(endpoint)?])?;
        let session = zctx(zenoh::open(config).wait(), || {
            format!("opening the station's Zenoh session to {endpoint}")
        })?;
        let exits = Arc::new(Mutex::new(vec![]));
        let mut lines = vec![None];
        let mut subscribers = vec![];
        for (h, (name, key)) in hosts.iter().enumerate().skip(1) {
            let seals = Seals::new(run, (h, name), (&hosts[0].1, key))?;
            let opener = seals.report_opener.clone();
            let queue = exits.clone();
            let ring = on_exit.clone();
            let rkey = report_key(run, name)?;
            let sub = session
                .declare_subscriber(rkey.clone())
                .callback(move |sample| {
                    match opener.open::<ProcessReport>(&sample.payload().to_bytes()) {
                        Ok(r) => {
                            if let Ok(mut q) = queue.lock() {
                                q.push((h, r));
                            }
                            ring();
                        }
                        Err(e) => tracing::warn!(error = %e, "an exit report refused"),
                    }
                })
                .wait();
            subscribers.push(zctx(sub, || format!("subscribing to {rkey}"))?);
            let key = order_key(run, name)?;
            let name = name.clone();
            lines.push(Some(Line { name, key, seals }));
        }
        let (present, on_change) = present();
        let presence = watch_agents(&session, run, on_change)?;
        Ok(ExecClient {
            session,
            lines,
            exits,
            _subscribers: subscribers,
            present,
            _presence: presence,
            next_id: AtomicU64::new(1),
        })
    }

    /// False once host `name`'s agent has gone (its token was withdrawn): an order to it
    /// fails at once instead of waiting out its timeout.
    fn may_answer(&self, name: &str) -> bool {
        self.present
            .lock()
            .map(|p| p.get(name).copied().unwrap_or(true))
            .unwrap_or(true)
    }

    /// Sends `order` to host `host`'s agent and waits up to `timeout` for its answer. Until the
    /// agent's queryable is known here a query finds no one; it is asked again, every 20 ms.
    pub fn order(
        &self,
        host: usize,
        mut order: ExecOrder,
        timeout: Duration,
    ) -> Result<ProcessReport, BridgeError> {
        let line = self
            .lines
            .get(host)
            .and_then(Option::as_ref)
            .ok_or(BridgeError::NoKey(host))?;
        order.id = self.next_id.fetch_add(1, Ordering::Relaxed);
        let deadline = Instant::now() + timeout;
        let bytes = line.seals.orders.seal(&order);
        let name = line.name.as_str();
        loop {
            if !self.may_answer(name) {
                return Err(BridgeError::Timeout(format!(
                    "the agent of host {name} is gone; {} is not answered",
                    line.key
                )));
            }
            let left = deadline.saturating_duration_since(Instant::now());
            let replies = zctx(
                self.session
                    .get(line.key.clone())
                    .payload(bytes.clone())
                    .timeout(left.max(Duration::from_millis(1)))
                    .wait(),
                || format!("asking {}", line.key),
            )?;
            while let Ok(reply) = replies.recv() {
                let Ok(sample) = reply.result() else { continue };
                match line
                    .seals
                    .report_opener
                    .open::<ProcessReport>(&sample.payload().to_bytes())
                {
                    Ok(r) if r.id == order.id => return Ok(r),
                    Ok(_) => {}
                    Err(e) => tracing::warn!(error = %e, "an answer refused"),
                }
            }
            if Instant::now() >= deadline {
                return Err(BridgeError::Timeout(format!(
                    "no answer on {} within {:.1} s",
                    line.key,
                    timeout.as_secs_f64()
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// The exit reports that came since the last call, with their host.
    pub fn take_exits(&self) -> Vec<(usize, ProcessReport)> {
        self.exits
            .lock()
            .map(|mut q| std::mem::take(&mut *q))
            .unwrap_or_default()
    }
}

/// Follows the agents' liveliness tokens (`ringleader/<run>/agents/<host>`), those already
/// there first: `on_change(host, up)` runs in Zenoh's thread for each appearance and going.
pub fn watch_agents(
    session: &zenoh::Session,
    run: &RunKeys,
    on_change: impl Fn(&str, bool) + Send + Sync + 'static,
) -> Result<zenoh::pubsub::Subscriber<()>, BridgeError> {
    watch_liveliness(session, run, "agents", on_change)
}

/// As `watch_agents`, for the tokens `ringleader/<run>/<kind>/<host>`.
pub fn watch_liveliness(
    session: &zenoh::Session,
    run: &RunKeys,
    kind: &str,
    on_change: impl Fn(&str, bool) + Send + Sync + 'static,
) -> Result<zenoh::pubsub::Subscriber<()>, BridgeError> {
    let all = run.service(&format!("{kind}/*"))?;
    let watch = session
        .liveliness()
        .declare_subscriber(all.clone())
        .history(true)
        .callback(move |s| {
            if let Some(host) = s.key_expr().as_str().rsplit('/').next() {
                on_change(host, s.kind() == zenoh::sample::SampleKind::Put);
            }
        })
        .wait();
    zctx(watch, || format!("watching the liveliness of {all}"))
}

/// Which agents are there, by host name, kept by `watch_agents`.
type Present = Arc<Mutex<HashMap<String, bool>>>;

/// A `Present` and the `on_change` that keeps it.
fn present() -> (Present, impl Fn(&str, bool) + Send + Sync + 'static) {
    let present: Present = Default::default();
    let keep = present.clone();
    let on_change = move |host: &str, up: bool| {
        if let Ok(mut p) = keep.lock() {
            p.insert(host.to_string(), up);
        }
    };
    (present, on_change)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::DecodeError;
    use common::messages::{exec_op, process_report};

    fn seals(first: u8, own: u8) -> Seals {
        let run = RunKeys::new("r1").expect("run id");
        let (a, b) = (
            HostKey::from_bytes([first; 32]),
            HostKey::from_bytes([own; 32]),
        );
        Seals::new(&run, (2, "shelf-b"), (&a, &b)).expect("seals")
    }

    /// A hand-made agent of host 1, `shelf-a`, on a real Zenoh link, and the station's client
    /// connected to it.
    struct Line {
        agent: zenoh::Session,
        client: ExecClient,
        run: RunKeys,
        seals: Seals,
        rung: std::sync::mpsc::Receiver<()>,
    }

    fn line() -> Line {
        let ep = crate::free_tcp_endpoint().expect("a port");
        let agent = zenoh::open(crate::config(std::slice::from_ref(&ep), &[]).expect("config"))
            .wait()
            .expect("agent");
        let run = RunKeys::new("r1").expect("run id");
        let (first, own) = (HostKey::from_bytes([1; 32]), HostKey::from_bytes([2; 32]));
        let hosts = [
            ("base".to_string(), first.clone()),
            ("shelf-a".into(), own.clone()),
        ];
        let (tx, rung) = std::sync::mpsc::channel();
        let tx = Arc::new(Mutex::new(tx));
        let on_exit = move || {
            let _ = tx.lock().map(|t| t.send(()));
        };
        let client = ExecClient::open(&ep.to_string(), &run, &hosts, on_exit).expect("client");
        let seals = Seals::new(&run, (1, "shelf-a"), (&first, &own)).expect("seals");
        Line {
            agent,
            client,
            run,
            seals,
            rung,
        }
    }

    fn launch() -> ExecOrder {
        ExecOrder {
            op: exec_op::LAUNCH,
            member: 3,
            ..Default::default()
        }
    }

    /// The agent answers orders from `delay` on, one reply a query (Zenoh keeps one reply per
    /// key of a query): an order's first query with a stale report (another order's id), its
    /// second with one sealed with a stranger's key, every later one with its own (pid 4242).
    fn answer_orders(l: &Line, delay: Duration) -> std::thread::JoinHandle<impl Sized> {
        let (agent, key) = (l.agent.clone(), order_key(&l.run, "shelf-a").expect("key"));
        let opener = l.seals.order_opener.clone();
        let (own, stranger) = (l.seals.reports.clone(), seals(1, 9).reports);
        let asked = Mutex::new(HashMap::<u64, u32>::new());
        std::thread::spawn(move || {
            std::thread::sleep(delay);
            agent
                .declare_queryable(key)
                .callback(move |q| {
                    let Some(Ok(order)) =
                        q.payload().map(|p| opener.open::<ExecOrder>(&p.to_bytes()))
                    else {
                        return;
                    };
                    let report = |id, pid| ProcessReport {
                        id,
                        pid,
                        kind: process_report::LAUNCHED,
                        ..Default::default()
                    };
                    let Ok(mut asked) = asked.lock() else { return };
                    let n = asked.entry(order.id).or_default();
                    *n += 1;
                    let bytes = match *n {
                        1 => own.seal(&report(order.id + 100, 1)),
                        2 => stranger.seal(&report(order.id, 2)),
                        _ => own.seal(&report(order.id, 4242)),
                    };
                    let _ = q.reply(q.key_expr().clone(), bytes).wait();
                })
                .wait()
                .expect("queryable")
        })
    }

    #[test]
    fn an_order_is_answered_by_its_own_report_once_the_agent_is_there() {
        let l = line();
        let asked = Instant::now();
        let agent = answer_orders(&l, Duration::from_millis(300));
        let r = l
            .client
            .order(1, launch(), Duration::from_secs(10))
            .expect("answered");
        assert!(asked.elapsed() >= Duration::from_millis(300));
        assert_eq!((r.pid, r.kind), (4242, process_report::LAUNCHED));
        let again = l
            .client
            .order(1, launch(), Duration::from_secs(10))
            .expect("answered");
        assert_eq!(again.id, r.id + 1, "each order has an id of its own");
        let _queryable = agent.join().expect("joined");
        // The first host's processes are the station's own: no line to it.
        assert!(l.client.order(0, launch(), Duration::from_secs(1)).is_err());
    }

    #[test]
    fn an_order_nobody_answers_times_out_naming_its_key() {
        let l = line();
        let asked = Instant::now();
        let e = l
            .client
            .order(1, launch(), Duration::from_millis(400))
            .expect_err("no agent answers");
        assert!(asked.elapsed() >= Duration::from_millis(400));
        assert!(
            e.to_string()
                .contains("no answer on ringleader/r1/exec/shelf-a"),
            "{e}"
        );
    }

    #[test]
    fn an_order_to_an_agent_that_has_gone_fails_at_once() {
        let l = line();
        let key = l.run.service("agents/shelf-a").expect("key");
        let token = l
            .agent
            .liveliness()
            .declare_token(key)
            .wait()
            .expect("token");
        let seen = |up: bool| {
            let deadline = Instant::now() + Duration::from_secs(10);
            let now = || {
                l.client
                    .present
                    .lock()
                    .is_ok_and(|p| p.get("shelf-a") == Some(&up))
            };
            while !now() && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(10));
            }
            now()
        };
        assert!(seen(true), "its token is seen");
        assert!(l.client.may_answer("shelf-a"));
        drop(token);
        assert!(seen(false), "its token's going is seen");
        let asked = Instant::now();
        let e = l
            .client
            .order(1, launch(), Duration::from_secs(10))
            .expect_err("gone");
        assert!(asked.elapsed() < Duration::from_secs(5));
        assert!(
            e.to_string().contains("the agent of host shelf-a is gone"),
            "{e}"
        );
    }

    #[test]
    fn exit_reports_under_the_hosts_key_are_queued_and_rung_once_each() {
        let l = line();
        let key = report_key(&l.run, "shelf-a").expect("key");
        let publisher = crate::link::declare_publisher(&l.agent, key).expect("publisher");
        assert!(crate::link::wait_matched(&publisher, Duration::from_secs(10)).expect("match"));
        let exit = |pid| ProcessReport {
            kind: process_report::EXITED,
            pid,
            ..Default::default()
        };
        for bytes in [
            seals(1, 9).reports.seal(&exit(1)),
            l.seals.reports.seal(&exit(7)),
        ] {
            publisher.put(bytes).wait().expect("put");
        }
        l.rung.recv_timeout(Duration::from_secs(10)).expect("rung");
        assert_eq!(l.client.take_exits(), vec![(1, exit(7))]);
        assert!(l.client.take_exits().is_empty(), "taken once");
        assert!(
            l.rung.try_recv().is_err(),
            "the stranger's report rang nobody"
        );
    }

    #[test]
    fn an_order_opens_only_under_the_first_hosts_key_and_with_a_known_op() {
        let (station, agent, stranger) = (seals(1, 2), seals(1, 2), seals(9, 2));
        let kill = ExecOrder {
            id: 5,
            op: exec_op::KILL,
            member: 7,
            ..Default::default()
        };
        let bytes = station.orders.seal(&kill);
        assert_eq!(agent.order_opener.open::<ExecOrder>(&bytes), Ok(kill));
        // Sealed with another key than the first host's: not the station.
        let forged = stranger.orders.seal(&kill);
        assert_eq!(
            agent.order_opener.open::<ExecOrder>(&forged),
            Err(DecodeError::Tag { expected: 0 })
        );
        let odd = ExecOrder {
            op: exec_op::LAST + 1,
            ..kill
        };
        assert!(matches!(
            agent
                .order_opener
                .open::<ExecOrder>(&station.orders.seal(&odd)),
            Err(DecodeError::Code { field: "op", .. })
        ));
        // A report is not an order.
        let report = station.reports.seal(&ProcessReport::default());
        assert!(matches!(
            agent.order_opener.open::<ExecOrder>(&report),
            Err(DecodeError::Size { .. } | DecodeError::Kind { .. })
        ));
    }

    #[test]
    fn a_report_opens_only_under_its_hosts_key_finite_and_of_a_known_kind() {
        let (agent, station, other) = (seals(1, 2), seals(1, 2), seals(1, 3));
        let exit = ProcessReport {
            kind: process_report::EXITED,
            pid: 42,
            status: 9,
            cpu_seconds: 0.25,
            wall_seconds: 3.0,
            ..Default::default()
        };
        let opener = &station.report_opener;
        assert_eq!(
            opener.open::<ProcessReport>(&agent.reports.seal(&exit)),
            Ok(exit)
        );
        assert_eq!(
            opener.open::<ProcessReport>(&other.reports.seal(&exit)),
            Err(DecodeError::Tag { expected: 2 })
        );
        let nan = ProcessReport {
            cpu_seconds: f64::NAN,
            ..exit
        };
        assert!(matches!(
            opener.open::<ProcessReport>(&agent.reports.seal(&nan)),
            Err(DecodeError::NonFinite { .. })
        ));
        let odd = ProcessReport {
            kind: process_report::LAST + 1,
            ..exit
        };
        assert!(matches!(
            opener.open::<ProcessReport>(&agent.reports.seal(&odd)),
            Err(DecodeError::Code { field: "kind", .. })
        ));
    }
}
