//! Seeded synthetic survey scenes for the geometry tests and the bench: straight spans with parabolic
//! conductors, spacers at even spacing per phase, camera passes flown back and forth above the line (nadir, or
//! tilted forward like the paper's gimbal at −35°), Gaussian centroid / RTK / attitude noise, a constant
//! camera-frame attitude bias, and false detections.

#![allow(dead_code)]

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector2, Vector3};
use sagscope_companion::ledger::{LedgerEnu, Tower, TowerEnu, TowerLedger};
use sagscope_companion::solve::{
    ControlPoint, Detection, FixType, Keyframe, SurveyInput, TieTrack, detection_flags,
};
use sagscope_protocol::camera::CameraModel;
use sagscope_protocol::geodesy::{Geodetic, LocalFrame};

/// SplitMix64 with Box–Muller: small, seeded, reproducible.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// What to generate.
#[derive(Debug, Clone)]
pub struct SceneParams {
    pub spans: usize,
    pub span_length_m: f64,
    /// Horizontal offsets of the phases from the tower line, positive to the right (left to right order).
    pub phase_offsets_m: Vec<f64>,
    pub phase_names: Vec<String>,
    pub spacers_per_span: usize,
    pub sag_m: f64,
    pub attach_height_m: f64,
    pub flight_height_m: f64,
    /// Lateral offsets (positive right of the line) of the passes; passes alternate direction.
    pub passes_m: Vec<f64>,
    /// Camera pitch below the horizon along the direction of travel, degrees (−90 = nadir, −35 = the
    /// paper's forward-oblique gimbal).
    pub gimbal_pitch_deg: f64,
    pub keyframe_spacing_m: f64,
    pub sigma_px: f64,
    pub sigma_position_m: f64,
    pub sigma_attitude_rad: f64,
    /// Constant bias of every reported attitude, rotation vector in the camera frame, radians.
    pub attitude_bias_rad: Vector3<f64>,
    /// Drift of that bias, rotation vector in the camera frame, radians per second of survey time (0: constant).
    pub attitude_bias_drift_rad_s: Vector3<f64>,
    pub false_per_frame: f64,
    /// False detections per frame lying on a conductor (random points of a phase's curve, projected): the
    /// segmenter's typical false positive, which epipolar gating along the line cannot reject.
    pub conductor_false_per_frame: f64,
    /// Share of the true detections that are poor, as the segmenter's low-score ones are: scored
    /// `poor_score` and `poor_sigma_px` off instead of `sigma_px`.
    pub poor_share: f64,
    pub poor_score: f64,
    pub poor_sigma_px: f64,
    /// Amplitude per camera axis of a slow wander of the attitude bias (on top of the constant and the
    /// drift): `a · sin(2π t / period + φ)`, φ = 0, 2.1, 4.2 rad for x, y, z; radians (0: none).
    pub attitude_bias_wander_rad: Vector3<f64>,
    /// Period of that wander, seconds.
    pub attitude_bias_wander_period_s: f64,
    /// Wind swing of every span's conductors about their chord, (mean, amplitude, period s), degrees:
    /// `φ(t) = mean + amplitude · sin(2π t / period + 1.3 · span)`, positive towards +N; the truth stays the
    /// still-air position (as the sim's). Zero amplitude and mean: none.
    pub swing_deg: (f64, f64, f64),
    /// When set, every phase's attachment at every tower is a control point (`SurveyInput::control_points`),
    /// observed in each keyframe that sees it with this σ, pixels.
    pub control_sigma_px: Option<f64>,
    pub seed: u64,
}

impl SceneParams {
    /// One 380 m span, two phases 10 m apart, 7 spacers each, two passes: a test-sized scene.
    pub fn small() -> Self {
        Self {
            spans: 1,
            span_length_m: 380.0,
            phase_offsets_m: vec![-5.0, 5.0],
            phase_names: vec!["L".into(), "R".into()],
            spacers_per_span: 7,
            sag_m: 10.0,
            attach_height_m: 30.0,
            flight_height_m: 45.0,
            passes_m: vec![2.0, -2.0],
            gimbal_pitch_deg: -90.0,
            keyframe_spacing_m: 2.5,
            sigma_px: 0.5,
            sigma_position_m: 0.02,
            sigma_attitude_rad: 0.03f64.to_radians(),
            attitude_bias_rad: Vector3::new(
                0.5f64.to_radians(),
                -0.4f64.to_radians(),
                0.3f64.to_radians(),
            ),
            attitude_bias_drift_rad_s: Vector3::zeros(),
            false_per_frame: 0.3,
            conductor_false_per_frame: 0.0,
            poor_share: 0.0,
            poor_score: 0.75,
            poor_sigma_px: 4.0,
            attitude_bias_wander_rad: Vector3::zeros(),
            attitude_bias_wander_period_s: 240.0,
            swing_deg: (0.0, 0.0, 7.0),
            control_sigma_px: None,
            seed: 7,
        }
    }

