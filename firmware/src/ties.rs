//! Tie points: ground features tracked from keyframe to keyframe, sent to the ground as points of its bundle
//! adjustment ([`sagscope_protocol::packets::TiePoints`]). Seen from several keyframes a few metres apart,
//! a ground point ties their attitudes to their RTK camera centres, which holds the tilt a slowly varying IMU
//! bias leaves in every keyframe (docs/accuracy.md, sessions 22–24).
//!
//! The tracker works on a grey image of at most [`TRACKING_WIDTH_PX`] columns (a 4K frame averaged 2×2) and its
//! 2×2 average. New features are Shi–Tomasi corners, spread one per grid cell (with `TieConfig::min_isotropy`,
//! only where the patch constrains the match both ways: along an edge the match slides). A feature is matched
//! against its *first* keyframe's patch, never frame to frame (no drift), through the warp the ground plane
//! predicts from the two reported poses (`ground_below_m` under the camera): for each track, the mapping of the
//! template's centre and its local Jacobian are computed exactly through the camera model, and a translation-only
//! inverse-compositional Lucas–Kanade on zero-mean patches, coarse to fine, finds the offset the plane's error
//! and the pose errors leave. A plain frame-to-frame tracker drifts by 0.1 px a keyframe in the common direction
//! of the features' motion, which the adjustment takes for attitude; this one measured 0.12 px median error
//! against the true poses on rendered paper-survey keyframes (session 24).

use nalgebra::{Matrix2, UnitQuaternion, Vector2, Vector3};
use sagscope_protocol::camera::CameraModel;

use crate::frame::RgbFrame;

/// The tracking image is the frame averaged over `s × s` pixels, the smallest `s` that gives at most this
/// many columns.
pub const TRACKING_WIDTH_PX: u32 = 1920;

/// Settings of the tie-point tracker (`[ties]` of the onboard config).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TieConfig {
    /// Live tracks kept; new corners top them up every keyframe. 0 turns the tracker off.
    pub max_tracks: usize,
    /// Keyframes a track is followed over (its first included), at most.
    pub max_keyframes: usize,
    /// Side of the matched patch, tracking pixels (odd).
    pub window_px: usize,
    /// How far the keyframe's common image shift is searched, tracking pixels (0: not searched). A reported
    /// attitude error moves every feature of a keyframe alike (0.5° is 12 px at 1334 px focal length), further
    /// than Lucas–Kanade reaches from the prediction on its own.
    pub search_px: usize,
    /// The ground plane the warp is predicted with: this far below the camera, metres.
    pub ground_below_m: f64,
    /// Least distance between features, tracking pixels.
    pub min_spacing_px: f64,
    /// A corner is kept when its Shi–Tomasi score is at least this share of the frame's best one.
    pub corner_quality: f32,
    /// A match is kept when the RMS of its zero-mean patch difference is at most this, grey levels (0–255).
    pub max_residual: f32,
    /// A track starts only where its patch constrains the match in every direction, at both levels: the
    /// smaller eigenvalue of the patch's gradient structure tensor at least this share of the larger (0: any
    /// corner, the default). Along an edge or a row of stripes Lucas–Kanade stays where the plane's
    /// prediction puts it, so the track slides with the prediction's error. Session 27, rendered paper frames
    /// with the true poses (`examples/ties_on_frames.rs`, 40 tracks): 66 of 96 tracks within 1 px of their
    /// triangulation all along at 0, 325 of 463 at 0.3 (RMS 0.13 → 0.12 px). Off by default: flown at 0.3 the
    /// onboard keeps 24–35 tie observations a keyframe instead of 42 (13 on harsh seed 2's span 3), and the
    /// surveys came out mixed (harsh seeds 1 / 4 1.05 → 0.14 %, 0.56 → 0.44 %; harsh seed 2 0.61 → 1.54 %,
    /// paper seed 4 0.78 → 0.87 %; `docs/accuracy.md`, session 27).
    pub min_isotropy: f64,
}

impl Default for TieConfig {
    fn default() -> Self {
        Self {
            max_tracks: 40,
            max_keyframes: 8,
            window_px: 21,
            search_px: 48,
            ground_below_m: 45.0,
            min_spacing_px: 15.0,
            corner_quality: 0.005,
            max_residual: 12.0,
            min_isotropy: 0.0,
        }
    }
}

/// One tie-point observation: the track and where it is in the keyframe, full-frame observed pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TieObservation {
    pub track: u16,
    pub pixel: Vector2<f64>,
}

/// A grey image, row-major, 0–255 as f32.
#[derive(Debug, Clone, PartialEq)]
pub struct Gray {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Gray {
    /// The frame averaged over `s × s` blocks (the last partial row and column left out).
    pub fn from_rgb(frame: &RgbFrame, s: usize) -> Self {
        let (w, h) = (frame.width_px as usize / s, frame.height_px as usize / s);
        let fw = frame.width_px as usize;
        let mut data = vec![0.0f32; w * h];
        let norm = 1.0 / (4 * s * s) as f32;
        for y in 0..h {
            for dy in 0..s {
                let row = &frame.data[3 * (y * s + dy) * fw..];
                for (x, out) in data[y * w..(y + 1) * w].iter_mut().enumerate() {
                    let mut acc = 0u32;
                    for dx in 0..s {
                        let o = 3 * (x * s + dx);
                        acc +=
                            u32::from(row[o]) + 2 * u32::from(row[o + 1]) + u32::from(row[o + 2]);
                    }
                    *out += acc as f32 * norm;
                }
            }
        }
        Self {
            width: w,
            height: h,
            data,
        }
    }

