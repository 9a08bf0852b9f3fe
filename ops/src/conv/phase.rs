//! f32 convolutions of any stride and dilation without im2col or col2im: the forward and
//! the input gradient of a strided convolution (which is also a strided transposed
//! convolution's forward) on the tile kernel (`kernel.rs`), the weight gradient on the
//! outer-product or the dot kernel (`outer_kernel.rs`, `dot_kernel.rs`), all three
//! reading the input split into its phases. Strided forwards and weight gradients of 32
//! or more output channels and 64 or more taps take the lane kernel instead, which reads
//! the input unsplit (`lanes.rs`).
//!
//! **Phases.** Along an axis of stride `s`, output `o` under tap `t` reads the padded
//! input at `s o + d t = s (o + q_t) + r_t` with `q_t = d t / s`, `r_t = d t % s`. Split
//! the padded input into its `s` phases (`phase r, index q` = padded sample `s q + r`)
//! and every tap reads consecutive samples of one phase for consecutive outputs: the
//! kernel's "column rows" are pointers into the split input, as in the stride-1 case,
//! and no sample is copied `kvol` times. The split is one pass over the input.
//!
//! **Input gradient.** `dx[i] = sum_{o, t: s o + d t = i + p} w[t] dy[o]`. Write
//! `i + p = s a + r` (`0 <= r < s`): the taps that reach `i` are those with `d t % s = r`,
//! and each reads `dy[a - e_t]`, `e_t = d t / s`. So the inputs of one phase `r` (every
//! `s`-th input) are a stride-1 convolution of `dy` with that phase's taps, flipped: one
//! kernel call per line of the phase, written back every `s`-th input. Each input belongs
//! to one phase and one line, so every value is written once, in a fixed order (the
//! transposed convolution's col2im summed `kvol` partial columns into each value).
//!
//! **Short lines.** The kernel works on 32 positions at a time (16 in a tail). Where an
//! output line is much shorter (8 or so at the coarse scales of the hourglasses) a call
//! takes several consecutive rows at once: the split input's rows are contiguous, so the
//! columns between the rows' ends are computed too and dropped ([`rows_per_call`]).
//!
//! **Weight gradient.** `dw[co, ci, t] = sum_o dy[co, o] x_split[ci, phase(t), o + q_t]`:
//! per output line, row `co` of `dy` against the split input's run under each tap, which
//! the kernels read where they lie (no column matrix).

use super::geometry::Geom;
use crate::parallel::{for_groups, SharedMut};

/// The taps' row offsets of one call, with the broken variant's change applied.
fn finish(mut offs: Vec<usize>) -> Vec<usize> {
    finish_taps(&mut offs);
    offs
}

/// The broken variant's change to one call's taps (see [`set_broken`]), for every kernel
/// that reads its taps from a list: the last one dropped.
pub(super) fn finish_taps<T>(offs: &mut Vec<T>) {
    if super::knobs::get().broken_phase {
        offs.pop();
    }
}

/// Where [`split`] puts the phases: inside each channel (`[B, c, phases, q..]`, the
/// kernels' layout here) or outside the channels (`[B, phases, c, q..]`: every phase an
/// image of its own, for `dilated.rs`).
#[derive(Clone, Copy, PartialEq, Eq)]
pub(crate) enum Layout {
    PhasesInChannels,
    PhasesAsImages,
}

