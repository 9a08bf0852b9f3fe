"""PyTorch's own float32 error on parity cases, for the rule "our f32 error is never much
worse than PyTorch's f32 error on the same input".

Each case of a parity/1 file (ops, networks, the random sweeps) is run again by the
PyTorch reference (../shared/reference/torchref) in float32, on the case's own inputs,
weights and upstream gradients, and every compared tensor's error against the stored
float64 values is recorded with the metric that `scve parity --dtype f32` reports:

- op outputs and gradients: `max |got - want| / max |want|` ("max");
- network outputs, losses and buffers: the 99.9th percentile of `|got - want| / max |want|`
  ("q999": the f32 rule asks 99.9% of the elements within 1e-3);
- network parameter gradients: `||got - want|| / ||want||` ("l2").

    PY=$(../shared/bench/setup_torch.sh | tail -1)
    $PY tools/torch_f32.py ../shared/parity/ops.json --out ops.torch_f32.json
    ./target/release/scve parity ../shared/parity/ops.json --dtype f32 --torch-f32 ops.torch_f32.json

The reports of the shared files and of tests/fixtures/parity/sweep.json are kept in
tests/fixtures/parity/torch_f32/ (the tests hold our f32 errors within 2x of them).
"""
import argparse, json, math, os, sys

import torch
import torch.nn.functional as F
from safetensors.torch import load_file

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "shared", "reference"))
from torchref import ops  # noqa: E402
from torchref import models as M  # noqa: E402
from torchref import msnet as MS  # noqa: E402
from torchref import pcwnet as PC  # noqa: E402
from parity_sweep import build, interlaced_volume_case  # noqa: E402  (the networks and composite ops by the names the cases use)


def _ints(v):
    return list(v) if isinstance(v, (list, tuple)) else v


def _bn(a):
    def f(x, weight, bias, running_mean, running_var):
        rm, rv = running_mean.clone(), running_var.clone()
        y = F.batch_norm(x, rm, rv, weight, bias, a["training"], a["momentum"], a["eps"])
        return {"y": y, "running_mean": rm, "running_var": rv}
    return f


def _metrics(a):
    def f(pred, gt):
        m = ops.metric_mask(gt, a["maxdisp"])
        return {"epe": ops.epe(pred, gt, m), "bad1": ops.bad(pred, gt, m, 1), "bad2": ops.bad(pred, gt, m, 2),
                "bad3": ops.bad(pred, gt, m, 3), "d1": ops.d1(pred, gt, m), "see": ops.see(pred, gt, m)}
    return f


# op name -> attrs -> function of the case's inputs returning its outputs by name
OPS = {
    "conv2d": lambda a: lambda x, w, b=None: {
        "y": F.conv2d(x, w, b, a["stride"], a["padding"], a["dilation"], a.get("groups", 1))},
    "conv3d": lambda a: lambda x, w, b=None: {"y": F.conv3d(x, w, b, a["stride"], a["padding"], a["dilation"])},
    "conv_transpose2d": lambda a: lambda x, w, b=None: {
        "y": F.conv_transpose2d(x, w, b, a["stride"], a["padding"], a["output_padding"])},
    "conv_transpose3d": lambda a: lambda x, w, b=None: {
        "y": F.conv_transpose3d(x, w, b, a["stride"], a["padding"], a["output_padding"])},
    "batch_norm": _bn,
    "avg_pool2d": lambda a: lambda x: {"y": F.avg_pool2d(x, a["kernel"], a["stride"])},
    "interpolate_bilinear": lambda a: lambda x: {
        "y": F.interpolate(x, a["size"], mode="bilinear", align_corners=a["align_corners"])},
    "interpolate_trilinear": lambda a: lambda x: {
        "y": F.interpolate(x, a["size"], mode="trilinear", align_corners=a["align_corners"])},
    "interpolate_nearest": lambda a: lambda x: {"y": F.interpolate(x, a["size"], mode="nearest")},
    "softmax": lambda a: lambda x: {"y": F.softmax(x, a["dim"])},
    "log_softmax": lambda a: lambda x: {"y": F.log_softmax(x, a["dim"])},
    "leaky_relu": lambda a: lambda x: {"y": F.leaky_relu(x, a["slope"])},
    "sigmoid": lambda a: lambda x: {"y": torch.sigmoid(x)},
    "relu6": lambda a: lambda x: {"y": F.relu6(x)},
    "mish": lambda a: lambda x: {"y": PC.mish(x)},
    "warp_x": lambda a: lambda right, disp: {"y": PC.warp_x(right, disp)},
    "corr_window": lambda a: lambda left, right: {"y": PC.corr_window(left, right, a["radius"])},
    "interlaced_volume": interlaced_volume_case,
    "smooth_l1": lambda a: lambda pred, target, mask: {"loss": ops.smooth_l1(pred, target, mask)},
    "gwc_volume": lambda a: lambda left, right: {"y": ops.gwc_volume(left, right, a["maxdisp"], a["groups"])},
    "concat_volume": lambda a: lambda left, right: {"y": ops.concat_volume(left, right, a["maxdisp"])},
    "disparity_regression": lambda a: lambda prob: {"disp": ops.disparity_regression(prob)},
    "topk_regression": lambda a: lambda cost: {"disp": ops.topk_regression(cost, a["k"])},
    "scatter_mean": lambda a: lambda values, labels: {"y": ops.scatter_mean(values, labels, a["num_segments"])},
    "spixel_poolfeat": lambda a: lambda feat, q: {"y": ops.spixel_poolfeat(feat, q, a["cell"])},
    "spixel_upfeat": lambda a: lambda feat, q: {"y": ops.spixel_upfeat(feat, q, a["cell"])},
    "spixel_labels": lambda a: lambda q: {"labels": ops.spixel_labels(q, a["cell"])},
    "laplace_gt": lambda a: lambda dgt, sigma: {"prob": ops.laplace_gt(dgt, sigma, a["maxdisp"])},
    "pixel_ce": lambda a: lambda prob, gt_prob, mask: {"loss": ops.pixel_ce(prob, gt_prob, mask)},
    "superpixel_ce": lambda a: lambda prob, gt_prob, mask, labels: {
        "loss": ops.superpixel_ce(prob, gt_prob, mask, labels, a["num_segments"])},
    "conf_nll": lambda a: lambda conf, mask: {"loss": ops.conf_nll(conf, mask)},
    "recon_loss": lambda a: lambda feat, q, mask: {
        "loss": ops.recon_loss(feat, q, mask, a["cell"], a["pos_weight"], a["p"])},
    "metrics": _metrics,
}


