//! `ringleader bench`: a realtime fleet with every hop measured, and beside it, in the same
//! invocation, the bare transports with the fleet's payloads, fan-out and wait strategy, so that
//! the report can say what the runtime adds and what shared memory buys.

pub mod peer;
pub mod report;
pub mod sweep;

pub use report::{
    Baseline, BenchConfig, BenchReport, DoraComparison, ProcessFigures, SweepReport, TimerReport,
};

use common::ipc::{self, WaitStrategy};
use common::latency::{self, Percentiles, HOPS};
use common::messages::monotonic_ns;
use common::placement::Layout;
use common::process::RunError;
use peer::{Pattern, PeerSpec, Role, Transport};
use station::fleet::{Domain, Fleet};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct BenchOptions {
    pub followers: usize,
    /// Simulated (= wall, at speed 1) seconds of the fleet run.
    pub duration: f64,
    /// Seconds of each baseline (transport × fan-out).
    pub baseline_duration: f64,
    pub plant_hz: u32,
    pub camera_hz: u32,
    pub wait: WaitStrategy,
    /// Where the fleet and every baseline run (`--placement`, `--cpus`).
    pub layout: Layout,
    pub cpus: Option<Vec<usize>>,
    pub out: PathBuf,
    pub progress: bool,
    /// Emulated hosts the fleet runs over (1: one host); with more, a bare Zenoh 1 → hosts − 1
    /// baseline runs in the same invocation.
    pub hosts: usize,
    /// `--cpu-latency-us`: held for the whole bench, baselines included.
    pub cpu_latency_us: Option<u32>,
}

impl BenchOptions {
    /// Refuses what the fleet could not run, naming the flag.
    pub fn check(&self) -> Result<(), RunError> {
        let bad = |m: String| Err(RunError::Scenario(invalid_flag(m)));
        if self.followers == 0 || self.followers > 4096 {
            return bad(format!(
                "--followers {} must be between 1 and 4096",
                self.followers
            ));
        }
        if !(self.duration.is_finite() && self.duration > 0.0) {
            return bad(format!("--duration {} must be positive", self.duration));
        }
        if self.hosts == 0 || self.hosts > self.followers + 1 || self.hosts > MAX_HOSTS {
            return bad(format!(
                "--hosts {} must be between 1 and {} (the first host runs the plant, the tracker and the leader, every other at least one of the {} followers)",
                self.hosts,
                (self.followers + 1).min(MAX_HOSTS),
                self.followers
            ));
        }
        if !(self.baseline_duration.is_finite() && self.baseline_duration > 0.0) {
            return bad(format!(
                "--baseline-duration {} must be positive",
                self.baseline_duration
            ));
        }
        if self.plant_hz == 0 || self.camera_hz == 0 {
            return bad("--plant-hz and --camera-hz must be positive".into());
        }
        if !self.plant_hz.is_multiple_of(self.camera_hz) {
            return bad(format!(
                "--camera-hz {} must divide --plant-hz {}, so that frames fall on plant ticks",
                self.camera_hz, self.plant_hz
            ));
        }
        Ok(())
    }
}

fn invalid_flag(message: String) -> common::scenario::ScenarioError {
    common::scenario::ScenarioError::Invalid {
        field: "bench:".into(),
        message,
    }
}

/// dora-rs 1.0.0-rc.4, a 40 B message one way between two nodes, measured on this project's
/// machine type (2 vCPUs) by the hot-path issue: p50 left free on both vCPUs, and with both
/// nodes on one vCPU. A reference, not measured by this benchmark.
pub const DORA_P50_FREE_US: f64 = 119.0;
pub const DORA_P50_ONE_VCPU_US: f64 = 32.6;

/// The most hosts `--hosts` takes.
pub const MAX_HOSTS: usize = 16;

/// The realtime goal: the fleet misses no more than this many times the plant ticks of a bare
/// timer loop beside it.
pub const DEADLINE_MISSES_GOAL: f64 = 1.2;

/// `[[hosts]]` for `--hosts`: the first runs the plant, the tracker and the leader, and the
/// followers are dealt out over the others in order, as evenly as they go.
fn hosts_toml(followers: usize, hosts: usize) -> String {
    if hosts <= 1 {
        return String::new();
    }
    let mut s = "\n[[hosts]]\nname = \"base\"\nprocesses = [\"plant\", \"tracker\", \"leader\"]\n"
        .to_string();
    let shelves = hosts - 1;
    let mut next = 1;
    for k in 0..shelves {
        let take = followers / shelves + usize::from(k < followers % shelves);
        let names: Vec<String> = (next..next + take)
            .map(|i| format!("\"follower-{i}\""))
            .collect();
        next += take;
        s += &format!(
            "\n[[hosts]]\nname = \"shelf-{}\"\nprocesses = [{}]\n",
            k + 1,
            names.join(", ")
        );
    }
    s
}

