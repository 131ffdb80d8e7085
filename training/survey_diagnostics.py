"""Where a survey's error comes from, against the sim's truth, per span and pass (out / back).

Render the survey's frames with their truth first (the same scenario, seed and overrides as the survey):

    target/release/sagscope-sim render scenarios/paper.toml --out /tmp/r4k --every 8

then

    python training/survey_diagnostics.py poses target/survey/paper /tmp/r4k
        the reported camera poses the ground stored against the true ones: mean attitude error about the
        camera axes (mdeg; camera x is the tilt that moves the spacers' heights) and position error (cm), and
        the adjusted attitudes of the reports' `poses.csv` against the same (a `ground.db` path instead of the
        folder: the reported poses only)
    python training/survey_diagnostics.py detections target/survey/paper /tmp/r4k [MATCH_PX]
        the stored spacer detections against the renderer's true centres (matched within MATCH_PX, 4 by
        default): the error by visibility and border flag (spacers the frame cuts, session 28), by the frame-cut
        flag against the true visibility (session 29), and the tilt the spacer tracks alone prefer per pass and
        over both
    python training/survey_diagnostics.py heights target/survey/paper /tmp/r4k
        each true spacer's height error triangulated from its stored detections with the true, the reported
        and the adjusted (`poses.csv`) camera poses, beside the ground's estimate, its views out / back and its
        mean range: tells an error the detections make from one the poses make (session 31: on paper seed 4
        the true poses put every spacer within 1 cm, the adjusted ones reproduce the ground's arc)
    python training/survey_diagnostics.py centroids models/spacer-seg-fp32.onnx /tmp/r4k
        the segmenter on the rendered frames (whole frames, the onboard's decoding and filter, score >= 0.8)
        against the renderer's exact projected centres: mean du, dv (px)

and, with no rendering, on a survey's output folder (`report.json` and the sim's `truth.json`):

    python training/survey_diagnostics.py spacers target/survey/paper
        every estimated spacer's height error against the nearest true spacer, per span: the mean (the
        span's common shift, what the IMU's bias makes) and the spread about it (what the centroids make)

    python training/survey_diagnostics.py curves target/survey/paper [RENDER_DIR]
        a survey flown with `--set onboard.conductor_samples=N`: the stored conductor samples against the true
        sub-conductors projected with the reported poses (signed px perpendicular to the nearest one): per
        keyframe the mean is the pose error the curves see, the scatter about it the samples' noise; with the
        rendered frames of the same seed, the samples of those keyframes against the true poses as well (the
        sampler's own error, per sub-conductor and by range)

    python training/survey_diagnostics.py ties target/survey/paper /tmp/r4k
        the stored tie tracks whose keyframes were all rendered (render a range of consecutive frames:
        `--first F --count N`) against the true poses: per window of consecutive rendered frames, how many
        tracks stay within 1 px of their triangulation all along, their residual RMS, and the tilt (a turn of
        every camera about its x axis) that those tracks alone prefer and its 1σ, from their χ² with each track
        re-triangulated (a biased tracker shows here as a tilt)
    python training/survey_diagnostics.py ties TRACKS.csv /tmp/r4k CAMERA.json
        the same for the tracks of `firmware/examples/ties_on_frames.rs` (the onboard tracker run on the
        rendered frames with their true poses; `CAMERA.json`: the camera of the survey's session header)

`poses`, `spacers`, `ties`, `detections` and `curves` need only the standard library and numpy; `centroids` needs onnxruntime, pillow and pycocotools
(the training venv or the test venv). Results of session 9: `docs/accuracy.md`, "The main job at 3840×2160".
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


def _turn_mdeg(true_wxyz, wxyz) -> np.ndarray:
    """The rotation from the true camera to `wxyz` about the camera axes, mdeg."""
    d = quat_matrix(*true_wxyz).T @ quat_matrix(*wxyz)
    return np.degrees(np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]]) / 2) * 1e3


def poses(path: str, render_dir: Path) -> None:
    """Reported − true camera poses per pass and span; given a survey's output folder (its `ground.db` and the
    reports' `poses.csv`), the adjusted − true attitudes as well, and for both the mean and the RMS about it
    (the mean is what a boresight takes; the rest moves spacers, camera x most: it tilts their heights)."""
    p = Path(path)
    db_path, adjusted = (p / "ground.db", p / "poses.csv") if p.is_dir() else (p, None)
    db = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
    reported = {
        r[0]: r[1:]
        for r in db.execute(
            "SELECT capture_time_us, east_m, north_m, up_m, wfc_w, wfc_x, wfc_y, wfc_z FROM keyframes")
    }
    adj = {}
    if adjusted is not None and adjusted.exists():
        a = np.loadtxt(adjusted, delimiter=",", skiprows=1, ndmin=2)
        adj = {int(r[2]): r[6:10] for r in a}
    rows, n_frames = [], 0
    for fr in frames(render_dir):
        n_frames = max(n_frames, fr["frame"] + 1)
        t = fr["capture_time_us"]
        r = reported.get(t)
        if r is None or not fr["spacers"] or (adj and t not in adj):
            continue
        turn = _turn_mdeg(fr["world_from_camera_wxyz"], r[3:])
        dp = np.array(r[:3]) - np.array(fr["camera_centre_enu"])
        extra = _turn_mdeg(fr["world_from_camera_wxyz"], adj[t]) if adj else []
        rows.append((fr["frame"], main_span(fr), *turn, *(dp * 100), *extra))
    rows = np.array(rows)
    print("reported − true camera pose: attitude about the camera axes (mdeg), centre (cm)"
          + ("; adjusted − true attitude (mdeg)" if adj else ""))
    cols = [("att x", 2), ("att y", 3), ("att z", 4), ("E cm", 5), ("N cm", 6), ("U cm", 7)]
    if adj:
        cols += [("adj x", 8), ("adj y", 9), ("adj z", 10)]
    table(rows, n_frames // 2, cols)
    for name, i in [c for c in cols if not c[0].endswith("cm")]:
        print(f"{name}: mean {rows[:, i].mean():+.1f}, RMS about the mean {rows[:, i].std():.1f} mdeg")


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
        # the net's strides need sides in multiples of 32 (1080 rows at half resolution are not): edge-pad
        h, w = img.shape[1:3]
        img = np.pad(img, ((0, 0), (0, -h % 32), (0, -w % 32), (0, 0)), mode="edge")
        cls, prob = ev.decode(ev.run_logits(sess, img, batch=1))
        dets = [d for d in ev.detections(cls[0], prob[0], 8, 48.0, image=img[0]) if d["kept"] and d["score"] >= 0.8]
        for t in truth:
            x, y = t["centre_px"]
            best = min(dets, key=lambda q: np.hypot(q["x"] - x, q["y"] - y), default=None)
            if best is not None and np.hypot(best["x"] - x, best["y"] - y) <= 12:
                rows.append((fr["frame"], t["span"], best["x"] - x, best["y"] - y, t["depth_m"]))
    print("segmenter centroid − true projected centre (px), matched within 12 px")
    table(np.array(rows), n_frames // 2, [("du", 2), ("dv", 3), ("depth m", 4)])


def spacers(out_dir: str) -> None:
    d = Path(out_dir)
    report = json.loads((d / "report.json").read_text())
    truth = json.loads((d / "truth.json").read_text())
    true_enu = np.array([sp["enu"] for s in truth["spans"] for p in s["phases"] for sp in p["spacers"]])
    print("span   n  mean dz cm  spread cm  per spacer dz cm")
    all_dz, spreads, means = [], [], []
    for s in report["spans"]:
        pts = np.array([q["position_enu_m"] for q in s["result"]["points"]])
        if len(pts) == 0:
            continue
        near = true_enu[np.argmin(((pts[:, None, :2] - true_enu[None, :, :2]) ** 2).sum(axis=2), axis=1)]
        dz = (pts[:, 2] - near[:, 2]) * 100
        all_dz += list(dz)
        spreads.append(dz.std())
        means.append(dz.mean())
        print(f"{s['span']:4d} {len(dz):3d}  {dz.mean():+9.1f}  {dz.std():9.1f}  {' '.join(f'{v:+.0f}' for v in dz)}")
    print(f"all: mean dz {np.mean(all_dz):+.2f} cm; RMS of the span means {np.sqrt(np.mean(np.square(means))):.2f} cm; "
          f"spread within a span: median {np.median(spreads):.2f} cm, "
          f"RMS {np.sqrt(np.mean(np.square(spreads))):.2f} cm")


def _project(cam: dict, centre: np.ndarray, rot: np.ndarray, pts: np.ndarray):
    """ENU points → observed pixels of the paper's camera model (`protocol/src/camera.rs`), and which are in
    front of the camera and inside the image."""
    q = (pts - centre) @ rot  # camera coordinates: rot is world_from_camera
    z = q[:, 2]
    ok = z > 1.0
    with np.errstate(divide="ignore", invalid="ignore"):
        dx, dy = cam["f_px"] * q[:, 0] / z, cam["f_px"] * q[:, 1] / z
    r2 = dx * dx + dy * dy
    radial = cam["k1"] * r2 + cam["k2"] * r2 * r2
    u = cam["x0_px"] + dx + dx * radial + cam["p1"] * (r2 + 2 * dx * dx) + 2 * cam["p2"] * dx * dy \
        + cam["a"] * dx + cam["b"] * dy
    v = cam["y0_px"] + dy + dy * radial + cam["p2"] * (r2 + 2 * dy * dy) + 2 * cam["p1"] * dx * dy
    ok &= (u > -50) & (u < cam["width_px"] + 50) & (v > -50) & (v < cam["height_px"] + 50)
    return np.stack([u, v], 1), ok


def bundle_offsets(phase: dict) -> list[tuple[float, float]]:
    """A truth phase's sub-conductors about the bundle centre, (right, up) metres: the layout of the ground's
    and the sim's `curves::bundle_offsets` (twin side by side, quad a square with horizontal sides, six on a
    circle of radius `bundle_spacing_m`, else one conductor at the centre)."""
    n, s = phase["subconductors"], phase["bundle_spacing_m"]
    h = s / 2
    if n == 2:
        return [(-h, 0.0), (h, 0.0)]
    if n == 4:
        return [(-h, h), (h, h), (h, -h), (-h, -h)]
    if n == 6:
        return [(s * np.cos(a), s * np.sin(a)) for a in np.arange(6) * np.pi / 3]
    return [(0.0, 0.0)]


def segment_offsets(uv: np.ndarray, ok: np.ndarray, pts: np.ndarray):
    """Each of `pts` minus its nearest point on each in-view segment of the projected polyline `uv`
    (N × M × 2), and the segments' unit directions (M × 2); `None` when no segment is in view."""
    both = ok[:-1] & ok[1:]
    if not both.any():
        return None
    p0, dv = uv[:-1][both], uv[1:][both] - uv[:-1][both]
    len2 = np.maximum((dv ** 2).sum(1), 1e-12)
    t = np.clip(((pts[:, None, :] - p0[None]) * dv[None]).sum(2) / len2[None], 0, 1)
    return pts[:, None, :] - (p0[None] + t[..., None] * dv[None]), dv / np.sqrt(len2)[:, None]


