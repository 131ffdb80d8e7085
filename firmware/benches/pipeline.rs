//! Per-keyframe latency of the whole onboard processing on a 3840×2160 frame (decode excluded):
//! conductor-evidence pass and tiling, tract inference over the tiles that run, decoding,
//! connected components, touching-instance split, centroids, the R/n filter, the centres refined
//! by the frame's point symmetry (also timed apart: extraction with the frame less without), wire
//! detections, the Keyframe packet, envelope encoding, fragmentation and MAVLink 2 signing of
//! every fragment. fp32 and int8 models side by side, on one thread and on all cores (the segmenter
//! spreads tiles over `threads` workers, each running tract single-threaded). Prints a
//! markdown table: milliseconds per stage (median of the runs), the fraction of the frame's
//! time spent in inference, keyframes per second and the peak resident memory (VmHWM, reset
//! before each configuration through /proc/self/clear_refs).
//!
//! ```text
//! cargo bench -p sagscope-firmware --bench pipeline            # 3 runs per configuration
//! SAGSCOPE_BENCH_RUNS=5 SAGSCOPE_BENCH_MODELS=models/a.onnx,models/b.onnx cargo bench ...
//! ```
//!
//! A second table times the tie-point tracker (`ties::TieTracker::step`, the stage that runs after
//! the packet on every posed keyframe, one thread) over a flight along a textured ground plane
//! (`ties::synth`): 3840×2160 frames 5 m apart (the paper flight's 5 m/s at 1 frame/s), the
//! default `[ties]` settings, and the matches' error against the true image of each feature.
//!
//! The frame is `segment::synth::benchmark_frame` (3 quad bundles crossing the frame) with 8
//! dark spacer bars painted across each bundle, so tile skipping, extraction and the packet
//! carry realistic work.

use nalgebra::{UnitQuaternion, Vector3};
use sagscope_firmware::detector::{Detector, TractDetector};
use sagscope_firmware::frame::RgbFrame;
use sagscope_firmware::memory::resident_memory;
use sagscope_firmware::pipeline::wire_detections;
use sagscope_firmware::segment::SegmenterConfig;
use sagscope_firmware::segment::evidence::{EvidenceGates, has_conductor_evidence};
use sagscope_firmware::segment::synth::benchmark_frame;
use sagscope_firmware::segment::tiling::TileGrid;
use sagscope_firmware::spacers::{ExtractConfig, SpacerExtractor};
use sagscope_firmware::ties::synth::{MatchScores, ground_frame, pose_at};
use sagscope_firmware::ties::{Gray, TRACKING_WIDTH_PX, TieConfig, TiePose, TieTracker};
use sagscope_protocol::camera::CameraModel;
use sagscope_protocol::carrier::{Carrier, CarrierConfig, SigningKey};
use sagscope_protocol::envelope;
use sagscope_protocol::fragment::{MessageKey, split};
use sagscope_protocol::packets::{Keyframe, Packet, Pose};
use sagscope_protocol::quantize::PoseAccuracy;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The benchmark frame with spacer bars across the bundles (rows of
/// `segment::synth::benchmark_frame`: bundles at y0 = 700, 1000, 1300 px, slope 0.05, 4
/// sub-conductors 22 px apart).
fn frame() -> RgbFrame {
    let mut f = benchmark_frame(11);
    let w = f.width_px as usize;
    for y0 in [700.0f64, 1000.0, 1300.0] {
        for k in 0..8 {
            let x = 200 + k * 450;
            let yc = y0 + 0.05 * x as f64;
            let (top, bottom) = ((yc - 6.0) as usize, (yc + 3.0 * 22.0 + 6.0) as usize);
            for y in top..bottom {
                for xx in x..x + 7 {
                    let i = (y * w + xx) * 3;
                    f.data[i..i + 3].copy_from_slice(&[70, 72, 78]);
                }
            }
        }
    }
    f
}

/// Resets VmHWM to the current RSS (Linux ≥ 4.0); false where that is not possible.
fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", "5").is_ok()
}

