//! The feature expression language: parse a string into an AST with positioned errors.
//!
//! Grammar (whitespace is free between tokens):
//! ```text
//! expr    := term (('+' | '-') term)*
//! term    := unary (('*' | '/') unary)*
//! unary   := '-' unary | power
//! power   := primary ('^' number)?
//! primary := number | name | '(' expr ')'
//!          | 'd/dt(' expr ')' '@' duration        rate of change per second over window W
//!          | 'mean(' expr (',' expr)* ')'           mean of the arguments
//!          | 'pow(' expr ',' number ')'             same as expr ^ number
//!          | 'grad(' expr ',' expr ')'              difference a - b (a thermal gradient)
//!          | 'lag(' expr ',' duration ')'           the value D earlier
//!          | 'from_start(' expr ')'                 minus its value at its first defined row
//! name    := [A-Za-z_][A-Za-z0-9_.]*               a signal of the aligned table
//! number  := digits ['.' digits] [('e'|'E') ['+'|'-'] digits]
//! duration:= number unit                            e.g. 10s, 10min, 2h (see TimeSpan)
//! ```
//!
//! Names are ASCII only, exactly as above: a non-ASCII letter (`T_é`) is an error pointing at it,
//! so a name always matches the signal and column names byte for byte. Nesting (parentheses,
//! function arguments, unary minus) is limited to [`MAX_DEPTH`] levels, so a hostile or mistyped
//! string is an error at the offending character, never a stack overflow.

use std::fmt;

use serde::{Deserialize, Deserializer};

use crate::error::closest;
use crate::{FeatureError, TimeSpan};

/// Deepest nesting the parser accepts: each `(`, function call or unary `-` is one level.
pub const MAX_DEPTH: usize = 64;

/// Function names the parser knows (for suggestions).
const FUNCTIONS: &[&str] = &["mean", "pow", "grad", "lag", "from_start"];

/// A node of a parsed feature expression.
#[derive(Debug, Clone, PartialEq)]
pub enum Node {
    /// A number literal.
    Number(f64),
    /// A signal of the aligned table, with its 0-based character position in the expression.
    Signal {
        /// The signal name.
        name: String,
        /// Character offset in the source, for error messages.
        pos: usize,
    },
    /// `-x`.
    Neg(Box<Node>),
    /// `a + b`, `a - b`, `a * b`, `a / b`.
    Binary(BinOp, Box<Node>, Box<Node>),
    /// `x ^ p` or `pow(x, p)`.
    Pow(Box<Node>, f64),
    /// `mean(a, b, ...)`.
    Mean(Vec<Node>),
    /// `grad(a, b)` = a - b.
    Grad(Box<Node>, Box<Node>),
    /// `lag(x, D)`: the value `D` earlier.
    Lag {
        /// The lagged expression.
        arg: Box<Node>,
        /// The lag.
        by: TimeSpan,
        /// Character offset of the lag, for error messages.
        pos: usize,
    },
    /// `from_start(x)`: `x` minus its value at the first row where it is defined (the run's
    /// power-on reference, for signals whose absolute level differs from unit to unit, like a
    /// dither frequency's nominal value). Causal: it reads only that first row and the current
    /// one; NaN before the reference exists.
    FromStart(Box<Node>),
    /// `d/dt(x)@W`: least-squares slope of `x` per second over window `W`.
    Slope {
        /// The differentiated expression.
        arg: Box<Node>,
        /// The window.
        window: TimeSpan,
        /// Character offset of the window, for error messages.
        pos: usize,
    },
}

/// A binary arithmetic operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BinOp {
    /// `+`
    Add,
    /// `-`
    Sub,
    /// `*`
    Mul,
    /// `/`
    Div,
}

/// A parsed feature expression. Its name (the feature's column name) is the source string, trimmed.
#[derive(Debug, Clone, PartialEq)]
pub struct FeatureExpr {
    source: String,
    root: Node,
}

