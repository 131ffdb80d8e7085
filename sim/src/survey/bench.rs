//! `sagscope-sim bench-accuracy`: the seeded accuracy and performance benchmark of issue 8. Each case is a
//! scenario with link settings and a target; each seed runs the whole survey through the real programs
//! (separate processes, signed UDP, the impaired link), prints the Table-7 table, an accuracy summary line
//! against the target, and the performance numbers of the same run (onboard keyframes per second per core,
//! link bits per second and per keyframe with the share of a 64 kbit/s radio, the ground's readout latency
//! and the whole-survey solve time). The run fails (non-zero exit) when any target is missed, saying by
//! how much.
//!
//! Cases (targets from the issue):
//! - `paper`: `scenarios/paper.toml`, 10 % burst loss; every span within ±0.5 %, mean |error| < 3 cm.
//! - `harsh`: `scenarios/harsh.toml` (attitude σ 0.5° with bias, 30 % burst loss, wind swing); ±1 %.
//! - `inclined`: `scenarios/inclined.toml`, 10 % burst loss; ±0.5 %.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};

use crate::survey::runner::{SurveyOptions, SurveyOutcome, load_scenario, run_survey};
use crate::survey::table::{Accuracy, accuracy, format_table};

/// 10 % mean loss in bursts of about four packets (Gilbert–Elliott), 40 ± 15 ms latency, 2 % reordering.
pub const LINK_10PCT_BURSTS: &[&str] = &[
    "link.burst={ p_good_to_bad = 0.03, p_bad_to_good = 0.25, loss_good = 0.005, loss_bad = 0.9 }",
    "link.latency_ms=40.0",
    "link.jitter_ms=15.0",
    "link.reorder=0.02",
];

/// The capacity of the radio the survey must fit, bits per second.
pub const RADIO_BPS: f64 = 64_000.0;

/// One benchmark case.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchCase {
    /// Short name (`paper`, `harsh`, `inclined`).
    pub name: &'static str,
    /// Scenario file, relative to the workspace root.
    pub scenario: &'static str,
    /// Overrides applied on top of the scenario.
    pub sets: Vec<String>,
    /// Every span × phase must be within this |error|, %.
    pub max_abs_error_pct: f64,
    /// Mean |error| must be below this, m (when given).
    pub max_mean_abs_error_m: Option<f64>,
}

/// The three cases.
pub fn cases() -> Vec<BenchCase> {
    let burst10: Vec<String> = LINK_10PCT_BURSTS.iter().map(|s| (*s).to_owned()).collect();
    vec![
        BenchCase {
            name: "paper",
            scenario: "scenarios/paper.toml",
            sets: burst10.clone(),
            max_abs_error_pct: 0.5,
            max_mean_abs_error_m: Some(0.03),
        },
        BenchCase {
            name: "harsh",
            scenario: "scenarios/harsh.toml",
            sets: Vec::new(),
            max_abs_error_pct: 1.0,
            max_mean_abs_error_m: None,
        },
        BenchCase {
            name: "inclined",
            scenario: "scenarios/inclined.toml",
            sets: burst10,
            max_abs_error_pct: 0.5,
            max_mean_abs_error_m: None,
        },
    ]
}

/// Arguments of `bench-accuracy`.
#[derive(clap::Args, Debug, Clone)]
pub struct BenchArgs {
    /// Cases to run, comma separated (paper, harsh, inclined).
    #[arg(long, value_delimiter = ',', default_value = "paper,harsh,inclined")]
    pub cases: Vec<String>,
    /// Seeds, comma separated; every case runs once per seed.
    #[arg(long, value_delimiter = ',', default_value = "1")]
    pub seeds: Vec<u64>,
    /// Extra overrides applied to every case (after the case's own).
    #[arg(long = "set")]
    pub sets: Vec<String>,
    /// The ONNX segmenter (default: the fp32 export, as for `survey`).
    #[arg(long, default_value = "models/spacer-seg-fp32.onnx")]
    pub model: PathBuf,
    /// Output folder (one sub-folder per case and seed).
    #[arg(long, default_value = "target/bench-accuracy")]
    pub out: PathBuf,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// How one run did against its case's targets.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// Accuracy of the run.
    pub accuracy: Accuracy,
    /// Human-readable misses (empty when every target is met).
    pub misses: Vec<String>,
}

