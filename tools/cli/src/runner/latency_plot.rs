//! `latency.png`: the latency of a two-process run, in two panels.
//!
//! 1. **Percentile distribution per phase**, as HdrHistogram's own plotter draws it: the x axis
//!    counts "nines" — x = log10(1 / (1 − q)), so 0 is the median's neighbourhood (q = 0), 1 is
//!    the 90th percentile, 2 the 99th, 3 the 99.9th — and the y axis is the latency on a log
//!    scale. A flat line is a tight distribution; a line that rises at the right is a tail.
//!    Each phase's line ends where its samples run out (q = 1 − 1/count).
//! 2. **Control delay against time**: per interval of the plant's interval log (one second by
//!    default), the median, the 99th percentile and the maximum of the control delay, on a log
//!    scale, with the plant's command deadline (`loop.command_deadline`·T) as a dashed line: a
//!    command later than that is a late command.

use crate::runner::plot::PlotError;
use fuzzloop_rt::latency::IntervalLog;
use hdrhistogram::Histogram;
use plotters::prelude::*;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const WIDTH: u32 = 1100;
const HEIGHT: u32 = 980;

/// One colour per phase, in contract.md's phase order.
const PHASE_COLORS: [(&str, RGBColor); 5] = [
    ("wake", RGBColor(31, 119, 180)),
    ("y_oneway", RGBColor(255, 127, 14)),
    ("compute", RGBColor(44, 160, 44)),
    ("v_oneway", RGBColor(148, 103, 189)),
    ("control_delay", RGBColor(214, 39, 40)),
];

/// The largest number of nines drawn (99.9999 %).
const MAX_NINES: f64 = 6.0;

/// The latency of one interval of a phase.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntervalPoint {
    /// Start of the interval, seconds since the run's tick 0.
    pub start_s: f64,
    /// Its length in seconds.
    pub duration_s: f64,
    /// Median in ns.
    pub p50: u64,
    /// 99th percentile in ns.
    pub p99: u64,
    /// Maximum in ns.
    pub max: u64,
}

/// What the latency plot shows.
#[derive(Debug, Clone)]
pub struct LatencyData {
    /// Each phase's histogram over the whole run, merged over both daemons' logs.
    pub phases: BTreeMap<String, Histogram<u64>>,
    /// The control delay per interval of the plant's log, in time order.
    pub control_delay: Vec<IntervalPoint>,
    /// The plant's command deadline in ns, when it had one (not in lockstep).
    pub command_deadline_ns: Option<u64>,
}

impl LatencyData {
    /// Merges the daemons' interval logs: every phase over the whole run, and the per-interval
    /// figures of `control_delay`.
    pub fn from_logs(logs: &[&IntervalLog], command_deadline_ns: Option<u64>) -> Self {
        let mut phases: BTreeMap<String, Histogram<u64>> = BTreeMap::new();
        let mut control_delay = Vec::new();
        for log in logs {
            for i in &log.intervals {
                let tag = i.tag.clone().unwrap_or_default();
                if let Some(acc) = phases.get_mut(&tag) {
                    let _ = acc.add(&i.histogram);
                } else if let Ok(mut acc) = Histogram::<u64>::new(3) {
                    let _ = acc.add(&i.histogram);
                    phases.insert(tag.clone(), acc);
                }
                if tag == "control_delay" && !i.histogram.is_empty() {
                    control_delay.push(IntervalPoint {
                        start_s: i.start_s,
                        duration_s: i.duration_s,
                        p50: i.histogram.value_at_quantile(0.5),
                        p99: i.histogram.value_at_quantile(0.99),
                        max: i.histogram.max(),
                    });
                }
            }
        }
        control_delay.sort_by(|a, b| a.start_s.total_cmp(&b.start_s));
        LatencyData {
            phases,
            control_delay,
            command_deadline_ns,
        }
    }
}

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// The percentile label of `nines` (0 → `0%`, 1 → `90%`, 3 → `99.9%`).
pub fn nines_label(nines: f64) -> String {
    let k = nines.round();
    if (nines - k).abs() > 1e-6 || k < 0.0 {
        return String::new();
    }
    match k as u32 {
        0 => "0%".into(),
        1 => "90%".into(),
        n => format!("99.{}%", "9".repeat(n as usize - 2)).replace("99.%", "99%"),
    }
}

/// (nines, latency in µs) along a histogram's percentile distribution, up to
/// q = 1 − 1/count (the last quantile the samples resolve) or [`MAX_NINES`].
pub fn distribution(h: &Histogram<u64>) -> Vec<(f64, f64)> {
    if h.is_empty() {
        return Vec::new();
    }
    let top = (h.len() as f64).log10().clamp(0.0, MAX_NINES);
    let steps = 400;
    let mut pts: Vec<(f64, f64)> = (0..=steps)
        .map(|i| {
            let x = top * i as f64 / steps as f64;
            let q = 1.0 - 10f64.powf(-x);
            (x, h.value_at_quantile(q).max(1) as f64 / 1e3)
        })
        .collect();
    // The maximum at the right end.
    pts.push((top, h.max().max(1) as f64 / 1e3));
    pts
}

