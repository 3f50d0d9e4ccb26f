//! The Rust emitter: one module file, `core` only (no crates, no allocation).

use std::fmt::Write as _;

use crate::emit_c::{dot_lines, gate_lines, term_statement, Lang};
use crate::lower::{op_char, Body, Combine, FeatureDag, Member, ModelIr, Svr, Term};
use crate::num::{approx, rust_lit};
use crate::Header;
use driftfuse_features::GraphNode;

fn list(out: &mut String, decl: &str, values: &[f64], per_line: usize) {
    let _ = writeln!(out, "{decl} = [");
    for chunk in values.chunks(per_line.max(1)) {
        let items: Vec<String> = chunk.iter().map(|&v| rust_lit(v)).collect();
        let _ = writeln!(out, "    {},", items.join(", "));
    }
    out.push_str("];\n");
}

fn func(out: &mut String, ir: &ModelIr, i: usize) {
    let f = &ir.funcs[i];
    let n = f.inputs.len();
    let name = format!("f{i}");
    let _ = writeln!(out, "// {}: {}", f.path, f.summary);
    if !f.inputs.is_empty() {
        let cols: Vec<String> = f
            .inputs
            .iter()
            .enumerate()
            .map(|(j, s)| format!("x[{j}] {s}"))
            .collect();
        let _ = writeln!(out, "// inputs: {}", cols.join(", "));
    }
    match &f.body {
        Body::Poly(terms) => poly_fn(out, &name, n, terms),
        Body::Svr(s) => svr_fn(out, &name, n, s),
        Body::Fusion { members, combine } => fusion_fn(out, &name, n, members, combine),
    }
}

/// A polynomial: Σ_k c_k · Π_f x_f^p_f.
fn poly_fn(out: &mut String, name: &str, n: usize, terms: &[Term]) {
    let used = terms.iter().any(|t| !t.factors.is_empty());
    let x = if used { "x" } else { "_x" };
    let _ = writeln!(out, "fn {name}({x}: &[f64; {n}]) -> f64 {{");
    // driftfuse: Σ_k c_k · Π_f x_f^p_f, the product folded from 1.0 and the sum an
    // iterator sum (which starts from -0.0).
    out.push_str("    let mut s: f64 = -0.0;\n");
    for t in terms {
        let _ = writeln!(out, "    {} // {}", term_statement(t, rust_lit), t.text);
    }
    out.push_str("    s\n}\n\n");
}

/// An SVR: its tables as statics, then standardization and the kernel sum in order.
fn svr_fn(out: &mut String, name: &str, n: usize, s: &Svr) {
    let (mean, std, sv, dual) = (&s.mean, &s.std, &s.sv, &s.dual);
    let (neg_gamma, bias) = (s.neg_gamma, s.bias);
    let d = mean.len();
    let up = name.to_ascii_uppercase();
    if sv.is_empty() || d == 0 {
        let _ = writeln!(
            out,
            "fn {name}(_x: &[f64; {n}]) -> f64 {{\n    {} // no support vectors: the bias\n}}\n",
            rust_lit(bias)
        );
        return;
    }
    let nsv = sv.len();
    list(out, &format!("static {up}_MEAN: [f64; {d}]"), mean, 4);
    list(out, &format!("static {up}_STD: [f64; {d}]"), std, 4);
    let _ = writeln!(out, "static {up}_SV: [[f64; {d}]; {nsv}] = [");
    for v in sv {
        let items: Vec<String> = v.iter().map(|&x| rust_lit(x)).collect();
        let _ = writeln!(out, "    [{}],", items.join(", "));
    }
    out.push_str("];\n");
    list(out, &format!("static {up}_DUAL: [f64; {nsv}]"), dual, 4);
    let _ = write!(
        out,
        "fn {name}(x: &[f64; {n}]) -> f64 {{
    // standardize as in training: z = (x - mean) / std
    let mut z = [0.0f64; {d}];
    for j in 0..{d} {{
        z[j] = (x[j] - {up}_MEAN[j]) / {up}_STD[j];
    }}
    // s = sum_i dual_i * exp(-gamma * |z - sv_i|^2), summed in order
    let mut s = 0.0f64;
    for i in 0..{nsv} {{
        let sv = &{up}_SV[i];
        let mut d2 = 0.0f64;
        for j in 0..{d} {{
            let t = z[j] - sv[j];
            d2 += t * t;
        }}
        s += {up}_DUAL[i] * kexp({ng} * d2); // -gamma = {nga}
    }}
    s + {b} // bias {ba}
}}

