//! Store round trip: what goes in comes out, duplicates are ignored, sessions stay apart.

use nalgebra::{UnitQuaternion, Vector3};
use sagscope_companion::store::*;
use sagscope_protocol::camera::CameraModel;
use sagscope_protocol::geodesy::Geodetic;

fn header(uid: u32) -> SessionHeader {
    SessionHeader {
        session_uid: uid,
        origin: Geodetic {
            lat_deg: 30.5,
            lon_deg: 114.25,
            h_m: 21.5,
        },
        camera: CameraModel::phantom4rtk(),
        boresight_wxyz: [1.0, 0.0, 0.0, 0.0],
        model_id: 0xdead_beef,
        model_version: "unet-s4-int8".into(),
    }
}

fn keyframe(epoch: u16, frame_id: u32, n_det: usize) -> KeyframeRecord {
    KeyframeRecord {
        epoch,
        frame_id,
        capture_time_us: 1_000_000 + u64::from(frame_id) * 100_000,
        pose: Some(PoseRecord {
            position_enu_m: Vector3::new(f64::from(frame_id) * 1.5, -3.25, 45.0),
            world_from_camera: UnitQuaternion::from_euler_angles(
                0.1,
                -0.2,
                f64::from(frame_id) * 0.01,
            ),
            horizontal_sigma_m: 0.02,
            vertical_sigma_m: 0.03,
            attitude_sigma_rad: 0.001,
            gnss_fix_type: 6,
        }),
        detections: (0..n_det)
            .map(|i| DetectionRecord {
                u_px: 100.0 + i as f64 * 10.0625,
                v_px: 2000.5 - i as f64,
                area_px: 350.0,
                score: 0.75,
                flags: (i % 2) as u8,
            })
            .collect(),
    }
}

fn packet(stream: StreamKey, seq: u32, content: PacketContent) -> IncomingPacket {
    IncomingPacket {
        stream,
        reliable: !matches!(content, PacketContent::Status(_)),
        seq,
        received_unix_ms: 1_700_000_000_000 + i64::from(seq),
        payload: vec![1, seq as u8, 0xaa],
        content,
    }
}

const VEHICLE_A: StreamKey = StreamKey {
    system_id: 1,
    component_id: 191,
    epoch: 7,
};
const VEHICLE_B: StreamKey = StreamKey {
    system_id: 2,
    component_id: 191,
    epoch: 7,
};

