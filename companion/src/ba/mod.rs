//! Bundle adjustment: Levenberg–Marquardt over cameras, a shared global block (boresight, calibration) and
//! points, with the points eliminated by the Schur complement.
//!
//! - [`model`]: the [`BundleModel`] trait a camera model implements (residual, analytic Jacobian blocks 2×C,
//!   2×3, 2×G, manifold updates, optional priors).
//! - [`solver`]: the LM loop, the block-sparse normal equations and the reduced camera system.
//! - [`cholesky`]: the profile (skyline) Cholesky factorisation of the reduced camera system.
//! - [`loss`]: robust losses.
//! - [`snavely`]: the BAL (Snavely) camera, for validation against Ceres.
//! - [`survey`]: sagscope's camera (pose + shared boresight / calibration) with RTK/IMU priors.

pub mod cholesky;
pub mod loss;
pub mod model;
pub mod snavely;
pub mod solver;
pub mod survey;

pub use loss::RobustLoss;
pub use model::{BundleModel, GlobalPrior, Linearization, Observation};
pub use solver::{
    BundleState, SolverOptions, SolverSummary, TerminationReason, prior_responses, solve,
};

/// Why a bundle adjustment could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BaError {
    /// An observation refers to a camera or point that does not exist.
    #[error("observation {index} refers to camera {camera} / point {point} out of range")]
    IndexOutOfRange {
        /// Observation index.
        index: usize,
        /// Camera index.
        camera: usize,
        /// Point index.
        point: usize,
    },
    /// An observed value or a parameter is not finite.
    #[error("non-finite {what} at index {index}")]
    NonFinite {
        /// What was not finite.
        what: &'static str,
        /// Where.
        index: usize,
    },
    /// The initial cost could not be evaluated (every observation invalid, or NaN).
    #[error("the initial cost is not finite")]
    InitialCostNotFinite,
    /// Nothing to adjust.
    #[error("the problem has no observations")]
    Empty,
    /// The reduced camera system cannot be factored (a camera or point the observations do not fix).
    #[error("the reduced camera system is singular")]
    Singular,
}
