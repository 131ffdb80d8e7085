//! The MAVLink 2 carrier (feature `std`): our datagrams ride in TUNNEL (id 385) messages of a
//! slim dialect generated from `protocol/mavlink/sagscope.xml`, signed by default.
//!
//! [`Carrier`] is sans-IO like the rest of the crate: [`Carrier::encode_tunnel`] turns a
//! datagram into the bytes of one signed MAVLink frame; [`Carrier::push_bytes`] takes bytes as
//! they come off a link (one UDP datagram, or any chunk of a serial stream) and
//! [`Carrier::next_message`] yields the verified messages. Unsigned, wrongly signed, replayed,
//! corrupted and unknown frames are dropped and counted in [`CarrierStats`], never passed on;
//! the parser resynchronises on the next start byte.
//!
//! Signing follows the MAVLink 2 spec via rust-mavlink's `SigningData`: SHA-256-48 over key +
//! frame, a 48-bit timestamp in 10 µs units since 2015-01-01 that must grow per
//! (link id, system, component) stream; a new stream more than a minute older than the newest
//! timestamp seen is refused.

use std::path::Path;

use mavlink_core::{
    MAVLinkV2MessageRaw, MavHeader, MavlinkVersion, Message, SigningConfig, SigningData,
};

/// The generated slim dialect: `minimal.xml` + `NAMED_VALUE_FLOAT` + `TUNNEL` without its enum.
#[allow(
    missing_docs,
    deprecated,
    non_camel_case_types,
    non_snake_case,
    unexpected_cfgs,
    unused_imports,
    clippy::all,
    clippy::pedantic
)]
pub mod dialect {
    include!(concat!(env!("OUT_DIR"), "/mavlink/sagscope_dialect.rs"));
}

pub use dialect::MavMessage;
/// The `mavlink-core` this carrier is built on (same version for every crate of the workspace).
pub use mavlink_core;

/// TUNNEL `payload_type` of sagscope datagrams (local range, ≥ 32768).
pub const SAGSCOPE_PAYLOAD_TYPE: u16 = 32800;
/// TUNNEL message id.
pub const TUNNEL_ID: u32 = 385;
/// CRC_EXTRA of TUNNEL (unchanged from common.xml).
pub const TUNNEL_CRC_EXTRA: u8 = 147;

const STX_V2: u8 = 0xfd;
const STX_V1: u8 = 0xfe;
const HEADER_LEN: usize = 10; // STX + 9 header bytes
const CHECKSUM_LEN: usize = 2;
const SIGNATURE_LEN: usize = 13;
const IFLAG_SIGNED: u8 = 0x01;
/// Bytes held at most while waiting for the rest of a frame.
const MAX_BUFFERED: usize = 4096;

/// A 32-byte MAVLink 2 signing key. `Debug` does not print it.
#[derive(Clone, PartialEq, Eq)]
pub struct SigningKey(pub [u8; 32]);

impl core::fmt::Debug for SigningKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("SigningKey(..)")
    }
}

/// A signing key that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// Not 64 hex digits.
    #[error("signing key must be 64 hex digits (32 bytes), got {len} characters")]
    BadLength {
        /// Characters found (after trimming whitespace).
        len: usize,
    },
    /// Not hexadecimal.
    #[error("signing key is not hexadecimal: {0}")]
    BadHex(#[from] hex::FromHexError),
    /// The key file cannot be read.
    #[error("cannot read key file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
}

impl SigningKey {
    /// Parse 64 hex digits (surrounding whitespace ignored).
    pub fn from_hex(text: &str) -> Result<Self, KeyError> {
        let text = text.trim();
        if text.len() != 64 {
            return Err(KeyError::BadLength { len: text.len() });
        }
        let mut key = [0u8; 32];
        hex::decode_to_slice(text, &mut key)?;
        Ok(Self(key))
    }

    /// Read a file holding 64 hex digits.
    pub fn from_file(path: &Path) -> Result<Self, KeyError> {
        let text = std::fs::read_to_string(path).map_err(|source| KeyError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_hex(&text)
    }

    /// The key as 64 lowercase hex digits.
    pub fn to_hex(&self) -> String {
        hex::encode(self.0)
    }
}

/// Identity and security settings of one end of the link.
#[derive(Debug, Clone)]
pub struct CarrierConfig {
    /// Our MAVLink system id.
    pub system_id: u8,
    /// Our MAVLink component id.
    pub component_id: u8,
    /// TUNNEL `target_system` we address (0 = broadcast).
    pub target_system: u8,
    /// TUNNEL `target_component` we address (0 = broadcast).
    pub target_component: u8,
    /// Signing key; `None` disables signing altogether (tests and interop experiments only).
    pub key: Option<SigningKey>,
    /// MAVLink 2 signing link id.
    pub link_id: u8,
    /// Accept unsigned frames (default `false`).
    pub allow_unsigned: bool,
}

impl CarrierConfig {
    /// Signed, `allow_unsigned = false`, broadcast target.
    pub fn signed(system_id: u8, component_id: u8, key: SigningKey, link_id: u8) -> Self {
        Self {
            system_id,
            component_id,
            target_system: 0,
            target_component: 0,
            key: Some(key),
            link_id,
            allow_unsigned: false,
        }
    }
}

/// Counters of a [`Carrier`]. Every dropped frame is counted under exactly one cause.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CarrierStats {
    /// Frames encoded.
    pub sent: u64,
    /// Verified frames passed on.
    pub received: u64,
    /// Unsigned frames refused (MAVLink 2 without signature, or MAVLink 1).
    pub unsigned_rejected: u64,
    /// Signed frames whose signature does not match our key.
    pub bad_signature: u64,
    /// Correctly signed frames with a timestamp not newer than the stream's last (replay) or
    /// too old for a new stream.
    pub replayed: u64,
    /// Frames with a bad checksum (or a message id this dialect does not know).
    pub bad_crc: u64,
    /// Frames with incompatibility flags we do not support.
    pub bad_flags: u64,
    /// Frames that passed the checks but whose payload does not parse.
    pub bad_payload: u64,
    /// Bytes skipped while looking for a start byte.
    pub garbage_bytes: u64,
}

