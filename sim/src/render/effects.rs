//! Camera effects applied to a rendered canvas: exposure and white balance, blur, sensor noise and JPEG
//! compression. The masks stay exact (they describe the scene, not the picture).

use std::io::Cursor;

use image::ImageEncoder;
use image::codecs::jpeg::{JpegDecoder, JpegEncoder};
use image::{ColorType, ImageDecoder};

use crate::render::background::hash;
use crate::render::raster::Canvas;

/// Photometric options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Effects {
    /// Exposure gain (1 = nominal).
    pub exposure: f32,
    /// Gamma applied after the gain (1 = none).
    pub gamma: f32,
    /// Per-channel white balance gains.
    pub white_balance: [f32; 3],
    /// Box blur radius, pixels (two passes, roughly Gaussian); 0 = none.
    pub blur_px: u32,
    /// Sensor noise σ, grey levels.
    pub noise_sigma: f32,
    /// JPEG quality 1..100; 0 = no compression.
    pub jpeg_quality: u8,
    /// Seed of the noise pattern.
    pub seed: u64,
}

impl Default for Effects {
    fn default() -> Self {
        Self {
            exposure: 1.0,
            gamma: 1.0,
            white_balance: [1.0; 3],
            blur_px: 0,
            noise_sigma: 2.0,
            jpeg_quality: 0,
            seed: 0,
        }
    }
}

/// The exposure / white balance / gamma lookup table of each channel.
fn tone_lut(fx: &Effects) -> [[u8; 256]; 3] {
    let mut lut = [[0u8; 256]; 3];
    for (ch, t) in lut.iter_mut().enumerate() {
        for (v, o) in t.iter_mut().enumerate() {
            let x = (v as f32 / 255.0 * fx.exposure * fx.white_balance[ch]).clamp(0.0, 1.0);
            *o = (x.powf(1.0 / fx.gamma) * 255.0 + 0.5) as u8;
        }
    }
    lut
}

/// Sensor noise of one channel: sum of two uniforms from 10-bit fields of the pixel hash (triangular,
/// σ = 1/√6 of the half-range), scaled to σ grey levels.
#[inline]
fn channel_noise(h: u64, ch: usize, sigma: f32) -> f32 {
    let a = ((h >> (ch * 20)) & 0x3ff) as f32 / 1023.0;
    let b = ((h >> (ch * 20 + 10)) & 0x3ff) as f32 / 1023.0;
    (a + b - 1.0) * sigma * 2.449
}

/// Applies the effects in camera order: optics (blur), exposure, noise, compression.
pub fn apply(canvas: &mut Canvas, fx: &Effects) {
    blur(canvas, fx);
    let lut = tone_lut(fx);
    let sigma = fx.noise_sigma;
    let w = canvas.width;
    if w > 0 {
        for (y, row) in canvas.rgb.chunks_exact_mut(3 * w).enumerate() {
            // Noise keyed on the full-frame pixel position, so a tile matches the frame it was cut from.
            let yk = fx.seed ^ (((y as i64 + i64::from(canvas.y0)) as u64) << 32);
            for (x, px) in (i64::from(canvas.x0)..).zip(row.chunks_exact_mut(3)) {
                if sigma > 0.0 {
                    let h = hash(yk ^ (x as u64 & 0xffff_ffff));
                    for (ch, v) in px.iter_mut().enumerate() {
                        let out = f32::from(lut[ch][*v as usize]) + channel_noise(h, ch, sigma);
                        *v = out.clamp(0.0, 255.0) as u8;
                    }
                } else {
                    for (ch, v) in px.iter_mut().enumerate() {
                        *v = lut[ch][*v as usize];
                    }
                }
            }
        }
    }
    compress(canvas, fx);
}

/// [`apply`] as it was before the row loop (a division per pixel), kept as the oracle of its test and the
/// baseline of the renderer benchmark.
#[doc(hidden)]
pub fn apply_reference(canvas: &mut Canvas, fx: &Effects) {
    blur(canvas, fx);
    let lut = tone_lut(fx);
    let sigma = fx.noise_sigma;
    let (w, x0, y0) = (canvas.width, canvas.x0, canvas.y0);
    for (i, px) in canvas.rgb.chunks_exact_mut(3).enumerate() {
        let (x, y) = (
            (i % w) as i64 + i64::from(x0),
            (i / w) as i64 + i64::from(y0),
        );
        let h = if sigma > 0.0 {
            hash(fx.seed ^ ((y as u64) << 32) ^ (x as u64 & 0xffff_ffff))
        } else {
            0
        };
        for (ch, v) in px.iter_mut().enumerate() {
            let mut out = f32::from(lut[ch][*v as usize]);
            if sigma > 0.0 {
                out += channel_noise(h, ch, sigma);
            }
            *v = out.clamp(0.0, 255.0) as u8;
        }
    }
    compress(canvas, fx);
}

fn blur(canvas: &mut Canvas, fx: &Effects) {
    if fx.blur_px > 0 {
        for _ in 0..2 {
            box_blur(
                &mut canvas.rgb,
                canvas.width,
                canvas.height,
                fx.blur_px as usize,
            );
        }
    }
}

