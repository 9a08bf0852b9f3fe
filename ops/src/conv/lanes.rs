//! The forward and the weight gradient of a strided f32 convolution on the lane kernel
//! (`lane_kernel.rs`) and the outer-product kernel (`outer_kernel.rs`), reading the input
//! where it lies: no phase split and no padded copy.
//!
//! **Regions.** Along an axis, output `o` under tap `t` reads input `s o + d t - p`; the
//! taps inside the input form a range `t0 <= t < t1`, the whole kernel except near the
//! borders. The outputs fall into runs of equal range per axis (usually a border run on
//! each side and the interior between), and the product of one run per axis is a
//! region: every output of a region sums the same taps, all inside the input. Leaving out
//! the taps in the padding is exact: they would add `w * 0`.
//!
//! **Calls.** One kernel call takes rows of one region along the last axis, about
//! [`CALL_POSITIONS`] positions, each at its anchor `s o` (tap 0's input offset before
//! the padding shift), and writes them transposed into `y`. Each output belongs to one
//! region and one call, so every value is written once, summed over its taps in the order
//! `(ci, kd, kh, kw)` like the other kernels. The forward is bit for bit the phase
//! kernels' (the same sums in the same order, less the padding's zeros); the weight
//! gradient sums its positions in other groups than `phase.rs`, so its rounding differs.
//!
//! Measured against the phase kernels (same process, alternating, median of 30 paired
//! runs, two threads, forward and both gradients): the transposed convolution of
//! `conv_transpose3d_fwd_bwd` (64 -> 32 channels to 48x32x64) 0.87x the time, the strided
//! 3-D convolutions of the hourglasses (32 -> 64 channels at 48x32x64, 64 -> 128 at
//! 24x16x32) 0.77-0.81x, the strided 2-D one (32 -> 64 at 128x256) 0.85x.

use super::geometry::Geom;
#[cfg(target_arch = "x86_64")]
use super::lane_kernel::{lane_gemm, store_transposed, Taps};
#[cfg(target_arch = "x86_64")]
use super::outer_kernel::padded;
#[cfg(target_arch = "x86_64")]
use crate::parallel::{for_groups, group_sums, SharedMut};

/// Positions a kernel call aims for: whole rows of a region up to about this many.
#[cfg(target_arch = "x86_64")]
const CALL_POSITIONS: usize = 128;

/// Outputs `o0 .. o0 + n` of one axis, all of whose taps `t0 .. t1` lie in the input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
struct Run {
    o0: usize,
    n: usize,
    t0: usize,
    t1: usize,
}

/// The outputs of one axis in runs of equal tap range.
#[cfg_attr(not(target_arch = "x86_64"), allow(dead_code))]
fn runs(n_in: usize, n_out: usize, k: usize, s: usize, p: usize, d: usize) -> Vec<Run> {
    let range = |o: usize| {
        // 0 <= s o + d t - p <= n_in - 1
        let t0 = p.saturating_sub(s * o).div_ceil(d).min(k);
        let t1 = (n_in - 1 + p).checked_sub(s * o).map_or(0, |top| (top / d + 1).min(k)).max(t0);
        (t0, t1)
    };
    let mut out: Vec<Run> = Vec::new();
    for o in 0..n_out {
        let (t0, t1) = range(o);
        match out.last_mut() {
            Some(r) if (r.t0, r.t1) == (t0, t1) => r.n += 1,
            _ => out.push(Run { o0: o, n: 1, t0, t1 }),
        }
    }
    out
}

/// One region's taps: offsets from a position's anchor and weight rows, in the order
/// `(ci, kd, kh, kw)`.
#[cfg(target_arch = "x86_64")]
struct Region {
    r: [Run; 3],
    /// Every tap's offset from a base `lowest` before the anchor (the lowest tap's own
    /// offset, 0 without taps): both kernels take their offsets unsigned.
    lowest: isize,
    offs: Vec<usize>,
    wrows: Vec<usize>,
}

#[cfg(target_arch = "x86_64")]
fn regions(g: &Geom) -> Vec<Region> {
    let rs: [Vec<Run>; 3] = std::array::from_fn(|a| runs(g.inp[a], g.out[a], g.k[a], g.stride[a], g.pad[a], g.dil[a]));
    let (n, d, p, k) = (g.inp, g.dil, g.pad, g.k);
    let mut out = Vec::new();
    for &rd in &rs[0] {
        for &rh in &rs[1] {
            for &rw in &rs[2] {
                let (mut offs, mut wrows) = (Vec::new(), Vec::new());
                for ci in 0..g.cin {
                    for kd in rd.t0..rd.t1 {
                        for kh in rh.t0..rh.t1 {
                            for kw in rw.t0..rw.t1 {
                                let at = |a: usize, t: usize| (d[a] * t) as isize - p[a] as isize;
                                let rel = (at(0, kd) * n[1] as isize + at(1, kh)) * n[2] as isize + at(2, kw);
                                offs.push((ci * g.pin()) as isize + rel);
                                wrows.push(ci * g.kvol() + (kd * k[1] + kh) * k[2] + kw);
                            }
                        }
                    }
                }
                super::phase::finish_taps(&mut offs);
                wrows.truncate(offs.len());
                let lowest = offs.iter().copied().min().unwrap_or(0);
                let offs = offs.iter().map(|&o| (o - lowest) as usize).collect();
                out.push(Region { r: [rd, rh, rw], lowest, offs, wrows });
            }
        }
    }
    out
}

