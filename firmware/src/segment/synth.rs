//! A deterministic synthetic survey frame for benchmarks and smoke tests of the segmenter:
//! a smooth sky-to-ground gradient with mild noise and a few bundles of thin dark conductors
//! crossing the frame, so conductor-guided tile skipping has realistic work to do (the
//! conductors cross the whole width but only a band of rows). Not a training or accuracy
//! source: that is the sim renderer.

use crate::frame::RgbFrame;

/// Tiny deterministic generator (SplitMix64), so no RNG dependency is needed here.
struct SplitMix(u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// One straight bundle: `n_sub` parallel lines `spacing_px` apart through (x=0, y=y0_px) with
/// slope `dy/dx`.
#[derive(Clone, Copy, Debug)]
pub struct SynthBundle {
    /// Row where the bundle's first line crosses column 0.
    pub y0_px: f64,
    /// Slope dy/dx.
    pub slope: f64,
    /// Sub-conductors.
    pub n_sub: u32,
    /// Vertical spacing between sub-conductors.
    pub spacing_px: f64,
}

/// Renders a `width × height` frame with the given bundles (1.6 px wide dark lines).
pub fn synthetic_frame(
    width_px: u32,
    height_px: u32,
    bundles: &[SynthBundle],
    seed: u64,
) -> RgbFrame {
    let mut rng = SplitMix(seed);
    let mut frame = RgbFrame::filled(width_px.max(1), height_px.max(1), [0, 0, 0]);
    let w = frame.width_px as usize;
    let h = frame.height_px as usize;
    for y in 0..h {
        let t = y as f64 / h as f64;
        let base = [120.0 + 40.0 * t, 150.0 + 10.0 * t, 190.0 - 60.0 * t];
        for x in 0..w {
            let n = (rng.unit() - 0.5) * 4.0;
            let i = (y * w + x) * 3;
            for (c, b) in base.iter().enumerate() {
                frame.data[i + c] = (b + n).clamp(0.0, 255.0) as u8;
            }
        }
    }
    let half_width_px = 0.8;
    for b in bundles {
        for k in 0..b.n_sub {
            let off = f64::from(k) * b.spacing_px;
            for x in 0..w {
                let yc = b.y0_px + off + b.slope * x as f64;
                let lo = (yc - 2.0).floor().max(0.0) as usize;
                let hi = ((yc + 2.0).ceil() as usize).min(h.saturating_sub(1));
                for y in lo..=hi {
                    // Coverage of a 1.6 px line by pixel row y (distance measured vertically,
                    // good enough for the shallow slopes used here).
                    let d = (y as f64 - yc).abs();
                    let a = (half_width_px + 0.5 - d).clamp(0.0, 1.0);
                    if a > 0.0 {
                        let i = (y * w + x) * 3;
                        for c in 0..3 {
                            let v = f64::from(frame.data[i + c]);
                            frame.data[i + c] = (v * (1.0 - a) + 45.0 * a).round() as u8;
                        }
                    }
                }
            }
        }
    }
    frame
}

/// The benchmark frame: 3 quad bundles crossing a 3840×2160 frame at shallow slopes.
pub fn benchmark_frame(seed: u64) -> RgbFrame {
    let bundles = [
        SynthBundle {
            y0_px: 700.0,
            slope: 0.05,
            n_sub: 4,
            spacing_px: 22.0,
        },
        SynthBundle {
            y0_px: 1000.0,
            slope: 0.05,
            n_sub: 4,
            spacing_px: 22.0,
        },
        SynthBundle {
            y0_px: 1300.0,
            slope: 0.05,
            n_sub: 4,
            spacing_px: 22.0,
        },
    ];
    synthetic_frame(3840, 2160, &bundles, seed)
}

/// A spacer seen square-on for tests of the centre refinement: a dark bar of half sizes `bar_half_px`
/// (across, along) with two conductors through its ends (`conductor_offset_px` from the centre, 2 px
/// wide, `conductor_half_len_px` long), turned by `angle_rad`, centred at the sub-pixel `centre_px`,
/// anti-aliased by 4×4 supersampling, on a ground with a gradient (not symmetric about the centre) and a
/// slight colour tint.
pub fn spacer_scene(
    width_px: u32,
    height_px: u32,
    centre_px: (f64, f64),
    angle_rad: f64,
    bar_half_px: (f64, f64),
    conductor_offset_px: f64,
    conductor_half_len_px: f64,
) -> RgbFrame {
    let (sin, cos) = angle_rad.sin_cos();
    let mut data = vec![0u8; width_px as usize * height_px as usize * 3];
    for y in 0..height_px {
        for x in 0..width_px {
            let mut cover = 0.0;
            for sy in 0..4 {
                for sx in 0..4 {
                    let px = f64::from(x) + (f64::from(sx) + 0.5) / 4.0 - 0.5 - centre_px.0;
                    let py = f64::from(y) + (f64::from(sy) + 0.5) / 4.0 - 0.5 - centre_px.1;
                    // u across the bar (along the conductors), t along it.
                    let (u, t) = (cos * px + sin * py, -sin * px + cos * py);
                    let bar = u.abs() < bar_half_px.0 && t.abs() < bar_half_px.1;
                    let conductor = (t.abs() - conductor_offset_px).abs() < 1.0
                        && u.abs() < conductor_half_len_px;
                    if bar || conductor {
                        cover += 1.0 / 16.0;
                    }
                }
            }
            let ground = 90.0 + 0.6 * f64::from(x) + 0.2 * f64::from(y);
            let v = ground * (1.0 - cover) + 20.0 * cover;
            let i = 3 * (y as usize * width_px as usize + x as usize);
            data[i] = v as u8;
            data[i + 1] = (v * 0.9) as u8;
            data[i + 2] = (v * 0.8) as u8;
        }
    }
    RgbFrame {
        width_px,
        height_px,
        data,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_lines_are_dark() {
        let b = [SynthBundle {
            y0_px: 20.0,
            slope: 0.0,
            n_sub: 2,
            spacing_px: 10.0,
        }];
        let f1 = synthetic_frame(64, 48, &b, 7);
        let f2 = synthetic_frame(64, 48, &b, 7);
        assert_eq!(f1, f2);
        let on = f1.pixel(10, 20).unwrap();
        let off = f1.pixel(10, 25).unwrap();
        assert!(on[0] < 70 && off[0] > 100, "{on:?} {off:?}");
        assert!(f1.pixel(10, 30).unwrap()[0] < 70);
    }
}
