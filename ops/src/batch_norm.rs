//! Batch normalisation over the channel axis of `[B, C, ...]` (2-D and 3-D feature maps
//! alike), PyTorch's semantics: train mode normalises with the batch statistics (biased
//! variance) and moves the running statistics by `momentum` (unbiased variance); eval mode
//! normalises with the running statistics. Channels run in parallel; each channel's sums
//! are sequential (in f64), so results do not depend on the thread count.

use autograd::ndarray::ArrayD;
use autograd::{Float, Var};

use crate::parallel::SharedMut;

/// Per-channel statistics used by the forward, kept for the backward.
struct Stats {
    mean: Vec<f64>,
    invstd: Vec<f64>,
}

/// Iterates the `B` contiguous blocks of channel `c` in a `[B, C, S]` buffer.
fn blocks<T: Copy>(x: &[T], c: usize, channels: usize, s: usize) -> impl Iterator<Item = &[T]> {
    x.chunks_exact(channels * s).map(move |img| &img[c * s..(c + 1) * s])
}

/// Lanes of the f64 sums below: eight independent accumulators, so the loop vectorises;
/// they are added in a fixed order, so the sum does not depend on anything but the data.
const LANES: usize = 8;

/// `sum f(a[i], b[i])` over the slices' common length in f64, over [`LANES`]
/// accumulators: element `i` goes to lane `i % LANES`, the tail to lanes `0, 1, ...`.
/// Whole chunks of lanes, so that the loop has no bounds checks and vectorises (indexing
/// kept it to scalar conversions and adds: a third of the step's batch-norm time).
#[inline(always)]
fn sum_lanes<T: Copy, U: Copy>(a: &[T], b: &[U], f: impl Fn(T, U) -> f64) -> f64 {
    let mut acc = [0.0f64; LANES];
    let (ca, cb) = (a.chunks_exact(LANES), b[..a.len()].chunks_exact(LANES));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (ka, kb) in ca.zip(cb) {
        for l in 0..LANES {
            acc[l] += f(ka[l], kb[l]);
        }
    }
    for (l, (&x, &y)) in ra.iter().zip(rb).enumerate() {
        acc[l] += f(x, y);
    }
    acc.iter().sum()
}

/// `y = (x - mean) / sqrt(var + eps) * weight + bias` per channel. `x [B, C, ...]`;
/// `weight`, `bias`, `running_mean`, `running_var` `[C]`. In train mode the running
/// statistics are updated in place: `r = (1 - momentum) r + momentum * stat`.
#[allow(clippy::too_many_arguments)]
pub fn batch_norm<T: Float>(
    x: &Var<T>,
    weight: Option<&Var<T>>,
    bias: Option<&Var<T>>,
    running_mean: &mut ArrayD<T>,
    running_var: &mut ArrayD<T>,
    training: bool,
    momentum: f64,
    eps: f64,
) -> Var<T> {
    normalise(x, weight, bias, running_mean, running_var, training, momentum, eps, false)
}

/// `relu(batch_norm(x, ...))` as one op, equal to the two bit for bit (values, gradients
/// and the kink record): the ReLU is applied as each value is written, and its gradient
/// `dy * (z > 0)` is taken inside the batch norm's backward, from the pre-activation `z`
/// recomputed from `x` exactly as the forward computed it. Saves the ReLU's passes over
/// the feature map and its copy of it (every `convbn` + ReLU of the networks).
#[allow(clippy::too_many_arguments)]
pub fn batch_norm_relu<T: Float>(
    x: &Var<T>,
    weight: Option<&Var<T>>,
    bias: Option<&Var<T>>,
    running_mean: &mut ArrayD<T>,
    running_var: &mut ArrayD<T>,
    training: bool,
    momentum: f64,
    eps: f64,
) -> Var<T> {
    normalise(x, weight, bias, running_mean, running_var, training, momentum, eps, true)
}

/// The forward's affine map of one channel, `z = (x - mean) a + beta` in `T` (subtracting
/// first keeps the digits of values near the mean), and the ReLU's gate on it.
#[derive(Clone, Copy)]
struct Affine<T> {
    mean: T,
    a: T,
    beta: T,
}

impl<T: Float> Affine<T> {
    fn of(stats: &Stats, gamma: &[f64], beta: &[f64], ch: usize) -> Self {
        let a = stats.invstd[ch] * gamma[ch];
        Affine { mean: T::from_f64(stats.mean[ch]), a: T::from_f64(a), beta: T::from_f64(beta[ch]) }
    }
    #[inline(always)]
    fn z(self, x: T) -> T {
        (x - self.mean) * self.a + self.beta
    }
    /// `relu(z)`, as `Var::relu` computes it.
    #[inline(always)]
    fn relu(self, x: T) -> T {
        let z = self.z(x);
        if z > T::zero() {
            z
        } else {
            T::zero()
        }
    }
    /// `dy` through the ReLU, as `Var::relu`'s backward computes it: `dy * 1` or `dy * 0`.
    #[inline(always)]
    fn gate(self, dy: T, x: T) -> T {
        dy * if self.z(x) > T::zero() { T::one() } else { T::zero() }
    }
}

