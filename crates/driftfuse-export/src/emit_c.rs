//! The C99 emitter.

use std::fmt::Write as _;

use crate::lower::{op_char, Body, Combine, FeatureDag, Func, Member, ModelIr, Svr, Term};
use crate::num::{approx, c_hex, rust_lit};
use crate::Header;
use driftfuse_features::GraphNode;

/// Powers up to this are written as inline multiplications; higher ones call a helper loop.
const INLINE_POWER: u32 = 16;

/// `base^p` (p ≥ 1) by repeated squaring, in the order `powi` multiplies.
pub(crate) fn powi_expr(base: &str, p: u32) -> String {
    debug_assert!(p >= 1);
    let mut res: Option<String> = None;
    let mut cur = base.to_string();
    let mut p = p;
    loop {
        if p & 1 == 1 {
            res = Some(match res {
                None => cur.clone(),
                Some(r) => format!("({r} * {cur})"),
            });
        }
        p >>= 1;
        if p == 0 {
            break;
        }
        cur = format!("({cur} * {cur})");
    }
    res.expect("p >= 1")
}

fn param(n: usize) -> String {
    if n == 0 {
        "const double *x".into()
    } else {
        format!("const double x[{n}]")
    }
}

fn c_string(s: &str) -> String {
    let mut out = String::from("\"");
    for c in s.chars() {
        match c {
            '"' => out.push_str("\\\""),
            '\\' => out.push_str("\\\\"),
            c if c.is_ascii() && !c.is_ascii_control() => out.push(c),
            c => {
                let mut b = [0u8; 4];
                for byte in c.encode_utf8(&mut b).bytes() {
                    let _ = write!(out, "\\{byte:03o}");
                }
            }
        }
    }
    out.push('"');
    out
}

fn table(out: &mut String, decl: &str, values: &[f64], per_line: usize) {
    let _ = writeln!(out, "{decl} = {{");
    for chunk in values.chunks(per_line.max(1)) {
        let items: Vec<String> = chunk.iter().map(|&v| c_hex(v)).collect();
        let _ = writeln!(out, "    {},", items.join(", "));
    }
    out.push_str("};\n");
}

struct C<'a> {
    id: &'a str,
    out: String,
}

