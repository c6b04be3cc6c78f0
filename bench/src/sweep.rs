//! `ringleader bench --sweep`: the whole benchmark at each fleet size, one after the other, and
//! what changes with N as a table, `sweep.json` and `sweep.png`.

use super::{bench, BenchOptions, BenchReport};
use common::process::{RunError, StageError};
use serde::Serialize;

#[derive(Debug, Clone, Serialize)]
pub struct SweepReport {
    pub sizes: Vec<usize>,
    pub runs: Vec<BenchReport>,
}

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
        let json = serde_json::to_string_pretty(&report).map_err(RunError::json("sweep.json"))?;
        std::fs::write(o.out.join("sweep.json"), json)
            .map_err(RunError::io("writing sweep.json"))?;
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

type Getter = Box<dyn Fn(&BenchReport) -> f64>;

/// `sweep.png`: latency, deadline misses, CPU and memory against the number of followers.
pub fn plot(r: &SweepReport, path: &std::path::Path) -> Result<(), RunError> {
    use plotters::prelude::*;
    figures::register_fonts().map_err(|e| RunError::Stage(StageError::new(e)))?;
    let err = |message: String| {
        RunError::Stage(StageError::new(figures::FigureError::Draw {
            figure: path.display().to_string(),
            message,
        }))
    };
    let root = BitMapBackend::new(path, (1500, 1000)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(e.to_string()))?;
    let root = root
        .titled(
            &format!(
                "ringleader bench --sweep: realtime, plant {} Hz, camera {} Hz, wait {}",
                r.runs.first().map_or(0, |x| x.config.plant_hz),
                r.runs.first().map_or(0, |x| x.config.camera_hz),
                r.runs.first().map_or("?", |x| x.config.wait.as_str()),
            ),
            ("sans-serif", 28),
        )
        .map_err(|e| err(e.to_string()))?;
    let panels = root.split_evenly((2, 2));
    // The sizes evenly spaced and labelled by N: 1, 8, 32, 100 read better than a log axis.
    let sizes: Vec<usize> = r.runs.iter().map(|x| x.config.followers).collect();
    let x_range = -0.3..(sizes.len() as f64 - 0.7);
    let x_label = |v: &f64| {
        let k = v.round();
        if (v - k).abs() < 1e-6 && k >= 0.0 {
            sizes
                .get(k as usize)
                .map(|n| n.to_string())
                .unwrap_or_default()
        } else {
            String::new()
        }
    };
    let at = |k: usize| k as f64;
    let font = |px: u32| ("sans-serif", px);
    let colours = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
    ];

    // Latency against N, both axes logarithmic.
    let hop = |name: &'static str, p99: bool| -> Getter {
        Box::new(move |x: &BenchReport| {
            x.hops
                .get(name)
                .map_or(f64::NAN, |h| if p99 { h.p99_us } else { h.p50_us })
        })
    };
    let series: Vec<(String, Getter, bool)> = vec![
        (
            "leader_to_follower p99".into(),
            hop("leader_to_follower", true),
            false,
        ),
        (
            "sensor_to_actuation p99".into(),
            hop("sensor_to_actuation", true),
            false,
        ),
        (
            "leader_to_follower p50".into(),
            hop("leader_to_follower", false),
            false,
        ),
        (
            "bare iceoryx2 1→N p99".into(),
            Box::new(|x: &BenchReport| {
                x.baselines
                    .get("iceoryx2")
                    .map_or(f64::NAN, |b| b.one_to_many.p99_us)
            }),
            true,
        ),
        (
            "unix socket 1→N p99".into(),
            Box::new(|x: &BenchReport| {
                x.baselines
                    .get("unix_socket")
                    .map_or(f64::NAN, |b| b.one_to_many.p99_us)
            }),
            true,
        ),
    ];
    let all: Vec<f64> = series
        .iter()
        .flat_map(|(_, g, _)| r.runs.iter().map(g))
        .filter(|v| v.is_finite() && *v > 0.0)
        .collect();
    let lo = all.iter().cloned().fold(f64::INFINITY, f64::min).max(1.0);
    let hi = all.iter().cloned().fold(1.0, f64::max);
    let (lo, hi) = (
        10f64.powf(lo.log10().floor()),
        10f64.powf(hi.log10().ceil().max(lo.log10().floor() + 1.0)),
    );
    {
        let mut chart = ChartBuilder::on(&panels[0])
            .caption("latency against fleet size", font(24))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(x_range.clone(), (lo..hi).log_scale())
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("followers N")
            .x_labels(4 * sizes.len())
            .x_label_formatter(&x_label)
            .y_desc("latency [µs]")
            .label_style(font(18))
            .axis_desc_style(font(20))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        for (k, (name, get, dashed)) in series.iter().enumerate() {
            let c = colours[k % colours.len()];
            let pts: Vec<(f64, f64)> = r
                .runs
                .iter()
                .enumerate()
                .map(|(k, x)| (at(k), get(x)))
                .filter(|p| p.1.is_finite() && p.1 > 0.0)
                .collect();
            let style = if *dashed {
                c.stroke_width(2)
            } else {
                c.stroke_width(3)
            };
            if *dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts.clone(), 8, 6, style))
                    .map_err(|e| err(e.to_string()))?
                    .label(name.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 24, y)], c.stroke_width(2))
                    });
            } else {
                chart
                    .draw_series(LineSeries::new(pts.clone(), style))
                    .map_err(|e| err(e.to_string()))?
                    .label(name.as_str())
                    .legend(move |(x, y)| {
                        PathElement::new([(x, y), (x + 24, y)], c.stroke_width(3))
                    });
            }
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 4, c.filled())))
                .map_err(|e| err(e.to_string()))?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::UpperLeft)
            .label_font(font(19))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .draw()
            .map_err(|e| err(e.to_string()))?;
    }

    // Deadline misses, CPU and memory, linear in value, logarithmic in N.
    let scalar_panels: [(&str, &str, Getter); 3] = [
        (
            "plant deadline misses",
            "ticks later than one period",
            Box::new(|x: &BenchReport| x.deadline_misses as f64),
        ),
        (
            "CPU of the fleet",
            "CPU [% of one core], summed",
            Box::new(|x: &BenchReport| x.processes.iter().map(|p| p.cpu_percent).sum()),
        ),
        (
            "memory of the fleet",
            "peak RSS [MiB], summed",
            Box::new(|x: &BenchReport| {
                x.processes.iter().map(|p| p.peak_rss_kib).sum::<u64>() as f64 / 1024.0
            }),
        ),
    ];
    for (k, (title, ydesc, get)) in scalar_panels.iter().enumerate() {
        let pts: Vec<(f64, f64)> = r
            .runs
            .iter()
            .enumerate()
            .map(|(k, x)| (at(k), get(x)))
            .collect();
        let top = pts.iter().map(|p| p.1).fold(0.0, f64::max).max(1.0) * 1.2;
        let mut chart = ChartBuilder::on(&panels[k + 1])
            .caption(*title, font(24))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(x_range.clone(), 0.0..top)
            .map_err(|e| err(e.to_string()))?;
        chart
            .configure_mesh()
            .x_desc("followers N")
            .x_labels(4 * sizes.len())
            .x_label_formatter(&x_label)
            .y_desc(*ydesc)
            .label_style(font(18))
            .axis_desc_style(font(20))
            .draw()
            .map_err(|e| err(e.to_string()))?;
        let c = colours[0];
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(3)))
            .map_err(|e| err(e.to_string()))?;
        chart
            .draw_series(pts.iter().map(|p| Circle::new(*p, 5, c.filled())))
            .map_err(|e| err(e.to_string()))?;
        chart
            .draw_series(
                pts.iter()
                    .map(|p| Text::new(format!("{:.0}", p.1), (p.0, p.1 + top * 0.03), font(17))),
            )
            .map_err(|e| err(e.to_string()))?;
    }
    root.present().map_err(|e| err(e.to_string()))?;
    Ok(())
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
        }
    }

    #[test]
    fn the_sweep_plot_is_a_png() {
        let runs: Vec<BenchReport> = [1, 8, 32, 100].into_iter().map(report).collect();
        let r = SweepReport {
            sizes: vec![1, 8, 32, 100],
            runs,
        };
        let path = std::env::temp_dir().join(format!("rl-sweep-{}.png", std::process::id()));
        plot(&r, &path).expect("plot");
        let bytes = std::fs::read(&path).expect("written");
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(
            bytes.len() > 10_000,
            "an empty picture: {} bytes",
            bytes.len()
        );
        if std::env::var_os("KEEP_SWEEP_PNG").is_none() {
            let _ = std::fs::remove_file(&path);
        }
        let t = table(&r);
        assert_eq!(t.lines().count(), 6, "{t}");
        assert!(t.contains("100"), "{t}");
    }
}
