//! Code compiled twice, for AVX2 and for the baseline x86-64 (or for the target alone
//! elsewhere), the AVX2 build used where the CPU has it: the SMO solver's passes, the kernel
//! rows and the SVR's prediction. Both builds do the same IEEE operations in the same order
//! (no fused multiply-add: Rust never contracts `a * b + c`), so they return the same bits.

/// Defines `$name(avx2, ..)`, which runs `$imp` (an `#[inline(always)]` function) compiled for
/// AVX2 when `avx2` is true, and as compiled for the target otherwise.
macro_rules! dispatch {
    ($vis:vis $name:ident, $avx:ident, $imp:ident, ($($arg:ident: $ty:ty),*) -> $ret:ty) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx2")]
        unsafe fn $avx($($arg: $ty),*) -> $ret {
            $imp($($arg),*)
        }

        $vis fn $name(avx2: bool, $($arg: $ty),*) -> $ret {
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: `avx2` is true only where the CPU has AVX2 (`has_avx2`).
                return unsafe { $avx($($arg),*) };
            }
            let _ = avx2;
            $imp($($arg),*)
        }
    };
}

pub(crate) use dispatch;

/// Whether the CPU has AVX2.
pub(crate) fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
