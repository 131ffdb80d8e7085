//! Levenberg–Marquardt with the Schur complement over points.
//!
//! Normal equations of the (robustly reweighted, whitened) problem, damped Marquardt-style:
//!
//! ```text
//! [ U + λD_c   W        ] [δc]   [−g_c]
//! [ Wᵀ         V + λD_p ] [δp] = [−g_p]
//! ```
//!
//! `V` is block-diagonal (one 3×3 block per point), so the points are eliminated: the reduced camera system
//! `S δc = −g_c + W V⁻¹ g_p` with `S = U + λD_c − W V⁻¹ Wᵀ` is assembled block by block (C×C camera blocks, the
//! G-wide global rows last) into a profile matrix and factored by Cholesky; then `δp = V⁻¹(−g_p − Wᵀ δc)`.
//! `D = clamp(diag(JᵀJ), min_diagonal, max_diagonal)` and the trust-region update follow Ceres' LM (Nielsen's
//! rule on success, a doubling factor on failure).
//!
//! Stability: observations whose prediction is undefined at the start (on or behind the camera plane for models
//! that reject those) are left out for the whole solve and counted; a trial step that makes a kept observation
//! undefined or the cost non-finite is rejected like any step that does not decrease the cost. A point whose
//! damped 3×3 block is not invertible is held still for that iteration.

use std::time::Instant;

use nalgebra::{DMatrix, Matrix3, SMatrix, SVector, Vector2, Vector3};

use super::BaError;
use super::cholesky::ProfileMatrix;
use super::loss::RobustLoss;
use super::model::{BundleModel, Observation};

/// Cameras, shared block and points being adjusted.
#[derive(Debug, Clone, PartialEq)]
pub struct BundleState<Cam, Glob> {
    /// Per-camera states.
    pub cameras: Vec<Cam>,
    /// The block shared by every camera.
    pub global: Glob,
    /// Points.
    pub points: Vec<Vector3<f64>>,
}

/// Settings of [`solve`]; defaults follow Ceres Solver's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolverOptions {
    /// Largest number of iterations (successful or not).
    pub max_iterations: usize,
    /// Stop when an accepted step changes the cost by less than this fraction.
    pub function_tolerance: f64,
    /// Stop when the largest gradient component is below this.
    pub gradient_tolerance: f64,
    /// Stop when the step is smaller than this fraction of the parameter norm.
    pub parameter_tolerance: f64,
    /// Initial trust-region radius (λ = 1 / radius).
    pub initial_trust_region_radius: f64,
    /// Clamp of the Marquardt diagonal, lower end.
    pub min_diagonal: f64,
    /// Clamp of the Marquardt diagonal, upper end.
    pub max_diagonal: f64,
    /// Smallest ratio of actual to predicted decrease for a step to be accepted.
    pub min_relative_decrease: f64,
    /// Robust loss on observation residuals (priors are never robustified).
    pub loss: RobustLoss,
    /// Compute the marginal covariance of every point at the solution.
    pub point_covariance: bool,
    /// With `point_covariance`, only of the first this many points (the rest `None`): each costs three
    /// solves of the reduced camera system, so many points of no interest (control points) are left out.
    pub covariance_points: usize,
}

impl Default for SolverOptions {
    fn default() -> Self {
        Self {
            max_iterations: 50,
            function_tolerance: 1e-6,
            gradient_tolerance: 1e-10,
            parameter_tolerance: 1e-8,
            initial_trust_region_radius: 1e4,
            min_diagonal: 1e-6,
            max_diagonal: 1e32,
            min_relative_decrease: 1e-3,
            loss: RobustLoss::Squared,
            point_covariance: false,
            covariance_points: usize::MAX,
        }
    }
}

/// Why the solver stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TerminationReason {
    /// Relative cost change below `function_tolerance`.
    FunctionTolerance,
    /// Gradient below `gradient_tolerance`.
    GradientTolerance,
    /// Step below `parameter_tolerance`.
    ParameterTolerance,
    /// `max_iterations` reached.
    MaxIterations,
    /// The damping grew without bound: no descent step could be found.
    NoProgress,
}

/// Result of [`solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct SolverSummary {
    /// Cost ½ Σ ρ(‖r‖²) (+ ½ ‖priors‖²) at the start.
    pub initial_cost: f64,
    /// Cost at the end.
    pub final_cost: f64,
    /// Iterations run (successful and unsuccessful).
    pub iterations: usize,
    /// Accepted steps.
    pub successful_iterations: usize,
    /// Why it stopped.
    pub termination: TerminationReason,
    /// Wall time, seconds.
    pub wall_time_s: f64,
    /// Observations left out because their prediction was undefined at the start.
    pub excluded_observations: usize,
    /// Cost after each iteration (the accepted cost, so unchanged by a rejected step).
    pub cost_history: Vec<f64>,
    /// Marginal covariance of every point (when asked for; `None` where the point's block is singular).
    pub point_covariances: Option<Vec<Option<Matrix3<f64>>>>,
    /// With the covariances, the part of the joint covariance of the first `covariance_points` points that
    /// comes through the cameras and the shared block (their common pose errors): the 3×3 block `(i, j)` is
    /// `Cov(X_i, X_j)` for `i ≠ j`, and point `i`'s marginal covariance minus its own part `V_i⁻¹` for
    /// `i = j`. `None` when not asked for or the reduced system is singular.
    pub point_pose_covariance: Option<DMatrix<f64>>,
}

/// Precomputed structure of a problem.
struct Structure<const G: usize> {
    /// Observation indices grouped by point, cameras ascending inside a point.
    by_point: Vec<usize>,
    /// `by_point[point_start[i]..point_start[i + 1]]` are point i's observations.
    point_start: Vec<usize>,
    /// Per camera, the free shared-block coordinates its observations depend on
    /// ([`BundleModel::global_support`] and [`BundleModel::global_free`]).
    support: Vec<[bool; G]>,
    /// The reduced system's rows in the order it is factored in.
    order: SystemOrder,
}

