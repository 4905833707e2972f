//! Generated configs for sizing a controller (issue 16): n chains of m integrators, with the
//! paper's FLS layout, as a whole config file's text (`[run]`, `[reference]`, `[controller]`,
//! and an expression `[plant]`).
//!
//! Every subsystem i is the same chain x'_{i,j} = x_{i,j+1}, x'_{i,m} = u_i, y_i = x_{i,1}, behind
//! a mild dead zone, tracking y_{i,r} = 0.5 sin(t + i·0.3). Its controller has an FLS of 5 rules
//! (the paper's N = 5, one centre per rule shared by its inputs) at **every** step:
//! f̂_{i,j}(x̂_{i,1..j}) for j < m (only the subsystem's own estimates: the law differentiates along
//! exactly those), and f̂_{i,m}(·) at the last step, which the law lets read any estimate:
//! [`LastInputs::All`] (the paper's f_{i,m_i}(x), the whole x̂: n·m inputs; the default) or
//! [`LastInputs::Own`] (x̂_{i,1..m}). Gains and initial state per order, from [`design`]: for
//! m = 2, 3 observer (s + 4)^m (Hurwitz), c = 3, ς = 0.1 (as Example 3: the tanh width decides the
//! stiffness), τ = 1, from rest; for m = 4 a design that keeps the command's gain in range
//! (observer (s + 2)^4, c = 0.01, τ = 0.1, ς = 1, slow adaptation), started on the reference.
//!
//! The generator only writes numbers; [`crate::config::build_params`] validates them as it
//! validates any file.

use std::fmt::Write;

/// What the last step's FLS f̂_{i,m} reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LastInputs {
    /// Every estimate x̂ of every subsystem (n·m inputs): the paper's f_{i,m_i}(x).
    #[default]
    All,
    /// The subsystem's own x̂_{i,1..m} (m inputs).
    Own,
}

/// The size of a generated config.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChainSize {
    /// Subsystems, 1..=8.
    pub n: usize,
    /// The order of every subsystem, 2..=4.
    pub m: usize,
    /// The last step's FLS inputs.
    pub last: LastInputs,
}

impl ChainSize {
    /// n chains of order m, the last FLS reading every x̂.
    pub fn new(n: usize, m: usize) -> Self {
        ChainSize {
            n,
            m,
            last: LastInputs::All,
        }
    }

    /// `n4-m3` (and `-own` for [`LastInputs::Own`]): a key for tables and files.
    pub fn key(&self) -> String {
        match self.last {
            LastInputs::All => format!("n{}-m{}", self.n, self.m),
            LastInputs::Own => format!("n{}-m{}-own", self.n, self.m),
        }
    }

    /// The controller's state size n_c: per subsystem m estimates, 5 θ per step, and ε̂.
    pub fn states(&self) -> usize {
        self.n * (self.m + RULES * self.m + 1)
    }
}

/// Rules per FLS (the paper's N = 5).
pub const RULES: usize = 5;

/// The coefficients k_1..k_m of (s + p)^m: a Hurwitz observer polynomial.
fn observer_gains(m: usize, p: f64) -> Vec<f64> {
    // Binomial(m, j) p^j for j = 1..m.
    let mut k = Vec::with_capacity(m);
    let mut binom = 1.0;
    for j in 1..=m {
        binom = binom * (m + 1 - j) as f64 / j as f64;
        k.push(binom * p.powi(j as i32));
    }
    k
}

fn list(v: &[f64]) -> String {
    let items: Vec<String> = v.iter().map(|x| format!("{x:?}")).collect();
    format!("[{}]", items.join(", "))
}

/// The gains and initial state of the chains of one order m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Design {
    /// The observer's poles: (s + p)^m.
    pub observer_pole: f64,
    /// c_{i,j}, the same at every step.
    pub c: f64,
    /// τ_i.
    pub tau: f64,
    /// ς_i, the tanh width.
    pub varsigma: f64,
    /// γ̄_i, ε̂'s adaptation gain.
    pub gamma_bar: f64,
    /// γ_{i,j} of every FLS.
    pub gamma: f64,
    /// Start the plant and x̂ on the reference: x(0) = x̂(0) = (y_r, y_r', …, y_r^(m-1))(0).
    /// Otherwise both start at 0.
    pub on_reference: bool,
}

