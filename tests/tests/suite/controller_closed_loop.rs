//! Closed-loop acceptance of the fixed-period controller (issue 2, spec §7-§8): the controller and
//! the fuzzloop-plant models stepped in one process, per tick t_k = k·T:
//! y_k = plant output; controller.step(t_k, y_k, v); plant.advance(t_k, T, v, u).
//!
//! Targets: tail window [10, 20] s, max and RMS tracking error per output within ±15 % of the
//! continuous-time values of spec §7, for Examples 1 and 2 at T = 1 ms with the default method, at
//! T = 0.1 ms, and with Rosenbrock at 1 ms; observer errors of the §7 size; the 1 ms trajectories
//! within a few hundredths of the 0.1 ms ones after 2 s; Example 3 (m = 3) bounded with tail error
//! below 0.1 (reference amplitude 1).

use fuzzloop_controller::config::{MethodChoice, build_params};
use fuzzloop_law::{Controller, Method, StepError, stiffness_figure};
use fuzzloop_tests::law_loop::*;

/// Spec §7: (max, RMS) tail tracking error per output, continuous time.
fn spec_tracking(ex: usize) -> [(f64, f64); 2] {
    match ex {
        1 => [(0.064, 0.021), (0.037, 0.013)],
        _ => [(0.074, 0.020), (0.032, 0.006)],
    }
}

/// Spec §7: max |x - x̂| over [10, 20] s per state.
fn spec_observer(ex: usize) -> [f64; 4] {
    match ex {
        1 => [0.23, 1.22, 0.15, 1.34],
        _ => [0.19, 1.01, 0.20, 1.04],
    }
}

/// Spec §7: |v| bound over [5, 20] s.
fn spec_v(ex: usize) -> [f64; 2] {
    match ex {
        1 => [5.0, 3.6],
        _ => [12.3, 7.1],
    }
}

fn within(x: f64, want: f64, rel: f64) -> bool {
    (x - want).abs() <= rel * want
}

fn assert_meets_spec(ex: usize, what: &str, s: &Summary) {
    assert!(s.aborted.is_none(), "ex{ex} {what}: {:?}", s.aborted);
    for (i, &(mx, rms)) in spec_tracking(ex).iter().enumerate() {
        assert!(
            within(s.max_err[i], mx, 0.15),
            "ex{ex} {what}: y{} tail max error {} not within ±15 % of {mx}",
            i + 1,
            s.max_err[i]
        );
        assert!(
            within(s.rms_err[i], rms, 0.15),
            "ex{ex} {what}: y{} tail RMS error {} not within ±15 % of {rms}",
            i + 1,
            s.rms_err[i]
        );
    }
    for (q, &o) in spec_observer(ex).iter().enumerate() {
        assert!(
            within(s.obs_err[q], o, 0.15),
            "ex{ex} {what}: observer error of state {q} is {} (spec {o})",
            s.obs_err[q]
        );
    }
    for (i, &vb) in spec_v(ex).iter().enumerate() {
        assert!(
            s.v_max[i] <= 1.15 * vb,
            "ex{ex} {what}: |v{}| over [5, 20] s reaches {} (spec <= {vb})",
            i + 1,
            s.v_max[i]
        );
    }
}

