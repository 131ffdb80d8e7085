//! The whole geometric solve on seeded synthetic surveys with stated noise (centroid σ 0.5 px, RTK σ 2 cm
//! horizontal / 3 cm vertical, attitude σ 0.03°, a constant camera-frame attitude bias of (0.5°, −0.4°, 0.3°),
//! 0.3 false detections per frame, two passes flown back and forth), the paper's forward-oblique pass with an
//! unreported boresight flown one way and out and back, and its bad-input errors.

mod geometry_scene;

use geometry_scene::{SceneParams, generate};
use nalgebra::{Vector2, Vector3};
use sagscope_companion::ba::survey::MAX_BIAS_KNOTS;
use sagscope_companion::config::{GroundSettings, SURVEY_GROUND_TOML, SolveSettings};
use sagscope_companion::geometry::Pose;
use sagscope_companion::ledger::LedgerEnu;
use sagscope_companion::solve::{
    Detection, SolveConfig, SolveError, SurveySolution, centroid_share_of_ray, detection_flags,
    solve_survey,
};
use sagscope_companion::triangulate::{TriangulationGates, View, triangulate};

/// Nearest truth for each estimate: (estimate index, truth index, distance).
fn matches(
    sol: &SurveySolution,
    truth: &[(usize, usize, Vector3<f64>)],
) -> Vec<(usize, usize, f64)> {
    sol.spacers
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let (j, d) = truth
                .iter()
                .enumerate()
                .map(|(j, t)| (j, (t.2 - s.position_m).norm()))
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .unwrap();
            (i, j, d)
        })
        .collect()
}

#[test]
fn bundle_adjustment_recovers_spacers_and_beats_raw_priors() {
    let scene = generate(&SceneParams::small());
    let cfg = SolveConfig::default();
    let sol = solve_survey(&scene.input, &cfg).unwrap();
    println!("{:?}", sol.stats);
    // Every one of the 14 spacers found once, in the right span and phase.
    assert_eq!(sol.spacers.len(), scene.truth.len(), "{:?}", sol.stats);
    let m = matches(&sol, &scene.truth);
    let mut seen: Vec<usize> = m.iter().map(|x| x.1).collect();
    seen.sort_unstable();
    seen.dedup();
    assert_eq!(seen.len(), scene.truth.len());
    for &(i, j, _) in &m {
        let s = &sol.spacers[i];
        assert_eq!(
            (s.span, s.phase),
            (scene.truth[j].0, scene.truth[j].1),
            "spacer {i}"
        );
        assert_eq!(s.phase_name.as_deref(), Some(["L", "R"][s.phase]));
        assert!(s.n_views >= 6, "spacer {i}: {} views", s.n_views);
    }
    let ba_rms = (m.iter().map(|x| x.2 * x.2).sum::<f64>() / m.len() as f64).sqrt();
    // Raw pose priors alone, same detections: triangulate every spacer's observations.
    let by_seq = |seq: u32| scene.input.keyframes.iter().find(|k| k.seq == seq).unwrap();
    let mut raw_sq = 0.0;
    let gates = TriangulationGates {
        max_reprojection_px: 1e6,
        ..TriangulationGates::default()
    };
    for &(i, j, _) in &m {
        let views: Vec<View> = sol.spacers[i]
            .observations
            .iter()
            .map(|&(seq, d)| {
                let kf = by_seq(seq);
                View {
                    pose: Pose {
                        world_from_camera: kf.world_from_camera,
                        centre_m: kf.centre_m,
                    },
                    observed_px: kf.detections[d].centroid_px,
                }
            })
            .collect();
        let raw = triangulate(&scene.input.camera, &views, &gates).unwrap();
        raw_sq += (raw.position_m - scene.truth[j].2).norm_squared();
    }
    let raw_rms = (raw_sq / m.len() as f64).sqrt();
    println!("spacer RMS error: bundle-adjusted {ba_rms:.4} m, raw priors {raw_rms:.4} m");
    assert!(ba_rms > 0.0 && ba_rms < 0.05, "BA RMS {ba_rms}");
    assert!(raw_rms > 3.0 * ba_rms, "raw {raw_rms} vs BA {ba_rms}");
    assert!(sol.stats.reprojection_rms_px < 1.0, "{:?}", sol.stats);
    // The boresight correction undoes the simulated bias.
    let bias = nalgebra::UnitQuaternion::from_scaled_axis(SceneParams::small().attitude_bias_rad);
    let residual_deg = (bias * sol.boresight_correction).angle().to_degrees();
    assert!(residual_deg < 0.05, "boresight residual {residual_deg}°");
    // Covariances: positive, and the predicted σ is the size of the actual error.
    let predicted: f64 = (sol
        .spacers
        .iter()
        .map(|s| s.covariance_m2.trace())
        .sum::<f64>()
        / sol.spacers.len() as f64)
        .sqrt();
    assert!(
        predicted > 0.2 * ba_rms && predicted < 5.0 * ba_rms,
        "σ {predicted} vs rms {ba_rms}"
    );
}

/// Share of false detections in a scene: its detections less those of the same scene without false ones.
fn false_share(scene: &geometry_scene::Scene, p: &SceneParams) -> f64 {
    let total: usize = scene
        .input
        .keyframes
        .iter()
        .map(|k| k.detections.len())
        .sum();
    let clean = generate(&SceneParams {
        false_per_frame: 0.0,
        conductor_false_per_frame: 0.0,
        ..p.clone()
    });
    let real: usize = clean
        .input
        .keyframes
        .iter()
        .map(|k| k.detections.len())
        .sum();
    (total - real) as f64 / total as f64
}

#[test]
fn association_survives_clutter_and_conductor_false_detections() {
    // Two phases in view; random clutter (half with conductor support) and false detections on the
    // conductors themselves, for three seeds and two false-detection levels.
    for (seed, clutter, on_conductor) in [(3, 1.0, 0.3), (5, 1.0, 0.6), (11, 2.0, 1.0)] {
        let p = SceneParams {
            false_per_frame: clutter,
            conductor_false_per_frame: on_conductor,
            seed,
            ..SceneParams::small()
        };
        let scene = generate(&p);
        let share = false_share(&scene, &p);
        let sol = solve_survey(&scene.input, &SolveConfig::default()).unwrap();
        let m = matches(&sol, &scene.truth);
        let worst = m.iter().map(|x| x.2).fold(0.0, f64::max);
        println!(
            "seed {seed}: {:.0} % false detections, {} spacers (truth {}), worst error {worst:.3} m, \
             {} off-curve, {} merged",
            100.0 * share,
            sol.spacers.len(),
            scene.truth.len(),
            sol.stats.n_tracks_off_curve,
            sol.stats.n_tracks_merged
        );
        assert!(share > 0.05, "seed {seed}: only {share} false");
        assert_eq!(
            sol.spacers.len(),
            scene.truth.len(),
            "seed {seed}: {:?}",
            sol.stats
        );
        let mut seen: Vec<usize> = m.iter().map(|x| x.1).collect();
        seen.sort_unstable();
        seen.dedup();
        assert_eq!(
            seen.len(),
            scene.truth.len(),
            "seed {seed}: a spacer found twice"
        );
        assert!(worst < 0.1, "seed {seed}: worst spacer error {worst} m");
        for &(i, j, _) in &m {
            let s = &sol.spacers[i];
            assert_eq!((s.span, s.phase), (scene.truth[j].0, scene.truth[j].1));
        }
    }
}

