//! The versioned envelope: `[PROTOCOL_VERSION][postcard(Packet)]`, encoded into a caller's
//! buffer (no allocation) and decoded with full validation.
//!
//! Decoding never panics. Every failure is a [`DecodeError`] carrying its cause; a packet that
//! parses but breaks an invariant of the format (non-unit quaternion, reversed range, unknown
//! flag bits, non-finite calibration) is rejected as [`DecodeError::Invalid`]. [`encode`] runs
//! the same checks, so nothing we send can be refused by our own decoder.

use crate::packets::{
    DETECTION_FLAGS_KNOWN, Keyframe, MAX_DETECTIONS, Packet, SeqRange, SessionHeader, TiePoints,
};

/// Version byte that opens every encoded packet. Bump it on any change of the format.
pub const PROTOCOL_VERSION: u8 = 1;

/// Largest encoded packet (envelope included) the protocol allows; such a packet is carried in
/// at most [`crate::fragment::MAX_FRAGMENTS`] TUNNEL payloads.
pub const MAX_PACKET_LEN: usize = crate::fragment::MAX_FRAGMENTS * crate::fragment::MAX_CHUNK_LEN;

/// Why a packet violates the format although it is well-formed postcard.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum InvalidPacket {
    /// A quantized quaternion is far from unit length (|q| outside 0.98..1.02).
    #[error("quaternion `{field}` is not a unit quaternion (|q|² = {norm_sq} in 1/32767² units)")]
    NonUnitQuaternion {
        /// Which field.
        field: &'static str,
        /// Squared norm of the raw components.
        norm_sq: i64,
    },
    /// A floating-point field is NaN or infinite.
    #[error("field `{field}` is not finite")]
    NotFinite {
        /// Which field.
        field: &'static str,
    },
    /// A value is outside its documented range.
    #[error("field `{field}` is out of range")]
    OutOfRange {
        /// Which field.
        field: &'static str,
    },
    /// A sequence range with `first > last`.
    #[error("sequence range {first}..={last} is reversed")]
    ReversedRange {
        /// First sequence number.
        first: u32,
        /// Last sequence number.
        last: u32,
    },
    /// Flag bits that this protocol version does not define.
    #[error("field `{field}` has unknown flag bits {bits:#04x}")]
    UnknownFlags {
        /// Which field.
        field: &'static str,
        /// The offending bits.
        bits: u8,
    },
}

/// Failure to encode a packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// The output buffer cannot hold the encoded packet.
    #[error("output buffer of {available} bytes is too small")]
    BufferTooSmall {
        /// Size of the buffer given.
        available: usize,
    },
    /// The packet breaks an invariant of the format.
    #[error("packet is invalid: {0}")]
    Invalid(#[from] InvalidPacket),
    /// The serializer failed for another reason.
    #[error("serialization failed: {0}")]
    Serialize(postcard::Error),
}

/// Failure to decode a packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// No bytes at all.
    #[error("empty input")]
    Empty,
    /// The version byte is not [`PROTOCOL_VERSION`].
    #[error("unsupported protocol version {found} (this build speaks {supported})")]
    UnsupportedVersion {
        /// Version byte found.
        found: u8,
        /// Version this build supports.
        supported: u8,
    },
    /// The body is not a valid postcard encoding of a [`Packet`] (truncated, bad tag, bad varint).
    #[error("malformed packet body: {0}")]
    Malformed(postcard::Error),
    /// The packet decoded but was followed by extra bytes.
    #[error("{count} trailing bytes after the packet")]
    TrailingBytes {
        /// Number of extra bytes.
        count: usize,
    },
    /// The packet decoded but breaks an invariant of the format.
    #[error("packet is invalid: {0}")]
    Invalid(#[from] InvalidPacket),
}

/// Encode `packet` into `buf`; returns the used prefix of `buf`.
pub fn encode<'a>(packet: &Packet, buf: &'a mut [u8]) -> Result<&'a [u8], EncodeError> {
    validate(packet)?;
    let available = buf.len();
    let (version, body) = buf
        .split_first_mut()
        .ok_or(EncodeError::BufferTooSmall { available })?;
    *version = PROTOCOL_VERSION;
    let body_len = match postcard::to_slice(packet, body) {
        Ok(used) => used.len(),
        Err(postcard::Error::SerializeBufferFull) => {
            return Err(EncodeError::BufferTooSmall { available });
        }
        Err(other) => return Err(EncodeError::Serialize(other)),
    };
    Ok(&buf[..1 + body_len])
}

/// Decode one packet that fills `bytes` exactly.
pub fn decode(bytes: &[u8]) -> Result<Packet, DecodeError> {
    let (&version, body) = bytes.split_first().ok_or(DecodeError::Empty)?;
    if version != PROTOCOL_VERSION {
        return Err(DecodeError::UnsupportedVersion {
            found: version,
            supported: PROTOCOL_VERSION,
        });
    }
    let (packet, rest) =
        postcard::take_from_bytes::<Packet>(body).map_err(DecodeError::Malformed)?;
    if !rest.is_empty() {
        return Err(DecodeError::TrailingBytes { count: rest.len() });
    }
    validate(&packet)?;
    Ok(packet)
}

