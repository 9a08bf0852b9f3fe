//! Superpixel association ops of SpixelFCN. `q [B, 9, H, W]` holds, per pixel, soft
//! assignments to the 9 grid cells around the pixel's own cell (side `cell`), in the order
//! (dy, dx) = (-1,-1) (-1,0) (-1,1) (0,-1) (0,0) (0,1) (1,-1) (1,0) (1,1).

use autograd::ndarray::{ArrayD, IxDyn};
use autograd::{Float, Var};

use crate::layout::plane_start;
use crate::parallel::{map_indices, SharedMut};
use autograd::shape::standard_slice;

/// (dy, dx) of the 9 association channels.
pub const NEIGHBOURS: [(isize, isize); 9] =
    [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 0), (0, 1), (1, -1), (1, 0), (1, 1)];

/// The grid `[h, w]` of cells and, per pixel of the (cropped) image and channel k, the
/// flat id of its k-th neighbour cell, or `u32::MAX` outside the grid.
struct Grid {
    h: usize,
    w: usize,
    /// pixels covered: `h * cell` rows by `w * cell` columns of an `H x W` image
    rows: usize,
    cols: usize,
    width: usize,
    /// `[9][rows * cols]`
    target: Vec<u32>,
}

impl Grid {
    fn new(op: &str, height: usize, width: usize, cell: usize) -> Grid {
        assert!(cell > 0, "{op}: cell must be positive");
        let (h, w) = (height / cell, width / cell);
        assert!(h > 0 && w > 0, "{op}: image {height}x{width} is smaller than one cell of {cell}");
        let (rows, cols) = (h * cell, w * cell);
        let mut target = vec![u32::MAX; 9 * rows * cols];
        for (k, &(dy, dx)) in NEIGHBOURS.iter().enumerate() {
            for y in 0..rows {
                for x in 0..cols {
                    let (ty, tx) = ((y / cell) as isize + dy, (x / cell) as isize + dx);
                    if ty >= 0 && tx >= 0 && (ty as usize) < h && (tx as usize) < w {
                        target[(k * rows + y) * cols + x] = (ty as usize * w + tx as usize) as u32;
                    }
                }
            }
        }
        Grid { h, w, rows, cols, width, target }
    }

    /// (flat pixel index in the full image, flat index in the covered region) of each
    /// covered pixel, row-major.
    fn pixels(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        (0..self.rows).flat_map(move |y| (0..self.cols).map(move |x| (y * self.width + x, y * self.cols + x)))
    }

    fn target(&self, k: usize, covered: usize) -> Option<usize> {
        let t = self.target[k * self.rows * self.cols + covered];
        (t != u32::MAX).then_some(t as usize)
    }
}

/// The adjoint of [`spread`]: `F_c[t] = sum over pixels p and channels k whose k-th
/// neighbour cell is t of q_k(p) f_c(p)`, per (image, channel), for pixel values
/// `f [B, C, H, W]` (`None`: all ones). Poolfeat's sums and upfeat's feature gradient.
fn collect<T: Float>(grid: &Grid, qs: &[T], f: Option<&[T]>, b: usize, c: usize) -> Vec<Vec<T>> {
    let plane = qs.len() / (b * 9);
    let cells = grid.h * grid.w;
    map_indices(b * c, |bc| {
        let bi = bc / c;
        let mut acc = vec![T::zero(); cells];
        for (pix, cov) in grid.pixels() {
            let fv = f.map_or(T::one(), |f| f[bc * plane + pix]);
            for k in 0..9 {
                if let Some(t) = grid.target(k, cov) {
                    acc[t] += qs[(bi * 9 + k) * plane + pix] * fv;
                }
            }
        }
        acc
    })
}

/// `y_c(p) = sum_k q_k(p) F_c[k-th neighbour cell of p]` for cell values `F [B, C, cells]`:
/// upfeat's forward, and poolfeat's gradient to its features. Pixels beyond whole cells
/// get 0.
fn spread<T: Float>(grid: &Grid, qs: &[T], f: &[T], b: usize, c: usize) -> Vec<T> {
    let plane = qs.len() / (b * 9);
    let cells = grid.h * grid.w;
    let mut y = vec![T::zero(); b * c * plane];
    let yp = SharedMut(y.as_mut_ptr());
    map_indices(b * c, |bc| {
        let bi = bc / c;
        for (pix, cov) in grid.pixels() {
            let mut acc = T::zero();
            for k in 0..9 {
                if let Some(t) = grid.target(k, cov) {
                    acc += qs[(bi * 9 + k) * plane + pix] * f[bc * cells + t];
                }
            }
            // SAFETY: each (image, channel) writes its own plane.
            unsafe { *yp.get().add(bc * plane + pix) = acc };
        }
    });
    y
}

