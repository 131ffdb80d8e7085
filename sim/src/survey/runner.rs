//! The survey runner: world files, then the ground, the impaired link and the onboard as separate processes
//! on loopback UDP (signing on), the autopilot's telemetry paced in simulated time ahead of the frames, the
//! frames rendered and piped as raw rgb24 into the onboard, and at the end the final per-span table.
//!
//! ```text
//!  autopilot emulator ──UDP telemetry──> onboard ──UDP──> link emulator ──UDP──> ground
//!  renderer ──rgb24 on stdin──────────────^        <──acks/nacks (impaired)──┘
//! ```

use std::io::{BufRead, BufReader, Write};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use rand::{RngCore, SeedableRng};
use rand_chacha::ChaCha20Rng;
use sagscope_protocol::carrier::SigningKey;

use crate::cli;
use crate::flight::Trajectory;
use crate::render::Viewport;
use crate::scenario::Scenario;
use crate::sensors::SensorModel;
use crate::survey::meter::{self, LinkCounts};
use crate::survey::overrides::apply_overrides;
use crate::survey::table::{SpanRow, read_spans_csv};
use crate::world::World;

/// Options of a survey run.
#[derive(Debug, Clone)]
pub struct SurveyOptions {
    /// Scenario file.
    pub scenario: PathBuf,
    /// Output folder.
    pub out: PathBuf,
    /// Seed (replaces the scenario's).
    pub seed: Option<u64>,
    /// `key.path=value` overrides.
    pub sets: Vec<String>,
    /// The ONNX segmenter.
    pub model: PathBuf,
    /// The program to re-execute for `onboard` and `ground serve` (normally `current_exe()`).
    pub exe: PathBuf,
    /// Kill the ground (SIGKILL) when this many frames have been written, and start it again.
    pub restart_ground_at_frame: Option<usize>,
    /// Show progress bars.
    pub progress: bool,
}

/// One `SOLVED` line of the ground: when it came, and what it covered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolvedEvent {
    /// Seconds since the survey started.
    pub at_s: f64,
    /// Span × phase results.
    pub n_spans: u64,
    /// Keyframes the solve covered.
    pub n_keyframes: u64,
    /// Wall time of the solve (association, triangulation, adjustment, span fits), s.
    pub solve_s: f64,
}

/// What a survey run produced.
#[derive(Debug, Clone)]
pub struct SurveyOutcome {
    /// Rows of `spans.csv`.
    pub spans: Vec<SpanRow>,
    /// `spans.csv`.
    pub spans_csv: PathBuf,
    /// Frames rendered and piped.
    pub frames: usize,
    /// The onboard's final `REPORT` line (JSON), if it printed one.
    pub onboard_report: Option<serde_json::Value>,
    /// Wall time of the run, s.
    pub wall_s: f64,
    /// Simulated flight time covered by the frames (frames / frame rate), s.
    pub flight_s: f64,
    /// Signed MAVLink bytes on the link, both directions (measured between the onboard and the link).
    pub link: LinkCounts,
    /// Every `SOLVED` line of the ground(s), in order.
    pub solved: Vec<SolvedEvent>,
    /// When the last frame went to the onboard, seconds since the start.
    pub last_frame_at_s: f64,
}

impl SurveyOutcome {
    /// Seconds from the last frame written to the first solve covering every keyframe of the survey (the
    /// ground's readout latency for the last span, onboard processing and link included).
    pub fn readout_latency_s(&self) -> Option<f64> {
        let all = self.solved.iter().map(|e| e.n_keyframes).max()?;
        self.solved
            .iter()
            .find(|e| e.n_keyframes == all)
            .map(|e| e.at_s - self.last_frame_at_s)
    }

    /// Wall time of the last live solve (the whole survey), s.
    pub fn last_solve_s(&self) -> Option<f64> {
        self.solved.last().map(|e| e.solve_s)
    }
}

