//! Visibility-based fusion in the style of Vis-MVSNet `fusion.py` (R-MVSNet's "visibility
//! fusion + average fusion", mvs-notes §2.8).
//!
//! After the photometric filter, three passes run over all views:
//! 1. visibility filter, then each surviving depth becomes the **median** of itself and its
//!    agreeing reprojected depths;
//! 2. visibility filter, then the **mean** of the same set;
//! 3. a last visibility filter; its survivors are the points.
//!
//! The visibility filter keeps a reference pixel when at least `min_source_views` source views
//! agree: the round trip of [`crate::consistency`] lands within `reproj_error_px` and
//! `|d_ref − d_reproj| < rel_depth_error·max(d_ref, d_reproj)`. Filtered-out pixels get depth 0,
//! so later passes (and other views) no longer see them.
//!
//! Two choices differ from the GPU script and are deliberate: each pass reads the previous
//! pass's depth maps of *all* views and writes new ones (Jacobi style), so the result does not
//! depend on the order views are processed in and views can run in parallel; and the round
//! trip samples the source depth bilinearly and re-projects it (the D²HC round trip) instead of
//! sampling a map of already re-projected coordinates — the two agree to first order.
//! The median of an even number of depths is the mean of the two middle ones.

use crate::config::VisibilityConfig;
use crate::consistency::{DepthView, PairGeometry, ref_point};
use awmvs_core::{DVec2, DepthMap, Grid};
use rayon::prelude::*;

/// What a pass does to the depths that survive its filter.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PassUpdate {
    /// Median of the reference depth and the agreeing reprojected depths.
    Median,
    /// Mean of the same set.
    Mean,
    /// Keep the depth; filter only.
    Keep,
}

/// The three passes, in order.
pub const PASSES: [PassUpdate; 3] = [PassUpdate::Median, PassUpdate::Mean, PassUpdate::Keep];

/// The result of one pass on one reference view.
#[derive(Debug, Clone, PartialEq)]
pub struct PassOutput {
    /// Updated depths; 0 where the filter failed.
    pub depth: DepthMap,
    /// Number of agreeing source views per pixel (0 where the reference has no depth).
    pub agreeing: Grid<u8>,
}

/// One visibility pass on `reference` against `sources` (all already filtered by the previous
/// pass). Parallel over rows.
pub fn visibility_pass(
    reference: DepthView<'_>,
    sources: &[DepthView<'_>],
    params: &VisibilityConfig,
    update: PassUpdate,
) -> PassOutput {
    let (w, h) = reference.depth.dims();
    let pairs: Vec<(PairGeometry, &DepthMap)> = sources
        .iter()
        .map(|s| (PairGeometry::new(reference.camera, s.camera), s.depth))
        .collect();
    let k_inv = reference.camera.k_inv();
    let mut depth = vec![0.0f32; w * h];
    let mut agreeing = vec![0u8; w * h];
    if w > 0 && h > 0 {
        depth
            .par_chunks_mut(w)
            .zip(agreeing.par_chunks_mut(w))
            .enumerate()
            .for_each(|(r, (drow_out, arow))| {
                let drow = reference.depth.row(r);
                let mut set: Vec<f64> = Vec::with_capacity(pairs.len() + 1);
                for c in 0..w {
                    let d32 = drow[c];
                    if !DepthMap::is_valid_depth(d32) {
                        continue;
                    }
                    let d = f64::from(d32);
                    let x_ref = ref_point(&k_inv, c, r, d);
                    let px = DVec2::new(c as f64, r as f64);
                    set.clear();
                    set.push(d);
                    for (g, sd) in &pairs {
                        let Some(rt) = g.round_trip(x_ref, sd) else {
                            continue;
                        };
                        let dist = (rt.pixel - px).length();
                        if dist < params.reproj_error_px
                            && (d - rt.depth).abs() < params.rel_depth_error * d.max(rt.depth)
                        {
                            set.push(rt.depth);
                        }
                    }
                    let n = set.len() - 1;
                    arow[c] = n.min(u8::MAX as usize) as u8;
                    if n < params.min_source_views {
                        continue;
                    }
                    drow_out[c] = match update {
                        PassUpdate::Keep => d32,
                        PassUpdate::Mean => (set.iter().sum::<f64>() / set.len() as f64) as f32,
                        PassUpdate::Median => {
                            set.sort_by(f64::total_cmp);
                            let m = set.len() / 2;
                            let med = if set.len() % 2 == 1 {
                                set[m]
                            } else {
                                0.5 * (set[m - 1] + set[m])
                            };
                            med as f32
                        }
                    };
                }
            });
    }
    PassOutput {
        depth: Grid::from_vec(w, h, depth).unwrap_or_else(|| DepthMap::filled(w, h, 0.0)),
        agreeing: Grid::from_vec(w, h, agreeing).unwrap_or_else(|| Grid::filled(w, h, 0)),
    }
}
