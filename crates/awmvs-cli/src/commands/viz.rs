//! `awmvs viz`: a rerun recording (`.rrd`) of a result folder, to look at in the rerun viewer.
//!
//! Built only with the `viz` cargo feature: rerun's dependency tree (arrow, gRPC, protobuf)
//! takes longer to compile than the rest of awmvs, and CI does not need it.
//!
//! Everything is logged as static data (one moment, no timeline): a result folder is one
//! state, and the viewer shows every camera at once. Per view `<id>` of a folder:
//! `<prefix>/cams/<id>` holds the camera pose (`Transform3D`, world from camera) and intrinsics
//! (`Pinhole`, RDF = our OpenCV axes), and under it `image`, `depth` (`DepthImage`, 1 unit =
//! 1 scene unit, so the viewer can back-project it into the 3D view; the layout leaves it out
//! there by default) and `confidence` (a grey
//! float image in [0, 1]); `<prefix>/points` is the fused cloud. `<prefix>` is `world` for one
//! result folder and `world/<name>` for each result sub-folder of a demo folder. The configs
//! (`predict.toml`, `fusion.toml`) and a demo's `summary.txt` become text documents under
//! `config/`.

use crate::progress;
use anyhow::{Context, Result, bail};
use awmvs_core::{Camera, DepthMap, Grid, RgbImage};
use awmvs_io::PredictionFolder;
use awmvs_io::{CamFormat, DepthLine, read_cam, read_depth_pfm, read_ply, read_rgb8};
use indicatif::ProgressBar;
use rerun::blueprint::{
    Blueprint, BlueprintActivation, ContainerLike, Horizontal, Spatial2DView, Spatial3DView, Tabs,
    TextDocumentView, Vertical,
};
use rerun::external::re_build_info::CrateVersion;
use rerun::external::re_log_encoding::{Encoder, EncodingOptions};
use rerun::log::LogMsg;
use rerun::sink::{LogSink, SinkFlushError};
use rerun::{EntityPath, EntityPathPart, RecordingStream, RecordingStreamBuilder};
use std::collections::BTreeSet;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex, PoisonError};
use std::time::Duration;

/// Write a rerun recording (.rrd) of a result folder: cameras, images, depth and confidence
/// maps, the fused cloud (`viz` feature; open it with `rerun FILE.rrd`).
///
/// OUT is what `awmvs predict`, `fuse` or `reconstruct` wrote (depth/%08d.pfm,
/// confidence/%08d.pfm, cams/%08d_cam.txt, images/%08d.png, points.ply, predict.toml,
/// fusion.toml; a scene folder with only cams/ and images/ works too), or a folder of such
/// folders as `awmvs demo` writes: network/ and plane_sweep/ are logged side by side under
/// world/network/ and world/plane_sweep/ (the demo's scene/, its ground truth, is skipped).
/// Missing parts (no points.ply yet, no images) are skipped with a warning.
///
/// Entities: world/cams/<id> (camera pose, world from camera, and pinhole intrinsics),
/// world/cams/<id>/image, world/cams/<id>/depth (depth image, 1 = one scene unit; the 3D view
/// leaves it out by default so as not to bury the fused cloud), world/cams/<id>/confidence
/// (grey, 0..1), world/points (the fused cloud, coloured) and the configs under config/.
/// Everything is static (no timeline).
///
/// The recording goes to a temporary file next to FILE, renamed when complete. Open it with
/// `rerun FILE.rrd`: the rerun viewer 0.36 is installed separately (`cargo install
/// rerun-cli@0.36.3 --locked` or `pip install rerun-sdk==0.36.3`).
#[derive(Debug, clap::Args)]
#[command(
    after_help = "Open the recording with `rerun FILE.rrd` (viewer: `cargo install rerun-cli@0.36.3 --locked` or `pip install rerun-sdk==0.36.3`)."
)]
pub struct Args {
    /// The result folder (predict/fuse/reconstruct output) or a demo folder.
    pub out: PathBuf,
    /// The recording to write, e.g. out.rrd (replaced if it exists).
    #[arg(long, value_name = "FILE")]
    pub rrd: PathBuf,
}

/// The rerun application id: the viewer groups recordings by it.
const APP_ID: &str = "awmvs";

