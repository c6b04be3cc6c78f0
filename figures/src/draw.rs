//! The five figures, each drawn once onto a PNG and once onto an SVG backend. Styling follows
//! the paper where it says how: the curve black dashed (Figs. 5, 6, 9), the leader red (Figs. 5,
//! 10), r₁, r₂ and r_d red dashed (Figs. 7, 8, 11, 12).

use super::data::{self, Sample};
use super::{FigureError, RunData};
use common::latency::HOPS;
use common::trajectory::Row;
use hdrhistogram::Histogram;
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::{Path, PathBuf};

pub(crate) type DrawResult<T, DB> =
    Result<T, DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;
type Area<DB> = DrawingArea<DB, Shift>;
/// A legend row: its width so far and its entries as (index, x offset).
type LegendRow = (i32, Vec<(usize, i32)>);
type Chart<'a, DB> = ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>;

const FONT: &str = "sans-serif";
const TITLE_PX: u32 = 30;
const SUBTITLE_PX: u32 = 20;
const DESC_PX: u32 = 22;
const TICK_PX: u32 = 19;
const LEGEND_PX: u32 = 19;

const LEADER: RGBColor = RGBColor(214, 39, 40);
const RING: RGBColor = RGBColor(214, 39, 40);
const CURVE: RGBColor = RGBColor(0, 0, 0);
const DOWN: RGBColor = RGBColor(150, 150, 150);
const FAULT: RGBColor = RGBColor(70, 70, 70);
const GRID: RGBColor = RGBColor(232, 232, 232);
const BAR: RGBColor = RGBColor(31, 119, 180);
const P50: RGBColor = RGBColor(44, 160, 44);
const P99: RGBColor = RGBColor(255, 127, 14);

/// matplotlib's tab10 without its red (the leader's and the bounds' colour) and its grey (the
/// colour of a robot whose process is down): eight followers, eight distinct colours.
const FOLLOWERS: [RGBColor; 8] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];

/// Legend labels of `n` followers: one each up to the number of colours, then one per colour
/// ("followers 1, 9, 17, …"), so that a fleet of 100 does not fill the figure with its legend.
fn follower_labels(n: usize) -> Vec<(usize, String)> {
    let k = FOLLOWERS.len();
    if n <= k {
        return (1..=n).map(|i| (i, format!("follower {i}"))).collect();
    }
    (1..=k)
        .map(|i| {
            let more = if i + 2 * k <= n { ", …" } else { "" };
            let second = if i + k <= n {
                format!(", {}", i + k)
            } else {
                String::new()
            };
            (i, format!("followers {i}{second}{more}"))
        })
        .collect()
}

/// Colour of follower `i` (1-based, as in the paper).
fn follower_color(i: usize) -> RGBColor {
    FOLLOWERS[(i + FOLLOWERS.len() - 1) % FOLLOWERS.len()]
}

fn font(px: u32) -> TextStyle<'static> {
    (FONT, px).into_font().into()
}

fn size_of(name: &str) -> (u32, u32) {
    match name {
        "leader-trajectory" => (1100, 1060),
        "fleet-snapshots" => (1500, 1100),
        "latency" => (1500, 960),
        _ => (1400, 820),
    }
}

/// Draws figure `name` into `out/<name>.png` and `out/<name>.svg`.
pub fn render(data: &RunData, name: &str, out: &Path) -> Result<Vec<PathBuf>, FigureError> {
    let size = size_of(name);
    let failed = |e: String| FigureError::Draw {
        figure: name.to_string(),
        message: e,
    };
    let png = out.join(format!("{name}.png"));
    {
        let root = BitMapBackend::new(&png, size).into_drawing_area();
        draw(name, &root, data).map_err(|e| failed(e.to_string()))?;
        root.present().map_err(|e| failed(e.to_string()))?;
    }
    let svg = out.join(format!("{name}.svg"));
    {
        let root = SVGBackend::new(&svg, size).into_drawing_area();
        draw(name, &root, data).map_err(|e| failed(e.to_string()))?;
        root.present().map_err(|e| failed(e.to_string()))?;
    }
    Ok(vec![png, svg])
}

fn draw<DB: DrawingBackend>(
    name: &str,
    root: &DrawingArea<DB, Shift>,
    d: &RunData,
) -> DrawResult<(), DB> {
    root.fill(&WHITE)?;
    match name {
        "leader-trajectory" => leader_trajectory(root, d),
        "fleet-snapshots" => fleet_snapshots(root, d),
        "follower-distance" => follower_distance(root, d),
        "pairwise-distance" => pairwise_distance(root, d),
        _ => latency(root, d),
    }
}

// ---------------------------------------------------------------------------------------------
// Shared pieces: titles, legends, axes, fault markers.

/// The title, a smaller line under it, and the area left below them.
fn titled<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    title: &str,
    subtitle: &str,
) -> DrawResult<DrawingArea<DB, Shift>, DB> {
    let area = root.margin(8, 0, 0, 0).titled(title, font(TITLE_PX))?;
    if subtitle.is_empty() {
        return Ok(area);
    }
    area.titled(subtitle, font(SUBTITLE_PX).color(&RGBColor(90, 90, 90)))
}

#[derive(Clone, Copy)]
enum Mark {
    Line(RGBAColor, u32),
    Dashed(RGBAColor, u32),
    Dot(RGBAColor),
    Star(RGBAColor),
    Bar(RGBAColor),
}

struct Entry {
    mark: Mark,
    label: String,
}

fn entry(mark: Mark, label: impl Into<String>) -> Entry {
    Entry {
        mark,
        label: label.into(),
    }
}

const MARK_W: i32 = 36;
const ROW_H: i32 = LEGEND_PX as i32 + 12;