/// The design of the chains of order `m`. m = 2, 3: observer (s + 4)^m, c = 3, τ = 1, ς = 0.1,
/// γ̄ = 6, γ = 2, from rest. m = 4 (docs/payload-and-size.md, "The m = 4 design"): the damping
/// terms make ∂α_{i,j}/∂y grow like a_j ≈ G_j·a_{j-1} + k_j with G_j ≈ (3/2 + τ/2)·a_{j-1}², from
/// a_1 = c_1 + 1 + ε̂/ς: the command's gain G_4 goes as a_1^18 and k_2². So small c (0.01) and τ
/// (0.1), a slower observer (s + 2)^4, and a wide tanh (ς = 1) with slow adaptation (γ̄ = 0.5,
/// γ = 0.5) so that ε̂/ς stays ≪ 1: G_4 ≈ 1.3e9 instead of 1.5e15. And the chain starts on the
/// reference, so that no χ_{i,j} starts large: with these gains a start from rest leaves the bound.
pub fn design(m: usize) -> Design {
    if m >= 4 {
        Design {
            observer_pole: 2.0,
            c: 0.01,
            tau: 0.1,
            varsigma: 1.0,
            gamma_bar: 0.5,
            gamma: 0.5,
            on_reference: true,
        }
    } else {
        Design {
            observer_pole: 4.0,
            c: 3.0,
            tau: 1.0,
            varsigma: 0.1,
            gamma_bar: 6.0,
            gamma: 2.0,
            on_reference: false,
        }
    }
}

/// The reference of subsystem i (1-based): 0.5 sin(t + 0.3 (i - 1)).
const AMPLITUDE: f64 = 0.5;
fn phase(i: usize) -> f64 {
    0.3 * (i - 1) as f64
}

/// (y_r, y_r', …, y_r^(m-1))(0) of subsystem i, or zeros.
fn initial_state(d: &Design, i: usize, m: usize) -> Vec<f64> {
    if !d.on_reference {
        return vec![0.0; m];
    }
    let (s, c) = phase(i).sin_cos();
    let cycle = [s, c, -s, -c];
    (0..m).map(|q| AMPLITUDE * cycle[q % 4]).collect()
}

/// The whole config file of `size` at period `period` (a duration string, `"1ms"`), lasting
/// `duration` (`"5s"`), with `method` (`"auto"`, `"semi-implicit"`, `"rosenbrock"`).
pub fn chain_config(size: ChainSize, period: &str, duration: &str, method: &str) -> String {
    chain_config_with(size, &design(size.m), period, duration, method)
}