fn compress(canvas: &mut Canvas, fx: &Effects) {
    if fx.jpeg_quality > 0
        && let Some(rgb) =
            jpeg_round_trip(&canvas.rgb, canvas.width, canvas.height, fx.jpeg_quality)
    {
        canvas.rgb = rgb;
    }
}

fn box_blur(rgb: &mut [u8], w: usize, h: usize, r: usize) {
    if w == 0 || h == 0 {
        return;
    }
    let mut tmp = vec![0u8; rgb.len()];
    let norm = 1.0 / (2 * r + 1) as f32;
    // Horizontal pass into tmp, vertical pass back, clamping at the edges.
    for y in 0..h {
        for ch in 0..3 {
            let at = |x: isize| rgb[3 * (y * w + x.clamp(0, w as isize - 1) as usize) + ch] as u32;
            let mut acc: u32 = (-(r as isize)..=r as isize).map(at).sum();
            for x in 0..w {
                tmp[3 * (y * w + x) + ch] = (acc as f32 * norm + 0.5) as u8;
                acc += at(x as isize + r as isize + 1);
                acc -= at(x as isize - r as isize);
            }
        }
    }
    for x in 0..w {
        for ch in 0..3 {
            let at = |y: isize| tmp[3 * (y.clamp(0, h as isize - 1) as usize * w + x) + ch] as u32;
            let mut acc: u32 = (-(r as isize)..=r as isize).map(at).sum();
            for y in 0..h {
                rgb[3 * (y * w + x) + ch] = (acc as f32 * norm + 0.5) as u8;
                acc += at(y as isize + r as isize + 1);
                acc -= at(y as isize - r as isize);
            }
        }
    }
}

/// Encodes and decodes RGB24 as JPEG at `quality`, giving real block artefacts. `None` if the codec fails.
pub fn jpeg_round_trip(rgb: &[u8], w: usize, h: usize, quality: u8) -> Option<Vec<u8>> {
    let mut buf = Vec::new();
    JpegEncoder::new_with_quality(&mut buf, quality.clamp(1, 100))
        .write_image(rgb, w as u32, h as u32, ColorType::Rgb8.into())
        .ok()?;
    let dec = JpegDecoder::new(Cursor::new(buf)).ok()?;
    let mut out = vec![0u8; dec.total_bytes() as usize];
    dec.read_image(&mut out).ok()?;
    (out.len() == rgb.len()).then_some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn effects_are_deterministic_and_noise_has_the_right_sigma() {
        let mut a = Canvas::new(0, 0, 128, 128);
        a.rgb.iter_mut().for_each(|v| *v = 128);
        let mut b = a.clone();
        let fx = Effects {
            noise_sigma: 4.0,
            seed: 5,
            ..Default::default()
        };
        apply(&mut a, &fx);
        apply(&mut b, &fx);
        assert_eq!(a.rgb, b.rgb);
        let n = a.rgb.len() as f64;
        let mean = a.rgb.iter().map(|v| f64::from(*v)).sum::<f64>() / n;
        let var = a
            .rgb
            .iter()
            .map(|v| (f64::from(*v) - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!((mean - 128.0).abs() < 0.6, "{mean}");
        assert!((var.sqrt() - 4.0).abs() < 0.4, "{}", var.sqrt());
    }

    #[test]
    fn row_loop_equals_the_reference_bit_for_bit() {
        let mut a = Canvas::new(37, 1021, 97, 61);
        for (i, v) in a.rgb.iter_mut().enumerate() {
            *v = (hash(i as u64) & 0xff) as u8;
        }
        let mut b = a.clone();
        for fx in [
            Effects {
                noise_sigma: 5.0,
                exposure: 1.3,
                gamma: 0.9,
                white_balance: [1.05, 1.0, 0.93],
                seed: 77,
                ..Default::default()
            },
            Effects {
                noise_sigma: 0.0,
                exposure: 0.7,
                ..Default::default()
            },
        ] {
            apply(&mut a, &fx);
            apply_reference(&mut b, &fx);
            assert_eq!(a.rgb, b.rgb);
        }
    }

    #[test]
    fn blur_and_jpeg_keep_the_mean() {
        let mut c = Canvas::new(0, 0, 64, 64);
        for (i, v) in c.rgb.iter_mut().enumerate() {
            *v = if (i / 3 / 64 / 8 + i / 3 % 64 / 8) % 2 == 0 {
                200
            } else {
                40
            };
        }
        let before: u64 = c.rgb.iter().map(|v| u64::from(*v)).sum();
        apply(
            &mut c,
            &Effects {
                blur_px: 2,
                noise_sigma: 0.0,
                jpeg_quality: 60,
                ..Default::default()
            },
        );
        let after: u64 = c.rgb.iter().map(|v| u64::from(*v)).sum();
        assert!((before as f64 - after as f64).abs() / (before as f64) < 0.02);
        assert!(
            c.rgb.iter().any(|v| *v > 45 && *v < 195),
            "edges got softened"
        );
    }
}
