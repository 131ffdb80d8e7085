//! Span fits on synthetic spans: exact recovery without noise, bounded errors and honest 1σ with noise, the
//! parabola-vs-catenary closed form, swing, outliers, and the few/one-sided/insufficient cases.

use nalgebra::{Matrix3, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use sagscope_companion::span::curve::cosh_m1;
use sagscope_companion::span::{
    AttachHeight, AttachSource, Attachments, ConductorData, GroundModel, ModelKind, SharedError,
    SpanConfig, SpanError, SpanFlag, SpanPoint, SpanStatus, ThermalConfig, fit_span,
    fit_span_shared, isotropic_covariance,
};

/// A synthetic span: towers on a line at azimuth 30° from east, the conductor in a plane through the line,
/// swung by `swing_rad`, with in-plane height y(x) given by a catenary.
struct Scene {
    tower_a: Vector2<f64>,
    tower_b: Vector2<f64>,
    lateral_m: f64,
    swing_rad: f64,
    /// Catenary vertex and parameter in the plane's (x, y).
    x0_m: f64,
    y0_m: f64,
    c_m: f64,
}

impl Scene {
    fn new(length_m: f64, x0_m: f64, y0_m: f64, c_m: f64) -> Self {
        let az = 30.0_f64.to_radians();
        let a = Vector2::new(120.0, -40.0);
        Self {
            tower_a: a,
            tower_b: a + length_m * Vector2::new(az.cos(), az.sin()),
            lateral_m: 3.5,
            swing_rad: 0.0,
            x0_m,
            y0_m,
            c_m,
        }
    }
    fn length(&self) -> f64 {
        (self.tower_b - self.tower_a).norm()
    }
    fn u(&self) -> Vector3<f64> {
        let d = (self.tower_b - self.tower_a) / self.length();
        Vector3::new(d.x, d.y, 0.0)
    }
    fn n(&self) -> Vector3<f64> {
        Vector3::z().cross(&self.u())
    }
    fn e_y(&self) -> Vector3<f64> {
        self.swing_rad.cos() * Vector3::z() + self.swing_rad.sin() * self.n()
    }
    fn y(&self, x: f64) -> f64 {
        self.y0_m + self.c_m * cosh_m1((x - self.x0_m) / self.c_m)
    }
    fn enu(&self, x: f64, y: f64) -> Vector3<f64> {
        Vector3::new(self.tower_a.x, self.tower_a.y, 0.0)
            + self.lateral_m * self.n()
            + x * self.u()
            + y * self.e_y()
    }
    fn point(&self, id: u64, x: f64, sigma_m: f64) -> SpanPoint {
        SpanPoint {
            id,
            position_m: self.enu(x, self.y(x)),
            covariance_m2: isotropic_covariance(sigma_m),
        }
    }
    fn attach_up(&self, x: f64) -> f64 {
        self.enu(x, self.y(x)).z
    }
    fn attachments(&self, sigma_m: f64) -> Attachments {
        Attachments {
            a: Some(AttachHeight {
                up_m: self.attach_up(0.0),
                sigma_m,
            }),
            b: Some(AttachHeight {
                up_m: self.attach_up(self.length()),
                sigma_m,
            }),
            tower_a_xy_m: self.tower_a,
            tower_b_xy_m: self.tower_b,
        }
    }
    /// True engineering sag (in-plane, along y) by dense search, and the chord slope.
    fn true_sag(&self) -> (f64, f64) {
        let l = self.length();
        let (ya, yb) = (self.y(0.0), self.y(l));
        let m = (yb - ya) / l;
        let xs = self.x0_m + self.c_m * m.asinh();
        (ya + m * xs - self.y(xs), m)
    }
}

/// Spacer stations: `n` roughly even stations inside the span.
fn stations(l: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| l * (0.08 + 0.84 * i as f64 / (n - 1) as f64))
        .collect()
}

