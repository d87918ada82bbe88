//! Tests of the AMP pieces: reward formula, replay buffer, gradient penalty, terminal
//! transitions, the discriminator learning to separate, and exact resume of an AMP run.

use super::*;
use crate::algos::{Runner, TrainConfig};
use crate::envs::{Env, Space, Step, VecEnv};
use crate::nets::Module;

#[test]
fn style_reward_formula() {
    assert_eq!(style_reward(1.0), 1.0, "expert target");
    assert_eq!(style_reward(-1.0), 0.0, "policy target");
    assert_eq!(style_reward(0.0), 0.75);
    assert_eq!(style_reward(2.0), 0.75, "symmetric about 1");
    assert_eq!(style_reward(3.0), 0.0);
    assert_eq!(style_reward(-5.0), 0.0, "clamped at 0");
}

#[test]
fn replay_buffer_wraps_around_and_keeps_the_newest_rows() {
    let mut b = ReplayBuffer::new(2, 3);
    for k in 0..5 {
        b.push(&[k as f32, -(k as f32)]);
    }
    assert_eq!(b.len(), 3);
    // rows 3 and 4 overwrote slots 0 and 1; slot 2 still holds row 2
    assert_eq!(b.row(0), &[3.0, -3.0]);
    assert_eq!(b.row(1), &[4.0, -4.0]);
    assert_eq!(b.row(2), &[2.0, -2.0]);
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut out = Vec::new();
    b.sample_into(50, &mut rng, &mut out);
    assert!(out.chunks(2).all(|r| [2.0, 3.0, 4.0].contains(&r[0]) && r[1] == -r[0]), "only held rows are sampled");
    b.clear();
    assert!(b.is_empty());
    b.push(&[9.0, 9.0]);
    assert_eq!((b.len(), b.row(0)), (1, &[9.0f32, 9.0][..]));
}

fn small_cfg() -> AmpConfig {
    AmpConfig { disc_hidden: vec![32, 16], num_preload_transitions: 64, replay_buffer_size: 256, ..AmpConfig::default() }
}

/// `λ·mean‖∇ₓD‖²` on a batch, through `grad_graph`, as `step_on` computes it.
fn grad_penalty(d: &Discriminator, x: &[f32], rows: usize, lambda: f32) -> (f32, Vec<f32>, crate::nets::Grads<f32>) {
    let mut t = Tape::<f32>::new();
    let xv = t.leaf(Tensor::new(&[rows, x.len() / rows], x.to_vec()).unwrap());
    let dv = d.forward(&mut t, xv).unwrap();
    let s = t.sum(dv);
    let g = t.grad_graph(s, &[xv]).unwrap()[0];
    let gx = t.value(g).data().to_vec();
    let g2 = t.square(g);
    let r = t.sum_axis(g2, 1, false).unwrap();
    let m = t.mean(r);
    let gp = t.mul_scalar(m, lambda);
    let grads = t.backward(gp).unwrap();
    (t.value(gp).data()[0], gx, grads)
}

