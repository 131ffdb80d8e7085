//! The conductors as image curves in the solve (`sagscope_companion::curves`): a seeded forward-oblique scene
//! (`geometry_scene`: two 380 m spans, one phase, the paper's −35° gimbal, two passes 1.5 m either side of
//! the line, white attitude noise per keyframe) whose keyframes also carry centreline samples — points of the
//! true conductor projected with the *true* poses, 0.5 px of noise. The first solve (spacers only) gives the
//! curves; its samples near them become control points; the second solve must hold the keyframes' yaw and
//! roll closer to the truth, and place the spacers no worse.

#[path = "geometry_scene/mod.rs"]
mod geometry_scene;

use geometry_scene::{Rng, Scene, SceneParams, generate};
use nalgebra::{Vector2, Vector3};
use sagscope_companion::curves::{
    CurveConfig, CurveSample, KeyframeSamples, PhaseCurve, control_points,
};
use sagscope_companion::solve::{SolveConfig, SurveySolution, solve_survey};
use sagscope_companion::span::{
    AttachHeight, Attachments, SpanConfig, SpanPoint, SpanResult, fit_span,
};

const SAMPLES_PER_KEYFRAME: usize = 16;

fn params() -> SceneParams {
    SceneParams {
        spans: 2,
        phase_offsets_m: vec![0.0],
        phase_names: vec!["M".into()],
        passes_m: vec![1.5, -1.5],
        gimbal_pitch_deg: -35.0,
        keyframe_spacing_m: 4.75,
        sigma_position_m: 0.005,
        sigma_attitude_rad: 0.05f64.to_radians(),
        attitude_bias_rad: Vector3::zeros(),
        false_per_frame: 0.0,
        seed: 11,
        ..SceneParams::small()
    }
}

/// Up to [`SAMPLES_PER_KEYFRAME`] points of the true conductor in each keyframe's image, ≥ 15 m from the
/// towers, seen with the true pose, with 0.5 px of noise.
fn samples(scene: &Scene, p: &SceneParams) -> Vec<KeyframeSamples> {
    let camera = scene.input.camera;
    let mut rng = Rng::new(p.seed ^ 0x5A3E_15E5);
    let total_m = p.spans as f64 * p.span_length_m;
    scene
        .input
        .keyframes
        .iter()
        .enumerate()
        .map(|(i, kf)| {
            let (q, c) = (scene.true_attitudes[i], scene.true_centres[i]);
            let mut out = Vec::new();
            let mut tries = 0;
            while out.len() < SAMPLES_PER_KEYFRAME && tries < 400 {
                tries += 1;
                let e = c.x + (rng.uniform() - 0.5) * 240.0;
                let s = e.rem_euclid(p.span_length_m);
                if !(0.0..=total_m).contains(&e) || s < 15.0 || s > p.span_length_m - 15.0 {
                    continue;
                }
                let u = s / p.span_length_m;
                let x = Vector3::new(e, 0.0, p.attach_height_m - 4.0 * p.sag_m * u * (1.0 - u));
                let pc = q.inverse_transform_vector(&(x - c));
                let Some(px) = camera
                    .project(&pc)
                    .filter(|px| pc.z > 1.0 && camera.contains(*px))
                else {
                    continue;
                };
                out.push(CurveSample {
                    pixel: px + Vector2::new(rng.normal(), rng.normal()) * 0.5,
                });
            }
            KeyframeSamples {
                seq: kf.seq,
                samples: out,
            }
        })
        .collect()
}

fn fit(scene: &Scene, solution: &SurveySolution, span: usize) -> SpanResult {
    let (a, b) = scene.input.ledger.span_towers(span).unwrap();
    let attach = |t: &sagscope_companion::ledger::TowerEnu| AttachHeight {
        up_m: t.ground_m.z + t.attach_heights_m[0].1,
        sigma_m: 0.05,
    };
    let points: Vec<SpanPoint> = solution
        .spacers
        .iter()
        .filter(|s| s.span == span)
        .map(|s| SpanPoint {
            id: s.id as u64,
            position_m: s.position_m,
            covariance_m2: s.covariance_m2,
        })
        .collect();
    let attachments = Attachments {
        a: Some(attach(a)),
        b: Some(attach(b)),
        tower_a_xy_m: a.ground_m.xy(),
        tower_b_xy_m: b.ground_m.xy(),
    };
    fit_span(&points, &attachments, &SpanConfig::default(), None).unwrap()
}

