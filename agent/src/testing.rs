//! What the agent's unit tests share: three hosts, their keys, and a domain of their own.

use crate::links::Hosts;
use bridge::{HostKey, RunKeys};
use common::scenario::{Overrides, Scenario};

const NAMES: [&str; 3] = ["base", "shelf-a", "shelf-b"];

/// The hosts of [`three_hosts`] and its four robots (the leader and three followers), seen from
/// host `here`.
pub fn hosts(here: usize) -> Hosts {
    Hosts {
        names: NAMES.iter().map(|n| n.to_string()).collect(),
        here,
        keys: (1..=3u8).map(|k| HostKey::from_bytes([k; 32])).collect(),
        run: RunKeys::new("0a1b2c3d").expect("run keys"),
        robots: 4,
        clock: Default::default(),
    }
}

/// The plant (with tracker and leader) at `base`, followers 1 and 2 at `shelf-a`, 3 at `shelf-b`.
pub fn three_hosts() -> Scenario {
    let text = "[followers]\ncount = 3\n[[hosts]]\nname = \"base\"\nprocesses = [\"plant\"]\n[[hosts]]\nname = \"shelf-a\"\nprocesses = [\"follower-1\", \"follower-2\"]\n[[hosts]]\nname = \"shelf-b\"\nprocesses = [\"follower-3\"]\n";
    Scenario::parse(text, std::path::Path::new("t.toml"), &Overrides::default()).expect("valid")
}

/// A domain of its own, removed however the test ends.
pub struct Scratch(pub common::domain::Domain, pub iceoryx2::config::Config);

impl Scratch {
    pub fn new() -> Self {
        let domain = common::domain::Domain::fresh();
        let config = common::ipc::run_config(&domain.prefix, &domain.root).expect("config");
        Scratch(domain, config)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        self.0.remove_all(&self.1);
    }
}

/// A run folder of `three_hosts` seen from the first host: the fleet's scenario and the
/// first host's iceoryx2 config in a domain of its own; both removed however the test ends.
pub struct RunFolder {
    pub dir: std::path::PathBuf,
    scratch: Scratch,
}

impl RunFolder {
    pub fn new() -> Self {
        let scratch = Scratch::new();
        let dir = std::env::temp_dir().join(format!("ringleader-unit-{}", scratch.0.prefix));
        common::ipc::write_config_file(&dir, &scratch.0.prefix, &scratch.0.root)
            .expect("config file");
        std::fs::write(
            dir.join(common::process::files::FLEET_SCENARIO),
            three_hosts().to_fleet_toml(),
        )
        .expect("fleet scenario");
        RunFolder { dir, scratch }
    }

    pub fn config(&self) -> &iceoryx2::config::Config {
        &self.scratch.1
    }
}

impl Drop for RunFolder {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
