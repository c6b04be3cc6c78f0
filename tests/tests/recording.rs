//! Recordings: `ringleader run --record` writes `recording.mcap`, read back here with the MCAP
//! project's own Python reader (`tests/python/mcap_summary.py`). In lockstep every count is exact.

use serde_json::Value;
use std::collections::BTreeMap;
use std::path::Path;
use tests::*;

/// paper-simulation for 3 s (1 kHz plant and perfect camera), follower-3 killed at 1 s.
fn scenario() -> String {
    let t = preset("paper-simulation.toml");
    let t = set(&t, "", "duration", "3.0");
    let t = set(&t, "summary", "settle_after", "1.5");
    t + "\n[[faults]]\nat = 1.0\ntarget = \"follower-3\"\naction = \"kill\"\n"
}

fn read_recording(path: &Path, every_ns: u64) -> Value {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("python/mcap_summary.py");
    let out = python()
        .arg(&script)
        .arg(path)
        .arg("--every-ns")
        .arg(every_ns.to_string())
        .output()
        .expect("start python");
    assert!(
        out.status.success(),
        "mcap_summary.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("mcap_summary.py prints JSON")
}

fn u(v: &Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("not a count: {v}"))
}

#[test]
fn recording_holds_every_topic_with_exact_counts_in_lockstep() {
    let dir = TestDir::new("recording");
    let sc = dir.file("rec.toml", &scenario());
    let run = dir.run_dir("run");
    let ran = run_scenario(&sc, &run, &["--record"]).expect_success();
    assert_clean(&run);
    assert!(
        ran.stdout().contains("recording  recording.mcap:"),
        "{}",
        ran.describe()
    );
    let s = scenario_of_run(&run);
    assert!(s.record_mcap, "--record reaches the resolved scenario");
    let sum = summary(&run);
    let rec = &sum["recording"];
    assert_eq!(u(&rec["dropped"]["total"]), 0, "{rec}");
    assert_eq!(u(&rec["recorder_timeouts"]), 0, "{rec}");

    let ticks = s.total_ticks();
    let n = s.robot_count() as u64;
    let frames = u(&sum["plant"]["frames_published"]);
    assert_eq!(frames, ticks, "a frame per tick but the last");
    let kill_tick = s.ticks(1.0);
    let scene_every = 1000 / 50;
    let interval_ns = (s.trajectory_interval * 1e9).round() as u64;

    let r = read_recording(&run.join("recording.mcap"), interval_ns);
    let channels: BTreeMap<String, Value> = r["channels"]
        .as_array()
        .expect("channels")
        .iter()
        .map(|c| (c["topic"].as_str().expect("topic").to_string(), c.clone()))
        .collect();

    // Topic → (schema, exact count).
    let mut expected: Vec<(String, &str, u64)> = vec![
        ("/plant/state".into(), "ringleader.PlantState", ticks + 1),
        ("/leader/state".into(), "ringleader.LeaderState", frames),
        ("/station/fleet".into(), "ringleader.Fleet", 1),
        ("/faults".into(), "ringleader.Fault", 1),
        ("/latency".into(), "ringleader.Latency", 1),
        ("/summary".into(), "ringleader.Summary", 1),
        (
            "/scene".into(),
            "foxglove.SceneUpdate",
            ticks / scene_every + 1,
        ),
        (
            "/scene/curve".into(),
            "foxglove.SceneUpdate",
            ticks / 1000 + 1,
        ),
        (
            "/tf".into(),
            "foxglove.FrameTransforms",
            ticks / scene_every + 1,
        ),
    ];
    for i in 0..n {
        expected.push((format!("/robot/{i}/pose"), "ringleader.Pose", frames));
        // follower-3 answered every frame before its kill, and none after.
        let commands = if i == 3 { kill_tick } else { frames };
        expected.push((format!("/robot/{i}/cmd"), "ringleader.Command", commands));
        if i > 0 {
            expected.push((
                format!("/robot/{i}/neighbours"),
                "ringleader.Neighbours",
                frames,
            ));
        }
    }
    assert_eq!(
        channels.len(),
        expected.len(),
        "channels: {:?}",
        channels.keys()
    );
    let mut total = 0;
    for (topic, schema, count) in &expected {
        let c = channels
            .get(topic)
            .unwrap_or_else(|| panic!("no channel {topic}"));
        assert_eq!(c["schema"], *schema, "{topic}");
        assert_eq!(
            c["schema_title"], *schema,
            "{topic}: the JSON schema's title"
        );
        assert_eq!(c["schema_encoding"], "jsonschema", "{topic}");
        assert_eq!(c["message_encoding"], "json", "{topic}");
        assert_eq!(u(&c["count"]), *count, "{topic}: summary-section count");
        let t = &r["topics"][topic.as_str()];
        assert_eq!(u(&t["messages"]), *count, "{topic}: messages read");
        assert_eq!(u(&t["json"]), *count, "{topic}: every message is JSON");
        assert_eq!(u(&t["finite"]), *count, "{topic}: every number is finite");
        total += count;
    }
    assert_eq!(u(&r["message_count"]), total);
    assert_eq!(u(&rec["messages"]), total, "summary.json counts the file");
    assert_eq!(
        u(&r["topics"]["/plant/state"]["last_ns"]),
        (s.duration * 1e9) as u64,
        "log time is simulated time"
    );

    // plant/state equals trajectory.csv at every logged step.
    let traj = trajectory(&run);
    let states = r["plant_state"].as_array().expect("plant_state");
    assert_eq!(states.len(), traj.steps.len());
    for (step, state) in traj.steps.iter().zip(states) {
        assert_eq!(state["t"].as_f64(), Some(step[0].t));
        let robots = state["robots"].as_array().expect("robots");
        assert_eq!(robots.len(), step.len());
        for (row, robot) in step.iter().zip(robots) {
            assert_eq!(u(&robot["robot"]), row.robot as u64);
            assert_eq!(robot["x"].as_f64(), Some(row.q[0]), "t = {}", row.t);
            assert_eq!(robot["y"].as_f64(), Some(row.q[1]), "t = {}", row.t);
            assert_eq!(robot["vx"].as_f64(), Some(row.v[0]), "t = {}", row.t);
            assert_eq!(robot["vy"].as_f64(), Some(row.v[1]), "t = {}", row.t);
            // (status and u in plant/state belong to the tick that ended there, trajectory.csv's
            // to the tick that starts: docs/wire-types.md.)
        }
    }

    // The Foxglove scene shows each robot where the plant has it, in metres.
    let scenes = r["scene"].as_array().expect("scene");
    assert_eq!(scenes.len(), traj.steps.len());
    for (step, scene) in traj.steps.iter().zip(scenes) {
        let entities = scene["message"]["entities"].as_array().expect("entities");
        assert_eq!(entities.len(), step.len() + 1, "robots and the ring");
        for (row, e) in step.iter().zip(entities) {
            let p = &e["spheres"][0]["pose"]["position"];
            let x = p["x"].as_f64().expect("x");
            let y = p["y"].as_f64().expect("y");
            assert!((x - row.q[0] / 100.0).abs() < 1e-12 && (y - row.q[1] / 100.0).abs() < 1e-12);
        }
    }

    // The fault, at its simulated time.
    let faults = r["events"]["/faults"].as_array().expect("faults");
    assert_eq!(faults[0]["log_time"], 1_000_000_000u64);
    assert_eq!(faults[0]["message"]["target"], "follower-3");
    assert_eq!(faults[0]["message"]["action"], "kill");
    let summary_msg = &r["events"]["/summary"][0]["message"];
    assert_eq!(summary_msg["recording"]["messages"], total);
    let attachments: Vec<&str> = r["attachments"]
        .as_array()
        .expect("attachments")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    assert_eq!(attachments, ["summary.json", "scenario.resolved.toml"]);
    assert_eq!(r["metadata"]["ringleader"]["scenario"], "paper-simulation");

    // Recording changes nothing the fleet does, and without --record there is no file.
    let plain = dir.run_dir("plain");
    run_scenario(&sc, &plain, &[]).expect_success();
    assert_clean(&plain);
    assert!(!plain.join("recording.mcap").exists());
    assert!(summary(&plain).get("recording").is_none());
    assert!(
        std::fs::read(plain.join("trajectory.csv")).expect("plain")
            == std::fs::read(run.join("trajectory.csv")).expect("recorded"),
        "the recorded run's trajectory differs from the plain run's"
    );
}

