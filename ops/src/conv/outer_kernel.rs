//! The f32 weight-gradient kernel on AVX-512 or AVX2 (`simd/`) for 16 or more output channels: the same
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
use super::simd::{self, block_tail, register_block, Isa, Kernel};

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
    simd::run(Transpose { at: at.as_mut_ptr(), mp, m, w, a, lda, a_lo });
    // SAFETY: `transpose` wrote every value
    at.set_len(a_lo.len() * w * mp);
    simd::run(Job { w, at: at.as_ptr(), mp, b, rows, b_lo, ct, ldc });
}

/// `at[(l w + x) mp + i] = a[i lda + a_lo[l] + x]` for every line `l`, position `x < w`
/// and channel `i < mp`, 0 for `i >= m`: blocks of 16 channels by 16 positions loaded as
/// 16 vectors and transposed in registers (a scalar transpose took about a fifth of a 1x1
/// convolution's weight gradient at 128 input channels: 0.34 against 0.28 ms).
#[cfg(target_arch = "x86_64")]
struct Transpose<'a> {
    at: *mut f32,
    mp: usize,
    m: usize,
    w: usize,
    a: *const f32,
    lda: usize,
    a_lo: &'a [usize],
}

#[cfg(target_arch = "x86_64")]
impl Kernel for Transpose<'_> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let Transpose { at, mp, m, w, a, lda, a_lo } = self;
        for (l, &lo) in a_lo.iter().enumerate() {
            let block = at.add(l * w * mp);
            for i0 in (0..mp).step_by(16) {
                for x0 in (0..w).step_by(16) {
                    let cols = (w - x0).min(16);
                    let mask = I::mask(simd::first(cols));
                    let mut rows = [const { std::mem::MaybeUninit::<I::V>::uninit() }; 16];
                    let live = m.saturating_sub(i0);
                    for (i, r) in rows.iter_mut().enumerate() {
                        r.write(if i < live { I::load_m(mask, a.add((i0 + i) * lda + lo + x0)) } else { I::zero() });
                    }
                    // SAFETY: all 16 written above
                    let t = I::transpose16(&simd::assume_init(rows));
                    for (x, v) in t.iter().enumerate().take(cols) {
                        I::store(block.add((x0 + x) * mp + i0), *v);
                    }
                }
            }
        }
    }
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
impl Kernel for Job<'_> {
    type Out = ();
    /// Every register block: channel blocks of up to [`VMAX`] vectors (one on AVX2), each
    /// across all of `B`'s rows in blocks of as many as keep 24 accumulators (6 vectors,
    /// 12 registers, on AVX2).
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        let n = self.rows.offs.len();
        let vecs = self.mp / 16;
        // on AVX2 one vector at a time (`register_block`)
        let vmax = if I::WIDE { VMAX } else { 1 };
        let mut v0 = 0;
        while v0 < vecs {
            let va = (vecs - v0).min(vmax);
            let i0 = 16 * v0;
            register_block!(I::WIDE, va, |VA, NB| self.rows::<I, VA, NB>(i0, n));
            v0 += va;
        }
    }
}

#[cfg(target_arch = "x86_64")]
impl Job<'_> {
    /// Channels `i0 .. i0 + 16 VA` against every row of `B`, `NB` rows a block; at step 1
    /// by the blocks compiled for it (a step read from memory in the inner loop made the
    /// Winograd weight gradients' products 8% slower).
    #[inline(always)]
    unsafe fn rows<I: Isa, const VA: usize, const NB: usize>(&self, i0: usize, n: usize) {
        if self.rows.step == 1 {
            self.rows_at::<I, VA, NB, true>(i0, n)
        } else {
            self.rows_at::<I, VA, NB, false>(i0, n)
        }
    }

    #[inline(always)]
    unsafe fn rows_at<I: Isa, const VA: usize, const NB: usize, const STEP1: bool>(&self, i0: usize, n: usize) {
        let mut j0 = 0;
        while j0 + NB <= n {
            self.block::<I, VA, NB, STEP1>(i0, j0);
            j0 += NB;
        }
        // the last rows: a block of their own count (fewer than NB)
        block_tail!(n - j0, NB, |R| self.block::<I, VA, R, STEP1>(i0, j0));
    }

    /// One register block: channels `i0 .. i0 + 16 VA` by rows `j0 .. j0 + N` of `B`,
    /// summed over every position of every line, then added to `C`.
    #[inline(always)]
    unsafe fn block<I: Isa, const VA: usize, const N: usize, const STEP1: bool>(&self, i0: usize, j0: usize) {
        let mut acc = [[I::zero(); VA]; N];
        let mut ap = self.at.add(i0);
        for &lb in self.b_lo {
            // wrapping: a caller's `b` may lie before its buffer (`lanes.rs`), the rows never
            let rows: [*const f32; N] = std::array::from_fn(|j| self.b.wrapping_add(self.rows.offs[j0 + j] + lb));
            let step = if STEP1 { 1 } else { self.rows.step };
            for x in 0..self.w {
                let mut a = [I::zero(); VA];
                for (v, a) in a.iter_mut().enumerate() {
                    *a = I::load(ap.add(16 * v));
                }
                for (j, row) in rows.iter().enumerate() {
                    let bj = I::splat(*row.add(step * x));
                    for v in 0..VA {
                        acc[j][v] = I::fmadd(a[v], bj, acc[j][v]);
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
                I::store(c, I::add(I::load(c), s));
            }
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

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
