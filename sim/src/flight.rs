//! The flight along the line (and, with `return_pass`, back on the other side): a horizontal path offset from
//! the line axis, corners rounded at angle towers, altitude following the chord through the attachment
//! points, constant ground speed; vehicle attitude (FRD w.r.t. NED, nose along the path, slight nose-down
//! pitch), a stabilised gimbal and the camera pose.

use nalgebra::{UnitQuaternion, Vector2, Vector3};
use sagscope_protocol::frames;

use crate::render::CameraPose;
use crate::scenario::FlightSpec;
use crate::world::World;

/// True state of the vehicle at one instant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleState {
    /// Seconds since the survey start.
    pub t_s: f64,
    /// Position of the camera / vehicle, ENU metres.
    pub position_enu: Vector3<f64>,
    /// Velocity, ENU m/s.
    pub velocity_enu: Vector3<f64>,
    /// Vehicle attitude, body FRD w.r.t. local NED (what ATTITUDE_QUATERNION reports).
    pub ned_from_body: UnitQuaternion<f64>,
    /// Gimbal attitude relative to the body (what GIMBAL_DEVICE_ATTITUDE_STATUS reports, vehicle frame).
    pub body_from_gimbal: UnitQuaternion<f64>,
    /// Heading, radians clockwise from north.
    pub heading_rad: f64,
}

impl VehicleState {
    /// The camera pose with the given boresight rotation.
    pub fn camera_pose(&self, boresight: &UnitQuaternion<f64>) -> CameraPose {
        CameraPose {
            centre_enu: self.position_enu,
            world_from_camera: frames::world_from_camera(
                &self.ned_from_body,
                &self.body_from_gimbal,
                boresight,
            ),
        }
    }
}

/// The planned trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Path vertices: horizontal position and altitude (ENU z).
    vertices: Vec<(Vector2<f64>, f64)>,
    /// Cumulative horizontal distance at each vertex.
    stations: Vec<f64>,
    spec: FlightSpec,
}

fn heading_of(d: Vector2<f64>) -> f64 {
    d.x.atan2(d.y)
}

impl Trajectory {
    /// The trajectory of a flight over a world.
    pub fn new(world: &World, spec: &FlightSpec) -> Self {
        let mut vertices = Self::leg(world, spec, spec.lateral_offset_m);
        if spec.return_pass {
            // Back along the line at the return offset: the sidestep beyond the lead-out is the turn-around.
            let mut back = Self::leg(world, spec, spec.return_offset_m());
            back.reverse();
            vertices.extend(back);
        }
        let mut stations = vec![0.0];
        for w in vertices.windows(2) {
            let s = stations[stations.len() - 1] + (w[1].0 - w[0].0).norm();
            stations.push(s);
        }
        Self {
            vertices,
            stations,
            spec: *spec,
        }
    }

    /// One pass over the towers, first to last, `offset_m` to the right of the line axis at the height of
    /// the flight, with the lead-in and lead-out along the first and last spans.
    fn leg(world: &World, spec: &FlightSpec, offset_m: f64) -> Vec<(Vector2<f64>, f64)> {
        let n = world.towers.len();
        let mut vertices = Vec::with_capacity(n + 2);
        for t in &world.towers {
            let p = t.base_enu + t.crossarm_right * offset_m;
            let attach = t
                .attach_heights_m
                .iter()
                .map(|(_, h)| *h)
                .fold(0.0, f64::max);
            let z = t.base_enu.z + attach + spec.height_above_attach_m;
            vertices.push((Vector2::new(p.x, p.y), z));
        }
        if n >= 2 && spec.lead_in_m > 0.0 {
            let d0 = (vertices[1].0 - vertices[0].0).normalize();
            let first = (vertices[0].0 - d0 * spec.lead_in_m, vertices[0].1);
            let d1 = (vertices[n - 1].0 - vertices[n - 2].0).normalize();
            let last = (vertices[n - 1].0 + d1 * spec.lead_in_m, vertices[n - 1].1);
            vertices.insert(0, first);
            vertices.push(last);
        }
        vertices
    }

    /// Horizontal path length, metres.
    pub fn length_m(&self) -> f64 {
        self.stations.last().copied().unwrap_or(0.0)
    }

    /// Duration of the flight, seconds.
    pub fn duration_s(&self) -> f64 {
        self.length_m() / self.spec.speed_m_s
    }

    /// Number of camera frames over the flight.
    pub fn frame_count(&self) -> usize {
        (self.duration_s() * self.spec.frame_rate_hz).floor() as usize + 1
    }

