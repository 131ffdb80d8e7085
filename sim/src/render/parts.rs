//! 3D parts of the scene as tapered capsules (cylinders with round ends) in world ENU: spacer frames (clamps,
//! arms, frame body, hub), lattice towers with cross-arms, insulator strings and yoke plates, vibration dampers
//! and birds' nests.

use nalgebra::Vector3;

use crate::render::background::hash;
use crate::render::raster::{MaskWrite, class};
use crate::world::{Tower, World};

/// A 3D tapered capsule with its colour and mask behaviour.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Capsule3 {
    /// Start, ENU metres.
    pub p0: Vector3<f64>,
    /// End, ENU metres.
    pub p1: Vector3<f64>,
    /// Radius at the start, metres.
    pub r0_m: f64,
    /// Radius at the end, metres.
    pub r1_m: f64,
    /// Base colour (linear 0..1).
    pub rgb: [f32; 3],
    /// Mask write, if any.
    pub mask: Option<MaskWrite>,
}

impl Capsule3 {
    fn new(p0: Vector3<f64>, p1: Vector3<f64>, r_m: f64, rgb: [f32; 3]) -> Self {
        Self {
            p0,
            p1,
            r0_m: r_m,
            r1_m: r_m,
            rgb,
            mask: Some(MaskWrite {
                class: class::BACKGROUND,
                instance: 0,
            }),
        }
    }
}

/// Looks of a spacer (randomised for training data).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpacerStyle {
    /// Clamp radius, metres.
    pub clamp_r_m: f64,
    /// Clamp half length along the conductor, metres.
    pub clamp_half_len_m: f64,
    /// Arm radius, metres.
    pub arm_r_m: f64,
    /// Whether the arms meet in a frame body (polygon) as well as in the hub.
    pub frame_body: bool,
    /// Colour.
    pub rgb: [f32; 3],
}

impl Default for SpacerStyle {
    fn default() -> Self {
        Self {
            clamp_r_m: 0.03,
            clamp_half_len_m: 0.07,
            arm_r_m: 0.02,
            frame_body: true,
            rgb: [0.72, 0.72, 0.7],
        }
    }
}

/// The capsules of one spacer with centre `c`, conductor tangent `t` and clamp offsets `offsets` (one per
/// sub-conductor, centrally symmetric, so the geometric centre is `c`).
pub fn spacer_parts(
    c: &Vector3<f64>,
    t: &Vector3<f64>,
    offsets: &[Vector3<f64>],
    style: &SpacerStyle,
    instance: u16,
) -> Vec<Capsule3> {
    let mask = Some(MaskWrite {
        class: class::SPACER,
        instance,
    });
    let mk = |p0: Vector3<f64>, p1: Vector3<f64>, r: f64| Capsule3 {
        p0,
        p1,
        r0_m: r,
        r1_m: r,
        rgb: style.rgb,
        mask,
    };
    let mut out = Vec::with_capacity(4 * offsets.len() + 1);
    let hub = style.arm_r_m * 2.0;
    out.push(mk(c - t * hub, c + t * hub, hub));
    for (i, o) in offsets.iter().enumerate() {
        let clamp = c + o;
        out.push(mk(
            clamp - t * style.clamp_half_len_m,
            clamp + t * style.clamp_half_len_m,
            style.clamp_r_m,
        ));
        out.push(mk(c + o * 0.15, c + o * 0.88, style.arm_r_m));
        if style.frame_body && offsets.len() >= 4 {
            let next = offsets[(i + 1) % offsets.len()];
            out.push(mk(c + o * 0.45, c + next * 0.45, style.arm_r_m * 0.9));
        }
    }
    out
}

const STEEL: [f32; 3] = [0.5, 0.52, 0.55];
const GLASS: [f32; 3] = [0.32, 0.48, 0.44];
const NEST: [f32; 3] = [0.36, 0.26, 0.15];
const DAMPER: [f32; 3] = [0.45, 0.45, 0.47];

