"""Datasets: generation (sim or built-in renderer), caching as npz shards, training targets.

Two sources, one on-disk format (`DIR/{train,test}.npz` with `images` N×H×W×3 u8, `classes`
N×H×W u8, `instances` N×H×W u16, `centres` M×4 float [tile, x_px, y_px, instance]):

* `sim`: `sagscope-sim dataset --out DIR --count N --tile T --seed S --split train|test`
  (PNG images, class-mask PNGs and a COCO instance JSON), converted by `load_sim_dir`;
* `builtin`: the procedural renderer in `render.py` (same geometry and label definitions).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
from PIL import Image

from .render import render_tile


def render_split(count: int, tile: int, seed: int, split: str) -> dict:
    rng = np.random.default_rng(seed)
    images, classes, instances, centres = [], [], [], []
    for i in range(count):
        t = render_tile(rng, tile, split)
        images.append(t.image)
        classes.append(t.classes)
        instances.append(t.instances)
        centres.extend([(i, x, y, k) for (x, y, k) in t.centres_px])
    return dict(
        images=np.stack(images),
        classes=np.stack(classes),
        instances=np.stack(instances),
        centres=np.array(centres, np.float64).reshape(-1, 4),
    )


def sim_binary(repo: Path) -> Path | None:
    for p in (repo / "target/release/sagscope-sim", repo / "target/debug/sagscope-sim"):
        if p.exists():
            return p
    return shutil.which("sagscope-sim") and Path(shutil.which("sagscope-sim"))


def run_sim_dataset(sim: Path, out: Path, count: int, tile: int, seed: int, split: str) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    cmd = [str(sim), "dataset", "--out", str(out), "--count", str(count), "--tile", str(tile),
           "--seed", str(seed), "--split", split]
    subprocess.run(cmd, check=True)
    return load_sim_dir(out)


def _find_coco(d: Path) -> Path:
    cands = sorted(d.rglob("*.json"))
    for c in cands:
        try:
            j = json.loads(c.read_text())
        except (ValueError, OSError):
            continue
        if isinstance(j, dict) and "images" in j and "annotations" in j:
            return c
    raise FileNotFoundError(f"no COCO json under {d}")


def load_sim_dir(d: Path) -> dict:
    """Reads a `sagscope-sim dataset` directory: COCO json + images + class-mask PNGs."""
    from pycocotools import mask as mask_util

    coco_path = _find_coco(d)
    coco = json.loads(coco_path.read_text())
    root = coco_path.parent
    images, classes, instances, centres = [], [], [], []
    anns_by_img: dict = {}
    for a in coco["annotations"]:
        anns_by_img.setdefault(a["image_id"], []).append(a)
    for i, im in enumerate(coco["images"]):
        img = np.asarray(Image.open(root / im["file_name"]).convert("RGB"))
        h, w = img.shape[:2]
        mask_name = im.get("mask_file") or im.get("class_mask") or im.get("mask_file_name")
        if mask_name is None:
            stem = Path(im["file_name"])
            for cand in (stem.parent.parent / "masks" / stem.name, stem.with_name(stem.stem + "_mask.png")):
                if (root / cand).exists():
                    mask_name = str(cand)
                    break
        cls = np.asarray(Image.open(root / mask_name)) if mask_name else np.zeros((h, w), np.uint8)
        if cls.ndim == 3:
            cls = cls[..., 0]
        inst = np.zeros((h, w), np.uint16)
        for k, a in enumerate(anns_by_img.get(im["id"], []), start=1):
            seg = a["segmentation"]
            if isinstance(seg, list):
                rles = mask_util.frPyObjects(seg, h, w)
                m = mask_util.decode(mask_util.merge(rles)).astype(bool)
            else:
                if isinstance(seg.get("counts"), list):
                    seg = mask_util.frPyObjects(seg, h, w)
                m = mask_util.decode(seg).astype(bool)
            inst[m & (inst == 0)] = k
            if "centre_px" in a or "center_px" in a:
                cx, cy = a.get("centre_px", a.get("center_px"))[:2]
            else:
                ys, xs = np.nonzero(inst == k)
                if len(xs) == 0:
                    continue
                cx, cy = xs.mean(), ys.mean()
            # Spacers mostly outside the tile or occluded count for AP (their masks are in
            # `instances`) but not for recall / centroid error.
            if float(a.get("visibility", 1.0)) >= 0.5:
                centres.append((i, float(cx), float(cy), k))
        images.append(img)
        classes.append(cls.astype(np.uint8))
        instances.append(inst)
    return dict(
        images=np.stack(images),
        classes=np.stack(classes),
        instances=np.stack(instances),
        centres=np.array(centres, np.float64).reshape(-1, 4),
    )


def build_datasets(out: Path, repo: Path, source: str, n_train: int, n_test: int, tile: int,
                   seed_train: int, seed_test: int) -> str:
    """Creates `out/train.npz` and `out/test.npz`; returns the source actually used."""
    out.mkdir(parents=True, exist_ok=True)
    used = source
    sim = sim_binary(repo) if source in ("sim", "auto") else None
    splits = (("train", n_train, seed_train), ("test", n_test, seed_test))
    if sim is not None:
        try:
            for split, n, seed in splits:
                d = run_sim_dataset(sim, out / f"sim_{split}", n, tile, seed, split)
                np.savez_compressed(out / f"{split}.npz", **d)
            return "sim"
        except (subprocess.CalledProcessError, FileNotFoundError, KeyError, ValueError) as e:
            if source == "sim":
                raise
            print(f"sim dataset failed ({e}); using the built-in renderer")
    if source == "sim":
        raise RuntimeError("sagscope-sim binary not found (cargo build --release -p sagscope-sim)")
    used = "builtin"
    for split, n, seed in splits:
        d = render_split(n, tile, seed, split)
        np.savez_compressed(out / f"{split}.npz", **d)
    return used


def load_npz(path: Path) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def soft_targets(classes: np.ndarray, stride: int = 2) -> np.ndarray:
    """N×H×W class masks → N×3×(H/s)×(W/s) class area fractions per output cell."""
    n, h, w = classes.shape
    one_hot = np.stack([(classes == c) for c in range(3)], axis=1).astype(np.float32)
    return one_hot.reshape(n, 3, h // stride, stride, w // stride, stride).mean(axis=(3, 5))


def cell_labels(classes: np.ndarray, stride: int = 2) -> np.ndarray:
    """Hard cell labels for metrics: spacer if ≥ half the cell is spacer, else conductor if
    ≥ a quarter is conductor, else background."""
    t = soft_targets(classes, stride)
    lab = np.zeros(t.shape[:1] + t.shape[2:], np.uint8)
    lab[t[:, 1] >= 0.25] = 1
    lab[t[:, 2] >= 0.5] = 2
    return lab


def cpu_count() -> int:
    return max(1, min(2, os.cpu_count() or 1))
