//! The gap rule (issue 20): how the controller answers sample k when its previous answer was for
//! sample j < k − 1, so that it knows how long it was away.
//!
//! A gap is a run of ticks j+1 .. k−1 the controller never answered: the plant stalled (no
//! samples), the controller stalled, or samples were lost. During it the plant moved on: it held
//! the last command for up to K ticks (`loop.watchdog_ticks`), then applied its safe command. If
//! the controller simply stepped tick k from where its state stood, its observer x̂ would have
//! stood still while y moved, and the first sample after the gap would enter through the law's
//! high-gain terms (∂α/∂y ~ ε̂/ς) with a large y − x̂: the command spikes. So, before it steps tick
//! k, [`GapStepper::answer`]:
//!
//! 1. **catches up** over the gap, one [`Controller::step_applied`] per gap tick i, with
//!    - **the y rule**: the real y of a sample of tick i the caller drained but did not answer
//!      ([`GapSource::sample_y`]); otherwise y interpolated linearly between the last answered
//!      sample y_j and y_k;
//!    - **the v rule**: the command the plant really applied over tick i
//!      ([`GapSource::applied`]: held, or safe);
//!    - adaptation frozen over the ticks on which the plant was in its safe state;
//!
//!    at most `max_catchup` ticks: a longer gap is not integrated (today's rule: the state stands
//!    still, and adaptation stays frozen for the next K answers);
//! 2. **re-enters** after a gap in which the plant was safe, with `Reentry::Align`:
//!    [`Controller::align`] sets x̂_{i,j+1} := α_{i,j} (j = 1 .. m_i − 1), so that the
//!    backstepping errors χ_{i,j≥2} vanish. The unmeasured states really drifted while u was the
//!    safe command, and catching up alone is not enough (an independent study of Example 1 found
//!    peaks of 2.4–22× undisturbed for gaps of 20–100 ticks with the catch-up alone, 1.00–1.33×
//!    with the alignment). With it, the robust term's tanh width is widened
//!    ([`Controller::widen_robust`]: ς_i → W·ς_i, fading back to ς_i with time constant τ_f,
//!    `loop.reentry_widen`, `loop.reentry_fade`), and the alignment uses the widened law. The
//!    tracking error the safe episode left is real, and the robust term −ε̂_i tanh(χ_{i,1}/ς_i)
//!    (42) answers it with the gain ε̂_i/ς_i, the law's largest (∂α/∂y, spec §8): on Example 2
//!    that turned a 50-tick gap into commands 13× their normal envelope; widened, the same gap
//!    stays within 1.3× (docs/timing-faults.md). And, after a gap that was caught up, the
//!    commands sent are bounded for 5 τ_f ([`Controller::bound_commands`], `loop.reentry_bound`):
//!    |v_i| <= c·E_i, E_i the command's peak over the `loop.reentry_envelope` of commands sent
//!    before the re-entry; only the command is clipped, the controller's state stays the law's own. What the
//!    widening leaves on Example 2 after 100 ms is a sustained recovery at 1.6× the envelope;
//!    the bound spreads it over a few more ticks;
//! 3. steps tick k exactly as [`Controller::step`] always does.
//!
//! A tick whose own sample was answered is never re-integrated, even if the plant held an older
//! command over it because the new one was lost or late: the controller keeps its own command for
//! it (re-integrating the observer with the older command makes it a delayed-command observer,
//! unstable at ≥ 2 ticks of delay). Only the ticks it never answered use the applied command.
//!
//! With no gap (every sample answered), [`GapStepper::answer`] is one [`Controller::step`]: the
//! golden trace and the paper's figures do not move. Nothing here allocates after
//! [`GapStepper::new`].

use crate::controller::{Controller, StepError};

/// What the plant applied over one tick, as far as the controller's gap rule needs it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Applied {
    /// A command that answered the tick (or an earlier one) held because none came in time.
    Held,
    /// The plant's safe command (its watchdog had tripped).
    Safe,
}

