//! Number literals that round-trip exactly: C99 hexadecimal floats, Rust shortest decimals.

/// A C99 hexadecimal floating literal holding exactly `v` (as `printf("%a")` writes it), e.g.
/// `0x1.999999999999ap-4` for 0.1. `v` must be finite.
pub fn c_hex(v: f64) -> String {
    debug_assert!(v.is_finite());
    let bits = v.to_bits();
    let sign = if bits >> 63 == 1 { "-" } else { "" };
    let exp = ((bits >> 52) & 0x7ff) as i64;
    let mant = bits & ((1u64 << 52) - 1);
    if exp == 0 && mant == 0 {
        return format!("{sign}0x0p+0");
    }
    let (lead, e) = if exp == 0 {
        (0, -1022)
    } else {
        (1, exp - 1023)
    };
    let mut frac = format!("{mant:013x}");
    while frac.ends_with('0') {
        frac.pop();
    }
    let dot = if frac.is_empty() {
        String::new()
    } else {
        format!(".{frac}")
    };
    format!("{sign}0x{lead}{dot}p{e:+}")
}

/// A Rust `f64` literal holding exactly `v`: the shortest round-tripping decimal in exponent form
/// (`1e-1`, `-3.25e2`). `v` must be finite.
pub fn rust_lit(v: f64) -> String {
    debug_assert!(v.is_finite());
    format!("{v:e}")
}

/// A short readable decimal for comments (not exact).
pub fn approx(v: f64) -> String {
    format!("{v:.6e}")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Parses what [`c_hex`] writes.
    fn parse_hex(s: &str) -> f64 {
        let (neg, s) = s.strip_prefix('-').map_or((false, s), |r| (true, r));
        let s = s.strip_prefix("0x").unwrap();
        let (m, e) = s.split_once('p').unwrap();
        let (int, frac) = m.split_once('.').unwrap_or((m, ""));
        let mut v = u64::from_str_radix(int, 16).unwrap() as f64;
        let mut scale = 1.0 / 16.0;
        for c in frac.chars() {
            v += c.to_digit(16).unwrap() as f64 * scale;
            scale /= 16.0;
        }
        let e: i32 = e.parse().unwrap();
        // Scale in two steps so subnormals come out exactly.
        let v = v * 2f64.powi(e / 2) * 2f64.powi(e - e / 2);
        if neg {
            -v
        } else {
            v
        }
    }

    #[test]
    fn hex_literals_match_printf_and_round_trip() {
        assert_eq!(c_hex(1.0), "0x1p+0");
        assert_eq!(c_hex(0.5), "0x1p-1");
        assert_eq!(c_hex(3.0), "0x1.8p+1");
        assert_eq!(c_hex(0.1), "0x1.999999999999ap-4");
        assert_eq!(c_hex(-0.0), "-0x0p+0");
        assert_eq!(c_hex(f64::from_bits(1)), "0x0.0000000000001p-1022");
        assert_eq!(c_hex(f64::MAX), "0x1.fffffffffffffp+1023");
        let mut x = 0x1234_5678_9abc_def0u64;
        for _ in 0..2000 {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let v = f64::from_bits(x);
            if !v.is_finite() {
                continue;
            }
            assert_eq!(parse_hex(&c_hex(v)).to_bits(), v.to_bits(), "{v:e}");
            assert_eq!(rust_lit(v).parse::<f64>().unwrap().to_bits(), v.to_bits());
        }
    }
}
