//! Attitude and frame conventions, the one place where NED, ENU, body, gimbal and camera frames meet.
//!
//! - World: local ENU (x east, y north, z up), metres, about the session origin (see [`crate::geodesy`]).
//! - Autopilot: MAVLink reports the vehicle attitude as `ned_from_body`, body axes FRD (forward, right, down)
//!   with respect to local NED (north, east, down); quaternions in MAVLink order `[w, x, y, z]`.
//! - Gimbal: GIMBAL_DEVICE_ATTITUDE_STATUS.q as sent by the sim is `body_from_gimbal` (flag
//!   YAW_IN_VEHICLE_FRAME); gimbal axes are FRD with x along the optical axis. A nadir camera has pitch −90°.
//! - Camera: optical frame (x right, y down, z forward), as [`crate::camera::CameraModel`] expects.
//! - Boresight: the small fixed rotation `gimbal_optical_from_camera` between where the gimbal says the camera
//!   looks and where it really looks (identity when perfectly mounted).
//!
//! camera attitude = vehicle attitude ∘ gimbal attitude ∘ boresight:
//! `world_from_camera = ENU_FROM_NED · ned_from_body · body_from_gimbal · GIMBAL_FROM_OPTICAL · boresight`.

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion};

/// Rotation taking NED vectors into ENU (a proper rotation: swap north/east, negate down).
pub const ENU_FROM_NED: Matrix3<f64> = Matrix3::new(0.0, 1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, -1.0);

/// Rotation taking camera-optical vectors (x right, y down, z forward) into the gimbal's FRD axes.
pub const GIMBAL_FROM_OPTICAL: Matrix3<f64> =
    Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0);

/// [`ENU_FROM_NED`] as a unit quaternion.
pub fn enu_from_ned_rotation() -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(ENU_FROM_NED))
}

/// [`GIMBAL_FROM_OPTICAL`] as a unit quaternion.
pub fn gimbal_from_optical_rotation() -> UnitQuaternion<f64> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(GIMBAL_FROM_OPTICAL))
}

/// The camera's attitude in the world (ENU) frame from the autopilot's vehicle attitude, the gimbal attitude
/// relative to the vehicle body and the boresight rotation.
pub fn world_from_camera(
    ned_from_body: &UnitQuaternion<f64>,
    body_from_gimbal: &UnitQuaternion<f64>,
    boresight: &UnitQuaternion<f64>,
) -> UnitQuaternion<f64> {
    enu_from_ned_rotation()
        * ned_from_body
        * body_from_gimbal
        * gimbal_from_optical_rotation()
        * boresight
}

/// The vehicle attitude (`ned_from_body`) that, with the given gimbal and boresight, yields `world_from_camera`.
/// The inverse of [`world_from_camera`] for the vehicle part.
pub fn ned_from_body(
    world_from_camera: &UnitQuaternion<f64>,
    body_from_gimbal: &UnitQuaternion<f64>,
    boresight: &UnitQuaternion<f64>,
) -> UnitQuaternion<f64> {
    enu_from_ned_rotation().inverse()
        * world_from_camera
        * (body_from_gimbal * gimbal_from_optical_rotation() * boresight).inverse()
}

/// Aerospace Euler angles (roll about x, pitch about y, yaw about z; applied yaw, then pitch, then roll), radians.
pub fn from_roll_pitch_yaw(roll_rad: f64, pitch_rad: f64, yaw_rad: f64) -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(roll_rad, pitch_rad, yaw_rad)
}

/// A quaternion in MAVLink order `[w, x, y, z]`, checked: every component finite and the norm within 1 % of one
/// (then renormalised). `None` otherwise — MAVLink senders use NaN for "unknown".
pub fn quat_from_mavlink(q: [f32; 4]) -> Option<UnitQuaternion<f64>> {
    let [w, x, y, z] = q.map(f64::from);
    if ![w, x, y, z].iter().all(|v| v.is_finite()) {
        return None;
    }
    let quat = Quaternion::new(w, x, y, z);
    let n = quat.norm();
    if !(0.99..=1.01).contains(&n) {
        return None;
    }
    Some(UnitQuaternion::from_quaternion(quat))
}

/// A unit quaternion in MAVLink order `[w, x, y, z]`, with `w ≥ 0`.
pub fn quat_to_mavlink(q: &UnitQuaternion<f64>) -> [f32; 4] {
    let c = q.quaternion().coords; // (x, y, z, w)
    let s = if c.w < 0.0 { -1.0 } else { 1.0 };
    [
        (s * c.w) as f32,
        (s * c.x) as f32,
        (s * c.y) as f32,
        (s * c.z) as f32,
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn close(a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
        (a - b).norm() < 1e-12
    }

    #[test]
    fn fixed_rotations_are_proper() {
        assert!((ENU_FROM_NED.determinant() - 1.0).abs() < 1e-12);
        assert!((GIMBAL_FROM_OPTICAL.determinant() - 1.0).abs() < 1e-12);
        // Optical z (forward) is gimbal x; optical y (down) is gimbal z.
        assert!(close(&(GIMBAL_FROM_OPTICAL * Vector3::z()), &Vector3::x()));
        assert!(close(&(GIMBAL_FROM_OPTICAL * Vector3::y()), &Vector3::z()));
    }

    #[test]
    fn nadir_camera_on_north_flying_vehicle() {
        // Vehicle level, nose north; gimbal pitched −90° (looking down).
        let body = from_roll_pitch_yaw(0.0, 0.0, 0.0);
        let gimbal = from_roll_pitch_yaw(0.0, -core::f64::consts::FRAC_PI_2, 0.0);
        let r = world_from_camera(&body, &gimbal, &UnitQuaternion::identity());
        // The optical axis points down, the image top (−y) points north, image right (+x) points east.
        assert!((r * Vector3::z() - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        assert!((r * -Vector3::y() - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
        assert!((r * Vector3::x() - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn yaw_east_turns_the_image() {
        let body = from_roll_pitch_yaw(0.0, 0.0, core::f64::consts::FRAC_PI_2);
        let gimbal = from_roll_pitch_yaw(0.0, -core::f64::consts::FRAC_PI_2, 0.0);
        let r = world_from_camera(&body, &gimbal, &UnitQuaternion::identity());
        // Nose east: image top points east.
        assert!((r * -Vector3::y() - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn vehicle_attitude_inverse() {
        let body = from_roll_pitch_yaw(0.05, -0.02, 1.2);
        let gimbal = from_roll_pitch_yaw(0.01, -1.5, 0.03);
        let bore = from_roll_pitch_yaw(0.002, -0.001, 0.003);
        let w = world_from_camera(&body, &gimbal, &bore);
        let back = ned_from_body(&w, &gimbal, &bore);
        assert!(back.angle_to(&body) < 1e-12);
    }

    #[test]
    fn mavlink_quaternion_round_trip_and_checks() {
        let q = from_roll_pitch_yaw(0.1, 0.2, -2.0);
        let back = quat_from_mavlink(quat_to_mavlink(&q)).unwrap();
        assert!(back.angle_to(&q) < 1e-6);
        assert!(quat_from_mavlink([f32::NAN, 0.0, 0.0, 0.0]).is_none());
        assert!(quat_from_mavlink([0.5, 0.0, 0.0, 0.0]).is_none());
    }
}