/// What the caller knows about the ticks of a gap.
pub trait GapSource {
    /// The measured y of gap tick `tick`, if a sample of it was received (drained, not
    /// answered); writes it into `y` and returns true. Otherwise returns false.
    fn sample_y(&self, tick: u64, y: &mut [f64]) -> bool;
    /// The command the plant applied over gap tick `tick` [t_tick, t_tick + T], into `v`.
    fn applied(&self, tick: u64, v: &mut [f64]) -> Applied;
}

/// What to do on the answer after a gap in which the plant was safe (`loop.reentry`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Reentry {
    /// Align the unmeasured estimates: χ_{i,j} = 0 for j >= 2 ([`Controller::align`]).
    #[default]
    Align,
    /// Nothing: step the ordinary law from the caught-up state.
    None,
}

/// The gap rule's settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GapPolicy {
    /// The longest gap that is integrated, in ticks (`loop.max_catchup` / T).
    pub max_catchup: u64,
    /// The plant's watchdog K (`loop.watchdog_ticks`): after a gap too long to catch up,
    /// adaptation stays frozen for this many answers.
    pub watchdog_ticks: u64,
    /// Re-entry after the safe state.
    pub reentry: Reentry,
    /// With [`Reentry::Align`]: the factor W ≥ 1 the robust term's width ς_i is widened by at the
    /// re-entry (1: not widened; `loop.reentry_widen`).
    pub widen: f64,
    /// The time constant τ_f of its fade back to ς_i, in seconds (`loop.reentry_fade`).
    pub fade_s: f64,
    /// With [`Reentry::Align`]: the re-entry bound's factor c (`loop.reentry_bound`; 0: none):
    /// for 5 τ_f after the re-entry, |v_i| <= c·E_i, E_i the peak |v_i| sent over the
    /// [`GapPolicy::envelope_s`] before it ([`Controller::bound_commands`]).
    pub bound: f64,
    /// The window of that envelope, in seconds (`loop.reentry_envelope`).
    pub envelope_s: f64,
}

/// How long the re-entry bound lasts, in widening fade time constants τ_f (by then W − 1 has
/// fallen to e^{−5} < 1 % of its start).
pub const BOUND_FADES: f64 = 5.0;

/// What one [`GapStepper::answer`] did before its ordinary step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct GapOutcome {
    /// Ticks since the previous answer, minus one (0: no gap).
    pub gap: u64,
    /// Gap ticks integrated (0, or `gap` when `gap <= max_catchup`).
    pub caught_up: u64,
    /// The gap was longer than `max_catchup` and was not integrated.
    pub beyond_catchup: bool,
    /// The plant was safe during the gap (or the gap was too long to tell).
    pub safe: bool,
    /// [`Controller::align`] ran before the step.
    pub aligned: bool,
    /// The step of tick k ran with the adaptation frozen (the controller's own flag, or the K
    /// answers after a gap past `max_catchup`).
    pub frozen: bool,
}

/// The controller's memory of its previous answer, and the gap rule's scratch.
#[derive(Debug, Clone)]
pub struct GapStepper {
    last: Option<u64>,
    y_last: Vec<f64>,
    y_gap: Vec<f64>,
    v_gap: Vec<f64>,
    freeze_left: u64,
}

impl GapStepper {
    /// A stepper for `n` outputs and inputs, with no answer yet.
    pub fn new(n: usize) -> Self {
        GapStepper {
            last: None,
            y_last: vec![0.0; n],
            y_gap: vec![0.0; n],
            v_gap: vec![0.0; n],
            freeze_left: 0,
        }
    }

    /// Forgets the previous answer (a new plant, or a reset controller): the next answer has no
    /// gap.
    pub fn forget(&mut self) {
        self.last = None;
        self.freeze_left = 0;
    }

    /// The tick of the previous answer.
    pub fn last_answered(&self) -> Option<u64> {
        self.last
    }

