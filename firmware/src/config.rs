//! The onboard configuration file (TOML). Every section and key is optional; defaults suit the
//! paper's Phantom 4 RTK survey. Unknown keys are rejected so a typo does not go unnoticed.
//!
//! ```toml
//! [camera]                     # CameraModel, pixel-unit coefficients (paper Table 2)
//! width_px = 3840
//! height_px = 2160
//! f_px = 2668.048
//! [pose]
//! camera_time_offset_us = 0    # camera clock minus autopilot clock
//! boresight_rpy_deg = [0.0, 0.0, 0.0]   # about optical x, y, z (frames::from_roll_pitch_yaw)
//! lever_arm_body_m = [0.0, 0.0, 0.0]
//! min_fix_type = 3
//! max_wait_ms = 1500           # bounded wait for telemetry that brackets a frame
//! # origin = { lat_deg = 30.0, lon_deg = 114.0, h_m = 20.0 }   # else: first good fix
//! [keyframe]
//! baseline_m = 5.0
//! [spacers]
//! filter_radius_px = 48.0
//! min_conductor_px = 32
//! min_conductor_px_confirmed = 4    # enough where the symmetry refinement confirms the spacer
//! symmetry_refine = true       # centres from the image's point symmetry (false: mask centroids)
//! merge_share = 0.1            # fragments within 0.1 × their extent (cells, ≤ 4) are one spacer (0: off)
//! [segmenter]
//! tile_px = 512
//! threads = 1                  # tiles spread over this many workers
//! model = "models/spacer-seg-int8.onnx"   # or models/spacer-seg-fp32.onnx
//! [uplink]
//! max_datagrams_per_s = 200.0
//! [conductors]
//! max_samples = 0              # conductor centreline samples sent after each keyframe (≤ 96; 0: none)
//! scan_step_cells = 8          # every 8th row and column of output cells is scanned
//! [ties]                       # tie points: ground features tracked over keyframes (ties.rs)
//! max_tracks = 40              # live tracks (≤ 64; 0: none sent)
//! max_keyframes = 8            # keyframes a track is followed over
//! window_px = 21               # matched patch, pixels of the (≤ 1920 px wide) tracking image
//! search_px = 48               # the keyframe's common shift is searched this far (an IMU's attitude error)
//! ground_below_m = 45.0        # the ground plane the warp is predicted with, below the camera
//! ```

use crate::conductors::CentrelineConfig;
use crate::keyframe::KeyframeConfig;
use crate::segment::SegmenterConfig;
use crate::spacers::{CentroidWeighting, ExtractConfig, MergeConfig, SplitConfig, SymmetryConfig};
use crate::telemetry::{BufferConfig, PoseConfig};
use crate::uplink::{SpoolConfig, UplinkConfig};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use sagscope_protocol::camera::CameraModel;
use sagscope_protocol::frames::from_roll_pitch_yaw;
use sagscope_protocol::geodesy::Geodetic;
use sagscope_protocol::reliability::SenderConfig;
use serde::Deserialize;
use std::time::Duration;

/// Why a configuration is unusable.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// Not valid TOML or wrong keys/types.
    #[error("config: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value out of range.
    #[error("config: {field}: {reason}")]
    Invalid {
        /// Key.
        field: &'static str,
        /// Why.
        reason: String,
    },
    /// The file cannot be read.
    #[error("config file {path}: {source}")]
    Read {
        /// Path.
        path: String,
        /// OS error.
        source: std::io::Error,
    },
}

fn invalid(field: &'static str, reason: impl Into<String>) -> ConfigError {
    ConfigError::Invalid {
        field,
        reason: reason.into(),
    }
}

/// `[camera]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
#[allow(missing_docs)]
pub struct CameraSection {
    pub width_px: u32,
    pub height_px: u32,
    pub f_px: f64,
    pub x0_px: f64,
    pub y0_px: f64,
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub a: f64,
    pub b: f64,
}

impl Default for CameraSection {
    fn default() -> Self {
        let c = CameraModel::phantom4rtk();
        Self {
            width_px: c.width_px,
            height_px: c.height_px,
            f_px: c.f_px,
            x0_px: c.x0_px,
            y0_px: c.y0_px,
            k1: c.k1,
            k2: c.k2,
            p1: c.p1,
            p2: c.p2,
            a: c.a,
            b: c.b,
        }
    }
}

