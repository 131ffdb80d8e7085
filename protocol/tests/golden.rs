//! Golden byte vectors: they pin the wire format field by field. If one of these fails, the
//! format changed — bump `PROTOCOL_VERSION` and update `docs/protocol.md` with the vectors.

use sagscope_protocol::envelope::{PROTOCOL_VERSION, decode, encode};
use sagscope_protocol::fragment::{self, MessageKey, TUNNEL_PAYLOAD_LEN};
use sagscope_protocol::packets::*;

fn cat(pieces: &[&[u8]]) -> Vec<u8> {
    pieces.concat()
}

fn encoded(packet: &Packet) -> Vec<u8> {
    let mut buf = [0u8; 1024];
    encode(packet, &mut buf).unwrap().to_vec()
}

fn check(packet: &Packet, expected: &[u8]) {
    let bytes = encoded(packet);
    assert_eq!(bytes, expected, "encoding of {packet:?}");
    assert_eq!(&decode(expected).unwrap(), packet);
}

fn detection(u_px: u16, v_px: u16, score: u8, area: u32, flags: u8) -> Detection {
    Detection {
        u_16th_px: u_px * 16,
        v_16th_px: v_px * 16 + 8,
        score_u8: score,
        mask_area_px: area,
        flags,
    }
}

pub fn sample_keyframe() -> Keyframe {
    let detections = [
        detection(1000, 500, 250, 420, DETECTION_FLAG_CONDUCTOR_SUPPORT),
        detection(1200, 520, 240, 1800, DETECTION_FLAG_CONDUCTOR_SUPPORT),
        detection(100, 80, 200, 96, DETECTION_FLAG_BORDER),
        detection(3000, 2000, 255, 2500, 3),
        detection(1000, 500, 250, 420, DETECTION_FLAG_CONDUCTOR_SUPPORT),
        detection(1200, 520, 240, 1800, DETECTION_FLAG_CONDUCTOR_SUPPORT),
        detection(100, 80, 200, 96, DETECTION_FLAG_BORDER),
        detection(3000, 2000, 255, 2500, 3),
    ];
    Keyframe {
        frame_seq: 300,
        capture_time_us: 1_234_567_890,
        pose: Some(Pose {
            camera_centre_enu_mm: [12345, -6789, 45000],
            world_from_camera_q: [23170, -23170, 0, 0],
            horizontal_sigma_mm: 20,
            vertical_sigma_mm: 30,
            attitude_sigma_mdeg: 150,
            gnss_fix_type: 6,
        }),
        detections: heapless::Vec::from_slice(&detections).unwrap(),
    }
}

#[test]
fn keyframe_with_pose_and_eight_detections() {
    let det_a: &[u8] = &[
        0x80, 0x3e, // u = 1000 px × 16, u16 LE (fixed)
        0x48, 0x1f, // v = 500.5 px × 16, u16 LE (fixed)
        0xfa, // score 250/255
        0xa4, 0x03, // mask area 420 px, varint
        0x02, // flags: conductor support
    ];
    let det_b: &[u8] = &[0x00, 0x4b, 0x88, 0x20, 0xf0, 0x88, 0x0e, 0x02];
    let det_c: &[u8] = &[0x40, 0x06, 0x08, 0x05, 0xc8, 0x60, 0x01];
    let det_d: &[u8] = &[0x80, 0xbb, 0x08, 0x7d, 0xff, 0xc4, 0x13, 0x03];
    let expected = cat(&[
        &[PROTOCOL_VERSION],
        &[0x01],                                           // Packet::Keyframe
        &[0xac, 0x02],                                     // frame_seq 300, varint
        &[0xd2, 0x85, 0xd8, 0xcc, 0x04],                   // capture_time_us 1_234_567_890, varint
        &[0x01],                                           // pose: Some
        &[0xf2, 0xc0, 0x01],                               // e = 12345 mm, zigzag varint
        &[0x89, 0x6a],                                     // n = -6789 mm
        &[0x90, 0xbf, 0x05],                               // u = 45000 mm
        &[0x82, 0x5a, 0x7e, 0xa5, 0x00, 0x00, 0x00, 0x00], // q = [23170, -23170, 0, 0], i16 LE ×4
        &[0x14],                                           // horizontal σ 20 mm
        &[0x1e],                                           // vertical σ 30 mm
        &[0x96, 0x01],                                     // attitude σ 150 mdeg
        &[0x06],                                           // GNSS fix: RTK fixed
        &[0x08],                                           // 8 detections
        det_a,
        det_b,
        det_c,
        det_d,
        det_a,
        det_b,
        det_c,
        det_d,
    ]);
    check(&Packet::Keyframe(sample_keyframe()), &expected);
    assert_eq!(expected.len(), 94);
}