/// The scenario of a bench fleet: the paper's simulation, realtime, with the ring widened so that
/// N followers have room (about 400 cm² each, twice r_d apart) and start boxes to match.
pub fn scenario_toml(o: &BenchOptions) -> String {
    let n = o.followers;
    let r_inner = 20.0_f64;
    let r_outer = (400.0 * n as f64 / std::f64::consts::PI + r_inner * r_inner)
        .sqrt()
        .max(60.0);
    let half_box = (r_outer * 2.5).max(150.0);
    let paper_b = [1.75, 2.25, 2.75, 3.25, 3.75, 4.25, 4.75, 1.75];
    let b: Vec<String> = (0..n)
        .map(|i| format!("{}", paper_b[i % paper_b.len()]))
        .collect();
    // A whole number of ticks near 0.1 s between trajectory rows.
    let log_ticks = (o.plant_hz as f64 / 10.0).round().max(1.0);
    let wait = o.wait.as_str();
    let spin = o
        .wait
        .spin_us()
        .map(|u| format!("spin_us = {u}\n"))
        .unwrap_or_default();
    format!(
        r#"# Written by `ringleader bench`.
name = "bench-{n}"
duration = {duration}
seed = 1

[clock]
mode = "realtime"
speed = 1.0

[plant]
rate_hz = {plant}
u_max = 1000.0
v_max = 100.0
command_timeout = 0.2
brake = 5.0

[tracker]
rate_hz = {camera}

[curve]
kind = "circle"
center = [0.0, 0.0]
radius = 200.0

[leader]
k = 5e-5
b = 5.0
omega = 20.0
start = [5.0, 3.0]

[followers]
count = {n}
k1 = 6.0
k2 = 6.0
b = [{b}]
omega = 100.0
centripetal = 1.0
start_box = {{ min = [{lo}, {lo}], max = [{hi}, {hi}] }}

[region]
r_outer = {r_outer}
r_inner = {r_inner}

[record]
trajectory_interval = {interval}

[ipc]
wait = "{wait}"
{spin}{hosts}"#,
        duration = o.duration,
        plant = o.plant_hz,
        camera = o.camera_hz,
        b = b.join(", "),
        lo = -half_box,
        hi = half_box,
        interval = log_ticks / o.plant_hz as f64,
        hosts = hosts_toml(n, o.hosts),
    )
}

/// Runs the fleet with the bare timer loop (and, over hosts, bare Zenoh) beside it, then the
/// other baselines, the floor and the timer loop and Zenoh on their own, and writes
/// `OUT/bench.json`. Every process of all of them runs on the CPUs of one placement.
pub fn bench(o: &BenchOptions) -> Result<BenchReport, RunError> {
    o.check()?;
    let _awake = station::hold_cpu_latency(o.cpu_latency_us)?;
    common::run_folder::prepare_run_dir(&o.out)?;
    let placement = common::placement::Placement {
        cpus: o
            .cpus
            .clone()
            .map_or(common::placement::Cpus::Auto, common::placement::Cpus::List),
        layout: o.layout,
        cpus_field: "--cpus",
    };
    // Held until the report is written, so that no other run takes these CPUs meanwhile.
    let claim = station::placement::plan(&placement, &format!("bench-{}", std::process::id()))?;
    let plan = claim.plan.clone();
    let beside = Beside::start(o, &plan)?;
    let fleet = run_fleet(o, &plan);
    let (timer, zenoh) = beside.finish(fleet.as_ref().ok())?;
    let fleet = fleet?;
    let baselines = run_baselines(o, &plan)?;
    interrupted()?;
    let zenoh_apart = run_zenoh(o)?;
    if o.progress {
        eprintln!("bench: the floor (a hand-off 1→1) and the bare timer loop on its own");
    }
    let floor = run_floor(o, &plan)?;
    let timer_apart = run_timer(o, &plan)?;
    let mut report = assemble(o, &plan, fleet, baselines, floor, timer);
    report.timer_apart = Some(timer_apart);
    if let Some(z) = zenoh {
        zenoh_ratios(&mut report.ratios, &report.hops, &z.latency, "zenoh");
        report.free_bridge = free_bridge(&report, &z.latency);
        report.zenoh = Some(z);
    }
    if let Some(z) = zenoh_apart {
        zenoh_ratios(&mut report.ratios, &report.hops, &z.latency, "zenoh_apart");
        report.zenoh_apart = Some(z);
    }
    report::write(&report, &o.out.join("bench.json"))?;
    drop(claim);
    Ok(report)
}

/// What the bench takes from its fleet run's summary.
struct FleetFigures {
    hops: BTreeMap<String, Percentiles>,
    processes: Vec<ProcessFigures>,
    deadline_misses: u64,
    ticks: u64,
    tick_lateness: Option<Percentiles>,
    /// The plant's ticks on CLOCK_MONOTONIC: tick 0's deadline and the period, in ns.
    tick_start_ns: Option<u64>,
    period_ns: u64,
    run_dir: String,
}

impl FleetFigures {
    /// `[from, to)` in CLOCK_MONOTONIC ns: the deadlines of the plant's ticks.
    fn window(&self) -> Result<(u64, u64), RunError> {
        let from = self.tick_start_ns.ok_or_else(|| {
            RunError::ChildFailed(
                "the fleet's plant reported no tick_start_ns: nothing to measure beside it".into(),
            )
        })?;
        Ok((from, from + self.ticks * self.period_ns))
    }
}

