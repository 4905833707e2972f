//! [`ExprPlant`]: a plant of the class of eq. (1) whose f_{i,j} and d_{i,j} are expressions, read
//! from a config (`[plant] model = "expr"`), parsed and compiled once, evaluated allocation-free.
//!
//! Eq. (1) (spec §1), with an optional constant input gain g_i > 0 (default 1):
//!
//! ```text
//! x'_{i,j}   = f_{i,j}(x̄_{i,j}, t)       + x_{i,j+1} + d_{i,j}(x, t)     j = 1..m_i-1
//! x'_{i,m_i} = f_{i,m_i}(x, ū_{i-1}, t)  + g_i u_i   + d_{i,m_i}(x, t)
//! ```
//!
//! The model adds x_{i,j+1} and g_i u_i itself: the expressions hold f and d only. g_i is no
//! departure from the class: g·DZ(v) is a dead zone with slopes g·m_r, g·m_l, so it only lets a
//! physical model keep its own units (Example 2's u_i / J_i is `g = "1/J1"`).
//!
//! What an expression may name (spec §1), besides numbers, `pi`, the named constants of
//! `[plant.constants]` and the functions of `parse::FUNCTIONS`:
//!
//! | expression | states | time `t` | inputs `u1`.. |
//! |---|---|---|---|
//! | f_{i,j}, j < m_i | x_{i,1..j} only | yes | no |
//! | f_{i,m_i} | any | yes | u_1..u_{i-1} |
//! | d_{i,j} | any | yes | no |
//! | g_i | none (a constant) | no | no |
//!
//! States are named `x11`, `x12`, .., `x21`, .. (subsystem, then state, both 1-based; so at most 9
//! subsystems of order at most 9), inputs `u1`, `u2`, .. (after the dead zone).
//!
//! Compilation: [`parse`] checks each expression and folds its constants; the three parts of an
//! equation are then joined, in the order of eq. (1) (`(f + x_{i,j+1}) + d`), into one expression
//! per state, which exmex compiles. [`Plant::derivative`] gathers each equation's variables by
//! index into a stack buffer and evaluates: no allocation, no name lookup.

mod parse;

use crate::{ParamError, Plant};
use exmex::{Express, FlatEx, FloatOpsFactory, MatchLiteral, literal_matcher_from_pattern};
use parse::{BinOp, FUNCTIONS, Name, Node, Scope, Slot};

// Numbers in the text handed to exmex, as `Node::to_exmex` writes them (`1.5e-3`, `2e0`).
literal_matcher_from_pattern!(ExpNumber, r"^[0-9]+(\.[0-9]+)?(e[+-]?[0-9]+)?");

type Compiled = FlatEx<f64, FloatOpsFactory<f64>, ExpNumber>;

/// The most operands (numbers and variable occurrences) of one equation after constant folding:
/// exmex evaluates on a stack of 32 entries (`exmex::N_NODES_ON_STACK`) and would allocate beyond.
pub const MAX_OPERANDS: usize = 32;

/// The most subsystems, and the highest order, that the names `x<i><j>` can spell.
pub const MAX_NAMED: usize = 9;

/// One subsystem of an expression plant: m_i = `f.len()` expressions f_{i,1..m_i}, optionally as
/// many disturbances d_{i,j} (none: all zero) and an input gain g_i (none: 1).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExprSubsystem {
    /// f_{i,1..m_i}.
    pub f: Vec<String>,
    /// d_{i,1..m_i}, or `None` for d = 0.
    pub d: Option<Vec<String>>,
    /// g_i, a constant expression > 0, or `None` for 1.
    pub g: Option<String>,
}

/// A whole expression plant: the named constants and the subsystems, in order.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ExprSpec {
    /// Named constants (`J1 = 1.0`), usable in every expression.
    pub constants: Vec<(String, f64)>,
    /// The subsystems i = 1..n.
    pub subsystems: Vec<ExprSubsystem>,
}

/// One state's equation x'_k = rhs, compiled.
enum Equation {
    /// The right-hand side folded to a number.
    Const(f64),
    /// exmex's compiled form and, for each of its variables in exmex's order, where its value is.
    Compiled {
        expr: Box<Compiled>,
        slots: Vec<Slot>,
    },
}

/// A plant of eq. (1) given by expressions (see the module doc). Build it with [`ExprPlant::new`].
pub struct ExprPlant {
    orders: Vec<usize>,
    equations: Vec<Equation>,
    /// Each equation's right-hand side as handed to exmex (or the folded number).
    texts: Vec<String>,
}

