//! Packet types of the sagscope wire protocol (the *wire* representation).
//!
//! These structs are what goes over the radio: compact, fixed-point, versioned by
//! [`crate::envelope::PROTOCOL_VERSION`]. Postcard encodes them **by field order**, so the
//! order of fields and of [`Packet`] variants is part of the format; golden byte vectors in
//! `protocol/tests/golden.rs` pin it, and any change to an existing packet must bump the version (a new
//! variant appended at the end leaves every existing encoding as it was and keeps it).
//!
//! Conversions to and from domain values (f64 metres/pixels, nalgebra types) live in
//! [`crate::quantize`]; they are checked (NaN or out-of-range input gives a
//! [`crate::quantize::ValueError`], never a panic).
//!
//! | packet | direction | reliable | purpose |
//! | --- | --- | --- | --- |
//! | [`SessionHeader`] | air → ground | yes, re-sent periodically | survey origin, camera model, model id |
//! | [`Keyframe`] | air → ground | yes | pose + spacer detections of one frame |
//! | [`ConductorSamples`] | air → ground | yes | where the conductors cross a keyframe's scan lines |
//! | [`TiePoints`] | air → ground | yes | ground features tracked across keyframes (tie points) |
//! | [`Status`] | air → ground | no | onboard health |
//! | [`Sync`] | air → ground | no | sender's window, lets a restarted ground resynchronise |
//! | [`Ack`] / [`Nack`] | ground → air | no | selective-repeat feedback |

use heapless::{String, Vec};
use serde::{Deserialize, Serialize};

/// Most spacer detections one [`Keyframe`] can carry. Eight fit a single TUNNEL payload;
/// more are fragmented (see [`crate::fragment`]).
pub const MAX_DETECTIONS: usize = 32;
/// Most conductor centreline samples one [`ConductorSamples`] packet carries (5 bytes each: 96 fill five
/// datagrams).
pub const MAX_CURVE_SAMPLES: usize = 96;
/// Most tie-point observations one [`TiePoints`] packet carries (6 bytes each: 64 fill four datagrams).
pub const MAX_TIE_POINTS: usize = 64;
/// Most sequence ranges in one [`Ack`] or [`Nack`].
pub const MAX_RANGES: usize = 8;
/// Longest model version string in a [`SessionHeader`], bytes of UTF-8.
pub const MODEL_VERSION_LEN: usize = 24;

/// Detection flag: the centroid lies in the outer 10 % border of the image.
pub const DETECTION_FLAG_BORDER: u8 = 1 << 0;
/// Detection flag: the false-detection filter found enough conductor pixels near the centroid.
pub const DETECTION_FLAG_CONDUCTOR_SUPPORT: u8 = 1 << 1;
/// Detection flag: the mask reaches the outermost cells of the frame, so the frame may cut the spacer and pull
/// its centroid inward (a spacer that runs out of the image is seen in part only).
pub const DETECTION_FLAG_FRAME_CUT: u8 = 1 << 2;
/// All detection flag bits defined in this protocol version; other bits must be zero.
pub const DETECTION_FLAGS_KNOWN: u8 =
    DETECTION_FLAG_BORDER | DETECTION_FLAG_CONDUCTOR_SUPPORT | DETECTION_FLAG_FRAME_CUT;

/// Curve sample bit: found on a column scan (`u` is the column's centre and `v` was measured); clear: on a
/// row scan (`v` is the row's centre, `u` measured).
pub const CURVE_SAMPLE_COLUMN: u8 = 1 << 7;
/// Curve sample bits holding the weight: the sum of `P(conductor) − floor` over the crossing, in cells,
/// × [`CURVE_WEIGHT_STEPS_PER_CELL`], saturating at 127.
pub const CURVE_SAMPLE_WEIGHT_MASK: u8 = 0x7f;
/// Weight steps per cell in [`CURVE_SAMPLE_WEIGHT_MASK`].
pub const CURVE_WEIGHT_STEPS_PER_CELL: f64 = 32.0;

