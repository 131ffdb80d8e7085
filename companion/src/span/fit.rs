//! `fit_span`: plane, 2D frame, attachments, both curve fits, sag read-outs, flags, temperature and clearance.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

use super::clearance::{GroundModel, clearance};
use super::curve::Curve;
use super::plane::ConductorPlane;
use super::robust::{
    Observation, RobustFit, SharedShift, catenary_seed, fit_robust_shared, refit_with_weights,
};
use super::sag::{propagate, readout, sag_values};
use super::thermal::correct_sag;
use super::types::{
    AttachHeight, AttachResult, AttachSource, Attachments, CurveResult, ModelKind, PointResult,
    SharedError, SpanConfig, SpanError, SpanFlag, SpanPoint, SpanResult, SpanStatus,
};

/// Fit one span and phase.
///
/// `points` are the spacer centres (ENU, with covariance), `attach` the towers and, when the ledger has them,
/// the attachment heights; `ground`, when given, adds the clearance. Errors only on invalid input (coincident
/// towers, non-finite numbers); a span that cannot be fitted comes back with status
/// [`SpanStatus::Insufficient`] and no fits.
pub fn fit_span(
    points: &[SpanPoint],
    attach: &Attachments,
    cfg: &SpanConfig,
    ground: Option<&GroundModel>,
) -> Result<SpanResult, SpanError> {
    fit_span_shared(points, &[], attach, cfg, ground)
}

