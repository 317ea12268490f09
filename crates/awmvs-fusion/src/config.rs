//! The fusion configuration: loaded from TOML by the CLI, overridden by flags, and written back
//! beside the outputs (`OUT/fusion.toml`) so that a fused cloud says exactly how it was made.

use crate::FusionError;
use serde::{Deserialize, Serialize};

/// How consistent depths are selected and merged.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FusionMethod {
    /// D²HC-RMVSNet's dynamic geometric consistency check, then the mean of the consistent
    /// depths (mvs-notes §2.7). What the AWMVS paper reports.
    #[default]
    Dynamic,
    /// R-MVSNet / Vis-MVSNet visibility-based fusion: three passes of a fixed-threshold
    /// visibility filter over all views, with median fusion after the first pass and mean
    /// fusion after the second (mvs-notes §2.8).
    Visibility,
}

impl std::str::FromStr for FusionMethod {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "dynamic" | "d2hc" => Ok(Self::Dynamic),
            "visibility" | "vis" => Ok(Self::Visibility),
            other => Err(format!(
                "unknown fusion method '{other}': expected 'dynamic' (D²HC dynamic consistency) or 'visibility' (Vis-MVSNet style)"
            )),
        }
    }
}

impl std::fmt::Display for FusionMethod {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Dynamic => "dynamic",
            Self::Visibility => "visibility",
        })
    }
}

/// Encoding of `points.ply`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlyEncoding {
    /// Binary little endian: compact and exact, what viewers expect for millions of points.
    #[default]
    Binary,
    /// Text, for inspection of small clouds.
    Ascii,
}

/// Parameters of the visibility-based fusion (Vis-MVSNet `fusion.py`, mvs-notes §2.8).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VisibilityConfig {
    /// A source view agrees with a reference pixel when the round trip lands within this many
    /// pixels of it (Vis-MVSNet: 1 px).
    pub reproj_error_px: f64,
    /// ... and its reprojected depth differs by less than this fraction of
    /// `max(d_ref, d_reproj)` (Vis-MVSNet: 0.01).
    pub rel_depth_error: f64,
    /// A pixel survives a pass when at least this many source views agree (Vis-MVSNet's
    /// `vthresh = 4` views including the reference, i.e. 3 sources).
    pub min_source_views: usize,
}

impl Default for VisibilityConfig {
    fn default() -> Self {
        Self {
            reproj_error_px: 1.0,
            rel_depth_error: 0.01,
            min_source_views: 3,
        }
    }
}

/// Everything that defines a fusion run. Every threshold is here; nothing is hard-coded.
///
/// Defaults are D²HC-RMVSNet's (`fusion.py`) except the confidence threshold, which is the
/// AWMVS paper's 0.25 (D²HC uses 0.35 on DTU and 0.3 on Tanks and Temples).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FusionConfig {
    /// `dynamic` (D²HC) or `visibility` (Vis-MVSNet style).
    pub method: FusionMethod,
    /// Photometric filter: a reference pixel is kept when its confidence is `>=` this value
    /// (D²HC writes `>`; the two differ only on exact ties). Skipped when no confidence maps
    /// are given.
    pub conf_threshold: f32,
    /// At most this many source views per reference view: the first ones of its `pair.txt`
    /// line (best score first). D²HC uses all 10 of MVSNet's pair files.
    pub max_sources: usize,
    /// Tightest level `i` of the dynamic check. Level `i` accepts a source view when the round
    /// trip error is below `i·reproj_px_per_level` pixels and the relative depth error below
    /// `i·rel_depth_per_level`; a pixel is kept when, at some level `i`, at least `i` source
    /// views are accepted. D²HC: 2.
    pub min_level: u32,
    /// Loosest level of the dynamic check (D²HC: 10). The sources accepted at this level are
    /// the ones whose reprojected depths are averaged.
    pub max_level: u32,
    /// Round-trip reprojection error allowed per level, pixels (D²HC: 1/4, so 0.5 … 2.5 px).
    pub reproj_px_per_level: f64,
    /// Relative depth error `|d_reproj − d_ref| / d_ref` allowed per level (D²HC: 1/1300, so
    /// 0.00154 … 0.00769).
    pub rel_depth_per_level: f64,
    /// Parameters of `method = "visibility"`.
    pub visibility: VisibilityConfig,
    /// Emit a point for every `stride`-th pixel in each direction only (1 = every pixel): a
    /// lighter cloud from the same masks. Filtering always runs on every pixel.
    pub stride: usize,
    /// Write `masks/%08d_{photo,geo,final}.png` (white = kept).
    pub write_masks: bool,
    /// Encoding of `points.ply`.
    pub ply_encoding: PlyEncoding,
}

impl Default for FusionConfig {
    fn default() -> Self {
        Self {
            method: FusionMethod::Dynamic,
            conf_threshold: 0.25,
            max_sources: 10,
            min_level: 2,
            max_level: 10,
            reproj_px_per_level: 0.25,
            rel_depth_per_level: 1.0 / 1300.0,
            visibility: VisibilityConfig::default(),
            stride: 1,
            write_masks: true,
            ply_encoding: PlyEncoding::Binary,
        }
    }
}