/// Loads a scenario with overrides and seed applied.
pub fn load_scenario(path: &Path, sets: &[String], seed: Option<u64>) -> Result<Scenario> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let text = apply_overrides(&text, sets)?;
    let mut s =
        Scenario::from_toml(&text).with_context(|| format!("scenario {}", path.display()))?;
    if let Some(seed) = seed {
        s.seed = seed;
    }
    Ok(s)
}

fn free_udp_port() -> Result<u16> {
    Ok(UdpSocket::bind("127.0.0.1:0")?.local_addr()?.port())
}

/// Keyframe baseline of a survey as a share of the planned distance between frames: every frame at the planned
/// ground speed is a keyframe, with room for the speed and timing jitter (with the baseline equal to the frame
/// spacing, the jitter dropped every third frame of the paper flight: 1045 keyframes of 1584 frames).
pub const KEYFRAME_BASELINE_SHARE: f64 = 0.8;

/// Spacing of the attitude-bias knots the ground estimates when the onboard sends tie points (docs/accuracy.md:
/// session 24 chose 60 s, four of five paper seeds within ±0.5 %; sessions 30 and 32 measured 30 s, a quarter
/// of the IMU bias's 120-s correlation time, at 10–60 s on the recordings: the gain stops at 30 s).
pub const TIE_POINT_BIAS_KNOT_S: f64 = 30.0;

/// The ground settings the survey gives the ground: the survey preset (why each one:
/// `sagscope_companion::config::SURVEY_GROUND_TOML`) and, when the scenario's IMU has a slowly varying attitude
/// bias, its size and correlation time from the data sheet, carried into every sag's σ
/// (`attitude_bias_in_sigma`) and, when the onboard sends tie points, estimated with them (knots
/// [`TIE_POINT_BIAS_KNOT_S`] apart; without them the bias is not estimated); on a windy day (the scenario swings its conductors) the
/// swing model an operator would switch on, at its fixed prior
/// (`sagscope_companion::config::WINDY_SIGMA_SWING_DEG`, not the scenario's swing).
pub fn ground_config_toml(s: &Scenario) -> String {
    let mut toml = sagscope_companion::config::SURVEY_GROUND_TOML.to_owned();
    let e = &s.sensors;
    if e.attitude_bias_deg > 0.0 && e.attitude_bias_tau_s > 0.0 {
        toml.push_str(&format!(
            "attitude_bias_in_sigma = true\nsigma_attitude_bias_deg = {:?}\nattitude_bias_tau_s = {:?}\n",
            e.attitude_bias_deg, e.attitude_bias_tau_s
        ));
    }
    // The onboard's tie points hold the keyframes' attitudes and the bias: the ground estimates it (knots a
    // minute apart).
    if s.onboard.tie_points > 0 && e.attitude_bias_deg > 0.0 && e.attitude_bias_tau_s > 0.0 {
        toml.push_str(&format!(
            "attitude_bias_knot_s = {TIE_POINT_BIAS_KNOT_S:?}\n"
        ));
    }
    if s.wind.mean_swing_deg != 0.0 || s.wind.swing_amplitude_deg != 0.0 {
        toml.push_str(&format!(
            "sigma_swing_deg = {:?}\n",
            sagscope_companion::config::WINDY_SIGMA_SWING_DEG
        ));
    }
    // The conductor samples, when the onboard sends them, refine the solve; the ground needs the bundle's
    // layout for that (an operator's knowledge of the line; one layout for every phase).
    if s.onboard.conductor_samples > 0
        && let Some(p) = s.line.phases.first()
    {
        toml.push_str(&format!(
            "\n[curves]\nsubconductors = {}\nbundle_spacing_m = {:?}\n",
            p.subconductors, p.bundle_spacing_m
        ));
    }
    toml
}

