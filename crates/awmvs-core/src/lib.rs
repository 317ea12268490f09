//! awmvs-core: the conventions every other crate shares.
//!
//! Cameras follow OpenCV/MVSNet: x right, y down, z forward, `X_cam = R X_world + t`,
//! `(u, v, 1) ~ K X_cam`, and pixel (col c, row r) has its centre at `(u, v) = (c, r)`.
//! Depth is z-depth along the optical axis; 0 or non-finite means "no depth".
//! Geometry is computed in `f64`; rasters are stored in `f32`/`u8`.

pub mod alloc;
pub mod camera;
pub mod colormap;
pub mod error;
pub mod grid;
pub mod hypotheses;
pub mod view_selection;

pub use camera::{Camera, plane_homography};
pub use error::GeometryError;
pub use glam::{DMat3, DMat4, DVec2, DVec3, DVec4};
pub use grid::{DepthMap, Grid, RgbImage};
pub use hypotheses::{DepthHypotheses, DepthRange, DepthSampling, local_spacing};