/// Result sub-folders of a demo folder, logged in this order (others follow alphabetically).
const DEMO_METHODS: [&str; 2] = ["network", "plane_sweep"];

pub fn run(args: Args) -> Result<()> {
    let start = std::time::Instant::now();
    let folders = find_folders(&args.out)?;
    let total_views: usize = folders.iter().map(|f| f.contents.view_ids().len()).sum();
    let steps = total_views + folders.iter().filter(|f| f.contents.points).count();
    let writer = RrdWriter::create(&args.rrd)?;
    // Built by hand rather than with `.save()`: the SDK's own file sink reports write errors
    // only to its log, ours keeps them for `finish`. The `enabled` flag (the RERUN=off
    // environment variable) is ignored: writing the file is the whole point.
    let (_enabled, store_info, recording_info, batcher_config, batcher_hooks, _blueprint) =
        RecordingStreamBuilder::new(APP_ID)
            .recording_name(format!("awmvs {}", args.out.display()))
            .into_args();
    let rec = RecordingStream::new(
        store_info,
        recording_info,
        batcher_config,
        batcher_hooks,
        Box::new(RrdSink(writer.shared.clone())),
    )
    .context("starting the rerun recording")?;

    let pb = progress::bar(steps as u64, "viz");
    let mut logged = Logged::default();
    for folder in &folders {
        log_folder(&rec, folder, &pb, &mut logged)?;
    }
    if folders.len() > 1 {
        let summary = args.out.join("summary.txt");
        if summary.is_file() {
            log_text(&rec, &["config", "summary"], &summary, &mut logged)?;
        }
    }
    pb.finish_and_clear();
    logged
        .blueprint()
        .send(&rec, BlueprintActivation::default())
        .context("sending the viewer layout")?;
    rec.flush_blocking()
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", args.rrd.display()))?;
    // Swaps our sink for an in-memory one: nothing more reaches the encoder while it finishes.
    rec.disconnect();
    drop(rec);
    let bytes = writer.finish()?;
    println!(
        "wrote {} ({} views, {} depth maps, {} points; {:.1} MB) in {:.1} s; open it with `rerun {}`",
        args.rrd.display(),
        logged.views.len(),
        logged.views.iter().filter(|v| v.depth).count(),
        logged.points,
        bytes as f64 / 1e6,
        start.elapsed().as_secs_f64(),
        args.rrd.display()
    );
    Ok(())
}

/// What one folder holds (by file names; nothing is read yet).
#[derive(Debug, Default)]
struct Contents {
    /// Ids of `depth/%08d.pfm`.
    depth_ids: BTreeSet<usize>,
    /// Ids of `cams/%08d_cam.txt`.
    cam_ids: BTreeSet<usize>,
    /// `points.ply` exists.
    points: bool,
}

impl Contents {
    fn scan(dir: &Path) -> Result<Self> {
        Ok(Self {
            depth_ids: ids_in(&dir.join("depth"), ".pfm")?,
            cam_ids: ids_in(&dir.join("cams"), "_cam.txt")?,
            points: PredictionFolder::new(dir).points().is_file(),
        })
    }

    /// Results of predict or fuse (not only a scene's cameras).
    fn has_results(&self) -> bool {
        !self.depth_ids.is_empty() || self.points
    }

    fn is_empty(&self) -> bool {
        self.depth_ids.is_empty() && self.cam_ids.is_empty() && !self.points
    }

    /// Every view with a depth map or a camera.
    fn view_ids(&self) -> BTreeSet<usize> {
        self.depth_ids.union(&self.cam_ids).copied().collect()
    }
}

/// Ids `N` of the files `dir/<digits><suffix>`, sorted; an absent folder has none.
fn ids_in(dir: &Path, suffix: &str) -> Result<BTreeSet<usize>> {
    let mut ids = BTreeSet::new();
    if !dir.is_dir() {
        return Ok(ids);
    }
    ids.extend(
        awmvs_io::numbered_files(dir, suffix)?
            .into_iter()
            .filter_map(|(id, _)| id),
    );
    Ok(ids)
}