    /// Answers sample k (y_k at t_k): the gap rule (module docs), then [`Controller::step`],
    /// whose command goes into `v`. On an error the controller keeps what the gap ticks before
    /// the failing one did (each is rolled back on its own), and the answer is not recorded.
    pub fn answer(
        &mut self,
        c: &mut Controller,
        policy: &GapPolicy,
        k: u64,
        t_k: f64,
        y_k: &[f64],
        src: &impl GapSource,
        v: &mut [f64],
    ) -> Result<GapOutcome, StepError> {
        let mut out = GapOutcome::default();
        if policy.bound > 0.0 {
            c.set_envelope_window(policy.envelope_s);
        }
        if let Some(j) = self.last
            && k > j + 1
        {
            out.gap = k - j - 1;
            if out.gap <= policy.max_catchup {
                self.catch_up(c, j, k, t_k, y_k, src, &mut out)?;
            } else {
                out.beyond_catchup = true;
                out.safe = true;
                self.freeze_left = policy.watchdog_ticks;
            }
            if out.safe && policy.reentry == Reentry::Align {
                c.widen_robust(policy.widen, policy.fade_s);
                if policy.bound > 0.0 && !out.beyond_catchup {
                    let ticks = (BOUND_FADES * policy.fade_s / c.period()).round() as u64;
                    c.bound_commands(policy.bound, ticks);
                }
                c.align(t_k, y_k)?;
                out.aligned = true;
            }
        }
        let frozen = c.adaptation_frozen();
        if self.freeze_left > 0 {
            c.set_adaptation_frozen(true);
        }
        out.frozen = c.adaptation_frozen();
        let r = c.step(t_k, y_k, v);
        c.set_adaptation_frozen(frozen);
        r?;
        self.freeze_left = self.freeze_left.saturating_sub(1);
        self.last = Some(k);
        self.y_last.copy_from_slice(y_k);
        Ok(out)
    }

    /// Integrates gap ticks j+1 .. k−1 with the y and v rules.
    fn catch_up(
        &mut self,
        c: &mut Controller,
        j: u64,
        k: u64,
        t_k: f64,
        y_k: &[f64],
        src: &impl GapSource,
        out: &mut GapOutcome,
    ) -> Result<(), StepError> {
        let period = c.period();
        let span = (k - j) as f64;
        for i in j + 1..k {
            if !src.sample_y(i, &mut self.y_gap) {
                let a = (i - j) as f64 / span;
                for ((g, &yj), &yk) in self.y_gap.iter_mut().zip(&self.y_last).zip(y_k) {
                    *g = yj + a * (yk - yj);
                }
            }
            let safe = src.applied(i, &mut self.v_gap) == Applied::Safe;
            out.safe |= safe;
            let t_i = t_k - (k - i) as f64 * period;
            c.step_applied(t_i, &self.y_gap, &self.v_gap, safe)?;
            out.caught_up += 1;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discretize::tests::example_params;
    use crate::law::Law;
    use crate::params::ControllerParams;

    const T: f64 = 1e-3;

    /// A synthetic y near the reference (the tests need a state that moved, not a plant).
    fn y_at(p: &ControllerParams, t: f64, y: &mut [f64]) {
        for (i, o) in y.iter_mut().enumerate() {
            let mut yr = [0.0; crate::MAX_ORDER + 1];
            p.reference.outputs[i].derivatives(t, &mut yr);
            *o = yr[0] + 0.05 * (3.0 * t + i as f64).sin();
        }
    }

    /// 300 answered ticks from the initial state.
    fn warmed(p: &ControllerParams) -> (Controller, GapStepper) {
        let mut c = Controller::new(p, T).unwrap();
        let mut g = GapStepper::new(c.n());
        let n = c.n();
        let (mut y, mut v) = (vec![0.0; n], vec![0.0; n]);
        for k in 0..300u64 {
            let t = k as f64 * T;
            y_at(p, t, &mut y);
            g.answer(&mut c, &POLICY, k, t, &y, &NoGap, &mut v).unwrap();
        }
        (c, g)
    }

    const POLICY: GapPolicy = GapPolicy {
        max_catchup: 100,
        watchdog_ticks: 10,
        reentry: Reentry::None,
        widen: 1.0,
        fade_s: 0.1,
        bound: 0.0,
        envelope_s: 2.0,
    };

    struct NoGap;
    impl GapSource for NoGap {
        fn sample_y(&self, _: u64, _: &mut [f64]) -> bool {
            unreachable!("no gap")
        }
        fn applied(&self, _: u64, _: &mut [f64]) -> Applied {
            unreachable!("no gap")
        }
    }

    /// A gap after tick `from`: the held command `held` for K ticks, then zero; drained samples
    /// for the ticks in `drained`, with y from [`y_at`].
    struct Stall<'a> {
        p: &'a ControllerParams,
        from: u64,
        held: Vec<f64>,
        drained: &'a [u64],
    }
    impl GapSource for Stall<'_> {
        fn sample_y(&self, tick: u64, y: &mut [f64]) -> bool {
            if self.drained.contains(&tick) {
                y_at(self.p, tick as f64 * T, y);
                true
            } else {
                false
            }
        }
        fn applied(&self, tick: u64, v: &mut [f64]) -> Applied {
            if tick - self.from <= POLICY.watchdog_ticks {
                v.copy_from_slice(&self.held);
                Applied::Held
            } else {
                v.fill(0.0);
                Applied::Safe
            }
        }
    }

