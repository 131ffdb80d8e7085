//! Procedural ground seen by the camera: land-cover cells (grass, crops, forest, water, houses, soil, gravel,
//! snow, wetland) and roads with markings, textured from a small tiled value-noise table, draped on the terrain.
//!
//! The ground position under every pixel comes from exact rays (through the full distortion model) on an
//! 8-pixel grid, intersected with the terrain (converged to a micrometre) and interpolated in between as ray
//! direction and inverse range, which is exact for flat ground: every ground point is drawn within 0.022 px of
//! its projection below the top sixth of an oblique 4K frame (0.046 px above; at half resolution 0.045 and
//! 0.089 px), so the background moves like real ground and features tracked on it are tie points. Colours are shaded adaptively (exactly at
//! 4-pixel block corners, interpolated inside flat blocks, exactly per pixel elsewhere); see [`fill_background`].

use std::sync::{Arc, OnceLock};

use nalgebra::{UnitQuaternion, Vector2, Vector3};
use sagscope_protocol::camera::CameraModel;

use crate::render::raster::Canvas;
use crate::render::textures::PhotoTextures;
use crate::terrain::Terrain;

/// A land-cover class.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Cover {
    /// Meadow.
    Grass,
    /// Row crops.
    Crops,
    /// Tree canopy.
    Forest,
    /// Asphalt roads with markings (line features, not cells).
    Road,
    /// Open water.
    Water,
    /// Roofs and yards.
    Houses,
    /// Bare ploughed soil.
    Soil,
    /// Gravel / quarry.
    Gravel,
    /// Snow.
    Snow,
    /// Reeds and pools.
    Wetland,
}

impl Cover {
    /// Every cover, by name.
    pub const ALL: [(&'static str, Cover); 10] = [
        ("grass", Cover::Grass),
        ("crops", Cover::Crops),
        ("forest", Cover::Forest),
        ("road", Cover::Road),
        ("water", Cover::Water),
        ("houses", Cover::Houses),
        ("soil", Cover::Soil),
        ("gravel", Cover::Gravel),
        ("snow", Cover::Snow),
        ("wetland", Cover::Wetland),
    ];

    /// The cover of a name, if known.
    pub fn from_name(name: &str) -> Option<Cover> {
        Self::ALL.iter().find(|(n, _)| *n == name).map(|(_, c)| *c)
    }

    /// The name of a cover.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(_, c)| *c == self)
            .map(|(n, _)| *n)
            .unwrap_or("grass")
    }
}

const NOISE_N: usize = 256;

/// A smooth, tileable value-noise table in 0..1 (three octaves of bilinear lattice noise).
fn noise_table() -> &'static [f32] {
    static TABLE: OnceLock<Vec<f32>> = OnceLock::new();
    TABLE.get_or_init(|| {
        let mut t = vec![0f32; NOISE_N * NOISE_N];
        for (octave, (period, weight)) in [(32usize, 0.5f32), (8, 0.3), (2, 0.2)]
            .into_iter()
            .enumerate()
        {
            let cells = NOISE_N / period;
            let lattice: Vec<f32> = (0..cells * cells)
                .map(|i| (hash(i as u64 ^ ((octave as u64) << 40)) & 0xffff) as f32 / 65535.0)
                .collect();
            for y in 0..NOISE_N {
                for x in 0..NOISE_N {
                    let (fx, fy) = (x as f32 / period as f32, y as f32 / period as f32);
                    let (ix, iy) = (fx as usize, fy as usize);
                    let (tx, ty) = (fx - ix as f32, fy - iy as f32);
                    let (tx, ty) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
                    let g = |a: usize, b: usize| lattice[(b % cells) * cells + (a % cells)];
                    let v = g(ix, iy) * (1.0 - tx) * (1.0 - ty)
                        + g(ix + 1, iy) * tx * (1.0 - ty)
                        + g(ix, iy + 1) * (1.0 - tx) * ty
                        + g(ix + 1, iy + 1) * tx * ty;
                    t[y * NOISE_N + x] += v * weight;
                }
            }
        }
        t
    })
}

/// SplitMix64.
#[inline]
pub fn hash(mut x: u64) -> u64 {
    x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    x ^ (x >> 31)
}

/// `x.floor()` without the libm call (x86-64 without SSE4.1 has no rounding instruction); the same value for
/// every finite `x` in the i64 range.
#[inline]
fn fast_floor(x: f64) -> f64 {
    let i = x as i64;
    (i - i64::from(x < i as f64)) as f64
}

