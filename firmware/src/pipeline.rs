//! `run`: the onboard pipeline, wired from its parts.
//!
//! ```text
//! frame source ──(bounded queue)──┐
//! telemetry (SharedTelemetry) ────┤ main loop: pose at capture time (bounded wait) → keyframe
//!                                 │ selection → detector → spacer extraction → Keyframe packet
//!                                 └──(bounded queue)──> uplink thread: spool → reliability →
//!                                                       signed TUNNEL link; Status at 1 Hz,
//!                                                       SessionHeader periodically
//! ```
//!
//! Bad input never stops the loop: every refusal is a counter in [`Counters`] (and a log line
//! at debug or warn level). The loop ends when the source ends (then the uplink drains for at
//! most `drain_timeout_ms`) or when `shutdown` is set.

use crate::conductors::{CurveSample as CurveSampleFound, ScanAxis, centreline_samples};
use crate::config::OnboardConfig;
use crate::detector::Detector;
use crate::frame::{CapturedFrame, RgbFrame};
use crate::keyframe::{Decision, KeyframeSelector};
use crate::segment::SegmentationOutput;
use crate::session::{SessionFile, SessionState, new_session_id};
use crate::source::{FrameSource, SourceError};
use crate::spacers::{SpacerDetection, SpacerExtractor};
use crate::telemetry::pose::{autopilot_time_us, camera_pose_at, vehicle_geodetic_at};
use crate::telemetry::{CameraPose, PoseUnavailable, SharedTelemetry};
use crate::ties::{TiePose, TieTracker};
use crate::uplink::{DatagramLink, SpoolError, SpoolStats, Uplink, UplinkStats};
use nalgebra::Vector2;
use sagscope_protocol::geodesy::{Geodetic, LocalFrame};
use sagscope_protocol::packets::{
    ConductorSamples, CurveSample, DETECTION_FLAG_BORDER, DETECTION_FLAG_CONDUCTOR_SUPPORT,
    DETECTION_FLAG_FRAME_CUT, Detection, Keyframe, MAX_DETECTIONS, Packet, Pose,
    STATUS_FLAG_SPOOLING, STATUS_FLAG_TELEMETRY_OK, SessionHeader, Status, TiePoint, TiePoints,
};
use sagscope_protocol::quantize::wire_string;
use sagscope_protocol::reliability::SenderStats;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TryRecvError, sync_channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// What the pipeline reads from and where it keeps its state.
pub struct PipelineIo {
    /// Frames.
    pub frames: Box<dyn FrameSource>,
    /// Telemetry, fed by a reader thread or in process.
    pub telemetry: SharedTelemetry,
    /// The segmenter (or a test double).
    pub detector: Box<dyn Detector>,
    /// Spool directory (journal, epoch, session).
    pub spool_dir: PathBuf,
}

