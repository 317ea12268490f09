//! `awmvs viz`: a rerun recording (`.rrd`) of a result folder, to look at in the rerun viewer
//! ([`awmvs_viz::write_recording`], which documents the entities).
//!
//! Built only with the `viz` cargo feature: rerun's dependency tree (arrow, gRPC, protobuf)
//! takes longer to compile than the rest of awmvs, and CI does not need it.

use crate::progress;
use anyhow::Result;
use awmvs_viz::VizEvent;
use std::path::PathBuf;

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

pub fn run(args: Args) -> Result<()> {
    let start = std::time::Instant::now();
    let mut pb = None;
    let logged = awmvs_viz::write_recording(&args.out, &args.rrd, &mut |event| match event {
        VizEvent::Start(steps) => pb = Some(progress::bar(steps as u64, "viz")),
        VizEvent::Step(m) => {
            if let Some(pb) = &pb {
                pb.set_message(m);
            }
        }
        VizEvent::Done => {
            if let Some(pb) = &pb {
                pb.inc(1);
            }
        }
        VizEvent::Warn(m) => match &pb {
            Some(pb) => pb.suspend(|| tracing::warn!("{m}")),
            None => tracing::warn!("{m}"),
        },
    });
    if let Some(pb) = pb {
        pb.finish_and_clear();
    }
    let logged = logged?;
    println!(
        "wrote {} ({} views, {} depth maps, {} points; {:.1} MB) in {:.1} s; open it with `rerun {}`",
        args.rrd.display(),
        logged.views,
        logged.depth_maps,
        logged.points,
        logged.bytes as f64 / 1e6,
        start.elapsed().as_secs_f64(),
        args.rrd.display()
    );
    Ok(())
}
