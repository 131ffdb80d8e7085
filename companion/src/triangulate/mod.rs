//! Multi-view triangulation: the linear multi-view midpoint (least-squares point closest to every ray), then
//! Gauss–Newton refinement of the reprojection error through the full camera model, with gates as parameters.
//! Degenerate input (fewer than two views, NaN, parallel rays, points behind a camera) is a typed error.

use nalgebra::{Matrix3, Vector2, Vector3};
use sagscope_protocol::camera::CameraModel;

use crate::geometry::{Pose, project_with_jacobian, ray_angle_rad};

/// Acceptance gates and iteration cap.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulationGates {
    /// The widest angle between any two rays must reach this, degrees.
    pub min_ray_angle_deg: f64,
    /// The point must be at least this far in front of every camera, metres.
    pub min_depth_m: f64,
    /// Every view's reprojection error must stay below this, pixels.
    pub max_reprojection_px: f64,
    /// Gauss–Newton iteration cap.
    pub max_iterations: usize,
    /// σ of an observation, pixels (scales the returned covariance).
    pub sigma_px: f64,
}

impl Default for TriangulationGates {
    fn default() -> Self {
        Self {
            min_ray_angle_deg: 2.0,
            min_depth_m: 1.0,
            max_reprojection_px: 4.0,
            max_iterations: 10,
            sigma_px: 1.0,
        }
    }
}

/// One view of the point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Camera pose.
    pub pose: Pose,
    /// Observed (distorted) pixel.
    pub observed_px: Vector2<f64>,
}

/// A triangulated point.
#[derive(Debug, Clone, PartialEq)]
pub struct Triangulated {
    /// Position, world metres.
    pub position_m: Vector3<f64>,
    /// Covariance from the refinement's normal equations (poses taken as exact), m².
    pub covariance_m2: Matrix3<f64>,
    /// Reprojection error per view, pixels.
    pub errors_px: Vec<f64>,
    /// RMS of `errors_px`.
    pub rms_px: f64,
    /// Widest angle between two rays, degrees.
    pub max_ray_angle_deg: f64,
    /// The linear (midpoint) solution before refinement.
    pub linear_m: Vector3<f64>,
}

/// Why a point could not be triangulated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TriangulateError {
    /// Fewer than two views.
    #[error("{views} view(s): at least two are needed")]
    TooFewViews {
        /// Views given.
        views: usize,
    },
    /// A pose or pixel is not finite, or a pixel cannot be undistorted.
    #[error("view {view}: non-finite pose or pixel")]
    NonFinite {
        /// Offending view.
        view: usize,
    },
    /// The rays are (nearly) parallel.
    #[error("rays nearly parallel: widest angle {max_angle_deg:.3}° < {min_angle_deg}°")]
    ParallelRays {
        /// Widest angle found.
        max_angle_deg: f64,
        /// The gate.
        min_angle_deg: f64,
    },
    /// The solution is behind or too close to a camera.
    #[error("view {view}: depth {depth_m:.3} m below the gate {min_depth_m} m")]
    BehindCamera {
        /// Offending view.
        view: usize,
        /// Depth found.
        depth_m: f64,
        /// The gate.
        min_depth_m: f64,
    },
    /// A view's reprojection error exceeds the gate.
    #[error("view {view}: reprojection error {error_px:.2} px above the gate {max_px} px")]
    ReprojectionTooLarge {
        /// Offending (worst) view.
        view: usize,
        /// Its error.
        error_px: f64,
        /// The gate.
        max_px: f64,
    },
}

