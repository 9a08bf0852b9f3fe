//! Elementwise unary ops. Each is a pair `f`, `df` plus what `df` reads (the input or the
//! output), so a backward keeps only that one array (dfdx's scheme).

use crate::float::c;
use crate::{Float, Var};

/// What an elementwise derivative is computed from.
#[derive(Clone, Copy)]
enum From {
    /// `df(x)`: the backward keeps the input.
    Input,
    /// `df(y)`: the backward keeps the output.
    Output,
}

fn unary<T: Float>(
    x: &Var<T>,
    name: &'static str,
    from: From,
    f: impl Fn(T) -> T + Sync,
    df: impl Fn(T) -> T + Sync + 'static,
) -> Var<T> {
    let y = std::rc::Rc::new(crate::par::map(x.value(), f));
    let g = x.graph();
    if !g.needs_grad(&[x]) {
        // a node of its own, not a constant: a traced graph must see the op
        return g.op_shared(name, y, &[x], |_, _| unreachable!("no gradient was asked for"));
    }
    let saved = match from {
        From::Input => x.shared(),
        From::Output => y.clone(),
    };
    g.op_shared(name, y, &[x], move |mut grad, _| {
        crate::par::zip_in_place(&mut grad, &saved, |g, s| g * df(s));
        vec![Some(grad)]
    })
}

/// Notes `x`'s regions for the kink record ([`crate::kinks`]) of a piecewise op.
fn note_regions<T: Float>(x: &Var<T>, name: &'static str, region: impl Fn(T) -> u32) {
    x.graph().note_kink(name, || x.value().iter().map(move |&v| region(v)));
}

impl<T: Float> Var<T> {
    /// `-x`, any shape.
    pub fn neg(&self) -> Var<T> {
        let y = self.value().mapv(|v| -v);
        self.graph().op("neg", y, &[self], |grad, _| vec![Some(grad.mapv_into(|v| -v))])
    }

    /// `x + s` for a scalar `s`.
    pub fn add_scalar(&self, s: T) -> Var<T> {
        let y = self.value().mapv(|v| v + s);
        self.graph().op("add_scalar", y, &[self], |grad, _| vec![Some(grad)])
    }

    /// `x * s` for a scalar `s`.
    pub fn mul_scalar(&self, s: T) -> Var<T> {
        let y = self.value().mapv(|v| v * s);
        self.graph().op("mul_scalar", y, &[self], move |grad, _| vec![Some(grad.mapv_into(|v| v * s))])
    }

    /// `e^x`.
    pub fn exp(&self) -> Var<T> {
        unary(self, "exp", From::Output, |v| v.exp(), |y| y)
    }

    /// Natural logarithm.
    pub fn log(&self) -> Var<T> {
        unary(self, "log", From::Input, |v| v.ln(), |x| x.recip())
    }

    /// Square root.
    pub fn sqrt(&self) -> Var<T> {
        unary(self, "sqrt", From::Output, |v| v.sqrt(), |y| c::<T>(0.5) / y)
    }

    /// `|x|`; the subgradient at 0 is 0.
    pub fn abs(&self) -> Var<T> {
        note_regions(self, "abs", |v| (sign(v) + T::one()).as_f64() as u32);
        unary(self, "abs", From::Input, |v| v.abs(), sign)
    }

    /// `x^p` for a scalar exponent.
    pub fn powf(&self, p: T) -> Var<T> {
        unary(self, "powf", From::Input, move |v| v.powf(p), move |x| p * x.powf(p - T::one()))
    }

    /// `max(x, 0)`; gradient 0 at 0 (as PyTorch).
    pub fn relu(&self) -> Var<T> {
        note_regions(self, "relu", |v| u32::from(v > T::zero()));
        unary(
            self,
            "relu",
            From::Output,
            |v| if v > T::zero() { v } else { T::zero() },
            |y| {
                if y > T::zero() {
                    T::one()
                } else {
                    T::zero()
                }
            },
        )
    }

    /// ReLU6, `min(max(x, 0), 6)` (MobileNet's); the gradient is 1 strictly inside
    /// `(0, 6)` and 0 at exactly 0 and 6, as PyTorch's (`hardtanh`'s) backward.
    pub fn relu6(&self) -> Var<T> {
        let six = c::<T>(6.0);
        note_regions(self, "relu6", relu6_region);
        let out = unary(self, "relu6", From::Output, relu6_value, move |y| {
            if y > T::zero() && y < six {
                T::one()
            } else {
                T::zero()
            }
        });
        out.graph().lower(&out, |l| {
            let x = l.input(self);
            let (lo, hi) = (l.floats(ndarray::arr0(0.0f32).into_dyn()), l.floats(ndarray::arr0(6.0f32).into_dyn()));
            l.node("Clip", &[x, lo, hi], vec![])
        });
        out
    }

    /// [`Var::relu6`] taking `self`: where no gradient is asked through it and nothing else
    /// holds its value (a convolution's output in inference, as in MobileStereoNet's
    /// blocks), the value is clamped in place, without a new array and its page faults;
    /// elsewhere it is [`Var::relu6`]. The same values either way.
    pub fn into_relu6(mut self) -> Var<T> {
        if self.graph().is_tracing() || self.unique_value_mut().is_none() {
            return self.relu6();
        }
        note_regions(&self, "relu6", relu6_region);
        crate::par::map_in_place(self.unique_value_mut().expect("checked above"), relu6_value);
        crate::profile::forward_done("relu6");
        self.into_constant()
    }

