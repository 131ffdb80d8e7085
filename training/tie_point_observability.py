#!/usr/bin/env python3
"""Would ground tie points hold the camera tilt that the spacers cannot? The design question behind
"an absolute tilt reference for the paper case" (docs/accuracy.md, session 23).

Model: `training/curve_observability.py`'s geometry (the paper scenario: one conductor, a parabola of sag D
between attachments 32 m above flat ground, the drone 13 m above them at `--lateral` metres from the
conductor's plane, 5 m/s, one keyframe a second, the camera 35° down along the line, f = 2668 px at
3840 × 2160), one outbound pass over one span. Unknowns: D, the two attachment heights (the ledger's σ,
5 cm), each spacer's position along the line (8 spacers, σ `--spacer-sigma-px` per image axis), and each
keyframe's attitude error (3 axes, camera frame) with the paper IMU's prior as a process: per axis the
covariance σ_b² exp(−|Δt| / τ) + σ_w² δ (bias 0.05°, τ 120 s, white 0.02°), so the prior already ties
neighbouring keyframes together as the real bias does; each keyframe's camera centre too, under the RTK's
prior as a process (1 cm horizontal, 1.5 cm vertical, τ 5 s: a baseline's direction is not exact).

Tie points: `--tie-points` N new ground points a keyframe at random image positions (their ground point
is where the pixel's ray meets the flat ground), each tracked over the next `--track` keyframes while it
stays in the image, measured with σ `--tie-sigma-px` per axis; their positions are unknowns (no prior),
eliminated point by point (Schur complement). Printed: σ(D) and the RMS over keyframes of the posterior
σ of each attitude axis (tilt = about the camera's x axis, the one that moves the spacers' heights).

    python training/tie_point_observability.py [--tie-points 0,25,100] [--track 10] [--tie-sigma-px 0.3]
"""

from __future__ import annotations

import argparse

import numpy as np

from curve_observability import F_PX, H, W, add_pass_args, camera_rotation, conductor, project, small_rotation


def process_info(n_kf: int, dt_s: float, sigma: float, tau_s: float, white: float = 0.0) -> np.ndarray:
    """Information (inverse covariance) of one axis of an error sampled every `dt_s` over `n_kf` keyframes:
    a first-order Gauss–Markov process (σ `sigma`, τ `tau_s`) plus white noise of σ `white`."""
    t = np.arange(n_kf) * dt_s
    cov = sigma**2 * np.exp(-np.abs(t[:, None] - t[None, :]) / tau_s) + white**2 * np.eye(n_kf)
    return np.linalg.inv(cov)


