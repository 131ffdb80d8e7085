"""Our camera model (Brown part: k1 k2 p1 p2, a = b = 0) against OpenCV's projectPoints / undistortPoints.

Mapping (the paper's coefficients are in pixel units and its p1/p2 attach to x/y the other way round):
OpenCV k1 = k1·f², k2 = k2·f⁴, p1 = paper p2·f, p2 = paper p1·f; a, b have no OpenCV counterpart (set to 0).
Needs: numpy, opencv-python-headless.
"""

import numpy as np
import pytest

from geometry_reference import run

cv2 = pytest.importorskip("cv2")

F, X0, Y0 = 2668.048, 1911.867, 1055.782
K1, K2, P1, P2 = 1.06e-9, -9.60e-17, 3.23e-7, 9.19e-7
K = np.array([[F, 0, X0], [0, F, Y0], [0, 0, 1]], dtype=np.float64)
DIST = np.array([K1 * F**2, K2 * F**4, P2 * F, P1 * F, 0.0], dtype=np.float64)


def camera_points():
    rng = np.random.default_rng(6)
    n = 400
    z = rng.uniform(5.0, 80.0, n)
    # Spread over the whole 3840×2160 image, corners included.
    x = rng.uniform(-0.72, 0.72, n) * z
    y = rng.uniform(-0.40, 0.40, n) * z
    return np.stack([x, y, z], axis=1)


def test_project_matches_opencv():
    pts = camera_points()
    ours = run("project-brown", pts).astype(np.float64)
    cv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, DIST)
    cv = cv.reshape(-1, 2)
    err = np.abs(ours - cv).max()
    assert err < 1e-6, f"max |ours − OpenCV| = {err} px"
    # The comparison can fail: the swapped-p mapping is what makes it agree.
    wrong = DIST.copy()
    wrong[2], wrong[3] = wrong[3], wrong[2]
    cv_wrong, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, wrong)
    assert np.abs(ours - cv_wrong.reshape(-1, 2)).max() > 0.1


def test_undistort_matches_opencv():
    pts = camera_points()
    observed = run("project-brown", pts).astype(np.float64)
    ours = run("undistort-brown", observed).astype(np.float64)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-14)
    src = observed.reshape(-1, 1, 2)
    if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x
        cv = cv2.undistortPointsIter(src, K, DIST, None, K, crit)
    else:  # OpenCV 5.x folded the iterative variant into undistortPoints
        cv = cv2.undistortPoints(src, K, DIST, None, None, K, crit)
    cv = cv.reshape(-1, 2)
    ideal = np.stack([X0 + F * pts[:, 0] / pts[:, 2], Y0 + F * pts[:, 1] / pts[:, 2]], axis=1)
    assert np.abs(ours - ideal).max() < 1e-5
    assert np.abs(ours - cv).max() < 1e-3, f"max |ours − OpenCV| = {np.abs(ours - cv).max()} px"