/// Pipeline counters (shared with the uplink thread for Status packets).
#[derive(Debug, Default)]
pub struct Counters {
    /// Frames received from the source.
    pub frames: AtomicU64,
    /// Frames the source could not produce (corrupt, truncated, unreadable).
    pub frames_bad: AtomicU64,
    /// Frames whose size differs from the camera model's.
    pub frames_wrong_size: AtomicU64,
    /// Frames without a pose, by reason: telemetry did not arrive in time.
    pub poseless_timeout: AtomicU64,
    /// … no samples before the capture time.
    pub poseless_no_samples: AtomicU64,
    /// … telemetry gap around the capture time.
    pub poseless_gap: AtomicU64,
    /// … GNSS fix too poor or too old.
    pub poseless_fix: AtomicU64,
    /// … other (before boot, out-of-range pose, no origin).
    pub poseless_other: AtomicU64,
    /// Frames not taken: too close to the last keyframe.
    pub skipped_baseline: AtomicU64,
    /// Pose-less frames not taken (throttled).
    pub skipped_poseless: AtomicU64,
    /// Keyframes processed and queued.
    pub keyframes: AtomicU64,
    /// Keyframes with a pose.
    pub keyframes_posed: AtomicU64,
    /// Detector failures.
    pub detect_errors: AtomicU64,
    /// Segmentations with an inconsistent grid.
    pub extract_errors: AtomicU64,
    /// Detections sent.
    pub detections: AtomicU64,
    /// Detections over the per-keyframe limit (lowest scores), not sent.
    pub detections_over_limit: AtomicU64,
    /// Spacer candidates removed by the conductor-support filter.
    pub detections_unsupported: AtomicU64,
    /// Kept spacers whose centre the frame's point symmetry refined (the rest keep the mask centroid).
    pub detections_refined: AtomicU64,
    /// Detections flagged in the border.
    pub detections_border: AtomicU64,
    /// Detections flagged as cut by the frame.
    pub detections_frame_cut: AtomicU64,
    /// Conductor centreline samples sent (`[conductors] max_samples`).
    pub curve_samples: AtomicU64,
    /// Tie-point observations sent (`[ties]`), tracks started, and nanoseconds spent tracking.
    pub tie_points: AtomicU64,
    pub tie_tracks_started: AtomicU64,
    pub ties_ns: AtomicU64,
    /// Tiles the segmenter ran / skipped.
    pub tiles_run: AtomicU64,
    /// Tiles skipped for lack of conductor evidence.
    pub tiles_skipped: AtomicU64,
    /// Nanoseconds spent in the detector.
    pub detect_ns: AtomicU64,
    /// Nanoseconds spent processing keyframes (detector + extraction + packets).
    pub keyframe_ns: AtomicU64,
    /// Gauge: unacknowledged messages in the spool (set by the uplink thread every loop).
    pub spool_depth: AtomicU64,
    /// Gauge: messages held by the reliability sender.
    pub uplink_in_flight: AtomicU64,
    /// Gauge: spooled messages waiting for room in the sender.
    pub uplink_waiting: AtomicU64,
    /// Gauge: frames and messages queued between the threads (frame queue + uplink queue
    /// are bounded channels; this is the uplink queue's high-water mark).
    pub uplink_queue_max: AtomicU64,
}

fn add(c: &AtomicU64, n: u64) {
    c.fetch_add(n, Ordering::Relaxed);
}

fn get(c: &AtomicU64) -> u64 {
    c.load(Ordering::Relaxed)
}

/// What `run` returns at the end.
#[derive(Clone, Debug)]
pub struct RunReport {
    /// Session id used.
    pub session_id: u32,
    /// Reliability epoch of this run.
    pub epoch: u16,
    /// Origin used (if one was established).
    pub origin: Option<Geodetic>,
    /// Frames / keyframes / refusals.
    pub counters: CountersSnapshot,
    /// Uplink counters.
    pub uplink: UplinkStats,
    /// Sender counters.
    pub sender: SenderStats,
    /// Spool counters.
    pub spool: SpoolStats,
    /// Unacknowledged messages left (in the spool for the next start).
    pub unacked: usize,
    /// Telemetry counters.
    pub telemetry: crate::telemetry::TelemetryCounters,
    /// Telemetry buffer counters.
    pub telemetry_buffer: crate::telemetry::TelemetryStats,
}

/// Plain copy of [`Counters`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[allow(missing_docs)]
pub struct CountersSnapshot {
    pub frames: u64,
    pub frames_bad: u64,
    pub frames_wrong_size: u64,
    pub poseless_timeout: u64,
    pub poseless_no_samples: u64,
    pub poseless_gap: u64,
    pub poseless_fix: u64,
    pub poseless_other: u64,
    pub skipped_baseline: u64,
    pub skipped_poseless: u64,
    pub keyframes: u64,
    pub keyframes_posed: u64,
    pub detect_errors: u64,
    pub extract_errors: u64,
    pub detections: u64,
    pub detections_over_limit: u64,
    pub detections_unsupported: u64,
    pub detections_refined: u64,
    pub detections_border: u64,
    pub detections_frame_cut: u64,
    pub curve_samples: u64,
    pub tie_points: u64,
    pub tie_tracks_started: u64,
    pub ties_ns: u64,
    pub tiles_run: u64,
    pub tiles_skipped: u64,
    pub detect_ns: u64,
    pub keyframe_ns: u64,
    pub spool_depth: u64,
    pub uplink_in_flight: u64,
    pub uplink_waiting: u64,
    pub uplink_queue_max: u64,
}

