//! `sagscope-onboard`: frames + autopilot telemetry → spacer centroids → signed MAVLink packets.
//! Thin main: arguments, tracing, then `sagscope_firmware::launch::launch`.

use anyhow::{Context, Result, bail};
use clap::Parser;
use sagscope_firmware::config::OnboardConfig;
use sagscope_firmware::launch::{self, Launch};
use sagscope_firmware::source::FrameSource;
use sagscope_firmware::source::dir::DirSource;
use sagscope_firmware::source::video::{RawVideoFormat, RawVideoSource};
use sagscope_protocol::carrier::SigningKey;
use std::path::PathBuf;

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
    let launch = Launch {
        config: &config,
        telemetry: &args.telemetry,
        model: &model,
        key,
        uplink: &args.uplink,
        spool_dir: args.spool.clone(),
        link_id: 1,
    };
    let report = launch::launch(launch, frames, || {})?;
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