impl C<'_> {
    fn fname(&self, i: usize) -> String {
        format!("df_{}_f{i}", self.id)
    }

    fn func(&mut self, ir: &ModelIr, i: usize) {
        let f: &Func = &ir.funcs[i];
        let name = self.fname(i);
        let n = f.inputs.len();
        let _ = writeln!(self.out, "/* {}: {} */", f.path, f.summary);
        if !f.inputs.is_empty() {
            let cols: Vec<String> = f
                .inputs
                .iter()
                .enumerate()
                .map(|(j, s)| format!("x[{j}] {s}"))
                .collect();
            let _ = writeln!(self.out, "/* inputs: {} */", cols.join(", "));
        }
        match &f.body {
            Body::Poly(terms) => self.poly(&name, n, terms),
            Body::Svr(s) => self.svr(&name, n, s),
            Body::Fusion { members, combine } => self.fusion(&name, n, members, combine),
        }
    }

    /// A `poly_ls` function: the terms summed in driftfuse's order.
    fn poly(&mut self, name: &str, n: usize, terms: &[Term]) {
        let _ = writeln!(self.out, "static double {name}({})\n{{", param(n));
        if terms.iter().all(|t| t.factors.is_empty()) {
            self.out.push_str("    (void)x;\n");
        }
        // driftfuse: Σ_k c_k · Π_f x_f^p_f, the product folded from 1.0 and the sum an
        // iterator sum (which starts from -0.0).
        self.out.push_str("    double s = -0.0;\n");
        for t in terms {
            let line = term_statement(t, c_hex);
            let _ = writeln!(self.out, "    {line} /* {} : {} */", t.text, approx(t.coef));
        }
        self.out.push_str("    return s;\n}\n\n");
    }

    /// An `svr` function: the standardizer, the support vectors and dual coefficients as
    /// tables, the kernel sum in order.
    fn svr(&mut self, name: &str, n: usize, s: &Svr) {
        let (mean, std, sv, dual) = (&s.mean, &s.std, &s.sv, &s.dual);
        let (neg_gamma, bias) = (s.neg_gamma, s.bias);
        let d = mean.len();
        if sv.is_empty() || d == 0 {
            let _ = writeln!(
                self.out,
                "static double {name}({})\n{{\n    (void)x;\n    return {}; /* no support vectors: the bias */\n}}\n",
                param(n),
                c_hex(bias)
            );
            return;
        }
        let nsv = sv.len();
        table(
            &mut self.out,
            &format!("static const double {name}_mean[{d}]"),
            mean,
            4,
        );
        table(
            &mut self.out,
            &format!("static const double {name}_std[{d}]"),
            std,
            4,
        );
        let _ = writeln!(self.out, "static const double {name}_sv[{nsv}][{d}] = {{");
        for v in sv {
            let items: Vec<String> = v.iter().map(|&x| c_hex(x)).collect();
            let _ = writeln!(self.out, "    {{{}}},", items.join(", "));
        }
        self.out.push_str("};\n");
        table(
            &mut self.out,
            &format!("static const double {name}_dual[{nsv}]"),
            dual,
            4,
        );
        let _ = write!(
            self.out,
            "static double {name}({p})
{{
    double z[{d}];
    double s = 0.0;
    int i, j;
    /* standardize as in training: z = (x - mean) / std */
    for (j = 0; j < {d}; j++)
        z[j] = (x[j] - {name}_mean[j]) / {name}_std[j];
    /* s = sum_i dual_i * exp(-gamma * |z - sv_i|^2), summed in order */
    for (i = 0; i < {nsv}; i++) {{
        double d2 = 0.0;
        for (j = 0; j < {d}; j++) {{
            double t = z[j] - {name}_sv[i][j];
            d2 += t * t;
        }}
        s += {name}_dual[i] * df_{id}_kexp({ng} * d2); /* -gamma = {nga} */
    }}
    return s + {b}; /* bias {ba} */
}}

",
            p = param(n),
            ng = c_hex(neg_gamma),
            nga = approx(neg_gamma),
            b = c_hex(bias),
            ba = approx(bias),
            id = self.id,
        );
    }

    /// A fusion: each member on its columns, then the weights, the gate or the stacker.
    fn fusion(&mut self, name: &str, n: usize, members: &[Member], combine: &Combine) {
        let widest = members.iter().map(|m| m.cols.len()).max().unwrap_or(0);
        let _ = writeln!(self.out, "static double {name}({})\n{{", param(n));
        if widest > 0 {
            let _ = writeln!(self.out, "    double xm[{widest}];");
        }
        let _ = writeln!(self.out, "    double p[{}];", members.len());
        if matches!(combine, Combine::Weights(_) | Combine::Gated { .. }) {
            self.out.push_str("    double s = 0.0;\n");
        }
        if members.iter().all(|m| m.cols.is_empty()) {
            self.out.push_str("    (void)x;\n");
        }
        for (k, m) in members.iter().enumerate() {
            let _ = writeln!(self.out, "    /* member {k}: {} */", m.name);
            for (j, c) in m.cols.iter().enumerate() {
                let _ = writeln!(self.out, "    xm[{j}] = x[{c}];");
            }
            let arg = if m.cols.is_empty() { "0" } else { "xm" };
            let _ = writeln!(self.out, "    p[{k}] = {}({arg});", self.fname(m.func));
        }
        match combine {
            Combine::Weights(w) => {
                self.out.push_str(
                    "    /* weighted sum in the order of ndarray's dot (8 partial sums from 8 members on) */\n",
                );
                for line in dot_lines(w, c_hex, "double ") {
                    let _ = writeln!(self.out, "    {line}");
                }
                for (m, &wk) in members.iter().zip(w) {
                    let _ = writeln!(self.out, "    /* weight of {}: {} */", m.name, approx(wk));
                }
                self.out.push_str("    return s;\n");
            }
            Combine::Stacker(s) => {
                let _ = writeln!(
                    self.out,
                    "    /* stacker over the member outputs */\n    return {}(p);",
                    self.fname(*s)
                );
            }
            Combine::Gated {
                weights,
                halve_at,
                ranges,
            } => {
                for line in gate_lines(weights, *halve_at, ranges, Lang::C) {
                    let _ = writeln!(self.out, "    {line}");
                }
            }
        }
        self.out.push_str("}\n\n");
    }
}

