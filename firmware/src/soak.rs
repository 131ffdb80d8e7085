//! The endurance harness: the real onboard pipeline ([`crate::pipeline::run`]) in real time for
//! a long while, fed by in-process autopilot telemetry and synthetic frames, with a ground
//! receiver behind a link that drops out and comes back, while the process's resident memory
//! is sampled. The `soak` example runs it for 30 minutes; a short test runs the same loop and
//! checks that queues and the spool stay bounded.
//!
//! ```text
//! telemetry thread ── MAVLink messages at 50 Hz (vehicle flying north; every 97th
//!                     attitude has NaN fields) ──> SharedTelemetry
//! frame thread ────── synthetic conductor frames every `frame_interval` (every
//!                     `fault_every_frames`-th one truncated, the next one the wrong size)
//!                     ──> ChannelSource ──> pipeline::run (detector, spool, signed-less
//!                     in-memory uplink)
//! ground thread ───── protocol Receiver over a MemoryLink cut for `outage_length` every
//!                     `outage_every`: counts keyframes (each once) and Status packets
//! caller thread ───── samples VmRSS / VmHWM every `sample_interval`
//! ```

use crate::config::OnboardConfig;
use crate::detector::Detector;
use crate::frame::{CapturedFrame, RgbFrame};
use crate::memory::resident_memory;
use crate::pipeline::{Counters, PipelineIo, RunError, RunReport, run_with_counters};
use crate::segment::synth::{SynthBundle, synthetic_frame};
use crate::source::ChannelSource;
use crate::telemetry::SharedTelemetry;
use crate::uplink::DatagramLink;
use crate::uplink::link::{MemoryLink, memory_pair};
use mavlink::dialects::common::{
    ATTITUDE_QUATERNION_DATA, GIMBAL_DEVICE_ATTITUDE_STATUS_DATA, GLOBAL_POSITION_INT_DATA,
    GPS_RAW_INT_DATA, GimbalDeviceFlags, GpsFixType, MavMessage,
};
use nalgebra::{UnitQuaternion, Vector3};
use sagscope_protocol::envelope;
use sagscope_protocol::frames::{from_roll_pitch_yaw, quat_to_mavlink};
use sagscope_protocol::geodesy::{Geodetic, LocalFrame};
use sagscope_protocol::packets::Packet;
use sagscope_protocol::reliability::{Receiver, ReceiverConfig};
use std::collections::BTreeSet;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::sync_channel;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the soak does.
#[derive(Clone, Debug, PartialEq)]
pub struct SoakConfig {
    /// How long frames are produced.
    pub duration: Duration,
    /// Time between frames.
    pub frame_interval: Duration,
    /// Frame width, pixels (the camera model is scaled to it).
    pub frame_width_px: u32,
    /// Frame height, pixels.
    pub frame_height_px: u32,
    /// Time between memory samples.
    pub sample_interval: Duration,
    /// The ground link is cut this often (zero: never).
    pub outage_every: Duration,
    /// … for this long.
    pub outage_length: Duration,
    /// Every this many frames one truncated and one wrong-size frame (0: none).
    pub fault_every_frames: u64,
    /// Seed of the synthetic frames.
    pub seed: u64,
}

impl Default for SoakConfig {
    fn default() -> Self {
        Self {
            duration: Duration::from_secs(30 * 60),
            frame_interval: Duration::from_millis(1500),
            frame_width_px: 1280,
            frame_height_px: 720,
            sample_interval: Duration::from_secs(30),
            outage_every: Duration::from_secs(300),
            outage_length: Duration::from_secs(60),
            fault_every_frames: 50,
            seed: 1,
        }
    }
}

