//! Ground ingest: from signed MAVLink TUNNEL frames to committed store rows and acknowledgements.
//!
//! - [`core`]: sans-IO state machine (per-sender reliability receivers, decode, batched commit, feedback
//!   only after commit).
//! - [`decode`]: wire packets → store records.
//! - [`capture`]: tlog-style raw capture files (record during `serve`, input of `replay`).
//! - [`survey`]: stored keyframes → the solve's input.
//! - [`serial`], [`transport`]: the serial line as a link, and `udpin:`/`udpout:`/`serial:` addresses.

pub mod capture;
pub mod core;
pub mod decode;
pub mod pipeline;
pub mod serial;
pub mod solver;
pub mod survey;
pub mod transport;

pub use self::core::{IngestCore, IngestCounters, SenderId};
pub use self::solver::AdjustedPose;
