//! sagscope sim: the synthetic survey that lets the whole system run and be measured with no hardware.
//!
//! - [`scenario`]: TOML scenario files, validated.
//! - [`catenary`], [`terrain`], [`world`]: the line (towers, bundles on exact catenaries, spacers, ground wires)
//!   and the ground, in the scenario's local ENU frame, with exact sag truth.
//! - [`render`]: the CPU camera renderer with per-frame ground truth (class and instance masks, projected
//!   spacer centres, visibility).
//! - [`dataset`]: training tiles (PNG + mask PNG + COCO JSON) with domain randomisation.
//! - [`flight`], [`sensors`], [`autopilot`]: trajectory, sensor noise and the MAVLink 2 autopilot emulator.
//! - [`link`], [`forwarder`], [`impaired_link`]: the impaired radio link (one seeded model; a UDP forwarder and
//!   a middleware over the protocol's `Link` trait).
//! - [`ledger`]: writers of `towers.csv`, `terrain.csv` and `truth.json`.

pub mod autopilot;
pub mod catenary;
pub mod cli;
pub mod dataset;
pub mod flight;
pub mod forwarder;
pub mod impaired_link;
pub mod ledger;
pub mod link;
pub mod render;
pub mod scenario;
pub mod sensors;
pub mod survey;
pub mod terrain;
pub mod world;
