//! A bounded, time-ordered buffer of telemetry samples, one ring per stream.
//!
//! Samples are kept in boot-time order per stream; each ring holds at most `capacity` samples
//! and drops its oldest when full (bounded memory for any flight length). The buffer watches
//! the autopilot clock: a time that goes back by more than `clock_jump_back_us` (an autopilot
//! reboot, or a replayed log) clears every stream and is counted as a clock jump; a smaller step
//! back is an out-of-order sample and is dropped; a forward step larger than `gap_us` within a
//! stream is counted as a gap (the pose interpolation refuses to bridge it).

use super::sample::{AttitudeSample, FixSample, GimbalSample, PositionSample, Sample};
use std::collections::VecDeque;

/// Bounds and gates of the [`TelemetryBuffer`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BufferConfig {
    /// Samples kept per stream.
    pub capacity: usize,
    /// A backward step of the clock larger than this clears the buffer (µs).
    pub clock_jump_back_us: u64,
    /// A forward step within one stream larger than this is counted as a gap (µs).
    pub gap_us: u64,
}

impl Default for BufferConfig {
    fn default() -> Self {
        Self {
            capacity: 1024,
            clock_jump_back_us: 1_000_000,
            gap_us: 500_000,
        }
    }
}

/// Counters of what the buffer saw.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct TelemetryStats {
    /// Samples stored.
    pub accepted: u64,
    /// Samples older than the newest of their stream (small step back), dropped.
    pub out_of_order: u64,
    /// Clock jumps backwards (buffer cleared).
    pub clock_jumps: u64,
    /// Forward gaps larger than `gap_us` within a stream.
    pub gaps: u64,
    /// Samples evicted because a ring was full.
    pub evicted: u64,
}

/// One time-ordered ring.
#[derive(Clone, Debug)]
pub struct Ring<T> {
    items: VecDeque<T>,
    capacity: usize,
}

impl<T: Copy + Timed> Ring<T> {
    fn new(capacity: usize) -> Self {
        Self {
            items: VecDeque::with_capacity(capacity.min(4096)),
            capacity: capacity.max(2),
        }
    }

    /// Newest sample.
    pub fn newest(&self) -> Option<&T> {
        self.items.back()
    }

    /// Number of samples held.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// The samples at or before and at or after `t_us` (equal when one sits exactly at `t_us`).
    pub fn bracket(&self, t_us: u64) -> (Option<&T>, Option<&T>) {
        let idx = self.items.partition_point(|s| s.time_us() < t_us);
        let after = self.items.get(idx);
        if let Some(a) = after
            && a.time_us() == t_us
        {
            return (Some(a), Some(a));
        }
        let before = idx.checked_sub(1).and_then(|i| self.items.get(i));
        (before, after)
    }

    /// Newest sample at or before `t_us`.
    pub fn at_or_before(&self, t_us: u64) -> Option<&T> {
        let idx = self.items.partition_point(|s| s.time_us() <= t_us);
        idx.checked_sub(1).and_then(|i| self.items.get(i))
    }

    fn push(&mut self, item: T) -> bool {
        let evicted = self.items.len() >= self.capacity;
        if evicted {
            self.items.pop_front();
        }
        self.items.push_back(item);
        evicted
    }

    fn clear(&mut self) {
        self.items.clear();
    }
}

/// Anything with a boot-time stamp.
pub trait Timed {
    /// Boot time, µs.
    fn time_us(&self) -> u64;
}

macro_rules! timed {
    ($($t:ty),*) => {$(impl Timed for $t { fn time_us(&self) -> u64 { self.time_us } })*};
}
timed!(PositionSample, AttitudeSample, GimbalSample, FixSample);

/// What [`TelemetryBuffer::push`] did with a sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PushOutcome {
    /// Stored.
    Stored,
    /// Stored after clearing the buffer for a clock jump back.
    StoredAfterClockJump,
    /// Dropped: older than the newest sample of its stream.
    OutOfOrder,
    /// A clock sample (SYSTEM_TIME) or a fix before any boot time was known: used for clock
    /// tracking only.
    ClockOnly,
}

/// The telemetry buffer.
#[derive(Clone, Debug)]
pub struct TelemetryBuffer {
    config: BufferConfig,
    /// GLOBAL_POSITION_INT.
    pub positions: Ring<PositionSample>,
    /// ATTITUDE_QUATERNION.
    pub attitudes: Ring<AttitudeSample>,
    /// GIMBAL_DEVICE_ATTITUDE_STATUS.
    pub gimbals: Ring<GimbalSample>,
    /// GPS_RAW_INT.
    pub fixes: Ring<FixSample>,
    newest_clock_us: Option<u64>,
    stats: TelemetryStats,
}

