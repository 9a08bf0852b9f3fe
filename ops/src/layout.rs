//! Named index arithmetic of the row-major volumes the fused kernels walk, so an equation's
//! indices read as such.

/// Start of plane `k` of image `b` in a row-major `[B, planes, len]` array (a `[B, D, H, W]`
/// volume with `len = H W`, or `[B, C, N]` values): `(b planes + k) len`.
#[inline]
pub fn plane_start(b: usize, k: usize, planes: usize, len: usize) -> usize {
    (b * planes + k) * len
}