/// Status flag: the onboard pipeline has a valid pose source (telemetry is arriving).
pub const STATUS_FLAG_TELEMETRY_OK: u8 = 1 << 0;
/// Status flag: the spool file is in use (the reliable queue overflowed at least once).
pub const STATUS_FLAG_SPOOLING: u8 = 1 << 1;

/// One packet of the protocol. The variant order is part of the wire format.
// Without an allocator a Keyframe cannot be boxed; a Packet is a short-lived stack value.
#[allow(clippy::large_enum_variant)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum Packet {
    /// Variant tag 0.
    SessionHeader(SessionHeader),
    /// Variant tag 1.
    Keyframe(Keyframe),
    /// Variant tag 2.
    Ack(Ack),
    /// Variant tag 3.
    Nack(Nack),
    /// Variant tag 4.
    Status(Status),
    /// Variant tag 5.
    Sync(Sync),
    /// Variant tag 6.
    Conductors(ConductorSamples),
    /// Variant tag 7.
    Ties(TiePoints),
}

impl Packet {
    /// Short name of the variant, for logs and counters.
    pub fn kind(&self) -> &'static str {
        match self {
            Packet::SessionHeader(_) => "session_header",
            Packet::Keyframe(_) => "keyframe",
            Packet::Ack(_) => "ack",
            Packet::Nack(_) => "nack",
            Packet::Status(_) => "status",
            Packet::Sync(_) => "sync",
            Packet::Conductors(_) => "conductors",
            Packet::Ties(_) => "ties",
        }
    }

    /// Whether this packet type travels on the reliable (acknowledged) channel.
    pub fn is_reliable(&self) -> bool {
        matches!(
            self,
            Packet::SessionHeader(_)
                | Packet::Keyframe(_)
                | Packet::Conductors(_)
                | Packet::Ties(_)
        )
    }
}

/// WGS84 origin of the survey session's local ENU frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GeodeticOrigin {
    /// Geodetic latitude, degrees (WGS84).
    pub lat_deg: f64,
    /// Geodetic longitude, degrees (WGS84).
    pub lon_deg: f64,
    /// Ellipsoidal height, metres (WGS84).
    pub h_m: f64,
}

/// Camera model as sent on the wire: the paper's calibration model, pixel-unit coefficients
/// (mirrors `crate::camera::CameraModel`, field for field).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CameraIntrinsics {
    /// Image width, pixels.
    pub width_px: u32,
    /// Image height, pixels.
    pub height_px: u32,
    /// Focal length, pixels.
    pub f_px: f64,
    /// Principal point x, pixels (origin at the centre of the top-left pixel).
    pub x0_px: f64,
    /// Principal point y, pixels.
    pub y0_px: f64,
    /// Radial distortion k1 (pixel units, as in the paper's Table 2).
    pub k1: f64,
    /// Radial distortion k2.
    pub k2: f64,
    /// Tangential distortion p1.
    pub p1: f64,
    /// Tangential distortion p2.
    pub p2: f64,
    /// Affinity term a.
    pub a: f64,
    /// Non-orthogonality term b.
    pub b: f64,
}

/// Session header: everything the ground needs to interpret keyframes. Sent reliably at the
/// start of a session and re-sent periodically so a ground station that joins late can decode.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionHeader {
    /// Survey session identifier, fixed for the survey (the ENU origin belongs to it).
    pub session_id: u32,
    /// MAVLink system id of the vehicle.
    pub system_id: u8,
    /// MAVLink component id of the onboard computer.
    pub component_id: u8,
    /// WGS84 origin of the ENU frame in which keyframe camera centres are given.
    pub origin: GeodeticOrigin,
    /// Camera calibration.
    pub camera: CameraIntrinsics,
    /// Boresight rotation as a unit quaternion `[w, x, y, z]` (f32): the small fixed rotation
    /// composed after the gimbal attitude (camera attitude = vehicle ∘ gimbal ∘ boresight).
    pub boresight_wxyz: [f32; 4],
    /// Segmentation model identifier (first 4 bytes of its sha256, big-endian).
    pub model_id: u32,
    /// Human-readable model version.
    pub model_version: String<MODEL_VERSION_LEN>,
}

