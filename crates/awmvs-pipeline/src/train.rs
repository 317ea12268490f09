//! Setting up a training run of `awmvs train` (and of each run of an ablation): the config
//! from a file with command-line overrides, the scenes it trains on (synthetic scenes are
//! generated here, on first use), and a new or resumed [`Trainer`].

use crate::PipelineError;
use crate::error::Context;
use awmvs_net::DeviceKind;
use awmvs_net::loss::LossKind;
use awmvs_synth::SynthConfig;
use awmvs_train::data::{CachedSource, DataError, SceneData, SceneSource, ValSplit};
use awmvs_train::{DataConfig, SyntheticData, TrainConfig, TrainData, Trainer};
use rayon::prelude::*;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// Reads a training config, resolving relative data paths against the file's folder.
pub fn load_train_config(path: &Path) -> Result<TrainConfig, PipelineError> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut cfg =
        TrainConfig::from_toml(&text).with_context(|| format!("in {}", path.display()))?;
    cfg.resolve_paths(path.parent().unwrap_or(Path::new(".")));
    Ok(cfg)
}

/// Fields of a training config set from the command line (`None`: as the config says).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrainOverrides {
    pub epochs: Option<usize>,
    pub steps_per_epoch: Option<usize>,
    pub lr: Option<f64>,
    pub batch_size: Option<usize>,
    pub views: Option<usize>,
    pub crop_width: Option<usize>,
    pub crop_height: Option<usize>,
    pub depth_num: Option<usize>,
    /// A loss name (`l1`, `ce`, `ce_offset`, `wasserstein`, `adaptive_wasserstein`).
    pub loss: Option<String>,
    pub seed: Option<u64>,
    /// A device name (`cpu`, `wgpu`, `cuda`).
    pub device: Option<String>,
    pub checkpoint_every: Option<usize>,
    pub val_every: Option<usize>,
}

impl TrainOverrides {
    /// Sets the given fields of `cfg`; unknown loss or device names are errors.
    pub fn apply(&self, cfg: &mut TrainConfig) -> Result<(), PipelineError> {
        macro_rules! set {
            ($field:expr, $value:expr) => {
                if let Some(v) = $value {
                    $field = v;
                }
            };
        }
        set!(cfg.epochs, self.epochs);
        set!(cfg.steps_per_epoch, self.steps_per_epoch);
        set!(cfg.optim.lr, self.lr);
        set!(cfg.optim.batch_size, self.batch_size);
        set!(cfg.sample.views, self.views);
        set!(cfg.sample.crop_width, self.crop_width);
        set!(cfg.sample.crop_height, self.crop_height);
        set!(cfg.net.num_hypotheses_train, self.depth_num);
        set!(cfg.seed, self.seed);
        set!(cfg.checkpoint_every, self.checkpoint_every);
        set!(cfg.val_every, self.val_every);
        if let Some(l) = &self.loss {
            cfg.loss.kind = parse_loss(l)?;
        }
        if let Some(d) = &self.device {
            cfg.device = d.parse::<DeviceKind>()?;
        }
        Ok(())
    }
}

fn parse_loss(name: &str) -> Result<LossKind, PipelineError> {
    let all = [
        LossKind::L1,
        LossKind::Ce,
        LossKind::CeOffset,
        LossKind::Wasserstein,
        LossKind::AdaptiveWasserstein,
    ];
    all.into_iter().find(|k| k.name() == name).ok_or_else(|| {
        PipelineError::Invalid(format!(
            "unknown loss `{name}`: expected one of {}",
            all.map(LossKind::name).join(", ")
        ))
    })
}

/// The generator config of the synthetic data: the user's `data.synth` table over the
/// generator's defaults, with the image size defaulting to the crop and the number of views to
/// two more than a sample uses (so references have sources to spare).
pub fn synth_config(data: &SyntheticData, cfg: &TrainConfig) -> Result<SynthConfig, PipelineError> {
    if data.synth.contains_key("seed") {
        return Err(PipelineError::Invalid(
            "data.synth.seed is not used: scene k is generated with a seed derived from data.seed and k; set data.seed instead".into(),
        ));
    }
    let mut table = data.synth.clone();
    let mut default = |key: &str, v: usize| {
        table
            .entry(key.to_string())
            .or_insert(toml::Value::Integer(v as i64));
    };
    default("width", cfg.sample.crop_width);
    default("height", cfg.sample.crop_height);
    default("num_views", cfg.sample.views + 2);
    let synth: SynthConfig = toml::Value::Table(table)
        .try_into()
        .context("in data.synth (the fields of `awmvs synth --config`)")?;
    synth.validate().context("in data.synth")?;
    Ok(synth)
}

/// The effective `data.synth` table: every generator field, without the per-scene seed.
fn synth_table(synth: &SynthConfig) -> Result<toml::Table, PipelineError> {
    let mut table = toml::Table::try_from(synth).context("serialising the synth config")?;
    table.remove("seed");
    Ok(table)
}

