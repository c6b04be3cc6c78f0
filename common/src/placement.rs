//! Where the processes of a run run: scenario `[placement]`, `ringleader run --cpus`,
//! `--placement`.
//!
//! On these 2-vCPU machines a wake-up that crosses to an idle vCPU costs 20–40 µs (the vCPU has
//! halted and must be brought back), and one on the same vCPU about 2 µs, so where the processes
//! of a frame's chain run decides what a frame costs. The station sets each process's CPU
//! affinity as it starts it (`sched_setaffinity` between fork and exec).

use crate::id::ProcessId;
use serde::{Deserialize, Serialize};

/// How the processes of a run are spread over its CPUs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Layout {
    /// Every process may run on any of the run's CPUs (one CPU: the whole chain on it).
    Together,
    /// The plant alone on the first CPU, everything else on the others.
    PlantApart,
    /// Plant, tracker and leader on the first CPU, the followers on the others.
    Split,
    /// No affinity: the kernel's scheduler decides (the run's CPUs are not used).
    Free,
}

impl Layout {
    pub fn as_str(self) -> &'static str {
        match self {
            Layout::Together => "together",
            Layout::PlantApart => "plant-apart",
            Layout::Split => "split",
            Layout::Free => "free",
        }
    }

    /// CPUs a run of this layout needs at least.
    pub fn min_cpus(self) -> usize {
        match self {
            Layout::PlantApart | Layout::Split => 2,
            Layout::Together | Layout::Free => 1,
        }
    }
}

impl std::str::FromStr for Layout {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "together" => Ok(Layout::Together),
            "plant-apart" => Ok(Layout::PlantApart),
            "split" => Ok(Layout::Split),
            "free" => Ok(Layout::Free),
            other => Err(format!(
                "unknown layout \"{other}\", expected \"together\", \"plant-apart\", \"split\" or \"free\""
            )),
        }
    }
}

/// The CPUs a run asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Cpus {
    /// The station chooses: as many CPUs as the layout needs, those the fewest other runs use.
    Auto,
    List(Vec<usize>),
}

#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Placement {
    pub cpus: Cpus,
    pub layout: Layout,
    /// Where `cpus` came from, for error messages: `placement.cpus` or `--cpus`.
    pub cpus_field: &'static str,
}

/// The largest CPU number a list may name (Linux's default NR_CPUS is 8192).
pub const MAX_CPU: usize = 8191;

impl Placement {
    /// The default, from measurements (docs/placement.md): the whole fleet on one CPU, chosen
    /// per run, for both clocks.
    pub const fn default_for_all() -> Self {
        Placement {
            cpus: Cpus::Auto,
            layout: Layout::Together,
            cpus_field: "placement.cpus",
        }
    }
}

/// Parses a CPU list as `taskset -c` writes it: `0`, `0,2`, `0-3`, `0-1,4`. Refuses an empty
/// list, a repeated CPU and numbers beyond `MAX_CPU`.
pub fn parse_cpu_list(text: &str) -> Result<Vec<usize>, String> {
    let mut out = vec![];
    for part in text.split(',').map(str::trim) {
        if part.is_empty() {
            return Err(format!("\"{text}\" has an empty entry"));
        }
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let num = |s: &str| {
            s.parse::<usize>()
                .map_err(|_| format!("\"{s}\" in \"{text}\" is not a CPU number"))
        };
        let (a, b) = (num(a)?, num(b)?);
        if a > b {
            return Err(format!("the range {part} in \"{text}\" runs backwards"));
        }
        if b > MAX_CPU {
            return Err(format!(
                "CPU {b} is beyond the largest possible ({MAX_CPU})"
            ));
        }
        out.extend(a..=b);
    }
    check_cpus(&out)?;
    Ok(out)
}

