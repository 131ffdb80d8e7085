//! The onboard detection path on frames rendered by the sim: the committed models through the
//! firmware's real segmenter (tiling, conductor-guided skipping, tract), spacer extraction
//! (components, touching split, centroids, the R/n filter, the centre refined by the frame's
//! point symmetry) with the onboard defaults, matched against the renderer's projected spacer
//! centres.
//!
//! Views: the smoke scenario's spacers seen as the survey flight sees them (≈ 13 m above the
//! attachments, 1 m to the side, gimbal ≈ 35° down), several ground seeds and jittered poses,
//! rendered in a 640×384 window of the full 3840×2160 frame (the window keeps the debug test
//! short; detections are shifted back to full-frame pixels). A spacer counts as a positive
//! when at least half of it and 40 px of it are visible in the window; a detection matches a
//! positive within 8 px (as in `models/README.md`); every other kept detection is a false one.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use sagscope_firmware::config::OnboardConfig;
use sagscope_firmware::detector::{Detector, TractDetector};
use sagscope_firmware::frame::RgbFrame;
use sagscope_firmware::spacers::SpacerExtractor;
use sagscope_sim::render::{CameraPose, RenderOptions, Viewport};
use sagscope_sim::scenario::Scenario;
use std::path::{Path, PathBuf};

const WINDOW_W: u32 = 640;
const WINDOW_H: u32 = 384;
const MATCH_PX: f64 = 8.0;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[derive(Debug, Default, Clone, Copy)]
struct Score {
    windows: usize,
    positives: usize,
    matched: usize,
    false_detections: usize,
    tiles_run: u32,
    tiles_skipped: u32,
    err_sum_px: f64,
    err_max_px: f64,
}

impl Score {
    fn recall(&self) -> f64 {
        self.matched as f64 / self.positives.max(1) as f64
    }
    fn fp_per_window(&self) -> f64 {
        self.false_detections as f64 / self.windows.max(1) as f64
    }
    fn mean_err_px(&self) -> f64 {
        self.err_sum_px / self.matched.max(1) as f64
    }
}

/// One rendered window: the frame, its origin in the full frame and the truth.
struct View {
    frame: RgbFrame,
    x0: i32,
    y0: i32,
    /// Centres (full-frame px) of the spacers that count as positives.
    positives: Vec<[f64; 2]>,
    /// Centres of every spacer touching the window (clipped ones included).
    all: Vec<[f64; 2]>,
}

fn render_views() -> Vec<View> {
    let scenario = Scenario::load(&root().join("scenarios/smoke.toml")).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20260513);
    let mut views = Vec::new();
    for seed in [1u64, 2] {
        let mut s = scenario.clone();
        s.seed = seed;
        let scene = sagscope_sim::cli::scene(&s).unwrap();
        let spacers: Vec<_> = scene.world().spacers().cloned().collect();
        let camera = *scene.camera();
        for sp in &spacers {
            let c = sp.centre_enu;
            let along = Vector3::new(sp.tangent.x, sp.tangent.y, 0.0).normalize();
            let side = Vector3::new(-along.y, along.x, 0.0);
            let back = 16.0 + 4.0 * rng.random::<f64>();
            let up = 11.0 + 4.0 * rng.random::<f64>();
            let eye = c - along * back + side * (1.0 + rng.random::<f64>()) + Vector3::z() * up;
            let target = c + along * (rng.random::<f64>() - 0.5) * 2.0;
            let Some(pose) = CameraPose::look_at(eye, target) else {
                continue;
            };
            let Some((px, _)) = scene.project(&pose, &c) else {
                continue;
            };
            // Window around the spacer, offset at random, inside the frame.
            let x0 = (px.x - f64::from(WINDOW_W) * (0.25 + 0.5 * rng.random::<f64>()))
                .clamp(0.0, f64::from(camera.width_px - WINDOW_W)) as i32;
            let y0 = (px.y - f64::from(WINDOW_H) * (0.25 + 0.5 * rng.random::<f64>()))
                .clamp(0.0, f64::from(camera.height_px - WINDOW_H)) as i32;
            let vp = Viewport {
                x0,
                y0,
                width: WINDOW_W,
                height: WINDOW_H,
            };
            let opts = RenderOptions {
                time_s: 10.0 * rng.random::<f64>(),
                ..RenderOptions::default()
            };
            let view = scene.render(&pose, &opts, &vp);
            views.push(View {
                frame: RgbFrame::new(WINDOW_W, WINDOW_H, view.canvas.rgb).unwrap(),
                x0,
                y0,
                positives: view
                    .spacers
                    .iter()
                    .filter(|t| t.visibility >= 0.5 && t.visible_px >= 40)
                    .map(|t| t.centre_px)
                    .collect(),
                all: view.spacers.iter().map(|t| t.centre_px).collect(),
            });
        }
    }
    views
}

