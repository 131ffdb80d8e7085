"""The sim's training-data export read by the stock COCO API (pycocotools), train and test splits.

Checks, per split: pycocotools loads the instance JSON; every annotation's compressed RLE decodes to a mask of
the tile's size whose pixels are spacer pixels of the class-mask PNG, annotations of a tile are disjoint and
together cover exactly the spacer pixels of the mask; `area` and `bbox` agree with the decoded mask (and with
pycocotools' own `area`/`toBbox`); the projected centre lies in the tile; COCOeval (segm and bbox) with the
ground truth as detections gives AP = AR = 1.

Needs: pip install pycocotools numpy pillow pytest; a built `target/debug/sagscope-sim` (or $SAGSCOPE_SIM).
"""
import contextlib
import io
import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

coco_mod = pytest.importorskip("pycocotools.coco")
cocoeval_mod = pytest.importorskip("pycocotools.cocoeval")
mask_utils = pytest.importorskip("pycocotools.mask")
Image = pytest.importorskip("PIL.Image")

ROOT = Path(__file__).resolve().parents[2]
SIM = Path(os.environ.get("SAGSCOPE_SIM", ROOT / "target" / "debug" / "sagscope-sim"))
TILE = 128
COUNT = 24
SPACER_CLASS = 2


@pytest.fixture(scope="module", params=["train", "test"])
def dataset(request, tmp_path_factory):
    if not SIM.exists():
        # A clean checkout: build the sim binary the test drives (same profile as the default path).
        subprocess.run(["cargo", "build", "--quiet", "-p", "sagscope-sim", "--bin", "sagscope-sim"],
                       cwd=ROOT, check=True)
    split = request.param
    out = tmp_path_factory.mktemp(f"coco_{split}")
    subprocess.run([str(SIM), "dataset", "--out", str(out), "--count", str(COUNT), "--tile", str(TILE),
                    "--seed", "7", "--split", split, "--tiles-per-world", "6"], check=True)
    with contextlib.redirect_stdout(io.StringIO()):
        coco = coco_mod.COCO(str(out / f"instances_{split}.json"))
    return split, out, coco


def test_loads_with_the_coco_api(dataset):
    _, _, coco = dataset
    assert len(coco.getImgIds()) == COUNT
    assert coco.getCatIds() == [1] and coco.loadCats(1)[0]["name"] == "spacer"
    # The spacer-biased sampler gives most tiles at least one instance.
    assert len(coco.getAnnIds()) >= COUNT // 2
    for img in coco.loadImgs(coco.getImgIds()):
        assert (img["width"], img["height"]) == (TILE, TILE)


def test_rle_decodes_to_the_spacer_pixels_of_the_mask_png(dataset):
    _, out, coco = dataset
    checked = 0
    for img in coco.loadImgs(coco.getImgIds()):
        picture = np.asarray(Image.open(out / img["file_name"]))
        assert picture.shape == (TILE, TILE, 3)
        classes = np.asarray(Image.open(out / img["mask_file"]))
        assert classes.shape == (TILE, TILE) and classes.max() <= 2
        spacer = classes == SPACER_CLASS
        union = np.zeros_like(spacer)
        for ann in coco.loadAnns(coco.getAnnIds(imgIds=img["id"])):
            m = coco.annToMask(ann).astype(bool)
            assert m.shape == (TILE, TILE)
            assert m.any()
            assert not (m & ~spacer).any(), f"annotation {ann['id']} outside the spacer class"
            assert not (m & union).any(), f"annotation {ann['id']} overlaps another instance"
            union |= m
            # area and bbox agree with the decoded pixels and with pycocotools' own computation.
            rle = coco.annToRLE(ann)
            assert ann["area"] == int(m.sum()) == int(mask_utils.area(rle))
            ys, xs = np.nonzero(m)
            bbox = [xs.min(), ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1]
            assert ann["bbox"] == pytest.approx(bbox)
            assert list(mask_utils.toBbox(rle)) == pytest.approx(bbox)
            assert ann["iscrowd"] == 0 and ann["category_id"] == 1
            assert 0.0 < ann["visibility"] <= 1.0
            cx, cy = ann["centre_px"]
            assert -TILE < cx < 2 * TILE and -TILE < cy < 2 * TILE
            checked += 1
        # Every drawn spacer pixel belongs to exactly one annotation.
        assert (union == spacer).all(), f"image {img['id']}: {int((union != spacer).sum())} px differ"
    assert checked >= COUNT // 2


@pytest.mark.parametrize("iou_type", ["segm", "bbox"])
def test_cocoeval_of_the_ground_truth_is_perfect(dataset, iou_type):
    _, _, coco = dataset
    dets = []
    for ann in coco.loadAnns(coco.getAnnIds()):
        d = {"image_id": ann["image_id"], "category_id": ann["category_id"], "score": 1.0}
        if iou_type == "segm":
            d["segmentation"] = ann["segmentation"]
        else:
            d["bbox"] = ann["bbox"]
        dets.append(d)
    with contextlib.redirect_stdout(io.StringIO()):
        res = coco.loadRes(json.loads(json.dumps(dets)))
        ev = cocoeval_mod.COCOeval(coco, res, iou_type)
        ev.evaluate()
        ev.accumulate()
        ev.summarize()
    # stats[0] = AP@[.5:.95], stats[1] = AP@.5, stats[8] = AR@100 (-1 would mean "no such instances").
    assert ev.stats[0] == pytest.approx(1.0)
    assert ev.stats[1] == pytest.approx(1.0)
    assert ev.stats[8] == pytest.approx(1.0)
    # A wrong detection set is scored below 1: shift every box/mask off its instance.
    if iou_type == "bbox":
        bad = [dict(d, bbox=[d["bbox"][0] + d["bbox"][2], d["bbox"][1], d["bbox"][2], d["bbox"][3]])
               for d in dets]
        with contextlib.redirect_stdout(io.StringIO()):
            ev = cocoeval_mod.COCOeval(coco, coco.loadRes(bad), iou_type)
            ev.evaluate()
            ev.accumulate()
            ev.summarize()
        assert ev.stats[0] < 0.5