fn paper_like() -> Scene {
    // 400 m span, B 25 m higher than A, catenary parameter 1200 m (sag ≈ 16.7 m).
    let mut s = Scene::new(400.0, 0.0, 0.0, 1200.0);
    let l = s.length();
    // Choose x0 so that y(L) − y(0) = 25 m, y(0) = 40 m.
    let target = 25.0;
    let (mut lo, mut hi) = (-2000.0, 2000.0);
    for _ in 0..200 {
        let mid: f64 = 0.5 * (lo + hi);
        s.x0_m = mid;
        let d = s.y(l) - s.y(0.0);
        if d > target { lo = mid } else { hi = mid }
    }
    s.y0_m = 0.0;
    s.y0_m = 40.0 - s.y(0.0);
    s
}

#[test]
fn noiseless_inclined_catenary_is_recovered_exactly() {
    let s = paper_like();
    let pts: Vec<SpanPoint> = stations(s.length(), 8)
        .iter()
        .enumerate()
        .map(|(i, &x)| s.point(i as u64, x, 0.03))
        .collect();
    let r = fit_span(&pts, &s.attachments(0.05), &SpanConfig::default(), None).unwrap();
    assert_eq!(r.status, SpanStatus::Ok, "{:?}", r.flags);
    assert_eq!(r.reported_model, Some(ModelKind::Catenary));
    let cat = r.catenary.unwrap();
    assert!((cat.params[0] - s.x0_m).abs() < 1e-6, "{:?}", cat.params);
    assert!((cat.params[1] - s.y0_m).abs() < 1e-6);
    assert!((cat.params[2] - s.c_m).abs() < 1e-5);
    let (sag, m) = s.true_sag();
    assert!(sag > 15.0 && sag < 18.0, "{sag}");
    assert!((r.sag_m.unwrap() - sag).abs() < 1e-6);
    // Perpendicular (paper's) sag = sag · cos β (β = atan(25/400) ≈ 3.6° here).
    let cos_beta = 1.0 / (1.0 + m * m).sqrt();
    assert!((cat.sag.perp_sag_m - sag * cos_beta).abs() < 1e-6);
    assert!((cat.sag.chord_slope_deg - m.atan().to_degrees()).abs() < 1e-9);
    // Low point at the vertex, inside the span.
    assert!(cat.sag.low_point.inside_span);
    assert!((cat.sag.low_point.x_m - s.x0_m).abs() < 1e-6);
    assert!(cat.rms_residual_m < 1e-7);
    assert!(r.frame.swing_angle_deg.abs() < 1e-6);
    // The parabola cannot be exact on a catenary, but is within a few cm here.
    let par = r.parabola.unwrap();
    assert!((par.sag.sag_m - sag).abs() < 0.05, "{}", par.sag.sag_m);
}

#[test]
fn noiseless_parabola_is_recovered_exactly() {
    // Fit a parabola to points from a parabola: y = 30 + 0.02 x − 4e-4 x(L − x)... written as a0 + a1 x + a2 x².
    let s = Scene::new(360.0, 0.0, 0.0, 1.0e9);
    let (a0, a1, a2) = (30.0, -0.05, 1.0e-4);
    let l = s.length();
    let mut pts: Vec<SpanPoint> = stations(l, 7)
        .iter()
        .enumerate()
        .map(|(i, &x)| SpanPoint {
            id: i as u64,
            position_m: s.enu(x, a0 + a1 * x + a2 * x * x),
            covariance_m2: isotropic_covariance(0.05),
        })
        .collect();
    pts.reverse(); // input order must not matter
    let att = Attachments {
        a: Some(AttachHeight {
            up_m: a0,
            sigma_m: 0.05,
        }),
        b: Some(AttachHeight {
            up_m: a0 + a1 * l + a2 * l * l,
            sigma_m: 0.05,
        }),
        tower_a_xy_m: s.tower_a,
        tower_b_xy_m: s.tower_b,
    };
    let r = fit_span(&pts, &att, &SpanConfig::default(), None).unwrap();
    let p = r.parabola.unwrap();
    assert!((p.params[0] - a0).abs() < 1e-8, "{:?}", p.params);
    assert!((p.params[1] - a1).abs() < 1e-10);
    assert!((p.params[2] - a2).abs() < 1e-12);
    // Parabola: the largest chord distance is at mid-span and equals a2 L²/4.
    assert!((p.sag.sag_m - a2 * l * l / 4.0).abs() < 1e-7);
    assert!((p.sag.sag_x_m - l / 2.0).abs() < 1e-6);
    assert!((p.sag.midspan_sag_m - p.sag.sag_m).abs() < 1e-9);
}