/// One memory sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct MemorySample {
    /// Seconds since the start.
    pub t_s: f64,
    /// Resident set, KiB.
    pub rss_kib: u64,
    /// Peak resident set so far, KiB.
    pub hwm_kib: u64,
    /// Distinct keyframes the ground has received so far.
    pub delivered: u64,
    /// Unacknowledged messages in the onboard spool.
    pub spool_depth: u64,
    /// Messages held by the reliability sender.
    pub in_flight: u64,
    /// Spooled messages waiting for room in the sender.
    pub waiting: u64,
    /// Telemetry samples held in the buffer's rings.
    pub telemetry_held: u64,
    /// The ground link was cut at this sample.
    pub outage: bool,
}

/// What the soak measured.
#[derive(Clone, Debug)]
pub struct SoakReport {
    /// Memory samples, in time order (the first at t = 0 after the pipeline started, the last
    /// after the pipeline stopped and dropped its model).
    pub samples: Vec<MemorySample>,
    /// The pipeline's own report.
    pub run: RunReport,
    /// Distinct keyframes the ground received.
    pub delivered: u64,
    /// Keyframes the ground received more than once (delivery is exactly-once: should be 0).
    pub duplicates: u64,
    /// Status packets the ground received.
    pub status_packets: u64,
    /// Largest spool depth any Status packet reported.
    pub max_status_spool_depth: u32,
    /// Largest spool depth sampled onboard (every `sample_interval` and at the end).
    pub max_spool_depth: u64,
    /// Largest number of messages the sender held at a sample.
    pub max_in_flight: u64,
    /// Most messages found queued between the main loop and the uplink thread at once.
    pub uplink_queue_max: u64,
    /// Frames offered to the pipeline (good and faulty).
    pub frames_offered: u64,
    /// Ground link outages.
    pub outages: u64,
}

impl SoakReport {
    /// The samples taken while the pipeline ran (all but the final one).
    pub fn running_samples(&self) -> &[MemorySample] {
        &self.samples[..self.samples.len().saturating_sub(1)]
    }

    /// Least-squares slope of the resident set over the running samples at or after `from_s`,
    /// KiB per minute (`None` with fewer than two such samples).
    pub fn rss_slope_kib_per_min(&self, from_s: f64) -> Option<f64> {
        let pts: Vec<(f64, f64)> = self
            .running_samples()
            .iter()
            .filter(|s| s.t_s >= from_s)
            .map(|s| (s.t_s / 60.0, s.rss_kib as f64))
            .collect();
        if pts.len() < 2 {
            return None;
        }
        let n = pts.len() as f64;
        let mx = pts.iter().map(|p| p.0).sum::<f64>() / n;
        let my = pts.iter().map(|p| p.1).sum::<f64>() / n;
        let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
        let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
        (sxx > 0.0).then(|| sxy / sxx)
    }
}

