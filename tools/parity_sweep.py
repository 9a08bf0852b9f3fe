"""Random-shape PyTorch reference cases in the parity/1 schema, for `scve parity`.

The shared cases (../shared/parity) are a sample: one or two shapes per op. This draws
shapes, batch sizes and attributes at random (strides, paddings, dilations, output
paddings, odd sizes, empty masks, ties, maxdisp beyond the width, ...) and computes the
reference values with the PyTorch code that defines the semantics
(../shared/reference/torchref), in float64, exactly as the shared cases were computed.

    PY=$(../shared/bench/setup_torch.sh | tail -1)
    $PY tools/parity_sweep.py ops --seed 7 --out /tmp/sweep        # ~120 op cases
    $PY tools/parity_sweep.py models --seed 7 --out /tmp/sweep     # 9 network cases
    $PY tools/parity_sweep.py psmnet --seed 7 --out /tmp/sweep     # 4 PSMNet cases (slow)
    ./target/release/scve parity /tmp/sweep/ops7.json [--dtype f32]

Network cases use random weights (the official initialisation, then three train-mode
forwards so that eval-mode batch norm has statistics), written beside the case file.
tests/fixtures/parity/sweep.json is `ops --seed 4` (the tests run it without PyTorch).
"""
import argparse, json, os, random, sys

import torch
import torch.nn.functional as F

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "shared", "reference"))
from torchref import ops  # noqa: E402
from torchref import models as M  # noqa: E402
from torchref import msnet as MS  # noqa: E402
from torchref import pcwnet as PC  # noqa: E402
from safetensors.torch import save_file  # noqa: E402


class Cases:
    """Collects cases and their tensors; `add` differentiates sum_k <out_k, g_k>."""

    def __init__(self, tag):
        self.tag, self.cases, self.tensors = tag, [], {}

    def put(self, key, t):
        t = t.detach()
        # clone: safetensors refuses tensors that share storage
        self.tensors[key] = (t.reshape(1) if t.dim() == 0 else t).clone().contiguous()
        return key

    def add(self, op, attrs, inputs, fn, diff, stats=()):
        """inputs: name -> tensor; fn(**inputs) -> name -> output; diff: the inputs to
        differentiate; stats: outputs compared but not differentiated."""
        name = f"{op}/{self.tag}_{len(self.cases)}"
        ins = {k: v.clone().requires_grad_(k in diff) for k, v in inputs.items()}
        outs = fn(**ins)
        gouts, total = {}, None
        for k, v in outs.items():
            if k in stats or not v.requires_grad:
                continue
            g = torch.randn_like(v) if v.numel() > 1 else torch.ones_like(v)
            gouts[k] = g
            total = (v * g).sum() if total is None else total + (v * g).sum()
        grads = {}
        if diff and total is not None:
            for k, g in zip(diff, torch.autograd.grad(total, [ins[k] for k in diff], allow_unused=True)):
                grads[k] = torch.zeros_like(ins[k]) if g is None else g
        case = {"name": name, "op": op, "attrs": attrs, "rtol": 1e-9, "atol": 1e-11}
        for field, sec, d in (("inputs", "in", inputs), ("outputs", "out", outs),
                              ("grad_outputs", "gout", gouts), ("grads", "grad", grads)):
            case[field] = {k: self.put(f"{name}/{sec}/{k}", v) for k, v in d.items()}
        self.cases.append(case)

    def write(self, out_dir, stem):
        os.makedirs(out_dir, exist_ok=True)
        save_file(self.tensors, os.path.join(out_dir, stem + ".safetensors"))
        with open(os.path.join(out_dir, stem + ".json"), "w") as f:
            json.dump({"format": "parity/1", "tensors": stem + ".safetensors", "cases": self.cases}, f, indent=1)
        print(f"{len(self.cases)} cases -> {os.path.join(out_dir, stem + '.json')}")


