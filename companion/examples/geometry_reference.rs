//! Prints sagscope's camera and geodesy values for the Python reference checks
//! (`tests/python/test_camera_opencv.py`, `tests/python/test_geodesy_pyproj.py`).
//!
//! `geometry_reference MODE [ARGS]` reads whitespace-separated triples or pairs from stdin, one per line, and
//! writes one result line per input line (`nan` where undefined):
//! - `project-brown`: camera-frame `X Y Z` → observed `u v` with the Phantom 4 RTK model and a = b = 0
//! - `undistort-brown`: observed `u v` → ideal `u v`, same model
//! - `ecef`: `lat_deg lon_deg h_m` → ECEF `x y z`
//! - `geodetic`: ECEF `x y z` → `lat_deg lon_deg h_m`
//! - `enu LAT0 LON0 H0`: `lat_deg lon_deg h_m` → ENU `e n u` about the origin

use std::io::{BufRead, Write};

use anyhow::{Context, bail};
use nalgebra::{Vector2, Vector3};
use sagscope_protocol::camera::CameraModel;
use sagscope_protocol::geodesy::{Geodetic, LocalFrame, ecef_to_geodetic, geodetic_to_ecef};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mode = args.first().context("mode argument")?.clone();
    let brown = CameraModel {
        a: 0.0,
        b: 0.0,
        ..CameraModel::phantom4rtk()
    };
    let frame = if mode == "enu" {
        let v: Vec<f64> = args[1..]
            .iter()
            .map(|s| s.parse())
            .collect::<Result<_, _>>()?;
        if v.len() != 3 {
            bail!("enu needs LAT0 LON0 H0");
        }
        Some(LocalFrame::new(
            Geodetic::new(v[0], v[1], v[2]).context("origin")?,
        ))
    } else {
        None
    };
    let stdin = std::io::stdin();
    let mut out = std::io::BufWriter::new(std::io::stdout());
    for line in stdin.lock().lines() {
        let line = line?;
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|s| s.parse())
            .collect::<Result<_, _>>()?;
        if v.is_empty() {
            continue;
        }
        let res: Option<Vec<f64>> = match mode.as_str() {
            "project-brown" => brown
                .project(&Vector3::new(v[0], v[1], v[2]))
                .map(|p| vec![p.x, p.y]),
            "undistort-brown" => brown
                .undistort(Vector2::new(v[0], v[1]))
                .map(|p| vec![p.x, p.y]),
            "ecef" => {
                Geodetic::new(v[0], v[1], v[2]).map(|g| geodetic_to_ecef(&g).as_slice().to_vec())
            }
            "geodetic" => {
                let g = ecef_to_geodetic(&Vector3::new(v[0], v[1], v[2]));
                Some(vec![g.lat_deg, g.lon_deg, g.h_m])
            }
            "enu" => {
                let f = frame.as_ref().context("frame")?;
                Geodetic::new(v[0], v[1], v[2]).map(|g| f.to_enu(&g).as_slice().to_vec())
            }
            other => bail!("unknown mode {other}"),
        };
        match res {
            Some(r) => {
                let s: Vec<String> = r.iter().map(|x| format!("{x:.12e}")).collect();
                writeln!(out, "{}", s.join(" "))?;
            }
            None => writeln!(out, "nan")?,
        }
    }
    Ok(())
}