    /// The paper-like scenario: about 400 keyframes and 70 spacers (five 380 m spans, two phases, 7 spacers).
    pub fn paper() -> Self {
        Self {
            spans: 5,
            span_length_m: 380.0,
            keyframe_spacing_m: 4.75,
            ..Self::small()
        }
    }
}

/// A generated scene.
pub struct Scene {
    pub input: SurveyInput,
    /// (span from 1, phase index, true position).
    pub truth: Vec<(usize, usize, Vector3<f64>)>,
    /// The true `world_from_camera` of every keyframe, by seq.
    pub true_attitudes: Vec<UnitQuaternion<f64>>,
    /// The true camera centre of every keyframe, by seq.
    pub true_centres: Vec<Vector3<f64>>,
}

/// Camera attitude flying east or west with the optical axis `pitch_deg` below the horizon.
fn camera_attitude(heading_east: bool, pitch_deg: f64) -> UnitQuaternion<f64> {
    // Optical axes: z forward along the pitched axis; x to the right of travel; y = z × x (image down points
    // behind and below).
    let dir = if heading_east { 1.0 } else { -1.0 };
    let (s, c) = pitch_deg.to_radians().sin_cos();
    let z = Vector3::new(dir * c, 0.0, s);
    let x = Vector3::new(0.0, -dir, 0.0);
    let y = z.cross(&x);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[x, y, z],
    )))
}

