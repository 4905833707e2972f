//! How `sim` (and `check-config`) assemble a loop from a config: the plant's subsystem orders must
//! equal the controller's, overrides of period and duration apply, and a refused combination names
//! its field. In-process, through `fuzzloop_tools::sim`.

use fuzzloop_controller::config::MethodChoice;
use fuzzloop_tests::example;
use fuzzloop_tools::sim::{SimSettings, build_loop};
use std::time::Duration;

#[test]
fn plant_orders_must_equal_the_controllers() {
    let mut cfg = example(1);
    cfg.file.plant = example(3).file.plant; // a third-order plant under a 2 x 2nd-order controller
    let err = build_loop(&cfg.file, 1e-3).err().expect("must be refused");
    assert_eq!(err.field(), Some("plant.model"), "{err}");
    let msg = err.to_string();
    assert!(msg.contains("[3]") && msg.contains("[2, 2]"), "{msg}");
}

#[test]
fn every_builtin_config_builds_a_matching_loop() {
    for n in 1..=3u8 {
        let cfg = example(n);
        let lp = build_loop(&cfg.file, 1e-3).unwrap_or_else(|e| panic!("example{n}: {e}"));
        assert_eq!(lp.controller.orders(), lp.plant.orders());
        assert_eq!(lp.plant.model().name(), format!("example{n}"));
        assert_eq!(lp.controller_state_names.len(), lp.controller.state().len());
    }
}

#[test]
fn command_line_overrides_the_run_section() {
    let cfg = example(1);
    let s = SimSettings::new(&cfg.file, None, None).unwrap();
    assert_eq!(
        (s.period, s.duration, s.ticks()),
        (Duration::from_millis(1), Duration::from_secs(20), 20_000)
    );
    let s = SimSettings::new(
        &cfg.file,
        Some(Duration::from_micros(100)),
        Some(Duration::from_secs(3)),
    )
    .unwrap();
    assert_eq!(s.ticks(), 30_000);
    let err = SimSettings::new(
        &cfg.file,
        Some(Duration::from_secs(2)),
        Some(Duration::from_secs(1)),
    )
    .unwrap_err();
    assert_eq!(err.field(), Some("--duration"));
}

#[test]
fn semi_implicit_is_checked_before_it_is_allowed_for_the_third_order_example() {
    // Spec §8: the frozen-G scheme relies on the stiffness sitting in the last step's G term. For
    // m = 3 the controller measures it (discretize::stiffness_figure) before allowing the scheme.
    // With the paper's ς = 0.01 the check fails (further stiff directions of order ε̂/ς²) and the
    // scheme is refused through `controller.method`; Example 3's own ς = 0.1 passes it.
    let mut cfg = example(3);
    cfg.file.controller.method = MethodChoice::SemiImplicit;
    assert!(
        build_loop(&cfg.file, 1e-3).is_ok(),
        "Example 3 (ς = 0.1) passes the stiffness check"
    );
    cfg.file.controller.subsystem[0].varsigma = 0.01;
    match build_loop(&cfg.file, 1e-3) {
        Err(e) => assert_eq!(e.field(), Some("controller.method"), "{e}"),
        Ok(_) => panic!("semi-implicit accepted for m = 3 with ς = 0.01"),
    }
}
