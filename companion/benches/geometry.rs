//! Geometry benchmark (harness = false, prints one table): the bundle adjuster on BAL problem-49-7776 beside
//! Ceres Solver's result for the same problem, and on the paper scenario (seeded synthetic survey from
//! `tests/geometry_scene`: five 380 m spans, two phases, 70 spacers, two passes; keyframes every 4.75 m
//! (802 in all) and every 9.5 m (402 in all, the paper's ≈400)), plus the
//! whole survey solve (association + triangulation + two adjustments with covariances) on that scenario.
//! Wall times are the median of 3 runs, one thread.
//! Run with `cargo bench -p sagscope-companion --bench geometry`.
//!
//! The paper-scenario adjustment is the survey solve's problem rebuilt here from its associated tracks:
//! keyframe poses start at the reported (attitude-biased) priors, spacers at their triangulation from those
//! priors, observations are the raw centroids; model, loss and options are the survey solve's defaults.

#[path = "../tests/geometry_scene/mod.rs"]
mod geometry_scene;

use std::path::PathBuf;
use std::time::Instant;

use sagscope_companion::ba::survey::{SurveyCamera, SurveyGlobal, SurveyModel};
use sagscope_companion::ba::{BundleState, Observation, RobustLoss, SolverOptions, solve};
use sagscope_companion::bal::{BalOptions, BalProblem, solve_problem};
use sagscope_companion::geometry::Pose;
use sagscope_companion::solve::{
    LossKind, SolveConfig, SurveyInput, SurveySolution, adjustment_model, solve_survey,
};
use sagscope_companion::triangulate::{TriangulationGates, View, triangulate};

const RUNS: usize = 3;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

struct Row {
    problem: String,
    cameras: usize,
    points: usize,
    observations: usize,
    initial_cost: f64,
    final_cost: f64,
    iterations: String,
    wall: String,
}

impl Row {
    fn print(&self) {
        println!(
            "| {} | {} | {} | {} | {:.6e} | {:.6e} | {} | {} |",
            self.problem,
            self.cameras,
            self.points,
            self.observations,
            self.initial_cost,
            self.final_cost,
            self.iterations,
            self.wall
        );
    }
}

fn bal_rows(rows: &mut Vec<Row>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/bal/problem-49-7776-pre.txt");
    let text = match std::fs::read_to_string(&path) {
        Ok(text) => text,
        Err(e) => {
            println!("BAL problem-49-7776 skipped: {e}");
            return;
        }
    };
    let problem = BalProblem::parse(&text).expect("valid BAL file");
    let (cameras, points, observations) = (
        problem.cameras.len(),
        problem.points.len(),
        problem.observations.len(),
    );
    for (label, opts, ceres) in [
        (
            "BAL problem-49-7776, sagscope (LM, Schur, 1 thread)",
            BalOptions::default(),
            "Ceres 2.1 (LM, Schur, autodiff, 1 thread): 8.509125e+05 → 1.334426e+04, 50 iterations, 1.6–2.0 s",
        ),
        (
            "BAL problem-49-7776, sagscope, 5 iterations",
            BalOptions {
                max_iterations: 5,
                function_tolerance: 0.0,
                ..BalOptions::default()
            },
            "Ceres 2.1, 5 iterations: → 1.33888e+04, 0.3 s",
        ),
    ] {
        let mut times = Vec::new();
        let mut last = None;
        for _ in 0..RUNS {
            let mut p = problem.clone();
            let r = solve_problem(&mut p, &opts).expect("solves");
            times.push(r.wall_time_s);
            last = Some(r);
        }
        let r = last.expect("ran");
        rows.push(Row {
            problem: label.into(),
            cameras,
            points,
            observations,
            initial_cost: r.initial_cost,
            final_cost: r.final_cost,
            iterations: r.iterations.to_string(),
            wall: format!("{:.3}", median(times)),
        });
        rows.push(Row {
            problem: format!("↳ reference: {ceres}"),
            cameras,
            points,
            observations,
            initial_cost: 8.509125e5,
            final_cost: if opts.max_iterations == 5 {
                1.33888e4
            } else {
                1.334426e4
            },
            iterations: if opts.max_iterations == 5 { "5" } else { "50" }.into(),
            wall: if opts.max_iterations == 5 {
                "0.3"
            } else {
                "1.6–2.0"
            }
            .into(),
        });
    }
}