    /// The 2 × 2 average.
    pub fn half(&self) -> Self {
        let (w, h) = (self.width / 2, self.height / 2);
        let mut data = Vec::with_capacity(w * h);
        for y in 0..h {
            let (a, b) = (
                &self.data[2 * y * self.width..],
                &self.data[(2 * y + 1) * self.width..],
            );
            data.extend((0..w).map(|x| 0.25 * (a[2 * x] + a[2 * x + 1] + b[2 * x] + b[2 * x + 1])));
        }
        Self {
            width: w,
            height: h,
            data,
        }
    }

    /// Bilinear sample at (x, y) (pixel centres at integers); `None` outside.
    #[inline]
    pub fn sample(&self, x: f64, y: f64) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0) {
            return None;
        }
        let (x0, y0) = (x as usize, y as usize);
        if x0 + 1 >= self.width || y0 + 1 >= self.height {
            return None;
        }
        let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let i = y0 * self.width + x0;
        let (a, b, c, d) = (
            self.data[i],
            self.data[i + 1],
            self.data[i + self.width],
            self.data[i + self.width + 1],
        );
        Some((a + (b - a) * fx) * (1.0 - fy) + (c + (d - c) * fx) * fy)
    }
}

/// Shi–Tomasi scores (the smaller eigenvalue of the structure tensor over a 7 × 7 window of central-difference
/// gradients), one per pixel, 0 within 4 px of the border.
pub fn corner_scores(img: &Gray) -> Vec<f32> {
    let (w, h) = (img.width, img.height);
    let mut out = vec![0.0f32; w * h];
    if w < 12 || h < 12 {
        return out;
    }
    // Integral images of gx², gy², gx·gy (f64: sums over a whole frame).
    let stride = w + 1;
    let mut sxx = vec![0.0f64; stride * (h + 1)];
    let mut syy = sxx.clone();
    let mut sxy = sxx.clone();
    for y in 0..h {
        let (mut rxx, mut ryy, mut rxy) = (0.0f64, 0.0f64, 0.0f64);
        for x in 0..w {
            let (gx, gy) = if x > 0 && x + 1 < w && y > 0 && y + 1 < h {
                let i = y * w + x;
                (
                    0.5 * f64::from(img.data[i + 1] - img.data[i - 1]),
                    0.5 * f64::from(img.data[i + w] - img.data[i - w]),
                )
            } else {
                (0.0, 0.0)
            };
            rxx += gx * gx;
            ryy += gy * gy;
            rxy += gx * gy;
            let k = (y + 1) * stride + x + 1;
            sxx[k] = sxx[k - stride] + rxx;
            syy[k] = syy[k - stride] + ryy;
            sxy[k] = sxy[k - stride] + rxy;
        }
    }
    let r = 3;
    let boxed = |s: &[f64], x: usize, y: usize| {
        let (x0, y0, x1, y1) = (x - r, y - r, x + r + 1, y + r + 1);
        s[y1 * stride + x1] - s[y0 * stride + x1] - s[y1 * stride + x0] + s[y0 * stride + x0]
    };
    for y in 4..h - 4 {
        for x in 4..w - 4 {
            let (a, b, c) = (boxed(&sxx, x, y), boxed(&syy, x, y), boxed(&sxy, x, y));
            let half_trace = 0.5 * (a + b);
            let det = a * b - c * c;
            out[y * w + x] = (half_trace - (half_trace * half_trace - det).max(0.0).sqrt()) as f32;
        }
    }
    out
}

/// A keyframe's reported camera pose, as the tracker uses it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiePose {
    pub centre_m: Vector3<f64>,
    pub world_from_camera: UnitQuaternion<f64>,
}

/// One level of a track's template: zero-mean patch values, their gradients, and the inverse Hessian.
#[derive(Debug, Clone)]
struct Template {
    values: Vec<f32>,
    grad: Vec<[f32; 2]>,
    inv_h: Matrix2<f64>,
}

/// The plane's warp from a track's first keyframe to the current one around a point, to second order.
struct LocalWarp {
    /// Where the point is predicted, current tracking pixels.
    centre: Vector2<f64>,
    /// ∂ current / ∂ first-keyframe tracking pixels.
    jac: Matrix2<f64>,
    /// ∂²/∂x², ∂²/∂x∂y, ∂²/∂y²: current tracking pixels per first-keyframe tracking pixel squared.
    curv: [Vector2<f64>; 3],
}

#[derive(Debug, Clone)]
struct Track {
    id: u16,
    /// The feature in its first keyframe, tracking pixels.
    p0: Vector2<f64>,
    start: TiePose,
    plane_z: f64,
    /// Templates at tracking resolution and at half of it.
    levels: [Template; 2],
    /// Offset of the match from the plane's prediction, in first-keyframe tracking pixels.
    offset: Vector2<f64>,
    seen: usize,
    /// Where it was last seen (current keyframe's tracking pixels), for spacing new corners.
    last_px: Vector2<f64>,
}

