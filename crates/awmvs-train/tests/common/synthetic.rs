//! Synthetic training scenes for the training tests (awmvs-synth is a dev-dependency only).
#![allow(dead_code)]

use awmvs_synth::{SynthConfig, generate, scene_seed};
use awmvs_train::data::{CachedSource, DataError, SceneData, SceneSource};
use std::sync::Arc;

/// `n` scenes of `views` views at `width`x`height`, scene `k` from `scene_seed(seed, k)`.
pub fn synthetic_source(
    n: usize,
    views: usize,
    width: usize,
    height: usize,
    seed: u64,
) -> Arc<dyn SceneSource> {
    Arc::new(CachedSource::new(n, move |k| {
        let cfg = SynthConfig {
            seed: scene_seed(seed, k),
            num_views: views,
            width,
            height,
            ..SynthConfig::default()
        };
        let s = generate(&cfg).map_err(|e| DataError::Sample(e.to_string()))?;
        Ok(SceneData::with_gt(
            format!("synthetic #{k}"),
            &s.cameras,
            s.images,
            s.depths,
            &s.depth_ranges,
            &s.pairs,
        ))
    }))
}
