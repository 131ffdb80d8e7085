//! The paper's sag read-out (Song et al. 2023, section 4.4 and Table 7), kept verbatim for comparison.
//!
//! In the paper's o-xy frame (origin at attachment A, x along AB, y perpendicular to AB, A = (0, 0) and
//! B = (L, 0)) an ordinary, unweighted least-squares parabola y = a0 + a1 x + a2 x² is fitted through all the
//! points of the span (the attachment points included), and "when the absolute value of y is the largest, … the
//! absolute value of y is the arc sag value": the sag is |y| at the parabola's vertex. Note that this measures
//! from the x axis (the chord only if the fit passes exactly through A and B), perpendicular to the chord.

use nalgebra::{Matrix3, Vector3};

/// Result of the paper's method.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaperSag {
    /// Parabola coefficients `[a0, a1, a2]`.
    pub coefficients: [f64; 3],
    /// Station of the vertex, m.
    pub vertex_x_m: f64,
    /// |y| at the vertex, m.
    pub sag_m: f64,
}

/// Unweighted least-squares parabola through `points_oxy` (x, y) in metres.
pub fn least_squares_parabola(points_oxy: &[(f64, f64)]) -> Option<[f64; 3]> {
    if points_oxy.len() < 3 {
        return None;
    }
    let xs = points_oxy
        .iter()
        .map(|p| p.0.abs())
        .fold(0.0, f64::max)
        .max(1.0);
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for &(x, y) in points_oxy {
        let t = x / xs;
        let a = Vector3::new(1.0, t, t * t);
        ata += a * a.transpose();
        atb += y * a;
    }
    let b = ata.try_inverse()? * atb;
    let c = [b[0], b[1] / xs, b[2] / (xs * xs)];
    c.iter().all(|v| v.is_finite()).then_some(c)
}

/// The paper's sag: |y| at the vertex of the least-squares parabola through all points.
pub fn paper_sag(points_oxy: &[(f64, f64)]) -> Option<PaperSag> {
    let c = least_squares_parabola(points_oxy)?;
    if c[2] == 0.0 {
        return None;
    }
    let xv = -c[1] / (2.0 * c[2]);
    let yv = c[0] + c[1] * xv + c[2] * xv * xv;
    Some(PaperSag {
        coefficients: c,
        vertex_x_m: xv,
        sag_m: yv.abs(),
    })
}
