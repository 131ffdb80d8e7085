//! The whole geometric solve of one survey: span assignment → association of detections into spacer tracks →
//! multi-view triangulation → survey bundle adjustment with pose priors → per-spacer positions with covariance.
//!
//! The types here are plain domain types (nalgebra, f64, local ENU metres about the session origin). The ingest
//! side converts wire packets into [`SurveyInput`]; the span fitter consumes [`SurveySolution::spacers`].

use std::time::Instant;

use nalgebra::{DMatrix, Matrix3, UnitQuaternion, Vector2, Vector3};
use sagscope_protocol::camera::CameraModel;

use crate::associate::curve_gate::{Candidate, CurveGateConfig, Verdict, curve_gate};
use crate::associate::{AssociateError, AssociationConfig, FrameDetections, associate};
use crate::ba::survey::{
    BiasKnots, CAMERA_DIM, Chord, PointPrior, PosePrior, SurveyCamera, SurveyGlobal, SurveyModel,
};
use crate::ba::{
    BundleModel, BundleState, Observation, RobustLoss, SolverOptions, SolverSummary,
    prior_responses, solve,
};
use crate::geometry::Pose;
use crate::ledger::LedgerEnu;
use crate::triangulate::{TriangulationGates, View, triangulate_robust};

/// GNSS fix quality reported with a keyframe (MAVLink `GPS_FIX_TYPE` semantics).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FixType {
    /// No position, or unknown.
    #[default]
    NoFix,
    /// 2D or 3D autonomous fix.
    Autonomous,
    /// DGPS / SBAS.
    Differential,
    /// RTK float.
    RtkFloat,
    /// RTK fixed.
    RtkFixed,
}

impl FixType {
    /// From a MAVLink `GPS_FIX_TYPE` value (0..=8). Unknown values map to [`FixType::NoFix`].
    pub fn from_mavlink(value: u8) -> Self {
        match value {
            2 | 3 => Self::Autonomous,
            4 => Self::Differential,
            5 => Self::RtkFloat,
            6 => Self::RtkFixed,
            _ => Self::NoFix,
        }
    }
}

/// Bit flags of a detection: the wire's bits, passed through unchanged from the keyframe packets.
pub mod detection_flags {
    /// The centroid lies in the 10 % image border (worst lens distortion).
    pub const BORDER: u8 = sagscope_protocol::packets::DETECTION_FLAG_BORDER;
    /// At least n conductor pixels lie within radius R of the centroid (the onboard filter's support test).
    pub const CONDUCTOR_SUPPORT: u8 = sagscope_protocol::packets::DETECTION_FLAG_CONDUCTOR_SUPPORT;
    /// The mask reaches the frame's edge: the frame may cut the spacer, its centroid then lies inward.
    pub const FRAME_CUT: u8 = sagscope_protocol::packets::DETECTION_FLAG_FRAME_CUT;
}

/// One spacer detection in one keyframe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Observed (distorted) centroid, pixels, origin at the centre of the top-left pixel.
    pub centroid_px: Vector2<f64>,
    /// Segmenter confidence 0..=1.
    pub score: f64,
    /// Mask area in input pixels.
    pub area_px: u32,
    /// [`detection_flags`] bits.
    pub flags: u8,
}

/// A keyframe: a camera pose prior and its detections.
#[derive(Debug, Clone, PartialEq)]
pub struct Keyframe {
    /// Onboard keyframe sequence number (unique within a session).
    pub seq: u32,
    /// Capture time, µs of autopilot boot time.
    pub capture_time_us: u64,
    /// Camera centre in the world (ENU) frame, metres.
    pub centre_m: Vector3<f64>,
    /// Rotation taking camera-frame (optical: x right, y down, z forward) vectors into the world (ENU) frame, as
    /// reported (vehicle ∘ gimbal ∘ configured boresight).
    pub world_from_camera: UnitQuaternion<f64>,
    /// 1-σ of the camera centre per axis (E, N, U), metres.
    pub sigma_position_m: Vector3<f64>,
    /// 1-σ of the attitude about each camera axis, radians.
    pub sigma_attitude_rad: Vector3<f64>,
    /// GNSS fix quality.
    pub fix_type: FixType,
    /// Spacer detections.
    pub detections: Vec<Detection>,
}

/// Everything the geometric solve needs.
#[derive(Debug, Clone, PartialEq)]
pub struct SurveyInput {
    /// Camera intrinsics and distortion (the starting point when calibration refinement is on).
    pub camera: CameraModel,
    /// The boresight the onboard already applied (`gimbal-optical nominal ← camera`); informational, the solve
    /// estimates a correction on top of the reported attitudes.
    pub boresight: UnitQuaternion<f64>,
    /// Keyframes in any order (sorted by capture time inside).
    pub keyframes: Vec<Keyframe>,
    /// Towers in the session's ENU frame.
    pub ledger: LedgerEnu,
    /// Points of known position seen in the keyframes (none from the onboard yet; see [`ControlPoint`]).
    pub control_points: Vec<ControlPoint>,
    /// Ground features tracked over keyframes (the onboard's tie points; see [`TieTrack`]).
    pub tie_tracks: Vec<TieTrack>,
}

/// A ground feature tracked over keyframes (`sagscope_firmware::ties`): a point of the adjustment whose
/// position nobody knows. Seen from three or more keyframes a few metres apart, it ties their attitudes to
/// their RTK camera centres, which the spacers alone cannot (docs/accuracy.md, sessions 22–24: the tilt a
/// slowly varying IMU bias leaves in every keyframe). Started where the reported poses triangulate it (the
/// spacers' loose gates), dropped with fewer than `min_views` observations after the strict gate.
#[derive(Debug, Clone, PartialEq)]
pub struct TieTrack {
    /// Observations: keyframe `seq` and the observed (distorted) pixel, one a keyframe.
    pub observations: Vec<(u32, Vector2<f64>)>,
}

/// A point of known position seen in keyframes: a control point, such as a conductor's attachment at a
/// surveyed tower. The adjustment holds it to its known position (within `covariance_m2`) and its image
/// observations tie the attitudes of the keyframes that see it to the ledger — which the spacers cannot do:
/// a slowly varying attitude bias moves every spacer of a pass together, and only a point that does not
/// move with it shows the bias (modelled by [`SolveConfig::attitude_bias_knot_s`]). Measured on synthetic
/// surveys (`companion/tests/geometry_survey.rs`, `a_wandering_bias_under_white_attitude_noise`): under 0.5° of
/// white attitude noise the few keyframes that see the towers do not hold a wandering bias.
#[derive(Debug, Clone, PartialEq)]
pub struct ControlPoint {
    /// Name for messages (e.g. tower and phase).
    pub name: String,
    /// Known position, ENU metres.
    pub position_m: Vector3<f64>,
    /// Covariance of the known position, ENU metres² (large along an axis the ledger does not give).
    pub covariance_m2: Matrix3<f64>,
    /// 1σ of each image observation, pixels.
    pub sigma_px: f64,
    /// Observations: keyframe `seq` and the observed (distorted) pixel.
    pub observations: Vec<(u32, Vector2<f64>)>,
}

/// Loss applied to reprojection residuals.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LossKind {
    /// Plain least squares.
    Squared,
    /// Huber with the given scale in pixels.
    Huber(f64),
    /// Cauchy with the given scale in pixels.
    Cauchy(f64),
}

