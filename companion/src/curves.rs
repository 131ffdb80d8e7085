//! The conductors as image curves: the onboard's centreline samples (`Conductors` packets, points where a
//! conductor crosses a scan line of a keyframe's image) turned into observations of the bundle adjustment.
//!
//! A sample says that *some* point of a sub-conductor projects there, not which one: it measures the
//! keyframe's attitude across the conductor's image, never along it. Each sample that falls near exactly one
//! of the projected sub-conductor curves of a first solve (its spans' reported curves, the bundle laid out by
//! [`bundle_offsets`] about them, the first solve's refined poses) becomes a [`ControlPoint`]: the curve's
//! point nearest the sample, free to slide along the conductor (σ [`CurveConfig::sigma_along_m`]) and held
//! across it to the first solve's curve within [`CurveConfig::sigma_across_m`], seen once at the sample's
//! pixel. A second solve with those control points ties every keyframe that sees a conductor — not only the
//! few that see a spacer at a time — to the conductors' curves (`docs/accuracy.md`, session 21). It holds
//! their yaw and roll; it does not hold their tilt, which is what moves the spacers' heights, not even with
//! the true curves in place of the first solve's (session 22), so it is off by default.
//!
//! Samples near two curves (sub-conductors that project within a few pixels of each other, ground wires and
//! roof edges near a conductor) are left out; sub-conductors that project onto each other within
//! [`CurveConfig::merge_px`] are one curve, their mean (the segmenter sees one line there).

use std::collections::HashMap;

use nalgebra::{Matrix3, Vector2, Vector3};
use sagscope_protocol::camera::CameraModel;
use serde::{Deserialize, Serialize};

use crate::geometry::Pose;
use crate::solve::{ControlPoint, RefinedPose};
use crate::span::SpanResult;
use crate::span::{SpanFrame, reported_curve};

/// How a bundle's sub-conductors sit about its centre, `(right, up)` metres in the plane across the span:
/// a twin bundle side by side, a quad bundle a square with horizontal sides, six on a circle of radius
/// `spacing_m`; any other count is one conductor at the centre. The sim builds its bundles with this layout.
pub fn bundle_offsets(subconductors: u32, spacing_m: f64) -> Vec<Vector2<f64>> {
    let h = spacing_m / 2.0;
    match subconductors {
        2 => vec![Vector2::new(-h, 0.0), Vector2::new(h, 0.0)],
        4 => vec![
            Vector2::new(-h, h),
            Vector2::new(h, h),
            Vector2::new(h, -h),
            Vector2::new(-h, -h),
        ],
        6 => (0..6u32)
            .map(|k| {
                let a = std::f64::consts::FRAC_PI_3 * f64::from(k);
                Vector2::new(spacing_m * a.cos(), spacing_m * a.sin())
            })
            .collect(),
        _ => vec![Vector2::zeros()],
    }
}

/// `[curves]`: whether and how the solve uses the conductor samples.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CurveConfig {
    /// Sub-conductors per phase bundle (0: the samples are stored but not used — the default).
    pub subconductors: u32,
    /// Distance between neighbouring sub-conductors, metres.
    pub bundle_spacing_m: f64,
    /// 1σ of a sample across the conductor's image, pixels.
    pub sigma_px: f64,
    /// 1σ of the first solve's curve across the conductor, metres.
    pub sigma_across_m: f64,
    /// 1σ along the conductor (the slide), metres.
    pub sigma_along_m: f64,
    /// A sample farther than this from every projected curve is left out, pixels.
    pub gate_px: f64,
    /// A sample is left out when a second curve lies within this of its distance to the nearest, pixels.
    pub ambiguity_px: f64,
    /// Sub-conductors that project within this of each other at the sample are one curve, pixels.
    pub merge_px: f64,
    /// No sample is placed this close (along the span) to a tower, where the bundle closes to its clamps and
    /// the tower's steel is, metres.
    pub tower_clearance_m: f64,
    /// Stations of the projected curves this far apart along the span, metres.
    pub station_step_m: f64,
    /// Remove the samples' mean offset from the first solve's curves per cell of a 4 × 4 grid over the image
    /// (the centreline sampler's bias, which the first solve's boresight does not hold).
    pub debias: bool,
}

