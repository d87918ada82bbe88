//! Train a Go2-class quadruped to cross a 10 cm beam between two platforms (beam-walking-rl.md)
//! with the three-phase curriculum in one run, or evaluate a saved policy.
//!
//! ```text
//! cargo run --release --example beam                          # train with the default config
//! cargo run --release --example beam -- --eval runs/beam/<stamp>/checkpoints/model_<it>.safetensors
//! ```
//! Writes `runs/beam/<stamp>/` as the walk example does (`Env/phase`, `Env/soft_beam_width`
//! and `Env/terrain_level` in metrics.csv and on the curves); `eval.json` holds 1000 crossings
//! from out-of-distribution starts (±0.25 m, ±0.25 rad) on the elevated beam: the success rate,
//! the feet's distance to the beam centre on the successful runs and every start pose;
//! `starts.png` draws the start poses as arrows coloured by success (the paper's fig. 6);
//! `rollout.gif` films a crossing.

mod common;

use clap::Parser;
use common::Defaults;
use common::legged::TaskExample;
use legged_rl::envs::tasks::beam::{self, Beam, BeamEval};
use legged_rl::viz::{RolloutVideo, draw_start_poses};

fn print(r: &BeamEval) {
    println!(
        "beam eval: {} crossings from starts within ±{} m, ±{} rad: success {:.1} %, falls {:.1} %",
        r.episodes,
        r.start_xy,
        r.start_yaw,
        100.0 * r.success_rate,
        100.0 * r.fall_rate
    );
    let (f, rr) = (r.front_foot_to_centre_cm, r.rear_foot_to_centre_cm);
    println!("beam eval: foot to beam centre on successes: front {:.3} ± {:.3} cm, rear {:.3} ± {:.3} cm", f.0, f.1, rr.0, rr.1);
}

fn pictures(r: &BeamEval, dir: &std::path::Path) -> legged_rl::Result<()> {
    let poses: Vec<([f32; 3], bool)> = r.runs.iter().map(|run| (run.start, run.success)).collect();
    let title = format!("start poses, {:.1} % success (green: crossed)", 100.0 * r.success_rate);
    let path = dir.join("starts.png");
    draw_start_poses(&title, &poses, r.start_xy.max(0.05)).save_png(&path)?;
    println!("wrote {}", path.display());
    Ok(())
}

fn main() -> std::process::ExitCode {
    let example = TaskExample::<Beam, BeamEval> {
        defaults: Defaults { steps: 200_000_000, minutes: Some(90.0), envs: 256, threads: 2 },
        evaluate: |cfg, seed, policy| beam::evaluate(cfg, 1000, 0.25, 0.25, seed, policy),
        print,
        video: RolloutVideo { seconds: 10.0, command: Some([0.5, 0.0, 0.0]), ..RolloutVideo::default() },
        pictures,
        // the elevated course (the last row)
        prepare: |env| {
            let top = env.config().task.soft_levels + 1;
            env.set_level(top);
        },
    };
    common::report(example.run(common::Args::parse()))
}