/// Settings of [`solve_survey`].
#[derive(Debug, Clone, PartialEq)]
pub struct SolveConfig {
    /// 1-σ of a centroid measurement, pixels (whitens the reprojection residuals).
    pub sigma_centroid_px: f64,
    /// Use the tie points ([`SurveyInput::tie_tracks`]) in the adjustment.
    pub tie_points: bool,
    /// A-priori 1σ of a tie-point observation, pixels: the loose adjustment's and the strict gate's (the strict
    /// adjustment's with `estimate_sigma_tie` off).
    pub sigma_tie_px: f64,
    /// Weigh the tie points in the strict adjustment by their own scatter: their a-posteriori σ from the loose
    /// adjustment's residuals (Helmert's variance-component estimate for the group, between
    /// [`MIN_SIGMA_TIE_PX`] and `sigma_tie_px`). `sigma_tie_px` stays the a-priori σ of the loose adjustment
    /// and of the strict gate ([`TIE_GATE_SIGMAS`]).
    pub estimate_sigma_tie: bool,
    /// Robust loss on whitened reprojection residuals (scale in σ units).
    pub loss: LossKind,
    /// Detections with a lower score are ignored.
    pub min_score: f64,
    /// Score weighting: a detection's centroid σ is `sigma_centroid_px · exp(gain · share · (full − score))`, at
    /// least `sigma_centroid_px`, with (`gain`, `full`) = this and `share` its keyframe's
    /// [`centroid_share_of_ray`]; gain 0 weighs every kept detection the same. The
    /// segmenter's centroid error grows steeply as its score falls (held-out tiles, median: 1.1 px at ≥ 0.9,
    /// 1.9 px at 0.8–0.9, 3.6 px at 0.7–0.8, 5.6 px below), so a soft weight keeps the views a hard cut
    /// would drop without letting them pull like the sharp ones.
    pub score_sigma: (f64, f64),
    /// Ignore detections flagged as in the image border.
    pub drop_border: bool,
    /// Ignore detections whose mask reaches the frame's edge (the frame cuts the spacer, so the centroid of the
    /// part in view is not its centre: 1–12 px off on paper seed 4, median 5.3 px, against 0.2–0.3 px whole;
    /// docs/accuracy.md, session 28).
    pub drop_frame_cut: bool,
    /// Ignore detections without the onboard's conductor-support flag (a spacer sits on a conductor).
    pub require_conductor_support: bool,
    /// Triangulation gate: smallest angle between two rays of a track, degrees.
    pub min_ray_angle_deg: f64,
    /// Triangulation gate: smallest depth in front of every camera, metres.
    pub min_depth_m: f64,
    /// Triangulation / association gate: largest reprojection error, pixels.
    pub max_reprojection_px: f64,
    /// Association: largest distance of a spacer from its span's vertical plane, metres.
    pub max_plane_offset_m: f64,
    /// Association: gate on the closest approach of two rays of one spacer, metres.
    pub association_gate_m: f64,
    /// Association: gate between a track's projected seed and a detection, pixels (loose: attitude biases are
    /// only removed by the adjustment).
    pub association_gate_px: f64,
    /// A gap across the span wider than this separates two phases, metres.
    pub phase_gap_m: f64,
    /// Largest sag as a fraction of the span length (the corridor's height window and the curve gate).
    pub max_sag_fraction: f64,
    /// Curve gate: largest vertical distance of a spacer from its phase's conductor curve, metres.
    pub curve_tolerance_m: f64,
    /// Curve gate: largest lateral distance of a spacer from its phase's median offset, metres.
    pub phase_half_width_m: f64,
    /// Curve gate: spacers of one phase closer than this along the span are one spacer, metres.
    pub min_spacer_separation_m: f64,
    /// Nothing this close to a tower (along the span) is a spacer: tower lattice, insulator strings,
    /// suspension clamps and dampers, the segmenter's most persistent false detections, triangulate there
    /// (the sim's end sub-spans are ≥ 0.6 of the inner ones, 20–30 m; real lines keep spacers well clear of
    /// the clamps too), metres.
    pub tower_clearance_m: f64,
    /// Tighten the association's gates to the keyframes' reported attitude accuracy (median σ) and the
    /// centroid σ, [`AssociationConfig::sigma_ray_rad`]; the fixed gates above stay the upper bounds. Off by
    /// default: with an unreported boresight bias (larger than the reported σ) the tight gates lose views
    /// until the second round has corrected it.
    pub adaptive_gates: bool,
    /// σ of the prior on the boresight correction (about zero), degrees.
    pub sigma_boresight_deg: f64,
    /// σ of the prior on focal length and principal point, pixels.
    pub sigma_calibration_px: f64,
    /// A spacer track needs at least this many views.
    pub min_views: usize,
    /// Refine a common boresight correction.
    pub refine_boresight: bool,
    /// Refine focal length and principal point.
    pub refine_calibration: bool,
    /// Refine the focal length only (the principal point row is one with a camera tilt, so it stays).
    pub refine_focal: bool,
    /// Model a slowly varying attitude bias (camera axes) with knots this far apart in time, seconds; 0 turns
    /// it off. The reported attitude σ is taken as the total of the bias and the per-keyframe noise, so the
    /// per-keyframe prior keeps only `sqrt(σ² − σ_bias²)` (at least a third of σ).
    pub attitude_bias_knot_s: f64,
    /// σ per axis of the slowly varying attitude bias, degrees.
    pub sigma_attitude_bias_deg: f64,
    /// Correlation time of the attitude bias (first-order Gauss–Markov), seconds.
    pub attitude_bias_tau_s: f64,
    /// Carry the slowly varying attitude bias (`sigma_attitude_bias_deg` per axis, correlation time
    /// `attitude_bias_tau_s`) into every sag's σ when it is not modelled (`attitude_bias_knot_s` = 0): every
    /// spacer gets the adjustment's first-order response to a 1σ turn of the camera priors in each window of
    /// capture time ([`BIAS_WINDOWS_PER_TAU`] to a correlation time; [`crate::ba::prior_responses`]), and the
    /// span fit treats each window and axis as an error shared by its spacers, correlated between windows as
    /// the Gauss–Markov bias is ([`SpacerEstimate::attitude_bias_shifts_m`]). A bias that hardly changes while
    /// a span is flown moves all of its spacers together, which the rays cannot see and the point covariances
    /// do not hold. The spacers' own covariances stay as they are.
    pub attitude_bias_in_sigma: bool,
    /// Model the wind swing: every keyframe gets a swing angle of the conductors it sees about their chords
    /// (from the ledger's attachment heights; [`crate::ba::survey`]) under a zero-mean prior of this σ,
    /// degrees; 0 turns it off. A spacer that swings while it is tracked is no fixed point: the adjustment
    /// would average its moving positions into one inside its arc and lean the keyframes' attitudes on it.
    pub sigma_swing_deg: f64,
    /// Largest number of bundle-adjustment iterations.
    pub max_iterations: usize,
}

impl Default for SolveConfig {
    fn default() -> Self {
        Self {
            sigma_centroid_px: 1.0,
            tie_points: true,
            sigma_tie_px: 1.0,
            estimate_sigma_tie: true,
            loss: LossKind::Huber(3.0),
            min_score: 0.3,
            score_sigma: (0.0, 0.95),
            drop_border: false,
            drop_frame_cut: true,
            require_conductor_support: true,
            min_ray_angle_deg: 2.0,
            min_depth_m: 1.0,
            max_reprojection_px: 8.0,
            max_plane_offset_m: 15.0,
            association_gate_m: 1.5,
            association_gate_px: 40.0,
            phase_gap_m: 2.5,
            max_sag_fraction: CurveGateConfig::default().max_sag_fraction,
            curve_tolerance_m: CurveGateConfig::default().tolerance_m,
            phase_half_width_m: CurveGateConfig::default().phase_half_width_m,
            min_spacer_separation_m: CurveGateConfig::default().min_separation_m,
            tower_clearance_m: 10.0,
            adaptive_gates: false,
            sigma_boresight_deg: 3.0,
            sigma_calibration_px: 30.0,
            min_views: 3,
            refine_boresight: true,
            refine_calibration: false,
            refine_focal: false,
            attitude_bias_knot_s: 0.0,
            sigma_attitude_bias_deg: 0.05,
            attitude_bias_tau_s: 120.0,
            attitude_bias_in_sigma: false,
            sigma_swing_deg: 0.0,
            max_iterations: 50,
        }
    }
}

/// One recovered spacer.
#[derive(Debug, Clone, PartialEq)]
pub struct SpacerEstimate {
    /// Track id, unique within the solution.
    pub id: usize,
    /// Span index, from 1 (span k joins ledger towers k−1 and k, 0-based).
    pub span: usize,
    /// Phase index, 0-based, left to right as seen from the span's first tower looking at the second.
    pub phase: usize,
    /// Phase name from the ledger when it lists attachment heights for this phase.
    pub phase_name: Option<String>,
    /// Position in the world (ENU) frame, metres.
    pub position_m: Vector3<f64>,
    /// Covariance of `position_m`, m², from the reduced bundle-adjustment system.
    pub covariance_m2: Matrix3<f64>,
    /// Distance along the span from its first tower (horizontal), metres.
    pub along_span_m: f64,
    /// Signed horizontal offset from the tower-to-tower line, metres, positive to the right.
    pub across_span_m: f64,
    /// Number of keyframes that saw it.
    pub n_views: usize,
    /// RMS reprojection error of its observations after adjustment, pixels.
    pub reprojection_rms_px: f64,
    /// (keyframe seq, detection index) of every observation used.
    pub observations: Vec<(u32, usize)>,
    /// The position's first-order shifts under the attitude bias ([`SolveConfig::attitude_bias_in_sigma`]):
    /// per window of capture time (its index, `floor(t / window)`, the window [`BIAS_WINDOWS_PER_TAU`] to
    /// `attitude_bias_tau_s`; the bias of windows `i` and `j` correlates by `exp(−|i − j| / BIAS_WINDOWS_PER_TAU)`), the 3×3 matrix whose column
    /// `a` is the shift, ENU metres, when every view of the window turns by 1σ of the bias about camera axis
    /// `a`. Empty when the setting is off.
    pub attitude_bias_shifts_m: Vec<(i64, Matrix3<f64>)>,
    /// The part of `covariance_m2` that the spacer shares with the other spacers through the adjusted poses,
    /// bias knots and boresight (their errors move every spacer a camera sees together), as independent errors
    /// over all spacers of the solution (an eigen-decomposition, [`pose_shifts`]): error `k` moves this spacer
    /// by the listed shift (1σ, ENU metres); errors that move it less than 0.01 mm are left out. Summed over
    /// the errors, `shift shiftᵀ` is the marginal covariance less the point's own part, and over two spacers'
    /// common errors their cross-covariance.
    pub pose_shifts_m: Vec<(u32, Vector3<f64>)>,
}

/// A refined keyframe pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RefinedPose {
    /// Keyframe sequence number.
    pub seq: u32,
    /// Camera centre, ENU metres.
    pub centre_m: Vector3<f64>,
    /// Refined camera attitude (includes the boresight correction and, when modelled, the attitude bias).
    pub world_from_camera: UnitQuaternion<f64>,
}

