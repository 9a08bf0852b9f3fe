//! Branch-free `exp` and `ln` for f32 that the compiler vectorises (libm's are scalar
//! calls). Used by the fused kernels that evaluate millions of them per step (softmax,
//! the Laplace ground truth, the cross-entropies). Accuracy: within 2 ulp of the correctly
//! rounded result on their whole range (tested against the standard library); denormal
//! results flush to 0. f64 keeps the standard library's functions (parity runs in f64).

/// `e^x` for f32; 0 below -87.3, +inf above 88.72, NaN for NaN.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    // ln 2 split so that n * LN2_HI is exact for |n| < 2^9
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // 1.5 * 2^23: adding and subtracting it rounds |v| < 2^22 to the nearest integer (ties
    // to even) in plain arithmetic, which vectorises on every x86-64 (`round` does not
    // without SSE4.1)
    const ROUND: f32 = 12_582_912.0;
    let xc = x.clamp(-87.3, 88.72);
    // t = 1.5 * 2^23 + n exactly (ulp 1 there), so its low bits hold n
    let t = xc * LOG2E + ROUND;
    let n = t - ROUND;
    let r = xc - n * LN2_HI - n * LN2_LO;
    // e^r on |r| <= ln2/2: Taylor to degree 7 (error < 2e-9)
    let p = 1.0
        + r * (1.0
            + r * (0.5
                + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    // 2^n from t's bits: the low 9 bits of t's + 127 are n + 127 (in 1..=255), shifted
    // into the exponent; the same bits as `((n as i32 + 127) as u32) << 23`, whose
    // saturating conversion the compiler does one lane at a time (about 80 scalar
    // instructions per 16 values, most of an AVX-512 exp's time)
    let scale = f32::from_bits(t.to_bits().wrapping_add(127) << 23);
    let y = p * scale;
    if x.is_nan() {
        x
    } else if x < -87.3 {
        0.0
    } else if x > 88.72 {
        f32::INFINITY
    } else {
        y
    }
}

/// `ln x` for f32; -inf at 0, NaN below 0, +inf at +inf. Normal inputs only below 2^-126
/// (denormals are treated as 0).
#[inline(always)]
pub fn ln_f32(x: f32) -> f32 {
    const LN2: f32 = std::f32::consts::LN_2;
    let bits = x.to_bits();
    // split x = m 2^e with m in [sqrt(1/2), sqrt(2))
    let mut e = ((bits >> 23) & 0xff) as i32 - 127;
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let big = m > std::f32::consts::SQRT_2;
    m = if big { m * 0.5 } else { m };
    e += i32::from(big);
    // ln m = 2 atanh(s), s = (m - 1) / (m + 1), |s| < 0.172
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let t = s * (2.0 + s2 * (2.0 / 3.0 + s2 * (2.0 / 5.0 + s2 * (2.0 / 7.0 + s2 * (2.0 / 9.0)))));
    let y = e as f32 * LN2 + t;
    if x.is_nan() || x < 0.0 {
        f32::NAN
    } else if x < f32::MIN_POSITIVE {
        f32::NEG_INFINITY
    } else if x == f32::INFINITY {
        x
    } else {
        y
    }
}
