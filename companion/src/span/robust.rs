//! Robust weighted least squares of the two curve models to 2D observations with covariances.
//!
//! Each observation carries a 2×2 covariance of (x, y); the residual y − f(x) then has the effective variance
//! `σ_yy − 2 f' σ_xy + f'² σ_xx` (errors in x count through the curve's slope). The robust loop is iteratively
//! reweighted least squares with Huber weights on the normalised residual `z = r/σ_eff`, scaled by
//! `max(1, 1.4826·median|z|)` when there are enough points; a spacer with `|z|` above `outlier_sigma` times that
//! scale gets weight zero and is flagged (it stays in the report). Attachment observations are never
//! down-weighted. The parabola is solved linearly (in a scaled abscissa for conditioning), the catenary by
//! Levenberg–Marquardt from the parabola's vertex and curvature.
//!
//! Errors several observations share ([`SharedShift`]: each moves every observation by a known pattern times
//! an unknown N(0, 1) amount, e.g. one window of the attitude bias) make the fit generalised least squares:
//! the residuals' covariance is `D + Σₖ aₖ aₖᵀ` (`D` the independent variances over the robust weights, `aₖ`
//! error k's residual pattern), its inverse is the weight matrix, and the parameter covariance holds the
//! shared errors. The robust weights look at the residuals with the shared errors' best estimate taken out.

use nalgebra::{DMatrix, DVector, Matrix2, Matrix3, Vector2, Vector3};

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

/// One error several observations share, at 1σ: observation `i` moves by `shifts_m[i]` in (x, y). Errors
/// given together are independent of each other and of the observations' own errors.
#[derive(Debug, Clone, PartialEq)]
pub struct SharedShift {
    /// One (x, y) shift per observation, m (zero for an observation the error does not reach).
    pub shifts_m: Vec<Vector2<f64>>,
}

/// Weights of the residuals: independent (a weight each) or a full inverse covariance.
#[derive(Debug, Clone, PartialEq)]
pub enum Weights {
    /// 1/σ² times the robust weight, per observation (0 = not used).
    Diagonal(Vec<f64>),
    /// Inverse covariance of the residuals (rows and columns of unused observations zero).
    Full(DMatrix<f64>),
}

impl Weights {
    /// `rᵀ W r`.
    fn quadratic(&self, r: &[f64]) -> f64 {
        match self {
            Weights::Diagonal(w) => r.iter().zip(w).map(|(r, w)| w * r * r).sum(),
            Weights::Full(w) => {
                let r = DVector::from_column_slice(r);
                r.dot(&(w * &r))
            }
        }
    }

    /// Normal equations `(Jᵀ W J, Jᵀ W r)` from the rows of the Jacobian and the residuals.
    fn normal(&self, jac: &[Vector3<f64>], r: &[f64]) -> (Matrix3<f64>, Vector3<f64>) {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        match self {
            Weights::Diagonal(w) => {
                for ((g, r), &wi) in jac.iter().zip(r).zip(w) {
                    if wi > 0.0 {
                        jtj += wi * g * g.transpose();
                        jtr += wi * r * g;
                    }
                }
            }
            Weights::Full(w) => {
                let n = jac.len();
                for i in 0..n {
                    // Row i of W times J and times r.
                    let mut wg = Vector3::zeros();
                    let mut wr = 0.0;
                    for j in 0..n {
                        let wij = w[(i, j)];
                        if wij != 0.0 {
                            wg += wij * jac[j];
                            wr += wij * r[j];
                        }
                    }
                    jtj += jac[i] * wg.transpose();
                    jtr += wr * jac[i];
                }
            }
        }
        (jtj, jtr)
    }
}

/// The outcome of a robust fit.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustFit {
    /// Fitted curve.
    pub curve: Curve,
    /// Parameter covariance (JᵀWJ)⁻¹ with the final weights (and the shared errors, when given).
    pub covariance: Matrix3<f64>,
    /// The same without the shared errors: (JᵀD⁻¹J)⁻¹ with the independent variances and robust weights
    /// only (equal to `covariance` without shared errors).
    pub covariance_independent: Matrix3<f64>,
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
    fit_robust_shared(kind, obs, &[], init, cfg)
}

