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
//! on the sweep into `eval.json` (means, per-command errors, worst case, solved count) and
//! `sweep.png` (per-command heatmap), and films it into `rollout.gif` (its frame at 5 s into
//! `rollout.png`). `--eval` writes the same files into the checkpoint's run folder.
//!
//! The recipe is Isaac Lab's Go2-flat PPO with 256 envs instead of 4096 (64 envs × 64 steps
//! steps the envs faster but learned less per step: sweep errors 0.42 / 0.59 m/s, rad/s and
//! 64 % falls after 5.1 M steps, against 0.39 / 0.57 and 53 % with 256 × 24).
//! It adds left–right symmetry augmentation (`[ppo.symmetry]`, rsl_rl's symmetry extension):
//! every minibatch also holds the mirror images of its transitions, so a command and its
//! mirror image are learned alike. A robot without a mirror (an asymmetric URDF or default
//! pose) trains without it, with a line saying why; `[ppo.symmetry]` with
//! `use_data_augmentation = false` keeps only the measurement (`symmetry_loss` in metrics.csv).

mod common;

use clap::Parser;
use common::Defaults;
use common::legged::TaskExample;
use legged_rl::algos::SymmetryConfig;
use legged_rl::envs::tasks::walk::{self, SOLVED_LIN_VEL_ERROR, SOLVED_YAW_RATE_ERROR, SweepResult, Walk};
use legged_rl::viz::{RolloutVideo, draw_sweep_heatmap};

fn print(r: &SweepResult) {
    println!(
        "walk sweep: lin_vel_error {:.3} m/s, yaw_rate_error {:.3} rad/s, fall_rate {:.3}, cot {:.2}, mean_episode_length {:.0}",
        r.lin_vel_error, r.yaw_rate_error, r.fall_rate, r.cot, r.mean_episode_length
    );
    let fell: Vec<String> = r.fell_commands.iter().map(|c| format!("({}, {}, {})", c[0], c[1], c[2])).collect();
    println!(
        "walk sweep worst case: {}/{} commands solved (lin ≤ 0.25 m/s, yaw ≤ 0.35 rad/s, no fall), worst lin_vel_error {:.3} m/s, worst yaw_rate_error {:.3} rad/s, fell on [{}]",
        r.solved,
        r.num_commands,
        r.worst_lin_vel_error,
        r.worst_yaw_rate_error,
        fell.join(", ")
    );
}

fn main() -> std::process::ExitCode {
    let example = TaskExample::<Walk, SweepResult> {
        defaults: Defaults { steps: 40_000_000, minutes: Some(20.0), envs: 256, threads: 2 },
        evaluate: |cfg, seed, policy| walk::evaluate_sweep(cfg, seed, policy),
        print,
        // 10 s walking forward at 0.5 m/s
        video: RolloutVideo { command: Some([0.5, 0.0, 0.0]), ..RolloutVideo::default() },
        // left–right symmetry augmentation (issue 16): every command and its mirror image are
        // learned from the same data
        tune: |c| c.ppo.symmetry = Some(SymmetryConfig::default()),
        attach: |_| Ok(()),
        prepare: |_| {},
        pictures: |r, dir| {
            let cells: Vec<_> = r.per_command.iter().map(|&(c, lin, yaw, fell, _)| (c, lin, yaw, fell)).collect();
            let title = format!("walk sweep: {}/{} commands solved; crossed = fell", r.solved, r.num_commands);
            let path = dir.join("sweep.png");
            draw_sweep_heatmap(&title, &cells, SOLVED_LIN_VEL_ERROR, SOLVED_YAW_RATE_ERROR).save_png(&path)?;
            println!("wrote {}", path.display());
            Ok(())
        },
    };
    common::report(example.run(common::Args::parse()))
}
