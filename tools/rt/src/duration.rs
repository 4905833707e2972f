//! Durations and periods as users write them: a number with a unit.
//!
//! `contract.md` fixes the syntax: an integer or decimal number followed by one of the units `ns`,
//! `us` (also written `µs`, either code point, U+00B5 or U+03BC), `ms`, `s`, `m` or `h` (`100us`,
//! `0.1ms`, `20s`, `10m`, `1h`), or several such terms written largest unit first with no spaces
//! (`1m30s`, `1h2m`, `1s500ms`). A bare number is refused with a message that lists the units,
//! because a bare `1` in a config could mean a second or a millisecond and a wrong guess would
//! silently change the loop rate by a factor of a thousand. The value must be a whole, positive
//! number of nanoseconds: `1.5us` is 1500 ns, `1.5ns` is refused rather than rounded.
//!
//! Every duration fuzzloop reads, in a config file or on a command line, goes through
//! [`parse_duration`]; every run length becomes a tick count through [`ticks`].

use std::time::Duration;

/// The units a duration may carry, with their length in nanoseconds, largest first.
const UNITS: [(&str, u128); 8] = [
    ("h", 3_600_000_000_000),
    ("m", 60_000_000_000),
    ("s", 1_000_000_000),
    ("ms", 1_000_000),
    ("us", 1_000),
    ("\u{b5}s", 1_000),
    ("\u{3bc}s", 1_000),
    ("ns", 1),
];

/// The units as messages list them.
const UNIT_LIST: &str =
    "ns, us, ms, s, m, h (µs for us; compound forms largest unit first, as 1m30s)";

/// Why a duration string was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DurationError {
    /// The text was a number without a unit.
    #[error("`{0}` has no unit; write it with one of {UNIT_LIST}, for example 1ms or 20s")]
    MissingUnit(String),
    /// The text did not have the form number + unit (+ number + unit ..).
    #[error(
        "`{0}` is not a duration; write a number with one of the units {UNIT_LIST}, for example 100us, 0.1ms, 20s"
    )]
    Malformed(String),
    /// A term's unit is not one of the units.
    #[error("`{text}`: unknown unit `{unit}`; the units are {UNIT_LIST}")]
    UnknownUnit {
        /// The whole text.
        text: String,
        /// The unit that is not one.
        unit: String,
    },
    /// The terms of a compound form were not in strictly decreasing units (`30s1m`, `1s1s`).
    #[error("`{0}`: write a compound duration largest unit first, each unit once (as 1m30s)")]
    Order(String),
    /// The number was negative, zero where a positive value is needed, or not finite.
    #[error("`{0}` must be a finite, positive duration")]
    NotPositive(String),
    /// The value is positive but below one nanosecond.
    #[error("`{0}` is below 1ns, the resolution of every duration")]
    BelowOneNs(String),
    /// The value is not a whole number of nanoseconds (`1.5ns`): refused rather than rounded.
    #[error(
        "`{0}` is not a whole number of nanoseconds; durations are exact in ns (1.5us is, 1.5ns is not)"
    )]
    NotWholeNs(String),
    /// The value does not fit a `u64` of nanoseconds (about 584 years).
    #[error("`{0}` is too long")]
    TooLong(String),
}

