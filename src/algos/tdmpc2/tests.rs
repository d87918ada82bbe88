use super::*;
use crate::envs::classic::Pendulum;
use crate::envs::{Env, Space, Step};

fn tiny() -> TdMpc2Config {
    TdMpc2Config {
        latent_dim: 16,
        mlp_dim: 32,
        enc_dim: 32,
        num_samples: 64,
        num_elites: 8,
        num_pi_trajs: 4,
        iterations: 3,
        batch_size: 32,
        seed_steps: Some(200),
        buffer_size: 20_000,
        ..TdMpc2Config::default()
    }
}

#[test]
fn tdmpc2_two_hot_encodes_and_decodes_in_symlog_space() {
    for x in [0.0f32, 0.3, -0.3, 1.5, -3.0, 40.0, 1000.0] {
        assert!((symexp(symlog(x)) - x).abs() <= 1e-4 * x.abs().max(1.0), "symexp ∘ symlog at {x}");
    }
    let bins = Bins { num_bins: 101, vmin: -10.0, vmax: 10.0 };
    assert!((bins.size() - 0.2).abs() < 1e-6);
    let mut th = vec![0.0; 101];
    for x in [0.0f32, 0.7, -2.5, 13.0, -400.0] {
        bins.two_hot_into(x, &mut th);
        assert!((th.iter().sum::<f32>() - 1.0).abs() < 1e-6);
        assert!(th.iter().filter(|&&w| w > 0.0).count() <= 2, "two hot at most");
        let mean: f32 = th.iter().enumerate().map(|(i, w)| w * (-10.0 + 0.2 * i as f32)).sum();
        assert!((mean - symlog(x)).abs() < 1e-5, "the weights average to symlog({x})");
        // logits that put (almost) all mass as the two-hot does decode back to x
        let logits: Vec<f32> = th.iter().map(|&w| if w > 0.0 { w.ln() } else { -1e4 }).collect();
        assert!((bins.decode(&logits) - x).abs() <= 1e-3 * x.abs().max(1.0), "decode at {x}: {}", bins.decode(&logits));
    }
    // beyond the range: clamped to the last bin
    bins.two_hot_into(1e9, &mut th);
    assert_eq!(th[100], 1.0);
    // uniform logits decode to symexp(0) = 0
    assert!(bins.decode(&[0.0; 101]).abs() < 1e-5);
}

#[test]
fn tdmpc2_discount_percentile_and_running_scale() {
    assert!((discount_heuristic(200) - 0.975).abs() < 1e-12);
    assert_eq!(discount_heuristic(1000), 0.995);
    assert_eq!(discount_heuristic(10), 0.95);
    let x: Vec<f32> = (0..=100).map(|i| i as f32).collect();
    assert_eq!(math::percentile(&x, 5.0), 5.0);
    assert_eq!(math::percentile(&x, 95.0), 95.0);
    assert!((math::percentile(&[0.0, 10.0], 25.0) - 2.5).abs() < 1e-6, "linear interpolation");
    let mut s = RunningScale::new(0.01);
    s.update(&x); // range 90
    assert!((s.value - (1.0 + 0.01 * 89.0)).abs() < 1e-5);
    let mut s = RunningScale::new(0.5);
    s.update(&[0.1, 0.2, 0.3]); // range below 1 → 1
    assert_eq!(s.value, 1.0);
}

