//! Training smoke test of the walk task (release: `cargo test --release --test walk_learning`):
//! a short PPO run on a fixed seed must raise the per-step velocity-tracking reward.

use legged_rl::algos::{Runner, TrainConfig};
use legged_rl::envs::tasks::{WalkConfig, WalkEnv};
use std::time::Instant;

#[test]
fn tracking_reward_rises_in_a_short_training_run() {
    let mut c = TrainConfig::default();
    c.runner.task = "walk".into();
    c.runner.num_envs = 64;
    c.runner.threads = 2;
    c.runner.progress = false;
    c.runner.save_interval = 1000;
    c.ppo.update_threads = 2;
    c.ppo.num_steps_per_env = 24;
    c.ppo.actor_hidden_dims = vec![128, 128, 128];
    c.ppo.critic_hidden_dims = vec![128, 128, 128];
    let mut r = Runner::new(c, |_| WalkEnv::new(WalkConfig::default()).unwrap()).unwrap();
    let start = Instant::now();
    // per-step track_lin_vel_xy_exp reward of the episodes finished so far (last 100)
    let mut per_step = Vec::new();
    for _ in 0..ITERATIONS {
        r.iterate(start).unwrap();
        let ep = r.env.episodes();
        if let (Some(terms), Some(len)) = (ep.mean_terms(), ep.mean_length()) {
            per_step.push(terms[0] / len);
        }
    }
    let k = 10;
    let first = per_step[..k].iter().sum::<f64>() / k as f64;
    let last = per_step[per_step.len() - k..].iter().sum::<f64>() / k as f64;
    eprintln!("per-step tracking reward: first {first:.5}, last {last:.5} ({:.1} s)", start.elapsed().as_secs_f64());
    assert!(last > RISE * first, "tracking reward did not rise: {first:.5} → {last:.5}");
}

const ITERATIONS: usize = 120;
const RISE: f64 = 1.15;
