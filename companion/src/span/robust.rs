//! Robust weighted least squares of the two curve models to 2D observations with covariances.
//!
//! Each observation carries a 2×2 covariance of (x, y); the residual y − f(x) then has the effective variance
//! `σ_yy − 2 f' σ_xy + f'² σ_xx` (errors in x count through the curve's slope). The robust loop is iteratively
//! reweighted least squares with Huber weights on the normalised residual `z = r/σ_eff`, scaled by
//! `max(1, 1.4826·median|z|)` when there are enough points; a spacer with `|z|` above `outlier_sigma` times that
//! scale gets weight zero and is flagged (it stays in the report). Attachment observations are never
//! down-weighted. The parabola is solved linearly (in a scaled abscissa for conditioning), the catenary by
//! Levenberg–Marquardt from the parabola's vertex and curvature.

use nalgebra::{Matrix2, Matrix3, Vector3};

use super::curve::Curve;
use super::types::{ModelKind, SpanConfig};

/// One 2D observation of the curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Station, m.
    pub x_m: f64,
    /// Height in the plane, m.
    pub y_m: f64,
    /// Covariance of (x, y), m².
    pub covariance_m2: Matrix2<f64>,
    /// A spacer (may be flagged) rather than a known attachment (never flagged).
    pub spacer: bool,
}

/// The outcome of a robust fit.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustFit {
    /// Fitted curve.
    pub curve: Curve,
    /// Parameter covariance (JᵀWJ)⁻¹ with the final weights.
    pub covariance: Matrix3<f64>,
    /// Final robust weight per observation (0 = outlier).
    pub robust_weight: Vec<f64>,
    /// Outlier flag per observation.
    pub outlier: Vec<bool>,
    /// Residual y − f(x) per observation.
    pub residual_m: Vec<f64>,
    /// RMS residual of the inlying spacers (all inliers if there are no spacers), m.
    pub rms_m: f64,
    /// Weighted χ² per degree of freedom, when there are more used points than parameters.
    pub chi2_reduced: Option<f64>,
    /// Observations with non-zero weight.
    pub n_used: usize,
    /// Robust iterations taken.
    pub iterations: usize,
}

/// Fit `kind` robustly to `obs`. `init` seeds the catenary (required for it; ignored for the parabola).
/// Returns `None` when the data cannot determine the model (fewer than 3 usable points, no x spread, a
/// singular system, a non-convex curve for the catenary, or divergence).
pub fn fit_robust(
    kind: ModelKind,
    obs: &[Observation],
    init: Option<&Curve>,
    cfg: &SpanConfig,
) -> Option<RobustFit> {
    if obs.len() < 3 {
        return None;
    }
    let n = obs.len();
    let mut robust_weight = vec![1.0; n];
    let mut outlier = vec![false; n];
    let mut curve = match kind {
        ModelKind::Parabola => None,
        ModelKind::Catenary => Some(*init?),
    };
    let mut iterations = 0;
    let mut covariance = Matrix3::zeros();
    for it in 0..cfg.max_irls_iterations.max(1) {
        iterations = it + 1;
        let var = effective_variances(obs, curve.as_ref(), cfg.min_sigma_m);
        let w: Vec<f64> = robust_weight.iter().zip(&var).map(|(r, v)| r / v).collect();
        let (c, cov) = match kind {
            ModelKind::Parabola => fit_parabola_weighted(obs, &w)?,
            ModelKind::Catenary => fit_catenary_weighted(obs, &w, curve.as_ref()?, cfg)?,
        };
        curve = Some(c);
        covariance = cov;
        let var = effective_variances(obs, Some(&c), cfg.min_sigma_m);
        let z: Vec<f64> = obs
            .iter()
            .zip(&var)
            .map(|(o, v)| (o.y_m - c.eval(o.x_m)) / v.sqrt())
            .collect();
        let (new_w, new_out) = robust_weights(obs, &z, cfg);
        let change = new_w
            .iter()
            .zip(&robust_weight)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        robust_weight = new_w;
        outlier = new_out;
        if change < 1e-6 {
            break;
        }
    }
    let curve = curve?;
    // Final solve with the converged weights so that params, covariance and weights agree.
    let var = effective_variances(obs, Some(&curve), cfg.min_sigma_m);
    let w: Vec<f64> = robust_weight.iter().zip(&var).map(|(r, v)| r / v).collect();
    let (curve, cov) = match kind {
        ModelKind::Parabola => fit_parabola_weighted(obs, &w).unwrap_or((curve, covariance)),
        ModelKind::Catenary => {
            fit_catenary_weighted(obs, &w, &curve, cfg).unwrap_or((curve, covariance))
        }
    };
    let residual_m: Vec<f64> = obs.iter().map(|o| o.y_m - curve.eval(o.x_m)).collect();
    let n_used = robust_weight.iter().filter(|w| **w > 0.0).count();
    let chi2: f64 = residual_m.iter().zip(&w).map(|(r, w)| w * r * r).sum();
    let chi2_reduced = (n_used > 3).then(|| chi2 / (n_used - 3) as f64);
    let any_spacer = obs.iter().any(|o| o.spacer);
    let inl: Vec<f64> = residual_m
        .iter()
        .zip(obs)
        .zip(&outlier)
        .filter(|((_, o), out)| !**out && (o.spacer || !any_spacer))
        .map(|((r, _), _)| *r)
        .collect();
    let rms_m = if inl.is_empty() {
        0.0
    } else {
        (inl.iter().map(|r| r * r).sum::<f64>() / inl.len() as f64).sqrt()
    };
    let finite = curve.params().iter().all(|v| v.is_finite())
        && cov.iter().all(|v| v.is_finite())
        && rms_m.is_finite();
    finite.then_some(RobustFit {
        curve,
        covariance: cov,
        robust_weight,
        outlier,
        residual_m,
        rms_m,
        chi2_reduced: chi2_reduced.filter(|v| v.is_finite()),
        n_used,
        iterations,
    })
}

