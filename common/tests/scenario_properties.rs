//! Property test of the scenario parser, fed as a new user would: arbitrary text, and scenario
//! files with arbitrary numbers (NaN, ±inf, huge, tiny, negative, subnormal) in every field.
//!
//! Contract: `Scenario::parse` never panics; it refuses with a message that names a field or the
//! file, or it accepts a scenario that can run. "Can run" is concrete (see `cannot_run`): every
//! tick count fits (≥ 1 tick of run, ≤ 2^53 ticks anywhere), the first camera frame reaches the
//! robots before the end, every wall-clock span fits `Duration` and `Instant`, the numbers the
//! laws divide by are positive, and the files the station writes read back as the same scenario
//! (the fleet's without the curve).

use common::scenario::{FleetScenario, Overrides, Scenario, ScenarioError, MAX_TICKS};
use proptest::prelude::*;
use std::path::Path;
use std::time::{Duration, Instant};

/// Numbers a user could type: mostly plausible, often absurd.
fn number() -> impl Strategy<Value = f64> {
    prop_oneof![
        // Round numbers, as scenario files hold them, so that many files pass validation.
        6 => prop_oneof![(1u32..400).prop_map(f64::from), (0u32..400).prop_map(|n| f64::from(n) / 10.0)],
        1 => 0.0..400.0f64,
        1 => prop_oneof![
            Just(0.0), Just(-0.0), Just(1.0), Just(-1.0), Just(1e300), Just(-1e300),
            Just(1e-300), Just(5e-324), Just(1e9), Just(1e16), Just(9007199254740993.0),
            Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY), Just(f64::MAX),
            Just(f64::MIN_POSITIVE), Just(0.001), Just(0.0155), Just(1.0 / 3.0),
        ],
        1 => any::<f64>(),
    ]
}

fn toml_number(x: f64) -> String {
    if x.is_nan() {
        "nan".into()
    } else if x.is_infinite() {
        if x > 0.0 {
            "inf".into()
        } else {
            "-inf".into()
        }
    } else {
        format!("{x:?}")
    }
}

/// A field: absent (the default applies) or a value.
fn maybe(key: &'static str, value: BoxedStrategy<String>) -> BoxedStrategy<String> {
    prop_oneof![
        8 => Just(String::new()),
        1 => value.prop_map(move |v| format!("{key} = {v}\n")),
    ]
    .boxed()
}

fn num() -> BoxedStrategy<String> {
    number().prop_map(toml_number).boxed()
}

fn pair() -> BoxedStrategy<String> {
    (number(), number())
        .prop_map(|(a, b)| format!("[{}, {}]", toml_number(a), toml_number(b)))
        .boxed()
}

/// The ends of the number line, where widths and sums overflow.
fn extreme_pair() -> BoxedStrategy<String> {
    let end = || prop::sample::select(&[f64::MIN, -1e300, 0.0, 1e300, f64::MAX][..]);
    (end(), end())
        .prop_map(|(a, b)| format!("[{}, {}]", toml_number(a), toml_number(b)))
        .boxed()
}

fn list(n: std::ops::Range<usize>) -> BoxedStrategy<String> {
    prop::collection::vec(number(), n)
        .prop_map(|v| {
            let items: Vec<String> = v.into_iter().map(toml_number).collect();
            format!("[{}]", items.join(", "))
        })
        .boxed()
}

fn word(options: &'static [&'static str]) -> BoxedStrategy<String> {
    prop::sample::select(options)
        .prop_map(|w| format!("\"{w}\""))
        .boxed()
}

fn section(name: &'static str, fields: Vec<BoxedStrategy<String>>) -> BoxedStrategy<String> {
    fields
        .prop_map(move |f| {
            let body: String = f.concat();
            if body.is_empty() {
                String::new()
            } else {
                format!("[{name}]\n{body}")
            }
        })
        .boxed()
}

