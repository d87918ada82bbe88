//! Train the beam task's perception module (beam-walking-rl.md §3.1): render labelled depth
//! images from the three body cameras on the elevated course, fit the CNN that maps them to the
//! 4-D beam state, and report its error per component on held-out renders.
//!
//! ```text
//! cargo run --release --example beam_perception                  # defaults, seed 0
//! cargo run --release --example beam_perception -- --epochs 5 --train-samples 4096
//! ```
//! Writes `runs/beam_perception/<stamp>/perception.safetensors` (weights, config and error
//! figures; give it to the beam task as `task.perception_model`, or copy it over
//! `assets/perception/beam_depth_cnn.safetensors` to ship it), `report.json` and `views.png`
//! (the three depth images of a few held-out samples, near = bright).

mod common;

use clap::Parser;
use legged_rl::envs::legged::Task;
use legged_rl::envs::tasks::beam::Beam;
use legged_rl::envs::tasks::beam::perception::{self, PerceptionConfig};
use legged_rl::viz::Image;
use std::path::PathBuf;

#[derive(Parser)]
struct Args {
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Training renders (default: the config's 65536).
    #[arg(long)]
    train_samples: Option<usize>,
    /// Passes over the training set (default: the config's 12).
    #[arg(long)]
    epochs: Option<usize>,
    /// Adam learning rate (default: the config's 1e-3).
    #[arg(long)]
    lr: Option<f64>,
    /// Hidden widths of the CNN's head, comma-separated (default: the config's 128).
    #[arg(long, value_delimiter = ',')]
    hidden: Vec<usize>,
    /// Threads rendering and training.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    #[arg(long, default_value = "runs")]
    out: PathBuf,
}

fn views(p: &PerceptionConfig, images: &[f32], rows: usize) -> Image {
    let (w, h, k, s) = (p.width, p.height, p.mounts.len(), 6);
    let mut im = Image::new(k * (w * s + 8), rows * (h * s + 8), [40, 40, 40]);
    for r in 0..rows {
        for c in 0..k {
            let img = &images[(r * k + c) * w * h..(r * k + c + 1) * w * h];
            for (i, &v) in img.iter().enumerate() {
                let g = (255.0 * (1.0 - v.clamp(0.0, 1.0))) as u8;
                let (x, y) = ((c * (w * s + 8) + (i % w) * s) as i64, (r * (h * s + 8) + (i / w) * s) as i64);
                im.fill_rect(x, y, s as i64, s as i64, [g, g, g]);
            }
        }
    }
    im
}

fn run(args: Args) -> legged_rl::Result<()> {
    rayon::ThreadPoolBuilder::new().num_threads(args.threads).build_global().ok();
    let cfg = Beam::default_config();
    let mut p = PerceptionConfig::default();
    p.train_samples = args.train_samples.unwrap_or(p.train_samples);
    p.epochs = args.epochs.unwrap_or(p.epochs);
    p.lr = args.lr.unwrap_or(p.lr);
    if !args.hidden.is_empty() {
        p.hidden = args.hidden.clone();
    }
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let dir = args.out.join("beam_perception").join(stamp.to_string());
    std::fs::create_dir_all(&dir).map_err(|e| legged_rl::Error::Io { path: dir.clone(), source: e })?;
    let t0 = std::time::Instant::now();
    let (model, report) = perception::train(&cfg, &p, args.seed, |epoch, loss| {
        println!("epoch {epoch:>3}: loss {loss:.5} ({:.0} s)", t0.elapsed().as_secs_f64());
    })?;
    let names = ["θ_h rad", "δ_ct m", "x_t m", "x_e m"];
    for (set, e) in [("all", &report.all), ("near centre", &report.near_centre)] {
        for (k, n) in names.iter().enumerate() {
            println!("beam perception: {set:>11} ({} renders): {n:>8}: MAE {:.4}, RMSE {:.4}", e.samples, e.mae[k], e.rmse[k]);
        }
    }
    println!(
        "beam perception: range calls right: tip {:.1} %, end {:.1} % (near centre, right calls: RMSE x_t {:.4} m, x_e {:.4} m); matched uniform noise {:?}; {:.0} s",
        100.0 * report.range_accuracy[0],
        100.0 * report.range_accuracy[1],
        report.near_centre_range_rmse[0],
        report.near_centre_range_rmse[1],
        report.matched_uniform_noise,
        t0.elapsed().as_secs_f64()
    );
    let path = dir.join("perception.safetensors");
    model.save(&path)?;
    let json = serde_json::to_string_pretty(&report).unwrap_or_default();
    let rpath = dir.join("report.json");
    std::fs::write(&rpath, json).map_err(|e| legged_rl::Error::Io { path: rpath.clone(), source: e })?;
    let sample = perception::dataset(&cfg, &p, 4, args.seed.wrapping_add(1), false)?;
    views(&p, &sample.images, 4).save_png(dir.join("views.png"))?;
    println!("wrote {} and views.png", path.display());
    Ok(())
}

fn main() -> std::process::ExitCode {
    common::report(run(Args::parse()))
}