",
        ng = rust_lit(neg_gamma),
        nga = approx(neg_gamma),
        b = rust_lit(bias),
        ba = approx(bias),
    );
}

/// A fusion: every member's output, then the weighted sum, the stacker or the gate.
fn fusion_fn(out: &mut String, name: &str, n: usize, members: &[Member], combine: &Combine) {
    let used = members.iter().any(|m| !m.cols.is_empty());
    let x = if used { "x" } else { "_x" };
    let _ = writeln!(out, "fn {name}({x}: &[f64; {n}]) -> f64 {{");
    out.push_str("    let p = [\n");
    for m in members {
        let args: Vec<String> = m.cols.iter().map(|c| format!("x[{c}]")).collect();
        let _ = writeln!(
            out,
            "        f{}(&[{}]), // {}",
            m.func,
            args.join(", "),
            m.name
        );
    }
    out.push_str("    ];\n");
    match combine {
        Combine::Weights(w) => {
            out.push_str(
                "    // weighted sum in the order of ndarray's dot (8 partial sums from 8 members on)\n    let mut s = 0.0f64;\n",
            );
            for line in dot_lines(w, rust_lit, "let mut ") {
                let _ = writeln!(out, "    {line}");
            }
            for (m, &wk) in members.iter().zip(w) {
                let _ = writeln!(out, "    // weight of {}: {}", m.name, approx(wk));
            }
            out.push_str("    s\n");
        }
        Combine::Stacker(s) => {
            let _ = writeln!(out, "    // stacker over the member outputs\n    f{s}(&p)");
        }
        Combine::Gated {
            weights,
            halve_at,
            ranges,
        } => {
            out.push_str("    let mut s = 0.0f64;\n");
            for line in gate_lines(weights, *halve_at, ranges, Lang::Rust) {
                let _ = writeln!(out, "    {line}");
            }
        }
    }
    out.push_str("}\n\n");
}

/// The whole Rust module.
pub(crate) fn emit(h: &Header, ir: &ModelIr, dag: Option<&FeatureDag>) -> String {
    let mut o = String::new();
    for line in &h.lines {
        if line.is_empty() {
            o.push_str("//!\n");
        } else {
            let _ = writeln!(o, "//! {line}");
        }
    }
    o.push_str("#![allow(dead_code, unused_parens, clippy::all, clippy::pedantic)]\n\n");
    let nf = ir.entry().inputs.len();
    let _ = writeln!(
        o,
        "/// Features the model reads, in the order of `predict`'s argument."
    );
    let _ = writeln!(o, "pub const N_FEATURES: usize = {nf};");
    let names: Vec<String> = ir.entry().inputs.iter().map(|s| format!("{s:?}")).collect();
    let _ = writeln!(
        o,
        "/// Their names (driftfuse feature expressions).\npub const FEATURE_NAMES: [&str; N_FEATURES] = [{}];",
        names.join(", ")
    );
    let _ = writeln!(
        o,
        "/// SHA-256 of the model artifact's compact JSON.\npub const MODEL_SHA256: &str = {:?};",
        h.sha256
    );
    o.push('\n');
    let last = ir.funcs.len() - 1;
    let _ = writeln!(
        o,
        "/// Predicted gyro bias, deg/h, from the features `x` (see [`FEATURE_NAMES`]).\npub fn predict(x: &[f64; N_FEATURES]) -> f64 {{\n    f{last}(x)\n}}\n"
    );
    if crate::kexp::needed(ir) {
        o.push_str(&crate::kexp::rust_helper());
    }
    for i in 0..ir.funcs.len() {
        func(&mut o, ir, i);
    }
    if let Some(d) = dag {
        emit_state(&mut o, d);
    }
    o
}

/// The feature derivation in Rust: constants and helpers, the `FeatureState` struct with its
/// `new`, and its per-bin `update` and `step`.
fn emit_state(o: &mut String, d: &FeatureDag) {
    emit_helpers(o, d);
    emit_state_new(o, d);
    emit_update(o, d);
}

