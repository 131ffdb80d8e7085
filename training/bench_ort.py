#!/usr/bin/env python3
"""onnxruntime side of the segmenter benchmark (the tract side is `cargo bench --bench segment`).

Times the same cases as the Rust bench: one 256×256 tile, and a full 3840×2160 frame cut
into the same 512-px tiles with 32 px overlap (40 tiles, no skipping), 1 and 2 intra-op
threads, fp32 and int8. Writes `models/bench_ort.json` ({"int8/tile256/1": ms, ...}).
The sessions are `sagseg.evaluate.session`: the graph as written (tract's semantics). The int8
model is also timed with onnxruntime's default transformers (`int8_ort_default/...`), which
quantize its float depthwise convs and head: a different, faster computation, for reference.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "training"))
from sagseg.evaluate import session  # noqa: E402


def tile_origins(length: int, tile: int, overlap: int, stride: int = 2) -> list[int]:
    """Same placement as firmware/src/segment/tiling.rs."""
    out, p, step = [], 0, tile - overlap
    while True:
        if p + tile >= length:
            last = -(-max(0, length - tile) // stride) * stride
            if not out or last > out[-1]:
                out.append(last)
            return out
        out.append(p)
        p += step


def median_ms(fn, runs: int) -> float:
    fn()
    ts = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        ts.append((time.perf_counter() - t) * 1e3)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--models", type=Path, default=ROOT / "models")
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    tile = rng.random((1, 3, 256, 256), dtype=np.float32)
    frame = rng.random((1, 3, 2160, 3840), dtype=np.float32)
    xs, ys = tile_origins(3840, 512, 32), tile_origins(2160, 512, 32)
    res = {}
    for model in ("fp32", "int8", "int8_ort_default"):
        path = args.models / f"spacer-seg-{model.split('_')[0]}.onnx"
        for threads in (1, 2):
            s = session(str(path), threads, as_written=model != "int8_ort_default")
            res[f"{model}/tile256/{threads}"] = median_ms(lambda: s.run(None, {"image": tile}), 3 if args.quick else 15)

            def full():
                for y in ys:
                    for x in xs:
                        s.run(None, {"image": np.ascontiguousarray(frame[:, :, y : y + 512, x : x + 512])})

            res[f"{model}/frame4k/{threads}"] = median_ms(full, 1 if args.quick else 3)
            print(model, threads, {k: round(v, 1) for k, v in res.items() if k.split("/")[0] == model}, flush=True)
    (args.models / "bench_ort.json").write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
