//! Point-cloud metrics: the DTU protocol (accuracy, completeness, overall) and
//! Tanks-and-Temples precision, recall and F-score.
//!
//! Order of operations, as in DTUeval-python (mvs-notes §4.2), which reproduces the official
//! MATLAB numbers to ~0.015%:
//! 1. drop non-finite points (a fused cloud with NaNs would poison every mean);
//! 2. thin the prediction greedily, in a seeded random order, to a minimum spacing;
//! 3. with a mask: keep the thinned points inside the coarse box (`data_in`) and, of those, the
//!    ones in observed voxels (`data_in_obs`);
//! 4. with a plane: keep the GT points above it (`stl_above`);
//! 5. accuracy: nearest GT (all GT points) of each `data_in_obs` point; completeness: nearest
//!    `data_in` point of each `stl_above` point; each the mean of the distances below
//!    `max_dist`; overall = their mean;
//! 6. precision@τ = share of the accuracy distances < τ, recall@τ = share of the completeness
//!    distances < τ, F = 2PR/(P+R) (Tanks and Temples' `get_f1_score_histo2`, which also uses
//!    strict `<`). Unlike the T&T toolbox we do not voxel-downsample at τ/2 or align: the clouds
//!    are taken as registered, and thinned once, at `downsample`.
//!
//! Nearest neighbours come from a kiddo k-d tree in f64 (the PLY coordinates are f32, so f64
//! distances are exact to rounding and agree with scipy's cKDTree), queried in parallel with
//! rayon in Morton order, and bounded at `max(max_dist, τ)` (no metric looks farther; see
//! [`nearest_distances`]); every sum runs sequentially in input order, so results are
//! bit-identical across thread counts.

use crate::histogram::Histogram;
use crate::mask::{ObsMask, above_plane};
use crate::{EvalError, PointEvalConfig};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};
use std::num::NonZeroUsize;

/// Precision, recall and F-score at one threshold.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TauScores {
    /// The threshold τ (scene units).
    pub tau: f64,
    /// Share of scored prediction points within τ of the GT (0 when none are scored).
    pub precision: f64,
    /// Share of scored GT points within τ of the prediction.
    pub recall: f64,
    /// `2PR/(P+R)`, 0 when both are 0.
    pub fscore: f64,
}

/// How many points each step kept, to tell "bad reconstruction" from "wrong mask/units".
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct PointCounts {
    pub pred_input: usize,
    /// Dropped for a non-finite coordinate.
    pub pred_nonfinite: usize,
    pub pred_downsampled: usize,
    /// In the mask's coarse box (= `pred_downsampled` without a mask); the completeness tree.
    pub pred_inbound: usize,
    /// In observed voxels (= `pred_inbound` without a mask); the accuracy queries.
    pub pred_in_mask: usize,
    pub gt_input: usize,
    pub gt_nonfinite: usize,
    /// Above the ground plane (= finite GT without a plane); the completeness queries.
    pub gt_above_plane: usize,
    /// Accuracy distances below `max_dist` (the ones averaged).
    pub accuracy_below_max_dist: usize,
    /// Completeness distances below `max_dist`.
    pub completeness_below_max_dist: usize,
}

/// The numbers of one point-cloud evaluation (scene units).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointReport {
    /// Mean prediction→GT distance below `max_dist`; `None` when no distance is below it.
    pub accuracy: Option<f64>,
    /// Mean GT→prediction distance below `max_dist`.
    pub completeness: Option<f64>,
    /// `(accuracy + completeness)/2`.
    pub overall: Option<f64>,
    /// Medians of the same distances (the MATLAB code reports them too).
    pub accuracy_median: Option<f64>,
    pub completeness_median: Option<f64>,
    /// One entry per `tau` of the config, in its order.
    pub scores: Vec<TauScores>,
    pub counts: PointCounts,
    pub masked: bool,
    pub plane: bool,
    pub config: PointEvalConfig,
    /// Distances prediction→GT and GT→prediction, `0..max_dist`, τ marked.
    pub histograms: [Histogram; 2],
}

