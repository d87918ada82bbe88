//! What the locomotion learning tests share.

use legged_rl::algos::TrainConfig;

/// The short-run PPO config of the locomotion learning tests: 64 envs on 2 threads, 24 steps
/// per env, [128, 128, 128] actor and critic, 2 update threads, no progress bar, no periodic
/// checkpoints; the rest `TrainConfig::default()`.
pub fn short_run(task: &str) -> TrainConfig {
    let mut c = TrainConfig::default();
    c.runner.task = task.into();
    c.runner.num_envs = 64;
    c.runner.threads = 2;
    c.runner.progress = false;
    c.runner.save_interval = 1000;
    c.ppo.update_threads = 2;
    c.ppo.num_steps_per_env = 24;
    c.ppo.actor_hidden_dims = vec![128, 128, 128];
    c.ppo.critic_hidden_dims = vec![128, 128, 128];
    c
}
