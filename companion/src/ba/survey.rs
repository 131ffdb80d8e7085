//! sagscope's survey camera for the bundle adjuster: one pose per keyframe (attitude `world_from_camera` and
//! centre, 6 tangent dimensions) with an RTK/IMU prior, and a shared block of a boresight correction and
//! (optionally) focal length and principal point, 6 tangent dimensions. Projection and distortion are the shared
//! [`CameraModel`]'s; this file only adds the analytic Jacobians.
//!
//! Prediction for a point `X` (ENU metres) seen by keyframe `(R, c)` with boresight correction `B`:
//! `p = Bᵀ Rᵀ (X − c)` (true camera frame), `d = f · p.xy / p.z`, `pixel = pp + d + Δ(d)`.
//! Perturbations: `R ← R exp(δθ)` (camera axes), `c ← c + δc`, `B ← B exp(δb)`, `f, x0, y0` additive.
//! Residuals are whitened by the centroid σ; priors by the reported σ.

use nalgebra::{Matrix2, Matrix3, SMatrix, SVector, UnitQuaternion, Vector2, Vector3};
use sagscope_protocol::camera::CameraModel;

use super::model::{BundleModel, Linearization, Observation, Prior};

/// A keyframe pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurveyCamera {
    /// Camera (reported axes) → world rotation.
    pub world_from_camera: UnitQuaternion<f64>,
    /// Camera centre, ENU metres.
    pub centre_m: Vector3<f64>,
}

/// The block shared by all keyframes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurveyGlobal {
    /// `reported camera ← true camera`.
    pub boresight: UnitQuaternion<f64>,
    /// Focal length, pixels.
    pub f_px: f64,
    /// Principal point column, pixels.
    pub x0_px: f64,
    /// Principal point row, pixels.
    pub y0_px: f64,
}

impl SurveyGlobal {
    /// The shared block of a camera model with no boresight correction.
    pub fn from_camera(camera: &CameraModel) -> Self {
        Self {
            boresight: UnitQuaternion::identity(),
            f_px: camera.f_px,
            x0_px: camera.x0_px,
            y0_px: camera.y0_px,
        }
    }

    /// `base` with this block's focal length and principal point.
    pub fn camera(&self, base: &CameraModel) -> CameraModel {
        CameraModel {
            f_px: self.f_px,
            x0_px: self.x0_px,
            y0_px: self.y0_px,
            ..*base
        }
    }
}

/// Prior on one pose: the reported value and its 1-σ per axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PosePrior {
    /// Reported attitude.
    pub world_from_camera: UnitQuaternion<f64>,
    /// Reported centre.
    pub centre_m: Vector3<f64>,
    /// σ of the attitude about each camera axis, radians.
    pub sigma_attitude_rad: Vector3<f64>,
    /// σ of the centre per ENU axis, metres.
    pub sigma_position_m: Vector3<f64>,
}

/// The survey model.
#[derive(Debug, Clone, PartialEq)]
pub struct SurveyModel {
    /// Distortion (and the starting intrinsics).
    pub camera: CameraModel,
    /// σ of a centroid, pixels.
    pub sigma_px: f64,
    /// One prior per camera, same order as the cameras.
    pub priors: Vec<PosePrior>,
    /// σ of the boresight prior (about zero), radians.
    pub sigma_boresight_rad: f64,
    /// σ of the calibration prior (about `camera`), pixels.
    pub sigma_calibration_px: f64,
    /// Refine the boresight correction.
    pub refine_boresight: bool,
    /// Refine focal length and principal point.
    pub refine_calibration: bool,
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

fn exp(v: Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(v)
}

impl SurveyModel {
    /// Camera-frame point (true camera axes), the prediction, and intermediate values for the Jacobian.
    fn predict(&self, cam: &SurveyCamera, g: &SurveyGlobal, x: &Vector3<f64>) -> Option<Predicted> {
        let q = cam
            .world_from_camera
            .inverse_transform_vector(&(x - cam.centre_m));
        let p = g.boresight.inverse_transform_vector(&q);
        if p.z.is_nan() || p.z <= self.min_depth() || !p.iter().all(|v| v.is_finite()) {
            return None;
        }
        let n = Vector2::new(p.x / p.z, p.y / p.z);
        let d = g.f_px * n;
        let base = g.camera(&self.camera);
        let pixel = Vector2::new(g.x0_px, g.y0_px) + d + base.delta(d);
        pixel
            .iter()
            .all(|v| v.is_finite())
            .then_some(Predicted { q, p, n, d, pixel })
    }

    fn min_depth(&self) -> f64 {
        sagscope_protocol::camera::MIN_DEPTH_M
    }
}

struct Predicted {
    q: Vector3<f64>,
    p: Vector3<f64>,
    n: Vector2<f64>,
    d: Vector2<f64>,
    pixel: Vector2<f64>,
}

impl BundleModel<6, 6> for SurveyModel {
    type Camera = SurveyCamera;
    type Global = SurveyGlobal;