/// `x [B, c, n]` split into phases along every axis: phase `r`, index `q` holds
/// `x[b, c, s q + r - lo]` per axis, 0 outside `x`; `s` phases of `q` samples per axis,
/// laid out as `layout` says. Borrowed when that is `x` itself (stride 1, no padding).
pub(crate) fn split<'a>(
    x: &'a [f32],
    (batch, c): (usize, usize),
    n: [usize; 3],
    lo: [usize; 3],
    s: [usize; 3],
    q: [usize; 3],
    layout: Layout,
) -> std::borrow::Cow<'a, [f32]> {
    if s == [1; 3] && lo == [0; 3] && q == n {
        return std::borrow::Cow::Borrowed(x);
    }
    let (pin, qvol, nph) = (n.iter().product::<usize>(), q.iter().product::<usize>(), s.iter().product::<usize>());
    // the first value of phase r of plane (b, ci)
    let at = move |pl: usize, r: usize| match layout {
        Layout::PhasesInChannels => (pl * nph + r) * qvol,
        Layout::PhasesAsImages => (((pl / c) * nph + r) * c + pl % c) * qvol,
    };
    // SAFETY: plane pl writes its phases' blocks of the output, every element of them
    // (every q-row and column of every phase); the planes' blocks are disjoint
    let out = unsafe {
        crate::parallel::written(batch * c * nph * qvol, |op: SharedMut<f32>| {
            for_groups(
                batch * c,
                #[inline(always)]
                |_, range| {
                    for pl in range {
                        for r in 0..nph {
                            let rr = [r / (s[1] * s[2]), (r / s[2]) % s[1], r % s[2]];
                            let dst = op.uninit(at(pl, r), qvol);
                            split_phase(&x[pl * pin..(pl + 1) * pin], dst, n, lo, s, rr, q);
                        }
                    }
                },
            );
        })
    };
    std::borrow::Cow::Owned(out)
}

/// Phase `r` of one plane for [`split`]: every value of `dst [q..]` from `src [n..]`.
#[inline(always)]
fn split_phase(
    src: &[f32],
    dst: &mut [std::mem::MaybeUninit<f32>],
    n: [usize; 3],
    lo: [usize; 3],
    s: [usize; 3],
    r: [usize; 3],
    q: [usize; 3],
) {
    let mut rows = dst.chunks_exact_mut(q[2]);
    for qd in 0..q[0] {
        let id = (s[0] * qd + r[0]).checked_sub(lo[0]).filter(|&v| v < n[0]);
        for qh in 0..q[1] {
            let ih = (s[1] * qh + r[1]).checked_sub(lo[1]).filter(|&v| v < n[1]);
            let row = rows.next().expect("dst holds every row of the phase");
            match (id, ih) {
                (Some(id), Some(ih)) => fill_row(row, &src[(id * n[1] + ih) * n[2]..][..n[2]], s[2], r[2], lo[2]),
                _ => row.iter_mut().for_each(|v| {
                    v.write(0.0);
                }),
            }
        }
    }
}

/// `row[q] = line[s q + r - lo]` where that lies in `line`, else 0.
#[inline(always)]
fn fill_row(row: &mut [std::mem::MaybeUninit<f32>], line: &[f32], s: usize, r: usize, lo: usize) {
    // the valid q: lo <= s q + r < lo + line.len()
    let first = lo.saturating_sub(r).div_ceil(s).min(row.len());
    let end = (lo + line.len()).saturating_sub(r).div_ceil(s).clamp(first, row.len());
    row[..first].iter_mut().for_each(|v| {
        v.write(0.0);
    });
    row[end..].iter_mut().for_each(|v| {
        v.write(0.0);
    });
    if first == end {
        return;
    }
    let from = &line[s * first + r - lo..];
    // the stride a constant where it is common, so that the copy vectorises (a gather by
    // `step_by` does not: the split of the hourglasses' inputs took a fifth of their
    // strided convolutions' time)
    match s {
        1 => copy_every::<1>(&mut row[first..end], from),
        2 => copy_evens(&mut row[first..end], from),
        _ => {
            for (v, &x) in row[first..end].iter_mut().zip(from.iter().step_by(s)) {
                v.write(x);
            }
        }
    }
}

