//! Logging the folders' views, clouds and configs into one recording.

use crate::VizError;
use crate::archetypes::{
    camera_archetypes, confidence_archetype, depth_archetype, image_archetype,
    size_from_principal_point,
};
use crate::folders::{Folder, find_folders};
use crate::layout::{Logged, LoggedView, entity};
use crate::rrd::{RrdSink, RrdWriter};
use awmvs_core::{DepthMap, Grid};
use awmvs_io::{CamFormat, PredictionFolder, read_cam, read_depth_pfm, read_ply, read_rgb8};
use rerun::blueprint::BlueprintActivation;
use rerun::{RecordingStream, RecordingStreamBuilder};
use std::path::{Path, PathBuf};

/// The rerun application id: the viewer groups recordings by it.
const APP_ID: &str = "awmvs";

/// What [`write_recording`] reports while it goes.
#[derive(Debug, Clone, PartialEq)]
pub enum VizEvent {
    /// Logging starts: this many steps (one per view and per fused cloud).
    Start(usize),
    /// What is logged now.
    Step(String),
    /// A step is done.
    Done,
    /// A part left out (missing, or of another size), and why.
    Warn(String),
}

/// What a recording holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VizSummary {
    /// Views logged (those with a camera).
    pub views: usize,
    /// Of them, views with a depth map.
    pub depth_maps: usize,
    /// Points of the fused clouds.
    pub points: usize,
    /// Size of the `.rrd`, bytes.
    pub bytes: u64,
}

/// Writes the recording of the result folder (or demo folder) `out` to `rrd`: through a
/// temporary file next to it, renamed when complete (see the crate's documentation).
pub fn write_recording(
    out: &Path,
    rrd: &Path,
    on: &mut dyn FnMut(VizEvent),
) -> Result<VizSummary, VizError> {
    let folders = find_folders(out)?;
    let total_views: usize = folders.iter().map(|f| f.contents.view_ids().len()).sum();
    let steps = total_views + folders.iter().filter(|f| f.contents.points).count();
    let writer = RrdWriter::create(rrd)?;
    // Built by hand rather than with `.save()`: the SDK's own file sink reports write errors
    // only to its log, ours keeps them for `finish`. The `enabled` flag (the RERUN=off
    // environment variable) is ignored: writing the file is the whole point.
    let (_enabled, store_info, recording_info, batcher_config, batcher_hooks, _blueprint) =
        RecordingStreamBuilder::new(APP_ID)
            .recording_name(format!("awmvs {}", out.display()))
            .into_args();
    let rec = RecordingStream::new(
        store_info,
        recording_info,
        batcher_config,
        batcher_hooks,
        Box::new(RrdSink(writer.shared.clone())),
    )
    .map_err(|source| VizError::Recording {
        context: "starting the rerun recording".into(),
        source,
    })?;

    on(VizEvent::Start(steps));
    let mut logged = Logged::default();
    for folder in &folders {
        log_folder(&rec, folder, on, &mut logged)?;
    }
    if folders.len() > 1 {
        let summary = out.join("summary.txt");
        if summary.is_file() {
            log_text(&rec, &["config", "summary"], &summary, &mut logged)?;
        }
    }
    logged
        .blueprint()
        .send(&rec, BlueprintActivation::default())
        .map_err(|source| VizError::Recording {
            context: "sending the viewer layout".into(),
            source,
        })?;
    rec.flush_blocking()
        .map_err(|e| VizError::Write(format!("writing {}: {e}", rrd.display())))?;
    // Swaps our sink for an in-memory one: nothing more reaches the encoder while it finishes.
    rec.disconnect();
    drop(rec);
    let bytes = writer.finish()?;
    Ok(VizSummary {
        views: logged.views.len(),
        depth_maps: logged.views.iter().filter(|v| v.depth).count(),
        points: logged.points,
        bytes,
    })
}

/// Views that lack an optional part, reported once per folder and part.
#[derive(Debug, Default)]
struct Missing {
    depth: Vec<usize>,
    confidence: Vec<usize>,
    image: Vec<usize>,
}

fn warn_missing(on: &mut dyn FnMut(VizEvent), what: &str, ids: &[usize], all: usize, place: &Path) {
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
    on(VizEvent::Warn(message));
}

