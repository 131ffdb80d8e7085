#!/usr/bin/env bash
# Segmenter benchmark, both runtimes in one run: onnxruntime (Python) then tract (cargo bench),
# table written to models/bench.md and into the model card (models/README.md).
# Run it on an otherwise idle machine: the numbers are wall-clock.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=training/.venv/bin/python
"$PY" training/bench_ort.py "$@"
SAGSEG_BENCH_MD="$PWD/models/bench.md.tmp" cargo bench -p sagscope-firmware --bench segment
{
  echo "Machine: $(lscpu | sed -n 's/^Model name: *//p' | head -1), $(nproc) cores; $(date -u +%Y-%m-%d)."
  echo "tract-onnx 0.23.10 (release, one tract plan per tile size), onnxruntime $("$PY" -c 'import onnxruntime as o; print(o.__version__)') CPU EP."
  echo "Full frame = 3840×2160 in 512-px tiles with 32 px overlap (40 tiles); tile256 = one 256×256 tile."
  echo "frame4k_skip: conductor-guided skipping on a synthetic frame with 3 quad bundles (tract only)."
  echo "onnxruntime runs the same files as written (\`sagseg.evaluate.session\`); on AVX2 without VNNI its int8 path"
  echo "for this file's s8 activations is a slow one (its fast u8 × s8 kernel saturates: see below)."
  echo
  cat models/bench.md.tmp
} > models/bench.md
rm -f models/bench.md.tmp
"$PY" - <<'PY'
import json, sys
from pathlib import Path
sys.path.insert(0, "training")
from sagseg.modelcard import write_model_card
m = json.loads(Path("models/metrics.json").read_text())
write_model_card(Path("models"), m)
PY
echo "wrote models/bench.md and models/README.md"
