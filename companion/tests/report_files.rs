//! Report files validate: JSON parses into the documented schema, spans.csv follows contract 4, GeoJSON parses
//! with a real GeoJSON parser, SVG is well-formed XML.

use std::str::FromStr;

use nalgebra::{Vector2, Vector3};
use sagscope_companion::report::{self, SpanReport, SurveyReport, json};
use sagscope_companion::span::curve::cosh_m1;
use sagscope_companion::span::{
    AttachHeight, Attachments, GroundModel, SpanConfig, SpanPoint, fit_span, isotropic_covariance,
};
use sagscope_protocol::geodesy::{Geodetic, LocalFrame};

const ORIGIN: (f64, f64, f64) = (30.5, 114.3, 25.0);

/// A span along east from `a_e`: catenary with parameter c, attachments at 40 m (A) and 40 + dh (B).
fn span(
    index: u32,
    a_e: f64,
    length: f64,
    c: f64,
    dh: f64,
    n: usize,
    ground: &GroundModel,
) -> SpanReport {
    // Vertex x0 such that y(L) − y(0) = dh (bisection), y(0) = 40.
    let (mut lo, mut hi) = (-3000.0, 3000.0);
    let y = |x: f64, x0: f64| c * cosh_m1((x - x0) / c);
    for _ in 0..200 {
        let mid: f64 = 0.5 * (lo + hi);
        if y(length, mid) - y(0.0, mid) > dh {
            lo = mid
        } else {
            hi = mid
        }
    }
    let x0 = 0.5 * (lo + hi);
    let z = |x: f64| 40.0 + y(x, x0) - y(0.0, x0);
    let pts: Vec<SpanPoint> = (0..n)
        .map(|i| {
            let x = length * (0.1 + 0.8 * i as f64 / (n.max(2) - 1) as f64);
            let mut p = Vector3::new(a_e + x, 5.0, z(x));
            if i == 3 && n > 6 {
                p.z -= 2.5; // one outlier to show
            }
            SpanPoint {
                id: 1000 * index as u64 + i as u64,
                position_m: p,
                covariance_m2: isotropic_covariance(0.08),
            }
        })
        .collect();
    let attach = Attachments {
        a: Some(AttachHeight {
            up_m: z(0.0),
            sigma_m: 0.05,
        }),
        b: Some(AttachHeight {
            up_m: z(length),
            sigma_m: 0.05,
        }),
        tower_a_xy_m: Vector2::new(a_e, 0.0),
        tower_b_xy_m: Vector2::new(a_e + length, 0.0),
    };
    let result = fit_span(&pts, &attach, &SpanConfig::default(), Some(ground)).unwrap();
    let m = dh / length;
    let xs = x0 + c * m.asinh();
    let truth = z(0.0) + m * xs - z(xs);
    SpanReport {
        span: index,
        phase: "L".to_owned(),
        from_tower: format!("T{:02}", index),
        to_tower: format!("T{:02}", index + 1),
        true_sag_m: Some(truth),
        result,
    }
}

fn survey() -> SurveyReport {
    let mut g = Vec::new();
    for i in -5..90 {
        for j in -10..10 {
            let e = i as f64 * 10.0;
            g.push(Vector3::new(
                e,
                j as f64 * 10.0,
                2.0 + 3.0 * (e / 120.0).sin(),
            ));
        }
    }
    let ground = GroundModel::from_enu_points(g).unwrap();
    let spans = vec![
        span(1, 0.0, 400.0, 1200.0, 12.0, 8, &ground),
        span(2, 400.0, 380.0, 1500.0, -20.0, 2, &ground),
    ];
    let origin = Geodetic::new(ORIGIN.0, ORIGIN.1, ORIGIN.2).unwrap();
    SurveyReport::new(Some("test-session".to_owned()), Some(origin), spans)
}