impl PointReport {
    /// The report as one flat JSON object with the keys: `accuracy`, `completeness`,
    /// `overall`, `precision@T`, `recall@T`, `fscore@T` (T written by Rust's shortest f64
    /// formatting: `5`, `0.5`), plus medians, counts, config and histograms; `None` is `null`.
    pub fn to_json(&self) -> serde_json::Value {
        let mut m = serde_json::Map::new();
        let opt = |v: Option<f64>| v.map_or(serde_json::Value::Null, serde_json::Value::from);
        m.insert("accuracy".into(), opt(self.accuracy));
        m.insert("completeness".into(), opt(self.completeness));
        m.insert("overall".into(), opt(self.overall));
        for s in &self.scores {
            m.insert(format!("precision@{}", s.tau), s.precision.into());
            m.insert(format!("recall@{}", s.tau), s.recall.into());
            m.insert(format!("fscore@{}", s.tau), s.fscore.into());
        }
        m.insert("accuracy_median".into(), opt(self.accuracy_median));
        m.insert("completeness_median".into(), opt(self.completeness_median));
        let to = |v: serde_json::Result<serde_json::Value>| v.unwrap_or(serde_json::Value::Null);
        m.insert("counts".into(), to(serde_json::to_value(self.counts)));
        m.insert("masked".into(), self.masked.into());
        m.insert("plane".into(), self.plane.into());
        m.insert("config".into(), to(serde_json::to_value(&self.config)));
        m.insert(
            "histograms".into(),
            to(serde_json::to_value(&self.histograms)),
        );
        serde_json::Value::Object(m)
    }
}

impl PointReport {
    /// A plain-text summary: the DTU numbers, the F-scores, and the point counts.
    pub fn table(&self) -> String {
        let f = |v: Option<f64>| v.map_or_else(|| "-".to_string(), |x| format!("{x:.4}"));
        let c = &self.counts;
        let mut out = format!(
            "accuracy     {:>10}  (median {})\ncompleteness {:>10}  (median {})\noverall      {:>10}\n",
            f(self.accuracy),
            f(self.accuracy_median),
            f(self.completeness),
            f(self.completeness_median),
            f(self.overall)
        );
        out.push_str("       tau  precision     recall    f-score\n");
        for s in &self.scores {
            out.push_str(&format!(
                "{:>10} {:>9.2}% {:>9.2}% {:>9.2}%\n",
                s.tau,
                100.0 * s.precision,
                100.0 * s.recall,
                100.0 * s.fscore
            ));
        }
        out.push_str(&format!(
            "prediction: {} points, {} non-finite dropped, {} after thinning to {}, {} in the box, {} in the mask; {} of them < max_dist {}\n",
            c.pred_input,
            c.pred_nonfinite,
            c.pred_downsampled,
            self.config.downsample,
            c.pred_inbound,
            c.pred_in_mask,
            c.accuracy_below_max_dist,
            self.config.max_dist
        ));
        out.push_str(&format!(
            "ground truth: {} points, {} non-finite dropped, {} above the plane; {} of them < max_dist\n",
            c.gt_input, c.gt_nonfinite, c.gt_above_plane, c.completeness_below_max_dist
        ));
        if !self.masked {
            out.push_str("no observability mask: every thinned prediction point is scored\n");
        }
        out
    }
}

/// A report plus what a caller may want to write out.
#[derive(Debug, Clone)]
pub struct PointEvaluation {
    pub report: PointReport,
    /// Indices into the prediction slice of the points kept by thinning, ascending (lets a
    /// caller write the thinned cloud with its colours, or rerun the metrics elsewhere).
    pub downsampled: Vec<usize>,
    /// Accuracy distances, one per scored prediction point (`data_in_obs` order); infinite
    /// at or beyond the search radius `max(max_dist, τ)`.
    pub pred_to_gt: Vec<f64>,
    /// Completeness distances, one per scored GT point.
    pub gt_to_pred: Vec<f64>,
}

/// Multiplicative hash for integer cell keys; the std SipHash costs more than the geometry.
#[derive(Default)]
struct CellHasher(u64);

impl Hasher for CellHasher {
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }

    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x517c_c1b7_2722_0a95);
    }

    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }

    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }
}

type CellMap = HashMap<(i64, i64, i64), u32, BuildHasherDefault<CellHasher>>;