/// Entries flowed left to right into rows no wider than `width`: per row, (entry, x offset).
fn legend_rows<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[Entry],
    width: i32,
) -> DrawResult<Vec<LegendRow>, DB> {
    let mut rows: Vec<LegendRow> = vec![(0, vec![])];
    for (k, e) in entries.iter().enumerate() {
        let (tw, _) = area.estimate_text_size(&e.label, &font(LEGEND_PX))?;
        let w = MARK_W + 8 + tw as i32;
        let Some(row) = rows.last_mut() else { break };
        if row.0 > 0 && row.0 + w > width {
            rows.push((w + 28, vec![(k, 0)]));
        } else {
            row.1.push((k, row.0));
            row.0 += w + 28;
        }
    }
    Ok(rows)
}

/// Splits a legend strip off the bottom of `area`; returns (what is left, the strip's rows).
fn with_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[Entry],
) -> DrawResult<(Area<DB>, Area<DB>), DB> {
    let (w, h) = area.dim_in_pixel();
    let rows = legend_rows(area, entries, w as i32 - 40)?;
    let strip = rows.len() as i32 * ROW_H + 10;
    let (top, bottom) = area.split_vertically(h as i32 - strip);
    draw_legend(&bottom, entries, &rows)?;
    Ok((top, bottom))
}

fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    entries: &[Entry],
    rows: &[LegendRow],
) -> DrawResult<(), DB> {
    let (w, _) = area.dim_in_pixel();
    for (r, (row_w, items)) in rows.iter().enumerate() {
        let x0 = (w as i32 - (row_w - 28)) / 2;
        let y = 5 + r as i32 * ROW_H + ROW_H / 2;
        for &(k, dx) in items {
            let e = &entries[k];
            let x = x0 + dx;
            draw_mark(area, e.mark, (x, y))?;
            area.draw(&Text::new(
                e.label.clone(),
                (x + MARK_W + 8, y),
                font(LEGEND_PX).pos(Pos::new(HPos::Left, VPos::Center)),
            ))?;
        }
    }
    Ok(())
}

fn draw_mark<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    mark: Mark,
    (x, y): (i32, i32),
) -> DrawResult<(), DB> {
    match mark {
        Mark::Line(c, w) => area.draw(&PathElement::new(
            vec![(x, y), (x + MARK_W, y)],
            c.stroke_width(w),
        )),
        Mark::Dashed(c, w) => {
            for k in 0..3 {
                let a = x + k * 14;
                area.draw(&PathElement::new(
                    vec![(a, y), (a + 8, y)],
                    c.stroke_width(w),
                ))?;
            }
            Ok(())
        }
        Mark::Dot(c) => area.draw(&Circle::new((x + MARK_W / 2, y), 7, c.filled())),
        Mark::Star(c) => area.draw(&Polygon::new(star((x + MARK_W / 2, y), 11.0), c.filled())),
        Mark::Bar(c) => area.draw(&Rectangle::new(
            [(x + 6, y - 8), (x + MARK_W - 6, y + 8)],
            c.filled(),
        )),
    }
}

/// A five-pointed star around `c`, in pixels (the paper marks the leader's start with one).
fn star(c: (i32, i32), r: f64) -> Vec<(i32, i32)> {
    (0..10)
        .map(|k| {
            let rr = if k % 2 == 0 { r } else { r * 0.42 };
            let th = -std::f64::consts::FRAC_PI_2 + k as f64 * std::f64::consts::PI / 5.0;
            (
                c.0 + (rr * th.cos()).round() as i32,
                c.1 + (rr * th.sin()).round() as i32,
            )
        })
        .collect()
}

/// Layout of a chart: margins (top, bottom, left, right) and the label areas (x below, y left).
#[derive(Clone, Copy)]
struct Frame {
    margin: (u32, u32, u32, u32),
    x_labels: u32,
    y_labels: u32,
}

impl Frame {
    const TIME: Frame = Frame {
        margin: (14, 6, 10, 40),
        x_labels: 62,
        y_labels: 90,
    };

    /// The plotting area's size in pixels inside `area`, as ChartBuilder will make it.
    fn plot_px<DB: DrawingBackend>(&self, area: &DrawingArea<DB, Shift>) -> (u32, u32) {
        let (w, h) = area.dim_in_pixel();
        let (t, b, l, r) = self.margin;
        (
            w.saturating_sub(l + r + self.y_labels),
            h.saturating_sub(t + b + self.x_labels),
        )
    }

    fn build<'a, DB: DrawingBackend>(
        &self,
        area: &'a DrawingArea<DB, Shift>,
        x: (f64, f64),
        y: (f64, f64),
    ) -> DrawResult<Chart<'a, DB>, DB> {
        let (t, b, l, r) = self.margin;
        ChartBuilder::on(area)
            .margin_top(t)
            .margin_bottom(b)
            .margin_left(l)
            .margin_right(r)
            .x_label_area_size(self.x_labels)
            .y_label_area_size(self.y_labels)
            .build_cartesian_2d(x.0..x.1, y.0..y.1)
    }
}

/// A tick label: "150", "2.5", never "150.0" or "-0".
fn tick(v: &f64) -> String {
    let s = format!("{v:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// A power of ten as "10⁴" once the plain number gets long, else as it is.
fn tick_pow10(v: &f64) -> String {
    const SUP: [char; 10] = ['⁰', '¹', '²', '³', '⁴', '⁵', '⁶', '⁷', '⁸', '⁹'];
    let e = v.log10().round();
    if *v >= 10_000.0 && (v / 10f64.powf(e) - 1.0).abs() < 1e-6 {
        let digits: String = format!("{e:.0}")
            .chars()
            .filter_map(|c| c.to_digit(10).map(|d| SUP[d as usize]))
            .collect();
        format!("10{digits}")
    } else {
        tick(v)
    }
}

fn mesh<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    x_desc: &str,
    y_desc: &str,
    tick_px: u32,
    x_labels: usize,
) -> DrawResult<(), DB> {
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .axis_desc_style(font(DESC_PX))
        .label_style(font(tick_px))
        .bold_line_style(GRID.stroke_width(1))
        .light_line_style(WHITE.mix(0.0))
        .x_labels(x_labels)
        .y_labels(8)
        .x_label_formatter(&tick)
        .y_label_formatter(&tick)
        .draw()
}

/// `pts` as a line, without the parts outside [lo, hi] in y (plotters does not clip).
fn clipped_line<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    pts: &[(f64, f64)],
    (lo, hi): (f64, f64),
    style: ShapeStyle,
) -> DrawResult<(), DB> {
    for seg in data::clip_to_band(pts, lo, hi) {
        chart.draw_series(std::iter::once(PathElement::new(seg, style)))?;
    }
    Ok(())
}

