//! Round trips of every packet type through the envelope and through the domain conversions,
//! and robustness of the decoder against arbitrary and corrupted input.

use approx::assert_relative_eq;
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use proptest::prelude::*;
use sagscope_protocol::envelope::{
    DecodeError, EncodeError, InvalidPacket, MAX_PACKET_LEN, decode, encode,
};
use sagscope_protocol::packets::*;
use sagscope_protocol::quantize::{PoseAccuracy, ValueError, wire_string};

fn round_trip(packet: &Packet) -> Packet {
    let mut buf = [0u8; MAX_PACKET_LEN];
    let bytes = encode(packet, &mut buf).unwrap();
    decode(bytes).unwrap()
}

fn arb_detection() -> impl Strategy<Value = Detection> {
    (
        any::<u16>(),
        any::<u16>(),
        any::<u8>(),
        any::<u32>(),
        0u8..4,
    )
        .prop_map(|(u, v, s, a, f)| Detection {
            u_16th_px: u,
            v_16th_px: v,
            score_u8: s,
            mask_area_px: a,
            flags: f,
        })
}

fn arb_pose() -> impl Strategy<Value = Pose> {
    (
        any::<[i32; 3]>(),
        (-1.0f64..1.0, -1.0f64..1.0, -1.0f64..1.0, 0.01f64..1.0),
        any::<[u16; 3]>(),
        0u8..9,
    )
        .prop_map(|(centre, (x, y, z, w), sigmas, fix)| {
            let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z));
            let wire = sagscope_protocol::quantize::quantize_unit_quaternion("q", &q).unwrap();
            Pose {
                camera_centre_enu_mm: centre,
                world_from_camera_q: wire,
                horizontal_sigma_mm: sigmas[0],
                vertical_sigma_mm: sigmas[1],
                attitude_sigma_mdeg: sigmas[2],
                gnss_fix_type: fix,
            }
        })
}

fn arb_keyframe() -> impl Strategy<Value = Keyframe> {
    (
        any::<u32>(),
        any::<u64>(),
        proptest::option::of(arb_pose()),
        proptest::collection::vec(arb_detection(), 0..=MAX_DETECTIONS),
    )
        .prop_map(|(seq, t, pose, dets)| Keyframe::new(seq, t, pose, &dets).unwrap())
}

fn arb_conductor_samples() -> impl Strategy<Value = ConductorSamples> {
    (
        any::<u32>(),
        proptest::collection::vec(any::<(u16, u16, u8)>(), 0..=MAX_CURVE_SAMPLES),
    )
        .prop_map(|(frame_seq, s)| {
            let samples: Vec<CurveSample> = s
                .into_iter()
                .map(|(u, v, w)| CurveSample {
                    u_16th_px: u,
                    v_16th_px: v,
                    weight_flags: w,
                })
                .collect();
            ConductorSamples::new(frame_seq, &samples).0
        })
}

fn arb_tie_points() -> impl Strategy<Value = TiePoints> {
    (
        any::<u32>(),
        proptest::collection::btree_map(any::<u16>(), any::<(u16, u16)>(), 0..=MAX_TIE_POINTS),
    )
        .prop_map(|(frame_seq, points)| {
            let points: Vec<TiePoint> = points
                .into_iter()
                .map(|(track, (u, v))| TiePoint {
                    track,
                    u_16th_px: u,
                    v_16th_px: v,
                })
                .collect();
            TiePoints::new(frame_seq, &points).0
        })
}

fn arb_ranges() -> impl Strategy<Value = heapless::Vec<SeqRange, MAX_RANGES>> {
    proptest::collection::vec((any::<u32>(), 0u32..1000), 0..=MAX_RANGES).prop_map(|ranges| {
        ranges
            .into_iter()
            .map(|(first, len)| SeqRange {
                first,
                last: first.saturating_add(len),
            })
            .collect()
    })
}

