//! Bundle Adjustment in the Large (BAL) files: parse, solve with the Snavely model, report.
//!
//! `sagscope-ground bal FILE` calls [`solve_file`] and prints the [`BalReport`] (`key: value` lines).

use std::fmt;
use std::path::Path;

use nalgebra::{Vector2, Vector3};

use crate::ba::snavely::{SnavelyCamera, SnavelyModel};
use crate::ba::{
    BaError, BundleState, Observation, RobustLoss, SolverOptions, TerminationReason, solve,
};

/// A parsed BAL problem.
#[derive(Debug, Clone, PartialEq)]
pub struct BalProblem {
    /// Cameras.
    pub cameras: Vec<SnavelyCamera>,
    /// Points.
    pub points: Vec<Vector3<f64>>,
    /// Observations (image centre as origin, pixels).
    pub observations: Vec<Observation>,
}

/// Settings of [`solve_file`] / [`solve_problem`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BalOptions {
    /// Iteration cap (successful and unsuccessful, as Ceres counts).
    pub max_iterations: usize,
    /// Relative cost-change stop.
    pub function_tolerance: f64,
    /// Robust loss (BAL's reference costs use none).
    pub loss: RobustLoss,
}

impl Default for BalOptions {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            function_tolerance: 1e-6,
            loss: RobustLoss::Squared,
        }
    }
}

/// Result of a BAL solve.
#[derive(Debug, Clone, PartialEq)]
pub struct BalReport {
    /// Cameras in the file.
    pub cameras: usize,
    /// Points in the file.
    pub points: usize,
    /// Observations in the file.
    pub observations: usize,
    /// ½ Σ r² at the start.
    pub initial_cost: f64,
    /// ½ Σ r² at the end.
    pub final_cost: f64,
    /// Iterations (successful + unsuccessful).
    pub iterations: usize,
    /// Accepted steps.
    pub successful_iterations: usize,
    /// Why it stopped.
    pub termination: TerminationReason,
    /// Time to parse the file, seconds.
    pub parse_time_s: f64,
    /// Time of the solve alone, seconds.
    pub wall_time_s: f64,
    /// Observations whose projection was undefined (P.z = 0) and were left out.
    pub excluded_observations: usize,
    /// Observations with the point behind its camera (P.z > 0 in Snavely's convention) at the start.
    pub behind_camera_initial: usize,
    /// Same at the end.
    pub behind_camera_final: usize,
    /// Largest point distance from the centroid of all points, at the end (drifting points show here).
    pub max_point_distance: f64,
}

impl fmt::Display for BalReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(f, "cameras: {}", self.cameras)?;
        writeln!(f, "points: {}", self.points)?;
        writeln!(f, "observations: {}", self.observations)?;
        writeln!(f, "initial_cost: {:.6e}", self.initial_cost)?;
        writeln!(f, "final_cost: {:.6e}", self.final_cost)?;
        writeln!(f, "iterations: {}", self.iterations)?;
        writeln!(f, "successful_iterations: {}", self.successful_iterations)?;
        writeln!(f, "termination: {:?}", self.termination)?;
        writeln!(f, "parse_time_s: {:.3}", self.parse_time_s)?;
        writeln!(f, "wall_time_s: {:.3}", self.wall_time_s)?;
        writeln!(f, "excluded_observations: {}", self.excluded_observations)?;
        writeln!(f, "behind_camera_initial: {}", self.behind_camera_initial)?;
        writeln!(f, "behind_camera_final: {}", self.behind_camera_final)?;
        write!(f, "max_point_distance: {:.3e}", self.max_point_distance)
    }
}

/// Why a BAL file could not be solved.
#[derive(Debug, thiserror::Error)]
pub enum BalError {
    /// Reading the file failed.
    #[error("reading {path}: {source}")]
    Io {
        /// The path.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file ended early.
    #[error("unexpected end of file: expected {expected} more numbers")]
    UnexpectedEnd {
        /// Numbers still missing.
        expected: usize,
    },
    /// A token is not a number of the right kind.
    #[error("token {index}: {token:?} is not a valid {what}")]
    BadNumber {
        /// Token index (0-based).
        index: usize,
        /// The token.
        token: String,
        /// Expected kind.
        what: &'static str,
    },
    /// The header counts are implausible (zero, or larger than the file could hold).
    #[error("bad header: {cameras} cameras, {points} points, {observations} observations")]
    BadHeader {
        /// Cameras.
        cameras: usize,
        /// Points.
        points: usize,
        /// Observations.
        observations: usize,
    },
    /// The solver refused the problem.
    #[error(transparent)]
    Solve(#[from] BaError),
}

struct Tokens<'a> {
    it: std::str::SplitAsciiWhitespace<'a>,
    index: usize,
    remaining_hint: usize,
}

impl Tokens<'_> {
    fn next_str(&mut self) -> Result<&str, BalError> {
        let t = self.it.next().ok_or(BalError::UnexpectedEnd {
            expected: self.remaining_hint.max(1),
        })?;
        self.index += 1;
        Ok(t)
    }
    fn usize(&mut self) -> Result<usize, BalError> {
        let index = self.index;
        let t = self.next_str()?;
        t.parse().map_err(|_| BalError::BadNumber {
            index,
            token: t.to_string(),
            what: "count or index",
        })
    }
    fn f64(&mut self) -> Result<f64, BalError> {
        let index = self.index;
        let t = self.next_str()?;
        t.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| BalError::BadNumber {
                index,
                token: t.to_string(),
                what: "finite number",
            })
    }
}