    /// Mish, `x tanh(softplus(x))` (PCW-Net's activation), with PyTorch's softplus
    /// threshold: `softplus(x) = x` for `x > 20`, else `ln(1 + e^x)`. The derivative is
    /// the one PyTorch's autograd takes through that composition:
    /// `tanh(sp) + x (1 - tanh(sp)^2) sp'`, `sp' = e^x / (e^x + 1)` (1 above 20). Both are
    /// computed from one exponential ([`mish_value`], [`mish_grad`]).
    pub fn mish(&self) -> Var<T> {
        let out = unary(self, "mish", From::Input, mish_value, mish_grad);
        // Mish is an ONNX operator only from opset 18 on: x tanh(softplus(x)) at 17
        out.graph().lower(&out, |l| {
            let x = l.input(self);
            let sp = l.node("Softplus", &[x], vec![]);
            let t = l.node("Tanh", &[sp], vec![]);
            l.node("Mul", &[x, t], vec![])
        });
        out
    }

    /// `x` for x > 0, `slope * x` otherwise (the gradient at 0 is `slope`, as PyTorch).
    pub fn leaky_relu(&self, slope: T) -> Var<T> {
        note_regions(self, "leaky_relu", |v| u32::from(v > T::zero()));
        let out = unary(
            self,
            "leaky_relu",
            From::Input,
            move |v| if v > T::zero() { v } else { v * slope },
            move |x| if x > T::zero() { T::one() } else { slope },
        );
        out.graph().lower(&out, |l| {
            let x = l.input(self);
            l.node("LeakyRelu", &[x], vec![("alpha", crate::lower::Attr::Float(slope.as_f64() as f32))])
        });
        out
    }

    /// Logistic sigmoid `1 / (1 + e^-x)`, computed without overflow.
    pub fn sigmoid(&self) -> Var<T> {
        unary(self, "sigmoid", From::Output, sigmoid, |y| y * (T::one() - y))
    }

    /// Hyperbolic tangent.
    pub fn tanh(&self) -> Var<T> {
        unary(self, "tanh", From::Output, |v| v.tanh(), |y| T::one() - y * y)
    }

    /// `ln(1 + e^x)`, computed without overflow.
    pub fn softplus(&self) -> Var<T> {
        unary(self, "softplus", From::Input, |v| v.max(T::zero()) + (-v.abs()).exp().ln_1p(), sigmoid)
    }

    /// Clamps into `[lo, hi]`; the gradient passes where `lo <= x <= hi` (as PyTorch).
    pub fn clamp(&self, lo: T, hi: T) -> Var<T> {
        assert!(lo <= hi, "clamp: lo {lo} > hi {hi}");
        note_regions(self, "clamp", |v| u32::from(v >= lo) + u32::from(v > hi));
        unary(
            self,
            "clamp",
            From::Input,
            move |v| v.max(lo).min(hi),
            move |x| {
                if x >= lo && x <= hi {
                    T::one()
                } else {
                    T::zero()
                }
            },
        )
    }
}

/// ReLU6 at `x` (0 for NaN, as `max(x, 0)` with the comparison false).
#[inline(always)]
fn relu6_value<T: Float>(x: T) -> T {
    if x > T::zero() {
        x.min(c(6.0))
    } else {
        T::zero()
    }
}

/// ReLU6's kink regions: below or at 0, inside, at or above 6.
fn relu6_region<T: Float>(x: T) -> u32 {
    u32::from(x > T::zero()) + u32::from(x >= c(6.0))
}

/// Mish at `x` from one exponential: with `e = e^x` and `n = e (e + 2)`,
/// `tanh(ln(1 + e)) = ((1 + e)^2 - 1) / ((1 + e)^2 + 1) = n / (n + 2)`, so
/// `mish(x) = x n / (n + 2)` (no cancellation: every term is positive). Above the softplus
/// threshold 20, `tanh(x)` rounds to 1 in f32 and f64, so `mish(x) = x`.
#[inline(always)]
fn mish_value<T: Float>(x: T) -> T {
    let twenty = c::<T>(20.0);
    // clamped, so that e^x cannot overflow on the branch-free path (NaN stays NaN: y is)
    let e = x.min(twenty).exp_fast();
    let n = e * (e + c(2.0));
    let y = x * n / (n + c(2.0));
    if x > twenty {
        x
    } else {
        y
    }
}

/// The derivative of Mish at `x` (see [`Var::mish`]) from the same exponential: with
/// `t = n / (n + 2)`, `1 - t^2 = 4 (1 + e)^2 / (n + 2)^2` and `sp' = e / (1 + e)`, so
/// `mish'(x) = t + 4 x e (1 + e) / (n + 2)^2`; 1 above the threshold.
#[inline(always)]
fn mish_grad<T: Float>(x: T) -> T {
    let twenty = c::<T>(20.0);
    let e = x.min(twenty).exp_fast();
    let n = e * (e + c(2.0));
    let d = n + c(2.0);
    let g = n / d + c::<T>(4.0) * x * e * (e + T::one()) / (d * d);
    if x > twenty {
        T::one()
    } else {
        g
    }
}

/// Sign with `sign(0) = 0`.
pub fn sign<T: Float>(x: T) -> T {
    if x > T::zero() {
        T::one()
    } else if x < T::zero() {
        -T::one()
    } else {
        T::zero()
    }
}

/// Numerically stable logistic function.
pub fn sigmoid<T: Float>(x: T) -> T {
    if x >= T::zero() {
        T::one() / (T::one() + (-x).exp())
    } else {
        let e = x.exp();
        e / (T::one() + e)
    }
}
