//! Checked telemetry samples decoded from the autopilot's MAVLink messages.
//!
//! Every field that comes from the autopilot is checked here (finite, in range, unit
//! quaternion) before it can reach the pose interpolation: a message with a NaN or a sentinel
//! value is rejected with a [`SampleError`] and counted, never interpolated.

use mavlink::dialects::common::{GimbalDeviceFlags, GpsFixType, MavMessage};
use nalgebra::UnitQuaternion;
use sagscope_protocol::frames::quat_from_mavlink;

/// A vehicle position (GLOBAL_POSITION_INT): WGS84 latitude/longitude and height above mean
/// sea level as the autopilot reports it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PositionSample {
    /// Autopilot boot time, µs.
    pub time_us: u64,
    /// Latitude, degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// Altitude above mean sea level, metres (GLOBAL_POSITION_INT.alt).
    pub alt_msl_m: f64,
}

/// Vehicle attitude (ATTITUDE_QUATERNION): body FRD with respect to local NED.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AttitudeSample {
    /// Autopilot boot time, µs.
    pub time_us: u64,
    /// `ned_from_body`.
    pub ned_from_body: UnitQuaternion<f64>,
}

/// Which frame a gimbal quaternion is given in (GIMBAL_DEVICE_ATTITUDE_STATUS flags).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GimbalFrame {
    /// Relative to the vehicle body (`body_from_gimbal`; flag YAW_IN_VEHICLE_FRAME, the
    /// contract's convention, also assumed when neither yaw flag is set).
    Vehicle,
    /// Relative to local NED (`ned_from_gimbal`; flag YAW_IN_EARTH_FRAME).
    Earth,
}

/// Gimbal attitude (GIMBAL_DEVICE_ATTITUDE_STATUS).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GimbalSample {
    /// Autopilot boot time, µs.
    pub time_us: u64,
    /// The gimbal attitude in `frame`.
    pub q: UnitQuaternion<f64>,
    /// Frame of `q`.
    pub frame: GimbalFrame,
}

/// GNSS solution quality (GPS_RAW_INT), stamped with the telemetry clock at arrival.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FixSample {
    /// Autopilot boot time of the newest boot-time-stamped message before it, µs.
    pub time_us: u64,
    /// MAVLink `GPS_FIX_TYPE` (6 RTK fixed, 5 RTK float, 3 3D, …).
    pub fix_type: u8,
    /// Horizontal accuracy 1σ, metres (`None` when the receiver does not say).
    pub h_acc_m: Option<f64>,
    /// Vertical accuracy 1σ, metres.
    pub v_acc_m: Option<f64>,
    /// Ellipsoid minus mean sea level at the fix, metres (from `alt_ellipsoid − alt`), when the
    /// receiver reports the ellipsoidal height.
    pub undulation_m: Option<f64>,
}

/// The autopilot clock (SYSTEM_TIME).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ClockSample {
    /// Autopilot boot time, µs.
    pub time_us: u64,
    /// UNIX time, µs (0 when the autopilot does not know it).
    pub unix_us: u64,
}

/// One checked telemetry sample.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Sample {
    /// GLOBAL_POSITION_INT.
    Position(PositionSample),
    /// ATTITUDE_QUATERNION.
    Attitude(AttitudeSample),
    /// GIMBAL_DEVICE_ATTITUDE_STATUS.
    Gimbal(GimbalSample),
    /// GPS_RAW_INT (time filled in by the buffer).
    Fix(FixSample),
    /// SYSTEM_TIME.
    Clock(ClockSample),
}

/// Why a telemetry message was not turned into a sample.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum SampleError {
    /// A message type the pipeline does not use (not an error, just not a sample).
    #[error("message {name} is not used")]
    Unused {
        /// MAVLink message name.
        name: &'static str,
    },
    /// A field is NaN, infinite, a sentinel or out of range.
    #[error("{message}.{field} is invalid")]
    InvalidField {
        /// MAVLink message name.
        message: &'static str,
        /// Field name.
        field: &'static str,
    },
}

fn invalid(message: &'static str, field: &'static str) -> SampleError {
    SampleError::InvalidField { message, field }
}

