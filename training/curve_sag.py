#!/usr/bin/env python3
"""Each span's sag measured from the conductor samples alone, against the spacers' (docs/accuracy.md, session 22).

A survey flown with `--set onboard.conductor_samples=N` stores each keyframe's conductor centreline samples.
With the keyframes' adjusted poses held (the reports' `poses.csv`), each span's curve is a catenary through its
two attachments (the sim's ledger, exact: `truth.json`'s attachment points, which are the towers' ledger
positions and heights), its sub-conductors laid out as the bundle (`curves::bundle_offsets`) in the vertical
plane through the attachments; the drop below the chord is scaled until the samples' perpendicular distances
to the projected sub-conductors are least (a truncated quadratic at 1.5 px; a grid over ±3 % about the spacers'
sag, which also places the association: a sample within 2.5 px of one sub-conductor and no other within 2 px
more). The drop's shape is the sim's catenary scaled, which over ±3 % is the catenary family through the two
ends to well under a millimetre; beyond that no truth enters the estimate but the ledger, which a survey has
(the paper scenario's one phase hangs on the towers' axis, so the ledger's tower positions place its plane).

    python training/curve_sag.py OUT_WITH_GROUND_DB REPLAY_OUT
        OUT_WITH_GROUND_DB: the survey's folder (ground.db, truth.json); REPLAY_OUT: the folder a
        `sagscope-ground replay` of it wrote (spans.csv, poses.csv), which may be the same

Needs numpy (the training or the test venv). A few minutes a survey.
"""
from __future__ import annotations

import csv
import json
import sqlite3
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import survey_diagnostics as sd  # noqa: E402

GATE_PX = 2.5
AMBIGUITY_PX = 2.0
CUT_PX = 1.5
CLEARANCE_M = 15.0


def distances(cam: dict, rot: np.ndarray, centre: np.ndarray, wires: list[np.ndarray],
              pts: np.ndarray) -> np.ndarray:
    """Distance of each of `pts` from each projected wire (wires × points; inf for a wire out of view)."""
    out = np.full((len(wires), len(pts)), np.inf)
    for j, w in enumerate(wires):
        o = sd.segment_offsets(*sd._project(cam, centre, rot, w), pts)
        if o is not None:
            out[j] = np.linalg.norm(o[0], axis=2).min(1)
    return out


def main(rec: Path, rep: Path) -> None:
    truth = json.loads((rec / "truth.json").read_text())
    db = sqlite3.connect(f"file:{rec / 'ground.db'}?mode=ro", uri=True)
    cam = json.loads(db.execute("SELECT header_json FROM sessions").fetchone()[0])["camera"]
    samples = sd._conductor_samples(db)
    poses = np.loadtxt(rep / "poses.csv", delimiter=",", skiprows=1, ndmin=2)
    spacer_err = {int(r["span"]): float(r["error_pct"]) for r in csv.DictReader(open(rep / "spans.csv"))}
    rows = []
    for span in truth["spans"]:
        ph = span["phases"][0]
        a, b = np.array(ph["attach_a_enu"]), np.array(ph["attach_b_enu"])
        length = ph["span_m"]
        u = (b - a)[:2] / np.linalg.norm((b - a)[:2])
        right = np.array([u[1], -u[0], 0.0])
        x = np.arange(CLEARANCE_M, length - CLEARANCE_M + 1e-9, 1.0)
        # The drop's shape: a catenary through both attachments (the ledger's), of the sim's parameter; the
        # search scales it, which for ±3 % is the catenary family to well under a millimetre.
        c, x0, z0 = ph["catenary_parameter_m"], ph["low_point_x_m"], ph["low_point_enu"][2]
        chord = a[2] + (b[2] - a[2]) * x / length
        drop = chord - (z0 + c * (np.cosh((x - x0) / c) - 1))
        d_true = ph["sag_m"]
        d_spacers = d_true * (1 + spacer_err[span["span"]] / 100)
        offsets = sd.bundle_offsets(ph)

        def wires(d: float) -> list[np.ndarray]:
            centre = np.stack([a[0] + u[0] * x, a[1] + u[1] * x, chord - drop * (d / d_true)], 1)
            return [centre + dr * right + du * np.array([0.0, 0.0, 1.0]) for dr, du in offsets]

        along = (poses[:, 3:5] - a[:2]) @ u
        assoc = []  # per keyframe: (rotation, centre, its associated pixels, their sub-conductors)
        for pr in poses[(along > -60) & (along < length)]:
            pts = samples.get((int(pr[0]), int(pr[1])))
            if pts is None or len(pts) == 0:
                continue
            rot, centre = sd.quat_matrix(*pr[6:10]), pr[3:6]
            dist = distances(cam, rot, centre, wires(d_spacers), pts)
            order = np.sort(dist, 0)
            second = order[1] if len(order) > 1 else np.full(len(pts), np.inf)
            keep = (order[0] <= GATE_PX) & (second > order[0] + AMBIGUITY_PX)
            if keep.any():
                assoc.append((rot, centre, pts[keep], dist[:, keep].argmin(0)))
        n_samples = sum(len(a[2]) for a in assoc)
        if n_samples < 20:
            continue
        grid = d_spacers * (1 + np.arange(-0.03, 0.0301, 0.0005))
        cost = []
        for d in grid:
            ws = wires(d)
            # each keyframe's wires projected once, each sample's distance to its own sub-conductor
            r = np.concatenate([distances(cam, ro, ce, ws, p)[k, np.arange(len(p))] for ro, ce, p, k in assoc])
            cost.append(np.sum(np.minimum(r, CUT_PX) ** 2))
        e_curves = 100 * (grid[int(np.argmin(cost))] - d_true) / d_true
        rows.append((span["span"], n_samples, e_curves, spacer_err[span["span"]]))
        print(f"span {span['span']:2d}: {n_samples:5d} samples; sag error from the curves {e_curves:+.2f} %, "
              f"from the spacers {spacer_err[span['span']]:+.2f} %")
    r = np.array(rows)
    print(f"RMS: curves {np.sqrt(np.mean(r[:, 2] ** 2)):.2f} %, spacers {np.sqrt(np.mean(r[:, 3] ** 2)):.2f} %; "
          f"worst: curves {np.abs(r[:, 2]).max():.2f} %, spacers {np.abs(r[:, 3]).max():.2f} %")


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(Path(sys.argv[1]), Path(sys.argv[2]))
