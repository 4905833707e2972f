//! The built-in configs, embedded in every binary that needs them: `configs/example1.toml` ..
//! `example3.toml`, selected with `--example N`.
//!
//! One shared copy, so that `fuzzloop`, `plant-daemon` and `controller-daemon` run exactly the same
//! text for the same `N`.

/// (name, TOML text) of each built-in config, in example order.
pub const EXAMPLES: [(&str, &str); 3] = [
    ("example1", include_str!("../../../configs/example1.toml")),
    ("example2", include_str!("../../../configs/example2.toml")),
    ("example3", include_str!("../../../configs/example3.toml")),
];

/// The name and text of built-in example `n` (1-based), or `None` for any other `n`.
///
/// ```
/// let (name, text) = fuzzloop_rt::builtin::example(1).unwrap();
/// assert_eq!(name, "example1");
/// assert!(text.contains("[controller]"));
/// assert!(fuzzloop_rt::builtin::example(4).is_none());
/// ```
pub fn example(n: u8) -> Option<(&'static str, &'static str)> {
    EXAMPLES.get(usize::from(n).checked_sub(1)?).copied()
}
