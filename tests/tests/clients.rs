//! External clients attach to a live fleet: the Python example (`examples/python/watch_fleet.py`)
//! reads `plant/state`, and the iox2 CLI, run from the run folder, lists the fleet.

use std::path::{Path, PathBuf};
use std::process::{Child, Output};
use std::time::{Duration, Instant};
use tests::*;

/// A realtime run (1 kHz plant, 100 Hz camera) long enough for the clients, stopped by hand.
/// `trajectory_interval` is one tick when `every_tick`, so that every state a client sees is
/// also a row of trajectory.csv.
fn live_scenario(every_tick: bool) -> String {
    let t = preset("paper-simulation.toml");
    let t = set(&t, "", "duration", "60.0");
    let t = set(&t, "summary", "settle_after", "30.0");
    let t = set(&t, "clock", "mode", "\"realtime\"");
    let t = set(&t, "tracker", "rate_hz", "100");
    if every_tick {
        set(&t, "record", "trajectory_interval", "0.001")
    } else {
        t
    }
}

/// The station of a live run; interrupted (and so cleaned up) on drop if a check fails first.
struct LiveRun {
    child: Option<Child>,
    run: PathBuf,
}

impl LiveRun {
    fn start(dir: &TestDir, every_tick: bool) -> Self {
        let sc = dir.file("live.toml", &live_scenario(every_tick));
        let run = dir.run_dir("run");
        let child = spawn_run(&sc, &run, &[]);
        let live = LiveRun {
            child: Some(child),
            run,
        };
        live.wait_until_running();
        live
    }

