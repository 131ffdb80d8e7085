//! Checked conversions between wire packets and domain values (f64 metres, pixels,
//! nalgebra types). Anything non-finite or out of range gives a [`ValueError`]; nothing panics.
//!
//! Quantization steps (the worst-case round-trip error is half a step):
//! - camera centre: 1 mm per axis (`i32`, ±2147 km);
//! - `world_from_camera`: each quaternion component in 1/32767 (≈ 6e-5 rad worst case);
//! - centroids: 1/16 px (`u16`, so 0 ..= 4095.94 px);
//! - score: 1/255;
//! - position σ: 1 mm, attitude σ: 1 millidegree (both saturate at 65535).

use heapless::Vec;
use nalgebra::{Quaternion, UnitQuaternion, Vector2, Vector3};

use crate::envelope::check_quat_i16;
use crate::packets::{
    CURVE_SAMPLE_COLUMN, CURVE_SAMPLE_WEIGHT_MASK, CURVE_WEIGHT_STEPS_PER_CELL, ConductorSamples,
    CurveSample, DETECTION_FLAG_BORDER, DETECTION_FLAG_CONDUCTOR_SUPPORT, DETECTION_FLAG_FRAME_CUT,
    DETECTION_FLAGS_KNOWN, Detection, Keyframe, MAX_CURVE_SAMPLES, MAX_DETECTIONS, MAX_TIE_POINTS,
    Pose, TiePoint, TiePoints,
};

/// A domain value that cannot be put on the wire (or a wire value that has no domain meaning).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ValueError {
    /// NaN or infinite input.
    #[error("`{field}` is not finite")]
    NotFinite {
        /// Which value.
        field: &'static str,
    },
    /// Input outside the representable range.
    #[error("`{field}` = {value} is outside {min} ..= {max}")]
    OutOfRange {
        /// Which value.
        field: &'static str,
        /// The offending value.
        value: f64,
        /// Smallest accepted value.
        min: f64,
        /// Largest accepted value.
        max: f64,
    },
    /// A quaternion that is not (close to) unit length.
    #[error("`{field}` is not a unit quaternion")]
    NonUnitQuaternion {
        /// Which value.
        field: &'static str,
    },
    /// More detections than a keyframe can hold.
    #[error("{count} detections exceed the maximum of {max}")]
    TooManyDetections {
        /// Detections given.
        count: usize,
        /// [`MAX_DETECTIONS`].
        max: usize,
    },
    /// Flag bits this protocol version does not define.
    #[error("unknown flag bits {bits:#04x}")]
    UnknownFlags {
        /// The offending bits.
        bits: u8,
    },
    /// A string longer than its wire capacity.
    #[error("string of {len} bytes exceeds the capacity of {max}")]
    StringTooLong {
        /// Length given, bytes.
        len: usize,
        /// Capacity, bytes.
        max: usize,
    },
}

/// Scale of a quantized quaternion component.
pub const QUAT_SCALE: f64 = 32767.0;
/// Centroid steps per pixel.
pub const CENTROID_STEPS_PER_PX: f64 = 16.0;

/// Round `value * scale` to an integer in `min..=max`, checking finiteness and range.
fn quantize(
    field: &'static str,
    value: f64,
    scale: f64,
    min: f64,
    max: f64,
) -> Result<i64, ValueError> {
    if !value.is_finite() {
        return Err(ValueError::NotFinite { field });
    }
    let scaled = libm::round(value * scale);
    if scaled < min * scale || scaled > max * scale {
        return Err(ValueError::OutOfRange {
            field,
            value,
            min,
            max,
        });
    }
    Ok(scaled as i64)
}

/// Quantize a non-negative σ to `u16` steps of `1/scale`, saturating at `u16::MAX`.
fn quantize_sigma(field: &'static str, value: f64, scale: f64) -> Result<u16, ValueError> {
    if value.is_nan() {
        return Err(ValueError::NotFinite { field });
    }
    if value < 0.0 {
        return Err(ValueError::OutOfRange {
            field,
            value,
            min: 0.0,
            max: f64::INFINITY,
        });
    }
    let scaled = libm::round(value * scale);
    Ok(if scaled >= f64::from(u16::MAX) {
        u16::MAX
    } else {
        scaled as u16
    })
}

/// Quantize a rotation to `[w, x, y, z] × 32767` with `w >= 0` (q and −q are the same rotation).
pub fn quantize_unit_quaternion(
    field: &'static str,
    rotation: &UnitQuaternion<f64>,
) -> Result<[i16; 4], ValueError> {
    let q = rotation.quaternion();
    let sign = if q.w < 0.0 { -1.0 } else { 1.0 };
    let norm = libm::sqrt(q.w * q.w + q.i * q.i + q.j * q.j + q.k * q.k);
    if !norm.is_finite() {
        return Err(ValueError::NotFinite { field });
    }
    if !(0.98..=1.02).contains(&norm) {
        return Err(ValueError::NonUnitQuaternion { field });
    }
    let mut out = [0i16; 4];
    for (slot, component) in out.iter_mut().zip([q.w, q.i, q.j, q.k]) {
        *slot = quantize(field, sign * component / norm, QUAT_SCALE, -1.0, 1.0)? as i16;
    }
    Ok(out)
}

