//! View selection: the colmap2mvsnet pair score.
//!
//! For a pair of views (i, j) and every 3-D point p both see, the triangulation angle
//! θ = ∠(c_i − p, c_j − p) in degrees contributes `exp(−(θ − θ0)² / (2σ²))`, with
//! σ = σ1 for θ ≤ θ0 and σ2 above: small baselines are punished hard, wide ones gently.
//! Shared by the synthetic generator and the COLMAP importer so both rank sources alike.

use glam::DVec3;
use serde::{Deserialize, Serialize};

/// Parameters of the pair score (colmap2mvsnet defaults).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewSelectionConfig {
    /// Preferred triangulation angle θ0, degrees (5).
    pub theta0_deg: f64,
    /// Spread of the Gaussian below θ0, degrees (1): narrow baselines drop off fast.
    pub sigma1_deg: f64,
    /// Spread of the Gaussian above θ0, degrees (10): wide baselines are tolerated.
    pub sigma2_deg: f64,
    /// Most source views kept per reference view (10, as MVSNet's pair.txt).
    pub max_sources: usize,
}

impl Default for ViewSelectionConfig {
    fn default() -> Self {
        Self {
            theta0_deg: 5.0,
            sigma1_deg: 1.0,
            sigma2_deg: 10.0,
            max_sources: 10,
        }
    }
}

/// The contribution of one point seen under triangulation angle `theta_deg`.
pub fn angle_score(theta_deg: f64, cfg: &ViewSelectionConfig) -> f64 {
    if !theta_deg.is_finite() {
        return 0.0;
    }
    let sigma = if theta_deg <= cfg.theta0_deg {
        cfg.sigma1_deg
    } else {
        cfg.sigma2_deg
    };
    let d = theta_deg - cfg.theta0_deg;
    (-(d * d) / (2.0 * sigma * sigma)).exp()
}

