//! Robust losses ρ(s) of a squared residual norm s = ‖r‖², with the cost ½ Σ ρ(s).
//!
//! The solver uses the iteratively-reweighted form: residual and Jacobian of an observation are scaled by
//! √ρ'(s), which keeps the normal equations positive semi-definite (Triggs et al., 2000, "first-order" correction).

/// A robust loss with its scale in residual units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RobustLoss {
    /// ρ(s) = s.
    Squared,
    /// ρ(s) = s for s ≤ δ², 2δ√s − δ² beyond.
    Huber(f64),
    /// ρ(s) = δ² ln(1 + s/δ²).
    Cauchy(f64),
}

impl RobustLoss {
    /// ρ(s).
    pub fn rho(&self, s: f64) -> f64 {
        match *self {
            Self::Squared => s,
            Self::Huber(d) => {
                let d2 = d * d;
                if s <= d2 { s } else { 2.0 * d * s.sqrt() - d2 }
            }
            Self::Cauchy(d) => {
                let d2 = d * d;
                d2 * (s / d2).ln_1p()
            }
        }
    }

    /// ρ'(s), the weight of an observation in the reweighted normal equations.
    pub fn weight(&self, s: f64) -> f64 {
        match *self {
            Self::Squared => 1.0,
            Self::Huber(d) => {
                if s <= d * d {
                    1.0
                } else {
                    d / s.sqrt()
                }
            }
            Self::Cauchy(d) => {
                let d2 = d * d;
                1.0 / (1.0 + s / d2)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weight_is_derivative_of_rho() {
        for loss in [
            RobustLoss::Squared,
            RobustLoss::Huber(2.0),
            RobustLoss::Cauchy(1.5),
        ] {
            for s in [0.01, 0.5, 3.0, 4.5, 17.0, 400.0] {
                let h = 1e-6 * s;
                let fd = (loss.rho(s + h) - loss.rho(s - h)) / (2.0 * h);
                assert!(
                    (fd - loss.weight(s)).abs() < 1e-6,
                    "{loss:?} s={s}: {fd} vs {}",
                    loss.weight(s)
                );
            }
        }
        assert!(RobustLoss::Huber(1.0).rho(100.0) < 100.0);
        assert!(RobustLoss::Cauchy(1.0).rho(100.0) < RobustLoss::Huber(1.0).rho(100.0));
    }
}
