//! sagscope's survey camera for the bundle adjuster: one pose per keyframe (attitude `world_from_camera` and
//! centre, 6 tangent dimensions) with an RTK/IMU prior, and a shared block ([`GLOBAL_DIM`] tangent dimensions)
//! of a boresight correction, (optionally) focal length and principal point, and (optionally) a slowly varying
//! attitude bias: [`MAX_BIAS_KNOTS`] rotation knots in time, interpolated linearly, with a first-order
//! Gauss–Markov prior between consecutive knots. Projection and distortion are the shared [`CameraModel`]'s; this
//! file only adds the analytic Jacobians.
//!
//! Prediction for a point `X` (ENU metres) seen at time `t` by keyframe `(R, c)` with boresight correction `B`
//! and bias `β(t)`: `p = exp(β(t))ᵀ Bᵀ Rᵀ (X − c)` (true camera frame), `d = f · p.xy / p.z`,
//! `pixel = pp + d + Δ(d)`. Perturbations: `R ← R exp(δθ)` (camera axes), `c ← c + δc`, `B ← B exp(δb)`,
//! `β_k ← β_k + δβ_k`, `f, x0, y0` additive. The boresight and bias Jacobians treat `exp(β)` as commuting with
//! small rotations (β is a fraction of a degree), exact at β = 0. Residuals are whitened by the centroid σ;
//! priors by the reported σ.
//!
//! Wind swing (optional): a conductor swings about its chord (the line through its two attachments) as a rigid
//! pendulum, so a spacer seen at keyframe `k` sits at `a + R(ĉ, ψ_k)(X − a)`, `X` being its position at the
//! swing the adjustment calls zero, `a, ĉ` a point on and the direction of its chord, and `ψ_k` the swing of
//! the conductors keyframe `k` sees (its seventh tangent dimension, with a zero-mean prior). A keyframe sees one
//! span, or the ends of two where the swing moves little, so one angle per keyframe is shared by every chord.
//! Points without a chord (control points) do not swing. Only the swing's change during a track is seen; its
//! mean over the track stays in `X` (the span fit's tilted plane takes it).
//!
//! Why the bias: the reported attitude error of a real IMU/gimbal is mostly slow (a bias wandering over
//! minutes), not independent per frame. With independent per-keyframe priors only, a single pass flown in one
//! direction with a forward-oblique camera cannot tell a common tilt of its rays from a shift of the
//! triangulated points (the rays of one spacer are seen from one side only), so the spacers come out displaced
//! by the tilt times the sum of their viewing distances — about 6 cm per 0.05° at 13 m above the line.

use nalgebra::{
    DMatrix, DVector, Matrix2, Matrix3, Rotation3, SMatrix, SVector, Unit, UnitQuaternion, Vector2,
    Vector3,
};
use sagscope_protocol::camera::CameraModel;

use super::model::{BundleModel, GlobalPrior, Linearization, Observation, Prior};

/// A keyframe pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurveyCamera {
    /// Camera (reported axes) → world rotation.
    pub world_from_camera: UnitQuaternion<f64>,
    /// Camera centre, ENU metres.
    pub centre_m: Vector3<f64>,
    /// Swing of the conductors this keyframe sees about their chords, radians (0 where not modelled).
    pub swing_rad: f64,
}

/// `∂/∂X` (the rotation) and `∂/∂ψ` of a swung point's position.
pub type SwingJacobian = (Matrix3<f64>, Vector3<f64>);

/// Tangent dimensions of a keyframe: attitude (3), centre (3), swing (1).
pub const CAMERA_DIM: usize = 7;

/// The line a conductor swings about: a point on its chord and the chord's unit direction.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Chord {
    /// A point of the chord, ENU metres.
    pub anchor_m: Vector3<f64>,
    /// Unit direction of the chord.
    pub axis: Unit<Vector3<f64>>,
}

impl Chord {
    /// The chord through two attachment points; `None` when they coincide or a value is not finite.
    pub fn through(a_m: Vector3<f64>, b_m: Vector3<f64>) -> Option<Self> {
        let d = b_m - a_m;
        (a_m.iter().chain(b_m.iter()).all(|v| v.is_finite()) && d.norm() > 1e-6).then(|| Self {
            anchor_m: a_m,
            axis: Unit::new_normalize(d),
        })
    }
}

/// Largest number of attitude-bias knots (the model spreads them wider on a longer survey): the paper survey
/// (26 min) at 30 s needs 53. The solver keeps the shared block's products on the heap and each observation's
/// Jacobian by the columns it touches, so an unused knot costs little (docs/accuracy.md, session 32).
pub const MAX_BIAS_KNOTS: usize = 64;

/// Index of the first bias knot in the shared block's tangent.
const FIRST_KNOT_DIM: usize = 6;