/// The curve refitted to `obs` (moved observations of the same points) with `fit`'s converged weights held:
/// the first-order response of the fit to a change of its data, for errors shared by several points.
pub fn refit_with_weights(
    kind: ModelKind,
    obs: &[Observation],
    fit: &RobustFit,
    cfg: &SpanConfig,
) -> Option<Curve> {
    let var = effective_variances(obs, Some(&fit.curve), cfg.min_sigma_m);
    let w: Vec<f64> = fit
        .robust_weight
        .iter()
        .zip(&var)
        .map(|(r, v)| r / v)
        .collect();
    let refit = match kind {
        ModelKind::Parabola => fit_parabola_weighted(obs, &w),
        ModelKind::Catenary => fit_catenary_weighted(obs, &w, &fit.curve, cfg),
    };
    refit.map(|(c, _)| c)
}

/// Effective residual variance of every observation given the current curve's slope.
fn effective_variances(obs: &[Observation], curve: Option<&Curve>, min_sigma_m: f64) -> Vec<f64> {
    obs.iter()
        .map(|o| {
            let m = curve.map_or(0.0, |c| c.slope(o.x_m));
            let c = &o.covariance_m2;
            let v = c[(1, 1)] - 2.0 * m * c[(0, 1)] + m * m * c[(0, 0)];
            v.max(min_sigma_m * min_sigma_m)
        })
        .collect()
}

/// Huber weights and outlier flags from normalised residuals.
fn robust_weights(obs: &[Observation], z: &[f64], cfg: &SpanConfig) -> (Vec<f64>, Vec<bool>) {
    let mut abs_z: Vec<f64> = obs
        .iter()
        .zip(z)
        .filter(|(o, _)| o.spacer)
        .map(|(_, z)| z.abs())
        .collect();
    abs_z.sort_by(f64::total_cmp);
    let scale = if abs_z.len() >= 5 {
        let m = abs_z.len() / 2;
        let med = if abs_z.len() % 2 == 1 {
            abs_z[m]
        } else {
            0.5 * (abs_z[m - 1] + abs_z[m])
        };
        (1.4826 * med).max(1.0)
    } else {
        1.0
    };
    // Flag outliers only while at least 4 points (3 parameters + 1) would remain.
    let may_flag = obs.len() >= 5;
    let mut w = vec![1.0; obs.len()];
    let mut out = vec![false; obs.len()];
    let mut remaining = obs.len();
    let mut order: Vec<usize> = (0..obs.len()).collect();
    order.sort_by(|&a, &b| z[b].abs().total_cmp(&z[a].abs()));
    for i in order {
        if !obs[i].spacer {
            continue;
        }
        let a = z[i].abs();
        if may_flag && remaining > 4 && a > cfg.outlier_sigma * scale {
            w[i] = 0.0;
            out[i] = true;
            remaining -= 1;
        } else if a > cfg.huber_k * scale {
            w[i] = cfg.huber_k * scale / a;
        }
    }
    (w, out)
}

