//! The camera model shared by every part of sagscope: pinhole with principal point and focal length in pixels,
//! radial (k1, k2), tangential (p1, p2) and affinity / non-orthogonality (a, b) distortion, exactly as in the
//! calibration formula of Song et al. (2023) and its Table 2.
//!
//! Conventions:
//! - Camera (optical) frame: x right, y down, z forward along the optical axis, metres.
//! - Pixel origin at the centre of the top-left pixel; u grows to the right, v downwards.
//! - The paper's coefficients are in pixel units. With x̄ = x − x0, ȳ = y − y0 and r² = x̄² + ȳ²:
//!
//!   Δx = x̄ (k1 r² + k2 r⁴) + p1 (r² + 2 x̄²) + 2 p2 x̄ ȳ + a x̄ + b ȳ
//!   Δy = ȳ (k1 r² + k2 r⁴) + p2 (r² + 2 ȳ²) + 2 p1 x̄ ȳ
//!
//!   sagscope applies Δ forwards: `observed = ideal + Δ(ideal − principal point)`, so projection is closed form and
//!   undistortion is solved by iteration (Gauss–Newton on the 2×2 Jacobian, a tested round trip).
//!
//! Relation to OpenCV's Brown model (normalised coordinates, `dist = [k1', k2', p1', p2']`): k1' = k1·f²,
//! k2' = k2·f⁴, p1' = p2·f, p2' = p1·f (the paper attaches p1 to x where OpenCV attaches p2), and a, b have no
//! OpenCV counterpart.

use nalgebra::{Matrix2, Vector2, Vector3};
use serde::{Deserialize, Serialize};

/// Smallest depth (metres along the optical axis) that [`CameraModel::project`] accepts.
pub const MIN_DEPTH_M: f64 = 1e-9;

/// Intrinsics and distortion of one camera. All coefficients in the paper's pixel units.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraModel {
    /// Image width in pixels.
    pub width_px: u32,
    /// Image height in pixels.
    pub height_px: u32,
    /// Focal length in pixels.
    pub f_px: f64,
    /// Principal point, column, pixels.
    pub x0_px: f64,
    /// Principal point, row, pixels.
    pub y0_px: f64,
    /// Radial distortion, 1/px².
    pub k1: f64,
    /// Radial distortion, 1/px⁴.
    pub k2: f64,
    /// Tangential distortion, 1/px.
    pub p1: f64,
    /// Tangential distortion, 1/px.
    pub p2: f64,
    /// Affinity (scale difference of the axes), unitless.
    pub a: f64,
    /// Non-orthogonality (shear), unitless.
    pub b: f64,
}

impl CameraModel {
    /// The DJI Phantom 4 RTK at 3840×2160, as calibrated in the paper's Table 2.
    pub const fn phantom4rtk() -> Self {
        Self {
            width_px: 3840,
            height_px: 2160,
            f_px: 2668.048,
            x0_px: 1911.867,
            y0_px: 1055.782,
            k1: 1.06e-9,
            k2: -9.60e-17,
            p1: 3.23e-7,
            p2: 9.19e-7,
            a: -3.42e-6,
            b: -0.00027,
        }
    }

    /// A distortion-free pinhole camera of the same size and focal length.
    pub const fn without_distortion(&self) -> Self {
        Self {
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            a: 0.0,
            b: 0.0,
            ..*self
        }
    }

    /// True when every parameter is finite and the geometry is usable (positive size and focal length).
    pub fn is_valid(&self) -> bool {
        let all_finite = [
            self.f_px, self.x0_px, self.y0_px, self.k1, self.k2, self.p1, self.p2, self.a, self.b,
        ]
        .iter()
        .all(|v| v.is_finite());
        all_finite && self.f_px > 0.0 && self.width_px > 0 && self.height_px > 0
    }

    /// Ideal (undistorted) pixel of a camera-frame point, or `None` behind the camera.
    pub fn pinhole(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        if p_cam.z.is_nan()
            || p_cam.z <= MIN_DEPTH_M
            || !p_cam.x.is_finite()
            || !p_cam.y.is_finite()
        {
            return None;
        }
        Some(Vector2::new(
            self.x0_px + self.f_px * p_cam.x / p_cam.z,
            self.y0_px + self.f_px * p_cam.y / p_cam.z,
        ))
    }

    /// Observed (distorted) pixel of a camera-frame point, or `None` behind the camera.
    pub fn project(&self, p_cam: &Vector3<f64>) -> Option<Vector2<f64>> {
        self.pinhole(p_cam).map(|ideal| self.distort(ideal))
    }

    /// The distortion offset Δ of the paper's formula at offset `d` = pixel − principal point.
    pub fn delta(&self, d: Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (d.x, d.y);
        let r2 = x * x + y * y;
        let radial = self.k1 * r2 + self.k2 * r2 * r2;
        Vector2::new(
            x * radial
                + self.p1 * (r2 + 2.0 * x * x)
                + 2.0 * self.p2 * x * y
                + self.a * x
                + self.b * y,
            y * radial + self.p2 * (r2 + 2.0 * y * y) + 2.0 * self.p1 * x * y,
        )
    }

