//! `spans.csv`: one row per span and phase, like the paper's Table 7 (contract 4).
//!
//! Columns, in order: the contract's `span,phase,from_tower,to_tower,true_sag_m,sag_m,parabola_sag_m,
//! catenary_sag_m,perp_sag_m,error_m,error_pct,sigma_m,n_spacers,status`, then `model,midspan_sag_m,
//! low_point_x_m,low_point_up_m,swing_deg,rms_m,n_outliers,clearance_m,sag_ref_temp_m,sag_max_temp_m,flags,
//! shared_sigma_m` (the part of `sigma_m` from errors the spacers share: the IMU's slow attitude bias).
//! `sag_m` is the reported (catenary, unless its fit failed: see `model`) engineering sag, `perp_sag_m` the
//! paper's perpendicular one; empty cells are unknown values. Numbers in metres with millimetre precision
//! (percentages with two decimals, angles with two).

use super::SurveyReport;
use crate::span::SpanFlag;

/// The header row.
pub const HEADER: &str = "span,phase,from_tower,to_tower,true_sag_m,sag_m,parabola_sag_m,catenary_sag_m,\
perp_sag_m,error_m,error_pct,sigma_m,n_spacers,status,model,midspan_sag_m,low_point_x_m,low_point_up_m,\
swing_deg,rms_m,n_outliers,clearance_m,sag_ref_temp_m,sag_max_temp_m,flags,shared_sigma_m";

/// The whole file.
pub fn to_csv(report: &SurveyReport) -> String {
    let mut out = String::from(HEADER);
    out.push('\n');
    for s in &report.spans {
        let r = &s.result;
        let rep = r.reported();
        let m3 = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.3}"));
        let m2 = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.2}"));
        let flags: Vec<String> = r
            .flags
            .iter()
            .map(|f| {
                serde_json::to_value(f)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_owned))
                    .unwrap_or_default()
            })
            .collect();
        let n_outliers = r.points.iter().filter(|p| p.outlier).count();
        let thermal = r.thermal.as_ref();
        let cells = [
            s.span.to_string(),
            field(&s.phase),
            field(&s.from_tower),
            field(&s.to_tower),
            m3(s.true_sag_m),
            m3(r.sag_m),
            m3(r.parabola.as_ref().map(|c| c.sag.sag_m)),
            m3(r.catenary.as_ref().map(|c| c.sag.sag_m)),
            m3(rep.map(|c| c.sag.perp_sag_m)),
            m3(s.error_m()),
            m2(s.error_pct()),
            m3(r.sigma_m),
            r.n_spacers.to_string(),
            r.status.label().to_owned(),
            rep.map_or(String::new(), |c| {
                serde_json::to_value(c.model)
                    .ok()
                    .and_then(|v| v.as_str().map(str::to_owned))
                    .unwrap_or_default()
            }),
            m3(rep.map(|c| c.sag.midspan_sag_m)),
            m3(rep.map(|c| c.sag.low_point.x_m)),
            m3(rep.map(|c| c.sag.low_point.position_enu_m[2])),
            m2(Some(r.frame.swing_angle_deg)),
            m3(rep.map(|c| c.rms_residual_m)),
            n_outliers.to_string(),
            m3(r.clearance.as_ref().map(|c| c.min_clearance_m)),
            m3(thermal.and_then(|t| t.at_reference).map(|t| t.sag_m)),
            m3(thermal.and_then(|t| t.at_max_design).map(|t| t.sag_m)),
            field(&flags.join(";")),
            m3(rep.map(|c| c.sag.shared_sigma_m)),
        ];
        out.push_str(&cells.join(","));
        out.push('\n');
    }
    out
}

/// Quote a text cell when it needs it (RFC 4180).
fn field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_owned()
    }
}

/// Whether any span carries `flag` (helper for summaries).
pub fn any_flag(report: &SurveyReport, flag: SpanFlag) -> bool {
    report.spans.iter().any(|s| s.result.flags.contains(&flag))
}
