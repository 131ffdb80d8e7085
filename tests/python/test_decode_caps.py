"""`training/decode_caps.py`'s groupings on a hand-made spacer map: a spacer in two pieces one background
cell apart (as the renderer's clamps and arms are) and a small far spacer.

* `merge_all` joins the pieces (the size-aware merge's gap, unconfirmed) and leaves the far one alone;
* `link` joins them only through cells with P(spacer) >= 0.2;
* `oracle` joins the components of one true instance, whatever the gap, and nothing else;
* the ground-truth logits of that map, decoded as onboard, give the two pieces as two detections and
  merge-all one: the fragments that cap a perfect segmenter's AP50 (models/notes.md, session 23).

Needs: numpy, onnxruntime, pycocotools (imported by the evaluation module).
"""

import pathlib
import sys

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("pycocotools")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "training"))
import decode_caps  # noqa: E402
from sagseg import evaluate as ev  # noqa: E402


def spacer_map():
    """32×32 cells: a 12-cell-wide spacer split by one empty column, a 2×2 spacer far away."""
    classes = np.zeros((32, 32), np.uint8)
    classes[10:14, 4:10] = 2
    classes[10:14, 11:16] = 2
    classes[26:28, 26:28] = 2
    prob = np.where(classes == 2, 230, 5).astype(np.uint8)
    return classes, prob


def sorted_groups(groups):
    return sorted(sorted(int(k) for k in g) for g in groups)


def test_merge_all_joins_the_pieces_and_not_the_far_spacer():
    classes, prob = spacer_map()
    comps = ev.components(classes == 2)
    assert len(comps) == 3
    groups = sorted_groups(decode_caps.merge_all(classes, prob, comps))
    assert len(groups) == 2 and sorted(len(g) for g in groups) == [1, 2]


def test_link_joins_only_through_likely_spacer_cells():
    classes, prob = spacer_map()
    comps = ev.components(classes == 2)
    assert len(decode_caps.link(classes, prob, comps)) == 3
    prob[10:14, 10] = 80  # the gap column at P ≈ 0.31
    groups = decode_caps.link(classes, prob, comps)
    assert sorted(len(g) for g in groups) == [1, 2]


def test_the_onboard_decoding_keeps_the_pieces_apart_and_merge_all_does_not():
    classes, prob = spacer_map()
    image = np.full((64, 64, 3), 90, np.uint8)  # flat: the symmetry refinement confirms nothing
    base = ev.detections(classes, prob, 0, 48.0, image=image)
    assert len(base) == 3
    merged = decode_caps.with_groups(decode_caps.merge_all)(classes, prob, 0, 48.0, image=image)
    assert len(merged) == 2
    big = max(merged, key=lambda d: len(d["rr"]))
    assert len(big["rr"]) == int((classes[:20] == 2).sum())


def test_oracle_groups_by_the_true_instance():
    """The pieces of one true spacer join, whatever the gap; the far spacer and a false component (on no
    true spacer) stay alone."""
    classes, prob = spacer_map()
    classes[0:2, 0:2] = 2  # a false component on no spacer
    instances = np.zeros((1, 64, 64), np.uint16)
    instances[0, 20:28, 8:32] = 1  # the split spacer (pixels of both pieces)
    instances[0, 52:56, 52:56] = 2  # the far one
    comps = ev.components(classes == 2)
    assert len(comps) == 4
    groups = sorted_groups(decode_caps.oracle(instances, 2)(classes, prob, comps))
    assert sorted(len(g) for g in groups) == [1, 1, 2]
    pieces = [k for k, (rr, cc) in enumerate(comps) if rr.min() == 10]
    assert sorted(pieces) in groups
