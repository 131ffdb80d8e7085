//! The onboard tie-point tracker on rendered frames with their true poses: what the tracker alone makes of
//! the renderer's images, with no segmenter, link or ground in between.
//!
//!     cargo run --release -p sagscope-firmware --example ties_on_frames -- RENDER_DIR CAMERA.json OUT.csv
//!     training/.venv/bin/python training/survey_diagnostics.py ties OUT.csv RENDER_DIR CAMERA.json
//!
//! `RENDER_DIR` is a `sagscope-sim render … --masks` folder of consecutive frames (its `frames_truth.jsonl`
//! gives the poses; the masks, where present, keep tracks off conductors and spacers as the onboard's
//! segmentation does), `CAMERA.json` the camera model (`sessions.header_json` → `camera` of a survey's
//! `ground.db`). Writes `track,frame,capture_time_us,u_px,v_px` per observation. Session 27, paper seed 4,
//! frames 300–399 at half resolution: 216 of 350 tracks within 1 px of their triangulation from the true
//! poses all along (RMS 0.18 px); the others slide by several px end to end (`docs/accuracy.md`).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Parser;
use nalgebra::{Quaternion, UnitQuaternion, Vector2, Vector3};
use sagscope_firmware::source::dir::load_rgb;
use sagscope_firmware::ties::{TieConfig, TiePose, TieTracker};
use sagscope_protocol::camera::CameraModel;

#[derive(Parser)]
struct Args {
    /// A `sagscope-sim render --masks` folder of consecutive frames.
    render: PathBuf,
    /// The camera model as JSON.
    camera: PathBuf,
    /// Output CSV.
    out: PathBuf,
    /// Live tracks (`[ties] max_tracks`).
    #[arg(long, default_value_t = TieConfig::default().max_tracks)]
    max_tracks: usize,
    /// Corner quality (`[ties] corner_quality`).
    #[arg(long, default_value_t = TieConfig::default().corner_quality)]
    corner_quality: f32,
    /// Largest RMS patch difference of a match, grey levels (`[ties] max_residual`).
    #[arg(long, default_value_t = TieConfig::default().max_residual)]
    max_residual: f32,
    /// Least isotropy of a new track's patch (`TieConfig::min_isotropy`).
    #[arg(long, default_value_t = TieConfig::default().min_isotropy)]
    min_isotropy: f64,
    /// A track keeps this many full-frame pixels away from any conductor or spacer pixel of the mask (the
    /// onboard pipeline's keep-out: 3 cells of the stride-2 segmentation).
    #[arg(long, default_value_t = 6)]
    keep_out_px: i64,
}

fn main() -> Result<()> {
    let args = Args::parse();
    let camera: CameraModel = serde_json::from_str(&std::fs::read_to_string(&args.camera)?)?;
    let cfg = TieConfig {
        max_tracks: args.max_tracks,
        corner_quality: args.corner_quality,
        max_residual: args.max_residual,
        min_isotropy: args.min_isotropy,
        ..TieConfig::default()
    };
    let render = args.render;
    let keep_px = args.keep_out_px;
    let mut tracker = TieTracker::new(cfg, camera);
    let mut csv = std::io::BufWriter::new(std::fs::File::create(&args.out)?);
    writeln!(csv, "track,frame,capture_time_us,u_px,v_px")?;
    let truth = std::fs::read_to_string(render.join("frames_truth.jsonl"))?;
    let mut last_frame = None;
    for line in truth.lines().filter(|l| !l.trim().is_empty()) {
        let fr: serde_json::Value = serde_json::from_str(line)?;
        let frame = fr["frame"].as_u64().context("frame")?;
        if last_frame.is_some_and(|f| f + 1 != frame) {
            tracker.reset();
        }
        last_frame = Some(frame);
        let num = |v: &serde_json::Value, i: usize| v[i].as_f64().context("pose");
        let c = &fr["camera_centre_enu"];
        let q = &fr["world_from_camera_wxyz"];
        let pose = TiePose {
            centre_m: Vector3::new(num(c, 0)?, num(c, 1)?, num(c, 2)?),
            world_from_camera: UnitQuaternion::from_quaternion(Quaternion::new(
                num(q, 0)?,
                num(q, 1)?,
                num(q, 2)?,
                num(q, 3)?,
            )),
        };
        let file = fr["file"].as_str().context("file")?;
        let image = load_rgb(&render.join(file))?;
        let mask = image::open(render.join(format!("mask_{frame:05}.png")))
            .ok()
            .map(|m| m.to_luma8());
        let keep_out = |p: Vector2<f64>| {
            let Some(m) = &mask else { return false };
            let (x, y) = (p.x.round() as i64, p.y.round() as i64);
            (-keep_px..=keep_px).any(|dy| {
                (-keep_px..=keep_px).any(|dx| {
                    let (u, v) = (x + dx, y + dy);
                    u >= 0
                        && v >= 0
                        && (u as u32) < m.width()
                        && (v as u32) < m.height()
                        && m.get_pixel(u as u32, v as u32)[0] != 0
                })
            })
        };
        let Ok((found, _)) = tracker.step(&image, &pose, &keep_out) else {
            continue;
        };
        let t = fr["capture_time_us"].as_u64().context("time")?;
        for o in found {
            writeln!(
                csv,
                "{},{frame},{t},{:.4},{:.4}",
                o.track, o.pixel.x, o.pixel.y
            )?;
        }
    }
    Ok(())
}