/// A horizontal dashed bound (r₁, r₂, r_d) across the chart with its name at the right end.
fn bound<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    y: f64,
    x: (f64, f64),
    name: &str,
    color: RGBColor,
    width: u32,
) -> DrawResult<(), DB> {
    chart.draw_series(DashedLineSeries::new(
        vec![(x.0, y), (x.1, y)],
        12,
        7,
        color.stroke_width(width),
    ))?;
    chart.draw_series(std::iter::once(
        EmptyElement::at((x.1, y))
            + Text::new(
                name.to_string(),
                (-6, -5),
                font(LEGEND_PX)
                    .color(&color)
                    .pos(Pos::new(HPos::Right, VPos::Bottom)),
            ),
    ))?;
    Ok(())
}

/// Vertical dashed lines at the faults, labelled with target and action; labels go on three
/// staggered rows at the top so that faults a few seconds apart stay readable.
fn fault_markers<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    markers: &[data::FaultMarker],
    x: (f64, f64),
    y: (f64, f64),
) -> DrawResult<(), DB> {
    let plot_w = chart.plotting_area().dim_in_pixel().0 as f64;
    for (k, m) in markers.iter().enumerate() {
        if m.t < x.0 || m.t > x.1 {
            continue;
        }
        chart.draw_series(DashedLineSeries::new(
            vec![(m.t, y.0), (m.t, y.1)],
            6,
            5,
            FAULT.stroke_width(2),
        ))?;
        let (tw, _) = chart
            .plotting_area()
            .estimate_text_size(&m.label, &font(LEGEND_PX - 2))?;
        let px = (m.t - x.0) / (x.1 - x.0) * plot_w;
        let (tw, th) = (tw as i32, LEGEND_PX as i32);
        let top = 6 + (k % 3) as i32 * (th + 6);
        // Right of the line, unless that would run past the plot's right edge; on a white
        // patch, so that the lines under it do not hide it.
        let left = if px + 6.0 + f64::from(tw) > plot_w {
            -6 - tw
        } else {
            6
        };
        chart.draw_series(std::iter::once(
            EmptyElement::at((m.t, y.1))
                + Rectangle::new(
                    [(left - 3, top - 2), (left + tw + 3, top + th + 2)],
                    WHITE.mix(0.85).filled(),
                )
                + Text::new(
                    m.label.clone(),
                    (left, top),
                    font(LEGEND_PX - 2)
                        .color(&FAULT)
                        .pos(Pos::new(HPos::Left, VPos::Top)),
                ),
        ))?;
    }
    Ok(())
}

/// Markers for the time axes: faults closer than 1 % of the run share one label.
fn markers_of(d: &RunData) -> Vec<data::FaultMarker> {
    data::fault_markers(&d.faults, d.scenario.duration * 0.01)
}

fn fault_entry(d: &RunData) -> Option<Entry> {
    (!d.faults.is_empty()).then(|| entry(Mark::Dashed(FAULT.to_rgba(), 2), "fault (target action)"))
}

fn x_time(d: &RunData) -> (f64, f64) {
    let t1 = d
        .trajectory
        .steps
        .last()
        .and_then(|s| s.first())
        .map_or(d.scenario.duration, |r| r.t);
    (0.0, t1.max(1e-3))
}

/// One line per run of equal status: the follower's colour while it runs, grey while down.
fn status_lines<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    samples: &[Sample],
    (up, down): (ShapeStyle, ShapeStyle),
    y: (f64, f64),
    buckets: usize,
) -> DrawResult<(), DB> {
    for (is_down, pts) in data::runs_by_status(samples) {
        let pts = data::min_max_decimate(&pts, buckets);
        clipped_line(chart, &pts, y, if is_down { down } else { up })?;
    }
    Ok(())
}

fn any_down(series: &[Vec<Sample>]) -> bool {
    series.iter().flatten().any(|s| s.down)
}

// ---------------------------------------------------------------------------------------------
// Figs. 5 and 9: the leader's trajectory and the curve.

fn curve_name(d: &RunData) -> String {
    match d.scenario.curve {
        common::control::CurveSpec::Circle { center, radius } => format!(
            "circle, centre ({:.0}, {:.0}) cm, radius {:.0} cm",
            center[0], center[1], radius
        ),
        common::control::CurveSpec::Ellipse { center, semi_axes } => format!(
            "ellipse, centre ({:.0}, {:.0}) cm, semi-axes {:.0} × {:.0} cm",
            center[0], center[1], semi_axes[0], semi_axes[1]
        ),
    }
}

fn leader_points(d: &RunData) -> Vec<(f64, f64)> {
    d.trajectory
        .steps
        .iter()
        .filter_map(|s| s.first())
        .map(|r| (r.q[0], r.q[1]))
        .collect()
}

fn bbox(points: impl Iterator<Item = (f64, f64)>, pad: f64) -> ((f64, f64), (f64, f64)) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in points.filter(|p| p.0.is_finite() && p.1.is_finite()) {
        (x0, x1, y0, y1) = (x0.min(x), x1.max(x), y0.min(y), y1.max(y));
    }
    if x0 > x1 {
        return ((-1.0, 1.0), (-1.0, 1.0));
    }
    let p = pad * (x1 - x0).max(y1 - y0).max(1.0);
    ((x0 - p, x1 + p), (y0 - p, y1 + p))
}

