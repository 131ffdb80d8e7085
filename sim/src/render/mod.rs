//! CPU camera renderer with exact ground truth.
//!
//! A [`Scene`] holds the world's drawable parts; [`Scene::render`] draws any pixel window of the camera frame
//! (the full 3840×2160 frame, or just a training tile) through the full distortion model of the shared
//! [`CameraModel`]: background ground, towers, conductors as anti-aliased curves of their true width, dampers,
//! spacers as 3D frames, ground wires; then camera effects. Per frame it returns the class mask (0 background,
//! 1 conductor, 2 spacer), spacer instance ids, and for every spacer the exact projection of its geometric
//! centre (the point the ground triangulates), its pixel count and visibility.
//!
//! Only pixels near projected geometry are touched; every 3D segment is clipped to the window's frustum and
//! split so that its pieces are short on screen.

pub mod background;
pub mod effects;
pub mod parts;
pub mod raster;
pub mod textures;

use nalgebra::{UnitQuaternion, Vector2, Vector3};
use sagscope_protocol::camera::CameraModel;

use crate::world::{WireSpan, World};
use background::{Cover, GroundShader};
use effects::Effects;
use parts::{Capsule3, SpacerStyle};
use raster::{Canvas, Capsule2, MaskWrite, class};

/// Where the camera is and how it is turned.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Optical centre, ENU metres.
    pub centre_enu: Vector3<f64>,
    /// Rotation taking camera-optical vectors into ENU.
    pub world_from_camera: UnitQuaternion<f64>,
}

impl CameraPose {
    /// A camera at `centre_enu` looking at `target_enu`, image "up" as close to world up as possible.
    pub fn look_at(centre_enu: Vector3<f64>, target_enu: Vector3<f64>) -> Option<Self> {
        let z = (target_enu - centre_enu).try_normalize(1e-9)?;
        let x = z
            .cross(&Vector3::z())
            .try_normalize(1e-9)
            .unwrap_or_else(Vector3::x);
        let y = z.cross(&x);
        let m = nalgebra::Matrix3::from_columns(&[x, y, z]);
        Some(Self {
            centre_enu,
            world_from_camera: UnitQuaternion::from_rotation_matrix(
                &nalgebra::Rotation3::from_matrix_unchecked(m),
            ),
        })
    }

    /// World point into the camera frame.
    pub fn to_camera(&self, p_enu: &Vector3<f64>) -> Vector3<f64> {
        self.world_from_camera
            .inverse_transform_vector(&(p_enu - self.centre_enu))
    }
}

/// A pixel window of the full frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Viewport {
    /// First column.
    pub x0: i32,
    /// First row.
    pub y0: i32,
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
}

impl Viewport {
    /// The whole frame of a camera.
    pub fn full(camera: &CameraModel) -> Self {
        Self {
            x0: 0,
            y0: 0,
            width: camera.width_px,
            height: camera.height_px,
        }
    }
}

/// Per-frame options.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderOptions {
    /// Seconds since the survey start (wind state).
    pub time_s: f64,
    /// Camera effects.
    pub effects: Effects,
    /// Draw towers, insulators, nests.
    pub towers: bool,
    /// Draw dampers.
    pub dampers: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self {
            time_s: 0.0,
            effects: Effects::default(),
            towers: true,
            dampers: true,
        }
    }
}

/// Ground truth of one spacer in one frame.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SpacerTruth {
    /// Instance id (as in the instance mask).
    pub instance_id: u16,
    /// Span index from 1.
    pub span: usize,
    /// Phase name.
    pub phase: String,
    /// Index within span and phase.
    pub index: usize,
    /// Distorted full-frame pixel of the projected geometric centre.
    pub centre_px: [f64; 2],
    /// Depth along the optical axis, metres.
    pub depth_m: f64,
    /// ENU position of the centre at this instant.
    pub centre_enu: [f64; 3],
    /// Mask pixels of this spacer visible in the window.
    pub visible_px: usize,
    /// Mask pixels it would have unclipped and unoccluded.
    pub full_px: usize,
    /// `visible_px / full_px`.
    pub visibility: f64,
}

/// A rendered window with its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct RenderedView {
    /// Image and masks.
    pub canvas: Canvas,
    /// Spacers whose centre projects in front of the camera and whose parts touch the window.
    pub spacers: Vec<SpacerTruth>,
}

