//! Helpers behind the `sagscope-sim` subcommands (kept in the library so tests and the survey runner share them).

use std::fmt;
use std::io::Write;
use std::net::{SocketAddr, ToSocketAddrs};
use std::path::Path;

use anyhow::{Context, Result, anyhow, bail};
use sagscope_protocol::frames;

use crate::autopilot::Autopilot;
use crate::flight::Trajectory;
use crate::render::background::Cover;
use crate::render::effects::Effects;
use crate::render::{CameraPose, RenderOptions, Scene, Viewport};
use crate::scenario::Scenario;
use crate::sensors::SensorModel;
use crate::world::World;

/// Loads and validates a scenario file.
pub fn load(path: &Path) -> Result<Scenario> {
    Scenario::load(path).with_context(|| format!("loading scenario {}", path.display()))
}

/// `udpin:HOST:PORT` / `udpout:HOST:PORT` (the prefix is checked) into a socket address.
pub fn parse_endpoint(text: &str, prefix: &str) -> Result<SocketAddr> {
    let rest = text
        .strip_prefix(prefix)
        .and_then(|r| r.strip_prefix(':'))
        .ok_or_else(|| anyhow!("{text:?} should look like {prefix}:HOST:PORT"))?;
    rest.to_socket_addrs()?
        .next()
        .ok_or_else(|| anyhow!("{text:?} does not resolve"))
}

/// The autopilot of a scenario.
pub fn autopilot(s: &Scenario) -> Result<Autopilot> {
    let world = World::build(s)?;
    let tr = Trajectory::new(&world, &s.flight);
    let sensors = SensorModel::new(&s.sensors, tr.duration_s(), s.seed);
    Ok(Autopilot::new(
        tr,
        sensors,
        world.frame,
        s.flight.start_time_us,
    ))
}

/// Header of the autopilot truth CSV.
pub const TRUTH_HEADER: &str = "time_us,lat_deg,lon_deg,h_ell_m,qw,qx,qy,qz,gw,gx,gy,gz,v_north_m_s,v_east_m_s,v_down_m_s,fix_type";

/// One truth row at boot time `time_us`: true geodetic position, true `ned_from_body`, true
/// `body_from_gimbal` (MAVLink order w, x, y, z), NED velocity, fix type.
pub fn truth_row(ap: &Autopilot, time_us: u64) -> String {
    let t = ap.survey_time_s(time_us);
    let st = ap.trajectory().state(t);
    let frame = ap.frame();
    let g = frame.to_geodetic(&st.position_enu);
    let q = frames::quat_to_mavlink(&st.ned_from_body);
    let gq = frames::quat_to_mavlink(&st.body_from_gimbal);
    let v = st.velocity_enu;
    let fix = ap.sensors().fix(t).0.mavlink_value();
    format!(
        "{time_us},{:.10},{:.10},{:.4},{},{},{},{},{},{},{},{},{:.4},{:.4},{:.4},{fix}",
        g.lat_deg,
        g.lon_deg,
        g.h_m,
        q[0],
        q[1],
        q[2],
        q[3],
        gq[0],
        gq[1],
        gq[2],
        gq[3],
        v.y,
        v.x,
        -v.z
    )
}

/// What a render run did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderStats {
    /// Frames written.
    pub frames: usize,
    /// Seconds spent rendering (not encoding).
    pub render_s: f64,
    /// Seconds in total.
    pub total_s: f64,
}

impl fmt::Display for RenderStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} frames, render {:.2} frames/s, overall {:.2} frames/s (with PNG encoding)",
            self.frames,
            self.frames as f64 / self.render_s.max(1e-9),
            self.frames as f64 / self.total_s.max(1e-9)
        )
    }
}

/// The scene of a scenario.
pub fn scene(s: &Scenario) -> Result<Scene> {
    let world = World::build(s)?;
    let camera = s.camera.camera_model()?;
    let covers: Vec<Cover> = s
        .terrain
        .covers
        .iter()
        .filter_map(|c| Cover::from_name(c))
        .collect();
    Ok(Scene::new(world, camera, &covers, s.seed))
}

