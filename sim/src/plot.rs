//! PNG figures of one run, analogues of the paper's Figs. 4–9 (Kaddissi et al. 2011).
//!
//! Owns the drawing only: it reads logged [`Sample`]s and writes PNG files with plotters'
//! bitmap backend and an embedded DejaVu Sans font (no system library). It computes no metric
//! (see `report`) and runs nothing.
//!
//! # Figures
//! [`FigureSet::Adaptive`] (what [`write_figures`] writes):
//! * `fig4_position.png` — desired x1d and actual x1 \[rad\] (paper Fig. 4, top): the whole run,
//!   and below it a zoom on [ts − 0.25, ts + 0.75] s around the load step (on the first second
//!   when there is no step).
//! * `fig5_error.png` — tracking error e1 = x1 − x1d \[rad\] (paper Fig. 4, bottom): whole run +
//!   the same zoom.
//! * `fig6_control.png` — valve command u sent to the plant and the law's u before limits \[V\]
//!   (paper Fig. 5): whole run + zoom. When |u| comes within half of the limit, the ±u_limit lines
//!   are drawn and the axis is held to ±1.5·u_limit (the law's excursions beyond are clipped).
//! * `fig7_estimates.png` — one panel per parameter (3 × 2): estimate θ̂ and truth θ (paper
//!   Figs. 6–7 show wa, wb, wc; the paper omits pa, pb, pc as "very similar"). The y axis fits the
//!   data but is held to [min θ − max|θ|, max θ + max|θ|], so an early excursion does not flatten
//!   the rest.
//! * `fig7b_estimates_ratio.png` — all six θ̂/θ on one axis with the ±band (5 %) lines:
//!   convergence at a glance (y held to [−1, 3]).
//!
//! Neither estimate figure is written for a model that estimates no parameter.
//!
//! [`FigureSet::NonAdaptive`] (what [`write_non_adaptive_figures`] writes; the estimates are
//! frozen, so there is no estimate figure):
//! * `fig8_position.png` — x1d and x1 (top) and e1 (bottom) over the whole run (paper Fig. 8).
//! * `fig9_control.png` — u and u_law, whole run + zoom (paper Fig. 9).
//!
//! On whole-run views of e1 and u of runs longer than 2 s the y axis is fitted to t ≥ t0 + 1 s
//! (after the initial transient, as in the report's RMS window), so the transient is drawn
//! clipped. Any panel where some value lies beyond its axis says "clipped to view" in its title.
//!
//! Each figure has one title (with the run name), one legend strip under it shared by its panels,
//! and the load step, when given, as a dashed red vertical line. File names do not contain the
//! run name: write each run into its own directory. Long series are decimated to the min and max
//! of equal runs of samples ([`decimate`]), which keeps peaks and chatter envelopes while drawing
//! at most `max_points` points per line; a 20 000-sample run draws in about 50 ms per figure in
//! release. Wide lines are drawn as 1-px lines with a plus-shaped brush (plotters' polygonised
//! wide strokes come out jagged on dense data).

use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::record::{Layout, Sample};

/// Which figures to draw.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FigureSet {
    /// Figs. 4–7 analogues (adaptive controller).
    Adaptive,
    /// Figs. 8–9 analogues (non-adaptive controller: frozen estimates).
    NonAdaptive,
}

/// Size and decimation of the figures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FigureOptions {
    /// Width \[px\].
    pub width: u32,
    /// Height \[px\].
    pub height: u32,
    /// Most points drawn per line (after min/max decimation).
    pub max_points: usize,
    /// Valve command limit drawn on the control figure \[V\].
    pub u_limit: f64,
    /// Convergence band drawn on the ratio figure (0.05 = ±5 %).
    pub band: f64,
}

impl Default for FigureOptions {
    fn default() -> Self {
        Self { width: 1200, height: 800, max_points: 4000, u_limit: 10.0, band: 0.05 }
    }
}

/// Why a figure could not be written.
#[derive(Debug)]
pub enum PlotError {
    /// The embedded font could not be registered.
    Font,
    /// No samples (or no sample with a finite time) to draw.
    NoData,
    /// Bad figure options.
    BadOptions(String),
    /// The output directory could not be created.
    Io { path: PathBuf, message: String },
    /// Drawing or encoding the PNG failed.
    Draw { path: PathBuf, message: String },
}

impl fmt::Display for PlotError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Font => write!(f, "the embedded DejaVu Sans font could not be registered"),
            Self::NoData => write!(f, "no samples with a finite time to plot"),
            Self::BadOptions(m) => write!(f, "figure options: {m}"),
            Self::Io { path, message } => write!(f, "{}: {message}", path.display()),
            Self::Draw { path, message } => {
                write!(f, "{}: drawing failed: {message}", path.display())
            }
        }
    }
}

impl std::error::Error for PlotError {}

const FONT: &str = "sans-serif";

/// Registers DejaVu Sans as plotters' "sans-serif" family (once per process). Public so that
/// other plotters users in the process (criterion's report charts) find a font too.
pub fn ensure_font() -> Result<(), PlotError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, dejavu::sans::regular()).is_ok()
            && plotters::style::register_font(FONT, FontStyle::Bold, dejavu::sans::bold()).is_ok()
    });
    if ok { Ok(()) } else { Err(PlotError::Font) }
}

