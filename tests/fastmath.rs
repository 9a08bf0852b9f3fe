//! The vectorisable f32 exp and ln stay within 2 ulp of the standard library's (computed
//! in f64 and rounded) across their range, and get the edge values right.

use autograd::fastmath::{exp_f32, ln_f32};

fn ulps(a: f32, b: f32) -> u32 {
    (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs() as u32
}

#[test]
fn exp_within_two_ulp() {
    let mut worst = 0;
    let mut x = -87.0f32;
    while x < 88.0 {
        let want = (x as f64).exp() as f32;
        worst = worst.max(ulps(exp_f32(x), want));
        x += 0.000_731;
    }
    assert!(worst <= 2, "exp: {worst} ulp");
    assert_eq!(exp_f32(0.0), 1.0);
    assert_eq!(exp_f32(-100.0), 0.0);
    assert_eq!(exp_f32(100.0), f32::INFINITY);
    assert!(exp_f32(f32::NAN).is_nan());
}

#[test]
fn ln_within_two_ulp() {
    let mut worst = 0;
    let mut x = 1e-37f32;
    while x < 1e37 {
        let want = (x as f64).ln() as f32;
        worst = worst.max(ulps(ln_f32(x), want));
        x *= 1.000_37;
    }
    assert!(worst <= 2, "ln: {worst} ulp");
    assert_eq!(ln_f32(1.0), 0.0);
    assert_eq!(ln_f32(0.0), f32::NEG_INFINITY);
    assert!(ln_f32(-1.0).is_nan());
    assert_eq!(ln_f32(f32::INFINITY), f32::INFINITY);
}

/// The exponent's `2^n` comes from the bits of the rounding sum, not from a float-to-int
/// conversion (which the compiler does one lane at a time); the result is bit for bit the
/// conversion form's, checked here over every 65th bit pattern (and once over all 2^32).
#[test]
fn exp_matches_its_conversion_form_bit_for_bit() {
    let by_conversion = |x: f32| {
        let xc = x.clamp(-87.3, 88.72);
        let n = (xc * std::f32::consts::LOG2_E + 12_582_912.0) - 12_582_912.0;
        let r = xc - n * 0.693_145_75 - n * 1.428_606_8e-6;
        let p = 1.0
            + r * (1.0
                + r * (0.5
                    + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
        let y = p * f32::from_bits(((n as i32 + 127) as u32) << 23);
        if x.is_nan() {
            x
        } else if x < -87.3 {
            0.0
        } else if x > 88.72 {
            f32::INFINITY
        } else {
            y
        }
    };
    for bits in (0..=u32::MAX).step_by(65) {
        let x = f32::from_bits(bits);
        let (got, want) = (exp_f32(x), by_conversion(x));
        assert!(got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()), "exp({x}): {got} against {want}");
    }
}
