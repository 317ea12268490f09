//! Pinhole cameras (K, R, t), projection, resizing and plane-induced homographies.

use crate::GeometryError;
use glam::{DMat3, DMat4, DVec2, DVec3, DVec4};

/// Largest `|R^T R - I|` (max abs entry) accepted for a rotation read from a file.
/// Text cameras carry 6–9 significant digits, so exact orthonormality is not expected.
pub const ROTATION_TOLERANCE: f64 = 1e-3;

/// A pinhole camera: intrinsics `K` and the world-to-camera pose `X_cam = R X_world + t`.
///
/// Pixel (col c, row r) has its centre at `(u, v) = (c, r)`; `(u, v, 1) ~ K X_cam`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Camera {
    k: DMat3,
    k_inv: DMat3,
    r: DMat3,
    t: DVec3,
}

/// Builds a matrix from rows (glam stores columns).
pub fn mat3_from_rows(rows: [[f64; 3]; 3]) -> DMat3 {
    DMat3::from_cols_array_2d(&rows).transpose()
}

/// The rows of a matrix, `rows[i][j] = m[i][j]`.
pub fn mat3_rows(m: &DMat3) -> [[f64; 3]; 3] {
    m.transpose().to_cols_array_2d()
}

fn check_finite(what: &'static str, values: &[f64]) -> Result<(), GeometryError> {
    match values.iter().find(|v| !v.is_finite()) {
        Some(&value) => Err(GeometryError::NonFinite { what, value }),
        None => Ok(()),
    }
}

impl Camera {
    /// Validates and builds a camera.
    ///
    /// Rejects non-finite entries, a singular `K` and an `R` that is not a proper rotation
    /// (within [`ROTATION_TOLERANCE`]).
    pub fn new(k: DMat3, r: DMat3, t: DVec3) -> Result<Self, GeometryError> {
        check_finite("intrinsic matrix K", &k.to_cols_array())?;
        check_finite("rotation R", &r.to_cols_array())?;
        check_finite("translation t", &t.to_array())?;
        let det = k.determinant();
        // Relative test: a K scaled to tiny pixels is still fine.
        let scale = k.to_cols_array().iter().fold(0.0f64, |a, v| a.max(v.abs()));
        if scale == 0.0 || det.abs() <= 1e-12 * scale.powi(3) {
            return Err(GeometryError::SingularIntrinsics { det });
        }
        let rtr = r.transpose() * r - DMat3::IDENTITY;
        let orthogonality_error = rtr
            .to_cols_array()
            .iter()
            .fold(0.0f64, |a, v| a.max(v.abs()));
        let rdet = r.determinant();
        if orthogonality_error > ROTATION_TOLERANCE || rdet <= 0.0 {
            return Err(GeometryError::NotARotation {
                orthogonality_error,
                det: rdet,
            });
        }
        Ok(Self {
            k,
            k_inv: k.inverse(),
            r,
            t,
        })
    }

    /// Builds a camera from a 4x4 world-to-camera extrinsic `[R|t; 0 0 0 1]` (rows) and K (rows).
    pub fn from_matrices(
        extrinsic: [[f64; 4]; 4],
        k: [[f64; 3]; 3],
    ) -> Result<Self, GeometryError> {
        check_finite("extrinsic", extrinsic.as_flattened())?;
        let last = extrinsic[3];
        if last[0].abs() > 1e-9
            || last[1].abs() > 1e-9
            || last[2].abs() > 1e-9
            || (last[3] - 1.0).abs() > 1e-9
        {
            return Err(GeometryError::BadExtrinsicRow { row: last });
        }
        let r = mat3_from_rows([
            [extrinsic[0][0], extrinsic[0][1], extrinsic[0][2]],
            [extrinsic[1][0], extrinsic[1][1], extrinsic[1][2]],
            [extrinsic[2][0], extrinsic[2][1], extrinsic[2][2]],
        ]);
        let t = DVec3::new(extrinsic[0][3], extrinsic[1][3], extrinsic[2][3]);
        Self::new(mat3_from_rows(k), r, t)
    }

    /// A camera at `center` looking at `target`, with image "down" (+y) as close to
    /// `world_down` as possible. Handy for synthetic rigs and tests.
    pub fn look_at(
        k: DMat3,
        center: DVec3,
        target: DVec3,
        world_down: DVec3,
    ) -> Result<Self, GeometryError> {
        let z = (target - center).normalize();
        let x = world_down.cross(z).normalize();
        let y = z.cross(x);
        // Rows of R are the camera axes expressed in world coordinates.
        let r = DMat3::from_cols(x, y, z).transpose();
        if !r.is_finite() {
            return Err(GeometryError::NotARotation {
                orthogonality_error: f64::NAN,
                det: f64::NAN,
            });
        }
        Self::new(k, r, -(r * center))
    }