/// Angle in degrees between the rays from `p` to the two centres; NaN if `p` is on a centre.
pub fn triangulation_angle_deg(center_i: DVec3, center_j: DVec3, p: DVec3) -> f64 {
    let (a, b) = (center_i - p, center_j - p);
    let denom = a.length() * b.length();
    if denom <= 0.0 {
        return f64::NAN;
    }
    // Clamp: rounding can push the cosine of parallel rays just past ±1.
    (a.dot(b) / denom).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The pair score of views at `center_i` and `center_j` over the points they both see.
pub fn pair_score(
    center_i: DVec3,
    center_j: DVec3,
    points: impl Iterator<Item = DVec3>,
    cfg: &ViewSelectionConfig,
) -> f64 {
    points
        .map(|p| angle_score(triangulation_angle_deg(center_i, center_j, p), cfg))
        .sum()
}

/// Ids present in both sorted lists.
fn shared_ids<'a>(a: &'a [u32], b: &'a [u32]) -> impl Iterator<Item = u32> + 'a {
    let (mut i, mut j) = (0, 0);
    std::iter::from_fn(move || {
        while i < a.len() && j < b.len() {
            match a[i].cmp(&b[j]) {
                std::cmp::Ordering::Less => i += 1,
                std::cmp::Ordering::Greater => j += 1,
                std::cmp::Ordering::Equal => {
                    let id = a[i];
                    i += 1;
                    j += 1;
                    return Some(id);
                }
            }
        }
        None
    })
}

/// Ranks source views for every reference view.
///
/// `visible[v]` lists, sorted ascending, the ids (indices into `points`) of the points view
/// `v` sees; ids outside `points` are ignored. Returns per view the other views by
/// descending score (ties by ascending id), at most `cfg.max_sources`, zero scores dropped.
pub fn select_sources(
    centers: &[DVec3],
    visible: &[Vec<u32>],
    points: &[DVec3],
    cfg: &ViewSelectionConfig,
) -> Vec<Vec<(usize, f64)>> {
    let n = centers.len().min(visible.len());
    // The score is symmetric: compute each pair once.
    let mut scores = vec![0.0f64; n * n];
    for i in 0..n {
        for j in (i + 1)..n {
            let shared = shared_ids(&visible[i], &visible[j])
                .filter_map(|id| points.get(id as usize).copied());
            let s = pair_score(centers[i], centers[j], shared, cfg);
            scores[i * n + j] = s;
            scores[j * n + i] = s;
        }
    }
    (0..n)
        .map(|i| {
            let mut row: Vec<(usize, f64)> = (0..n)
                .filter(|&j| j != i)
                .map(|j| (j, scores[i * n + j]))
                .filter(|&(_, s)| s > 0.0)
                .collect();
            row.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            row.truncate(cfg.max_sources);
            row
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two centres seeing the origin under exactly `theta_deg`, at distance 1.
    fn centres(theta_deg: f64) -> (DVec3, DVec3) {
        let h = theta_deg.to_radians() / 2.0;
        (
            DVec3::new(h.sin(), 0.0, -h.cos()),
            DVec3::new(-h.sin(), 0.0, -h.cos()),
        )
    }

    #[test]
    fn one_point_at_theta0_scores_one() {
        let cfg = ViewSelectionConfig::default();
        let (a, b) = centres(5.0);
        let s = pair_score(a, b, std::iter::once(DVec3::ZERO), &cfg);
        assert!((s - 1.0).abs() < 1e-9, "{s}");
    }

    #[test]
    fn known_angles_give_known_scores() {
        let cfg = ViewSelectionConfig::default();
        // Below θ0 with σ1 = 1: θ = 3 → exp(−4/2).
        let (a, b) = centres(3.0);
        let s = pair_score(a, b, std::iter::once(DVec3::ZERO), &cfg);
        assert!((s - (-2.0f64).exp()).abs() < 1e-9, "{s}");
        // Above θ0 with σ2 = 10: θ = 25 → exp(−400/200).
        let (a, b) = centres(25.0);
        let s = pair_score(a, b, std::iter::once(DVec3::ZERO), &cfg);
        assert!((s - (-2.0f64).exp()).abs() < 1e-9, "{s}");
        // Two points add up.
        let pts = [DVec3::ZERO, DVec3::ZERO];
        let s = pair_score(a, b, pts.into_iter(), &cfg);
        assert!((s - 2.0 * (-2.0f64).exp()).abs() < 1e-9);
        // Same centre: angle 0 → exp(−25/2), tiny but positive.
        let s = pair_score(a, a, std::iter::once(DVec3::ZERO), &cfg);
        assert!((s - (-12.5f64).exp()).abs() < 1e-12);
        // Degenerate point on a centre contributes nothing.
        assert_eq!(pair_score(a, b, std::iter::once(a), &cfg), 0.0);
    }

    #[test]
    fn selection_ranks_drops_and_truncates() {
        let cfg = ViewSelectionConfig {
            max_sources: 2,
            ..ViewSelectionConfig::default()
        };
        // View 0 at the pole; 1 at 5°, 2 at 25°, 3 at 25° the other way, 4 sees nothing shared.
        let at = |deg: f64| {
            let r = deg.to_radians();
            DVec3::new(r.sin(), 0.0, -r.cos())
        };
        let centers = [at(0.0), at(5.0), at(25.0), at(-25.0), at(10.0)];
        let points = [DVec3::ZERO, DVec3::new(0.0, 0.0, 0.0)];
        let visible = vec![vec![0], vec![0], vec![0], vec![0], vec![1]];
        let sel = select_sources(&centers, &visible, &points, &cfg);
        assert_eq!(sel.len(), 5);
        let ids: Vec<usize> = sel[0].iter().map(|&(j, _)| j).collect();
        // 1 scores 1; 2 and 3 tie at exp(−2): tie broken by id; truncated to 2.
        assert_eq!(ids, vec![1, 2]);
        assert!((sel[0][0].1 - 1.0).abs() < 1e-9);
        assert!(sel[4].is_empty(), "no shared points, no sources");
        let full = select_sources(&centers, &visible, &points, &ViewSelectionConfig::default());
        let ids: Vec<usize> = full[0].iter().map(|&(j, _)| j).collect();
        assert_eq!(ids, vec![1, 2, 3]);
        // Symmetric scores.
        assert_eq!(
            full[2].iter().find(|e| e.0 == 0).map(|e| e.1),
            Some(full[0][1].1)
        );
    }

    #[test]
    fn shared_ids_intersects_sorted_lists() {
        let got: Vec<u32> = shared_ids(&[1, 3, 5, 7, 9], &[0, 3, 4, 9, 10]).collect();
        assert_eq!(got, vec![3, 9]);
        assert_eq!(shared_ids(&[], &[1]).count(), 0);
    }
}