/// The input gradient matches central differences of D, and the gradient penalty's
/// parameter gradient (second order) matches central differences of the penalty itself,
/// i.e. finite differences of the first-order gradient.
#[test]
fn gradient_penalty_matches_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let cfg = AmpConfig { disc_hidden: vec![8, 6], disc_activation: Activation::Tanh, ..AmpConfig::default() };
    let mut d = Discriminator::new(2, &cfg, &mut rng).unwrap();
    let rows = 3;
    let x: Vec<f32> = (0..rows * 4).map(|i| ((i as f32) * 0.37).sin()).collect();
    let (_, gx, grads) = grad_penalty(&d, &x, rows, 10.0);
    let mut scratch = MlpScratch::default();
    let mut dsum = |d: &Discriminator, x: &[f32]| {
        let mut out = vec![0.0; rows];
        d.infer(x, rows, &mut scratch, &mut out).unwrap();
        out.iter().map(|&v| v as f64).sum::<f64>()
    };
    let h = 1e-2f32;
    for k in 0..x.len() {
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[k] += h;
        xm[k] -= h;
        let num = (dsum(&d, &xp) - dsum(&d, &xm)) / (2.0 * h as f64);
        assert!((num - gx[k] as f64).abs() < 2e-3 + 2e-2 * num.abs(), "∂D/∂x[{k}]: tape {} vs numeric {num}", gx[k]);
    }
    // second order: perturb a few trunk weights and the head weights
    let mut names = Vec::new();
    d.visit("", &mut |n, _| names.push(n.to_string()));
    let mut checked = 0;
    for name in names {
        let mut analytic = None;
        d.visit("", &mut |n, p| {
            if n == name {
                analytic = grads.param(p).map(|g| g.data().to_vec());
            }
        });
        let analytic = analytic.unwrap_or_default();
        for k in [0usize, 3] {
            let perturbed = |d: &mut Discriminator, delta: f32| {
                d.visit_mut("", &mut |n, p| {
                    if n == name && k < p.value.len() {
                        p.value.data_mut()[k] += delta;
                    }
                });
            };
            if analytic.len() <= k {
                continue;
            }
            perturbed(&mut d, h);
            let up = grad_penalty(&d, &x, rows, 10.0).0 as f64;
            perturbed(&mut d, -2.0 * h);
            let down = grad_penalty(&d, &x, rows, 10.0).0 as f64;
            perturbed(&mut d, h);
            let num = (up - down) / (2.0 * h as f64);
            let a = analytic[k] as f64;
            assert!((num - a).abs() < 5e-3 + 3e-2 * num.abs(), "∂GP/∂{name}[{k}]: tape {a} vs numeric {num}");
            checked += 1;
        }
    }
    assert!(checked >= 8, "checked {checked} entries");
}

/// The AMP observation of a toy env: a point mass on a line, `[x, v]`; actions accelerate
/// it; episodes last 10 steps; the reward is `−x²`.
struct Point {
    x: f32,
    v: f32,
    t: usize,
}

impl Env for Point {
    fn observation_space(&self) -> Space {
        Space::uniform(2, -10.0, 10.0)
    }
    fn action_space(&self) -> Space {
        Space::uniform(1, -1.0, 1.0)
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(10)
    }
    fn reset_into(&mut self, _: Option<u64>, obs: &mut [f32]) {
        (self.x, self.v, self.t) = (0.5, 0.0, 0);
        obs.copy_from_slice(&[self.x, self.v]);
    }
    fn step_into(&mut self, a: &[f32], obs: &mut [f32], _: &mut [f32]) -> Step {
        self.v += 0.1 * a[0];
        self.x += 0.1 * self.v;
        self.t += 1;
        obs.copy_from_slice(&[self.x, self.v]);
        Step { reward: -self.x * self.x, terminated: false, truncated: self.t >= 10, failed: false }
    }
    fn amp_obs_dim(&self) -> usize {
        2
    }
    fn amp_obs_into(&self, out: &mut [f32]) {
        out.copy_from_slice(&[self.x, self.t as f32]);
    }
    fn control_dt(&self) -> Option<f64> {
        Some(0.1)
    }
}

/// `s'` of the step that ends an episode is its terminal state, read before the reset; the
/// next step starts from the new episode's first state.
#[test]
fn terminal_amp_states_are_kept_at_resets() {
    let mut v = VecEnv::new(vec![Point { x: 0.0, v: 0.0, t: 0 }], 0, 1).unwrap();
    assert!(v.amp_obs().is_empty(), "off until enabled");
    v.enable_amp().unwrap();
    assert_eq!(v.amp_obs(), &[0.5, 0.0]);
    for step in 1..=10 {
        v.step(&[0.0]).unwrap();
        let (s, s_next) = v.amp_transitions();
        assert_eq!((s[1], s_next[1]), ((step - 1) as f32, step as f32), "step {step}");
    }
    assert!(v.has_final()[0]);
    assert_eq!(v.amp_obs(), &[0.5, 0.0], "after the auto-reset the current AMP state is the first of the next episode");
    v.step(&[0.0]).unwrap();
    assert_eq!(v.amp_transitions().0[1], 0.0, "the next transition starts from the reset state");
}

