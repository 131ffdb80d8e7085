//! Span models: from triangulated spacer centres of one span and phase to the sag a line engineer acts on.
//!
//! Pipeline of [`fit_span`]: conductor plane (vertical or swung by wind, [`plane`]) → the paper's 2D frame in it
//! (x along the span from tower A, y upwards) → attachment observations from the ledger → robust weighted fits
//! of the paper's parabola and the exact catenary ([`robust`], [`curve`]) → sag read-outs with 1σ
//! ([`sag`]) → flags (few spacers, one-sided, outliers) → temperature correction ([`thermal`]) and clearance
//! to a ground model ([`clearance`]). [`paper`] keeps the paper's own read-out for comparison.

pub mod clearance;
pub mod curve;
pub mod fit;
pub mod paper;
pub mod plane;
pub mod robust;
pub mod sag;
pub mod thermal;
pub mod types;

pub use clearance::{GroundError, GroundModel};
pub use curve::Curve;
pub use fit::{fit_span, fit_span_shared, isotropic_covariance, reported_curve};
pub use paper::{PaperSag, paper_sag};
pub use thermal::{ConductorData, ThermalConfig, ThermalResult};
pub use types::*;
