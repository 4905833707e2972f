//! The `[plant]` section of a config file: which model, its initial state, its dead zones and the
//! RK4 substep count.
//!
//! ```toml
//! [plant]
//! model = "example1"          # a built-in model: example1, example2, example3
//! x0 = [0.2, 0.3, 0.1, 0.1]   # x(0), ordered x11, x12, .., x21, ..
//! substeps = 10               # RK4 steps per control period (default 10)
//!
//! [[plant.dead_zone]]         # eq. (2), one per input, in input order
//! m_r = 2.0
//! m_l = 1.0
//! b_r = 1.0
//! b_l = 1.0
//! ```
//!
//! Or a plant of the class of eq. (1) written out (issue 17; the rules are those of
//! [`fuzzloop_models::ExprPlant`], and `configs/README.md` works through one):
//!
//! ```toml
//! [plant]
//! model = "expr"
//! x0 = [0.3141592653589793, 0.0, 0.0, 0.0]
//!
//! [plant.constants]            # named constants, usable in every expression
//! J1 = 1.0
//!
//! [[plant.subsystem]]          # subsystem i: m_i = len(f)
//! f = ["0", "1.937*sin(x11)"]  # f_{i,1..m_i}; the model adds x_{i,j+1}, and g_i u_i to the last
//! d = ["0", "0.025*sin(x21)"]  # d_{i,1..m_i} (optional: none is 0)
//! g = "1/J1"                   # g_i, a constant input gain > 0 (optional: 1)
//! ```
//!
//! Parsing is strict (`deny_unknown_fields`); [`build_plant`] looks the model up (or compiles the
//! expressions), hands the values to [`fuzzloop_models::PlantSim::new`], which validates them, and
//! reports each problem as a [`ConfigError`] naming the field (`plant.dead_zone[1].m_r: must be > 0,
//! got 0`, `plant.subsystem[1].f[0]: unknown variable `x33` .. at position 5`).

use fuzzloop_models::{
    BUILTIN_MODELS, DeadZone, ExprPlant, ExprSpec, ExprSubsystem, Plant, PlantSim, builtin,
};
use fuzzloop_rt::config::ConfigError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// The model name of a plant given by expressions.
pub const EXPR_MODEL: &str = "expr";

/// The default number of RK4 substeps per control period.
pub const DEFAULT_SUBSTEPS: usize = 10;

fn default_substeps() -> usize {
    DEFAULT_SUBSTEPS
}

/// `[plant]`: the simulated plant.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// The model's name; one of [`fuzzloop_models::BUILTIN_MODELS`], or [`EXPR_MODEL`].
    pub model: String,
    /// The initial state x(0), ordered x_{1,1..m_1}, x_{2,1..m_2}, ...
    pub x0: Vec<f64>,
    /// RK4 substeps per control period (the plant is integrated with step T / substeps).
    #[serde(default = "default_substeps")]
    pub substeps: usize,
    /// One dead zone per input (eq. 2), in input order.
    pub dead_zone: Vec<DeadZoneSection>,
    /// `[plant.constants]`: named constants of an `expr` model.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub constants: BTreeMap<String, f64>,
    /// `[[plant.subsystem]]`: the subsystems of an `expr` model, in order.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub subsystem: Vec<SubsystemSection>,
}

/// `[[plant.subsystem]]`: one subsystem of an `expr` model (eq. 1).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct SubsystemSection {
    /// f_{i,1..m_i}; its length is the order m_i.
    pub f: Vec<String>,
    /// d_{i,1..m_i}; none is all zero.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub d: Option<Vec<String>>,
    /// The input gain g_i, a constant expression > 0; none is 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub g: Option<String>,
}

/// `[[plant.dead_zone]]`: the parameters of one dead zone, eq. (2).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct DeadZoneSection {
    /// Slope of the right branch, m_ir > 0.
    pub m_r: f64,
    /// Slope of the left branch, m_il > 0.
    pub m_l: f64,
    /// Right breakpoint, b_ir >= 0 (u = 0 for -b_il < v < b_ir).
    pub b_r: f64,
    /// Left breakpoint, b_il >= 0.
    pub b_l: f64,
}