/// max |a - b| over the samples from index `from` on.
fn max_diff(a: &[f64], b: &[f64], from: usize) -> f64 {
    a.iter()
        .zip(b)
        .skip(from)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn check_example(ex: usize) {
    let f = example(ex);
    // Default method (semi-implicit: both examples have m_i = 2), 1 ms and 0.1 ms; y sampled every
    // 10 ms in both for the trajectory comparison.
    let p_default = params(ex, None, None);
    assert_eq!(p_default.method(), Method::SemiImplicit);
    let fine = run_loop(
        &p_default,
        &f.plant,
        &LoopOpts {
            period: 1e-4,
            sample_every: 100,
            ..Default::default()
        },
    );
    assert_meets_spec(ex, "semi-implicit 0.1 ms", &fine);
    let coarse = run_loop(
        &p_default,
        &f.plant,
        &LoopOpts {
            period: 1e-3,
            sample_every: 10,
            ..Default::default()
        },
    );
    assert_meets_spec(ex, "semi-implicit 1 ms", &coarse);
    let ros = run_loop(
        &params(ex, Some(MethodChoice::Rosenbrock), None),
        &f.plant,
        &LoopOpts {
            period: 1e-3,
            sample_every: 10,
            ..Default::default()
        },
    );
    assert_meets_spec(ex, "rosenbrock 1 ms", &ros);
    // The trajectories, not only the figures: after 2 s the 1 ms outputs stay within 0.01 of the
    // 0.1 ms ones (measured: <= 0.0022).
    for i in 0..2 {
        for (name, run) in [("semi-implicit", &coarse), ("rosenbrock", &ros)] {
            let d = max_diff(&run.y_trace[i], &fine.y_trace[i], 200);
            assert!(
                d <= 0.01,
                "ex{ex} {name} 1 ms: y{} differs from 0.1 ms by {d}",
                i + 1
            );
        }
    }
}

#[test]
fn example1_meets_spec7_at_1ms_and_0_1ms_with_both_methods() {
    check_example(1);
}

#[test]
fn example2_meets_spec7_at_1ms_and_0_1ms_with_both_methods() {
    check_example(2);
}

#[test]
fn example3_is_bounded_and_tracks_below_0_1() {
    let f = example(3);
    let p = params(3, None, None);
    assert_eq!(
        p.method(),
        Method::Rosenbrock,
        "auto picks Rosenbrock for m = 3"
    );
    let s = run_loop(&p, &f.plant, &LoopOpts::default());
    assert!(s.aborted.is_none(), "{:?}", s.aborted);
    assert!(s.max_err[0] < 0.1, "tail max error {}", s.max_err[0]);
    assert!(s.rms_err[0] < 0.05, "tail RMS error {}", s.rms_err[0]);
    assert!(s.plant_max < 10.0 && s.state_max < 100.0, "{s:?}");
    assert!(s.v_max[0] < 5.0, "|v| over [5, 20] s: {}", s.v_max[0]);
}

#[test]
fn semi_implicit_for_example3_is_allowed_only_where_the_stiffness_check_passes() {
    // As configured (ς = 0.1) the frozen-G step amplifies nothing the L-stable step damps, and the
    // loop tracks like Rosenbrock.
    let f = example(3);
    let p = params(3, Some(MethodChoice::SemiImplicit), None);
    let fig = stiffness_figure(&p, 1e-3);
    assert!(fig.passes(), "{fig:?}");
    let s = run_loop(&p, &f.plant, &LoopOpts::default());
    assert!(s.aborted.is_none() && s.max_err[0] < 0.1, "{s:?}");

    // With ς = 0.01, G reaches ~1e13 at the probes and second-derivative stiffness appears outside
    // G·χ_m: the check fails and Controller::new refuses the method, naming the field and the figures.
    let text = example_text(3)
        .replacen("varsigma = 0.1", "varsigma = 0.01", 1)
        .replacen("method = \"auto\"", "method = \"semi-implicit\"", 1);
    let f = File::from_toml(&text).unwrap();
    let p = build_params(&f.controller, &f.reference).unwrap();
    let fig = stiffness_figure(&p, 1e-3);
    assert!(!fig.passes() && fig.ratio() > 10.0, "{fig:?}");
    let err = Controller::new(&p, 1e-3).unwrap_err();
    assert_eq!(err.field(), "controller.method");
    let msg = err.to_string();
    assert!(
        msg.contains("rosenbrock") && msg.contains("ρ(I + hDJ)"),
        "{msg}"
    );
    // Examples 1 and 2 (m = 2) pass the same check.
    for ex in [1, 2] {
        let fig = stiffness_figure(&params(ex, None, None), 1e-3);
        assert!(fig.passes(), "ex{ex}: {fig:?}");
    }
}

#[test]
fn rosenbrock_with_the_time_term_loses_example2_at_1ms() {
    // Documents why t is explicit in the Rosenbrock scheme (discretize.rs): with the ∂f/∂t and
    // ∂v/∂t terms, one substep per 1 ms tick loses subsystem 2 at its first tanh-band crossing.
    let f = example(2);
    let p = params(2, Some(MethodChoice::Rosenbrock), None);
    let mut ctl = Controller::new(&p, 1e-3).unwrap();
    ctl.set_rosenbrock_time_term(true);
    let mut sim = fuzzloop_plant::config::build_plant(&f.plant).unwrap();
    let (mut y, mut yr, mut v, mut u) = ([0.0; 2], [0.0; 2], [0.0; 2], [0.0; 2]);
    let mut worst_tail = 0.0f64;
    for k in 0..20_000 {
        let t = k as f64 * 1e-3;
        sim.output(&mut y);
        ctl.reference(t, &mut yr);
        if t >= 10.0 {
            worst_tail = worst_tail.max((y[1] - yr[1]).abs());
        }
        if ctl.step(t, &y, &mut v).is_err() {
            worst_tail = f64::INFINITY;
            break;
        }
        sim.advance(t, 1e-3, &v, &mut u);
    }
    assert!(
        worst_tail > 1.0,
        "tail max error of y2 with the time term: {worst_tail}"
    );
}

#[test]
fn bad_input_is_refused_and_nothing_moves() {
    let p = params(1, None, None);
    let mut ctl = Controller::new(&p, 1e-3).unwrap();
    let mut v = [0.0; 2];
    ctl.step(0.0, &[0.2, 0.1], &mut v).unwrap();
    let before = ctl.state().to_vec();
    let e = ctl.step(1e-3, &[f64::NAN, 0.1], &mut v).unwrap_err();
    assert!(matches!(e, StepError::BadInput { .. }), "{e}");
    assert!(e.to_string().contains("y[1]"), "{e}");
    assert!(ctl.step(1e-3, &[0.1], &mut v).is_err());
    assert!(ctl.step(f64::INFINITY, &[0.1, 0.1], &mut v).is_err());
    assert_eq!(ctl.state(), &before[..]);
    // A finite but absurd y drives the state to inf: reported with the time, and rolled back.
    let e = ctl.step(0.5, &[1.7e308, 0.1], &mut v).unwrap_err();
    match &e {
        StepError::NonFinite { t, what } => {
            assert!((*t - 0.501).abs() < 1e-12, "{e}");
            assert!(!what.is_empty());
        }
        other => panic!("{other}"),
    }
    assert!(e.to_string().contains("0.501"), "{e}");
    assert_eq!(ctl.state(), &before[..]);
    assert!(Controller::new(&p, 0.0).is_err());
    assert!(Controller::new(&p, f64::NAN).is_err());
    // The same for Rosenbrock.
    let p = params(2, Some(MethodChoice::Rosenbrock), None);
    let mut ctl = Controller::new(&p, 1e-3).unwrap();
    let before = ctl.state().to_vec();
    assert!(ctl.step(0.0, &[1.7e308, 0.0], &mut v).is_err());
    assert_eq!(ctl.state(), &before[..]);
}

#[test]
fn freeze_and_reset_hooks() {
    let p = params(1, None, None);
    let nx = p.n_xhat();
    let mut ctl = Controller::new(&p, 1e-3).unwrap();
    let s0 = ctl.state().to_vec();
    let mut v = [0.0; 2];
    let mut yr = [0.0; 2];
    for k in 0..200 {
        let t = k as f64 * 1e-3;
        ctl.reference(t, &mut yr);
        ctl.step(t, &[yr[0] + 0.1, yr[1] - 0.1], &mut v).unwrap();
    }
    let learnt = ctl.state().to_vec();
    assert_ne!(learnt[nx..], s0[nx..], "θ and ε̂ adapt");
    ctl.set_adaptation_frozen(true);
    for k in 200..400 {
        let t = k as f64 * 1e-3;
        ctl.reference(t, &mut yr);
        ctl.step(t, &[yr[0] + 0.1, yr[1] - 0.1], &mut v).unwrap();
    }
    assert_eq!(ctl.state()[nx..], learnt[nx..], "frozen: θ' = ε̂' = 0");
    assert_ne!(ctl.state()[..nx], learnt[..nx], "the observer still runs");
    ctl.reset_observer();
    assert_eq!(ctl.xhat(), &s0[..nx]);
    assert_eq!(ctl.state()[nx..], learnt[nx..]);
    ctl.reset();
    assert_eq!(ctl.state(), &s0[..]);
    assert_eq!(ctl.n(), 2);
    assert_eq!(ctl.orders(), &[2, 2]);
    assert_eq!(ctl.method().to_string(), "semi-implicit");
    assert_eq!(Method::Rosenbrock.name(), "rosenbrock");
    assert_eq!(ctl.substeps(), 1);
}
