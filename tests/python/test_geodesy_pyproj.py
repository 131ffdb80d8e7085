"""Our WGS84 geodesy (geodetic ↔ ECEF ↔ local ENU) against pyproj on points spread over the globe (mm agreement).
Needs: numpy, pyproj.
"""

import numpy as np
import pytest

from geometry_reference import run

pyproj = pytest.importorskip("pyproj")


def globe_points(n=300, seed=11):
    rng = np.random.default_rng(seed)
    lat = np.degrees(np.arcsin(rng.uniform(-1, 1, n)))
    lat[:4] = [89.9999, -89.9999, 0.0, 45.0]
    lon = rng.uniform(-180, 180, n)
    h = rng.uniform(-100.0, 9000.0, n)
    return np.stack([lat, lon, h], axis=1)


def test_geodetic_to_ecef_and_back():
    pts = globe_points()
    ours = run("ecef", pts).astype(np.float64)
    t = pyproj.Transformer.from_crs("EPSG:4979", "EPSG:4978", always_xy=True)
    x, y, z = t.transform(pts[:, 1], pts[:, 0], pts[:, 2])
    ref = np.stack([x, y, z], axis=1)
    assert np.abs(ours - ref).max() < 1e-3, np.abs(ours - ref).max()
    back = run("geodetic", ref).astype(np.float64)
    # Compare positions, not angles (longitude is ill-defined at the poles): re-project both.
    again = run("ecef", back).astype(np.float64)
    assert np.abs(again - ref).max() < 1e-3
    assert np.abs(back[:, 2] - pts[:, 2]).max() < 1e-3


@pytest.mark.parametrize("origin", [(30.5, 114.3, 25.0), (-33.9, 151.2, 40.0), (64.1, -21.9, 10.0)])
def test_enu_matches_pyproj_topocentric(origin):
    lat0, lon0, h0 = origin
    rng = np.random.default_rng(int(lat0 * 10) & 0xFFFF)
    n = 200
    # Points within ~20 km of the origin, as in a survey session, plus a few far ones.
    pts = np.stack(
        [lat0 + rng.uniform(-0.2, 0.2, n), lon0 + rng.uniform(-0.2, 0.2, n), h0 + rng.uniform(-50, 500, n)],
        axis=1,
    )
    ours = run("enu", pts, lat0, lon0, h0).astype(np.float64)
    pipe = (
        "+proj=pipeline +step +proj=unitconvert +xy_in=deg +xy_out=rad "
        "+step +proj=cart +ellps=WGS84 "
        f"+step +proj=topocentric +ellps=WGS84 +lat_0={lat0} +lon_0={lon0} +h_0={h0}"
    )
    t = pyproj.Transformer.from_pipeline(pipe)
    e, nn, u = t.transform(pts[:, 1], pts[:, 0], pts[:, 2])
    ref = np.stack([e, nn, u], axis=1)
    assert np.abs(ours - ref).max() < 1e-3, np.abs(ours - ref).max()
