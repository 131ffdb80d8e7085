//! Camera geometry on top of the shared [`sagscope_protocol::camera::CameraModel`]: poses, world rays and
//! projection with analytic Jacobians. Projection and distortion themselves are the shared model's; nothing here
//! re-implements them.

pub mod projection;

pub use projection::{Pose, project_with_jacobian, ray_angle_rad};