/// A log-scale range over `values` (µs), padded, never empty.
fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for v in values.filter(|v| v.is_finite() && *v > 0.0) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (0.1, 10.0);
    }
    let lo = 10f64.powf(lo.log10().floor()).min(lo / 1.5);
    let hi = 10f64.powf(hi.log10().ceil()).max(hi * 1.5);
    (lo, hi.max(lo * 10.0))
}

/// Formats a latency axis value in µs: `0.1`, `1`, `20`, `1000`.
fn us_label(v: &f64) -> String {
    if *v >= 1.0 {
        format!("{v:.0}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// Draws `dir/latency.png`; returns its path. `title` goes in the header line.
pub fn plot_latency(dir: &Path, data: &LatencyData, title: &str) -> Result<PathBuf, PlotError> {
    let path = dir.join("latency.png");
    let mut canvas = vec![0; WIDTH as usize * HEIGHT as usize * 3];
    {
        let root = BitMapBackend::with_buffer(&mut canvas, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&path, e))?;
        let root = root
            .titled(
                &format!("latency per phase  —  {title}"),
                ("sans-serif", 22).into_font().style(FontStyle::Bold),
            )
            .map_err(|e| err(&path, e))?;
        let (top, bottom) = root.split_vertically(HEIGHT / 2 + 10);
        draw_distribution(&top, &path, data)?;
        draw_delay_over_time(&bottom, &path, data)?;
        root.present().map_err(|e| err(&path, e))?;
    }
    crate::runner::plot::save_png(path, &canvas, WIDTH)
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

/// One phase's line: name, colour, (nines, µs) points, and its histogram.
struct PhaseLine<'a> {
    name: &'static str,
    color: RGBColor,
    pts: Vec<(f64, f64)>,
    hist: &'a Histogram<u64>,
}

/// Which figure of an interval a step line shows.
type Pick = fn(&IntervalPoint) -> u64;

fn draw_distribution(area: &Area<'_>, path: &Path, data: &LatencyData) -> Result<(), PlotError> {
    let lines: Vec<PhaseLine<'_>> = PHASE_COLORS
        .iter()
        .filter_map(|(name, color)| {
            let hist = data.phases.get(*name)?;
            let pts = distribution(hist);
            (!pts.is_empty()).then_some(PhaseLine {
                name,
                color: *color,
                pts,
                hist,
            })
        })
        .collect();
    let top = lines
        .iter()
        .filter_map(|l| l.pts.last().map(|p| p.0))
        .fold(1.0f64, f64::max)
        .ceil();
    // The range from the median on (x >= log10 2): the minimum of a phase can be a clock-offset
    // artefact of a few ns that would squash the rest; lower values are drawn at the bottom edge.
    let (ylo, yhi) = log_range(
        lines
            .iter()
            .flat_map(|l| l.pts.iter().filter(|p| p.0 >= 2f64.log10()).map(|p| p.1))
            .chain(data.command_deadline_ns.map(|d| d as f64 / 1e3)),
    );
    let mut chart = ChartBuilder::on(area)
        .caption(
            "percentile distribution (x: percentile, log10(1/(1-q)) \"nines\"; y: latency, log scale)",
            ("sans-serif", 17),
        )
        .margin(12)
        .margin_right(40)
        .x_label_area_size(42)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..top, (ylo..yhi).log_scale())
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("percentile")
        .y_desc("latency (µs)")
        .x_labels(top as usize + 1)
        .x_label_formatter(&|x| nines_label(*x))
        .y_label_formatter(&us_label)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| err(path, e))?;
    if let Some(d) = data.command_deadline_ns {
        let y = d as f64 / 1e3;
        chart
            .draw_series(DashedLineSeries::new(
                vec![(0.0, y), (top, y)],
                8,
                5,
                BLACK.mix(0.6).stroke_width(1),
            ))
            .map_err(|e| err(path, e))?
            .label(format!(
                "command deadline {}",
                crate::runner::supervise::short_ns(d)
            ))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], BLACK.mix(0.6)));
    }
    for PhaseLine {
        name,
        color,
        pts,
        hist: h,
    } in &lines
    {
        let color = *color;
        let p99 = h.value_at_quantile(0.99);
        // Two one-pixel lines a pixel apart read better than plotters' polygonised wide strokes.
        for w in 0..2 {
            let shift = 1.0 + 0.004 * w as f64;
            let series = chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|&(x, y)| (x, (y * shift).clamp(ylo, yhi))),
                    color.stroke_width(1),
                ))
                .map_err(|e| err(path, e))?;
            if w == 0 {
                series
                    .label(format!(
                        "{name}: p50 {}, p99 {}, max {}",
                        crate::runner::supervise::short_ns(h.value_at_quantile(0.5)),
                        crate::runner::supervise::short_ns(p99),
                        crate::runner::supervise::short_ns(h.max())
                    ))
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
                    });
            }
        }
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .position(SeriesLabelPosition::UpperLeft)
        .draw()
        .map_err(|e| err(path, e))?;
    Ok(())
}

