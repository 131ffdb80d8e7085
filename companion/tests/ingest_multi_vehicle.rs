//! Several vehicles on one listening UDP port: the service answers each vehicle at the address its own
//! verified frames came from (not the last datagram's sender), so every vehicle is fully acknowledged,
//! none receives another's feedback, and each keeps its own session in the store.

#[path = "ingest_common/vehicle.rs"]
mod vehicle;

use std::time::Duration;

use sagscope_companion::service::{ServiceConfig, run};
use sagscope_companion::store::{Store, StreamKey};
use sagscope_protocol::carrier::{CarrierConfig, SigningKey};
use sagscope_protocol::link::{Link, UdpLink};
use vehicle::{KEY, Vehicle, header, keyframe};

const KEYFRAMES: u32 = 30;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn vehicles_on_one_udp_port_get_their_own_acks_and_sessions() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("multi.db");
    let config = ServiceConfig::new(
        CarrierConfig::signed(255, 190, SigningKey(KEY), 0),
        db.clone(),
    );
    let ground = UdpLink::open_str("udpin:127.0.0.1:0").await.unwrap();
    let ground_addr = ground.local_addr().unwrap();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let service = tokio::spawn(run(config, ground, None, None, async {
        let _ = stop_rx.await;
    }));

    // Three vehicles, each with its own socket (own source port) towards the one ground port.
    let mut fleet = Vec::new();
    for (i, system_id) in [11u8, 12, 13].into_iter().enumerate() {
        let mut v = Vehicle::new(system_id, 5);
        v.push(&header(500 + i as u32, system_id));
        for f in 0..KEYFRAMES {
            v.push(&keyframe(f, 1 + i));
        }
        let link = UdpLink::open_str(&format!("udpout:{ground_addr}"))
            .await
            .unwrap();
        fleet.push((v, link));
    }

    let start = std::time::Instant::now();
    let mut buf = vec![0u8; 65536];
    let mut feedback_frames = [0u64; 3];
    while start.elapsed() < Duration::from_secs(20) {
        let now_us = start.elapsed().as_micros() as u64;
        for (v, link) in fleet.iter_mut() {
            for frame in v.transmit(now_us) {
                link.send(&frame).await.unwrap();
            }
        }
        for (k, (v, link)) in fleet.iter_mut().enumerate() {
            while let Ok(Ok(n)) =
                tokio::time::timeout(Duration::from_millis(5), link.recv(&mut buf)).await
            {
                feedback_frames[k] += 1;
                v.feedback(&buf[..n], start.elapsed().as_micros() as u64);
            }
        }
        if fleet.iter().all(|(v, _)| v.sender.is_idle()) {
            break;
        }
    }
    for (k, (v, _)) in fleet.iter().enumerate() {
        assert!(
            v.sender.is_idle(),
            "vehicle {} not fully acknowledged after {:?}",
            v.system_id,
            start.elapsed()
        );
        assert_eq!(
            v.acked.len() as u32,
            KEYFRAMES + 1,
            "vehicle {}",
            v.system_id
        );
        assert!(feedback_frames[k] > 0);
        assert_eq!(
            v.misaddressed, 0,
            "vehicle {} received feedback meant for another vehicle",
            v.system_id
        );
    }
    stop_tx.send(()).unwrap();
    let report = service.await.unwrap().unwrap();
    assert_eq!(report.ingest.committed, 3 * u64::from(KEYFRAMES + 1));
    assert_eq!(report.send_failures, 0);

    let store = Store::open(&db, Default::default()).unwrap();
    let sessions = store.sessions().unwrap();
    assert_eq!(sessions.len(), 3);
    for (i, (v, _)) in fleet.iter().enumerate() {
        let s = sessions
            .iter()
            .find(|s| s.key.system_id == v.system_id)
            .expect("a session per vehicle");
        assert_eq!(s.key.session_uid, 500 + i as u32);
        let frames = store.keyframes(s.id).unwrap();
        assert_eq!(frames.len() as u32, KEYFRAMES);
        assert!(frames.iter().all(|k| k.detections.len() == 1 + i));
        let stream = StreamKey {
            system_id: v.system_id,
            component_id: 191,
            epoch: 5,
        };
        let stored: std::collections::BTreeSet<u32> =
            store.accepted_seqs(stream).unwrap().into_iter().collect();
        assert!(v.acked.is_subset(&stored));
    }
}