/// The capsules of a lattice tower: legs, horizontal rings and X bracing, cross-arms at the phase attachment
/// heights, insulator strings, yoke plates, and sometimes a birds' nest.
pub fn tower_parts(world: &World, index: usize, seed: u64) -> Vec<Capsule3> {
    let tw: &Tower = &world.towers[index];
    let up = Vector3::z();
    let side = tw.crossarm_right.normalize();
    let fwd = tw.along;
    let base = tw.base_enu;
    let top = tw.top_h_m;
    let half = |h: f64| 4.0 - 3.0 * (h / top).clamp(0.0, 1.0);
    let corner = |h: f64, k: usize| {
        let (sx, sy) = [(1.0, 1.0), (-1.0, 1.0), (-1.0, -1.0), (1.0, -1.0)][k];
        base + side * (sx * half(h)) + fwd * (sy * half(h)) + up * h
    };
    let mut out = Vec::new();
    let levels = (top / 6.0).ceil().max(1.0) as usize;
    for l in 0..levels {
        let (h0, h1) = (
            top * l as f64 / levels as f64,
            top * (l + 1) as f64 / levels as f64,
        );
        for k in 0..4 {
            let k2 = (k + 1) % 4;
            out.push(Capsule3::new(corner(h0, k), corner(h1, k), 0.09, STEEL));
            out.push(Capsule3::new(corner(h1, k), corner(h1, k2), 0.05, STEEL));
            out.push(Capsule3::new(corner(h0, k), corner(h1, k2), 0.035, STEEL));
            out.push(Capsule3::new(corner(h0, k2), corner(h1, k), 0.035, STEEL));
        }
    }
    // Cross-arms and insulator strings at each phase; the attachment points are where the spans start.
    let mut attach: Vec<(Vector3<f64>, Vec<Vector3<f64>>)> = Vec::new();
    for s in &world.spans {
        for p in &s.phases {
            if s.from == index {
                attach.push((p.wire.a_enu, p.wire.offsets.clone()));
            }
            if s.to == index && s.from + 1 == index && index + 1 == world.towers.len() {
                attach.push((p.wire.b_enu, p.wire.offsets.clone()));
            }
        }
    }
    for (a, offsets) in &attach {
        let arm_h = a.z + 3.5;
        let lateral = (a - base).dot(&side);
        let root = base + up * (arm_h - base.z);
        let tip = root + side * (lateral + lateral.signum() * 1.0);
        for dz in [0.0, -0.8] {
            out.push(Capsule3::new(root + up * dz, tip + up * dz, 0.07, STEEL));
        }
        let hang = Vector3::new(a.x, a.y, arm_h);
        let discs = 14;
        for d in 0..discs {
            let z0 = hang.z - 0.3 - d as f64 * 0.2;
            let p = Vector3::new(a.x, a.y, z0);
            out.push(Capsule3::new(p, p - up * 0.05, 0.13, GLASS));
            out.push(Capsule3::new(p, p - up * 0.2, 0.03, STEEL));
        }
        out.push(Capsule3::new(
            hang,
            Vector3::new(a.x, a.y, a.z + 0.3),
            0.02,
            STEEL,
        ));
        // Yoke plate holding the sub-conductors: looks a little like a spacer from above.
        for w in offsets.windows(2) {
            out.push(Capsule3::new(a + w[0], a + w[1], 0.04, STEEL));
        }
    }
    let h = hash(seed ^ index as u64 ^ 0x4e57);
    if h.is_multiple_of(3)
        && let Some((a, _)) = attach.first()
    {
        let c = Vector3::new(a.x, a.y, a.z + 3.9) + side * 0.6;
        for k in 0..14u64 {
            let hk = hash(h ^ k);
            let ang = (hk & 0xffff) as f64 / 65535.0 * std::f64::consts::TAU;
            let dir = Vector3::new(
                ang.cos(),
                ang.sin(),
                ((hk >> 16) & 0xff) as f64 / 255.0 * 0.6 - 0.3,
            );
            out.push(Capsule3::new(c - dir * 0.45, c + dir * 0.45, 0.06, NEST));
        }
    }
    out
}

/// Stockbridge dampers on every sub-conductor, 1.5 m from each end of each span.
pub fn damper_parts(world: &World) -> Vec<Capsule3> {
    let mut out = Vec::new();
    for s in &world.spans {
        for p in &s.phases {
            let w = &p.wire;
            let l = w.catenary.span_m;
            for x in [1.5, l - 1.5] {
                let c = w.centre_at(x, 0.0);
                let t = w.tangent_at(x);
                for o in &w.offsets {
                    let hang = c + o - Vector3::z() * 0.08;
                    out.push(Capsule3::new(
                        hang - t * 0.25,
                        hang + t * 0.25,
                        0.012,
                        DAMPER,
                    ));
                    for sgn in [-1.0, 1.0] {
                        let e = hang + t * (0.25 * sgn);
                        out.push(Capsule3::new(e - t * 0.07, e + t * 0.07, 0.035, DAMPER));
                    }
                    out.push(Capsule3::new(c + o, hang, 0.01, DAMPER));
                }
            }
        }
    }
    out
}