/// Precomputed drawable parts of a world.
#[derive(Debug, Clone)]
pub struct Scene {
    world: World,
    towers: Vec<Vec<Capsule3>>,
    dampers: Vec<Capsule3>,
    shader: GroundShader,
    camera: CameraModel,
    /// Spacer looks.
    pub spacer_style: SpacerStyle,
    /// Conductor colour.
    pub conductor_rgb: [f32; 3],
    /// Render with the per-pixel reference background and effects (benchmark baseline and test oracle).
    reference_path: bool,
}

/// Frustum of a window in camera coordinates: bounds of x/z and y/z, and the near plane.
#[derive(Debug, Clone, Copy)]
struct Frustum {
    lx: f64,
    hx: f64,
    ly: f64,
    hy: f64,
    near: f64,
}

impl Frustum {
    fn new(camera: &CameraModel, vp: &Viewport, margin_px: f64) -> Self {
        let f = camera.f_px;
        Self {
            lx: (f64::from(vp.x0) - margin_px - camera.x0_px) / f,
            hx: (f64::from(vp.x0) + f64::from(vp.width) + margin_px - camera.x0_px) / f,
            ly: (f64::from(vp.y0) - margin_px - camera.y0_px) / f,
            hy: (f64::from(vp.y0) + f64::from(vp.height) + margin_px - camera.y0_px) / f,
            near: 0.3,
        }
    }

    /// Liang–Barsky clip of the camera-frame segment a→b; the kept parameter range.
    fn clip(&self, a: &Vector3<f64>, b: &Vector3<f64>) -> Option<(f64, f64)> {
        let g = |p: &Vector3<f64>| {
            [
                p.z - self.near,
                p.x - self.lx * p.z,
                self.hx * p.z - p.x,
                p.y - self.ly * p.z,
                self.hy * p.z - p.y,
            ]
        };
        let (ga, gb) = (g(a), g(b));
        let (mut t0, mut t1) = (0.0f64, 1.0f64);
        for k in 0..5 {
            let (va, vb) = (ga[k], gb[k]);
            if va < 0.0 && vb < 0.0 {
                return None;
            }
            if va < 0.0 {
                t0 = t0.max(va / (va - vb));
            } else if vb < 0.0 {
                t1 = t1.min(va / (va - vb));
            }
        }
        (t0 < t1).then_some((t0, t1))
    }
}

/// Longest on-screen piece, pixels.
const PIECE_PX: f64 = 20.0;

impl Scene {
    /// Builds the drawable scene of a world seen through `camera`, with land cover `covers` (seeded).
    pub fn new(world: World, camera: CameraModel, covers: &[Cover], seed: u64) -> Self {
        let towers = (0..world.towers.len())
            .map(|i| parts::tower_parts(&world, i, seed))
            .collect();
        let dampers = parts::damper_parts(&world);
        let centre = world
            .towers
            .get(world.towers.len() / 2)
            .map(|t| Vector2::new(t.base_enu.x, t.base_enu.y))
            .unwrap_or_default();
        Self {
            shader: GroundShader::new(covers, centre, seed),
            world,
            towers,
            dampers,
            camera,
            spacer_style: SpacerStyle::default(),
            conductor_rgb: [0.6, 0.6, 0.58],
            reference_path: false,
        }
    }

    /// Switches to the reference (pre-optimisation, per-pixel) background and effects: the benchmark's
    /// baseline and the tests' oracle. Not for production use.
    #[doc(hidden)]
    pub fn set_reference_path(&mut self, on: bool) {
        self.reference_path = on;
    }

    /// The world drawn.
    pub fn world(&self) -> &World {
        &self.world
    }

    /// The camera model.
    pub fn camera(&self) -> &CameraModel {
        &self.camera
    }

    /// Mutable access to the ground shader (lighting gains).
    pub fn shader_mut(&mut self) -> &mut GroundShader {
        &mut self.shader
    }

    /// Projects a world point to the distorted full-frame pixel, with its depth.
    pub fn project(&self, pose: &CameraPose, p_enu: &Vector3<f64>) -> Option<(Vector2<f64>, f64)> {
        let pc = pose.to_camera(p_enu);
        if pc.z < 0.3 {
            return None;
        }
        self.camera.project(&pc).map(|px| (px, pc.z))
    }