fn arb_packet() -> impl Strategy<Value = Packet> {
    prop_oneof![
        arb_keyframe().prop_map(Packet::Keyframe),
        arb_conductor_samples().prop_map(Packet::Conductors),
        arb_tie_points().prop_map(Packet::Ties),
        (any::<u16>(), any::<u32>(), arb_ranges()).prop_map(|(epoch, next_expected, received)| {
            Packet::Ack(Ack {
                epoch,
                next_expected,
                received,
            })
        }),
        (any::<u16>(), arb_ranges())
            .prop_map(|(epoch, missing)| Packet::Nack(Nack { epoch, missing })),
        (
            any::<u64>(),
            any::<u16>(),
            any::<u16>(),
            any::<[u32; 3]>(),
            0u8..4
        )
            .prop_map(|(t, fps, q, n, flags)| {
                Packet::Status(Status {
                    time_us: t,
                    fps_centi: fps,
                    queue_depth: q,
                    spool_depth: n[0],
                    dropped_frames: n[1],
                    model_id: n[2],
                    flags,
                })
            }),
        (any::<u16>(), any::<u32>(), any::<u32>()).prop_map(|(epoch, oldest_unacked, next_seq)| {
            Packet::Sync(Sync {
                epoch,
                oldest_unacked,
                next_seq,
            })
        }),
        (
            any::<u32>(),
            -90.0f64..90.0,
            -180.0f64..180.0,
            "[a-z0-9.-]{0,24}"
        )
            .prop_map(|(id, lat, lon, version)| {
                Packet::SessionHeader(SessionHeader {
                    session_id: id,
                    system_id: 1,
                    component_id: 191,
                    origin: GeodeticOrigin {
                        lat_deg: lat,
                        lon_deg: lon,
                        h_m: 12.5,
                    },
                    camera: sagscope_protocol::camera::CameraModel::phantom4rtk().into(),
                    boresight_wxyz: [1.0, 0.0, 0.0, 0.0],
                    model_id: id,
                    model_version: wire_string(&version).unwrap(),
                })
            }),
    ]
}

proptest! {
    #[test]
    fn every_packet_round_trips(packet in arb_packet()) {
        prop_assert_eq!(round_trip(&packet), packet);
    }

    #[test]
    fn decoder_never_panics_on_arbitrary_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..300)) {
        let _ = decode(&bytes);
    }

    #[test]
    fn decoder_rejects_or_accepts_every_truncation_and_bit_flip(packet in arb_packet(), cut in any::<prop::sample::Index>(), flip in any::<prop::sample::Index>(), bit in 0u8..8) {
        let mut buf = [0u8; MAX_PACKET_LEN];
        let bytes = encode(&packet, &mut buf).unwrap().to_vec();
        let cut_at = cut.index(bytes.len());
        prop_assert!(decode(&bytes[..cut_at]).is_err());
        let mut flipped = bytes.clone();
        flipped[flip.index(bytes.len())] ^= 1 << bit;
        let _ = decode(&flipped);
    }

    #[test]
    fn pose_conversion_round_trips_within_a_quantization_step(
        e in -1.0e5f64..1.0e5, n in -1.0e5f64..1.0e5, u in -1.0e3f64..1.0e4,
        roll in -3.1f64..3.1, pitch in -1.5f64..1.5, yaw in -3.1f64..3.1,
    ) {
        let centre = Vector3::new(e, n, u);
        let rotation = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
        let accuracy = PoseAccuracy { horizontal_sigma_m: 0.02, vertical_sigma_m: 0.03, attitude_sigma_deg: 0.15, gnss_fix_type: 6 };
        let pose = Pose::from_domain(&centre, &rotation, &accuracy).unwrap();
        let back = round_trip(&Packet::Keyframe(Keyframe::new(1, 2, Some(pose), &[]).unwrap()));
        let Packet::Keyframe(keyframe) = back else { panic!("wrong packet type") };
        let pose = keyframe.pose.unwrap();
        prop_assert!((pose.camera_centre_enu_m() - centre).amax() <= 0.0005 + 1e-9);
        // 4 components each within half a step of 1/32767: angle error below 1.5e-4 rad.
        prop_assert!(pose.world_from_camera().unwrap().angle_to(&rotation) < 1.5e-4);
        prop_assert_eq!(pose.accuracy(), accuracy);
    }

    #[test]
    fn centroid_conversion_round_trips_within_a_sixteenth(u in 0.0f64..4095.0, v in 0.0f64..4095.0, score in 0.0f64..=1.0) {
        let detection = Detection::from_domain(&Vector2::new(u, v), score, 100, DETECTION_FLAG_BORDER).unwrap();
        prop_assert!((detection.centroid_px() - Vector2::new(u, v)).amax() <= 1.0 / 32.0 + 1e-12);
        prop_assert!((detection.score() - score).abs() <= 0.5 / 255.0 + 1e-12);
        prop_assert!(detection.is_border() && !detection.has_conductor_support() && !detection.is_frame_cut());
        let cut = Detection::from_domain(&Vector2::new(u, v), score, 100, DETECTION_FLAG_FRAME_CUT).unwrap();
        let Packet::Keyframe(back) = round_trip(&Packet::Keyframe(Keyframe::new(1, 2, None, &[cut]).unwrap())) else {
            panic!("wrong packet type")
        };
        prop_assert!(back.detections[0].is_frame_cut() && !back.detections[0].is_border());
    }
}

