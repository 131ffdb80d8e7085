"""The evaluation's mirror of the onboard fragment merge (`training/sagseg/evaluate.py`,
`merge_groups`, as `firmware/src/spacers/components.rs` `merge_fragments`) on the grids of the firmware's unit test
`fragments_of_a_large_mask_merge_and_small_masks_stay_apart`: the same groups, case by case (the
rounding of the gap, half away from zero, included).

Needs: numpy, onnxruntime and pycocotools (imported by the evaluation module).
"""

import pathlib
import sys

import numpy as np
import pytest

pytest.importorskip("onnxruntime")
pytest.importorskip("pycocotools")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "training"))
from sagseg.evaluate import components, merge_groups  # noqa: E402


def groups(rows, share=0.1, max_gap=4):
    """Groups of component indices; `components` numbers them in raster order of their first cell,
    as the firmware's labeller does."""
    mask = np.array([[c == "#" for c in r] for r in rows])
    return sorted(merge_groups(components(mask), share, max_gap))


def test_the_firmware_unit_test_grids_give_the_same_groups():
    assert groups([
        "####################........##",
        "........................##....",
        "####################..........",
    ]) == [[0, 3], [1], [2]]
    assert groups(["#" * 20, "." * 20, "." * 20, "." * 20, "#" * 20]) == [[0], [1]]
    long, blank = "#" * 40, "." * 40
    assert groups([long, blank, blank, blank, blank, long]) == [[0, 1]]
    assert groups([long, blank, blank, blank, blank, blank, long], share=1.0) == [[0], [1]]
    bars = ["##########.##########.##########"]
    assert groups(bars, share=0.0) == [[0], [1], [2]]
    assert groups(bars) == [[0, 1, 2]]


def test_gap_rounds_half_away_from_zero():
    # Extent 5 cells × 0.1 = 0.5 → gap 1 (Rust's f64::round), so one background cell is bridged.
    assert groups(["#####.#####"]) == [[0, 1]]
    assert groups(["####..####"]) == [[0], [1]]