/// Why [`TieTracker::step`] sent nothing for a keyframe.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TieSkip {
    /// The tracker is off (`max_tracks` = 0).
    Off,
    /// The frame is smaller than the camera model says.
    FrameSize,
}

/// A track's coarse search counts towards the keyframe's common shift when its best correlation is at least
/// this.
const MIN_SHIFT_CORRELATION: f32 = 0.7;

/// The common shift is used when at least this many tracks found it.
const MIN_SHIFT_VOTES: usize = 3;

/// Counts of one [`TieTracker::step`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TieStepStats {
    pub tracked: usize,
    pub lost: usize,
    pub started: usize,
}

/// The tie-point tracker of one camera.
#[derive(Debug, Clone)]
pub struct TieTracker {
    cfg: TieConfig,
    camera: CameraModel,
    scale: usize,
    tracks: Vec<Track>,
    next_id: u16,
}

impl TieTracker {
    pub fn new(cfg: TieConfig, camera: CameraModel) -> Self {
        let scale = camera.width_px.div_ceil(TRACKING_WIDTH_PX).max(1) as usize;
        Self {
            cfg: TieConfig {
                window_px: cfg.window_px | 1,
                ..cfg
            },
            camera,
            scale,
            tracks: Vec::new(),
            next_id: 0,
        }
    }

    /// Live tracks.
    pub fn live(&self) -> usize {
        self.tracks.len()
    }

    /// Forgets every track (a pose-less keyframe or a gap: nothing to predict the warp from).
    pub fn reset(&mut self) {
        self.tracks.clear();
    }

    fn to_full(&self, p: Vector2<f64>) -> Vector2<f64> {
        let s = self.scale as f64;
        p * s + Vector2::repeat(0.5 * (s - 1.0))
    }

    fn to_tracking(&self, p: Vector2<f64>) -> Vector2<f64> {
        let s = self.scale as f64;
        (p - Vector2::repeat(0.5 * (s - 1.0))) / s
    }

    /// Where the ground-plane point seen at `y` (first-keyframe tracking pixels) appears from `pose`.
    fn predict(&self, track: &Track, pose: &TiePose, y: Vector2<f64>) -> Option<Vector2<f64>> {
        let ray = self.camera.ray(self.to_full(y))?;
        let d = track.start.world_from_camera * ray;
        if d.z > -1e-3 {
            return None;
        }
        let x = track.start.centre_m + d * ((track.plane_z - track.start.centre_m.z) / d.z);
        let pc = pose
            .world_from_camera
            .inverse_transform_vector(&(x - pose.centre_m));
        Some(self.to_tracking(self.camera.project(&pc)?))
    }

    /// The keyframe's tie points: every live track matched in it, then new tracks started (their first
    /// observation included). `frame` must be the camera's full frame. `keep_out(full-frame pixel)` is true
    /// where the image is not ground (the segmenter's conductors and spacers): a wire crossing a ground edge
    /// makes a corner that slides along the wire, so no track starts there and a track that comes near one
    /// ends.
    pub fn step(
        &mut self,
        frame: &RgbFrame,
        pose: &TiePose,
        keep_out: &dyn Fn(Vector2<f64>) -> bool,
    ) -> Result<(Vec<TieObservation>, TieStepStats), TieSkip> {
        if self.cfg.max_tracks == 0 {
            return Err(TieSkip::Off);
        }
        if frame.width_px != self.camera.width_px || frame.height_px != self.camera.height_px {
            return Err(TieSkip::FrameSize);
        }
        let fine = Gray::from_rgb(frame, self.scale);
        let coarse = fine.half();
        let mut stats = TieStepStats::default();
        let mut out = Vec::new();
        let tracks = std::mem::take(&mut self.tracks);
        let shift = self
            .common_shift(&tracks, pose, &coarse)
            .unwrap_or_else(Vector2::zeros);
        for mut t in tracks {
            match self
                .match_track(&t, pose, [&fine, &coarse], shift)
                .filter(|(_, px)| !keep_out(self.to_full(*px)))
            {
                Some((offset, px)) => {
                    t.offset = offset;
                    t.seen += 1;
                    t.last_px = px;
                    out.push(TieObservation {
                        track: t.id,
                        pixel: self.to_full(px),
                    });
                    stats.tracked += 1;
                    if t.seen < self.cfg.max_keyframes {
                        self.tracks.push(t);
                    }
                }
                None => stats.lost += 1,
            }
        }
        for t in self.start_tracks(&fine, &coarse, pose, keep_out) {
            out.push(TieObservation {
                track: t.id,
                pixel: self.to_full(t.p0),
            });
            self.tracks.push(t);
            stats.started += 1;
        }
        Ok((out, stats))
    }

