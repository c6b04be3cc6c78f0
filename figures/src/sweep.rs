//! `sweep.png` of `ringleader bench --sweep`: latency, deadline misses, CPU and memory against
//! the number of followers.
//!
//! The bench hands over plain numbers per fleet size rather than its reports: it depends on this
//! crate (through the station), so this crate cannot depend on it, and the drawing is all the
//! bench needs plotters for.

use crate::draw::DrawResult;
use crate::FigureError;
use plotters::coord::ranged1d::ValueFormatter;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::ops::Range;
use std::path::Path;

/// What the figure shows of one fleet size; NaN where the bench measured nothing.
#[derive(Debug, Clone, PartialEq)]
pub struct Size {
    pub followers: usize,
    pub leader_to_follower_p50_us: f64,
    pub leader_to_follower_p99_us: f64,
    pub sensor_to_actuation_p99_us: f64,
    /// The bare transports' 1 → N p99 beside the fleet's broadcast.
    pub iceoryx2_one_to_many_p99_us: f64,
    pub unix_socket_one_to_many_p99_us: f64,
    pub deadline_misses: u64,
    /// Summed over the fleet's processes.
    pub cpu_percent: f64,
    pub peak_rss_mib: f64,
}

/// The whole sweep: the settings every size shared (for the title), then the sizes in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Sweep {
    pub plant_hz: u32,
    pub camera_hz: u32,
    pub wait: String,
    pub sizes: Vec<Size>,
}

const PX: (u32, u32) = (1500, 1000);

const COLOURS: [RGBColor; 5] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(214, 39, 40),
    RGBColor(148, 103, 189),
];

/// A value of each size that the figure plots.
type Value = fn(&Size) -> f64;

/// A line of the latency panel.
struct Line {
    name: &'static str,
    value: Value,
    /// The bare transports are dashed, the fleet's hops solid.
    dashed: bool,
}

const LATENCY: [Line; 5] = [
    Line {
        name: "leader_to_follower p99",
        value: |s| s.leader_to_follower_p99_us,
        dashed: false,
    },
    Line {
        name: "sensor_to_actuation p99",
        value: |s| s.sensor_to_actuation_p99_us,
        dashed: false,
    },
    Line {
        name: "leader_to_follower p50",
        value: |s| s.leader_to_follower_p50_us,
        dashed: false,
    },
    Line {
        name: "bare iceoryx2 1→N p99",
        value: |s| s.iceoryx2_one_to_many_p99_us,
        dashed: true,
    },
    Line {
        name: "unix socket 1→N p99",
        value: |s| s.unix_socket_one_to_many_p99_us,
        dashed: true,
    },
];

/// One of the other three panels, linear in value.
struct Scalar {
    title: &'static str,
    y_desc: &'static str,
    value: Value,
}

const SCALARS: [Scalar; 3] = [
    Scalar {
        title: "plant deadline misses",
        y_desc: "ticks later than one period",
        value: |s| s.deadline_misses as f64,
    },
    Scalar {
        title: "CPU of the fleet",
        y_desc: "CPU [% of one core], summed",
        value: |s| s.cpu_percent,
    },
    Scalar {
        title: "memory of the fleet",
        y_desc: "peak RSS [MiB], summed",
        value: |s| s.peak_rss_mib,
    },
];

fn font(px: u32) -> (&'static str, u32) {
    ("sans-serif", px)
}

/// Draws `sweep` into the PNG `path`.
pub fn draw(sweep: &Sweep, path: &Path) -> Result<(), FigureError> {
    crate::register_fonts()?;
    let failed = |message: String| FigureError::Draw {
        figure: path.display().to_string(),
        message,
    };
    let root = BitMapBackend::new(path, PX).into_drawing_area();
    draw_on(&root, sweep).map_err(|e| failed(e.to_string()))?;
    root.present().map_err(|e| failed(e.to_string()))
}

fn draw_on<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, s: &Sweep) -> DrawResult<(), DB> {
    root.fill(&WHITE)?;
    let root = root.titled(
        &format!(
            "ringleader bench --sweep: realtime, plant {} Hz, camera {} Hz, wait {}",
            s.plant_hz, s.camera_hz, s.wait
        ),
        font(28),
    )?;
    let panels = root.split_evenly((2, 2));
    let axis = SizeAxis(s.sizes.iter().map(|x| x.followers).collect());
    latency_panel(&panels[0], &axis, &s.sizes)?;
    for (panel, scalar) in panels[1..].iter().zip(SCALARS) {
        let values: Vec<f64> = s.sizes.iter().map(scalar.value).collect();
        scalar_panel(panel, &axis, scalar.title, scalar.y_desc, &values)?;
    }
    Ok(())
}

/// The x axis of every panel: the sizes evenly spaced and labelled by N, because 1, 8, 32, 100
/// read better so than on a log axis.
struct SizeAxis(Vec<usize>);

impl SizeAxis {
    fn range(&self) -> Range<f64> {
        -0.3..(self.0.len() as f64 - 0.7)
    }

    /// N under each size's place, nothing between them.
    fn label(&self, v: &f64) -> String {
        let k = v.round();
        if (v - k).abs() < 1e-6 && k >= 0.0 {
            self.0
                .get(k as usize)
                .map(|n| n.to_string())
                .unwrap_or_default()
        } else {
            String::new()
        }
    }

    /// Each size's value at its place on the axis.
    fn points(&self, values: impl IntoIterator<Item = f64>) -> Vec<(f64, f64)> {
        values
            .into_iter()
            .enumerate()
            .map(|(k, v)| (k as f64, v))
            .collect()
    }
}

