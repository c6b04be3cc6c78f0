//! `ringleader bench --sweep`: the whole benchmark at each fleet size, one after the other, and
//! what changes with N as a table, `sweep.json` and `sweep.png`.

use super::{bench, report, BenchOptions, BenchReport};
use common::process::{RunError, StageError};

pub use crate::report::SweepReport;

pub fn sweep(o: &BenchOptions, sizes: &[usize]) -> Result<SweepReport, RunError> {
    if sizes.is_empty() {
        return Err(RunError::Usage("--sizes names no fleet size".into()));
    }
    for &n in sizes {
        BenchOptions {
            followers: n,
            ..o.clone()
        }
        .check()?;
    }
    common::run_folder::prepare_run_dir(&o.out)?;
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
        report::write(&report, &o.out.join("sweep.json"))?;
    }
    let report = SweepReport {
        sizes: sizes.to_vec(),
        runs,
    };
    plot(&report, &o.out.join("sweep.png"))?;
    Ok(report)
}

/// Latency, deadlines, CPU and memory against N.
pub fn table(r: &SweepReport) -> String {
    let mut s = String::from(
        "sweep      followers  l→f p50  l→f p99  ice 1→N p99  s→a p50  s→a p99  r→p p99  ice N→1 p99  state KB  ice state p50  unix state p50  missed  CPU %  RSS MiB\n",
    );
    for run in &r.runs {
        let h = |k: &str, f: fn(&common::latency::Percentiles) -> f64| {
            run.hops.get(k).map(f).unwrap_or(f64::NAN)
        };
        let ice = run.baselines.get("iceoryx2");
        let cpu: f64 = run.processes.iter().map(|p| p.cpu_percent).sum();
        let rss: u64 = run.processes.iter().map(|p| p.peak_rss_kib).sum();
        s += &format!(
            "           {:>9}  {:>7.0}  {:>7.0}  {:>11.0}  {:>7.0}  {:>7.0}  {:>7.0}  {:>11.0}  {:>8.1}  {:>13.0}  {:>14.0}  {:>6}  {:>5.0}  {:>7.1}\n",
            run.config.followers,
            h("leader_to_follower", |p| p.p50_us),
            h("leader_to_follower", |p| p.p99_us),
            ice.map_or(f64::NAN, |b| b.one_to_many.p99_us),
            h("sensor_to_actuation", |p| p.p50_us),
            h("sensor_to_actuation", |p| p.p99_us),
            h("robot_to_plant", |p| p.p99_us),
            ice.map_or(f64::NAN, |b| b.many_to_one.p99_us),
            ice.map_or(f64::NAN, |b| b.plant_state_bytes as f64 / 1000.0),
            ice.map_or(f64::NAN, |b| b.plant_state.p50_us),
            run.baselines
                .get("unix_socket")
                .map_or(f64::NAN, |b| b.plant_state.p50_us),
            run.deadline_misses,
            cpu,
            rss as f64 / 1024.0
        );
    }
    s += "           (µs; l→f leader_to_follower, s→a sensor_to_actuation, r→p robot_to_plant, state: plant/state-sized baseline; CPU and RSS summed over the fleet)\n";
    s
}

/// `sweep.png`: latency, deadline misses, CPU and memory against the number of followers.
pub fn plot(r: &SweepReport, path: &std::path::Path) -> Result<(), RunError> {
    figures::sweep::draw(&figure(r), path).map_err(|e| RunError::Stage(StageError::new(e)))
}

/// What `sweep.png` shows of each size's report.
pub fn figure(r: &SweepReport) -> figures::sweep::Sweep {
    let first = r.runs.first().map(|x| &x.config);
    figures::sweep::Sweep {
        plant_hz: first.map_or(0, |c| c.plant_hz),
        camera_hz: first.map_or(0, |c| c.camera_hz),
        wait: first.map_or("?".into(), |c| c.wait.clone()),
        sizes: r.runs.iter().map(point).collect(),
    }
}

