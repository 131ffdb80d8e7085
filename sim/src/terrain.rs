//! Ground model: a height profile along the line through the towers plus seeded procedural relief.
//!
//! Heights are ENU z (metres above the origin's ellipsoidal height). The relief is a sum of cosines whose
//! amplitudes add up to half the configured peak-to-peak relief, so it can never exceed it.

use nalgebra::{Vector2, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One cosine of the relief.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Wave {
    k: Vector2<f64>,
    phase: f64,
    amplitude_m: f64,
}

/// The ground surface of a scenario.
#[derive(Debug, Clone, PartialEq)]
pub struct Terrain {
    /// Line axis vertices (ENU east, north) with their profile height (ENU z).
    axis: Vec<(Vector2<f64>, f64)>,
    waves: Vec<Wave>,
}

impl Terrain {
    /// A terrain whose profile passes through `axis` (horizontal position, profile height) vertices and carries
    /// `relief_m` peak-to-peak relief of typical wavelength `wavelength_m`.
    pub fn new(
        axis: Vec<(Vector2<f64>, f64)>,
        relief_m: f64,
        wavelength_m: f64,
        seed: u64,
    ) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7e88_a1e5);
        let weights = [0.5, 0.3, 0.2];
        let waves = weights
            .iter()
            .enumerate()
            .map(|(i, w)| {
                let lambda = wavelength_m / (1 << i) as f64;
                let angle: f64 = rng.random_range(0.0..std::f64::consts::TAU);
                Wave {
                    k: Vector2::new(angle.cos(), angle.sin()) * (std::f64::consts::TAU / lambda),
                    phase: rng.random_range(0.0..std::f64::consts::TAU),
                    amplitude_m: 0.5 * relief_m * w,
                }
            })
            .collect();
        Self { axis, waves }
    }

    /// Distance along the axis of the point closest to `p`, and the profile height there.
    fn profile(&self, p: Vector2<f64>) -> f64 {
        if self.axis.len() == 1 {
            return self.axis[0].1;
        }
        let mut best = (f64::INFINITY, self.axis[0].1);
        for w in self.axis.windows(2) {
            let (a, ha) = w[0];
            let (b, hb) = w[1];
            let ab = b - a;
            let len2 = ab.norm_squared().max(1e-12);
            let t = ((p - a).dot(&ab) / len2).clamp(0.0, 1.0);
            let d = (a + ab * t - p).norm_squared();
            if d < best.0 {
                best = (d, ha + (hb - ha) * t);
            }
        }
        best.1
    }

    /// The relief part alone at horizontal position `p`, metres.
    pub fn relief_m(&self, p: Vector2<f64>) -> f64 {
        self.waves
            .iter()
            .map(|w| w.amplitude_m * (w.k.dot(&p) + w.phase).cos())
            .sum()
    }

    /// Ground height (ENU z) at horizontal position (east, north).
    pub fn height_m(&self, east_m: f64, north_m: f64) -> f64 {
        let p = Vector2::new(east_m, north_m);
        self.profile(p) + self.relief_m(p)
    }

    /// The ground point below (east, north).
    pub fn ground_point(&self, east_m: f64, north_m: f64) -> Vector3<f64> {
        Vector3::new(east_m, north_m, self.height_m(east_m, north_m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn relief_is_bounded_and_profile_interpolates() {
        let axis = vec![
            (Vector2::new(0.0, 0.0), 0.0),
            (Vector2::new(0.0, 400.0), 40.0),
        ];
        let t = Terrain::new(axis.clone(), 22.0, 300.0, 7);
        let flat = Terrain::new(axis, 0.0, 300.0, 7);
        assert!((flat.height_m(0.0, 200.0) - 20.0).abs() < 1e-12);
        assert!((flat.height_m(30.0, 100.0) - 10.0).abs() < 1e-12);
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for i in 0..200 {
            for j in 0..200 {
                let r = t.relief_m(Vector2::new(i as f64 * 7.0, j as f64 * 7.0));
                lo = lo.min(r);
                hi = hi.max(r);
            }
        }
        assert!(hi - lo <= 22.0 + 1e-9);
        assert!(hi - lo > 5.0, "relief is present: {}", hi - lo);
    }
}