def conv_cases(c, R):
    for nd, conv in ((2, F.conv2d), (3, F.conv3d)):
        for i in range(6):
            k = [R(1, 4 if nd == 2 else 3) for _ in range(nd)]
            s, d, p = [R(1, 3 - (nd == 3)) for _ in range(nd)], [R(1, 2) for _ in range(nd)], [R(0, 3 - (nd == 3)) for _ in range(nd)]
            size = [max(d[j] * (k[j] - 1) + 1 - 2 * p[j], 1) + R(0, 9 if nd == 2 else 5) for j in range(nd)]
            x = torch.randn(R(1, 2), R(1, 6), *size)
            w = torch.randn(R(1, 5), x.shape[1], *k)
            inp = {"x": x, "w": w, **({"b": torch.randn(w.shape[0])} if i % 2 == 0 else {})}
            c.add(f"conv{nd}d", {"stride": s, "padding": p, "dilation": d}, inp,
                  lambda x, w, b=None: {"y": conv(x, w, b, stride=s, padding=p, dilation=d)}, list(inp))
    for nd, convt in ((2, F.conv_transpose2d), (3, F.conv_transpose3d)):
        for i in range(6):
            k = [R(1, 4) for _ in range(nd)]
            s = [R(1, 3) for _ in range(nd)]
            p = [R(0, k[j] - 1) for j in range(nd)]
            op = [R(0, s[j] - 1) for j in range(nd)]
            x = torch.randn(R(1, 2), R(1, 5), *[R(1, 6) for _ in range(nd)])
            w = torch.randn(x.shape[1], R(1, 4), *k)
            inp = {"x": x, "w": w, **({"b": torch.randn(w.shape[1])} if i % 2 else {})}
            try:  # an output padding must be below the stride or the dilation
                convt(x, w, stride=s, padding=p, output_padding=op)
            except RuntimeError:
                continue
            c.add(f"conv_transpose{nd}d", {"stride": s, "padding": p, "output_padding": op}, inp,
                  lambda x, w, b=None: {"y": convt(x, w, b, stride=s, padding=p, output_padding=op)}, list(inp))


def layer_cases(c, R):
    for i in range(4):
        training = i % 2 == 0
        x = torch.randn(R(1, 3), R(1, 5), *[R(1, 5) for _ in range(R(2, 3))]) * 2 + 1
        C = x.shape[1]
        inp = {"x": x, "weight": torch.randn(C), "bias": torch.randn(C),
               "running_mean": torch.randn(C), "running_var": torch.rand(C) + 0.5}

        def bn(x, weight, bias, running_mean, running_var, training=training):
            rm, rv = running_mean.clone(), running_var.clone()
            y = F.batch_norm(x, rm, rv, weight, bias, training, 0.1, 1e-5)
            return {"y": y, "running_mean": rm, "running_var": rv}
        c.add("batch_norm", {"training": training, "momentum": 0.1, "eps": 1e-5}, inp, bn,
              ["x", "weight", "bias"], ("running_mean", "running_var"))
    for i in range(3):
        k = R(1, 4)
        x = torch.randn(R(1, 2), R(1, 3), k * R(1, 4) + R(0, k - 1), k * R(1, 4) + R(0, k - 1))
        c.add("avg_pool2d", {"kernel": [k, k], "stride": [k, k]}, {"x": x}, lambda x: {"y": F.avg_pool2d(x, k, k)}, ["x"])
    for ac in (False, True):
        for i in range(3):
            x, size = torch.randn(R(1, 2), R(1, 3), R(1, 7), R(1, 7)), [R(1, 15), R(1, 15)]
            c.add("interpolate_bilinear", {"size": size, "align_corners": ac}, {"x": x},
                  lambda x: {"y": F.interpolate(x, size, mode="bilinear", align_corners=ac)}, ["x"])
            x, size = torch.randn(R(1, 2), R(1, 2), R(1, 5), R(1, 5), R(1, 5)), [R(1, 11), R(1, 11), R(1, 11)]
            c.add("interpolate_trilinear", {"size": size, "align_corners": ac}, {"x": x},
                  lambda x: {"y": F.interpolate(x, size, mode="trilinear", align_corners=ac)}, ["x"])
    for i in range(3):
        x, size = torch.randn(R(1, 2), R(1, 3), R(1, 6), R(1, 6)), [R(1, 15), R(1, 15)]
        c.add("interpolate_nearest", {"size": size}, {"x": x}, lambda x: {"y": F.interpolate(x, size, mode="nearest")}, ["x"])
    for dim in (1, -1, 0, 2):
        x = torch.randn(R(1, 3), R(1, 5), R(1, 4))
        c.add("softmax", {"dim": dim}, {"x": x}, lambda x: {"y": F.softmax(x, dim)}, ["x"])
        c.add("log_softmax", {"dim": dim}, {"x": x}, lambda x: {"y": F.log_softmax(x, dim)}, ["x"])
    for i in range(3):
        x = torch.randn(R(1, 3), R(1, 4), R(1, 5))
        c.add("leaky_relu", {"slope": 0.1}, {"x": x}, lambda x: {"y": F.leaky_relu(x, 0.1)}, ["x"])
        c.add("sigmoid", {}, {"x": x}, lambda x: {"y": torch.sigmoid(x)}, ["x"])