    /// Jacobian of `d ↦ d + Δ(d)` (the distortion map in principal-point-centred pixels).
    pub fn distort_jacobian(&self, d: Vector2<f64>) -> Matrix2<f64> {
        let (x, y) = (d.x, d.y);
        let r2 = x * x + y * y;
        let radial = self.k1 * r2 + self.k2 * r2 * r2;
        // d(radial)/dx = (2 k1 + 4 k2 r²) x
        let dr = 2.0 * self.k1 + 4.0 * self.k2 * r2;
        let dxdx = 1.0 + radial + x * dr * x + self.p1 * 6.0 * x + 2.0 * self.p2 * y + self.a;
        let dxdy = x * dr * y + self.p1 * 2.0 * y + 2.0 * self.p2 * x + self.b;
        let dydx = y * dr * x + self.p2 * 2.0 * x + 2.0 * self.p1 * y;
        let dydy = 1.0 + radial + y * dr * y + self.p2 * 6.0 * y + 2.0 * self.p1 * x;
        Matrix2::new(dxdx, dxdy, dydx, dydy)
    }

    /// Ideal pinhole pixel → observed pixel.
    pub fn distort(&self, ideal_px: Vector2<f64>) -> Vector2<f64> {
        let pp = Vector2::new(self.x0_px, self.y0_px);
        let d = ideal_px - pp;
        ideal_px + self.delta(d)
    }

    /// Observed pixel → ideal pinhole pixel, by Gauss–Newton iteration on the distortion map.
    /// `None` when the input is not finite or the iteration does not converge to 1e-6 px.
    pub fn undistort(&self, observed_px: Vector2<f64>) -> Option<Vector2<f64>> {
        if !observed_px.x.is_finite() || !observed_px.y.is_finite() {
            return None;
        }
        let pp = Vector2::new(self.x0_px, self.y0_px);
        let target = observed_px - pp;
        let mut d = target;
        for _ in 0..30 {
            let residual = d + self.delta(d) - target;
            if residual.norm() < 1e-7 {
                return Some(d + pp);
            }
            let step = self.distort_jacobian(d).try_inverse()? * residual;
            d -= step;
            if !d.x.is_finite() || !d.y.is_finite() {
                return None;
            }
        }
        let residual = d + self.delta(d) - target;
        (residual.norm() < 1e-6).then_some(d + pp)
    }

    /// Unit viewing ray in the camera frame through an observed pixel.
    pub fn ray(&self, observed_px: Vector2<f64>) -> Option<Vector3<f64>> {
        let ideal = self.undistort(observed_px)?;
        let v = Vector3::new(
            (ideal.x - self.x0_px) / self.f_px,
            (ideal.y - self.y0_px) / self.f_px,
            1.0,
        );
        Some(v.normalize())
    }

    /// True when an observed pixel lies inside the image (pixel centres 0 ..= size − 1, half a pixel margin).
    pub fn contains(&self, px: Vector2<f64>) -> bool {
        px.x >= -0.5
            && px.y >= -0.5
            && px.x < f64::from(self.width_px) - 0.5
            && px.y < f64::from(self.height_px) - 0.5
    }

    /// True when an observed pixel lies in the outer `fraction` of the image on any side (e.g. 0.1 for the 10 %
    /// border where lens distortion is worst).
    pub fn in_border(&self, px: Vector2<f64>, fraction: f64) -> bool {
        let w = f64::from(self.width_px);
        let h = f64::from(self.height_px);
        px.x < w * fraction
            || px.x > w * (1.0 - fraction)
            || px.y < h * fraction
            || px.y > h * (1.0 - fraction)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phantom_is_valid_and_distortion_is_pixels_scale() {
        let cam = CameraModel::phantom4rtk();
        assert!(cam.is_valid());
        // At the image corner the radial term is several pixels, as expected for this lens.
        let corner = cam.distort(Vector2::new(0.0, 0.0));
        let shift = (corner - Vector2::new(0.0, 0.0)).norm();
        assert!(shift > 1.0 && shift < 40.0, "corner shift {shift}");
    }

    #[test]
    fn undistort_inverts_distort_over_the_image() {
        let cam = CameraModel::phantom4rtk();
        for iy in 0..=8 {
            for ix in 0..=8 {
                let ideal = Vector2::new(f64::from(ix) * 480.0, f64::from(iy) * 270.0);
                let observed = cam.distort(ideal);
                let back = cam.undistort(observed).expect("converges");
                assert!((back - ideal).norm() < 1e-6, "{ideal:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let cam = CameraModel::phantom4rtk();
        let d = Vector2::new(1300.0, -700.0);
        let j = cam.distort_jacobian(d);
        let h = 1e-3;
        let f = |d: Vector2<f64>| d + cam.delta(d);
        for k in 0..2 {
            let mut e = Vector2::zeros();
            e[k] = h;
            let col = (f(d + e) - f(d - e)) / (2.0 * h);
            assert!(
                (col - j.column(k)).norm() < 1e-7,
                "column {k}: {col:?} vs {:?}",
                j.column(k)
            );
        }
    }

    #[test]
    fn project_then_ray_round_trip() {
        let cam = CameraModel::phantom4rtk();
        let p = Vector3::new(12.0, -7.5, 55.0);
        let px = cam.project(&p).unwrap();
        let ray = cam.ray(px).unwrap();
        assert!((ray - p.normalize()).norm() < 1e-9);
    }

    #[test]
    fn behind_and_nan_are_rejected() {
        let cam = CameraModel::phantom4rtk();
        assert!(cam.project(&Vector3::new(0.0, 0.0, -1.0)).is_none());
        assert!(cam.project(&Vector3::new(f64::NAN, 0.0, 1.0)).is_none());
        assert!(cam.undistort(Vector2::new(f64::NAN, 1.0)).is_none());
    }

    #[test]
    fn border_flag() {
        let cam = CameraModel::phantom4rtk();
        assert!(cam.in_border(Vector2::new(100.0, 1000.0), 0.1));
        assert!(!cam.in_border(Vector2::new(1920.0, 1080.0), 0.1));
    }
}