    /// Intrinsic matrix K.
    pub fn k(&self) -> DMat3 {
        self.k
    }

    /// K⁻¹, precomputed.
    pub fn k_inv(&self) -> DMat3 {
        self.k_inv
    }

    /// World-to-camera rotation.
    pub fn rotation(&self) -> DMat3 {
        self.r
    }

    /// World-to-camera translation.
    pub fn translation(&self) -> DVec3 {
        self.t
    }

    /// The 4x4 world-to-camera extrinsic as rows.
    pub fn extrinsic_rows(&self) -> [[f64; 4]; 4] {
        let r = mat3_rows(&self.r);
        [
            [r[0][0], r[0][1], r[0][2], self.t.x],
            [r[1][0], r[1][1], r[1][2], self.t.y],
            [r[2][0], r[2][1], r[2][2], self.t.z],
            [0.0, 0.0, 0.0, 1.0],
        ]
    }

    /// K as rows.
    pub fn k_rows(&self) -> [[f64; 3]; 3] {
        mat3_rows(&self.k)
    }

    /// `[K R | K t; 0 0 0 1]`, the 4x4 "projection matrix" MVSNet-style code multiplies.
    pub fn projection_4x4(&self) -> DMat4 {
        let kr = self.k * self.r;
        let kt = self.k * self.t;
        DMat4::from_cols(
            kr.x_axis.extend(0.0),
            kr.y_axis.extend(0.0),
            kr.z_axis.extend(0.0),
            DVec4::new(kt.x, kt.y, kt.z, 1.0),
        )
    }

    /// Camera centre in world coordinates, `-Rᵀ t`.
    pub fn center(&self) -> DVec3 {
        -(self.r.transpose() * self.t)
    }

    /// Unit viewing direction (the optical axis) in world coordinates.
    pub fn view_direction(&self) -> DVec3 {
        self.r.row(2)
    }

    pub fn cam_from_world(&self, x_world: DVec3) -> DVec3 {
        self.r * x_world + self.t
    }

    pub fn world_from_cam(&self, x_cam: DVec3) -> DVec3 {
        self.r.transpose() * (x_cam - self.t)
    }

    /// Pixel and z-depth of a world point; `None` if it is not in front of the camera.
    pub fn project(&self, x_world: DVec3) -> Option<(DVec2, f64)> {
        let xc = self.cam_from_world(x_world);
        if xc.z <= 0.0 {
            return None;
        }
        Some((self.project_camera_point(xc), xc.z))
    }

    /// Pixel of a camera-frame point (any z ≠ 0).
    pub fn project_camera_point(&self, x_cam: DVec3) -> DVec2 {
        let p = self.k * x_cam;
        DVec2::new(p.x / p.z, p.y / p.z)
    }

    /// Camera-frame point at z-depth `depth` through pixel `pixel`.
    pub fn back_project_camera(&self, pixel: DVec2, depth: f64) -> DVec3 {
        let ray = self.k_inv * pixel.extend(1.0);
        ray * (depth / ray.z)
    }

    /// World point at z-depth `depth` through pixel `pixel`.
    pub fn back_project(&self, pixel: DVec2, depth: f64) -> DVec3 {
        self.world_from_cam(self.back_project_camera(pixel, depth))
    }

    /// The camera of the same view after resizing the image from `from` to `to` pixels
    /// (`(width, height)`).
    ///
    /// With pixel centres at integers, the continuous map is `u' = (u + ½)·sx − ½`
    /// with `sx = to_w / from_w`, so `fx' = sx·fx` and `cx' = sx·(cx + ½) − ½`.
    /// (MVSNet-style code uses `cx' = sx·cx`, which is off by `(sx − 1)/2` px.)
    pub fn resized(&self, from: (usize, usize), to: (usize, usize)) -> Result<Self, GeometryError> {
        if from.0 == 0 || from.1 == 0 || to.0 == 0 || to.1 == 0 {
            return Err(GeometryError::BadImageSize {
                from_w: from.0,
                from_h: from.1,
                to_w: to.0,
                to_h: to.1,
                why: "sizes must be positive",
            });
        }
        let sx = to.0 as f64 / from.0 as f64;
        let sy = to.1 as f64 / from.1 as f64;
        // Pixel map A: u' = sx·u + (sx − 1)/2, v' likewise; K' = A·K.
        let a = mat3_from_rows([
            [sx, 0.0, 0.5 * (sx - 1.0)],
            [0.0, sy, 0.5 * (sy - 1.0)],
            [0.0, 0.0, 1.0],
        ]);
        Self::new(a * self.k, self.r, self.t)
    }

