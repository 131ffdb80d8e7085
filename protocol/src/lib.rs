#![cfg_attr(not(any(test, feature = "std")), no_std)]
//! sagscope wire protocol.

pub mod camera;
pub mod envelope;
pub mod fragment;
pub mod frames;
pub mod geodesy;
pub mod packets;
pub mod quantize;
