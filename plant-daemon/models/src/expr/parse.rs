//! The front end of the `expr` plant: a tokenizer and a recursive-descent parser for one expression
//! of `[[plant.subsystem]]` (an f_{i,j}, a d_{i,j} or a gain g_i), which checks every name against
//! the rules of spec §1, folds constant subexpressions, and writes the result out fully bracketed
//! for exmex, which compiles and evaluates it.
//!
//! Why a front end of our own: exmex's parse errors carry no position ("parentheses mismatch"), it
//! takes any identifier for a variable, reads `-x^2` as `(-x)^2`, and its default literals have no
//! exponent (`1e-3`). Here every error has a position (1-based, in characters), unknown names are
//! refused, `-x^2 = -(x^2)` as in mathematics, and the text handed to exmex has a bracket around
//! every operation, so that exmex's own precedence rules never come into play.
//!
//! Grammar (lowest precedence first; `^` is right-associative and binds tighter than unary minus):
//!
//! ```text
//! expr  := term (('+' | '-') term)*
//! term  := unary (('*' | '/') unary)*
//! unary := ('-' | '+') unary | power
//! power := atom ('^' unary)?
//! atom  := number | name | name '(' expr (',' expr)* ')' | '(' expr ')'
//! ```

/// A binary operation.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BinOp {
    Add,
    Sub,
    Mul,
    Div,
    Pow,
}

impl BinOp {
    fn symbol(self) -> char {
        match self {
            BinOp::Add => '+',
            BinOp::Sub => '-',
            BinOp::Mul => '*',
            BinOp::Div => '/',
            BinOp::Pow => '^',
        }
    }

    /// The operation in f64, exactly as exmex's `FloatOpsFactory` computes it.
    pub(crate) fn apply(self, a: f64, b: f64) -> f64 {
        match self {
            BinOp::Add => a + b,
            BinOp::Sub => a - b,
            BinOp::Mul => a * b,
            BinOp::Div => a / b,
            BinOp::Pow => a.powf(b),
        }
    }
}

/// The functions an expression may call: name, arity, and the f64 function (for constant folding;
/// exmex's `FloatOpsFactory` has the same ones under the same names).
pub(crate) const FUNCTIONS: &[(&str, usize)] = &[
    ("abs", 1),
    ("signum", 1),
    ("sin", 1),
    ("cos", 1),
    ("tan", 1),
    ("asin", 1),
    ("acos", 1),
    ("atan", 1),
    ("sinh", 1),
    ("cosh", 1),
    ("tanh", 1),
    ("asinh", 1),
    ("acosh", 1),
    ("atanh", 1),
    ("floor", 1),
    ("round", 1),
    ("ceil", 1),
    ("trunc", 1),
    ("exp", 1),
    ("sqrt", 1),
    ("cbrt", 1),
    ("ln", 1),
    ("log2", 1),
    ("log10", 1),
    ("atan2", 2),
    ("min", 2),
    ("max", 2),
];

/// Applies function `name` (one of [`FUNCTIONS`]) to its arguments.
pub(crate) fn call(name: &str, a: &[f64]) -> f64 {
    match (name, a) {
        ("abs", [x]) => x.abs(),
        ("signum", [x]) => x.signum(),
        ("sin", [x]) => x.sin(),
        ("cos", [x]) => x.cos(),
        ("tan", [x]) => x.tan(),
        ("asin", [x]) => x.asin(),
        ("acos", [x]) => x.acos(),
        ("atan", [x]) => x.atan(),
        ("sinh", [x]) => x.sinh(),
        ("cosh", [x]) => x.cosh(),
        ("tanh", [x]) => x.tanh(),
        ("asinh", [x]) => x.asinh(),
        ("acosh", [x]) => x.acosh(),
        ("atanh", [x]) => x.atanh(),
        ("floor", [x]) => x.floor(),
        ("round", [x]) => x.round(),
        ("ceil", [x]) => x.ceil(),
        ("trunc", [x]) => x.trunc(),
        ("exp", [x]) => x.exp(),
        ("sqrt", [x]) => x.sqrt(),
        ("cbrt", [x]) => x.cbrt(),
        ("ln", [x]) => x.ln(),
        ("log2", [x]) => x.log2(),
        ("log10", [x]) => x.log10(),
        ("atan2", [y, x]) => y.atan2(*x),
        ("min", [x, y]) => x.min(*y),
        ("max", [x, y]) => x.max(*y),
        _ => f64::NAN,
    }
}