/// One folder to log and the entity path its data goes under.
#[derive(Debug)]
struct Folder {
    dir: PathBuf,
    /// The sub-folder's name in a demo folder, shown in the viewer's tab titles.
    name: Option<String>,
    /// Entity path parts of its spatial data: `["world"]` or `["world", name]`.
    prefix: Vec<String>,
    /// Entity path parts of its text documents: `["config"]` or `["config", name]`.
    config: Vec<String>,
    contents: Contents,
}

/// `out` itself when it holds results or cameras; otherwise its result sub-folders (a demo
/// folder). An error names the folder and what was expected when there is nothing to show.
fn find_folders(out: &Path) -> Result<Vec<Folder>> {
    if !out.is_dir() {
        bail!(
            "{} is not a folder: expected the output folder of `awmvs predict`, `fuse`, \
             `reconstruct` or `demo`",
            out.display()
        );
    }
    let contents = Contents::scan(out)?;
    if !contents.is_empty() {
        return Ok(vec![Folder {
            dir: out.to_path_buf(),
            name: None,
            prefix: vec!["world".into()],
            config: vec!["config".into()],
            contents,
        }]);
    }
    let mut names = Vec::new();
    let entries = std::fs::read_dir(out).with_context(|| format!("listing {}", out.display()))?;
    for entry in entries {
        let entry = entry.with_context(|| format!("listing {}", out.display()))?;
        if entry.path().is_dir()
            && let Some(name) = entry.file_name().to_str()
        {
            names.push(name.to_string());
        }
    }
    names.sort_by_key(|n| {
        let rank = DEMO_METHODS.iter().position(|m| m == n);
        (rank.unwrap_or(DEMO_METHODS.len()), n.clone())
    });
    let mut folders = Vec::new();
    for name in names {
        let dir = out.join(&name);
        let contents = Contents::scan(&dir)?;
        // A demo's scene/ has cams but no results: its ground truth is not logged.
        if contents.has_results() {
            folders.push(Folder {
                dir,
                name: Some(name.clone()),
                prefix: vec!["world".into(), name.clone()],
                config: vec!["config".into(), name],
                contents,
            });
        }
    }
    if folders.is_empty() {
        bail!(
            "nothing to show in {}: expected depth maps (depth/%08d.pfm with cams/%08d_cam.txt), \
             cameras (cams/%08d_cam.txt) or a fused cloud (points.ply), as `awmvs predict`, \
             `fuse` and `reconstruct` write, or sub-folders holding them, as `awmvs demo` writes",
            out.display()
        );
    }
    Ok(folders)
}

/// What was logged: for the summary line and the viewer layout.
#[derive(Debug, Default)]
struct Logged {
    views: Vec<LoggedView>,
    /// Text documents: entity path and tab title.
    texts: Vec<(EntityPath, String)>,
    points: usize,
}

#[derive(Debug)]
struct LoggedView {
    /// The pinhole entity (`<prefix>/cams/<id>`).
    entity: EntityPath,
    /// Tab title: the view id, after the folder name in a demo folder.
    label: String,
    image: bool,
    depth: bool,
    confidence: bool,
}

impl Logged {
    /// The viewer layout: the 3D scene (cameras, their images, the fused clouds) on the left; on
    /// the right one row of tabs (one per view) for the images, one for the depth maps, one for
    /// the confidence maps and one for the configs. Without it the viewer gives each of the
    /// three pictures of every view a grid cell of its own, and the 3D view a small one.
    fn blueprint(&self) -> Blueprint {
        let tabs = |child: &str, has: &dyn Fn(&LoggedView) -> bool| -> Vec<ContainerLike> {
            self.views
                .iter()
                .filter(|v| has(v))
                .map(|v| {
                    Spatial2DView::new(format!("{child} {}", v.label))
                        .with_origin(v.entity.clone())
                        .with_contents([format!("$origin/{child}")])
                        .into()
                })
                .collect()
        };
        let mut rows: Vec<ContainerLike> = [
            ("images", tabs("image", &|v| v.image)),
            ("depth maps", tabs("depth", &|v| v.depth)),
            ("confidence", tabs("confidence", &|v| v.confidence)),
        ]
        .into_iter()
        .filter(|(_, views)| !views.is_empty())
        .map(|(name, views)| Tabs::new(views).with_name(name).into())
        .collect();
        if !self.texts.is_empty() {
            let docs = self.texts.iter().map(|(path, title)| {
                TextDocumentView::new(title.clone())
                    .with_origin(path.clone())
                    .into()
            });
            rows.push(Tabs::new(docs).with_name("configs").into());
        }
        // The depth maps, back-projected by the viewer, would bury the fused cloud (and the
        // confidence would cover the image on each camera's image plane): in 3D they are left
        // out, the viewer adds them back on request.
        let mut contents = vec!["+ $origin/**".to_string()];
        for v in &self.views {
            for child in ["depth", "confidence"] {
                contents.push(format!("- {}/{child}", v.entity));
            }
        }
        let scene: ContainerLike = Spatial3DView::new("3D")
            .with_origin("world")
            .with_contents(contents)
            .into();
        if rows.is_empty() {
            return Blueprint::new(scene);
        }
        Blueprint::new(
            Horizontal::new([scene, Vertical::new(rows).into()]).with_column_shares([3.0, 2.0]),
        )
    }
}