/// Why the soak could not run.
#[derive(Debug, thiserror::Error)]
pub enum SoakError {
    /// The pipeline refused to start.
    #[error(transparent)]
    Run(#[from] RunError),
    /// A harness thread could not be started or panicked.
    #[error("soak harness thread: {0}")]
    Thread(String),
}

/// The onboard configuration the soak uses: `base` with the camera scaled to the frame size,
/// a keyframe baseline the simulated flight passes on every frame, and a short drain.
pub fn soak_onboard_config(base: &OnboardConfig, soak: &SoakConfig) -> OnboardConfig {
    let mut c = base.clone();
    let scale = f64::from(soak.frame_width_px) / f64::from(c.camera.width_px.max(1));
    c.camera.width_px = soak.frame_width_px;
    c.camera.height_px = soak.frame_height_px;
    c.camera.f_px *= scale;
    c.camera.x0_px = (f64::from(soak.frame_width_px) - 1.0) / 2.0;
    c.camera.y0_px = (f64::from(soak.frame_height_px) - 1.0) / 2.0;
    c.uplink.drain_timeout_ms = c.uplink.drain_timeout_ms.max(10_000);
    c
}

/// Ground speed of the simulated flight: 1.2 keyframe baselines per frame interval.
fn speed_m_s(config: &OnboardConfig, soak: &SoakConfig) -> f64 {
    1.2 * config.keyframe.baseline_m / soak.frame_interval.as_secs_f64().max(1e-3)
}

fn origin() -> Geodetic {
    Geodetic {
        lat_deg: 30.0,
        lon_deg: 114.0,
        h_m: 60.0,
    }
}

/// Autopilot boot time at the harness's start, ms (frames and telemetry share the clock).
const BOOT_OFFSET_MS: u64 = 1_000;

fn boot_time_us(start: Instant) -> u64 {
    BOOT_OFFSET_MS * 1000 + start.elapsed().as_micros() as u64
}

/// Runs the soak; `on_sample` sees every memory sample as it is taken.
pub fn run_soak(
    soak: &SoakConfig,
    base: &OnboardConfig,
    detector: Box<dyn Detector>,
    spool_dir: &Path,
    mut on_sample: impl FnMut(&MemorySample),
) -> Result<SoakReport, SoakError> {
    let config = soak_onboard_config(base, soak);
    let speed = speed_m_s(&config, soak);
    let start = Instant::now();
    let stop = Arc::new(AtomicBool::new(false));
    let telemetry = SharedTelemetry::new(config.buffer_config());
    let spawn_err = |e: std::io::Error| SoakError::Thread(e.to_string());

    let tel_thread = {
        let (tel, stop) = (telemetry.clone(), stop.clone());
        std::thread::Builder::new()
            .name("soak-telemetry".into())
            .spawn(move || feed_telemetry(&tel, start, speed, &stop))
            .map_err(spawn_err)?
    };

    let (air, ground) = memory_pair();
    let ground_state = Arc::new(Mutex::new(GroundState::default()));
    let ground_stop = Arc::new(AtomicBool::new(false));
    let ground_thread = {
        let (state, stop) = (ground_state.clone(), ground_stop.clone());
        let outage = (soak.outage_every, soak.outage_length, soak.duration);
        std::thread::Builder::new()
            .name("soak-ground".into())
            .spawn(move || ground_loop(ground, start, outage, &state, &stop))
            .map_err(spawn_err)?
    };

    let (frame_tx, frame_rx) = sync_channel::<CapturedFrame>(1);
    let frame_thread = {
        let soak = soak.clone();
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("soak-frames".into())
            .spawn(move || feed_frames(&soak, start, &frame_tx, &stop))
            .map_err(spawn_err)?
    };

    let counters = Arc::new(Counters::default());
    let pipeline = {
        let counters = counters.clone();
        let io = PipelineIo {
            frames: Box::new(ChannelSource::new(frame_rx)),
            telemetry: telemetry.clone(),
            detector,
            spool_dir: spool_dir.to_path_buf(),
        };
        let config = config.clone();
        std::thread::Builder::new()
            .name("soak-pipeline".into())
            .spawn(move || {
                run_with_counters(&config, io, air, Arc::new(AtomicBool::new(false)), counters)
            })
            .map_err(spawn_err)?
    };

    let mut samples = Vec::new();
    let mut next_sample = Duration::ZERO;
    while start.elapsed() < soak.duration && !pipeline.is_finished() {
        if start.elapsed() >= next_sample {
            let s = sample(start, &ground_state, &counters, &telemetry);
            on_sample(&s);
            samples.push(s);
            next_sample += soak.sample_interval.max(Duration::from_millis(100));
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    // Frames stop; the pipeline drains to the (reconnected) ground and returns.
    stop.store(true, Ordering::Relaxed);
    let frames_offered = frame_thread
        .join()
        .map_err(|_| SoakError::Thread("frame thread panicked".into()))?;
    let report = pipeline
        .join()
        .map_err(|_| SoakError::Thread("pipeline thread panicked".into()))??;
    let last = sample(start, &ground_state, &counters, &telemetry);
    on_sample(&last);
    samples.push(last);
    ground_stop.store(true, Ordering::Relaxed);
    let _ = ground_thread.join();
    let _ = tel_thread.join();
    let g = ground_state.lock().unwrap_or_else(|e| e.into_inner());
    let max_spool_depth = samples.iter().map(|s| s.spool_depth).max().unwrap_or(0);
    let max_in_flight = samples.iter().map(|s| s.in_flight).max().unwrap_or(0);
    let uplink_queue_max = report.counters.uplink_queue_max;
    Ok(SoakReport {
        samples,
        run: report,
        delivered: g.keyframes.len() as u64,
        duplicates: g.duplicates,
        status_packets: g.status_packets,
        max_status_spool_depth: g.max_spool_depth,
        max_spool_depth,
        max_in_flight,
        uplink_queue_max,
        frames_offered,
        outages: g.outages,
    })
}

fn sample(
    start: Instant,
    ground: &Mutex<GroundState>,
    counters: &Counters,
    telemetry: &SharedTelemetry,
) -> MemorySample {
    let mem = resident_memory().unwrap_or_default();
    let c = counters.snapshot();
    let telemetry_held = telemetry.with_buffer(|b| b.held()) as u64;
    let g = ground.lock().unwrap_or_else(|e| e.into_inner());
    MemorySample {
        t_s: start.elapsed().as_secs_f64(),
        rss_kib: mem.rss_kib,
        hwm_kib: mem.hwm_kib,
        delivered: g.keyframes.len() as u64,
        spool_depth: c.spool_depth,
        in_flight: c.uplink_in_flight,
        waiting: c.uplink_waiting,
        telemetry_held,
        outage: g.outage,
    }
}

#[derive(Debug, Default)]
struct GroundState {
    keyframes: BTreeSet<u32>,
    duplicates: u64,
    status_packets: u64,
    max_spool_depth: u32,
    outage: bool,
    outages: u64,
}

fn ground_loop(
    mut link: MemoryLink,
    start: Instant,
    (every, length, duration): (Duration, Duration, Duration),
    state: &Mutex<GroundState>,
    stop: &AtomicBool,
) {
    let mut rx: Receiver<8> = Receiver::new(ReceiverConfig {
        ack_interval_us: 20_000,
        nack_interval_us: 100_000,
        ..Default::default()
    });
    while !stop.load(Ordering::Relaxed) {
        let elapsed = start.elapsed();
        // Outages only while frames flow, so the final drain always reaches the ground.
        let cut = !every.is_zero()
            && elapsed < duration
            && elapsed >= every
            && (elapsed.as_micros() % every.as_micros()) < length.as_micros();
        {
            let mut s = state.lock().unwrap_or_else(|e| e.into_inner());
            if cut != s.outage {
                link.set_connected(!cut);
                s.outage = cut;
                s.outages += u64::from(cut);
            }
        }
        let now = elapsed.as_micros() as u64;
        while let Ok(Some(d)) = link.try_recv() {
            let Ok(Some(delivery)) = rx.handle_datagram(&d, now) else {
                continue;
            };
            let Ok(packet) = envelope::decode(delivery.bytes) else {
                continue;
            };
            let mut s = state.lock().unwrap_or_else(|e| e.into_inner());
            match packet {
                Packet::Keyframe(k)
                    if delivery.key.reliable && !s.keyframes.insert(k.frame_seq) =>
                {
                    s.duplicates += 1;
                }
                Packet::Status(st) => {
                    s.status_packets += 1;
                    s.max_spool_depth = s.max_spool_depth.max(st.spool_depth);
                }
                _ => {}
            }
        }
        while let Some(fb) = rx.poll_feedback(now) {
            let _ = link.send(&fb);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// MAVLink telemetry of a vehicle flying north at `speed_m_s`, camera looking down, at 50 Hz
/// of boot time; every 97th attitude message carries NaN fields (counted and skipped).
fn feed_telemetry(tel: &SharedTelemetry, start: Instant, speed_m_s: f64, stop: &AtomicBool) {
    let frame = LocalFrame::new(origin());
    let gimbal = quat_to_mavlink(&from_roll_pitch_yaw(0.0, -std::f64::consts::FRAC_PI_2, 0.0));
    let level = quat_to_mavlink(&UnitQuaternion::identity());
    let mut k = 0u64;
    while !stop.load(Ordering::Relaxed) {
        let t_us = boot_time_us(start);
        let t_ms = (t_us / 1000) as u32;
        let t_s = (t_us - BOOT_OFFSET_MS * 1000) as f64 * 1e-6;
        let g = frame.to_geodetic(&Vector3::new(0.0, speed_m_s * t_s, 0.0));
        let q = if k % 97 == 96 { [f32::NAN; 4] } else { level };
        let msgs = [
            MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                time_boot_ms: t_ms,
                q1: q[0],
                q2: q[1],
                q3: q[2],
                q4: q[3],
                ..Default::default()
            }),
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: t_ms,
                lat: (g.lat_deg * 1e7).round() as i32,
                lon: (g.lon_deg * 1e7).round() as i32,
                alt: (g.h_m * 1000.0).round() as i32,
                ..Default::default()
            }),
            MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
                time_boot_ms: t_ms,
                q: gimbal,
                flags: GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
                ..Default::default()
            }),
        ];
        for m in &msgs {
            // Refusals (the NaN attitude) are counted by SharedTelemetry.
            let _ = tel.ingest(m);
        }
        if k.is_multiple_of(10) {
            let _ = tel.ingest(&MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                time_usec: t_us,
                fix_type: GpsFixType::GPS_FIX_TYPE_RTK_FIXED,
                lat: (g.lat_deg * 1e7).round() as i32,
                lon: (g.lon_deg * 1e7).round() as i32,
                alt: (g.h_m * 1000.0).round() as i32,
                alt_ellipsoid: (g.h_m * 1000.0).round() as i32,
                h_acc: 15,
                v_acc: 25,
                ..Default::default()
            }));
        }
        k += 1;
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// A few synthetic conductor frames of the soak size, cycled (each one sent is a fresh copy,
/// as a camera's buffer would be).
fn frame_variants(soak: &SoakConfig) -> Vec<RgbFrame> {
    let (w, h) = (soak.frame_width_px, soak.frame_height_px);
    (0..4u64)
        .map(|v| {
            let hf = f64::from(h);
            let bundles = [
                SynthBundle {
                    y0_px: hf * (0.3 + 0.02 * v as f64),
                    slope: 0.04,
                    n_sub: 4,
                    spacing_px: (hf / 100.0).max(3.0),
                },
                SynthBundle {
                    y0_px: hf * (0.55 + 0.02 * v as f64),
                    slope: 0.04,
                    n_sub: 4,
                    spacing_px: (hf / 100.0).max(3.0),
                },
            ];
            synthetic_frame(w, h, &bundles, soak.seed.wrapping_add(v))
        })
        .collect()
}

