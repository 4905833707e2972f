//! Histograms of the benchmark: reading the peers' and daemons' HdrHistogram interval logs,
//! merging them, and writing the bench's own logs.
//!
//! Written into `--out/hlog/` (besides the peers' `timer-baseline.hlog` and
//! `pingpong-<pair>.hlog`, which they write themselves):
//!
//! - `loop-<pair>.hlog`: the pair's loop phases, one interval per phase and round (tag = phase),
//!   in HdrHistogram's interval-log format (`HistogramLogProcessor` reads it);
//! - `<part>-<pair>-<phase>.hgrm`: the percentile distribution of one phase in HdrHistogram's
//!   text format (`outputPercentileDistribution`, values in µs), which HdrHistogram's online
//!   plotter draws: `pingpong-*-one_way`, `loop-*-control_delay`, `loop-*-y_oneway`,
//!   `timer-baseline-wake*`.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use fuzzloop_rt::latency::{Percentiles, read_interval_log_file};
use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2DeflateSerializer;
use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};

use super::loops::PairRuns;
use crate::error::ToolError;

/// A latency histogram (ns).
pub type Hist = Histogram<u64>;

/// An empty histogram that grows as needed (merges happen after the loops, not in them).
pub fn empty() -> Hist {
    // sigfig 3 is always valid: `new` fails only for more than 5 significant digits.
    Histogram::new(3).expect("3 significant digits")
}

/// Adds `h` into `acc` (auto-resizing).
pub fn add(acc: &mut Hist, h: &Hist) {
    // With auto-resize on, adding cannot run out of range.
    let _ = acc.add(h);
}

/// The percentiles of `h` (contract.md's P).
pub fn percentiles(h: &Hist) -> Percentiles {
    Percentiles::from_histogram(h)
}

/// Reads an interval log and merges its intervals per tag.
pub fn read_log(path: &Path) -> Result<BTreeMap<String, Hist>, ToolError> {
    let log = read_interval_log_file(path)
        .map_err(|e| ToolError::Daemon(format!("{}: {e}", path.display())))?;
    let mut out: BTreeMap<String, Hist> = BTreeMap::new();
    for i in &log.intervals {
        let tag = i.tag.clone().unwrap_or_default();
        add(out.entry(tag).or_insert_with(empty), &i.histogram);
    }
    Ok(out)
}

/// `h`'s percentile distribution in HdrHistogram's text format, values scaled to µs.
pub fn hgrm(h: &Hist) -> String {
    let mut s = String::new();
    s.push_str(&format!(
        "{:>12} {:>14} {:>10} {:>14}\n\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    ));
    if !h.is_empty() {
        let mut total = 0u64;
        for v in h.iter_quantiles(5) {
            total += v.count_since_last_iteration();
            let q = v.quantile_iterated_to();
            let value = v.value_iterated_to() as f64 / 1e3;
            if q < 1.0 {
                s.push_str(&format!(
                    "{value:12.3} {q:2.12} {total:10} {:14.2}\n",
                    1.0 / (1.0 - q)
                ));
            } else {
                s.push_str(&format!("{value:12.3} {q:2.12} {total:10}\n"));
            }
        }
    }
    s.push_str(&format!(
        "#[Mean    = {:12.3}, StdDeviation   = {:12.3}]\n",
        h.mean() / 1e3,
        h.stdev() / 1e3
    ));
    s.push_str(&format!(
        "#[Max     = {:12.3}, Total count    = {:12}]\n",
        h.max() as f64 / 1e3,
        h.len()
    ));
    s.push_str(&format!(
        "#[Buckets = {:12}, SubBuckets     = {:12}]\n",
        h.buckets(),
        h.distinct_values()
    ));
    s
}

fn write_hgrm(path: &Path, h: &Hist) -> Result<PathBuf, ToolError> {
    std::fs::write(path, hgrm(h)).map_err(|e| ToolError::io(path, e))?;
    Ok(path.to_path_buf())
}

/// Writes `loop-<pair>.hlog` and the `.hgrm` files (module docs); returns their paths.
pub fn write_logs(
    dir: &Path,
    timer: &BTreeMap<String, Hist>,
    pingpong: &BTreeMap<String, BTreeMap<String, Hist>>,
    loops: &BTreeMap<String, PairRuns>,
) -> Result<Vec<PathBuf>, ToolError> {
    let hdir = dir.join("hlog");
    std::fs::create_dir_all(&hdir).map_err(|e| ToolError::io(&hdir, e))?;
    let mut files = Vec::new();
    for (phase, h) in timer {
        files.push(write_hgrm(
            &hdir.join(format!("timer-baseline-{phase}.hgrm")),
            h,
        )?);
    }
    for (pair, hists) in pingpong {
        if let Some(h) = hists.get("one_way") {
            files.push(write_hgrm(
                &hdir.join(format!("pingpong-{pair}-one_way.hgrm")),
                h,
            )?);
        }
    }
    for (pair, runs) in loops {
        for phase in ["control_delay", "y_oneway"] {
            files.push(write_hgrm(
                &hdir.join(format!("loop-{pair}-{phase}.hgrm")),
                &runs.hist(phase),
            )?);
        }
        let path = hdir.join(format!("loop-{pair}.hlog"));
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(&path).map_err(|e| ToolError::io(&path, e))?,
        );
        let mut builder = IntervalLogWriterBuilder::new();
        builder.add_comment("[Histogram log format version 1.3]");
        builder.add_comment(&format!(
            "fuzzloop bench, closed loop {pair}: values in ns, one interval per phase and round \
             (the interval's start is the round's index in seconds)"
        ));
        let mut ser = V2DeflateSerializer::new();
        {
            let mut w = builder
                .begin_log_with(&mut f, &mut ser)
                .map_err(|e| ToolError::io(&path, e))?;
            for (r, run) in runs.runs.iter().enumerate() {
                for (phase, h) in &run.hists {
                    if h.is_empty() {
                        continue;
                    }
                    w.write_histogram(
                        h,
                        Duration::from_secs(r as u64),
                        Duration::from_secs(1),
                        Tag::new(phase),
                    )
                    .map_err(|e| ToolError::Daemon(format!("{}: {e:?}", path.display())))?;
                }
            }
        }
        f.flush().map_err(|e| ToolError::io(&path, e))?;
        files.push(path);
    }
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hgrm_lists_the_distribution_in_microseconds() {
        let mut h = empty();
        for v in 1..=1000u64 {
            h.record(v * 1_000).unwrap();
        }
        let text = hgrm(&h);
        assert!(text.starts_with("       Value     Percentile TotalCount 1/(1-Percentile)"));
        let last_data = text
            .lines()
            .rfind(|l| !l.is_empty() && !l.starts_with('#') && !l.contains("Value"))
            .unwrap();
        let cols: Vec<&str> = last_data.split_whitespace().collect();
        assert_eq!(cols[2], "1000", "{last_data}");
        assert!(
            (cols[0].parse::<f64>().unwrap() - 1000.0).abs() < 1.0,
            "{last_data}"
        );
        assert!(text.contains("Total count    =         1000"), "{text}");
        let mut a = empty();
        add(&mut a, &h);
        add(&mut a, &h);
        assert_eq!(percentiles(&a).count, 2000);
        assert_eq!(percentiles(&a).p50, percentiles(&h).p50);
    }
}
