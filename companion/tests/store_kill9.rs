//! Durability: the real `sagscope-ground serve` process is killed with SIGKILL mid-stream; everything it
//! had acknowledged must be in the database, and after a restart the vehicle completes the survey.

#[path = "ingest_common/vehicle.rs"]
mod vehicle;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use sagscope_companion::store::{Durability, Store, StreamKey};
use sagscope_protocol::link::{Link, UdpLink};
use vehicle::{KEY, Vehicle, header, keyframe};

fn spawn_ground(
    port: u16,
    key_file: &std::path::Path,
    db: &std::path::Path,
    out: &std::path::Path,
) -> Child {
    Command::new(env!("CARGO_BIN_EXE_sagscope-ground"))
        .args([
            "serve",
            "--listen",
            &format!("udpin:127.0.0.1:{port}"),
            "--key-file",
        ])
        .arg(key_file)
        .arg("--db")
        .arg(db)
        .arg("--out")
        .arg(out)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

const FRAMES: u32 = 300;

async fn pump(
    vehicle: &mut Vehicle,
    link: &UdpLink,
    start: Instant,
    until: impl Fn(&Vehicle) -> bool,
    limit: Duration,
) {
    let mut buf = vec![0u8; 65536];
    let t0 = Instant::now();
    while t0.elapsed() < limit && !until(vehicle) {
        let now_us = start.elapsed().as_micros() as u64;
        // Pace the vehicle: a few frames per round, like a radio.
        for frame in vehicle.transmit(now_us).into_iter().take(64) {
            let _ = link.send(&frame).await;
        }
        while let Ok(Ok(n)) =
            tokio::time::timeout(Duration::from_millis(5), link.recv(&mut buf)).await
        {
            vehicle.feedback(&buf[..n], start.elapsed().as_micros() as u64);
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_loses_nothing_acknowledged() {
    let dir = tempfile::tempdir().unwrap();
    let key_file = dir.path().join("key.hex");
    std::fs::write(&key_file, hex::encode(KEY)).unwrap();
    let db = dir.path().join("ground.db");
    let out = dir.path().join("out");
    let port = std::net::UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();

    let mut ground = spawn_ground(port, &key_file, &db, &out);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let link = UdpLink::open_str(&format!("udpout:127.0.0.1:{port}"))
        .await
        .unwrap();
    let mut vehicle = Vehicle::new(1, 4);
    vehicle.push(&header(11, 1));
    for f in 0..FRAMES {
        vehicle.push(&keyframe(f, 3));
    }
    let start = Instant::now();
    // Stream until part of the survey is acknowledged, then SIGKILL the ground mid-stream.
    pump(
        &mut vehicle,
        &link,
        start,
        |v| v.acked.len() >= 60,
        Duration::from_secs(30),
    )
    .await;
    ground.kill().unwrap();
    ground.wait().unwrap();
    let acked_before = vehicle.acked.clone();
    assert!(
        acked_before.len() >= 60,
        "only {} acknowledged",
        acked_before.len()
    );
    assert!(
        acked_before.len() < FRAMES as usize + 1,
        "killed too late to prove anything"
    );

    let stream = StreamKey {
        system_id: 1,
        component_id: 191,
        epoch: 4,
    };
    {
        let store = Store::open(&db, Durability::Full).unwrap();
        let stored: std::collections::BTreeSet<u32> =
            store.accepted_seqs(stream).unwrap().into_iter().collect();
        let lost: Vec<_> = acked_before.difference(&stored).collect();
        assert!(lost.is_empty(), "acknowledged but not stored: {lost:?}");
    }

    // Restart: the vehicle completes the survey and nothing is duplicated.
    let mut ground = spawn_ground(port, &key_file, &db, &out);
    tokio::time::sleep(Duration::from_millis(500)).await;
    pump(
        &mut vehicle,
        &link,
        start,
        |v| v.sender.is_idle(),
        Duration::from_secs(60),
    )
    .await;
    assert!(
        vehicle.sender.is_idle(),
        "survey not completed after restart: {} acked",
        vehicle.acked.len()
    );
    ground.kill().unwrap();
    ground.wait().unwrap();
    let store = Store::open(&db, Durability::Full).unwrap();
    assert_eq!(
        store.accepted_seqs(stream).unwrap().len(),
        FRAMES as usize + 1
    );
    let session = store.sessions().unwrap()[0].id;
    let frames = store.keyframes(session).unwrap();
    assert_eq!(frames.len(), FRAMES as usize);
    assert_eq!(
        store.counts(session).unwrap().detections,
        u64::from(FRAMES) * 3
    );
}