/// The onboard configuration the survey gives the onboard: the scenario's camera, origin and the attitude
/// accuracy of its simulated IMU and gimbal (noise, bias and gimbal σ together), as an operator would
/// configure it from the units' data sheets; the keyframe baseline follows the flight plan
/// ([`KEYFRAME_BASELINE_SHARE`] of the distance between frames).
pub fn onboard_config_toml(s: &Scenario) -> Result<String> {
    let c = s.camera.camera_model()?;
    let baseline_m = KEYFRAME_BASELINE_SHARE * s.flight.speed_m_s / s.flight.frame_rate_hz;
    let e = &s.sensors;
    let attitude_sigma_deg =
        (e.attitude_sigma_deg.powi(2) + e.attitude_bias_deg.powi(2) + e.gimbal_sigma_deg.powi(2))
            .sqrt()
            .max(0.005);
    Ok(format!(
        "[camera]\nwidth_px = {}\nheight_px = {}\nf_px = {:?}\nx0_px = {:?}\ny0_px = {:?}\nk1 = {:?}\nk2 = {:?}\n\
         p1 = {:?}\np2 = {:?}\na = {:?}\nb = {:?}\n\n[pose]\nmax_wait_ms = 5000\nattitude_sigma_deg = {:?}\n\
         origin = {{ lat_deg = {:?}, lon_deg = {:?}, h_m = {:?} }}\n\n[keyframe]\nbaseline_m = {:?}\n\n\
         [uplink]\ndrain_timeout_ms = 120000\n\n[conductors]\nmax_samples = {}\n\n\
         [ties]\nmax_tracks = {}\nmax_keyframes = {}\nground_below_m = {:?}\n",
        c.width_px,
        c.height_px,
        c.f_px,
        c.x0_px,
        c.y0_px,
        c.k1,
        c.k2,
        c.p1,
        c.p2,
        c.a,
        c.b,
        attitude_sigma_deg,
        s.origin.lat_deg,
        s.origin.lon_deg,
        s.origin.h_m,
        baseline_m,
        s.onboard.conductor_samples,
        s.onboard.tie_points,
        s.onboard.tie_keyframes,
        ground_below_camera_m(s),
    ))
}

/// How far the flight plan has the camera above the ground: its height above the conductors' attachments plus
/// their mean height above the ground at the towers (the tie tracker's plane; it need not be exact).
fn ground_below_camera_m(s: &Scenario) -> f64 {
    let towers = &s.line.towers;
    let attach = towers.iter().map(|t| t.attach_h_m).sum::<f64>() / towers.len().max(1) as f64;
    (s.flight.height_above_attach_m + attach).max(1.0)
}

struct Ground {
    child: Child,
    stdin: Option<ChildStdin>,
    reader: Option<std::thread::JoinHandle<Option<PathBuf>>>,
}

type SolvedLog = Arc<std::sync::Mutex<Vec<SolvedEvent>>>;

fn spawn_ground(
    exe: &Path,
    args: &[String],
    solved: Arc<AtomicU64>,
    log: SolvedLog,
    t0: Instant,
) -> Result<Ground> {
    let mut child = Command::new(exe)
        .arg("ground")
        .arg("serve")
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting the ground")?;
    let stdin = child.stdin.take();
    let stdout = child.stdout.take().context("ground stdout")?;
    let reader = std::thread::spawn(move || {
        let mut csv = None;
        for line in BufReader::new(stdout).lines() {
            let Ok(line) = line else { break };
            if let Some(rest) = line.strip_prefix("SOLVED ") {
                let f: Vec<&str> = rest.split_whitespace().collect();
                let num = |i: usize| f.get(i).and_then(|v| v.parse::<f64>().ok());
                let n_spans = num(0).unwrap_or(0.0) as u64;
                solved.store(n_spans, Ordering::Relaxed);
                if let Ok(mut l) = log.lock() {
                    l.push(SolvedEvent {
                        at_s: t0.elapsed().as_secs_f64(),
                        n_spans,
                        n_keyframes: num(1).unwrap_or(0.0) as u64,
                        solve_s: num(2).unwrap_or(f64::NAN),
                    });
                }
            } else if let Some(p) = line.strip_prefix("REPORTS ") {
                csv = Some(PathBuf::from(p.trim()));
            }
        }
        csv
    });
    Ok(Ground {
        child,
        stdin,
        reader: Some(reader),
    })
}

