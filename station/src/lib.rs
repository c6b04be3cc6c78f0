//! The station: the paper's mission planning station and the user's entry point. It launches a
//! process per robot, hands the curve to the leader alone, supervises the run, and reports.

pub mod fleet;
pub mod hand;
pub mod host_faults;
pub mod hosts;
pub mod netns;
pub mod placement;
pub mod remote;
pub mod summary;
pub mod supervisor;

use common::ipc;
use common::process::{files, RunError};
use common::report::{PlantReport, PlantSummary};
use common::scenario::{Overrides, Scenario};
use fleet::{Domain, Fleet};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone)]
pub struct RunOptions {
    pub scenario: PathBuf,
    pub out: Option<PathBuf>,
    pub overrides: Overrides,
    pub progress: bool,
    /// Hosts on other machines (`--agents remote`); None: emulated hosts, on this one.
    pub remote: Option<hosts::RemoteHosts>,
    /// `--cpu-latency-us`: the CPU latency request held while the run lasts.
    pub cpu_latency_us: Option<u32>,
}

pub use common::run_folder::{default_run_dir, prepare_run_dir};

/// The outcome of `ringleader run`.
pub struct RunOutcome {
    pub run_dir: PathBuf,
    pub summary: summary::Summary,
    pub table: String,
    /// The files of `RUN_DIR/figures/`, or why they could not be drawn.
    pub figures: Result<Vec<PathBuf>, String>,
}

pub fn run(opts: &RunOptions) -> Result<RunOutcome, RunError> {
    let awake = hold_cpu_latency(opts.cpu_latency_us)?;
    let (s, run_dir) = open_run(opts)?;
    let (domain, config) = Domain::install(&run_dir)?;
    let mut agents = hosts::Agents::prepare(&s, &run_dir, &domain, opts.remote.as_ref())?;
    // The recorder subscribes before the plant's first tick, so it misses nothing.
    let mut recorder = None;
    let mut start_recorder = || -> Result<(), RunError> {
        if s.record_mcap {
            recorder = Some(record::capture::start(&s, &run_dir)?);
        }
        Ok(())
    };
    let claim = placement::plan(&s.placement, &domain.id())?;
    let result = supervisor::supervise(
        &s,
        &run_dir,
        &config,
        (opts.progress, &claim.plan),
        &mut agents,
        &mut start_recorder,
    );
    // The fleet is gone: the agents and the recorder drain what is left and their nodes go.
    agents.stop(&run_dir);
    let recorded = recorder.map(record::capture::Recorder::stop);
    // Every child is gone once `supervise` returns (its Fleet is dropped); only now may the
    // run's shared memory be removed.
    let cleanup = agents.remove_domains();
    let (fleet, outcome) = match result {
        Ok(x) => x,
        Err(e) => {
            // Keep what was recorded readable.
            if let Some(Ok((_, writer))) = recorded {
                let _ = writer.finish(None, vec![]);
            }
            return Err(e);
        }
    };
    let recorded = recorded.transpose()?;
    let mut sum = summary_of(&s, &run_dir, (&fleet, &agents.fleet), &outcome.faults)?;
    drop(fleet);
    sum.cleanup = cleanup;
    sum.cpu_latency_us = awake.as_ref().map(|a| a.us);
    let writer = match recorded {
        Some((report, writer)) => {
            sum.recording = Some(recording_events(&s, &sum, &report, &writer)?);
            Some(writer)
        }
        None => None,
    };
    let json = serde_json::to_string_pretty(&sum).map_err(RunError::json("the summary"))?;
    std::fs::write(run_dir.join(files::SUMMARY), &json)
        .map_err(RunError::io("writing summary.json"))?;
    let mut table = summary::table(&sum, &s)
        + &usage_table(&sum.plant.processes)
        + &hand_off_table(&sum.plant.processes, &s, (&claim.plan, sum.cpu_latency_us));
    if let Some(writer) = writer {
        table += &finish_recording(&s, &run_dir, &sum, json.into_bytes(), writer)?;
    }
    // The figures come last and only from the files just written; if they fail the run and its
    // outputs stand, and the outcome says why.
    let figures = figures::draw_all(&run_dir).map_err(|e| {
        let why = common::process::chain(&e);
        tracing::warn!("figures not drawn: {why}");
        why
    });
    Ok(RunOutcome {
        run_dir,
        summary: sum,
        table,
        figures,
    })
}

