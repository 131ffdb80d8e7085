#!/usr/bin/env python3
"""How much a span's sag could be learnt from the conductor's image curves, as a function of the
flight's lateral offset from the line: the design question behind "observe the conductors as image
curves to hold the IMU's attitude bias" (docs/accuracy.md, session 20).

Model (the paper scenario's geometry, `scenarios/paper.toml`): one conductor in a vertical plane, a
parabola of sag D between attachments at the same height; the drone flies along the line 13 m above
the attachments at `lateral` metres from the conductor's plane, 5 m/s, one keyframe per second, the
camera pitched 35° down and looking along the line (pinhole, f = 2668 px, 3840 × 2160: the
phantom4rtk preset without distortion). In every keyframe the conductor is sampled every 2 m of
line where it is in the image; each sample measures only the image distance perpendicular to the
projected curve (a curve has no along-curve position), σ `--sigma-px`.

Unknowns: D, the two attachment heights (prior: the ledger's σ, 5 cm) and the camera's attitude error,
either one rotation for the whole pass (a bias that is constant while one span is flown) or one per
keyframe (a bias free to change every second), each with the IMU's prior (0.05° per axis). Printed:
σ(D) from the Fisher information, against the parabola alone with exact attitudes, and what a pitch
error of 0.05° and a 1 % sag change each move the curve perpendicular to itself (px, mean over the
samples of a mid-span keyframe). Position errors (RTK, cm) are left out: the question is the attitude.

    training/.venv/bin/python training/curve_observability.py
"""

from __future__ import annotations

import argparse

import numpy as np

F_PX = 2668.048
W, H = 3840, 2160


def camera_rotation(pitch_deg: float, heading_sign: float) -> np.ndarray:
    """Rows: the camera's x (right), y (down), z (forward) axes in world (x along the line, z up)."""
    p = np.radians(pitch_deg)
    z = np.array([heading_sign * np.cos(p), 0.0, np.sin(p)])
    x = np.array([0.0, -heading_sign, 0.0])
    y = np.cross(z, x)
    return np.stack([x, y, z])


