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
/// results in group order.
pub fn for_groups<R: Send>(n: usize, f: impl Fn(usize, std::ops::Range<usize>) -> R + Sync) -> Vec<R> {
    use rayon::prelude::*;
    let rs = ranges(n, rayon::current_num_threads());
    rs.into_par_iter().enumerate().map(|(g, r)| f(g, r)).collect()
}

/// `f(i)` for every `i` in `0..n`, in parallel over fixed groups; results in index order.
pub fn map_indices<R: Send>(n: usize, f: impl Fn(usize) -> R + Sync) -> Vec<R> {
    for_groups(n, |_, r| r.map(&f).collect::<Vec<R>>()).into_iter().flatten().collect()
}
