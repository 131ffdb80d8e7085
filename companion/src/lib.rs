//! sagscope companion.

pub mod store;
pub mod readout;
pub mod report;
pub mod span;
