//! Camera pose at a frame's capture time, interpolated from the telemetry buffer.
//!
//! The capture time (camera clock) is moved onto the autopilot clock with the configured
//! offset (`t_autopilot = t_camera − camera_time_offset_us`). Position is interpolated linearly
//! (in the session's ENU frame, between the two GLOBAL_POSITION_INT samples that bracket the
//! time), vehicle and gimbal attitude by slerp. The camera attitude is
//! `world_from_camera = ENU_FROM_NED · ned_from_body · body_from_gimbal · GIMBAL_FROM_OPTICAL ·
//! boresight` (the shared [`sagscope_protocol::frames::world_from_camera`]); the camera centre is
//! the vehicle position plus the body-frame lever arm.
//!
//! Nothing is guessed: no extrapolation past the newest sample, no bridging of a bracket wider
//! than `max_bracket_span_us`, no pose without a recent enough GNSS fix of at least
//! `min_fix_type`. Each refusal is a [`PoseUnavailable`] reason the caller counts.

use super::buffer::{Ring, TelemetryBuffer, Timed};
use super::sample::{FixSample, GimbalFrame, PositionSample};
use nalgebra::{UnitQuaternion, Vector3};
use sagscope_protocol::frames::{enu_from_ned_rotation, world_from_camera};
use sagscope_protocol::geodesy::{Geodetic, LocalFrame};
use sagscope_protocol::quantize::PoseAccuracy;

/// Gates and fixed transforms of the pose interpolation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseConfig {
    /// Camera clock minus autopilot clock, µs.
    pub camera_time_offset_us: i64,
    /// `gimbal_optical_from_camera`: the small fixed mounting rotation (see `frames`).
    pub boresight: UnitQuaternion<f64>,
    /// Camera centre relative to the autopilot's position reference, body FRD, metres.
    pub lever_arm_body_m: Vector3<f64>,
    /// The two samples bracketing a capture time may be at most this far apart, µs.
    pub max_bracket_span_us: u64,
    /// The GNSS fix used must be at most this old (or this far after) at the capture time, µs.
    pub max_fix_age_us: u64,
    /// Lowest MAVLink `GPS_FIX_TYPE` accepted (3 = 3D, 5 = RTK float, 6 = RTK fixed).
    pub min_fix_type: u8,
    /// Ellipsoid minus mean sea level, metres, when GPS_RAW_INT carries no ellipsoidal height.
    pub geoid_undulation_m: f64,
    /// Camera attitude 1σ reported with each pose, degrees.
    pub attitude_sigma_deg: f64,
    /// `body_from_gimbal` for a fixed mount, used when no gimbal telemetry arrives; `None`
    /// requires GIMBAL_DEVICE_ATTITUDE_STATUS.
    pub fixed_body_from_gimbal: Option<UnitQuaternion<f64>>,
}

impl Default for PoseConfig {
    fn default() -> Self {
        Self {
            camera_time_offset_us: 0,
            boresight: UnitQuaternion::identity(),
            lever_arm_body_m: Vector3::zeros(),
            max_bracket_span_us: 250_000,
            max_fix_age_us: 1_500_000,
            min_fix_type: 3,
            geoid_undulation_m: 0.0,
            attitude_sigma_deg: 0.1,
            fixed_body_from_gimbal: None,
        }
    }
}

/// A camera pose at a capture time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    /// Capture time on the autopilot clock, µs.
    pub time_us: u64,
    /// Camera centre in the session ENU frame, metres.
    pub camera_centre_enu_m: Vector3<f64>,
    /// `world_from_camera` (world = ENU, camera = optical).
    pub world_from_camera: UnitQuaternion<f64>,
    /// Accuracy reported with the pose.
    pub accuracy: PoseAccuracy,
}

/// Telemetry streams, for reasons.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stream {
    /// GLOBAL_POSITION_INT.
    Position,
    /// ATTITUDE_QUATERNION.
    Attitude,
    /// GIMBAL_DEVICE_ATTITUDE_STATUS.
    Gimbal,
    /// GPS_RAW_INT.
    Fix,
}