def _frame_and_count(payload: bytes) -> tuple[int, int, int]:
    """A `Conductors` or `Ties` packet's keyframe seq and item count (LEB128 varints after the two header
    bytes), and where its items start."""
    i, vals = 2, []
    for _ in range(2):
        v = shift = 0
        while True:
            b = payload[i]
            i += 1
            v |= (b & 0x7F) << shift
            shift += 7
            if b < 0x80:
                break
        vals.append(v)
    return vals[0], vals[1], i


def _conductor_samples(db) -> dict:
    """(epoch, frame_id) → N×2 sample pixels, decoded from the stored `Conductors` packets."""
    out = {}
    rows = db.execute("SELECT s.epoch, p.payload FROM packets p JOIN streams s ON p.stream_id = s.id "
                      "WHERE p.kind = 'conductors'")
    for epoch, p in rows:
        frame, n, i = _frame_and_count(p)
        a = np.frombuffer(bytes(p[i : i + 5 * n]), dtype=np.uint8).reshape(n, 5).astype(np.int64)
        out[(epoch, frame)] = np.stack([(a[:, 0] | a[:, 1] << 8) / 16.0, (a[:, 2] | a[:, 3] << 8) / 16.0], 1)
    return out


def curves(out_dir: str, render_dir: Path | None = None, gate_px: float = 3.0) -> None:
    """The stored conductor samples against the true sub-conductors projected with the *reported* poses: each
    sample's signed distance perpendicular to the nearest one. Per keyframe the mean of those is what the pose
    error (attitude bias, boresight, RTK) does to the curves; the scatter about it is the samples' noise.
    With `render_dir` (`sagscope-sim render` of the same scenario and seed), the rendered keyframes are
    measured with their *true* poses as well: what is left is the sampler's own error, per sub-conductor
    (0–3: upper left, upper right, lower right, lower left, as `curves::bundle_offsets`) and by range."""
    d = Path(out_dir)
    truth = json.loads((d / "truth.json").read_text())
    db = sqlite3.connect(f"file:{d / 'ground.db'}?mode=ro", uri=True)
    cam = json.loads(db.execute("SELECT header_json FROM sessions").fetchone()[0])["camera"]
    wires = []  # (sub-conductor index, ENU polyline)
    for span in truth["spans"]:
        for ph in span["phases"]:
            a, b = np.array(ph["attach_a_enu"]), np.array(ph["attach_b_enu"])
            u = (b - a)[:2] / np.linalg.norm((b - a)[:2])
            right = np.array([u[1], -u[0], 0.0])
            x = np.arange(0.0, ph["span_m"] + 0.25, 0.5)
            c, x0, z0 = ph["catenary_parameter_m"], ph["low_point_x_m"], ph["low_point_enu"][2]
            centre = np.stack([a[0] + u[0] * x, a[1] + u[1] * x, z0 + c * (np.cosh((x - x0) / c) - 1)], 1)
            for j, (dr, du) in enumerate(bundle_offsets(ph)):
                wires.append((j, centre + dr * right + du * np.array([0.0, 0.0, 1.0])))
    samples = _conductor_samples(db)

    def residuals(pts: np.ndarray, rot: np.ndarray, centre: np.ndarray):
        """Per sample: distance to the nearest projected sub-conductor, the signed offset along its normal
        (turned to +u), that sub-conductor's index and its range (m); None when no wire is in view."""
        offs, tangs, meta = [], [], []
        for j, w in wires:
            uv, ok = _project(cam, centre, rot, w)
            o = segment_offsets(uv, ok, pts) if len(pts) else None
            if o is None:
                continue
            offs.append(o[0])
            tangs.append(o[1])
            both = ok[:-1] & ok[1:]
            rng = np.linalg.norm(w[:-1][both] - centre, axis=1)
            meta.append(np.stack([np.full(both.sum(), j), rng], 1))
        if not offs:
            return None
        e_vec, tang_all, meta = np.concatenate(offs, 1), np.concatenate(tangs), np.concatenate(meta)
        dist = np.linalg.norm(e_vec, axis=2)
        k = dist.argmin(1)
        tang = tang_all[k]
        normal = np.stack([tang[:, 1], -tang[:, 0]], 1)
        normal *= np.where(normal[:, 0] < 0, -1.0, 1.0)[:, None]
        i = np.arange(len(pts))
        return dist[i, k], (e_vec[i, k] * normal).sum(1), meta[k, 0], meta[k, 1]

    rows = db.execute("SELECT s.epoch, k.frame_id, k.capture_time_us, k.east_m, k.north_m, k.up_m, "
                      "k.wfc_w, k.wfc_x, k.wfc_y, k.wfc_z FROM keyframes k JOIN streams s ON k.stream_id = s.id "
                      "WHERE k.pose_valid = 1 ORDER BY k.capture_time_us").fetchall()
    per_kf, resid, n_all = [], [], 0
    for epoch, frame, t_us, e, n, up, *q in rows:
        pts = samples.get((epoch, frame))
        if pts is None:
            continue
        n_all += len(pts)
        r = residuals(pts, quat_matrix(*q), np.array([e, n, up]))
        if r is None:
            continue
        near = r[0] <= gate_px
        if near.sum() < 5:
            continue
        resid += list(r[1][near])
        per_kf.append((t_us, r[1][near].mean(), r[1][near].std(), near.sum()))
    a = np.array(per_kf)
    means = a[:, 1]
    half = len(a) // 2
    lag1 = np.corrcoef(means[:-1], means[1:])[0, 1]
    print(f"{len(a)} keyframes with samples, {n_all} samples, {len(resid)} within {gate_px} px of a true "
          f"sub-conductor ({len(resid) / max(n_all, 1):.1%})")
    print(f"per sample: median |r| {np.median(np.abs(resid)):.2f} px; within a keyframe: median std "
          f"{np.median(a[:, 2]):.2f} px over a median {np.median(a[:, 3]):.0f} samples")
    print(f"per keyframe mean r (the pose error seen across the curves): RMS {np.sqrt(np.mean(means ** 2)):.2f} px, "
          f"mean {means.mean():+.2f} px, out / back {means[:half].mean():+.2f} / {means[half:].mean():+.2f} px, "
          f"lag-1 autocorrelation {lag1:.2f}")
    if render_dir is None:
        return
    by_time = {r[2]: r for r in rows}
    near_rows, n_true = [], 0
    for fr in frames(render_dir):
        r = by_time.get(fr["capture_time_us"])
        pts = samples.get((r[0], r[1])) if r is not None else None
        if pts is None:
            continue
        n_true += len(pts)
        res = residuals(pts, quat_matrix(*fr["world_from_camera_wxyz"]), np.array(fr["camera_centre_enu"]))
        if res is not None:
            near_rows += [v for v in zip(*res) if v[0] <= gate_px]
    b = np.array(near_rows)
    print(f"with the true poses of {render_dir}: {len(b)} of {n_true} samples within {gate_px} px "
          f"({len(b) / max(n_true, 1):.1%}), median |r| {np.median(b[:, 0]):.2f} px, mean signed {b[:, 1].mean():+.3f} px")
    print("  by sub-conductor: " + "; ".join(
        f"{j} n={m.sum()} {b[m, 1].mean():+.2f} ± {b[m, 1].std():.2f} px" for j in range(4)
        for m in [b[:, 2] == j] if m.any()))
    print("  by range: " + "; ".join(
        f"{lo}-{hi} m n={m.sum()} {b[m, 1].mean():+.2f} ± {b[m, 1].std():.2f} px"
        for lo, hi in [(0, 30), (30, 45), (45, 70), (70, 1000)] for m in [(b[:, 3] >= lo) & (b[:, 3] < hi)] if m.any()))