#[test]
fn noisy_fits_are_within_bounds_and_sigma_is_honest() {
    let s = paper_like();
    let (truth, _) = s.true_sag();
    let sigma = 0.10;
    let noise = Normal::new(0.0, sigma).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let trials = 120;
    let mut errs = Vec::new();
    let mut sigmas = Vec::new();
    for t in 0..trials {
        let pts: Vec<SpanPoint> = stations(s.length(), 8)
            .iter()
            .enumerate()
            .map(|(i, &x)| {
                let mut p = s.point(i as u64, x, sigma);
                p.position_m += Vector3::new(
                    noise.sample(&mut rng),
                    noise.sample(&mut rng),
                    noise.sample(&mut rng),
                );
                p
            })
            .collect();
        let r = fit_span(&pts, &s.attachments(0.05), &SpanConfig::default(), None).unwrap();
        let sag = r.sag_m.unwrap();
        errs.push(sag - truth);
        sigmas.push(r.sigma_m.unwrap());
        assert!((sag - truth).abs() < 0.5, "trial {t}: {sag} vs {truth}");
    }
    let rms = (errs.iter().map(|e| e * e).sum::<f64>() / trials as f64).sqrt();
    let mean_sigma = sigmas.iter().sum::<f64>() / trials as f64;
    let bias = errs.iter().sum::<f64>() / trials as f64;
    assert!(rms > 0.0 && rms < 0.15, "rms {rms}");
    assert!(
        bias.abs() < 3.0 * rms / (trials as f64).sqrt() + 0.01,
        "bias {bias}"
    );
    // The propagated 1σ matches the scatter of the errors (within sampling and robust-weighting slack).
    let ratio = rms / mean_sigma;
    eprintln!("noisy: rms {rms:.4} m, mean σ {mean_sigma:.4} m, bias {bias:+.4} m");
    assert!(
        ratio > 0.75 && ratio < 1.35,
        "rms {rms} vs mean σ {mean_sigma}"
    );
    let within = errs
        .iter()
        .zip(&sigmas)
        .filter(|(e, s)| e.abs() <= 2.0 * **s)
        .count();
    assert!(
        within as f64 >= 0.88 * trials as f64,
        "{within}/{trials} within 2σ"
    );
}

/// Closed form for a level span of length L and catenary parameter c. Expanding
/// y = c(cosh(t/c) − 1) = t²/(2c) + t⁴/(24c³) + … about mid-span (t ∈ [−L/2, L/2]):
/// - the catenary's sag exceeds that of the parabola with the same tension (t²/(2c), sag L²/(8c)) by
///   L⁴/(384c³) to leading order;
/// - a least-squares parabola through the two supports (pinned) and densely, uniformly sampled catenary
///   points absorbs the quartic term t⁴/(24c³) as γ t² + const with γ = (8/7)·(L/2)²/(24c³) (the ratio of
///   ∫(t²−h²)²(t²+h²) to ∫(t²−h²)² over [−h, h] is 8h²/7), so its sag exceeds the catenary's by
///   (1/7)·(L/2)⁴/(24c³) = L⁴/(2688c³).
#[test]
fn parabola_vs_catenary_on_a_long_deep_span_matches_the_closed_form() {
    let l = 1000.0;
    let c = 2000.0; // sag ≈ 62.7 m
    let s = Scene::new(l, l / 2.0, 20.0, c);
    let pts: Vec<SpanPoint> = (1..2000)
        .map(|i| s.point(i, l * i as f64 / 2000.0, 0.05))
        .collect();
    let cfg = SpanConfig {
        min_sigma_m: 1e-6,
        ..SpanConfig::default()
    };
    let r = fit_span(&pts, &s.attachments(1e-6), &cfg, None).unwrap();
    let cat = r.catenary.unwrap().sag.sag_m;
    let par = r.parabola.unwrap().sag.sag_m;
    let exact = c * cosh_m1(l / (2.0 * c));
    assert!((cat - exact).abs() < 1e-6, "{cat} vs {exact}");
    let same_tension_gap = exact - l * l / (8.0 * c);
    let expect_gap = l.powi(4) / (384.0 * c.powi(3));
    assert!(
        (same_tension_gap / expect_gap - 1.0).abs() < 0.01,
        "{same_tension_gap} vs {expect_gap}"
    );
    let lsq_gap = par - cat;
    eprintln!(
        "closed form: LSQ parabola − catenary {lsq_gap:.5} m (L⁴/2688c³ = {:.5} m)",
        l.powi(4) / (2688.0 * c.powi(3))
    );
    let expect_lsq = l.powi(4) / (2688.0 * c.powi(3));
    assert!(expect_lsq > 0.04, "deep span: {expect_lsq}");
    assert!(
        (lsq_gap / expect_lsq - 1.0).abs() < 0.05,
        "LSQ parabola − catenary = {lsq_gap} m, closed form {expect_lsq} m"
    );
}

