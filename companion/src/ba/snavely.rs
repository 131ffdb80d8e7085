//! The Snavely camera of the BAL data sets: `P = R X + t`, `p = −P.xy / P.z`, `r(p) = 1 + k1‖p‖² + k2‖p‖⁴`,
//! `u = f · r(p) · p` (image centre as origin). Nine parameters per camera; the solver perturbs the rotation
//! on the left, `R ← exp([δθ]×) R`, and the other eight additively.

use nalgebra::{Matrix3, Rotation3, SMatrix, SVector, Vector2, Vector3};

use super::model::{BundleModel, Linearization, Observation};

/// One BAL camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnavelyCamera {
    /// World → camera rotation.
    pub rotation: Rotation3<f64>,
    /// Translation (camera frame).
    pub translation: Vector3<f64>,
    /// Focal length, pixels.
    pub f: f64,
    /// Radial coefficient of ‖p‖².
    pub k1: f64,
    /// Radial coefficient of ‖p‖⁴.
    pub k2: f64,
}

impl SnavelyCamera {
    /// From the nine BAL numbers (Rodrigues vector, translation, f, k1, k2).
    pub fn from_bal(p: &[f64; 9]) -> Self {
        Self {
            rotation: Rotation3::new(Vector3::new(p[0], p[1], p[2])),
            translation: Vector3::new(p[3], p[4], p[5]),
            f: p[6],
            k1: p[7],
            k2: p[8],
        }
    }

    /// Back to the nine BAL numbers.
    pub fn to_bal(&self) -> [f64; 9] {
        let r = self.rotation.scaled_axis();
        let t = self.translation;
        [r.x, r.y, r.z, t.x, t.y, t.z, self.f, self.k1, self.k2]
    }
}

/// The BAL model (no shared block).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SnavelyModel;

/// Smallest |P.z| for which a prediction is defined.
const MIN_ABS_DEPTH: f64 = 1e-12;

