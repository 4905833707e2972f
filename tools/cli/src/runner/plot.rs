//! PNG plots of a run, in the layout of the paper's figures (Figs 2–8 for Example 1, 9–15 for
//! Example 2): each output against its reference, each estimate x̂ against the true state x, and the
//! commands.
//!
//! The start of a run is violent (spec §7: v reaches about 100 in Example 1 and thousands in
//! Example 2 within the first fraction of a second), so a plot whose y range covered it would show
//! the rest as a flat line. Each panel's y range is therefore set by the signal after
//! [`clip_time`]; the start is drawn clipped and shown in full in a separate "start" panel of the
//! commands figure. Long traces are reduced to a min/max envelope per pixel column, which keeps
//! spikes visible.
//!
//! Every time panel also shows what happened to the loop ([`PlotMarks`]): fault episodes are
//! shaded across the panel (the injected stalls of `--inject` in orange, the episodes the plant
//! spent on its safe command in purple), and each late tick (a tick whose command was not the
//! answer to its own sample, held instead) is a short red mark along the bottom. With
//! [`PlotFormat::Svg`] each figure is also written as SVG beside the PNG, from the same drawing.

use crate::runner::trace::{Trace, TraceLayout};
use plotters::coord::Shift;
use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use std::path::{Path, PathBuf};

/// Why a plot could not be drawn.
#[derive(Debug, thiserror::Error)]
#[error("cannot draw {path}: {message}")]
pub struct PlotError {
    /// The file being drawn.
    pub path: String,
    /// The backend's message.
    pub message: String,
}

/// Labels for the figures of one run.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlotInfo {
    /// Shown in every title (`example1, semi-implicit, T = 1ms`).
    pub title: String,
    /// The paper's number of the first figure (2 for Example 1, 9 for Example 2), when the run
    /// reproduces a paper example; the others follow in the paper's order.
    pub first_figure: Option<u32>,
    /// The fault episodes and late ticks every time panel marks.
    pub marks: PlotMarks,
    /// The files each figure is written as.
    pub format: PlotFormat,
}

/// The image formats of the plots (`--format`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum PlotFormat {
    /// PNG only.
    #[default]
    Png,
    /// SVG beside the PNG (`y1.svg` beside `y1.png`), drawn from the same figure.
    Svg,
}

/// What an episode is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EpisodeKind {
    /// A fault of `--inject` (a plant or controller stall).
    Injected,
    /// Ticks on which the plant applied its safe command (its watchdog had tripped).
    Safe,
}

/// A span of time a panel shades.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Episode {
    /// What it is.
    pub kind: EpisodeKind,
    /// Its start (s).
    pub t0: f64,
    /// Its end (s), after `t0`.
    pub t1: f64,
}

/// The marks of the time panels: shaded episodes and late ticks.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PlotMarks {
    /// Shaded spans.
    pub episodes: Vec<Episode>,
    /// The times of the late ticks (commands held).
    pub late: Vec<f64>,
}

impl PlotMarks {
    /// The stalls of `inject` at `period`, as injected episodes.
    pub fn from_inject(inject: &fuzzloop_faults::inject::InjectSpec, period_s: f64) -> Self {
        let period = std::time::Duration::from_secs_f64(period_s.max(1e-9));
        let mut m = PlotMarks::default();
        for item in inject.items() {
            if let Some(w) = item.window(period) {
                m.add_ticks(EpisodeKind::Injected, w.start, w.end, period_s);
            }
        }
        m
    }

    /// Adds the episode of ticks `start..end` (nothing when it is empty).
    pub fn add_ticks(&mut self, kind: EpisodeKind, start: u64, end: u64, period_s: f64) {
        if end > start {
            self.episodes.push(Episode {
                kind,
                t0: start as f64 * period_s,
                t1: end as f64 * period_s,
            });
        }
    }