    fn close(a: &[f64], b: &[f64], tol: f64) -> Result<(), String> {
        for (i, (x, y)) in a.iter().zip(b).enumerate() {
            if (x - y).abs() > tol * y.abs().max(1.0) {
                return Err(format!("entry {i}: {x} vs {y}"));
            }
        }
        Ok(())
    }

    #[test]
    fn with_no_gap_an_answer_is_the_plain_step() {
        let p = example_params(1);
        let mut a = Controller::new(&p, T).unwrap();
        let mut b = a.clone();
        let mut g = GapStepper::new(2);
        let (mut y, mut va, mut vb) = ([0.0; 2], [0.0; 2], [0.0; 2]);
        for k in 0..500u64 {
            let t = k as f64 * T;
            y_at(&p, t, &mut y);
            let o = g
                .answer(&mut a, &POLICY, k, t, &y, &NoGap, &mut va)
                .unwrap();
            assert_eq!(o, GapOutcome::default());
            b.step(t, &y, &mut vb).unwrap();
            assert_eq!(va, vb);
        }
        assert_eq!(a.state(), b.state());
    }

    /// The unit test: after a gap of g ticks the state equals the controller's ODE
    /// integrated over the gap with 50× the substeps, with the gap rule's y (drained samples,
    /// else linear between y_j and y_k) and the applied v (held for K ticks, then safe with
    /// adaptation frozen), to 1e-6; then the ordinary step of tick k.
    #[test]
    fn a_gap_is_integrated_with_the_rules_y_and_the_applied_v() {
        for ex in [1, 2, 3] {
            let p = example_params(ex);
            for gap in [1u64, 5, 10, 25] {
                let (mut a, mut g) = warmed(&p);
                let n = a.n();
                let j = g.last_answered().unwrap();
                let k = j + gap + 1;
                let t_k = k as f64 * T;
                let held = vec![0.7; n];
                let drained = [j + 2, j + 3];
                let src = Stall {
                    p: &p,
                    from: j,
                    held: held.clone(),
                    drained: &drained,
                };
                let (mut y_j, mut y_k) = (vec![0.0; n], vec![0.0; n]);
                y_at(&p, j as f64 * T, &mut y_j);
                y_at(&p, t_k, &mut y_k);

                // The reference: the same start, 50× the substeps, the rules written out here.
                let mut fine = p.clone();
                fine.substeps *= 50;
                let mut b = Controller::new(&fine, T).unwrap();
                b.set_state(a.state()).unwrap();
                let (mut yi, mut vi) = (vec![0.0; n], vec![0.0; n]);
                for i in j + 1..k {
                    if !src.sample_y(i, &mut yi) {
                        let s = (i - j) as f64 / (k - j) as f64;
                        for q in 0..n {
                            yi[q] = y_j[q] + s * (y_k[q] - y_j[q]);
                        }
                    }
                    let safe = src.applied(i, &mut vi) == Applied::Safe;
                    b.step_applied(i as f64 * T, &yi, &vi, safe).unwrap();
                }
                let mut c = Controller::new(&p, T).unwrap();
                c.set_state(b.state()).unwrap();
                let (mut va, mut vc) = (vec![0.0; n], vec![0.0; n]);
                c.step(t_k, &y_k, &mut vc).unwrap();

                let o = g
                    .answer(&mut a, &POLICY, k, t_k, &y_k, &src, &mut va)
                    .unwrap();
                assert_eq!((o.gap, o.caught_up), (gap, gap), "example {ex}");
                assert_eq!(
                    o.safe,
                    gap > POLICY.watchdog_ticks,
                    "example {ex}, gap {gap}"
                );
                assert!(!o.aligned);
                close(a.state(), c.state(), 1e-6)
                    .unwrap_or_else(|e| panic!("example {ex}, gap {gap}: {e}"));
                close(&va, &vc, 1e-6).unwrap_or_else(|e| panic!("example {ex}, gap {gap}: v {e}"));
            }
        }
    }