/// Parses `100us`, `0.1ms`, `1ms`, `20s`, `10m`, `1h`, `1m30s`, `1µs`: a whole, positive number
/// of nanoseconds (see the module docs).
pub fn parse_duration(text: &str) -> Result<Duration, DurationError> {
    let s = text.trim();
    let malformed = || DurationError::Malformed(text.to_string());
    if s.parse::<f64>().is_ok() {
        return Err(DurationError::MissingUnit(text.to_string()));
    }
    if s.starts_with('-') {
        return Err(DurationError::NotPositive(text.to_string()));
    }
    // The total in units of 10^-FRAC ns: exact for every decimal of up to FRAC places below 1 ns.
    let mut total: u128 = 0;
    let mut frac_total: u128 = 0; // in 1e-18 ns
    const FRAC: u32 = 18;
    let mut last_unit: Option<usize> = None;
    let mut rest = s;
    if rest.is_empty() {
        return Err(malformed());
    }
    while !rest.is_empty() {
        let num_len = rest
            .find(|c: char| !(c.is_ascii_digit() || c == '.'))
            .unwrap_or(rest.len());
        let (number, after) = rest.split_at(num_len);
        let unit_len = after
            .find(|c: char| c.is_ascii_digit() || c == '.')
            .unwrap_or(after.len());
        let (unit, next) = after.split_at(unit_len);
        if number.is_empty() || unit.is_empty() {
            return Err(malformed());
        }
        let (int_part, frac_part) = number.split_once('.').unwrap_or((number, ""));
        if int_part.is_empty() && frac_part.is_empty()
            || frac_part.contains('.')
            || frac_part.len() > FRAC as usize
        {
            return Err(malformed());
        }
        let Some(index) = UNITS.iter().position(|(u, _)| *u == unit) else {
            return Err(if unit.chars().all(char::is_alphabetic) {
                DurationError::UnknownUnit {
                    text: text.to_string(),
                    unit: unit.to_string(),
                }
            } else {
                malformed()
            });
        };
        // µs and μs are us: one rank.
        let rank = match index {
            0..=4 => index,
            5 | 6 => 4,
            _ => 5,
        };
        if last_unit.is_some_and(|l| rank <= l) {
            return Err(DurationError::Order(text.to_string()));
        }
        last_unit = Some(rank);
        let scale = UNITS[index].1;
        let too_long = || DurationError::TooLong(text.to_string());
        let int: u128 = if int_part.is_empty() {
            0
        } else {
            int_part.parse().map_err(|_| too_long())?
        };
        total = int
            .checked_mul(scale)
            .and_then(|v| total.checked_add(v))
            .ok_or_else(too_long)?;
        if !frac_part.is_empty() {
            // frac_part / 10^len of the unit, in 1e-18 ns: digits · scale · 10^(18 − len).
            let digits: u128 = frac_part.parse().map_err(|_| malformed())?;
            let pad = 10u128.pow(FRAC - frac_part.len() as u32);
            let part = digits
                .checked_mul(scale)
                .and_then(|v| v.checked_mul(pad))
                .ok_or_else(too_long)?;
            frac_total = frac_total.checked_add(part).ok_or_else(too_long)?;
        }
        rest = next;
    }
    let one_ns = 10u128.pow(FRAC);
    total = total
        .checked_add(frac_total / one_ns)
        .ok_or_else(|| DurationError::TooLong(text.to_string()))?;
    let below = frac_total % one_ns;
    if total == 0 && below == 0 {
        return Err(DurationError::NotPositive(text.to_string()));
    }
    if total == 0 {
        return Err(DurationError::BelowOneNs(text.to_string()));
    }
    if below != 0 {
        return Err(DurationError::NotWholeNs(text.to_string()));
    }
    let ns = u64::try_from(total).map_err(|_| DurationError::TooLong(text.to_string()))?;
    Ok(Duration::from_nanos(ns))
}

/// The number of ticks a run of `duration` at `period` has: ⌈D / T⌉, so that a duration that is
/// not a whole number of periods runs to the next whole tick (see [`tick_warning`]). 0 for a zero
/// period.
pub fn ticks(duration: Duration, period: Duration) -> u64 {
    let (d, t) = (duration.as_nanos(), period.as_nanos());
    if t == 0 {
        return 0;
    }
    u64::try_from(d.div_ceil(t)).unwrap_or(u64::MAX)
}

