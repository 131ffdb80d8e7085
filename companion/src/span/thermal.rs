//! Temperature correction of a measured sag with the change-of-state equation.
//!
//! The conductor's length on a span of horizontal length L with horizontal tension H and weight w per metre is
//! S ≈ L + w²L³/(24H²) (parabolic approximation). Between two states the length change equals the thermal plus
//! elastic strain, S₂ − S₁ = L (α(t₂ − t₁) + (H₂ − H₁)/(EA)), which gives the change-of-state equation
//!
//! ```text
//! H₂² · (H₂ − H₁ + EAα(t₂ − t₁) + EA·w²L²/(24H₁²)) = EA·w²L²/24
//! ```
//!
//! State 1 is the measurement: H₁ = wL²/(8D₁) from the measured sag D₁ at the conductor temperature t₁. The
//! cubic has exactly one positive root (its left side grows monotonically past its only positive turning
//! point); the sag at t₂ is D₂ = wL²/(8H₂). For bundles, give per-subconductor weight and area (only w/A and
//! the product EA·w² / H² enter, which are the same per bundle and per subconductor). Creep and inclined-span
//! corrections are ignored (level-span equivalent with the horizontal span length).

use serde::{Deserialize, Serialize};

/// Mechanical data of the conductor.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConductorData {
    /// Weight per metre, N/m.
    pub weight_n_per_m: f64,
    /// Cross-section area, m².
    pub area_m2: f64,
    /// Final elastic modulus, Pa.
    pub modulus_pa: f64,
    /// Linear thermal expansion coefficient, 1/K.
    pub expansion_per_k: f64,
}

/// What the user gave for the temperature correction.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThermalConfig {
    /// Conductor data; without it no correction is possible.
    pub conductor: Option<ConductorData>,
    /// Conductor temperature during the survey, °C; without it no correction is possible.
    pub conductor_temp_c: Option<f64>,
    /// Reference temperature, °C.
    pub reference_temp_c: f64,
    /// Maximum design temperature, °C.
    pub max_design_temp_c: f64,
}

/// A sag re-computed to another conductor temperature.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TempSag {
    /// Conductor temperature, °C.
    pub temp_c: f64,
    /// Sag at that temperature, m.
    pub sag_m: f64,
    /// 1σ, propagated from the measured sag's 1σ, m.
    pub sigma_m: f64,
    /// Horizontal tension at that temperature, N.
    pub horizontal_tension_n: f64,
}

/// Outcome of the temperature correction.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ThermalResult {
    /// Whether the correction was computed.
    pub possible: bool,
    /// Why not, when it was not.
    pub reason: Option<String>,
    /// Conductor temperature of the measurement, °C.
    pub measured_temp_c: Option<f64>,
    /// Horizontal tension implied by the measured sag, N.
    pub measured_tension_n: Option<f64>,
    /// Sag at the reference temperature.
    pub at_reference: Option<TempSag>,
    /// Sag at the maximum design temperature.
    pub at_max_design: Option<TempSag>,
}

impl ThermalResult {
    fn impossible(reason: &str, measured_temp_c: Option<f64>) -> Self {
        Self {
            possible: false,
            reason: Some(reason.to_owned()),
            measured_temp_c,
            measured_tension_n: None,
            at_reference: None,
            at_max_design: None,
        }
    }
}

/// Horizontal tension H₂ at `t2_c` from the state (H₁, `t1_c`), or `None` if the inputs are not physical.
pub fn tension_at(
    conductor: &ConductorData,
    span_length_m: f64,
    h1_n: f64,
    t1_c: f64,
    t2_c: f64,
) -> Option<f64> {
    let ea = conductor.modulus_pa * conductor.area_m2;
    let w = conductor.weight_n_per_m;
    let l = span_length_m;
    let m = ea * w * w * l * l / 24.0;
    let k = -h1_n + ea * conductor.expansion_per_k * (t2_c - t1_c) + m / (h1_n * h1_n);
    let f = |h: f64| h * h * (h + k) - m;
    // f(0) = −m < 0 and f grows without bound: bracket the positive root, then bisect.
    let mut lo = 0.0;
    let mut hi = h1_n.max(1.0);
    let mut guard = 0;
    while f(hi) < 0.0 {
        lo = hi;
        hi *= 2.0;
        guard += 1;
        if guard > 200 {
            return None;
        }
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if f(mid) < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
        if hi - lo <= 1e-12 * hi {
            break;
        }
    }
    let h = 0.5 * (lo + hi);
    (h.is_finite() && h > 0.0).then_some(h)
}

/// Sag at `t2_c` from the measured sag `sag1_m` at `t1_c`.
pub fn sag_at(
    conductor: &ConductorData,
    span_length_m: f64,
    sag1_m: f64,
    t1_c: f64,
    t2_c: f64,
) -> Option<(f64, f64)> {
    let w = conductor.weight_n_per_m;
    let l2 = span_length_m * span_length_m;
    let h1 = w * l2 / (8.0 * sag1_m);
    let h2 = tension_at(conductor, span_length_m, h1, t1_c, t2_c)?;
    Some((w * l2 / (8.0 * h2), h2))
}

