#!/usr/bin/env bash
# ONNX Runtime (from PyPI) in an environment of its own, outside the checkout: the
# independent runtime tests/onnx_export.rs checks every `scve export` against, and the one
# docs/deployment.md times. Idempotent; `.ci/run` calls it. Override the place with
# SCVE_ORT_ENV (the tests read SCVE_ORT_PYTHON, else ~/.cache/scve-ort/bin/python).
set -euo pipefail
env_dir="${SCVE_ORT_ENV:-$HOME/.cache/scve-ort}"
if ! "$env_dir/bin/python" -c "import onnxruntime, numpy" 2>/dev/null; then
  python3 -m venv "$env_dir"
  "$env_dir/bin/pip" install --quiet "onnxruntime==1.32.*" "numpy>=1.26"
fi
"$env_dir/bin/python" -c "import onnxruntime; print('ONNX Runtime', onnxruntime.__version__, 'in', '$env_dir')"
