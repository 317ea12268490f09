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

/// How the depth tolerance of the dynamic check is set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthTolerance {
    /// A fixed fraction of the depth: level `i` accepts `|d_reproj − d_ref| < i·rel_depth_per_level·d_ref`
    /// (D²HC-RMVSNet; the paper's 1/1300 was set for DTU at 1600x1200 with 512 planes).
    Relative,
    /// A number of the reference view's hypothesis spacings: level `i` accepts
    /// `|d_reproj − d_ref| < i·spacing_per_level·interval`, `interval` being the depth interval
    /// of the view's `cams/` depth line (the spacing of the planes its depth map was swept
    /// over). The same fraction of a plane at every resolution and plane count; see
    /// [`FusionConfig::spacing_per_level`] for how it reproduces the paper on DTU. A view whose
    /// interval is unknown falls back to [`DepthTolerance::Relative`] (with a note).
    #[default]
    Spacing,
}

impl std::fmt::Display for DepthTolerance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Relative => "relative",
            Self::Spacing => "spacing",
        })
    }
}

/// How the round-trip pixel tolerance of the dynamic check is set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PixelTolerance {
    /// `reproj_px_per_level` pixels per level (D²HC: 1/4 px).
    Fixed,
    /// Level `i` allows `i·max(reproj_px_per_level, plane_px_per_level·width/planes)` pixels:
    /// never less than the fixed tolerance, and more where each hypothesis spans more pixels
    /// (`width/planes`: the reference depth map's width over the number of planes it was
    /// swept over, the view's `cams/` depth line). A depth error of a fraction of a plane
    /// moves the round trip by that fraction of the epipolar distance between planes, which
    /// grows with `width/planes`; see [`FusionConfig::plane_px_per_level`]. A view whose plane
    /// count is unknown gets the fixed tolerance.
    #[default]
    Spacing,
}

impl std::fmt::Display for PixelTolerance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Fixed => "fixed",
            Self::Spacing => "spacing",
        })
    }
}

/// A named set of defaults. In TOML, `preset = "paper"` makes every field the file does not
/// give take the preset's value (without `preset`, the defaults are [`FusionPreset::Adaptive`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FusionPreset {
    /// D²HC-RMVSNet's `fusion.py` thresholds exactly (0.25 px and 1/1300 per level) with the
    /// AWMVS paper's confidence threshold: [`FusionConfig::paper`].
    Paper,
    /// The paper's thresholds expressed in hypothesis spacings, so they fit any resolution and
    /// plane count: [`FusionConfig::adaptive`] (the default).
    #[default]
    Adaptive,
}

impl std::str::FromStr for FusionPreset {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "paper" | "d2hc" => Ok(Self::Paper),
            "adaptive" | "default" => Ok(Self::Adaptive),
            other => Err(format!(
                "unknown fusion preset '{other}': expected 'paper' (D²HC's fixed 0.25 px and 1/1300) or 'adaptive' (tolerances in hypothesis spacings)"
            )),
        }
    }
}

impl std::fmt::Display for FusionPreset {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Paper => "paper",
            Self::Adaptive => "adaptive",
        })
    }
}

/// DTU as D²HC-RMVSNet fuses it: 512 planes from 425 mm at 1 mm (MVSNet's 2.5 mm interval
/// scaled by 0.4), objects at about 700 mm. The anchor of [`DepthTolerance::Spacing`].
pub const DTU_DEPTH_INTERVAL_MM: f64 = 1.0;
/// Typical depth of a DTU object, mm (the middle of 425–935 mm is 680; the objects sit at
/// 650–750).
pub const DTU_TYPICAL_DEPTH_MM: f64 = 700.0;
/// The paper's relative depth tolerance per level (D²HC: 1/1300).
pub const PAPER_REL_DEPTH_PER_LEVEL: f64 = 1.0 / 1300.0;
/// The paper's round-trip pixel tolerance per level (D²HC: 1/4 px).
pub const PAPER_REPROJ_PX_PER_LEVEL: f64 = 0.25;