/// Reduces `points` (in time order) to at most about `max_points`: the points are cut into
/// `max_points / 2` equal runs and each run keeps its minimum and maximum y (in time order).
/// Non-finite points are dropped. Series with at most `max_points` finite points are returned
/// whole.
pub fn decimate(points: &[(f64, f64)], max_points: usize) -> Vec<(f64, f64)> {
    let finite: Vec<(f64, f64)> = points.iter().copied().filter(|(x, y)| x.is_finite() && y.is_finite()).collect();
    let buckets = (max_points / 2).max(1);
    if finite.len() <= max_points.max(2) {
        return finite;
    }
    let n = finite.len();
    let mut out = Vec::with_capacity(2 * buckets);
    for b in 0..buckets {
        let (lo, hi) = (b * n / buckets, ((b + 1) * n / buckets).min(n));
        if lo >= hi {
            continue;
        }
        let run = &finite[lo..hi];
        let (mut imin, mut imax) = (0, 0);
        for (i, p) in run.iter().enumerate() {
            if p.1 < run[imin].1 {
                imin = i;
            }
            if p.1 > run[imax].1 {
                imax = i;
            }
        }
        let (a, c) = (imin.min(imax), imin.max(imax));
        out.push(run[a]);
        if c != a {
            out.push(run[c]);
        }
    }
    out
}

/// One line of a panel.
struct Line {
    label: String,
    points: Vec<(f64, f64)>,
    color: RGBColor,
    width: u32,
    dashed: bool,
}

/// One chart.
struct Panel {
    title: String,
    /// What part of the run is shown ("whole run", "zoom …"), put in parentheses after the title.
    view: Option<String>,
    y_label: String,
    x_range: (f64, f64),
    /// Fixed y range; otherwise fitted to the lines.
    y_range: Option<(f64, f64)>,
    /// When fitting y, only use points with x ≥ this (e.g. after the initial transient).
    fit_from: Option<f64>,
    lines: Vec<Line>,
    /// Horizontal reference lines (value, legend label; empty = no legend entry): dashed grey.
    hlines: Vec<(f64, String)>,
    step: Option<f64>,
}

const BLUE_: RGBColor = RGBColor(31, 100, 200);
const ORANGE_: RGBColor = RGBColor(235, 120, 20);
const GREEN_: RGBColor = RGBColor(40, 150, 60);
const GREY_: RGBColor = RGBColor(110, 110, 110);
const RED_: RGBColor = RGBColor(200, 30, 40);
const PURPLE_: RGBColor = RGBColor(110, 50, 160);
const PALETTE: [RGBColor; 6] = [
    RGBColor(31, 100, 200),
    RGBColor(235, 120, 20),
    RGBColor(40, 150, 60),
    RGBColor(200, 30, 40),
    RGBColor(140, 80, 180),
    RGBColor(120, 80, 40),
];

/// The points of `f` over the samples whose time is in `x_range` (plus one neighbour on each
/// side so the line reaches the edges), decimated.
fn series(samples: &[Sample], x_range: (f64, f64), max_points: usize, f: impl Fn(&Sample) -> f64) -> Vec<(f64, f64)> {
    let lo = samples.partition_point(|s| s.t < x_range.0).saturating_sub(1);
    let hi = (samples.partition_point(|s| s.t <= x_range.1) + 1).min(samples.len());
    let pts: Vec<(f64, f64)> = samples[lo..hi.max(lo)].iter().map(|s| (s.t, f(s))).collect();
    decimate(&pts, max_points)
}

/// A y range fitting the finite y of `lines` (and `extra` values) whose x lies in `x_range`,
/// padded by 5 % of the span on both sides. (−1, 1) when there is nothing to fit.
fn fit_range(lines: &[&[(f64, f64)]], extra: &[f64], x_range: (f64, f64)) -> (f64, f64) {
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for pts in lines {
        for &(x, y) in pts.iter() {
            if y.is_finite() && x >= x_range.0 && x <= x_range.1 {
                lo = lo.min(y);
                hi = hi.max(y);
            }
        }
    }
    for &y in extra.iter().filter(|y| y.is_finite()) {
        lo = lo.min(y);
        hi = hi.max(y);
    }
    if lo > hi {
        return (-1.0, 1.0);
    }
    const BIG: f64 = 1e100;
    lo = lo.clamp(-BIG, BIG);
    hi = hi.clamp(-BIG, BIG);
    let mut span = hi - lo;
    if span <= 1e-12 * hi.abs().max(lo.abs()) || span < 1e-200 {
        let pad = (hi.abs() * 0.05).max(1e-9);
        lo -= pad;
        hi += pad;
        span = hi - lo;
    }
    (lo - 0.05 * span, hi + 0.05 * span)
}

