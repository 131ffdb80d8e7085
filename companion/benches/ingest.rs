//! Ingest throughput benchmark (harness = false, prints one table).
//!
//! "service": signed MAVLink 2 TUNNEL frames of keyframe packets (pose + 6 detections each) go through the
//! real service path — [`MemoryLink`] → carrier (signature check) → reliability receiver → decode →
//! batched SQLite WAL commit → `Ack` back to a protocol [`Sender`] that keeps its window full. The clock
//! runs from the first frame sent to the last message acknowledged (everything committed).
//! "raw inserts": the same rows (already decoded) written with `Store::commit_batch` in the batch size the
//! service used (its committed messages ÷ commits), with nothing else: the SQLite ceiling of the path.
//!
//! Frames/commits/batch are those of the last run; wall times are medians.
//!
//! `cargo bench -p sagscope-companion --bench ingest [-- PACKETS]` (default 20000).

use std::path::Path;
use std::time::{Duration, Instant};

use nalgebra::{UnitQuaternion, Vector2, Vector3};
use sagscope_companion::ingest::decode::{decode_message, with_epoch};
use sagscope_companion::service::{ServiceConfig, run};
use sagscope_companion::store::{Durability, IncomingPacket, Store, StreamKey};
use sagscope_protocol::camera::CameraModel;
use sagscope_protocol::carrier::{Carrier, CarrierConfig, SigningKey};
use sagscope_protocol::envelope::{self, MAX_PACKET_LEN};
use sagscope_protocol::link::{Link, MemoryLink};
use sagscope_protocol::packets::{
    Detection, GeodeticOrigin, Keyframe, Packet, Pose, SessionHeader,
};
use sagscope_protocol::quantize::{PoseAccuracy, wire_string};
use sagscope_protocol::reliability::{Sender, SenderConfig};

const KEY: [u8; 32] = [0x5a; 32];
const SYSTEM_ID: u8 = 1;
const COMPONENT_ID: u8 = 191;
const EPOCH: u16 = 1;
const DETECTIONS: usize = 6;
/// Messages the vehicle keeps unacknowledged (below the sender's 512 slots and the 1024 window).
const IN_FLIGHT: usize = 480;
const RUNS: usize = 3;

fn packets(n_keyframes: usize) -> Vec<Vec<u8>> {
    let mut out = Vec::with_capacity(n_keyframes + 1);
    let mut buf = [0u8; MAX_PACKET_LEN];
    let header = Packet::SessionHeader(SessionHeader {
        session_id: 1,
        system_id: SYSTEM_ID,
        component_id: COMPONENT_ID,
        origin: GeodeticOrigin {
            lat_deg: 30.5,
            lon_deg: 114.3,
            h_m: 20.0,
        },
        camera: CameraModel::phantom4rtk().into(),
        boresight_wxyz: [1.0, 0.0, 0.0, 0.0],
        model_id: 1,
        model_version: wire_string("bench").expect("short"),
    });
    out.push(
        envelope::encode(&header, &mut buf)
            .expect("encodes")
            .to_vec(),
    );
    for f in 0..n_keyframes {
        let pose = Pose::from_domain(
            &Vector3::new(f as f64 * 2.5, 3.0, 45.0),
            &UnitQuaternion::from_euler_angles(3.1, 0.01, 0.2),
            &PoseAccuracy {
                horizontal_sigma_m: 0.02,
                vertical_sigma_m: 0.03,
                attitude_sigma_deg: 0.03,
                gnss_fix_type: 6,
            },
        )
        .expect("valid pose");
        let dets: Vec<Detection> = (0..DETECTIONS)
            .map(|i| {
                Detection::from_domain(
                    &Vector2::new(400.0 + 311.0 * i as f64, 1000.0 + (f % 97) as f64),
                    0.9,
                    420,
                    0,
                )
                .expect("valid detection")
            })
            .collect();
        let frame_seq = u32::try_from(f).expect("fits");
        let kf = Keyframe::new(frame_seq, 1_000_000 + 200_000 * f as u64, Some(pose), &dets)
            .expect("≤ 32 detections");
        out.push(
            envelope::encode(&Packet::Keyframe(kf), &mut buf)
                .expect("encodes")
                .to_vec(),
        );
    }
    out
}

struct ServiceRow {
    wall_s: f64,
    frames: u64,
    committed: u64,
    commits: u64,
}

