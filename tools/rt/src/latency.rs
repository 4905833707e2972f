//! Per-tick latency recording: pre-sized histograms, per-tick sample buffers, and HdrHistogram
//! interval logs.
//!
//! Everything the loop records is allocated before the first tick and never grows:
//!
//! - [`LatencyHistogram`] wraps an `hdrhistogram::Histogram<u64>` built with
//!   `new_with_bounds(1, max_ns, 3)`, which has auto-resize off: its counts array is sized once for
//!   values 1..=max_ns at 3 significant digits (0.1 % resolution) and `record` never allocates. A
//!   value above `max_ns` is clamped to `max_ns` and counted as [`saturated`](LatencyHistogram::saturated);
//!   0 (a deadline met to the nanosecond) is recorded as 1 and counted as
//!   [`zeros`](LatencyHistogram::zeros). `record` never panics.
//! - [`LatencySet`] is a named set of phases (fuzzloop's are [`PHASES`]: `wake`, `y_oneway`,
//!   `compute`, `v_oneway`, `control_delay`, but any names do), each with its histogram and a
//!   per-tick buffer of `(at_ns, value_ns)` [`Sample`]s whose capacity is fixed at construction.
//!   Once a buffer is full, further values still go into the histogram but are no longer stored
//!   raw; they are counted in [`Phase::dropped`].
//!
//! After the loop (never per tick), the raw samples are written:
//!
//! - as an HdrHistogram **interval log** ([`LatencySet::write_interval_log`]): the format of the
//!   Java `HistogramLogWriter` (its header, the legend line [`LOG_LEGEND`], one line per
//!   interval), readable by `HistogramLogProcessor` and the other HdrHistogram tools. One interval
//!   per second by default, each phase's intervals tagged with the phase name
//!   (`Tag=wake,0.000,1.000,<max ms>,<base64 V2 deflate histogram>`), all in one `.hlog` file.
//!   Values are nanoseconds; `Interval_Max` is in ms, as the Java writer divides it
//!   ([`MAX_VALUE_DIVISOR`]). Since every interval is tagged, the Java tool reads one phase per
//!   run: `HistogramLogProcessor -i plant.hlog -tag control_delay`.
//! - [`percentile_distribution`] renders a histogram as the Java `outputPercentileDistribution`
//!   does (the `.hgrm` text), and [`java_accumulate`] adds intervals up as the Java tool does, so
//!   that the two give the tool's output for a log and tag.
//! - as CSV for plotting latency against time ([`LatencySet::write_samples_csv`]).
//!
//! [`read_interval_log`] reads a log back, and [`IntervalLog::percentiles_by_tag`] /
//! [`merge_percentiles`] summarise one or several logs (the two daemons') per phase as
//! [`Percentiles`], the `P` object of `contract.md`'s `latency_ns`.
//!
//! ```
//! use fuzzloop_rt::latency::{LatencySet, IntervalLogOptions, read_interval_log};
//!
//! let mut set = LatencySet::new(&["wake", "compute"], 1_000_000_000, 10_000).unwrap();
//! let wake = set.id("wake").unwrap();
//! for k in 0..3_000u64 {
//!     set.record(wake, k * 1_000_000, 20_000 + k % 7); // one value per 1 ms tick
//! }
//! let mut log = Vec::new();
//! set.write_interval_log(&mut log, &IntervalLogOptions::new(0)).unwrap();
//! let back = read_interval_log(&log).unwrap().percentiles_by_tag().unwrap();
//! assert_eq!(back["wake"].count, 3_000);
//! ```

use crate::error::RtError;
use hdrhistogram::Histogram;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry, Tag};
use hdrhistogram::serialization::{Deserializer, Serializer, V2DeflateSerializer};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::Write;
use std::time::{Duration, SystemTime};

/// Significant decimal digits of every latency histogram: 3, i.e. 0.1 % resolution (values below
/// 2048 ns are exact).
pub const SIGFIG: u8 = 3;

/// A default largest trackable latency: 1 s. A histogram with this bound holds about 190 KiB.
pub const DEFAULT_MAX_NS: u64 = 1_000_000_000;

/// The interval-log format version written in the header (`#[Histogram log format version 1.3]`).
pub const LOG_FORMAT_VERSION: &str = "1.3";

/// The legend line HdrHistogram's Java `HistogramLogWriter` writes before the first interval.
pub const LOG_LEGEND: &str =
    "\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\"";

/// What the Java writer divides an interval's largest value by for `Interval_Max`: ns to ms.
pub const MAX_VALUE_DIVISOR: f64 = 1e6;

/// The phase names fuzzloop records, as `contract.md`'s `latency_ns` names them.
pub const PHASES: [&str; 5] = ["wake", "y_oneway", "compute", "v_oneway", "control_delay"];

/// The summary of a latency distribution, in integer nanoseconds: `contract.md`'s `P`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Percentiles {
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// 99.99th percentile.
    pub p9999: u64,
    /// Largest value.
    pub max: u64,
    /// Number of values.
    pub count: u64,
}

impl Percentiles {
    /// The percentiles of a histogram (all zero for an empty one). A percentile is the value at or
    /// below which that fraction of the values lie, as hdrhistogram's `value_at_quantile` gives it
    /// (the highest value equivalent to the bucket, within the histogram's 0.1 %).
    pub fn from_histogram(h: &Histogram<u64>) -> Self {
        if h.is_empty() {
            return Percentiles::default();
        }
        let mut q = h.value_at_quantiles([0.5, 0.9, 0.99, 0.999, 0.9999]);
        let mut next = || q.next().unwrap_or(0);
        Percentiles {
            p50: next(),
            p90: next(),
            p99: next(),
            p999: next(),
            p9999: next(),
            max: h.max(),
            count: h.len(),
        }
    }
}