#[test]
fn keyframe_with_pose_and_eight_detections_fits_one_tunnel_payload() {
    let bytes = encoded(&Packet::Keyframe(sample_keyframe()));
    let key = MessageKey {
        reliable: true,
        epoch: 1,
        seq: 7,
    };
    let datagrams = fragment::split(&bytes, key).unwrap();
    assert_eq!(datagrams.len(), 1);
    assert!(datagrams[0].len() <= TUNNEL_PAYLOAD_LEN);
}

#[test]
fn worst_case_keyframe_with_eight_detections_fits_one_tunnel_payload() {
    // Largest field values a survey can produce: 30 days of boot time, ±100 km from the
    // origin, u32::MAX frame number, saturated σ, 65535-pixel masks at the far image corner.
    let mut keyframe = sample_keyframe();
    keyframe.frame_seq = u32::MAX;
    keyframe.capture_time_us = 30 * 86_400 * 1_000_000;
    let pose = keyframe.pose.as_mut().unwrap();
    pose.camera_centre_enu_mm = [-100_000_000, 100_000_000, -100_000_000];
    pose.world_from_camera_q = [16384, -16384, 16384, -16383];
    pose.horizontal_sigma_mm = u16::MAX;
    pose.vertical_sigma_mm = u16::MAX;
    pose.attitude_sigma_mdeg = u16::MAX;
    for detection in &mut keyframe.detections {
        detection.u_16th_px = u16::MAX;
        detection.v_16th_px = u16::MAX;
        detection.mask_area_px = 65_535;
        detection.flags = DETECTION_FLAGS_KNOWN;
    }
    let bytes = encoded(&Packet::Keyframe(keyframe));
    assert!(
        bytes.len() + fragment::HEADER_LEN <= TUNNEL_PAYLOAD_LEN,
        "{} bytes",
        bytes.len()
    );
}

#[test]
fn poseless_keyframe() {
    let packet = Packet::Keyframe(Keyframe {
        frame_seq: 5,
        capture_time_us: 100,
        pose: None,
        detections: heapless::Vec::new(),
    });
    check(&packet, &[PROTOCOL_VERSION, 0x01, 0x05, 0x64, 0x00, 0x00]);
}

#[test]
fn ack() {
    let packet = Packet::Ack(Ack {
        epoch: 513,
        next_expected: 128,
        received: heapless::Vec::from_slice(&[
            SeqRange {
                first: 130,
                last: 131,
            },
            SeqRange {
                first: 200,
                last: 200,
            },
        ])
        .unwrap(),
    });
    let expected = [
        PROTOCOL_VERSION,
        0x02, // Packet::Ack
        0x81,
        0x04, // epoch 513, varint
        0x80,
        0x01, // next_expected 128
        0x02, // two ranges
        0x82,
        0x01,
        0x83,
        0x01, // 130..=131
        0xc8,
        0x01,
        0xc8,
        0x01, // 200..=200
    ];
    check(&packet, &expected);
}

#[test]
fn nack() {
    let packet = Packet::Nack(Nack {
        epoch: 1,
        missing: heapless::Vec::from_slice(&[SeqRange { first: 3, last: 9 }]).unwrap(),
    });
    check(&packet, &[PROTOCOL_VERSION, 0x03, 0x01, 0x01, 0x03, 0x09]);
}

#[test]
fn status() {
    let packet = Packet::Status(Status {
        time_us: 1_000_000,
        fps_centi: 250,
        queue_depth: 3,
        spool_depth: 0,
        dropped_frames: 17,
        model_id: 0xdead_beef,
        flags: STATUS_FLAG_TELEMETRY_OK,
    });
    let expected = [
        PROTOCOL_VERSION,
        0x04, // Packet::Status
        0xc0,
        0x84,
        0x3d, // time 1 s
        0xfa,
        0x01, // 2.50 fps
        0x03, // queue depth
        0x00, // spool depth
        0x11, // dropped frames 17
        0xef,
        0xfd,
        0xb6,
        0xf5,
        0x0d, // model id 0xdeadbeef, varint
        0x01, // flags
    ];
    check(&packet, &expected);
}

#[test]
fn sync() {
    let packet = Packet::Sync(Sync {
        epoch: 7,
        oldest_unacked: 10,
        next_seq: 300,
    });
    check(&packet, &[PROTOCOL_VERSION, 0x05, 0x07, 0x0a, 0xac, 0x02]);
}