fn leader_trajectory<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    d: &RunData,
) -> DrawResult<(), DB> {
    let s = &d.scenario;
    let c = s.curve.center();
    let turning = data::turning(
        &d.trajectory,
        [c.x, c.y],
        s.settle_after.min(x_time(d).1 / 2.0),
    );
    let area = titled(
        root,
        "Leader trajectory and the desired curve (cf. paper Fig. 5 / Fig. 9)",
        &format!(
            "{}: {}; speed on the curve ω_ℓ/b_ℓ = {:.2} cm/s; {:.0} s{}",
            s.name,
            curve_name(d),
            s.leader.omega.abs() / s.leader.b,
            x_time(d).1,
            turning.map_or(String::new(), |t| format!("; circulates {t}")),
        ),
    )?;
    let path = leader_points(d);
    let end_t = x_time(d).1;
    let entries = vec![
        entry(Mark::Dashed(CURVE.to_rgba(), 2), "desired curve C"),
        entry(Mark::Line(LEADER.to_rgba(), 2), "leader trajectory"),
        entry(Mark::Star(LEADER.to_rgba()), "start"),
        entry(
            Mark::Dot(LEADER.to_rgba()),
            format!("leader at t = {end_t:.0} s"),
        ),
    ];
    let (area, _) = with_legend(&area, &entries)?;
    let frame = Frame {
        margin: (10, 6, 10, 30),
        x_labels: 62,
        y_labels: 90,
    };
    let curve = data::curve_points(&s.curve, 360);
    let (x, y) = bbox(curve.iter().chain(path.iter()).copied(), 0.06);
    let (x, y) = data::equal_aspect(x, y, frame.plot_px(&area));
    let mut chart = frame.build(&area, x, y)?;
    mesh(&mut chart, "x [cm]", "y [cm]", TICK_PX, 10)?;
    // The path first, the curve over it: once the leader is on the curve the red shows through
    // the dashes, instead of the path hiding the curve.
    chart.draw_series(std::iter::once(PathElement::new(
        decimate_xy(&path, 4000),
        LEADER.stroke_width(3),
    )))?;
    chart.draw_series(DashedLineSeries::new(curve, 12, 8, CURVE.stroke_width(2)))?;
    if let (Some(&first), Some(&last)) = (path.first(), path.last()) {
        chart.draw_series(std::iter::once(
            EmptyElement::at(first) + Polygon::new(star((0, 0), 14.0), LEADER.filled()),
        ))?;
        chart.draw_series(std::iter::once(Circle::new(last, 8, LEADER.filled())))?;
    }
    Ok(())
}

/// A path in the plane, thinned to at most about `max` points by taking every k-th (the leader's
/// path is smooth at the logging interval, so nothing visible is lost).
fn decimate_xy(pts: &[(f64, f64)], max: usize) -> Vec<(f64, f64)> {
    let step = pts.len().div_ceil(max.max(1)).max(1);
    let mut out: Vec<(f64, f64)> = pts.iter().step_by(step).copied().collect();
    if let Some(&last) = pts.last() {
        if out.last() != Some(&last) {
            out.push(last);
        }
    }
    out
}

// ---------------------------------------------------------------------------------------------
// Figs. 6 and 10: snapshots of the fleet with the ring around the leader.

/// Seconds of each follower's recent path drawn behind it in a snapshot, to show which way it
/// circulates: about the time the fastest follower takes at its designed speed |ω_fi|/b_fi
/// (Remark 2) to go once round the ring's middle circle, between 1 s and 30 s.
fn trail_seconds(s: &common::scenario::Scenario) -> f64 {
    let speed = s
        .followers
        .iter()
        .map(|f| f.gains.omega.abs() / f.gains.b.max(1e-9))
        .fold(0.0, f64::max);
    let lap = std::f64::consts::PI * (s.ring.r_outer + s.ring.r_inner);
    if speed > 0.0 {
        (lap / speed).clamp(1.0, 30.0).round()
    } else {
        5.0
    }
}

fn fleet_snapshots<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    d: &RunData,
) -> DrawResult<(), DB> {
    let s = &d.scenario;
    let (r_in, r_out) = (s.ring.r_inner, s.ring.r_outer);
    let trail_s = trail_seconds(s);
    let area = titled(
        root,
        "Snapshots of the fleet with the ring around the leader (cf. paper Fig. 6 / Fig. 10)",
        &format!(
            "{}: {} followers; ring r₂ = {r_in:.0} cm ≤ ρ ≤ r₁ = {r_out:.0} cm around the leader; \
             tails: last {trail_s:.0} s",
            s.name,
            s.follower_count()
        ),
    )?;
    let steps = &d.trajectory.steps;
    let times: Vec<f64> = steps
        .iter()
        .map(|st| st.first().map_or(0.0, |r| r.t))
        .collect();
    let shots = data::snapshot_steps(&times);
    let (area, _) = with_legend(&area, &snapshot_entries(d))?;
    let cols = if shots.len() <= 4 { 2 } else { 3 };
    let rows = shots.len().div_ceil(cols).max(1);
    let panels = area.split_evenly((rows, cols));
    let curve = data::curve_points(&s.curve, 360);
    let view = Snapshots {
        steps,
        extent: snapshot_extent(&curve, steps, &shots, r_out),
        curve,
        times,
        leader_path: leader_points(d),
        trail_s,
        ring: (r_in, r_out),
    };
    for (panel, &k) in panels.iter().zip(&shots) {
        view.panel(panel, k)?;
    }
    Ok(())
}