/// `--cpu-latency-us`: asks the kernel before anything of the run exists, so that a refusal
/// leaves nothing behind.
pub fn hold_cpu_latency(
    us: Option<u32>,
) -> Result<Option<common::placement::CpuLatency>, RunError> {
    let Some(us) = us else {
        return Ok(None);
    };
    let file = common::placement::CPU_LATENCY_FILE;
    common::placement::CpuLatency::hold(us)
        .map(Some)
        .map_err(RunError::io(format!(
            "--cpu-latency-us {us}: writing the CPU latency request to {file} (only root may)"
        )))
}

/// Loads the scenario and prepares its run folder, with the scenario as resolved and the fleet's
/// copy written in it.
fn open_run(opts: &RunOptions) -> Result<(Scenario, PathBuf), RunError> {
    let fd_limit = common::process::raise_fd_limit();
    let s = Scenario::load(&opts.scenario, &opts.overrides)?;
    check_hosts(&s)?;
    if opts.remote.is_some() && s.is_one_host() {
        return Err(RunError::Usage(
            "--agents remote needs a scenario with [[hosts]] (docs/hosts.md)".into(),
        ));
    }
    let need = common::process::fds_needed(s.robot_count());
    if fd_limit < need {
        tracing::warn!(
            "the open-files limit is {fd_limit}, and a fleet of {} robots needs about {need} in the tracker; raise it (ulimit -n {need}) if a process fails to open its ports",
            s.robot_count()
        );
    }
    let run_dir = opts.out.clone().unwrap_or_else(|| default_run_dir(&s.name));
    prepare_run_dir(&run_dir)?;
    let run_dir = run_dir
        .canonicalize()
        .map_err(RunError::io(format!("resolving {}", run_dir.display())))?;
    std::fs::write(run_dir.join(files::RESOLVED_SCENARIO), s.to_resolved_toml())
        .map_err(RunError::io("writing the resolved scenario"))?;
    std::fs::write(run_dir.join(files::FLEET_SCENARIO), s.to_fleet_toml())
        .map_err(RunError::io("writing the fleet's scenario"))?;
    Ok((s, run_dir))
}

/// The first host runs the station, and with it the plant and the tracker (docs/hosts.md,
/// "What runs where"): the lockstep handshakes between them stay on one host. The leader and
/// the followers may run anywhere.
fn check_hosts(s: &Scenario) -> Result<(), RunError> {
    use common::id::ProcessId;
    let first = &s.station_host().name;
    for p in [ProcessId::Plant, ProcessId::Tracker] {
        if s.host_index_of(p) != Some(0) {
            return Err(common::scenario::ScenarioError::Invalid {
                field: "hosts".into(),
                message: format!(
                    "{p} runs on host {}; the plant and the tracker must run on the first host ({first}), the station's",
                    s.host_of(p).map_or("?", |h| h.name.as_str())
                ),
            }
            .into());
        }
    }
    Ok(())
}

/// The summary of a finished run, from the files its processes wrote and what each cost.
fn summary_of(
    s: &Scenario,
    run_dir: &Path,
    (fleet, agents): (&Fleet, &Fleet<String>),
    faults: &[common::report::FaultRecord],
) -> Result<summary::Summary, RunError> {
    let traj = common::trajectory::Trajectory::load(&run_dir.join(files::TRAJECTORY))?;
    let report_path = run_dir.join(files::PLANT_REPORT);
    let report: PlantReport = serde_json::from_str(
        &std::fs::read_to_string(&report_path)
            .map_err(RunError::io(format!("reading {}", report_path.display())))?,
    )
    .map_err(RunError::json(report_path.display().to_string()))?;
    let mut processes = collect_usage(fleet, report.frames_published);
    // The agents are on the path of every frame that crosses hosts: their cost is the run's.
    processes.extend(collect_usage(agents, report.frames_published));
    let plant = PlantSummary { report, processes };
    let mut sum = summary::summarise(s, &traj, plant, faults, &run_dir.display().to_string());
    sum.latency = common::latency::merge(run_dir);
    sum.hosts = bridge_reports(s, run_dir, faults)?;
    Ok(sum)
}