#[test]
fn swing_angle_is_estimated_and_sag_is_in_the_swung_plane() {
    let mut s = paper_like();
    s.swing_rad = 20.0_f64.to_radians();
    let pts: Vec<SpanPoint> = stations(s.length(), 8)
        .iter()
        .enumerate()
        .map(|(i, &x)| s.point(i as u64, x, 0.03))
        .collect();
    let r = fit_span(&pts, &s.attachments(0.05), &SpanConfig::default(), None).unwrap();
    assert!(
        (r.frame.swing_angle_deg - 20.0).abs() < 1e-6,
        "{:?}",
        r.frame
    );
    assert!(r.frame.plane_rms_m < 1e-8);
    let (sag, _) = s.true_sag();
    assert!((r.sag_m.unwrap() - sag).abs() < 1e-6);
    // Without swing estimation the vertical plane misreads the sag by about cos φ.
    let cfg = SpanConfig {
        fit_swing: false,
        ..SpanConfig::default()
    };
    let v = fit_span(&pts, &s.attachments(0.05), &cfg, None).unwrap();
    assert!(v.flags.contains(&SpanFlag::SwingNotEstimated));
    assert!((v.sag_m.unwrap() - sag).abs() > 0.5, "{}", v.sag_m.unwrap());
}

#[test]
fn outlier_is_flagged_kept_and_does_not_bias_the_sag() {
    let s = paper_like();
    let mut pts: Vec<SpanPoint> = stations(s.length(), 9)
        .iter()
        .enumerate()
        .map(|(i, &x)| s.point(100 + i as u64, x, 0.05))
        .collect();
    pts[4].position_m.z -= 2.0;
    let r = fit_span(&pts, &s.attachments(0.05), &SpanConfig::default(), None).unwrap();
    assert!(r.flags.contains(&SpanFlag::Outliers));
    assert_eq!(r.points.len(), 9, "flagged, not dropped");
    let flagged: Vec<u64> = r
        .points
        .iter()
        .filter(|p| p.outlier)
        .map(|p| p.id)
        .collect();
    assert_eq!(flagged, vec![104]);
    let (sag, _) = s.true_sag();
    assert!(
        (r.sag_m.unwrap() - sag).abs() < 1e-3,
        "{} vs {sag}",
        r.sag_m.unwrap()
    );
    // A plain least-squares fit would have been pulled by decimetres.
    let cfg = SpanConfig {
        outlier_sigma: f64::INFINITY,
        huber_k: f64::INFINITY,
        ..SpanConfig::default()
    };
    let plain = fit_span(&pts, &s.attachments(0.05), &cfg, None).unwrap();
    assert!((plain.sag_m.unwrap() - sag).abs() > 0.1);
}