impl Default for CurveConfig {
    fn default() -> Self {
        Self {
            subconductors: 0,
            bundle_spacing_m: 0.45,
            sigma_px: 1.0,
            sigma_across_m: 0.05,
            sigma_along_m: 20.0,
            gate_px: 2.5,
            ambiguity_px: 2.0,
            merge_px: 1.0,
            tower_clearance_m: 15.0,
            station_step_m: 2.0,
            debias: true,
        }
    }
}

impl CurveConfig {
    /// Whether the samples take part in the solve.
    pub fn enabled(&self) -> bool {
        self.subconductors > 0
    }

    /// The first setting that is not usable, with why.
    pub fn invalid(&self) -> Option<(&'static str, String)> {
        for (key, value) in [
            ("curves.bundle_spacing_m", self.bundle_spacing_m),
            ("curves.sigma_px", self.sigma_px),
            ("curves.sigma_across_m", self.sigma_across_m),
            ("curves.sigma_along_m", self.sigma_along_m),
            ("curves.gate_px", self.gate_px),
            ("curves.ambiguity_px", self.ambiguity_px),
            ("curves.merge_px", self.merge_px),
            ("curves.station_step_m", self.station_step_m),
        ] {
            if !(value.is_finite() && value > 0.0) {
                return Some((key, format!("{value} is not a positive number")));
            }
        }
        let c = self.tower_clearance_m;
        if !(c.is_finite() && c >= 0.0) {
            return Some((
                "curves.tower_clearance_m",
                format!("{c} is not a non-negative distance"),
            ));
        }
        if self.sigma_along_m <= self.sigma_across_m {
            return Some((
                "curves.sigma_along_m",
                format!("{} must exceed sigma_across_m", self.sigma_along_m),
            ));
        }
        None
    }
}

/// One centreline sample of a keyframe: an observed (distorted) pixel on a conductor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveSample {
    /// Observed pixel.
    pub pixel: Vector2<f64>,
}

/// The samples of one keyframe (its solve `seq`).
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframeSamples {
    /// The keyframe's solve sequence number.
    pub seq: u32,
    /// Its samples.
    pub samples: Vec<CurveSample>,
}

/// One phase's fitted centre curve over one span, in the world: a polyline of stations.
#[derive(Debug, Clone, PartialEq)]
pub struct PhaseCurve {
    /// Span index, from 1.
    pub span: u32,
    /// Phase name.
    pub phase: String,
    /// Bundle-centre points at the stations, ENU metres, from one tower's clearance to the other's.
    pub stations_m: Vec<Vector3<f64>>,
    /// Unit horizontal direction to the right of the span (along × up).
    pub right: Vector3<f64>,
    /// Unit direction of the bundle's "up" offsets (the plane's y axis).
    pub up: Vector3<f64>,
}

impl PhaseCurve {
    /// The reported curve of a span fit as stations `step_m` apart, `clearance_m` clear of both towers, or
    /// `None` without a reported curve or with nothing clear of the towers.
    pub fn from_span(
        span: u32,
        phase: &str,
        result: &SpanResult,
        clearance_m: f64,
        step_m: f64,
    ) -> Option<Self> {
        let curve = reported_curve(result)?;
        let SpanFrame {
            origin_enu_m,
            x_axis_enu,
            y_axis_enu,
            ..
        } = result.frame;
        let (o, x, y) = (
            Vector3::from(origin_enu_m),
            Vector3::from(x_axis_enu),
            Vector3::from(y_axis_enu),
        );
        let (lo, hi) = (clearance_m, result.span_length_m - clearance_m);
        if !(hi > lo && step_m > 0.0) {
            return None;
        }
        let n = ((hi - lo) / step_m).ceil() as usize;
        let stations_m: Vec<Vector3<f64>> = (0..=n)
            .map(|i| {
                let s = lo + (hi - lo) * i as f64 / n as f64;
                o + x * s + y * curve.eval(s)
            })
            .collect();
        let right = x.cross(&Vector3::z()).try_normalize(1e-9)?;
        stations_m
            .iter()
            .all(|p| p.iter().all(|v| v.is_finite()))
            .then(|| Self {
                span,
                phase: phase.to_owned(),
                stations_m,
                right,
                up: y,
            })
    }
}

