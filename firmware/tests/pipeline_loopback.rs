//! The whole pipeline (`pipeline::run`) against in-process telemetry of an analytic trajectory,
//! a synthetic detector and a test ground receiver (the protocol's `Receiver`) over an
//! in-memory datagram link: every keyframe arrives exactly once, with the pose of the analytic
//! trajectory at its capture time and the detector's centroid, and after each its conductor centreline
//! samples.

use mavlink::dialects::common::{
    ATTITUDE_QUATERNION_DATA, GIMBAL_DEVICE_ATTITUDE_STATUS_DATA, GLOBAL_POSITION_INT_DATA,
    GPS_RAW_INT_DATA, GimbalDeviceFlags, GpsFixType, MavMessage,
};
use nalgebra::{UnitQuaternion, Vector2, Vector3};
use sagscope_firmware::config::OnboardConfig;
use sagscope_firmware::detector::{DetectError, Detector};
use sagscope_firmware::frame::{CapturedFrame, RgbFrame};
use sagscope_firmware::pipeline::{PipelineIo, run};
use sagscope_firmware::segment::{CLASS_CONDUCTOR, CLASS_SPACER, SegmentationOutput};
use sagscope_firmware::source::VecSource;
use sagscope_firmware::telemetry::SharedTelemetry;
use sagscope_firmware::uplink::DatagramLink;
use sagscope_firmware::uplink::link::memory_pair;
use sagscope_protocol::envelope;
use sagscope_protocol::frames::{from_roll_pitch_yaw, quat_to_mavlink, world_from_camera};
use sagscope_protocol::geodesy::{Geodetic, LocalFrame};
use sagscope_protocol::packets::Packet;
use sagscope_protocol::reliability::{Receiver, ReceiverConfig};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const W: u32 = 384;
const H: u32 = 216;
const SPEED_M_S: f64 = 10.0;
const UNDULATION_M: f64 = 10.0;

struct Synthetic;

impl Detector for Synthetic {
    fn detect(&mut self, frame: &RgbFrame) -> Result<SegmentationOutput, DetectError> {
        let (ow, oh) = (frame.width_px / 2, frame.height_px / 2);
        let mut classes = vec![0u8; (ow * oh) as usize];
        let mut prob = vec![0u8; (ow * oh) as usize];
        let mut wire = vec![0u8; (ow * oh) as usize];
        for j in 0..ow {
            classes[(56 * ow + j) as usize] = CLASS_CONDUCTOR;
            wire[(56 * ow + j) as usize] = 230;
        }
        // A 4×4-cell square, cells 98..=101 × 48..=51: centre cell (99.5, 49.5), i.e. input
        // pixel (2·99.5 + 0.5, 2·49.5 + 0.5) = (199.5, 99.5).
        for i in 48..52u32 {
            for j in 98..102u32 {
                classes[(i * ow + j) as usize] = CLASS_SPACER;
                prob[(i * ow + j) as usize] = 240;
            }
        }
        Ok(SegmentationOutput {
            width_px: frame.width_px,
            height_px: frame.height_px,
            stride: 2,
            out_width: ow,
            out_height: oh,
            classes,
            spacer_prob: prob,
            conductor_prob: wire,
            tiles_run: 1,
            tiles_skipped: 0,
        })
    }
    fn model_id(&self) -> u32 {
        0x1234_5678
    }
    fn model_version(&self) -> String {
        "synthetic".into()
    }
}

fn origin() -> Geodetic {
    Geodetic::new(30.0, 114.0, 60.0).unwrap()
}

/// Vehicle ENU position at time t (s): north at constant speed and height.
fn vehicle_enu(t_s: f64) -> Vector3<f64> {
    Vector3::new(0.0, SPEED_M_S * t_s, 0.0)
}

fn gimbal() -> UnitQuaternion<f64> {
    from_roll_pitch_yaw(0.0, -std::f64::consts::FRAC_PI_2, 0.0)
}

