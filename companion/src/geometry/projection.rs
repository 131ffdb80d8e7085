//! Poses, world rays and projection Jacobians.

use nalgebra::{Matrix2x3, UnitQuaternion, Vector2, Vector3};
use sagscope_protocol::camera::{CameraModel, MIN_DEPTH_M};

/// A camera pose: `world_from_camera` (optical axes: x right, y down, z forward) and the centre in the world
/// (ENU metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    /// Camera → world rotation.
    pub world_from_camera: UnitQuaternion<f64>,
    /// Camera centre, world metres.
    pub centre_m: Vector3<f64>,
}

impl Pose {
    /// A world point in camera coordinates.
    pub fn to_camera(&self, p_world_m: &Vector3<f64>) -> Vector3<f64> {
        self.world_from_camera
            .inverse_transform_vector(&(p_world_m - self.centre_m))
    }

    /// Unit world-frame ray through an observed (distorted) pixel, or `None` if undistortion fails.
    pub fn ray_world(
        &self,
        camera: &CameraModel,
        observed_px: Vector2<f64>,
    ) -> Option<Vector3<f64>> {
        camera.ray(observed_px).map(|r| self.world_from_camera * r)
    }

    /// True when every component is finite.
    pub fn is_finite(&self) -> bool {
        self.centre_m.iter().all(|v| v.is_finite())
            && self.world_from_camera.coords.iter().all(|v| v.is_finite())
    }
}

/// Observed pixel of a world point and its Jacobian with respect to the point, or `None` when the point is not
/// in front of the camera or its ideal pixel lies more than half an image beyond the image edges (where the
/// distortion polynomial is meaningless).
pub fn project_with_jacobian(
    camera: &CameraModel,
    pose: &Pose,
    p_world_m: &Vector3<f64>,
) -> Option<(Vector2<f64>, Matrix2x3<f64>)> {
    let p = pose.to_camera(p_world_m);
    if p.z.is_nan() || p.z <= MIN_DEPTH_M || !p.iter().all(|v| v.is_finite()) {
        return None;
    }
    let iz = 1.0 / p.z;
    let d = Vector2::new(camera.f_px * p.x * iz, camera.f_px * p.y * iz);
    // Far outside the field of view the distortion polynomial folds back into the image: not a projection.
    if d.x.abs() > 0.75 * f64::from(camera.width_px)
        || d.y.abs() > 0.75 * f64::from(camera.height_px)
    {
        return None;
    }
    let pixel = Vector2::new(camera.x0_px, camera.y0_px) + d + camera.delta(d);
    let dd_dp = Matrix2x3::new(iz, 0.0, -p.x * iz * iz, 0.0, iz, -p.y * iz * iz) * camera.f_px;
    let rt = pose
        .world_from_camera
        .inverse()
        .to_rotation_matrix()
        .into_inner();
    let j = camera.distort_jacobian(d) * dd_dp * rt;
    (pixel.iter().chain(j.iter()).all(|v| v.is_finite())).then_some((pixel, j))
}

/// Angle between two directions, radians (0 for a zero vector).
pub fn ray_angle_rad(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let n = a.norm() * b.norm();
    if n <= 0.0 {
        return 0.0;
    }
    (a.cross(b).norm()).atan2(a.dot(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn projection_matches_shared_model_and_jacobian_matches_fd() {
        let camera = CameraModel::phantom4rtk();
        let pose = Pose {
            world_from_camera: UnitQuaternion::from_euler_angles(-2.8, 0.1, 0.6),
            centre_m: Vector3::new(5.0, 3.0, 45.0),
        };
        let x = pose.centre_m + pose.world_from_camera * Vector3::new(-11.0, 7.0, 38.0);
        let (px, j) = project_with_jacobian(&camera, &pose, &x).unwrap();
        let shared = camera.project(&pose.to_camera(&x)).unwrap();
        assert!((px - shared).norm() < 1e-9);
        let h = 1e-5;
        for a in 0..3 {
            let mut e = Vector3::zeros();
            e[a] = h;
            let fd = (project_with_jacobian(&camera, &pose, &(x + e)).unwrap().0
                - project_with_jacobian(&camera, &pose, &(x - e)).unwrap().0)
                / (2.0 * h);
            assert!((fd - j.column(a)).norm() < 1e-5 * (1.0 + fd.norm()));
        }
        let ray = pose.ray_world(&camera, px).unwrap();
        assert!(ray_angle_rad(&ray, &(x - pose.centre_m)) < 1e-9);
        assert!(
            project_with_jacobian(&camera, &pose, &(pose.centre_m - (x - pose.centre_m))).is_none()
        );
    }
}
