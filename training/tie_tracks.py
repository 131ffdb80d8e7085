"""How precisely ground features track over consecutive rendered survey frames: the tie-point σ that
`training/tie_point_observability.py` needs (docs/accuracy.md, session 23).

    sagscope-sim render scenarios/paper.toml --out RENDER --first 100 --count 12
    python training/tie_tracks.py RENDER [--frames 5] [--corners 1000]

Shi–Tomasi corners of the first frame, tracked frame to frame with OpenCV's pyramidal Lucas–Kanade (a
`--window` px window, 6 pyramid levels), kept where every step's forward–backward error is under 0.5 px.
Each track is triangulated with the renderer's *true* camera poses (`frames_truth.jsonl`): those residuals
are the tracker's error, drift included. Then every frame's attitude is refitted jointly with the points
under the paper IMU's prior (0.05° per axis) and tracks over 3× the median residual (and 0.3 px) are
dropped: how far the refit moves the attitudes from the true ones is what the tracks would do to an
adjustment. The camera is the `phantom4rtk` preset (`protocol/src/camera.rs`),
checked against the truth's projected spacer centres before anything else. Needs numpy and
opencv-python-headless (`tests/python/requirements.txt`).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from curve_observability import small_rotation  # noqa: E402
from survey_diagnostics import _project, frames, quat_matrix  # noqa: E402

# `CameraModel::phantom4rtk()` (protocol/src/camera.rs); `check_camera` holds it to the renderer's truth.
PHANTOM4RTK = dict(width_px=3840, height_px=2160, f_px=2668.048, x0_px=1911.867, y0_px=1055.782, k1=1.06e-9,
                   k2=-9.60e-17, p1=3.23e-7, p2=9.19e-7, a=-3.42e-6, b=-0.00027)
IMU_PRIOR_DEG = 0.05
# A track is dropped when its residual RMS exceeds 3× the median track's, and this.
OUTLIER_FLOOR_PX = 0.3


def check_camera(cam: dict, truth: list[dict]) -> float:
    """Largest |projected − listed| spacer centre (px) over the frames' truth."""
    worst = 0.0
    for fr in truth:
        rot, centre = quat_matrix(*fr["world_from_camera_wxyz"]), np.array(fr["camera_centre_enu"])
        for s in fr["spacers"]:
            uv, _ = _project(cam, centre, rot, np.array([s["centre_enu"]]))
            worst = max(worst, float(np.abs(uv[0] - s["centre_px"]).max()))
    return worst


def residuals(cam, centres, rots, tracks, points):
    """tracks: P×F×2 observed px; points: P×3 → P×F×2 observed − projected."""
    out = np.empty_like(tracks)
    for k, (c, r) in enumerate(zip(centres, rots)):
        uv, _ = _project(cam, c, r, points)
        out[:, k] = tracks[:, k] - uv
    return out


def triangulate(cam, centres, rots, tracks, iterations: int = 4) -> np.ndarray:
    """Each track's point: rays through the pixels without distortion, then Gauss–Newton on the real model."""
    f, x0, y0 = cam["f_px"], cam["x0_px"], cam["y0_px"]
    a, b = np.zeros((len(tracks), 3, 3)), np.zeros((len(tracks), 3))
    for k, (c, r) in enumerate(zip(centres, rots)):
        d = np.c_[(tracks[:, k, 0] - x0) / f, (tracks[:, k, 1] - y0) / f, np.ones(len(tracks))] @ r.T
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        m = np.eye(3)[None] - d[:, :, None] * d[:, None, :]
        a += m
        b += m @ c
    points = np.linalg.solve(a, b[:, :, None])[:, :, 0]
    for _ in range(iterations):
        r0 = residuals(cam, centres, rots, tracks, points).reshape(len(points), -1)
        jac = np.empty(r0.shape + (3,))
        for ax in range(3):
            d = np.zeros(3)
            d[ax] = 1e-4
            jac[:, :, ax] = (residuals(cam, centres, rots, tracks, points + d).reshape(len(points), -1) - r0) / 1e-4
        h = np.einsum("pri,prj->pij", jac, jac) + 1e-9 * np.eye(3)
        points -= np.linalg.solve(h, np.einsum("pri,pr->pi", jac, r0)[:, :, None])[:, :, 0]
    return points


