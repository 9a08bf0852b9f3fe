//! Streaming stores of large outputs (`ops::conv::simd::store_out`) change no bit: every
//! Winograd output transform that streams (F(2x2x2, 3x3x3), F(2x4x4, 3x3x3), F(4x4, 3x3),
//! the stride-2 input gradient, a transposed convolution's forward, and the stride-2
//! forward) gives the same
//! values streamed as stored plainly, and the broken variant (streamed vectors negated)
//! shows that the comparison reaches the streamed stores.
//!
//! A test binary of its own: the streaming switches are process-wide. Its allocator
//! aligns every buffer to 64 bytes, so that lines of a multiple of 16 values start on
//! the boundary streaming needs (and the streamed stores are taken).

use ops::conv::knobs::tweak;
use std::alloc::{GlobalAlloc, Layout, System};

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::Graph;
use ops::conv::simd;

struct Aligned;

/// Every allocation aligned to at least 64 bytes (the same layout for alloc and free).
fn aligned(layout: Layout) -> Layout {
    layout.align_to(64).expect("a valid layout")
}

unsafe impl GlobalAlloc for Aligned {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        System.alloc(aligned(layout))
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, aligned(layout))
    }
}

#[global_allocator]
static GLOBAL: Aligned = Aligned;

fn random(shape: &[usize], seed: usize) -> ArrayD<f32> {
    let n: usize = shape.iter().product();
    let v = (0..n).map(|i| (((i + seed) * 7919) % 1009) as f32 / 1009.0 - 0.5).collect();
    ArrayD::from_shape_vec(IxDyn(shape), v).expect("shape")
}

/// The bits of every case's output, as each is computed now.
fn outputs() -> Vec<(&'static str, Vec<u32>)> {
    let g = Graph::<f32>::inference();
    let bits = |v: &autograd::Var<f32>| v.value().iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    let mut out = Vec::new();
    // F(2x2x2, 3x3x3): lines of 32
    let (x, w) = (g.constant(random(&[1, 8, 6, 8, 32], 1)), g.constant(random(&[16, 8, 3, 3, 3], 2)));
    out.push(("F(2x2x2, 3x3x3)", bits(&ops::conv3d(&x, &w, None, [1; 3], [1; 3], [1; 3]))));
    // F(2x4x4, 3x3x3), forced at this size
    tweak(|k| k.f244_forced = true);
    let (x, w) = (g.constant(random(&[1, 8, 4, 8, 64], 3)), g.constant(random(&[16, 8, 3, 3, 3], 4)));
    out.push(("F(2x4x4, 3x3x3)", bits(&ops::conv3d(&x, &w, None, [1; 3], [1; 3], [1; 3]))));
    tweak(|k| k.f244_forced = false);
    // F(4x4, 3x3): a 2-D convolution, lines of 64
    let (x, w) = (g.constant(random(&[1, 8, 12, 64], 5)), g.constant(random(&[16, 8, 3, 3], 6)));
    out.push(("F(4x4, 3x3)", bits(&ops::conv2d(&x, &w, None, [1; 2], [1; 2], [1; 2]))));
    // the stride-2 Winograd input gradient: a transposed convolution's forward to lines of 64
    let (x, w) = (g.constant(random(&[1, 16, 4, 4, 32], 7)), g.constant(random(&[16, 8, 3, 3, 3], 8)));
    out.push(("stride-2 input gradient", bits(&ops::conv_transpose3d(&x, &w, None, [2; 3], [1; 3], [1; 3], [1; 3]))));
    // the stride-2 Winograd forward (64 output channels, 32 output columns): lines of 32
    let (x, w) = (g.constant(random(&[1, 8, 4, 4, 64], 9)), g.constant(random(&[64, 8, 3, 3, 3], 10)));
    out.push(("stride-2 forward", bits(&ops::conv3d(&x, &w, None, [2; 3], [1; 3], [1; 3]))));
    out
}

#[test]
fn streamed_outputs_are_the_plain_ones_bit_for_bit() {
    if !ops::conv::kernel::available() {
        eprintln!("no AVX2: the vector kernels (and their streaming stores) do not run here");
        return;
    }
    scve::threads::set_threads(2);
    ops::conv::knobs::set_stream_test(usize::MAX, false);
    let plain = outputs();
    ops::conv::knobs::set_stream_test(0, false);
    let streamed = outputs();
    ops::conv::knobs::set_stream_test(0, true);
    let broken = outputs();
    ops::conv::knobs::set_stream_test(simd::STREAM_BYTES, false);
    for ((name, p), ((_, s), (_, b))) in plain.iter().zip(streamed.iter().zip(&broken)) {
        assert!(p == s, "{name}: the streamed output differs from the plain one");
        let changed = p.iter().zip(b).filter(|(a, b)| a != b).count();
        // every output line here is whole vectors on the 64-byte boundary: all streamed
        assert!(changed > p.len() / 2, "{name}: the broken streaming changed only {changed} of {} values", p.len());
    }
}
