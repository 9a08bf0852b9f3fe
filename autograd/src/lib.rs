//! Reverse-mode tape autodiff over `ndarray`.
//!
//! - [`Graph`] owns a tape; [`Var`] is a value on it. Ops are methods on `Var` (and the free
//!   functions [`concat`], [`stack`]); each records its backward next to its forward.
//! - `+ - * /` between vars and with `f64` scalars on either side ([`operators`]).
//! - [`Var::backward`] returns the [`Gradients`] of the leaves.
//! - [`gradcheck`] compares backprop with central differences: the proof of every op.
//! - [`ParamStore`] holds named parameters and buffers under PyTorch's key names and reads
//!   and writes safetensors ([`io`]).
//!
//! ```
//! use autograd::{Graph, ndarray::arr1};
//! let g = Graph::<f64>::new();
//! let x = g.param(arr1(&[1.0, 2.0, 3.0]).into_dyn());
//! let loss = x.mul(&x).sum_all(); // sum x^2
//! let grads = loss.backward();
//! assert_eq!(grads.get(&x).unwrap().as_slice().unwrap(), &[2.0, 4.0, 6.0]);
//! ```

pub mod binary;
pub mod broadcast;
pub mod fastmath;
mod float;
pub mod gradcheck;
pub mod io;
pub mod kinks;
pub mod layout;
pub mod lower;
pub mod matmul;
pub mod operators;
pub mod par;
pub mod parity;
pub mod profile;
pub mod reduce;
pub mod shape;
pub mod simd;
pub mod softmax;
pub mod store;
mod tape;
pub mod unary;

pub use float::{c, DType, Float};
pub use gradcheck::{gradcheck, GradcheckConfig, GradcheckReport};
pub use io::{IoError, TensorData, TensorFile};
pub use matmul::{gemm, gemm_serial};
pub use shape::{concat, stack};
pub use store::{LoadMode, LoadReport, ParamStore, Slot};
pub use tape::{BackwardFn, Gradients, Graph, Var};

pub use ndarray;
