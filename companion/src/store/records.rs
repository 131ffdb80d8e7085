//! Domain records kept by the store.
//!
//! These are the ground's own types (f64, ENU metres about the session origin, nalgebra), apart from the
//! compact wire packets: `ingest::decode` converts one into the other at the edge.

use nalgebra::{UnitQuaternion, Vector3};
use sagscope_protocol::camera::CameraModel;
use sagscope_protocol::geodesy::Geodetic;
use serde::{Deserialize, Serialize};

/// Identifies one survey session of one vehicle: MAVLink system/component id plus the survey session id
/// chosen by the onboard (its ENU origin belongs to it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct SessionKey {
    pub system_id: u8,
    pub component_id: u8,
    pub session_uid: u32,
}

/// Identifies one sender run: MAVLink system/component id (from the signed frame) and the sender's epoch
/// (new at each onboard start). Sequence numbers are unique within a stream and channel.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct StreamKey {
    pub system_id: u8,
    pub component_id: u8,
    pub epoch: u16,
}

/// Row id of a session in the store.
pub type SessionId = i64;

/// Session header sent by the vehicle: the survey's ENU origin, its camera and its segmenter model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionHeader {
    pub session_uid: u32,
    pub origin: Geodetic,
    pub camera: CameraModel,
    /// Fixed small rotation composed after the gimbal attitude, `[w, x, y, z]`.
    pub boresight_wxyz: [f64; 4],
    /// First 4 bytes of the segmenter model's sha256, big-endian.
    pub model_id: u32,
    pub model_version: String,
}

/// A session as stored.
#[derive(Debug, Clone, PartialEq)]
pub struct SessionRecord {
    pub id: SessionId,
    pub key: SessionKey,
    pub first_seen_unix_ms: i64,
    pub header: SessionHeader,
}

/// Camera pose of a keyframe in the session's ENU frame with its prior accuracy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseRecord {
    /// Camera centre, ENU metres about the session origin.
    pub position_enu_m: Vector3<f64>,
    /// Rotates camera-optical coordinates into ENU.
    pub world_from_camera: UnitQuaternion<f64>,
    /// 1-σ horizontal position accuracy reported by the vehicle (RTK), metres.
    pub horizontal_sigma_m: f64,
    /// 1-σ vertical position accuracy, metres.
    pub vertical_sigma_m: f64,
    /// 1-σ attitude accuracy reported by the vehicle, radians.
    pub attitude_sigma_rad: f64,
    /// MAVLink `GPS_FIX_TYPE` (6 = RTK fixed).
    pub gnss_fix_type: u8,
}

/// A spacer detection: mask centroid in observed (distorted) pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectionRecord {
    pub u_px: f64,
    pub v_px: f64,
    pub area_px: f64,
    /// Detector confidence in [0, 1].
    pub score: f64,
    /// The protocol's `DETECTION_FLAG_*` bits (bit 0: in the image border band).
    pub flags: u8,
}

/// A keyframe with its pose (if the onboard had telemetry bracketing it) and its detections.
#[derive(Debug, Clone, PartialEq)]
pub struct KeyframeRecord {
    /// Sender epoch; `(epoch, frame_id)` is unique within a session.
    pub epoch: u16,
    pub frame_id: u32,
    /// Autopilot boot time, microseconds.
    pub capture_time_us: u64,
    pub pose: Option<PoseRecord>,
    pub detections: Vec<DetectionRecord>,
}

/// One keyframe's conductor centreline samples, decoded from their stored packet: points the conductors
/// pass through in the keyframe's image (observed pixels); the solve reads them with `[curves]` on (`crate::curves`).
#[derive(Debug, Clone, PartialEq)]
pub struct ConductorSamplesRecord {
    /// Sender epoch; with `frame_id` it names the keyframe whose pose is theirs.
    pub epoch: u16,
    pub frame_id: u32,
    pub samples: Vec<CurveSampleRecord>,
}