    /// 2D pieces of a 3D capsule clipped to the frustum.
    fn capsule_pieces(
        &self,
        pose: &CameraPose,
        fr: &Frustum,
        c: &Capsule3,
        out: &mut Vec<Capsule2>,
    ) {
        let (a, b) = (pose.to_camera(&c.p0), pose.to_camera(&c.p1));
        let Some((t0, t1)) = fr.clip(&a, &b) else {
            return;
        };
        let at = |t: f64| a + (b - a) * t;
        let f = self.camera.f_px;
        let (pa, pb) = (at(t0), at(t1));
        let len_px =
            f * ((pa.x / pa.z - pb.x / pb.z).powi(2) + (pa.y / pa.z - pb.y / pb.z).powi(2)).sqrt();
        let n = ((len_px / PIECE_PX).ceil() as usize).clamp(1, 4096);
        let mut prev: Option<(Vector2<f64>, f64)> = None;
        for k in 0..=n {
            let t = t0 + (t1 - t0) * k as f64 / n as f64;
            let p = at(t);
            let r_m = c.r0_m + (c.r1_m - c.r0_m) * t;
            let Some(px) = self.camera.project(&p) else {
                prev = None;
                continue;
            };
            let r_px = f * r_m / p.z;
            if let Some((q, rq)) = prev {
                out.push(Capsule2 {
                    p0: [q.x, q.y],
                    p1: [px.x, px.y],
                    r0: rq,
                    r1: r_px,
                });
            }
            prev = Some((px, r_px));
        }
    }

    /// Draws one sub-conductor (the bundle centre curve shifted by `offset`).
    #[allow(clippy::too_many_arguments)]
    fn draw_wire(
        &self,
        canvas: &mut Canvas,
        pose: &CameraPose,
        fr: &Frustum,
        wire: &WireSpan,
        offset: &Vector3<f64>,
        swing: f64,
        rgb: [f32; 3],
        mask: MaskWrite,
    ) {
        let l = wire.catenary.span_m;
        let coarse = ((l / 2.0).ceil() as usize).max(1);
        let r_m = wire.diameter_m / 2.0;
        let f = self.camera.f_px;
        let point = |x: f64| wire.centre_at(x, swing) + offset;
        let mut pieces = Vec::new();
        for k in 0..coarse {
            let (xa, xb) = (
                l * k as f64 / coarse as f64,
                l * (k + 1) as f64 / coarse as f64,
            );
            let (a, b) = (pose.to_camera(&point(xa)), pose.to_camera(&point(xb)));
            let Some((t0, t1)) = fr.clip(&a, &b) else {
                continue;
            };
            let (pa, pb) = (a + (b - a) * t0, a + (b - a) * t1);
            let len_px = f
                * ((pa.x / pa.z - pb.x / pb.z).powi(2) + (pa.y / pa.z - pb.y / pb.z).powi(2))
                    .sqrt();
            let n = ((len_px / PIECE_PX).ceil() as usize).clamp(1, 4096);
            let mut prev: Option<(Vector2<f64>, f64)> = None;
            for j in 0..=n {
                let t = t0 + (t1 - t0) * j as f64 / n as f64;
                let p = pose.to_camera(&point(xa + (xb - xa) * t));
                if p.z < fr.near * 0.5 {
                    prev = None;
                    continue;
                }
                let Some(px) = self.camera.project(&p) else {
                    prev = None;
                    continue;
                };
                let r_px = f * r_m / p.z;
                if let Some((q, rq)) = prev {
                    pieces.push(Capsule2 {
                        p0: [q.x, q.y],
                        p1: [px.x, px.y],
                        r0: rq,
                        r1: r_px,
                    });
                }
                prev = Some((px, r_px));
            }
        }
        for p in &pieces {
            canvas.draw_capsule(p, rgb, Some(mask));
        }
    }