    /// The plane's warp from the track's first keyframe pixel `y` to the current keyframe (tracking pixels):
    /// the predicted point, the Jacobian and the second derivatives there (central differences of ±1 px).
    fn local_warp(&self, t: &Track, pose: &TiePose, y: Vector2<f64>) -> Option<LocalWarp> {
        let p = |d: Vector2<f64>| self.predict(t, pose, y + d);
        let (x1, y1) = (Vector2::x(), Vector2::y());
        let centre = p(Vector2::zeros())?;
        let (xp, xm, yp, ym) = (p(x1)?, p(-x1)?, p(y1)?, p(-y1)?);
        let (pp, pm, mp, mm) = (p(x1 + y1)?, p(x1 - y1)?, p(y1 - x1)?, p(-x1 - y1)?);
        let jac = Matrix2::from_columns(&[(xp - xm) * 0.5, (yp - ym) * 0.5]);
        let curv = [
            xp - centre * 2.0 + xm,
            (pp - pm - mp + mm) * 0.25,
            yp - centre * 2.0 + ym,
        ];
        Some(LocalWarp { centre, jac, curv })
    }

    /// The keyframe's common image shift from the tracks' predictions (current tracking pixels), or `None`
    /// when fewer than [`MIN_SHIFT_VOTES`] tracks find a clear match: every track's coarse template is
    /// searched over ±`search_px` around its prediction (zero-mean normalised correlation on every other
    /// pixel of the patch, whole coarse pixels), and the shifts are combined by their median per axis.
    fn common_shift(
        &self,
        tracks: &[Track],
        pose: &TiePose,
        coarse: &Gray,
    ) -> Option<Vector2<f64>> {
        let reach = (self.cfg.search_px / 2) as i64;
        if reach == 0 {
            return None;
        }
        let r = (self.cfg.window_px / 2) as i64;
        let side = 2 * (r + reach) + 1;
        // Every other pixel of the patch: (its index in the search buffer at shift 0, in the template).
        let w = 2 * r + 1;
        let cells: Vec<(usize, usize)> = (0..w)
            .step_by(2)
            .flat_map(|y| (0..w).step_by(2).map(move |x| (y, x)))
            .map(|(y, x)| ((y * side + x) as usize, (y * w + x) as usize))
            .collect();
        let mut votes: Vec<Vector2<f64>> = Vec::new();
        let mut buf = vec![0f32; (side * side) as usize];
        for t in tracks {
            let Some(LocalWarp { centre, jac, .. }) = self.local_warp(t, pose, t.p0 + t.offset)
            else {
                continue;
            };
            let c = (centre - Vector2::repeat(0.5)) / 2.0;
            let mut inside = true;
            for (i, b) in buf.iter_mut().enumerate() {
                let (dx, dy) = ((i as i64 % side) - r - reach, (i as i64 / side) - r - reach);
                let q = c + jac * Vector2::new(dx as f64, dy as f64);
                match coarse.sample(q.x, q.y) {
                    Some(v) => *b = v,
                    None => {
                        inside = false;
                        break;
                    }
                }
            }
            if !inside {
                continue;
            }
            let tmpl = &t.levels[1].values;
            let picks: Vec<(usize, f32)> = cells.iter().map(|&(b, k)| (b, tmpl[k])).collect();
            let n = picks.len() as f32;
            let st: f32 = picks.iter().map(|p| p.1).sum();
            let tt = picks.iter().map(|p| p.1 * p.1).sum::<f32>() - st * st / n;
            if tt <= 0.0 {
                continue;
            }
            let mut best = (f32::NEG_INFINITY, 0i64, 0i64);
            for sy in 0..=2 * reach {
                for sx in 0..=2 * reach {
                    let o = (sy * side + sx) as usize;
                    let (mut sv, mut svv, mut svt) = (0f32, 0f32, 0f32);
                    for &(k, t0) in &picks {
                        let v = buf[o + k];
                        sv += v;
                        svv += v * v;
                        svt += v * t0;
                    }
                    let vv = svv - sv * sv / n;
                    if vv > 0.0 {
                        let ncc = (svt - sv * st / n) / (vv * tt).sqrt();
                        if ncc > best.0 {
                            best = (ncc, sx - reach, sy - reach);
                        }
                    }
                }
            }
            if best.0 >= MIN_SHIFT_CORRELATION {
                // Coarse pixels of the first keyframe's patch, to current tracking pixels.
                votes.push(jac * Vector2::new(best.1 as f64, best.2 as f64) * 2.0);
            }
        }
        if votes.len() < MIN_SHIFT_VOTES {
            return None;
        }
        let axis = |a: usize| {
            let mut v: Vec<f64> = votes.iter().map(|d| d[a]).collect();
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        };
        Some(Vector2::new(axis(0), axis(1)))
    }