/// Counters and costs of a solve.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SolveStats {
    /// Keyframes in the input.
    pub n_keyframes: usize,
    /// Detections considered (after score / border filtering).
    pub n_detections: usize,
    /// Detections assigned to a kept spacer track.
    pub n_associated: usize,
    /// Tracks dropped by the gates.
    pub n_tracks_rejected: usize,
    /// Tracks dropped by the conductor-curve gate (off every phase curve, or beyond the ledger's phases).
    pub n_tracks_off_curve: usize,
    /// Tracks merged into another track of the same spacer by the curve gate.
    pub n_tracks_merged: usize,
    /// Bundle-adjustment iterations.
    pub ba_iterations: usize,
    /// Cost before adjustment (½ Σ ρ of whitened residuals, priors included).
    pub initial_cost: f64,
    /// Cost after adjustment.
    pub final_cost: f64,
    /// RMS reprojection error of all kept observations, pixels.
    pub reprojection_rms_px: f64,
    /// Control-point observations kept in the adjustment ([`SurveyInput::control_points`]).
    pub n_control_observations: usize,
    /// RMS reprojection error of the kept control-point observations, pixels (NaN without any).
    pub control_rms_px: f64,
    /// Tie tracks triangulated and kept in the adjustment, and their kept observations.
    pub n_tie_tracks: usize,
    pub n_tie_observations: usize,
    /// RMS reprojection error of the kept tie-point observations, pixels (NaN without any).
    pub tie_rms_px: f64,
    /// The tie-point σ of the strict adjustment, pixels ([`SolveConfig::estimate_sigma_tie`]).
    pub sigma_tie_px: f64,
    /// A-posteriori variance factor (2·cost / redundancy).
    pub variance_factor: f64,
    /// Wall time of the whole solve, seconds.
    pub wall_time_s: f64,
}

/// The strict gate of a tie-point observation after the first adjustment, in its σ (`sigma_tie_px`): the
/// spacers' pixel gate (`max_reprojection_px`, 8 px) lets through the onboard's mismatched features (30 % of
/// the tracks of a paper survey are over 1 px RMS against the true poses), and a few px of those bias every
/// attitude. A track with one observation beyond it is dropped whole: the mismatched tracks of the onboard
/// tracker slide steadily along the image (on rendered paper frames with the true poses, 134 of 350 tracks
/// have an observation over 1 px off, typically drifting several px from end to end:
/// `firmware/examples/ties_on_frames.rs`, session 27).
pub const TIE_GATE_SIGMAS: f64 = 3.0;

/// The smallest tie-point σ the strict adjustment takes from the residuals ([`SolveConfig::estimate_sigma_tie`]),
/// pixels: below the scatter of the tracker's matches on rendered frames (0.12–0.24 px at half resolution).
pub const MIN_SIGMA_TIE_PX: f64 = 0.1;

/// The a-posteriori σ of one coordinate of a group of points' observations, from their residuals after an
/// adjustment (point index, residual length in px): √(Σ r² / (2·n − 3·points)), each point's three
/// coordinates taking their share of the redundancy (the poses' share is small beside the points'); `None`
/// without redundancy.
fn tie_sigma_estimate(residuals_px: impl Iterator<Item = (usize, f64)>) -> Option<f64> {
    let (mut sq, mut n) = (0.0f64, 0usize);
    let mut points = std::collections::BTreeSet::new();
    for (point, r) in residuals_px {
        sq += r * r;
        n += 1;
        points.insert(point);
    }
    let redundancy = (2 * n).checked_sub(3 * points.len()).filter(|&r| r > 0)?;
    Some((sq / redundancy as f64).sqrt())
}

/// A tie track as the adjustment starts it: its kept observations (frame index, pixel) and its triangulated
/// position.
type TiePointFit = (Vec<(usize, Vector2<f64>)>, Vector3<f64>);

/// Output of [`solve_survey`].
#[derive(Debug, Clone, PartialEq)]
pub struct SurveySolution {
    /// Recovered spacers, sorted by span, phase and along-span distance.
    pub spacers: Vec<SpacerEstimate>,
    /// Refined poses of the keyframes that took part, by capture time.
    pub poses: Vec<RefinedPose>,
    /// Estimated correction `reported camera ← true camera` applied to every reported attitude.
    pub boresight_correction: UnitQuaternion<f64>,
    /// Camera model after (optional) calibration refinement.
    pub camera: CameraModel,
    /// Counters and costs.
    pub stats: SolveStats,
}

/// Why a survey could not be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// The ledger has fewer than two towers, so there is no span.
    #[error("the tower ledger has {towers} tower(s); at least two are needed for a span")]
    NoSpans {
        /// Towers in the ledger.
        towers: usize,
    },
    /// No keyframe carried a usable detection.
    #[error("no usable detections in {keyframes} keyframe(s)")]
    NoDetections {
        /// Keyframes in the input.
        keyframes: usize,
    },
    /// Two keyframes share a sequence number.
    #[error("duplicated keyframe seq {seq}")]
    DuplicateKeyframe {
        /// The repeated sequence number.
        seq: u32,
    },
    /// A keyframe pose, σ or detection is not finite or not positive where it must be.
    #[error("keyframe {seq}: invalid {what}")]
    InvalidKeyframe {
        /// Sequence number.
        seq: u32,
        /// Which field.
        what: &'static str,
    },
    /// The camera model is not valid.
    #[error("invalid camera model")]
    InvalidCamera,
    /// No spacer track passed the gates.
    #[error("no spacer track passed the gates ({rejected} rejected)")]
    NoTracks {
        /// Tracks rejected.
        rejected: usize,
    },
    /// A control point's position, covariance, σ or observation is not usable.
    #[error("control point {name:?}: invalid {what}")]
    InvalidControlPoint {
        /// Its name.
        name: String,
        /// Which field.
        what: &'static str,
    },
    /// A tie track is unusable.
    #[error("tie track {index}: invalid {what}")]
    InvalidTieTrack {
        /// Its index in [`SurveyInput::tie_tracks`].
        index: usize,
        /// Which field.
        what: &'static str,
    },
    /// A configuration value is not usable.
    #[error("bad configuration value {name}")]
    BadConfig {
        /// Which.
        name: &'static str,
    },
    /// The bundle adjustment failed.
    #[error("bundle adjustment failed: {0}")]
    Adjustment(#[from] crate::ba::BaError),
}

/// Solve a survey: associate, triangulate, bundle-adjust, and place every spacer on its span and phase.
pub fn solve_survey(input: &SurveyInput, cfg: &SolveConfig) -> Result<SurveySolution, SolveError> {
    let start = Instant::now();
    validate(input)?;
    if !(cfg.sigma_tie_px.is_finite() && cfg.sigma_tie_px > 0.0) {
        return Err(SolveError::BadConfig {
            name: "sigma_tie_px",
        });
    }
    // Keyframes by capture time, usable detections only.
    let mut order: Vec<usize> = (0..input.keyframes.len()).collect();
    order.sort_by_key(|&k| (input.keyframes[k].capture_time_us, input.keyframes[k].seq));
    let mut frames = Vec::with_capacity(order.len());
    let mut det_index: Vec<Vec<usize>> = Vec::with_capacity(order.len());
    for &k in &order {
        let kf = &input.keyframes[k];
        let mut dets = Vec::new();
        let mut idx = Vec::new();
        for (d, det) in kf.detections.iter().enumerate() {
            let usable = det.score >= cfg.min_score
                && det.centroid_px.iter().all(|v| v.is_finite())
                && !(cfg.drop_border && det.flags & detection_flags::BORDER != 0)
                && !(cfg.drop_frame_cut && det.flags & detection_flags::FRAME_CUT != 0)
                && !(cfg.require_conductor_support
                    && det.flags & detection_flags::CONDUCTOR_SUPPORT == 0);
            if usable {
                dets.push(det.centroid_px);
                idx.push(d);
            }
        }
        frames.push(FrameDetections {
            pose: Pose {
                world_from_camera: kf.world_from_camera,
                centre_m: kf.centre_m,
            },
            detections: dets,
        });
        det_index.push(idx);
    }
    let n_detections: usize = frames.iter().map(|f| f.detections.len()).sum();
    if n_detections == 0 {
        return Err(SolveError::NoDetections {
            keyframes: input.keyframes.len(),
        });
    }
    let round = |cfg: &SolveConfig, frames: &[FrameDetections], boresight| {
        solve_round(
            input,
            cfg,
            frames,
            &order,
            &det_index,
            n_detections,
            boresight,
            start,
        )
    };
    if !cfg.refine_boresight {
        let first = round(cfg, &frames, UnitQuaternion::identity())?;
        log_round("first", &first);
        return Ok(first);
    }
    // The bias shifts of the σ are only worked out for the round that is returned. The first round only
    // finds the boresight for the second round's association, which the spacers fix well enough alone:
    // the tie points (most of the observations, and most of the time) wait for the second round.
    let first_cfg = SolveConfig {
        attitude_bias_in_sigma: false,
        tie_points: false,
        ..cfg.clone()
    };
    let first = round(&first_cfg, &frames, UnitQuaternion::identity())?;
    log_round("first", &first);
    // Second round: associate again with the boresight-corrected poses, so tracks seen from passes flown in
    // opposite directions (where an attitude bias shifts the rays apart) are joined.
    let b = first.boresight_correction;
    let corrected: Vec<FrameDetections> = frames
        .iter()
        .map(|f| FrameDetections {
            pose: Pose {
                world_from_camera: f.pose.world_from_camera * b,
                centre_m: f.pose.centre_m,
            },
            detections: f.detections.clone(),
        })
        .collect();
    let second = round(cfg, &corrected, b);
    if let Ok(s) = &second {
        log_round("second", s);
    }
    match second {
        Ok(second) if second.stats.n_associated >= first.stats.n_associated => Ok(second),
        // The first round left out what the returned one must have (the bias shifts, the tie points): the
        // uncorrected poses again, with everything.
        _ if cfg.attitude_bias_in_sigma || (cfg.tie_points && !input.tie_tracks.is_empty()) => {
            round(cfg, &frames, UnitQuaternion::identity())
        }
        _ => Ok(first),
    }
}