/// Linear multi-view midpoint: `argmin Σ ‖(I − dᵢdᵢᵀ)(X − cᵢ)‖²`. Returns the point and the widest ray angle.
pub fn midpoint(
    camera: &CameraModel,
    views: &[View],
) -> Result<(Vector3<f64>, f64), TriangulateError> {
    if views.len() < 2 {
        return Err(TriangulateError::TooFewViews { views: views.len() });
    }
    let mut rays = Vec::with_capacity(views.len());
    for (i, v) in views.iter().enumerate() {
        if !v.pose.is_finite() || !v.observed_px.iter().all(|x| x.is_finite()) {
            return Err(TriangulateError::NonFinite { view: i });
        }
        let d = v
            .pose
            .ray_world(camera, v.observed_px)
            .ok_or(TriangulateError::NonFinite { view: i })?;
        rays.push(d);
    }
    let mut max_angle = 0.0f64;
    for i in 0..rays.len() {
        for j in i + 1..rays.len() {
            max_angle = max_angle.max(ray_angle_rad(&rays[i], &rays[j]));
        }
    }
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (v, d) in views.iter().zip(&rays) {
        let p = Matrix3::identity() - d * d.transpose();
        a += p;
        b += p * v.pose.centre_m;
    }
    let x = a
        .try_inverse()
        .map(|ai| ai * b)
        .filter(|x| x.iter().all(|v| v.is_finite()));
    match x {
        Some(x) if max_angle > 1e-9 => Ok((x, max_angle.to_degrees())),
        _ => Err(TriangulateError::ParallelRays {
            max_angle_deg: max_angle.to_degrees(),
            min_angle_deg: 0.0,
        }),
    }
}

/// Triangulate and refine one point, applying every gate.
pub fn triangulate(
    camera: &CameraModel,
    views: &[View],
    gates: &TriangulationGates,
) -> Result<Triangulated, TriangulateError> {
    let (linear, max_angle_deg) = midpoint(camera, views).map_err(|e| match e {
        TriangulateError::ParallelRays { max_angle_deg, .. } => TriangulateError::ParallelRays {
            max_angle_deg,
            min_angle_deg: gates.min_ray_angle_deg,
        },
        other => other,
    })?;
    if max_angle_deg < gates.min_ray_angle_deg {
        return Err(TriangulateError::ParallelRays {
            max_angle_deg,
            min_angle_deg: gates.min_ray_angle_deg,
        });
    }
    check_depth(views, &linear, gates)?;
    let mut x = linear;
    let mut cost = reprojection_cost(camera, views, &x).unwrap_or(f64::INFINITY);
    let mut lambda = 1e-6;
    for _ in 0..gates.max_iterations {
        let Some((h, g)) = normal_equations(camera, views, &x) else {
            break;
        };
        let mut accepted = false;
        for _ in 0..8 {
            let damped = h + Matrix3::from_diagonal(&h.diagonal()) * lambda;
            let Some(step) = damped.cholesky().map(|c| c.solve(&-g)) else {
                lambda *= 10.0;
                continue;
            };
            let trial = x + step;
            match reprojection_cost(camera, views, &trial) {
                Some(c) if c <= cost => {
                    let small = step.norm() < 1e-9 * (1.0 + x.norm());
                    x = trial;
                    cost = c;
                    lambda = (lambda * 0.1).max(1e-12);
                    accepted = !small;
                    break;
                }
                _ => lambda *= 10.0,
            }
        }
        if !accepted {
            break;
        }
    }
    check_depth(views, &x, gates)?;
    let mut errors = Vec::with_capacity(views.len());
    for v in views {
        let (px, _) =
            project_with_jacobian(camera, &v.pose, &x).ok_or(TriangulateError::BehindCamera {
                view: errors.len(),
                depth_m: v.pose.to_camera(&x).z,
                min_depth_m: gates.min_depth_m,
            })?;
        errors.push((px - v.observed_px).norm());
    }
    let (worst, &worst_err) = errors
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .ok_or(TriangulateError::TooFewViews { views: 0 })?;
    if worst_err.is_nan() || worst_err > gates.max_reprojection_px {
        return Err(TriangulateError::ReprojectionTooLarge {
            view: worst,
            error_px: worst_err,
            max_px: gates.max_reprojection_px,
        });
    }
    let (h, _) =
        normal_equations(camera, views, &x).ok_or(TriangulateError::NonFinite { view: 0 })?;
    let covariance_m2 = h
        .try_inverse()
        .map(|hi| hi * gates.sigma_px * gates.sigma_px)
        .ok_or(TriangulateError::ParallelRays {
            max_angle_deg,
            min_angle_deg: gates.min_ray_angle_deg,
        })?;
    let rms_px = (errors.iter().map(|e| e * e).sum::<f64>() / errors.len() as f64).sqrt();
    Ok(Triangulated {
        position_m: x,
        covariance_m2,
        errors_px: errors,
        rms_px,
        max_ray_angle_deg: max_angle_deg,
        linear_m: linear,
    })
}