fn point(x: &BenchReport) -> figures::sweep::Size {
    let hop = |name: &str| x.hops.get(name);
    let one_to_many_p99 = |t: &str| {
        x.baselines
            .get(t)
            .map_or(f64::NAN, |b| b.one_to_many.p99_us)
    };
    figures::sweep::Size {
        followers: x.config.followers,
        leader_to_follower_p50_us: hop("leader_to_follower").map_or(f64::NAN, |h| h.p50_us),
        leader_to_follower_p99_us: hop("leader_to_follower").map_or(f64::NAN, |h| h.p99_us),
        sensor_to_actuation_p99_us: hop("sensor_to_actuation").map_or(f64::NAN, |h| h.p99_us),
        iceoryx2_one_to_many_p99_us: one_to_many_p99("iceoryx2"),
        unix_socket_one_to_many_p99_us: one_to_many_p99("unix_socket"),
        deadline_misses: x.deadline_misses,
        cpu_percent: x.processes.iter().map(|p| p.cpu_percent).sum(),
        peak_rss_mib: x.processes.iter().map(|p| p.peak_rss_kib).sum::<u64>() as f64 / 1024.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Baseline, BenchConfig, ProcessFigures};
    use common::latency::Percentiles;

    fn pct(p50: f64, p99: f64) -> Percentiles {
        Percentiles {
            count: 100,
            p50_us: p50,
            p90_us: (p50 + p99) / 2.0,
            p99_us: p99,
            p999_us: p99 * 1.5,
            max_us: p99 * 2.0,
        }
    }

    fn report(n: usize) -> BenchReport {
        let f = n as f64;
        let hops = common::latency::HOPS
            .iter()
            .map(|h| (h.to_string(), pct(50.0 * f.sqrt(), 200.0 * f.sqrt())))
            .collect();
        let base = |k: f64| Baseline {
            all: pct(30.0 * k, 100.0 * k),
            one_to_many: pct(30.0 * k, 100.0 * k),
            many_to_one: pct(20.0 * k, 80.0 * k),
            plant_state: pct(20.0 * k, 80.0 * k),
            plant_state_bytes: 32 + 56 * (n + 1),
        };
        BenchReport {
            config: BenchConfig {
                followers: n,
                duration_s: 10.0,
                baseline_duration_s: 10.0,
                plant_hz: 1000,
                camera_hz: 50,
                wait: "event".into(),
                spin_us: None,
                layout: "together".into(),
                cpus: "0".into(),
            },
            floor: pct(5.0, 20.0),
            over_floor: Default::default(),
            timer: Default::default(),
            deadline_misses_over_timer: 1.0,
            deadline_misses_goal_met: true,
            dora: super::super::DoraComparison {
                leader_to_follower_p50_us: 50.0 * f.sqrt(),
                dora_p50_free_us: super::super::DORA_P50_FREE_US,
                dora_p50_one_vcpu_us: super::super::DORA_P50_ONE_VCPU_US,
                times_below_free: 1.0,
                times_below_one_vcpu: 1.0,
            },
            hops,
            baselines: [
                ("iceoryx2".to_string(), base(f.sqrt())),
                ("unix_socket".to_string(), base(0.8 * f.sqrt())),
                ("udp".to_string(), base(1.2 * f.sqrt())),
            ]
            .into_iter()
            .collect(),
            ratios: Default::default(),
            processes: (0..n + 3)
                .map(|i| ProcessFigures {
                    name: format!("p{i}"),
                    cpu_percent: 1.5,
                    peak_rss_kib: 9000,
                    cpus: "0".into(),
                    wakeups_per_frame: 1.0,
                })
                .collect(),
            deadline_misses: n as u64 / 10,
            ticks: 10_000,
            tick_lateness: None,
            fleet_run_dir: String::new(),
            zenoh: None,
            timer_apart: None,
            zenoh_apart: None,
            free_bridge: None,
        }
    }

    fn sweep_of(sizes: &[usize]) -> SweepReport {
        SweepReport {
            sizes: sizes.to_vec(),
            runs: sizes.iter().map(|&n| report(n)).collect(),
        }
    }

    #[test]
    fn the_figure_shows_each_size() {
        let r = sweep_of(&[1, 8, 32, 100]);
        let f = figure(&r);
        assert_eq!(
            (f.plant_hz, f.camera_hz, f.wait.as_str()),
            (1000, 50, "event")
        );
        let (eight, run) = (&f.sizes[1], &r.runs[1]);
        assert_eq!(eight.followers, 8);
        assert_eq!(
            eight.leader_to_follower_p99_us,
            run.hops["leader_to_follower"].p99_us
        );
        assert_eq!(
            eight.unix_socket_one_to_many_p99_us,
            run.baselines["unix_socket"].one_to_many.p99_us
        );
        assert_eq!(eight.cpu_percent, 1.5 * 11.0);
        assert_eq!(eight.peak_rss_mib, 9000.0 * 11.0 / 1024.0);
        assert_eq!(figure(&sweep_of(&[])).wait, "?");
    }

    #[test]
    fn the_table_has_a_row_per_size() {
        let t = table(&sweep_of(&[1, 8, 32, 100]));
        assert_eq!(t.lines().count(), 6, "{t}");
        assert!(t.contains("100"), "{t}");
    }

    /// What is written reads back as the type, NaN ratios (JSON null) included.
    #[test]
    fn sweep_json_reads_back_typed() {
        let mut r = sweep_of(&[1, 8]);
        r.runs[0].deadline_misses_over_timer = f64::NAN;
        r.runs[0]
            .ratios
            .insert("udp_over_iceoryx2_floor_p50".into(), f64::NAN);
        let path = std::env::temp_dir().join(format!("rl-sweep-{}.json", std::process::id()));
        report::write(&r, &path).expect("written");
        let back = SweepReport::load(&path).expect("read back");
        let _ = std::fs::remove_file(&path);
        assert_eq!(back.sizes, vec![1, 8]);
        assert!(back.runs[0].deadline_misses_over_timer.is_nan());
        assert!(back.runs[0].ratios["udp_over_iceoryx2_floor_p50"].is_nan());
        assert_eq!(
            back.runs[1].baselines["iceoryx2"].all,
            r.runs[1].baselines["iceoryx2"].all
        );
        assert_eq!(
            serde_json::to_value(&back).expect("json"),
            serde_json::to_value(&r).expect("json")
        );
    }
}
