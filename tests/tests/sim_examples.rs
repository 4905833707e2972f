//! Acceptance tests of the in-process closed loop (`fuzzloop sim`) against the paper's examples, as
//! spec `tong-li.md` §7 states them (issue 2, "Acceptance").
//!
//! For Examples 1 (Figs 2–8) and 2 (Figs 9–15), at T = 1 ms and T = 0.1 ms with the default
//! (semi-implicit) method and at 1 ms with Rosenbrock, each run must:
//! - stay bounded for the 20 s;
//! - have tail tracking errors over [10, 20] s within ±15 % of the continuous-time values: max |e|
//!   from spec §7's table, RMS from spec §8's "continuous" row (the same numbers with one more
//!   digit);
//! - have observer errors max |x - x̂| over [10, 20] s of spec §7's size: within ±15 % of its values;
//! - keep the commands over [5, 20] s within spec §7's bounds (|v1| <= 5.0 and |v2| <= 3.6 in Ex. 1,
//!   12.3 and 7.1 in Ex. 2) plus 10 %: a sampled law at 1 ms overshoots the continuous one slightly;
//! - follow the continuous trajectory: after the first 2 s the outputs differ from a continuous
//!   proxy by at most 0.02 ("a few hundredths"). The proxy is the same law at T = 0.1 ms with the
//!   Rosenbrock scheme, which spec §8 puts within 1e-4 of the continuous tail figures. (Measured
//!   when written: 2.4e-3 at 1 ms, 2.5e-4 at 0.1 ms.)
//!
//! Example 3 (m = 3, our third-order plant, a unit-amplitude sine reference): bounded, and the tail
//! tracking error below 0.1.

use fuzzloop_controller::config::MethodChoice;
use fuzzloop_tests::{output_deviation, reference_run, run_example, window_max, within_rel};
use fuzzloop_tools::sim::SimOutcome;
use fuzzloop_tools::summary::spec_figures;
use std::time::Duration;

const MS: Duration = Duration::from_millis(1);
const TENTH_MS: Duration = Duration::from_micros(100);

fn check_against_spec(n: u8, o: &SimOutcome, what: &str) {
    let r = &o.report;
    let name = format!("example{n}");
    let spec = spec_figures(&name).expect("spec figures");
    assert!(r.bounded, "{what}: not bounded: {:?}", r.aborted);
    assert_eq!(
        r.ticks_run, r.ticks,
        "{what}: ran {} of {} ticks",
        r.ticks_run, r.ticks
    );
    assert_eq!(r.window_s, [10.0, 20.0]);

    for (i, out) in r.outputs.iter().enumerate() {
        let max = out.max_abs_err.expect("max error");
        let rms = out.rms_err.expect("rms error");
        assert!(
            within_rel(max, spec.max_abs_err[i], 0.15),
            "{what}: {} tail max |e| = {max:.4}, spec §7 {} ± 15 %",
            out.name,
            spec.max_abs_err[i]
        );
        assert!(
            within_rel(rms, spec.rms_err[i], 0.15),
            "{what}: {} tail RMS e = {rms:.4}, spec §7/§8 {} ± 15 %",
            out.name,
            spec.rms_err[i]
        );
    }

    let observer = r.observer.as_ref().expect("observer figures");
    assert_eq!(observer.len(), 4);
    for (k, obs) in observer.iter().enumerate() {
        let e = obs.max_abs_err.expect("observer error");
        assert!(
            within_rel(e, spec.observer_max[k], 0.15),
            "{what}: observer max |{0} - xh| = {e:.3}, spec §7 {1} ± 15 %",
            obs.name,
            spec.observer_max[k]
        );
    }

    for i in 0..2 {
        let v = window_max(&o.trace, 5.0, 20.0, |row| row[o.layout.v(i)]);
        assert!(
            v <= 1.1 * spec.command_max[i],
            "{what}: max |v{}| over [5, 20] s = {v:.2}, spec §7 bound {} (+10 %)",
            i + 1,
            spec.command_max[i]
        );
    }

    let dev = output_deviation(o, reference_run(n), 2.0);
    for (i, d) in dev.iter().enumerate() {
        assert!(
            *d <= 0.02,
            "{what}: y{} differs from the continuous proxy by {d:.4} after 2 s (limit 0.02)",
            i + 1
        );
    }
}

/// Example 1, Figs 2–8: the default (semi-implicit) scheme at 1 kHz.
#[test]
fn example1_figs_2_to_8_semi_implicit_1ms() {
    let o = run_example(1, MS, MethodChoice::Auto);
    assert_eq!(o.report.method, "semi-implicit");
    check_against_spec(1, &o, "Ex. 1, semi-implicit, 1 ms");
}

/// Example 1, Figs 2–8, at 10 kHz.
#[test]
fn example1_figs_2_to_8_semi_implicit_0_1ms() {
    let o = run_example(1, TENTH_MS, MethodChoice::Auto);
    check_against_spec(1, &o, "Ex. 1, semi-implicit, 0.1 ms");
}

/// Example 1, Figs 2–8, with the general linearly-implicit (Rosenbrock) scheme at 1 kHz.
#[test]
fn example1_figs_2_to_8_rosenbrock_1ms() {
    let o = run_example(1, MS, MethodChoice::Rosenbrock);
    assert_eq!(o.report.method, "rosenbrock");
    check_against_spec(1, &o, "Ex. 1, Rosenbrock, 1 ms");
}

/// Example 2 (coupled inverted pendulums), Figs 9–15: semi-implicit at 1 kHz.
#[test]
fn example2_figs_9_to_15_semi_implicit_1ms() {
    let o = run_example(2, MS, MethodChoice::Auto);
    assert_eq!(o.report.method, "semi-implicit");
    check_against_spec(2, &o, "Ex. 2, semi-implicit, 1 ms");
}

/// Example 2, Figs 9–15, at 10 kHz.
#[test]
fn example2_figs_9_to_15_semi_implicit_0_1ms() {
    let o = run_example(2, TENTH_MS, MethodChoice::Auto);
    check_against_spec(2, &o, "Ex. 2, semi-implicit, 0.1 ms");
}

/// Example 2, Figs 9–15, Rosenbrock at 1 kHz.
#[test]
fn example2_figs_9_to_15_rosenbrock_1ms() {
    let o = run_example(2, MS, MethodChoice::Rosenbrock);
    check_against_spec(2, &o, "Ex. 2, Rosenbrock, 1 ms");
}

/// Example 3 (m = 3; issue 2: "bounded, and tracking error in the tail below 0.1" for a reference of
/// amplitude 1, which ours is): the general case, with the default method (Rosenbrock for m > 2).
#[test]
fn example3_third_order_bounded_and_tail_error_below_0_1() {
    let o = run_example(3, MS, MethodChoice::Auto);
    let r = &o.report;
    assert_eq!(r.method, "rosenbrock");
    assert!(r.bounded, "not bounded: {:?}", r.aborted);
    assert_eq!(r.ticks_run, 20_000);
    let amplitude = window_max(&o.trace, 0.0, 20.0, |row| row[o.layout.yr(0)]);
    assert!(
        (amplitude - 1.0).abs() < 1e-3,
        "reference amplitude {amplitude}"
    );
    let max = r.outputs[0].max_abs_err.unwrap();
    assert!(max < 0.1, "Ex. 3 tail max |e| = {max}");
    let obs = r.observer.as_ref().unwrap();
    assert_eq!(obs.len(), 3);
    assert!(obs.iter().all(|x| x.max_abs_err.unwrap().is_finite()));
}
