//! The probes of `bench net`: each (kind, V, tape) timed at two small D and one or two small
//! sizes, fitted as `a + b·D` and extrapolated in the pixel count, as
//! `benches/pytorch_net_bench.py` does.

use crate::BenchError;
use crate::case::{CaseOutput, DepthRun};
use crate::report::{Case, Kind};

/// Where and at which D a (kind, V) is probed.
#[derive(Debug, Clone)]
pub(crate) struct ProbePlan {
    /// `(H, W)` probe sizes.
    pub(crate) sizes: Vec<(usize, usize)>,
    pub(crate) k1: usize,
    pub(crate) k2: usize,
}

pub(crate) fn probe_plan(kind: Kind, tiny: bool) -> ProbePlan {
    match (kind, tiny) {
        (Kind::Train, false) => ProbePlan {
            sizes: vec![(128, 160)],
            k1: 2,
            k2: 6,
        },
        (Kind::Infer, false) => ProbePlan {
            sizes: vec![(128, 160), (256, 320)],
            k1: 2,
            k2: 12,
        },
        (Kind::Train, true) => ProbePlan {
            sizes: vec![(32, 32)],
            k1: 2,
            k2: 3,
        },
        (Kind::Infer, true) => ProbePlan {
            sizes: vec![(32, 32), (64, 64)],
            k1: 2,
            k2: 3,
        },
    }
}

/// Time and RSS at one probe size: `t = t0 + t_per·D`, `rss = base + m0 + m_per·D`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Fit {
    pixels: f64,
    t0: f64,
    t_per: f64,
    m0: Option<f64>,
    m_per: Option<f64>,
}

/// The fitted model of one (kind, V, tape), as benches/pytorch_net_bench.py's `Probe`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Probe {
    kind: Kind,
    k1: usize,
    k2: usize,
    base_mb: Option<f64>,
    fits: Vec<Fit>,
    /// `160x128 and 320x256`.
    at: String,
}

/// An estimate at a real shape.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Estimate {
    pub(crate) time_s: f64,
    pub(crate) per_slice_s: f64,
    pub(crate) rss_mb: Option<f64>,
}

