//! Dilated stride-1 3x3(x3) f32 convolutions by Winograd (`winograd/`), through their
//! phases.
//!
//! Along an axis of dilation `d`, output `o = d a + r` (`0 <= r < d`) under tap `t` reads
//! the padded input at `o + d t = d (a + t) + r`: the outputs of residue `r` are an
//! undilated convolution (padding 0) of the input's phase `r`, every `d`-th padded sample
//! from `r`. With `Q = ceil((n + 2p) / d)` samples per phase, that convolution has
//! `Q - 2 = ceil(out / d)` outputs, the most any residue has (a residue with fewer
//! computes one more, from the phase's zero tail, and drops it; outputs past the natural
//! count, which the input gradient of a transposed convolution with output padding asks
//! for, read more of the zero tail, see [`phase_geom`]). So the `d^n` phases,
//! stacked as images of one batch, are one Winograd convolution, whose outputs are
//! interleaved back. GwcNet's last feature layer (3x3, dilation 2) runs this way.
//!
//! The input gradient is a stride-1 convolution of `dy` with the same dilation (see
//! `engine.rs`), so this again. The weight gradient sums over every image and position,
//! so it is the Winograd weight gradient of the stacked phases of `x` and of `dy` (the
//! dropped outputs' gradients set to 0).

use super::geometry::Geom;
use super::phase::{split, Layout};
use crate::parallel::{for_groups, SharedMut};

/// The undilated convolution of one phase. Its phases hold the padded input and, where
/// `g` asks for outputs past the padded input's natural count (the input gradient of a
/// dilated transposed convolution with output padding: a stride-1 convolution of its
/// `dy` whose output is the transposed convolution's, padded on the high side), the
/// zeros those outputs read: `ceil(out / d) + k - 1` samples at least.
fn phase_geom(g: &Geom) -> Geom {
    let q: [usize; 3] = std::array::from_fn(|a| {
        (g.inp[a] + 2 * g.pad[a]).div_ceil(g.dil[a]).max(g.out[a].div_ceil(g.dil[a]) + g.k[a] - 1)
    });
    Geom {
        cin: g.cin,
        cout: g.cout,
        inp: q,
        out: std::array::from_fn(|a| q[a] + 1 - g.k[a]),
        k: g.k,
        stride: [1; 3],
        pad: [0; 3],
        dil: [1; 3],
    }
}

/// `y [B, cout, out] = conv(x, w) + bias` for a geometry that `plan.rs` sends here.
pub fn forward(g: &Geom, batch: usize, x: &[f32], w: &[f32], bias: Option<&[f32]>) -> Vec<f32> {
    let pg = phase_geom(g);
    let nph = g.dil.iter().product::<usize>();
    let xs = split(x, (batch, g.cin), g.inp, g.pad, g.dil, pg.inp, Layout::PhasesAsImages);
    let ys = super::winograd::forward(&pg, batch * nph, &xs, w, bias);
    interleave(&ys, g, &pg, batch)
}

/// `y [B, c, out]` from the phases' outputs `ys [B, phases, c, out / d]`: every output
/// from its residue's phase (each written once).
fn interleave(ys: &[f32], g: &Geom, pg: &Geom, batch: usize) -> Vec<f32> {
    let (d, out, po) = (g.dil, g.out, pg.out);
    let (pout, ppout, nph) = (g.pout(), pg.pout(), d.iter().product::<usize>());
    // SAFETY: plane (b, c) writes its own block of y, every output of it: output o comes
    // from residue o % d, index o / d (< po, see the module docs)
    unsafe {
        crate::parallel::written(batch * g.cout * pout, |yp: SharedMut<f32>| {
            for_groups(
                batch * g.cout,
                #[inline(always)]
                |_, planes| {
                    for pl in planes {
                        let (b, c) = (pl / g.cout, pl % g.cout);
                        let dst = yp.uninit(pl * pout, pout);
                        for od in 0..out[0] {
                            for oh in 0..out[1] {
                                let row = &mut dst[(od * out[1] + oh) * out[2]..][..out[2]];
                                let (r0, at) = ((od % d[0]) * d[1] + oh % d[1], (od / d[0]) * po[1] + oh / d[1]);
                                // residue rw's outputs ow = rw, rw + d, ... are its phase's
                                // consecutive values
                                for rw in 0..d[2].min(out[2]) {
                                    let ph = ((b * nph + r0 * d[2] + rw) * g.cout + c) * ppout + at * po[2];
                                    for (v, &y) in row[rw..].iter_mut().step_by(d[2]).zip(&ys[ph..ph + po[2]]) {
                                        v.write(y);
                                    }
                                }
                            }
                        }
                    }
                },
            );
        })
    }
}

/// The weight gradient of a geometry that `plan.rs` sends here.
pub fn weight_grad(g: &Geom, batch: usize, x: &[f32], dy: &[f32]) -> Vec<f32> {
    let pg = phase_geom(g);
    let nph = g.dil.iter().product::<usize>();
    let xs = split(x, (batch, g.cin), g.inp, g.pad, g.dil, pg.inp, Layout::PhasesAsImages);
    // dy's phases: residue r, index a holds dy[d a + r], 0 past the end
    let dys = split(dy, (batch, g.cout), g.out, [0; 3], g.dil, pg.out, Layout::PhasesAsImages);
    super::winograd::weight_grad(&pg, batch * nph, &xs, &dys)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_have_as_many_outputs_as_the_largest_residue() {
        for (n, p, d) in [(32, 2, 2), (31, 2, 2), (7, 0, 3), (9, 4, 3), (5, 1, 2)] {
            let g = Geom {
                cin: 1,
                cout: 1,
                inp: [n; 3],
                out: [n + 2 * p - 2 * d; 3],
                k: [3; 3],
                stride: [1; 3],
                pad: [p; 3],
                dil: [d; 3],
            };
            assert_eq!(phase_geom(&g).out[0], g.out[0].div_ceil(d), "{n} {p} {d}");
        }
    }

    /// Against the phase kernel, with outputs fewer than the natural count and more (a
    /// dilated transposed convolution's backward and forward under output padding).
    #[test]
    fn outputs_past_the_natural_count_read_zeros() {
        if !super::super::kernel::available() {
            return;
        }
        // the natural output of 8x9x40 under padding (2, 1, 1) and dilation (2, 2, 3)
        for out in [[8, 7, 36], [7, 6, 36], [9, 7, 36], [8, 8, 36], [8, 7, 37], [10, 9, 39]] {
            let g = Geom {
                cin: 5,
                cout: 3,
                inp: [8, 9, 40],
                out,
                k: [3; 3],
                stride: [1; 3],
                pad: [2, 1, 1],
                dil: [2, 2, 3],
            };
            let x: Vec<f32> = (0..g.cin * g.pin()).map(|i| ((i * 7919) % 97) as f32 / 97.0 - 0.5).collect();
            let w: Vec<f32> = (0..g.cout * g.ck()).map(|i| ((i * 104729) % 89) as f32 / 89.0 - 0.5).collect();
            let (a, b) = (forward(&g, 1, &x, &w, None), super::super::phase::forward(&g, 1, &x, &w, None));
            let worst = a.iter().zip(&b).map(|(p, q)| (p - q).abs()).fold(0.0f32, f32::max);
            assert!(worst < 1e-4, "outputs {out:?}: differ by {worst}");
        }
    }
}