/// `dst[j] = src[2 j]` for every `j` of `dst` (not empty): [`copy_every`], 16 values at a
/// time by a two-register permute where the CPU has the vector kernels (the compiler
/// leaves the stride-2 gather scalar: a fifth of a strided 3-D convolution's backward).
#[inline(always)]
fn copy_evens(dst: &mut [std::mem::MaybeUninit<f32>], src: &[f32]) {
    let src = &src[..2 * (dst.len() - 1) + 1];
    #[cfg(target_arch = "x86_64")]
    if super::kernel::available() {
        // SAFETY: the vector kernels are available; `src` holds the 2 n - 1 values read
        unsafe { super::simd::run(Evens { dst: dst.as_mut_ptr() as *mut f32, n: dst.len(), src: src.as_ptr() }) };
        return;
    }
    copy_every::<2>(dst, src)
}

/// [`copy_evens`] of `n` values from the `2 n - 1` at `src`, the last block's loads and
/// store masked to what it holds.
#[cfg(target_arch = "x86_64")]
struct Evens {
    dst: *mut f32,
    n: usize,
    src: *const f32,
}

#[cfg(target_arch = "x86_64")]
impl super::simd::Kernel for Evens {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: super::simd::Isa>(self) {
        use super::simd::first;
        let Evens { dst, n, src } = self;
        let mut j = 0;
        while j < n {
            let (a, b) = if j + 16 < n {
                (I::load(src.add(2 * j)), I::load(src.add(2 * j + 16)))
            } else {
                // the last r values need the 2 r - 1 from src[2 j]
                let need = 2 * (n - j) - 1;
                (
                    I::load_m(I::mask(first(need)), src.add(2 * j)),
                    I::load_m(I::mask(first(need.saturating_sub(16))), src.wrapping_add(2 * j + 16)),
                )
            };
            let (even, _) = I::split_even_odd(a, b);
            I::store_m(dst.add(j), I::mask(first(n - j)), even);
            j += 16;
        }
    }
}

/// `dst[j] = src[S j]` for every `j` of `dst`.
#[inline(always)]
fn copy_every<const S: usize>(dst: &mut [std::mem::MaybeUninit<f32>], src: &[f32]) {
    let src = &src[..S * (dst.len() - 1) + 1];
    for (j, v) in dst.iter_mut().enumerate() {
        v.write(src[S * j]);
    }
}

/// Rows of `width` outputs, `pitch` apart in the source, that one kernel call takes:
/// the count up to `rows` (and 16) whose call wastes the fewest lanes. The cost model is
/// the kernel's: 12 cycles a tap per 32 positions, 6.5 for a tail of at most 16 (one
/// vector: half the multiplies, but as many weight loads).
fn rows_per_call(width: usize, pitch: usize, rows: usize) -> usize {
    let cost = |len: usize| 12.0 * (len / 32) as f64 + [0.0, 6.5, 12.0][(len % 32).div_ceil(16)];
    let mut best = (0.0, 1);
    for n in 1..=rows.clamp(1, 16) {
        let useful = (n * width) as f64 * 12.0 / 32.0;
        let eff = useful / cost((n - 1) * pitch + width);
        if eff > best.0 + 1e-9 {
            best = (eff, n);
        }
    }
    best.1
}

/// One kernel call: `rows` output rows of its tap set's `width` values, the first at
/// destination `(b, dd, dh, dw)`, their sources from `src` on (rows the set's `pitch`
/// apart).
#[derive(Clone, Copy)]
struct Call {
    /// Which tap set (phase) the call uses.
    set: usize,
    /// Offset of the call's first position in the source buffer.
    src: usize,
    /// Image and destination coordinates of the first row's first value, and rows.
    b: usize,
    dd: usize,
    dh: usize,
    dw: usize,
    rows: usize,
}

/// A tap set: the kernel's row offsets and weights `wt [taps, no]`, and the destination
/// strides of one call's values (row step and column step, in destination coordinates).
struct TapSet {
    offs: Vec<usize>,
    wt: Vec<f32>,
    width: usize,
    pitch: usize,
}