/// The realtime fleet, run as `ringleader run` does into `OUT/fleet/`.
fn run_fleet(o: &BenchOptions, plan: &common::placement::Plan) -> Result<FleetFigures, RunError> {
    let scenario = o.out.join("bench-scenario.toml");
    std::fs::write(&scenario, scenario_toml(o))
        .map_err(RunError::io(format!("writing {}", scenario.display())))?;
    if o.progress {
        eprintln!(
            "bench: fleet of {} followers, {} s realtime at {} Hz plant / {} Hz camera, wait {}, {}",
            o.followers,
            o.duration,
            o.plant_hz,
            o.camera_hz,
            o.wait.as_str(),
            describe_plan(plan)
        );
    }
    let outcome = station::run(&station::RunOptions {
        scenario,
        out: Some(o.out.join("fleet")),
        overrides: common::scenario::Overrides {
            cpus: (!plan.cpus.is_empty()).then(|| plan.cpus.clone()),
            layout: Some(plan.layout),
            ..Default::default()
        },
        progress: o.progress,
        remote: None,
        cpu_latency_us: o.cpu_latency_us,
    })?;
    let sum = &outcome.summary;
    Ok(FleetFigures {
        hops: sum.latency.clone(),
        processes: sum
            .plant
            .processes
            .iter()
            .map(ProcessFigures::from)
            .collect(),
        deadline_misses: sum.plant.report.deadline_misses,
        ticks: sum.plant.report.ticks,
        tick_lateness: sum.plant.report.tick_lateness.clone(),
        tick_start_ns: sum.plant.report.tick_start_ns,
        period_ns: 1_000_000_000 / u64::from(o.plant_hz),
        run_dir: outcome.run_dir.display().to_string(),
    })
}

/// Over hosts: bare Zenoh, one session publishing at the camera's rate to one session per
/// other host, over TCP on 127.0.0.1 as the agents are linked, on its own after the fleet.
fn run_zenoh(o: &BenchOptions) -> Result<Option<report::ZenohBaseline>, RunError> {
    if o.hosts <= 1 {
        return Ok(None);
    }
    let receivers = o.hosts - 1;
    if o.progress {
        eprintln!(
            "bench: baseline zenoh on its own (1→{receivers}, {} s, {} Hz)",
            o.baseline_duration, o.camera_hz
        );
    }
    let endpoint = bridge::free_tcp_endpoint()?;
    let m = bridge::latency::one_to_n(
        &endpoint,
        receivers,
        o.camera_hz,
        std::time::Duration::from_secs_f64(o.baseline_duration),
    )?;
    Ok(Some(zenoh_baseline(&m)))
}

fn zenoh_baseline(m: &bridge::latency::OneToN) -> report::ZenohBaseline {
    report::ZenohBaseline {
        receivers: m.receivers,
        sent: m.sent,
        lost: m.lost(),
        latency: Percentiles::of(&m.histogram),
    }
}

/// A bridged hop's p50 and p99 over bare Zenoh's, for each hop that crossed hosts:
/// `<hop>_bridged_p99_over_<which>_p99`.
fn zenoh_ratios(
    r: &mut BTreeMap<String, f64>,
    hops: &BTreeMap<String, Percentiles>,
    zenoh: &Percentiles,
    which: &str,
) {
    for hop in HOPS {
        if let Some(h) = hops.get(&format!("{hop}{}", latency::BRIDGED)) {
            r.insert(
                format!("{hop}_bridged_p50_over_{which}_p50"),
                ratio(h.p50_us, zenoh.p50_us),
            );
            r.insert(
                format!("{hop}_bridged_p99_over_{which}_p99"),
                ratio(h.p99_us, zenoh.p99_us),
            );
        }
    }
}

/// The bare hops of a bridged `leader_to_follower`, added ([`report::FreeBridge`]).
fn free_bridge(r: &BenchReport, zenoh: &Percentiles) -> Option<report::FreeBridge> {
    let fan_out = &r.baselines.get("iceoryx2")?.one_to_many;
    let bridged = r
        .hops
        .get(&format!("leader_to_follower{}", latency::BRIDGED))?;
    let p50_us = r.floor.p50_us + zenoh.p50_us + fan_out.p50_us;
    Some(report::FreeBridge {
        p50_us,
        over_zenoh_p50: ratio(p50_us, zenoh.p50_us),
        bridged_over_free_p50: ratio(bridged.p50_us, p50_us),
    })
}

/// Every transport's baseline, one after the other.
fn run_baselines(
    o: &BenchOptions,
    plan: &common::placement::Plan,
) -> Result<BTreeMap<String, Baseline>, RunError> {
    let mut baselines = BTreeMap::new();
    for t in Transport::ALL {
        interrupted()?;
        if o.progress {
            eprintln!(
                "bench: baseline {} (1→{n}, {n}→1 and plant/state, {} s each)",
                t.as_str(),
                o.baseline_duration,
                n = o.followers
            );
        }
        baselines.insert(t.as_str().to_string(), baseline(o, plan, t)?);
    }
    Ok(baselines)
}

/// `bench.json` from what was measured, with the ratios between them.
fn assemble(
    o: &BenchOptions,
    plan: &common::placement::Plan,
    fleet: FleetFigures,
    baselines: BTreeMap<String, Baseline>,
    floor: Percentiles,
    timer: TimerReport,
) -> BenchReport {
    let hops = fleet.hops;
    let l2f = hops
        .get("leader_to_follower")
        .map_or(f64::NAN, |h| h.p50_us);
    BenchReport {
        config: BenchConfig {
            followers: o.followers,
            duration_s: o.duration,
            baseline_duration_s: o.baseline_duration,
            plant_hz: o.plant_hz,
            camera_hz: o.camera_hz,
            wait: o.wait.as_str().to_string(),
            spin_us: o.wait.spin_us(),
            layout: plan.layout.as_str().to_string(),
            cpus: common::placement::format_cpu_list(&plan.cpus),
        },
        ratios: ratios(&hops, &baselines),
        over_floor: over_floor(&hops, &floor),
        hops,
        floor,
        deadline_misses_over_timer: ratio(
            fleet.deadline_misses as f64,
            timer.deadline_misses as f64,
        ),
        deadline_misses_goal_met: fleet.deadline_misses as f64
            <= DEADLINE_MISSES_GOAL * timer.deadline_misses as f64,
        timer,
        dora: DoraComparison {
            leader_to_follower_p50_us: l2f,
            dora_p50_free_us: DORA_P50_FREE_US,
            dora_p50_one_vcpu_us: DORA_P50_ONE_VCPU_US,
            times_below_free: ratio(DORA_P50_FREE_US, l2f),
            times_below_one_vcpu: ratio(DORA_P50_ONE_VCPU_US, l2f),
        },
        baselines,
        processes: fleet.processes,
        deadline_misses: fleet.deadline_misses,
        ticks: fleet.ticks,
        tick_lateness: fleet.tick_lateness,
        fleet_run_dir: fleet.run_dir,
        zenoh: None,
        timer_apart: None,
        zenoh_apart: None,
        free_bridge: None,
    }
}