/// Where a variable's value comes from when the expression is evaluated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Slot {
    /// State x at this index of the state vector (x_{1,1..m_1}, x_{2,1..}, ...).
    State(usize),
    /// Time t.
    Time,
    /// Input u_k (after the dead zone), 0-based.
    Input(usize),
}

/// A parsed (and, after [`Node::fold`], constant-folded) expression.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Node {
    Num(f64),
    /// A variable: its name as written (`x12`, `t`, `u1`) and where its value comes from.
    Var(String, Slot),
    Neg(Box<Node>),
    Bin(BinOp, Box<Node>, Box<Node>),
    Call(&'static str, Vec<Node>),
}

/// What a name resolves to, as the caller's scope decides ([`Scope::resolve`]).
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Name {
    /// A named constant (or `pi`).
    Const(f64),
    /// A variable.
    Var(Slot),
}

/// The names an expression may use; `resolve` returns the reason a name is refused, without the
/// position (the parser appends it).
pub(crate) trait Scope {
    fn resolve(&self, name: &str) -> Result<Name, String>;
}

/// A parse error: the 1-based character position and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) struct SyntaxError {
    pub(crate) position: usize,
    pub(crate) message: String,
}

impl std::fmt::Display for SyntaxError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} at position {}", self.message, self.position)
    }
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    Ident(String),
    Op(char),
    Open,
    Close,
    Comma,
    End,
}

fn describe(t: &Tok) -> String {
    match t {
        Tok::Num(v) => format!("number `{v}`"),
        Tok::Ident(s) => format!("`{s}`"),
        Tok::Op(c) => format!("`{c}`"),
        Tok::Open => "`(`".into(),
        Tok::Close => "`)`".into(),
        Tok::Comma => "`,`".into(),
        Tok::End => "the end of the expression".into(),
    }
}

/// Splits `text` into tokens, each with its 1-based character position.
fn tokenize(text: &str) -> Result<Vec<(Tok, usize)>, SyntaxError> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut k = 0;
    while k < chars.len() {
        let c = chars[k];
        let pos = k + 1;
        if c.is_whitespace() {
            k += 1;
        } else if c.is_ascii_digit() || c == '.' {
            let start = k;
            while k < chars.len() && (chars[k].is_ascii_digit() || chars[k] == '.') {
                k += 1;
            }
            if k < chars.len() && (chars[k] == 'e' || chars[k] == 'E') {
                let mut e = k + 1;
                if e < chars.len() && (chars[e] == '+' || chars[e] == '-') {
                    e += 1;
                }
                if e < chars.len() && chars[e].is_ascii_digit() {
                    k = e;
                    while k < chars.len() && chars[k].is_ascii_digit() {
                        k += 1;
                    }
                }
            }
            let lit: String = chars[start..k].iter().collect();
            let v = lit.parse::<f64>().map_err(|_| SyntaxError {
                position: pos,
                message: format!("malformed number `{lit}`"),
            })?;
            out.push((Tok::Num(v), pos));
        } else if c.is_ascii_alphabetic() || c == '_' {
            let start = k;
            while k < chars.len() && (chars[k].is_ascii_alphanumeric() || chars[k] == '_') {
                k += 1;
            }
            out.push((Tok::Ident(chars[start..k].iter().collect()), pos));
        } else {
            let t = match c {
                '+' | '-' | '*' | '/' | '^' => Tok::Op(c),
                '(' => Tok::Open,
                ')' => Tok::Close,
                ',' => Tok::Comma,
                _ => {
                    return Err(SyntaxError {
                        position: pos,
                        message: format!(
                            "unexpected character `{c}` (an expression has numbers, names, + - * / ^, parentheses and commas)"
                        ),
                    });
                }
            };
            out.push((t, pos));
            k += 1;
        }
    }
    out.push((Tok::End, chars.len() + 1));
    Ok(out)
}

struct Parser<'a> {
    toks: Vec<(Tok, usize)>,
    k: usize,
    scope: &'a dyn Scope,
}

