//! The paper's figures: drawn into RUN_DIR/figures/ at the end of every run, redrawn by
//! `ringleader plot RUN_DIR`, and a clear refusal for a folder that is not a run.

use std::path::Path;
use tests::*;

const FIGURES: [&str; 5] = [
    "leader-trajectory",
    "fleet-snapshots",
    "follower-distance",
    "pairwise-distance",
    "latency",
];

/// Text each SVG must hold: its axis labels (with units) and the paper figure it stands for.
fn expected_text(name: &str) -> &'static [&'static str] {
    match name {
        "leader-trajectory" => &["x [cm]", "y [cm]", "cf. paper Fig. 5 / Fig. 9", "start"],
        "fleet-snapshots" => &[
            "x [cm]",
            "y [cm]",
            "cf. paper Fig. 6 / Fig. 10",
            "t = 0.0 s",
        ],
        "follower-distance" => &["t [s]", "ρ [cm]", "cf. paper Fig. 7 / Fig. 11", "r₁", "r₂"],
        "pairwise-distance" => &["t [s]", "[cm]", "cf. paper Fig. 8 / Fig. 12", "r_d"],
        _ => &[
            "latency [µs]",
            "messages [%]",
            "p50",
            "p99",
            "sensor → actuation",
        ],
    }
}

/// Width and height from a PNG's IHDR chunk, after checking the signature.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert!(
        bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
        "not a PNG: starts with {:?}",
        &bytes[..bytes.len().min(8)]
    );
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |k: usize| u32::from_be_bytes([bytes[k], bytes[k + 1], bytes[k + 2], bytes[k + 3]]);
    (be(16), be(20))
}

/// Every figure is there as PNG and SVG, plausible in size, labelled, with the fault marker on
/// the time axes.
fn check_figures(run: &Path, fault_label: &str) {
    let dir = run.join("figures");
    for name in FIGURES {
        let png = dir.join(format!("{name}.png"));
        let bytes = std::fs::read(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display()));
        let (w, h) = png_size(&bytes);
        assert!(
            (1000..=1600).contains(&w) && (600..=1200).contains(&h),
            "{name}.png is {w}×{h}"
        );
        assert!(bytes.len() > 20_000, "{name}.png is nearly empty");
        let svg_path = dir.join(format!("{name}.svg"));
        let svg = std::fs::read_to_string(&svg_path)
            .unwrap_or_else(|e| panic!("{}: {e}", svg_path.display()));
        assert!(
            svg.trim_start().starts_with("<svg") && svg.trim_end().ends_with("</svg>"),
            "{name}.svg is not a whole SVG document"
        );
        assert!(
            svg.contains(&format!("width=\"{w}\"")),
            "{name}: SVG and PNG differ in size"
        );
        for text in expected_text(name) {
            assert!(svg.contains(text), "{name}.svg lacks {text:?}");
        }
        if name.ends_with("distance") {
            assert!(
                svg.contains(fault_label),
                "{name}.svg lacks the fault marker {fault_label:?}"
            );
        }
    }
}

#[test]
fn figures_are_drawn_after_a_run_and_redrawn_by_plot() {
    let dir = TestDir::new("figures");
    let text = preset("paper-experiment.toml");
    let text = set(&text, "", "duration", "8.0");
    let text = set(&text, "summary", "settle_after", "4.0");
    let text = text + "\n[[faults]]\nat = 3.0\ntarget = \"follower-2\"\naction = \"kill\"\n";
    let sc = dir.file("short.toml", &text);
    let run = dir.run_dir("run");
    let ran = run_scenario(&sc, &run, &[]).expect_success();
    let named = ran
        .stdout()
        .lines()
        .any(|l| l.starts_with("figures ") && l.ends_with("/figures"));
    assert!(
        named,
        "the outcome names the figures folder\n{}",
        ran.describe()
    );
    check_figures(&run, "follower-2 kill");

    // Drawn again from the folder alone.
    std::fs::remove_dir_all(run.join("figures")).expect("remove figures");
    let mut c = ringleader();
    c.arg("plot").arg(&run);
    let ran = run_cmd(c, Some(&run)).expect_success();
    assert!(ran.stdout().contains("drew 10 files"), "{}", ran.describe());
    check_figures(&run, "follower-2 kill");

    // A run whose station died before its summary: the markers come from the scenario's
    // schedule and the latency figure says it has nothing to show, rather than failing.
    std::fs::remove_file(run.join("summary.json")).expect("remove summary");
    std::fs::remove_dir_all(run.join("latency")).expect("remove latency");
    std::fs::remove_dir_all(run.join("figures")).expect("remove figures");
    let mut c = ringleader();
    c.arg("plot").arg(&run);
    run_cmd(c, Some(&run)).expect_success();
    let distance = std::fs::read_to_string(run.join("figures/follower-distance.svg"))
        .expect("follower-distance.svg");
    assert!(distance.contains("follower-2 kill"));
    let latency = std::fs::read_to_string(run.join("figures/latency.svg")).expect("latency.svg");
    assert!(latency.contains("no messages recorded"));
    assert_clean(&run);
}

fn plot_refused(run: &Path, expect: &[&str]) {
    let mut c = ringleader();
    c.arg("plot").arg(run);
    let ran = run_cmd(c, None);
    assert_eq!(ran.code(), Some(2), "{}", ran.describe());
    for e in expect {
        assert!(
            ran.stderr().contains(e),
            "error should mention {e:?}\n{}",
            ran.describe()
        );
    }
    assert!(!ran.stderr().contains("panicked"), "{}", ran.describe());
    assert!(!run.join("figures").exists(), "nothing is drawn");
}

#[test]
fn plot_refuses_a_folder_that_is_not_a_run() {
    let dir = TestDir::new("plot-refused");
    let empty = dir.run_dir("empty");
    std::fs::create_dir_all(&empty).expect("mkdir");
    plot_refused(
        &empty,
        &[
            "trajectory.csv not found",
            "is this a ringleader run folder?",
        ],
    );
    plot_refused(&dir.run_dir("absent"), &["trajectory.csv not found"]);

    // A trajectory without its scenario, then a broken trajectory: each named.
    let broken = dir.run_dir("broken");
    std::fs::create_dir_all(&broken).expect("mkdir");
    std::fs::write(
        broken.join("trajectory.csv"),
        "t,robot,x,y,vx,vy,ux,uy,status\n0,0,1,2\n",
    )
    .expect("write");
    plot_refused(&broken, &["scenario.resolved.toml not found"]);
    std::fs::write(
        broken.join("scenario.resolved.toml"),
        preset("paper-experiment.toml"),
    )
    .expect("write");
    plot_refused(&broken, &["trajectory.csv", "line 2"]);
}
