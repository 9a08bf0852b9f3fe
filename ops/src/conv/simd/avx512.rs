//! [`Isa`] on AVX-512: one register a vector, masks in mask registers.

use std::arch::x86_64::*;

use super::Isa;

#[derive(Clone, Copy)]
pub struct Avx512;

unsafe impl Isa for Avx512 {
    type V = __m512;
    type M = __mmask16;
    const WIDE: bool = true;
    #[inline(always)]
    unsafe fn zero() -> __m512 {
        _mm512_setzero_ps()
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> __m512 {
        _mm512_set1_ps(x)
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> __m512 {
        _mm512_loadu_ps(p)
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: __m512) {
        _mm512_storeu_ps(p, v)
    }
    #[inline(always)]
    unsafe fn mask(bits: u16) -> __mmask16 {
        bits
    }
    #[inline(always)]
    unsafe fn load_m(m: __mmask16, p: *const f32) -> __m512 {
        _mm512_maskz_loadu_ps(m, p)
    }
    #[inline(always)]
    unsafe fn store_m(p: *mut f32, m: __mmask16, v: __m512) {
        _mm512_mask_storeu_ps(p, m, v)
    }
    /// `vmaxps` returns its second operand where either is NaN and where both are zeros.
    #[inline(always)]
    unsafe fn relu(a: __m512) -> __m512 {
        _mm512_max_ps(a, _mm512_setzero_ps())
    }
    #[inline(always)]
    unsafe fn stream(p: *mut f32, v: __m512) {
        _mm512_stream_ps(p, v)
    }
    #[inline(always)]
    unsafe fn add(a: __m512, b: __m512) -> __m512 {
        _mm512_add_ps(a, b)
    }
    #[inline(always)]
    unsafe fn sub(a: __m512, b: __m512) -> __m512 {
        _mm512_sub_ps(a, b)
    }
    #[inline(always)]
    unsafe fn mul(a: __m512, b: __m512) -> __m512 {
        _mm512_mul_ps(a, b)
    }
    #[inline(always)]
    unsafe fn fmadd(a: __m512, b: __m512, c: __m512) -> __m512 {
        _mm512_fmadd_ps(a, b, c)
    }
    #[inline(always)]
    unsafe fn fnmadd(a: __m512, b: __m512, c: __m512) -> __m512 {
        _mm512_fnmadd_ps(a, b, c)
    }
    #[inline(always)]
    unsafe fn split_even_odd(lo: __m512, hi: __m512) -> (__m512, __m512) {
        let even = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 16, 18, 20, 22, 24, 26, 28, 30);
        let odd = _mm512_setr_epi32(1, 3, 5, 7, 9, 11, 13, 15, 17, 19, 21, 23, 25, 27, 29, 31);
        (_mm512_permutex2var_ps(lo, even, hi), _mm512_permutex2var_ps(lo, odd, hi))
    }
    #[inline(always)]
    unsafe fn zip(a: __m512, b: __m512) -> [__m512; 2] {
        let lo = _mm512_setr_epi32(0, 16, 1, 17, 2, 18, 3, 19, 4, 20, 5, 21, 6, 22, 7, 23);
        let hi = _mm512_setr_epi32(8, 24, 9, 25, 10, 26, 11, 27, 12, 28, 13, 29, 14, 30, 15, 31);
        [_mm512_permutex2var_ps(a, lo, b), _mm512_permutex2var_ps(a, hi, b)]
    }
    /// By pairs within 128-bit blocks, then 4x4 blocks, then across blocks twice.
    #[inline(always)]
    unsafe fn transpose16(r: &[__m512; 16]) -> [__m512; 16] {
        // per 128-bit block b: t[2k] = [r2k b0, r2k+1 b0, r2k b1, r2k+1 b1], t[2k+1] lanes 2, 3
        let t: [__m512; 16] = std::array::from_fn(|q| {
            let (x, y) = (r[q & !1], r[q | 1]);
            if q % 2 == 0 {
                _mm512_unpacklo_ps(x, y)
            } else {
                _mm512_unpackhi_ps(x, y)
            }
        });
        // u[4k + j]: per block b, lane 4b + j of rows 4k .. 4k + 3
        let u: [__m512; 16] = std::array::from_fn(|q| {
            let (k, j) = (q / 4, q % 4);
            let (x, y) = (t[4 * k + j / 2], t[4 * k + 2 + j / 2]);
            if j % 2 == 0 {
                _mm512_shuffle_ps::<0x44>(x, y)
            } else {
                _mm512_shuffle_ps::<0xEE>(x, y)
            }
        });
        // out[4 b + j] gathers block b of u[j], u[4 + j], u[8 + j], u[12 + j]
        let mut out = [_mm512_setzero_ps(); 16];
        for j in 0..4 {
            let v0 = _mm512_shuffle_f32x4::<0x88>(u[j], u[4 + j]);
            let v1 = _mm512_shuffle_f32x4::<0xDD>(u[j], u[4 + j]);
            let w0 = _mm512_shuffle_f32x4::<0x88>(u[8 + j], u[12 + j]);
            let w1 = _mm512_shuffle_f32x4::<0xDD>(u[8 + j], u[12 + j]);
            out[j] = _mm512_shuffle_f32x4::<0x88>(v0, w0);
            out[4 + j] = _mm512_shuffle_f32x4::<0x88>(v1, w1);
            out[8 + j] = _mm512_shuffle_f32x4::<0xDD>(v0, w0);
            out[12 + j] = _mm512_shuffle_f32x4::<0xDD>(v1, w1);
        }
        out
    }
    /// One transposing tree for all 16: pairs within 128-bit blocks, then quadruples,
    /// then across blocks (45 instructions).
    #[inline(always)]
    unsafe fn lane_sums16(v: &[__m512; 16]) -> [__m128; 4] {
        // t[p]: per 128-bit block [v0 a+c, v1 a+c, v0 b+d, v1 b+d] of the pair (v 2p, v 2p+1)
        let t: [__m512; 8] = std::array::from_fn(|p| {
            let (x, y) = (v[2 * p], v[2 * p + 1]);
            _mm512_add_ps(_mm512_unpacklo_ps(x, y), _mm512_unpackhi_ps(x, y))
        });
        // u[g]: per block the block's sums of v 4g .. v 4g+3
        let u: [__m512; 4] = std::array::from_fn(|g| {
            let (x, y) = (t[2 * g], t[2 * g + 1]);
            _mm512_add_ps(_mm512_shuffle_ps::<0x44>(x, y), _mm512_shuffle_ps::<0xEE>(x, y))
        });
        // blocks [u0 b0+b2, u0 b1+b3, u1 b0+b2, u1 b1+b3], and likewise of u2, u3
        let x: [__m512; 2] = std::array::from_fn(|h| {
            let (p, q) = (u[2 * h], u[2 * h + 1]);
            _mm512_add_ps(_mm512_shuffle_f32x4::<0x44>(p, q), _mm512_shuffle_f32x4::<0xEE>(p, q))
        });
        let s = _mm512_add_ps(_mm512_shuffle_f32x4::<0x88>(x[0], x[1]), _mm512_shuffle_f32x4::<0xDD>(x[0], x[1]));
        [
            _mm512_extractf32x4_ps::<0>(s),
            _mm512_extractf32x4_ps::<1>(s),
            _mm512_extractf32x4_ps::<2>(s),
            _mm512_extractf32x4_ps::<3>(s),
        ]
    }
    #[inline(always)]
    unsafe fn lane_sums4(v: &[__m512; 4]) -> __m128 {
        let t0 = _mm512_add_ps(_mm512_unpacklo_ps(v[0], v[1]), _mm512_unpackhi_ps(v[0], v[1]));
        let t1 = _mm512_add_ps(_mm512_unpacklo_ps(v[2], v[3]), _mm512_unpackhi_ps(v[2], v[3]));
        let u = _mm512_add_ps(_mm512_shuffle_ps::<0x44>(t0, t1), _mm512_shuffle_ps::<0xEE>(t0, t1));
        let (b0, b1) = (_mm512_extractf32x4_ps::<0>(u), _mm512_extractf32x4_ps::<1>(u));
        let (b2, b3) = (_mm512_extractf32x4_ps::<2>(u), _mm512_extractf32x4_ps::<3>(u));
        _mm_add_ps(_mm_add_ps(b0, b2), _mm_add_ps(b1, b3))
    }
}
