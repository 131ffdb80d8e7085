//! WGS84 geodesy: geodetic ↔ ECEF ↔ local ENU about a survey origin.
//!
//! Every part of sagscope works in a local East-North-Up frame in metres about a WGS84 origin fixed per survey
//! session; this module is the one place that converts between that frame and latitude / longitude / ellipsoidal
//! height. `no_std`, f64, `libm` for the transcendental functions.

use libm::{atan2, cos, sin, sqrt};
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// WGS84 semi-major axis, metres.
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// WGS84 first eccentricity squared.
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);
/// WGS84 semi-minor axis, metres.
pub const WGS84_B_M: f64 = WGS84_A_M * (1.0 - WGS84_F);

/// A WGS84 geodetic position: latitude and longitude in degrees, ellipsoidal height in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Geodetic {
    /// Latitude, degrees, positive north.
    pub lat_deg: f64,
    /// Longitude, degrees, positive east.
    pub lon_deg: f64,
    /// Height above the WGS84 ellipsoid, metres.
    pub h_m: f64,
}

impl Geodetic {
    /// A checked constructor: finite values, latitude within ±90°, longitude within ±180°.
    pub fn new(lat_deg: f64, lon_deg: f64, h_m: f64) -> Option<Self> {
        let ok = lat_deg.is_finite()
            && lon_deg.is_finite()
            && h_m.is_finite()
            && (-90.0..=90.0).contains(&lat_deg)
            && (-180.0..=180.0).contains(&lon_deg);
        ok.then_some(Self {
            lat_deg,
            lon_deg,
            h_m,
        })
    }
}

/// Geodetic → Earth-centred, Earth-fixed (metres).
pub fn geodetic_to_ecef(g: &Geodetic) -> Vector3<f64> {
    let lat = g.lat_deg.to_radians();
    let lon = g.lon_deg.to_radians();
    let (sl, cl) = (sin(lat), cos(lat));
    let n = WGS84_A_M / sqrt(1.0 - WGS84_E2 * sl * sl);
    Vector3::new(
        (n + g.h_m) * cl * cos(lon),
        (n + g.h_m) * cl * sin(lon),
        (n * (1.0 - WGS84_E2) + g.h_m) * sl,
    )
}

/// Earth-centred, Earth-fixed (metres) → geodetic. Bowring's start and Newton iterations on latitude; sub-mm
/// everywhere outside the Earth's core.
pub fn ecef_to_geodetic(ecef: &Vector3<f64>) -> Geodetic {
    let (x, y, z) = (ecef.x, ecef.y, ecef.z);
    let p = sqrt(x * x + y * y);
    let lon = atan2(y, x);
    // Bowring's initial parametric latitude.
    let ep2 = WGS84_E2 / (1.0 - WGS84_E2);
    let theta = atan2(z * WGS84_A_M, p * WGS84_B_M);
    let (st, ct) = (sin(theta), cos(theta));
    let mut lat = atan2(
        z + ep2 * WGS84_B_M * st * st * st,
        p - WGS84_E2 * WGS84_A_M * ct * ct * ct,
    );
    let mut h = 0.0;
    for _ in 0..4 {
        let sl = sin(lat);
        let n = WGS84_A_M / sqrt(1.0 - WGS84_E2 * sl * sl);
        let cl = cos(lat);
        h = if cl.abs() > 1e-10 {
            p / cl - n
        } else {
            z.abs() - WGS84_B_M
        };
        lat = atan2(z, p * (1.0 - WGS84_E2 * n / (n + h)));
    }
    Geodetic {
        lat_deg: lat.to_degrees(),
        lon_deg: lon.to_degrees(),
        h_m: h,
    }
}

/// Rotation taking ECEF vectors into the ENU axes at a geodetic position.
pub fn enu_from_ecef_rotation(origin: &Geodetic) -> Matrix3<f64> {
    let lat = origin.lat_deg.to_radians();
    let lon = origin.lon_deg.to_radians();
    let (sl, cl) = (sin(lat), cos(lat));
    let (so, co) = (sin(lon), cos(lon));
    Matrix3::new(-so, co, 0.0, -sl * co, -sl * so, cl, cl * co, cl * so, sl)
}

