"""Centroid error of a segmenter on the held-out tiles against the detection's size (√ mask area), for the
visible spacers the evaluation counts (visibility >= 0.9, >= 40 px), matched within 8 px, score >= 0.8:

    training/.venv/bin/python training/centroid_by_size.py models/spacer-seg-fp32.onnx training/data/test.npz

Per-axis RMS and MAD-σ per size bin (px). Results: models/notes.md.
"""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sagseg import evaluate as ev  # noqa: E402
from sagseg.data import load_npz  # noqa: E402

BINS = (0, 150, 300, 600, 1200, 2500, np.inf)


def main(model: str, test_path: str) -> None:
    t = load_npz(Path(test_path))
    cls, prob = ev.decode(ev.run_logits(ev.session(model), t["images"]))
    rows = []
    for j, (ti, x, y, k) in enumerate(t["centres"]):
        ti = int(ti)
        if t["visibility"][j] < 0.9 or (t["instances"][ti] == k).sum() < 40:
            continue
        dets = [d for d in ev.detections(cls[ti], prob[ti], 8, 48.0, image=t["images"][ti])
                if d["kept"] and d["score"] >= 0.8]
        best = min(dets, key=lambda q: np.hypot(q["x"] - x, q["y"] - y), default=None)
        if best is not None and np.hypot(best["x"] - x, best["y"] - y) <= 8:
            rows.append((best["x"] - x, best["y"] - y, len(best["rr"]) * ev.STRIDE**2))
    r = np.array(rows)
    print(f"{len(r)} matched detections, per-axis RMS {np.sqrt((r[:, :2] ** 2).mean()):.2f} px")
    for lo, hi in zip(BINS[:-1], BINS[1:]):
        m = (r[:, 2] >= lo) & (r[:, 2] < hi)
        if m.sum() < 2:
            continue
        e = r[m, :2]
        print(f"area {lo:>5}-{hi:<6} n {m.sum():3d}  mean √area {np.sqrt(r[m, 2]).mean():5.1f} px  "
              f"RMS {np.sqrt((e ** 2).mean()):.2f} px  MAD-σ {1.4826 * np.median(np.abs(e)):.2f} px")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
