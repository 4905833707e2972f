//! The built-in configs, embedded in the binary: `configs/example1.toml` .. `example3.toml`.

/// (name, TOML text) of each built-in config, in example order.
pub const EXAMPLES: [(&str, &str); 3] = [
    ("example1", include_str!("../../../configs/example1.toml")),
    ("example2", include_str!("../../../configs/example2.toml")),
    ("example3", include_str!("../../../configs/example3.toml")),
];

/// The name and text of built-in example `n` (1-based), or `None`.
pub fn example(n: u8) -> Option<(&'static str, &'static str)> {
    EXAMPLES.get(usize::from(n).checked_sub(1)?).copied()
}

/// The paper's figure number of the first plot of an example (Fig. 2 for Example 1, Fig. 9 for
/// Example 2), or `None` for a config that is not one of the paper's.
pub fn first_figure(example: &str) -> Option<u32> {
    match example {
        "example1" => Some(2),
        "example2" => Some(9),
        _ => None,
    }
}
