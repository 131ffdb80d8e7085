"""Where a survey's error comes from, against the sim's truth, per span and pass (out / back).

Render the survey's frames with their truth first (the same scenario, seed and overrides as the survey):

    target/release/sagscope-sim render scenarios/paper.toml --out /tmp/r4k --every 8

then

    python training/survey_diagnostics.py poses target/survey/paper/ground.db /tmp/r4k
        the reported camera poses the ground stored against the true ones: mean attitude error about the
        camera axes (mdeg; camera x is the tilt that moves the spacers' heights) and position error (cm)
    python training/survey_diagnostics.py centroids models/spacer-seg-fp32.onnx /tmp/r4k
        the segmenter on the rendered frames (whole frames, the onboard's decoding and filter, score >= 0.8)
        against the renderer's exact projected centres: mean du, dv (px)

`poses` needs only the standard library and numpy; `centroids` needs onnxruntime, pillow and pycocotools
(the training venv or the test venv). Results of session 9: README, "Two commands".
"""
from __future__ import annotations

import json
import sqlite3
import sys
from pathlib import Path

import numpy as np


def frames(render_dir: Path):
    with open(render_dir / "frames_truth.jsonl") as f:
        for line in f:
            yield json.loads(line)


def quat_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def main_span(frame: dict) -> int:
    spans = [t["span"] for t in frame["spacers"]]
    return max(set(spans), key=spans.count)


def table(rows: np.ndarray, n_out: int, columns: list[tuple[str, int]]) -> None:
    """Per pass and span means of `rows` (frame, span, values...); frames below `n_out` fly out."""
    print("pass span   n  " + "  ".join(f"{name:>8}" for name, _ in columns))
    for out in (True, False):
        for span in sorted(set(rows[:, 1].astype(int))):
            m = (rows[:, 1] == span) & ((rows[:, 0] < n_out) == out)
            if not m.any():
                continue
            means = rows[m].mean(axis=0)
            vals = "  ".join(f"{means[i]:+8.2f}" for _, i in columns)
            print(f"{'out ' if out else 'back'} {span:4d} {m.sum():3d}  {vals}")


def poses(db_path: str, render_dir: Path) -> None:
    db = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
    reported = {
        r[0]: r[1:]
        for r in db.execute(
            "SELECT capture_time_us, east_m, north_m, up_m, wfc_w, wfc_x, wfc_y, wfc_z FROM keyframes")
    }
    rows, n_frames = [], 0
    for fr in frames(render_dir):
        n_frames = max(n_frames, fr["frame"] + 1)
        r = reported.get(fr["capture_time_us"])
        if r is None or not fr["spacers"]:
            continue
        d = quat_matrix(*fr["world_from_camera_wxyz"]).T @ quat_matrix(*r[3:])
        turn = np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]]) / 2
        dp = np.array(r[:3]) - np.array(fr["camera_centre_enu"])
        rows.append((fr["frame"], main_span(fr), *np.degrees(turn) * 1e3, *(dp * 100)))
    print("reported − true camera pose: attitude about the camera axes (mdeg), centre (cm)")
    table(np.array(rows), n_frames // 2,
          [("att x", 2), ("att y", 3), ("att z", 4), ("E cm", 5), ("N cm", 6), ("U cm", 7)])


def centroids(model: str, render_dir: Path) -> None:
    from PIL import Image

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from sagseg import evaluate as ev

    sess = ev.session(model, threads=1)
    rows, n_frames = [], 0
    for fr in frames(render_dir):
        n_frames = max(n_frames, fr["frame"] + 1)
        truth = [t for t in fr["spacers"] if t["visibility"] >= 0.9 and t["full_px"] >= 40]
        if not truth:
            continue
        img = np.asarray(Image.open(render_dir / fr["file"]).convert("RGB"))[None]
        cls, prob = ev.decode(ev.run_logits(sess, img, batch=1))
        dets = [d for d in ev.detections(cls[0], prob[0], 8, 48.0, image=img[0]) if d["kept"] and d["score"] >= 0.8]
        for t in truth:
            x, y = t["centre_px"]
            best = min(dets, key=lambda q: np.hypot(q["x"] - x, q["y"] - y), default=None)
            if best is not None and np.hypot(best["x"] - x, best["y"] - y) <= 12:
                rows.append((fr["frame"], t["span"], best["x"] - x, best["y"] - y, t["depth_m"]))
    print("segmenter centroid − true projected centre (px), matched within 12 px")
    table(np.array(rows), n_frames // 2, [("du", 2), ("dv", 3), ("depth m", 4)])


if __name__ == "__main__":
    if len(sys.argv) != 4 or sys.argv[1] not in ("poses", "centroids"):
        sys.exit(__doc__)
    {"poses": poses, "centroids": centroids}[sys.argv[1]](sys.argv[2], Path(sys.argv[3]))
