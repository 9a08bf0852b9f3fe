//! Named index arithmetic of the row-major volumes the fused kernels walk, so an equation's
//! indices read as such.

/// Start of plane `k` of image `b` in a row-major `[B, planes, len]` array (a `[B, D, H, W]`
/// volume with `len = H W`, or `[B, C, N]` values): `(b planes + k) len`.
#[inline]
pub fn plane_start(b: usize, k: usize, planes: usize, len: usize) -> usize {
    (b * planes + k) * len
}

/// (image, first pixel, length) of every block of `block` consecutive pixels of `b` images
/// of `p` pixels: the work items of the fused kernels that sweep a `[B, D, P]` volume's
/// planes over contiguous pixel runs.
pub fn pixel_blocks(b: usize, p: usize, block: usize) -> Vec<(usize, usize, usize)> {
    (0..b).flat_map(|bi| (0..p).step_by(block).map(move |p0| (bi, p0, block.min(p - p0)))).collect()
}