/// Runs a survey end to end through separate processes.
pub fn run_survey(opts: &SurveyOptions) -> Result<SurveyOutcome> {
    let wall0 = Instant::now();
    let s = load_scenario(&opts.scenario, &opts.sets, opts.seed)?;
    let out = &opts.out;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    for stale in ["ground.db", "ground.db-wal", "ground.db-shm", "spans.csv"] {
        let _ = std::fs::remove_file(out.join(stale));
    }
    let _ = std::fs::remove_dir_all(out.join("spool"));

    // World files, key, onboard configuration.
    let world = World::build(&s).context("building the world")?;
    crate::ledger::write_world(
        &world,
        &s.name,
        s.terrain.grid_step_m,
        s.terrain.corridor_half_width_m,
        out,
    )?;
    let mut rng = ChaCha20Rng::seed_from_u64(s.seed ^ 0x5a65_7973);
    let mut key = [0u8; 32];
    rng.fill_bytes(&mut key);
    let key_file = out.join("signing.key");
    std::fs::write(&key_file, SigningKey(key).to_hex() + "\n")?;
    let onboard_toml = out.join("onboard.toml");
    std::fs::write(&onboard_toml, onboard_config_toml(&s)?)?;
    let ground_toml = out.join("ground.toml");
    std::fs::write(&ground_toml, ground_config_toml(&s))?;

    // Ports.
    let ground_port = free_udp_port()?;
    let link_port = free_udp_port()?;
    let telemetry_port = free_udp_port()?;
    let p = |x: &Path| x.display().to_string();
    let ground_args: Vec<String> = vec![
        "--listen".into(),
        format!("udpin:127.0.0.1:{ground_port}"),
        "--key-file".into(),
        p(&key_file),
        "--db".into(),
        p(&out.join("ground.db")),
        "--towers".into(),
        p(&out.join("towers.csv")),
        "--terrain".into(),
        p(&out.join("terrain.csv")),
        "--truth".into(),
        p(&out.join("truth.json")),
        "--out".into(),
        p(out),
        "--config".into(),
        p(&ground_toml),
    ];
    let solved = Arc::new(AtomicU64::new(0));
    let log: SolvedLog = Arc::default();
    let mut ground = spawn_ground(&opts.exe, &ground_args, solved.clone(), log.clone(), wall0)?;

    // The impaired link, both directions.
    let link_cfg = s.link;
    let link_seed = s.seed;
    let listen: SocketAddr = ([127, 0, 0, 1], link_port).into();
    let forward: SocketAddr = ([127, 0, 0, 1], ground_port).into();
    std::thread::Builder::new()
        .name("link".into())
        .spawn(move || crate::forwarder::run(listen, forward, link_cfg, link_seed, None))?;
    // The meter in front of it: what the onboard sends and receives.
    let meter_port = free_udp_port()?;
    let meter = meter::spawn(([127, 0, 0, 1], meter_port).into(), listen)?;

    // The onboard.
    let (w, h) = {
        let c = s.camera.camera_model()?;
        (c.width_px, c.height_px)
    };
    let mut onboard = Command::new(&opts.exe)
        .arg("onboard")
        .args(["--telemetry", &format!("udpin:127.0.0.1:{telemetry_port}")])
        .args(["--source", "video:-"])
        .args(["--size", &format!("{w}x{h}")])
        .args(["--fps", &format!("{}", s.flight.frame_rate_hz)])
        .args(["--t0-us", &format!("{}", s.flight.start_time_us)])
        .args(["--uplink", &format!("udpout:127.0.0.1:{meter_port}")])
        .args(["--key-file", &p(&key_file)])
        .args(["--spool", &p(&out.join("spool"))])
        .args(["--model", &p(&opts.model)])
        .args(["--config", &p(&onboard_toml)])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("starting the onboard")?;
    let mut frames_in = onboard.stdin.take().context("onboard stdin")?;
    let onboard_out = onboard.stdout.take().context("onboard stdout")?;
    let (ready_tx, ready_rx) = std::sync::mpsc::channel::<()>();
    let onboard_reader = std::thread::spawn(move || {
        let mut report = None;
        for line in BufReader::new(onboard_out).lines() {
            let Ok(line) = line else { break };
            if line.trim() == "READY" {
                let _ = ready_tx.send(());
            } else if let Some(j) = line.strip_prefix("REPORT ") {
                report = serde_json::from_str::<serde_json::Value>(j).ok();
            }
        }
        report
    });
    if ready_rx.recv_timeout(Duration::from_secs(120)).is_err() {
        let _ = onboard.kill();
        bail!("the onboard did not become ready");
    }

    // Telemetry and frames, paced in simulated time.
    let scene = cli::scene(&s)?;
    let tr = Trajectory::new(scene.world(), &s.flight);
    let sensors = SensorModel::new(&s.sensors, tr.duration_s(), s.seed);
    let mut ap = cli::autopilot(&s)?;
    let telemetry = UdpSocket::bind("127.0.0.1:0")?;
    let telemetry_to: SocketAddr = ([127, 0, 0, 1], telemetry_port).into();
    let n_frames = tr.frame_count();
    let vp = Viewport::full(scene.camera());
    let mut last_frame_at_s = 0.0;
    let bars = MultiProgress::new();
    if !opts.progress {
        bars.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    }
    let style = ProgressStyle::with_template("{prefix:>16} [{bar:40}] {pos}/{len} {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar());
    let frame_bar = bars.add(ProgressBar::new(n_frames as u64));
    frame_bar.set_style(style.clone());
    frame_bar.set_prefix("frames rendered");
    let span_bar = bars.add(ProgressBar::new(world.spans.len() as u64));
    span_bar.set_style(style);
    span_bar.set_prefix("spans solved");
    for k in 0..n_frames {
        let cli::FrameShot {
            nominal_us,
            pose,
            options,
            ..
        } = cli::frame_shot(&s, &tr, &sensors, k);
        let horizon_us = nominal_us + 500_000;
        while ap.next_time_us() <= horizon_us {
            let next = ap.next_time_us();
            for m in ap.emit_until(next) {
                let _ = telemetry.send_to(&m.to_bytes(), telemetry_to);
            }
        }
        let view = scene.render(&pose, &options, &vp);
        frames_in
            .write_all(&view.canvas.rgb)
            .context("writing a frame to the onboard")?;
        frame_bar.inc(1);
        last_frame_at_s = wall0.elapsed().as_secs_f64();
        span_bar.set_position(solved.load(Ordering::Relaxed).min(world.spans.len() as u64));
        if opts.restart_ground_at_frame == Some(k + 1) {
            frame_bar.set_message("ground killed and restarted");
            let _ = ground.child.kill();
            let _ = ground.child.wait();
            ground = spawn_ground(&opts.exe, &ground_args, solved.clone(), log.clone(), wall0)?;
        }
    }
    // A little telemetry past the last frame so its pose is bracketed.
    let end_us = ap.next_time_us() + 1_000_000;
    while ap.next_time_us() <= end_us {
        let next = ap.next_time_us();
        for m in ap.emit_until(next) {
            let _ = telemetry.send_to(&m.to_bytes(), telemetry_to);
        }
    }
    drop(frames_in);
    frame_bar.set_message("waiting for the onboard to drain");
    let status = onboard.wait()?;
    let onboard_report = onboard_reader.join().ok().flatten();
    let link = meter.counts();
    meter.stop();
    if !status.success() {
        bail!("the onboard failed: {status}");
    }
    frame_bar.finish_with_message("onboard drained");

    // Stop the ground cleanly: end of its stdin.
    drop(ground.stdin.take());
    let gstatus = ground.child.wait()?;
    let csv = ground.reader.take().and_then(|r| r.join().ok()).flatten();
    if !gstatus.success() {
        bail!("the ground failed: {gstatus}");
    }
    span_bar.set_position(solved.load(Ordering::Relaxed).min(world.spans.len() as u64));
    span_bar.finish();
    let spans_csv = csv.unwrap_or_else(|| out.join("spans.csv"));
    let spans =
        read_spans_csv(&spans_csv).with_context(|| format!("reading {}", spans_csv.display()))?;
    Ok(SurveyOutcome {
        spans,
        spans_csv,
        frames: n_frames,
        onboard_report,
        wall_s: wall0.elapsed().as_secs_f64(),
        flight_s: n_frames as f64 / s.flight.frame_rate_hz,
        link,
        solved: log.lock().map(|l| l.clone()).unwrap_or_default(),
        last_frame_at_s,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use sagscope_companion::config::GroundSettings;
    use sagscope_firmware::config::OnboardConfig;
    use sagscope_firmware::keyframe::{Decision, KeyframeSelector};

    /// The ground gets the survey preset plus the scenario IMU's bias (size and correlation time) for the
    /// sags' σ — estimated (knots) with the onboard's tie points, carried without them — and, being windy,
    /// the swing model; without a bias or a wind none of it.
    #[test]
    fn the_ground_gets_the_imu_bias_for_the_sigma() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/harsh.toml");
        let mut s = Scenario::load(&path).unwrap();
        let g = GroundSettings::from_toml(&ground_config_toml(&s))
            .unwrap()
            .solve;
        assert!(g.attitude_bias_in_sigma);
        assert_eq!(
            g.sigma_swing_deg,
            sagscope_companion::config::WINDY_SIGMA_SWING_DEG,
            "harsh is windy"
        );
        assert_eq!(g.sigma_attitude_bias_deg, s.sensors.attitude_bias_deg);
        assert_eq!(g.attitude_bias_tau_s, s.sensors.attitude_bias_tau_s);
        assert_eq!(
            g.attitude_bias_knot_s, TIE_POINT_BIAS_KNOT_S,
            "harsh's 0.5° IMU as well: the tie points estimate the bias"
        );
        assert!(g.tie_points);
        let paper = Scenario::load(&path.with_file_name("paper.toml")).unwrap();
        let gp = GroundSettings::from_toml(&ground_config_toml(&paper))
            .unwrap()
            .solve;
        assert!(gp.tie_points);
        assert_eq!(
            gp.attitude_bias_knot_s, TIE_POINT_BIAS_KNOT_S,
            "with the onboard's tie points the bias is estimated"
        );
        let onboard = OnboardConfig::from_toml(&onboard_config_toml(&s).unwrap()).unwrap();
        assert_eq!(onboard.ties.max_tracks, 40);
        assert_eq!(
            onboard.ties.ground_below_m, 45.0,
            "10 m over the harsh line's 35 m attachments"
        );
        let no_ties = Scenario {
            onboard: crate::scenario::OnboardSpec {
                tie_points: 0,
                ..paper.onboard
            },
            ..paper.clone()
        };
        let g0 = GroundSettings::from_toml(&ground_config_toml(&no_ties))
            .unwrap()
            .solve;
        assert_eq!(
            g0.attitude_bias_knot_s, 0.0,
            "without them the bias is carried, not estimated"
        );
        let preset = GroundSettings::from_toml(sagscope_companion::config::SURVEY_GROUND_TOML)
            .unwrap()
            .solve;
        assert_eq!(g.min_score, preset.min_score);
        s.sensors.attitude_bias_deg = 0.0;
        s.wind.mean_swing_deg = 0.0;
        s.wind.swing_amplitude_deg = 0.0;
        let g = GroundSettings::from_toml(&ground_config_toml(&s))
            .unwrap()
            .solve;
        assert!(!g.attitude_bias_in_sigma);
        assert_eq!(g.sigma_swing_deg, 0.0, "no wind, no swing");
    }

    /// `[onboard] conductor_samples` reaches the onboard's config (`--set onboard.conductor_samples=N`) and the
    /// bundle's layout the ground's `[curves]`; none are sent (or used) by default.
    #[test]
    fn the_onboard_sends_conductor_samples_only_when_asked() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let s = Scenario::load(&path).unwrap();
        let cfg = OnboardConfig::from_toml(&onboard_config_toml(&s).unwrap()).unwrap();
        assert_eq!(cfg.conductors.max_samples, 0);
        let ground = GroundSettings::from_toml(&ground_config_toml(&s)).unwrap();
        assert!(!ground.curves.enabled(), "no samples, none used");
        let set = apply_overrides(&text, &["onboard.conductor_samples=48".to_string()]).unwrap();
        let s: Scenario = toml::from_str(&set).unwrap();
        let cfg = OnboardConfig::from_toml(&onboard_config_toml(&s).unwrap()).unwrap();
        assert_eq!(cfg.conductors.max_samples, 48);
        // The ground then knows the bundle the samples are of (the paper line's 4 × 450 mm).
        let curves = GroundSettings::from_toml(&ground_config_toml(&s))
            .unwrap()
            .curves;
        assert_eq!((curves.subconductors, curves.bundle_spacing_m), (4, 0.45));
        let too_many = Scenario {
            onboard: crate::scenario::OnboardSpec {
                conductor_samples: 500,
                ..s.onboard
            },
            ..s
        };
        assert!(
            OnboardConfig::from_toml(&onboard_config_toml(&too_many).unwrap()).is_err(),
            "more than a packet holds is refused by the onboard"
        );
    }

    /// The paper flight through the onboard's keyframe selector, configured as a survey configures it, on the
    /// positions the onboard is told (RTK errors included): at least 99 % of the frames are keyframes (with the
    /// baseline equal to the frame spacing, 1068 of 1584).
    #[test]
    fn every_paper_frame_is_a_keyframe() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper.toml");
        let s = Scenario::load(&path).unwrap();
        let toml = onboard_config_toml(&s).unwrap();
        let cfg = OnboardConfig::from_toml(&toml).expect("the survey's onboard config parses");
        let kf = cfg.keyframe_config();
        let spacing_m = s.flight.speed_m_s / s.flight.frame_rate_hz;
        assert!((kf.baseline_m - KEYFRAME_BASELINE_SHARE * spacing_m).abs() < 1e-9);
        let world = crate::world::World::build(&s).unwrap();
        let tr = Trajectory::new(&world, &s.flight);
        let sensors = SensorModel::new(&s.sensors, tr.duration_s(), s.seed);
        let mut selector = KeyframeSelector::new(kf);
        let n = tr.frame_count();
        let mut kept = 0;
        for k in 0..n {
            let shot = cli::frame_shot(&s, &tr, &sensors, k);
            let t_s = (shot.nominal_us - s.flight.start_time_us) as f64 / 1e6;
            let reported = shot.pose.centre_enu + sensors.position_error_enu(t_s);
            if selector.decide(shot.nominal_us, Some(&reported)) == Decision::Keyframe {
                kept += 1;
            }
        }
        assert!(n > 1500, "{n} frames");
        assert!(
            kept as f64 >= 0.99 * n as f64,
            "{kept} keyframes of {n} frames"
        );
    }
}
