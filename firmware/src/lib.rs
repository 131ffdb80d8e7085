//! sagscope firmware.

pub mod conductors;
pub mod config;
pub mod detector;
pub mod frame;
pub mod keyframe;
pub mod launch;
pub mod memory;
pub mod pipeline;
pub mod segment;
pub mod session;
pub mod soak;
pub mod source;
pub mod spacers;
pub mod telemetry;
pub mod ties;
pub mod uplink;
