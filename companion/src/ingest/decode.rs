//! Wire packets → store records (the edge between the protocol's compact types and the ground's domain
//! types). Everything here is checked: a packet that decodes but carries values the ground cannot use is an
//! error, never a panic.

use sagscope_protocol::envelope::{self, DecodeError};
use sagscope_protocol::packets::{self, Packet};
use sagscope_protocol::quantize::ValueError;

use crate::store::{
    DetectionRecord, KeyframeRecord, PacketContent, PoseRecord, SessionHeader, StatusRecord,
};

/// Why an accepted message could not be turned into a record.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertError {
    #[error("packet does not decode: {0}")]
    Decode(#[from] DecodeError),
    #[error("packet value out of range: {0}")]
    Value(#[from] ValueError),
    #[error("session header has an invalid camera model")]
    InvalidCamera,
    #[error("session header origin is not a valid WGS84 position")]
    InvalidOrigin,
    #[error("{kind} packet is not expected from a vehicle")]
    UnexpectedKind { kind: &'static str },
}

/// Decodes an encoded envelope into its packet and the record the store keeps. Feedback packets
/// (`Ack`/`Nack`) travel ground → air only and are refused here.
pub fn decode_message(bytes: &[u8]) -> Result<(Packet, PacketContent), ConvertError> {
    let packet = envelope::decode(bytes)?;
    let content = content_of(&packet)?;
    Ok((packet, content))
}

/// The store record of a decoded packet.
pub fn content_of(packet: &Packet) -> Result<PacketContent, ConvertError> {
    Ok(match packet {
        Packet::SessionHeader(h) => PacketContent::Header(header(h)?),
        Packet::Keyframe(k) => PacketContent::Keyframe(keyframe(k, 0)?),
        Packet::Status(s) => PacketContent::Status(status(s)),
        Packet::Conductors(_) => PacketContent::Conductors,
        Packet::Ties(_) => PacketContent::Ties,
        Packet::Sync(_) => PacketContent::Other,
        Packet::Ack(_) | Packet::Nack(_) => {
            return Err(ConvertError::UnexpectedKind {
                kind: packet.kind(),
            });
        }
    })
}

fn header(h: &packets::SessionHeader) -> Result<SessionHeader, ConvertError> {
    let camera: sagscope_protocol::camera::CameraModel = h.camera.into();
    if !camera.is_valid() {
        return Err(ConvertError::InvalidCamera);
    }
    let origin = h.origin.to_geodetic().ok_or(ConvertError::InvalidOrigin)?;
    let boresight = h.boresight()?;
    let q = boresight.into_inner();
    Ok(SessionHeader {
        session_uid: h.session_id,
        origin,
        camera,
        boresight_wxyz: [q.w, q.i, q.j, q.k],
        model_id: h.model_id,
        model_version: h.model_version.as_str().to_owned(),
    })
}

/// Converts a wire keyframe; `epoch` is the sender epoch it arrived under.
pub fn keyframe(k: &packets::Keyframe, epoch: u16) -> Result<KeyframeRecord, ConvertError> {
    let pose = match &k.pose {
        Some(p) => {
            let accuracy = p.accuracy();
            Some(PoseRecord {
                position_enu_m: p.camera_centre_enu_m(),
                world_from_camera: p.world_from_camera()?,
                horizontal_sigma_m: accuracy.horizontal_sigma_m,
                vertical_sigma_m: accuracy.vertical_sigma_m,
                attitude_sigma_rad: accuracy.attitude_sigma_deg.to_radians(),
                gnss_fix_type: accuracy.gnss_fix_type,
            })
        }
        None => None,
    };
    let detections = k
        .detections
        .iter()
        .map(|d| {
            let c = d.centroid_px();
            DetectionRecord {
                u_px: c.x,
                v_px: c.y,
                area_px: f64::from(d.mask_area_px),
                score: d.score(),
                flags: d.flags,
            }
        })
        .collect();
    Ok(KeyframeRecord {
        epoch,
        frame_id: k.frame_seq,
        capture_time_us: k.capture_time_us,
        pose,
        detections,
    })
}

fn status(s: &packets::Status) -> StatusRecord {
    StatusRecord {
        time_us: s.time_us,
        status: serde_json::json!({
            "fps": f64::from(s.fps_centi) / 100.0,
            "queue_depth": s.queue_depth,
            "spool_depth": s.spool_depth,
            "dropped_frames": s.dropped_frames,
            "model_id": s.model_id,
            "telemetry_ok": s.flags & packets::STATUS_FLAG_TELEMETRY_OK != 0,
            "spooling": s.flags & packets::STATUS_FLAG_SPOOLING != 0,
        }),
    }
}

/// Sets the sender epoch of a keyframe record (the packet itself does not carry it).
pub fn with_epoch(content: PacketContent, epoch: u16) -> PacketContent {
    match content {
        PacketContent::Keyframe(mut k) => {
            k.epoch = epoch;
            PacketContent::Keyframe(k)
        }
        other => other,
    }
}
