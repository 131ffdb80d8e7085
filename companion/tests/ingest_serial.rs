//! The ground service over a serial line: a pseudo-terminal pair stands in for the telemetry radio. The
//! ground opens the slave end by path through the same `--listen serial:PATH:BAUD` parsing and the same
//! `run` as UDP; the vehicle writes signed frames into the master end. Everything is acknowledged and
//! stored, although the line delivers the frames as an unframed byte stream.

#[path = "ingest_common/vehicle.rs"]
mod vehicle;

use std::time::Duration;

use sagscope_companion::ingest::serial::SerialLink;
use sagscope_companion::ingest::transport::GroundAddress;
use sagscope_companion::service::{ServiceConfig, run};
use sagscope_companion::store::Store;
use sagscope_protocol::carrier::{CarrierConfig, SigningKey};
use sagscope_protocol::link::Link;
use serialport::{SerialPort, TTYPort};
use vehicle::{KEY, Vehicle, header, keyframe};

const KEYFRAMES: u32 = 40;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn service_over_a_pty_serial_line_acknowledges_and_stores_everything() {
    let (master, slave) = TTYPort::pair().expect("pseudo-terminal pair (/dev/ptmx)");
    let slave_path = slave.name().expect("the slave end has a path");
    let address = GroundAddress::parse(&format!("serial:{slave_path}:57600")).unwrap();
    assert!(matches!(
        address,
        GroundAddress::Serial { baud: 57_600, .. }
    ));
    let ground_link = address.open().await.unwrap();
    drop(slave);
    let air = SerialLink::from_port(Box::new(master), "pty master".into()).unwrap();

    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("serial.db");
    let config = ServiceConfig::new(
        CarrierConfig::signed(255, 190, SigningKey(KEY), 0),
        db.clone(),
    );
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let service = tokio::spawn(run(config, ground_link, None, None, async {
        let _ = stop_rx.await;
    }));

    let mut v = Vehicle::new(21, 2);
    v.push(&header(900, 21));
    for f in 0..KEYFRAMES {
        v.push(&keyframe(f, 3));
    }
    let start = std::time::Instant::now();
    let mut buf = vec![0u8; 65536];
    let mut chunks_in = 0u64;
    while start.elapsed() < Duration::from_secs(20) && !v.sender.is_idle() {
        let now_us = start.elapsed().as_micros() as u64;
        for frame in v.transmit(now_us) {
            air.send(&frame).await.unwrap();
        }
        while let Ok(Ok(n)) =
            tokio::time::timeout(Duration::from_millis(10), air.recv(&mut buf)).await
        {
            chunks_in += 1;
            v.feedback(&buf[..n], start.elapsed().as_micros() as u64);
        }
    }
    assert!(
        v.sender.is_idle(),
        "not fully acknowledged over serial after {:?}: {} of {} acked",
        start.elapsed(),
        v.acked.len(),
        KEYFRAMES + 1
    );
    assert!(chunks_in > 0);
    assert_eq!(v.misaddressed, 0);
    stop_tx.send(()).unwrap();
    let report = service.await.unwrap().unwrap();
    assert_eq!(report.ingest.committed, u64::from(KEYFRAMES + 1));
    assert_eq!(report.carrier.bad_signature, 0);

    let store = Store::open(&db, Default::default()).unwrap();
    let sessions = store.sessions().unwrap();
    assert_eq!(sessions.len(), 1);
    assert_eq!(sessions[0].key.session_uid, 900);
    let frames = store.keyframes(sessions[0].id).unwrap();
    assert_eq!(frames.len() as u32, KEYFRAMES);
    assert!(frames.iter().all(|k| k.detections.len() == 3));
}

/// A read on a serial link whose buffer is smaller than what arrived returns the rest on the next call.
#[tokio::test]
async fn serial_link_splits_chunks_larger_than_the_buffer() {
    let (master, slave) = TTYPort::pair().expect("pseudo-terminal pair (/dev/ptmx)");
    let a = SerialLink::from_port(Box::new(master), "master".into()).unwrap();
    let b = SerialLink::from_port(Box::new(slave), "slave".into()).unwrap();
    let message: Vec<u8> = (0..=255u8).cycle().take(1000).collect();
    a.send(&message).await.unwrap();
    let mut got = Vec::new();
    let mut small = [0u8; 7];
    while got.len() < message.len() {
        let n = tokio::time::timeout(Duration::from_secs(5), b.recv(&mut small))
            .await
            .expect("bytes arrive")
            .unwrap();
        assert!(n <= small.len());
        got.extend_from_slice(&small[..n]);
    }
    assert_eq!(got, message);
}
