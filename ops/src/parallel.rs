//! Fixed-chunk parallelism: work is split into as many contiguous groups as the rayon pool
//! has threads, independent of timing, so a given thread count always computes (and
//! sums) in the same order, bit for bit.

/// A raw pointer that may be shared across threads; the caller guarantees that the
/// threads write disjoint elements.
#[derive(Clone, Copy)]
pub struct SharedMut<T>(pub *mut T);
unsafe impl<T: Send> Send for SharedMut<T> {}
unsafe impl<T: Send> Sync for SharedMut<T> {}

impl<T> SharedMut<T> {
    /// The pointer. A method (not the field) so that closures capture the whole wrapper,
    /// which is `Send`, rather than the bare pointer.
    #[inline(always)]
    pub fn get(self) -> *mut T {
        self.0
    }

    /// `len` elements from `offset`, possibly not yet written (see [`written`]).
    ///
    /// # Safety
    /// The range lies in the allocation, and no other thread touches it meanwhile.
    #[inline(always)]
    pub unsafe fn uninit<'a>(self, offset: usize, len: usize) -> &'a mut [std::mem::MaybeUninit<T>] {
        std::slice::from_raw_parts_mut(self.0.add(offset) as *mut std::mem::MaybeUninit<T>, len)
    }
}

/// A vector of `n` elements that `fill` writes in full through the pointer it is given
/// (in parallel, disjoint parts per thread): an output about to be overwritten is not
/// zeroed first, which would be one more pass over memory.
///
/// # Safety
/// `fill` must write every one of the `n` elements and read none before writing it.
pub unsafe fn written<T>(n: usize, fill: impl FnOnce(SharedMut<T>)) -> Vec<T> {
    let mut v = Vec::with_capacity(n);
    fill(SharedMut(v.as_mut_ptr()));
    v.set_len(n);
    v
}

/// Splits `0..n` into `groups` contiguous ranges (the first ones one longer).
pub fn ranges(n: usize, groups: usize) -> Vec<std::ops::Range<usize>> {
    let groups = groups.max(1).min(n.max(1));
    let (q, r) = (n / groups, n % groups);
    let mut start = 0;
    (0..groups)
        .map(|g| {
            let len = q + usize::from(g < r);
            let range = start..start + len;
            start += len;
            range
        })
        .collect()
}

/// Runs `f(group, range)` for the fixed groups of `0..n` in parallel and returns the
/// results in group order. Each group runs in [`autograd::simd::vectorised`]: pass `f`
/// as `#[inline(always)] |g, range| ...` and its loops are compiled for the CPU's widest
/// vector unit (without the attribute `f` stays a call of its own, compiled for baseline
/// x86-64).
pub fn for_groups<R: Send>(n: usize, f: impl Fn(usize, std::ops::Range<usize>) -> R + Sync) -> Vec<R> {
    use rayon::prelude::*;
    let rs = ranges(n, rayon::current_num_threads());
    rs.into_par_iter()
        .enumerate()
        .map(|(g, r)| {
            autograd::simd::vectorised(
                #[inline(always)]
                || f(g, r),
            )
        })
        .collect()
}

/// `f(i)` for every `i` in `0..n`, in parallel over fixed groups; results in index order.
/// As with [`for_groups`], an `#[inline(always)]` closure is compiled for the vector unit.
pub fn map_indices<R: Send>(n: usize, f: impl Fn(usize) -> R + Sync) -> Vec<R> {
    // each call in its own vectorised frame: `f` is then inlined into, and compiled for,
    // the CPU's vector unit (`for_groups`' frame would see only a call through `&f`)
    for_groups(n, |_, r| {
        r.map(|i| {
            autograd::simd::vectorised(
                #[inline(always)]
                || f(i),
            )
        })
        .collect::<Vec<R>>()
    })
    .into_iter()
    .flatten()
    .collect()
}
