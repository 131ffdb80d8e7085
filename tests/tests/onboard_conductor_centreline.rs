//! The onboard's conductor centreline samples (`sagscope_firmware::conductors`) on frames rendered by
//! the sim as the survey flight sees the line (the paper scenario, 3840×2160; 640×384 windows): 13 m
//! above the attachments, 1.5 m to the side, the camera 35° down and looking along the span. The committed models run through the firmware's real
//! segmenter (tiling, conductor-guided skipping, tract); every sample is compared with the renderer's
//! exact curves — each sub-conductor of the bundle and the ground wires, projected through the
//! shared camera model — by its distance from the nearest one, in full-frame pixels.
//!
//! What the samples are for: the conductors observed as image curves in every keyframe would tie the
//! keyframes' attitudes to the span's curve, which the spacer tracks cannot (docs/accuracy.md, session
//! 20); the per-sample σ this test measures is the number that analysis needs.

use nalgebra::Vector3;
use rand::{Rng, SeedableRng};
use sagscope_firmware::conductors::{CentrelineConfig, ScanAxis, centreline_samples};
use sagscope_firmware::config::OnboardConfig;
use sagscope_firmware::detector::{Detector, TractDetector};
use sagscope_firmware::frame::RgbFrame;
use sagscope_sim::render::{CameraPose, RenderOptions, Viewport};
use sagscope_sim::scenario::Scenario;
use std::path::{Path, PathBuf};

const WINDOW_W: u32 = 640;
const WINDOW_H: u32 = 384;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// One rendered window and the exact wire curves in it (full-frame pixel segments).
struct View {
    frame: RgbFrame,
    x0: f64,
    y0: f64,
    wires: Vec<[[f64; 2]; 2]>,
}

fn render_views() -> Vec<View> {
    let scenario = Scenario::load(&root().join("scenarios/paper.toml")).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20261222);
    let mut views = Vec::new();
    for seed in [1u64, 2] {
        let mut s = scenario.clone();
        s.seed = seed;
        let scene = sagscope_sim::cli::scene(&s).unwrap();
        let camera = *scene.camera();
        let world = scene.world();
        for span in &world.spans {
            let wire = &span.phases[0].wire;
            let length = (wire.b_enu - wire.a_enu).xy().norm();
            for station in [0.3, 0.6] {
                let x = station * length + 10.0 * rng.random::<f64>();
                let chord = wire.a_enu + (wire.b_enu - wire.a_enu) * (x / length);
                let eye = chord + wire.v * 1.5 + Vector3::z() * 13.0;
                let pitch = 35f64.to_radians();
                let target = eye + wire.u * pitch.cos() - Vector3::z() * pitch.sin();
                let Some(pose) = CameraPose::look_at(eye, target) else {
                    continue;
                };
                let opts = RenderOptions {
                    time_s: 30.0 * rng.random::<f64>(),
                    ..RenderOptions::default()
                };
                let swing = world.swing_rad(opts.time_s);
                // The window around the bundle 25–45 m ahead, inside the frame.
                let ahead = wire.centre_at(x + 25.0 + 20.0 * rng.random::<f64>(), swing);
                let Some((px, _)) = scene.project(&pose, &ahead) else {
                    continue;
                };
                let x0 = (px.x - f64::from(WINDOW_W) * (0.3 + 0.4 * rng.random::<f64>()))
                    .clamp(0.0, f64::from(camera.width_px - WINDOW_W))
                    .floor();
                let y0 = (px.y - f64::from(WINDOW_H) * (0.3 + 0.4 * rng.random::<f64>()))
                    .clamp(0.0, f64::from(camera.height_px - WINDOW_H))
                    .floor();
                let vp = Viewport {
                    x0: x0 as i32,
                    y0: y0 as i32,
                    width: WINDOW_W,
                    height: WINDOW_H,
                };
                let view = scene.render(&pose, &opts, &vp);
                let mut wires = Vec::new();
                for sp in &world.spans {
                    let curves = sp
                        .phases
                        .iter()
                        .map(|p| &p.wire)
                        .chain(sp.ground_wires.iter());
                    for w in curves {
                        let len = (w.b_enu - w.a_enu).xy().norm();
                        for offset in &w.offsets {
                            let mut last: Option<[f64; 2]> = None;
                            for k in 0..=(len / 0.2) as usize {
                                let p = w.centre_at(k as f64 * 0.2, swing) + offset;
                                let here = scene.project(&pose, &p).map(|(q, _)| [q.x, q.y]);
                                if let (Some(a), Some(b)) = (last, here) {
                                    let near = |q: [f64; 2]| {
                                        q[0] > x0 - 20.0
                                            && q[0] < x0 + f64::from(WINDOW_W) + 20.0
                                            && q[1] > y0 - 20.0
                                            && q[1] < y0 + f64::from(WINDOW_H) + 20.0
                                    };
                                    if near(a) || near(b) {
                                        wires.push([a, b]);
                                    }
                                }
                                last = here;
                            }
                        }
                    }
                }
                views.push(View {
                    frame: RgbFrame::new(WINDOW_W, WINDOW_H, view.canvas.rgb).unwrap(),
                    x0,
                    y0,
                    wires,
                });
            }
        }
    }
    views
}