/// Runs `calls` on the tile kernel, writing every call's `rows x width` values per output
/// channel into `y [B, no, dst]` at rows `dh + r sh`, columns `dw + j sw` of depth `dd`.
/// The calls cover every value of `y` exactly once.
///
/// At a column step of 2 (the strided input gradient, a transposed convolution's
/// forward), a call and the next one on the same rows one column over (the other column
/// phase: the calls are sorted so) are written together, their values interleaved into
/// whole rows 32 at a time; a call without that partner is written value by value.
#[allow(clippy::too_many_arguments)]
fn run(
    calls: &[Call],
    sets: &[TapSet],
    src: &[f32],
    no: usize,
    bias: Option<&[f32]>,
    dst: [usize; 3],
    step: [usize; 2],
    batch: usize,
) -> Vec<f32> {
    let pd = dst.iter().product::<usize>();
    let n = batch * no * pd;
    let len = |c: &Call| (c.rows - 1) * sets[c.set].pitch + sets[c.set].width;
    let max_len = calls.iter().map(len).max().unwrap_or(0);
    let partners = |c: &Call, d: &Call| {
        step[1] == 2
            && (c.b, c.dd, c.dh, c.rows) == (d.b, d.dd, d.dh, d.rows)
            && c.dw.abs_diff(d.dw) == 1
            && sets[c.set].pitch == sets[d.set].pitch
    };
    // SAFETY: the calls cover every value once (the caller's promise), and each group
    // writes only its own calls' values
    unsafe {
        crate::parallel::written(n, |yp: SharedMut<f32>| {
            let sp = SharedMut(src.as_ptr() as *mut f32);
            // one call's values: straight into y where they are one row of consecutive
            // values, else into `out` (`[no, len]`); returns whether they went to y.
            // Between passes over the taps the kernel keeps its partial sums in its
            // output, where a call's `no` rows of y lie a channel apart (often a multiple
            // of 4 KB, so that they share a few L1 sets and evict each other and the
            // pass's rows): so a call of several passes whose sums fit L1's share for them
            // goes to `out` too, whose rows are contiguous (same process, alternating,
            // median of 40: strided 3-D forwards 9-14% faster on one thread, 4-8% on two)
            let compute = |c: &Call, out: &mut [f32]| {
                let set = &sets[c.set];
                let first = yp.get().add(c.b * no * pd + (c.dd * dst[1] + c.dh) * dst[2] + c.dw);
                let passes = set.offs.len() > super::kernel::taps_per_pass(set.offs.len(), no);
                let sums_fit = no * len(c) * 4 <= super::kernel::SUMS_BYTES;
                let direct = c.rows == 1 && step[1] == 1 && !(passes && sums_fit);
                let (o, ldo) = if direct { (first, pd) } else { (out.as_mut_ptr(), len(c)) };
                // SAFETY: the kernel is available (`enabled`); the caller lays out the
                // source so that every tap of every position read lies inside it
                let src = (sp.get() as *const f32).add(c.src);
                super::kernel::tile_gemm(len(c), src, &set.offs, no, &set.wt, bias, o, ldo);
                direct
            };
            // row r of output channel o of call c in y, and its values in `out`
            let line = |c: &Call, o: usize, r: usize| {
                yp.get().add((c.b * no + o) * pd + (c.dd * dst[1] + c.dh + r * step[0]) * dst[2] + c.dw)
            };
            let values = |c: &Call, o: usize, r: usize| {
                let set = &sets[c.set];
                let at = o * len(c) + r * set.pitch;
                at..at + set.width
            };
            for_groups(calls.len(), |_, range| {
                let mut scratch = vec![0f32; 2 * no * max_len];
                let (first, second) = scratch.split_at_mut(no * max_len);
                let calls = &calls[range];
                let mut i = 0;
                while i < calls.len() {
                    let c = &calls[i];
                    if let Some(d) = calls.get(i + 1).filter(|d| partners(c, d)) {
                        compute(c, first);
                        compute(d, second);
                        // the call whose columns start first, and the other
                        let ((lo, lo_out), (hi, hi_out)) =
                            if c.dw < d.dw { ((c, &*first), (d, &*second)) } else { ((d, &*second), (c, &*first)) };
                        for o in 0..no {
                            for r in 0..c.rows {
                                interleave(line(lo, o, r), &lo_out[values(lo, o, r)], &hi_out[values(hi, o, r)]);
                            }
                        }
                        i += 2;
                        continue;
                    }
                    i += 1;
                    if compute(c, first) {
                        continue;
                    }
                    for o in 0..no {
                        for r in 0..c.rows {
                            let (to, row) = (line(c, o, r), &first[values(c, o, r)]);
                            if step[1] == 1 {
                                std::ptr::copy_nonoverlapping(row.as_ptr(), to, row.len());
                            } else {
                                for (j, &v) in row.iter().enumerate() {
                                    *to.add(j * step[1]) = v;
                                }
                            }
                        }
                    }
                }
            });
        })
    }
}