/// Judge `acc` (of `expected` span × phase rows) against `case`.
pub fn judge(case: &BenchCase, acc: &Accuracy) -> Verdict {
    let mut misses = Vec::new();
    if acc.n_missing > 0 {
        misses.push(format!("{} span-phase(s) not measured", acc.n_missing));
    }
    if acc.max_abs_error_pct.is_nan() || acc.max_abs_error_pct > case.max_abs_error_pct {
        misses.push(format!(
            "max |error| {:.2} % > {:.2} % (by {:.2} points)",
            acc.max_abs_error_pct,
            case.max_abs_error_pct,
            acc.max_abs_error_pct - case.max_abs_error_pct
        ));
    }
    if let Some(m) = case.max_mean_abs_error_m
        && (acc.mean_abs_error_m.is_nan() || acc.mean_abs_error_m >= m)
    {
        misses.push(format!(
            "mean |error| {:.3} m ≥ {m:.3} m (by {:.3} m)",
            acc.mean_abs_error_m,
            acc.mean_abs_error_m - m
        ));
    }
    Verdict {
        accuracy: *acc,
        misses,
    }
}

/// The performance lines of one run.
pub fn performance(o: &SurveyOutcome) -> String {
    let mut s = String::new();
    let r = o.onboard_report.as_ref();
    let num = |k: &str| r.and_then(|r| r[k].as_f64());
    let keyframes = num("keyframes").unwrap_or(f64::NAN);
    let detect_s = num("detect_ns").unwrap_or(f64::NAN) / 1e9;
    let keyframe_s = num("keyframe_ns").unwrap_or(f64::NAN) / 1e9;
    let _ = writeln!(
        s,
        "  onboard: {keyframes:.0} keyframes of {} frames; segmentation {:.3} s/keyframe, whole keyframe {:.3} s \
         → {:.2} keyframes/s (the segmenter's threads as configured)",
        o.frames,
        detect_s / keyframes,
        keyframe_s / keyframes,
        keyframes / keyframe_s
    );
    let up_bits = o.link.up_bytes as f64 * 8.0;
    let down_bits = o.link.down_bytes as f64 * 8.0;
    let up_bps = up_bits / o.flight_s;
    let _ = writeln!(
        s,
        "  link (signed MAVLink bytes): up {:.0} B in {} datagrams, {:.0} bit/keyframe, {:.0} bit/s over the {:.0} s \
         flight = {:.1} % of {:.0} kbit/s; down (acks) {:.0} bit/s",
        o.link.up_bytes,
        o.link.up_datagrams,
        up_bits / keyframes,
        up_bps,
        o.flight_s,
        100.0 * up_bps / RADIO_BPS,
        RADIO_BPS / 1000.0,
        down_bits / o.flight_s
    );
    let _ = writeln!(
        s,
        "  ground: readout {} s after the last frame; whole-survey solve {} s; {} live solves; run {:.1} s wall",
        o.readout_latency_s()
            .map_or_else(|| "—".to_owned(), |v| format!("{v:.2}")),
        o.last_solve_s()
            .map_or_else(|| "—".to_owned(), |v| format!("{v:.3}")),
        o.solved.len(),
        o.wall_s
    );
    s
}