/// Triangulate, dropping the worst view while a reprojection gate fails and more than `min_views` remain.
/// Returns the result and the indices (into `views`) that were kept.
pub fn triangulate_robust(
    camera: &CameraModel,
    views: &[View],
    gates: &TriangulationGates,
    min_views: usize,
) -> Result<(Triangulated, Vec<usize>), TriangulateError> {
    let mut keep: Vec<usize> = (0..views.len()).collect();
    loop {
        let subset: Vec<View> = keep.iter().map(|&i| views[i]).collect();
        match triangulate(camera, &subset, gates) {
            Ok(t) => return Ok((t, keep)),
            Err(TriangulateError::ReprojectionTooLarge { view, .. })
                if keep.len() > min_views.max(2) =>
            {
                keep.remove(view);
            }
            Err(e) => return Err(e),
        }
    }
}

fn check_depth(
    views: &[View],
    x: &Vector3<f64>,
    gates: &TriangulationGates,
) -> Result<(), TriangulateError> {
    for (i, v) in views.iter().enumerate() {
        let depth_m = v.pose.to_camera(x).z;
        if depth_m.is_nan() || depth_m < gates.min_depth_m {
            return Err(TriangulateError::BehindCamera {
                view: i,
                depth_m,
                min_depth_m: gates.min_depth_m,
            });
        }
    }
    Ok(())
}

fn reprojection_cost(camera: &CameraModel, views: &[View], x: &Vector3<f64>) -> Option<f64> {
    let mut c = 0.0;
    for v in views {
        let (px, _) = project_with_jacobian(camera, &v.pose, x)?;
        c += (px - v.observed_px).norm_squared();
    }
    c.is_finite().then_some(c)
}

