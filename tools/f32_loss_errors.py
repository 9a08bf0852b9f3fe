"""PyTorch's own float32 error on the fused losses, regressions and softmax paths at
realistic sizes, for tests/f32_accuracy.rs (which holds ours within 2x of it).

The inputs come from a generator that the test reimplements bit for bit (SplitMix64 and
plain IEEE arithmetic only, no transcendental function), so both sides see the same
numbers: per case (maxdisp D, a peaked or a flat distribution, a seed) logits
[B, D, H, W] around a per-pixel centre, the ground truth, the Laplace scales, the valid
mask, superpixel labels of a 16-pixel grid, and an upstream gradient. Each case is run by
the PyTorch reference (../shared/reference/torchref) in float64 and in float32 on the same
float32-rounded inputs; the error of each output and input gradient is
`max |f32 - f64| / max |f64|`.

    PY=$(../shared/bench/setup_torch.sh | tail -1)
    $PY tools/f32_loss_errors.py --out tests/fixtures/f32_losses.json
"""
import argparse, json, os, sys

import numpy as np
import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "shared", "reference"))
from torchref import ops  # noqa: E402

M64 = (1 << 64) - 1

# (name, maxdisp, B, H, W, sharpness): sizes of millions of (pixel, disparity) terms
FAMILIES = [("d48_peaked", 48, 2, 128, 128, 2.0), ("d48_flat", 48, 2, 128, 128, 0.02),
            ("d192_peaked", 192, 2, 64, 96, 2.0), ("d192_flat", 192, 2, 64, 96, 0.02)]
SEEDS = [0, 1, 2]
CELL, TOP_K = 16, 6


def uniform(stream, n):
    """n uniforms in [0, 1) from SplitMix64 seeded with `stream`: outputs 1..n, (z >> 11) / 2^53."""
    i = np.arange(1, n + 1, dtype=np.uint64)
    with np.errstate(over="ignore"):
        z = np.uint64(stream) + i * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) / float(1 << 53)


def inputs(seed, D, B, H, W, sharp):
    """The case's inputs, float32-rounded, as float64 arrays (the test builds the same)."""
    st = lambda k: (seed * 1000 + k) & M64
    n = B * H * W
    centre = uniform(st(1), n).reshape(B, H, W) * (D - 1)
    noise = (2.0 * uniform(st(2), n * D) - 1.0).reshape(B, D, H, W)
    d = np.arange(D, dtype=np.float64).reshape(1, D, 1, 1)
    logits = -sharp * np.abs(d - centre[:, None]) + noise
    invalid = uniform(st(3), n).reshape(B, H, W) < 0.1
    dgt = np.where(invalid, 0.0, centre)
    sigma = 0.5 + 3.0 * uniform(st(4), n).reshape(B, H, W)
    conf = 0.02 + 0.96 * uniform(st(5), n).reshape(B, H, W)
    pred = centre + 3.0 * (2.0 * uniform(st(6), n).reshape(B, H, W) - 1.0)
    gout = (2.0 * uniform(st(7), n * D) - 1.0).reshape(B, D, H, W)
    r32 = lambda a: a.astype(np.float32).astype(np.float64)
    return {k: r32(v) for k, v in dict(logits=logits, dgt=dgt, sigma=sigma, conf=conf, pred=pred, gout=gout).items()}


def labels(B, H, W):
    """A 16-pixel grid: label = (y / 16) * (W / 16) + x / 16."""
    y = torch.arange(H).view(H, 1) // CELL
    x = torch.arange(W).view(1, W) // CELL
    return (y * (W // CELL) + x).expand(B, H, W).contiguous(), (H // CELL) * (W // CELL)


def cases(D, B, H, W):
    """name -> (differentiated inputs, function of them and the case's tensors -> output). An
    output of [B, D, H, W] or [B, H, W] is differentiated as sum(output * gout) (gout's first
    plane for [B, H, W]), a scalar loss as it is."""
    lab, ns = labels(B, H, W)

    def ce(kind):
        def f(x, sigma, t):
            prob = F.softmax(x, 1)
            gt = ops.laplace_gt(t["dgt"], sigma, D)
            if kind == "pixel":
                return ops.pixel_ce(prob, gt, t["mask"])
            return ops.superpixel_ce(prob, gt, t["mask"], lab, ns)
        return f
    return {
        "softmax": (["x"], lambda x, t: F.softmax(x, 1)),
        "log_softmax": (["x"], lambda x, t: F.log_softmax(x, 1)),
        "softmax_regression": (["x"], lambda x, t: ops.disparity_regression(F.softmax(x, 1))),
        "topk_regression": (["x"], lambda x, t: ops.topk_regression(x, TOP_K)),
        "laplace_gt": (["sigma"], lambda sigma, t: ops.laplace_gt(t["dgt"], sigma, D)),
        "pixel_ce": (["x", "sigma"], ce("pixel")),
        "superpixel_ce": (["x", "sigma"], ce("sce")),
        "smooth_l1": (["pred"], lambda pred, t: ops.smooth_l1(pred, t["dgt"], t["mask"])),
        "conf_nll": (["conf"], lambda conf, t: ops.conf_nll(conf, t["mask"])),
    }


def run(fn, diff, arrays, dtype):
    t = {k: torch.tensor(v, dtype=dtype) for k, v in arrays.items()}
    t["mask"] = ((t["dgt"] > 0) & (t["dgt"] < t["logits"].shape[1])).to(dtype)
    names = {"x": "logits", "sigma": "sigma", "pred": "pred", "conf": "conf"}
    leaves = {k: t[names[k]].clone().requires_grad_(True) for k in diff}
    out = fn(**leaves, t=t)
    g = t["gout"] if out.dim() == 4 else t["gout"][:, 0]
    total = out if out.dim() == 0 else (out * g).sum()
    grads = torch.autograd.grad(total, [leaves[k] for k in diff])
    return out.detach(), dict(zip(diff, grads))


def err(got, want):
    got, want = got.double().flatten(), want.double().flatten()
    scale = want.abs().max().item()
    e = (got - want).abs().max().item()
    return e / scale if scale > 0 else e


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    torch.set_num_threads(2)
    report = {"format": "f32-losses/1", "torch": torch.__version__, "cell": CELL, "top_k": TOP_K,
              "families": [dict(zip(("name", "maxdisp", "batch", "height", "width", "sharpness"), f)) for f in FAMILIES],
              "seeds": SEEDS, "errors": {}}
    for fam, D, B, H, W, sharp in FAMILIES:
        for seed in SEEDS:
            arrays = inputs(seed, D, B, H, W, sharp)
            for op, (diff, fn) in cases(D, B, H, W).items():
                want, wg = run(fn, diff, arrays, torch.float64)
                got, gg = run(fn, diff, arrays, torch.float32)
                e = {"output": err(got, want), **{f"grad {k}": err(gg[k], wg[k]) for k in diff}}
                report["errors"][f"{op}/{fam}/{seed}"] = e
                print(f"{op}/{fam}/{seed}: " + ", ".join(f"{k} {v:.2e}" for k, v in e.items()), file=sys.stderr)
    with open(a.out, "w") as f:
        json.dump(report, f, indent=1, sort_keys=True)
    print(f"{len(report['errors'])} cases -> {a.out}")


if __name__ == "__main__":
    main()