impl std::fmt::Debug for ExprPlant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExprPlant")
            .field("orders", &self.orders)
            .field("equations", &self.texts)
            .finish()
    }
}

/// Which expression is being read: the names it may use depend on it (spec §1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    /// f_{i,j}, 0-based (i, j).
    F(usize, usize),
    /// d_{i,j}, 0-based.
    D(usize, usize),
    /// g_i, 0-based.
    G(usize),
}

/// The names of one expression: the plant's dimensions, its constants, and the role.
struct Names<'a> {
    orders: &'a [usize],
    constants: &'a [(String, f64)],
    role: Role,
}

/// `x<i><j>` → (i, j) 1-based, `u<k>` → k; `None` if `name` has not that shape.
fn indexed(name: &str, prefix: char, digits: usize) -> Option<Vec<usize>> {
    let rest = name.strip_prefix(prefix)?;
    (rest.len() == digits && rest.bytes().all(|b| b.is_ascii_digit()))
        .then(|| rest.bytes().map(|b| usize::from(b - b'0')).collect())
}

/// Whether a constant may be called `name`: not a state, an input, `t`, `pi` or a function.
fn reserved(name: &str) -> bool {
    let digits_after = |p: char| {
        name.strip_prefix(p)
            .is_some_and(|r| !r.is_empty() && r.bytes().all(|b| b.is_ascii_digit()))
    };
    name == "t"
        || name == "pi"
        || digits_after('x')
        || digits_after('u')
        || FUNCTIONS.iter().any(|(f, _)| *f == name)
}

impl Names<'_> {
    fn expression(&self) -> String {
        match self.role {
            Role::F(i, j) => format!("f_{{{},{}}}", i + 1, j + 1),
            Role::D(i, j) => format!("d_{{{},{}}}", i + 1, j + 1),
            Role::G(i) => format!("g_{}", i + 1),
        }
    }

    fn state(&self, name: &str, i: usize, j: usize) -> Result<Name, String> {
        let n = self.orders.len();
        if i == 0 || i > n || j == 0 || j > self.orders[i - 1] {
            let states: Vec<String> = self
                .orders
                .iter()
                .enumerate()
                .map(|(a, &m)| format!("x{0}1..x{0}{m}", a + 1))
                .collect();
            return Err(format!(
                "unknown variable `{name}` (the states are {})",
                states.join(", ")
            ));
        }
        let index = self.orders[..i - 1].iter().sum::<usize>() + j - 1;
        match self.role {
            Role::G(_) => Err(format!(
                "`{name}` may not appear in {}: the input gain is a constant (numbers and constants only)",
                self.expression()
            )),
            Role::F(fi, fj) if fj + 1 < self.orders[fi] && (i != fi + 1 || j > fj + 1) => {
                Err(format!(
                    "`{name}` may not appear in {e}: spec §1 lets f_{{i,j}} with j < m_i depend on x_{{i,1..j}} only (here x{i1}1..x{i1}{j1})",
                    e = self.expression(),
                    i1 = fi + 1,
                    j1 = fj + 1
                ))
            }
            _ => Ok(Name::Var(Slot::State(index))),
        }
    }

    fn input(&self, name: &str, k: usize) -> Result<Name, String> {
        let n = self.orders.len();
        if k == 0 || k > n {
            return Err(format!(
                "unknown variable `{name}` (the inputs are u1..u{n})"
            ));
        }
        match self.role {
            Role::F(i, j) if j + 1 == self.orders[i] => {
                if k <= i {
                    Ok(Name::Var(Slot::Input(k - 1)))
                } else if k == i + 1 {
                    Err(format!(
                        "`{name}` may not appear in {}: the model adds g_{k} u_{k} to the last equation itself",
                        self.expression()
                    ))
                } else {
                    Err(format!(
                        "`{name}` may not appear in {}: spec §1 lets f_{{i,m_i}} take the inputs of earlier subsystems only, u_1..u_{{i-1}}",
                        self.expression()
                    ))
                }
            }
            _ => Err(format!(
                "`{name}` may not appear in {}: an input may appear only in f_{{i,m_i}}, the last equation of a later subsystem (spec §1)",
                self.expression()
            )),
        }
    }
}