/// [`chain_config`] with the design `d` instead of [`design`]'s for the order.
pub fn chain_config_with(
    size: ChainSize,
    d: &Design,
    period: &str,
    duration: &str,
    method: &str,
) -> String {
    let ChainSize { n, m, last } = size;
    let mut s = String::new();
    let w = &mut s;
    // Writing into a String cannot fail.
    let _ = writeln!(
        w,
        "# Generated by fuzzloop_controller::chain (issue 16): {n} chains of {m} integrators."
    );
    let _ = writeln!(w, "name = \"chain-{}\"", size.key());
    let _ = writeln!(
        w,
        "description = \"{n} chains of {m} integrators, the paper's FLS layout\""
    );
    let _ = writeln!(
        w,
        "\n[run]\nperiod = \"{period}\"\nduration = \"{duration}\""
    );
    let _ = writeln!(w, "\n[loop]\nname = \"chain-{}\"", size.key());
    let _ = writeln!(w, "\n[reference]");
    for i in 1..=n {
        let _ = writeln!(
            w,
            "\n[[reference.output]]\noffset = 0.0\nsines = [{{ amplitude = {AMPLITUDE:?}, omega = 1.0, phase = {:?} }}]",
            phase(i)
        );
    }
    let _ = writeln!(w, "\n[controller]\nmethod = \"{method}\"\nsubsteps = 1");
    let centres = [2.0, 1.0, 0.0, -1.0, -2.0];
    for i in 1..=n {
        let _ = writeln!(w, "\n[[controller.subsystem]]\norder = {m}");
        let _ = writeln!(w, "k = {}", list(&observer_gains(m, d.observer_pole)));
        let _ = writeln!(w, "c = {}", list(&vec![d.c; m]));
        let _ = writeln!(
            w,
            "gamma_bar = {:?}\nsigma_bar = 0.5\nvarsigma = {:?}\ntau = {:?}\nxhat0 = {}\neps_hat0 = 0.0",
            d.gamma_bar,
            d.varsigma,
            d.tau,
            list(&initial_state(d, i, m))
        );
        for j in 1..=m {
            let inputs: Vec<[usize; 2]> = if j < m || last == LastInputs::Own {
                (1..=j).map(|q| [i, q]).collect()
            } else {
                (1..=n).flat_map(|a| (1..=m).map(move |q| [a, q])).collect()
            };
            let ins: Vec<String> = inputs.iter().map(|[a, q]| format!("[{a}, {q}]")).collect();
            let rows: Vec<String> = centres
                .iter()
                .map(|c| list(&vec![*c; inputs.len()]))
                .collect();
            let _ = writeln!(
                w,
                "\n[[controller.subsystem.fls]]\nstep = {j}\ninputs = [{}]\ngamma = {:?}\nsigma = 1.0\ncenters = [{}]\nwidth = 4.0",
                ins.join(", "),
                d.gamma,
                rows.join(", ")
            );
        }
    }
    let x0: Vec<f64> = (1..=n).flat_map(|i| initial_state(d, i, m)).collect();
    let _ = writeln!(
        w,
        "\n[plant]\nmodel = \"expr\"\nx0 = {}\nsubsteps = 10",
        list(&x0)
    );
    for _ in 0..n {
        let zeros: Vec<String> = (0..m).map(|_| "\"0\"".to_string()).collect();
        let _ = writeln!(
            w,
            "\n[[plant.subsystem]]\nf = [{}]\nd = [{}]",
            zeros.join(", "),
            zeros.join(", ")
        );
    }
    for _ in 0..n {
        let _ = writeln!(
            w,
            "\n[[plant.dead_zone]]\nm_r = 1.2\nm_l = 1.0\nb_r = 0.2\nb_l = 0.1"
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ControllerSection, ReferenceSection, build_params};
    use fuzzloop_rt::config::ConfigFile;

    #[test]
    fn observer_gains_are_the_binomial_coefficients() {
        assert_eq!(observer_gains(2, 4.0), [8.0, 16.0]);
        assert_eq!(observer_gains(3, 4.0), [12.0, 48.0, 64.0]);
        assert_eq!(observer_gains(4, 4.0), [16.0, 96.0, 256.0, 256.0]);
    }

    #[test]
    fn the_m4_design_starts_on_the_reference_and_the_lower_orders_from_rest() {
        assert_eq!(initial_state(&design(3), 1, 3), [0.0; 3]);
        let d4 = design(4);
        assert!(d4.on_reference && d4.observer_pole < design(3).observer_pole);
        assert_eq!(initial_state(&d4, 1, 4), [0.0, 0.5, 0.0, -0.5]);
        let x = initial_state(&d4, 2, 4);
        let (s, c) = 0.3f64.sin_cos();
        for (got, want) in x.iter().zip([s, c, -s, -c]) {
            assert!((got - 0.5 * want).abs() < 1e-15, "{x:?}");
        }
        let text = chain_config(ChainSize::new(2, 4), "1ms", "20s", "rosenbrock");
        assert!(text.contains("k = [8.0, 24.0, 32.0, 16.0]"), "{text}");
        assert!(text.contains("x0 = [0.0, 0.5, -0.0, -0.5, "), "{text}");
    }

    #[test]
    fn generated_configs_validate_with_the_right_sizes() {
        for (n, m) in [(1, 2), (2, 3), (8, 4), (4, 2)] {
            for last in [LastInputs::All, LastInputs::Own] {
                let size = ChainSize { n, m, last };
                let text = chain_config(size, "1ms", "1s", "rosenbrock");
                let f = ConfigFile::<ControllerSection, ReferenceSection, toml::Table>::from_toml(
                    &text,
                )
                .unwrap_or_else(|e| panic!("{}: {e}\n{text}", size.key()));
                assert_eq!(f.controller.subsystem.len(), n);
                assert_eq!(f.reference.output.len(), n);
                for s in &f.controller.subsystem {
                    assert_eq!(s.order, m);
                    assert_eq!(s.fls.len(), m);
                    let last_fls = &s.fls[m - 1];
                    let want = if last == LastInputs::All { n * m } else { m };
                    assert_eq!(last_fls.inputs.len(), want, "{}", size.key());
                }
                let p = build_params(&f.controller, &f.reference)
                    .unwrap_or_else(|e| panic!("{}: {e}", size.key()));
                assert_eq!(p.subsystems().len(), n);
                assert_eq!(p.n_state(), size.states(), "{}", size.key());
                let ctl = crate::config::build_controller(&p, 1e-3).unwrap();
                assert_eq!(ctl.n(), n);
                assert_eq!(ctl.state().len(), size.states(), "{}", size.key());
            }
        }
    }
}
