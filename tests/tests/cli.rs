//! Bad input on the command line and in scenario files: a clear error that names what is wrong,
//! the documented exit code, and nothing started or left behind.

use tests::*;

const CONFIG_INVALID: i32 = 2;

fn refused(name: &str, scenario: &str, args: &[&str], expect: &[&str]) {
    let dir = TestDir::new(name);
    let sc = dir.file("bad.toml", scenario);
    let run = dir.run_dir("run");
    let ran = run_scenario(&sc, &run, args);
    assert_eq!(ran.code(), Some(CONFIG_INVALID), "{}", ran.describe());
    let err = ran.stderr();
    for e in expect {
        assert!(
            err.contains(e),
            "error should mention {e:?}\n{}",
            ran.describe()
        );
    }
    assert!(!err.contains("panicked"), "{}", ran.describe());
    assert!(
        !run.exists(),
        "a refused scenario must not create its run folder"
    );
}

/// The plant and the tracker run with the station on the first host
/// (docs/hosts.md): a scenario that puts one elsewhere is refused, naming it.
#[test]
fn the_plant_on_another_host_than_the_station_is_refused() {
    refused(
        "hosts",
        "[[hosts]]\nname = \"base\"\nprocesses = [\"follower-1\"]\n[[hosts]]\nname = \"shelf-a\"\nprocesses = [\"plant\"]\n",
        &[],
        &["hosts", "plant runs on host shelf-a", "first host (base)"],
    );
}

#[test]
fn unknown_key_is_refused_by_name() {
    refused(
        "unknown-key",
        "[plant]\nrate_hz = 1000\nratehz = 5\n",
        &[],
        &["ratehz"],
    );
}

#[test]
fn outer_radius_not_above_inner_is_refused() {
    refused(
        "ring",
        "[region]\nr_outer = 20.0\nr_inner = 30.0\n",
        &[],
        &["region.r_outer"],
    );
}

#[test]
fn negative_rate_is_refused() {
    refused(
        "rate",
        "[tracker]\nrate_hz = -30\n",
        &[],
        &["tracker.rate_hz", "positive"],
    );
}

#[test]
fn nan_is_refused() {
    refused(
        "nan",
        "[avoidance]\nk = nan\n",
        &[],
        &["avoidance.k", "finite"],
    );
}

#[test]
fn list_of_the_wrong_length_is_refused() {
    refused(
        "list",
        "[followers]\ncount = 4\nomega = [1.0, 2.0, 3.0]\n",
        &[],
        &["followers.omega has 3 values, expected 4"],
    );
}

#[test]
fn zero_followers_are_refused() {
    refused(
        "zero",
        "[followers]\ncount = 0\n",
        &[],
        &["followers.count"],
    );
}

#[test]
fn bad_overrides_are_refused() {
    refused("speed", "", &["--speed", "-2"], &["clock.speed"]);
    refused("duration", "", &["--duration", "nan"], &["duration"]);
    // clap refuses an unknown clock mode itself, with its usage exit code (2)
    refused("clock", "", &["--clock", "fast"], &["lockstep"]);
}

