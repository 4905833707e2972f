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
use fuzzloop_tools::runner::summary::spec_figures;
use fuzzloop_tools::sim::SimOutcome;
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

// Timing faults in virtual time (issue 20): `sim --inject`, the gap rule and the re-entry.

mod injected {
    use super::*;
    use fuzzloop_faults::inject::InjectSpec;
    use fuzzloop_rt::config::ReentryRule;
    use fuzzloop_tests::example;
    use fuzzloop_tools::sim::{SimSettings, run_injected};

    fn run(n: u8, spec: &str, reentry: ReentryRule) -> SimOutcome {
        let mut cfg = example(n);
        cfg.file.loop_.reentry = reentry;
        let settings = SimSettings::new(&cfg.file, None, None).unwrap();
        let spec = InjectSpec::parse(spec).unwrap();
        run_injected(&cfg, &settings, &spec).unwrap()
    }

    fn baseline(n: u8) -> SimOutcome {
        run(n, "", ReentryRule::Align)
    }

    /// max over the commands of peak |v_i| over [t0, t1] in `o` against `base` over [b0, b1].
    fn peak_ratio(
        o: &SimOutcome,
        base: &SimOutcome,
        (t0, t1): (f64, f64),
        (b0, b1): (f64, f64),
    ) -> f64 {
        (0..o.layout.n())
            .map(|i| {
                let c = o.layout.v(i);
                window_max(&o.trace, t0, t1, |r| r[c]) / window_max(&base.trace, b0, b1, |r| r[c])
            })
            .fold(0.0, f64::max)
    }

    fn rms_ratio(o: &SimOutcome, base: &SimOutcome) -> f64 {
        o.report
            .outputs
            .iter()
            .zip(&base.report.outputs)
            .map(|(a, b)| (a.rms_err.unwrap() / b.rms_err.unwrap() - 1.0).abs())
            .fold(0.0, f64::max)
    }

    /// The stall gates for Example 1, for the plant and for the controller stalling:
    /// within K the peak over [resume, resume + 0.5 s] is ≤ 1.5× undisturbed's over the same
    /// window; past K (30 and 100 ms) ≤ 1.5× undisturbed's envelope over [1, 20] s; tail RMS
    /// within 5 % of undisturbed in every case.
    #[test]
    fn example1_stalls_keep_the_command_within_its_envelope() {
        let base = baseline(1);
        for who in ["plant", "controller"] {
            for (len_ms, past_k) in [(8u32, false), (30, true), (100, true)] {
                let spec = format!("stall-{who}@4s+{len_ms}ms");
                let o = run(1, &spec, ReentryRule::Align);
                assert!(o.report.bounded, "{spec}: {:?}", o.report.aborted);
                let resume = 4.0 + f64::from(len_ms) * 1e-3;
                let window = (resume, resume + 0.5);
                let r = if past_k {
                    peak_ratio(&o, &base, window, (1.0, 20.0))
                } else {
                    peak_ratio(&o, &base, window, window)
                };
                assert!(r <= 1.5, "{spec}: peak ratio {r:.2}");
                let e = rms_ratio(&o, &base);
                assert!(e <= 0.05, "{spec}: tail RMS off by {:.1} %", e * 100.0);
                let faults = o.report.faults.as_ref().expect("faults listed");
                assert!(
                    faults
                        .iter()
                        .any(|f| f.injected && f.detail == spec && f.count == u64::from(len_ms)),
                    "{spec}: {faults:?}"
                );
                assert_eq!(
                    faults.iter().any(|f| f.kind.name() == "controller_lost"),
                    past_k,
                    "{spec}: the plant's watchdog trips only past K: {faults:?}"
                );
            }
        }
    }

