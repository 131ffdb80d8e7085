//! Writers of the cross-team files: the tower ledger `towers.csv`, the ground model `terrain.csv` and the
//! evaluation truth `truth.json` (contracts 1–3).

use std::fmt::Write as _;
use std::path::Path;

use nalgebra::Vector3;
use serde_json::{Value, json};

use crate::world::World;

/// Why writing failed.
#[derive(Debug, thiserror::Error)]
#[error("writing {path}: {source}")]
pub struct WriteError {
    /// The file.
    pub path: String,
    /// The error.
    pub source: std::io::Error,
}

fn write(path: &Path, text: &str) -> Result<(), WriteError> {
    std::fs::write(path, text).map_err(|source| WriteError {
        path: path.display().to_string(),
        source,
    })
}

fn enu(v: &Vector3<f64>) -> Value {
    json!([round(v.x, 4), round(v.y, 4), round(v.z, 4)])
}

fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

/// `towers.csv`: `tower_id,lat_deg,lon_deg,ground_h_m,attach_heights_m`, one row per tower in line order,
/// attachment heights as `"PHASE:H;..."` left to right looking towards the next tower.
pub fn towers_csv(world: &World) -> String {
    let mut s = String::from("tower_id,lat_deg,lon_deg,ground_h_m,attach_heights_m\n");
    for t in &world.towers {
        let g = world.frame.to_geodetic(&t.base_enu);
        let attach: Vec<String> = t
            .attach_heights_m
            .iter()
            .map(|(p, h)| format!("{p}:{h:.3}"))
            .collect();
        let _ = writeln!(
            s,
            "{},{:.9},{:.9},{:.4},\"{}\"",
            t.id,
            g.lat_deg,
            g.lon_deg,
            g.h_m,
            attach.join(";")
        );
    }
    s
}

/// `terrain.csv`: `lat_deg,lon_deg,h_m` on a grid along the line corridor (ellipsoidal heights).
pub fn terrain_csv(world: &World, step_m: f64, half_width_m: f64) -> String {
    let mut s = String::from("lat_deg,lon_deg,h_m\n");
    let step = step_m.max(0.5);
    let across = (half_width_m / step).floor() as i64;
    for span in &world.spans {
        let a = world.towers[span.from].base_enu;
        let b = world.towers[span.to].base_enu;
        let d = Vector3::new(b.x - a.x, b.y - a.y, 0.0);
        let len = d.norm();
        if len <= 0.0 {
            continue;
        }
        let u = d / len;
        let v = Vector3::new(u.y, -u.x, 0.0);
        let last = span.index == world.spans.len();
        let n_along = (len / step).floor() as i64 + i64::from(last);
        for i in 0..n_along {
            for j in -across..=across {
                let p = a + u * (i as f64 * step) + v * (j as f64 * step);
                let ground = world.terrain.ground_point(p.x, p.y);
                let g = world.frame.to_geodetic(&ground);
                let _ = writeln!(s, "{:.9},{:.9},{:.4}", g.lat_deg, g.lon_deg, g.h_m);
            }
        }
    }
    s
}