def stereo_cases(c, R):
    for i in range(3):
        C = R(1, 4) * R(1, 4)
        G = random.choice([g for g in range(1, C + 1) if C % g == 0])
        md = R(1, 12)  # may exceed the width
        l = torch.randn(R(1, 2), C, R(1, 4), R(1, 9))
        r = torch.randn_like(l)
        c.add("gwc_volume", {"maxdisp": md, "groups": G}, {"left": l, "right": r},
              lambda left, right: {"y": ops.gwc_volume(left, right, md, G)}, ["left", "right"])
        c.add("concat_volume", {"maxdisp": md}, {"left": l, "right": r},
              lambda left, right: {"y": ops.concat_volume(left, right, md)}, ["left", "right"])
    for i in range(4):
        D = R(1, 12)
        k = R(1, D)
        cost = torch.randn(R(1, 2), D, R(1, 5), R(1, 5))
        if i == 3:
            cost = cost.round()  # exact ties
        c.add("topk_regression", {"k": k}, {"cost": cost}, lambda cost: {"disp": ops.topk_regression(cost, k)}, ["cost"])
        p = F.softmax(torch.randn(R(1, 2), D, R(1, 4), R(1, 4)), 1)
        c.add("disparity_regression", {}, {"prob": p}, lambda prob: {"disp": ops.disparity_regression(prob)}, ["prob"])
    for i in range(4):
        cell = random.choice([1, 2, 4, 8])
        B, h, w = R(1, 2), R(1, 3), R(1, 3)
        H, W = h * cell, w * cell
        q = F.softmax(torch.randn(B, 9, H, W) * 2, 1)
        f, cf = torch.randn(B, R(1, 3), H, W), torch.randn(B, R(1, 3), h, w)
        c.add("spixel_poolfeat", {"cell": cell}, {"feat": f, "q": q}, lambda feat, q: {"y": ops.spixel_poolfeat(feat, q, cell)}, ["feat", "q"])
        c.add("spixel_upfeat", {"cell": cell}, {"feat": cf, "q": q}, lambda feat, q: {"y": ops.spixel_upfeat(feat, q, cell)}, ["feat", "q"])
        c.add("spixel_labels", {"cell": cell}, {"q": q}, lambda q: {"labels": ops.spixel_labels(q, cell)}, [])
        # masks: most valid, few valid, all valid, none valid
        mask = (torch.rand(B, H, W) >= [0.3, 0.9, 0.0, 1.0][i]).double()
        for p_, pw in ((1, 0.005), (2, 5.0)):
            c.add("recon_loss", {"cell": cell, "pos_weight": pw, "p": p_}, {"feat": f, "q": q, "mask": mask},
                  lambda feat, q, mask: {"loss": ops.recon_loss(feat, q, mask, cell, pw, p_)}, ["feat", "q"])
        D, S = R(1, 6), h * w
        prob, gp = F.softmax(torch.randn(B, D, H, W), 1), F.softmax(torch.randn(B, D, H, W), 1)
        labels = ops.spixel_labels(q, cell)
        c.add("superpixel_ce", {"num_segments": S}, {"prob": prob, "gt_prob": gp, "mask": mask, "labels": labels},
              lambda prob, gt_prob, mask, labels: {"loss": ops.superpixel_ce(prob, gt_prob, mask, labels, S)}, ["prob", "gt_prob"])
        c.add("pixel_ce", {}, {"prob": prob, "gt_prob": gp, "mask": mask},
              lambda prob, gt_prob, mask: {"loss": ops.pixel_ce(prob, gt_prob, mask)}, ["prob", "gt_prob"])
        conf = torch.rand(B, H, W) * 0.9 + 0.05
        c.add("conf_nll", {}, {"conf": conf, "mask": mask}, lambda conf, mask: {"loss": ops.conf_nll(conf, mask)}, ["conf"])
        c.add("smooth_l1", {}, {"pred": torch.randn(B, H, W) * 3, "target": torch.randn(B, H, W) * 3, "mask": mask},
              lambda pred, target, mask: {"loss": ops.smooth_l1(pred, target, mask)}, ["pred", "target"])
        md = R(2, 20)
        dgt, sigma = torch.rand(B, H, W) * (md + 4) - 2, torch.rand(B, H, W) * 3 + 0.3
        c.add("laplace_gt", {"maxdisp": md}, {"dgt": dgt, "sigma": sigma},
              lambda dgt, sigma: {"prob": ops.laplace_gt(dgt, sigma, md)}, ["sigma"])
        ns = R(1, 8)
        vals = torch.randn(B, R(1, 3), R(1, 30))
        lab = torch.randint(0, ns, (B, vals.shape[2]))
        c.add("scatter_mean", {"num_segments": ns}, {"values": vals, "labels": lab},
              lambda values, labels: {"y": ops.scatter_mean(values, labels, ns)}, ["values"])
    for i, md in enumerate((40, 192, 12)):
        B, H, W = R(1, 2), R(3, 12), R(3, 12)
        gt = torch.rand(B, H, W) * md * 1.2
        gt[torch.rand(B, H, W) < 0.2] = 0
        if i == 2:
            gt = gt.round()
        pred = gt + torch.randn(B, H, W) * 3

        def metrics(pred, gt, md=md):
            m = ops.metric_mask(gt, md)
            return {"epe": ops.epe(pred, gt, m), "bad1": ops.bad(pred, gt, m, 1), "bad2": ops.bad(pred, gt, m, 2),
                    "bad3": ops.bad(pred, gt, m, 3), "d1": ops.d1(pred, gt, m), "see": ops.see(pred, gt, m)}
        c.add("metrics", {"maxdisp": md}, {"pred": pred, "gt": gt}, metrics, [])