def refit_attitudes(cam, centres, rots, tracks, iterations: int = 5, prior_deg: float = IMU_PRIOR_DEG):
    """Per-frame attitude corrections (camera axes, rad) under a prior of `prior_deg` per axis, points re-triangulated each time
    (variable projection, numerical Jacobian); returns (corrections F×3, points, residuals, kept tracks)."""
    n_f = len(centres)
    w = np.zeros((n_f, 3))
    keep = np.ones(len(tracks), bool)
    prior = 1.0 / np.radians(prior_deg) ** 2
    for it in range(iterations):
        turned = [r @ small_rotation(wk) for r, wk in zip(rots, w)]
        points = triangulate(cam, centres, turned, tracks)
        res = residuals(cam, centres, turned, tracks, points)
        if it == 1:
            per_track = np.sqrt((res**2).mean(axis=(1, 2)))
            keep = per_track < max(3 * np.median(per_track), OUTLIER_FLOOR_PX)
        base = res[keep].ravel()
        jac = np.empty((base.size, 3 * n_f))
        for k in range(n_f):
            for ax in range(3):
                w2 = w.copy()
                w2[k, ax] += 1e-6
                t2 = [r @ small_rotation(wk) for r, wk in zip(rots, w2)]
                r2 = residuals(cam, centres, t2, tracks[keep], triangulate(cam, centres, t2, tracks[keep]))
                jac[:, 3 * k + ax] = (r2.ravel() - base) / 1e-6
        h = jac.T @ jac + prior * np.eye(3 * n_f)
        w -= np.linalg.solve(h, jac.T @ base + prior * w.ravel()).reshape(n_f, 3)
    turned = [r @ small_rotation(wk) for r, wk in zip(rots, w)]
    points = triangulate(cam, centres, turned, tracks[keep])
    return w, points, residuals(cam, centres, turned, tracks[keep], points), keep


def track(images, corners: int, window: int):
    import cv2

    p0 = cv2.goodFeaturesToTrack(images[0], maxCorners=corners, qualityLevel=0.002, minDistance=20, blockSize=7)
    lk = dict(winSize=(window, window), maxLevel=5,
              criteria=(cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 0.001))
    steps, alive, prev = [p0.reshape(-1, 2)], np.ones(len(p0), bool), p0
    for k in range(1, len(images)):
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(images[k - 1], images[k], prev, None, **lk)
        back, st2, _ = cv2.calcOpticalFlowPyrLK(images[k], images[k - 1], nxt, None, **lk)
        fb = np.linalg.norm((back - prev).reshape(-1, 2), axis=1)
        alive &= (st.ravel() == 1) & (st2.ravel() == 1) & (fb < 0.5)
        steps.append(nxt.reshape(-1, 2))
        prev = nxt
    return np.stack(steps, 1)[alive].astype(np.float64), len(p0)


def main() -> None:
    import cv2

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("render", type=Path)
    ap.add_argument("--frames", type=int, default=5)
    ap.add_argument("--corners", type=int, default=1000)
    ap.add_argument("--window", type=int, default=31)
    args = ap.parse_args()
    truth = list(frames(args.render))[: args.frames]
    worst = check_camera(PHANTOM4RTK, truth)
    if worst > 0.01:
        sys.exit(f"the camera model disagrees with the renderer's truth by {worst:.3f} px: not the phantom4rtk preset?")
    images = [cv2.imread(str(args.render / fr["file"]), cv2.IMREAD_GRAYSCALE) for fr in truth]
    if any(im is None for im in images) or images[0].shape != (PHANTOM4RTK["height_px"], PHANTOM4RTK["width_px"]):
        sys.exit("unreadable frames, or not 3840×2160 (render without camera.scale)")
    tracks, n0 = track(images, args.corners, args.window)
    centres = [np.array(fr["camera_centre_enu"]) for fr in truth]
    rots = [quat_matrix(*fr["world_from_camera_wxyz"]) for fr in truth]
    raw = residuals(PHANTOM4RTK, centres, rots, tracks, triangulate(PHANTOM4RTK, centres, rots, tracks))
    w, _, res, keep = refit_attitudes(PHANTOM4RTK, centres, rots, tracks)
    print(f"{len(truth)} frames from {truth[0]['file']}: {n0} corners, {len(tracks)} tracked through every "
          f"frame, {keep.sum()} kept")
    print(f"with the true poses: residual RMS {np.sqrt((raw**2).mean()):.3f} px, median |r| "
          f"{np.median(np.abs(raw)):.3f} px")
    print(f"attitudes refitted, kept tracks: residual RMS {np.sqrt((res**2).mean()):.3f} px, median |r| "
          f"{np.median(np.abs(res)):.3f} px, p95 {np.percentile(np.abs(res), 95):.3f} px")
    print("refitted − true attitude per frame (mdeg, camera x y z): "
          + "; ".join(" ".join(f"{v:+.1f}" for v in np.degrees(wk) * 1e3) for wk in w))


if __name__ == "__main__":
    main()
