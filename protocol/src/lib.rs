#![cfg_attr(not(any(test, feature = "std")), no_std)]
//! sagscope wire protocol, shared by the onboard firmware and the ground companion.
//!
//! Layers, bottom to top (each usable on its own, all without allocation or a clock):
//! - [`packets`]: the wire types (`SessionHeader`, `Keyframe` + `Detection`, `Ack`, `Nack`,
//!   `Status`, `Sync`, the `Packet` enum), fixed-point and compact; [`quantize`] converts them
//!   to and from f64 / nalgebra domain values, checked.
//! - [`envelope`]: `[version][postcard(Packet)]`, `encode` into a caller's buffer and `decode`
//!   with typed errors.
//! - [`fragment`]: datagrams of at most 128 bytes (one MAVLink TUNNEL payload) with an 8-byte
//!   header; split and a bounded, timeout-driven reassembler.
//! - [`reliability`]: sans-IO selective repeat (sender with a bounded queue that hands back
//!   overflow, receiver that delivers exactly once and asks for gaps).
//! - with feature `std`: [`carrier`] (signed MAVLink 2 framing/parsing of a slim generated
//!   dialect) and [`link`] (the async `Link` trait, UDP and in-memory implementations).
//!
//! Shared geometry lives here too so both ends agree on it: [`camera`], [`geodesy`], [`frames`].
//! The wire format is specified in `docs/protocol.md`.

pub mod camera;
#[cfg(feature = "std")]
pub mod carrier;
pub mod envelope;
pub mod fragment;
pub mod frames;
pub mod geodesy;
#[cfg(feature = "std")]
pub mod link;
pub mod packets;
pub mod quantize;
pub mod reliability;