/// A latency histogram that cannot resize: `new_with_bounds(1, max_ns, 3)`.
#[derive(Debug, Clone)]
pub struct LatencyHistogram {
    hist: Histogram<u64>,
    max_ns: u64,
    saturated: u64,
    zeros: u64,
}

impl LatencyHistogram {
    /// A histogram for values 1..=`max_ns` (`max_ns` ≥ 2), allocated now and never again.
    pub fn new(max_ns: u64) -> Result<Self, RtError> {
        let hist = Histogram::<u64>::new_with_bounds(1, max_ns, SIGFIG).map_err(|e| {
            RtError::Histogram {
                max_ns,
                reason: format!("{e:?}"),
            }
        })?;
        Ok(LatencyHistogram {
            hist,
            max_ns,
            saturated: 0,
            zeros: 0,
        })
    }

    /// Records one value. Never allocates, never panics: a value above `max_ns` is recorded as
    /// `max_ns` and counted as saturated, 0 is recorded as 1 and counted in `zeros`.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        let v = if ns > self.max_ns {
            self.saturated += 1;
            self.max_ns
        } else if ns == 0 {
            self.zeros += 1;
            1
        } else {
            ns
        };
        // In range by construction, so this cannot fail; should it, the value is lost, not the loop.
        let _ = self.hist.record(v);
    }

    /// The summary of what was recorded.
    pub fn percentiles(&self) -> Percentiles {
        Percentiles::from_histogram(&self.hist)
    }

    /// How many values were above `max_ns` and recorded as `max_ns`.
    pub fn saturated(&self) -> u64 {
        self.saturated
    }

    /// How many values were 0 and recorded as 1.
    pub fn zeros(&self) -> u64 {
        self.zeros
    }

    /// How many values were recorded.
    pub fn count(&self) -> u64 {
        self.hist.len()
    }

    /// The largest value recorded as itself.
    pub fn max_ns(&self) -> u64 {
        self.max_ns
    }

    /// The underlying histogram (for merging or serialising it).
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.hist
    }

    /// Forgets all values (keeps the allocation).
    pub fn reset(&mut self) {
        self.hist.reset();
        self.saturated = 0;
        self.zeros = 0;
    }

    /// The value as it is recorded: clamped to 1..=max_ns.
    fn clamp(&self, ns: u64) -> u64 {
        ns.clamp(1, self.max_ns)
    }
}

/// One raw per-tick value: when it was taken and what it was.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Sample {
    /// The instant the value belongs to (clock nanoseconds, typically the tick's deadline).
    pub at_ns: u64,
    /// The latency in nanoseconds, as measured (not clamped).
    pub value_ns: u64,
}

/// One named phase of a [`LatencySet`]: a histogram plus the raw per-tick values.
#[derive(Debug, Clone)]
pub struct Phase {
    name: String,
    hist: LatencyHistogram,
    samples: Vec<Sample>,
    dropped: u64,
}

impl Phase {
    /// The phase's name (also its interval-log tag).
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The histogram of every value recorded.
    pub fn histogram(&self) -> &LatencyHistogram {
        &self.hist
    }

    /// The raw values kept (at most the capacity given at construction), in recording order.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// How many values went into the histogram but not into the full raw buffer (they are missing
    /// from the interval log and the CSV).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    #[inline]
    fn record(&mut self, at_ns: u64, value_ns: u64) {
        self.hist.record(value_ns);
        // `push` below capacity does not allocate; at capacity we stop storing.
        if self.samples.len() < self.samples.capacity() {
            self.samples.push(Sample { at_ns, value_ns });
        } else {
            self.dropped += 1;
        }
    }
}

/// The index of a phase in a [`LatencySet`], looked up once by name before the loop.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct PhaseId(usize);

/// A named set of latency phases, each with a pre-sized histogram and a pre-allocated per-tick
/// buffer.
#[derive(Debug, Clone)]
pub struct LatencySet {
    phases: Vec<Phase>,
}

/// How [`LatencySet::write_interval_log`] cuts and stamps the intervals.
#[derive(Debug, Clone, PartialEq)]
pub struct IntervalLogOptions {
    /// The clock instant (ns) at which interval 0 begins: the run's start (the ticker's tick 0).
    pub start_ns: u64,
    /// The length of one interval in nanoseconds (default 1 s). At least 1.
    pub interval_ns: u64,
    /// The wall-clock time of `start_ns`, written as the log's `StartTime` and `BaseTime` so that
    /// interval timestamps are seconds since the run started. Without it the timestamps are still
    /// seconds since `start_ns` but the log has no time of day.
    pub wall_start: Option<SystemTime>,
    /// Free-text comment lines for the log's header (e.g. the daemon and the config).
    pub comments: Vec<String>,
}

impl IntervalLogOptions {
    /// One-second intervals from `start_ns`, no wall time, no comments.
    pub fn new(start_ns: u64) -> Self {
        IntervalLogOptions {
            start_ns,
            interval_ns: 1_000_000_000,
            wall_start: None,
            comments: Vec::new(),
        }
    }
}

impl LatencySet {
    /// A set with one phase per name, each histogram bounded by `max_ns` and each raw buffer
    /// holding up to `capacity` samples (e.g. the run's tick count). Names must be unique, non-empty
    /// and usable as interval-log tags (no `,`, space, CR or LF).
    pub fn new(names: &[&str], max_ns: u64, capacity: usize) -> Result<Self, RtError> {
        let mut phases: Vec<Phase> = Vec::with_capacity(names.len());
        for &name in names {
            if name.is_empty() || Tag::new(name).is_none() {
                return Err(RtError::PhaseName {
                    name: name.to_string(),
                    reason: "must be non-empty, without `,`, spaces or line breaks (it is an interval-log tag)".into(),
                });
            }
            if phases.iter().any(|p| p.name == name) {
                return Err(RtError::PhaseName {
                    name: name.to_string(),
                    reason: "given twice".into(),
                });
            }
            let mut samples = Vec::with_capacity(capacity);
            // Mapped now, not by page faults in the loop.
            crate::memory::prefault(&mut samples);
            phases.push(Phase {
                name: name.to_string(),
                hist: LatencyHistogram::new(max_ns)?,
                samples,
                dropped: 0,
            });
        }
        Ok(LatencySet { phases })
    }

