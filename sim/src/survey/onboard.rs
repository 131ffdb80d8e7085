//! `sagscope-sim onboard …`: the onboard program, reached by re-executing the sim binary so that
//! `cargo run -p sagscope-sim -- survey` needs no other binary. The arguments are those of contract 6
//! (`sagscope-onboard`); the work is the firmware library's [`launch::launch`], as in `sagscope-onboard`.
//!
//! On start-up, once the telemetry reader is listening, the line `READY` is printed on stdout so the survey
//! runner starts the telemetry only when it can be heard. At the end one line `REPORT {json}` carries the
//! counters the runner prints and the bench reads.

use std::io::{Read, Write};
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use sagscope_firmware::config::OnboardConfig;
use sagscope_firmware::launch::{self, Launch};
use sagscope_firmware::pipeline::RunReport;
use sagscope_firmware::source::FrameSource;
use sagscope_firmware::source::video::{RawVideoFormat, RawVideoSource};
use sagscope_protocol::carrier::SigningKey;

/// Arguments of the onboard program (contract 6).
#[derive(clap::Args, Debug, Clone)]
pub struct OnboardArgs {
    /// Autopilot telemetry, a MAVLink connection string (`udpin:127.0.0.1:PORT`).
    #[arg(long)]
    pub telemetry: String,
    /// Frame source: `video:-` (raw rgb24 on stdin).
    #[arg(long, default_value = "video:-")]
    pub source: String,
    /// Frame size of `video:` sources, `WIDTHxHEIGHT`.
    #[arg(long, default_value = "3840x2160")]
    pub size: String,
    /// Frame rate of `video:` sources.
    #[arg(long, default_value_t = 1.0)]
    pub fps: f64,
    /// Boot time of frame 0, microseconds.
    #[arg(long = "t0-us", default_value_t = 0)]
    pub t0_us: u64,
    /// Where packets go (`udpout:127.0.0.1:PORT`).
    #[arg(long)]
    pub uplink: String,
    /// 32-byte signing key in a hex file.
    #[arg(long)]
    pub key_file: PathBuf,
    /// Spool directory (unacknowledged packets, session state).
    #[arg(long)]
    pub spool: PathBuf,
    /// The ONNX segmenter.
    #[arg(long)]
    pub model: PathBuf,
    /// Onboard configuration (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
}

/// Runs the onboard pipeline with frames read from `stdin` (for `video:-`) until the source ends and the
/// uplink has drained.
pub fn run_onboard(args: &OnboardArgs, stdin: Box<dyn Read + Send>) -> Result<RunReport> {
    let config = match &args.config {
        Some(p) => OnboardConfig::load(p).with_context(|| format!("loading {}", p.display()))?,
        None => OnboardConfig::default(),
    };
    let key = SigningKey::from_file(&args.key_file)
        .with_context(|| format!("reading the key {}", args.key_file.display()))?;
    let frames: Box<dyn FrameSource> = match args.source.as_str() {
        "video:-" => {
            let (w, h) = RawVideoFormat::parse_size(&args.size)?;
            let format = RawVideoFormat::new(w, h, args.fps, args.t0_us)?;
            Box::new(RawVideoSource::new(stdin, format))
        }
        other => bail!("frame source {other:?}: this entry point reads video:- only"),
    };
    let l = Launch {
        config: &config,
        telemetry: &args.telemetry,
        model: &args.model,
        key,
        uplink: &args.uplink,
        spool_dir: args.spool.clone(),
        link_id: 0,
    };
    let report = launch::launch(l, frames, || {
        let mut out = std::io::stdout().lock();
        let _ = writeln!(out, "READY");
        let _ = out.flush();
    })?;
    Ok(report)
}

/// The `onboard` subcommand: [`run_onboard`] on the real stdin, then the `REPORT` line.
pub fn main_with(args: &OnboardArgs) -> Result<()> {
    let report = run_onboard(args, Box::new(std::io::stdin()))?;
    let c = &report.counters;
    let line = serde_json::json!({
        "session_id": report.session_id,
        "unacked": report.unacked,
        "frames": c.frames,
        "keyframes": c.keyframes,
        "keyframes_posed": c.keyframes_posed,
        "poseless": c.poseless_timeout + c.poseless_no_samples + c.poseless_gap + c.poseless_fix
            + c.poseless_other,
        "telemetry_samples": report.telemetry.samples,
        "detections": c.detections,
        "detections_over_limit": c.detections_over_limit,
        "detect_ns": c.detect_ns,
        "keyframe_ns": c.keyframe_ns,
        "retransmissions": report.sender.retransmissions,
        "nacks": report.uplink.nacks,
        "delivered": report.uplink.delivered,
        "counters": format!("{c:?}"),
        "uplink": format!("{:?}", report.uplink),
        "sender": format!("{:?}", report.sender),
    });
    let mut out = std::io::stdout().lock();
    writeln!(out, "REPORT {line}")?;
    out.flush()?;
    if report.unacked > 0 {
        eprintln!(
            "onboard: {} messages still unacknowledged (kept in the spool)",
            report.unacked
        );
    }
    Ok(())
}