/// What became of a survey's samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct CurveStats {
    /// Samples of keyframes with a refined pose.
    pub n_samples: usize,
    /// Samples made into control points.
    pub n_used: usize,
    /// Samples farther than the gate from every curve.
    pub n_off_curve: usize,
    /// Samples near two curves.
    pub n_ambiguous: usize,
}

/// One projected sub-conductor (or merged group) near a sample: distance and the 3D foot.
#[derive(Debug, Clone, Copy)]
struct Near {
    curve: usize,
    distance_px: f64,
    foot_px: Vector2<f64>,
    foot_m: Vector3<f64>,
    tangent: Vector3<f64>,
}

/// A sub-conductor's polyline projected into one keyframe: `(pixel, world point)` per station in front of
/// the camera, `None` where it is not.
type Projected = Vec<Option<(Vector2<f64>, Vector3<f64>)>>;

fn project_polyline(camera: &CameraModel, pose: &Pose, points: &[Vector3<f64>]) -> Projected {
    let margin = 0.1 * f64::from(camera.width_px.max(camera.height_px));
    points
        .iter()
        .map(|p| {
            let px = camera.project(&pose.to_camera(p))?;
            let inside = px.x > -margin
                && px.y > -margin
                && px.x < f64::from(camera.width_px) + margin
                && px.y < f64::from(camera.height_px) + margin;
            inside.then_some((px, *p))
        })
        .collect()
}

/// The nearest point to `q` of curve `curve`'s projected polyline.
fn nearest_on(projected: &Projected, q: &Vector2<f64>, curve: usize) -> Option<Near> {
    let mut best: Option<Near> = None;
    for w in projected.windows(2) {
        let (Some((a, pa)), Some((b, pb))) = (w[0], w[1]) else {
            continue;
        };
        let ab = b - a;
        let len2 = ab.norm_squared();
        if len2 <= f64::EPSILON {
            continue;
        }
        let t = ((q - a).dot(&ab) / len2).clamp(0.0, 1.0);
        let foot_px = a + ab * t;
        let distance_px = (foot_px - q).norm();
        if best.is_none_or(|n| distance_px < n.distance_px) {
            let Some(tangent) = (pb - pa).try_normalize(1e-9) else {
                continue;
            };
            best = Some(Near {
                curve,
                distance_px,
                foot_px,
                foot_m: pa + (pb - pa) * t,
                tangent,
            });
        }
    }
    best
}