/// Greedy thinning to a minimum spacing, DTU style: visit the points in an order shuffled by
/// `ChaCha8Rng::seed_from_u64(seed)` and keep a point when no kept point lies within
/// `spacing` (distance ≤ spacing rejects). This is the result of DTUeval-python's radius query
/// plus greedy pass, and of MATLAB's `reducePts_haa`: kept points are more than `spacing`
/// apart, and every dropped point has a kept point within `spacing`.
///
/// Kept points sit in a hash grid of cell `2·spacing`, as per-cell linked lists: a neighbour
/// within `spacing` lies, per axis, in the point's cell or the one on the side of the cell
/// half the point is in, so 8 cells are searched instead of the 27 of a `spacing` grid (hash
/// lookups dominate the cost). Returns the kept indices, ascending. `spacing ≤ 0` (or
/// non-finite) keeps everything. The pass is sequential: its result depends on the visiting
/// order by definition.
pub fn downsample(points: &[[f64; 3]], spacing: f64, seed: u64) -> Vec<usize> {
    if !(spacing.is_finite() && spacing > 0.0) || points.len() < 2 {
        return (0..points.len()).collect();
    }
    let mut order: Vec<usize> = (0..points.len()).collect();
    order.shuffle(&mut ChaCha8Rng::seed_from_u64(seed));
    let s2 = spacing * spacing;
    let cell = 2.0 * spacing;
    let mut heads = CellMap::default();
    // Linked lists over kept points: `next[k]` is the next kept point (index into `kept`) in
    // the same cell, u32::MAX at the end.
    let mut next: Vec<u32> = Vec::new();
    let mut kept: Vec<usize> = Vec::new();
    'points: for &i in &order {
        let p = &points[i];
        let mut base = [0i64; 3];
        let mut side = [0i64; 3];
        for a in 0..3 {
            let g = p[a] / cell;
            let f = g.floor();
            base[a] = f as i64;
            side[a] = if g - f < 0.5 { -1 } else { 1 };
        }
        for n in 0..8 {
            let key = (
                base[0] + if n & 1 != 0 { side[0] } else { 0 },
                base[1] + if n & 2 != 0 { side[1] } else { 0 },
                base[2] + if n & 4 != 0 { side[2] } else { 0 },
            );
            let Some(&head) = heads.get(&key) else {
                continue;
            };
            let mut k = head;
            while k != u32::MAX {
                let q = &points[kept[k as usize]];
                let d2 = (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2);
                if d2 <= s2 {
                    continue 'points;
                }
                k = next[k as usize];
            }
        }
        let k = kept.len() as u32;
        let prev = heads
            .insert((base[0], base[1], base[2]), k)
            .unwrap_or(u32::MAX);
        next.push(prev);
        kept.push(i);
    }
    kept.sort_unstable();
    kept
}

/// Spreads the low 21 bits of `v` to every third bit (for a 63-bit Morton key).
fn spread_bits(v: u64) -> u64 {
    let mut x = v & 0x1f_ffff;
    x = (x | (x << 32)) & 0x001f_0000_0000_ffff;
    x = (x | (x << 16)) & 0x001f_0000_ff00_00ff;
    x = (x | (x << 8)) & 0x100f_00f0_0f00_f00f;
    x = (x | (x << 4)) & 0x10c3_0c30_c30c_30c3;
    x = (x | (x << 2)) & 0x1249_2492_4924_9249;
    x
}

/// Query indices in Morton (Z-curve) order: consecutive queries then walk the same tree
/// branches, which made queries 2–4x faster than input order in our measurements (a fused
/// cloud or a shuffled one is in no useful order).
fn morton_order(points: &[[f64; 3]]) -> Vec<u32> {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    for p in points {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0, f64::max);
    let scale = if extent > 0.0 {
        ((1u64 << 21) - 1) as f64 / extent
    } else {
        0.0
    };
    let mut keyed: Vec<(u64, u32)> = points
        .par_iter()
        .enumerate()
        .map(|(i, p)| {
            let q = |a: usize| spread_bits(((p[a] - lo[a]) * scale) as u64);
            (q(0) | (q(1) << 1) | (q(2) << 2), i as u32)
        })
        .collect();
    // Keys are unique with the index: the order is deterministic.
    keyed.par_sort_unstable();
    keyed.into_iter().map(|(_, i)| i).collect()
}