/// Why no pose can be given for a capture time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum PoseUnavailable {
    /// Telemetry does not reach the capture time yet; waiting may help.
    #[error("{stream:?} telemetry does not reach the capture time yet")]
    Pending {
        /// The stream that lags.
        stream: Stream,
    },
    /// No sample of a stream before the capture time (telemetry started later, or was cleared).
    #[error("no {stream:?} telemetry before the capture time")]
    NoSamples {
        /// The stream.
        stream: Stream,
    },
    /// The samples around the capture time are too far apart (telemetry gap).
    #[error("{stream:?} telemetry gap of {span_us} µs around the capture time")]
    Gap {
        /// The stream.
        stream: Stream,
        /// Time between the bracketing samples, µs.
        span_us: u64,
    },
    /// The GNSS fix is too poor.
    #[error("GNSS fix type {fix_type} is below the minimum")]
    PoorFix {
        /// MAVLink GPS_FIX_TYPE.
        fix_type: u8,
    },
    /// The newest fix is too old.
    #[error("GNSS fix is {age_us} µs old")]
    StaleFix {
        /// Age, µs.
        age_us: u64,
    },
    /// The capture time moved onto the autopilot clock is negative.
    #[error("capture time precedes autopilot boot after the clock offset")]
    BeforeBoot,
}

/// The autopilot-clock time of a camera-clock capture time.
pub fn autopilot_time_us(capture_time_us: u64, config: &PoseConfig) -> Option<u64> {
    let t = i128::from(capture_time_us) - i128::from(config.camera_time_offset_us);
    u64::try_from(t).ok()
}

/// Ellipsoidal height of a position sample, using the fix's undulation or the configured one.
fn ellipsoidal(p: &PositionSample, fix: Option<&FixSample>, config: &PoseConfig) -> Geodetic {
    let undulation = fix
        .and_then(|f| f.undulation_m)
        .unwrap_or(config.geoid_undulation_m);
    Geodetic {
        lat_deg: p.lat_deg,
        lon_deg: p.lon_deg,
        h_m: p.alt_msl_m + undulation,
    }
}

fn bracket<T: Copy + Timed>(
    ring: &Ring<T>,
    t_us: u64,
    stream: Stream,
    max_span_us: u64,
) -> Result<(T, T, f64), PoseUnavailable> {
    match ring.bracket(t_us) {
        (Some(a), Some(b)) => {
            let span_us = b.time_us() - a.time_us();
            if span_us > max_span_us {
                return Err(PoseUnavailable::Gap { stream, span_us });
            }
            let f = if span_us == 0 {
                0.0
            } else {
                (t_us - a.time_us()) as f64 / span_us as f64
            };
            Ok((*a, *b, f))
        }
        (Some(_), None) => Err(PoseUnavailable::Pending { stream }),
        (None, _) => Err(PoseUnavailable::NoSamples { stream }),
    }
}

fn slerp(a: &UnitQuaternion<f64>, b: &UnitQuaternion<f64>, f: f64) -> UnitQuaternion<f64> {
    a.try_slerp(b, f, 1e-12)
        .unwrap_or(if f < 0.5 { *a } else { *b })
}

/// The fix that applies at `t_us`: the newest at or before it, else the first after it.
fn fix_at(
    buffer: &TelemetryBuffer,
    t_us: u64,
    config: &PoseConfig,
) -> Result<FixSample, PoseUnavailable> {
    let fix = match buffer.fixes.bracket(t_us) {
        (Some(a), _) => *a,
        (None, Some(b)) => *b,
        (None, None) => {
            return Err(PoseUnavailable::NoSamples {
                stream: Stream::Fix,
            });
        }
    };
    let age_us = fix.time_us.abs_diff(t_us);
    if age_us > config.max_fix_age_us {
        return Err(PoseUnavailable::StaleFix { age_us });
    }
    if fix.fix_type < config.min_fix_type {
        return Err(PoseUnavailable::PoorFix {
            fix_type: fix.fix_type,
        });
    }
    Ok(fix)
}

