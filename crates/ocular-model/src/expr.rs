//! OpenSim's expression syntax (its Lepton library), as used by
//! `ExpressionBasedCoordinateForce` (`-0.002225*q-34.5297*0.0001*q^3-1*0.002*qdot`),
//! compiled once into a postfix program and evaluated without allocation.
//!
//! Written by hand because the syntax must be Lepton's exactly (OpenSim 4.6,
//! `Vendors/lepton/src/Parser.cpp`), which general-purpose expression crates
//! do not share: whitespace is ignored; precedence, lowest first, is `+ -`,
//! `* /`, unary `-`, then `^` (right-associative), so `-2^2` is −4 and
//! `2^-1` is 0.5; there is no unary `+` and no constant such as `pi`; the
//! functions are Lepton's 25 built-ins ([`FUNCTIONS`]).

use thiserror::Error;

/// Lepton's built-in functions, by name and number of arguments.
pub const FUNCTIONS: [(&str, usize); 25] = [
    ("sqrt", 1),
    ("exp", 1),
    ("log", 1),
    ("sin", 1),
    ("cos", 1),
    ("sec", 1),
    ("csc", 1),
    ("tan", 1),
    ("cot", 1),
    ("asin", 1),
    ("acos", 1),
    ("atan", 1),
    ("sinh", 1),
    ("cosh", 1),
    ("tanh", 1),
    ("erf", 1),
    ("erfc", 1),
    ("step", 1),
    ("delta", 1),
    ("square", 1),
    ("cube", 1),
    ("recip", 1),
    ("min", 2),
    ("max", 2),
    ("abs", 1),
];

/// The deepest evaluation stack an expression may need.
const MAX_DEPTH: usize = 64;

/// Why an expression was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ExprError {
    /// Not Lepton's syntax; `at` is the byte offset in the expression with
    /// its whitespace removed.
    #[error("expression {expr:?}: {why} at character {at}")]
    Syntax {
        /// The expression.
        expr: String,
        /// Byte offset (whitespace removed).
        at: usize,
        /// What was wrong.
        why: String,
    },
    /// A name that is neither a variable given nor a function.
    #[error("expression {expr:?}: unknown variable '{name}' (known: {known})")]
    UnknownVariable {
        /// The expression.
        expr: String,
        /// The name.
        name: String,
        /// The variables it may use.
        known: String,
    },
    /// A function Lepton does not have, or the wrong number of arguments.
    #[error("expression {expr:?}: {why}")]
    Function {
        /// The expression.
        expr: String,
        /// What was wrong.
        why: String,
    },
}

#[derive(Debug, Clone, Copy)]
enum Op {
    Const(f64),
    Var(usize),
    Neg,
    Add,
    Sub,
    Mul,
    Div,
    Pow,
    Call1(fn(f64) -> f64),
    Call2(fn(f64, f64) -> f64),
}

/// A compiled expression over named variables.
#[derive(Debug, Clone)]
pub struct Expr {
    ops: Vec<Op>,
    n_vars: usize,
    text: String,
}

/// Two expressions are equal when they compile from the same text over the
/// same number of variables (the program follows from those).
impl PartialEq for Expr {
    fn eq(&self, other: &Self) -> bool {
        self.text == other.text && self.n_vars == other.n_vars
    }
}

fn call1(name: &str) -> Option<fn(f64) -> f64> {
    Some(match name {
        "sqrt" => f64::sqrt,
        "exp" => f64::exp,
        "log" => f64::ln,
        "sin" => f64::sin,
        "cos" => f64::cos,
        "sec" => |x: f64| 1.0 / x.cos(),
        "csc" => |x: f64| 1.0 / x.sin(),
        "tan" => f64::tan,
        "cot" => |x: f64| 1.0 / x.tan(),
        "asin" => f64::asin,
        "acos" => f64::acos,
        "atan" => f64::atan,
        "sinh" => f64::sinh,
        "cosh" => f64::cosh,
        "tanh" => f64::tanh,
        "erf" => libm::erf,
        "erfc" => libm::erfc,
        "step" => |x: f64| if x >= 0.0 { 1.0 } else { 0.0 },
        "delta" => |x: f64| if x == 0.0 { 1.0 } else { 0.0 },
        "square" => |x: f64| x * x,
        "cube" => |x: f64| x * x * x,
        "recip" => |x: f64| 1.0 / x,
        "abs" => f64::abs,
        _ => return None,
    })
}