/// Everything that defines a fusion run. Every threshold is here; nothing is hard-coded.
///
/// [`Default`] is [`FusionConfig::adaptive`]; [`FusionConfig::paper`] is D²HC-RMVSNet's
/// `fusion.py` with the AWMVS paper's confidence threshold 0.25 (D²HC uses 0.35 on DTU and
/// 0.3 on Tanks and Temples). In TOML every field is optional (`preset` picks where the
/// missing ones come from) and unknown fields are an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "FusionConfigToml")]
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
    /// trip error is below `i·reproj_px_per_level` pixels and the depth error below `i` times
    /// the per-level depth tolerance ([`DepthTolerance`]); a pixel is kept when, at some level
    /// `i`, at least `i` source views are accepted. D²HC: 2.
    pub min_level: u32,
    /// Loosest level of the dynamic check (D²HC: 10). The sources accepted at this level are
    /// the ones whose reprojected depths are averaged.
    pub max_level: u32,
    /// What a view with fewer sources than `min_level` does (a stereo pair, or the end of a
    /// hand-held walk with one neighbour). `true` (the default): its tightest level becomes
    /// its number of sources (at least 1), so each of its kept pixels is confirmed by every
    /// source it has, at that level's tolerance; `false` (D²HC, the paper preset): the view
    /// gives no points, and a scene of two views none at all.
    pub min_level_per_view: bool,
    /// Round-trip reprojection error allowed per level, pixels (D²HC: 1/4, so 0.5 … 2.5 px);
    /// with `pixel_tolerance = "spacing"` the least allowed.
    pub reproj_px_per_level: f64,
    /// How the pixel tolerance is set: `fixed` (`reproj_px_per_level`, the paper) or `spacing`
    /// (also at least `plane_px_per_level·width/planes`, the default).
    pub pixel_tolerance: PixelTolerance,
    /// With `pixel_tolerance = "spacing"`: pixels allowed per level per pixel of image width
    /// per hypothesis plane.
    ///
    /// Derivation of the default: on DTU D²HC sweeps 512 planes at 1600x1200, `width/planes
    /// = 3.125` px per plane, and allows 0.25 px per level: `0.25 / 3.125 = 0.08`
    /// ([`ADAPTIVE_PLANE_PX_PER_LEVEL`]), so both terms of the maximum are the paper's 0.25 px
    /// there. At 160x128 over 48 planes it gives 0.27 px, at 320x256 over 48 planes 0.53 px
    /// (where the fixed 0.25 px is what limits the kept share), and at 160x128 over 96 planes
    /// the fixed 0.25 px.
    pub plane_px_per_level: f64,
    /// How the depth tolerance is set: `relative` (`rel_depth_per_level`, the paper) or
    /// `spacing` (`spacing_per_level` hypothesis spacings, the default).
    pub depth_tolerance: DepthTolerance,
    /// With `depth_tolerance = "relative"`: relative depth error `|d_reproj − d_ref| / d_ref`
    /// allowed per level (D²HC: 1/1300, so 0.00154 … 0.00769).
    pub rel_depth_per_level: f64,
    /// With `depth_tolerance = "spacing"`: depth error allowed per level, in depth intervals
    /// (hypothesis spacings) of the reference view.
    ///
    /// Derivation of the default: the paper's 1/1300 was set for DTU, fused by D²HC at
    /// 1600x1200 over 512 planes from 425 mm at 1 mm ([`DTU_DEPTH_INTERVAL_MM`]) with objects
    /// at about 700 mm ([`DTU_TYPICAL_DEPTH_MM`]). There 1/1300 of the depth is
    /// `700 / 1300 = 0.54 mm = 0.54` intervals, so `spacing_per_level = 0.54` gives the
    /// paper's tolerance on DTU (within 3% over the objects' 680–720 mm) and the same fraction
    /// of a plane everywhere else. At 160x128 over 48 planes (a synthetic scene at 3–8 units,
    /// interval 0.10, depth 5.5) 1/1300 is only 0.04 intervals, far below the network's
    /// sub-plane error, which is why the paper preset keeps about a fifth of the pixels there.
    pub spacing_per_level: f64,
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

/// The paper's spacing tolerance on DTU: `DTU_TYPICAL_DEPTH_MM · PAPER_REL_DEPTH_PER_LEVEL /
/// DTU_DEPTH_INTERVAL_MM` rounded to 0.54 (see [`FusionConfig::spacing_per_level`]).
pub const ADAPTIVE_SPACING_PER_LEVEL: f64 = 0.54;

