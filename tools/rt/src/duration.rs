//! Durations and periods as users write them: a number with a unit.
//!
//! `contract.md` fixes the syntax: an integer or decimal number followed by one of the units `ns`,
//! `us`, `ms`, `s` or `m` (`100us`, `0.1ms`, `20s`, `10m`). A bare number is refused with a message
//! that lists the units, because a bare `1` in a config could mean a second or a millisecond and a
//! wrong guess would silently change the loop rate by a factor of a thousand.

use std::time::Duration;

/// The units a duration may carry, longest suffix first so that `ms` is not read as `m`.
const UNITS: [(&str, f64); 5] = [
    ("ns", 1e-9),
    ("us", 1e-6),
    ("ms", 1e-3),
    ("s", 1.0),
    ("m", 60.0),
];

/// Why a duration string was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DurationError {
    /// The text was a number without a unit.
    #[error("`{0}` has no unit; write it with one of ns, us, ms, s, m (for example 1ms or 20s)")]
    MissingUnit(String),
    /// The text did not have the form number + unit.
    #[error(
        "`{0}` is not a duration; write a number with one of the units ns, us, ms, s, m (for example 100us, 0.1ms, 20s)"
    )]
    Malformed(String),
    /// The number was negative, zero where a positive value is needed, or not finite.
    #[error("`{0}` must be a finite, positive duration")]
    NotPositive(String),
}

/// Parses `100us`, `0.1ms`, `1ms`, `20s`, `10m`. The result is rounded to whole nanoseconds, and must
/// be positive.
pub fn parse_duration(text: &str) -> Result<Duration, DurationError> {
    let s = text.trim();
    if s.parse::<f64>().is_ok() {
        return Err(DurationError::MissingUnit(text.to_string()));
    }
    let (number, scale) = UNITS
        .iter()
        .find_map(|(unit, scale)| s.strip_suffix(unit).map(|n| (n, *scale)))
        .ok_or_else(|| DurationError::Malformed(text.to_string()))?;
    // Reject forms f64 would accept but a person would not write as a duration (`infs`, `NaNms`).
    if number.is_empty()
        || !number
            .chars()
            .all(|c| c.is_ascii_digit() || c == '.' || c == '+' || c == 'e' || c == 'E' || c == '-')
    {
        return Err(DurationError::Malformed(text.to_string()));
    }
    let value: f64 = number
        .trim()
        .parse()
        .map_err(|_| DurationError::Malformed(text.to_string()))?;
    let seconds = value * scale;
    if !seconds.is_finite() || seconds <= 0.0 {
        return Err(DurationError::NotPositive(text.to_string()));
    }
    let nanos = (seconds * 1e9).round();
    if nanos < 1.0 || nanos > u64::MAX as f64 {
        return Err(DurationError::NotPositive(text.to_string()));
    }
    Ok(Duration::from_nanos(nanos as u64))
}

/// [`parse_duration`] as clap's value parsers want it (the error as text): the `--period`,
/// `--duration` and timeout options of `fuzzloop` and both daemons.
pub fn parse_duration_arg(text: &str) -> Result<Duration, String> {
    parse_duration(text).map_err(|e| e.to_string())
}

/// Formats a duration in the same syntax, choosing the largest unit that keeps it exact.
pub fn format_duration(d: Duration) -> String {
    let ns = d.as_nanos();
    if ns.is_multiple_of(60_000_000_000) && ns >= 60_000_000_000 {
        format!("{}m", ns / 60_000_000_000)
    } else if ns.is_multiple_of(1_000_000_000) {
        format!("{}s", ns / 1_000_000_000)
    } else if ns.is_multiple_of(1_000_000) {
        format!("{}ms", ns / 1_000_000)
    } else if ns.is_multiple_of(1_000) {
        format!("{}us", ns / 1_000)
    } else {
        format!("{ns}ns")
    }
}

/// serde support: a `Duration` field written as `"1ms"` in TOML.
pub mod serde_duration {
    use super::{format_duration, parse_duration};
    use serde::{Deserializer, Serializer};
    use std::time::Duration;