impl FeatureExpr {
    /// Parse an expression such as `mean(T_a,T_b)^2` or `d/dt(T_housing)@10min`.
    ///
    /// # Errors
    /// [`FeatureError::Expression`] with the column of the problem and, where it helps, the right
    /// syntax or the closest function name.
    pub fn parse(source: &str) -> Result<Self, FeatureError> {
        let trimmed = source.trim();
        let mut p = Parser {
            src: trimmed,
            chars: trimmed.chars().collect(),
            pos: 0,
            depth: 0,
        };
        if p.chars.is_empty() {
            return Err(p.error(
                0,
                "empty expression",
                Some("write a signal name, e.g. `T_a`"),
            ));
        }
        let root = p.expr()?;
        p.skip_ws();
        if p.pos < p.chars.len() {
            return Err(p.error(
                p.pos,
                &format!(
                    "unexpected `{}` after a complete expression",
                    p.chars[p.pos]
                ),
                Some("join terms with + - * /"),
            ));
        }
        Ok(Self {
            source: trimmed.to_string(),
            root,
        })
    }

    /// The feature's name: the expression as written, trimmed.
    pub fn name(&self) -> &str {
        &self.source
    }

    /// The root of the AST.
    pub fn root(&self) -> &Node {
        &self.root
    }

    /// The signal names the expression reads, in first-use order, without repeats.
    pub fn signals(&self) -> Vec<String> {
        fn walk(n: &Node, out: &mut Vec<String>) {
            match n {
                Node::Number(_) => {}
                Node::Signal { name, .. } => {
                    if !out.contains(name) {
                        out.push(name.clone());
                    }
                }
                Node::Neg(a) | Node::Pow(a, _) | Node::FromStart(a) => walk(a, out),
                Node::Lag { arg, .. } | Node::Slope { arg, .. } => walk(arg, out),
                Node::Binary(_, a, b) | Node::Grad(a, b) => {
                    walk(a, out);
                    walk(b, out);
                }
                Node::Mean(args) => args.iter().for_each(|a| walk(a, out)),
            }
        }
        let mut out = Vec::new();
        walk(&self.root, &mut out);
        out
    }

    /// An error about this expression at character `pos` (used by derivation for unknown names).
    pub(crate) fn error_at(
        &self,
        pos: usize,
        message: String,
        hint: Option<String>,
    ) -> FeatureError {
        expression_error(&self.source, pos, message, hint)
    }
}

impl fmt::Display for FeatureExpr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.source)
    }
}

impl std::str::FromStr for FeatureExpr {
    type Err = FeatureError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::parse(s)
    }
}

impl<'de> Deserialize<'de> for FeatureExpr {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        let s = String::deserialize(deserializer)?;
        Self::parse(&s).map_err(serde::de::Error::custom)
    }
}

impl serde::Serialize for FeatureExpr {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(&self.source)
    }
}

fn expression_error(src: &str, pos: usize, message: String, hint: Option<String>) -> FeatureError {
    FeatureError::Expression {
        expr: src.to_string(),
        column: pos + 1,
        caret: " ".repeat(pos),
        message,
        hint,
    }
}

struct Parser<'a> {
    src: &'a str,
    chars: Vec<char>,
    pos: usize,
    /// Current nesting depth of `unary` (every recursive path passes through it).
    depth: usize,
}

type PResult<T> = Result<T, FeatureError>;