def _split_tracks(by_id: dict, max_gap: int) -> list[list[tuple[int, float, float]]]:
    """Per track id its (frame, capture time µs, u, v) → tracks of (time, u, v) in frame order, split where the
    id comes back more than `max_gap` frames later (ids are reused); tracks of three or more observations."""
    tracks = []
    for obs in by_id.values():
        obs.sort()
        cur = [obs[0]]
        for a in obs[1:]:
            if a[0] - cur[-1][0] > max_gap:
                tracks.append(cur)
                cur = []
            cur.append(a)
        tracks.append(cur)
    return [[(t, u, v) for _, t, u, v in tr] for tr in tracks if len(tr) >= 3]


def _tie_tracks(db, max_gap: int = 8) -> list[list[tuple[int, float, float]]]:
    """The stored `Ties` packets as tracks: per track id, its (capture time µs, u, v) in keyframe order, split
    where a track id reappears more than `max_gap` keyframes later (ids are reused)."""
    time_of = dict(db.execute("SELECT frame_id, capture_time_us FROM keyframes"))
    by_id: dict[int, list] = {}
    for (p,) in db.execute("SELECT payload FROM packets WHERE kind = 'ties'"):
        frame, n, i = _frame_and_count(p)
        if frame not in time_of:
            continue
        for k in range(n):
            o = p[i + 6 * k : i + 6 * k + 6]
            track = int.from_bytes(o[0:2], "little")
            u, v = int.from_bytes(o[2:4], "little") / 16, int.from_bytes(o[4:6], "little") / 16
            by_id.setdefault(track, []).append((frame, time_of[frame], u, v))
    return _split_tracks(by_id, max_gap)