impl DeadZoneSection {
    /// Validates the values; `field` is the section's path (`plant.dead_zone[0]`).
    pub fn to_dead_zone(&self, field: &str) -> Result<DeadZone, ConfigError> {
        DeadZone {
            m_r: self.m_r,
            m_l: self.m_l,
            b_r: self.b_r,
            b_l: self.b_l,
        }
        .check(field)
        .map_err(ConfigError::from)
    }
}

/// Builds the plant a `[plant]` section describes (a built-in model or an `expr` one,
/// [`PlantSim::new`]). Errors name the field; an unknown model lists the known ones.
pub fn build_plant(s: &PlantSection) -> Result<PlantSim, ConfigError> {
    let model = model(s)?;
    fuzzloop_rt::limits::check_substeps(
        "plant.substeps",
        s.substeps,
        fuzzloop_rt::limits::MAX_PLANT_SUBSTEPS,
    )?;
    let mut dead_zones = Vec::with_capacity(s.dead_zone.len());
    for (i, d) in s.dead_zone.iter().enumerate() {
        dead_zones.push(d.to_dead_zone(&format!("plant.dead_zone[{i}]"))?);
    }
    PlantSim::new(model, s.x0.clone(), dead_zones, s.substeps).map_err(ConfigError::from)
}

/// The model of a `[plant]` section: a built-in one by name, or the `expr` model compiled.
fn model(s: &PlantSection) -> Result<Box<dyn Plant>, ConfigError> {
    if s.model == EXPR_MODEL {
        fuzzloop_rt::limits::check_subsystems("plant.subsystem", s.subsystem.len())?;
        let spec = ExprSpec {
            constants: s.constants.iter().map(|(k, v)| (k.clone(), *v)).collect(),
            subsystems: s
                .subsystem
                .iter()
                .map(|sub| ExprSubsystem {
                    f: sub.f.clone(),
                    d: sub.d.clone(),
                    g: sub.g.clone(),
                })
                .collect(),
        };
        return Ok(Box::new(ExprPlant::new(&spec).map_err(ConfigError::from)?));
    }
    let model = builtin(&s.model).ok_or_else(|| {
        ConfigError::invalid(
            "plant.model",
            format!(
                "unknown model `{}`; the built-in models are {}, and `{EXPR_MODEL}` takes the \
                 equations from [[plant.subsystem]]",
                s.model,
                BUILTIN_MODELS.join(", ")
            ),
        )
    })?;
    let expr_only = if !s.subsystem.is_empty() {
        Some("plant.subsystem")
    } else if !s.constants.is_empty() {
        Some("plant.constants")
    } else {
        None
    };
    if let Some(field) = expr_only {
        return Err(ConfigError::invalid(
            field,
            format!(
                "only `model = \"{EXPR_MODEL}\"` takes equations and constants; `{}` is built in",
                s.model
            ),
        ));
    }
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE1: &str = r#"
        model = "example1"
        x0 = [0.2, 0.3, 0.1, 0.1]
        [[dead_zone]]
        m_r = 2.0
        m_l = 1.0
        b_r = 1.0
        b_l = 1.0
        [[dead_zone]]
        m_r = 1.5
        m_l = 1.0
        b_r = 1.0
        b_l = 2.0
    "#;

    fn section() -> PlantSection {
        toml::from_str(EXAMPLE1).unwrap()
    }

    fn field_of(s: &PlantSection) -> String {
        match build_plant(s) {
            Ok(_) => panic!("accepted {s:?}"),
            Err(e) => e
                .field()
                .map(str::to_string)
                .unwrap_or_else(|| e.to_string()),
        }
    }

    #[test]
    fn parses_with_default_substeps() {
        let s = section();
        assert_eq!(s.substeps, DEFAULT_SUBSTEPS);
        let sim = build_plant(&s).unwrap();
        assert_eq!(sim.state(), &[0.2, 0.3, 0.1, 0.1]);
        assert_eq!(sim.n_inputs(), 2);
    }

    #[test]
    fn unknown_field_is_refused() {
        let text = format!("{EXAMPLE1}\nfoo = 1\n");
        let err = toml::from_str::<PlantSection>(&text)
            .unwrap_err()
            .to_string();
        assert!(err.contains("foo"), "{err}");
    }

    #[test]
    fn errors_name_the_field() {
        let mut s = section();
        s.model = "example9".into();
        let err = build_plant(&s).err().unwrap();
        assert_eq!(err.field(), Some("plant.model"));
        let msg = err.to_string();
        assert!(
            msg.contains("example1") && msg.contains("example3"),
            "{msg}"
        );

        let mut s = section();
        s.x0.pop();
        assert_eq!(field_of(&s), "plant.x0");

        let mut s = section();
        s.x0[2] = f64::NAN;
        assert_eq!(field_of(&s), "plant.x0[2]");

        let mut s = section();
        s.dead_zone.pop();
        assert_eq!(field_of(&s), "plant.dead_zone");

        let mut s = section();
        s.dead_zone[1].m_r = 0.0;
        assert_eq!(field_of(&s), "plant.dead_zone[1].m_r");
        let msg = build_plant(&s).err().unwrap().to_string();
        assert!(
            msg.starts_with("plant.dead_zone[1].m_r: must be > 0"),
            "{msg}"
        );

        let mut s = section();
        s.dead_zone[0].m_l = -1.0;
        assert_eq!(field_of(&s), "plant.dead_zone[0].m_l");

        let mut s = section();
        s.dead_zone[0].b_r = -0.1;
        assert_eq!(field_of(&s), "plant.dead_zone[0].b_r");

        let mut s = section();
        s.dead_zone[1].b_l = f64::INFINITY;
        assert_eq!(field_of(&s), "plant.dead_zone[1].b_l");

        let mut s = section();
        s.substeps = 0;
        assert_eq!(field_of(&s), "plant.substeps");
    }
    const EXPR: &str = r#"
        model = "expr"
        x0 = [0.2, 0.3, 0.1, 0.1]
        [constants]
        half = 0.5
        [[dead_zone]]
        m_r = 2.0
        m_l = 1.0
        b_r = 1.0
        b_l = 1.0
        [[dead_zone]]
        m_r = 1.5
        m_l = 1.0
        b_r = 1.0
        b_l = 2.0
        [[subsystem]]
        f = ["half*x11^2", "x11*x12"]
        d = ["sin(x11*x12)", "cos(x11*x12*x22)"]
        [[subsystem]]
        f = ["-x21*sin(x21)*sin(x21)", "x22*x11*sin(x12)"]
        d = ["sin(x22)/(10 + 0.1*cos(x12))", "sin(x11*x12*x21*x22)"]
    "#;

    #[test]
    fn an_expr_plant_is_built_and_its_errors_name_the_field() {
        let s: PlantSection = toml::from_str(EXPR).unwrap();
        let sim = build_plant(&s).unwrap();
        assert_eq!(
            (sim.model().name(), sim.orders()),
            ("expr", &[2usize, 2][..])
        );

        let mut bad = s.clone();
        bad.subsystem[1].f[0] = "x21 + x33".into();
        let msg = build_plant(&bad).err().unwrap().to_string();
        assert!(
            msg.starts_with("plant.subsystem[1].f[0]: unknown variable `x33`")
                && msg.ends_with("at position 7"),
            "{msg}"
        );
        let mut bad = s.clone();
        bad.subsystem.clear();
        assert_eq!(field_of(&bad), "plant.subsystem");
        let mut bad = s.clone();
        bad.subsystem[0].g = Some("0".into());
        assert_eq!(field_of(&bad), "plant.subsystem[0].g");
        let text = format!("{EXPR}\nh = [\"0\"]\n");
        let err = toml::from_str::<PlantSection>(&text)
            .unwrap_err()
            .to_string();
        assert!(err.contains('h'), "{err}");
    }

    #[test]
    fn a_builtin_model_takes_no_equations() {
        let mut s = section();
        s.subsystem = toml::from_str::<PlantSection>(EXPR).unwrap().subsystem;
        assert_eq!(field_of(&s), "plant.subsystem");
        let mut s = section();
        s.constants.insert("J1".into(), 1.0);
        assert_eq!(field_of(&s), "plant.constants");
        let mut s = section();
        s.model = "exp".into();
        let msg = build_plant(&s).err().unwrap().to_string();
        assert!(msg.contains("`expr`"), "{msg}");
    }
}