/// `to[2 j] = lo[j]`, `to[2 j + 1] = hi[j]`: the two column phases of one row at column
/// step 2 (`lo` as long as `hi` or one longer), 16 pairs at a time by two permutes.
///
/// # Safety
/// `to` is valid for `lo.len() + hi.len()` writes, and the vector kernels are available.
#[inline(always)]
unsafe fn interleave(to: *mut f32, lo: &[f32], hi: &[f32]) {
    debug_assert!(lo.len() == hi.len() || lo.len() == hi.len() + 1);
    #[cfg(target_arch = "x86_64")]
    super::simd::run(Interleave { to, lo, hi });
    #[cfg(not(target_arch = "x86_64"))]
    for (j, &v) in lo.iter().enumerate() {
        *to.add(2 * j) = v;
        if let Some(&h) = hi.get(j) {
            *to.add(2 * j + 1) = h;
        }
    }
}

#[cfg(target_arch = "x86_64")]
struct Interleave<'a> {
    to: *mut f32,
    lo: &'a [f32],
    hi: &'a [f32],
}

#[cfg(target_arch = "x86_64")]
impl super::simd::Kernel for Interleave<'_> {
    type Out = ();
    #[inline(always)]
    unsafe fn run<I: super::simd::Isa>(self) {
        use super::simd::first;
        let Interleave { to, lo, hi } = self;
        let total = lo.len() + hi.len();
        let mut j = 0;
        while j < lo.len() {
            let a = I::load_m(I::mask(first(lo.len() - j)), lo.as_ptr().add(j));
            let b = I::load_m(I::mask(first(hi.len().saturating_sub(j))), hi.as_ptr().wrapping_add(j));
            // the values from column 2 j on: a prefix of the 32 (lo and hi alternate)
            let left = total - 2 * j;
            let [first_half, second] = I::zip(a, b);
            I::store_m(to.add(2 * j), I::mask(first(left)), first_half);
            I::store_m(to.wrapping_add(2 * j + 16), I::mask(first(left.saturating_sub(16))), second);
            j += 16;
        }
    }
}

/// The forward of any f32 convolution: `y [B, cout, out] = conv(x, w) + bias`. The
/// caller checks [`enabled`].
pub fn forward(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    forward_split(g, batch, &split_input(g, batch, x), w, bias)
}

/// [`forward`] on an input already split by [`split_input`].
pub fn forward_split(g: &Geom, batch: usize, split: &SplitInput<'_>, w: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    let (xs, q, offs) = (&split.xs, split.q, split.offs.clone());
    let wt = super::geometry::transposed(w, g.cout, g.ck());
    let [od_n, oh_n, ow_n] = g.out;
    let rows = rows_per_call(ow_n, q[2], oh_n);
    let image = g.cin * g.stride.iter().product::<usize>() * q.iter().product::<usize>();
    let mut calls = Vec::with_capacity(batch * od_n * oh_n.div_ceil(rows));
    for b in 0..batch {
        for od in 0..od_n {
            for oh in (0..oh_n).step_by(rows) {
                let src = b * image + (od * q[1] + oh) * q[2];
                calls.push(Call { set: 0, src, b, dd: od, dh: oh, dw: 0, rows: rows.min(oh_n - oh) });
            }
        }
    }
    let set = TapSet { offs: finish(offs), wt, width: ow_n, pitch: q[2] };
    run(&calls, &[set], xs, g.cout, bias, g.out, [1, 1], batch)
}