def err_max(got, want):
    """max |got - want| / max |want| (the op rule's measure), in float64."""
    got, want = got.double().flatten(), want.double().flatten()
    scale = want.abs().max().item() if want.numel() else 0.0
    e = (got - want).abs().max().item() if want.numel() else 0.0
    return e / scale if scale > 0 else e


def err_q999(got, want):
    """The 99.9th percentile of |got - want| / max |want| (the network value rule's measure):
    the sorted errors' element ceil(0.999 n) - 1."""
    got, want = got.double().flatten(), want.double().flatten()
    if want.numel() == 0:
        return 0.0
    scale = want.abs().max().item()
    e = (got - want).abs().sort().values
    v = e[max(math.ceil(0.999 * e.numel()) - 1, 0)].item()
    return v / scale if scale > 0 else v


def err_l2(got, want):
    """||got - want|| / ||want|| (the network gradient rule's measure)."""
    got, want = got.double().flatten(), want.double().flatten()
    den = want.norm().item()
    num = (got - want).norm().item()
    return num / den if den > 0 else num


def f32(t):
    return t.float() if t.is_floating_point() else t


def op_case(case, T):
    fn = OPS[case["op"]](case["attrs"])
    diff = set(case.get("grads", {}))
    ins = {k: f32(T[v]).clone().requires_grad_(k in diff) for k, v in case["inputs"].items()}
    outs = fn(**ins)
    errs = {}
    for k, key in case["outputs"].items():
        errs[f"output {k}"] = {"max": err_max(outs[k].detach(), T[key].reshape(outs[k].shape))}
    if diff:
        total = sum((outs[k] * f32(T[key]).reshape(outs[k].shape)).sum() for k, key in case["grad_outputs"].items())
        names = list(case["grads"])
        gs = torch.autograd.grad(total, [ins[k] for k in names], allow_unused=True)
        for k, g in zip(names, gs):
            g = torch.zeros_like(ins[k]) if g is None else g
            errs[f"grad {k}"] = {"max": err_max(g, T[case["grads"][k]])}
    return errs


