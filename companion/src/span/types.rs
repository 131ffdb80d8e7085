//! Inputs, configuration, results and errors of the span fit.
//!
//! Inputs use nalgebra types in the session's local ENU frame (metres). Results use plain arrays so they
//! serialise directly into the JSON report (see `report::json` for the schema).

use nalgebra::{Matrix3, Vector2, Vector3};
use serde::{Deserialize, Serialize};

use super::thermal::{ThermalConfig, ThermalResult};

/// One triangulated spacer centre of one phase (bundle) of one span.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpanPoint {
    /// Spacer identifier (track id from association); carried through to the reports.
    pub id: u64,
    /// Position, local ENU metres.
    pub position_m: Vector3<f64>,
    /// 3×3 position covariance, ENU, m².
    pub covariance_m2: Matrix3<f64>,
}

/// An error shared by several spacers of a span (one window of the attitude bias about one camera axis,
/// [`crate::solve::SpacerEstimate::attitude_bias_shifts_m`], or one of the adjustment's common pose errors,
/// [`crate::solve::SpacerEstimate::pose_shifts_m`]): its 1σ shift of every point, ENU metres, in the order of
/// the span's points (zero for a point it does not touch).
#[derive(Debug, Clone, PartialEq)]
pub struct SharedError {
    pub shifts_m: Vec<Vector3<f64>>,
    /// The error is already part of each point's own covariance (`SpanPoint::covariance_m2`: the adjustment's
    /// marginal covariances hold the pose errors), so the fit counts only what it adds between points: the
    /// sum over such errors of `shift shiftᵀ` at each point is taken out of that point's covariance again.
    pub in_point_covariance: bool,
}

/// A known attachment height (from the tower ledger): the conductor attaches at the tower's station along the
/// line at this ENU up coordinate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttachHeight {
    /// ENU up coordinate of the attachment point, metres (ledger ground height + attachment height, converted
    /// into the session frame).
    pub up_m: f64,
    /// 1σ of `up_m`, metres (ledger accuracy).
    pub sigma_m: f64,
}

/// The two ends of a span: tower positions (horizontal, ENU) and optionally the attachment heights.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Attachments {
    /// Attachment at tower A (the span's `from` tower); `None` = estimate it from the fit.
    pub a: Option<AttachHeight>,
    /// Attachment at tower B (the span's `to` tower); `None` = estimate it from the fit.
    pub b: Option<AttachHeight>,
    /// Tower A centre, ENU east/north metres.
    pub tower_a_xy_m: Vector2<f64>,
    /// Tower B centre, ENU east/north metres.
    pub tower_b_xy_m: Vector2<f64>,
}

/// Gates and options of the span fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SpanConfig {
    /// Fewer spacers than this (beyond the attachment points) flags the span `few_spacers`.
    pub min_spacers: usize,
    /// Estimate the wind swing angle (plane tilted about the line); otherwise the plane is vertical.
    pub fit_swing: bool,
    /// Below this spread of heights (m, after removing the linear trend) the swing is not estimated.
    pub min_height_spread_for_swing_m: f64,
    /// Huber threshold of the robust fit, in units of the normalised residual.
    pub huber_k: f64,
    /// A spacer whose normalised residual exceeds this is flagged as an outlier and gets zero weight.
    pub outlier_sigma: f64,
    /// Iteration cap of the robust (IRLS) loop.
    pub max_irls_iterations: usize,
    /// Iteration cap of the Levenberg–Marquardt catenary fit.
    pub max_lm_iterations: usize,
    /// Floor on any point's 1σ (m), so a zero or tiny covariance cannot dominate the fit.
    pub min_sigma_m: f64,
    /// 1σ of a ledger attachment height, metres: how far the curve may pass from the tower ledger's
    /// attachment points (design data, ground height plus attachment height above it).
    pub ledger_sigma_m: f64,
    /// Fit the errors the spacers share ([`SharedError`]) with the curve (generalised least squares: a common
    /// shift is told from a sag change by its shape, and weighed by its σ); otherwise they only widen the
    /// σ, with the fit as without them.
    pub shared_errors_in_fit: bool,
    /// Samples along the span for clearance and profiles.
    pub profile_samples: usize,
    /// Temperature correction; `None` = not requested.
    pub thermal: Option<ThermalConfig>,
}

impl Default for SpanConfig {
    fn default() -> Self {
        Self {
            min_spacers: 3,
            fit_swing: true,
            min_height_spread_for_swing_m: 0.5,
            huber_k: 2.0,
            outlier_sigma: 4.0,
            max_irls_iterations: 30,
            max_lm_iterations: 100,
            min_sigma_m: 0.005,
            ledger_sigma_m: 0.05,
            shared_errors_in_fit: false,
            profile_samples: 201,
            thermal: None,
        }
    }
}

/// Which curve model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// y = a0 + a1 x + a2 x² (the paper's model); params `[a0, a1, a2]`.
    Parabola,
    /// y = y0 + c (cosh((x − x0)/c) − 1), exact catenary incl. inclined spans; params `[x0_m, y0_m, c_m]`.
    Catenary,
}