#[test]
fn unsupported_detections_are_ignored_unless_configured() {
    let p = SceneParams {
        false_per_frame: 2.0,
        seed: 21,
        ..SceneParams::small()
    };
    let scene = generate(&p);
    let strict = solve_survey(&scene.input, &SolveConfig::default()).unwrap();
    let loose = solve_survey(
        &scene.input,
        &SolveConfig {
            require_conductor_support: false,
            ..SolveConfig::default()
        },
    )
    .unwrap();
    // Unsupported clutter is not even considered by default.
    assert!(
        strict.stats.n_detections < loose.stats.n_detections,
        "{} vs {}",
        strict.stats.n_detections,
        loose.stats.n_detections
    );
    assert_eq!(strict.spacers.len(), scene.truth.len());
}

#[test]
fn bad_input_is_a_clear_error() {
    let scene = generate(&SceneParams {
        spans: 1,
        span_length_m: 120.0,
        spacers_per_span: 2,
        ..SceneParams::small()
    });
    let cfg = SolveConfig::default();
    // Empty span list.
    let mut one_tower = scene.input.clone();
    one_tower.ledger = LedgerEnu {
        towers: vec![scene.input.ledger.towers[0].clone()],
    };
    assert_eq!(
        solve_survey(&one_tower, &cfg),
        Err(SolveError::NoSpans { towers: 1 })
    );
    // Duplicated keyframe ids.
    let mut dup = scene.input.clone();
    dup.keyframes[3].seq = dup.keyframes[2].seq;
    assert!(matches!(
        solve_survey(&dup, &cfg),
        Err(SolveError::DuplicateKeyframe { .. })
    ));
    // NaN pose and zero σ.
    let mut nan = scene.input.clone();
    nan.keyframes[5].centre_m.x = f64::NAN;
    assert!(matches!(
        solve_survey(&nan, &cfg),
        Err(SolveError::InvalidKeyframe {
            what: "centre_m",
            ..
        })
    ));
    let mut zero = scene.input.clone();
    zero.keyframes[1].sigma_attitude_rad.y = 0.0;
    assert!(matches!(
        solve_survey(&zero, &cfg),
        Err(SolveError::InvalidKeyframe { .. })
    ));
    // No detections at all.
    let mut none = scene.input.clone();
    for k in &mut none.keyframes {
        k.detections.clear();
    }
    assert!(matches!(
        solve_survey(&none, &cfg),
        Err(SolveError::NoDetections { .. })
    ));
    // A single view of everything: nothing can be triangulated.
    let mut single = scene.input.clone();
    let best = single
        .keyframes
        .iter()
        .max_by_key(|k| k.detections.len())
        .unwrap()
        .clone();
    assert!(best.detections.len() >= 2);
    single.keyframes = vec![best.clone()];
    assert!(matches!(
        solve_survey(&single, &cfg),
        Err(SolveError::NoTracks { .. })
    ));
    // All rays parallel: every keyframe at the same place.
    let mut parallel = scene.input.clone();
    let first = best.clone();
    for (i, k) in parallel.keyframes.iter_mut().enumerate() {
        k.centre_m = first.centre_m;
        k.world_from_camera = first.world_from_camera;
        k.detections = first.detections.clone();
        k.seq = i as u32;
    }
    assert!(matches!(
        solve_survey(&parallel, &cfg),
        Err(SolveError::NoTracks { .. })
    ));
    // An invalid camera.
    let mut cam = scene.input.clone();
    cam.camera.f_px = f64::NAN;
    assert_eq!(solve_survey(&cam, &cfg), Err(SolveError::InvalidCamera));
}

/// The paper scenario's outbound leg (its whole flight until session 4): one pass in one direction, 13 m above
/// the attachments and 1.5 m to the side, the camera pitched 35° below the horizon, keyframes every 5 m; a
/// constant unreported boresight of (0.05°, −0.08°, 0.03°) about the camera axes and 0.02° white attitude noise
/// (reported σ 0.055°, bias included, as the onboard does).
fn forward_oblique_pass() -> SceneParams {
    SceneParams {
        spans: 3,
        span_length_m: 380.0,
        phase_offsets_m: vec![0.0],
        phase_names: vec!["M".into()],
        spacers_per_span: 7,
        sag_m: 10.0,
        attach_height_m: 30.0,
        flight_height_m: 43.0,
        passes_m: vec![1.5],
        gimbal_pitch_deg: -35.0,
        keyframe_spacing_m: 5.0,
        sigma_px: 1.0,
        sigma_position_m: 0.012,
        sigma_attitude_rad: 0.02f64.to_radians(),
        attitude_bias_rad: Vector3::new(
            0.05f64.to_radians(),
            -0.08f64.to_radians(),
            0.03f64.to_radians(),
        ),
        attitude_bias_drift_rad_s: Vector3::zeros(),
        false_per_frame: 0.0,
        conductor_false_per_frame: 0.0,
        poor_share: 0.0,
        poor_score: 0.75,
        poor_sigma_px: 4.0,
        attitude_bias_wander_rad: Vector3::zeros(),
        attitude_bias_wander_period_s: 240.0,
        swing_deg: (0.0, 0.0, 7.0),
        control_sigma_px: None,
        seed: 17,
    }
}

