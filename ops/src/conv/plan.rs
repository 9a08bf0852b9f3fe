//! Which kernel runs a convolution: the one place that decides ([`plan`]); `engine.rs`
//! matches on its answer.
//!
//! f64, and f32 on a CPU without AVX2 and FMA, always take [`Route::Tiles`] (im2col in
//! tiles and GEMM, so f64 parity stays exact). f32 with AVX-512 or AVX2 and FMA (the
//! `Isa::tile_kernel` of [`Isa::here`]) goes by the first row that fits, per pass:
//!
//! | route | forward (and forward + ReLU) | input gradient | weight gradient |
//! |---|---|---|---|
//! | [`Route::Gemm`] | at most 128 output positions an image and `cin cout >= 128^2`, any kernel | the same shape: `w^T dy` and col2im | as the forward |
//! | [`Route::Winograd`] | stride 1, dilation 1, 3x3x3 or 1x3x3, `cin >= 4` | stride 1: the forward of the flipped kernel on the transposed geometry, so this row with `cout >= 4` | stride 1, dilation 1, 3x3x3 or 1x3x3 |
//! | [`Route::Dilated`] | stride 1, dilation above 1, 3x3x3 or 1x3x3 | (flipped forward) | as the forward |
//! | [`Route::WinogradS2`] | 3x3x3, stride 2, padding 1, dilation 1, `min(cin, cout) >= 8`, `cout >= 64`, 31 output columns or more | the same shape without the last two conditions | as the forward |
//! | [`Route::Lanes`] | a stride above 1, `cout >= 32`, `cin kvol >= 64` | - | as the forward |
//! | [`Route::Phase`] | any other | strided: one stride-1 convolution per phase; stride 1: (flipped forward) | any other |
//! | [`Route::Tiles`] | where the phase kernels are off | stride 1 with a negative flipped padding, or where the flipped forward would take the tiles | where the phase kernels are off |
//!
//! Inside a route the second-level choice stays with the route's kernel: Winograd
//! F(4x4, 3x3) or F(2x2, 3x3) in 2-D and F(2x4x4, 3x3x3) or F(2x2x2, 3x3x3) in 3-D by
//! [`super::Accuracy`] and shape (`winograd/`).
//!
//! The forward with ReLU takes the forward's route; Winograd and the stride-2 Winograd
//! apply the ReLU in their output transforms, the others in one pass after.
//!
//! A transposed convolution's backward needs the forward and the weight gradient of one
//! convolution at once ([`Pass::ForwardAndWeightGrad`]): the stride-2 Winograd computes
//! both from one input transform; off Winograd and dilation, the lane kernel both in one
//! plan of calls and the phase kernels both from one split of the input; elsewhere the
//! two run apart ([`Plan::Apart`]).

use super::geometry::Geom;

/// What is computed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pass {
    Forward,
    InputGrad,
    WeightGrad,
    ForwardAndWeightGrad,
}

/// The element type.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dtype {
    F32,
    F64,
}

/// What the CPU (and the test switches) allow.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Isa {
    /// The f32 tile kernel and the kernels on the same vectors: AVX-512, or AVX2 with FMA.
    pub tile_kernel: bool,
    /// The routes the test switches leave on (`knobs.rs`; all of them in production).
    pub knobs: super::knobs::Knobs,
}

impl Isa {
    /// This CPU, with this thread's switches.
    pub fn here() -> Isa {
        Isa { tile_kernel: super::kernel::enabled(), knobs: super::knobs::get() }
    }
}

/// A kernel family.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    /// im2col in tiles and GEMM (`engine.rs`): f64 and CPUs without AVX2.
    Tiles,
    /// Winograd F(2, 3) / F(4, 3) per axis (`winograd/`).
    Winograd,
    /// Winograd on the input's dilation phases (`dilated.rs`).
    Dilated,
    /// The stride-2 Winograd (`winograd/s2/`).
    WinogradS2,
    /// The lane kernel on the strided input in place (`lanes.rs`).
    Lanes,
    /// The phase kernels (`phase.rs`).
    Phase,
    /// Whole-batch GEMMs split by rows, for few output positions (`gemm.rs`).
    Gemm,
}