fn draw_delay_over_time(area: &Area<'_>, path: &Path, data: &LatencyData) -> Result<(), PlotError> {
    let pts = &data.control_delay;
    let t_end = pts
        .iter()
        .map(|p| p.start_s + p.duration_s)
        .fold(1e-3f64, f64::max);
    let (ylo, yhi) = log_range(
        pts.iter()
            .flat_map(|p| [p.p50 as f64 / 1e3, p.max as f64 / 1e3])
            .chain(data.command_deadline_ns.map(|d| d as f64 / 1e3)),
    );
    // One more decade at the bottom, for the legend (the lines stay above it).
    let ylo = ylo / 10.0;
    let interval = pts.first().map_or(1.0, |p| p.duration_s);
    let mut chart = ChartBuilder::on(area)
        .caption(
            format!(
                "control delay (deadline t_k → command held by the plant) per {} s interval",
                interval
            ),
            ("sans-serif", 17),
        )
        .margin(12)
        .x_label_area_size(42)
        .y_label_area_size(70)
        .build_cartesian_2d(0.0..t_end, (ylo..yhi).log_scale())
        .map_err(|e| err(path, e))?;
    chart
        .configure_mesh()
        .x_desc("t (s)")
        .y_desc("control delay (µs)")
        .y_label_formatter(&us_label)
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| err(path, e))?;
    if let Some(d) = data.command_deadline_ns {
        let y = d as f64 / 1e3;
        chart
            .draw_series(DashedLineSeries::new(
                vec![(0.0, y), (t_end, y)],
                8,
                5,
                BLACK.mix(0.6).stroke_width(1),
            ))
            .map_err(|e| err(path, e))?
            .label(format!(
                "command deadline {} (later: a late command)",
                crate::runner::supervise::short_ns(d)
            ))
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], BLACK.mix(0.6)));
    }
    let step = |f: fn(&IntervalPoint) -> u64| -> Vec<(f64, f64)> {
        pts.iter()
            .flat_map(|p| {
                let v = f(p).max(1) as f64 / 1e3;
                [(p.start_s, v), (p.start_s + p.duration_s, v)]
            })
            .collect()
    };
    let series: [(&str, Pick, RGBColor); 3] = [
        ("max", |p| p.max, RGBColor(214, 39, 40)),
        ("p99", |p| p.p99, RGBColor(255, 127, 14)),
        ("p50", |p| p.p50, RGBColor(31, 119, 180)),
    ];
    for (label, f, color) in series {
        chart
            .draw_series(LineSeries::new(step(f), color.stroke_width(2)))
            .map_err(|e| err(path, e))?
            .label(format!("{label} per interval"))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], color.stroke_width(3))
            });
    }
    chart
        .configure_series_labels()
        .label_font(("sans-serif", 15))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .position(SeriesLabelPosition::LowerRight)
        .draw()
        .map_err(|e| err(path, e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nines_are_labelled_as_percentiles() {
        assert_eq!(nines_label(0.0), "0%");
        assert_eq!(nines_label(1.0), "90%");
        assert_eq!(nines_label(2.0), "99%");
        assert_eq!(nines_label(3.0), "99.9%");
        assert_eq!(nines_label(5.0), "99.999%");
        assert_eq!(nines_label(2.5), "");
    }

    #[test]
    fn the_distribution_rises_and_ends_at_the_max() {
        let mut h = Histogram::<u64>::new_with_bounds(1, 1_000_000, 3).unwrap();
        for k in 0..10_000u64 {
            h.record(1_000 + k % 100).unwrap();
        }
        h.record(500_000).unwrap();
        let d = distribution(&h);
        assert!(d.windows(2).all(|w| w[1].1 >= w[0].1 && w[1].0 >= w[0].0));
        let (x_end, y_end) = *d.last().unwrap();
        assert!((x_end - (10_001f64).log10()).abs() < 1e-9);
        assert!((y_end - 500.0).abs() < 1.0, "{y_end}");
        assert!(distribution(&Histogram::<u64>::new(3).unwrap()).is_empty());
    }

    #[test]
    fn draws_a_png() {
        let dir = std::env::temp_dir().join(format!("fuzzloop-latplot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut phases = BTreeMap::new();
        let mut h = Histogram::<u64>::new(3).unwrap();
        for k in 0..5_000u64 {
            h.record(10_000 + (k * 37) % 3_000).unwrap();
        }
        phases.insert("control_delay".to_string(), h);
        let data = LatencyData {
            phases,
            control_delay: (0..5)
                .map(|k| IntervalPoint {
                    start_s: k as f64,
                    duration_s: 1.0,
                    p50: 11_000,
                    p99: 12_800,
                    max: 20_000 + 1_000 * k,
                })
                .collect(),
            command_deadline_ns: Some(500_000),
        };
        let p = plot_latency(&dir, &data, "test").unwrap();
        assert!(std::fs::metadata(&p).unwrap().len() > 10_000);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
