//! The f32 weight-gradient kernel on AVX-512 or AVX2 (`simd/`): `C[i, j] += sum_k A[i, k] B[j, k]`, both
//! operands read in place as rows of runs ("lines") of `w` consecutive values:
//! ```text
//! C[i ldc + j] += sum_l sum_{x < w} a[i lda + a_lo[l] + x] * b[b_offs[j] + b_lo[l] + x]
//! ```
//! A weight gradient sums over positions, which lie along both operands' rows: the output
//! gradient's (`A`, one row per output channel) and the input's under each kernel tap
//! (`B`, one row per tap, each line a run of the phase-split input; see `phase.rs`), or
//! Winograd's transformed `V` and `D` (one line of tiles). A general GEMM wants the sum
//! axis across its packed panels, so it first copies both operands (and the columns
//! before that, `kvol` copies of the input); here the lanes run along the sum and nothing
//! is copied.
//!
//! Register block: 4 rows of `A` by 4 of `B`, 16 accumulators of 16 lanes, 8 loads per 16
//! multiply-adds (on AVX2, 2 by 2). At the end of the lines the 16 accumulators are summed
//! across their lanes in one transposing tree (45 instructions for the 16 sums; the same
//! tree per vector on AVX2, so the same bits). Every sum runs in a
//! fixed order (lanes, then the tree), so results do not depend on threads.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::{_mm_add_ps, _mm_loadu_ps, _mm_storeu_ps};

#[cfg(target_arch = "x86_64")]
use super::simd::{self, Isa, Kernel};

/// Rows of `A` and of `B` per register block.
const MB: usize = 4;
/// Rows of `A` per group (see [`dot_gemm_avx512`]): 16 rows of a 256-position tile are
/// 16 KB, a third of L1.
const GROUP: usize = 16;

/// `c[i * ldc + j] += sum_l sum_{x < w} a[i * lda + a_lo[l] + x] * b[b_offs[j] + b_lo[l] + x]`
/// for `i < m`, `j < b_offs.len()`.
///
/// # Safety
/// [`super::kernel::available`] must be true; every `a` and `b` index above is valid for
/// reads, and `c` for reads and writes at `i * ldc + j`, with no other thread touching it.
#[cfg(target_arch = "x86_64")]
#[allow(clippy::too_many_arguments)]
pub unsafe fn dot_gemm(
    m: usize,
    w: usize,
    a: *const f32,
    lda: usize,
    a_lo: &[usize],
    b: *const f32,
    b_offs: &[usize],
    b_lo: &[usize],
    c: *mut f32,
    ldc: usize,
) {
    assert_eq!(a_lo.len(), b_lo.len(), "one A and one B offset per line");
    if m == 0 || w == 0 || b_offs.is_empty() {
        return;
    }
    simd::run(DotGemm { m, w, a, lda, a_lo, b, b_offs, b_lo, c, ldc })
}

/// The kernel's stand-in off x86-64, where no caller reaches it (see `kernel.rs`).
///
/// # Safety
/// Never called: callers check [`super::kernel::enabled`] first.
#[cfg(not(target_arch = "x86_64"))]
#[allow(clippy::too_many_arguments)]
pub unsafe fn dot_gemm(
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

/// [`dot_gemm`]'s arguments, for [`simd::run`].
#[cfg(target_arch = "x86_64")]
struct DotGemm<'a> {
    m: usize,
    w: usize,
    a: *const f32,
    lda: usize,
    a_lo: &'a [usize],
    b: *const f32,
    b_offs: &'a [usize],
    b_lo: &'a [usize],
    c: *mut f32,
    ldc: usize,
}

#[cfg(target_arch = "x86_64")]
impl Kernel for DotGemm<'_> {
    type Out = ();
    /// Blocks of [`MB`] x [`MB`] on AVX-512, of 2 x 2 on AVX2 (16 registers of 8 lanes
    /// hold a quarter of the accumulators).
    #[inline(always)]
    unsafe fn run<I: Isa>(self) {
        if I::WIDE {
            self.blocks::<I, MB>()
        } else {
            self.blocks::<I, 2>()
        }
    }
}

