//! `poses.csv`: the adjusted exterior orientation of every keyframe the bundle adjustment used, one row each
//! in capture order, for checking a survey's poses against another source (the sim's true poses:
//! `training/survey_diagnostics.py poses`; a photogrammetry package; the autopilot's log).
//!
//! Columns: `epoch,frame_id,capture_time_us` (the keyframe's key in the ground's store and its onboard
//! capture time), `east_m,north_m,up_m` (camera centre, ENU metres about the session's origin, as every `_enu_m`
//! of `report.json`), `qw,qx,qy,qz` (the unit quaternion `world (ENU) ← camera`, camera axes x right, y down, z
//! along the optical axis, the store's convention). Millimetres and 1e-9 in the quaternion (5e-8° of turn).

use std::path::Path;

use super::{ReportError, write_text};
use crate::ingest::AdjustedPose;

/// The header row.
pub const HEADER: &str = "epoch,frame_id,capture_time_us,east_m,north_m,up_m,qw,qx,qy,qz";

/// The whole file.
pub fn to_csv(poses: &[AdjustedPose]) -> String {
    let mut out = String::from(HEADER);
    out.push('\n');
    for p in poses {
        let q = p.world_from_camera.quaternion();
        let c = p.centre_enu_m;
        out.push_str(&format!(
            "{},{},{},{:.3},{:.3},{:.3},{:.9},{:.9},{:.9},{:.9}\n",
            p.epoch, p.frame_id, p.capture_time_us, c.x, c.y, c.z, q.w, q.i, q.j, q.k
        ));
    }
    out
}

/// Writes `poses.csv` into `dir` (which must exist).
pub fn write(dir: &Path, poses: &[AdjustedPose]) -> Result<std::path::PathBuf, ReportError> {
    let path = dir.join("poses.csv");
    write_text(&path, &to_csv(poses))?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{UnitQuaternion, Vector3};

    #[test]
    fn one_row_per_pose_with_the_quaternion_world_from_camera() {
        let turn = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.3);
        let poses = [
            AdjustedPose {
                epoch: 2,
                frame_id: 17,
                capture_time_us: 1_000_000,
                centre_enu_m: Vector3::new(1.0, -2.5, 45.1234),
                world_from_camera: turn,
            },
            AdjustedPose {
                epoch: 2,
                frame_id: 18,
                capture_time_us: 2_000_000,
                centre_enu_m: Vector3::zeros(),
                world_from_camera: UnitQuaternion::identity(),
            },
        ];
        let text = to_csv(&poses);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], HEADER);
        assert_eq!(lines.len(), 3);
        assert!(
            lines[1].starts_with("2,17,1000000,1.000,-2.500,45.123,"),
            "{}",
            lines[1]
        );
        assert_eq!(
            lines[2],
            "2,18,2000000,0.000,0.000,0.000,1.000000000,0.000000000,0.000000000,0.000000000"
        );
        // The row's quaternion is the pose's, back to 1e-9.
        let v: Vec<f64> = lines[1]
            .split(',')
            .skip(6)
            .map(|c| c.parse().unwrap())
            .collect();
        let back =
            UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(v[0], v[1], v[2], v[3]));
        assert!(back.angle_to(&turn) < 1e-8);
    }
}