fn check_q<T: Float>(op: &str, q: &Var<T>, b: usize) -> (usize, usize) {
    let s = q.shape();
    assert!(s.len() == 4 && s[0] == b && s[1] == 9, "{op}: q {s:?} must be [{b}, 9, H, W]");
    (s[2], s[3])
}

/// Superpixel pooling (poolfeat): `feat [B, C, H, W]`, `q [B, 9, H, W]` ->
/// `[B, C, H/cell, W/cell]`, each cell `A_f / (A_1 + 1e-8)` with
/// `A_g = sum over pixels p and channels k whose k-th neighbour cell is this cell of
/// q_k(p) g(p) / cell^2`. Rows and columns beyond whole cells are ignored (as avg_pool2d).
pub fn spixel_poolfeat<T: Float>(feat: &Var<T>, q: &Var<T>, cell: usize) -> Var<T> {
    assert_eq!(feat.ndim(), 4, "spixel_poolfeat: feat {:?} must be [B, C, H, W]", feat.shape());
    let [b, c, hh, ww] = [feat.shape()[0], feat.shape()[1], feat.shape()[2], feat.shape()[3]];
    assert_eq!(
        check_q("spixel_poolfeat", q, b),
        (hh, ww),
        "spixel_poolfeat: q {:?} vs feat {:?}",
        q.shape(),
        feat.shape()
    );
    let grid = Grid::new("spixel_poolfeat", hh, ww, cell);
    let (fs, qs) = (standard_slice(feat.value()), standard_slice(q.value()));
    let (plane, cells) = (hh * ww, grid.h * grid.w);
    let area = T::from_f64((cell * cell) as f64);
    let eps = T::from_f64(1e-8);
    // den[b][cell] = A_1 + 1e-8, num[b][c][cell] = A_f
    let den: Vec<Vec<T>> =
        collect(&grid, &qs, None, b, 1).into_iter().map(|d| d.into_iter().map(|v| v / area + eps).collect()).collect();
    let num: Vec<Vec<T>> =
        collect(&grid, &qs, Some(&fs), b, c).into_iter().map(|n| n.into_iter().map(|v| v / area).collect()).collect();
    let mut y = Vec::with_capacity(b * c * cells);
    for bc in 0..b * c {
        y.extend(num[bc].iter().zip(&den[bc / c]).map(|(&n, &d)| n / d));
    }
    let y = ArrayD::from_shape_vec(IxDyn(&[b, c, grid.h, grid.w]), y).expect("shape");
    let (fv, qv) = (feat.shared(), q.shared());
    feat.graph().op("spixel_poolfeat", y, &[feat, q], move |g, need| {
        let gs = standard_slice(&g);
        let (fs, qs) = (standard_slice(&fv), standard_slice(&qv));
        // dN_c = g_c / D,  dD = -sum_c g_c N_c / D^2 (per cell), both already / cell^2
        let dn: Vec<T> = (0..b * c * cells).map(|i| gs[i] / den[i / (c * cells)][i % cells] / area).collect();
        let dd: Vec<Vec<T>> = (0..b)
            .map(|bi| {
                (0..cells)
                    .map(|t| {
                        let d = den[bi][t];
                        -(0..c).map(|ch| gs[(bi * c + ch) * cells + t] * num[bi * c + ch][t]).sum::<T>()
                            / (d * d)
                            / area
                    })
                    .collect()
            })
            .collect();
        // the gradient to feat is dN spread back exactly as upfeat spreads cell values
        let dfeat = need[0]
            .then(|| ArrayD::from_shape_vec(IxDyn(&[b, c, hh, ww]), spread(&grid, &qs, &dn, b, c)).expect("shape"));
        let dq = need[1].then(|| {
            let mut out = vec![T::zero(); b * 9 * plane];
            let op = SharedMut(out.as_mut_ptr());
            map_indices(b, |bi| {
                for (pix, cov) in grid.pixels() {
                    for k in 0..9 {
                        if let Some(t) = grid.target(k, cov) {
                            let mut acc = dd[bi][t];
                            for ch in 0..c {
                                acc += dn[(bi * c + ch) * cells + t] * fs[(bi * c + ch) * plane + pix];
                            }
                            // SAFETY: each image writes its own [9, H, W] block.
                            unsafe { *op.get().add((bi * 9 + k) * plane + pix) = acc };
                        }
                    }
                }
            });
            ArrayD::from_shape_vec(IxDyn(&[b, 9, hh, ww]), out).expect("shape")
        });
        vec![dfeat, dq]
    })
}

