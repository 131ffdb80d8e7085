//! Stored keyframes → the geometry engineer's solve input ([`crate::solve::Keyframe`]).

use nalgebra::{Vector2, Vector3};

use crate::solve::{Detection, FixType, Keyframe};
use crate::store::KeyframeRecord;

/// Converts the stored keyframes of one session into solve keyframes. Pose-less keyframes are left out
/// (their detections cannot be placed). The solve's `seq` is the onboard frame id when those are unique
/// in the session (the usual case), else the position in capture order, so it is always unique.
pub fn solve_keyframes(records: &[KeyframeRecord]) -> Vec<Keyframe> {
    let mut ids: Vec<u32> = records.iter().map(|k| k.frame_id).collect();
    ids.sort_unstable();
    let unique = ids.windows(2).all(|w| w[0] != w[1]);
    records
        .iter()
        .enumerate()
        .filter_map(|(i, k)| {
            let pose = k.pose.as_ref()?;
            Some(Keyframe {
                seq: if unique { k.frame_id } else { i as u32 },
                capture_time_us: k.capture_time_us,
                centre_m: pose.position_enu_m,
                world_from_camera: pose.world_from_camera,
                sigma_position_m: Vector3::new(
                    pose.horizontal_sigma_m,
                    pose.horizontal_sigma_m,
                    pose.vertical_sigma_m,
                ),
                sigma_attitude_rad: Vector3::repeat(pose.attitude_sigma_rad),
                fix_type: FixType::from_mavlink(pose.gnss_fix_type),
                detections: k
                    .detections
                    .iter()
                    .map(|d| Detection {
                        centroid_px: Vector2::new(d.u_px, d.v_px),
                        score: d.score,
                        area_px: d.area_px.clamp(0.0, f64::from(u32::MAX)) as u32,
                        flags: d.flags,
                    })
                    .collect(),
            })
        })
        .collect()
}
