//! `sagscope-sim`: the synthetic survey from the command line.
//!
//! Subcommands: `world` (towers.csv, terrain.csv, truth.json), `render` (survey frames with per-frame truth),
//! `dataset` (training tiles + masks + COCO), `autopilot` (MAVLink telemetry to UDP or a file), `link` (an
//! impaired UDP-to-UDP forwarder).

use std::io::Write;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use mavlink::Message as _;
use sagscope_sim::cli;
use sagscope_sim::dataset::Split;

#[derive(Parser, Debug)]
#[command(name = "sagscope-sim", version, about = "sagscope synthetic survey")]
struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Write the cross-team world files: towers.csv, terrain.csv, truth.json.
    World {
        /// Scenario TOML.
        scenario: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
    },
    /// Render survey frames (PNG) with per-frame ground truth and frames.csv.
    Render {
        /// Scenario TOML.
        scenario: PathBuf,
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// First frame index.
        #[arg(long, default_value_t = 0)]
        first: usize,
        /// Number of frames (default: the whole flight).
        #[arg(long)]
        count: Option<usize>,
        /// Render every k-th frame only.
        #[arg(long, default_value_t = 1)]
        every: usize,
        /// Also write the class mask of each frame.
        #[arg(long)]
        masks: bool,
    },
    /// Export training tiles: PNG images, mask PNGs (class ids) and COCO instance JSON.
    Dataset {
        /// Output directory.
        #[arg(long)]
        out: PathBuf,
        /// Number of tiles.
        #[arg(long, default_value_t = 1000)]
        count: usize,
        /// Tile side in pixels.
        #[arg(long, default_value_t = 256)]
        tile: u32,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Split (the test split uses other seeds and, by default, other land covers).
        #[arg(long, value_enum, default_value_t = Split::Train)]
        split: Split,
        /// Land covers, comma separated (grass, crops, forest, road, water, houses, soil, gravel, snow, wetland).
        #[arg(long, value_delimiter = ',')]
        backgrounds: Vec<String>,
        /// Tiles per randomised world.
        #[arg(long, default_value_t = 8)]
        tiles_per_world: usize,
        /// Directory of photo textures (PNG/JPEG, e.g. from `training/textures.py`) used as extra land cover
        /// with random scale, rotation and colour jitter; off by default.
        #[arg(long)]
        textures: Option<PathBuf>,
    },
    /// Emit the autopilot's MAVLink 2 telemetry of a scenario.
    Autopilot {
        /// Scenario TOML.
        scenario: PathBuf,
        /// UDP destination, `udpout:HOST:PORT`.
        #[arg(long)]
        udpout: Option<String>,
        /// Raw MAVLink byte stream file instead of UDP.
        #[arg(long)]
        file: Option<PathBuf>,
        /// CSV of the true state at every GLOBAL_POSITION_INT time.
        #[arg(long)]
        truth: Option<PathBuf>,
        /// Seconds of flight to emit (default: the whole flight).
        #[arg(long)]
        seconds: Option<f64>,
        /// Real-time factor for UDP pacing (0 = as fast as possible).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
    },
    /// Run a whole simulated survey end to end (onboard, impaired link, ground as separate processes).
    Survey(SurveyCli),
    /// The accuracy and performance benchmark: paper, harsh and inclined surveys over seeds, against the
    /// issue's targets (non-zero exit when one is missed).
    BenchAccuracy(sagscope_sim::survey::bench::BenchArgs),
    /// The onboard program (what the survey runs; same arguments as `sagscope-onboard`).
    #[command(hide = true)]
    Onboard(sagscope_sim::survey::onboard::OnboardArgs),
    /// The ground program (what the survey runs; same arguments as `sagscope-ground`).
    #[command(hide = true, subcommand)]
    Ground(GroundCommand),
    /// Forward UDP datagrams both ways through an impaired link.
    Link {
        /// Where the sender sends to, `udpin:HOST:PORT`.
        #[arg(long)]
        listen: String,
        /// Where to forward to, `udpout:HOST:PORT`.
        #[arg(long)]
        forward: String,
        /// Scenario TOML whose [link] table to use (or none: perfect link).
        #[arg(long)]
        scenario: Option<PathBuf>,
        /// Seed.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Stop after this many seconds (default: run until killed).
        #[arg(long)]
        seconds: Option<f64>,
    },
}

