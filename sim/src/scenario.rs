//! Scenario files: the TOML description of a simulated survey (line, terrain, flight, sensors, camera, link).
//!
//! Every table uses `deny_unknown_fields`, so a misspelt key is an error, and [`Scenario::validate`] rejects
//! NaN, negative lengths and impossible geometry with a typed [`ScenarioError`] naming the offending field.

use std::path::Path;

use sagscope_protocol::camera::CameraModel;
use serde::{Deserialize, Serialize};

use crate::link::LinkImpairment;

/// Why a scenario could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("reading scenario {path}: {source}")]
    Read {
        /// The path given.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The TOML did not parse or did not match the schema (unknown field, wrong type...).
    #[error("parsing scenario: {0}")]
    Parse(#[from] toml::de::Error),
    /// A value is NaN or infinite.
    #[error("{field} is not finite ({value})")]
    NotFinite {
        /// Dotted path of the field.
        field: String,
        /// The value found.
        value: f64,
    },
    /// A value lies outside its allowed range.
    #[error("{field} = {value} is out of range ({expected})")]
    OutOfRange {
        /// Dotted path of the field.
        field: String,
        /// The value found.
        value: f64,
        /// What was expected, in words.
        expected: &'static str,
    },
    /// The geometry cannot exist (e.g. too few towers, a sag the span cannot have).
    #[error("impossible geometry: {0}")]
    Geometry(String),
}

/// A complete simulated survey.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// Short name, used in reports.
    pub name: String,
    /// Master seed: every random stream of the scenario is derived from it.
    pub seed: u64,
    /// WGS84 origin of the scenario's local ENU frame.
    pub origin: OriginSpec,
    /// Terrain and land cover.
    pub terrain: TerrainSpec,
    /// The power line.
    pub line: LineSpec,
    /// Wind: conductor swing and spacer motion.
    #[serde(default)]
    pub wind: WindSpec,
    /// The flight.
    pub flight: FlightSpec,
    /// Sensor noise.
    #[serde(default)]
    pub sensors: SensorSpec,
    /// Camera and rendering.
    #[serde(default)]
    pub camera: CameraSpec,
    /// Radio link impairment between onboard and ground.
    #[serde(default)]
    pub link: LinkImpairment,
    /// Settings of the onboard program the survey runs beyond what the scenario implies.
    #[serde(default)]
    pub onboard: OnboardSpec,
}

/// `[onboard]`: what the survey's onboard program does beyond the scenario's camera and sensors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct OnboardSpec {
    /// Conductor centreline samples sent after each keyframe (the onboard's `[conductors] max_samples`;
    /// 0, the default: none).
    pub conductor_samples: usize,
    /// Live tie-point tracks (the onboard's `[ties] max_tracks`; 0: none sent).
    pub tie_points: usize,
    /// Keyframes a tie-point track is followed over (the onboard's `[ties] max_keyframes`).
    pub tie_keyframes: usize,
}

impl Default for OnboardSpec {
    fn default() -> Self {
        Self {
            conductor_samples: 0,
            tie_points: 40,
            tie_keyframes: sagscope_firmware::ties::TieConfig::default().max_keyframes,
        }
    }
}

/// WGS84 origin of the local ENU frame.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OriginSpec {
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Ellipsoidal height, metres (ENU z = 0 there).
    pub h_m: f64,
}

/// Terrain: a ground profile through the towers plus procedural relief, and land-cover classes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TerrainSpec {
    /// Ellipsoidal ground height where a tower gives none, metres.
    pub base_h_m: f64,
    /// Peak-to-peak amplitude of the procedural relief, metres.
    #[serde(default)]
    pub relief_m: f64,
    /// Typical horizontal wavelength of the relief, metres.
    #[serde(default = "default_relief_wavelength")]
    pub relief_wavelength_m: f64,
    /// Grid step of `terrain.csv`, metres.
    #[serde(default = "default_grid_step")]
    pub grid_step_m: f64,
    /// Half width of the corridor written to `terrain.csv`, metres.
    #[serde(default = "default_corridor")]
    pub corridor_half_width_m: f64,
    /// Land-cover classes present (see [`crate::render::background::Cover`]).
    #[serde(default = "default_covers")]
    pub covers: Vec<String>,
}