/// The median (the mean of the middle two for an even count, as Python's statistics.median).
pub(crate) fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    match n {
        0 => f64::NAN,
        _ if n % 2 == 1 => v[n / 2],
        _ => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

fn min_time(run: &DepthRun) -> f64 {
    run.times.iter().copied().fold(f64::INFINITY, f64::min)
}

impl Probe {
    /// Fits `(k1 run, k2 run)` at each size: the faster repetition (the least disturbed by
    /// load); training memory grows with D, streaming memory does not (the larger peak is kept).
    pub(crate) fn fit(
        kind: Kind,
        plan: &ProbePlan,
        outputs: &[(CaseOutput, CaseOutput)],
    ) -> Result<Probe, BenchError> {
        let (k1, k2) = (plan.k1, plan.k2);
        let dk = (k2 - k1) as f64;
        let mut fits = Vec::new();
        let mut base_mb: Option<f64> = None;
        for (&(h, w), (a, b)) in plan.sizes.iter().zip(outputs) {
            let (Some(r1), Some(r2)) = (a.runs.first(), b.runs.first()) else {
                return Err(BenchError::Failed("a probe returned no runs".into()));
            };
            let (t1, t2) = (min_time(r1), min_time(r2));
            let t_per = ((t2 - t1) / dk).max(0.0);
            let base = match (a.base_mb, b.base_mb) {
                (Some(x), Some(y)) => Some(x.min(y)),
                _ => None,
            };
            base_mb = base;
            let (m0, m_per) = match (base, r1.rss_mb, r2.rss_mb) {
                (Some(base), Some(m1), Some(m2)) => {
                    if kind == Kind::Train {
                        let per = ((m2 - m1) / dk).max(0.0);
                        (Some((m1 - base - per * k1 as f64).max(0.0)), Some(per))
                    } else {
                        (Some((m2 - base).max(0.0)), Some(0.0))
                    }
                }
                _ => (None, None),
            };
            fits.push(Fit {
                pixels: (h * w) as f64,
                t0: (t1 - t_per * k1 as f64).max(0.0),
                t_per,
                m0,
                m_per,
            });
        }
        if fits.is_empty() {
            return Err(BenchError::Failed("no probe sizes".into()));
        }
        let at = plan
            .sizes
            .iter()
            .map(|(h, w)| format!("{w}x{h}"))
            .collect::<Vec<_>>()
            .join(" and ");
        Ok(Probe {
            kind,
            k1,
            k2,
            base_mb,
            fits,
            at,
        })
    }

    /// One coefficient at `pixels`: proportional to the pixel count with one probe size,
    /// linear through the first and last sizes otherwise (never negative).
    fn at_pixels(&self, pixels: f64, get: impl Fn(&Fit) -> Option<f64>) -> Option<f64> {
        let first = self.fits.first()?;
        let last = self.fits.last()?;
        if self.fits.len() == 1 {
            return Some(get(first)? * pixels / first.pixels);
        }
        let (a, b) = (get(first)?, get(last)?);
        Some((b + (b - a) * (pixels - last.pixels) / (last.pixels - first.pixels)).max(0.0))
    }

    pub(crate) fn estimate(&self, case: &Case) -> Estimate {
        let p = (case.width * case.height) as f64;
        let d = case.depths as f64;
        let t0 = self.at_pixels(p, |f| Some(f.t0)).unwrap_or(0.0);
        let per = self.at_pixels(p, |f| Some(f.t_per)).unwrap_or(0.0);
        let rss = match (
            self.base_mb,
            self.at_pixels(p, |f| f.m0),
            self.at_pixels(p, |f| f.m_per),
        ) {
            (Some(base), Some(m0), Some(mp)) => Some(base + m0 + mp * d),
            _ => None,
        };
        Estimate {
            time_s: t0 + per * d,
            per_slice_s: per,
            rss_mb: rss,
        }
    }

    pub(crate) fn describe(&self) -> String {
        format!("est from D={},{} at {}", self.k1, self.k2, self.at)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn out(base: f64, d: usize, t: f64, rss: f64) -> CaseOutput {
        CaseOutput {
            base_mb: Some(base),
            runs: vec![DepthRun {
                d,
                times: vec![t * 1.5, t],
                rss_mb: Some(rss),
                heap_mb: None,
            }],
            threads: 2,
            checkpointing: false,
        }
    }

    fn case(kind: Kind, width: usize, height: usize, depths: usize) -> Case {
        Case {
            kind,
            width,
            height,
            depths,
            views: 3,
        }
    }

    #[test]
    fn training_fit_is_linear_in_d_and_exact_on_linear_data() {
        // t = 0.1 + 0.05·D, rss = 100 + 20 + 30·D.
        let plan = probe_plan(Kind::Train, false);
        let p = Probe::fit(
            Kind::Train,
            &plan,
            &[(out(100.0, 2, 0.2, 180.0), out(101.0, 6, 0.4, 300.0))],
        )
        .unwrap();
        let e = p.estimate(&case(Kind::Train, 160, 128, 48));
        assert!((e.time_s - (0.1 + 0.05 * 48.0)).abs() < 1e-9, "{e:?}");
        assert!((e.per_slice_s - 0.05).abs() < 1e-12);
        assert!(
            (e.rss_mb.unwrap() - (120.0 + 30.0 * 48.0)).abs() < 1e-9,
            "{e:?}"
        );
        assert_eq!(p.describe(), "est from D=2,6 at 160x128");
        // One probe size: proportional to the pixel count.
        let e4 = p.estimate(&case(Kind::Train, 320, 256, 48));
        assert!((e4.time_s - 4.0 * e.time_s).abs() < 1e-9);
    }

    #[test]
    fn inference_fit_extrapolates_in_pixels_and_keeps_memory_flat_in_d() {
        let plan = probe_plan(Kind::Infer, false);
        let p0 = (128 * 160) as f64;
        // t = P·(1e-6 + 1e-7·D) (zero intercept), rss = 50 + P·1e-3.
        let at = |scale: f64| {
            let p = p0 * scale;
            (
                out(50.0, 2, p * (1e-6 + 2e-7), 50.0 + p * 1e-3),
                out(50.0, 12, p * (1e-6 + 12e-7), 50.0 + p * 1e-3),
            )
        };
        let p = Probe::fit(Kind::Infer, &plan, &[at(1.0), at(4.0)]).unwrap();
        let big = case(Kind::Infer, 1600, 1200, 512);
        let e = p.estimate(&big);
        let px = 1600.0 * 1200.0;
        assert!((e.time_s - px * (1e-6 + 512e-7)).abs() < 1e-6, "{e:?}");
        assert!(
            (e.rss_mb.unwrap() - (50.0 + px * 1e-3)).abs() < 1e-6,
            "{e:?}"
        );
        let e128 = p.estimate(&case(Kind::Infer, 1600, 1200, 128));
        assert_eq!(e.rss_mb, e128.rss_mb);
        assert_eq!(p.describe(), "est from D=2,12 at 160x128 and 320x256");
    }

    #[test]
    fn median_matches_python() {
        assert_eq!(median(&[3.0]), 3.0);
        assert_eq!(median(&[4.0, 2.0]), 3.0);
        assert_eq!(median(&[5.0, 1.0, 2.0]), 2.0);
        assert!(median(&[]).is_nan());
    }

    #[test]
    fn noisy_probes_never_give_negative_estimates() {
        let plan = probe_plan(Kind::Train, true);
        // The larger D ran faster and used less memory (noise).
        let p = Probe::fit(
            Kind::Train,
            &plan,
            &[(out(100.0, 2, 0.5, 200.0), out(100.0, 3, 0.4, 150.0))],
        )
        .unwrap();
        let e = p.estimate(&case(Kind::Train, 160, 128, 192));
        assert!(e.time_s >= 0.0 && e.per_slice_s == 0.0);
        assert!(e.rss_mb.unwrap() >= 100.0);
    }
}