fn snapshot_entries(d: &RunData) -> Vec<Entry> {
    let n = d.trajectory.robots().saturating_sub(1);
    let mut entries = vec![
        entry(Mark::Dot(LEADER.to_rgba()), "leader (its path so far)"),
        entry(Mark::Dashed(RING.to_rgba(), 2), "ring r₂, r₁"),
        entry(Mark::Dashed(CURVE.to_rgba(), 1), "curve C"),
    ];
    entries.extend(
        follower_labels(n)
            .into_iter()
            .map(|(i, label)| entry(Mark::Dot(follower_color(i).to_rgba()), label)),
    );
    let steps = &d.trajectory.steps;
    if steps.iter().flatten().any(|r| r.status & PROCESS_DOWN != 0) {
        entries.push(entry(Mark::Dot(DOWN.to_rgba()), "process down"));
    }
    entries
}

/// One range for every panel: the curve and wherever any robot or ring went in them.
fn snapshot_extent(
    curve: &[(f64, f64)],
    steps: &[Vec<Row>],
    shots: &[usize],
    r_out: f64,
) -> Vec<(f64, f64)> {
    let mut extent: Vec<(f64, f64)> = curve.to_vec();
    for &k in shots {
        for r in &steps[k] {
            extent.push((r.q[0], r.q[1]));
        }
        if let Some(l) = steps[k].first() {
            extent.extend([
                (l.q[0] - r_out, l.q[1] - r_out),
                (l.q[0] + r_out, l.q[1] + r_out),
            ]);
        }
    }
    extent
}

/// What every snapshot panel is drawn from.
struct Snapshots<'a> {
    steps: &'a [Vec<Row>],
    /// The time of each logged step.
    times: Vec<f64>,
    curve: Vec<(f64, f64)>,
    /// Points every panel's range must hold.
    extent: Vec<(f64, f64)>,
    leader_path: Vec<(f64, f64)>,
    trail_s: f64,
    /// r₂ and r₁.
    ring: (f64, f64),
}

impl Snapshots<'_> {
    const FRAME: Frame = Frame {
        margin: (4, 4, 6, 14),
        x_labels: 46,
        y_labels: 72,
    };

    /// The fleet at logged step `k`, over the curve, the leader's path so far and the ring
    /// around the leader.
    fn panel<DB: DrawingBackend>(&self, area: &Area<DB>, k: usize) -> DrawResult<(), DB> {
        let panel = area.titled(&format!("t = {:.1} s", self.times[k]), font(DESC_PX))?;
        let (x, y) = bbox(self.extent.iter().copied(), 0.04);
        let (x, y) = data::equal_aspect(x, y, Self::FRAME.plot_px(&panel));
        let mut chart = Self::FRAME.build(&panel, x, y)?;
        mesh(&mut chart, "x [cm]", "y [cm]", TICK_PX - 3, 5)?;
        chart.draw_series(DashedLineSeries::new(
            self.curve.clone(),
            8,
            7,
            CURVE.mix(0.45).stroke_width(1),
        ))?;
        let path = &self.leader_path;
        chart.draw_series(std::iter::once(PathElement::new(
            decimate_xy(&path[..=k.min(path.len().saturating_sub(1))], 1500),
            LEADER.mix(0.8).stroke_width(2),
        )))?;
        let Some(leader) = self.steps[k].first() else {
            return Ok(());
        };
        for r in [self.ring.0, self.ring.1] {
            chart.draw_series(DashedLineSeries::new(
                data::circle_points(leader.q, (r, r), 120),
                9,
                6,
                RING.stroke_width(2),
            ))?;
        }
        self.followers(&mut chart, k)?;
        chart.draw_series(std::iter::once(Circle::new(
            (leader.q[0], leader.q[1]),
            8,
            LEADER.filled(),
        )))?;
        Ok(())
    }

    /// Each follower's trail, then every follower over all the trails; grey while down.
    fn followers<DB: DrawingBackend>(
        &self,
        chart: &mut Chart<'_, DB>,
        k: usize,
    ) -> DrawResult<(), DB> {
        let st = &self.steps[k];
        let from = self
            .times
            .partition_point(|&tt| tt < self.times[k] - self.trail_s);
        for i in 1..st.len() {
            let trail: Vec<(f64, f64)> = self.steps[from..=k]
                .iter()
                .filter_map(|s| s.get(i))
                .map(|r| (r.q[0], r.q[1]))
                .collect();
            chart.draw_series(std::iter::once(PathElement::new(
                trail,
                follower_color(i).mix(0.7).stroke_width(2),
            )))?;
        }
        for (i, r) in st.iter().enumerate().skip(1) {
            let down = r.status & PROCESS_DOWN != 0;
            let c = if down { DOWN } else { follower_color(i) };
            chart.draw_series(std::iter::once(Circle::new(
                (r.q[0], r.q[1]),
                7,
                c.filled(),
            )))?;
            chart.draw_series(std::iter::once(Circle::new(
                (r.q[0], r.q[1]),
                7,
                BLACK.mix(0.6).stroke_width(1),
            )))?;
        }
        Ok(())
    }
}

use common::messages::status::PROCESS_DOWN;

// ---------------------------------------------------------------------------------------------
// Figs. 7 and 11: each follower's distance to the leader, with r₁ and r₂.

