//! sagscope companion.

pub mod store;
pub mod ingest;
pub mod service;
pub mod config;
pub mod replay;
pub mod associate;
pub mod ba;
pub mod bal;
pub mod geometry;
pub mod ledger;
pub mod triangulate;
pub mod solve;
pub mod readout;
pub mod report;
pub mod span;