    /// Piecewise-linear point at station `s` (before corner rounding).
    fn raw(&self, s: f64) -> (Vector2<f64>, f64) {
        let s = s.clamp(0.0, self.length_m());
        let k = self
            .stations
            .partition_point(|x| *x <= s)
            .clamp(1, self.stations.len() - 1)
            - 1;
        let (a, b) = (self.vertices[k], self.vertices[k + 1]);
        let len = (self.stations[k + 1] - self.stations[k]).max(1e-9);
        let t = ((s - self.stations[k]) / len).clamp(0.0, 1.0);
        (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t)
    }

    /// Point at station `s` with corners rounded by quadratic Béziers over ±w around each interior vertex,
    /// w = turn radius · tan(deflection / 2).
    fn point(&self, s: f64) -> (Vector2<f64>, f64) {
        for k in 1..self.vertices.len().saturating_sub(1) {
            let d_in = (self.vertices[k].0 - self.vertices[k - 1].0).normalize();
            let d_out = (self.vertices[k + 1].0 - self.vertices[k].0).normalize();
            let defl = d_in.angle(&d_out);
            let w = (self.spec.turn_radius_m * (defl / 2.0).tan()).min(
                0.45 * (self.stations[k] - self.stations[k - 1])
                    .min(self.stations[k + 1] - self.stations[k]),
            );
            let sv = self.stations[k];
            if defl > 1e-6 && (s - sv).abs() < w {
                let (p0, z0) = self.raw(sv - w);
                let (p2, z2) = self.raw(sv + w);
                let p1 = self.vertices[k].0;
                let u = (s - (sv - w)) / (2.0 * w);
                let p = p0 * (1.0 - u).powi(2) + p1 * (2.0 * u * (1.0 - u)) + p2 * u.powi(2);
                return (p, z0 + (z2 - z0) * u);
            }
        }
        self.raw(s)
    }