/// Decode one MAVLink message into a checked sample.
pub fn decode(msg: &MavMessage) -> Result<Sample, SampleError> {
    match msg {
        MavMessage::GLOBAL_POSITION_INT(m) => {
            let lat_deg = f64::from(m.lat) * 1e-7;
            let lon_deg = f64::from(m.lon) * 1e-7;
            if !(-90.0..=90.0).contains(&lat_deg) || m.lat == i32::MAX {
                return Err(invalid("GLOBAL_POSITION_INT", "lat"));
            }
            if !(-180.0..=180.0).contains(&lon_deg) || m.lon == i32::MAX {
                return Err(invalid("GLOBAL_POSITION_INT", "lon"));
            }
            if m.lat == 0 && m.lon == 0 {
                // The "unknown position" convention of many autopilots.
                return Err(invalid("GLOBAL_POSITION_INT", "lat/lon"));
            }
            Ok(Sample::Position(PositionSample {
                time_us: u64::from(m.time_boot_ms) * 1000,
                lat_deg,
                lon_deg,
                alt_msl_m: f64::from(m.alt) * 1e-3,
            }))
        }
        MavMessage::ATTITUDE_QUATERNION(m) => {
            let q = quat_from_mavlink([m.q1, m.q2, m.q3, m.q4])
                .ok_or_else(|| invalid("ATTITUDE_QUATERNION", "q"))?;
            Ok(Sample::Attitude(AttitudeSample {
                time_us: u64::from(m.time_boot_ms) * 1000,
                ned_from_body: q,
            }))
        }
        MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(m) => {
            let q = quat_from_mavlink(m.q)
                .ok_or_else(|| invalid("GIMBAL_DEVICE_ATTITUDE_STATUS", "q"))?;
            let earth = m
                .flags
                .contains(GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_EARTH_FRAME)
                && !m
                    .flags
                    .contains(GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME);
            Ok(Sample::Gimbal(GimbalSample {
                time_us: u64::from(m.time_boot_ms) * 1000,
                q,
                frame: if earth {
                    GimbalFrame::Earth
                } else {
                    GimbalFrame::Vehicle
                },
            }))
        }
        MavMessage::GPS_RAW_INT(m) => {
            let fix_type = fix_type_number(m.fix_type);
            let acc = |mm: u32| (mm != 0 && mm != u32::MAX).then(|| f64::from(mm) * 1e-3);
            let undulation_m = (m.alt_ellipsoid != 0 && m.alt != i32::MAX && fix_type >= 3)
                .then(|| f64::from(m.alt_ellipsoid - m.alt) * 1e-3)
                .filter(|u| u.abs() < 200.0);
            Ok(Sample::Fix(FixSample {
                time_us: 0,
                fix_type,
                h_acc_m: acc(m.h_acc),
                v_acc_m: acc(m.v_acc),
                undulation_m,
            }))
        }
        MavMessage::SYSTEM_TIME(m) => Ok(Sample::Clock(ClockSample {
            time_us: u64::from(m.time_boot_ms) * 1000,
            unix_us: m.time_unix_usec,
        })),
        other => Err(SampleError::Unused {
            name: mavlink::Message::message_name(other),
        }),
    }
}

/// MAVLink `GPS_FIX_TYPE` as its number.
pub fn fix_type_number(fix: GpsFixType) -> u8 {
    fix as u8
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{
        ATTITUDE_QUATERNION_DATA, GLOBAL_POSITION_INT_DATA, GPS_RAW_INT_DATA,
    };

    #[test]
    fn nan_quaternion_is_rejected() {
        let m = MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
            time_boot_ms: 10,
            q1: f32::NAN,
            q2: 0.0,
            q3: 0.0,
            q4: 0.0,
            ..Default::default()
        });
        assert_eq!(
            decode(&m),
            Err(SampleError::InvalidField {
                message: "ATTITUDE_QUATERNION",
                field: "q"
            })
        );
    }

    #[test]
    fn unknown_position_is_rejected_and_good_one_scaled() {
        let m = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA::default());
        assert!(decode(&m).is_err());
        let m = MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
            time_boot_ms: 1500,
            lat: 301234567,
            lon: 1141234567,
            alt: 45_250,
            ..Default::default()
        });
        let Ok(Sample::Position(p)) = decode(&m) else {
            panic!("expected a position")
        };
        assert_eq!(p.time_us, 1_500_000);
        assert!((p.lat_deg - 30.1234567).abs() < 1e-12);
        assert!((p.alt_msl_m - 45.25).abs() < 1e-12);
    }

    #[test]
    fn gps_accuracy_and_undulation() {
        let m = MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
            fix_type: GpsFixType::GPS_FIX_TYPE_RTK_FIXED,
            alt: 40_000,
            alt_ellipsoid: 50_500,
            h_acc: 12,
            v_acc: 0,
            ..Default::default()
        });
        let Ok(Sample::Fix(f)) = decode(&m) else {
            panic!("expected a fix")
        };
        assert_eq!(f.fix_type, 6);
        assert_eq!(f.h_acc_m, Some(0.012));
        assert_eq!(f.v_acc_m, None);
        assert!((f.undulation_m.unwrap() - 10.5).abs() < 1e-12);
    }
}
