//! Keyframe selection by travelled baseline.
//!
//! A frame with a pose becomes a keyframe when its camera centre is at least `baseline_m` from
//! the last keyframe's (so the radio budget holds at any ground speed, and hovering produces no
//! traffic). Frames without a pose cannot be measured; at most one of them per
//! `poseless_interval_us` is kept (sent as a pose-less keyframe so the ground sees the
//! detections and the gap), the others are skipped.

use nalgebra::Vector3;

/// Keyframe gates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KeyframeConfig {
    /// Travelled distance between keyframes, metres.
    pub baseline_m: f64,
    /// Least time between two pose-less keyframes, µs (`u64::MAX` = never send them).
    pub poseless_interval_us: u64,
}

impl Default for KeyframeConfig {
    fn default() -> Self {
        Self {
            baseline_m: 5.0,
            poseless_interval_us: 2_000_000,
        }
    }
}

/// The decision for one frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Process and send this frame.
    Keyframe,
    /// Not far enough from the last keyframe.
    TooClose,
    /// Pose-less, and a pose-less keyframe was sent recently.
    PoselessThrottled,
}

/// Baseline-based keyframe selector.
#[derive(Clone, Debug)]
pub struct KeyframeSelector {
    config: KeyframeConfig,
    last_centre_enu_m: Option<Vector3<f64>>,
    last_poseless_us: Option<u64>,
}

impl KeyframeSelector {
    /// A selector that takes the first posed frame it sees.
    pub fn new(config: KeyframeConfig) -> Self {
        Self {
            config,
            last_centre_enu_m: None,
            last_poseless_us: None,
        }
    }

    /// Decide for a frame captured at `time_us` with the camera centre (ENU, m), if known.
    /// A `Keyframe` decision is remembered as the new reference.
    pub fn decide(&mut self, time_us: u64, camera_centre_enu_m: Option<&Vector3<f64>>) -> Decision {
        match camera_centre_enu_m {
            Some(c) => {
                let far = self
                    .last_centre_enu_m
                    .is_none_or(|last| (c - last).norm() >= self.config.baseline_m);
                if far {
                    self.last_centre_enu_m = Some(*c);
                    Decision::Keyframe
                } else {
                    Decision::TooClose
                }
            }
            None => {
                let due = self.config.poseless_interval_us != u64::MAX
                    && self
                        .last_poseless_us
                        .is_none_or(|t| time_us.abs_diff(t) >= self.config.poseless_interval_us);
                if due {
                    self.last_poseless_us = Some(time_us);
                    Decision::Keyframe
                } else {
                    Decision::PoselessThrottled
                }
            }
        }
    }

    /// Forget the reference (e.g. after a clock jump or a new session origin).
    pub fn reset(&mut self) {
        self.last_centre_enu_m = None;
        self.last_poseless_us = None;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn baseline_spacing_at_any_speed() {
        for speed_m_s in [1.0, 5.0, 12.0] {
            let mut s = KeyframeSelector::new(KeyframeConfig::default());
            let mut kept = Vec::new();
            // 30 fps for 20 s.
            for k in 0..600u64 {
                let x = speed_m_s * k as f64 / 30.0;
                if s.decide(k * 33_333, Some(&Vector3::new(x, 0.0, 45.0))) == Decision::Keyframe {
                    kept.push(x);
                }
            }
            let travelled = speed_m_s * 599.0 / 30.0;
            let expected = (travelled / 5.0).floor() as usize + 1;
            assert!(
                kept.len().abs_diff(expected) <= 1,
                "{speed_m_s}: {} vs {expected}",
                kept.len()
            );
            for w in kept.windows(2) {
                assert!(w[1] - w[0] >= 5.0 && w[1] - w[0] < 5.0 + speed_m_s / 30.0 + 1e-9);
            }
        }
    }

    #[test]
    fn hovering_sends_nothing_and_poseless_is_throttled() {
        let mut s = KeyframeSelector::new(KeyframeConfig::default());
        let c = Vector3::new(1.0, 2.0, 3.0);
        assert_eq!(s.decide(0, Some(&c)), Decision::Keyframe);
        for k in 1..100 {
            assert_eq!(s.decide(k * 100_000, Some(&c)), Decision::TooClose);
        }
        assert_eq!(s.decide(0, None), Decision::Keyframe);
        assert_eq!(s.decide(1_000_000, None), Decision::PoselessThrottled);
        assert_eq!(s.decide(2_000_000, None), Decision::Keyframe);
    }
}
