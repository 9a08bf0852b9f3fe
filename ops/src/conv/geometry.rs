//! Convolution geometry, the one module of shape helpers: every convolution runs as a 3-D
//! one (a 2-D convolution is a 3-D one whose first spatial axis has size 1 and a kernel of
//! 1 there); output sizes, the general path's tile length, the weight transpose the
//! kernels share.

/// Sizes and attributes of a (3-D) convolution `x [B, cin, inp] * w [cout, cin, k] ->
/// y [B, cout, out]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Geom {
    pub cin: usize,
    pub cout: usize,
    pub inp: [usize; 3],
    pub out: [usize; 3],
    pub k: [usize; 3],
    pub stride: [usize; 3],
    pub pad: [usize; 3],
    pub dil: [usize; 3],
}

impl Geom {
    /// Kernel volume.
    pub fn kvol(&self) -> usize {
        self.k.iter().product()
    }
    /// Rows of the im2col matrix: `cin * kvol`.
    pub fn ck(&self) -> usize {
        self.cin * self.kvol()
    }
    /// Input positions per image and channel.
    pub fn pin(&self) -> usize {
        self.inp.iter().product()
    }
    /// Output positions per image and channel.
    pub fn pout(&self) -> usize {
        self.out.iter().product()
    }
    /// Multiply-adds of the forward pass for one image.
    pub fn macs(&self) -> usize {
        self.pout() * self.ck() * self.cout
    }
}

/// Output size of a convolution along one axis, or `None` when the (dilated) kernel does
/// not fit the padded input.
pub fn conv_out(inp: usize, k: usize, s: usize, p: usize, d: usize) -> Option<usize> {
    let span = d * (k - 1) + 1;
    (inp + 2 * p >= span).then(|| (inp + 2 * p - span) / s + 1)
}

/// Output size of a transposed convolution along one axis.
pub fn conv_transpose_out(inp: usize, k: usize, s: usize, p: usize, d: usize, op: usize) -> Option<usize> {
    ((inp - 1) * s + d * (k - 1) + op + 1).checked_sub(2 * p).filter(|&o| o > 0)
}

/// Pads per-axis attributes of `n` spatial axes to three (leading axes get `fill`).
pub fn to3(op: &str, name: &str, v: &[usize], n: usize, fill: usize) -> [usize; 3] {
    assert_eq!(v.len(), n, "{op}: {name} needs {n} values, got {v:?}");
    let mut out = [fill; 3];
    out[3 - n..].copy_from_slice(v);
    out
}

/// Elements of one column buffer: large enough for efficient GEMMs, small enough to stay
/// in cache (1 MB in f32). Measured on the `conv` bench suite: 2^18 beat 2^16..2^21.
const TILE_ELEMS: usize = 1 << 18;

/// Output positions per tile for `ck` column rows: about [`TILE_ELEMS`] / ck, a multiple
/// of 64, between 128 and 512 (256 for a 3x3x3 conv of 32 channels, 512 in 2-D).
pub fn tile_len(ck: usize) -> usize {
    ((TILE_ELEMS / ck.max(1)) / 64 * 64).clamp(128, 512)
}

/// `w [rows, cols]` transposed to `[cols, rows]` (the kernel wants the weight's output
/// channels contiguous for each tap). Row by row, without a division per element: those
/// cost milliseconds on the larger weights, against a convolution of a few.
pub(crate) fn transposed(w: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0f32; rows * cols];
    for (r, row) in w.chunks_exact(cols).enumerate() {
        for (c, &v) in row.iter().enumerate() {
            t[c * rows + r] = v;
        }
    }
    t
}