/// Where the unknowns of the reduced camera system sit in the profile matrix, and its profile. The unknowns are
/// numbered cameras first (`c·C + r`), then the shared block (`n_cameras·C + a`); in the matrix every camera keeps
/// its C rows together and the cameras their order, and each shared coordinate follows the last camera it couples
/// with (directly or through a point): a bias knot that only the keyframes around its time depend on sits among
/// their cameras instead of spanning the whole system as a last row.
struct SystemOrder {
    /// Matrix row of every unknown.
    row: Vec<usize>,
    /// First column of every matrix row.
    first: Vec<usize>,
}

impl SystemOrder {
    fn matrix(&self) -> ProfileMatrix {
        ProfileMatrix::new(self.row.len(), &self.first)
    }

    /// Add `v` at unknowns (i, j) and, by symmetry, (j, i): one entry of the lower triangle. An entry outside
    /// the profile is zero by the structure (the model's declared support) and is left out.
    #[inline]
    fn add(&self, m: &mut ProfileMatrix, i: usize, j: usize, v: f64) {
        let (r, c) = (self.row[i], self.row[j]);
        let (r, c) = if r >= c { (r, c) } else { (c, r) };
        if c >= self.first[r] {
            m.add(r, c, v);
        } else {
            debug_assert!(
                v == 0.0,
                "entry ({i}, {j}) = {v} outside the declared structure"
            );
        }
    }

    /// Solve `S x = b` after the factorisation, `b` and `x` indexed by unknown; `scratch` is any buffer.
    fn solve(&self, m: &ProfileMatrix, b: &mut [f64], scratch: &mut Vec<f64>) {
        scratch.resize(b.len(), 0.0);
        for (i, &r) in self.row.iter().enumerate() {
            scratch[r] = b[i];
        }
        m.solve_in_place(scratch);
        for (i, &r) in self.row.iter().enumerate() {
            b[i] = scratch[r];
        }
    }
}

fn build_structure<const C: usize, const G: usize>(
    n_points: usize,
    observations: &[Observation],
    active: &[bool],
    support: Vec<[bool; G]>,
    prior_couples: impl Fn(usize, usize) -> bool,
) -> Structure<G> {
    let n_cameras = support.len();
    let mut by_point: Vec<usize> = (0..observations.len()).filter(|&k| active[k]).collect();
    by_point.sort_by_key(|&k| (observations[k].point, observations[k].camera));
    let mut point_start = vec![0usize; n_points + 1];
    for &k in &by_point {
        point_start[observations[k].point + 1] += 1;
    }
    for i in 0..n_points {
        point_start[i + 1] += point_start[i];
    }
    // The shared coordinates each point's observations depend on.
    let touched: Vec<[bool; G]> = (0..n_points)
        .map(|i| {
            let mut t = [false; G];
            for &k in &by_point[point_start[i]..point_start[i + 1]] {
                for (t, s) in t.iter_mut().zip(&support[observations[k].camera]) {
                    *t |= *s;
                }
            }
            t
        })
        .collect();
    // The cameras each camera and each shared coordinate couple with: a camera with the cameras of its points,
    // a shared coordinate with the cameras that depend on it and, through the points, with every camera of a
    // point one of whose observations does.
    let mut first_cam: Vec<usize> = (0..n_cameras).collect();
    let (mut lo, mut hi) = ([usize::MAX; G], [0usize; G]);
    for (c, sup) in support.iter().enumerate() {
        for a in (0..G).filter(|&a| sup[a]) {
            lo[a] = lo[a].min(c);
            hi[a] = hi[a].max(c);
        }
    }
    for i in 0..n_points {
        let obs = &by_point[point_start[i]..point_start[i + 1]];
        let (Some(&k0), Some(&k1)) = (obs.first(), obs.last()) else {
            continue;
        };
        let (min_cam, max_cam) = (observations[k0].camera, observations[k1].camera);
        for &k in obs {
            let c = observations[k].camera;
            first_cam[c] = first_cam[c].min(min_cam);
        }
        let t = &touched[i];
        for a in (0..G).filter(|&a| t[a]) {
            lo[a] = lo[a].min(min_cam);
            hi[a] = hi[a].max(max_cam);
        }
    }
    // Matrix order: each camera's rows, then the shared coordinates whose last coupled camera it is; the ones
    // coupled with no camera last.
    let n = n_cameras * C + G;
    let gofs = n_cameras * C;
    let mut after: Vec<Vec<usize>> = vec![Vec::new(); n_cameras + 1];
    for a in 0..G {
        after[if lo[a] == usize::MAX {
            n_cameras
        } else {
            hi[a]
        }]
        .push(a);
    }
    let mut row = vec![0usize; n];
    let mut next = 0usize;
    for (c, shared) in after.iter().enumerate() {
        if c < n_cameras {
            for r in 0..C {
                row[c * C + r] = next + r;
            }
            next += C;
        }
        for &a in shared {
            row[gofs + a] = next;
            next += 1;
        }
    }
    let mut first: Vec<usize> = (0..n).collect();
    for (c, &fc) in first_cam.iter().enumerate() {
        for r in 0..C {
            first[row[c * C + r]] = row[fc * C];
        }
    }
    let mut reach = |a: usize, col: usize| {
        let r = row[gofs + a];
        first[r] = first[r].min(col);
    };
    for a in (0..G).filter(|&a| lo[a] != usize::MAX) {
        reach(a, row[lo[a] * C]);
    }
    // Shared coordinates with each other: those of one point, and where the shared block's prior couples them.
    for t in &touched {
        if let Some(min_row) = (0..G).filter(|&a| t[a]).map(|a| row[gofs + a]).min() {
            for a in (0..G).filter(|&a| t[a]) {
                reach(a, min_row);
            }
        }
    }
    for a in 0..G {
        for b in 0..G {
            if a != b && prior_couples(a, b) {
                reach(a, row[gofs + b]);
            }
        }
    }
    Structure {
        by_point,
        point_start,
        support,
        order: SystemOrder { row, first },
    }
}