/// Camera pose of a keyframe, fixed point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Camera centre in the session's ENU frame, millimetres `[e, n, u]`.
    pub camera_centre_enu_mm: [i32; 3],
    /// `world_from_camera` rotation (world = ENU, camera = optical x right, y down, z forward)
    /// as a unit quaternion `[w, x, y, z]`, each component × 32767 rounded, `w >= 0`.
    /// Encoded as 8 fixed little-endian bytes.
    #[serde(with = "fixed_i16x4")]
    pub world_from_camera_q: [i16; 4],
    /// Horizontal position 1σ, millimetres (saturates at 65535).
    pub horizontal_sigma_mm: u16,
    /// Vertical position 1σ, millimetres (saturates at 65535).
    pub vertical_sigma_mm: u16,
    /// Attitude 1σ, millidegrees (saturates at 65535).
    pub attitude_sigma_mdeg: u16,
    /// GNSS fix type as in MAVLink `GPS_FIX_TYPE` (6 = RTK fixed, 5 = RTK float, 3 = 3D).
    pub gnss_fix_type: u8,
}

/// One spacer detection: the mask centroid in observed (distorted) pixel coordinates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Detection {
    /// Centroid column, 1/16 pixel (pixel origin = centre of top-left pixel); 2 fixed bytes.
    #[serde(with = "fixed_u16")]
    pub u_16th_px: u16,
    /// Centroid row, 1/16 pixel; 2 fixed bytes.
    #[serde(with = "fixed_u16")]
    pub v_16th_px: u16,
    /// Detection score, P(spacer) × 255 rounded.
    pub score_u8: u8,
    /// Mask area, pixels of the input frame.
    pub mask_area_px: u32,
    /// `DETECTION_FLAG_*` bits.
    pub flags: u8,
}

/// A keyframe: pose at capture time plus its spacer detections.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Keyframe {
    /// Frame sequence number from the onboard frame source (monotonic within a session).
    pub frame_seq: u32,
    /// Capture time, microseconds of autopilot boot time.
    pub capture_time_us: u64,
    /// Camera pose interpolated to the capture time; `None` for a pose-less frame.
    pub pose: Option<Pose>,
    /// Spacer detections, at most [`MAX_DETECTIONS`].
    pub detections: Vec<Detection, MAX_DETECTIONS>,
}

/// Where a conductor crosses one scan line of a keyframe's segmentation, in observed (distorted) pixels.
/// A curve has no position along itself: the ground uses a sample's distance from a projected conductor.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct CurveSample {
    /// Column, 1/16 pixel (pixel origin = centre of top-left pixel, as [`Detection`]); 2 fixed bytes.
    #[serde(with = "fixed_u16")]
    pub u_16th_px: u16,
    /// Row, 1/16 pixel; 2 fixed bytes.
    #[serde(with = "fixed_u16")]
    pub v_16th_px: u16,
    /// [`CURVE_SAMPLE_COLUMN`] and the weight ([`CURVE_SAMPLE_WEIGHT_MASK`]).
    pub weight_flags: u8,
}

/// The conductors' centreline samples of one keyframe, sent after it on the reliable channel: the
/// observations of the conductors as image curves (`sagscope_firmware::conductors`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConductorSamples {
    /// The [`Keyframe::frame_seq`] they belong to (its pose is theirs).
    pub frame_seq: u32,
    /// Samples, at most [`MAX_CURVE_SAMPLES`].
    pub samples: Vec<CurveSample, MAX_CURVE_SAMPLES>,
}

/// Where one tracked ground feature appears in a keyframe, in observed (distorted) pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TiePoint {
    /// The feature's track, wrapping: observations of one track share it, and the ground tells reused ids
    /// apart by the keyframes between them. 2 fixed bytes.
    #[serde(with = "fixed_u16")]
    pub track: u16,
    /// Column, 1/16 pixel (pixel origin = centre of top-left pixel, as [`Detection`]); 2 fixed bytes.
    #[serde(with = "fixed_u16")]
    pub u_16th_px: u16,
    /// Row, 1/16 pixel; 2 fixed bytes.
    #[serde(with = "fixed_u16")]
    pub v_16th_px: u16,
}