fn default_relief_wavelength() -> f64 {
    300.0
}
fn default_grid_step() -> f64 {
    20.0
}
fn default_corridor() -> f64 {
    100.0
}
fn default_covers() -> Vec<String> {
    ["grass", "crops", "forest", "road", "water", "houses"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

/// The line: towers, spans, phases and ground wires.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LineSpec {
    /// Azimuth of the first span, degrees clockwise from north.
    pub azimuth_deg: f64,
    /// Towers in line order (the ledger).
    pub towers: Vec<TowerSpec>,
    /// Spans, `towers.len() - 1` of them.
    pub spans: Vec<SpanSpec>,
    /// Phases (bundles), left to right looking from a tower to the next.
    pub phases: Vec<PhaseSpec>,
    /// Ground (shield) wires above the phases.
    #[serde(default)]
    pub ground_wires: Vec<GroundWireSpec>,
    /// Conductor (sub-conductor) properties.
    pub conductor: ConductorSpec,
}

/// One tower of the ledger.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TowerSpec {
    /// Tower id, as written to `towers.csv`.
    pub id: String,
    /// Horizontal distance from the previous tower, metres (ignored for the first).
    #[serde(default)]
    pub span_m: f64,
    /// Line deflection at this tower, degrees (positive turns right / clockwise).
    #[serde(default)]
    pub turn_deg: f64,
    /// Ground height at the tower, ellipsoidal metres (default: `terrain.base_h_m`).
    #[serde(default)]
    pub ground_h_m: Option<f64>,
    /// Height of the (middle) phase attachment above the ground, metres.
    pub attach_h_m: f64,
}

/// How the tension of a span is given.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SpanSpec {
    /// Target sag (largest vertical curve–chord distance), metres.
    #[serde(default)]
    pub sag_m: Option<f64>,
    /// Horizontal tension, newtons (used if `sag_m` is absent).
    #[serde(default)]
    pub horizontal_tension_n: Option<f64>,
    /// Number of spacers in the span.
    pub spacers: u32,
}

/// One phase: a bundle of sub-conductors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PhaseSpec {
    /// Phase name (e.g. "L", "M", "R").
    pub name: String,
    /// Horizontal offset of the bundle centre from the line axis, metres, positive to the right.
    #[serde(default)]
    pub lateral_m: f64,
    /// Vertical offset from the tower's attachment height, metres.
    #[serde(default)]
    pub height_offset_m: f64,
    /// Number of sub-conductors: 1, 2, 4 or 6.
    pub subconductors: u32,
    /// Distance between adjacent sub-conductors, metres (e.g. 0.45).
    pub bundle_spacing_m: f64,
}

/// A ground wire (no spacers).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GroundWireSpec {
    /// Horizontal offset from the line axis, metres.
    pub lateral_m: f64,
    /// Height above the tower's attachment height, metres.
    pub height_above_attach_m: f64,
    /// Diameter, metres.
    pub diameter_m: f64,
    /// Sag as a fraction of the phase sag of the same span.
    #[serde(default = "default_gw_sag")]
    pub sag_ratio: f64,
}

fn default_gw_sag() -> f64 {
    0.8
}

/// Sub-conductor properties.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConductorSpec {
    /// Diameter, metres.
    pub diameter_m: f64,
    /// Weight per metre, N/m.
    pub weight_n_per_m: f64,
}