#[test]
fn score_weighting_discounts_poor_detections() {
    // The paper-like pass, with 40 % of the true detections poor (score 0.75, 5 px off instead of 1 px), as the
    // segmenter's low-score ones are. Weighting by score must beat weighing every detection the same, on
    // every seed (measured: 0.107 / 0.115 / 0.105 m uniform, 0.067 / 0.069 / 0.071 m weighted).
    for seed in [17, 18, 19] {
        let p = SceneParams {
            poor_share: 0.4,
            poor_sigma_px: 5.0,
            seed,
            ..forward_oblique_pass()
        };
        let scene = forward_oblique_scene(&p);
        let rms = |cfg: &SolveConfig| {
            let sol = solve_survey(&scene.input, cfg).unwrap();
            let m = matches(&sol, &scene.truth);
            assert_eq!(m.len(), scene.truth.len(), "seed {seed}: {:?}", sol.stats);
            (m.iter().map(|x| x.2 * x.2).sum::<f64>() / m.len() as f64).sqrt()
        };
        let uniform = survey_solve().to_config();
        let uniform_rms = rms(&uniform);
        // The scene's good detections score 0.9: σ × e^1.5 ≈ 4.5 for the poor ones (weight ÷ 20), with the
        // centroid's share of these keyframes' ray variance (0.055° of attitude σ) divided out of the gain.
        let k = &scene.input.keyframes[0];
        let share = centroid_share_of_ray(
            uniform.sigma_centroid_px,
            scene.input.camera.f_px,
            &k.sigma_attitude_rad,
        );
        assert!(share > 0.05 && share < 0.9, "{share}");
        let weighted_rms = rms(&SolveConfig {
            score_sigma: (10.0 / share, 0.9),
            ..uniform
        });
        println!(
            "seed {seed}: spacer RMS uniform {uniform_rms:.4} m, score-weighted {weighted_rms:.4} m"
        );
        assert!(
            weighted_rms < 0.75 * uniform_rms,
            "seed {seed}: {weighted_rms} vs {uniform_rms}"
        );
    }
}

/// Mean vertical error of the recovered spacers against the truth, metres, and how many.
fn mean_up_error(sol: &SurveySolution, truth: &[(usize, usize, Vector3<f64>)]) -> (f64, usize) {
    let m = matches(sol, truth);
    let n = m.len();
    let sum: f64 = m
        .iter()
        .map(|&(i, j, _)| sol.spacers[i].position_m.z - truth[j].2.z)
        .sum();
    (sum / n.max(1) as f64, n)
}

/// Mean vertical error of the recovered spacers of each span, metres.
fn span_up_errors(
    sol: &SurveySolution,
    truth: &[(usize, usize, Vector3<f64>)],
    spans: usize,
) -> Vec<f64> {
    let m = matches(sol, truth);
    (1..=spans)
        .map(|span| {
            let d: Vec<f64> = m
                .iter()
                .filter(|&&(_, j, _)| truth[j].0 == span)
                .map(|&(i, j, _)| sol.spacers[i].position_m.z - truth[j].2.z)
                .collect();
            d.iter().sum::<f64>() / d.len().max(1) as f64
        })
        .collect()
}

/// The survey's solve settings ([`SURVEY_GROUND_TOML`]: boresight refined under a 0.03° prior) without its
/// score cut and score weighting: the clutter of these scenes is scored 0.6, and it is here to test the solve
/// with false detections in it; the scenes' scores are labels, not the segmenter's (the weighting has its own
/// test, `score_weighting_discounts_poor_detections`).
fn survey_solve() -> SolveSettings {
    let mut solve = GroundSettings::from_toml(SURVEY_GROUND_TOML).unwrap().solve;
    let defaults = SolveSettings::default();
    solve.min_score = defaults.min_score;
    solve.score_sigma_gain = defaults.score_sigma_gain;
    solve.score_sigma_full = defaults.score_sigma_full;
    solve
}

/// The forward-oblique scene with the onboard's reported attitude σ (0.055°: noise, bias and gimbal together).
fn forward_oblique_scene(p: &SceneParams) -> geometry_scene::Scene {
    let mut scene = generate(p);
    for k in &mut scene.input.keyframes {
        k.sigma_attitude_rad = Vector3::repeat(0.055f64.to_radians());
    }
    scene
}

#[test]
fn one_direction_forward_oblique_pass_needs_a_bounded_boresight() {
    let survey = survey_solve().to_config();
    assert!(survey.refine_boresight && (survey.sigma_boresight_deg - 0.03).abs() < 1e-12);
    let fixed = SolveConfig {
        refine_boresight: false,
        ..survey.clone()
    };
    let p = forward_oblique_pass();
    let scene = forward_oblique_scene(&p);
    // Without a boresight correction every spacer comes out displaced by the tilt times its viewing distances
    // (about 5 cm here; the paper recording measured −9 cm), and every span alike.
    let sol = solve_survey(&scene.input, &fixed).unwrap();
    let (du_fixed, n) = mean_up_error(&sol, &scene.truth);
    assert_eq!(n, scene.truth.len());
    println!("boresight fixed: mean dU {du_fixed:+.4} m");
    assert!(du_fixed > 0.04, "mean dU {du_fixed}");
    for du in span_up_errors(&sol, &scene.truth, p.spans) {
        assert!(du > 0.03, "span dU {du}");
    }
    // The survey settings estimate it from the one pass and the displacement goes.
    let sol = solve_survey(&scene.input, &survey).unwrap();
    let (du, n) = mean_up_error(&sol, &scene.truth);
    assert_eq!(n, scene.truth.len());
    let per_span = span_up_errors(&sol, &scene.truth, p.spans);
    println!("survey settings: mean dU {du:+.4} m, per span {per_span:+.3?}");
    assert!(du.abs() < 0.01 && du.abs() < 0.2 * du_fixed, "mean dU {du}");
    assert!(per_span.iter().all(|d| d.abs() < 0.02), "{per_span:?}");
    // The sag-relevant tilt (about the camera x axis) is recovered: reported = truth ∘ bias.
    let tilt_mrad = sol.boresight_correction.scaled_axis().x * 1e3;
    let truth_mrad = -p.attitude_bias_rad.x * 1e3;
    assert!(
        (tilt_mrad - truth_mrad).abs() < 0.2,
        "tilt {tilt_mrad} vs {truth_mrad} mrad"
    );

    // With false detections on the conductor, a loose 3° prior lets the correction wander about the flight
    // line (a rotation the images of one straight pass cannot see) to several times the true boresight
    // (1.7 mrad); the survey's 0.03° prior keeps it within that (the unseen part shrinks towards zero).
    let clutter = SceneParams {
        false_per_frame: 0.6,
        conductor_false_per_frame: 0.6,
        ..forward_oblique_pass()
    };
    let scene = forward_oblique_scene(&clutter);
    let truth_q = nalgebra::UnitQuaternion::from_scaled_axis(clutter.attitude_bias_rad);
    let loose = solve_survey(&scene.input, &SolveConfig::default()).unwrap();
    let tight = solve_survey(&scene.input, &survey).unwrap();
    let off_mrad = |s: &SurveySolution| (truth_q * s.boresight_correction).angle() * 1e3;
    println!(
        "clutter: boresight error {:.2} mrad (3° prior), {:.2} mrad (survey)",
        off_mrad(&loose),
        off_mrad(&tight)
    );
    assert!(off_mrad(&loose) > 3.0, "{}", off_mrad(&loose));
    assert!(
        off_mrad(&tight) < 1.5 && off_mrad(&tight) < 0.5 * off_mrad(&loose),
        "{}",
        off_mrad(&tight)
    );
    let (du, _) = mean_up_error(&tight, &scene.truth);
    assert!(du.abs() < 0.015, "clutter: mean dU {du}");
}