/// The decision for one pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Plan {
    /// The pass on this route.
    Run(Route),
    /// An input gradient of stride 1 as the forward of the flipped kernel on the
    /// transposed geometry, on this route (never [`Route::Tiles`]).
    Flipped(Route),
    /// [`Pass::ForwardAndWeightGrad`] as two passes, each planned by itself.
    Apart,
}

/// The geometry of an input gradient of stride 1 as a forward: `dx = conv(dy, w')` with
/// `w'[ci, co, t] = w[co, ci, kvol - 1 - t]` under padding `dil (k - 1) - pad` (`None`
/// where that is negative).
pub fn flipped(g: &Geom) -> Option<Geom> {
    let mut pad = [0; 3];
    for a in 0..3 {
        pad[a] = (g.dil[a] * (g.k[a] - 1)).checked_sub(g.pad[a])?;
    }
    Some(Geom { cin: g.cout, cout: g.cin, inp: g.out, out: g.inp, k: g.k, stride: [1; 3], pad, dil: g.dil })
}

/// The kernel that runs `pass` of `g`.
pub fn plan(g: &Geom, pass: Pass, dtype: Dtype, isa: Isa) -> Plan {
    if dtype == Dtype::F64 || !cfg!(target_arch = "x86_64") || !isa.tile_kernel || !isa.knobs.tile_kernel {
        return match pass {
            Pass::ForwardAndWeightGrad => Plan::Apart,
            _ => Plan::Run(Route::Tiles),
        };
    }
    let k = isa.knobs;
    match pass {
        Pass::Forward => Plan::Run(forward_route(g, k)),
        // the weight gradient has no channel bound for Winograd
        Pass::WeightGrad => Plan::Run(route(g, k, 0)),
        // few positions: `dcol = w^T dy` and col2im, without flipping the (large) weight
        Pass::InputGrad if gemm(g, k) => Plan::Run(Route::Gemm),
        Pass::InputGrad if g.stride != [1; 3] => Plan::Run(if s2(g, k) {
            Route::WinogradS2
        } else if k.phase {
            Route::Phase
        } else {
            Route::Tiles
        }),
        Pass::InputGrad => match flipped(g).map(|gt| forward_route(&gt, k)) {
            Some(Route::Tiles) | None => Plan::Run(Route::Tiles),
            Some(r) => Plan::Flipped(r),
        },
        Pass::ForwardAndWeightGrad => {
            if gemm(g, k) {
                Plan::Apart
            } else if s2_forward(g, k) {
                Plan::Run(Route::WinogradS2)
            } else if k.phase && !(k.winograd && (winograd_shape(g) || dilated_shape(g))) {
                Plan::Run(if lanes(g, k) { Route::Lanes } else { Route::Phase })
            } else {
                Plan::Apart
            }
        }
    }
}

/// The forward's route (also the flipped input gradient's).
fn forward_route(g: &Geom, k: super::knobs::Knobs) -> Route {
    route(g, k, MIN_WINOGRAD_CHANNELS)
}

/// The forward's and the weight gradient's route, Winograd from `min_cin` input channels.
fn route(g: &Geom, k: super::knobs::Knobs, min_cin: usize) -> Route {
    if gemm(g, k) {
        Route::Gemm
    } else if winograd_shape(g) && k.winograd && g.cin >= min_cin {
        Route::Winograd
    } else if dilated_shape(g) && k.winograd {
        Route::Dilated
    } else if s2_forward(g, k) {
        Route::WinogradS2
    } else if lanes(g, k) {
        Route::Lanes
    } else if k.phase {
        Route::Phase
    } else {
        Route::Tiles
    }
}

/// Fewest input channels for which the Winograd forward pays: with fewer, its transforms
/// of the output (per output channel) outweigh the multiplies it saves (per channel pair),
/// and the direct kernel is faster (the input gradient of the 32 -> 1 classifier
/// convolutions is a 1 -> 32 convolution: their backward in the GwcNet-GC step took 45 ms
/// with it direct, 69 ms by Winograd). With few output channels instead, Winograd stays:
/// the direct kernel then reads `kvol` input rows for every output row it computes. (The
/// weight gradient has no such bound.)
const MIN_WINOGRAD_CHANNELS: usize = 4;