/// Superpixel unpooling (upfeat): `cellfeat [B, C, h, w]`, `q [B, 9, h*cell, w*cell]` ->
/// `[B, C, h*cell, w*cell]`, `y(p) = sum_k q_k(p) F[cell(p) + offset_k]`, 0 outside the grid.
pub fn spixel_upfeat<T: Float>(cellfeat: &Var<T>, q: &Var<T>, cell: usize) -> Var<T> {
    assert_eq!(cellfeat.ndim(), 4, "spixel_upfeat: features {:?} must be [B, C, h, w]", cellfeat.shape());
    let [b, c, h, w] = [cellfeat.shape()[0], cellfeat.shape()[1], cellfeat.shape()[2], cellfeat.shape()[3]];
    let (hh, ww) = check_q("spixel_upfeat", q, b);
    assert!(
        hh == h * cell && ww == w * cell,
        "spixel_upfeat: q {:?} must be [{b}, 9, {}, {}] for cell features {:?} and cell {cell}",
        q.shape(),
        h * cell,
        w * cell,
        cellfeat.shape()
    );
    let grid = Grid::new("spixel_upfeat", hh, ww, cell);
    let (fs, qs) = (standard_slice(cellfeat.value()), standard_slice(q.value()));
    let (plane, cells) = (hh * ww, h * w);
    let y = spread(&grid, &qs, &fs, b, c);
    let y = ArrayD::from_shape_vec(IxDyn(&[b, c, hh, ww]), y).expect("shape");
    let (fv, qv) = (cellfeat.shared(), q.shared());
    cellfeat.graph().op("spixel_upfeat", y, &[cellfeat, q], move |g, need| {
        let gs = standard_slice(&g);
        let (fs, qs) = (standard_slice(&fv), standard_slice(&qv));
        let dfeat = need[0].then(|| {
            let parts = collect(&grid, &qs, Some(&gs), b, c);
            ArrayD::from_shape_vec(IxDyn(&[b, c, h, w]), parts.concat()).expect("shape")
        });
        let dq = need[1].then(|| {
            let mut out = vec![T::zero(); b * 9 * plane];
            let op = SharedMut(out.as_mut_ptr());
            map_indices(b, |bi| {
                for (pix, cov) in grid.pixels() {
                    for k in 0..9 {
                        if let Some(t) = grid.target(k, cov) {
                            let acc: T =
                                (0..c).map(|ch| gs[(bi * c + ch) * plane + pix] * fs[(bi * c + ch) * cells + t]).sum();
                            // SAFETY: each image writes its own [9, H, W] block.
                            unsafe { *op.get().add((bi * 9 + k) * plane + pix) = acc };
                        }
                    }
                }
            });
            ArrayD::from_shape_vec(IxDyn(&[b, 9, hh, ww]), out).expect("shape")
        });
        vec![dfeat, dq]
    })
}

/// Hard superpixel labels `[B, H, W]` from `q [B, 9, H, W]`: the argmax channel (the first
/// on ties) picks a neighbour cell; its row and column are each clamped into the
/// `(H/cell) x (W/cell)` grid, and the label is `row * (W/cell) + column`. No gradient.
pub fn spixel_labels<T: Float>(q: &ArrayD<T>, cell: usize) -> ArrayD<i64> {
    let s = q.shape();
    assert!(s.len() == 4 && s[1] == 9, "spixel_labels: q {s:?} must be [B, 9, H, W]");
    let (b, hh, ww) = (s[0], s[2], s[3]);
    assert!(
        cell > 0 && hh / cell > 0 && ww / cell > 0,
        "spixel_labels: image {hh}x{ww} is smaller than one cell of {cell}"
    );
    let (h, w) = ((hh / cell) as isize, (ww / cell) as isize);
    let qs = standard_slice(q);
    let plane = hh * ww;
    let mut out = vec![0i64; b * plane];
    for bi in 0..b {
        for y in 0..hh {
            for x in 0..ww {
                let pix = y * ww + x;
                let mut best = 0;
                for k in 1..9 {
                    if qs[(bi * 9 + k) * plane + pix] > qs[(bi * 9 + best) * plane + pix] {
                        best = k;
                    }
                }
                let (dy, dx) = NEIGHBOURS[best];
                let cy = ((y / cell) as isize + dy).clamp(0, h - 1);
                let cx = ((x / cell) as isize + dx).clamp(0, w - 1);
                out[bi * plane + pix] = (cy * w + cx) as i64;
            }
        }
    }
    ArrayD::from_shape_vec(IxDyn(&[b, hh, ww]), out).expect("shape")
}