    /// Adds the safe episodes (runs of ticks where `safe(k)`) and the late ticks (`late(k)`)
    /// of ticks `0..ticks`.
    pub fn add_per_tick(
        &mut self,
        ticks: u64,
        period_s: f64,
        safe: impl Fn(u64) -> bool,
        late: impl Fn(u64) -> bool,
    ) {
        let mut since = None;
        for k in 0..ticks {
            if late(k) {
                self.late.push(k as f64 * period_s);
            }
            match (safe(k), since) {
                (true, None) => since = Some(k),
                (false, Some(s)) => {
                    self.add_ticks(EpisodeKind::Safe, s, k, period_s);
                    since = None;
                }
                _ => {}
            }
        }
        if let Some(s) = since {
            self.add_ticks(EpisodeKind::Safe, s, ticks, period_s);
        }
    }

    /// Whether there is nothing to mark.
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty() && self.late.is_empty()
    }
}

const INJECTED_SHADE: RGBColor = RGBColor(255, 160, 40);
const SAFE_SHADE: RGBColor = RGBColor(150, 90, 200);
const LATE_MARK: RGBColor = RGBColor(220, 0, 0);

const WIDTH: u32 = 1100;
const PANEL_HEIGHT: u32 = 380;
const TRUE_COLOR: RGBColor = RGBColor(31, 119, 180);
const EST_COLOR: RGBColor = RGBColor(214, 39, 40);
const PALETTE: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// The time after which a panel's y range is taken: 1 s, or a tenth of a shorter run.
pub fn clip_time(duration_s: f64) -> f64 {
    (duration_s / 10.0).min(1.0)
}

struct Line<'a> {
    label: String,
    t: &'a [f64],
    y: &'a [f64],
    color: RGBColor,
    width: u32,
}

/// Min/max of the finite values of `ys` at times t >= `from`, padded by 8 %.
fn y_range(lines: &[(&[f64], &[f64], f64)]) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for (t, y, from) in lines {
        for (tk, yk) in t.iter().zip(y.iter()) {
            if *tk >= *from && yk.is_finite() {
                lo = lo.min(*yk);
                hi = hi.max(*yk);
            }
        }
    }
    if !lo.is_finite() || !hi.is_finite() {
        return (-1.0, 1.0);
    }
    let span = (hi - lo).max(1e-3 * hi.abs().max(lo.abs())).max(1e-9);
    (lo - 0.08 * span, hi + 0.08 * span)
}

