//! Train the small 20-joint humanoid `assets/robots/zbot_like.toml` to follow velocity
//! commands on flat ground (minimal-humanoid-walking.md), or evaluate a saved policy.
//!
//! ```text
//! cargo run --release --example humanoid_walk                  # train with the default config (45 min)
//! cargo run --release --example humanoid_walk -- --eval runs/humanoid_walk/<stamp>/checkpoints/model_<it>.safetensors
//! cargo run --release --example humanoid_walk -- --actor-obs top:34 --importance runs/humanoid_walk/<stamp>/importance.json
//! ```
//! Writes `runs/humanoid_walk/<stamp>/` as the walk example does. `eval.json` holds the
//! paper's table 1 over 30 rollouts with a random command each (mean / std / min / max /
//! median reward and episode length), the tracking errors, the forward-command error, and
//! per rollout the reward-hacking measures and flags (standing on one foot, spinning,
//! stepping in place, no progress); `walks` is the verdict (no flag, episodes ≥ 90 % of the
//! limit, forward error ≤ 0.15 m/s). `--actor-obs` trains an actor on a reduced observation
//! (the critic keeps the full one); `feature_importance` writes the ranking it reads.
//!
//! The recipe is the walk example's (Isaac Lab PPO, 256 envs, left–right symmetry
//! augmentation) plus empirical observation normalization, with the humanoid task's defaults.

mod common;

use clap::Parser;
use common::Defaults;
use common::legged::TaskExample;
use legged_rl::algos::SymmetryConfig;
use legged_rl::envs::tasks::humanoid::{self, HumanoidEval, HumanoidWalk};
use legged_rl::viz::{FollowCamera, RenderConfig, RolloutVideo, View};

fn print(r: &HumanoidEval) {
    println!(
        "humanoid_walk eval ({} rollouts, random command each): reward {:.2} ± {:.2} (min {:.2}, max {:.2}, median {:.2}); episode length {:.1} ± {:.1} of {} (min {}, max {}, median {:.1}); falls {:.1} %",
        r.rollouts,
        r.mean_reward,
        r.std_reward,
        r.min_reward,
        r.max_reward,
        r.median_reward,
        r.mean_episode_length,
        r.std_episode_length,
        r.max_steps,
        r.min_episode_length,
        r.max_episode_length,
        r.median_episode_length,
        100.0 * r.fall_rate
    );
    let flags: Vec<String> = r.hacking_counts.iter().map(|(k, v)| format!("{k} {v}")).collect();
    println!(
        "humanoid_walk tracking: lin_vel_error {:.3} m/s, yaw_rate_error {:.3} rad/s, forward_lin_vel_error {:.3} m/s; hacking: {} of {} rollouts flagged [{}]; walks: {}",
        r.lin_vel_error,
        r.yaw_rate_error,
        r.forward_lin_vel_error,
        r.hacking_rollouts,
        r.random.len() + r.forward.len(),
        flags.join(", "),
        r.walks
    );
}

fn main() -> std::process::ExitCode {
    let example = TaskExample::<HumanoidWalk, HumanoidEval> {
        defaults: Defaults { steps: 100_000_000, minutes: Some(45.0), envs: 256, threads: 2 },
        evaluate: |cfg, seed, policy| humanoid::evaluate(cfg, 30, seed, policy),
        print,
        // 10 s walking forward at 0.3 m/s, the camera nearer than for the Go2 (the robot is
        // 0.47 m tall)
        video: RolloutVideo {
            command: Some([0.3, 0.0, 0.0]),
            render: RenderConfig {
                view: View::Follow(FollowCamera { distance: 0.9, height: 0.25, ..FollowCamera::default() }),
                ..RenderConfig::default()
            },
            ..RolloutVideo::default()
        },
        // symmetry augmentation as in walk; empirical observation normalization, since the
        // 72 values mix 20 joint velocities, angles and base rates of very different spreads
        tune: |c| {
            c.ppo.symmetry = Some(SymmetryConfig::default());
            c.ppo.empirical_normalization = true;
        },
        attach: |_| Ok(()),
        prepare: |_| {},
        pictures: |_, _| Ok(()),
    };
    common::report(example.run(common::Args::parse()))
}
