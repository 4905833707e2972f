//! The generated fourth-order chains of issue 16 (`fuzzloop_controller::chain`, n chains of four
//! integrators behind a dead zone) in a closed loop at T = 1 ms with Rosenbrock: with the m = 4
//! design they stay bounded and track over 20 s; with the m ≤ 3 design, or with the m = 4 gains
//! from rest, they leave the bound (docs/payload-and-size.md, "The m = 4 design").
//! Deterministic: the bounds below have a margin of about 1.7× over what the loop measures.

use fuzzloop_controller::chain::{ChainSize, Design, chain_config, chain_config_with, design};
use fuzzloop_controller::config::build_params;
use fuzzloop_tests::law_loop::{File, LoopOpts, Summary, run_loop};

fn run(text: &str, duration: f64) -> Summary {
    let f = File::from_toml(text).expect("generated config parses");
    let p = build_params(&f.controller, &f.reference).expect("generated config validates");
    let o = LoopOpts {
        duration,
        tail_from: duration / 2.0,
        ..LoopOpts::default()
    };
    run_loop(&p, &f.plant, &o)
}

fn assert_tracks(n: usize) {
    let size = ChainSize::new(n, 4);
    let s = run(&chain_config(size, "1ms", "20s", "rosenbrock"), 20.0);
    assert!(s.aborted.is_none(), "{}: {:?}", size.key(), s.aborted);
    for i in 0..n {
        // Measured (2026-12-25): tail max 0.057, RMS 0.035, |v| over [5, 20] s 0.73.
        assert!(
            s.max_err[i] < 0.1,
            "{}: y{} tail max error {}",
            size.key(),
            i + 1,
            s.max_err[i]
        );
        assert!(
            s.rms_err[i] < 0.06,
            "{}: y{} tail RMS {}",
            size.key(),
            i + 1,
            s.rms_err[i]
        );
        assert!(
            s.v_max[i] < 1.5,
            "{}: |v{}| over [5, 20] s {}",
            size.key(),
            i + 1,
            s.v_max[i]
        );
    }
    assert!(
        s.plant_max < 10.0 && s.state_max < 100.0,
        "{}: {s:?}",
        size.key()
    );
}

#[test]
fn n1_m4_chain_stays_bounded_and_tracks_for_20s() {
    assert_tracks(1);
}

#[test]
fn n2_m4_chain_stays_bounded_and_tracks_for_20s() {
    assert_tracks(2);
}

#[test]
fn m4_chain_leaves_the_bound_with_the_lower_orders_design_or_from_rest() {
    let size = ChainSize::new(1, 4);
    let low = design(3);
    let s = run(
        &chain_config_with(size, &low, "1ms", "20s", "rosenbrock"),
        20.0,
    );
    assert!(s.aborted.is_some(), "the m <= 3 design at m = 4: {s:?}");
    let rest = Design {
        on_reference: false,
        ..design(4)
    };
    let s = run(
        &chain_config_with(size, &rest, "1ms", "20s", "rosenbrock"),
        20.0,
    );
    assert!(s.aborted.is_some(), "the m = 4 gains from rest: {s:?}");
}