impl Scope for Names<'_> {
    fn resolve(&self, name: &str) -> Result<Name, String> {
        if let Some((_, v)) = self.constants.iter().find(|(c, _)| c == name) {
            return Ok(Name::Const(*v));
        }
        if name == "pi" {
            return Ok(Name::Const(std::f64::consts::PI));
        }
        if name == "t" {
            return match self.role {
                Role::G(_) => Err(format!(
                    "`t` may not appear in {}: the input gain is a constant",
                    self.expression()
                )),
                _ => Ok(Name::Var(Slot::Time)),
            };
        }
        if let Some(ij) = indexed(name, 'x', 2) {
            return self.state(name, ij[0], ij[1]);
        }
        if let Some(k) = indexed(name, 'u', 1) {
            return self.input(name, k[0]);
        }
        Err(format!("unknown variable `{name}`"))
    }
}

/// Parses and folds one expression; errors name `field`.
fn read(field: &str, text: &str, names: &Names) -> Result<Node, ParamError> {
    let node = parse::parse(text, names)
        .map_err(|e| ParamError::new(field, e.to_string()))?
        .fold();
    if let Some(v) = node.non_finite_constant() {
        return Err(ParamError::new(
            field,
            format!("a constant part of `{text}` evaluates to {v}"),
        ));
    }
    Ok(node)
}

/// `a + b`, leaving out an exact 0 (the zero d of a model without disturbance).
fn add(a: Node, b: Node) -> Node {
    match (a, b) {
        (a, Node::Num(0.0)) => a,
        (Node::Num(0.0), b) => b,
        (a, b) => Node::Bin(BinOp::Add, Box::new(a), Box::new(b)),
    }
}

impl ExprPlant {
    /// Parses, checks and compiles `spec`. Errors name the field (`plant.subsystem[1].f[0]`,
    /// `plant.constants.J1`) and, for an expression, the position in it.
    pub fn new(spec: &ExprSpec) -> Result<Self, ParamError> {
        check_constants(&spec.constants)?;
        let n = spec.subsystems.len();
        if n == 0 || n > MAX_NAMED {
            return Err(ParamError::new(
                "plant.subsystem",
                format!("an expr plant needs 1..={MAX_NAMED} [[plant.subsystem]], got {n}"),
            ));
        }
        let mut orders = Vec::with_capacity(n);
        for (i, s) in spec.subsystems.iter().enumerate() {
            let m = s.f.len();
            if !(2..=MAX_NAMED).contains(&m) {
                return Err(ParamError::new(
                    format!("plant.subsystem[{i}].f"),
                    format!(
                        "gives the order m_{} = {m}; spec §1 needs m_i >= 2 (and the names x<i><j> reach {MAX_NAMED})",
                        i + 1
                    ),
                ));
            }
            if let Some(d) = &s.d
                && d.len() != m
            {
                return Err(ParamError::new(
                    format!("plant.subsystem[{i}].d"),
                    format!(
                        "has {} entries, but f has {m}: give one d_{{i,j}} per f_{{i,j}} (or leave d out for none)",
                        d.len()
                    ),
                ));
            }
            orders.push(m);
        }
        let mut plant = ExprPlant {
            equations: Vec::with_capacity(orders.iter().sum()),
            texts: Vec::new(),
            orders,
        };
        for (i, s) in spec.subsystems.iter().enumerate() {
            plant.compile_subsystem(i, s, &spec.constants)?;
        }
        Ok(plant)
    }

    /// Reads subsystem `i` (0-based) and appends its m_i equations.
    fn compile_subsystem(
        &mut self,
        i: usize,
        s: &ExprSubsystem,
        constants: &[(String, f64)],
    ) -> Result<(), ParamError> {
        let names = |role| Names {
            orders: &self.orders,
            constants,
            role,
        };
        let gain = match &s.g {
            None => 1.0,
            Some(text) => {
                let field = format!("plant.subsystem[{i}].g");
                match read(&field, text, &names(Role::G(i)))? {
                    Node::Num(g) if g > 0.0 => g,
                    Node::Num(g) => {
                        return Err(ParamError::new(field, format!("must be > 0, got {g}")));
                    }
                    _ => {
                        return Err(ParamError::new(
                            field,
                            "must be a constant (numbers and constants only)",
                        ));
                    }
                }
            }
        };
        let first = self.orders[..i].iter().sum::<usize>();
        let m = self.orders[i];
        let mut rhs = Vec::with_capacity(m);
        for j in 0..m {
            let f_field = format!("plant.subsystem[{i}].f[{j}]");
            let f = read(&f_field, &s.f[j], &names(Role::F(i, j)))?;
            let d = match &s.d {
                Some(d) => read(
                    &format!("plant.subsystem[{i}].d[{j}]"),
                    &d[j],
                    &names(Role::D(i, j)),
                )?,
                None => Node::Num(0.0),
            };
            let next = if j + 1 < m {
                Node::Var(format!("x{}{}", i + 1, j + 2), Slot::State(first + j + 1))
            } else {
                let u = Node::Var(format!("u{}", i + 1), Slot::Input(i));
                if gain == 1.0 {
                    u
                } else {
                    Node::Bin(BinOp::Mul, Box::new(u), Box::new(Node::Num(gain)))
                }
            };
            rhs.push((f_field, add(add(f, next), d).fold()));
        }
        for (field, node) in rhs {
            self.push(&field, node)?;
        }
        Ok(())
    }

