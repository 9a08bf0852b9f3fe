//! The f32 weight-gradient kernel on AVX-512 for 16 or more output channels: the same
//! product as `dot_kernel.rs`, `C[i, j] += sum_k A[i, k] B[j, k]` over lines of `w`
//! positions, computed as a sum of outer products with the lanes across `A`'s rows (the
//! output channels) instead of along the sum.
//!
//! The dot kernel's lanes run along the positions, so each of its sums ends in a tree
//! across the lanes: a third of its time at the weight gradients' line lengths. Here
//! every lane is one output channel's sum and the tree is gone, at the price of `A`
//! transposed (positions outer, channels contiguous), which the kernel makes itself, one
//! pass over the call's lines of `A`, small next to the multiplies (each transposed
//! value serves every row of `B`).
//!
//! Register block: `16 VA` channels by `NB` rows of `B` (`VA NB` accumulators, at most
//! 24), per position `VA` vector loads of `A^T` and `NB` broadcasts of `B`'s values.
//! `C` is given transposed (`ct[j * ldc + i]`, `ldc` the channels rounded up to 16), so
//! the accumulators are added to it as whole vectors. Every sum runs in position order
//! within a call, and calls add to `C` in the caller's order: results do not depend on
//! threads.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// Output channels (lanes) of the widest register block: four vectors.
const VMAX: usize = 4;

/// `ldc` for `m` rows of `A`: the channels rounded up to whole vectors.
pub fn padded(m: usize) -> usize {
    m.div_ceil(16) * 16
}

/// `ct[j * ldc + i] += sum_l sum_{x < w} a[i * lda + a_lo[l] + x] * b[b_offs[j] + b_lo[l] + x]`
/// for `i < m`, `j < b_offs.len()`; lanes `m..ldc` of `ct`'s rows take only zeros' products
/// and are the caller's to drop.
///
/// # Safety
/// [`super::kernel::available`] must be true; every `a` and `b` index above is valid for
/// reads, `ldc >= padded(m)`, and `ct` is valid for reads and writes at `j * ldc + i` for
/// every `j < b_offs.len()`, `i < padded(m)`, with no other thread touching it.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn outer_gemm(
    m: usize,
    w: usize,
    a: *const f32,
    lda: usize,
    a_lo: &[usize],
    b: *const f32,
    b_offs: &[usize],
    b_lo: &[usize],
    ct: *mut f32,
    ldc: usize,
) {
    let rows = BRows { offs: b_offs, step: 1, crows: None };
    outer_gemm_rows(m, w, a, lda, a_lo, b, &rows, b_lo, ct, ldc)
}

/// Where [`outer_gemm_rows`] reads `B`'s rows from and sums them into: row `j` from
/// offset `offs[j]` with its positions `step` apart, into row `crows[j]` of `C` (row `j`
/// without `crows`).
pub struct BRows<'a> {
    pub offs: &'a [usize],
    pub step: usize,
    pub crows: Option<&'a [usize]>,
}

/// [`outer_gemm`] with `B`'s rows as `rows` says: `ct[crow_j * ldc + i] += sum_l sum_{x <
/// w} a[i * lda + a_lo[l] + x] * b[offs_j + b_lo[l] + step x]`.
///
/// # Safety
/// As for [`outer_gemm`], for the reads and writes above.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn outer_gemm_rows(
    m: usize,
    w: usize,
    a: *const f32,
    lda: usize,
    a_lo: &[usize],
    b: *const f32,
    rows: &BRows<'_>,
    b_lo: &[usize],
    ct: *mut f32,
    ldc: usize,
) {
    assert_eq!(a_lo.len(), b_lo.len(), "one A and one B offset per line");
    assert!(ldc >= padded(m), "C's rows hold {ldc} channels, under {m} rounded up");
    assert!(rows.crows.is_none_or(|c| c.len() == rows.offs.len()), "one C row per B row");
    if m == 0 || w == 0 || rows.offs.is_empty() || a_lo.is_empty() {
        return;
    }
    // A^T over the call's positions, channels padded with zeros to whole vectors
    let mp = padded(m);
    let mut at = Vec::with_capacity(a_lo.len() * w * mp);
    transpose(at.as_mut_ptr(), mp, m, w, a, lda, a_lo);
    // SAFETY: `transpose` wrote every value
    at.set_len(a_lo.len() * w * mp);
    let job = Job { w, at: at.as_ptr(), mp, b, rows, b_lo, ct, ldc };
    job.run();
}

