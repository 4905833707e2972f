//! The `[controller]` and `[reference]` sections of a fuzzloop config file, and their validation
//! into [`ControllerParams`].
//!
//! ```toml
//! [reference]
//! [[reference.output]]          # one per subsystem: y_{i,r}(t) = offset + Σ A sin(ω t + φ)
//! offset = 0.0
//! sines = [{ amplitude = 1.0, omega = 1.0, phase = 0.0 }]
//!
//! [controller]
//! method = "auto"               # auto | semi-implicit | rosenbrock
//! substeps = 1
//! [[controller.subsystem]]
//! order = 2                     # m_i
//! k = [3.0, 20.0]               # observer gains (21), Hurwitz
//! c = [4.0, 10.0]               # design gains (42, 59)
//! gamma_bar = 6.0               # γ̄_i (44)
//! sigma_bar = 0.1               # σ̄_i (44)
//! varsigma = 0.01               # ς_i (42)
//! tau = 10.0                    # τ_i (59)
//! [[controller.subsystem.fls]]
//! step = 1                      # f̂_{i,1}
//! inputs = [[1, 1]]             # (subsystem, state), 1-based
//! gamma = 8.0                   # γ_{i,1} (43)
//! sigma = 2.0                   # σ_{i,1} (43)
//! centers = [[2.0], [1.0], [0.0], [-1.0], [-2.0]]
//! width = 4.0
//! ```
//!
//! Every table uses `deny_unknown_fields`. [`build_params`] refuses, with a [`ConfigError`] naming the
//! field: wrong dimensions, orders outside 2..=[`MAX_ORDER`], non-positive gains or widths, NaN/inf,
//! observer gains that are not Hurwitz (Routh–Hurwitz), FLS inputs out of range, an FLS of a step
//! j < m_i with inputs outside x̂̄_{i,j} (spec §2), duplicate or out-of-range steps, and a reference
//! count that differs from the subsystem count. It never panics. It checks everything with the TOML
//! field names before it hands the numbers to fuzzloop-law's constructors (`StepFls::new`,
//! `SubsystemParams::new`, `ControllerParams::new`), which check them again for their own callers.
//! Whether `semi-implicit` may be used for an order above 2 depends on the period, so that check is
//! made by [`fuzzloop_law::Controller::new`] (it also reports through `controller.method`);
//! [`build_controller`] calls it and turns its `ParamError` into a [`ConfigError`] (`ConfigError::from`).

use fuzzloop_law::Controller;
use fuzzloop_law::fls::Fls;
use fuzzloop_law::params::{
    ActuatorLimit, ControllerParams, LimitFeed, MAX_DIFF_THETA, MAX_ORDER, Method, StepFls,
    SubsystemDesign, SubsystemParams, hurwitz_failure,
};
use fuzzloop_law::reference::{RefSignal, Reference, Sine};
use fuzzloop_rt::config::{ConfigError, finite, non_negative, positive};
use serde::{Deserialize, Serialize};

/// The upper limit of `controller.substeps` ([`fuzzloop_rt::limits::MAX_CONTROLLER_SUBSTEPS`]).
pub const MAX_SUBSTEPS: usize = fuzzloop_rt::limits::MAX_CONTROLLER_SUBSTEPS;

// The limits of fuzzloop-rt are the wire protocol's.
const _: () = assert!(fuzzloop_rt::limits::MAX_SUBSYSTEMS == fuzzloop_protocol::MAX_OUTPUTS);
const _: () = assert!(fuzzloop_rt::limits::MAX_SUBSYSTEMS <= fuzzloop_protocol::MAX_INPUTS);
const _: () = assert!(fuzzloop_rt::limits::MAX_STATES == fuzzloop_protocol::MAX_STATES);

/// `controller.method`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum MethodChoice {
    /// Semi-implicit when every m_i = 2, Rosenbrock otherwise.
    #[default]
    Auto,
    /// Semi-implicit Euler with frozen G (spec §8, method 1).
    SemiImplicit,
    /// Linearly-implicit (Rosenbrock) Euler (spec §8, method 2).
    Rosenbrock,
}