#[test]
fn all_report_files_validate() {
    let dir = tempfile::tempdir().unwrap();
    let rep = survey();
    let pose = sagscope_companion::ingest::AdjustedPose {
        epoch: 3,
        frame_id: 41,
        capture_time_us: 41_000_000,
        centre_enu_m: nalgebra::Vector3::new(10.0, -4.0, 45.0),
        world_from_camera: nalgebra::UnitQuaternion::identity(),
    };
    let paths = report::write_all(dir.path(), &rep, &[pose]).unwrap();
    if let Ok(keep) = std::env::var("SAGSCOPE_KEEP_REPORT") {
        // For looking at the pictures: SAGSCOPE_KEEP_REPORT=/tmp/report cargo test --test report_files
        report::write_all(std::path::Path::new(&keep), &rep, &[pose]).unwrap();
    }

    // JSON: parses back into the schema types, with the same content.
    let text = std::fs::read_to_string(&paths.json).unwrap();
    let back = json::from_json(&text).unwrap();
    assert_eq!(back.schema_version, report::SCHEMA_VERSION);
    assert_eq!(back.spans.len(), 2);
    for (a, b) in back.spans.iter().zip(&rep.spans) {
        assert_eq!(a.span, b.span);
        assert_eq!(a.result.status, b.result.status);
        assert_eq!(a.result.points.len(), b.result.points.len());
        assert!((a.result.sag_m.unwrap() - b.result.sag_m.unwrap()).abs() < 1e-12);
    }
    // The schema is strict: an unknown field is rejected.
    let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
    v["spans"][0]["surprise"] = serde_json::json!(1);
    assert!(json::from_json(&v.to_string()).is_err());

    // CSV: contract 4's columns first, one row per span, numbers where expected.
    let csv = std::fs::read_to_string(&paths.csv).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let contract = [
        "span",
        "phase",
        "from_tower",
        "to_tower",
        "true_sag_m",
        "sag_m",
        "parabola_sag_m",
        "catenary_sag_m",
        "perp_sag_m",
        "error_m",
        "error_pct",
        "sigma_m",
        "n_spacers",
        "status",
    ];
    assert_eq!(&header[..contract.len()], &contract);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 2);
    for (row, s) in rows.iter().zip(&rep.spans) {
        assert_eq!(row.len(), header.len());
        let col = |name: &str| row[header.iter().position(|h| *h == name).unwrap()];
        let sag: f64 = col("sag_m").parse().unwrap();
        let cat: f64 = col("catenary_sag_m").parse().unwrap();
        assert_eq!(sag, cat, "sag_m is the catenary value");
        let truth: f64 = col("true_sag_m").parse().unwrap();
        let err: f64 = col("error_m").parse().unwrap();
        assert!((err - (sag - truth)).abs() <= 0.0011);
        assert!((truth - s.true_sag_m.unwrap()).abs() < 0.0006);
        assert_eq!(col("status"), s.result.status.label());
    }
    assert_eq!(
        rows[1][header.iter().position(|h| *h == "status").unwrap()],
        "few_spacers"
    );

    // GeoJSON: a FeatureCollection with one line per span, a low point per span and a point per spacer,
    // in lon/lat near the origin.
    let gj = std::fs::read_to_string(paths.geojson.as_ref().unwrap()).unwrap();
    let parsed = geojson::GeoJson::from_str(&gj).unwrap();
    let geojson::GeoJson::FeatureCollection(fc) = parsed else {
        panic!("not a FeatureCollection");
    };
    let n_points: usize = rep.spans.iter().map(|s| s.result.points.len()).sum();
    assert_eq!(fc.features.len(), 2 * 2 + n_points);
    let frame = LocalFrame::new(rep.origin.unwrap());
    let mut lines_seen = 0;
    for f in &fc.features {
        let kind = f.property("kind").and_then(|v| v.as_str()).unwrap();
        match &f.geometry.as_ref().unwrap().value {
            geojson::Value::LineString(coords) => {
                assert_eq!(kind, "span");
                lines_seen += 1;
                let first = &coords[0];
                assert!((first[0] - ORIGIN.1).abs() < 0.02 && (first[1] - ORIGIN.0).abs() < 0.02);
                // Round trip: the first vertex is the attachment A.
                let enu = frame.to_enu(&Geodetic::new(first[1], first[0], first[2]).unwrap());
                let span_no = f.property("span").and_then(|v| v.as_u64()).unwrap();
                let s = &rep.spans[span_no as usize - 1];
                let a = s.result.attach_a.unwrap().position_enu_m;
                assert!((enu - Vector3::from(a)).norm() < 0.01, "{enu} vs {a:?}");
                assert!(f.property("sag_m").unwrap().is_f64());
            }
            geojson::Value::Point(p) => {
                assert!(kind == "spacer" || kind == "low_point");
                assert_eq!(p.len(), 3);
            }
            other => panic!("unexpected geometry {other:?}"),
        }
    }
    assert_eq!(lines_seen, 2);

    // poses.csv: the header and the one pose.
    let poses = std::fs::read_to_string(paths.poses.as_ref().expect("poses.csv")).unwrap();
    let lines: Vec<&str> = poses.lines().collect();
    assert_eq!(lines[0], report::poses::HEADER);
    assert_eq!(
        lines[1..],
        ["3,41,41000000,10.000,-4.000,45.000,1.000000000,0.000000000,0.000000000,0.000000000"]
    );

    // SVG: well-formed XML with an <svg> root, one file per span, and the sag written on it.
    assert_eq!(paths.svgs.len(), 2);
    for (p, s) in paths.svgs.iter().zip(&rep.spans) {
        let svg = std::fs::read_to_string(p).unwrap();
        let doc = roxmltree::Document::parse(&svg).unwrap();
        assert_eq!(doc.root_element().tag_name().name(), "svg");
        let texts: Vec<String> = doc
            .descendants()
            .filter(|n| n.has_tag_name("text"))
            .filter_map(|n| n.text().map(str::to_owned))
            .collect();
        let sag = format!("sag {:.3} m", s.result.sag_m.unwrap());
        assert!(
            texts.iter().any(|t| t.contains(&sag)),
            "{sag} not in {texts:?}"
        );
        assert!(texts.iter().any(|t| t.contains("clearance")));
        assert!(
            doc.descendants()
                .filter(|n| n.has_tag_name("circle"))
                .count()
                >= s.result.points.len()
        );
    }
}