pub fn generate(p: &SceneParams) -> Scene {
    let camera = CameraModel::phantom4rtk();
    let mut rng = Rng::new(p.seed);
    let towers = (0..=p.spans)
        .map(|i| TowerEnu {
            id: format!("T{}", i + 1),
            ground_m: Vector3::new(i as f64 * p.span_length_m, 0.0, 0.0),
            attach_heights_m: p
                .phase_names
                .iter()
                .map(|n| (n.clone(), p.attach_height_m))
                .collect(),
        })
        .collect();
    let ledger = LedgerEnu { towers };
    let mut truth = Vec::new();
    for span in 1..=p.spans {
        for (phase, off) in p.phase_offsets_m.iter().enumerate() {
            for k in 0..p.spacers_per_span {
                let s = p.span_length_m * (k as f64 + 1.0) / (p.spacers_per_span as f64 + 1.0);
                let u = s / p.span_length_m;
                let z = p.attach_height_m - 4.0 * p.sag_m * u * (1.0 - u);
                // Right of the line (looking east) is south (−N).
                let e = (span - 1) as f64 * p.span_length_m + s;
                truth.push((span, phase, Vector3::new(e, -off, z)));
            }
        }
    }
    // Attachments: (tower, phase) → position; control points when asked for.
    let attachments: Vec<(String, Vector3<f64>)> = (0..=p.spans)
        .flat_map(|i| {
            p.phase_offsets_m
                .iter()
                .zip(&p.phase_names)
                .map(move |(off, name)| {
                    (
                        format!("T{}/{name}", i + 1),
                        Vector3::new(i as f64 * p.span_length_m, -off, p.attach_height_m),
                    )
                })
        })
        .collect();
    let mut control_obs: Vec<Vec<(u32, Vector2<f64>)>> = vec![Vec::new(); attachments.len()];
    // Its own stream: the scene with control points is the scene without them, plus those.
    let mut control_rng = Rng::new(p.seed ^ 0xC0_47_20_1C);
    let total_m = p.spans as f64 * p.span_length_m;
    let mut keyframes = Vec::new();
    let mut true_attitudes = Vec::new();
    let mut true_centres = Vec::new();
    let mut t_us = 0u64;
    for (pass, lateral) in p.passes_m.iter().enumerate() {
        let east = pass % 2 == 0;
        let n = (total_m / p.keyframe_spacing_m).floor() as usize + 1;
        for i in 0..n {
            let along = i as f64 * p.keyframe_spacing_m;
            let e = if east { along } else { total_m - along };
            let centre = Vector3::new(e, -lateral, p.flight_height_m);
            let small =
                Vector3::new(rng.normal(), rng.normal(), rng.normal()) * p.sigma_attitude_rad;
            let truth_q = camera_attitude(east, p.gimbal_pitch_deg);
            let t_s = t_us as f64 * 1e-6;
            let w = std::f64::consts::TAU * t_s / p.attitude_bias_wander_period_s;
            let wander = p.attitude_bias_wander_rad.component_mul(&Vector3::new(
                w.sin(),
                (w + 2.1).sin(),
                (w + 4.2).sin(),
            ));
            let bias = UnitQuaternion::from_scaled_axis(
                p.attitude_bias_rad + p.attitude_bias_drift_rad_s * t_s + wander,
            );
            let reported_q = truth_q * bias * UnitQuaternion::from_scaled_axis(small);
            let reported_c = centre
                + Vector3::new(rng.normal(), rng.normal(), rng.normal() * 1.5) * p.sigma_position_m;
            let seq = keyframes.len() as u32;
            // Where this keyframe's camera sees a point whose ideal (undistorted) image is in the frame.
            let seen = |x: &Vector3<f64>| {
                let pc = truth_q.inverse_transform_vector(&(x - centre));
                let in_view = camera
                    .pinhole(&pc)
                    .is_some_and(|ideal| camera.contains(ideal));
                camera.project(&pc).filter(|_| in_view)
            };
            let mut detections = Vec::new();
            for (span, _, still) in &truth {
                // Swung about the chord (horizontal, at the attachment height) by φ(t).
                let (mean, amp, period) = p.swing_deg;
                let phi = (mean
                    + amp * (std::f64::consts::TAU * t_s / period + 1.3 * *span as f64).sin())
                .to_radians();
                let depth = p.attach_height_m - still.z;
                let x = &Vector3::new(
                    still.x,
                    still.y + depth * phi.sin(),
                    p.attach_height_m - depth * phi.cos(),
                );
                if let Some(px) = seen(x) {
                    // No draw when off, so the scenes without poor detections keep their random streams.
                    let poor = p.poor_share > 0.0 && rng.uniform() < p.poor_share;
                    let sigma = if poor { p.poor_sigma_px } else { p.sigma_px };
                    let noisy = px + Vector2::new(rng.normal(), rng.normal()) * sigma;
                    if camera.contains(noisy) {
                        detections.push(Detection {
                            centroid_px: noisy,
                            score: if poor { p.poor_score } else { 0.9 },
                            area_px: 400,
                            flags: detection_flags::CONDUCTOR_SUPPORT,
                        });
                    }
                }
            }
            if rng.uniform() < p.false_per_frame {
                detections.push(Detection {
                    centroid_px: Vector2::new(rng.uniform() * 3839.0, rng.uniform() * 2159.0),
                    score: 0.6,
                    area_px: 150,
                    // Half of the clutter happens to have conductor pixels nearby.
                    flags: if rng.uniform() < 0.5 {
                        detection_flags::CONDUCTOR_SUPPORT
                    } else {
                        0
                    },
                });
            }
            // Conductor-borne false detections: Poisson-ish count, points of a random phase's curve in view.
            let mut budget = p.conductor_false_per_frame;
            while budget > 0.0 {
                let take = rng.uniform() < budget.min(1.0);
                budget -= 1.0;
                if !take {
                    continue;
                }
                let phase = (rng.next_u64() % p.phase_offsets_m.len() as u64) as usize;
                // Within ±25 m along the line of the camera, on the conductor.
                let e_c = (centre.x + (rng.uniform() - 0.5) * 50.0).clamp(0.0, total_m);
                let s = e_c % p.span_length_m;
                let u = s / p.span_length_m;
                let x = Vector3::new(
                    e_c,
                    -p.phase_offsets_m[phase],
                    p.attach_height_m - 4.0 * p.sag_m * u * (1.0 - u),
                );
                let pc = truth_q.inverse_transform_vector(&(x - centre));
                if let Some(px) = camera.project(&pc).filter(|px| camera.contains(*px)) {
                    detections.push(Detection {
                        centroid_px: px + Vector2::new(rng.normal(), rng.normal()) * p.sigma_px,
                        score: 0.8,
                        area_px: 300,
                        flags: detection_flags::CONDUCTOR_SUPPORT,
                    });
                }
            }
            if let Some(sigma) = p.control_sigma_px {
                for (k, (_, x)) in attachments.iter().enumerate() {
                    if let Some(px) = seen(x) {
                        let noisy =
                            px + Vector2::new(control_rng.normal(), control_rng.normal()) * sigma;
                        control_obs[k].push((seq, noisy));
                    }
                }
            }
            // Shuffle the order so association cannot rely on it.
            for k in (1..detections.len()).rev() {
                let j = (rng.next_u64() % (k as u64 + 1)) as usize;
                detections.swap(k, j);
            }
            keyframes.push(Keyframe {
                seq,
                capture_time_us: t_us,
                centre_m: reported_c,
                world_from_camera: reported_q,
                sigma_position_m: Vector3::new(1.0, 1.0, 1.5) * p.sigma_position_m,
                sigma_attitude_rad: Vector3::repeat(p.sigma_attitude_rad),
                fix_type: FixType::RtkFixed,
                detections,
            });
            true_attitudes.push(truth_q);
            true_centres.push(centre);
            t_us += 500_000;
        }
    }
    Scene {
        input: SurveyInput {
            camera,
            boresight: UnitQuaternion::identity(),
            keyframes,
            ledger,
            control_points: match p.control_sigma_px {
                Some(sigma_px) => attachments
                    .into_iter()
                    .zip(control_obs)
                    .map(|((name, position_m), observations)| ControlPoint {
                        name,
                        position_m,
                        // Along the line and in height as a tower survey gives them; across less well.
                        covariance_m2: Matrix3::from_diagonal(
                            &Vector3::new(0.05, 0.3, 0.02).map(|s| s * s),
                        ),
                        sigma_px,
                        observations,
                    })
                    .collect(),
                None => Vec::new(),
            },
            tie_tracks: Vec::new(),
        },
        truth,
        true_attitudes,
        true_centres,
    }
}

