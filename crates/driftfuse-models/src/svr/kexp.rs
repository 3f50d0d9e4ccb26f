//! The exponential of the Gaussian kernel, `exp(x)` for `x <= 0`, as this crate computes it
//! in training, in prediction and in the search's validation, and as the C and Rust exports
//! write it out (driftfuse-export emits [`kernel_exp`] from these constants).
//!
//! Why not libm's `exp`: the kernel's exponential is most of the cost of fitting and of
//! predicting, and a scalar libm call per (row, support vector) does not vectorize; libm's
//! bits also differ between C libraries, so an export only matched driftfuse on the same libm.
//! This one is a handful of IEEE additions and multiplications without a branch: it
//! vectorizes, and every CPU and compiler (without FMA contraction) computes the same bits.
//!
//! Method: `x = k ln2 + r` with `k` the nearest integer to `x / ln2` (by adding and
//! subtracting [`ROUND_MAGIC`]) and `|r| <= ln2 / 2` by Cody and Waite's two-part ln2
//! ([`LN2_HI`] exact in `k LN2_HI` for `|k| < 2^20`, [`LN2_LO`]); `exp(r)` by its Taylor
//! polynomial of degree 11 ([`TAYLOR`], Horner order), whose truncation error is below
//! 7e-15 relative on that interval; times `2^k` through the exponent bits. Arguments below
//! [`LOWEST`] are raised to it (`exp(-700)` is about 1e-304, far below anything a kernel sum
//! can see). Measured against glibc's `exp` on 200 000 points of `[-700, 0]`: within 1e-13
//! relative (unit test). A NaN argument gives NaN.

/// `1.5 * 2^52`: adding it to a double of magnitude below `2^51` rounds it to an integer.
pub const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;
/// High part of ln 2 (fdlibm's `ln2HI`: its low 21 bits are zero).
pub const LN2_HI: f64 = 0.693_147_180_369_123_8;
/// ln 2 - [`LN2_HI`].
pub const LN2_LO: f64 = 1.908_214_929_270_587_7e-10;
/// Arguments below this are raised to it.
pub const LOWEST: f64 = -700.0;
/// `1/11!, 1/10!, ..., 1/2!, 1, 1`: `exp(r)`'s Taylor coefficients, highest degree first.
pub const TAYLOR: [f64; 12] = [
    1.0 / 39_916_800.0,
    1.0 / 3_628_800.0,
    1.0 / 362_880.0,
    1.0 / 40_320.0,
    1.0 / 5_040.0,
    1.0 / 720.0,
    1.0 / 120.0,
    1.0 / 24.0,
    1.0 / 6.0,
    0.5,
    1.0,
    1.0,
];

/// `exp(x)` for `x <= 0` (see the module documentation for the method and its accuracy).
#[inline(always)]
pub fn kernel_exp(x: f64) -> f64 {
    let x = if x < LOWEST { LOWEST } else { x };
    let t = x * std::f64::consts::LOG2_E + ROUND_MAGIC;
    let k = t - ROUND_MAGIC;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let mut p = TAYLOR[0];
    for c in &TAYLOR[1..] {
        p = p * r + c;
    }
    let ki = (t.to_bits() as i64).wrapping_sub(ROUND_MAGIC.to_bits() as i64);
    p * f64::from_bits((ki.wrapping_add(1023) << 52) as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn within_1e_13_of_libm_on_the_kernels_range() {
        assert_eq!(kernel_exp(0.0), 1.0);
        let mut worst = 0.0f64;
        for i in 0..200_000 {
            let x = -(i as f64) * 3.5e-3; // 0 .. -700
            let (ours, libm) = (kernel_exp(x), x.exp());
            worst = worst.max((ours - libm).abs() / libm);
        }
        assert!(worst < 1e-13, "{worst:e}");
        let tiny = kernel_exp(-1e6);
        assert!((0.0..1e-300).contains(&tiny), "{tiny:e}");
        assert!(kernel_exp(f64::NAN).is_nan());
        assert!(kernel_exp(f64::NEG_INFINITY) < 1e-300);
    }
}