/// The paper scenario's flight plan since session 4: out along the line and back on the other side. A camera
/// tilt nobody calibrated (0.3° about the camera x axis, with the paper's other boresight components) drifting
/// by 0.0005°/s (2 mrad over the out-and-back flight), with clutter on and off the conductors, solved with a
/// prior loose enough to admit it (1°).
/// Flown one way, the drift and the false detections leave a common vertical error in every span; flown out
/// and back, the two viewing directions pin the tilt down.
#[test]
fn out_and_back_passes_pin_down_a_drifting_tilt() {
    let mut cfg = survey_solve().to_config();
    cfg.sigma_boresight_deg = 1.0;
    let one_way = SceneParams {
        attitude_bias_rad: Vector3::new(
            0.3f64.to_radians(),
            -0.08f64.to_radians(),
            0.03f64.to_radians(),
        ),
        attitude_bias_drift_rad_s: Vector3::new(0.0005f64.to_radians(), 0.0, 0.0),
        false_per_frame: 0.3,
        conductor_false_per_frame: 0.3,
        ..forward_oblique_pass()
    };
    let out_and_back = SceneParams {
        passes_m: vec![1.5, -1.5],
        ..one_way.clone()
    };
    let mut worst = [0.0f64; 2];
    for (k, p) in [&one_way, &out_and_back].into_iter().enumerate() {
        let scene = forward_oblique_scene(p);
        let sol = solve_survey(&scene.input, &cfg).unwrap();
        let (du, n) = mean_up_error(&sol, &scene.truth);
        let per_span = span_up_errors(&sol, &scene.truth, p.spans);
        println!(
            "passes {:?}: {n} spacers of {}, mean dU {du:+.4} m, per span {per_span:+.3?}",
            p.passes_m,
            scene.truth.len()
        );
        assert_eq!(n, scene.truth.len(), "every spacer once, no ghost");
        worst[k] = per_span.iter().fold(0.0, |m, d| m.max(d.abs()));
    }
    println!(
        "worst span |dU|: one way {:.4} m, out and back {:.4} m",
        worst[0], worst[1]
    );
    assert!(worst[0] > 0.025, "one way {}", worst[0]);
    assert!(
        worst[1] < 0.01 && worst[1] < 0.25 * worst[0],
        "out and back {}",
        worst[1]
    );
}

/// The σ the solve carries for an unmodelled slow attitude bias (`attitude_bias_in_sigma`) is the spacers'
/// real response to one: turn the reported attitude of every keyframe in one bias window by 1σ of the bias
/// (0.05° about the camera x axis, the paper IMU's) and solve again: every spacer moves by what its
/// first-order shift said (the adjustment's response, pose priors, boresight and the other tracks included),
/// within 5 % or 0.5 mm; the ones the window sees move most, the others only through the shared boresight.
#[test]
fn the_attitude_bias_shift_in_the_sigma_is_what_a_turned_window_does() {
    let cfg = SolveConfig {
        attitude_bias_in_sigma: true,
        ..survey_solve().to_config()
    };
    let p = SceneParams {
        attitude_bias_rad: Vector3::zeros(),
        ..forward_oblique_pass()
    };
    let scene = forward_oblique_scene(&p);
    let base = solve_survey(&scene.input, &cfg).unwrap();
    assert!(
        base.spacers
            .iter()
            .all(|s| !s.attitude_bias_shifts_m.is_empty())
    );
    // The window of the middle span's middle spacer, by its first view.
    let window_s = cfg.attitude_bias_tau_s / sagscope_companion::solve::BIAS_WINDOWS_PER_TAU;
    let mid = &base.spacers[base.spacers.len() / 2];
    let seq = mid.observations[0].0;
    let kf = scene.input.keyframes.iter().find(|k| k.seq == seq).unwrap();
    let window = (kf.capture_time_us as f64 * 1e-6 / window_s).floor() as i64;
    let turn = nalgebra::UnitQuaternion::from_axis_angle(
        &Vector3::x_axis(),
        cfg.sigma_attitude_bias_deg.to_radians(),
    );
    let mut turned = scene.input.clone();
    let mut n_turned = 0;
    for k in &mut turned.keyframes {
        if (k.capture_time_us as f64 * 1e-6 / window_s).floor() as i64 == window {
            k.world_from_camera *= turn;
            n_turned += 1;
        }
    }
    assert!(n_turned >= 2, "{n_turned} keyframes in window {window}");
    let moved = solve_survey(&turned, &cfg).unwrap();
    let mut checked = 0;
    for s in &base.spacers {
        let Some((_, m)) = s.attitude_bias_shifts_m.iter().find(|(w, _)| *w == window) else {
            continue;
        };
        let predicted = m.column(0).into_owned();
        let after = moved
            .spacers
            .iter()
            .min_by(|a, b| {
                (a.position_m - s.position_m)
                    .norm()
                    .total_cmp(&(b.position_m - s.position_m).norm())
            })
            .unwrap();
        let actual = after.position_m - s.position_m;
        println!(
            "spacer {}: predicted {:+.4?} m, re-solved {:+.4?} m",
            s.id,
            predicted.as_slice(),
            actual.as_slice()
        );
        assert!(
            (actual - predicted).norm() < (0.05 * predicted.norm()).max(0.0005),
            "spacer {}: predicted {predicted:?}, actual {actual:?}",
            s.id
        );
        checked += 1;
    }
    assert_eq!(
        checked,
        base.spacers.len(),
        "every spacer responds through the boresight"
    );
    // The spacers the window's keyframes saw take the turn; the rest move an order of magnitude less.
    let seen = |s: &sagscope_companion::solve::SpacerEstimate| {
        s.observations.iter().any(|(q, _)| {
            let k = turned.keyframes.iter().find(|k| k.seq == *q).unwrap();
            (k.capture_time_us as f64 * 1e-6 / window_s).floor() as i64 == window
        })
    };
    let largest = |want: bool| {
        base.spacers
            .iter()
            .filter(|s| seen(s) == want)
            .filter_map(|s| s.attitude_bias_shifts_m.iter().find(|(w, _)| *w == window))
            .map(|(_, m)| m.column(0).norm())
            .fold(0.0, f64::max)
    };
    println!(
        "largest shift: seen {:.4} m, unseen {:.4} m",
        largest(true),
        largest(false)
    );
    assert!(largest(true) > 0.02 && largest(false) < 0.3 * largest(true));
}

