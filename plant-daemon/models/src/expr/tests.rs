//! Tests of the `expr` plant: the paper's examples written as expressions equal the Rust models,
//! exmex agrees with a direct evaluation of the parsed tree, and each class of error is refused
//! with its field and position.

use super::*;
use crate::{Example1, Example2};

fn sub(f: &[&str], d: Option<&[&str]>, g: Option<&str>) -> ExprSubsystem {
    ExprSubsystem {
        f: f.iter().map(|s| s.to_string()).collect(),
        d: d.map(|d| d.iter().map(|s| s.to_string()).collect()),
        g: g.map(str::to_string),
    }
}

/// Example 1 (spec §6), f and d as the spec splits them.
pub(crate) fn example1() -> ExprSpec {
    ExprSpec {
        constants: vec![],
        subsystems: vec![
            sub(
                &["0.5*x11^2", "x11*x12"],
                Some(&["sin(x11*x12)", "cos(x11*x12*x22)"]),
                None,
            ),
            sub(
                &["-x21*sin(x21)*sin(x21)", "x22*x11*sin(x12)"],
                Some(&["sin(x22)/(10 + 0.1*cos(x12))", "sin(x11*x12*x21*x22)"]),
                None,
            ),
        ],
    }
}

/// Example 2 (spec §6) with its physical constants.
fn example2() -> ExprSpec {
    let c = |n: &str, v: f64| (n.to_string(), v);
    ExprSpec {
        constants: vec![
            c("m1", 2.0),
            c("m2", 2.0),
            c("J1", 1.0),
            c("J2", 1.0),
            c("k", 10.0),
            c("r", 0.1),
            c("l", 0.5),
            c("b", 0.4),
            c("g", 9.81),
        ],
        subsystems: vec![
            sub(
                &[
                    "0",
                    "(m1*g*r/J1 - k*r*r/(4*J1))*sin(x11) + k*r*(l - b)/(2*J1)",
                ],
                Some(&["0", "k*r*r/(4*J1)*sin(x21)"]),
                Some("1/J1"),
            ),
            sub(
                &[
                    "0",
                    "(m2*g*r/J2 - k*r*r/(4*J2))*sin(x21) + k*r*(l - b)/(2*J2)",
                ],
                Some(&["0", "k*r*r/(4*J2)*sin(x12)"]),
                Some("1/J2"),
            ),
        ],
    }
}

/// A deterministic spread of points (x, u, t).
fn points(n: usize) -> impl Iterator<Item = ([f64; 4], [f64; 2], f64)> {
    (0..n).map(|k| {
        let s = |a: f64| (a * (k as f64 + 1.0)).sin() * 3.0;
        (
            [s(0.37), s(1.13), s(2.71), s(0.59)],
            [s(1.7), s(0.23)],
            k as f64 * 0.01,
        )
    })
}

fn assert_same(a: &dyn Plant, b: &dyn Plant) {
    for (x, u, t) in points(500) {
        let (mut da, mut db) = ([0.0; 4], [0.0; 4]);
        a.derivative(t, &x, &u, &mut da);
        b.derivative(t, &x, &u, &mut db);
        assert_eq!(da, db, "at x = {x:?}, u = {u:?}");
    }
}

#[test]
fn example1_as_expressions_is_the_rust_model_bit_for_bit() {
    let p = ExprPlant::new(&example1()).unwrap();
    assert_eq!(p.orders(), &[2, 2]);
    assert_same(&p, &Example1);
}

#[test]
fn example2_as_expressions_is_the_rust_model_bit_for_bit() {
    let p = ExprPlant::new(&example2()).unwrap();
    // The constants are folded: x'_11 = x12, and no J, k or r remains.
    assert_eq!(p.equations()[0], "x12");
    assert!(!p.equations()[1].contains('J'), "{:?}", p.equations());
    assert_same(&p, &Example2::default());
}