/// `N_SIGNALS`, `SIGNAL_NAMES`, `PERIOD_NS` and the helpers the graph's nodes call.
fn emit_helpers(o: &mut String, d: &FeatureDag) {
    let has_slope = d.nodes.iter().any(|n| matches!(n, GraphNode::Slope { .. }));
    let has_lag = d.nodes.iter().any(|n| matches!(n, GraphNode::Lag { .. }));
    let ns = d.signals.len();
    let names: Vec<String> = d.signals.iter().map(|s| format!("{s:?}")).collect();
    let _ = writeln!(
        o,
        "/// Input signals of [`FeatureState::update`], in order.\npub const N_SIGNALS: usize = {ns};\n/// Their names (the pipeline's signal names).\npub const SIGNAL_NAMES: [&str; N_SIGNALS] = [{}];\n/// Grid period, ns: call [`FeatureState::update`] once per period.\npub const PERIOD_NS: i64 = {};\n",
        names.join(", "),
        d.period.as_ns()
    );
    if has_slope {
        rust_slope(o);
    }
    if d.nodes.iter().any(|n| matches!(n, GraphNode::FromStart(_))) {
        rust_from_start(o);
    }
    if has_lag {
        rust_lag(o);
    }
}

/// `Sums` and `slope`: a least-squares slope over a ring of bins, from running sums.
fn rust_slope(o: &mut String) {
    o.push_str(
        "#[derive(Clone, Copy, Debug)]
struct Sums {
    count: i64,
    sx: i64,
    sxx: i128,
    sy: f64,
    sxy: f64,
    y0: f64,
    have_y0: bool,
}

const SUMS0: Sums = Sums { count: 0, sx: 0, sxx: 0, sy: 0.0, sxy: 0.0, y0: 0.0, have_y0: false };

fn sums_add(s: &mut Sums, x: i64, y: f64) {
    if y.is_finite() {
        let y = y - s.y0;
        s.count += 1;
        s.sx += x;
        s.sxx += i128::from(x) * i128::from(x);
        s.sy += y;
        s.sxy += x as f64 * y;
    }
}

/// Causal least-squares slope per second over the last `ring.len()` bins, as driftfuse derives
/// it: sums over the finite values (offset by the first finite value y0) slide one bin at a time
/// and are recomputed from scratch whenever the window starts at a multiple of the width.
fn slope(s: &mut Sums, ring: &mut [f64], need: i64, period_s: f64, k: i64, a: f64) -> f64 {
    let width = ring.len() as i64;
    let slot = (k % width) as usize;
    let start = k - (width - 1);
    let outgoing = ring[slot];
    if !s.have_y0 && a.is_finite() {
        s.y0 = a;
        s.have_y0 = true;
    }
    ring[slot] = a;
    if start < 0 {
        return f64::NAN;
    }
    if start % width == 0 {
        *s = Sums { y0: s.y0, have_y0: s.have_y0, ..SUMS0 };
        for x in 0..width {
            sums_add(s, x, ring[x as usize]);
        }
    } else {
        if outgoing.is_finite() {
            s.count -= 1;
            s.sy -= outgoing - s.y0;
        }
        s.sxx -= 2 * i128::from(s.sx) - i128::from(s.count);
        s.sxy -= s.sy;
        s.sx -= s.count;
        sums_add(s, width - 1, a);
    }
    if s.count >= need {
        let n = s.count as f64;
        let den = i128::from(s.count) * s.sxx - i128::from(s.sx) * i128::from(s.sx);
        (n * s.sxy - s.sx as f64 * s.sy) / den as f64 / period_s
    } else {
        f64::NAN
    }
}

",
    );
}

/// `from_start`: the difference from the first defined value.
fn rust_from_start(o: &mut String) {
    o.push_str(
        "/// `a` minus its first defined value (NaN before it).
fn from_start(r: &mut f64, a: f64) -> f64 {
    if r.is_nan() && a.is_finite() {
        *r = a;
    }
    a - *r
}

",
    );
}

/// `lag`: the value `ring.len()` bins back, from a ring.
fn rust_lag(o: &mut String) {
    o.push_str(
        "/// The value `ring.len()` bins earlier (NaN for the first bins).
fn lag(ring: &mut [f64], k: i64, a: f64) -> f64 {
    let m = ring.len() as i64;
    let slot = (k % m) as usize;
    let out = ring[slot];
    ring[slot] = a;
    if k >= m {
        out
    } else {
        f64::NAN
    }
}

",
    );
}