/// D²HC's DTU resolution and plane count: 1600 px wide, 512 planes.
pub const DTU_WIDTH_PX: f64 = 1600.0;
/// Planes D²HC-RMVSNet sweeps on DTU.
pub const DTU_PLANES: f64 = 512.0;

/// The paper's pixel tolerance per pixel-per-plane on DTU: `0.25 / (1600 / 512) = 0.08` (see
/// [`FusionConfig::plane_px_per_level`]).
pub const ADAPTIVE_PLANE_PX_PER_LEVEL: f64 = 0.08;

impl Default for FusionConfig {
    fn default() -> Self {
        Self::adaptive()
    }
}

impl FusionConfig {
    /// D²HC-RMVSNet's `fusion.py` thresholds (levels 2..=10, 0.25 px and 1/1300 relative depth
    /// per level, 10 sources) with the AWMVS paper's confidence threshold 0.25: what this crate
    /// did before the adaptive default, field for field.
    pub fn paper() -> Self {
        Self {
            method: FusionMethod::Dynamic,
            conf_threshold: 0.25,
            max_sources: 10,
            min_level: 2,
            max_level: 10,
            min_level_per_view: false,
            reproj_px_per_level: PAPER_REPROJ_PX_PER_LEVEL,
            pixel_tolerance: PixelTolerance::Fixed,
            plane_px_per_level: ADAPTIVE_PLANE_PX_PER_LEVEL,
            depth_tolerance: DepthTolerance::Relative,
            rel_depth_per_level: PAPER_REL_DEPTH_PER_LEVEL,
            spacing_per_level: ADAPTIVE_SPACING_PER_LEVEL,
            visibility: VisibilityConfig::default(),
            stride: 1,
            write_masks: true,
            ply_encoding: PlyEncoding::Binary,
        }
    }

    /// The default: the paper's config with both tolerances tied to the hypothesis spacing
    /// (`depth_tolerance = "spacing"`, [`ADAPTIVE_SPACING_PER_LEVEL`] intervals;
    /// `pixel_tolerance = "spacing"`, [`ADAPTIVE_PLANE_PX_PER_LEVEL`] of the pixels per plane),
    /// which equal the paper's on DTU and fit any resolution and plane count, and views with
    /// fewer sources than `min_level` checked from their own count (`min_level_per_view`).
    pub fn adaptive() -> Self {
        Self {
            depth_tolerance: DepthTolerance::Spacing,
            pixel_tolerance: PixelTolerance::Spacing,
            min_level_per_view: true,
            ..Self::paper()
        }
    }

    /// The round-trip pixel error allowed per level for a reference view `width_px` wide
    /// whose depth map was swept over `planes` hypotheses (`None`: unknown, the fixed
    /// tolerance).
    pub fn reproj_px_per_level_for(&self, width_px: usize, planes: Option<usize>) -> f64 {
        match (self.pixel_tolerance, planes) {
            (PixelTolerance::Spacing, Some(n)) if n > 0 => self
                .reproj_px_per_level
                .max(self.plane_px_per_level * width_px as f64 / n as f64),
            _ => self.reproj_px_per_level,
        }
    }

    /// The config of a preset.
    pub fn preset(preset: FusionPreset) -> Self {
        match preset {
            FusionPreset::Paper => Self::paper(),
            FusionPreset::Adaptive => Self::adaptive(),
        }
    }

    /// The depth error allowed per level for a reference view whose hypothesis spacing is
    /// `depth_interval` (scene units; `None`: unknown), as `(relative, absolute)`: level `i`
    /// accepts `|d_reproj − d_ref| < i·(relative·d_ref + absolute)`. One of the two is 0.
    /// [`DepthTolerance::Spacing`] without a usable interval falls back to the relative one.
    pub fn depth_tolerance_per_level(&self, depth_interval: Option<f64>) -> (f64, f64) {
        match (self.depth_tolerance, depth_interval) {
            (DepthTolerance::Spacing, Some(iv)) if iv.is_finite() && iv > 0.0 => {
                (0.0, self.spacing_per_level * iv)
            }
            _ => (self.rel_depth_per_level, 0.0),
        }
    }
}

