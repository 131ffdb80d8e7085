"""What the decoding allows: the held-out metrics of a *perfect* segmenter, i.e. logits made from the ground
truth's class area fractions per output cell (log(fraction + 1e-3)), decoded as `sagseg.evaluate` decodes
the shipped net's. The gap between these numbers and the issue's targets is the decoding's, not the net's.

    python training/decode_caps.py TEST.npz [--stride 2|1] [--decoding onboard|merge-all|link|oracle] [--model M.onnx]

`--decoding`: `onboard` (as shipped: 8-connected spacer components, fragments merged where the symmetry
confirms the centre); `merge-all` (the size-aware merge groups become one detection unconditionally);
`link` (components joined through cells with P(spacer) >= 0.2, the masks unchanged); `oracle` (components
grouped by the true instance most of their pixels belong to: the best any grouping of these components can
do, e.g. an instance-centre head). `--stride 1` scores
the fractions at full resolution (every pixel a cell; the masks are the cells, the cell counts of the
filter scaled to the same pixels). `--model` decodes a model's logits the same way instead of the
ground truth's. Needs onnxruntime, pycocotools, numpy (`tests/python/requirements.txt`). Results:
`models/notes.md` (session 23).
"""
import argparse
import contextlib
import io
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sagseg import evaluate as ev  # noqa: E402
from sagseg.data import load_npz, soft_targets  # noqa: E402

KEYS = ("AP", "AP50", "AP75", "APs", "APm", "recall", "centroid_err_median_px", "false_per_tile_raw")


def with_groups(join):
    """`ev.detections` with each group of `join(classes, prob, comps)` taken as one component."""
    base = ev.detections

    def detections(classes, prob, *args, **kwargs):
        comps = ev.components(classes == 2)
        groups = join(classes, prob, comps)
        merged = [(np.concatenate([comps[k][0] for k in g]), np.concatenate([comps[k][1] for k in g]))
                  for g in groups]
        saved = ev.components
        ev.components = lambda _mask: merged
        try:
            return base(classes, prob, *args, **kwargs)
        finally:
            ev.components = saved

    return detections


def merge_all(_classes, _prob, comps):
    return ev.merge_groups(comps, ev.MERGE_SHARE, ev.MERGE_MAX_GAP)


def link(_classes, prob, comps, p_low=0.2):
    lab = -np.ones(prob.shape, int)
    for k, (rr, cc) in enumerate(comps):
        lab[rr, cc] = k
    groups = []
    for rr, cc in ev.components((prob >= p_low * 255) | (lab >= 0)):
        ids = np.unique(lab[rr, cc])
        if (ids >= 0).any():
            groups.append(list(ids[ids >= 0]))
    return groups


def oracle(instances: np.ndarray, stride: int):
    """A join that groups each tile's components by the true instance most of their pixels belong to (a
    component on no spacer alone); `instances` N×H×W, the tiles in the order `ev.evaluate` decodes them."""
    tile = iter(range(len(instances)))

    def join(_classes, _prob, comps):
        inst = instances[next(tile)]
        groups: dict = {}
        for k, (rr, cc) in enumerate(comps):
            ids = np.concatenate([inst[rr * stride + a, cc * stride + b] for a in range(stride) for b in range(stride)])
            ids = ids[ids > 0]
            groups.setdefault(int(np.bincount(ids).argmax()) if len(ids) else -1 - k, []).append(k)
        return list(groups.values())

    return join


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("test", type=Path)
    ap.add_argument("--stride", type=int, default=2, choices=(1, 2))
    ap.add_argument("--decoding", default="onboard", choices=("onboard", "merge-all", "link", "oracle"))
    ap.add_argument("--model", help="an ONNX model instead of the ground truth (its own stride)")
    args = ap.parse_args()
    test = load_npz(args.test)
    if args.model:
        logits = ev.run_logits(ev.session(args.model), test["images"])
        stride = test["images"].shape[1] // logits.shape[2]
    else:
        stride = args.stride
        logits = np.log(soft_targets(test["classes"], stride) + 1e-3).astype(np.float32)
    ev.session = lambda *a, **k: None
    ev.run_logits = lambda _sess, _images, batch=8: logits
    filter_cells, masks = 8, "bilinear"
    if stride == 1:
        # The same pixels as at stride 2: 8 cells = 32 px, merge gaps up to 8 px, components of >= 8 px.
        ev.STRIDE, ev.MERGE_MAX_GAP, filter_cells, masks = 1, 2 * ev.MERGE_MAX_GAP, 32, "cells"
        base = ev.detections

        def detections(classes, prob, fmc, frp, min_cells=8, image=None, filter_min_cells_confirmed=4):
            return base(classes, prob, fmc, frp, min_cells, image, filter_min_cells_confirmed)

        ev.detections = detections
    if args.decoding != "onboard":
        joins = {"merge-all": merge_all, "link": link}
        ev.detections = with_groups(joins.get(args.decoding) or oracle(test["instances"], stride))
    with contextlib.redirect_stdout(io.StringIO()):
        m, _ = ev.evaluate(args.model or "ground truth", test, filter_min_cells=filter_cells, masks=masks)
    src = args.model or "ground-truth fractions"
    print(f"{src}, stride {stride}, decoding {args.decoding}: "
          + ", ".join(f"{k} {m[k]:.3f}" for k in KEYS))


if __name__ == "__main__":
    main()