/// One kernel call: `rows` rows of region `region` along the last axis, the first at
/// `(od, oh0)` of image `b` (rows of one depth, consecutive heights of the region's run).
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
struct Call {
    region: usize,
    b: usize,
    od: usize,
    oh0: usize,
    rows: usize,
}

/// A convolution's regions and kernel calls, shared by its forward and weight gradient
/// (a transposed convolution's backward runs both on its `dy`).
#[cfg(target_arch = "x86_64")]
struct Plan {
    regions: Vec<Region>,
    calls: Vec<Call>,
}

/// The plan of convolution `g` over `batch` images: calls in the order of the output rows
/// (each depth's regions together), so that consecutive calls read neighbouring input.
#[cfg(target_arch = "x86_64")]
fn plan(g: &Geom, batch: usize) -> Plan {
    let regions = regions(g);
    let mut calls = Vec::new();
    for b in 0..batch {
        for od in 0..g.out[0] {
            for (i, reg) in regions.iter().enumerate() {
                let [rd, rh, rw] = reg.r;
                if od < rd.o0 || od >= rd.o0 + rd.n {
                    continue;
                }
                let per = (CALL_POSITIONS / rw.n).clamp(1, rh.n);
                for oh0 in (rh.o0..rh.o0 + rh.n).step_by(per) {
                    calls.push(Call { region: i, b, od, oh0, rows: per.min(rh.o0 + rh.n - oh0) });
                }
            }
        }
    }
    Plan { regions, calls }
}

/// `y [B, cout, out] = conv(x, w) + bias` of a convolution that `plan.rs` sends here.
#[cfg(target_arch = "x86_64")]
pub fn forward(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    let plan = plan(g, batch);
    let fw = Forward::new(g, &plan, w, bias);
    // SAFETY: the regions partition the outputs, the calls each region's rows, so every
    // value of y is written once, by the group that owns its call
    unsafe {
        crate::parallel::written(batch * g.cout * g.pout(), |yp: SharedMut<f32>| {
            for_groups(plan.calls.len(), |_, range| {
                let mut scratch = fw.scratch();
                for c in &plan.calls[range] {
                    fw.call(g, &plan.regions[c.region], c, x, &mut scratch, yp);
                }
            });
        })
    }
}

/// The weight gradient `dw [cout, cin, k] = sum_{b, o} dy[b, :, o] x[b, :, s o + d t - p]`
/// of a convolution that `plan.rs` sends here, on the outer-product kernel (`outer_kernel.rs`)
/// reading `x` where it lies: per call, the call's rows of `dy` against the input under
/// each of its region's taps (positions `s` apart), summed into those taps' rows. The
/// threads' partial sums add up in group order.
#[cfg(target_arch = "x86_64")]
pub fn weight_grad(g: &Geom, batch: usize, x: &[f32], dy: &[f32]) -> Vec<f32> {
    let plan = plan(g, batch);
    let dwt = group_sums(plan.calls.len(), weight_len(g), |_, range, dwt| {
        let mut part = WeightPart::default();
        for c in &plan.calls[range] {
            part.call(g, &plan.regions[c.region], c, x, dy, dwt);
        }
    });
    finish_weight_grad(g, &dwt)
}

/// [`forward`] (without bias) and [`weight_grad`] in one pass over the calls: each call's
/// weight gradient runs right after its forward, while the input under the call's taps,
/// which both read, is still in cache. The same calls in the same groups: the same bits
/// as the two apart. Measured on `conv_transpose3d_fwd_bwd`'s backward (the forward and
/// weight gradient of a stride-2 convolution from 32 to 64 channels at 48x32x64, which
/// the stride-2 Winograd takes since) at 2 threads: see docs/perf-log.md.
#[cfg(target_arch = "x86_64")]
pub fn forward_and_weight_grad(g: &Geom, batch: usize, x: &[f32], w: &[f32], dy: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let plan = plan(g, batch);
    let fw = Forward::new(g, &plan, w, None);
    let mut dwt = Vec::new();
    // SAFETY: as in `forward`
    let y = unsafe {
        crate::parallel::written(batch * g.cout * g.pout(), |yp: SharedMut<f32>| {
            dwt = group_sums(plan.calls.len(), weight_len(g), |_, range, dwt| {
                let (mut scratch, mut part) = (fw.scratch(), WeightPart::default());
                for c in &plan.calls[range] {
                    let reg = &plan.regions[c.region];
                    fw.call(g, reg, c, x, &mut scratch, yp);
                    part.call(g, reg, c, x, dy, dwt);
                }
            });
        })
    };
    (y, finish_weight_grad(g, &dwt))
}

