//! The law's exact derivatives (spec §4-§5, issue 2 acceptance): for m_i = 2 the AD partials of
//! α_{i,1}, and H_{i,2} and v_i, equal the closed forms of spec §5 to 1e-9 (mixed absolute/relative);
//! for m_i = 3 and 4 the AD partials of α_{i,m-1}, a_y and D_F α_{i,m-1} (hence H and v) equal
//! 8th-order central finite differences within a rounding bound the test computes.

use fuzzloop_controller::config::build_params;
use fuzzloop_law::law::{Law, Vars};
use fuzzloop_law::{Controller, ControllerParams, MAX_ORDER};
use fuzzloop_tests::law_loop::*;
use num_dual::Dual64;

/// A deterministic pseudo-random number in [-1, 1).
fn rnd(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

/// |a - b| <= tol · max(1, |b|): absolute near zero (some partials are 0), relative elsewhere.
fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * b.abs().max(1.0)
}

/// A random controller state for `p` (ε̂ >= 0), a random y, and a time.
fn random_point(p: &ControllerParams, seed: &mut u64, chi1: f64) -> (Vec<f64>, Vec<f64>, f64) {
    let mut s: Vec<f64> = (0..p.n_state()).map(|_| 1.5 * rnd(seed)).collect();
    let t = 3.0 + 2.0 * rnd(seed);
    let mut y = Vec::new();
    for (i, sp) in p.subsystems().iter().enumerate() {
        s[sp.eps_offset()] = 1.0 + rnd(seed);
        y.push(p.reference().outputs[i].value(t) + chi1);
    }
    (s, y, t)
}

fn yr_of(p: &ControllerParams, i: usize, t: f64) -> [f64; MAX_ORDER + 1] {
    let mut yr = [0.0; MAX_ORDER + 1];
    p.reference().outputs[i].derivatives(t, &mut yr);
    yr
}

/// Vars<Dual64> from f64 Vars with variable `k` seeded (k indexes a flat list: y, x̂[0..4],
/// θ[0..], ε̂, yr[0..=4]).
fn seeded(w: &Vars<f64>, k: usize) -> Vars<Dual64> {
    let mut d = Vars::<Dual64>::zero();
    let mut idx = 0;
    let mut put = |x: f64| {
        let v = Dual64::new(x, if idx == k { 1.0 } else { 0.0 });
        idx += 1;
        v
    };
    d.y = put(w.y);
    for q in 0..MAX_ORDER {
        d.xhat[q] = put(w.xhat[q]);
    }
    for l in 0..w.theta.len() {
        d.theta[l] = put(w.theta[l]);
    }
    d.eps_hat = put(w.eps_hat);
    for q in 0..=MAX_ORDER {
        d.yr[q] = put(w.yr[q]);
    }
    d
}

/// The flat variable list of a Vars (same order as [`seeded`]).
fn flat(w: &Vars<f64>) -> Vec<f64> {
    let mut v = vec![w.y];
    v.extend_from_slice(&w.xhat);
    v.extend_from_slice(&w.theta);
    v.push(w.eps_hat);
    v.extend_from_slice(&w.yr);
    v
}

fn unflat(v: &[f64]) -> Vars<f64> {
    let mut w = Vars::<f64>::zero();
    let nt = w.theta.len();
    w.y = v[0];
    w.xhat.copy_from_slice(&v[1..1 + MAX_ORDER]);
    w.theta
        .copy_from_slice(&v[1 + MAX_ORDER..1 + MAX_ORDER + nt]);
    w.eps_hat = v[1 + MAX_ORDER + nt];
    w.yr.copy_from_slice(&v[2 + MAX_ORDER + nt..]);
    w
}