/// Re-compute the measured sag (`sag_m` ± `sigma_m`, span of horizontal length `span_length_m`) to the
/// reference and maximum design temperatures; says why when it cannot.
pub fn correct_sag(
    sag_m: f64,
    sigma_m: f64,
    span_length_m: f64,
    cfg: &ThermalConfig,
) -> ThermalResult {
    let Some(t1) = cfg.conductor_temp_c else {
        return ThermalResult::impossible("conductor temperature not given", None);
    };
    let Some(cond) = cfg.conductor else {
        return ThermalResult::impossible(
            "conductor data (weight, area, modulus, expansion) not given",
            Some(t1),
        );
    };
    let values_ok = [
        cond.weight_n_per_m,
        cond.area_m2,
        cond.modulus_pa,
        cond.expansion_per_k,
    ]
    .iter()
    .all(|v| v.is_finite() && *v > 0.0)
        && t1.is_finite()
        && cfg.reference_temp_c.is_finite()
        && cfg.max_design_temp_c.is_finite();
    if !values_ok {
        return ThermalResult::impossible(
            "conductor data or temperatures not finite and positive",
            Some(t1),
        );
    }
    if !(sag_m > 0.0 && sag_m.is_finite() && span_length_m > 0.0) {
        return ThermalResult::impossible("no positive measured sag", Some(t1));
    }
    let at = |t2: f64| -> Option<TempSag> {
        let (d2, h2) = sag_at(&cond, span_length_m, sag_m, t1, t2)?;
        let h = (1e-4 * sag_m).max(1e-6);
        let dp = sag_at(&cond, span_length_m, sag_m + h, t1, t2)?.0;
        let dm = sag_at(&cond, span_length_m, (sag_m - h).max(1e-9), t1, t2)?.0;
        let gain = (dp - dm) / (2.0 * h);
        Some(TempSag {
            temp_c: t2,
            sag_m: d2,
            sigma_m: (gain * sigma_m).abs(),
            horizontal_tension_n: h2,
        })
    };
    let at_reference = at(cfg.reference_temp_c);
    let at_max_design = at(cfg.max_design_temp_c);
    let possible = at_reference.is_some() && at_max_design.is_some();
    ThermalResult {
        possible,
        reason: (!possible).then(|| "change-of-state equation has no physical root".to_owned()),
        measured_temp_c: Some(t1),
        measured_tension_n: Some(cond.weight_n_per_m * span_length_m.powi(2) / (8.0 * sag_m)),
        at_reference,
        at_max_design,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ACSR "Drake"-like data (per subconductor).
    fn drake() -> ConductorData {
        ConductorData {
            weight_n_per_m: 15.97,
            area_m2: 468.5e-6,
            modulus_pa: 70e9,
            expansion_per_k: 19.0e-6,
        }
    }

    #[test]
    fn same_temperature_is_identity() {
        let (d, _) = sag_at(&drake(), 400.0, 12.0, 25.0, 25.0).unwrap();
        assert!((d - 12.0).abs() < 1e-9, "{d}");
    }

    #[test]
    fn round_trip_and_cubic_residual() {
        let c = drake();
        let (d2, h2) = sag_at(&c, 400.0, 12.0, 25.0, 80.0).unwrap();
        assert!(d2 > 12.0, "hotter conductor sags more: {d2}");
        let (d1, _) = sag_at(&c, 400.0, d2, 80.0, 25.0).unwrap();
        assert!((d1 - 12.0).abs() < 1e-7, "{d1}");
        // The root satisfies the change-of-state equation.
        let ea = c.modulus_pa * c.area_m2;
        let h1 = c.weight_n_per_m * 400.0_f64.powi(2) / (8.0 * 12.0);
        let m = ea * c.weight_n_per_m.powi(2) * 400.0_f64.powi(2) / 24.0;
        let lhs = h2 * h2 * (h2 - h1 + ea * c.expansion_per_k * 55.0 + m / (h1 * h1));
        assert!((lhs - m).abs() < 1e-8 * m);
    }

    #[test]
    fn sensitivity_is_a_few_centimetres_per_kelvin() {
        // Without elasticity the length change αLΔt gives dD/dt = 3L²α/(16D); elasticity reduces it.
        let (d, _) = sag_at(&drake(), 400.0, 12.0, 25.0, 26.0).unwrap();
        let per_k = d - 12.0;
        let inextensible = 3.0 * 400.0_f64.powi(2) * 19.0e-6 / (16.0 * 12.0);
        assert!(
            per_k > 0.01 && per_k < inextensible,
            "{per_k} vs {inextensible}"
        );
    }

    #[test]
    fn says_why_when_impossible() {
        let mut cfg = ThermalConfig {
            conductor: None,
            conductor_temp_c: Some(20.0),
            reference_temp_c: 15.0,
            max_design_temp_c: 80.0,
        };
        let r = correct_sag(10.0, 0.1, 400.0, &cfg);
        assert!(!r.possible && r.reason.unwrap().contains("conductor data"));
        cfg.conductor = Some(drake());
        cfg.conductor_temp_c = None;
        let r = correct_sag(10.0, 0.1, 400.0, &cfg);
        assert!(!r.possible && r.reason.unwrap().contains("temperature"));
        cfg.conductor_temp_c = Some(20.0);
        let r = correct_sag(10.0, 0.1, 400.0, &cfg);
        assert!(r.possible);
        let hot = r.at_max_design.unwrap();
        let cold = r.at_reference.unwrap();
        assert!(hot.sag_m > 10.0 && cold.sag_m < 10.0);
        assert!(hot.sigma_m > 0.05 && hot.sigma_m < 0.2);
    }
}
