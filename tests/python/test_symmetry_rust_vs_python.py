"""The onboard centre refinement (Rust, `firmware/src/spacers/symmetry.rs`, through the
`symmetry_refine` example) against its Python mirror (`training/sagseg/evaluate.py`,
`refine_centroid`, which the held-out metrics of `models/README.md` use), on rendered frames:
`models/fixtures/frame00.png`, a mosaic of held-out sim tiles (test seeds, land covers never
trained on). From every spacer of `frame00.truth.json`, started 0–7 px off with mask extents of
8–72 px, and from points with no spacer (background, conductors, tile seams, the frame's edges),
both must take the same decision (a centre, or keep the start) and, where they find one, the
same centre within 1e-3 px; and from starts within 3 px the refined centre must be closer to the
true one than the start (median), so that the comparison is not of two functions that do nothing.

Needs: numpy, pillow, onnxruntime and pycocotools (imported by the evaluation module).
"""

import json
import pathlib
import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("pycocotools")
from PIL import Image  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "training"))
from sagseg.evaluate import refine_centroid  # noqa: E402

FIXTURES = ROOT / "models" / "fixtures"


def starts():
    """(x, y, extent, truth or None) of every start, seeded."""
    spec = json.loads((FIXTURES / "frame00.truth.json").read_text())
    rng = np.random.default_rng(20261218)
    out = []
    for s in spec["spacers"]:
        tx, ty = s["x_px"], s["y_px"]
        for _ in range(6):
            r, a = rng.uniform(0.0, 7.0), rng.uniform(0.0, 2 * np.pi)
            out.append((tx + r * np.cos(a), ty + r * np.sin(a), float(rng.choice([8, 14, 20, 30, 44, 72])), (tx, ty)))
    w, h = spec["width_px"], spec["height_px"]
    for _ in range(120):
        out.append((rng.uniform(-5, w + 5), rng.uniform(-5, h + 5), float(rng.choice([8, 20, 44])), None))
    return out


def run_rust(binary, frame, pts):
    text = "".join(f"{x:.6f} {y:.6f} {e:.1f}\n" for x, y, e, _ in pts)
    res = subprocess.run([str(binary), str(frame)], input=text, capture_output=True, text=True, check=True)
    lines = res.stdout.splitlines()
    assert len(lines) == len(pts), res.stderr
    return [None if ln == "none" else tuple(float(v) for v in ln.split()) for ln in lines]


def test_rust_and_python_find_the_same_centres(symmetry_refine_bin):
    frame = FIXTURES / "frame00.png"
    image = np.asarray(Image.open(frame).convert("RGB"))
    pts = starts()
    rust = run_rust(symmetry_refine_bin, frame, pts)
    n_found, gains = 0, []
    for (x, y, e, truth), r in zip(pts, rust):
        # Parsed back from the 6 decimals the Rust side was given.
        x, y = float(f"{x:.6f}"), float(f"{y:.6f}")
        p = refine_centroid(image, x, y, e)
        assert (p is None) == (r is None), (x, y, e, p, r)
        if p is None:
            continue
        n_found += 1
        assert np.hypot(p[0] - r[0], p[1] - r[1]) < 1e-3, (x, y, e, p, r)
        if truth is not None and np.hypot(x - truth[0], y - truth[1]) <= 3.0:
            gains.append(np.hypot(x - truth[0], y - truth[1]) - np.hypot(p[0] - truth[0], p[1] - truth[1]))
    # Neither refines everything nor nothing (measured: 79 of 198 since session 14's bound on the move, which
    # keeps the start where it is further than max(4 px, 0.3 × extent) from the centre found; 115 before), and
    # the refining moves towards the truth.
    print(f"{n_found} of {len(pts)} refined; median gain {np.median(gains):.2f} px over {len(gains)}")
    assert n_found >= 0.3 * len(pts), n_found
    assert n_found <= 0.9 * len(pts), n_found
    assert len(gains) >= 20 and np.median(gains) > 0.5, (len(gains), np.median(gains) if gains else None)