/// With tie points, the loose adjustment stops when an iteration gains less than this share of the cost
/// (otherwise, and the strict one always, at `SolverOptions::default`'s 1e-6). It only places the points
/// for the strict gate, and the strict adjustment starts where it stops; with the tie points its last
/// iterations each gained 1e-4 to 1e-6 of the cost and took three quarters of the solve (paper seed 1:
/// 20 iterations, 22 s; the sags of seeds 1–3 moved by at most 0.01 % with this).
const LOOSE_FUNCTION_TOLERANCE: f64 = 1e-4;

/// One adjustment's convergence and cost at debug level.
fn log_adjustment(name: &str, s: &SolverSummary, n_observations: usize) {
    tracing::debug!(
        adjustment = name,
        observations = n_observations,
        iterations = s.iterations,
        successful = s.successful_iterations,
        termination = ?s.termination,
        initial_cost = s.initial_cost,
        final_cost = s.final_cost,
        wall_time_s = s.wall_time_s,
        "survey adjustment"
    );
}

/// One round's outcome at debug level: the boresight correction (camera axes, mrad) and the counters.
fn log_round(name: &str, s: &SurveySolution) {
    let b_mrad = s.boresight_correction.scaled_axis() * 1e3;
    tracing::debug!(
        round = name,
        boresight_x_mrad = b_mrad.x,
        boresight_y_mrad = b_mrad.y,
        boresight_z_mrad = b_mrad.z,
        spacers = s.spacers.len(),
        observations = s.stats.n_associated,
        reprojection_rms_px = s.stats.reprojection_rms_px,
        variance_factor = s.stats.variance_factor,
        "survey solve round"
    );
    for sp in &s.spacers {
        tracing::trace!(
            round = name,
            id = sp.id,
            span = sp.span,
            along_m = sp.along_span_m,
            up_m = sp.position_m.z,
            views = sp.n_views,
            reprojection_rms_px = sp.reprojection_rms_px,
            "spacer"
        );
    }
}

/// A triangulated track: span, members (frame, detection), position.
type TrackFit = (usize, Vec<(usize, usize)>, Vector3<f64>);

/// The survey adjustment's model (pose priors weighted by the reported accuracies, the settings'
/// noise and refinement switches) for the given keyframes, in order, and its starting cameras (the
/// priors themselves).
pub fn adjustment_model<'a>(
    camera: CameraModel,
    cfg: &SolveConfig,
    keyframes: impl Iterator<Item = &'a Keyframe>,
) -> (SurveyModel, Vec<SurveyCamera>) {
    let keyframes: Vec<&Keyframe> = keyframes.collect();
    let times_s: Vec<f64> = keyframes
        .iter()
        .map(|kf| kf.capture_time_us as f64 * 1e-6)
        .collect();
    let (t_min, t_max) = times_s
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), t| {
            (lo.min(*t), hi.max(*t))
        });
    let bias = (cfg.attitude_bias_knot_s > 0.0)
        .then(|| {
            BiasKnots::covering(
                t_min,
                t_max,
                cfg.attitude_bias_knot_s,
                cfg.sigma_attitude_bias_deg.to_radians(),
                cfg.attitude_bias_tau_s,
            )
        })
        .flatten();
    let sigma_bias_rad = bias.map_or(0.0, |b| b.sigma_rad);
    let priors: Vec<PosePrior> = keyframes
        .iter()
        .zip(&times_s)
        .map(|(kf, &time_s)| PosePrior {
            world_from_camera: kf.world_from_camera,
            centre_m: kf.centre_m,
            sigma_attitude_rad: kf.sigma_attitude_rad.map(|s| {
                (s * s - sigma_bias_rad * sigma_bias_rad)
                    .max(s * s / 9.0)
                    .sqrt()
            }),
            sigma_position_m: kf.sigma_position_m,
            time_s,
        })
        .collect();
    let cameras = priors
        .iter()
        .map(|p| SurveyCamera {
            world_from_camera: p.world_from_camera,
            centre_m: p.centre_m,
            swing_rad: 0.0,
        })
        .collect();
    let model = SurveyModel {
        camera,
        sigma_px: cfg.sigma_centroid_px,
        priors,
        sigma_boresight_rad: cfg.sigma_boresight_deg.to_radians(),
        sigma_calibration_px: cfg.sigma_calibration_px,
        refine_boresight: cfg.refine_boresight,
        refine_calibration: cfg.refine_calibration,
        refine_focal: cfg.refine_focal,
        bias,
        point_priors: Vec::new(),
        sigma_swing_rad: (cfg.sigma_swing_deg > 0.0).then(|| cfg.sigma_swing_deg.to_radians()),
        point_chords: Vec::new(),
    };
    (model, cameras)
}

/// The chord each spacer swings about: the ledger's attachment heights above it ([`LedgerEnu::chord_above`]),
/// at the lateral offset of its phase's conductor at the towers. The spacers of one span are split into phases
/// at gaps wider than `phase_gap_m` across the span; a swing `φ` moves a spacer hanging `d` below its chord
/// sideways by `d sin φ`, so each phase's offsets are fitted as `l = c0 + c1 u + c2 d` (`u` the fraction of
/// the span, least squares; `c2` only with 4 or more spacers, `c1` with 2 or more) and the chord runs from
/// `c0` at the first tower to `c0 + c1` at the second. `None` where the ledger has no chord.
fn swing_chords(
    ledger: &LedgerEnu,
    tracks: &[(usize, Vector3<f64>)],
    phase_gap_m: f64,
) -> Vec<Option<Chord>> {
    // (track, span, u, across, drop, chord ends at the track's offset)
    let mut rows = Vec::new();
    for (i, (span, x)) in tracks.iter().enumerate() {
        let (Some(coord), Some((a, b))) =
            (ledger.span_coord(*span, x), ledger.chord_above(*span, x))
        else {
            continue;
        };
        let u = (coord.along_m / coord.length_m).clamp(0.0, 1.0);
        let drop = a.z * (1.0 - u) + b.z * u - x.z;
        rows.push((i, *span, u, coord.across_m, drop, a, b));
    }
    rows.sort_by(|p, q| p.1.cmp(&q.1).then(p.3.total_cmp(&q.3)));
    let mut out = vec![None; tracks.len()];
    let mut start = 0;
    while start < rows.len() {
        let mut end = start + 1;
        while end < rows.len()
            && rows[end].1 == rows[start].1
            && rows[end].3 - rows[end - 1].3 <= phase_gap_m
        {
            end += 1;
        }
        let group = &rows[start..end];
        let c = lateral_fit(group.iter().map(|r| (r.2, r.4, r.3)));
        let Some((dir, _)) = ledger.span_axis(group[0].1) else {
            start = end;
            continue;
        };
        let right = Vector3::new(dir.y, -dir.x, 0.0);
        for &(i, _, _, across, _, a, b) in group {
            out[i] = Chord::through(a + right * (c.0 - across), b + right * (c.0 + c.1 - across));
        }
        start = end;
    }
    out
}

/// Least squares `l = c0 + c1 u + c2 d` over `(u, d, l)`, with as many terms as the points carry (see
/// [`swing_chords`]); returns `(c0, c1)`.
fn lateral_fit(points: impl Iterator<Item = (f64, f64, f64)>) -> (f64, f64) {
    let pts: Vec<(f64, f64, f64)> = points.collect();
    let solve = |n: usize| -> Option<Vector3<f64>> {
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        for &(u, d, l) in &pts {
            let row = Vector3::new(1.0, u, d);
            let row = Vector3::from_fn(|k, _| if k < n { row[k] } else { 0.0 });
            ata += row * row.transpose();
            atb += row * l;
        }
        for k in n..3 {
            ata[(k, k)] = 1.0;
        }
        ata.try_inverse()
            .map(|inv| inv * atb)
            .filter(|c| c.iter().all(|v| v.is_finite()))
    };
    let n = match pts.len() {
        0 => return (0.0, 0.0),
        1 => 1,
        2 | 3 => 2,
        _ => 3,
    };
    (1..=n)
        .rev()
        .find_map(solve)
        .map_or((pts[0].2, 0.0), |c| (c[0], c[1]))
}

/// How far a swinging spacer's image may stray from a fixed point's: the reprojection gate of a track's
/// first triangulation widens by this where the swing is modelled ([`SolveConfig::sigma_swing_deg`]), so that
/// the views of a spacer moving about its chord reach the adjustment, which models the motion; a spacer
/// hanging as far below its chord as it is from the camera moves by `f · ψ` pixels under a swing `ψ` (one σ here).
fn swing_allowance_px(cfg: &SolveConfig, f_px: f64) -> f64 {
    if cfg.sigma_swing_deg > 0.0 {
        f_px * cfg.sigma_swing_deg.to_radians()
    } else {
        0.0
    }
}

/// The centroid σ of a detection with this score, relative to `sigma_centroid_px` ([`SolveConfig::score_sigma`]),
/// on a keyframe where the centroid makes up `centroid_share` of the ray's variance
/// ([`centroid_share_of_ray`]): the gain is scaled by that share.
pub fn score_sigma_scale(score: f64, (gain, full): (f64, f64), centroid_share: f64) -> f64 {
    (gain * centroid_share.clamp(0.0, 1.0) * (full - score))
        .exp()
        .clamp(1.0, 1e3)
}

/// Windows of the attitude bias per correlation time ([`SolveConfig::attitude_bias_in_sigma`]): fine enough that
/// the bias barely changes within one, so that the windows' correlation `exp(−|i − j| / this)` stands for the
/// Gauss–Markov process.
pub const BIAS_WINDOWS_PER_TAU: f64 = 8.0;

