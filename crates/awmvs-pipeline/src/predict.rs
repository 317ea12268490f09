//! [`predict_scene`]: a depth and confidence map per view of a scene, written into a prediction
//! folder (`OUT/depth/`, `OUT/confidence/`, `OUT/cams/`, `OUT/images/`, `OUT/previews/`,
//! `OUT/pair.txt`, `OUT/predict.toml`), resuming an earlier run into the same folder.

use crate::{PipelineConfig, PipelineError, load_net};
use awmvs_io::{PredictionFolder, Scene};
use awmvs_net::DeviceKind;
use awmvs_net::FeatureCache;
use awmvs_net::feature_cache::DEFAULT_FEATURE_CACHE_MB;
use awmvs_net::predict::{
    DepthMethod, expected_prediction_cam, plane_sweep_view, predict_view_with,
    prediction_is_complete, view_sources, write_pairs, write_prediction,
};
use std::collections::HashMap;
use std::path::Path;

/// How to run [`predict_scene`] (nothing here changes the numbers, so none of it is saved in
/// `predict.toml`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PredictRun {
    /// Compute device of the network.
    pub device: DeviceKind,
    /// Only these view ids; `None`: all.
    pub only: Option<Vec<usize>>,
    /// Write the soft-argmin expectation as the depth map (what a network trained with the L1
    /// loss is trained to get right).
    pub expectation: bool,
    /// Predict every view again instead of resuming (see [`predict_scene`]).
    pub overwrite: bool,
    /// Memory for DRENet features kept across reference views, MiB (0: none): each view's
    /// features are computed once per scene instead of once per reference that uses it.
    pub feature_cache_mb: usize,
}

impl Default for PredictRun {
    fn default() -> Self {
        Self {
            device: DeviceKind::default(),
            only: None,
            expectation: false,
            overwrite: false,
            feature_cache_mb: DEFAULT_FEATURE_CACHE_MB,
        }
    }
}

/// What [`predict_scene`] reports as it goes (for progress bars and logs).
#[derive(Debug, Clone, PartialEq)]
pub enum PredictEvent {
    /// The views to predict are known: `todo` of them, each `steps_per_view` steps (depth
    /// slices for the network, 1 for the plane sweep); `kept` were complete already.
    Planned {
        todo: usize,
        kept: usize,
        steps_per_view: usize,
    },
    /// View `id`, the `n`-th (from 0) of `todo`, starts.
    ViewStarted { id: usize, n: usize },
    /// `done` steps of the current view are finished.
    Step { done: usize },
    /// View `id` is written, after `seconds`.
    ViewDone { id: usize, seconds: f64 },
    /// View `id` could not be predicted (no sources, bad range): it is skipped.
    ViewSkipped { id: usize, why: String },
}

/// Makes `out` ready for a run with the config text `config`; returns whether earlier views
/// may be kept. Removes the temp files a killed run left. When `out/predict.toml` is another
/// config's (or `overwrite`), the depth maps it holds are deleted first, so no view of another
/// config can pass for this one's; then this run's `predict.toml` is written, before any view.
fn prepare_out(
    out: &PredictionFolder,
    config: &str,
    overwrite: bool,
) -> Result<bool, PipelineError> {
    let stale = out.remove_stale_temps()?;
    if stale > 0 {
        tracing::info!(
            "removed {stale} partial files an interrupted run left in {}",
            out.root().display()
        );
    }
    let toml_path = out.predict_config();
    let previous = std::fs::read_to_string(&toml_path).ok();
    let resume = !overwrite && previous.as_deref() == Some(config);
    if !resume && previous.is_some() {
        let depth_dir = out.root().join("depth");
        let mut removed = 0;
        if depth_dir.is_dir() {
            for (_, path) in awmvs_io::numbered_files(&depth_dir, ".pfm")? {
                std::fs::remove_file(&path).map_err(|e| awmvs_io::IoError::io(&path, e))?;
                removed += 1;
            }
        }
        tracing::info!(
            "{}: {}; predicting every view again ({removed} earlier depth maps removed)",
            toml_path.display(),
            if overwrite {
                "--overwrite"
            } else {
                "another config than this run's"
            }
        );
    }
    awmvs_io::write_atomic(&toml_path, |w| w.write_all(config.as_bytes()))?;
    Ok(resume)
}