impl BalProblem {
    /// Parse BAL text.
    pub fn parse(text: &str) -> Result<Self, BalError> {
        let mut tk = Tokens {
            it: text.split_ascii_whitespace(),
            index: 0,
            remaining_hint: 3,
        };
        let (nc, np, no) = (tk.usize()?, tk.usize()?, tk.usize()?);
        // Every observation needs 4 tokens, camera 9, point 3, each at least 2 bytes with its separator.
        let needed = no
            .saturating_mul(4)
            .saturating_add(nc.saturating_mul(9))
            .saturating_add(np.saturating_mul(3));
        if nc == 0 || np == 0 || no == 0 || needed > text.len() / 2 + 1 {
            return Err(BalError::BadHeader {
                cameras: nc,
                points: np,
                observations: no,
            });
        }
        let mut observations = Vec::with_capacity(no);
        for k in 0..no {
            tk.remaining_hint = (no - k) * 4 + nc * 9 + np * 3;
            let index = tk.index;
            let (camera, point) = (tk.usize()?, tk.usize()?);
            if camera >= nc || point >= np {
                return Err(BalError::BadNumber {
                    index,
                    token: format!("{camera} {point}"),
                    what: "camera/point index",
                });
            }
            let observed = Vector2::new(tk.f64()?, tk.f64()?);
            observations.push(Observation {
                camera,
                point,
                observed,
                sigma_scale: 1.0,
            });
        }
        let mut cameras = Vec::with_capacity(nc);
        for c in 0..nc {
            tk.remaining_hint = (nc - c) * 9 + np * 3;
            let mut p = [0.0; 9];
            for v in p.iter_mut() {
                *v = tk.f64()?;
            }
            cameras.push(SnavelyCamera::from_bal(&p));
        }
        let mut points = Vec::with_capacity(np);
        for i in 0..np {
            tk.remaining_hint = (np - i) * 3;
            points.push(Vector3::new(tk.f64()?, tk.f64()?, tk.f64()?));
        }
        Ok(Self {
            cameras,
            points,
            observations,
        })
    }

    fn behind_camera(&self, cameras: &[SnavelyCamera], points: &[Vector3<f64>]) -> usize {
        self.observations
            .iter()
            .filter(|o| {
                let c = &cameras[o.camera];
                (c.rotation * points[o.point] + c.translation).z > 0.0
            })
            .count()
    }
}

/// Solve a parsed problem in place.
pub fn solve_problem(problem: &mut BalProblem, opts: &BalOptions) -> Result<BalReport, BalError> {
    let behind_camera_initial = problem.behind_camera(&problem.cameras, &problem.points);
    let mut state = BundleState {
        cameras: problem.cameras.clone(),
        global: (),
        points: problem.points.clone(),
    };
    let solver_opts = SolverOptions {
        max_iterations: opts.max_iterations,
        function_tolerance: opts.function_tolerance,
        loss: opts.loss,
        ..SolverOptions::default()
    };
    let summary = solve(
        &SnavelyModel,
        &mut state,
        &problem.observations,
        &solver_opts,
    )?;
    problem.cameras = state.cameras;
    problem.points = state.points;
    let centroid = problem.points.iter().sum::<Vector3<f64>>() / problem.points.len() as f64;
    let max_point_distance = problem
        .points
        .iter()
        .map(|p| (p - centroid).norm())
        .fold(0.0, f64::max);
    Ok(BalReport {
        cameras: problem.cameras.len(),
        points: problem.points.len(),
        observations: problem.observations.len(),
        initial_cost: summary.initial_cost,
        final_cost: summary.final_cost,
        iterations: summary.iterations,
        successful_iterations: summary.successful_iterations,
        termination: summary.termination,
        parse_time_s: 0.0,
        wall_time_s: summary.wall_time_s,
        excluded_observations: summary.excluded_observations,
        behind_camera_initial,
        behind_camera_final: problem.behind_camera(&problem.cameras, &problem.points),
        max_point_distance,
    })
}

/// Read, parse and solve a BAL file.
pub fn solve_file(path: impl AsRef<Path>, opts: &BalOptions) -> Result<BalReport, BalError> {
    let path = path.as_ref();
    let t0 = std::time::Instant::now();
    let text = std::fs::read_to_string(path).map_err(|source| BalError::Io {
        path: path.display().to_string(),
        source,
    })?;
    let mut problem = BalProblem::parse(&text)?;
    let parse_time_s = t0.elapsed().as_secs_f64();
    let mut report = solve_problem(&mut problem, opts)?;
    report.parse_time_s = parse_time_s;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn truncated_and_garbage_files_are_errors() {
        assert!(matches!(
            BalProblem::parse(""),
            Err(BalError::UnexpectedEnd { .. })
        ));
        let truncated = "1 1 1\n0 0 1 1\n0 0 0 0 0 1 1 0 0\n0 0          ";
        assert!(matches!(
            BalProblem::parse(truncated),
            Err(BalError::UnexpectedEnd { .. })
        ));
        assert!(matches!(
            BalProblem::parse("1 1 x"),
            Err(BalError::BadNumber { .. })
        ));
        assert!(matches!(
            BalProblem::parse("1000000 1000000 1000000000\n"),
            Err(BalError::BadHeader { .. })
        ));
        let bad_index = "1 1 1\n3 0 1 1\n0 0 0 0 0 1 1 0 0\n0 0 0\n";
        assert!(matches!(
            BalProblem::parse(bad_index),
            Err(BalError::BadNumber { .. })
        ));
        let nan = "1 1 1\n0 0 nan 1\n0 0 0 0 0 1 1 0 0\n0 0 0\n";
        assert!(matches!(
            BalProblem::parse(nan),
            Err(BalError::BadNumber { .. })
        ));
    }
}
