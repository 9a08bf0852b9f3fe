//! Tests of the convolution kernels' internals, beside them: each f32 route forced on and
//! off through `knobs.rs` and compared with the direct f64 convolution, and each
//! deliberately broken variant shown to fail that comparison. The public API's tests (the
//! finite-difference gradchecks over random shapes) are the workspace's
//! `tests/ops_conv.rs`, which shares [`cases`].

mod cases;
mod compare;
mod direct;
mod gemm;
mod lanes;
mod phase;
mod relu;
mod s2;
mod transposed;
mod winograd;

use crate::conv::geometry;
use crate::conv::knobs::tweak;
use proptest::prelude::*;

use cases::*;
use compare::*;
use phase::*;
use relu::*;
use transposed::*;
use winograd::*;
