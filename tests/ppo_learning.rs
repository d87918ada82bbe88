//! Learning tests (run in release: `cargo test --release --test ppo_learning`). Fixed seeds,
//! small budgets; each stops as soon as it reaches its threshold.

use legged_rl::algos::{InferScratch, Runner, TimeoutBootstrap, TrainConfig};
use legged_rl::envs::classic::{CartPole, Pendulum};
use legged_rl::envs::{Env, Space, Step};
use legged_rl::nets::Activation;

fn small_tanh(c: &mut TrainConfig) {
    c.runner.progress = false;
    c.ppo.actor_hidden_dims = vec![64, 64];
    c.ppo.critic_hidden_dims = vec![64, 64];
    c.ppo.activation = Activation::Tanh;
    c.ppo.empirical_normalization = true;
    c.ppo.entropy_coef = 0.0;
}

#[test]
fn pendulum_reaches_minus_250_within_500k_steps() {
    let mut c = TrainConfig::default();
    small_tanh(&mut c);
    c.runner.num_envs = 64;
    c.runner.max_steps = Some(500_000);
    c.runner.stop_at_return = Some(-250.0);
    c.ppo.num_steps_per_env = 32;
    c.ppo.num_learning_epochs = 8;
    c.ppo.desired_kl = 0.015;
    c.ppo.gamma = 0.95;
    c.ppo.max_lr = 3e-3;
    let mut r = Runner::new(c, |_| Pendulum::new()).unwrap();
    let s = r.learn().unwrap();
    eprintln!("pendulum: {s:?}");
    assert!(s.mean_return >= -250.0 && s.steps <= 500_000, "{s:?}");
}

/// CartPole's recipe: stops at a return of 475 or after `max_steps`.
fn cartpole_config(max_steps: u64) -> TrainConfig {
    let mut c = TrainConfig::default();
    small_tanh(&mut c);
    c.runner.num_envs = 16;
    c.runner.max_steps = Some(max_steps);
    c.runner.stop_at_return = Some(475.0);
    c.ppo.num_steps_per_env = 32;
    c.ppo.num_learning_epochs = 10;
    c.ppo.num_mini_batches = 2;
    c.ppo.gamma = 0.98;
    c.ppo.lam = 0.8;
    c
}

#[test]
fn cartpole_reaches_475_within_150k_steps() {
    let c = cartpole_config(150_000);
    let mut r = Runner::new(c, |_| CartPole::new()).unwrap();
    let s = r.learn().unwrap();
    eprintln!("cartpole: {s:?}");
    assert!(s.mean_return >= 475.0 && s.steps <= 150_000, "{s:?}");
}

/// The recurrent path (an LSTM before actor and critic, truncated BPTT over the stored
/// sequences from the rollout's states) learns CartPole as the feed-forward one does.
#[test]
fn recurrent_cartpole_reaches_475_within_300k_steps() {
    let mut c = cartpole_config(300_000);
    c.ppo.rnn_type = Some(legged_rl::nets::RnnKind::Lstm);
    c.ppo.rnn_hidden_dim = 32;
    let mut r = Runner::new(c, |_| CartPole::new()).unwrap();
    let s = r.learn().unwrap();
    eprintln!("recurrent cartpole: {s:?}");
    assert!(s.mean_return >= 475.0 && s.steps <= 300_000, "{s:?}");
}

/// Reward 1 forever, cut by a 20-step time limit: the true value is 1/(1 − γ) = 50.
struct Forever(usize);
impl Env for Forever {
    fn observation_space(&self) -> Space {
        Space::uniform(1, 0.0, 2.0)
    }
    fn action_space(&self) -> Space {
        Space::uniform(1, -1.0, 1.0)
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(20)
    }
    fn reset_into(&mut self, _: Option<u64>, obs: &mut [f32]) {
        self.0 = 0;
        obs[0] = 1.0;
    }
    fn step_into(&mut self, _: &[f32], obs: &mut [f32], _: &mut [f32]) -> Step {
        self.0 += 1;
        obs[0] = 1.0;
        Step { reward: 1.0, truncated: self.0 >= 20, ..Default::default() }
    }
}

fn trained_value(bootstrap: TimeoutBootstrap) -> f32 {
    let mut c = TrainConfig::default();
    c.runner.progress = false;
    c.runner.num_envs = 8;
    c.runner.max_iterations = Some(400);
    c.runner.save_interval = 1000;
    c.ppo.num_steps_per_env = 32;
    c.ppo.gamma = 0.98;
    c.ppo.actor_hidden_dims = vec![8];
    c.ppo.critic_hidden_dims = vec![16];
    c.ppo.use_clipped_value_loss = false;
    c.ppo.schedule = legged_rl::algos::Schedule::Fixed;
    c.ppo.learning_rate = 1e-2;
    c.ppo.timeout_bootstrap = bootstrap;
    let mut r = Runner::new(c, |_| Forever(0)).unwrap();
    r.learn().unwrap();
    r.ppo.policy.critic_infer(&[1.0], 1, &mut [], &mut InferScratch::default()).unwrap()[0]
}

/// SB3's `test_infinite_horizon` (pitfall P11): bootstrapping time-outs from the final
/// observation learns V(s₀) ≈ 50; treating time-outs as terminals learns a clearly wrong,
/// much smaller value.
#[test]
fn infinite_horizon_value_needs_timeout_bootstrapping() {
    let good = trained_value(TimeoutBootstrap::FinalObs);
    let bad = trained_value(TimeoutBootstrap::None);
    eprintln!("V(s0): bootstrapped {good}, time-outs as terminals {bad}");
    assert!((good - 50.0).abs() < 1.0, "bootstrapped value {good}, expected 50 ± 1");
    assert!(bad < 20.0, "time-outs as terminals should give a clearly wrong value, got {bad}");
}