/// Per point, the first-order shifts of its adjusted position under a 1σ attitude bias shared by the cameras of
/// each bias window ([`SolveConfig::attitude_bias_in_sigma`]): the window's camera priors are turned by
/// `sigma_attitude_bias_deg` about each camera axis in turn and the adjustment's linear response taken
/// ([`crate::ba::prior_responses`]: pose priors, boresight and every other track included). Empty lists when
/// the setting is off or the bias is modelled by knots; shifts under 0.1 mm are left out.
fn bias_shifts_per_point(
    cfg: &SolveConfig,
    model: &SurveyModel,
    state: &BundleState<SurveyCamera, SurveyGlobal>,
    observations: &[Observation],
    opts: &SolverOptions,
    time_s: impl Fn(usize) -> f64,
) -> Vec<Vec<(i64, Matrix3<f64>)>> {
    let n_points = state.points.len();
    let mut out = vec![Vec::new(); n_points];
    let sigma_rad = cfg.sigma_attitude_bias_deg.to_radians();
    if !cfg.attitude_bias_in_sigma
        || cfg.attitude_bias_knot_s > 0.0
        || sigma_rad.is_nan()
        || sigma_rad <= 0.0
    {
        return out;
    }
    let window_s = (cfg.attitude_bias_tau_s / BIAS_WINDOWS_PER_TAU).max(1e-3);
    let mut windows: Vec<(i64, Vec<usize>)> = Vec::new();
    for c in 0..state.cameras.len() {
        let w = (time_s(c) / window_s).floor() as i64;
        match windows.iter_mut().find(|(k, _)| *k == w) {
            Some((_, cams)) => cams.push(c),
            None => windows.push((w, vec![c])),
        }
    }
    // The prior gradient's change when a camera's prior mean turns by 1σ about each axis.
    let mut turned = model.clone();
    let mut changes = Vec::with_capacity(3 * windows.len());
    for (_, cams) in &windows {
        for axis in 0..3 {
            let turn = UnitQuaternion::from_scaled_axis(Vector3::ith(axis, sigma_rad));
            let change: Vec<(usize, nalgebra::SVector<f64, CAMERA_DIM>)> = cams
                .iter()
                .filter_map(|&c| {
                    let cam = &state.cameras[c];
                    let before = model.camera_prior(c, cam)?;
                    let mean = turned.priors[c].world_from_camera;
                    turned.priors[c].world_from_camera = mean * turn;
                    let after = turned.camera_prior(c, cam);
                    turned.priors[c].world_from_camera = mean;
                    let dr = after?.residual - before.residual;
                    Some((c, before.jacobian.transpose() * dr))
                })
                .collect();
            changes.push(change);
        }
    }
    let Ok(responses) = prior_responses(model, state, observations, opts, &changes) else {
        return out;
    };
    for (wi, (w, _)) in windows.iter().enumerate() {
        for (p, o) in out.iter_mut().enumerate() {
            let cols: Vec<Vector3<f64>> = (0..3)
                .map(|a| responses[3 * wi + a][p].unwrap_or_else(Vector3::zeros))
                .collect();
            if cols.iter().any(|c| c.norm() > 1e-4) {
                o.push((*w, Matrix3::from_columns(&cols)));
            }
        }
    }
    out
}

/// Independent errors that make up the pose part of the points' joint covariance
/// ([`crate::ba::SolverSummary::point_pose_covariance`], 3 rows and columns a point) over the points `points`:
/// its eigen-decomposition `Σ λ_k v_k v_kᵀ`, error `k` moving point `i` by `√λ_k v_k[3i..3i + 3]`; per point the
/// errors that move it by 0.01 mm or more (eigenvalues under 1e-12 of the largest, round-off, are left out).
/// The covariance of any two points is then the sum of `shift_i shift_jᵀ` over their common errors.
pub fn pose_shifts(joint: &DMatrix<f64>, points: &[usize]) -> Vec<Vec<(u32, Vector3<f64>)>> {
    let n = points.len();
    let mut out = vec![Vec::new(); n];
    if n == 0
        || points
            .iter()
            .any(|&p| 3 * p + 3 > joint.nrows().min(joint.ncols()))
    {
        return out;
    }
    let sub = DMatrix::from_fn(3 * n, 3 * n, |r, c| {
        let v: f64 = 0.5
            * (joint[(3 * points[r / 3] + r % 3, 3 * points[c / 3] + c % 3)]
                + joint[(3 * points[c / 3] + c % 3, 3 * points[r / 3] + r % 3)]);
        if v.is_finite() { v } else { 0.0 }
    });
    let eig = sub.symmetric_eigen();
    let largest = eig.eigenvalues.iter().fold(0.0f64, |m, v| m.max(*v));
    for (k, &lambda) in eig.eigenvalues.iter().enumerate() {
        if lambda.is_nan() || lambda <= 1e-12 * largest {
            continue;
        }
        let scale = lambda.sqrt();
        for (i, o) in out.iter_mut().enumerate() {
            let d = Vector3::from_fn(|a, _| scale * eig.eigenvectors[(3 * i + a, k)]);
            if d.norm() >= 1e-5 {
                o.push((k as u32, d));
            }
        }
    }
    out
}

/// The centroid's share of a view's ray variance: `σc² / (σc² + (f · σatt)²)`, with `σatt` the RMS of the
/// keyframe's reported attitude σ over the three axes. Where the attitude noise dwarfs the centroid's (an IMU of
/// 0.7° is ≈ 17 px at f = 1334 px, share 0.004), how sharp a detection is hardly changes its ray, and a
/// keyframe's few views must average the pose noise out, so the score weighting fades; at 0.055° (1.3 px)
/// the share is 0.38.
pub fn centroid_share_of_ray(
    sigma_centroid_px: f64,
    f_px: f64,
    sigma_attitude_rad: &Vector3<f64>,
) -> f64 {
    let att_px = f_px * (sigma_attitude_rad.norm_squared() / 3.0).sqrt();
    let c2 = sigma_centroid_px * sigma_centroid_px;
    let share = c2 / (c2 + att_px * att_px);
    if share.is_finite() { share } else { 1.0 }
}