fn evaluate(model: &Path, views: &[View]) -> Score {
    let config = OnboardConfig::default();
    let mut detector = TractDetector::load(model, config.segmenter_config()).unwrap();
    let mut extractor = SpacerExtractor::new(config.extract_config());
    let mut score = Score::default();
    let dist = |x: f64, y: f64, p: &[f64; 2]| ((x - p[0]).powi(2) + (y - p[1]).powi(2)).sqrt();
    for v in views {
        let seg = detector.detect(&v.frame).unwrap();
        score.tiles_run += seg.tiles_run;
        score.tiles_skipped += seg.tiles_skipped;
        let (dets, _) = extractor.extract_with_image(&seg, &v.frame).unwrap();
        // Full-frame pixels.
        let centres: Vec<(f64, f64)> = dets
            .iter()
            .map(|d| {
                (
                    d.centroid_px.x + f64::from(v.x0),
                    d.centroid_px.y + f64::from(v.y0),
                )
            })
            .collect();
        let mut used = vec![false; dets.len()];
        for p in &v.positives {
            let best = centres
                .iter()
                .enumerate()
                .filter(|(k, _)| !used[*k])
                .map(|(k, &(x, y))| (k, dist(x, y, p)))
                .min_by(|a, b| a.1.total_cmp(&b.1));
            if let Some((k, e)) = best
                && e <= MATCH_PX
            {
                used[k] = true;
                score.matched += 1;
                score.err_sum_px += e;
                score.err_max_px = score.err_max_px.max(e);
            }
        }
        // A detection of a spacer too clipped to be a positive is not a false one.
        for (k, &(x, y)) in centres.iter().enumerate() {
            if !used[k] && !v.all.iter().any(|p| dist(x, y, p) <= 3.0 * MATCH_PX) {
                score.false_detections += 1;
            }
        }
        score.positives += v.positives.len();
        score.windows += 1;
    }
    score
}

#[test]
fn onboard_detection_on_rendered_sim_frames() {
    let views = render_views();
    let mut results = Vec::new();
    for name in ["spacer-seg-int8.onnx", "spacer-seg-fp32.onnx"] {
        let s = evaluate(&root().join("models").join(name), &views);
        println!(
            "{name}: {} windows, {} positives, recall {:.1} % ({} matched), false detections {} \
             ({:.2} per window), centroid error mean {:.2} px max {:.2} px, tiles run {} skipped {}",
            s.windows,
            s.positives,
            100.0 * s.recall(),
            s.matched,
            s.false_detections,
            s.fp_per_window(),
            s.mean_err_px(),
            s.err_max_px,
            s.tiles_run,
            s.tiles_skipped
        );
        results.push(s);
    }
    for s in &results {
        assert!(s.windows >= 10 && s.positives >= 10, "{s:?}");
        assert!(s.recall() >= RECALL_MIN, "{s:?}");
        assert!(s.fp_per_window() <= FP_PER_WINDOW_MAX, "{s:?}");
        assert!(
            s.matched == 0 || s.mean_err_px() <= MEAN_ERR_MAX_PX,
            "{s:?}"
        );
    }
}

// Bounds from what the committed models (trained with photometric augmentation and photo
// textures, 2026-12-13 session 3) measured here (the printout). Session 10, with the centres refined
// by the frame's point symmetry: int8 recall 50 % (6 of 12), fp32 58 % (7), 16.0 / 16.75 false
// detections per window, mean centroid error 0.99 / 1.34 px (max 4.7 px). With the mask centroids
// (sessions 3–9): recall 33 % (4 of 12), mean error 6.5 / 6.6 px — the refinement brings two or three
// spacers inside the 8 px match radius. Session 14 (wider deep layers, size-balanced loss, the
// refinement's move bounded by the spacer's size): int8 recall 58 % (7 of 12), fp32 75 % (9), 12.7 /
// 13.0 false detections per window, mean centroid error 0.18 / 0.20 px (max 0.34 px); the same with
// session 16's int8 file (s8 activations: 7 of 12, 12.67 per window, 0.18 px). The false
// detections are on tower lattice members and road markings; the ground's association gates remove
// them. Session 17's fragment merge (`spacers::MergeConfig`, kept where the symmetry refinement
// confirms the merged centre): int8 75 % (9 of 12), fp32 75 % (9), 11.1 / 9.7 false detections per
// window, mean error 0.21 / 0.22 px (max 0.35 px); merged without that check it lost two of fp32's
// spacers (7 of 12: a spacer joined with false spacer cells along its conductors, the merged centre
// 14–31 px off). The targets (recall ≥ 98 %, centroid error ≤ 0.5 px) are not met. Asserted
// with one spacer of slack (8 of 12), the false detections and the error with some room.
const RECALL_MIN: f64 = 8.0 / 12.0 - 1e-9;
const FP_PER_WINDOW_MAX: f64 = 12.5;
const MEAN_ERR_MAX_PX: f64 = 1.0;
