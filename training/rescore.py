"""Re-scores the committed models on the held-out tiles and rewrites `models/metrics.json` and the card,
without training: for a change of the post-processing (`sagseg/evaluate.py`, mirroring the firmware).

    python training/rescore.py [--data DIR] [--models DIR]

Renders the held-out split with the sim (`metrics.json`'s seed and size) unless `DATA/test.npz` exists,
evaluates `spacer-seg-fp32.onnx` and `spacer-seg-int8.onnx` and keeps everything else in `metrics.json`
(training, quantization, hashes). Needs only onnxruntime, pycocotools, numpy and pillow
(`tests/python/requirements.txt`), not torch.
"""
import argparse
import datetime
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from sagseg.data import load_npz, load_sim_dir, sim_binary, sim_dataset_cmd  # noqa: E402
from sagseg.evaluate import evaluate  # noqa: E402
from sagseg.modelcard import write_model_card  # noqa: E402


def cpu_name() -> str:
    """The CPU's model name (onnxruntime's int8 kernels, and so the int8 metrics, differ between CPUs:
    AVX2's u8×s8 multiply-add saturates, AVX-512 VNNI's does not)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=HERE / "data")
    ap.add_argument("--models", type=Path, default=HERE.parent / "models")
    args = ap.parse_args()
    metrics_path = args.models / "metrics.json"
    m = json.loads(metrics_path.read_text())
    test_npz = args.data / "test.npz"
    if not test_npz.exists():
        d = args.data / "sim_test"
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
        sim = sim_binary(HERE.parent)
        subprocess.run(sim_dataset_cmd(sim, d, m["data"]["n_test"], m["data"]["tile"], m["data"]["seed_test"],
                                       "test"), check=True)
        np.savez(test_npz, **load_sim_dir(d))
    test = load_npz(test_npz)
    for name in ("fp32", "int8"):
        metrics, _ = evaluate(str(args.models / f"spacer-seg-{name}.onnx"), test,
                              mask_logit_offset=m["model"].get("mask_logit_offset"))
        print(f"{name}: {metrics}")
        m[name] = metrics
    m["scored"] = dict(command="python training/rescore.py", date=datetime.date.today().isoformat(),
                       cpu=cpu_name())
    metrics_path.write_text(json.dumps(m, indent=2) + "\n")
    write_model_card(args.models, m)
    print(f"rewrote {metrics_path} and {args.models / 'README.md'}")


if __name__ == "__main__":
    main()
