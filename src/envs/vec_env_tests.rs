//! Tests of `VecEnv`: seeding, auto-reset with final observations, thread-count
//! independence, failure isolation, episode statistics, action validation and clipping.

use super::*;
use crate::envs::classic::{CartPole, Pendulum};
use crate::envs::env::{Step, derive_seed};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn pendulums(n: usize) -> Vec<Pendulum> {
    (0..n).map(|_| Pendulum::new()).collect()
}

fn cartpoles(n: usize) -> Vec<CartPole> {
    (0..n).map(|_| CartPole::new()).collect()
}

fn bits(x: &[f32]) -> Vec<u32> {
    x.iter().map(|v| v.to_bits()).collect()
}

/// Random actions `[n × act_dim]`; Box actions go up to 1.5× past the bounds so clipping
/// is exercised.
fn random_actions<E: Env>(v: &VecEnv<E>, rng: &mut ChaCha8Rng) -> Vec<f32> {
    (0..v.num_envs())
        .flat_map(|_| match v.action_space() {
            Space::Discrete(n) => vec![rng.random_range(0..*n) as f32],
            Space::Box { low, high } => low.iter().zip(high).map(|(&l, &h)| rng.random_range(1.5 * l..=1.5 * h)).collect(),
        })
        .collect()
}

#[test]
fn seeds_are_derived_deterministically() {
    let v = VecEnv::new(pendulums(5), 42, 1).unwrap();
    for i in 0..5 {
        let want = Pendulum::new().reset(Some(derive_seed(42, i as u64)));
        assert_eq!(&v.obs()[i * 3..(i + 1) * 3], want.as_slice(), "env {i}");
    }
    let same = VecEnv::new(pendulums(5), 42, 2).unwrap();
    assert_eq!(bits(v.obs()), bits(same.obs()));
    let other = VecEnv::new(pendulums(5), 43, 1).unwrap();
    assert_ne!(bits(v.obs()), bits(other.obs()));

    let mut w = VecEnv::new(pendulums(5), 42, 1).unwrap();
    w.step(&[0.5; 5]).unwrap();
    w.reset(42);
    assert_eq!(bits(v.obs()), bits(w.obs()));
    assert_eq!(w.episode_len(0), Some(0));
}

#[test]
fn auto_reset_keeps_final_obs() {
    let mut v = VecEnv::new(cartpoles(1), 3, 1).unwrap();
    let mut manual = CartPole::new();
    let first = manual.reset(Some(derive_seed(3, 0)));
    assert_eq!(v.obs(), first.as_slice());
    let mut episodes = 0;
    let mut len = 0;
    while episodes < 3 {
        v.step(&[1.0]).unwrap();
        let r = manual.step(&[1.0]);
        len += 1;
        assert_eq!(v.rewards()[0], r.reward);
        assert_eq!(v.terminated()[0], r.terminated);
        assert_eq!(v.has_final()[0], r.terminated || r.truncated);
        if r.terminated {
            assert_eq!(v.final_obs(), r.obs.as_slice(), "final obs of episode {episodes}");
            let next = manual.reset(None);
            assert_eq!(v.obs(), next.as_slice(), "first obs of episode {}", episodes + 1);
            let (ret, l, failed) = v.episodes().episodes().last().unwrap();
            assert_eq!((ret, l, failed), (len as f64, len, false));
            episodes += 1;
            len = 0;
        } else {
            assert_eq!(v.obs(), r.obs.as_slice());
        }
    }
    assert_eq!(v.episodes().total(), 3);
}

fn run_and_record<E: Env>(mut v: VecEnv<E>, steps: usize) -> Vec<Vec<u32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut out = Vec::new();
    for _ in 0..steps {
        let a = random_actions(&v, &mut rng);
        v.step(&a).unwrap();
        let mut rec = bits(v.obs());
        rec.extend(bits(v.rewards()));
        rec.extend(bits(v.terms()));
        for i in 0..v.num_envs() {
            rec.push(v.terminated()[i] as u32 | (v.truncated()[i] as u32) << 1);
            if v.has_final()[i] {
                rec.extend(bits(&v.final_obs()[i * v.obs_dim()..(i + 1) * v.obs_dim()]));
            }
        }
        out.push(rec);
    }
    let log = v.episodes();
    let mut stats = vec![log.total() as u32];
    stats.extend(log.mean_return().map(|m| m.to_bits() as u32));
    stats.extend(log.mean_terms().unwrap_or_default().iter().map(|m| *m as f32).map(f32::to_bits));
    out.push(stats);
    out
}

