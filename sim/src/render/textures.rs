//! Photo textures for land cover (training data only): a directory of PNG/JPEG images (for instance the
//! scikit-image sample textures that `training/textures.py` extracts) loaded once and sampled by the ground
//! shader as extra land-cover cells, each with its own scale, rotation, brightness and colour jitter.
//!
//! Images are normalised to mean 1 (per channel for colour photos, one tint for greyscale ones), so a cell's
//! brightness comes from the shader, not from the photo. Sampling is bilinear with mirrored repetition (no
//! seams where the texture tiles).

use std::path::{Path, PathBuf};

/// Why a texture directory could not be used.
#[derive(Debug, thiserror::Error)]
pub enum TextureError {
    /// The directory cannot be read.
    #[error("reading texture directory {path}: {source}")]
    Io {
        /// The directory.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// An image cannot be decoded.
    #[error("decoding texture {path}: {source}")]
    Image {
        /// The file.
        path: PathBuf,
        /// The error.
        source: image::ImageError,
    },
    /// An image is too small, too large or black.
    #[error("texture {path}: {reason}")]
    Unusable {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// No image in the directory.
    #[error("no PNG or JPEG texture in {0}")]
    Empty(PathBuf),
}

/// Smallest usable side, pixels.
pub const MIN_SIDE_PX: u32 = 16;
/// Largest usable side, pixels.
pub const MAX_SIDE_PX: u32 = 8192;

/// One photo texture, normalised to mean 1.
#[derive(Clone, PartialEq)]
pub struct PhotoTexture {
    /// File stem.
    pub name: String,
    /// Width, texels.
    pub width: usize,
    /// Height, texels.
    pub height: usize,
    /// Whether the image is greyscale (the shader tints it).
    pub grey: bool,
    texels: Vec<[f32; 3]>,
}

impl std::fmt::Debug for PhotoTexture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "PhotoTexture({} {}x{}{})",
            self.name,
            self.width,
            self.height,
            if self.grey { " grey" } else { "" }
        )
    }
}

impl PhotoTexture {
    /// A texture from RGB8 pixels (row-major); `None` if the image is black or has a bad size.
    pub fn from_rgb8(name: &str, width: usize, height: usize, rgb: &[u8]) -> Option<Self> {
        if width == 0 || height == 0 || rgb.len() != 3 * width * height {
            return None;
        }
        let grey = rgb.chunks_exact(3).all(|p| p[0] == p[1] && p[1] == p[2]);
        let mut mean = [0f64; 3];
        for p in rgb.chunks_exact(3) {
            for ch in 0..3 {
                mean[ch] += f64::from(p[ch]);
            }
        }
        let n = (width * height) as f64;
        let mean = mean.map(|m| m / n);
        if mean.iter().any(|m| *m < 1.0) {
            return None;
        }
        // Greyscale: one scale; colour: per channel (the shader's jitter supplies the colour cast).
        let m_all = (mean[0] + mean[1] + mean[2]) / 3.0;
        let inv = if grey {
            [1.0 / m_all; 3]
        } else {
            mean.map(|m| 1.0 / m)
        };
        let texels = rgb
            .chunks_exact(3)
            .map(|p| {
                [
                    (f64::from(p[0]) * inv[0]) as f32,
                    (f64::from(p[1]) * inv[1]) as f32,
                    (f64::from(p[2]) * inv[2]) as f32,
                ]
            })
            .collect();
        Some(Self {
            name: name.to_string(),
            width,
            height,
            grey,
            texels,
        })
    }

    /// Bilinear sample at texel coordinates (s, t), mirrored repetition outside the image.
    pub fn sample(&self, s: f64, t: f64) -> [f32; 3] {
        let (w, h) = (self.width, self.height);
        // Mirrored repetition folds any coordinate into [0, size); texel centres at integer + 0.5.
        let fold = |x: f64, n: usize| -> f64 {
            let period = 2.0 * n as f64;
            let m = x.rem_euclid(period);
            if m < n as f64 { m } else { period - m }
        };
        let (x, y) = (fold(s, w) - 0.5, fold(t, h) - 0.5);
        let (xf, yf) = (x.floor(), y.floor());
        let (tx, ty) = ((x - xf) as f32, (y - yf) as f32);
        let clamp = |v: f64, n: usize| (v.max(0.0) as usize).min(n - 1);
        let (x0, y0) = (clamp(xf, w), clamp(yf, h));
        let (x1, y1) = (clamp(xf + 1.0, w), clamp(yf + 1.0, h));
        let at = |x: usize, y: usize| self.texels[y * w + x];
        let (a, b, c, d) = (at(x0, y0), at(x1, y0), at(x0, y1), at(x1, y1));
        let mut out = [0f32; 3];
        for ch in 0..3 {
            let top = a[ch] + (b[ch] - a[ch]) * tx;
            let bottom = c[ch] + (d[ch] - c[ch]) * tx;
            out[ch] = top + (bottom - top) * ty;
        }
        out
    }
}

/// The photo textures of a directory, in file-name order (so a seed picks the same texture every run).
#[derive(Debug, Clone, PartialEq)]
pub struct PhotoTextures {
    list: Vec<PhotoTexture>,
}

