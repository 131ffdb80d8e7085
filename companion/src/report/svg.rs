//! SVG profile of one span, drawn with plotters: the spacers with ±1σ error bars (outliers as red crosses),
//! the fitted catenary (reported) and parabola, the chord between the attachment points, the sag marked where
//! it is largest, the ground line and the minimum clearance when a ground model is known. Horizontal axis:
//! station along the span from tower A (m); vertical axis: ENU height (m) — vertically exaggerated, as usual
//! for line profiles.

use std::path::Path;

use nalgebra::Vector3;
use plotters::prelude::*;

use super::{ReportError, SpanReport};
use crate::span::{Curve, SpanResult, SpanStatus, reported_curve};

/// Plot size in pixels.
const SIZE: (u32, u32) = (1200, 680);
const CURVE_SAMPLES: usize = 200;
const CATENARY: RGBColor = RGBColor(0, 90, 200);
const PARABOLA: RGBColor = RGBColor(0, 160, 90);
const SAG: RGBColor = RGBColor(230, 120, 0);
const GROUND: RGBColor = RGBColor(140, 100, 60);
const OUTLIER: RGBColor = RGBColor(210, 30, 30);

/// ENU height of the 2D-frame point (x, y).
fn up(r: &SpanResult, x: f64, y: f64) -> f64 {
    let o = Vector3::from(r.frame.origin_enu_m);
    let ex = Vector3::from(r.frame.x_axis_enu);
    let ey = Vector3::from(r.frame.y_axis_enu);
    (o + x * ex + y * ey).z
}

fn curve_line(r: &SpanResult, c: &Curve, xa: f64, xb: f64) -> Vec<(f64, f64)> {
    (0..=CURVE_SAMPLES)
        .map(|i| {
            let x = xa + (xb - xa) * i as f64 / CURVE_SAMPLES as f64;
            (x, up(r, x, c.eval(x)))
        })
        .collect()
}

/// Write the profile of `s` to `path`.
pub fn write_profile(path: &Path, s: &SpanReport) -> Result<(), ReportError> {
    let err = |e: String| ReportError::Plot {
        path: path.to_owned(),
        reason: e,
    };
    let root = SVGBackend::new(path, SIZE).into_drawing_area();
    draw(&root, s).map_err(|e| err(e.to_string()))?;
    root.present().map_err(|e| err(e.to_string()))
}

fn title(s: &SpanReport) -> String {
    format!(
        "Span {} · phase {} · {} → {}",
        s.span, s.phase, s.from_tower, s.to_tower
    )
}

fn summary(s: &SpanReport) -> (String, String) {
    let r = &s.result;
    let line1 = match (r.reported(), r.sigma_m) {
        (Some(c), Some(sd)) => format!(
            "Sag {:.3} m ± {:.3} m (1σ, {}, vertical to chord)   ·   perpendicular (paper) {:.3} m   ·   \
             mid-span {:.3} m",
            c.sag.sag_m,
            sd,
            if c.model == crate::span::ModelKind::Catenary {
                "catenary"
            } else {
                "parabola"
            },
            c.sag.perp_sag_m,
            c.sag.midspan_sag_m
        ),
        _ => "No sag: not enough data to fit a curve".to_owned(),
    };
    let mut parts = Vec::new();
    if let Some(t) = s.true_sag_m {
        parts.push(format!("reference {t:.3} m"));
        if let (Some(e), Some(p)) = (s.error_m(), s.error_pct()) {
            parts.push(format!("error {:+.3} m ({:+.2} %)", e + 0.0, p + 0.0));
        }
    }
    if let Some(p) = &r.parabola {
        parts.push(format!("parabola {:.3} m", p.sag.sag_m));
    }
    parts.push(format!("{} spacers", r.n_spacers));
    parts.push(format!("span {:.1} m", r.span_length_m));
    if r.frame.swing_angle_deg.abs() > 0.05 {
        parts.push(format!("swing {:.1}°", r.frame.swing_angle_deg));
    }
    if let Some(c) = &r.clearance {
        parts.push(format!("min clearance {:.2} m", c.min_clearance_m));
    }
    if r.status != SpanStatus::Ok {
        parts.push(format!("STATUS: {}", r.status.label()));
    }
    (line1, parts.join("   ·   "))
}