/// A list of CPUs is non-empty, without repeats and within `MAX_CPU`.
pub fn check_cpus(cpus: &[usize]) -> Result<(), String> {
    if cpus.is_empty() {
        return Err("is empty: name at least one CPU".into());
    }
    let mut seen = std::collections::BTreeSet::new();
    for &c in cpus {
        if c > MAX_CPU {
            return Err(format!(
                "CPU {c} is beyond the largest possible ({MAX_CPU})"
            ));
        }
        if !seen.insert(c) {
            return Err(format!("names CPU {c} twice"));
        }
    }
    Ok(())
}

/// Writes a CPU list compactly, as `taskset -c` reads it: `0-3,6`.
pub fn format_cpu_list(cpus: &[usize]) -> String {
    let mut sorted = cpus.to_vec();
    sorted.sort_unstable();
    let mut parts: Vec<String> = vec![];
    let mut i = 0;
    while i < sorted.len() {
        let start = sorted[i];
        let mut end = start;
        while i + 1 < sorted.len() && sorted[i + 1] == end + 1 {
            i += 1;
            end = sorted[i];
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    parts.join(",")
}

/// The CPUs this machine has online (`/sys/devices/system/cpu/online`).
pub fn online_cpus() -> Vec<usize> {
    std::fs::read_to_string("/sys/devices/system/cpu/online")
        .ok()
        .and_then(|t| parse_cpu_list(t.trim()).ok())
        .unwrap_or_else(|| {
            let n = std::thread::available_parallelism().map_or(1, |n| n.get());
            (0..n).collect()
        })
}

/// The CPUs process `pid` (0: this one) may run on.
pub fn affinity_of(pid: i32) -> Option<Vec<usize>> {
    // SAFETY: cpu_set_t is plain data that sched_getaffinity fills in.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(pid, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return None;
        }
        Some(
            (0..libc::CPU_SETSIZE as usize)
                .filter(|&c| libc::CPU_ISSET(c, &set))
                .collect(),
        )
    }
}

/// A `cpu_set_t` with `cpus`, for `sched_setaffinity`.
pub fn cpu_set(cpus: &[usize]) -> libc::cpu_set_t {
    // SAFETY: an all-zero cpu_set_t is the empty set; CPU_SET only sets bits within it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        for &c in cpus {
            if c < libc::CPU_SETSIZE as usize {
                libc::CPU_SET(c, &mut set);
            }
        }
        set
    }
}

/// The CPUs each process of a run gets: None for no affinity.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Plan {
    /// The CPUs the run uses (empty for `free`).
    pub cpus: Vec<usize>,
    pub layout: Layout,
}

impl Plan {
    /// The affinity of process `name` (`plant`, `tracker`, `leader`, `follower-<i>`).
    pub fn cpus_of(&self, name: &str) -> Option<Vec<usize>> {
        let (first, rest) = self.cpus.split_first()?;
        let rest = if rest.is_empty() {
            vec![*first]
        } else {
            rest.to_vec()
        };
        match self.layout {
            Layout::Free => None,
            Layout::Together => Some(self.cpus.clone()),
            Layout::PlantApart => Some(match name.parse() {
                Ok(ProcessId::Plant) => vec![*first],
                _ => rest,
            }),
            Layout::Split => Some(match name.parse() {
                Ok(ProcessId::Plant | ProcessId::Tracker | ProcessId::Leader) => vec![*first],
                _ => rest,
            }),
        }
    }
}