/// `[record] mcap = true` in the scenario does what `--record` does; realtime runs record too.
#[test]
fn scenario_key_records_a_realtime_run() {
    let dir = TestDir::new("recording-realtime");
    let t = preset("paper-experiment.toml");
    let t = set(&t, "", "duration", "2.0");
    let t = set(&t, "summary", "settle_after", "1.0");
    let t = set(&t, "clock", "mode", "\"realtime\"");
    let t = set(&t, "clock", "speed", "2.0");
    let t = set(&t, "record", "mcap", "true");
    let sc = dir.file("rt.toml", &t);
    let run = dir.run_dir("run");
    run_scenario(&sc, &run, &[]).expect_success();
    assert_clean(&run);
    let s = scenario_of_run(&run);
    let sum = summary(&run);
    let r = read_recording(&run.join("recording.mcap"), 1_000_000_000);
    let states = u(&r["topics"]["/plant/state"]["messages"]);
    let dropped = u(&sum["recording"]["dropped"]["plant_state"]);
    // Nothing waits for the recorder in realtime: what it missed, it counts.
    assert_eq!(
        states + dropped,
        s.total_ticks() + 1,
        "{}",
        sum["recording"]
    );
    assert!(u(&r["topics"]["/robot/1/pose"]["messages"]) > 0);
    assert_eq!(u(&r["topics"]["/summary"]["messages"]), 1);
}