/// A local East-North-Up frame about a WGS84 origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    origin: Geodetic,
    origin_ecef: Vector3<f64>,
    enu_from_ecef: Matrix3<f64>,
}

impl LocalFrame {
    /// The ENU frame about `origin`.
    pub fn new(origin: Geodetic) -> Self {
        Self {
            origin,
            origin_ecef: geodetic_to_ecef(&origin),
            enu_from_ecef: enu_from_ecef_rotation(&origin),
        }
    }

    /// The geodetic origin of this frame.
    pub fn origin(&self) -> Geodetic {
        self.origin
    }

    /// The ECEF → ENU rotation of this frame.
    pub fn enu_from_ecef_rotation(&self) -> Matrix3<f64> {
        self.enu_from_ecef
    }

    /// ECEF (metres) → ENU (metres).
    pub fn ecef_to_enu(&self, ecef: &Vector3<f64>) -> Vector3<f64> {
        self.enu_from_ecef * (ecef - self.origin_ecef)
    }

    /// ENU (metres) → ECEF (metres).
    pub fn enu_to_ecef(&self, enu: &Vector3<f64>) -> Vector3<f64> {
        self.enu_from_ecef.transpose() * enu + self.origin_ecef
    }

    /// Geodetic → ENU (metres).
    pub fn to_enu(&self, g: &Geodetic) -> Vector3<f64> {
        self.ecef_to_enu(&geodetic_to_ecef(g))
    }

    /// ENU (metres) → geodetic.
    pub fn to_geodetic(&self, enu: &Vector3<f64>) -> Geodetic {
        ecef_to_geodetic(&self.enu_to_ecef(enu))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ecef_round_trip_over_the_globe() {
        for lat in [-89.9, -60.0, -33.3, 0.0, 12.5, 45.0, 71.0, 89.99] {
            for lon in [-179.9, -90.0, 0.0, 33.0, 114.3, 180.0] {
                for h in [-100.0, 0.0, 80.0, 10_000.0] {
                    let g = Geodetic::new(lat, lon, h).unwrap();
                    let back = ecef_to_geodetic(&geodetic_to_ecef(&g));
                    let d = (geodetic_to_ecef(&back) - geodetic_to_ecef(&g)).norm();
                    assert!(d < 1e-4, "{g:?} -> {back:?}: {d} m");
                }
            }
        }
    }

    #[test]
    fn known_ecef_value() {
        // Equator, prime meridian, on the ellipsoid.
        let e = geodetic_to_ecef(&Geodetic::new(0.0, 0.0, 0.0).unwrap());
        assert!((e - Vector3::new(WGS84_A_M, 0.0, 0.0)).norm() < 1e-9);
        // North pole.
        let p = geodetic_to_ecef(&Geodetic::new(90.0, 0.0, 0.0).unwrap());
        assert!((p.z - WGS84_B_M).abs() < 1e-6);
    }

    #[test]
    fn enu_axes_point_east_north_up() {
        let origin = Geodetic::new(30.5, 114.3, 80.0).unwrap();
        let frame = LocalFrame::new(origin);
        let up = frame.to_enu(&Geodetic {
            h_m: 180.0,
            ..origin
        });
        assert!((up - Vector3::new(0.0, 0.0, 100.0)).norm() < 1e-6);
        let north = frame.to_enu(&Geodetic {
            lat_deg: 30.501,
            ..origin
        });
        assert!(north.y > 110.0 && north.x.abs() < 1e-6);
        let east = frame.to_enu(&Geodetic {
            lon_deg: 114.301,
            ..origin
        });
        assert!(east.x > 90.0 && east.y.abs() < 0.01);
        let p = Vector3::new(1234.5, -2345.6, 55.5);
        let back = frame.to_enu(&frame.to_geodetic(&p));
        assert!((back - p).norm() < 1e-6);
    }

    #[test]
    fn checked_constructor_rejects_bad_values() {
        assert!(Geodetic::new(f64::NAN, 0.0, 0.0).is_none());
        assert!(Geodetic::new(91.0, 0.0, 0.0).is_none());
        assert!(Geodetic::new(0.0, 181.0, 0.0).is_none());
    }
}
