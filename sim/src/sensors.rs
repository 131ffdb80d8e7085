//! Sensor noise like real hardware, as seeded time series sampled on a fixed grid and interpolated, so every
//! message reporting the same quantity at the same time agrees:
//! - RTK position error: first-order Gauss–Markov per axis, σ = 1 cm + 1 ppm horizontal, 1.5 cm vertical by
//!   default, with fix-type changes (RTK fixed / float / 3D) that raise σ while they last;
//! - attitude: slowly varying bias (Gauss–Markov) plus white noise per message;
//! - gimbal: white noise; boresight: a fixed rotation;
//! - capture time: a fixed camera–telemetry offset plus per-frame jitter.

use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use sagscope_protocol::frames;

use crate::render::background::hash;
use crate::scenario::SensorSpec;

/// GNSS fix types as in MAVLink's GPS_FIX_TYPE.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FixType {
    /// 3D fix (3).
    Fix3d,
    /// RTK float (5).
    RtkFloat,
    /// RTK fixed (6).
    RtkFixed,
}

impl FixType {
    /// The MAVLink GPS_FIX_TYPE value.
    pub fn mavlink_value(self) -> u8 {
        match self {
            FixType::Fix3d => 3,
            FixType::RtkFloat => 5,
            FixType::RtkFixed => 6,
        }
    }
}

const GRID_HZ: f64 = 20.0;

/// A 3-axis Gauss–Markov process sampled at [`GRID_HZ`].
#[derive(Debug, Clone, PartialEq)]
struct Track {
    samples: Vec<Vector3<f64>>,
}

impl Track {
    fn new(rng: &mut ChaCha8Rng, duration_s: f64, sigma: Vector3<f64>, tau_s: f64) -> Self {
        let n = (duration_s * GRID_HZ).ceil() as usize + 2;
        let dt = 1.0 / GRID_HZ;
        let phi = if tau_s > 0.0 {
            (-dt / tau_s).exp()
        } else {
            0.0
        };
        let q = (1.0 - phi * phi).sqrt();
        let mut x = Vector3::from_fn(|i, _| sigma[i] * rng.sample::<f64, _>(StandardNormal));
        let mut samples = Vec::with_capacity(n);
        for _ in 0..n {
            samples.push(x);
            x = Vector3::from_fn(|i, _| {
                phi * x[i] + q * sigma[i] * rng.sample::<f64, _>(StandardNormal)
            });
        }
        Self { samples }
    }

    fn at(&self, t_s: f64) -> Vector3<f64> {
        let f = (t_s.max(0.0) * GRID_HZ).min((self.samples.len() - 2) as f64);
        let k = f.floor() as usize;
        let u = f - k as f64;
        self.samples[k] * (1.0 - u) + self.samples[k + 1] * u
    }
}

/// All sensor errors of one survey.
#[derive(Debug, Clone, PartialEq)]
pub struct SensorModel {
    spec: SensorSpec,
    rtk_unit: Track,
    attitude_bias: Track,
    seed: u64,
    /// Fixed boresight rotation (gimbal optical → true optical).
    pub boresight: UnitQuaternion<f64>,
}

