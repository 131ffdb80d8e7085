//! Exact catenary of one span in its vertical plane, and the sag figures the reports compare against.
//!
//! Span coordinates: `x` horizontal from support A (x = 0) to support B (x = `span_m`), `z` up, A at z = 0 and
//! B at z = `dh_m`. The curve is `z(x) = c·cosh((x − x_v)/c) + k` with the catenary parameter `c = H / w`
//! (horizontal tension over weight per metre), vertex at `x_v`.

/// Why a catenary could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CatenaryError {
    /// Span length, height difference or parameter is not finite or not positive.
    #[error("bad catenary input: span {span_m} m, dh {dh_m} m, parameter {parameter_m} m")]
    BadInput {
        /// Horizontal span, metres.
        span_m: f64,
        /// Height difference B − A, metres.
        dh_m: f64,
        /// Catenary parameter, metres.
        parameter_m: f64,
    },
    /// No catenary over this span has the requested sag.
    #[error("no catenary over {span_m} m has a sag of {sag_m} m")]
    SagUnreachable {
        /// Horizontal span, metres.
        span_m: f64,
        /// Requested sag, metres.
        sag_m: f64,
    },
}

/// The exact catenary of a span.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Catenary {
    /// Horizontal span A→B, metres.
    pub span_m: f64,
    /// Height of B above A, metres.
    pub dh_m: f64,
    /// Catenary parameter c = H / w, metres.
    pub parameter_m: f64,
    /// Horizontal position of the vertex, metres from A (may lie outside the span).
    pub vertex_x_m: f64,
    offset_m: f64,
}

/// The sag figures of a span (all in metres, positive downwards from the chord).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct SagTruth {
    /// Largest vertical distance between the chord and the curve.
    pub sag_m: f64,
    /// Horizontal position of that largest vertical distance, metres from A.
    pub sag_x_m: f64,
    /// Largest distance perpendicular to the chord (the paper's o-xy definition).
    pub perp_sag_m: f64,
    /// Vertical chord–curve distance at mid-span.
    pub mid_span_sag_m: f64,
    /// Horizontal position of the lowest point of the curve in the span, metres from A.
    pub low_point_x_m: f64,
    /// Height of that lowest point above A, metres.
    pub low_point_z_m: f64,
}

impl Catenary {
    /// The catenary with parameter `c` through A = (0, 0) and B = (`span_m`, `dh_m`).
    pub fn new(span_m: f64, dh_m: f64, parameter_m: f64) -> Result<Self, CatenaryError> {
        let bad = CatenaryError::BadInput {
            span_m,
            dh_m,
            parameter_m,
        };
        let valid = span_m.is_finite()
            && span_m > 0.0
            && dh_m.is_finite()
            && parameter_m.is_finite()
            && parameter_m > 0.0;
        if !valid {
            return Err(bad);
        }
        let c = parameter_m;
        let half = span_m / (2.0 * c);
        // z(L) − z(0) = 2c·sinh(L/2c)·sinh((L/2 − x_v)/c) = dh.
        let vertex_x_m = span_m / 2.0 - c * (dh_m / (2.0 * c * half.sinh())).asinh();
        let offset_m = -c * (vertex_x_m / c).cosh();
        let cat = Self {
            span_m,
            dh_m,
            parameter_m,
            vertex_x_m,
            offset_m,
        };
        if !cat.z_m(span_m).is_finite() {
            return Err(bad);
        }
        Ok(cat)
    }

    /// From the horizontal tension (N) and the weight per metre (N/m).
    pub fn from_tension(
        span_m: f64,
        dh_m: f64,
        horizontal_tension_n: f64,
        weight_n_per_m: f64,
    ) -> Result<Self, CatenaryError> {
        Self::new(span_m, dh_m, horizontal_tension_n / weight_n_per_m)
    }