fn predict(
    cam: &SnavelyCamera,
    x: &Vector3<f64>,
) -> Option<(Vector3<f64>, Vector3<f64>, Vector2<f64>)> {
    let rx = cam.rotation * x;
    let pc = rx + cam.translation;
    if pc.z.is_nan() || pc.z.abs() <= MIN_ABS_DEPTH {
        return None;
    }
    let p = Vector2::new(-pc.x / pc.z, -pc.y / pc.z);
    Some((rx, pc, p))
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

impl BundleModel<9, 0> for SnavelyModel {
    type Camera = SnavelyCamera;
    type Global = ();

    fn residual(
        &self,
        obs: &Observation,
        cam: &SnavelyCamera,
        _: &(),
        x: &Vector3<f64>,
    ) -> Option<Vector2<f64>> {
        let (_, _, p) = predict(cam, x)?;
        let r2 = p.norm_squared();
        let d = 1.0 + r2 * (cam.k1 + cam.k2 * r2);
        let r = (cam.f * d * p - obs.observed) / obs.sigma_scale;
        r.iter().all(|v| v.is_finite()).then_some(r)
    }

    fn linearize(
        &self,
        obs: &Observation,
        cam: &SnavelyCamera,
        _: &(),
        x: &Vector3<f64>,
    ) -> Option<Linearization<9, 0>> {
        let (rx, pc, p) = predict(cam, x)?;
        let r2 = p.norm_squared();
        let d = 1.0 + r2 * (cam.k1 + cam.k2 * r2);
        let residual = cam.f * d * p - obs.observed;
        // ∂u/∂p = f (d I + p · (∂d/∂p)ᵀ), ∂d/∂p = 2 (k1 + 2 k2 r²) p
        let dd = 2.0 * (cam.k1 + 2.0 * cam.k2 * r2);
        let du_dp = cam.f * (nalgebra::Matrix2::identity() * d + p * p.transpose() * dd);
        // p = −(x/z, y/z): ∂p/∂P
        let iz = 1.0 / pc.z;
        let dp_dpc = SMatrix::<f64, 2, 3>::new(-iz, 0.0, pc.x * iz * iz, 0.0, -iz, pc.y * iz * iz);
        let du_dpc = du_dp * dp_dpc;
        let mut d_camera = SMatrix::<f64, 2, 9>::zeros();
        // ∂P/∂δθ = −[R X]×, ∂P/∂t = I
        d_camera
            .fixed_view_mut::<2, 3>(0, 0)
            .copy_from(&(du_dpc * -skew(&rx)));
        d_camera.fixed_view_mut::<2, 3>(0, 3).copy_from(&du_dpc);
        d_camera.set_column(6, &(d * p));
        d_camera.set_column(7, &(cam.f * r2 * p));
        d_camera.set_column(8, &(cam.f * r2 * r2 * p));
        let d_point = du_dpc * cam.rotation.matrix();
        let ok = residual
            .iter()
            .chain(d_camera.iter())
            .chain(d_point.iter())
            .all(|v| v.is_finite());
        let w = 1.0 / obs.sigma_scale;
        ok.then_some(Linearization {
            residual: residual * w,
            d_camera: d_camera * w,
            d_point: d_point * w,
            d_global: SMatrix::zeros(),
        })
    }

    fn camera_plus(&self, cam: &SnavelyCamera, delta: &SVector<f64, 9>) -> SnavelyCamera {
        let dr = Rotation3::new(Vector3::new(delta[0], delta[1], delta[2]));
        SnavelyCamera {
            rotation: dr * cam.rotation,
            translation: cam.translation + Vector3::new(delta[3], delta[4], delta[5]),
            f: cam.f + delta[6],
            k1: cam.k1 + delta[7],
            k2: cam.k2 + delta[8],
        }
    }

    fn global_plus(&self, _: &(), _: &SVector<f64, 0>) {}
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobian_matches_finite_differences() {
        let cam = SnavelyCamera::from_bal(&[0.1, -0.2, 0.05, 0.3, -0.1, -5.0, 500.0, -0.1, 0.02]);
        let x = Vector3::new(0.4, -0.3, 1.2);
        let obs = Observation {
            camera: 0,
            point: 0,
            observed: Vector2::new(3.0, -2.0),
            // Not 1, so the finite differences check the weighting too.
            sigma_scale: 1.7,
        };
        let m = SnavelyModel;
        let l = m.linearize(&obs, &cam, &(), &x).unwrap();
        let h = 1e-6;
        for a in 0..9 {
            let mut d = SVector::<f64, 9>::zeros();
            d[a] = h;
            let rp = m.residual(&obs, &m.camera_plus(&cam, &d), &(), &x).unwrap();
            d[a] = -h;
            let rm = m.residual(&obs, &m.camera_plus(&cam, &d), &(), &x).unwrap();
            let fd = (rp - rm) / (2.0 * h);
            let an = l.d_camera.column(a);
            assert!(
                (fd - an).norm() < 1e-5 * (1.0 + an.norm()),
                "camera {a}: {fd:?} vs {an:?}"
            );
        }
        for a in 0..3 {
            let mut e = Vector3::zeros();
            e[a] = h;
            let fd = (m.residual(&obs, &cam, &(), &(x + e)).unwrap()
                - m.residual(&obs, &cam, &(), &(x - e)).unwrap())
                / (2.0 * h);
            assert!(
                (fd - l.d_point.column(a)).norm() < 1e-5 * (1.0 + fd.norm()),
                "point {a}"
            );
        }
    }

    #[test]
    fn bal_parameters_round_trip() {
        let p = [0.1, -0.2, 0.05, 0.3, -0.1, -5.0, 500.0, -0.1, 0.02];
        let q = SnavelyCamera::from_bal(&p).to_bal();
        for (a, b) in p.iter().zip(q) {
            assert!((a - b).abs() < 1e-12);
        }
    }
}
