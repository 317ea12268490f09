//! The benchmark's cases and the JSON both benches write (ours and
//! `benches/pytorch_net_bench.py`).

use crate::BenchError;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::path::Path;

/// What a case runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// One forward + backward of a training sample (tape over all D slices).
    Train,
    /// Streaming inference (one pass over the slices, online softmax).
    Infer,
}

impl Kind {
    /// The name in case keys and tables.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Train => "train",
            Kind::Infer => "infer",
        }
    }
}

impl fmt::Display for Kind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// One benchmark shape (batch size 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Case {
    pub kind: Kind,
    pub width: usize,
    pub height: usize,
    /// Number of depth hypotheses D.
    pub depths: usize,
    /// Number of views V (reference included).
    pub views: usize,
}

impl Case {
    /// The key shared with the PyTorch script's JSON: `train_160x128_d48_v3`.
    pub fn key(&self) -> String {
        format!(
            "{}_{}x{}_d{}_v{}",
            self.kind, self.width, self.height, self.depths, self.views
        )
    }

    /// Parses a key written by [`Case::key`].
    pub fn parse_key(key: &str) -> Result<Case, BenchError> {
        let bad = || BenchError::BadKey(key.to_string());
        let mut parts = key.split('_');
        let (Some(kind), Some(size), Some(d), Some(v), None) = (
            parts.next(),
            parts.next(),
            parts.next(),
            parts.next(),
            parts.next(),
        ) else {
            return Err(bad());
        };
        let kind = match kind {
            "train" => Kind::Train,
            "infer" => Kind::Infer,
            _ => return Err(bad()),
        };
        let (w, h) = size.split_once('x').ok_or_else(bad)?;
        let num = |s: Option<&str>| -> Result<usize, BenchError> {
            s.and_then(|s| s.parse().ok()).ok_or_else(bad)
        };
        Ok(Case {
            kind,
            width: num(Some(w))?,
            height: num(Some(h))?,
            depths: num(d.strip_prefix('d'))?,
            views: num(v.strip_prefix('v'))?,
        })
    }
}

/// The issue's cases, in the PyTorch script's order: training at 160x128 with D ∈ {48, 192} and
/// V ∈ {3, 7}; streaming inference at 640x512 and 1600x1200 with D ∈ {128, 512} and
/// `views_infer` views.
pub fn cases(views_infer: usize) -> Vec<Case> {
    let mut out = Vec::new();
    for depths in [48, 192] {
        for views in [3, 7] {
            out.push(Case {
                kind: Kind::Train,
                width: 160,
                height: 128,
                depths,
                views,
            });
        }
    }
    for (width, height) in [(640, 512), (1600, 1200)] {
        for depths in [128, 512] {
            out.push(Case {
                kind: Kind::Infer,
                width,
                height,
                depths,
                views: views_infer,
            });
        }
    }
    out
}

/// How a number was obtained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum How {
    /// Run at the real shape (median of `reps`).
    Run,
    /// Extrapolated from small probes (quick mode, or the real run would exceed a limit).
    Est,
}

/// How the training tape was kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Tape {
    /// Every activation kept for the backward pass.
    Plain,
    /// burn's balanced gradient checkpointing (memory-bound ops recomputed in the backward).
    Checkpointed,
}

/// The result of one case, as both benches write it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CaseResult {
    pub kind: Kind,
    pub width: usize,
    pub height: usize,
    pub d: usize,
    pub v: usize,
    /// Time per sample (train: forward + backward; infer: the whole streaming pass), ms.
    pub ms: f64,
    /// Peak resident set size of the process, MiB (`None` where the OS does not say).
    #[serde(default)]
    pub rss_mb: Option<f64>,
    /// Peak live heap, MiB (runs only: awmvs's counting allocator; absent for PyTorch).
    #[serde(default)]
    pub heap_mb: Option<f64>,
    pub how: How,
    /// Timed repetitions at the real shape (runs only).
    #[serde(default)]
    pub reps: Option<usize>,
    /// What was probed, or why the case was not run.
    #[serde(default)]
    pub note: String,
    /// The fitted time per depth slice at this shape, ms.
    #[serde(default)]
    pub per_slice_ms: Option<f64>,
    /// Training cases: how the tape was kept (absent in the PyTorch JSON: a plain tape).
    #[serde(default)]
    pub tape: Option<Tape>,
}

/// A whole bench run: what `--json` writes and `--baseline` reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Report {
    /// `awmvs` or `pytorch`.
    pub tool: String,
    /// The tool's version (awmvs's crate version, torch.__version__).
    #[serde(default)]
    pub version: String,
    /// `quick` or `full`.
    pub mode: String,
    /// `cpu`, `wgpu`, `cuda`.
    #[serde(default)]
    pub device: String,
    /// Compute threads.
    #[serde(default)]
    pub threads: usize,
    /// One-minute load average at the start and the end.
    #[serde(default)]
    pub load_avg_start: Option<f64>,
    #[serde(default)]
    pub load_avg_end: Option<f64>,
    /// Results by case key ([`Case::key`]).
    pub cases: BTreeMap<String, CaseResult>,
}