/// Chooses the run's CPUs: those asked for, or for `Auto` the `layout.min_cpus()` of
/// `available` that the fewest `claimed` (other runs' CPUs) use, lowest numbers first.
pub fn choose(placement: &Placement, available: &[usize], claimed: &[usize]) -> Plan {
    let cpus = match (&placement.cpus, placement.layout) {
        (_, Layout::Free) => vec![],
        (Cpus::List(l), _) => l.clone(),
        (Cpus::Auto, layout) => {
            let mut by_use: Vec<(usize, usize)> = available
                .iter()
                .map(|&c| (claimed.iter().filter(|&&x| x == c).count(), c))
                .collect();
            by_use.sort_unstable();
            let mut cpus: Vec<usize> = by_use
                .iter()
                .take(layout.min_cpus())
                .map(|(_, c)| *c)
                .collect();
            cpus.sort_unstable();
            cpus
        }
    };
    Plan {
        cpus,
        layout: placement.layout,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cpu_lists_parse_as_taskset_writes_them() {
        assert_eq!(parse_cpu_list("0"), Ok(vec![0]));
        assert_eq!(parse_cpu_list("0-2,5"), Ok(vec![0, 1, 2, 5]));
        assert_eq!(format_cpu_list(&[5, 0, 1, 2]), "0-2,5");
        for bad in ["", "0,", "a", "3-1", "1,1", "0-99999"] {
            assert!(parse_cpu_list(bad).is_err(), "{bad:?} accepted");
        }
    }

    #[test]
    fn auto_takes_the_cpus_other_runs_use_least() {
        let p = |layout| Placement {
            cpus: Cpus::Auto,
            layout,
            cpus_field: "placement.cpus",
        };
        let plan = choose(&p(Layout::Together), &[0, 1], &[]);
        assert_eq!(plan.cpus, vec![0]);
        let plan = choose(&p(Layout::Together), &[0, 1], &[0]);
        assert_eq!(plan.cpus, vec![1], "a second run takes the other CPU");
        let plan = choose(&p(Layout::Together), &[0, 1], &[0, 1, 1]);
        assert_eq!(plan.cpus, vec![0]);
        let plan = choose(&p(Layout::PlantApart), &[0, 1, 2], &[0]);
        assert_eq!(plan.cpus, vec![1, 2]);
        assert_eq!(
            choose(&p(Layout::Free), &[0, 1], &[]).cpus,
            Vec::<usize>::new()
        );
    }

    #[test]
    fn layouts_give_each_process_its_cpus() {
        let plan = |layout| Plan {
            cpus: vec![0, 1],
            layout,
        };
        assert_eq!(
            plan(Layout::Together).cpus_of("follower-3"),
            Some(vec![0, 1])
        );
        assert_eq!(plan(Layout::PlantApart).cpus_of("plant"), Some(vec![0]));
        assert_eq!(plan(Layout::PlantApart).cpus_of("tracker"), Some(vec![1]));
        assert_eq!(plan(Layout::Split).cpus_of("leader"), Some(vec![0]));
        assert_eq!(plan(Layout::Split).cpus_of("follower-1"), Some(vec![1]));
        assert_eq!(plan(Layout::Free).cpus_of("plant"), None);
        let one = Plan {
            cpus: vec![1],
            layout: Layout::Together,
        };
        assert_eq!(one.cpus_of("plant"), Some(vec![1]));
    }
}

/// The kernel's CPU latency request (PM QoS, `/dev/cpu_dma_latency`), held while this lives:
/// no CPU enters an idle state that takes longer than the request to wake from. At 0 an idle
/// CPU polls instead of halting, so a wake-up of a process on it costs no halt's exit (on this
/// project's machine type, a virtual machine whose idle vCPUs halt at once, tens of µs per
/// wake-up; docs/hosts.md, "Speed"). The kernel drops the request when the file closes, also
/// when the process is killed, so it never outlives the run.
#[derive(Debug)]
pub struct CpuLatency {
    _file: std::fs::File,
    pub us: u32,
}

/// Where the request is made.
pub const CPU_LATENCY_FILE: &str = "/dev/cpu_dma_latency";

impl CpuLatency {
    pub fn hold(us: u32) -> Result<CpuLatency, std::io::Error> {
        use std::io::Write;
        let value = i32::try_from(us).map_err(|_| std::io::ErrorKind::InvalidInput)?;
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .open(CPU_LATENCY_FILE)?;
        file.write_all(&value.to_ne_bytes())?;
        Ok(CpuLatency { _file: file, us })
    }
}
