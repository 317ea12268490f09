//! `ablate.toml`: the base training config, the variants, the seeds and the held-out evaluation.
//!
//! Evaluation settings are tables laid over defaults derived from the training config (as
//! `data.synth` is in `awmvs train`), so that a partial `[eval.points]` does not fall back to
//! DTU's millimetre defaults; `DIR/ablate.toml` records every table filled in.

use crate::PipelineError;
use crate::error::{Context, ensure};
use awmvs_core::DepthSampling;
use awmvs_eval::{DepthEvalConfig, PointEvalConfig};
use awmvs_fusion::FusionConfig;
use awmvs_net::loss::LossKind;
use awmvs_net::predict::PredictConfig;
use awmvs_synth::SynthConfig;
use awmvs_train::{DataConfig, TrainConfig};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

type Result<T, E = PipelineError> = std::result::Result<T, E>;

/// The whole ablation. Every field has a default; unknown fields are an error.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AblateConfig {
    /// Where results go (default: `runs/<config file stem>`; `--out` overrides; relative to
    /// the working directory).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub out: Option<PathBuf>,
    /// Training seeds (weight init, sample order, crops), the same for every variant
    /// (default `[0, 1, 2]`). The training scenes are `train.data`'s, fixed across runs.
    pub seeds: Vec<u64>,
    /// The base training config of every run, a full `awmvs train` config (default: its
    /// defaults, the paper's). Each run takes it, applies its variant, and sets `seed`.
    pub train: TrainConfig,
    /// The variants trained (default: the paper's five, see [`default_variants`]).
    pub variants: Vec<Variant>,
    /// Held-out scenes and how each trained network is judged on them.
    pub eval: EvalSection,
}

impl Default for AblateConfig {
    fn default() -> Self {
        Self {
            out: None,
            seeds: vec![0, 1, 2],
            train: TrainConfig::default(),
            variants: default_variants(),
            eval: EvalSection::default(),
        }
    }
}

/// One row of the ablation: a loss with or without the offset module.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Variant {
    /// Names the run folders `runs/<name>_s<seed>` and the rows (letters, digits, `_`, `-`).
    pub name: String,
    /// `train.loss.kind` of this variant.
    pub loss: LossKind,
    /// The offset module: sets `train.net.use_offset` (the head exists and its offset is added
    /// at the mode) and `train.loss.use_offset` (W moves the planes by it). `false` gives the
    /// mode plane, or the soft-argmin for `l1`.
    pub use_offset: bool,
    /// The paper tables it is a row of: 3 (losses), 4 (offsets). Default by loss: `l1` [3],
    /// `ce` [4], `ce_offset` [3, 4], `wasserstein` [4], `adaptive_wasserstein` [3, 4].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tables: Option<Vec<u8>>,
    /// Row label in tables 3 and 4 (default by loss: `L1`, `CE`, `W`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<String>,
    /// Fields of `[train]` overridden for this variant only (any training field except
    /// `seed`), e.g. `train = { optim = { lr = 5e-4 } }` (default: none).
    #[serde(default)]
    pub train: toml::Table,
}

impl Variant {
    fn new(name: &str, loss: LossKind, use_offset: bool) -> Self {
        Self {
            name: name.into(),
            loss,
            use_offset,
            tables: None,
            label: None,
            train: toml::Table::new(),
        }
    }

    /// The tables it belongs to (given, or by loss).
    pub fn tables(&self) -> Vec<u8> {
        self.tables.clone().unwrap_or_else(|| match self.loss {
            LossKind::L1 => vec![3],
            LossKind::Ce | LossKind::Wasserstein => vec![4],
            LossKind::CeOffset | LossKind::AdaptiveWasserstein => vec![3, 4],
        })
    }

    /// The paper's row label (given, or by loss).
    pub fn label(&self) -> String {
        self.label.clone().unwrap_or_else(|| {
            match self.loss {
                LossKind::L1 => "L1",
                LossKind::Ce | LossKind::CeOffset => "CE",
                LossKind::Wasserstein | LossKind::AdaptiveWasserstein => "W",
            }
            .into()
        })
    }
}

/// The paper's Tables 3 and 4: soft-argmin L1, CE, CE + offset, W without offset, and the
/// adaptive Wasserstein loss (W + offset + CE).
pub fn default_variants() -> Vec<Variant> {
    vec![
        Variant::new("l1", LossKind::L1, false),
        Variant::new("ce", LossKind::Ce, false),
        Variant::new("ce_offset", LossKind::CeOffset, true),
        Variant::new("wasserstein", LossKind::Wasserstein, false),
        Variant::new("adaptive_wasserstein", LossKind::AdaptiveWasserstein, true),
    ]
}

