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
//! Parsing is strict (`deny_unknown_fields`); [`build_plant`] looks the model up, hands the values to
//! [`fuzzloop_models::PlantSim::new`], which validates them, and reports each problem as a
//! [`ConfigError`] naming the field (`plant.dead_zone[1].m_r: must be > 0, got 0`).

use fuzzloop_models::{BUILTIN_MODELS, DeadZone, ParamError, PlantSim, builtin};
use fuzzloop_rt::config::ConfigError;
use serde::{Deserialize, Serialize};

/// The default number of RK4 substeps per control period.
pub const DEFAULT_SUBSTEPS: usize = 10;

fn default_substeps() -> usize {
    DEFAULT_SUBSTEPS
}

/// `[plant]`: the simulated plant.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct PlantSection {
    /// The model's name; one of [`fuzzloop_models::BUILTIN_MODELS`].
    pub model: String,
    /// The initial state x(0), ordered x_{1,1..m_1}, x_{2,1..m_2}, ...
    pub x0: Vec<f64>,
    /// RK4 substeps per control period (the plant is integrated with step T / substeps).
    #[serde(default = "default_substeps")]
    pub substeps: usize,
    /// One dead zone per input (eq. 2), in input order.
    pub dead_zone: Vec<DeadZoneSection>,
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
        .map_err(param_error)
    }
}

/// A [`ParamError`] of fuzzloop-models as the [`ConfigError`] it stands for: the same field and the
/// same message (both display as `field: reason`).
pub fn param_error(e: ParamError) -> ConfigError {
    let (field, reason) = e.into_parts();
    ConfigError::invalid(field, reason)
}

/// Builds the plant a `[plant]` section describes (a built-in model, [`PlantSim::new`]). Errors name
/// the field; an unknown model lists the known ones.
pub fn build_plant(s: &PlantSection) -> Result<PlantSim, ConfigError> {
    let model = builtin(&s.model).ok_or_else(|| {
        ConfigError::invalid(
            "plant.model",
            format!(
                "unknown model `{}`; the built-in models are {}",
                s.model,
                BUILTIN_MODELS.join(", ")
            ),
        )
    })?;
    fuzzloop_rt::limits::check_substeps(
        "plant.substeps",
        s.substeps,
        fuzzloop_rt::limits::MAX_PLANT_SUBSTEPS,
    )?;
    let mut dead_zones = Vec::with_capacity(s.dead_zone.len());
    for (i, d) in s.dead_zone.iter().enumerate() {
        dead_zones.push(d.to_dead_zone(&format!("plant.dead_zone[{i}]"))?);
    }
    PlantSim::new(model, s.x0.clone(), dead_zones, s.substeps).map_err(param_error)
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
}