    /// The id of the phase called `name`; look it up before the loop, not per tick.
    pub fn id(&self, name: &str) -> Option<PhaseId> {
        self.phases.iter().position(|p| p.name == name).map(PhaseId)
    }

    /// Records `value_ns` for the phase at instant `at_ns`. Never allocates or panics (an id from
    /// another set that is out of range is ignored).
    #[inline]
    pub fn record(&mut self, id: PhaseId, at_ns: u64, value_ns: u64) {
        if let Some(p) = self.phases.get_mut(id.0) {
            p.record(at_ns, value_ns);
        } else {
            debug_assert!(false, "PhaseId {} out of range", id.0);
        }
    }

    /// The phase with this id.
    pub fn phase(&self, id: PhaseId) -> Option<&Phase> {
        self.phases.get(id.0)
    }

    /// The phase called `name`.
    pub fn get(&self, name: &str) -> Option<&Phase> {
        self.phases.iter().find(|p| p.name == name)
    }

    /// All phases, in construction order.
    pub fn phases(&self) -> &[Phase] {
        &self.phases
    }

    /// The `q` quantile (`0.99`) of each phase in `ids` into `out` (0 for an unknown id), for a
    /// status line; allocates nothing.
    pub fn quantiles_into(&self, ids: &[PhaseId], q: f64, out: &mut [u64]) {
        for (o, id) in out.iter_mut().zip(ids) {
            *o = self
                .phase(*id)
                .map_or(0, |p| p.histogram().histogram().value_at_quantile(q));
        }
    }

    /// The bytes one tick's raw samples take, one per phase (their share of the memory reserved,
    /// and pre-faulted, before the loop).
    pub fn bytes_per_tick(&self) -> usize {
        self.phases.len() * std::mem::size_of::<Sample>()
    }

    /// Every phase's percentiles, by name (serialises as `latency_ns`).
    pub fn percentiles(&self) -> BTreeMap<String, Percentiles> {
        self.phases
            .iter()
            .map(|p| (p.name.clone(), p.hist.percentiles()))
            .collect()
    }

    /// Writes the raw samples as an HdrHistogram interval log: intervals of `opts.interval_ns`
    /// from `opts.start_ns`, each phase's intervals tagged with its name, in order of start time.
    /// Intervals without a value are not written. Values are clamped as the histogram clamps
    /// them; samples before `start_ns` fall into interval 0. A header comment lists, per phase,
    /// how many values were dropped from the raw buffer (and so are missing from the log).
    pub fn write_interval_log<W: Write>(
        &self,
        out: &mut W,
        opts: &IntervalLogOptions,
    ) -> Result<(), RtError> {
        let interval_ns = opts.interval_ns.max(1);
        // Each phase's samples sorted by time (they are recorded in order; this is cheap insurance).
        let sorted: Vec<Vec<Sample>> = self
            .phases
            .iter()
            .map(|p| {
                let mut s = p.samples.clone();
                s.sort_by_key(|x| x.at_ns);
                s
            })
            .collect();
        let bucket = |s: &Sample| s.at_ns.saturating_sub(opts.start_ns) / interval_ns;

        // The header as HdrHistogram's Java `HistogramLogWriter` writes it: comments, StartTime,
        // BaseTime, the format version and the legend line.
        writeln!(out, "#[Histogram log format version {LOG_FORMAT_VERSION}]")?;
        for c in [
            "fuzzloop latency log: values in nanoseconds, one tag per phase; timestamps in seconds since the run's start",
            "Interval_Max is in milliseconds (the interval's largest value in ns / 1e6), as HdrHistogram's Java writer has it",
            "every interval is tagged: read one phase at a time, `HistogramLogProcessor -i FILE -tag PHASE -outputValueUnitRatio 1000` (µs)",
        ] {
            writeln!(out, "#{c}")?;
        }
        for c in &opts.comments {
            for line in c.lines() {
                writeln!(out, "#{line}")?;
            }
        }
        for p in &self.phases {
            writeln!(
                out,
                "#phase {}: {} values, {} saturated at {} ns, {} not in this log (raw buffer full)",
                p.name,
                p.hist.count(),
                p.hist.saturated(),
                p.hist.max_ns(),
                p.dropped
            )?;
        }
        if let Some(wall) = opts.wall_start {
            let s = wall
                .duration_since(SystemTime::UNIX_EPOCH)
                .unwrap_or_default()
                .as_secs_f64();
            writeln!(
                out,
                "#[StartTime: {} (seconds since epoch)]",
                java_fixed(s, 3)
            )?;
            writeln!(
                out,
                "#[BaseTime: {} (seconds since epoch)]",
                java_fixed(s, 3)
            )?;
        }
        writeln!(out, "{LOG_LEGEND}")?;
        let mut serializer = V2DeflateSerializer::new();
        let mut encoded = Vec::new();

        let mut cursor = vec![0usize; sorted.len()];
        let mut scratch: Vec<Histogram<u64>> = self
            .phases
            .iter()
            .map(|p| p.hist.histogram().clone())
            .collect();
        loop {
            // The earliest interval any phase still has values in.
            let next = sorted
                .iter()
                .zip(&cursor)
                .filter_map(|(s, &c)| s.get(c).map(bucket))
                .min();
            let Some(b) = next else { break };
            for (i, p) in self.phases.iter().enumerate() {
                let h = &mut scratch[i];
                h.reset();
                let s = &sorted[i];
                while let Some(x) = s.get(cursor[i]).filter(|x| bucket(x) == b) {
                    let _ = h.record(p.hist.clamp(x.value_ns));
                    cursor[i] += 1;
                }
                if h.is_empty() {
                    continue;
                }
                write_interval(
                    out,
                    &mut serializer,
                    &mut encoded,
                    Some(&p.name),
                    Duration::from_nanos(b.saturating_mul(interval_ns)),
                    Duration::from_nanos(interval_ns),
                    h,
                )?;
            }
        }
        Ok(())
    }