impl Counters {
    /// A copy.
    pub fn snapshot(&self) -> CountersSnapshot {
        CountersSnapshot {
            frames: get(&self.frames),
            frames_bad: get(&self.frames_bad),
            frames_wrong_size: get(&self.frames_wrong_size),
            poseless_timeout: get(&self.poseless_timeout),
            poseless_no_samples: get(&self.poseless_no_samples),
            poseless_gap: get(&self.poseless_gap),
            poseless_fix: get(&self.poseless_fix),
            poseless_other: get(&self.poseless_other),
            skipped_baseline: get(&self.skipped_baseline),
            skipped_poseless: get(&self.skipped_poseless),
            keyframes: get(&self.keyframes),
            keyframes_posed: get(&self.keyframes_posed),
            detect_errors: get(&self.detect_errors),
            extract_errors: get(&self.extract_errors),
            detections: get(&self.detections),
            detections_over_limit: get(&self.detections_over_limit),
            detections_unsupported: get(&self.detections_unsupported),
            detections_refined: get(&self.detections_refined),
            detections_border: get(&self.detections_border),
            detections_frame_cut: get(&self.detections_frame_cut),
            curve_samples: get(&self.curve_samples),
            tie_points: get(&self.tie_points),
            tie_tracks_started: get(&self.tie_tracks_started),
            ties_ns: get(&self.ties_ns),
            tiles_run: get(&self.tiles_run),
            tiles_skipped: get(&self.tiles_skipped),
            detect_ns: get(&self.detect_ns),
            keyframe_ns: get(&self.keyframe_ns),
            spool_depth: get(&self.spool_depth),
            uplink_in_flight: get(&self.uplink_in_flight),
            uplink_waiting: get(&self.uplink_waiting),
            uplink_queue_max: get(&self.uplink_queue_max),
        }
    }

    fn dropped_frames(&self) -> u64 {
        get(&self.frames_bad)
            + get(&self.frames_wrong_size)
            + get(&self.detect_errors)
            + get(&self.extract_errors)
    }
}

/// Why `run` could not start.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The spool directory is unusable.
    #[error(transparent)]
    Spool(#[from] SpoolError),
    /// A thread could not be started.
    #[error("cannot start a thread: {0}")]
    Thread(std::io::Error),
    /// The configuration is unusable.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
}

enum ToUplink {
    Reliable(Box<Packet>),
    SessionHeader(Box<SessionHeader>),
}

struct UplinkResult {
    stats: UplinkStats,
    sender: SenderStats,
    spool: SpoolStats,
    unacked: usize,
    epoch: u16,
}

/// Run the onboard pipeline until the frame source ends or `shutdown` is set.
pub fn run<L: DatagramLink + 'static>(
    config: &OnboardConfig,
    io: PipelineIo,
    link: L,
    shutdown: Arc<AtomicBool>,
) -> Result<RunReport, RunError> {
    run_with_counters(config, io, link, shutdown, Arc::new(Counters::default()))
}