/// Runs one case for one seed and prints its table, summary and performance; returns the verdict.
pub fn run_case(
    case: &BenchCase,
    seed: u64,
    root: &Path,
    args: &BenchArgs,
    exe: &Path,
) -> Result<Verdict> {
    let scenario = root.join(case.scenario);
    let mut sets = case.sets.clone();
    sets.extend(args.sets.iter().cloned());
    let s = load_scenario(&scenario, &sets, Some(seed))?;
    let expected: usize = crate::world::World::build(&s)?
        .spans
        .iter()
        .map(|sp| sp.phases.len())
        .sum();
    let opts = SurveyOptions {
        scenario,
        out: args.out.join(format!("{}-seed{seed}", case.name)),
        seed: Some(seed),
        sets,
        model: args.model.clone(),
        exe: exe.to_path_buf(),
        restart_ground_at_frame: None,
        progress: !args.quiet,
    };
    let o = run_survey(&opts).with_context(|| format!("{} seed {seed}", case.name))?;
    let v = judge(case, &accuracy(&o.spans, expected));
    println!(
        "\n== {} seed {seed} ==\n{}",
        case.name,
        format_table(&o.spans)
    );
    println!(
        "{} seed {seed}: {} of {expected} span-phases, max |error| {:.2} % (target ±{:.2} %), mean |error| {:.3} m{}: {}",
        case.name,
        v.accuracy.n_measured,
        v.accuracy.max_abs_error_pct,
        case.max_abs_error_pct,
        v.accuracy.mean_abs_error_m,
        case.max_mean_abs_error_m
            .map_or_else(String::new, |m| format!(" (target < {m:.3} m)")),
        if v.misses.is_empty() {
            "PASS".to_owned()
        } else {
            format!("MISS — {}", v.misses.join("; "))
        }
    );
    print!("{}", performance(&o));
    Ok(v)
}

/// The `bench-accuracy` subcommand; `Ok(false)` when a target was missed.
pub fn main_with(args: &BenchArgs) -> Result<bool> {
    let exe = std::env::current_exe().context("locating this program")?;
    let root = std::env::current_dir()?;
    let all = cases();
    let mut ok = true;
    let mut summary = Vec::new();
    for name in &args.cases {
        let case = all
            .iter()
            .find(|c| c.name == name.trim())
            .with_context(|| format!("unknown case {name:?} (paper, harsh, inclined)"))?;
        for &seed in &args.seeds {
            let t0 = std::time::Instant::now();
            match run_case(case, seed, &root, args, &exe) {
                Ok(v) => {
                    ok &= v.misses.is_empty();
                    summary.push(format!(
                        "{:>9} seed {seed:>3}: max |err| {:>7.2} %  mean |err| {:>6.3} m  {:>6.0} s  {}",
                        case.name,
                        v.accuracy.max_abs_error_pct,
                        v.accuracy.mean_abs_error_m,
                        t0.elapsed().as_secs_f64(),
                        if v.misses.is_empty() {
                            "PASS".to_owned()
                        } else {
                            format!("MISS: {}", v.misses.join("; "))
                        }
                    ));
                }
                Err(e) => {
                    ok = false;
                    summary.push(format!(
                        "{:>9} seed {seed:>3}: FAILED TO RUN: {e:#}",
                        case.name
                    ));
                }
            }
        }
    }
    println!("\n== summary ==");
    for l in &summary {
        println!("{l}");
    }
    println!(
        "{}",
        if ok {
            "all targets met"
        } else {
            "TARGETS MISSED"
        }
    );
    Ok(ok)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn acc(max_pct: f64, mean_m: f64, missing: usize) -> Accuracy {
        Accuracy {
            n_measured: 10 - missing,
            n_missing: missing,
            mean_abs_error_m: mean_m,
            max_abs_error_pct: max_pct,
        }
    }

    #[test]
    fn targets_are_judged_with_the_margin() {
        let paper = &cases()[0];
        assert!(judge(paper, &acc(0.4, 0.02, 0)).misses.is_empty());
        let v = judge(paper, &acc(0.75, 0.035, 1));
        assert_eq!(v.misses.len(), 3, "{:?}", v.misses);
        assert!(v.misses[1].contains("by 0.25 points"), "{:?}", v.misses);
        assert!(v.misses[2].contains("by 0.005 m"), "{:?}", v.misses);
        // NaN (nothing measured) is a miss, not a pass.
        assert_eq!(judge(paper, &acc(f64::NAN, f64::NAN, 10)).misses.len(), 3);
        let harsh = &cases()[1];
        assert!(judge(harsh, &acc(0.9, 0.2, 0)).misses.is_empty());
    }

    #[test]
    fn every_case_scenario_loads_with_its_overrides() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        for c in cases() {
            let s = load_scenario(&root.join(c.scenario), &c.sets, Some(1))
                .unwrap_or_else(|e| panic!("{}: {e:#}", c.name));
            assert!(s.link.burst.is_some(), "{}: no burst loss", c.name);
        }
    }
}
