//! The paper's false-detection filter (conductor pixels near a spacer's centroid) and the
//! border test.

use crate::segment::{CLASS_CONDUCTOR, SegmentationOutput};
use nalgebra::Vector2;

/// Conductor pixels (cells × stride²) whose cell centre lies within `radius_px` input pixels of
/// `centre_px`. Cells outside the grid are ignored; a non-finite centre or radius gives 0.
pub fn conductor_pixels_within(
    seg: &SegmentationOutput,
    centre_px: &Vector2<f64>,
    radius_px: f64,
) -> u32 {
    if !(centre_px.x.is_finite() && centre_px.y.is_finite() && radius_px.is_finite()) {
        return 0;
    }
    if radius_px < 0.0 || seg.stride == 0 || seg.out_width == 0 || seg.out_height == 0 {
        return 0;
    }
    let s = f64::from(seg.stride);
    let half = (s - 1.0) / 2.0;
    // Cell index range whose centres can be within the radius.
    let to_cell = |px: f64| (px - half) / s;
    let clamp = |v: f64, max: u32| v.clamp(0.0, f64::from(max - 1));
    let j0 = clamp(to_cell(centre_px.x - radius_px).floor(), seg.out_width) as u32;
    let j1 = clamp(to_cell(centre_px.x + radius_px).ceil(), seg.out_width) as u32;
    let i0 = clamp(to_cell(centre_px.y - radius_px).floor(), seg.out_height) as u32;
    let i1 = clamp(to_cell(centre_px.y + radius_px).ceil(), seg.out_height) as u32;
    let r2 = radius_px * radius_px;
    let w = seg.out_width as usize;
    let mut count = 0u64;
    for i in i0..=i1 {
        let dy = s * f64::from(i) + half - centre_px.y;
        let row = i as usize * w;
        for j in j0..=j1 {
            let dx = s * f64::from(j) + half - centre_px.x;
            if dx * dx + dy * dy <= r2
                && seg.classes.get(row + j as usize) == Some(&CLASS_CONDUCTOR)
            {
                count += 1;
            }
        }
    }
    (count * u64::from(seg.stride) * u64::from(seg.stride)).min(u64::from(u32::MAX)) as u32
}

/// True when a pixel lies in the outer `fraction` of a `width_px × height_px` image on any side
/// (same test as `sagscope_protocol::camera::CameraModel::in_border`).
pub fn in_border(px: &Vector2<f64>, width_px: u32, height_px: u32, fraction: f64) -> bool {
    let w = f64::from(width_px);
    let h = f64::from(height_px);
    px.x < w * fraction
        || px.x > w * (1.0 - fraction)
        || px.y < h * fraction
        || px.y > h * (1.0 - fraction)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seg_with(classes: Vec<u8>, w: u32, h: u32, stride: u32) -> SegmentationOutput {
        SegmentationOutput {
            classes,
            ..SegmentationOutput::empty(w, h, stride)
        }
    }

    #[test]
    fn counts_conductor_cells_in_the_disc_scaled_by_stride() {
        // A horizontal conductor along row 5 of a 20x11 grid, stride 2.
        let (w, h) = (20u32, 11u32);
        let mut classes = vec![0u8; (w * h) as usize];
        for j in 0..w {
            classes[(5 * w + j) as usize] = CLASS_CONDUCTOR;
        }
        let seg = seg_with(classes, w, h, 2);
        // Centre at cell (10, 5) → input pixel (20.5, 10.5); radius 4.1 px covers cells 8..=12.
        let n = conductor_pixels_within(&seg, &Vector2::new(20.5, 10.5), 4.1);
        assert_eq!(n, 5 * 4);
        // Far from the line: nothing.
        assert_eq!(
            conductor_pixels_within(&seg, &Vector2::new(20.5, 0.5), 4.0),
            0
        );
        assert_eq!(
            conductor_pixels_within(&seg, &Vector2::new(f64::NAN, 0.5), 4.0),
            0
        );
        // A centre outside the grid with a radius reaching in.
        assert_eq!(
            conductor_pixels_within(&seg, &Vector2::new(-3.5, 10.5), 4.1),
            4
        );
    }

    #[test]
    fn border_band() {
        assert!(in_border(&Vector2::new(383.0, 1000.0), 3840, 2160, 0.1));
        assert!(!in_border(&Vector2::new(385.0, 1000.0), 3840, 2160, 0.1));
        assert!(in_border(&Vector2::new(2000.0, 2000.0), 3840, 2160, 0.1));
    }
}