#[test]
fn conversions_reject_bad_values() {
    let ok_rotation = UnitQuaternion::identity();
    let accuracy = PoseAccuracy {
        horizontal_sigma_m: 0.02,
        vertical_sigma_m: 0.03,
        attitude_sigma_deg: 0.1,
        gnss_fix_type: 6,
    };
    assert_eq!(
        Pose::from_domain(&Vector3::new(f64::NAN, 0.0, 0.0), &ok_rotation, &accuracy),
        Err(ValueError::NotFinite {
            field: "camera_centre_e_m"
        })
    );
    assert!(matches!(
        Pose::from_domain(&Vector3::new(0.0, 3.0e6, 0.0), &ok_rotation, &accuracy),
        Err(ValueError::OutOfRange {
            field: "camera_centre_n_m",
            ..
        })
    ));
    let bad_sigma = PoseAccuracy {
        horizontal_sigma_m: -1.0,
        ..accuracy
    };
    assert!(Pose::from_domain(&Vector3::zeros(), &ok_rotation, &bad_sigma).is_err());
    let huge_sigma = PoseAccuracy {
        vertical_sigma_m: 1.0e9,
        ..accuracy
    };
    assert_eq!(
        Pose::from_domain(&Vector3::zeros(), &ok_rotation, &huge_sigma)
            .unwrap()
            .vertical_sigma_mm,
        u16::MAX
    );
    let nan_q = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
    assert!(Pose::from_domain(&Vector3::zeros(), &nan_q, &accuracy).is_err());
    assert!(Detection::from_domain(&Vector2::new(-0.5, 10.0), 0.5, 1, 0).is_err());
    assert!(Detection::from_domain(&Vector2::new(5000.0, 10.0), 0.5, 1, 0).is_err());
    assert!(Detection::from_domain(&Vector2::new(5.0, 10.0), 1.5, 1, 0).is_err());
    assert!(Detection::from_domain(&Vector2::new(5.0, 10.0), f64::NAN, 1, 0).is_err());
    assert_eq!(
        Detection::from_domain(&Vector2::new(5.0, 10.0), 0.5, 1, 0x80),
        Err(ValueError::UnknownFlags { bits: 0x80 })
    );
    let many =
        [Detection::from_domain(&Vector2::new(1.0, 1.0), 0.5, 1, 0).unwrap(); MAX_DETECTIONS + 1];
    assert_eq!(
        Keyframe::new(1, 1, None, &many),
        Err(ValueError::TooManyDetections {
            count: MAX_DETECTIONS + 1,
            max: MAX_DETECTIONS
        })
    );
    assert!(wire_string::<4>("too long").is_err());

    assert!(CurveSample::from_domain(&Vector2::new(f64::NAN, 1.0), false, 1.0).is_err());
    assert!(CurveSample::from_domain(&Vector2::new(1.0, 4096.5), false, 1.0).is_err());
    assert!(CurveSample::from_domain(&Vector2::new(1.0, 1.0), false, f64::NAN).is_err());
    assert!(CurveSample::from_domain(&Vector2::new(1.0, 1.0), false, -0.1).is_err());
    let s = CurveSample::from_domain(&Vector2::new(1000.3, 20.5), true, 100.0).unwrap();
    assert!(s.is_column());
    assert_eq!(s.weight(), 127.0 / 32.0, "the weight saturates");
    assert!((s.position_px() - Vector2::new(1000.3, 20.5)).norm() <= 1.0 / 32.0);
    let row = CurveSample::from_domain(&Vector2::new(3.0, 4.0), false, 1.25).unwrap();
    assert!(!row.is_column());
    assert_eq!(row.weight(), 1.25);
    let (packet, left_out) = ConductorSamples::new(7, &[row; MAX_CURVE_SAMPLES + 3]);
    assert_eq!((packet.samples.len(), left_out), (MAX_CURVE_SAMPLES, 3));

    assert!(TiePoint::from_domain(1, &Vector2::new(f64::NAN, 1.0)).is_err());
    assert!(TiePoint::from_domain(1, &Vector2::new(-0.1, 1.0)).is_err());
    assert!(TiePoint::from_domain(1, &Vector2::new(1.0, 4096.5)).is_err());
    let t = TiePoint::from_domain(9, &Vector2::new(1000.3, 20.5)).unwrap();
    assert_eq!(t.track, 9);
    assert!((t.position_px() - Vector2::new(1000.3, 20.5)).norm() <= 1.0 / 32.0);
    let points: Vec<TiePoint> = (0..MAX_TIE_POINTS as u16 + 2)
        .map(|k| TiePoint { track: k, ..t })
        .collect();
    let (packet, left_out) = TiePoints::new(7, &points);
    assert_eq!((packet.points.len(), left_out), (MAX_TIE_POINTS, 2));
}

