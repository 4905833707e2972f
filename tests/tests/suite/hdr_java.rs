//! Issue 18: the HdrHistogram files are the ones HdrHistogram's reference Java tool reads, and the
//! time plots mark what happened to the loop.
//!
//! - A real `fuzzloop run` writes `plant.hlog` and `controller.hlog`; Java's
//!   `HistogramLogProcessor -tag <phase>` reads every phase of them, its whole-log percentiles
//!   (the last line of its `-csv` interval log, `-outputValueUnitRatio 1`, in ns) equal
//!   report.json's `latency_ns` exactly, and its percentile distribution equals ours
//!   ([`percentile_distribution`] of the log's intervals added up as the tool adds them) line for
//!   line.
//! - On logs built here (ramps, a heavy tail, one value, values that make the tool's histogram
//!   grow), Java's distribution at µs equals [`percentile_distribution`]'s, the footer included
//!   (`SubBuckets = 2048`), and the log carries the legend line and `Interval_Max` in ms.
//! - `fuzzloop sim --inject stall-plant@..` with `--format svg` writes each time plot as PNG and
//!   SVG, the SVG shading the stall and the safe episode and marking the late ticks.
//!
//! The Java side is Debian's `libhdrhistogram-java` with a headless JRE (`.ci/run` installs
//! both). Without `java` the Java tests are skipped with a loud message, unless `CI` is set: in CI
//! they must run.

use fuzzloop_rt::latency::{
    IntervalLog, IntervalLogOptions, LatencySet, java_accumulate, percentile_distribution,
    read_interval_log, read_interval_log_file,
};
use fuzzloop_tests::run::{Isolation, read_report, run_bins, run_to_end};
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

/// Where Debian's libhdrhistogram-java puts the jar.
const JAR: &str = "/usr/share/java/hdrhistogram.jar";

/// Whether the Java tool can run here; panics in CI when it cannot, prints a loud skip otherwise.
fn java_available(test: &str) -> bool {
    let java = Command::new("java").arg("-version").output();
    let ok = java.map(|o| o.status.success()).unwrap_or(false) && Path::new(JAR).exists();
    if ok {
        return true;
    }
    if std::env::var_os("CI").is_some() {
        panic!(
            "{test}: CI is set but `java` or {JAR} is missing: .ci/run installs \
             libhdrhistogram-java and default-jre-headless"
        );
    }
    eprintln!(
        "\n========================================================================\n\
         SKIPPED {test}: no `java` or no {JAR}.\n\
         Install them with `apt-get install -y libhdrhistogram-java default-jre-headless`\n\
         (.ci/run does, and with CI set this test fails instead of skipping).\n\
         ========================================================================\n"
    );
    false
}

/// `HistogramLogProcessor -i log -tag tag <extra>`: its standard output (the percentile
/// distribution, or nothing with `-o`).
fn java_processor(log: &Path, tag: &str, extra: &[&str]) -> String {
    let out = Command::new("java")
        .args(["-cp", JAR, "org.HdrHistogram.HistogramLogProcessor"])
        .arg("-i")
        .arg(log)
        .args(["-tag", tag])
        .args(extra)
        .output()
        .expect("run java");
    assert!(
        out.status.success(),
        "HistogramLogProcessor -i {} -tag {tag} {extra:?} failed: {}",
        log.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).expect("Java's output is UTF-8")
}

/// Java's distribution without the `#[StartTime ..]` line it adds for a log with a StartTime.
fn java_hgrm(log: &Path, tag: &str, unit_ratio: &str) -> String {
    java_processor(log, tag, &["-outputValueUnitRatio", unit_ratio])
        .lines()
        .filter(|l| !l.starts_with("#[StartTime"))
        .map(|l| format!("{l}\n"))
        .collect()
}

/// Java's whole-log figures for `tag` in ns: (count, p50, p90, p99, p99.9, p99.99, max), from the
/// last line of its CSV interval log.
fn java_totals(log: &Path, tag: &str, scratch: &Path) -> [u64; 7] {
    let prefix = scratch.join(format!("java-{tag}"));
    let prefix_s = prefix.to_string_lossy().into_owned();
    java_processor(
        log,
        tag,
        &["-csv", "-outputValueUnitRatio", "1", "-o", &prefix_s],
    );
    let text = std::fs::read_to_string(&prefix).expect("Java's interval log");
    let last = text
        .lines()
        .rfind(|l| !l.is_empty() && !l.starts_with('#') && !l.starts_with('"'))
        .unwrap_or_else(|| panic!("no interval line in Java's output for {tag}:\n{text}"));
    let f: Vec<f64> = last
        .split(',')
        .map(|x| x.trim().parse().expect("a number"))
        .collect();
    assert_eq!(f.len(), 12, "{last}");
    // Timestamp, Int_Count, Int_50%, Int_90%, Int_Max, Total_Count, Total_50%, Total_90%,
    // Total_99%, Total_99.9%, Total_99.99%, Total_Max.
    let ns = |x: f64| {
        assert_eq!(x.fract(), 0.0, "{last}: not whole ns");
        x as u64
    };
    [
        ns(f[5]),
        ns(f[6]),
        ns(f[7]),
        ns(f[8]),
        ns(f[9]),
        ns(f[10]),
        ns(f[11]),
    ]
}