#[test]
fn one_and_two_threads_are_bit_identical() {
    let a = run_and_record(VecEnv::new(pendulums(37), 5, 1).unwrap(), 450);
    let b = run_and_record(VecEnv::new(pendulums(37), 5, 2).unwrap(), 450);
    assert!(a == b, "Pendulum: 1 and 2 threads differ");
    let a = run_and_record(VecEnv::new(cartpoles(23), 6, 1).unwrap(), 300);
    let b = run_and_record(VecEnv::new(cartpoles(23), 6, 2).unwrap(), 300);
    let c = run_and_record(VecEnv::new(cartpoles(23), 6, 3).unwrap(), 300);
    assert!(a == b && b == c, "CartPole: thread counts differ");
}

#[derive(Clone, Copy, PartialEq, Debug)]
enum Fault {
    NanObs,
    InfReward,
    Flag,
}

/// A pendulum that goes wrong at step `at` of every episode, if `fault` is set.
struct Faulty {
    inner: Pendulum,
    fault: Option<(Fault, usize)>,
    t: usize,
}

impl Faulty {
    fn new(fault: Option<(Fault, usize)>) -> Self {
        Faulty { inner: Pendulum::new(), fault, t: 0 }
    }
}

impl Env for Faulty {
    fn observation_space(&self) -> Space {
        self.inner.observation_space()
    }
    fn action_space(&self) -> Space {
        self.inner.action_space()
    }
    fn reward_terms(&self) -> &[&'static str] {
        self.inner.reward_terms()
    }
    fn max_episode_steps(&self) -> Option<usize> {
        self.inner.max_episode_steps()
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.t = 0;
        self.inner.reset_into(seed, obs)
    }
    fn step_into(&mut self, action: &[f32], obs: &mut [f32], terms: &mut [f32]) -> Step {
        self.t += 1;
        let mut s = self.inner.step_into(action, obs, terms);
        match self.fault {
            Some((Fault::NanObs, at)) if at == self.t => obs[1] = f32::NAN,
            Some((Fault::InfReward, at)) if at == self.t => s.reward = f32::INFINITY,
            Some((Fault::Flag, at)) if at == self.t => s.failed = true,
            _ => {}
        }
        s
    }
}

#[test]
fn failing_env_is_ended_and_others_untouched() {
    for fault in [Fault::NanObs, Fault::InfReward, Fault::Flag] {
        for threads in [1, 2] {
            let faults = [None, None, Some((fault, 50)), None];
            let mut a = VecEnv::new(Vec::from(faults.map(Faulty::new)), 11, threads).unwrap();
            let mut b = VecEnv::new(Vec::from([None; 4].map(Faulty::new)), 11, threads).unwrap();
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            for t in 1..=320 {
                let act = random_actions(&a, &mut rng);
                a.step(&act).unwrap();
                b.step(&act).unwrap();
                for i in [0, 1, 3] {
                    let rows = i * 3..(i + 1) * 3;
                    assert_eq!(bits(&a.obs()[rows.clone()]), bits(&b.obs()[rows]), "env {i} step {t}");
                    assert_eq!(a.rewards()[i].to_bits(), b.rewards()[i].to_bits());
                    assert_eq!(a.truncated()[i], b.truncated()[i]);
                }
                assert!(a.obs().iter().chain(a.rewards()).chain(a.terms()).all(|x| x.is_finite()));
                let hit = t % 50 == 0;
                assert_eq!(a.num_failed(), hit as usize, "{fault:?} step {t}");
                assert_eq!(a.failed()[2], hit);
                if hit {
                    assert!(a.terminated()[2] && !a.truncated()[2] && a.has_final()[2]);
                    assert_eq!(a.rewards()[2], 0.0);
                    assert_eq!(&a.terms()[6..9], &[0.0; 3]);
                    assert_eq!(&a.final_obs()[6..9], &[0.0; 3]);
                    assert_eq!(a.episode_len(2), Some(0));
                    let want = match fault {
                        Fault::NanObs => Failure::Observation { index: 1, value: f32::NAN },
                        Fault::InfReward => Failure::Reward(f32::INFINITY),
                        Fault::Flag => Failure::Flagged,
                    };
                    // NaN != NaN, so compare the printed form.
                    assert_eq!(a.failure(2).unwrap().to_string(), want.to_string());
                } else {
                    assert_eq!(a.failure(2), None);
                }
            }
            assert_eq!(a.total_failed(), 6);
            let log = a.episodes();
            let failed: Vec<_> = log.episodes().filter(|e| e.2).collect();
            assert_eq!(failed.len(), 6);
            assert!(failed.iter().all(|e| e.1 == 50));
        }
    }
}

