//! The conductors' centrelines in a segmented frame: sub-pixel points where a conductor crosses a
//! scan line of the output grid.
//!
//! Why: a spacer track cannot see the IMU's slowly varying attitude bias, while the conductors are in
//! every keyframe; observed as image curves they were to tie each keyframe's attitude to the span's curve
//! (`training/curve_observability.py`, docs/accuracy.md session 20). Measured since (session 22): they hold
//! a keyframe's yaw, not the tilt that moves the spacers' heights (a pitch slides a conductor's nearly
//! vertical image along itself), even against the true curves; what they may give is the sag itself, read
//! from the curve's shape (`training/curve_sag.py`), which is not yet reliable. A curve has no position
//! along itself, so a sample is only a point the conductor passes through; the ground measures its distance
//! perpendicular to the projected curve.
//!
//! How: every `scan_step_cells`-th row of output cells is scanned for runs of cells with
//! `P(conductor) ≥ threshold`; a run of at most `max_run_cells` cells is a conductor crossing the row
//! steeply, and its centre is the mean cell position weighed by `P(conductor) − floor` over the run and one
//! cell either side (the net's P(conductor) falls off across a conductor's width: on the held-out tiles this
//! centre is within 0.55 px, MAD, of the labelled one, `training/conductor_centreline.py`). Columns are
//! scanned the same way for conductors that run flat across the image. Runs that touch a spacer cell are
//! left out (the spacer's clamps move the centre), and so are runs at the frame's edge. Two sub-conductors
//! closer than about two cells (far away, towards the line's vanishing point) make one run and one sample
//! between them; the ground's association gates such samples off every sub-conductor's curve.

use crate::segment::{CLASS_SPACER, SegmentationOutput};

/// Which scan line found a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScanAxis {
    /// A row: the sample's `y_px` is the row's centre, `x_px` is measured (a steep conductor).
    Row,
    /// A column: `x_px` is the column's centre, `y_px` is measured (a flat conductor).
    Column,
}

/// Where one conductor crosses one scan line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurveSample {
    /// Column, input pixels (origin: the centre of the top-left pixel, as the detections).
    pub x_px: f64,
    /// Row, input pixels.
    pub y_px: f64,
    /// The scan line's direction.
    pub axis: ScanAxis,
    /// Sum of the weights `P(conductor) − floor` over the crossing (cells): how sure the net is.
    pub weight: f64,
}

/// Settings of [`centreline_samples`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CentrelineConfig {
    /// Every this many output cells a row (and a column) is scanned.
    pub scan_step_cells: u32,
    /// `P(conductor)·255` from which a cell belongs to a crossing.
    pub threshold: u8,
    /// `P(conductor)·255` subtracted from every cell's weight (what the background's P does not reach).
    pub floor: u8,
    /// Widest crossing, cells: a wider run is a conductor nearly along the scan line (the other scan
    /// direction takes it) or something else.
    pub max_run_cells: u32,
    /// Smallest weight sum of a sample, cells.
    pub min_weight: f64,
}

impl Default for CentrelineConfig {
    fn default() -> Self {
        Self {
            scan_step_cells: 8,
            threshold: 128,
            floor: 51,
            max_run_cells: 3,
            min_weight: 0.5,
        }
    }
}

/// The conductor crossings of `seg`'s scan lines, rows first (top to bottom, left to right), then columns.
/// A segmentation whose buffers do not match its dimensions yields none.
pub fn centreline_samples(seg: &SegmentationOutput, config: &CentrelineConfig) -> Vec<CurveSample> {
    let (w, h) = (seg.out_width as usize, seg.out_height as usize);
    let n = w.checked_mul(h);
    if seg.stride == 0
        || config.scan_step_cells == 0
        || n != Some(seg.classes.len())
        || n != Some(seg.conductor_prob.len())
    {
        return Vec::new();
    }
    let step = config.scan_step_cells as usize;
    let mut out = Vec::new();
    let mut line = Vec::with_capacity(w.max(h));
    for r in (step / 2..h).step_by(step) {
        line.clear();
        line.extend((0..w).map(|c| r * w + c));
        scan(seg, config, &line, ScanAxis::Row, r, &mut out);
    }
    for c in (step / 2..w).step_by(step) {
        line.clear();
        line.extend((0..h).map(|r| r * w + c));
        scan(seg, config, &line, ScanAxis::Column, c, &mut out);
    }
    out
}