impl TelemetryBuffer {
    /// An empty buffer.
    pub fn new(config: BufferConfig) -> Self {
        Self {
            config,
            positions: Ring::new(config.capacity),
            attitudes: Ring::new(config.capacity),
            gimbals: Ring::new(config.capacity),
            fixes: Ring::new(config.capacity),
            newest_clock_us: None,
            stats: TelemetryStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> TelemetryStats {
        self.stats
    }

    /// Samples held, all streams together (at most 4 × capacity).
    pub fn held(&self) -> usize {
        self.positions.len() + self.attitudes.len() + self.gimbals.len() + self.fixes.len()
    }

    /// Newest autopilot boot time seen in any message, µs.
    pub fn newest_time_us(&self) -> Option<u64> {
        self.newest_clock_us
    }

    /// Clear every stream (the clock-jump handling, also usable on a link reset).
    pub fn clear(&mut self) {
        self.positions.clear();
        self.attitudes.clear();
        self.gimbals.clear();
        self.fixes.clear();
        self.newest_clock_us = None;
    }

    /// Store one sample.
    pub fn push(&mut self, sample: Sample) -> PushOutcome {
        let t_us = match &sample {
            Sample::Position(s) => s.time_us,
            Sample::Attitude(s) => s.time_us,
            Sample::Gimbal(s) => s.time_us,
            Sample::Clock(s) => s.time_us,
            Sample::Fix(_) => match self.newest_clock_us {
                Some(t) => t,
                None => return PushOutcome::ClockOnly,
            },
        };
        let mut jumped = false;
        if let Some(newest) = self.newest_clock_us
            && t_us + self.config.clock_jump_back_us < newest
        {
            tracing::warn!(
                from_us = newest,
                to_us = t_us,
                "autopilot clock jumped back; telemetry buffer cleared"
            );
            self.clear();
            self.stats.clock_jumps += 1;
            jumped = true;
        }
        self.newest_clock_us = Some(self.newest_clock_us.map_or(t_us, |n| n.max(t_us)));
        let gap_us = self.config.gap_us;
        let stats = &mut self.stats;
        let outcome = match sample {
            Sample::Position(s) => push_ordered(&mut self.positions, s, gap_us, stats),
            Sample::Attitude(s) => push_ordered(&mut self.attitudes, s, gap_us, stats),
            Sample::Gimbal(s) => push_ordered(&mut self.gimbals, s, gap_us, stats),
            Sample::Fix(mut s) => {
                s.time_us = t_us;
                push_ordered(&mut self.fixes, s, u64::MAX, stats)
            }
            Sample::Clock(_) => PushOutcome::ClockOnly,
        };
        match outcome {
            PushOutcome::Stored if jumped => PushOutcome::StoredAfterClockJump,
            o => o,
        }
    }
}

fn push_ordered<T: Copy + Timed>(
    ring: &mut Ring<T>,
    item: T,
    gap_us: u64,
    stats: &mut TelemetryStats,
) -> PushOutcome {
    if let Some(last) = ring.newest() {
        let last_t = last.time_us();
        if item.time_us() < last_t {
            stats.out_of_order += 1;
            return PushOutcome::OutOfOrder;
        }
        if item.time_us() - last_t > gap_us {
            stats.gaps += 1;
            tracing::debug!(gap_us = item.time_us() - last_t, "telemetry gap");
        }
    }
    if ring.push(item) {
        stats.evicted += 1;
    }
    stats.accepted += 1;
    PushOutcome::Stored
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn att(t_us: u64) -> Sample {
        Sample::Attitude(AttitudeSample {
            time_us: t_us,
            ned_from_body: UnitQuaternion::identity(),
        })
    }

    #[test]
    fn ring_is_bounded_and_brackets() {
        let mut b = TelemetryBuffer::new(BufferConfig {
            capacity: 4,
            ..Default::default()
        });
        for k in 0..10u64 {
            assert_eq!(b.push(att(k * 100)), PushOutcome::Stored);
        }
        assert_eq!(b.attitudes.len(), 4);
        assert_eq!(b.stats().evicted, 6);
        let (lo, hi) = b.attitudes.bracket(750);
        assert_eq!((lo.unwrap().time_us, hi.unwrap().time_us), (700, 800));
        let (lo, hi) = b.attitudes.bracket(800);
        assert_eq!((lo.unwrap().time_us, hi.unwrap().time_us), (800, 800));
        assert!(b.attitudes.bracket(950).1.is_none());
        assert!(b.attitudes.bracket(100).0.is_none());
    }

    #[test]
    fn out_of_order_gap_and_clock_jump() {
        let mut b = TelemetryBuffer::new(BufferConfig::default());
        b.push(att(10_000_000));
        assert_eq!(b.push(att(9_900_000)), PushOutcome::OutOfOrder);
        b.push(att(11_000_000));
        assert_eq!(b.stats().gaps, 1);
        assert_eq!(b.push(att(50_000)), PushOutcome::StoredAfterClockJump);
        assert_eq!(b.stats().clock_jumps, 1);
        assert_eq!(b.attitudes.len(), 1);
        assert_eq!(b.newest_time_us(), Some(50_000));
    }
}