#[test]
fn episode_statistics_are_right() {
    let n = 8;
    let mut v = VecEnv::new(cartpoles(n), 21, 2).unwrap().with_stats_window(100);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let (mut ret, mut len) = (vec![0.0f64; n], vec![0usize; n]);
    let mut done: Vec<(f64, usize)> = Vec::new();
    for _ in 0..2000 {
        let a = random_actions(&v, &mut rng);
        v.step(&a).unwrap();
        for i in 0..n {
            ret[i] += v.rewards()[i] as f64;
            len[i] += 1;
            if v.has_final()[i] {
                done.push((ret[i], len[i]));
                (ret[i], len[i]) = (0.0, 0);
            }
        }
    }
    let log = v.episodes();
    assert_eq!(log.total() as usize, done.len());
    assert!(done.len() > 100);
    let last = &done[done.len() - 100..];
    let mean_ret = last.iter().map(|e| e.0).sum::<f64>() / 100.0;
    let mean_len = last.iter().map(|e| e.1).sum::<usize>() as f64 / 100.0;
    assert_eq!(log.len(), 100);
    assert!((log.mean_return().unwrap() - mean_ret).abs() < 1e-9);
    assert!((log.mean_length().unwrap() - mean_len).abs() < 1e-9);
    assert!((log.mean_terms().unwrap()[0] - mean_ret).abs() < 1e-9);
    let order: Vec<(f64, usize)> = log.episodes().map(|e| (e.0, e.1)).collect();
    assert_eq!(order, last.to_vec(), "episodes() is oldest first");
    assert_eq!(log.failed_fraction(), Some(0.0));

    // Pendulum: every episode is a 200-step truncation; the terms sum to the return.
    let mut p = VecEnv::new(pendulums(3), 2, 1).unwrap();
    for t in 1..=400 {
        p.step(&[0.1, -0.2, 0.3]).unwrap();
        assert_eq!(p.truncated(), &[t % 200 == 0; 3]);
        assert!(p.terminated().iter().all(|&x| !x));
    }
    let log = p.episodes();
    assert_eq!((log.total(), log.mean_length()), (6, Some(200.0)));
    let terms: f64 = log.mean_terms().unwrap().iter().sum();
    assert!((terms - log.mean_return().unwrap()).abs() < 1e-3 * terms.abs());
}

#[test]
fn invalid_actions_are_errors_and_move_nothing() {
    let mut v = VecEnv::new(pendulums(3), 0, 1).unwrap();
    let before = v.obs().to_vec();
    let err = v.step(&[0.0, f32::NAN, 0.0]).unwrap_err();
    assert!(matches!(err, Error::NonFinite { .. }));
    assert!(err.to_string().contains("env 1, element 0"), "{err}");
    assert!(matches!(v.step(&[0.0; 2]), Err(Error::Shape { .. })));
    assert_eq!(v.obs(), before.as_slice());
    assert_eq!(v.total_steps(), 0);

    let mut c = VecEnv::new(cartpoles(2), 0, 1).unwrap();
    let err = c.step(&[1.0, 2.0]).unwrap_err();
    assert!(err.to_string().contains("action of env 1 is 2"), "{err}");
    assert!(c.step(&[1.0, 0.5]).is_err());
    c.step(&[1.0, 0.0]).unwrap();
}

/// Observes the action it was given; privileged observation = steps taken; limit 3, which
/// it leaves to the vector env to enforce.
struct Echo {
    t: usize,
    last: f32,
}

impl Env for Echo {
    fn observation_space(&self) -> Space {
        Space::uniform(1, f32::NEG_INFINITY, f32::INFINITY)
    }
    fn action_space(&self) -> Space {
        Space::uniform(1, -1.0, 1.0)
    }
    fn privileged_space(&self) -> Option<Space> {
        Some(Space::uniform(1, 0.0, 10.0))
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(3)
    }
    fn reset_into(&mut self, _: Option<u64>, obs: &mut [f32]) {
        (self.t, self.last) = (0, 0.0);
        obs[0] = 0.0;
    }
    fn step_into(&mut self, action: &[f32], obs: &mut [f32], _: &mut [f32]) -> Step {
        self.t += 1;
        self.last = action[0];
        obs[0] = action[0];
        Step { reward: 1.0, ..Step::default() }
    }
    fn privileged_obs_into(&self, out: &mut [f32]) {
        out[0] = self.t as f32;
    }
}