/// Tangent dimensions of the shared block: boresight (3), f, x0, y0 (3), then 3 per bias knot.
pub const GLOBAL_DIM: usize = FIRST_KNOT_DIM + 3 * MAX_BIAS_KNOTS;

/// The block shared by all keyframes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurveyGlobal {
    /// `reported camera ← true camera` (the constant part).
    pub boresight: UnitQuaternion<f64>,
    /// Focal length, pixels.
    pub f_px: f64,
    /// Principal point column, pixels.
    pub x0_px: f64,
    /// Principal point row, pixels.
    pub y0_px: f64,
    /// Slowly varying attitude bias at each knot, rotation vectors in camera axes, radians (zero when the
    /// model has no bias knots).
    pub bias_knots_rad: [Vector3<f64>; MAX_BIAS_KNOTS],
}

impl SurveyGlobal {
    /// The shared block of a camera model with no boresight correction and no bias.
    pub fn from_camera(camera: &CameraModel) -> Self {
        Self {
            boresight: UnitQuaternion::identity(),
            f_px: camera.f_px,
            x0_px: camera.x0_px,
            y0_px: camera.y0_px,
            bias_knots_rad: [Vector3::zeros(); MAX_BIAS_KNOTS],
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
    /// Capture time, seconds from any fixed epoch (places the keyframe between two bias knots).
    pub time_s: f64,
}

/// Prior on a point whose position is known (a control point): mean and the whitening `S` with
/// `Sᵀ S = Σ⁻¹`, so the prior residual is `S (X − mean)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointPrior {
    /// Known position, ENU metres.
    pub position_m: Vector3<f64>,
    /// Whitening of its covariance (upper triangular, `Sᵀ S = Σ⁻¹`).
    pub whitening: Matrix3<f64>,
}

impl PointPrior {
    /// The prior of a point known to `covariance_m2` (ENU metres²); `None` when that is not symmetric
    /// positive definite or a value is not finite.
    pub fn new(position_m: Vector3<f64>, covariance_m2: &Matrix3<f64>) -> Option<Self> {
        if !position_m
            .iter()
            .chain(covariance_m2.iter())
            .all(|v| v.is_finite())
        {
            return None;
        }
        let info = covariance_m2.cholesky()?.inverse();
        let whitening = info.cholesky()?.l().transpose();
        whitening.iter().all(|v| v.is_finite()).then_some(Self {
            position_m,
            whitening,
        })
    }
}

/// The slowly varying attitude bias: knots every `knot_s` seconds from `start_s`, a first-order Gauss–Markov
/// prior (σ per axis, correlation time) between consecutive knots.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BiasKnots {
    /// Time of the first knot, seconds (same epoch as [`PosePrior::time_s`]).
    pub start_s: f64,
    /// Spacing of the knots, seconds (> 0).
    pub knot_s: f64,
    /// Knots in use, 2..=[`MAX_BIAS_KNOTS`].
    pub n_knots: usize,
    /// σ of the bias per axis, radians (> 0).
    pub sigma_rad: f64,
    /// Correlation time of the bias, seconds (> 0).
    pub tau_s: f64,
}

impl BiasKnots {
    /// Knots covering `[start_s, end_s]` at `knot_s` or wider (at most [`MAX_BIAS_KNOTS`]); `None` when a value
    /// is not finite and positive.
    pub fn covering(
        start_s: f64,
        end_s: f64,
        knot_s: f64,
        sigma_rad: f64,
        tau_s: f64,
    ) -> Option<Self> {
        let ok = |v: f64| v.is_finite() && v > 0.0;
        if !(start_s.is_finite() && end_s.is_finite() && ok(knot_s) && ok(sigma_rad) && ok(tau_s)) {
            return None;
        }
        let span_s = (end_s - start_s).max(0.0);
        let knot_s = knot_s.max(span_s / (MAX_BIAS_KNOTS - 1) as f64);
        let n_knots = ((span_s / knot_s).ceil() as usize + 1).clamp(2, MAX_BIAS_KNOTS);
        Some(Self {
            start_s,
            knot_s,
            n_knots,
            sigma_rad,
            tau_s,
        })
    }

    /// The two knots around `time_s` and the weight of the second (times outside clamp to the ends).
    pub fn weights(&self, time_s: f64) -> (usize, f64) {
        let f = ((time_s - self.start_s) / self.knot_s).clamp(0.0, (self.n_knots - 1) as f64);
        let k = (f.floor() as usize).min(self.n_knots - 2);
        (k, f - k as f64)
    }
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
    /// Refine the focal length alone (the principal point stays; its row is one with a camera tilt).
    pub refine_focal: bool,
    /// The slowly varying attitude bias, when modelled.
    pub bias: Option<BiasKnots>,
    /// Priors of the points with a known position (control points), by point index; points beyond the list
    /// have none.
    pub point_priors: Vec<Option<PointPrior>>,
    /// σ of the per-keyframe swing about zero, radians; `None`: the swing is not modelled (held at 0).
    pub sigma_swing_rad: Option<f64>,
    /// The chord each point swings about, by point index; points beyond the list, or without one, do not swing.
    pub point_chords: Vec<Option<Chord>>,
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

fn exp(v: Vector3<f64>) -> UnitQuaternion<f64> {
    UnitQuaternion::from_scaled_axis(v)
}

impl SurveyModel {
    /// Knot index and weight of camera `index`'s bias (`None` without a bias model).
    fn bias_weights(&self, index: usize) -> Option<(usize, f64)> {
        let b = self.bias.as_ref()?;
        let t = self.priors.get(index)?.time_s;
        Some(b.weights(t))
    }

