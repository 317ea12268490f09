//! DRENet features kept across the reference views of one scene.
//!
//! Predicting a scene runs the network once per reference view, and every view is a source of
//! several references: without a cache, `awmvs predict` computes each view's features once per
//! reference that uses it (7 times per view in the demo). A view's features depend only on its
//! prepared image (resized, cropped, standardised), so the cache keys them by a hash of that
//! image's values and shape, and hands back exactly the tensor DRENet computed: results are
//! bit-identical with and without it. Least recently used entries go first once the features
//! held exceed the byte budget.

use burn::tensor::Tensor;
use std::collections::VecDeque;
use std::hash::{Hash, Hasher};

/// The default budget of a [`FeatureCache`], MiB (a 160x128 view's features take 2.5 MiB, a
/// 1600x1200 view's 234 MiB).
pub const DEFAULT_FEATURE_CACHE_MB: usize = 1024;

/// Features by prepared image, least recently used first out.
#[derive(Debug)]
pub struct FeatureCache {
    max_bytes: usize,
    bytes: usize,
    /// `(key, features, bytes)`, most recently used last.
    entries: VecDeque<(u64, Tensor<4>, usize)>,
    hits: usize,
    misses: usize,
}

impl FeatureCache {
    /// A cache holding at most `max_mb` MiB of features (0: keeps nothing).
    pub fn new(max_mb: usize) -> Self {
        Self {
            max_bytes: max_mb.saturating_mul(1 << 20),
            bytes: 0,
            entries: VecDeque::new(),
            hits: 0,
            misses: 0,
        }
    }

    /// The key of a prepared image: a hash of its shape and values.
    ///
    /// # Shapes
    /// `image [B, 3, H, W]`
    pub fn key(image: &Tensor<4>) -> u64 {
        let data = image.clone().into_data();
        let mut h = std::collections::hash_map::DefaultHasher::new();
        image.dims().hash(&mut h);
        data.as_bytes().hash(&mut h);
        h.finish()
    }

    /// The features of `image`: from the cache, or `compute(image)` (then kept).
    ///
    /// # Shapes
    /// `image [B, 3, H, W]` → `[B, C, H, W]`
    pub fn get_or_compute(
        &mut self,
        image: Tensor<4>,
        compute: impl FnOnce(Tensor<4>) -> Tensor<4>,
    ) -> Tensor<4> {
        let key = Self::key(&image);
        if let Some(entry) = self
            .entries
            .iter()
            .position(|(k, _, _)| *k == key)
            .and_then(|pos| self.entries.remove(pos))
        {
            self.hits += 1;
            let features = entry.1.clone();
            self.entries.push_back(entry);
            return features;
        }
        self.misses += 1;
        let features = compute(image);
        let bytes = features.dims().iter().product::<usize>() * std::mem::size_of::<f32>();
        if bytes <= self.max_bytes {
            while self.bytes + bytes > self.max_bytes {
                let Some((_, _, b)) = self.entries.pop_front() else {
                    break;
                };
                self.bytes -= b;
            }
            self.bytes += bytes;
            self.entries.push_back((key, features.clone(), bytes));
        }
        features
    }

    /// `(hits, misses)` so far.
    pub fn stats(&self) -> (usize, usize) {
        (self.hits, self.misses)
    }

    /// Bytes of features held.
    pub fn bytes(&self) -> usize {
        self.bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    fn image(v: f32) -> Tensor<4> {
        Tensor::from_data(
            TensorData::new(vec![v; 2 * 3 * 4], [1, 3, 2, 4]),
            &Device::flex(),
        )
    }

    #[test]
    fn hits_return_the_computed_tensor_and_the_budget_evicts_the_oldest() {
        // Each entry: 1·8·2·4 f32 = 256 bytes; a 1 MiB budget holds them all.
        let feat = |x: Tensor<4>| x.repeat_dim(1, 3).narrow(1, 0, 8);
        let mut c = FeatureCache::new(1);
        let a = c.get_or_compute(image(1.0), feat);
        let b = c.get_or_compute(image(2.0), feat);
        let mut calls = 0;
        let a2 = c.get_or_compute(image(1.0), |x| {
            calls += 1;
            feat(x)
        });
        assert_eq!(calls, 0, "a hit must not compute");
        assert_eq!(a.into_data(), a2.into_data());
        assert_eq!(c.stats(), (1, 2));
        assert_eq!(c.bytes(), 2 * 256);
        drop(b);
        // A zero budget keeps nothing and still computes.
        let mut none = FeatureCache::new(0);
        none.get_or_compute(image(1.0), feat);
        none.get_or_compute(image(1.0), feat);
        assert_eq!(none.stats(), (0, 2));
        assert_eq!(none.bytes(), 0);
    }

    #[test]
    fn the_least_recently_used_entry_goes_first() {
        // 1 MiB budget, entries of 512 KiB: two fit.
        let big = |v: f32| {
            Tensor::<4>::from_data(
                TensorData::new(vec![v; 128 * 1024], [1, 1, 256, 512]),
                &Device::flex(),
            )
        };
        let id = |x: Tensor<4>| x;
        let mut c = FeatureCache::new(1);
        c.get_or_compute(big(1.0), id);
        c.get_or_compute(big(2.0), id);
        c.get_or_compute(big(1.0), id); // 1 is now the most recent
        c.get_or_compute(big(3.0), id); // evicts 2
        assert_eq!(c.stats(), (1, 3));
        c.get_or_compute(big(1.0), id);
        assert_eq!(c.stats(), (2, 3), "1 stayed");
        c.get_or_compute(big(2.0), id);
        assert_eq!(c.stats(), (2, 4), "2 was evicted");
    }
}
