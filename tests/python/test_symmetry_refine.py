"""The evaluation's mirror of the onboard centre refinement (`training/sagseg/evaluate.py`,
`refine_centroid`, as `firmware/src/spacers/symmetry.rs`) on the scene of the firmware's unit test
(`finds_the_centre_of_a_symmetric_spacer_from_a_biased_start`, `segment::synth::spacer_scene`): a tilted bar with two conductors on a
background gradient, centred at sub-pixel points, found from starts 0.5–5 px off within 0.15 px; and
no centre where there is none (the firmware's `keeps_the_centroid_where_there_is_no_clear_centre`).

Needs: numpy, onnxruntime and pycocotools (imported by the evaluation module).
"""

import pathlib
import sys

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("pycocotools")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "training"))
from sagseg.evaluate import refine_centroid  # noqa: E402


def scene(cx, cy, w=96, h=80):
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    cover = np.zeros((h, w))
    for sy in range(4):
        for sx in range(4):
            px = xs + (sx + 0.5) / 4 - 0.5 - cx
            py = ys + (sy + 0.5) / 4 - 0.5 - cy
            a = np.arctan2(0.3, 0.9)
            u, t = np.cos(a) * px + np.sin(a) * py, -np.sin(a) * px + np.cos(a) * py
            bar = (np.abs(u) < 2.0) & (np.abs(t) < 9.0)
            cond = ((np.abs(t - 6.0) < 1.0) | (np.abs(t + 6.0) < 1.0)) & (np.abs(u) < 30.0)
            cover += (bar | cond) / 16.0
    bg = 90.0 + 0.6 * xs + 0.2 * ys
    val = bg * (1 - cover) + 20.0 * cover
    return np.stack([val, val * 0.9, val * 0.8], axis=2).astype(np.uint8)


@pytest.mark.parametrize("cx,cy", [(47.3, 39.6), (46.0, 40.0), (48.75, 38.2)])
def test_finds_the_symmetry_centre(cx, cy):
    img = scene(cx, cy)
    for sx, sy in [(cx + 3.2, cy - 2.1), (cx - 4.6, cy + 1.4), (cx + 0.4, cy + 0.3)]:
        rx, ry = refine_centroid(img, sx, sy, 18.0)
        assert np.hypot(rx - cx, ry - cy) < 0.15, (cx, cy, sx, sy, rx, ry)


def test_no_centre_where_there_is_none():
    img = scene(47.3, 39.6)
    assert refine_centroid(img, 47.3 - 4.0, 39.6 + 13.0, 18.0) is None  # beyond the search square
    # A start 6.4 px off: further than extent 18 lets the centre move (0.3 × 18 = 5.4 px), as onboard; with
    # a larger extent the same start finds the centre.
    assert refine_centroid(img, 47.3 - 6.0, 39.6 + 2.2, 18.0) is None
    rx, ry = refine_centroid(img, 47.3 - 6.0, 39.6 + 2.2, 24.0)
    assert np.hypot(rx - 47.3, ry - 39.6) < 0.3, (rx, ry)
    assert refine_centroid(img, 5.0, 5.0, 18.0) is None  # no disc fits
    assert refine_centroid(img, -3.0, 40.0, 18.0) is None
    assert refine_centroid(img, float("nan"), 40.0, 18.0) is None
    flat = np.full((80, 96, 3), 100, np.uint8)
    assert refine_centroid(flat, 47.0, 40.0, 18.0) is None
