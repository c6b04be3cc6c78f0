//! Faults by hand, from another terminal, while a run is on: `ringleader kill|stop|continue|
//! restart TARGET --run RUN_DIR`, and `ringleader status --run RUN_DIR`. The request goes to the
//! run's station over iceoryx2, which applies it as it applies scheduled faults (in lockstep at
//! the plant's next tick) and answers when it has taken effect.

use common::id::ProcessId;
use common::ipc::{self, Limits};
use common::messages::*;
use common::process::{files, RunError};
use common::report::Pids;
use common::scenario::{check_action_fits, parse_fault_target, FaultAction, Overrides, Scenario};
use std::collections::HashMap;
use std::path::Path;
use std::time::{Duration, Instant};

fn run_scenario(run_dir: &Path) -> Result<Scenario, RunError> {
    Ok(Scenario::load(
        &run_dir.join(files::RESOLVED_SCENARIO),
        &Overrides::default(),
    )?)
}

/// The pid of the run's station when it is still running. Clients open no iceoryx2 node of a
/// finished run: the node would create the domain's files again after the run removed them.
fn live_station(run_dir: &Path) -> Option<i32> {
    let pid = i32::try_from(Pids::read(run_dir).ok()?.station).ok()?;
    (proc_state(pid) != "gone" && proc_state(pid) != "zombie").then_some(pid)
}

pub fn request(
    run_dir: &Path,
    target: &str,
    action: FaultAction,
) -> Result<ControlReply, RunError> {
    let s = run_scenario(run_dir)?;
    if live_station(run_dir).is_none() {
        return Err(RunError::PeerLost(format!(
            "the run in {} is not on (its station is gone)",
            run_dir.display()
        )));
    }
    let name = target_name(&s, target, action)?;
    let config = ipc::load_config(run_dir)?;
    let lim = Limits::new(s.robot_count());
    let node = ipc::create_node(&config, &format!("ctl-{}", std::process::id()))?;
    let reply = common::services::control_reply().inbox(&node, &lim)?;
    let control = common::services::control().publisher(&node, &lim)?;
    let wake = common::wake::WakeCtx::new(&config, lim, s.wait);
    let station = common::wake::Ringer::open(&wake, &node, common::wake::STATION)?;
    let id = ((std::process::id() as u64) << 32) | (monotonic_ns() & 0xffff_ffff);
    ipc::ctx(
        control.send_copy(ControlRequest {
            id,
            target: name,
            action: action.control_code(),
            _pad: 0,
        }),
        || "sending station/control".into(),
    )?;
    station.ring_urgent(common::wake::source::CONTROL)?;
    let r = await_reply(&reply, id, run_dir)?;
    if r.result != 0 {
        return Err(RunError::Refused {
            action: action.to_string(),
            target: target.to_string(),
        });
    }
    Ok(r)
}

/// `target` as the request carries it, NUL-padded, once it names a process or another host of
/// this fleet that `action` applies to.
fn target_name(s: &Scenario, target: &str, action: FaultAction) -> Result<[u8; 32], RunError> {
    let invalid = |message: String| {
        RunError::Scenario(common::scenario::ScenarioError::Invalid {
            field: "TARGET".into(),
            message,
        })
    };
    let t = parse_fault_target(target, s.follower_count(), &s.hosts).map_err(invalid)?;
    check_action_fits(t, action, &s.hosts).map_err(invalid)?;
    ControlRequest::target_field(target)
        .ok_or_else(|| RunError::Usage(format!("target name {target} is too long")))
}

/// The station's answer to request `id`; the station answers once the fault took effect, which
/// a restart of a large fleet can take seconds to.
fn await_reply(
    reply: &common::ipc::Inbox<ControlReply>,
    id: u64,
    run_dir: &Path,
) -> Result<ControlReply, RunError> {
    let deadline = Instant::now() + Duration::from_secs(40);
    loop {
        let mut got = None;
        reply.drain(|r| {
            if r.id == id {
                got = Some(r);
            }
        })?;
        if let Some(r) = got {
            return Ok(r);
        }
        if Instant::now() > deadline {
            return Err(RunError::PeerLost(format!(
                "no answer from the station of {} (is the run still on?)",
                run_dir.display()
            )));
        }
        ipc::ctx(
            reply
                .listener
                .timed_wait(|_| {}, Duration::from_millis(200)),
            || "waiting for the station".into(),
        )?;
    }
}