/// A whole scenario file, every section and field optional.
fn scenario_text() -> impl Strategy<Value = String> {
    let top = vec![
        maybe("name", word(&["run", "paper-simulation", "bad name", ""])),
        maybe("duration", num()),
        maybe("seed", (0i64..1000).prop_map(|s| s.to_string()).boxed()),
    ]
    .prop_map(|f| f.concat());
    let clock = section(
        "clock",
        vec![
            maybe("mode", word(&["lockstep", "realtime", "fast"])),
            maybe("speed", num()),
            maybe("lockstep_timeout", num()),
        ],
    );
    let plant = section(
        "plant",
        vec![
            maybe("rate_hz", num()),
            maybe("u_max", num()),
            maybe("v_max", num()),
            maybe("command_timeout", num()),
            maybe("brake", num()),
        ],
    );
    let tracker = section(
        "tracker",
        vec![
            maybe("rate_hz", num()),
            maybe("latency", num()),
            maybe("noise_std", num()),
            maybe("dropout", num()),
            maybe("velocity", word(&["ideal", "difference", "kalman"])),
        ],
    );
    let curve = section(
        "curve",
        vec![
            maybe("kind", word(&["circle", "ellipse", "square"])),
            maybe("center", pair()),
            maybe("radius", num()),
            maybe("semi_axes", pair()),
        ],
    );
    let leader = section(
        "leader",
        vec![
            maybe("k", num()),
            maybe("b", num()),
            maybe("omega", num()),
            maybe("start", pair()),
        ],
    );
    let per_follower = || prop_oneof![num(), list(0..5)].boxed();
    let followers = section(
        "followers",
        vec![
            maybe(
                "count",
                prop_oneof![-2i64..6, Just(5000i64), Just(i64::MAX)]
                    .prop_map(|c| c.to_string())
                    .boxed(),
            ),
            maybe("k1", num()),
            maybe("k2", num()),
            maybe("b", per_follower()),
            maybe("omega", per_follower()),
            maybe("centripetal", per_follower()),
            maybe(
                "start_box",
                (
                    prop_oneof![pair(), extreme_pair()],
                    prop_oneof![pair(), extreme_pair()],
                )
                    .prop_map(|(a, b)| format!("{{ min = {a}, max = {b} }}"))
                    .boxed(),
            ),
            maybe(
                "start",
                prop::collection::vec(pair(), 0..5)
                    .prop_map(|v| format!("[{}]", v.join(", ")))
                    .boxed(),
            ),
            maybe("leader_timeout", num()),
        ],
    );
    let region = section(
        "region",
        vec![maybe("r_outer", num()), maybe("r_inner", num())],
    );
    let avoidance = section(
        "avoidance",
        vec![
            maybe("k", num()),
            maybe("sensing_range", num()),
            maybe("safe_distance", num()),
        ],
    );
    let record = section(
        "record",
        vec![
            maybe("trajectory_interval", num()),
            maybe("mcap", word(&["yes"]).prop_map(|_| "false".into()).boxed()),
        ],
    );
    let summary = section("summary", vec![maybe("settle_after", num())]);
    let ipc = section(
        "ipc",
        vec![
            maybe("wait", word(&["event", "hybrid", "poll", "spin"])),
            maybe("spin_us", num()),
        ],
    );
    let faults = prop::collection::vec(
        (
            number(),
            prop::sample::select(&["leader", "follower-1", "follower-3", "tracker", "plant"][..]),
            prop::sample::select(&["kill", "stop", "continue", "restart", "smash"][..]),
        ),
        0..3,
    )
    .prop_map(|fs| {
        fs.into_iter()
            .map(|(at, target, action)| {
                format!(
                    "[[faults]]\nat = {}\ntarget = \"{target}\"\naction = \"{action}\"\n",
                    toml_number(at)
                )
            })
            .collect::<String>()
    });
    (
        top,
        (clock, plant, tracker, curve, leader, followers),
        (region, avoidance, record, summary, ipc, faults),
    )
        .prop_map(|(t, (a, b, c, d, e, f), (g, h, i, j, k, l))| {
            [t, a, b, c, d, e, f, g, h, i, j, k, l].concat()
        })
}