#[test]
fn clipping_privileged_obs_and_time_limit() {
    let mut v = VecEnv::new(vec![Echo { t: 0, last: 0.0 }, Echo { t: 0, last: 0.0 }], 0, 1).unwrap();
    assert!(v.clip_actions());
    assert_eq!(v.privileged(), Some(&[0.0, 0.0][..]));
    v.step(&[5.0, -0.5]).unwrap();
    assert_eq!(v.obs(), &[1.0, -0.5]);
    assert_eq!(v.env(0).unwrap().last, 1.0);
    v.set_clip_actions(false);
    v.step(&[5.0, -3.0]).unwrap();
    assert_eq!(v.obs(), &[5.0, -3.0]);
    assert_eq!(v.privileged(), Some(&[2.0, 2.0][..]));
    assert!(!v.has_final()[0]);
    v.step(&[0.25, 0.75]).unwrap();
    // The vector env truncates at the declared limit even though Echo never does.
    assert_eq!((v.truncated(), v.terminated()), (&[true, true][..], &[false, false][..]));
    assert_eq!(v.final_obs(), &[0.25, 0.75]);
    assert_eq!(v.final_privileged(), Some(&[3.0, 3.0][..]));
    assert_eq!(v.obs(), &[0.0, 0.0]);
    assert_eq!(v.privileged(), Some(&[0.0, 0.0][..]));
    assert_eq!(v.episodes().mean_return(), Some(3.0));
}

#[test]
fn new_rejects_bad_input() {
    assert!(VecEnv::<Pendulum>::new(Vec::new(), 0, 1).is_err());
    let envs = vec![Pendulum::new(), Pendulum::new().with_max_episode_steps(Some(5))];
    let err = VecEnv::new(envs, 0, 1).err().unwrap().to_string();
    assert!(err.contains("env 1 differs"), "{err}");
    let v = VecEnv::new(vec![Box::new(CartPole::new()) as Box<dyn Env>], 0, 0).unwrap();
    assert!(v.threads() >= 1);
}

/// Throughput of the reference envs through `VecEnv` (run with `--ignored --nocapture`).
#[test]
#[ignore = "benchmark; prints steps/s"]
fn throughput() {
    fn measure<E: Env>(name: &str, envs: Vec<E>, threads: usize, steps: usize) {
        let n = envs.len();
        let mut v = VecEnv::new(envs, 0, threads).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let batches: Vec<Vec<f32>> = (0..64).map(|_| random_actions(&v, &mut rng)).collect();
        let t0 = std::time::Instant::now();
        for k in 0..steps {
            v.step(&batches[k % 64]).unwrap();
        }
        let dt = t0.elapsed().as_secs_f64();
        let sps = (steps * n) as f64 / dt;
        println!("{{\"bench\": \"vec_env_{name}_n{n}_t{threads}\", \"value\": {sps:.0}, \"unit\": \"steps/s\"}}");
    }
    for (n, t) in [(16, 1), (64, 1), (256, 1), (256, 2), (4096, 2)] {
        let steps = 4_000_000 / n;
        measure("cartpole", cartpoles(n), t, steps);
        measure("pendulum", pendulums(n), t, steps);
    }
}

/// A test env with a teacher observation and an expert index: env `id` counts its steps;
/// the policy sees `[t]`, the teacher `[id, t, episode]`, the expert is `(id + episode) % 3`;
/// episodes last `len` steps (a termination); with `nan_at = Some(k)` the teacher row after
/// the k-th step of the first episode is NaN (a failure the vector env must isolate).
struct Skilled {
    id: usize,
    t: usize,
    episode: usize,
    len: usize,
    nan_at: Option<usize>,
    rng: ChaCha8Rng,
    jitter: f32,
}

impl Skilled {
    fn new(id: usize, len: usize) -> Self {
        Skilled { id, t: 0, episode: 0, len, nan_at: None, rng: ChaCha8Rng::seed_from_u64(0), jitter: 0.0 }
    }
}

