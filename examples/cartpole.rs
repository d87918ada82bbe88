//! Train PPO on CartPole-v1 from scratch, or evaluate a saved policy.
//!
//! ```text
//! cargo run --release --example cartpole                      # train (≈ 150k steps)
//! cargo run --release --example cartpole -- --eval runs/cartpole/<stamp>/checkpoints/model_<it>.safetensors
//! ```

mod common;

use clap::Parser;
use common::{Args, Defaults, evaluate_checkpoint};
use legged_rl::algos::{TimeoutBootstrap, TrainConfig};
use legged_rl::envs::classic::CartPole;
use legged_rl::nets::Activation;

/// Hyper-parameters that solve CartPole fast (after rl-zoo's): a Categorical head on small
/// tanh MLPs, 16 envs × 32 steps, γ 0.98, λ 0.8, many epochs on small minibatches.
fn default_config() -> TrainConfig {
    let mut c = TrainConfig::default();
    c.runner.task = "cartpole".into();
    c.runner.save_interval = 50;
    let p = &mut c.ppo;
    p.num_steps_per_env = 32;
    p.num_learning_epochs = 10;
    p.num_mini_batches = 2;
    p.gamma = 0.98;
    p.lam = 0.8;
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
        return evaluate_checkpoint(path, args.seed + 1_000, CartPole::new);
    }

    let cfg = args.train_config(default_config(), Defaults { steps: 150_000, minutes: None, envs: 16, threads: 1 })?;
    common::train(&args, cfg, CartPole::new)
}