/// The forward's operands shared by every call: the weight as rows `[ci kvol + t]` of
/// `cp` channels (zeros past `cout`), the bias padded alike, and the most positions a
/// call has.
#[cfg(target_arch = "x86_64")]
struct Forward {
    cp: usize,
    wt: Vec<f32>,
    bias: Option<Vec<f32>>,
    max_pos: usize,
}

/// One group's buffers for [`Forward::call`]: the call's outputs as rows of `cp`
/// channels, and its positions.
#[cfg(target_arch = "x86_64")]
struct Scratch {
    rows: Vec<f32>,
    pos: Vec<usize>,
}

#[cfg(target_arch = "x86_64")]
impl Forward {
    fn new(g: &Geom, plan: &Plan, w: &[f32], bias: Option<&[f32]>) -> Self {
        let (cp, ck) = (padded(g.cout), g.ck());
        let mut wt = vec![0f32; ck * cp];
        for co in 0..g.cout {
            for (t, &v) in w[co * ck..(co + 1) * ck].iter().enumerate() {
                wt[t * cp + co] = v;
            }
        }
        let bias = bias.map(|b| (0..cp).map(|c| b.get(c).copied().unwrap_or(0.0)).collect());
        let max_pos = plan.calls.iter().map(|c| c.rows * plan.regions[c.region].r[2].n).max().unwrap_or(0);
        Forward { cp, wt, bias, max_pos }
    }

    fn scratch(&self) -> Scratch {
        Scratch { rows: vec![0f32; self.max_pos * self.cp], pos: Vec::with_capacity(self.max_pos) }
    }

    /// Call `c` (of region `reg`): its outputs into `y`.
    ///
    /// # Safety
    /// `y` holds the convolution's output, whose values of this call no other thread
    /// touches; the kernel is available (`plan.rs`).
    #[inline(always)]
    unsafe fn call(&self, g: &Geom, reg: &Region, c: &Call, x: &[f32], sc: &mut Scratch, y: SharedMut<f32>) {
        let [s, [_, n1, n2], [_, o1, o2]] = [g.stride, g.inp, g.out];
        let (cp, pin, pout, rw) = (self.cp, g.pin(), g.pout(), reg.r[2]);
        sc.pos.clear();
        for oh in c.oh0..c.oh0 + c.rows {
            let row = c.b * g.cin * pin + (s[0] * c.od * n1 + s[1] * oh) * n2;
            sc.pos.extend((rw.o0..rw.o0 + rw.n).map(|ow| row + s[2] * ow));
        }
        let taps = Taps { offs: &reg.offs, wrows: &reg.wrows };
        // every tap of a region lies inside the input for every position of it (see
        // `runs`), read from the region's base `lowest` before the position (never read there)
        let base = x.as_ptr().wrapping_offset(reg.lowest);
        lane_gemm(base, &sc.pos, &taps, self.wt.as_ptr(), cp, self.bias.as_deref(), sc.rows.as_mut_ptr());
        for (r, oh) in (c.oh0..c.oh0 + c.rows).enumerate() {
            let dst = y.get().add(c.b * g.cout * pout + (c.od * o1 + oh) * o2 + rw.o0);
            store_transposed(sc.rows[r * rw.n * cp..].as_ptr(), cp, rw.n, g.cout, dst, pout);
        }
    }
}

/// The length of a group's partial weight gradient, transposed: `[ci kvol + t, ldc]` with
/// `ldc` the output channels padded to whole vectors.
#[cfg(target_arch = "x86_64")]
fn weight_len(g: &Geom) -> usize {
    g.ck() * padded(g.cout)
}

/// One group's buffers for [`WeightPart::call`]: the rows of a call.
#[cfg(target_arch = "x86_64")]
#[derive(Default)]
struct WeightPart {
    a_lo: Vec<usize>,
    b_lo: Vec<usize>,
}

