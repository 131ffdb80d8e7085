//! The real solver of the ground loop: stored keyframes → [`solve_survey`] (association, triangulation,
//! bundle adjustment) → per span and phase [`crate::span::fit_span_shared`] → span records whose `detail` is the full
//! [`SpanReport`] (so reports can be rebuilt from the store).

use std::collections::BTreeMap;

use nalgebra::{DMatrix, Matrix3, UnitQuaternion, Vector2, Vector3};
use sagscope_protocol::geodesy::LocalFrame;

use super::solver::{AdjustedPose, SolveOutcome, SolverError, SurveySolver};
use super::survey::{solve_curve_samples, solve_keyframes, solve_seqs, solve_tie_tracks};
use crate::curves::{CurveConfig, CurveStats, PhaseCurve, control_points};
use crate::ledger::{LedgerEnu, TowerLedger};
use crate::report::SpanReport;
use crate::solve::{
    BIAS_WINDOWS_PER_TAU, SolveConfig, SpacerEstimate, SurveyInput, SurveySolution, solve_survey,
};
use crate::span::{
    AttachHeight, Attachments, GroundModel, SharedError, SpanConfig, SpanPoint, fit_span_shared,
};
use crate::store::{
    ConductorSamplesRecord, KeyframeRecord, SessionRecord, SpanRecord, TiePointsRecord,
};

/// Reference sags (span from 1, phase name) → metres, e.g. from the sim's `truth.json`.
pub type ReferenceSags = BTreeMap<(u32, String), f64>;

/// Geometry solve + span fit with fixed settings.
#[derive(Debug, Clone)]
pub struct PipelineSolver {
    pub ledger: TowerLedger,
    /// Terrain points as `terrain.csv` text (contract 2), converted per session origin.
    pub terrain_csv: Option<String>,
    pub reference: ReferenceSags,
    pub solve: SolveConfig,
    pub span: SpanConfig,
    /// Whether and how the conductor samples refine the solve (a second solve, [`crate::curves`]).
    pub curves: CurveConfig,
    /// The settings as written to each solution.
    pub settings_json: serde_json::Value,
}

impl SurveySolver for PipelineSolver {
    fn settings(&self) -> serde_json::Value {
        self.settings_json.clone()
    }

    fn solve(
        &mut self,
        session: &SessionRecord,
        keyframes: &[KeyframeRecord],
        samples: &[ConductorSamplesRecord],
        ties: &[TiePointsRecord],
    ) -> Result<SolveOutcome, SolverError> {
        let frame = LocalFrame::new(session.header.origin);
        let ledger = self.ledger.to_enu(&frame);
        let [w, x, y, z] = session.header.boresight_wxyz;
        let mut input = SurveyInput {
            camera: session.header.camera,
            boresight: UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
            keyframes: solve_keyframes(keyframes),
            ledger: ledger.clone(),
            control_points: Vec::new(),
            tie_tracks: solve_tie_tracks(keyframes, ties),
        };
        let ground = match &self.terrain_csv {
            Some(text) => Some(
                GroundModel::from_csv_str(text, &frame)
                    .map_err(|e| SolverError(format!("terrain: {e}")))?,
            ),
            None => None,
        };
        let mut solution =
            solve_survey(&input, &self.solve).map_err(|e| SolverError(e.to_string()))?;
        let mut reports = self.fit_all(&ledger, &solution, ground.as_ref())?;
        let mut wall_time_s = solution.stats.wall_time_s;
        // The conductors' curves: a second solve with the samples near the first one's curves.
        let mut curve_stats = None;
        if self.curves.enabled() && !samples.is_empty() {
            let curves: Vec<PhaseCurve> = reports
                .iter()
                .filter_map(|r| {
                    PhaseCurve::from_span(
                        r.span,
                        &r.phase,
                        &r.result,
                        self.curves.tower_clearance_m,
                        self.curves.station_step_m,
                    )
                })
                .collect();
            let (points, stats) = control_points(
                &solve_curve_samples(keyframes, samples),
                &solution.poses,
                &solution.camera,
                &curves,
                &self.curves,
            );
            curve_stats = Some(stats);
            if !points.is_empty() {
                input.control_points = points;
                let second = solve_survey(&input, &self.solve)
                    .map_err(|e| SolverError(e.to_string()))
                    .and_then(|s| Ok((self.fit_all(&ledger, &s, ground.as_ref())?, s)));
                match second {
                    Ok((r, s)) => {
                        wall_time_s += s.stats.wall_time_s;
                        reports = r;
                        solution = s;
                    }
                    Err(e) => {
                        tracing::warn!(error = %e, "the solve with the conductor samples failed; the first one stands");
                    }
                }
            }
        }
        let spans = reports
            .iter()
            .map(span_record)
            .collect::<Result<Vec<_>, _>>()?;
        Ok(SolveOutcome {
            spans,
            summary: solve_summary(&solution, curve_stats, wall_time_s),
            poses: adjusted_poses(keyframes, &solution),
        })
    }
}

