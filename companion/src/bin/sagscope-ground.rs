//! `sagscope-ground`: the ground station binary (thin: arguments, tracing, then the library).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand};
use sagscope_companion::config::GroundSettings;
use sagscope_companion::ingest::pipeline::{PipelineSolver, ReferenceSags, span_reports};
use sagscope_companion::ingest::solver::SessionSolution;
use sagscope_companion::ingest::transport::GroundAddress;
use sagscope_companion::ledger::TowerLedger;
use sagscope_companion::readout::gcs::GcsSender;
use sagscope_companion::readout::table::{LiveTable, SpanProgress};
use sagscope_companion::report::{SurveyReport, write_all};
use sagscope_companion::service::{ServiceConfig, SolutionSink, run, unix_now_ms};
use sagscope_protocol::carrier::{CarrierConfig, SigningKey};

#[derive(Parser)]
#[command(name = "sagscope-ground", version, about = "sagscope ground station")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Receive, store and solve live.
    Serve(ServeArgs),
    /// Re-solve a recorded survey from the ground database or a raw MAVLink capture.
    Replay(ReplayArgs),
    /// Solve a BAL bundle-adjustment problem and print its report.
    Bal {
        /// BAL problem file.
        file: PathBuf,
    },
}

#[derive(Args)]
struct SolveArgs {
    /// Tower ledger (CSV or GeoJSON, contract 1); without it nothing is solved.
    #[arg(long)]
    towers: Option<PathBuf>,
    /// Ground model points (terrain.csv) for clearance.
    #[arg(long)]
    terrain: Option<PathBuf>,
    /// The sim's truth.json: reference sags for the error columns.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Settings file (TOML, see the config module).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Reports (report.json, spans.csv, spans.geojson, profiles, poses.csv) go here.
    #[arg(long)]
    out: PathBuf,
}

#[derive(Args)]
struct ServeArgs {
    /// `udpin:HOST:PORT` (listen; several vehicles may send there), `udpout:HOST:PORT` or
    /// `serial:PATH[:BAUD]` (e.g. `serial:/dev/ttyUSB0:57600`).
    #[arg(long)]
    listen: String,
    /// 64 hex digits: the MAVLink 2 signing key.
    #[arg(long)]
    key_file: PathBuf,
    /// The SQLite database (created if missing).
    #[arg(long)]
    db: PathBuf,
    /// `udpout:HOST:PORT` of a GCS for NAMED_VALUE_FLOAT sag readouts.
    #[arg(long)]
    gcs: Option<String>,
    /// Record every received frame to this tlog-style capture file.
    #[arg(long)]
    capture: Option<PathBuf>,
    #[command(flatten)]
    solve: SolveArgs,
}

#[derive(Args)]
struct ReplayArgs {
    /// A ground database or a raw MAVLink capture (8-byte big-endian µs + frame per record).
    input: PathBuf,
    /// Signing key of the capture (needed for a capture, ignored for a database).
    #[arg(long)]
    key_file: Option<PathBuf>,
    /// Database to build from a capture (default OUT/replay.db).
    #[arg(long)]
    db: Option<PathBuf>,
    #[command(flatten)]
    solve: SolveArgs,
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .init();
    match Cli::parse().command {
        Command::Serve(args) => serve(args),
        Command::Replay(args) => replay(args),
        Command::Bal { file } => {
            let report = sagscope_companion::bal::solve_file(&file, &Default::default())
                .with_context(|| format!("solving {}", file.display()))?;
            println!("{report}");
            Ok(())
        }
    }
}

fn settings(args: &SolveArgs) -> Result<GroundSettings> {
    match &args.config {
        Some(path) => {
            GroundSettings::from_file(path).with_context(|| format!("settings {}", path.display()))
        }
        None => Ok(GroundSettings::default()),
    }
}

fn pipeline(args: &SolveArgs, settings: &GroundSettings) -> Result<Option<PipelineSolver>> {
    let Some(towers) = &args.towers else {
        return Ok(None);
    };
    let text =
        std::fs::read_to_string(towers).with_context(|| format!("reading {}", towers.display()))?;
    let ledger =
        TowerLedger::parse(&text).with_context(|| format!("tower ledger {}", towers.display()))?;
    let terrain_csv = match &args.terrain {
        Some(p) => {
            Some(std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?)
        }
        None => None,
    };
    let reference = match &args.truth {
        Some(p) => reference_sags(p)?,
        None => ReferenceSags::new(),
    };
    Ok(Some(PipelineSolver {
        ledger,
        terrain_csv,
        reference,
        solve: settings.solve.to_config(),
        span: settings.span.clone(),
        curves: settings.curves,
        settings_json: serde_json::json!({"solve": settings.solve, "span": settings.span, "curves": settings.curves}),
    }))
}

/// Reference sags from truth.json (contract 3): `spans[].{span, phases[].{phase, sag_m}}`; other layouts are
/// read as far as they match.
fn reference_sags(path: &Path) -> Result<ReferenceSags> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let mut out = ReferenceSags::new();
    for span in value["spans"].as_array().into_iter().flatten() {
        let Some(n) = span["span"].as_u64().and_then(|n| u32::try_from(n).ok()) else {
            continue;
        };
        for phase in span["phases"].as_array().into_iter().flatten() {
            if let (Some(name), Some(sag)) = (phase["phase"].as_str(), phase["sag_m"].as_f64()) {
                out.insert((n, name.to_owned()), sag);
            }
        }
    }
    Ok(out)
}

fn carrier_config(key: SigningKey, settings: &GroundSettings) -> CarrierConfig {
    CarrierConfig::signed(
        settings.service.system_id,
        settings.service.component_id,
        key,
        0,
    )
}