#[inline]
fn noise(e: f64, n: f64, scale: f64) -> f32 {
    let t = noise_table();
    let (x, y) = (e * scale, n * scale);
    let (fx, fy) = (fast_floor(x), fast_floor(y));
    let (tx, ty) = ((x - fx) as f32, (y - fy) as f32);
    let (ix, iy) = (
        fx as i64 as usize & (NOISE_N - 1),
        fy as i64 as usize & (NOISE_N - 1),
    );
    let (jx, jy) = ((ix + 1) & (NOISE_N - 1), (iy + 1) & (NOISE_N - 1));
    let a = t[iy * NOISE_N + ix];
    let b = t[iy * NOISE_N + jx];
    let c = t[jy * NOISE_N + ix];
    let d = t[jy * NOISE_N + jx];
    (a * (1.0 - tx) + b * tx) * (1.0 - ty) + (c * (1.0 - tx) + d * tx) * ty
}

/// A straight road: a point, a unit direction and a width.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Road {
    origin: Vector2<f64>,
    dir: Vector2<f64>,
    half_width_m: f64,
}

/// Colours the ground at world positions.
#[derive(Debug, Clone, PartialEq)]
pub struct GroundShader {
    covers: Vec<Cover>,
    roads: Vec<Road>,
    cell_m: f64,
    rot: (f64, f64),
    seed: u64,
    /// Global colour gain per channel (lighting / white balance).
    pub gain: [f32; 3],
    /// Photo textures used for a share of the land-cover cells (training data), if any.
    photos: Option<Arc<PhotoTextures>>,
    /// Share of the cells drawn with a photo texture, 0..1.
    photo_share: f64,
}

