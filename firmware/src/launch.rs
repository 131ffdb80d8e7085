//! Start-up of the onboard programme from its addresses, shared by `sagscope-onboard` and the sim's
//! `sagscope-sim onboard` (which the survey runner executes): load the segmenter, listen to the
//! autopilot, open the signed uplink and the spool, then run the [`pipeline`] until the frame source
//! ends and the uplink has drained.
//!
//! The model is loaded first, so a bad model file fails before any socket is opened.

use crate::config::OnboardConfig;
use crate::detector::{DetectError, TractDetector};
use crate::pipeline::{self, PipelineIo, RunError, RunReport};
use crate::source::FrameSource;
use crate::telemetry::SharedTelemetry;
use crate::telemetry::input::{TelemetryInputError, spawn_mavlink_reader};
use crate::uplink::LinkError;
use crate::uplink::mavlink_link::MavlinkLink;
use sagscope_protocol::carrier::{CarrierConfig, SigningKey};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

/// Where the onboard programme reads and writes.
#[derive(Debug, Clone)]
pub struct Launch<'a> {
    /// Settings.
    pub config: &'a OnboardConfig,
    /// Autopilot telemetry, a MAVLink connection string (`udpin:HOST:PORT`, `serial:DEV:BAUD`, …).
    pub telemetry: &'a str,
    /// The ONNX segmenter.
    pub model: &'a Path,
    /// Signing key of the uplink.
    pub key: SigningKey,
    /// Where packets go (`udpout:HOST:PORT`, `serial:DEV:BAUD`).
    pub uplink: &'a str,
    /// Spool directory (unacknowledged packets, session state).
    pub spool_dir: PathBuf,
    /// MAVLink 2 signing link id of this uplink.
    pub link_id: u8,
}

/// Why the onboard programme could not start or run.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    /// The segmenter could not be loaded.
    #[error("loading the model {path}: {source}")]
    Model {
        /// The model file.
        path: String,
        /// Why.
        source: DetectError,
    },
    /// The telemetry connection could not be opened.
    #[error(transparent)]
    Telemetry(#[from] TelemetryInputError),
    /// The uplink could not be opened.
    #[error("opening the uplink {address}: {source}")]
    Uplink {
        /// The address.
        address: String,
        /// Why.
        source: LinkError,
    },
    /// The spool directory could not be created.
    #[error("creating the spool {path}: {source}")]
    Spool {
        /// The directory.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The pipeline could not start.
    #[error(transparent)]
    Run(#[from] RunError),
}

/// Starts the onboard programme on `frames` and runs it to the end. `ready` is called once the
/// telemetry reader listens and the uplink is open (the sim prints `READY` then, so its autopilot
/// emulator starts only when it can be heard).
pub fn launch(
    l: Launch<'_>,
    frames: Box<dyn FrameSource>,
    ready: impl FnOnce(),
) -> Result<RunReport, LaunchError> {
    let detector = TractDetector::load(l.model, l.config.segmenter_config()).map_err(|source| {
        LaunchError::Model {
            path: l.model.display().to_string(),
            source,
        }
    })?;
    let shutdown = Arc::new(AtomicBool::new(false));
    let telemetry = SharedTelemetry::new(l.config.buffer_config());
    let system_id = l.config.telemetry.system_id;
    let component_id = l.config.telemetry.component_id;
    let _reader = spawn_mavlink_reader(
        l.telemetry,
        telemetry.clone(),
        shutdown.clone(),
        system_id,
        component_id,
    )?;
    let carrier = CarrierConfig::signed(system_id, component_id, l.key, l.link_id);
    let link = MavlinkLink::open(l.uplink, carrier).map_err(|source| LaunchError::Uplink {
        address: l.uplink.to_string(),
        source,
    })?;
    std::fs::create_dir_all(&l.spool_dir).map_err(|source| LaunchError::Spool {
        path: l.spool_dir.display().to_string(),
        source,
    })?;
    ready();
    let io = PipelineIo {
        frames,
        telemetry,
        detector: Box::new(detector),
        spool_dir: l.spool_dir.clone(),
    };
    let report = pipeline::run(l.config, io, link, shutdown.clone());
    shutdown.store(true, Ordering::Relaxed);
    Ok(report?)
}