/// [`run`] with counters the caller can watch while it runs (monitoring, the soak harness).
pub fn run_with_counters<L: DatagramLink + 'static>(
    config: &OnboardConfig,
    io: PipelineIo,
    link: L,
    shutdown: Arc<AtomicBool>,
    counters: Arc<Counters>,
) -> Result<RunReport, RunError> {
    config.validate()?;
    let uplink = Uplink::open(link, &io.spool_dir, config.uplink_config())?;
    let epoch = uplink.epoch();

    // Session: configured id, else the persisted one, else new.
    let session_file = SessionFile::new(&io.spool_dir);
    let stored = session_file.load();
    let mut session = match (config.uplink.session_id, stored) {
        (Some(id), Some(s)) if s.session_id == id => s,
        (Some(id), _) => SessionState {
            session_id: id,
            origin: None,
            next_frame_seq: 0,
        },
        (None, Some(s)) => s,
        (None, None) => SessionState {
            session_id: new_session_id(),
            origin: None,
            next_frame_seq: 0,
        },
    };
    if let Some(o) = config.origin() {
        if session.origin.is_some_and(|s| s != o) {
            tracing::warn!(
                "configured origin differs from the stored session's; using the configured one"
            );
        }
        session.origin = Some(o);
    }
    let frame_seq_base = session.next_frame_seq;
    tracing::info!(
        session_id = session.session_id,
        epoch,
        frame_seq_base,
        "onboard pipeline starting"
    );

    // Uplink thread.
    let (up_tx, up_rx) = sync_channel::<ToUplink>(64);
    let telemetry = io.telemetry.clone();
    let model_id = io.detector.model_id();
    let status_counters = counters.clone();
    let uplink_shutdown = shutdown.clone();
    let uplink_cfg = config.uplink.clone();
    let uplink_handle = std::thread::Builder::new()
        .name("uplink".into())
        .spawn(move || {
            uplink_loop(
                uplink,
                up_rx,
                &uplink_cfg,
                &telemetry,
                &status_counters,
                model_id,
                &uplink_shutdown,
            )
        })
        .map_err(RunError::Thread)?;

    // Frame source thread.
    let (frame_tx, frame_rx) = sync_channel::<Result<CapturedFrame, SourceError>>(2);
    let mut source = io.frames;
    let source_shutdown = shutdown.clone();
    tracing::info!(source = source.describe(), "frame source");
    std::thread::Builder::new()
        .name("frames".into())
        .spawn(move || {
            while !source_shutdown.load(Ordering::Relaxed) {
                match source.next_frame() {
                    Some(item) => {
                        if frame_tx.send(item).is_err() {
                            break;
                        }
                    }
                    None => break,
                }
            }
        })
        .map_err(RunError::Thread)?;

    let mut state = MainLoop {
        config,
        counters: counters.clone(),
        telemetry: io.telemetry.clone(),
        detector: io.detector,
        extractor: SpacerExtractor::new(config.extract_config()),
        selector: KeyframeSelector::new(config.keyframe_config()),
        local: session.origin.map(LocalFrame::new),
        session,
        session_file,
        frame_seq_base,
        up_tx,
        header_sent: false,
        ties: TieTracker::new(config.tie_config(), config.camera_model()),
    };
    if state.local.is_some() {
        state.send_session_header();
    }
    loop {
        if shutdown.load(Ordering::Relaxed) {
            break;
        }
        match frame_rx.recv_timeout(Duration::from_millis(100)) {
            Ok(Ok(frame)) => state.process(frame),
            Ok(Err(e)) => {
                add(&counters.frames, 1);
                add(&counters.frames_bad, 1);
                tracing::warn!(error = %e, "frame dropped");
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
    }
    let origin = state.session.origin;
    let session_id = state.session.session_id;
    drop(state); // closes the uplink queue: the uplink drains and stops
    drop(frame_rx);
    let up = uplink_handle.join().unwrap_or(UplinkResult {
        stats: UplinkStats::default(),
        sender: SenderStats::default(),
        spool: SpoolStats::default(),
        unacked: 0,
        epoch,
    });
    let report = RunReport {
        session_id,
        epoch: up.epoch,
        origin,
        counters: counters.snapshot(),
        uplink: up.stats,
        sender: up.sender,
        spool: up.spool,
        unacked: up.unacked,
        telemetry: io.telemetry.counters(),
        telemetry_buffer: io.telemetry.with_buffer(|b| b.stats()),
    };
    tracing::info!(?report, "onboard pipeline stopped");
    Ok(report)
}

struct MainLoop<'a> {
    config: &'a OnboardConfig,
    counters: Arc<Counters>,
    telemetry: SharedTelemetry,
    detector: Box<dyn Detector>,
    extractor: SpacerExtractor,
    selector: KeyframeSelector,
    local: Option<LocalFrame>,
    session: SessionState,
    session_file: SessionFile,
    frame_seq_base: u32,
    up_tx: SyncSender<ToUplink>,
    header_sent: bool,
    ties: TieTracker,
}

impl MainLoop<'_> {
    fn deadline(&self) -> Instant {
        let max_wait = self.config.max_wait();
        // Telemetry silent for longer than the wait: do not stall every frame on it.
        let wait = match self.telemetry.silence() {
            Some(s) if s <= max_wait => max_wait,
            _ => max_wait.min(Duration::from_millis(50)),
        };
        Instant::now() + wait
    }

    fn send_session_header(&mut self) {
        let Some(origin) = self.session.origin else {
            return;
        };
        let version = self.detector.model_version();
        let version: String = version.chars().take(24).collect();
        let header = SessionHeader {
            session_id: self.session.session_id,
            system_id: self.config.telemetry.system_id,
            component_id: self.config.telemetry.component_id,
            origin: origin.into(),
            camera: self.config.camera_model().into(),
            boresight_wxyz: SessionHeader::boresight_to_wire(&self.config.boresight()),
            model_id: self.detector.model_id(),
            model_version: wire_string(&version).unwrap_or_default(),
        };
        if self
            .up_tx
            .send(ToUplink::SessionHeader(Box::new(header)))
            .is_ok()
        {
            self.header_sent = true;
        }
        self.persist();
    }

    fn persist(&self) {
        if let Err(e) = self.session_file.store(&self.session) {
            tracing::warn!(error = %e, "cannot store session state");
        }
    }

    fn count_poseless(&self, reason: &PoseUnavailable) {
        let c = &self.counters;
        let counter = match reason {
            PoseUnavailable::Pending { .. } => &c.poseless_timeout,
            PoseUnavailable::NoSamples { .. } => &c.poseless_no_samples,
            PoseUnavailable::Gap { .. } => &c.poseless_gap,
            PoseUnavailable::PoorFix { .. } | PoseUnavailable::StaleFix { .. } => &c.poseless_fix,
            PoseUnavailable::BeforeBoot => &c.poseless_other,
        };
        add(counter, 1);
    }

    /// Establish the origin from the first good fix.
    fn ensure_origin(&mut self, capture_time_us: u64) -> bool {
        if self.local.is_some() {
            return true;
        }
        let pose_cfg = self.config.pose_config();
        let Some(t) = autopilot_time_us(capture_time_us, &pose_cfg) else {
            return false;
        };
        let found = self.telemetry.wait_for(
            self.deadline(),
            |b| vehicle_geodetic_at(b, t, &pose_cfg),
            |e| matches!(e, PoseUnavailable::Pending { .. }),
        );
        match found {
            Ok(g) => {
                tracing::info!(
                    lat = g.lat_deg,
                    lon = g.lon_deg,
                    h = g.h_m,
                    "session origin from first good fix"
                );
                self.session.origin = Some(g);
                self.local = Some(LocalFrame::new(g));
                self.send_session_header();
                true
            }
            Err(_) => false,
        }
    }

    fn pose_for(&mut self, capture_time_us: u64) -> Result<CameraPose, PoseUnavailable> {
        if !self.ensure_origin(capture_time_us) {
            // Report why with the same rules (no origin means no good fix yet).
            let pose_cfg = self.config.pose_config();
            let t =
                autopilot_time_us(capture_time_us, &pose_cfg).ok_or(PoseUnavailable::BeforeBoot)?;
            return Err(self
                .telemetry
                .with_buffer(|b| vehicle_geodetic_at(b, t, &pose_cfg).err())
                .unwrap_or(PoseUnavailable::BeforeBoot));
        }
        let Some(local) = self.local else {
            return Err(PoseUnavailable::BeforeBoot);
        };
        let pose_cfg = self.config.pose_config();
        self.telemetry.wait_for(
            self.deadline(),
            |b| camera_pose_at(b, capture_time_us, &local, &pose_cfg),
            |e| matches!(e, PoseUnavailable::Pending { .. }),
        )
    }

    fn process(&mut self, frame: CapturedFrame) {
        let c = self.counters.clone();
        add(&c.frames, 1);
        let camera = self.config.camera_model();
        if !frame.image.is_consistent() {
            add(&c.frames_bad, 1);
            tracing::warn!(
                index = frame.index,
                "frame buffer does not match its size; dropped"
            );
            return;
        }
        if frame.image.width_px != camera.width_px || frame.image.height_px != camera.height_px {
            add(&c.frames_wrong_size, 1);
            tracing::warn!(
                index = frame.index,
                width = frame.image.width_px,
                height = frame.image.height_px,
                "frame size differs from the camera model; dropped"
            );
            return;
        }
        let pose = match self.pose_for(frame.capture_time_us) {
            Ok(p) => Some(p),
            Err(reason) => {
                self.count_poseless(&reason);
                tracing::debug!(index = frame.index, %reason, "frame is pose-less");
                None
            }
        };
        let wire_pose = pose.and_then(|p| {
            Pose::from_domain(&p.camera_centre_enu_m, &p.world_from_camera, &p.accuracy)
                .map_err(|e| {
                    add(&c.poseless_other, 1);
                    tracing::warn!(error = %e, "pose out of the wire range; frame pose-less");
                })
                .ok()
        });
        let time_key = pose.map_or(frame.capture_time_us, |p| p.time_us);
        let centre = wire_pose.and(pose.map(|p| p.camera_centre_enu_m));
        match self.selector.decide(time_key, centre.as_ref()) {
            Decision::Keyframe => {}
            Decision::TooClose => {
                add(&c.skipped_baseline, 1);
                return;
            }
            Decision::PoselessThrottled => {
                add(&c.skipped_poseless, 1);
                return;
            }
        }
        let started = Instant::now();
        let seg = match self.detector.detect(&frame.image) {
            Ok(s) => s,
            Err(e) => {
                add(&c.detect_errors, 1);
                tracing::warn!(index = frame.index, error = %e, "detector failed; keyframe dropped");
                return;
            }
        };
        add(&c.detect_ns, started.elapsed().as_nanos() as u64);
        add(&c.tiles_run, u64::from(seg.tiles_run));
        add(&c.tiles_skipped, u64::from(seg.tiles_skipped));
        let (spacers, stats) = match self.extractor.extract_with_image(&seg, &frame.image) {
            Ok(r) => r,
            Err(e) => {
                add(&c.extract_errors, 1);
                tracing::warn!(index = frame.index, error = %e, "segmentation unusable; keyframe dropped");
                return;
            }
        };
        add(&c.detections_unsupported, u64::from(stats.unsupported));
        add(&c.detections_refined, u64::from(stats.refined));
        let wire = wire_detections(&spacers);
        add(&c.detections_over_limit, wire.over_limit);
        add(&c.detections_border, wire.border);
        add(&c.detections_frame_cut, wire.frame_cut);
        let detections = wire.detections;
        let seq64 = u64::from(self.frame_seq_base) + frame.index;
        let frame_seq = u32::try_from(seq64).unwrap_or(u32::MAX);
        let capture_time_us = pose.map(|p| p.time_us).unwrap_or_else(|| {
            autopilot_time_us(frame.capture_time_us, &self.config.pose_config())
                .unwrap_or(frame.capture_time_us)
        });
        let keyframe = match Keyframe::new(frame_seq, capture_time_us, wire_pose, &detections) {
            Ok(k) => k,
            Err(e) => {
                add(&c.extract_errors, 1);
                tracing::warn!(error = %e, "keyframe not buildable");
                return;
            }
        };
        add(&c.detections, detections.len() as u64);
        add(&c.keyframes, 1);
        add(&c.keyframes_posed, u64::from(wire_pose.is_some()));
        self.send_reliable(Packet::Keyframe(keyframe));
        let max_samples = self.config.conductors.max_samples;
        if max_samples > 0 {
            let found = centreline_samples(&seg, &self.config.centreline_config());
            let wire = wire_curve_samples(&found, max_samples);
            if !wire.is_empty() {
                let (packet, _) = ConductorSamples::new(frame_seq, &wire);
                add(&c.curve_samples, packet.samples.len() as u64);
                self.send_reliable(Packet::Conductors(packet));
            }
        }
        self.send_ties(
            frame_seq,
            &frame.image,
            &seg,
            pose.as_ref().filter(|_| wire_pose.is_some()),
        );
        self.session.next_frame_seq = frame_seq.saturating_add(1);
        self.persist();
        add(&c.keyframe_ns, started.elapsed().as_nanos() as u64);
        tracing::debug!(
            frame_seq,
            detections = detections.len(),
            posed = wire_pose.is_some(),
            "keyframe queued"
        );
    }
}