#[cfg(target_arch = "x86_64")]
impl WeightPart {
    /// Adds call `c`'s (of region `reg`) share of the weight gradient to the group's
    /// partial sums `dwt` ([`weight_len`]).
    #[inline(always)]
    fn call(&mut self, g: &Geom, reg: &Region, c: &Call, x: &[f32], dy: &[f32], dwt: &mut [f32]) {
        use super::outer_kernel::{outer_gemm_rows, BRows};
        let [s, [_, n1, n2], [_, o1, o2]] = [g.stride, g.inp, g.out];
        let (pin, pout, rw) = (g.pin(), g.pout(), reg.r[2]);
        self.a_lo.clear();
        self.b_lo.clear();
        for oh in c.oh0..c.oh0 + c.rows {
            self.a_lo.push((c.od * o1 + oh) * o2 + rw.o0);
            self.b_lo.push((s[0] * c.od * n1 + s[1] * oh) * n2 + s[2] * rw.o0);
        }
        let rows = BRows { offs: &reg.offs, step: s[2], crows: Some(&reg.wrows) };
        assert_eq!(dwt.len(), weight_len(g));
        // SAFETY: the kernel is available (`plan.rs`); dy's rows of the call lie in image
        // b's block, every tap of the region inside image b's input for every position of
        // the call (see `runs`), read from a base `lowest` before the image (never read
        // there itself); `dwt` is this group's own, `weight_len` long (asserted)
        unsafe {
            outer_gemm_rows(
                g.cout,
                rw.n,
                dy[c.b * g.cout * pout..].as_ptr(),
                pout,
                &self.a_lo,
                x[c.b * g.cin * pin..].as_ptr().wrapping_offset(reg.lowest),
                &rows,
                &self.b_lo,
                dwt.as_mut_ptr(),
                padded(g.cout),
            )
        };
    }
}

/// The groups' summed weight gradient, transposed ([`weight_len`]), as `[cout, cin, k]`.
#[cfg(target_arch = "x86_64")]
fn finish_weight_grad(g: &Geom, dwt: &[f32]) -> Vec<f32> {
    super::phase::from_transposed(dwt, padded(g.cout), g.cout, g.ck())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The forward and weight gradient in one pass give the bits of the two apart (the
    /// same calls in the same groups), for geometries with border regions on every side,
    /// two images and channel counts off the vector width.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn fused_pass_is_the_two_apart_bit_for_bit() {
        if !super::super::kernel::available() {
            return;
        }
        let val = |i: usize, m: usize| ((i * m) % 211) as f32 / 211.0 - 0.5;
        for (cin, cout, inp, k, stride, pad) in [
            (5, 32, [7, 9, 11], [3, 3, 3], [2, 2, 2], [1, 1, 1]),
            (8, 40, [1, 12, 13], [1, 3, 3], [1, 2, 3], [0, 2, 1]),
        ] {
            let out: [usize; 3] =
                std::array::from_fn(|a| super::super::geometry::conv_out(inp[a], k[a], stride[a], pad[a], 1).unwrap());
            let g = Geom { cin, cout, inp, out, k, stride, pad, dil: [1; 3] };
            assert!(crate::conv::plan::lanes_shape(&g), "{g:?}");
            let batch = 2;
            let x: Vec<f32> = (0..batch * cin * g.pin()).map(|i| val(i, 7919)).collect();
            let w: Vec<f32> = (0..cout * g.ck()).map(|i| val(i, 31)).collect();
            let dy: Vec<f32> = (0..batch * cout * g.pout()).map(|i| val(i, 104729)).collect();
            let (y, dw) = forward_and_weight_grad(&g, batch, &x, &w, &dy);
            let bits = |v: &[f32]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&y), bits(&forward(&g, batch, &x, &w, None)), "forward of {g:?}");
            assert_eq!(bits(&dw), bits(&weight_grad(&g, batch, &x, &dy)), "weight gradient of {g:?}");
        }
    }

    /// Every output in one run, and each run's taps exactly those inside the input.
    #[test]
    fn runs_cover_the_outputs_with_the_taps_inside() {
        for (n, k, s, p, d) in
            [(48, 3, 2, 1, 1), (7, 3, 2, 1, 1), (5, 5, 3, 4, 1), (9, 3, 2, 2, 2), (4, 1, 2, 0, 1), (3, 3, 1, 3, 1)]
        {
            let out = super::super::geometry::conv_out(n, k, s, p, d).unwrap();
            let rs = runs(n, out, k, s, p, d);
            assert_eq!(rs.iter().map(|r| r.n).sum::<usize>(), out);
            for r in &rs {
                for o in r.o0..r.o0 + r.n {
                    for t in 0..k {
                        let inside = (s * o + d * t).checked_sub(p).is_some_and(|i| i < n);
                        assert_eq!(inside, (r.t0..r.t1).contains(&t), "{n} {k} {s} {p} {d}: output {o}, tap {t}");
                    }
                }
            }
        }
    }
}
