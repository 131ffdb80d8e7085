//! Autopilot telemetry: MAVLink 2 common-dialect messages → checked samples → a bounded
//! time-ordered buffer → the camera pose at a frame's capture time.
//!
//! - [`sample`]: decode and check ATTITUDE_QUATERNION, GLOBAL_POSITION_INT, GPS_RAW_INT,
//!   GIMBAL_DEVICE_ATTITUDE_STATUS and SYSTEM_TIME (NaN, sentinels, non-unit quaternions are
//!   rejected and counted);
//! - [`buffer`]: per-stream rings, clock-jump and gap detection;
//! - [`pose`]: interpolation at a capture time (position linear in ENU, attitude slerp);
//! - [`input`]: the MAVLink connection (`udpin:`, `udpout:`, `serial:`) or an in-process channel,
//!   read on a thread of its own into a [`SharedTelemetry`] that the pipeline waits on.

pub mod buffer;
pub mod input;
pub mod pose;
pub mod sample;

pub use buffer::{BufferConfig, TelemetryBuffer, TelemetryStats};
pub use input::{SharedTelemetry, TelemetryCounters};
pub use pose::{CameraPose, PoseConfig, PoseUnavailable};
