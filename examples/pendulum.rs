//! Train PPO on Pendulum-v1 from scratch, or evaluate a saved policy.
//!
//! ```text
//! cargo run --release --example pendulum                      # train (≈ 500k steps)
//! cargo run --release --example pendulum -- --eval runs/pendulum/<stamp>/checkpoints/model_<it>.safetensors
//! ```

use clap::Parser;
use legged_rl::algos::{Runner, TimeoutBootstrap, TrainConfig, evaluate};
use legged_rl::envs::classic::Pendulum;
use legged_rl::nets::{Activation, Checkpoint};
use std::path::PathBuf;

#[derive(Parser)]
struct Args {
    /// The one seed of the run.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Env-step budget.
    #[arg(long, default_value_t = 500_000)]
    steps: u64,
    /// Wall-clock budget, minutes.
    #[arg(long)]
    minutes: Option<f64>,
    /// Parallel envs.
    #[arg(long, default_value_t = 64)]
    envs: usize,
    /// Threads stepping the envs and computing the update (results do not depend on it).
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// Root of the run directories.
    #[arg(long, default_value = "runs")]
    out: PathBuf,
    /// A TOML file with `[runner]` / `[ppo]` tables overriding the defaults below.
    #[arg(long)]
    config: Option<PathBuf>,
    /// Evaluate this checkpoint over 100 episodes instead of training.
    #[arg(long)]
    eval: Option<PathBuf>,
}

/// Hyper-parameters that solve Pendulum fast: small tanh MLPs, normalized observations,
/// many envs with short rollouts, γ 0.95 (a swing-up horizon of ~20 steps is enough).
fn default_config() -> TrainConfig {
    let mut c = TrainConfig::default();
    c.runner.task = "pendulum".into();
    c.runner.save_interval = 50;
    let p = &mut c.ppo;
    p.num_steps_per_env = 32;
    p.num_learning_epochs = 8;
    p.desired_kl = 0.015;
    p.max_lr = 3e-3;
    p.num_mini_batches = 4;
    p.gamma = 0.95;
    p.lam = 0.95;
    p.entropy_coef = 0.0;
    p.learning_rate = 1e-3;
    p.init_noise_std = 1.0;
    p.actor_hidden_dims = vec![64, 64];
    p.critic_hidden_dims = vec![64, 64];
    p.activation = Activation::Tanh;
    p.empirical_normalization = true;
    p.timeout_bootstrap = TimeoutBootstrap::FinalObs;
    c
}

fn main() -> legged_rl::Result<()> {
    let args = Args::parse();

    if let Some(path) = &args.eval {
        let ck = Checkpoint::load(path)?;
        let mut cfg = TrainConfig::from_checkpoint(&ck)?;
        cfg.runner.num_envs = 1;
        let mut runner = Runner::new(cfg, |_| Pendulum::new())?;
        runner.restore(&ck)?;
        let returns = evaluate(&runner.ppo.policy, (0..100).map(|_| Pendulum::new()).collect(), args.seed + 1_000)?;
        let mean = returns.iter().sum::<f64>() / returns.len() as f64;
        let (min, max) = returns.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &r| (a.min(r), b.max(r)));
        println!("pendulum eval over {} episodes: mean {mean:.1}, min {min:.1}, max {max:.1}", returns.len());
        return Ok(());
    }

    let mut cfg = match &args.config {
        Some(p) => TrainConfig::from_toml_file(p)?,
        None => default_config(),
    };
    cfg.runner.seed = args.seed;
    cfg.runner.max_steps = Some(args.steps);
    cfg.runner.minutes = args.minutes;
    cfg.runner.num_envs = args.envs;
    cfg.runner.threads = args.threads;
    cfg.ppo.update_threads = args.threads;
    cfg.runner.out_dir = Some(args.out.clone());

    let mut runner = Runner::new(cfg, |_| Pendulum::new())?;
    let s = runner.learn()?;
    let dir = s.run_dir.as_ref().map_or(String::new(), |d| d.display().to_string());
    println!(
        "pendulum: mean return {:.1} after {} steps ({} iterations) in {:.1} s ({:.0} steps/s); run {dir}",
        s.mean_return, s.steps, s.iterations, s.wall_seconds, s.steps_per_s
    );
    Ok(())
}