impl MainLoop<'_> {
    /// Queues a packet on the reliable channel.
    fn send_reliable(&self, packet: Packet) {
        if self
            .up_tx
            .send(ToUplink::Reliable(Box::new(packet)))
            .is_err()
        {
            tracing::warn!("uplink thread gone");
        }
    }
}

/// Tie points keep this many segmentation cells (4 px each at stride 4) away from conductors and spacers.
const TIE_KEEP_OUT_CELLS: i64 = 3;

impl MainLoop<'_> {
    /// Tracks the tie points into this keyframe and sends them; a pose-less keyframe ends every track.
    fn send_ties(
        &mut self,
        frame_seq: u32,
        image: &RgbFrame,
        seg: &SegmentationOutput,
        pose: Option<&CameraPose>,
    ) {
        let Some(p) = pose else {
            self.ties.reset();
            return;
        };
        let started = Instant::now();
        let pose = TiePose {
            centre_m: p.camera_centre_enu_m,
            world_from_camera: p.world_from_camera,
        };
        // Not ground: any conductor or spacer cell within `TIE_KEEP_OUT_CELLS` of the pixel's cell.
        let keep_out = |p: Vector2<f64>| {
            let stride = f64::from(seg.stride.max(1));
            let (col, row) = ((p.x / stride) as i64, (p.y / stride) as i64);
            (-TIE_KEEP_OUT_CELLS..=TIE_KEEP_OUT_CELLS).any(|dr| {
                (-TIE_KEEP_OUT_CELLS..=TIE_KEEP_OUT_CELLS).any(|dc| {
                    let (c, r) = (col + dc, row + dr);
                    c >= 0 && r >= 0 && seg.class_at(c as u32, r as u32).is_some_and(|k| k != 0)
                })
            })
        };
        let Ok((found, stats)) = self.ties.step(image, &pose, &keep_out) else {
            return;
        };
        let c = &self.counters;
        add(&c.ties_ns, started.elapsed().as_nanos() as u64);
        add(&c.tie_tracks_started, stats.started as u64);
        let wire: Vec<TiePoint> = found
            .iter()
            .filter_map(|o| TiePoint::from_domain(o.track, &o.pixel).ok())
            .collect();
        if wire.is_empty() {
            return;
        }
        let (packet, _) = TiePoints::new(frame_seq, &wire);
        add(&c.tie_points, packet.points.len() as u64);
        self.send_reliable(Packet::Ties(packet));
    }
}