def weights_rule(sd, net, threshold):
    """Completes a state_dict by the parity README's fnv1a-splitmix-uniform-fanin rule
    (numpy's uint64 arithmetic wraps modulo 2^64, as the rule's does)."""
    import numpy as np
    for k, v in net.state_dict().items():
        if k in sd or not v.is_floating_point() or v.numel() <= threshold:
            continue
        h = 0xcbf29ce484222325
        for b in k.encode():
            h = ((h ^ b) * 0x100000001b3) & ((1 << 64) - 1)
        with np.errstate(over="ignore"):
            z = np.uint64(h) + np.arange(1, v.numel() + 1, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
            z ^= z >> np.uint64(30)
            z *= np.uint64(0xBF58476D1CE4E5B9)
            z ^= z >> np.uint64(27)
            z *= np.uint64(0x94D049BB133111EB)
            z ^= z >> np.uint64(31)
        u = (z >> np.uint64(11)).astype(np.float64) / float(1 << 53)
        fan_in = v.numel() // v.shape[0] if v.dim() > 1 else v.numel()
        sd[k] = torch.from_numpy(((2 * u - 1) * math.sqrt(3 / fan_in)).astype(np.float32)).reshape(v.shape)
    return sd


def model_case(case, T, base):
    a = case["attrs"]
    net = build(case["model"], a)
    sd = load_file(os.path.join(base, case["weights"]))
    if "weights_rule" in a:
        sd = weights_rule(sd, net, a["weights_rule_threshold"])
    net.load_state_dict(sd, strict=True)
    train = a["mode"] == "train"
    net = net.float().train(train)
    ins = {k: f32(T[v]) for k, v in case["inputs"].items()}
    outs = {}
    if case["model"] == "spixelnet":
        outs["q"] = net(ins["image"])[0]
    elif case["model"] in ("gwcnet-g", "gwcnet-gc", "psmnet", "msnet2d"):
        disps = M.gwcnet_disparities(net(ins["left"], ins["right"]))
        if not train:
            outs["disp"] = disps[0]
        else:
            outs.update({f"disp{i}": v for i, v in enumerate(disps)})
            loss = {"psmnet": M.psmnet_loss, "msnet2d": MS.msnet_loss}.get(case["model"], M.gwcnet_loss)
            outs["loss"] = loss(disps, ins["dgt"], a["maxdisp"])
    elif case["model"] in ("pcwnet", "pcwnet-th"):
        out = net(ins["left"], ins["right"]) if train else None
        if not train:
            # the TH variant's eval dict has no "init": the same pass by run()
            _, disps = net.run(ins["left"], ins["right"])
            outs["disp"], outs["init"] = disps[-1], disps[0]
        else:
            outs.update({f"disp{i}": v for i, v in enumerate(out["disp"])})
            if case["model"] == "pcwnet":
                outs["loss"] = PC.pcwnet_loss(out["disp"], ins["dgt"], a["maxdisp"])
            else:
                total, parts = PC.pcwnet_th_loss(out, ins["left"], ins["dgt"], a["maxdisp"], a["cell"], a["lambda"],
                                                 a["mu"], a["pos_weight"], a["ce"], a["recon"])
                outs.update({f"conf{i}": v for i, v in enumerate(out["conf"])})
                outs.update({"q": out["q"], "loss": total, **{f"loss_{k}": v for k, v in parts.items()}})
    else:
        out = net(ins["left"], ins["right"])
        if not train:
            outs["disp"] = out["disp"][0]
        else:
            total, parts = M.scve_loss(out, ins["left"], ins["dgt"], a["maxdisp"], a["cell"], a["lambda"], a["mu"],
                                       a["pos_weight"], a["ce"], a["recon"])
            outs.update({f"disp{i}": v for i, v in enumerate(out["disp"])})
            outs.update({f"conf{i}": v for i, v in enumerate(out["conf"])})
            outs.update({"q": out["q"], "loss": total, **{f"loss_{k}": v for k, v in parts.items()}})
    errs = {}
    for k, key in case["outputs"].items():
        errs[f"output {k}"] = {"q999": err_q999(outs[k].detach(), T[key].reshape(outs[k].shape))}
    if case.get("grads"):
        params = dict(net.named_parameters())
        names = list(case["grads"])
        gs = torch.autograd.grad(outs["loss"], [params[k] for k in names], allow_unused=True)
        for k, g in zip(names, gs):
            g = torch.zeros_like(params[k]) if g is None else g
            errs[f"grad {k}"] = {"l2": err_l2(g, T[case["grads"][k]])}
    bufs = dict(net.named_buffers())
    for k, key in case.get("buffers_after", {}).items():
        errs[f"buffer {k}"] = {"q999": err_q999(bufs[k].detach(), T[key])}
    return errs


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("file", help="a parity/1 case file")
    ap.add_argument("--out", required=True, help="the report (JSON) to write")
    ap.add_argument("--filter", default="", help="only cases whose name contains this")
    a = ap.parse_args()
    torch.manual_seed(0)
    with open(a.file) as f:
        pf = json.load(f)
    base = os.path.dirname(os.path.abspath(a.file))
    T = load_file(os.path.join(base, pf["tensors"]))
    report = {"format": "torch-f32/1", "torch": torch.__version__, "file": os.path.basename(a.file),
              "threads": torch.get_num_threads(), "cases": {}}
    for case in pf["cases"]:
        if a.filter not in case["name"]:
            continue
        if case["op"] == "model":
            if case["model"] not in ("gwcnet-g", "gwcnet-gc", "scve", "gwcnet-gc-th", "spixelnet", "psmnet",
                                     "psmnet-th", "msnet2d", "msnet2d-th", "pcwnet", "pcwnet-th"):
                print(f"{case['name']}: SKIP model {case['model']} has no reference runner here", file=sys.stderr)
                continue
            errs = model_case(case, T, base)
        else:
            errs = op_case(case, T)
        report["cases"][case["name"]] = errs
        worst = max((next(iter(v.values())) for v in errs.values()), default=0.0)
        print(f"{case['name']:<44} worst {worst:.2e}", file=sys.stderr)
    with open(a.out, "w") as f:
        json.dump(report, f, indent=1, sort_keys=True)
    print(f"{len(report['cases'])} cases -> {a.out}")


if __name__ == "__main__":
    main()