/// `ringleader replay` republishes a recording's plant/state on iceoryx2, in a domain of its own;
/// a subscriber here gets every state, equal to the run's.
#[test]
fn replay_republishes_the_recorded_states() {
    use common::ipc;
    let dir = TestDir::new("replay");
    let t = preset("paper-simulation.toml");
    let t = set(&t, "", "duration", "1.0");
    let t = set(&t, "summary", "settle_after", "0.5");
    let sc = dir.file("short.toml", &t);
    let run = dir.run_dir("run");
    run_scenario(&sc, &run, &["--record"]).expect_success();
    let s = scenario_of_run(&run);
    let traj = trajectory(&run);

    let replay_dir = dir.run_dir("replay");
    let mut child = ringleader()
        .arg("replay")
        .arg(run.join("recording.mcap"))
        .arg("--run")
        .arg(&replay_dir)
        .arg("--speed")
        .arg("0.5")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start ringleader replay");
    let config_file = replay_dir.join("config/iceoryx2.toml");
    let waited = std::time::Instant::now();
    while !config_file.exists() {
        assert!(
            waited.elapsed().as_secs() < 30 && child.try_wait().expect("poll").is_none(),
            "replay wrote no config/iceoryx2.toml"
        );
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // The file may be half written the instant it appears.
    std::thread::sleep(std::time::Duration::from_millis(100));
    let config = ipc::load_config(&replay_dir).expect("replay's iceoryx2 config");
    let lim = ipc::Limits::new(s.robot_count());
    let mut states: Vec<(PlantStateHeaderView, Vec<[f64; 4]>)> = vec![];
    {
        let node = ipc::create_node(&config, "replay-test").expect("node");
        let listener = ipc::listener(&node, &lim, ipc::names::PLANT_STATE, lim.event_one_to_one())
            .expect("listener");
        let service = ipc::open_plant_state(&node, &lim).expect("plant/state");
        // The replay starts once this subscriber exists.
        let subscriber = service.subscriber_builder().create().expect("subscriber");
        let started = std::time::Instant::now();
        'receive: loop {
            let _ = listener.timed_wait(|_| {}, std::time::Duration::from_millis(200));
            while let Some(sample) = subscriber.receive().expect("receive") {
                let h = *sample.user_header();
                let robots = sample
                    .payload()
                    .iter()
                    .map(|r| [r.q[0], r.q[1], r.v[0], r.v[1]])
                    .collect();
                states.push((
                    PlantStateHeaderView {
                        tick: h.tick,
                        t: h.t,
                        finished: h.finished != 0,
                    },
                    robots,
                ));
                if h.finished != 0 {
                    break 'receive;
                }
            }
            assert!(
                started.elapsed().as_secs() < 60,
                "no finished state within 60 s; got {} states",
                states.len()
            );
        }
    }
    let out = child.wait_with_output().expect("replay ends");
    assert!(
        out.status.success(),
        "replay failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_clean(&replay_dir);

    assert_eq!(
        states.len() as u64,
        s.total_ticks() + 1,
        "every state, once"
    );
    for (k, (h, _)) in states.iter().enumerate() {
        assert_eq!(h.tick, k as u64, "in order");
    }
    assert!(states.last().is_some_and(|(h, _)| h.finished));
    let every = s.ticks(s.trajectory_interval) as usize;
    for (k, step) in traj.steps.iter().enumerate() {
        let (h, robots) = &states[k * every];
        assert_eq!(h.t, step[0].t);
        for (row, r) in step.iter().zip(robots) {
            assert_eq!(*r, [row.q[0], row.q[1], row.v[0], row.v[1]], "t = {}", h.t);
        }
    }
}

struct PlantStateHeaderView {
    tick: u64,
    t: f64,
    finished: bool,
}
