//! sagscope companion.

pub mod store;