/// `at[(l w + x) mp + i] = a[i lda + a_lo[l] + x]` for every line `l`, position `x < w`
/// and channel `i < mp`, 0 for `i >= m`: blocks of 16 channels by 16 positions loaded as
/// 16 vectors and transposed in registers (a scalar transpose took about a fifth of a 1x1
/// convolution's weight gradient at 128 input channels: 0.34 against 0.28 ms).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn transpose(at: *mut f32, mp: usize, m: usize, w: usize, a: *const f32, lda: usize, a_lo: &[usize]) {
    for (l, &lo) in a_lo.iter().enumerate() {
        let block = at.add(l * w * mp);
        for i0 in (0..mp).step_by(16) {
            for x0 in (0..w).step_by(16) {
                let cols = (w - x0).min(16);
                let mask = ((1u32 << cols) - 1) as __mmask16;
                let rows: [__m512; 16] = std::array::from_fn(|i| {
                    if i0 + i < m {
                        _mm512_maskz_loadu_ps(mask, a.add((i0 + i) * lda + lo + x0))
                    } else {
                        _mm512_setzero_ps()
                    }
                });
                let t = transpose16(&rows);
                for (x, v) in t.iter().enumerate().take(cols) {
                    _mm512_storeu_ps(block.add((x0 + x) * mp + i0), *v);
                }
            }
        }
    }
}

/// The 16x16 transpose of `r` (row `i` in `r[i]`): `t[x]` lane `i` = `r[i]` lane `x`. By
/// pairs within 128-bit blocks, then 4x4 blocks, then across blocks twice.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
#[inline]
pub(super) unsafe fn transpose16(r: &[__m512; 16]) -> [__m512; 16] {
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

/// The kernel's stand-in off x86-64, where no caller reaches it (see `kernel.rs`).
///
/// # Safety
/// Never called: callers check [`super::kernel::enabled`] first.
#[cfg(not(target_arch = "x86_64"))]
#[allow(clippy::too_many_arguments)]
pub unsafe fn outer_gemm(
    _: usize,
    _: usize,
    _: *const f32,
    _: usize,
    _: &[usize],
    _: *const f32,
    _: &[usize],
    _: &[usize],
    _: *mut f32,
    _: usize,
) {
    unreachable!("the weight-gradient kernel runs on x86-64 only, and callers check `enabled` first")
}

/// One call's operands: `A^T [lines * w, mp]` and `B`'s rows and lines as in
/// [`outer_gemm`].
#[cfg(target_arch = "x86_64")]
struct Job<'a> {
    w: usize,
    at: *const f32,
    mp: usize,
    b: *const f32,
    rows: &'a BRows<'a>,
    b_lo: &'a [usize],
    ct: *mut f32,
    ldc: usize,
}