/// A synthetic scene in the training format: every view has exact GT depth.
pub fn scene_data(s: awmvs_synth::SynthScene, name: String) -> SceneData {
    SceneData::with_gt(
        name,
        &s.cameras,
        s.images,
        s.depths,
        &s.depth_ranges,
        &s.pairs,
    )
}

/// `num_scenes` synthetic scenes generated on first use (scene k from `scene_seed(seed, k)`).
fn synthetic_source(data: &SyntheticData, synth: SynthConfig) -> Arc<dyn SceneSource> {
    let base = data.seed;
    Arc::new(CachedSource::new(data.num_scenes, move |k| {
        let cfg = SynthConfig {
            seed: awmvs_synth::scene_seed(base, k),
            ..synth.clone()
        };
        let scene = awmvs_synth::generate(&cfg)
            .map_err(|e| DataError::Sample(format!("synthetic scene {k}: {e}")))?;
        Ok(scene_data(
            scene,
            format!("synthetic scene {k} (seed {})", cfg.seed),
        ))
    }))
}

/// The scenes of `cfg.data` and its validation split; synthetic configs get their effective
/// generator table written back into `cfg`.
pub fn train_source(
    cfg: &mut TrainConfig,
) -> Result<(Arc<dyn SceneSource>, ValSplit), PipelineError> {
    if let DataConfig::Synthetic(data) = &cfg.data {
        let synth = synth_config(data, cfg)?;
        let source = synthetic_source(data, synth.clone());
        let split = data.val;
        if let DataConfig::Synthetic(d) = &mut cfg.data {
            d.synth = synth_table(&synth)?;
        }
        return Ok((source, split));
    }
    Ok(TrainData::folder_source(&cfg.data)?)
}

/// Loads (or generates) every scene of `source`, in parallel; `on_loaded(total)` is called
/// once per scene loaded (from worker threads).
pub fn load_all(
    source: &Arc<dyn SceneSource>,
    on_loaded: &(dyn Fn(usize) + Sync),
) -> Result<(), PipelineError> {
    let n = source.len();
    (0..n)
        .into_par_iter()
        .map(|k| {
            let r = source.scene(k).map(|_| ());
            on_loaded(n);
            r
        })
        .collect::<Result<Vec<()>, DataError>>()
        .context("loading the training scenes")?;
    Ok(())
}

/// Which run `awmvs train` trains.
#[derive(Debug, Clone, PartialEq)]
pub enum TrainStart {
    /// A new run from `config` into `out` (default: `runs/<config file stem>`), from `init`'s
    /// weights when given (fine-tuning).
    New {
        config: PathBuf,
        out: Option<PathBuf>,
        init: Option<PathBuf>,
    },
    /// The run in `run`, from its newest checkpoint, with its own config unless `config`.
    Resume {
        run: PathBuf,
        config: Option<PathBuf>,
    },
}

/// A trainer ready to run, and what it trains on.
pub struct TrainSession {
    pub trainer: Trainer,
    pub run_dir: PathBuf,
    /// Training samples and the validation samples held out.
    pub samples: (usize, usize),
}

/// The config of `start` with `overrides`, its scenes loaded (`on_loaded` as in [`load_all`]),
/// and a new or resumed trainer in the run folder.
pub fn start_training(
    start: &TrainStart,
    overrides: &TrainOverrides,
    on_loaded: &(dyn Fn(usize) + Sync),
) -> Result<TrainSession, PipelineError> {
    let (mut cfg, run_dir) = match start {
        TrainStart::Resume { run, config } => {
            let cfg = match config {
                Some(p) => load_train_config(p)?,
                None => Trainer::saved_config(run)?,
            };
            (cfg, run.clone())
        }
        TrainStart::New { config, out, .. } => {
            let out = match out {
                Some(o) => o.clone(),
                None => {
                    let stem = config
                        .file_stem()
                        .map_or("train".into(), |s| s.to_string_lossy().into_owned());
                    PathBuf::from("runs").join(stem)
                }
            };
            (load_train_config(config)?, out)
        }
    };
    overrides.apply(&mut cfg)?;
    let (source, split) = train_source(&mut cfg)?;
    cfg.validate()?;
    load_all(&source, on_loaded)?;
    let data = TrainData::from_source(source, split, &cfg)?;
    let samples = (data.train.len(), data.val.len());
    let trainer = match start {
        TrainStart::Resume { .. } => Trainer::resume(cfg, &run_dir, data)
            .with_context(|| format!("resuming {}", run_dir.display()))?,
        TrainStart::New { init, .. } => Trainer::new(cfg, &run_dir, data, init.as_deref())
            .with_context(|| format!("starting a run in {}", run_dir.display()))?,
    };
    Ok(TrainSession {
        trainer,
        run_dir,
        samples,
    })
}