    /// Renders a window of the frame seen from `pose`.
    pub fn render(&self, pose: &CameraPose, opts: &RenderOptions, vp: &Viewport) -> RenderedView {
        let mut canvas = Canvas::new(vp.x0, vp.y0, vp.width as usize, vp.height as usize);
        let fill = if self.reference_path {
            background::fill_background_reference
        } else {
            background::fill_background
        };
        fill(
            &mut canvas,
            &self.camera,
            &pose.world_from_camera,
            &pose.centre_enu,
            &self.world.terrain,
            &self.shader,
        );
        let fr = Frustum::new(&self.camera, vp, 64.0);
        let mut pieces = Vec::new();
        if opts.towers {
            for (i, parts) in self.towers.iter().enumerate() {
                let base = self.world.towers[i].base_enu;
                let near =
                    pose.to_camera(&(base + Vector3::z() * self.world.towers[i].top_h_m * 0.5));
                if near.z < -60.0 || near.norm() > 1500.0 {
                    continue;
                }
                for c in parts {
                    pieces.clear();
                    self.capsule_pieces(pose, &fr, c, &mut pieces);
                    for p in &pieces {
                        canvas.draw_capsule(p, c.rgb, c.mask);
                    }
                }
            }
        }
        let swing = self.world.swing_rad(opts.time_s);
        let conductor = MaskWrite {
            class: class::CONDUCTOR,
            instance: 0,
        };
        for span in &self.world.spans {
            for ph in &span.phases {
                for o in &ph.wire.offsets {
                    self.draw_wire(
                        &mut canvas,
                        pose,
                        &fr,
                        &ph.wire,
                        o,
                        swing,
                        self.conductor_rgb,
                        conductor,
                    );
                }
            }
        }
        if opts.dampers {
            for c in &self.dampers {
                pieces.clear();
                self.capsule_pieces(pose, &fr, c, &mut pieces);
                for p in &pieces {
                    canvas.draw_capsule(p, c.rgb, c.mask);
                }
            }
        }
        // Spacers: instantaneous position under wind.
        let mut truths = Vec::new();
        let jitter = self.world.wind.spacer_jitter_m;
        for span in &self.world.spans {
            for ph in &span.phases {
                for sp in &ph.spacers {
                    let phase = f64::from(sp.instance_id) * 1.618;
                    let dx = jitter
                        * (std::f64::consts::TAU * opts.time_s / 3.7 + phase).sin()
                        * 2f64.sqrt();
                    let x = sp.x_m + dx;
                    let c = ph.wire.centre_at(x, swing);
                    let Some((px, depth)) = self.project(pose, &c) else {
                        continue;
                    };
                    let parts = parts::spacer_parts(
                        &c,
                        &ph.wire.tangent_at(x),
                        &sp.clamp_offsets,
                        &self.spacer_style,
                        sp.instance_id,
                    );
                    pieces.clear();
                    for part in &parts {
                        self.capsule_pieces(pose, &fr, part, &mut pieces);
                    }
                    if pieces.is_empty() {
                        continue;
                    }
                    // Full (unclipped) area from the parts clipped only to the near plane and a wide frustum.
                    let wide = Frustum {
                        lx: -10.0,
                        hx: 10.0,
                        ly: -10.0,
                        hy: 10.0,
                        near: 0.3,
                    };
                    let mut all = Vec::new();
                    for part in &parts {
                        self.capsule_pieces(pose, &wide, part, &mut all);
                    }
                    let full_px = Canvas::unclipped_area(&all);
                    for p in &pieces {
                        canvas.draw_capsule(p, self.spacer_style.rgb, parts[0].mask);
                    }
                    truths.push(SpacerTruth {
                        instance_id: sp.instance_id,
                        span: sp.span,
                        phase: sp.phase.clone(),
                        index: sp.index,
                        centre_px: [px.x, px.y],
                        depth_m: depth,
                        centre_enu: [c.x, c.y, c.z],
                        visible_px: 0,
                        full_px,
                        visibility: 0.0,
                    });
                }
            }
        }
        let ground_wire = MaskWrite {
            class: class::BACKGROUND,
            instance: 0,
        };
        for span in &self.world.spans {
            for gw in &span.ground_wires {
                self.draw_wire(
                    &mut canvas,
                    pose,
                    &fr,
                    gw,
                    &Vector3::zeros(),
                    swing * 0.8,
                    [0.45, 0.45, 0.45],
                    ground_wire,
                );
            }
        }
        // Visible pixel counts from the final instance mask.
        let mut counts = std::collections::HashMap::<u16, usize>::new();
        for id in canvas.instance.iter().filter(|i| **i != 0) {
            *counts.entry(*id).or_default() += 1;
        }
        for t in &mut truths {
            t.visible_px = counts.get(&t.instance_id).copied().unwrap_or(0);
            t.visibility = if t.full_px > 0 {
                (t.visible_px as f64 / t.full_px as f64).min(1.0)
            } else {
                0.0
            };
        }
        truths.retain(|t| t.visible_px > 0);
        if self.reference_path {
            effects::apply_reference(&mut canvas, &opts.effects);
        } else {
            effects::apply(&mut canvas, &opts.effects);
        }
        RenderedView {
            canvas,
            spacers: truths,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    fn scene() -> Scene {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/smoke.toml");
        let s = Scenario::load(&p).unwrap();
        let w = World::build(&s).unwrap();
        Scene::new(w, CameraModel::phantom4rtk(), &[Cover::Grass], 1)
    }

    #[test]
    fn unoccluded_spacer_mask_centroid_matches_projected_centre() {
        let sc = scene();
        let mut checked = 0;
        let spacers: Vec<_> = sc.world().spacers().cloned().collect();
        for (k, sp) in spacers.iter().enumerate().take(4) {
            // Look at the spacer from 20–27 m above and to the side, off the optical axis.
            let c = sp.centre_enu;
            let eye = c + Vector3::new(3.0 + k as f64, -4.0, 20.0 + 2.0 * k as f64);
            let pose = CameraPose::look_at(eye, c + Vector3::new(1.5, 0.5, 0.0)).unwrap();
            let opts = RenderOptions {
                towers: false,
                dampers: false,
                ..Default::default()
            };
            let view = sc.render(&pose, &opts, &Viewport::full(sc.camera()));
            let t = view
                .spacers
                .iter()
                .find(|t| t.instance_id == sp.instance_id)
                .unwrap();
            assert!(t.visibility > 0.98, "unoccluded: {}", t.visibility);
            let cv = &view.canvas;
            let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
            for y in 0..cv.height {
                for x in 0..cv.width {
                    if cv.instance[y * cv.width + x] == sp.instance_id {
                        n += 1.0;
                        sx += x as f64;
                        sy += y as f64;
                    }
                }
            }
            let (mx, my) = (sx / n, sy / n);
            let err = ((mx - t.centre_px[0]).powi(2) + (my - t.centre_px[1]).powi(2)).sqrt();
            assert!(
                err < 0.5,
                "centroid {mx:.2},{my:.2} vs {:?}: {err:.3} px",
                t.centre_px
            );
            // The projection agrees with the camera model directly.
            let (px, _) = sc.project(&pose, &c).unwrap();
            assert!((px.x - t.centre_px[0]).abs() < 1e-9);
            assert!(n > 150.0, "{n} px");
            checked += 1;
        }
        assert_eq!(checked, 4);
    }

    /// Per-channel absolute differences of two images: (mean, 99th percentile, max).
    fn rgb_diff(a: &[u8], b: &[u8]) -> (f64, u8, u8) {
        let mut d: Vec<u8> = a.iter().zip(b).map(|(x, y)| x.abs_diff(*y)).collect();
        let mean = d.iter().map(|v| f64::from(*v)).sum::<f64>() / d.len() as f64;
        d.sort_unstable();
        (mean, d[d.len() * 99 / 100], d[d.len() - 1])
    }

    #[test]
    fn adaptive_background_matches_the_per_pixel_reference() {
        let mut sc = scene();
        let sp = sc.world().spacers().next().unwrap().centre_enu;
        let mut opts = RenderOptions::default();
        opts.effects.noise_sigma = 0.0;
        // A survey-like oblique view (a central window), and a shallow one that sees the horizon and the sky (a
        // full-height strip).
        let views = [
            (
                Vector3::new(0.0, -30.0, 40.0),
                Vector3::new(0.0, 40.0, 0.0),
                Viewport {
                    x0: 1280,
                    y0: 720,
                    width: 1280,
                    height: 720,
                },
            ),
            (
                Vector3::new(0.0, -20.0, 12.0),
                Vector3::new(0.0, 300.0, 0.0),
                Viewport {
                    x0: 1500,
                    y0: 0,
                    width: 640,
                    height: 2160,
                },
            ),
        ];
        for (eye, target, vp) in views {
            let pose = CameraPose::look_at(sp + eye, sp + target).unwrap();
            sc.set_reference_path(true);
            let reference = sc.render(&pose, &opts, &vp);
            sc.set_reference_path(false);
            let fast = sc.render(&pose, &opts, &vp);
            // Masks and truth do not depend on the background at all.
            assert_eq!(reference.canvas.class, fast.canvas.class);
            assert_eq!(reference.canvas.instance, fast.canvas.instance);
            assert_eq!(reference.spacers, fast.spacers);
            let (mean, p99, max) = rgb_diff(&reference.canvas.rgb, &fast.canvas.rgb);
            eprintln!("adaptive vs reference: mean {mean:.3}, p99 {p99}, max {max} grey levels");
            // Measured on smoke.toml: mean 0.33 grey levels over a full oblique frame, 0.58 over this closer
            // central window (99 % within 5 levels; the sensor noise alone is σ 2–6 levels).
            assert!(
                mean < 0.8 && p99 <= 6,
                "mean {mean:.3}, p99 {p99}, max {max}"
            );
            // Same image statistics: mean brightness and texture (mean |horizontal gradient|) agree.
            let stats = |rgb: &[u8]| {
                let w = 3 * vp.width as usize;
                let (mut sum, mut grad) = (0.0, 0.0);
                for row in rgb.chunks_exact(w) {
                    for k in 3..w {
                        sum += f64::from(row[k]);
                        grad += f64::from(row[k].abs_diff(row[k - 3]));
                    }
                }
                let n = (rgb.len() / w * (w - 3)) as f64;
                (sum / n, grad / n)
            };
            let (ra, rg) = stats(&reference.canvas.rgb);
            let (fa, fg) = stats(&fast.canvas.rgb);
            eprintln!("brightness {ra:.2} vs {fa:.2}, texture {rg:.3} vs {fg:.3}");
            assert!((ra - fa).abs() < 0.2, "brightness {ra:.2} vs {fa:.2}");
            // Measured: the adaptive fill keeps 83 % of the reference's pixel-level texture before sensor noise
            // (mean |gradient| 0.93 vs 1.11 grey levels on the central window): flat blocks are interpolated.
            assert!((rg - fg).abs() / rg < 0.2, "texture {rg:.3} vs {fg:.3}");
        }
    }

    #[test]
    fn a_tile_has_the_background_of_the_frame_it_is_cut_from() {
        let sc = scene();
        let sp = sc.world().spacers().next().unwrap().centre_enu;
        let pose = CameraPose::look_at(
            sp + Vector3::new(0.0, -30.0, 40.0),
            sp + Vector3::new(0.0, 40.0, 0.0),
        )
        .unwrap();
        let mut opts = RenderOptions::default();
        opts.effects.noise_sigma = 3.0;
        let frame = sc.render(&pose, &opts, &Viewport::full(sc.camera()));
        // An odd offset: neither the node grid nor the shading blocks start at the tile's corner.
        let vp = Viewport {
            x0: 1003,
            y0: 517,
            width: 301,
            height: 203,
        };
        let tile = sc.render(&pose, &opts, &vp);
        let fw = frame.canvas.width;
        let (mut same, mut background) = (0, 0);
        for y in 0..203 {
            for x in 0..301 {
                let i = y * 301 + x;
                let j = (y + 517) * fw + x + 1003;
                if frame.canvas.class[j] == class::BACKGROUND && tile.canvas.class[i] == 0 {
                    background += 1;
                    same += usize::from(
                        tile.canvas.rgb[3 * i..3 * i + 3] == frame.canvas.rgb[3 * j..3 * j + 3],
                    );
                }
            }
        }
        assert!(background > 30_000, "{background}");
        assert!(
            same as f64 / background as f64 > 0.995,
            "{same} of {background}"
        );
    }

    #[test]
    fn rendering_is_deterministic_and_conductors_are_masked() {
        let sc = scene();
        let sp = sc.world().spacers().next().unwrap().centre_enu;
        let pose = CameraPose::look_at(
            sp + Vector3::new(0.0, -8.0, 14.0),
            sp + Vector3::new(0.0, 4.0, 0.0),
        )
        .unwrap();
        let vp = Viewport {
            x0: 1600,
            y0: 800,
            width: 640,
            height: 480,
        };
        let a = sc.render(&pose, &RenderOptions::default(), &vp);
        let b = sc.render(&pose, &RenderOptions::default(), &vp);
        assert_eq!(a, b);
        let conductor = a
            .canvas
            .class
            .iter()
            .filter(|c| **c == class::CONDUCTOR)
            .count();
        assert!(conductor > 1000, "{conductor}");
        // A window agrees with the same pixels of a larger window (before noise).
        let mut opts = RenderOptions::default();
        opts.effects.noise_sigma = 0.0;
        let big = sc.render(
            &pose,
            &opts,
            &Viewport {
                x0: 1500,
                y0: 700,
                width: 900,
                height: 700,
            },
        );
        let small = sc.render(&pose, &opts, &vp);
        let mut same = 0;
        for y in 0..480 {
            for x in 0..640 {
                let i = y * 640 + x;
                let j = (y + 100) * 900 + x + 100;
                same += usize::from(small.canvas.class[i] == big.canvas.class[j]);
            }
        }
        assert!(same as f64 / (640.0 * 480.0) > 0.999);
    }
}