/// The out-and-back forward-oblique pass of the paper scenario with a slowly wandering attitude bias (0.5° per
/// axis, period 240 s) on top of `white_deg` of white attitude noise, reported σ √(white² + 0.5²); control
/// points at the attachments (observed with `control_px`) when asked for.
fn wandering_bias_scene(
    white_deg: f64,
    wander_deg: f64,
    control_px: Option<f64>,
) -> geometry_scene::Scene {
    let p = SceneParams {
        passes_m: vec![1.5, -1.5],
        sigma_attitude_rad: white_deg.to_radians(),
        attitude_bias_wander_rad: Vector3::repeat(wander_deg.to_radians()),
        attitude_bias_wander_period_s: 240.0,
        control_sigma_px: control_px,
        ..forward_oblique_pass()
    };
    let mut scene = generate(&p);
    let reported = (white_deg * white_deg + 0.25).sqrt().to_radians();
    for k in &mut scene.input.keyframes {
        k.sigma_attitude_rad = Vector3::repeat(reported);
    }
    scene
}

/// Solves a scene with the survey's settings (bias knots at 30 s, σ 0.5°, τ 120 s when `knots`) and returns the
/// RMS vertical error of the recovered spacers, metres (each against the nearest true spacer; one spacer missed
/// or split in two is allowed: under 0.5° of white attitude noise one is).
fn solve_rms_up(scene: &geometry_scene::Scene, knots: bool) -> (f64, SurveySolution) {
    let cfg = SolveConfig {
        attitude_bias_knot_s: if knots { 30.0 } else { 0.0 },
        sigma_attitude_bias_deg: 0.5,
        attitude_bias_tau_s: 120.0,
        ..survey_solve().to_config()
    };
    let sol = solve_survey(&scene.input, &cfg).unwrap();
    assert!(
        sol.spacers.len().abs_diff(scene.truth.len()) <= 1,
        "{} spacers of {}",
        sol.spacers.len(),
        scene.truth.len()
    );
    (rms_up(&sol, scene), sol)
}

/// RMS vertical error of the recovered spacers, each against the nearest true spacer, metres.
fn rms_up(sol: &SurveySolution, scene: &geometry_scene::Scene) -> f64 {
    let m = matches(sol, &scene.truth);
    (m.iter()
        .map(|&(i, j, _)| (sol.spacers[i].position_m.z - scene.truth[j].2.z).powi(2))
        .sum::<f64>()
        / m.len() as f64)
        .sqrt()
}

/// Control points (`SurveyInput::control_points`): the attachments at the towers, known to 5 cm along the line,
/// 2 cm in height and 30 cm across, observed with a 1.5 px σ wherever a keyframe sees them (seven keyframes per
/// tower and pass). The adjustment keeps their observations and holds them: the observations' residual stays
/// within their σ. Bad control points are clear errors.
#[test]
fn control_points_are_held_and_bad_ones_are_errors() {
    let scene = wandering_bias_scene(0.05, 0.5, Some(1.5));
    let n_obs: usize = scene
        .input
        .control_points
        .iter()
        .map(|c| c.observations.len())
        .sum();
    assert_eq!(scene.input.control_points.len(), 4);
    assert!(n_obs >= 40, "{n_obs} control observations");
    let (_, sol) = solve_rms_up(&scene, true);
    println!(
        "control observations {} of {n_obs} kept, RMS {:.2} px",
        sol.stats.n_control_observations, sol.stats.control_rms_px
    );
    assert_eq!(sol.stats.n_control_observations, n_obs);
    assert!(
        sol.stats.control_rms_px < 1.5,
        "{}",
        sol.stats.control_rms_px
    );
    let (_, plain) = solve_rms_up(&wandering_bias_scene(0.05, 0.5, None), true);
    assert_eq!(plain.stats.n_control_observations, 0);
    assert!(plain.stats.control_rms_px.is_nan());
    // Bad input.
    let bad = |edit: &dyn Fn(&mut sagscope_companion::solve::ControlPoint)| {
        let mut input = scene.input.clone();
        edit(&mut input.control_points[1]);
        solve_survey(&input, &survey_solve().to_config()).unwrap_err()
    };
    let is_control_error = |e: SolveError| matches!(e, SolveError::InvalidControlPoint { ref name, .. } if name == "T2/M");
    assert!(is_control_error(bad(&|c| c.position_m.x = f64::NAN)));
    assert!(is_control_error(bad(&|c| c.covariance_m2[(2, 2)] = -1.0)));
    assert!(is_control_error(bad(&|c| c.sigma_px = 0.0)));
    assert!(is_control_error(bad(&|c| c.observations[0].0 = 999_999)));
    assert!(is_control_error(bad(
        &|c| c.observations[0].1.y = f64::INFINITY
    )));
}

/// What a wandering attitude bias does to the spacers, and what holds it (seeded, measured): under 0.05° of
/// white attitude noise the bias knots (`attitude_bias_knot_s` 30 s, σ 0.5°, τ 120 s) estimate it from the
/// spacers of the two passes and halve the height error (2.3 → 1.1 cm RMS), control points adding nothing.
/// Under the harsh IMU's 0.5° of white noise the bias nearly triples the error of the white noise alone (1.9 →
/// 5.5 cm RMS), and neither the knots nor control points at every tower — even observed to 0.3 px — bring it
/// back (5.5–5.9 cm): the few keyframes that see an attachment pin their own attitude, but telling the bias
/// from 0.5° of white noise takes many keyframes, and the rest see no known point. Known points at the towers
/// are not what the harsh scenario needs; a test to change when something does.
#[test]
fn a_wandering_bias_under_white_attitude_noise() {
    // Quiet IMU: the knots hold the bias.
    let (none, _) = solve_rms_up(&wandering_bias_scene(0.05, 0.5, None), false);
    let (knots, _) = solve_rms_up(&wandering_bias_scene(0.05, 0.5, None), true);
    let (both, _) = solve_rms_up(&wandering_bias_scene(0.05, 0.5, Some(1.5)), true);
    println!("white 0.05°: RMS dU {none:.4} m, knots {knots:.4} m, knots + control {both:.4} m");
    assert!(knots < 0.6 * none, "{knots} vs {none}");
    assert!((both - knots).abs() < 0.2 * knots, "{both} vs {knots}");
    // Harsh IMU: nothing here holds it.
    let (white_only, _) = solve_rms_up(&wandering_bias_scene(0.5, 0.0, None), false);
    let (biased, _) = solve_rms_up(&wandering_bias_scene(0.5, 0.5, None), false);
    let (knots, _) = solve_rms_up(&wandering_bias_scene(0.5, 0.5, None), true);
    let (control, _) = solve_rms_up(&wandering_bias_scene(0.5, 0.5, Some(0.3)), true);
    println!(
        "white 0.5°: RMS dU {white_only:.4} m without the bias, {biased:.4} m with it, knots {knots:.4} m, \
         knots + control (0.3 px) {control:.4} m"
    );
    assert!(biased > 2.0 * white_only, "{biased} vs {white_only}");
    for (what, rms) in [("knots", knots), ("knots + control", control)] {
        assert!(
            rms > 0.8 * biased,
            "{what} {rms} vs {biased}: the bias is held now; update the doc"
        );
    }
}