    /// The boresight of camera `index` with the bias at its time: `B exp(β(t))`.
    pub fn camera_boresight(&self, index: usize, g: &SurveyGlobal) -> UnitQuaternion<f64> {
        match self.bias_weights(index) {
            Some((k, u)) => {
                let beta = g.bias_knots_rad[k] * (1.0 - u) + g.bias_knots_rad[k + 1] * u;
                g.boresight * exp(beta)
            }
            None => g.boresight,
        }
    }

    /// Where point `point` is when keyframe `cam` sees it: swung about its chord by the keyframe's swing,
    /// with `∂/∂X` and `∂/∂ψ` of that position (`None` for a point that does not swing).
    pub fn swung_point(
        &self,
        point: usize,
        cam: &SurveyCamera,
        x: &Vector3<f64>,
    ) -> (Vector3<f64>, Option<SwingJacobian>) {
        let chord = self
            .sigma_swing_rad
            .and(self.point_chords.get(point).copied().flatten());
        let Some(c) = chord else {
            return (*x, None);
        };
        let r = Rotation3::from_axis_angle(&c.axis, cam.swing_rad);
        let arm = r * (x - c.anchor_m);
        (c.anchor_m + arm, Some((r.into_inner(), c.axis.cross(&arm))))
    }

    /// Camera-frame point (true camera axes), the prediction, and intermediate values for the Jacobian; `x` is
    /// where the point is at this keyframe's time ([`SurveyModel::swung_point`]).
    fn predict(
        &self,
        index: usize,
        cam: &SurveyCamera,
        g: &SurveyGlobal,
        x: &Vector3<f64>,
    ) -> Option<Predicted> {
        let q = cam
            .world_from_camera
            .inverse_transform_vector(&(x - cam.centre_m));
        let boresight = self.camera_boresight(index, g);
        let p = boresight.inverse_transform_vector(&q);
        if p.z.is_nan() || p.z <= self.min_depth() || !p.iter().all(|v| v.is_finite()) {
            return None;
        }
        let n = Vector2::new(p.x / p.z, p.y / p.z);
        let d = g.f_px * n;
        let base = g.camera(&self.camera);
        let pixel = Vector2::new(g.x0_px, g.y0_px) + d + base.delta(d);
        pixel.iter().all(|v| v.is_finite()).then_some(Predicted {
            q,
            p,
            n,
            d,
            pixel,
            boresight,
        })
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
    boresight: UnitQuaternion<f64>,
}

impl BundleModel<CAMERA_DIM, GLOBAL_DIM> for SurveyModel {
    type Camera = SurveyCamera;
    type Global = SurveyGlobal;

    fn residual(
        &self,
        obs: &Observation,
        cam: &SurveyCamera,
        g: &SurveyGlobal,
        x: &Vector3<f64>,
    ) -> Option<Vector2<f64>> {
        let (x, _) = self.swung_point(obs.point, cam, x);
        let pr = self.predict(obs.camera, cam, g, &x)?;
        Some((pr.pixel - obs.observed) / (self.sigma_px * obs.sigma_scale))
    }