fn describe_plan(plan: &common::placement::Plan) -> String {
    if plan.cpus.is_empty() {
        "no affinity".into()
    } else {
        format!(
            "{} on CPU {}",
            plan.layout.as_str(),
            common::placement::format_cpu_list(&plan.cpus)
        )
    }
}

/// Each hop's p50 and p99 over the floor's.
fn over_floor(hops: &BTreeMap<String, Percentiles>, floor: &Percentiles) -> BTreeMap<String, f64> {
    let mut r = BTreeMap::new();
    for (hop, p) in hops {
        r.insert(format!("{hop}_p50"), ratio(p.p50_us, floor.p50_us));
        r.insert(format!("{hop}_p99"), ratio(p.p99_us, floor.p99_us));
    }
    r
}

/// The floor: iceoryx2 1 → 1 with the fleet's wake mechanism and placement.
fn run_floor(o: &BenchOptions, plan: &common::placement::Plan) -> Result<Percentiles, RunError> {
    let dir = o.out.join("baselines").join("floor");
    run_pattern(o, plan, Transport::Iceoryx2, Pattern::Floor, &dir)?;
    Ok(latency::merged_histograms(&dir)
        .get(Pattern::Floor.hop())
        .map(Percentiles::of)
        .unwrap_or_default())
}

/// The bare timer loop on its own, after the fleet, for the baselines' seconds.
fn run_timer(o: &BenchOptions, plan: &common::placement::Plan) -> Result<TimerReport, RunError> {
    let dir = o.out.join("baselines").join("timer");
    let (dir, domain, config) = baseline_domain(&dir)?;
    let ticks = (o.baseline_duration * o.plant_hz as f64).round().max(1.0) as u64;
    let spec = timer_spec(o, plan, &dir, ticks);
    let result = run_specs(o, &[spec], &dir, "timer", o.baseline_duration);
    domain.remove_checked(&config, "the timer loop");
    result?;
    TimerReport::load(&peer::timer_file(&dir))
}

/// The bare timer loop at the plant's rate, on the plant's CPUs, for `ticks` (or until stopped).
fn timer_spec(
    o: &BenchOptions,
    plan: &common::placement::Plan,
    dir: &Path,
    ticks: u64,
) -> PeerSpec {
    PeerSpec {
        transport: Transport::Iceoryx2,
        pattern: Pattern::PlantState,
        role: Role::Timer,
        index: 0,
        peers: o.followers,
        rate_hz: o.plant_hz,
        count: ticks,
        start_ns: 0,
        dir: dir.to_path_buf(),
        wait: o.wait.as_str().to_string(),
        spin_us: o.wait.spin_us().unwrap_or(0),
        targets: vec![],
        cpus: plan.cpus_of("plant"),
    }
}

/// The baselines that run beside the fleet, through the same seconds and the same noise of a
/// shared machine: the bare timer loop and, over hosts, bare Zenoh 1 → hosts − 1. Both start
/// before the fleet and stop after it; what they measured is cut to the plant's ticks.
struct Beside {
    dir: PathBuf,
    timer: Fleet<String>,
    domain: Option<(Domain, iceoryx2::config::Config)>,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    zenoh: Option<ZenohThread>,
}

type ZenohThread = std::thread::JoinHandle<Result<bridge::latency::Series, bridge::BridgeError>>;

impl Beside {
    fn start(o: &BenchOptions, plan: &common::placement::Plan) -> Result<Self, RunError> {
        let (dir, domain, config) = baseline_domain(&o.out.join("beside").join("timer"))?;
        let mut timer = Fleet::<String>::new(&dir)?;
        add_peer(&mut timer, &timer_spec(o, plan, &dir, u64::MAX))?;
        station::write_pids(&dir, &timer);
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let mut beside = Beside {
            dir,
            timer,
            domain: Some((domain, config)),
            stop: stop.clone(),
            zenoh: None,
        };
        if o.hosts > 1 {
            let endpoint = bridge::free_tcp_endpoint()?;
            let (receivers, rate) = (o.hosts - 1, o.camera_hz);
            // Long enough for any fleet; stopped when the fleet has ended.
            let limit = Duration::from_secs_f64(o.duration * 10.0 + 600.0);
            let (warm, is_warm) = std::sync::mpsc::channel();
            beside.zenoh = Some(std::thread::spawn(move || {
                // A receiver gone means the bench has given up waiting: nothing to tell.
                let warm = move || {
                    let _ = warm.send(());
                };
                bridge::latency::one_to_n_until(&endpoint, receivers, rate, (&stop, limit), warm)
            }));
            beside.wait_until_sending(&is_warm)?;
        }
        Ok(beside)
    }