/// Wind: the conductor plane swings about the chord, spacers jitter.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WindSpec {
    /// Mean blow-out angle of the conductor plane, degrees.
    #[serde(default)]
    pub mean_swing_deg: f64,
    /// Amplitude of the swing oscillation, degrees.
    #[serde(default)]
    pub swing_amplitude_deg: f64,
    /// Period of the swing oscillation, seconds.
    #[serde(default = "default_swing_period")]
    pub swing_period_s: f64,
    /// RMS of the additional spacer motion along the conductor, metres.
    #[serde(default)]
    pub spacer_jitter_m: f64,
}

fn default_swing_period() -> f64 {
    6.0
}

impl Default for WindSpec {
    fn default() -> Self {
        Self {
            mean_swing_deg: 0.0,
            swing_amplitude_deg: 0.0,
            swing_period_s: default_swing_period(),
            spacer_jitter_m: 0.0,
        }
    }
}

/// The flight along the line.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlightSpec {
    /// Height above the chord through the tower tops (attachment points), metres.
    pub height_above_attach_m: f64,
    /// Horizontal offset from the line axis, metres, positive to the right.
    #[serde(default)]
    pub lateral_offset_m: f64,
    /// Ground speed, m/s.
    pub speed_m_s: f64,
    /// Gimbal pitch, degrees (−90 = nadir).
    pub gimbal_pitch_deg: f64,
    /// Gimbal yaw relative to the body, degrees.
    #[serde(default)]
    pub gimbal_yaw_deg: f64,
    /// Camera frame rate, frames per second.
    pub frame_rate_hz: f64,
    /// Autopilot boot time at the start of the survey, microseconds.
    #[serde(default = "default_start_us")]
    pub start_time_us: u64,
    /// Distance flown before the first tower, metres.
    #[serde(default)]
    pub lead_in_m: f64,
    /// Radius of the turn at a tower, metres (heading changes smoothly over it).
    #[serde(default = "default_turn_radius")]
    pub turn_radius_m: f64,
    /// Fly the line back after the lead-out, as an inspection flight that returns to its take-off point does.
    /// The return leg looks along the line the other way, which makes a fixed camera tilt observable: in a
    /// single pass flown in one direction it cannot be told from the conductor's height.
    #[serde(default)]
    pub return_pass: bool,
    /// Horizontal offset of the return leg from the line axis, metres, positive to the right of the outbound
    /// direction; by default the mirror of `lateral_offset_m`. The turn-around is a sidestep between the two
    /// offsets beyond the lead-out, so they must be at least [`MIN_RETURN_SIDESTEP_M`] apart.
    #[serde(default)]
    pub return_lateral_offset_m: Option<f64>,
}

/// Smallest distance between the outbound and the return leg, metres.
pub const MIN_RETURN_SIDESTEP_M: f64 = 2.0;

impl FlightSpec {
    /// Horizontal offset of the return leg (meaningful with `return_pass`), metres.
    pub fn return_offset_m(&self) -> f64 {
        self.return_lateral_offset_m
            .unwrap_or(-self.lateral_offset_m)
    }
}

fn default_start_us() -> u64 {
    60_000_000
}
fn default_turn_radius() -> f64 {
    30.0
}

/// Sensor noise, like real hardware.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// RTK horizontal σ per axis, constant part, metres.
    pub rtk_h_sigma_m: f64,
    /// RTK horizontal σ, distance-proportional part, parts per million of the base distance.
    pub rtk_h_ppm: f64,
    /// RTK vertical σ, metres.
    pub rtk_v_sigma_m: f64,
    /// Distance to the RTK base station, metres.
    pub base_distance_m: f64,
    /// Correlation time of the RTK error, seconds (0 = white).
    pub rtk_tau_s: f64,
    /// Fix-type changes: (start time after survey start in seconds, duration in seconds, "float" | "3d").
    pub fix_outages: Vec<FixOutage>,
    /// Attitude white noise σ per axis, degrees.
    pub attitude_sigma_deg: f64,
    /// Attitude bias σ per axis (slowly varying), degrees.
    pub attitude_bias_deg: f64,
    /// Correlation time of the attitude bias, seconds.
    pub attitude_bias_tau_s: f64,
    /// Gimbal attitude noise σ per axis, degrees.
    pub gimbal_sigma_deg: f64,
    /// Boresight misalignment (roll, pitch, yaw of optical vs gimbal), degrees.
    pub boresight_deg: [f64; 3],
    /// Fixed camera–telemetry time offset (capture clock minus true), microseconds.
    pub time_offset_us: f64,
    /// Capture time jitter σ, microseconds.
    pub time_jitter_us: f64,
    /// Geoid undulation (ellipsoid minus MSL), metres, for GLOBAL_POSITION_INT.alt.
    pub geoid_undulation_m: f64,
}

