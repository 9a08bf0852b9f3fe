"""Runs an ONNX model in ONNX Runtime on inputs saved as .npy and saves its outputs.

usage: onnx_run.py MODEL.onnx OUT_DIR NAME=INPUT.npy [NAME=INPUT.npy ...] [--time N]

Writes OUT_DIR/<output name>.npy for every output of the model, and prints one JSON line:
the output names, the model's metadata and, with --time N, the median of N timed runs in
ms (after one untimed run). Used by tests/onnx_export.rs and docs/deployment.md.
"""
import json
import os
import sys
import time

import numpy as np
import onnxruntime as ort


def main(argv):
    repeat = 0
    if "--time" in argv:
        i = argv.index("--time")
        repeat = int(argv[i + 1])
        del argv[i : i + 2]
    model, out_dir, pairs = argv[0], argv[1], argv[2:]
    opts = ort.SessionOptions()
    threads = os.environ.get("ORT_THREADS")
    if threads:
        opts.intra_op_num_threads = int(threads)
        opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])
    feeds = {}
    for p in pairs:
        name, path = p.split("=", 1)
        feeds[name] = np.load(path)
    outs = sess.run(None, feeds)
    os.makedirs(out_dir, exist_ok=True)
    names = [o.name for o in sess.get_outputs()]
    for n, v in zip(names, outs):
        np.save(os.path.join(out_dir, n + ".npy"), v)
    report = {"outputs": names, "metadata": sess.get_modelmeta().custom_metadata_map}
    if repeat:
        ts = []
        for _ in range(repeat):
            t = time.perf_counter()
            sess.run(None, feeds)
            ts.append((time.perf_counter() - t) * 1e3)
        report["ms"] = sorted(ts)[len(ts) // 2]
    print(json.dumps(report))


if __name__ == "__main__":
    main(sys.argv[1:])
