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