    /// Holds the fleet back until bare Zenoh is sending, so that it runs through all of the
    /// plant's ticks: under load its sessions may take longer to warm than the fleet to start.
    fn wait_until_sending(
        &mut self,
        is_warm: &std::sync::mpsc::Receiver<()>,
    ) -> Result<(), RunError> {
        use std::sync::mpsc::RecvTimeoutError;
        match is_warm.recv_timeout(Duration::from_secs(60)) {
            Ok(()) => Ok(()),
            // The thread ended before it was warm: its error says why.
            Err(RecvTimeoutError::Disconnected) => match self.shut_down() {
                Some(Err(e)) => Err(e),
                _ => Err(RunError::ChildFailed(
                    "the bare Zenoh baseline beside the fleet ended before sending".into(),
                )),
            },
            Err(RecvTimeoutError::Timeout) => {
                // Stuck in its set-up, it would not see `stop`: left to end with the bench.
                self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
                drop(self.zenoh.take());
                Err(RunError::ChildFailed(
                    "the bare Zenoh baseline beside the fleet was not sending after 60 s".into(),
                ))
            }
        }
    }

    /// Stops both and cuts what they measured to the fleet's ticks.
    fn finish(
        mut self,
        fleet: Option<&FleetFigures>,
    ) -> Result<(TimerReport, Option<report::ZenohBaseline>), RunError> {
        let series = self.shut_down();
        let Some(fleet) = fleet else {
            return Ok((TimerReport::default(), None));
        };
        let m = &self.timer.members[0];
        if !m.exit.is_some_and(|s| s.success()) {
            return Err(RunError::ChildFailed(format!(
                "the timer loop beside the fleet ended with {}; see {}",
                station::describe(m.exit),
                self.dir.join("logs").display()
            )));
        }
        let (from, to) = fleet.window()?;
        let timer = peer::TimerTicks::load(&peer::timer_ticks_file(&self.dir))?
            .within(from, fleet.ticks)?;
        let zenoh = match series {
            Some(s) => Some(zenoh_baseline(&s?.within(from, to)?)),
            None => None,
        };
        Ok((timer, zenoh))
    }

    /// Stops both, once, and returns what Zenoh measured (None when it was not run or was
    /// already stopped).
    fn shut_down(&mut self) -> Option<Result<bridge::latency::Series, RunError>> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        let series = self.zenoh.take().map(|z| match z.join() {
            Ok(r) => r.map_err(RunError::from),
            Err(_) => Err(RunError::ChildFailed(
                "the bare Zenoh baseline beside the fleet panicked".into(),
            )),
        });
        if let Some((domain, config)) = self.domain.take() {
            self.timer.stop_all(Duration::from_secs(10));
            domain.remove_checked(&config, "the timer loop beside the fleet");
        }
        series
    }
}

impl Drop for Beside {
    fn drop(&mut self) {
        let _ = self.shut_down();
    }
}

/// The folder of one baseline process group (created, absolute) and a fresh domain in it.
fn baseline_domain(
    dir: &Path,
) -> Result<(std::path::PathBuf, Domain, iceoryx2::config::Config), RunError> {
    std::fs::create_dir_all(dir).map_err(RunError::io(format!("creating {}", dir.display())))?;
    let dir = dir
        .canonicalize()
        .map_err(RunError::io(format!("resolving {}", dir.display())))?;
    let (domain, config) = Domain::install(&dir)?;
    Ok((dir, domain, config))
}

fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 {
        a / b
    } else {
        f64::NAN
    }
}

fn ratios(
    hops: &BTreeMap<String, Percentiles>,
    baselines: &BTreeMap<String, Baseline>,
) -> BTreeMap<String, f64> {
    let mut r = BTreeMap::new();
    let Some(ice) = baselines.get("iceoryx2") else {
        return r;
    };
    let pairs = [
        (
            "leader_to_follower",
            &ice.one_to_many,
            "iceoryx2_one_to_many",
        ),
        ("robot_to_plant", &ice.many_to_one, "iceoryx2_many_to_one"),
    ];
    // p50 over p50 and p99 over p99, under the key `key` makes of "p50" and "p99".
    let mut both = |key: &dyn Fn(&str) -> String, a: &Percentiles, b: &Percentiles| {
        r.insert(key("p50"), ratio(a.p50_us, b.p50_us));
        r.insert(key("p99"), ratio(a.p99_us, b.p99_us));
    };
    for (hop, base, name) in pairs {
        if let Some(h) = hops.get(hop) {
            both(&|q| format!("{hop}_{q}_over_{name}_{q}"), h, base);
        }
    }
    for other in ["unix_socket", "udp"] {
        if let Some(b) = baselines.get(other) {
            for (pat, x, i) in [
                ("one_to_many", &b.one_to_many, &ice.one_to_many),
                ("many_to_one", &b.many_to_one, &ice.many_to_one),
                ("plant_state", &b.plant_state, &ice.plant_state),
            ] {
                both(&|q| format!("{other}_over_iceoryx2_{pat}_{q}"), x, i);
            }
        }
    }
    r
}