/// `struct FeatureState` (a ring per lag and slope, a reference per `from_start`) and `new`.
fn emit_state_new(o: &mut String, d: &FeatureDag) {
    o.push_str("/// The feature derivation's state: one per gyro.\n#[derive(Clone, Debug)]\npub struct FeatureState {\n    /// Grid bins since the first present bin, -1 before it.\n    k: i64,\n");
    for (i, n) in d.nodes.iter().enumerate() {
        match n {
            GraphNode::Slope { bins: width, .. } => {
                let _ = writeln!(o, "    sums{i}: Sums,\n    ring{i}: [f64; {width}],");
            }
            GraphNode::Lag { bins: m, .. } => {
                let _ = writeln!(o, "    lag{i}: [f64; {m}],");
            }
            GraphNode::FromStart(_) => {
                let _ = writeln!(o, "    ref{i}: f64,");
            }
            _ => {}
        }
    }
    o.push_str("}\n\nimpl Default for FeatureState {\n    fn default() -> Self {\n        Self::new()\n    }\n}\n\nimpl FeatureState {\n    /// A fresh state (before the first bin).\n    pub fn new() -> Self {\n        Self {\n            k: -1,\n");
    for (i, n) in d.nodes.iter().enumerate() {
        match n {
            GraphNode::Slope { bins: width, .. } => {
                let _ = writeln!(
                    o,
                    "            sums{i}: SUMS0,\n            ring{i}: [f64::NAN; {width}],"
                );
            }
            GraphNode::Lag { bins: m, .. } => {
                let _ = writeln!(o, "            lag{i}: [f64::NAN; {m}],");
            }
            GraphNode::FromStart(_) => {
                let _ = writeln!(o, "            ref{i}: f64::NAN,");
            }
            _ => {}
        }
    }
    o.push_str("        }\n    }\n\n");
}

/// `FeatureState::update` (one node per line, in graph order) and `step`.
fn emit_update(o: &mut String, d: &FeatureDag) {
    let has_slope = d.nodes.iter().any(|n| matches!(n, GraphNode::Slope { .. }));
    let has_lag = d.nodes.iter().any(|n| matches!(n, GraphNode::Lag { .. }));
    o.push_str("    /// One grid bin: `s` = each signal's bin value (NaN: the bin was dropped by the gap\n    /// policy). Returns the features when every one is defined (not in warm-up or a hole).\n");
    let _ = writeln!(
        o,
        "    pub fn update(&mut self, s: &[f64; N_SIGNALS]) -> Option<[f64; N_FEATURES]> {{"
    );
    o.push_str("        // A dropped bin is a hole for every signal, as on driftfuse's grid.\n        let hole = s.iter().any(|v| !v.is_finite());\n        if self.k < 0 && hole {\n            return None; // the grid starts at the first present bin\n        }\n        self.k += 1;\n");
    if has_slope || has_lag {
        o.push_str("        let k = self.k;\n");
    }
    for (i, n) in d.nodes.iter().enumerate() {
        let v = |k: &usize| format!("v{k}");
        let rhs = match n {
            GraphNode::Signal(j) => format!(
                "if hole {{ f64::NAN }} else {{ s[{j}] }}; // {}",
                d.signals[*j]
            ),
            GraphNode::Const(x) => format!("{}f64;", rust_lit(*x)),
            GraphNode::Neg(a) => format!("-{};", v(a)),
            GraphNode::Bin(op, a, b) => format!("{} {} {};", v(a), op_char(*op), v(b)),
            GraphNode::Powi(a, p) => format!("{}.powi({p});", v(a)),
            // Refused by `check_exportable`; its meaning here.
            GraphNode::Powf(a, p) => format!("{}.powf({});", v(a), rust_lit(*p)),
            GraphNode::Mean(args) => {
                let mut acc = "0.0f64".to_string();
                for a in args {
                    acc = format!("({acc} + {})", v(a));
                }
                format!("{acc} / {};", rust_lit(args.len() as f64))
            }
            GraphNode::Lag { arg, .. } => format!("lag(&mut self.lag{i}, k, {});", v(arg)),
            GraphNode::FromStart(a) => format!("from_start(&mut self.ref{i}, {});", v(a)),
            GraphNode::Slope { arg, bins } => format!(
                "slope(&mut self.sums{i}, &mut self.ring{i}, {}, {}, k, {}); // period {}",
                d.slope_need(*bins),
                rust_lit(d.period_s),
                v(arg),
                d.period
            ),
        };
        let _ = writeln!(o, "        let v{i}: f64 = {rhs}");
    }
    let outs: Vec<String> = d.outputs.iter().map(|k| format!("v{k}")).collect();
    let _ = writeln!(o, "        let x = [{}];", outs.join(", "));
    o.push_str("        if hole || x.iter().any(|v| !v.is_finite()) {\n            return None;\n        }\n        Some(x)\n    }\n\n");
    o.push_str("    /// [`Self::update`] then [`predict`]: the bias, deg/h, when defined.\n    pub fn step(&mut self, s: &[f64; N_SIGNALS]) -> Option<f64> {\n        self.update(s).map(|x| predict(&x))\n    }\n}\n");
}
