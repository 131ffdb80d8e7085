"""The tie-point tools of issue 8's tilt study (docs/accuracy.md, session 23).

* `training/tie_point_observability.py`: ground tie points hold the camera tilt the spacers cannot — with
  25 tie points a keyframe at 0.5 px tracked over 5 keyframes the tilt's posterior σ falls to under half of
  the spacers-only one, and σ(D) by a quarter at least; none changes nothing.
* `training/tie_tracks.py`: tracks made with the camera model from known points and poses are triangulated
  back to the points, and a known tilt error put into the listed poses is refitted to within 0.1 mdeg.

Needs: numpy.
"""

import pathlib
import sys

import numpy as np
import pytest

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "training"))
import tie_point_observability as tpo  # noqa: E402
import tie_tracks as tt  # noqa: E402


def study_args(*extra):
    """The script's defaults (the paper geometry and IMU), tracks of 5 keyframes at 0.5 px."""
    return tpo.parser().parse_args(["--track", "5", "--tie-sigma-px", "0.5", *extra])


def test_tie_points_hold_the_tilt():
    args = study_args()
    sd0, att0 = tpo.study(args, 1.5, 0, np.random.default_rng(1))
    sd, att = tpo.study(args, 1.5, 25, np.random.default_rng(1))
    assert att[0] < 0.5 * att0[0], (att0, att)
    assert sd < 0.75 * sd0, (sd0, sd)
    # Without tie points the prior and the spacers alone: the tilt stays near the IMU's 50 mdeg bias.
    assert 10.0 < att0[0] < 50.0


def test_useless_tie_points_change_nothing():
    args = study_args("--tie-sigma-px", "1e6")
    sd0, att0 = tpo.study(args, 1.5, 0, np.random.default_rng(1))
    sd, att = tpo.study(args, 1.5, 10, np.random.default_rng(1))
    assert sd == pytest.approx(sd0, rel=1e-3) and att[0] == pytest.approx(att0[0], rel=1e-3)


def synthetic_pass(n_frames=5, n_points=60, seed=3):
    rng = np.random.default_rng(seed)
    cam = tt.PHANTOM4RTK
    # Camera 45 m up, looking along +x 35° down (`camera_rotation`'s rows are the camera axes in the world).
    world_from_camera = tpo.camera_rotation(-35.0, 1.0).T
    centres = [np.array([5.0 * k, 0.0, 45.0]) for k in range(n_frames)]
    points = np.c_[rng.uniform(40, 150, n_points), rng.uniform(-40, 40, n_points), rng.uniform(-2, 2, n_points)]
    tracks = np.stack([tt._project(cam, c, world_from_camera, points)[0] for c in centres], 1)
    return cam, centres, world_from_camera, points, tracks


def test_tracks_triangulate_back_to_their_points():
    cam, centres, rot, points, tracks = synthetic_pass()
    est = tt.triangulate(cam, centres, [rot] * len(centres), tracks)
    np.testing.assert_allclose(est, points, atol=1e-4)


def test_a_known_tilt_error_is_refitted():
    cam, centres, rot, points, tracks = synthetic_pass()
    # The listed poses are off by a tilt (camera x) growing 10 mdeg a frame; the images are the truth's.
    errs = [np.radians(0.01 * k) for k in range(len(centres))]
    listed = [rot @ tt.small_rotation(np.array([-e, 0.0, 0.0])) for e in errs]
    # A loose prior: noise-free tracks of a known-centre pass fix every frame's tilt, the common one too.
    w, _, res, keep = tt.refit_attitudes(cam, centres, listed, tracks, iterations=8, prior_deg=10.0)
    assert keep.all()
    assert np.sqrt((res**2).mean()) < 1e-3
    np.testing.assert_allclose(np.degrees(w) * 1e3, [[10.0 * k, 0.0, 0.0] for k in range(len(centres))], atol=0.1)
    # Under the IMU's 0.05° prior the common tilt is only weakly held (the prior takes part of it), the
    # frame-to-frame differences are (a tracker's drift is what the refit would take for attitude).
    w, _, _, _ = tt.refit_attitudes(cam, centres, listed, tracks)
    steps = np.diff(np.degrees(w[:, 0]) * 1e3)
    assert np.all((steps > 7.0) & (steps < 10.5)), steps