def table3_cases(c, R):
    """The ops MobileStereoNet and PCW-Net add: grouped and depthwise convolutions, ReLU6,
    Mish, the interlaced volume with its per-disparity batch norm, the warp, the correlation
    window, and 3-D kernels anisotropic in size and stride (depth only)."""
    for i in range(8):
        depthwise = i < 4
        cin = R(1, 6) if depthwise else R(1, 3) * R(1, 3)
        groups = cin if depthwise else random.choice([g for g in range(1, cin + 1) if cin % g == 0])
        cout = groups * (R(1, 2) if depthwise else R(1, 3))
        s, d = [R(1, 2) for _ in range(2)], [R(1, 2) for _ in range(2)]
        k = [R(1, 3) for _ in range(2)]
        p = [R(0, 2) for _ in range(2)]
        size = [max(d[j] * (k[j] - 1) + 1 - 2 * p[j], 1) + R(0, 9) for j in range(2)]
        x = torch.randn(R(1, 2), cin, *size)
        w = torch.randn(cout, cin // groups, *k)
        inp = {"x": x, "w": w, **({"b": torch.randn(cout)} if i % 2 == 0 else {})}
        c.add("conv2d", {"stride": s, "padding": p, "dilation": d, "groups": groups}, inp,
              lambda x, w, b=None: {"y": F.conv2d(x, w, b, stride=s, padding=p, dilation=d, groups=groups)}, list(inp))
    for i in range(3):
        # the matching net's kernels: the depth (the interlaced channels) reduced by a
        # kernel and stride of equal length, 3x3 in the plane
        kd = random.choice([2, 4, 8])
        x = torch.randn(R(1, 2), R(1, 3), kd * R(1, 3), R(1, 5), R(3, 9))
        w = torch.randn(R(1, 4), x.shape[1], kd, 3, 3)
        inp = {"x": x, "w": w, "b": torch.randn(w.shape[0])}
        st, pd = [kd, 1, 1], [0, 1, 1]
        c.add("conv3d", {"stride": st, "padding": pd, "dilation": [1, 1, 1]}, inp,
              lambda x, w, b: {"y": F.conv3d(x, w, b, stride=st, padding=pd)}, list(inp))
    for i in range(3):
        x = torch.randn(R(1, 2), R(1, 3), R(1, 5), R(1, 6)) * 5 + 3
        flat = x.view(-1)
        flat[0], flat[-1] = 0.0, 6.0  # the kinks themselves: gradient 0 there
        c.add("relu6", {}, {"x": x}, lambda x: {"y": F.relu6(x)}, ["x"])
        y = torch.randn(R(1, 2), R(1, 3), R(1, 5), R(1, 6)) * 8
        y.view(-1)[:3] = torch.tensor([20.0, 20.5, -30.0])  # at and past the softplus threshold
        c.add("mish", {}, {"x": y}, lambda x: {"y": PC.mish(x)}, ["x"])
    for i in range(4):
        B, C, H, W = R(1, 2), R(1, 3), R(1, 4), R(2, 9)
        right = torch.randn(B, C, H, W)
        disp = torch.rand(B, 1, H, W) * (W + 2) - 1.5
        if i == 3:
            disp = disp.round()  # integer sampling points: the one-sided derivative
        c.add("warp_x", {}, {"right": right, "disp": disp}, lambda right, disp: {"y": PC.warp_x(right, disp)},
              ["right", "disp"])
        r = R(1, 6)
        left, rt = torch.randn(B, R(1, 4), H, W), None
        rt = torch.randn_like(left)
        c.add("corr_window", {"radius": r}, {"left": left, "right": rt},
              lambda left, right: {"y": PC.corr_window(left, right, r)}, ["left", "right"])
    for i in range(3):
        B, C, H, W = R(1, 2), R(1, 3), R(1, 4), R(3, 9)
        nd = R(1, W)
        inp = {"left": torch.randn(B, C, H, W), "right": torch.randn(B, C, H, W),
               "w": torch.randn(1, 1, 2 * C, 3, 3), "weight": torch.randn(1), "bias": torch.randn(1),
               "running_mean": torch.randn(1), "running_var": torch.rand(1) + 0.5}

        a = {"num_disp": nd, "momentum": 0.1, "eps": 1e-5}
        c.add("interlaced_volume", a, inp, interlaced_volume_case(a),
              ["left", "right", "w", "weight", "bias"], ("running_mean", "running_var"))


def interlaced_volume_case(a):
    """The interlaced volume of an op case: its matching network a 3-D convolution whose
    kernel and stride span the 2C interlaced channels as depth, train-mode batch norm, ReLU."""
    def volume(left, right, w, weight, bias, running_mean, running_var):
        rm, rv = running_mean.clone(), running_var.clone()
        depth = 2 * left.shape[1]

        def match(pair):
            y = F.conv3d(pair.unsqueeze(1), w, stride=(depth, 1, 1), padding=(0, 1, 1)).squeeze(2)
            return F.relu(F.batch_norm(y, rm, rv, weight, bias, True, a["momentum"], a["eps"]))
        return {"y": MS.interlaced_volume(left, right, a["num_disp"], match), "running_mean": rm, "running_var": rv}
    return volume


def build(model, a):
    return {
        "gwcnet-g": lambda: M.GwcNet(a["maxdisp"], concat=False),
        "gwcnet-gc": lambda: M.GwcNet(a["maxdisp"], concat=True),
        "scve": lambda: M.SCVE(a["maxdisp"], a["top_k"], a["cell"], sgce=True),
        "gwcnet-gc-th": lambda: M.SCVE(a["maxdisp"], a["top_k"], a["cell"], sgce=False),
        "spixelnet": M.SpixelNet,
        "psmnet": lambda: M.PSMNet(a["maxdisp"]),
        "psmnet-th": lambda: M.PSMNetTH(a["maxdisp"], a["top_k"], a["cell"]),
        "msnet2d": lambda: MS.MSNet2D(a["maxdisp"]),
        "msnet2d-th": lambda: MS.MSNet2DTH(a["maxdisp"], a["top_k"], a["cell"]),
        "pcwnet": lambda: PC.PCWNet(a["maxdisp"], a.get("act", "mish")),
        "pcwnet-th": lambda: PC.PCWNetTH(a["maxdisp"], a["top_k"], a["cell"], a.get("act", "mish")),
    }[model]()


def model_cases(c, R, specs, out_dir):
    for model, a, (B, H, W) in specs:
        net = build(model, a).train()
        with torch.no_grad():  # batch-norm statistics for eval mode
            for _ in range(3):
                x = torch.randn(B, 3, H, W)
                net(x) if model == "spixelnet" else net(x, torch.randn(B, 3, H, W))
        sd = {k: (v.float() if v.is_floating_point() else v).clone().contiguous() for k, v in net.state_dict().items()}
        wfile = f"{c.tag}_{model}.safetensors"
        save_file(sd, os.path.join(out_dir, wfile))
        left, right = torch.randn(B, 3, H, W), torch.randn(B, 3, H, W)
        dgt = torch.rand(B, H, W) * a.get("maxdisp", 16) * 1.1
        dgt[torch.rand(B, H, W) < 0.2] = 0
        for mode in ("eval", "train"):
            if model == "spixelnet" and mode == "train":
                continue
            net.load_state_dict(sd)
            net = net.double().train(mode == "train")
            attrs, outs = dict(a, mode=mode), {}
            ins = {"image": left} if model == "spixelnet" else {"left": left, "right": right}
            if mode == "train":
                ins["dgt"] = dgt
            L, Rt, d = left.double(), right.double(), dgt.double()
            if model == "spixelnet":
                outs["q"] = net(L)[0]
            elif model in ("gwcnet-g", "gwcnet-gc", "psmnet"):
                disps = M.gwcnet_disparities(net(L, Rt))
                if mode == "eval":
                    outs["disp"] = disps[0]
                else:
                    outs.update({f"disp{i}": v for i, v in enumerate(disps)})
                    outs["loss"] = (M.psmnet_loss if model == "psmnet" else M.gwcnet_loss)(disps, d, a["maxdisp"])
            else:
                out = net(L, Rt)
                if mode == "eval":
                    outs["disp"] = out["disp"][0]
                else:
                    ce, rec = random.choice([("sce", "disp"), ("pixel", "color"), ("sce", "none"), ("none", "disp")])
                    lam, mu = random.choice([1.0, 0.5]), random.choice([0.1, 0.3])
                    pw = 5.0 if rec == "color" else 0.005
                    attrs.update({"lambda": lam, "mu": mu, "pos_weight": pw, "ce": ce, "recon": rec})
                    total, parts = M.scve_loss(out, L, d, a["maxdisp"], a["cell"], lam, mu, pw, ce, rec)
                    outs.update({f"disp{i}": v for i, v in enumerate(out["disp"])})
                    outs.update({f"conf{i}": v for i, v in enumerate(out["conf"])})
                    outs.update({"q": out["q"], "loss": total, **{f"loss_{k}": v for k, v in parts.items()}})
            name = f"{model}/{c.tag}_{mode}"
            case = {"name": name, "op": "model", "model": model, "attrs": attrs, "weights": wfile,
                    "inputs": {k: c.put(f"{name}/in/{k}", v) for k, v in ins.items()},
                    "outputs": {k: c.put(f"{name}/out/{k}", v) for k, v in outs.items()},
                    "grads": {}, "buffers_after": {}, "rtol": 1e-7, "atol": 1e-9}
            if mode == "train":
                params = dict(net.named_parameters())
                pick = random.sample(sorted(params), 8)
                for k, g in zip(pick, torch.autograd.grad(outs["loss"], [params[k] for k in pick], allow_unused=True)):
                    case["grads"][k] = c.put(f"{name}/grad/{k}", torch.zeros_like(params[k]) if g is None else g)
                bufs = dict(net.named_buffers())
                for k in random.sample(sorted(k for k in bufs if "running" in k), 3):
                    case["buffers_after"][k] = c.put(f"{name}/buffer/{k}", bufs[k])
            c.cases.append(case)
            net = net.float()


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("suite", choices=["ops", "models", "psmnet"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=".")
    a = ap.parse_args()
    random.seed(a.seed)
    torch.manual_seed(a.seed)
    torch.set_default_dtype(torch.float64)
    R = random.randint
    c = Cases(f"s{a.seed}")
    if a.suite == "ops":
        conv_cases(c, R)
        layer_cases(c, R)
        stereo_cases(c, R)
        table3_cases(c, R)
    else:
        torch.set_default_dtype(torch.float32)
        os.makedirs(a.out, exist_ok=True)
        # the hourglasses halve the 1/4 map twice and add it back: sides of 16 pixels
        size = lambda: (R(1, 2), 16 * R(2, 6), 16 * R(2, 10))
        md = lambda: 16 * R(1, 4)

        def head(size, maxdisp):
            # the superpixel grid must tile the image
            cells = [c for c in (8, 16, 32) if size[1] % c == 0 and size[2] % c == 0]
            return {"maxdisp": maxdisp, "top_k": R(1, 8), "cell": random.choice(cells)}, size
        if a.suite == "models":
            specs = [("gwcnet-g", {"maxdisp": md()}, size()), ("gwcnet-gc", {"maxdisp": md()}, size()),
                     ("gwcnet-gc-th", *head(size(), md())), ("scve", *head(size(), md())),
                     ("spixelnet", {}, (R(1, 2), 16 * R(2, 5), 16 * R(2, 6)))]
        else:
            # the pyramid's 64x64 pool at 1/4 needs 256 pixels a side, and train-mode batch
            # norm two values behind it: two images
            specs = [("psmnet", {"maxdisp": 16 * R(1, 3)}, (2, 256, 256 + 32 * R(0, 3))),
                     ("psmnet-th", *head((2, 256, 256 + 32 * R(0, 3)), 16 * R(1, 3)))]
        model_cases(c, R, specs, a.out)
    c.write(a.out, f"{a.suite}{a.seed}")


if __name__ == "__main__":
    main()
