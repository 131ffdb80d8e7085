//! The interface between the solver and a camera model.

use nalgebra::{DMatrix, DVector, SMatrix, SVector, Vector2, Vector3};

/// One image measurement of a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// Camera (pose) index.
    pub camera: usize,
    /// Point index.
    pub point: usize,
    /// Measured image position (the model's units, e.g. pixels).
    pub observed: Vector2<f64>,
    /// This measurement's 1σ relative to the model's (1 for equal weights): the models divide the residual
    /// by it, so an observation with `sigma_scale` 2 weighs a quarter.
    pub sigma_scale: f64,
}

/// Residual and Jacobian blocks of one observation at the current estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linearization<const C: usize, const G: usize> {
    /// Residual `predicted − observed` (already whitened).
    pub residual: Vector2<f64>,
    /// ∂r/∂(camera tangent), 2×C.
    pub d_camera: SMatrix<f64, 2, C>,
    /// ∂r/∂(point), 2×3.
    pub d_point: SMatrix<f64, 2, 3>,
    /// ∂r/∂(global tangent), 2×G.
    pub d_global: SMatrix<f64, 2, G>,
}

/// A whitened prior residual on one parameter block and its Jacobian.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prior<const N: usize> {
    /// Whitened residual.
    pub residual: SVector<f64, N>,
    /// ∂residual/∂tangent.
    pub jacobian: SMatrix<f64, N, N>,
}

/// A whitened prior on the shared block: `residual` (any number of rows) and its Jacobian with respect to the
/// block's tangent (rows × G). Sized at run time and kept on the heap: a survey's shared block grows with its
/// attitude-bias knots (3 per knot), and a G × G matrix of a few hundred dimensions does not belong on a stack.
#[derive(Debug, Clone, PartialEq)]
pub struct GlobalPrior {
    /// Whitened residual.
    pub residual: DVector<f64>,
    /// ∂residual/∂tangent, `residual.len()` × G.
    pub jacobian: DMatrix<f64>,
}

/// A camera model for the bundle adjuster: `C` tangent dimensions per camera, `G` for the block shared by every
/// camera (boresight, calibration; 0 when absent).
pub trait BundleModel<const C: usize, const G: usize> {
    /// Per-camera state (e.g. rotation, translation, intrinsics).
    type Camera: Clone;
    /// Shared state.
    type Global: Clone;

    /// Residual of one observation, or `None` when the prediction is undefined (point on or behind the camera
    /// plane, non-finite values).
    fn residual(
        &self,
        obs: &Observation,
        camera: &Self::Camera,
        global: &Self::Global,
        point: &Vector3<f64>,
    ) -> Option<Vector2<f64>>;

    /// Residual and analytic Jacobian blocks, or `None` as for [`BundleModel::residual`].
    fn linearize(
        &self,
        obs: &Observation,
        camera: &Self::Camera,
        global: &Self::Global,
        point: &Vector3<f64>,
    ) -> Option<Linearization<C, G>>;

    /// `camera ⊞ delta`.
    fn camera_plus(&self, camera: &Self::Camera, delta: &SVector<f64, C>) -> Self::Camera;

    /// `global ⊞ delta`.
    fn global_plus(&self, global: &Self::Global, delta: &SVector<f64, G>) -> Self::Global;

    /// Prior on camera `index`, if any.
    fn camera_prior(&self, _index: usize, _camera: &Self::Camera) -> Option<Prior<C>> {
        None
    }

    /// Prior on point `index`, if any: a point whose position is known (a control point, e.g. a conductor's
    /// attachment at a surveyed tower) constrains the cameras that see it.
    fn point_prior(&self, _index: usize, _point: &Vector3<f64>) -> Option<Prior<3>> {
        None
    }

    /// Prior on the global block, if any.
    fn global_prior(&self, _global: &Self::Global) -> Option<GlobalPrior> {
        None
    }

    /// Which global tangent coordinates are free; fixed ones get a zero step.
    fn global_free(&self) -> [bool; G] {
        [true; G]
    }

    /// Which shared-block tangent coordinates the observations of camera `index` depend on (a survey's attitude
    /// bias: the two knots around the keyframe's time). The solver keeps the other columns of those
    /// observations' `d_global` at zero and leaves them out of the reduced system's profile, so a shared block
    /// that is mostly local in time costs little to factor. Every coordinate by default.
    fn global_support(&self, _index: usize) -> [bool; G] {
        [true; G]
    }

    /// Whether the shared block's prior ([`BundleModel::global_prior`]) can couple coordinates `a` and `b ≠ a`
    /// (a nonzero `(JᵀJ)_ab`); the solver leaves the pairs declared `false` out of the reduced system. Every
    /// pair by default.
    fn global_prior_couples(&self, _a: usize, _b: usize) -> bool {
        true
    }

    /// Whether camera `index` is held fixed.
    fn camera_fixed(&self, _index: usize) -> bool {
        false
    }
}