/// A message that cannot be encoded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CarrierError {
    /// A datagram longer than a TUNNEL payload.
    #[error("datagram of {len} bytes exceeds the 128-byte TUNNEL payload")]
    DatagramTooLong {
        /// Length given.
        len: usize,
    },
    /// The dialect cannot encode this message.
    #[error("message id {id} cannot be encoded")]
    Encode {
        /// Message id.
        id: u32,
    },
}

/// A verified incoming message.
#[derive(Debug, Clone, PartialEq)]
pub struct Incoming {
    /// Sender's system id.
    pub system_id: u8,
    /// Sender's component id.
    pub component_id: u8,
    /// MAVLink sequence number.
    pub sequence: u8,
    /// Whether it was signed (always true unless `allow_unsigned`).
    pub signed: bool,
    /// The message.
    pub message: MavMessage,
}

impl Incoming {
    /// The sagscope datagram inside, if this is a TUNNEL with our payload type.
    pub fn sagscope_datagram(&self) -> Option<&[u8]> {
        match &self.message {
            MavMessage::TUNNEL(tunnel) if tunnel.payload_type == SAGSCOPE_PAYLOAD_TYPE => {
                let len = usize::from(tunnel.payload_length).min(tunnel.payload.len());
                Some(&tunnel.payload[..len])
            }
            _ => None,
        }
    }
}

/// Signed MAVLink 2 framing and parsing for one end of the link.
pub struct Carrier {
    config: CarrierConfig,
    signing: Option<SigningData>,
    sequence: u8,
    buffer: Vec<u8>,
    stats: CarrierStats,
}

impl Carrier {
    /// A carrier with the given identity and signing settings.
    pub fn new(config: CarrierConfig) -> Self {
        let signing = config.key.as_ref().map(|key| {
            SigningData::from_config(SigningConfig::new(
                key.0,
                config.link_id,
                true,
                config.allow_unsigned,
            ))
        });
        Self {
            config,
            signing,
            sequence: 0,
            buffer: Vec::new(),
            stats: CarrierStats::default(),
        }
    }

    /// Counters so far.
    pub fn stats(&self) -> CarrierStats {
        self.stats
    }

    /// The settings.
    pub fn config(&self) -> &CarrierConfig {
        &self.config
    }

    /// One frame carrying `datagram` in a TUNNEL with [`SAGSCOPE_PAYLOAD_TYPE`].
    pub fn encode_tunnel(&mut self, datagram: &[u8]) -> Result<Vec<u8>, CarrierError> {
        let mut tunnel = dialect::TUNNEL_DATA {
            target_system: self.config.target_system,
            target_component: self.config.target_component,
            payload_type: SAGSCOPE_PAYLOAD_TYPE,
            payload_length: 0,
            payload: [0; 128],
        };
        if datagram.len() > tunnel.payload.len() {
            return Err(CarrierError::DatagramTooLong {
                len: datagram.len(),
            });
        }
        tunnel.payload[..datagram.len()].copy_from_slice(datagram);
        tunnel.payload_length = datagram.len() as u8;
        self.encode(&MavMessage::TUNNEL(tunnel))
    }