/// Terminal table and GCS readout of live solutions.
struct LiveSink {
    table: LiveTable<std::io::Stdout>,
    gcs: Option<GcsSender>,
}

impl SolutionSink for LiveSink {
    fn publish(&mut self, solution: &SessionSolution) {
        let reports = span_reports(&solution.outcome.spans);
        let rows: Vec<SpanProgress> = reports
            .iter()
            .map(|r| {
                SpanProgress::from_result(r.span, &r.phase, &r.from_tower, &r.to_tower, &r.result)
            })
            .collect();
        if let Err(e) = self.table.update(&rows) {
            tracing::warn!("terminal table: {e}");
        }
        if let Some(gcs) = self.gcs.as_mut() {
            for r in &reports {
                if let Some(sag_m) = r.result.sag_m
                    && let Err(e) = gcs.send_sag(r.span, Some(&r.phase), sag_m)
                {
                    tracing::warn!("gcs readout: {e}");
                }
            }
        }
    }
}

fn write_reports(out: &Path, solutions: &[SessionSolution]) -> Result<()> {
    // The newest solution per session; one session writes straight into OUT, several into subfolders.
    let mut latest: std::collections::BTreeMap<i64, &SessionSolution> = Default::default();
    for s in solutions {
        latest.insert(s.session.id, s);
    }
    let several = latest.len() > 1;
    for s in latest.values() {
        let key = s.session.key;
        let dir = if several {
            out.join(format!("sys{}_session{}", key.system_id, key.session_uid))
        } else {
            out.to_owned()
        };
        let report = SurveyReport::new(
            Some(format!(
                "system {} session {}",
                key.system_id, key.session_uid
            )),
            Some(s.session.header.origin),
            span_reports(&s.outcome.spans),
        );
        write_all(&dir, &report, &s.outcome.poses)
            .with_context(|| format!("writing reports to {}", dir.display()))?;
        tracing::info!("reports written to {}", dir.display());
    }
    Ok(())
}

fn serve(args: ServeArgs) -> Result<()> {
    let settings = settings(&args.solve)?;
    let key = SigningKey::from_file(&args.key_file).context("signing key")?;
    let mut config = ServiceConfig::new(carrier_config(key, &settings), args.db.clone());
    let s = &settings.service;
    config.durability = s.durability;
    config.batch_max_messages = s.batch_max_messages;
    config.batch_max_delay = std::time::Duration::from_millis(s.batch_max_delay_ms);
    config.feedback_tick = std::time::Duration::from_millis(s.feedback_tick_ms);
    config.solve_interval = std::time::Duration::from_secs_f64(s.solve_interval_s);
    config.capture = args.capture.clone();
    let solver = pipeline(&args.solve, &settings)?;
    let gcs = match &args.gcs {
        Some(endpoint) => Some(
            GcsSender::connect(endpoint, s.system_id, s.component_id).context("gcs endpoint")?,
        ),
        None => None,
    };
    let sink = LiveSink {
        table: LiveTable::stdout(),
        gcs,
    };
    let runtime = tokio::runtime::Runtime::new().context("tokio runtime")?;
    let report = runtime.block_on(async {
        let link = GroundAddress::parse(&args.listen)
            .with_context(|| format!("--listen {}", args.listen))?
            .open()
            .await?;
        tracing::info!("listening on {}", args.listen);
        let shutdown = async {
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            tokio::select! {
                _ = tokio::signal::ctrl_c() => {}
                _ = async { match term.as_mut() { Some(t) => { t.recv().await; } None => std::future::pending().await } } => {}
            }
        };
        run(
            config,
            link,
            solver.map(|s| Box::new(s) as Box<dyn sagscope_companion::ingest::solver::SurveySolver>),
            Some(Box::new(sink)),
            shutdown,
        )
        .await
        .context("ground service")
    })?;
    tracing::info!(
        ingest = ?report.ingest,
        carrier = ?report.carrier,
        solutions = report.solutions.len(),
        solve_failures = report.solve_failures,
        "stopped"
    );
    write_reports(&args.solve.out, &report.solutions)
}

fn replay(args: ReplayArgs) -> Result<()> {
    let settings = settings(&args.solve)?;
    let Some(mut solver) = pipeline(&args.solve, &settings)? else {
        bail!("replay needs --towers");
    };
    std::fs::create_dir_all(&args.solve.out)
        .with_context(|| format!("creating {}", args.solve.out.display()))?;
    let db = args
        .db
        .clone()
        .unwrap_or_else(|| args.solve.out.join("replay.db"));
    let carrier = match &args.key_file {
        Some(p) => carrier_config(SigningKey::from_file(p).context("signing key")?, &settings),
        None => {
            let mut c = carrier_config(SigningKey([0; 32]), &settings);
            c.key = None;
            c
        }
    };
    let outcome =
        sagscope_companion::replay::replay(&args.input, &db, carrier, &mut solver, unix_now_ms())
            .with_context(|| format!("replaying {}", args.input.display()))?;
    if let Some(c) = &outcome.capture {
        println!("records: {}", c.records);
        println!("committed: {}", c.ingest.committed);
        println!("rejected_unsigned: {}", c.carrier.unsigned_rejected);
        println!("rejected_bad_signature: {}", c.carrier.bad_signature);
        if let Some(tail) = &c.damaged_tail {
            println!("damaged_tail: {tail}");
        }
    }
    println!("sessions_solved: {}", outcome.solutions.len());
    for f in &outcome.failures {
        println!("failure: {f}");
    }
    write_reports(&args.solve.out, &outcome.solutions)
}
