//! Finite-difference gradchecks of the convolutions over random shapes and attributes:
//! strides 1-3, padding 0-2, dilation 1-2, output_padding below the stride, odd sizes,
//! batch above 1, with and without bias. The tests of each f32 kernel (every route on and
//! off against f64, the broken variants) sit beside the kernels, in `ops/src/conv/tests/`.

#[path = "../ops/src/conv/tests/cases.rs"]
mod cases;
mod common;

use cases::{a2, a3, case, conv_inputs, fits, fits_transpose};
use common::*;
use ops::conv::geometry;
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(24))]

    #[test]
    fn conv2d(c in case(2)) {
        prop_assume!(fits(&c));
        assert_grad(|_, v| ops::conv2d(&v[0], &v[1], v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.dil)), &conv_inputs(&c, false));
    }

    #[test]
    fn conv3d(c in case(3)) {
        prop_assume!(fits(&c));
        assert_grad(|_, v| ops::conv3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.dil)), &conv_inputs(&c, false));
    }

    #[test]
    fn conv_transpose2d(c in case(2)) {
        prop_assume!(fits_transpose(&c));
        assert_grad(
            |_, v| ops::conv_transpose2d(&v[0], &v[1], v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.out_pad), a2(&c.dil)),
            &conv_inputs(&c, true),
        );
    }

    #[test]
    fn conv_transpose3d(c in case(3)) {
        prop_assume!(fits_transpose(&c));
        assert_grad(
            |_, v| ops::conv_transpose3d(&v[0], &v[1], v.get(2), a3(&c.stride), a3(&c.pad), a3(&c.out_pad), a3(&c.dil)),
            &conv_inputs(&c, true),
        );
    }

    /// Grouped convolutions, depthwise ones (one input channel per group, a channel
    /// multiplier of 1-3) in half the cases, any strides, paddings and dilations.
    #[test]
    fn conv2d_grouped(c in case(2), groups in 1usize..=4, cin_g in 1usize..=3, cout_g in 1usize..=3,
                      depthwise in any::<bool>()) {
        prop_assume!(fits(&c));
        let cin_g = if depthwise { 1 } else { cin_g };
        let (cin, cout) = (groups * cin_g, groups * cout_g);
        let mut inputs = vec![
            rand_arr(c.seed, &[c.batch, cin, c.size[0], c.size[1]]),
            rand_arr(c.seed ^ 1, &[cout, cin_g, c.k[0], c.k[1]]),
        ];
        if c.bias {
            inputs.push(rand_arr(c.seed ^ 2, &[cout]));
        }
        assert_grad(
            |_, v| ops::conv2d_grouped(&v[0], &v[1], v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.dil), groups),
            &inputs,
        );
    }

    /// Strided (non-contiguous) input and weight views give the same gradients.
    #[test]
    fn conv2d_strided_inputs(c in case(2)) {
        prop_assume!(fits(&c));
        let inputs = conv_inputs(&c, false);
        let stored: Vec<_> = inputs.iter().map(|a| storage(a, true)).collect();
        assert_grad(
            |_, v| ops::conv2d(&logical(&v[0], true), &logical(&v[1], true), v.get(2), a2(&c.stride), a2(&c.pad), a2(&c.dil)),
            &stored,
        );
    }
}

/// Tiles of the engine: an output larger than one tile (and not a multiple of it) must
/// still be exact; compared against a direct sum.
#[test]
fn conv3d_across_tile_boundaries_matches_direct_sum() {
    use autograd::Graph;
    let (cin, cout, d, h, w) = (2, 3, 5, 19, 37); // 3515 positions: several tiles, one partial
    let tile = ops::conv::tile_len(cin * 27);
    assert!(d * h * w > tile && (d * h * w) % tile != 0);
    let x = rand_arr(1, &[2, cin, d, h, w]);
    let k = rand_arr(2, &[cout, cin, 3, 3, 3]);
    let g = Graph::<f64>::new();
    let y = ops::conv3d(&g.constant(x.clone()), &g.constant(k.clone()), None, [1; 3], [1; 3], [1; 3]);
    let y = y.value();
    for &(b, co, z, yy, xx) in &[(0, 0, 0, 0, 0), (1, 2, 2, 8, 36), (0, 1, 1, 4, 20), (1, 0, 2, 0, 13)] {
        let mut want = 0.0;
        for ci in 0..cin {
            for (kz, ky, kx) in itertools(3) {
                let (iz, iy, ix) = (z as isize + kz - 1, yy as isize + ky - 1, xx as isize + kx - 1);
                if iz >= 0 && iy >= 0 && ix >= 0 && (iz as usize) < d && (iy as usize) < h && (ix as usize) < w {
                    want += x[[b, ci, iz as usize, iy as usize, ix as usize]]
                        * k[[co, ci, kz as usize, ky as usize, kx as usize]];
                }
            }
        }
        let got = y[[b, co, z, yy, xx]];
        approx::assert_abs_diff_eq!(got, want, epsilon = 1e-12);
    }
}

fn itertools(k: isize) -> Vec<(isize, isize, isize)> {
    let mut v = Vec::new();
    for a in 0..k {
        for b in 0..k {
            for c in 0..k {
                v.push((a, b, c));
            }
        }
    }
    v
}