def small_rotation(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of the rotation vector w (camera axes), exact."""
    th = np.linalg.norm(w)
    if th < 1e-15:
        return np.eye(3)
    k = w / th
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * kx @ kx


def conductor(xs: np.ndarray, span_m: float, sag_m: float, h0: float, h1: float) -> np.ndarray:
    s = xs / span_m
    z = h0 + (h1 - h0) * s - 4.0 * sag_m * s * (1.0 - s)
    return np.stack([xs, np.zeros_like(xs), z], 1)


def project(points: np.ndarray, centre: np.ndarray, rot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    q = (rot @ (points - centre).T).T
    depth = q[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = F_PX * q[:, :2] / depth[:, None]
    inside = (depth > 1.0) & (np.abs(uv[:, 0]) < W / 2) & (np.abs(uv[:, 1]) < H / 2)
    return uv, inside


def pass_keyframes(span_m: float, lateral_m: float, height_m: float, step_m: float, lead_m: float):
    """Outbound keyframe centres (looking +x) from `lead_m` before the first tower to the second."""
    xs = np.arange(-lead_m, span_m + 1e-9, step_m)
    return [np.array([x, lateral_m, height_m]) for x in xs]


def observability(span_m, sag_m, lateral_m, args, per_keyframe: bool, curves: bool = True,
                  spacers: int = 0):
    """σ(D) in metres from one outbound pass: the conductor's image curves (`curves`) and/or `spacers`
    spacers (points on the conductor at unknown positions along it, seen as image points of σ
    `--spacer-sigma-px` per axis); with exact attitudes too; and the two sensitivities at mid-span."""
    samples_x = np.arange(0.0, span_m + 1e-9, args.sample_step_m)
    base = conductor(samples_x, span_m, sag_m, 0.0, 0.0)
    spacer_x = span_m * (np.arange(spacers) + 1.0) / (spacers + 1.0)
    rot0 = camera_rotation(-args.pitch_deg, 1.0)
    centres = pass_keyframes(span_m, lateral_m, args.height_m, args.speed_m_s, args.lead_m)
    n_kf = len(centres)
    n_att = 3 * (n_kf if per_keyframe else 1)
    s0 = 3 + n_att  # unknowns: D, h0, h1, attitudes, then each spacer's position along the line
    n = s0 + spacers
    info = np.zeros((n, n))
    eps_d, eps_h, eps_w, eps_x = 1e-3, 1e-3, 1e-7, 1e-3
    mid_pitch, mid_sag = [], []

    def rotations():
        for ax in range(3):
            w = np.zeros(3)
            w[ax] = eps_w
            yield ax, small_rotation(w) @ rot0

    for k, c in enumerate(centres):
        a0 = 3 + (3 * k if per_keyframe else 0)
        uv, inside = project(base, c, rot0)
        if curves and inside.sum() >= 3:
            idx = np.nonzero(inside)[0]
            t = np.gradient(uv[idx], axis=0)
            t /= np.linalg.norm(t, axis=1, keepdims=True)
            if args.per_keyframe:
                # N samples on evenly spaced image rows, as the onboard's row scans give them
                rows = uv[idx, 1]
                pick = np.unique([np.argmin(np.abs(rows - r))
                                  for r in np.linspace(rows.min(), rows.max(), args.per_keyframe)])
                idx, t = idx[pick], t[pick]
            normal = np.stack([-t[:, 1], t[:, 0]], 1)

            def perp(points, rot):
                uv2, _ = project(points[idx], c, rot)
                return ((uv2 - uv[idx]) * normal).sum(1) / args.sigma_px

            cols = np.zeros((len(idx), n))
            cols[:, 0] = perp(conductor(samples_x, span_m, sag_m + eps_d, 0, 0), rot0) / eps_d
            cols[:, 1] = perp(conductor(samples_x, span_m, sag_m, eps_h, 0), rot0) / eps_h
            cols[:, 2] = perp(conductor(samples_x, span_m, sag_m, 0, eps_h), rot0) / eps_h
            for ax, rot in rotations():
                cols[:, a0 + ax] = perp(base, rot) / eps_w
            info += cols.T @ cols
            if abs(c[0] - span_m / 2) <= args.speed_m_s / 2:
                w = np.array([np.radians(args.bias_deg), 0.0, 0.0])
                mid_pitch.append(np.abs(perp(base, small_rotation(w) @ rot0) * args.sigma_px).mean())
                mid_sag.append(np.abs(cols[:, 0] * 0.01 * sag_m * args.sigma_px).mean())
        for i, x in enumerate(spacer_x):
            p = conductor(np.array([x]), span_m, sag_m, 0, 0)
            uv_s, ins = project(p, c, rot0)
            if not ins[0]:
                continue

            def pix(points, rot):
                return (project(points, c, rot)[0][0] - uv_s[0]) / args.spacer_sigma_px

            cols = np.zeros((2, n))
            cols[:, 0] = pix(conductor(np.array([x]), span_m, sag_m + eps_d, 0, 0), rot0) / eps_d
            cols[:, 1] = pix(conductor(np.array([x]), span_m, sag_m, eps_h, 0), rot0) / eps_h
            cols[:, 2] = pix(conductor(np.array([x]), span_m, sag_m, 0, eps_h), rot0) / eps_h
            for ax, rot in rotations():
                cols[:, a0 + ax] = pix(p, rot) / eps_w
            cols[:, s0 + i] = pix(conductor(np.array([x + eps_x]), span_m, sag_m, 0, 0), rot0) / eps_x
            info += cols.T @ cols
    prior = np.zeros(n)
    prior[0] = 1.0 / 100.0**2  # D: no prior worth the name (keeps an unobservable D invertible)
    prior[1:3] = 1.0 / args.ledger_sigma_m**2
    prior[3:s0] = 1.0 / np.radians(args.bias_deg) ** 2
    prior[s0:] = 1.0 / 100.0**2
    cov = np.linalg.inv(info + np.diag(prior))
    keep = np.r_[0:3, s0:n]
    exact = np.linalg.inv((info + np.diag(prior))[np.ix_(keep, keep)])
    return (
        np.sqrt(cov[0, 0]),
        np.sqrt(exact[0, 0]),
        float(np.mean(mid_pitch)) if mid_pitch else float("nan"),
        float(np.mean(mid_sag)) if mid_sag else float("nan"),
    )


def add_pass_args(ap: argparse.ArgumentParser) -> None:
    """The pass's geometry, spacers, attitude prior and ledger: the arguments this study shares with
    `tie_point_observability.py`."""
    ap.add_argument("--span-m", type=float, default=390.0)
    ap.add_argument("--sag-m", type=float, default=9.0)
    ap.add_argument("--height-m", type=float, default=13.0, help="flight height above the attachments")
    ap.add_argument("--pitch-deg", type=float, default=35.0, help="camera depression")
    ap.add_argument("--speed-m-s", type=float, default=5.0, help="keyframe spacing at 1 Hz")
    ap.add_argument("--lead-m", type=float, default=40.0)
    ap.add_argument("--spacers", type=int, default=8, help="spacers in the span")
    ap.add_argument("--spacer-sigma-px", type=float, default=1.0, help="a spacer centre's σ per axis")
    ap.add_argument("--bias-deg", type=float, default=0.05, help="attitude prior σ per axis (the bias)")
    ap.add_argument("--ledger-sigma-m", type=float, default=0.05)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_pass_args(ap)
    ap.add_argument("--sample-step-m", type=float, default=2.0)
    ap.add_argument("--sigma-px", type=float, default=0.5, help="perpendicular σ of one curve sample")
    ap.add_argument("--per-keyframe", type=int, default=0, metavar="N",
                    help="N curve samples per keyframe on evenly spaced image rows instead of one every "
                         "--sample-step-m of line (use a fine --sample-step-m with it)")
    ap.add_argument("--lateral", type=lambda v: [float(x) for x in v.split(",")],
                    default=[0.0, 1.5, 5.0, 10.0, 20.0])
    args = ap.parse_args()

    where = (f"{args.per_keyframe} per keyframe on evenly spaced rows" if args.per_keyframe
             else f"every {args.sample_step_m} m")
    print(f"span {args.span_m:.0f} m, sag {args.sag_m:.1f} m (±0.5 % = {0.005 * args.sag_m:.3f} m), "
          f"curve samples σ {args.sigma_px} px {where}, attitude prior "
          f"{args.bias_deg}° per axis, ledger {args.ledger_sigma_m} m; one outbound pass")
    print("| lateral offset | observed | σ(D), exact attitude | σ(D), one attitude error per pass | "
          "σ(D), one per keyframe | pitch 0.05°, px ⊥ curve | 1 % sag, px ⊥ curve |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for lat in args.lateral:
        for label, curves, spacers in [("curves", True, 0), (f"{args.spacers} spacers", False, args.spacers),
                                       ("both", True, args.spacers)]:
            s_pass, s_exact, pitch_px, sag_px = observability(args.span_m, args.sag_m, lat, args, False,
                                                              curves, spacers)
            s_kf = observability(args.span_m, args.sag_m, lat, args, True, curves, spacers)[0]
            cells = [f"{v:.4f} m" if v < 10.0 else "not observable" for v in (s_exact, s_pass, s_kf)]
            sens = f"{pitch_px:.3f} | {sag_px:.3f}" if curves else "— | —"
            print(f"| {lat:.1f} m | {label} | " + " | ".join(cells) + f" | {sens} |")

if __name__ == "__main__":
    main()