/// A min/max envelope of (t, y) over [t0, t1], at most two points per pixel column, in time order.
fn envelope(t: &[f64], y: &[f64], t0: f64, t1: f64, columns: usize) -> Vec<(f64, f64)> {
    let idx: Vec<usize> = (0..t.len().min(y.len()))
        .filter(|&k| t[k] >= t0 && t[k] <= t1 && y[k].is_finite())
        .collect();
    if idx.len() <= 2 * columns {
        return idx.iter().map(|&k| (t[k], y[k])).collect();
    }
    let mut out = Vec::with_capacity(2 * columns + 2);
    let per = idx.len().div_ceil(columns);
    for chunk in idx.chunks(per) {
        let (mut kmin, mut kmax) = (chunk[0], chunk[0]);
        for &k in chunk {
            if y[k] < y[kmin] {
                kmin = k;
            }
            if y[k] > y[kmax] {
                kmax = k;
            }
        }
        let (a, b) = if kmin <= kmax {
            (kmin, kmax)
        } else {
            (kmax, kmin)
        };
        out.push((t[a], y[a]));
        if b != a {
            out.push((t[b], y[b]));
        }
    }
    out
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// Shades `marks`' episodes over the whole height and draws each late tick as a short mark along
/// the bottom (one per pixel column at most), each kind in the legend once.
fn draw_marks<DB: DrawingBackend>(
    chart: &mut ChartContext<'_, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    path: &Path,
    marks: &PlotMarks,
    (t0, t1): (f64, f64),
    (ylo, yhi): (f64, f64),
    columns: u32,
) -> Result<(), PlotError> {
    for (kind, color, label) in [
        (EpisodeKind::Injected, INJECTED_SHADE, "injected fault"),
        (EpisodeKind::Safe, SAFE_SHADE, "safe command"),
    ] {
        let spans: Vec<(f64, f64)> = marks
            .episodes
            .iter()
            .filter(|e| e.kind == kind && e.t1 > t0 && e.t0 < t1)
            .map(|e| (e.t0.max(t0), e.t1.min(t1)))
            .collect();
        if spans.is_empty() {
            continue;
        }
        // At least a pixel wide, so that a 100 ms stall in a 20 s run still shows.
        let min_width = (t1 - t0) / f64::from(columns.max(1));
        chart
            .draw_series(spans.into_iter().map(|(a, b)| {
                let b = b.max(a + min_width);
                Rectangle::new([(a, ylo), (b, yhi)], color.mix(0.3).filled())
            }))
            .map_err(|e| err(path, e))?
            .label(label)
            .legend(move |(x, y)| {
                Rectangle::new([(x, y - 6), (x + 24, y + 6)], color.mix(0.3).filled())
            });
    }
    let column = (t1 - t0) / f64::from(columns.max(1));
    let mut late: Vec<f64> = marks
        .late
        .iter()
        .copied()
        .filter(|t| *t >= t0 && *t <= t1)
        .map(|t| t0 + ((t - t0) / column).floor() * column)
        .collect();
    late.dedup();
    if !late.is_empty() {
        let top = ylo + 0.06 * (yhi - ylo);
        let count = marks.late.iter().filter(|t| **t >= t0 && **t <= t1).count();
        chart
            .draw_series(
                late.into_iter()
                    .map(|t| PathElement::new(vec![(t, ylo), (t, top)], LATE_MARK.stroke_width(1))),
            )
            .map_err(|e| err(path, e))?
            .label(format!("late tick ({count})"))
            .legend(|(x, y)| {
                PathElement::new(
                    vec![(x + 12, y - 6), (x + 12, y + 6)],
                    LATE_MARK.stroke_width(2),
                )
            });
    }
    Ok(())
}

/// Draws one panel: `lines` over [t0, t1] with y range `yr`, clipped to the plotting area.
#[allow(clippy::too_many_arguments)]
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    path: &Path,
    caption: &str,
    y_desc: &str,
    (t0, t1): (f64, f64),
    (ylo, yhi): (f64, f64),
    lines: &[Line<'_>],
    marks: &PlotMarks,
) -> Result<(), PlotError> {
    let mut chart = ChartBuilder::on(area)
        .caption(caption, ("sans-serif", 17))
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(70)
        .build_cartesian_2d(t0..t1, ylo..yhi)
        .map_err(|e| err(path, e))?;
    let span = yhi - ylo;
    let decimals = (-(span / 8.0).log10().floor()).clamp(0.0, 9.0) as usize;
    let y_fmt = move |v: &f64| {
        let v = if v.abs() < span * 1e-9 { 0.0 } else { *v };
        format!("{v:.decimals$}")
    };
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc(y_desc)
        .y_label_formatter(&y_fmt)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| err(path, e))?;
    let (columns, rows) = chart.plotting_area().dim_in_pixel();
    let pixel = (yhi - ylo) / f64::from(rows.max(1));
    draw_marks(&mut chart, path, marks, (t0, t1), (ylo, yhi), columns)?;
    for line in lines {
        let pts = envelope(line.t, line.y, t0, t1, columns as usize);
        // Clamp to just outside the y range so that clipped excursions show as flat tops rather
        // than lines drawn over the axes.
        let pad = (yhi - ylo) * 0.002;
        let pts: Vec<(f64, f64)> = pts
            .into_iter()
            .map(|(t, y)| (t, y.clamp(ylo - pad, yhi + pad)))
            .collect();
        let color = line.color;
        let width = line.width.max(1);
        // plotters polygonizes wide strokes from integer pixels, which turns dense smooth lines
        // jagged; a w-pixel line is drawn instead as w one-pixel lines, one pixel apart.
        for k in 1..width {
            let dy = k as f64 * pixel;
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|&(t, y)| (t, y + dy)),
                    color.stroke_width(1),
                ))
                .map_err(|e| err(path, e))?;
        }
        chart
            .draw_series(LineSeries::new(pts, color.stroke_width(1)))
            .map_err(|e| err(path, e))?
            .label(line.label.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(width.max(2)))
            });
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 16))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(|e| err(path, e))?;
    Ok(())
}