/// Expert transitions of a 2-D state that moves on the unit circle by a fixed angle per
/// step; "random" transitions are uniform noise. The discriminator learns to tell them
/// apart and the style reward follows.
#[test]
fn discriminator_separates_expert_from_random_transitions() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let expert_pair = |rng: &mut ChaCha8Rng| {
        let th: f32 = rng.random_range(0.0..std::f32::consts::TAU);
        [th.cos(), th.sin(), (th + 0.3).cos(), (th + 0.3).sin()]
    };
    let expert: Vec<f32> = (0..512).flat_map(|_| expert_pair(&mut rng)).collect();
    let mut amp = Amp::new(small_cfg(), 2, 0.02, expert, 64, 1, 1).unwrap();
    let random = |rng: &mut ChaCha8Rng, n: usize| -> Vec<f32> { (0..n * 2).map(|_| rng.random_range(-1.5..1.5)).collect() };
    for _ in 0..4 {
        let (s, s2) = (random(&mut rng, 64), random(&mut rng, 64));
        amp.record(&s, &s2, &[true; 64]);
    }
    for _ in 0..600 {
        amp.update_minibatch(1e-3).unwrap();
    }
    let st = amp.take_stats();
    assert!(st.loss.is_finite() && st.grad_penalty >= 0.0);
    // fresh samples of both kinds
    let (mut es, mut en) = (Vec::new(), Vec::new());
    for _ in 0..200 {
        let p = expert_pair(&mut rng);
        es.extend_from_slice(&p[..2]);
        en.extend_from_slice(&p[2..]);
    }
    let (rs, rn) = (random(&mut rng, 200), random(&mut rng, 200));
    let (mut de, mut dr) = (vec![0.0; 200], vec![0.0; 200]);
    amp.scores(&es, &en, &mut de).unwrap();
    amp.scores(&rs, &rn, &mut dr).unwrap();
    let mean = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
    let (me, mr) = (mean(&de), mean(&dr));
    // λ = 10 holds D near ±0.25 here (the penalty's equilibrium for points ~0.5 normalized
    // units off the expert manifold); the signs and the gap are what separation means
    assert!(me > 0.15 && mr < -0.15 && me - mr > 0.4, "D(expert) {me}, D(random) {mr}");
    let (mut re, mut rr) = (vec![0.0; 200], vec![0.0; 200]);
    amp.rewards(&es, &en, &[true; 200], &mut re).unwrap();
    amp.rewards(&rs, &rn, &[true; 200], &mut rr).unwrap();
    assert!(mean(&re) > 1.25 * mean(&rr), "style reward expert {} vs random {}", mean(&re), mean(&rr));
}

#[test]
fn bad_inputs_are_errors_naming_the_field() {
    let e = AmpConfig { task_reward_lerp: 1.5, ..AmpConfig::default() }.validate().unwrap_err().to_string();
    assert!(e.contains("amp.task_reward_lerp"), "{e}");
    let e = AmpConfig { disc_hidden: vec![], ..AmpConfig::default() }.validate().unwrap_err().to_string();
    assert!(e.contains("amp.disc_hidden"), "{e}");
    assert!(Amp::new(small_cfg(), 2, 0.02, vec![0.0; 7], 8, 1, 0).is_err(), "expert rows must be 2·A wide");
    let e = Amp::new(small_cfg(), 2, 0.02, vec![0.0, 1.0, f32::NAN, 0.0], 8, 1, 0).err().unwrap().to_string();
    assert!(e.contains("expert pair 0, element 2"), "{e}");
}

fn amp_run_config(iterations: usize) -> TrainConfig {
    let mut c = TrainConfig::default();
    c.runner.num_envs = 4;
    c.runner.save_interval = 2;
    c.runner.progress = false;
    c.runner.max_iterations = Some(iterations);
    c.ppo.num_steps_per_env = 10;
    c.ppo.num_mini_batches = 2;
    c.ppo.actor_hidden_dims = vec![8];
    c.ppo.critic_hidden_dims = vec![8];
    c.amp = Some(small_cfg());
    c
}

fn point_expert() -> Vec<f32> {
    (0..64).flat_map(|k| [0.5 - 0.01 * k as f32, (k % 10) as f32, 0.49 - 0.01 * k as f32, (k % 10 + 1) as f32]).collect()
}