    #[test]
    fn safe_gap_ticks_freeze_the_adaptation() {
        let p = example_params(1);
        let (a, _) = warmed(&p);
        let mut held = a.clone();
        let mut safe = a.clone();
        let y = [0.3, -0.2];
        held.step_applied(0.3, &y, &[1.0, 1.0], false).unwrap();
        safe.step_applied(0.3, &y, &[1.0, 1.0], true).unwrap();
        let nx = p.n_xhat();
        // x̂ moves either way; θ and ε̂ only while the plant was not safe.
        assert_ne!(&safe.state()[..nx], &a.state()[..nx]);
        assert_eq!(&safe.state()[nx..], &a.state()[nx..]);
        assert_ne!(&held.state()[nx..], &a.state()[nx..]);
    }

    #[test]
    fn align_zeroes_the_backstepping_errors_for_any_order() {
        // Example 1 and 2 have m = 2, Example 3 has m = 3.
        for ex in [1, 2, 3] {
            let p = example_params(ex);
            let (mut a, _) = warmed(&p);
            let n = a.n();
            let mut y = vec![0.0; n];
            let t = 0.4;
            y_at(&p, t, &mut y);
            let mut drifted = a.state().to_vec();
            for x in drifted[..p.n_xhat()].iter_mut() {
                *x += 0.3; // the unmeasured states drifted
            }
            a.set_state(&drifted).unwrap();
            let theta_before = a.state()[p.n_xhat()..].to_vec();
            a.align(t, &y).unwrap();
            assert_eq!(&a.state()[p.n_xhat()..], &theta_before[..]);
            for (i, sp) in p.subsystems.iter().enumerate() {
                let law = Law {
                    sub: sp,
                    frozen: false,
                };
                let mut yr = [0.0; crate::MAX_ORDER + 1];
                p.reference.outputs[i].derivatives(t, &mut yr);
                let w = law.vars_from_state(y[i], &yr, a.state());
                for j in 1..sp.order {
                    let chi = w.xhat[j] - law.alpha(j, &w).unwrap();
                    assert!(
                        chi.abs() < 1e-12,
                        "example {ex}: chi[{},{}] = {chi}",
                        i + 1,
                        j + 1
                    );
                }
            }
        }
    }