/// [`fit_span`] with errors the points share (`shared`: each one's 1σ shift of every point, e.g. one window of
/// the attitude bias about one axis), so that the sag's σ holds what the independent point covariances
/// cannot: a common shift of a span's spacers. With [`SpanConfig::shared_errors_in_fit`] the curve is fitted
/// with them (generalised least squares, [`super::robust::fit_robust_shared`]); otherwise they do not move
/// the fit, and each adds the fit's response to it, `Δθ Δθᵀ` with the converged weights held, to the curve's
/// covariance.
pub fn fit_span_shared(
    points: &[SpanPoint],
    shared: &[SharedError],
    attach: &Attachments,
    cfg: &SpanConfig,
    ground: Option<&GroundModel>,
) -> Result<SpanResult, SpanError> {
    validate(points, attach)?;
    if let Some(e) = shared.iter().find(|e| {
        e.shifts_m.len() != points.len() || !e.shifts_m.iter().flatten().all(|v| v.is_finite())
    }) {
        return Err(SpanError::BadSharedError {
            points: points.len(),
            shifts: e.shifts_m.len(),
        });
    }
    let plane = ConductorPlane::fit(
        points,
        attach.tower_a_xy_m,
        attach.tower_b_xy_m,
        cfg.fit_swing,
        cfg.min_height_spread_for_swing_m,
    );
    let span_s_m = (attach.tower_b_xy_m - attach.tower_a_xy_m).norm();
    let xa = plane.station_x_m(0.0);
    let xb = plane.station_x_m(span_s_m);
    let floor = Matrix2::identity() * cfg.min_sigma_m.powi(2);

    // Per point, the part of its covariance that errors shared with the other points also hold.
    let held: Vec<Matrix3<f64>> = (0..points.len())
        .map(|i| {
            shared
                .iter()
                .filter(|e| e.in_point_covariance)
                .map(|e| e.shifts_m[i] * e.shifts_m[i].transpose())
                .sum()
        })
        .collect();
    let mut obs: Vec<Observation> = points
        .iter()
        .zip(&held)
        .map(|(p, held)| {
            let xy = plane.to_xy(&p.position_m);
            // Fitted with the shared errors (GLS), a point carries only its own part.
            let own = if cfg.shared_errors_in_fit {
                p.covariance_m2 - held
            } else {
                p.covariance_m2
            };
            Observation {
                x_m: xy.x,
                y_m: xy.y,
                covariance_m2: plane.xy_covariance(&own) + floor,
                spacer: true,
            }
        })
        .collect();
    let attach_obs = |a: &AttachHeight, s_m: f64| {
        let p = plane.point_at(s_m, a.up_m);
        let v = plane.dz_direction();
        let cov3 = v * v.transpose() * a.sigma_m.powi(2);
        let xy = plane.to_xy(&p);
        Observation {
            x_m: xy.x,
            y_m: xy.y,
            covariance_m2: plane.xy_covariance(&cov3) + floor,
            spacer: false,
        }
    };
    if let Some(a) = &attach.a {
        obs.push(attach_obs(a, 0.0));
    }
    if let Some(b) = &attach.b {
        obs.push(attach_obs(b, span_s_m));
    }

    let mut flags = Vec::new();
    let mut notes = Vec::new();
    let n_spacers = points.len();
    if !plane.swing_estimated {
        flags.push(SpanFlag::SwingNotEstimated);
    }
    if n_spacers < cfg.min_spacers {
        flags.push(SpanFlag::FewSpacers);
        notes.push(format!(
            "{n_spacers} spacer(s), fewer than {} beyond the attachment points",
            cfg.min_spacers
        ));
    }
    let xm = 0.5 * (xa + xb);
    let left = obs.iter().filter(|o| o.spacer && o.x_m < xm).count();
    let right = obs.iter().filter(|o| o.spacer && o.x_m > xm).count();
    if n_spacers > 0 && (left == 0 || right == 0) {
        flags.push(SpanFlag::OneSided);
        notes.push("spacers on one side of mid-span only: the sag is an extrapolation".to_owned());
    }
    if attach.a.is_none() {
        flags.push(SpanFlag::AttachAEstimated);
    }
    if attach.b.is_none() {
        flags.push(SpanFlag::AttachBEstimated);
    }

    // The shared errors in the plane, for the fit (the attachments do not move).
    let in_fit: Vec<SharedShift> = if cfg.shared_errors_in_fit {
        shared
            .iter()
            .map(|e| SharedShift {
                shifts_m: points
                    .iter()
                    .zip(&e.shifts_m)
                    .map(|(p, d)| plane.to_xy(&(p.position_m + d)) - plane.to_xy(&p.position_m))
                    .chain(std::iter::repeat(Vector2::zeros()))
                    .take(obs.len())
                    .collect(),
            })
            .collect()
    } else {
        Vec::new()
    };
    let parabola_fit = fit_robust_shared(ModelKind::Parabola, &obs, &in_fit, None, cfg);
    let catenary_fit = parabola_fit
        .as_ref()
        .and_then(|p| catenary_seed(&p.curve))
        .and_then(|seed| fit_robust_shared(ModelKind::Catenary, &obs, &in_fit, Some(&seed), cfg));
    if parabola_fit.is_none() {
        flags.push(SpanFlag::Insufficient);
        notes.push(format!(
            "{} point(s) incl. known attachments: a curve needs at least 3 at distinct stations",
            obs.len()
        ));
    } else if catenary_fit.is_none() {
        flags.push(SpanFlag::CatenaryFailed);
        notes.push("catenary fit failed (points not convex?); parabola reported".to_owned());
    }
    let reported_fit = catenary_fit.as_ref().or(parabola_fit.as_ref());
    if reported_fit.is_some_and(|f| f.outlier.iter().any(|o| *o)) {
        flags.push(SpanFlag::Outliers);
    }

    // The fits' responses to the shared errors, added to their covariances.
    let shared_cov = |f: &RobustFit| -> Matrix3<f64> {
        let mut cov = Matrix3::zeros();
        // The refit of the unmoved data is the reference, so the solver's stopping point cancels.
        let Some(base) = refit_with_weights(f.curve.kind(), &obs, f, cfg).map(|c| c.params())
        else {
            return cov;
        };
        let response = |shifts: &mut dyn Iterator<Item = (usize, Vector3<f64>)>| {
            let mut moved = obs.clone();
            for (i, d) in shifts {
                let xy = plane.to_xy(&(points[i].position_m + d));
                moved[i].x_m = xy.x;
                moved[i].y_m = xy.y;
            }
            refit_with_weights(f.curve.kind(), &moved, f, cfg)
                .map(|c| c.params() - base)
                .filter(|dp| dp.iter().all(|v| v.is_finite()))
        };
        for e in shared {
            if let Some(dp) = response(&mut e.shifts_m.iter().copied().enumerate()) {
                cov += dp * dp.transpose();
            }
        }
        // What the independent covariance already holds of those errors: each point's held part alone.
        for (i, h) in held.iter().enumerate() {
            if h.iter().all(|v| *v == 0.0) {
                continue;
            }
            let eig = h.symmetric_eigen();
            for (k, &lambda) in eig.eigenvalues.iter().enumerate() {
                if lambda > 0.0
                    && let Some(dp) = response(&mut std::iter::once((
                        i,
                        eig.eigenvectors.column(k) * lambda.sqrt(),
                    )))
                {
                    cov -= dp * dp.transpose();
                }
            }
        }
        cov
    };
    let mut parabola_fit = parabola_fit;
    let mut catenary_fit = catenary_fit;
    let mut shared_part = [Matrix3::zeros(); 2];
    for (f, part) in [&mut parabola_fit, &mut catenary_fit]
        .into_iter()
        .zip(shared_part.iter_mut())
    {
        if let Some(f) = f.as_mut()
            && !shared.is_empty()
        {
            if in_fit.is_empty() {
                *part = shared_cov(f);
                f.covariance += *part;
            } else {
                *part = f.covariance - f.covariance_independent;
            }
        }
    }
    let reported_fit = catenary_fit.as_ref().or(parabola_fit.as_ref());
    let to_result = |f: &RobustFit, part: &Matrix3<f64>| {
        let mut sag = readout(&f.curve, &f.covariance, xa, xb, &plane);
        sag.shared_sigma_m = propagate(&f.curve, part, |c| sag_values(c, xa, xb).sag_m);
        CurveResult {
            model: f.curve.kind(),
            params: f.curve.params().into(),
            covariance: f.covariance.into(),
            sag,
            rms_residual_m: f.rms_m,
            chi2_reduced: f.chi2_reduced,
            n_used: f.n_used,
            iterations: f.iterations,
        }
    };
    let parabola = parabola_fit.as_ref().map(|f| to_result(f, &shared_part[0]));
    let catenary = catenary_fit.as_ref().map(|f| to_result(f, &shared_part[1]));
    let reported = catenary.as_ref().or(parabola.as_ref());
    if reported.is_some_and(|r| !r.sag.low_point.inside_span) {
        flags.push(SpanFlag::LowPointAtSupport);
    }

    let attach_result =
        |known: Option<&AttachHeight>, s_m: f64, x_m: f64| -> Option<AttachResult> {
            match (known, reported_fit) {
                (_, Some(f)) => {
                    let y = f.curve.eval(x_m);
                    Some(AttachResult {
                        source: if known.is_some() {
                            AttachSource::Ledger
                        } else {
                            AttachSource::Estimated
                        },
                        x_m,
                        y_m: y,
                        sigma_m: propagate(&f.curve, &f.covariance, |c| c.eval(x_m)),
                        position_enu_m: plane.to_enu(x_m, y).into(),
                    })
                }
                (Some(a), None) => {
                    let p = plane.point_at(s_m, a.up_m);
                    let xy = plane.to_xy(&p);
                    Some(AttachResult {
                        source: AttachSource::Ledger,
                        x_m: xy.x,
                        y_m: xy.y,
                        sigma_m: a.sigma_m,
                        position_enu_m: p.into(),
                    })
                }
                (None, None) => None,
            }
        };
    let attach_a = attach_result(attach.a.as_ref(), 0.0, xa);
    let attach_b = attach_result(attach.b.as_ref(), span_s_m, xb);

    let point_results = points
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let o = &obs[i];
            let res = |f: &Option<RobustFit>| f.as_ref().map(|f| f.residual_m[i]);
            PointResult {
                id: p.id,
                position_enu_m: p.position_m.into(),
                x_m: o.x_m,
                y_m: o.y_m,
                out_of_plane_m: plane.out_of_plane_m(&p.position_m),
                sigma_y_m: o.covariance_m2[(1, 1)].max(0.0).sqrt(),
                residual_parabola_m: res(&parabola_fit),
                residual_catenary_m: res(&catenary_fit),
                outlier: reported_fit.is_some_and(|f| f.outlier[i]),
                robust_weight: reported_fit.map_or(1.0, |f| f.robust_weight[i]),
            }
        })
        .collect();

    let (sag_m, sigma_m) = match reported {
        Some(r) => (Some(r.sag.sag_m), Some(r.sag.sag_sigma_m)),
        None => (None, None),
    };
    let thermal = match (cfg.thermal.as_ref(), sag_m, sigma_m) {
        (Some(t), Some(s), Some(sd)) => Some(correct_sag(s, sd, xb - xa, t)),
        _ => None,
    };
    let clearance = match (ground, reported_fit) {
        (Some(g), Some(f)) => {
            let c = clearance(&f.curve, &plane, xa, xb, g, cfg.profile_samples);
            if c.is_none() {
                notes.push("ground model does not cover this span".to_owned());
            }
            c
        }
        _ => None,
    };

    let status = [
        (SpanFlag::Insufficient, SpanStatus::Insufficient),
        (SpanFlag::FewSpacers, SpanStatus::FewSpacers),
        (SpanFlag::OneSided, SpanStatus::OneSided),
    ]
    .iter()
    .find(|(f, _)| flags.contains(f))
    .map_or(SpanStatus::Ok, |(_, s)| *s);

    Ok(SpanResult {
        status,
        flags,
        notes,
        frame: plane.frame(),
        span_length_m: xb - xa,
        attach_a,
        attach_b,
        n_spacers,
        points: point_results,
        reported_model: reported.map(|r| r.model),
        parabola,
        catenary,
        sag_m,
        sigma_m,
        thermal,
        clearance,
    })
}