def ground_point(centre: np.ndarray, rot: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Where the rays of pixels `uv` (K×2, principal point at 0) from `centre` meet the ground z = 0."""
    rays = np.c_[uv / F_PX, np.ones(len(uv))] @ rot  # camera → world (rot's rows are the camera axes)
    s = -centre[2] / rays[:, 2]
    return centre + s[:, None] * rays


def study(args, lateral_m: float, n_tie: int, rng: np.random.Generator):
    span, sag = args.span_m, args.sag_m
    rot0 = camera_rotation(-args.pitch_deg, 1.0)
    height = args.attach_h_m + args.height_m
    xs = np.arange(-args.lead_m, span + 1e-9, args.speed_m_s)
    centres = [np.array([x, lateral_m, height]) for x in xs]
    n_kf = len(centres)
    spacer_x = span * (np.arange(args.spacers) + 1.0) / (args.spacers + 1.0)
    a0 = 3                   # attitude errors: a0 + 3k + axis
    c0_ = 3 + 3 * n_kf       # camera centre errors: c0_ + 3k + axis
    s0 = 3 + 6 * n_kf
    n = s0 + args.spacers
    info = np.zeros((n, n))
    eps_w, eps_p = 1e-7, 1e-4

    def rotated(ax):
        w = np.zeros(3)
        w[ax] = eps_w
        return small_rotation(w) @ rot0

    rots = [rotated(ax) for ax in range(3)]
    # Spacers: image points of a point on the conductor at an unknown position along it.
    for k, c in enumerate(centres):
        for i, x in enumerate(spacer_x):
            p = conductor(np.array([x]), span, sag, args.attach_h_m, args.attach_h_m)
            uv, ins = project(p, c, rot0)
            if not ins[0]:
                continue

            def pix(points, rot=rot0, centre=c):
                return (project(points, centre, rot)[0][0] - uv[0]) / args.spacer_sigma_px

            e = 1e-3
            cols = np.zeros((2, n))
            cols[:, 0] = pix(conductor(np.array([x]), span, sag + e, args.attach_h_m, args.attach_h_m)) / e
            cols[:, 1] = pix(conductor(np.array([x]), span, sag, args.attach_h_m + e, args.attach_h_m)) / e
            cols[:, 2] = pix(conductor(np.array([x]), span, sag, args.attach_h_m, args.attach_h_m + e)) / e
            for ax in range(3):
                cols[:, a0 + 3 * k + ax] = pix(p, rots[ax]) / eps_w
                cols[:, c0_ + 3 * k + ax] = pix(p, centre=c + e * np.eye(3)[ax]) / e
            cols[:, s0 + i] = pix(conductor(np.array([x + e]), span, sag, args.attach_h_m, args.attach_h_m)) / e
            info += cols.T @ cols
    # Tie points, each eliminated: its keyframes' attitude and centre columns get J_cᵀJ_c − J_cᵀJ_p (J_pᵀJ_p)⁻¹ J_pᵀJ_c.
    for k0, c0 in enumerate(centres):
        if n_tie == 0:
            break
        uv0 = np.c_[rng.uniform(-W / 2, W / 2, n_tie), rng.uniform(-H / 2, H / 2, n_tie)]
        points = ground_point(c0, rot0, uv0)
        frames = range(k0, min(n_kf, k0 + args.track))
        per_point = [[] for _ in range(n_tie)]  # (frame, J_att 2×3, J_pt 2×3)
        for k in frames:
            c = centres[k]
            uv, ins = project(points, c, rot0)
            if not ins.any():
                continue
            j_att = np.stack([(project(points, c, rots[ax])[0] - uv) / eps_w for ax in range(3)], 2)
            j_pt = []
            for ax in range(3):
                d = np.zeros(3)
                d[ax] = eps_p
                j_pt.append((project(points + d, c, rot0)[0] - uv) / eps_p)
            j_pt = np.stack(j_pt, 2)
            # Moving the camera by d moves the image as moving the point by −d.
            j_att = np.concatenate([j_att, -j_pt], 2)
            for j in np.nonzero(ins)[0]:
                per_point[j].append((k, j_att[j] / args.tie_sigma_px, j_pt[j] / args.tie_sigma_px))
        for obs in per_point:
            if len(obs) < 2:
                continue
            m = len(obs)
            jc = np.zeros((2 * m, 6 * m))
            jp = np.zeros((2 * m, 3))
            for r, (_, ja, jpt) in enumerate(obs):
                jc[2 * r:2 * r + 2, 6 * r:6 * r + 6] = ja
                jp[2 * r:2 * r + 2] = jpt
            hpp = jp.T @ jp + 1e-9 * np.eye(3)
            reduced = jc.T @ jc - jc.T @ jp @ np.linalg.solve(hpp, jp.T @ jc)
            idx = np.concatenate([np.r_[a0 + 3 * k + np.arange(3), c0_ + 3 * k + np.arange(3)] for k, _, _ in obs])
            info[np.ix_(idx, idx)] += reduced
    prior = np.zeros((n, n))
    prior[0, 0] = 1.0 / 100.0**2
    prior[1, 1] = prior[2, 2] = 1.0 / args.ledger_sigma_m**2
    p_att = process_info(n_kf, 1.0, np.radians(args.bias_deg), args.tau_s, np.radians(args.white_deg))
    for ax in range(3):
        idx = a0 + 3 * np.arange(n_kf) + ax
        prior[np.ix_(idx, idx)] += p_att
    for ax, sd in enumerate((args.rtk_h_m, args.rtk_h_m, args.rtk_v_m)):
        idx = c0_ + 3 * np.arange(n_kf) + ax
        prior[np.ix_(idx, idx)] += process_info(n_kf, 1.0, sd, args.rtk_tau_s)
    prior[s0:, s0:] += np.eye(args.spacers) / 100.0**2
    cov = np.linalg.inv(info + prior)
    att_sd = np.sqrt(np.diag(cov)[a0:c0_].reshape(n_kf, 3))
    return np.sqrt(cov[0, 0]), np.degrees(np.sqrt((att_sd**2).mean(0))) * 1000.0


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_pass_args(ap)
    ap.add_argument("--attach-h-m", type=float, default=32.0, help="attachment height above the ground")
    ap.add_argument("--tau-s", type=float, default=120.0)
    ap.add_argument("--white-deg", type=float, default=0.02)
    ap.add_argument("--rtk-h-m", type=float, default=0.01, help="RTK horizontal σ per axis")
    ap.add_argument("--rtk-v-m", type=float, default=0.015)
    ap.add_argument("--rtk-tau-s", type=float, default=5.0)
    ap.add_argument("--tie-points", type=lambda v: [int(x) for x in v.split(",")], default=[0, 25, 100])
    ap.add_argument("--track", type=int, default=10, help="keyframes a tie point is tracked over")
    ap.add_argument("--tie-sigma-px", type=float, default=0.3)
    ap.add_argument("--lateral", type=lambda v: [float(x) for x in v.split(",")], default=[1.5])
    ap.add_argument("--seed", type=int, default=1)
    return ap


def main() -> None:
    args = parser().parse_args()
    print(f"span {args.span_m:.0f} m, sag {args.sag_m:.1f} m (±0.5 % = {0.005 * args.sag_m:.3f} m); IMU bias "
          f"{args.bias_deg}° τ {args.tau_s:.0f} s, white {args.white_deg}°; {args.spacers} spacers at "
          f"{args.spacer_sigma_px} px; tie points tracked over {args.track} keyframes at {args.tie_sigma_px} px")
    print("| lateral | tie points / keyframe | σ(D) | σ tilt (x) | σ yaw (y) | σ roll (z) |")
    print("| --- | --- | --- | --- | --- | --- |")
    for lat in args.lateral:
        for n_tie in args.tie_points:
            s_d, s_att = study(args, lat, n_tie, np.random.default_rng(args.seed))
            print(f"| {lat:.1f} m | {n_tie} | {s_d:.4f} m | {s_att[0]:.1f} mdeg | {s_att[1]:.1f} mdeg | "
                  f"{s_att[2]:.1f} mdeg |")


if __name__ == "__main__":
    main()