/// Tick label text for a value on an axis spanning `span`: fixed notation with as many
/// decimals as the span needs, scientific only for very large values or very small spans.
fn tick(v: f64, span: f64) -> String {
    // A tick at "zero" computed in floating point may be ±1e-20: print it as 0, not -0.00000.
    if v == 0.0 || v.abs() < 1e-9 * span {
        return "0".into();
    }
    if v.abs() >= 1e9 || span < 1e-7 || !span.is_finite() {
        return format!("{v:.3e}");
    }
    let decimals = (1 - span.log10().floor() as i32).clamp(0, 8) as usize;
    format!("{v:.decimals$}")
}

/// Number formatting for labels ("12.24", "10", "0.5").
fn short(v: f64) -> String {
    format!("{}", (v * 1e9).round() / 1e9)
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;

/// Pixel offsets of a `width`-pixel brush made of 1-px lines (a plus shape): drawing a thick
/// line this way avoids the jagged joints of plotters' polygonised wide strokes.
fn brush(width: u32) -> Vec<(i32, i32)> {
    let mut v = vec![(0, 0)];
    if width == 2 {
        v.extend([(1, 0), (0, 1)]);
    }
    for k in 1..=(width as i32 / 2) {
        v.extend([(k, 0), (-k, 0), (0, k), (0, -k)]);
    }
    v
}

fn draw_panel(area: &Area<'_>, p: &Panel) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<_>| e.to_string();
    let (x0, x1) = p.x_range;
    let (y0, y1) = match p.y_range {
        Some(r) => r,
        None => {
            let pts: Vec<&[(f64, f64)]> = p.lines.iter().map(|l| l.points.as_slice()).collect();
            let from = p.fit_from.filter(|a| *a > x0 && *a < x1).unwrap_or(x0);
            fit_range(&pts, &[], (from, x1))
        }
    };
    // A fixed range that came out empty or inverted (e.g. every ratio above its cap): fit instead.
    let (y0, y1) = if y0.is_finite() && y1.is_finite() && y1 > y0 {
        (y0, y1)
    } else {
        let pts: Vec<&[(f64, f64)]> = p.lines.iter().map(|l| l.points.as_slice()).collect();
        fit_range(&pts, &[], p.x_range)
    };
    let clipped = p
        .lines
        .iter()
        .any(|l| l.points.iter().any(|&(x, y)| x >= x0 && x <= x1 && y.is_finite() && (y < y0 || y > y1)));
    let title = match (&p.view, clipped) {
        (Some(v), true) => format!("{} ({v}; clipped to view)", p.title),
        (Some(v), false) => format!("{} ({v})", p.title),
        (None, true) => format!("{} (clipped to view)", p.title),
        (None, false) => p.title.clone(),
    };
    // About one tick label per 45 px vertically and per 100 px horizontally.
    let (aw, ah) = area.dim_in_pixel();
    let (nx, ny) = (((aw / 100) as usize).clamp(5, 12), ((ah / 45) as usize).clamp(6, 10));
    let mut chart = ChartBuilder::on(area)
        .caption(&title, (FONT, 22))
        .margin(10)
        .margin_right(24)
        .x_label_area_size(50)
        .y_label_area_size(96)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e)?;
    let yspan = y1 - y0;
    let xspan = x1 - x0;
    let yfmt = move |v: &f64| tick(*v, yspan);
    let xfmt = move |v: &f64| tick(*v, xspan);
    chart
        .configure_mesh()
        .x_desc("time t [s]")
        .y_desc(p.y_label.as_str())
        .label_style((FONT, 17))
        .axis_desc_style((FONT, 18))
        .y_label_formatter(&yfmt)
        .x_label_formatter(&xfmt)
        .x_labels(nx)
        .y_labels(ny)
        .light_line_style(TRANSPARENT)
        .bold_line_style(RGBColor(225, 225, 225))
        .draw()
        .map_err(e)?;
    let (pw, ph) = chart.plotting_area().dim_in_pixel();
    let (dx, dy) = (xspan / f64::from(pw.max(1)), yspan / f64::from(ph.max(1)));
    for (v, _) in &p.hlines {
        if *v >= y0 && *v <= y1 {
            let style = ShapeStyle::from(&GREY_).stroke_width(1);
            chart.draw_series(DashedLineSeries::new(vec![(x0, *v), (x1, *v)], 8, 6, style)).map_err(e)?;
        }
    }
    // A point far outside the view maps past i32 pixels inside plotters (an overflow): hold
    // every y within ten spans of the view, which draws the same clipped line.
    let hold = |(x, y): (f64, f64)| (x, y.clamp(y0 - 10.0 * yspan, y1 + 10.0 * yspan));
    for l in &p.lines {
        if l.dashed {
            let style = ShapeStyle::from(&l.color).stroke_width(l.width);
            chart.draw_series(DashedLineSeries::new(l.points.iter().copied().map(hold), 10, 6, style)).map_err(e)?;
        } else {
            for (ox, oy) in brush(l.width) {
                // A pixel up is +dy in data units (the y axis points up).
                let shifted = l.points.iter().map(|&(x, y)| hold((x + f64::from(ox) * dx, y - f64::from(oy) * dy)));
                chart.draw_series(LineSeries::new(shifted, l.color.stroke_width(1))).map_err(e)?;
            }
        }
    }
    if let Some(ts) = p.step.filter(|ts| *ts >= x0 && *ts <= x1) {
        let style = ShapeStyle::from(&RED_).stroke_width(2);
        chart.draw_series(DashedLineSeries::new(vec![(ts, y0), (ts, y1)], 6, 5, style)).map_err(e)?;
    }
    Ok(())
}