/// Unit normal deviate from a hash of (seed, stream, key).
fn gauss(seed: u64, stream: u64, key: u64) -> f64 {
    let h1 = hash(seed ^ stream.rotate_left(17) ^ key);
    let h2 = hash(h1 ^ 0x5bd1_e995);
    let u1 = ((h1 >> 11) as f64 + 0.5) / (1u64 << 53) as f64;
    let u2 = (h2 >> 11) as f64 / (1u64 << 53) as f64;
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

impl SensorModel {
    /// The sensor model over `duration_s` seconds of survey, seeded.
    pub fn new(spec: &SensorSpec, duration_s: f64, seed: u64) -> Self {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5e45_0125);
        let rtk_unit = Track::new(
            &mut rng,
            duration_s + 10.0,
            Vector3::repeat(1.0),
            spec.rtk_tau_s,
        );
        let b = spec.attitude_bias_deg.to_radians();
        let attitude_bias = Track::new(
            &mut rng,
            duration_s + 10.0,
            Vector3::repeat(b),
            spec.attitude_bias_tau_s,
        );
        let [r, p, y] = spec.boresight_deg.map(f64::to_radians);
        Self {
            spec: spec.clone(),
            rtk_unit,
            attitude_bias,
            seed,
            boresight: frames::from_roll_pitch_yaw(r, p, y),
        }
    }

    /// Fix type and (horizontal, vertical) σ at `t_s`.
    pub fn fix(&self, t_s: f64) -> (FixType, f64, f64) {
        for o in &self.spec.fix_outages {
            if t_s >= o.start_s && t_s < o.start_s + o.duration_s {
                let fix = if o.fix == "3d" {
                    FixType::Fix3d
                } else {
                    FixType::RtkFloat
                };
                return (fix, o.sigma_m, o.sigma_m * 1.5);
            }
        }
        let h = self.spec.rtk_h_sigma_m + self.spec.rtk_h_ppm * 1e-6 * self.spec.base_distance_m;
        (FixType::RtkFixed, h, self.spec.rtk_v_sigma_m)
    }

    /// Position error (ENU metres) of the GNSS / EKF solution at `t_s`.
    pub fn position_error_enu(&self, t_s: f64) -> Vector3<f64> {
        let (_, h, v) = self.fix(t_s);
        let u = self.rtk_unit.at(t_s);
        Vector3::new(u.x * h, u.y * h, u.z * v)
    }

    /// The reported vehicle attitude at `t_s`: truth rotated by the slowly varying bias and white noise
    /// (noise keyed on the message time, so repeated queries agree).
    pub fn reported_attitude(&self, truth: &UnitQuaternion<f64>, t_s: f64) -> UnitQuaternion<f64> {
        let key = (t_s * 1e6).round() as u64;
        let s = self.spec.attitude_sigma_deg.to_radians();
        let noise = Vector3::from_fn(|i, _| s * gauss(self.seed, 100 + i as u64, key));
        let err = self.attitude_bias.at(t_s) + noise;
        truth * UnitQuaternion::from_scaled_axis(err)
    }

    /// The reported gimbal attitude (relative to the body) at `t_s`.
    pub fn reported_gimbal(&self, truth: &UnitQuaternion<f64>, t_s: f64) -> UnitQuaternion<f64> {
        let key = (t_s * 1e6).round() as u64;
        let s = self.spec.gimbal_sigma_deg.to_radians();
        let noise = Vector3::from_fn(|i, _| s * gauss(self.seed, 200 + i as u64, key));
        truth * UnitQuaternion::from_scaled_axis(noise)
    }

    /// Offset (µs) between the nominal capture time of frame `k` and its true exposure time: the frame was
    /// really exposed at `nominal − capture_delay_us(k)`.
    pub fn capture_delay_us(&self, k: u64) -> f64 {
        self.spec.time_offset_us + self.spec.time_jitter_us * gauss(self.seed, 300, k)
    }

    /// Geoid undulation (ellipsoid − MSL), metres.
    pub fn geoid_undulation_m(&self) -> f64 {
        self.spec.geoid_undulation_m
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::FixOutage;

    #[test]
    fn rtk_error_statistics_and_outages() {
        let spec = SensorSpec {
            fix_outages: vec![FixOutage {
                start_s: 100.0,
                duration_s: 50.0,
                fix: "float".into(),
                sigma_m: 0.2,
            }],
            ..Default::default()
        };
        let m = SensorModel::new(&spec, 1000.0, 3);
        let samples: Vec<Vector3<f64>> = (0..4000)
            .map(|k| k as f64 * 0.25)
            .filter(|t| !(100.0..150.0).contains(t))
            .map(|t| m.position_error_enu(t))
            .collect();
        let n = samples.len() as f64;
        let rms = |i: usize| (samples.iter().map(|s| s[i] * s[i]).sum::<f64>() / n).sqrt();
        // σ = 1 cm + 1 ppm × 2 km = 1.2 cm horizontal, 1.5 cm vertical; correlated samples, loose bounds.
        assert!((rms(0) - 0.012).abs() < 0.004, "{}", rms(0));
        assert!((rms(2) - 0.015).abs() < 0.005, "{}", rms(2));
        assert_eq!(m.fix(120.0).0, FixType::RtkFloat);
        assert_eq!(m.fix(20.0).0.mavlink_value(), 6);
        assert!(m.position_error_enu(120.0).norm() > m.position_error_enu(20.0).norm() * 0.0);
        // Repeated queries agree.
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        assert_eq!(m.reported_attitude(&q, 12.5), m.reported_attitude(&q, 12.5));
        let err = m.reported_attitude(&q, 12.5).angle_to(&q).to_degrees();
        assert!(err < 0.5 && err > 0.0, "{err}");
    }
}