/// Held-out synthetic scenes and the predict → fuse → evaluate settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EvalSection {
    /// Base seed of the held-out scenes: scene k is generated with `scene_seed(seed, k)`
    /// (default 1000). Must differ from `train.data.seed`; the scene seeds are checked to be
    /// disjoint from the training scenes'.
    pub seed: u64,
    /// Number of held-out scenes (default 2); metrics are their mean.
    pub num_scenes: usize,
    /// `awmvs synth` fields of the held-out scenes (default: the generator's, with `width` x
    /// `height` = the training crop, `num_views` = `predict.views` + 2 (at least 5), `depth_num` = `predict.depth_num` so that
    /// an "interval" is one hypothesis spacing). No `seed` (see `seed`).
    pub synth: toml::Table,
    /// `awmvs predict` settings (default: `views` = `train.sample.views`, `depth_num` =
    /// `train.net.num_hypotheses_train`, the training `depth_sampling`, `max_width` x
    /// `max_height` = the scene size, so depth maps are at the GT resolution).
    pub predict: toml::Table,
    /// `awmvs fuse` settings (default: D²HC's dynamic consistency with the paper's confidence
    /// 0.25, but levels 2–4 with 0.5 px and 1 % per level: D²HC's 0.25 px and 1/1300 are for
    /// 1600x1200 DTU at 512 planes and keep almost nothing of a 16-plane 64x48 map; no masks).
    pub fusion: toml::Table,
    /// `awmvs eval depth` settings (default: interval multiples 1 and 3, absolute thresholds
    /// 0.05, 0.1, 0.2 scene units). `interval_multiples` must contain 1 and 3.
    pub depth: toml::Table,
    /// `awmvs eval points` settings in scene units (default: thinning 0.01, outlier cut 0.5,
    /// τ = 0.05, 0.1, 0.2; the objects span about 3 units).
    pub points: toml::Table,
}

impl Default for EvalSection {
    fn default() -> Self {
        Self {
            seed: 1000,
            num_scenes: 2,
            synth: toml::Table::new(),
            predict: toml::Table::new(),
            fusion: toml::Table::new(),
            depth: toml::Table::new(),
            points: toml::Table::new(),
        }
    }
}

/// The evaluation settings with every default filled in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalSettings {
    pub seed: u64,
    pub num_scenes: usize,
    /// Without its seed (scene k's is `scene_seed(seed, k)`).
    pub synth: SynthConfig,
    pub predict: PredictConfig,
    pub fusion: FusionConfig,
    pub depth: DepthEvalConfig,
    pub points: PointEvalConfig,
}

impl EvalSettings {
    /// The generator config of held-out scene `k`.
    pub fn scene_config(&self, k: usize) -> SynthConfig {
        SynthConfig {
            seed: awmvs_synth::scene_seed(self.seed, k),
            ..self.synth.clone()
        }
    }
}

/// Lays `over` onto `base`, recursively: tables merge key by key, anything else replaces.
pub fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

/// `base` with the fields of `over` laid onto it, checked by `T`'s deserialiser (unknown
/// fields are errors naming `what`).
pub fn overlay<T: Serialize + DeserializeOwned>(
    base: &T,
    over: &toml::Table,
    what: &str,
) -> Result<T> {
    let mut table = toml::Table::try_from(base).with_context(|| format!("serialising {what}"))?;
    merge(&mut table, over);
    toml::Value::Table(table)
        .try_into()
        .with_context(|| format!("in {what}"))
}

fn table_of<T: Serialize>(value: &T, what: &str) -> Result<toml::Table> {
    toml::Table::try_from(value).with_context(|| format!("serialising {what}"))
}

fn int(v: usize) -> toml::Value {
    toml::Value::Integer(v as i64)
}

impl AblateConfig {
    /// Parses TOML and resolves relative training data paths against `base` (the config
    /// file's folder).
    pub fn from_toml(text: &str, base: &Path) -> Result<Self> {
        let mut cfg: AblateConfig = toml::from_str(text)?;
        cfg.train.resolve_paths(base);
        Ok(cfg)
    }

