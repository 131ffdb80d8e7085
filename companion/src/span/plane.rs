//! The conductor's plane (vertical, or tilted about the line by wind swing) and the 2D frame in it.
//!
//! Towers A and B fix the line's horizontal direction `u` and its left normal `n` (up × u). A spacer's lateral
//! offset `l = n·(p − A)` is modelled as `l = c0 + c1 s + c2 z` with `s = u·(p − A)` the station and `z` the ENU
//! up coordinate: `c0, c1` place the (possibly skewed) vertical plane, `c2 = tan φ` tilts it, φ being the swing
//! angle about the line. Least squares on the lateral offsets gives the c's; the 2D frame of the paper then has its
//! x axis horizontal in the plane (A → B) and its y axis in the plane, perpendicular to x, upwards.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use super::types::{SpanFrame, SpanPoint};

/// A fitted conductor plane with its 2D frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ConductorPlane {
    /// Tower A horizontal position as a 3D point at up = 0, ENU m.
    pub tower_a_m: Vector3<f64>,
    /// Horizontal unit direction A → B.
    pub u: Vector3<f64>,
    /// Horizontal unit left normal (up × u).
    pub n: Vector3<f64>,
    /// Lateral model coefficients `[c0, c1, c2]`.
    pub c: Vector3<f64>,
    /// Covariance of `c` (m², from lateral σ), zero entries where not estimated.
    pub c_covariance: Matrix3<f64>,
    /// Whether the swing (c2) was estimated.
    pub swing_estimated: bool,
    /// Origin O of the 2D frame.
    pub origin_m: Vector3<f64>,
    /// 2D x axis.
    pub e_x: Vector3<f64>,
    /// 2D y axis.
    pub e_y: Vector3<f64>,
    /// Unit normal.
    pub normal: Vector3<f64>,
    /// RMS out-of-plane distance of the points used.
    pub rms_m: f64,
}

/// Up unit vector in ENU.
const UP: Vector3<f64> = Vector3::new(0.0, 0.0, 1.0);

impl ConductorPlane {
    /// Fit the plane to the spacers of one span/phase. `tower_a`, `tower_b` are horizontal ENU positions that
    /// must differ (checked by the caller). With fewer than 4 points, too little height spread or
    /// `fit_swing == false` the plane is vertical (c2 = 0); with fewer than 2 points it also runs parallel to
    /// the line (c1 = 0); with none it passes through the tower line.
    pub fn fit(
        points: &[SpanPoint],
        tower_a: Vector2<f64>,
        tower_b: Vector2<f64>,
        fit_swing: bool,
        min_height_spread_m: f64,
    ) -> Self {
        let d = tower_b - tower_a;
        let u = Vector3::new(d.x, d.y, 0.0) / d.norm();
        let n = UP.cross(&u);
        let tower_a_m = Vector3::new(tower_a.x, tower_a.y, 0.0);
        let rows: Vec<(f64, f64, f64, f64)> = points
            .iter()
            .map(|p| {
                let r = p.position_m - tower_a_m;
                let var_l = (n.transpose() * p.covariance_m2 * n)[(0, 0)].max(1e-6);
                (u.dot(&r), p.position_m.z, n.dot(&r), 1.0 / var_l)
            })
            .collect();

        let spread = height_spread_after_trend(&rows);
        let want_swing = fit_swing && rows.len() >= 4 && spread >= min_height_spread_m;
        let mut c = Vector3::zeros();
        let mut cov = Matrix3::zeros();
        let mut swing_estimated = false;
        if want_swing && let Some((c3, cov3)) = weighted_lateral_fit::<3>(&rows) {
            c = c3;
            cov = cov3;
            swing_estimated = true;
        }
        if !swing_estimated && rows.len() >= 2 {
            if let Some((c2, cov2)) = weighted_lateral_fit::<2>(&rows) {
                c = Vector3::new(c2[0], c2[1], 0.0);
                cov.fixed_view_mut::<2, 2>(0, 0).copy_from(&cov2);
            }
        } else if !swing_estimated && rows.len() == 1 {
            c.x = rows[0].2;
        }

        let normal_raw = n - c.y * u - c.z * UP;
        let normal = normal_raw.normalize();
        let mut e_x = normal.cross(&UP).normalize();
        if e_x.dot(&u) < 0.0 {
            e_x = -e_x;
        }
        let mut e_y = e_x.cross(&normal);
        if e_y.z < 0.0 {
            e_y = -e_y;
        }
        let origin_m = tower_a_m + c.x * n;
        let mut plane = Self {
            tower_a_m,
            u,
            n,
            c,
            c_covariance: cov,
            swing_estimated,
            origin_m,
            e_x,
            e_y,
            normal,
            rms_m: 0.0,
        };
        let ss: f64 = points
            .iter()
            .map(|p| plane.out_of_plane_m(&p.position_m).powi(2))
            .sum();
        plane.rms_m = if points.is_empty() {
            0.0
        } else {
            (ss / points.len() as f64).sqrt()
        };
        plane
    }