/// Mean of `values [B, C, N]` per label: `labels [B, N]` in `0..num_segments` ->
/// `[B, C, num_segments]`; 0 for a segment no element has.
pub fn scatter_mean<T: Float>(values: &Var<T>, labels: &ArrayD<i64>, num_segments: usize) -> Var<T> {
    let s = values.shape().to_vec();
    assert!(
        s.len() == 3 && labels.shape() == [s[0], s[2]],
        "scatter_mean: values {s:?} must be [B, C, N] and labels {:?} [B, N]",
        labels.shape()
    );
    let (b, c, n) = (s[0], s[1], s[2]);
    let ls: Vec<usize> = labels
        .iter()
        .map(|&l| {
            assert!(l >= 0 && (l as usize) < num_segments, "scatter_mean: label {l} outside 0..{num_segments}");
            l as usize
        })
        .collect();
    let mut count = vec![0usize; b * num_segments];
    for bi in 0..b {
        for &l in &ls[bi * n..(bi + 1) * n] {
            count[bi * num_segments + l] += 1;
        }
    }
    let vs = standard_slice(values.value());
    let mut y = vec![T::zero(); b * c * num_segments];
    for bi in 0..b {
        for ch in 0..c {
            let row = &mut y[plane_start(bi, ch, c, num_segments)..][..num_segments];
            for (j, &l) in ls[bi * n..(bi + 1) * n].iter().enumerate() {
                row[l] += vs[plane_start(bi, ch, c, n) + j];
            }
            for (l, v) in row.iter_mut().enumerate() {
                *v /= T::from_f64(count[bi * num_segments + l].max(1) as f64);
            }
        }
    }
    let y = ArrayD::from_shape_vec(IxDyn(&[b, c, num_segments]), y).expect("shape");
    values.graph().op("scatter_mean", y, &[values], move |g, _| {
        let gs = standard_slice(&g);
        let mut dv = vec![T::zero(); b * c * n];
        for bi in 0..b {
            for ch in 0..c {
                for (j, &l) in ls[bi * n..(bi + 1) * n].iter().enumerate() {
                    dv[plane_start(bi, ch, c, n) + j] =
                        gs[plane_start(bi, ch, c, num_segments) + l] / T::from_f64(count[bi * num_segments + l] as f64);
                }
            }
        }
        vec![Some(ArrayD::from_shape_vec(IxDyn(&[b, c, n]), dv).expect("shape"))]
    })
}

/// The averaging matrix of a segmentation, for the tape-op references: `labels [B, N]` in
/// `0..num_segments` and, optionally, which elements count (`valid [B * N]`) ->
/// `w [B, N, S]` with `w[b, n, s] = 1 / count(b, s)` where element `n` counts and has label
/// `s`, else 0; and the counts `[B * S]`. `x [B, C, N] @ w` is then the per-segment mean.
pub fn segment_mean_matrix<T: Float>(
    labels: &ArrayD<i64>,
    valid: Option<&[bool]>,
    num_segments: usize,
) -> (ArrayD<T>, Vec<usize>) {
    let s = labels.shape();
    assert_eq!(s.len(), 2, "segment_mean_matrix: labels {s:?} must be [B, N]");
    let (b, n, ns) = (s[0], s[1], num_segments);
    let seg = |i: usize, l: i64| {
        assert!(l >= 0 && (l as usize) < ns, "segment_mean_matrix: label {l} outside 0..{ns}");
        valid.is_none_or(|v| v[i]).then_some(l as usize)
    };
    let segs: Vec<Option<usize>> = labels.iter().enumerate().map(|(i, &l)| seg(i, l)).collect();
    let mut count = vec![0usize; b * ns];
    for (i, sg) in segs.iter().enumerate() {
        if let Some(sg) = sg {
            count[(i / n) * ns + sg] += 1;
        }
    }
    let mut w = ArrayD::zeros(IxDyn(&[b, n, ns]));
    for (i, sg) in segs.iter().enumerate() {
        if let Some(sg) = *sg {
            let bi = i / n;
            w[[bi, i % n, sg]] = T::from_f64(1.0 / count[bi * ns + sg] as f64);
        }
    }
    (w, count)
}