impl Parser<'_> {
    fn peek(&self) -> &Tok {
        &self.toks[self.k].0
    }

    fn pos(&self) -> usize {
        self.toks[self.k].1
    }

    fn err<T>(&self, message: String) -> Result<T, SyntaxError> {
        Err(SyntaxError {
            position: self.pos(),
            message,
        })
    }

    fn expr(&mut self) -> Result<Node, SyntaxError> {
        let mut lhs = self.term()?;
        while let Tok::Op(c @ ('+' | '-')) = *self.peek() {
            self.k += 1;
            let op = if c == '+' { BinOp::Add } else { BinOp::Sub };
            lhs = Node::Bin(op, Box::new(lhs), Box::new(self.term()?));
        }
        Ok(lhs)
    }

    fn term(&mut self) -> Result<Node, SyntaxError> {
        let mut lhs = self.unary()?;
        while let Tok::Op(c @ ('*' | '/')) = *self.peek() {
            self.k += 1;
            let op = if c == '*' { BinOp::Mul } else { BinOp::Div };
            lhs = Node::Bin(op, Box::new(lhs), Box::new(self.unary()?));
        }
        Ok(lhs)
    }

    fn unary(&mut self) -> Result<Node, SyntaxError> {
        match *self.peek() {
            Tok::Op('-') => {
                self.k += 1;
                Ok(Node::Neg(Box::new(self.unary()?)))
            }
            Tok::Op('+') => {
                self.k += 1;
                self.unary()
            }
            _ => self.power(),
        }
    }

    fn power(&mut self) -> Result<Node, SyntaxError> {
        let base = self.atom()?;
        if *self.peek() == Tok::Op('^') {
            self.k += 1;
            let exponent = self.unary()?;
            return Ok(Node::Bin(BinOp::Pow, Box::new(base), Box::new(exponent)));
        }
        Ok(base)
    }

    fn atom(&mut self) -> Result<Node, SyntaxError> {
        let pos = self.pos();
        match self.peek().clone() {
            Tok::Num(v) => {
                self.k += 1;
                Ok(Node::Num(v))
            }
            Tok::Open => {
                self.k += 1;
                let inner = self.expr()?;
                self.expect_close(pos)?;
                Ok(inner)
            }
            Tok::Ident(name) => {
                self.k += 1;
                if *self.peek() == Tok::Open {
                    return self.call(&name, pos);
                }
                match self.scope.resolve(&name) {
                    Ok(Name::Const(v)) => Ok(Node::Num(v)),
                    Ok(Name::Var(slot)) => Ok(Node::Var(name, slot)),
                    Err(message) => Err(SyntaxError {
                        position: pos,
                        message,
                    }),
                }
            }
            t => self.err(format!(
                "expected a number, a name or `(`, found {}",
                describe(&t)
            )),
        }
    }

    fn expect_close(&mut self, open: usize) -> Result<(), SyntaxError> {
        match self.peek() {
            Tok::Close => {
                self.k += 1;
                Ok(())
            }
            Tok::End => Err(SyntaxError {
                position: open,
                message: "unclosed `(`".into(),
            }),
            t => self.err(format!("expected `)`, found {}", describe(t))),
        }
    }

    /// `name(` has been read, `name` at `pos`.
    fn call(&mut self, name: &str, pos: usize) -> Result<Node, SyntaxError> {
        let Some(&(fname, arity)) = FUNCTIONS.iter().find(|(f, _)| *f == name) else {
            let message = if self.scope.resolve(name).is_ok() {
                format!("`{name}` is not a function")
            } else {
                format!(
                    "unknown function `{name}` (the functions are {})",
                    FUNCTIONS
                        .iter()
                        .map(|(f, _)| *f)
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            };
            return Err(SyntaxError {
                position: pos,
                message,
            });
        };
        let open = self.pos();
        self.k += 1;
        let mut args = vec![self.expr()?];
        while *self.peek() == Tok::Comma {
            self.k += 1;
            args.push(self.expr()?);
        }
        self.expect_close(open)?;
        if args.len() != arity {
            let s = if arity == 1 { "" } else { "s" };
            return Err(SyntaxError {
                position: pos,
                message: format!(
                    "function `{fname}` takes {arity} argument{s}, got {}",
                    args.len()
                ),
            });
        }
        Ok(Node::Call(fname, args))
    }
}

