//! Golden trace: Example 1 (the paper's Figs 2–8) at T = 1 ms with the default method, against the
//! checked-in `tests/data/example1_1ms.csv` (issue 2, "A golden test").
//!
//! The golden file keeps every 10th row of the first 5 s (500 rows, all trace.csv columns) — the
//! violent start and the first adaptation transient, where a change to the law shows first. A
//! value passes when |got - golden| <= 1e-6 · (1 + |golden|): far above rounding differences
//! between machines or libm versions (runs on one machine are bit-identical), far below any change
//! to the law, the discretization or the plant. When the law changes on purpose, regenerate the file with
//! `FUZZLOOP_BLESS=1 cargo test -p fuzzloop-tests --test suite sim_golden::` and review the diff.

use fuzzloop_controller::config::MethodChoice;
use fuzzloop_tests::run_example;
use fuzzloop_tools::runner::trace::Trace;
use std::path::PathBuf;
use std::time::Duration;

fn golden_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("data/example1_1ms.csv")
}

/// The first 5 s of the run, every 10th row.
fn current() -> Trace {
    let o = run_example(1, Duration::from_millis(1), MethodChoice::Auto);
    let mut head = Trace::new(o.trace.columns().to_vec(), 5000);
    for row in o.trace.rows().take_while(|r| r[0] < 5.0 - 1e-9) {
        head.push(row);
    }
    head.decimate(10)
}

#[test]
fn example1_1ms_trace_matches_the_golden_csv() {
    let got = current();
    let path = golden_path();
    if std::env::var_os("FUZZLOOP_BLESS").is_some() {
        got.write_csv_file(&path).expect("write golden");
        eprintln!("wrote {}", path.display());
    }
    let golden = Trace::read_csv_file(&path).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(got.columns(), golden.columns(), "columns changed");
    assert_eq!(got.len(), 500);
    assert_eq!(got.len(), golden.len(), "row count changed");
    let mut worst = (0.0, 0, String::new());
    for (k, (a, b)) in got.rows().zip(golden.rows()).enumerate() {
        for (c, (x, y)) in a.iter().zip(b).enumerate() {
            let excess = (x - y).abs() / (1.0 + y.abs());
            // NaN on either side counts as the worst possible difference.
            let excess = if excess.is_nan() {
                f64::INFINITY
            } else {
                excess
            };
            if excess > worst.0 {
                worst = (excess, k, got.columns()[c].clone());
            }
        }
    }
    assert!(
        worst.0 <= 1e-6,
        "row {} (t = {}), column {}: relative difference {:e} > 1e-6",
        worst.1,
        golden.row(worst.1)[0],
        worst.2,
        worst.0
    );
}
