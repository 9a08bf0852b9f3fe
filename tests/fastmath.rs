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