/// The control points of a survey's samples on the curves of a first solve (see the module's notes), with
/// what became of the samples. Keyframes without a refined pose in `poses` are skipped uncounted.
pub fn control_points(
    samples: &[KeyframeSamples],
    poses: &[RefinedPose],
    camera: &CameraModel,
    curves: &[PhaseCurve],
    cfg: &CurveConfig,
) -> (Vec<ControlPoint>, CurveStats) {
    let offsets = bundle_offsets(cfg.subconductors, cfg.bundle_spacing_m);
    // Every sub-conductor of every phase curve as a world polyline.
    let subs: Vec<(usize, Vec<Vector3<f64>>)> = curves
        .iter()
        .enumerate()
        .flat_map(|(c, curve)| {
            offsets.iter().map(move |o| {
                let shift = curve.right * o.x + curve.up * o.y;
                (c, curve.stations_m.iter().map(|p| p + shift).collect())
            })
        })
        .collect();
    let pose_of: HashMap<u32, &RefinedPose> = poses.iter().map(|p| (p.seq, p)).collect();
    let cov_of = |t: &Vector3<f64>| {
        let tt = t * t.transpose();
        tt * cfg.sigma_along_m.powi(2) + (Matrix3::identity() - tt) * cfg.sigma_across_m.powi(2)
    };
    let mut stats = CurveStats::default();
    let mut out = Vec::new();
    let mut residuals: Vec<(usize, Vector2<f64>)> = Vec::new();
    for kf in samples {
        let Some(refined) = pose_of.get(&kf.seq) else {
            continue;
        };
        let pose = Pose {
            world_from_camera: refined.world_from_camera,
            centre_m: refined.centre_m,
        };
        let projected: Vec<(usize, Projected)> = subs
            .iter()
            .map(|(c, pts)| (*c, project_polyline(camera, &pose, pts)))
            .filter(|(_, p)| p.iter().filter(|v| v.is_some()).count() >= 2)
            .collect();
        for (i, s) in kf.samples.iter().enumerate() {
            if !s.pixel.iter().all(|v| v.is_finite()) {
                continue;
            }
            stats.n_samples += 1;
            let mut near: Vec<Near> = projected
                .iter()
                .filter_map(|(c, p)| nearest_on(p, &s.pixel, *c))
                .collect();
            near.sort_by(|a, b| a.distance_px.total_cmp(&b.distance_px));
            let Some(first) = near.first().copied() else {
                stats.n_off_curve += 1;
                continue;
            };
            if first.distance_px > cfg.gate_px + cfg.merge_px {
                stats.n_off_curve += 1;
                continue;
            }
            // Sub-conductors of the nearest phase that project onto each other here are one line.
            let (merged, rest): (Vec<Near>, Vec<Near>) = near.iter().partition(|n| {
                n.curve == first.curve && (n.foot_px - first.foot_px).norm() < cfg.merge_px
            });
            let k = merged.len() as f64;
            let foot = merged.iter().map(|n| n.foot_m).sum::<Vector3<f64>>() / k;
            let Some(tangent) = merged
                .iter()
                .map(|n| n.tangent)
                .sum::<Vector3<f64>>()
                .try_normalize(1e-9)
            else {
                continue;
            };
            let Some(foot_px) = camera.project(&pose.to_camera(&foot)) else {
                stats.n_off_curve += 1;
                continue;
            };
            let d = (foot_px - s.pixel).norm();
            if d > cfg.gate_px {
                stats.n_off_curve += 1;
                continue;
            }
            if rest
                .first()
                .is_some_and(|n| n.distance_px < first.distance_px + cfg.ambiguity_px)
            {
                stats.n_ambiguous += 1;
                continue;
            }
            stats.n_used += 1;
            let c = &curves[first.curve];
            out.push(ControlPoint {
                name: format!("span {} {} keyframe {} sample {i}", c.span, c.phase, kf.seq),
                position_m: foot,
                covariance_m2: cov_of(&tangent),
                sigma_px: cfg.sigma_px,
                observations: vec![(kf.seq, s.pixel)],
            });
            residuals.push((bias_cell(camera, &s.pixel), s.pixel - foot_px));
        }
    }
    if cfg.debias {
        let mut sum = [(Vector2::zeros(), 0usize); BIAS_GRID * BIAS_GRID];
        for (cell, r) in &residuals {
            sum[*cell].0 += r;
            sum[*cell].1 += 1;
        }
        for (cp, (cell, _)) in out.iter_mut().zip(&residuals) {
            let (total, n) = sum[*cell];
            if n >= MIN_BIAS_SAMPLES {
                cp.observations[0].1 -= total / n as f64;
            }
        }
    }
    (out, stats)
}

/// Cells per image side of the samples' bias field ([`CurveConfig::debias`]).
const BIAS_GRID: usize = 4;
/// Fewest samples of a cell for its bias to be removed.
const MIN_BIAS_SAMPLES: usize = 30;