/// Earthy tints of greyscale photo textures (meadow, dry grass, soil, sand, rock, moss).
const PHOTO_TINTS: [[f32; 3]; 6] = [
    [0.3, 0.42, 0.16],
    [0.46, 0.44, 0.26],
    [0.42, 0.32, 0.2],
    [0.6, 0.55, 0.42],
    [0.5, 0.5, 0.48],
    [0.22, 0.3, 0.14],
];

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn scale(a: [f32; 3], s: f32) -> [f32; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

impl GroundShader {
    /// A shader for the given covers (cells cycle through the non-road ones; `road` adds roads crossing the
    /// area around `centre`), seeded.
    pub fn new(covers: &[Cover], centre: Vector2<f64>, seed: u64) -> Self {
        let mut cells: Vec<Cover> = covers
            .iter()
            .copied()
            .filter(|c| *c != Cover::Road)
            .collect();
        if cells.is_empty() {
            cells.push(Cover::Grass);
        }
        let mut roads = Vec::new();
        if covers.contains(&Cover::Road) {
            for k in 0..3u64 {
                let h = hash(seed ^ (0x0ad0 + k));
                let angle = (h & 0xffff) as f64 / 65535.0 * std::f64::consts::PI;
                let off = ((h >> 16) & 0xffff) as f64 / 65535.0 * 600.0 - 300.0;
                let dir = Vector2::new(angle.cos(), angle.sin());
                let normal = Vector2::new(-dir.y, dir.x);
                roads.push(Road {
                    origin: centre + normal * off,
                    dir,
                    half_width_m: 3.0 + ((h >> 32) & 0xff) as f64 / 255.0 * 2.0,
                });
            }
        }
        let a = (hash(seed ^ 0xce11) & 0xffff) as f64 / 65535.0 * std::f64::consts::FRAC_PI_2;
        Self {
            covers: cells,
            roads,
            cell_m: 30.0 + (hash(seed ^ 0x5123) & 0xff) as f64 / 255.0 * 40.0,
            rot: (a.cos(), a.sin()),
            seed,
            gain: [1.0; 3],
            photos: None,
            photo_share: 0.0,
        }
    }

    /// Draws a share (0..1) of the land-cover cells with photo textures, each cell with its own texture,
    /// scale (4–30 mm per texel), rotation, brightness and colour jitter, all from the cell hash (no other
    /// randomness is consumed). `None` turns photo cells off.
    pub fn set_photos(&mut self, photos: Option<Arc<PhotoTextures>>, share: f64) {
        self.photo_share = if photos.is_some() {
            share.clamp(0.0, 1.0)
        } else {
            0.0
        };
        self.photos = photos;
    }

    /// Colour of a photo-textured cell with hash `h` at (east, north).
    fn photo_cell(&self, photos: &PhotoTextures, h: u64, e: f64, n: f64) -> [f32; 3] {
        let k = hash(h ^ 0x9407);
        let tex = photos.get((k % 4093) as usize);
        let unit = |bits: u64| (bits & 0xffff) as f64 / 65535.0;
        // Metres per texel, log-uniform in 4..30 mm; rotation; offset inside the texture.
        let m_per_texel = (0.004f64.ln() + unit(k >> 12) * (0.03f64.ln() - 0.004f64.ln())).exp();
        let angle = unit(k >> 28) * std::f64::consts::TAU;
        let (c, s) = (angle.cos(), angle.sin());
        let (s_tx, t_tx) = (
            (e * c + n * s) / m_per_texel + unit(k >> 44) * tex.width as f64,
            (-e * s + n * c) / m_per_texel,
        );
        let texel = tex.sample(s_tx, t_tx);
        let k2 = hash(k);
        let brightness = 0.75 + unit(k2) as f32 * 0.5;
        let base = if tex.grey {
            PHOTO_TINTS[(k2 >> 16) as usize % PHOTO_TINTS.len()]
        } else {
            [0.4, 0.38, 0.32]
        };
        let jitter = |bits: u64| 0.88 + unit(bits) as f32 * 0.24;
        [
            texel[0] * base[0] * brightness * jitter(k2 >> 20),
            texel[1] * base[1] * brightness * jitter(k2 >> 36),
            texel[2] * base[2] * brightness * jitter(k2 >> 48),
        ]
    }

    /// Linear RGB (0..1) of the ground at (east, north).
    pub fn shade(&self, e: f64, n: f64) -> [f32; 3] {
        let p = Vector2::new(e, n);
        for r in &self.roads {
            let d = p - r.origin;
            let across = d.x * -r.dir.y + d.y * r.dir.x;
            if across.abs() < r.half_width_m + 0.6 {
                let along = d.dot(&r.dir);
                return self.road(across, along, r.half_width_m, e, n);
            }
        }
        let (c, s) = self.rot;
        let (u, v) = (e * c + n * s, -e * s + n * c);
        let (cu, cv) = (fast_floor(u / self.cell_m), fast_floor(v / self.cell_m));
        let h = hash(self.seed ^ ((cu as i64 as u64) << 32) ^ (cv as i64 as u64 & 0xffff_ffff));
        let cover = self.covers[(h % self.covers.len() as u64) as usize];
        let (lu, lv) = (u - cu * self.cell_m, v - cv * self.cell_m);
        let tint = 0.9 + ((h >> 20) & 0xff) as f32 / 255.0 * 0.2;
        let out = match &self.photos {
            Some(photos) if ((h >> 48) & 0xffff) as f64 / 65536.0 < self.photo_share => {
                self.photo_cell(photos, h, e, n)
            }
            _ => self.cell(cover, e, n, lu, lv, h),
        };
        let g = self.gain;
        [
            out[0] * tint * g[0],
            out[1] * tint * g[1],
            out[2] * tint * g[2],
        ]
    }

    fn road(&self, across: f64, along: f64, half: f64, e: f64, n: f64) -> [f32; 3] {
        let fine = noise(e, n, 30.0);
        let g = self.gain;
        let asphalt = if across.abs() > half {
            [0.42, 0.40, 0.35] // shoulder
        } else {
            let centre_dash = across.abs() < 0.075 && along.rem_euclid(9.0) < 3.0;
            let edge = (across.abs() - (half - 0.3)).abs() < 0.075;
            if centre_dash || edge {
                [0.85, 0.85, 0.82]
            } else {
                [0.22, 0.22, 0.23]
            }
        };
        let k = 0.85 + 0.3 * fine;
        [
            asphalt[0] * k * g[0],
            asphalt[1] * k * g[1],
            asphalt[2] * k * g[2],
        ]
    }

    fn cell(&self, cover: Cover, e: f64, n: f64, lu: f64, lv: f64, h: u64) -> [f32; 3] {
        let fine = noise(e, n, 20.0);
        match cover {
            Cover::Grass => {
                let coarse = noise(e, n, 0.4);
                let base = mix([0.22, 0.36, 0.12], [0.42, 0.46, 0.2], coarse);
                scale(base, 0.75 + 0.5 * fine)
            }
            Cover::Crops => {
                let period = 0.6 + ((h >> 8) & 0xf) as f64 * 0.05;
                let phase = if (h >> 13) & 1 == 0 { lu } else { lv };
                let row = ((phase / period).fract() - 0.5).abs() as f32 * 2.0;
                let plant = [0.3, 0.46, 0.14];
                let soil = [0.42, 0.33, 0.22];
                scale(
                    mix(plant, soil, (row * 1.6 - 0.4).clamp(0.0, 1.0)),
                    0.8 + 0.4 * fine,
                )
            }
            Cover::Forest => {
                let crowns = noise(e, n, 0.35);
                let depth = (crowns * 2.2 - 0.6).clamp(0.0, 1.0);
                scale(
                    mix([0.03, 0.07, 0.03], [0.14, 0.28, 0.1], depth),
                    0.7 + 0.6 * fine,
                )
            }
            Cover::Water => {
                let ripple = noise(e, n, 3.0);
                let sky = noise(e, n, 0.05);
                mix(
                    [0.06, 0.14, 0.2],
                    [0.3, 0.38, 0.45],
                    0.3 * ripple + 0.3 * sky,
                )
            }
            Cover::Houses => {
                let cm = self.cell_m;
                let (w, d) = (cm * 0.35, cm * 0.25);
                let (cx, cy) = (cm * 0.5, cm * 0.5);
                let (du, dv) = (lu - cx, lv - cy);
                if du.abs() < w / 2.0 && dv.abs() < d / 2.0 {
                    let roofs = [
                        [0.55, 0.2, 0.15],
                        [0.35, 0.35, 0.38],
                        [0.2, 0.25, 0.4],
                        [0.6, 0.55, 0.5],
                    ];
                    let roof = roofs[((h >> 40) % 4) as usize];
                    // Ridge line and the two slopes lit differently.
                    let k = if dv.abs() < 0.1 {
                        1.25
                    } else if dv > 0.0 {
                        1.0
                    } else {
                        0.7
                    };
                    scale(roof, k * (0.9 + 0.2 * fine))
                } else if du.abs() < w / 2.0 + 2.0 && dv.abs() < d / 2.0 + 2.0 {
                    scale([0.55, 0.53, 0.5], 0.85 + 0.3 * fine) // paving
                } else {
                    scale([0.25, 0.38, 0.14], 0.75 + 0.5 * fine)
                }
            }
            Cover::Soil => {
                let clods = noise(e, n, 4.0);
                scale([0.4, 0.29, 0.18], 0.7 + 0.3 * clods + 0.3 * fine)
            }
            Cover::Gravel => {
                let grit = noise(e, n, 60.0);
                scale([0.55, 0.52, 0.47], 0.6 + 0.5 * grit + 0.2 * fine)
            }
            Cover::Snow => {
                let drift = noise(e, n, 0.3);
                scale([0.86, 0.89, 0.95], 0.85 + 0.12 * drift + 0.05 * fine)
            }
            Cover::Wetland => {
                let pools = noise(e, n, 0.25);
                if pools > 0.55 {
                    mix([0.08, 0.14, 0.16], [0.25, 0.3, 0.32], fine * 0.5)
                } else {
                    let reeds = noise(e * 0.2, n * 4.0, 10.0);
                    scale([0.4, 0.42, 0.2], 0.6 + 0.5 * reeds)
                }
            }
            Cover::Road => [0.25, 0.25, 0.25],
        }
    }
}

/// The ray through a full-frame pixel where it meets the ground: `centre + dir / inv_t`, with `dir` the world
/// direction of the camera-frame ray `(x, y, 1)` (linear in the ideal pixel) and `inv_t` the inverse of the ray
/// parameter. Interpolating `dir` and `inv_t` bilinearly between nodes is exact for a pinhole camera over
/// flat ground (the image-to-ground map is then a homography), which interpolating the ground points is not.
#[derive(Debug, Clone, Copy)]
struct GroundRay {
    dir: Vector3<f64>,
    inv_t: f64,
}

/// Ground heights within this of the ray's height count as a hit, metres.
const HIT_TOLERANCE_M: f64 = 1e-6;

/// Where the ray through a full-frame pixel meets the ground, or `None` (sky, or a ray that finds no ground
/// within 5 km).
///
/// The secant method on `g(t) = centre.z + dir.z·t − terrain(centre + dir·t)` from the ground height under the
/// camera, converged to [`HIT_TOLERANCE_M`]: one terrain height a step, about five a ray. (A fixed-point
/// iteration of four steps, used before session 24, left metres of error at grazing rays, i.e. pixels near the
/// top of an oblique view, and so texture that slid as the camera moved.)
fn ground_hit(
    camera: &CameraModel,
    world_from_camera: &UnitQuaternion<f64>,
    centre: &Vector3<f64>,
    terrain: &Terrain,
    u: f64,
    v: f64,
) -> Option<GroundRay> {
    let ideal = camera.undistort(Vector2::new(u, v))?;
    let ray = Vector3::new(
        (ideal.x - camera.x0_px) / camera.f_px,
        (ideal.y - camera.y0_px) / camera.f_px,
        1.0,
    );
    let d = world_from_camera * ray;
    if d.z > -0.01 * d.norm() {
        return None;
    }
    let max_t = 5000.0 / d.norm();
    // (t, ground height there, g(t)) of the last two steps.
    let at = |t: f64| {
        let p = centre + d * t;
        let h = terrain.height_m(p.x, p.y);
        (t, h, p.z - h)
    };
    let mut prev = at((terrain.height_m(centre.x, centre.y) - centre.z) / d.z);
    let mut next_t = (prev.1 - centre.z) / d.z;
    for _ in 0..50 {
        if !(next_t > 0.0 && next_t < max_t) {
            return None;
        }
        let cur = at(next_t);
        if cur.2.abs() < HIT_TOLERANCE_M {
            return Some(GroundRay {
                dir: d,
                inv_t: 1.0 / cur.0,
            });
        }
        let slope = (cur.2 - prev.2) / (cur.0 - prev.0);
        next_t = if slope < -1e-9 && slope.is_finite() {
            cur.0 - cur.2 / slope
        } else {
            // Not descending onto the ground here: a fixed-point step.
            (cur.1 - centre.z) / d.z
        };
        prev = cur;
    }
    None
}

/// Side of the ray-node grid, pixels (exact rays through the distortion model, bilinear in between).
const NODE_STEP: usize = 8;
/// Side of an adaptive shading block, pixels.
pub const BLOCK_PX: usize = 4;
/// A block whose four corner colours differ by less than this (any channel, 0..1) is bilinearly interpolated
/// from them; otherwise (edges, fine texture, the horizon) every pixel of it is shaded exactly.
pub const FLAT_TOLERANCE: f32 = 0.02;

/// Floor of `a / b` for a positive `b`.
fn floor_div(a: i64, b: i64) -> i64 {
    a.div_euclid(b)
}

/// The exact ground rays of a canvas on the node grid (aligned to full-frame multiples of [`NODE_STEP`], so a
/// tile sees the same nodes as the frame it is cut from).
struct RayGrid {
    /// Full-frame pixel of node (0, 0).
    u0: i64,
    v0: i64,
    cols: usize,
    centre: Vector3<f64>,
    nodes: Vec<Option<GroundRay>>,
}

impl RayGrid {
    fn new(
        canvas: &Canvas,
        camera: &CameraModel,
        world_from_camera: &UnitQuaternion<f64>,
        centre: &Vector3<f64>,
        terrain: &Terrain,
        margin_px: usize,
    ) -> Self {
        let step = NODE_STEP as i64;
        let u0 = floor_div(i64::from(canvas.x0), step) * step;
        let v0 = floor_div(i64::from(canvas.y0), step) * step;
        let span = |origin: i64, start: i32, len: usize| {
            ((i64::from(start) + (len + margin_px) as i64 - origin) / step) as usize + 2
        };
        let cols = span(u0, canvas.x0, canvas.width);
        let rows = span(v0, canvas.y0, canvas.height);
        let nodes = (0..rows)
            .flat_map(|j| (0..cols).map(move |i| (i, j)))
            .map(|(i, j)| {
                let u = (u0 + i as i64 * step) as f64;
                let v = (v0 + j as i64 * step) as f64;
                ground_hit(camera, world_from_camera, centre, terrain, u, v)
            })
            .collect();
        Self {
            u0,
            v0,
            cols,
            centre: *centre,
            nodes,
        }
    }

    /// Ground (east, north, range) under full-frame pixel (u, v), or `None` where a neighbouring ray misses.
    #[inline]
    fn at(&self, u: i64, v: i64) -> Option<(f64, f64, f64)> {
        let step = NODE_STEP as i64;
        let (du, dv) = (u - self.u0, v - self.v0);
        let (i, j) = ((du / step) as usize, (dv / step) as usize);
        let tx = (du % step) as f64 / NODE_STEP as f64;
        let ty = (dv % step) as f64 / NODE_STEP as f64;
        let k = j * self.cols + i;
        let (a, b, c, d) = (
            self.nodes.get(k).copied().flatten()?,
            self.nodes.get(k + 1).copied().flatten()?,
            self.nodes.get(k + self.cols).copied().flatten()?,
            self.nodes.get(k + self.cols + 1).copied().flatten()?,
        );
        let w = [
            (1.0 - tx) * (1.0 - ty),
            tx * (1.0 - ty),
            (1.0 - tx) * ty,
            tx * ty,
        ];
        let dir = a.dir * w[0] + b.dir * w[1] + c.dir * w[2] + d.dir * w[3];
        let inv_t = a.inv_t * w[0] + b.inv_t * w[1] + c.inv_t * w[2] + d.inv_t * w[3];
        let p = self.centre + dir / inv_t;
        Some((p.x, p.y, dir.norm() / inv_t))
    }
}

const HAZE: [f32; 3] = [0.7, 0.75, 0.82];
const SKY_TOP: [f32; 3] = [0.45, 0.6, 0.85];

/// Hazed ground colour under a full-frame pixel, `None` for sky.
#[inline]
fn ground_colour(grid: &RayGrid, shader: &GroundShader, u: i64, v: i64) -> Option<[f32; 3]> {
    let (e, n, r) = grid.at(u, v)?;
    let g = shader.shade(e, n);
    let fog = (1.0 - (-r / 4000.0).exp()) as f32;
    Some(mix(g, HAZE, fog))
}

#[inline]
fn sky_colour(camera: &CameraModel, v: i64) -> [f32; 3] {
    let t = v as f32 / camera.height_px as f32;
    mix(SKY_TOP, HAZE, t.clamp(0.0, 1.0))
}

#[inline]
fn put(rgb: &mut [u8], o: usize, c: [f32; 3]) {
    rgb[o] = (c[0].clamp(0.0, 1.0) * 255.0) as u8;
    rgb[o + 1] = (c[1].clamp(0.0, 1.0) * 255.0) as u8;
    rgb[o + 2] = (c[2].clamp(0.0, 1.0) * 255.0) as u8;
}

/// Fills the canvas with the ground (or sky) seen from the camera.
///
/// Adaptive: colours are shaded exactly at the corners of [`BLOCK_PX`]-pixel blocks (aligned to the full frame);
/// a block whose corners are all ground and agree within [`FLAT_TOLERANCE`] is filled by bilinear interpolation
/// of them, any other block (land-cover and road edges, fine texture, the horizon) is split in four (and
/// interpolated where a quarter is flat), down to 2×2 blocks whose pixels are shaded exactly like
/// [`fill_background_reference`]. Deterministic, and a tile gets the same background as the same
/// pixels of the full frame.
pub fn fill_background(
    canvas: &mut Canvas,
    camera: &CameraModel,
    world_from_camera: &UnitQuaternion<f64>,
    centre: &Vector3<f64>,
    terrain: &Terrain,
    shader: &GroundShader,
) {
    if canvas.width == 0 || canvas.height == 0 {
        return;
    }
    let grid = RayGrid::new(canvas, camera, world_from_camera, centre, terrain, BLOCK_PX);
    let b = BLOCK_PX as i64;
    let (x0, y0) = (i64::from(canvas.x0), i64::from(canvas.y0));
    let (x1, y1) = (x0 + canvas.width as i64, y0 + canvas.height as i64);
    // Block corners at full-frame multiples of the block size covering the canvas.
    let (bu0, bv0) = (floor_div(x0, b) * b, floor_div(y0, b) * b);
    let corners = ((x1 - bu0 + b - 1) / b) as usize + 1;
    let corner_row = |v: i64, out: &mut Vec<Option<[f32; 3]>>| {
        out.clear();
        out.extend((0..corners).map(|k| ground_colour(&grid, shader, bu0 + k as i64 * b, v)));
    };
    let (mut top, mut bottom) = (Vec::with_capacity(corners), Vec::with_capacity(corners));
    corner_row(bv0, &mut top);
    let fill = BlockFill {
        grid: &grid,
        shader,
        camera,
        x0,
        y0,
        x1,
        y1,
        width: canvas.width,
    };
    let mut cv = bv0;
    while cv < y1 {
        corner_row(cv + b, &mut bottom);
        for k in 0..corners - 1 {
            let cu = bu0 + k as i64 * b;
            let c = [top[k], top[k + 1], bottom[k], bottom[k + 1]];
            fill.block(&mut canvas.rgb, cu, cv, b, c);
        }
        std::mem::swap(&mut top, &mut bottom);
        cv += b;
    }
}

/// The corner colours of a block if they are all ground and agree within [`FLAT_TOLERANCE`].
#[inline]
fn flat_corners(c: [Option<[f32; 3]>; 4]) -> Option<[[f32; 3]; 4]> {
    let [Some(a), Some(b), Some(d), Some(e)] = c else {
        return None;
    };
    let (mut lo, mut hi) = (a, a);
    for q in [b, d, e] {
        for ch in 0..3 {
            lo[ch] = lo[ch].min(q[ch]);
            hi[ch] = hi[ch].max(q[ch]);
        }
    }
    (0..3)
        .all(|ch| hi[ch] - lo[ch] < FLAT_TOLERANCE)
        .then_some([a, b, d, e])
}

/// One adaptive background fill: a quadtree over each block.
struct BlockFill<'a> {
    grid: &'a RayGrid,
    shader: &'a GroundShader,
    camera: &'a CameraModel,
    x0: i64,
    y0: i64,
    x1: i64,
    y1: i64,
    width: usize,
}