#[test]
fn m2_partials_h_and_v_equal_the_closed_forms() {
    // Example 1 has an FLS on step 1; Example 2 has none (θ_{i,1} absent, f̂_{i,1} = 0).
    for ex in [1usize, 2] {
        let p = params(ex, None, None);
        let mut seed = 7 + ex as u64;
        let mut ctl = Controller::new(&p, 1e-3).unwrap();
        for trial in 0..12 {
            // χ_1 across the tanh band: well inside, at the edge, and far out.
            let chi1 = [0.0, 0.003, -0.006, 0.02, -0.3, 1.7][trial % 6];
            let (s, y, t) = random_point(&p, &mut seed, chi1);
            for (i, sp) in p.subsystems().iter().enumerate() {
                let law = Law::new(sp);
                let yr = yr_of(&p, i, t);
                let w = law.vars_from_state(y[i], &yr, &s);
                let (c1, varsigma, eh) = (sp.c()[0], sp.varsigma(), w.eps_hat);
                let chi = w.y - w.yr[0];
                let th = (chi / varsigma).tanh();
                let sech2 = 1.0 - th * th;
                // φ_{i,1}, θ_{i,1}ᵀφ_{i,1} and its x̂_{i,1}-derivative (single input).
                let (phi, fhat1, dfhat1, gamma1, sigma1, toff) = match sp.step_fls(1) {
                    Some(st) => {
                        let n = st.fls().n_rules();
                        let mut phi = vec![0.0; n];
                        st.fls().basis_f64(&[w.xhat[0]], &mut phi);
                        let g: Vec<f64> = (0..n)
                            .map(|l| {
                                -2.0 * (w.xhat[0] - st.fls().center(l, 0)) / st.fls().width(l, 0)
                            })
                            .collect();
                        let mean: f64 = (0..n).map(|l| phi[l] * g[l]).sum();
                        let theta = &w.theta[..n];
                        let fhat: f64 = (0..n).map(|l| theta[l] * phi[l]).sum();
                        let dfhat: f64 = (0..n).map(|l| theta[l] * phi[l] * (g[l] - mean)).sum();
                        (phi, fhat, dfhat, st.gamma(), st.sigma(), 0usize)
                    }
                    None => (Vec::new(), 0.0, 0.0, 0.0, 0.0, 0usize),
                };
                // Closed forms (spec §5).
                let d_y = -(c1 + 1.0) - (eh / varsigma) * sech2;
                let d_yr = -d_y;
                let d_yr1 = 1.0;
                let d_x1 = -dfhat1;
                let d_eps = -th;
                let alpha1 = -(c1 + 1.0) * chi - fhat1 + w.yr[1] - eh * th;
                // AD partials of α_{i,1}.
                let vars = flat(&w);
                let ad = |k: usize| law.alpha1(&seeded(&w, k)).eps;
                let a = law.alpha1(&seeded(&w, usize::MAX));
                assert!(close(a.re, alpha1, 1e-12), "ex{ex} α_1");
                let ix_y = 0;
                let ix_x1 = 1;
                let ix_x2 = 2;
                let ix_th = 1 + MAX_ORDER;
                let ix_eps = ix_th + w.theta.len();
                let ix_yr = ix_eps + 1;
                let what = format!("ex{ex} trial {trial} sub {i} χ1 = {chi}");
                assert!(
                    close(ad(ix_y), d_y, 1e-9),
                    "{what} ∂α/∂y {} vs {d_y}",
                    ad(ix_y)
                );
                assert!(
                    close(ad(ix_x1), d_x1, 1e-9),
                    "{what} ∂α/∂x̂1 {} vs {d_x1}",
                    ad(ix_x1)
                );
                assert!(close(ad(ix_x2), 0.0, 1e-9), "{what} ∂α/∂x̂2");
                for l in 0..phi.len() {
                    assert!(
                        close(ad(ix_th + toff + l), -phi[l], 1e-9),
                        "{what} ∂α/∂θ[{l}]"
                    );
                }
                assert!(close(ad(ix_eps), d_eps, 1e-9), "{what} ∂α/∂ε̂");
                assert!(close(ad(ix_yr), d_yr, 1e-9), "{what} ∂α/∂y_r");
                assert!(close(ad(ix_yr + 1), d_yr1, 1e-9), "{what} ∂α/∂y'_r");
                assert!(close(ad(ix_yr + 2), 0.0, 1e-9), "{what} ∂α/∂y''_r");
                assert_eq!(vars.len(), ix_yr + MAX_ORDER + 1);

                // H_{i,2} and v_i (spec §5).
                let k = sp.k();
                let top = sp.step_fls(2).map_or(0.0, |st| {
                    let off = st.theta_offset();
                    let z: Vec<f64> = st
                        .inputs()
                        .iter()
                        .map(|&(si, q)| s[p.subsystems()[si].xhat_offset() + q])
                        .collect();
                    st.fls().eval(|q| z[q], |l| s[off + l])
                });
                let xdot1 = fhat1 + w.xhat[1] + k[0] * (w.y - w.xhat[0]);
                let thdot_phi: f64 = (0..phi.len())
                    .map(|l| phi[l] * (gamma1 * chi * phi[l] - sigma1 * w.theta[l]))
                    .sum();
                let eps_dot = sp.gamma_bar() * chi * th - sp.sigma_bar() * eh;
                let h = top + k[1] * (w.y - w.xhat[0]) - d_y * (w.xhat[1] + fhat1) - d_x1 * xdot1
                    + thdot_phi
                    - d_yr * w.yr[1]
                    + th * eps_dot
                    - w.yr[2];
                let chi2 = w.xhat[1] - alpha1;
                let tau = sp.tau();
                let v = -chi
                    - sp.c()[1] * chi2
                    - h
                    - (1.5 + tau / 2.0) * d_y * d_y * chi2
                    - (tau / 2.0) * chi2;
                let out = law.subsystem_rhs(y[i], &yr, &s, None);
                assert!(close(out.h, h, 1e-9), "{what} H {} vs {h}", out.h);
                assert!(close(out.v, v, 1e-9), "{what} v {} vs {v}", out.v);
                assert!(close(out.chi[1], chi2, 1e-12), "{what} χ_2");
                let g = sp.c()[1] + (1.5 + tau / 2.0) * d_y * d_y + tau / 2.0;
                assert!(close(out.g, g, 1e-9), "{what} G");
                // The same command through the Controller.
                ctl.set_state(&s).unwrap();
                let mut vv = vec![0.0; p.subsystems().len()];
                let mut gg = vv.clone();
                ctl.law_command(t, &y, &mut vv, &mut gg);
                assert!(close(vv[i], v, 1e-9), "{what} v via Controller");
            }
        }
    }
}