/// Overall state of a span's result, most severe first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpanStatus {
    /// Not enough data to fit any curve (fewer than 3 points incl. known attachments, or no x spread).
    Insufficient,
    /// Fitted, but with fewer than `min_spacers` spacers beyond the attachment points.
    FewSpacers,
    /// Fitted, but all spacers lie on one side of mid-span (the sag is an extrapolation).
    OneSided,
    /// Fitted normally.
    Ok,
}

impl SpanStatus {
    /// The lower-case label used in CSV and terminal output.
    pub fn label(self) -> &'static str {
        match self {
            SpanStatus::Insufficient => "insufficient",
            SpanStatus::FewSpacers => "few_spacers",
            SpanStatus::OneSided => "one_sided",
            SpanStatus::Ok => "ok",
        }
    }
}

/// Individual conditions found on a span (several may hold at once).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SpanFlag {
    /// See [`SpanStatus::Insufficient`].
    Insufficient,
    /// See [`SpanStatus::FewSpacers`].
    FewSpacers,
    /// See [`SpanStatus::OneSided`].
    OneSided,
    /// At least one spacer was flagged as an outlier (kept in the report, zero weight in the fit).
    Outliers,
    /// The catenary fit failed (e.g. the points bow upwards); the parabola is reported.
    CatenaryFailed,
    /// Attachment A was estimated from the fit (no ledger height).
    AttachAEstimated,
    /// Attachment B was estimated from the fit (no ledger height).
    AttachBEstimated,
    /// The swing angle was not estimated (too few points or too little height spread): plane assumed vertical.
    SwingNotEstimated,
    /// The curve's low point lies outside the span (steep inclined span): the low point is an attachment.
    LowPointAtSupport,
}

/// The conductor plane and the 2D (o-xy) frame in it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SpanFrame {
    /// Origin O of the 2D frame, ENU m: on the plane, at tower A's station, at ENU up = 0.
    pub origin_enu_m: [f64; 3],
    /// Unit x axis (horizontal, in the plane, from A towards B), ENU.
    pub x_axis_enu: [f64; 3],
    /// Unit y axis (in the plane, perpendicular to x, upwards; vertical when there is no swing), ENU.
    pub y_axis_enu: [f64; 3],
    /// Unit plane normal, ENU.
    pub normal_enu: [f64; 3],
    /// Wind swing angle φ of the plane from vertical about the line, degrees. The plane's y axis is
    /// `cos φ·up + sin φ·left` (left = up × (A→B)): positive φ = the sagging conductor blown to the right of
    /// the direction A→B.
    pub swing_angle_deg: f64,
    /// 1σ of the swing angle, degrees (0 when not estimated).
    pub swing_sigma_deg: f64,
    /// RMS out-of-plane distance of the spacers, m.
    pub plane_rms_m: f64,
}

/// Where an attachment point came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AttachSource {
    /// From the tower ledger.
    Ledger,
    /// Estimated from the fitted curve at the tower's station.
    Estimated,
}

/// An attachment point as used for the chord.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AttachResult {
    /// Where the height came from.
    pub source: AttachSource,
    /// Station along the span (2D frame x), m.
    pub x_m: f64,
    /// 2D frame y of the attachment (curve value at the station), m.
    pub y_m: f64,
    /// 1σ of `y_m`, m.
    pub sigma_m: f64,
    /// The attachment point, ENU m.
    pub position_enu_m: [f64; 3],
}

/// One spacer as used in (or flagged by) the fit.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PointResult {
    /// Spacer identifier.
    pub id: u64,
    /// Position, ENU m.
    pub position_enu_m: [f64; 3],
    /// 2D frame coordinates, m.
    pub x_m: f64,
    /// 2D frame coordinates, m.
    pub y_m: f64,
    /// Out-of-plane distance, m.
    pub out_of_plane_m: f64,
    /// 1σ of y (in-plane, from the covariance), m.
    pub sigma_y_m: f64,
    /// Residual y − parabola(x), m (`None` without a parabola fit).
    pub residual_parabola_m: Option<f64>,
    /// Residual y − catenary(x), m.
    pub residual_catenary_m: Option<f64>,
    /// Flagged as an outlier by the reported model's robust fit (zero weight there).
    pub outlier: bool,
    /// Final robust weight (0..1) in the reported model's fit.
    pub robust_weight: f64,
}

/// The curve's lowest point within the span.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LowPoint {
    /// Station, m.
    pub x_m: f64,
    /// 2D frame y, m.
    pub y_m: f64,
    /// ENU position, m.
    pub position_enu_m: [f64; 3],
    /// Whether the vertex lies strictly inside the span (else it is clamped to a support).
    pub inside_span: bool,
}