/// The bias knots at their cap ([`MAX_BIAS_KNOTS`]: knots 2 s apart over the scene's ≈ 230 s) solve on a test
/// thread's 2 MB stack (session 30's fixed-size shared block overflowed it at 64 knots) and hold the bias as
/// the 30-s knots do: the quiet-IMU scene of `a_wandering_bias_under_white_attitude_noise`.
#[test]
fn bias_knots_at_their_cap_solve_and_hold_the_bias() {
    let scene = wandering_bias_scene(0.05, 0.5, None);
    let (none, _) = solve_rms_up(&scene, false);
    let (knots30, _) = solve_rms_up(&scene, true);
    let cfg = SolveConfig {
        attitude_bias_knot_s: 2.0,
        sigma_attitude_bias_deg: 0.5,
        attitude_bias_tau_s: 120.0,
        ..survey_solve().to_config()
    };
    let span_s = scene.input.keyframes.last().unwrap().capture_time_us as f64 * 1e-6;
    assert!(
        span_s / 2.0 > MAX_BIAS_KNOTS as f64,
        "{span_s} s: the cap is not reached"
    );
    let capped = rms_up(&solve_survey(&scene.input, &cfg).unwrap(), &scene);
    println!(
        "RMS dU: no knots {none:.4} m, 30 s {knots30:.4} m, {MAX_BIAS_KNOTS} knots {capped:.4} m"
    );
    assert!(capped < 0.6 * none, "{capped} vs {none}");
    assert!(
        (capped - knots30).abs() < 0.3 * knots30,
        "{capped} vs {knots30}"
    );
}

/// What the wind swing does to the spacers (the harsh scenario's 3 ± 4° about the chord, 7 s period; truth in
/// still air), on the paper's out-and-back pass under the paper IMU (0.02° white, no bias), seeded: the
/// spacers move during their tracks, so the adjustment places them off their still-air position, and high on
/// average (a swung point rises by `d (1 − cos φ)`): RMS height error 0.6 cm in still air, 1.5 cm under a
/// steady 3° swing, 5.0 cm under 3 ± 4°, every span's mean 4–6 cm high (a sag 0.4–0.6 % too small). Nothing in
/// the solve models the swing; this is the test bed for that.
#[test]
fn wind_swing_moves_the_spacers_up() {
    let run = |swing_deg| {
        let p = SceneParams {
            passes_m: vec![1.5, -1.5],
            swing_deg,
            ..forward_oblique_pass()
        };
        let scene = forward_oblique_scene(&p);
        let (rms, sol) = solve_rms_up(&scene, false);
        let per_span = span_up_errors(&sol, &scene.truth, p.spans);
        println!("swing {swing_deg:?}: RMS dU {rms:.4} m, per span {per_span:+.3?}");
        (rms, per_span)
    };
    let (still, _) = run((0.0, 0.0, 7.0));
    let (steady, _) = run((3.0, 0.0, 7.0));
    let (swinging, per_span) = run((3.0, 4.0, 7.0));
    assert!(still < 0.01, "{still}");
    assert!(steady < 0.025 && steady > still, "{steady}");
    assert!(swinging > 3.0 * steady, "{swinging} vs {steady}");
    assert!(per_span.iter().all(|d| *d > 0.015), "{per_span:?}");
}

/// RMS over the matched spacers of the error of their distance from the still-air chord (towers' attachment
/// line at the phase's offset): what a swing about the chord leaves unchanged, so the truth's still-air drop
/// is the reference; and the RMS height error.
fn rms_drop_and_up(sol: &SurveySolution, scene: &geometry_scene::Scene) -> (f64, f64) {
    let m = matches(sol, &scene.truth);
    let (mut drop2, mut up2) = (0.0, 0.0);
    for &(i, j, _) in &m {
        let (span, _, truth) = scene.truth[j];
        let (a, b) = scene.input.ledger.chord_above(span, &truth).unwrap();
        let axis = (b - a).normalize();
        let dist = |x: &Vector3<f64>| {
            let r = x - a;
            (r - axis * r.dot(&axis)).norm()
        };
        let x = sol.spacers[i].position_m;
        drop2 += (dist(&x) - dist(&truth)).powi(2);
        up2 += (x.z - truth.z).powi(2);
    }
    let n = m.len().max(1) as f64;
    ((drop2 / n).sqrt(), (up2 / n).sqrt())
}

/// The harsh scenario's swing (3 ± 4° about the chord, 7 s, every span in its own phase) under the paper's
/// IMU, out and back: held fixed, a spacer's views disagree by up to ±0.7 m sideways, the first triangulation
/// keeps about 40 % of them and the adjustment places the spacers 2.9 cm (RMS) off their still-air distance
/// from the chord. With a swing per keyframe ([`SolveConfig::sigma_swing_deg`]) every view is kept and that
/// error is the still-air scene's (0.6 cm); the heights keep the mean blow-out's lift (the span fit's tilted
/// plane takes it). With no wind the swing costs nothing.
#[test]
fn a_swing_per_keyframe_follows_the_spacers_round_their_chords() {
    let run = |swing_deg, sigma_swing_deg| {
        let p = SceneParams {
            passes_m: vec![1.5, -1.5],
            swing_deg,
            ..forward_oblique_pass()
        };
        let scene = forward_oblique_scene(&p);
        let cfg = SolveConfig {
            sigma_swing_deg,
            ..survey_solve().to_config()
        };
        let sol = solve_survey(&scene.input, &cfg).unwrap();
        assert_eq!(sol.spacers.len(), scene.truth.len());
        let (drop, up) = rms_drop_and_up(&sol, &scene);
        println!(
            "swing {swing_deg:?}, modelled σ {sigma_swing_deg}°: {} views, RMS error of the distance from the chord {drop:.4} m, RMS dU {up:.4} m",
            sol.stats.n_associated
        );
        (drop, up, sol.stats.n_associated)
    };
    let windy = (3.0, 4.0, 7.0);
    let still = run((0.0, 0.0, 7.0), 0.0);
    let fixed = run(windy, 0.0);
    let swung = run(windy, 5.0);
    let calm = run((0.0, 0.0, 7.0), 5.0);
    assert!(
        fixed.0 > 0.02 && fixed.2 * 2 < still.2,
        "{fixed:?} vs {still:?}"
    );
    assert!(swung.0 < 0.008 && swung.2 + 30 > still.2, "{swung:?}");
    assert!(swung.1 < 0.5 * fixed.1, "{swung:?} vs {fixed:?}");
    assert!(calm.0 < 1.2 * still.0 + 0.001, "{calm:?} vs {still:?}");
}