/// An entity path from unescaped parts (folder names may hold any character).
fn entity(parts: &[&str]) -> EntityPath {
    EntityPath::new(parts.iter().map(|p| EntityPathPart::new(*p)).collect())
}

/// Views that lack an optional part, reported once per folder and part.
#[derive(Debug, Default)]
struct Missing {
    depth: Vec<usize>,
    confidence: Vec<usize>,
    image: Vec<usize>,
}

fn warn_missing(pb: &ProgressBar, what: &str, ids: &[usize], all: usize, place: &Path) {
    if ids.is_empty() {
        return;
    }
    let message = if ids.len() == all {
        format!("no {what} in {}: not logged", place.display())
    } else {
        let list: Vec<String> = ids.iter().map(|id| id.to_string()).collect();
        format!(
            "view(s) {} have no {what} in {}: not logged for them",
            list.join(", "),
            place.display()
        )
    };
    pb.suspend(|| tracing::warn!("{message}"));
}

fn log_folder(
    rec: &RecordingStream,
    folder: &Folder,
    pb: &ProgressBar,
    logged: &mut Logged,
) -> Result<()> {
    let dir = &folder.dir;
    let prefix: Vec<&str> = folder.prefix.iter().map(String::as_str).collect();
    let mut missing = Missing::default();
    let ids = folder.contents.view_ids();
    for &id in &ids {
        pb.set_message(format!("{} view {id}", dir.display()));
        let id_text = id.to_string();
        let mut cam_entity = prefix.clone();
        cam_entity.extend(["cams", id_text.as_str()]);
        if let Some(mut view) = log_view(rec, dir, id, &cam_entity, &mut missing, pb)? {
            if let Some(name) = &folder.name {
                view.label = format!("{name} {}", view.label);
            }
            logged.views.push(view);
        }
        pb.inc(1);
    }
    warn_missing(
        pb,
        "depth map",
        &missing.depth,
        ids.len(),
        &dir.join("depth"),
    );
    warn_missing(
        pb,
        "confidence map",
        &missing.confidence,
        ids.len(),
        &dir.join("confidence"),
    );
    warn_missing(pb, "image", &missing.image, ids.len(), &dir.join("images"));

    let ply = PredictionFolder::new(dir).points();
    if folder.contents.points {
        pb.set_message(ply.display().to_string());
        logged.points += log_points(rec, &ply, &[prefix.as_slice(), &["points"]].concat())?;
        pb.inc(1);
    } else {
        let hint = if folder.contents.depth_ids.is_empty() {
            String::new()
        } else {
            format!(" (`awmvs fuse {}` makes it)", dir.display())
        };
        pb.suspend(|| {
            tracing::warn!("no fused cloud {}{hint}: not logged", ply.display());
        });
    }

    let config: Vec<&str> = folder.config.iter().map(String::as_str).collect();
    for (file, name) in [("predict.toml", "predict"), ("fusion.toml", "fusion")] {
        let path = dir.join(file);
        if path.is_file() {
            log_text(rec, &[config.as_slice(), &[name]].concat(), &path, logged)?;
        }
    }
    Ok(())
}

