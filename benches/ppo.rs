//! `cargo bench --bench ppo`: end-to-end PPO speed, one JSON object per line.
//! `cargo bench --bench ppo -- NAME` runs only the figures whose name contains NAME.

use legged_rl::algos::{ActionKind, Ppo, PpoConfig, Runner, TrainConfig};
use legged_rl::envs::classic::Pendulum;
use legged_rl::nets::Activation;
use rand::{Rng, SeedableRng};
use std::time::Instant;

fn line(bench: &str, value: f64, unit: &str, extra: &str) {
    let v = if value.is_finite() { format!("{value:.3}") } else { "null".into() };
    println!("{{\"bench\": \"{bench}\", \"value\": {v}, \"unit\": \"{unit}\"{extra}}}");
}

fn wanted(name: &str) -> bool {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    args.is_empty() || args.iter().any(|a| name.contains(a.as_str()))
}

/// The `examples/pendulum.rs` recipe.
fn pendulum_config(threads: usize) -> TrainConfig {
    let mut c = TrainConfig::default();
    c.runner.progress = false;
    c.runner.num_envs = 64;
    c.runner.threads = threads;
    c.ppo.update_threads = threads;
    c.ppo.num_steps_per_env = 32;
    c.ppo.num_learning_epochs = 8;
    c.ppo.desired_kl = 0.015;
    c.ppo.gamma = 0.95;
    c.ppo.max_lr = 3e-3;
    c.ppo.entropy_coef = 0.0;
    c.ppo.actor_hidden_dims = vec![64, 64];
    c.ppo.critic_hidden_dims = vec![64, 64];
    c.ppo.activation = Activation::Tanh;
    c.ppo.empirical_normalization = true;
    c
}

fn main() {
    if wanted("pendulum_steps_per_s") {
        for threads in [1, 2] {
            let mut c = pendulum_config(threads);
            c.runner.max_steps = Some(200_000);
            let mut r = Runner::new(c, |_| Pendulum::new()).unwrap();
            let s = r.learn().unwrap();
            line(
                "pendulum_steps_per_s",
                s.steps_per_s,
                "steps/s",
                &format!(", \"threads\": {threads}, \"steps\": {}, \"envs\": 64, \"sb3\": 1743", s.steps),
            );
        }
    }
    if wanted("pendulum_seconds_to_minus_250") {
        let mut c = pendulum_config(1);
        c.runner.max_steps = Some(500_000);
        c.runner.stop_at_return = Some(-250.0);
        let mut r = Runner::new(c, |_| Pendulum::new()).unwrap();
        let s = r.learn().unwrap();
        let secs = s.seconds_to_target.unwrap_or(f64::NAN);
        line(
            "pendulum_seconds_to_minus_250",
            secs,
            "s",
            &format!(", \"steps\": {}, \"mean_return\": {:.1}, \"threads\": 1", s.steps, s.mean_return),
        );
    }
    if wanted("ppo_update_samples_per_s") {
        // 4096 envs × 24 steps, actor and critic 48 → [512, 256, 128] → 12 / 1, ELU,
        // 5 epochs × 4 minibatches of 24 576.
        let (n, t, od, ad) = (4096, 24, 48, 12);
        for threads in [1, 2] {
            let cfg = PpoConfig {
                actor_hidden_dims: vec![512, 256, 128],
                critic_hidden_dims: vec![512, 256, 128],
                update_threads: threads,
                ..PpoConfig::default()
            };
            let mut ppo = Ppo::new(cfg, od, None, ActionKind::Continuous(ad), n, 0).unwrap();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let mut times = Vec::new();
            for _ in 0..3 {
                for _ in 0..t {
                    let obs: Vec<f32> = (0..n * od).map(|_| rng.random::<f32>() - 0.5).collect();
                    ppo.act(&obs, None).unwrap();
                    let rew: Vec<f32> = (0..n).map(|_| rng.random::<f32>()).collect();
                    let done: Vec<bool> = (0..n).map(|_| rng.random::<f32>() < 0.02).collect();
                    ppo.process_env_step(&rew, &done, &vec![false; n], &[]).unwrap();
                }
                let last: Vec<f32> = (0..n * od).map(|_| rng.random::<f32>() - 0.5).collect();
                ppo.compute_returns(&last).unwrap();
                let s = Instant::now();
                ppo.update().unwrap();
                times.push(s.elapsed().as_secs_f64());
            }
            times.sort_by(|a, b| a.partial_cmp(b).unwrap());
            let samples = (n * t * 5) as f64;
            line(
                "ppo_update_samples_per_s",
                samples / times[1],
                "samples/s",
                &format!(
                    ", \"threads\": {threads}, \"update_s\": {:.3}, \"batch\": \"4096x24\", \"net\": \"48-512-256-128-12\", \"epochs\": 5, \"minibatches\": 4",
                    times[1]
                ),
            );
        }
    }
}