/// RMS of the adjusted − true attitude about the camera's x axis (the tilt that moves spacer heights) over the
/// keyframes, about its mean (the boresight takes the mean), milliradians.
fn tilt_rms_mrad(sol: &SurveySolution, scene: &geometry_scene::Scene) -> f64 {
    let tilts: Vec<f64> = sol
        .poses
        .iter()
        .filter_map(|p| {
            let k = scene.input.keyframes.iter().position(|k| k.seq == p.seq)?;
            Some(
                (scene.true_attitudes[k].inverse() * p.world_from_camera)
                    .scaled_axis()
                    .x,
            )
        })
        .collect();
    let mean = tilts.iter().sum::<f64>() / tilts.len() as f64;
    (tilts.iter().map(|t| (t - mean).powi(2)).sum::<f64>() / tilts.len() as f64).sqrt() * 1e3
}

/// The tie-point tests' scene: the paper geometry (out and back 1.5 m beside the line, 35° down), the paper
/// IMU (0.02° white, a 0.05° bias wandering over 240 s), the survey's bias knots 30 s apart.
fn wandering_tilt_scene() -> (SceneParams, geometry_scene::Scene, SolveConfig) {
    let p = SceneParams {
        passes_m: vec![1.5, -1.5],
        attitude_bias_wander_rad: Vector3::repeat(0.05f64.to_radians()),
        attitude_bias_wander_period_s: 240.0,
        ..forward_oblique_pass()
    };
    let scene = forward_oblique_scene(&p);
    let cfg = SolveConfig {
        attitude_bias_knot_s: 30.0,
        sigma_attitude_bias_deg: 0.05,
        attitude_bias_tau_s: 120.0,
        ..survey_solve().to_config()
    };
    (p, scene, cfg)
}

/// A mismatched tie track slides along the image (on rendered paper frames with the true poses the onboard
/// tracker's bad tracks drifted several px from end to end, `firmware/examples/ties_on_frames.rs`). The strict
/// gate drops such a track whole: keeping the observations of its middle that pass the gate would keep up to
/// the gate's width of slide in the attitudes. Every fifth track slid ±5 px across its own image motion.
#[test]
fn a_sliding_tie_track_is_dropped_whole() {
    const TRACK_LEN: usize = 6;
    let (p, mut scene, cfg) = wandering_tilt_scene();
    geometry_scene::add_tie_tracks(&mut scene, 8, TRACK_LEN, 0.5, p.seed);
    let clean = solve_survey(&scene.input, &cfg).unwrap();
    let mut slid = scene.input.clone();
    let (mut n_slid, mut n_slid_obs) = (0usize, 0usize);
    for t in slid.tie_tracks.iter_mut().step_by(5) {
        let n = t.observations.len();
        if n < 5 {
            continue;
        }
        let along = (t.observations[n - 1].1 - t.observations[0].1).normalize();
        let across = Vector2::new(-along.y, along.x);
        for (i, (_, px)) in t.observations.iter_mut().enumerate() {
            *px += across * (10.0 * i as f64 / (n - 1) as f64 - 5.0);
        }
        n_slid += 1;
        n_slid_obs += n;
    }
    let with = solve_survey(&slid, &cfg).unwrap();
    let (tilt_clean, tilt_slid) = (tilt_rms_mrad(&clean, &scene), tilt_rms_mrad(&with, &scene));
    println!(
        "{n_slid} of {} tracks slid ({n_slid_obs} observations): kept tracks {} → {}, observations {} → {}; \
         tilt RMS {tilt_clean:.3} → {tilt_slid:.3} mrad",
        scene.input.tie_tracks.len(),
        clean.stats.n_tie_tracks,
        with.stats.n_tie_tracks,
        clean.stats.n_tie_observations,
        with.stats.n_tie_observations,
    );
    assert!(n_slid >= 20, "{n_slid}");
    // The clean solve keeps all but a few tracks (noise beyond the gate); the slid ones go, every
    // observation of them, and hardly any other.
    let lost_clean = scene.input.tie_tracks.len() - clean.stats.n_tie_tracks;
    assert!(
        lost_clean * 100 < scene.input.tie_tracks.len(),
        "{lost_clean}"
    );
    assert!(
        with.stats.n_tie_tracks <= clean.stats.n_tie_tracks - n_slid + lost_clean
            && with.stats.n_tie_tracks + lost_clean + n_slid >= clean.stats.n_tie_tracks,
        "{} of {} kept",
        with.stats.n_tie_tracks,
        clean.stats.n_tie_tracks
    );
    assert!(
        with.stats.n_tie_observations + n_slid_obs
            <= clean.stats.n_tie_observations + TRACK_LEN * lost_clean
    );
    assert!(
        tilt_slid < 1.1 * tilt_clean,
        "tilt {tilt_slid} vs {tilt_clean}"
    );
}