/// The `[controller]` table.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSection {
    /// The discretization: `auto` (default), `semi-implicit` or `rosenbrock`.
    #[serde(default)]
    pub method: MethodChoice,
    /// Integration substeps per tick (default 1, which meets spec §7 for both paper examples at
    /// 1 ms and 0.1 ms with either method).
    #[serde(default)]
    pub substeps: Option<usize>,
    /// One entry per subsystem, in output order.
    pub subsystem: Vec<SubsystemSection>,
    /// Optional actuator limits (issue 19), one `[[controller.actuator]]` per input, in input
    /// order; none by default (the paper has none).
    #[serde(default)]
    pub actuator: Vec<ActuatorSection>,
    /// What a tick the limit clipped feeds the observer and the adaptation: `limited` (default,
    /// the value actually sent) or `law` (the law's own v).
    #[serde(default)]
    pub actuator_feed: ActuatorFeed,
}

/// One `[[controller.actuator]]`: the limits of one input. Both optional.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ActuatorSection {
    /// The largest |v_i| sent.
    #[serde(default)]
    pub max_abs: Option<f64>,
    /// The largest |dv_i/dt| sent, per second.
    #[serde(default)]
    pub max_rate: Option<f64>,
}

/// `controller.actuator_feed`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActuatorFeed {
    /// The limited v.
    #[default]
    Limited,
    /// The law's own v.
    Law,
}

/// One `[[controller.subsystem]]`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SubsystemSection {
    /// m_i, 2..=MAX_ORDER.
    pub order: usize,
    /// Observer gains k_{i,1..m} (21); s^m + k1 s^(m-1) + .. + km must be Hurwitz.
    pub k: Vec<f64>,
    /// Design gains c_{i,1..m} (42, 47/59, 69), > 0.
    pub c: Vec<f64>,
    /// γ̄_i (44), > 0.
    pub gamma_bar: f64,
    /// σ̄_i (44), > 0.
    pub sigma_bar: f64,
    /// ς_i (42), the tanh smoothing width, > 0.
    pub varsigma: f64,
    /// τ_i (59), > 0.
    pub tau: f64,
    /// x̂_i(0) (default 0).
    #[serde(default)]
    pub xhat0: Option<Vec<f64>>,
    /// ε̂_i(0) (default 0), >= 0.
    #[serde(default)]
    pub eps_hat0: Option<f64>,
    /// The FLSs f̂_{i,j}; a step without an entry has no f̂ and no θ.
    #[serde(default)]
    pub fls: Vec<FlsSection>,
}

/// One `[[controller.subsystem.fls]]`: the FLS of one step.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct FlsSection {
    /// The step j, 1..=m_i.
    pub step: usize,
    /// The inputs as 1-based (subsystem, state) pairs. Steps j < m_i take only x̂_{i,1..j}.
    pub inputs: Vec<[usize; 2]>,
    /// γ_{i,j} (43, 56/63, 70), > 0.
    pub gamma: f64,
    /// σ_{i,j} (43, 56/63, 70), > 0.
    pub sigma: f64,
    /// One row per rule, one centre per input.
    pub centers: Vec<Vec<f64>>,
    /// One width w for every membership exp(-(z-c)²/w); exactly one of `width` and `widths`.
    #[serde(default)]
    pub width: Option<f64>,
    /// Per-membership widths, the same shape as `centers`.
    #[serde(default)]
    pub widths: Option<Vec<Vec<f64>>>,
    /// θ_{i,j}(0), one per rule (default 0).
    #[serde(default)]
    pub theta0: Option<Vec<f64>>,
}

/// The `[reference]` table.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceSection {
    /// One `[[reference.output]]` per subsystem.
    pub output: Vec<ReferenceOutput>,
}

/// One `[[reference.output]]`: y_{i,r}(t) = offset + Σ amplitude·sin(omega·t + phase).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ReferenceOutput {
    /// The constant part (default 0).
    #[serde(default)]
    pub offset: f64,
    /// The sinusoids (default none: a constant reference).
    #[serde(default)]
    pub sines: Vec<SineSection>,
}

/// `{ amplitude, omega, phase }`.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SineSection {
    /// A.
    pub amplitude: f64,
    /// ω in rad/s.
    pub omega: f64,
    /// φ in rad (default 0).
    #[serde(default)]
    pub phase: f64,
}