/// A legend entry shared by the panels of a figure.
struct Key {
    label: String,
    color: RGBColor,
    width: u32,
    dashed: bool,
}

fn legend_keys(panels: &[Panel]) -> Vec<Key> {
    let mut keys: Vec<Key> = Vec::new();
    let mut push = |k: Key| {
        if !k.label.is_empty() && !keys.iter().any(|o| o.label == k.label) {
            keys.push(k);
        }
    };
    for p in panels {
        for l in &p.lines {
            push(Key { label: l.label.clone(), color: l.color, width: l.width, dashed: l.dashed });
        }
    }
    for p in panels {
        for (_, label) in &p.hlines {
            push(Key { label: label.clone(), color: GREY_, width: 1, dashed: true });
        }
    }
    for p in panels {
        if let Some(ts) = p.step.filter(|ts| *ts >= p.x_range.0 && *ts <= p.x_range.1) {
            push(Key { label: format!("load step at {} s", short(ts)), color: RED_, width: 2, dashed: true });
        }
    }
    keys
}

const KEY_FONT: u32 = 18;
const KEY_ROW: i32 = 26;
const KEY_SAMPLE: i32 = 34;

/// Lays the keys out in rows no wider than `width`: the x of each key and its row.
fn legend_layout(area: &Area<'_>, keys: &[Key], width: i32) -> Result<Vec<(i32, i32)>, String> {
    let font = TextStyle::from((FONT, KEY_FONT));
    let mut rows: Vec<Vec<(usize, i32)>> = vec![vec![]];
    let mut x = 0;
    for (i, k) in keys.iter().enumerate() {
        let (tw, _) = area.estimate_text_size(&k.label, &font).map_err(|e| e.to_string())?;
        let w = KEY_SAMPLE + 8 + tw as i32;
        if x > 0 && x + w > width {
            rows.push(vec![]);
            x = 0;
        }
        if let Some(row) = rows.last_mut() {
            row.push((i, w));
        }
        x += w + 28;
    }
    let mut out = vec![(0, 0); keys.len()];
    for (r, row) in rows.iter().enumerate() {
        let total: i32 = row.iter().map(|(_, w)| w + 28).sum::<i32>() - 28;
        let mut x = (width - total).max(0) / 2;
        for &(i, w) in row {
            out[i] = (x, r as i32);
            x += w + 28;
        }
    }
    Ok(out)
}

fn draw_legend(area: &Area<'_>, keys: &[Key], layout: &[(i32, i32)], left: i32) -> Result<(), String> {
    let e = |e: DrawingAreaErrorKind<_>| e.to_string();
    let font = TextStyle::from((FONT, KEY_FONT)).pos(Pos::new(HPos::Left, VPos::Center));
    for (k, &(x, row)) in keys.iter().zip(layout) {
        let (x, y) = (left + x, 4 + row * KEY_ROW + KEY_ROW / 2);
        let style = ShapeStyle::from(&k.color).stroke_width(k.width.max(2));
        if k.dashed {
            let mut a = x;
            while a < x + KEY_SAMPLE {
                let b = (a + 8).min(x + KEY_SAMPLE);
                area.draw(&PathElement::new(vec![(a, y), (b, y)], style)).map_err(e)?;
                a += 13;
            }
        } else {
            area.draw(&PathElement::new(vec![(x, y), (x + KEY_SAMPLE, y)], style.stroke_width(k.width.max(3))))
                .map_err(e)?;
        }
        area.draw(&Text::new(k.label.clone(), (x + KEY_SAMPLE + 8, y), font.clone())).map_err(e)?;
    }
    Ok(())
}