/// Frame `k` of a scenario's flight, as the camera takes it: the nominal capture time (autopilot clock, what the
/// onboard is told), the true exposure time (earlier by the camera delay and jitter), the true camera pose at that
/// moment and the render options. The one definition shared by `render` and `survey`.
pub struct FrameShot {
    /// Nominal capture time, µs of autopilot boot time.
    pub nominal_us: u64,
    /// True exposure time, µs of autopilot boot time.
    pub true_us: f64,
    /// True camera pose at the exposure.
    pub pose: CameraPose,
    /// Render options for this frame (survey time, effects seeded per frame).
    pub options: RenderOptions,
}

/// See [`FrameShot`].
pub fn frame_shot(s: &Scenario, tr: &Trajectory, sensors: &SensorModel, k: usize) -> FrameShot {
    let nominal_us =
        s.flight.start_time_us + (k as f64 * 1e6 / s.flight.frame_rate_hz).round() as u64;
    let true_us = nominal_us as f64 - sensors.capture_delay_us(k as u64);
    let t_s = (true_us - s.flight.start_time_us as f64) / 1e6;
    let pose = tr.state(t_s).camera_pose(&sensors.boresight);
    let options = RenderOptions {
        time_s: t_s,
        effects: Effects {
            exposure: s.camera.exposure as f32,
            noise_sigma: s.camera.noise_sigma as f32,
            blur_px: s.camera.blur_px,
            jpeg_quality: s.camera.jpeg_quality,
            seed: s.seed ^ k as u64,
            ..Default::default()
        },
        towers: true,
        dampers: true,
    };
    FrameShot {
        nominal_us,
        true_us,
        pose,
        options,
    }
}

/// Renders survey frames `first, first + every, …` into `out`: `frame_NNNNN.png`, `frames.csv`
/// (`file,capture_time_us`, the nominal capture times the onboard sees) and `frames_truth.jsonl` (per frame: true
/// exposure time, true camera pose, spacer truth).
pub fn render_survey(
    s: &Scenario,
    out: &Path,
    first: usize,
    count: Option<usize>,
    every: usize,
    masks: bool,
) -> Result<RenderStats> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let scene = scene(s)?;
    let tr = Trajectory::new(scene.world(), &s.flight);
    let sensors = SensorModel::new(&s.sensors, tr.duration_s(), s.seed);
    let n_total = tr.frame_count();
    let last = count.map_or(n_total, |c| (first + c * every).min(n_total));
    if first >= last {
        bail!("no frames: first {first}, flight has {n_total}");
    }
    let mut csv = std::io::BufWriter::new(std::fs::File::create(out.join("frames.csv"))?);
    writeln!(csv, "file,capture_time_us")?;
    let mut truth = std::io::BufWriter::new(std::fs::File::create(out.join("frames_truth.jsonl"))?);
    let vp = Viewport::full(scene.camera());
    let t0 = std::time::Instant::now();
    let mut render_s = 0.0;
    let mut frames = 0;
    for k in (first..last).step_by(every) {
        let FrameShot {
            nominal_us,
            true_us,
            pose,
            options: opts,
        } = frame_shot(s, &tr, &sensors, k);
        let r0 = std::time::Instant::now();
        let view = scene.render(&pose, &opts, &vp);
        render_s += r0.elapsed().as_secs_f64();
        let name = format!("frame_{k:05}.png");
        image::save_buffer(
            out.join(&name),
            &view.canvas.rgb,
            vp.width,
            vp.height,
            image::ColorType::Rgb8,
        )?;
        if masks {
            image::save_buffer(
                out.join(format!("mask_{k:05}.png")),
                &view.canvas.class,
                vp.width,
                vp.height,
                image::ColorType::L8,
            )?;
        }
        writeln!(csv, "{name},{nominal_us}")?;
        let q = pose.world_from_camera.quaternion().coords;
        let line = serde_json::json!({
            "frame": k, "file": name, "capture_time_us": nominal_us, "true_time_us": true_us,
            "camera_centre_enu": [pose.centre_enu.x, pose.centre_enu.y, pose.centre_enu.z],
            "world_from_camera_wxyz": [q.w, q.x, q.y, q.z],
            "spacers": view.spacers,
        });
        writeln!(truth, "{line}")?;
        frames += 1;
    }
    Ok(RenderStats {
        frames,
        render_s,
        total_s: t0.elapsed().as_secs_f64(),
    })
}
