//! Train PPO on Pendulum-v1 from scratch, or evaluate a saved policy.
//!
//! ```text
//! cargo run --release --example pendulum                      # train (≈ 500k steps)
//! cargo run --release --example pendulum -- --eval runs/pendulum/<stamp>/checkpoints/model_<it>.safetensors
//! ```

mod common;

use clap::Parser;
use common::{Args, Defaults, evaluate_checkpoint};
use legged_rl::algos::{TimeoutBootstrap, TrainConfig};
use legged_rl::envs::classic::Pendulum;
use legged_rl::nets::Activation;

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

fn main() -> std::process::ExitCode {
    common::report(run(Args::parse()))
}

fn run(args: Args) -> legged_rl::Result<()> {
    if let Some(path) = &args.eval {
        return evaluate_checkpoint(path, args.seed + 1_000, Pendulum::new);
    }

    let cfg = args.train_config(default_config(), Defaults { steps: 500_000, minutes: None, envs: 64, threads: 1 })?;
    common::train(&args, cfg, Pendulum::new)
}