    /// The re-entry rule is what keeps a gap past K in bounds: without it (`reentry = "none"`)
    /// the same 30 ms stall exceeds 1.5× the envelope (measured: 2.8×).
    #[test]
    fn without_the_alignment_a_stall_past_k_spikes() {
        let base = baseline(1);
        let window = (4.03, 4.53);
        let none = peak_ratio(
            &run(1, "stall-plant@4s+30ms", ReentryRule::None),
            &base,
            window,
            (1.0, 20.0),
        );
        let align = peak_ratio(
            &run(1, "stall-plant@4s+30ms", ReentryRule::Align),
            &base,
            window,
            (1.0, 20.0),
        );
        assert!(
            none > 1.5 && align <= 1.5 && align < none,
            "none {none:.2}, align {align:.2}"
        );
    }

    /// Example 2 within K meets the same-window gate, and past K (30 and 100 ms, plant and
    /// controller stalls, onsets 4, 6 and 8 s) the envelope gate, with the re-entry's widened
    /// robust term (`loop.reentry_widen`, default 1000×) and its bound (`loop.reentry_bound`,
    /// default 1.4× the command's envelope of the last 2 s); tail RMS within 5 %. Without the
    /// widening (`reentry_widen = 1`, and no bound) the same 30 ms stall exceeds the envelope
    /// several times (the law's robust term answering the tracking error the safe episode left
    /// with its gain ε̂/ς); without the bound the 100 ms stall at 6 s reaches 1.63×, a sustained
    /// recovery effort after 90 ms of zero input to the pendulums.
    #[test]
    fn example2_stalls_keep_the_command_within_its_envelope_with_the_widened_reentry() {
        let base = baseline(2);
        let o = run(2, "stall-plant@4s+8ms", ReentryRule::Align);
        let r = peak_ratio(&o, &base, (4.008, 4.508), (4.008, 4.508));
        assert!(r <= 1.5, "8 ms: peak ratio {r:.2}");
        for (spec, resume) in [
            ("stall-plant@4s+30ms", 4.03),
            ("stall-plant@4s+100ms", 4.1),
            ("stall-controller@4s+30ms", 4.03),
            ("stall-plant@6s+100ms", 6.1),
            ("stall-plant@8s+100ms", 8.1),
            ("stall-controller@6s+100ms", 6.1),
            ("stall-controller@8s+100ms", 8.1),
        ] {
            let o = run(2, spec, ReentryRule::Align);
            assert!(o.report.bounded, "{spec}: {:?}", o.report.aborted);
            let r = peak_ratio(&o, &base, (resume, resume + 0.5), (1.0, 20.0));
            assert!(r <= 1.5, "{spec}: envelope ratio {r:.2}");
            let e = rms_ratio(&o, &base);
            assert!(e <= 0.05, "{spec}: tail RMS off by {:.1} %", e * 100.0);
        }
        let mut cfg = example(2);
        cfg.file.loop_.reentry_bound = 0.0;
        let settings = SimSettings::new(&cfg.file, None, None).unwrap();
        let unbounded = run_injected(
            &cfg,
            &settings,
            &InjectSpec::parse("stall-plant@6s+100ms").unwrap(),
        )
        .unwrap();
        let r = peak_ratio(&unbounded, &base, (6.1, 6.6), (1.0, 20.0));
        assert!(r > 1.5, "without the bound: envelope ratio {r:.2}");
        cfg.file.loop_.reentry_widen = 1.0;
        let settings = SimSettings::new(&cfg.file, None, None).unwrap();
        let narrow = run_injected(
            &cfg,
            &settings,
            &InjectSpec::parse("stall-plant@4s+30ms").unwrap(),
        )
        .unwrap();
        let r = peak_ratio(&narrow, &base, (4.03, 4.53), (1.0, 20.0));
        assert!(r > 3.0, "without the widening: envelope ratio {r:.2}");
    }

