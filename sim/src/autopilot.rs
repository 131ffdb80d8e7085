//! Autopilot emulator: MAVLink 2 (common dialect) telemetry of the simulated flight, driven in simulated time.
//!
//! Streams (system 1; autopilot component 1, gimbal device component 154):
//! HEARTBEAT 1 Hz, SYSTEM_TIME 1 Hz, ATTITUDE_QUATERNION 50 Hz (body FRD w.r.t. NED), GLOBAL_POSITION_INT
//! 10 Hz (degE7, alt mm above MSL = ellipsoidal − geoid undulation, relative_alt mm above the start point,
//! velocities cm/s NED, heading cdeg), GPS_RAW_INT 5 Hz (fix type incl. RTK float/fixed, alt MSL and
//! alt_ellipsoid mm, h_acc/v_acc mm), GIMBAL_DEVICE_ATTITUDE_STATUS 20 Hz (q relative to the vehicle body,
//! flag YAW_IN_VEHICLE_FRAME). Times are autopilot boot time.
//!
//! [`Autopilot::emit_until`] produces every message due up to a boot time, so a runner can pace the telemetry
//! ahead of rendered frames in simulated time.

use mavlink::dialects::common::{
    ATTITUDE_QUATERNION_DATA, GIMBAL_DEVICE_ATTITUDE_STATUS_DATA, GLOBAL_POSITION_INT_DATA,
    GPS_RAW_INT_DATA, GimbalDeviceErrorFlags, GimbalDeviceFlags, GpsFixType, HEARTBEAT_DATA,
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, SYSTEM_TIME_DATA,
};
use mavlink::{MavHeader, MavlinkVersion};
use nalgebra::Vector3;
use sagscope_protocol::frames;
use sagscope_protocol::geodesy::LocalFrame;

use crate::flight::Trajectory;
use crate::sensors::{FixType, SensorModel};

/// MAVLink system id of the emulated vehicle.
pub const SYSTEM_ID: u8 = 1;
/// Component id of the autopilot.
pub const AUTOPILOT_COMPONENT: u8 = 1;
/// Component id of the gimbal device (MAV_COMP_ID_GIMBAL).
pub const GIMBAL_COMPONENT: u8 = 154;
/// UNIX time (µs) of boot time zero, for SYSTEM_TIME.
pub const UNIX_AT_BOOT_US: u64 = 1_765_584_000_000_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Stream {
    Heartbeat,
    SystemTime,
    Attitude,
    GlobalPosition,
    GpsRaw,
    Gimbal,
}

const STREAMS: [(Stream, u64, u64); 6] = [
    // (stream, period µs, phase µs)
    (Stream::Heartbeat, 1_000_000, 0),
    (Stream::SystemTime, 1_000_000, 500),
    (Stream::Attitude, 20_000, 1_000),
    (Stream::GlobalPosition, 100_000, 2_000),
    (Stream::GpsRaw, 200_000, 3_000),
    (Stream::Gimbal, 50_000, 4_000),
];

/// One emitted message.
#[derive(Debug, Clone, PartialEq)]
pub struct Emitted {
    /// Boot time of the message, µs.
    pub time_us: u64,
    /// Header (system, component, sequence).
    pub header: MavHeader,
    /// The message.
    pub message: MavMessage,
}

impl Emitted {
    /// The MAVLink 2 frame bytes (unsigned).
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut buf = Vec::with_capacity(64);
        // Writing into a Vec cannot fail.
        let _ = mavlink::write_v2_msg(&mut buf, self.header, &self.message);
        buf
    }
}

/// The emulated autopilot.
#[derive(Debug, Clone)]
pub struct Autopilot {
    trajectory: Trajectory,
    sensors: SensorModel,
    frame: LocalFrame,
    start_time_us: u64,
    next_us: [u64; 6],
    seq: [u8; 2],
    home_h_m: f64,
}

fn deg_e7(v: f64) -> i32 {
    (v * 1e7)
        .round()
        .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
}

fn mm(v: f64) -> i32 {
    (v * 1e3)
        .round()
        .clamp(f64::from(i32::MIN), f64::from(i32::MAX)) as i32
}

fn cm_s(v: f64) -> i16 {
    (v * 100.0).round().clamp(-32768.0, 32767.0) as i16
}

fn cdeg(heading_rad: f64) -> u16 {
    (heading_rad.to_degrees().rem_euclid(360.0) * 100.0)
        .round()
        .min(35999.0) as u16
}

impl Autopilot {
    /// An autopilot flying `trajectory` with `sensors`, reporting geodetic positions through `frame`; boot
    /// time `start_time_us` is the survey start.
    pub fn new(
        trajectory: Trajectory,
        sensors: SensorModel,
        frame: LocalFrame,
        start_time_us: u64,
    ) -> Self {
        let home = trajectory.state(0.0).position_enu;
        let home_h_m = frame.to_geodetic(&home).h_m;
        Self {
            trajectory,
            sensors,
            frame,
            start_time_us,
            next_us: STREAMS.map(|(_, _, phase)| start_time_us + phase),
            seq: [0; 2],
            home_h_m,
        }
    }