/// A period without an RTK fixed solution.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FixOutage {
    /// Start, seconds after the survey start.
    pub start_s: f64,
    /// Duration, seconds.
    pub duration_s: f64,
    /// "float" or "3d".
    pub fix: String,
    /// Horizontal and vertical σ during the outage, metres.
    pub sigma_m: f64,
}

impl Default for SensorSpec {
    fn default() -> Self {
        Self {
            rtk_h_sigma_m: 0.01,
            rtk_h_ppm: 1.0,
            rtk_v_sigma_m: 0.015,
            base_distance_m: 2000.0,
            rtk_tau_s: 5.0,
            fix_outages: Vec::new(),
            attitude_sigma_deg: 0.02,
            attitude_bias_deg: 0.05,
            attitude_bias_tau_s: 120.0,
            gimbal_sigma_deg: 0.01,
            boresight_deg: [0.0, 0.0, 0.0],
            time_offset_us: 0.0,
            time_jitter_us: 0.0,
            geoid_undulation_m: 0.0,
        }
    }
}

/// Camera intrinsics and rendering options.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Named camera model ("phantom4rtk") or "custom" with `model` filled.
    pub preset: String,
    /// Explicit model for `preset = "custom"`.
    #[serde(default)]
    pub model: Option<CameraModel>,
    /// Exposure gain (1 = nominal).
    pub exposure: f64,
    /// Sensor noise σ, in 8-bit grey levels.
    pub noise_sigma: f64,
    /// Blur radius in pixels (0 = none).
    pub blur_px: u32,
    /// JPEG quality for compression artefacts (0 = none).
    pub jpeg_quality: u8,
    /// Resolution scale of the camera (e.g. 0.5: half width and height, focal length and principal point
    /// halved, distortion rescaled to the same shape), for fast test surveys.
    #[serde(default = "unit_scale")]
    pub scale: f64,
}

fn unit_scale() -> f64 {
    1.0
}

impl Default for CameraSpec {
    fn default() -> Self {
        Self {
            preset: "phantom4rtk".into(),
            model: None,
            exposure: 1.0,
            noise_sigma: 2.0,
            blur_px: 0,
            jpeg_quality: 0,
            scale: 1.0,
        }
    }
}

impl CameraSpec {
    /// The camera model this spec names.
    pub fn camera_model(&self) -> Result<CameraModel, ScenarioError> {
        let s = self.scale;
        if !(s.is_finite() && s > 0.0 && s <= 1.0) {
            return Err(ScenarioError::Geometry(format!(
                "camera.scale {s} must be in (0, 1]"
            )));
        }
        // Pixel coordinates scale by s about the top-left pixel's centre; Δ(s·r) = s·Δ(r) keeps the shape.
        let m = self.unscaled_model()?;
        let (w, h) = (
            ((f64::from(m.width_px) * s).round() as u32).max(1),
            ((f64::from(m.height_px) * s).round() as u32).max(1),
        );
        Ok(CameraModel {
            width_px: w,
            height_px: h,
            f_px: m.f_px * s,
            x0_px: (m.x0_px + 0.5) * s - 0.5,
            y0_px: (m.y0_px + 0.5) * s - 0.5,
            k1: m.k1 / (s * s),
            k2: m.k2 / s.powi(4),
            p1: m.p1 / s,
            p2: m.p2 / s,
            ..m
        })
    }