impl Report {
    /// Reads a report written by either bench.
    pub fn read(path: &Path) -> Result<Report, BenchError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| BenchError::file("reading the baseline", path, e))?;
        let report: Report = serde_json::from_str(&text).map_err(|source| BenchError::Parse {
            context: format!("{} is not a bench JSON (see --help)", path.display()),
            source,
        })?;
        for key in report.cases.keys() {
            Case::parse_key(key).map_err(|e| e.context(format!("in {}", path.display())))?;
        }
        Ok(report)
    }

    /// Writes it as pretty JSON.
    pub fn write(&self, path: &Path) -> Result<(), BenchError> {
        let text = serde_json::to_string_pretty(self)?;
        std::fs::write(path, text + "\n").map_err(|e| BenchError::file("writing", path, e))
    }
}

/// Checks that a report has a result for every case (what the tests and `--baseline` rely on).
pub fn check_complete(report: &Report, cases: &[Case]) -> Result<(), BenchError> {
    let missing: Vec<String> = cases
        .iter()
        .map(Case::key)
        .filter(|k| !report.cases.contains_key(k))
        .collect();
    if !missing.is_empty() {
        return Err(BenchError::Incomplete(missing.join(", ")));
    }
    Ok(())
}

/// Results and reports for the tests.
#[cfg(test)]
pub(crate) mod fixtures {
    use super::*;

    pub(crate) fn result(case: &Case, ms: f64, how: How) -> CaseResult {
        CaseResult {
            kind: case.kind,
            width: case.width,
            height: case.height,
            d: case.depths,
            v: case.views,
            ms,
            rss_mb: Some(100.0),
            heap_mb: None,
            how,
            reps: (how == How::Run).then_some(3),
            note: "n".into(),
            per_slice_ms: None,
            tape: (case.kind == Kind::Train).then_some(Tape::Plain),
        }
    }

    pub(crate) fn report(tool: &str, cases: &[Case], ms: f64, how: How) -> Report {
        Report {
            tool: tool.into(),
            version: "0".into(),
            mode: "quick".into(),
            device: "cpu".into(),
            threads: 2,
            load_avg_start: None,
            load_avg_end: None,
            cases: cases
                .iter()
                .map(|c| (c.key(), result(c, ms, how)))
                .collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::fixtures::report;
    use super::*;

    #[test]
    fn keys_round_trip_and_bad_keys_are_rejected() {
        let all = cases(3);
        assert_eq!(all.len(), 8);
        assert_eq!(all[0].key(), "train_160x128_d48_v3");
        assert_eq!(all[7].key(), "infer_1600x1200_d512_v3");
        for c in &all {
            assert_eq!(Case::parse_key(&c.key()).unwrap(), *c);
        }
        for bad in [
            "",
            "train",
            "fit_160x128_d48_v3",
            "train_160_d48_v3",
            "train_160x128_48_v3",
            "train_160x128_d48_v3_x",
            "train_160x128_dx_v3",
        ] {
            assert!(Case::parse_key(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn json_round_trips_and_reads_the_pytorch_shape() {
        let all = cases(3);
        let ours = report("awmvs", &all, 1.0, How::Est);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("r.json");
        ours.write(&p).unwrap();
        assert_eq!(Report::read(&p).unwrap(), ours);
        check_complete(&ours, &all).unwrap();

        // What benches/pytorch_net_bench.py --json writes: no tape, skipped cases as estimates.
        let py = r#"{"tool": "pytorch", "version": "2.15.0", "mode": "full", "threads": 2,
            "load_avg_start": 0.4, "load_avg_end": 0.9, "extra": 1,
            "cases": {"infer_1600x1200_d512_v3": {"kind": "infer", "width": 1600,
            "height": 1200, "d": 512, "v": 3, "ms": 9.0e5, "rss_mb": 3000.5, "how": "est",
            "reps": null, "note": "skipped: est 900 s > 600 s", "per_slice_ms": 1750.0}}}"#;
        std::fs::write(&p, py).unwrap();
        let r = Report::read(&p).unwrap();
        let c = &r.cases["infer_1600x1200_d512_v3"];
        assert_eq!((c.how, c.tape, c.rss_mb), (How::Est, None, Some(3000.5)));
        assert!(check_complete(&r, &all).is_err());

        std::fs::write(
            &p,
            r#"{"tool": "x", "mode": "quick", "cases": {"bad": {}}}"#,
        )
        .unwrap();
        assert!(Report::read(&p).is_err());
    }
}