#[test]
fn round_trip_keyframes_status_and_solutions() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("ground.db");
    let mut store = Store::open(&path, Durability::Full).unwrap();
    assert_eq!(store.journal_mode().unwrap(), "wal");
    assert_eq!(store.schema_version().unwrap(), schema::SCHEMA_VERSION);

    let frames: Vec<_> = (0..5).map(|i| keyframe(7, i, i as usize)).collect();
    let mut batch = vec![packet(VEHICLE_A, 0, PacketContent::Header(header(42)))];
    for (i, f) in frames.iter().enumerate() {
        batch.push(packet(
            VEHICLE_A,
            i as u32 + 1,
            PacketContent::Keyframe(f.clone()),
        ));
    }
    batch.push(packet(
        VEHICLE_A,
        0,
        PacketContent::Status(StatusRecord {
            time_us: 5,
            status: serde_json::json!({"queue_depth": 3}),
        }),
    ));
    let pose_less = KeyframeRecord {
        pose: None,
        ..keyframe(7, 99, 1)
    };
    batch.push(packet(
        VEHICLE_A,
        6,
        PacketContent::Keyframe(pose_less.clone()),
    ));
    let outcome = store.commit_batch(&batch).unwrap();
    assert_eq!(outcome.n_inserted(), batch.len());
    assert_eq!(outcome.new_streams, vec![VEHICLE_A]);
    assert_eq!(outcome.updated_sessions.len(), 1);
    drop(store);

    // Reopen: everything is there, exactly.
    let mut store = Store::open(&path, Durability::Full).unwrap();
    let sessions = store.sessions().unwrap();
    assert_eq!(sessions.len(), 1);
    let s = &sessions[0];
    assert_eq!(s.key.session_uid, 42);
    assert_eq!(s.key.system_id, 1);
    assert_eq!(s.header, header(42));
    let got = store.keyframes(s.id).unwrap();
    let mut want = frames.clone();
    want.push(pose_less);
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(g.frame_id, w.frame_id);
        assert_eq!(g.capture_time_us, w.capture_time_us);
        assert_eq!(g.detections, w.detections);
        match (&g.pose, &w.pose) {
            (Some(gp), Some(wp)) => {
                assert_eq!(gp.position_enu_m, wp.position_enu_m);
                assert!(gp.world_from_camera.angle_to(&wp.world_from_camera) < 1e-12);
                assert_eq!(gp.horizontal_sigma_m, wp.horizontal_sigma_m);
                assert_eq!(gp.gnss_fix_type, wp.gnss_fix_type);
            }
            (None, None) => {}
            other => panic!("pose mismatch {other:?}"),
        }
    }
    let counts = store.counts(s.id).unwrap();
    assert_eq!(counts.packets, batch.len() as u64);
    assert_eq!(counts.keyframes, 6);
    assert_eq!(counts.detections, 1 + 2 + 3 + 4 + 1);
    assert_eq!(
        store.status_reports(s.id).unwrap()[0].status["queue_depth"],
        3
    );
    assert_eq!(
        store.accepted_seqs(VEHICLE_A).unwrap(),
        vec![0, 1, 2, 3, 4, 5, 6]
    );
    assert_eq!(store.packets().unwrap()[3].payload, vec![1, 3, 0xaa]);

    // Solutions.
    assert!(store.latest_solution(Some(s.id)).unwrap().is_none());
    let span = SpanRecord {
        span: 1,
        phase: "L".into(),
        from_tower: "T1".into(),
        to_tower: "T2".into(),
        true_sag_m: None,
        sag_m: Some(12.25),
        parabola_sag_m: Some(12.2),
        catenary_sag_m: Some(12.25),
        perp_sag_m: Some(12.1),
        sigma_m: Some(0.05),
        n_spacers: 8,
        status: "ok".into(),
        detail: serde_json::json!({"rms_m": 0.01}),
    };
    let settings = serde_json::json!({"huber_px": 2.0});
    for n in [3, 6] {
        store
            .insert_solution(
                Some(s.id),
                1,
                n,
                &settings,
                &serde_json::json!({}),
                std::slice::from_ref(&span),
            )
            .unwrap();
    }
    let sol = store.latest_solution(Some(s.id)).unwrap().unwrap();
    assert_eq!(sol.n_keyframes, 6);
    assert_eq!(sol.spans, vec![span]);
    assert_eq!(sol.settings, settings);
}

#[test]
fn duplicates_are_ignored_and_reported() {
    let mut store = Store::open_in_memory().unwrap();
    let batch = vec![
        packet(VEHICLE_A, 0, PacketContent::Header(header(1))),
        packet(VEHICLE_A, 1, PacketContent::Keyframe(keyframe(7, 10, 2))),
    ];
    assert_eq!(
        store.commit_batch(&batch).unwrap().inserted,
        vec![true, true]
    );
    // Same seq again, plus the same frame re-sent under a new seq: neither duplicates a keyframe.
    let again = vec![
        packet(VEHICLE_A, 1, PacketContent::Keyframe(keyframe(7, 10, 2))),
        packet(VEHICLE_A, 2, PacketContent::Keyframe(keyframe(7, 10, 2))),
    ];
    let outcome = store.commit_batch(&again).unwrap();
    assert_eq!(outcome.inserted, vec![false, true]);
    assert!(outcome.updated_sessions.is_empty());
    let s = store.sessions().unwrap()[0].id;
    assert_eq!(store.counts(s).unwrap().keyframes, 1);
    assert_eq!(store.counts(s).unwrap().detections, 2);
}