    /// Writes [`write_interval_log`](Self::write_interval_log) to a file (created or truncated).
    pub fn write_interval_log_file(
        &self,
        path: &std::path::Path,
        opts: &IntervalLogOptions,
    ) -> Result<(), RtError> {
        // Through its reserved room, never cut (crate::out_dir::write_file).
        crate::out_dir::write_file(path, |mut w| {
            self.write_interval_log(&mut w, opts)
                .map_err(std::io::Error::other)
        })?;
        Ok(())
    }

    /// Writes the raw samples as CSV for plotting latency against time: a header
    /// `phase,t_s,value_ns`, then one row per sample, phase by phase, with `t_s` the seconds since
    /// `start_ns` (negative before it) and `value_ns` the measured value (not clamped).
    pub fn write_samples_csv<W: Write>(&self, out: &mut W, start_ns: u64) -> Result<(), RtError> {
        writeln!(out, "phase,t_s,value_ns")?;
        for p in &self.phases {
            for s in &p.samples {
                let t_s = (s.at_ns as f64 - start_ns as f64) / 1e9;
                writeln!(out, "{},{},{}", p.name, t_s, s.value_ns)?;
            }
        }
        Ok(())
    }
}

/// Writes one interval line as HdrHistogram's Java `HistogramLogWriter` does:
/// `[Tag=<tag>,]<start s>,<length s>,<max / 1e6>,<base64 V2-deflate histogram>`, the three numbers
/// with three decimals ([`java_fixed`]) and `Interval_Max` in ms ([`MAX_VALUE_DIVISOR`]).
/// `encoded` is scratch space, reused between calls.
pub fn write_interval<W: Write>(
    out: &mut W,
    serializer: &mut V2DeflateSerializer,
    encoded: &mut Vec<u8>,
    tag: Option<&str>,
    start: Duration,
    length: Duration,
    h: &Histogram<u64>,
) -> Result<(), RtError> {
    use base64::Engine as _;
    if let Some(t) = tag {
        if Tag::new(t).is_none() || t.is_empty() {
            return Err(RtError::Log(format!("`{t}` cannot be an interval tag")));
        }
        write!(out, "Tag={t},")?;
    }
    encoded.clear();
    serializer
        .serialize(h, encoded)
        .map_err(|e| RtError::Log(format!("cannot encode an interval: {e:?}")))?;
    writeln!(
        out,
        "{},{},{},{}",
        java_fixed(start.as_secs_f64(), 3),
        java_fixed(length.as_secs_f64(), 3),
        java_fixed(h.max() as f64 / MAX_VALUE_DIVISOR, 3),
        base64::engine::general_purpose::STANDARD.encode(&encoded)
    )?;
    Ok(())
}

/// `x` with `decimals` decimals as Java's `String.format("%.Nf")` prints it: the shortest decimal
/// that reads back as `x`, rounded half up (Rust's `{:.N}` rounds the exact binary value instead,
/// so 0.0015 gives 0.001 there and 0.002 in Java). Non-finite values print as Java does
/// (`NaN`, `Infinity`, `-Infinity`).
pub fn java_fixed(x: f64, decimals: usize) -> String {
    if x.is_nan() {
        return "NaN".into();
    }
    if x.is_infinite() {
        return if x > 0.0 { "Infinity" } else { "-Infinity" }.into();
    }
    // Shortest round-trip digits and exponent: `{:e}` gives d.ddddde±x.
    let sci = format!("{:e}", x.abs());
    let (mantissa, exp) = sci.split_once('e').unwrap_or((&sci, "0"));
    let exp: i64 = exp.parse().unwrap_or(0);
    let mut digits: Vec<u8> = mantissa
        .bytes()
        .filter(u8::is_ascii_digit)
        .map(|b| b - b'0')
        .collect();
    // Value = 0.d1d2d3... × 10^(exp + 1): `point` digits before the decimal point.
    let mut point = exp + 1;
    // Pad so that there are digits for every integer place and `decimals` fraction places + 1.
    if point <= 0 {
        let lead = (-point) as usize + 1;
        let mut v = vec![0u8; lead];
        v.extend_from_slice(&digits);
        digits = v;
        point = 1;
    }
    let keep = point as usize + decimals;
    if digits.len() < keep + 1 {
        digits.resize(keep + 1, 0);
    }
    let round_up = digits[keep] >= 5;
    digits.truncate(keep);
    if round_up {
        let mut i = keep;
        loop {
            if i == 0 {
                digits.insert(0, 1);
                point += 1;
                break;
            }
            i -= 1;
            if digits[i] == 9 {
                digits[i] = 0;
            } else {
                digits[i] += 1;
                break;
            }
        }
    }
    let point = point as usize;
    let int: String = digits[..point]
        .iter()
        .map(|d| char::from(b'0' + d))
        .collect();
    let int = int.trim_start_matches('0');
    let int = if int.is_empty() { "0" } else { int };
    let frac: String = digits[point..]
        .iter()
        .map(|d| char::from(b'0' + d))
        .collect();
    let negative = x < 0.0 && digits.iter().any(|&d| d != 0);
    let sign = if negative { "-" } else { "" };
    if decimals == 0 {
        format!("{sign}{int}")
    } else {
        format!("{sign}{int}.{frac}")
    }
}

/// `%<width>.<decimals>f` in Java: [`java_fixed`] right-aligned in `width` characters.
fn java_width(x: f64, width: usize, decimals: usize) -> String {
    format!("{:>width$}", java_fixed(x, decimals))
}

