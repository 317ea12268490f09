//! awmvs-fusion: depth-map filtering and fusion into a point cloud (no tensors).
//!
//! The pipeline of D²HC-RMVSNet's `fusion.py` (mvs-notes §2.7), per reference view:
//! 1. **photometric filter**: keep pixels whose confidence is `>= conf_threshold` (0.25, the
//!    AWMVS paper);
//! 2. **dynamic geometric consistency** ([`check_consistency`]): round trip each pixel through
//!    each source view; at level `i` (2..=10) a source agrees when the reprojection error is
//!    `< i·max(1/4, 0.08·width/planes)` px and the depth error `< i·0.54` of the view's
//!    hypothesis spacing (the default, [`FusionConfig::adaptive`]; the paper's `< i/4` px and
//!    `< i/1300` relative error with [`FusionConfig::paper`], which the adaptive rule
//!    reproduces on DTU at 1600x1200 over 512 planes); keep the pixel if at some level `i` at
//!    least `i` sources agree;
//! 3. **mean fusion**: average the reference depth with the reprojected depths of the sources
//!    that agree at the loosest level, back-project with the reference camera, colour from the
//!    reference image.
//!
//! [`FusionMethod::Visibility`] replaces 2–3 by Vis-MVSNet-style visibility fusion
//! ([`visibility`]). Every threshold is a [`FusionConfig`] field. Views run in parallel (rayon)
//! and the output order is fixed (views in input order, pixels row-major), so results do not
//! depend on the thread count.
//!
//! # The folder `awmvs fuse OUT` reads (what `awmvs predict` writes)
//!
//! ```text
//! OUT/depth/%08d.pfm           z-depth per view (0 = none); the views are the ids found here
//! OUT/confidence/%08d.pfm      confidence, same size (optional: without it the photometric
//!                              filter is skipped, with a note)
//! OUT/cams/%08d_cam.txt        MVSNet cam.txt of the depth map's resolution (required per view)
//! OUT/images/%08d.png|.jpg     the image at that resolution, for colours (optional: grey /
//!                              no colour; another size is looked up by scaled coordinates)
//! OUT/pair.txt                 source views per reference view (required)
//! ```
//!
//! Views may have different sizes (each is handled at its own resolution). Sources listed in
//! `pair.txt` without a depth map are skipped (noted); a view without usable sources gives no
//! points (noted); fewer than two views, no view with enough sources, or no point left are
//! errors that say why.
//!
//! # What it writes
//!
//! ```text
//! OUT/points.ply                         binary little endian: x y z (float), red green blue
//!                                        (uchar, when images exist), num_views (float)
//! OUT/masks/%08d_{photo,geo,final}.png   8-bit, 255 = kept
//! OUT/fusion.toml                        the effective config (written last)
//! ```
//! All files are written atomically (awmvs-io).

pub mod config;
pub mod consistency;
pub mod error;
pub mod fuse;
pub mod layout;
pub mod visibility;

pub use config::{
    DepthTolerance, FusionConfig, FusionMethod, FusionPreset, PixelTolerance, PlyEncoding,
    VisibilityConfig,
};
pub use consistency::{
    Consistency, DepthView, LevelLimit, Levels, PairGeometry, RoundTrip, Sweep, check_consistency,
    check_consistency_with_sweep,
};
pub use error::FusionError;
pub use fuse::{
    FusionResult, FusionView, MASK_FINAL, MASK_GEO, MASK_PHOTO, MASK_VALID, NUM_VIEWS_PROPERTY,
    ViewFusion, ViewReport, fuse_scene, fuse_view, progress_steps,
};
pub use layout::{LoadedViews, load_views, write_outputs};