/// Logs one view under `cam_entity`; `None` (with a warning) when it has no camera to place it.
fn log_view(
    rec: &RecordingStream,
    dir: &Path,
    id: usize,
    cam_entity: &[&str],
    missing: &mut Missing,
    pb: &ProgressBar,
) -> Result<Option<LoggedView>> {
    let folder = PredictionFolder::new(dir);
    let cpath = folder.cam(id);
    if !cpath.is_file() {
        pb.suspend(|| {
            tracing::warn!(
                "view {id} has a depth map but no camera ({}): not logged",
                cpath.display()
            );
        });
        return Ok(None);
    }
    let cam = read_cam(&cpath, CamFormat::Mvsnet)
        .with_context(|| format!("reading the camera of view {id}"))?;
    let read_map = |path: PathBuf| -> Result<Option<DepthMap>> {
        if path.is_file() {
            Ok(Some(read_depth_pfm(&path)?))
        } else {
            Ok(None)
        }
    };
    let depth = read_map(folder.depth(id))?;
    let mut confidence = read_map(folder.confidence(id))?;
    let image_path = folder
        .image_candidates(id)
        .into_iter()
        .find(|p| p.is_file());
    let mut image = match &image_path {
        Some(p) => Some(read_rgb8(p)?),
        None => None,
    };
    // The depth map's resolution is the camera's (predict writes both for the same input); an
    // image or confidence map of another size would be drawn misplaced, so it is left out.
    let size = depth
        .as_ref()
        .map(Grid::dims)
        .or(image.as_ref().map(Grid::dims))
        .or(confidence.as_ref().map(Grid::dims))
        .unwrap_or_else(|| size_from_principal_point(&cam.camera));
    if let Some(img) = &image
        && img.dims() != size
    {
        warn_size(pb, image_path.as_deref(), img.dims(), size);
        image = None;
    }
    if let Some(c) = &confidence
        && c.dims() != size
    {
        warn_size(pb, Some(&folder.confidence(id)), c.dims(), size);
        confidence = None;
    }

    let view = LoggedView {
        entity: entity(cam_entity),
        label: id.to_string(),
        image: image.is_some(),
        depth: depth.is_some(),
        confidence: confidence.is_some(),
    };
    let (transform, pinhole) = camera_archetypes(&cam.camera, size);
    rec.log_static(view.entity.clone(), &transform)?;
    rec.log_static(view.entity.clone(), &pinhole)?;
    let child = |name: &str| entity(&[cam_entity, &[name]].concat());
    match image {
        Some(img) => rec.log_static(child("image"), &image_archetype(&img))?,
        None => missing.image.push(id),
    }
    match depth {
        Some(d) => rec.log_static(child("depth"), &depth_archetype(&d, &cam.depth))?,
        None => missing.depth.push(id),
    }
    match confidence {
        Some(c) => rec.log_static(child("confidence"), &confidence_archetype(&c))?,
        None => missing.confidence.push(id),
    }
    Ok(Some(view))
}

fn warn_size(pb: &ProgressBar, path: Option<&Path>, found: (usize, usize), want: (usize, usize)) {
    let name = path.map_or_else(String::new, |p| p.display().to_string());
    pb.suspend(|| {
        tracing::warn!(
            "{name} is {}x{}, expected {}x{} (the depth map's size): not logged",
            found.0,
            found.1,
            want.0,
            want.1
        );
    });
}

/// Image size when a view has only a camera: twice the principal point (centred), in our
/// convention of pixel centres at integers (cx = (w − 1) / 2).
fn size_from_principal_point(camera: &Camera) -> (usize, usize) {
    let k = camera.k_rows();
    let side = |c: f64| (2.0 * c + 1.0).round().max(1.0) as usize;
    (side(k[0][2]), side(k[1][2]))
}

