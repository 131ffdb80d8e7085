//! `sagscope-onboard`: frames + autopilot telemetry → spacer centroids → signed MAVLink packets.
//! Thin main: arguments, tracing, then `sagscope_firmware::pipeline::run`.

use anyhow::{Context, Result, bail};
use clap::Parser;
use sagscope_firmware::config::OnboardConfig;
use sagscope_firmware::detector::TractDetector;
use sagscope_firmware::pipeline::{PipelineIo, run};
use sagscope_firmware::source::FrameSource;
use sagscope_firmware::source::dir::DirSource;
use sagscope_firmware::source::video::{RawVideoFormat, RawVideoSource};
use sagscope_firmware::telemetry::SharedTelemetry;
use sagscope_firmware::telemetry::input::spawn_mavlink_reader;
use sagscope_firmware::uplink::MavlinkLink;
use sagscope_protocol::carrier::{CarrierConfig, SigningKey};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

#[derive(Parser, Debug)]
#[command(
    name = "sagscope-onboard",
    about = "Onboard spacer detection and uplink"
)]
struct Args {
    /// Autopilot telemetry: udpin:HOST:PORT, udpout:HOST:PORT or serial:DEVICE:BAUD.
    #[arg(long)]
    telemetry: String,
    /// Frames: `video:-` (raw rgb24 on stdin) or `dir:PATH` (images + frames.csv).
    #[arg(long)]
    source: String,
    /// Frame size for `video:-`, WxH.
    #[arg(long, default_value = "3840x2160")]
    size: String,
    /// Frame rate for `video:-`.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Capture time of frame 0 for `video:-`, µs of camera clock.
    #[arg(long, default_value_t = 0)]
    t0_us: u64,
    /// Uplink to the ground: udpout:HOST:PORT, udpin:HOST:PORT or serial:DEVICE:BAUD.
    #[arg(long)]
    uplink: String,
    /// 32-byte MAVLink signing key, hex, in a file.
    #[arg(long)]
    key_file: PathBuf,
    /// Spool directory (journal, epoch, session).
    #[arg(long, default_value = "spool")]
    spool: PathBuf,
    /// Segmentation model (ONNX); default: the configuration's `[segmenter] model`
    /// (models/spacer-seg-int8.onnx unless set).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Configuration file (TOML).
    #[arg(long)]
    config: Option<PathBuf>,
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let config = match &args.config {
        Some(p) => OnboardConfig::load(p).with_context(|| format!("loading {}", p.display()))?,
        None => OnboardConfig::default(),
    };
    let key = SigningKey::from_file(&args.key_file)
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("reading key {}", args.key_file.display()))?;
    let frames: Box<dyn FrameSource> = if let Some(rest) = args.source.strip_prefix("video:") {
        if rest != "-" {
            bail!("only video:- (stdin) is supported, got {}", args.source);
        }
        let (w, h) = RawVideoFormat::parse_size(&args.size)?;
        let format = RawVideoFormat::new(w, h, args.fps, args.t0_us)?;
        Box::new(RawVideoSource::new(std::io::stdin(), format))
    } else if let Some(dir) = args.source.strip_prefix("dir:") {
        Box::new(DirSource::open(dir)?)
    } else {
        bail!("--source must be video:- or dir:PATH, got {}", args.source);
    };
    let model = args
        .model
        .clone()
        .unwrap_or_else(|| PathBuf::from(&config.segmenter.model));
    let detector = TractDetector::load(&model, config.segmenter_config())
        .with_context(|| format!("loading model {}", model.display()))?;
    let shutdown = Arc::new(AtomicBool::new(false));
    let telemetry = SharedTelemetry::new(config.buffer_config());
    let _reader = spawn_mavlink_reader(
        &args.telemetry,
        telemetry.clone(),
        shutdown.clone(),
        config.telemetry.system_id,
        config.telemetry.component_id,
    )?;
    let carrier = CarrierConfig::signed(
        config.telemetry.system_id,
        config.telemetry.component_id,
        key,
        1,
    );
    let link = MavlinkLink::open(&args.uplink, carrier)?;
    let io = PipelineIo {
        frames,
        telemetry,
        detector: Box::new(detector),
        spool_dir: args.spool.clone(),
    };
    let report = run(&config, io, link, shutdown.clone())?;
    shutdown.store(true, std::sync::atomic::Ordering::Relaxed);
    eprintln!(
        "sagscope-onboard: {} frames, {} keyframes ({} posed), {} detections, {} unacked left in spool",
        report.counters.frames,
        report.counters.keyframes,
        report.counters.keyframes_posed,
        report.counters.detections,
        report.unacked
    );
    Ok(())
}