/// The survey solve's adjustment problem, rebuilt from its tracks, starting from the raw priors.
fn paper_adjustment(
    input: &SurveyInput,
    sol: &SurveySolution,
    cfg: &SolveConfig,
) -> (
    SurveyModel,
    BundleState<SurveyCamera, SurveyGlobal>,
    Vec<Observation>,
) {
    let by_seq: std::collections::HashMap<u32, usize> = input
        .keyframes
        .iter()
        .enumerate()
        .map(|(i, k)| (k.seq, i))
        .collect();
    let mut frames: Vec<usize> = sol
        .spacers
        .iter()
        .flat_map(|s| s.observations.iter().map(|&(seq, _)| by_seq[&seq]))
        .collect();
    frames.sort_unstable();
    frames.dedup();
    // Along the line (east), as the survey solve orders them, so the reduced camera system stays banded.
    frames.sort_by(|&a, &b| {
        input.keyframes[a]
            .centre_m
            .x
            .total_cmp(&input.keyframes[b].centre_m.x)
            .then(a.cmp(&b))
    });
    let cam_of: std::collections::HashMap<usize, usize> =
        frames.iter().enumerate().map(|(c, &f)| (f, c)).collect();
    let gates = TriangulationGates {
        max_reprojection_px: 1e6,
        ..TriangulationGates::default()
    };
    let mut observations = Vec::new();
    let mut points = Vec::new();
    for s in &sol.spacers {
        let views: Vec<View> = s
            .observations
            .iter()
            .map(|&(seq, d)| {
                let kf = &input.keyframes[by_seq[&seq]];
                View {
                    pose: Pose {
                        world_from_camera: kf.world_from_camera,
                        centre_m: kf.centre_m,
                    },
                    observed_px: kf.detections[d].centroid_px,
                }
            })
            .collect();
        let raw = triangulate(&input.camera, &views, &gates).expect("raw triangulation");
        let point = points.len();
        points.push(raw.position_m);
        for (&(seq, _), v) in s.observations.iter().zip(&views) {
            observations.push(Observation {
                camera: cam_of[&by_seq[&seq]],
                point,
                observed: v.observed_px,
                sigma_scale: 1.0,
            });
        }
    }
    let (model, cameras) = adjustment_model(
        input.camera,
        cfg,
        frames.iter().map(|&f| &input.keyframes[f]),
    );
    let state = BundleState {
        cameras,
        global: SurveyGlobal::from_camera(&input.camera),
        points,
    };
    (model, state, observations)
}

fn paper_rows(
    rows: &mut Vec<Row>,
    label: &str,
    params: &geometry_scene::SceneParams,
    cfg: &SolveConfig,
) {
    let scene = geometry_scene::generate(params);
    let n_kf = scene.input.keyframes.len();
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..RUNS {
        let t0 = Instant::now();
        let sol = solve_survey(&scene.input, cfg).expect("solves");
        times.push(t0.elapsed().as_secs_f64());
        last = Some(sol);
    }
    let sol = last.expect("ran");
    let solve_median = median(times);

    let (model, state, observations) = paper_adjustment(&scene.input, &sol, cfg);
    let opts = SolverOptions {
        max_iterations: cfg.max_iterations,
        loss: match cfg.loss {
            LossKind::Squared => RobustLoss::Squared,
            LossKind::Huber(k) => RobustLoss::Huber(k),
            LossKind::Cauchy(k) => RobustLoss::Cauchy(k),
        },
        point_covariance: false,
        ..SolverOptions::default()
    };
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..RUNS {
        let mut s = state.clone();
        let summary = solve(&model, &mut s, &observations, &opts).expect("adjusts");
        times.push(summary.wall_time_s);
        last = Some(summary);
    }
    let summary = last.expect("ran");
    rows.push(Row {
        problem: format!(
            "{label}: adjustment ({n_kf} keyframes, {} of {} spacers tracked)",
            sol.spacers.len(),
            scene.truth.len()
        ),
        cameras: state.cameras.len(),
        points: state.points.len(),
        observations: observations.len(),
        initial_cost: summary.initial_cost,
        final_cost: summary.final_cost,
        iterations: summary.iterations.to_string(),
        wall: format!("{:.3}", median(times)),
    });
    rows.push(Row {
        problem: format!(
            "{label}: whole survey solve (association, triangulation, 2 adjustments, covariances)"
        ),
        cameras: n_kf,
        points: sol.spacers.len(),
        observations: sol.stats.n_associated,
        initial_cost: sol.stats.initial_cost,
        final_cost: sol.stats.final_cost,
        iterations: sol.stats.ba_iterations.to_string(),
        wall: format!("{solve_median:.3}"),
    });
}

fn main() {
    let mut rows = Vec::new();
    bal_rows(&mut rows);
    let paper = geometry_scene::SceneParams::paper();
    let cfg = SolveConfig::default();
    paper_rows(
        &mut rows,
        "paper scenario, 4.75 m keyframe spacing",
        &paper,
        &cfg,
    );
    // The same survey with the wind swing modelled (a seventh tangent dimension per keyframe).
    let swing = SolveConfig {
        sigma_swing_deg: 5.0,
        ..cfg.clone()
    };
    paper_rows(
        &mut rows,
        "paper scenario, 4.75 m, swing modelled (5°)",
        &paper,
        &swing,
    );
    // Two passes at 9.5 m: about 400 keyframes in all, as in the paper.
    let sparse = geometry_scene::SceneParams {
        keyframe_spacing_m: 9.5,
        ..paper
    };
    paper_rows(
        &mut rows,
        "paper scenario, 9.5 m keyframe spacing",
        &sparse,
        &cfg,
    );
    println!(
        "| problem | cameras | points | observations | initial cost | final cost | iterations | wall s |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    for row in &rows {
        row.print();
    }
}