/// `s += c * x[a]^p * x[b]^q ...;` for one `poly_ls` term: the factors' product folded left
/// from the first (driftfuse's order), `lit` writing the coefficient in the target language.
pub(crate) fn term_statement(t: &Term, lit: impl Fn(f64) -> String) -> String {
    let value = t
        .factors
        .iter()
        .map(|&(c, p)| powi_expr(&format!("x[{c}]"), p))
        .reduce(|acc, f| format!("({acc} * {f})"));
    match value {
        None => format!("s += {};", lit(t.coef)),
        Some(v) => format!("s += {} * {v};", lit(t.coef)),
    }
}

/// Statements of `s = Σ p[k] * w[k]` in ndarray's `unrolled_dot` order: 8 partial sums over
/// whole blocks of 8, combined as `(p0+p4), (p1+p5), (p2+p6), (p3+p7)`, then the rest in
/// order. `s` is declared (0.0) by the caller. `decl` is the declaration prefix (`double `,
/// `let mut `).
pub(crate) fn dot_lines(w: &[f64], lit: impl Fn(f64) -> String, decl: &str) -> Vec<String> {
    let m = w.len();
    let blocks = m / 8;
    let mut lines = Vec::new();
    if blocks > 0 {
        for q in 0..8 {
            lines.push(format!("{decl}q{q} = 0.0;"));
        }
        for b in 0..blocks {
            for q in 0..8 {
                let k = 8 * b + q;
                lines.push(format!("q{q} = q{q} + p[{k}] * {};", lit(w[k])));
            }
        }
        for (a, b) in [(0, 4), (1, 5), (2, 6), (3, 7)] {
            lines.push(format!("s = s + (q{a} + q{b});"));
        }
    }
    for (k, &wk) in w.iter().enumerate().skip(8 * blocks) {
        lines.push(format!("s = s + p[{k}] * {};", lit(wk)));
    }
    lines
}

/// The language a statement list is written in.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Lang {
    C,
    Rust,
}

/// Statements of a gated weighted sum (`lower::Combine::Gated`), operation for operation as
/// `driftfuse_models::gate::gated_sum` and `excess` compute it: each member's excess
/// over its ranges, its gated weight, the running numerator and denominator, and the fixed sum
/// where the denominator is not positive. Reads `x` (the fusion's inputs) and `p` (member
/// outputs); `s` is declared (0.0) by the caller; ends by returning the result.
pub(crate) fn gate_lines(
    weights: &[f64],
    halve_at: f64,
    ranges: &[Vec<(usize, f64, f64)>],
    lang: Lang,
) -> Vec<String> {
    let lit = |v: f64| match lang {
        Lang::C => format!("({})", c_hex(v)),
        Lang::Rust => format!("({})", rust_lit(v)),
    };
    let f64_decl = match lang {
        Lang::C => "double ",
        Lang::Rust => "let mut ",
    };
    let cond = |c: String| match lang {
        Lang::C => format!("({c})"),
        Lang::Rust => c,
    };
    let mut out = vec![match lang {
        Lang::C => "/* extrapolation gate: weight w / (1 + (e / h)^2), e = widest relative distance outside the training ranges */".to_string(),
        Lang::Rust => "// extrapolation gate: weight w / (1 + (e / h)^2), e = widest relative distance outside the training ranges".to_string(),
    }];
    out.push(format!("{f64_decl}num = 0.0;"));
    out.push(format!("{f64_decl}den = 0.0;"));
    let h = lit(halve_at);
    for (k, (w, checks)) in weights.iter().zip(ranges).enumerate() {
        out.push("{".into());
        let mutable = if checks.is_empty() { "" } else { "mut " };
        out.push(match lang {
            Lang::C => "    double e = 0.0, r, v;".into(),
            Lang::Rust => format!("    let {mutable}e = 0.0f64;"),
        });
        for &(c, lo, hi) in checks {
            let (l, u) = (lit(lo), lit(hi));
            let d = match lang {
                Lang::C => "double d",
                Lang::Rust => "let d",
            };
            out.push(format!(
                "    if {} {{ {d} = ({l} - x[{c}]) / ({u} - {l}); if {} {{ e = d; }} }}",
                cond(format!("x[{c}] < {l}")),
                cond("d > e".into())
            ));
            out.push(format!(
                "    else if {} {{ {d} = (x[{c}] - {u}) / ({u} - {l}); if {} {{ e = d; }} }}",
                cond(format!("x[{c}] > {u}")),
                cond("d > e".into())
            ));
        }
        match lang {
            Lang::C => {
                out.push(format!("    r = e / {h};"));
                out.push(format!("    v = {} * (1.0 / (1.0 + r * r));", lit(*w)));
            }
            Lang::Rust => {
                out.push(format!("    let r = e / {h};"));
                out.push(format!("    let v = {} * (1.0 / (1.0 + r * r));", lit(*w)));
            }
        }
        out.push(format!("    num = num + v * p[{k}];"));
        out.push("    den = den + v;".into());
        out.push("}".into());
    }
    out.push(match lang {
        Lang::C => "if (den > 0.0) return num / den;".into(),
        Lang::Rust => "if den > 0.0 { return num / den; }".into(),
    });
    for (k, w) in weights.iter().enumerate() {
        out.push(format!("s = s + {} * p[{k}];", lit(*w)));
    }
    out.push(match lang {
        Lang::C => "return s;".into(),
        Lang::Rust => "s".into(),
    });
    out
}