/// Predicts the views of `scene` with `cfg` (the network, or the plane sweep) and writes
/// everything under `out`; returns the number of views predicted (this run's and the kept).
///
/// Views that cannot be predicted (no sources, bad range) are skipped with an event; it is an
/// error only when none could be. A rerun into the same `out` resumes: when `predict.toml`
/// there equals this run's config, views whose files are complete and whose camera and depth
/// range are unchanged are kept (each view's depth map is written last), partial files of an
/// interrupted run are removed, and the rest is predicted, so the result is the same as one
/// uninterrupted run. Another config (or `run.overwrite`) predicts every view again.
pub fn predict_scene(
    scene: &Scene,
    cfg: &PipelineConfig,
    out: &Path,
    run: &PredictRun,
    on_event: &mut dyn FnMut(PredictEvent),
) -> Result<usize, PipelineError> {
    let root = || scene.files.root.clone();
    let config = cfg.to_toml()?;
    let folder = PredictionFolder::new(out);
    let resume = prepare_out(&folder, &config, run.overwrite)?;
    let device = awmvs_net::device(run.device)?;
    let net = match cfg.predict.method {
        DepthMethod::Network => Some(load_net(&cfg.net, &cfg.weights(), &device)?),
        DepthMethod::PlaneSweep => None,
    };
    let chosen: Vec<usize> = (0..scene.files.views.len())
        .filter(|&i| {
            let id = scene.files.views[i].id;
            run.only.as_ref().is_none_or(|ids| ids.contains(&id))
        })
        .collect();
    if chosen.is_empty() {
        return Err(PipelineError::Scene {
            scene: root(),
            message: "no views selected".into(),
        });
    }
    let mut done = Vec::new();
    let mut todo = Vec::new();
    for &i in &chosen {
        let id = scene.files.views[i].id;
        let current = resume
            && expected_prediction_cam(scene, i, &cfg.predict)
                .is_ok_and(|cam| prediction_is_complete(&folder, id, &cam));
        if current {
            done.push((id, view_sources(scene, i, &cfg.predict)?));
        } else {
            todo.push(i);
        }
    }
    if !done.is_empty() {
        tracing::info!(
            "{} of {} views are already predicted in {} with this config: skipped (--overwrite redoes them)",
            done.len(),
            chosen.len(),
            out.display()
        );
    }
    let steps_per_view = match cfg.predict.method {
        DepthMethod::Network => cfg.predict.depth_num,
        DepthMethod::PlaneSweep => 1,
    };
    on_event(PredictEvent::Planned {
        todo: todo.len(),
        kept: done.len(),
        steps_per_view,
    });
    let mut skipped = Vec::new();
    let mut cache = FeatureCache::new(run.feature_cache_mb);
    for (n, &i) in todo.iter().enumerate() {
        let id = scene.files.views[i].id;
        on_event(PredictEvent::ViewStarted { id, n });
        let clock = std::time::Instant::now();
        let predicted = match &net {
            Some(net) => predict_view_with(
                net,
                scene,
                i,
                &cfg.predict,
                &device,
                Some(&mut cache),
                |k, _| on_event(PredictEvent::Step { done: k }),
            ),
            None => plane_sweep_view(scene, i, &cfg.predict),
        };
        match predicted {
            Ok(mut p) => {
                if run.expectation {
                    p.depth = p.expectation.clone();
                }
                write_prediction(&folder, &p)?;
                on_event(PredictEvent::ViewDone {
                    id,
                    seconds: clock.elapsed().as_secs_f64(),
                });
                done.push((id, p.sources.clone()));
            }
            Err(e) => {
                on_event(PredictEvent::ViewSkipped {
                    id,
                    why: e.to_string(),
                });
                skipped.push(id);
            }
        }
    }
    // The network's large blocks, kept by the allocator for the next slice and view, go back
    // to the system before fusion or the next scene.
    drop(cache);
    awmvs_core::alloc::release_cached_blocks();
    if done.is_empty() {
        return Err(PipelineError::Scene {
            scene: root(),
            message: format!(
                "no view could be predicted ({} skipped; see the warnings above)",
                skipped.len()
            ),
        });
    }
    write_folder_pairs(scene, &folder, &done)?;
    tracing::info!(
        "predicted {} views ({} skipped) into {}",
        done.len(),
        skipped.len(),
        out.display()
    );
    Ok(done.len())
}

/// Writes `out/pair.txt`. Fusion checks each view against all its pair.txt sources (D²HC uses
/// 10), not only the few the network saw: it keeps the scene's list, restricted to views that
/// have a depth map in `out` (this run's, or an earlier run's into the same folder, e.g. with
/// `only`). It lists every view id 0..N; views without a depth map get no sources.
fn write_folder_pairs(
    scene: &Scene,
    out: &PredictionFolder,
    done: &[(usize, Vec<(usize, f64)>)],
) -> Result<(), PipelineError> {
    let have = |id: usize| out.depth(id).is_file();
    let used: HashMap<usize, &Vec<(usize, f64)>> =
        done.iter().map(|(id, sources)| (*id, sources)).collect();
    let total = scene
        .files
        .views
        .iter()
        .map(|v| v.id + 1)
        .chain(scene.pairs.entries.iter().map(|e| e.ref_id + 1))
        .max()
        .unwrap_or(0);
    let pairs: Vec<(usize, Vec<(usize, f64)>)> = (0..total)
        .map(|id| {
            let all = match (scene.pairs.get(id), used.get(&id)) {
                (Some(e), _) => e.sources.clone(),
                (None, Some(u)) => (*u).clone(),
                (None, None) => Vec::new(),
            };
            let sources = if have(id) {
                all.into_iter().filter(|(s, _)| have(*s)).collect()
            } else {
                Vec::new()
            };
            (id, sources)
        })
        .collect();
    write_pairs(out, &pairs)?;
    Ok(())
}