/// `ground` subcommands.
#[derive(Subcommand, Debug)]
enum GroundCommand {
    /// Receive, store, solve; reports at the end (stops at end-of-file on stdin).
    Serve(sagscope_sim::survey::ground::GroundArgs),
}

/// Arguments of `survey`.
#[derive(clap::Args, Debug)]
struct SurveyCli {
    /// Scenario TOML.
    scenario: PathBuf,
    /// Output folder (default `target/survey/<scenario name>`).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Seed for every random choice (default: the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Scenario override `key.path=value` (repeatable), e.g. `--set flight.altitude_m=50`.
    #[arg(long = "set")]
    sets: Vec<String>,
    /// The ONNX segmenter. Default: the fp32 export of the shipped model, which tract 0.23 (with
    /// the vendored patches) runs 1.1–1.2× faster than the int8 file on AVX2 without VNNI
    /// (`models/README.md`); pass `--model models/spacer-seg-int8.onnx` for the quantized one.
    #[arg(long, default_value = "models/spacer-seg-fp32.onnx")]
    model: PathBuf,
    /// Kill the ground after this many frames and start it again (restart test).
    #[arg(long, hide = true)]
    restart_ground_at_frame: Option<usize>,
    /// No progress bars.
    #[arg(long)]
    quiet: bool,
}

/// Where the autopilot subcommand writes its MAVLink bytes.
type TelemetrySink = Box<dyn FnMut(&[u8]) -> Result<()>>;

fn survey(a: SurveyCli) -> Result<()> {
    use sagscope_sim::survey::{runner, table};
    let s = runner::load_scenario(&a.scenario, &a.sets, a.seed)?;
    let out = a
        .out
        .unwrap_or_else(|| PathBuf::from("target/survey").join(&s.name));
    let opts = runner::SurveyOptions {
        scenario: a.scenario,
        out: out.clone(),
        seed: a.seed,
        sets: a.sets,
        model: a.model,
        exe: std::env::current_exe().context("locating this program")?,
        restart_ground_at_frame: a.restart_ground_at_frame,
        progress: !a.quiet,
    };
    let o = runner::run_survey(&opts)?;
    println!("\n{}", table::format_table(&o.spans));
    let expected: usize = sagscope_sim::world::World::build(&s)?
        .spans
        .iter()
        .map(|sp| sp.phases.len())
        .sum();
    let acc = table::accuracy(&o.spans, expected);
    println!(
        "{}: {} of {expected} span-phases measured, mean |error| {:.3} m, max |error| {:.2} %, {} frames in {:.1} s",
        s.name, acc.n_measured, acc.mean_abs_error_m, acc.max_abs_error_pct, o.frames, o.wall_s
    );
    println!(
        "reports in {} (spans.csv: {})",
        out.display(),
        o.spans_csv.display()
    );
    Ok(())
}