#[test]
fn time_inputs_and_gains_enter_where_eq_1_puts_them() {
    let spec = ExprSpec {
        constants: vec![("a".into(), 0.5)],
        subsystems: vec![
            sub(&["t", "a*x11"], None, Some("2*a + 1")),
            sub(&["x21", "u1 + x12"], Some(&["x11", "t^2"]), None),
        ],
    };
    let p = ExprPlant::new(&spec).unwrap();
    let x = [1.0, 2.0, 3.0, 4.0];
    let mut dx = [0.0; 4];
    p.derivative(0.5, &x, &[10.0, 20.0], &mut dx);
    assert_eq!(
        dx,
        [
            0.5 + 2.0,
            0.5 + 10.0 * 2.0,
            3.0 + 4.0 + 1.0,
            (10.0 + 2.0) + 20.0 + 0.25
        ]
    );
}

/// Random expression trees: exmex's evaluation of the bracketed text equals the tree's own.
#[test]
fn exmex_evaluates_the_text_as_the_tree_does() {
    let names = ["x11", "x12", "t"];
    let spec_of = |text: &str| ExprSpec {
        constants: vec![("c".into(), 1.25)],
        subsystems: vec![sub(&["0", text], None, None)],
    };
    let mut seed = 12345u64;
    let mut next = |n: u64| {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (seed >> 33) % n
    };
    for _ in 0..500 {
        // A random text of a few operations.
        let mut text = names[next(3) as usize].to_string();
        for _ in 0..(1 + next(6)) {
            let operand = match next(4) {
                0 => format!("{}", next(7) as f64 * 0.5 - 1.0),
                1 => "c".to_string(),
                _ => names[next(3) as usize].to_string(),
            };
            text = match next(9) {
                0 => format!("{text} + {operand}"),
                1 => format!("{text} - {operand}"),
                2 => format!("({text}) * {operand}"),
                3 => format!("{operand} / ({text})"),
                4 => format!("-{text}^2"),
                5 => format!("sin({text}) - {operand}"),
                6 => format!("atan2({text}, {operand})"),
                7 => format!("max({operand}, {text})*{operand}"),
                _ => format!("{operand} - -({text})"),
            };
        }
        let p = ExprPlant::new(&spec_of(&text)).unwrap();
        let names = Names {
            orders: &[2],
            constants: &[("c".into(), 1.25)],
            role: Role::F(0, 1),
        };
        let tree = parse::parse(&text, &names).unwrap();
        for (x, _, t) in points(5) {
            let mut dx = [0.0; 2];
            p.derivative(t, &x[..2], &[0.0], &mut dx);
            let want = tree.eval(&|s| match s {
                Slot::State(k) => x[k],
                Slot::Time => t,
                Slot::Input(_) => 0.0,
            });
            assert!(
                dx[1] == want || dx[1].is_nan() && want.is_nan(),
                "`{text}` at {x:?}: exmex {} vs {want} ({})",
                dx[1],
                p.equations()[1]
            );
        }
    }
}

fn refused(spec: &ExprSpec) -> (String, String) {
    let e = ExprPlant::new(spec).unwrap_err();
    (e.field().to_string(), e.reason().to_string())
}

fn with(i: usize, f: &[&str], d: Option<&[&str]>) -> ExprSpec {
    let mut s = example1();
    s.subsystems[i] = sub(f, d, None);
    s
}

#[test]
fn a_syntax_error_names_field_and_position() {
    let (field, reason) = refused(&with(1, &["x21", "x22 *"], None));
    assert_eq!(field, "plant.subsystem[1].f[1]");
    assert_eq!(
        reason,
        "expected a number, a name or `(`, found the end of the expression at position 6"
    );
    let (field, reason) = refused(&with(0, &["x11", "x11"], Some(&["(x11", "0"])));
    assert_eq!(field, "plant.subsystem[0].d[0]");
    assert_eq!(reason, "unclosed `(` at position 1");
}

#[test]
fn an_unknown_variable_is_refused() {
    let (field, reason) = refused(&with(1, &["x21", "x11 + x33"], None));
    assert_eq!(field, "plant.subsystem[1].f[1]");
    assert!(
        reason.starts_with(
            "unknown variable `x33` (the states are x11..x12, x21..x22) at position 7"
        ),
        "{reason}"
    );
    let (_, reason) = refused(&with(1, &["x21", "y1"], None));
    assert_eq!(reason, "unknown variable `y1` at position 1");
    let (_, reason) = refused(&with(1, &["x21", "u3"], None));
    assert!(reason.starts_with("unknown variable `u3`"), "{reason}");
    let (_, reason) = refused(&with(1, &["x21", "foo(x11)"], None));
    assert!(reason.starts_with("unknown function `foo`"), "{reason}");
}

