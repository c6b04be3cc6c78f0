//! `ringleader plot`: the paper's figures of a finished run, drawn again.

use figures::FigureError;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct PlotArgs {
    /// A run folder, as `ringleader run` leaves it.
    run_dir: PathBuf,
}

pub fn exec(a: PlotArgs) -> Result<(), FigureError> {
    let files = figures::draw_all(&a.run_dir)?;
    println!(
        "drew {} files in {}",
        files.len(),
        a.run_dir.join(figures::FIGURES_DIR).display()
    );
    Ok(())
}