/// Sends frames at `frame_interval` until `stop`; returns how many were sent.
fn feed_frames(
    soak: &SoakConfig,
    start: Instant,
    tx: &std::sync::mpsc::SyncSender<CapturedFrame>,
    stop: &AtomicBool,
) -> u64 {
    let variants = frame_variants(soak);
    let mut index = 0u64;
    let mut next = Duration::ZERO;
    while !stop.load(Ordering::Relaxed) && start.elapsed() < soak.duration {
        if start.elapsed() < next {
            std::thread::sleep(Duration::from_millis(10));
            continue;
        }
        next += soak.frame_interval;
        let mut image = variants[(index % variants.len() as u64) as usize].clone();
        let fault = soak.fault_every_frames;
        if fault > 0 && index % fault == fault - 1 {
            // Truncated: the buffer ends early.
            image.data.truncate(image.data.len() / 2);
        } else if fault > 0 && index.is_multiple_of(fault) && index > 0 {
            image = RgbFrame::filled(soak.frame_width_px / 2, soak.frame_height_px, [9, 9, 9]);
        }
        let frame = CapturedFrame {
            index,
            capture_time_us: boot_time_us(start),
            image,
        };
        // A full queue blocks here: frames wait for the pipeline, as a camera would drop them.
        if tx.send(frame).is_err() {
            break;
        }
        index += 1;
    }
    index
}