    /// The catenary whose sag (largest vertical chord distance) is `sag_m`, found by bisection on the
    /// parameter (sag decreases monotonically as the parameter grows).
    pub fn from_sag(span_m: f64, dh_m: f64, sag_m: f64) -> Result<Self, CatenaryError> {
        if !(sag_m > 0.0 && sag_m.is_finite()) {
            return Err(CatenaryError::SagUnreachable { span_m, sag_m });
        }
        // Parabolic first guess c ≈ L² / (8 s).
        let guess = span_m * span_m / (8.0 * sag_m);
        let (mut lo, mut hi) = (guess / 64.0, guess * 64.0);
        let sag_at = |c: f64| Self::new(span_m, dh_m, c).map(|k| k.sag().sag_m);
        let (s_lo, s_hi) = (sag_at(lo)?, sag_at(hi)?);
        if !(s_hi <= sag_m && sag_m <= s_lo) {
            return Err(CatenaryError::SagUnreachable { span_m, sag_m });
        }
        for _ in 0..200 {
            let mid = 0.5 * (lo + hi);
            if sag_at(mid)? > sag_m {
                lo = mid;
            } else {
                hi = mid;
            }
            if hi - lo < 1e-12 * hi {
                break;
            }
        }
        Self::new(span_m, dh_m, 0.5 * (lo + hi))
    }

    /// Height of the curve above A at horizontal position `x_m`.
    pub fn z_m(&self, x_m: f64) -> f64 {
        let c = self.parameter_m;
        c * ((x_m - self.vertex_x_m) / c).cosh() + self.offset_m
    }

    /// Slope dz/dx at `x_m`.
    pub fn slope(&self, x_m: f64) -> f64 {
        ((x_m - self.vertex_x_m) / self.parameter_m).sinh()
    }

    /// Height of the chord A→B above A at `x_m`.
    pub fn chord_z_m(&self, x_m: f64) -> f64 {
        self.dh_m * x_m / self.span_m
    }

    /// Arc length from A to `x_m`.
    pub fn arc_length_m(&self, x_m: f64) -> f64 {
        let c = self.parameter_m;
        c * (((x_m - self.vertex_x_m) / c).sinh() - (-self.vertex_x_m / c).sinh())
    }

    /// Horizontal position where the arc length from A equals `s_m` (Newton on the arc length).
    pub fn x_at_arc_length(&self, s_m: f64) -> f64 {
        let mut x = s_m * self.span_m / self.arc_length_m(self.span_m);
        for _ in 0..30 {
            let f = self.arc_length_m(x) - s_m;
            let df = (1.0 + self.slope(x).powi(2)).sqrt();
            let step = f / df;
            x -= step;
            if step.abs() < 1e-12 {
                break;
            }
        }
        x
    }