    /// Matches a track in the current keyframe, starting from its prediction moved by the keyframe's common
    /// `shift` (current tracking pixels): (new offset, tracking pixel) or `None` when lost.
    fn match_track(
        &self,
        t: &Track,
        pose: &TiePose,
        images: [&Gray; 2],
        shift: Vector2<f64>,
    ) -> Option<(Vector2<f64>, Vector2<f64>)> {
        let r = (self.cfg.window_px / 2) as i64;
        let jac0 = self.local_warp(t, pose, t.p0 + t.offset)?.jac;
        let start = t.offset + jac0.try_inverse()? * shift;
        let mut offset = start;
        let mut residual = f32::INFINITY;
        for level in [1usize, 0] {
            let k = (1u32 << level) as f64;
            let tmpl = &t.levels[level];
            let img = images[level];
            for _ in 0..20 {
                let y = t.p0 + offset;
                let LocalWarp { centre, jac, curv } = self.local_warp(t, pose, y)?;
                // The level's pixel of a tracking pixel p: (p − (k − 1)/2) / k.
                let c = (centre - Vector2::repeat(0.5 * (k - 1.0))) / k;
                // The warp to second order: the plane's homography bends the patch (its magnification
                // changes across it), which an affine warp leaves as a bias of a few hundredths of a pixel
                // that grows with the track's age.
                let curv = curv.map(|h| h * k);
                let mut vals = Vec::with_capacity(tmpl.values.len());
                for dy in -r..=r {
                    for dx in -r..=r {
                        let (fx, fy) = (dx as f64, dy as f64);
                        let q = c
                            + jac * Vector2::new(fx, fy)
                            + 0.5
                                * (curv[0] * (fx * fx)
                                    + curv[1] * (2.0 * fx * fy)
                                    + curv[2] * (fy * fy));
                        vals.push(img.sample(q.x, q.y)?);
                    }
                }
                let mean = vals.iter().sum::<f32>() / vals.len() as f32;
                let (mut b, mut sq) = (Vector2::zeros(), 0.0f32);
                for ((v, t0), g) in vals.iter().zip(&tmpl.values).zip(&tmpl.grad) {
                    let e = v - mean - t0;
                    sq += e * e;
                    b += Vector2::new(f64::from(g[0] * e), f64::from(g[1] * e));
                }
                residual = (sq / vals.len() as f32).sqrt();
                // The step in level pixels, back to tracking pixels of the first keyframe.
                let step = tmpl.inv_h * b * k;
                offset -= step;
                if !offset.iter().all(|v| v.is_finite()) || (offset - start).norm() > 40.0 {
                    return None;
                }
                if step.norm() < 0.01 * k {
                    break;
                }
            }
        }
        if residual > self.cfg.max_residual {
            return None;
        }
        Some((offset, self.predict(t, pose, t.p0 + offset)?))
    }

    /// A track's template at one level around `p0` (tracking pixels); `None` where it leaves the image or has
    /// no texture.
    fn template(&self, img: &Gray, p0: Vector2<f64>, level: usize) -> Option<Template> {
        let k = (1u32 << level) as f64;
        let c = (p0 - Vector2::repeat(0.5 * (k - 1.0))) / k;
        let r = (self.cfg.window_px / 2) as i64;
        let mut values = Vec::new();
        let mut grad = Vec::new();
        let mut h = Matrix2::zeros();
        for dy in -r..=r {
            for dx in -r..=r {
                let (x, y) = (c.x + dx as f64, c.y + dy as f64);
                values.push(img.sample(x, y)?);
                let gx = 0.5 * (img.sample(x + 1.0, y)? - img.sample(x - 1.0, y)?);
                let gy = 0.5 * (img.sample(x, y + 1.0)? - img.sample(x, y - 1.0)?);
                grad.push([gx, gy]);
                let g = Vector2::new(f64::from(gx), f64::from(gy));
                h += g * g.transpose();
            }
        }
        if isotropy(&h) < self.cfg.min_isotropy {
            return None;
        }
        let mean = values.iter().sum::<f32>() / values.len() as f32;
        values.iter_mut().for_each(|v| *v -= mean);
        Some(Template {
            values,
            grad,
            inv_h: h.try_inverse()?,
        })
    }

    /// New tracks at the best corners (one per cell of a grid of `4 × min_spacing` px), away from live tracks.
    fn start_tracks(
        &mut self,
        fine: &Gray,
        coarse: &Gray,
        pose: &TiePose,
        keep_out: &dyn Fn(Vector2<f64>) -> bool,
    ) -> Vec<Track> {
        let want = self.cfg.max_tracks.saturating_sub(self.tracks.len());
        if want == 0 {
            return Vec::new();
        }
        let scores = corner_scores(fine);
        let best = scores.iter().copied().fold(0.0f32, f32::max);
        if best <= 0.0 {
            return Vec::new();
        }
        let floor = best * self.cfg.corner_quality;
        let cell = (4.0 * self.cfg.min_spacing_px).max(8.0) as usize;
        // The coarse template needs (window + 2) coarse pixels of margin.
        let margin = self.cfg.window_px + 4;
        let mut candidates: Vec<(f32, usize, usize)> = Vec::new();
        for cy in (margin..fine.height.saturating_sub(margin)).step_by(cell) {
            for cx in (margin..fine.width.saturating_sub(margin)).step_by(cell) {
                let mut top = (0.0f32, 0usize, 0usize);
                for y in cy..(cy + cell).min(fine.height - margin) {
                    for x in cx..(cx + cell).min(fine.width - margin) {
                        let s = scores[y * fine.width + x];
                        if s > top.0 {
                            top = (s, x, y);
                        }
                    }
                }
                if top.0 >= floor {
                    candidates.push(top);
                }
            }
        }
        candidates.sort_by(|a, b| b.0.total_cmp(&a.0));
        let plane_z = pose.centre_m.z - self.cfg.ground_below_m;
        let mut taken: Vec<Vector2<f64>> = self.tracks.iter().map(|t| t.last_px).collect();
        let mut out = Vec::new();
        for (_, x, y) in candidates {
            if out.len() == want {
                break;
            }
            let p0 = Vector2::new(x as f64, y as f64);
            if keep_out(self.to_full(p0)) {
                continue;
            }
            if taken
                .iter()
                .any(|q| (q - p0).norm() < self.cfg.min_spacing_px)
            {
                continue;
            }
            let (Some(t0), Some(t1)) = (self.template(fine, p0, 0), self.template(coarse, p0, 1))
            else {
                continue;
            };
            taken.push(p0);
            out.push(Track {
                id: self.next_id,
                p0,
                start: *pose,
                plane_z,
                levels: [t0, t1],
                offset: Vector2::zeros(),
                seen: 1,
                last_px: p0,
            });
            self.next_id = self.next_id.wrapping_add(1);
        }
        out
    }
}

