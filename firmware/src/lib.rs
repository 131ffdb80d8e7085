//! sagscope firmware.

pub mod frame;
pub mod segment;