fn call2(name: &str) -> Option<fn(f64, f64) -> f64> {
    Some(match name {
        "min" => f64::min,
        "max" => f64::max,
        _ => return None,
    })
}

struct Parser<'a> {
    s: &'a [u8],
    pos: usize,
    vars: &'a [&'a str],
    ops: Vec<Op>,
    text: &'a str,
}

impl Parser<'_> {
    fn err(&self, why: impl Into<String>) -> ExprError {
        ExprError::Syntax {
            expr: self.text.to_string(),
            at: self.pos,
            why: why.into(),
        }
    }

    fn peek(&self) -> Option<u8> {
        self.s.get(self.pos).copied()
    }

    fn sum(&mut self) -> Result<(), ExprError> {
        self.product()?;
        while let Some(c @ (b'+' | b'-')) = self.peek() {
            self.pos += 1;
            self.product()?;
            self.ops.push(if c == b'+' { Op::Add } else { Op::Sub });
        }
        Ok(())
    }

    fn product(&mut self) -> Result<(), ExprError> {
        self.unary()?;
        while let Some(c @ (b'*' | b'/')) = self.peek() {
            self.pos += 1;
            self.unary()?;
            self.ops.push(if c == b'*' { Op::Mul } else { Op::Div });
        }
        Ok(())
    }

    fn unary(&mut self) -> Result<(), ExprError> {
        if self.peek() == Some(b'-') {
            self.pos += 1;
            self.unary()?;
            self.ops.push(Op::Neg);
            return Ok(());
        }
        self.primary()?;
        if self.peek() == Some(b'^') {
            self.pos += 1;
            // Right-associative, and the exponent may carry a unary minus.
            self.unary()?;
            self.ops.push(Op::Pow);
        }
        Ok(())
    }

    fn primary(&mut self) -> Result<(), ExprError> {
        match self.peek() {
            None => Err(self.err("unexpected end")),
            Some(b'(') => {
                self.pos += 1;
                self.sum()?;
                if self.peek() != Some(b')') {
                    return Err(self.err("expected ')'"));
                }
                self.pos += 1;
                Ok(())
            }
            Some(c) if c.is_ascii_digit() || c == b'.' => self.number(),
            Some(c) if c.is_ascii_alphabetic() || c == b'_' => self.name(),
            Some(c) => Err(self.err(format!("unexpected '{}'", c as char))),
        }
    }

    fn number(&mut self) -> Result<(), ExprError> {
        let start = self.pos;
        while matches!(self.peek(), Some(c) if c.is_ascii_digit() || c == b'.') {
            self.pos += 1;
        }
        if matches!(self.peek(), Some(b'e' | b'E')) {
            let mark = self.pos;
            self.pos += 1;
            if matches!(self.peek(), Some(b'+' | b'-')) {
                self.pos += 1;
            }
            if !matches!(self.peek(), Some(c) if c.is_ascii_digit()) {
                self.pos = mark;
                return Err(self.err("a number's exponent needs digits"));
            }
            while matches!(self.peek(), Some(c) if c.is_ascii_digit()) {
                self.pos += 1;
            }
        }
        let lit = &self.text[start..self.pos];
        let v: f64 = lit.parse().map_err(|_| ExprError::Syntax {
            expr: self.text.to_string(),
            at: start,
            why: format!("bad number '{lit}'"),
        })?;
        self.ops.push(Op::Const(v));
        Ok(())
    }

    fn name(&mut self) -> Result<(), ExprError> {
        let start = self.pos;
        while matches!(self.peek(), Some(c) if c.is_ascii_alphanumeric() || c == b'_') {
            self.pos += 1;
        }
        let name = &self.text[start..self.pos];
        if self.peek() != Some(b'(') {
            return match self.vars.iter().position(|v| *v == name) {
                Some(i) => {
                    self.ops.push(Op::Var(i));
                    Ok(())
                }
                None => Err(ExprError::UnknownVariable {
                    expr: self.text.to_string(),
                    name: name.to_string(),
                    known: self.vars.join(", "),
                }),
            };
        }
        self.pos += 1;
        let mut args = 0;
        if self.peek() != Some(b')') {
            loop {
                self.sum()?;
                args += 1;
                match self.peek() {
                    Some(b',') => self.pos += 1,
                    Some(b')') => break,
                    _ => return Err(self.err("expected ',' or ')'")),
                }
            }
        }
        self.pos += 1;
        let Some(&(_, want)) = FUNCTIONS.iter().find(|(f, _)| *f == name) else {
            return Err(ExprError::Function {
                expr: self.text.to_string(),
                why: format!("unknown function '{name}'"),
            });
        };
        if args != want {
            return Err(ExprError::Function {
                expr: self.text.to_string(),
                why: format!("{name} takes {want} argument(s), got {args}"),
            });
        }
        let op = match (call1(name), call2(name)) {
            (Some(f), _) => Op::Call1(f),
            (_, Some(f)) => Op::Call2(f),
            _ => unreachable!("every FUNCTIONS entry has an implementation"),
        };
        self.ops.push(op);
        Ok(())
    }
}