/// Add `scale · m` into `s` at (row0, col0); with `lower_only`, skip entries above the diagonal.
#[inline]
fn add_block<const R: usize, const K: usize>(
    s: &mut ProfileMatrix,
    row0: usize,
    col0: usize,
    m: &SMatrix<f64, R, K>,
    lower_only: bool,
) {
    for a in 0..R {
        let row = s.row_mut(row0 + a, col0, K);
        let len = if lower_only { (a + 1).min(K) } else { K };
        for (b, v) in row.iter_mut().enumerate().take(len) {
            *v += m[(a, b)];
        }
    }
}

/// One observation's whitened, reweighted linearisation as the solver keeps it: the shared-block Jacobian
/// only by its columns that are not zero (`global`, a range of `Linearized::global_columns`). A survey's shared block
/// holds 3 dimensions per attitude-bias knot and one observation touches the two knots around its keyframe
/// (and the boresight), so a dense 2 × G row per observation would be almost all zeros: at 64 knots, 3 KB of
/// them for each of some 50 000 observations.
struct Lin<const C: usize> {
    d_camera: SMatrix<f64, 2, C>,
    d_point: SMatrix<f64, 2, 3>,
    /// This observation's entries of `Linearized::global_columns`.
    global: std::ops::Range<usize>,
}

/// Whitened, reweighted linearisation of every kept observation.
struct Linearized<const C: usize> {
    lin: Vec<Option<Lin<C>>>,
    /// Every observation's shared-block Jacobian columns that are not zero: (coordinate, ∂r/∂coordinate).
    global_columns: Vec<(usize, Vector2<f64>)>,
    grad_c: Vec<f64>,
    grad_p: Vec<Vector3<f64>>,
    /// Undamped diagonal of U (camera side) and of every V block.
    diag_c: Vec<f64>,
    diag_p: Vec<Vector3<f64>>,
    /// U blocks and priors: reduced-system base before damping and Schur terms.
    u_diag_blocks: Vec<SMatrix<f64, C, C>>,
    /// Per camera, its shared-block × camera block: (coordinate, row of C) for the coordinates it depends on.
    u_gc_blocks: Vec<Vec<(usize, SVector<f64, C>)>>,
    /// G × G, on the heap.
    u_gg: DMatrix<f64>,
    v_blocks: Vec<Matrix3<f64>>,
}

impl<const C: usize> Linearized<C> {
    /// Observation `l`'s nonzero shared-block columns.
    fn global_of(&self, l: &Lin<C>) -> &[(usize, Vector2<f64>)] {
        &self.global_columns[l.global.clone()]
    }
}

struct Solver<'a, const C: usize, const G: usize, M: BundleModel<C, G>> {
    model: &'a M,
    obs: &'a [Observation],
    st: Structure<G>,
    opts: SolverOptions,
    n_cameras: usize,
    n_points: usize,
    free_global: [bool; G],
}

impl<'a, const C: usize, const G: usize, M: BundleModel<C, G>> Solver<'a, C, G, M> {
    /// Checks the problem and builds its structure over the observations `state` can project; also returns how
    /// many it cannot.
    fn new(
        model: &'a M,
        state: &BundleState<M::Camera, M::Global>,
        observations: &'a [Observation],
        opts: &SolverOptions,
    ) -> Result<(Self, usize), BaError> {
        if observations.is_empty() {
            return Err(BaError::Empty);
        }
        let n_cameras = state.cameras.len();
        let n_points = state.points.len();
        for (index, o) in observations.iter().enumerate() {
            if o.camera >= n_cameras || o.point >= n_points {
                return Err(BaError::IndexOutOfRange {
                    index,
                    camera: o.camera,
                    point: o.point,
                });
            }
            if !o.observed.iter().all(|v| v.is_finite()) {
                return Err(BaError::NonFinite {
                    what: "observation",
                    index,
                });
            }
            if !(o.sigma_scale.is_finite() && o.sigma_scale > 0.0) {
                return Err(BaError::NonFinite {
                    what: "observation sigma_scale (must be positive)",
                    index,
                });
            }
        }
        if let Some(index) = state
            .points
            .iter()
            .position(|p| !p.iter().all(|v| v.is_finite()))
        {
            return Err(BaError::NonFinite {
                what: "point",
                index,
            });
        }
        let active: Vec<bool> = observations
            .iter()
            .map(|o| {
                model
                    .residual(
                        o,
                        &state.cameras[o.camera],
                        &state.global,
                        &state.points[o.point],
                    )
                    .is_some_and(|r| r.iter().all(|v| v.is_finite()))
            })
            .collect();
        let excluded = active.iter().filter(|a| !**a).count();
        let free_global = model.global_free();
        let support = (0..n_cameras)
            .map(|c| {
                let mut s = model.global_support(c);
                for (s, f) in s.iter_mut().zip(&free_global) {
                    *s &= *f;
                }
                s
            })
            .collect();
        let st = build_structure::<C, G>(n_points, observations, &active, support, |a, b| {
            free_global[a] && free_global[b] && model.global_prior_couples(a, b)
        });
        let solver = Solver {
            model,
            obs: observations,
            st,
            opts: *opts,
            n_cameras,
            n_points,
            free_global,
        };
        Ok((solver, excluded))
    }

    fn dim(&self) -> usize {
        self.n_cameras * C + G
    }

