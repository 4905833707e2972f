//! Log-log line charts of the bench's sweeps (issue 16): `payload-sweep.png` (one-way time
//! against the payload's size, per transport) and `system-size.png` (`Controller::step` against
//! the number of subsystems, per order and method). Each series is a line with a marker at
//! every measured point; points not measured are left out of the line, not drawn as zero.

use std::path::{Path, PathBuf};

use plotters::prelude::*;

use crate::runner::plot::PlotError;

const WIDTH: u32 = 1300;
const HEIGHT: u32 = 820;

/// One line of a chart.
#[derive(Debug, Clone)]
pub struct Series {
    /// Its legend entry.
    pub name: String,
    /// Its colour.
    pub color: RGBColor,
    /// Dashed (a secondary figure, e.g. p99 beside p50).
    pub dashed: bool,
    /// (x, y), both > 0.
    pub points: Vec<(f64, f64)>,
}

/// The colours of successive series.
pub const PALETTE: [RGBColor; 8] = [
    RGBColor(31, 100, 200),
    RGBColor(30, 150, 50),
    RGBColor(214, 39, 40),
    RGBColor(120, 120, 120),
    RGBColor(148, 103, 189),
    RGBColor(255, 127, 14),
    RGBColor(23, 190, 207),
    RGBColor(140, 86, 75),
];

fn err(path: &Path, e: impl std::fmt::Display) -> PlotError {
    PlotError {
        path: path.display().to_string(),
        message: e.to_string(),
    }
}

/// The decade range [10^floor(log lo), 10^ceil(log hi)] of positive values.
fn decades(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for v in values.filter(|v| *v > 0.0 && v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return (1.0, 10.0);
    }
    let lo = 10f64.powf(lo.log10().floor());
    let hi = 10f64.powf(hi.log10().ceil()).max(lo * 10.0);
    (lo, hi)
}

/// Draws `series` on log-log axes into `path`; returns it. `x_fmt` labels the x axis.
pub fn plot_loglog(
    path: &Path,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Series],
    x_fmt: &dyn Fn(&f64) -> String,
) -> Result<PathBuf, PlotError> {
    let (xlo, xhi) = decades(series.iter().flat_map(|s| s.points.iter().map(|p| p.0)));
    let (ylo, yhi) = decades(series.iter().flat_map(|s| s.points.iter().map(|p| p.1)));
    {
        let root = BitMapBackend::new(path, (WIDTH, HEIGHT)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(path, e))?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 20).into_font().style(FontStyle::Bold))
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d((xlo..xhi).log_scale(), (ylo..yhi).log_scale())
            .map_err(|e| err(path, e))?;
        chart
            .configure_mesh()
            .x_desc(x_desc)
            .y_desc(y_desc)
            .x_label_formatter(x_fmt)
            .y_label_formatter(&|v| {
                if *v >= 1.0 {
                    format!("{v:.0}")
                } else {
                    format!("{v}")
                }
            })
            .label_style(("sans-serif", 15))
            .axis_desc_style(("sans-serif", 17))
            .light_line_style(RGBColor(232, 232, 232))
            .bold_line_style(RGBColor(200, 200, 200))
            .draw()
            .map_err(|e| err(path, e))?;
        for s in series.iter().filter(|s| !s.points.is_empty()) {
            let col = s.color;
            let pts = s.points.iter().copied();
            let anno = if s.dashed {
                chart
                    .draw_series(DashedLineSeries::new(pts, 10, 6, col.stroke_width(2)))
                    .map_err(|e| err(path, e))?
            } else {
                chart
                    .draw_series(LineSeries::new(pts, col.stroke_width(3)))
                    .map_err(|e| err(path, e))?
            };
            let dashed = s.dashed;
            anno.label(s.name.clone()).legend(move |(x, y)| {
                let w = if dashed { 2 } else { 3 };
                PathElement::new(vec![(x, y), (x + 30, y)], col.stroke_width(w))
            });
            chart
                .draw_series(s.points.iter().map(|&p| Circle::new(p, 4, col.filled())))
                .map_err(|e| err(path, e))?;
        }
        chart
            .configure_series_labels()
            .label_font(("sans-serif", 15))
            .background_style(WHITE.mix(0.9))
            .border_style(BLACK.mix(0.4))
            .position(SeriesLabelPosition::UpperLeft)
            .margin(12)
            .draw()
            .map_err(|e| err(path, e))?;
        root.present().map_err(|e| err(path, e))?;
    }
    Ok(path.to_path_buf())
}

/// An axis tick of bytes in decimal units (the log axis' decades): `100 B`, `10 kB`, `1 MB`.
pub fn bytes_tick(b: f64) -> String {
    let b = b.round();
    if b >= 1e6 {
        format!("{} MB", b / 1e6)
    } else if b >= 1e3 {
        format!("{} kB", b / 1e3)
    } else {
        format!("{b} B")
    }
}

/// Bytes as `64 B`, `4 KiB`, `1 MiB`.
pub fn bytes_label(b: f64) -> String {
    let b = b.round() as u64;
    if b >= 1 << 20 && b.is_multiple_of(1 << 20) {
        format!("{} MiB", b >> 20)
    } else if b >= 1 << 10 && b.is_multiple_of(1 << 10) {
        format!("{} KiB", b >> 10)
    } else {
        format!("{b} B")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_labelled_in_binary_units_and_axes_span_whole_decades() {
        assert_eq!(bytes_label(64.0), "64 B");
        assert_eq!(bytes_label(4096.0), "4 KiB");
        assert_eq!(bytes_label(4194304.0), "4 MiB");
        assert_eq!(bytes_label(1000.0), "1000 B");
        assert_eq!(bytes_tick(100.0), "100 B");
        assert_eq!(bytes_tick(10_000.0), "10 kB");
        assert_eq!(bytes_tick(1e6), "1 MB");
        assert_eq!(decades([0.8, 2.0, 35.0].into_iter()), (0.1, 100.0));
        assert_eq!(decades(std::iter::empty()), (1.0, 10.0));
    }
}
