//! Fuses a prediction folder with a TOML config, as `awmvs fuse OUT --config FILE` does, for
//! experiments with this crate's fusion without building the CLI:
//!
//! ```text
//! cargo run -p awmvs-fusion --release --example fuse_folder -- [fuse] OUT [--config FILE]
//! ```
//!
//! Prints the per-view summary and writes `OUT/points.ply`, the masks and `OUT/fusion.toml`.
//! (`benches/fusion_tradeoff.py` documents the sweep that used it.)

use awmvs_fusion::{FusionConfig, fuse_scene, load_views, write_outputs};
use std::path::PathBuf;

fn run() -> Result<(), String> {
    let mut args = std::env::args().skip(1).peekable();
    if args.peek().map(String::as_str) == Some("fuse") {
        args.next();
    }
    let mut out: Option<PathBuf> = None;
    let mut config: Option<PathBuf> = None;
    while let Some(a) = args.next() {
        match a.as_str() {
            "--config" => config = Some(args.next().ok_or("--config needs a file")?.into()),
            "-h" | "--help" => {
                println!("usage: fuse_folder [fuse] OUT [--config FILE]");
                return Ok(());
            }
            other if out.is_none() => out = Some(other.into()),
            other => return Err(format!("unexpected argument {other}")),
        }
    }
    let out = out.ok_or("usage: fuse_folder [fuse] OUT [--config FILE]")?;
    let cfg = match config {
        Some(p) => {
            let text = std::fs::read_to_string(&p).map_err(|e| format!("{}: {e}", p.display()))?;
            FusionConfig::from_toml(&text).map_err(|e| format!("{}: {e}", p.display()))?
        }
        None => FusionConfig::default(),
    };
    let loaded = load_views(&out).map_err(|e| e.to_string())?;
    for n in &loaded.notes {
        eprintln!("note: {n}");
    }
    let result = fuse_scene(&loaded.views, &cfg, &|_| {}).map_err(|e| e.to_string())?;
    write_outputs(&out, &result, &cfg).map_err(|e| e.to_string())?;
    print!("{}", result.summary());
    println!(
        "wrote {} ({} points), {}",
        out.join("points.ply").display(),
        result.cloud.positions.len(),
        out.join("fusion.toml").display()
    );
    Ok(())
}

fn main() {
    if let Err(e) = run() {
        eprintln!("fuse_folder: {e}");
        std::process::exit(1);
    }
}
