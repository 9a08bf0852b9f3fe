//! [`Isa`] on AVX2 with FMA: a vector is two registers, lanes 0-7 and 8-15, and a mask
//! its bits beside the two lane masks `vmaskmov` takes. Whole halves load and store
//! plainly: a masked store is microcoded on some of these CPUs.

use std::arch::x86_64::*;

use super::Isa;

#[derive(Clone, Copy)]
pub struct Avx2;

/// Lanes of a vector: bit `i` for lane `i`, and per half the sign bits `vmaskmov` reads.
#[derive(Clone, Copy)]
pub struct Mask {
    bits: u16,
    halves: [__m256i; 2],
}

/// The 8x8 transpose of `r`: lane `i` of `t[x]` is lane `x` of `r[i]` (pairs, then
/// quadruples within 128-bit halves, then across them). Loops, not closures: a closure
/// is not always inlined, and one that is not runs its intrinsics as calls.
#[inline(always)]
unsafe fn transpose8(r: [__m256; 8]) -> [__m256; 8] {
    let mut t = [_mm256_setzero_ps(); 8];
    for k in 0..4 {
        t[2 * k] = _mm256_unpacklo_ps(r[2 * k], r[2 * k + 1]);
        t[2 * k + 1] = _mm256_unpackhi_ps(r[2 * k], r[2 * k + 1]);
    }
    // u[4k + j]: per half, lane j (of the half's four) of rows 4k .. 4k + 3
    let mut u = [_mm256_setzero_ps(); 8];
    for k in 0..2 {
        for h in 0..2 {
            let (x, y) = (t[4 * k + h], t[4 * k + 2 + h]);
            u[4 * k + 2 * h] = _mm256_shuffle_ps::<0x44>(x, y);
            u[4 * k + 2 * h + 1] = _mm256_shuffle_ps::<0xEE>(x, y);
        }
    }
    let mut out = [_mm256_setzero_ps(); 8];
    for x in 0..4 {
        out[x] = _mm256_permute2f128_ps::<0x20>(u[x], u[4 + x]);
        out[4 + x] = _mm256_permute2f128_ps::<0x31>(u[x], u[4 + x]);
    }
    out
}

/// The sign-bit lane mask of `bits`' set bits among `lane_bits` (one bit a lane).
#[inline(always)]
unsafe fn lanes_of(bits: __m256i, lane_bits: __m256i) -> __m256i {
    _mm256_cmpeq_epi32(_mm256_and_si256(bits, lane_bits), lane_bits)
}

/// Half `h` of `p` under `m`: plain where all its lanes are read, nothing where none.
#[inline(always)]
unsafe fn load_half(m: &Mask, p: *const f32, h: usize) -> __m256 {
    // the half's pointer may lie past the buffer when none of its lanes is read
    let q = p.wrapping_add(8 * h);
    match (m.bits >> (8 * h)) & 0xff {
        0xff => _mm256_loadu_ps(q),
        0 => _mm256_setzero_ps(),
        _ => _mm256_maskload_ps(q, m.halves[h]),
    }
}

/// `[v0 v2 v4 v6 v8 v10 v12 v14]` of the 16 lanes `v` (`ODD`: the odd lanes), from the
/// in-half shuffle `[v0 v2 v8 v10 | v4 v6 v12 v14]`.
#[inline(always)]
unsafe fn parity<const ODD: bool>(v: [__m256; 2]) -> __m256 {
    let s = if ODD { _mm256_shuffle_ps::<0xDD>(v[0], v[1]) } else { _mm256_shuffle_ps::<0x88>(v[0], v[1]) };
    _mm256_castpd_ps(_mm256_permute4x64_pd::<0xD8>(_mm256_castps_pd(s)))
}

/// Lanes 0-7 of `x` and `y` interleaved: `[x0 y0 x1 y1 x2 y2 x3 y3]`, `[x4 y4 .. x7 y7]`.
#[inline(always)]
unsafe fn zip_half(x: __m256, y: __m256) -> [__m256; 2] {
    // [x0 y0 x1 y1 | x4 y4 x5 y5] and [x2 y2 x3 y3 | x6 y6 x7 y7]
    let (l, h) = (_mm256_unpacklo_ps(x, y), _mm256_unpackhi_ps(x, y));
    [_mm256_permute2f128_ps::<0x20>(l, h), _mm256_permute2f128_ps::<0x31>(l, h)]
}

/// Per 128-bit half, the block sums of the four vectors' half `h`: the first two steps
/// of the lane-sum tree.
#[inline(always)]
unsafe fn block_sums(v: &[[__m256; 2]; 4], h: usize) -> __m256 {
    let (t0, t1) = (pair_sums(v[0][h], v[1][h]), pair_sums(v[2][h], v[3][h]));
    _mm256_add_ps(_mm256_shuffle_ps::<0x44>(t0, t1), _mm256_shuffle_ps::<0xEE>(t0, t1))
}

/// Per 128-bit half of `(x, y)`: `[x0 + x2, y0 + y2, x1 + x3, y1 + y3]`, the first step of
/// the lane-sum tree.
#[inline(always)]
unsafe fn pair_sums(x: __m256, y: __m256) -> __m256 {
    _mm256_add_ps(_mm256_unpacklo_ps(x, y), _mm256_unpackhi_ps(x, y))
}

