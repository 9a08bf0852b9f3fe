//! Elementwise maps over large arrays in parallel: the array's values in as many
//! contiguous chunks as the rayon pool has threads, each chunk in the vectorised frame
//! ([`crate::simd::vectorised`]). Every value is computed by the same function whatever
//! the split, so results do not depend on the thread count.

use ndarray::ArrayD;
use rayon::prelude::*;

use crate::Float;

/// Fewest values worth splitting: below, one thread does it (a rayon job costs a few
/// microseconds).
const MIN_PARALLEL: usize = 1 << 15;

/// The chunk length for `n` values over the pool.
fn chunk(n: usize) -> usize {
    n.div_ceil(rayon::current_num_threads().max(1)).max(1)
}

/// `f` of every value of `x`, into a new array of `x`'s shape (standard layout).
pub fn map<T: Float>(x: &ArrayD<T>, f: impl Fn(T) -> T + Sync) -> ArrayD<T> {
    let xs = x.as_standard_layout();
    let src = xs.as_slice().expect("standard layout");
    if src.len() < MIN_PARALLEL {
        return x.mapv(f);
    }
    let mut out: Vec<T> = Vec::with_capacity(src.len());
    let dst = &mut out.spare_capacity_mut()[..src.len()];
    let len = chunk(src.len());
    dst.par_chunks_mut(len).zip(src.par_chunks(len)).for_each(|(d, s)| {
        crate::simd::vectorised(
            #[inline(always)]
            || {
                for (o, &v) in d.iter_mut().zip(s) {
                    o.write(f(v));
                }
            },
        )
    });
    // SAFETY: the chunks above wrote every one of the src.len() values
    unsafe { out.set_len(src.len()) };
    ArrayD::from_shape_vec(x.raw_dim(), out).expect("x's shape")
}

/// `g[i] = f(g[i], s[i])` for arrays of one shape, `g` in place.
pub fn zip_in_place<T: Float>(g: &mut ArrayD<T>, s: &ArrayD<T>, f: impl Fn(T, T) -> T + Sync) {
    assert_eq!(g.shape(), s.shape(), "zip_in_place: shapes differ");
    let ss = s.as_standard_layout();
    match (g.as_slice_mut(), ss.as_slice()) {
        (Some(gd), Some(sd)) if gd.len() >= MIN_PARALLEL => {
            let len = chunk(gd.len());
            gd.par_chunks_mut(len).zip(sd.par_chunks(len)).for_each(|(a, b)| {
                crate::simd::vectorised(
                    #[inline(always)]
                    || {
                        for (x, &y) in a.iter_mut().zip(b) {
                            *x = f(*x, y);
                        }
                    },
                )
            });
        }
        _ => ndarray::Zip::from(g).and(s).for_each(|a, &b| *a = f(*a, b)),
    }
}

/// `f(a[i], b[i])` for arrays of one shape, into a new array of that shape: the binary
/// ops' common case, in parallel like [`map`] when both are in standard layout.
pub fn zip_map<T: Float>(a: &ArrayD<T>, b: &ArrayD<T>, f: impl Fn(T, T) -> T + Sync) -> ArrayD<T> {
    assert_eq!(a.shape(), b.shape(), "zip_map: shapes differ");
    // strided operands go through ndarray's zip as they lie (a standard-layout copy of each
    // would cost memory for the time of the op)
    let (Some(sa), Some(sb)) = (a.as_slice(), b.as_slice()) else {
        return ndarray::Zip::from(a).and(b).map_collect(|&x, &y| f(x, y));
    };
    if sa.len() < MIN_PARALLEL {
        return ndarray::Zip::from(a).and(b).map_collect(|&x, &y| f(x, y));
    }
    let mut out: Vec<T> = Vec::with_capacity(sa.len());
    let dst = &mut out.spare_capacity_mut()[..sa.len()];
    let len = chunk(sa.len());
    dst.par_chunks_mut(len).zip(sa.par_chunks(len).zip(sb.par_chunks(len))).for_each(|(d, (x, y))| {
        crate::simd::vectorised(
            #[inline(always)]
            || {
                for (o, (&x, &y)) in d.iter_mut().zip(x.iter().zip(y)) {
                    o.write(f(x, y));
                }
            },
        )
    });
    // SAFETY: the chunks above wrote every one of the sa.len() values
    unsafe { out.set_len(sa.len()) };
    ArrayD::from_shape_vec(a.raw_dim(), out).expect("a's shape")
}