/// The smaller over the larger eigenvalue of a 2 × 2 structure tensor (1 for a corner that constrains every
/// direction alike, 0 for a straight edge or a flat patch).
fn isotropy(h: &Matrix2<f64>) -> f64 {
    let (half_trace, det) = (0.5 * (h[(0, 0)] + h[(1, 1)]), h.determinant());
    let d = (half_trace * half_trace - det).max(0.0).sqrt();
    if half_trace + d > 0.0 {
        ((half_trace - d) / (half_trace + d)).max(0.0)
    } else {
        0.0
    }
}

/// Synthetic ground for tests and benchmarks of the tracker: a flat textured plane z = 0 and a camera
/// flying over it. Not an accuracy source for the survey (that is the sim renderer).
pub mod synth {
    use super::{TieObservation, TiePose};
    use crate::frame::RgbFrame;
    use nalgebra::{UnitQuaternion, Vector2, Vector3};
    use sagscope_protocol::camera::CameraModel;

    /// A textured frame of a flat ground plane z = 0 seen by `camera` from `pose`: the colour of a ground
    /// point is a smooth function of its position, so a ground point keeps its colour from frame to frame.
    pub fn ground_frame(camera: &CameraModel, pose: &TiePose) -> RgbFrame {
        let (w, h) = (camera.width_px, camera.height_px);
        let mut data = vec![0u8; (w * h * 3) as usize];
        for v in 0..h {
            for u in 0..w {
                let Some(ray) = camera.ray(Vector2::new(f64::from(u), f64::from(v))) else {
                    continue;
                };
                let d = pose.world_from_camera * ray;
                if d.z > -0.01 {
                    continue;
                }
                let p = pose.centre_m + d * (-pose.centre_m.z / d.z);
                let g = 128.0
                    + 50.0 * (p.x * 1.3).sin() * (p.y * 0.9).cos()
                    + 40.0 * (p.x * 0.37 + p.y * 0.61).sin()
                    + 30.0 * ((p.x - 2.0 * p.y) * 2.1).sin();
                let o = 3 * (v * w + u) as usize;
                data[o..o + 3].fill(g.clamp(0.0, 255.0) as u8);
            }
        }
        RgbFrame::new(w, h, data).unwrap()
    }

    /// 35° down along +y, `along` metres down the line, 45 m up.
    pub fn pose_at(along: f64) -> TiePose {
        let pitch = 35f64.to_radians();
        let z = Vector3::new(0.0, pitch.cos(), -pitch.sin());
        let x = Vector3::new(1.0, 0.0, 0.0);
        let y = z.cross(&x);
        let m = nalgebra::Matrix3::from_columns(&[x, y, z]);
        TiePose {
            centre_m: Vector3::new(0.0, along, 45.0),
            world_from_camera: UnitQuaternion::from_rotation_matrix(
                &nalgebra::Rotation3::from_matrix_unchecked(m),
            ),
        }
    }

    /// The true image of the ground point a track started on.
    pub fn truth(
        camera: &CameraModel,
        start: &TiePose,
        now: &TiePose,
        px: Vector2<f64>,
    ) -> Vector2<f64> {
        let d = start.world_from_camera * camera.ray(px).unwrap();
        let p = start.centre_m + d * (-start.centre_m.z / d.z);
        camera
            .project(
                &now.world_from_camera
                    .inverse_transform_vector(&(p - now.centre_m)),
            )
            .unwrap()
    }

    /// Each track's first observation, and the errors of its later ones against the true image of that
    /// ground point.
    #[derive(Debug, Default)]
    pub struct MatchScores {
        first: std::collections::HashMap<u16, (usize, Vector2<f64>)>,
        errors: Vec<f64>,
    }

    impl MatchScores {
        /// Scores keyframe `k`'s observations (`poses`: the true poses of every keyframe so far).
        pub fn score(
            &mut self,
            camera: &CameraModel,
            poses: &[TiePose],
            k: usize,
            obs: &[TieObservation],
        ) {
            for o in obs {
                match self.first.get(&o.track) {
                    None => {
                        self.first.insert(o.track, (k, o.pixel));
                    }
                    Some(&(k0, px0)) => {
                        let want = truth(camera, &poses[k0], &poses[k], px0);
                        self.errors.push((o.pixel - want).norm());
                    }
                }
            }
        }