unsafe impl Isa for Avx2 {
    type V = [__m256; 2];
    type M = Mask;
    const WIDE: bool = false;
    #[inline(always)]
    unsafe fn zero() -> [__m256; 2] {
        [_mm256_setzero_ps(); 2]
    }
    #[inline(always)]
    unsafe fn splat(x: f32) -> [__m256; 2] {
        [_mm256_set1_ps(x); 2]
    }
    #[inline(always)]
    unsafe fn load(p: *const f32) -> [__m256; 2] {
        [_mm256_loadu_ps(p), _mm256_loadu_ps(p.add(8))]
    }
    #[inline(always)]
    unsafe fn store(p: *mut f32, v: [__m256; 2]) {
        _mm256_storeu_ps(p, v[0]);
        _mm256_storeu_ps(p.add(8), v[1]);
    }
    #[inline(always)]
    unsafe fn mask(bits: u16) -> Mask {
        let b = _mm256_set1_epi32(bits as i32);
        let lo = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
        let hi = _mm256_slli_epi32::<8>(lo);
        Mask { bits, halves: [lanes_of(b, lo), lanes_of(b, hi)] }
    }
    #[inline(always)]
    unsafe fn load_m(m: Mask, p: *const f32) -> [__m256; 2] {
        [load_half(&m, p, 0), load_half(&m, p, 1)]
    }
    #[inline(always)]
    unsafe fn store_m(p: *mut f32, m: Mask, v: [__m256; 2]) {
        for h in 0..2 {
            let q = p.wrapping_add(8 * h);
            match (m.bits >> (8 * h)) & 0xff {
                0xff => _mm256_storeu_ps(q, v[h]),
                0 => {}
                _ => _mm256_maskstore_ps(q, m.halves[h], v[h]),
            }
        }
    }
    /// `vmaxps` returns its second operand where either is NaN and where both are zeros.
    #[inline(always)]
    unsafe fn relu(a: [__m256; 2]) -> [__m256; 2] {
        let z = _mm256_setzero_ps();
        [_mm256_max_ps(a[0], z), _mm256_max_ps(a[1], z)]
    }
    #[inline(always)]
    unsafe fn stream(p: *mut f32, v: [__m256; 2]) {
        _mm256_stream_ps(p, v[0]);
        _mm256_stream_ps(p.add(8), v[1]);
    }
    #[inline(always)]
    unsafe fn add(a: [__m256; 2], b: [__m256; 2]) -> [__m256; 2] {
        [_mm256_add_ps(a[0], b[0]), _mm256_add_ps(a[1], b[1])]
    }
    #[inline(always)]
    unsafe fn sub(a: [__m256; 2], b: [__m256; 2]) -> [__m256; 2] {
        [_mm256_sub_ps(a[0], b[0]), _mm256_sub_ps(a[1], b[1])]
    }
    #[inline(always)]
    unsafe fn mul(a: [__m256; 2], b: [__m256; 2]) -> [__m256; 2] {
        [_mm256_mul_ps(a[0], b[0]), _mm256_mul_ps(a[1], b[1])]
    }
    #[inline(always)]
    unsafe fn fmadd(a: [__m256; 2], b: [__m256; 2], c: [__m256; 2]) -> [__m256; 2] {
        [_mm256_fmadd_ps(a[0], b[0], c[0]), _mm256_fmadd_ps(a[1], b[1], c[1])]
    }
    #[inline(always)]
    unsafe fn fnmadd(a: [__m256; 2], b: [__m256; 2], c: [__m256; 2]) -> [__m256; 2] {
        [_mm256_fnmadd_ps(a[0], b[0], c[0]), _mm256_fnmadd_ps(a[1], b[1], c[1])]
    }
    /// Per 16 values, one in-half shuffle and one cross-half permute for each parity.
    #[inline(always)]
    unsafe fn split_even_odd(lo: [__m256; 2], hi: [__m256; 2]) -> ([__m256; 2], [__m256; 2]) {
        ([parity::<false>(lo), parity::<false>(hi)], [parity::<true>(lo), parity::<true>(hi)])
    }
    #[inline(always)]
    unsafe fn zip(a: [__m256; 2], b: [__m256; 2]) -> [[__m256; 2]; 2] {
        [zip_half(a[0], b[0]), zip_half(a[1], b[1])]
    }
    /// Four 8x8 transposes: rows 0-7 and 8-15 by lanes 0-7 and 8-15.
    #[inline(always)]
    unsafe fn transpose16(r: &[[__m256; 2]; 16]) -> [[__m256; 2]; 16] {
        let mut out = [[_mm256_setzero_ps(); 2]; 16];
        for h in 0..2 {
            for rows in 0..2 {
                let mut block = [_mm256_setzero_ps(); 8];
                for (i, v) in block.iter_mut().enumerate() {
                    *v = r[8 * rows + i][h];
                }
                // columns 8h .. 8h + 8 of rows 8 rows .. 8 rows + 8: their lanes 8 rows ..
                for (x, v) in transpose8(block).into_iter().enumerate() {
                    out[8 * h + x][rows] = v;
                }
            }
        }
        out
    }
    #[inline(always)]
    unsafe fn lane_sums16(v: &[[__m256; 2]; 16]) -> [__m128; 4] {
        let mut out = [_mm_setzero_ps(); 4];
        for (i, o) in out.iter_mut().enumerate() {
            *o = Self::lane_sums4(&[v[4 * i], v[4 * i + 1], v[4 * i + 2], v[4 * i + 3]]);
        }
        out
    }
    /// The AVX-512 tree on each half (blocks 0, 1 and 2, 3), then `(b0 + b2) + (b1 + b3)`.
    #[inline(always)]
    unsafe fn lane_sums4(v: &[[__m256; 2]; 4]) -> __m128 {
        // [b0 + b2 | b1 + b3]
        let s = _mm256_add_ps(block_sums(v, 0), block_sums(v, 1));
        _mm_add_ps(_mm256_castps256_ps128(s), _mm256_extractf128_ps::<1>(s))
    }
}