/// Where a conductor crosses one scan line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurveSampleRecord {
    pub u_px: f64,
    pub v_px: f64,
    /// Found on a column scan (`u` fixed, `v` measured); else on a row scan.
    pub column: bool,
    /// Σ P(conductor) − floor over the crossing, cells.
    pub weight: f64,
}

/// One keyframe's tie points, decoded from their stored packet: ground features the onboard tracks over
/// keyframes; the solve makes them free points of the adjustment (`crate::solve::TieTrack`).
#[derive(Debug, Clone, PartialEq)]
pub struct TiePointsRecord {
    /// Sender epoch; with `frame_id` it names the keyframe whose pose is theirs.
    pub epoch: u16,
    pub frame_id: u32,
    pub points: Vec<TiePointRecord>,
}

/// Where one tracked feature appears in a keyframe (observed pixels); `track` wraps at 65536.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TiePointRecord {
    pub track: u16,
    pub u_px: f64,
    pub v_px: f64,
}

/// A status report of the vehicle (JSON object of the onboard's counters).
#[derive(Debug, Clone, PartialEq)]
pub struct StatusRecord {
    /// Autopilot boot time of the report, microseconds.
    pub time_us: u64,
    pub status: serde_json::Value,
}

/// The decoded content of one accepted packet.
#[derive(Debug, Clone, PartialEq)]
pub enum PacketContent {
    Header(SessionHeader),
    Keyframe(KeyframeRecord),
    Status(StatusRecord),
    /// A keyframe's conductor centreline samples (`kind` "conductors"), stored raw only: nothing reads them
    /// yet (they are for observing the conductors as image curves, docs/accuracy.md session 20).
    Conductors,
    /// A keyframe's tie points (`kind` "ties"), stored raw and read by [`crate::store::Store::tie_points`].
    Ties,
    /// Valid but carrying nothing the store decodes further; still stored raw.
    Other,
    /// Delivered by the reliability layer (so acknowledged) but not decodable; kept raw for forensics.
    Invalid,
}

impl PacketContent {
    /// Short name stored in the `packets.kind` column.
    pub fn kind(&self) -> &'static str {
        match self {
            PacketContent::Header(_) => "session_header",
            PacketContent::Keyframe(_) => "keyframe",
            PacketContent::Status(_) => "status",
            PacketContent::Conductors => "conductors",
            PacketContent::Ties => "ties",
            PacketContent::Other => "other",
            PacketContent::Invalid => "invalid",
        }
    }
}

/// One accepted packet: its stream, channel, sequence number, raw bytes (the encoded envelope) and
/// decoded content.
#[derive(Debug, Clone, PartialEq)]
pub struct IncomingPacket {
    pub stream: StreamKey,
    pub reliable: bool,
    pub seq: u32,
    pub received_unix_ms: i64,
    pub payload: Vec<u8>,
    pub content: PacketContent,
}

/// Result of one span and phase of a solution (contract 4 columns, plus free detail).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpanRecord {
    pub span: u32,
    pub phase: String,
    pub from_tower: String,
    pub to_tower: String,
    pub true_sag_m: Option<f64>,
    pub sag_m: Option<f64>,
    pub parabola_sag_m: Option<f64>,
    pub catenary_sag_m: Option<f64>,
    pub perp_sag_m: Option<f64>,
    pub sigma_m: Option<f64>,
    pub n_spacers: u32,
    pub status: String,
    pub detail: serde_json::Value,
}

/// A solution run (one call of the solve loop) with its span results.
#[derive(Debug, Clone, PartialEq)]
pub struct SolutionRecord {
    pub id: i64,
    pub session_id: Option<SessionId>,
    pub created_unix_ms: i64,
    pub n_keyframes: u32,
    pub settings: serde_json::Value,
    pub summary: serde_json::Value,
    pub spans: Vec<SpanRecord>,
}