/// One association → triangulation → adjustment round on `frames` (poses possibly corrected), starting the
/// adjustment from the reported poses and `init_boresight`.
#[allow(clippy::too_many_arguments)]
fn solve_round(
    input: &SurveyInput,
    cfg: &SolveConfig,
    frames: &[FrameDetections],
    order: &[usize],
    det_index: &[Vec<usize>],
    n_detections: usize,
    init_boresight: UnitQuaternion<f64>,
    start: Instant,
) -> Result<SurveySolution, SolveError> {
    let camera = input.camera;
    let sigma_ray_rad = cfg.adaptive_gates.then(|| {
        let mut att: Vec<f64> = order
            .iter()
            .map(|&k| input.keyframes[k].sigma_attitude_rad.max())
            .collect();
        att.sort_by(f64::total_cmp);
        let median = att.get(att.len() / 2).copied().unwrap_or(0.0);
        (median * median + (cfg.sigma_centroid_px / camera.f_px).powi(2)).sqrt()
    });
    let assoc_cfg = AssociationConfig {
        sigma_ray_rad,
        gate_m: cfg.association_gate_m,
        cluster_radius_m: cfg.association_gate_m.max(0.2) * 0.75,
        min_ray_angle_deg: cfg.min_ray_angle_deg,
        min_depth_m: cfg.min_depth_m,
        max_plane_offset_m: cfg.max_plane_offset_m,
        assign_gate_px: cfg.association_gate_px,
        min_views: cfg.min_views,
        max_sag_fraction: cfg.max_sag_fraction,
        tower_clearance_m: cfg.tower_clearance_m,
        ..AssociationConfig::default()
    };
    let assoc = associate(&camera, frames, &input.ledger, &assoc_cfg).map_err(|e| match e {
        AssociateError::NoSpans => SolveError::NoSpans {
            towers: input.ledger.towers.len(),
        },
        AssociateError::NonFinitePose { frame } => SolveError::InvalidKeyframe {
            seq: input.keyframes[order[frame]].seq,
            what: "pose",
        },
        AssociateError::BadParameter { name } => SolveError::BadConfig { name },
    })?;
    // First triangulation with the pose priors; the loose association gate, as attitude biases are only
    // removed by the adjustment.
    let loose = TriangulationGates {
        min_ray_angle_deg: cfg.min_ray_angle_deg,
        min_depth_m: cfg.min_depth_m,
        max_reprojection_px: match assoc_cfg.sigma_ray_rad {
            Some(sig) => (assoc_cfg.gate_sigmas * sig * camera.f_px).clamp(
                cfg.max_reprojection_px.min(cfg.association_gate_px),
                cfg.association_gate_px,
            ),
            None => cfg.association_gate_px,
        } + swing_allowance_px(cfg, camera.f_px),
        max_iterations: 10,
        sigma_px: cfg.sigma_centroid_px,
    };
    let mut tracks: Vec<TrackFit> = Vec::new();
    let mut rejected = 0;
    for t in &assoc.tracks {
        let views: Vec<View> = t
            .members
            .iter()
            .map(|&(f, d)| View {
                pose: frames[f].pose,
                observed_px: frames[f].detections[d],
            })
            .collect();
        match triangulate_robust(&camera, &views, &loose, cfg.min_views) {
            Ok((tri, kept)) => tracks.push((
                t.span,
                kept.iter().map(|&i| t.members[i]).collect(),
                tri.position_m,
            )),
            Err(_) => rejected += 1,
        }
    }
    let (tracks, n_off_curve, n_merged) = gate_on_curves(input, cfg, frames, tracks);
    rejected += n_off_curve;
    if tracks.is_empty() {
        return Err(SolveError::NoTracks {
            rejected: rejected + assoc.seeds.saturating_sub(assoc.tracks.len()),
        });
    }
    // Bundle adjustment over the keyframes that see a track.
    let mut used_frames: Vec<usize> = tracks
        .iter()
        .flat_map(|t| t.1.iter().map(|m| m.0))
        .collect();
    // Keyframes that see a control point take part too: they tie the attitude bias to the ledger.
    let frame_of_seq: std::collections::HashMap<u32, usize> = order
        .iter()
        .enumerate()
        .map(|(f, &k)| (input.keyframes[k].seq, f))
        .collect();
    used_frames.extend(
        input
            .control_points
            .iter()
            .flat_map(|c| c.observations.iter())
            .filter_map(|(seq, _)| frame_of_seq.get(seq).copied()),
    );
    // Tie points: triangulated with the pose priors under the spacers' loose gates; their keyframes take part.
    let ties: Vec<TiePointFit> = input
        .tie_tracks
        .iter()
        .filter(|_| cfg.tie_points)
        .filter_map(|t| {
            let seen: Vec<(usize, Vector2<f64>)> = t
                .observations
                .iter()
                .filter_map(|(seq, px)| Some((*frame_of_seq.get(seq)?, *px)))
                .collect();
            let views: Vec<View> = seen
                .iter()
                .map(|&(f, px)| View {
                    pose: frames[f].pose,
                    observed_px: px,
                })
                .collect();
            let (tri, kept) = triangulate_robust(&camera, &views, &loose, cfg.min_views).ok()?;
            Some((kept.iter().map(|&i| seen[i]).collect(), tri.position_m))
        })
        .collect();
    used_frames.extend(ties.iter().flat_map(|t| t.0.iter().map(|o| o.0)));
    used_frames.sort_unstable();
    used_frames.dedup();
    // Cameras ordered along the line keep the reduced camera system banded even when passes fly back and forth.
    used_frames.sort_by(|&a, &b| {
        let ca = input.ledger.chainage_m(&frames[a].pose.centre_m);
        let cb = input.ledger.chainage_m(&frames[b].pose.centre_m);
        ca.total_cmp(&cb).then(a.cmp(&b))
    });
    let cam_of_frame: std::collections::HashMap<usize, usize> = used_frames
        .iter()
        .enumerate()
        .map(|(c, &f)| (f, c))
        .collect();
    let mut observations = Vec::new();
    let mut obs_member = Vec::new();
    for (p, (_, members, _)) in tracks.iter().enumerate() {
        for &(f, d) in members {
            let kf = &input.keyframes[order[f]];
            let score = kf.detections[det_index[f][d]].score;
            let share =
                centroid_share_of_ray(cfg.sigma_centroid_px, camera.f_px, &kf.sigma_attitude_rad);
            observations.push(Observation {
                camera: cam_of_frame[&f],
                point: p,
                observed: frames[f].detections[d],
                sigma_scale: score_sigma_scale(score, cfg.score_sigma, share),
            });
            obs_member.push((f, d));
        }
    }
    // Control points follow the tracks (points `n_tracks..`), held to their known positions.
    let n_tracks = tracks.len();
    for (i, c) in input.control_points.iter().enumerate() {
        for (seq, px) in &c.observations {
            let Some(&f) = frame_of_seq.get(seq) else {
                continue;
            };
            observations.push(Observation {
                camera: cam_of_frame[&f],
                point: n_tracks + i,
                observed: *px,
                sigma_scale: c.sigma_px / cfg.sigma_centroid_px,
            });
            obs_member.push((f, usize::MAX));
        }
    }
    // Tie points follow the control points (points `first_tie..`), free.
    let first_tie = n_tracks + input.control_points.len();
    for (i, (seen, _)) in ties.iter().enumerate() {
        for &(f, px) in seen {
            observations.push(Observation {
                camera: cam_of_frame[&f],
                point: first_tie + i,
                observed: px,
                sigma_scale: cfg.sigma_tie_px / cfg.sigma_centroid_px,
            });
            obs_member.push((f, usize::MAX));
        }
    }
    let (mut model, cameras) = adjustment_model(
        camera,
        cfg,
        used_frames.iter().map(|&f| &input.keyframes[order[f]]),
    );
    model.point_priors = (0..n_tracks)
        .map(|_| None)
        .chain(
            input
                .control_points
                .iter()
                .map(|c| PointPrior::new(c.position_m, &c.covariance_m2)),
        )
        .chain(ties.iter().map(|_| None))
        .collect();
    // Spacers swing about the chord they hang from (where the swing is modelled); control points do not.
    if model.sigma_swing_rad.is_some() {
        let positions: Vec<(usize, Vector3<f64>)> = tracks.iter().map(|t| (t.0, t.2)).collect();
        model.point_chords = swing_chords(&input.ledger, &positions, cfg.phase_gap_m);
    }
    let mut state = BundleState {
        cameras,
        global: SurveyGlobal {
            boresight: init_boresight,
            ..SurveyGlobal::from_camera(&camera)
        },
        points: tracks
            .iter()
            .map(|t| t.2)
            .chain(input.control_points.iter().map(|c| c.position_m))
            .chain(ties.iter().map(|t| t.1))
            .collect(),
    };
    let loss = match cfg.loss {
        LossKind::Squared => RobustLoss::Squared,
        LossKind::Huber(k) => RobustLoss::Huber(k),
        LossKind::Cauchy(k) => RobustLoss::Cauchy(k),
    };
    let opts = SolverOptions {
        max_iterations: cfg.max_iterations,
        loss,
        point_covariance: false,
        ..SolverOptions::default()
    };
    let loose_opts = SolverOptions {
        function_tolerance: if ties.is_empty() {
            opts.function_tolerance
        } else {
            LOOSE_FUNCTION_TOLERANCE
        },
        ..opts
    };
    let first = solve(&model, &mut state, &observations, &loose_opts)?;
    log_adjustment("loose", &first, observations.len());
    // Drop observations beyond the strict gate, then adjust again with covariances.
    let residual_norm = |o: &Observation| {
        model
            .residual(
                o,
                &state.cameras[o.camera],
                &state.global,
                &state.points[o.point],
            )
            .map(|r| r.norm())
    };
    // A tie track with any observation beyond the strict gate goes whole: a mismatched track slides steadily
    // along the image, so the observations of it that the gate would keep are off by up to its width too
    // (`TIE_GATE_SIGMAS`; test `a_sliding_tie_track_is_dropped_whole`).
    let mut tie_off = vec![false; state.points.len()];
    for o in observations.iter().filter(|o| o.point >= first_tie) {
        if !residual_norm(o).is_some_and(|r| r <= TIE_GATE_SIGMAS) {
            tie_off[o.point] = true;
        }
    }
    let keep: Vec<bool> = observations
        .iter()
        .map(|o| {
            residual_norm(o).is_some_and(|r| {
                if o.point >= first_tie {
                    r <= TIE_GATE_SIGMAS && !tie_off[o.point]
                } else {
                    r * cfg.sigma_centroid_px <= cfg.max_reprojection_px
                }
            })
        })
        .collect();
    let mut per_point = vec![0usize; state.points.len()];
    for (o, k) in observations.iter().zip(&keep) {
        if *k {
            per_point[o.point] += 1;
        }
    }
    // A free point (a spacer track, a tie point) needs `min_views` observations; a control point has its prior.
    let held = |o: &Observation| {
        (n_tracks..first_tie).contains(&o.point) || per_point[o.point] >= cfg.min_views
    };
    let mut kept_obs: Vec<Observation> = observations
        .iter()
        .zip(&keep)
        .filter(|(o, k)| **k && held(o))
        .map(|(o, _)| *o)
        .collect();
    let kept_member: Vec<(usize, usize)> = obs_member
        .iter()
        .zip(observations.iter().zip(&keep))
        .filter(|(_, (o, k))| **k && held(o))
        .map(|(m, _)| *m)
        .collect();
    let sigma_tie_px = if cfg.estimate_sigma_tie {
        let residuals_px = kept_obs
            .iter()
            .filter(|o| o.point >= first_tie)
            .filter_map(|o| Some((o.point, residual_norm(o)? * cfg.sigma_tie_px)));
        let s =
            tie_sigma_estimate(residuals_px).map(|s| s.clamp(MIN_SIGMA_TIE_PX, cfg.sigma_tie_px));
        if let Some(s) = s {
            for o in kept_obs.iter_mut().filter(|o| o.point >= first_tie) {
                o.sigma_scale = s / cfg.sigma_centroid_px;
            }
        }
        s.unwrap_or(cfg.sigma_tie_px)
    } else {
        cfg.sigma_tie_px
    };
    if kept_obs.is_empty() {
        return Err(SolveError::NoTracks {
            rejected: rejected + tracks.len(),
        });
    }
    let final_opts = SolverOptions {
        point_covariance: true,
        covariance_points: n_tracks,
        ..opts
    };
    let second = solve(&model, &mut state, &kept_obs, &final_opts)?;
    log_adjustment("strict", &second, kept_obs.len());
    if let Some(b) = &model.bias {
        for (k, beta) in state
            .global
            .bias_knots_rad
            .iter()
            .take(b.n_knots)
            .enumerate()
        {
            let mrad = beta * 1e3;
            tracing::debug!(
                knot = k,
                time_s = b.start_s + k as f64 * b.knot_s,
                x_mrad = mrad.x,
                y_mrad = mrad.y,
                z_mrad = mrad.z,
                "attitude bias knot"
            );
        }
    }
    let covariances = second.point_covariances.clone().unwrap_or_default();
    let pose_covariance = second.point_pose_covariance.clone();
    // Per-point residuals.
    let mut sq = vec![0.0f64; tracks.len()];
    let mut members: Vec<Vec<(u32, usize)>> = vec![Vec::new(); tracks.len()];
    let mut total_sq = 0.0;
    let (mut n_control, mut control_sq) = (0usize, 0.0f64);
    let (mut n_tie, mut tie_sq) = (0usize, 0.0f64);
    let mut tie_seen = vec![false; ties.len()];
    for (o, &(f, d)) in kept_obs.iter().zip(&kept_member) {
        if o.point >= n_tracks {
            let r = model
                .residual(
                    o,
                    &state.cameras[o.camera],
                    &state.global,
                    &state.points[o.point],
                )
                .map(|r| (r * cfg.sigma_centroid_px * o.sigma_scale).norm_squared())
                .unwrap_or(f64::NAN);
            if o.point >= first_tie {
                n_tie += 1;
                tie_sq += r;
                tie_seen[o.point - first_tie] = true;
            } else {
                n_control += 1;
                control_sq += r;
            }
            continue;
        }
        let r = model
            .residual(
                o,
                &state.cameras[o.camera],
                &state.global,
                &state.points[o.point],
            )
            .map(|r| r.norm_squared() * cfg.sigma_centroid_px * cfg.sigma_centroid_px)
            .unwrap_or(f64::NAN);
        sq[o.point] += r;
        total_sq += r;
        members[o.point].push((input.keyframes[order[f]].seq, det_index[f][d]));
    }
    let bias_shifts = bias_shifts_per_point(cfg, &model, &state, &kept_obs, &final_opts, |c| {
        input.keyframes[order[used_frames[c]]].capture_time_us as f64 * 1e-6
    });
    let mut spacers = Vec::new();
    let mut spacer_tracks = Vec::new();
    for (p, (span_hint, _, _)) in tracks.iter().enumerate() {
        let n_views = members[p].len();
        if n_views < cfg.min_views {
            rejected += 1;
            continue;
        }
        let position_m = state.points[p];
        let coord = input
            .ledger
            .assign_span(&position_m, assoc_cfg.span_margin_m, cfg.max_plane_offset_m)
            .or_else(|| input.ledger.span_coord(*span_hint, &position_m));
        let Some(coord) = coord.filter(|c| c.clear_of_towers(cfg.tower_clearance_m)) else {
            rejected += 1;
            continue;
        };
        spacers.push(SpacerEstimate {
            id: 0,
            span: coord.span,
            phase: 0,
            phase_name: None,
            position_m,
            covariance_m2: covariances
                .get(p)
                .copied()
                .flatten()
                .unwrap_or(Matrix3::from_diagonal_element(f64::NAN)),
            along_span_m: coord.along_m,
            across_span_m: coord.across_m,
            n_views,
            reprojection_rms_px: (sq[p] / n_views as f64).sqrt(),
            observations: std::mem::take(&mut members[p]),
            attitude_bias_shifts_m: bias_shifts.get(p).cloned().unwrap_or_default(),
            pose_shifts_m: Vec::new(),
        });
        spacer_tracks.push(p);
    }
    if let Some(joint) = &pose_covariance {
        for (s, shifts) in spacers.iter_mut().zip(pose_shifts(joint, &spacer_tracks)) {
            s.pose_shifts_m = shifts;
        }
    }
    assign_phases(&mut spacers, &input.ledger, cfg.phase_gap_m);
    let poses = used_frames
        .iter()
        .zip(&state.cameras)
        .enumerate()
        .map(|(i, (&f, c))| RefinedPose {
            seq: input.keyframes[order[f]].seq,
            centre_m: c.centre_m,
            world_from_camera: c.world_from_camera * model.camera_boresight(i, &state.global),
        })
        .collect();
    let n_obs = kept_obs.len() - n_control - n_tie;
    let n_tie_tracks = tie_seen.iter().filter(|s| **s).count();
    let n_free_global = model.global_free().iter().filter(|f| **f).count();
    let redundancy = (2 * kept_obs.len() + CAMERA_DIM * used_frames.len() + 6) as f64
        - (CAMERA_DIM * used_frames.len() + 3 * (tracks.len() + n_tie_tracks) + n_free_global)
            as f64;
    let stats = SolveStats {
        n_keyframes: input.keyframes.len(),
        n_detections,
        n_associated: n_obs,
        n_tracks_rejected: rejected,
        n_tracks_off_curve: n_off_curve,
        n_tracks_merged: n_merged,
        ba_iterations: first.iterations + second.iterations,
        initial_cost: first.initial_cost,
        final_cost: second.final_cost,
        reprojection_rms_px: (total_sq / n_obs as f64).sqrt(),
        n_control_observations: n_control,
        control_rms_px: if n_control > 0 {
            (control_sq / n_control as f64).sqrt()
        } else {
            f64::NAN
        },
        n_tie_tracks,
        n_tie_observations: n_tie,
        tie_rms_px: if n_tie > 0 {
            (tie_sq / n_tie as f64).sqrt()
        } else {
            f64::NAN
        },
        sigma_tie_px,
        variance_factor: if redundancy > 0.0 {
            2.0 * second.final_cost / redundancy
        } else {
            f64::NAN
        },
        wall_time_s: start.elapsed().as_secs_f64(),
    };
    Ok(SurveySolution {
        spacers,
        poses,
        boresight_correction: state.global.boresight,
        camera: state.global.camera(&camera),
        stats,
    })
}