    fn cost(&self, s: &BundleState<M::Camera, M::Global>) -> Option<f64> {
        let mut total = 0.0;
        for &k in &self.st.by_point {
            let o = &self.obs[k];
            let r = self
                .model
                .residual(o, &s.cameras[o.camera], &s.global, &s.points[o.point])?;
            total += 0.5 * self.opts.loss.rho(r.norm_squared());
        }
        for (c, cam) in s.cameras.iter().enumerate() {
            if let Some(p) = self.model.camera_prior(c, cam) {
                total += 0.5 * p.residual.norm_squared();
            }
        }
        for (i, x) in s.points.iter().enumerate() {
            if let Some(p) = self.model.point_prior(i, x) {
                total += 0.5 * p.residual.norm_squared();
            }
        }
        if let Some(p) = self.model.global_prior(&s.global) {
            total += 0.5 * p.residual.norm_squared();
        }
        total.is_finite().then_some(total)
    }

    fn linearize(&self, s: &BundleState<M::Camera, M::Global>) -> Linearized<C> {
        let n = self.dim();
        let mut lz = Linearized {
            lin: (0..self.obs.len()).map(|_| None).collect(),
            global_columns: Vec::new(),
            grad_c: vec![0.0; n],
            grad_p: vec![Vector3::zeros(); self.n_points],
            diag_c: vec![0.0; n],
            diag_p: vec![Vector3::zeros(); self.n_points],
            u_diag_blocks: vec![SMatrix::zeros(); self.n_cameras],
            u_gc_blocks: (0..self.n_cameras)
                .map(|c| {
                    (0..G)
                        .filter(|&a| self.st.support[c][a])
                        .map(|a| (a, SVector::zeros()))
                        .collect()
                })
                .collect(),
            u_gg: DMatrix::zeros(G, G),
            v_blocks: vec![Matrix3::zeros(); self.n_points],
        };
        let gofs = self.n_cameras * C;
        for &k in &self.st.by_point {
            let o = &self.obs[k];
            let Some(mut l) =
                self.model
                    .linearize(o, &s.cameras[o.camera], &s.global, &s.points[o.point])
            else {
                continue;
            };
            let sw = self.opts.loss.weight(l.residual.norm_squared()).sqrt();
            l.residual *= sw;
            l.d_camera *= sw;
            l.d_point *= sw;
            if self.model.camera_fixed(o.camera) {
                l.d_camera.fill(0.0);
            }
            let c = o.camera;
            // The shared coordinates this camera depends on, free and not zero here (the others are zero by
            // the model's contract or held fixed; left out so nothing falls outside the profile).
            let start = lz.global_columns.len();
            for (a, blk) in lz.u_gc_blocks[c].iter_mut() {
                let dg = l.d_global.column(*a) * sw;
                if dg[0] == 0.0 && dg[1] == 0.0 {
                    continue;
                }
                *blk += l.d_camera.transpose() * dg;
                lz.grad_c[gofs + *a] += dg.dot(&l.residual);
                lz.global_columns.push((*a, dg));
            }
            let active = &lz.global_columns[start..];
            for (a, da) in active {
                for (b, db) in active {
                    lz.u_gg[(*a, *b)] += da.dot(db);
                }
            }
            lz.u_diag_blocks[c] += l.d_camera.transpose() * l.d_camera;
            let gc = l.d_camera.transpose() * l.residual;
            for a in 0..C {
                lz.grad_c[c * C + a] += gc[a];
            }
            lz.v_blocks[o.point] += l.d_point.transpose() * l.d_point;
            lz.grad_p[o.point] += l.d_point.transpose() * l.residual;
            lz.lin[k] = Some(Lin {
                d_camera: l.d_camera,
                d_point: l.d_point,
                global: start..lz.global_columns.len(),
            });
        }
        for (c, cam) in s.cameras.iter().enumerate() {
            if self.model.camera_fixed(c) {
                continue;
            }
            if let Some(p) = self.model.camera_prior(c, cam) {
                lz.u_diag_blocks[c] += p.jacobian.transpose() * p.jacobian;
                let g = p.jacobian.transpose() * p.residual;
                for a in 0..C {
                    lz.grad_c[c * C + a] += g[a];
                }
            }
        }
        for (i, x) in s.points.iter().enumerate() {
            if let Some(p) = self.model.point_prior(i, x) {
                lz.v_blocks[i] += p.jacobian.transpose() * p.jacobian;
                lz.grad_p[i] += p.jacobian.transpose() * p.residual;
            }
        }
        if let Some(mut p) = self.model.global_prior(&s.global) {
            for (g, free) in self.free_global.iter().enumerate() {
                if !free {
                    p.jacobian.column_mut(g).fill(0.0);
                }
            }
            lz.u_gg += p.jacobian.tr_mul(&p.jacobian);
            let g = p.jacobian.tr_mul(&p.residual);
            for a in 0..G {
                lz.grad_c[gofs + a] += g[a];
            }
        }
        for c in 0..self.n_cameras {
            for a in 0..C {
                lz.diag_c[c * C + a] = lz.u_diag_blocks[c][(a, a)];
            }
        }
        for a in 0..G {
            lz.diag_c[gofs + a] = lz.u_gg[(a, a)];
        }
        for i in 0..self.n_points {
            lz.diag_p[i] = lz.v_blocks[i].diagonal();
        }
        lz
    }

    fn clamp(&self, d: f64) -> f64 {
        d.clamp(self.opts.min_diagonal, self.opts.max_diagonal)
    }