fn normal_equations(
    camera: &CameraModel,
    views: &[View],
    x: &Vector3<f64>,
) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    let mut h = Matrix3::zeros();
    let mut g = Vector3::zeros();
    for v in views {
        let (px, j) = project_with_jacobian(camera, &v.pose, x)?;
        let r = px - v.observed_px;
        h += j.transpose() * j;
        g += j.transpose() * r;
    }
    Some((h, g))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    /// Nadir-ish cameras along a line at 45 m, looking down.
    fn views_of(x: &Vector3<f64>, n: usize, spacing_m: f64, camera: &CameraModel) -> Vec<View> {
        let down = UnitQuaternion::from_euler_angles(std::f64::consts::PI, 0.0, 0.0);
        (0..n)
            .map(|i| {
                let pose = Pose {
                    world_from_camera: down,
                    centre_m: Vector3::new(i as f64 * spacing_m - 20.0, 3.0, 45.0),
                };
                let observed_px = camera.project(&pose.to_camera(x)).unwrap();
                View { pose, observed_px }
            })
            .collect()
    }

    #[test]
    fn exact_views_recover_the_point() {
        let camera = CameraModel::phantom4rtk();
        let x = Vector3::new(1.0, -2.0, 20.0);
        let views = views_of(&x, 6, 8.0, &camera);
        let t = triangulate(&camera, &views, &TriangulationGates::default()).unwrap();
        assert!((t.position_m - x).norm() < 1e-6, "{:?}", t.position_m);
        assert!(t.rms_px < 1e-6);
        assert!(t.covariance_m2.diagonal().iter().all(|v| *v > 0.0));
    }

    /// Why one track cannot see the harsh scenario's slow IMU bias (`docs/accuracy.md`, "Most of
    /// harsh's error …"): turn every view of a forward-looking track by the same pitch and the point
    /// moves by decimetres, while what is left in the rays is a small share of the turn — far below
    /// the per-view attitude noise that comes with such a bias. 12 views at 40 … 15 m horizontal
    /// range, 0.5°: the point moves 0.43 m up and 0.08–0.26 m along; 1.2–1.7 px stay in the rays of a
    /// 23 px turn (5–7 %). Whether many tracks together can is what the solve's bias knots try
    /// (`docs/accuracy.md`: they move the error between seeds rather than remove it).
    #[test]
    fn a_common_pitch_bias_moves_the_point_and_hides_from_the_rays() {
        let camera = CameraModel::phantom4rtk();
        let (s, c) = 35f64.to_radians().sin_cos();
        // Heading +x (east), pitched 35° down: camera x right (−y), z forward, y = z × x (down).
        let (cx, cz) = (Vector3::new(0.0, -1.0, 0.0), Vector3::new(c, 0.0, -s));
        let look = UnitQuaternion::from_matrix(&Matrix3::from_columns(&[cx, cz.cross(&cx), cz]));
        let spacer = Vector3::new(0.0, 1.5, 0.0);
        let bias_rad = 0.5f64.to_radians();
        let pitch = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), bias_rad);
        let gates = TriangulationGates {
            max_reprojection_px: 1e3,
            ..TriangulationGates::default()
        };
        for height_m in [13.0, 20.0] {
            let views: Vec<View> = (0..12)
                .map(|i| {
                    let truth = Pose {
                        world_from_camera: look,
                        centre_m: Vector3::new(-40.0 + i as f64 * 25.0 / 11.0, 0.0, height_m),
                    };
                    let observed_px = camera.project(&truth.to_camera(&spacer)).unwrap();
                    let reported = Pose {
                        world_from_camera: look * pitch,
                        ..truth
                    };
                    View {
                        pose: reported,
                        observed_px,
                    }
                })
                .collect();
            let t = triangulate(&camera, &views, &gates).unwrap();
            let shift = t.position_m - spacer;
            let turn_px = bias_rad * camera.f_px;
            assert!(shift.z.abs() > 0.3, "H {height_m}: shift {shift:?}");
            assert!(
                t.rms_px < 0.1 * turn_px,
                "H {height_m}: {} px left of a {turn_px} px turn",
                t.rms_px
            );
        }
    }

    #[test]
    fn degenerate_input_is_a_typed_error() {
        let camera = CameraModel::phantom4rtk();
        let x = Vector3::new(1.0, -2.0, 20.0);
        let views = views_of(&x, 4, 8.0, &camera);
        let g = TriangulationGates::default();
        assert_eq!(
            triangulate(&camera, &views[..1], &g),
            Err(TriangulateError::TooFewViews { views: 1 })
        );
        // Two identical cameras: parallel rays.
        let same = [views[0], views[0]];
        assert!(matches!(
            triangulate(&camera, &same, &g),
            Err(TriangulateError::ParallelRays { .. })
        ));
        // 5 cm baseline at 25 m: below the 2° gate.
        let near = views_of(&x, 2, 0.05, &camera);
        assert!(matches!(
            triangulate(&camera, &near, &g),
            Err(TriangulateError::ParallelRays { .. })
        ));
        let mut nan = views.clone();
        nan[2].observed_px.x = f64::NAN;
        assert_eq!(
            triangulate(&camera, &nan, &g),
            Err(TriangulateError::NonFinite { view: 2 })
        );
        let mut outlier = views.clone();
        outlier[1].observed_px.y += 40.0;
        assert!(matches!(
            triangulate(&camera, &outlier, &g),
            Err(TriangulateError::ReprojectionTooLarge { .. })
        ));
        let (t, kept) = triangulate_robust(&camera, &outlier, &g, 2).unwrap();
        assert_eq!(kept, vec![0, 2, 3]);
        assert!((t.position_m - x).norm() < 1e-6);
    }
}
