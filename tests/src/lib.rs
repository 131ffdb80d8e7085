//! sagscope tests.