    /// Seeded random loss of 1, 5 and 10 % of the samples: bounded, and at 5 % the tail RMS is
    /// within 10 % of undisturbed. Two runs with the same seed give the same trace; another seed
    /// another one.
    #[test]
    fn seeded_dropout_tracks_and_reproduces() {
        for n in [1, 2] {
            let base = baseline(n);
            for p in ["0.01", "0.05", "0.1"] {
                let o = run(n, &format!("drop-y={p},seed=3"), ReentryRule::Align);
                assert!(o.report.bounded, "example {n}, drop-y={p}");
                if p == "0.05" {
                    let e = rms_ratio(&o, &base);
                    assert!(e <= 0.10, "example {n}: tail RMS off by {:.1} %", e * 100.0);
                }
            }
        }
        let a = run(1, "drop-y=0.05,drop-v=0.05,seed=3", ReentryRule::Align);
        let b = run(1, "drop-y=0.05,drop-v=0.05,seed=3", ReentryRule::Align);
        let c = run(1, "drop-y=0.05,drop-v=0.05,seed=4", ReentryRule::Align);
        assert!(a.trace.rows().zip(b.trace.rows()).all(|(x, y)| x == y));
        assert!(a.trace.rows().zip(c.trace.rows()).any(|(x, y)| x != y));
    }

    /// With nothing injected the loop in virtual time is the plain loop, to the bit.
    #[test]
    fn an_empty_spec_is_the_plain_sim() {
        let cfg = example(1);
        let settings = SimSettings::new(&cfg.file, None, Some(Duration::from_secs(2))).unwrap();
        let plain = fuzzloop_tools::sim::run(&cfg, &settings).unwrap();
        let v = run_injected(&cfg, &settings, &InjectSpec::parse("seed=9").unwrap()).unwrap();
        assert_eq!(plain.trace.len(), 2000);
        assert!(plain.trace.rows().zip(v.trace.rows()).all(|(x, y)| x == y));
    }
}

// An actuator limit (issue 19): off by default; with one, the controller clips its command and
// feeds its observer the clipped value.

mod actuator {
    use super::*;
    use fuzzloop_controller::config::{ActuatorFeed, ActuatorSection};
    use fuzzloop_tests::example;
    use fuzzloop_tools::sim::{SimSettings, run};

    /// Example 1 with each input limited to 80 % of the undisturbed peak |v| over [1, 20] s:
    /// bounded, the clipped ticks counted per input, and tail tracking reported. Fed the limited
    /// v (the default) the observer follows what the plant gets; fed the law's own v it loses
    /// subsystem 2 (measured: tail RMS of y2 0.050 against 3.6).
    #[test]
    fn example1_at_80_percent_of_its_peak_command_stays_bounded() {
        let base = run_example(1, MS, MethodChoice::Auto);
        let peaks: Vec<f64> = (0..2)
            .map(|i| {
                let c = base.layout.v(i);
                window_max(&base.trace, 1.0, 20.0, |r| r[c])
            })
            .collect();
        assert!(
            base.report
                .commands
                .iter()
                .all(|c| c.limited_ticks.is_none())
        );
        let with = |feed| {
            let mut cfg = example(1);
            cfg.file.controller.actuator = peaks
                .iter()
                .map(|p| ActuatorSection {
                    max_abs: Some(0.8 * p),
                    max_rate: None,
                })
                .collect();
            cfg.file.controller.actuator_feed = feed;
            run(&cfg, &SimSettings::new(&cfg.file, None, None).unwrap()).unwrap()
        };
        let limited = with(ActuatorFeed::Limited);
        assert!(limited.report.bounded, "{:?}", limited.report.aborted);
        for (i, c) in limited.report.commands.iter().enumerate() {
            assert!(c.max_abs.unwrap() <= 0.8 * peaks[i] + 1e-12);
            assert!(c.limited_ticks.unwrap() > 0, "{c:?}");
        }
        let law = with(ActuatorFeed::Law);
        let rms = |o: &SimOutcome| o.report.outputs[1].rms_err.unwrap();
        assert!(
            rms(&limited) < rms(&law),
            "limited {} vs law {}",
            rms(&limited),
            rms(&law)
        );
        assert!(rms(&limited) < 0.1, "{}", rms(&limited));
    }
}
