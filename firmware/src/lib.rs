//! sagscope firmware.
