//! Train a Go2-class quadruped to follow velocity commands on flat ground, or evaluate a
//! saved policy on the command sweep.
//!
//! ```text
//! cargo run --release --example walk                          # train with the default config
//! cargo run --release --example walk -- --minutes 30          # a wall-clock budget
//! cargo run --release --example walk -- --resume runs/walk/<stamp>/checkpoints/model_<it>.safetensors --minutes 10
//! cargo run --release --example walk -- --eval runs/walk/<stamp>/checkpoints/model_<it>.safetensors
//! ```
//! Training writes `runs/walk/<stamp>/` (config.toml, metrics.csv, checkpoints/,
//! summary.json, curves.png, episode_terms.png) and, at the end, evaluates the final policy
//! on the sweep into `eval.json` and films it into `rollout.gif` (its frame at 5 s into
//! `rollout.png`). `--eval` writes the same files into the checkpoint's run folder.
//!
//! The recipe is Isaac Lab's Go2-flat PPO with 256 envs instead of 4096 (64 envs × 64 steps
//! steps the envs faster but learned less per step: sweep errors 0.42 / 0.59 m/s, rad/s and
//! 64 % falls after 5.1 M steps, against 0.39 / 0.57 and 53 % with 256 × 24).

mod common;

use clap::Parser;
use common::Defaults;
use common::legged::TaskExample;
use legged_rl::envs::tasks::walk::{self, SweepResult, Walk};
use legged_rl::viz::RolloutVideo;

fn print(r: &SweepResult) {
    println!(
        "walk sweep: lin_vel_error {:.3} m/s, yaw_rate_error {:.3} rad/s, fall_rate {:.3}, cot {:.2}, mean_episode_length {:.0}",
        r.lin_vel_error, r.yaw_rate_error, r.fall_rate, r.cot, r.mean_episode_length
    );
}

fn main() -> std::process::ExitCode {
    let example = TaskExample::<Walk, SweepResult> {
        defaults: Defaults { steps: 40_000_000, minutes: Some(20.0), envs: 256, threads: 2 },
        evaluate: |cfg, seed, policy| walk::evaluate_sweep(cfg, seed, policy),
        print,
        // 10 s walking forward at 0.5 m/s
        video: RolloutVideo { command: Some([0.5, 0.0, 0.0]), ..RolloutVideo::default() },
        prepare: |_| {},
    };
    common::report(example.run(common::Args::parse()))
}
