//! 2D rasterisation into an RGB image with class and instance masks: anti-aliased tapered capsules (projected
//! cylinders) with cylinder shading. Only the pixels near a primitive are touched.

/// Class ids of the masks.
pub mod class {
    /// Background.
    pub const BACKGROUND: u8 = 0;
    /// Conductor.
    pub const CONDUCTOR: u8 = 1;
    /// Spacer.
    pub const SPACER: u8 = 2;
}

/// An RGB image with its class and instance masks, covering the pixel window `[x0, x0 + width) × [y0, y0 +
/// height)` of the full camera frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Canvas {
    /// First column of the window in full-frame pixels.
    pub x0: i32,
    /// First row of the window in full-frame pixels.
    pub y0: i32,
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// RGB24, row-major.
    pub rgb: Vec<u8>,
    /// Class id per pixel.
    pub class: Vec<u8>,
    /// Instance id per pixel (spacer instance ids; 0 = none).
    pub instance: Vec<u16>,
}

/// How a primitive writes the masks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MaskWrite {
    /// Class id written where the pixel centre is inside the primitive.
    pub class: u8,
    /// Instance id written with it.
    pub instance: u16,
}

/// A 2D tapered capsule in full-frame pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule2 {
    /// Start point (u, v), pixels.
    pub p0: [f64; 2],
    /// End point, pixels.
    pub p1: [f64; 2],
    /// Radius at the start, pixels.
    pub r0: f64,
    /// Radius at the end, pixels.
    pub r1: f64,
}

impl Capsule2 {
    /// Pixel bounding box `(xmin, ymin, xmax, ymax)` (inclusive), full-frame coordinates.
    pub fn bbox(&self) -> (i32, i32, i32, i32) {
        let r = self.r0.max(self.r1).max(0.5) + 1.5;
        let xmin = (self.p0[0].min(self.p1[0]) - r).floor();
        let ymin = (self.p0[1].min(self.p1[1]) - r).floor();
        let xmax = (self.p0[0].max(self.p1[0]) + r).ceil();
        let ymax = (self.p0[1].max(self.p1[1]) + r).ceil();
        let c = |v: f64| v.clamp(-1e6, 1e6) as i32;
        (c(xmin), c(ymin), c(xmax), c(ymax))
    }

    /// For pixel centre (x, y): (distance to the axis minus the local radius, signed offset across / radius,
    /// the true local radius in pixels). Negative first value = inside.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let (dx, dy) = (self.p1[0] - self.p0[0], self.p1[1] - self.p0[1]);
        let len2 = dx * dx + dy * dy;
        let (px, py) = (x - self.p0[0], y - self.p0[1]);
        let t = if len2 > 1e-12 {
            ((px * dx + py * dy) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let (ex, ey) = (px - t * dx, py - t * dy);
        let d = (ex * ex + ey * ey).sqrt();
        let r = self.r0 + (self.r1 - self.r0) * t;
        let cross = if len2 > 1e-12 {
            (dx * py - dy * px) / len2.sqrt()
        } else {
            ex
        };
        (d - r.max(0.5), cross / r.max(0.5), r)
    }
}

impl Canvas {
    /// A black canvas over the given window.
    pub fn new(x0: i32, y0: i32, width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            x0,
            y0,
            width,
            height,
            rgb: vec![0; 3 * n],
            class: vec![0; n],
            instance: vec![0; n],
        }
    }