/// Fewest channels on either side for the stride-2 Winograd: the transforms cost per
/// channel, the products they save per channel pair. Against the phase kernels at
/// 48x32x64 (`dy` channels -> `dx` channels, one thread, median of 10 paired runs): 8 -> 8
/// 0.95x the time, 16 -> 16 0.71x, 32 -> 8 and 8 -> 32 0.79x.
const S2_MIN_CHANNELS: usize = 8;

/// Fewest output channels for the stride-2 Winograd's forward and weight gradient: the
/// input transform costs per input channel and the merged products save per channel pair
/// (32 -> 32 ran slower than the lane kernel, 32 -> 64 faster).
const S2_FORWARD_MIN_OUT: usize = 64;

/// Most output positions per image for [`Route::Gemm`]: up to it, one image is too few
/// work items for the other routes' split by image and tile (see `gemm.rs`). PCW-Net-TH's
/// inference at 128x256 (one image, two threads), per call of its trunk's 3x3
/// convolutions: 512 -> 512 channels at 4x8, 13.6 ms by Winograd, 25 ms by the phase
/// kernels and by the tiles; 256 -> 256 at 8x16 3.8 ms by Winograd; 256 -> 512 of
/// stride 2 to 4x8 12 ms by the lane kernel.
const GEMM_MAX_POSITIONS: usize = 128;

/// Fewest channel pairs (`cin cout`) for [`Route::Gemm`]: its GEMMs are efficient only
/// with long rows and columns, and with fewer channels the other routes are fast anyway.
const GEMM_MIN_PAIRS: usize = 128 * 128;

/// The GEMM route's shape: few positions, many channels (any kernel, stride, dilation).
pub(super) fn gemm_shape(g: &Geom) -> bool {
    g.pout() <= GEMM_MAX_POSITIONS && g.cin * g.cout >= GEMM_MIN_PAIRS
}

fn gemm(g: &Geom, k: super::knobs::Knobs) -> bool {
    k.gemm && gemm_shape(g)
}

/// Winograd's shape: stride 1, dilation 1, a kernel of 3x3x3 or 1x3x3 (2-D).
pub(super) fn winograd_shape(g: &Geom) -> bool {
    g.stride == [1; 3] && g.dil == [1; 3] && (g.k == [3, 3, 3] || g.k == [1, 3, 3])
}

/// A dilated Winograd shape: stride 1, a dilation above 1, a kernel of 3x3x3 or 1x3x3
/// (its undilated phases are Winograd's shape).
pub(super) fn dilated_shape(g: &Geom) -> bool {
    g.stride == [1; 3] && g.dil != [1; 3] && (g.k == [3, 3, 3] || g.k == [1, 3, 3])
}

/// The stride-2 Winograd's shape for the input gradient: a 3x3x3 kernel of stride 2,
/// padding 1 and dilation 1 on every axis, [`S2_MIN_CHANNELS`] each way.
pub(super) fn s2_shape(g: &Geom) -> bool {
    g.k == [3; 3] && g.stride == [2; 3] && g.pad == [1; 3] && g.dil == [1; 3] && g.cin.min(g.cout) >= S2_MIN_CHANNELS
}

/// And for the forward and weight gradient: at least 16 tiles a row (31 output columns:
/// the transforms take 16 tiles of a row at once, one vector lane each) and
/// [`S2_FORWARD_MIN_OUT`] output channels. Against the lane kernel (two threads,
/// alternating in one process), the forward, in -> out channels at the input size: 32 ->
/// 64 at 48x32x64 0.79x the time, 48 -> 64 0.77x, 64 -> 64 0.83x, 32 -> 128 0.73x, 8 ->
/// 64 0.89x; 32 -> 32 1.00-1.15x; at 24x16x32 (8 tiles a row) 64 -> 64 1.74x, 64 -> 128
/// 1.25-1.42x, 32 -> 64 1.05-1.08x. The weight gradient, from the same transform, gains
/// less (about 0.85-1.0x the lane path's time at these sizes, forward and weight gradient
/// together 0.78-0.95x).
pub(super) fn s2_forward_shape(g: &Geom) -> bool {
    s2_shape(g) && g.out[2] >= 31 && g.cout >= S2_FORWARD_MIN_OUT
}