/// The conductor-curve gate on the triangulated tracks: drops tracks off every phase curve (or beyond the
/// ledger's phase count) and merges tracks of one spacer (members of keyframes the kept track lacks join
/// it). Returns the kept tracks, the number dropped and the number merged.
fn gate_on_curves(
    input: &SurveyInput,
    cfg: &SolveConfig,
    frames: &[FrameDetections],
    tracks: Vec<TrackFit>,
) -> (Vec<TrackFit>, usize, usize) {
    let cands: Vec<Candidate> = tracks
        .iter()
        .map(|(span, members, p)| {
            let c = input.ledger.span_coord(*span, p);
            Candidate {
                span: *span,
                along_m: c.map_or(f64::NAN, |c| c.along_m),
                across_m: c.map_or(f64::NAN, |c| c.across_m),
                up_m: p.z,
                weight: members.len() as f64,
            }
        })
        .collect();
    let gate = CurveGateConfig {
        tolerance_m: cfg.curve_tolerance_m,
        phase_half_width_m: cfg.phase_half_width_m,
        max_sag_fraction: cfg.max_sag_fraction,
        min_separation_m: cfg.min_spacer_separation_m,
        min_support: cfg.min_views.max(3),
        ..CurveGateConfig::default()
    };
    let verdict = curve_gate(&cands, &input.ledger, &gate);
    let mut extra: Vec<Vec<(usize, usize)>> = vec![Vec::new(); tracks.len()];
    let (mut off, mut merged) = (0, 0);
    for (i, v) in verdict.iter().enumerate() {
        match v {
            Verdict::OffCurve => off += 1,
            Verdict::MergeInto { into } => {
                merged += 1;
                extra[*into].extend(tracks[i].1.iter().copied());
            }
            Verdict::Keep { .. } => {}
        }
    }
    let mut kept = Vec::new();
    for (i, (t, v)) in tracks.into_iter().zip(&verdict).enumerate() {
        if let Verdict::Keep { .. } = v {
            let (span, mut members, p) = t;
            for m in std::mem::take(&mut extra[i]) {
                let seen = members.iter().any(|(f, _)| *f == m.0);
                // A merged observation must still see the kept point in front of its camera.
                if !seen && frames[m.0].pose.to_camera(&p).z >= cfg.min_depth_m {
                    members.push(m);
                }
            }
            members.sort_unstable();
            kept.push((span, members, p));
        }
    }
    (kept, off, merged)
}

/// Split each span's spacers into phases by their across-span offset (a gap wider than `gap_m` starts a new
/// phase, at most as many phases as the ledger names), number them left to right, name them from the ledger
/// when the counts agree, and sort.
fn assign_phases(spacers: &mut [SpacerEstimate], ledger: &LedgerEnu, gap_m: f64) {
    spacers.sort_by(|a, b| {
        a.span
            .cmp(&b.span)
            .then(a.across_span_m.total_cmp(&b.across_span_m))
    });
    let mut i = 0;
    while i < spacers.len() {
        let span = spacers[i].span;
        let mut j = i;
        while j < spacers.len() && spacers[j].span == span {
            j += 1;
        }
        let names = ledger.phase_names(span);
        // Gaps wider than `gap_m` split phases; with phase names in the ledger, only its phase count − 1
        // widest gaps do.
        let mut gaps: Vec<(f64, usize)> = (i + 1..j)
            .map(|k| (spacers[k].across_span_m - spacers[k - 1].across_span_m, k))
            .filter(|(g, _)| *g > gap_m)
            .collect();
        if !names.is_empty() {
            gaps.sort_by(|a, b| b.0.total_cmp(&a.0));
            gaps.truncate(names.len() - 1);
        }
        let mut phase = 0;
        for (k, s) in spacers.iter_mut().enumerate().take(j).skip(i) {
            if gaps.iter().any(|(_, at)| *at == k) {
                phase += 1;
            }
            s.phase = phase;
        }
        if names.len() == phase + 1 {
            for s in &mut spacers[i..j] {
                s.phase_name = Some(names[s.phase].clone());
            }
        }
        i = j;
    }
    spacers.sort_by(|a, b| {
        (a.span, a.phase)
            .cmp(&(b.span, b.phase))
            .then(a.along_span_m.total_cmp(&b.along_span_m))
    });
    for (id, s) in spacers.iter_mut().enumerate() {
        s.id = id;
    }
}

