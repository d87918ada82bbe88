//! Training smoke test of the walk task (release: `cargo test --release --test walk_learning`):
//! a short PPO run on a fixed seed must raise the per-step velocity-tracking reward.

mod common;

use legged_rl::algos::Runner;
use legged_rl::envs::tasks::{WalkConfig, WalkEnv};
use std::time::Instant;

#[test]
fn tracking_reward_rises_in_a_short_training_run() {
    let c = common::short_run("walk");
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
    // the untrained level: the median of the first 40 iterations (robust to the short, noisy
    // episodes of the start); the trained level: the mean of the last 10
    let mut early = per_step[..40].to_vec();
    early.sort_by(f64::total_cmp);
    let first = early[early.len() / 2];
    let last = per_step[per_step.len() - 10..].iter().sum::<f64>() / 10.0;
    eprintln!(
        "per-step tracking reward: untrained {first:.5}, after {ITERATIONS} iterations {last:.5} ({:.1} s)",
        start.elapsed().as_secs_f64()
    );
    assert!(last > RISE * first, "tracking reward did not rise: {first:.5} → {last:.5}");
}

/// 300 iterations × 64 envs × 24 steps = 461k policy steps (≈ 40 s on 2 cores). Measured on
/// seed 0: 0.009 → 0.016 per step (the maximum is 1.5 · 0.02 = 0.03).
const ITERATIONS: usize = 300;
const RISE: f64 = 1.4;
