//! Train a Go2-class quadruped to climb onto a box on a height curriculum, or evaluate a saved
//! policy: success per box height (5–40 cm).
//!
//! ```text
//! cargo run --release --example box_climb                     # train with the default config
//! cargo run --release --example box_climb -- --eval runs/box/<stamp>/checkpoints/model_<it>.safetensors
//! ```
//! Writes `runs/box/<stamp>/` as the walk example does; `eval.json` holds the success rate per
//! box height (20 episodes each) and the highest box climbed with ≥ 80 % success;
//! `rollout.gif` films the policy on the 24 cm box.

mod common;

use clap::Parser;
use common::Defaults;
use common::legged::TaskExample;
use legged_rl::envs::tasks::box_climb::{self, BoxClimb, BoxEval};
use legged_rl::viz::RolloutVideo;

fn print(r: &BoxEval) {
    let per: Vec<String> = r.per_height.iter().map(|h| format!("{:.3} m {:.0} %", h.height, 100.0 * h.success_rate)).collect();
    println!("box eval: success per box height: {}", per.join(", "));
    println!("box eval: max_height_80 {:.3} m", r.max_height_80);
}

fn main() -> std::process::ExitCode {
    let example = TaskExample::<BoxClimb, BoxEval> {
        defaults: Defaults { steps: 100_000_000, minutes: Some(45.0), envs: 256, threads: 2 },
        evaluate: |cfg, seed, policy| box_climb::evaluate(cfg, 20, seed, policy),
        print,
        video: RolloutVideo { seconds: 10.0, command: None, ..RolloutVideo::default() },
        // row 5 of 10 (5 → 40 cm): a 24 cm box
        pictures: |_, _| Ok(()),
        tune: |_| {},
        attach: |_| Ok(()),
        prepare: |env| {
            env.set_level(5);
        },
    };
    common::report(example.run(common::Args::parse()))
}
