//! The end-to-end survey (issue 8): one command runs the sim world and autopilot, the onboard program on
//! rendered frames, the impaired link and the ground program, as separate processes on loopback UDP with
//! signing on, and prints the final per-span table.
//!
//! - [`overrides`]: `--set key.path=value` on the scenario TOML.
//! - [`onboard`], [`ground`]: the hidden `sagscope-sim onboard …` / `sagscope-sim ground serve …` entry points
//!   (contract 6 arguments) that the runner re-executes itself as, so `cargo run -p sagscope-sim` needs no other
//!   binary.
//! - [`runner`]: the orchestration.
//! - [`table`]: the per-span table and accuracy summary from `spans.csv`.
//! - [`meter`]: the byte-counting relay that measures the link's use.
//! - [`bench`]: `bench-accuracy`, the seeded accuracy and performance benchmark over the reference scenarios.

pub mod bench;
pub mod ground;
pub mod meter;
pub mod onboard;
pub mod overrides;
pub mod runner;
pub mod table;