/// The crossings along one scan line, `cells` being its cell indices in order and `fixed` the line's row or
/// column.
fn scan(
    seg: &SegmentationOutput,
    config: &CentrelineConfig,
    cells: &[usize],
    axis: ScanAxis,
    fixed: usize,
    out: &mut Vec<CurveSample>,
) {
    let on = |i: usize| seg.conductor_prob[cells[i]] >= config.threshold;
    let spacer = |i: usize| seg.classes[cells[i]] == CLASS_SPACER;
    let s = f64::from(seg.stride);
    let half = (s - 1.0) / 2.0;
    let mut i = 0;
    while i < cells.len() {
        if !on(i) {
            i += 1;
            continue;
        }
        let a = i;
        while i < cells.len() && on(i) {
            i += 1;
        }
        let b = i - 1; // the run is a..=b
        let lo = a.saturating_sub(1);
        let hi = (b + 1).min(cells.len() - 1);
        // A run at the frame's edge, too wide or touching a spacer is not a clean crossing.
        if a == 0 || b + 1 == cells.len() || b - a + 1 > config.max_run_cells as usize {
            continue;
        }
        if (lo..=hi).any(spacer) {
            continue;
        }
        let (mut sw, mut swx) = (0.0, 0.0);
        for (k, &cell) in cells.iter().enumerate().take(hi + 1).skip(lo) {
            let p = f64::from(seg.conductor_prob[cell].saturating_sub(config.floor)) / 255.0;
            sw += p;
            swx += p * k as f64;
        }
        if sw < config.min_weight {
            continue;
        }
        let along = (swx / sw) * s + half;
        let across = fixed as f64 * s + half;
        let (x_px, y_px) = match axis {
            ScanAxis::Row => (along, across),
            ScanAxis::Column => (across, along),
        };
        out.push(CurveSample {
            x_px,
            y_px,
            axis,
            weight: sw,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::segment::{CLASS_BACKGROUND, CLASS_CONDUCTOR};

    const STRIDE: u32 = 2;

    fn blank(w: u32, h: u32) -> SegmentationOutput {
        SegmentationOutput::empty(w, h, STRIDE)
    }

    /// Paints a straight conductor through input pixel (x0, y0) with direction (dx, dy), its P(conductor)
    /// falling off as a Gaussian of σ `sigma_px` across it (what a net's probability does).
    fn paint_line(seg: &mut SegmentationOutput, x0: f64, y0: f64, dx: f64, dy: f64, sigma_px: f64) {
        let norm = (dx * dx + dy * dy).sqrt();
        let (nx, ny) = (-dy / norm, dx / norm);
        for r in 0..seg.out_height {
            for c in 0..seg.out_width {
                let (px, py) = seg.cell_centre_px(c, r);
                let d = (px - x0) * nx + (py - y0) * ny;
                let p = (-0.5 * (d / sigma_px).powi(2)).exp();
                let k = (r * seg.out_width + c) as usize;
                let q = (p * 255.0).round() as u8;
                if q > seg.conductor_prob[k] {
                    seg.conductor_prob[k] = q;
                    seg.classes[k] = if q >= 128 {
                        CLASS_CONDUCTOR
                    } else {
                        CLASS_BACKGROUND
                    };
                }
            }
        }
    }

    /// Distance of a sample from the painted line.
    fn off_line(s: &CurveSample, x0: f64, y0: f64, dx: f64, dy: f64) -> f64 {
        let norm = (dx * dx + dy * dy).sqrt();
        ((s.x_px - x0) * -dy / norm + (s.y_px - y0) * dx / norm).abs()
    }

    #[test]
    fn a_steep_line_is_found_on_every_row_scan_at_sub_pixel_accuracy() {
        let mut seg = blank(80, 64);
        // Through (61.3, 0) going down and slightly right, 1.2 px σ across.
        let (x0, y0, dx, dy) = (61.3, 0.0, 0.2, 1.0);
        paint_line(&mut seg, x0, y0, dx, dy, 1.2);
        let samples = centreline_samples(&seg, &CentrelineConfig::default());
        let rows: Vec<_> = samples.iter().filter(|s| s.axis == ScanAxis::Row).collect();
        assert_eq!(rows.len(), 8, "one per scanned row: {samples:?}");
        assert!(
            samples.iter().all(|s| s.axis == ScanAxis::Row),
            "a steep line crosses no column scan as a narrow run: {samples:?}"
        );
        for s in &rows {
            let e = off_line(s, x0, y0, dx, dy);
            assert!(e < 0.25, "sample {s:?} is {e:.3} px off the line");
        }
    }

    #[test]
    fn a_flat_line_is_found_on_the_column_scans() {
        let mut seg = blank(96, 40);
        let (x0, y0, dx, dy) = (0.0, 37.8, 1.0, -0.15);
        paint_line(&mut seg, x0, y0, dx, dy, 1.0);
        let samples = centreline_samples(&seg, &CentrelineConfig::default());
        assert_eq!(samples.len(), 12, "{samples:?}");
        for s in &samples {
            assert_eq!(s.axis, ScanAxis::Column);
            assert!(off_line(s, x0, y0, dx, dy) < 0.25, "{s:?}");
        }
    }

    #[test]
    fn two_lines_side_by_side_give_one_sample_each_and_merged_ones_one_between() {
        // Two sub-conductors 12 px apart: separate crossings.
        let mut seg = blank(64, 32);
        paint_line(&mut seg, 40.0, 0.0, 0.0, 1.0, 1.0);
        paint_line(&mut seg, 52.0, 0.0, 0.0, 1.0, 1.0);
        let samples = centreline_samples(&seg, &CentrelineConfig::default());
        assert_eq!(samples.len(), 8, "two per scanned row: {samples:?}");
        for s in &samples {
            let e = off_line(s, 40.0, 0.0, 0.0, 1.0).min(off_line(s, 52.0, 0.0, 0.0, 1.0));
            assert!(e < 0.25, "{s:?}");
        }
        // 3 px apart: one run, one sample between them (the ground gates it).
        let mut seg = blank(64, 32);
        paint_line(&mut seg, 40.0, 0.0, 0.0, 1.0, 1.0);
        paint_line(&mut seg, 43.0, 0.0, 0.0, 1.0, 1.0);
        let merged = centreline_samples(&seg, &CentrelineConfig::default());
        assert_eq!(merged.len(), 4, "{merged:?}");
        assert!(
            merged
                .iter()
                .all(|s| off_line(s, 41.5, 0.0, 0.0, 1.0) < 0.3)
        );
    }

    #[test]
    fn crossings_at_a_spacer_or_the_frame_edge_are_left_out() {
        let mut seg = blank(64, 32);
        paint_line(&mut seg, 40.0, 0.0, 0.0, 1.0, 1.0);
        let before = centreline_samples(&seg, &CentrelineConfig::default()).len();
        // A spacer cell next to the crossing on row 4 (the first scanned row).
        seg.classes[4 * 64 + 21] = CLASS_SPACER;
        let after = centreline_samples(&seg, &CentrelineConfig::default());
        assert_eq!(after.len(), before - 1);
        assert!(after.iter().all(|s| s.y_px > 10.0));
        // A line along the frame's left edge.
        let mut seg = blank(64, 32);
        paint_line(&mut seg, 0.5, 0.0, 0.0, 1.0, 1.0);
        assert!(centreline_samples(&seg, &CentrelineConfig::default()).is_empty());
    }

    #[test]
    fn mismatched_buffers_give_nothing() {
        let mut seg = blank(16, 16);
        paint_line(&mut seg, 16.0, 0.0, 0.0, 1.0, 1.0);
        seg.conductor_prob.pop();
        assert!(centreline_samples(&seg, &CentrelineConfig::default()).is_empty());
        let mut seg = blank(16, 16);
        seg.stride = 0;
        assert!(centreline_samples(&seg, &CentrelineConfig::default()).is_empty());
    }
}