/// What each host's agent carried, in `[[hosts]]` order; none on one host, none of a host that
/// a fault killed (its agent died before it could write one), nor of a lost host that wrote none.
fn bridge_reports(
    s: &Scenario,
    run_dir: &Path,
    faults: &[common::report::FaultRecord],
) -> Result<Vec<common::report::BridgeReport>, RunError> {
    if s.is_one_host() {
        return Ok(vec![]);
    }
    use common::report::{FaultKind, FaultOrigin};
    let last = |h: &str| faults.iter().rfind(|f| f.host.as_deref() == Some(h));
    // A killed host wrote nothing. One whose link was lost and never came back (its last fault
    // an unplanned partition) may have: a remote one's report stays on its machine, an emulated
    // one frozen to the end was killed before it could write.
    let lost = |h: &str| {
        last(h)
            .is_some_and(|f| f.action == FaultKind::Partition && f.origin == FaultOrigin::Unplanned)
    };
    s.hosts
        .iter()
        .filter(|h| last(&h.name).is_none_or(|f| f.action != FaultKind::Kill))
        .filter_map(|h| {
            let path = run_dir
                .join(files::BRIDGE_DIR)
                .join(format!("{}.json", h.name));
            (!lost(&h.name) || path.exists()).then_some(path)
        })
        .map(|path| {
            let text = std::fs::read_to_string(&path)
                .map_err(RunError::io(format!("reading {}", path.display())))?;
            serde_json::from_str(&text).map_err(RunError::json(path.display().to_string()))
        })
        .collect()
}

/// Writes the faults and the latency into the recording and returns `summary.json` →
/// `recording`, whose message count includes the `/summary` message still to come.
fn recording_events(
    s: &Scenario,
    sum: &summary::Summary,
    report: &record::capture::RecorderReport,
    writer: &record::file::Writer,
) -> Result<record::capture::RecordingReport, RunError> {
    let faults = sum
        .faults
        .iter()
        .map(|f| {
            (
                f.record.injected_at,
                serde_json::to_value(f).unwrap_or_default(),
            )
        })
        .collect();
    writer.send(record::file::Job::Events {
        topic: record::file::Topic::Faults,
        messages: faults,
    })?;
    writer.send(record::file::Job::Events {
        topic: record::file::Topic::Latency,
        messages: vec![(
            s.duration,
            serde_json::to_value(&sum.latency).unwrap_or_default(),
        )],
    })?;
    Ok(record::capture::RecordingReport {
        path: writer.path.display().to_string(),
        messages: writer.count()? + 1,
        dropped: record::capture::DroppedTotals {
            total: report.dropped.total(),
            plant_state: report.dropped.plant_state,
            poses: report.dropped.poses,
        },
        received: report.received.clone(),
        recorder_waits: sum.plant.report.recorder_waits,
        recorder_timeouts: sum.plant.report.recorder_timeouts,
    })
}

