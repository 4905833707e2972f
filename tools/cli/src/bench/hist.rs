//! Histograms of the benchmark: reading the peers' and daemons' HdrHistogram interval logs,
//! merging them, and writing the bench's own logs.
//!
//! Written into `--out/hlog/` (besides the peers' `timer-baseline.hlog` and
//! `pingpong-<pair>.hlog`, which they write themselves):
//!
//! - `loop-<pair>.hlog`: the pair's loop phases, one interval per phase and round (tag = phase),
//!   in HdrHistogram's interval-log format (`HistogramLogProcessor` reads it);
//! - `<part>-<pair>-<phase>.hgrm`: the percentile distribution of one phase in HdrHistogram's
//!   text format, values in µs, which HdrHistogram's online plotter draws:
//!   `pingpong-*-one_way`, `loop-*-control_delay`, `loop-*-y_oneway`, `timer-baseline-wake*`.
//!   Each is what HdrHistogram's Java tool prints for the log and tag it comes from
//!   (`HistogramLogProcessor -i hlog/loop-<pair>.hlog -tag control_delay -outputValueUnitRatio
//!   1000`, without the tool's `#[StartTime ..]` line): the log's intervals of that tag are added
//!   up as the tool adds them ([`java_accumulate`]) and written by the rules of its
//!   `outputPercentileDistribution` ([`percentile_distribution`]).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Duration;

use fuzzloop_rt::latency::{
    LOG_FORMAT_VERSION, LOG_LEGEND, Percentiles, java_accumulate, percentile_distribution,
    read_interval_log_file, write_interval,
};
use hdrhistogram::Histogram;
use hdrhistogram::serialization::V2DeflateSerializer;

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

/// Reads an interval log and merges its intervals per tag, as HdrHistogram's Java
/// `HistogramLogProcessor -tag` does ([`java_accumulate`]: the first interval's shape, growing).
pub fn read_log(path: &Path) -> Result<BTreeMap<String, Hist>, ToolError> {
    let log = read_interval_log_file(path)
        .map_err(|e| ToolError::Daemon(format!("{}: {e}", path.display())))?;
    let mut tags: Vec<String> = Vec::new();
    for i in &log.intervals {
        let tag = i.tag.clone().unwrap_or_default();
        if !tags.contains(&tag) {
            tags.push(tag);
        }
    }
    let mut out: BTreeMap<String, Hist> = BTreeMap::new();
    for tag in tags {
        let of_tag = log
            .intervals
            .iter()
            .filter(|i| i.tag.as_deref().unwrap_or("") == tag)
            .map(|i| &i.histogram);
        let acc = java_accumulate(of_tag)
            .map_err(|e| ToolError::Daemon(format!("{}: {e}", path.display())))?;
        out.insert(tag, acc.unwrap_or_else(empty));
    }
    Ok(out)
}

/// `h`'s percentile distribution in HdrHistogram's text format, values in µs: Java's
/// `outputPercentileDistribution(out, 5, 1000.0)` ([`percentile_distribution`]).
pub fn hgrm(h: &Hist) -> String {
    percentile_distribution(h, 5, 1e3)
}

fn write_hgrm(path: &Path, h: &Hist) -> Result<PathBuf, ToolError> {
    std::fs::write(path, hgrm(h)).map_err(|e| ToolError::io(path, e))?;
    Ok(path.to_path_buf())
}

/// The phases' histograms of each round of one pair's closed loop, in round order.
pub type Rounds<'a> = Vec<&'a BTreeMap<String, Hist>>;

/// Writes `loop-<pair>.hlog` and the `.hgrm` files (module docs); returns their paths.
pub fn write_logs(
    dir: &Path,
    timer: &BTreeMap<String, Hist>,
    pingpong: &BTreeMap<String, BTreeMap<String, Hist>>,
    loops: &BTreeMap<String, Rounds<'_>>,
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
        let path = hdir.join(format!("loop-{pair}.hlog"));
        let mut f = std::io::BufWriter::new(
            std::fs::File::create(&path).map_err(|e| ToolError::io(&path, e))?,
        );
        write_loop_log(&mut f, pair, runs)
            .and_then(|()| f.flush().map_err(fuzzloop_rt::RtError::from))
            .map_err(|e| ToolError::Daemon(format!("{}: {e}", path.display())))?;
        drop(f);
        // The .hgrm files from the log just written, as the Java tool reads it.
        let back = read_log(&path)?;
        for phase in ["control_delay", "y_oneway"] {
            let h = back.get(phase).cloned().unwrap_or_else(empty);
            files.push(write_hgrm(
                &hdir.join(format!("loop-{pair}-{phase}.hgrm")),
                &h,
            )?);
        }
        files.push(path);
    }
    Ok(files)
}

/// `loop-<pair>.hlog`: one interval per phase and round, in HdrHistogram's interval-log format
/// with the Java writer's header and legend line (`fuzzloop_rt::latency::write_interval`).
fn write_loop_log<W: Write>(
    out: &mut W,
    pair: &str,
    runs: &[&BTreeMap<String, Hist>],
) -> Result<(), fuzzloop_rt::RtError> {
    writeln!(out, "#[Histogram log format version {LOG_FORMAT_VERSION}]")?;
    writeln!(
        out,
        "#fuzzloop bench, closed loop {pair}: values in ns, one interval per phase and round \
         (the interval's start is the round's index in seconds); Interval_Max in ms (ns / 1e6)"
    )?;
    writeln!(
        out,
        "#every interval is tagged: read one phase at a time, `HistogramLogProcessor -i FILE -tag PHASE`"
    )?;
    writeln!(out, "{LOG_LEGEND}")?;
    let mut ser = V2DeflateSerializer::new();
    let mut scratch = Vec::new();
    for (r, hists) in runs.iter().enumerate() {
        for (phase, h) in *hists {
            if h.is_empty() {
                continue;
            }
            write_interval(
                out,
                &mut ser,
                &mut scratch,
                Some(phase),
                Duration::from_secs(r as u64),
                Duration::from_secs(1),
                h,
            )?;
        }
    }
    Ok(())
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
        // Java's footer: the sub-bucket count (2048 at 3 digits), not the counts array's length.
        assert!(text.contains("SubBuckets     =         2048]"), "{text}");
        // The rows of Java's iteration: 0 %, then ten steps to 50 %, five to 75 %, ...
        let levels: Vec<&str> = text
            .lines()
            .filter(|l| !l.starts_with('#') && !l.contains("Value") && !l.is_empty())
            .map(|l| l.split_whitespace().nth(1).unwrap())
            .take(8)
            .collect();
        assert_eq!(
            levels,
            [
                "0.000000000000",
                "0.100000000000",
                "0.200000000000",
                "0.300000000000",
                "0.400000000000",
                "0.500000000000",
                "0.550000000000",
                "0.600000000000"
            ]
        );
        let mut a = empty();
        add(&mut a, &h);
        add(&mut a, &h);
        assert_eq!(percentiles(&a).count, 2000);
        assert_eq!(percentiles(&a).p50, percentiles(&h).p50);
    }
}