/// One line per signal, labelled `<name>1`, `<name>2`, ..., in palette colours.
fn signal_lines<'a>(t: &'a [f64], signals: &'a [Vec<f64>], name: &str) -> Vec<Line<'a>> {
    signals
        .iter()
        .enumerate()
        .map(|(i, y)| Line {
            label: format!("{name}{}", i + 1),
            t,
            y,
            color: PALETTE[i % PALETTE.len()],
            width: 1,
        })
        .collect()
}

/// The header line of a figure: what it shows, the run, and the paper's figure it corresponds to.
fn headline(what: &str, info: &PlotInfo, offset: u32) -> String {
    match info.first_figure {
        Some(f) => format!(
            "{what}  —  {}  —  cf. paper Fig. {}",
            info.title,
            f + offset
        ),
        None => format!("{what}  —  {}", info.title),
    }
}

/// A white bitmap of `height` pixels, drawn in `canvas`, with `title` across the top; returns
/// the area below it. [`save_png`] writes the canvas out.
fn figure<'a>(
    canvas: &'a mut Vec<u8>,
    path: &Path,
    height: u32,
    title: &str,
) -> Result<DrawingArea<BitMapBackend<'a>, Shift>, PlotError> {
    canvas.clear();
    canvas.resize(WIDTH as usize * height as usize * 3, 0);
    let root = BitMapBackend::with_buffer(canvas, (WIDTH, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    root.titled(title, ("sans-serif", 22).into_font().style(FontStyle::Bold))
        .map_err(|e| err(path, e))
}

/// Writes an RGB `canvas` of `width` pixels a row as the PNG `path` and returns the path.
/// Through [`fuzzloop_rt::out_dir::write_file`]: into the room a run reserved for it, and under
/// a temporary name, so that a full disk never leaves a cut plot.
pub(crate) fn save_png(path: PathBuf, canvas: &[u8], width: u32) -> Result<PathBuf, PlotError> {
    use image::ImageEncoder;
    let height = (canvas.len() / (3 * width as usize)) as u32;
    fuzzloop_rt::out_dir::write_file(&path, |w| {
        image::codecs::png::PngEncoder::new(w)
            .write_image(canvas, width, height, image::ColorType::Rgb8)
            .map_err(std::io::Error::other)
    })
    .map_err(|e| err(&path, e))?;
    Ok(path)
}

/// A white SVG of `height` pixels, drawn into `text`, with `title` across the top; returns the
/// area below it (the SVG counterpart of [`figure`]).
fn svg_figure<'a>(
    text: &'a mut String,
    path: &Path,
    height: u32,
    title: &str,
) -> Result<DrawingArea<SVGBackend<'a>, Shift>, PlotError> {
    text.clear();
    let root = SVGBackend::with_string(text, (WIDTH, height)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(path, e))?;
    root.titled(title, ("sans-serif", 22).into_font().style(FontStyle::Bold))
        .map_err(|e| err(path, e))
}

/// Writes the SVG `text` as `path` (through [`fuzzloop_rt::out_dir::write_file`], as
/// [`save_png`]) and returns the path.
pub(crate) fn save_svg(path: PathBuf, text: &str) -> Result<PathBuf, PlotError> {
    fuzzloop_rt::out_dir::write_file(&path, |w| w.write_all(text.as_bytes()))
        .map_err(|e| err(&path, e))?;
    Ok(path)
}

/// Draws one figure of `$height` pixels titled `$title`: `$body` draws into `$root` (the area
/// below the title), once on a bitmap written as `$path` (PNG) and, with `$info.format` SVG, once
/// more on an SVG written beside it; the files are pushed onto `$written`.
macro_rules! draw_figure {
    ($written:ident, $info:ident, $path:ident, $height:expr, $title:expr, |$root:ident| $body:block) => {{
        let height: u32 = $height;
        let title: &str = $title;
        let mut canvas = Vec::new();
        {
            let $root = figure(&mut canvas, &$path, height, title)?;
            $body
            $root.present().map_err(|e| err(&$path, e))?;
        }
        $written.push(save_png($path.clone(), &canvas, WIDTH)?);
        if $info.format == PlotFormat::Svg {
            let svg = $path.with_extension("svg");
            let mut text = String::new();
            {
                let $root = svg_figure(&mut text, &svg, height, title)?;
                $body
                $root.present().map_err(|e| err(&svg, e))?;
            }
            $written.push(save_svg(svg, &text)?);
        }
    }};
}