/// The input of a convolution split into its phases, as the forward and the weight
/// gradient read it: a transposed convolution's backward runs both on the same tensor
/// (its `dy`) and splits it once.
pub struct SplitInput<'a> {
    /// `[B, cin, phases, q..]`.
    xs: std::borrow::Cow<'a, [f32]>,
    /// The phases' lengths per axis.
    q: [usize; 3],
    /// Every tap's offset from an output line's start: tap `(ci, t)` of output
    /// `(od, oh, ow)` is at `offs[ci kvol + t] + (od q_h + oh) q_w + ow` in image b.
    offs: Vec<usize>,
}

/// `x [B, cin, inp]` of convolution `g` split into its phases (one pass over `x`).
pub fn split_input<'a>(g: &Geom, batch: usize, x: &'a [f32]) -> SplitInput<'a> {
    let (s, d) = (g.stride, g.dil);
    // phase length per axis: the outputs plus the largest tap's q
    let q: [usize; 3] = std::array::from_fn(|a| g.out[a] + d[a] * (g.k[a] - 1) / s[a]);
    let xs = split(x, (batch, g.cin), g.inp, g.pad, s, q, Layout::PhasesInChannels);
    let (qvol, nph) = (q.iter().product::<usize>(), s.iter().product::<usize>());
    let mut offs = Vec::with_capacity(g.ck());
    for ci in 0..g.cin {
        for kd in 0..g.k[0] {
            for kh in 0..g.k[1] {
                for kw in 0..g.k[2] {
                    let t = [kd, kh, kw];
                    let r: [usize; 3] = std::array::from_fn(|a| d[a] * t[a] % s[a]);
                    let qt: [usize; 3] = std::array::from_fn(|a| d[a] * t[a] / s[a]);
                    let phase = (r[0] * s[1] + r[1]) * s[2] + r[2];
                    offs.push((ci * nph + phase) * qvol + (qt[0] * q[1] + qt[1]) * q[2] + qt[2]);
                }
            }
        }
    }
    SplitInput { xs, q, offs }
}

/// The weight gradient `dw [cout, cin, k] = sum_{b, o} dy[b, :, o] x[b, :, s o + d t - p]`
/// of any f32 convolution: row `co` of `dy` against, per tap, the split input's runs
/// under it, line by line (no column matrix). With 16 or more output channels on the
/// outer-product kernel (`outer_kernel.rs`, lanes across the channels), with fewer on the
/// dot kernel (`dot_kernel.rs`, lanes along the positions), where most of the outer
/// kernel's lanes would be empty. Tiles of whole output lines go to the threads; their
/// partial sums add up in group order.
pub fn weight_grad(g: &Geom, batch: usize, x: &[f32], dy: &[f32]) -> Vec<f32> {
    weight_grad_split(g, batch, &split_input(g, batch, x), dy)
}

/// Positions per tile of the outer-product weight gradient: its transposed `dy` tile (at
/// 64 channels, 32 KB) stays in L1 while every row block of the input passes.
const OUTER_TILE: usize = 128;