/// RMS of each spacer's height error, m, and RMS of the keyframes' attitude error about the camera's y and z
/// axes (yaw and roll: what moves a near-vertical conductor image across itself), degrees.
fn errors(scene: &Scene, solution: &SurveySolution) -> (f64, f64) {
    let mut sq = 0.0;
    for s in &solution.spacers {
        let truth = scene
            .truth
            .iter()
            .map(|t| t.2)
            .min_by(|a, b| {
                (a - s.position_m)
                    .norm()
                    .total_cmp(&(b - s.position_m).norm())
            })
            .unwrap();
        sq += (s.position_m.z - truth.z).powi(2);
    }
    let height = (sq / solution.spacers.len() as f64).sqrt();
    let mut att = 0.0;
    for pose in &solution.poses {
        let truth = scene.true_attitudes[pose.seq as usize];
        let e = (truth.inverse() * pose.world_from_camera).scaled_axis();
        att += e.y.powi(2) + e.z.powi(2);
    }
    let attitude = (att / (2.0 * solution.poses.len() as f64))
        .sqrt()
        .to_degrees();
    (height, attitude)
}

#[test]
fn conductor_samples_tie_the_keyframes_to_the_curves() {
    let p = params();
    let scene = generate(&p);
    let cfg = SolveConfig {
        refine_boresight: false,
        ..SolveConfig::default()
    };
    let first = solve_survey(&scene.input, &cfg).unwrap();
    let curves: Vec<PhaseCurve> = (1..=p.spans)
        .map(|span| {
            PhaseCurve::from_span(span as u32, "M", &fit(&scene, &first, span), 15.0, 2.0).unwrap()
        })
        .collect();
    let curve_cfg = CurveConfig {
        subconductors: 1,
        sigma_px: 0.5,
        ..CurveConfig::default()
    };
    let samples = samples(&scene, &p);
    let (points, stats) = control_points(
        &samples,
        &first.poses,
        &scene.input.camera,
        &curves,
        &curve_cfg,
    );
    let mut input = scene.input.clone();
    input.control_points = points;
    let second = solve_survey(&input, &cfg).unwrap();
    let (h1, a1) = errors(&scene, &first);
    let (h2, a2) = errors(&scene, &second);
    let sag = |s: &SurveySolution, span| fit(&scene, s, span).sag_m.unwrap() - p.sag_m;
    println!(
        "samples {stats:?}; kept {} (rms {:.2} px)\nspacer height RMS {:.1} → {:.1} mm; yaw/roll RMS {:.4} → {:.4}°; \
         sag errors {:+.1} {:+.1} → {:+.1} {:+.1} mm",
        second.stats.n_control_observations,
        second.stats.control_rms_px,
        h1 * 1e3,
        h2 * 1e3,
        a1,
        a2,
        sag(&first, 1) * 1e3,
        sag(&first, 2) * 1e3,
        sag(&second, 1) * 1e3,
        sag(&second, 2) * 1e3,
    );
    // Measured (seed 11): 4412 of 4576 samples used; yaw/roll 0.0326 → 0.0265°; spacer heights 6.6 → 6.6 mm;
    // sags +3.3 −1.9 → +4.1 −1.5 mm. The curves hold what turns a near-vertical conductor image across
    // itself; a spacer's height error comes from pitch, which slides that image along itself: unchanged.
    assert!(
        stats.n_used as f64 > 0.9 * stats.n_samples as f64,
        "{stats:?}"
    );
    assert_eq!(second.spacers.len(), first.spacers.len());
    assert!(a2 < 0.9 * a1, "yaw/roll {a1} → {a2}");
    assert!(h2 < 1.05 * h1, "height {h1} → {h2}");
    for span in 1..=p.spans {
        assert!(sag(&second, span).abs() < 0.01, "span {span}");
    }
}