/// Draws one figure: a title, one legend for all panels, and `panels` in a `rows × cols` grid.
fn figure(
    path: &Path,
    opts: &FigureOptions,
    title: &str,
    grid: (usize, usize),
    panels: &[Panel],
) -> Result<(), PlotError> {
    let draw = || -> Result<(), String> {
        let root = BitMapBackend::new(path, (opts.width, opts.height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let body = root.titled(title, (FONT, 26)).map_err(|e| e.to_string())?;
        let keys = legend_keys(panels);
        let width = body.dim_in_pixel().0 as i32 - 40;
        let layout = legend_layout(&body, &keys, width)?;
        let rows = layout.iter().map(|l| l.1 + 1).max().unwrap_or(0);
        let (strip, rest) = body.split_vertically(8 + rows * KEY_ROW);
        draw_legend(&strip, &keys, &layout, 20)?;
        let cells = rest.split_evenly(grid);
        for (cell, p) in cells.iter().zip(panels) {
            draw_panel(cell, p)?;
        }
        root.present().map_err(|e| e.to_string())
    };
    draw().map_err(|message| {
        let _ = std::fs::remove_file(path);
        PlotError::Draw { path: path.to_path_buf(), message }
    })
}

/// Writes the adaptive figure set (Figs. 4–7 analogues) into `dir` (created if missing).
/// Returns the files written.
pub fn write_figures(
    dir: &Path,
    run_name: &str,
    layout: &Layout,
    samples: &[Sample],
    step_time: Option<f64>,
) -> Result<Vec<PathBuf>, PlotError> {
    write_figures_with(dir, run_name, layout, samples, step_time, FigureSet::Adaptive, &FigureOptions::default())
}

/// Writes the non-adaptive figure set (Figs. 8–9 analogues) into `dir` (created if missing).
pub fn write_non_adaptive_figures(
    dir: &Path,
    run_name: &str,
    layout: &Layout,
    samples: &[Sample],
    step_time: Option<f64>,
) -> Result<Vec<PathBuf>, PlotError> {
    write_figures_with(dir, run_name, layout, samples, step_time, FigureSet::NonAdaptive, &FigureOptions::default())
}

/// ` [rad]` from `[rad]` ("" for no unit).
fn unit_suffix(unit: &str) -> String {
    if unit.is_empty() { String::new() } else { format!(" {unit}") }
}

/// Writes the chosen figure set with explicit options.
pub fn write_figures_with(
    dir: &Path,
    run_name: &str,
    layout: &Layout,
    samples: &[Sample],
    step_time: Option<f64>,
    set: FigureSet,
    opts: &FigureOptions,
) -> Result<Vec<PathBuf>, PlotError> {
    if opts.width < 200 || opts.height < 150 || opts.width > 10_000 || opts.height > 10_000 {
        return Err(PlotError::BadOptions(format!(
            "size {}×{} px outside 200×150 … 10000×10000",
            opts.width, opts.height
        )));
    }
    if opts.max_points < 2 {
        return Err(PlotError::BadOptions("max_points must be ≥ 2".into()));
    }
    // Plot only samples with a finite time, in order (the report rejects anything else).
    let samples: Vec<Sample> = samples.iter().filter(|s| s.t.is_finite()).cloned().collect();
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return Err(PlotError::NoData);
    };
    let mut full = (first.t.min(last.t), first.t.max(last.t));
    if full.1 - full.0 <= 0.0 {
        full = (full.0 - 0.5, full.1 + 0.5);
    }
    let step = step_time.filter(|t| t.is_finite());
    let zoom = match step {
        Some(ts) => (ts - 0.25, ts + 0.75),
        None => (full.0, full.0 + 1.0),
    };
    let zoom = (zoom.0.max(full.0), zoom.1.min(full.1));
    let zoom = if zoom.1 > zoom.0 { zoom } else { full };
    let zoom_what = if step.is_some() { "zoom around the load step" } else { "zoom on the first second" };

    ensure_font()?;
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Io { path: dir.to_path_buf(), message: e.to_string() })?;
    let mp = opts.max_points;
    let s = samples.as_slice();
    // On the whole-run view, fit the error and control axes after the initial transient (first
    // second) when the run is long enough; the transient is then drawn clipped.
    let fit_from = |range: (f64, f64)| (range == full && full.1 - full.0 > 2.0).then_some(full.0 + 1.0);

    // Names, units and words from the model's docs; the paper's figure numbers for its model.
    let x1 = layout.states.first().map_or("x1", |n| n.as_str());
    let x1_doc = layout.state_docs.first().map_or("", |d| d.as_str());
    let (e1u, uu) = (unit_suffix(&layout.e1_unit()), unit_suffix(&layout.u_unit()));
    let x1_what = Layout::what(x1, x1_doc);
    let u_what = Layout::what(&layout.input, &layout.input_doc);
    let u_name = layout.input.as_str();
    let cf = |fig: &str| if layout.paper_model() { format!(" (cf. paper {fig})") } else { String::new() };
    let position = |range: (f64, f64), what: &str| Panel {
        title: format!("Desired and actual {x1_what}"),
        view: Some(what.into()),
        y_label: format!("{x1}{e1u}"),
        x_range: range,
        y_range: None,
        fit_from: None,
        lines: vec![
            Line {
                label: "desired x1d".into(),
                points: series(s, range, mp, |s| s.x1d),
                color: ORANGE_,
                width: 5,
                dashed: false,
            },
            Line {
                label: format!("actual {x1}"),
                points: series(s, range, mp, |s| s.x.first().copied().unwrap_or(f64::NAN)),
                color: BLUE_,
                width: 1,
                dashed: false,
            },
        ],
        hlines: vec![],
        step,
    };
    let error = |range: (f64, f64), what: &str| Panel {
        title: "Tracking error".into(),
        view: Some(what.into()),
        y_label: format!("e1 = {x1} − x1d{e1u}"),
        x_range: range,
        y_range: None,
        fit_from: fit_from(range),
        lines: vec![Line {
            label: "tracking error e1".into(),
            points: series(s, range, mp, |s| s.e1),
            color: PURPLE_,
            width: 1,
            dashed: false,
        }],
        hlines: vec![(0.0, String::new())],
        step,
    };
    let control = |range: (f64, f64), what: &str| {
        let lines = vec![
            Line {
                label: format!("{u_name}_law (before limits)"),
                points: series(s, range, mp, |s| s.u_law),
                color: ORANGE_,
                width: 2,
                dashed: false,
            },
            Line {
                label: format!("{u_name} (after the limits)"),
                points: series(s, range, mp, |s| s.u),
                color: BLUE_,
                width: 1,
                dashed: false,
            },
        ];
        let pts: Vec<&[(f64, f64)]> = lines.iter().map(|l| l.points.as_slice()).collect();
        let (mut lo, mut hi) = fit_range(&pts, &[], (fit_from(range).unwrap_or(range.0), range.1));
        let near = |v: f64| v.abs() >= 0.5 * opts.u_limit;
        let mut hlines = vec![];
        if near(lo) || near(hi) {
            // Show the limits and keep the law's excursions beyond them from squashing the plot.
            let l = opts.u_limit;
            lo = lo.max(-1.5 * l).min(-1.1 * l);
            hi = hi.min(1.5 * l).max(1.1 * l);
            hlines.push((l, format!("±{}{uu} limit", short(l))));
            hlines.push((-l, String::new()));
        }
        Panel {
            title: "Control signal".into(),
            view: Some(what.into()),
            y_label: format!("{u_what}{uu}"),
            x_range: range,
            y_range: Some((lo, hi)),
            fit_from: None,
            lines,
            hlines,
            step,
        }
    };

    let mut written = Vec::new();
    let mut emit = |name: &str, title: String, grid: (usize, usize), panels: Vec<Panel>| -> Result<(), PlotError> {
        let path = dir.join(name);
        figure(&path, opts, &title, grid, &panels)?;
        written.push(path);
        Ok(())
    };

    match set {
        FigureSet::Adaptive => {
            emit(
                "fig4_position.png",
                format!("{run_name}: desired vs actual {x1}{}", cf("Fig. 4")),
                (2, 1),
                vec![position(full, "whole run"), position(zoom, zoom_what)],
            )?;
            emit(
                "fig5_error.png",
                format!("{run_name}: tracking error{}", cf("Fig. 4")),
                (2, 1),
                vec![error(full, "whole run"), error(zoom, zoom_what)],
            )?;
            emit(
                "fig6_control.png",
                format!("{run_name}: control signal{}", cf("Fig. 5")),
                (2, 1),
                vec![control(full, "whole run"), control(zoom, zoom_what)],
            )?;
            // A model that estimates nothing has no estimate figures (they would be empty).
            let estimates = !layout.params.is_empty();
            if estimates {
                emit(
                    "fig7_estimates.png",
                    format!("{run_name}: parameter estimates vs truth{}", cf("Figs. 6–7")),
                    (layout.params.len().div_ceil(2), 2),
                    estimate_panels(layout, s, full, mp, step),
                )?;
            }
            let monitor = |range: (f64, f64), what: &str| Panel {
                title: "Lyapunov monitor: measured − predicted change of V, normalised".into(),
                view: Some(what.into()),
                y_label: "residual / its level [-]".into(),
                x_range: range,
                y_range: None,
                fit_from: None,
                lines: vec![
                    Line {
                        label: "normalised residual".into(),
                        points: series(s, range, mp, |s| s.monitor),
                        color: BLUE_,
                        width: 1,
                        dashed: false,
                    },
                    Line {
                        label: "model mismatch flagged (×10)".into(),
                        points: series(s, range, mp, |s| 10.0 * s.mismatch),
                        color: RED_,
                        width: 2,
                        dashed: false,
                    },
                ],
                hlines: vec![(10.0, "threshold √100".into()), (-10.0, String::new())],
                step,
            };
            if estimates {
                emit(
                    "fig7b_estimates_ratio.png",
                    format!("{run_name}: estimates normalised by the truth"),
                    (1, 1),
                    vec![ratio_panel(layout, s, full, mp, step, opts.band)],
                )?;
            }
            emit(
                "fig10_monitor.png",
                format!("{run_name}: Lyapunov monitor"),
                (2, 1),
                vec![monitor(full, "whole run"), monitor(zoom, zoom_what)],
            )?;
        }
        FigureSet::NonAdaptive => {
            emit(
                "fig8_position.png",
                format!("{run_name}: non-adaptive, {x1} and tracking error{}", cf("Fig. 8")),
                (2, 1),
                vec![position(full, "whole run"), error(full, "whole run")],
            )?;
            emit(
                "fig9_control.png",
                format!("{run_name}: non-adaptive, control signal{}", cf("Fig. 9")),
                (2, 1),
                vec![control(full, "whole run"), control(zoom, zoom_what)],
            )?;
        }
    }
    Ok(written)
}