/// [`FusionConfig`] as written in TOML: every field optional, plus `preset`.
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FusionConfigToml {
    preset: Option<FusionPreset>,
    method: Option<FusionMethod>,
    conf_threshold: Option<f32>,
    max_sources: Option<usize>,
    min_level: Option<u32>,
    max_level: Option<u32>,
    min_level_per_view: Option<bool>,
    reproj_px_per_level: Option<f64>,
    pixel_tolerance: Option<PixelTolerance>,
    plane_px_per_level: Option<f64>,
    depth_tolerance: Option<DepthTolerance>,
    rel_depth_per_level: Option<f64>,
    spacing_per_level: Option<f64>,
    visibility: Option<VisibilityConfig>,
    stride: Option<usize>,
    write_masks: Option<bool>,
    ply_encoding: Option<PlyEncoding>,
}

impl From<FusionConfigToml> for FusionConfig {
    fn from(t: FusionConfigToml) -> Self {
        let b = Self::preset(t.preset.unwrap_or_default());
        Self {
            method: t.method.unwrap_or(b.method),
            conf_threshold: t.conf_threshold.unwrap_or(b.conf_threshold),
            max_sources: t.max_sources.unwrap_or(b.max_sources),
            min_level: t.min_level.unwrap_or(b.min_level),
            max_level: t.max_level.unwrap_or(b.max_level),
            min_level_per_view: t.min_level_per_view.unwrap_or(b.min_level_per_view),
            reproj_px_per_level: t.reproj_px_per_level.unwrap_or(b.reproj_px_per_level),
            pixel_tolerance: t.pixel_tolerance.unwrap_or(b.pixel_tolerance),
            plane_px_per_level: t.plane_px_per_level.unwrap_or(b.plane_px_per_level),
            depth_tolerance: t.depth_tolerance.unwrap_or(b.depth_tolerance),
            rel_depth_per_level: t.rel_depth_per_level.unwrap_or(b.rel_depth_per_level),
            spacing_per_level: t.spacing_per_level.unwrap_or(b.spacing_per_level),
            visibility: t.visibility.unwrap_or(b.visibility),
            stride: t.stride.unwrap_or(b.stride),
            write_masks: t.write_masks.unwrap_or(b.write_masks),
            ply_encoding: t.ply_encoding.unwrap_or(b.ply_encoding),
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
        positive("spacing_per_level", self.spacing_per_level)?;
        positive("plane_px_per_level", self.plane_px_per_level)?;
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
            FusionMethod::Dynamic if self.min_level_per_view => 1,
            FusionMethod::Dynamic => self.min_level as usize,
            FusionMethod::Visibility => self.visibility.min_source_views,
        }
    }

