//! A network namespace per emulated host but the first (docs/hosts.md, "Namespaces"), where the
//! station may make them (root, `ip` from iproute2): each is linked to the station's namespace by
//! one veth pair with addresses of its own, `10.A.B.4k+1` outside and `10.A.B.4k+2` inside
//! (A.B from the run id, k the host's index), so that nothing but the Zenoh link between the
//! agents connects the hosts. The agent enters it, and a mount namespace with a private
//! `/dev/shm` and iceoryx2 root, before it opens anything (`agent --netns`).
//!
//! The names are written to `config/netns` first, so that `ringleader clean` removes them after
//! a station that was killed; the veth pair goes with its namespace.

use std::path::{Path, PathBuf};
use std::process::Command;

/// One host's namespace and its link.
#[derive(Debug, Clone)]
pub struct HostNet {
    pub name: String,
    /// The station's end: the first host's agent listens here for this host.
    pub outside: String,
    pub inside: String,
}

fn list_file(run_dir: &Path) -> PathBuf {
    run_dir.join("config").join("netns")
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip {}: {e}", args.join(" ")))?;
    if out.status.success() {
        return Ok(());
    }
    Err(format!(
        "ip {}: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr).trim()
    ))
}

/// Makes a namespace for each host `1..hosts` of run `run_id` (8 hex digits). None, with a
/// warning naming why, where this machine does not let the station (then the hosts are kept
/// apart by their iceoryx2 domains alone, on loopback); what was made before a failure is
/// removed.
pub fn create(run_dir: &Path, run_id: &str, hosts: usize) -> Option<Vec<HostNet>> {
    if std::env::var_os("RINGLEADER_NO_NETNS").is_some() {
        return None;
    }
    let byte = |i: usize| u8::from_str_radix(run_id.get(i..i + 2)?, 16).ok();
    let (a, b) = (byte(0)?, byte(2)?);
    let nets: Vec<HostNet> = (1..hosts.min(64))
        .map(|k| HostNet {
            name: format!("rl{run_id}h{k}"),
            outside: format!("10.{a}.{b}.{}", 4 * k + 1),
            inside: format!("10.{a}.{b}.{}", 4 * k + 2),
        })
        .collect();
    let names: Vec<&str> = nets.iter().map(|n| n.name.as_str()).collect();
    if std::fs::write(list_file(run_dir), names.join("\n")).is_err() {
        return None;
    }
    for n in &nets {
        if let Err(why) = make(n) {
            tracing::warn!(why, "no network namespaces for the hosts: they share loopback, kept apart by their iceoryx2 domains");
            remove(run_dir);
            return None;
        }
    }
    Some(nets)
}

fn make(n: &HostNet) -> Result<(), String> {
    let (outer, inner) = (n.name.clone(), format!("{}b", n.name));
    ip(&["netns", "add", &n.name])?;
    ip(&[
        "link", "add", &outer, "type", "veth", "peer", "name", &inner, "netns", &n.name,
    ])?;
    ip(&["addr", "add", &format!("{}/30", n.outside), "dev", &outer])?;
    ip(&["link", "set", &outer, "up"])?;
    let inside = format!("{}/30", n.inside);
    ip(&["-n", &n.name, "addr", "add", &inside, "dev", &inner])?;
    ip(&["-n", &n.name, "link", "set", &inner, "up"])?;
    ip(&["-n", &n.name, "link", "set", "lo", "up"])
}

/// Removes the namespaces listed in the run folder (and with each its veth pair). Those no
/// process runs in any more vanish at once; `ip netns del` only unnames the others.
pub fn remove(run_dir: &Path) -> usize {
    let path = list_file(run_dir);
    let Ok(text) = std::fs::read_to_string(&path) else {
        return 0;
    };
    let mut removed = 0;
    for name in text.lines().filter(|l| !l.is_empty()) {
        if Path::new("/run/netns").join(name).exists() && ip(&["netns", "del", name]).is_ok() {
            removed += 1;
        }
    }
    let _ = std::fs::remove_file(path);
    removed
}