fn follower_distance<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    d: &RunData,
) -> DrawResult<(), DB> {
    let s = &d.scenario;
    let (r_in, r_out) = (s.ring.r_inner, s.ring.r_outer);
    let rho = data::follower_distances(&d.trajectory);
    let peak = rho
        .iter()
        .flatten()
        .filter(|p| !p.down)
        .map(|p| p.value)
        .fold(0.0, f64::max);
    // Everything of the living followers, but a braked robot left behind by the leader would
    // squash the ring into a sliver: cut at four times r₁.
    let cap = 4.0 * r_out;
    let y = (0.0, (peak * 1.05).clamp(1.3 * r_out, cap));
    let clipped = rho.iter().flatten().any(|p| p.value > y.1);
    let area = titled(
        root,
        "Distance of each follower to the leader (cf. paper Fig. 7 / Fig. 11)",
        &format!(
            "{}: ρᵢ = ‖qᵢ − q_ℓ‖; ring r₂ = {r_in:.0} cm ≤ ρ ≤ r₁ = {r_out:.0} cm{}",
            s.name,
            if clipped {
                format!("; cut at {:.0} cm", y.1)
            } else {
                String::new()
            }
        ),
    )?;
    let mut entries: Vec<Entry> = follower_labels(rho.len())
        .into_iter()
        .map(|(i, label)| entry(Mark::Line(follower_color(i).to_rgba(), 3), label))
        .collect();
    if any_down(&rho) {
        entries.push(entry(Mark::Line(DOWN.to_rgba(), 2), "process down"));
    }
    entries.push(entry(Mark::Dashed(RING.to_rgba(), 2), "r₁, r₂"));
    entries.extend(fault_entry(d));
    let (area, _) = with_legend(&area, &entries)?;
    let x = x_time(d);
    let mut chart = Frame::TIME.build(&area, x, y)?;
    mesh(&mut chart, "t [s]", "ρ [cm]", TICK_PX, 12)?;
    let buckets = Frame::TIME.plot_px(&area).0 as usize;
    for (i, series) in rho.iter().enumerate() {
        status_lines(
            &mut chart,
            series,
            (follower_color(i + 1).stroke_width(2), DOWN.stroke_width(2)),
            y,
            buckets,
        )?;
    }
    bound(&mut chart, r_out, x, "r₁", RING, 2)?;
    bound(&mut chart, r_in, x, "r₂", RING, 2)?;
    fault_markers(&mut chart, &markers_of(d), x, y)?;
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Figs. 8 and 12: the distance of every follower pair, with r_d.

fn pairwise_distance<DB: DrawingBackend>(
    root: &DrawingArea<DB, Shift>,
    d: &RunData,
) -> DrawResult<(), DB> {
    let s = &d.scenario;
    let (r_d, big_r_d) = (s.barrier.safe_distance, s.barrier.sensing_range);
    let pairs = data::pairwise_distances(&d.trajectory);
    let min = data::min_over_pairs(&pairs);
    // Once settled no two followers in the ring are further apart than its diameter 2 r₁: cut
    // a little above it so that r_d keeps a legible share of the height.
    let top = 2.2 * s.ring.r_outer;
    let y = (0.0, top.max(3.0 * big_r_d));
    let area = titled(
        root,
        "Distances between every pair of followers (cf. paper Fig. 8 / Fig. 12)",
        &pairwise_subtitle(d, &pairs, &min, y.1),
    )?;
    let few = pairs.len() <= 6;
    let (area, _) = with_legend(&area, &pairwise_entries(d, &pairs, few))?;
    let x = x_time(d);
    let mut chart = Frame::TIME.build(&area, x, y)?;
    mesh(&mut chart, "t [s]", "‖qᵢ − qⱼ‖ [cm]", TICK_PX, 12)?;
    let buckets = Frame::TIME.plot_px(&area).0 as usize;
    let min_pts = data::min_max_decimate(&min, buckets);
    pair_lines(&mut chart, &pairs, &min_pts, few, y, buckets)?;
    chart.draw_series(DashedLineSeries::new(
        vec![(x.0, big_r_d), (x.1, big_r_d)],
        5,
        5,
        FAULT.mix(0.6).stroke_width(1),
    ))?;
    bound(&mut chart, r_d, x, "r_d", RING, 3)?;
    fault_markers(&mut chart, &markers_of(d), x, y)?;
    Ok(())
}

type Pairs = [((usize, usize), Vec<Sample>)];

/// The scenario, the bounds, the closest approach and the steps below r_d.
fn pairwise_subtitle(d: &RunData, pairs: &Pairs, min: &[(f64, f64)], y_top: f64) -> String {
    let s = &d.scenario;
    let (r_d, big_r_d) = (s.barrier.safe_distance, s.barrier.sensing_range);
    let clipped = pairs.iter().flat_map(|p| &p.1).any(|p| p.value > y_top);
    let below = min.iter().filter(|p| p.1 < r_d).count();
    let closest = min.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    format!(
        "{}: {} pairs; r_d = {r_d:.0} cm (safe distance), R_d = {big_r_d:.0} cm (sensing \
         range); closest {}; {below} logged steps below r_d{}",
        s.name,
        pairs.len(),
        if closest.is_finite() {
            format!("{closest:.2} cm")
        } else {
            "-".into()
        },
        if clipped {
            format!("; cut at {y_top:.0} cm")
        } else {
            String::new()
        }
    )
}

/// With `few` pairs one entry per pair, else one for all of them.
fn pairwise_entries(d: &RunData, pairs: &Pairs, few: bool) -> Vec<Entry> {
    let mut entries: Vec<Entry> = if few {
        pairs
            .iter()
            .enumerate()
            .map(|(k, ((i, j), _))| {
                entry(
                    Mark::Line(pair_color(k).to_rgba(), 3),
                    format!("followers {i} and {j}"),
                )
            })
            .collect()
    } else {
        vec![entry(
            Mark::Line(FOLLOWERS[0].mix(0.6), 2),
            "each pair (i, j)",
        )]
    };
    entries.push(if few {
        entry(Mark::Line(BLACK.mix(0.3), 7), "minimum over pairs")
    } else {
        entry(Mark::Line(BLACK.to_rgba(), 2), "minimum over pairs")
    });
    if pairs.iter().flat_map(|p| &p.1).any(|s| s.down) {
        let w = if few { 2 } else { 1 };
        entries.push(entry(Mark::Line(DOWN.to_rgba(), w), "a process down"));
    }
    entries.push(entry(Mark::Dashed(RING.to_rgba(), 3), "r_d"));
    entries.push(entry(Mark::Dashed(FAULT.mix(0.6), 1), "R_d"));
    entries.extend(fault_entry(d));
    entries
}

fn pair_color(k: usize) -> RGBColor {
    follower_color(k + 1)
}

/// Every pair's line and the minimum over them.
fn pair_lines<DB: DrawingBackend>(
    chart: &mut Chart<'_, DB>,
    pairs: &Pairs,
    min_pts: &[(f64, f64)],
    few: bool,
    y: (f64, f64),
    buckets: usize,
) -> DrawResult<(), DB> {
    // With few pairs the minimum is one of them: drawn first and wide, it shows which
    // without hiding that pair's colour.
    if few {
        clipped_line(chart, min_pts, y, BLACK.mix(0.3).stroke_width(7))?;
    }
    for (k, (_, series)) in pairs.iter().enumerate() {
        let style = if few {
            (pair_color(k).stroke_width(2), DOWN.stroke_width(2))
        } else {
            // Dozens of pairs cannot be told apart by colour: one faint colour shows their
            // envelope, and the minimum over them is drawn bold on top.
            (
                FOLLOWERS[0].mix(0.35).stroke_width(1),
                DOWN.mix(0.6).stroke_width(1),
            )
        };
        status_lines(chart, series, style, y, buckets)?;
    }
    if !few {
        clipped_line(chart, min_pts, y, BLACK.stroke_width(2))?;
    }
    Ok(())
}

// ---------------------------------------------------------------------------------------------
// Latency histograms, one panel per hop.

fn fmt_us(v: f64) -> String {
    if v >= 10_000.0 {
        format!("{:.1} ms", v / 1000.0)
    } else if v >= 1000.0 {
        format!("{:.2} ms", v / 1000.0)
    } else if v >= 10.0 {
        format!("{v:.0} µs")
    } else {
        format!("{v:.1} µs")
    }
}

fn hop_title(hop: &str) -> String {
    hop.replace("_to_", " → ").replace('_', " ")
}

fn latency<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, d: &RunData) -> DrawResult<(), DB> {
    let s = &d.scenario;
    let area = titled(
        root,
        "Per-hop latency: publish stamp to receipt, CLOCK_MONOTONIC",
        &format!(
            "{}: {} clock, camera {} Hz; 10 bins per decade; share of the hop's messages per bin",
            s.name,
            s.clock.as_str(),
            s.tracker.rate_hz
        ),
    )?;
    let entries = vec![
        entry(Mark::Bar(BAR.to_rgba()), "messages per bin"),
        entry(Mark::Dashed(P50.to_rgba(), 3), "p50"),
        entry(Mark::Dashed(P99.to_rgba(), 3), "p99"),
    ];
    let (area, _) = with_legend(&area, &entries)?;
    let panels = area.split_evenly((2, 3));
    let x = latency_range(d);
    for (panel, hop) in panels.iter().zip(HOPS) {
        hop_panel(panel, hop, d.latency.get(hop).filter(|h| !h.is_empty()), x)?;
    }
    // The sixth panel: the summary's numbers, as in `summary.json` → `latency`.
    if let Some(panel) = panels.get(HOPS.len()) {
        let panel = panel.titled("percentiles [µs]", font(DESC_PX))?;
        latency_table(&panel, d)?;
    }
    Ok(())
}