#[test]
fn tdmpc2_config_errors_name_the_field() {
    for (cfg, field) in [
        (TdMpc2Config { latent_dim: 20, ..tiny() }, "tdmpc2.latent_dim"),
        (TdMpc2Config { num_q: 1, ..tiny() }, "tdmpc2.num_q"),
        (TdMpc2Config { num_samples: 4, ..tiny() }, "tdmpc2.num_samples"),
        (TdMpc2Config { lr: -1.0, ..tiny() }, "tdmpc2.lr"),
        (TdMpc2Config { discount: Some(1.5), ..tiny() }, "tdmpc2.discount"),
        (TdMpc2Config { horizon: 0, ..tiny() }, "tdmpc2.horizon"),
    ] {
        match cfg.validate() {
            Err(crate::Error::Config { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        }
    }
    let e = toml::from_str::<TdMpc2Config>("latent_dimm = 3").unwrap_err();
    assert!(e.to_string().contains("latent_dimm"), "{e}");
    // the 1 M config: about a million parameters for a Go2-sized problem (48 obs, 12 actions)
    let a = TdMpc2::new(TdMpc2Config::default(), 48, 12, Some(1000), 0).unwrap();
    let p = a.num_params();
    assert!((700_000..1_400_000).contains(&p), "{p} parameters");
    assert_eq!(a.discount, 0.995);
}

#[test]
fn tdmpc2_replay_windows_stay_inside_one_episode() {
    // env 0: episodes of 3 transitions; obs = global step index, so windows are checkable
    let mut b = ReplayBuffer::new(2, 40, 1, 1);
    for t in 0..30 {
        let done = t % 3 == 2;
        b.push(0, &[t as f32], &[t as f32], t as f32, done && t % 2 == 0, done, &[t as f32 + 0.5]);
        b.push(1, &[100.0 + t as f32], &[0.0], 0.0, false, false, &[100.5 + t as f32]);
    }
    assert_eq!(b.len(), 40, "each ring holds 20");
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let s = b.sample(200, 3, &mut rng).unwrap();
    for i in 0..200 {
        let a0 = s.action[i];
        if s.obs[i] >= 100.0 {
            continue;
        }
        assert!(a0 >= 10.0, "only the newest 20 transitions are held");
        assert_eq!(a0 as usize % 3, 0, "a window of 3 starts an episode of 3");
        for t in 0..3 {
            assert_eq!(s.action[t * 200 + i], a0 + t as f32);
            assert_eq!(s.reward[t * 200 + i], a0 + t as f32);
            assert_eq!(s.obs[(t + 1) * 200 + i], a0 + t as f32 + 0.5, "obs[t+1] is the next observation of action t");
        }
        assert_eq!(s.terminated[2 * 200 + i], (a0 as usize + 2).is_multiple_of(2) as u8 as f32);
    }
    assert!(b.sample(4, 4, &mut rng).is_ok(), "env 1 has no episode ends");
    let mut only0 = ReplayBuffer::new(1, 40, 1, 1);
    for t in 0..30 {
        only0.push(0, &[t as f32], &[0.0], 0.0, false, t % 3 == 2, &[0.0]);
    }
    let e = only0.sample(4, 4, &mut rng).unwrap_err().to_string();
    assert!(e.contains("inside one episode"), "{e}");
    // save/load round trip, and a mismatched buffer is refused without change
    let mut ck = Checkpoint::new();
    b.save(&mut ck, "buf");
    let mut c = ReplayBuffer::new(2, 40, 1, 1);
    c.load(&ck, "buf").unwrap();
    assert_eq!(c, b);
    let mut d = ReplayBuffer::new(2, 40, 2, 1);
    let before = d.clone();
    assert!(d.load(&ck, "buf").is_err());
    assert_eq!(d, before);
}

/// A bandit with memory-free reward `1 − 4·(a − 0.5)²`, 10 steps per episode: the best
/// action is 0.5 at every step.
struct Bandit {
    t: usize,
}

impl Env for Bandit {
    fn observation_space(&self) -> Space {
        Space::uniform(2, -1.0, 1.0)
    }
    fn action_space(&self) -> Space {
        Space::uniform(1, -1.0, 1.0)
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(10)
    }
    fn reset_into(&mut self, _seed: Option<u64>, obs: &mut [f32]) {
        self.t = 0;
        obs.copy_from_slice(&[1.0, 0.0]);
    }
    fn step_into(&mut self, action: &[f32], obs: &mut [f32], _terms: &mut [f32]) -> Step {
        self.t += 1;
        obs.copy_from_slice(&[1.0, self.t as f32 / 10.0]);
        let d = action[0] - 0.5;
        Step { reward: 1.0 - 4.0 * d * d, terminated: false, truncated: self.t >= 10, failed: false }
    }
    fn save_state(&self) -> crate::Result<Option<Vec<u8>>> {
        crate::envs::state::encode(&self.t).map(Some)
    }
    fn load_state(&mut self, s: &[u8]) -> crate::Result<()> {
        self.t = crate::envs::state::decode(s, "Bandit")?;
        Ok(())
    }
}

#[test]
fn tdmpc2_plans_the_best_action_of_a_learned_reward() {
    let cfg = TdMpc2Config { seed_steps: Some(400), utd_ratio: 0.5, lr: 1e-3, ..tiny() };
    let mut tr = Trainer::new(cfg, (0..4).map(|_| Bandit { t: 0 }).collect(), 3, 1).unwrap();
    tr.train(1200, None, 100, 100_000).unwrap();
    // the reward model has the right shape: best near 0.5, worst at the edges
    let z = tr.agent.encode(&[1.0, 0.3]);
    let r: Vec<f32> = [-1.0f32, 0.0, 0.5, 1.0].iter().map(|&a| tr.agent.reward(&z, &[a])[0]).collect();
    assert!(r[2] > r[1] && r[2] > r[3] && r[1] > r[0] && (r[2] - 1.0).abs() < 0.2, "learned rewards at −1, 0, 0.5, 1: {r:?}");
    let obs = [1.0f32, 0.3];
    let mut acts = Vec::new();
    for _ in 0..20 {
        acts.push(tr.agent.plan(&obs, &[false], false)[0]);
    }
    let mean = acts.iter().sum::<f32>() / acts.len() as f32;
    assert!((mean - 0.5).abs() < 0.1, "planned actions {acts:?}");
    let r = evaluate_tdmpc2(&mut tr.agent, (0..4).map(|_| Bandit { t: 0 }).collect(), 9).unwrap();
    for ret in r {
        // MPPI acts with an elite drawn by score, whose spread after 3 iterations of 64
        // samples costs some reward; a constant action 0 would score 0, random actions −13.3
        assert!(ret > 8.0, "return {ret} of at most 10");
    }
}

#[test]
fn tdmpc2_updates_fit_a_fixed_batch() {
    let mut tr = Trainer::new(TdMpc2Config { lr: 1e-3, ..tiny() }, (0..2).map(|_| Pendulum::new()).collect(), 0, 1).unwrap();
    for _ in 0..90 {
        // the seed phase: random actions, no update yet
        tr.step().unwrap();
    }
    assert_eq!(tr.agent.updates, 0);
    let batch = tr.buffer.sample(64, 3, &mut ChaCha8Rng::seed_from_u64(5)).unwrap();
    let first = tr.agent.update(&batch).unwrap();
    let mut last = first.clone();
    for _ in 0..300 {
        last = tr.agent.update(&batch).unwrap();
    }
    // soft CE cannot go below the entropy of its two-hot targets (ρ-weighted as the loss is)
    let bins = tr.agent.bins.clone();
    let mut th = vec![0.0; bins.num_bins];
    let mut floor = 0.0;
    for (i, &r) in batch.reward.iter().enumerate() {
        bins.two_hot_into(r, &mut th);
        let ent: f32 = th.iter().filter(|&&p| p > 0.0).map(|&p| -p * p.ln()).sum();
        floor += 0.5f32.powi((i / 64) as i32) * ent / batch.reward.len() as f32;
    }
    let floor = floor as f64;
    assert!(
        last.reward_loss - floor < 0.2 * (first.reward_loss - floor),
        "reward loss {} → {} (floor {floor})",
        first.reward_loss,
        last.reward_loss
    );
    assert!(last.consistency_loss < first.consistency_loss, "consistency {} → {}", first.consistency_loss, last.consistency_loss);
    assert!(last.grad_norm.is_finite() && last.pi_loss.is_finite());
    // the targets moved toward the online Qs
    let d: f32 =
        tr.agent.target_qs[0].infer(&[0.1; 17], 1).iter().zip(tr.agent.model.qs[0].infer(&[0.1; 17], 1)).map(|(a, b)| (a - b).abs()).sum();
    assert!(d > 0.0 && d.is_finite());
}

#[test]
fn tdmpc2_resume_is_bit_identical_to_a_straight_run() {
    let cfg = TdMpc2Config { seed_steps: Some(100), ..tiny() };
    let make = || (0..2).map(|_| Pendulum::new().with_max_episode_steps(Some(50))).collect::<Vec<_>>();
    let mut straight = Trainer::new(cfg.clone(), make(), 7, 1).unwrap();
    straight.train(260, None, 50, 1000).unwrap();

    let mut first = Trainer::new(cfg.clone(), make(), 7, 1).unwrap();
    first.train(150, None, 50, 1000).unwrap();
    let ck = Checkpoint::from_bytes(&first.checkpoint(1.0).unwrap().to_bytes().unwrap()).unwrap();
    let mut resumed = Trainer::new(cfg.clone(), make(), 7, 2).unwrap();
    resumed.restore(&ck).unwrap();
    resumed.train(260, None, 50, 1000).unwrap();

    assert_eq!(resumed.steps, straight.steps);
    assert_eq!(resumed.agent.updates, straight.agent.updates);
    assert_eq!(resumed.agent.model.named_tensors(), straight.agent.model.named_tensors(), "world model");
    assert_eq!(resumed.agent.pi.named_tensors(), straight.agent.pi.named_tensors(), "policy");
    assert_eq!(resumed.buffer, straight.buffer);
    assert_eq!(resumed.venv.obs(), straight.venv.obs());

    // another config is refused
    let mut other = Trainer::new(TdMpc2Config { horizon: 4, ..cfg }, make(), 7, 1).unwrap();
    assert!(other.restore(&ck).is_err());
}

#[test]
fn tdmpc2_learns_pendulum_swing_up() {
    // fixed seed; random actions score about −1200 on Pendulum, a swing-up policy above −400
    let mut tr = Trainer::new(TdMpc2Config::small(), (0..4).map(|_| Pendulum::new()).collect(), 0, 1).unwrap();
    let s = tr.train(8000, None, 1000, 1_000_000).unwrap();
    let r = evaluate_tdmpc2(&mut tr.agent, (0..8).map(|_| Pendulum::new()).collect(), 100).unwrap();
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    eprintln!("tdmpc2 pendulum: train mean return {:.1}, eval {mean:.1} {r:?}", s.mean_return);
    assert!(mean > -400.0, "eval return {mean:.1}: {r:?}");
}

#[test]
fn tdmpc2_simnorm_inference_matches_the_tape_and_sums_to_one_per_group() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let net = NormedMlp::new(5, &[12], 16, Head::SimNorm(8), false, &mut rng);
    let x: Vec<f32> = (0..3 * 5).map(|_| rng.random_range(-2.0f32..2.0)).collect();
    let fast = net.infer(&x, 3);
    let mut tape: crate::nets::Tape<f32> = crate::nets::Tape::new();
    let v = tape.constant(crate::nets::Tensor::new(&[3, 5], x).unwrap());
    let y = net.forward(&mut tape, v, false, None).unwrap();
    for (a, b) in fast.iter().zip(tape.value(y).data()) {
        assert!((a - b).abs() < 1e-6, "{a} vs {b}");
    }
    for g in fast.chunks_exact(8) {
        assert!((g.iter().sum::<f32>() - 1.0).abs() < 1e-5 && g.iter().all(|&p| p > 0.0));
    }
}

/// The episodic variant (termination head, no bootstrap past a fall) on CartPole with a
/// continuous force: random actions hold the pole ≈ 20 steps; measured on seed 0: eval 431.8
/// over 4 episodes, ≈ 50 s on 2 cores (over 8 episodes 415.4; after 2000 / 2500 steps 318 / 114:
/// not yet stable before 3000).
#[test]
fn tdmpc2_learns_continuous_cartpole_with_terminations() {
    use crate::envs::classic::CartPole;
    let cfg = TdMpc2Config { seed_steps: Some(500), episodic: true, ..TdMpc2Config::small() };
    let mut tr = Trainer::new(cfg, (0..4).map(|_| CartPole::continuous()).collect(), 0, 1).unwrap();
    let s = tr.train(CARTPOLE_STEPS, None, 500, 1_000_000).unwrap();
    let r = evaluate_tdmpc2(&mut tr.agent, (0..4).map(|_| CartPole::continuous()).collect(), 100).unwrap();
    let mean = r.iter().sum::<f64>() / r.len() as f64;
    eprintln!("tdmpc2 cartpole: train mean return {:.1} ({} episodes), eval {mean:.1} {r:?}", s.mean_return, s.episodes);
    assert!(mean > 300.0, "eval return {mean:.1}: {r:?}");
}

const CARTPOLE_STEPS: u64 = 3000;