/// The histograms `hs` added up as HdrHistogram's Java `HistogramLogProcessor` adds a log's
/// intervals: into a copy of the first one's shape (its bounds and precision), emptied and made
/// auto-resizing. `None` when `hs` is empty.
pub fn java_accumulate<'a>(
    hs: impl IntoIterator<Item = &'a Histogram<u64>>,
) -> Result<Option<Histogram<u64>>, RtError> {
    let mut acc: Option<Histogram<u64>> = None;
    for h in hs {
        let a = acc.get_or_insert_with(|| {
            let mut a = h.clone();
            a.reset();
            a.auto(true);
            a
        });
        a.add(h)
            .map_err(|e| RtError::Log(format!("cannot add an interval: {e:?}")))?;
    }
    Ok(acc)
}

/// HdrHistogram's percentile distribution text (the `.hgrm` format), written by the rules of the
/// Java `AbstractHistogram.outputPercentileDistribution(out, ticksPerHalfDistance,
/// outputValueUnitScalingRatio)`, so that it reads the same as `HistogramLogProcessor`'s output
/// for the same histogram:
///
/// - a header `Value Percentile TotalCount 1/(1-Percentile)` and an empty line;
/// - one row per percentile tick: the ticks start at 0 % and step by 100 / (`ticks` · 2^(k+1)) %
///   where k = ⌊log₂(100 / (100 − level))⌋ (`ticks` steps per halving of the distance to
///   100 %); a tick's row is at the first recorded value whose cumulative share reaches the tick,
///   shows the highest value equivalent to it divided by `unit_ratio` with as many decimals as the
///   histogram has significant digits, the tick level (not the share reached) as a fraction, the
///   cumulative count and 1/(1 − level); several ticks reached at one value give several rows,
///   except at the largest value, which gives one, then a last row at 100 % without the last
///   column;
/// - the footer `#[Mean = .., StdDeviation = ..]`, `#[Max = .., Total count = ..]`,
///   `#[Buckets = .., SubBuckets = ..]`, the mean and deviation taken over each value's median
///   equivalent, as Java does, and SubBuckets the count per bucket (2048 at 3 digits), not the
///   histogram's array length.
///
/// Numbers are formatted as Java's `Formatter` does ([`java_fixed`]). `ticks` of 0 is taken as 1.
pub fn percentile_distribution(h: &Histogram<u64>, ticks: u32, unit_ratio: f64) -> String {
    use std::fmt::Write as _;
    let ticks = u64::from(ticks.max(1));
    let digits = usize::from(h.sigfig());
    let mut s = String::new();
    let _ = write!(
        s,
        "{:>12} {:>14} {:>10} {:>14}\n\n",
        "Value", "Percentile", "TotalCount", "1/(1-Percentile)"
    );
    let total = h.len();
    if total > 0 {
        let mut level = 0.0f64;
        let mut cumulative = 0u64;
        let mut last_value = 0u64;
        'values: for v in h.iter_recorded() {
            cumulative += v.count_at_value();
            let value = h.highest_equivalent(v.value_iterated_to());
            last_value = value;
            let share = (100.0 * cumulative as f64) / total as f64;
            while share >= level {
                let q = level / 100.0;
                let _ = writeln!(
                    s,
                    "{} {} {:>10} {}",
                    java_width(value as f64 / unit_ratio, 12, digits),
                    java_fixed(q, 12),
                    cumulative,
                    java_width(1.0 / (1.0 - q), 14, 2)
                );
                // Java's PercentileIterator.incrementIterationLevel, operation for operation.
                let halvings = ((100.0 / (100.0 - level)).ln() / 2f64.ln()) as i64 + 1;
                let reporting_ticks =
                    ticks.saturating_mul(2f64.powi(halvings.clamp(0, 62) as i32) as u64);
                level += 100.0 / reporting_ticks as f64;
                if cumulative >= total {
                    break 'values;
                }
            }
        }
        let _ = writeln!(
            s,
            "{} {} {:>10}",
            java_width(last_value as f64 / unit_ratio, 12, digits),
            java_fixed(1.0, 12),
            total
        );
    }
    let (mean, sd) = java_mean_sd(h);
    let _ = writeln!(
        s,
        "#[Mean    = {}, StdDeviation   = {}]",
        java_width(mean / unit_ratio, 12, digits),
        java_width(sd / unit_ratio, 12, digits)
    );
    let _ = writeln!(
        s,
        "#[Max     = {}, Total count    = {:>12}]",
        java_width(h.max() as f64 / unit_ratio, 12, digits),
        total
    );
    let _ = writeln!(
        s,
        "#[Buckets = {:>12}, SubBuckets     = {:>12}]",
        h.buckets(),
        sub_bucket_count(h.sigfig())
    );
    s
}

/// The sub-bucket count of a histogram with `sigfig` significant digits, as Java computes it:
/// 2^⌈log₂(2·10^sigfig)⌉ (2048 at 3 digits).
fn sub_bucket_count(sigfig: u8) -> u64 {
    let largest_single_unit = 2.0 * 10f64.powi(i32::from(sigfig));
    let magnitude = (largest_single_unit.ln() / 2f64.ln()).ceil() as u32;
    1u64 << magnitude.min(62)
}

/// Java's `getMean` and `getStdDeviation`: over each recorded value's median equivalent, in
/// ascending order. 0 for an empty histogram.
fn java_mean_sd(h: &Histogram<u64>) -> (f64, f64) {
    let total = h.len();
    if total == 0 {
        return (0.0, 0.0);
    }
    let mut sum = 0.0;
    for v in h.iter_recorded() {
        sum += h.median_equivalent(v.value_iterated_to()) as f64 * v.count_at_value() as f64;
    }
    let mean = sum / total as f64;
    let mut dev = 0.0;
    for v in h.iter_recorded() {
        let d = h.median_equivalent(v.value_iterated_to()) as f64 - mean;
        dev += d * d * v.count_at_value() as f64;
    }
    (mean, (dev / total as f64).sqrt())
}

