//! sagscope firmware.

pub mod frame;
pub mod segment;
pub mod spacers;
pub mod telemetry;
pub mod keyframe;
pub mod source;
pub mod uplink;
pub mod detector;
pub mod config;
pub mod session;
pub mod pipeline;
