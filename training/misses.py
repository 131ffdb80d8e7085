#!/usr/bin/env python3
"""Why the held-out visible spacers are missed, one line per miss, with `sagseg.evaluate`'s decoding:

    training/.venv/bin/python training/misses.py models/spacer-seg-fp32.onnx training/data/test.npz

`none`: no spacer component touches the spacer's mask (the net does not see it); `filtered`: a component
does, but the conductor filter drops it; `off-centre`: a kept detection overlaps it, with its centre
further than the 8 px match radius (fragments of a large spacer, or a mask running on along a
conductor). Results of session 17: models/notes.md.
"""
import sys
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sagseg.data import load_npz  # noqa: E402
from sagseg.evaluate import decode, detections, run_logits, session  # noqa: E402

MATCH_PX = 8.0


def main():
    model, test = sys.argv[1], load_npz(Path(sys.argv[2]))
    centres, vis = test["centres"], test["visibility"]
    classes, prob = decode(run_logits(session(model, 2), test["images"]))
    kinds = []
    for i in range(len(test["images"])):
        inst, dets = test["instances"][i], None
        for k in np.unique(inst):
            if k == 0:
                continue
            m = inst == k
            area = int(m.sum())
            sel = centres[(centres[:, 0] == i) & (centres[:, 3] == k) & (vis >= 0.9)]
            if not (len(sel) and area >= 40):
                continue
            gx, gy = sel[0, 1], sel[0, 2]
            if dets is None:
                dets = detections(classes[i], prob[i], 8, 48.0, image=test["images"][i])
            near = min([np.hypot(d["x"] - gx, d["y"] - gy) for d in dets if d["kept"]], default=np.inf)
            if near <= MATCH_PX:
                continue
            over = [d for d in dets if m[d["rr"] * 2, d["cc"] * 2].any()]
            kind = "none" if not over else ("filtered" if not any(d["kept"] for d in over) else "off-centre")
            ys, xs = np.nonzero(m)
            ext = 1 + max(xs.max() - xs.min(), ys.max() - ys.min())
            pmax = int(prob[i][m[::2, ::2]].max()) if m[::2, ::2].any() else 0
            print(f"tile {i:3d} at ({gx:6.1f}, {gy:6.1f}) area {area:5d} px extent {ext:3d} px pmax {pmax:3d}: "
                  f"{len(over)} components on it ({sum(d['kept'] for d in over)} kept), nearest kept centre "
                  f"{near:5.1f} px → {kind}")
            kinds.append(kind)
    print(dict(Counter(kinds)))


if __name__ == "__main__":
    main()