    /// The trajectory flown.
    pub fn trajectory(&self) -> &Trajectory {
        &self.trajectory
    }

    /// The local frame positions are reported through.
    pub fn frame(&self) -> &LocalFrame {
        &self.frame
    }

    /// The sensor model.
    pub fn sensors(&self) -> &SensorModel {
        &self.sensors
    }

    /// Seconds since the survey start of a boot time.
    pub fn survey_time_s(&self, time_us: u64) -> f64 {
        time_us.saturating_sub(self.start_time_us) as f64 / 1e6
    }

    /// Boot time of the next message.
    pub fn next_time_us(&self) -> u64 {
        self.next_us.iter().copied().min().unwrap_or(u64::MAX)
    }

    /// Every message due at or before boot time `t_us`, in time order.
    pub fn emit_until(&mut self, t_us: u64) -> Vec<Emitted> {
        let mut out = Vec::new();
        loop {
            let (k, at) = self
                .next_us
                .iter()
                .copied()
                .enumerate()
                .min_by_key(|(_, t)| *t)
                .unwrap_or((0, u64::MAX));
            if at > t_us {
                break;
            }
            let (stream, period, _) = STREAMS[k];
            self.next_us[k] += period;
            out.push(self.message(stream, at));
        }
        out
    }

    fn header(&mut self, component: u8) -> MavHeader {
        let i = usize::from(component != AUTOPILOT_COMPONENT);
        let sequence = self.seq[i];
        self.seq[i] = sequence.wrapping_add(1);
        MavHeader {
            system_id: u32::from(SYSTEM_ID),
            component_id: component,
            sequence,
        }
    }

    fn message(&mut self, stream: Stream, time_us: u64) -> Emitted {
        let t_s = self.survey_time_s(time_us);
        let st = self.trajectory.state(t_s);
        let time_boot_ms = (time_us / 1000) as u32;
        let (component, message) = match stream {
            Stream::Heartbeat => (
                AUTOPILOT_COMPONENT,
                MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                    custom_mode: 3,
                    mavtype: MavType::MAV_TYPE_QUADROTOR,
                    autopilot: MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
                    base_mode: MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
                        | MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED
                        | MavModeFlag::MAV_MODE_FLAG_GUIDED_ENABLED
                        | MavModeFlag::MAV_MODE_FLAG_STABILIZE_ENABLED,
                    system_status: MavState::MAV_STATE_ACTIVE,
                    mavlink_version: 3,
                }),
            ),
            Stream::SystemTime => (
                AUTOPILOT_COMPONENT,
                MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA {
                    time_unix_usec: UNIX_AT_BOOT_US + time_us,
                    time_boot_ms,
                }),
            ),
            Stream::Attitude => {
                let q = self.sensors.reported_attitude(&st.ned_from_body, t_s);
                let [w, x, y, z] = frames::quat_to_mavlink(&q);
                (
                    AUTOPILOT_COMPONENT,
                    MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                        time_boot_ms,
                        q1: w,
                        q2: x,
                        q3: y,
                        q4: z,
                        rollspeed: 0.0,
                        pitchspeed: 0.0,
                        yawspeed: 0.0,
                        repr_offset_q: [0.0; 4],
                    }),
                )
            }
            Stream::GlobalPosition => {
                let p = st.position_enu + self.sensors.position_error_enu(t_s);
                let g = self.frame.to_geodetic(&p);
                let v_ned = Vector3::new(st.velocity_enu.y, st.velocity_enu.x, -st.velocity_enu.z);
                (
                    AUTOPILOT_COMPONENT,
                    MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                        time_boot_ms,
                        lat: deg_e7(g.lat_deg),
                        lon: deg_e7(g.lon_deg),
                        alt: mm(g.h_m - self.sensors.geoid_undulation_m()),
                        relative_alt: mm(g.h_m - self.home_h_m),
                        vx: cm_s(v_ned.x),
                        vy: cm_s(v_ned.y),
                        vz: cm_s(v_ned.z),
                        hdg: cdeg(st.heading_rad),
                    }),
                )
            }
            Stream::GpsRaw => {
                let p = st.position_enu + self.sensors.position_error_enu(t_s);
                let g = self.frame.to_geodetic(&p);
                let (fix, h_sigma, v_sigma) = self.sensors.fix(t_s);
                let fix_type = match fix {
                    FixType::Fix3d => GpsFixType::GPS_FIX_TYPE_3D_FIX,
                    FixType::RtkFloat => GpsFixType::GPS_FIX_TYPE_RTK_FLOAT,
                    FixType::RtkFixed => GpsFixType::GPS_FIX_TYPE_RTK_FIXED,
                };
                let speed = st.velocity_enu.xy().norm();
                (
                    AUTOPILOT_COMPONENT,
                    MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                        time_usec: time_us,
                        lat: deg_e7(g.lat_deg),
                        lon: deg_e7(g.lon_deg),
                        alt: mm(g.h_m - self.sensors.geoid_undulation_m()),
                        eph: 70,
                        epv: 110,
                        vel: (speed * 100.0).round().min(65534.0) as u16,
                        cog: cdeg(st.heading_rad),
                        fix_type,
                        satellites_visible: 24,
                        alt_ellipsoid: mm(g.h_m),
                        h_acc: (h_sigma * 1e3).round() as u32,
                        v_acc: (v_sigma * 1e3).round() as u32,
                        vel_acc: 30,
                        hdg_acc: 0,
                        yaw: 0,
                    }),
                )
            }
            Stream::Gimbal => {
                let q = self.sensors.reported_gimbal(&st.body_from_gimbal, t_s);
                (
                    GIMBAL_COMPONENT,
                    MavMessage::GIMBAL_DEVICE_ATTITUDE_STATUS(GIMBAL_DEVICE_ATTITUDE_STATUS_DATA {
                        time_boot_ms,
                        q: frames::quat_to_mavlink(&q),
                        angular_velocity_x: f32::NAN,
                        angular_velocity_y: f32::NAN,
                        angular_velocity_z: f32::NAN,
                        failure_flags: GimbalDeviceErrorFlags::empty(),
                        flags: GimbalDeviceFlags::GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME,
                        target_system: 0,
                        target_component: 0,
                        delta_yaw: f32::NAN,
                        delta_yaw_velocity: f32::NAN,
                        gimbal_device_id: 0,
                    }),
                )
            }
        };
        Emitted {
            time_us,
            header: self.header(component),
            message,
        }
    }
}

