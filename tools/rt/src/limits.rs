//! The fixed limits of a run, in one place, each refused before anything starts.
//!
//! A limit that follows from the input alone is a [`ConfigError`] (exit 2) naming the field and
//! the limit; a limit of the machine's state (disk, tmpfs, memory) is exit 1, checked before
//! tick 0 ([`crate::space`]). The README's "Security and limits" section lists them.
//!
//! | limit | value | why |
//! |---|---|---|
//! | [`MIN_PERIOD`] | 10 µs | below it no loop here keeps time (a one-way trip is 1–20 µs) and a run is all overruns |
//! | [`MAX_TICKS`] | 36,000,000 | 10 h at 1 kHz: every tick is recorded, about 200 bytes each |
//! | [`MAX_SUBSYSTEMS`] | 8 | the wire protocol carries 8 outputs and 8 inputs (`MAX_OUTPUTS`) |
//! | [`MAX_STATES`] | 32 | the wire protocol carries 32 states (`MAX_STATES`) |
//! | [`MAX_CONTROLLER_SUBSTEPS`] | 10,000 | a larger value is a typo, and a tick's work must stay short enough to answer SIGTERM |
//! | [`MAX_PLANT_SUBSTEPS`] | 10,000 | the same, for the plant's RK4 |
//! | a core | one the machine has | `loop.plant_core`, `loop.controller_core` |

use std::time::Duration;

use crate::duration::format_duration;
use crate::error::ConfigError;

/// The shortest period accepted.
pub const MIN_PERIOD: Duration = Duration::from_micros(10);
/// The most ticks a run records (10 h at 1 kHz).
pub const MAX_TICKS: u64 = 36_000_000;
/// The most subsystems (outputs, inputs): the protocol's `MAX_OUTPUTS` (checked equal where
/// both are known, in fuzzloop-node).
pub const MAX_SUBSYSTEMS: usize = 8;
/// The most plant states in all: the protocol's `MAX_STATES`.
pub const MAX_STATES: usize = 32;
/// The most controller integration substeps per tick.
pub const MAX_CONTROLLER_SUBSTEPS: usize = 10_000;
/// The most plant RK4 substeps per tick.
pub const MAX_PLANT_SUBSTEPS: usize = 10_000;

/// Refuses a period below [`MIN_PERIOD`], naming `field`.
pub fn check_period(field: &str, period: Duration) -> Result<(), ConfigError> {
    if period < MIN_PERIOD {
        return Err(ConfigError::invalid(
            field,
            format!(
                "must be at least {} (the shortest period a loop here can keep), got {}",
                format_duration(MIN_PERIOD),
                format_duration(period)
            ),
        ));
    }
    Ok(())
}

/// Refuses more than [`MAX_TICKS`] ticks, naming `field`.
pub fn check_ticks(field: &str, ticks: u64, period: Duration) -> Result<(), ConfigError> {
    if ticks > MAX_TICKS {
        return Err(ConfigError::invalid(
            field,
            format!(
                "gives {ticks} ticks at {}, and a run records at most {MAX_TICKS} ticks (10 h at \
                 1 kHz: every tick is kept, about 200 bytes each); run longer soaks at a longer \
                 period or as several runs",
                format_duration(period)
            ),
        ));
    }
    Ok(())
}

/// Refuses `n` outside `1..=`[`MAX_SUBSYSTEMS`], naming `field`.
pub fn check_subsystems(field: &str, n: usize) -> Result<(), ConfigError> {
    if n == 0 || n > MAX_SUBSYSTEMS {
        return Err(ConfigError::invalid(
            field,
            format!(
                "must have 1..={MAX_SUBSYSTEMS} subsystems (the wire protocol carries \
                 {MAX_SUBSYSTEMS} outputs and inputs), got {n}"
            ),
        ));
    }
    Ok(())
}

/// Refuses more than [`MAX_STATES`] states in all, naming `field`.
pub fn check_states(field: &str, states: usize) -> Result<(), ConfigError> {
    if states > MAX_STATES {
        return Err(ConfigError::invalid(
            field,
            format!(
                "the subsystems' orders add up to {states} states, and the wire protocol carries \
                 at most {MAX_STATES}"
            ),
        ));
    }
    Ok(())
}

/// Refuses substeps outside `1..=max`, naming `field`.
pub fn check_substeps(field: &str, substeps: usize, max: usize) -> Result<(), ConfigError> {
    if substeps == 0 || substeps > max {
        return Err(ConfigError::invalid(
            field,
            format!("must be 1..={max}, got {substeps}"),
        ));
    }
    Ok(())
}

/// Refuses a core this machine does not have, naming `field` and the cores it has.
pub fn check_core(field: &str, core: usize) -> Result<(), ConfigError> {
    let cores = crate::affinity::available_cores();
    if !cores.is_empty() && !cores.contains(&core) {
        return Err(ConfigError::invalid(
            field,
            format!("core {core} does not exist; the available cores are {cores:?}"),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_limit_names_its_field_and_value() {
        let e = check_period("--period", Duration::from_nanos(1)).unwrap_err();
        assert!(
            e.to_string().contains("--period") && e.to_string().contains("10us"),
            "{e}"
        );
        assert!(check_period("run.period", MIN_PERIOD).is_ok());
        let e = check_ticks("run.duration", MAX_TICKS + 1, Duration::from_millis(1)).unwrap_err();
        assert!(e.to_string().contains("36000000"), "{e}");
        assert!(check_ticks("run.duration", MAX_TICKS, Duration::from_millis(1)).is_ok());
        for n in [0, 9, 64, 1000] {
            let e = check_subsystems("controller.subsystem", n).unwrap_err();
            assert!(e.to_string().starts_with("controller.subsystem"), "{e}");
        }
        assert!(check_subsystems("controller.subsystem", 8).is_ok());
        assert!(check_states("controller.subsystem", 33).is_err());
        assert!(check_substeps("plant.substeps", 100_000_000_000, MAX_PLANT_SUBSTEPS).is_err());
        assert!(check_substeps("plant.substeps", 0, MAX_PLANT_SUBSTEPS).is_err());
        let e = check_core("loop.plant_core", 9999).unwrap_err();
        assert!(e.to_string().contains("9999 does not exist"), "{e}");
    }
}