/// One transport, both fan-outs, each in processes of its own.
fn baseline(
    o: &BenchOptions,
    plan: &common::placement::Plan,
    t: Transport,
) -> Result<Baseline, RunError> {
    let dir = o.out.join("baselines").join(t.as_str());
    let mut per = BTreeMap::new();
    for p in Pattern::ALL {
        let pdir = dir.join(p.hop());
        run_pattern(o, plan, t, p, &pdir)?;
        per.extend(latency::merged_histograms(&pdir));
    }
    let get = |p: Pattern| per.get(p.hop()).map(Percentiles::of).unwrap_or_default();
    Ok(Baseline {
        all: latency::combined(
            [Pattern::OneToMany, Pattern::ManyToOne]
                .iter()
                .filter_map(|p| per.get(p.hop())),
        ),
        one_to_many: get(Pattern::OneToMany),
        many_to_one: get(Pattern::ManyToOne),
        plant_state: get(Pattern::PlantState),
        plant_state_bytes: Pattern::PlantState.payload_bytes(o.followers),
    })
}

fn run_pattern(
    o: &BenchOptions,
    plan: &common::placement::Plan,
    t: Transport,
    p: Pattern,
    dir: &Path,
) -> Result<(), RunError> {
    let (dir, domain, config) = baseline_domain(dir)?;
    let result = run_peers(o, plan, t, p, &dir);
    // Every peer is reaped once run_peers returns (its Fleet is dropped).
    domain.remove_checked(&config, "a baseline");
    result
}