impl Parser<'_> {
    fn error(&self, pos: usize, message: &str, hint: Option<&str>) -> FeatureError {
        expression_error(self.src, pos, message.to_string(), hint.map(str::to_string))
    }

    fn skip_ws(&mut self) {
        while self.pos < self.chars.len() && self.chars[self.pos].is_whitespace() {
            self.pos += 1;
        }
    }

    fn peek(&mut self) -> Option<char> {
        self.skip_ws();
        self.chars.get(self.pos).copied()
    }

    fn eat(&mut self, c: char) -> bool {
        if self.peek() == Some(c) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn expect(&mut self, c: char, context: &str) -> PResult<()> {
        if self.eat(c) {
            return Ok(());
        }
        let found = match self.peek() {
            Some(f) => format!("found `{f}`"),
            None => "found the end".to_string(),
        };
        Err(self.error(
            self.pos,
            &format!("expected `{c}` {context}, {found}"),
            None,
        ))
    }

    fn rest_starts_with(&self, s: &str) -> bool {
        s.chars()
            .enumerate()
            .all(|(i, c)| self.chars.get(self.pos + i) == Some(&c))
    }

    fn expr(&mut self) -> PResult<Node> {
        let mut left = self.term()?;
        loop {
            let op = match self.peek() {
                Some('+') => BinOp::Add,
                Some('-') => BinOp::Sub,
                _ => return Ok(left),
            };
            self.pos += 1;
            let right = self.term()?;
            left = Node::Binary(op, Box::new(left), Box::new(right));
        }
    }

    fn term(&mut self) -> PResult<Node> {
        let mut left = self.unary()?;
        loop {
            let op = match self.peek() {
                Some('*') => BinOp::Mul,
                Some('/') => BinOp::Div,
                _ => return Ok(left),
            };
            self.pos += 1;
            let right = self.unary()?;
            left = Node::Binary(op, Box::new(left), Box::new(right));
        }
    }

    /// One nesting level deeper around `unary_inner`: every recursion (`(`, a function's arguments,
    /// `-`) passes through here, so the limit bounds the stack.
    fn unary(&mut self) -> PResult<Node> {
        if self.depth >= MAX_DEPTH {
            self.skip_ws();
            return Err(self.error(
                self.pos,
                &format!("nested too deeply (more than {MAX_DEPTH} levels)"),
                Some("simplify the expression, or split it with `define`d names"),
            ));
        }
        self.depth += 1;
        let node = self.unary_inner();
        self.depth -= 1;
        node
    }

    fn unary_inner(&mut self) -> PResult<Node> {
        if self.eat('-') {
            return Ok(Node::Neg(Box::new(self.unary()?)));
        }
        let base = self.primary()?;
        if self.eat('^') {
            let p = self.number("as the exponent after `^`")?;
            return Ok(Node::Pow(Box::new(base), p));
        }
        Ok(base)
    }

    fn number(&mut self, context: &str) -> PResult<f64> {
        self.skip_ws();
        let start = self.pos;
        if self.chars.get(self.pos) == Some(&'-') {
            self.pos += 1;
        }
        let digits = |p: &mut Self| {
            while p
                .chars
                .get(p.pos)
                .is_some_and(|c| c.is_ascii_digit() || *c == '.')
            {
                p.pos += 1;
            }
        };
        digits(self);
        // An exponent: e or E, an optional sign, then digits.
        if matches!(self.chars.get(self.pos), Some('e' | 'E')) {
            let sign = usize::from(matches!(self.chars.get(self.pos + 1), Some('+' | '-')));
            if self
                .chars
                .get(self.pos + 1 + sign)
                .is_some_and(|c| c.is_ascii_digit())
            {
                self.pos += 1 + sign;
                digits(self);
            }
        }
        let text: String = self.chars[start..self.pos].iter().collect();
        text.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| self.error(start, &format!("expected a number {context}"), None))
    }

    fn duration(&mut self, context: &str) -> PResult<(TimeSpan, usize)> {
        self.skip_ws();
        let start = self.pos;
        while self
            .chars
            .get(self.pos)
            .is_some_and(|c| c.is_alphanumeric() || *c == '.')
        {
            self.pos += 1;
        }
        let text: String = self.chars[start..self.pos].iter().collect();
        if text.is_empty() {
            return Err(self.error(
                start,
                &format!("expected a duration {context}"),
                Some("write e.g. 10min or 30s"),
            ));
        }
        match TimeSpan::parse(&text) {
            Ok(t) if t.is_zero() => {
                Err(self.error(start, "the duration must be longer than 0s", None))
            }
            Ok(t) => Ok((t, start)),
            Err(FeatureError::InvalidDuration { reason, .. }) => Err(self.error(
                start,
                &format!("invalid duration `{text}` {context}: {reason}"),
                None,
            )),
            Err(e) => Err(e),
        }
    }

    fn primary(&mut self) -> PResult<Node> {
        let Some(c) = self.peek() else {
            return Err(self.error(self.pos, "expected an expression, found the end", None));
        };
        let start = self.pos;
        if c.is_ascii_digit() || c == '.' {
            return self.number("").map(Node::Number);
        }
        if c == '(' {
            self.pos += 1;
            let inner = self.expr()?;
            self.expect(')', "to close the `(`")?;
            return Ok(inner);
        }
        let name = self.name(c)?;
        if name == "d" && self.rest_starts_with("/dt") {
            self.pos += 3;
            return self.slope();
        }
        if name.len() > 1 && name.starts_with('d') && self.rest_starts_with("/dt") {
            return Err(self.error(
                start,
                "derivatives are written d/dt(x)@W",
                Some(&format!("write `d/dt({})@W`, e.g. @10min", &name[1..])),
            ));
        }
        if self.peek() != Some('(') {
            return Ok(Node::Signal { name, pos: start });
        }
        self.pos += 1;
        let node = self.call(&name, start)?;
        self.expect(')', &format!("to close `{name}(`"))?;
        Ok(node)
    }

    /// A name starting with `c` at the cursor: ASCII letters, digits, `_` and `.`.
    fn name(&mut self, c: char) -> PResult<String> {
        let start = self.pos;
        let non_ascii = |c: char| {
            format!("`{c}` is not allowed in a name: names use ASCII letters, digits, `_` and `.`")
        };
        if c.is_alphabetic() && !c.is_ascii() {
            return Err(self.error(
                start,
                &non_ascii(c),
                Some("rename the signal, or `define` an ASCII name for it"),
            ));
        }
        if !(c.is_ascii_alphabetic() || c == '_') {
            return Err(self.error(start, &format!("expected an expression, found `{c}`"), None));
        }
        let mut end = self.pos;
        while self
            .chars
            .get(end)
            .is_some_and(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == '.')
        {
            end += 1;
        }
        if let Some(&c) = self.chars.get(end).filter(|c| c.is_alphanumeric()) {
            return Err(self.error(
                end,
                &non_ascii(c),
                Some("rename the signal, or `define` an ASCII name for it"),
            ));
        }
        let name: String = self.chars[start..end].iter().collect();
        self.pos = end;
        Ok(name)
    }

    /// `(x)@W` after `d/dt`.
    fn slope(&mut self) -> PResult<Node> {
        self.expect('(', "after `d/dt`: write d/dt(x)@W")?;
        let arg = self.expr()?;
        self.expect(')', "to close `d/dt(`")?;
        self.expect('@', "after `d/dt(...)`: give the window, e.g. @10min")?;
        let (window, pos) = self.duration("for the window after `@`")?;
        Ok(Node::Slope {
            arg: Box::new(arg),
            window,
            pos,
        })
    }

    /// The arguments of function `name` (the `(` read, the `)` not yet).
    fn call(&mut self, name: &str, start: usize) -> PResult<Node> {
        Ok(match name {
            "mean" => {
                let mut args = vec![self.expr()?];
                while self.eat(',') {
                    args.push(self.expr()?);
                }
                Node::Mean(args)
            }
            "pow" => {
                let base = self.expr()?;
                self.expect(',', "between the base and the exponent of pow(x, p)")?;
                let p = self.number("as the exponent of pow(x, p)")?;
                Node::Pow(Box::new(base), p)
            }
            "grad" => {
                let a = self.expr()?;
                self.expect(',', "between the two arguments of grad(a, b)")?;
                let b = self.expr()?;
                Node::Grad(Box::new(a), Box::new(b))
            }
            "from_start" => Node::FromStart(Box::new(self.expr()?)),
            "lag" => {
                let arg = self.expr()?;
                self.expect(',', "between the arguments of lag(x, D)")?;
                let (by, pos) = self.duration("as the lag D of lag(x, D)")?;
                Node::Lag {
                    arg: Box::new(arg),
                    by,
                    pos,
                }
            }
            other => {
                let hint = closest(other, FUNCTIONS.iter().copied())
                    .map(|s| format!("did you mean `{s}`?"))
                    .unwrap_or_else(|| format!("functions: {}, d/dt(x)@W", FUNCTIONS.join(", ")));
                return Err(expression_error(
                    self.src,
                    start,
                    format!("unknown function `{other}`"),
                    Some(hint),
                ));
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn column_of(src: &str) -> (usize, String) {
        match FeatureExpr::parse(src) {
            Err(FeatureError::Expression { column, .. }) => {
                let msg = FeatureExpr::parse(src)
                    .err()
                    .map(|e| e.to_string())
                    .unwrap_or_default();
                (column, msg)
            }
            other => panic!("expected an expression error for {src:?}, got {other:?}"),
        }
    }

    #[test]
    fn parses_the_issue_forms() {
        for s in [
            "T_a",
            "mean(T_a, T_b)",
            "T_a^2",
            "pow(T_a,2)",
            "d/dt(T_a)@10min",
            "d/dt(mean(T_a,T_b))@1h",
            "grad(T_a,T_b)",
            "lag(I, 30s)",
            "T_a*I",
            "-(T_a - 2.5) / v",
            "1.5e-3*T_a + 2E2",
        ] {
            let e = FeatureExpr::parse(s);
            assert!(e.is_ok(), "{s}: {e:?}");
        }
        let e = FeatureExpr::parse(" pow(T_a,2) ").ok();
        assert_eq!(e.as_ref().map(|e| e.name()), Some("pow(T_a,2)"));
        assert_eq!(
            e.map(|e| e.root().clone()),
            Some(Node::Pow(
                Box::new(Node::Signal {
                    name: "T_a".into(),
                    pos: 4
                }),
                2.0
            ))
        );
    }

    #[test]
    fn precedence() {
        let e = FeatureExpr::parse("a+b*c^2").ok().map(|e| e.root().clone());
        let sig = |n: &str, pos| {
            Box::new(Node::Signal {
                name: n.into(),
                pos,
            })
        };
        assert_eq!(
            e,
            Some(Node::Binary(
                BinOp::Add,
                sig("a", 0),
                Box::new(Node::Binary(
                    BinOp::Mul,
                    sig("b", 2),
                    Box::new(Node::Pow(sig("c", 4), 2.0))
                ))
            ))
        );
    }

    #[test]
    fn errors_point_at_the_position() {
        assert_eq!(column_of("mean(T_a,,T_b)").0, 10);
        assert_eq!(column_of("d/dt(T_a)").0, 10);
        assert_eq!(column_of("d/dt(T_a)@10mins").0, 11);
        assert_eq!(column_of("T_a T_b").0, 5);
        assert_eq!(column_of("grad(T_a)").0, 9);
        let (col, msg) = column_of("maen(T_a,T_b)");
        assert_eq!(col, 1);
        assert!(msg.contains("did you mean `mean`"), "{msg}");
        let (col, msg) = column_of("x + dT_a/dt@10min");
        assert_eq!(col, 5);
        assert!(msg.contains("d/dt(T_a)@W"), "{msg}");
        let (_, msg) = column_of("T_a^");
        assert!(msg.contains("  T_a^\n      ^"), "{msg}");
    }

    #[test]
    fn deep_nesting_is_an_error_not_a_stack_overflow() {
        // 100 000 levels used to overflow the stack and abort the process.
        for open in ["(", "-", "mean(", "d/dt("] {
            let src = format!("{}x", open.repeat(100_000));
            let (col, msg) = column_of(&src);
            assert!(msg.contains("nested too deeply"), "{open}: {msg}");
            assert_eq!(col, MAX_DEPTH * open.len() + 1, "{open}");
        }
        // The limit itself still parses.
        let ok = format!(
            "{}x{}",
            "(".repeat(MAX_DEPTH - 1),
            ")".repeat(MAX_DEPTH - 1)
        );
        assert!(FeatureExpr::parse(&ok).is_ok());
        let ok = format!("{}x", "-".repeat(MAX_DEPTH - 1));
        assert!(FeatureExpr::parse(&ok).is_ok());
    }

    #[test]
    fn names_are_ascii_as_the_grammar_says() {
        let (col, msg) = column_of("émission + 1");
        assert_eq!(col, 1);
        assert!(msg.contains("`é` is not allowed in a name"), "{msg}");
        let (col, msg) = column_of("T_a + T_é");
        assert_eq!(col, 9);
        assert!(msg.contains("`é` is not allowed in a name"), "{msg}");
        let (col, _) = column_of("Tµ");
        assert_eq!(col, 2);
        // Durations keep their `µs` unit.
        assert!(FeatureExpr::parse("lag(T_a, 5µs)").is_ok());
    }

    #[test]
    fn numbers_take_exponents() {
        let e = FeatureExpr::parse("2.5e-3").ok().map(|e| e.root().clone());
        assert_eq!(e, Some(Node::Number(2.5e-3)));
        let e = FeatureExpr::parse("x^1e1").ok().map(|e| e.root().clone());
        assert!(matches!(e, Some(Node::Pow(_, p)) if p == 10.0));
    }

    #[test]
    fn signals_are_listed_once() {
        let e = FeatureExpr::parse("grad(T_a,T_b)*T_a + d/dt(I)@1min").ok();
        assert_eq!(
            e.map(|e| e.signals()),
            Some(vec!["T_a".to_string(), "T_b".to_string(), "I".to_string()])
        );
    }
}
