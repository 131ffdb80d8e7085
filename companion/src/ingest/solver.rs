//! The solve step of the ground loop, behind a small trait so the service and replay drive any solver:
//! the real one (geometry + span fit) or a test double.

use nalgebra::{UnitQuaternion, Vector3};

use crate::store::{
    ConductorSamplesRecord, KeyframeRecord, SessionId, SessionRecord, SpanRecord, Store,
    StoreError, TiePointsRecord,
};

/// What one solve of a session produced.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveOutcome {
    /// Span × phase results (contract 4 columns).
    pub spans: Vec<SpanRecord>,
    /// Free-form counters and costs of the solve (stored with the solution).
    pub summary: serde_json::Value,
    /// The adjusted camera pose of every keyframe the adjustment used, in capture order (`poses.csv` of the
    /// reports; not stored: a replay of the database makes them again).
    pub poses: Vec<AdjustedPose>,
}

/// One keyframe's camera pose after the bundle adjustment: the exterior orientation the sags were measured
/// with (reported pose, boresight and, where modelled, the attitude bias corrected).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdjustedPose {
    /// The onboard's stream epoch and frame id (the keyframe's key in the store).
    pub epoch: u16,
    pub frame_id: u32,
    /// Capture time, µs of the onboard's clock.
    pub capture_time_us: u64,
    /// Camera centre, ENU metres about the session's origin.
    pub centre_enu_m: Vector3<f64>,
    /// `world (ENU) ← camera` (camera axes: x right, y down, z along the optical axis).
    pub world_from_camera: UnitQuaternion<f64>,
}

/// A solve failure that is not the store's: reported, stored nowhere, retried on the next update.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct SolverError(pub String);

/// Turns the stored keyframes of a session into span results.
pub trait SurveySolver: Send {
    /// Settings to store with each solution (so a solution says how it was made).
    fn settings(&self) -> serde_json::Value;

    /// Solves one session from all its keyframes (capture-time order, without repeats), their conductor
    /// samples and their tie points (any order; those of keyframes not in `keyframes` are ignored).
    fn solve(
        &mut self,
        session: &SessionRecord,
        keyframes: &[KeyframeRecord],
        samples: &[ConductorSamplesRecord],
        ties: &[TiePointsRecord],
    ) -> Result<SolveOutcome, SolverError>;
}

/// A stored solution and what made it.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionSolution {
    pub session: SessionRecord,
    pub solution_id: i64,
    pub n_keyframes: u32,
    pub outcome: SolveOutcome,
}

/// Why [`solve_session`] did not produce a solution.
#[derive(Debug, thiserror::Error)]
pub enum SolveSessionError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("session {session}: {source}")]
    Solver {
        session: SessionId,
        source: SolverError,
    },
}

/// Loads a session's keyframes, solves and stores the solution. `now_unix_ms` stamps the solution.
pub fn solve_session(
    store: &mut Store,
    session: SessionId,
    solver: &mut dyn SurveySolver,
    now_unix_ms: i64,
) -> Result<SessionSolution, SolveSessionError> {
    let record = store.session(session)?;
    let keyframes = store.keyframes(session)?;
    // The samples and tie points refine the solve but are not needed for it: a stored packet that no longer
    // decodes costs them, never the solution.
    let samples = store.conductor_samples(session).unwrap_or_else(|e| {
        tracing::warn!(session, error = %e, "conductor samples left out of the solve");
        Vec::new()
    });
    let ties = store.tie_points(session).unwrap_or_else(|e| {
        tracing::warn!(session, error = %e, "tie points left out of the solve");
        Vec::new()
    });
    let outcome = solver
        .solve(&record, &keyframes, &samples, &ties)
        .map_err(|source| SolveSessionError::Solver { session, source })?;
    let n_keyframes = u32::try_from(keyframes.len()).unwrap_or(u32::MAX);
    let solution_id = store.insert_solution(
        Some(session),
        now_unix_ms,
        n_keyframes,
        &solver.settings(),
        &outcome.summary,
        &outcome.spans,
    )?;
    Ok(SessionSolution {
        session: record,
        solution_id,
        n_keyframes,
        outcome,
    })
}