impl BlockFill<'_> {
    /// Fills the `s`-pixel block at full-frame (cu, cv) whose corner colours (top left, top right, bottom left,
    /// bottom right; `None` = sky) are `c`: interpolated when flat, else split in four down to 2×2 blocks,
    /// whose pixels get their exact colour.
    fn block(&self, rgb: &mut [u8], cu: i64, cv: i64, s: i64, c: [Option<[f32; 3]>; 4]) {
        let (xa, xb) = (cu.max(self.x0), (cu + s).min(self.x1));
        let (ya, yb) = (cv.max(self.y0), (cv + s).min(self.y1));
        if xa >= xb || ya >= yb {
            return;
        }
        let at =
            |u: i64, v: i64| 3 * ((v - self.y0) as usize * self.width + (u - self.x0) as usize);
        let flat = flat_corners(c);
        if s <= 2 && flat.is_none() {
            // Exact pixels (the top-left one is the known corner).
            for v in ya..yb {
                for u in xa..xb {
                    let colour = if (u, v) == (cu, cv) {
                        c[0]
                    } else {
                        ground_colour(self.grid, self.shader, u, v)
                    };
                    put(
                        rgb,
                        at(u, v),
                        colour.unwrap_or_else(|| sky_colour(self.camera, v)),
                    );
                }
            }
            return;
        }
        if let Some([a, b, d, e]) = flat {
            let inv = 1.0 / s as f32;
            for v in ya..yb {
                let ty = (v - cv) as f32 * inv;
                let (l, r) = (mix(a, d, ty), mix(b, e, ty));
                for u in xa..xb {
                    put(rgb, at(u, v), mix(l, r, (u - cu) as f32 * inv));
                }
            }
            return;
        }
        let h = s / 2;
        let g = |du: i64, dv: i64| ground_colour(self.grid, self.shader, cu + du, cv + dv);
        let (top, left, mid, right, bottom) = (g(h, 0), g(0, h), g(h, h), g(s, h), g(h, s));
        self.block(rgb, cu, cv, h, [c[0], top, left, mid]);
        self.block(rgb, cu + h, cv, h, [top, c[1], mid, right]);
        self.block(rgb, cu, cv + h, h, [left, mid, c[2], bottom]);
        self.block(rgb, cu + h, cv + h, h, [mid, right, bottom, c[3]]);
    }
}

