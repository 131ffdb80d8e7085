"""Datasets: generation with the sim, caching as npz, training targets.

The one renderer of the project is the sim's: `sagscope-sim dataset --out DIR --count N --tile T
--seed S --split train|test` writes PNG tiles, class-mask PNGs (0 bg, 1 conductor, 2 spacer) and a
COCO instance JSON (RLE) with `centre_px` (projected spacer centre, pixel-index convention: pixel
centres at integers), `visibility` and `depth_m` per annotation. `load_sim_dir` converts it to
`DIR/{train,test}.npz`: `images` N×H×W×3 u8, `classes` N×H×W u8, `instances` N×H×W u16,
`centres` M×4 float [tile, x_px, y_px, instance], `visibility` M float (aligned with `centres`).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
from PIL import Image



def sim_binary(repo: Path) -> Path:
    """The release sim binary; built with cargo when missing."""
    p = repo / "target/release/sagscope-sim"
    if not p.exists():
        subprocess.run(["nice", "-n", "10", "cargo", "build", "--release", "-p", "sagscope-sim"],
                       cwd=repo, check=True)
    return p


def sim_dataset_cmd(sim: Path, out: Path, count: int, tile: int, seed: int, split: str,
                    textures: Path | None = None) -> list[str]:
    cmd = [str(sim), "dataset", "--out", str(out), "--count", str(count), "--tile", str(tile),
           "--seed", str(seed), "--split", split]
    return cmd + (["--textures", str(textures)] if textures is not None else [])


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
    images, classes, instances, centres, visibility = [], [], [], [], []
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
            # Every spacer is kept; its visibility decides whether it counts for recall and
            # centroid error (a spacer cut by the tile border is whole in the overlapping tile).
            centres.append((i, float(cx), float(cy), k))
            visibility.append(float(a.get("visibility", 1.0)))
        images.append(img)
        classes.append(cls.astype(np.uint8))
        instances.append(inst)
    return dict(
        images=np.stack(images),
        classes=np.stack(classes),
        instances=np.stack(instances),
        centres=np.array(centres, np.float64).reshape(-1, 4),
        visibility=np.array(visibility, np.float64),
    )


def build_datasets(out: Path, repo: Path, n_train: int, n_test: int, tile: int,
                   seed_train: int, seed_test: int, textures: Path | None = None) -> str:
    """Renders both splits with the sim (in parallel) and writes `out/{train,test}.npz`;
    returns a one-line description of the data. `textures` (a `training/textures.py` directory)
    adds photo-textured land cover to the training split only: the held-out split keeps its own
    procedural covers, never seen in training."""
    out.mkdir(parents=True, exist_ok=True)
    sim = sim_binary(repo)
    splits = (("train", n_train, seed_train), ("test", n_test, seed_test))
    procs = []
    for split, n, seed in splits:
        d = out / f"sim_{split}"
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
        tex = textures if split == "train" else None
        procs.append(subprocess.Popen(sim_dataset_cmd(sim, d, n, tile, seed, split, tex)))
    for p in procs:
        if p.wait() != 0:
            raise RuntimeError(f"sagscope-sim dataset failed: {p.args}")
    for split, _, _ in splits:
        np.savez(out / f"{split}.npz", **load_sim_dir(out / f"sim_{split}"))
    return "sim, photo textures in train" if textures is not None else "sim"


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