/// The reported curve of a result, rebuilt from its parameters.
pub fn reported_curve(result: &SpanResult) -> Option<Curve> {
    let r = result.reported()?;
    Some(Curve::from_params(r.model, &Vector3::from(r.params)))
}

fn validate(points: &[SpanPoint], attach: &Attachments) -> Result<(), SpanError> {
    for p in points {
        let ok = p.position_m.iter().all(|v| v.is_finite())
            && p.covariance_m2.iter().all(|v| v.is_finite());
        if !ok {
            return Err(SpanError::NonFinitePoint { id: p.id });
        }
    }
    let finite_xy = attach
        .tower_a_xy_m
        .iter()
        .chain(attach.tower_b_xy_m.iter())
        .all(|v| v.is_finite());
    let finite_h = [attach.a, attach.b]
        .iter()
        .flatten()
        .all(|h| h.up_m.is_finite() && h.sigma_m.is_finite() && h.sigma_m >= 0.0);
    if !finite_xy || !finite_h {
        return Err(SpanError::NonFiniteAttachment);
    }
    let d = (attach.tower_b_xy_m - attach.tower_a_xy_m).norm();
    if d < 1.0 {
        return Err(SpanError::DegenerateTowers { distance_m: d });
    }
    Ok(())
}

/// A covariance matrix with the same σ on all three axes (for callers without full covariances).
pub fn isotropic_covariance(sigma_m: f64) -> Matrix3<f64> {
    Matrix3::identity() * sigma_m * sigma_m
}