#[cfg(target_arch = "x86_64")]
impl Job<'_> {
    /// Every register block: channel blocks of up to [`VMAX`] vectors, each across all of
    /// `B`'s rows in blocks of as many as keep 24 accumulators.
    #[target_feature(enable = "avx512f")]
    unsafe fn run(&self) {
        let n = self.rows.offs.len();
        let vecs = self.mp / 16;
        let mut v0 = 0;
        while v0 < vecs {
            let va = (vecs - v0).min(VMAX);
            let i0 = 16 * v0;
            match va {
                4 => self.rows::<4, 6>(i0, n),
                3 => self.rows::<3, 8>(i0, n),
                2 => self.rows::<2, 12>(i0, n),
                _ => self.rows::<1, 16>(i0, n),
            }
            v0 += va;
        }
    }

    /// Channels `i0 .. i0 + 16 VA` against every row of `B`, `NB` rows a block; at step 1
    /// by the blocks compiled for it (a step read from memory in the inner loop made the
    /// Winograd weight gradients' products 8% slower).
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn rows<const VA: usize, const NB: usize>(&self, i0: usize, n: usize) {
        if self.rows.step == 1 {
            self.rows_at::<VA, NB, true>(i0, n)
        } else {
            self.rows_at::<VA, NB, false>(i0, n)
        }
    }

    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn rows_at<const VA: usize, const NB: usize, const STEP1: bool>(&self, i0: usize, n: usize) {
        let mut j0 = 0;
        while j0 + NB <= n {
            self.block::<VA, NB, STEP1>(i0, j0);
            j0 += NB;
        }
        // the last rows: a block of their own count
        match n - j0 {
            0 => {}
            1 => self.block::<VA, 1, STEP1>(i0, j0),
            2 => self.block::<VA, 2, STEP1>(i0, j0),
            3 => self.block::<VA, 3, STEP1>(i0, j0),
            4 => self.block::<VA, 4, STEP1>(i0, j0),
            5 => self.block::<VA, 5, STEP1>(i0, j0),
            6 => self.block::<VA, 6, STEP1>(i0, j0),
            7 => self.block::<VA, 7, STEP1>(i0, j0),
            8 => self.block::<VA, 8, STEP1>(i0, j0),
            9 => self.block::<VA, 9, STEP1>(i0, j0),
            10 => self.block::<VA, 10, STEP1>(i0, j0),
            11 => self.block::<VA, 11, STEP1>(i0, j0),
            12 => self.block::<VA, 12, STEP1>(i0, j0),
            13 => self.block::<VA, 13, STEP1>(i0, j0),
            14 => self.block::<VA, 14, STEP1>(i0, j0),
            _ => self.block::<VA, 15, STEP1>(i0, j0),
        }
    }

    /// One register block: channels `i0 .. i0 + 16 VA` by rows `j0 .. j0 + N` of `B`,
    /// summed over every position of every line, then added to `C`.
    #[target_feature(enable = "avx512f")]
    #[inline]
    unsafe fn block<const VA: usize, const N: usize, const STEP1: bool>(&self, i0: usize, j0: usize) {
        let mut acc = [[_mm512_setzero_ps(); VA]; N];
        let mut ap = self.at.add(i0);
        for &lb in self.b_lo {
            // wrapping: a caller's `b` may lie before its buffer (`lanes.rs`), the rows never
            let rows: [*const f32; N] = std::array::from_fn(|j| self.b.wrapping_add(self.rows.offs[j0 + j] + lb));
            let step = if STEP1 { 1 } else { self.rows.step };
            for x in 0..self.w {
                let a: [__m512; VA] = std::array::from_fn(|v| _mm512_loadu_ps(ap.add(16 * v)));
                for (j, row) in rows.iter().enumerate() {
                    let bj = _mm512_set1_ps(*row.add(step * x));
                    for v in 0..VA {
                        acc[j][v] = _mm512_fmadd_ps(a[v], bj, acc[j][v]);
                    }
                }
                ap = ap.add(self.mp);
            }
        }
        for (j, acc) in acc.iter().enumerate() {
            let crow = self.rows.crows.map_or(j0 + j, |c| c[j0 + j]);
            let c = self.ct.add(crow * self.ldc + i0);
            for (v, &s) in acc.iter().enumerate() {
                let c = c.add(16 * v);
                _mm512_storeu_ps(c, _mm512_add_ps(_mm512_loadu_ps(c), s));
            }
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    #[test]
    fn transpose16_transposes() {
        if !super::super::kernel::available() {
            return;
        }
        let vals: Vec<f32> = (0..256).map(|v| v as f32).collect();
        unsafe {
            let rows: [__m512; 16] = std::array::from_fn(|i| _mm512_loadu_ps(vals[16 * i..].as_ptr()));
            let t = transpose16(&rows);
            for (x, v) in t.iter().enumerate() {
                let mut lanes = [0f32; 16];
                _mm512_storeu_ps(lanes.as_mut_ptr(), *v);
                assert!((0..16).all(|i| lanes[i] == vals[16 * i + x]), "column {x}: {lanes:?}");
            }
        }
    }

    /// Against a plain sum, over channel counts that leave partial vectors and blocks,
    /// row counts that leave partial row blocks, and lines of several lengths.
    #[test]
    fn matches_the_plain_sum() {
        if !super::super::kernel::available() {
            return;
        }
        let val = |i: usize| ((i * 7919) % 97) as f32 / 97.0 - 0.5;
        for (m, n, w, lines) in
            [(1, 1, 1, 1), (16, 7, 16, 2), (17, 13, 33, 3), (40, 2, 7, 4), (64, 25, 5, 2), (80, 9, 3, 1)]
        {
            let (lda, pitch) = (w * lines + 3, w + 2);
            let a: Vec<f32> = (0..m * lda).map(val).collect();
            let b: Vec<f32> = (0..n * pitch * lines + 5).map(|i| val(i + 11)).collect();
            let a_lo: Vec<usize> = (0..lines).map(|l| l * w + 1).collect();
            let b_lo: Vec<usize> = (0..lines).map(|l| l * pitch).collect();
            let b_offs: Vec<usize> =
                (0..n).map(|j| (j * pitch * lines + 5) % (n * pitch * lines + 5 - pitch * lines)).collect();
            let ldc = padded(m) + 16;
            let mut ct = vec![0.5f32; n * ldc];
            unsafe { outer_gemm(m, w, a.as_ptr(), lda, &a_lo, b.as_ptr(), &b_offs, &b_lo, ct.as_mut_ptr(), ldc) };
            for i in 0..m {
                for j in 0..n {
                    let mut want = 0.5f64;
                    for l in 0..lines {
                        for x in 0..w {
                            want += a[i * lda + a_lo[l] + x] as f64 * b[b_offs[j] + b_lo[l] + x] as f64;
                        }
                    }
                    let got = ct[j * ldc + i] as f64;
                    assert!((got - want).abs() < 1e-4, "{m}x{n} w{w}: c[{i},{j}] {got} vs {want}");
                }
            }
            // lanes past the padded channels are untouched
            assert!((0..n).all(|j| ct[j * ldc + padded(m)..(j + 1) * ldc].iter().all(|&v| v == 0.5)));
        }
    }
}
