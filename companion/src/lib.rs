//! sagscope companion.

pub mod associate;
pub mod ba;
pub mod bal;
pub mod config;
pub mod curves;
pub mod geometry;
pub mod ingest;
pub mod ledger;
pub mod readout;
pub mod replay;
pub mod report;
pub mod service;
pub mod solve;
pub mod span;
pub mod store;
pub mod triangulate;
