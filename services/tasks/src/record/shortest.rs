//! The shortest decimal text that reads back to the same `f64`, byte for byte what Rust's `{:?}`
//! prints (`1.0`, `0.0001`, `1e-5`, `1.5e16`), found by zmij (Schubfach) several times faster
//! than `core::fmt`. Every CSV value is written with it.

/// Appends `x` to `out` as `format!("{x:?}")` would.
pub fn push_f64(out: &mut Vec<u8>, x: f64) {
    // from 2^53 on, integers may tie too: core::fmt writes those (none in a run)
    if !x.is_finite() || x.abs() >= 9_007_199_254_740_992.0 {
        out.extend_from_slice(format!("{x:?}").as_bytes());
        return;
    }
    if x == 0.0 {
        out.extend_from_slice(if x.is_sign_negative() {
            b"-0.0"
        } else {
            b"0.0"
        });
        return;
    }
    let abs = x.abs();
    let mut buf = zmij::Buffer::new();
    let text = buf.format_finite(abs).as_bytes();
    if exact_digits(abs).is_some_and(|n| n == decimal(text).0.len + 1) {
        // zmij breaks a tie between two shortest texts to even, core::fmt away from zero:
        // rare, and then core::fmt writes it
        out.extend_from_slice(format!("{x:?}").as_bytes());
        return;
    }
    if x < 0.0 {
        out.push(b'-');
    }
    match text.iter().position(|&b| b == b'e') {
        // zmij writes d.ddde-07 where core::fmt writes d.ddde-7, and e+16 where it writes e16
        Some(e) => {
            out.extend_from_slice(&text[..e]);
            out.push(b'e');
            let exp = &text[e + 1..];
            if exp.first() == Some(&b'-') {
                out.push(b'-');
            }
            let digits = exp
                .iter()
                .skip_while(|b| !b.is_ascii_digit() || **b == b'0');
            out.extend(digits);
        }
        // below 1e-4 core::fmt writes the exponent where zmij writes 0.0000ddd
        None if abs < 1e-4 => {
            let (digits, point) = decimal(text);
            let digits = &digits.bytes[..digits.len];
            out.push(digits[0]);
            if digits.len() > 1 {
                out.push(b'.');
                out.extend_from_slice(&digits[1..]);
            }
            out.push(b'e');
            out.extend_from_slice((point - 1).to_string().as_bytes());
        }
        // from 1e-4 to 1e16 both write the same digits the same way
        None => out.extend_from_slice(text),
    }
}

/// The significant digits of `x`'s exact decimal expansion (positive, finite), where they
/// are few enough for it to lie halfway between two shortest texts (which have one digit
/// less). An f64 is m·2^e; with e < 0 and m odd its expansion has the digits of m·5^−e, more
/// than 18 once −e ≥ 26. Integers (below 2^53) are exact and never tie.
fn exact_digits(x: f64) -> Option<usize> {
    let bits = x.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i32;
    if biased == 0 {
        // subnormal: e = −1074
        return None;
    }
    let m = (bits & ((1u64 << 52) - 1)) | (1u64 << 52);
    let shift = m.trailing_zeros();
    let (m, e) = (m >> shift, biased - 1075 + shift as i32);
    if e >= 0 || e <= -26 {
        return None;
    }
    let exact = u128::from(m) * 5u128.pow(e.unsigned_abs());
    exact.checked_ilog10().map(|d| d as usize + 1)
}

/// Significant digits without leading or trailing zeros (at most 17 for an f64).
struct Digits {
    bytes: [u8; 32],
    len: usize,
}

/// zmij's text of a positive finite number as its significant digits and the position of the
/// decimal point: value = 0.d₁d₂… × 10^point.
fn decimal(text: &[u8]) -> (Digits, i32) {
    let (mantissa, exp) = match text.iter().position(|&b| b == b'e') {
        Some(e) => (&text[..e], parse_exp(&text[e + 1..])),
        None => (text, 0),
    };
    let mut d = Digits {
        bytes: [0; 32],
        len: 0,
    };
    // digits before the point, then every digit without the leading zeros
    let int_len = mantissa
        .iter()
        .position(|&b| b == b'.')
        .unwrap_or(mantissa.len());
    let mut leading = 0i32;
    for &b in mantissa.iter().filter(|b| b.is_ascii_digit()) {
        if d.len == 0 && b == b'0' {
            leading += 1;
        } else if d.len < d.bytes.len() {
            d.bytes[d.len] = b;
            d.len += 1;
        }
    }
    while d.len > 1 && d.bytes[d.len - 1] == b'0' {
        d.len -= 1;
    }
    let point = int_len as i32 - leading;
    (d, point + exp)
}

fn parse_exp(s: &[u8]) -> i32 {
    let (neg, digits) = match s.first() {
        Some(b'-') => (true, &s[1..]),
        Some(b'+') => (false, &s[1..]),
        _ => (false, s),
    };
    let v = digits
        .iter()
        .fold(0i32, |v, &b| v * 10 + i32::from(b.wrapping_sub(b'0')));
    if neg {
        -v
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn text(x: f64) -> String {
        let mut v = Vec::new();
        push_f64(&mut v, x);
        String::from_utf8(v).unwrap_or_default()
    }

    #[test]
    fn the_edges_print_as_core_fmt_does() {
        for x in [
            0.0,
            -0.0,
            1.0,
            -1.0,
            0.1,
            0.0001,
            0.00009999999999999999,
            1e-5,
            1.5e-7,
            1e16,
            9999999999999998.0,
            1.2345e16,
            123456.789,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
            f64::MIN,
            f64::EPSILON,
            0.3,
            2.0 / 3.0,
            100.0,
            1e15,
            f64::from_bits(14_044_358_178_240_413_252),
            0.125,
            2.5,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            assert_eq!(text(x), format!("{x:?}"), "{x:e}");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(20_000))]
        #[test]
        fn every_f64_prints_as_core_fmt_does(bits in any::<u64>()) {
            let x = f64::from_bits(bits);
            prop_assert_eq!(text(x), format!("{:?}", x));
        }

        #[test]
        fn values_of_a_run_print_as_core_fmt_does(x in -1e3f64..1e3) {
            prop_assert_eq!(text(x), format!("{:?}", x));
        }

        #[test]
        fn small_errors_print_as_core_fmt_does(x in 1e-12f64..1e-3) {
            prop_assert_eq!(text(x), format!("{:?}", x));
            prop_assert_eq!(text(-x), format!("{:?}", -x));
        }
    }
}