/// The refined poses of a solution under their keyframes' store keys, in capture order.
fn adjusted_poses(keyframes: &[KeyframeRecord], solution: &SurveySolution) -> Vec<AdjustedPose> {
    let by_seq: std::collections::HashMap<u32, &KeyframeRecord> =
        solve_seqs(keyframes).into_iter().zip(keyframes).collect();
    let mut poses: Vec<AdjustedPose> = solution
        .poses
        .iter()
        .filter_map(|p| {
            let k = by_seq.get(&p.seq)?;
            Some(AdjustedPose {
                epoch: k.epoch,
                frame_id: k.frame_id,
                capture_time_us: k.capture_time_us,
                centre_enu_m: p.centre_m,
                world_from_camera: p.world_from_camera,
            })
        })
        .collect();
    poses.sort_by_key(|p| (p.capture_time_us, p.epoch, p.frame_id));
    poses
}

/// The counters and costs of a solve, as stored with its solution (`wall_time_s`: every solve it took).
fn solve_summary(
    solution: &SurveySolution,
    curves: Option<CurveStats>,
    wall_time_s: f64,
) -> serde_json::Value {
    let st = &solution.stats;
    let mut summary = serde_json::json!({
        "n_keyframes": st.n_keyframes,
        "n_detections": st.n_detections,
        "n_associated": st.n_associated,
        "n_tracks_rejected": st.n_tracks_rejected,
        "n_spacers": solution.spacers.len(),
        "ba_iterations": st.ba_iterations,
        "initial_cost": st.initial_cost,
        "final_cost": st.final_cost,
        "reprojection_rms_px": st.reprojection_rms_px,
        "variance_factor": st.variance_factor,
        "wall_time_s": wall_time_s,
    });
    if let Some(c) = curves {
        let mut counts = serde_json::to_value(c).unwrap_or_default();
        counts["n_kept_in_adjustment"] = st.n_control_observations.into();
        counts["rms_px"] = st.control_rms_px.into();
        summary["curve_samples"] = counts;
    }
    if st.n_tie_observations > 0 {
        summary["tie_points"] = serde_json::json!({
            "n_tracks": st.n_tie_tracks,
            "n_observations": st.n_tie_observations,
            "rms_px": st.tie_rms_px,
            "sigma_px": st.sigma_tie_px,
        });
    }
    summary
}

/// A span report as its store record (the report itself is the record's `detail`).
fn span_record(report: &SpanReport) -> Result<SpanRecord, SolverError> {
    let r = &report.result;
    Ok(SpanRecord {
        span: report.span,
        phase: report.phase.clone(),
        from_tower: report.from_tower.clone(),
        to_tower: report.to_tower.clone(),
        true_sag_m: report.true_sag_m,
        sag_m: r.sag_m,
        parabola_sag_m: r.parabola.as_ref().map(|c| c.sag.sag_m),
        catenary_sag_m: r.catenary.as_ref().map(|c| c.sag.sag_m),
        perp_sag_m: r.reported().map(|c| c.sag.perp_sag_m),
        sigma_m: r.sigma_m,
        n_spacers: u32::try_from(r.n_spacers).unwrap_or(u32::MAX),
        status: r.status.label().to_owned(),
        detail: serde_json::to_value(report)
            .map_err(|e| SolverError(format!("span report: {e}")))?,
    })
}

impl PipelineSolver {
    /// Every span × phase of a solution, fitted.
    fn fit_all(
        &self,
        ledger: &LedgerEnu,
        solution: &SurveySolution,
        ground: Option<&GroundModel>,
    ) -> Result<Vec<SpanReport>, SolverError> {
        let mut groups: BTreeMap<(usize, usize), Vec<&SpacerEstimate>> = BTreeMap::new();
        for s in &solution.spacers {
            groups.entry((s.span, s.phase)).or_default().push(s);
        }
        groups
            .into_iter()
            .map(|((span, phase), spacers)| self.fit_one(ledger, span, phase, &spacers, ground))
            .collect()
    }

