//! The bundle adjuster on real BAL data (Snavely camera), checked against Ceres Solver's results.
//!
//! `dubrovnik-3-7` runs in every test build. On `problem-49-7776` every build runs the first 5 iterations
//! (about 1.3 s in debug) against Ceres' cost after 5 iterations; the full solve to the acceptance target
//! (final cost ≤ 1.3345e4, 32 iterations) takes 1.85 s in release but 8.0 s in debug (measured, dev profile
//! with opt-level 1), so it is `#[ignore]`d here and run by the geometry bench and by
//! `cargo test -p sagscope-companion --release --test geometry_bal -- --ignored`.

use std::path::PathBuf;

use sagscope_companion::bal::{BalOptions, BalProblem, solve_file, solve_problem};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/bal")
        .join(name)
}

#[test]
fn dubrovnik_3_7_converges() {
    let path = data("dubrovnik-3-7-pre.txt");
    let text = std::fs::read_to_string(&path).expect("BAL fixture present");
    let mut problem = BalProblem::parse(&text).unwrap();
    assert_eq!(
        (
            problem.cameras.len(),
            problem.points.len(),
            problem.observations.len()
        ),
        (3, 7, 19)
    );
    let report = solve_problem(&mut problem, &BalOptions::default()).unwrap();
    println!("{report}");
    assert!(report.final_cost < report.initial_cost * 0.5, "{report}");
    assert!(report.final_cost.is_finite());
    // Residual RMS after adjustment is sub-pixel-ish on this subset.
    let rms = (2.0 * report.final_cost / 19.0 / 2.0).sqrt();
    assert!(rms < 2.0, "rms {rms}");
}

#[test]
fn missing_file_is_an_error() {
    assert!(solve_file(data("no-such-file.txt"), &BalOptions::default()).is_err());
}

/// Ceres 2.1 (LM, Schur, one thread) is at 1.33888e+04 after 5 iterations; ours measured 1.33887e+04.
#[test]
fn problem_49_7776_first_five_iterations_match_ceres() {
    let text = std::fs::read_to_string(data("problem-49-7776-pre.txt")).expect("BAL file present");
    let mut problem = BalProblem::parse(&text).unwrap();
    let opts = BalOptions {
        max_iterations: 5,
        function_tolerance: 0.0,
        ..BalOptions::default()
    };
    let report = solve_problem(&mut problem, &opts).unwrap();
    println!("{report}");
    assert_eq!(report.iterations, 5, "{report}");
    assert!((report.initial_cost - 8.509125e5).abs() < 1.0, "{report}");
    assert!(report.final_cost <= 1.33889e4, "{report}");
}

#[test]
#[ignore = "slow in debug; run with --release --ignored (also in the geometry bench)"]
fn problem_49_7776_reaches_ceres_cost() {
    let report = solve_file(data("problem-49-7776-pre.txt"), &BalOptions::default()).unwrap();
    println!("{report}");
    assert!((report.initial_cost - 8.509125e5).abs() < 1.0, "{report}");
    assert!(report.final_cost <= 1.3345e4, "{report}");
}