/// The same scene through the ground's real solver (`PipelineSolver`) as stored records: with `[curves]` on the
/// samples make a second solve (its counters in the summary) whose sags stay within 1 cm; with it off, or
/// with samples of keyframes that were never stored, the solve is the spacers-only one.
#[test]
fn the_pipeline_solves_again_with_the_samples() {
    use sagscope_companion::ingest::pipeline::PipelineSolver;
    use sagscope_companion::ingest::solver::SurveySolver;
    use sagscope_companion::store::{
        ConductorSamplesRecord, CurveSampleRecord, DetectionRecord, KeyframeRecord, PoseRecord,
        SessionHeader, SessionKey, SessionRecord,
    };
    use sagscope_protocol::geodesy::Geodetic;

    let p = params();
    let scene = generate(&p);
    let origin = Geodetic::new(30.5, 114.3, 20.0).unwrap();
    let session = SessionRecord {
        id: 1,
        key: SessionKey {
            system_id: 1,
            component_id: 1,
            session_uid: 9,
        },
        first_seen_unix_ms: 0,
        header: SessionHeader {
            session_uid: 9,
            origin,
            camera: scene.input.camera,
            boresight_wxyz: [1.0, 0.0, 0.0, 0.0],
            model_id: 0,
            model_version: "test".into(),
        },
    };
    let keyframes: Vec<KeyframeRecord> = scene
        .input
        .keyframes
        .iter()
        .map(|k| KeyframeRecord {
            epoch: 1,
            frame_id: k.seq,
            capture_time_us: k.capture_time_us,
            pose: Some(PoseRecord {
                position_enu_m: k.centre_m,
                world_from_camera: k.world_from_camera,
                horizontal_sigma_m: k.sigma_position_m.x,
                vertical_sigma_m: k.sigma_position_m.z,
                attitude_sigma_rad: k.sigma_attitude_rad.x,
                gnss_fix_type: 6,
            }),
            detections: k
                .detections
                .iter()
                .map(|d| DetectionRecord {
                    u_px: d.centroid_px.x,
                    v_px: d.centroid_px.y,
                    area_px: f64::from(d.area_px),
                    score: d.score,
                    flags: d.flags,
                })
                .collect(),
        })
        .collect();
    let records = |epoch| -> Vec<ConductorSamplesRecord> {
        samples(&scene, &p)
            .iter()
            .map(|k| ConductorSamplesRecord {
                epoch,
                frame_id: k.seq,
                samples: k
                    .samples
                    .iter()
                    .map(|s| CurveSampleRecord {
                        u_px: s.pixel.x,
                        v_px: s.pixel.y,
                        column: false,
                        weight: 1.0,
                    })
                    .collect(),
            })
            .collect()
    };
    let mut solver = PipelineSolver {
        ledger: geometry_scene::geodetic_ledger(&scene, origin),
        terrain_csv: None,
        reference: Default::default(),
        solve: SolveConfig {
            refine_boresight: false,
            ..SolveConfig::default()
        },
        span: SpanConfig::default(),
        curves: CurveConfig {
            subconductors: 1,
            sigma_px: 0.5,
            ..CurveConfig::default()
        },
        settings_json: serde_json::json!({}),
    };
    let on = solver
        .solve(&session, &keyframes, &records(1), &[])
        .unwrap();
    let c = &on.summary["curve_samples"];
    println!("{}", on.summary);
    assert!(
        c["n_used"].as_f64().unwrap() > 0.9 * c["n_samples"].as_f64().unwrap(),
        "{c}"
    );
    assert_eq!(c["n_kept_in_adjustment"], c["n_used"]);
    assert_eq!(on.spans.len(), p.spans);
    for s in &on.spans {
        assert!((s.sag_m.unwrap() - p.sag_m).abs() < 0.01, "span {}", s.span);
    }
    // Samples under another epoch name no stored keyframe: nothing is used, the spacers-only solve stands.
    let stray = solver
        .solve(&session, &keyframes, &records(2), &[])
        .unwrap();
    assert_eq!(stray.summary["curve_samples"]["n_samples"], 0);
    solver.curves = CurveConfig::default();
    let off = solver
        .solve(&session, &keyframes, &records(1), &[])
        .unwrap();
    assert!(off.summary.get("curve_samples").is_none());
    for (a, b) in off.spans.iter().zip(&stray.spans) {
        assert_eq!(a.sag_m, b.sag_m);
    }
}