    /// The camera after cropping the image so that pixel `(x0, y0)` becomes `(0, 0)`.
    pub fn cropped(&self, x0: f64, y0: f64) -> Self {
        let a = mat3_from_rows([[1.0, 0.0, -x0], [0.0, 1.0, -y0], [0.0, 0.0, 1.0]]);
        let k = a * self.k;
        Self {
            k,
            k_inv: k.inverse(),
            r: self.r,
            t: self.t,
        }
    }

    /// Pose of `other` relative to `self`, `other_from_self`: `(R, t)` with
    /// `X_other = R X_self + t` (camera frames).
    pub fn relative_pose_to(&self, other: &Camera) -> (DMat3, DVec3) {
        let r_other_from_self = other.r * self.r.transpose();
        (r_other_from_self, other.t - r_other_from_self * self.t)
    }
}

/// The homography induced by the fronto-parallel plane `z = depth` of the reference camera:
/// maps a homogeneous reference pixel to the homogeneous pixel of the same plane point in `src`.
///
/// `H = K_s (R + t nᵀ / d) K_r⁻¹` with `(R, t)` = src_from_ref and `n = (0, 0, 1)`.
pub fn plane_homography(reference: &Camera, src: &Camera, depth: f64) -> DMat3 {
    let (r_src_from_ref, t_src_from_ref) = reference.relative_pose_to(src);
    let n_over_d = DVec3::new(0.0, 0.0, 1.0 / depth);
    // t nᵀ has columns t·n_j.
    let tn = DMat3::from_cols(
        t_src_from_ref * n_over_d.x,
        t_src_from_ref * n_over_d.y,
        t_src_from_ref * n_over_d.z,
    );
    src.k * (r_src_from_ref + tn) * reference.k_inv
}