impl PhotoTextures {
    /// Textures from images already in memory; `None` if the list is empty.
    pub fn new(list: Vec<PhotoTexture>) -> Option<Self> {
        (!list.is_empty()).then_some(Self { list })
    }

    /// Loads every `*.png`, `*.jpg` and `*.jpeg` of `dir` (other files are ignored).
    pub fn load_dir(dir: &Path) -> Result<Self, TextureError> {
        let io = |source| TextureError::Io {
            path: dir.to_path_buf(),
            source,
        };
        let mut paths: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(io)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| {
                p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                    matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg")
                })
            })
            .collect();
        paths.sort();
        let mut list = Vec::new();
        for path in paths {
            let img = image::open(&path).map_err(|source| TextureError::Image {
                path: path.clone(),
                source,
            })?;
            let (w, h) = (img.width(), img.height());
            if w.min(h) < MIN_SIDE_PX || w.max(h) > MAX_SIDE_PX {
                return Err(TextureError::Unusable {
                    path,
                    reason: format!(
                        "{w}x{h} is outside {MIN_SIDE_PX}..={MAX_SIDE_PX} pixels a side"
                    ),
                });
            }
            let rgb = img.to_rgb8();
            let name = path
                .file_stem()
                .and_then(|s| s.to_str())
                .unwrap_or("texture")
                .to_string();
            let tex = PhotoTexture::from_rgb8(&name, w as usize, h as usize, rgb.as_raw())
                .ok_or_else(|| TextureError::Unusable {
                    path: path.clone(),
                    reason: "the image is black".into(),
                })?;
            list.push(tex);
        }
        Self::new(list).ok_or_else(|| TextureError::Empty(dir.to_path_buf()))
    }

    /// Number of textures.
    pub fn len(&self) -> usize {
        self.list.len()
    }

    /// Always false (an empty set is not constructed).
    pub fn is_empty(&self) -> bool {
        self.list.is_empty()
    }

    /// Texture `k` modulo the count.
    pub fn get(&self, k: usize) -> &PhotoTexture {
        &self.list[k % self.list.len()]
    }

    /// Names, in order.
    pub fn names(&self) -> Vec<&str> {
        self.list.iter().map(|t| t.name.as_str()).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_png(dir: &Path, name: &str, w: u32, h: u32, f: impl Fn(u32, u32) -> [u8; 3]) {
        let mut img = image::RgbImage::new(w, h);
        for (x, y, p) in img.enumerate_pixels_mut() {
            p.0 = f(x, y);
        }
        img.save(dir.join(name)).unwrap();
    }

    #[test]
    fn loads_a_directory_in_name_order_and_normalises() {
        let dir = tempfile::tempdir().unwrap();
        write_png(dir.path(), "b_stripes.png", 32, 16, |x, _| {
            if x % 8 < 4 {
                [200, 100, 50]
            } else {
                [100, 50, 25]
            }
        });
        write_png(dir.path(), "a_grey.png", 16, 16, |x, y| {
            let v = ((x + y) * 8) as u8;
            [v, v, v]
        });
        std::fs::write(dir.path().join("notes.txt"), "not an image").unwrap();
        let t = PhotoTextures::load_dir(dir.path()).unwrap();
        assert_eq!(t.names(), ["a_grey", "b_stripes"]);
        assert!(t.get(0).grey && !t.get(1).grey);
        // Mean 1 per channel after normalisation; texel centres sample exactly.
        let s = t.get(1);
        let c = s.sample(1.5, 3.5);
        assert!((c[0] - 200.0 / 150.0).abs() < 1e-5 && (c[2] - 50.0 / 37.5).abs() < 1e-5);
        let mean: f32 = (0..32)
            .map(|x| s.sample(x as f64 + 0.5, 0.5)[1])
            .sum::<f32>()
            / 32.0;
        assert!((mean - 1.0).abs() < 1e-4, "{mean}");
        // Mirrored repetition: no jump at the edge, symmetric about it.
        assert_eq!(s.sample(31.9, 2.0), s.sample(32.1, 2.0));
        assert_eq!(s.sample(-3.0, 2.0), s.sample(3.0, 2.0));
        assert!(s.sample(1e7, -1e7).iter().all(|v| v.is_finite()));
    }

    #[test]
    fn bad_directories_are_typed_errors() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(
            PhotoTextures::load_dir(dir.path()),
            Err(TextureError::Empty(_))
        ));
        assert!(matches!(
            PhotoTextures::load_dir(&dir.path().join("missing")),
            Err(TextureError::Io { .. })
        ));
        write_png(dir.path(), "tiny.png", 4, 4, |_, _| [9, 9, 9]);
        assert!(matches!(
            PhotoTextures::load_dir(dir.path()),
            Err(TextureError::Unusable { .. })
        ));
        std::fs::write(dir.path().join("tiny.png"), b"\x89PNG garbage").unwrap();
        assert!(matches!(
            PhotoTextures::load_dir(dir.path()),
            Err(TextureError::Image { .. })
        ));
    }
}