/// The controller for validated `params` stepping every `period_s` seconds
/// ([`Controller::new`]); its refusals (`run.period`, `controller.method`) as [`ConfigError`]s.
pub fn build_controller(
    params: &ControllerParams,
    period_s: f64,
) -> Result<Controller, ConfigError> {
    Controller::new(params, period_s).map_err(ConfigError::from)
}

/// Checks the two sections and builds the validated parameters.
pub fn build_params(
    c: &ControllerSection,
    r: &ReferenceSection,
) -> Result<ControllerParams, ConfigError> {
    if c.subsystem.is_empty() {
        return Err(ConfigError::invalid(
            "controller.subsystem",
            "needs at least one [[controller.subsystem]]",
        ));
    }
    fuzzloop_rt::limits::check_subsystems("controller.subsystem", c.subsystem.len())?;
    let orders = c
        .subsystem
        .iter()
        .enumerate()
        .map(|(i, s)| check_order(&format!("controller.subsystem[{i}].order"), s.order))
        .collect::<Result<Vec<_>, _>>()?;
    fuzzloop_rt::limits::check_states("controller.subsystem", orders.iter().sum())?;
    let mut subs = Vec::with_capacity(c.subsystem.len());
    for (i, s) in c.subsystem.iter().enumerate() {
        subs.push(build_subsystem(i, s, &orders)?);
    }
    let reference = build_reference(r, subs.len())?;
    let method = match c.method {
        MethodChoice::Auto => {
            if orders.iter().all(|&m| m == 2) {
                Method::SemiImplicit
            } else {
                Method::Rosenbrock
            }
        }
        MethodChoice::SemiImplicit => Method::SemiImplicit,
        MethodChoice::Rosenbrock => Method::Rosenbrock,
    };
    let substeps = c.substeps.unwrap_or(1);
    fuzzloop_rt::limits::check_substeps("controller.substeps", substeps, MAX_SUBSTEPS)?;
    let limits = c
        .actuator
        .iter()
        .map(|a| ActuatorLimit {
            max_abs: a.max_abs,
            max_rate: a.max_rate,
        })
        .collect();
    let feed = match c.actuator_feed {
        ActuatorFeed::Limited => LimitFeed::Limited,
        ActuatorFeed::Law => LimitFeed::Law,
    };
    ControllerParams::new(subs, reference, method, substeps)
        .map_err(ConfigError::from)?
        .with_actuator(limits, feed)
        .map_err(|e| ConfigError::from(e.within("controller")))
}

fn check_order(field: &str, m: usize) -> Result<usize, ConfigError> {
    if (2..=MAX_ORDER).contains(&m) {
        Ok(m)
    } else {
        Err(ConfigError::invalid(
            field,
            format!(
                "must be 2..={MAX_ORDER}, got {m} (the design needs m_i >= 2; the dual-number nesting is capped at {MAX_ORDER})"
            ),
        ))
    }
}

fn gains(field: &str, v: &[f64], m: usize) -> Result<Vec<f64>, ConfigError> {
    if v.len() != m {
        return Err(ConfigError::invalid(
            field,
            format!(
                "needs {m} values (one per state, order = {m}), got {}",
                v.len()
            ),
        ));
    }
    for (q, x) in v.iter().enumerate() {
        positive(&format!("{field}[{q}]"), *x)?;
    }
    Ok(v.to_vec())
}