    fn unscaled_model(&self) -> Result<CameraModel, ScenarioError> {
        match (self.preset.as_str(), self.model) {
            ("phantom4rtk", None) => Ok(CameraModel::phantom4rtk()),
            ("custom", Some(m)) if m.is_valid() => Ok(m),
            ("custom", _) => Err(ScenarioError::Geometry(
                "camera.preset = \"custom\" needs a valid camera.model".into(),
            )),
            (other, _) => Err(ScenarioError::Geometry(format!(
                "camera.preset {other:?} is unknown (phantom4rtk, custom)"
            ))),
        }
    }
}

fn finite(field: &str, value: f64) -> Result<f64, ScenarioError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(ScenarioError::NotFinite {
            field: field.into(),
            value,
        })
    }
}

fn range(
    field: &str,
    value: f64,
    lo: f64,
    hi: f64,
    expected: &'static str,
) -> Result<f64, ScenarioError> {
    finite(field, value)?;
    if value < lo || value > hi {
        return Err(ScenarioError::OutOfRange {
            field: field.into(),
            value,
            expected,
        });
    }
    Ok(value)
}

impl Scenario {
    /// Parses and validates a scenario from TOML text.
    pub fn from_toml(text: &str) -> Result<Self, ScenarioError> {
        let s: Scenario = toml::from_str(text)?;
        s.validate()?;
        Ok(s)
    }

