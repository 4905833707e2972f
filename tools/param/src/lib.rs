//! fuzzloop-param: the one error type of fuzzloop's pure maths crates, [`ParamError`], and the
//! number checks that produce it ([`finite`], [`positive`], [`non_negative`]).
//!
//! fuzzloop-law (the controller) and fuzzloop-models (the plants) both take plain numbers and refuse
//! a bad one with the dotted path of the field it names. They share this crate so that the type, its
//! message format and its conversion into a config error (`fuzzloop_rt::config::ConfigError`
//! implements `From<ParamError>`) exist once. Pure: it depends on thiserror only.

/// A parameter value the maths refuses: the dotted path of the field it names and what is wrong.
///
/// Displays as `field: reason`, exactly like `fuzzloop_rt::config::ConfigError::Invalid`, so that a
/// config reader converts it (`ConfigError::from`) without changing the message. Constructors name
/// the config fields they check (`run.period`, `plant.x0[2]`) or their own arguments (`k[1]`,
/// `inputs`), which a config reader prefixes with the section's path ([`ParamError::within`]).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {reason}")]
pub struct ParamError {
    field: String,
    reason: String,
}

impl ParamError {
    /// An error naming `field`, with what is wrong and what would be right.
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        ParamError {
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// The dotted path of the offending field (`controller.method`, `k[1]`).
    pub fn field(&self) -> &str {
        &self.field
    }

    /// What is wrong (the text after `field: `).
    pub fn reason(&self) -> &str {
        &self.reason
    }

    /// The same error with `prefix.` in front of the field (`k[1]` → `controller.subsystem[0].k[1]`).
    pub fn within(self, prefix: &str) -> Self {
        ParamError {
            field: format!("{prefix}.{}", self.field),
            reason: self.reason,
        }
    }

    /// (field, reason), by value.
    pub fn into_parts(self) -> (String, String) {
        (self.field, self.reason)
    }
}

/// Checks that a number is finite; the error names `field`.
pub fn finite(field: &str, v: f64) -> Result<f64, ParamError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ParamError::new(
            field,
            format!("must be a finite number, got {v}"),
        ))
    }
}

/// Checks that a number is finite and > 0; the error names `field`.
pub fn positive(field: &str, v: f64) -> Result<f64, ParamError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(ParamError::new(field, format!("must be > 0, got {v}")))
    }
}

/// Checks that a number is finite and >= 0; the error names `field`.
pub fn non_negative(field: &str, v: f64) -> Result<f64, ParamError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(ParamError::new(field, format!("must be >= 0, got {v}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_checks_name_the_field_and_the_value() {
        assert_eq!(finite("a", 1.5), Ok(1.5));
        assert_eq!(
            finite("a", f64::NAN).unwrap_err().to_string(),
            "a: must be a finite number, got NaN"
        );
        assert_eq!(
            positive("b[1]", 0.0).unwrap_err().to_string(),
            "b[1]: must be > 0, got 0"
        );
        assert_eq!(
            non_negative("c", -1.0).unwrap_err().to_string(),
            "c: must be >= 0, got -1"
        );
        assert_eq!(non_negative("c", 0.0), Ok(0.0));
        assert!(positive("b", f64::INFINITY).is_err());
    }

    #[test]
    fn within_prefixes_the_field() {
        let e = ParamError::new("k[1]", "too small").within("controller.subsystem[0]");
        assert_eq!(e.field(), "controller.subsystem[0].k[1]");
        assert_eq!(e.reason(), "too small");
        assert_eq!(
            e.into_parts(),
            (
                "controller.subsystem[0].k[1]".to_string(),
                "too small".to_string()
            )
        );
    }
}