    /// Reads and parses a config file.
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        Self::from_toml(&text, path.parent().unwrap_or(Path::new(".")))
            .with_context(|| format!("in {}", path.display()))
    }

    /// Checks seeds and variants, naming the field.
    pub fn validate(&self) -> Result<()> {
        ensure(!self.seeds.is_empty(), || {
            "seeds: list at least one seed".into()
        })?;
        let mut seeds = self.seeds.clone();
        seeds.sort_unstable();
        seeds.dedup();
        ensure(seeds.len() == self.seeds.len(), || {
            format!("seeds: {:?} lists a seed twice", self.seeds)
        })?;
        ensure(!self.variants.is_empty(), || {
            "variants: list at least one".into()
        })?;
        for (i, v) in self.variants.iter().enumerate() {
            ensure(
                !v.name.is_empty()
                    && v.name
                        .chars()
                        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-'),
                || {
                    format!(
                        "variants[{i}].name `{}`: use letters, digits, `_` and `-` (it names folders)",
                        v.name
                    )
                },
            )?;
            ensure(self.variants[..i].iter().all(|w| w.name != v.name), || {
                format!("variants: the name `{}` is used twice", v.name)
            })?;
            if v.loss == LossKind::CeOffset && !v.use_offset {
                return Err(PipelineError::Invalid(format!(
                    "variants[{i}] ({}): loss ce_offset trains the offset head; it needs use_offset = true (CE without offsets is loss = \"ce\")",
                    v.name
                )));
            }
            if v.train.contains_key("seed") {
                return Err(PipelineError::Invalid(format!(
                    "variants[{i}].train.seed: the training seed comes from `seeds`, the same for every variant"
                )));
            }
            if let Some(t) = &v.tables {
                ensure(t.iter().all(|n| *n == 3 || *n == 4), || {
                    format!(
                        "variants[{i}].tables {t:?}: only 3 and 4 (the paper's ablation tables)"
                    )
                })?;
            }
        }
        ensure(self.eval.num_scenes > 0, || {
            "eval.num_scenes: at least 1 held-out scene".into()
        })?;
        if self.eval.synth.contains_key("seed") {
            return Err(PipelineError::Invalid("eval.synth.seed is not used: held-out scene k is generated with a seed derived from eval.seed and k; set eval.seed instead".into()));
        }
        Ok(())
    }

    /// The training config of `variant` at `seed`: the base, the variant's loss and offset
    /// switches, its overrides, then the seed.
    pub fn run_config(&self, variant: &Variant, seed: u64) -> Result<TrainConfig> {
        let mut base = table_of(&self.train, "[train]")?;
        let mut switches = toml::Table::new();
        let mut loss = toml::Table::new();
        loss.insert(
            "kind".into(),
            toml::Value::String(variant.loss.name().into()),
        );
        loss.insert(
            "use_offset".into(),
            toml::Value::Boolean(variant.use_offset),
        );
        switches.insert("loss".into(), toml::Value::Table(loss));
        let mut net = toml::Table::new();
        net.insert(
            "use_offset".into(),
            toml::Value::Boolean(variant.use_offset),
        );
        switches.insert("net".into(), toml::Value::Table(net));
        merge(&mut base, &switches);
        merge(&mut base, &variant.train);
        let mut cfg: TrainConfig = toml::Value::Table(base)
            .try_into()
            .with_context(|| format!("in the training config of variant `{}`", variant.name))?;
        cfg.seed = seed;
        Ok(cfg)
    }

    /// The evaluation settings with the defaults derived from `[train]` filled in; also writes
    /// the effective tables back into `self.eval` (what `DIR/ablate.toml` records).
    pub fn resolve_eval(&mut self) -> Result<EvalSettings> {
        let t = &self.train;
        let e = &self.eval;
        // Predict first without the image size (the scene's size defaults to the crop, and
        // the scene's DEPTH_NUM to the predict planes).
        let mut predict_base = table_of(&PredictConfig::default(), "eval.predict")?;
        predict_base.insert("views".into(), int(t.sample.views));
        predict_base.insert("depth_num".into(), int(t.net.num_hypotheses_train));
        predict_base.insert(
            "depth_sampling".into(),
            toml::Value::try_from(t.net.depth_sampling)?,
        );
        merge(&mut predict_base, &e.predict);
        let partial: PredictConfig = toml::Value::Table(predict_base.clone())
            .try_into()
            .context("in eval.predict (the fields of `awmvs predict --config`'s [predict])")?;

        let mut synth_base = table_of(&SynthConfig::default(), "eval.synth")?;
        synth_base.remove("seed");
        synth_base.insert("width".into(), int(t.sample.crop_width));
        synth_base.insert("height".into(), int(t.sample.crop_height));
        synth_base.insert("num_views".into(), int((partial.views + 2).max(5)));
        synth_base.insert("depth_num".into(), int(partial.depth_num));
        merge(&mut synth_base, &e.synth);
        let synth: SynthConfig = toml::Value::Table(synth_base)
            .try_into()
            .context("in eval.synth (the fields of `awmvs synth --config`)")?;
        synth.validate().context("in eval.synth")?;

        if !e.predict.contains_key("max_width") {
            predict_base.insert("max_width".into(), int(synth.width));
        }
        if !e.predict.contains_key("max_height") {
            predict_base.insert("max_height".into(), int(synth.height));
        }
        let predict: PredictConfig = toml::Value::Table(predict_base)
            .try_into()
            .context("in eval.predict")?;
        predict.validate().context("in eval.predict")?;

        let fusion_default = FusionConfig {
            max_level: 4,
            reproj_px_per_level: 0.5,
            rel_depth_per_level: 0.01,
            write_masks: false,
            ..FusionConfig::paper()
        };
        let fusion = overlay(&fusion_default, &e.fusion, "eval.fusion")?;
        fusion.validate().context("in eval.fusion")?;
        let depth_default = DepthEvalConfig {
            abs_thresholds: vec![0.05, 0.1, 0.2],
            ..DepthEvalConfig::default()
        };
        let depth = overlay(&depth_default, &e.depth, "eval.depth")?;
        depth.validate().context("in eval.depth")?;
        for k in [1.0, 3.0] {
            ensure(depth.interval_multiples.contains(&k), || {
                format!(
                    "eval.depth.interval_multiples {:?} must contain {k} (the tables report within 1 and 3 intervals)",
                    depth.interval_multiples
                )
            })?;
        }
        let points_default = PointEvalConfig {
            downsample: 0.01,
            max_dist: 0.5,
            tau: vec![0.05, 0.1, 0.2],
            inbound_margin: 0.5,
            ..PointEvalConfig::default()
        };
        let points = overlay(&points_default, &e.points, "eval.points")?;
        points.validate().context("in eval.points")?;

        // Depth maps must come out at the GT's size: no shrink, no crop.
        ensure(
            synth.width.is_multiple_of(4) && synth.height.is_multiple_of(4),
            || {
                format!(
                    "eval.synth: {}x{} must be multiples of 4 (the network's input; depth maps are compared at the GT's size)",
                    synth.width, synth.height
                )
            },
        )?;
        ensure(
            predict.max_width >= synth.width && predict.max_height >= synth.height,
            || {
                format!(
                    "eval.predict.max_width x max_height ({}x{}) is smaller than the held-out scenes ({}x{}): depth maps would not match the GT's size",
                    predict.max_width, predict.max_height, synth.width, synth.height
                )
            },
        )?;
        ensure(predict.views <= synth.num_views, || {
            format!(
                "eval.predict.views = {} but the held-out scenes have {} views",
                predict.views, synth.num_views
            )
        })?;
        if let DataConfig::Synthetic(d) = &t.data {
            ensure(d.seed != e.seed, || {
                format!(
                    "eval.seed = {} equals train.data.seed: the held-out scenes would be training scenes",
                    e.seed
                )
            })?;
            let train_seeds: std::collections::HashSet<u64> = (0..d.num_scenes)
                .map(|k| awmvs_synth::scene_seed(d.seed, k))
                .collect();
            for k in 0..e.num_scenes {
                let s = awmvs_synth::scene_seed(e.seed, k);
                ensure(!train_seeds.contains(&s), || {
                    format!(
                        "held-out scene {k} (seed {s}) is also a training scene: choose another eval.seed"
                    )
                })?;
            }
        }
        let settings = EvalSettings {
            seed: e.seed,
            num_scenes: e.num_scenes,
            synth,
            predict,
            fusion,
            depth,
            points,
        };
        let mut synth_table = table_of(&settings.synth, "eval.synth")?;
        synth_table.remove("seed");
        self.eval.synth = synth_table;
        self.eval.predict = table_of(&settings.predict, "eval.predict")?;
        self.eval.fusion = table_of(&settings.fusion, "eval.fusion")?;
        self.eval.depth = table_of(&settings.depth, "eval.depth")?;
        self.eval.points = table_of(&settings.points, "eval.points")?;
        for v in &mut self.variants {
            v.tables = Some(v.tables());
            v.label = Some(v.label());
        }
        Ok(settings)
    }

    /// The effective config as TOML (`DIR/ablate.toml`).
    pub fn to_toml(&self) -> Result<String> {
        Ok(toml::to_string(self)?)
    }
}

