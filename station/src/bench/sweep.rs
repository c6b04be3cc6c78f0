//! `ringleader bench --sweep`: the whole benchmark at each fleet size, one after the other, and
//! what changes with N as a table, `sweep.json` and `sweep.png`.

use super::{bench, BenchOptions, BenchReport};
use common::process::RunError;
use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct SweepReport {
    pub sizes: Vec<usize>,
    pub runs: Vec<BenchReport>,
}

pub fn sweep(o: &BenchOptions, sizes: &[usize]) -> Result<SweepReport, RunError> {
    if sizes.is_empty() {
        return Err(RunError::Other("--sizes names no fleet size".into()));
    }
    for &n in sizes {
        BenchOptions {
            followers: n,
            ..o.clone()
        }
        .check()?;
    }
    super::prepare_out(&o.out)?;
    let mut runs = vec![];
    for &n in sizes {
        let one = BenchOptions {
            followers: n,
            out: o.out.join(format!("n-{n}")),
            ..o.clone()
        };
        runs.push(bench(&one)?);
        // Written after every size, so that a sweep cut short keeps what it measured.
        let report = SweepReport {
            sizes: runs.iter().map(|r| r.config.followers).collect(),
            runs: runs.clone(),
        };
        let json =
            serde_json::to_string_pretty(&report).map_err(|e| RunError::Other(e.to_string()))?;
        std::fs::write(o.out.join("sweep.json"), json)
            .map_err(RunError::io("writing sweep.json"))?;
    }
    let report = SweepReport {
        sizes: sizes.to_vec(),
        runs,
    };
    Ok(report)
}

/// Latency, deadlines, CPU and memory against N.
pub fn table(r: &SweepReport) -> String {
    let mut s = String::from(
        "sweep      followers  l→f p50  l→f p99  ice 1→N p99  s→a p50  s→a p99  r→p p99  ice N→1 p99  missed  CPU %  RSS MiB\n",
    );
    for run in &r.runs {
        let h = |k: &str, f: fn(&common::latency::Percentiles) -> f64| {
            run.hops.get(k).map(f).unwrap_or(f64::NAN)
        };
        let ice = run.baselines.get("iceoryx2");
        let cpu: f64 = run.processes.iter().map(|p| p.cpu_percent).sum();
        let rss: u64 = run.processes.iter().map(|p| p.peak_rss_kib).sum();
        s += &format!(
            "           {:>9}  {:>7.0}  {:>7.0}  {:>11.0}  {:>7.0}  {:>7.0}  {:>7.0}  {:>11.0}  {:>6}  {:>5.0}  {:>7.1}\n",
            run.config.followers,
            h("leader_to_follower", |p| p.p50_us),
            h("leader_to_follower", |p| p.p99_us),
            ice.map_or(f64::NAN, |b| b.one_to_many.p99_us),
            h("sensor_to_actuation", |p| p.p50_us),
            h("sensor_to_actuation", |p| p.p99_us),
            h("robot_to_plant", |p| p.p99_us),
            ice.map_or(f64::NAN, |b| b.many_to_one.p99_us),
            run.deadline_misses,
            cpu,
            rss as f64 / 1024.0
        );
    }
    s += "           (µs; l→f leader_to_follower, s→a sensor_to_actuation, r→p robot_to_plant; CPU and RSS summed over the fleet)\n";
    s
}