    /// The tightest level of the dynamic check for a view with `sources` source views:
    /// `min_level`, or with `min_level_per_view` at most `max(1, sources)`.
    pub fn min_level_for(&self, sources: usize) -> u32 {
        if self.min_level_per_view {
            let own = u32::try_from(sources.max(1)).unwrap_or(u32::MAX);
            self.min_level.min(own)
        } else {
            self.min_level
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

    /// What `FusionConfig::default()` was before the adaptive default, field by field.
    fn before_adaptive() -> [(&'static str, String); 13] {
        [
            ("method", "dynamic".into()),
            ("conf_threshold", "0.25".into()),
            ("max_sources", "10".into()),
            ("min_level", "2".into()),
            ("max_level", "10".into()),
            ("reproj_px_per_level", "0.25".into()),
            ("rel_depth_per_level", (1.0f64 / 1300.0).to_string()),
            ("visibility", "1 0.01 3".into()),
            ("stride", "1".into()),
            ("write_masks", "true".into()),
            ("ply_encoding", "binary".into()),
            ("depth_tolerance", "relative".into()),
            ("pixel_tolerance", "fixed".into()),
        ]
    }

    fn fields(c: &FusionConfig) -> [(&'static str, String); 13] {
        let v = &c.visibility;
        [
            ("method", c.method.to_string()),
            ("conf_threshold", c.conf_threshold.to_string()),
            ("max_sources", c.max_sources.to_string()),
            ("min_level", c.min_level.to_string()),
            ("max_level", c.max_level.to_string()),
            ("reproj_px_per_level", c.reproj_px_per_level.to_string()),
            ("rel_depth_per_level", c.rel_depth_per_level.to_string()),
            (
                "visibility",
                format!(
                    "{} {} {}",
                    v.reproj_error_px, v.rel_depth_error, v.min_source_views
                ),
            ),
            ("stride", c.stride.to_string()),
            ("write_masks", c.write_masks.to_string()),
            (
                "ply_encoding",
                format!("{:?}", c.ply_encoding).to_lowercase(),
            ),
            ("depth_tolerance", c.depth_tolerance.to_string()),
            ("pixel_tolerance", c.pixel_tolerance.to_string()),
        ]
    }

    #[test]
    fn the_paper_preset_is_the_old_default_field_by_field() {
        let p = FusionConfig::paper();
        p.validate().unwrap();
        for (got, want) in fields(&p).iter().zip(before_adaptive().iter()) {
            assert_eq!(got, want);
        }
        assert_eq!(p.rel_depth_per_level.to_bits(), (1.0f64 / 1300.0).to_bits());
        assert_eq!(p.num_levels(), 9);
        assert_eq!(FusionConfig::preset(FusionPreset::Paper), p);
        // The relative tolerance whatever the interval: the kernel's absolute term is 0.
        assert_eq!(p.depth_tolerance_per_level(Some(0.1)), (1.0 / 1300.0, 0.0));
    }

    #[test]
    fn the_default_is_adaptive_and_differs_from_the_paper_only_in_tolerances_and_few_sources() {
        let d = FusionConfig::default();
        d.validate().unwrap();
        assert_eq!(d, FusionConfig::adaptive());
        assert_eq!(d.depth_tolerance, DepthTolerance::Spacing);
        assert_eq!(d.pixel_tolerance, PixelTolerance::Spacing);
        assert_eq!(
            FusionConfig {
                depth_tolerance: DepthTolerance::Relative,
                pixel_tolerance: PixelTolerance::Fixed,
                min_level_per_view: false,
                ..d.clone()
            },
            FusionConfig::paper()
        );
        // Views with fewer sources than min_level: checked from their own count by default,
        // skipped by the paper (D²HC).
        assert_eq!(
            (d.min_level_for(1), d.min_level_for(2), d.min_level_for(7)),
            (1, 2, 2)
        );
        assert_eq!(d.min_level_for(0), 1);
        assert_eq!(FusionConfig::paper().min_level_for(1), 2);
        assert_eq!(d.min_sources_needed(), 1);
        assert_eq!(FusionConfig::paper().min_sources_needed(), 2);
        // Pixel tolerance: the paper's 0.25 px at least; 0.08 px per pixel per plane.
        assert_eq!(d.reproj_px_per_level_for(160, None), 0.25);
        assert_eq!(d.reproj_px_per_level_for(160, Some(96)), 0.25);
        assert!((d.reproj_px_per_level_for(160, Some(48)) - 0.08 * 160.0 / 48.0).abs() < 1e-12);
        assert!((d.reproj_px_per_level_for(320, Some(48)) - 0.5333).abs() < 1e-4);
        assert_eq!(
            FusionConfig::paper().reproj_px_per_level_for(320, Some(48)),
            0.25
        );
        // A view without an interval gets the paper's relative tolerance.
        assert_eq!(d.depth_tolerance_per_level(None), (1.0 / 1300.0, 0.0));
        assert_eq!(d.depth_tolerance_per_level(Some(0.0)), (1.0 / 1300.0, 0.0));
        assert_eq!(
            d.depth_tolerance_per_level(Some(f64::NAN)),
            (1.0 / 1300.0, 0.0)
        );
    }

    /// DTU as D²HC fuses it (512 planes from 425 mm at 1 mm): the spacing rule's tolerance is
    /// the paper's 1/1300 of the depth within 1 % at 700 mm and 4 % over the objects' 680–720.
    #[test]
    fn on_dtu_the_spacing_rule_is_the_papers() {
        let a = FusionConfig::adaptive();
        let p = FusionConfig::paper();
        let derived = DTU_TYPICAL_DEPTH_MM * PAPER_REL_DEPTH_PER_LEVEL / DTU_DEPTH_INTERVAL_MM;
        assert!((derived - 0.5385).abs() < 1e-4, "{derived}");
        assert!((ADAPTIVE_SPACING_PER_LEVEL / derived - 1.0).abs() < 0.01);
        let (rel, abs) = a.depth_tolerance_per_level(Some(DTU_DEPTH_INTERVAL_MM));
        assert_eq!(rel, 0.0);
        assert!((abs - 0.54).abs() < 1e-12, "{abs} mm");
        for (depth_mm, within) in [(700.0, 0.01), (680.0, 0.04), (720.0, 0.04)] {
            let paper_mm = p.rel_depth_per_level * depth_mm;
            let ratio = abs / paper_mm;
            assert!((ratio - 1.0).abs() < within, "{depth_mm} mm: {ratio}");
        }
        // The pixel tolerance: 1600 px over 512 planes gives the paper's 0.25 px exactly.
        assert!(
            (ADAPTIVE_PLANE_PX_PER_LEVEL * DTU_WIDTH_PX / DTU_PLANES - PAPER_REPROJ_PX_PER_LEVEL)
                .abs()
                < 1e-12
        );
        assert!((a.reproj_px_per_level_for(1600, Some(512)) - 0.25).abs() < 1e-12);
        // At the 48-plane, 160x128 synthetic scene (3–8 units, depth 5.5) the paper allows
        // 0.04 spacings per level, the spacing rule 0.54: 13 times more.
        let interval = 5.0 / 47.0;
        let paper_spacings = p.rel_depth_per_level * 5.5 / interval;
        assert!((paper_spacings - 0.0398).abs() < 1e-3, "{paper_spacings}");
    }

    #[test]
    fn toml_round_trip_presets_and_unknown_fields() {
        for c in [
            FusionConfig {
                method: FusionMethod::Visibility,
                stride: 2,
                ..FusionConfig::default()
            },
            FusionConfig::paper(),
            FusionConfig {
                spacing_per_level: 0.8,
                ..FusionConfig::adaptive()
            },
        ] {
            let text = c.to_toml().unwrap();
            assert!(text.contains("depth_tolerance = "), "{text}");
            let back = FusionConfig::from_toml(&text).unwrap();
            assert_eq!(back, c);
        }
        let partial = FusionConfig::from_toml("conf_threshold = 0.5\n").unwrap();
        assert_eq!(partial.conf_threshold, 0.5);
        assert_eq!(partial.max_level, 10);
        assert_eq!(partial.depth_tolerance, DepthTolerance::Spacing);
        // A preset fills the fields the file does not give.
        let paper = FusionConfig::from_toml("preset = \"paper\"\n").unwrap();
        assert_eq!(paper, FusionConfig::paper());
        let tuned = FusionConfig::from_toml("preset = \"paper\"\nmin_level = 3\n").unwrap();
        assert_eq!(
            tuned,
            FusionConfig {
                min_level: 3,
                ..FusionConfig::paper()
            }
        );
        let adaptive = FusionConfig::from_toml("preset = \"adaptive\"\n").unwrap();
        assert_eq!(adaptive, FusionConfig::adaptive());
        let vis = FusionConfig::from_toml("[visibility]\nmin_source_views = 2\n").unwrap();
        assert_eq!(vis.visibility.min_source_views, 2);
        assert_eq!(vis.visibility.reproj_error_px, 1.0);
        for (text, needle) in [
            ("conf_treshold = 0.5\n", "conf_treshold"),
            ("preset = \"papr\"\n", "papr"),
            ("depth_tolerance = \"absolute\"\n", "absolute"),
            ("[visibility]\nmin_views = 2\n", "min_views"),
        ] {
            let err = FusionConfig::from_toml(text).unwrap_err().to_string();
            assert!(err.contains(needle), "{text}: {err}");
        }
        let err = FusionConfig::from_toml("spacing_per_level = 0\n")
            .unwrap_err()
            .to_string();
        assert!(err.contains("spacing_per_level"), "{err}");
        assert_eq!("paper".parse::<FusionPreset>(), Ok(FusionPreset::Paper));
        assert!("x".parse::<FusionPreset>().is_err());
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
                    spacing_per_level: f64::INFINITY,
                    ..FusionConfig::default()
                },
                "spacing_per_level",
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