/// Distance of `p` from the segment `s` and `p` minus the segment's nearest point.
fn segment_offset(p: [f64; 2], s: &[[f64; 2]; 2]) -> (f64, [f64; 2]) {
    let (a, b) = (s[0], s[1]);
    let d = [b[0] - a[0], b[1] - a[1]];
    let len2 = d[0] * d[0] + d[1] * d[1];
    let t = if len2 > 0.0 {
        (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let e = [p[0] - (a[0] + t * d[0]), p[1] - (a[1] + t * d[1])];
    ((e[0] * e[0] + e[1] * e[1]).sqrt(), e)
}

#[derive(Debug)]
struct Score {
    windows: usize,
    samples: usize,
    median_px: f64,
    within_1px: f64,
    beyond_3px: f64,
    /// Robust σ of the near ones (MAD of the distances within 3 px, as a Gaussian's σ).
    sigma_px: f64,
    /// Mean column offset of the row-scan samples within 3 px of a wire (a half-cell slip would show).
    mean_dx_px: f64,
}

fn evaluate(model: &Path, views: &[View]) -> Score {
    let config = OnboardConfig::default();
    let mut detector = TractDetector::load(model, config.segmenter_config()).unwrap();
    let mut dist = Vec::new();
    let mut dx = Vec::new();
    for v in views {
        let seg = detector.detect(&v.frame).unwrap();
        for s in centreline_samples(&seg, &CentrelineConfig::default()) {
            let p = [s.x_px + v.x0, s.y_px + v.y0];
            let (d, e) = v
                .wires
                .iter()
                .map(|w| segment_offset(p, w))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap_or((f64::INFINITY, [0.0; 2]));
            dist.push(d);
            if s.axis == ScanAxis::Row && d <= 3.0 {
                dx.push(e[0]);
            }
        }
    }
    dist.sort_by(f64::total_cmp);
    let n = dist.len().max(1) as f64;
    let near: Vec<f64> = dist.iter().copied().filter(|&d| d <= 3.0).collect();
    // Distances are unsigned: a Gaussian's |e| has median 0.674 σ.
    let sigma = near.get(near.len() / 2).copied().unwrap_or(f64::NAN) / 0.674;
    Score {
        windows: views.len(),
        samples: dist.len(),
        median_px: dist.get(dist.len() / 2).copied().unwrap_or(f64::NAN),
        within_1px: dist.iter().filter(|&&d| d <= 1.0).count() as f64 / n,
        beyond_3px: dist.iter().filter(|&&d| d > 3.0).count() as f64 / n,
        sigma_px: sigma,
        mean_dx_px: dx.iter().sum::<f64>() / dx.len().max(1) as f64,
    }
}

#[test]
fn conductor_centreline_samples_on_rendered_sim_frames() {
    let views = render_views();
    for name in ["spacer-seg-fp32.onnx", "spacer-seg-int8.onnx"] {
        let s = evaluate(&root().join("models").join(name), &views);
        println!(
            "{name}: {} windows, {} samples ({:.1} per window), distance from the nearest true wire: \
             median {:.2} px, robust σ {:.2} px, {:.1} % within 1 px, {:.1} % beyond 3 px; row samples' \
             mean column offset {:+.3} px",
            s.windows,
            s.samples,
            s.samples as f64 / s.windows.max(1) as f64,
            s.median_px,
            s.sigma_px,
            100.0 * s.within_1px,
            100.0 * s.beyond_3px,
            s.mean_dx_px,
        );
        assert!(s.windows >= 6, "{s:?}");
        assert!(
            s.samples as f64 >= SAMPLES_PER_WINDOW_MIN * s.windows as f64,
            "{s:?}"
        );
        assert!(s.median_px <= MEDIAN_MAX_PX, "{s:?}");
        assert!(s.within_1px >= WITHIN_1PX_MIN, "{s:?}");
        assert!(s.beyond_3px <= BEYOND_3PX_MAX, "{s:?}");
        assert!(s.sigma_px <= SIGMA_MAX_PX, "{s:?}");
        assert!(s.mean_dx_px.abs() <= MEAN_OFFSET_MAX_PX, "{s:?}");
    }
}

// Bounds from what the committed models measured here (the printout, session 20: 40 windows of the
// paper scenario, 10 spans × 2 stations × 2 seeds): fp32 64.2 samples per window, median 0.68 px,
// robust σ 0.90 px, 76.4 % within 1 px, 14.4 % beyond 3 px, mean column offset +0.07 px; int8 62.0,
// 0.68 px, 0.91 px, 77.1 %, 13.3 %, +0.08 px. The far ones are on roof and field edges, tower members
// and road markings (conductor-like lines the net marks), which the ground would gate against the
// projected curves. Asserted with some room.
const SAMPLES_PER_WINDOW_MIN: f64 = 40.0;
const MEDIAN_MAX_PX: f64 = 0.9;
const SIGMA_MAX_PX: f64 = 1.2;
const WITHIN_1PX_MIN: f64 = 0.65;
const BEYOND_3PX_MAX: f64 = 0.2;
const MEAN_OFFSET_MAX_PX: f64 = 0.25;
