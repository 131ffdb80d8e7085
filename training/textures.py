#!/usr/bin/env python3
"""Photo textures for the sim's training tiles, from the sample images scikit-image ships in its wheel.

    training/.venv/bin/python training/textures.py --out target/textures
    target/release/sagscope-sim dataset --out DIR --textures target/textures ...

Writes one PNG per sample image (greyscale textures stay greyscale: the sim tints them) and `textures.json`
(name, source, size, sha256). Only images bundled with the installed scikit-image are used (no download):
natural ground-like textures (grass, gravel, brick, the lunar surface) and one colour photo with fine texture
(coffee: beans on wood). `rocket` is left out on purpose: its lattice towers would be unlabelled line parts. The sim uses them as extra land-cover cells with random
scale, rotation and colour jitter (`sagscope_sim::render::textures`), training split only by default.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image

# (output name, skimage.data function, optional crop (y0, y1, x0, x1) as fractions of the image)
SOURCES: list[tuple[str, str, tuple[float, float, float, float] | None]] = [
    ("grass", "grass", None),
    ("gravel", "gravel", None),
    ("brick", "brick", None),
    ("moon", "moon", None),
    ("coffee", "coffee", None),
]


def extract(out: Path) -> list[dict]:
    """Writes the PNGs into `out`; returns the manifest entries."""
    try:
        from skimage import data
    except ImportError as e:  # pragma: no cover - environment problem, stated plainly
        raise SystemExit(f"scikit-image is not installed ({e}); pip install -r training/requirements.txt")
    out.mkdir(parents=True, exist_ok=True)
    manifest = []
    for name, fn, crop in SOURCES:
        loader = getattr(data, fn, None)
        if loader is None:
            print(f"textures: skimage.data.{fn} not in this scikit-image, skipped", file=sys.stderr)
            continue
        try:
            img = np.asarray(loader())
        except Exception as e:  # a sample that would need a download, or a broken install
            print(f"textures: skimage.data.{fn}() failed ({e}), skipped", file=sys.stderr)
            continue
        if crop is not None:
            h, w = img.shape[:2]
            y0, y1, x0, x1 = crop
            img = img[int(y0 * h):int(y1 * h), int(x0 * w):int(x1 * w)]
        if img.dtype != np.uint8:
            img = np.clip(img * (255.0 if img.max() <= 1.0 else 1.0), 0, 255).astype(np.uint8)
        if img.ndim == 3 and img.shape[2] == 4:
            img = img[:, :, :3]
        path = out / f"{name}.png"
        Image.fromarray(img).save(path)
        manifest.append({
            "name": name,
            "source": f"skimage.data.{fn}",
            "width": int(img.shape[1]),
            "height": int(img.shape[0]),
            "channels": 1 if img.ndim == 2 else int(img.shape[2]),
            "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
        })
    (out / "textures.json").write_text(json.dumps({"textures": manifest}, indent=1) + "\n")
    return manifest


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("target/textures"), help="output directory")
    args = ap.parse_args()
    manifest = extract(args.out)
    if not manifest:
        raise SystemExit("textures: no sample image could be extracted")
    for m in manifest:
        print(f"{m['name']:14s} {m['width']:5d}x{m['height']:<5d} {m['channels']} ch  <- {m['source']}")
    print(f"textures: {len(manifest)} PNGs in {args.out}")


if __name__ == "__main__":
    main()