/// Writes `/summary` and the attachments, closes the file, and returns its line of the table.
fn finish_recording(
    s: &Scenario,
    run_dir: &Path,
    sum: &summary::Summary,
    summary_json: Vec<u8>,
    writer: record::file::Writer,
) -> Result<String, RunError> {
    let path = writer.path.clone();
    let summary_value = serde_json::to_value(sum).unwrap_or_default();
    let resolved = std::fs::read(run_dir.join(files::RESOLVED_SCENARIO)).unwrap_or_default();
    let messages = writer.finish(
        Some((s.duration, summary_value)),
        vec![
            (
                files::SUMMARY.to_string(),
                "application/json".to_string(),
                summary_json,
            ),
            (
                files::RESOLVED_SCENARIO.to_string(),
                "application/toml".to_string(),
                resolved,
            ),
        ],
    )?;
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    let rec = sum.recording.clone().unwrap_or_default();
    let dropped = rec.dropped.total;
    let waits = rec.recorder_waits;
    Ok(format!(
        "recording  {}: {messages} messages, {:.1} MiB, {dropped} dropped{}\n",
        path.file_name()
            .map_or(String::new(), |n| n.to_string_lossy().to_string()),
        bytes as f64 / (1024.0 * 1024.0),
        if s.clock == common::scenario::ClockMode::Lockstep {
            format!("; the plant waited for the recorder at {waits} ticks")
        } else {
            String::new()
        }
    ))
}

pub use common::report::ProcessUsage;

fn usage_table(u: &[ProcessUsage]) -> String {
    let cpu: f64 = u.iter().map(|p| p.cpu_percent).sum();
    let rss = u.iter().map(|p| p.peak_rss_kib).max().unwrap_or(0);
    let mut by_kind: Vec<(&str, f64, u64)> = vec![];
    for p in u {
        let kind = if p.name.starts_with("follower-") {
            "followers (each, max)"
        } else {
            p.name.as_str()
        };
        match by_kind.iter_mut().find(|k| k.0 == kind) {
            Some(k) => {
                k.1 = k.1.max(p.cpu_percent);
                k.2 = k.2.max(p.peak_rss_kib);
            }
            None => by_kind.push((kind, p.cpu_percent, p.peak_rss_kib)),
        }
    }
    let parts: Vec<String> = by_kind
        .iter()
        .map(|(k, c, r)| format!("{k} {c:.0}% {:.1} MiB", *r as f64 / 1024.0))
        .collect();
    format!(
        "processes  {} processes, {:.0}% CPU in all, largest peak RSS {:.1} MiB: {}\n",
        u.len(),
        cpu,
        rss as f64 / 1024.0,
        parts.join(", ")
    )
}

/// Where the processes ran, how often each was woken per frame, and the CPU the fleet spent
/// per simulated second.
fn hand_off_table(
    u: &[ProcessUsage],
    s: &Scenario,
    (plan, cpu_latency_us): (&common::placement::Plan, Option<u32>),
) -> String {
    let mut by_kind: Vec<(&str, f64)> = vec![];
    for p in u {
        let kind = if p.name.starts_with("follower-") {
            "followers (each, max)"
        } else {
            p.name.as_str()
        };
        match by_kind.iter_mut().find(|k| k.0 == kind) {
            Some(k) => k.1 = k.1.max(p.wakeups_per_frame),
            None => by_kind.push((kind, p.wakeups_per_frame)),
        }
    }
    let all: f64 = u.iter().map(|p| p.wakeups_per_frame).sum();
    let cpu: f64 = u.iter().map(|p| p.cpu_seconds).sum();
    let parts: Vec<String> = by_kind.iter().map(|(k, w)| format!("{k} {w:.2}")).collect();
    let mut placed = if plan.cpus.is_empty() {
        "no affinity (layout free)".to_string()
    } else {
        format!(
            "layout {} on CPU {}",
            plan.layout.as_str(),
            common::placement::format_cpu_list(&plan.cpus)
        )
    };
    if let Some(us) = cpu_latency_us {
        placed += &format!("; CPUs held to wake within {us} µs (--cpu-latency-us)");
    }
    format!(
        "wake-ups   per frame: {}; {all:.1} in all; CPU {:.3} s per simulated second\nplacement  {placed}\n",
        parts.join(", "),
        cpu / s.duration
    )
}