/// One line per process: pid, what the kernel says, what iceoryx2 says, and the robot's last
/// status in `plant/state`.
pub fn status(run_dir: &Path) -> Result<String, RunError> {
    let s = run_scenario(run_dir)?;
    let pids = Pids::read(run_dir)?;
    let config = ipc::load_config(run_dir)?;
    let live = live_station(run_dir).is_some();
    let nodes = if live {
        node_states(&config)
    } else {
        Default::default()
    };
    let robot_status = if live {
        last_robot_status(&config, &Limits::new(s.robot_count()))
    } else {
        None
    };
    let station = pids.station as i32;
    let mut out = format!(
        "run {} — station pid {} {}\n",
        run_dir.display(),
        station,
        proc_state(station)
    );
    if let Some((t, _)) = &robot_status {
        out += &format!("simulated time {t:.2} s\n");
    }
    out += &format!(
        "{:<12} {:>8}  {:<10} {:<8} {:<6} {:<4} {}\n",
        "process", "pid", "kernel", "node", "cpus", "on", "robot"
    );
    for p in &pids.processes {
        let pid = p.pid.unwrap_or(0);
        let robot = match (
            p.name.parse::<ProcessId>().map(ProcessId::robot_id),
            &robot_status,
        ) {
            (Ok(Some(i)), Some((_, st))) => describe_status(st.get(i).copied()),
            _ => String::new(),
        };
        let (cpus, on) = where_it_runs(pid);
        out += &format!(
            "{:<12} {:>8}  {:<10} {:<8} {:<6} {:<4} {}\n",
            p.name,
            pid,
            proc_state(pid as i32),
            nodes.get(&pid).copied().unwrap_or("-"),
            cpus,
            on,
            robot
        );
    }
    Ok(out)
}

/// What iceoryx2 says of each node of the run, by pid: "alive" or "dead".
fn node_states(config: &iceoryx2::config::Config) -> HashMap<u32, &'static str> {
    let mut nodes = HashMap::new();
    let _ = iceoryx2::prelude::Node::<ipc::Svc>::list(config, |st| {
        use iceoryx2::node::NodeView;
        let pid_of = |d: &Option<iceoryx2::node::NodeDetails>| {
            d.as_ref().map(|d| d.process_id().value() as u32)
        };
        let (pid, state) = match &st {
            iceoryx2::prelude::NodeState::Alive(v) => (pid_of(v.details()), "alive"),
            iceoryx2::prelude::NodeState::Dead(v) => (pid_of(v.details()), "dead"),
            _ => (None, ""),
        };
        if let Some(pid) = pid {
            nodes.insert(pid, state);
        }
        iceoryx2::prelude::CallbackProgression::Continue
    });
    nodes
}

/// The robots' last status and its simulated time, if the plant is still publishing.
fn last_robot_status(config: &iceoryx2::config::Config, lim: &Limits) -> Option<(f64, Vec<u32>)> {
    let node = ipc::create_node(config, &format!("status-{}", std::process::id())).ok()?;
    let svc = ipc::open_plant_state(&node, lim).ok()?;
    let sub = svc.subscriber_builder().create().ok()?;
    // A plant publishes at least every tick: half a second without a sample means it is paused
    // or gone, and status answers without it.
    let deadline = Instant::now() + Duration::from_millis(500);
    while Instant::now() < deadline {
        if let Ok(Some(sample)) = sub.receive() {
            return Some((
                sample.user_header().t,
                sample.payload().iter().map(|r| r.status).collect(),
            ));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    None
}

/// The CPUs `pid` may run on and the one it last ran on, or dashes when it is gone.
fn where_it_runs(pid: u32) -> (String, String) {
    if pid == 0 || proc_state(pid as i32) == "gone" {
        return ("-".into(), "-".into());
    }
    let cpus = common::placement::affinity_of(pid as i32)
        .map_or("-".into(), |c| common::placement::format_cpu_list(&c));
    let on = crate::fleet::last_cpu(pid).map_or("-".into(), |c| c.to_string());
    (cpus, on)
}

fn describe_status(st: Option<u32>) -> String {
    let Some(st) = st else { return String::new() };
    let mut parts = vec![];
    if st & status::PROCESS_DOWN != 0 {
        parts.push("down");
    }
    if st & status::BRAKING != 0 {
        parts.push("braking");
    }
    if st & status::WAITING != 0 {
        parts.push("waiting");
    }
    if parts.is_empty() {
        parts.push("commanded");
    }
    parts.join(", ")
}

/// What /proc says of a pid: running, sleeping, stopped, zombie, or gone.
fn proc_state(pid: i32) -> &'static str {
    if pid <= 0 {
        return "gone";
    }
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(stat) => match stat
            .rsplit(')')
            .next()
            .and_then(|r| r.split_whitespace().next())
        {
            Some("R") => "running",
            Some("S") | Some("D") | Some("I") => "sleeping",
            Some("T") | Some("t") => "stopped",
            Some("Z") => "zombie",
            _ => "other",
        },
        Err(_) => "gone",
    }
}
