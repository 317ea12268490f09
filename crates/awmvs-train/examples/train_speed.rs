//! Training throughput on the CPU backend: steps/s of the full training step (batch assembly,
//! forward, loss, backward, global norm, Adam) on synthetic scenes.
//!
//! `cargo run --release -p awmvs-train --example train_speed -- [width] [height] [depths] [views] [batch] [steps]`
//! (default 40x32, D = 16, 3 views, batch 2, 10 steps; the first step is a warm-up and not timed).

#[path = "../tests/common/synthetic.rs"]
mod synthetic;

use awmvs_train::data::ValSplit;
use awmvs_train::{Event, TrainConfig, TrainData, Trainer};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<usize> = std::env::args()
        .skip(1)
        .map(|a| a.parse())
        .collect::<Result<_, _>>()?;
    let get = |i: usize, default: usize| args.get(i).copied().unwrap_or(default);
    let (w, h, d, v, b, steps) = (
        get(0, 40),
        get(1, 32),
        get(2, 16),
        get(3, 3),
        get(4, 2),
        get(5, 10),
    );
    let mut cfg = TrainConfig::default();
    cfg.sample.views = v;
    cfg.sample.crop_width = w;
    cfg.sample.crop_height = h;
    cfg.net.num_hypotheses_train = d;
    cfg.optim.batch_size = b;
    cfg.epochs = 1;
    cfg.steps_per_epoch = steps + 1;
    cfg.checkpoint_every = 0;
    cfg.curves = false;
    // Two scenes with one view more than a sample needs (the tests' synthetic scenes).
    let source = synthetic::synthetic_source(2, v + 1, w, h, 1);
    let data = TrainData::from_source(source, ValSplit::None, &cfg)?;
    let dir = tempfile::tempdir()?;
    let mut trainer = Trainer::new(cfg, dir.path(), data, None)?;
    let stop = AtomicBool::new(false);
    trainer.run(1, &stop, &mut |_| {})?;
    let t = Instant::now();
    let mut per_step = Vec::new();
    trainer.run(1 + steps as u64, &stop, &mut |e| {
        if let Event::Step(r) = e
            && let Some(sps) = r.samples_per_s
        {
            per_step.push(b as f64 / sps);
        }
    })?;
    let total = t.elapsed().as_secs_f64();
    per_step.sort_by(f64::total_cmp);
    let median = per_step
        .get(per_step.len() / 2)
        .copied()
        .unwrap_or(f64::NAN);
    println!(
        "{w}x{h}, D = {d}, {v} views, batch {b}: {:.3} steps/s ({:.2} samples/s), median step {:.0} ms, {steps} steps in {total:.1} s (incl. final checkpoint)",
        1.0 / median,
        b as f64 / median,
        median * 1e3
    );
    Ok(())
}