    /// Assemble and factor the reduced camera system with damping `lambda`. Returns the point inverses.
    fn reduce(
        &self,
        lz: &Linearized<C>,
        lambda: f64,
        s_mat: &mut ProfileMatrix,
        rhs: &mut [f64],
    ) -> Vec<Option<Matrix3<f64>>> {
        s_mat.clear();
        let ord = &self.st.order;
        let gofs = self.n_cameras * C;
        for (r, g) in rhs.iter_mut().zip(&lz.grad_c) {
            *r = -g;
        }
        for c in 0..self.n_cameras {
            let mut u = lz.u_diag_blocks[c];
            if self.model.camera_fixed(c) {
                u = SMatrix::identity();
            } else {
                for a in 0..C {
                    u[(a, a)] += lambda * self.clamp(lz.diag_c[c * C + a]);
                }
            }
            let base = ord.row[c * C];
            add_block(s_mat, base, base, &u, true);
            // The shared-block rows this camera's observations touch (the others are zero here).
            for (a, blk) in &lz.u_gc_blocks[c] {
                for b in 0..C {
                    ord.add(s_mat, gofs + a, c * C + b, blk[b]);
                }
            }
        }
        if G > 0 {
            let mut u = lz.u_gg.clone();
            for a in 0..G {
                if self.free_global[a] {
                    u[(a, a)] += lambda * self.clamp(lz.diag_c[gofs + a]);
                } else {
                    u[(a, a)] = 1.0;
                }
            }
            // Lower triangle; a fixed coordinate's row is its diagonal alone (the rest of it is zero).
            for a in 0..G {
                for b in 0..=a {
                    ord.add(s_mat, gofs + a, gofs + b, u[(a, b)]);
                }
            }
        }
        let mut v_inv = vec![None; self.n_points];
        let mut ws: Vec<(usize, SMatrix<f64, C, 3>, SMatrix<f64, C, 3>)> = Vec::new();
        for (i, vi) in v_inv.iter_mut().enumerate() {
            let obs = &self.st.by_point[self.st.point_start[i]..self.st.point_start[i + 1]];
            if obs.is_empty() {
                continue;
            }
            let mut v = lz.v_blocks[i];
            for a in 0..3 {
                v[(a, a)] += lambda * self.clamp(lz.diag_p[i][a]);
            }
            let Some(chol) = v.cholesky() else {
                continue;
            };
            let vinv = chol.inverse();
            if !vinv.iter().all(|x| x.is_finite()) {
                continue;
            }
            *vi = Some(vinv);
            let gp = lz.grad_p[i];
            ws.clear();
            let mut wg = SMatrix::<f64, G, 3>::zeros();
            // The shared-block rows this point touches (the nonzero columns of its observations).
            // G × 3 on the stack: 5 KB at 64 knots.
            let mut touched = [false; G];
            for &k in obs {
                let Some(l) = &lz.lin[k] else { continue };
                let w = l.d_camera.transpose() * l.d_point;
                let y = w * vinv;
                ws.push((self.obs[k].camera, w, y));
                for (a, dg) in lz.global_of(l) {
                    touched[*a] = true;
                    let row = dg.transpose() * l.d_point;
                    for b in 0..3 {
                        wg[(*a, b)] += row[b];
                    }
                }
            }
            for (j, (cj, _, yj)) in ws.iter().enumerate() {
                let b = yj * gp;
                for a in 0..C {
                    rhs[cj * C + a] += b[a];
                }
                for (k, (ck, wk, yk)) in ws.iter().enumerate().take(j + 1) {
                    if ck == cj {
                        let mut blk = -(yj * wk.transpose());
                        if k != j {
                            blk -= yk * ws[j].1.transpose();
                        }
                        add_block(s_mat, ord.row[cj * C], ord.row[ck * C], &blk, true);
                    } else {
                        let blk = -(yj * wk.transpose());
                        add_block(s_mat, ord.row[cj * C], ord.row[ck * C], &blk, false);
                    }
                }
            }
            if G > 0 {
                let (mut rows, mut n_rows) = ([0usize; G], 0);
                for a in (0..G).filter(|&a| touched[a]) {
                    rows[n_rows] = a;
                    n_rows += 1;
                }
                let rows = &rows[..n_rows];
                for &a in rows {
                    let yg_a = wg.row(a) * vinv;
                    rhs[gofs + a] += (yg_a * gp)[0];
                    for (cj, wj, _) in &ws {
                        let blk = -(yg_a * wj.transpose());
                        for b in 0..C {
                            ord.add(s_mat, gofs + a, cj * C + b, blk[b]);
                        }
                    }
                    for &b in rows.iter().take_while(|&&b| b <= a) {
                        ord.add(
                            s_mat,
                            gofs + a,
                            gofs + b,
                            -(yg_a * wg.row(b).transpose())[0],
                        );
                    }
                }
            }
        }
        v_inv
    }

    /// Point steps from the camera step: `V⁻¹ (−g_p − Wᵀ δc)`, with the points' gradient `g_p` left out when
    /// `with_gradient` is false (the response to a change elsewhere, at a converged state); `None` for a point
    /// without a usable block.
    fn back_substitute(
        &self,
        lz: &Linearized<C>,
        v_inv: &[Option<Matrix3<f64>>],
        dc: &[f64],
        with_gradient: bool,
    ) -> Vec<Option<Vector3<f64>>> {
        let gofs = self.n_cameras * C;
        let dg = SVector::<f64, G>::from_fn(|a, _| dc[gofs + a]);
        (0..self.n_points)
            .map(|i| {
                let vinv = v_inv[i]?;
                let mut b = if with_gradient {
                    -lz.grad_p[i]
                } else {
                    Vector3::zeros()
                };
                for &k in &self.st.by_point[self.st.point_start[i]..self.st.point_start[i + 1]] {
                    let Some(l) = &lz.lin[k] else { continue };
                    let c = self.obs[k].camera;
                    let dcj = SVector::<f64, C>::from_fn(|a, _| dc[c * C + a]);
                    // Wᵀ δc = J_pᵀ J_c δc
                    let mut jd = l.d_camera * dcj;
                    for (a, da) in lz.global_of(l) {
                        jd += da * dg[*a];
                    }
                    b -= l.d_point.transpose() * jd;
                }
                Some(vinv * b)
            })
            .collect()
    }

