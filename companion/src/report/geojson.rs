//! `spans.geojson`: an RFC 7946 FeatureCollection for GIS, in WGS84 longitude/latitude with ellipsoidal height
//! as the third coordinate.
//!
//! Features:
//! - one `LineString` per span and phase: the reported fitted conductor curve between the attachment points
//!   (`kind: "span"`, with span, phase, towers, sags, 1σ, reference and error, status, flags, clearance);
//! - one `Point` per spacer (`kind: "spacer"`, with span, phase, id, outlier flag, residual, 1σ);
//! - one `Point` per span for the low point (`kind: "low_point"`).

use nalgebra::Vector3;
use sagscope_protocol::geodesy::{Geodetic, LocalFrame};
use serde_json::{Value, json};

use super::{SpanReport, SurveyReport};
use crate::span::reported_curve;

/// Samples along a span's curve.
const CURVE_SAMPLES: usize = 41;

/// The FeatureCollection as text.
pub fn to_geojson(report: &SurveyReport, origin: Geodetic) -> String {
    let frame = LocalFrame::new(origin);
    let mut features = Vec::new();
    for s in &report.spans {
        features.extend(span_features(s, &frame));
    }
    let fc = json!({ "type": "FeatureCollection", "features": features });
    serde_json::to_string_pretty(&fc).unwrap_or_else(|_| String::from("{}"))
}

fn position(frame: &LocalFrame, enu: &[f64; 3]) -> Value {
    let g = frame.to_geodetic(&Vector3::from(*enu));
    json!([round(g.lon_deg, 9), round(g.lat_deg, 9), round(g.h_m, 3)])
}

fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

fn span_features(s: &SpanReport, frame: &LocalFrame) -> Vec<Value> {
    let r = &s.result;
    let mut out = Vec::new();
    let base = |kind: &str| {
        json!({
            "kind": kind,
            "span": s.span,
            "phase": s.phase,
            "from_tower": s.from_tower,
            "to_tower": s.to_tower,
        })
    };
    if let (Some(curve), Some(a), Some(b)) = (reported_curve(r), &r.attach_a, &r.attach_b) {
        let o = Vector3::from(r.frame.origin_enu_m);
        let ex = Vector3::from(r.frame.x_axis_enu);
        let ey = Vector3::from(r.frame.y_axis_enu);
        let coords: Vec<Value> = (0..CURVE_SAMPLES)
            .map(|i| {
                let x = a.x_m + (b.x_m - a.x_m) * i as f64 / (CURVE_SAMPLES - 1) as f64;
                let p = o + x * ex + curve.eval(x) * ey;
                position(frame, &p.into())
            })
            .collect();
        let mut props = base("span");
        let rep = r.reported();
        if let Value::Object(m) = &mut props {
            m.insert("status".into(), json!(r.status));
            m.insert("flags".into(), json!(r.flags));
            m.insert("model".into(), json!(r.reported_model));
            m.insert("sag_m".into(), json!(r.sag_m));
            m.insert("sigma_m".into(), json!(r.sigma_m));
            m.insert("perp_sag_m".into(), json!(rep.map(|c| c.sag.perp_sag_m)));
            m.insert(
                "midspan_sag_m".into(),
                json!(rep.map(|c| c.sag.midspan_sag_m)),
            );
            m.insert(
                "parabola_sag_m".into(),
                json!(r.parabola.as_ref().map(|c| c.sag.sag_m)),
            );
            m.insert(
                "catenary_sag_m".into(),
                json!(r.catenary.as_ref().map(|c| c.sag.sag_m)),
            );
            m.insert("true_sag_m".into(), json!(s.true_sag_m));
            m.insert("error_m".into(), json!(s.error_m()));
            m.insert("error_pct".into(), json!(s.error_pct()));
            m.insert("n_spacers".into(), json!(r.n_spacers));
            m.insert("span_length_m".into(), json!(r.span_length_m));
            m.insert("swing_angle_deg".into(), json!(r.frame.swing_angle_deg));
            m.insert(
                "clearance_m".into(),
                json!(r.clearance.as_ref().map(|c| c.min_clearance_m)),
            );
        }
        out.push(json!({
            "type": "Feature",
            "geometry": { "type": "LineString", "coordinates": coords },
            "properties": props,
        }));
        if let Some(c) = rep {
            let mut props = base("low_point");
            if let Value::Object(m) = &mut props {
                m.insert("x_m".into(), json!(c.sag.low_point.x_m));
                m.insert("inside_span".into(), json!(c.sag.low_point.inside_span));
            }
            out.push(json!({
                "type": "Feature",
                "geometry": { "type": "Point",
                              "coordinates": position(frame, &c.sag.low_point.position_enu_m) },
                "properties": props,
            }));
        }
    }
    for p in &r.points {
        let mut props = base("spacer");
        if let Value::Object(m) = &mut props {
            m.insert("id".into(), json!(p.id));
            m.insert("outlier".into(), json!(p.outlier));
            m.insert("x_m".into(), json!(p.x_m));
            m.insert("sigma_y_m".into(), json!(p.sigma_y_m));
            m.insert(
                "residual_m".into(),
                json!(p.residual_catenary_m.or(p.residual_parabola_m)),
            );
        }
        out.push(json!({
            "type": "Feature",
            "geometry": { "type": "Point", "coordinates": position(frame, &p.position_enu_m) },
            "properties": props,
        }));
    }
    out
}