    #[test]
    fn a_gap_past_max_catchup_is_not_integrated_and_freezes_k_answers() {
        let p = example_params(1);
        let (mut a, mut g) = warmed(&p);
        let before = a.state().to_vec();
        let j = g.last_answered().unwrap();
        let k = j + POLICY.max_catchup + 2;
        let src = Stall {
            p: &p,
            from: j,
            held: vec![0.0; 2],
            drained: &[],
        };
        let policy = GapPolicy {
            reentry: Reentry::Align,
            ..POLICY
        };
        let mut y = [0.0; 2];
        let mut v = [0.0; 2];
        y_at(&p, k as f64 * T, &mut y);
        let o = g
            .answer(&mut a, &policy, k, k as f64 * T, &y, &src, &mut v)
            .unwrap();
        assert!(o.beyond_catchup && o.aligned && o.caught_up == 0);
        let nx = p.n_xhat();
        assert_eq!(
            &a.state()[nx..],
            &before[nx..],
            "adaptation frozen on the answer"
        );
        for q in 1..POLICY.watchdog_ticks {
            let kq = k + q;
            y_at(&p, kq as f64 * T, &mut y);
            let th = a.state()[nx..].to_vec();
            g.answer(&mut a, &policy, kq, kq as f64 * T, &y, &NoGap, &mut v)
                .unwrap();
            assert_eq!(&a.state()[nx..], &th[..], "answer {q} after the gap");
        }
        let th = a.state()[nx..].to_vec();
        let kq = k + POLICY.watchdog_ticks;
        y_at(&p, kq as f64 * T, &mut y);
        g.answer(&mut a, &policy, kq, kq as f64 * T, &y, &NoGap, &mut v)
            .unwrap();
        assert_ne!(
            &a.state()[nx..],
            &th[..],
            "adaptation resumes after K answers"
        );
        assert!(!a.adaptation_frozen());
    }

    #[test]
    fn a_safe_reentry_widens_the_robust_term_and_it_fades_back() {
        let p = example_params(2);
        let (mut a, mut g) = warmed(&p);
        assert_eq!(
            a.robust_widening(),
            1.0,
            "answers without a gap never widen"
        );
        let j = g.last_answered().unwrap();
        let k = j + 30;
        let src = Stall {
            p: &p,
            from: j,
            held: vec![0.0; 2],
            drained: &[],
        };
        let policy = GapPolicy {
            reentry: Reentry::Align,
            widen: 1000.0,
            fade_s: 0.05,
            ..POLICY
        };
        let mut y = [0.0; 2];
        let mut v = [0.0; 2];
        y_at(&p, k as f64 * T, &mut y);
        let o = g
            .answer(&mut a, &policy, k, k as f64 * T, &y, &src, &mut v)
            .unwrap();
        assert!(o.aligned);
        // The re-entry's own step ran with W = 1000; each step after it fades W by e^{-T/τ_f}.
        let w = |steps: u64| 1.0 + 999.0 * (-(steps as f64) * T / 0.05).exp();
        assert!((a.robust_widening() - w(1)).abs() < 1e-9 * w(1));
        let vs = p.subsystems[1].varsigma;
        assert!((a.params().subsystems[1].varsigma - vs * w(1)).abs() < 1e-12);
        for q in 1..=2000u64 {
            let kq = k + q;
            y_at(&p, kq as f64 * T, &mut y);
            g.answer(&mut a, &policy, kq, kq as f64 * T, &y, &NoGap, &mut v)
                .unwrap();
            if q == 100 {
                assert!((a.robust_widening() - w(101)).abs() < 1e-9 * w(101));
            }
        }
        assert_eq!(a.robust_widening(), 1.0, "faded back entirely");
        assert_eq!(a.params().subsystems[1].varsigma, vs);
        // Without the alignment nothing is widened.
        let (mut b, mut gb) = warmed(&p);
        let src = Stall {
            p: &p,
            from: gb.last_answered().unwrap(),
            held: vec![0.0; 2],
            drained: &[],
        };
        let none = GapPolicy {
            reentry: Reentry::None,
            ..policy
        };
        gb.answer(&mut b, &none, k, k as f64 * T, &y, &src, &mut v)
            .unwrap();
        assert_eq!(b.robust_widening(), 1.0);
    }

