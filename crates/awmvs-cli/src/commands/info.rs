//! `awmvs info`: validate a scene folder and summarise it.

use anyhow::{Result, bail};
use awmvs_io::{CamFormat, LayoutKind, SceneSummary};
use std::path::{Path, PathBuf};

/// Which layout to read and how to read cameras; shared by every command that opens a scene.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct LayoutArgs {
    /// Scene layout; detected from the folder's contents when not given.
    #[arg(long, value_enum)]
    pub layout: Option<LayoutName>,
    /// DTU training layout: the scan number (default: the first scan found).
    #[arg(long)]
    pub scan: Option<u32>,
    /// DTU training layout: the lighting index 0–6.
    #[arg(long, default_value_t = 3)]
    pub light: u8,
    /// How to read the depth line of cam.txt (line 12; "line 11" counting from 0): `mvsnet` (DEPTH_MIN DEPTH_INTERVAL [DEPTH_NUM DEPTH_MAX])
    /// or `min-max` (PatchmatchNet's DEPTH_MIN DEPTH_MAX). Never guessed: the numbers alone
    /// cannot tell the two apart.
    #[arg(long, value_enum, default_value_t = CamFormatName::Mvsnet)]
    pub cam_format: CamFormatName,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LayoutName {
    /// images/, cams/, pair.txt, optional depths/ (MVSNet test sets, Tanks and Temples, awmvs synth).
    Mvsnet,
    /// Cameras/, Depths/, Rectified/ (MVSNet-preprocessed DTU training set).
    Dtu,
    /// blended_images/, cams/, rendered_depth_maps/.
    Blendedmvs,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, clap::ValueEnum)]
pub enum CamFormatName {
    #[default]
    Mvsnet,
    MinMax,
}

impl LayoutArgs {
    /// The layout to ask for, `None` to auto-detect.
    fn kind(&self, root: &Path) -> Result<Option<LayoutKind>> {
        Ok(match self.layout {
            None => None,
            Some(LayoutName::Mvsnet) => Some(LayoutKind::Mvsnet),
            Some(LayoutName::Blendedmvs) => Some(LayoutKind::BlendedMvs),
            Some(LayoutName::Dtu) => {
                let scan = match self.scan {
                    Some(s) => s,
                    None => first_dtu_scan(root)?,
                };
                Some(LayoutKind::DtuTraining {
                    scan,
                    light: self.light,
                })
            }
        })
    }

    fn cam_format(&self) -> CamFormat {
        match self.cam_format {
            CamFormatName::Mvsnet => CamFormat::Mvsnet,
            CamFormatName::MinMax => CamFormat::PatchmatchMinMax,
        }
    }
}

fn first_dtu_scan(root: &Path) -> Result<u32> {
    let dir = root.join("Rectified");
    let mut scans: Vec<u32> = std::fs::read_dir(&dir)
        .map_err(|e| anyhow::anyhow!("{}: {e}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            name.strip_prefix("scan")?
                .strip_suffix("_train")?
                .parse()
                .ok()
        })
        .collect();
    scans.sort_unstable();
    match scans.first() {
        Some(&s) => Ok(s),
        None => bail!(
            "{}: no scan*_train folder; expected the DTU training layout",
            dir.display()
        ),
    }
}

/// Validate a scene folder and print a summary; non-zero exit naming every problem.
///
/// Validate a scene folder: every referenced file exists and parses, image sizes agree, GT depth
/// sizes match, depth ranges are positive and ordered, pair.txt names existing views.
/// Prints a summary; exits non-zero listing every problem.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The scene folder.
    pub dir: PathBuf,
    #[command(flatten)]
    pub layout: LayoutArgs,
    /// Also print one line per view (its depth range).
    #[arg(long)]
    pub per_view: bool,
    /// Write the summary as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

/// Locates a scene and reads its cameras and pair list (no validation beyond parsing).
pub fn load(dir: &Path, layout: &LayoutArgs) -> Result<awmvs_io::Scene> {
    let kind = layout.kind(dir)?;
    let files = awmvs_io::locate(dir, kind)?;
    Ok(awmvs_io::load_scene(&files, layout.cam_format())?)
}

/// Locates, loads and validates a scene; one error listing every problem.
pub fn inspect(dir: &Path, layout: &LayoutArgs) -> Result<SceneSummary> {
    let scene = load(dir, layout)?;
    Ok(awmvs_pipeline::validate_scene(dir, &scene)?)
}

fn summary_json(s: &SceneSummary) -> serde_json::Value {
    serde_json::json!({
        "root": s.root.display().to_string(),
        "layout": s.kind.to_string(),
        "num_views": s.num_views,
        "image_size": [s.image_size.0, s.image_size.1],
        "image_sizes": s.image_sizes.iter()
            .map(|((w, h), n)| serde_json::json!({"width": w, "height": h, "views": n}))
            .collect::<Vec<_>>(),
        "cam_image_size": [s.cam_image_size.0, s.cam_image_size.1],
        "num_gt_depths": s.num_gt_depths,
        "sources": {"min": s.sources_min, "mean": s.sources_mean, "max": s.sources_max},
        "depth_ranges": s.depth_ranges.iter()
            .map(|(id, lo, hi)| serde_json::json!({"view": id, "min": lo, "max": hi}))
            .collect::<Vec<_>>(),
        "notes": s.notes,
    })
}

pub fn run(args: Args) -> Result<()> {
    let summary = inspect(&args.dir, &args.layout)?;
    println!("{summary}");
    if args.per_view {
        println!("  view  depth min      depth max");
        for (id, lo, hi) in &summary.depth_ranges {
            println!("  {id:>4}  {lo:<13.6} {hi:<13.6}");
        }
    }
    if let Some(path) = &args.json {
        let text = serde_json::to_string_pretty(&summary_json(&summary))?;
        awmvs_io::write_atomic(path, |w| w.write_all(text.as_bytes()))?;
    }
    Ok(())
}
