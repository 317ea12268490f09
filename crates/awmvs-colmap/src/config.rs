//! [`ImportConfig`]: every parameter of `awmvs import-colmap`, saved as `SCENE/import.toml`.

use crate::ColmapError;
use crate::model::ModelFormat;
use awmvs_core::view_selection::ViewSelectionConfig;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// File name of the effective config saved beside the imported scene.
pub const CONFIG_FILE: &str = "import.toml";

/// Default `DEPTH_NUM` (colmap2mvsnet's `--max_d`, MVSNet's training count).
pub const DEFAULT_DEPTH_NUM: usize = 192;

/// How many depth hypotheses (`DEPTH_NUM`) to write on each cam's depth line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthNum {
    /// The same count for every view.
    Fixed(usize),
    /// colmap2mvsnet's inverse-depth rule (`--max_d 0`): enough planes that, sampled uniformly in
    /// inverse depth, the nearest step moves the principal point's neighbour by one pixel:
    /// `N = (1/dmin − 1/dmax) / (1/dmin − 1/(dmin + ‖P2 − P1‖))` with P1, P2 the back-projections
    /// at `dmin` of the principal point and of the pixel to its right; rounded up.
    Auto,
}

impl Default for DepthNum {
    fn default() -> Self {
        Self::Fixed(DEFAULT_DEPTH_NUM)
    }
}

impl std::str::FromStr for DepthNum {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        if s.eq_ignore_ascii_case("auto") {
            return Ok(Self::Auto);
        }
        match s.parse::<usize>() {
            Ok(n) if n >= 2 => Ok(Self::Fixed(n)),
            _ => Err(format!(
                "expected 'auto' or a number of depth hypotheses >= 2, found '{s}'"
            )),
        }
    }
}

impl Serialize for DepthNum {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Fixed(n) => s.serialize_u64(*n as u64),
            Self::Auto => s.serialize_str("auto"),
        }
    }
}

impl<'de> Deserialize<'de> for DepthNum {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Repr {
            Count(u64),
            Word(String),
        }
        let bad =
            || serde::de::Error::custom("expected \"auto\" or a number of depth hypotheses >= 2");
        match Repr::deserialize(d)? {
            Repr::Count(n) if n >= 2 => usize::try_from(n).map(Self::Fixed).map_err(|_| bad()),
            Repr::Word(w) if w.eq_ignore_ascii_case("auto") => Ok(Self::Auto),
            _ => Err(bad()),
        }
    }
}

/// Which 3-D points of the sparse model bound a view's depth range.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RangePoints {
    /// The points the image observes (its own track entries): colmap2mvsnet's rule. Sparse
    /// points concentrate on near, textured surfaces, so the far background a view sees is
    /// often missing from its own observations.
    Observed,
    /// Every point in front of the view whose projection falls inside its image, observed by
    /// it or not: far surfaces that other views triangulated count too. Points hidden behind a
    /// nearer surface only widen the range; they never cut it short.
    #[default]
    Frustum,
}

impl std::str::FromStr for RangePoints {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "observed" => Ok(Self::Observed),
            "frustum" => Ok(Self::Frustum),
            other => Err(format!(
                "unknown depth range points '{other}': expected frustum or observed"
            )),
        }
    }
}

/// Parameters of the import. View selection and `DEPTH_NUM` are colmap2mvsnet's; the depth range
/// is not (see `depth_range_points`, `depth_percentiles_pct` and `depth_margin`): a range from the
/// 1st/99th percentile of the points an image observes cuts off the far surfaces it sees, the
/// main cause of holes in users' reconstructions. [`ImportConfig::colmap2mvsnet`] is that rule
/// exactly (`observed`, `[1, 99]`, no outlier gap, no margin).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImportConfig {
    /// Which model files to read: `auto` (`.bin` when all three exist, else `.txt`), `bin`, `txt`.
    pub format: ModelFormat,
    /// Which points' z-depths bound a view's range: `frustum` (every point inside the view's
    /// image, the default) or `observed` (the image's own observations, colmap2mvsnet).
    pub depth_range_points: RangePoints,
    /// Lower and upper percentile, in %, of those z-depths that bound the range
    /// (colmap2mvsnet: 1 and 99 of the observed points). With n sorted depths, percentile p is
    /// the one at index ⌊n·p/100⌋ (clamped to n − 1), as colmap2mvsnet indexes.
    pub depth_percentiles_pct: [f64; 2],
    /// Isolated depths are outliers (a badly triangulated point far behind the scene would
    /// otherwise stretch the range and thin out the planes): going outwards from the core
    /// (`depth_outlier_core_pct`) towards the percentile bounds, the range stops at the first
    /// gap between consecutive sorted depths wider than this fraction of the core's width.
    /// 0 keeps every depth between the percentiles.
    pub depth_outlier_gap: f64,
    /// Lower and upper percentile, in %, of the core the outlier gap is measured against.
    pub depth_outlier_core_pct: [f64; 2],
    /// Added below and above the range, as a fraction of its width (0.1: 10% each side; 0
    /// reproduces colmap2mvsnet). The minimum never drops below half the range's minimum, so it
    /// stays positive.
    pub depth_margin: f64,
    /// `DEPTH_NUM` written on each cam's depth line: a count (192) or `"auto"` (see [`DepthNum`]).
    pub depth_num: DepthNum,
    /// Upper bound for `depth_num = "auto"` (a far-spread scene could ask for tens of thousands).
    pub max_auto_depth_num: usize,
    /// colmap2mvsnet's `interval_scale`: `DEPTH_INTERVAL = (max − min) / (DEPTH_NUM − 1) / scale`
    /// (1; MVSNet used 1.06 for DTU, 0.8 in its R-MVSNet configs).
    pub interval_scale: f64,
    /// Pair score for `pair.txt` (θ0 = 5°, σ1 = 1°, σ2 = 10°, 10 sources).
    pub view_selection: ViewSelectionConfig,
}

