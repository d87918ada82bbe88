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

mod common;

use clap::Parser;
use common::{Args, Defaults, maybe_resume, print_summary};
use legged_rl::algos::{InferScratch, Runner, TimeoutBootstrap, TrainConfig};
use legged_rl::envs::tasks::walk::{self, SweepResult, WalkConfig, WalkEnv};
use legged_rl::nets::{Activation, Checkpoint};
use legged_rl::viz::{RolloutVideo, record_rollout};
use legged_rl::{Error, Result};
use std::path::Path;

/// The Isaac Lab Go2-flat PPO recipe — [128, 128, 128] ELU actor and critic, 24 steps per
/// env, 5 epochs × 4 minibatches, adaptive lr (desired KL 0.01), entropy 0.01, init std 1 —
/// with 256 envs instead of 4096. (64 envs × 64 steps steps the envs faster but learned
/// less per step: sweep errors 0.42 / 0.59 m/s, rad/s and 64 % falls after 5.1 M steps,
/// against 0.39 / 0.57 and 53 % with 256 × 24.)
fn default_config() -> TrainConfig {
    let mut c = TrainConfig::default();
    c.runner.task = "walk".into();
    c.runner.save_interval = 50;
    let p = &mut c.ppo;
    p.num_steps_per_env = 24;
    p.num_learning_epochs = 5;
    p.num_mini_batches = 4;
    p.learning_rate = 1e-3;
    p.entropy_coef = 0.01;
    p.init_noise_std = 1.0;
    p.actor_hidden_dims = vec![128, 128, 128];
    p.critic_hidden_dims = vec![128, 128, 128];
    p.activation = Activation::Elu;
    p.empirical_normalization = false;
    p.timeout_bootstrap = TimeoutBootstrap::FinalObs;
    c.env = toml::Table::try_from(WalkConfig::default()).expect("WalkConfig serializes to TOML");
    c
}

/// The typed task config from the `[env]` table (missing fields keep their defaults).
fn walk_config(c: &TrainConfig) -> Result<WalkConfig> {
    c.env.clone().try_into().map_err(|e: toml::de::Error| Error::Config { field: "env".into(), msg: e.to_string() })
}

/// A one-env runner holding the policy of `ck`, and the task config it was trained with.
fn restore(ck: &Checkpoint) -> Result<(Runner<WalkEnv>, WalkConfig)> {
    let mut cfg = TrainConfig::from_checkpoint(ck)?;
    cfg.runner.num_envs = 1;
    cfg.runner.threads = 1;
    let wcfg = walk_config(&cfg)?;
    let mut runner = Runner::new(cfg, |_| WalkEnv::new(wcfg.clone()).expect("the config was checked when training started"))?;
    runner.restore(ck)?;
    Ok((runner, wcfg))
}

/// Runs the sweep with the deterministic (mean) action of the policy in `ck`.
fn evaluate(ck: &Checkpoint, seed: u64) -> Result<SweepResult> {
    let (runner, wcfg) = restore(ck)?;
    let policy = &runner.ppo.policy;
    let mut scratch = InferScratch::default();
    let obs_dim = runner.env.obs_dim();
    walk::evaluate_sweep(&wcfg, seed, |obs, actions| {
        let rows = obs.len() / obs_dim;
        policy.act_deterministic(obs, rows, &mut [], &mut scratch, actions)
    })
}

/// The command the rollout GIF holds: walk forward at 0.5 m/s.
const ROLLOUT_COMMAND: [f32; 3] = [0.5, 0.0, 0.0];

/// Films the deterministic policy of `ck` for 10 s (320 × 240, 25 fps, follow camera, no
/// randomization or noise) into `dir/rollout.gif`.
fn write_rollout(ck: &Checkpoint, dir: &Path, seed: u64) -> Result<()> {
    let (runner, mut wcfg) = restore(ck)?;
    wcfg.randomization.enabled = false;
    wcfg.observation_noise = false;
    let mut env = WalkEnv::new(wcfg)?;
    let still = dir.join("rollout.png"); // the frame at 5 s, for a README
    let video = RolloutVideo { seed, command: Some(ROLLOUT_COMMAND), still: Some((5.0, still)), ..RolloutVideo::default() };
    let [vx, vy, wz] = ROLLOUT_COMMAND;
    println!("rollout: {} s at command vx {vx} m/s, vy {vy} m/s, yaw rate {wz} rad/s", video.seconds);
    let policy = &runner.ppo.policy;
    let mut scratch = InferScratch::default();
    let path = dir.join("rollout.gif");
    let r = record_rollout(&mut env, &video, &path, |obs, a| policy.act_deterministic(obs, 1, &mut [], &mut scratch, a))?;
    println!("wrote {} ({} frames, {} falls, {:.1} s)", path.display(), r.frames, r.terminations, r.wall_seconds);
    Ok(())
}

fn write_eval(dir: &Path, r: &SweepResult) -> Result<()> {
    let p = dir.join("eval.json");
    let s = serde_json::to_string_pretty(r).map_err(|e| Error::Invalid { op: "walk", msg: e.to_string() })?;
    std::fs::write(&p, s).map_err(|e| Error::Io { path: p, source: e })
}

fn print_eval(r: &SweepResult) {
    println!(
        "walk sweep: lin_vel_error {:.3} m/s, yaw_rate_error {:.3} rad/s, fall_rate {:.3}, cot {:.2}, mean_episode_length {:.0}",
        r.lin_vel_error, r.yaw_rate_error, r.fall_rate, r.cot, r.mean_episode_length
    );
}

fn main() -> std::process::ExitCode {
    common::report(run(Args::parse()))
}

fn run(args: Args) -> legged_rl::Result<()> {
    if let Some(path) = &args.eval {
        let ck = Checkpoint::load(path)?;
        let r = evaluate(&ck, args.seed + 1_000)?;
        print_eval(&r);
        let dir = path.parent().and_then(Path::parent).unwrap_or(Path::new("."));
        write_eval(dir, &r)?;
        println!("wrote {}", dir.join("eval.json").display());
        write_rollout(&ck, dir, args.seed + 2_000)?;
        return Ok(());
    }

    let defaults = Defaults { steps: 40_000_000, minutes: Some(20.0), envs: 256, threads: 2 };
    let cfg = args.train_config(default_config(), defaults)?;
    let wcfg = walk_config(&cfg)?;
    WalkEnv::new(wcfg.clone())?; // fail early, with the config error, before spawning envs

    let mut runner = Runner::new(cfg, |_| WalkEnv::new(wcfg.clone()).expect("checked above"))?;
    maybe_resume(&args, &mut runner)?;
    let s = runner.learn()?;
    print_summary(&s);
    let dir = s.run_dir.clone().unwrap_or_default();
    let ck = runner.checkpoint();
    let r = evaluate(&ck, args.seed + 1_000)?;
    print_eval(&r);
    write_eval(&dir, &r)?;
    write_rollout(&ck, &dir, args.seed + 2_000)?;
    Ok(())
}