    /// Deserializes a duration string such as `"1ms"`. A bare number (`period = 1`) is refused
    /// with a message that says how to write it and which units exist.
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Duration, D::Error> {
        struct DurationVisitor;

        fn bare<E: serde::de::Error>(v: impl std::fmt::Display) -> E {
            E::custom(format!(
                "a bare number ({v}) is not a duration: write a string with a unit, e.g. \"1ms\" \
                 (units: ns, us, ms, s, m)"
            ))
        }

        impl serde::de::Visitor<'_> for DurationVisitor {
            type Value = Duration;

            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("a duration string with a unit, e.g. \"1ms\"")
            }

            fn visit_str<E: serde::de::Error>(self, s: &str) -> Result<Duration, E> {
                parse_duration(s).map_err(E::custom)
            }

            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<Duration, E> {
                Err(bare(v))
            }

            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<Duration, E> {
                Err(bare(v))
            }

            fn visit_f64<E: serde::de::Error>(self, v: f64) -> Result<Duration, E> {
                Err(bare(v))
            }
        }

        d.deserialize_any(DurationVisitor)
    }

    /// Serializes a duration in its shortest exact unit.
    pub fn serialize<S: Serializer>(v: &Duration, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&format_duration(*v))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_every_unit() {
        assert_eq!(parse_duration("100us").unwrap(), Duration::from_micros(100));
        assert_eq!(parse_duration("0.1ms").unwrap(), Duration::from_micros(100));
        assert_eq!(parse_duration("1ms").unwrap(), Duration::from_millis(1));
        assert_eq!(parse_duration("20s").unwrap(), Duration::from_secs(20));
        assert_eq!(parse_duration("10m").unwrap(), Duration::from_secs(600));
        assert_eq!(parse_duration("250ns").unwrap(), Duration::from_nanos(250));
    }

    #[test]
    fn refuses_bare_numbers_and_junk() {
        assert!(matches!(
            parse_duration("1"),
            Err(DurationError::MissingUnit(_))
        ));
        assert!(matches!(
            parse_duration("0.5"),
            Err(DurationError::MissingUnit(_))
        ));
        assert!(matches!(
            parse_duration("ms"),
            Err(DurationError::Malformed(_))
        ));
        assert!(matches!(
            parse_duration("1h"),
            Err(DurationError::Malformed(_))
        ));
        assert!(matches!(
            parse_duration("infs"),
            Err(DurationError::Malformed(_))
        ));
        assert!(matches!(
            parse_duration("-1ms"),
            Err(DurationError::NotPositive(_))
        ));
        assert!(matches!(
            parse_duration("0s"),
            Err(DurationError::NotPositive(_))
        ));
        assert!(matches!(
            parse_duration("1 ms"),
            Err(DurationError::Malformed(_))
        ));
        let msg = parse_duration("5").unwrap_err().to_string();
        assert!(msg.contains("ns, us, ms, s, m"), "{msg}");
    }

    #[test]
    fn config_values_need_a_unit_and_say_so() {
        #[derive(Debug, serde::Deserialize)]
        struct T {
            #[serde(with = "serde_duration")]
            d: Duration,
        }
        let t: T = toml::from_str("d = \"0.5ms\"").unwrap();
        assert_eq!(t.d, Duration::from_micros(500));
        for bad in ["d = 1", "d = 0.5"] {
            let msg = toml::from_str::<T>(bad).unwrap_err().to_string();
            assert!(
                msg.contains("is not a duration")
                    && msg.contains("\"1ms\"")
                    && msg.contains("ns, us"),
                "{bad}: {msg}"
            );
        }
        let msg = toml::from_str::<T>("d = \"1\"").unwrap_err().to_string();
        assert!(msg.contains("ns, us, ms, s, m"), "{msg}");
    }

    #[test]
    fn formats_round_trip() {
        for s in ["1ms", "100us", "20s", "10m", "250ns"] {
            assert_eq!(format_duration(parse_duration(s).unwrap()), s);
        }
    }
}