fn feed_telemetry(tel: &SharedTelemetry, until_s: f64) {
    let frame = LocalFrame::new(origin());
    let mut t_ms = 0u32;
    while f64::from(t_ms) / 1000.0 <= until_s {
        let t_s = f64::from(t_ms) / 1000.0;
        let g = frame.to_geodetic(&vehicle_enu(t_s));
        let q = quat_to_mavlink(&UnitQuaternion::identity());
        tel.ingest(&MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: t_ms,
            q1: q[0],
            q2: q[1],
            q3: q[2],
            q4: q[3],
            ..Default::default()
        }))
        .unwrap();
        tel.ingest(&MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: t_ms,
            lat: (g.lat_deg * 1e7).round() as i32,
            lon: (g.lon_deg * 1e7).round() as i32,
            alt: ((g.h_m - UNDULATION_M) * 1000.0).round() as i32,
            ..Default::default()
        }))
        .unwrap();
        tel.ingest(&MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(
            GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
                time_boot_ms: t_ms,
                q: quat_to_mavlink(&gimbal()),
                flags: GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
                ..Default::default()
            },
        ))
        .unwrap();
        if t_ms.is_multiple_of(200) {
            tel.ingest(&MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                time_usec: u64::from(t_ms) * 1000,
                fix_type: GpsFixType::GPS_FIX_TYPE_RTK_FIXED,
                lat: (g.lat_deg * 1e7).round() as i32,
                lon: (g.lon_deg * 1e7).round() as i32,
                alt: ((g.h_m - UNDULATION_M) * 1000.0).round() as i32,
                alt_ellipsoid: (g.h_m * 1000.0).round() as i32,
                h_acc: 15,
                v_acc: 25,
                ..Default::default()
            }))
            .unwrap();
        }
        t_ms += 20;
    }
}