#[test]
fn few_spacers_one_sided_and_insufficient_are_reported_honestly() {
    let s = paper_like();
    let l = s.length();
    let (sag, _) = s.true_sag();
    // Two spacers and both attachments: fitted, flagged.
    let two = [s.point(1, 0.3 * l, 0.05), s.point(2, 0.7 * l, 0.05)];
    let r = fit_span(&two, &s.attachments(0.05), &SpanConfig::default(), None).unwrap();
    assert_eq!(r.status, SpanStatus::FewSpacers);
    assert!((r.sag_m.unwrap() - sag).abs() < 0.1);
    assert!(r.sigma_m.unwrap() > 0.0);

    // Spacers on one side only, no ledger heights: flagged one-sided, attachments estimated, and the
    // reported 1σ is much larger than with spacers on both sides.
    let att_unknown = Attachments {
        a: None,
        b: None,
        ..s.attachments(0.05)
    };
    let left: Vec<SpanPoint> = (0..6)
        .map(|i| s.point(i, l * (0.05 + 0.07 * i as f64), 0.05))
        .collect();
    let r1 = fit_span(&left, &att_unknown, &SpanConfig::default(), None).unwrap();
    assert_eq!(r1.status, SpanStatus::OneSided);
    assert!(r1.flags.contains(&SpanFlag::AttachBEstimated));
    assert_eq!(r1.attach_b.unwrap().source, AttachSource::Estimated);
    let both: Vec<SpanPoint> = stations(l, 6)
        .iter()
        .enumerate()
        .map(|(i, &x)| s.point(i as u64, x, 0.05))
        .collect();
    let r2 = fit_span(&both, &att_unknown, &SpanConfig::default(), None).unwrap();
    assert_eq!(r2.status, SpanStatus::Ok);
    assert!(r1.sigma_m.unwrap() > 3.0 * r2.sigma_m.unwrap());
    // Estimated attachments agree with the truth within their own uncertainty (noiseless data: exact up to
    // the parabola-vs-catenary model error, which is nil for the catenary).
    let ea = r2.attach_a.unwrap();
    let true_a = s.enu(0.0, s.y(0.0));
    assert!((ea.position_enu_m[2] - true_a.z).abs() < 1e-4, "{ea:?}");
    assert!(ea.sigma_m > 0.0);

    // One spacer and no heights: nothing to fit, says so.
    let one = [s.point(1, 0.5 * l, 0.05)];
    let r3 = fit_span(&one, &att_unknown, &SpanConfig::default(), None).unwrap();
    assert_eq!(r3.status, SpanStatus::Insufficient);
    assert!(r3.sag_m.is_none() && r3.parabola.is_none() && !r3.notes.is_empty());
    // No spacers at all, ledger heights only: still no curve.
    let r4 = fit_span(&[], &s.attachments(0.05), &SpanConfig::default(), None).unwrap();
    assert_eq!(r4.status, SpanStatus::Insufficient);
    assert!(r4.attach_a.is_some());
}

#[test]
fn bad_input_is_an_error_not_a_panic() {
    let s = paper_like();
    let mut p = s.point(9, 100.0, 0.05);
    p.position_m.x = f64::NAN;
    assert_eq!(
        fit_span(&[p], &s.attachments(0.05), &SpanConfig::default(), None),
        Err(SpanError::NonFinitePoint { id: 9 })
    );
    let mut att = s.attachments(0.05);
    att.tower_b_xy_m = att.tower_a_xy_m;
    assert!(matches!(
        fit_span(&[], &att, &SpanConfig::default(), None),
        Err(SpanError::DegenerateTowers { .. })
    ));
    let mut q = s.point(1, 100.0, 0.05);
    q.covariance_m2 = Matrix3::zeros(); // zero covariance is floored, not a division by zero
    let pts: Vec<SpanPoint> = (0..5).map(|i| SpanPoint { id: i, ..q }).collect();
    let r = fit_span(&pts, &s.attachments(0.05), &SpanConfig::default(), None).unwrap();
    assert!(r.sag_m.is_none_or(f64::is_finite));
}

#[test]
fn clearance_and_temperature_come_with_the_fit() {
    let s = paper_like();
    let pts: Vec<SpanPoint> = stations(s.length(), 8)
        .iter()
        .enumerate()
        .map(|(i, &x)| s.point(i as u64, x, 0.05))
        .collect();
    // Flat ground 4 m below ENU zero, a grid covering the corridor.
    let mut g = Vec::new();
    for i in -10..60 {
        for j in -10..60 {
            g.push(Vector3::new(i as f64 * 10.0, j as f64 * 10.0, -4.0));
        }
    }
    let ground = GroundModel::from_enu_points(g).unwrap();
    let cfg = SpanConfig {
        thermal: Some(ThermalConfig {
            conductor: Some(ConductorData {
                weight_n_per_m: 15.97,
                area_m2: 468.5e-6,
                modulus_pa: 70e9,
                expansion_per_k: 19e-6,
            }),
            conductor_temp_c: Some(25.0),
            reference_temp_c: 15.0,
            max_design_temp_c: 80.0,
        }),
        ..SpanConfig::default()
    };
    let r = fit_span(&pts, &s.attachments(0.05), &cfg, Some(&ground)).unwrap();
    let c = r.clearance.unwrap();
    let low = s.enu(s.x0_m, s.y0_m).z;
    assert!(
        (c.min_clearance_m - (low + 4.0)).abs() < 0.01,
        "{} vs {}",
        c.min_clearance_m,
        low + 4.0
    );
    assert!(c.ground_profile.len() > 100);
    let t = r.thermal.unwrap();
    assert!(t.possible);
    assert!(t.at_max_design.unwrap().sag_m > r.sag_m.unwrap());
    assert!(t.at_reference.unwrap().sag_m < r.sag_m.unwrap());
}

