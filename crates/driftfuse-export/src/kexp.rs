//! The kernel's exponential (`driftfuse_models::kexp::kernel_exp`) written out in C and in
//! Rust from the same constants, so that an exported SVR computes driftfuse's bits on any C
//! library (libm's `exp` differs between them).

use driftfuse_models::kexp::{LN2_HI, LN2_LO, LOWEST, ROUND_MAGIC, TAYLOR};

use crate::lower::{Body, ModelIr};
use crate::num::{c_hex, rust_lit};

const DOC: &str = "exp(x) for x <= 0 as driftfuse computes it (driftfuse_models::kexp): x = k ln2 + r by\n   rounding with 1.5 * 2^52, exp(r) by its degree-11 Taylor polynomial, times 2^k by the\n   exponent bits; within 1e-13 of exp() and the same bits on every C library";

/// Whether any function of the model is an SVR (and needs the helper).
pub(crate) fn needed(ir: &ModelIr) -> bool {
    ir.funcs.iter().any(|f| matches!(f.body, Body::Svr(_)))
}

/// `template` with the constants written by `lit` (`@COEF@`, `@NC@`, `@LOWEST@`, `@LOG2E@`,
/// `@MAGIC@`, `@MAGIC_BITS@`, `@HI@`, `@LO@`): the one place both languages take them from.
fn render(template: &str, lit: fn(f64) -> String) -> String {
    let coef: Vec<String> = TAYLOR.iter().map(|&c| lit(c)).collect();
    template
        .replace("@COEF@", &coef.join(", "))
        .replace("@NC@", &TAYLOR.len().to_string())
        .replace("@LOWEST@", &lit(LOWEST))
        .replace("@LOG2E@", &lit(std::f64::consts::LOG2_E))
        .replace("@MAGIC_BITS@", &ROUND_MAGIC.to_bits().to_string())
        .replace("@MAGIC@", &lit(ROUND_MAGIC))
        .replace("@HI@", &lit(LN2_HI))
        .replace("@LO@", &lit(LN2_LO))
}

/// The C helper `df_{id}_kexp` (needs `<stdint.h>` and `<string.h>`).
pub(crate) fn c_helper(id: &str) -> String {
    let body = render(
        "static double df_@ID@_kexp(double x)
{
    static const double c[@NC@] = {@COEF@};
    double t, k, r, p, scale;
    uint64_t bits;
    int i;
    if (x < @LOWEST@)
        x = @LOWEST@;
    t = x * @LOG2E@ + @MAGIC@;
    k = t - @MAGIC@;
    r = (x - k * @HI@) - k * @LO@;
    p = c[0];
    for (i = 1; i < @NC@; i++)
        p = p * r + c[i];
    memcpy(&bits, &t, sizeof bits);
    bits = (bits - UINT64_C(@MAGIC_BITS@) + 1023u) << 52;
    memcpy(&scale, &bits, sizeof scale);
    return p * scale;
}

",
        c_hex,
    );
    format!(
        "/* {} */\n{}",
        DOC.replace('\n', "\n *"),
        body.replace("@ID@", id)
    )
}

/// The Rust helper `kexp`.
pub(crate) fn rust_helper() -> String {
    let body = render(
        "fn kexp(x: f64) -> f64 {
    const C: [f64; @NC@] = [@COEF@];
    let x = if x < @LOWEST@ { @LOWEST@ } else { x };
    let t = x * @LOG2E@ + @MAGIC@;
    let k = t - @MAGIC@;
    let r = (x - k * @HI@) - k * @LO@;
    let mut p = C[0];
    for c in &C[1..] {
        p = p * r + c;
    }
    let bits = t.to_bits().wrapping_sub(@MAGIC_BITS@).wrapping_add(1023) << 52;
    p * f64::from_bits(bits)
}

",
        rust_lit,
    );
    format!("/// {}\n{}", DOC.replace("\n   ", " "), body)
}