/// A panel's chart builder: its caption and the space every panel keeps for its labels.
fn panel_chart<'a, 'b, DB: DrawingBackend>(
    area: &'a DrawingArea<DB, Shift>,
    caption: &'b str,
) -> ChartBuilder<'a, 'b, DB> {
    let mut b = ChartBuilder::on(area);
    b.caption(caption, font(24))
        .margin(16)
        .x_label_area_size(50)
        .y_label_area_size(80);
    b
}

/// The mesh of a panel: N along x, `y_desc` up y.
fn mesh<DB: DrawingBackend, Y>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, Y>>,
    axis: &SizeAxis,
    y_desc: &str,
) -> DrawResult<(), DB>
where
    Y: Ranged<ValueType = f64> + ValueFormatter<f64>,
{
    let x_label = |v: &f64| axis.label(v);
    chart
        .configure_mesh()
        .x_desc("followers N")
        .x_labels(4 * axis.0.len())
        .x_label_formatter(&x_label)
        .y_desc(y_desc)
        .label_style(font(18))
        .axis_desc_style(font(20))
        .draw()
}

/// Whole decades around every positive value, at least one, from 1 µs up.
fn log_range(values: &[f64]) -> (f64, f64) {
    let lo = values
        .iter()
        .cloned()
        .fold(f64::INFINITY, f64::min)
        .max(1.0);
    let hi = values.iter().cloned().fold(1.0, f64::max);
    (
        10f64.powf(lo.log10().floor()),
        10f64.powf(hi.log10().ceil().max(lo.log10().floor() + 1.0)),
    )
}

/// Latency against N, both axes logarithmic, with a legend.
fn latency_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    axis: &SizeAxis,
    sizes: &[Size],
) -> DrawResult<(), DB> {
    let measured = |get: Value| -> Vec<(f64, f64)> {
        axis.points(sizes.iter().map(get))
            .into_iter()
            .filter(|p| p.1.is_finite() && p.1 > 0.0)
            .collect()
    };
    let all: Vec<f64> = LATENCY
        .iter()
        .flat_map(|line| measured(line.value))
        .map(|p| p.1)
        .collect();
    let (lo, hi) = log_range(&all);
    let mut chart = panel_chart(area, "latency against fleet size")
        .build_cartesian_2d(axis.range(), (lo..hi).log_scale())?;
    mesh(&mut chart, axis, "latency [µs]")?;
    for (k, line) in LATENCY.iter().enumerate() {
        let c = COLOURS[k % COLOURS.len()];
        let pts = measured(line.value);
        let width = if line.dashed { 2 } else { 3 };
        let series = if line.dashed {
            chart.draw_series(DashedLineSeries::new(
                pts.clone(),
                8,
                6,
                c.stroke_width(width),
            ))?
        } else {
            chart.draw_series(LineSeries::new(pts.clone(), c.stroke_width(width)))?
        };
        series
            .label(line.name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], c.stroke_width(width)));
        chart.draw_series(pts.iter().map(|p| Circle::new(*p, 4, c.filled())))?;
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(font(19))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
}

/// One value against N, each point labelled with it.
fn scalar_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    axis: &SizeAxis,
    title: &str,
    y_desc: &str,
    values: &[f64],
) -> DrawResult<(), DB> {
    let pts = axis.points(values.iter().copied());
    let top = pts.iter().map(|p| p.1).fold(0.0, f64::max).max(1.0) * 1.2;
    let mut chart = panel_chart(area, title).build_cartesian_2d(axis.range(), 0.0..top)?;
    mesh(&mut chart, axis, y_desc)?;
    let c = COLOURS[0];
    chart.draw_series(LineSeries::new(pts.clone(), c.stroke_width(3)))?;
    chart.draw_series(pts.iter().map(|p| Circle::new(*p, 5, c.filled())))?;
    chart.draw_series(
        pts.iter()
            .map(|p| Text::new(format!("{:.0}", p.1), (p.0, p.1 + top * 0.03), font(17))),
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn size(n: usize) -> Size {
        let f = (n as f64).sqrt();
        Size {
            followers: n,
            leader_to_follower_p50_us: 50.0 * f,
            leader_to_follower_p99_us: 200.0 * f,
            sensor_to_actuation_p99_us: 300.0 * f,
            iceoryx2_one_to_many_p99_us: 100.0 * f,
            unix_socket_one_to_many_p99_us: f64::NAN,
            deadline_misses: n as u64 / 10,
            cpu_percent: 1.5 * (n + 3) as f64,
            peak_rss_mib: 9.0 * (n + 3) as f64,
        }
    }

    #[test]
    fn the_sweep_plot_is_a_png() {
        let sweep = Sweep {
            plant_hz: 1000,
            camera_hz: 50,
            wait: "doorbell".into(),
            sizes: [1, 8, 32, 100].into_iter().map(size).collect(),
        };
        let path = std::env::temp_dir().join(format!("rl-sweep-{}.png", std::process::id()));
        draw(&sweep, &path).expect("plot");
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
    }

    #[test]
    fn the_axis_labels_only_the_sizes() {
        let axis = SizeAxis(vec![1, 8, 32]);
        assert_eq!(axis.label(&1.0), "8");
        assert_eq!(axis.label(&0.5), "");
        assert_eq!(axis.label(&3.0), "");
        assert_eq!(axis.range(), -0.3..2.3);
    }

    #[test]
    fn the_latency_axis_spans_whole_decades() {
        assert_eq!(log_range(&[42.0, 1300.0]), (10.0, 10_000.0));
        assert_eq!(log_range(&[0.5, 5.0]), (1.0, 10.0));
    }
}
