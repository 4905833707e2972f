//! The hot path allocates nothing (issue 2 acceptance): with a counting global allocator, 1000
//! controller steps of every example and both methods leave the allocation count unchanged, and
//! so do answers through the gap rule after gaps within and past the watchdog (issue 20: the
//! catch-up, the frozen safe ticks and the re-entry's alignment).

use fuzzloop_controller::config::MethodChoice;
use fuzzloop_law::{Applied, Controller, GapPolicy, GapSource, GapStepper, Reentry};
use fuzzloop_tests::law_loop::*;

/// A gap of held ticks, then safe ones from `safe_from` on (v = 0), with no drained sample.
struct HeldThenSafe {
    safe_from: u64,
}

impl GapSource for HeldThenSafe {
    fn sample_y(&self, _: u64, _: &mut [f64]) -> bool {
        false
    }

    fn applied(&self, tick: u64, v: &mut [f64]) -> Applied {
        if tick >= self.safe_from {
            v.fill(0.0);
            Applied::Safe
        } else {
            v.fill(0.5);
            Applied::Held
        }
    }
}
use fuzzloop_rt::alloc_count::thread_allocations;

#[test]
fn a_thousand_steps_allocate_nothing() {
    // One test function only: the counter is global, and other tests in this binary would allocate
    // concurrently.
    for (ex, method) in [
        (1, MethodChoice::SemiImplicit),
        (1, MethodChoice::Rosenbrock),
        (2, MethodChoice::SemiImplicit),
        (2, MethodChoice::Rosenbrock),
        (3, MethodChoice::Rosenbrock),
    ] {
        let p = params(ex, Some(method), Some(2));
        let mut ctl = Controller::new(&p, 1e-3).unwrap();
        let n = ctl.n();
        let mut y = vec![0.0; n];
        let mut yr = vec![0.0; n];
        let mut v = vec![0.0; n];
        let mut g = vec![0.0; n];
        let mut dc = vec![0.0; ctl.state().len()];
        let mut stepper = GapStepper::new(n);
        let policy = GapPolicy {
            max_catchup: 100,
            watchdog_ticks: 10,
            reentry: Reentry::Align,
            widen: 1000.0,
            fade_s: 0.1,
            bound: 1.4,
            envelope_s: 2.0,
        };
        // Warm up (first-touch, lazy statics).
        ctl.step(0.0, &y, &mut v).unwrap();
        let before = thread_allocations();
        for k in 1..=1000 {
            let t = k as f64 * 1e-3;
            ctl.reference(t, &mut yr);
            for i in 0..n {
                // The reference plus a small offset: the law works across its tanh band.
                y[i] = yr[i] + 0.01 * (3.0 * t).sin();
            }
            ctl.step(t, &y, &mut v).unwrap();
            let _ = ctl.xhat();
            let _ = ctl.state();
            ctl.law_command(t, &y, &mut v, &mut g);
            ctl.derivative(t, &y, &mut dc);
            if k == 500 {
                ctl.set_adaptation_frozen(true);
                ctl.reset_observer();
            }
        }
        ctl.set_adaptation_frozen(false);
        // Answers 1001, then 1007 (a gap of 5 held ticks), then 1040 (32 ticks, safe from the
        // 10th: caught up, frozen there, and re-aligned).
        let src = HeldThenSafe { safe_from: 1017 };
        for k in [1001u64, 1007, 1040] {
            let t = k as f64 * 1e-3;
            ctl.reference(t, &mut yr);
            let out = stepper
                .answer(&mut ctl, &policy, k, t, &yr, &src, &mut v)
                .unwrap();
            assert_eq!(out.aligned, k == 1040, "example {ex}, answer {k}: {out:?}");
        }
        ctl.reset();
        let after = thread_allocations();
        assert_eq!(
            after - before,
            0,
            "example {ex} {method:?}: {} allocations in 1000 steps",
            after - before
        );
        assert!(v.iter().all(|x| x.is_finite()));
    }
}
