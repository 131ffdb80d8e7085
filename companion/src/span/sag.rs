//! Sag definitions on a fitted curve between two attachment stations, with 1σ propagated from the parameter
//! covariance.
//!
//! With chord endpoints on the curve at the attachment stations `xa`, `xb` and chord slope `m`:
//! - engineering sag D = max over [xa, xb] of chord(x) − y(x), measured along the plane's y axis (vertical
//!   without swing); the maximum is where y'(x) = m (at mid-span for a parabola);
//! - the paper's perpendicular sag = D · cos β with tan β = m (distance from the chord line, perpendicular
//!   to it; same point);
//! - mid-span sag = chord − curve at (xa + xb)/2;
//! - low point = vertex y'(x) = 0, clamped to the span.
//!
//! Uncertainties: σ² = gᵀ C g with g the central-difference gradient of each quantity over the curve
//! parameters (steps scaled to the parameters' own σ), C the fit's parameter covariance.

use nalgebra::{Matrix3, Vector3};

use super::curve::Curve;
use super::plane::ConductorPlane;
use super::types::{LowPoint, SagReadout};

/// The three distances (sag, perpendicular sag, mid-span sag) and the station of the sag.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SagValues {
    /// Engineering (vertical-in-plane) sag, m.
    pub sag_m: f64,
    /// Station of the sag, m.
    pub sag_x_m: f64,
    /// Perpendicular (paper's) sag, m.
    pub perp_sag_m: f64,
    /// Mid-span sag, m.
    pub midspan_sag_m: f64,
    /// Chord slope m = tan β.
    pub chord_slope: f64,
}

/// Sag values of `curve` between stations `xa_m` < `xb_m`.
pub fn sag_values(curve: &Curve, xa_m: f64, xb_m: f64) -> SagValues {
    let ya = curve.eval(xa_m);
    let yb = curve.eval(xb_m);
    let m = (yb - ya) / (xb_m - xa_m);
    let d = |x: f64| ya + m * (x - xa_m) - curve.eval(x);
    let mut best = (0.0, xa_m);
    if let Some(xs) = curve.station_of_slope(m)
        && xs > xa_m
        && xs < xb_m
    {
        let v = d(xs);
        if v > best.0 {
            best = (v, xs);
        }
    }
    if best.0 == 0.0 {
        // Non-convex curve (hogging): report the signed chord distance at mid-span instead of zero.
        let xm = 0.5 * (xa_m + xb_m);
        best = (d(xm), xm);
    }
    let cos_beta = 1.0 / (1.0 + m * m).sqrt();
    SagValues {
        sag_m: best.0,
        sag_x_m: best.1,
        perp_sag_m: best.0 * cos_beta,
        midspan_sag_m: d(0.5 * (xa_m + xb_m)),
        chord_slope: m,
    }
}

/// 1σ of a scalar function of the curve parameters.
pub fn propagate(curve: &Curve, cov: &Matrix3<f64>, f: impl Fn(&Curve) -> f64) -> f64 {
    let p = curve.params();
    let mut g = Vector3::zeros();
    for j in 0..3 {
        let sj = cov[(j, j)].max(0.0).sqrt();
        let h = if sj > 0.0 {
            1e-3 * sj
        } else {
            1e-7 * p[j].abs().max(1e-9)
        };
        let mut pp = p;
        pp[j] += h;
        let mut pm = p;
        pm[j] -= h;
        let fp = f(&Curve::from_params(curve.kind(), &pp));
        let fm = f(&Curve::from_params(curve.kind(), &pm));
        g[j] = (fp - fm) / (2.0 * h);
    }
    let v = (g.transpose() * cov * g)[(0, 0)];
    if v.is_finite() {
        v.max(0.0).sqrt()
    } else {
        0.0
    }
}

/// The full readout of one fitted curve.
pub fn readout(
    curve: &Curve,
    cov: &Matrix3<f64>,
    xa_m: f64,
    xb_m: f64,
    plane: &ConductorPlane,
) -> SagReadout {
    let v = sag_values(curve, xa_m, xb_m);
    let sag_sigma_m = propagate(curve, cov, |c| sag_values(c, xa_m, xb_m).sag_m);
    let perp_sag_sigma_m = propagate(curve, cov, |c| sag_values(c, xa_m, xb_m).perp_sag_m);
    let midspan_sag_sigma_m = propagate(curve, cov, |c| sag_values(c, xa_m, xb_m).midspan_sag_m);
    SagReadout {
        sag_m: v.sag_m,
        sag_sigma_m,
        shared_sigma_m: 0.0,
        sag_x_m: v.sag_x_m,
        perp_sag_m: v.perp_sag_m,
        perp_sag_sigma_m,
        midspan_sag_m: v.midspan_sag_m,
        midspan_sag_sigma_m,
        chord_slope_deg: v.chord_slope.atan().to_degrees(),
        low_point: low_point(curve, xa_m, xb_m, plane),
    }
}

/// The lowest point of the curve within [xa, xb].
pub fn low_point(curve: &Curve, xa_m: f64, xb_m: f64, plane: &ConductorPlane) -> LowPoint {
    let vertex = curve.station_of_slope(0.0);
    let (x, inside) = match vertex {
        Some(x) if x > xa_m && x < xb_m => (x, true),
        _ => {
            if curve.eval(xa_m) <= curve.eval(xb_m) {
                (xa_m, false)
            } else {
                (xb_m, false)
            }
        }
    };
    let y = curve.eval(x);
    LowPoint {
        x_m: x,
        y_m: y,
        position_enu_m: plane.to_enu(x, y).into(),
        inside_span: inside,
    }
}
