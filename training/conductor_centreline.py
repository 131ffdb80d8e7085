#!/usr/bin/env python3
"""How well the segmenter's conductor class locates a conductor across its width: the per-sample σ
that observing the conductors as image curves would have (`training/curve_observability.py` assumes
one; docs/accuracy.md, session 20).

On held-out tiles: every column (and row) crossing of a ground-truth conductor run 1–4 px wide, with no
other conductor or spacer pixel within `--window` px of it along that column, is one sample. The
ground-truth centre is the run's middle (a 1-px run's true centre lies anywhere in its pixel: RMS
0.29 px of quantization is in every number below); the measured centre is the mean position of the
pixels weighed by max(P(conductor) − `--floor`, 0), P from the logits upsampled bilinearly to full
resolution (`evaluate.upsample_logits`). The error is taken perpendicular to the line (the slope from
the neighbouring columns' runs). A sample is "seen" when its weight sum reaches 0.5 pixel.

    training/.venv/bin/python training/conductor_centreline.py models/spacer-seg-fp32.onnx DATA/test.npz
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from sagseg.evaluate import run_logits, session, upsample_logits  # noqa: E402

CONDUCTOR, SPACER = 1, 2


def runs(col: np.ndarray):
    """(start, end) inclusive of the True runs of a 1-D mask."""
    d = np.diff(np.concatenate([[0], col.astype(np.int8), [0]]))
    return list(zip(np.nonzero(d == 1)[0], np.nonzero(d == -1)[0] - 1))


def samples(classes: np.ndarray, prob: np.ndarray, window: int, floor: float, max_width: int):
    """(perpendicular error px, gt width px, seen) for the column crossings of one tile; rows are the
    columns of the transposed tile."""
    out = []
    cond = classes == CONDUCTOR
    other = classes != 0
    h, w = classes.shape
    centres = {}
    for x in range(w):
        for a, b in runs(cond[:, x]):
            centres.setdefault(x, []).append((a, b))
    for x, rs in centres.items():
        for a, b in rs:
            width = b - a + 1
            if width > max_width or a - window < 0 or b + window >= h:
                continue
            lo, hi = a - window, b + window
            nearby = other[lo : hi + 1, x].copy()
            nearby[a - lo : b - lo + 1] = False
            if nearby.any():
                continue
            gt = 0.5 * (a + b)
            # slope from the neighbouring columns' runs that touch this one's rows ± 2 px
            slopes = []
            for dx in (-1, 1):
                for a2, b2 in centres.get(x + dx, []):
                    if a2 <= b + 2 and b2 >= a - 2:
                        slopes.append((0.5 * (a2 + b2) - gt) * dx)
            if not slopes:
                continue
            cos = 1.0 / np.sqrt(1.0 + np.mean(slopes) ** 2)
            wgt = np.clip(prob[lo : hi + 1, x] - floor, 0.0, None)
            seen = wgt.sum() >= 0.5
            est = (wgt * np.arange(lo, hi + 1)).sum() / wgt.sum() if wgt.sum() > 0 else np.nan
            out.append(((est - gt) * cos, width, seen))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("model", type=Path)
    ap.add_argument("test", type=Path)
    ap.add_argument("--tiles", type=int, default=300)
    ap.add_argument("--window", type=int, default=5)
    ap.add_argument("--floor", type=float, default=0.2)
    ap.add_argument("--max-width", type=int, default=4)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()

    with np.load(args.test) as z:
        images, classes = z["images"][: args.tiles], z["classes"][: args.tiles]
    logits = run_logits(session(str(args.model), args.threads), images)
    rows = []
    for lg, cl in zip(logits, classes):
        full = upsample_logits(lg)
        e = np.exp(full - full.max(axis=0, keepdims=True))
        p = e[CONDUCTOR] / e.sum(axis=0)
        rows += samples(cl, p, args.window, args.floor, args.max_width)
        rows += samples(cl.T, p.T, args.window, args.floor, args.max_width)
    err = np.array([r[0] for r in rows])
    width = np.array([r[1] for r in rows])
    seen = np.array([r[2] for r in rows])
    print(f"{args.model.name}, {len(images)} tiles, {len(rows)} isolated crossings of conductor runs "
          f"1–{args.max_width} px wide (columns and rows)")
    print("| gt width | samples | seen | median \\|err\\| px | MAD σ px | RMS px (seen, \\|err\\| < 3 px) | beyond 3 px |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for label, sel in [("1 px", width == 1), ("2 px", width == 2), ("3–4 px", width >= 3), ("all", width > 0)]:
        s = sel & seen
        e = err[s]
        inl = np.abs(e) < 3
        mad = 1.4826 * np.median(np.abs(e - np.median(e))) if len(e) else np.nan
        print(f"| {label} | {sel.sum()} | {s.sum() / max(sel.sum(), 1):.1%} | {np.median(np.abs(e)):.3f} | "
              f"{mad:.3f} | {np.sqrt(np.mean(e[inl] ** 2)):.3f} | {1 - inl.mean():.1%} |")


if __name__ == "__main__":
    main()