/// Dequantize `[w, x, y, z] × 32767` to a unit quaternion (renormalized).
pub fn dequantize_unit_quaternion(
    field: &'static str,
    q: &[i16; 4],
) -> Result<UnitQuaternion<f64>, ValueError> {
    check_quat_i16(field, q).map_err(|_| ValueError::NonUnitQuaternion { field })?;
    let [w, x, y, z] = q.map(|c| f64::from(c) / QUAT_SCALE);
    Ok(UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)))
}

/// Pose accuracy in domain units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseAccuracy {
    /// Horizontal position 1σ, metres.
    pub horizontal_sigma_m: f64,
    /// Vertical position 1σ, metres.
    pub vertical_sigma_m: f64,
    /// Attitude 1σ, degrees.
    pub attitude_sigma_deg: f64,
    /// MAVLink `GPS_FIX_TYPE`.
    pub gnss_fix_type: u8,
}

impl Pose {
    /// Quantize a pose: camera centre in ENU metres, `world_from_camera` rotation, accuracy.
    pub fn from_domain(
        camera_centre_enu_m: &Vector3<f64>,
        world_from_camera: &UnitQuaternion<f64>,
        accuracy: &PoseAccuracy,
    ) -> Result<Self, ValueError> {
        let limit_m = f64::from(i32::MAX) / 1000.0;
        let mut centre_mm = [0i32; 3];
        for (slot, (field, value)) in centre_mm.iter_mut().zip([
            ("camera_centre_e_m", camera_centre_enu_m.x),
            ("camera_centre_n_m", camera_centre_enu_m.y),
            ("camera_centre_u_m", camera_centre_enu_m.z),
        ]) {
            *slot = quantize(field, value, 1000.0, -limit_m, limit_m)? as i32;
        }
        Ok(Pose {
            camera_centre_enu_mm: centre_mm,
            world_from_camera_q: quantize_unit_quaternion("world_from_camera", world_from_camera)?,
            horizontal_sigma_mm: quantize_sigma(
                "horizontal_sigma_m",
                accuracy.horizontal_sigma_m,
                1000.0,
            )?,
            vertical_sigma_mm: quantize_sigma(
                "vertical_sigma_m",
                accuracy.vertical_sigma_m,
                1000.0,
            )?,
            attitude_sigma_mdeg: quantize_sigma(
                "attitude_sigma_deg",
                accuracy.attitude_sigma_deg,
                1000.0,
            )?,
            gnss_fix_type: accuracy.gnss_fix_type,
        })
    }

    /// Camera centre in the session's ENU frame, metres.
    pub fn camera_centre_enu_m(&self) -> Vector3<f64> {
        let [e, n, u] = self.camera_centre_enu_mm.map(|mm| f64::from(mm) / 1000.0);
        Vector3::new(e, n, u)
    }

    /// `world_from_camera` rotation (renormalized); an error only for a hand-built non-unit value
    /// (decoded packets are already validated).
    pub fn world_from_camera(&self) -> Result<UnitQuaternion<f64>, ValueError> {
        dequantize_unit_quaternion("world_from_camera", &self.world_from_camera_q)
    }

    /// Accuracy in domain units (a saturated σ reads as 65.535 m / 65.535°).
    pub fn accuracy(&self) -> PoseAccuracy {
        PoseAccuracy {
            horizontal_sigma_m: f64::from(self.horizontal_sigma_mm) / 1000.0,
            vertical_sigma_m: f64::from(self.vertical_sigma_mm) / 1000.0,
            attitude_sigma_deg: f64::from(self.attitude_sigma_mdeg) / 1000.0,
            gnss_fix_type: self.gnss_fix_type,
        }
    }
}

impl Detection {
    /// Largest representable centroid coordinate, pixels.
    pub const MAX_CENTROID_PX: f64 = u16::MAX as f64 / CENTROID_STEPS_PER_PX;

