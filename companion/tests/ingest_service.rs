//! The live service over an in-memory link: two vehicles, bad traffic counted and dropped, everything
//! acknowledged is stored, and replaying the recorded capture gives the same solutions as live.

#[path = "ingest_common/vehicle.rs"]
mod vehicle;

use std::time::Duration;

use sagscope_companion::ingest::solver::{SolveOutcome, SolverError, SurveySolver};
use sagscope_companion::service::{ServiceConfig, run};
use sagscope_companion::store::{
    ConductorSamplesRecord, KeyframeRecord, SessionRecord, SpanRecord, Store, StreamKey,
    TiePointsRecord,
};
use sagscope_protocol::carrier::{Carrier, CarrierConfig, SigningKey};
use sagscope_protocol::link::{Link, MemoryLink};
use vehicle::{KEY, Vehicle, header, keyframe};

/// Deterministic stand-in for the geometry solve: one span record summarising the keyframes.
struct CountingSolver;

impl SurveySolver for CountingSolver {
    fn settings(&self) -> serde_json::Value {
        serde_json::json!({"solver": "counting"})
    }
    fn solve(
        &mut self,
        session: &SessionRecord,
        keyframes: &[KeyframeRecord],
        _samples: &[ConductorSamplesRecord],
        _ties: &[TiePointsRecord],
    ) -> Result<SolveOutcome, SolverError> {
        let n_det: usize = keyframes.iter().map(|k| k.detections.len()).sum();
        let mean_e: f64 = keyframes
            .iter()
            .filter_map(|k| k.pose.map(|p| p.position_enu_m.x))
            .sum::<f64>()
            / keyframes.len().max(1) as f64;
        Ok(SolveOutcome {
            spans: vec![SpanRecord {
                span: 1,
                phase: "L".into(),
                from_tower: "T1".into(),
                to_tower: "T2".into(),
                true_sag_m: None,
                sag_m: Some(mean_e),
                parabola_sag_m: None,
                catenary_sag_m: Some(mean_e),
                perp_sag_m: None,
                sigma_m: None,
                n_spacers: n_det as u32,
                status: "ok".into(),
                detail: serde_json::json!({
                    "frames": keyframes.iter().map(|k| k.frame_id).collect::<Vec<_>>(),
                    "system": session.key.system_id,
                }),
            }],
            summary: serde_json::json!({"n_keyframes": keyframes.len()}),
            poses: Vec::new(),
        })
    }
}

