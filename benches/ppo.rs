//! `cargo bench --bench ppo`: end-to-end PPO speed, one JSON object per line.
//! `cargo bench --bench ppo -- NAME` runs only the figures whose name contains NAME.

use legged_rl::algos::{ActionKind, AmpConfig, Ppo, PpoConfig, Runner, TimeoutBootstrap, TrainConfig};
use legged_rl::envs::classic::Pendulum;
use legged_rl::envs::tasks::walk::{WalkConfig, WalkEnv};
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

/// Median wall time of an iteration (collection + update) of the walk recipe, 256 envs × 24
/// steps on 2 threads, with an optional AMP discriminator of the given widths.
fn walk_iteration_s(disc: Option<Vec<usize>>) -> (f64, f64, f64) {
    let mut c = TrainConfig::default();
    c.runner.progress = false;
    c.runner.num_envs = 256;
    c.runner.threads = 2;
    c.runner.save_interval = 1000;
    c.ppo.update_threads = 2;
    c.ppo.num_steps_per_env = 24;
    c.ppo.actor_hidden_dims = vec![128, 128, 128];
    c.ppo.critic_hidden_dims = vec![128, 128, 128];
    c.ppo.activation = Activation::Elu;
    c.ppo.timeout_bootstrap = TimeoutBootstrap::FinalObs;
    let amp = disc.is_some();
    c.amp = disc.map(|h| AmpConfig { disc_hidden: h, num_preload_transitions: 20_000, ..AmpConfig::default() });
    let mut r = Runner::new(c, |i| WalkEnv::with_index(WalkConfig::default(), i).unwrap()).unwrap();
    if amp {
        // any finite pairs do for timing: the cost does not depend on the values
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
        let w = 2 * r.env.amp_obs_dim();
        r = r.with_amp_expert((0..20_000 * w).map(|_| rng.random::<f32>() - 0.5).collect()).unwrap();
    }
    r.iterate(Instant::now()).unwrap(); // warm-up: buffers, replay buffer filled once
    let mut coll = Vec::new();
    let mut upd = Vec::new();
    for _ in 0..3 {
        let t0 = Instant::now();
        r.collect().unwrap();
        let t1 = Instant::now();
        let amp = &mut r.amp;
        r.ppo
            .update_with(&mut |lr| match amp {
                Some(a) => a.update_minibatch(lr),
                None => Ok(()),
            })
            .unwrap();
        r.iteration += 1;
        coll.push((t1 - t0).as_secs_f64());
        upd.push(t1.elapsed().as_secs_f64());
    }
    coll.sort_by(|a, b| a.partial_cmp(b).unwrap());
    upd.sort_by(|a, b| a.partial_cmp(b).unwrap());
    (coll[1] + upd[1], coll[1], upd[1])
}

fn main() {
    if wanted("amp_iteration_overhead") {
        let (base, bc, bu) = walk_iteration_s(None);
        line("walk_iteration_s", base, "s", &format!(", \"collection_s\": {bc:.3}, \"update_s\": {bu:.3}, \"envs\": 256, \"threads\": 2"));
        for disc in [vec![1024, 512], vec![256, 128]] {
            let (t, c, u) = walk_iteration_s(Some(disc.clone()));
            line(
                "amp_iteration_overhead",
                (t - base) / base,
                "fraction",
                &format!(
                    ", \"disc_hidden\": \"{disc:?}\", \"iteration_s\": {t:.3}, \"collection_s\": {c:.3}, \"update_s\": {u:.3}, \"ppo_iteration_s\": {base:.3}, \"goal\": 0.3"
                ),
            );
        }
    }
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