/// 8th-order central first derivative of `f` at 0 with step `h`, and the largest |f| on the
/// stencil (for the rounding bound).
fn fd8(f: &dyn Fn(f64) -> f64, h: f64) -> (f64, f64) {
    const C: [f64; 4] = [4.0 / 5.0, -1.0 / 5.0, 4.0 / 105.0, -1.0 / 280.0];
    let mut d = 0.0;
    let mut fmax = f(0.0).abs();
    for (k, c) in C.iter().enumerate() {
        let a = f((k + 1) as f64 * h);
        let b = f(-((k + 1) as f64) * h);
        fmax = fmax.max(a.abs()).max(b.abs());
        d += c * (a - b);
    }
    (d / h, fmax)
}

/// Σ|c_k| over the 8th-order stencil (both sides).
const FD8_ABS_SUM: f64 = 2.0 * (4.0 / 5.0 + 1.0 / 5.0 + 4.0 / 105.0 + 1.0 / 280.0);

/// The check of an AD partial against fd8, with its justification.
///
/// Step: h = 1e-3·ς. Every variable enters α through polynomials, Gaussians of width w >= 2 and
/// tanh(χ/ς), so the k-th derivative along any variable scales at most like |α|·(C/ς)^k; the
/// truncation error of the 8th-order stencil, h⁸·|f⁽⁹⁾|/630, is then ~1e-24·|α|·C⁹ and negligible.
/// The rounding error is at most ε_mach·Σ|c_k|·max|f|/h (each of the 8 evaluations is exact to
/// within ε_mach·|f|, with a safety factor 64 for the rounding inside f itself). The tolerance is
/// that bound plus 1e-8 relative.
fn check_fd(what: &str, ad: f64, f: &dyn Fn(f64) -> f64, h: f64) {
    let (num, fmax) = fd8(f, h);
    let rounding = 64.0 * f64::EPSILON * FD8_ABS_SUM * fmax / h;
    let tol = rounding + 1e-8 * num.abs().max(ad.abs());
    assert!(
        (ad - num).abs() <= tol,
        "{what}: AD {ad} vs FD {num} (diff {}, tol {tol})",
        (ad - num).abs()
    );
}

