//! The kernel's exponential (`driftfuse_models::kexp::kernel_exp`) written out in C and in
//! Rust from the same constants, so that an exported SVR computes driftfuse's bits on any C
//! library (libm's `exp` differs between them).

use std::fmt::Write as _;

use driftfuse_models::kexp::{LN2_HI, LN2_LO, LOWEST, ROUND_MAGIC, TAYLOR};

use crate::lower::{Body, ModelIr};
use crate::num::{c_hex, rust_lit};

const DOC: &str = "exp(x) for x <= 0 as driftfuse computes it (driftfuse_models::kexp): x = k ln2 + r by\n   rounding with 1.5 * 2^52, exp(r) by its degree-11 Taylor polynomial, times 2^k by the\n   exponent bits; within 1e-13 of exp() and the same bits on every C library";

/// Whether any function of the model is an SVR (and needs the helper).
pub(crate) fn needed(ir: &ModelIr) -> bool {
    ir.funcs.iter().any(|f| matches!(f.body, Body::Svr { .. }))
}

/// The C helper `df_{id}_kexp` (needs `<stdint.h>` and `<string.h>`).
pub(crate) fn c_helper(id: &str) -> String {
    let coef: Vec<String> = TAYLOR.iter().map(|&c| c_hex(c)).collect();
    let mut o = String::new();
    let _ = write!(
        o,
        "/* {doc} */
static double df_{id}_kexp(double x)
{{
    static const double c[{nc}] = {{{coef}}};
    double t, k, r, p, scale;
    uint64_t bits;
    int i;
    if (x < {lowest})
        x = {lowest};
    t = x * {log2e} + {magic};
    k = t - {magic};
    r = (x - k * {hi}) - k * {lo};
    p = c[0];
    for (i = 1; i < {nc}; i++)
        p = p * r + c[i];
    memcpy(&bits, &t, sizeof bits);
    bits = (bits - UINT64_C({magic_bits}) + 1023u) << 52;
    memcpy(&scale, &bits, sizeof scale);
    return p * scale;
}}

",
        doc = DOC.replace('\n', "\n *"),
        nc = TAYLOR.len(),
        coef = coef.join(", "),
        lowest = c_hex(LOWEST),
        log2e = c_hex(std::f64::consts::LOG2_E),
        magic = c_hex(ROUND_MAGIC),
        magic_bits = ROUND_MAGIC.to_bits(),
        hi = c_hex(LN2_HI),
        lo = c_hex(LN2_LO),
    );
    o
}

/// The Rust helper `kexp`.
pub(crate) fn rust_helper() -> String {
    let coef: Vec<String> = TAYLOR.iter().map(|&c| rust_lit(c)).collect();
    let mut o = String::new();
    let _ = write!(
        o,
        "/// {doc}
fn kexp(x: f64) -> f64 {{
    const C: [f64; {nc}] = [{coef}];
    let x = if x < {lowest} {{ {lowest} }} else {{ x }};
    let t = x * {log2e} + {magic};
    let k = t - {magic};
    let r = (x - k * {hi}) - k * {lo};
    let mut p = C[0];
    for c in &C[1..] {{
        p = p * r + c;
    }}
    let bits = t.to_bits().wrapping_sub({magic_bits}).wrapping_add(1023) << 52;
    p * f64::from_bits(bits)
}}

",
        doc = DOC.replace("\n   ", " "),
        nc = TAYLOR.len(),
        coef = coef.join(", "),
        lowest = rust_lit(LOWEST),
        log2e = rust_lit(std::f64::consts::LOG2_E),
        magic = rust_lit(ROUND_MAGIC),
        magic_bits = ROUND_MAGIC.to_bits(),
        hi = rust_lit(LN2_HI),
        lo = rust_lit(LN2_LO),
    );
    o
}