/// [`fit_robust`] with errors the observations share, fitted by generalised least squares (module doc).
/// Every shift must have one entry per observation (`None` otherwise).
pub fn fit_robust_shared(
    kind: ModelKind,
    obs: &[Observation],
    shared: &[SharedShift],
    init: Option<&Curve>,
    cfg: &SpanConfig,
) -> Option<RobustFit> {
    if obs.len() < 3 || shared.iter().any(|e| e.shifts_m.len() != obs.len()) {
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
    let solve = |w: &Weights, start: Option<&Curve>| match kind {
        ModelKind::Parabola => fit_parabola_weighted(obs, w),
        ModelKind::Catenary => fit_catenary_weighted(obs, w, start?, cfg),
    };
    for it in 0..cfg.max_irls_iterations.max(1) {
        iterations = it + 1;
        let w = weights(obs, shared, curve.as_ref(), &robust_weight, cfg.min_sigma_m)?;
        let (c, cov) = solve(&w, curve.as_ref())?;
        curve = Some(c);
        covariance = cov;
        let var = effective_variances(obs, Some(&c), cfg.min_sigma_m);
        let r: Vec<f64> = obs.iter().map(|o| o.y_m - c.eval(o.x_m)).collect();
        let common = shared_estimate(obs, shared, &c, &r, &var, &robust_weight);
        let z: Vec<f64> = r
            .iter()
            .zip(&common)
            .zip(&var)
            .map(|((r, s), v)| (r - s) / v.sqrt())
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
    let w = weights(obs, shared, Some(&curve), &robust_weight, cfg.min_sigma_m)?;
    let (curve, cov) = solve(&w, Some(&curve)).unwrap_or((curve, covariance));
    let residual_m: Vec<f64> = obs.iter().map(|o| o.y_m - curve.eval(o.x_m)).collect();
    let n_used = robust_weight.iter().filter(|w| **w > 0.0).count();
    let chi2 = w.quadratic(&residual_m);
    let chi2_reduced = (n_used > 3).then(|| chi2 / (n_used - 3) as f64);
    let covariance_independent = if shared.is_empty() {
        cov
    } else {
        let d = weights(obs, &[], Some(&curve), &robust_weight, cfg.min_sigma_m)?;
        covariance_at(kind, obs, &d, &curve)?
    };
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
        && cov
            .iter()
            .chain(covariance_independent.iter())
            .all(|v| v.is_finite())
        && rms_m.is_finite();
    finite.then_some(RobustFit {
        curve,
        covariance: cov,
        covariance_independent,
        robust_weight,
        outlier,
        residual_m,
        rms_m,
        chi2_reduced: chi2_reduced.filter(|v| v.is_finite()),
        n_used,
        iterations,
    })
}

/// The residual weights: `robust / σ²_eff` per observation without shared errors, else the inverse of
/// `diag(σ²_eff / robust) + Σₖ aₖ aₖᵀ` over the used observations (`aₖ` = error k's shift of the residual,
/// `Δy − f′ Δx`). `None` if that covariance is not positive definite.
fn weights(
    obs: &[Observation],
    shared: &[SharedShift],
    curve: Option<&Curve>,
    robust_weight: &[f64],
    min_sigma_m: f64,
) -> Option<Weights> {
    let var = effective_variances(obs, curve, min_sigma_m);
    let diag: Vec<f64> = robust_weight.iter().zip(&var).map(|(r, v)| r / v).collect();
    if shared.is_empty() {
        return Some(Weights::Diagonal(diag));
    }
    let used: Vec<usize> = (0..obs.len()).filter(|&i| diag[i] > 0.0).collect();
    let a = residual_patterns(obs, shared, curve);
    let m = used.len();
    let mut c = DMatrix::zeros(m, m);
    for (ii, &i) in used.iter().enumerate() {
        c[(ii, ii)] = 1.0 / diag[i];
    }
    for ak in &a {
        for (ii, &i) in used.iter().enumerate() {
            for (jj, &j) in used.iter().enumerate() {
                c[(ii, jj)] += ak[i] * ak[j];
            }
        }
    }
    let inv = c.cholesky()?.inverse();
    let mut w = DMatrix::zeros(obs.len(), obs.len());
    for (ii, &i) in used.iter().enumerate() {
        for (jj, &j) in used.iter().enumerate() {
            w[(i, j)] = inv[(ii, jj)];
        }
    }
    Some(Weights::Full(w))
}

/// Each shared error's shift of every residual `y − f(x)`: `Δy − f′(x) Δx`.
fn residual_patterns(
    obs: &[Observation],
    shared: &[SharedShift],
    curve: Option<&Curve>,
) -> Vec<Vec<f64>> {
    shared
        .iter()
        .map(|e| {
            obs.iter()
                .zip(&e.shifts_m)
                .map(|(o, d)| d.y - curve.map_or(0.0, |c| c.slope(o.x_m)) * d.x)
                .collect()
        })
        .collect()
}

/// The part of every residual the shared errors explain, at their best estimate from the used observations
/// (`η = (I + AᵀD⁻¹A)⁻¹ AᵀD⁻¹ r`, the residual part `A η`); zeros without shared errors.
fn shared_estimate(
    obs: &[Observation],
    shared: &[SharedShift],
    curve: &Curve,
    r: &[f64],
    var: &[f64],
    robust_weight: &[f64],
) -> Vec<f64> {
    if shared.is_empty() {
        return vec![0.0; obs.len()];
    }
    let a = residual_patterns(obs, shared, Some(curve));
    let k = a.len();
    let d: Vec<f64> = robust_weight.iter().zip(var).map(|(w, v)| w / v).collect();
    let mut lhs = DMatrix::<f64>::identity(k, k);
    let mut rhs = DVector::<f64>::zeros(k);
    for p in 0..k {
        for q in 0..k {
            lhs[(p, q)] += (0..obs.len())
                .map(|i| a[p][i] * d[i] * a[q][i])
                .sum::<f64>();
        }
        rhs[p] = (0..obs.len()).map(|i| a[p][i] * d[i] * r[i]).sum();
    }
    let Some(eta) = lhs.cholesky().map(|c| c.solve(&rhs)) else {
        return vec![0.0; obs.len()];
    };
    (0..obs.len())
        .map(|i| (0..k).map(|p| a[p][i] * eta[p]).sum())
        .collect()
}

/// The parameter covariance `(JᵀWJ)⁻¹` of `curve` under the weights `w`.
fn covariance_at(
    kind: ModelKind,
    obs: &[Observation],
    w: &Weights,
    curve: &Curve,
) -> Option<Matrix3<f64>> {
    match kind {
        // Linear: the covariance depends on the weights only (and is computed in the scaled abscissa).
        ModelKind::Parabola => fit_parabola_weighted(obs, w).map(|(_, cov)| cov),
        ModelKind::Catenary => {
            let jac: Vec<Vector3<f64>> = obs.iter().map(|o| curve.gradient(o.x_m)).collect();
            w.normal(&jac, &vec![0.0; obs.len()]).0.try_inverse()
        }
    }
}

/// The curve refitted to `obs` (moved observations of the same points) with `fit`'s converged weights held:
/// the first-order response of the fit to a change of its data, for errors shared by several points.
pub fn refit_with_weights(
    kind: ModelKind,
    obs: &[Observation],
    fit: &RobustFit,
    cfg: &SpanConfig,
) -> Option<Curve> {
    let w = weights(
        obs,
        &[],
        Some(&fit.curve),
        &fit.robust_weight,
        cfg.min_sigma_m,
    )?;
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

/// Weighted linear least squares of the parabola (weights: 1/σ² times robust weights, or a full inverse
/// covariance).
pub fn fit_parabola_weighted(obs: &[Observation], w: &Weights) -> Option<(Curve, Matrix3<f64>)> {
    let xs = obs.iter().map(|o| o.x_m.abs()).fold(0.0, f64::max).max(1.0);
    let jac: Vec<Vector3<f64>> = obs
        .iter()
        .map(|o| {
            let t = o.x_m / xs;
            Vector3::new(1.0, t, t * t)
        })
        .collect();
    let y: Vec<f64> = obs.iter().map(|o| o.y_m).collect();
    let (ata, atb) = w.normal(&jac, &y);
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
    w: &Weights,
    start: &Curve,
    cfg: &SpanConfig,
) -> Option<(Curve, Matrix3<f64>)> {
    let residuals = |c: &Curve| -> Vec<f64> { obs.iter().map(|o| o.y_m - c.eval(o.x_m)).collect() };
    let cost = |p: &Vector3<f64>| -> f64 {
        w.quadratic(&residuals(&Curve::from_params(ModelKind::Catenary, p)))
    };
    let normal = |p: &Vector3<f64>| -> (Matrix3<f64>, Vector3<f64>) {
        let c = Curve::from_params(ModelKind::Catenary, p);
        let jac: Vec<Vector3<f64>> = obs.iter().map(|o| c.gradient(o.x_m)).collect();
        w.normal(&jac, &residuals(&c))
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