def _csv_tracks(path: Path, max_gap: int = 1) -> list[list[tuple[int, float, float]]]:
    """Tracks of a `track,frame,capture_time_us,u_px,v_px` CSV (`ties_on_frames`), as `_tie_tracks`."""
    by_id: dict[int, list] = {}
    with open(path) as f:
        next(f)
        for line in f:
            tid, frame, t, u, v = line.split(",")
            by_id.setdefault(int(tid), []).append((int(frame), int(t), float(u), float(v)))
    return _split_tracks(by_id, max_gap)


def _true_poses(rendered) -> dict:
    """Capture time µs → (frame, camera centre, world_from_camera matrix) of a render's frame records."""
    return {fr["capture_time_us"]: (fr["frame"], np.array(fr["camera_centre_enu"]),
                                    quat_matrix(*fr["world_from_camera_wxyz"])) for fr in rendered}


def _tilted_residuals(cam: dict, true: dict):
    """`residuals(track, tilt_mdeg)`: a track of (capture time, u, v) re-triangulated with every true camera
    turned about its x axis by the tilt, its residuals (px; None where it does not triangulate)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import tie_tracks as tt

    def residuals(tr, tilt_mdeg: float):
        a = np.radians(tilt_mdeg / 1000)
        turn = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
        cs = [true[t][1] for t, _, _ in tr]
        rs = [true[t][2] @ turn for t, _, _ in tr]
        obs = np.array([[[u, v] for _, u, v in tr]])
        with np.errstate(all="ignore"):
            try:
                res = tt.residuals(cam, cs, rs, obs, tt.triangulate(cam, cs, rs, obs))[0]
            except np.linalg.LinAlgError:
                return None
        return res if np.all(np.isfinite(res)) else None

    return residuals


def _preferred_tilt(residuals, tracks, sigma_px: float) -> tuple[float, float]:
    """The tilt (mdeg) that minimises the tracks' χ² at `sigma_px` a coordinate, and its 1σ (a parabola through
    the χ² at trial tilts from −90 to +90 mdeg)."""
    trial = np.arange(-90.0, 91.0, 15.0)
    chi2 = [sum(float((r ** 2).sum()) for r in (residuals(tr, m) for tr in tracks) if r is not None)
            / sigma_px ** 2 for m in trial]
    c2, c1, _ = np.polyfit(trial, chi2, 2)
    return -c1 / (2 * c2), 1 / np.sqrt(c2)


def _stored_detections(db, min_score: float) -> dict[int, list]:
    """The survey's stored spacer detections of score ≥ `min_score`, by keyframe id: (u, v, flags)."""
    dets: dict[int, list] = {}
    for k, u, v, score, flags in db.execute("SELECT keyframe_id, u_px, v_px, score, flags FROM detections"):
        if score >= min_score:
            dets.setdefault(k, []).append((u, v, flags))
    return dets


