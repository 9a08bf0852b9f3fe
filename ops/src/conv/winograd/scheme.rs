//! What the Winograd convolutions share: the tiling of an output into rows of tiles and
//! chunks of rows, and [`Scheme`], one algorithm's transforms (F(2, 3) in `f23.rs`, F(4, 3)
//! in `f43.rs`), which `driver.rs` runs chunk by chunk for the forward and
//! `weight_grad.rs` for the weight gradient.

use crate::conv::geometry::Geom;
use crate::conv::simd;

/// The tiles of a geometry: rows (image, tile depth, tile row) of `tw` tiles, grouped in
/// chunks of `rows_per_chunk` rows.
pub(super) struct Tiling {
    /// Tile depths and rows per image, tiles per row.
    td: usize,
    th: usize,
    pub(super) tw: usize,
    /// Output depths per tile (2, or 1 for a kernel of depth 1).
    pub(super) md: usize,
    rows: usize,
    rows_per_chunk: usize,
}

impl Tiling {
    /// The tiling of `size` per image in tiles of `tile` (per axis) in chunks of about
    /// `chunk_tiles` tiles (whole rows, at least one).
    pub(super) fn of(size: [usize; 3], tile: [usize; 3], batch: usize, chunk_tiles: usize) -> Tiling {
        let [td, th, tw] = std::array::from_fn(|a| size[a].div_ceil(tile[a]));
        Tiling { td, th, tw, md: tile[0], rows: batch * td * th, rows_per_chunk: (chunk_tiles / tw).max(1) }
    }
    pub(super) fn chunks(&self) -> usize {
        self.rows.div_ceil(self.rows_per_chunk)
    }
    /// The rows of chunk `c`.
    pub(super) fn chunk(&self, c: usize) -> std::ops::Range<usize> {
        c * self.rows_per_chunk..((c + 1) * self.rows_per_chunk).min(self.rows)
    }
    /// (image, tile depth, tile row) of row `row`.
    pub(super) fn tile_row(&self, row: usize) -> (usize, usize, usize) {
        (row / (self.td * self.th), (row / self.th) % self.td, row % self.th)
    }
    /// Tiles per chunk at most.
    pub(super) fn chunk_tiles(&self) -> usize {
        self.rows_per_chunk * self.tw
    }
}

/// A Winograd algorithm: its points and tiles, the weight transform, and the transforms of
/// a chunk's input and of one output channel's row of tiles, forward (`A^T`) and, for the
/// weight gradient, adjoint (`A` on the output gradient). `f23::F23` and `f43::F43`.
pub(super) trait Scheme {
    /// Transformed points per tile.
    const NP: usize;
    /// Outputs per tile along depth, rows and columns.
    const TILE: [usize; 3];
    /// Tiles per chunk of the forward, about (whole rows of tiles, at least one).
    const CHUNK_TILES: usize;
    /// Tiles per chunk of the weight gradient, about. Its chunks fix the order of the
    /// tiles' sums, so this sets the weight gradient's rounding.
    const GRAD_CHUNK_TILES: usize;
    /// `G` along rows and columns: the weight transform's (points from taps), and
    /// transposed, the weight gradient's (taps from points). Depth takes F(2, 3)'s.
    const GM: &'static [[f32; 3]];
    /// `U[p, ci, co]` of `w [cout, cin, k]`.
    fn weights(w: &[f32], cin: usize, cout: usize) -> Vec<f32>;
    /// The input transform of a chunk's rows into `v` (point p, channel ci, tile t at
    /// `v[p vs + ci t_n + t]`, `t_n` the chunk's tiles).
    fn input(g: &Geom, tl: &Tiling, x: &[f32], rows: std::ops::Range<usize>, v: &mut [f32], vs: usize);
    /// The output transform of one row of tiles of one output channel (`r`) into
    /// `y [B, cout, out]`.
    ///
    /// # Safety
    /// The vector kernels are available; `r.src` holds the row's points; `y` is valid for
    /// writes of the row's outputs, which no other thread makes.
    unsafe fn output(g: &Geom, tl: &Tiling, y: *mut f32, r: &RowPoints);
    /// The weight gradient's transform of one row of tiles of one channel of the output
    /// gradient `dy [B, cout, out]` (`r`): `A` on each axis of every tile (zeros outside
    /// the output).
    ///
    /// # Safety
    /// The vector kernels are available; `dy` holds the whole output gradient; `r.dst` is
    /// valid for writes at `p r.stride + t`, `p < NP`, `t < tl.tw`.
    unsafe fn grad_output(g: &Geom, tl: &Tiling, dy: *const f32, r: &RowGrad);
}

/// One output-gradient channel's row of tiles for [`Scheme::grad_output`]: tile row `row`
/// of channel `co`, its point p of tile t to `dst[p stride + t]` (`broken`: one sign of `A`
/// flipped, as in the forward's test variant).
pub(super) struct RowGrad {
    pub row: usize,
    pub co: usize,
    pub dst: *mut f32,
    pub stride: usize,
    pub broken: bool,
}

/// One output channel's row of tiles for [`Scheme::output`]: tile row `row` of channel
/// `co`, its point p of tile t at `src[p ms + t]`, with `bias` to add (`broken`: the test
/// variant with one sign flipped).
pub(super) struct RowPoints {
    pub row: usize,
    pub co: usize,
    pub src: *const f32,
    pub ms: usize,
    pub bias: f32,
    pub broken: bool,
    /// whether whole aligned vectors go past the caches (`simd::store_out`)
    pub stream: simd::Stream,
    /// whether the outputs are stored through `relu` (`forward_relu`)
    pub relu: bool,
}