/// Tie points (`SurveyInput::tie_tracks`: ground features the onboard tracks over keyframes) hold the tilt
/// that a slowly wandering IMU bias leaves in every keyframe and the spacers cannot see (docs/accuracy.md,
/// sessions 22–24): the paper geometry (out and back 1.5 m beside the line, 35° down), the paper IMU (0.02°
/// white, a 0.05° bias wandering over 240 s), the survey's bias knots. Eight new tie points a keyframe at
/// 0.5 px, tracked over up to six keyframes. Wrong tie tracks are clear errors.
#[test]
fn tie_points_hold_a_wandering_tilt() {
    let (p, mut scene, cfg) = wandering_tilt_scene();
    let without = solve_survey(&scene.input, &cfg).unwrap();
    geometry_scene::add_tie_tracks(&mut scene, 8, 6, 0.5, p.seed);
    let n_obs: usize = scene
        .input
        .tie_tracks
        .iter()
        .map(|t| t.observations.len())
        .sum();
    let with = solve_survey(&scene.input, &cfg).unwrap();
    let off = solve_survey(
        &scene.input,
        &SolveConfig {
            tie_points: false,
            ..cfg.clone()
        },
    )
    .unwrap();
    let (up0, up1) = (rms_up(&without, &scene), rms_up(&with, &scene));
    let (tilt0, tilt1) = (
        tilt_rms_mrad(&without, &scene),
        tilt_rms_mrad(&with, &scene),
    );
    println!(
        "{} tie tracks, {n_obs} observations ({} kept, {:.2} px RMS): RMS dU {up0:.4} → {up1:.4} m, \
         tilt RMS {tilt0:.3} → {tilt1:.3} mrad",
        scene.input.tie_tracks.len(),
        with.stats.n_tie_observations,
        with.stats.tie_rms_px
    );
    assert_eq!(
        without.spacers, off.spacers,
        "tie_points = false leaves them out"
    );
    assert_eq!(off.stats.n_tie_observations, 0);
    assert!(with.stats.n_tie_observations > n_obs * 9 / 10);
    // 0.5 px a coordinate: 0.71 px a residual before the fit takes its share.
    assert!(with.stats.tie_rms_px < 0.75, "{}", with.stats.tie_rms_px);
    assert!(tilt1 < 0.6 * tilt0, "tilt {tilt1} vs {tilt0}");
    assert!(up1 < 0.8 * up0, "dU {up1} vs {up0}");
    // An observation in no keyframe, a non-finite pixel: errors that name the track.
    for (seq, px) in [
        (999_999, Vector2::new(10.0, 10.0)),
        (0, Vector2::new(f64::NAN, 10.0)),
    ] {
        let mut bad = scene.input.clone();
        bad.tie_tracks[3].observations[1] = (seq, px);
        let err = solve_survey(&bad, &cfg).unwrap_err();
        assert!(
            matches!(err, SolveError::InvalidTieTrack { index: 3, .. }),
            "{err}"
        );
    }
}

/// The strict adjustment weighs the tie points by their own scatter (`SolveConfig::estimate_sigma_tie`): their
/// a-posteriori σ from the loose adjustment's residuals. With ties at 0.25 px a coordinate against the a-priori
/// 1 px the estimate comes out near their noise and the ties hold the tilt better than at the a-priori weight;
/// at the a-priori noise it stays at the a-priori σ (the estimate never exceeds it).
#[test]
fn tie_points_are_weighed_by_their_own_scatter() {
    let (_, _, cfg) = wandering_tilt_scene();
    let fixed = SolveConfig {
        estimate_sigma_tie: false,
        ..cfg.clone()
    };
    for (noise_px, lo, hi) in [(0.25, 0.2, 0.35), (1.0, 0.95, 1.0)] {
        let (p, mut scene, _) = wandering_tilt_scene();
        geometry_scene::add_tie_tracks(&mut scene, 8, 6, noise_px, p.seed);
        let (est, fix) = (
            solve_survey(&scene.input, &cfg).unwrap(),
            solve_survey(&scene.input, &fixed).unwrap(),
        );
        let (tilt_est, tilt_fix) = (tilt_rms_mrad(&est, &scene), tilt_rms_mrad(&fix, &scene));
        let (up_est, up_fix) = (rms_up(&est, &scene), rms_up(&fix, &scene));
        println!(
            "ties at {noise_px} px: σ {:.3} px (RMS {:.3}); tilt RMS {tilt_fix:.3} → {tilt_est:.3} mrad, \
             RMS dU {up_fix:.4} → {up_est:.4} m",
            est.stats.sigma_tie_px, est.stats.tie_rms_px
        );
        assert_eq!(fix.stats.sigma_tie_px, cfg.sigma_tie_px);
        assert!(
            (lo..=hi).contains(&est.stats.sigma_tie_px),
            "{}",
            est.stats.sigma_tie_px
        );
        if noise_px < 0.5 {
            assert!(tilt_est < 0.8 * tilt_fix, "tilt {tilt_est} vs {tilt_fix}");
            assert!(up_est < up_fix, "dU {up_est} vs {up_fix}");
        }
    }
}

/// Detections the frame cuts (`detection_flags::FRAME_CUT`, set onboard where the mask reaches the frame's edge)
/// are dropped by default (`SolveConfig::drop_frame_cut`): their centroid is that of the part in view, pulled
/// inward. Here every spacer detection in the bottom 12 % of the image is moved 5 px up (inward, the median
/// offset of such detections in the survey's frames) and flagged: kept, they move the spacers; dropped, the
/// solve is the one without them.
#[test]
fn detections_the_frame_cuts_are_dropped() {
    let clean = generate(&SceneParams::small());
    let mut cut = clean.input.clone();
    let mut without = clean.input.clone();
    let mut n_cut = 0usize;
    for (k, w) in cut.keyframes.iter_mut().zip(&mut without.keyframes) {
        let near_bottom = |d: &Detection| d.score == 0.9 && d.centroid_px.y > 0.88 * 2160.0;
        w.detections.retain(|d| !near_bottom(d));
        for d in &mut k.detections {
            if near_bottom(d) {
                d.centroid_px.y -= 5.0;
                d.flags |= detection_flags::FRAME_CUT;
                n_cut += 1;
            }
        }
    }
    let cfg = SolveConfig::default();
    assert!(cfg.drop_frame_cut);
    let keep = SolveConfig {
        drop_frame_cut: false,
        ..cfg.clone()
    };
    let reference = solve_survey(&clean.input, &cfg).unwrap();
    let dropped = solve_survey(&cut, &cfg).unwrap();
    let omitted = solve_survey(&without, &cfg).unwrap();
    let kept = solve_survey(&cut, &keep).unwrap();
    let up = |sol: &SurveySolution| mean_up_error(sol, &clean.truth).0;
    let (up_ref, up_drop, up_keep) = (up(&reference), up(&dropped), up(&kept));
    println!(
        "{n_cut} of {} detections cut: mean dU clean {up_ref:+.4} m, cut and dropped {up_drop:+.4} m, \
         cut and kept {up_keep:+.4} m",
        reference.stats.n_detections
    );
    assert!(n_cut > 20, "{n_cut}");
    assert_eq!(
        dropped.stats.n_detections + n_cut,
        reference.stats.n_detections
    );
    assert_eq!(kept.stats.n_detections, reference.stats.n_detections);
    // Dropped is exactly the survey without them.
    assert_eq!(dropped.spacers.len(), clean.truth.len());
    assert_eq!(dropped.spacers.len(), omitted.spacers.len());
    for (a, b) in dropped.spacers.iter().zip(&omitted.spacers) {
        assert!((a.position_m - b.position_m).norm() < 1e-9);
    }
    // Kept, the 5 px move the spacers by centimetres.
    assert!((up_keep - up_ref).abs() > 0.02, "{up_keep} vs {up_ref}");
    assert!((up_drop - up_ref).abs() < 0.5 * (up_keep - up_ref).abs());
}
