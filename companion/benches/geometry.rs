//! Geometry benchmark (harness = false, prints a table): the bundle adjuster on BAL problem-49-7776 (the
//! Ceres comparison) and the whole survey solve on the paper-like synthetic scenario (≈400 keyframes,
//! 70 spacers). Run with `cargo bench -p sagscope-companion --bench geometry`.

#[path = "../tests/geometry_scene/mod.rs"]
mod geometry_scene;

use std::path::PathBuf;
use std::time::Instant;

use sagscope_companion::bal::{BalOptions, BalProblem, solve_problem};
use sagscope_companion::solve::{SolveConfig, solve_survey};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let runs = 3;
    println!("| case | iterations | initial cost | final cost | median wall s | min wall s |");
    println!("| --- | --- | --- | --- | --- | --- |");
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/bal/problem-49-7776-pre.txt");
    match std::fs::read_to_string(&path) {
        Ok(text) => {
            let problem = BalProblem::parse(&text).expect("valid BAL file");
            let mut times = Vec::new();
            let mut last = None;
            for _ in 0..runs {
                let mut p = problem.clone();
                let r = solve_problem(&mut p, &BalOptions::default()).expect("solves");
                times.push(r.wall_time_s);
                last = Some(r);
            }
            let r = last.expect("ran");
            let min = times.iter().copied().fold(f64::INFINITY, f64::min);
            println!(
                "| BAL problem-49-7776 (LM, Schur, 1 thread) | {} | {:.6e} | {:.6e} | {:.3} | {:.3} |",
                r.iterations,
                r.initial_cost,
                r.final_cost,
                median(times),
                min
            );
            let mut p = problem.clone();
            let opts = BalOptions {
                max_iterations: 5,
                function_tolerance: 0.0,
                ..BalOptions::default()
            };
            let r5 = solve_problem(&mut p, &opts).expect("solves");
            println!(
                "| BAL problem-49-7776, 5 iterations | {} | {:.6e} | {:.6e} | {:.3} | {:.3} |",
                r5.iterations, r5.initial_cost, r5.final_cost, r5.wall_time_s, r5.wall_time_s
            );
        }
        Err(e) => println!("| BAL problem-49-7776 | skipped: {e} | | | | |"),
    }
    let scene = geometry_scene::generate(&geometry_scene::SceneParams::paper());
    let n_kf = scene.input.keyframes.len();
    let cfg = SolveConfig::default();
    let mut times = Vec::new();
    let mut last = None;
    for _ in 0..runs {
        let t0 = Instant::now();
        let sol = solve_survey(&scene.input, &cfg).expect("solves");
        times.push(t0.elapsed().as_secs_f64());
        last = Some(sol);
    }
    let sol = last.expect("ran");
    let min = times.iter().copied().fold(f64::INFINITY, f64::min);
    println!(
        "| survey solve, paper scenario ({n_kf} keyframes, {} of {} spacers found) | {} | {:.4e} | {:.4e} | {:.3} | {:.3} |",
        sol.spacers.len(),
        scene.truth.len(),
        sol.stats.ba_iterations,
        sol.stats.initial_cost,
        sol.stats.final_cost,
        median(times),
        min
    );
}