fn build_subsystem(
    i: usize,
    s: &SubsystemSection,
    orders: &[usize],
) -> Result<SubsystemParams, ConfigError> {
    let p = format!("controller.subsystem[{i}]");
    let m = orders[i];
    let k = gains(&format!("{p}.k"), &s.k, m)?;
    if let Some(why) = hurwitz_failure(&k) {
        return Err(ConfigError::invalid(
            format!("{p}.k"),
            format!(
                "observer gains are not Hurwitz (s^{m} + k1 s^{} + .. + k{m} must have all roots in the left half-plane): {why}",
                m - 1
            ),
        ));
    }
    let c = gains(&format!("{p}.c"), &s.c, m)?;
    let gamma_bar = positive(&format!("{p}.gamma_bar"), s.gamma_bar)?;
    let sigma_bar = positive(&format!("{p}.sigma_bar"), s.sigma_bar)?;
    let varsigma = positive(&format!("{p}.varsigma"), s.varsigma)?;
    let tau = positive(&format!("{p}.tau"), s.tau)?;
    let xhat0 = match &s.xhat0 {
        None => vec![0.0; m],
        Some(v) => {
            if v.len() != m {
                return Err(ConfigError::invalid(
                    format!("{p}.xhat0"),
                    format!("needs {m} values (order = {m}), got {}", v.len()),
                ));
            }
            for (q, x) in v.iter().enumerate() {
                finite(&format!("{p}.xhat0[{q}]"), *x)?;
            }
            v.clone()
        }
    };
    let eps_hat0 = non_negative(&format!("{p}.eps_hat0"), s.eps_hat0.unwrap_or(0.0))?;

    let mut steps: Vec<Option<StepFls>> = vec![None; m];
    let mut diff_theta = 0;
    for (f_idx, f) in s.fls.iter().enumerate() {
        let fp = format!("{p}.fls[{f_idx}]");
        if !(1..=m).contains(&f.step) {
            return Err(ConfigError::invalid(
                format!("{fp}.step"),
                format!("must be 1..={m} (the subsystem's order), got {}", f.step),
            ));
        }
        if steps[f.step - 1].is_some() {
            return Err(ConfigError::invalid(
                format!("{fp}.step"),
                format!("step {} already has an FLS (one per step)", f.step),
            ));
        }
        let st = build_fls(&fp, i, f, m, orders)?;
        if f.step < m {
            diff_theta += st.fls().n_rules();
            if diff_theta > MAX_DIFF_THETA {
                return Err(ConfigError::invalid(
                    format!("{fp}.centers"),
                    format!(
                        "the FLSs of steps j < m_i of one subsystem may have at most {MAX_DIFF_THETA} rules in all (they are differentiated in fixed-size arrays); got {diff_theta}"
                    ),
                ));
            }
        }
        steps[f.step - 1] = Some(st);
    }
    SubsystemParams::new(SubsystemDesign {
        order: m,
        k,
        c,
        gamma_bar,
        sigma_bar,
        varsigma,
        tau,
        xhat0,
        eps_hat0,
        steps,
    })
    .map_err(|e| ConfigError::from(e.within(&p)))
}

/// The inputs of FLS `f` (field path `fp`) of step f.step of subsystem `i` (0-based, order `m`),
/// 0-based (subsystem, state) pairs, each checked against the system's `orders` and spec §2's
/// rule for the steps before the last.
fn fls_inputs(
    fp: &str,
    i: usize,
    f: &FlsSection,
    m: usize,
    orders: &[usize],
) -> Result<Vec<(usize, usize)>, ConfigError> {
    let j = f.step;
    let mut inputs = Vec::with_capacity(f.inputs.len());
    for (q, &[si, xi]) in f.inputs.iter().enumerate() {
        let field = format!("{fp}.inputs[{q}]");
        if si == 0 || si > orders.len() {
            return Err(ConfigError::invalid(
                field,
                format!(
                    "subsystem {si} is out of range 1..={} (indices are 1-based)",
                    orders.len()
                ),
            ));
        }
        if xi == 0 || xi > orders[si - 1] {
            return Err(ConfigError::invalid(
                field,
                format!(
                    "state {xi} is out of range 1..={} for subsystem {si} (indices are 1-based)",
                    orders[si - 1]
                ),
            ));
        }
        if j < m && (si != i + 1 || xi > j) {
            return Err(ConfigError::invalid(
                field,
                format!(
                    "the FLS of step {j} < m_i = {m} may take only x̂_{{{},1..{j}}} (spec §2: H differentiates along exactly those), got x̂_{{{si},{xi}}}",
                    i + 1
                ),
            ));
        }
        let pair = (si - 1, xi - 1);
        if inputs.contains(&pair) {
            return Err(ConfigError::invalid(
                field,
                format!("x̂_{{{si},{xi}}} is already an input of this FLS"),
            ));
        }
        inputs.push(pair);
    }
    Ok(inputs)
}