/// Weighted linear least squares of the parabola; weights are 1/σ² times robust weights.
pub fn fit_parabola_weighted(obs: &[Observation], w: &[f64]) -> Option<(Curve, Matrix3<f64>)> {
    let xs = obs.iter().map(|o| o.x_m.abs()).fold(0.0, f64::max).max(1.0);
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for (o, &wi) in obs.iter().zip(w) {
        if wi <= 0.0 {
            continue;
        }
        let t = o.x_m / xs;
        let a = Vector3::new(1.0, t, t * t);
        ata += wi * a * a.transpose();
        atb += wi * o.y_m * a;
    }
    let inv = ata.try_inverse()?;
    let b = inv * atb;
    let d = Matrix3::from_diagonal(&Vector3::new(1.0, 1.0 / xs, 1.0 / (xs * xs)));
    let p = d * b;
    let cov = d * inv * d;
    let ok = p.iter().chain(cov.iter()).all(|v| v.is_finite()) && cov[(2, 2)] >= 0.0;
    ok.then(|| (Curve::from_params(ModelKind::Parabola, &p), cov))
}

/// The catenary seed from a parabola: same vertex and curvature. `None` if the parabola is not convex.
pub fn catenary_seed(parabola: &Curve) -> Option<Curve> {
    let Curve::Parabola { a0, a1, a2 } = *parabola else {
        return None;
    };
    if a2.is_nan() || a2 <= 0.0 {
        return None;
    }
    let x0 = -a1 / (2.0 * a2);
    Some(Curve::Catenary {
        x0_m: x0,
        y0_m: a0 + a1 * x0 + a2 * x0 * x0,
        c_m: 1.0 / (2.0 * a2),
    })
}

/// Weighted Levenberg–Marquardt of the catenary from `start`.
pub fn fit_catenary_weighted(
    obs: &[Observation],
    w: &[f64],
    start: &Curve,
    cfg: &SpanConfig,
) -> Option<(Curve, Matrix3<f64>)> {
    let cost = |p: &Vector3<f64>| -> f64 {
        let c = Curve::from_params(ModelKind::Catenary, p);
        obs.iter()
            .zip(w)
            .map(|(o, wi)| wi * (o.y_m - c.eval(o.x_m)).powi(2))
            .sum()
    };
    let normal = |p: &Vector3<f64>| -> (Matrix3<f64>, Vector3<f64>) {
        let c = Curve::from_params(ModelKind::Catenary, p);
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        for (o, &wi) in obs.iter().zip(w) {
            if wi <= 0.0 {
                continue;
            }
            let g = c.gradient(o.x_m);
            jtj += wi * g * g.transpose();
            jtr += wi * (o.y_m - c.eval(o.x_m)) * g;
        }
        (jtj, jtr)
    };
    let mut p = start.params();
    if p[2].is_nan() || p[2] <= 0.0 {
        return None;
    }
    let mut f = cost(&p);
    let mut lambda = 1e-3;
    for _ in 0..cfg.max_lm_iterations {
        let (jtj, jtr) = normal(&p);
        let mut accepted = false;
        for _ in 0..30 {
            let mut a = jtj;
            for k in 0..3 {
                a[(k, k)] += lambda * jtj[(k, k)].max(1e-300);
            }
            let Some(step) = a.lu().solve(&jtr) else {
                lambda *= 10.0;
                continue;
            };
            let q = p + step;
            if q[2].is_nan() || q[2] <= 0.0 || !q.iter().all(|v| v.is_finite()) {
                lambda *= 10.0;
                continue;
            }
            let fq = cost(&q);
            if fq <= f {
                let rel = (0..3)
                    .map(|k| step[k].abs() / (q[k].abs() + 1e-9))
                    .fold(0.0, f64::max);
                p = q;
                let df = f - fq;
                f = fq;
                lambda = (lambda * 0.3).max(1e-12);
                accepted = true;
                if rel < 1e-13 || df <= 1e-15 * f.max(1e-300) {
                    return finish(&p, &normal);
                }
                break;
            }
            lambda *= 10.0;
        }
        if !accepted {
            break;
        }
    }
    finish(&p, &normal)
}

/// Normal equations (JᵀWJ, JᵀWr) at a parameter vector.
type NormalEquations<'a> = dyn Fn(&Vector3<f64>) -> (Matrix3<f64>, Vector3<f64>) + 'a;

fn finish(p: &Vector3<f64>, normal: &NormalEquations<'_>) -> Option<(Curve, Matrix3<f64>)> {
    let (jtj, _) = normal(p);
    let cov = jtj.try_inverse()?;
    let ok = cov.iter().all(|v| v.is_finite()) && p[2] > 0.0;
    ok.then(|| (Curve::from_params(ModelKind::Catenary, p), cov))
}