#[test]
fn keyframes_arrive_once_with_analytic_poses() {
    let mut config = OnboardConfig::default();
    config.camera.width_px = W;
    config.camera.height_px = H;
    config.camera.f_px = 266.8;
    config.camera.x0_px = 191.5;
    config.camera.y0_px = 107.5;
    // 4.5 m: frames are 1 m apart, so every fifth frame is a keyframe whatever the 1 cm
    // quantization of MAVLink latitudes does to an exact 5 m step.
    config.keyframe.baseline_m = 4.5;
    config.spacers.filter_radius_px = 20.0;
    config.spacers.min_conductor_px = 8;
    config.uplink.drain_timeout_ms = 8000;
    config.uplink.rto_ms = 300;
    config.uplink.session_id = Some(77);
    config.conductors.max_samples = 16;

    let telemetry = SharedTelemetry::new(config.buffer_config());
    feed_telemetry(&telemetry, 12.0);
    // 10 fps for 10 s from t = 1 s; one truncated-size frame in the middle.
    let mut frames = Vec::new();
    for k in 0..100u64 {
        let (w, h) = if k == 37 { (W / 2, H) } else { (W, H) };
        frames.push(CapturedFrame {
            index: k,
            capture_time_us: 1_000_000 + k * 100_000,
            image: RgbFrame::filled(w, h, [90, 120, 160]),
        });
    }
    let spool = tempfile::tempdir().unwrap();
    let (air, mut ground) = memory_pair();
    let stop_ground = Arc::new(AtomicBool::new(false));
    let received: Arc<Mutex<Vec<Packet>>> = Arc::default();
    let ground_thread = {
        let stop = stop_ground.clone();
        let received = received.clone();
        std::thread::spawn(move || {
            let mut rx: Receiver<8> = Receiver::new(ReceiverConfig {
                ack_interval_us: 20_000,
                nack_interval_us: 100_000,
                ..Default::default()
            });
            let start = Instant::now();
            while !stop.load(Ordering::Relaxed) {
                let now = start.elapsed().as_micros() as u64;
                while let Ok(Some(d)) = ground.try_recv() {
                    if let Ok(Some(delivery)) = rx.handle_datagram(&d, now)
                        && delivery.key.reliable
                        && let Ok(p) = envelope::decode(delivery.bytes)
                    {
                        received.lock().unwrap().push(p);
                    }
                }
                while let Some(fb) = rx.poll_feedback(now) {
                    let _ = ground.send(&fb);
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        })
    };
    let io = PipelineIo {
        frames: Box::new(VecSource::new(frames)),
        telemetry,
        detector: Box::new(Synthetic),
        spool_dir: spool.path().to_path_buf(),
    };
    let report = run(&config, io, air, Arc::new(AtomicBool::new(false))).unwrap();
    stop_ground.store(true, Ordering::Relaxed);
    ground_thread.join().unwrap();

    assert_eq!(report.counters.frames, 100);
    assert_eq!(report.counters.frames_wrong_size, 1);
    assert_eq!(report.unacked, 0, "{report:?}");
    // 99 m at 10 m/s, one keyframe per 5 m of frames: 20 keyframes, all posed.
    let kf = report.counters.keyframes;
    assert!((19..=21).contains(&kf), "{kf} keyframes");
    assert_eq!(report.counters.keyframes_posed, kf);

    let packets = received.lock().unwrap();
    let headers: Vec<_> = packets
        .iter()
        .filter_map(|p| match p {
            Packet::SessionHeader(h) => Some(h),
            _ => None,
        })
        .collect();
    assert!(!headers.is_empty());
    assert_eq!(headers[0].session_id, 77);
    assert_eq!(headers[0].model_id, 0x1234_5678);
    let keyframes: Vec<_> = packets
        .iter()
        .filter_map(|p| match p {
            Packet::Keyframe(k) => Some(k),
            _ => None,
        })
        .collect();
    assert_eq!(keyframes.len() as u64, kf, "each keyframe exactly once");
    let first_t_s = 1.0;
    let expected_r = world_from_camera(
        &UnitQuaternion::identity(),
        &gimbal(),
        &UnitQuaternion::identity(),
    );
    for k in &keyframes {
        let pose = k.pose.expect("posed");
        let t_s = k.capture_time_us as f64 * 1e-6;
        // Origin = first good fix = vehicle at the first frame.
        let expected = vehicle_enu(t_s) - vehicle_enu(first_t_s);
        let err = (pose.camera_centre_enu_m() - expected).norm();
        assert!(err < 0.02, "frame {}: centre error {err} m", k.frame_seq);
        let r = pose.world_from_camera().unwrap();
        assert!(r.angle_to(&expected_r).to_degrees() < 0.01);
        assert_eq!(pose.gnss_fix_type, 6);
        assert_eq!(pose.horizontal_sigma_mm, 15);
        assert_eq!(k.detections.len(), 1);
        let c = k.detections[0].centroid_px();
        assert!((c - Vector2::new(199.5, 99.5)).norm() < 0.1, "{c:?}");
        assert!(k.detections[0].has_conductor_support());
    }
    // The painted conductor (cell row 56, i.e. input row 2 · 56 + 0.5) crosses the 24 scanned columns
    // (cells 4, 12, …, 188); 16 of them go with each keyframe.
    let curves: Vec<_> = packets
        .iter()
        .filter_map(|p| match p {
            Packet::Conductors(c) => Some(c),
            _ => None,
        })
        .collect();
    assert_eq!(curves.len() as u64, kf, "one sample packet per keyframe");
    assert_eq!(report.counters.curve_samples, 16 * kf);
    for (c, k) in curves.iter().zip(&keyframes) {
        assert_eq!(c.frame_seq, k.frame_seq);
        assert_eq!(c.samples.len(), 16);
        for s in &c.samples {
            assert!(s.is_column());
            let p = s.position_px();
            assert!((p.y - 112.5).abs() < 0.07, "{p:?}");
            assert!((p.x - 8.5).rem_euclid(16.0) < 1e-9, "{p:?}");
            assert!((s.weight() - 179.0 / 255.0).abs() < 1.0 / 32.0);
        }
    }
}