/// The Gaussian widths of FLS `f`, one per centre (`n_in` inputs, `n_centres` centres in all):
/// one `width` for all, or `widths` of the shape of `centers`.
fn fls_widths(
    fp: &str,
    f: &FlsSection,
    n_in: usize,
    n_centres: usize,
) -> Result<Vec<f64>, ConfigError> {
    let n_rules = f.centers.len();
    Ok(match (&f.width, &f.widths) {
        (Some(w), None) => {
            positive(&format!("{fp}.width"), *w)?;
            vec![*w; n_centres]
        }
        (None, Some(ws)) => {
            if ws.len() != n_rules {
                return Err(ConfigError::invalid(
                    format!("{fp}.widths"),
                    format!("needs {n_rules} rows (like centers), got {}", ws.len()),
                ));
            }
            let mut out = Vec::with_capacity(n_centres);
            for (l, row) in ws.iter().enumerate() {
                if row.len() != n_in {
                    return Err(ConfigError::invalid(
                        format!("{fp}.widths[{l}]"),
                        format!("needs {n_in} widths (one per input), got {}", row.len()),
                    ));
                }
                for (q, x) in row.iter().enumerate() {
                    out.push(positive(&format!("{fp}.widths[{l}][{q}]"), *x)?);
                }
            }
            out
        }
        (Some(_), Some(_)) => {
            return Err(ConfigError::invalid(
                format!("{fp}.width"),
                "give either `width` or `widths`, not both",
            ));
        }
        (None, None) => {
            return Err(ConfigError::invalid(
                format!("{fp}.width"),
                "missing: give `width` (one value) or `widths` (the shape of centers)",
            ));
        }
    })
}

fn build_fls(
    fp: &str,
    i: usize,
    f: &FlsSection,
    m: usize,
    orders: &[usize],
) -> Result<StepFls, ConfigError> {
    if f.inputs.is_empty() {
        return Err(ConfigError::invalid(
            format!("{fp}.inputs"),
            "needs at least one (subsystem, state) pair",
        ));
    }
    let inputs = fls_inputs(fp, i, f, m, orders)?;
    let n_in = inputs.len();
    let gamma = positive(&format!("{fp}.gamma"), f.gamma)?;
    let sigma = positive(&format!("{fp}.sigma"), f.sigma)?;
    if f.centers.is_empty() {
        return Err(ConfigError::invalid(
            format!("{fp}.centers"),
            "needs at least one rule (one row per rule)",
        ));
    }
    let mut centers = Vec::with_capacity(f.centers.len() * n_in);
    for (l, row) in f.centers.iter().enumerate() {
        if row.len() != n_in {
            return Err(ConfigError::invalid(
                format!("{fp}.centers[{l}]"),
                format!(
                    "rule {} has {} centres but the FLS has {n_in} inputs",
                    l + 1,
                    row.len()
                ),
            ));
        }
        for (q, x) in row.iter().enumerate() {
            centers.push(finite(&format!("{fp}.centers[{l}][{q}]"), *x)?);
        }
    }
    let n_rules = f.centers.len();
    let widths = fls_widths(fp, f, n_in, centers.len())?;
    let theta0 = match &f.theta0 {
        None => vec![0.0; n_rules],
        Some(v) => {
            if v.len() != n_rules {
                return Err(ConfigError::invalid(
                    format!("{fp}.theta0"),
                    format!("needs {n_rules} values (one per rule), got {}", v.len()),
                ));
            }
            for (l, x) in v.iter().enumerate() {
                finite(&format!("{fp}.theta0[{l}]"), *x)?;
            }
            v.clone()
        }
    };
    let fls = Fls::new(n_in, centers, widths)
        .map_err(|e| ConfigError::invalid(format!("{fp}.centers"), e.into_parts().1))?;
    StepFls::new(fls, inputs, gamma, sigma, theta0).map_err(|e| ConfigError::from(e.within(fp)))
}