/// The scene's ledger as the ground reads it: towers in geodetic coordinates about `origin`.
pub fn geodetic_ledger(scene: &Scene, origin: Geodetic) -> TowerLedger {
    let frame = LocalFrame::new(origin);
    TowerLedger {
        towers: scene
            .input
            .ledger
            .towers
            .iter()
            .map(|t| Tower {
                id: t.id.clone(),
                ground: frame.to_geodetic(&t.ground_m),
                attach_heights_m: t.attach_heights_m.clone(),
            })
            .collect(),
    }
}

/// Adds tie tracks to a scene (`SurveyInput::tie_tracks`): at every keyframe `per_keyframe` new ground points
/// (where the true rays of random pixels meet the ground, z = 0), each observed with σ `sigma_px` by the true
/// camera in that keyframe and the next ones of its pass while in view, up to `track_len` keyframes — the
/// onboard tracker's output, without its outliers. Its own random stream.
pub fn add_tie_tracks(
    scene: &mut Scene,
    per_keyframe: usize,
    track_len: usize,
    sigma_px: f64,
    seed: u64,
) {
    let mut rng = Rng::new(seed ^ 0x7113_7ACC);
    let camera = scene.input.camera;
    let n = scene.input.keyframes.len();
    let (w, h) = (f64::from(camera.width_px), f64::from(camera.height_px));
    for k in 0..n {
        let (q, c) = (scene.true_attitudes[k], scene.true_centres[k]);
        for _ in 0..per_keyframe {
            let px = Vector2::new(rng.uniform() * (w - 1.0), rng.uniform() * (h - 1.0));
            let Some(ray) = camera.ray(px) else { continue };
            let d = q * ray;
            if d.z > -0.05 {
                continue;
            }
            let x = c + d * (-c.z / d.z);
            let mut observations = Vec::new();
            for j in k..(k + track_len).min(n) {
                // Same pass: the keyframes of a pass are 500 ms apart, a pass turns the camera round.
                if j > k && scene.true_attitudes[j].angle_to(&q) > 0.2 {
                    break;
                }
                let pc =
                    scene.true_attitudes[j].inverse_transform_vector(&(x - scene.true_centres[j]));
                let Some(p) = camera.project(&pc).filter(|p| camera.contains(*p)) else {
                    break;
                };
                let noisy = p + Vector2::new(rng.normal(), rng.normal()) * sigma_px;
                observations.push((scene.input.keyframes[j].seq, noisy));
            }
            if observations.len() >= 3 {
                scene.input.tie_tracks.push(TieTrack { observations });
            }
        }
    }
}