/// The rotation of a quaternion `(qw, qx, qy, qz)` after normalising it (COLMAP's
/// `qvec2rotmat`, Hamilton convention); `None` for a zero or non-finite quaternion.
pub fn quaternion_to_rotation(q: [f64; 4]) -> Option<DMat3> {
    let n = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(n.is_finite() && n > 0.0) {
        return None;
    }
    let [w, x, y, z] = q.map(|v| v / n);
    Some(mat3_from_rows([
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - w * z),
            2.0 * (x * z + w * y),
        ],
        [
            2.0 * (x * y + w * z),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - w * x),
        ],
        [
            2.0 * (x * z - w * y),
            2.0 * (y * z + w * x),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ]))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn k(fx: f64, fy: f64, cx: f64, cy: f64) -> DMat3 {
        mat3_from_rows([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    }

    fn rig() -> (Camera, Camera) {
        let a = Camera::look_at(
            k(500.0, 510.0, 319.5, 239.5),
            DVec3::new(0.0, 0.0, -5.0),
            DVec3::ZERO,
            DVec3::Y,
        )
        .unwrap();
        let b = Camera::look_at(
            k(450.0, 450.0, 300.0, 250.0),
            DVec3::new(1.5, -0.5, -4.5),
            DVec3::new(0.1, 0.0, 0.0),
            DVec3::Y,
        )
        .unwrap();
        (a, b)
    }

    #[test]
    fn identity_camera_projects_analytically() {
        let cam = Camera::new(k(100.0, 200.0, 10.0, 20.0), DMat3::IDENTITY, DVec3::ZERO).unwrap();
        let (p, z) = cam.project(DVec3::new(1.0, 2.0, 4.0)).unwrap();
        assert_eq!(z, 4.0);
        assert!((p - DVec2::new(10.0 + 25.0, 20.0 + 100.0)).length() < 1e-12);
        assert!(cam.project(DVec3::new(0.0, 0.0, -1.0)).is_none());
        // The principal point back-projects onto the optical axis.
        let x = cam.back_project(DVec2::new(10.0, 20.0), 3.0);
        assert!((x - DVec3::new(0.0, 0.0, 3.0)).length() < 1e-12);
    }

    #[test]
    fn look_at_puts_target_on_the_principal_point() {
        let (a, b) = rig();
        let (p, z) = a.project(DVec3::ZERO).unwrap();
        assert!((p - DVec2::new(319.5, 239.5)).length() < 1e-9);
        assert!((z - 5.0).abs() < 1e-12);
        assert!((a.center() - DVec3::new(0.0, 0.0, -5.0)).length() < 1e-12);
        let (p, _) = b.project(DVec3::new(0.1, 0.0, 0.0)).unwrap();
        assert!((p - DVec2::new(300.0, 250.0)).length() < 1e-9);
    }

    #[test]
    fn homography_maps_points_of_the_plane() {
        let (a, b) = rig();
        let depth = 4.2;
        let h = plane_homography(&a, &b, depth);
        for (u, v) in [(0.0, 0.0), (100.0, 400.0), (639.0, 12.5), (319.5, 239.5)] {
            let x = a.back_project(DVec2::new(u, v), depth);
            let (expected, _) = b.project(x).unwrap();
            let q = h * DVec3::new(u, v, 1.0);
            let got = DVec2::new(q.x / q.z, q.y / q.z);
            assert!((got - expected).length() < 1e-9, "{got} vs {expected}");
        }
        // Same camera: the identity for every depth.
        let hi = plane_homography(&a, &a, 7.0);
        assert!(
            (hi - DMat3::IDENTITY)
                .to_cols_array()
                .iter()
                .all(|v| v.abs() < 1e-12)
        );
    }

    #[test]
    fn resize_keeps_pixel_centres_consistent() {
        let (a, _) = rig();
        let r = a.resized((640, 480), (160, 120)).unwrap();
        // The centre of the top-left 4x4 block (1.5, 1.5) becomes the centre of pixel 0.
        let x = a.back_project(DVec2::new(1.5, 1.5), 3.0);
        let (p, _) = r.project(x).unwrap();
        assert!((p - DVec2::ZERO).length() < 1e-9, "{p}");
        // The image centre stays the image centre.
        let x = a.back_project(DVec2::new(319.5, 239.5), 3.0);
        let (p, _) = r.project(x).unwrap();
        assert!((p - DVec2::new(79.5, 59.5)).length() < 1e-9);
        assert!(a.resized((0, 1), (1, 1)).is_err());
    }

    #[test]
    fn crop_shifts_the_principal_point() {
        let (a, _) = rig();
        let c = a.cropped(10.0, 4.0);
        let x = DVec3::new(0.3, -0.2, 1.0);
        let (p0, _) = a.project(x).unwrap();
        let (p1, _) = c.project(x).unwrap();
        assert!((p0 - p1 - DVec2::new(10.0, 4.0)).length() < 1e-9);
    }

    #[test]
    fn bad_cameras_are_refused() {
        assert!(matches!(
            Camera::new(k(0.0, 100.0, 1.0, 1.0), DMat3::IDENTITY, DVec3::ZERO),
            Err(GeometryError::SingularIntrinsics { .. })
        ));
        assert!(matches!(
            Camera::new(k(f64::NAN, 100.0, 1.0, 1.0), DMat3::IDENTITY, DVec3::ZERO),
            Err(GeometryError::NonFinite { .. })
        ));
        assert!(matches!(
            Camera::new(k(1.0, 1.0, 0.0, 0.0), DMat3::IDENTITY * 2.0, DVec3::ZERO),
            Err(GeometryError::NotARotation { .. })
        ));
        let mirror = mat3_from_rows([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        assert!(Camera::new(k(1.0, 1.0, 0.0, 0.0), mirror, DVec3::ZERO).is_err());
        let mut e = Camera::new(k(1.0, 1.0, 0.0, 0.0), DMat3::IDENTITY, DVec3::ZERO)
            .unwrap()
            .extrinsic_rows();
        e[3][0] = 0.5;
        assert!(matches!(
            Camera::from_matrices(e, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
            Err(GeometryError::BadExtrinsicRow { .. })
        ));
    }

    #[test]
    fn matrices_round_trip() {
        let (a, _) = rig();
        let b = Camera::from_matrices(a.extrinsic_rows(), a.k_rows()).unwrap();
        assert_eq!(a.extrinsic_rows(), b.extrinsic_rows());
        assert_eq!(a.k_rows(), b.k_rows());
        // projection_4x4 agrees with project().
        let x = DVec3::new(0.2, 0.1, 0.3);
        let p = a.projection_4x4() * x.extend(1.0);
        let (q, z) = a.project(x).unwrap();
        assert!((DVec2::new(p.x / p.z, p.y / p.z) - q).length() < 1e-9);
        assert!((p.z - z).abs() < 1e-12);
    }

    proptest! {
        #[test]
        fn project_back_project_is_identity(
            u in -50.0f64..700.0, v in -50.0f64..500.0, depth in 0.01f64..1e4,
            fx in 50.0f64..5000.0, fy in 50.0f64..5000.0, cx in 0.0f64..640.0, cy in 0.0f64..480.0,
            ex in -10.0f64..10.0, ey in -10.0f64..10.0, ez in -20.0f64..-1.0,
        ) {
            let cam = Camera::look_at(k(fx, fy, cx, cy), DVec3::new(ex, ey, ez), DVec3::ZERO, DVec3::Y).unwrap();
            let x = cam.back_project(DVec2::new(u, v), depth);
            let (p, z) = cam.project(x).unwrap();
            prop_assert!((p - DVec2::new(u, v)).length() < 1e-9, "{p} vs ({u}, {v})");
            prop_assert!((z - depth).abs() <= 1e-9 * depth.max(1.0));
        }
    }
}