/// The evaluation truth as JSON.
pub fn truth_json(world: &World, scenario_name: &str) -> Value {
    let o = world.frame.origin();
    let towers: Vec<Value> = world
        .towers
        .iter()
        .map(|t| {
            let g = world.frame.to_geodetic(&t.base_enu);
            json!({"id": t.id, "lat_deg": g.lat_deg, "lon_deg": g.lon_deg, "ground_h_m": g.h_m,
                   "base_enu": enu(&t.base_enu), "top_h_m": t.top_h_m})
        })
        .collect();
    let spans: Vec<Value> = world
        .spans
        .iter()
        .map(|s| {
            let phases: Vec<Value> = s
                .phases
                .iter()
                .map(|p| {
                    let w = &p.wire;
                    let sag = &p.sag;
                    let spacers: Vec<Value> = p
                        .spacers
                        .iter()
                        .map(|sp| {
                            json!({"id": sp.instance_id, "index": sp.index, "x_m": round(sp.x_m, 4),
                                   "enu": enu(&sp.centre_enu)})
                        })
                        .collect();
                    json!({
                        "phase": p.name,
                        "sag_m": sag.sag_m,
                        "perp_sag_m": sag.perp_sag_m,
                        "mid_span_sag_m": sag.mid_span_sag_m,
                        "sag_x_m": sag.sag_x_m,
                        "sag_point_enu": enu(&w.centre_at(sag.sag_x_m, 0.0)),
                        "low_point_x_m": sag.low_point_x_m,
                        "low_point_enu": enu(&w.centre_at(sag.low_point_x_m, 0.0)),
                        "span_m": w.catenary.span_m,
                        "dh_m": w.catenary.dh_m,
                        "catenary_parameter_m": w.catenary.parameter_m,
                        "attach_a_enu": enu(&w.a_enu),
                        "attach_b_enu": enu(&w.b_enu),
                        "subconductors": p.subconductors,
                        "bundle_spacing_m": p.bundle_spacing_m,
                        "spacers": spacers,
                    })
                })
                .collect();
            json!({
                "span": s.index,
                "from_tower": world.towers[s.from].id,
                "to_tower": world.towers[s.to].id,
                "phases": phases,
            })
        })
        .collect();
    json!({
        "scenario": scenario_name,
        "frame": "local ENU metres (x east, y north, z up) about origin; sags in metres, positive down",
        "sag_definitions": {
            "sag_m": "largest vertical distance between the bundle-centre curve and the chord of the attachment points",
            "perp_sag_m": "largest distance perpendicular to the chord (the paper's o-xy frame)",
            "mid_span_sag_m": "vertical chord-curve distance at half the horizontal span"
        },
        "origin": {"lat_deg": o.lat_deg, "lon_deg": o.lon_deg, "h_m": o.h_m},
        "wind": {"mean_swing_deg": world.wind.mean_swing_deg, "swing_amplitude_deg": world.wind.swing_amplitude_deg,
                 "swing_period_s": world.wind.swing_period_s, "spacer_jitter_m": world.wind.spacer_jitter_m,
                 "note": "truth is the still-air geometry"},
        "towers": towers,
        "spans": spans,
    })
}

/// Writes `towers.csv`, `terrain.csv` and `truth.json` into `dir`.
pub fn write_world(
    world: &World,
    scenario_name: &str,
    grid_step_m: f64,
    half_width_m: f64,
    dir: &Path,
) -> Result<(), WriteError> {
    std::fs::create_dir_all(dir).map_err(|source| WriteError {
        path: dir.display().to_string(),
        source,
    })?;
    write(&dir.join("towers.csv"), &towers_csv(world))?;
    write(
        &dir.join("terrain.csv"),
        &terrain_csv(world, grid_step_m, half_width_m),
    )?;
    let truth = serde_json::to_string_pretty(&truth_json(world, scenario_name)).unwrap_or_default();
    write(&dir.join("truth.json"), &truth)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use sagscope_protocol::geodesy::Geodetic;

    #[test]
    fn ledger_round_trips_to_enu_and_truth_is_complete() {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/inclined.toml");
        let s = Scenario::load(&p).unwrap();
        let w = World::build(&s).unwrap();
        let csv = towers_csv(&w);
        let mut lines = csv.lines();
        assert_eq!(
            lines.next(),
            Some("tower_id,lat_deg,lon_deg,ground_h_m,attach_heights_m")
        );
        for (line, t) in lines.zip(&w.towers) {
            let f: Vec<&str> = line.splitn(5, ',').collect();
            assert_eq!(f[0], t.id);
            let g = Geodetic {
                lat_deg: f[1].parse().unwrap(),
                lon_deg: f[2].parse().unwrap(),
                h_m: f[3].parse().unwrap(),
            };
            assert!((w.frame.to_enu(&g) - t.base_enu).norm() < 0.01);
            assert_eq!(f[4], "\"L:30.000;M:30.000;R:30.000\"");
        }
        let terrain = terrain_csv(&w, 20.0, 40.0);
        assert!(terrain.lines().count() > 100);
        let truth = truth_json(&w, "inclined");
        assert_eq!(truth["spans"].as_array().unwrap().len(), 4);
        let ph = &truth["spans"][0]["phases"][0];
        assert_eq!(ph["phase"], "L");
        assert!(ph["sag_m"].as_f64().unwrap() > ph["perp_sag_m"].as_f64().unwrap());
        assert_eq!(ph["spacers"].as_array().unwrap().len(), 7);
    }
}