    /// The re-entry bound (`loop.reentry_bound`): after a safe gap, for 5 τ_f, each command is
    /// clipped to c·E_i, E_i its peak |v_i| over the envelope window before the re-entry; the
    /// controller's state is exactly the unbounded one's throughout, and outside the bound's
    /// ticks so is every command (with no gap at all, the bound changes nothing).
    #[test]
    fn a_safe_reentry_bounds_the_command_by_its_envelope_and_leaves_the_state_alone() {
        for ex in [1, 2, 3] {
            let p = example_params(ex);
            let bounded = GapPolicy {
                reentry: Reentry::Align,
                widen: 1000.0,
                fade_s: 0.02,
                bound: 0.5,
                envelope_s: 0.1,
                ..POLICY
            };
            let free = GapPolicy {
                bound: 0.0,
                ..bounded
            };
            let mut a = Controller::new(&p, T).unwrap();
            let mut b = a.clone();
            let (mut ga, mut gb) = (GapStepper::new(a.n()), GapStepper::new(a.n()));
            let n = a.n();
            let (mut y, mut va, mut vb) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
            for k in 0..300u64 {
                let t = k as f64 * T;
                y_at(&p, t, &mut y);
                ga.answer(&mut a, &bounded, k, t, &y, &NoGap, &mut va)
                    .unwrap();
                gb.answer(&mut b, &free, k, t, &y, &NoGap, &mut vb).unwrap();
                assert_eq!(va, vb, "example {ex}: no gap, tick {k}");
            }
            assert_eq!(a.state(), b.state());
            let env: Vec<f64> = (0..n).map(|i| a.command_envelope(i)).collect();
            assert!(env.iter().all(|&e| e > 0.0), "example {ex}: {env:?}");
            let j = ga.last_answered().unwrap();
            let k = j + 30;
            let src = Stall {
                p: &p,
                from: j,
                held: vec![0.0; n],
                drained: &[],
            };
            let ticks = (BOUND_FADES * bounded.fade_s / T).round() as u64;
            for q in 0..ticks + 100 {
                let kq = k + q;
                let t = kq as f64 * T;
                y_at(&p, t, &mut y);
                let (sa, sb): (&dyn GapSource, &dyn GapSource) = if q == 0 {
                    (&src, &src)
                } else {
                    (&NoGap, &NoGap)
                };
                ga.answer(&mut a, &bounded, kq, t, &y, &Dyn(sa), &mut va)
                    .unwrap();
                gb.answer(&mut b, &free, kq, t, &y, &Dyn(sb), &mut vb)
                    .unwrap();
                assert_eq!(a.state(), b.state(), "example {ex}: tick {q} after the gap");
                for i in 0..n {
                    let want = if q < ticks {
                        let c = bounded.bound * env[i];
                        vb[i].clamp(-c, c)
                    } else {
                        vb[i]
                    };
                    assert_eq!(va[i], want, "example {ex}: v[{i}], tick {q} after the gap");
                }
            }
            assert!(
                a.bounded_ticks().iter().any(|&c| c > 0),
                "example {ex}: the test needs a clipped re-entry"
            );
            assert!(b.bounded_ticks().iter().all(|&c| c == 0));
        }
    }

    /// A `&dyn GapSource` as a `GapSource`.
    struct Dyn<'a>(&'a dyn GapSource);
    impl GapSource for Dyn<'_> {
        fn sample_y(&self, tick: u64, y: &mut [f64]) -> bool {
            self.0.sample_y(tick, y)
        }
        fn applied(&self, tick: u64, v: &mut [f64]) -> Applied {
            self.0.applied(tick, v)
        }
    }
}