/// Parses `text` with the names of `scope`. An empty text is an error.
pub(crate) fn parse(text: &str, scope: &dyn Scope) -> Result<Node, SyntaxError> {
    let mut p = Parser {
        toks: tokenize(text)?,
        k: 0,
        scope,
    };
    if *p.peek() == Tok::End {
        return p.err("empty expression (write `0` for none)".into());
    }
    let node = p.expr()?;
    match p.peek() {
        Tok::End => Ok(node),
        Tok::Close => p.err("unmatched `)`".into()),
        t => p.err(format!(
            "expected an operator or the end, found {}",
            describe(t)
        )),
    }
}

impl Node {
    /// The node with every constant subexpression replaced by its value (computed as exmex would).
    pub(crate) fn fold(self) -> Node {
        match self {
            Node::Neg(a) => match a.fold() {
                Node::Num(v) => Node::Num(-v),
                a => Node::Neg(Box::new(a)),
            },
            Node::Bin(op, a, b) => match (a.fold(), b.fold()) {
                (Node::Num(x), Node::Num(y)) => Node::Num(op.apply(x, y)),
                (a, b) => Node::Bin(op, Box::new(a), Box::new(b)),
            },
            Node::Call(f, args) => {
                let args: Vec<Node> = args.into_iter().map(Node::fold).collect();
                let values: Option<Vec<f64>> = args
                    .iter()
                    .map(|a| match a {
                        Node::Num(v) => Some(*v),
                        _ => None,
                    })
                    .collect();
                match values {
                    Some(v) => Node::Num(call(f, &v)),
                    None => Node::Call(f, args),
                }
            }
            n => n,
        }
    }

    /// The number of operands (numbers and variable occurrences): exmex keeps one stack entry each.
    pub(crate) fn operands(&self) -> usize {
        match self {
            Node::Num(_) | Node::Var(..) => 1,
            Node::Neg(a) => a.operands(),
            Node::Bin(_, a, b) => a.operands() + b.operands(),
            Node::Call(_, args) => args.iter().map(Node::operands).sum(),
        }
    }

    /// The first non-finite constant in the node, if any (after [`Node::fold`]).
    pub(crate) fn non_finite_constant(&self) -> Option<f64> {
        match self {
            Node::Num(v) => (!v.is_finite()).then_some(*v),
            Node::Var(..) => None,
            Node::Neg(a) => a.non_finite_constant(),
            Node::Bin(_, a, b) => a.non_finite_constant().or_else(|| b.non_finite_constant()),
            Node::Call(_, args) => args.iter().find_map(Node::non_finite_constant),
        }
    }

    /// Evaluates the node directly (a reference for tests, and for constants); `var` gives each
    /// variable's value.
    #[cfg(test)]
    pub(crate) fn eval(&self, var: &dyn Fn(Slot) -> f64) -> f64 {
        match self {
            Node::Num(v) => *v,
            Node::Var(_, s) => var(*s),
            Node::Neg(a) => -a.eval(var),
            Node::Bin(op, a, b) => op.apply(a.eval(var), b.eval(var)),
            Node::Call(f, args) => {
                let v: Vec<f64> = args.iter().map(|a| a.eval(var)).collect();
                call(f, &v)
            }
        }
    }

    /// The node as exmex text: every operation bracketed, numbers in exponent form (exact: Rust
    /// writes the shortest text that reads back as the same f64), negative numbers as `(-x)`.
    pub(crate) fn to_exmex(&self, out: &mut String) {
        match self {
            Node::Num(v) if *v < 0.0 || (*v == 0.0 && v.is_sign_negative()) => {
                out.push_str(&format!("(-{:e})", -v));
            }
            Node::Num(v) => out.push_str(&format!("{v:e}")),
            Node::Var(name, _) => out.push_str(name),
            Node::Neg(a) => {
                out.push_str("(-(");
                a.to_exmex(out);
                out.push_str("))");
            }
            Node::Bin(op, a, b) => {
                out.push('(');
                a.to_exmex(out);
                out.push(op.symbol());
                b.to_exmex(out);
                out.push(')');
            }
            // exmex's `f(a, b)` form breaks when nested; its binary functions are infix operators.
            Node::Call(f, args) if args.len() == 2 => {
                out.push_str("((");
                args[0].to_exmex(out);
                out.push_str(") ");
                out.push_str(f);
                out.push_str(" (");
                args[1].to_exmex(out);
                out.push_str("))");
            }
            Node::Call(f, args) => {
                out.push_str(f);
                out.push('(');
                for a in args {
                    a.to_exmex(out);
                }
                out.push(')');
            }
        }
    }