/// One µs axis for every hop, whole decades around everything recorded, so panels compare.
fn latency_range(d: &RunData) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for h in d.latency.values().filter(|h| !h.is_empty()) {
        lo = lo.min((h.min().max(1) as f64 / 1000.0).max(0.1));
        hi = hi.max(h.max() as f64 / 1000.0);
    }
    if lo.is_finite() && hi > 0.0 {
        (
            10f64.powf(lo.log10().floor()),
            10f64.powf(hi.log10().ceil().max(lo.log10().floor() + 1.0)),
        )
    } else {
        (1.0, 1000.0)
    }
}

/// One hop's histogram in log bins over `x` µs, with p50 and p99, or a note that it has none.
fn hop_panel<DB: DrawingBackend>(
    panel: &Area<DB>,
    hop: &str,
    h: Option<&Histogram<u64>>,
    x: (f64, f64),
) -> DrawResult<(), DB> {
    let count = h.map_or(0, |h| h.len());
    let panel = panel.titled(&format!("{} (n = {count})", hop_title(hop)), font(DESC_PX))?;
    let Some(h) = h else {
        return panel.draw(&Text::new(
            "no messages recorded",
            (40, 60),
            font(DESC_PX).color(&FAULT),
        ));
    };
    let bins = data::log_bins(h, 10);
    let total = h.len().max(1) as f64;
    let peak = bins.iter().map(|b| b.count).max().unwrap_or(1) as f64 / total * 100.0;
    let y = (0.0, (peak * 1.15).max(1.0));
    let mut chart = ChartBuilder::on(&panel)
        .margin_top(6)
        .margin_bottom(10)
        .margin_left(10)
        .margin_right(24)
        .x_label_area_size(56)
        .y_label_area_size(80)
        .build_cartesian_2d((x.0..x.1).log_scale(), y.0..y.1)?;
    chart
        .configure_mesh()
        .x_desc("latency [µs]")
        .y_desc("messages [%]")
        .axis_desc_style(font(DESC_PX - 2))
        .label_style(font(TICK_PX - 2))
        .bold_line_style(GRID.stroke_width(1))
        .light_line_style(WHITE.mix(0.0))
        .x_label_formatter(&tick_pow10)
        .y_label_formatter(&tick)
        .y_labels(6)
        .draw()?;
    chart.draw_series(bins.iter().map(|b| {
        Rectangle::new(
            [
                (b.lo_us.max(x.0), 0.0),
                (b.hi_us.min(x.1), b.count as f64 / total * 100.0),
            ],
            BAR.mix(0.85).filled(),
        )
    }))?;
    let q = common::latency::Percentiles::of(h);
    for (v, c) in [(q.p50_us, P50), (q.p99_us, P99)] {
        let v = v.clamp(x.0, x.1);
        chart.draw_series(DashedLineSeries::new(
            vec![(v, y.0), (v, y.1)],
            8,
            5,
            c.stroke_width(3),
        ))?;
    }
    percentile_note(&mut chart, &q, x, y)
}