    fn linearize(
        &self,
        obs: &Observation,
        cam: &SurveyCamera,
        g: &SurveyGlobal,
        x: &Vector3<f64>,
    ) -> Option<Linearization<CAMERA_DIM, GLOBAL_DIM>> {
        let (x, swing) = self.swung_point(obs.point, cam, x);
        let pr = self.predict(obs.camera, cam, g, &x)?;
        let w = 1.0 / (self.sigma_px * obs.sigma_scale);
        let base = g.camera(&self.camera);
        let jd: Matrix2<f64> = base.distort_jacobian(pr.d);
        let p = pr.p;
        let iz = 1.0 / p.z;
        let dd_dp =
            SMatrix::<f64, 2, 3>::new(iz, 0.0, -p.x * iz * iz, 0.0, iz, -p.y * iz * iz) * g.f_px;
        let dpix_dp = jd * dd_dp * w;
        let bt = pr.boresight.inverse().to_rotation_matrix().into_inner();
        let rt = cam
            .world_from_camera
            .inverse()
            .to_rotation_matrix()
            .into_inner();
        let dpix_dq = dpix_dp * bt;
        let mut d_camera = SMatrix::<f64, 2, CAMERA_DIM>::zeros();
        d_camera
            .fixed_view_mut::<2, 3>(0, 0)
            .copy_from(&(dpix_dq * skew(&pr.q)));
        d_camera
            .fixed_view_mut::<2, 3>(0, 3)
            .copy_from(&(-dpix_dq * rt));
        let dpix_dx = dpix_dq * rt;
        let d_point = match swing {
            Some((r, dx_dpsi)) => {
                d_camera.set_column(6, &(dpix_dx * dx_dpsi));
                dpix_dx * r
            }
            None => dpix_dx,
        };
        let mut d_global = SMatrix::<f64, 2, GLOBAL_DIM>::zeros();
        let d_rot = dpix_dp * skew(&p);
        d_global.fixed_view_mut::<2, 3>(0, 0).copy_from(&d_rot);
        d_global.set_column(3, &(jd * pr.n * w));
        d_global[(0, 4)] = w;
        d_global[(1, 5)] = w;
        if let Some((k, u)) = self.bias_weights(obs.camera) {
            d_global
                .fixed_view_mut::<2, 3>(0, FIRST_KNOT_DIM + 3 * k)
                .copy_from(&(d_rot * (1.0 - u)));
            d_global
                .fixed_view_mut::<2, 3>(0, FIRST_KNOT_DIM + 3 * (k + 1))
                .copy_from(&(d_rot * u));
        }
        Some(Linearization {
            residual: (pr.pixel - obs.observed) * w,
            d_camera,
            d_point,
            d_global,
        })
    }

    fn point_prior(&self, index: usize, point: &Vector3<f64>) -> Option<Prior<3>> {
        let p = self.point_priors.get(index).copied().flatten()?;
        Some(Prior {
            residual: p.whitening * (point - p.position_m),
            jacobian: p.whitening,
        })
    }

    fn camera_plus(&self, cam: &SurveyCamera, delta: &SVector<f64, CAMERA_DIM>) -> SurveyCamera {
        SurveyCamera {
            world_from_camera: cam.world_from_camera * exp(delta.fixed_rows::<3>(0).into_owned()),
            centre_m: cam.centre_m + delta.fixed_rows::<3>(3),
            swing_rad: cam.swing_rad + delta[6],
        }
    }

    fn global_plus(&self, g: &SurveyGlobal, delta: &SVector<f64, GLOBAL_DIM>) -> SurveyGlobal {
        let mut bias_knots_rad = g.bias_knots_rad;
        for (k, b) in bias_knots_rad.iter_mut().enumerate() {
            *b += delta.fixed_rows::<3>(FIRST_KNOT_DIM + 3 * k);
        }
        SurveyGlobal {
            boresight: g.boresight * exp(delta.fixed_rows::<3>(0).into_owned()),
            f_px: g.f_px + delta[3],
            x0_px: g.x0_px + delta[4],
            y0_px: g.y0_px + delta[5],
            bias_knots_rad,
        }
    }

