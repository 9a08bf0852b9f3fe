//! MobileStereoNet's interlaced cost volume: for each disparity `d`, the left features at
//! `x` and the right ones at `x - d` are interlaced channel by channel and scored by a
//! learnable matching network. Built from tape ops (narrow, stack, pad, concat), so its
//! backward is theirs and the matching network's.

use autograd::{concat, stack, Float, Var};

/// `left, right [B, C, H, W]` -> `[B, 2C, H, W]`: channel `2c` is left channel `c`, `2c + 1`
/// right channel `c` (the published `interweave_tensors`).
pub fn interlace<T: Float>(left: &Var<T>, right: &Var<T>) -> Var<T> {
    let s = left.shape().to_vec();
    assert!(
        s.len() == 4 && left.shape() == right.shape(),
        "interlace: left {s:?} and right {:?} must be equal [B,C,H,W]",
        right.shape()
    );
    stack(&[left, right], 2).reshape(&[s[0], 2 * s[1], s[2], s[3]])
}

/// The learnable interlaced volume, `left, right [B, C, H, W]` -> `[B, num_disp, H, W]`:
///
/// `V[:, d, :, x] = matcher(interlace(L[..., d..], R[..., ..W-d]))[:, 0, :, x - d]` for
/// `x >= d`, 0 for `x < d`.
///
/// `matcher` maps `[B, 2C, H, w]` to `[B, 1, H, w]` and is called once per disparity, for
/// `d = 0, 1, ..` in that order, on the width cropped to `w = W - d`: its zero padding
/// sits at the crop's borders and, in train mode, each call's batch norms use that call's
/// own statistics and update the running ones once (the published per-disparity loop).
/// The caller's `matcher` holds the network; a width below `num_disp` is an error.
pub fn interlaced_volume<T: Float>(
    left: &Var<T>,
    right: &Var<T>,
    num_disp: usize,
    mut matcher: impl FnMut(&Var<T>) -> Var<T>,
) -> Result<Var<T>, String> {
    let w = left.shape().get(3).copied().unwrap_or(0);
    if w < num_disp || num_disp == 0 {
        return Err(format!(
            "the interlaced volume of {num_disp} disparities needs a feature width of at least {num_disp}, got {w} \
             (left {:?})",
            left.shape()
        ));
    }
    let slices: Vec<Var<T>> = (0..num_disp)
        .map(|d| {
            let pair = interlace(&left.narrow(3, d, w - d), &right.narrow(3, 0, w - d));
            let cost = matcher(&pair);
            assert!(
                cost.ndim() == 4 && cost.shape()[1] == 1 && cost.shape()[3] == w - d,
                "interlaced_volume: the matcher gave {:?} for a pair {:?}; it must give [B, 1, H, {}]",
                cost.shape(),
                pair.shape(),
                w - d
            );
            cost.pad(&[(0, 0), (0, 0), (0, 0), (d, 0)], T::zero())
        })
        .collect();
    let refs: Vec<&Var<T>> = slices.iter().collect();
    Ok(concat(&refs, 1))
}
