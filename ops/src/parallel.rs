//! Fixed-chunk parallelism: work is split into as many contiguous groups as the rayon pool
//! has threads, independent of timing, so a given thread count always computes (and
//! sums) in the same order, bit for bit.

/// A raw pointer that may be shared across threads; the caller guarantees that the
/// threads write disjoint elements. Copy for any `T` (a derive would ask `T: Copy`), so
/// that it points at non-`Copy` elements too.
pub struct SharedMut<T>(pub *mut T);

impl<T> Clone for SharedMut<T> {
    fn clone(&self) -> Self {
        *self
    }
}

impl<T> Copy for SharedMut<T> {}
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

thread_local! {
    /// This thread's kernel scratch (see [`Scratch`]).
    static SCRATCH: std::cell::Cell<Vec<f32>> = const { std::cell::Cell::new(Vec::new()) };
}

/// `n` f32s of this thread's kernel scratch, given back when dropped: kept between calls,
/// so a kernel's working buffers (the Winograd paths' transformed tiles and products, some
/// hundred KB per call and thread) are neither allocated nor zeroed every time. The
/// values are whatever an earlier call left (zeros at first), so the user must write each
/// value before reading it; they never depend on anything but that. A second scratch
/// taken while one is out gets a buffer of its own, and the larger of the two is kept.
///
/// Measured against zeroed buffers of their own (alternating in one process, 2 threads,
/// median of 25, AVX2): `conv3d_fwd_bwd`'s shape 41.3 -> 37.7 and 38.6 -> 36.7 ms,
/// `conv_transpose3d_fwd_bwd`'s 40.4 -> 38.2 and 55.2 -> 52.7 ms (the stride-2
/// Winograd forward), the 2-D forward at 128 channels 3.99 -> 3.89 and 3.67 -> 3.54 ms.
pub struct Scratch {
    buf: Vec<f32>,
    n: usize,
}

impl Scratch {
    /// `n` values of this thread's scratch (zeros past what earlier calls used).
    pub fn take(n: usize) -> Scratch {
        let mut buf = SCRATCH.with(|s| s.take());
        if buf.len() < n {
            buf.resize(n, 0.0);
        }
        Scratch { buf, n }
    }
}

impl std::ops::Deref for Scratch {
    type Target = [f32];
    fn deref(&self) -> &[f32] {
        &self.buf[..self.n]
    }
}

impl std::ops::DerefMut for Scratch {
    fn deref_mut(&mut self) -> &mut [f32] {
        &mut self.buf[..self.n]
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let buf = std::mem::take(&mut self.buf);
        SCRATCH.with(|s| {
            let other = s.take();
            s.set(if other.len() > buf.len() { other } else { buf });
        });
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

/// How many groups [`for_groups`] splits `0..n` into (one per thread, at most `n`, at
/// least one): for buffers that the caller allocates, one part per group.
pub fn groups(n: usize) -> usize {
    rayon::current_num_threads().max(1).min(n.max(1))
}

/// Runs `f(group, range)` for the fixed groups of `0..n` in parallel and returns the
/// results in group order. Each group runs in [`autograd::simd::vectorised`]: pass `f`
/// as `#[inline(always)] |g, range| ...` and its loops are compiled for the CPU's widest
/// vector unit (without the attribute `f` stays a call of its own, compiled for baseline
/// x86-64).
pub fn for_groups<R: Send>(n: usize, f: impl Fn(usize, std::ops::Range<usize>) -> R + Sync) -> Vec<R> {
    use rayon::prelude::*;
    let rs = ranges(n, rayon::current_num_threads());
    debug_assert_eq!(rs.len(), groups(n));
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

/// `f(group, range, part)` for the fixed groups of `0..n` in parallel ([`for_groups`]),
/// each adding into a part of `len` zeros of its own; then the parts added up in group
/// order (the same bits for a given thread count). The parts are allocated and freed here,
/// on the calling thread: a buffer that a worker thread allocates and another thread frees
/// waits for the worker to collect it before the allocator can reuse it (with one part
/// allocated in each group, the training steps' peak RSS was up to 20 MB higher).
pub fn group_sums(n: usize, len: usize, f: impl Fn(usize, std::ops::Range<usize>, &mut [f32]) + Sync) -> Vec<f32> {
    let mut parts = vec![0f32; groups(n) * len];
    let pp = SharedMut(parts.as_mut_ptr());
    for_groups(n, |g, range| {
        // SAFETY: group g's own part, inside `parts` (one part per group)
        let part = unsafe { std::slice::from_raw_parts_mut(pp.get().add(g * len), len) };
        f(g, range, part)
    });
    let (sum, rest) = parts.split_at_mut(len);
    for p in rest.chunks_exact(len) {
        sum.iter_mut().zip(p).for_each(|(a, &b)| *a += b);
    }
    parts.truncate(len);
    parts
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

#[cfg(test)]
mod tests {
    use super::Scratch;

    /// A scratch is the length asked for, its buffer comes back for the next one on the
    /// thread (with what was written), a second one taken meanwhile is a buffer of its
    /// own, and the larger of the two is kept.
    #[test]
    fn scratch_is_reused_and_nested_ones_are_apart() {
        let at = {
            let mut a = Scratch::take(1000);
            assert_eq!(a.len(), 1000);
            a.fill(7.0);
            a.as_ptr()
        };
        {
            let b = Scratch::take(10);
            assert_eq!((b.len(), b.as_ptr(), b[9]), (10, at, 7.0));
            let mut c = Scratch::take(5000);
            assert_ne!(c.as_ptr(), at);
            c.fill(1.0);
        }
        let d = Scratch::take(4000);
        assert_eq!((d.len(), d[3999]), (4000, 1.0), "the larger buffer is the one kept");
    }
}