/// [`weight_grad`] on an input already split by [`split_input`].
pub fn weight_grad_split(g: &Geom, batch: usize, split: &SplitInput<'_>, dy: &[f32]) -> Vec<f32> {
    let (xs, q) = (&split.xs, split.q);
    let offs = finish(split.offs.clone());
    let (ck, pout) = (g.ck(), g.pout());
    let [od_n, oh_n, ow_n] = g.out;
    let image = g.cin * g.stride.iter().product::<usize>() * q.iter().product::<usize>();
    let outer = g.cout >= 16;
    // the outer kernel sums into dw transposed, `[taps, channels rounded up to 16]`
    let (kernel, ldc, sums) = if outer {
        let ldc = super::outer_kernel::padded(g.cout);
        (super::outer_kernel::outer_gemm as super::GradKernel, ldc, offs.len() * ldc)
    } else {
        (super::dot_kernel::dot_gemm as super::GradKernel, ck, g.cout * ck)
    };
    // tiles of whole lines: about twice `tile_len` positions each on the dot kernel, whose
    // closing sums across lanes cost less on longer tiles
    let positions = if outer { OUTER_TILE } else { 2 * super::geometry::tile_len(ck) };
    let lines = (positions / ow_n).max(1);
    let items: Vec<(usize, usize, usize)> = (0..batch)
        .flat_map(|b| (0..od_n * oh_n).step_by(lines).map(move |l| (b, l, lines.min(od_n * oh_n - l))))
        .collect();
    let sum = crate::parallel::group_sums(items.len(), sums, |_, range, part| {
        for &(b, l0, n) in &items[range] {
            let a_lo: Vec<usize> = (l0..l0 + n).map(|l| l * ow_n).collect();
            let b_lo: Vec<usize> = (l0..l0 + n).map(|l| ((l / oh_n) * q[1] + l % oh_n) * q[2]).collect();
            // SAFETY: the kernel is available (`enabled`); dy row co of image b holds the
            // lines' positions, and every tap's run of a line lies in image b's split
            // input (see `split_input`); `part` is this group's own, `ldc` a row of it
            unsafe {
                kernel(
                    g.cout,
                    ow_n,
                    dy[b * g.cout * pout..].as_ptr(),
                    pout,
                    &a_lo,
                    xs[b * image..].as_ptr(),
                    &offs,
                    &b_lo,
                    part.as_mut_ptr(),
                    ldc,
                )
            };
        }
    });
    if !outer {
        return sum;
    }
    from_transposed(&sum, ldc, g.cout, ck)
}

/// `dw [cout, ck]` from the outer kernel's transposed sums `[ck, ldc]`.
pub(super) fn from_transposed(sum: &[f32], ldc: usize, cout: usize, ck: usize) -> Vec<f32> {
    let mut dw = vec![0f32; cout * ck];
    for (t, row) in sum.chunks_exact(ldc).enumerate() {
        for (co, &v) in row[..cout].iter().enumerate() {
            dw[co * ck + t] = v;
        }
    }
    dw
}

/// Per axis, the taps of one phase `r` of the input gradient: `(t, e_t)` for the taps with
/// `d t % s = r`, and the phase's first `a` and count of inputs (`i = s a + r - p`).
struct AxisPhase {
    taps: Vec<(usize, usize)>,
    a0: usize,
    count: usize,
}

fn axis_phases(n_in: usize, k: usize, s: usize, p: usize, d: usize) -> Vec<AxisPhase> {
    (0..s)
        .map(|r| {
            let taps = (0..k).filter(|t| d * t % s == r).map(|t| (t, d * t / s)).collect();
            // 0 <= s a + r - p <= n_in - 1
            let a0 = (p.saturating_sub(r)).div_ceil(s);
            let count = (n_in - 1 + p).checked_sub(r).map_or(0, |top| (top / s + 1).saturating_sub(a0));
            AxisPhase { taps, a0, count }
        })
        .collect()
}