/// `limits.png`: the command and each bounded state over the whole run with their bounds (dashed),
/// so a reader sees that every sample respects them. `bounds` are (state name, lo, hi).
pub fn write_limit_figure(
    dir: &Path,
    run_name: &str,
    layout: &Layout,
    samples: &[Sample],
    u_range: (f64, f64),
    bounds: &[(String, f64, f64)],
) -> Result<PathBuf, PlotError> {
    let opts = FigureOptions::default();
    let samples: Vec<Sample> = samples.iter().filter(|s| s.t.is_finite()).cloned().collect();
    let (Some(first), Some(last)) = (samples.first(), samples.last()) else {
        return Err(PlotError::NoData);
    };
    let full = (first.t, last.t.max(first.t + 1e-9));
    ensure_font()?;
    std::fs::create_dir_all(dir).map_err(|e| PlotError::Io { path: dir.to_path_buf(), message: e.to_string() })?;
    let mp = opts.max_points;
    let s = samples.as_slice();
    let bound_lines = |lo: f64, hi: f64| vec![(hi, "bound".to_string()), (lo, String::new())];
    let mut panels = vec![Panel {
        title: "Command".into(),
        view: None,
        y_label: "u (sent) and u_law".into(),
        x_range: full,
        y_range: None,
        fit_from: None,
        lines: vec![
            Line {
                label: "u_law".into(),
                points: series(s, full, mp, |s| s.u_law),
                color: ORANGE_,
                width: 1,
                dashed: false,
            },
            Line {
                label: "u (sent)".into(),
                points: series(s, full, mp, |s| s.u),
                color: BLUE_,
                width: 2,
                dashed: false,
            },
        ],
        hlines: bound_lines(u_range.0, u_range.1),
        step: None,
    }];
    for (name, lo, hi) in bounds {
        let Some(k) = layout.states.iter().position(|n| n == name) else { continue };
        let (_, label) = doc_labels(name, layout.state_docs.get(k).map_or("", |d| d.as_str()));
        panels.push(Panel {
            title: format!("State {name} within [{}, {}]", short(*lo), short(*hi)),
            view: None,
            y_label: label,
            x_range: full,
            y_range: None,
            fit_from: None,
            lines: vec![Line {
                label: name.clone(),
                points: series(s, full, mp, |x| x.x.get(k).copied().unwrap_or(f64::NAN)),
                color: GREEN_,
                width: 2,
                dashed: false,
            }],
            hlines: bound_lines(*lo, *hi),
            step: None,
        });
    }
    let path = dir.join("limits.png");
    let n = panels.len();
    figure(&path, &opts, &format!("{run_name}: command and bounded states with their limits"), (n, 1), &panels)?;
    Ok(path)
}