fn main() -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(tracing_subscriber::EnvFilter::from_default_env())
        .with_writer(std::io::stderr)
        .init();
    let args = Args::parse();
    match args.command {
        Command::World { scenario, out } => {
            let s = cli::load(&scenario)?;
            let world = sagscope_sim::world::World::build(&s).context("building the world")?;
            sagscope_sim::ledger::write_world(
                &world,
                &s.name,
                s.terrain.grid_step_m,
                s.terrain.corridor_half_width_m,
                &out,
            )?;
            eprintln!(
                "wrote towers.csv, terrain.csv, truth.json to {}",
                out.display()
            );
        }
        Command::Render {
            scenario,
            out,
            first,
            count,
            every,
            masks,
        } => {
            let s = cli::load(&scenario)?;
            let stats = cli::render_survey(&s, &out, first, count, every.max(1), masks)?;
            eprintln!("{stats}");
        }
        Command::Dataset {
            out,
            count,
            tile,
            seed,
            split,
            backgrounds,
            tiles_per_world,
            textures,
        } => {
            let mut covers = Vec::new();
            for b in &backgrounds {
                match sagscope_sim::render::background::Cover::from_name(b.trim()) {
                    Some(c) => covers.push(c),
                    None => bail!("unknown background {b:?}"),
                }
            }
            let cfg = sagscope_sim::dataset::DatasetConfig {
                out: out.clone(),
                count,
                tile,
                seed,
                split,
                covers,
                tiles_per_world,
                textures,
            };
            let t0 = std::time::Instant::now();
            let (n, ann) = sagscope_sim::dataset::export(&cfg)?;
            let dt = t0.elapsed().as_secs_f64();
            eprintln!(
                "wrote {n} tiles ({ann} spacer annotations) to {} in {dt:.1} s ({:.1} tiles/s)",
                out.display(),
                n as f64 / dt
            );
        }
        Command::Autopilot {
            scenario,
            udpout,
            file,
            truth,
            seconds,
            speed,
        } => {
            let s = cli::load(&scenario)?;
            let mut ap = cli::autopilot(&s)?;
            let dur = seconds.unwrap_or(ap.trajectory().duration_s());
            let end_us = s.flight.start_time_us + (dur * 1e6) as u64;
            let mut sink: TelemetrySink = match (udpout, file) {
                (Some(addr), None) => {
                    let target = cli::parse_endpoint(&addr, "udpout")?;
                    let sock = std::net::UdpSocket::bind("0.0.0.0:0")?;
                    Box::new(move |b: &[u8]| {
                        sock.send_to(b, target)
                            .map(|_| ())
                            .context("sending telemetry")
                    })
                }
                (None, Some(path)) => {
                    let mut f = std::io::BufWriter::new(std::fs::File::create(&path)?);
                    Box::new(move |b: &[u8]| f.write_all(b).context("writing telemetry"))
                }
                _ => bail!("give exactly one of --udpout and --file"),
            };
            let mut truth_out = match truth {
                Some(p) => Some(std::io::BufWriter::new(std::fs::File::create(&p)?)),
                None => None,
            };
            if let Some(t) = truth_out.as_mut() {
                writeln!(t, "{}", cli::TRUTH_HEADER)?;
            }
            let wall0 = std::time::Instant::now();
            loop {
                let next = ap.next_time_us();
                if next > end_us {
                    break;
                }
                if speed > 0.0 {
                    let due = (next - s.flight.start_time_us) as f64 / 1e6 / speed;
                    let now = wall0.elapsed().as_secs_f64();
                    if due > now {
                        std::thread::sleep(std::time::Duration::from_secs_f64(due - now));
                    }
                }
                for m in ap.emit_until(next) {
                    sink(&m.to_bytes())?;
                    if let Some(t) = truth_out.as_mut()
                        && m.message.message_name() == "GLOBAL_POSITION_INT"
                    {
                        writeln!(t, "{}", cli::truth_row(&ap, m.time_us))?;
                    }
                }
            }
            drop(sink);
        }
        Command::Survey(a) => survey(a)?,
        Command::BenchAccuracy(a) => {
            if !sagscope_sim::survey::bench::main_with(&a)? {
                std::process::exit(1);
            }
        }
        Command::Onboard(a) => sagscope_sim::survey::onboard::main_with(&a)?,
        Command::Ground(GroundCommand::Serve(a)) => sagscope_sim::survey::ground::main_with(&a)?,
        Command::Link {
            listen,
            forward,
            scenario,
            seed,
            seconds,
        } => {
            let cfg = match scenario {
                Some(p) => cli::load(&p)?.link,
                None => Default::default(),
            };
            let listen = cli::parse_endpoint(&listen, "udpin")?;
            let forward = cli::parse_endpoint(&forward, "udpout")?;
            let counters = sagscope_sim::forwarder::run(listen, forward, cfg, seed, seconds)?;
            eprintln!("{}", serde_json::to_string(&counters)?);
        }
    }
    Ok(())
}