/// The points with independent noise on every axis and all risen by `up`.
fn noisy_and_risen(
    pts: &[SpanPoint],
    rng: &mut ChaCha8Rng,
    noise: &Normal<f64>,
    up: f64,
) -> Vec<SpanPoint> {
    pts.iter()
        .map(|p| SpanPoint {
            position_m: p.position_m
                + Vector3::new(noise.sample(rng), noise.sample(rng), noise.sample(rng) + up),
            ..*p
        })
        .collect()
}

/// Errors the spacers share (a slow attitude bias moves a span's spacers together) widen the sag's σ and leave
/// the sag alone: a 5 cm common rise of every spacer adds exactly the sag change that rise makes, in
/// quadrature; with such rises drawn at random on top of independent point noise the reported σ is honest
/// (RMS of error/σ ≈ 1 over 400 seeded trials), and without them it is far too small.
#[test]
fn shared_errors_widen_the_sigma_and_leave_the_sag() {
    let s = paper_like();
    let cfg = SpanConfig::default();
    let attach = s.attachments(0.01);
    let xs = stations(s.length(), 8);
    let pts: Vec<SpanPoint> = xs
        .iter()
        .enumerate()
        .map(|(i, &x)| s.point(i as u64, x, 0.02))
        .collect();
    let rise = SharedError {
        shifts_m: vec![Vector3::z() * 0.05; pts.len()],
        in_point_covariance: false,
    };
    let plain = fit_span(&pts, &attach, &cfg, None).unwrap();
    let shared = fit_span_shared(&pts, std::slice::from_ref(&rise), &attach, &cfg, None).unwrap();
    let (a, b) = (plain.catenary.unwrap().sag, shared.catenary.unwrap().sag);
    assert!((a.sag_m - b.sag_m).abs() < 1e-9, "the fit moved");
    let raised: Vec<SpanPoint> = pts
        .iter()
        .map(|p| SpanPoint {
            position_m: p.position_m + Vector3::z() * 0.05,
            ..*p
        })
        .collect();
    let moved = fit_span(&raised, &attach, &cfg, None)
        .unwrap()
        .catenary
        .unwrap()
        .sag;
    let change = (moved.sag_m - a.sag_m).abs();
    println!(
        "σ {:.4} m alone, shared part {:.4} m (a 5 cm rise moves the sag {change:.4} m), total {:.4} m",
        a.sag_sigma_m, b.shared_sigma_m, b.sag_sigma_m
    );
    assert!(change > 0.04, "{change}");
    assert!((b.shared_sigma_m - change).abs() < 0.02 * change);
    let quad = (a.sag_sigma_m.powi(2) + b.shared_sigma_m.powi(2)).sqrt();
    assert!((b.sag_sigma_m - quad).abs() < 1e-3 * quad);
    assert_eq!(a.shared_sigma_m, 0.0);

    // Honest σ: common rises of N(0, 5 cm) on top of 2 cm of independent noise.
    let mut rng = ChaCha8Rng::seed_from_u64(2533);
    let common = Normal::new(0.0, 0.05).unwrap();
    let noise = Normal::new(0.0, 0.02).unwrap();
    let truth = s.true_sag().0;
    let (mut z_shared, mut z_plain) = (0.0, 0.0);
    let trials = 400;
    for _ in 0..trials {
        let up = common.sample(&mut rng);
        let noisy = noisy_and_risen(&pts, &mut rng, &noise, up);
        let with = fit_span_shared(&noisy, std::slice::from_ref(&rise), &attach, &cfg, None)
            .unwrap()
            .catenary
            .unwrap()
            .sag;
        z_shared += ((with.sag_m - truth) / with.sag_sigma_m).powi(2);
        z_plain += ((with.sag_m - truth) / a.sag_sigma_m).powi(2);
    }
    let (z_shared, z_plain) = (
        (z_shared / trials as f64).sqrt(),
        (z_plain / trials as f64).sqrt(),
    );
    println!("RMS error/σ: {z_shared:.3} with the shared error, {z_plain:.3} without");
    assert!((0.85..1.15).contains(&z_shared), "{z_shared}");
    assert!(z_plain > 1.8, "{z_plain}");

    // A shared error must give one finite shift per point.
    let short = SharedError {
        shifts_m: vec![Vector3::z(); pts.len() - 1],
        in_point_covariance: false,
    };
    assert!(matches!(
        fit_span_shared(&pts, &[short], &attach, &cfg, None),
        Err(SpanError::BadSharedError { .. })
    ));
    let nan = SharedError {
        shifts_m: vec![Vector3::new(f64::NAN, 0.0, 0.0); pts.len()],
        in_point_covariance: false,
    };
    assert!(matches!(
        fit_span_shared(&pts, &[nan], &attach, &cfg, None),
        Err(SpanError::BadSharedError { .. })
    ));
}