#[test]
fn a_track_seen_twice_in_one_keyframe_is_refused() {
    let t = TiePoint::from_domain(3, &Vector2::new(10.0, 20.0)).unwrap();
    let twice = Packet::Ties(TiePoints::new(5, &[t, TiePoint { track: 4, ..t }, t]).0);
    let mut buf = [0u8; MAX_PACKET_LEN];
    assert!(matches!(
        encode(&twice, &mut buf),
        Err(EncodeError::Invalid(InvalidPacket::OutOfRange { .. }))
    ));
}

#[test]
fn decoder_reports_the_cause() {
    assert_eq!(decode(&[]), Err(DecodeError::Empty));
    assert_eq!(
        decode(&[9, 5, 0, 0, 0]),
        Err(DecodeError::UnsupportedVersion {
            found: 9,
            supported: 1
        })
    );
    assert!(matches!(decode(&[1, 99]), Err(DecodeError::Malformed(_))));
    assert_eq!(
        decode(&[1, 5, 7, 10, 0xac, 0x02, 0xff]),
        Err(DecodeError::TrailingBytes { count: 1 })
    );
    // Nack with a reversed range 9..=3.
    assert_eq!(
        decode(&[1, 3, 1, 1, 9, 3]),
        Err(DecodeError::Invalid(InvalidPacket::ReversedRange {
            first: 9,
            last: 3
        }))
    );
    // Keyframe whose quaternion is all zero.
    let zero_q = [
        1, 1, 5, 100, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
    ];
    assert!(matches!(
        decode(&zero_q),
        Err(DecodeError::Invalid(
            InvalidPacket::NonUnitQuaternion { .. }
        ))
    ));
}

#[test]
fn encoder_reports_small_buffers_and_invalid_packets() {
    let packet = Packet::Sync(Sync {
        epoch: 1,
        oldest_unacked: 1,
        next_seq: 1,
    });
    let mut tiny = [0u8; 3];
    assert_eq!(
        encode(&packet, &mut tiny),
        Err(EncodeError::BufferTooSmall { available: 3 })
    );
    assert_eq!(
        encode(&packet, &mut []),
        Err(EncodeError::BufferTooSmall { available: 0 })
    );
    let bad = Packet::Nack(Nack {
        epoch: 1,
        missing: heapless::Vec::from_slice(&[SeqRange { first: 5, last: 4 }]).unwrap(),
    });
    let mut buf = [0u8; 64];
    assert!(matches!(
        encode(&bad, &mut buf),
        Err(EncodeError::Invalid(_))
    ));
}

#[test]
fn domain_types_convert_both_ways() {
    let camera = sagscope_protocol::camera::CameraModel::phantom4rtk();
    let wire: CameraIntrinsics = camera.into();
    let back: sagscope_protocol::camera::CameraModel = wire.into();
    assert_eq!(back, camera);
    let boresight = UnitQuaternion::from_euler_angles(0.001, -0.002, 0.003);
    let mut header = SessionHeader {
        session_id: 1,
        system_id: 1,
        component_id: 191,
        origin: GeodeticOrigin {
            lat_deg: 30.0,
            lon_deg: 114.0,
            h_m: 10.0,
        },
        camera: wire,
        boresight_wxyz: SessionHeader::boresight_to_wire(&boresight),
        model_id: 1,
        model_version: wire_string("x").unwrap(),
    };
    assert_relative_eq!(
        header.boresight().unwrap().angle_to(&boresight),
        0.0,
        epsilon = 1e-6
    );
    assert!(header.origin.to_geodetic().is_some());
    header.boresight_wxyz = [0.0; 4];
    assert!(header.boresight().is_err());
}