fn validate(input: &SurveyInput) -> Result<(), SolveError> {
    if !input.camera.is_valid() {
        return Err(SolveError::InvalidCamera);
    }
    if input.ledger.n_spans() == 0 {
        return Err(SolveError::NoSpans {
            towers: input.ledger.towers.len(),
        });
    }
    let mut seqs: Vec<u32> = input.keyframes.iter().map(|k| k.seq).collect();
    seqs.sort_unstable();
    if let Some(w) = seqs.windows(2).find(|w| w[0] == w[1]) {
        return Err(SolveError::DuplicateKeyframe { seq: w[0] });
    }
    for kf in &input.keyframes {
        let bad = |what| SolveError::InvalidKeyframe { seq: kf.seq, what };
        if !kf.centre_m.iter().all(|v| v.is_finite()) {
            return Err(bad("centre_m"));
        }
        if !kf.world_from_camera.coords.iter().all(|v| v.is_finite()) {
            return Err(bad("world_from_camera"));
        }
        if !kf
            .sigma_position_m
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
        {
            return Err(bad("sigma_position_m"));
        }
        if !kf
            .sigma_attitude_rad
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
        {
            return Err(bad("sigma_attitude_rad"));
        }
    }
    for c in &input.control_points {
        let bad = |what| SolveError::InvalidControlPoint {
            name: c.name.clone(),
            what,
        };
        if PointPrior::new(c.position_m, &c.covariance_m2).is_none() {
            return Err(bad("position or covariance (finite, positive definite)"));
        }
        if !(c.sigma_px.is_finite() && c.sigma_px > 0.0) {
            return Err(bad("sigma_px"));
        }
        for (seq, px) in &c.observations {
            if seqs.binary_search(seq).is_err() {
                return Err(bad("observation (no keyframe with its seq)"));
            }
            if !px.iter().all(|v| v.is_finite()) {
                return Err(bad("observation pixel"));
            }
        }
    }
    for (k, t) in input.tie_tracks.iter().enumerate() {
        let bad = |what| SolveError::InvalidTieTrack { index: k, what };
        for (seq, px) in &t.observations {
            if seqs.binary_search(seq).is_err() {
                return Err(bad("observation (no keyframe with its seq)"));
            }
            if !px.iter().all(|v| v.is_finite()) {
                return Err(bad("observation pixel"));
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::{
        centroid_share_of_ray, pose_shifts, score_sigma_scale, swing_chords, tie_sigma_estimate,
    };
    use crate::ledger::{LedgerEnu, TowerEnu};
    use nalgebra::Vector3;

    /// Σ r² over the redundancy 2n − 3·points: two points seen three times each with residuals of length √2 px
    /// (1 px a coordinate) give 12 / (12 − 6) → √2 px a coordinate; one point seen once has no redundancy.
    #[test]
    fn tie_sigma_estimate_takes_the_points_share_of_the_redundancy() {
        let r = std::f64::consts::SQRT_2;
        let obs = [(7, r), (7, r), (7, r), (9, r), (9, r), (9, r)];
        let s = tie_sigma_estimate(obs.into_iter()).unwrap();
        assert!((s - 2f64.sqrt()).abs() < 1e-12, "{s}");
        assert_eq!(tie_sigma_estimate([(1, 0.5)].into_iter()), None);
        assert_eq!(tie_sigma_estimate(std::iter::empty()), None);
    }

    /// Two phases 7 m apart, their spacers blown 3° out of their vertical planes: each spacer's chord is its
    /// phase's attachment line (at the towers' offsets), not the line above the blown-out spacer.
    #[test]
    fn swing_chords_run_through_each_phase_attachments() {
        let tower = |x: f64| TowerEnu {
            id: format!("T{x}"),
            ground_m: Vector3::new(x, 0.0, 0.0),
            attach_heights_m: vec![("L".into(), 30.0), ("R".into(), 30.0)],
        };
        let ledger = LedgerEnu {
            towers: vec![tower(0.0), tower(400.0)],
        };
        let phi = 3f64.to_radians();
        let mut tracks = Vec::new();
        // Right of the line is −y here; phases at y = +3.5 (across −3.5) and y = −3.5 (across +3.5).
        for y0 in [3.5, -3.5] {
            for k in 1..=7 {
                let u = k as f64 / 8.0;
                let d = 40.0 * u * (1.0 - u);
                tracks.push((
                    1,
                    Vector3::new(400.0 * u, y0 + d * phi.sin(), 30.0 - d * phi.cos()),
                ));
            }
        }
        let chords = swing_chords(&ledger, &tracks, 2.5);
        for (i, c) in chords.iter().enumerate() {
            let c = c.expect("a chord");
            let y0 = if i < 7 { 3.5 } else { -3.5 };
            // The chord passes through the phase's attachments: y = y0 at both towers, z = 30, along x.
            assert!((c.anchor_m.y - y0).abs() < 1e-6, "{i}: {}", c.anchor_m);
            assert!((c.anchor_m.z - 30.0).abs() < 1e-9 && c.anchor_m.x.abs() < 1e-9);
            assert!(
                (c.axis.into_inner() - Vector3::x()).norm() < 1e-9,
                "{i}: {}",
                c.axis.into_inner()
            );
        }
        // Fewer spacers fit fewer terms; none is left without a chord.
        assert!(swing_chords(&ledger, &tracks[..1], 2.5)[0].is_some());
        assert!(
            swing_chords(&ledger, &tracks[..3], 2.5)
                .iter()
                .all(|c| c.is_some())
        );
        assert_eq!(swing_chords(&ledger, &[(2, tracks[0].1)], 2.5), vec![None]);
    }

    #[test]
    fn score_sigma_grows_as_the_score_falls_and_never_shrinks() {
        // Off: every detection weighs the same.
        assert_eq!(score_sigma_scale(0.4, (0.0, 0.95), 1.0), 1.0);
        // At or above the full score: the nominal σ, never less.
        assert_eq!(score_sigma_scale(0.95, (10.0, 0.95), 1.0), 1.0);
        assert_eq!(score_sigma_scale(1.0, (10.0, 0.95), 1.0), 1.0);
        // Below: exp(gain · share · shortfall).
        assert!((score_sigma_scale(0.85, (10.0, 0.95), 1.0) - 1f64.exp()).abs() < 1e-12);
        assert!((score_sigma_scale(0.85, (20.0, 0.95), 0.5) - 1f64.exp()).abs() < 1e-12);
        assert!(
            score_sigma_scale(0.75, (10.0, 0.95), 1.0) > score_sigma_scale(0.85, (10.0, 0.95), 1.0)
        );
        // No share, no weighting.
        assert_eq!(score_sigma_scale(0.5, (10.0, 0.95), 0.0), 1.0);
        // Bounded, so a zero score cannot make the weight vanish into a singular system.
        assert_eq!(score_sigma_scale(0.0, (1e3, 0.95), 1.0), 1e3);
    }

    #[test]
    fn the_centroid_share_falls_as_the_attitude_noise_grows() {
        let f = 1334.0;
        let share = |deg: f64| centroid_share_of_ray(1.0, f, &Vector3::repeat(deg.to_radians()));
        // Exact attitude: the centroid is the whole ray error.
        assert_eq!(share(0.0), 1.0);
        // f · σ = σc: half.
        assert!((share((1.0 / f).to_degrees()) - 0.5).abs() < 1e-12);
        // The paper scenario's IMU (0.055°, ≈ 1.28 px) and the harsh one's (0.71°, ≈ 16.6 px).
        assert!((share(0.0548) - 0.38).abs() < 0.01, "{}", share(0.0548));
        assert!(share(0.714) < 0.004);
        // A non-finite σ counts as no information about the attitude noise: weighting as configured.
        assert_eq!(
            centroid_share_of_ray(1.0, f, &Vector3::repeat(f64::NAN)),
            1.0
        );
    }

    /// The pose shifts of a subset of points rebuild their part of the joint covariance (blocks and
    /// cross-blocks), whichever points and order are asked for; a malformed request gives no shifts.
    #[test]
    fn pose_shifts_rebuild_the_joint_covariance_of_the_points_asked_for() {
        // A 4-point joint covariance (cm-level, correlated) from a random factor.
        let f = nalgebra::DMatrix::from_fn(12, 7, |r, c| {
            0.01 * (((r * 7 + c * 3) % 11) as f64 - 5.0) / 5.0
        });
        let joint = &f * f.transpose();
        let points = [3usize, 0, 2];
        let shifts = pose_shifts(&joint, &points);
        assert_eq!(shifts.len(), 3);
        for (a, &pa) in points.iter().enumerate() {
            for (b, &pb) in points.iter().enumerate() {
                let mut got = nalgebra::Matrix3::zeros();
                for (k, da) in &shifts[a] {
                    if let Some((_, db)) = shifts[b].iter().find(|(j, _)| j == k) {
                        got += da * db.transpose();
                    }
                }
                let want = joint.fixed_view::<3, 3>(3 * pa, 3 * pb);
                assert!((got - want).norm() < 1e-9, "{pa}, {pb}: {got} vs {want}");
            }
        }
        assert!(pose_shifts(&joint, &[4]).iter().all(Vec::is_empty));
        assert!(pose_shifts(&joint, &[]).is_empty());
    }
}