#[derive(Clone, Copy, Default)]
struct Times {
    evidence_ms: f64,
    segment_ms: f64,
    extract_ms: f64,
    /// Of `extract_ms`: the symmetry refinement (extraction with the frame less without it).
    refine_ms: f64,
    packet_ms: f64,
}

impl Times {
    fn total_ms(&self) -> f64 {
        self.segment_ms + self.extract_ms + self.packet_ms
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

struct Row {
    model: String,
    threads: usize,
    tiles_run: u32,
    tiles_skipped: u32,
    detections: usize,
    packet_bytes: usize,
    fragments: usize,
    times: Times,
    plan_ms: f64,
    hwm_mib: Option<f64>,
}

fn bench_one(path: &Path, threads: usize, runs: usize, frame: &RgbFrame) -> Option<Row> {
    let config = SegmenterConfig {
        threads,
        ..SegmenterConfig::default()
    };
    let peak_reset = reset_peak_rss();
    let t = Instant::now();
    let mut detector = match TractDetector::load(path, config.clone()) {
        Ok(d) => d,
        Err(e) => {
            eprintln!("{}: {e}", path.display());
            return None;
        }
    };
    let plan_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut extractor = SpacerExtractor::new(ExtractConfig::default());
    let mut carrier = Carrier::new(CarrierConfig::signed(1, 191, SigningKey([7u8; 32]), 1));
    let pose = Pose::from_domain(
        &Vector3::new(120.0, 340.0, 35.0),
        &UnitQuaternion::from_euler_angles(3.1, 0.02, 1.2),
        &PoseAccuracy {
            horizontal_sigma_m: 0.015,
            vertical_sigma_m: 0.025,
            attitude_sigma_deg: 0.1,
            gnss_fix_type: 6,
        },
    )
    .ok();
    let gates = EvidenceGates {
        contrast: config.evidence_contrast,
        offset_px: config.evidence_offset_px,
        min_pixels: config.evidence_min_pixels,
        step_px: config.evidence_step_px,
    };
    let mut samples: Vec<Times> = Vec::new();
    let (mut tiles, mut dets, mut bytes_len, mut frags) = ((0, 0), 0, 0, 0);
    // One warm-up run, then the measured ones.
    for run in 0..=runs {
        let mut times = Times::default();
        // The evidence pass alone (the segmenter runs it again inside segment_frame).
        let t = Instant::now();
        let grid = TileGrid::new(
            frame.width_px,
            frame.height_px,
            config.tile_px,
            config.overlap_px,
            detector.segmenter().stride(),
        );
        let kept = grid
            .tiles
            .iter()
            .filter(|tile| {
                has_conductor_evidence(
                    frame,
                    tile.x_px,
                    tile.y_px,
                    grid.tile_w_px,
                    grid.tile_h_px,
                    &gates,
                )
            })
            .count();
        times.evidence_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let seg = match detector.detect(frame) {
            Ok(s) => s,
            Err(e) => {
                eprintln!("{}: {e}", path.display());
                return None;
            }
        };
        times.segment_ms = t.elapsed().as_secs_f64() * 1e3;
        assert_eq!(kept as u32, seg.tiles_run);
        let t = Instant::now();
        extractor.extract(&seg).ok()?;
        let mask_ms = t.elapsed().as_secs_f64() * 1e3;
        let t = Instant::now();
        let (spacers, _) = extractor.extract_with_image(&seg, frame).ok()?;
        times.extract_ms = t.elapsed().as_secs_f64() * 1e3;
        times.refine_ms = (times.extract_ms - mask_ms).max(0.0);
        let t = Instant::now();
        let wire = wire_detections(&spacers);
        let keyframe = Keyframe::new(run as u32, 1_000_000, pose, &wire.detections).ok()?;
        let mut buf = [0u8; sagscope_protocol::envelope::MAX_PACKET_LEN];
        let bytes = envelope::encode(&Packet::Keyframe(keyframe), &mut buf).ok()?;
        let key = MessageKey {
            reliable: true,
            epoch: 1,
            seq: run as u32,
        };
        let datagrams = split(bytes, key).ok()?;
        let mut signed = 0usize;
        for d in &datagrams {
            signed += carrier.encode_tunnel(d).ok()?.len();
        }
        times.packet_ms = t.elapsed().as_secs_f64() * 1e3;
        std::hint::black_box(signed);
        tiles = (seg.tiles_run, seg.tiles_skipped);
        dets = wire.detections.len();
        bytes_len = bytes.len();
        frags = datagrams.len();
        if run > 0 {
            samples.push(times);
        }
    }
    let med = |f: fn(&Times) -> f64| median(samples.iter().map(f).collect());
    let times = Times {
        evidence_ms: med(|t| t.evidence_ms),
        segment_ms: med(|t| t.segment_ms),
        extract_ms: med(|t| t.extract_ms),
        refine_ms: med(|t| t.refine_ms),
        packet_ms: med(|t| t.packet_ms),
    };
    let hwm_mib = resident_memory()
        .filter(|_| peak_reset)
        .map(|m| m.hwm_kib as f64 / 1024.0);
    Some(Row {
        model: path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into(),
        ),
        threads,
        tiles_run: tiles.0,
        tiles_skipped: tiles.1,
        detections: dets,
        packet_bytes: bytes_len,
        fragments: frags,
        times,
        plan_ms,
        hwm_mib,
    })
}

/// The tie-point tracker over `keyframes` ground frames 5 m apart, repeated `runs` times after a
/// warm-up pass: per-step milliseconds (median and worst of the steps after the first, which
/// only starts tracks), the grey conversion's share, counts and the matches' error.
fn bench_ties(runs: usize, keyframes: usize) {
    let camera = CameraModel::phantom4rtk();
    // As the onboard sees it: the plane 5 m off (the camera is 45 m up) and the reported attitude
    // off by 0.05° about an axis that turns from keyframe to keyframe, so each match takes real
    // Lucas–Kanade iterations.
    let cfg = TieConfig {
        ground_below_m: 40.0,
        ..TieConfig::default()
    };
    let poses: Vec<_> = (0..keyframes).map(|k| pose_at(5.0 * k as f64)).collect();
    let frames: Vec<RgbFrame> = poses.iter().map(|p| ground_frame(&camera, p)).collect();
    let reported: Vec<_> = poses
        .iter()
        .enumerate()
        .map(|(k, p)| {
            let a = k as f64;
            let axis = Vector3::new(a.cos(), a.sin(), 0.0) * 0.05f64.to_radians();
            TiePose {
                world_from_camera: p.world_from_camera * UnitQuaternion::from_scaled_axis(axis),
                ..*p
            }
        })
        .collect();
    let scale = camera.width_px.div_ceil(TRACKING_WIDTH_PX) as usize;
    let (mut step_ms, mut first_ms, mut gray_ms) = (Vec::new(), Vec::new(), Vec::new());
    let (mut scores, mut observations, mut started) = (MatchScores::default(), 0usize, 0usize);
    for run in 0..=runs {
        let mut tracker = TieTracker::new(cfg, camera);
        for (k, frame) in frames.iter().enumerate() {
            let t = Instant::now();
            let Ok((obs, stats)) = tracker.step(frame, &reported[k], &|_| false) else {
                eprintln!("tie tracker refused the frame");
                return;
            };
            let ms = t.elapsed().as_secs_f64() * 1e3;
            let t = Instant::now();
            let g = Gray::from_rgb(frame, scale);
            std::hint::black_box(g.half());
            let g_ms = t.elapsed().as_secs_f64() * 1e3;
            if run == 0 {
                continue;
            }
            gray_ms.push(g_ms);
            if k == 0 {
                first_ms.push(ms);
            } else {
                step_ms.push(ms);
            }
            if run == 1 {
                observations += obs.len();
                started += stats.started;
                scores.score(&camera, &poses, k, &obs);
            }
        }
    }
    let worst = step_ms.iter().copied().fold(f64::NAN, f64::max);
    let (_, err_median, err_p90) = scores.summary();
    println!();
    println!(
        "tie-point tracker, {keyframes} ground keyframes 3840x2160 5 m apart (plane 5 m off, attitude 0.05° off), tracking at 1/{scale} ({} max tracks, {} px window), {runs} run(s), 1 thread",
        cfg.max_tracks, cfg.window_px
    );
    println!();
    println!(
        "| first keyframe ms (corners only) | step ms (median / worst) | grey + half ms (timed apart; part of a step) | observations / keyframe | tracks started | match error px (median / p90) |"
    );
    println!("| ---: | ---: | ---: | ---: | ---: | ---: |");
    println!(
        "| {:.1} | {:.1} / {:.1} | {:.1} | {:.1} | {} | {:.3} / {:.3} |",
        median(first_ms),
        median(step_ms),
        worst,
        median(gray_ms),
        observations as f64 / keyframes as f64,
        started,
        err_median,
        err_p90,
    );
}

fn main() {
    // `cargo bench` passes `--bench`; `cargo test --benches` passes nothing special: run once
    // quickly there.
    let quick = !std::env::args().any(|a| a == "--bench");
    let runs: usize = std::env::var("SAGSCOPE_BENCH_RUNS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(if quick { 1 } else { 3 });
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let models: Vec<PathBuf> = match std::env::var("SAGSCOPE_BENCH_MODELS") {
        Ok(v) => v.split(',').map(PathBuf::from).collect(),
        Err(_) => vec![
            root.join("models/spacer-seg-fp32.onnx"),
            root.join("models/spacer-seg-int8.onnx"),
        ],
    };
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut thread_counts = vec![1];
    if cores > 1 {
        thread_counts.push(cores);
    }
    if quick {
        thread_counts.truncate(1);
    }
    let frame = frame();
    println!(
        "onboard pipeline, 3840x2160 frame, 512-px tiles / 32 px overlap, {runs} run(s) per row (median), {cores} cores{}",
        if quick {
            " (quick mode: cargo bench for the real numbers)"
        } else {
            ""
        }
    );
    println!();
    println!(
        "| model | threads | tiles run / skipped | evidence ms | segment ms (incl. evidence) | extract ms (of which symmetry) | packet+sign ms | total ms | inference % | keyframes/s | peak RSS MiB | detections | packet B / fragments | load+plan ms |"
    );
    println!(
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"
    );
    for model in &models {
        for &threads in &thread_counts {
            let Some(r) = bench_one(model, threads, runs, &frame) else {
                continue;
            };
            let t = r.times;
            let total = t.total_ms();
            // Inference = the segmenter's time less its evidence pass (tile input
            // normalisation and logit decoding stay in, they are per-tile network work).
            let inference = (t.segment_ms - t.evidence_ms).max(0.0);
            println!(
                "| {} | {} | {} / {} | {:.1} | {:.1} | {:.2} ({:.2}) | {:.3} | {:.1} | {:.1} | {:.2} | {} | {} | {} / {} | {:.0} |",
                r.model,
                r.threads,
                r.tiles_run,
                r.tiles_skipped,
                t.evidence_ms,
                t.segment_ms,
                t.extract_ms,
                t.refine_ms,
                t.packet_ms,
                total,
                100.0 * inference / total.max(1e-9),
                1000.0 / total.max(1e-9),
                r.hwm_mib.map_or("-".into(), |m| format!("{m:.0}")),
                r.detections,
                r.packet_bytes,
                r.fragments,
                r.plan_ms,
            );
        }
    }
    bench_ties(runs, if quick { 3 } else { 8 });
}