/// A WGS84 origin.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)]
pub struct OriginSection {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub h_m: f64,
}

/// `[pose]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct PoseSection {
    /// Camera clock minus autopilot clock, µs.
    pub camera_time_offset_us: i64,
    /// Boresight as roll, pitch, yaw about the optical axes, degrees.
    pub boresight_rpy_deg: [f64; 3],
    /// Boresight as a quaternion `[w, x, y, z]` (overrides `boresight_rpy_deg`).
    pub boresight_wxyz: Option<[f64; 4]>,
    /// Camera centre relative to the autopilot position, body FRD, metres.
    pub lever_arm_body_m: [f64; 3],
    /// Largest time between the two samples that bracket a frame, ms.
    pub max_bracket_span_ms: u64,
    /// Largest age of the GNSS fix, ms.
    pub max_fix_age_ms: u64,
    /// Lowest accepted GPS_FIX_TYPE.
    pub min_fix_type: u8,
    /// Ellipsoid minus MSL when GPS_RAW_INT has no ellipsoidal height, metres.
    pub geoid_undulation_m: f64,
    /// Attitude 1σ reported with poses, degrees.
    pub attitude_sigma_deg: f64,
    /// Fixed gimbal (roll, pitch, yaw relative to the body, degrees) when no gimbal telemetry.
    pub fixed_gimbal_rpy_deg: Option<[f64; 3]>,
    /// Bounded wait for telemetry that brackets a frame, ms (wall clock).
    pub max_wait_ms: u64,
    /// Session origin; else the first good fix.
    pub origin: Option<OriginSection>,
}

impl Default for PoseSection {
    fn default() -> Self {
        let p = PoseConfig::default();
        Self {
            camera_time_offset_us: 0,
            boresight_rpy_deg: [0.0; 3],
            boresight_wxyz: None,
            lever_arm_body_m: [0.0; 3],
            max_bracket_span_ms: p.max_bracket_span_us / 1000,
            max_fix_age_ms: p.max_fix_age_us / 1000,
            min_fix_type: p.min_fix_type,
            geoid_undulation_m: 0.0,
            attitude_sigma_deg: p.attitude_sigma_deg,
            fixed_gimbal_rpy_deg: None,
            max_wait_ms: 1500,
            origin: None,
        }
    }
}

/// `[telemetry]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TelemetrySection {
    /// Samples kept per stream.
    pub buffer_capacity: usize,
    /// Backward clock step that clears the buffer, ms.
    pub clock_jump_back_ms: u64,
    /// Forward step counted as a gap, ms.
    pub gap_ms: u64,
    /// Our MAVLink system id (heartbeats, uplink).
    pub system_id: u8,
    /// Our MAVLink component id (191 = onboard computer).
    pub component_id: u8,
}

impl Default for TelemetrySection {
    fn default() -> Self {
        let b = BufferConfig::default();
        Self {
            buffer_capacity: b.capacity,
            clock_jump_back_ms: b.clock_jump_back_us / 1000,
            gap_ms: b.gap_us / 1000,
            system_id: 1,
            component_id: 191,
        }
    }
}

/// `[keyframe]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct KeyframeSection {
    /// Travelled distance between keyframes, metres.
    pub baseline_m: f64,
    /// Least time between pose-less keyframes, ms (0 = never send them).
    pub poseless_interval_ms: u64,
}

impl Default for KeyframeSection {
    fn default() -> Self {
        let k = KeyframeConfig::default();
        Self {
            baseline_m: k.baseline_m,
            poseless_interval_ms: k.poseless_interval_us / 1000,
        }
    }
}

/// `[spacers]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SpacersSection {
    /// Paper's R, input pixels.
    pub filter_radius_px: f64,
    /// Paper's n, input pixels.
    pub min_conductor_px: u32,
    /// Conductor pixels enough where the symmetry refinement confirms the spacer.
    pub min_conductor_px_confirmed: u32,
    /// Smallest mask, input pixels.
    pub min_area_px: u32,
    /// `"probability"` or `"area"`.
    pub weighting: CentroidWeighting,
    /// Border band fraction.
    pub border_fraction: f64,
    /// Keep detections that fail the filter (flagged).
    pub keep_unsupported: bool,
    /// Split touching instances.
    pub split_touching: bool,
    /// Move each centroid to the image's centre of point symmetry (`spacers::symmetry`).
    pub symmetry_refine: bool,
    /// Fragments within this share of their extent are one spacer (`spacers::MergeConfig`; 0: off).
    pub merge_share: f64,
}