        /// Matches, median and 90th percentile of their errors (NaN when there is none).
        pub fn summary(&mut self) -> (usize, f64, f64) {
            let e = &mut self.errors;
            e.sort_by(f64::total_cmp);
            let at = |q: usize| e.get(e.len() * q / 10).copied().unwrap_or(f64::NAN);
            (e.len(), at(5), at(9))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::synth::{MatchScores, ground_frame, pose_at};
    use super::*;

    fn small_camera() -> CameraModel {
        CameraModel {
            width_px: 640,
            height_px: 360,
            f_px: 444.7,
            x0_px: 319.5,
            y0_px: 179.5,
            ..CameraModel::phantom4rtk().without_distortion()
        }
    }

    /// 30 tracks on the small camera, with the plane 5 m off (the camera is 45 m up): the warp is predicted
    /// for the wrong plane.
    fn small_tracker(camera: CameraModel) -> TieTracker {
        let cfg = TieConfig {
            max_tracks: 30,
            min_spacing_px: 10.0,
            window_px: 15,
            ground_below_m: 40.0,
            ..TieConfig::default()
        };
        TieTracker::new(cfg, camera)
    }

    /// A patch of stripes (an edge repeated) constrains the match across them only: with `min_isotropy` no
    /// track starts on it; on a grid of two crossing sinusoids one does, and with 0 both do. `isotropy` is 0
    /// for a flat patch's tensor and 1 for a round one.
    #[test]
    fn tracks_start_on_corners_not_on_edges() {
        let (w, h) = (96usize, 96usize);
        let image = |f: &dyn Fn(f32, f32) -> f32| Gray {
            width: w,
            height: h,
            data: (0..w * h)
                .map(|i| f((i % w) as f32, (i / w) as f32))
                .collect(),
        };
        let stripes = image(&|x, y| 128.0 + 60.0 * (0.7 * (x + 0.6 * y)).sin());
        let grid = image(&|x, y| 128.0 + 40.0 * (0.7 * x).sin() + 40.0 * (0.5 * y).sin());
        let tracker = TieTracker::new(
            TieConfig {
                min_isotropy: 0.3,
                ..TieConfig::default()
            },
            small_camera(),
        );
        let c = Vector2::new(48.0, 48.0);
        assert!(tracker.template(&stripes, c, 0).is_none());
        assert!(tracker.template(&grid, c, 0).is_some());
        let lenient = TieTracker::new(
            TieConfig {
                min_isotropy: 0.0,
                ..TieConfig::default()
            },
            small_camera(),
        );
        assert!(lenient.template(&stripes, c, 0).is_some());
        assert_eq!(isotropy(&Matrix2::zeros()), 0.0);
        assert!((isotropy(&Matrix2::identity()) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn tracks_follow_the_ground_through_a_wrong_plane_and_a_wrong_attitude() {
        let camera = small_camera();
        let mut tracker = small_tracker(camera);
        let truth_poses: Vec<TiePose> = (0..5).map(|k| pose_at(5.0 * k as f64)).collect();
        let mut scores = MatchScores::default();
        for (k, p) in truth_poses.iter().enumerate() {
            let frame = ground_frame(&camera, p);
            // The reported attitude is 0.05° off about the camera's x axis.
            let reported = TiePose {
                world_from_camera: p.world_from_camera
                    * UnitQuaternion::from_scaled_axis(Vector3::x() * 0.05f64.to_radians()),
                ..*p
            };
            let (obs, stats) = tracker.step(&frame, &reported, &|_| false).unwrap();
            if k == 0 {
                assert!(stats.started >= 20, "{stats:?}");
            }
            scores.score(&camera, &truth_poses, k, &obs);
        }
        let (n, median, p90) = scores.summary();
        println!("{n} matches: median {median:.3} px, p90 {p90:.3} px");
        assert!(n > 40, "{n}");
        assert!(median < 0.1 && p90 < 0.3, "median {median}, p90 {p90}");
    }

    #[test]
    fn tracks_hold_under_a_poor_imu() {
        // Harsh's IMU: each keyframe's reported attitude off by up to 0.8° about every axis, independently
        // from keyframe to keyframe (the prediction misses by up to ~20 px at this camera's 444.7 px focal
        // length), and the plane 5 m off.
        let camera = small_camera();
        let mut tracker = small_tracker(camera);
        let errors_deg = [
            [0.5, -0.3, 0.2],
            [-0.6, 0.4, -0.5],
            [0.7, 0.6, 0.3],
            [-0.2, -0.8, -0.4],
            [0.8, 0.1, 0.6],
            [-0.7, 0.5, -0.2],
        ];
        let truth_poses: Vec<TiePose> = (0..errors_deg.len())
            .map(|k| pose_at(5.0 * k as f64))
            .collect();
        let mut scores = MatchScores::default();
        for (k, (p, e)) in truth_poses.iter().zip(errors_deg).enumerate() {
            let frame = ground_frame(&camera, p);
            let err = Vector3::from(e).map(f64::to_radians);
            let reported = TiePose {
                world_from_camera: p.world_from_camera * UnitQuaternion::from_scaled_axis(err),
                ..*p
            };
            let (obs, _) = tracker.step(&frame, &reported, &|_| false).unwrap();
            scores.score(&camera, &truth_poses, k, &obs);
        }
        let (n, median, p90) = scores.summary();
        println!("{n} matches: median {median:.3} px, p90 {p90:.3} px");
        assert!(n > 60, "{n}");
        assert!(median < 0.1 && p90 < 0.3, "median {median}, p90 {p90}");
    }

    #[test]
    fn off_and_wrong_frames_send_nothing() {
        let camera = small_camera();
        let pose = pose_at(0.0);
        let mut off = TieTracker::new(
            TieConfig {
                max_tracks: 0,
                ..TieConfig::default()
            },
            camera,
        );
        let frame = ground_frame(&camera, &pose);
        assert_eq!(
            off.step(&frame, &pose, &|_| false).unwrap_err(),
            TieSkip::Off
        );
        let mut on = TieTracker::new(TieConfig::default(), camera);
        let small = RgbFrame::filled(320, 180, [9, 9, 9]);
        assert_eq!(
            on.step(&small, &pose, &|_| false).unwrap_err(),
            TieSkip::FrameSize
        );
        // A flat frame has no corners.
        let flat = RgbFrame::filled(640, 360, [90, 90, 90]);
        let (obs, stats) = on.step(&flat, &pose, &|_| false).unwrap();
        assert!(obs.is_empty() && stats.started == 0);
        // Nothing starts in the keep-out (here: the left half of the image), and a track that enters it ends.
        let textured = ground_frame(&camera, &pose);
        let mut left = TieTracker::new(TieConfig::default(), camera);
        let (obs, _) = left.step(&textured, &pose, &|p| p.x < 320.0).unwrap();
        assert!(!obs.is_empty() && obs.iter().all(|o| o.pixel.x >= 320.0));
        let (again, stats) = left.step(&textured, &pose, &|_| true).unwrap();
        assert!(again.is_empty() && stats.lost == obs.len(), "{stats:?}");
    }

    #[test]
    fn a_4k_frame_tracks_at_half_resolution() {
        let camera = CameraModel::phantom4rtk();
        let t = TieTracker::new(TieConfig::default(), camera);
        assert_eq!(t.scale, 2);
        let p = Vector2::new(100.0, 50.0);
        assert_eq!(t.to_full(p), Vector2::new(200.5, 100.5));
        assert_eq!(t.to_tracking(t.to_full(p)), p);
    }

    /// As the camera flies towards the ground, a feature's image grows and its magnification changes across
    /// the patch: matched through an affine warp, the tracks drift with their age (here +0.0985 px down the
    /// image by the 8th keyframe; the survey's half-resolution camera +0.024 px), which the ground's
    /// adjustment cannot tell from a tilt (on paper's seed 4 a 45 mdeg tilt changes a track's residuals by
    /// about 0.06 px end to end); with the warp to second order the mean error stays flat (+0.0014 px by the
    /// 8th). Exact plane and poses, the test camera, 16 keyframes 5 m apart.
    #[test]
    fn tracks_do_not_drift_as_the_ground_comes_closer() {
        let camera = small_camera();
        let cfg = TieConfig {
            max_tracks: 60,
            min_spacing_px: 10.0,
            window_px: 21,
            ..TieConfig::default()
        };
        let mut tracker = TieTracker::new(cfg, camera);
        let poses: Vec<TiePose> = (0..16).map(|k| pose_at(5.0 * k as f64)).collect();
        let mut first: std::collections::HashMap<u16, (usize, Vector2<f64>)> = Default::default();
        let mut by_age = [(0usize, Vector2::<f64>::zeros()); 8];
        for (k, p) in poses.iter().enumerate() {
            let (obs, _) = tracker
                .step(&ground_frame(&camera, p), p, &|_| false)
                .unwrap();
            for o in &obs {
                match first.get(&o.track) {
                    None => {
                        first.insert(o.track, (k, o.pixel));
                    }
                    Some(&(k0, px0)) => {
                        let e = o.pixel - synth::truth(&camera, &poses[k0], p, px0);
                        by_age[k - k0].0 += 1;
                        by_age[k - k0].1 += e;
                    }
                }
            }
        }
        let mean: Vec<Vector2<f64>> = by_age[1..]
            .iter()
            .map(|(n, s)| s / (*n).max(1) as f64)
            .collect();
        for (a, (m, (n, _))) in mean.iter().zip(&by_age[1..]).enumerate() {
            println!(
                "age {}: {n} matches, mean error ({:+.4}, {:+.4}) px",
                a + 1,
                m.x,
                m.y
            );
        }
        assert!(by_age[7].0 > 50, "{}", by_age[7].0);
        let late = (mean[4] + mean[5] + mean[6]) / 3.0;
        assert!(late.y.abs() < 0.006 && late.x.abs() < 0.01, "{late}");
    }
}
