//! Average pooling over the last two axes.

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Var};

/// `avg_pool2d`: `x [.., H, W]` -> `[.., (H - kh) / sh + 1, (W - kw) / sw + 1]`, each output
/// the mean of its `kh x kw` window (no padding, floor mode, as PyTorch's defaults).
pub fn avg_pool2d<T: Float>(x: &Var<T>, kernel: [usize; 2], stride: [usize; 2]) -> Var<T> {
    let shape = x.shape().to_vec();
    let n = shape.len();
    assert!(n >= 2, "avg_pool2d: input {shape:?} needs two spatial axes");
    let (h, w) = (shape[n - 2], shape[n - 1]);
    let ([kh, kw], [sh, sw]) = (kernel, stride);
    assert!(
        kh > 0 && kw > 0 && sh > 0 && sw > 0,
        "avg_pool2d: kernel {kernel:?} and stride {stride:?} must be positive"
    );
    assert!(kh <= h && kw <= w, "avg_pool2d: kernel {kernel:?} larger than input {shape:?}");
    let (oh, ow) = ((h - kh) / sh + 1, (w - kw) / sw + 1);
    let planes: usize = shape[..n - 2].iter().product();
    let mut out_shape = shape[..n - 2].to_vec();
    out_shape.extend([oh, ow]);
    let scale = T::from_f64(1.0 / (kh * kw) as f64);
    let xs = x.value().as_standard_layout();
    let xd = xs.as_slice().expect("standard layout");
    let mut y = vec![T::zero(); planes * oh * ow];
    for p in 0..planes {
        let src = &xd[p * h * w..(p + 1) * h * w];
        for i in 0..oh {
            for j in 0..ow {
                let mut acc = T::zero();
                for a in 0..kh {
                    let row = &src[(i * sh + a) * w + j * sw..][..kw];
                    acc += row.iter().copied().sum::<T>();
                }
                y[(p * oh + i) * ow + j] = acc * scale;
            }
        }
    }
    let y = ArrayD::from_shape_vec(IxDyn(&out_shape), y).expect("shape");
    let out = x.graph().op("avg_pool2d", y, &[x], move |dy, _| {
        let dys = dy.as_standard_layout();
        let dd = dys.as_slice().expect("standard layout");
        let mut dx = vec![T::zero(); planes * h * w];
        for p in 0..planes {
            let dst = &mut dx[p * h * w..(p + 1) * h * w];
            for i in 0..oh {
                for j in 0..ow {
                    let g = dd[(p * oh + i) * ow + j] * scale;
                    for a in 0..kh {
                        for v in &mut dst[(i * sh + a) * w + j * sw..][..kw] {
                            *v += g;
                        }
                    }
                }
            }
        }
        vec![Some(ArrayD::from_shape_vec(IxDyn(&shape), dx).expect("shape"))]
    });
    out.graph().lower(&out, |l| {
        use autograd::lower::{ints, Attr};
        let xv = l.input(x);
        let attrs = vec![("kernel_shape", Attr::Ints(ints(&kernel))), ("strides", Attr::Ints(ints(&stride)))];
        if n == 4 {
            return l.node("AveragePool", &[xv], attrs);
        }
        // the runtime pools [N, C, H, W]: other leading axes fold into N
        let folded = l.ints(&ints(&[planes, 1, h, w]));
        let xf = l.node("Reshape", &[xv, folded], vec![]);
        let y = l.node("AveragePool", &[xf], attrs);
        let back = l.ints(&ints(out.shape()));
        l.node("Reshape", &[y, back], vec![])
    });
    out
}