#[test]
fn a_wrong_arity_is_refused() {
    let (field, reason) = refused(&with(0, &["x11", "sin(x11, x12)"], None));
    assert_eq!(field, "plant.subsystem[0].f[1]");
    assert_eq!(
        reason,
        "function `sin` takes 1 argument, got 2 at position 1"
    );
    let (_, reason) = refused(&with(0, &["x11", "1 + atan2(x12)"], None));
    assert_eq!(
        reason,
        "function `atan2` takes 2 arguments, got 1 at position 5"
    );
}

#[test]
fn a_state_that_spec_1_forbids_is_refused() {
    // f_{1,1} may take x11 only.
    let (field, reason) = refused(&with(0, &["x11 + x12", "0"], None));
    assert_eq!(field, "plant.subsystem[0].f[0]");
    assert!(
        reason.starts_with("`x12` may not appear in f_{1,1}"),
        "{reason}"
    );
    assert!(reason.ends_with("at position 7"), "{reason}");
    // Nor another subsystem's state.
    let (_, reason) = refused(&with(1, &["x11", "0"], None));
    assert!(
        reason.starts_with("`x11` may not appear in f_{2,1}"),
        "{reason}"
    );
    // The last f and every d may take any state.
    ExprPlant::new(&with(1, &["x21", "x11*x12*x22"], Some(&["x12", "x11"]))).unwrap();
}

#[test]
fn inputs_and_the_gain_follow_spec_1() {
    let (_, reason) = refused(&with(0, &["x11", "u1"], None));
    assert!(
        reason.starts_with("`u1` may not appear in f_{1,2}: the model adds"),
        "{reason}"
    );
    let (_, reason) = refused(&with(0, &["x11", "u2"], None));
    assert!(reason.contains("earlier subsystems only"), "{reason}");
    let (_, reason) = refused(&with(1, &["u1", "0"], None));
    assert!(reason.contains("only in f_{i,m_i}"), "{reason}");
    let (field, _) = refused(&with(1, &["x21", "0"], Some(&["u1", "0"])));
    assert_eq!(field, "plant.subsystem[1].d[0]");
    let mut s = example1();
    s.subsystems[0].g = Some("x11".into());
    assert_eq!(refused(&s).0, "plant.subsystem[0].g");
    s.subsystems[0].g = Some("1 - 2".into());
    assert_eq!(
        refused(&s),
        ("plant.subsystem[0].g".into(), "must be > 0, got -1".into())
    );
}

#[test]
fn dimensions_constants_and_size_are_checked() {
    assert_eq!(refused(&with(0, &["x11"], None)).0, "plant.subsystem[0].f");
    assert_eq!(
        refused(&with(0, &["x11", "0"], Some(&["0"]))).0,
        "plant.subsystem[0].d"
    );
    assert_eq!(refused(&ExprSpec::default()).0, "plant.subsystem");
    let mut s = example1();
    s.constants = vec![("x12".into(), 1.0)];
    assert_eq!(refused(&s).0, "plant.constants.x12");
    s.constants = vec![("J".into(), f64::NAN)];
    assert_eq!(refused(&s).0, "plant.constants.J");
    s.constants = vec![("2J".into(), 1.0)];
    assert_eq!(refused(&s).0, "plant.constants.2J");
    let (field, reason) = refused(&with(0, &["x11", "1/0 + x11"], None));
    assert_eq!(field, "plant.subsystem[0].f[1]");
    assert!(reason.contains("evaluates to inf"), "{reason}");
    let long = vec!["x11"; MAX_OPERANDS].join(" + ");
    let (field, reason) = refused(&with(0, &["x11", &long], None));
    assert_eq!(field, "plant.subsystem[0].f[1]");
    assert!(reason.contains("33 operands"), "{reason}");
}