/// With `shared_errors_in_fit` the shared errors are fitted with the curve (generalised least squares):
/// a common rise of the spacers with the attachments fixed is told from a sag change by its shape (a sag
/// change moves the spacers near the towers less than mid-span ones). Over 400 seeded trials of a
/// N(0, 10 cm) rise on 2 cm of independent noise the sag comes out closer than with the shared error in
/// the σ only, and its σ (smaller) is still honest. A shared error of zero size leaves the fit as without
/// one (the full-weight path against the diagonal one).
#[test]
fn shared_errors_in_the_fit_tell_a_common_rise_from_a_sag_change() {
    let s = paper_like();
    let held = SpanConfig::default();
    let gls = SpanConfig {
        shared_errors_in_fit: true,
        ..SpanConfig::default()
    };
    let attach = s.attachments(0.01);
    let pts: Vec<SpanPoint> = stations(s.length(), 8)
        .iter()
        .enumerate()
        .map(|(i, &x)| s.point(i as u64, x, 0.02))
        .collect();
    let rise = SharedError {
        shifts_m: vec![Vector3::z() * 0.10; pts.len()],
        in_point_covariance: false,
    };
    let none = SharedError {
        shifts_m: vec![Vector3::zeros(); pts.len()],
        in_point_covariance: false,
    };
    let a = fit_span(&pts, &attach, &held, None).unwrap();
    let b = fit_span_shared(&pts, std::slice::from_ref(&none), &attach, &gls, None).unwrap();
    assert!((a.sag_m.unwrap() - b.sag_m.unwrap()).abs() < 1e-9);
    assert!((a.sigma_m.unwrap() - b.sigma_m.unwrap()).abs() < 1e-9);
    assert!(b.catenary.unwrap().sag.shared_sigma_m < 1e-6);

    let mut rng = ChaCha8Rng::seed_from_u64(2534);
    let common = Normal::new(0.0, 0.10).unwrap();
    let noise = Normal::new(0.0, 0.02).unwrap();
    let truth = s.true_sag().0;
    let (mut e_held, mut e_gls, mut z_held, mut z_gls, mut sig_gls) = (0.0, 0.0, 0.0, 0.0, 0.0);
    let trials = 400;
    for _ in 0..trials {
        let up = common.sample(&mut rng);
        let noisy = noisy_and_risen(&pts, &mut rng, &noise, up);
        let fit = |cfg: &SpanConfig| {
            fit_span_shared(&noisy, std::slice::from_ref(&rise), &attach, cfg, None)
                .unwrap()
                .catenary
                .unwrap()
                .sag
        };
        let (h, g) = (fit(&held), fit(&gls));
        e_held += (h.sag_m - truth).powi(2);
        e_gls += (g.sag_m - truth).powi(2);
        z_held += ((h.sag_m - truth) / h.sag_sigma_m).powi(2);
        z_gls += ((g.sag_m - truth) / g.sag_sigma_m).powi(2);
        sig_gls += g.sag_sigma_m;
        assert!(g.shared_sigma_m > 0.0 && g.shared_sigma_m < g.sag_sigma_m);
    }
    let n = trials as f64;
    let (e_held, e_gls) = ((e_held / n).sqrt(), (e_gls / n).sqrt());
    let (z_held, z_gls) = ((z_held / n).sqrt(), (z_gls / n).sqrt());
    println!(
        "RMS sag error: {e_held:.4} m with the shared error in the σ only, {e_gls:.4} m fitted \
         (mean σ {:.4} m); RMS error/σ {z_held:.3} and {z_gls:.3}",
        sig_gls / n
    );
    assert!(e_gls < 0.8 * e_held, "{e_gls} vs {e_held}");
    assert!((0.85..1.15).contains(&z_gls), "{z_gls}");
    assert!((0.85..1.15).contains(&z_held), "{z_held}");
}

