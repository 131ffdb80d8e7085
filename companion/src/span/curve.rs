//! The two conductor models in the span's 2D frame (x along the span, y upwards) and their derivatives.

use nalgebra::Vector3;

use super::types::ModelKind;

/// A conductor curve y(x).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Curve {
    /// y = a0 + a1 x + a2 x² (the paper's model).
    Parabola {
        /// Constant term, m.
        a0: f64,
        /// Linear term.
        a1: f64,
        /// Quadratic term, 1/m (positive for a sagging conductor with y up).
        a2: f64,
    },
    /// y = y0 + c (cosh((x − x0)/c) − 1): vertex at (x0, y0), catenary parameter c = H/w (m).
    /// Inclined spans simply have the vertex off-centre (or outside the span).
    Catenary {
        /// Vertex station, m.
        x0_m: f64,
        /// Vertex height, m.
        y0_m: f64,
        /// Catenary parameter H/w, m (> 0).
        c_m: f64,
    },
}

impl Curve {
    /// Build from a model kind and its parameter vector (see [`ModelKind`]).
    pub fn from_params(kind: ModelKind, p: &Vector3<f64>) -> Self {
        match kind {
            ModelKind::Parabola => Curve::Parabola {
                a0: p[0],
                a1: p[1],
                a2: p[2],
            },
            ModelKind::Catenary => Curve::Catenary {
                x0_m: p[0],
                y0_m: p[1],
                c_m: p[2],
            },
        }
    }

    /// The model kind.
    pub fn kind(&self) -> ModelKind {
        match self {
            Curve::Parabola { .. } => ModelKind::Parabola,
            Curve::Catenary { .. } => ModelKind::Catenary,
        }
    }

    /// Parameter vector.
    pub fn params(&self) -> Vector3<f64> {
        match *self {
            Curve::Parabola { a0, a1, a2 } => Vector3::new(a0, a1, a2),
            Curve::Catenary { x0_m, y0_m, c_m } => Vector3::new(x0_m, y0_m, c_m),
        }
    }

    /// y(x).
    pub fn eval(&self, x: f64) -> f64 {
        match *self {
            Curve::Parabola { a0, a1, a2 } => a0 + a1 * x + a2 * x * x,
            Curve::Catenary { x0_m, y0_m, c_m } => y0_m + c_m * cosh_m1((x - x0_m) / c_m),
        }
    }

    /// dy/dx.
    pub fn slope(&self, x: f64) -> f64 {
        match *self {
            Curve::Parabola { a1, a2, .. } => a1 + 2.0 * a2 * x,
            Curve::Catenary { x0_m, c_m, .. } => ((x - x0_m) / c_m).sinh(),
        }
    }

    /// The station where the slope equals `m`, if the curve is convex (else `None`).
    pub fn station_of_slope(&self, m: f64) -> Option<f64> {
        match *self {
            Curve::Parabola { a1, a2, .. } => (a2 > 0.0).then(|| (m - a1) / (2.0 * a2)),
            Curve::Catenary { x0_m, c_m, .. } => (c_m > 0.0).then(|| x0_m + c_m * m.asinh()),
        }
    }

    /// ∂y/∂params at x.
    pub fn gradient(&self, x: f64) -> Vector3<f64> {
        match *self {
            Curve::Parabola { .. } => Vector3::new(1.0, x, x * x),
            Curve::Catenary { x0_m, c_m, .. } => {
                let t = (x - x0_m) / c_m;
                let sh = t.sinh();
                Vector3::new(-sh, 1.0, cosh_m1(t) - t * sh)
            }
        }
    }
}

/// cosh(t) − 1 without cancellation for small t.
pub fn cosh_m1(t: f64) -> f64 {
    let h = (0.5 * t).sinh();
    2.0 * h * h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradients_match_finite_differences() {
        let curves = [
            Curve::Parabola {
                a0: 3.0,
                a1: -0.1,
                a2: 2e-4,
            },
            Curve::Catenary {
                x0_m: 180.0,
                y0_m: 20.0,
                c_m: 1200.0,
            },
        ];
        for c in curves {
            let p = c.params();
            for x in [-10.0, 0.0, 77.0, 390.0] {
                let g = c.gradient(x);
                for j in 0..3 {
                    let h = 1e-6 * p[j].abs().max(1.0);
                    let mut pp = p;
                    pp[j] += h;
                    let mut pm = p;
                    pm[j] -= h;
                    let fd = (Curve::from_params(c.kind(), &pp).eval(x)
                        - Curve::from_params(c.kind(), &pm).eval(x))
                        / (2.0 * h);
                    assert!(
                        (fd - g[j]).abs() < 1e-6 * g[j].abs().max(1.0),
                        "{c:?} x={x} j={j}"
                    );
                }
                let h = 1e-4;
                let fd = (c.eval(x + h) - c.eval(x - h)) / (2.0 * h);
                assert!((fd - c.slope(x)).abs() < 1e-8);
            }
        }
    }

    #[test]
    fn cosh_m1_is_accurate_for_small_arguments() {
        let t = 1e-5_f64;
        // Relative error of the series' leading term is t²/12 ≈ 1e-11; naive cosh(t) − 1 would lose 6 digits.
        assert!((cosh_m1(t) / (t * t / 2.0) - 1.0).abs() < 1e-10);
        assert!((cosh_m1(1.0) - (1.0_f64.cosh() - 1.0)).abs() < 1e-15);
    }
}