    /// The true vehicle state at `t_s` seconds after the survey start.
    pub fn state(&self, t_s: f64) -> VehicleState {
        let v = self.spec.speed_m_s;
        let s = t_s * v;
        let (p, z) = self.point(s);
        let h = 0.05;
        let (pa, za) = self.point(s - h);
        let (pb, zb) = self.point(s + h);
        let dir = (pb - pa)
            .try_normalize(1e-12)
            .unwrap_or(Vector2::new(0.0, 1.0));
        let moving = s > 0.0 && s < self.length_m();
        let dzds = (zb - za) / (pb - pa).norm().max(1e-9);
        let velocity_enu = if moving {
            Vector3::new(dir.x * v, dir.y * v, dzds * v)
        } else {
            Vector3::zeros()
        };
        let heading_rad = heading_of(dir);
        // Slight nose-down pitch in forward flight; roll into the turn from the path curvature.
        let (pc, _) = self.point(s + 1.0);
        let (pm, _) = self.point(s - 1.0);
        let d_ahead = (pc - p).try_normalize(1e-12).unwrap_or(dir);
        let d_behind = (p - pm).try_normalize(1e-12).unwrap_or(dir);
        let turn_rate = -(d_behind.x * d_ahead.y - d_behind.y * d_ahead.x)
            .clamp(-1.0, 1.0)
            .asin()
            * v
            / 2.0; // rad/s, + right
        let roll = (v * turn_rate / 9.81).atan();
        let pitch = if moving { -0.035 } else { 0.0 };
        let ned_from_body = frames::from_roll_pitch_yaw(roll, pitch, heading_rad);
        // Stabilised gimbal: absolute pitch and yaw offset held; reported relative to the body.
        let ned_from_gimbal = frames::from_roll_pitch_yaw(
            0.0,
            self.spec.gimbal_pitch_deg.to_radians(),
            heading_rad + self.spec.gimbal_yaw_deg.to_radians(),
        );
        let body_from_gimbal = ned_from_body.inverse() * ned_from_gimbal;
        VehicleState {
            t_s,
            position_enu: Vector3::new(p.x, p.y, z),
            velocity_enu,
            ned_from_body,
            body_from_gimbal,
            heading_rad,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;

    fn world(name: &str) -> (Scenario, World) {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join(format!("../scenarios/{name}.toml"));
        let s = Scenario::load(&p).unwrap();
        let w = World::build(&s).unwrap();
        (s, w)
    }

    #[test]
    fn paper_flight_is_45_m_above_ground_at_towers_and_follows_the_line() {
        let (mut s, w) = world("paper");
        s.flight.return_pass = false;
        let tr = Trajectory::new(&w, &s.flight);
        // About 400 keyframes at a 10 m baseline, one way.
        let keyframes = tr.length_m() / 10.0;
        assert!((380.0..420.0).contains(&keyframes), "{keyframes}");
        for t in &w.towers {
            let p = t.base_enu + t.crossarm_right * s.flight.lateral_offset_m;
            // Find the closest trajectory sample.
            let best = (0..(tr.duration_s() as usize * 4))
                .map(|k| tr.state(k as f64 * 0.25))
                .min_by(|a, b| {
                    let da = (a.position_enu.xy() - p.xy()).norm();
                    let db = (b.position_enu.xy() - p.xy()).norm();
                    da.total_cmp(&db)
                })
                .unwrap();
            let above_ground = best.position_enu.z - t.base_enu.z;
            assert!((above_ground - 45.0).abs() < 0.5, "{above_ground}");
            assert!(best.position_enu.z - (t.base_enu.z + t.top_h_m) > 9.5);
        }
    }

    #[test]
    fn camera_looks_forward_and_down_and_speed_is_constant() {
        let (s, w) = world("paper");
        let tr = Trajectory::new(&w, &s.flight);
        let st = tr.state(100.0);
        assert!((st.velocity_enu.xy().norm() - s.flight.speed_m_s).abs() < 1e-6);
        let pose = st.camera_pose(&UnitQuaternion::identity());
        let axis = pose.world_from_camera * Vector3::z();
        let fwd = Vector3::new(st.heading_rad.sin(), st.heading_rad.cos(), 0.0);
        let pitch = axis.z.asin().to_degrees();
        assert!((pitch - s.flight.gimbal_pitch_deg).abs() < 1e-6, "{pitch}");
        assert!(axis.dot(&fwd) > 0.8);
        let moved = tr.state(101.0).position_enu - st.position_enu;
        assert!((moved.xy().norm() - 5.0).abs() < 0.01);
    }

    #[test]
    fn return_pass_flies_the_line_back_on_the_mirrored_offset() {
        let (mut s, w) = world("paper");
        s.flight.return_pass = false;
        let one_way = Trajectory::new(&w, &s.flight);
        s.flight.return_pass = true;
        s.validate().unwrap();
        let tr = Trajectory::new(&w, &s.flight);
        let sidestep = 2.0 * s.flight.lateral_offset_m.abs();
        // The two legs differ a little in length: each angle tower's turn has an inside and an outside.
        let other_side = FlightSpec {
            lateral_offset_m: s.flight.return_offset_m(),
            return_pass: false,
            ..s.flight
        };
        let back_length = Trajectory::new(&w, &other_side).length_m();
        assert!((tr.length_m() - (one_way.length_m() + back_length + sidestep)).abs() < 1e-6);
        // Halfway back along the middle span: heading reversed, on the other side of the axis, same height.
        let (ta, tb) = (&w.towers[5], &w.towers[6]);
        let mid = (ta.base_enu + tb.base_enu) / 2.0;
        let along = (tb.base_enu - ta.base_enu).xy().normalize();
        let right = Vector2::new(along.y, -along.x);
        let samples: Vec<VehicleState> = (0..(tr.duration_s() as usize * 2))
            .map(|k| tr.state(k as f64 * 0.5))
            .collect();
        let near_mid = |st: &&VehicleState| (st.position_enu.xy() - mid.xy()).norm() < 5.0;
        let outbound = samples.iter().find(near_mid).unwrap();
        let back = samples.iter().rev().find(near_mid).unwrap();
        assert!(back.t_s > tr.duration_s() / 2.0);
        let offset = |st: &VehicleState| (st.position_enu.xy() - mid.xy()).dot(&right);
        assert!((offset(outbound) - s.flight.lateral_offset_m).abs() < 0.05);
        assert!((offset(back) + s.flight.lateral_offset_m).abs() < 0.05);
        assert!((back.position_enu.z - outbound.position_enu.z).abs() < 0.5);
        assert!(back.velocity_enu.xy().normalize().dot(&along) < -0.999);
        let axis = back
            .camera_pose(&UnitQuaternion::identity())
            .world_from_camera
            * Vector3::z();
        assert!(
            axis.xy().normalize().dot(&along) < -0.99,
            "the camera looks back along the line"
        );
        // It lands where it took off (on the return offset), with a finite state throughout the turn-around.
        let end = tr.state(tr.duration_s());
        let start = tr.state(0.0);
        assert!((end.position_enu.xy() - start.position_enu.xy()).norm() < sidestep + 1e-6);
        assert!(
            samples
                .iter()
                .all(|st| st.position_enu.iter().all(|v| v.is_finite())
                    && st.ned_from_body.coords.iter().all(|v| v.is_finite()))
        );
        // Offsets too close for the sidestep turn-around are refused.
        s.flight.return_lateral_offset_m = Some(s.flight.lateral_offset_m + 0.5);
        let err = s.validate().unwrap_err().to_string();
        assert!(err.contains("return_lateral_offset_m"), "{err}");
    }
}