#[test]
fn reports_without_origin_or_fits_still_write() {
    let dir = tempfile::tempdir().unwrap();
    let mut rep = survey();
    rep.origin = None;
    // A span that could not be fitted at all.
    let empty = fit_span(
        &[],
        &Attachments {
            a: None,
            b: None,
            tower_a_xy_m: Vector2::new(0.0, 0.0),
            tower_b_xy_m: Vector2::new(300.0, 0.0),
        },
        &SpanConfig::default(),
        None,
    )
    .unwrap();
    rep.spans.push(SpanReport {
        span: 3,
        phase: "a,b".to_owned(),
        from_tower: "T03".to_owned(),
        to_tower: "T04".to_owned(),
        true_sag_m: None,
        result: empty,
    });
    let paths = report::write_all(dir.path(), &rep, &[]).unwrap();
    assert!(paths.geojson.is_none(), "no origin, no GeoJSON");
    assert!(paths.poses.is_none(), "no poses, no poses.csv");
    let back = json::from_json(&std::fs::read_to_string(&paths.json).unwrap()).unwrap();
    assert_eq!(back.spans[2].result.sag_m, None);
    let csv = std::fs::read_to_string(&paths.csv).unwrap();
    let last = csv.lines().last().unwrap();
    assert!(last.starts_with("3,\"a,b\",T03,T04,,,"), "{last}");
    assert!(last.contains("insufficient"));
    let svg = std::fs::read_to_string(&paths.svgs[2]).unwrap();
    roxmltree::Document::parse(&svg).unwrap();
}
