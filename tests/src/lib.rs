//! sagscope cross-crate end-to-end tests.
//!
//! The tests live in `tests/tests/`: `survey_smoke.rs` runs `scenarios/smoke.toml` through the real programs
//! (the `sagscope-sim` binary re-executed as the onboard and the ground, loopback UDP, signing on, a lossy link)
//! with and without a ground restart mid-survey, using [`sagscope_sim::survey::runner`].