#[allow(clippy::too_many_arguments)]
fn normalise<T: Float>(
    x: &Var<T>,
    weight: Option<&Var<T>>,
    bias: Option<&Var<T>>,
    running_mean: &mut ArrayD<T>,
    running_var: &mut ArrayD<T>,
    training: bool,
    momentum: f64,
    eps: f64,
    relu: bool,
) -> Var<T> {
    let shape = x.shape().to_vec();
    assert!(shape.len() >= 2, "batch_norm: input {shape:?} needs a channel axis");
    let c = shape[1];
    for (name, v) in [("weight", weight.map(|v| v.shape())), ("bias", bias.map(|v| v.shape()))] {
        if let Some(s) = v {
            assert_eq!(s, [c], "batch_norm: {name} {s:?} for input {shape:?}");
        }
    }
    for (name, r) in [("running_mean", &*running_mean), ("running_var", &*running_var)] {
        assert_eq!(r.shape(), [c], "batch_norm: {name} {:?} for input {shape:?}", r.shape());
    }
    let s: usize = shape[2..].iter().product();
    let n = shape[0] * s;
    assert!(!training || n > 1, "batch_norm: train mode needs more than one value per channel, input {shape:?}");
    let xs = x.value().as_standard_layout();
    let xd = xs.as_slice().expect("standard layout");
    let gamma: Vec<f64> = weight.map_or(vec![1.0; c], |w| w.value().iter().map(|v| v.as_f64()).collect());
    let beta: Vec<f64> = bias.map_or(vec![0.0; c], |b| b.value().iter().map(|v| v.as_f64()).collect());

    let stats = if training {
        let per: Vec<(f64, f64)> = crate::parallel::map_indices(
            c,
            #[inline(always)]
            |ch| {
                let sum: f64 = blocks(xd, ch, c, s).map(|b| sum_lanes(b, b, |v, _| v.as_f64())).sum();
                let mean = sum / n as f64;
                let sq: f64 = blocks(xd, ch, c, s)
                    .map(|b| {
                        sum_lanes(b, b, |v, _| {
                            let d = v.as_f64() - mean;
                            d * d
                        })
                    })
                    .sum();
                (mean, sq / n as f64)
            },
        );
        let m = momentum;
        for (ch, &(mean, var)) in per.iter().enumerate() {
            let unbiased = var * n as f64 / (n - 1) as f64;
            running_mean[[ch]] = T::from_f64((1.0 - m) * running_mean[[ch]].as_f64() + m * mean);
            running_var[[ch]] = T::from_f64((1.0 - m) * running_var[[ch]].as_f64() + m * unbiased);
        }
        Stats {
            mean: per.iter().map(|p| p.0).collect(),
            invstd: per.iter().map(|p| 1.0 / (p.1 + eps).sqrt()).collect(),
        }
    } else {
        Stats {
            mean: running_mean.iter().map(|v| v.as_f64()).collect(),
            invstd: running_var.iter().map(|v| 1.0 / (v.as_f64() + eps).sqrt()).collect(),
        }
    };

    // SAFETY: the channels write every value of y, each its own blocks, reading none
    let y = unsafe {
        crate::parallel::written(xd.len(), |yp: SharedMut<T>| {
            crate::parallel::map_indices(
                c,
                #[inline(always)]
                |ch| {
                    let f = Affine::<T>::of(&stats, &gamma, &beta, ch);
                    for img in 0..shape[0] {
                        let off = (img * c + ch) * s;
                        let (out, xs) = (yp.uninit(off, s), &xd[off..off + s]);
                        if relu {
                            out.iter_mut().zip(xs).for_each(|(o, &v)| {
                                o.write(f.relu(v));
                            });
                        } else {
                            out.iter_mut().zip(xs).for_each(|(o, &v)| {
                                o.write(f.z(v));
                            });
                        }
                    }
                },
            );
        })
    };
    let y = ArrayD::from_shape_vec(x.value().raw_dim(), y).expect("x's shape");
    if relu {
        // the ReLU's record, on its output: y > 0 exactly where its input z > 0
        x.graph().note_kink("relu", || y.iter().map(|&v| u32::from(v > T::zero())));
    }

    let xv = x.shared();
    let inputs: Vec<&Var<T>> = [Some(x), weight, bias].into_iter().flatten().collect();
    let (has_w, has_b) = (weight.is_some(), bias.is_some());
    let name = if relu { "batch_norm_relu" } else { "batch_norm" };
    let out = x.graph().op(name, y, &inputs, move |dy, need| {
        let dys = dy.as_standard_layout();
        let dyd = dys.as_slice().expect("standard layout");
        let xs = xv.as_standard_layout();
        let xd = xs.as_slice().expect("standard layout");
        // per channel: sum(dy), sum(dy * xhat)
        let sums: Vec<(f64, f64)> = crate::parallel::map_indices(
            c,
            #[inline(always)]
            |ch| {
                let (mean, inv) = (stats.mean[ch], stats.invstd[ch]);
                let f = Affine::<T>::of(&stats, &gamma, &beta, ch);
                let (mut sd, mut sdx) = (0.0, 0.0);
                for (xb, db) in blocks(xd, ch, c, s).zip(blocks(dyd, ch, c, s)) {
                    // sum dy (x - mean) inv = inv (sum dy x - mean sum dy), summed directly
                    // for accuracy
                    if relu {
                        sd += sum_lanes(db, xb, |d, x| f.gate(d, x).as_f64());
                        sdx += sum_lanes(db, xb, |d, x| f.gate(d, x).as_f64() * (x.as_f64() - mean)) * inv;
                    } else {
                        sd += sum_lanes(db, db, |d, _| d.as_f64());
                        sdx += sum_lanes(db, xb, |d, x| d.as_f64() * (x.as_f64() - mean)) * inv;
                    }
                }
                (sd, sdx)
            },
        );
        let dx = need[0].then(|| {
            // SAFETY: the channels write every value of dx, each its own blocks, reading none
            let dx = unsafe {
                crate::parallel::written(xd.len(), |dp: SharedMut<T>| {
                    crate::parallel::map_indices(
                        c,
                        #[inline(always)]
                        |ch| {
                            let (mean, inv, g) = (stats.mean[ch], stats.invstd[ch], gamma[ch]);
                            let (md, mdx) = (sums[ch].0 / n as f64, sums[ch].1 / n as f64);
                            // dx = g inv (dy - md - xhat mdx) with xhat = (x - mean) inv, that
                            // is dx = dy a + (x - mean) b + c per channel (train mode; eval:
                            // dx = dy a)
                            let a = g * inv;
                            let (b, c0) = if training { (-a * inv * mdx, -a * md) } else { (0.0, 0.0) };
                            let (mt, at, bt, ct) = (T::from_f64(mean), T::from_f64(a), T::from_f64(b), T::from_f64(c0));
                            let f = Affine::<T>::of(&stats, &gamma, &beta, ch);
                            for img in 0..shape[0] {
                                let off = (img * c + ch) * s;
                                let out = dp.uninit(off, s).iter_mut().zip(&xd[off..off + s]).zip(&dyd[off..off + s]);
                                if relu {
                                    out.for_each(|((o, &xv), &dv)| {
                                        o.write(f.gate(dv, xv) * at + (xv - mt) * bt + ct);
                                    });
                                } else {
                                    out.for_each(|((o, &xv), &dv)| {
                                        o.write(dv * at + (xv - mt) * bt + ct);
                                    });
                                }
                            }
                        },
                    );
                })
            };
            ArrayD::from_shape_vec(xv.raw_dim(), dx).expect("x's shape")
        });
        let vec_of = |f: &dyn Fn(&(f64, f64)) -> f64| {
            ArrayD::from_shape_vec(autograd::ndarray::IxDyn(&[c]), sums.iter().map(|p| T::from_f64(f(p))).collect())
                .expect("[C]")
        };
        let mut grads = vec![dx];
        let mut k = 1;
        if has_w {
            grads.push(need[k].then(|| vec_of(&|p| p.1)));
            k += 1;
        }
        if has_b {
            grads.push(need[k].then(|| vec_of(&|p| p.0)));
        }
        grads
    });
    // evaluation's batch norm is ONNX's, running statistics as constants (converted only
    // while tracing)
    if !training {
        let (mean, var) = (&*running_mean, &*running_var);
        out.graph().lower(&out, |l| {
            let f32s = |a: &ArrayD<T>| a.mapv(|v| v.as_f64() as f32);
            let xv = l.input(x);
            let ones = || autograd::ndarray::ArrayD::from_elem(autograd::ndarray::IxDyn(&[c]), 1.0f32);
            let scale = match weight {
                Some(w) => l.input(w),
                None => l.floats(ones()),
            };
            let shift = match bias {
                Some(b) => l.input(b),
                None => l.floats(ones().mapv(|_| 0.0)),
            };
            let (m, v) = (l.floats(f32s(mean)), l.floats(f32s(var)));
            let attrs = vec![("epsilon", autograd::lower::Attr::Float(eps as f32))];
            let y = l.node("BatchNormalization", &[xv, scale, shift, m, v], attrs);
            if relu {
                l.node("Relu", &[y], vec![])
            } else {
                y
            }
        });
    }
    out
}