/// The camera as rerun sees it: the pose of the camera in the world and its pinhole.
///
/// Our cameras map world to camera (OpenCV: X_cam = R X_world + t); rerun's `Transform3D` is
/// parent (world) from child (camera): rotation Rᵀ and translation the centre C = −Rᵀ t. Rerun
/// puts pixel corners at integers (the centre of a w-wide image is at w/2), we put pixel
/// centres there, so the principal point moves by half a pixel.
fn camera_archetypes(
    camera: &Camera,
    (w, h): (usize, usize),
) -> (rerun::Transform3D, rerun::Pinhole) {
    let r = camera.extrinsic_rows();
    let centre = camera.center();
    // Mat3x3 takes columns: the columns of Rᵀ are the rows of R.
    let r_t = [0, 1, 2].map(|i| [r[i][0] as f32, r[i][1] as f32, r[i][2] as f32]);
    let transform = rerun::Transform3D::from_translation_mat3x3(
        [centre.x as f32, centre.y as f32, centre.z as f32],
        rerun::Mat3x3::from(r_t),
    );
    let k = camera.k_rows();
    // Columns of K, principal point shifted to rerun's pixel convention.
    let k_cols = [
        [k[0][0] as f32, k[1][0] as f32, k[2][0] as f32],
        [k[0][1] as f32, k[1][1] as f32, k[2][1] as f32],
        [
            (k[0][2] + 0.5) as f32,
            (k[1][2] + 0.5) as f32,
            k[2][2] as f32,
        ],
    ];
    let pinhole = rerun::Pinhole::new(rerun::Mat3x3::from(k_cols))
        .with_resolution([w as f32, h as f32])
        .with_camera_xyz(rerun::components::ViewCoordinates::RDF);
    (transform, pinhole)
}

fn dims_u32((w, h): (usize, usize)) -> [u32; 2] {
    // Sizes come from files we decoded; a side over u32::MAX cannot be allocated anyway.
    [
        u32::try_from(w).unwrap_or(u32::MAX),
        u32::try_from(h).unwrap_or(u32::MAX),
    ]
}

fn image_archetype(img: &RgbImage) -> rerun::Image {
    let bytes: Vec<u8> = img.data().iter().flatten().copied().collect();
    rerun::Image::from_rgb24(bytes, dims_u32(img.dims()))
}

/// Depth in scene units (meter = 1), no-depth pixels as 0 (rerun's "no data"), coloured over
/// the hypothesis range of the view's cam file.
fn depth_archetype(depth: &DepthMap, line: &DepthLine) -> rerun::DepthImage {
    let bytes: Vec<u8> = depth
        .data()
        .iter()
        .map(|&d| if Grid::is_valid_depth(d) { d } else { 0.0 })
        .flat_map(f32::to_le_bytes)
        .collect();
    let image = rerun::DepthImage::from_data_type_and_bytes(
        bytes,
        dims_u32(depth.dims()),
        rerun::ChannelDatatype::F32,
    )
    .with_meter(1.0);
    match *line {
        DepthLine::Full { min, max, .. } | DepthLine::MinMax { min, max } if min < max => {
            image.with_depth_range([min, max])
        }
        _ => image,
    }
}

/// P at the mode, a float in [0, 1]: a grey image whose pixels show the probability on hover.
fn confidence_archetype(conf: &Grid<f32>) -> rerun::Image {
    let values: Vec<f32> = conf
        .data()
        .iter()
        .map(|&c| if c.is_finite() { c } else { 0.0 })
        .collect();
    rerun::Image::from_elements(&values, dims_u32(conf.dims()), rerun::ColorModel::L)
}

/// Logs `points.ply` (with its colours, if any); returns the number of points.
fn log_points(rec: &RecordingStream, ply: &Path, parts: &[&str]) -> Result<usize> {
    let cloud = read_ply(ply).context("reading the fused cloud")?;
    if cloud.is_empty() {
        tracing::warn!("{} holds no points: not logged", ply.display());
        return Ok(0);
    }
    let mut points = rerun::Points3D::new(cloud.positions.iter().copied());
    if let Some(colors) = &cloud.colors {
        points = points.with_colors(
            colors
                .iter()
                .map(|&[r, g, b]| rerun::Color::from_rgb(r, g, b)),
        );
    }
    rec.log_static(entity(parts), &points)?;
    Ok(cloud.len())
}

/// Logs a text file (a config, the demo summary) as a text document.
fn log_text(rec: &RecordingStream, parts: &[&str], path: &Path, logged: &mut Logged) -> Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let path_entity = entity(parts);
    rec.log_static(path_entity.clone(), &rerun::TextDocument::new(text))?;
    // Tab title: the parts after `config`, e.g. "network fusion".
    logged
        .texts
        .push((path_entity, parts.get(1..).unwrap_or_default().join(" ")));
    Ok(())
}