    fn fit_one(
        &self,
        ledger: &LedgerEnu,
        span: usize,
        phase: usize,
        spacers: &[&SpacerEstimate],
        ground: Option<&GroundModel>,
    ) -> Result<SpanReport, SolverError> {
        let (ta, tb) = ledger
            .span_towers(span)
            .ok_or_else(|| SolverError(format!("spacers assigned to unknown span {span}")))?;
        let phase_name = spacers
            .iter()
            .find_map(|s| s.phase_name.clone())
            .or_else(|| ledger.phase_names(span).get(phase).cloned())
            .unwrap_or_else(|| format!("P{}", phase + 1));
        let attach = |t: &crate::ledger::TowerEnu| {
            t.attach_heights_m
                .iter()
                .find(|(name, _)| *name == phase_name)
                .map(|(_, h)| AttachHeight {
                    up_m: t.ground_m.z + h,
                    sigma_m: self.span.ledger_sigma_m,
                })
        };
        let attachments = Attachments {
            a: attach(ta),
            b: attach(tb),
            tower_a_xy_m: Vector2::new(ta.ground_m.x, ta.ground_m.y),
            tower_b_xy_m: Vector2::new(tb.ground_m.x, tb.ground_m.y),
        };
        let points: Vec<SpanPoint> = spacers
            .iter()
            .map(|s| SpanPoint {
                id: s.id as u64,
                position_m: s.position_m,
                covariance_m2: s.covariance_m2,
            })
            .collect();
        let mut shared = shared_bias_errors(spacers);
        shared.extend(shared_pose_errors(spacers));
        let result = fit_span_shared(&points, &shared, &attachments, &self.span, ground)
            .map_err(|e| SolverError(format!("span {span} phase {phase_name}: {e}")))?;
        let span_u32 = u32::try_from(span).unwrap_or(u32::MAX);
        Ok(SpanReport {
            span: span_u32,
            phase: phase_name.clone(),
            from_tower: ta.id.clone(),
            to_tower: tb.id.clone(),
            true_sag_m: self.reference.get(&(span_u32, phase_name)).copied(),
            result,
        })
    }
}

/// Rebuilds the span reports stored in a solution's span details (skips details that are not reports).
pub fn span_reports(spans: &[SpanRecord]) -> Vec<SpanReport> {
    spans
        .iter()
        .filter_map(|s| serde_json::from_value(s.detail.clone()).ok())
        .collect()
}

/// The adjustment's common pose errors of a span's spacers ([`SpacerEstimate::pose_shifts_m`]): one shared
/// error per eigen-component that moves any of them, zero for a spacer it does not move.
fn shared_pose_errors(spacers: &[&SpacerEstimate]) -> Vec<SharedError> {
    let mut keys: Vec<u32> = spacers
        .iter()
        .flat_map(|s| s.pose_shifts_m.iter().map(|(k, _)| *k))
        .collect();
    keys.sort_unstable();
    keys.dedup();
    keys.into_iter()
        .map(|k| SharedError {
            shifts_m: spacers
                .iter()
                .map(|s| {
                    s.pose_shifts_m
                        .iter()
                        .find(|(j, _)| *j == k)
                        .map_or_else(Vector3::zeros, |(_, d)| *d)
                })
                .collect(),
            in_point_covariance: true,
        })
        .collect()
}

/// The attitude-bias errors a span's spacers share ([`SpacerEstimate::attitude_bias_shifts_m`]), as independent
/// errors: per camera axis, the windows that any of them has are correlated by
/// `exp(−|i − j| / BIAS_WINDOWS_PER_TAU)`, so with `C = L Lᵀ` error `k` moves point `p` by `Σ_i L_ik · shift_pi`
/// (the shift zero where a point has no view in window `i`).
fn shared_bias_errors(spacers: &[&SpacerEstimate]) -> Vec<SharedError> {
    let mut windows: Vec<i64> = spacers
        .iter()
        .flat_map(|s| s.attitude_bias_shifts_m.iter().map(|(w, _)| *w))
        .collect();
    windows.sort_unstable();
    windows.dedup();
    let n = windows.len();
    let corr = DMatrix::from_fn(n, n, |i, j| {
        (-((windows[i] - windows[j]).abs() as f64) / BIAS_WINDOWS_PER_TAU).exp()
    });
    let Some(chol) = corr.cholesky() else {
        return Vec::new();
    };
    let l = chol.l();
    // shift[i][p]: point p's shifts (a column per axis) for window i, zero where it has no view in it.
    let shift: Vec<Vec<Matrix3<f64>>> = windows
        .iter()
        .map(|w| {
            spacers
                .iter()
                .map(|s| {
                    s.attitude_bias_shifts_m
                        .iter()
                        .find(|(k, _)| k == w)
                        .map_or_else(Matrix3::zeros, |(_, m)| *m)
                })
                .collect()
        })
        .collect();
    let mut out = Vec::with_capacity(3 * n);
    for axis in 0..3 {
        for k in 0..n {
            let shifts_m = (0..spacers.len())
                .map(|p| (k..n).map(|i| shift[i][p].column(axis) * l[(i, k)]).sum())
                .collect();
            out.push(SharedError {
                shifts_m,
                in_point_covariance: false,
            });
        }
    }
    out
}