    fn apply(
        &self,
        s: &BundleState<M::Camera, M::Global>,
        dc: &[f64],
        dp: &[Vector3<f64>],
    ) -> BundleState<M::Camera, M::Global> {
        let gofs = self.n_cameras * C;
        let cameras = s
            .cameras
            .iter()
            .enumerate()
            .map(|(c, cam)| {
                if self.model.camera_fixed(c) {
                    cam.clone()
                } else {
                    let d = SVector::<f64, C>::from_fn(|a, _| dc[c * C + a]);
                    self.model.camera_plus(cam, &d)
                }
            })
            .collect();
        let dg = SVector::<f64, G>::from_fn(|a, _| {
            if self.free_global[a] {
                dc[gofs + a]
            } else {
                0.0
            }
        });
        let global = if G > 0 {
            self.model.global_plus(&s.global, &dg)
        } else {
            s.global.clone()
        };
        let points = s.points.iter().zip(dp).map(|(p, d)| p + d).collect();
        BundleState {
            cameras,
            global,
            points,
        }
    }

    /// Marginal covariances of the first `limit` points and, as one matrix, the part of their joint
    /// covariance that comes through the cameras and the shared block: `Σ_ij = δ_ij V_i⁻¹ + B_iᵀ S⁻¹ B_j` with
    /// `B_i = W_i V_i⁻¹` (the point's coupling to the reduced system `S`), so the matrix holds `B_iᵀ S⁻¹ B_j`
    /// in rows `3i..3i+3` and columns `3j..3j+3` (zero for a point without a block).
    fn covariances(
        &self,
        s: &BundleState<M::Camera, M::Global>,
        limit: usize,
    ) -> (Vec<Option<Matrix3<f64>>>, Option<DMatrix<f64>>) {
        let lz = self.linearize(s);
        let n = self.dim();
        let ord = &self.st.order;
        let mut s_mat = ord.matrix();
        let mut rhs = vec![0.0; n];
        let v_inv = self.reduce(&lz, 0.0, &mut s_mat, &mut rhs);
        if s_mat.factor().is_err() {
            return (vec![None; self.n_points], None);
        }
        let gofs = self.n_cameras * C;
        let m = limit.min(self.n_points);
        // B_i, sparse: the reduced-system rows (matrix order) point i touches and its three columns there.
        let mut couplings: Vec<Vec<(usize, Vector3<f64>)>> = vec![Vec::new(); m];
        for (i, b_i) in couplings.iter_mut().enumerate() {
            let Some(vinv) = v_inv[i] else { continue };
            let mut dense: std::collections::BTreeMap<usize, Vector3<f64>> = Default::default();
            for &k in &self.st.by_point[self.st.point_start[i]..self.st.point_start[i + 1]] {
                let Some(l) = &lz.lin[k] else { continue };
                let c = self.obs[k].camera;
                let bc = l.d_camera.transpose() * l.d_point * vinv;
                for a in 0..C {
                    *dense
                        .entry(ord.row[c * C + a])
                        .or_insert_with(Vector3::zeros) += bc.row(a).transpose();
                }
                for (a, da) in lz.global_of(l) {
                    let bg = (da.transpose() * l.d_point * vinv).transpose();
                    *dense
                        .entry(ord.row[gofs + a])
                        .or_insert_with(Vector3::zeros) += bg;
                }
            }
            *b_i = dense.into_iter().collect();
        }
        let mut out = vec![None; self.n_points];
        let mut joint = DMatrix::<f64>::zeros(3 * m, 3 * m);
        let mut cols = vec![vec![0.0; n]; 3];
        for j in 0..m {
            let Some(vinv) = v_inv[j] else { continue };
            for (b, col) in cols.iter_mut().enumerate() {
                col.fill(0.0);
                for (idx, v) in &couplings[j] {
                    col[*idx] = v[b];
                }
                s_mat.solve_in_place(col);
            }
            for (i, b_i) in couplings.iter().enumerate() {
                for (idx, v) in b_i {
                    for a in 0..3 {
                        for (b, col) in cols.iter().enumerate() {
                            joint[(3 * i + a, 3 * j + b)] += v[a] * col[*idx];
                        }
                    }
                }
            }
            let cov = vinv + joint.fixed_view::<3, 3>(3 * j, 3 * j);
            out[j] = Some(cov);
        }
        (out, Some(joint))
    }
}

/// First-order response of the adjusted points to shifted camera priors, at a converged `state`: each entry of
/// `changes` lists, per camera, the change `Δg` of its prior's gradient `Jᵀ r` (e.g. the prior's mean turned by
/// an attitude bias); the state moves by `Δx = −H⁻¹ Δg`, so the cameras by `S Δc = −Δg` (the undamped reduced
/// system) and each point by `Δp = −V⁻¹ Wᵀ Δc`. Returns each change's point shifts (`None` for a point without
/// a usable block); observations the state cannot project are left out, as in [`solve`].
pub fn prior_responses<const C: usize, const G: usize, M: BundleModel<C, G>>(
    model: &M,
    state: &BundleState<M::Camera, M::Global>,
    observations: &[Observation],
    opts: &SolverOptions,
    changes: &[Vec<(usize, SVector<f64, C>)>],
) -> Result<Vec<Vec<Option<Vector3<f64>>>>, BaError> {
    let (solver, _) = Solver::new(model, state, observations, opts)?;
    let n_cameras = solver.n_cameras;
    let lz = solver.linearize(state);
    let n = solver.dim();
    let mut s_mat = solver.st.order.matrix();
    let mut rhs = vec![0.0; n];
    let mut scratch = Vec::new();
    let v_inv = solver.reduce(&lz, 0.0, &mut s_mat, &mut rhs);
    s_mat.factor().map_err(|_| BaError::Singular)?;
    let mut out = Vec::with_capacity(changes.len());
    for change in changes {
        let mut dc = vec![0.0; n];
        for (c, g) in change {
            if *c >= n_cameras || model.camera_fixed(*c) {
                continue;
            }
            for a in 0..C {
                dc[c * C + a] -= g[a];
            }
        }
        solver.st.order.solve(&s_mat, &mut dc, &mut scratch);
        let shifts = solver
            .back_substitute(&lz, &v_inv, &dc, false)
            .into_iter()
            .map(|d| d.filter(|d| d.iter().all(|v| v.is_finite())))
            .collect();
        out.push(shifts);
    }
    Ok(out)
}