/// The warning printed (on stderr) when `duration` is not a whole number of `period`s, giving
/// the tick count run; `None` when it is.
pub fn tick_warning(duration: Duration, period: Duration) -> Option<String> {
    let n = ticks(duration, period);
    if period.is_zero() || duration.as_nanos().is_multiple_of(period.as_nanos()) {
        return None;
    }
    let run = Duration::from_nanos(
        u64::try_from(period.as_nanos().saturating_mul(u128::from(n))).unwrap_or(u64::MAX),
    );
    Some(format!(
        "warning: the duration {} is not a whole number of periods of {}: running {n} ticks ({})",
        format_duration(duration),
        format_duration(period),
        format_duration(run)
    ))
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
                 (units: ns, us, ms, s, m, h)"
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
            parse_duration("1d"),
            Err(DurationError::UnknownUnit { .. })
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
    fn parses_hours_micro_signs_and_compound_forms() {
        let ns = |s: &str| parse_duration(s).map(|d| d.as_nanos());
        assert_eq!(ns("1h"), Ok(3_600_000_000_000));
        assert_eq!(ns("1m30s"), Ok(90_000_000_000));
        assert_eq!(ns("1h2m"), Ok(3_720_000_000_000));
        assert_eq!(ns("1s500ms"), Ok(1_500_000_000));
        assert_eq!(ns("1h2m3s4ms5us6ns"), Ok(3_723_004_005_006));
        // Both code points of µ: MICRO SIGN (U+00B5) and GREEK SMALL LETTER MU (U+03BC).
        assert_eq!(ns("1\u{b5}s"), Ok(1_000));
        assert_eq!(ns("1\u{3bc}s"), Ok(1_000));
        assert_eq!(ns("2ms1\u{3bc}s"), Ok(2_001_000));
        assert_eq!(ns("1.5us"), Ok(1_500));
        assert_eq!(ns("0.000001s"), Ok(1_000));
        assert_eq!(ns("1.5h"), Ok(5_400_000_000_000));
        assert_eq!(ns(".5ms"), Ok(500_000));
        assert_eq!(ns("10.5ms"), Ok(10_500_000));
    }

    #[test]
    fn refuses_inexact_tiny_misordered_and_unknown() {
        let e = |s: &str| parse_duration(s).unwrap_err();
        assert_eq!(e("1.5ns"), DurationError::NotWholeNs("1.5ns".into()));
        assert_eq!(
            e("1.0000000001us"),
            DurationError::NotWholeNs("1.0000000001us".into())
        );
        assert_eq!(e("0.5ns"), DurationError::BelowOneNs("0.5ns".into()));
        assert_eq!(
            e("0.0000000001s"),
            DurationError::BelowOneNs("0.0000000001s".into())
        );
        assert_eq!(e("30s1m"), DurationError::Order("30s1m".into()));
        assert_eq!(e("1s1s"), DurationError::Order("1s1s".into()));
        assert_eq!(e("1us1\u{b5}s"), DurationError::Order("1us1\u{b5}s".into()));
        assert!(matches!(e("1d"), DurationError::UnknownUnit { unit, .. } if unit == "d"));
        assert_eq!(e("1m 30s"), DurationError::Malformed("1m 30s".into()));
        assert_eq!(e("1..5s"), DurationError::Malformed("1..5s".into()));
        assert_eq!(e("1m30"), DurationError::Malformed("1m30".into()));
        assert_eq!(e("0m0s"), DurationError::NotPositive("0m0s".into()));
        assert_eq!(
            e("99999999999h"),
            DurationError::TooLong("99999999999h".into())
        );
        let msg = e("1d").to_string();
        assert!(
            msg.contains("`d`") && msg.contains("ns, us, ms, s, m, h"),
            "{msg}"
        );
        let msg = e("1.5ns").to_string();
        assert!(
            msg.contains("1.5ns") && msg.contains("whole number of nanoseconds"),
            "{msg}"
        );
    }

    #[test]
    fn ticks_round_up_and_warn() {
        let ms = Duration::from_millis;
        assert_eq!(ticks(ms(20), ms(1)), 20);
        assert_eq!(tick_warning(ms(20), ms(1)), None);
        let d = parse_duration("10.5ms").unwrap();
        assert_eq!(ticks(d, ms(1)), 11);
        let w = tick_warning(d, ms(1)).unwrap();
        assert!(
            w.contains("11 ticks") && w.contains("10500us") && w.contains("11ms"),
            "{w}"
        );
        assert_eq!(ticks(Duration::from_nanos(1), ms(1)), 1);
        assert_eq!(ticks(ms(1), Duration::ZERO), 0);
    }

    #[test]
    fn formats_round_trip() {
        for s in ["1ms", "100us", "20s", "10m", "250ns"] {
            assert_eq!(format_duration(parse_duration(s).unwrap()), s);
        }
    }
}
