"""Writes the Table 3 checkpoint fixtures of tests/checkpoints.rs: a tiny-preset MSNet2D and
PCW-Net checkpoint of ours (`scve train ... --preset tiny`) re-saved as the published
training scripts save theirs (GwcNet's layout, which both inherit: torch.save zip format,
{'epoch', 'model', 'optimizer'}, DataParallel's `module.` prefix on every key), and the
same weights as plain safetensors, the reference the conversion must reproduce.

    python tools/table3_checkpoints.py RUN_DIR/checkpoint_000001.safetensors NAME

writes tests/fixtures/NAME_zip.ckpt and tests/fixtures/NAME.safetensors (PyTorch and
safetensors needed; the tests need neither)."""
import sys
from pathlib import Path

import torch
from safetensors import safe_open
from safetensors.torch import save_file

src, name = Path(sys.argv[1]), sys.argv[2]
out = Path(__file__).resolve().parent.parent / "tests" / "fixtures"
with safe_open(str(src), "pt") as f:
    model = {k: f.get_tensor(k) for k in f.keys() if not k.startswith("optimizer.")}
torch.save({"epoch": 1, "model": {"module." + k: v for k, v in model.items()}, "optimizer": {}},
           out / f"{name}_zip.ckpt")
save_file(model, str(out / f"{name}.safetensors"))
print(f"{name}: {len(model)} tensors")