/// Adjust `state` in place to minimise the cost of `observations` under `model`.
pub fn solve<const C: usize, const G: usize, M: BundleModel<C, G>>(
    model: &M,
    state: &mut BundleState<M::Camera, M::Global>,
    observations: &[Observation],
    opts: &SolverOptions,
) -> Result<SolverSummary, BaError> {
    let start = Instant::now();
    let (solver, excluded_observations) = Solver::new(model, state, observations, opts)?;
    let n_cameras = solver.n_cameras;
    let initial_cost = solver.cost(state).ok_or(BaError::InitialCostNotFinite)?;
    let n = solver.dim();
    let mut s_mat = solver.st.order.matrix();
    let mut rhs = vec![0.0; n];
    let mut scratch = Vec::new();
    let mut cost = initial_cost;
    let mut lambda = 1.0 / opts.initial_trust_region_radius;
    let mut nu = 2.0;
    let mut iterations = 0;
    let mut successful = 0;
    let mut history = Vec::new();
    let mut lz = solver.linearize(state);
    let termination = loop {
        let gmax = lz
            .grad_c
            .iter()
            .copied()
            .chain(lz.grad_p.iter().flat_map(|g| g.iter().copied()))
            .fold(0.0f64, |m, g| m.max(g.abs()));
        if gmax <= opts.gradient_tolerance {
            break TerminationReason::GradientTolerance;
        }
        if iterations >= opts.max_iterations {
            break TerminationReason::MaxIterations;
        }
        if lambda > 1e32 {
            break TerminationReason::NoProgress;
        }
        iterations += 1;
        let v_inv = solver.reduce(&lz, lambda, &mut s_mat, &mut rhs);
        let step = match s_mat.factor() {
            Ok(()) => {
                let mut dc = rhs.clone();
                solver.st.order.solve(&s_mat, &mut dc, &mut scratch);
                let dp: Vec<Vector3<f64>> = solver
                    .back_substitute(&lz, &v_inv, &dc, true)
                    .into_iter()
                    .map(|d| d.unwrap_or_else(Vector3::zeros))
                    .collect();
                Some((dc, dp))
            }
            Err(_) => None,
        };
        let mut accepted = false;
        if let Some((dc, dp)) = step {
            // Predicted decrease ½ δᵀ(λ D δ − g).
            let mut predicted = 0.0;
            for (a, &d) in dc.iter().enumerate() {
                let damp = if a < n_cameras * C {
                    let c = a / C;
                    if model.camera_fixed(c) {
                        0.0
                    } else {
                        solver.clamp(lz.diag_c[a])
                    }
                } else if solver.free_global[a - n_cameras * C] {
                    solver.clamp(lz.diag_c[a])
                } else {
                    0.0
                };
                predicted += 0.5 * d * (lambda * damp * d - lz.grad_c[a]);
            }
            for (i, d) in dp.iter().enumerate() {
                for a in 0..3 {
                    predicted += 0.5
                        * d[a]
                        * (lambda * solver.clamp(lz.diag_p[i][a]) * d[a] - lz.grad_p[i][a]);
                }
            }
            let step_norm = (dc.iter().map(|x| x * x).sum::<f64>()
                + dp.iter().map(|d| d.norm_squared()).sum::<f64>())
            .sqrt();
            let x_norm = state
                .points
                .iter()
                .map(|p| p.norm_squared())
                .sum::<f64>()
                .sqrt();
            if step_norm <= opts.parameter_tolerance * (x_norm + opts.parameter_tolerance) {
                history.push(cost);
                break TerminationReason::ParameterTolerance;
            }
            let trial = solver.apply(state, &dc, &dp);
            if let Some(new_cost) = solver.cost(&trial).filter(|_| predicted > 0.0) {
                let rho = (cost - new_cost) / predicted;
                if rho > opts.min_relative_decrease {
                    accepted = true;
                    let rel = (cost - new_cost) / cost.max(f64::MIN_POSITIVE);
                    *state = trial;
                    cost = new_cost;
                    successful += 1;
                    lambda *= (1.0f64 / 3.0).max(1.0 - (2.0 * rho - 1.0).powi(3));
                    nu = 2.0;
                    history.push(cost);
                    if rel <= opts.function_tolerance {
                        break TerminationReason::FunctionTolerance;
                    }
                    lz = solver.linearize(state);
                }
            }
        }
        if !accepted {
            history.push(cost);
            lambda *= nu;
            nu *= 2.0;
        }
    };
    let (point_covariances, point_pose_covariance) = if opts.point_covariance {
        let (marginal, joint) = solver.covariances(state, opts.covariance_points);
        (Some(marginal), joint)
    } else {
        (None, None)
    };
    Ok(SolverSummary {
        initial_cost,
        final_cost: cost,
        iterations,
        successful_iterations: successful,
        termination,
        wall_time_s: start.elapsed().as_secs_f64(),
        excluded_observations,
        cost_history: history,
        point_covariances,
        point_pose_covariance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ba::model::{GlobalPrior, Linearization, Prior};
    use nalgebra::{DVector, Vector2, Vector3};

    /// A linear toy: camera c sees point X at `(X.x + a_c X.z + t_c.x + o_k.x, X.y + b_c X.z + t_c.y + o_k.y)`,
    /// with a per-camera offset `t_c` and one of `K` shared offsets `o_k` (k = the camera's group in time),
    /// unit priors on both. `local` declares the true support of the shared block; without it every
    /// coordinate is declared, as a model that does not override [`BundleModel::global_support`].
    struct Toy {
        groups: usize,
        n_cameras: usize,
        local: bool,
    }

    const K: usize = 4;

    impl Toy {
        fn group(&self, c: usize) -> usize {
            c * self.groups / self.n_cameras
        }
        fn slopes(c: usize) -> (f64, f64) {
            let t = c as f64;
            ((0.3 * t).sin(), (0.7 * t).cos())
        }
    }

    impl BundleModel<2, { 2 * K }> for Toy {
        type Camera = Vector2<f64>;
        type Global = SVector<f64, { 2 * K }>;

        fn residual(
            &self,
            obs: &Observation,
            camera: &Vector2<f64>,
            global: &Self::Global,
            x: &Vector3<f64>,
        ) -> Option<Vector2<f64>> {
            let (a, b) = Self::slopes(obs.camera);
            let k = self.group(obs.camera);
            let o = Vector2::new(global[2 * k], global[2 * k + 1]);
            Some(Vector2::new(x.x + a * x.z, x.y + b * x.z) + camera + o - obs.observed)
        }

        fn linearize(
            &self,
            obs: &Observation,
            camera: &Vector2<f64>,
            global: &Self::Global,
            x: &Vector3<f64>,
        ) -> Option<Linearization<2, { 2 * K }>> {
            let (a, b) = Self::slopes(obs.camera);
            let k = self.group(obs.camera);
            let mut d_global = SMatrix::<f64, 2, { 2 * K }>::zeros();
            d_global[(0, 2 * k)] = 1.0;
            d_global[(1, 2 * k + 1)] = 1.0;
            Some(Linearization {
                residual: self.residual(obs, camera, global, x)?,
                d_camera: SMatrix::identity(),
                d_point: SMatrix::<f64, 2, 3>::new(1.0, 0.0, a, 0.0, 1.0, b),
                d_global,
            })
        }

        fn camera_plus(&self, camera: &Vector2<f64>, delta: &SVector<f64, 2>) -> Vector2<f64> {
            camera + delta
        }

        fn global_plus(
            &self,
            global: &Self::Global,
            delta: &SVector<f64, { 2 * K }>,
        ) -> Self::Global {
            global + delta
        }

        fn camera_prior(&self, _index: usize, camera: &Vector2<f64>) -> Option<Prior<2>> {
            Some(Prior {
                residual: *camera,
                jacobian: SMatrix::identity(),
            })
        }

        fn global_prior(&self, global: &Self::Global) -> Option<GlobalPrior> {
            Some(GlobalPrior {
                residual: DVector::from_column_slice(global.as_slice()),
                jacobian: DMatrix::identity(2 * K, 2 * K),
            })
        }

        fn global_prior_couples(&self, _a: usize, _b: usize) -> bool {
            !self.local
        }

        fn global_support(&self, index: usize) -> [bool; 2 * K] {
            let mut s = [!self.local; 2 * K];
            let k = self.group(index);
            s[2 * k] = true;
            s[2 * k + 1] = true;
            s
        }
    }

    /// Cameras in time order along a line, each point seen by a run of neighbouring cameras.
    fn problem(
        n_cameras: usize,
        n_points: usize,
    ) -> (BundleState<Vector2<f64>, SVector<f64, 8>>, Vec<Observation>) {
        let mut obs = Vec::new();
        let mut points = Vec::new();
        for i in 0..n_points {
            let truth = Vector3::new(
                i as f64,
                (i as f64 * 0.37).sin(),
                2.0 + (i as f64 * 0.11).cos(),
            );
            points.push(truth + Vector3::new(0.3, -0.2, 0.4));
            let c0 = i * n_cameras / n_points;
            for c in c0..(c0 + 6).min(n_cameras) {
                let (a, b) = Toy::slopes(c);
                let noise = Vector2::new(
                    (7.1 * (i * 31 + c) as f64).sin(),
                    (3.3 * (i * 17 + c) as f64).cos(),
                ) * 0.05;
                obs.push(Observation {
                    camera: c,
                    point: i,
                    observed: Vector2::new(truth.x + a * truth.z, truth.y + b * truth.z) + noise,
                    sigma_scale: 1.0,
                });
            }
        }
        let state = BundleState {
            cameras: vec![Vector2::zeros(); n_cameras],
            global: SVector::zeros(),
            points,
        };
        (state, obs)
    }

    #[test]
    fn a_shared_block_declared_local_solves_the_same_in_a_smaller_profile() {
        let (state, obs) = problem(40, 60);
        let opts = SolverOptions {
            point_covariance: true,
            ..SolverOptions::default()
        };
        let mut results = Vec::new();
        for local in [false, true] {
            let model = Toy {
                groups: K,
                n_cameras: 40,
                local,
            };
            let (solver, _) = Solver::new(&model, &state, &obs, &opts).unwrap();
            let stored = solver.st.order.matrix().stored();
            let mut s = state.clone();
            let summary = solve(&model, &mut s, &obs, &opts).unwrap();
            results.push((stored, s, summary));
        }
        let ((dense, a, sa), (local, b, sb)) = (&results[0], &results[1]);
        // The local model's shared rows sit among their group's cameras.
        println!("stored entries: every coordinate declared {dense}, local {local}");
        assert!(*local < dense - 2 * 2 * 40, "{local} vs {dense}");
        assert!((sa.final_cost - sb.final_cost).abs() < 1e-9 * sa.final_cost.max(1.0));
        for (p, q) in a.points.iter().zip(&b.points) {
            assert!((p - q).norm() < 1e-9);
        }
        assert!((a.global - b.global).norm() < 1e-9);
        let (ca, cb) = (
            sa.point_covariances.as_ref().unwrap(),
            sb.point_covariances.as_ref().unwrap(),
        );
        assert!(ca.iter().filter(|c| c.is_some()).count() > 50);
        for (p, q) in ca.iter().zip(cb) {
            match (p, q) {
                (Some(p), Some(q)) => assert!((p - q).norm() < 1e-9),
                (p, q) => assert_eq!(p.is_some(), q.is_some()),
            }
        }
        assert!(sa.final_cost < 0.1 * sa.initial_cost);
    }
}