/// How much of the start the full-scale commands panel shows: until |v| has stayed within the
/// tail's range `tail_max` (times 1.5) for good, doubled, between 20 ms and `t_clip`.
fn start_window(t: &[f64], v: &[Vec<f64>], tail_max: f64, t_clip: f64) -> f64 {
    let mut last = 0.0;
    for s in v {
        for (tk, vk) in t.iter().zip(s) {
            if *tk > t_clip {
                break;
            }
            if vk.is_nan() || vk.abs() > 1.5 * tail_max {
                last = f64::max(last, *tk);
            }
        }
    }
    (2.0 * last).clamp(0.02_f64.min(t_clip), t_clip)
}

/// Draws every figure of a run into `dir` and returns the files written:
/// `y<i>.png` (output and reference, with the tracking error below), `x<ij>.png` (estimate and
/// true state, when the true state is recorded; `xh<ij>.png`, the estimate alone, when it is
/// not) and `commands.png` (v over the run, v over the
/// start at full scale, and u = DZ(v)). The files come in the paper's order: for each subsystem
/// y_i then its states, the commands last.
pub fn plot_run(
    dir: &Path,
    layout: &TraceLayout,
    trace: &Trace,
    info: &PlotInfo,
) -> Result<Vec<PathBuf>, PlotError> {
    let mut written = Vec::new();
    if trace.is_empty() {
        return Ok(written);
    }
    let t = trace.column(layout.t());
    let t_end = t.last().copied().unwrap_or(0.0).max(1e-9);
    let t_clip = clip_time(t_end);
    // For captions: 0.4999 s (a 5 s run whose last tick is at 4.999 s), not 0.49989999999999996.
    let t_clip_s = {
        let s = format!("{t_clip:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    };
    let fig = RunFigures {
        dir,
        layout,
        trace,
        info,
        t: &t,
        range: (0.0, t_end),
        t_clip,
        t_clip_s: &t_clip_s,
    };
    let suffixes = layout.state_suffixes();
    let mut offset = 0;
    let mut state = 0;
    for (i, &m) in layout.orders.iter().enumerate() {
        fig.output(&mut written, i, offset)?;
        offset += 1;
        for _ in 0..m {
            fig.state(&mut written, state, &suffixes[state], offset)?;
            offset += 1;
            state += 1;
        }
    }
    fig.commands(&mut written, offset)?;
    Ok(written)
}

/// What every figure of a run shares: the trace, its time column and range, the time from which
/// the y ranges are taken (`t_clip`, past the start-up transient), and the captions' info.
struct RunFigures<'a> {
    dir: &'a Path,
    layout: &'a TraceLayout,
    trace: &'a Trace,
    info: &'a PlotInfo,
    t: &'a [f64],
    range: (f64, f64),
    t_clip: f64,
    t_clip_s: &'a str,
}

impl RunFigures<'_> {
    /// `y<n>.png`: output i against its reference, and the tracking error.
    fn output(&self, written: &mut Vec<PathBuf>, i: usize, offset: u32) -> Result<(), PlotError> {
        let RunFigures {
            dir,
            layout,
            trace,
            info,
            t,
            range,
            t_clip,
            t_clip_s,
        } = *self;
        let n = i + 1;
        let y = trace.column(layout.y(i));
        let yr = trace.column(layout.yr(i));
        let e: Vec<f64> = y.iter().zip(&yr).map(|(a, b)| a - b).collect();
        let path = dir.join(format!("y{n}.png"));
        draw_figure!(
            written,
            info,
            path,
            2 * PANEL_HEIGHT + 40,
            &headline(&format!("output y{n} and reference y{n}r"), info, offset),
            |root| {
                let (top, bottom) = root.split_vertically(PANEL_HEIGHT + 20);
                panel(
                    &top,
                    &path,
                    &format!("y{n} against y{n}r"),
                    &format!("y{n}, y{n}r"),
                    range,
                    y_range(&[(t, &y, t_clip), (t, &yr, 0.0)]),
                    &[
                        Line {
                            label: format!("y{n}"),
                            t,
                            y: &y,
                            color: TRUE_COLOR,
                            width: 2,
                        },
                        Line {
                            label: format!("y{n}r (reference)"),
                            t,
                            y: &yr,
                            color: EST_COLOR,
                            width: 1,
                        },
                    ],
                    &info.marks,
                )?;
                panel(
                    &bottom,
                    &path,
                    &format!("tracking error y{n} - y{n}r (y range from t >= {t_clip_s} s)"),
                    &format!("y{n} - y{n}r"),
                    range,
                    y_range(&[(t, &e, t_clip)]),
                    &[Line {
                        label: format!("y{n} - y{n}r"),
                        t,
                        y: &e,
                        color: TRUE_COLOR,
                        width: 1,
                    }],
                    &info.marks,
                )?;
            }
        );
        Ok(())
    }

    /// `x<s>.png` (the state against the observer's estimate), or `xh<s>.png` (the estimate
    /// alone) for a plant that publishes no true state.
    fn state(
        &self,
        written: &mut Vec<PathBuf>,
        state: usize,
        s: &str,
        offset: u32,
    ) -> Result<(), PlotError> {
        let RunFigures {
            dir,
            layout,
            trace,
            info,
            t,
            range,
            t_clip,
            t_clip_s,
        } = *self;
        if let Some(xc) = layout.x(state) {
            let x = trace.column(xc);
            let xh = trace.column(layout.xh(state));
            let path = dir.join(format!("x{s}.png"));
            draw_figure!(
                written,
                info,
                path,
                PANEL_HEIGHT + 50,
                &headline(
                    &format!("state x{s} and observer estimate xh{s}"),
                    info,
                    offset,
                ),
                |root| {
                    panel(
                        &root,
                        &path,
                        &format!(
                            "x{s} against xh{s} (eq. 21; y range from x and from xh after {t_clip_s} s)"
                        ),
                        &format!("x{s}, xh{s}"),
                        range,
                        y_range(&[(t, &x, 0.0), (t, &xh, t_clip)]),
                        &[
                            Line {
                                label: format!("x{s} (true)"),
                                t,
                                y: &x,
                                color: TRUE_COLOR,
                                width: 2,
                            },
                            Line {
                                label: format!("xh{s} (observer)"),
                                t,
                                y: &xh,
                                color: EST_COLOR,
                                width: 1,
                            },
                        ],
                        &info.marks,
                    )?;
                }
            );
        } else {
            // No true state (an external plant without telemetry): the estimate alone, and
            // no observer error, rather than a zero one.
            let xh = trace.column(layout.xh(state));
            let path = dir.join(format!("xh{s}.png"));
            draw_figure!(
                written,
                info,
                path,
                PANEL_HEIGHT + 50,
                &headline(&format!("observer estimate xh{s}"), info, offset),
                |root| {
                    panel(
                        &root,
                        &path,
                        &format!(
                            "xh{s} (eq. 21); the plant publishes no true state, so no x{s} and no observer error (y range after {t_clip_s} s)"
                        ),
                        &format!("xh{s}"),
                        range,
                        y_range(&[(t, &xh, t_clip)]),
                        &[Line {
                            label: format!("xh{s} (observer)"),
                            t,
                            y: &xh,
                            color: EST_COLOR,
                            width: 1,
                        }],
                        &info.marks,
                    )?;
                }
            );
        }
        Ok(())
    }

    /// `commands.png`: v over the run (y range from t >= t_clip), v over the start at full
    /// scale, and u where the trace has it.
    fn commands(&self, written: &mut Vec<PathBuf>, offset: u32) -> Result<(), PlotError> {
        let RunFigures {
            dir,
            layout,
            trace,
            info,
            t,
            range,
            t_clip,
            t_clip_s,
        } = *self;
        // Commands: v over the run (y range from t >= t_clip), v over the start at full scale, u.
        let path = dir.join("commands.png");
        let v: Vec<Vec<f64>> = (0..layout.n()).map(|i| trace.column(layout.v(i))).collect();
        let u: Vec<Vec<f64>> = (0..layout.n())
            .filter_map(|i| layout.u(i).map(|c| trace.column(c)))
            .collect();
        let panels: u32 = if u.is_empty() { 2 } else { 3 };
        draw_figure!(
            written,
            info,
            path,
            panels * PANEL_HEIGHT + 40,
            &headline("commands v and plant inputs u", info, offset),
            |root| {
                let areas = root.split_evenly((panels as usize, 1));
                let t_ref: &[f64] = t;
                let v_lines = signal_lines(t_ref, &v, "v");
                let tail: Vec<(&[f64], &[f64], f64)> =
                    v.iter().map(|s| (t_ref, s.as_slice(), t_clip)).collect();
                let tail_range = y_range(&tail);
                let peak = v
                    .iter()
                    .flat_map(|s| s.iter())
                    .filter(|x| x.is_finite())
                    .fold(0.0f64, |m, x| m.max(x.abs()));
                panel(
                    &areas[0],
                    &path,
                    &format!(
                        "commands v (y range from t >= {t_clip_s} s; the start, clipped here, peaks at |v| = {peak:.1})"
                    ),
                    "v",
                    range,
                    tail_range,
                    &v_lines,
                    &info.marks,
                )?;
                let t_start = start_window(
                    t_ref,
                    &v,
                    tail_range.0.abs().max(tail_range.1.abs()),
                    t_clip,
                );
                let full: Vec<(&[f64], &[f64], f64)> =
                    v.iter().map(|s| (t_ref, s.as_slice(), 0.0)).collect();
                panel(
                    &areas[1],
                    &path,
                    &format!("commands v over the first {t_start:.3} s, full scale"),
                    "v",
                    (0.0, t_start),
                    y_range(&full),
                    &v_lines,
                    &info.marks,
                )?;
                if !u.is_empty() {
                    let u_lines = signal_lines(t_ref, &u, "u");
                    let tail: Vec<(&[f64], &[f64], f64)> =
                        u.iter().map(|s| (t_ref, s.as_slice(), t_clip)).collect();
                    panel(
                        &areas[2],
                        &path,
                        &format!(
                            "plant inputs u = DZ(v), eq. (2) (y range from t >= {t_clip_s} s)"
                        ),
                        "u",
                        range,
                        y_range(&tail),
                        &u_lines,
                        &info.marks,
                    )?;
                }
            }
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn envelope_keeps_the_extremes() {
        let t: Vec<f64> = (0..10_000).map(|k| k as f64 * 1e-3).collect();
        let mut y: Vec<f64> = t.iter().map(|t| t.sin()).collect();
        y[5000] = 100.0;
        let e = envelope(&t, &y, 0.0, 10.0, 100);
        assert!(e.len() <= 200);
        assert!(e.iter().any(|p| p.1 == 100.0));
        assert!(e.windows(2).all(|w| w[0].0 <= w[1].0));
    }

    #[test]
    fn without_true_state_the_estimates_are_drawn_alone() {
        let layout = TraceLayout::new(&[2], false);
        let mut trace = Trace::with_layout(&layout, 200);
        for k in 0..200 {
            let t = k as f64 * 1e-2;
            // t, yr1, y1, xh11, xh12, v1
            trace.push(&[t, t.sin(), t.sin() + 0.01, t.sin(), t.cos(), -t.sin()]);
        }
        let dir = std::env::temp_dir().join(format!("fuzzloop-plot-xh-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let info = PlotInfo {
            title: "test".into(),
            ..PlotInfo::default()
        };
        let files = plot_run(&dir, &layout, &trace, &info).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(names, ["y1.png", "xh11.png", "xh12.png", "commands.png"]);
        assert!(files.iter().all(|f| f.exists()));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn per_tick_states_become_episodes_and_late_ticks() {
        let mut m = PlotMarks::default();
        // Safe over 3..6 and from 9 to the end; late at 2 and 7.
        m.add_per_tick(
            10,
            0.5,
            |k| (3..6).contains(&k) || k >= 9,
            |k| k == 2 || k == 7,
        );
        assert_eq!(
            m.episodes,
            [
                Episode {
                    kind: EpisodeKind::Safe,
                    t0: 1.5,
                    t1: 3.0
                },
                Episode {
                    kind: EpisodeKind::Safe,
                    t0: 4.5,
                    t1: 5.0
                },
            ]
        );
        assert_eq!(m.late, [1.0, 3.5]);
        let spec =
            fuzzloop_faults::inject::InjectSpec::parse("stall-plant@4s+100ms,drop-y=0.1").unwrap();
        let m = PlotMarks::from_inject(&spec, 1e-3);
        assert_eq!(m.episodes.len(), 1, "{m:?}");
        assert_eq!(m.episodes[0].kind, EpisodeKind::Injected);
        assert!((m.episodes[0].t0 - 4.0).abs() < 1e-12 && (m.episodes[0].t1 - 4.1).abs() < 1e-12);
        assert!(PlotMarks::default().is_empty());
    }

    /// Counts the pixels of `png` within 6 of `rgb` in every channel.
    fn pixels_near(png: &Path, rgb: [u8; 3]) -> usize {
        let img = image::open(png).unwrap().to_rgb8();
        img.pixels()
            .filter(|p| p.0.iter().zip(rgb).all(|(a, b)| a.abs_diff(b) <= 6))
            .count()
    }

    #[test]
    fn the_shading_and_the_late_marks_are_in_the_png_and_the_svg() {
        let layout = TraceLayout::new(&[1], true);
        let mut trace = Trace::with_layout(&layout, 2000);
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            // t, yr1, y1, x11, xh11, v1, u1
            trace.push(&[t, t.sin(), t.sin(), t.sin(), t.sin(), t.cos(), t.cos()]);
        }
        let dir = std::env::temp_dir().join(format!("fuzzloop-plot-marks-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut marks = PlotMarks::default();
        marks.add_ticks(EpisodeKind::Injected, 500, 700, 1e-3);
        marks.add_ticks(EpisodeKind::Safe, 1200, 1300, 1e-3);
        marks.late.extend([0.71, 0.72, 1.9]);
        let info = PlotInfo {
            title: "marks".into(),
            marks,
            format: PlotFormat::Svg,
            ..PlotInfo::default()
        };
        let files = plot_run(&dir, &layout, &trace, &info).unwrap();
        let names: Vec<String> = files
            .iter()
            .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            names,
            [
                "y1.png",
                "y1.svg",
                "x11.png",
                "x11.svg",
                "commands.png",
                "commands.svg"
            ]
        );
        // White under 30 % of each shade, and the late marks' red.
        let shade = |c: RGBColor| {
            let m = |x: u8| (0.3 * f64::from(x) + 0.7 * 255.0).round() as u8;
            [m(c.0), m(c.1), m(c.2)]
        };
        let y1 = dir.join("y1.png");
        let injected = pixels_near(&y1, shade(INJECTED_SHADE));
        let safe = pixels_near(&y1, shade(SAFE_SHADE));
        let late = pixels_near(&y1, [LATE_MARK.0, LATE_MARK.1, LATE_MARK.2]);
        // 0.2 s of 2 s across a ~1000-pixel panel, 300 pixels high, twice: tens of thousands.
        assert!(injected > 10_000, "{injected}");
        assert!(safe > 5_000 && safe < injected, "{safe} {injected}");
        assert!(late > 20, "{late}");
        let svg = std::fs::read_to_string(dir.join("y1.svg")).unwrap();
        assert!(
            svg.contains("late tick (3)"),
            "the legend counts the late ticks"
        );
        // Unmarked, none of it.
        let plain = PlotInfo {
            title: "plain".into(),
            ..PlotInfo::default()
        };
        let files = plot_run(&dir, &layout, &trace, &plain).unwrap();
        assert_eq!(files.len(), 3, "PNG only");
        assert_eq!(pixels_near(&y1, shade(INJECTED_SHADE)), 0);
        assert_eq!(pixels_near(&y1, shade(SAFE_SHADE)), 0);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn y_range_ignores_the_start_and_non_finite() {
        let t = [0.0, 0.5, 1.0, 2.0];
        let y = [1000.0, f64::NAN, -1.0, 1.0];
        let (lo, hi) = y_range(&[(&t, &y, 1.0)]);
        assert!(lo < -1.0 && lo > -1.5 && hi > 1.0 && hi < 1.5, "{lo} {hi}");
        assert_eq!(y_range(&[(&t, &y, 5.0)]), (-1.0, 1.0));
    }
}