/// At most `max` of a frame's conductor centreline samples on the wire, spread evenly over them (every
/// k-th in scan order, so every part of the frame keeps some); out-of-range ones are skipped.
pub fn wire_curve_samples(samples: &[CurveSampleFound], max: usize) -> Vec<CurveSample> {
    if max == 0 || samples.is_empty() {
        return Vec::new();
    }
    let n = samples.len();
    let keep = n.min(max);
    (0..keep)
        .map(|i| &samples[i * n / keep])
        .filter_map(|s| {
            CurveSample::from_domain(
                &nalgebra::Vector2::new(s.x_px, s.y_px),
                s.axis == ScanAxis::Column,
                s.weight,
            )
            .ok()
        })
        .collect()
}

/// The wire detections of one keyframe: the [`MAX_DETECTIONS`] best-scored spacers (the
/// input is sorted by descending score), flags set, out-of-range ones skipped.
#[derive(Clone, Debug, Default)]
pub struct WireDetections {
    /// Detections to send.
    pub detections: Vec<Detection>,
    /// Spacers beyond the per-keyframe limit, not sent.
    pub over_limit: u64,
    /// Sent detections flagged in the border.
    pub border: u64,
    /// Sent detections flagged as cut by the frame.
    pub frame_cut: u64,
    /// Spacers out of the wire's range, skipped.
    pub out_of_range: u64,
}

