//! Every run cleans up after itself, failed ones included: no child process, no file of the run
//! in /dev/shm or under its iceoryx2 root.

use std::path::Path;
use std::time::{Duration, Instant};
use tests::*;

/// Waits (bounded) until the run has started its fleet and written trajectory rows.
fn wait_until_running(run: &Path) -> serde_json::Value {
    let deadline = Instant::now() + Duration::from_secs(60);
    loop {
        let rows = std::fs::metadata(run.join("trajectory.csv"))
            .map(|m| m.len())
            .unwrap_or(0);
        if let (Ok(text), true) = (std::fs::read_to_string(run.join("pids.json")), rows > 0) {
            if let Ok(v) = serde_json::from_str::<serde_json::Value>(&text) {
                return v;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the run never started: {}",
            run.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn pid_of(pids: &serde_json::Value, name: &str) -> i32 {
    pids["processes"]
        .as_array()
        .and_then(|a| a.iter().find(|p| p["name"] == name))
        .and_then(|p| p["pid"].as_i64())
        .unwrap_or_else(|| panic!("{name} not in pids.json: {pids}")) as i32
}

fn start_long_run(dir: &TestDir) -> (std::process::Child, std::path::PathBuf) {
    let sc = dir.file("long.toml", &preset("paper-simulation.toml"));
    let run = dir.run_dir("run");
    let child = spawn_run(&sc, &run, &[]);
    (child, run)
}

#[test]
fn a_run_whose_plant_dies_fails_and_cleans_up() {
    let dir = TestDir::new("plant-dies");
    let (child, run) = start_long_run(&dir);
    let pids = wait_until_running(&run);
    // SAFETY: signals a process of this test's own run.
    unsafe { libc::kill(pid_of(&pids, "plant"), libc::SIGKILL) };
    let out = child.wait_with_output().expect("ringleader exits");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(5), "CHILD_FAILED expected\n{err}");
    assert!(err.contains("plant"), "the error names the plant: {err}");
    assert_clean(&run);
}

#[test]
fn interrupting_the_station_stops_and_cleans_the_fleet() {
    let dir = TestDir::new("interrupt");
    let (child, run) = start_long_run(&dir);
    let pids = wait_until_running(&run);
    assert!(process_alive(pid_of(&pids, "follower-3")));
    // SAFETY: signals the station this test started.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().expect("ringleader exits");
    assert!(!out.status.success(), "an interrupted run is not a success");
    assert!(String::from_utf8_lossy(&out.stderr).contains("interrupted"));
    assert_clean(&run);
}