/// Our distribution of `tag` in `log`, added up as the Java tool adds it.
fn our_hgrm(log: &IntervalLog, tag: &str, unit_ratio: f64) -> String {
    let acc = java_accumulate(
        log.intervals
            .iter()
            .filter(|i| i.tag.as_deref() == Some(tag))
            .map(|i| &i.histogram),
    )
    .expect("the intervals add up")
    .unwrap_or_else(|| panic!("no interval tagged {tag}"));
    percentile_distribution(&acc, 5, unit_ratio)
}

fn tags(log: &IntervalLog) -> Vec<String> {
    let mut t: Vec<String> = log.intervals.iter().filter_map(|i| i.tag.clone()).collect();
    t.sort();
    t.dedup();
    t
}

/// Line-by-line difference, for the failure message.
fn diff(ours: &str, java: &str) -> String {
    let (a, b): (Vec<&str>, Vec<&str>) = (ours.lines().collect(), java.lines().collect());
    let mut out = format!("{} lines ours, {} Java's\n", a.len(), b.len());
    for k in 0..a.len().max(b.len()) {
        let (x, y) = (a.get(k).copied(), b.get(k).copied());
        if x != y {
            out.push_str(&format!("line {k}:\n  ours: {x:?}\n  java: {y:?}\n"));
        }
    }
    out
}

#[test]
fn java_reads_every_phase_of_a_run_as_report_json_has_it() {
    if !java_available("java_reads_every_phase_of_a_run_as_report_json_has_it") {
        return;
    }
    let iso = Isolation::new("hdr_java");
    let out = iso.dir.join("run");
    let out_s = out.to_string_lossy().into_owned();
    let f = run_to_end(
        iso.fuzzloop_run(&["--example", "1", "--duration", "2s", "--out", &out_s]),
        Duration::from_secs(120),
    );
    assert_eq!(f.code(), Some(0), "{}\n{}", f.stdout, f.stderr);
    let report = read_report(&out);
    let latency = &report["latency_ns"];
    let mut phases = 0;
    for role in ["plant", "controller"] {
        let path = out.join(format!("{role}.hlog"));
        let text = std::fs::read_to_string(&path).expect("the log");
        assert!(
            text.lines().any(|l| l
                == "\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\""),
            "{role}.hlog has no legend line"
        );
        let log = read_interval_log_file(&path).expect("our reader reads it");
        let tags = tags(&log);
        assert!(!tags.is_empty(), "{role}.hlog has no tagged interval");
        for tag in &tags {
            let j = java_totals(&path, tag, &iso.dir);
            let p = &latency[tag.as_str()];
            let r = ["count", "p50", "p90", "p99", "p999", "p9999", "max"].map(|k| {
                p[k].as_u64()
                    .unwrap_or_else(|| panic!("{tag}.{k} in report.json"))
            });
            assert_eq!(
                j, r,
                "{role}.hlog -tag {tag}: Java's [count, p50, p90, p99, p99.9, p99.99, max] against report.json's"
            );
            let java = java_hgrm(&path, tag, "1000");
            let ours = our_hgrm(&log, tag, 1e3);
            assert_eq!(
                ours,
                java,
                "{role}.hlog -tag {tag}:\n{}",
                diff(&ours, &java)
            );
            phases += 1;
        }
        // Interval_Max is the interval's max in ms, as Java's writer has it.
        for (line, i) in text
            .lines()
            .filter(|l| l.starts_with("Tag="))
            .zip(&log.intervals)
        {
            let max_ms: f64 = line.split(',').nth(3).and_then(|x| x.parse().ok()).unwrap();
            let want = i.histogram.max() as f64 / 1e6;
            assert!((max_ms - want).abs() <= 0.0005 + 1e-12, "{line}: {want} ms");
        }
    }
    assert_eq!(phases, 5, "the five phases of contract.md");
    iso.cleanup();
}