/// Distance from each query to its nearest tree point, in query order, searched only up to
/// `radius` (scene units): farther queries get `f64::INFINITY`. Every metric here only uses
/// distances below `max(max_dist, τ)`, and an unbounded k-d tree search is slow for queries
/// far from the tree (a GT region the prediction misses): 3–6x slower overall in our
/// measurements on a partial reconstruction. `radius = ∞` searches without bound. All
/// infinite when the tree is empty (nothing to be near).
pub fn nearest_distances(
    tree_points: &[[f64; 3]],
    queries: &[[f64; 3]],
    radius: f64,
) -> Result<Vec<f64>, EvalError> {
    if tree_points.is_empty() || queries.is_empty() {
        return Ok(vec![f64::INFINITY; queries.len()]);
    }
    if u32::try_from(queries.len()).is_err() {
        return Err(EvalError::KdTree {
            points: queries.len(),
            message: "more than 2^32 query points".into(),
        });
    }
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice_parallel(tree_points)
        .map_err(|e| EvalError::KdTree {
            points: tree_points.len(),
            message: e.to_string(),
        })?;
    let order = morton_order(queries);
    let one = NonZeroUsize::MIN;
    let r2 = radius * radius;
    let sorted: Vec<f64> = order
        .par_iter()
        .with_min_len(4096)
        .map(|&i| {
            let q = &queries[i as usize];
            if radius.is_finite() {
                tree.query(q)
                    .nearest_n::<SquaredEuclidean<f64>>(one)
                    .within(r2)
                    .execute()
                    .first()
                    .map_or(f64::INFINITY, |r| r.distance.sqrt())
            } else {
                tree.query(q)
                    .nearest_one::<SquaredEuclidean<f64>>()
                    .execute()
                    .distance
                    .sqrt()
            }
        })
        .collect();
    let mut out = vec![f64::INFINITY; queries.len()];
    for (&i, d) in order.iter().zip(sorted) {
        out[i as usize] = d;
    }
    Ok(out)
}

/// Mean and median of the values below `max`; `None` when there are none. Sequential sum in
/// input order: deterministic whatever the thread count.
fn mean_median_below(values: &[f64], max: f64) -> (Option<f64>, Option<f64>, usize) {
    let mut kept: Vec<f64> = values.iter().copied().filter(|&d| d < max).collect();
    let n = kept.len();
    if n == 0 {
        return (None, None, 0);
    }
    let mean = kept.iter().sum::<f64>() / n as f64;
    (Some(mean), median(&mut kept), n)
}

/// Median (mean of the two middle values for an even count); `None` for no values.
pub(crate) fn median(v: &mut [f64]) -> Option<f64> {
    let n = v.len();
    if n == 0 {
        return None;
    }
    let (_, &mut hi, _) = v.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        return Some(hi);
    }
    let lo = v[..n / 2].iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some(0.5 * (lo + hi))
}

fn share_below(values: &[f64], t: f64) -> f64 {
    if values.is_empty() {
        return 0.0;
    }
    values.iter().filter(|&&d| d < t).count() as f64 / values.len() as f64
}

fn finite_f64(points: &[[f32; 3]]) -> (Vec<[f64; 3]>, Vec<usize>) {
    let idx: Vec<usize> = (0..points.len())
        .filter(|&i| points[i].iter().all(|v| v.is_finite()))
        .collect();
    let pts = idx.iter().map(|&i| points[i].map(f64::from)).collect();
    (pts, idx)
}