/// One interval read back from an interval log.
#[derive(Debug, Clone)]
pub struct LogInterval {
    /// The interval's tag (the phase name), if it has one.
    pub tag: Option<String>,
    /// Start of the interval in seconds, as written (relative to the log's BaseTime if any).
    pub start_s: f64,
    /// Length of the interval in seconds.
    pub duration_s: f64,
    /// The decoded histogram.
    pub histogram: Histogram<u64>,
}

/// An interval log read back: its time headers and intervals, in file order.
#[derive(Debug, Clone, Default)]
pub struct IntervalLog {
    /// `#[StartTime: ..]` in seconds since the epoch, if present.
    pub start_time_s: Option<f64>,
    /// `#[BaseTime: ..]` in seconds since the epoch, if present.
    pub base_time_s: Option<f64>,
    /// The intervals.
    pub intervals: Vec<LogInterval>,
}

/// Reads an HdrHistogram interval log (any written by HdrHistogram's tools, V2 or V2-deflate
/// encoded). Comment and legend lines are skipped; a line that parses as neither is an error
/// naming its byte offset.
pub fn read_interval_log(bytes: &[u8]) -> Result<IntervalLog, RtError> {
    use base64::Engine as _;
    let mut log = IntervalLog::default();
    let mut deserializer = Deserializer::new();
    for entry in IntervalLogIterator::new(bytes) {
        match entry.map_err(|e| RtError::Log(format!("cannot parse the log: {e:?}")))? {
            LogEntry::StartTime(d) => log.start_time_s = Some(d.as_secs_f64()),
            LogEntry::BaseTime(d) => log.base_time_s = Some(d.as_secs_f64()),
            LogEntry::Interval(i) => {
                let raw = base64::engine::general_purpose::STANDARD
                    .decode(i.encoded_histogram())
                    .map_err(|e| RtError::Log(format!("bad base64 in an interval: {e}")))?;
                let histogram: Histogram<u64> = deserializer
                    .deserialize(&mut raw.as_slice())
                    .map_err(|e| RtError::Log(format!("bad histogram in an interval: {e:?}")))?;
                log.intervals.push(LogInterval {
                    tag: i.tag().map(|t| t.as_str().to_string()),
                    start_s: i.start_timestamp().as_secs_f64(),
                    duration_s: i.duration().as_secs_f64(),
                    histogram,
                });
            }
        }
    }
    Ok(log)
}

/// Reads an interval log file (see [`read_interval_log`]).
pub fn read_interval_log_file(path: &std::path::Path) -> Result<IntervalLog, RtError> {
    read_interval_log(&std::fs::read(path)?)
}

/// Adds `h` to the accumulator for `tag` (an auto-resizing histogram, so logs with other bounds
/// merge too).
fn accumulate(
    acc: &mut BTreeMap<String, Histogram<u64>>,
    tag: &str,
    h: &Histogram<u64>,
) -> Result<(), RtError> {
    if !acc.contains_key(tag) {
        let empty = Histogram::<u64>::new(SIGFIG)
            .map_err(|e| RtError::Log(format!("cannot build an accumulator: {e:?}")))?;
        acc.insert(tag.to_string(), empty);
    }
    if let Some(a) = acc.get_mut(tag) {
        a.add(h)
            .map_err(|e| RtError::Log(format!("cannot merge intervals of `{tag}`: {e:?}")))?;
    }
    Ok(())
}

impl IntervalLog {
    /// All intervals merged per tag (untagged intervals under `""`).
    pub fn merged_by_tag(&self) -> Result<BTreeMap<String, Histogram<u64>>, RtError> {
        let mut acc = BTreeMap::new();
        for i in &self.intervals {
            accumulate(&mut acc, i.tag.as_deref().unwrap_or(""), &i.histogram)?;
        }
        Ok(acc)
    }

    /// The percentiles per tag over the whole log (untagged intervals under `""`).
    pub fn percentiles_by_tag(&self) -> Result<BTreeMap<String, Percentiles>, RtError> {
        Ok(self
            .merged_by_tag()?
            .iter()
            .map(|(k, h)| (k.clone(), Percentiles::from_histogram(h)))
            .collect())
    }
}

