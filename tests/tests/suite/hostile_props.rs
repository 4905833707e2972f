//! Property tests of hostile input (issue "Hostile input, part 1"): no config text and no
//! sample, command or descriptor makes the parsers and checks panic, and every refusal names what
//! it refuses.
//!
//! Fixed: 256 cases per property, from a fixed seed (the same cases on every run, so a failure
//! reproduces), no persistence file. Together they take about a second of CI time.

use fuzzloop_protocol::handshake::{Expected, check_descriptor};
use fuzzloop_protocol::{
    Command, MAX_INPUTS, MAX_OUTPUTS, PROTOCOL_VERSION, PlantDescriptor, PlantOutput,
};
use fuzzloop_tools::builtin;
use fuzzloop_tools::sim::{FullConfig, build_loop};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngSeed};
use std::panic::{AssertUnwindSafe, catch_unwind};

/// The seed of every property here.
const SEED: u64 = 0x00f0_221f_0a57_0001;

fn config() -> Config {
    Config {
        cases: 256,
        failure_persistence: None,
        rng_seed: RngSeed::Fixed(SEED),
        ..Config::default()
    }
}

/// Values a hostile config might put anywhere.
const HOSTILE: &[&str] = &[
    "-1",
    "0",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "inf",
    "-inf",
    "99999999999999999999",
    "\"\"",
    "\"x\"",
    "\"1ns\"",
    "\"-5s\"",
    "\"100000000m\"",
    "[]",
    "[1e308, -1e308]",
    "{}",
    "true",
    "18446744073709551615",
    "\"../../etc/passwd\"",
];

/// Parses strictly and builds the loop as every command does; `Err` is the message.
fn refuse(text: &str) -> Result<(), String> {
    let file = FullConfig::from_toml(text).map_err(|e| e.to_string())?;
    build_loop(&file, file.run.period.as_secs_f64())
        .map(|_| ())
        .map_err(|e| e.to_string())
}

/// Whether a refusal names what it refuses: a field (`run.period`, `` `k` ``) or the TOML
/// line it shows.
fn names_something(msg: &str) -> bool {
    msg.contains('`')
        || msg.contains('.')
            && msg
                .split_whitespace()
                .next()
                .is_some_and(|w| w.contains('.'))
        || msg.contains(" | ")
        || msg.contains("line")
}

proptest! {
    #![proptest_config(config())]

    /// One value of Example 1 replaced by a hostile one: never a panic; a refusal names a field.
    #[test]
    fn a_hostile_value_anywhere_in_a_config_is_refused_by_name(line in 0usize..200, v in 0usize..HOSTILE.len()) {
        let base = builtin::example(1).unwrap().1;
        let lines: Vec<&str> = base.lines().collect();
        let i = line % lines.len();
        let Some((key, _)) = lines[i].split_once('=') else { return Ok(()) };
        let edited: String = lines
            .iter()
            .enumerate()
            .map(|(j, l)| if j == i { format!("{key}= {}", HOSTILE[v]) } else { l.to_string() })
            .collect::<Vec<_>>()
            .join("\n");
        let r = catch_unwind(AssertUnwindSafe(|| refuse(&edited)));
        prop_assert!(r.is_ok(), "panicked on line {i} = {}", HOSTILE[v]);
        if let Ok(Err(msg)) = r {
            prop_assert!(names_something(&msg), "line {i} = {}: {msg}", HOSTILE[v]);
        }
    }

    /// Arbitrary text: never a panic.
    #[test]
    fn any_text_is_parsed_or_refused_without_a_panic(text in ".{0,400}") {
        let r = catch_unwind(AssertUnwindSafe(|| refuse(&text)));
        prop_assert!(r.is_ok(), "panicked on {text:?}");
        prop_assert!(r.unwrap().is_err(), "{text:?} is no config");
    }

    /// Any sample: the check never panics, and a refusal names its field.
    #[test]
    fn any_sample_is_checked_and_a_refusal_names_its_field(
        n in any::<u32>(), flags in any::<u32>(), t in proptest::num::f64::ANY,
        y in proptest::array::uniform8(proptest::num::f64::ANY),
    ) {
        let s = PlantOutput { n_outputs: n, flags, t_plant_s: t, y, n_inputs: 1, ..Default::default() };
        if let Err(e) = s.check() {
            let m = e.to_string();
            prop_assert!(["n_outputs", "flags", "t_plant_s", "y"].iter().any(|f| m.contains(f)), "{m}");
        } else {
            prop_assert!((1..=MAX_OUTPUTS as u32).contains(&n));
            prop_assert!(t.is_finite() && s.outputs().iter().all(|v| v.is_finite()));
        }
    }

    /// Any command: the same.
    #[test]
    fn any_command_is_checked_and_a_refusal_names_its_field(
        n in any::<u32>(), flags in any::<u32>(),
        v in proptest::array::uniform8(proptest::num::f64::ANY),
    ) {
        let c = Command { n_inputs: n, flags, v, ..Default::default() };
        if let Err(e) = c.check() {
            let m = e.to_string();
            prop_assert!(["n_inputs", "flags", "v"].iter().any(|f| m.contains(f)), "{m}");
        } else {
            prop_assert!((1..=MAX_INPUTS as u32).contains(&n));
            prop_assert!(c.inputs().iter().all(|x| x.is_finite()));
        }
    }

    /// Any descriptor against Example 1's expectations: never a panic; a refusal says why.
    #[test]
    fn any_descriptor_is_checked_without_a_panic(
        version in any::<u32>(), n_out in any::<u32>(), n_in in any::<u32>(),
        period in any::<u64>(), flags in any::<u32>(), n_states in any::<u32>(),
    ) {
        let d = PlantDescriptor {
            protocol_version: version,
            n_outputs: n_out,
            n_inputs: n_in,
            period_ns: period,
            flags,
            n_states,
            ..Default::default()
        };
        let expected = Expected { protocol_version: PROTOCOL_VERSION, n_outputs: 2, n_inputs: 2, period_ns: 1_000_000 };
        let r = catch_unwind(|| (d.check().map_err(|e| e.to_string()), check_descriptor(&d, &expected).map_err(|m| m.to_string())));
        prop_assert!(r.is_ok(), "panicked on {d:?}");
        let (own, against) = r.unwrap();
        for m in [own.err(), against.err()].into_iter().flatten() {
            prop_assert!(!m.is_empty());
        }
    }
}
