//! `bench-percentiles.png`: the closed loop's control delay of every pair on one chart, as
//! HdrHistogram's plotter draws percentile distributions — the x axis counts "nines"
//! (x = log10(1 / (1 − q)): 1 is the 90th percentile, 2 the 99th, 3 the 99.9th), the y axis is
//! the latency on a log scale — with the timer baseline (a bare ticker, no IPC) in grey as the
//! floor the kernel sets.
//!
//! A transport has one colour (iceoryx2 blue, UDP red, Unix datagram green); a wait strategy one
//! line style (`spin` dashed, `predict` solid and thick, `blocking` dotted). Each curve ends where
//! its samples run out (q = 1 − 1/count).

use std::path::{Path, PathBuf};

use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_transport::select::TransportKind;
use plotters::prelude::*;

use super::Pair;
use super::hist::Hist;
use crate::runner::latency_plot::{distribution, nines_label};
use crate::runner::plot::PlotError;
use crate::runner::supervise::short_ns;

const WIDTH: u32 = 1400;
const HEIGHT: u32 = 860;
/// The lowest latency drawn, µs.
const FLOOR_US: f64 = 0.1;

/// One pair's curve.
#[derive(Debug, Clone)]
pub struct Curve {
    /// The pair.
    pub pair: Pair,
    /// Its control delay, all rounds.
    pub hist: Hist,
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

fn color(t: TransportKind) -> RGBColor {
    match t {
        TransportKind::Iceoryx2 => RGBColor(31, 100, 200),
        TransportKind::Udp => RGBColor(214, 39, 40),
        TransportKind::Uds => RGBColor(30, 150, 50),
        TransportKind::Zenoh => RGBColor(148, 103, 189),
    }
}

fn us_label(v: &f64) -> String {
    if *v >= 1.0 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.2}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// A histogram's percentile distribution (x in nines, y in µs), every y at least
/// [`FLOOR_US`].
fn floored_distribution(h: &Hist) -> Vec<(f64, f64)> {
    distribution(h)
        .into_iter()
        .map(|(x, y)| (x, y.max(FLOOR_US)))
        .collect()
}

/// The chart's extents over every curve and the baseline: the last nine drawn, and the y
/// axis' decades (low, high).
fn extents(lines: &[(&Curve, Vec<(f64, f64)>)], base_pts: &[(f64, f64)]) -> (f64, f64, f64) {
    let all = || {
        lines
            .iter()
            .flat_map(|(_, p)| p.iter())
            .chain(base_pts.iter())
    };
    let top = all().map(|p| p.0).fold(1.0f64, f64::max).ceil();
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for &(_, y) in all() {
        if y > 0.0 {
            lo = lo.min(y);
            hi = hi.max(y);
        }
    }
    if !lo.is_finite() {
        (lo, hi) = (0.1, 10.0);
    }
    // Below 0.1 µs is the spin's own resolution (a wake-up on the deadline): drawn at the floor.
    let ylo = 10f64.powf(lo.max(FLOOR_US).log10().floor());
    let yhi = 10f64.powf(hi.log10().ceil()).max(ylo * 10.0);
    (top, ylo, yhi)
}

/// A curve's legend: its name and p50, p99, p99.9 and max.
fn legend_text(name: &str, h: &Hist) -> String {
    format!(
        "{name}: p50 {}, p99 {}, p99.9 {}, max {}",
        short_ns(h.value_at_quantile(0.5)),
        short_ns(h.value_at_quantile(0.99)),
        short_ns(h.value_at_quantile(0.999)),
        short_ns(h.max())
    )
}

/// Draws the chart into `path`; returns it. `subtitle` names the machine and the settings.
pub fn plot_percentiles(
    path: &Path,
    curves: &[Curve],
    baseline: Option<&Hist>,
    subtitle: &str,
) -> Result<PathBuf, PlotError> {
    let lines: Vec<(&Curve, Vec<(f64, f64)>)> = curves
        .iter()
        .map(|c| (c, floored_distribution(&c.hist)))
        .filter(|(_, pts)| !pts.is_empty())
        .collect();
    let base_pts: Vec<(f64, f64)> = baseline.map(floored_distribution).unwrap_or_default();
    let (top, ylo, yhi) = extents(&lines, &base_pts);
    {
        let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("fuzzloop bench: closed-loop control delay (deadline → command at the plant), every pair  —  {subtitle}"),
                ("sans-serif", 21).into_font().style(FontStyle::Bold),
            )
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(72)
            .build_cartesian_2d(0.0..top, (ylo..yhi).log_scale())
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc("percentile (\"nines\": x = log10(1/(1-q)))")
            .y_desc("control delay (µs, log scale)")
            .x_labels(top as usize + 1)
            .x_label_formatter(&|x| nines_label(*x))
            .y_label_formatter(&us_label)
            .label_style(("sans-serif", 16))
            .axis_desc_style(("sans-serif", 18))
            .light_line_style(RGBColor(232, 232, 232))
            .bold_line_style(RGBColor(200, 200, 200))
            .draw()
            .map_err(|e| err(path, e))?;

        if let (Some(h), false) = (baseline, base_pts.is_empty()) {
            let grey = RGBColor(120, 120, 120);
            chart
                .draw_series(LineSeries::new(
                    base_pts.iter().copied(),
                    grey.stroke_width(2),
                ))
                .map_err(|e| err(path, e))?
                .label(legend_text("timer baseline, wake (no IPC)", h))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 30, y)], grey.stroke_width(2))
                });
        }
        for (c, pts) in &lines {
            let col = color(c.pair.transport);
            let label = legend_text(&c.pair.key(), &c.hist);
            let anno = match c.pair.wait {
                WaitStrategy::Predict => chart
                    .draw_series(LineSeries::new(pts.iter().copied(), col.stroke_width(3)))
                    .map_err(|e| err(path, e))?,
                WaitStrategy::Spin => chart
                    .draw_series(DashedLineSeries::new(
                        pts.iter().copied(),
                        12,
                        6,
                        col.stroke_width(2),
                    ))
                    .map_err(|e| err(path, e))?,
                WaitStrategy::Blocking => chart
                    .draw_series(DashedLineSeries::new(
                        pts.iter().copied(),
                        3,
                        4,
                        col.stroke_width(2),
                    ))
                    .map_err(|e| err(path, e))?,
            };
            let wait = c.pair.wait;
            anno.label(label).legend(move |(x, y)| {
                // Three segments relative to the legend entry: solid, dashed or dotted.
                let (style, segs): (ShapeStyle, [(i32, i32); 3]) = match wait {
                    WaitStrategy::Predict => (col.stroke_width(3), [(0, 10), (10, 20), (20, 30)]),
                    WaitStrategy::Spin => (col.stroke_width(2), [(0, 8), (11, 19), (22, 30)]),
                    WaitStrategy::Blocking => (col.stroke_width(2), [(0, 3), (13, 16), (26, 29)]),
                };
                let seg = |(a, b): (i32, i32)| PathElement::new(vec![(a, 0), (b, 0)], style);
                EmptyElement::at((x, y)) + seg(segs[0]) + seg(segs[1]) + seg(segs[2])
            });
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 16))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK.mix(0.4))
            // The tails rise to the right: the lower right is where no curve is.
            .position(SeriesLabelPosition::LowerRight)
            .margin(12)
            .draw()
            .map_err(|e| err(path, e))?;
        root.present().map_err(|e| err(path, e))?;
    }
    Ok(path.to_path_buf())
}