    /// Draws a shaded, anti-aliased capsule of colour `rgb` (0..1 floats; shaded like a lit cylinder), writing
    /// the masks where the pixel centre lies inside the true radius (at least half a pixel wide).
    pub fn draw_capsule(&mut self, cap: &Capsule2, rgb: [f32; 3], mask: Option<MaskWrite>) {
        let (xmin, ymin, xmax, ymax) = cap.bbox();
        let xa = (xmin - self.x0).max(0);
        let ya = (ymin - self.y0).max(0);
        let xb = (xmax - self.x0).min(self.width as i32 - 1);
        let yb = (ymax - self.y0).min(self.height as i32 - 1);
        if xa > xb || ya > yb {
            return;
        }
        for yy in ya..=yb {
            let y = f64::from(yy + self.y0);
            let row = yy as usize * self.width;
            for xx in xa..=xb {
                let x = f64::from(xx + self.x0);
                let (sd, across, r) = cap.sample(x, y);
                if sd >= 0.5 {
                    continue;
                }
                // Thin lines: drawn at least one pixel wide with their true width as opacity.
                let thin = (2.0 * r).min(1.0) as f32;
                let cover = ((0.5 - sd).min(1.0) as f32) * thin;
                let a = across.clamp(-1.0, 1.0) as f32;
                // Light from the upper left of the image: a lit cylinder with a highlight.
                let lit = 0.55 + 0.45 * (1.0 - a * a).max(0.0).sqrt() - 0.2 * a;
                let spec = (1.0 - (a + 0.35).abs() * 4.0).max(0.0) * 0.25;
                let i = row + xx as usize;
                for (ch, &colour) in rgb.iter().enumerate().take(3) {
                    let src = (colour * lit + spec).clamp(0.0, 1.0) * 255.0;
                    let dst = &mut self.rgb[3 * i + ch];
                    *dst = (f32::from(*dst) * (1.0 - cover) + src * cover + 0.5) as u8;
                }
                if let Some(m) = mask
                    && sd <= 0.0
                {
                    self.class[i] = m.class;
                    self.instance[i] = m.instance;
                }
            }
        }
    }

    /// Counts the mask pixels a set of capsules would cover, ignoring the window (for visibility).
    pub fn unclipped_area(caps: &[Capsule2]) -> usize {
        let Some((xmin, ymin, xmax, ymax)) = caps
            .iter()
            .map(Capsule2::bbox)
            .reduce(|a, b| (a.0.min(b.0), a.1.min(b.1), a.2.max(b.2), a.3.max(b.3)))
        else {
            return 0;
        };
        let (w, h) = ((xmax - xmin + 1) as usize, (ymax - ymin + 1) as usize);
        if w * h > 16_000_000 {
            return usize::MAX;
        }
        let mut scratch = Canvas {
            x0: xmin,
            y0: ymin,
            width: w,
            height: h,
            rgb: Vec::new(),
            class: vec![0; w * h],
            instance: Vec::new(),
        };
        for c in caps {
            scratch.mark(c);
        }
        scratch.class.iter().filter(|c| **c != 0).count()
    }

    fn mark(&mut self, cap: &Capsule2) {
        let (xmin, ymin, xmax, ymax) = cap.bbox();
        let xa = (xmin - self.x0).max(0);
        let ya = (ymin - self.y0).max(0);
        let xb = (xmax - self.x0).min(self.width as i32 - 1);
        let yb = (ymax - self.y0).min(self.height as i32 - 1);
        for yy in ya..=yb {
            for xx in xa..=xb {
                let (sd, _, _) = cap.sample(f64::from(xx + self.x0), f64::from(yy + self.y0));
                if sd <= 0.0 {
                    self.class[yy as usize * self.width + xx as usize] = 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn capsule_mask_centroid_and_width() {
        let mut c = Canvas::new(0, 0, 64, 64);
        let cap = Capsule2 {
            p0: [10.3, 20.0],
            p1: [50.3, 44.0],
            r0: 3.0,
            r1: 3.0,
        };
        c.draw_capsule(
            &cap,
            [1.0, 1.0, 1.0],
            Some(MaskWrite {
                class: class::SPACER,
                instance: 7,
            }),
        );
        let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for y in 0..64 {
            for x in 0..64 {
                if c.instance[y * 64 + x] == 7 {
                    n += 1.0;
                    sx += x as f64;
                    sy += y as f64;
                }
            }
        }
        let (mx, my) = (sx / n, sy / n);
        assert!(
            (mx - 30.3).abs() < 0.3 && (my - 32.0).abs() < 0.3,
            "{mx} {my}"
        );
        // Area ≈ length · 2r + π r².
        let len = (40.0f64.powi(2) + 24.0f64.powi(2)).sqrt();
        let area = len * 6.0 + std::f64::consts::PI * 9.0;
        assert!((n - area).abs() / area < 0.05, "{n} vs {area}");
        assert_eq!(Canvas::unclipped_area(&[cap]) as f64, n);
        // Outside the window nothing is drawn, and nothing panics.
        let far = Capsule2 {
            p0: [-1e9, 5.0],
            p1: [1e9, 5.0],
            r0: 1.0,
            r1: 1.0,
        };
        let mut d = Canvas::new(100, 100, 8, 8);
        d.draw_capsule(&far, [1.0; 3], None);
        assert!(d.rgb.iter().all(|v| *v == 0));
    }
}
