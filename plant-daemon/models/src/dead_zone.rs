//! The non-symmetric dead zone of eq. (2), between the controller's command v and the plant's input u.

use crate::{ParamError, non_negative, positive};

/// Eq. (2):
///
/// ```text
/// u = DZ(v) = m_r (v - b_r)   if v >= b_r
///           = 0               if -b_l < v < b_r
///           = m_l (v + b_l)   if v <= -b_l
/// ```
///
/// The parameters are unknown to the controller; only the plant applies them. Validate them with
/// [`DeadZone::check`] (m_r, m_l > 0; b_r, b_l >= 0).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeadZone {
    /// Slope of the right branch, m_ir.
    pub m_r: f64,
    /// Slope of the left branch, m_il.
    pub m_l: f64,
    /// Right breakpoint, b_ir.
    pub b_r: f64,
    /// Left breakpoint, b_il.
    pub b_l: f64,
}

impl DeadZone {
    /// The identity (no dead zone): slopes 1, breakpoints 0.
    pub const IDENTITY: DeadZone = DeadZone {
        m_r: 1.0,
        m_l: 1.0,
        b_r: 0.0,
        b_l: 0.0,
    };

    /// The dead zone itself if m_r, m_l > 0 and b_r, b_l >= 0, all finite. `field` is its path
    /// (`plant.dead_zone[0]`); an error names the parameter under it (`plant.dead_zone[0].m_r`).
    pub fn check(self, field: &str) -> Result<DeadZone, ParamError> {
        Ok(DeadZone {
            m_r: positive(&format!("{field}.m_r"), self.m_r)?,
            m_l: positive(&format!("{field}.m_l"), self.m_l)?,
            b_r: non_negative(&format!("{field}.b_r"), self.b_r)?,
            b_l: non_negative(&format!("{field}.b_l"), self.b_l)?,
        })
    }

    /// u = DZ(v), eq. (2). Continuous in v; NaN in gives NaN out.
    #[inline]
    pub fn apply(&self, v: f64) -> f64 {
        if v >= self.b_r {
            self.m_r * (v - self.b_r)
        } else if v <= -self.b_l {
            self.m_l * (v + self.b_l)
        } else if v.is_nan() {
            v
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // Example 1's DZ_2 = (1.5, 1, 1, 2): asymmetric in slopes and breakpoints.
    const DZ: DeadZone = DeadZone {
        m_r: 1.5,
        m_l: 1.0,
        b_r: 1.0,
        b_l: 2.0,
    };

    #[test]
    fn each_piece_of_eq_2() {
        // right branch
        assert_eq!(DZ.apply(3.0), 1.5 * (3.0 - 1.0));
        assert_eq!(DZ.apply(1.0), 0.0);
        // dead band
        assert_eq!(DZ.apply(0.5), 0.0);
        assert_eq!(DZ.apply(0.0), 0.0);
        assert_eq!(DZ.apply(-1.999), 0.0);
        // left branch
        assert_eq!(DZ.apply(-2.0), 0.0);
        assert_eq!(DZ.apply(-5.0), 1.0 * (-5.0 + 2.0));
        // another set of slopes, on the left
        let dz = DeadZone { m_l: 4.0, ..DZ };
        assert_eq!(dz.apply(-3.0), -4.0);
    }

    #[test]
    fn continuous_at_the_breakpoints() {
        for dz in [
            DZ,
            DeadZone {
                m_r: 3.0,
                m_l: 4.0,
                b_r: 3.0,
                b_l: 2.0,
            },
        ] {
            for b in [dz.b_r, -dz.b_l] {
                let eps = 1e-9;
                let left = dz.apply(b - eps);
                let right = dz.apply(b + eps);
                assert!(dz.apply(b).abs() < 1e-15);
                assert!(
                    (left - right).abs() < 1e-8,
                    "jump at {b}: {left} vs {right}"
                );
            }
        }
    }

    #[test]
    fn monotone_and_nan_passes_through() {
        let mut prev = f64::NEG_INFINITY;
        for k in -100..=100 {
            let u = DZ.apply(k as f64 * 0.07);
            assert!(u >= prev);
            prev = u;
        }
        assert!(DZ.apply(f64::NAN).is_nan());
        assert_eq!(DeadZone::IDENTITY.apply(-2.5), -2.5);
    }

    #[test]
    fn check_names_the_parameter() {
        assert_eq!(DZ.check("dz"), Ok(DZ));
        let e = DeadZone { m_l: 0.0, ..DZ }.check("plant.dead_zone[1]");
        assert_eq!(
            e.unwrap_err().to_string(),
            "plant.dead_zone[1].m_l: must be > 0, got 0"
        );
        let e = DeadZone { b_r: -1.0, ..DZ }.check("dz").unwrap_err();
        assert_eq!(e.field(), "dz.b_r");
        assert_eq!(e.reason(), "must be >= 0, got -1");
        let e = DeadZone {
            b_l: f64::NAN,
            ..DZ
        }
        .check("dz")
        .unwrap_err();
        assert_eq!(e.to_string(), "dz.b_l: must be a finite number, got NaN");
    }
}