/// α_{i,m-1}'s partials, a_y and D_F α_{i,m-1} against finite differences, and H_{i,m} and v_i
/// assembled from them against the law's own values.
fn check_chain_against_fd(p: &ControllerParams, seeds: u64, trials: usize) {
    let mut seed = seeds;
    let mut ctl = Controller::new(p, 1e-3).unwrap();
    for trial in 0..trials {
        let chi1 = [0.0, 0.4, -0.05, 0.12, 1.3][trial % 5];
        let (s, y, t) = random_point(p, &mut seed, chi1);
        for (i, sp) in p.subsystems().iter().enumerate() {
            let m = sp.order();
            let j = m - 1;
            let law = Law::new(sp);
            let yr = yr_of(p, i, t);
            let w = law.vars_from_state(y[i], &yr, &s);
            let base = flat(&w);
            let h = 1e-3 * sp.varsigma();
            let alpha_at = |v: &[f64]| law.alpha(j, &unflat(v)).unwrap();
            let what = format!("m = {m} trial {trial} χ1 = {chi1}");
            // Every partial of α_{i,m-1}.
            for k in 0..base.len() {
                let ad = law.alpha(j, &seeded(&w, k)).unwrap().eps;
                let f = |e: f64| {
                    let mut v = base.clone();
                    v[k] += e;
                    alpha_at(&v)
                };
                check_fd(&format!("{what} ∂α_{j}/∂var[{k}]"), ad, &f, h);
            }
            // D_F α along the field: F = (x̂', θ', ε̂', y_r^(k+1)) from the controller's own ODE.
            ctl.set_state(&s).unwrap();
            let mut dc = vec![0.0; s.len()];
            ctl.derivative(t, &y, &mut dc);
            let mut ydot: Vec<f64> = Vec::with_capacity(s.len());
            let mut sdir = vec![0.0; s.len()];
            sdir[sp.xhat_offset()..sp.xhat_offset() + j]
                .copy_from_slice(&dc[sp.xhat_offset()..sp.xhat_offset() + j]);
            for jj in 1..m {
                if let Some(st) = sp.step_fls(jj) {
                    let o = st.theta_offset();
                    let n = st.fls().n_rules();
                    sdir[o..o + n].copy_from_slice(&dc[o..o + n]);
                }
            }
            sdir[sp.eps_offset()] = dc[sp.eps_offset()];
            let wdir = law.vars_from_state(0.0, &[0.0; MAX_ORDER + 1], &sdir);
            let mut fdir = flat(&wdir);
            let ix_yr = fdir.len() - (MAX_ORDER + 1);
            // α_{i,m-1} depends on y_r^(0..=m-1); along F, y_r^(q) moves with y_r^(q+1).
            fdir[ix_yr..ix_yr + m].copy_from_slice(&yr[1..=m]);
            ydot.extend(fdir.iter());
            let dfa = |e: f64| {
                let v: Vec<f64> = base
                    .iter()
                    .zip(ydot.iter())
                    .map(|(a, d)| a + e * d)
                    .collect();
                alpha_at(&v)
            };
            // Step along F scaled so that no variable moves by more than h.
            let fnorm = ydot.iter().fold(1.0f64, |m, d| m.max(d.abs()));
            let (df_num, _) = fd8(&dfa, h / fnorm);
            let ay = |e: f64| {
                let mut v = base.clone();
                v[0] += e;
                alpha_at(&v)
            };
            let (ay_num, _) = fd8(&ay, h);
            // H_{i,m} and v_i from these numbers (spec §4) against the law.
            let out = law.subsystem_rhs(y[i], &yr, &s, None);
            let fhat1 = law.own_fhat(1, &w);
            let top = sp.step_fls(m).map_or(0.0, |st| {
                let off = st.theta_offset();
                let z: Vec<f64> = st
                    .inputs()
                    .iter()
                    .map(|&(si, q)| s[p.subsystems()[si].xhat_offset() + q])
                    .collect();
                st.fls().eval(|q| z[q], |l| s[off + l])
            });
            let h_num =
                top + sp.k()[m - 1] * (w.y - w.xhat[0]) - ay_num * (w.xhat[1] + fhat1) - df_num;
            // H and v are assembled from two finite differences, each within the rounding bound
            // of `check_fd` (observed <= 4e-11 relative to the largest term); 1e-8 leaves room.
            let scale = out.h.abs().max(df_num.abs()).max(1.0);
            assert!(
                (out.h - h_num).abs() <= 1e-8 * scale,
                "{what}: H {} vs FD-assembled {h_num}",
                out.h
            );
            assert!(
                (out.a_y - ay_num).abs() <= 1e-8 * ay_num.abs().max(1.0),
                "{what}: a_y"
            );
            let chi_m = out.chi[m - 1];
            let tau = sp.tau();
            let v = -out.chi[m - 2]
                - sp.c()[m - 1] * chi_m
                - h_num
                - (1.5 + tau / 2.0) * ay_num * ay_num * chi_m
                - (tau / 2.0) * chi_m;
            assert!(
                (out.v - v).abs() <= 1e-8 * scale.max(v.abs()),
                "{what}: v {} vs FD-assembled {v}",
                out.v
            );
        }
    }
}

