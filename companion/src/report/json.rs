//! `report.json`: the full detail of a survey.
//!
//! # Schema (version 1)
//!
//! The file is the serde serialisation of [`SurveyReport`](super::SurveyReport); every object rejects unknown
//! fields when read back, so the Rust types are the schema. Units are in the names (`_m` metres, `_deg`
//! degrees, `_c` °C, `_n` newtons, `_enu_m` local ENU metres about `origin`). Absent values are `null`.
//!
//! ```text
//! {
//!   "schema_version": 1, "generator": "sagscope-companion 0.1.0", "session": "…" | null,
//!   "origin": { "lat_deg", "lon_deg", "h_m" } | null,        WGS84 origin of the ENU frame
//!   "spans": [ {
//!     "span": 3, "phase": "L", "from_tower": "T03", "to_tower": "T04", "true_sag_m": 12.34 | null,
//!     "result": {
//!       "status": "ok" | "one_sided" | "few_spacers" | "insufficient",
//!       "flags": [ "outliers", "catenary_failed", "attach_a_estimated", "attach_b_estimated",
//!                  "swing_not_estimated", "low_point_at_support", "one_sided", "few_spacers", "insufficient" ],
//!       "notes": [ "…why something could not be done…" ],
//!       "frame": { "origin_enu_m": [e,n,u], "x_axis_enu", "y_axis_enu", "normal_enu",
//!                  "swing_angle_deg", "swing_sigma_deg", "plane_rms_m" },
//!       "span_length_m": 401.2,
//!       "attach_a" / "attach_b": { "source": "ledger" | "estimated", "x_m", "y_m", "sigma_m",
//!                                  "position_enu_m" } | null,
//!       "n_spacers": 8,
//!       "points": [ { "id", "position_enu_m", "x_m", "y_m", "out_of_plane_m", "sigma_y_m",
//!                     "residual_parabola_m" | null, "residual_catenary_m" | null, "outlier", "robust_weight" } ],
//!       "parabola" / "catenary": {
//!           "model": "parabola" | "catenary",
//!           "params": [a0, a1, a2] | [x0_m, y0_m, c_m], "covariance": [[…],[…],[…]],
//!           "sag": { "sag_m", "sag_sigma_m", "shared_sigma_m", "sag_x_m", "perp_sag_m", "perp_sag_sigma_m",
//!                    "midspan_sag_m", "midspan_sag_sigma_m", "chord_slope_deg",
//!                    "low_point": { "x_m", "y_m", "position_enu_m", "inside_span" } },
//!           "rms_residual_m", "chi2_reduced" | null, "n_used", "iterations" } | null,
//!       "reported_model": "catenary" | "parabola" | null,
//!       "sag_m": 12.3 | null, "sigma_m": 0.04 | null,          the reported (engineering) sag and its 1σ
//!       "thermal": { "possible", "reason" | null, "measured_temp_c", "measured_tension_n",
//!                    "at_reference" / "at_max_design": { "temp_c", "sag_m", "sigma_m",
//!                                                      "horizontal_tension_n" } | null } | null,
//!       "clearance": { "min_clearance_m", "at_x_m", "conductor_enu_m", "ground_up_m",
//!                      "ground_profile": [[x_m, ground_up_m], …] } | null
//!     } } ]
//! }
//! ```
//!
//! Sag definitions: `sag_m` is the largest distance between chord and curve along the plane's y axis
//! (vertical without wind swing: the engineering definition); `perp_sag_m` is the paper's, measured
//! perpendicular to the chord (= `sag_m`·cos β); `midspan_sag_m` is taken at mid-span. The 2D frame (x along
//! the span from tower A, y up in the conductor plane) is described by `frame`.

use std::path::Path;

use super::{ReportError, SurveyReport};

/// Serialise the report as pretty JSON.
pub fn to_json(report: &SurveyReport) -> Result<String, serde_json::Error> {
    serde_json::to_string_pretty(report)
}

/// Read a report back (validates against the schema: unknown or missing fields are errors).
pub fn from_json(text: &str) -> Result<SurveyReport, serde_json::Error> {
    serde_json::from_str(text)
}

/// Write `report.json`.
pub fn write(path: &Path, report: &SurveyReport) -> Result<(), ReportError> {
    let text = to_json(report).map_err(|source| ReportError::Json {
        path: path.to_owned(),
        source,
    })?;
    super::write_text(path, &text)
}