    /// Compiles one equation's right-hand side; `field` is its f's path, for errors.
    fn push(&mut self, field: &str, node: Node) -> Result<(), ParamError> {
        if let Node::Num(v) = node {
            self.texts.push(format!("{v:e}"));
            self.equations.push(Equation::Const(v));
            return Ok(());
        }
        let operands = node.operands();
        if operands > MAX_OPERANDS {
            return Err(ParamError::new(
                field,
                format!(
                    "the equation f + x_{{i,j+1}} (or g u_i) + d has {operands} operands after folding constants; \
                     the evaluator holds at most {MAX_OPERANDS} without allocating: shorten it"
                ),
            ));
        }
        let mut text = String::new();
        node.to_exmex(&mut text);
        let expr = Compiled::parse(&text).map_err(|e| {
            ParamError::new(
                field,
                format!("exmex refused `{text}` (a fuzzloop bug): {}", e.msg()),
            )
        })?;
        let mut vars = Vec::new();
        node.variables(&mut vars);
        let slots = expr
            .var_names()
            .iter()
            .map(|name| {
                vars.iter()
                    .find(|(v, _)| v == name)
                    .map(|(_, s)| *s)
                    .ok_or_else(|| {
                        ParamError::new(
                            field,
                            format!("exmex found a variable `{name}` in `{text}` (a fuzzloop bug)"),
                        )
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        self.texts.push(text);
        self.equations.push(Equation::Compiled {
            expr: Box::new(expr),
            slots,
        });
        Ok(())
    }

    /// Each state's right-hand side x'_k as compiled (fully bracketed, constants folded), in state
    /// order.
    pub fn equations(&self) -> &[String] {
        &self.texts
    }
}

/// Constant names are identifiers that are not reserved, and their values finite.
fn check_constants(constants: &[(String, f64)]) -> Result<(), ParamError> {
    for (name, v) in constants {
        let field = format!("plant.constants.{name}");
        let ident = name
            .chars()
            .next()
            .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
            && name.chars().all(|c| c.is_ascii_alphanumeric() || c == '_');
        if !ident {
            return Err(ParamError::new(
                field,
                "a constant's name is a letter or `_` followed by letters, digits and `_`",
            ));
        }
        if reserved(name) {
            return Err(ParamError::new(
                field,
                "is reserved (t, pi, x<digits>, u<digits> and the function names): choose another name",
            ));
        }
        crate::finite(&field, *v)?;
    }
    Ok(())
}

impl Plant for ExprPlant {
    fn name(&self) -> &str {
        "expr"
    }

    fn orders(&self) -> &[usize] {
        &self.orders
    }

    fn derivative(&self, t: f64, x: &[f64], u: &[f64], dx: &mut [f64]) {
        for (e, dxk) in self.equations.iter().zip(dx.iter_mut()) {
            *dxk = match e {
                Equation::Const(v) => *v,
                Equation::Compiled { expr, slots } => {
                    let mut vars = [0.0; MAX_OPERANDS];
                    for (v, s) in vars.iter_mut().zip(slots) {
                        *v = match *s {
                            Slot::State(k) => x[k],
                            Slot::Time => t,
                            Slot::Input(k) => u[k],
                        };
                    }
                    // The only error is a length mismatch, which `push` rules out.
                    expr.eval(&vars[..slots.len()]).unwrap_or(f64::NAN)
                }
            };
        }
    }
}

#[cfg(test)]
mod tests;