/// A panel title and y label from a model name and its `///` doc in the model file:
/// `wa = Dm/J, pressure to acceleration [rad/(s²·bar)]` gives the title `wa = Dm/J` (the doc up
/// to its first comma or bracket) and the label `wa [rad/(s²·bar)]` (its last bracket).
pub fn doc_labels(name: &str, doc: &str) -> (String, String) {
    let head = doc.split([',', '[']).next().unwrap_or("").trim();
    let title = if head.is_empty() {
        name.to_string()
    } else if head.starts_with(name) {
        head.to_string()
    } else {
        format!("{name}: {head}")
    };
    let unit = doc.rfind('[').and_then(|a| doc[a..].find(']').map(|b| &doc[a..=a + b]));
    let label = match unit {
        Some(u) => format!("{name} {u}"),
        None => name.to_string(),
    };
    (title, label)
}

fn estimate_panels(layout: &Layout, s: &[Sample], full: (f64, f64), mp: usize, step: Option<f64>) -> Vec<Panel> {
    (0..layout.params.len())
        .map(|k| {
            let (title, y_label) = doc_labels(&layout.params[k], layout.param_docs.get(k).map_or("", |d| d.as_str()));
            let hat = series(s, full, mp, |x| x.hat[k]);
            let truth = series(s, full, mp, |x| x.truth[k]);
            let (tlo, thi) =
                truth.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
            let (mut lo, mut hi) = fit_range(&[&hat, &truth], &[], full);
            let tref = tlo.abs().max(thi.abs());
            if tlo <= thi && tref > 0.0 && tref.is_finite() {
                // Keep an early excursion from flattening the rest: at most one |θ| beyond θ.
                let (alo, ahi) = (tlo - tref, thi + tref);
                lo = lo.max(alo);
                hi = hi.min(ahi);
                if hi <= lo {
                    (lo, hi) = (alo, ahi);
                }
            }
            Panel {
                title,
                view: None,
                y_label,
                x_range: full,
                y_range: Some((lo, hi)),
                fit_from: None,
                lines: vec![
                    Line { label: "estimate".into(), points: hat, color: BLUE_, width: 2, dashed: false },
                    Line { label: "truth".into(), points: truth, color: GREEN_, width: 2, dashed: true },
                ],
                hlines: vec![],
                step,
            }
        })
        .collect()
}

fn ratio_panel(layout: &Layout, s: &[Sample], full: (f64, f64), mp: usize, step: Option<f64>, band: f64) -> Panel {
    let lines: Vec<Line> = (0..layout.params.len())
        .map(|k| Line {
            label: layout.params[k].clone(),
            points: series(s, full, mp, |x| x.hat[k] / x.truth[k]),
            color: PALETTE[k % PALETTE.len()],
            width: 2,
            dashed: false,
        })
        .collect();
    let pts: Vec<&[(f64, f64)]> = lines.iter().map(|l| l.points.as_slice()).collect();
    let (lo, hi) = fit_range(&pts, &[1.0 - band, 1.0 + band], full);
    let pct = short(100.0 * band);
    Panel {
        title: "Each estimate divided by its true value, 1 = exact".into(),
        view: None,
        y_label: "estimate / truth [-]".into(),
        x_range: full,
        y_range: Some((lo.max(-1.0), hi.min(3.0))),
        fit_from: None,
        lines,
        hlines: vec![(1.0 + band, format!("±{pct} % band")), (1.0 - band, String::new())],
        step,
    }
}