impl Expr {
    /// Compiles `text` over the variables `vars` (values given to
    /// [`Expr::eval`] in this order).
    pub fn parse(text: &str, vars: &[&str]) -> Result<Self, ExprError> {
        let stripped: String = text.chars().filter(|c| !c.is_whitespace()).collect();
        if stripped.contains(';') {
            return Err(ExprError::Syntax {
                expr: stripped.clone(),
                at: stripped.find(';').unwrap_or(0),
                why: "named subexpressions (';') are not supported".into(),
            });
        }
        let mut p = Parser {
            s: stripped.as_bytes(),
            pos: 0,
            vars,
            ops: Vec::new(),
            text: &stripped,
        };
        p.sum()?;
        if p.pos != stripped.len() {
            return Err(p.err("unexpected text after the expression"));
        }
        let ops = p.ops;
        let mut depth = 0usize;
        let mut max = 0usize;
        for op in &ops {
            match op {
                Op::Const(_) | Op::Var(_) => depth += 1,
                Op::Neg | Op::Call1(_) => {}
                _ => depth -= 1,
            }
            max = max.max(depth);
        }
        if max > MAX_DEPTH {
            return Err(ExprError::Syntax {
                expr: stripped,
                at: 0,
                why: format!("nested deeper than {MAX_DEPTH}"),
            });
        }
        Ok(Self {
            ops,
            n_vars: vars.len(),
            text: text.to_string(),
        })
    }

    /// The expression as written.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// The value for `values` (one per variable given to [`Expr::parse`];
    /// missing ones read as 0).
    pub fn eval(&self, values: &[f64]) -> f64 {
        debug_assert_eq!(values.len(), self.n_vars);
        let mut st = [0.0f64; MAX_DEPTH];
        let mut n = 0usize;
        for op in &self.ops {
            match *op {
                Op::Const(v) => {
                    st[n] = v;
                    n += 1;
                }
                Op::Var(i) => {
                    st[n] = values.get(i).copied().unwrap_or(0.0);
                    n += 1;
                }
                Op::Neg => st[n - 1] = -st[n - 1],
                Op::Call1(f) => st[n - 1] = f(st[n - 1]),
                _ => {
                    let (a, b) = (st[n - 2], st[n - 1]);
                    n -= 1;
                    st[n - 1] = match *op {
                        Op::Add => a + b,
                        Op::Sub => a - b,
                        Op::Mul => a * b,
                        Op::Div => a / b,
                        Op::Pow => a.powf(b),
                        Op::Call2(f) => f(a, b),
                        _ => unreachable!("unary and leaf ops are matched above"),
                    };
                }
            }
        }
        st[0]
    }
}
