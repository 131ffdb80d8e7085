//! sagscope companion.