/// Reference of [`scatter_mean`] from tape ops: `values [B, C, N] @ w [B, N, S]` with the
/// segmentation's averaging matrix.
pub fn scatter_mean_reference<T: Float>(values: &Var<T>, labels: &ArrayD<i64>, num_segments: usize) -> Var<T> {
    let (w, _) = segment_mean_matrix::<T>(labels, None, num_segments);
    values.matmul(&values.graph().constant(w))
}

/// `x [B, C, h, w]` moved by one cell `(dy, dx)`: `y[i, j] = x[i - dy, j - dx]`, 0 where that
/// falls outside the grid (pad by one cell, then narrow).
fn shift_cells<T: Float>(x: &Var<T>, dy: isize, dx: isize) -> Var<T> {
    let (h, w) = (x.shape()[2], x.shape()[3]);
    let p = x.pad(&[(0, 0), (0, 0), (1, 1), (1, 1)], T::zero());
    p.narrow(2, (1 - dy) as usize, h).narrow(3, (1 - dx) as usize, w)
}

/// Reference of [`spixel_poolfeat`] from tape ops: for each neighbour `k`, the per-cell means
/// of `q_k f` and of `q_k`, moved onto the neighbour cell and summed; then `A_f / (A_1 + 1e-8)`.
pub fn spixel_poolfeat_reference<T: Float>(feat: &Var<T>, q: &Var<T>, cell: usize) -> Var<T> {
    let s = feat.shape().to_vec();
    assert!(
        s.len() == 4 && q.shape() == [s[0], 9, s[2], s[3]],
        "spixel_poolfeat_reference: feat {s:?}, q {:?}",
        q.shape()
    );
    let (b, c, h, w) = (s[0], s[1], s[2] / cell, s[3] / cell);
    assert!(h > 0 && w > 0, "spixel_poolfeat_reference: image {}x{} is smaller than one cell of {cell}", s[2], s[3]);
    let crop = |x: &Var<T>| x.narrow(2, 0, h * cell).narrow(3, 0, w * cell);
    let (feat, q) = (crop(feat), crop(q));
    // mean over each cell: [B, C, h*cell, w*cell] -> [B, C, h, w]
    let cell_mean = |x: &Var<T>, ch: usize| {
        x.reshape(&[b, ch, h, cell, w, cell])
            .sum_axes(&[3, 5], false)
            .mul_scalar(T::from_f64(1.0 / (cell * cell) as f64))
    };
    let (mut af, mut a1): (Option<Var<T>>, Option<Var<T>>) = (None, None);
    for (k, &(dy, dx)) in NEIGHBOURS.iter().enumerate() {
        let qk = q.narrow(1, k, 1);
        let f = shift_cells(&cell_mean(&(&qk * &feat), c), dy, dx);
        let one = shift_cells(&cell_mean(&qk, 1), dy, dx);
        af = Some(af.map_or(f.clone(), |a| a + f));
        a1 = Some(a1.map_or(one.clone(), |a| a + one));
    }
    af.expect("9 neighbours") / (a1.expect("9 neighbours") + 1e-8)
}

/// Reference of [`spixel_upfeat`] from tape ops: for each neighbour `k`, the cell features
/// moved by `-offset_k`, repeated over each cell's pixels, weighted by `q_k`, summed.
pub fn spixel_upfeat_reference<T: Float>(cellfeat: &Var<T>, q: &Var<T>, cell: usize) -> Var<T> {
    let s = cellfeat.shape().to_vec();
    let (b, c, h, w) = (s[0], s[1], s[2], s[3]);
    assert!(q.shape() == [b, 9, h * cell, w * cell], "spixel_upfeat_reference: cellfeat {s:?}, q {:?}", q.shape());
    let mut y: Option<Var<T>> = None;
    for (k, &(dy, dx)) in NEIGHBOURS.iter().enumerate() {
        // G_k[i, j] = F[i + dy, j + dx]
        let g = shift_cells(cellfeat, -dy, -dx);
        let up = g.reshape(&[b, c, h, 1, w, 1]).expand(&[b, c, h, cell, w, cell]).reshape(&[b, c, h * cell, w * cell]);
        let term = &q.narrow(1, k, 1) * &up;
        y = Some(y.map_or(term.clone(), |a| a + term));
    }
    y.expect("9 neighbours")
}