    /// Reads, parses and validates a scenario file.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            path: path.display().to_string(),
            source,
        })?;
        Self::from_toml(&text)
    }

    /// Checks every value for finiteness, range and geometric possibility.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        range(
            "origin.lat_deg",
            self.origin.lat_deg,
            -89.0,
            89.0,
            "-89..89",
        )?;
        range(
            "origin.lon_deg",
            self.origin.lon_deg,
            -180.0,
            180.0,
            "-180..180",
        )?;
        range(
            "origin.h_m",
            self.origin.h_m,
            -500.0,
            9000.0,
            "-500..9000 m",
        )?;
        let t = &self.terrain;
        range(
            "terrain.base_h_m",
            t.base_h_m,
            -500.0,
            9000.0,
            "-500..9000 m",
        )?;
        range("terrain.relief_m", t.relief_m, 0.0, 500.0, "0..500 m")?;
        range(
            "terrain.relief_wavelength_m",
            t.relief_wavelength_m,
            10.0,
            1e5,
            "10 m..100 km",
        )?;
        range(
            "terrain.grid_step_m",
            t.grid_step_m,
            1.0,
            1000.0,
            "1..1000 m",
        )?;
        range(
            "terrain.corridor_half_width_m",
            t.corridor_half_width_m,
            0.0,
            5000.0,
            "0..5000 m",
        )?;
        for c in &t.covers {
            if crate::render::background::Cover::from_name(c).is_none() {
                return Err(ScenarioError::Geometry(format!(
                    "terrain.covers: unknown cover {c:?}"
                )));
            }
        }
        let l = &self.line;
        finite("line.azimuth_deg", l.azimuth_deg)?;
        if l.towers.len() < 2 {
            return Err(ScenarioError::Geometry(format!(
                "line.towers: need at least 2 towers, got {}",
                l.towers.len()
            )));
        }
        if l.spans.len() + 1 != l.towers.len() {
            return Err(ScenarioError::Geometry(format!(
                "line.spans: {} towers need {} spans, got {}",
                l.towers.len(),
                l.towers.len() - 1,
                l.spans.len()
            )));
        }
        let mut ids = std::collections::BTreeSet::new();
        for (i, tw) in l.towers.iter().enumerate() {
            let f = |n: &str| format!("line.towers[{i}].{n}");
            if tw.id.is_empty() || tw.id.contains([',', '"', '\n']) || !ids.insert(tw.id.clone()) {
                return Err(ScenarioError::Geometry(format!(
                    "line.towers[{i}].id {:?} is empty, duplicated or contains , \" or newline",
                    tw.id
                )));
            }
            if i > 0 {
                range(&f("span_m"), tw.span_m, 20.0, 3000.0, "20..3000 m")?;
            }
            range(&f("turn_deg"), tw.turn_deg, -60.0, 60.0, "-60..60 degrees")?;
            range(&f("attach_h_m"), tw.attach_h_m, 3.0, 200.0, "3..200 m")?;
            if let Some(g) = tw.ground_h_m {
                range(&f("ground_h_m"), g, -500.0, 9000.0, "-500..9000 m")?;
            }
        }
        let c = &l.conductor;
        range(
            "line.conductor.diameter_m",
            c.diameter_m,
            0.003,
            0.1,
            "3..100 mm",
        )?;
        range(
            "line.conductor.weight_n_per_m",
            c.weight_n_per_m,
            0.5,
            100.0,
            "0.5..100 N/m",
        )?;
        for (i, sp) in l.spans.iter().enumerate() {
            let f = |n: &str| format!("line.spans[{i}].{n}");
            match (sp.sag_m, sp.horizontal_tension_n) {
                (Some(s), None) => {
                    range(&f("sag_m"), s, 0.01, 200.0, "0.01..200 m")?;
                    let span = l.towers[i + 1].span_m;
                    if s > 0.25 * span {
                        return Err(ScenarioError::Geometry(format!(
                            "line.spans[{i}].sag_m = {s} is more than a quarter of the {span} m span"
                        )));
                    }
                }
                (None, Some(h)) => {
                    range(&f("horizontal_tension_n"), h, 100.0, 1e6, "100 N..1 MN")?;
                }
                _ => {
                    return Err(ScenarioError::Geometry(format!(
                        "line.spans[{i}]: give exactly one of sag_m and horizontal_tension_n"
                    )));
                }
            }
            range(&f("spacers"), f64::from(sp.spacers), 0.0, 40.0, "0..40")?;
        }
        if l.phases.is_empty() {
            return Err(ScenarioError::Geometry(
                "line.phases: need at least one phase".into(),
            ));
        }
        for (i, p) in l.phases.iter().enumerate() {
            let f = |n: &str| format!("line.phases[{i}].{n}");
            if !matches!(p.subconductors, 1 | 2 | 4 | 6) {
                return Err(ScenarioError::OutOfRange {
                    field: f("subconductors"),
                    value: f64::from(p.subconductors),
                    expected: "1, 2, 4 or 6",
                });
            }
            if p.name.is_empty() || p.name.contains([':', ';', ',', '"']) {
                return Err(ScenarioError::Geometry(format!(
                    "{}: bad phase name {:?}",
                    f("name"),
                    p.name
                )));
            }
            range(&f("lateral_m"), p.lateral_m, -50.0, 50.0, "-50..50 m")?;
            range(
                &f("height_offset_m"),
                p.height_offset_m,
                -50.0,
                50.0,
                "-50..50 m",
            )?;
            range(
                &f("bundle_spacing_m"),
                p.bundle_spacing_m,
                0.1,
                1.5,
                "0.1..1.5 m",
            )?;
        }
        for (i, g) in l.ground_wires.iter().enumerate() {
            let f = |n: &str| format!("line.ground_wires[{i}].{n}");
            range(&f("lateral_m"), g.lateral_m, -50.0, 50.0, "-50..50 m")?;
            range(
                &f("height_above_attach_m"),
                g.height_above_attach_m,
                0.5,
                50.0,
                "0.5..50 m",
            )?;
            range(&f("diameter_m"), g.diameter_m, 0.003, 0.1, "3..100 mm")?;
            range(&f("sag_ratio"), g.sag_ratio, 0.1, 2.0, "0.1..2")?;
        }
        let w = &self.wind;
        range(
            "wind.mean_swing_deg",
            w.mean_swing_deg,
            -45.0,
            45.0,
            "-45..45 degrees",
        )?;
        range(
            "wind.swing_amplitude_deg",
            w.swing_amplitude_deg,
            0.0,
            30.0,
            "0..30 degrees",
        )?;
        range(
            "wind.swing_period_s",
            w.swing_period_s,
            0.5,
            120.0,
            "0.5..120 s",
        )?;
        range(
            "wind.spacer_jitter_m",
            w.spacer_jitter_m,
            0.0,
            1.0,
            "0..1 m",
        )?;
        let fl = &self.flight;
        range(
            "flight.height_above_attach_m",
            fl.height_above_attach_m,
            1.0,
            200.0,
            "1..200 m",
        )?;
        range(
            "flight.lateral_offset_m",
            fl.lateral_offset_m,
            -100.0,
            100.0,
            "-100..100 m",
        )?;
        range("flight.speed_m_s", fl.speed_m_s, 0.1, 30.0, "0.1..30 m/s")?;
        range(
            "flight.gimbal_pitch_deg",
            fl.gimbal_pitch_deg,
            -90.0,
            0.0,
            "-90..0 degrees",
        )?;
        range(
            "flight.gimbal_yaw_deg",
            fl.gimbal_yaw_deg,
            -180.0,
            180.0,
            "-180..180 degrees",
        )?;
        range(
            "flight.frame_rate_hz",
            fl.frame_rate_hz,
            0.01,
            60.0,
            "0.01..60 Hz",
        )?;
        range("flight.lead_in_m", fl.lead_in_m, 0.0, 1000.0, "0..1000 m")?;
        range(
            "flight.turn_radius_m",
            fl.turn_radius_m,
            1.0,
            500.0,
            "1..500 m",
        )?;
        if let Some(r) = fl.return_lateral_offset_m {
            range(
                "flight.return_lateral_offset_m",
                r,
                -100.0,
                100.0,
                "-100..100 m",
            )?;
        }
        if fl.return_pass
            && (fl.return_offset_m() - fl.lateral_offset_m).abs() < MIN_RETURN_SIDESTEP_M
        {
            return Err(ScenarioError::Geometry(format!(
                "flight.return_pass: the return leg's offset ({} m) must be at least {MIN_RETURN_SIDESTEP_M} m \
                 from the outbound leg's ({} m); set flight.return_lateral_offset_m",
                fl.return_offset_m(),
                fl.lateral_offset_m
            )));
        }
        let s = &self.sensors;
        range(
            "sensors.rtk_h_sigma_m",
            s.rtk_h_sigma_m,
            0.0,
            10.0,
            "0..10 m",
        )?;
        range("sensors.rtk_h_ppm", s.rtk_h_ppm, 0.0, 100.0, "0..100 ppm")?;
        range(
            "sensors.rtk_v_sigma_m",
            s.rtk_v_sigma_m,
            0.0,
            10.0,
            "0..10 m",
        )?;
        range(
            "sensors.base_distance_m",
            s.base_distance_m,
            0.0,
            1e5,
            "0..100 km",
        )?;
        range("sensors.rtk_tau_s", s.rtk_tau_s, 0.0, 1e4, "0..1e4 s")?;
        for (i, o) in s.fix_outages.iter().enumerate() {
            let f = |n: &str| format!("sensors.fix_outages[{i}].{n}");
            range(&f("start_s"), o.start_s, 0.0, 1e6, "0..1e6 s")?;
            range(&f("duration_s"), o.duration_s, 0.0, 1e6, "0..1e6 s")?;
            range(&f("sigma_m"), o.sigma_m, 0.0, 50.0, "0..50 m")?;
            if !matches!(o.fix.as_str(), "float" | "3d") {
                return Err(ScenarioError::Geometry(format!(
                    "{}: {:?} is not float or 3d",
                    f("fix"),
                    o.fix
                )));
            }
        }
        range(
            "sensors.attitude_sigma_deg",
            s.attitude_sigma_deg,
            0.0,
            5.0,
            "0..5 degrees",
        )?;
        range(
            "sensors.attitude_bias_deg",
            s.attitude_bias_deg,
            0.0,
            5.0,
            "0..5 degrees",
        )?;
        range(
            "sensors.attitude_bias_tau_s",
            s.attitude_bias_tau_s,
            1.0,
            1e5,
            "1..1e5 s",
        )?;
        range(
            "sensors.gimbal_sigma_deg",
            s.gimbal_sigma_deg,
            0.0,
            5.0,
            "0..5 degrees",
        )?;
        for (k, b) in s.boresight_deg.iter().enumerate() {
            range(
                &format!("sensors.boresight_deg[{k}]"),
                *b,
                -5.0,
                5.0,
                "-5..5 degrees",
            )?;
        }
        range(
            "sensors.time_offset_us",
            s.time_offset_us,
            -1e6,
            1e6,
            "-1..1 s",
        )?;
        range(
            "sensors.time_jitter_us",
            s.time_jitter_us,
            0.0,
            1e5,
            "0..0.1 s",
        )?;
        range(
            "sensors.geoid_undulation_m",
            s.geoid_undulation_m,
            -120.0,
            120.0,
            "-120..120 m",
        )?;
        let cam = &self.camera;
        self.camera.camera_model()?;
        range("camera.exposure", cam.exposure, 0.1, 10.0, "0.1..10")?;
        range("camera.noise_sigma", cam.noise_sigma, 0.0, 50.0, "0..50")?;
        range(
            "camera.blur_px",
            f64::from(cam.blur_px),
            0.0,
            8.0,
            "0..8 px",
        )?;
        range(
            "camera.jpeg_quality",
            f64::from(cam.jpeg_quality),
            0.0,
            100.0,
            "0..100",
        )?;
        self.link
            .validate()
            .map_err(|e| ScenarioError::Geometry(format!("link: {e}")))?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario_dir() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios")
    }

    #[test]
    fn shipped_scenarios_load() {
        for name in ["paper", "inclined", "windy", "smoke"] {
            let p = scenario_dir().join(format!("{name}.toml"));
            let s = Scenario::load(&p).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(s.name, name);
        }
    }

    #[test]
    fn unknown_field_is_rejected() {
        let text = std::fs::read_to_string(scenario_dir().join("smoke.toml")).unwrap();
        let bad = text.replacen("[flight]", "[flight]\nspeed_kmh = 3.0", 1);
        let e = Scenario::from_toml(&bad).unwrap_err();
        assert!(matches!(e, ScenarioError::Parse(_)), "{e}");
        assert!(e.to_string().contains("speed_kmh"), "{e}");
    }

    #[test]
    fn nan_and_negative_values_are_rejected() {
        let text = std::fs::read_to_string(scenario_dir().join("smoke.toml")).unwrap();
        let mut s: Scenario = toml::from_str(&text).unwrap();
        s.validate().unwrap();
        let mut nan = s.clone();
        nan.flight.speed_m_s = f64::NAN;
        assert!(matches!(
            nan.validate(),
            Err(ScenarioError::NotFinite { .. })
        ));
        let mut neg = s.clone();
        neg.line.towers[1].span_m = -300.0;
        assert!(matches!(
            neg.validate(),
            Err(ScenarioError::OutOfRange { .. })
        ));
        s.line.spans[0].sag_m = Some(s.line.towers[1].span_m * 0.4);
        assert!(matches!(s.validate(), Err(ScenarioError::Geometry(_))));
    }

    #[test]
    fn span_count_must_match_towers() {
        let text = std::fs::read_to_string(scenario_dir().join("smoke.toml")).unwrap();
        let mut s: Scenario = toml::from_str(&text).unwrap();
        s.line.spans.push(s.line.spans[0]);
        let e = s.validate().unwrap_err();
        assert!(e.to_string().contains("spans"), "{e}");
    }
}
