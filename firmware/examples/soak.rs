//! Memory soak of the onboard pipeline: the real pipeline (telemetry buffer, keyframes, tract
//! segmenter, spool, reliable uplink to a ground that drops out and comes back) in real time
//! on synthetic frames, with the resident memory sampled and printed.
//!
//! ```text
//! cargo run --release -p sagscope-firmware --example soak -- --minutes 30
//! ```

use anyhow::{Context, Result};
use clap::Parser;
use sagscope_firmware::config::OnboardConfig;
use sagscope_firmware::detector::TractDetector;
use sagscope_firmware::soak::{SoakConfig, run_soak};
use std::path::PathBuf;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(name = "soak", about = "Memory soak of the onboard pipeline")]
struct Args {
    /// How long frames are produced, minutes.
    #[arg(long, default_value_t = 30.0)]
    minutes: f64,
    /// Seconds between frames.
    #[arg(long, default_value_t = 1.5)]
    frame_interval_s: f64,
    /// Frame size, WxH.
    #[arg(long, default_value = "1280x720")]
    size: String,
    /// Seconds between memory samples.
    #[arg(long, default_value_t = 30.0)]
    sample_s: f64,
    /// The ground link is cut every this many seconds (0: never) …
    #[arg(long, default_value_t = 300.0)]
    outage_every_s: f64,
    /// … for this many seconds.
    #[arg(long, default_value_t = 60.0)]
    outage_s: f64,
    /// Segmentation model (ONNX).
    #[arg(long, default_value = "models/spacer-seg-fp32.onnx")]
    model: PathBuf,
    /// Onboard configuration (TOML); the camera is scaled to the frame size.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Spool directory (default: a fresh temporary one).
    #[arg(long)]
    spool: Option<PathBuf>,
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("error")),
        )
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    let base = match &args.config {
        Some(p) => OnboardConfig::load(p)?,
        None => OnboardConfig::default(),
    };
    let (w, h) = args
        .size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse().ok()?, h.parse().ok()?)))
        .context("--size must be WxH")?;
    let secs = |s: f64| Duration::from_secs_f64(s.max(0.0));
    let soak = SoakConfig {
        duration: secs(args.minutes * 60.0),
        frame_interval: secs(args.frame_interval_s),
        frame_width_px: w,
        frame_height_px: h,
        sample_interval: secs(args.sample_s),
        outage_every: secs(args.outage_every_s),
        outage_length: secs(args.outage_s),
        ..SoakConfig::default()
    };
    let detector = TractDetector::load(&args.model, base.segmenter_config())
        .with_context(|| format!("loading {}", args.model.display()))?;
    let tmp = tempfile::tempdir()?;
    let spool = args
        .spool
        .clone()
        .unwrap_or_else(|| tmp.path().to_path_buf());
    println!(
        "soak: {:.1} min, {}x{} frame every {:.2} s, model {}, outage {:.0} s every {:.0} s",
        args.minutes,
        w,
        h,
        args.frame_interval_s,
        args.model.display(),
        args.outage_s,
        args.outage_every_s
    );
    println!(
        "   t_s  rss_kib  hwm_kib  delivered  spool_depth  in_flight  waiting  telemetry_held  outage"
    );
    let report = run_soak(&soak, &base, Box::new(detector), &spool, |s| {
        println!(
            "{:6.0} {:8} {:8} {:10} {:12} {:10} {:8} {:15}  {}",
            s.t_s,
            s.rss_kib,
            s.hwm_kib,
            s.delivered,
            s.spool_depth,
            s.in_flight,
            s.waiting,
            s.telemetry_held,
            s.outage
        );
    })?;
    let c = &report.run.counters;
    println!(
        "frames offered {} (pipeline saw {}, bad {}, wrong size {}), keyframes {} ({} posed), delivered {} once each ({} duplicates), unacked left {}",
        report.frames_offered,
        c.frames,
        c.frames_bad,
        c.frames_wrong_size,
        c.keyframes,
        c.keyframes_posed,
        report.delivered,
        report.duplicates,
        report.run.unacked
    );
    println!(
        "outages {}, status packets {}, max spool depth {} (Status: {}), max in flight {}, uplink queue max {}, telemetry invalid fields {}, mean detect {:.1} ms",
        report.outages,
        report.status_packets,
        report.max_spool_depth,
        report.max_status_spool_depth,
        report.max_in_flight,
        report.uplink_queue_max,
        report.run.telemetry.invalid_fields,
        c.detect_ns as f64 / 1e6 / c.keyframes.max(1) as f64
    );
    let running = report.running_samples();
    let warm: Vec<u64> = running
        .iter()
        .filter(|s| s.t_s >= 120.0)
        .map(|s| s.rss_kib)
        .collect();
    if let (Some(first), Some(&w0), Some(&w1)) = (running.first(), warm.first(), warm.last()) {
        println!(
            "rss while running: first {} KiB; from 2 min on: {} .. {} KiB (first {w0}, last {w1}, drift {} KiB), slope {} KiB/min; peak {} KiB; after stop {} KiB",
            first.rss_kib,
            warm.iter().min().copied().unwrap_or(0),
            warm.iter().max().copied().unwrap_or(0),
            w1 as i64 - w0 as i64,
            report
                .rss_slope_kib_per_min(120.0)
                .map_or("-".into(), |s| format!("{s:.1}")),
            report.samples.last().map_or(0, |s| s.hwm_kib),
            report.samples.last().map_or(0, |s| s.rss_kib),
        );
    }
    Ok(())
}