fn header_comment(h: &Header) -> String {
    let mut s = String::from("/*\n");
    for line in &h.lines {
        let line = line.replace("*/", "* /");
        if line.is_empty() {
            s.push_str(" *\n");
        } else {
            let _ = writeln!(s, " * {line}");
        }
    }
    s.push_str(" */\n");
    s
}

/// The whole C file.
pub(crate) fn emit(h: &Header, ir: &ModelIr, dag: Option<&FeatureDag>) -> String {
    let id = h.ident.as_str();
    let up = id.to_ascii_uppercase();
    let nf = ir.entry().inputs.len();
    let mut c = C {
        id,
        out: header_comment(h),
    };
    let o = &mut c.out;
    o.push_str("\n/* Exact agreement needs IEEE double arithmetic without contraction into FMA: GCC in\n * -std=c99 mode does not contract; in GNU modes pass -ffp-contract=off. */\n");
    o.push_str("#if defined(__clang__)\n#pragma STDC FP_CONTRACT OFF\n#endif\n\n");
    o.push_str("#include <math.h>\n");
    let svr = crate::kexp::needed(ir);
    if dag.is_some() || svr {
        o.push_str("#include <stdint.h>\n");
    }
    if svr {
        o.push_str("#include <string.h>\n");
    }
    o.push('\n');
    let _ = writeln!(o, "/* ---- interface (copy into a header) ---- */\n");
    let _ = writeln!(o, "#define DRIFTFUSE_{up}_N_FEATURES {nf}");
    let _ = writeln!(
        o,
        "/* Predicted gyro bias, deg/h, from the features x[] listed above. */\ndouble driftfuse_predict_{id}({});",
        if nf == 0 {
            "const double *x".to_string()
        } else {
            format!("const double x[DRIFTFUSE_{up}_N_FEATURES]")
        }
    );
    if let Some(d) = dag {
        state_interface(o, id, &up, d);
    } else if nf > 0 {
        let _ = writeln!(
            o,
            "extern const char *const driftfuse_{id}_feature_names[DRIFTFUSE_{up}_N_FEATURES];\n"
        );
    }
    if nf > 0 {
        let names: Vec<String> = ir.entry().inputs.iter().map(|s| c_string(s)).collect();
        let _ = writeln!(
            o,
            "const char *const driftfuse_{id}_feature_names[DRIFTFUSE_{up}_N_FEATURES] = {{{}}};",
            names.join(", ")
        );
    }
    o.push_str("\n/* ---- model ---- */\n\n");
    if svr {
        o.push_str(&crate::kexp::c_helper(id));
    }
    for i in 0..ir.funcs.len() {
        c.func(ir, i);
    }
    let last = ir.funcs.len() - 1;
    let _ = writeln!(
        c.out,
        "double driftfuse_predict_{id}({})\n{{\n    return {}(x);\n}}",
        if nf == 0 {
            "const double *x".to_string()
        } else {
            format!("const double x[DRIFTFUSE_{up}_N_FEATURES]")
        },
        c.fname(last)
    );
    if let Some(d) = dag {
        emit_state(&mut c.out, id, &up, d);
    }
    c.out
}

