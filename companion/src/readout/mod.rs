//! Live sag read-out during the flight: a compact, refreshing terminal table with a progress line per span
//! ([`table`]) and `NAMED_VALUE_FLOAT` messages (`SAG_S03`, sag in metres) to the ground control station's
//! MAVLink endpoint ([`gcs`]), which QGroundControl and Mission Planner show in their MAVLink inspectors
//! without plugins.

pub mod gcs;
pub mod table;

pub use gcs::{GcsError, GcsSender, encode_named_value_float, sag_value_name};
pub use table::{LiveTable, SpanProgress, render_table};
