"""Post-processing variants on a fixed model, scored as `sagseg.evaluate` scores the shipped decoding:
hysteresis growth of the spacer mask (cells with P(spacer) >= lo, 8-connected to an argmax-spacer
component, join it), uniform fragment merging (components whose cells come within `gap` cells are
one; session 8) and the size-aware merge (`evaluate.merge_groups`, shipped since session 17 where the symmetry refinement confirms the merged centre).

    training/.venv/bin/python training/postproc_variants.py models/spacer-seg-fp32.onnx training/data/test.npz [share:max_gap,...]

Needs scipy (in the training venv through scikit-image). Results: models/notes.md.
"""
import contextlib
import io
import sys
from pathlib import Path

import numpy as np
from scipy import ndimage

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sagseg import evaluate as ev  # noqa: E402
from sagseg.data import load_npz  # noqa: E402


def variant_decode(lo):
    base = ev.decode

    def decode(logits):
        classes, prob = base(logits)
        if lo is None:
            return classes, prob
        for i in range(len(classes)):
            sp = classes[i] == 2
            cand = sp | (prob[i] >= lo)
            lab, _ = ndimage.label(cand, np.ones((3, 3)))
            keep = np.unique(lab[sp])
            grown = np.isin(lab, keep[keep > 0]) & cand
            classes[i][grown & ~sp] = 2
        return classes, prob

    return decode


def variant_components(gap):
    base = ev.components

    def components(mask):
        if not gap:
            return base(mask)
        lab, n = ndimage.label(ndimage.binary_dilation(mask, np.ones((3, 3)), iterations=gap), np.ones((3, 3)))
        out = []
        for k in range(1, n + 1):
            rr, cc = np.nonzero((lab == k) & mask)
            if len(rr):
                out.append((rr, cc))
        return out

    return components


def main():
    model, test = sys.argv[1], load_npz(Path(sys.argv[2]))
    decode, components = ev.decode, ev.components
    # (grow threshold, uniform merge gap, size-aware merge (share, max gap)); the size-aware merge is
    # the shipped decoding since session 17 (`evaluate.merge_groups`), off in the older variants.
    runs = [(None, 0, (0, 0)), (64, 0, (0, 0)), (32, 0, (0, 0)), (None, 1, (0, 0)), (64, 1, (0, 0)),
            (None, 2, (0, 0)), (None, 0, (ev.MERGE_SHARE, ev.MERGE_MAX_GAP))]
    if len(sys.argv) > 3:  # "share:max_gap,...": the size-aware merge only
        runs = [(None, 0, tuple(float(v) for v in a.split(":"))) for a in sys.argv[3].split(",")]
    shipped = ev.MERGE_SHARE, ev.MERGE_MAX_GAP
    for lo, gap, (share, max_gap) in runs:
        ev.decode, ev.components = variant_decode(lo), variant_components(gap)
        ev.MERGE_SHARE, ev.MERGE_MAX_GAP = share, int(max_gap)
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                m, _ = ev.evaluate(model, test)
        finally:
            ev.decode, ev.components = decode, components
            ev.MERGE_SHARE, ev.MERGE_MAX_GAP = shipped
        print(f"grow >= {lo} merge gap {gap} size-aware {share}:{int(max_gap)}: AP {m['AP']:.1f} AP50 {m['AP50']:.1f} recall {100 * m['recall']:.1f} % "
              f"centroid median {m['centroid_err_median_px']:.2f} px p95 {m['centroid_err_p95_px']:.2f} "
              f"false/tile {m['false_per_tile_filtered']:.3f}", flush=True)


if __name__ == "__main__":
    main()
