//! The cheap conductor-evidence pass that decides whether a tile is worth running the net on.
//!
//! Spacers sit on conductors, and a conductor in the image is a thin (≈ 1–3 px) line darker or
//! brighter than what is behind it. On a sparse grid of the tile (every `step` pixels) the pass
//! computes the luminance second difference across the line, vertically and horizontally:
//! `|L(p) − (L(p − d) + L(p + d)) / 2|` with `d = offset_px`, and counts the samples where the
//! larger of the two reaches `contrast`. A tile with fewer than `min_pixels` such samples has no
//! thin-line structure at all (sky, smooth ground, blur) and is skipped. Textured backgrounds
//! (trees, gravel) respond too, so they are never skipped: the pass only removes tiles that
//! cannot contain a conductor, it never tries to find one. Cost: about 10 integer ops per
//! sample, ≈ 0.1–0.3 % of the network's work per tile at step 2.

use crate::frame::RgbFrame;

/// Gates of the evidence pass (copied from [`super::SegmenterConfig`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EvidenceGates {
    /// Minimum second-difference response in grey levels.
    pub contrast: u8,
    /// Second-difference offset in pixels.
    pub offset_px: u32,
    /// Responding samples needed to run the tile.
    pub min_pixels: u32,
    /// Sampling step in pixels.
    pub step_px: u32,
}

/// Luminance (BT.601 integer weights, 0–255) of pixel (x, y); caller keeps it in bounds.
#[inline]
fn luma(frame: &RgbFrame, x: u32, y: u32) -> i32 {
    let i = (y as usize * frame.width_px as usize + x as usize) * 3;
    match frame.data.get(i..i + 3) {
        Some(p) => (77 * i32::from(p[0]) + 150 * i32::from(p[1]) + 29 * i32::from(p[2])) >> 8,
        None => 0,
    }
}

/// Counts responding samples in the window `[x0, x0+w) × [y0, y0+h)` clipped to the frame,
/// stopping early once `gates.min_pixels` is reached. Returns the count (≤ min_pixels).
pub fn count_line_evidence(
    frame: &RgbFrame,
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    gates: &EvidenceGates,
) -> u32 {
    let d = gates.offset_px.max(1);
    let step = gates.step_px.max(1) as usize;
    let x_end = (x0.saturating_add(w)).min(frame.width_px);
    let y_end = (y0.saturating_add(h)).min(frame.height_px);
    // Samples need d pixels on each side.
    let xs = x0.max(d);
    let ys = y0.max(d);
    let xe = x_end.min(frame.width_px.saturating_sub(d));
    let ye = y_end.min(frame.height_px.saturating_sub(d));
    if xs >= xe || ys >= ye {
        return 0;
    }
    let threshold = 2 * i32::from(gates.contrast);
    let mut count = 0u32;
    for y in (ys..ye).step_by(step) {
        for x in (xs..xe).step_by(step) {
            let c2 = 2 * luma(frame, x, y);
            let vertical = (c2 - luma(frame, x, y - d) - luma(frame, x, y + d)).abs();
            let horizontal = (c2 - luma(frame, x - d, y) - luma(frame, x + d, y)).abs();
            if vertical.max(horizontal) >= threshold {
                count += 1;
                if count >= gates.min_pixels {
                    return count;
                }
            }
        }
    }
    count
}

/// True when the window holds enough thin-line evidence to run the network on it.
pub fn has_conductor_evidence(
    frame: &RgbFrame,
    x0: u32,
    y0: u32,
    w: u32,
    h: u32,
    gates: &EvidenceGates,
) -> bool {
    count_line_evidence(frame, x0, y0, w, h, gates) >= gates.min_pixels
}

#[cfg(test)]
mod tests {
    use super::*;

    const GATES: EvidenceGates = EvidenceGates {
        contrast: 10,
        offset_px: 3,
        min_pixels: 24,
        step_px: 2,
    };

    fn sky(w: u32, h: u32) -> RgbFrame {
        // A smooth vertical gradient, like a sky.
        let mut f = RgbFrame::filled(w, h, [0, 0, 0]);
        for y in 0..h {
            for x in 0..w {
                let i = ((y * w + x) * 3) as usize;
                let v = (150 + y * 60 / h) as u8;
                f.data[i..i + 3].copy_from_slice(&[v - 20, v, v + 30]);
            }
        }
        f
    }

    fn draw_line(f: &mut RgbFrame, slope: f64, y_at_0: f64, grey: u8) {
        for x in 0..f.width_px {
            let yc = y_at_0 + slope * f64::from(x);
            for dy in -1i32..=1 {
                let y = yc.round() as i32 + dy;
                if y >= 0 && (y as u32) < f.height_px {
                    let i = ((y as u32 * f.width_px + x) * 3) as usize;
                    f.data[i..i + 3].copy_from_slice(&[grey; 3]);
                }
            }
        }
    }

    #[test]
    fn smooth_sky_has_no_evidence() {
        let f = sky(256, 256);
        assert_eq!(count_line_evidence(&f, 0, 0, 256, 256, &GATES), 0);
    }

    #[test]
    fn a_thin_dark_line_is_evidence() {
        let mut f = sky(256, 256);
        draw_line(&mut f, 0.07, 100.0, 40);
        assert!(has_conductor_evidence(&f, 0, 0, 256, 256, &GATES));
        // The half without the line stays empty.
        assert!(!has_conductor_evidence(&f, 0, 160, 256, 96, &GATES));
    }

    #[test]
    fn windows_past_the_frame_are_clipped() {
        let f = sky(40, 30);
        assert_eq!(count_line_evidence(&f, 30, 20, 512, 512, &GATES), 0);
        assert_eq!(count_line_evidence(&f, 100, 100, 10, 10, &GATES), 0);
    }
}
