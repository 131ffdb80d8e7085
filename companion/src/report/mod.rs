//! Survey reports: JSON (full detail), `spans.csv` (one row per span and phase, contract 4, like the paper's
//! Table 7), GeoJSON (spans and spacers for GIS), one SVG profile plot per span and `poses.csv` (the adjusted
//! camera poses, [`poses`]).
//!
//! The caller (live service at the end of a survey, or `sagscope-ground replay`) builds a [`SurveyReport`] from
//! the span results and calls [`write_all`]. The JSON schema is documented in [`json`].

pub mod csv;
pub mod geojson;
pub mod json;
pub mod poses;
pub mod svg;

use std::path::{Path, PathBuf};

use sagscope_protocol::geodesy::Geodetic;
use serde::{Deserialize, Serialize};

use crate::ingest::AdjustedPose;
use crate::span::SpanResult;

/// Version of the JSON schema written by this code.
pub const SCHEMA_VERSION: u32 = 1;

/// Everything the reports are made from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurveyReport {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema_version: u32,
    /// Program and version that wrote it.
    pub generator: String,
    /// Survey session name or id, if any.
    pub session: Option<String>,
    /// WGS84 origin of the session's local ENU frame (all `_enu_m` values are relative to it). Without it no
    /// GeoJSON can be written.
    pub origin: Option<Geodetic>,
    /// One entry per span and phase, in line order.
    pub spans: Vec<SpanReport>,
}

impl SurveyReport {
    /// A report with the current schema version and this crate as the generator.
    pub fn new(session: Option<String>, origin: Option<Geodetic>, spans: Vec<SpanReport>) -> Self {
        Self {
            schema_version: SCHEMA_VERSION,
            generator: concat!("sagscope-companion ", env!("CARGO_PKG_VERSION")).to_owned(),
            session,
            origin,
            spans,
        }
    }
}

/// One span and phase.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpanReport {
    /// Span index, from 1 in line order.
    pub span: u32,
    /// Phase (bundle) label from the ledger, e.g. `L`, `M`, `R` (a single-bundle line uses one label).
    pub phase: String,
    /// Tower id at the span's start (A).
    pub from_tower: String,
    /// Tower id at the span's end (B).
    pub to_tower: String,
    /// Reference sag when known (truth from the sim, or a ground survey), m.
    pub true_sag_m: Option<f64>,
    /// The fit.
    pub result: SpanResult,
}

impl SpanReport {
    /// Reported sag minus reference, m.
    pub fn error_m(&self) -> Option<f64> {
        Some(self.result.sag_m? - self.true_sag_m?)
    }

    /// Error as a percentage of the reference.
    pub fn error_pct(&self) -> Option<f64> {
        let t = self.true_sag_m?;
        (t != 0.0)
            .then(|| 100.0 * self.error_m().unwrap_or(f64::NAN) / t)
            .filter(|v| v.is_finite())
    }

    /// File stem used for this span's plot: `profile_s03_L`.
    pub fn file_stem(&self) -> String {
        let phase: String = self
            .phase
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        format!("profile_s{:02}_{}", self.span, phase)
    }
}

/// Paths of the files written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReportPaths {
    /// `report.json`.
    pub json: PathBuf,
    /// `spans.csv`.
    pub csv: PathBuf,
    /// `spans.geojson`, when the report has an origin.
    pub geojson: Option<PathBuf>,
    /// One SVG per span and phase.
    pub svgs: Vec<PathBuf>,
    /// `poses.csv`, when there are poses.
    pub poses: Option<PathBuf>,
}

/// Why a report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// Creating or writing a file failed.
    #[error("writing {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Serialising JSON failed.
    #[error("encoding {path}: {source}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: serde_json::Error,
    },
    /// Drawing a plot failed.
    #[error("plotting {path}: {reason}")]
    Plot {
        /// The file.
        path: PathBuf,
        /// The cause, as text (plotters' error types are generic over the backend).
        reason: String,
    },
}

/// Write all reports into `dir` (created if missing): `report.json`, `spans.csv`, `spans.geojson` (when the
/// report has an origin), `profile_sNN_PHASE.svg` per span and phase, and `poses.csv` when `poses` has any.
pub fn write_all(
    dir: &Path,
    report: &SurveyReport,
    poses: &[AdjustedPose],
) -> Result<ReportPaths, ReportError> {
    std::fs::create_dir_all(dir).map_err(|source| ReportError::Io {
        path: dir.to_owned(),
        source,
    })?;
    let json = dir.join("report.json");
    json::write(&json, report)?;
    let csv = dir.join("spans.csv");
    write_text(&csv, &csv::to_csv(report))?;
    let geojson = match report.origin {
        Some(origin) => {
            let p = dir.join("spans.geojson");
            let text = geojson::to_geojson(report, origin);
            write_text(&p, &text)?;
            Some(p)
        }
        None => None,
    };
    let mut svgs = Vec::new();
    for s in &report.spans {
        let p = dir.join(format!("{}.svg", s.file_stem()));
        svg::write_profile(&p, s)?;
        svgs.push(p);
    }
    let poses = if poses.is_empty() {
        None
    } else {
        Some(self::poses::write(dir, poses)?)
    };
    Ok(ReportPaths {
        json,
        csv,
        geojson,
        svgs,
        poses,
    })
}

/// Write a text file, mapping the error.
pub(crate) fn write_text(path: &Path, text: &str) -> Result<(), ReportError> {
    std::fs::write(path, text).map_err(|source| ReportError::Io {
        path: path.to_owned(),
        source,
    })
}
