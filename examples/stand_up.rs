//! Train a Go2-class quadruped to rear up on its hind legs — both front feet 0.3 m above the
//! ground, held for 2 s — or evaluate a saved policy.
//!
//! ```text
//! cargo run --release --example stand_up                      # train with the default config
//! cargo run --release --example stand_up -- --eval runs/stand_up/<stamp>/checkpoints/model_<it>.safetensors
//! ```
//! Writes `runs/stand_up/<stamp>/` as the walk example does; `eval.json` holds the success
//! rate and mean hold time over 50 episodes.

mod common;

use clap::Parser;
use common::Defaults;
use common::legged::TaskExample;
use legged_rl::envs::tasks::stand_up::{self, StandUp, StandUpEval};
use legged_rl::viz::RolloutVideo;

fn print(r: &StandUpEval) {
    println!(
        "stand_up eval: success_rate {:.3}, mean_hold_s {:.2}, fall_rate {:.3} over {} episodes",
        r.success_rate, r.mean_hold_s, r.fall_rate, r.episodes
    );
}

fn main() -> std::process::ExitCode {
    let example = TaskExample::<StandUp, StandUpEval> {
        defaults: Defaults { steps: 40_000_000, minutes: Some(30.0), envs: 256, threads: 2 },
        evaluate: |cfg, seed, policy| stand_up::evaluate(cfg, 50, seed, policy),
        print,
        video: RolloutVideo { seconds: 8.0, command: None, ..RolloutVideo::default() },
        pictures: |_, _| Ok(()),
        tune: |_| {},
        attach: |_| Ok(()),
        prepare: |_| {},
    };
    common::report(example.run(common::Args::parse()))
}