/// Turns a frame's spacer detections into wire detections (the step between extraction and
/// the Keyframe packet).
pub fn wire_detections(spacers: &[SpacerDetection]) -> WireDetections {
    let mut out = WireDetections {
        detections: Vec::with_capacity(spacers.len().min(MAX_DETECTIONS)),
        ..WireDetections::default()
    };
    for s in spacers {
        if out.detections.len() == MAX_DETECTIONS {
            out.over_limit += 1;
            continue;
        }
        let mut flags = 0u8;
        if s.in_border {
            flags |= DETECTION_FLAG_BORDER;
        }
        if s.has_conductor_support {
            flags |= DETECTION_FLAG_CONDUCTOR_SUPPORT;
        }
        if s.frame_cut {
            flags |= DETECTION_FLAG_FRAME_CUT;
        }
        match Detection::from_domain(
            &s.centroid_px,
            s.score.clamp(0.0, 1.0),
            s.mask_area_px,
            flags,
        ) {
            Ok(d) => {
                out.border += u64::from(s.in_border);
                out.frame_cut += u64::from(s.frame_cut);
                out.detections.push(d);
            }
            Err(e) => {
                out.out_of_range += 1;
                tracing::debug!(error = %e, "detection out of the wire range; skipped");
            }
        }
    }
    out
}