/// Evaluates a predicted cloud against a ground-truth cloud (see the module docs for the
/// exact protocol). `mask` and `plane` are DTU's `ObsMask`/`Plane` files (read with
/// [`ObsMask::read`] and [`crate::read_plane`]); without them every point is scored.
pub fn eval_points(
    pred: &[[f32; 3]],
    gt: &[[f32; 3]],
    cfg: &PointEvalConfig,
    mask: Option<&ObsMask>,
    plane: Option<[f64; 4]>,
) -> Result<PointEvaluation, EvalError> {
    cfg.validate()?;
    let (pred_f, pred_idx) = finite_f64(pred);
    let (gt_f, _) = finite_f64(gt);
    if gt_f.is_empty() {
        return Err(EvalError::Empty(format!(
            "the ground-truth cloud has no finite points ({} in the file)",
            gt.len()
        )));
    }
    let kept = downsample(&pred_f, cfg.downsample, cfg.seed);
    let down: Vec<[f64; 3]> = kept.iter().map(|&i| pred_f[i]).collect();
    let (data_in, data_in_obs): (Vec<[f64; 3]>, Vec<[f64; 3]>) = match mask {
        Some(m) => {
            let inb: Vec<[f64; 3]> = down
                .par_iter()
                .copied()
                .filter(|&p| m.inbound(p, cfg.inbound_margin))
                .collect();
            let obs = inb.par_iter().copied().filter(|&p| m.observed(p)).collect();
            (inb, obs)
        }
        None => (down.clone(), down),
    };
    let gt_above: Vec<[f64; 3]> = match plane {
        Some(pl) => gt_f
            .par_iter()
            .copied()
            .filter(|&p| above_plane(&pl, p))
            .collect(),
        None => gt_f.clone(),
    };
    // Sizes of the two halves differ a lot (the GT tree is built once over all GT points).
    let radius = cfg.tau.iter().copied().fold(cfg.max_dist, f64::max);
    let (d2s, s2d) = rayon::join(
        || nearest_distances(&gt_f, &data_in_obs, radius),
        || nearest_distances(&data_in, &gt_above, radius),
    );
    let (d2s, s2d) = (d2s?, s2d?);
    let (accuracy, accuracy_median, acc_n) = mean_median_below(&d2s, cfg.max_dist);
    let (completeness, completeness_median, comp_n) = mean_median_below(&s2d, cfg.max_dist);
    let overall = accuracy.zip(completeness).map(|(a, c)| 0.5 * (a + c));
    let scores = cfg
        .tau
        .iter()
        .map(|&tau| {
            let precision = share_below(&d2s, tau);
            let recall = share_below(&s2d, tau);
            let fscore = if precision + recall > 0.0 {
                2.0 * precision * recall / (precision + recall)
            } else {
                0.0
            };
            TauScores {
                tau,
                precision,
                recall,
                fscore,
            }
        })
        .collect();
    let mut h_acc = Histogram::new(
        "prediction→GT distance (scene units)",
        cfg.max_dist,
        cfg.histogram_bins,
        cfg.tau.clone(),
    );
    h_acc.extend(d2s.iter().copied());
    let mut h_comp = Histogram::new(
        "GT→prediction distance (scene units)",
        cfg.max_dist,
        cfg.histogram_bins,
        cfg.tau.clone(),
    );
    h_comp.extend(s2d.iter().copied());
    let counts = PointCounts {
        pred_input: pred.len(),
        pred_nonfinite: pred.len() - pred_f.len(),
        pred_downsampled: kept.len(),
        pred_inbound: data_in.len(),
        pred_in_mask: data_in_obs.len(),
        gt_input: gt.len(),
        gt_nonfinite: gt.len() - gt_f.len(),
        gt_above_plane: gt_above.len(),
        accuracy_below_max_dist: acc_n,
        completeness_below_max_dist: comp_n,
    };
    let report = PointReport {
        accuracy,
        completeness,
        overall,
        accuracy_median,
        completeness_median,
        scores,
        counts,
        masked: mask.is_some(),
        plane: plane.is_some(),
        config: cfg.clone(),
        histograms: [h_acc, h_comp],
    };
    Ok(PointEvaluation {
        report,
        downsampled: kept.iter().map(|&k| pred_idx[k]).collect(),
        pred_to_gt: d2s,
        gt_to_pred: s2d,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_odd_even_empty() {
        assert_eq!(median(&mut [3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(median(&mut [4.0, 1.0, 3.0, 2.0]), Some(2.5));
        assert_eq!(median(&mut []), None);
    }

    #[test]
    fn nearest_on_empty_tree_is_infinite() {
        assert_eq!(
            nearest_distances(&[], &[[0.0; 3]], f64::INFINITY).unwrap(),
            vec![f64::INFINITY]
        );
    }

    #[test]
    fn bounded_search_agrees_with_brute_force() {
        let tree: Vec<[f64; 3]> = (0..500)
            .map(|i| {
                let t = i as f64 * 0.37;
                [t.sin() * 10.0, t.cos() * 7.0, (t * 0.3).sin() * 3.0]
            })
            .collect();
        let queries: Vec<[f64; 3]> = (0..300)
            .map(|i| {
                let t = i as f64 * 0.71;
                [t.cos() * 14.0, t.sin() * 9.0, (t * 0.2).cos() * 6.0]
            })
            .collect();
        let unbounded = nearest_distances(&tree, &queries, f64::INFINITY).unwrap();
        let bounded = nearest_distances(&tree, &queries, 2.0).unwrap();
        for (i, q) in queries.iter().enumerate() {
            let brute = tree
                .iter()
                .map(|p| {
                    ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
                })
                .fold(f64::INFINITY, f64::min);
            assert!((unbounded[i] - brute).abs() < 1e-12);
            if brute < 2.0 {
                assert!((bounded[i] - brute).abs() < 1e-12);
            } else {
                assert!(bounded[i] >= 2.0);
            }
        }
        assert!(bounded.iter().any(|d| d.is_infinite()));
    }

    #[test]
    fn downsample_keeps_one_of_a_tight_cluster() {
        let pts = vec![
            [0.0, 0.0, 0.0],
            [0.05, 0.0, 0.0],
            [0.0, 0.05, 0.0],
            [1.0, 0.0, 0.0],
        ];
        let kept = downsample(&pts, 0.2, 7);
        assert_eq!(kept.len(), 2);
        assert!(kept.contains(&3));
        assert_eq!(downsample(&pts, 0.0, 7).len(), 4);
    }
}
