//! The paper's figures, drawn from a finished run folder alone, as PNG and SVG into
//! `RUN_DIR/figures/`: at the end of `ringleader run`, and again by `ringleader plot RUN_DIR`.
//!
//! | file | shows | paper |
//! |---|---|---|
//! | `leader-trajectory` | the leader's path against the curve | Figs. 5, 9 |
//! | `fleet-snapshots` | the fleet and the ring r₂ ≤ ρ ≤ r₁ around the leader at six times | Figs. 6, 10 |
//! | `follower-distance` | ρ_i(t) = ‖q_i − q_ℓ‖ with r₁ and r₂ | Figs. 7, 11 |
//! | `pairwise-distance` | ‖q_i − q_j‖ for every follower pair with r_d | Figs. 8, 12 |
//! | `latency` | per-hop latency histograms | (ringleader's own) |
//!
//! Text is drawn with DejaVu Sans embedded at compile time (the `dejavu` crate), so drawing needs
//! no system font.

pub mod data;
mod draw;
pub mod sweep;

use common::process::{exit_code, files};
use common::report::Summary;
use common::scenario::{Overrides, Scenario};
use common::trajectory::Trajectory;
use hdrhistogram::Histogram;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The folder of a run that holds the figures.
pub const FIGURES_DIR: &str = "figures";

/// The figures, by file stem, in the order they are drawn.
pub const FIGURES: [&str; 5] = [
    "leader-trajectory",
    "fleet-snapshots",
    "follower-distance",
    "pairwise-distance",
    "latency",
];

#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    #[error("{path} not found: is this a ringleader run folder?")]
    Missing { path: String },
    #[error("cannot read {path}")]
    Read {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Bad { path: String, message: String },
    /// `summary.json` there, but not a run's summary.
    #[error("{path} is not a ringleader run's summary")]
    Summary {
        path: String,
        #[source]
        source: serde_json::Error,
    },
    #[error(transparent)]
    Trajectory(#[from] common::trajectory::TrajectoryError),
    #[error("{path} has no logged step to draw")]
    Empty { path: String },
    #[error("cannot create {path}")]
    Create {
        path: String,
        #[source]
        source: std::io::Error,
    },
    #[error("drawing {figure}: {message}")]
    Draw { figure: String, message: String },
}

impl common::process::Failure for FigureError {
    /// A folder that is not a run folder is a wrong argument (exit code 2, as for the scenario);
    /// anything else is a plain failure.
    fn exit_code(&self) -> i32 {
        match self {
            FigureError::Missing { .. }
            | FigureError::Empty { .. }
            | FigureError::Bad { .. }
            | FigureError::Summary { .. }
            | FigureError::Trajectory(_) => exit_code::CONFIG_INVALID,
            _ => exit_code::FAILURE,
        }
    }
}

/// Everything the figures read from a run folder.
pub struct RunData {
    pub scenario: Scenario,
    pub trajectory: Trajectory,
    /// Fault markers for the time axes, from `summary.json` (or the scenario's schedule when the
    /// run has no summary, e.g. its station was killed).
    pub faults: Vec<data::FaultEvent>,
    /// Per hop, every process's histogram merged (values in ns).
    pub latency: BTreeMap<String, Histogram<u64>>,
}

fn required(run_dir: &Path, name: &str) -> Result<PathBuf, FigureError> {
    let p = run_dir.join(name);
    if p.is_file() {
        Ok(p)
    } else {
        Err(FigureError::Missing {
            path: p.display().to_string(),
        })
    }
}

impl RunData {
    pub fn load(run_dir: &Path) -> Result<Self, FigureError> {
        let traj_path = required(run_dir, files::TRAJECTORY)?;
        let sc_path = required(run_dir, files::RESOLVED_SCENARIO)?;
        let scenario =
            Scenario::load(&sc_path, &Overrides::default()).map_err(|e| FigureError::Bad {
                path: sc_path.display().to_string(),
                message: e.to_string(),
            })?;
        let trajectory = Trajectory::load(&traj_path)?;
        if trajectory.steps.is_empty() {
            return Err(FigureError::Empty {
                path: traj_path.display().to_string(),
            });
        }
        let faults = faults(run_dir, &scenario)?;
        Ok(RunData {
            latency: common::latency::merged_histograms(run_dir),
            scenario,
            trajectory,
            faults,
        })
    }
}

/// The faults of `summary.json`; without one (the run's station was killed before it wrote it)
/// those of the scenario's schedule, at their scheduled times.
fn faults(run_dir: &Path, scenario: &Scenario) -> Result<Vec<data::FaultEvent>, FigureError> {
    let path = run_dir.join(files::SUMMARY);
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            tracing::warn!(
                "{} not found: fault markers at the scenario's scheduled times",
                path.display()
            );
            return Ok(data::faults_of_schedule(scenario));
        }
        Err(source) => {
            return Err(FigureError::Read {
                path: path.display().to_string(),
                source,
            })
        }
    };
    let summary: Summary = serde_json::from_str(&text).map_err(|source| FigureError::Summary {
        path: path.display().to_string(),
        source,
    })?;
    Ok(data::faults_of_summary(&summary))
}

