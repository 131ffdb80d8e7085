//! Association: group detections of the same physical spacer across keyframes.
//!
//! 1. Every detection becomes a world ray through its pose prior.
//! 2. Epipolar gating, pairwise: for keyframe pairs within a window along the flight, rays of the two frames
//!    whose closest approach is within `gate_m`, whose angle reaches `min_ray_angle_deg`, that meet in front of
//!    both cameras and inside a span's corridor of the tower ledger (near a vertical tower-to-tower plane,
//!    within the span, and inside the height window between the ledger's attachment chords and the most
//!    sagged conductor the span can carry) vote with their closest-approach midpoint. Ghost intersections
//!    of rays of different spacers scatter; a real spacer collects a vote from almost every pair of frames
//!    that saw it.
//! 3. Votes are clustered on a spatial hash; dense clusters become track seeds (a predicted position from a first
//!    triangulation), strongest first.
//! 4. Detections join the seed whose cluster they voted into most (then, for keyframes that cast no vote, the
//!    nearest detection within `assign_gate_px` of the projected seed), at most one detection per
//!    (seed, keyframe) and one seed per detection, so several phases/bundles in view and false detections
//!    (which gather no votes) are handled.
//! 5. Nearby seeds with no keyframe in common (one spacer seen from passes flown in opposite directions, whose
//!    votes an attitude bias pulls apart) are merged.
//! 6. Tracks are ordered by span, then by position along the conductor.

pub mod curve_gate;

use std::collections::HashMap;

use nalgebra::{Vector2, Vector3};
use sagscope_protocol::camera::CameraModel;

use crate::geometry::{Pose, project_with_jacobian, ray_angle_rad};
use crate::ledger::{CorridorGate, LedgerEnu};

/// One keyframe's pose prior and detections.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameDetections {
    /// Pose prior.
    pub pose: Pose,
    /// Observed (distorted) centroids, pixels.
    pub detections: Vec<Vector2<f64>>,
}

/// Gates and sizes of the association.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AssociationConfig {
    /// Largest closest-approach distance of two rays that may see the same spacer, metres.
    pub gate_m: f64,
    /// Radius of a vote cluster, metres.
    pub cluster_radius_m: f64,
    /// Pair each keyframe with this many following keyframes.
    pub window: usize,
    /// Smallest angle between two voting rays, degrees.
    pub min_ray_angle_deg: f64,
    /// Smallest distance in front of both cameras, metres.
    pub min_depth_m: f64,
    /// Largest horizontal distance from a span's tower line, metres.
    pub max_plane_offset_m: f64,
    /// Allowed distance beyond a span's towers, metres.
    pub span_margin_m: f64,
    /// Votes and seeds this close (along the span) to a tower are tower parts, not spacers, metres.
    pub tower_clearance_m: f64,
    /// Largest pixel distance between a projected seed and a detection assigned to it.
    pub assign_gate_px: f64,
    /// Votes a cluster needs to become a seed.
    pub min_votes: usize,
    /// Keyframes a track needs.
    pub min_views: usize,
    /// Seeds closer than this with no keyframe in common are one spacer seen from different passes, metres.
    pub merge_radius_m: f64,
    /// Largest sag as a fraction of the span length: votes below the most sagged conductor are ghosts.
    pub max_sag_fraction: f64,
    /// Slack of the height window about the ledger's attachment chords, metres.
    pub height_margin_m: f64,
    /// Angular 1σ of a ray (attitude prior and centroid noise together), radians. When set, the pairwise
    /// gate tightens to `gate_sigmas · σ · (depth₁ + depth₂)` (plus 5 cm, at most `gate_m`), the cluster
    /// radius to `gate_sigmas · σ ·` the median vote depth (at least 15 cm, at most `cluster_radius_m`) and the
    /// pixel gate to `gate_sigmas · σ · f` (at least 3 px, at most `assign_gate_px`): with good priors the
    /// ghost intersections of false detections along a conductor no longer pass.
    pub sigma_ray_rad: Option<f64>,
    /// Width of the σ-scaled gates, in σ.
    pub gate_sigmas: f64,
}

impl AssociationConfig {
    /// The corridor gate of votes and seeds.
    pub fn corridor(&self) -> CorridorGate {
        CorridorGate {
            margin_m: self.span_margin_m,
            max_across_m: self.max_plane_offset_m,
            max_sag_fraction: self.max_sag_fraction,
            height_margin_m: self.height_margin_m,
            tower_clearance_m: self.tower_clearance_m,
        }
    }
}