fn collect_usage<K: fleet::MemberId>(fleet: &Fleet<K>, frames: u64) -> Vec<ProcessUsage> {
    fleet
        .members
        .iter()
        .map(|m| {
            let voluntary = m.usage.map_or(0, |u| u.voluntary_switches);
            ProcessUsage {
                name: m.id.to_string(),
                pid: m.pid,
                cpu_percent: m.usage.map_or(0.0, |u| u.cpu_percent),
                cpu_seconds: m.usage.map_or(0.0, |u| u.cpu_seconds),
                peak_rss_kib: m.usage.map_or(0, |u| u.peak_rss_kib),
                cpus: common::placement::format_cpu_list(&m.cpus),
                last_cpu: m.last_cpu,
                voluntary_switches: voluntary,
                involuntary_switches: m.usage.map_or(0, |u| u.involuntary_switches),
                wakeups_per_frame: voluntary as f64 / frames.max(1) as f64,
            }
        })
        .collect()
}

pub fn describe(st: Option<std::process::ExitStatus>) -> String {
    use std::os::unix::process::ExitStatusExt;
    match st {
        Some(s) if s.code().is_some() => format!("exit status {}", s.code().unwrap_or(-1)),
        Some(s) => format!("killed by signal {}", s.signal().unwrap_or(0)),
        None => "still running".into(),
    }
}

/// `RUN_DIR/pids.json`, so that `ringleader clean` can find what a killed station left.
pub fn write_pids<K: fleet::MemberId>(run_dir: &Path, fleet: &Fleet<K>) {
    let pids = common::report::Pids {
        station: std::process::id(),
        processes: fleet
            .members
            .iter()
            .map(|m| common::report::PidEntry {
                name: m.id.to_string(),
                pid: m.pid,
            })
            .collect(),
    };
    // Best effort: without the file only `status` and `clean` of this run lose their list.
    if let Ok(json) = serde_json::to_string_pretty(&pids) {
        let _ = std::fs::write(run_dir.join(files::PIDS), json);
    }
}

pub(crate) fn progress_bar(s: &Scenario, show: bool) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let bar = indicatif::ProgressBar::new((s.duration * 10.0) as u64);
    bar.set_style(
        indicatif::ProgressStyle::with_template("{spinner} {prefix} [{bar:40}] {pos_s} {msg}")
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
            .progress_chars("=> "),
    );
    bar.set_prefix(format!("{} ({})", s.name, s.clock.as_str()));
    bar
}

/// `ringleader clean --run DIR`: stops what a run left running and removes its iceoryx2 files.
pub fn clean(run_dir: &Path) -> Result<fleet::CleanupReport, RunError> {
    let domain = Domain::of_run(run_dir)?;
    let config = ipc::load_config(run_dir)?;
    // A run killed before its first start has no pids: then only its files are left.
    if let Ok(pids) = common::report::Pids::read(run_dir) {
        for pid in pids.processes.iter().filter_map(|p| p.pid) {
            let Ok(pid) = i32::try_from(pid) else {
                continue;
            };
            if process_belongs_to_run(pid, run_dir) {
                // SAFETY: kill has no memory effects.
                unsafe { libc::kill(pid, libc::SIGKILL) };
            }
        }
    }
    let mut report = domain.remove_all(&config);
    placement::release_stale(&domain.id());
    netns::remove(run_dir);
    // Every other host's domain (an emulated fleet's shelves), named in the fleet's scenario.
    let fleet = common::scenario::FleetScenario::load_fleet(&run_dir.join(files::FLEET_SCENARIO));
    for (i, h) in fleet
        .iter()
        .flat_map(|f| f.hosts.iter().enumerate())
        .skip(1)
    {
        let Ok(config) = ipc::load_config_at(&ipc::host_config_file(run_dir, i, &h.name)) else {
            continue;
        };
        report.add(&Domain::of_config(&config).remove_all(&config));
    }
    Ok(report)
}

/// True when `pid` is a ringleader process started for `run_dir` (its command line names it).
fn process_belongs_to_run(pid: i32, run_dir: &Path) -> bool {
    let Ok(cmdline) = std::fs::read(format!("/proc/{pid}/cmdline")) else {
        return false;
    };
    let dir = run_dir
        .canonicalize()
        .unwrap_or_else(|_| run_dir.to_path_buf());
    String::from_utf8_lossy(&cmdline).contains(&*dir.to_string_lossy())
}