async fn service_run(encoded: &[Vec<u8>], db: &Path, durability: Durability) -> ServiceRow {
    let ground = CarrierConfig::signed(255, 190, SigningKey(KEY), 0);
    let mut config = ServiceConfig::new(ground, db.to_path_buf());
    config.durability = durability;
    // Acknowledge every 10 ms (default 200 ms) so the sender's window, not the ack pacing, is the limit.
    config.receiver.ack_interval_us = 10_000;
    config.feedback_tick = Duration::from_millis(5);
    let (ground_end, air) = MemoryLink::pair();
    let (stop_tx, stop_rx) = tokio::sync::oneshot::channel::<()>();
    let service = tokio::spawn(run(config, ground_end, None, None, async {
        let _ = stop_rx.await;
    }));

    let mut sender: Box<Sender<512>> = Box::new(Sender::new(
        EPOCH,
        SenderConfig {
            rto_us: 500_000,
            ..SenderConfig::default()
        },
    ));
    let mut carrier = Carrier::new(CarrierConfig::signed(
        SYSTEM_ID,
        COMPONENT_ID,
        SigningKey(KEY),
        0,
    ));
    let mut buf = vec![0u8; 65_536];
    let mut next = 0;
    let t0 = Instant::now();
    loop {
        while next < encoded.len() && sender.in_flight() < IN_FLIGHT {
            sender.push(&encoded[next]).expect("fits");
            next += 1;
        }
        let now_us = t0.elapsed().as_micros() as u64;
        let mut sent = 0;
        while let Some(d) = sender.poll_transmit(now_us) {
            let frame = carrier.encode_tunnel(&d).expect("encodes");
            air.send(&frame).await.expect("ground alive");
            sent += 1;
        }
        let mut wait = if sent == 0 {
            Duration::from_millis(1)
        } else {
            Duration::ZERO
        };
        while let Ok(Ok(n)) = tokio::time::timeout(wait, air.recv(&mut buf)).await {
            carrier.push_bytes(&buf[..n]);
            while let Some(m) = carrier.next_message() {
                if let Some(d) = m.sagscope_datagram() {
                    let _ = sender.handle_feedback(d, t0.elapsed().as_micros() as u64);
                }
            }
            wait = Duration::ZERO;
        }
        if next == encoded.len() && sender.is_idle() {
            break;
        }
        assert!(t0.elapsed() < Duration::from_secs(600), "ingest stalled");
    }
    let wall_s = t0.elapsed().as_secs_f64();
    stop_tx.send(()).expect("service alive");
    let report = service.await.expect("joins").expect("service ok");
    ServiceRow {
        wall_s,
        frames: report.ingest.datagrams,
        committed: report.ingest.committed,
        commits: report.ingest.commits,
    }
}

fn rows(encoded: &[Vec<u8>]) -> Vec<IncomingPacket> {
    encoded
        .iter()
        .enumerate()
        .map(|(seq, bytes)| {
            let (_, content) = decode_message(bytes).expect("decodes");
            IncomingPacket {
                stream: StreamKey {
                    system_id: SYSTEM_ID,
                    component_id: COMPONENT_ID,
                    epoch: EPOCH,
                },
                reliable: true,
                seq: u32::try_from(seq).expect("fits"),
                received_unix_ms: 1_700_000_000_000 + seq as i64,
                payload: bytes.clone(),
                content: with_epoch(content, EPOCH),
            }
        })
        .collect()
}

fn raw_inserts(rows: &[IncomingPacket], db: &Path, durability: Durability, batch: usize) -> f64 {
    let mut store = Store::open(db, durability).expect("opens");
    let t0 = Instant::now();
    for chunk in rows.chunks(batch.max(1)) {
        store.commit_batch(chunk).expect("commits");
    }
    t0.elapsed().as_secs_f64()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let n: usize = std::env::args()
        .skip(1)
        .find_map(|a| a.parse().ok())
        .unwrap_or(20_000);
    let encoded = packets(n);
    let n_msgs = encoded.len();
    let mean_len = encoded.iter().map(Vec::len).sum::<usize>() as f64 / n_msgs as f64;
    let rows = rows(&encoded);
    let dir = tempfile::tempdir().expect("temp dir");
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .expect("runtime");

    println!(
        "{n_msgs} messages (1 session header + {n} keyframes with pose and {DETECTIONS} detections, mean packet {mean_len:.0} B), SQLite WAL in a fresh file on the temp dir's disk, median of {RUNS} runs"
    );
    println!(
        "| path | synchronous | frames | commits | mean batch | wall s | packets/s | service ÷ raw |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut k = 0;
    for durability in [Durability::Full, Durability::Normal] {
        let label = match durability {
            Durability::Full => "FULL",
            Durability::Normal => "NORMAL",
        };
        let mut svc_s = Vec::new();
        let mut raw_s = Vec::new();
        let mut last = None;
        for _ in 0..RUNS {
            k += 1;
            let svc = runtime.block_on(service_run(
                &encoded,
                &dir.path().join(format!("service-{k}.db")),
                durability,
            ));
            assert_eq!(svc.committed, n_msgs as u64, "every message committed once");
            let batch = (svc.committed as f64 / svc.commits.max(1) as f64).round() as usize;
            raw_s.push(raw_inserts(
                &rows,
                &dir.path().join(format!("raw-{k}.db")),
                durability,
                batch,
            ));
            svc_s.push(svc.wall_s);
            last = Some((svc, batch));
        }
        let (svc, batch) = last.expect("ran");
        let (svc_s, raw_s) = (median(svc_s), median(raw_s));
        let svc_rate = n_msgs as f64 / svc_s;
        let raw_rate = n_msgs as f64 / raw_s;
        println!(
            "| service (signed frames → ack after commit) | {label} | {} | {} | {batch} | {svc_s:.3} | {svc_rate:.0} | {:.2} |",
            svc.frames,
            svc.commits,
            svc_rate / raw_rate
        );
        println!(
            "| raw inserts, same rows and batch size | {label} | – | {} | {batch} | {raw_s:.3} | {raw_rate:.0} | 1.00 |",
            n_msgs.div_ceil(batch.max(1))
        );
    }
}
