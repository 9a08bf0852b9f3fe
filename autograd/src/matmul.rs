//! Matrix products through `matrixmultiply` (sgemm/dgemm on any strides, so transposed and
//! sliced views need no copy).
//!
//! The kernel itself runs on one thread; [`gemm`] splits large products by rows of the
//! output across the rayon pool in fixed chunks, so results depend only on the thread
//! count. Ops that already run in parallel (convolution tiles) call [`gemm_serial`].

use ndarray::{ArrayD, ArrayView2, ArrayViewD, ArrayViewMut2, Axis, Dimension, IxDyn};

use crate::broadcast::{broadcast_shape, sum_to_shape};
use crate::{Float, Var};

/// Products below this many multiply-adds run on one thread (splitting costs more).
const PARALLEL_MIN_WORK: usize = 1 << 21;

/// `c = alpha * a b + beta * c` for 2-D views of any layout, `a` [m,k], `b` [k,n],
/// `c` [m,n], split by rows of `c` over the rayon pool when large.
pub fn gemm<T: Float>(alpha: T, a: &ArrayView2<T>, b: &ArrayView2<T>, beta: T, c: &mut ArrayViewMut2<T>) {
    let (m, k) = a.dim();
    let n = b.dim().1;
    let threads = rayon::current_num_threads();
    if threads < 2 || m < 2 * 8 || m * k * n < PARALLEL_MIN_WORK {
        return gemm_serial(alpha, a, b, beta, c);
    }
    // Fixed chunking (a multiple of the 8-row micro-kernel): the split depends only on
    // the thread count.
    let rows = m.div_ceil(threads).div_ceil(8) * 8;
    let c_parts: Vec<_> = c.axis_chunks_iter_mut(ndarray::Axis(0), rows).collect();
    let a_parts: Vec<_> = a.axis_chunks_iter(ndarray::Axis(0), rows).collect();
    rayon::scope(|s| {
        for (mut cp, ap) in c_parts.into_iter().zip(a_parts) {
            s.spawn(move |_| gemm_serial(alpha, &ap, b, beta, &mut cp));
        }
    });
}

/// [`gemm`] on the calling thread only.
pub fn gemm_serial<T: Float>(alpha: T, a: &ArrayView2<T>, b: &ArrayView2<T>, beta: T, c: &mut ArrayViewMut2<T>) {
    let (m, k) = a.dim();
    let (k2, n) = b.dim();
    assert!(k == k2 && c.dim() == (m, n), "gemm: [{m},{k}] x [{k2},{n}] into {:?}", c.dim());
    let (sa, sb, sc) = (a.strides(), b.strides(), c.strides());
    let (rsc, csc) = (sc[0], sc[1]);
    // SAFETY: the views address m*k, k*n and m*n elements with exactly these strides, and
    // `c` is a unique mutable view, so it cannot alias `a` or `b`.
    unsafe {
        T::gemm(m, k, n, alpha, a.as_ptr(), sa[0], sa[1], b.as_ptr(), sb[0], sb[1], beta, c.as_mut_ptr(), rsc, csc)
    }
}

/// Index the leading (batch) axes of a view with a multi-index.
fn batch_item<'a, T>(mut v: ArrayViewD<'a, T>, idx: &[usize]) -> ArrayView2<'a, T> {
    for &i in idx {
        v = v.index_axis_move(Axis(0), i);
    }
    v.into_dimensionality().expect("2-D matrix")
}

/// The view with its last two axes swapped when `tr`.
fn last_two_transposed<T>(mut v: ArrayViewD<'_, T>, tr: bool) -> ArrayViewD<'_, T> {
    if tr {
        let n = v.ndim();
        v.swap_axes(n - 2, n - 1);
    }
    v
}

/// Batched product with broadcast batch axes: `a` [.., m, k] x `b` [.., k, n] -> [.., m, n].
/// `ta`/`tb` read the last two axes of an operand transposed.
fn bmm<T: Float>(a: &ArrayD<T>, ta: bool, b: &ArrayD<T>, tb: bool) -> ArrayD<T> {
    let (av, bv) = (last_two_transposed(a.view(), ta), last_two_transposed(b.view(), tb));
    let (na, nb) = (av.ndim(), bv.ndim());
    assert!(na >= 2 && nb >= 2, "matmul: operands need 2 or more axes, got {:?} and {:?}", a.shape(), b.shape());
    let (m, k) = (av.shape()[na - 2], av.shape()[na - 1]);
    let (k2, n) = (bv.shape()[nb - 2], bv.shape()[nb - 1]);
    assert_eq!(k, k2, "matmul: inner sizes differ in {:?} x {:?}", av.shape(), bv.shape());
    let batch = broadcast_shape("matmul", &av.shape()[..na - 2], &bv.shape()[..nb - 2]);
    let full = |mut s: Vec<usize>, r, c| {
        s.extend([r, c]);
        s
    };
    let av = av.broadcast(IxDyn(&full(batch.clone(), m, k))).expect("batch broadcast");
    let bv = bv.broadcast(IxDyn(&full(batch.clone(), k, n))).expect("batch broadcast");
    let mut out = ArrayD::zeros(IxDyn(&full(batch.clone(), m, n)));
    let rows = m * n;
    for (i, idx) in ndarray::indices(IxDyn(&batch)).into_iter().enumerate() {
        let idx = idx.slice().to_vec();
        let (ai, bi) = (batch_item(av.view(), &idx), batch_item(bv.view(), &idx));
        let flat = out.as_slice_mut().expect("fresh array is contiguous");
        let mut ci = ArrayViewMut2::from_shape((m, n), &mut flat[i * rows..(i + 1) * rows]).expect("shape");
        gemm(T::one(), &ai, &bi, T::zero(), &mut ci);
    }
    out
}

impl<T: Float> Var<T> {
    /// Matrix product over the last two axes, batch axes broadcast:
    /// `[.., m, k] x [.., k, n] -> [.., m, n]`.
    pub fn matmul(&self, other: &Var<T>) -> Var<T> {
        let y = bmm(self.value(), false, other.value(), false);
        let (a, b) = (self.shared(), other.shared());
        self.graph().op("matmul", y, &[self, other], move |g, need| {
            // dA = G B^T, dB = A^T G, each summed over broadcast batch axes.
            let ga = need[0].then(|| sum_to_shape(bmm(&g, false, &b, true), a.shape()));
            let gb = need[1].then(|| sum_to_shape(bmm(&a, true, &g, false), b.shape()));
            vec![ga, gb]
        })
    }
}