fn draw<DB: DrawingBackend>(
    root: &DrawingArea<DB, plotters::coord::Shift>,
    s: &SpanReport,
) -> Result<(), Box<dyn std::error::Error + 'static>>
where
    DB::ErrorType: 'static,
{
    let r = &s.result;
    root.fill(&WHITE)?;
    let (line1, line2) = summary(s);
    let (head, body) = root.split_vertically(92);
    head.draw(&Text::new(
        title(s),
        (20, 10),
        ("sans-serif", 26).into_font().color(&BLACK),
    ))?;
    head.draw(&Text::new(
        line1,
        (20, 44),
        ("sans-serif", 17).into_font().color(&CATENARY),
    ))?;
    let status_color = if r.status == SpanStatus::Ok {
        BLACK
    } else {
        OUTLIER
    };
    head.draw(&Text::new(
        line2,
        (20, 68),
        ("sans-serif", 15).into_font().color(&status_color),
    ))?;

    let xa = r.attach_a.map_or(0.0, |a| a.x_m);
    let xb = r.attach_b.map_or(r.span_length_m, |b| b.x_m);
    let cat = r
        .catenary
        .as_ref()
        .map(|c| Curve::from_params(c.model, &Vector3::from(c.params)));
    let par = r
        .parabola
        .as_ref()
        .map(|c| Curve::from_params(c.model, &Vector3::from(c.params)));
    let reported = reported_curve(r);
    let cat_line = cat.as_ref().map(|c| curve_line(r, c, xa, xb));
    let par_line = par.as_ref().map(|c| curve_line(r, c, xa, xb));

    let mut ys: Vec<f64> = r
        .points
        .iter()
        .flat_map(|p| {
            [
                p.position_enu_m[2] - p.sigma_y_m,
                p.position_enu_m[2] + p.sigma_y_m,
            ]
        })
        .collect();
    for l in [&cat_line, &par_line].into_iter().flatten() {
        ys.extend(l.iter().map(|p| p.1));
    }
    for a in [&r.attach_a, &r.attach_b].into_iter().flatten() {
        ys.push(a.position_enu_m[2]);
    }
    if let Some(c) = &r.clearance {
        ys.extend(c.ground_profile.iter().map(|g| g[1]));
    }
    let ys: Vec<f64> = ys.into_iter().filter(|v| v.is_finite()).collect();
    let (ymin, ymax) = if ys.is_empty() {
        (0.0, 1.0)
    } else {
        let lo = ys.iter().cloned().fold(f64::MAX, f64::min);
        let hi = ys.iter().cloned().fold(f64::MIN, f64::max);
        let pad = ((hi - lo) * 0.08).max(1.0);
        // Extra headroom for the legend above the lower attachment.
        (lo - pad, hi + 4.0 * pad)
    };
    let xpad = 0.03 * (xb - xa).abs().max(1.0);
    let (x0, x1) = (xa.min(xb) - xpad, xa.max(xb) + xpad);

    let mut chart = ChartBuilder::on(&body)
        .margin(18)
        .x_label_area_size(48)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, ymin..ymax)?;
    chart
        .configure_mesh()
        .x_desc(format!("distance along span from {} (m)", s.from_tower))
        .y_desc("height, ENU up (m)")
        .label_style(("sans-serif", 15))
        .axis_desc_style(("sans-serif", 17))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()?;

    if let Some(c) = &r.clearance {
        let profile: Vec<(f64, f64)> = c.ground_profile.iter().map(|g| (g[0], g[1])).collect();
        chart
            .draw_series(
                AreaSeries::new(profile, ymin, GROUND.mix(0.25))
                    .border_style(GROUND.stroke_width(2)),
            )?
            .label("ground")
            .legend(|(x, y)| {
                Rectangle::new([(x, y - 5), (x + 24, y + 5)], GROUND.mix(0.4).filled())
            });
    }
    if let (Some(a), Some(b)) = (&r.attach_a, &r.attach_b) {
        let chord = vec![(a.x_m, a.position_enu_m[2]), (b.x_m, b.position_enu_m[2])];
        chart
            .draw_series(LineSeries::new(chord, BLACK.mix(0.6).stroke_width(2)))?
            .label("chord A–B")
            .legend(|(x, y)| {
                PathElement::new(vec![(x, y), (x + 24, y)], BLACK.mix(0.6).stroke_width(2))
            });
        for (p, name) in [(a, &s.from_tower), (b, &s.to_tower)] {
            let dx = if p.x_m > 0.5 * (x0 + x1) {
                -0.07
            } else {
                0.012
            };
            chart.draw_series(std::iter::once(Text::new(
                name.to_string(),
                (
                    p.x_m + dx * (x1 - x0),
                    p.position_enu_m[2] + 0.03 * (ymax - ymin),
                ),
                ("sans-serif", 16).into_font().color(&BLACK),
            )))?;
        }
        chart.draw_series([a, b].iter().map(|p| {
            Rectangle::new(
                [
                    (
                        p.x_m - 0.004 * (x1 - x0),
                        p.position_enu_m[2] - 0.006 * (ymax - ymin),
                    ),
                    (
                        p.x_m + 0.004 * (x1 - x0),
                        p.position_enu_m[2] + 0.006 * (ymax - ymin),
                    ),
                ],
                BLACK.filled(),
            )
        }))?;
    }
    if let Some(l) = par_line {
        chart
            .draw_series(DashedLineSeries::new(l, 8, 6, PARABOLA.stroke_width(2)))?
            .label("parabola (paper's model)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], PARABOLA.stroke_width(2)));
    }
    if let Some(l) = cat_line {
        chart
            .draw_series(LineSeries::new(l, CATENARY.stroke_width(3)))?
            .label("catenary (reported)")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], CATENARY.stroke_width(3)));
    }
    let inliers: Vec<_> = r.points.iter().filter(|p| !p.outlier).collect();
    let outliers: Vec<_> = r.points.iter().filter(|p| p.outlier).collect();
    chart.draw_series(inliers.iter().map(|p| {
        let z = p.position_enu_m[2];
        ErrorBar::new_vertical(
            p.x_m,
            z - p.sigma_y_m,
            z,
            z + p.sigma_y_m,
            BLACK.stroke_width(2),
            10,
        )
    }))?;
    chart
        .draw_series(
            inliers
                .iter()
                .map(|p| Circle::new((p.x_m, p.position_enu_m[2]), 5, BLACK.filled())),
        )?
        .label("spacer centre ± 1σ")
        .legend(|(x, y)| Circle::new((x + 12, y), 5, BLACK.filled()));
    if !outliers.is_empty() {
        chart
            .draw_series(
                outliers
                    .iter()
                    .map(|p| Cross::new((p.x_m, p.position_enu_m[2]), 8, OUTLIER.stroke_width(3))),
            )?
            .label("outlier (not used)")
            .legend(|(x, y)| Cross::new((x + 12, y), 6, OUTLIER.stroke_width(3)));
    }

    if let (Some(c), Some(rep)) = (&reported, r.reported()) {
        let xs = rep.sag.sag_x_m;
        let ya = c.eval(xa);
        let yb = c.eval(xb);
        let y_chord = ya + (yb - ya) * (xs - xa) / (xb - xa);
        let top = up(r, xs, y_chord);
        let bottom = up(r, xs, c.eval(xs));
        chart
            .draw_series(LineSeries::new(
                vec![(xs, top), (xs, bottom)],
                SAG.stroke_width(4),
            ))?
            .label("largest sag")
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], SAG.stroke_width(4)));
        chart.draw_series(
            [top, bottom]
                .iter()
                .map(|z| Circle::new((xs, *z), 4, SAG.filled())),
        )?;
        chart.draw_series(std::iter::once(Text::new(
            format!("sag {:.3} m", rep.sag.sag_m),
            (xs + 0.01 * (x1 - x0), 0.5 * (top + bottom)),
            ("sans-serif", 20).into_font().color(&SAG),
        )))?;
    }
    if let Some(c) = &r.clearance {
        let z = c.conductor_enu_m[2];
        chart.draw_series(DashedLineSeries::new(
            vec![(c.at_x_m, z), (c.at_x_m, c.ground_up_m)],
            5,
            4,
            GROUND.stroke_width(2),
        ))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("clearance {:.2} m", c.min_clearance_m),
            (c.at_x_m + 0.01 * (x1 - x0), 0.5 * (z + c.ground_up_m)),
            ("sans-serif", 16).into_font().color(&GROUND),
        )))?;
    }
    // The legend goes into the top corner above the lower attachment, away from the chord.
    let legend_corner = match (&r.attach_a, &r.attach_b) {
        (Some(a), Some(b)) if a.position_enu_m[2] > b.position_enu_m[2] => {
            SeriesLabelPosition::UpperRight
        }
        _ => SeriesLabelPosition::UpperLeft,
    };
    chart
        .configure_series_labels()
        .position(legend_corner)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK.mix(0.4))
        .label_font(("sans-serif", 15))
        .draw()?;
    Ok(())
}