/// Check the invariants of the format that the type system does not express.
pub fn validate(packet: &Packet) -> Result<(), InvalidPacket> {
    match packet {
        Packet::SessionHeader(header) => validate_session_header(header),
        Packet::Keyframe(keyframe) => validate_keyframe(keyframe),
        Packet::Ack(ack) => validate_ranges(&ack.received),
        Packet::Nack(nack) => validate_ranges(&nack.missing),
        // Every u16 position and every weight/flag byte is a valid curve sample.
        Packet::Status(_) | Packet::Sync(_) | Packet::Conductors(_) => Ok(()),
        Packet::Ties(ties) => validate_ties(ties),
    }
}

/// A keyframe has at most one observation of a track.
fn validate_ties(ties: &TiePoints) -> Result<(), InvalidPacket> {
    let points = &ties.points;
    for (i, p) in points.iter().enumerate() {
        if points[..i].iter().any(|q| q.track == p.track) {
            return Err(InvalidPacket::OutOfRange {
                field: "ties.track (repeated)",
            });
        }
    }
    Ok(())
}

/// Squared norm bounds of a quantized unit quaternion (|q| within 0.98..1.02 of 32767).
const QUAT_NORM_SQ_MIN: i64 = 1_031_199_105; // (0.98 * 32767)^2 rounded down
const QUAT_NORM_SQ_MAX: i64 = 1_117_003_044; // (1.02 * 32767)^2 rounded up

/// Check that quantized quaternion components have (close to) unit norm.
pub(crate) fn check_quat_i16(field: &'static str, q: &[i16; 4]) -> Result<(), InvalidPacket> {
    let norm_sq: i64 = q.iter().map(|&c| i64::from(c) * i64::from(c)).sum();
    if (QUAT_NORM_SQ_MIN..=QUAT_NORM_SQ_MAX).contains(&norm_sq) {
        Ok(())
    } else {
        Err(InvalidPacket::NonUnitQuaternion { field, norm_sq })
    }
}

fn validate_keyframe(keyframe: &Keyframe) -> Result<(), InvalidPacket> {
    if let Some(pose) = &keyframe.pose {
        check_quat_i16("world_from_camera_q", &pose.world_from_camera_q)?;
    }
    debug_assert!(keyframe.detections.len() <= MAX_DETECTIONS);
    for detection in &keyframe.detections {
        let unknown = detection.flags & !DETECTION_FLAGS_KNOWN;
        if unknown != 0 {
            return Err(InvalidPacket::UnknownFlags {
                field: "detection.flags",
                bits: unknown,
            });
        }
    }
    Ok(())
}

fn finite(field: &'static str, value: f64) -> Result<(), InvalidPacket> {
    if value.is_finite() {
        Ok(())
    } else {
        Err(InvalidPacket::NotFinite { field })
    }
}

fn validate_session_header(header: &SessionHeader) -> Result<(), InvalidPacket> {
    let origin = &header.origin;
    finite("origin.lat_deg", origin.lat_deg)?;
    finite("origin.lon_deg", origin.lon_deg)?;
    finite("origin.h_m", origin.h_m)?;
    if !(-90.0..=90.0).contains(&origin.lat_deg) {
        return Err(InvalidPacket::OutOfRange {
            field: "origin.lat_deg",
        });
    }
    if !(-180.0..=180.0).contains(&origin.lon_deg) {
        return Err(InvalidPacket::OutOfRange {
            field: "origin.lon_deg",
        });
    }
    let camera = &header.camera;
    let coefficients = [
        ("camera.f_px", camera.f_px),
        ("camera.x0_px", camera.x0_px),
        ("camera.y0_px", camera.y0_px),
        ("camera.k1", camera.k1),
        ("camera.k2", camera.k2),
        ("camera.p1", camera.p1),
        ("camera.p2", camera.p2),
        ("camera.a", camera.a),
        ("camera.b", camera.b),
    ];
    for (field, value) in coefficients {
        finite(field, value)?;
    }
    if camera.f_px <= 0.0 {
        return Err(InvalidPacket::OutOfRange {
            field: "camera.f_px",
        });
    }
    if camera.width_px == 0 || camera.height_px == 0 {
        return Err(InvalidPacket::OutOfRange {
            field: "camera.width_px/height_px",
        });
    }
    let mut norm_sq = 0.0f64;
    for component in header.boresight_wxyz {
        finite("boresight_wxyz", f64::from(component))?;
        norm_sq += f64::from(component) * f64::from(component);
    }
    if !(0.98 * 0.98..=1.02 * 1.02).contains(&norm_sq) {
        return Err(InvalidPacket::NonUnitQuaternion {
            field: "boresight_wxyz",
            norm_sq: (norm_sq * 32767.0 * 32767.0) as i64,
        });
    }
    Ok(())
}

fn validate_ranges(ranges: &[SeqRange]) -> Result<(), InvalidPacket> {
    for range in ranges {
        if range.first > range.last {
            return Err(InvalidPacket::ReversedRange {
                first: range.first,
                last: range.last,
            });
        }
    }
    Ok(())
}
