//! Errors of geometric constructions: invalid cameras, ranges and hypothesis sets.

/// Why a camera, depth range or hypothesis set was rejected.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeometryError {
    /// A matrix or vector entry is NaN or infinite.
    #[error("{what} contains a non-finite value ({value})")]
    NonFinite { what: &'static str, value: f64 },
    /// The intrinsic matrix cannot be inverted (zero focal length or singular).
    #[error(
        "intrinsic matrix K is not invertible (det = {det:e}); expected fx, fy > 0 and K[2][2] = 1"
    )]
    SingularIntrinsics { det: f64 },
    /// The rotation part of the extrinsic is not a proper rotation.
    #[error(
        "extrinsic rotation is not a rotation matrix (|R^T R - I| = {orthogonality_error:.3e}, det = {det:.6}); expected an orthonormal matrix with det +1"
    )]
    NotARotation { orthogonality_error: f64, det: f64 },
    /// The last row of a 4x4 extrinsic is not `0 0 0 1`.
    #[error("last row of the 4x4 extrinsic is {row:?}, expected [0, 0, 0, 1]")]
    BadExtrinsicRow { row: [f64; 4] },
    /// A depth range that is empty, inverted or not positive.
    #[error("depth range [{min}, {max}] is invalid: expected 0 < min < max, both finite")]
    BadDepthRange { min: f64, max: f64 },
    /// A hypothesis set needs at least two planes.
    #[error("{num} depth hypotheses requested: expected at least 2")]
    TooFewHypotheses { num: usize },
    /// Image size that cannot be resized or cropped as asked.
    #[error("cannot map a {from_w}x{from_h} image to {to_w}x{to_h}: {why}")]
    BadImageSize {
        from_w: usize,
        from_h: usize,
        to_w: usize,
        to_h: usize,
        why: &'static str,
    },
}