/// The bias-field cell of an image point.
fn bias_cell(camera: &CameraModel, px: &Vector2<f64>) -> usize {
    let idx = |v: f64, size: u32| {
        ((v / f64::from(size.max(1))) * BIAS_GRID as f64).clamp(0.0, (BIAS_GRID - 1) as f64)
            as usize
    };
    idx(px.y, camera.height_px) * BIAS_GRID + idx(px.x, camera.width_px)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    /// The survey camera at half resolution, without distortion.
    fn camera() -> CameraModel {
        CameraModel {
            width_px: 1920,
            height_px: 1080,
            f_px: 1334.0,
            x0_px: 960.0,
            y0_px: 540.0,
            ..CameraModel::phantom4rtk().without_distortion()
        }
    }

    /// A level straight phase along +x at 30 m, seen from 15 m above and 60 m back, looking along it 35°
    /// down.
    fn scene() -> (PhaseCurve, RefinedPose) {
        let stations_m = (0..=100)
            .map(|i| Vector3::new(2.0 * f64::from(i), 0.0, 30.0))
            .collect();
        let curve = PhaseCurve {
            span: 1,
            phase: "M".into(),
            stations_m,
            right: Vector3::new(0.0, -1.0, 0.0),
            up: Vector3::z(),
        };
        // Optical axes: x right (−y world), y down, z forward (+x world) pitched 35° down.
        let level = UnitQuaternion::from_matrix(&Matrix3::new(
            0.0, 0.0, 1.0, //
            -1.0, 0.0, 0.0, //
            0.0, -1.0, 0.0,
        ));
        let pitch = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), -35f64.to_radians());
        let pose = RefinedPose {
            seq: 7,
            centre_m: Vector3::new(-20.0, 1.5, 45.0),
            world_from_camera: level * pitch,
        };
        (curve, pose)
    }

    fn pose_of(p: &RefinedPose) -> Pose {
        Pose {
            world_from_camera: p.world_from_camera,
            centre_m: p.centre_m,
        }
    }

    #[test]
    fn bundle_layouts() {
        assert_eq!(bundle_offsets(1, 0.45), vec![Vector2::zeros()]);
        let quad = bundle_offsets(4, 0.45);
        assert_eq!(quad.len(), 4);
        assert!(
            quad.iter()
                .all(|o| (o.x.abs() - 0.225).abs() < 1e-12 && (o.y.abs() - 0.225).abs() < 1e-12)
        );
        let six = bundle_offsets(6, 0.4);
        assert!(six.iter().all(|o| (o.norm() - 0.4).abs() < 1e-12));
    }

    #[test]
    fn a_sample_on_a_sub_conductor_becomes_a_control_point_on_it() {
        let (curve, pose) = scene();
        let cam = camera();
        let cfg = CurveConfig {
            subconductors: 2,
            ..CurveConfig::default()
        };
        // The right sub-conductor at x = 80 m, seen with 0.4 px of error.
        let on = Vector3::new(80.0, -0.225, 30.0);
        let px = cam.project(&pose_of(&pose).to_camera(&on)).unwrap() + Vector2::new(0.4, 0.0);
        let samples = [KeyframeSamples {
            seq: 7,
            samples: vec![
                CurveSample { pixel: px },
                CurveSample {
                    pixel: Vector2::new(100.0, 100.0),
                },
            ],
        }];
        let (cps, stats) = control_points(&samples, &[pose], &cam, &[curve], &cfg);
        assert_eq!(stats.n_samples, 2);
        assert_eq!(
            (stats.n_used, stats.n_off_curve, stats.n_ambiguous),
            (1, 1, 0)
        );
        let cp = &cps[0];
        assert_eq!(cp.observations, vec![(7, px)]);
        // On the right sub-conductor, near x = 80 m (the slide along it is free).
        assert!(
            (cp.position_m.y + 0.225).abs() < 0.01,
            "{:?}",
            cp.position_m
        );
        assert!((cp.position_m.z - 30.0).abs() < 0.01);
        assert!((cp.position_m.x - 80.0).abs() < 2.0);
        // Loose along the conductor, tight across it.
        let c = cp.covariance_m2;
        assert!((c[(0, 0)].sqrt() - 20.0).abs() < 1e-6);
        assert!((c[(1, 1)].sqrt() - 0.05).abs() < 1e-6 && (c[(2, 2)].sqrt() - 0.05).abs() < 1e-6);
    }

    #[test]
    fn a_sample_between_two_sub_conductors_or_without_a_pose_is_not_used() {
        let (curve, pose) = scene();
        let cam = camera();
        let cfg = CurveConfig {
            subconductors: 2,
            bundle_spacing_m: 0.3,
            ..CurveConfig::default()
        };
        // Midway between the two sub-conductors 0.3 m apart (≈ 4 px at 100 m): 2 px from both.
        let mid = Vector3::new(80.0, 0.0, 30.0);
        let px = cam.project(&pose_of(&pose).to_camera(&mid)).unwrap();
        let kf = |seq| KeyframeSamples {
            seq,
            samples: vec![CurveSample { pixel: px }],
        };
        let (cps, stats) =
            control_points(&[kf(7)], &[pose], &cam, std::slice::from_ref(&curve), &cfg);
        assert!(cps.is_empty());
        assert_eq!(stats.n_ambiguous, 1);
        let (cps, stats) = control_points(&[kf(8)], &[pose], &cam, &[curve], &cfg);
        assert!(cps.is_empty());
        assert_eq!(stats, CurveStats::default());
    }

    #[test]
    fn sub_conductors_that_project_onto_each_other_are_one_line() {
        let (curve, pose) = scene();
        let cam = camera();
        // A vertical pair 2 cm apart: within the merge distance of each other everywhere in view.
        let cfg = CurveConfig {
            subconductors: 4,
            bundle_spacing_m: 0.02,
            ..CurveConfig::default()
        };
        let px = cam
            .project(&pose_of(&pose).to_camera(&Vector3::new(60.0, 0.0, 30.0)))
            .unwrap();
        let samples = [KeyframeSamples {
            seq: 7,
            samples: vec![CurveSample { pixel: px }],
        }];
        let (cps, stats) = control_points(&samples, &[pose], &cam, &[curve], &cfg);
        assert_eq!(stats.n_used, 1, "{stats:?}");
        assert!((cps[0].position_m.y).abs() < 0.005 && (cps[0].position_m.z - 30.0).abs() < 0.005);
    }

    #[test]
    fn the_samples_mean_offset_from_the_curves_is_removed_per_image_cell() {
        let (curve, pose) = scene();
        let cam = camera();
        // 40 samples of the right sub-conductor between 78 and 82 m (one grid cell), all 0.8 px to the right.
        let exact: Vec<Vector2<f64>> = (0..40)
            .map(|k| {
                let on = Vector3::new(78.0 + 0.1 * f64::from(k), -0.225, 30.0);
                cam.project(&pose_of(&pose).to_camera(&on)).unwrap()
            })
            .collect();
        let samples = [KeyframeSamples {
            seq: 7,
            samples: exact
                .iter()
                .map(|p| CurveSample {
                    pixel: p + Vector2::new(0.8, 0.0),
                })
                .collect(),
        }];
        let offset = |debias| {
            let cfg = CurveConfig {
                subconductors: 2,
                debias,
                ..CurveConfig::default()
            };
            let (cps, stats) =
                control_points(&samples, &[pose], &cam, std::slice::from_ref(&curve), &cfg);
            assert_eq!(stats.n_used, 40);
            cps.iter()
                .zip(&exact)
                .map(|(c, e)| (c.observations[0].1 - e).x)
                .sum::<f64>()
                / 40.0
        };
        // Across the line only: the part of the offset along the (steep) image line stays.
        assert!((offset(false) - 0.8).abs() < 1e-9);
        assert!(offset(true).abs() < 0.1, "{}", offset(true));
    }

    #[test]
    fn settings_are_checked() {
        assert!(CurveConfig::default().invalid().is_none());
        assert!(!CurveConfig::default().enabled());
        let bad = CurveConfig {
            gate_px: f64::NAN,
            ..CurveConfig::default()
        };
        assert_eq!(bad.invalid().unwrap().0, "curves.gate_px");
        let bad = CurveConfig {
            sigma_along_m: 0.01,
            ..CurveConfig::default()
        };
        assert_eq!(bad.invalid().unwrap().0, "curves.sigma_along_m");
    }
}
