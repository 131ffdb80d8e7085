//! `sagscope-sim ground serve …`: the ground program, reached by re-executing the sim binary. The
//! arguments are those of contract 6 (`sagscope-ground serve`); the work is the companion library's
//! [`service::run`] with its [`PipelineSolver`], then one final solve of every stored session and the
//! reports ([`report::write_all`]: `report.json`, `spans.csv`, GeoJSON, SVG profiles, `poses.csv`) in `--out`.
//!
//! The service stops when `stop` is set; as a subcommand that happens when stdin reaches end-of-file (the
//! survey runner closes it), so the stop is clean and portable. A `kill -9` instead loses nothing that was
//! acknowledged (the store commits before it acknowledges); a restart on the same `--db` continues.
//! Each published solution prints `SOLVED <n_spans> <n_keyframes> <solve wall s>` on stdout (the runner's
//! progress bar and its readout-latency and solve-time measurements).

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use anyhow::{Context, Result};
use sagscope_companion::config::GroundSettings;
use sagscope_companion::ingest::pipeline::{PipelineSolver, ReferenceSags, span_reports};
use sagscope_companion::ingest::solver::{SessionSolution, SurveySolver};
use sagscope_companion::ledger::TowerLedger;
use sagscope_companion::replay::replay;
use sagscope_companion::report::{self, ReportPaths, SurveyReport};
use sagscope_companion::service::{self, ServiceConfig, SolutionSink, unix_now_ms};
use sagscope_protocol::carrier::{CarrierConfig, SigningKey};
use sagscope_protocol::link::UdpLink;

/// MAVLink identity of the ground station.
pub const GROUND_SYSTEM_ID: u8 = 255;
/// MAVLink component of the ground station.
pub const GROUND_COMPONENT_ID: u8 = 190;

/// Arguments of `ground serve` (contract 6).
#[derive(clap::Args, Debug, Clone)]
pub struct GroundArgs {
    /// Where the onboard's packets arrive (`udpin:127.0.0.1:PORT`).
    #[arg(long)]
    pub listen: String,
    /// 32-byte signing key in a hex file.
    #[arg(long)]
    pub key_file: PathBuf,
    /// SQLite store.
    #[arg(long)]
    pub db: PathBuf,
    /// Tower ledger (contract 1).
    #[arg(long)]
    pub towers: PathBuf,
    /// Ground model points (contract 2).
    #[arg(long)]
    pub terrain: Option<PathBuf>,
    /// Reference sags (contract 3), for the error columns.
    #[arg(long)]
    pub truth: Option<PathBuf>,
    /// Ground settings (TOML).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Report folder.
    #[arg(long)]
    pub out: PathBuf,
}

/// What `ground serve` produced.
#[derive(Debug)]
pub struct GroundOutcome {
    /// Final solutions, one per session.
    pub solutions: Vec<SessionSolution>,
    /// Files written (of the last session).
    pub paths: Option<ReportPaths>,
    /// Solve failures of the final solve.
    pub failures: Vec<String>,
}

/// Reference sags from a `truth.json` (contract 3).
pub fn reference_sags(truth_json: &str) -> Result<ReferenceSags> {
    let v: serde_json::Value =
        serde_json::from_str(truth_json).context("truth.json is not JSON")?;
    let mut out = BTreeMap::new();
    for span in v["spans"].as_array().into_iter().flatten() {
        let Some(index) = span["span"].as_u64() else {
            continue;
        };
        for phase in span["phases"].as_array().into_iter().flatten() {
            if let (Some(name), Some(sag)) = (phase["phase"].as_str(), phase["sag_m"].as_f64()) {
                out.insert((u32::try_from(index)?, name.to_owned()), sag);
            }
        }
    }
    Ok(out)
}

fn read(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))
}

/// The solver of the ground from its arguments.
pub fn solver(args: &GroundArgs) -> Result<PipelineSolver> {
    let settings = match &args.config {
        Some(p) => GroundSettings::from_file(p)?,
        None => GroundSettings::default(),
    };
    let ledger = TowerLedger::parse(&read(&args.towers)?)?;
    let terrain_csv = args.terrain.as_deref().map(read).transpose()?;
    let reference = match &args.truth {
        Some(p) => reference_sags(&read(p)?)?,
        None => BTreeMap::new(),
    };
    Ok(PipelineSolver {
        ledger,
        terrain_csv,
        reference,
        solve: settings.solve.to_config(),
        span: settings.span.clone(),
        curves: settings.curves,
        settings_json: serde_json::to_value(&settings)?,
    })
}

struct PrintSink;

impl SolutionSink for PrintSink {
    fn publish(&mut self, solution: &SessionSolution) {
        let mut out = std::io::stdout().lock();
        let wall_s = solution.outcome.summary["wall_time_s"]
            .as_f64()
            .unwrap_or(f64::NAN);
        let _ = writeln!(
            out,
            "SOLVED {} {} {wall_s:.4}",
            solution.outcome.spans.len(),
            solution.n_keyframes
        );
        let _ = out.flush();
    }
}

/// Serves until `stop` is set, then solves every session once more and writes the reports.
pub fn run_ground(args: &GroundArgs, stop: Arc<AtomicBool>) -> Result<GroundOutcome> {
    let key = SigningKey::from_file(&args.key_file)
        .with_context(|| format!("reading the key {}", args.key_file.display()))?;
    let carrier = CarrierConfig::signed(GROUND_SYSTEM_ID, GROUND_COMPONENT_ID, key, 0);
    let mut solver = solver(args)?;
    if let Some(dir) = args.db.parent() {
        std::fs::create_dir_all(dir)?;
    }
    let config = ServiceConfig::new(carrier.clone(), args.db.clone());
    let runtime = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?;
    let live_solver: Box<dyn SurveySolver> = Box::new(solver.clone());
    let sink: Box<dyn SolutionSink> = Box::new(PrintSink);
    runtime.block_on(async {
        let link = UdpLink::open_str(&args.listen)
            .await
            .with_context(|| format!("opening {}", args.listen))?;
        let shutdown = async {
            while !stop.load(Ordering::Relaxed) {
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        };
        service::run(config, link, Some(live_solver), Some(sink), shutdown)
            .await
            .context("ground service")
    })?;
    let outcome =
        replay(&args.db, &args.db, carrier, &mut solver, unix_now_ms()).context("final solve")?;
    let mut paths = None;
    if let Some(last) = outcome.solutions.last() {
        let spans = span_reports(&last.outcome.spans);
        let rep = SurveyReport::new(
            Some(format!("{}", last.session.header.session_uid)),
            Some(last.session.header.origin),
            spans,
        );
        paths = Some(report::write_all(&args.out, &rep, &last.outcome.poses)?);
    }
    Ok(GroundOutcome {
        solutions: outcome.solutions,
        paths,
        failures: outcome.failures,
    })
}

/// The `ground serve` subcommand: stops at end-of-file on stdin.
pub fn main_with(args: &GroundArgs) -> Result<()> {
    let stop = Arc::new(AtomicBool::new(false));
    let flag = stop.clone();
    std::thread::spawn(move || {
        let mut sink = Vec::new();
        let _ = std::io::Read::read_to_end(&mut std::io::stdin(), &mut sink);
        flag.store(true, Ordering::Relaxed);
    });
    let outcome = run_ground(args, stop)?;
    for f in &outcome.failures {
        eprintln!("ground: solve failed: {f}");
    }
    if let Some(p) = &outcome.paths {
        let mut out = std::io::stdout().lock();
        writeln!(out, "REPORTS {}", p.csv.display())?;
    }
    Ok(())
}