    fn camera_prior(&self, index: usize, cam: &SurveyCamera) -> Option<Prior<CAMERA_DIM>> {
        let pr = self.priors.get(index)?;
        let phi = (pr.world_from_camera.inverse() * cam.world_from_camera).scaled_axis();
        // ∂ log(R₀ᵀ R exp(δ)) / ∂δ ≈ J_r⁻¹(φ) ≈ I + ½ [φ]×
        let jr_inv = Matrix3::identity() + 0.5 * skew(&phi);
        let mut residual = SVector::<f64, CAMERA_DIM>::zeros();
        let mut jacobian = SMatrix::<f64, CAMERA_DIM, CAMERA_DIM>::zeros();
        // Not modelled, the swing has no observation and stays at 0 under a unit prior.
        let s_swing = self.sigma_swing_rad.unwrap_or(1.0);
        residual[6] = cam.swing_rad / s_swing;
        jacobian[(6, 6)] = 1.0 / s_swing;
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

    fn global_prior(&self, g: &SurveyGlobal) -> Option<GlobalPrior> {
        let phi = g.boresight.scaled_axis();
        let jr_inv = Matrix3::identity() + 0.5 * skew(&phi);
        let mut residual = DVector::<f64>::zeros(GLOBAL_DIM);
        let mut jacobian = DMatrix::<f64>::zeros(GLOBAL_DIM, GLOBAL_DIM);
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
        // Gauss–Markov bias: β₀ ~ N(0, σ²), β_k − φ β_{k−1} ~ N(0, σ²(1 − φ²)), φ = exp(−Δt/τ).
        if let Some(b) = &self.bias {
            let phi = (-b.knot_s / b.tau_s).exp();
            let s_step = b.sigma_rad * (1.0 - phi * phi).sqrt().max(1e-6);
            for k in 0..b.n_knots {
                for a in 0..3 {
                    let row = FIRST_KNOT_DIM + 3 * k + a;
                    if k == 0 {
                        residual[row] = g.bias_knots_rad[0][a] / b.sigma_rad;
                        jacobian[(row, row)] = 1.0 / b.sigma_rad;
                    } else {
                        residual[row] =
                            (g.bias_knots_rad[k][a] - phi * g.bias_knots_rad[k - 1][a]) / s_step;
                        jacobian[(row, row)] = 1.0 / s_step;
                        jacobian[(row, row - 3)] = -phi / s_step;
                    }
                }
            }
        }
        Some(GlobalPrior { residual, jacobian })
    }

    fn global_support(&self, index: usize) -> [bool; GLOBAL_DIM] {
        let mut support = [false; GLOBAL_DIM];
        support[..FIRST_KNOT_DIM].fill(true);
        if let Some((k, _)) = self.bias_weights(index) {
            support[FIRST_KNOT_DIM + 3 * k..FIRST_KNOT_DIM + 3 * (k + 2)].fill(true);
        }
        support
    }

    /// The boresight's 3×3 block; the Gauss–Markov steps couple each knot with its neighbours only.
    fn global_prior_couples(&self, a: usize, b: usize) -> bool {
        if a < FIRST_KNOT_DIM || b < FIRST_KNOT_DIM {
            return a < 3 && b < 3;
        }
        ((a - FIRST_KNOT_DIM) / 3).abs_diff((b - FIRST_KNOT_DIM) / 3) <= 1
    }

    fn global_free(&self) -> [bool; GLOBAL_DIM] {
        let b = self.refine_boresight;
        let c = self.refine_calibration;
        let knots = self.bias.map_or(0, |b| b.n_knots);
        let mut free = [false; GLOBAL_DIM];
        free[..3].fill(b);
        free[3..6].fill(c);
        free[3] |= self.refine_focal;
        free[FIRST_KNOT_DIM..FIRST_KNOT_DIM + 3 * knots].fill(true);
        free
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
            swing_rad: 0.03,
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
                time_s: 75.0,
            }],
            sigma_boresight_rad: 0.03,
            sigma_calibration_px: 10.0,
            refine_boresight: true,
            refine_calibration: true,
            refine_focal: false,
            // Knots at 0, 60, 120 s: the keyframe at 75 s lies between the second and the third.
            bias: BiasKnots::covering(0.0, 120.0, 60.0, 0.002, 120.0),
            point_priors: Vec::new(),
            sigma_swing_rad: Some(0.05),
            // The point hangs 12 m below a sloping chord and swings about it.
            point_chords: vec![Chord::through(
                x + Vector3::new(-150.0, 30.0, 10.0),
                x + Vector3::new(200.0, -40.0, 14.0),
            )],
        };
        let obs = Observation {
            camera: 0,
            point: 0,
            observed: Vector2::new(2500.0, 700.0),
            sigma_scale: 1.0,
        };
        (model, cam, g, x, obs)
    }

    /// Global-block Jacobian against central differences, to `tol` relative.
    fn check_global(
        m: &SurveyModel,
        g: &SurveyGlobal,
        cam: &SurveyCamera,
        x: &Vector3<f64>,
        tol: f64,
    ) {
        let obs = setup().4;
        let l = m.linearize(&obs, cam, g, x).unwrap();
        let h = 1e-7;
        for a in 0..GLOBAL_DIM {
            let mut d = SVector::<f64, GLOBAL_DIM>::zeros();
            d[a] = h;
            let gp = m.residual(&obs, cam, &m.global_plus(g, &d), x).unwrap();
            d[a] = -h;
            let gm = m.residual(&obs, cam, &m.global_plus(g, &d), x).unwrap();
            let fd = (gp - gm) / (2.0 * h);
            assert!(
                (fd - l.d_global.column(a)).norm() < tol * (1.0 + fd.norm()),
                "global {a}: {fd} vs {}",
                l.d_global.column(a)
            );
        }
    }