/// The percentiles per tag over several logs together — the `fuzzloop run` parent's merge of the
/// plant's and the controller's logs (a phase recorded in both is merged, not overwritten).
pub fn merge_percentiles(logs: &[IntervalLog]) -> Result<BTreeMap<String, Percentiles>, RtError> {
    let mut acc = BTreeMap::new();
    for log in logs {
        for i in &log.intervals {
            accumulate(&mut acc, i.tag.as_deref().unwrap_or(""), &i.histogram)?;
        }
    }
    Ok(acc
        .iter()
        .map(|(k, h)| (k.clone(), Percentiles::from_histogram(h)))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_of_known_data() {
        // 1..=1000 ns are below 2048, where 3 significant digits are exact.
        let mut h = LatencyHistogram::new(DEFAULT_MAX_NS).unwrap();
        for v in (1..=1000u64).rev() {
            h.record(v);
        }
        assert_eq!(
            h.percentiles(),
            Percentiles {
                p50: 500,
                p90: 900,
                p99: 990,
                p999: 999,
                p9999: 1000,
                max: 1000,
                count: 1000
            }
        );
        // Large values are within the histogram's 0.1 %.
        let mut h = LatencyHistogram::new(DEFAULT_MAX_NS).unwrap();
        for _ in 0..99 {
            h.record(20_000);
        }
        h.record(5_000_000);
        let p = h.percentiles();
        assert!(p.p50.abs_diff(20_000) <= 20, "{p:?}");
        assert!(p.p9999.abs_diff(5_000_000) <= 5_000, "{p:?}");
        assert_eq!(p.count, 100);
        assert_eq!(
            LatencyHistogram::new(100).unwrap().percentiles(),
            Percentiles::default()
        );
    }

    #[test]
    fn clamped_and_zero_values_are_counted() {
        let mut h = LatencyHistogram::new(10_000).unwrap();
        let capacity_before = h.histogram().distinct_values();
        h.record(0);
        h.record(5_000);
        h.record(1_000_000_000_000);
        h.record(u64::MAX);
        assert_eq!(h.count(), 4);
        assert_eq!(h.saturated(), 2);
        assert_eq!(h.zeros(), 1);
        let p = h.percentiles();
        assert!(p.max >= 10_000 && p.max <= 10_010, "{p:?}");
        assert_eq!(h.histogram().min(), 1);
        // The histogram did not grow to hold the huge values.
        assert_eq!(h.histogram().distinct_values(), capacity_before);
        h.reset();
        assert_eq!((h.count(), h.saturated(), h.zeros()), (0, 0, 0));
    }

    #[test]
    fn too_small_a_bound_is_an_error_not_a_panic() {
        assert!(matches!(
            LatencyHistogram::new(1),
            Err(RtError::Histogram { max_ns: 1, .. })
        ));
    }

    #[test]
    fn phase_names_are_checked() {
        assert!(LatencySet::new(&PHASES, 1_000, 4).is_ok());
        for bad in [&["a b"][..], &["x,y"], &[""], &["wake", "wake"]] {
            assert!(
                matches!(
                    LatencySet::new(bad, 1_000, 4),
                    Err(RtError::PhaseName { .. })
                ),
                "{bad:?}"
            );
        }
    }

    #[test]
    fn raw_buffer_stops_at_its_capacity_and_counts_the_drop() {
        let mut set = LatencySet::new(&["wake"], 1_000_000, 100).unwrap();
        let id = set.id("wake").unwrap();
        let cap = set.phase(id).unwrap().samples.capacity();
        for k in 0..250u64 {
            set.record(id, k, 10 + k);
        }
        let p = set.phase(id).unwrap();
        assert_eq!(p.samples().len(), cap);
        assert_eq!(p.samples.capacity(), cap, "the buffer never grew");
        assert_eq!(p.dropped(), 250 - cap as u64);
        assert_eq!(
            p.histogram().count(),
            250,
            "the histogram still has every value"
        );
        assert_eq!(
            p.samples()[0],
            Sample {
                at_ns: 0,
                value_ns: 10
            }
        );
        assert_eq!(set.id("nope"), None);
    }

    /// Three phases over 3.5 s of 1 ms ticks, plus one clamped value: the log reads back with the
    /// same counts per phase and per interval, and the same percentiles.
    #[test]
    fn interval_log_round_trips() {
        let start = 7_000_000_000u64;
        let mut set =
            LatencySet::new(&["wake", "compute", "control_delay"], 1_000_000, 10_000).unwrap();
        let (wake, compute, delay) = (
            set.id("wake").unwrap(),
            set.id("compute").unwrap(),
            set.id("control_delay").unwrap(),
        );
        for k in 0..3_500u64 {
            let t = start + k * 1_000_000;
            set.record(wake, t, 100 + k % 50);
            set.record(delay, t, 5_000 + (k * 37) % 3_000);
            if k % 2 == 0 {
                set.record(compute, t, 1_500);
            }
        }
        set.record(delay, start + 3_499_000_000, 9_000_000); // clamped to 1 ms
        let mut opts = IntervalLogOptions::new(start);
        opts.wall_start = Some(SystemTime::UNIX_EPOCH + Duration::from_secs(1_700_000_000));
        opts.comments.push("plant-daemon, example1".into());
        let mut buf = Vec::new();
        set.write_interval_log(&mut buf, &opts).unwrap();
        let text = String::from_utf8(buf.clone()).unwrap();
        assert!(text.contains("#[BaseTime: 1700000000.000"), "{text}");
        assert!(text.contains("#plant-daemon, example1"));
        assert!(text.contains("Tag=control_delay,3.000,1.000,"), "{text}");

        let log = read_interval_log(&buf).unwrap();
        assert_eq!(log.base_time_s, Some(1_700_000_000.0));
        assert_eq!(log.start_time_s, Some(1_700_000_000.0));
        // 4 intervals (0..3 s, the last half full) × 3 phases, in time order.
        assert_eq!(log.intervals.len(), 12);
        let starts: Vec<f64> = log.intervals.iter().map(|i| i.start_s).collect();
        assert!(starts.windows(2).all(|w| w[0] <= w[1]), "{starts:?}");
        for i in &log.intervals {
            assert_eq!(i.duration_s, 1.0);
            let expected = match (i.tag.as_deref().unwrap(), i.start_s as u64) {
                ("wake", 3) => 500,
                ("wake", _) => 1_000,
                ("compute", 3) => 250,
                ("compute", _) => 500,
                ("control_delay", 3) => 501,
                ("control_delay", _) => 1_000,
                other => panic!("unexpected interval {other:?}"),
            };
            assert_eq!(i.histogram.len(), expected, "{:?} at {}", i.tag, i.start_s);
        }
        let back = log.percentiles_by_tag().unwrap();
        assert_eq!(back, set.percentiles());
        assert_eq!(back["control_delay"].count, 3_501);
        assert!(back["control_delay"].max >= 1_000_000 && back["control_delay"].max <= 1_001_000);
    }

    #[test]
    fn two_daemons_logs_merge_per_phase() {
        let mut plant = LatencySet::new(&["wake", "control_delay"], 1_000_000, 1_000).unwrap();
        let mut ctrl = LatencySet::new(&["y_oneway", "compute"], 1_000_000, 1_000).unwrap();
        let mut both = LatencySet::new(&["wake"], 1_000_000, 2_000).unwrap();
        for k in 0..1_000u64 {
            plant.record(PhaseId(0), k * 1_000, 10 + k);
            plant.record(PhaseId(1), k * 1_000, 2_000);
            ctrl.record(PhaseId(0), k * 1_000, 300);
            ctrl.record(PhaseId(1), k * 1_000, 700);
            both.record(PhaseId(0), k * 1_000, 10 + k);
            both.record(PhaseId(0), k * 1_000, 10 + k);
        }
        let mut plant_log = Vec::new();
        plant
            .write_interval_log(&mut plant_log, &IntervalLogOptions::new(0))
            .unwrap();
        let mut ctrl_log = Vec::new();
        ctrl.write_interval_log(&mut ctrl_log, &IntervalLogOptions::new(0))
            .unwrap();
        let logs = [
            read_interval_log(&plant_log).unwrap(),
            read_interval_log(&ctrl_log).unwrap(),
        ];
        let merged = merge_percentiles(&logs).unwrap();
        assert_eq!(
            merged.keys().collect::<Vec<_>>(),
            ["compute", "control_delay", "wake", "y_oneway"]
        );
        assert_eq!(merged["compute"].p50, 700);
        assert_eq!(merged["wake"], plant.percentiles()["wake"]);
        // The same phase in two logs is added, not replaced.
        let twice = merge_percentiles(&[logs[0].clone(), logs[0].clone()]).unwrap();
        assert_eq!(twice["wake"], both.percentiles()["wake"]);
    }

    #[test]
    fn a_broken_log_is_an_error() {
        assert!(read_interval_log(b"#comment\nnot a log line\n").is_err());
        assert!(read_interval_log(b"Tag=x,0.000,1.000,5.0,!!!notbase64\n").is_err());
        assert_eq!(
            read_interval_log(b"#only a comment\n")
                .unwrap()
                .intervals
                .len(),
            0
        );
    }

    /// One interval of a real run's `control_delay` (`testdata/control_delay.hlog`) and what
    /// HdrHistogram 2.1.11's `HistogramLogProcessor -tag control_delay -outputValueUnitRatio 1000`
    /// printed for it (`testdata/control_delay.hgrm`, without its `#[StartTime ..]` line): our
    /// rendering is the same text, byte for byte.
    #[test]
    fn percentile_distribution_is_what_java_printed() {
        let log = read_interval_log(include_bytes!("../testdata/control_delay.hlog")).unwrap();
        let acc = java_accumulate(log.intervals.iter().map(|i| &i.histogram))
            .unwrap()
            .unwrap();
        let ours = percentile_distribution(&acc, 5, 1e3);
        let java = include_str!("../testdata/control_delay.hgrm");
        assert_eq!(ours, java);
        // The header, an empty line and 52 rows (the 100 % one included), then the footer.
        assert_eq!(java.lines().filter(|l| !l.starts_with('#')).count(), 54);
        assert!(ours.ends_with("SubBuckets     =         2048]\n"), "{ours}");
    }

    #[test]
    fn java_fixed_rounds_the_shortest_decimal_half_up() {
        assert_eq!(java_fixed(0.0015, 3), "0.002"); // Rust's {:.3} gives 0.001
        assert_eq!(java_fixed(0.125, 2), "0.13");
        assert_eq!(java_fixed(5611.519, 3), "5611.519");
        assert_eq!(java_fixed(9.9996, 3), "10.000");
        assert_eq!(java_fixed(-0.0004, 3), "0.000");
        assert_eq!(java_fixed(-2.5, 0), "-3");
        assert_eq!(java_fixed(1e-20, 2), "0.00");
        assert_eq!(java_fixed(123456789.0, 1), "123456789.0");
        assert_eq!(java_fixed(f64::NAN, 3), "NaN");
        assert_eq!(java_fixed(f64::INFINITY, 3), "Infinity");
    }

    #[test]
    fn interval_log_has_the_java_legend_and_max_in_ms() {
        let mut set = LatencySet::new(&["wake"], 1_000_000_000, 10).unwrap();
        set.record(PhaseId(0), 0, 1_234_567);
        let mut buf = Vec::new();
        set.write_interval_log(&mut buf, &IntervalLogOptions::new(0))
            .unwrap();
        let text = String::from_utf8(buf.clone()).unwrap();
        let legend = text.lines().position(|l| l == LOG_LEGEND).unwrap();
        let first = text.lines().position(|l| l.starts_with("Tag=")).unwrap();
        assert!(legend < first, "{text}");
        // 1 234 567 ns is recorded as 1 234 943 (the highest value of its bucket): 1.235 ms.
        assert!(text.contains("Tag=wake,0.000,1.000,1.235,HISTF"), "{text}");
        assert!(text.contains("-tag PHASE"), "{text}");
        assert_eq!(read_interval_log(&buf).unwrap().intervals.len(), 1);
        // An empty accumulation is None, not a panic; bad tags are refused.
        assert!(java_accumulate(std::iter::empty()).unwrap().is_none());
        let h = set.phases()[0].histogram().histogram();
        let mut out = Vec::new();
        let mut ser = V2DeflateSerializer::new();
        let err = write_interval(
            &mut out,
            &mut ser,
            &mut Vec::new(),
            Some("a b"),
            Duration::ZERO,
            Duration::from_secs(1),
            h,
        );
        assert!(err.is_err());
        // An empty histogram has a header and a footer and no row.
        let empty = Histogram::<u64>::new(3).unwrap();
        let text = percentile_distribution(&empty, 5, 1e3);
        assert_eq!(text.lines().count(), 5, "{text}");
    }

    #[test]
    fn samples_csv_has_one_row_per_kept_sample() {
        let mut set = LatencySet::new(&["wake", "compute"], 1_000_000, 10).unwrap();
        set.record(PhaseId(0), 2_500_000_000, 120);
        set.record(PhaseId(1), 3_000_000_000, 900);
        let mut out = Vec::new();
        set.write_samples_csv(&mut out, 2_000_000_000).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "phase,t_s,value_ns\nwake,0.5,120\ncompute,1,900\n"
        );
    }
}