    fn residual(
        &self,
        obs: &Observation,
        cam: &SurveyCamera,
        g: &SurveyGlobal,
        x: &Vector3<f64>,
    ) -> Option<Vector2<f64>> {
        let pr = self.predict(cam, g, x)?;
        Some((pr.pixel - obs.observed) / self.sigma_px)
    }

    fn linearize(
        &self,
        obs: &Observation,
        cam: &SurveyCamera,
        g: &SurveyGlobal,
        x: &Vector3<f64>,
    ) -> Option<Linearization<6, 6>> {
        let pr = self.predict(cam, g, x)?;
        let w = 1.0 / self.sigma_px;
        let base = g.camera(&self.camera);
        let jd: Matrix2<f64> = base.distort_jacobian(pr.d);
        let p = pr.p;
        let iz = 1.0 / p.z;
        let dd_dp =
            SMatrix::<f64, 2, 3>::new(iz, 0.0, -p.x * iz * iz, 0.0, iz, -p.y * iz * iz) * g.f_px;
        let dpix_dp = jd * dd_dp * w;
        let bt = g.boresight.inverse().to_rotation_matrix().into_inner();
        let rt = cam
            .world_from_camera
            .inverse()
            .to_rotation_matrix()
            .into_inner();
        let dpix_dq = dpix_dp * bt;
        let mut d_camera = SMatrix::<f64, 2, 6>::zeros();
        d_camera
            .fixed_view_mut::<2, 3>(0, 0)
            .copy_from(&(dpix_dq * skew(&pr.q)));
        d_camera
            .fixed_view_mut::<2, 3>(0, 3)
            .copy_from(&(-dpix_dq * rt));
        let d_point = dpix_dq * rt;
        let mut d_global = SMatrix::<f64, 2, 6>::zeros();
        d_global
            .fixed_view_mut::<2, 3>(0, 0)
            .copy_from(&(dpix_dp * skew(&p)));
        d_global.set_column(3, &(jd * pr.n * w));
        d_global[(0, 4)] = w;
        d_global[(1, 5)] = w;
        Some(Linearization {
            residual: (pr.pixel - obs.observed) * w,
            d_camera,
            d_point,
            d_global,
        })
    }

    fn camera_plus(&self, cam: &SurveyCamera, delta: &SVector<f64, 6>) -> SurveyCamera {
        SurveyCamera {
            world_from_camera: cam.world_from_camera * exp(delta.fixed_rows::<3>(0).into_owned()),
            centre_m: cam.centre_m + delta.fixed_rows::<3>(3),
        }
    }

    fn global_plus(&self, g: &SurveyGlobal, delta: &SVector<f64, 6>) -> SurveyGlobal {
        SurveyGlobal {
            boresight: g.boresight * exp(delta.fixed_rows::<3>(0).into_owned()),
            f_px: g.f_px + delta[3],
            x0_px: g.x0_px + delta[4],
            y0_px: g.y0_px + delta[5],
        }
    }

    fn camera_prior(&self, index: usize, cam: &SurveyCamera) -> Option<Prior<6>> {
        let pr = self.priors.get(index)?;
        let phi = (pr.world_from_camera.inverse() * cam.world_from_camera).scaled_axis();
        // ∂ log(R₀ᵀ R exp(δ)) / ∂δ ≈ J_r⁻¹(φ) ≈ I + ½ [φ]×
        let jr_inv = Matrix3::identity() + 0.5 * skew(&phi);
        let mut residual = SVector::<f64, 6>::zeros();
        let mut jacobian = SMatrix::<f64, 6, 6>::zeros();
        for a in 0..3 {
            let s_att = pr.sigma_attitude_rad[a];
            let s_pos = pr.sigma_position_m[a];
            residual[a] = phi[a] / s_att;
            residual[3 + a] = (cam.centre_m[a] - pr.centre_m[a]) / s_pos;
            for b in 0..3 {
                jacobian[(a, b)] = jr_inv[(a, b)] / s_att;
            }
            jacobian[(3 + a, 3 + a)] = 1.0 / s_pos;
        }
        Some(Prior { residual, jacobian })
    }

    fn global_prior(&self, g: &SurveyGlobal) -> Option<Prior<6>> {
        let phi = g.boresight.scaled_axis();
        let jr_inv = Matrix3::identity() + 0.5 * skew(&phi);
        let mut residual = SVector::<f64, 6>::zeros();
        let mut jacobian = SMatrix::<f64, 6, 6>::zeros();
        for a in 0..3 {
            residual[a] = phi[a] / self.sigma_boresight_rad;
            for b in 0..3 {
                jacobian[(a, b)] = jr_inv[(a, b)] / self.sigma_boresight_rad;
            }
        }
        let s = self.sigma_calibration_px;
        residual[3] = (g.f_px - self.camera.f_px) / s;
        residual[4] = (g.x0_px - self.camera.x0_px) / s;
        residual[5] = (g.y0_px - self.camera.y0_px) / s;
        jacobian[(3, 3)] = 1.0 / s;
        jacobian[(4, 4)] = 1.0 / s;
        jacobian[(5, 5)] = 1.0 / s;
        Some(Prior { residual, jacobian })
    }

