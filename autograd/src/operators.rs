//! `+ - * /` on [`Var`], so that equations read as written: between vars (NumPy
//! broadcasting, as [`Var::add`] and the others) and with an `f64` scalar on either side,
//! e.g. `sigma = 3.0 * (1.0 - &conf) + 0.5`. Each operator is the named method it stands
//! for; owned and borrowed vars both work.

use std::ops::{Add, Div, Mul, Neg, Sub};

use crate::{Float, Var};

/// `var op var` for every mix of owned and borrowed operands.
macro_rules! var_var {
    ($tr:ident, $f:ident) => {
        impl<T: Float> $tr<&Var<T>> for &Var<T> {
            type Output = Var<T>;
            fn $f(self, rhs: &Var<T>) -> Var<T> {
                Var::$f(self, rhs)
            }
        }
        impl<T: Float> $tr<Var<T>> for &Var<T> {
            type Output = Var<T>;
            fn $f(self, rhs: Var<T>) -> Var<T> {
                Var::$f(self, &rhs)
            }
        }
        impl<T: Float> $tr<&Var<T>> for Var<T> {
            type Output = Var<T>;
            fn $f(self, rhs: &Var<T>) -> Var<T> {
                Var::$f(&self, rhs)
            }
        }
        impl<T: Float> $tr<Var<T>> for Var<T> {
            type Output = Var<T>;
            fn $f(self, rhs: Var<T>) -> Var<T> {
                Var::$f(&self, &rhs)
            }
        }
    };
}
var_var!(Add, add);
var_var!(Sub, sub);
var_var!(Mul, mul);
var_var!(Div, div);

/// `var op s` and `s op var` for an `f64` scalar `s`, through `add_scalar`/`mul_scalar`
/// (`x - s = x + (-s)`, `x / s = x * (1/s)`, `s - x = -x + s`, `s / x = s x^-1`).
macro_rules! var_scalar {
    ($v:ty) => {
        impl<T: Float> Add<f64> for $v {
            type Output = Var<T>;
            fn add(self, s: f64) -> Var<T> {
                self.add_scalar(T::from_f64(s))
            }
        }
        impl<T: Float> Sub<f64> for $v {
            type Output = Var<T>;
            fn sub(self, s: f64) -> Var<T> {
                self.add_scalar(T::from_f64(-s))
            }
        }
        impl<T: Float> Mul<f64> for $v {
            type Output = Var<T>;
            fn mul(self, s: f64) -> Var<T> {
                self.mul_scalar(T::from_f64(s))
            }
        }
        impl<T: Float> Div<f64> for $v {
            type Output = Var<T>;
            fn div(self, s: f64) -> Var<T> {
                self.mul_scalar(T::from_f64(1.0 / s))
            }
        }
        impl<T: Float> Add<$v> for f64 {
            type Output = Var<T>;
            fn add(self, x: $v) -> Var<T> {
                x.add_scalar(T::from_f64(self))
            }
        }
        impl<T: Float> Sub<$v> for f64 {
            type Output = Var<T>;
            fn sub(self, x: $v) -> Var<T> {
                x.neg().add_scalar(T::from_f64(self))
            }
        }
        impl<T: Float> Mul<$v> for f64 {
            type Output = Var<T>;
            fn mul(self, x: $v) -> Var<T> {
                x.mul_scalar(T::from_f64(self))
            }
        }
        impl<T: Float> Div<$v> for f64 {
            type Output = Var<T>;
            fn div(self, x: $v) -> Var<T> {
                x.powf(T::from_f64(-1.0)).mul_scalar(T::from_f64(self))
            }
        }
        impl<T: Float> Neg for $v {
            type Output = Var<T>;
            fn neg(self) -> Var<T> {
                Var::neg(&self)
            }
        }
    };
}
var_scalar!(Var<T>);
var_scalar!(&Var<T>);