#[cfg(target_arch = "x86_64")]
impl DotGemm<'_> {
    #[inline(always)]
    unsafe fn blocks<I: Isa, const B: usize>(&self) {
        let DotGemm { m, w, a, lda, a_lo, b, b_offs, b_lo, c, ldc } = *self;
        let n = b_offs.len();
        // lane masks of the 16-wide steps along a line: all full but the last
        let steps = w.div_ceil(16);
        let last = I::mask(simd::first(w - 16 * (steps - 1)));
        let full = I::mask(0xffff);
        // A's rows in groups of [`GROUP`]: a group's lines stay in L1 while every block of B
        // passes, and each block of B, loaded once per group, serves the group's blocks
        for ig in (0..m).step_by(GROUP) {
            for j0 in (0..n).step_by(B) {
                // rows past the end repeat the last one (valid to read); their sums are dropped
                let rb: [*const f32; B] = std::array::from_fn(|j| b.add(b_offs[(j0 + j).min(n - 1)]));
                for i0 in (ig..(ig + GROUP).min(m)).step_by(B) {
                    let ra: [*const f32; B] = std::array::from_fn(|i| a.add((i0 + i).min(m - 1) * lda));
                    let mut acc = [[I::zero(); B]; B];
                    for (&la, &lb) in a_lo.iter().zip(b_lo) {
                        for s in 0..steps {
                            let k = 16 * s;
                            let mask = if s + 1 == steps { last } else { full };
                            let mut bv = [I::zero(); B];
                            for (j, v) in bv.iter_mut().enumerate() {
                                *v = I::load_m(mask, rb[j].add(lb + k));
                            }
                            for i in 0..B {
                                let av = I::load_m(mask, ra[i].add(la + k));
                                for j in 0..B {
                                    acc[i][j] = I::fmadd(av, bv[j], acc[i][j]);
                                }
                            }
                        }
                    }
                    let (rows, cols) = (B.min(m - i0), B.min(n - j0));
                    let row = |i: usize| c.add((i0 + i) * ldc + j0);
                    if B == 4 {
                        // row i's four sums are block i: added to C's row as one 4-wide
                        // vector where the block is whole (through memory, a 512-bit store
                        // read back in 128-bit parts stalls on store forwarding)
                        let sums = I::lane_sums16(&std::array::from_fn(|q| acc[q / 4][q % 4]));
                        if cols == 4 {
                            for (i, &s) in sums.iter().enumerate().take(rows) {
                                _mm_storeu_ps(row(i), _mm_add_ps(_mm_loadu_ps(row(i)), s));
                            }
                            continue;
                        }
                        let mut v = [0f32; 16];
                        for (i, &s) in sums.iter().enumerate() {
                            _mm_storeu_ps(v[4 * i..].as_mut_ptr(), s);
                        }
                        add_sums(&v, 4, rows, cols, row);
                    } else {
                        let mut v = [0f32; 4];
                        let four: [I::V; 4] = std::array::from_fn(|q| acc[q / 2][q % 2]);
                        _mm_storeu_ps(v.as_mut_ptr(), I::lane_sums4(&four));
                        add_sums(&v, 2, rows, cols, row);
                    }
                }
            }
        }
    }
}

/// `row(i)[j] += v[i per + j]` for `i < rows`, `j < cols`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn add_sums(v: &[f32], per: usize, rows: usize, cols: usize, row: impl Fn(usize) -> *mut f32) {
    for i in 0..rows {
        for j in 0..cols {
            *row(i).add(j) += v[i * per + j];
        }
    }
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::*;

    /// Against a plain sum, over sizes that leave partial blocks and partial lane steps.
    #[test]
    fn matches_the_plain_sum() {
        if !super::super::kernel::available() {
            return;
        }
        let val = |i: usize| ((i * 7919) % 97) as f32 / 97.0 - 0.5;
        for (m, n, w, lines) in [(1, 1, 1, 1), (5, 7, 16, 2), (4, 4, 33, 3), (9, 2, 7, 4), (3, 13, 48, 1)] {
            let (lda, pitch) = (w * lines + 3, w + 2);
            let a: Vec<f32> = (0..m * lda).map(val).collect();
            let b: Vec<f32> = (0..n * pitch * lines + 5).map(|i| val(i + 11)).collect();
            let a_lo: Vec<usize> = (0..lines).map(|l| l * w + 1).collect();
            let b_lo: Vec<usize> = (0..lines).map(|l| l * pitch).collect();
            let b_offs: Vec<usize> =
                (0..n).map(|j| (j * pitch * lines + 5) % (n * pitch * lines + 5 - pitch * lines)).collect();
            let mut c = vec![0.5f32; m * n];
            unsafe { dot_gemm(m, w, a.as_ptr(), lda, &a_lo, b.as_ptr(), &b_offs, &b_lo, c.as_mut_ptr(), n) };
            for i in 0..m {
                for j in 0..n {
                    let mut want = 0.5f64;
                    for l in 0..lines {
                        for x in 0..w {
                            want += a[i * lda + a_lo[l] + x] as f64 * b[b_offs[j] + b_lo[l] + x] as f64;
                        }
                    }
                    assert!(
                        (c[i * n + j] as f64 - want).abs() < 1e-4,
                        "{m}x{n} w{w}: c[{i},{j}] {} vs {want}",
                        c[i * n + j]
                    );
                }
            }
        }
    }
}