fn disc_bits(r: &Runner<Point>) -> Vec<u32> {
    let mut v = Vec::new();
    r.amp.as_ref().unwrap().disc.visit("", &mut |_, p| v.extend(p.value.data().iter().map(|x| x.to_bits())));
    v
}

/// Training N + M iterations straight equals N, save, load, M — discriminator included.
#[test]
fn amp_resume_is_bit_identical_to_a_straight_run() {
    let make = |_| Point { x: 0.0, v: 0.0, t: 0 };
    let mut a = Runner::new(amp_run_config(6), make).unwrap().with_amp_expert(point_expert()).unwrap();
    a.learn().unwrap();
    let st = a.last_amp_stats.clone().unwrap();
    assert!(st.style_reward > 0.0 && st.loss > 0.0, "{st:?}");
    let mut b = Runner::new(amp_run_config(4), make).unwrap().with_amp_expert(point_expert()).unwrap();
    b.learn().unwrap();
    let ck = b.checkpoint().unwrap();
    let mut r = Runner::new(amp_run_config(6), make).unwrap().with_amp_expert(point_expert()).unwrap();
    r.restore(&ck).unwrap();
    r.learn().unwrap();
    assert_eq!(r.iteration, 6);
    assert!(disc_bits(&r) == disc_bits(&a), "discriminator differs after resume");
    let pa: Vec<_> = a.ppo.policy.named_tensors().into_iter().map(|(n, t)| (n, t.data().to_vec())).collect();
    let pr: Vec<_> = r.ppo.policy.named_tensors().into_iter().map(|(n, t)| (n, t.data().to_vec())).collect();
    assert!(pa == pr, "policy differs after resume");
    let (na, nr) = (&a.amp.as_ref().unwrap().normalizer, &r.amp.as_ref().unwrap().normalizer);
    assert_eq!((na.count(), na.mean()), (nr.count(), nr.mean()));
}

#[test]
fn an_amp_config_without_expert_data_is_a_clear_error() {
    let mut r = Runner::new(amp_run_config(1), |_| Point { x: 0.0, v: 0.0, t: 0 }).unwrap();
    let e = r.learn().unwrap_err().to_string();
    assert!(e.contains("amp") && e.contains("expert"), "{e}");
}

/// The discriminator step is split in fixed chunks: one or two update threads give the same
/// parameters.
#[test]
fn amp_run_is_identical_on_one_or_two_threads() {
    let run = |threads: usize| {
        let mut c = amp_run_config(3);
        c.runner.threads = threads;
        c.ppo.update_threads = threads;
        let mut r = Runner::new(c, |_| Point { x: 0.0, v: 0.0, t: 0 }).unwrap().with_amp_expert(point_expert()).unwrap();
        r.learn().unwrap();
        disc_bits(&r)
    };
    assert!(run(1) == run(2), "discriminator differs between one and two threads");
}

/// Data-parallel AMP on two in-process ranks: the discriminator gradients are averaged and
/// the AMP normalizer merged over ranks, so both ranks end with the same discriminator (the
/// runner also checks it every iteration), which differs from a one-rank run's (the ranks
/// sample their own replay and expert rows).
#[test]
fn two_amp_ranks_keep_one_discriminator() {
    let comms = crate::algos::comm::threads::group(2);
    let bits: Vec<Vec<u32>> = std::thread::scope(|s| {
        let hs: Vec<_> = comms
            .into_iter()
            .map(|c| {
                s.spawn(move || {
                    let make = |_| Point { x: 0.0, v: 0.0, t: 0 };
                    let c: std::sync::Arc<dyn crate::algos::Comm> = std::sync::Arc::new(c);
                    let mut r = Runner::new_distributed(amp_run_config(4), c, make).unwrap().with_amp_expert(point_expert()).unwrap();
                    r.learn().unwrap();
                    disc_bits(&r)
                })
            })
            .collect();
        hs.into_iter().map(|h| h.join().unwrap()).collect()
    });
    assert!(bits[0] == bits[1], "the ranks' discriminators differ");
    let mut one = Runner::new(amp_run_config(4), |_| Point { x: 0.0, v: 0.0, t: 0 }).unwrap().with_amp_expert(point_expert()).unwrap();
    one.learn().unwrap();
    assert!(disc_bits(&one) != bits[0], "two ranks trained on twice the data");
}