/// Why an accepted scenario could not run, if it could not.
fn cannot_run(s: &Scenario) -> Option<String> {
    let rate = s.plant.rate_hz as f64;
    let total = s.total_ticks();
    if s.plant.rate_hz == 0 || s.tracker.rate_hz == 0 || s.plant.rate_hz % s.tracker.rate_hz != 0 {
        return Some(format!("rates {} / {}", s.plant.rate_hz, s.tracker.rate_hz));
    }
    if !(s.duration.is_finite() && (1..=MAX_TICKS).contains(&total)) {
        return Some(format!("duration {} s = {total} ticks", s.duration));
    }
    if (s.duration * rate - total as f64).abs() > 1e-6 * total as f64 {
        return Some(format!(
            "duration {} s is not {total} whole ticks",
            s.duration
        ));
    }
    let camera = s.camera();
    if camera.decimation < 1 || camera.latency_ticks >= total {
        return Some(format!(
            "no frame reaches a robot: {camera:?}, {total} ticks"
        ));
    }
    let every = s.ticks(s.trajectory_interval);
    if !(1..=MAX_TICKS).contains(&every) {
        return Some(format!("trajectory every {every} ticks"));
    }
    if s.ticks(s.plant.command_timeout) > MAX_TICKS || s.plant.command_timeout.is_nan() {
        return Some(format!("command_timeout {}", s.plant.command_timeout));
    }
    // The waits the processes compute from the scenario: the lockstep timeout, the realtime
    // tick period, and in realtime the whole run on the monotonic clock.
    let now = Instant::now();
    let mut walls = vec![
        ("clock.lockstep_timeout", s.lockstep_timeout),
        ("tick period", s.dt() / s.speed),
    ];
    if s.clock == common::scenario::ClockMode::Realtime {
        walls.push(("realtime run", s.duration / s.speed));
    }
    for (what, secs) in walls {
        match Duration::try_from_secs_f64(secs) {
            Ok(d) if now.checked_add(d).is_some() => {}
            _ => return Some(format!("{what} of {secs} s does not fit the clock")),
        }
    }
    if Duration::from_secs_f64(s.dt() / s.speed).as_nanos() == 0 {
        return Some("a realtime tick of 0 ns".into());
    }
    if !(s.settle_after >= 0.0 && s.settle_after < s.duration) {
        return Some(format!("settle_after {}", s.settle_after));
    }
    if s.faults
        .iter()
        .any(|f| !(f.at >= 0.0 && f.at <= s.duration))
    {
        return Some("a fault outside the run".into());
    }
    // The laws divide by b, and the ring and the barrier need their order (eq. 7–10).
    if !(s.leader.b > 0.0 && s.leader.k > 0.0 && s.leader.omega.is_finite()) {
        return Some(format!("leader gains {:?}", s.leader));
    }
    if s.followers.is_empty()
        || s.followers.iter().any(|f| {
            let g = &f.gains;
            !(g.b > 0.0
                && g.k1 > 0.0
                && g.k2 > 0.0
                && g.omega.is_finite()
                && g.centripetal.is_finite()
                && f.start.iter().all(|x| x.is_finite()))
        })
    {
        return Some("follower gains or starts".into());
    }
    if !(s.ring.r_outer > s.ring.r_inner && s.ring.r_inner > 0.0 && s.ring.r_outer.is_finite()) {
        return Some(format!("ring {:?}", s.ring));
    }
    let b = &s.barrier;
    if !(b.sensing_range > b.safe_distance && b.safe_distance > 0.0 && b.k >= 0.0) {
        return Some(format!("barrier {b:?}"));
    }
    let camera_ok = s.tracker.noise_std >= 0.0
        && s.tracker.noise_std.is_finite()
        && (0.0..1.0).contains(&s.tracker.dropout);
    if !camera_ok {
        return Some("camera noise or dropout".into());
    }
    // Every process reads what the station wrote.
    match Scenario::parse(&s.to_resolved_toml(), Path::new("r"), &Overrides::default()) {
        Ok(back) if back == *s => {}
        other => return Some(format!("the resolved file reads back as {other:?}")),
    }
    match FleetScenario::parse_fleet(&s.to_fleet_toml(), Path::new("f")) {
        Ok(back) if back == s.clone().without_curve() => {}
        other => return Some(format!("the fleet file reads back as {other:?}")),
    }
    None
}