fn build_reference(r: &ReferenceSection, n: usize) -> Result<Reference, ConfigError> {
    if r.output.len() != n {
        return Err(ConfigError::invalid(
            "reference.output",
            format!(
                "needs one [[reference.output]] per subsystem ({n}), got {}",
                r.output.len()
            ),
        ));
    }
    let mut outputs = Vec::with_capacity(n);
    for (i, o) in r.output.iter().enumerate() {
        let p = format!("reference.output[{i}]");
        let offset = finite(&format!("{p}.offset"), o.offset)?;
        let mut sines = Vec::with_capacity(o.sines.len());
        for (q, s) in o.sines.iter().enumerate() {
            let sp = format!("{p}.sines[{q}]");
            sines.push(Sine {
                amplitude: finite(&format!("{sp}.amplitude"), s.amplitude)?,
                omega: finite(&format!("{sp}.omega"), s.omega)?,
                phase: finite(&format!("{sp}.phase"), s.phase)?,
            });
        }
        outputs.push(RefSignal { offset, sines });
    }
    Ok(Reference { outputs })
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzloop_rt::config::ConfigFile;

    type File = ConfigFile<ControllerSection, ReferenceSection, toml::Value>;

    const BASE: &str = r#"
name = "t"
[reference]
[[reference.output]]
sines = [{ amplitude = 1.0, omega = 1.0 }]
[controller]
[[controller.subsystem]]
order = 2
k = [3.0, 20.0]
c = [4.0, 10.0]
gamma_bar = 6.0
sigma_bar = 0.1
varsigma = 0.01
tau = 10.0
[[controller.subsystem.fls]]
step = 1
inputs = [[1, 1]]
gamma = 8.0
sigma = 2.0
centers = [[2.0], [1.0], [0.0], [-1.0], [-2.0]]
width = 4.0
[[controller.subsystem.fls]]
step = 2
inputs = [[1, 1], [1, 2]]
gamma = 9.0
sigma = 2.0
centers = [[2.0, 2.0], [1.0, 1.0], [0.0, 0.0], [-1.0, -1.0], [-2.0, -2.0]]
width = 4.0
[plant]
"#;

    fn build(text: &str) -> Result<ControllerParams, ConfigError> {
        let f = File::from_toml(text)?;
        build_params(&f.controller, &f.reference)
    }

    /// Replaces the first occurrence of `from` in BASE.
    fn edited(from: &str, to: &str) -> String {
        assert!(BASE.contains(from), "{from}");
        BASE.replacen(from, to, 1)
    }

    fn field_of(text: &str) -> String {
        match build(text) {
            Err(ConfigError::Invalid { field, .. }) => field,
            Err(e) => format!("parse: {e}"),
            Ok(_) => "accepted".into(),
        }
    }

    #[test]
    fn base_is_accepted_and_laid_out() {
        let p = build(BASE).unwrap();
        assert_eq!(p.n_xhat(), 2);
        assert_eq!(p.n_state(), 2 + 5 + 5 + 1);
        assert_eq!(p.method(), Method::SemiImplicit);
        assert_eq!(p.substeps(), 1);
        let s = &p.subsystems()[0];
        assert_eq!(s.step_fls(1).unwrap().theta_offset(), 2);
        assert_eq!(s.step_fls(2).unwrap().theta_offset(), 7);
        assert_eq!(s.eps_offset(), 12);
        assert_eq!(p.state_name(8), "theta[1,2][2]");
    }

    #[test]
    fn refuses_bad_gains_and_orders_naming_the_field() {
        let cases: Vec<(String, &str)> = vec![
            (
                edited("k = [3.0, 20.0]", "k = [3.0]"),
                "controller.subsystem[0].k",
            ),
            (
                edited("k = [3.0, 20.0]", "k = [3.0, -20.0]"),
                "controller.subsystem[0].k[1]",
            ),
            (
                edited("c = [4.0, 10.0]", "c = [4.0, 10.0, 1.0]"),
                "controller.subsystem[0].c",
            ),
            (
                edited("c = [4.0, 10.0]", "c = [4.0, nan]"),
                "controller.subsystem[0].c[1]",
            ),
            (
                edited("c = [4.0, 10.0]", "c = [4.0, inf]"),
                "controller.subsystem[0].c[1]",
            ),
            (
                edited("order = 2", "order = 1"),
                "controller.subsystem[0].order",
            ),
            (
                edited("order = 2", "order = 5"),
                "controller.subsystem[0].order",
            ),
            (
                edited("varsigma = 0.01", "varsigma = 0.0"),
                "controller.subsystem[0].varsigma",
            ),
            (
                edited("tau = 10.0", "tau = -1.0"),
                "controller.subsystem[0].tau",
            ),
            (
                edited("gamma_bar = 6.0", "gamma_bar = 0.0"),
                "controller.subsystem[0].gamma_bar",
            ),
            (
                edited("sigma_bar = 0.1", "sigma_bar = -0.1"),
                "controller.subsystem[0].sigma_bar",
            ),
        ];
        for (text, want) in cases {
            assert_eq!(field_of(&text), want, "config:\n{text}");
        }
    }

    #[test]
    fn refuses_bad_fls_and_reference_values_naming_the_field() {
        let cases: Vec<(String, &str)> = vec![
            (
                edited("width = 4.0", "width = 0.0"),
                "controller.subsystem[0].fls[0].width",
            ),
            (
                edited("gamma = 8.0", "gamma = 0.0"),
                "controller.subsystem[0].fls[0].gamma",
            ),
            (
                edited("inputs = [[1, 1]]", "inputs = [[2, 1]]"),
                "controller.subsystem[0].fls[0].inputs[0]",
            ),
            (
                edited("inputs = [[1, 1]]", "inputs = [[1, 3]]"),
                "controller.subsystem[0].fls[0].inputs[0]",
            ),
            // Step 1 may take only x̂_{1,1} (spec §2).
            (
                edited("inputs = [[1, 1]]", "inputs = [[1, 2]]"),
                "controller.subsystem[0].fls[0].inputs[0]",
            ),
            (
                edited("inputs = [[1, 1]]", "inputs = [[1, 1], [1, 1]]"),
                "controller.subsystem[0].fls[0].inputs[1]",
            ),
            (
                edited("centers = [[2.0], [1.0]", "centers = [[2.0, 1.0], [1.0]"),
                "controller.subsystem[0].fls[0].centers[0]",
            ),
            (
                edited("step = 2", "step = 1"),
                "controller.subsystem[0].fls[1].step",
            ),
            (
                edited("step = 2", "step = 3"),
                "controller.subsystem[0].fls[1].step",
            ),
            (
                edited(
                    "width = 4.0\n[[controller",
                    "widths = [[1.0]]\n[[controller",
                ),
                "controller.subsystem[0].fls[0].widths",
            ),
            (
                edited("width = 4.0\n[[controller", "[[controller"),
                "controller.subsystem[0].fls[0].width",
            ),
            (
                edited("[controller]", "[controller]\nsubsteps = 0"),
                "controller.substeps",
            ),
            (
                edited(
                    "[[reference.output]]\n",
                    "[[reference.output]]\n[[reference.output]]\n",
                ),
                "reference.output",
            ),
            (
                edited("omega = 1.0", "omega = nan"),
                "reference.output[0].sines[0].omega",
            ),
            (
                edited("tau = 10.0", "tau = 10.0\neps_hat0 = -1.0"),
                "controller.subsystem[0].eps_hat0",
            ),
            (
                edited("tau = 10.0", "tau = 10.0\nxhat0 = [0.0]"),
                "controller.subsystem[0].xhat0",
            ),
            (
                edited(
                    "width = 4.0\n[[controller",
                    "width = 4.0\ntheta0 = [1.0]\n[[controller",
                ),
                "controller.subsystem[0].fls[0].theta0",
            ),
        ];
        for (text, want) in cases {
            assert_eq!(field_of(&text), want, "config:\n{text}");
        }
    }

    #[test]
    fn refuses_unknown_fields_and_bad_method() {
        assert!(field_of(&edited("tau = 10.0", "tau = 10.0\ntua = 1.0")).starts_with("parse:"));
        assert!(
            field_of(&edited("[controller]", "[controller]\nmethod = \"rk4\""))
                .starts_with("parse:")
        );
        assert!(field_of(&edited("omega = 1.0", "omega = 1.0, phi = 0.0")).starts_with("parse:"));
    }

    #[test]
    fn method_choice() {
        assert_eq!(
            build(&edited(
                "[controller]",
                "[controller]\nmethod = \"rosenbrock\""
            ))
            .unwrap()
            .method(),
            Method::Rosenbrock
        );
        let p = build(&edited("[controller]", "[controller]\nsubsteps = 4")).unwrap();
        assert_eq!(p.substeps(), 4);
    }
}
