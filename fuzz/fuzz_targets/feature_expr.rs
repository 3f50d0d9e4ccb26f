//! The feature-expression parser (`FeatureExpr::parse`) on arbitrary text, and two round trips:
//! the expression printed (`Display`, its trimmed source) parses to the same expression, and the
//! AST printed back as source (minimal parentheses, below) parses to the same AST (character
//! positions aside).
#![no_main]

use driftfuse_features::expr::{BinOp, Node};
use driftfuse_features::FeatureExpr;
use libfuzzer_sys::fuzz_target;

/// Binding levels: 0 a sum, 1 a product, 2 a unary (`-x`, `x^p`), 3 a primary.
fn print(n: &Node, ctx: u8, out: &mut String) {
    let level = match n {
        Node::Binary(BinOp::Add | BinOp::Sub, ..) => 0,
        Node::Binary(BinOp::Mul | BinOp::Div, ..) => 1,
        Node::Neg(_) | Node::Pow(..) => 2,
        _ => 3,
    };
    let paren = level < ctx;
    if paren {
        out.push('(');
    }
    match n {
        Node::Number(v) => out.push_str(&format!("{v:?}")),
        Node::Signal { name, .. } => out.push_str(name),
        Node::Neg(a) => {
            out.push('-');
            print(a, 2, out);
        }
        Node::Binary(op, a, b) => {
            let (sym, right) = match op {
                BinOp::Add => ("+", 1),
                BinOp::Sub => ("-", 1),
                BinOp::Mul => ("*", 2),
                BinOp::Div => ("/", 2),
            };
            print(a, level, out);
            out.push_str(&format!(" {sym} "));
            print(b, right, out);
        }
        Node::Pow(a, p) => {
            print(a, 3, out);
            out.push_str(&format!("^{p:?}"));
        }
        Node::Mean(args) => {
            out.push_str("mean(");
            for (i, a) in args.iter().enumerate() {
                if i > 0 {
                    out.push_str(", ");
                }
                print(a, 0, out);
            }
            out.push(')');
        }
        Node::Grad(a, b) => {
            out.push_str("grad(");
            print(a, 0, out);
            out.push_str(", ");
            print(b, 0, out);
            out.push(')');
        }
        Node::Lag { arg, by, .. } => {
            out.push_str("lag(");
            print(arg, 0, out);
            out.push_str(&format!(", {by})"));
        }
        Node::FromStart(a) => {
            out.push_str("from_start(");
            print(a, 0, out);
            out.push(')');
        }
        Node::Slope { arg, window, .. } => {
            out.push_str("d/dt(");
            print(arg, 0, out);
            out.push_str(&format!(")@{window}"));
        }
    }
    if paren {
        out.push(')');
    }
}

/// Structural equality, ignoring the character positions kept for error messages.
fn same(a: &Node, b: &Node) -> bool {
    match (a, b) {
        (Node::Number(x), Node::Number(y)) => x.to_bits() == y.to_bits(),
        (Node::Signal { name: x, .. }, Node::Signal { name: y, .. }) => x == y,
        (Node::Neg(x), Node::Neg(y)) | (Node::FromStart(x), Node::FromStart(y)) => same(x, y),
        (Node::Binary(o, a1, b1), Node::Binary(p, a2, b2)) => {
            o == p && same(a1, a2) && same(b1, b2)
        }
        (Node::Grad(a1, b1), Node::Grad(a2, b2)) => same(a1, a2) && same(b1, b2),
        (Node::Pow(x, p), Node::Pow(y, q)) => p.to_bits() == q.to_bits() && same(x, y),
        (Node::Mean(x), Node::Mean(y)) => {
            x.len() == y.len() && x.iter().zip(y).all(|(a, b)| same(a, b))
        }
        (Node::Lag { arg: x, by: p, .. }, Node::Lag { arg: y, by: q, .. }) => p == q && same(x, y),
        (
            Node::Slope {
                arg: x, window: p, ..
            },
            Node::Slope {
                arg: y, window: q, ..
            },
        ) => p == q && same(x, y),
        _ => false,
    }
}

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(expr) = FeatureExpr::parse(text) else {
        return;
    };
    let _ = expr.signals();
    let shown = expr.to_string();
    match FeatureExpr::parse(&shown) {
        Ok(again) => assert_eq!(again, expr, "Display round trip of {text:?}"),
        Err(e) => panic!("{text:?} parsed, its Display {shown:?} does not: {e}"),
    }
    let mut printed = String::new();
    print(expr.root(), 0, &mut printed);
    match FeatureExpr::parse(&printed) {
        Ok(again) => assert!(
            same(again.root(), expr.root()),
            "{text:?} printed as {printed:?} parses to another AST:\n{:?}\nvs\n{:?}",
            again.root(),
            expr.root()
        ),
        Err(e) => panic!("{text:?} parsed, its AST printed as {printed:?} does not: {e}"),
    }
});
