//! The onboard centre refinement (`spacers::symmetry::refine`, default settings) on an image file, for
//! the Python reference check `tests/python/test_symmetry_rust_vs_python.py` (which compares it with
//! `training/sagseg/evaluate.py::refine_centroid` on rendered frames).
//!
//! ```text
//! cargo run -p sagscope-firmware --example symmetry_refine -- FRAME.png < starts.txt
//! ```
//!
//! Each line of standard input is `x y extent_px` (pixels, origin at the centre of the top-left pixel);
//! each line of standard output is the refined `x y`, or `none` where the refinement keeps the start.

use std::io::{BufRead, Write};

use anyhow::{Context, Result, bail};
use nalgebra::Vector2;
use sagscope_firmware::frame::RgbFrame;
use sagscope_firmware::spacers::symmetry::{SymmetryConfig, refine};

fn run() -> Result<()> {
    let path = std::env::args()
        .nth(1)
        .context("usage: symmetry_refine FRAME.png < 'x y extent' lines")?;
    let img = image::open(&path)
        .with_context(|| format!("reading {path}"))?
        .to_rgb8();
    let (w, h) = img.dimensions();
    let frame = RgbFrame::new(w, h, img.into_raw()).context("image to frame")?;
    let cfg = SymmetryConfig::default();
    let stdout = std::io::stdout();
    let mut out = stdout.lock();
    for (n, line) in std::io::stdin().lock().lines().enumerate() {
        let line = line.context("reading standard input")?;
        if line.trim().is_empty() {
            continue;
        }
        let v: Vec<f64> = line
            .split_whitespace()
            .map(str::parse)
            .collect::<Result<_, _>>()
            .with_context(|| format!("line {}: {line:?}", n + 1))?;
        let [x, y, extent] = v[..] else {
            bail!("line {}: want 'x y extent_px', got {line:?}", n + 1);
        };
        match refine(&frame, &Vector2::new(x, y), extent, &cfg) {
            Some(c) => writeln!(out, "{:.6} {:.6}", c.x, c.y)?,
            None => writeln!(out, "none")?,
        }
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("symmetry_refine: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