    fn global_free(&self) -> [bool; 6] {
        let b = self.refine_boresight;
        let c = self.refine_calibration;
        [b, b, b, c, c, c]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn setup() -> (
        SurveyModel,
        SurveyCamera,
        SurveyGlobal,
        Vector3<f64>,
        Observation,
    ) {
        let camera = CameraModel::phantom4rtk();
        let cam = SurveyCamera {
            world_from_camera: UnitQuaternion::from_euler_angles(2.9, 0.2, 1.1),
            centre_m: Vector3::new(10.0, -4.0, 60.0),
        };
        let mut g = SurveyGlobal::from_camera(&camera);
        g.boresight = UnitQuaternion::from_euler_angles(0.01, -0.02, 0.005);
        // A point 40 m in front of the camera, off-axis so the distortion matters.
        let x =
            cam.centre_m + cam.world_from_camera * (g.boresight * Vector3::new(9.0, -6.0, 40.0));
        let model = SurveyModel {
            camera,
            sigma_px: 0.7,
            priors: vec![PosePrior {
                world_from_camera: cam.world_from_camera * exp(Vector3::new(0.01, 0.02, -0.01)),
                centre_m: cam.centre_m + Vector3::new(0.1, 0.0, -0.2),
                sigma_attitude_rad: Vector3::new(0.01, 0.01, 0.02),
                sigma_position_m: Vector3::new(0.05, 0.05, 0.1),
            }],
            sigma_boresight_rad: 0.03,
            sigma_calibration_px: 10.0,
            refine_boresight: true,
            refine_calibration: true,
        };
        let obs = Observation {
            camera: 0,
            point: 0,
            observed: Vector2::new(2500.0, 700.0),
        };
        (model, cam, g, x, obs)
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let (m, cam, g, x, obs) = setup();
        let l = m.linearize(&obs, &cam, &g, &x).unwrap();
        let h = 1e-6;
        for a in 0..6 {
            let mut d = SVector::<f64, 6>::zeros();
            d[a] = h;
            let rp = m.residual(&obs, &m.camera_plus(&cam, &d), &g, &x).unwrap();
            let gp = m.residual(&obs, &cam, &m.global_plus(&g, &d), &x).unwrap();
            d[a] = -h;
            let rm = m.residual(&obs, &m.camera_plus(&cam, &d), &g, &x).unwrap();
            let gm = m.residual(&obs, &cam, &m.global_plus(&g, &d), &x).unwrap();
            let fd = (rp - rm) / (2.0 * h);
            assert!(
                (fd - l.d_camera.column(a)).norm() < 1e-4 * (1.0 + fd.norm()),
                "camera {a}"
            );
            let fd = (gp - gm) / (2.0 * h);
            assert!(
                (fd - l.d_global.column(a)).norm() < 1e-4 * (1.0 + fd.norm()),
                "global {a}"
            );
        }
        for a in 0..3 {
            let mut e = Vector3::zeros();
            e[a] = h;
            let fd = (m.residual(&obs, &cam, &g, &(x + e)).unwrap()
                - m.residual(&obs, &cam, &g, &(x - e)).unwrap())
                / (2.0 * h);
            assert!(
                (fd - l.d_point.column(a)).norm() < 1e-4 * (1.0 + fd.norm()),
                "point {a}"
            );
        }
    }

    #[test]
    fn prior_jacobian_matches_finite_differences() {
        let (m, cam, _, _, _) = setup();
        let p = m.camera_prior(0, &cam).unwrap();
        let h = 1e-6;
        for a in 0..6 {
            let mut d = SVector::<f64, 6>::zeros();
            d[a] = h;
            let rp = m
                .camera_prior(0, &m.camera_plus(&cam, &d))
                .unwrap()
                .residual;
            d[a] = -h;
            let rm = m
                .camera_prior(0, &m.camera_plus(&cam, &d))
                .unwrap()
                .residual;
            let fd = (rp - rm) / (2.0 * h);
            // J_r⁻¹ is first order in φ: allow the second-order remainder.
            assert!(
                (fd - p.jacobian.column(a)).norm() < 2e-2 * (1.0 + fd.norm()),
                "prior {a}"
            );
        }
    }

    #[test]
    fn behind_the_camera_is_undefined() {
        let (m, cam, g, _, obs) = setup();
        let behind = cam.centre_m - cam.world_from_camera * Vector3::new(0.0, 0.0, 10.0);
        assert!(m.residual(&obs, &cam, &g, &behind).is_none());
        assert!(
            m.linearize(&obs, &cam, &g, &Vector3::new(f64::NAN, 0.0, 0.0))
                .is_none()
        );
    }
}