/// The derivation's part of the interface: its sizes, the state struct, init, update and step,
/// and the signal names.
fn state_interface(o: &mut String, id: &str, up: &str, d: &FeatureDag) {
    let ns = d.signals.len();
    let _ = writeln!(o, "#define DRIFTFUSE_{up}_N_SIGNALS {ns}");
    let _ = writeln!(o, "#define DRIFTFUSE_{up}_PERIOD_NS {}LL", d.period.as_ns());
    let _ = writeln!(
        o,
        "typedef struct {{\n    int64_t count, sx, sxx;\n    double sy, sxy, y0;\n    int have_y0;\n}} df_{id}_sums;"
    );
    o.push_str("/* Derivation state: one per gyro; initialise with driftfuse_");
    let _ = writeln!(o, "{id}_init. */\ntypedef struct {{");
    o.push_str("    int64_t k; /* grid bins since the first present bin, -1 before it */\n");
    for (i, n) in d.nodes.iter().enumerate() {
        match n {
            GraphNode::Slope { bins: width, .. } => {
                let _ = writeln!(o, "    df_{id}_sums sums{i};\n    double ring{i}[{width}];");
            }
            GraphNode::Lag { bins: m, .. } => {
                let _ = writeln!(o, "    double lag{i}[{m}];");
            }
            GraphNode::FromStart(_) => {
                let _ = writeln!(
                    o,
                    "    double ref{i}; /* first defined value, NaN before */"
                );
            }
            _ => {}
        }
    }
    let _ = writeln!(o, "}} driftfuse_{id}_state;");
    let _ = writeln!(o, "void driftfuse_{id}_init(driftfuse_{id}_state *st);");
    let _ = writeln!(
        o,
        "/* One grid bin: s[] = each signal's bin value (NaN: bin dropped by the gap policy).\n * Returns 1 and fills x[] when every feature is defined, else 0 (warm-up, holes). */\nint driftfuse_{id}_update(driftfuse_{id}_state *st, const double s[DRIFTFUSE_{up}_N_SIGNALS], double x[DRIFTFUSE_{up}_N_FEATURES]);"
    );
    let _ = writeln!(
        o,
        "/* update + predict: returns 1 and sets *bias_dph when defined, else 0. */\nint driftfuse_{id}_step(driftfuse_{id}_state *st, const double s[DRIFTFUSE_{up}_N_SIGNALS], double *bias_dph);"
    );
    let names: Vec<String> = d.signals.iter().map(|s| c_string(s)).collect();
    let _ = writeln!(
        o,
        "extern const char *const driftfuse_{id}_signal_names[DRIFTFUSE_{up}_N_SIGNALS];"
    );
    let _ = writeln!(
        o,
        "extern const char *const driftfuse_{id}_feature_names[DRIFTFUSE_{up}_N_FEATURES];\n"
    );
    let _ = writeln!(
        o,
        "const char *const driftfuse_{id}_signal_names[DRIFTFUSE_{up}_N_SIGNALS] = {{{}}};",
        names.join(", ")
    );
}

/// The feature derivation in C: the helpers its nodes need, the state's init and the per-bin
/// update (with the step that predicts from it).
fn emit_state(o: &mut String, id: &str, up: &str, d: &FeatureDag) {
    emit_helpers(o, id, d);
    emit_init(o, id, d);
    emit_update(o, id, up, d);
}

/// The static helpers the graph's nodes call (powi, slope sums, lag ring, from_start).
fn emit_helpers(o: &mut String, id: &str, d: &FeatureDag) {
    let has_slope = d.nodes.iter().any(|n| matches!(n, GraphNode::Slope { .. }));
    let has_lag = d.nodes.iter().any(|n| matches!(n, GraphNode::Lag { .. }));
    let has_from_start = d.nodes.iter().any(|n| matches!(n, GraphNode::FromStart(_)));
    let big_pow = d
        .nodes
        .iter()
        .any(|n| matches!(n, GraphNode::Powi(_, p) if p.unsigned_abs() > INLINE_POWER));
    o.push_str("\n/* ---- feature derivation ---- */\n\n");
    if big_pow {
        c_powi(o, id);
    }
    if has_slope {
        c_slope(o, id);
    }
    if has_lag {
        c_lag(o, id);
    }
    if has_from_start {
        c_from_start(o, id);
    }
}

/// `df_ID_powi`: x^b by repeated squaring, in the order of Rust's `powi`.
fn c_powi(o: &mut String, id: &str) {
    let _ = writeln!(
        o,
        "/* x^b by repeated squaring, in the order of Rust's powi. */
static double df_{id}_powi(double a, int32_t b)
{{
    uint32_t n = b < 0 ? 0u - (uint32_t)b : (uint32_t)b;
    double r = 1.0;
    for (;;) {{
        if (n & 1u)
            r *= a;
        n >>= 1;
        if (n == 0)
            break;
        a *= a;
    }}
    return b < 0 ? 1.0 / r : r;
}}
"
    );
}