/// The flags of real hosts: a standing-by agent without a station's endpoint, with a host name
/// that cannot be a Zenoh key or an endpoint that is not one, and `run --agents remote` with a
/// key that is not one, remote flags without `--agents remote`, or a one-host scenario: each
/// refused by name, and no run folder made.
#[test]
fn bad_remote_host_flags_are_refused() {
    let dir = TestDir::new("remote-flags");
    let key = dir.run_dir("fleet.key");
    let mut c = ringleader();
    c.args(["keygen", "--out"]).arg(&key);
    run_cmd(c, None).expect_success();
    let again = {
        let mut c = ringleader();
        c.args(["keygen", "--out"]).arg(&key);
        run_cmd(c, None)
    };
    assert_eq!(again.code(), Some(1), "{}", again.describe());
    assert!(
        again.stderr().contains("exists already"),
        "{}",
        again.describe()
    );
    let k = key.display().to_string();
    for (args, code, expect) in [
        (vec!["--name", "shelf-a"], 2, "--connect"),
        (
            vec![
                "--name",
                "a/b",
                "--connect",
                "tcp/127.0.0.1:1",
                "--fleet-key",
                &k,
            ],
            2,
            "host name \"a/b\"",
        ),
        (
            vec![
                "--name",
                "shelf-a",
                "--connect",
                "nonsense",
                "--fleet-key",
                &k,
            ],
            2,
            "\"nonsense\" is not a Zenoh endpoint",
        ),
        (
            vec![
                "--name",
                "shelf-a",
                "--run",
                "/tmp",
                "--connect",
                "tcp/127.0.0.1:1",
            ],
            2,
            "cannot be used with",
        ),
    ] {
        let mut c = ringleader();
        c.arg("agent").args(&args);
        let ran = run_cmd(c, None);
        assert_eq!(ran.code(), Some(code), "{}", ran.describe());
        assert!(ran.stderr().contains(expect), "{}", ran.describe());
    }
    let bad_key = dir.file("bad.key", "not a key");
    let hosts = dir.file("hosts.toml", &preset("paper-simulation-3-hosts.toml"));
    let one = dir.file("one.toml", &preset("paper-simulation.toml"));
    let b = bad_key.display().to_string();
    for (scenario, args, code, expect) in [
        (
            &hosts,
            vec!["--agents", "remote", "--fleet-key", &b],
            1,
            "is not a fleet key",
        ),
        (
            &hosts,
            vec!["--listen", "tcp/0.0.0.0:1"],
            1,
            "go with --agents remote",
        ),
        (
            &hosts,
            vec!["--agents", "remote", "--fleet-key", &k, "--listen", "x"],
            2,
            "\"x\" is not a Zenoh endpoint",
        ),
        (
            &one,
            vec!["--agents", "remote", "--fleet-key", &k],
            1,
            "needs a scenario with [[hosts]]",
        ),
    ] {
        let run = dir.run_dir("run");
        let ran = run_scenario(scenario, &run, &args);
        assert_eq!(ran.code(), Some(code), "{}", ran.describe());
        assert!(ran.stderr().contains(expect), "{}", ran.describe());
        assert!(!run.exists(), "{}", ran.describe());
    }
}

/// Contract: a `--listen` address that the first host's agent cannot listen on (not one of this
/// machine's) fails the run at once, with the agent's own error naming the address and why,
/// not a session of the station's that could not connect; nothing is left.
#[test]
fn a_listen_address_not_of_this_machine_is_named() {
    let dir = TestDir::new("listen-elsewhere");
    let key = keygen(&dir, "fleet.key");
    let hosts = dir.file("hosts.toml", &preset("paper-simulation-3-hosts.toml"));
    let run = dir.run_dir("run");
    let k = key.display().to_string();
    // RFC 5737's documentation block: no machine's own address.
    let listen = "tcp/192.0.2.1:7447";
    let args = ["--agents", "remote", "--fleet-key", &k, "--listen", listen];
    let started = std::time::Instant::now();
    let ran = run_scenario(&hosts, &run, &args);
    assert_eq!(ran.code(), Some(4), "{}", ran.describe());
    let err = ran.stderr();
    for said in [
        "agent-base exited",
        listen,
        "Cannot assign requested address",
    ] {
        assert!(err.contains(said), "{said:?} not in {}", ran.describe());
    }
    let line = err.lines().find(|l| l.starts_with("ringleader: error:"));
    assert!(
        line.is_some_and(|l| !l.contains(".rs:")),
        "Zenoh's source places in {line:?}"
    );
    assert!(!err.contains("station's Zenoh session"), "{err}");
    let took = started.elapsed().as_secs_f64();
    assert!(took < 8.0, "took {took} s to fail");
    assert_clean(&run);
}

/// The kernel's current CPU latency target (µs), the lowest of every request held.
fn cpu_latency_target() -> i32 {
    let bytes = std::fs::read("/dev/cpu_dma_latency").expect("reading /dev/cpu_dma_latency");
    i32::from_ne_bytes(bytes[..4].try_into().expect("four bytes"))
}