/// The tie points of one keyframe, sent after it on the reliable channel: ground features the onboard tracks
/// from keyframe to keyframe (`sagscope_firmware::ties`), points of the ground's bundle adjustment that tie
/// the keyframes' attitudes together.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TiePoints {
    /// The [`Keyframe::frame_seq`] they belong to (its pose is theirs).
    pub frame_seq: u32,
    /// Observations, at most [`MAX_TIE_POINTS`], one a track.
    pub points: Vec<TiePoint, MAX_TIE_POINTS>,
}

/// Inclusive range of reliable-channel sequence numbers `first..=last`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SeqRange {
    /// First sequence number in the range.
    pub first: u32,
    /// Last sequence number in the range (inclusive, `last >= first`).
    pub last: u32,
}

impl SeqRange {
    /// Whether `seq` lies in the range.
    pub fn contains(&self, seq: u32) -> bool {
        self.first <= seq && seq <= self.last
    }
}

/// Acknowledgement (ground → air): everything below `next_expected` and everything in
/// `received` has arrived.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Ack {
    /// Sender epoch this acknowledgement refers to.
    pub epoch: u16,
    /// All sequence numbers `< next_expected` have been received.
    pub next_expected: u32,
    /// Further received ranges above `next_expected` (selective acknowledgement).
    pub received: Vec<SeqRange, MAX_RANGES>,
}

/// Negative acknowledgement (ground → air): these sequence numbers are missing; resend them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Nack {
    /// Sender epoch this request refers to.
    pub epoch: u16,
    /// Missing ranges.
    pub missing: Vec<SeqRange, MAX_RANGES>,
}

/// Onboard health report (air → ground, unreliable, periodic).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Status {
    /// Time of the report, microseconds of autopilot boot time.
    pub time_us: u64,
    /// Processed frames per second × 100.
    pub fps_centi: u16,
    /// Messages in the reliable send queue (unacknowledged).
    pub queue_depth: u16,
    /// Messages waiting in the spool file.
    pub spool_depth: u32,
    /// Frames dropped since the start of the session (not processed).
    pub dropped_frames: u32,
    /// Segmentation model identifier in use.
    pub model_id: u32,
    /// `STATUS_FLAG_*` bits.
    pub flags: u8,
}

/// Sender window report (air → ground, unreliable, periodic): lets a receiver that lost its
/// state (ground restart) or whose gaps can no longer be filled (items handed back to the spool)
/// move on instead of asking for them forever.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Sync {
    /// Sender epoch.
    pub epoch: u16,
    /// Lowest sequence number the sender may still (re)transmit; everything below is settled.
    pub oldest_unacked: u32,
    /// Next sequence number the sender will assign.
    pub next_seq: u32,
}

/// Serde helper: a `u16` as 2 fixed little-endian bytes (postcard would otherwise use a varint).
mod fixed_u16 {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(value: &u16, serializer: S) -> Result<S::Ok, S::Error> {
        value.to_le_bytes().serialize(serializer)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<u16, D::Error> {
        <[u8; 2]>::deserialize(deserializer).map(u16::from_le_bytes)
    }
}

/// Serde helper: `[i16; 4]` as 8 fixed little-endian bytes.
mod fixed_i16x4 {
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<S: Serializer>(value: &[i16; 4], serializer: S) -> Result<S::Ok, S::Error> {
        let mut bytes = [0u8; 8];
        for (chunk, component) in bytes.chunks_exact_mut(2).zip(value) {
            chunk.copy_from_slice(&component.to_le_bytes());
        }
        bytes.serialize(serializer)
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(deserializer: D) -> Result<[i16; 4], D::Error> {
        let bytes = <[u8; 8]>::deserialize(deserializer)?;
        let mut out = [0i16; 4];
        for (component, chunk) in out.iter_mut().zip(bytes.chunks_exact(2)) {
            *component = i16::from_le_bytes([chunk[0], chunk[1]]);
        }
        Ok(out)
    }
}