    /// Each variable once, with its name, in no particular order.
    pub(crate) fn variables(&self, out: &mut Vec<(String, Slot)>) {
        match self {
            Node::Num(_) => {}
            Node::Var(name, slot) => {
                if !out.iter().any(|(n, _)| n == name) {
                    out.push((name.clone(), *slot));
                }
            }
            Node::Neg(a) => a.variables(out),
            Node::Bin(_, a, b) => {
                a.variables(out);
                b.variables(out);
            }
            Node::Call(_, args) => args.iter().for_each(|a| a.variables(out)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// x11, x12 as states 0, 1; `t`; constant `k = 2`.
    struct Test;
    impl Scope for Test {
        fn resolve(&self, name: &str) -> Result<Name, String> {
            match name {
                "x11" => Ok(Name::Var(Slot::State(0))),
                "x12" => Ok(Name::Var(Slot::State(1))),
                "t" => Ok(Name::Var(Slot::Time)),
                "k" => Ok(Name::Const(2.0)),
                _ => Err(format!("unknown variable `{name}`")),
            }
        }
    }

    fn value(text: &str) -> f64 {
        let x = [0.7, -1.3];
        parse(text, &Test).unwrap().eval(&|s| match s {
            Slot::State(i) => x[i],
            Slot::Time => 0.25,
            Slot::Input(_) => f64::NAN,
        })
    }

    fn error(text: &str) -> String {
        parse(text, &Test).unwrap_err().to_string()
    }

    #[test]
    fn precedence_is_the_mathematical_one() {
        let (a, b) = (0.7f64, -1.3f64);
        assert_eq!(value("-x11^2"), -(a * a));
        assert_eq!(value("2^-1"), 0.5);
        assert_eq!(value("2^3^2"), 512.0);
        assert_eq!(value("x11 - x12 - 1"), a - b - 1.0);
        assert_eq!(value("x11 / x12 / 2"), a / b / 2.0);
        assert_eq!(value("1 + 2*x11^2*k"), 1.0 + 2.0 * (a * a) * 2.0);
        assert_eq!(value("1.5e-3*t + .5 + 2E2"), 1.5e-3 * 0.25 + 0.5 + 200.0);
        assert_eq!(value("atan2(x11, x12 + 1)"), a.atan2(b + 1.0));
        assert_eq!(value("-sin(x11*x12)"), -(a * b).sin());
    }

    #[test]
    fn errors_carry_their_position() {
        assert_eq!(error("x11 + x33"), "unknown variable `x33` at position 7");
        assert_eq!(
            error("sin(x11, x12)"),
            "function `sin` takes 1 argument, got 2 at position 1"
        );
        assert_eq!(
            error("2*atan2(x11)"),
            "function `atan2` takes 2 arguments, got 1 at position 3"
        );
        assert_eq!(error("(x11 + 1"), "unclosed `(` at position 1");
        assert_eq!(error("x11 + 1)"), "unmatched `)` at position 8");
        assert_eq!(
            error("x11 +* 2"),
            "expected a number, a name or `(`, found `*` at position 6"
        );
        assert_eq!(
            error("x11 x12"),
            "expected an operator or the end, found `x12` at position 5"
        );
        assert_eq!(
            error("x11 +"),
            "expected a number, a name or `(`, found the end of the expression at position 6"
        );
        assert_eq!(
            error(""),
            "empty expression (write `0` for none) at position 1"
        );
        assert!(error("x11 # 2").starts_with("unexpected character `#`"));
        assert!(error("foo(x11)").starts_with("unknown function `foo`"));
        assert_eq!(error("x11(2)"), "`x11` is not a function at position 1");
        assert_eq!(error("1..2"), "malformed number `1..2` at position 1");
    }

    #[test]
    fn folding_keeps_the_value_and_the_text_reads_back() {
        let n = parse("k*k/(4*k) * sin(x11) + -(2 - 3) + x12^2", &Test)
            .unwrap()
            .fold();
        assert_eq!(n.operands(), 5);
        let mut s = String::new();
        n.to_exmex(&mut s);
        assert_eq!(s, "(((5e-1*sin(x11))+1e0)+(x12^2e0))");
    }
}