    /// Quantize a detection: centroid in observed pixels, score in 0..=1, mask area, flags.
    pub fn from_domain(
        centroid_px: &Vector2<f64>,
        score: f64,
        mask_area_px: u32,
        flags: u8,
    ) -> Result<Self, ValueError> {
        let unknown = flags & !DETECTION_FLAGS_KNOWN;
        if unknown != 0 {
            return Err(ValueError::UnknownFlags { bits: unknown });
        }
        let max = Self::MAX_CENTROID_PX;
        Ok(Detection {
            u_16th_px: quantize(
                "centroid_u_px",
                centroid_px.x,
                CENTROID_STEPS_PER_PX,
                0.0,
                max,
            )? as u16,
            v_16th_px: quantize(
                "centroid_v_px",
                centroid_px.y,
                CENTROID_STEPS_PER_PX,
                0.0,
                max,
            )? as u16,
            score_u8: quantize("score", score, 255.0, 0.0, 1.0)? as u8,
            mask_area_px,
            flags,
        })
    }

    /// Centroid in observed (distorted) pixel coordinates.
    pub fn centroid_px(&self) -> Vector2<f64> {
        Vector2::new(
            f64::from(self.u_16th_px) / CENTROID_STEPS_PER_PX,
            f64::from(self.v_16th_px) / CENTROID_STEPS_PER_PX,
        )
    }

    /// Score in 0..=1.
    pub fn score(&self) -> f64 {
        f64::from(self.score_u8) / 255.0
    }

    /// The centroid lies in the 10 % image border.
    pub fn is_border(&self) -> bool {
        self.flags & DETECTION_FLAG_BORDER != 0
    }

    /// The false-detection filter found conductor support.
    pub fn has_conductor_support(&self) -> bool {
        self.flags & DETECTION_FLAG_CONDUCTOR_SUPPORT != 0
    }

    /// The mask reaches the frame's edge: the frame may cut the spacer.
    pub fn is_frame_cut(&self) -> bool {
        self.flags & DETECTION_FLAG_FRAME_CUT != 0
    }
}

impl Keyframe {
    /// Build a keyframe; fails if there are more than [`MAX_DETECTIONS`] detections.
    pub fn new(
        frame_seq: u32,
        capture_time_us: u64,
        pose: Option<Pose>,
        detections: &[Detection],
    ) -> Result<Self, ValueError> {
        let detections =
            Vec::from_slice(detections).map_err(|_| ValueError::TooManyDetections {
                count: detections.len(),
                max: MAX_DETECTIONS,
            })?;
        Ok(Keyframe {
            frame_seq,
            capture_time_us,
            pose,
            detections,
        })
    }
}

impl CurveSample {
    /// Quantize a sample: position in observed pixels, whether a column scan found it, its weight in
    /// cells (saturates at 127 / [`CURVE_WEIGHT_STEPS_PER_CELL`]; negative or NaN is refused, +∞ saturates).
    pub fn from_domain(
        position_px: &Vector2<f64>,
        column: bool,
        weight: f64,
    ) -> Result<Self, ValueError> {
        let max = Detection::MAX_CENTROID_PX;
        let max_weight = f64::from(CURVE_SAMPLE_WEIGHT_MASK) / CURVE_WEIGHT_STEPS_PER_CELL;
        if weight.is_nan() {
            return Err(ValueError::NotFinite {
                field: "curve_weight",
            });
        }
        let w = quantize(
            "curve_weight",
            weight.min(max_weight),
            CURVE_WEIGHT_STEPS_PER_CELL,
            0.0,
            max_weight,
        )? as u8;
        Ok(CurveSample {
            u_16th_px: quantize("curve_u_px", position_px.x, CENTROID_STEPS_PER_PX, 0.0, max)?
                as u16,
            v_16th_px: quantize("curve_v_px", position_px.y, CENTROID_STEPS_PER_PX, 0.0, max)?
                as u16,
            weight_flags: w | if column { CURVE_SAMPLE_COLUMN } else { 0 },
        })
    }

    /// Position in observed (distorted) pixel coordinates.
    pub fn position_px(&self) -> Vector2<f64> {
        Vector2::new(
            f64::from(self.u_16th_px) / CENTROID_STEPS_PER_PX,
            f64::from(self.v_16th_px) / CENTROID_STEPS_PER_PX,
        )
    }

    /// Found on a column scan (`u` fixed, `v` measured).
    pub fn is_column(&self) -> bool {
        self.weight_flags & CURVE_SAMPLE_COLUMN != 0
    }

    /// Weight, cells.
    pub fn weight(&self) -> f64 {
        f64::from(self.weight_flags & CURVE_SAMPLE_WEIGHT_MASK) / CURVE_WEIGHT_STEPS_PER_CELL
    }
}

/// The first `N` of `items` as a bounded vector, and how many did not fit.
fn first_fitting<T: Copy, const N: usize>(items: &[T]) -> (Vec<T, N>, usize) {
    let kept = items.len().min(N);
    let mut out = Vec::new();
    for item in &items[..kept] {
        // `kept` ≤ the capacity, so this cannot fail.
        let _ = out.push(*item);
    }
    (out, items.len() - kept)
}