type LogChart<'a, DB> = ChartContext<'a, DB, Cartesian2d<LogCoord<f64>, RangedCoordf64>>;

/// p50, p99 and max in a top corner: the right one unless the bulk of the messages sits there.
fn percentile_note<DB: DrawingBackend>(
    chart: &mut LogChart<'_, DB>,
    q: &common::latency::Percentiles,
    x: (f64, f64),
    y: (f64, f64),
) -> DrawResult<(), DB> {
    let note = [
        format!("p50 {}", fmt_us(q.p50_us)),
        format!("p99 {}", fmt_us(q.p99_us)),
        format!("max {}", fmt_us(q.max_us)),
    ];
    let right = q.p50_us.log10() < (x.0.log10() + x.1.log10()) / 2.0;
    let (ax, hp, dx) = if right {
        (x.1, HPos::Right, -8)
    } else {
        (x.0, HPos::Left, 8)
    };
    for (k, line) in note.iter().enumerate() {
        chart.draw_series(std::iter::once(
            EmptyElement::at((ax, y.1))
                + Text::new(
                    line.clone(),
                    (dx, 6 + k as i32 * (LEGEND_PX as i32 + 3)),
                    font(LEGEND_PX).pos(Pos::new(hp, VPos::Top)),
                ),
        ))?;
    }
    Ok(())
}

/// Hop names left-aligned, numbers right-aligned, each column as wide as its widest cell; the
/// font shrinks until the table fits the panel (a busy host's tails reach six digits).
fn latency_table<DB: DrawingBackend>(panel: &Area<DB>, d: &RunData) -> DrawResult<(), DB> {
    let mut rows: Vec<Vec<String>> = vec![["hop", "p50", "p90", "p99", "p99.9", "max"]
        .iter()
        .map(|c| c.to_string())
        .collect()];
    for hop in HOPS {
        let mut row = vec![hop_title(hop)];
        match d.latency.get(hop).filter(|h| !h.is_empty()) {
            Some(h) => {
                let q = common::latency::Percentiles::of(h);
                row.extend(
                    [q.p50_us, q.p90_us, q.p99_us, q.p999_us, q.max_us]
                        .iter()
                        .map(|v| format!("{v:.0}")),
                );
            }
            None => row.extend(std::iter::repeat_n("-".to_string(), 5)),
        }
        rows.push(row);
    }
    let (w, _) = panel.dim_in_pixel();
    let (margin, gap) = (14, 18);
    let mut px = LEGEND_PX;
    let widths = loop {
        let mut widths = [0i32; 6];
        for row in &rows {
            for (k, cell) in row.iter().enumerate() {
                let (cw, _) = panel.estimate_text_size(cell, &font(px))?;
                widths[k] = widths[k].max(cw as i32);
            }
        }
        let total = widths.iter().sum::<i32>() + 5 * gap + 2 * margin;
        if total <= w as i32 || px <= 11 {
            break widths;
        }
        px -= 1;
    };
    let row_h = px as i32 + 12;
    for (r, row) in rows.iter().enumerate() {
        let y = 14 + r as i32 * row_h;
        let mut x = margin;
        for (k, cell) in row.iter().enumerate() {
            let (at, h) = if k == 0 {
                (x, HPos::Left)
            } else {
                (x + widths[k], HPos::Right)
            };
            panel.draw(&Text::new(
                cell.clone(),
                (at, y),
                font(px).pos(Pos::new(h, VPos::Top)),
            ))?;
            x += widths[k] + gap;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn large_fleets_get_one_legend_entry_per_colour() {
        let few = follower_labels(3);
        assert_eq!(few.len(), 3);
        assert_eq!(few[2], (3, "follower 3".to_string()));
        let ten = follower_labels(10);
        assert_eq!(ten.len(), FOLLOWERS.len());
        assert_eq!(ten[0].1, "followers 1, 9");
        assert_eq!(ten[7].1, "followers 8");
        let many = follower_labels(100);
        assert_eq!(many.len(), FOLLOWERS.len());
        assert_eq!(many[0].1, "followers 1, 9, …");
    }

    #[test]
    fn tick_labels_are_short() {
        assert_eq!(tick(&150.0), "150");
        assert_eq!(tick(&2.5), "2.5");
        assert_eq!(tick(&-0.0), "0");
        assert_eq!(tick(&0.30000000000000004), "0.3");
        assert_eq!(tick_pow10(&1000.0), "1000");
        assert_eq!(tick_pow10(&100_000.0), "10⁵");
        assert_eq!(tick_pow10(&20_000.0), "20000");
    }

    #[test]
    fn trails_last_about_one_lap_of_the_fastest_follower() {
        let s = common::scenario::Scenario::parse(
            "[followers]\ncount = 2\nb = [2.0, 4.0]\nomega = 100.0\n[region]\nr_outer = 60.0\nr_inner = 20.0\n",
            std::path::Path::new("t.toml"),
            &common::scenario::Overrides::default(),
        )
        .expect("scenario");
        // 50 cm/s round a circle of radius 40 cm: 5.03 s.
        assert_eq!(trail_seconds(&s), 5.0);
    }

    #[test]
    fn followers_get_distinct_colours() {
        let c: Vec<RGBColor> = (1..=8).map(follower_color).collect();
        for (k, a) in c.iter().enumerate() {
            assert!(c[k + 1..].iter().all(|b| b != a));
            assert!(*a != LEADER && *a != DOWN);
        }
        assert!(follower_color(9) == follower_color(1));
    }
}