fn ground_carrier() -> CarrierConfig {
    CarrierConfig::signed(255, 190, SigningKey(KEY), 0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_vehicles_bad_traffic_and_replay_equals_live() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("live.db");
    let capture = dir.path().join("live.tlog");
    let mut config = ServiceConfig::new(ground_carrier(), db.clone());
    config.capture = Some(capture.clone());
    config.solve_interval = Duration::from_millis(50);
    let (ground_end, air) = MemoryLink::pair();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let service = tokio::spawn(run(
        config,
        ground_end,
        Some(Box::new(CountingSolver)),
        None,
        async {
            let _ = stop_rx.await;
        },
    ));

    let mut vehicles = [Vehicle::new(1, 3), Vehicle::new(2, 3)];
    for (i, v) in vehicles.iter_mut().enumerate() {
        v.push(&header(77 + i as u32, v.system_id));
        for f in 0..40 {
            v.push(&keyframe(f, (f as usize % 4) + i));
        }
    }
    // Bad traffic: noise, an unsigned frame and a frame signed with another key, all carrying a valid datagram.
    let mut unsigned = Carrier::new(CarrierConfig {
        key: None,
        ..CarrierConfig::signed(9, 191, SigningKey(KEY), 0)
    });
    let mut wrong_key = Carrier::new(CarrierConfig::signed(9, 191, SigningKey([0x11; 32]), 0));
    let mut probe = Vehicle::new(9, 1);
    probe.push(&header(5, 9));
    let datagram_frames = probe.transmit(0);
    air.send(&[0x00, 0x13, 0xfd, 0x02, 0x99, 0x42])
        .await
        .unwrap();
    for f in &datagram_frames {
        // Re-wrap the probe's datagram: payload starts after the 10-byte header + 5 TUNNEL bytes.
        let len = usize::from(f[1]);
        let tunnel = &f[10..10 + len];
        let payload = &tunnel[5..5 + usize::from(tunnel[4]).min(tunnel.len() - 5)];
        air.send(&unsigned.encode_tunnel(payload).unwrap())
            .await
            .unwrap();
        air.send(&wrong_key.encode_tunnel(payload).unwrap())
            .await
            .unwrap();
    }

    let start = std::time::Instant::now();
    let mut buf = vec![0u8; 65536];
    while start.elapsed() < Duration::from_secs(20) {
        let now_us = start.elapsed().as_micros() as u64;
        for v in vehicles.iter_mut() {
            for frame in v.transmit(now_us) {
                air.send(&frame).await.unwrap();
            }
        }
        while let Ok(Ok(n)) =
            tokio::time::timeout(Duration::from_millis(10), air.recv(&mut buf)).await
        {
            let now_us = start.elapsed().as_micros() as u64;
            for v in vehicles.iter_mut() {
                v.feedback(&buf[..n], now_us);
            }
        }
        if vehicles.iter().all(|v| v.sender.is_idle()) {
            break;
        }
    }
    for v in &vehicles {
        assert!(
            v.sender.is_idle(),
            "vehicle {} not fully acknowledged",
            v.system_id
        );
        assert_eq!(v.acked.len(), 41);
    }
    stop_tx.send(()).unwrap();
    let report = service.await.unwrap().unwrap();
    assert!(
        report.carrier.unsigned_rejected >= 1,
        "{:?}",
        report.carrier
    );
    assert!(report.carrier.bad_signature >= 1, "{:?}", report.carrier);
    assert!(report.carrier.garbage_bytes >= 1, "{:?}", report.carrier);
    assert_eq!(report.ingest.committed, 82);

    // Separate sessions per vehicle, everything acknowledged is stored.
    let store = Store::open(&db, Default::default()).unwrap();
    let sessions = store.sessions().unwrap();
    assert_eq!(sessions.len(), 2);
    for (i, v) in vehicles.iter().enumerate() {
        let s = sessions
            .iter()
            .find(|s| s.key.system_id == v.system_id)
            .unwrap();
        assert_eq!(s.key.session_uid, 77 + i as u32);
        let stream = StreamKey {
            system_id: v.system_id,
            component_id: 191,
            epoch: 3,
        };
        let stored: std::collections::BTreeSet<u32> =
            store.accepted_seqs(stream).unwrap().into_iter().collect();
        assert!(v.acked.is_subset(&stored));
        let frames = store.keyframes(s.id).unwrap();
        assert_eq!(frames.len(), 40);
        let dets: usize = frames.iter().map(|k| k.detections.len()).sum();
        assert_eq!(dets, (0..40).map(|f| (f % 4) + i).sum::<usize>());
    }
    drop(store);

    // The last live solution of each session equals the replay of the capture.
    let mut solver = CountingSolver;
    let replayed = sagscope_companion::replay::replay(
        &capture,
        &dir.path().join("replay.db"),
        ground_carrier(),
        &mut solver,
        0,
    )
    .unwrap();
    assert_eq!(replayed.solutions.len(), 2);
    for r in &replayed.solutions {
        let live = report
            .solutions
            .iter()
            .rfind(|s| s.session.key == r.session.key)
            .expect("a live solution per session");
        assert_eq!(live.outcome, r.outcome, "session {:?}", r.session.key);
        assert_eq!(live.n_keyframes, 40);
    }
    let cap = replayed.capture.unwrap();
    assert!(cap.carrier.unsigned_rejected >= 1 && cap.carrier.bad_signature >= 1);
}