/// Sag numbers read off one fitted curve. All distances in metres.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SagReadout {
    /// Engineering sag: the largest distance between chord and curve measured along the plane's y axis
    /// (vertical when there is no swing). The reported value.
    pub sag_m: f64,
    /// 1σ of `sag_m`, propagated from the point covariances and the errors the spacers share.
    pub sag_sigma_m: f64,
    /// The part of `sag_sigma_m` from the errors the spacers share ([`SharedError`]: the attitude bias);
    /// 0 without any.
    #[serde(default)]
    pub shared_sigma_m: f64,
    /// Station of the largest sag.
    pub sag_x_m: f64,
    /// The paper's sag: the same largest distance measured perpendicular to the chord AB (= sag · cos β).
    pub perp_sag_m: f64,
    /// 1σ of `perp_sag_m`.
    pub perp_sag_sigma_m: f64,
    /// Chord–curve distance (along y) at mid-span.
    pub midspan_sag_m: f64,
    /// 1σ of `midspan_sag_m`.
    pub midspan_sag_sigma_m: f64,
    /// Chord slope angle β, degrees (positive when B is higher).
    pub chord_slope_deg: f64,
    /// The curve's low point.
    pub low_point: LowPoint,
}

/// One fitted model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CurveResult {
    /// Which model.
    pub model: ModelKind,
    /// Parameters (see [`ModelKind`]).
    pub params: [f64; 3],
    /// Parameter covariance from the point covariances and the errors the points share (not scaled by χ²).
    pub covariance: [[f64; 3]; 3],
    /// Sag readout.
    pub sag: SagReadout,
    /// RMS of the y residuals of the inlying spacers, m.
    pub rms_residual_m: f64,
    /// χ² per degree of freedom of the weighted fit (≈ 1 when the covariances are right); `None` without
    /// redundancy.
    pub chi2_reduced: Option<f64>,
    /// Points with non-zero weight (spacers + known attachments).
    pub n_used: usize,
    /// Robust iterations taken.
    pub iterations: usize,
}

/// Minimum clearance of the reported curve to a ground model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ClearanceResult {
    /// Minimum vertical distance conductor − ground, m.
    pub min_clearance_m: f64,
    /// Station of the minimum, m.
    pub at_x_m: f64,
    /// Conductor position at the minimum, ENU m.
    pub conductor_enu_m: [f64; 3],
    /// Ground height (ENU up) below it, m.
    pub ground_up_m: f64,
    /// Ground profile under the conductor: `[station_m, ground_up_m]`, where the ground model covers it.
    pub ground_profile: Vec<[f64; 2]>,
}

/// Everything known about one span and phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpanResult {
    /// Most severe condition.
    pub status: SpanStatus,
    /// All conditions found.
    pub flags: Vec<SpanFlag>,
    /// Human-readable notes (why something could not be done).
    pub notes: Vec<String>,
    /// Conductor plane and 2D frame.
    pub frame: SpanFrame,
    /// Horizontal distance between the tower stations, m.
    pub span_length_m: f64,
    /// Attachment at A.
    pub attach_a: Option<AttachResult>,
    /// Attachment at B.
    pub attach_b: Option<AttachResult>,
    /// Number of spacers given.
    pub n_spacers: usize,
    /// Spacers with their 2D coordinates, residuals and flags.
    pub points: Vec<PointResult>,
    /// The paper's parabola fit.
    pub parabola: Option<CurveResult>,
    /// The exact catenary fit.
    pub catenary: Option<CurveResult>,
    /// Which fit the reported sag comes from (catenary unless it failed).
    pub reported_model: Option<ModelKind>,
    /// Reported sag, m.
    pub sag_m: Option<f64>,
    /// Reported 1σ, m.
    pub sigma_m: Option<f64>,
    /// Temperature-corrected sags, when requested.
    pub thermal: Option<ThermalResult>,
    /// Ground clearance, when a ground model was given.
    pub clearance: Option<ClearanceResult>,
}

impl SpanResult {
    /// The fit the reported sag comes from.
    pub fn reported(&self) -> Option<&CurveResult> {
        match self.reported_model? {
            ModelKind::Catenary => self.catenary.as_ref(),
            ModelKind::Parabola => self.parabola.as_ref(),
        }
    }
}

/// Why a span could not be processed at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpanError {
    /// The two towers are (nearly) at the same horizontal position.
    #[error("towers coincide: horizontal distance {distance_m} m")]
    DegenerateTowers {
        /// Distance found.
        distance_m: f64,
    },
    /// A spacer position or covariance is not finite.
    #[error("spacer {id}: non-finite position or covariance")]
    NonFinitePoint {
        /// The spacer.
        id: u64,
    },
    /// A tower position or attachment height is not finite.
    #[error("non-finite tower position or attachment height")]
    NonFiniteAttachment,
    /// A shared error does not give one finite shift per point.
    #[error("shared error with {shifts} shift(s) for {points} point(s), or a non-finite shift")]
    BadSharedError {
        /// Points of the span.
        points: usize,
        /// Shifts given.
        shifts: usize,
    },
}