/// Contract: `--cpu-latency-us N` holds the kernel's CPU latency request at N while the run
/// lasts, says so in the table and `summary.json`, and the request goes with the run. Where the
/// tests may not read the request (not root), the run must fail naming the file instead.
#[test]
fn the_cpu_latency_request_lasts_as_long_as_the_run() {
    let dir = TestDir::new("cpu-latency");
    let short = set(&preset("paper-simulation.toml"), "", "duration", "3.0");
    let sc = dir.file("short.toml", &set(&short, "summary", "settle_after", "1.0"));
    let run = dir.run_dir("run");
    let args = ["--clock", "realtime", "--cpu-latency-us", "17"];
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        let ran = run_scenario(&sc, &run, &args);
        assert!(
            ran.stderr().contains("/dev/cpu_dma_latency"),
            "{}",
            ran.describe()
        );
        assert!(!run.exists(), "{}", ran.describe());
        return;
    }
    let before = cpu_latency_target();
    assert!(before > 17, "another request holds {before} µs");
    let child = spawn_run(&sc, &run, &args);
    wait_until_logged(&run, 1.0);
    let during = cpu_latency_target();
    let out = child.wait_with_output().expect("the run ends");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(during, 17, "while the run lasts");
    assert_eq!(cpu_latency_target(), before, "after the run");
    assert_eq!(summary(&run)["cpu_latency_us"], 17);
    assert!(
        stdout.contains("CPUs held to wake within 17 µs"),
        "{stdout}"
    );
    assert_clean(&run);
}

#[test]
fn missing_scenario_file_is_named() {
    let dir = TestDir::new("missing");
    let run = dir.run_dir("run");
    let ran = run_scenario(&dir.path.join("nowhere.toml"), &run, &[]);
    assert_eq!(ran.code(), Some(CONFIG_INVALID), "{}", ran.describe());
    assert!(ran.stderr().contains("nowhere.toml"), "{}", ran.describe());
    assert!(!run.exists());
}

#[test]
fn a_non_empty_run_folder_is_not_overwritten() {
    let dir = TestDir::new("busy");
    let sc = dir.file("ok.toml", "duration = 1.0\n[followers]\ncount = 1\n");
    let run = dir.run_dir("run");
    std::fs::create_dir_all(&run).expect("mkdir");
    std::fs::write(run.join("precious.txt"), "keep me").expect("write");
    let ran = run_scenario(&sc, &run, &[]);
    assert!(!ran.out.status.success(), "{}", ran.describe());
    assert!(
        ran.stderr().contains("already holds files"),
        "{}",
        ran.describe()
    );
    assert_eq!(
        std::fs::read_to_string(run.join("precious.txt"))
            .ok()
            .as_deref(),
        Some("keep me")
    );
}

#[test]
fn every_binary_explains_itself() {
    for b in ["ringleader", "plant", "tracker", "leader", "follower"] {
        let out = std::process::Command::new(bin_dir().join(b))
            .arg("--help")
            .output()
            .expect("run");
        assert!(out.status.success(), "{b} --help failed");
        assert!(
            String::from_utf8_lossy(&out.stdout).contains("--"),
            "{b} --help says nothing"
        );
    }
}

/// Stiff gains without limits make the followers' laws overflow (docs/deviations.md): their
/// non-finite commands are dropped and counted, the watchdog brakes them, and lockstep never
/// waits on an answer it refused.
#[test]
fn non_finite_commands_are_dropped_counted_and_never_stall_lockstep() {
    let dir = TestDir::new("diverge");
    let text = "duration = 5.0\n[plant]\nrate_hz = 1000\n[followers]\ncount = 2\nk1 = 6.0\nk2 = 6.0\nstart = [[300.0, 0.0], [0.0, 300.0]]\n";
    let sc = dir.file("stiff.toml", text);
    let run = dir.run_dir("run");
    run_scenario(&sc, &run, &[]).expect_success();
    let sum = summary(&run);
    let c = &sum["plant"]["commands"];
    assert!(c["rejected_non_finite"].as_u64().unwrap_or(0) > 0, "{c}");
    assert_eq!(c["lockstep_timeouts"].as_u64(), Some(0), "{c}");
    let traj = trajectory(&run);
    for r in &traj.steps.last().expect("rows")[1..] {
        assert!(r.q.iter().chain(&r.v).all(|x| x.is_finite()), "{r:?}");
    }
    assert_clean(&run);
}