fn names_what_is_wrong(e: &ScenarioError) -> bool {
    match e {
        ScenarioError::Invalid { field, message } => !field.is_empty() && !message.is_empty(),
        ScenarioError::Parse { message, .. } => !message.is_empty(),
        ScenarioError::Read { .. } => false,
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn every_scenario_file_is_refused_by_name_or_can_run(
        text in scenario_text(),
        duration in prop::option::weighted(0.1, number()),
        speed in prop::option::weighted(0.1, number()),
    ) {
        let ov = Overrides { duration, speed, ..Overrides::default() };
        match Scenario::parse(&text, Path::new("p.toml"), &ov) {
            Ok(s) => {
                let why = cannot_run(&s);
                prop_assert!(why.is_none(), "accepted but cannot run ({}):\n{text}", why.unwrap_or_default());
            }
            Err(e) => prop_assert!(names_what_is_wrong(&e), "{e:?}\n{text}"),
        }
    }

    #[test]
    fn start_boxes_at_the_ends_of_the_number_line_never_panic(
        min in prop_oneof![pair(), extreme_pair()],
        max in prop_oneof![pair(), extreme_pair()],
    ) {
        let text = format!("[followers]\nstart_box = {{ min = {min}, max = {max} }}\n");
        if let Ok(s) = Scenario::parse(&text, Path::new("b.toml"), &Overrides::default()) {
            prop_assert!(cannot_run(&s).is_none(), "{text}");
        }
    }

    #[test]
    fn arbitrary_text_never_panics_the_parser(text in any::<String>()) {
        if let Ok(s) = Scenario::parse(&text, Path::new("t.toml"), &Overrides::default()) {
            prop_assert!(cannot_run(&s).is_none());
        }
    }

    #[test]
    fn arbitrary_text_in_toml_shape_never_panics_the_parser(
        text in "(\\[[a-z_]{1,10}\\]\n)?([a-z_]{1,14} = (-?[0-9.e+]{1,12}|\"[a-z-]{0,8}\"|\\[[0-9., -]{0,12}\\]|nan|inf|true)\n){0,6}"
    ) {
        if let Ok(s) = Scenario::parse(&text, Path::new("t.toml"), &Overrides::default()) {
            prop_assert!(cannot_run(&s).is_none(), "{text}");
        }
    }
}

/// The generator reaches accepted scenarios too, or the property above says nothing about them.
#[test]
fn the_generator_produces_accepted_scenarios_as_well_as_refused_ones() {
    use proptest::strategy::ValueTree;
    use proptest::test_runner::TestRunner;
    let mut runner = TestRunner::deterministic();
    let strategy = scenario_text();
    let (mut ok, mut refused) = (0, 0);
    for _ in 0..2000 {
        let text = strategy
            .new_tree(&mut runner)
            .map(|t| t.current())
            .unwrap_or_default();
        match Scenario::parse(&text, Path::new("g"), &Overrides::default()) {
            Ok(_) => ok += 1,
            Err(_) => refused += 1,
        }
    }
    eprintln!("{ok} accepted, {refused} refused");
    assert!(
        ok >= 20 && refused >= 20,
        "{ok} accepted, {refused} refused"
    );
}