impl Default for SpacersSection {
    fn default() -> Self {
        let e = ExtractConfig::default();
        Self {
            filter_radius_px: e.filter_radius_px,
            min_conductor_px: e.min_conductor_px,
            min_conductor_px_confirmed: e.min_conductor_px_confirmed,
            min_area_px: e.min_area_px,
            weighting: e.weighting,
            border_fraction: e.border_fraction,
            keep_unsupported: e.keep_unsupported,
            split_touching: e.split.enabled,
            symmetry_refine: e.symmetry.enabled,
            merge_share: e.merge.share,
        }
    }
}

/// `[segmenter]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SegmenterSection {
    /// Tile edge, pixels (multiple of 16).
    pub tile_px: u32,
    /// Tile overlap, pixels.
    pub overlap_px: u32,
    /// Worker threads.
    pub threads: usize,
    /// Skip tiles without conductor evidence.
    pub skip_empty_tiles: bool,
    /// The segmentation model (ONNX): `models/spacer-seg-int8.onnx` (shipped, smaller) or
    /// `models/spacer-seg-fp32.onnx` (1.1–1.2× faster in tract on an AVX2 CPU without VNNI, with the
    /// patched tract under `vendor/`: `models/README.md` and the README's onboard benchmark). The
    /// `--model` flag of `sagscope-onboard` overrides it.
    pub model: String,
}

/// The model the onboard program loads when neither the configuration nor `--model` names one.
pub const DEFAULT_MODEL: &str = "models/spacer-seg-int8.onnx";

impl Default for SegmenterSection {
    fn default() -> Self {
        let s = SegmenterConfig::default();
        Self {
            tile_px: s.tile_px,
            overlap_px: s.overlap_px,
            threads: s.threads,
            skip_empty_tiles: s.skip_empty_tiles,
            model: DEFAULT_MODEL.into(),
        }
    }
}

/// `[uplink]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct UplinkSection {
    /// Survey session id; else the one in the spool directory, else a new one.
    pub session_id: Option<u32>,
    /// Radio budget, datagrams per second.
    pub max_datagrams_per_s: f64,
    /// Spool budget, MiB.
    pub spool_max_mib: u64,
    /// Retransmission timeout, ms.
    pub rto_ms: u64,
    /// Status period, ms.
    pub status_interval_ms: u64,
    /// SessionHeader re-send period, ms.
    pub session_header_interval_ms: u64,
    /// At the end of the input, wait this long for the ground to acknowledge everything, ms.
    pub drain_timeout_ms: u64,
}

impl Default for UplinkSection {
    fn default() -> Self {
        Self {
            session_id: None,
            max_datagrams_per_s: 200.0,
            spool_max_mib: 64,
            rto_ms: SenderConfig::default().rto_us / 1000,
            status_interval_ms: 1000,
            session_header_interval_ms: 10_000,
            drain_timeout_ms: 5000,
        }
    }
}

/// `[conductors]`: the conductors' centreline samples sent after each keyframe (`conductors`).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ConductorsSection {
    /// Most samples a keyframe sends, spread evenly over what the scans found (0: none sent, the
    /// default while the ground's use of them does not pay; at most `MAX_CURVE_SAMPLES`).
    pub max_samples: usize,
    /// Every this many output cells a row and a column are scanned.
    pub scan_step_cells: u32,
}

impl Default for ConductorsSection {
    fn default() -> Self {
        Self {
            max_samples: 0,
            scan_step_cells: CentrelineConfig::default().scan_step_cells,
        }
    }
}

/// `[ties]`: the tie points sent after each keyframe ([`crate::ties`]).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct TiesSection {
    /// Live tracks (at most `MAX_TIE_POINTS`; 0: the tracker is off).
    pub max_tracks: usize,
    /// Keyframes a track is followed over.
    pub max_keyframes: usize,
    /// Side of the matched patch, tracking pixels.
    pub window_px: usize,
    /// How far the keyframe's common image shift is searched, tracking pixels (0: not searched).
    pub search_px: usize,
    /// The ground plane the warp is predicted with, this far below the camera, metres.
    pub ground_below_m: f64,
}

