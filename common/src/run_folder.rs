//! Run folders: where a run, a replay or a benchmark writes its files.

use crate::process::RunError;
use std::path::{Path, PathBuf};

/// `runs/<name>-<UTC time>` from the current time, e.g. `runs/paper-simulation-20261213T051500Z`.
pub fn default_run_dir(name: &str) -> PathBuf {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    PathBuf::from("runs").join(format!(
        "{name}-{y:04}{m:02}{d:02}T{:02}{:02}{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    ))
}

/// Creates the run folder, refusing one that already holds files (nothing is overwritten).
pub fn prepare_run_dir(dir: &Path) -> Result<(), RunError> {
    if dir.exists() {
        let busy = std::fs::read_dir(dir)
            .map_err(RunError::io(format!("reading {}", dir.display())))?
            .next()
            .is_some();
        if busy {
            return Err(RunError::Usage(format!(
                "run folder {} already holds files; choose another --out",
                dir.display()
            )));
        }
    }
    std::fs::create_dir_all(dir).map_err(RunError::io(format!("creating {}", dir.display())))
}