impl ConductorSamples {
    /// The first [`MAX_CURVE_SAMPLES`] of `samples` for keyframe `frame_seq`, and how many did not fit.
    pub fn new(frame_seq: u32, samples: &[CurveSample]) -> (Self, usize) {
        let (samples, left_out) = first_fitting::<_, MAX_CURVE_SAMPLES>(samples);
        (ConductorSamples { frame_seq, samples }, left_out)
    }
}

impl TiePoint {
    /// Quantize an observation of track `track` at `position_px` (observed pixels).
    pub fn from_domain(track: u16, position_px: &Vector2<f64>) -> Result<Self, ValueError> {
        let max = Detection::MAX_CENTROID_PX;
        Ok(TiePoint {
            track,
            u_16th_px: quantize("tie_u_px", position_px.x, CENTROID_STEPS_PER_PX, 0.0, max)? as u16,
            v_16th_px: quantize("tie_v_px", position_px.y, CENTROID_STEPS_PER_PX, 0.0, max)? as u16,
        })
    }

    /// Position in observed (distorted) pixel coordinates.
    pub fn position_px(&self) -> Vector2<f64> {
        Vector2::new(
            f64::from(self.u_16th_px) / CENTROID_STEPS_PER_PX,
            f64::from(self.v_16th_px) / CENTROID_STEPS_PER_PX,
        )
    }
}

impl TiePoints {
    /// The first [`MAX_TIE_POINTS`] of `points` for keyframe `frame_seq`, and how many did not fit.
    pub fn new(frame_seq: u32, points: &[TiePoint]) -> (Self, usize) {
        let (points, left_out) = first_fitting::<_, MAX_TIE_POINTS>(points);
        (TiePoints { frame_seq, points }, left_out)
    }
}

/// Copy `text` into a bounded wire string.
pub fn wire_string<const N: usize>(text: &str) -> Result<heapless::String<N>, ValueError> {
    heapless::String::try_from(text).map_err(|_| ValueError::StringTooLong {
        len: text.len(),
        max: N,
    })
}

impl From<crate::camera::CameraModel> for crate::packets::CameraIntrinsics {
    fn from(camera: crate::camera::CameraModel) -> Self {
        Self {
            width_px: camera.width_px,
            height_px: camera.height_px,
            f_px: camera.f_px,
            x0_px: camera.x0_px,
            y0_px: camera.y0_px,
            k1: camera.k1,
            k2: camera.k2,
            p1: camera.p1,
            p2: camera.p2,
            a: camera.a,
            b: camera.b,
        }
    }
}

impl From<crate::packets::CameraIntrinsics> for crate::camera::CameraModel {
    fn from(camera: crate::packets::CameraIntrinsics) -> Self {
        Self {
            width_px: camera.width_px,
            height_px: camera.height_px,
            f_px: camera.f_px,
            x0_px: camera.x0_px,
            y0_px: camera.y0_px,
            k1: camera.k1,
            k2: camera.k2,
            p1: camera.p1,
            p2: camera.p2,
            a: camera.a,
            b: camera.b,
        }
    }
}

impl From<crate::geodesy::Geodetic> for crate::packets::GeodeticOrigin {
    fn from(origin: crate::geodesy::Geodetic) -> Self {
        Self {
            lat_deg: origin.lat_deg,
            lon_deg: origin.lon_deg,
            h_m: origin.h_m,
        }
    }
}

impl crate::packets::GeodeticOrigin {
    /// As a checked [`crate::geodesy::Geodetic`] (`None` if non-finite or out of range).
    pub fn to_geodetic(&self) -> Option<crate::geodesy::Geodetic> {
        crate::geodesy::Geodetic::new(self.lat_deg, self.lon_deg, self.h_m)
    }
}

impl crate::packets::SessionHeader {
    /// Boresight (`gimbal_optical_from_camera`, see [`crate::frames`]) as a unit quaternion.
    pub fn boresight(&self) -> Result<UnitQuaternion<f64>, ValueError> {
        let [w, x, y, z] = self.boresight_wxyz.map(f64::from);
        let norm = libm::sqrt(w * w + x * x + y * y + z * z);
        if !norm.is_finite() {
            return Err(ValueError::NotFinite {
                field: "boresight_wxyz",
            });
        }
        if !(0.98..=1.02).contains(&norm) {
            return Err(ValueError::NonUnitQuaternion {
                field: "boresight_wxyz",
            });
        }
        Ok(UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)))
    }

    /// Store a boresight rotation (f32 `[w, x, y, z]`, `w >= 0`).
    pub fn boresight_to_wire(boresight: &UnitQuaternion<f64>) -> [f32; 4] {
        let q = boresight.quaternion();
        let sign = if q.w < 0.0 { -1.0 } else { 1.0 };
        [q.w, q.i, q.j, q.k].map(|c| (sign * c) as f32)
    }
}
