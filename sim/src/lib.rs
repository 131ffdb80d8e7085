//! sagscope sim.