/// MAVLink protocol version used.
pub const VERSION: MavlinkVersion = MavlinkVersion::V2;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use crate::world::World;
    use mavlink::Message as _;

    fn autopilot() -> Autopilot {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/smoke.toml");
        let s = Scenario::load(&p).unwrap();
        let w = World::build(&s).unwrap();
        let tr = Trajectory::new(&w, &s.flight);
        let sensors = SensorModel::new(&s.sensors, tr.duration_s(), s.seed);
        Autopilot::new(tr, sensors, w.frame, s.flight.start_time_us)
    }

    #[test]
    fn rates_order_and_decoding() {
        let mut ap = autopilot();
        let t0 = ap.next_time_us();
        let msgs = ap.emit_until(t0 + 10_000_000 - 1);
        assert!(msgs.windows(2).all(|w| w[0].time_us <= w[1].time_us));
        let count = |name: &str| {
            msgs.iter()
                .filter(|m| m.message.message_name() == name)
                .count()
        };
        assert_eq!(count("HEARTBEAT"), 10);
        assert_eq!(count("SYSTEM_TIME"), 10);
        assert_eq!(count("ATTITUDE_QUATERNION"), 500);
        assert_eq!(count("GLOBAL_POSITION_INT"), 100);
        assert_eq!(count("GPS_RAW_INT"), 50);
        assert_eq!(count("GIMBAL_DEVICE_ATTITUDE_STATUS"), 200);
        // MAVLink 2 framing: STX 0xFD, payload length, 10-byte header, payload, CRC (pymavlink decodes these in
        // tests/python/test_autopilot_pymavlink.py).
        for m in msgs.iter().take(50) {
            let bytes = m.to_bytes();
            assert_eq!(bytes[0], 0xFD);
            assert_eq!(bytes.len(), 10 + usize::from(bytes[1]) + 2);
            let id = u32::from(bytes[7]) | u32::from(bytes[8]) << 8 | u32::from(bytes[9]) << 16;
            assert_eq!(id, m.message.message_id());
            assert_eq!(u32::from(bytes[5]), m.header.system_id);
        }
        // Paced: nothing more until later.
        assert!(ap.emit_until(t0 + 10_000_000 - 1).is_empty());
    }

    #[test]
    fn position_is_the_truth_within_rtk_noise() {
        let mut ap = autopilot();
        let msgs = ap.emit_until(ap.next_time_us() + 5_000_000);
        let frame = ap.frame;
        for m in &msgs {
            if let MavMessage::GLOBAL_POSITION_INT(d) = &m.message {
                let t = ap.survey_time_s(m.time_us);
                let truth = frame.to_geodetic(&ap.trajectory.state(t).position_enu);
                let dlat_m = (f64::from(d.lat) / 1e7 - truth.lat_deg).to_radians() * 6.37e6;
                assert!(dlat_m.abs() < 0.08, "{dlat_m}");
                assert!((f64::from(d.alt) / 1e3 - truth.h_m).abs() < 0.1);
            }
        }
    }
}