fn bad(field: &'static str, why: impl Into<String>) -> FusionError {
    FusionError::InvalidConfig {
        field,
        why: why.into(),
    }
}

fn positive(field: &'static str, v: f64) -> Result<(), FusionError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(bad(field, format!("{v} must be finite and > 0")))
    }
}

/// Counts are stored in `u8`, so no more sources than this per reference view.
pub const MAX_SOURCES_LIMIT: usize = 255;

impl FusionConfig {
    /// Checks every field's domain, naming the field.
    pub fn validate(&self) -> Result<(), FusionError> {
        if !self.conf_threshold.is_finite() {
            return Err(bad(
                "conf_threshold",
                format!("{} must be finite", self.conf_threshold),
            ));
        }
        if self.max_sources == 0 || self.max_sources > MAX_SOURCES_LIMIT {
            return Err(bad(
                "max_sources",
                format!("{} must be in 1..={MAX_SOURCES_LIMIT}", self.max_sources),
            ));
        }
        if self.min_level == 0 {
            return Err(bad(
                "min_level",
                "0 would accept a pixel with no agreeing source; use 1 or more",
            ));
        }
        if self.max_level < self.min_level || self.max_level > MAX_SOURCES_LIMIT as u32 + 1 {
            return Err(bad(
                "max_level",
                format!(
                    "{} must be in min_level ({})..={}",
                    self.max_level,
                    self.min_level,
                    MAX_SOURCES_LIMIT + 1
                ),
            ));
        }
        positive("reproj_px_per_level", self.reproj_px_per_level)?;
        positive("rel_depth_per_level", self.rel_depth_per_level)?;
        positive(
            "visibility.reproj_error_px",
            self.visibility.reproj_error_px,
        )?;
        positive(
            "visibility.rel_depth_error",
            self.visibility.rel_depth_error,
        )?;
        if self.visibility.min_source_views == 0 {
            return Err(bad(
                "visibility.min_source_views",
                "0 would keep every pixel; use 1 or more",
            ));
        }
        if self.stride == 0 {
            return Err(bad("stride", "must be at least 1"));
        }
        Ok(())
    }

    /// The fewest source views a reference view needs for any of its pixels to pass.
    pub fn min_sources_needed(&self) -> usize {
        match self.method {
            FusionMethod::Dynamic => self.min_level as usize,
            FusionMethod::Visibility => self.visibility.min_source_views,
        }
    }

    /// Number of levels of the dynamic check.
    pub fn num_levels(&self) -> usize {
        (self.max_level.saturating_sub(self.min_level) + 1) as usize
    }

    /// The config as TOML (what `OUT/fusion.toml` holds).
    pub fn to_toml(&self) -> Result<String, FusionError> {
        toml::to_string(self).map_err(|e| FusionError::Toml(e.to_string()))
    }

    /// Parses a TOML config (any subset of the fields; unknown fields are an error) and
    /// validates it.
    pub fn from_toml(text: &str) -> Result<Self, FusionError> {
        let cfg: Self = toml::from_str(text).map_err(|e| FusionError::Toml(e.to_string()))?;
        cfg.validate()?;
        Ok(cfg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_d2hc_with_the_paper_threshold() {
        let c = FusionConfig::default();
        c.validate().unwrap();
        assert_eq!((c.min_level, c.max_level), (2, 10));
        assert_eq!(c.conf_threshold, 0.25);
        assert!((c.rel_depth_per_level * 1300.0 - 1.0).abs() < 1e-15);
        assert_eq!(c.num_levels(), 9);
    }

    #[test]
    fn toml_round_trip_and_unknown_fields() {
        let c = FusionConfig {
            method: FusionMethod::Visibility,
            stride: 2,
            ..FusionConfig::default()
        };
        let back = FusionConfig::from_toml(&c.to_toml().unwrap()).unwrap();
        assert_eq!(back, c);
        let partial = FusionConfig::from_toml("conf_threshold = 0.5\n").unwrap();
        assert_eq!(partial.conf_threshold, 0.5);
        assert_eq!(partial.max_level, 10);
        let err = FusionConfig::from_toml("conf_treshold = 0.5\n").unwrap_err();
        assert!(err.to_string().contains("conf_treshold"), "{err}");
    }

    #[test]
    fn invalid_values_name_their_field() {
        for (cfg, field) in [
            (
                FusionConfig {
                    min_level: 5,
                    max_level: 4,
                    ..FusionConfig::default()
                },
                "max_level",
            ),
            (
                FusionConfig {
                    reproj_px_per_level: -1.0,
                    ..FusionConfig::default()
                },
                "reproj_px_per_level",
            ),
            (
                FusionConfig {
                    stride: 0,
                    ..FusionConfig::default()
                },
                "stride",
            ),
            (
                FusionConfig {
                    max_sources: 0,
                    ..FusionConfig::default()
                },
                "max_sources",
            ),
        ] {
            let err = cfg.validate().unwrap_err().to_string();
            assert!(err.contains(field), "{err}");
        }
    }
}