fn s2(g: &Geom, k: super::knobs::Knobs) -> bool {
    k.winograd && k.winograd_s2 && s2_shape(g)
}

fn s2_forward(g: &Geom, k: super::knobs::Knobs) -> bool {
    k.winograd && k.winograd_s2 && s2_forward_shape(g)
}

/// The lane kernel: a stride above 1 (stride-1 inputs need no split, and the tile kernel
/// reads them as they lie), at least 32 output channels (two vectors: with one, each
/// tap's weight load serves too few multiply-adds) and 64 taps (GwcNet's first
/// convolution, 3 channels by 3x3 to 32 at stride 2, ran 5% slower here than on the phase
/// kernels); it runs on the phase kernels' split.
pub(super) fn lanes_shape(g: &Geom) -> bool {
    g.stride != [1; 3] && g.cout >= 32 && g.ck() >= 64
}

fn lanes(g: &Geom, k: super::knobs::Knobs) -> bool {
    k.lanes && k.phase && lanes_shape(g)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::conv::knobs::Knobs;

    const ON: Isa = Isa { tile_kernel: true, knobs: Knobs::DEFAULT };

    /// A 3-D geometry (`k` per axis; a 2-D one has depth 1 and kernel depth 1).
    fn geom(cin: usize, cout: usize, inp: [usize; 3], k: [usize; 3], stride: usize, pad: usize, dil: usize) -> Geom {
        let pad3: [usize; 3] = std::array::from_fn(|a| if k[a] == 1 { 0 } else { pad });
        let out = std::array::from_fn(|a| (inp[a] + 2 * pad3[a] - dil * (k[a] - 1) - 1) / stride + 1);
        Geom { cin, cout, inp, out, k, stride: [stride; 3], pad: pad3, dil: [dil; 3] }
    }

    fn all(g: &Geom, isa: Isa) -> [Plan; 4] {
        [Pass::Forward, Pass::InputGrad, Pass::WeightGrad, Pass::ForwardAndWeightGrad]
            .map(|p| plan(g, p, Dtype::F32, isa))
    }

    use Plan::{Apart, Flipped, Run};
    use Route::*;

    /// Row "Tiles": f64, and f32 without the tile kernel, whatever the shape.
    #[test]
    fn f64_and_no_vectors_take_the_tiles() {
        let g = geom(32, 32, [16, 16, 32], [3; 3], 1, 1, 1);
        for p in [Pass::Forward, Pass::InputGrad, Pass::WeightGrad] {
            assert_eq!(plan(&g, p, Dtype::F64, ON), Run(Tiles));
            assert_eq!(plan(&g, p, Dtype::F32, Isa { tile_kernel: false, ..ON }), Run(Tiles));
        }
        assert_eq!(plan(&g, Pass::ForwardAndWeightGrad, Dtype::F64, ON), Apart);
    }

    /// Row "Winograd": 3x3x3 and 2-D 3x3 of stride 1; the forward needs 4 input channels,
    /// the flipped input gradient 4 output channels, the weight gradient none.
    #[test]
    fn stride_one_3x3_takes_winograd() {
        for k in [[3, 3, 3], [1, 3, 3]] {
            let g = geom(32, 32, [8, 16, 32], k, 1, 1, 1);
            assert_eq!(all(&g, ON), [Run(Winograd), Flipped(Winograd), Run(Winograd), Apart]);
        }
        // 32 -> 1 (the classifiers): the flipped input gradient has 1 input channel
        let g = geom(32, 1, [8, 16, 32], [3; 3], 1, 1, 1);
        assert_eq!(all(&g, ON), [Run(Winograd), Flipped(Phase), Run(Winograd), Apart]);
        let g = geom(3, 32, [1, 16, 32], [1, 3, 3], 1, 1, 1);
        assert_eq!(all(&g, ON)[..3], [Run(Phase), Flipped(Winograd), Run(Winograd)]);
    }

    /// Row "Dilated": stride 1, dilation 2 (GwcNet's last feature layer).
    #[test]
    fn dilated_3x3_takes_its_phases() {
        let g = geom(32, 32, [1, 16, 32], [1, 3, 3], 1, 2, 2);
        assert_eq!(all(&g, ON), [Run(Dilated), Flipped(Dilated), Run(Dilated), Apart]);
    }

    /// Row "WinogradS2": the hourglasses' stride-2 3x3x3 convolution of padding 1.
    #[test]
    fn stride_two_3x3x3_takes_the_stride_2_winograd() {
        let g = geom(32, 64, [48, 32, 64], [3; 3], 2, 1, 1);
        assert_eq!(all(&g, ON), [Run(WinogradS2), Run(WinogradS2), Run(WinogradS2), Run(WinogradS2)]);
        // 32 output channels, or fewer than 31 output columns: the input gradient only
        let g = geom(32, 32, [48, 32, 64], [3; 3], 2, 1, 1);
        assert_eq!(all(&g, ON), [Run(Lanes), Run(WinogradS2), Run(Lanes), Run(Lanes)]);
        let g = geom(64, 64, [24, 16, 32], [3; 3], 2, 1, 1);
        assert_eq!(all(&g, ON), [Run(Lanes), Run(WinogradS2), Run(Lanes), Run(Lanes)]);
        // fewer than 8 channels: no stride-2 Winograd at all
        let g = geom(4, 64, [24, 16, 64], [3; 3], 2, 1, 1);
        assert_eq!(plan(&g, Pass::InputGrad, Dtype::F32, ON), Run(Phase));
    }

    /// Row "Lanes": strided, 32 output channels and 64 taps.
    #[test]
    fn strided_with_channels_takes_the_lanes() {
        let g = geom(32, 32, [1, 64, 128], [1, 3, 3], 2, 1, 1);
        assert_eq!(all(&g, ON), [Run(Lanes), Run(Phase), Run(Lanes), Run(Lanes)]);
        // GwcNet's first convolution: 3 channels, 27 taps
        let g = geom(3, 32, [1, 64, 128], [1, 3, 3], 2, 1, 1);
        assert_eq!(all(&g, ON), [Run(Phase), Run(Phase), Run(Phase), Run(Phase)]);
    }

    /// Row "Phase": any other convolution (1x1, 5x5, strided 3x3 with few channels).
    #[test]
    fn other_shapes_take_the_phase_kernels() {
        let g = geom(32, 32, [1, 16, 32], [1, 1, 1], 1, 0, 1);
        assert_eq!(all(&g, ON), [Run(Phase), Flipped(Phase), Run(Phase), Run(Phase)]);
        let g = geom(8, 8, [1, 16, 32], [1, 5, 5], 1, 2, 1);
        assert_eq!(all(&g, ON), [Run(Phase), Flipped(Phase), Run(Phase), Run(Phase)]);
        // a padding above dil (k - 1): the flipped padding would be negative
        let g = geom(8, 8, [1, 16, 32], [1, 3, 3], 1, 3, 1);
        assert_eq!(plan(&g, Pass::InputGrad, Dtype::F32, ON), Run(Tiles));
    }

    /// The test switches take routes out in order: Winograd off falls to the phase
    /// kernels (and takes the stride-2 Winograd with it), the phase kernels off to the
    /// tiles (and the lanes with them).
    #[test]
    fn switched_off_routes_fall_through() {
        let no_winograd = Isa { knobs: Knobs { winograd: false, ..Knobs::DEFAULT }, ..ON };
        let g = geom(32, 32, [8, 16, 32], [3; 3], 1, 1, 1);
        assert_eq!(all(&g, no_winograd), [Run(Phase), Flipped(Phase), Run(Phase), Run(Phase)]);
        let g = geom(32, 64, [48, 32, 64], [3; 3], 2, 1, 1);
        assert_eq!(all(&g, no_winograd), [Run(Lanes), Run(Phase), Run(Lanes), Run(Lanes)]);
        let no_phase = Isa { knobs: Knobs { phase: false, ..Knobs::DEFAULT }, ..ON };
        let g = geom(32, 32, [1, 64, 128], [1, 3, 3], 2, 1, 1);
        assert_eq!(all(&g, no_phase), [Run(Tiles), Run(Tiles), Run(Tiles), Apart]);
    }
}