#[test]
fn vehicles_and_restarts_keep_separate_sessions() {
    let mut store = Store::open_in_memory().unwrap();
    // Vehicle B's keyframe arrives before its header: stored, attached to the session later.
    let early = vec![
        packet(VEHICLE_A, 0, PacketContent::Header(header(5))),
        packet(VEHICLE_B, 1, PacketContent::Keyframe(keyframe(7, 1, 1))),
        packet(VEHICLE_A, 1, PacketContent::Keyframe(keyframe(7, 1, 3))),
    ];
    store.commit_batch(&early).unwrap();
    assert_eq!(store.sessions().unwrap().len(), 1);
    let late = store
        .commit_batch(&[packet(VEHICLE_B, 0, PacketContent::Header(header(5)))])
        .unwrap();
    assert_eq!(late.updated_sessions.len(), 1);
    // Vehicle A restarts (new epoch) in the same survey session: same session, second stream.
    let a2 = StreamKey {
        epoch: 8,
        ..VEHICLE_A
    };
    store
        .commit_batch(&[
            packet(a2, 0, PacketContent::Header(header(5))),
            // Frame 1 re-sent from the spool under the new epoch (same frame id and capture time): one keyframe.
            packet(a2, 1, PacketContent::Keyframe(keyframe(8, 1, 2))),
            packet(a2, 2, PacketContent::Keyframe(keyframe(8, 2, 2))),
        ])
        .unwrap();
    let sessions = store.sessions().unwrap();
    assert_eq!(sessions.len(), 2, "one session per vehicle");
    let a = sessions.iter().find(|s| s.key.system_id == 1).unwrap();
    let b = sessions.iter().find(|s| s.key.system_id == 2).unwrap();
    let ka = store.keyframes(a.id).unwrap();
    let kb = store.keyframes(b.id).unwrap();
    assert_eq!(
        ka.iter().map(|k| (k.epoch, k.frame_id)).collect::<Vec<_>>(),
        vec![(7, 1), (8, 2)]
    );
    assert_eq!(kb.len(), 1);
    assert_eq!(kb[0].detections.len(), 1);
    assert_eq!(store.accepted_seqs(VEHICLE_B).unwrap(), vec![0, 1]);
}

#[test]
fn newer_schema_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("future.db");
    {
        let conn = rusqlite::Connection::open(&path).unwrap();
        conn.pragma_update(None, "user_version", 99).unwrap();
    }
    match Store::open(&path, Durability::Normal) {
        Err(StoreError::SchemaTooNew { found: 99, .. }) => {}
        other => panic!("expected SchemaTooNew, got {other:?}"),
    }
}

#[test]
fn conductor_samples_are_stored_as_received() {
    use sagscope_companion::ingest::decode::decode_message;
    use sagscope_protocol::envelope;
    use sagscope_protocol::packets::{ConductorSamples, CurveSample, Packet};

    let samples = [
        CurveSample::from_domain(&nalgebra::Vector2::new(1000.25, 40.5), false, 1.5).unwrap(),
        CurveSample::from_domain(&nalgebra::Vector2::new(8.5, 2000.0625), true, 0.75).unwrap(),
    ];
    let sent = Packet::Conductors(ConductorSamples::new(12, &samples).0);
    let mut buf = [0u8; 1024];
    let payload = envelope::encode(&sent, &mut buf).unwrap().to_vec();
    let (_, content) = decode_message(&payload).unwrap();
    assert_eq!(content, PacketContent::Conductors);
    assert_eq!(content.kind(), "conductors");

    let mut store = Store::open_in_memory().unwrap();
    let batch = vec![
        packet(VEHICLE_A, 0, PacketContent::Header(header(1))),
        packet(VEHICLE_A, 1, PacketContent::Keyframe(keyframe(7, 12, 1))),
        IncomingPacket {
            payload: payload.clone(),
            ..packet(VEHICLE_A, 2, content)
        },
    ];
    assert_eq!(
        store.commit_batch(&batch).unwrap().inserted,
        vec![true, true, true]
    );
    let stored = store.packets().unwrap();
    let back = stored.iter().find(|p| p.seq == 2).unwrap();
    assert!(back.reliable);
    assert_eq!(back.payload, payload);
    assert_eq!(envelope::decode(&back.payload).unwrap(), sent);
    // The keyframe's own records are untouched by its samples, which read back decoded.
    let s = store.sessions().unwrap()[0].id;
    assert_eq!(store.counts(s).unwrap().keyframes, 1);
    let read = store.conductor_samples(s).unwrap();
    assert_eq!(read.len(), 1);
    assert_eq!((read[0].epoch, read[0].frame_id), (VEHICLE_A.epoch, 12));
    let expected = [
        CurveSampleRecord {
            u_px: 1000.25,
            v_px: 40.5,
            column: false,
            weight: 1.5,
        },
        CurveSampleRecord {
            u_px: 8.5,
            v_px: 2000.0625,
            column: true,
            weight: 0.75,
        },
    ];
    assert_eq!(read[0].samples, expected);
    // A stored "conductors" row whose bytes are something else is an error, not a panic.
    let mut broken = Store::open_in_memory().unwrap();
    let batch = vec![
        packet(VEHICLE_A, 0, PacketContent::Header(header(1))),
        packet(VEHICLE_A, 1, PacketContent::Conductors),
    ];
    broken.commit_batch(&batch).unwrap();
    let s = broken.sessions().unwrap()[0].id;
    assert!(matches!(
        broken.conductor_samples(s),
        Err(StoreError::UndecodablePacket { .. })
    ));
}