def _nearest_detection(dets: list, centre, match_px: float):
    """The detection of `dets` ((u, v, flags) each) nearest the true centre, as (distance, u, v, flags); `None`
    when none lies within `match_px`."""
    near = [(float(np.hypot(u - centre[0], v - centre[1])), u, v, fl) for u, v, fl in dets]
    return min(near) if near and min(near)[0] <= match_px else None


def detections(path: str, render_dir: Path, min_score: float = 0.8, match_px: float = 4.0,
               sigma_px: float = 0.55) -> None:
    """The survey's stored spacer detections against the renderer's true projected centres (every rendered
    keyframe; each true spacer takes the nearest detection of score ≥ `min_score` within `match_px`): the error
    by the spacer's visibility and the onboard's border flag (a spacer the frame cuts has its centroid pulled
    inward), and per pass the tilt the spacer tracks alone prefer with the true poses (as `ties`)."""
    db = sqlite3.connect(f"file:{Path(path) / 'ground.db'}?mode=ro", uri=True)
    cam = json.loads(db.execute("SELECT header_json FROM sessions").fetchone()[0])["camera"]
    keyframe = {t: k for k, t in db.execute("SELECT id, capture_time_us FROM keyframes")}
    dets = _stored_detections(db, min_score)
    rendered = list(frames(render_dir))
    true = _true_poses(rendered)
    # The flight's frames (the render may hold a part of them): the first half flies out.
    n_frames = db.execute("SELECT MAX(frame_id) FROM keyframes").fetchone()[0] + 1
    rows, tracks = [], {}
    for fr in rendered:
        t = fr["capture_time_us"]
        if t not in keyframe:
            continue
        for sp in fr["spacers"]:
            hit = _nearest_detection(dets.get(keyframe[t], []), sp["centre_px"], match_px)
            if hit is None:
                continue
            d, u, v, fl = hit
            rows.append((sp["visibility"], d, fl & 1, (fl >> 2) & 1))
            key = (sp["span"], sp["phase"], sp["index"], fr["frame"] < n_frames // 2)
            tracks.setdefault(key, []).append((t, u, v, sp["visibility"]))
    if not rows:
        sys.exit(f"no detection of {path} matches a spacer of {render_dir}")
    a = np.array(rows)
    print(f"{len(a)} detections matched (score ≥ {min_score}, within {match_px} px): error |d| by visibility and border")
    for name, sel in [("whole, inside", (a[:, 0] >= 0.999) & (a[:, 2] == 0)),
                      ("whole, in the border", (a[:, 0] >= 0.999) & (a[:, 2] == 1)),
                      ("visibility 0.9–1", (a[:, 0] < 0.999) & (a[:, 0] >= 0.9)),
                      ("cut (visibility < 0.9)", a[:, 0] < 0.9)]:
        if sel.any():
            print(f"  {name:24s} n {sel.sum():5d}  median {np.median(a[sel, 1]):.2f} px, p90 "
                  f"{np.percentile(a[sel, 1], 90):.2f} px")
    print("the onboard's frame-cut flag (bit 2: the mask reaches the frame's outermost cells; the ground drops these)")
    for name, sel in [("whole (visibility ≥ 0.999)", a[:, 0] >= 0.999), ("cut (visibility < 0.999)", a[:, 0] < 0.999)]:
        for flagged in (1, 0):
            m = sel & (a[:, 3] == flagged)
            if m.any():
                print(f"  {name:27s} {'flagged' if flagged else 'not flagged':11s} n {m.sum():5d}  median "
                      f"{np.median(a[m, 1]):.2f} px, p90 {np.percentile(a[m, 1], 90):.2f} px")
    residuals = _tilted_residuals(cam, true)
    both: dict[tuple, list] = {}
    for key, tr in tracks.items():
        both.setdefault(key[:3], []).extend(tr)
    for name, group in [("out", [tr for key, tr in tracks.items() if key[3]]),
                        ("back", [tr for key, tr in tracks.items() if not key[3]]),
                        ("both passes, one track a spacer", list(both.values()))]:
        for cut in (True, False):
            trs = [[(t, u, v) for t, u, v, vis in tr if cut or vis >= 0.9] for tr in group]
            trs = [tr for tr in trs if len(tr) >= 3]
            if len(trs) < 3:
                continue
            tilt, sigma = _preferred_tilt(residuals, trs, sigma_px)
            print(f"{name}, {'every detection' if cut else 'cut spacers left out'}: {len(trs)} spacer tracks, "
                  f"preferred tilt {tilt:+.1f} ± {sigma:.1f} mdeg (at {sigma_px} px)")


def heights(out_dir: str, render_dir: Path, min_score: float = 0.8, match_px: float = 4.0) -> None:
    """Each true spacer's height error (cm) triangulated from the survey's stored detections of it (matched as
    `detections`) with three sets of camera poses: the true ones of the render (what the detections alone
    make), the reported ones the ground stored (what the IMU and RTK add) and the adjusted ones of the reports'
    `poses.csv` (what is left after the bundle adjustment), beside the ground's own estimate (`report.json`,
    the nearest point) and the spacer's views: count out / back, mean range (m) and mean dv (detection − true
    projected centre, px; + is down the image, i.e. the spacer looks lower)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import tie_tracks as tt

    d = Path(out_dir)
    db = sqlite3.connect(f"file:{d / 'ground.db'}?mode=ro", uri=True)
    cam = json.loads(db.execute("SELECT header_json FROM sessions").fetchone()[0])["camera"]
    keyframes = {r[0]: r[1:] for r in db.execute(
        "SELECT capture_time_us, id, east_m, north_m, up_m, wfc_w, wfc_x, wfc_y, wfc_z FROM keyframes")}
    # Frame-cut detections left out, as the ground does.
    dets = {k: [d for d in ds if not (d[2] >> 2) & 1] for k, ds in _stored_detections(db, min_score).items()}
    adj = {}
    if (d / "poses.csv").exists():
        a = np.loadtxt(d / "poses.csv", delimiter=",", skiprows=1, ndmin=2)
        adj = {int(r[2]): (r[3:6], quat_matrix(*r[6:10])) for r in a}
    n_frames = db.execute("SELECT MAX(frame_id) FROM keyframes").fetchone()[0] + 1
    obs: dict[tuple, list] = {}
    true_enu: dict[tuple, np.ndarray] = {}
    for fr in frames(render_dir):
        t = fr["capture_time_us"]
        if t not in keyframes:
            continue
        k, *rep = keyframes[t]
        poses_t = {"true": (np.array(fr["camera_centre_enu"]), quat_matrix(*fr["world_from_camera_wxyz"])),
                   "reported": (np.array(rep[:3]), quat_matrix(*rep[3:]))}
        if t in adj:
            poses_t["adjusted"] = adj[t]
        for sp in fr["spacers"]:
            c = np.array(sp["centre_px"])
            hit = _nearest_detection(dets.get(k, []), c, match_px)
            if hit is None:
                continue
            _, u, v, _ = hit
            key = (sp["span"], sp["phase"], sp["index"])
            true_enu[key] = np.array(sp["centre_enu"])
            obs.setdefault(key, []).append((u, v, c, sp["depth_m"], fr["frame"] < n_frames // 2, poses_t))
    report = json.loads((d / "report.json").read_text())
    est = np.array([q["position_enu_m"] for s in report["spans"] for q in s["result"]["points"]])
    print("per spacer: views out/back, mean range m, mean dv px; height error cm with true / reported / adjusted "
          "poses, the ground's estimate; true poses with the true centres (the model check)")
    print("span idx  out back  range     dv    true  reported  adjusted  ground   exact")
    for key in sorted(obs):
        o = obs[key]
        if len(o) < 2:
            continue
        uv = np.array([[[u, v] for u, v, *_ in o]])
        exact = np.array([[c for _, _, c, *_ in o]])
        row = []
        for name in ("true", "reported", "adjusted"):
            if not all(name in p for *_, p in o):
                row.append(np.nan)
                continue
            cs, rs = [p[name][0] for *_, p in o], [p[name][1] for *_, p in o]
            row.append((tt.triangulate(cam, cs, rs, uv)[0][2] - true_enu[key][2]) * 100)
        cs, rs = [p["true"][0] for *_, p in o], [p["true"][1] for *_, p in o]
        check = (tt.triangulate(cam, cs, rs, exact)[0][2] - true_enu[key][2]) * 100
        g = est[np.argmin(((est[:, :2] - true_enu[key][:2]) ** 2).sum(1))] if len(est) else None
        ground = (g[2] - true_enu[key][2]) * 100 if g is not None and np.hypot(*(g[:2] - true_enu[key][:2])) < 5 else np.nan
        n_out = sum(1 for *_, out, _ in o if out)
        dv = np.mean([v - c[1] for _, v, c, *_ in o])
        rng = np.mean([r for *_, r, _, _ in o])
        print(f"{key[0]:4d} {key[2]:3d}  {n_out:3d} {len(o) - n_out:4d}  {rng:5.1f}  {dv:+5.2f}  {row[0]:+6.1f}  "
              f"{row[1]:+8.1f}  {row[2]:+8.1f}  {ground:+6.1f}  {check:+6.2f}")


def ties(source: str, render_dir: Path, camera_json: Path | None = None, sigma_px: float = 0.55,
         gate_px: float = 1.0) -> None:
    """`source`: a survey's output folder (its stored `Ties` packets and camera) or a CSV of
    `firmware/examples/ties_on_frames.rs` (then `camera_json`). The tracks scored are fixed once, with the
    true poses untouched: every observation within `gate_px` of its track's triangulation (a mismatched track
    slides along the image, so its residuals are large all along it). Selecting them again at each trial tilt
    (session 26) let 1–3 px tracks in and out of the set and bent the χ² curve: on paper seed 4, +21 ± 8 mdeg
    with the 3-px per-trial gate, +13 ± 9 with the fixed 1-px set (session 27)."""
    if camera_json is not None:
        cam = json.loads(Path(camera_json).read_text())
        tracks = _csv_tracks(Path(source))
    else:
        db = sqlite3.connect(f"file:{Path(source) / 'ground.db'}?mode=ro", uri=True)
        cam = json.loads(db.execute("SELECT header_json FROM sessions").fetchone()[0])["camera"]
        tracks = _tie_tracks(db)
    true = _true_poses(frames(render_dir))
    # Windows of consecutive rendered frames.
    windows, last = [], None
    for t, (frame, _, _) in sorted(true.items()):
        if last is None or frame != last + 1:
            windows.append([])
        windows[-1].append(t)
        last = frame

    residuals = _tilted_residuals(cam, true)
    print(f"tie tracks vs the true poses, χ² at {sigma_px} px per coordinate, tracks with every observation "
          f"within {gate_px} px at the true poses; tilt = every camera turned about x")
    for w in windows:
        times = set(w)
        inside = [tr for tr in tracks if all(t in times for t, _, _ in tr)]
        at_truth = [(tr, r) for tr in inside for r in [residuals(tr, 0.0)]
                    if r is not None and np.abs(r).max() <= gate_px]
        if len(at_truth) < 20:
            continue
        kept = [tr for tr, _ in at_truth]
        res = np.concatenate([r.reshape(-1) for _, r in at_truth])
        tilt, sigma = _preferred_tilt(residuals, kept, sigma_px)
        f0, f1 = true[w[0]][0], true[w[-1]][0]
        print(f"frames {f0}–{f1}: {len(kept)} of {len(inside)} tracks within the gate (RMS {np.sqrt((res ** 2).mean()):.3f} "
              f"px, median |r| {np.median(np.abs(res)):.3f} px), preferred tilt {tilt:+.1f} ± {sigma:.1f} mdeg")


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] in ("spacers", "curves"):
        {"spacers": spacers, "curves": curves}[sys.argv[1]](sys.argv[2])
    elif len(sys.argv) == 4 and sys.argv[1] == "curves":
        curves(sys.argv[2], Path(sys.argv[3]))
    elif len(sys.argv) == 5 and sys.argv[1] == "ties":
        ties(sys.argv[2], Path(sys.argv[3]), Path(sys.argv[4]))
    elif len(sys.argv) == 5 and sys.argv[1] == "detections":
        detections(sys.argv[2], Path(sys.argv[3]), match_px=float(sys.argv[4]))
    elif len(sys.argv) == 4 and sys.argv[1] in ("poses", "centroids", "ties", "detections", "heights"):
        {"poses": poses, "centroids": centroids, "ties": ties, "detections": detections, "heights": heights}[sys.argv[1]](
            sys.argv[2], Path(sys.argv[3]))
    else:
        sys.exit(__doc__)