/// The input gradient of an f32 convolution of stride above 1 on some axis: `dx [B, cin,
/// inp]` from `dy [B, cout, out]`, one stride-1 convolution of `dy` per phase of the
/// input (see the module docs). The caller checks [`enabled`].
pub fn input_grad(g: &Geom, batch: usize, w: &[f32], dy: &[f32]) -> Vec<f32> {
    let (s, d, kvol) = (g.stride, g.dil, g.kvol());
    let ph: [Vec<AxisPhase>; 3] = std::array::from_fn(|a| axis_phases(g.inp[a], g.k[a], s[a], g.pad[a], d[a]));
    // dy padded by the largest e on the low side and up to the largest a on the high side
    let lo: [usize; 3] = std::array::from_fn(|a| d[a] * (g.k[a] - 1) / s[a]);
    let q: [usize; 3] = std::array::from_fn(|a| {
        let a_end = ph[a].iter().map(|p| p.a0 + p.count).max().unwrap_or(0);
        lo[a] + g.out[a].max(a_end)
    });
    let dys = split(dy, (batch, g.cout), g.out, lo, [1; 3], q, Layout::PhasesInChannels);
    let qvol = q.iter().product::<usize>();
    let mut sets = Vec::new();
    let mut calls = Vec::new();
    for (rd, pd) in ph[0].iter().enumerate() {
        for (rh, phh) in ph[1].iter().enumerate() {
            for (rw, pw) in ph[2].iter().enumerate() {
                if pd.count == 0 || phh.count == 0 || pw.count == 0 {
                    continue;
                }
                let (mut offs, mut wt) = (Vec::new(), Vec::new());
                for co in 0..g.cout {
                    for &(td, ed) in &pd.taps {
                        for &(th, eh) in &phh.taps {
                            for &(tw, ew) in &pw.taps {
                                let shift = ((lo[0] - ed) * q[1] + lo[1] - eh) * q[2] + lo[2] - ew;
                                offs.push(co * qvol + shift);
                                let t = (td * g.k[1] + th) * g.k[2] + tw;
                                wt.extend((0..g.cin).map(|ci| w[(co * g.cin + ci) * kvol + t]));
                            }
                        }
                    }
                }
                let set = sets.len();
                let rows = rows_per_call(pw.count, q[2], phh.count);
                sets.push(TapSet { offs: finish(offs), wt, width: pw.count, pitch: q[2] });
                let i0 = |p: &AxisPhase, a: usize, r: usize| s[a] * p.a0 + r - g.pad[a];
                for b in 0..batch {
                    for ad in 0..pd.count {
                        for ah in (0..phh.count).step_by(rows) {
                            let src = b * g.cout * qvol + ((pd.a0 + ad) * q[1] + phh.a0 + ah) * q[2] + pw.a0;
                            calls.push(Call {
                                set,
                                src,
                                b,
                                dd: i0(pd, 0, rd) + ad * s[0],
                                dh: i0(phh, 1, rh) + ah * s[1],
                                dw: i0(pw, 2, rw),
                                rows: rows.min(phh.count - ah),
                            });
                        }
                    }
                }
            }
        }
    }
    // interleave the phases (their tap counts differ) so that the threads' contiguous
    // shares of the calls cost alike
    calls.sort_by_key(|c| (c.b, c.dd / s[0], c.dh / s[1], c.set));
    run(&calls, &sets, &dys, g.cin, None, g.inp, [s[1], s[2]], batch)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_per_call_packs_short_lines_only() {
        assert_eq!(rows_per_call(64, 66, 32), 1);
        assert_eq!(rows_per_call(32, 34, 16), 1);
        assert_eq!(rows_per_call(16, 17, 8), 1);
        assert!(rows_per_call(8, 9, 8) > 1);
        assert_eq!(rows_per_call(4, 6, 1), 1);
    }

    #[test]
    fn every_input_is_in_one_phase() {
        for (n, k, s, p, d) in [(7, 3, 2, 1, 1), (8, 3, 2, 1, 1), (5, 1, 3, 0, 1), (9, 3, 3, 2, 2), (4, 2, 2, 0, 1)] {
            let mut seen = vec![0; n];
            for (r, ph) in axis_phases(n, k, s, p, d).iter().enumerate() {
                for a in ph.a0..ph.a0 + ph.count {
                    seen[s * a + r - p] += 1;
                }
            }
            assert!(seen.iter().all(|&c| c == 1), "{n} {k} {s} {p} {d}: {seen:?}");
        }
    }
}