/// The reference background fill: every pixel shaded on its own (the path before the adaptive fill). Kept as
/// the oracle of [`fill_background`]'s tests and as the baseline of the renderer benchmark.
#[doc(hidden)]
pub fn fill_background_reference(
    canvas: &mut Canvas,
    camera: &CameraModel,
    world_from_camera: &UnitQuaternion<f64>,
    centre: &Vector3<f64>,
    terrain: &Terrain,
    shader: &GroundShader,
) {
    let grid = RayGrid::new(canvas, camera, world_from_camera, centre, terrain, 0);
    for y in 0..canvas.height {
        let row = y * canvas.width;
        let v = i64::from(canvas.y0) + y as i64;
        for x in 0..canvas.width {
            let u = i64::from(canvas.x0) + x as i64;
            let rgb = ground_colour(&grid, shader, u, v).unwrap_or_else(|| sky_colour(camera, v));
            put(&mut canvas.rgb, 3 * (row + x), rgb);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip_and_shading_is_deterministic() {
        for (n, c) in Cover::ALL {
            assert_eq!(Cover::from_name(n), Some(c));
            assert_eq!(c.name(), n);
        }
        assert_eq!(Cover::from_name("lava"), None);
        let all: Vec<Cover> = Cover::ALL.iter().map(|(_, c)| *c).collect();
        let a = GroundShader::new(&all, Vector2::zeros(), 3);
        let b = GroundShader::new(&all, Vector2::zeros(), 3);
        let mut distinct = std::collections::BTreeSet::new();
        for k in 0..2000 {
            let (e, n) = (k as f64 * 1.37, k as f64 * -0.71);
            let ca = a.shade(e, n);
            assert_eq!(ca, b.shade(e, n));
            assert!(ca.iter().all(|v| v.is_finite() && *v >= 0.0));
            distinct.insert((ca[0] * 20.0) as i32 * 1000 + (ca[1] * 20.0) as i32);
        }
        assert!(distinct.len() > 20, "varied ground: {}", distinct.len());
    }

    /// Every pixel's ground, where the renderer draws it, projected back through the camera: the texture of a
    /// ground point must sit at that point's projection, or ground features slide as the camera moves and a
    /// feature tracker sees a drift no pose explains (session 24: the old fixed-point hit left 1.1 px on
    /// average and up to 21 px in the top sixth of a paper-survey frame, 0.04–0.09 px below it).
    #[test]
    fn the_ground_is_drawn_where_the_camera_projects_it() {
        // The full-resolution camera and the half-resolution one of the test surveys.
        for (scale, far_limit, near_limit) in [(1.0, 0.08, 0.04), (0.5, 0.15, 0.08)] {
            let cam = crate::scenario::CameraSpec {
                scale,
                ..Default::default()
            }
            .camera_model()
            .unwrap();
            ground_drawn_within(&cam, far_limit, near_limit);
        }
    }

    /// Every ground point drawn within `far_limit` px of its projection in the top sixth of the frame (ranges
    /// over 150 m) and within `near_limit` px below, with a mean under 0.01 px.
    fn ground_drawn_within(cam: &CameraModel, far_limit: f64, near_limit: f64) {
        let axis = vec![
            (Vector2::new(-2000.0, -1000.0), 76.0),
            (Vector2::new(2000.0, 1100.0), 88.0),
        ];
        // The paper scenario's relief: 12 m peak to peak, 350 m wavelength.
        let terrain = Terrain::new(axis, 12.0, 350.0, 2023);
        let heading = 62f64.to_radians();
        let ahead = Vector3::new(heading.sin(), heading.cos(), 0.0);
        let centre = Vector3::new(3.0, -2.0, terrain.height_m(3.0, -2.0) + 45.0);
        // 35° below the horizon, as the survey's gimbal.
        let target =
            centre + ahead * 35f64.to_radians().cos() - Vector3::z() * 35f64.to_radians().sin();
        let pose = crate::render::CameraPose::look_at(centre, target).unwrap();
        let canvas = Canvas::new(0, 0, cam.width_px as usize, cam.height_px as usize);
        let grid = RayGrid::new(&canvas, cam, &pose.world_from_camera, &centre, &terrain, 0);
        let back = |e: f64, n: f64| {
            cam.project(&pose.to_camera(&terrain.ground_point(e, n)))
                .unwrap()
        };
        let top = cam.height_px as i64 / 6;
        let (mut exact_max, mut far_max, mut near_max) = (0.0f64, 0.0f64, 0.0f64);
        let (mut near_sum, mut near_n) = (Vector2::zeros(), 0usize);
        let step = (5.0 * f64::from(cam.width_px) / 3840.0).ceil() as usize;
        for v in (0..cam.height_px as i64).step_by(step) {
            for u in (0..cam.width_px as i64).step_by(step) {
                let px = Vector2::new(u as f64, v as f64);
                let Some(hit) =
                    ground_hit(cam, &pose.world_from_camera, &centre, &terrain, px.x, px.y)
                else {
                    continue;
                };
                let p = centre + hit.dir / hit.inv_t;
                exact_max = exact_max.max((back(p.x, p.y) - px).norm());
                let (e, n, _) = grid.at(u, v).unwrap();
                let r = back(e, n) - px;
                if v < top {
                    far_max = far_max.max(r.norm());
                } else {
                    near_max = near_max.max(r.norm());
                    near_sum += r;
                    near_n += 1;
                }
            }
        }
        let near_mean = near_sum / near_n as f64;
        eprintln!(
            "{} px wide: exact hits {exact_max:.2e} px; interpolated: top sixth max {far_max:.3} px, below max \
             {near_max:.3} px, mean ({:.4}, {:.4}) px over {near_n}",
            cam.width_px, near_mean.x, near_mean.y
        );
        assert!(exact_max < 1e-3, "exact hits miss by {exact_max} px");
        // Measured with 8-px nodes: 3840 px wide 0.046 px in the top sixth, 0.022 px below; 1920 px wide
        // 0.089 / 0.045 px. With the 16-px nodes before: 0.188 / 0.090 px at 3840, 0.371 / 0.176 px at 1920.
        assert!(
            far_max < far_limit && near_max < near_limit,
            "{far_max} / {near_max} px"
        );
        assert!(near_mean.norm() < 0.01, "{near_mean:?}");
    }
}