/// Registers the embedded font once per process; plotters' ab_glyph text looks fonts up by name.
pub fn register_fonts() -> Result<(), FigureError> {
    static DONE: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        use plotters::style::FontStyle;
        let regular = dejavu::sans::regular();
        let bold = dejavu::sans::bold();
        ["sans-serif", "serif", "monospace"].iter().all(|name| {
            plotters::style::register_font(name, FontStyle::Normal, regular).is_ok()
                && plotters::style::register_font(name, FontStyle::Bold, bold).is_ok()
        })
    });
    if ok {
        Ok(())
    } else {
        Err(FigureError::Draw {
            figure: "fonts".into(),
            message: "the embedded DejaVu Sans font could not be loaded".into(),
        })
    }
}

/// Draws every figure of `run_dir` into `run_dir/figures/`, PNG and SVG, and returns the files.
pub fn draw_all(run_dir: &Path) -> Result<Vec<PathBuf>, FigureError> {
    let data = RunData::load(run_dir)?;
    register_fonts()?;
    let out = run_dir.join(FIGURES_DIR);
    std::fs::create_dir_all(&out).map_err(|source| FigureError::Create {
        path: out.display().to_string(),
        source,
    })?;
    let mut written = vec![];
    for name in FIGURES {
        written.extend(draw::render(&data, name, &out)?);
    }
    Ok(written)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario() -> Scenario {
        Scenario::parse(
            "duration = 20.0\n[[faults]]\nat = 3.0\ntarget = \"follower-2\"\naction = \"kill\"\n",
            Path::new("t.toml"),
            &Overrides::default(),
        )
        .expect("scenario")
    }

    #[test]
    fn the_faults_come_from_the_summary_or_else_the_schedule() {
        let dir = std::env::temp_dir().join(format!("rl-figures-faults-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("mkdir");
        let path = dir.join(files::SUMMARY);
        let _ = std::fs::remove_file(&path);

        // No summary (the station was killed): the schedule's faults.
        let f = faults(&dir, &scenario()).expect("from the schedule");
        assert_eq!((f.len(), f[0].t), (1, 3.0));

        // The summary's: none here, although the scenario scheduled one.
        let sum = serde_json::to_string(&data::tests::summary(vec![])).expect("json");
        std::fs::write(&path, sum).expect("write");
        assert!(faults(&dir, &scenario()).expect("summary").is_empty());

        // A summary that is not one is named, not passed over.
        std::fs::write(&path, r#"{"faults": []}"#).expect("write");
        let e = faults(&dir, &scenario()).expect_err("not a summary");
        assert!(matches!(e, FigureError::Summary { .. }), "{e:?}");
        assert!(e.to_string().contains("summary.json"), "{e}");
        std::fs::remove_dir_all(&dir).expect("clean up");
    }
}