#[test]
fn conductor_samples() {
    let packet = Packet::Conductors(ConductorSamples {
        frame_seq: 300,
        samples: heapless::Vec::from_slice(&[
            CurveSample {
                u_16th_px: 1000 * 16 + 5, // 1000.3125 px
                v_16th_px: 500 * 16 + 8,  // 500.5 px
                weight_flags: 40,         // a row scan, weight 40 / 32 = 1.25 cells
            },
            CurveSample {
                u_16th_px: 16 * 16 + 8,
                v_16th_px: 2000 * 16 + 1,
                weight_flags: CURVE_SAMPLE_COLUMN | 127, // a column scan, weight saturated
            },
        ])
        .unwrap(),
    });
    let expected = cat(&[
        &[PROTOCOL_VERSION],
        &[0x06],       // Packet::Conductors
        &[0xac, 0x02], // frame_seq 300, varint
        &[0x02],       // 2 samples
        &[0x85, 0x3e], // u = 16005, u16 LE (fixed)
        &[0x48, 0x1f], // v = 8008
        &[0x28],       // weight 40, row scan
        &[0x08, 0x01], // u = 264
        &[0x01, 0x7d], // v = 32001
        &[0xff],       // column scan, weight 127
    ]);
    check(&packet, &expected);
    // 96 samples (the most) with the largest frame_seq: one envelope, five datagrams.
    let full = Packet::Conductors(ConductorSamples {
        frame_seq: u32::MAX,
        samples: heapless::Vec::from_slice(
            &[CurveSample {
                u_16th_px: u16::MAX,
                v_16th_px: u16::MAX,
                weight_flags: 0xff,
            }; MAX_CURVE_SAMPLES],
        )
        .unwrap(),
    });
    let bytes = encoded(&full);
    assert_eq!(bytes.len(), 1 + 1 + 5 + 1 + 5 * MAX_CURVE_SAMPLES);
    assert_eq!(fragment::fragment_count(bytes.len()), 5);
    assert!(full.is_reliable());
}

#[test]
fn tie_points() {
    let packet = Packet::Ties(TiePoints {
        frame_seq: 300,
        points: heapless::Vec::from_slice(&[
            TiePoint {
                track: 7,
                u_16th_px: 1000 * 16 + 5, // 1000.3125 px
                v_16th_px: 500 * 16 + 8,  // 500.5 px
            },
            TiePoint {
                track: 0xfffe,
                u_16th_px: 16 * 16 + 8,
                v_16th_px: 2000 * 16 + 1,
            },
        ])
        .unwrap(),
    });
    let expected = cat(&[
        &[PROTOCOL_VERSION],
        &[0x07],       // Packet::Ties
        &[0xac, 0x02], // frame_seq 300, varint
        &[0x02],       // 2 points
        &[0x07, 0x00], // track 7, u16 LE (fixed)
        &[0x85, 0x3e], // u = 16005
        &[0x48, 0x1f], // v = 8008
        &[0xfe, 0xff], // track 65534
        &[0x08, 0x01], // u = 264
        &[0x01, 0x7d], // v = 32001
    ]);
    check(&packet, &expected);
    // 64 points (the most) with the largest frame_seq: one envelope, four datagrams.
    let full = Packet::Ties(TiePoints {
        frame_seq: u32::MAX,
        points: (0..MAX_TIE_POINTS as u16)
            .map(|k| TiePoint {
                track: u16::MAX - k,
                u_16th_px: u16::MAX,
                v_16th_px: u16::MAX,
            })
            .collect(),
    });
    let bytes = encoded(&full);
    assert_eq!(bytes.len(), 1 + 1 + 5 + 1 + 6 * MAX_TIE_POINTS);
    assert_eq!(fragment::fragment_count(bytes.len()), 4);
    assert!(full.is_reliable());
}

pub fn sample_session_header() -> SessionHeader {
    SessionHeader {
        session_id: 42,
        system_id: 1,
        component_id: 191,
        origin: GeodeticOrigin {
            lat_deg: 30.5,
            lon_deg: 114.25,
            h_m: 20.0,
        },
        camera: sagscope_protocol::camera::CameraModel::phantom4rtk().into(),
        boresight_wxyz: [1.0, 0.0, 0.0, 0.0],
        model_id: 0x0102_0304,
        model_version: heapless::String::try_from("seg-v1").unwrap(),
    }
}

#[test]
fn session_header() {
    let header = sample_session_header();
    let c = header.camera;
    let f64s =
        |values: &[f64]| -> Vec<u8> { values.iter().flat_map(|v| v.to_le_bytes()).collect() };
    let f32s =
        |values: &[f32]| -> Vec<u8> { values.iter().flat_map(|v| v.to_le_bytes()).collect() };
    let expected = cat(&[
        &[PROTOCOL_VERSION, 0x00],    // Packet::SessionHeader
        &[0x2a],                      // session id 42
        &[0x01, 0xbf],                // system id 1, component id 191 (u8 raw)
        &f64s(&[30.5, 114.25, 20.0]), // origin, f64 LE
        &[0x80, 0x1e, 0xf0, 0x10],    // 3840 × 2160 px, varint
        &f64s(&[c.f_px, c.x0_px, c.y0_px, c.k1, c.k2, c.p1, c.p2, c.a, c.b]),
        &f32s(&[1.0, 0.0, 0.0, 0.0]), // boresight, f32 LE
        &[0x84, 0x86, 0x88, 0x08],    // model id 0x01020304, varint
        &[0x06],                      // version string length
        b"seg-v1",
    ]);
    check(&Packet::SessionHeader(header), &expected);
    assert_eq!(c.f_px, 2668.048);
}