fn run_peers(
    o: &BenchOptions,
    plan: &common::placement::Plan,
    t: Transport,
    p: Pattern,
    dir: &Path,
) -> Result<(), RunError> {
    let n = o.followers;
    let rate_hz = match p {
        Pattern::PlantState => o.plant_hz,
        _ => o.camera_hz,
    };
    let count = (o.baseline_duration * rate_hz as f64).round().max(1.0) as u64;
    let spec = |role, index, start_ns, targets: Vec<String>| PeerSpec {
        transport: t,
        pattern: p,
        role,
        index,
        peers: n,
        rate_hz,
        count,
        start_ns,
        dir: dir.to_path_buf(),
        wait: o.wait.as_str().to_string(),
        spin_us: o.wait.spin_us().unwrap_or(0),
        targets,
        cpus: plan.cpus_of(&p.stands_for(role, index)),
    };
    let what = format!("baseline {} {}", t.as_str(), p.hop());
    let mut fleet = Fleet::<String>::new(dir)?;
    let receivers = p.receivers(n);
    for i in 0..receivers {
        add_peer(&mut fleet, &spec(Role::Receiver, i, 0, vec![]))?;
    }
    // Receivers say where they listen once they can receive.
    let mut addresses = vec![String::new(); receivers];
    let setup = Instant::now();
    for (i, a) in addresses.iter_mut().enumerate() {
        let path = peer::ready_file(dir, i);
        loop {
            if let Ok(text) = std::fs::read_to_string(&path) {
                *a = text;
                break;
            }
            interrupted()?;
            let dead = fleet.poll();
            if !dead.is_empty() || setup.elapsed() > Duration::from_secs(60) {
                return Err(RunError::ChildFailed(format!(
                    "{what}: receiver-{i} did not start; see {}",
                    dir.join("logs").display()
                )));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
    // Senders start together, after every one of them had time to open its ports.
    let senders = p.senders(n);
    let start_ns = monotonic_ns() + 1_000_000_000 + 20_000_000 * senders as u64;
    for i in 0..senders {
        add_peer(
            &mut fleet,
            &spec(Role::Sender, i, start_ns, addresses.clone()),
        )?;
    }
    let limit = o.baseline_duration + 60.0 + 0.01 * senders as f64;
    wait_for_peers(&mut fleet, dir, &what, limit)
}

/// Starts `ringleader bench-peer` for a spec.
fn add_peer(fleet: &mut Fleet<String>, s: &PeerSpec) -> Result<usize, RunError> {
    let json = serde_json::to_string(s).map_err(RunError::json("the bench scenario"))?;
    fleet.add(
        s.name(),
        "ringleader",
        vec!["bench-peer".into(), "--spec".into(), json],
    );
    let i = fleet.members.len() - 1;
    fleet.spawn(i)?;
    Ok(i)
}

/// Starts `specs` and waits until each has finished.
fn run_specs(
    o: &BenchOptions,
    specs: &[PeerSpec],
    dir: &Path,
    what: &str,
    seconds: f64,
) -> Result<(), RunError> {
    let _ = o;
    let mut fleet = Fleet::<String>::new(dir)?;
    for s in specs {
        add_peer(&mut fleet, s)?;
    }
    wait_for_peers(&mut fleet, dir, what, seconds + 60.0)
}

/// Reaps the peers as they finish; each must end successfully within `limit_s`.
fn wait_for_peers(
    fleet: &mut Fleet<String>,
    dir: &Path,
    what: &str,
    limit_s: f64,
) -> Result<(), RunError> {
    station::write_pids(dir, fleet);
    let limit = Duration::from_secs_f64(limit_s);
    let begun = Instant::now();
    while fleet.members.iter().any(|m| m.alive()) {
        if begun.elapsed() > limit {
            return Err(RunError::ChildFailed(format!(
                "{what} did not finish within {} s; see {}",
                limit.as_secs(),
                dir.join("logs").display()
            )));
        }
        interrupted()?;
        fleet.poll();
        // The parent only reaps here; the measured peers sleep on their own clocks.
        std::thread::sleep(Duration::from_millis(20));
    }
    for m in &fleet.members {
        if !m.exit.is_some_and(|s| s.success()) {
            return Err(RunError::ChildFailed(format!(
                "{what}: {} ended with {}; see {}",
                m.id,
                station::describe(m.exit),
                dir.join("logs").join(format!("{}.log", m.id)).display()
            )));
        }
    }
    Ok(())
}

/// Ctrl-C or SIGTERM: the peers are stopped when their Fleet is dropped.
fn interrupted() -> Result<(), RunError> {
    if ipc::termination_requested() {
        return Err(RunError::Interrupted("during the benchmark"));
    }
    Ok(())
}

fn row(name: &str, p: &Percentiles) -> String {
    format!(
        "{name:<26} {:>8} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>9.1}\n",
        p.count, p.p50_us, p.p90_us, p.p99_us, p.p999_us, p.max_us
    )
}

/// "12.3× below" or "2.0× above" for a ratio reference / measured.
fn below_or_above(times_below: f64) -> String {
    if times_below >= 1.0 {
        format!("{times_below:.1}× below")
    } else {
        format!("{:.1}× above", 1.0 / times_below)
    }
}

/// The table `ringleader bench` prints.
pub fn table(r: &BenchReport) -> String {
    [
        table_hops(r),
        table_dora(r),
        table_baselines(r),
        table_zenoh(r),
        table_ratios(r),
        table_deadlines(r),
        table_processes(r),
    ]
    .concat()
}

/// The configuration, then every hop with its ratio to the floor, then the floor.
fn table_hops(r: &BenchReport) -> String {
    let c = &r.config;
    let mut s = format!(
        "bench  {} followers, realtime {} s, plant {} Hz, camera {} Hz, wait {}{}, placement {}{}\n",
        c.followers,
        c.duration_s,
        c.plant_hz,
        c.camera_hz,
        c.wait,
        c.spin_us
            .map(|u| format!(" (spin {u} µs)"))
            .unwrap_or_default(),
        c.layout,
        if c.cpus.is_empty() {
            String::new()
        } else {
            format!(" on CPU {}", c.cpus)
        }
    );
    s += &format!(
        "{:<26} {:>8} {:>8} {:>8} {:>8} {:>8} {:>9}   over the floor\n",
        "hop [µs]", "count", "p50", "p90", "p99", "p99.9", "max"
    );
    let floor_of = |hop: &str| {
        let get = |q: &str| {
            r.over_floor
                .get(&format!("{hop}_{q}"))
                .copied()
                .unwrap_or(f64::NAN)
        };
        format!("   p50 {:.1}×, p99 {:.1}×", get("p50"), get("p99"))
    };
    for hop in HOPS {
        if let Some(p) = r.hops.get(hop) {
            s += row(hop, p).trim_end();
            s += &floor_of(hop);
            s.push('\n');
        }
    }
    s + &row("floor: a hand-off 1→1", &r.floor)
}

/// Over hosts: each bridged hop against bare Zenoh beside the fleet, and on its own.
fn table_zenoh(r: &BenchReport) -> String {
    let Some(z) = &r.zenoh else {
        return String::new();
    };
    let mut s = row(&format!("zenoh 1→{} (bare)", z.receivers), &z.latency);
    if let Some(a) = &r.zenoh_apart {
        s += &row(&format!("zenoh 1→{} on its own", a.receivers), &a.latency);
    }
    let get = |k: String| r.ratios.get(&k).copied().unwrap_or(f64::NAN);
    for hop in HOPS {
        let bridged = format!("{hop}{}", latency::BRIDGED);
        if let Some(p) = r.hops.get(&bridged) {
            s += row(&bridged, p).trim_end();
            s += &format!(
                "   over zenoh p50 {:.1}×, p99 {:.1}× (on its own: {:.1}×, {:.1}×)\n",
                get(format!("{hop}_bridged_p50_over_zenoh_p50")),
                get(format!("{hop}_bridged_p99_over_zenoh_p99")),
                get(format!("{hop}_bridged_p50_over_zenoh_apart_p50")),
                get(format!("{hop}_bridged_p99_over_zenoh_apart_p99")),
            );
        }
    }
    if let Some(f) = &r.free_bridge {
        s += &format!(
            "a free bridge: leader_to_follower p50 {:.1} µs, the floor + zenoh 1→{} + iceoryx2 1→{} added, {:.1}× zenoh's; the bridged hop's is {:.1}× it\n",
            f.p50_us, z.receivers, r.config.followers, f.over_zenoh_p50, f.bridged_over_free_p50
        );
    }
    for (what, z) in [
        ("beside the fleet", Some(z)),
        ("on its own", r.zenoh_apart.as_ref()),
    ] {
        if let Some(z) = z.filter(|z| z.lost > 0) {
            s += &format!(
                "zenoh baseline {what}: {} of {} messages not received\n",
                z.lost,
                z.sent * z.receivers as u64
            );
        }
    }
    s
}

fn table_dora(r: &BenchReport) -> String {
    format!(
        "dora-rs    leader_to_follower p50 {:.1} µs against dora-rs's {:.0} µs left free ({}) and {:.1} µs on one vCPU ({}); dora's are the hot-path issue's figures for a 40 B message on this machine type, not measured here\n",
        r.dora.leader_to_follower_p50_us,
        r.dora.dora_p50_free_us,
        below_or_above(r.dora.times_below_free),
        r.dora.dora_p50_one_vcpu_us,
        below_or_above(r.dora.times_below_one_vcpu),
    )
}

/// Each transport's fan-outs, then each one's plant/state-sized messages.
fn table_baselines(r: &BenchReport) -> String {
    let c = &r.config;
    let n = c.followers;
    let mut s = format!(
        "baselines, same payloads (72 B broadcast, 136 B command at {} Hz; plant/state at {} Hz), same wait, {} s each:\n",
        c.camera_hz, c.plant_hz, c.baseline_duration_s
    );
    for (t, b) in &r.baselines {
        s += &row(&format!("{t} 1→{n}"), &b.one_to_many);
        s += &row(&format!("{t} {n}→1"), &b.many_to_one);
    }
    for (t, b) in &r.baselines {
        s += &row(
            &format!("{t} state {:.1} KB", b.plant_state_bytes as f64 / 1000.0),
            &b.plant_state,
        );
    }
    s
}

fn table_ratios(r: &BenchReport) -> String {
    let n = r.config.followers;
    let get = |k: &str| r.ratios.get(k).copied().unwrap_or(f64::NAN);
    let mut s = format!(
        "ratios     leader_to_follower / iceoryx2 1→{n}: p50 {:.2}×, p99 {:.2}×; robot_to_plant / iceoryx2 {n}→1: p50 {:.2}×, p99 {:.2}×\n",
        get("leader_to_follower_p50_over_iceoryx2_one_to_many_p50"),
        get("leader_to_follower_p99_over_iceoryx2_one_to_many_p99"),
        get("robot_to_plant_p50_over_iceoryx2_many_to_one_p50"),
        get("robot_to_plant_p99_over_iceoryx2_many_to_one_p99"),
    );
    for other in ["unix_socket", "udp"] {
        s += &format!(
            "           {other} / iceoryx2: 1→{n} p50 {:.2}× p99 {:.2}×, {n}→1 p50 {:.2}× p99 {:.2}×, state p50 {:.2}× p99 {:.2}×\n",
            get(&format!("{other}_over_iceoryx2_one_to_many_p50")),
            get(&format!("{other}_over_iceoryx2_one_to_many_p99")),
            get(&format!("{other}_over_iceoryx2_many_to_one_p50")),
            get(&format!("{other}_over_iceoryx2_many_to_one_p99")),
            get(&format!("{other}_over_iceoryx2_plant_state_p50")),
            get(&format!("{other}_over_iceoryx2_plant_state_p99")),
        );
    }
    s
}

/// The fleet's missed plant ticks, then the bare timer loop's beside them.
fn table_deadlines(r: &BenchReport) -> String {
    let mut s = format!(
        "deadlines  {} of {} plant ticks missed (later than one period){}\n",
        r.deadline_misses,
        r.ticks,
        r.tick_lateness
            .as_ref()
            .map(|l| format!(
                "; tick lateness p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs",
                l.p50_us, l.p99_us, l.max_us
            ))
            .unwrap_or_default()
    );
    s += &format!(
        "           bare timer loop on the plant's CPU{}, beside the fleet in its ticks: {} of {} ticks missed, lateness p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs; the fleet missed {}, {} ({} {DEADLINE_MISSES_GOAL}× the loop's)\n",
        if r.timer.sched_fifo { ", SCHED_FIFO" } else { "" },
        r.timer.deadline_misses,
        r.timer.ticks,
        r.timer.tick_lateness.p50_us,
        r.timer.tick_lateness.p99_us,
        r.timer.tick_lateness.max_us,
        r.deadline_misses,
        if r.deadline_misses_over_timer.is_finite() {
            format!("{:.2}× as many", r.deadline_misses_over_timer)
        } else {
            "no ratio: the loop missed none".into()
        },
        if r.deadline_misses_goal_met { "within" } else { "more than" },
    );
    if let Some(t) = &r.timer_apart {
        s += &format!(
            "           the same loop on its own afterwards: {} of {} ticks missed, lateness p50 {:.0} µs, p99 {:.0} µs, max {:.0} µs\n",
            t.deadline_misses,
            t.ticks,
            t.tick_lateness.p50_us,
            t.tick_lateness.p99_us,
            t.tick_lateness.max_us,
        );
    }
    s
}

/// One row per process, except the followers: one row for all of them, with their range.
fn table_processes(r: &BenchReport) -> String {
    let mut s = format!(
        "{:<26} {:>8} {:>12} {:>8} {:>9}\n",
        "process", "CPU %", "peak RSS MiB", "CPUs", "wake/frm"
    );
    let (followers, others): (Vec<&ProcessFigures>, Vec<&ProcessFigures>) = r
        .processes
        .iter()
        .partition(|p| p.name.starts_with("follower-"));
    for p in others {
        s += &format!(
            "{:<26} {:>8.1} {:>12.1} {:>8} {:>9.2}\n",
            p.name,
            p.cpu_percent,
            p.peak_rss_kib as f64 / 1024.0,
            p.cpus,
            p.wakeups_per_frame
        );
    }
    if !followers.is_empty() {
        let cpu: Vec<f64> = followers.iter().map(|p| p.cpu_percent).collect();
        let rss: Vec<u64> = followers.iter().map(|p| p.peak_rss_kib).collect();
        s += &format!(
            "{:<26} {:>8.1} {:>12.1}   (each: CPU {:.1}–{:.1} %, RSS max {:.1} MiB)\n",
            format!("{} followers, in all", followers.len()),
            cpu.iter().sum::<f64>(),
            rss.iter().sum::<u64>() as f64 / 1024.0,
            cpu.iter().cloned().fold(f64::INFINITY, f64::min),
            cpu.iter().cloned().fold(0.0, f64::max),
            rss.iter().max().copied().unwrap_or(0) as f64 / 1024.0
        );
    }
    s
}