/// Shared errors that the points' covariances already hold (the adjustment's marginal covariances include its
/// pose errors, `SharedError::in_point_covariance`) are counted once: each point's covariance is its own 2 cm
/// plus 6 cm of height error of its own and a 2 cm rise common to all, those two given as shared errors as well
/// (one per point and the common one, as the adjustment's eigen-decomposition gives them); the sag's σ is
/// honest over 400 seeded trials, held in the σ or fitted (GLS) alike; counted twice (the flag off) it is too
/// large.
#[test]
fn a_shared_error_held_in_the_point_covariances_is_counted_once() {
    let s = paper_like();
    let attach = s.attachments(0.01);
    let (rise_m, own_up_m) = (0.02, 0.06);
    let pts: Vec<SpanPoint> = stations(s.length(), 8)
        .iter()
        .enumerate()
        .map(|(i, &x)| {
            let mut p = s.point(i as u64, x, 0.02);
            p.covariance_m2[(2, 2)] += rise_m * rise_m + own_up_m * own_up_m;
            p
        })
        .collect();
    let errors = |held: bool| -> Vec<SharedError> {
        let one = |i: usize| SharedError {
            shifts_m: (0..pts.len())
                .map(|j| Vector3::z() * if i == j { own_up_m } else { 0.0 })
                .collect(),
            in_point_covariance: held,
        };
        (0..pts.len())
            .map(one)
            .chain(std::iter::once(SharedError {
                shifts_m: vec![Vector3::z() * rise_m; pts.len()],
                in_point_covariance: held,
            }))
            .collect()
    };
    let gls = SpanConfig {
        shared_errors_in_fit: true,
        ..SpanConfig::default()
    };
    let cases = [
        ("held once", SpanConfig::default(), errors(true)),
        ("held once, fitted", gls, errors(true)),
        ("counted twice", SpanConfig::default(), errors(false)),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(2535);
    let common = Normal::new(0.0, rise_m).unwrap();
    let own_up = Normal::new(0.0, own_up_m).unwrap();
    let noise = Normal::new(0.0, 0.02).unwrap();
    let truth = s.true_sag().0;
    let trials = 400;
    let mut z = [0.0; 3];
    for _ in 0..trials {
        let up = common.sample(&mut rng);
        let noisy: Vec<SpanPoint> = noisy_and_risen(&pts, &mut rng, &noise, up)
            .into_iter()
            .map(|mut p| {
                p.position_m.z += own_up.sample(&mut rng);
                p
            })
            .collect();
        for ((_, cfg, e), z) in cases.iter().zip(z.iter_mut()) {
            let sag = fit_span_shared(&noisy, e, &attach, cfg, None)
                .unwrap()
                .catenary
                .unwrap()
                .sag;
            *z += ((sag.sag_m - truth) / sag.sag_sigma_m).powi(2);
        }
    }
    let z = z.map(|v| (v / trials as f64).sqrt());
    for ((name, _, _), z) in cases.iter().zip(&z) {
        println!("{name}: RMS error/σ {z:.3}");
    }
    assert!((0.85..1.15).contains(&z[0]), "{}", z[0]);
    assert!((0.85..1.15).contains(&z[1]), "{}", z[1]);
    assert!(z[2] < 0.88, "{}", z[2]);
}
