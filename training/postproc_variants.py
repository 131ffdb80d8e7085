"""Post-processing variants on a fixed model, scored as `sagseg.evaluate` scores the shipped decoding:
hysteresis growth of the spacer mask (cells with P(spacer) >= lo, 8-connected to an argmax-spacer
component, join it) and fragment merging (components whose cells come within `gap` cells are one).

    training/.venv/bin/python training/postproc_variants.py models/spacer-seg-fp32.onnx training/data/test.npz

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


def variant_components_scaled(share, max_gap):
    """Size-aware fragment merging (session 17): components a and b are one when their cells come
    within max(g_a, g_b) cells (chessboard), g = min(max_gap, round(share × extent in cells)), so the
    fragments of a large near spacer join while small far spacers stay apart."""
    base = ev.components

    def components(mask):
        comps = base(mask)
        if len(comps) < 2:
            return comps
        gaps = []
        for rr, cc in comps:
            ext = 1 + max(rr.max() - rr.min(), cc.max() - cc.min())
            gaps.append(min(max_gap, int(round(share * ext))))
        parent = list(range(len(comps)))

        def find(a):
            while parent[a] != a:
                parent[a] = parent[parent[a]]
                a = parent[a]
            return a

        for a, (ra, ca) in enumerate(comps):
            if gaps[a] == 0:
                continue
            one = np.ones(mask.shape, bool)
            one[ra, ca] = False
            dist = ndimage.distance_transform_cdt(one, metric="chessboard")
            for b, (rb, cb) in enumerate(comps):
                if b != a and dist[rb, cb].min() - 1 <= max(gaps[a], gaps[b]):
                    parent[find(a)] = find(b)
        groups = {}
        for k, (rr, cc) in enumerate(comps):
            groups.setdefault(find(k), []).append((rr, cc))
        return [(np.concatenate([g[0] for g in v]), np.concatenate([g[1] for g in v])) for v in groups.values()]

    return components


def main():
    model, test = sys.argv[1], load_npz(Path(sys.argv[2]))
    decode, components = ev.decode, ev.components
    runs = [(None, 0), (64, 0), (32, 0), (None, 1), (64, 1), (None, 2)]
    if len(sys.argv) > 3:  # "share:max_gap,...": the size-aware merge only
        runs = [(None, tuple(float(v) for v in a.split(":"))) for a in sys.argv[3].split(",")]
    for lo, gap in runs:
        comps = variant_components_scaled(*gap) if isinstance(gap, tuple) else variant_components(gap)
        ev.decode, ev.components = variant_decode(lo), comps
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                m, _ = ev.evaluate(model, test)
        finally:
            ev.decode, ev.components = decode, components
        print(f"grow >= {lo} merge gap {gap}: AP {m['AP']:.1f} AP50 {m['AP50']:.1f} recall {100 * m['recall']:.1f} % "
              f"centroid median {m['centroid_err_median_px']:.2f} px p95 {m['centroid_err_p95_px']:.2f} "
              f"false/tile {m['false_per_tile_filtered']:.3f}", flush=True)


if __name__ == "__main__":
    main()