/// `df_ID_sums_add` and `df_ID_slope`: a least-squares slope over a ring of bins, from
/// running sums.
fn c_slope(o: &mut String, id: &str) {
    let _ = writeln!(
        o,
        "static const df_{id}_sums df_{id}_sums0 = {{0, 0, 0, 0.0, 0.0, 0.0, 0}};

static void df_{id}_sums_add(df_{id}_sums *s, int64_t x, double y)
{{
    if (isfinite(y)) {{
        y = y - s->y0;
        s->count += 1;
        s->sx += x;
        s->sxx += x * x;
        s->sy += y;
        s->sxy += (double)x * y;
    }}
}}

/* Causal least-squares slope per second over the last `width` bins, as driftfuse derives it:
 * sums over the finite values (offset by the first finite value y0) slide one bin at a time
 * and are recomputed from scratch whenever the window starts at a multiple of `width`. */
static double df_{id}_slope(df_{id}_sums *s, double *ring, int64_t width, int64_t need,
                        double period_s, int64_t k, double a)
{{
    int64_t slot = k % width, start = k - (width - 1);
    double outgoing = ring[slot];
    if (!s->have_y0 && isfinite(a)) {{
        s->y0 = a;
        s->have_y0 = 1;
    }}
    ring[slot] = a;
    if (start < 0)
        return NAN;
    if (start % width == 0) {{
        int64_t x;
        double y0 = s->y0;
        int have = s->have_y0;
        *s = df_{id}_sums0;
        s->y0 = y0;
        s->have_y0 = have;
        for (x = 0; x < width; x++)
            df_{id}_sums_add(s, x, ring[x]);
    }} else {{
        if (isfinite(outgoing)) {{
            s->count -= 1;
            s->sy -= outgoing - s->y0;
        }}
        s->sxx -= 2 * s->sx - s->count;
        s->sxy -= s->sy;
        s->sx -= s->count;
        df_{id}_sums_add(s, width - 1, a);
    }}
    if (s->count >= need) {{
        double n = (double)s->count;
        int64_t den = s->count * s->sxx - s->sx * s->sx;
        return (n * s->sxy - (double)s->sx * s->sy) / (double)den / period_s;
    }}
    return NAN;
}}
"
    );
}

/// `df_ID_lag`: the value `m` bins back, from a ring.
fn c_lag(o: &mut String, id: &str) {
    let _ = writeln!(
        o,
        "/* The value m bins earlier (NaN for the first m bins). */
static double df_{id}_lag(double *ring, int64_t m, int64_t k, double a)
{{
    int64_t slot = k % m;
    double out = ring[slot];
    ring[slot] = a;
    return k >= m ? out : NAN;
}}
"
    );
}

/// `df_ID_from_start`: the difference from the first defined value.
fn c_from_start(o: &mut String, id: &str) {
    let _ = writeln!(
        o,
        "/* a minus its first defined value (NaN before it). */
static double df_{id}_from_start(double *ref, double a)
{{
    if (isnan(*ref) && isfinite(a))
        *ref = a;
    return a - *ref;
}}
"
    );
}

/// `driftfuse_ID_init`: every ring NaN, every slope's sums empty, `k = -1`.
fn emit_init(o: &mut String, id: &str, d: &FeatureDag) {
    let _ = writeln!(o, "void driftfuse_{id}_init(driftfuse_{id}_state *st)\n{{");
    let rings: Vec<(String, usize)> = d
        .nodes
        .iter()
        .enumerate()
        .filter_map(|(i, n)| match n {
            GraphNode::Slope { bins: width, .. } => Some((format!("ring{i}"), *width)),
            GraphNode::Lag { bins: m, .. } => Some((format!("lag{i}"), *m)),
            _ => None,
        })
        .collect();
    if !rings.is_empty() {
        o.push_str("    int64_t i;\n");
    }
    o.push_str("    st->k = -1;\n");
    for (i, n) in d.nodes.iter().enumerate() {
        match n {
            GraphNode::Slope { .. } => {
                let _ = writeln!(o, "    st->sums{i} = df_{id}_sums0;");
            }
            GraphNode::FromStart(_) => {
                let _ = writeln!(o, "    st->ref{i} = NAN;");
            }
            _ => {}
        }
    }
    for (r, w) in &rings {
        let _ = writeln!(
            o,
            "    for (i = 0; i < {w}; i++)\n        st->{r}[i] = NAN;"
        );
    }
    o.push_str("}\n\n");
}

