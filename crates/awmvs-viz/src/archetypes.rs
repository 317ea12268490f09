//! Our cameras, images, depth and confidence maps as rerun archetypes.

use awmvs_core::{Camera, DepthMap, Grid, RgbImage};
use awmvs_io::DepthLine;

/// Image size when a view has only a camera: twice the principal point (centred), in our
/// convention of pixel centres at integers (cx = (w − 1) / 2).
pub(crate) fn size_from_principal_point(camera: &Camera) -> (usize, usize) {
    let k = camera.k_rows();
    let side = |c: f64| (2.0 * c + 1.0).round().max(1.0) as usize;
    (side(k[0][2]), side(k[1][2]))
}

/// The camera as rerun sees it: the pose of the camera in the world and its pinhole.
///
/// Our cameras map world to camera (OpenCV: X_cam = R X_world + t); rerun's `Transform3D` is
/// parent (world) from child (camera): rotation Rᵀ and translation the centre C = −Rᵀ t. Rerun
/// puts pixel corners at integers (the centre of a w-wide image is at w/2), we put pixel
/// centres there, so the principal point moves by half a pixel.
pub(crate) fn camera_archetypes(
    camera: &Camera,
    (w, h): (usize, usize),
) -> (rerun::Transform3D, rerun::Pinhole) {
    let r = camera.extrinsic_rows();
    let centre = camera.center();
    // Mat3x3 takes columns: the columns of Rᵀ are the rows of R.
    let r_t = [0, 1, 2].map(|i| [r[i][0] as f32, r[i][1] as f32, r[i][2] as f32]);
    let transform = rerun::Transform3D::from_translation_mat3x3(
        [centre.x as f32, centre.y as f32, centre.z as f32],
        rerun::Mat3x3::from(r_t),
    );
    let k = camera.k_rows();
    // Columns of K, principal point shifted to rerun's pixel convention.
    let k_cols = [
        [k[0][0] as f32, k[1][0] as f32, k[2][0] as f32],
        [k[0][1] as f32, k[1][1] as f32, k[2][1] as f32],
        [
            (k[0][2] + 0.5) as f32,
            (k[1][2] + 0.5) as f32,
            k[2][2] as f32,
        ],
    ];
    let pinhole = rerun::Pinhole::new(rerun::Mat3x3::from(k_cols))
        .with_resolution([w as f32, h as f32])
        .with_camera_xyz(rerun::components::ViewCoordinates::RDF);
    (transform, pinhole)
}

fn dims_u32((w, h): (usize, usize)) -> [u32; 2] {
    // Sizes come from files we decoded; a side over u32::MAX cannot be allocated anyway.
    [
        u32::try_from(w).unwrap_or(u32::MAX),
        u32::try_from(h).unwrap_or(u32::MAX),
    ]
}

pub(crate) fn image_archetype(img: &RgbImage) -> rerun::Image {
    let bytes: Vec<u8> = img.data().iter().flatten().copied().collect();
    rerun::Image::from_rgb24(bytes, dims_u32(img.dims()))
}

/// Depth in scene units (meter = 1), no-depth pixels as 0 (rerun's "no data"), coloured over
/// the hypothesis range of the view's cam file.
pub(crate) fn depth_archetype(depth: &DepthMap, line: &DepthLine) -> rerun::DepthImage {
    let bytes: Vec<u8> = depth
        .data()
        .iter()
        .map(|&d| if Grid::is_valid_depth(d) { d } else { 0.0 })
        .flat_map(f32::to_le_bytes)
        .collect();
    let image = rerun::DepthImage::from_data_type_and_bytes(
        bytes,
        dims_u32(depth.dims()),
        rerun::ChannelDatatype::F32,
    )
    .with_meter(1.0);
    match *line {
        DepthLine::Full { min, max, .. } | DepthLine::MinMax { min, max } if min < max => {
            image.with_depth_range([min, max])
        }
        _ => image,
    }
}

/// P at the mode, a float in [0, 1]: a grey image whose pixels show the probability on hover.
pub(crate) fn confidence_archetype(conf: &Grid<f32>) -> rerun::Image {
    let values: Vec<f32> = conf
        .data()
        .iter()
        .map(|&c| if c.is_finite() { c } else { 0.0 })
        .collect();
    rerun::Image::from_elements(&values, dims_u32(conf.dims()), rerun::ColorModel::L)
}