/// A histogram of `values` (one per run) into `path`: equal bins on a linear or, with `log`, a
/// log10 axis (values ≤ 0 cannot be drawn there and are left out); `marker` draws a dashed
/// vertical line with its legend (e.g. a tolerance), and the x range is widened to show it.
/// Non-finite values are left out; `note` (e.g. how many) goes under the title.
pub fn write_histogram(
    path: &Path,
    title: &str,
    x_label: &str,
    values: &[f64],
    log: bool,
    marker: Option<(f64, String)>,
    note: &str,
) -> Result<PathBuf, PlotError> {
    ensure_font()?;
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir).map_err(|e| PlotError::Io { path: dir.to_path_buf(), message: e.to_string() })?;
    }
    let tf = |v: f64| if log { v.log10() } else { v };
    let xs: Vec<f64> = values.iter().filter(|v| v.is_finite() && (!log || **v > 0.0)).map(|&v| tf(v)).collect();
    let mark = marker.as_ref().filter(|m| m.0.is_finite() && (!log || m.0 > 0.0)).map(|m| (tf(m.0), m.1.clone()));
    let (mut lo, mut hi) = xs.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &x| (a.min(x), b.max(x)));
    if let Some((m, _)) = &mark {
        (lo, hi) = (lo.min(*m), hi.max(*m));
    }
    if !(lo.is_finite() && hi.is_finite()) {
        (lo, hi) = (0.0, 1.0);
    }
    if hi - lo < 1e-12 * lo.abs().max(1.0) {
        let pad = if log { 0.5 } else { (0.1 * lo.abs()).max(1e-9) };
        (lo, hi) = (lo - pad, hi + pad);
    }
    let n_bins = ((xs.len() as f64).sqrt() * 2.0).ceil().clamp(5.0, 40.0) as usize;
    let width = (hi - lo) / n_bins as f64;
    let mut counts = vec![0u32; n_bins];
    for &x in &xs {
        let b = (((x - lo) / width) as usize).min(n_bins - 1);
        counts[b] += 1;
    }
    let top = counts.iter().copied().max().unwrap_or(0).max(1);
    let top = top + top.div_ceil(10);
    let opts = FigureOptions { width: 1000, height: 600, ..FigureOptions::default() };
    let draw = || -> Result<(), String> {
        let e = |e: DrawingAreaErrorKind<_>| e.to_string();
        let root = BitMapBackend::new(path, (opts.width, opts.height)).into_drawing_area();
        root.fill(&WHITE).map_err(e)?;
        let body = root.titled(title, (FONT, 24)).map_err(e)?;
        let (strip, rest) = body.split_vertically(30);
        let mut keys = vec![Key { label: note.to_string(), color: BLUE_, width: 6, dashed: false }];
        if let Some((_, label)) = &mark {
            keys.push(Key { label: label.clone(), color: RED_, width: 2, dashed: true });
        }
        let w = strip.dim_in_pixel().0 as i32 - 40;
        let layout = legend_layout(&strip, &keys, w)?;
        draw_legend(&strip, &keys, &layout, 20)?;
        let mut chart = ChartBuilder::on(&rest)
            .margin(12)
            .margin_right(28)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(lo..hi, 0u32..top)
            .map_err(e)?;
        let span = hi - lo;
        let xfmt = move |v: &f64| if log { format!("{:.1e}", 10f64.powf(*v)) } else { tick(*v, span) };
        chart
            .configure_mesh()
            .x_desc(x_label)
            .y_desc("runs")
            .label_style((FONT, 16))
            .axis_desc_style((FONT, 18))
            .x_label_formatter(&xfmt)
            .x_labels(8)
            .y_labels((top as usize + 1).min(8))
            .light_line_style(TRANSPARENT)
            .bold_line_style(RGBColor(225, 225, 225))
            .draw()
            .map_err(e)?;
        chart
            .draw_series(counts.iter().enumerate().filter(|(_, c)| **c > 0).map(|(i, &c)| {
                // a hairline gap between bars
                let a = lo + width * (i as f64 + 0.01);
                Rectangle::new([(a, 0), (a + 0.98 * width, c)], BLUE_.mix(0.75).filled())
            }))
            .map_err(e)?;
        if let Some((m, _)) = &mark {
            let style = ShapeStyle::from(&RED_).stroke_width(2);
            chart.draw_series(DashedLineSeries::new(vec![(*m, 0), (*m, top)], 8, 6, style)).map_err(e)?;
        }
        root.present().map_err(e)
    };
    draw().map_err(|message| {
        let _ = std::fs::remove_file(path);
        PlotError::Draw { path: path.to_path_buf(), message }
    })?;
    Ok(path.to_path_buf())
}
