//! One run's iceoryx2 domain: its prefix and root, what it leaves in `/dev/shm` and under the
//! root, and how it is removed. The station, the replay and the benchmark all create domains.

use crate::ipc::{self, Svc};
use crate::process::RunError;
use iceoryx2::prelude::*;
use std::path::{Path, PathBuf};

/// Identity of one run's iceoryx2 domain.
#[derive(Debug, Clone)]
pub struct Domain {
    pub prefix: String,
    pub root: PathBuf,
}

impl Domain {
    /// A fresh domain for the run folder `dir`: its iceoryx2 config written to
    /// `dir/config/iceoryx2.toml` (where every process of the run reads it) and read back.
    pub fn install(dir: &Path) -> Result<(Domain, iceoryx2::config::Config), RunError> {
        let domain = Domain::fresh();
        ipc::write_config_file(dir, &domain.prefix, &domain.root)
            .map_err(RunError::io("writing config/iceoryx2.toml"))?;
        let config = ipc::load_config(dir)?;
        Ok((domain, config))
    }

    /// The domain of host `index` of `[[hosts]]`: the run's own for the first host, one of its
    /// own (prefix and root) for each other, so that processes of different hosts share no
    /// shared memory.
    pub fn of_host(&self, index: usize) -> Domain {
        if index == 0 {
            return self.clone();
        }
        let id = self.id();
        Domain {
            prefix: format!("{}h{index}_", self.prefix.trim_end_matches('_')),
            root: self
                .root
                .parent()
                .map_or_else(|| self.root.clone(), |p| p.join(format!("{id}h{index}/"))),
        }
    }

    /// Writes the config of each host after the first (`ipc::host_config_file`) and returns
    /// every host's domain and config, the first host's (`install`'s) first.
    pub fn install_hosts<C>(
        &self,
        dir: &Path,
        s: &crate::scenario::Scenario<C>,
    ) -> Result<Vec<(Domain, iceoryx2::config::Config)>, RunError> {
        s.hosts
            .iter()
            .enumerate()
            .map(|(i, h)| {
                let d = self.of_host(i);
                let path = ipc::host_config_file(dir, i, &h.name);
                if i > 0 {
                    ipc::write_config_at(&path, &d.prefix, &d.root)
                        .map_err(RunError::io(format!("writing {}", path.display())))?;
                }
                let config = ipc::load_config_at(&path)?;
                Ok((d, config))
            })
            .collect()
    }

    /// As `remove_all`, and warns when something of the domain (`what`: "the run", …) is left.
    pub fn remove_checked(&self, config: &iceoryx2::config::Config, what: &str) -> CleanupReport {
        let cleanup = self.remove_all(config);
        if cleanup.shm_files_left > 0 || cleanup.root_left {
            tracing::warn!(?cleanup, "iceoryx2 files of {what} are left");
        }
        cleanup
    }

    /// A fresh prefix and root, unique per run, short enough for unix socket paths.
    pub fn fresh() -> Self {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        let mix = (nanos as u64) ^ ((std::process::id() as u64) << 32) ^ (nanos >> 64) as u64;
        let id = format!(
            "{:08x}",
            (mix ^ (mix >> 29)).wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 32
        );
        Domain {
            prefix: format!("rl{id}_"),
            root: PathBuf::from(format!("/tmp/ringleader/{id}/")),
        }
    }

    /// The run's id: the last component of its root.
    pub fn id(&self) -> String {
        self.root
            .file_name()
            .map_or_else(|| self.prefix.clone(), |n| n.to_string_lossy().to_string())
    }

    /// Reads the domain back from a run folder's iceoryx2 config.
    pub fn of_run(run_dir: &Path) -> Result<Self, RunError> {
        Ok(Self::of_config(&ipc::load_config(run_dir)?))
    }

    /// The domain an iceoryx2 config describes.
    pub fn of_config(c: &iceoryx2::config::Config) -> Self {
        Domain {
            prefix: c.global.prefix.to_string(),
            root: PathBuf::from(c.global.root_path().to_string()),
        }
    }

    /// Files of this domain left in /dev/shm.
    pub fn shm_files(&self) -> Vec<PathBuf> {
        let mut out = vec![];
        if let Ok(rd) = std::fs::read_dir("/dev/shm") {
            for e in rd.flatten() {
                if e.file_name().to_string_lossy().starts_with(&self.prefix) {
                    out.push(e.path());
                }
            }
        }
        out.sort();
        out
    }

    /// Files (not directories) left under the root.
    pub fn root_files(&self) -> Vec<PathBuf> {
        fn walk(p: &Path, out: &mut Vec<PathBuf>) {
            if let Ok(rd) = std::fs::read_dir(p) {
                for e in rd.flatten() {
                    let path = e.path();
                    if path.is_dir() {
                        walk(&path, out);
                    } else {
                        out.push(path);
                    }
                }
            }
        }
        let mut out = vec![];
        walk(&self.root, &mut out);
        out
    }

    /// Removes what dead nodes left, then every file of the domain. Only call once no process
    /// of the run is alive: deleting shared memory under a live process corrupts it.
    pub fn remove_all(&self, config: &iceoryx2::config::Config) -> CleanupReport {
        let (dead, alive) = cleanup_dead_nodes(config);
        let mut report = CleanupReport {
            dead_nodes_cleaned: dead,
            alive_nodes_seen: alive,
            ..Default::default()
        };
        for f in self.shm_files() {
            if std::fs::remove_file(&f).is_ok() {
                report.shm_files_removed += 1;
            }
        }
        report.root_files_removed = self.root_files().len();
        let _ = std::fs::remove_dir_all(&self.root);
        // The folder above the root (/tmp/ringleader) stays, even empty: removed, it was gone
        // for a run that was creating its root in it at that moment, and that run's first node
        // failed (found in CI, two tests in parallel).
        report.shm_files_left = self.shm_files().len();
        report.root_left = self.root.exists();
        report
    }
}

/// Removes what dead nodes of the run left (their ports, connections and shared memory), so
/// that a restarted process never trips over stale state. Returns (dead cleaned, alive seen).
pub fn cleanup_dead_nodes(config: &iceoryx2::config::Config) -> (usize, usize) {
    let (mut dead, mut alive) = (0, 0);
    let _ = Node::<Svc>::list(config, |state| {
        match state {
            NodeState::Dead(view) => {
                dead += 1;
                let _ = view.try_remove_stale_resources();
            }
            NodeState::Alive(_) => alive += 1,
            _ => {}
        }
        CallbackProgression::Continue
    });
    (dead, alive)
}

#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize, schemars::JsonSchema)]
pub struct CleanupReport {
    pub dead_nodes_cleaned: usize,
    pub alive_nodes_seen: usize,
    pub shm_files_removed: usize,
    pub root_files_removed: usize,
    pub shm_files_left: usize,
    pub root_left: bool,
}

impl CleanupReport {
    /// Adds what another domain's clean-up found (a fleet over hosts has one per host).
    pub fn add(&mut self, r: &CleanupReport) {
        self.dead_nodes_cleaned += r.dead_nodes_cleaned;
        self.alive_nodes_seen += r.alive_nodes_seen;
        self.shm_files_removed += r.shm_files_removed;
        self.root_files_removed += r.root_files_removed;
        self.shm_files_left += r.shm_files_left;
        self.root_left |= r.root_left;
    }
}