    /// One frame carrying any message of the dialect (e.g. `NAMED_VALUE_FLOAT` to a GCS).
    pub fn encode(&mut self, message: &MavMessage) -> Result<Vec<u8>, CarrierError> {
        let header = MavHeader {
            system_id: u32::from(self.config.system_id),
            component_id: self.config.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut raw = MAVLinkV2MessageRaw::new();
        match &self.signing {
            Some(signing) => {
                raw.serialize_message_for_signing(header, message);
                signing.sign_message(&mut raw);
            }
            None => raw.serialize_message(header, message),
        }
        if raw.message_id() != message.message_id() {
            return Err(CarrierError::Encode {
                id: message.message_id(),
            });
        }
        self.stats.sent += 1;
        Ok(raw.raw_bytes().to_vec())
    }

    /// Take bytes as they arrive (a UDP datagram or a chunk of a serial stream).
    pub fn push_bytes(&mut self, bytes: &[u8]) {
        self.buffer.extend_from_slice(bytes);
        if self.buffer.len() > MAX_BUFFERED {
            let excess = self.buffer.len() - MAX_BUFFERED;
            self.buffer.drain(..excess);
            self.stats.garbage_bytes += excess as u64;
        }
    }

    /// Next verified message from the bytes pushed so far; `None` when more bytes are needed.
    pub fn next_message(&mut self) -> Option<Incoming> {
        loop {
            let start = self.buffer.iter().position(|&b| b == STX_V2 || b == STX_V1);
            let Some(start) = start else {
                self.stats.garbage_bytes += self.buffer.len() as u64;
                self.buffer.clear();
                return None;
            };
            if start > 0 {
                self.buffer.drain(..start);
                self.stats.garbage_bytes += start as u64;
            }
            if self.buffer[0] == STX_V1 {
                // MAVLink 1 cannot be signed: a complete, CRC-valid v1 frame is refused whole;
                // anything else is not a frame and we resynchronise one byte further.
                let &len = self.buffer.get(1)?;
                let total = 6 + usize::from(len) + CHECKSUM_LEN;
                if self.buffer.len() < total {
                    return None;
                }
                let extra_crc = MavMessage::extra_crc(u32::from(self.buffer[5]));
                let crc =
                    mavlink_core::calculate_crc(&self.buffer[1..total - CHECKSUM_LEN], extra_crc);
                if crc.to_le_bytes() == self.buffer[total - CHECKSUM_LEN..total] {
                    self.buffer.drain(..total);
                    self.stats.unsigned_rejected += 1;
                } else {
                    self.buffer.drain(..1);
                    self.stats.bad_crc += 1;
                }
                continue;
            }
            if self.buffer.len() < HEADER_LEN {
                return None;
            }
            let payload_len = usize::from(self.buffer[1]);
            let incompat = self.buffer[2];
            if incompat & !IFLAG_SIGNED != 0 {
                self.stats.bad_flags += 1;
                self.buffer.drain(..1);
                continue;
            }
            let signed = incompat & IFLAG_SIGNED != 0;
            let total =
                HEADER_LEN + payload_len + CHECKSUM_LEN + if signed { SIGNATURE_LEN } else { 0 };
            if self.buffer.len() < total {
                return None;
            }
            let mut raw = MAVLinkV2MessageRaw::new();
            raw.as_mut_slice()[..total].copy_from_slice(&self.buffer[..total]);
            if !raw.has_valid_crc::<MavMessage>() {
                // Not a frame after all (or corrupted): resynchronise one byte further.
                self.stats.bad_crc += 1;
                self.buffer.drain(..1);
                continue;
            }
            self.buffer.drain(..total);
            if let Some(incoming) = self.verify(&raw, signed) {
                return Some(incoming);
            }
        }
    }

    fn verify(&mut self, raw: &MAVLinkV2MessageRaw, signed: bool) -> Option<Incoming> {
        if signed {
            if let (Some(signing), Some(key)) = (&self.signing, &self.config.key) {
                let mut expected = [0u8; 6];
                raw.calculate_signature(&key.0, &mut expected);
                if expected != raw.signature_value() {
                    self.stats.bad_signature += 1;
                    return None;
                }
                if !signing.verify_signature(raw) {
                    self.stats.replayed += 1;
                    return None;
                }
            }
        } else if self.signing.is_some() && !self.config.allow_unsigned {
            self.stats.unsigned_rejected += 1;
            return None;
        }
        match MavMessage::parse(MavlinkVersion::V2, raw.message_id(), raw.payload()) {
            Ok(message) => {
                self.stats.received += 1;
                Some(Incoming {
                    system_id: raw.system_id() as u8,
                    component_id: raw.component_id(),
                    sequence: raw.sequence(),
                    signed,
                    message,
                })
            }
            Err(_) => {
                self.stats.bad_payload += 1;
                None
            }
        }
    }

    /// Drop bytes held for an incomplete frame (counted as garbage). On a datagram link such as
    /// UDP, where a frame never spans two datagrams, call this after draining each datagram so
    /// a corrupt tail cannot delay the next one.
    pub fn discard_partial(&mut self) {
        self.stats.garbage_bytes += self.buffer.len() as u64;
        self.buffer.clear();
    }

    /// Parse every complete frame in `bytes` (after anything buffered) and collect the
    /// sagscope datagrams. Convenience for datagram links such as UDP.
    pub fn datagrams_from(&mut self, bytes: &[u8]) -> Vec<Vec<u8>> {
        self.push_bytes(bytes);
        let mut out = Vec::new();
        while let Some(incoming) = self.next_message() {
            if let Some(datagram) = incoming.sagscope_datagram() {
                out.push(datagram.to_vec());
            }
        }
        out
    }
}