fn log_folder(
    rec: &RecordingStream,
    folder: &Folder,
    on: &mut dyn FnMut(VizEvent),
    logged: &mut Logged,
) -> Result<(), VizError> {
    let dir = &folder.dir;
    let prefix: Vec<&str> = folder.prefix.iter().map(String::as_str).collect();
    let mut missing = Missing::default();
    let ids = folder.contents.view_ids();
    for &id in &ids {
        on(VizEvent::Step(format!("{} view {id}", dir.display())));
        let id_text = id.to_string();
        let mut cam_entity = prefix.clone();
        cam_entity.extend(["cams", id_text.as_str()]);
        if let Some(mut view) = log_view(rec, dir, id, &cam_entity, &mut missing, on)? {
            if let Some(name) = &folder.name {
                view.label = format!("{name} {}", view.label);
            }
            logged.views.push(view);
        }
        on(VizEvent::Done);
    }
    warn_missing(
        on,
        "depth map",
        &missing.depth,
        ids.len(),
        &dir.join("depth"),
    );
    warn_missing(
        on,
        "confidence map",
        &missing.confidence,
        ids.len(),
        &dir.join("confidence"),
    );
    warn_missing(on, "image", &missing.image, ids.len(), &dir.join("images"));

    let ply = PredictionFolder::new(dir).points();
    if folder.contents.points {
        on(VizEvent::Step(ply.display().to_string()));
        logged.points += log_points(rec, &ply, &[prefix.as_slice(), &["points"]].concat(), on)?;
        on(VizEvent::Done);
    } else {
        let hint = if folder.contents.depth_ids.is_empty() {
            String::new()
        } else {
            format!(" (`awmvs fuse {}` makes it)", dir.display())
        };
        on(VizEvent::Warn(format!(
            "no fused cloud {}{hint}: not logged",
            ply.display()
        )));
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
    on: &mut dyn FnMut(VizEvent),
) -> Result<Option<LoggedView>, VizError> {
    let folder = PredictionFolder::new(dir);
    let cpath = folder.cam(id);
    if !cpath.is_file() {
        on(VizEvent::Warn(format!(
            "view {id} has a depth map but no camera ({}): not logged",
            cpath.display()
        )));
        return Ok(None);
    }
    let cam = read_cam(&cpath, CamFormat::Mvsnet).map_err(|source| VizError::Read {
        context: format!("reading the camera of view {id}"),
        source,
    })?;
    let read_map = |path: PathBuf| -> Result<Option<DepthMap>, VizError> {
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
        warn_size(on, image_path.as_deref(), img.dims(), size);
        image = None;
    }
    if let Some(c) = &confidence
        && c.dims() != size
    {
        warn_size(on, Some(&folder.confidence(id)), c.dims(), size);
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

fn warn_size(
    on: &mut dyn FnMut(VizEvent),
    path: Option<&Path>,
    found: (usize, usize),
    want: (usize, usize),
) {
    let name = path.map_or_else(String::new, |p| p.display().to_string());
    on(VizEvent::Warn(format!(
        "{name} is {}x{}, expected {}x{} (the depth map's size): not logged",
        found.0, found.1, want.0, want.1
    )));
}

/// Logs `points.ply` (with its colours, if any); returns the number of points.
fn log_points(
    rec: &RecordingStream,
    ply: &Path,
    parts: &[&str],
    on: &mut dyn FnMut(VizEvent),
) -> Result<usize, VizError> {
    let cloud = read_ply(ply).map_err(|source| VizError::Read {
        context: "reading the fused cloud".into(),
        source,
    })?;
    if cloud.is_empty() {
        on(VizEvent::Warn(format!(
            "{} holds no points: not logged",
            ply.display()
        )));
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
fn log_text(
    rec: &RecordingStream,
    parts: &[&str],
    path: &Path,
    logged: &mut Logged,
) -> Result<(), VizError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| VizError::file(format!("reading {}", path.display()), e))?;
    let path_entity = entity(parts);
    rec.log_static(path_entity.clone(), &rerun::TextDocument::new(text))?;
    // Tab title: the parts after `config`, e.g. "network fusion".
    logged
        .texts
        .push((path_entity, parts.get(1..).unwrap_or_default().join(" ")));
    Ok(())
}