#[test]
fn m3_partials_equal_high_order_finite_differences() {
    let p = params(3, None, None);
    check_chain_against_fd(&p, 11, 10);
}

/// A fourth-order subsystem (the cap), with an FLS on every step, to exercise three nesting levels.
const M4: &str = r#"
name = "m4"
[reference]
[[reference.output]]
offset = 0.2
sines = [{ amplitude = 1.0, omega = 0.7, phase = 0.3 }, { amplitude = 0.5, omega = 1.9 }]
[controller]
[[controller.subsystem]]
order = 4
k = [10.0, 35.0, 50.0, 24.0]
c = [2.0, 2.0, 3.0, 3.0]
gamma_bar = 2.0
sigma_bar = 0.5
varsigma = 0.2
tau = 1.0
[[controller.subsystem.fls]]
step = 1
inputs = [[1, 1]]
gamma = 2.0
sigma = 1.0
centers = [[1.0], [0.0], [-1.0]]
width = 2.0
[[controller.subsystem.fls]]
step = 2
inputs = [[1, 2], [1, 1]]
gamma = 2.0
sigma = 1.0
centers = [[1.0, 1.0], [0.0, 0.0], [-1.0, -1.0]]
widths = [[2.0, 3.0], [2.0, 3.0], [2.0, 3.0]]
[[controller.subsystem.fls]]
step = 3
inputs = [[1, 3]]
gamma = 2.0
sigma = 1.0
centers = [[1.0], [-1.0]]
width = 3.0
[[controller.subsystem.fls]]
step = 4
inputs = [[1, 1], [1, 4]]
gamma = 2.0
sigma = 1.0
centers = [[1.0, 1.0], [-1.0, -1.0]]
width = 4.0
[plant]
"#;

#[test]
fn m4_partials_equal_high_order_finite_differences() {
    let f = fuzzloop_rt::config::ConfigFile::<
        fuzzloop_controller::config::ControllerSection,
        fuzzloop_controller::config::ReferenceSection,
        toml::Value,
    >::from_toml(M4)
    .unwrap();
    let p = build_params(&f.controller, &f.reference).unwrap();
    check_chain_against_fd(&p, 23, 5);
}

#[test]
fn example_configs_validate() {
    for ex in [1, 2, 3] {
        let f = example(ex);
        let p = build_params(&f.controller, &f.reference).unwrap();
        assert_eq!(p.subsystems().len(), f.reference.output.len());
        let _ = File::from_toml(example_text(ex)).unwrap();
    }
}
