//! Stored keyframes → the geometry engineer's solve input ([`crate::solve::Keyframe`]).

use nalgebra::{Vector2, Vector3};

use std::collections::HashMap;

use crate::curves::{CurveSample, KeyframeSamples};
use crate::solve::{Detection, FixType, Keyframe, TieTrack};
use crate::store::{ConductorSamplesRecord, KeyframeRecord, TiePointsRecord};

/// The solve's `seq` of each stored keyframe: the onboard frame id when those are unique in the session (the
/// usual case), else the position in capture order, so it is always unique.
pub(crate) fn solve_seqs(records: &[KeyframeRecord]) -> Vec<u32> {
    let mut ids: Vec<u32> = records.iter().map(|k| k.frame_id).collect();
    ids.sort_unstable();
    let unique = ids.windows(2).all(|w| w[0] != w[1]);
    records
        .iter()
        .enumerate()
        .map(|(i, k)| if unique { k.frame_id } else { i as u32 })
        .collect()
}

/// Converts the stored keyframes of one session into solve keyframes. Pose-less keyframes are left out
/// (their detections cannot be placed). The solve's `seq`: see [`solve_seqs`].
pub fn solve_keyframes(records: &[KeyframeRecord]) -> Vec<Keyframe> {
    records
        .iter()
        .zip(solve_seqs(records))
        .filter_map(|(k, seq)| {
            let pose = k.pose.as_ref()?;
            Some(Keyframe {
                seq,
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

/// The stored conductor samples of a session's keyframes under the solve's `seq` of [`solve_keyframes`]
/// (joined on `(epoch, frame_id)`; samples of keyframes not in `records`, or a repeat of a keyframe's
/// packet, are left out).
pub fn solve_curve_samples(
    records: &[KeyframeRecord],
    samples: &[ConductorSamplesRecord],
) -> Vec<KeyframeSamples> {
    let mut seq_of: HashMap<(u16, u32), u32> = records
        .iter()
        .zip(solve_seqs(records))
        .map(|(k, seq)| ((k.epoch, k.frame_id), seq))
        .collect();
    samples
        .iter()
        .filter_map(|s| {
            let seq = seq_of.remove(&(s.epoch, s.frame_id))?;
            Some(KeyframeSamples {
                seq,
                samples: s
                    .samples
                    .iter()
                    .map(|c| CurveSample {
                        pixel: nalgebra::Vector2::new(c.u_px, c.v_px),
                    })
                    .collect(),
            })
        })
        .collect()
}

/// A track id seen again after more keyframes than this is a new track (the onboard's ids wrap at 65536).
pub const TIE_TRACK_MAX_GAP: u32 = 8;

/// The stored tie points of a session as tracks under the solve's `seq` of [`solve_keyframes`]: observations
/// grouped by track id in keyframe order, split where an id comes back after more than [`TIE_TRACK_MAX_GAP`]
/// keyframes. Tie points of pose-less or unknown keyframes, and repeats of a keyframe's packet, are left out;
/// so are tracks of fewer than two observations (they hold nothing).
pub fn solve_tie_tracks(records: &[KeyframeRecord], ties: &[TiePointsRecord]) -> Vec<TieTrack> {
    let mut seq_of: HashMap<(u16, u32), u32> = records
        .iter()
        .zip(solve_seqs(records))
        .filter(|(k, _)| k.pose.is_some())
        .map(|(k, seq)| ((k.epoch, k.frame_id), seq))
        .collect();
    // (track id, seq, pixel), then by id and seq.
    let mut all: Vec<(u16, u32, Vector2<f64>)> = ties
        .iter()
        .filter_map(|t| Some((seq_of.remove(&(t.epoch, t.frame_id))?, t)))
        .flat_map(|(seq, t)| {
            t.points
                .iter()
                .map(move |p| (p.track, seq, Vector2::new(p.u_px, p.v_px)))
        })
        .collect();
    all.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.cmp(&b.1)));
    let mut tracks: Vec<TieTrack> = Vec::new();
    let mut last: Option<(u16, u32)> = None;
    for (id, seq, px) in all {
        let continues =
            last.is_some_and(|(i, s)| i == id && seq > s && seq - s <= TIE_TRACK_MAX_GAP);
        if last.is_some_and(|(i, s)| i == id && s == seq) {
            continue;
        }
        match tracks.last_mut() {
            Some(t) if continues => t.observations.push((seq, px)),
            _ => tracks.push(TieTrack {
                observations: vec![(seq, px)],
            }),
        }
        last = Some((id, seq));
    }
    tracks.retain(|t| t.observations.len() >= 2);
    tracks
}

#[cfg(test)]
mod tests {
    use nalgebra::{UnitQuaternion, Vector3};

    use super::*;
    use crate::store::{CurveSampleRecord, PoseRecord, TiePointRecord};

    fn keyframe(epoch: u16, frame_id: u32) -> KeyframeRecord {
        KeyframeRecord {
            epoch,
            frame_id,
            capture_time_us: u64::from(frame_id) * 1000,
            pose: Some(PoseRecord {
                position_enu_m: Vector3::zeros(),
                world_from_camera: UnitQuaternion::identity(),
                horizontal_sigma_m: 0.01,
                vertical_sigma_m: 0.02,
                attitude_sigma_rad: 1e-3,
                gnss_fix_type: 6,
            }),
            detections: Vec::new(),
        }
    }

    fn samples(epoch: u16, frame_id: u32, u_px: f64) -> ConductorSamplesRecord {
        ConductorSamplesRecord {
            epoch,
            frame_id,
            samples: vec![CurveSampleRecord {
                u_px,
                v_px: 10.0,
                column: false,
                weight: 1.0,
            }],
        }
    }

    #[test]
    fn samples_join_their_keyframes_under_the_solve_seq() {
        // Unique frame ids: the seq is the frame id; samples of an unknown keyframe and a repeat are dropped.
        let kfs = [keyframe(1, 5), keyframe(1, 6)];
        let got = solve_curve_samples(
            &kfs,
            &[
                samples(1, 6, 1.0),
                samples(1, 6, 2.0),
                samples(1, 9, 3.0),
                samples(2, 5, 4.0),
            ],
        );
        assert_eq!(got.len(), 1);
        assert_eq!((got[0].seq, got[0].samples[0].pixel.x), (6, 1.0));
        assert_eq!(solve_keyframes(&kfs)[1].seq, 6);
        // A frame id under two epochs: seqs are capture positions, and each epoch's samples find theirs.
        let kfs = [keyframe(1, 5), keyframe(2, 5)];
        let got = solve_curve_samples(&kfs, &[samples(2, 5, 7.0), samples(1, 5, 8.0)]);
        let seqs: Vec<(u32, f64)> = got.iter().map(|k| (k.seq, k.samples[0].pixel.x)).collect();
        assert_eq!(seqs, [(1, 7.0), (0, 8.0)]);
        let solve: Vec<u32> = solve_keyframes(&kfs).iter().map(|k| k.seq).collect();
        assert_eq!(solve, [0, 1]);
    }

    fn ties(epoch: u16, frame_id: u32, tracks: &[u16]) -> TiePointsRecord {
        TiePointsRecord {
            epoch,
            frame_id,
            points: tracks
                .iter()
                .map(|&track| TiePointRecord {
                    track,
                    u_px: f64::from(frame_id),
                    v_px: f64::from(track),
                })
                .collect(),
        }
    }

    #[test]
    fn tie_points_become_tracks_by_id_split_where_an_id_comes_back() {
        let mut kfs: Vec<KeyframeRecord> = (1..=30).map(|f| keyframe(1, f)).collect();
        kfs[3].pose = None; // keyframe 4 is pose-less
        let mut stored: Vec<TiePointsRecord> = (1..=5).map(|f| ties(1, f, &[7, 8])).collect();
        stored.push(ties(1, 2, &[7, 8])); // a repeat of keyframe 2's packet
        stored.push(ties(1, 20, &[7])); // id 7 again, 15 keyframes later: a new track
        stored.push(ties(1, 21, &[7]));
        stored.push(ties(1, 25, &[9])); // a lone observation
        stored.push(ties(1, 40, &[9])); // an unknown keyframe
        let got = solve_tie_tracks(&kfs, &stored);
        let shape: Vec<Vec<u32>> = got
            .iter()
            .map(|t| t.observations.iter().map(|o| o.0).collect())
            .collect();
        assert_eq!(shape, [vec![1, 2, 3, 5], vec![20, 21], vec![1, 2, 3, 5]]);
        assert_eq!(got[2].observations[0].1, Vector2::new(1.0, 8.0));
    }
}