    #[test]
    fn jacobians_match_finite_differences() {
        let (m, cam, g, x, obs) = setup();
        let l = m.linearize(&obs, &cam, &g, &x).unwrap();
        let h = 1e-6;
        assert!(
            l.d_camera.column(6).norm() > 0.1,
            "the swing moves the point"
        );
        for a in 0..CAMERA_DIM {
            let mut d = SVector::<f64, CAMERA_DIM>::zeros();
            d[a] = h;
            let rp = m.residual(&obs, &m.camera_plus(&cam, &d), &g, &x).unwrap();
            d[a] = -h;
            let rm = m.residual(&obs, &m.camera_plus(&cam, &d), &g, &x).unwrap();
            let fd = (rp - rm) / (2.0 * h);
            assert!(
                (fd - l.d_camera.column(a)).norm() < 1e-4 * (1.0 + fd.norm()),
                "camera {a}"
            );
        }
        // Boresight, calibration and the two bias knots around the keyframe's time (exact at β = 0); the
        // other knots do not touch this keyframe.
        check_global(&m, &g, &cam, &x, 1e-4);
        for k in [0, 3, 4, MAX_BIAS_KNOTS - 1] {
            let col = FIRST_KNOT_DIM + 3 * k;
            assert_eq!(l.d_global.fixed_columns::<3>(col).norm(), 0.0, "knot {k}");
        }
        assert!(l.d_global.fixed_columns::<3>(FIRST_KNOT_DIM + 3).norm() > 0.0);
        assert!(l.d_global.fixed_columns::<3>(FIRST_KNOT_DIM + 6).norm() > 0.0);
        // With a bias of a few mrad the commuting approximation stays a small first-order error.
        let mut biased = g;
        biased.bias_knots_rad[1] = Vector3::new(0.003, -0.002, 0.001);
        biased.bias_knots_rad[2] = Vector3::new(-0.001, 0.002, 0.002);
        check_global(&m, &biased, &cam, &x, 1e-2);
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
        for a in 0..CAMERA_DIM {
            let mut d = SVector::<f64, CAMERA_DIM>::zeros();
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
    fn bias_prior_is_gauss_markov_and_its_jacobian_matches() {
        let (m, _, mut g, _, _) = setup();
        let b = m.bias.unwrap();
        assert_eq!((b.n_knots, b.knot_s), (3, 60.0));
        assert_eq!(b.weights(75.0), (1, 0.25));
        assert_eq!(b.weights(-5.0), (0, 0.0));
        assert_eq!(b.weights(500.0), (1, 1.0));
        // A long survey spreads its knots.
        let long =
            BiasKnots::covering(0.0, 200.0 * (MAX_BIAS_KNOTS - 1) as f64, 60.0, 0.002, 120.0)
                .unwrap();
        assert_eq!(long.n_knots, MAX_BIAS_KNOTS);
        assert!((long.knot_s - 200.0).abs() < 1e-9);
        // Below the cap the spacing asked for stands.
        let paper = BiasKnots::covering(0.0, 1560.0, 30.0, 0.002, 120.0).unwrap();
        assert_eq!((paper.n_knots, paper.knot_s), (53, 30.0));
        assert!(BiasKnots::covering(0.0, 100.0, 0.0, 0.002, 120.0).is_none());
        assert!(BiasKnots::covering(0.0, f64::NAN, 60.0, 0.002, 120.0).is_none());
        g.bias_knots_rad[0] = Vector3::new(0.001, 0.0, -0.002);
        g.bias_knots_rad[1] = Vector3::new(0.0015, 0.001, -0.001);
        let p = m.global_prior(&g).unwrap();
        let phi = (-60.0f64 / 120.0).exp();
        let step = 0.002 * (1.0 - phi * phi).sqrt();
        let k0 = FIRST_KNOT_DIM;
        assert!((p.residual[k0] - 0.5).abs() < 1e-12);
        assert!((p.residual[k0 + 3] - (0.0015 - phi * 0.001) / step).abs() < 1e-9);
        // Unused knots carry no prior and are not free.
        assert_eq!(p.residual.rows(k0 + 9, GLOBAL_DIM - k0 - 9).norm(), 0.0);
        let free = m.global_free();
        assert!(free[k0..k0 + 9].iter().all(|f| *f) && !free[k0 + 9..].iter().any(|f| *f));
        let h = 1e-7;
        for a in k0..k0 + 9 {
            let mut d = SVector::<f64, GLOBAL_DIM>::zeros();
            d[a] = h;
            let rp = m.global_prior(&m.global_plus(&g, &d)).unwrap().residual;
            d[a] = -h;
            let rm = m.global_prior(&m.global_plus(&g, &d)).unwrap().residual;
            let fd = (rp - rm) / (2.0 * h);
            assert!(
                (&fd - p.jacobian.column(a)).norm() < 1e-6 * (1.0 + fd.norm()),
                "bias {a}"
            );
        }
    }

    #[test]
    fn sigma_scale_divides_the_residual_and_every_jacobian_block() {
        let (m, cam, g, x, obs) = setup();
        let one = m.linearize(&obs, &cam, &g, &x).unwrap();
        let half = Observation {
            sigma_scale: 2.0,
            ..obs
        };
        let l = m.linearize(&half, &cam, &g, &x).unwrap();
        assert!((l.residual * 2.0 - one.residual).norm() < 1e-12);
        assert!((m.residual(&half, &cam, &g, &x).unwrap() - l.residual).norm() < 1e-12);
        assert!((l.d_camera * 2.0 - one.d_camera).norm() < 1e-9);
        assert!((l.d_point * 2.0 - one.d_point).norm() < 1e-9);
        assert!((l.d_global * 2.0 - one.d_global).norm() < 1e-9);
    }

    #[test]
    fn a_swing_turns_the_point_about_its_chord_and_nothing_else() {
        let (mut m, cam, _, x, _) = setup();
        let chord = m.point_chords[0].unwrap();
        let from_chord = |p: &Vector3<f64>| {
            let r = p - chord.anchor_m;
            (r - chord.axis.into_inner() * r.dot(&chord.axis)).norm()
        };
        let (swung, jac) = m.swung_point(0, &cam, &x);
        assert!(jac.is_some());
        // 0.03 rad about a chord about 12 m above: the point moves ≈ 0.36 m, its distance from the chord and
        // its station along it stay.
        assert!(
            ((swung - x).norm() - 0.03 * from_chord(&x)).abs() < 1e-3,
            "{}",
            (swung - x).norm()
        );
        assert!((from_chord(&swung) - from_chord(&x)).abs() < 1e-9);
        let along = |p: &Vector3<f64>| (p - chord.anchor_m).dot(&chord.axis);
        assert!((along(&swung) - along(&x)).abs() < 1e-9);
        // No chord for the point, or the swing not modelled: the point stays where it is.
        assert_eq!(m.swung_point(1, &cam, &x), (x, None));
        m.sigma_swing_rad = None;
        assert_eq!(m.swung_point(0, &cam, &x), (x, None));
        assert!(
            m.linearize(&setup().4, &cam, &setup().2, &x)
                .unwrap()
                .d_camera
                .column(6)
                .norm()
                == 0.0
        );
        assert!(Chord::through(x, x).is_none());
        assert!(Chord::through(x, Vector3::new(f64::NAN, 0.0, 0.0)).is_none());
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

    #[test]
    fn a_point_prior_whitens_by_its_covariance() {
        let cov = Matrix3::new(0.04, 0.01, 0.0, 0.01, 0.09, 0.001, 0.0, 0.001, 0.0004);
        let mean = Vector3::new(1.0, -2.0, 30.0);
        let p = PointPrior::new(mean, &cov).unwrap();
        let info = cov.try_inverse().unwrap();
        assert!((p.whitening.transpose() * p.whitening - info).norm() < 1e-6 * info.norm());
        // Its residual's squared norm is the Mahalanobis distance.
        let mut model = setup().0;
        model.point_priors = vec![None, Some(p)];
        let x = mean + Vector3::new(0.1, -0.05, 0.01);
        let r = model.point_prior(1, &x).unwrap();
        let d = x - mean;
        assert!((r.residual.norm_squared() - d.dot(&(info * d))).abs() < 1e-9);
        assert!(model.point_prior(0, &x).is_none() && model.point_prior(2, &x).is_none());
        // Not a covariance: no prior.
        assert!(PointPrior::new(mean, &Matrix3::from_diagonal_element(-1.0)).is_none());
        assert!(PointPrior::new(mean, &Matrix3::from_diagonal_element(f64::NAN)).is_none());
        assert!(PointPrior::new(Vector3::new(f64::INFINITY, 0.0, 0.0), &cov).is_none());
    }

    /// The solver's point covariances, marginal and joint, against the inverse of the dense Gauss–Newton
    /// Hessian of a small survey (five cameras on a line under priors with bias knots and a free boresight,
    /// four ground points seen by all of them).
    #[test]
    fn point_covariances_match_the_dense_inverse() {
        use crate::ba::BundleState;
        use crate::ba::solver::{SolverOptions, solve};
        use nalgebra::DMatrix;
        let camera = CameraModel::phantom4rtk();
        let down = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.3);
        let cams: Vec<SurveyCamera> = (0..5)
            .map(|k| SurveyCamera {
                world_from_camera: down * exp(Vector3::new(0.002 * k as f64, -0.001, 0.0)),
                centre_m: Vector3::new(6.0 * k as f64, 0.3 * k as f64, 50.0),
                swing_rad: 0.0,
            })
            .collect();
        let points = [
            Vector3::new(5.0, -4.0, 0.5),
            Vector3::new(12.0, 6.0, -1.0),
            Vector3::new(20.0, -2.0, 2.0),
            Vector3::new(14.0, 1.0, 8.0),
        ];
        let model = SurveyModel {
            camera,
            sigma_px: 0.8,
            priors: cams
                .iter()
                .enumerate()
                .map(|(k, c)| PosePrior {
                    world_from_camera: c.world_from_camera
                        * exp(Vector3::new(0.001, -0.002, 0.0005)),
                    centre_m: c.centre_m + Vector3::new(0.02, -0.01, 0.03),
                    sigma_attitude_rad: Vector3::repeat(0.001),
                    sigma_position_m: Vector3::new(0.02, 0.02, 0.03),
                    time_s: 10.0 * k as f64,
                })
                .collect(),
            sigma_boresight_rad: 0.002,
            sigma_calibration_px: 10.0,
            refine_boresight: true,
            refine_calibration: false,
            refine_focal: false,
            bias: BiasKnots::covering(0.0, 40.0, 20.0, 0.001, 60.0),
            point_priors: Vec::new(),
            sigma_swing_rad: None,
            point_chords: Vec::new(),
        };
        let g0 = SurveyGlobal::from_camera(&camera);
        let mut observations = Vec::new();
        for (c, cam) in cams.iter().enumerate() {
            for (p, x) in points.iter().enumerate() {
                let pixel = model.predict(c, cam, &g0, x).unwrap().pixel;
                // A little disagreement, so the solution is not the truth.
                let jitter = Vector2::new(
                    0.3 * ((c + 2 * p) % 3) as f64 - 0.3,
                    0.2 * ((c * p) % 2) as f64,
                );
                observations.push(Observation {
                    camera: c,
                    point: p,
                    observed: pixel + jitter,
                    sigma_scale: 1.0,
                });
            }
        }
        let mut state = BundleState {
            cameras: cams.clone(),
            global: g0,
            points: points.to_vec(),
        };
        let opts = SolverOptions {
            point_covariance: true,
            ..SolverOptions::default()
        };
        let summary = solve(&model, &mut state, &observations, &opts).unwrap();
        let marginal = summary.point_covariances.clone().unwrap();
        let joint = summary.point_pose_covariance.clone().unwrap();

        // Dense Hessian JᵀJ over [cameras | free globals | points] at the solution.
        let free: Vec<usize> = (0..GLOBAL_DIM)
            .filter(|&a| model.global_free()[a])
            .collect();
        let (nc, ng, np) = (cams.len() * CAMERA_DIM, free.len(), 3 * points.len());
        let n = nc + ng + np;
        let mut h = DMatrix::<f64>::zeros(n, n);
        for o in &observations {
            let (cam, x) = (&state.cameras[o.camera], &state.points[o.point]);
            let l = model.linearize(o, cam, &state.global, x).unwrap();
            let mut j = DMatrix::<f64>::zeros(2, n);
            for a in 0..CAMERA_DIM {
                j.set_column(o.camera * CAMERA_DIM + a, &l.d_camera.column(a));
            }
            for (k, &a) in free.iter().enumerate() {
                j.set_column(nc + k, &l.d_global.column(a));
            }
            for a in 0..3 {
                j.set_column(nc + ng + 3 * o.point + a, &l.d_point.column(a));
            }
            h += j.transpose() * j;
        }
        for (c, cam) in state.cameras.iter().enumerate() {
            let pr = model.camera_prior(c, cam).unwrap();
            let jj = pr.jacobian.transpose() * pr.jacobian;
            for a in 0..CAMERA_DIM {
                for b in 0..CAMERA_DIM {
                    h[(c * CAMERA_DIM + a, c * CAMERA_DIM + b)] += jj[(a, b)];
                }
            }
        }
        let pg = model.global_prior(&state.global).unwrap();
        let jj = pg.jacobian.transpose() * pg.jacobian;
        for (k, &a) in free.iter().enumerate() {
            for (l, &b) in free.iter().enumerate() {
                h[(nc + k, nc + l)] += jj[(a, b)];
            }
        }
        let cov = h.clone().try_inverse().unwrap();
        let v_inv = |i: usize| {
            // The point's own block: the inverse of its Hessian block.
            h.view((nc + ng + 3 * i, nc + ng + 3 * i), (3, 3))
                .clone_owned()
                .try_inverse()
                .unwrap()
        };
        for (i, m) in marginal.iter().enumerate() {
            let dense = cov.view((nc + ng + 3 * i, nc + ng + 3 * i), (3, 3));
            let m = m.unwrap();
            assert!(
                (m - dense).norm() < 1e-6 * dense.norm(),
                "point {i}: {m} vs {dense}"
            );
            for j in 0..points.len() {
                let dense = cov
                    .view((nc + ng + 3 * i, nc + ng + 3 * j), (3, 3))
                    .clone_owned();
                let expect = if i == j { dense - v_inv(i) } else { dense };
                let got = joint.view((3 * i, 3 * j), (3, 3));
                assert!(
                    (got - &expect).norm()
                        < 1e-6 * cov.view((nc + ng + 3 * i, nc + ng + 3 * i), (3, 3)).norm(),
                    "points {i}, {j}: {got} vs {expect}"
                );
            }
        }
        // The common pose errors are a real part of these points' errors: they correlate.
        let (a, b) = (
            joint[(2, 5)],
            (marginal[0].unwrap()[(2, 2)] * marginal[1].unwrap()[(2, 2)]).sqrt(),
        );
        assert!(
            a.abs() > 0.05 * b,
            "height correlation of points 0 and 1: {a} of {b}"
        );
    }
}