/// Depth sampling names for the report.
pub fn sampling_name(s: DepthSampling) -> &'static str {
    match s {
        DepthSampling::Uniform => "uniform",
        DepthSampling::InverseDepth => "inverse depth",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_five_variants_and_three_seeds() {
        let cfg = AblateConfig::from_toml("", Path::new(".")).unwrap();
        assert_eq!(cfg.seeds, vec![0, 1, 2]);
        let names: Vec<_> = cfg.variants.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(
            names,
            [
                "l1",
                "ce",
                "ce_offset",
                "wasserstein",
                "adaptive_wasserstein"
            ]
        );
        let offsets: Vec<_> = cfg.variants.iter().map(|v| v.use_offset).collect();
        assert_eq!(offsets, [false, false, true, false, true]);
        cfg.validate().unwrap();
    }

    #[test]
    fn run_config_applies_variant_switches_overrides_and_seed() {
        let text = r#"
seeds = [4]
[train]
epochs = 3
[train.optim]
lr = 0.002
batch_size = 1
[[variants]]
name = "w"
loss = "wasserstein"
use_offset = false
train = { optim = { lr = 0.0005 } }
"#;
        let cfg = AblateConfig::from_toml(text, Path::new(".")).unwrap();
        cfg.validate().unwrap();
        let run = cfg.run_config(&cfg.variants[0], 4).unwrap();
        assert_eq!(run.loss.kind, LossKind::Wasserstein);
        assert!(!run.loss.use_offset && !run.net.use_offset);
        assert_eq!(run.optim.lr, 0.0005);
        // Untouched base fields survive the override of a sibling field.
        assert_eq!(run.optim.batch_size, 1);
        assert_eq!((run.epochs, run.seed), (3, 4));
    }

    #[test]
    fn bad_configs_name_the_field() {
        let e = AblateConfig::from_toml("sedes = [1]", Path::new(".")).unwrap_err();
        assert!(e.chain().contains("sedes"), "{}", e.chain());
        let cfg = AblateConfig::from_toml(
            "[[variants]]\nname = \"x\"\nloss = \"ce_offset\"\nuse_offset = false",
            Path::new("."),
        )
        .unwrap();
        let e = cfg.validate().unwrap_err().to_string();
        assert!(e.contains("use_offset = true"), "{e}");
        let mut cfg = AblateConfig::default();
        cfg.eval
            .points
            .insert("max_dst".into(), toml::Value::Float(1.0));
        let e = cfg.resolve_eval().unwrap_err().chain();
        assert!(e.contains("max_dst"), "{e}");
    }

    #[test]
    fn eval_defaults_follow_the_training_config() {
        let mut cfg = AblateConfig::default();
        cfg.train.sample.crop_width = 64;
        cfg.train.sample.crop_height = 48;
        cfg.train.sample.views = 3;
        cfg.train.net.num_hypotheses_train = 16;
        cfg.eval
            .points
            .insert("tau".into(), toml::Value::Array(vec![0.3.into()]));
        let e = cfg.resolve_eval().unwrap();
        assert_eq!(
            (e.synth.width, e.synth.height, e.synth.depth_num),
            (64, 48, 16)
        );
        assert_eq!((e.predict.views, e.predict.depth_num), (3, 16));
        assert_eq!((e.predict.max_width, e.predict.max_height), (64, 48));
        // A partial table keeps the synthetic defaults of its other fields.
        assert_eq!((e.points.tau.clone(), e.points.max_dist), (vec![0.3], 0.5));
        assert_eq!(e.fusion.max_level, 4);
        // The effective tables are written back for ablate.toml.
        assert_eq!(cfg.eval.predict["depth_num"].as_integer(), Some(16));
        cfg.eval.seed = 0;
        let mut same = cfg.clone();
        assert!(
            same.resolve_eval().is_err(),
            "eval.seed = data.seed must be refused"
        );
    }

    #[test]
    fn the_presets_parse_and_resolve() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs");
        for (name, runs, views) in [
            ("ablate_smoke.toml", 4, 4),
            ("ablate_small.toml", 15, 5),
            ("ablate_medium.toml", 15, 5),
            ("ablate_large.toml", 15, 9),
        ] {
            let mut cfg = AblateConfig::load(&dir.join(name)).unwrap();
            cfg.validate().unwrap();
            let eval = cfg.resolve_eval().unwrap();
            assert_eq!(cfg.variants.len() * cfg.seeds.len(), runs, "{name}");
            assert_eq!(eval.synth.num_views, views, "{name}");
            for v in &cfg.variants {
                let run = cfg.run_config(v, cfg.seeds[0]).unwrap();
                run.validate().unwrap();
            }
            // The effective config reads back as itself.
            let again = AblateConfig::from_toml(&cfg.to_toml().unwrap(), Path::new(".")).unwrap();
            assert_eq!(again, cfg, "{name}");
        }
    }
}