/// The `.rrd` being written: an encoder over a temporary file next to the target, renamed over
/// it only when complete, so a failed run never leaves a truncated recording under its name.
struct RrdWriter {
    target: PathBuf,
    tmp: PathBuf,
    shared: Arc<Mutex<SinkState>>,
    /// Cleared once the temporary file has been renamed.
    armed: bool,
}

/// What the sink and the writer share: the encoder, and the first write error.
struct SinkState {
    encoder: Option<Encoder<BufWriter<File>>>,
    error: Option<String>,
}

impl RrdWriter {
    fn create(target: &Path) -> Result<Self> {
        let name = target.file_name().with_context(|| {
            format!(
                "--rrd {}: expected a file path (e.g. out.rrd)",
                target.display()
            )
        })?;
        let dir = match target.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => PathBuf::from("."),
        };
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut tmp_name = std::ffi::OsString::from(".");
        tmp_name.push(name);
        tmp_name.push(format!(".{}.tmp", std::process::id()));
        let tmp = dir.join(tmp_name);
        let file = File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
        let writer = Self {
            target: target.to_path_buf(),
            tmp,
            shared: Arc::new(Mutex::new(SinkState {
                encoder: None,
                error: None,
            })),
            armed: true,
        };
        let encoder = Encoder::new_eager(
            CrateVersion::LOCAL,
            EncodingOptions::PROTOBUF_COMPRESSED,
            BufWriter::new(file),
        )
        .with_context(|| format!("writing {}", writer.tmp.display()))?;
        lock(&writer.shared).encoder = Some(encoder);
        Ok(writer)
    }

    /// Ends the stream (footer), syncs and renames; returns the file's size in bytes.
    fn finish(mut self) -> Result<u64> {
        let (encoder, error) = {
            let mut state = lock(&self.shared);
            (state.encoder.take(), state.error.take())
        };
        if let Some(e) = error {
            bail!("writing {}: {e}", self.tmp.display());
        }
        let mut encoder =
            encoder.with_context(|| format!("{} was already closed", self.tmp.display()))?;
        let context = || format!("writing {}", self.tmp.display());
        encoder.finish().with_context(context)?;
        let file = encoder
            .into_inner()
            .with_context(context)?
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(context)?;
        // On disk before it becomes visible under its name.
        file.sync_all().with_context(context)?;
        let bytes = file.metadata().with_context(context)?.len();
        drop(file);
        std::fs::rename(&self.tmp, &self.target).with_context(|| {
            format!(
                "renaming {} to {}",
                self.tmp.display(),
                self.target.display()
            )
        })?;
        self.armed = false;
        Ok(bytes)
    }
}

impl Drop for RrdWriter {
    fn drop(&mut self) {
        if self.armed {
            // The encoder (if still there) goes first, then its half-written file.
            lock(&self.shared).encoder = None;
            // Best effort: the error that got us here matters more.
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

fn lock(state: &Mutex<SinkState>) -> std::sync::MutexGuard<'_, SinkState> {
    // A panic while holding the lock cannot leave the encoder half-updated in a way that
    // matters more than the panic itself.
    state.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Feeds the recording stream's messages to the [`RrdWriter`]'s encoder, keeping the first
/// error for [`RrdWriter::finish`] (rerun's own file sink would only log it).
struct RrdSink(Arc<Mutex<SinkState>>);

impl LogSink for RrdSink {
    fn send(&self, msg: LogMsg) {
        let mut state = lock(&self.0);
        if state.error.is_some() {
            return;
        }
        let result = match state.encoder.as_mut() {
            Some(encoder) => encoder.append(&msg).map(|_| ()),
            None => return,
        };
        if let Err(e) = result {
            state.error = Some(e.to_string());
        }
    }

    fn flush_blocking(&self, _timeout: Duration) -> Result<(), SinkFlushError> {
        let mut state = lock(&self.0);
        if let Some(e) = &state.error {
            return Err(SinkFlushError::failed(e.clone()));
        }
        match state.encoder.as_mut() {
            Some(encoder) => encoder
                .flush_blocking()
                .map_err(|e| SinkFlushError::failed(e.to_string())),
            None => Ok(()),
        }
    }
}