/// `driftfuse_ID_update` (one node per line, in graph order) and `driftfuse_ID_step`.
fn emit_update(o: &mut String, id: &str, up: &str, d: &FeatureDag) {
    let ns = d.signals.len();
    let _ = writeln!(
        o,
        "int driftfuse_{id}_update(driftfuse_{id}_state *st, const double s[DRIFTFUSE_{up}_N_SIGNALS], double x[DRIFTFUSE_{up}_N_FEATURES])\n{{"
    );
    let vars: Vec<String> = (0..d.nodes.len()).map(|i| format!("v{i}")).collect();
    for chunk in vars.chunks(12) {
        let _ = writeln!(o, "    double {};", chunk.join(", "));
    }
    o.push_str("    int j, hole = 0;\n");
    let _ = writeln!(
        o,
        "    for (j = 0; j < {ns}; j++)\n        if (!isfinite(s[j]))\n            hole = 1; /* a dropped bin: every signal is a hole, as on driftfuse's grid */"
    );
    o.push_str("    if (st->k < 0 && hole)\n        return 0; /* the grid starts at the first present bin */\n    st->k += 1;\n");
    for (i, n) in d.nodes.iter().enumerate() {
        let v = |k: &usize| format!("v{k}");
        let rhs = match n {
            GraphNode::Signal(j) => format!("hole ? NAN : s[{j}]; /* {} */", d.signals[*j]),
            GraphNode::Const(x) => format!("{};", c_hex(*x)),
            GraphNode::Neg(a) => format!("-{};", v(a)),
            GraphNode::Bin(op, a, b) => format!("{} {} {};", v(a), op_char(*op), v(b)),
            GraphNode::Powi(a, p) => {
                let m = p.unsigned_abs();
                if m > INLINE_POWER {
                    format!("df_{id}_powi({}, {p});", v(a))
                } else if m == 0 {
                    "1.0;".into()
                } else if *p < 0 {
                    format!("1.0 / {};", powi_expr(&v(a), m))
                } else {
                    format!("{};", powi_expr(&v(a), m))
                }
            }
            // Refused by `check_exportable` (the emitted C links no `pow`); its meaning here.
            GraphNode::Powf(a, p) => format!("pow({}, {});", v(a), c_hex(*p)),
            GraphNode::Mean(args) => {
                let mut acc = "0.0".to_string();
                for a in args {
                    acc = format!("({acc} + {})", v(a));
                }
                format!("{acc} / {};", c_hex(args.len() as f64))
            }
            GraphNode::Lag { arg, bins: m } => format!("df_{id}_lag(st->lag{i}, {m}, st->k, {});", v(arg)),
            GraphNode::FromStart(a) => format!("df_{id}_from_start(&st->ref{i}, {});", v(a)),
            GraphNode::Slope { arg, bins: width } => format!(
                "df_{id}_slope(&st->sums{i}, st->ring{i}, {width}, {}, {}, st->k, {}); /* period {} */",
                d.slope_need(*width),
                c_hex(d.period_s),
                v(arg),
                d.period
            ),
        };
        let _ = writeln!(o, "    v{i} = {rhs}");
    }
    for (j, out) in d.outputs.iter().enumerate() {
        let _ = writeln!(o, "    x[{j}] = v{out};");
    }
    let nf = d.outputs.len();
    let _ = writeln!(
        o,
        "    if (hole)\n        return 0;\n    for (j = 0; j < {nf}; j++)\n        if (!isfinite(x[j]))\n            return 0;\n    return 1;\n}}\n"
    );
    let _ = writeln!(
        o,
        "int driftfuse_{id}_step(driftfuse_{id}_state *st, const double s[DRIFTFUSE_{up}_N_SIGNALS], double *bias_dph)
{{
    double x[DRIFTFUSE_{up}_N_FEATURES];
    if (!driftfuse_{id}_update(st, s, x))
        return 0;
    *bias_dph = driftfuse_predict_{id}(x);
    return 1;
}}"
    );
}
