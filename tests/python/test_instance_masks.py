"""The evaluation's full-resolution instance masks (`training/sagseg/evaluate.py`): `upsample_logits`
against OpenCV's bilinear resize (half-pixel centres, edges replicated: the same convention), and
`instance_mask`'s three cases (2×2 cells; the spacer pixels within one cell of the detection's
cells; the cells where no upsampled pixel is spacer), and `spacer_pixels`' class offset.

Needs: numpy, onnxruntime, pycocotools (imported by the evaluation module) and opencv-python-headless.
"""

import pathlib
import sys

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("pycocotools")
cv2 = pytest.importorskip("cv2")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "training"))
from sagseg.evaluate import instance_mask, spacer_pixels, upsample_logits  # noqa: E402


def test_upsampled_logits_are_opencvs_bilinear_resize():
    rng = np.random.default_rng(7)
    logits = rng.normal(0, 3, (3, 11, 17)).astype(np.float32)
    ours = upsample_logits(logits)
    assert ours.shape == (3, 22, 34)
    for c in range(3):
        ref = cv2.resize(logits[c], (34, 22), interpolation=cv2.INTER_LINEAR)
        np.testing.assert_allclose(ours[c], ref, atol=1e-5)


def test_a_linear_field_is_reproduced_at_the_pixel_centres():
    # Cell r's centre is pixel 2r + 0.5; inside the grid a linear field stays linear.
    logits = np.broadcast_to(np.arange(8, dtype=np.float64)[None, :, None], (3, 8, 5)).copy()
    up = upsample_logits(logits)[0, :, 0]
    y = np.arange(16)
    np.testing.assert_allclose(up[1:-1], ((y + 0.5) / 2 - 0.5)[1:-1])
    assert up[0] == 0 and up[-1] == 7


def test_instance_masks_follow_the_logits_within_one_cell_of_the_detection():
    d = dict(rr=np.array([2, 2, 3]), cc=np.array([3, 4, 3]))
    cells = instance_mask(d, (12, 16), None)
    assert cells.sum() == 12 and cells[4:6, 6:10].all() and cells[6:8, 6:8].all()
    everywhere = instance_mask(d, (12, 16), np.ones((12, 16), bool))
    # The cells grown by one cell: rows 1..4, columns 2..5 at stride 2, less the corner cell (4, 5).
    grown = np.zeros((6, 8), np.uint8)
    grown[1:5, 2:6] = 1
    grown[4, 5] = 0
    np.testing.assert_array_equal(everywhere, np.kron(grown, np.ones((2, 2), np.uint8)))
    elsewhere = np.zeros((12, 16), bool)
    elsewhere[:, 14:] = True
    np.testing.assert_array_equal(instance_mask(d, (12, 16), elsewhere), cells)
    thin = np.zeros((12, 16), bool)
    thin[5, 5:9] = True
    np.testing.assert_array_equal(instance_mask(d, (12, 16), thin), thin.astype(np.uint8))


def test_the_class_offset_moves_the_spacer_boundary():
    # A spacer cell that wins by log 2 over background: spacer everywhere near it without an offset; with
    # −log 3 on the spacer class (a class weight of 3 taken out) background wins wherever the interpolated
    # margin is below log 3, i.e. everywhere here.
    logits = np.zeros((3, 4, 4), np.float32)
    logits[1] = -5.0
    logits[2, 1:3, 1:3] = np.log(2.0)
    plain = spacer_pixels(logits)
    assert plain[2:6, 2:6].all() and not plain[0, 0]
    np.testing.assert_array_equal(plain, upsample_logits(logits).argmax(axis=0) == 2)
    assert not spacer_pixels(logits, [0.0, 0.0, -np.log(3.0)]).any()
    # The offset is per class: raising the background by the same amount does the same.
    np.testing.assert_array_equal(spacer_pixels(logits, [np.log(3.0), 0.0, 0.0]),
                                  spacer_pixels(logits, [0.0, 0.0, -np.log(3.0)]))