impl Default for AssociationConfig {
    fn default() -> Self {
        Self {
            gate_m: 1.5,
            cluster_radius_m: 1.0,
            window: 10,
            min_ray_angle_deg: 2.0,
            min_depth_m: 1.0,
            max_plane_offset_m: 15.0,
            span_margin_m: 10.0,
            tower_clearance_m: 0.0,
            assign_gate_px: 20.0,
            min_votes: 4,
            min_views: 3,
            merge_radius_m: 3.0,
            max_sag_fraction: CorridorGate::default().max_sag_fraction,
            height_margin_m: CorridorGate::default().height_margin_m,
            sigma_ray_rad: None,
            gate_sigmas: 4.0,
        }
    }
}

/// A group of detections believed to be one spacer.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// Predicted position from the votes, world metres.
    pub seed_m: Vector3<f64>,
    /// Span index (from 1) of the seed.
    pub span: usize,
    /// Along-span coordinate of the seed, metres.
    pub along_m: f64,
    /// Votes of the seed's cluster.
    pub votes: usize,
    /// `(frame index, detection index)` pairs, frames ascending.
    pub members: Vec<(usize, usize)>,
}

/// Result of [`associate`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Association {
    /// Tracks with at least `min_views` members, by span then along-span position.
    pub tracks: Vec<Track>,
    /// Pairwise votes cast.
    pub votes: usize,
    /// Seeds found (before the view-count gate).
    pub seeds: usize,
    /// Detections not in any kept track.
    pub unassigned: usize,
}

/// Why association could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AssociateError {
    /// The ledger has no span.
    #[error("the ledger has no span")]
    NoSpans,
    /// A frame has a non-finite pose.
    #[error("frame {frame}: non-finite pose")]
    NonFinitePose {
        /// Frame index.
        frame: usize,
    },
    /// A gate is not positive / finite.
    #[error("bad association parameter {name}")]
    BadParameter {
        /// Which.
        name: &'static str,
    },
}

/// A merged seed: position, votes, members.
type MergedSeed = (Vector3<f64>, usize, Vec<(usize, usize)>);

struct Ray {
    key: (usize, usize),
    origin: Vector3<f64>,
    dir: Vector3<f64>,
}

/// Closest approach of two rays: `(midpoint, distance, s, t)` with points `o1 + s d1`, `o2 + t d2`.
fn closest_approach(a: &Ray, b: &Ray) -> Option<(Vector3<f64>, f64, f64, f64)> {
    let w = a.origin - b.origin;
    let (aa, bb, ab) = (a.dir.dot(&a.dir), b.dir.dot(&b.dir), a.dir.dot(&b.dir));
    let (d, e) = (a.dir.dot(&w), b.dir.dot(&w));
    let den = aa * bb - ab * ab;
    if den.is_nan() || den <= 1e-12 {
        return None;
    }
    let s = (ab * e - bb * d) / den;
    let t = (aa * e - ab * d) / den;
    let p = a.origin + a.dir * s;
    let q = b.origin + b.dir * t;
    Some(((p + q) * 0.5, (p - q).norm(), s, t))
}

fn cell(p: &Vector3<f64>, size: f64) -> (i64, i64, i64) {
    // Saturating float→int casts keep far points harmless.
    (
        (p.x / size).floor() as i64,
        (p.y / size).floor() as i64,
        (p.z / size).floor() as i64,
    )
}