impl Env for Skilled {
    fn observation_space(&self) -> Space {
        Space::uniform(1, f32::NEG_INFINITY, f32::INFINITY)
    }
    fn action_space(&self) -> Space {
        Space::uniform(1, -1.0, 1.0)
    }
    fn teacher_space(&self) -> Option<Space> {
        Some(Space::uniform(4, f32::NEG_INFINITY, f32::INFINITY))
    }
    fn max_episode_steps(&self) -> Option<usize> {
        None
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
            self.episode = 0;
        } else {
            self.episode += 1;
        }
        self.t = 0;
        self.jitter = self.rng.random();
        obs[0] = 0.0;
    }
    fn step_into(&mut self, _action: &[f32], obs: &mut [f32], _terms: &mut [f32]) -> Step {
        self.t += 1;
        obs[0] = self.t as f32;
        Step { reward: 1.0, terminated: self.t >= self.len, truncated: false, failed: false }
    }
    fn teacher_obs_into(&self, out: &mut [f32]) {
        let nan = self.episode == 0 && self.nan_at == Some(self.t);
        out.copy_from_slice(&[self.id as f32, if nan { f32::NAN } else { self.t as f32 }, self.episode as f32, self.jitter]);
    }
    fn expert_index(&self) -> Option<usize> {
        Some((self.id + self.episode) % 3)
    }
}

#[test]
fn teacher_rows_and_expert_indices_follow_the_actor_rows() {
    let n = 5;
    let envs: Vec<Skilled> = (0..n).map(|i| Skilled::new(i, 2 + i % 3)).collect();
    let mut v = VecEnv::new(envs, 11, 1).unwrap();
    assert_eq!((v.teacher_dim(), v.teacher_space().map(Space::dim)), (4, Some(4)));
    let mut episode = vec![0usize; n];
    let mut t = vec![0usize; n];
    for _ in 0..12 {
        for i in 0..n {
            let row = &v.teacher_obs()[i * 4..(i + 1) * 4];
            // the teacher row describes the state whose actor row is obs()[i]
            assert_eq!(row[..3], [i as f32, t[i] as f32, episode[i] as f32], "env {i}");
            assert_eq!(v.obs()[i], t[i] as f32);
            assert_eq!(v.expert_indices().unwrap()[i], (i + episode[i]) % 3, "env {i}");
        }
        v.step(&[0.0; 5]).unwrap();
        for i in 0..n {
            t[i] += 1;
            if t[i] >= 2 + i % 3 {
                assert!(v.has_final()[i]);
                (t[i], episode[i]) = (0, episode[i] + 1);
            }
        }
    }
}

#[test]
fn teacher_obs_defaults_to_the_actor_obs_and_missing_experts_are_errors() {
    let v = VecEnv::new(pendulums(3), 1, 1).unwrap();
    assert!(v.teacher_space().is_none());
    assert_eq!(v.teacher_dim(), v.obs_dim());
    assert_eq!(bits(v.teacher_obs()), bits(v.obs()));
    let e = v.expert_indices().unwrap_err().to_string();
    assert!(e.contains("env 0") && e.contains("expert"), "{e}");
}

#[test]
fn teacher_rows_are_thread_independent_and_failures_isolated() {
    let make = || -> Vec<Skilled> {
        (0..7)
            .map(|i| {
                let mut e = Skilled::new(i, 3 + i % 4);
                e.nan_at = (i == 2).then_some(1);
                e
            })
            .collect()
    };
    let run = |threads: usize| {
        let mut v = VecEnv::new(make(), 5, threads).unwrap();
        let mut trace = Vec::new();
        for k in 0..10 {
            v.step(&[0.0; 7]).unwrap();
            if k == 0 {
                // env 2's teacher row went NaN: it alone failed and restarted
                assert_eq!(v.failed(), &[false, false, true, false, false, false, false]);
                assert!(matches!(v.failure(2), Some(Failure::Teacher { index: 1, .. })));
                assert_eq!(v.teacher_obs()[2 * 4..2 * 4 + 3], [2.0, 0.0, 1.0]);
                assert_eq!(v.teacher_obs()[3 * 4..3 * 4 + 3], [3.0, 1.0, 0.0]);
            }
            trace.push((bits(v.teacher_obs()), v.expert_indices().unwrap().to_vec()));
        }
        trace
    };
    assert_eq!(run(1), run(3));
}