    /// Bounded wait until the fleet is up: the plant only logs once every process is ready.
    fn wait_until_running(&self) {
        let deadline = Instant::now() + Duration::from_secs(60);
        while std::fs::metadata(self.run.join("trajectory.csv")).map_or(0, |m| m.len()) == 0 {
            assert!(
                Instant::now() < deadline,
                "the run never started: {}",
                self.run.display()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Ctrl-C to the station: it stops the fleet and cleans up (exit non-zero: interrupted).
    fn stop(&mut self) -> Output {
        let child = self.child.take().expect("the run is going");
        // SAFETY: signals the station this test started.
        unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
        child.wait_with_output().expect("ringleader exits")
    }
}

impl Drop for LiveRun {
    fn drop(&mut self) {
        if self.child.is_some() {
            let _ = self.stop();
        }
    }
}

/// One printed line: tick, t, and (name, x, y) per robot.
fn parse_line(line: &str) -> (u64, f64, Vec<(String, f64, f64)>) {
    let mut parts = line.split("  ");
    let tick = parts
        .next()
        .and_then(|p| p.strip_prefix("tick "))
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no tick in {line:?}"));
    let t = parts
        .next()
        .and_then(|p| p.strip_prefix("t "))
        .and_then(|p| p.strip_suffix(" s"))
        .and_then(|p| p.parse().ok())
        .unwrap_or_else(|| panic!("no t in {line:?}"));
    let robots = parts
        .map(|p| {
            let (name, xy) = p
                .split_once(" (")
                .unwrap_or_else(|| panic!("bad robot {p:?} in {line:?}"));
            let (x, y) = xy
                .trim_end_matches(')')
                .split_once(", ")
                .and_then(|(x, y)| Some((x.parse().ok()?, y.parse().ok()?)))
                .unwrap_or_else(|| panic!("bad position {p:?} in {line:?}"));
            (name.to_string(), x, y)
        })
        .collect();
    (tick, t, robots)
}

fn watch_fleet() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/python/watch_fleet.py")
}

#[test]
fn python_example_prints_the_plant_state_of_a_live_fleet() {
    let dir = TestDir::new("python-watch");
    let mut live = LiveRun::start(&dir, true);
    let mut py = python();
    py.arg(watch_fleet())
        .arg("--run")
        .arg(&live.run)
        .args(["--count", "20", "--timeout", "30"]);
    let w = run_cmd(py, Some(&live.run)).expect_success();
    let out = live.stop();
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("interrupted"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let stdout = w.stdout();
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 20, "{}", w.describe());
    let names: Vec<String> = std::iter::once("leader".to_string())
        .chain((1..=8).map(|i| format!("f{i}")))
        .collect();
    let traj = trajectory(&live.run);
    let mut last_tick = None;
    for line in &lines {
        let (tick, t, robots) = parse_line(line);
        assert!(last_tick < Some(tick), "ticks must increase: {stdout}");
        last_tick = Some(tick);
        assert!((t - tick as f64 * 1e-3).abs() < 1e-3, "{line}");
        let got: Vec<&String> = robots.iter().map(|r| &r.0).collect();
        assert_eq!(got, names.iter().collect::<Vec<_>>(), "{line}");
        // Every tick is a row of trajectory.csv: the printed positions (to 0.01 cm) are the
        // plant's true state at that tick.
        let step = traj
            .steps
            .get(tick as usize)
            .unwrap_or_else(|| panic!("tick {tick} is not in trajectory.csv"));
        assert!((step[0].t - tick as f64 * 1e-3).abs() < 1e-9, "{line}");
        for (row, (name, x, y)) in step.iter().zip(&robots) {
            assert!(x.is_finite() && y.is_finite(), "{line}");
            assert!(
                (row.q[0] - x).abs() <= 0.0051 && (row.q[1] - y).abs() <= 0.0051,
                "{name} printed ({x}, {y}), trajectory.csv has {:?} at tick {tick}",
                row.q
            );
        }
    }
    assert_clean(&live.run);
}

#[test]
fn python_example_fails_clearly_without_a_run() {
    let dir = TestDir::new("python-no-run");
    let mut py = python();
    py.arg(watch_fleet())
        .arg("--run")
        .arg(dir.path.join("nothing"));
    let w = run_cmd(py, None);
    assert_eq!(w.code(), Some(1), "{}", w.describe());
    assert!(
        w.stderr().contains("config/iceoryx2.toml does not exist"),
        "{}",
        w.describe()
    );
}

#[test]
fn iox2_cli_lists_the_fleet_from_the_run_folder() {
    let dir = TestDir::new("iox2-cli");
    let mut live = LiveRun::start(&dir, false);
    let mut nodes = iox2();
    nodes.args(["node", "list"]).current_dir(&live.run);
    let nodes = run_cmd(nodes, Some(&live.run)).expect_success();
    let mut services = iox2();
    services.args(["service", "list"]).current_dir(&live.run);
    let services = run_cmd(services, Some(&live.run)).expect_success();
    live.stop();

    let listed = nodes.stdout();
    let mut expected: Vec<String> = ["station", "plant", "tracker", "leader"]
        .iter()
        .map(|n| n.to_string())
        .collect();
    expected.extend((1..=8).map(|i| format!("follower-{i}")));
    for name in &expected {
        assert!(
            listed.contains(&format!("name: Some(\"{name}\")")),
            "{name} missing\n{}",
            nodes.describe()
        );
    }
    assert!(
        listed.contains(&format!("num: {}", expected.len())),
        "{}",
        nodes.describe()
    );
    assert!(!listed.contains("state: Dead"), "{}", nodes.describe());

    let listed = services.stdout();
    let mut expected = vec![
        "PublishSubscribe(\"plant/state\")".to_string(),
        "Event(\"plant/state\")".into(),
        "PublishSubscribe(\"leader/state\")".into(),
        "PublishSubscribe(\"mission\")".into(),
        "PublishSubscribe(\"station/fleet\")".into(),
        // The fleet wakes through doorbells; observers keep an event on the broadcasts.
        "Event(\"leader/state\")".into(),
        "Event(\"station/fleet\")".into(),
    ];
    for i in 0..=8 {
        expected.push(format!("PublishSubscribe(\"robot/{i}/pose\")"));
        expected.push(format!("PublishSubscribe(\"robot/{i}/cmd\")"));
    }
    for s in &expected {
        assert!(listed.contains(s), "{s} missing\n{}", services.describe());
    }
    // iox2 only reads: the run still cleans up completely.
    assert_clean(&live.run);
}