/// Group detections into spacer tracks.
pub fn associate(
    camera: &CameraModel,
    frames: &[FrameDetections],
    ledger: &LedgerEnu,
    cfg: &AssociationConfig,
) -> Result<Association, AssociateError> {
    if ledger.n_spans() == 0 {
        return Err(AssociateError::NoSpans);
    }
    for (name, v) in [
        ("gate_m", cfg.gate_m),
        ("cluster_radius_m", cfg.cluster_radius_m),
        ("assign_gate_px", cfg.assign_gate_px),
        ("max_plane_offset_m", cfg.max_plane_offset_m),
        ("max_sag_fraction", cfg.max_sag_fraction),
        ("height_margin_m", cfg.height_margin_m),
    ] {
        if v.is_nan() || v <= 0.0 || v.is_infinite() {
            return Err(AssociateError::BadParameter { name });
        }
    }
    if !(cfg.tower_clearance_m.is_finite() && cfg.tower_clearance_m >= 0.0) {
        return Err(AssociateError::BadParameter {
            name: "tower_clearance_m",
        });
    }
    if let Some(frame) = frames.iter().position(|f| !f.pose.is_finite()) {
        return Err(AssociateError::NonFinitePose { frame });
    }
    // 1. Rays, grouped by frame.
    let mut rays: Vec<Vec<Ray>> = Vec::with_capacity(frames.len());
    for (fi, f) in frames.iter().enumerate() {
        let list = f
            .detections
            .iter()
            .enumerate()
            .filter_map(|(di, px)| {
                let dir = f.pose.ray_world(camera, *px)?;
                Some(Ray {
                    key: (fi, di),
                    origin: f.pose.centre_m,
                    dir,
                })
            })
            .collect();
        rays.push(list);
    }
    // 2. Pairwise votes.
    let min_angle = cfg.min_ray_angle_deg.to_radians();
    let corridor = cfg.corridor();
    let sigma = cfg
        .sigma_ray_rad
        .filter(|s| s.is_finite() && *s > 0.0)
        .map(|s| s * cfg.gate_sigmas);
    let pair_gate_m = |s: f64, t: f64| match sigma {
        Some(k) => (0.05 + k * (s + t)).min(cfg.gate_m),
        None => cfg.gate_m,
    };
    let assign_gate_px = match sigma {
        Some(k) => (k * camera.f_px).clamp(3.0, cfg.assign_gate_px),
        None => cfg.assign_gate_px,
    };
    let mut depths: Vec<f64> = Vec::new();
    let mut votes: Vec<Vector3<f64>> = Vec::new();
    let mut voters: Vec<[(usize, usize); 2]> = Vec::new();
    for fi in 0..rays.len() {
        for fj in fi + 1..rays.len().min(fi + 1 + cfg.window) {
            for a in &rays[fi] {
                for b in &rays[fj] {
                    if ray_angle_rad(&a.dir, &b.dir) < min_angle {
                        continue;
                    }
                    let Some((m, dist, s, t)) = closest_approach(a, b) else {
                        continue;
                    };
                    if s < cfg.min_depth_m || t < cfg.min_depth_m || dist > pair_gate_m(s, t) {
                        continue;
                    }
                    if ledger.corridor_coord(&m, &corridor).is_none() {
                        continue;
                    }
                    votes.push(m);
                    voters.push([a.key, b.key]);
                    depths.push(0.5 * (s + t));
                }
            }
        }
    }
    // 3. Cluster the votes.
    let r = match sigma {
        Some(k) if !depths.is_empty() => {
            depths.sort_by(f64::total_cmp);
            (k * depths[depths.len() / 2]).clamp(0.15, cfg.cluster_radius_m)
        }
        _ => cfg.cluster_radius_m,
    };
    let mut grid: HashMap<(i64, i64, i64), Vec<usize>> = HashMap::new();
    for (i, v) in votes.iter().enumerate() {
        grid.entry(cell(v, r)).or_default().push(i);
    }
    let neighbours = |p: &Vector3<f64>, consumed: &[bool]| -> Vec<usize> {
        let (cx, cy, cz) = cell(p, r);
        let mut out = Vec::new();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for dz in -1..=1 {
                    if let Some(list) = grid.get(&(cx + dx, cy + dy, cz + dz)) {
                        out.extend(
                            list.iter()
                                .copied()
                                .filter(|&k| !consumed[k] && (votes[k] - p).norm() <= r),
                        );
                    }
                }
            }
        }
        out
    };
    let none_consumed = vec![false; votes.len()];
    let mut order: Vec<(usize, usize)> = votes
        .iter()
        .enumerate()
        .map(|(i, v)| (neighbours(v, &none_consumed).len(), i))
        .collect();
    order.sort_unstable_by(|a, b| b.0.cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut consumed = vec![false; votes.len()];
    let mut seeds: Vec<(Vector3<f64>, usize)> = Vec::new();
    let mut seed_votes: Vec<Vec<usize>> = Vec::new();
    for &(count, i) in &order {
        if count < cfg.min_votes {
            break;
        }
        if consumed[i] {
            continue;
        }
        let mut centre = votes[i];
        let mut members = neighbours(&centre, &consumed);
        for _ in 0..3 {
            if members.is_empty() {
                break;
            }
            centre = members.iter().map(|&k| votes[k]).sum::<Vector3<f64>>() / members.len() as f64;
            members = neighbours(&centre, &consumed);
        }
        for &k in &members {
            consumed[k] = true;
        }
        if members.len() < cfg.min_votes {
            continue;
        }
        seeds.push((centre, members.len()));
        seed_votes.push(members);
    }
    // 4. Assign detections to seeds: first by the votes they cast into the seed's cluster (robust to attitude
    //    biases, which shift a pass's votes coherently), then, for keyframes that cast no vote, the nearest
    //    detection within `assign_gate_px` of the projected seed. A detection goes to the seed it supports most,
    //    one detection per (seed, keyframe).
    let mut candidates: Vec<(usize, f64, usize, usize, usize)> = Vec::new();
    for (si, vs) in seed_votes.iter().enumerate() {
        let mut tally: HashMap<(usize, usize), usize> = HashMap::new();
        for &v in vs {
            for key in voters[v] {
                *tally.entry(key).or_default() += 1;
            }
        }
        for ((fi, di), n) in tally {
            candidates.push((n, 0.0, si, fi, di));
        }
    }
    for (si, (seed, _)) in seeds.iter().enumerate() {
        for (fi, f) in frames.iter().enumerate() {
            let Some((px, _)) = project_with_jacobian(camera, &f.pose, seed) else {
                continue;
            };
            if f.pose.to_camera(seed).z < cfg.min_depth_m {
                continue;
            }
            for (di, det) in f.detections.iter().enumerate() {
                let e = (det - px).norm();
                if e <= assign_gate_px {
                    candidates.push((0, e, si, fi, di));
                }
            }
        }
    }
    candidates.sort_unstable_by(|a, b| {
        b.0.cmp(&a.0)
            .then(a.1.total_cmp(&b.1))
            .then((a.2, a.3, a.4).cmp(&(b.2, b.3, b.4)))
    });
    let mut seed_frame_taken: HashMap<(usize, usize), ()> = HashMap::new();
    let mut det_taken: HashMap<(usize, usize), ()> = HashMap::new();
    let mut members: Vec<Vec<(usize, usize)>> = vec![Vec::new(); seeds.len()];
    for &(_, _, si, fi, di) in &candidates {
        if seed_frame_taken.contains_key(&(si, fi)) || det_taken.contains_key(&(fi, di)) {
            continue;
        }
        seed_frame_taken.insert((si, fi), ());
        det_taken.insert((fi, di), ());
        members[si].push((fi, di));
    }
    // 5. Merge seeds of one spacer: passes flown in different directions see an attitude bias shift their
    //    votes apart, so nearby seeds with no keyframe in common are joined; of two nearby seeds that share
    //    keyframes, the weaker is dropped.
    let mut merged: Vec<MergedSeed> = Vec::new();
    for ((seed, n_votes), m) in seeds.iter().zip(members) {
        if m.is_empty() {
            continue;
        }
        match merged
            .iter_mut()
            .find(|t| (t.0 - seed).norm() < cfg.merge_radius_m)
        {
            Some(t) => {
                let shares = m.iter().any(|(f, _)| t.2.iter().any(|(g, _)| g == f));
                if !shares {
                    let w = (t.1 + n_votes) as f64;
                    t.0 = (t.0 * t.1 as f64 + seed * *n_votes as f64) / w;
                    t.1 += n_votes;
                    t.2.extend(m);
                }
            }
            None => merged.push((*seed, *n_votes, m)),
        }
    }
    // 6. Keep, locate on the ledger, order.
    let mut tracks = Vec::new();
    for (seed, n_votes, mut m) in merged {
        let seed = &seed;
        let n_votes = &n_votes;
        if m.len() < cfg.min_views.max(2) {
            continue;
        }
        m.sort_unstable();
        let Some(coord) = ledger.corridor_coord(seed, &corridor) else {
            continue;
        };
        tracks.push(Track {
            seed_m: *seed,
            span: coord.span,
            along_m: coord.along_m,
            votes: *n_votes,
            members: m,
        });
    }
    tracks.sort_by(|a, b| a.span.cmp(&b.span).then(a.along_m.total_cmp(&b.along_m)));
    let assigned: usize = tracks.iter().map(|t| t.members.len()).sum();
    let total: usize = frames.iter().map(|f| f.detections.len()).sum();
    Ok(Association {
        votes: votes.len(),
        seeds: seeds.len(),
        unassigned: total - assigned,
        tracks,
    })
}