    /// The sag figures, from the closed forms.
    pub fn sag(&self) -> SagTruth {
        let c = self.parameter_m;
        let chord_slope = self.dh_m / self.span_m;
        // Largest vertical distance where the curve is parallel to the chord: sinh((x − x_v)/c) = dh/L.
        let sag_x_m = (self.vertex_x_m + c * chord_slope.asinh()).clamp(0.0, self.span_m);
        let sag_m = self.chord_z_m(sag_x_m) - self.z_m(sag_x_m);
        let cos_slope = 1.0 / (1.0 + chord_slope * chord_slope).sqrt();
        let mid = self.span_m / 2.0;
        let low_point_x_m = self.vertex_x_m.clamp(0.0, self.span_m);
        SagTruth {
            sag_m,
            sag_x_m,
            perp_sag_m: sag_m * cos_slope,
            mid_span_sag_m: self.chord_z_m(mid) - self.z_m(mid),
            low_point_x_m,
            low_point_z_m: self.z_m(low_point_x_m),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute_force_sag(cat: &Catenary) -> (f64, f64) {
        let n = 200_000;
        let mut best = (0.0, 0.0);
        for i in 0..=n {
            let x = cat.span_m * i as f64 / n as f64;
            let d = cat.chord_z_m(x) - cat.z_m(x);
            if d > best.0 {
                best = (d, x);
            }
        }
        best
    }

    #[test]
    fn level_span_matches_closed_form() {
        // Level span: sag = c (cosh(L / 2c) − 1), vertex at mid-span.
        let (l, h, w) = (400.0, 30_000.0, 15.0);
        let cat = Catenary::from_tension(l, 0.0, h, w).unwrap();
        let c: f64 = h / w;
        let s = cat.sag();
        let closed = c * ((l / (2.0 * c)).cosh() - 1.0);
        assert!((s.sag_m - closed).abs() < 1e-9, "{} vs {}", s.sag_m, closed);
        assert!((s.sag_x_m - 200.0).abs() < 1e-9);
        assert!((s.mid_span_sag_m - closed).abs() < 1e-9);
        assert!((s.perp_sag_m - closed).abs() < 1e-12);
        // Parabolic approximation w L² / 8H within 0.1 % for this flat span.
        let parabola = w * l * l / (8.0 * h);
        assert!((s.sag_m - parabola).abs() / parabola < 1e-3);
        assert!((cat.z_m(l)).abs() < 1e-9);
        assert!((s.low_point_z_m + closed).abs() < 1e-9);
    }

    #[test]
    fn inclined_span_matches_brute_force_and_endpoints() {
        for (l, dh, c) in [
            (400.0, 60.0, 1500.0),
            (380.0, -45.0, 900.0),
            (415.0, 10.0, 3000.0),
        ] {
            let cat = Catenary::new(l, dh, c).unwrap();
            assert!(cat.z_m(0.0).abs() < 1e-9);
            assert!((cat.z_m(l) - dh).abs() < 1e-9);
            let s = cat.sag();
            let (bf, bx) = brute_force_sag(&cat);
            assert!((s.sag_m - bf).abs() < 1e-6, "{} vs {}", s.sag_m, bf);
            assert!((s.sag_x_m - bx).abs() < 0.05);
            // Perpendicular sag = vertical sag × cos(chord slope) (closed form).
            let beta = (dh / l).atan();
            assert!((s.perp_sag_m - s.sag_m * beta.cos()).abs() < 1e-12);
            // Inclined parabola approximation: sag ≈ L² / (8 c cos β) within 1 %.
            let approx = l * l / (8.0 * c * beta.cos());
            assert!(
                (s.sag_m - approx).abs() / approx < 0.01,
                "{} vs {}",
                s.sag_m,
                approx
            );
            // Brute-force perpendicular distance.
            let (ux, uz) = (beta.cos(), beta.sin());
            let mut perp: f64 = 0.0;
            for i in 0..=100_000 {
                let x = l * i as f64 / 100_000.0;
                let z = cat.z_m(x);
                perp = perp.max(x * uz - z * ux);
            }
            assert!((perp - s.perp_sag_m).abs() < 1e-6);
        }
    }

    #[test]
    fn from_sag_inverts_sag() {
        for (l, dh, target) in [(360.0, 0.0, 7.0), (415.0, 55.0, 17.0), (390.0, -30.0, 11.5)] {
            let cat = Catenary::from_sag(l, dh, target).unwrap();
            assert!((cat.sag().sag_m - target).abs() < 1e-7);
        }
        assert!(Catenary::from_sag(400.0, 0.0, 1e6).is_err());
        assert!(Catenary::from_sag(400.0, 0.0, f64::NAN).is_err());
        assert!(Catenary::new(-1.0, 0.0, 100.0).is_err());
    }

    #[test]
    fn arc_length_inverse() {
        let cat = Catenary::new(400.0, 40.0, 1200.0).unwrap();
        let total = cat.arc_length_m(400.0);
        assert!(total > (400.0f64.powi(2) + 40.0f64.powi(2)).sqrt());
        for s in [0.0, 10.0, 123.4, total] {
            let x = cat.x_at_arc_length(s);
            assert!((cat.arc_length_m(x) - s).abs() < 1e-9);
        }
    }
}