impl Default for TiesSection {
    fn default() -> Self {
        let d = crate::ties::TieConfig::default();
        Self {
            max_tracks: d.max_tracks,
            max_keyframes: d.max_keyframes,
            window_px: d.window_px,
            search_px: d.search_px,
            ground_below_m: d.ground_below_m,
        }
    }
}

/// The whole file.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
#[allow(missing_docs)]
pub struct OnboardConfig {
    pub camera: CameraSection,
    pub pose: PoseSection,
    pub telemetry: TelemetrySection,
    pub keyframe: KeyframeSection,
    pub spacers: SpacersSection,
    pub segmenter: SegmenterSection,
    pub uplink: UplinkSection,
    pub conductors: ConductorsSection,
    pub ties: TiesSection,
}

fn deg(rpy: [f64; 3]) -> UnitQuaternion<f64> {
    from_roll_pitch_yaw(
        rpy[0].to_radians(),
        rpy[1].to_radians(),
        rpy[2].to_radians(),
    )
}

impl OnboardConfig {
    /// Parse TOML text and check it.
    pub fn from_toml(text: &str) -> Result<Self, ConfigError> {
        let c: Self = toml::from_str(text)?;
        c.validate()?;
        Ok(c)
    }

    /// Read and parse a file.
    pub fn load(path: &std::path::Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text)
    }

    /// Range checks.
    /// The tie-point tracker's settings.
    pub fn tie_config(&self) -> crate::ties::TieConfig {
        let t = &self.ties;
        crate::ties::TieConfig {
            max_tracks: t.max_tracks,
            max_keyframes: t.max_keyframes,
            window_px: t.window_px,
            search_px: t.search_px,
            ground_below_m: t.ground_below_m,
            ..crate::ties::TieConfig::default()
        }
    }

    pub fn validate(&self) -> Result<(), ConfigError> {
        if !self.camera_model().is_valid() {
            return Err(invalid("camera", "not a valid camera model"));
        }
        if !(self.keyframe.baseline_m.is_finite() && self.keyframe.baseline_m >= 0.0) {
            return Err(invalid("keyframe.baseline_m", "must be ≥ 0"));
        }
        let c = &self.conductors;
        if c.max_samples > sagscope_protocol::packets::MAX_CURVE_SAMPLES {
            return Err(invalid(
                "conductors.max_samples",
                "at most MAX_CURVE_SAMPLES (96)",
            ));
        }
        if c.scan_step_cells == 0 {
            return Err(invalid("conductors.scan_step_cells", "must be ≥ 1"));
        }
        let t = &self.ties;
        if t.max_tracks > sagscope_protocol::packets::MAX_TIE_POINTS {
            return Err(invalid("ties.max_tracks", "at most MAX_TIE_POINTS (64)"));
        }
        if t.max_keyframes < 2 {
            return Err(invalid("ties.max_keyframes", "must be ≥ 2"));
        }
        if !(5..=63).contains(&t.window_px) {
            return Err(invalid("ties.window_px", "must be 5 … 63"));
        }
        if t.search_px > 128 {
            return Err(invalid("ties.search_px", "must be 0 … 128"));
        }
        if !(t.ground_below_m.is_finite() && t.ground_below_m > 0.0) {
            return Err(invalid("ties.ground_below_m", "must be > 0"));
        }
        let s = &self.spacers;
        if !(s.filter_radius_px.is_finite() && s.filter_radius_px >= 0.0) {
            return Err(invalid("spacers.filter_radius_px", "must be ≥ 0"));
        }
        if !(s.merge_share.is_finite() && (0.0..=1.0).contains(&s.merge_share)) {
            return Err(invalid("spacers.merge_share", "must be in [0, 1]"));
        }
        if !(0.0..0.5).contains(&s.border_fraction) {
            return Err(invalid("spacers.border_fraction", "must be in [0, 0.5)"));
        }
        if let Some(q) = self.pose.boresight_wxyz {
            let n = q.iter().map(|c| c * c).sum::<f64>().sqrt();
            if !(0.99..=1.01).contains(&n) {
                return Err(invalid("pose.boresight_wxyz", "must be a unit quaternion"));
            }
        }
        if let Some(o) = self.pose.origin
            && Geodetic::new(o.lat_deg, o.lon_deg, o.h_m).is_none()
        {
            return Err(invalid("pose.origin", "not a valid WGS84 position"));
        }
        if !(self.uplink.max_datagrams_per_s.is_finite() && self.uplink.max_datagrams_per_s >= 1.0)
        {
            return Err(invalid("uplink.max_datagrams_per_s", "must be ≥ 1"));
        }
        if self.telemetry.buffer_capacity < 4 {
            return Err(invalid("telemetry.buffer_capacity", "must be ≥ 4"));
        }
        self.segmenter_config()
            .validate()
            .map_err(|e| invalid("segmenter", e.to_string()))?;
        Ok(())
    }

    /// The camera model.
    pub fn camera_model(&self) -> CameraModel {
        let c = &self.camera;
        CameraModel {
            width_px: c.width_px,
            height_px: c.height_px,
            f_px: c.f_px,
            x0_px: c.x0_px,
            y0_px: c.y0_px,
            k1: c.k1,
            k2: c.k2,
            p1: c.p1,
            p2: c.p2,
            a: c.a,
            b: c.b,
        }
    }

    /// Boresight rotation.
    pub fn boresight(&self) -> UnitQuaternion<f64> {
        match self.pose.boresight_wxyz {
            Some([w, x, y, z]) => UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
            None => deg(self.pose.boresight_rpy_deg),
        }
    }

    /// Pose interpolation settings.
    pub fn pose_config(&self) -> PoseConfig {
        let p = &self.pose;
        PoseConfig {
            camera_time_offset_us: p.camera_time_offset_us,
            boresight: self.boresight(),
            lever_arm_body_m: Vector3::from(p.lever_arm_body_m),
            max_bracket_span_us: p.max_bracket_span_ms * 1000,
            max_fix_age_us: p.max_fix_age_ms * 1000,
            min_fix_type: p.min_fix_type,
            geoid_undulation_m: p.geoid_undulation_m,
            attitude_sigma_deg: p.attitude_sigma_deg,
            fixed_body_from_gimbal: p.fixed_gimbal_rpy_deg.map(deg),
        }
    }

    /// Bounded wait for telemetry.
    pub fn max_wait(&self) -> Duration {
        Duration::from_millis(self.pose.max_wait_ms)
    }

    /// Configured origin.
    pub fn origin(&self) -> Option<Geodetic> {
        self.pose
            .origin
            .and_then(|o| Geodetic::new(o.lat_deg, o.lon_deg, o.h_m))
    }

    /// Telemetry buffer settings.
    pub fn buffer_config(&self) -> BufferConfig {
        BufferConfig {
            capacity: self.telemetry.buffer_capacity,
            clock_jump_back_us: self.telemetry.clock_jump_back_ms * 1000,
            gap_us: self.telemetry.gap_ms * 1000,
        }
    }

    /// Keyframe settings.
    pub fn keyframe_config(&self) -> KeyframeConfig {
        KeyframeConfig {
            baseline_m: self.keyframe.baseline_m,
            poseless_interval_us: match self.keyframe.poseless_interval_ms {
                0 => u64::MAX,
                ms => ms * 1000,
            },
        }
    }

    /// Spacer extraction settings.
    pub fn extract_config(&self) -> ExtractConfig {
        let s = &self.spacers;
        ExtractConfig {
            weighting: s.weighting,
            min_area_px: s.min_area_px,
            filter_radius_px: s.filter_radius_px,
            min_conductor_px: s.min_conductor_px,
            min_conductor_px_confirmed: s.min_conductor_px_confirmed,
            keep_unsupported: s.keep_unsupported,
            border_fraction: s.border_fraction,
            split: SplitConfig {
                enabled: s.split_touching,
                ..SplitConfig::default()
            },
            symmetry: SymmetryConfig {
                enabled: s.symmetry_refine,
                ..SymmetryConfig::default()
            },
            merge: MergeConfig {
                share: s.merge_share,
                ..MergeConfig::default()
            },
            ..ExtractConfig::default()
        }
    }

    /// The conductor centreline scan's settings.
    pub fn centreline_config(&self) -> CentrelineConfig {
        CentrelineConfig {
            scan_step_cells: self.conductors.scan_step_cells,
            ..CentrelineConfig::default()
        }
    }

    /// Segmenter settings.
    pub fn segmenter_config(&self) -> SegmenterConfig {
        let s = &self.segmenter;
        SegmenterConfig {
            tile_px: s.tile_px,
            overlap_px: s.overlap_px,
            threads: s.threads,
            skip_empty_tiles: s.skip_empty_tiles,
            ..SegmenterConfig::default()
        }
    }

    /// Uplink settings.
    pub fn uplink_config(&self) -> UplinkConfig {
        let u = &self.uplink;
        UplinkConfig {
            sender: SenderConfig {
                rto_us: u.rto_ms * 1000,
                ..SenderConfig::default()
            },
            spool: SpoolConfig {
                max_bytes: u.spool_max_mib << 20,
                ..SpoolConfig::default()
            },
            max_datagrams_per_s: u.max_datagrams_per_s,
            ..UplinkConfig::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_gives_defaults_and_typos_are_rejected() {
        let c = OnboardConfig::from_toml("").unwrap();
        assert_eq!(c.camera_model(), CameraModel::phantom4rtk());
        assert!(OnboardConfig::from_toml("[keyframe]\nbaseline = 3.0\n").is_err());
        let c = OnboardConfig::from_toml(
            "[keyframe]\nbaseline_m = 3.0\n[spacers]\nweighting = \"area\"\n[pose]\nboresight_rpy_deg = [0.1, 0.0, 0.0]\norigin = { lat_deg = 30.0, lon_deg = 114.0, h_m = 20.0 }\n",
        )
        .unwrap();
        assert_eq!(c.keyframe_config().baseline_m, 3.0);
        assert_eq!(c.extract_config().weighting, CentroidWeighting::Area);
        assert!((c.boresight().angle() - 0.1f64.to_radians()).abs() < 1e-12);
        assert!(c.origin().is_some());
        assert!(OnboardConfig::from_toml("[spacers]\nborder_fraction = 0.7\n").is_err());
        assert_eq!(
            c.conductors.max_samples, 0,
            "no conductor samples by default"
        );
        assert_eq!(
            c.centreline_config(),
            crate::conductors::CentrelineConfig::default()
        );
        let c = OnboardConfig::from_toml("[conductors]\nmax_samples = 32\nscan_step_cells = 4\n")
            .unwrap();
        assert_eq!(c.conductors.max_samples, 32);
        assert_eq!(c.centreline_config().scan_step_cells, 4);
        assert!(OnboardConfig::from_toml("[conductors]\nmax_samples = 97\n").is_err());
        assert!(OnboardConfig::from_toml("[conductors]\nscan_step_cells = 0\n").is_err());
        assert_eq!(c.ties.max_tracks, 40, "tie points on by default");
        let t =
            OnboardConfig::from_toml("[ties]\nmax_tracks = 0\nground_below_m = 60.0\n").unwrap();
        assert_eq!(
            (t.tie_config().max_tracks, t.tie_config().ground_below_m),
            (0, 60.0)
        );
        for bad in [
            "max_tracks = 65",
            "max_keyframes = 1",
            "window_px = 3",
            "search_px = 200",
            "ground_below_m = -1.0",
        ] {
            assert!(
                OnboardConfig::from_toml(&format!("[ties]\n{bad}\n")).is_err(),
                "{bad}"
            );
        }
        assert!(OnboardConfig::from_toml("[spacers]\nmerge_share = -0.1\n").is_err());
        assert!(OnboardConfig::from_toml("[spacers]\nmerge_share = nan\n").is_err());
        let c = OnboardConfig::from_toml("[spacers]\nmerge_share = 0.0\n").unwrap();
        assert_eq!(c.extract_config().merge.share, 0.0);
        assert_eq!(
            OnboardConfig::default().extract_config().merge,
            crate::spacers::MergeConfig::default()
        );
        assert_eq!(
            OnboardConfig::default().extract_config(),
            crate::spacers::ExtractConfig::default()
        );
        let c = OnboardConfig::from_toml("[spacers]\nmin_conductor_px_confirmed = 32\n").unwrap();
        assert_eq!(c.extract_config().min_conductor_px_confirmed, 32);
        assert!(OnboardConfig::from_toml("[segmenter]\ntile_px = 500\n").is_err());
        let c = OnboardConfig::from_toml("[segmenter]\nmodel = \"m/fp32.onnx\"\n").unwrap();
        assert_eq!(c.segmenter.model, "m/fp32.onnx");
        assert_eq!(OnboardConfig::default().segmenter.model, DEFAULT_MODEL);
    }
}
