//! Train a Go2-class quadruped to climb and descend stairs on a terrain curriculum, or
//! evaluate a saved policy: success per riser height (5–25 cm, flights of 8 steps).
//!
//! ```text
//! cargo run --release --example stairs                        # train with the default config
//! cargo run --release --example stairs -- --eval runs/stairs/<stamp>/checkpoints/model_<it>.safetensors
//! ```
//! Writes `runs/stairs/<stamp>/` as the walk example does; `eval.json` holds the success rate
//! per riser height (20 episodes each) and the highest riser climbed with ≥ 80 % success;
//! `rollout.gif` films the policy climbing the 15 cm flight.

mod common;

use clap::Parser;
use common::Defaults;
use common::legged::TaskExample;
use legged_rl::envs::tasks::stairs::{self, Stairs, StairsEval};
use legged_rl::viz::RolloutVideo;

fn print(r: &StairsEval) {
    let per: Vec<String> = r.per_height.iter().map(|h| format!("{:.3} m {:.0} %", h.height, 100.0 * h.success_rate)).collect();
    println!("stairs eval: success per riser height: {}", per.join(", "));
    let cot: Vec<String> = r.per_height.iter().map(|h| format!("{:.2}", h.cot)).collect();
    println!("stairs eval: max_height_80 {:.3} m; cot per height {}", r.max_height_80, cot.join(" "));
}

fn main() -> std::process::ExitCode {
    let example = TaskExample::<Stairs, StairsEval> {
        defaults: Defaults { steps: 100_000_000, minutes: Some(45.0), envs: 256, threads: 2 },
        evaluate: |cfg, seed, policy| stairs::evaluate(cfg, 20, seed, policy),
        print,
        video: RolloutVideo { seconds: 10.0, command: Some([0.6, 0.0, 0.0]), ..RolloutVideo::default() },
        // the 15 cm flight (row 4 of 5 → 25 cm in 2.5 cm steps) of a stairs-up column
        pictures: |_, _| Ok(()),
        tune: |_| {},
        attach: |_| Ok(()),
        prepare: |env| {
            env.set_level(4);
        },
    };
    common::report(example.run(common::Args::parse()))
}