/// Default 1σ position accuracy for a fix type when the receiver reports none, metres
/// (horizontal, vertical).
pub fn default_sigma_m(fix_type: u8) -> (f64, f64) {
    match fix_type {
        6 => (0.02, 0.03),
        5 => (0.4, 0.6),
        4 => (1.0, 1.5),
        _ => (2.5, 5.0),
    }
}

/// The vehicle's ellipsoidal position at `t_us` (for choosing the session origin).
pub fn vehicle_geodetic_at(
    buffer: &TelemetryBuffer,
    t_us: u64,
    config: &PoseConfig,
) -> Result<Geodetic, PoseUnavailable> {
    let fix = fix_at(buffer, t_us, config)?;
    let (a, b, f) = bracket(
        &buffer.positions,
        t_us,
        Stream::Position,
        config.max_bracket_span_us,
    )?;
    let (ga, gb) = (
        ellipsoidal(&a, Some(&fix), config),
        ellipsoidal(&b, Some(&fix), config),
    );
    Ok(Geodetic {
        lat_deg: ga.lat_deg + f * (gb.lat_deg - ga.lat_deg),
        lon_deg: ga.lon_deg + f * (gb.lon_deg - ga.lon_deg),
        h_m: ga.h_m + f * (gb.h_m - ga.h_m),
    })
}

/// The camera pose at a camera-clock capture time.
pub fn camera_pose_at(
    buffer: &TelemetryBuffer,
    capture_time_us: u64,
    frame: &LocalFrame,
    config: &PoseConfig,
) -> Result<CameraPose, PoseUnavailable> {
    let t_us = autopilot_time_us(capture_time_us, config).ok_or(PoseUnavailable::BeforeBoot)?;
    let span = config.max_bracket_span_us;
    // Order matters for Pending: report the first stream that does not reach t yet.
    let (pa, pb, pf) = bracket(&buffer.positions, t_us, Stream::Position, span)?;
    let (aa, ab, af) = bracket(&buffer.attitudes, t_us, Stream::Attitude, span)?;
    let ned_from_body = slerp(&aa.ned_from_body, &ab.ned_from_body, af);
    let body_from_gimbal = if buffer.gimbals.is_empty() && config.fixed_body_from_gimbal.is_some() {
        config
            .fixed_body_from_gimbal
            .unwrap_or_else(UnitQuaternion::identity)
    } else {
        let (ga, gb, gf) = bracket(&buffer.gimbals, t_us, Stream::Gimbal, span)?;
        let q = slerp(&ga.q, &gb.q, gf);
        match (ga.frame, gb.frame) {
            (GimbalFrame::Vehicle, GimbalFrame::Vehicle) => q,
            (GimbalFrame::Earth, GimbalFrame::Earth) => ned_from_body.inverse() * q,
            // The gimbal changed its reporting frame between the two samples: use the nearer.
            _ => {
                let near = if gf < 0.5 { ga } else { gb };
                match near.frame {
                    GimbalFrame::Vehicle => near.q,
                    GimbalFrame::Earth => ned_from_body.inverse() * near.q,
                }
            }
        }
    };
    let fix = fix_at(buffer, t_us, config)?;
    let ea = frame.to_enu(&ellipsoidal(&pa, Some(&fix), config));
    let eb = frame.to_enu(&ellipsoidal(&pb, Some(&fix), config));
    let vehicle_enu_m = ea + (eb - ea) * pf;
    let enu_from_body = enu_from_ned_rotation() * ned_from_body;
    let camera_centre_enu_m = vehicle_enu_m + enu_from_body * config.lever_arm_body_m;
    let world_from_camera = world_from_camera(&ned_from_body, &body_from_gimbal, &config.boresight);
    let (h_default, v_default) = default_sigma_m(fix.fix_type);
    Ok(CameraPose {
        time_us: t_us,
        camera_centre_enu_m,
        world_from_camera,
        accuracy: PoseAccuracy {
            horizontal_sigma_m: fix.h_acc_m.unwrap_or(h_default),
            vertical_sigma_m: fix.v_acc_m.unwrap_or(v_default),
            attitude_sigma_deg: config.attitude_sigma_deg,
            gnss_fix_type: fix.fix_type,
        },
    })
}