    /// The point of the plane at station `s_m` (metres along u from tower A) and ENU up `z_m`.
    pub fn point_at(&self, s_m: f64, z_m: f64) -> Vector3<f64> {
        let l = self.c.x + self.c.y * s_m + self.c.z * z_m;
        self.tower_a_m + s_m * self.u + l * self.n + z_m * UP
    }

    /// Direction in which `point_at` moves when z grows by one metre.
    pub fn dz_direction(&self) -> Vector3<f64> {
        self.c.z * self.n + UP
    }

    /// 2D frame coordinates (x, y) of an ENU point (projected onto the plane).
    pub fn to_xy(&self, p: &Vector3<f64>) -> Vector2<f64> {
        let r = p - self.origin_m;
        Vector2::new(self.e_x.dot(&r), self.e_y.dot(&r))
    }

    /// Covariance of the 2D coordinates of a point with ENU covariance `cov`.
    pub fn xy_covariance(&self, cov: &Matrix3<f64>) -> Matrix2<f64> {
        let e = nalgebra::Matrix3x2::from_columns(&[self.e_x, self.e_y]);
        e.transpose() * cov * e
    }

    /// ENU point of 2D coordinates (x, y).
    pub fn to_enu(&self, x_m: f64, y_m: f64) -> Vector3<f64> {
        self.origin_m + x_m * self.e_x + y_m * self.e_y
    }

    /// Signed distance of an ENU point from the plane.
    pub fn out_of_plane_m(&self, p: &Vector3<f64>) -> f64 {
        self.normal.dot(&(p - self.origin_m))
    }

    /// 2D station (x) of a tower at horizontal station `s_m` along the line.
    pub fn station_x_m(&self, s_m: f64) -> f64 {
        self.to_xy(&self.point_at(s_m, 0.0)).x
    }

    /// Swing angle φ = atan(c2), radians.
    pub fn swing_angle_rad(&self) -> f64 {
        self.c.z.atan()
    }

    /// The serialisable description.
    pub fn frame(&self) -> SpanFrame {
        let sigma_c2 = self.c_covariance[(2, 2)].max(0.0).sqrt();
        let phi = self.swing_angle_rad();
        SpanFrame {
            origin_enu_m: self.origin_m.into(),
            x_axis_enu: self.e_x.into(),
            y_axis_enu: self.e_y.into(),
            normal_enu: self.normal.into(),
            swing_angle_deg: phi.to_degrees(),
            swing_sigma_deg: (sigma_c2 * phi.cos().powi(2)).to_degrees(),
            plane_rms_m: self.rms_m,
        }
    }
}

/// Standard deviation of z after removing its linear trend in s.
fn height_spread_after_trend(rows: &[(f64, f64, f64, f64)]) -> f64 {
    let n = rows.len() as f64;
    if rows.len() < 3 {
        return 0.0;
    }
    let ms = rows.iter().map(|r| r.0).sum::<f64>() / n;
    let mz = rows.iter().map(|r| r.1).sum::<f64>() / n;
    let sss: f64 = rows.iter().map(|r| (r.0 - ms).powi(2)).sum();
    let ssz: f64 = rows.iter().map(|r| (r.0 - ms) * (r.1 - mz)).sum();
    let slope = if sss > 0.0 { ssz / sss } else { 0.0 };
    let var = rows
        .iter()
        .map(|r| (r.1 - mz - slope * (r.0 - ms)).powi(2))
        .sum::<f64>()
        / n;
    var.sqrt()
}

/// Weighted least squares of l on [1, s] (N = 2) or [1, s, z] (N = 3); returns coefficients and covariance.
fn weighted_lateral_fit<const N: usize>(
    rows: &[(f64, f64, f64, f64)],
) -> Option<(nalgebra::SVector<f64, N>, nalgebra::SMatrix<f64, N, N>)> {
    let mut ata = nalgebra::SMatrix::<f64, N, N>::zeros();
    let mut atb = nalgebra::SVector::<f64, N>::zeros();
    for &(s, z, l, w) in rows {
        let mut a = nalgebra::SVector::<f64, N>::zeros();
        a[0] = 1.0;
        a[1] = s;
        if N > 2 {
            a[2] = z;
        }
        ata += w * a * a.transpose();
        atb += w * l * a;
    }
    let inv = ata.try_inverse()?;
    let c = inv * atb;
    c.iter().all(|v| v.is_finite()).then_some((c, inv))
}