/// A log of four phases over three intervals, built to catch the rules of the distribution:
/// a ramp at the exact resolution, a heavy tail across many buckets, one single value, and a
/// phase whose later intervals hold larger values than the first (the tool's histogram grows).
fn synthetic_log(dir: &Path) -> PathBuf {
    let mut set = LatencySet::new(
        &["ramp", "tail", "single", "growing"],
        10_000_000_000,
        100_000,
    )
    .unwrap();
    let ids: Vec<_> = ["ramp", "tail", "single", "growing"]
        .iter()
        .map(|n| set.id(n).unwrap())
        .collect();
    let mut x: u64 = 0x2545_f491_4f6c_dd1d;
    for k in 0..30_000u64 {
        let at = k * 100_000; // 10 kHz over 3 s
        set.record(ids[0], at, 1 + k % 2_000);
        // xorshift: a log-uniform heavy tail from 1 µs to about 50 ms.
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let e = (x % 1_000_000) as f64 / 1_000_000.0;
        set.record(ids[1], at, (1_000.0 * 50_000f64.powf(e)) as u64);
        if k == 17 {
            set.record(ids[2], at, 1_500);
        }
        set.record(ids[3], at, 100 + k * k / 7);
    }
    let path = dir.join("synthetic.hlog");
    let mut bytes = Vec::new();
    set.write_interval_log(&mut bytes, &IntervalLogOptions::new(0))
        .unwrap();
    std::fs::write(&path, &bytes).unwrap();
    path
}

#[test]
fn our_percentile_distribution_is_javas_line_for_line() {
    if !java_available("our_percentile_distribution_is_javas_line_for_line") {
        return;
    }
    let dir = fuzzloop_tests::fresh_dir("hdr-java-synthetic");
    let path = synthetic_log(&dir);
    let log = read_interval_log(&std::fs::read(&path).unwrap()).unwrap();
    assert_eq!(tags(&log), ["growing", "ramp", "single", "tail"]);
    for tag in tags(&log) {
        for (ratio, arg) in [(1e3, "1000"), (1e6, "1000000"), (1.0, "1")] {
            let java = java_hgrm(&path, &tag, arg);
            let ours = our_hgrm(&log, &tag, ratio);
            assert_eq!(ours, java, "-tag {tag} at {arg}:\n{}", diff(&ours, &java));
        }
        // The footer Java writes: SubBuckets per bucket, not the counts array's length.
        let java = java_hgrm(&path, &tag, "1000");
        assert!(java.contains("SubBuckets     =         2048]"), "{java}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn sim_plots_shade_the_stall_and_write_svg_beside_png() {
    let dir = fuzzloop_tests::fresh_dir("hdr-java-plots");
    let out = dir.join("sim");
    let o = Command::new(&run_bins().fuzzloop)
        .args(["sim", "--example", "1", "--duration", "8s"])
        .args([
            "--inject",
            "stall-plant@4s+100ms",
            "--format",
            "svg",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for stem in ["y1", "y2", "x11", "x12", "x21", "x22", "commands"] {
        assert!(out.join(format!("{stem}.png")).exists(), "{stem}.png");
        let svg = std::fs::read_to_string(out.join(format!("{stem}.svg")))
            .unwrap_or_else(|e| panic!("{stem}.svg: {e}"));
        assert!(svg.starts_with("<svg"), "{stem}.svg is not an SVG");
        // The stall is shaded (the injected colour), so is the safe episode after it, and the
        // legend counts the late ticks: the 9 ticks the plant held before its watchdog's 10th.
        for needle in [
            "fill=\"#FFA028\"",
            "fill=\"#965AC8\"",
            "injected fault",
            "safe command",
            "late tick (9)",
        ] {
            assert!(svg.contains(needle), "{stem}.svg has no {needle}");
        }
    }
    // Without --inject nothing is shaded or marked.
    let plain = dir.join("plain");
    let o = Command::new(&run_bins().fuzzloop)
        .args([
            "sim",
            "--example",
            "1",
            "--duration",
            "2s",
            "--format",
            "svg",
            "--out",
        ])
        .arg(&plain)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let svg = std::fs::read_to_string(plain.join("y2.svg")).unwrap();
    assert!(!svg.contains("injected fault") && !svg.contains("late tick"));
    // PNG only by default.
    let png_only = dir.join("png");
    let o = Command::new(&run_bins().fuzzloop)
        .args(["sim", "--example", "1", "--duration", "1s", "--out"])
        .arg(&png_only)
        .output()
        .unwrap();
    assert!(o.status.success());
    assert!(png_only.join("y2.png").exists() && !png_only.join("y2.svg").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
