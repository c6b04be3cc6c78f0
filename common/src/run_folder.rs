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

/// Where the station keeps host `name`'s key for origin tags (docs/hosts.md): readable by its
/// owner alone.
pub fn host_key_file(run_dir: &Path, name: &str) -> PathBuf {
    run_dir
        .join("config")
        .join("keys")
        .join(format!("{name}.key"))
}

/// Writes every host's key of `names`, mode 0600, as 64 hex digits: `key_of(name)` gives it
/// (random on emulated hosts, derived from the fleet key for remote ones).
pub fn write_host_keys<'a>(
    run_dir: &Path,
    names: impl IntoIterator<Item = &'a str>,
    mut key_of: impl FnMut(&str) -> [u8; 32],
) -> Result<(), RunError> {
    for name in names {
        write_key_file(&host_key_file(run_dir, name), &key_of(name))?;
    }
    Ok(())
}

/// Writes a new key file (never over an existing one), readable by its owner alone.
pub fn write_key_file(path: &Path, key: &[u8; 32]) -> Result<(), RunError> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)
            .map_err(RunError::io(format!("creating {}", dir.display())))?;
    }
    let hex: String = key.iter().map(|b| format!("{b:02x}")).collect();
    std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o600)
        .open(path)
        .and_then(|mut f| f.write_all(hex.as_bytes()))
        .map_err(RunError::io(format!("writing {}", path.display())))
}

/// Reads host `name`'s key, naming the file when it is missing or not 64 hex digits.
pub fn read_host_key(run_dir: &Path, name: &str) -> Result<[u8; 32], RunError> {
    read_key_file(&host_key_file(run_dir, name), "a host key")
}

/// Reads a key file of 64 hex digits; `what` names it in the error.
pub fn read_key_file(path: &Path, what: &str) -> Result<[u8; 32], RunError> {
    let text = std::fs::read_to_string(path)
        .map_err(RunError::io(format!("reading {} ({what})", path.display())))?;
    let text = text.trim();
    let bad = || RunError::Usage(format!("{} is not {what} (64 hex digits)", path.display()));
    if text.len() != 64 || !text.is_ascii() {
        return Err(bad());
    }
    let mut key = [0u8; 32];
    for (i, b) in key.iter_mut().enumerate() {
        *b = u8::from_str_radix(&text[2 * i..2 * i + 2], 16).map_err(|_| bad())?;
    }
    Ok(key)
}