impl Default for ImportConfig {
    fn default() -> Self {
        Self {
            format: ModelFormat::Auto,
            depth_range_points: RangePoints::Frustum,
            depth_percentiles_pct: [0.0, 100.0],
            depth_outlier_gap: 0.5,
            depth_outlier_core_pct: [5.0, 95.0],
            depth_margin: 0.1,
            depth_num: DepthNum::default(),
            max_auto_depth_num: 1024,
            interval_scale: 1.0,
            view_selection: ViewSelectionConfig::default(),
        }
    }
}

fn bad(field: &'static str, why: impl Into<String>) -> ColmapError {
    ColmapError::InvalidConfig {
        field,
        why: why.into(),
    }
}

impl ImportConfig {
    /// colmap2mvsnet's depth range exactly: the 1st and 99th percentile of the observed points,
    /// no margin (other fields at their defaults).
    pub fn colmap2mvsnet() -> Self {
        Self {
            depth_range_points: RangePoints::Observed,
            depth_percentiles_pct: [1.0, 99.0],
            depth_outlier_gap: 0.0,
            depth_margin: 0.0,
            ..Self::default()
        }
    }

    /// Checks every field's domain.
    pub fn validate(&self) -> Result<(), ColmapError> {
        let [lo, hi] = self.depth_percentiles_pct;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo <= hi && hi <= 100.0) {
            return Err(bad(
                "depth_percentiles_pct",
                format!("[{lo}, {hi}]: expected 0 <= low <= high <= 100"),
            ));
        }
        let [clo, chi] = self.depth_outlier_core_pct;
        if !(clo.is_finite() && chi.is_finite() && 0.0 <= clo && clo <= chi && chi <= 100.0) {
            return Err(bad(
                "depth_outlier_core_pct",
                format!("[{clo}, {chi}]: expected 0 <= low <= high <= 100"),
            ));
        }
        let g = self.depth_outlier_gap;
        if !(g.is_finite() && g >= 0.0) {
            return Err(bad(
                "depth_outlier_gap",
                format!("{g}: expected a finite value >= 0 (0 keeps every depth)"),
            ));
        }
        if !(self.depth_margin.is_finite() && self.depth_margin >= 0.0) {
            return Err(bad(
                "depth_margin",
                format!("{}: expected a finite value >= 0", self.depth_margin),
            ));
        }
        if let DepthNum::Fixed(n) = self.depth_num
            && n < 2
        {
            return Err(bad("depth_num", format!("{n}: expected >= 2 or \"auto\"")));
        }
        if self.max_auto_depth_num < 2 {
            return Err(bad(
                "max_auto_depth_num",
                format!("{}: expected >= 2", self.max_auto_depth_num),
            ));
        }
        if !(self.interval_scale.is_finite() && self.interval_scale > 0.0) {
            return Err(bad(
                "interval_scale",
                format!("{}: expected a finite value > 0", self.interval_scale),
            ));
        }
        let vs = &self.view_selection;
        if !(vs.theta0_deg.is_finite()
            && vs.sigma1_deg.is_finite()
            && vs.sigma2_deg.is_finite()
            && vs.sigma1_deg > 0.0
            && vs.sigma2_deg > 0.0)
        {
            return Err(bad(
                "view_selection",
                "expected finite angles and sigma1_deg, sigma2_deg > 0",
            ));
        }
        Ok(())
    }

    pub fn to_toml(&self) -> Result<String, ColmapError> {
        toml::to_string_pretty(self).map_err(|e| bad("(whole config)", e.to_string()))
    }

    /// Parses and validates a config; unknown fields are an error.
    pub fn from_toml(text: &str) -> Result<Self, ColmapError> {
        let cfg: Self = toml::from_str(text).map_err(|e| bad("(toml)", e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_and_depth_num_forms() {
        let cfg = ImportConfig {
            depth_num: DepthNum::Auto,
            ..ImportConfig::default()
        };
        let text = cfg.to_toml().unwrap();
        assert!(text.contains("depth_num = \"auto\""), "{text}");
        assert_eq!(ImportConfig::from_toml(&text).unwrap(), cfg);
        let text = ImportConfig::default().to_toml().unwrap();
        assert!(text.contains("depth_num = 192"), "{text}");
        assert_eq!(
            ImportConfig::from_toml("depth_num = 64").unwrap().depth_num,
            DepthNum::Fixed(64)
        );
        assert!(ImportConfig::from_toml("depth_num = 1").is_err());
        assert!(ImportConfig::from_toml("depth_num = \"many\"").is_err());
        let e = ImportConfig::from_toml("depth_margins = 0.1").unwrap_err();
        assert!(e.to_string().contains("depth_margins"), "{e}");
        let e = ImportConfig::from_toml("depth_percentiles_pct = [50, 10]").unwrap_err();
        assert!(e.to_string().contains("depth_percentiles_pct"), "{e}");
        assert_eq!("auto".parse::<DepthNum>(), Ok(DepthNum::Auto));
        assert_eq!("96".parse::<DepthNum>(), Ok(DepthNum::Fixed(96)));
        assert!("1".parse::<DepthNum>().is_err());
    }
}