fn uplink_loop<L: DatagramLink>(
    mut uplink: Uplink<L>,
    rx: Receiver<ToUplink>,
    cfg: &crate::config::UplinkSection,
    telemetry: &SharedTelemetry,
    counters: &Counters,
    model_id: u32,
    shutdown: &AtomicBool,
) -> UplinkResult {
    let start = Instant::now();
    let now_us = || start.elapsed().as_micros() as u64;
    let header: Mutex<Option<Box<SessionHeader>>> = Mutex::new(None);
    let mut last_header_us: Option<u64> = None;
    let mut last_status_us: Option<u64> = None;
    let mut last_frames = 0u64;
    let mut drain_deadline: Option<Instant> = None;
    loop {
        let mut drained = 0u64;
        loop {
            drained += 1;
            match rx.try_recv() {
                Ok(ToUplink::Reliable(p)) => {
                    uplink.submit_reliable(&p);
                }
                Ok(ToUplink::SessionHeader(h)) => {
                    uplink.submit_reliable(&Packet::SessionHeader((*h).clone()));
                    last_header_us = Some(now_us());
                    *header.lock().unwrap_or_else(|e| e.into_inner()) = Some(h);
                }
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    if drain_deadline.is_none() {
                        drain_deadline =
                            Some(Instant::now() + Duration::from_millis(cfg.drain_timeout_ms));
                    }
                    break;
                }
            }
        }
        counters
            .uplink_queue_max
            .fetch_max(drained.saturating_sub(1), Ordering::Relaxed);
        let now = now_us();
        let header_interval_us = cfg.session_header_interval_ms.max(100) * 1000;
        if let Some(h) = header.lock().unwrap_or_else(|e| e.into_inner()).as_ref()
            && last_header_us.is_some_and(|t| now.saturating_sub(t) >= header_interval_us)
        {
            uplink.submit_reliable(&Packet::SessionHeader((**h).clone()));
            last_header_us = Some(now);
        }
        let status_interval_us = cfg.status_interval_ms.max(10) * 1000;
        if last_status_us.is_none_or(|t| now.saturating_sub(t) >= status_interval_us) {
            let frames = get(&counters.frames);
            let dt_s = last_status_us.map_or(0.0, |t| now.saturating_sub(t) as f64 * 1e-6);
            let fps = if dt_s > 0.0 {
                (frames - last_frames) as f64 / dt_s
            } else {
                0.0
            };
            last_frames = frames;
            last_status_us = Some(now);
            let telemetry_ok = telemetry
                .silence()
                .is_some_and(|s| s < Duration::from_secs(1));
            let mut flags = 0u8;
            if telemetry_ok {
                flags |= STATUS_FLAG_TELEMETRY_OK;
            }
            if uplink.waiting() > 0 {
                flags |= STATUS_FLAG_SPOOLING;
            }
            let status = Status {
                time_us: telemetry.with_buffer(|b| b.newest_time_us()).unwrap_or(0),
                fps_centi: (fps * 100.0).round().clamp(0.0, f64::from(u16::MAX)) as u16,
                queue_depth: uplink.in_flight().min(usize::from(u16::MAX)) as u16,
                spool_depth: uplink.unacked().min(u32::MAX as usize) as u32,
                dropped_frames: counters.dropped_frames().min(u64::from(u32::MAX)) as u32,
                model_id,
                flags,
            };
            uplink.submit_unreliable(&Packet::Status(status));
        }
        uplink.poll(now);
        let gauge = |c: &AtomicU64, v: usize| c.store(v as u64, Ordering::Relaxed);
        gauge(&counters.spool_depth, uplink.unacked());
        gauge(&counters.uplink_in_flight, uplink.in_flight());
        gauge(&counters.uplink_waiting, uplink.waiting());
        if shutdown.load(Ordering::Relaxed) {
            break;
        }
        if let Some(deadline) = drain_deadline
            && (uplink.unacked() == 0 || Instant::now() >= deadline)
        {
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    uplink.sync();
    UplinkResult {
        stats: uplink.stats(),
        sender: uplink.sender_stats(),
        spool: uplink.spool_stats(),
        unacked: uplink.unacked(),
        epoch: uplink.epoch(),
    }
}
