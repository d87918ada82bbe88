//! Tests of the PPO mechanics (fast; the learning tests live in `tests/`).

use super::ppo::adapt_lr;
use super::*;
use crate::envs::classic::{CartPole, Pendulum};
use crate::envs::{Env, Space, Step};
use crate::nets::rnn::RnnKind;
use crate::nets::{Activation, Module};
use std::time::Instant;

fn small(num_envs: usize, steps: usize) -> TrainConfig {
    let mut c = TrainConfig::default();
    c.runner.num_envs = num_envs;
    c.runner.save_interval = 2;
    c.runner.progress = false;
    c.ppo.num_steps_per_env = steps;
    c.ppo.actor_hidden_dims = vec![16];
    c.ppo.critic_hidden_dims = vec![16];
    c.ppo.activation = Activation::Tanh;
    c.ppo.empirical_normalization = true;
    c
}

fn params(r: &Runner<impl Env>) -> Vec<(String, Vec<u32>)> {
    r.ppo.policy.named_tensors().into_iter().map(|(n, t)| (n, t.data().iter().map(|v| v.to_bits()).collect())).collect()
}

#[test]
fn adaptive_lr_moves_the_right_way() {
    let cfg = PpoConfig::default();
    assert_eq!(adapt_lr(1e-3, 0.05, &cfg), 1e-3 / 1.5);
    assert_eq!(adapt_lr(1e-3, 0.001, &cfg), 1e-3 * 1.5);
    assert_eq!(adapt_lr(1e-3, 0.01, &cfg), 1e-3);
    assert_eq!(adapt_lr(1e-3, 0.0, &cfg), 1e-3, "KL 0 (the first minibatch) changes nothing");
    assert_eq!(adapt_lr(1e-3, f64::NAN, &cfg), 1e-3);
    assert_eq!(adapt_lr(1e-5, 1.0, &cfg), 1e-5, "clamped at min_lr");
    assert_eq!(adapt_lr(1e-2, 1e-9, &cfg), 1e-2, "clamped at max_lr");

    // In a real update: a tiny desired KL drives the lr down, a huge one up.
    for (desired, down) in [(1e-12, true), (1e3, false)] {
        let mut c = small(8, 8);
        c.ppo.desired_kl = desired;
        let mut r = Runner::new(c, |_| Pendulum::new()).unwrap();
        let s = r.iterate(std::time::Instant::now()).unwrap();
        assert!(if down { s.learning_rate < 1e-3 } else { s.learning_rate > 1e-3 }, "desired {desired}: lr {}", s.learning_rate);
        assert_eq!(r.ppo.optimizer.lr("actor"), Some(s.learning_rate));
        assert_eq!(r.ppo.optimizer.lr("critic"), Some(s.learning_rate));
    }
}

/// Collection and update see the same policy: the first ratio is 1 (normalizer updated
/// after the update, pitfall P4), for Gaussian and Categorical heads.
#[test]
fn first_minibatch_ratio_is_one() {
    let mut r = Runner::new(small(8, 16), |_| Pendulum::new()).unwrap();
    for _ in 0..3 {
        let s = r.iterate(std::time::Instant::now()).unwrap();
        assert!(s.first_ratio_dev < 1e-5, "{}", s.first_ratio_dev);
    }
    let mut r = Runner::new(small(8, 16), |_| CartPole::new()).unwrap();
    for _ in 0..3 {
        let s = r.iterate(std::time::Instant::now()).unwrap();
        assert!(s.first_ratio_dev < 1e-5, "{}", s.first_ratio_dev);
        assert!(s.entropy > 0.0 && s.mean_std == 0.0);
    }
}

/// A time-out adds γ·V(final obs) to the reward; a termination adds nothing.
#[test]
fn timeout_bootstraps_from_the_final_observation_and_termination_does_not() {
    let cfg = PpoConfig { num_mini_batches: 1, ..small(2, 1).ppo };
    let mut p = Ppo::new(cfg, 3, None, ActionKind::Continuous(1), 2, 0).unwrap();
    let obs = [0.1, 0.2, 0.3, -0.1, -0.2, -0.3];
    p.act(&obs, None).unwrap();
    let fin = [1.0, 0.5, -2.0, 0.7, 0.7, 0.7];
    p.process_env_step(&[1.0, 1.0], &[false, true], &[true, true], &fin).unwrap();
    let v_final = p.policy.critic_infer(&fin[..3], 1, &mut [], &mut InferScratch::default()).unwrap()[0];
    let gamma = p.config.gamma as f32;
    assert_eq!(p.storage.rewards[0], 1.0 + gamma * v_final, "truncated only: bootstrap");
    assert_eq!(p.storage.rewards[1], 1.0, "terminated wins over truncated: no bootstrap");
    assert_eq!(&p.storage.dones[..2], &[true, true]);
}

/// Straight for 6 iterations against `at`, save to a file, load into a fresh runner, the
/// rest: parameters, normalizer, steps and the episode log agree bit for bit.
fn resume_case<E: Env>(threads: usize, at: usize, make: impl Fn(usize) -> E + Copy) {
    let mut c = small(8, 8);
    c.runner.threads = threads;
    c.runner.max_iterations = Some(6);
    let mut a = Runner::new(c.clone(), make).unwrap();
    a.learn().unwrap();
    c.runner.max_iterations = Some(at);
    let mut b = Runner::new(c.clone(), make).unwrap();
    b.learn().unwrap();
    let path = std::env::temp_dir().join(format!("legged-rl-resume-{}-{threads}.safetensors", std::process::id()));
    b.save(&path).unwrap();
    c.runner.max_iterations = Some(6);
    let mut resumed = Runner::new(c, make).unwrap();
    resumed.load(&path).unwrap();
    std::fs::remove_file(&path).ok();
    assert_eq!(resumed.iteration, at);
    resumed.learn().unwrap();
    assert_eq!(resumed.iteration, 6);
    assert_eq!(resumed.total_steps, a.total_steps);
    assert_eq!(resumed.ppo.learning_rate, a.ppo.learning_rate);
    assert!(params(&resumed) == params(&a), "resumed parameters differ from the straight run");
    let (na, nr) = (a.ppo.policy.obs_normalizer.as_ref().unwrap(), resumed.ppo.policy.obs_normalizer.as_ref().unwrap());
    assert_eq!((na.count(), na.mean()), (nr.count(), nr.mean()));
    let ret = |r: &Runner<E>| r.env.episodes().mean_return().map(f64::to_bits);
    assert_eq!(ret(&resumed), ret(&a), "episode log");
}

#[test]
fn init_weights_copies_the_policy_and_starts_training_afresh() {
    let mut c = small(8, 8);
    c.runner.max_iterations = Some(3);
    let mut a = Runner::new(c.clone(), |_| Pendulum::new()).unwrap();
    a.learn().unwrap();
    let ck = a.checkpoint().unwrap();
    let mut b = Runner::new(c.clone(), |_| Pendulum::new()).unwrap();
    assert!(params(&b) != params(&a));
    b.init_weights(&ck).unwrap();
    assert!(params(&b) == params(&a), "the weights are the checkpoint's");
    let (na, nb) = (a.ppo.policy.obs_normalizer.as_ref().unwrap(), b.ppo.policy.obs_normalizer.as_ref().unwrap());
    assert_eq!((na.count(), na.mean()), (nb.count(), nb.mean()));
    // the run itself starts at iteration 0 with its own learning rate and trains on
    assert_eq!((b.iteration, b.total_steps), (0, 0));
    assert_eq!(b.ppo.learning_rate, c.ppo.learning_rate);
    b.learn().unwrap();
    assert_eq!(b.iteration, 3);
    // another architecture is refused, naming a tensor
    let mut wide = c.clone();
    wide.ppo.actor_hidden_dims = vec![32];
    let mut w = Runner::new(wide, |_| Pendulum::new()).unwrap();
    let err = w.init_weights(&ck).expect_err("shape mismatch").to_string();
    assert!(err.contains("actor"), "{err}");
}

#[test]
fn init_actor_by_name_reorders_and_zeroes_the_inputs_of_another_layout() {
    use rand::{Rng, SeedableRng};
    let mut cfg = small(1, 1).ppo;
    cfg.actor_hidden_dims = vec![16, 8];
    cfg.empirical_normalization = false;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let src = ActorCritic::new(3, Some(4), ActionKind::Continuous(2), &cfg, &mut rng).unwrap();
    let mut ck = crate::nets::Checkpoint::new();
    ck.insert_module("policy", &src);
    let names = |n: &[&str]| -> Vec<String> { n.iter().map(|s| s.to_string()).collect() };
    let from = names(&["a", "b", "c"]);
    let mut dst = ActorCritic::new(5, Some(9), ActionKind::Continuous(2), &cfg, &mut rng).unwrap();
    let critic = |ac: &ActorCritic| -> Vec<(String, Vec<u32>)> {
        ac.named_tensors()
            .into_iter()
            .filter(|(n, _)| n.starts_with("critic"))
            .map(|(n, t)| (n, t.data().iter().map(|v| v.to_bits()).collect()))
            .collect()
    };
    let critic_before = critic(&dst);
    let m = dst.init_actor_by_name(&ck, &from, &names(&["c", "x", "a", "y", "b"])).unwrap();
    assert_eq!(m, InputMatch { matched: 3, new: 2, unused: vec![] });
    assert_eq!(critic(&dst), critic_before, "the critic stays as built");
    assert_eq!(dst.action_std(), src.action_std());
    // the new inputs are ignored and the shared ones read where their names are
    let (mut s1, mut s2) = (InferScratch::default(), InferScratch::default());
    let (mut y1, mut y2) = ([0.0f32; 2], [0.0f32; 2]);
    for _ in 0..20 {
        let x: Vec<f32> = (0..3).map(|_| rng.random_range(-2.0..2.0)).collect();
        let noise: Vec<f32> = (0..2).map(|_| rng.random_range(-50.0..50.0)).collect();
        src.act_deterministic(&x, 1, &mut [], &mut s1, &mut y1).unwrap();
        dst.act_deterministic(&[x[2], noise[0], x[0], noise[1], x[1]], 1, &mut [], &mut s2, &mut y2).unwrap();
        for (a, b) in y1.iter().zip(&y2) {
            assert!((a - b).abs() < 1e-5, "{y1:?} vs {y2:?}");
        }
    }
    // inputs the new layout drops are reported
    let mut two = ActorCritic::new(2, None, ActionKind::Continuous(2), &cfg, &mut rng).unwrap();
    let m = two.init_actor_by_name(&ck, &from, &names(&["b", "z"])).unwrap();
    assert_eq!(m, InputMatch { matched: 1, new: 1, unused: names(&["a", "c"]) });
    // refused, naming the fault, and the actor left as it was
    let before = two.named_tensors().into_iter().map(|(n, t)| (n, t.data().to_vec())).collect::<Vec<_>>();
    for (to, want) in [(names(&["p", "q"]), "none of"), (names(&["b", "b"]), "appears twice"), (names(&["b"]), "names for")] {
        let err = two.init_actor_by_name(&ck, &from, &to).expect_err("refused").to_string();
        assert!(err.contains(want), "{err}");
    }
    let mut deeper = cfg.clone();
    deeper.actor_hidden_dims = vec![16, 4];
    let mut other = ActorCritic::new(2, None, ActionKind::Continuous(2), &deeper, &mut rng).unwrap();
    let err = other.init_actor_by_name(&ck, &from, &names(&["b", "z"])).expect_err("hidden sizes differ").to_string();
    assert!(err.contains("policy.actor.layers.1"), "{err}");
    assert_eq!(two.named_tensors().into_iter().map(|(n, t)| (n, t.data().to_vec())).collect::<Vec<_>>(), before);
    let mut normalized = cfg.clone();
    normalized.empirical_normalization = true;
    let mut n = ActorCritic::new(2, None, ActionKind::Continuous(2), &normalized, &mut rng).unwrap();
    let err = n.init_actor_by_name(&ck, &from, &names(&["b", "z"])).expect_err("normalizer").to_string();
    assert!(err.contains("normalizer"), "{err}");
    let mut with_stats = ck.clone();
    crate::nets::Normalizer::new(3, Default::default()).unwrap().save_state(&mut with_stats, "obs_normalizer");
    let err = two.init_actor_by_name(&with_stats, &from, &names(&["b", "z"])).expect_err("normalized checkpoint").to_string();
    assert!(err.contains("normalizer"), "{err}");
}

#[test]
fn critic_warmup_trains_only_the_critic_then_both() {
    let mut c = small(8, 8);
    c.ppo.critic_warmup_iterations = 2;
    let mut r = Runner::new(c.clone(), |_| Pendulum::new()).unwrap();
    let split = |p: &[(String, Vec<u32>)]| -> (Vec<Vec<u32>>, Vec<Vec<u32>>) {
        let (a, k): (Vec<_>, Vec<_>) = p.iter().cloned().partition(|(n, _)| !n.starts_with("critic"));
        (a.into_iter().map(|x| x.1).collect(), k.into_iter().map(|x| x.1).collect())
    };
    let (actor0, critic0) = split(&params(&r));
    for it in 0..2 {
        r.iterate(Instant::now()).unwrap();
        let (actor, critic) = split(&params(&r));
        assert!(actor == actor0, "iteration {it}: the actor and its std did not move");
        assert!(critic != critic0, "iteration {it}: the critic learned");
        assert_eq!(r.ppo.learning_rate, c.ppo.learning_rate, "the schedule waits");
    }
    r.iterate(Instant::now()).unwrap();
    assert!(split(&params(&r)).0 != actor0, "after the warm-up the actor learns");
}

#[test]
fn resume_is_bit_identical_to_a_straight_run() {
    // 3 is no checkpoint boundary (save_interval 2): the saved env states make it exact
    resume_case(1, 3, |_| Pendulum::new());
}

/// A user's env that does not save its state.
struct Stateless(Pendulum);
impl Env for Stateless {
    fn observation_space(&self) -> Space {
        self.0.observation_space()
    }
    fn action_space(&self) -> Space {
        self.0.action_space()
    }
    fn max_episode_steps(&self) -> Option<usize> {
        self.0.max_episode_steps()
    }
    fn reward_terms(&self) -> &[&'static str] {
        self.0.reward_terms()
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.0.reset_into(seed, obs)
    }
    fn step_into(&mut self, action: &[f32], obs: &mut [f32], terms: &mut [f32]) -> Step {
        self.0.step_into(action, obs, terms)
    }
}

#[test]
fn envs_without_saved_states_resume_exactly_from_a_boundary() {
    // the envs are reset at every multiple of save_interval (2), so 4 resumes exactly
    resume_case(1, 4, |_| Stateless(Pendulum::new()));
    let r = Runner::new(small(2, 8), |_| Stateless(Pendulum::new())).unwrap();
    let ck = r.checkpoint().unwrap();
    assert!(!ck.contains("rollout_state.0"), "no rollout state without env states");
}

/// `init_at_random_ep_len` spreads the first time-outs: after 100 steps of 8 Pendulum envs
/// (200-step limit) started at random counters, some but not all have timed out, the same
/// number for the same seed; started together, none has.
#[test]
fn random_initial_episode_lengths_spread_the_first_time_outs() {
    let finished = |random: bool| {
        let mut c = small(8, 25);
        c.runner.max_iterations = Some(4);
        c.runner.init_at_random_ep_len = random;
        let mut r = Runner::new(c, |_| Pendulum::new()).unwrap();
        r.learn().unwrap();
        r.env.episodes().total()
    };
    let n = finished(true);
    assert!(n > 0 && n < 8, "{n} of 8 envs timed out in the first 100 steps");
    assert_eq!(finished(true), n, "same seed, same offsets");
    assert_eq!(finished(false), 0);
}

/// With saved env states the envs are reset at iteration 0 only: no episode is cut at a
/// checkpoint boundary, so every finished Pendulum episode runs its full 200 steps.
#[test]
fn episodes_run_through_checkpoint_boundaries() {
    let mut c = small(2, 50);
    c.runner.save_interval = 1;
    c.runner.max_iterations = Some(9);
    let mut r = Runner::new(c, |_| Pendulum::new()).unwrap();
    r.learn().unwrap();
    let log = r.env.episodes();
    assert!(log.total() >= 4, "{} episodes", log.total());
    assert_eq!(log.mean_length(), Some(200.0), "an episode was cut short");
}

#[test]
fn same_seed_same_run_for_one_or_two_threads() {
    let run = |threads| {
        let mut c = small(8, 8);
        c.runner.threads = threads;
        c.ppo.update_threads = threads;
        c.runner.max_iterations = Some(3);
        let mut r = Runner::new(c, |_| Pendulum::new()).unwrap();
        r.learn().unwrap();
        params(&r)
    };
    assert!(run(1) == run(2));
}

#[test]
fn nan_guard_names_the_parameter() {
    let mut c = small(4, 8);
    c.runner.max_iterations = Some(3);
    let mut r = Runner::new(c, |_| Pendulum::new()).unwrap();
    r.iterate(std::time::Instant::now()).unwrap();
    r.ppo.policy.critic.layers[1].weight.value.data_mut()[0] = f32::NAN;
    let e = r.learn().unwrap_err().to_string();
    assert!(e.contains("parameter `critic.layers.1.weight`") && e.contains("iteration 1"), "{e}");
}

/// An env whose rewards overflow the returns: the guard names the return, not a later NaN.
#[derive(Clone)]
struct Overflow(usize);
impl Env for Overflow {
    fn observation_space(&self) -> Space {
        Space::uniform(1, -1.0, 1.0)
    }
    fn action_space(&self) -> Space {
        Space::uniform(1, -1.0, 1.0)
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(50)
    }
    fn reset_into(&mut self, _: Option<u64>, obs: &mut [f32]) {
        obs[0] = 0.0;
    }
    fn step_into(&mut self, _: &[f32], obs: &mut [f32], _: &mut [f32]) -> Step {
        self.0 += 1;
        obs[0] = 0.0;
        // NaN observations from step 3 on are caught by the VecEnv (failed episode);
        // the huge reward from step 10 on passes and overflows the return.
        if (3..6).contains(&self.0) {
            obs[0] = f32::NAN;
        }
        Step { reward: if self.0 >= 10 { 3e38 } else { 0.0 }, ..Default::default() }
    }
}

#[test]
fn nan_guard_names_the_return_and_vec_env_absorbs_nan_observations() {
    let mut c = small(2, 16);
    c.runner.max_iterations = Some(2);
    let mut r = Runner::new(c, |_| Overflow(0)).unwrap();
    let e = r.learn().unwrap_err().to_string();
    assert!(e.contains("non-finite value in return of env"), "{e}");
    assert!(r.env.total_failed() > 0, "the NaN observations were turned into failed episodes");
}

fn recurrent_case(kind: RnnKind, num_envs: usize) {
    let mut c = small(num_envs, 12);
    c.ppo.rnn_type = Some(kind);
    c.ppo.rnn_hidden_dim = 8;
    c.ppo.num_mini_batches = num_envs.min(2);
    let mut r = Runner::new(c, |_| Pendulum::new().with_max_episode_steps(Some(5))).unwrap();
    for it in 0..3 {
        r.collect().unwrap();
        // a fresh unroll from the first recorded state, resetting after dones, reproduces
        // every recorded pre-step state
        let st = &r.ppo.storage;
        let (n, s) = (st.num_envs, st.actor_state_dim);
        let mut state = st.actor_states[..n * s].to_vec();
        let mut scratch = InferScratch::default();
        for t in 0..st.num_steps {
            assert_eq!(&state[..], &st.actor_states[t * n * s..(t + 1) * n * s], "iteration {it}, step {t}");
            r.ppo.policy.actor_infer(&st.obs[t * n * 3..(t + 1) * n * 3], n, &mut state, &mut scratch).unwrap();
            for i in 0..n {
                if st.dones[t * n + i] {
                    state[i * s..(i + 1) * s].iter_mut().for_each(|v| *v = 0.0);
                }
            }
        }
        assert!(st.dones.iter().any(|&d| d) && st.actor_states.iter().any(|&v| v != 0.0));
        let stats = r.ppo.update().unwrap();
        assert!(stats.first_ratio_dev < 1e-4, "{kind:?}: sequence forward differs from the rollout: {}", stats.first_ratio_dev);
        r.iteration += 1;
    }
}

#[test]
fn recurrent_states_stay_aligned_lstm_and_gru() {
    recurrent_case(RnnKind::Lstm, 4);
    recurrent_case(RnnKind::Gru, 4);
    recurrent_case(RnnKind::Lstm, 1); // pitfall P5: one env
}

#[test]
fn config_round_trips_through_toml_and_rejects_unknown_fields() {
    let c = small(4, 8);
    let s = toml::to_string(&c).unwrap();
    assert_eq!(toml::from_str::<TrainConfig>(&s).unwrap(), c);
    assert!(toml::from_str::<TrainConfig>("[ppo]\nlearning_rat = 1.0\n").is_err());
    let e = Ppo::new(PpoConfig { num_mini_batches: 100, ..Default::default() }, 3, None, ActionKind::Continuous(1), 2, 0).err().unwrap();
    assert!(e.to_string().contains("num_mini_batches"), "{e}");
}

/// With the identity as the "mirror", data augmentation only repeats every row, which leaves
/// every mean, and so the update, unchanged up to rounding: the augmented rows carry the
/// originals' targets and the chunk weights count each transition once.
#[test]
fn augmentation_by_the_identity_mirror_changes_nothing() {
    let run = |sym: bool| {
        let mut c = small(8, 16);
        c.ppo.symmetry = sym.then(SymmetryConfig::default);
        let mut r = Runner::new(c, |_| Pendulum::new()).unwrap();
        if sym {
            let id = crate::envs::SignedPerm::identity;
            r.ppo.set_mirror(crate::envs::Mirror { obs: id(3), privileged: None, action: id(1) }).unwrap();
        }
        let s = r.iterate(std::time::Instant::now()).unwrap();
        (r.ppo.policy.named_tensors(), s)
    };
    let ((pa, sa), (pb, sb)) = (run(false), run(true));
    let mut worst = 0.0f32;
    for ((_, a), (_, b)) in pa.iter().zip(&pb) {
        for (x, y) in a.data().iter().zip(b.data()) {
            worst = worst.max((x - y).abs());
        }
    }
    assert!(worst < 1e-4, "parameters differ by {worst}");
    assert!((sa.value_loss - sb.value_loss).abs() < 1e-4 * sa.value_loss.abs().max(1.0), "{} vs {}", sa.value_loss, sb.value_loss);
    assert!((sa.kl - sb.kl).abs() < 1e-6 + 1e-3 * sa.kl, "{} vs {}", sa.kl, sb.kl);
    assert_eq!(sb.symmetry_loss, 0.0, "the identity is a symmetry of every policy");
}

/// On Pendulum (θ → −θ, u → −u is an exact symmetry), training on the augmented batches
/// leaves the policy much closer to mirror-symmetric than training on the collected ones.
#[test]
fn augmentation_makes_the_pendulum_policy_symmetric() {
    let run = |aug: bool| {
        let mut c = small(8, 32);
        c.ppo.symmetry = Some(SymmetryConfig { use_data_augmentation: aug, ..SymmetryConfig::default() });
        let mut r = Runner::new(c, |_| Pendulum::new()).unwrap();
        let mut last = 0.0;
        for _ in 0..20 {
            last = r.iterate(std::time::Instant::now()).unwrap().symmetry_loss;
        }
        last
    };
    let (plain, aug) = (run(false), run(true));
    assert!(plain > 0.0 && aug < 0.3 * plain, "mirror loss: {aug} with augmentation, {plain} without");
}

#[test]
fn symmetry_needs_an_env_with_a_mirror_and_a_feed_forward_policy() {
    let mut c = small(4, 8);
    c.ppo.symmetry = Some(SymmetryConfig::default());
    let e = Runner::new(c.clone(), |_| CartPole::new()).err().unwrap();
    assert!(e.to_string().contains("ppo.symmetry"), "{e}");
    c.ppo.rnn_type = Some(RnnKind::Gru);
    let e = Runner::new(c, |_| Pendulum::new()).err().unwrap();
    assert!(e.to_string().contains("ppo.symmetry") && e.to_string().contains("recurrent"), "{e}");
}

/// The online state estimator: the no-tape path computes the tape's function, the PPO update
/// trains it (it is in the actor's group), a checkpoint rebuilds it, and the config errors
/// name the field.
#[test]
fn the_history_estimator_matches_its_tape_trains_and_reloads() {
    use crate::envs::tasks::walk::{WalkConfig, WalkEnv};
    use rand::{Rng, SeedableRng};
    let est = EstimatorConfig { history: 3, embed_dim: 4, hidden_dims: vec![8], latent_dim: 3 };
    let mut cfg =
        PpoConfig { estimator: Some(est.clone()), actor_hidden_dims: vec![16], empirical_normalization: true, ..PpoConfig::default() };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let (d, rows) = (5, 6);
    let mut ac = ActorCritic::new(d * 4, Some(7), ActionKind::Continuous(2), &cfg, &mut rng).unwrap();
    let obs: Vec<f32> = (0..rows * d * 4).map(|_| rng.random_range(-2.0f32..2.0)).collect();
    ac.update_normalizers(&obs, None).unwrap();
    let e = ac.estimator.as_ref().unwrap();
    assert_eq!((e.row_dim, e.history, e.latent_dim()), (5, 3, 3));
    assert_eq!(ac.actor.in_dim(), 5 + 3, "the actor reads [o_t | Z]");
    let mut s = InferScratch::default();
    let fast = ac.actor_infer(&obs, rows, &mut [], &mut s).unwrap().to_vec();
    let mut tape = crate::nets::Tape::new();
    let mut norm = Vec::new();
    ac.normalize_obs(&obs, &mut norm).unwrap();
    let y = ac.actor_tape(&mut tape, norm, None).unwrap();
    let slow = tape.value(y).data().to_vec();
    assert!(fast.iter().zip(&slow).all(|(a, b)| (a - b).abs() < 1e-5), "{fast:?} vs {slow:?}");
    // Z depends on the past rows: changing only the oldest row changes the action
    let mut older = obs.clone();
    older[d * 3] += 1.0;
    let moved = ac.actor_infer(&older, rows, &mut [], &mut s).unwrap().to_vec();
    assert_ne!(moved[..2], fast[..2]);

    // in a runner on a walk env with the history: the update moves the estimator's weights
    let mut c = TrainConfig::default();
    c.runner.num_envs = 2;
    c.runner.progress = false;
    c.ppo = PpoConfig { num_steps_per_env: 8, num_mini_batches: 2, actor_hidden_dims: vec![8], critic_hidden_dims: vec![8], ..cfg.clone() };
    let walk = WalkConfig { obs_history: 3, ..WalkConfig::default() };
    let mut r = Runner::new(c.clone(), |_| WalkEnv::new(walk.clone()).unwrap()).unwrap();
    let before = params(&r);
    r.iterate(std::time::Instant::now()).unwrap();
    let after = params(&r);
    let changed = |prefix: &str| before.iter().zip(&after).any(|(a, b)| a.0.starts_with(prefix) && a.1 != b.1);
    assert!(changed("estimator.embed") && changed("estimator.body"), "the PPO loss trains the estimator");
    let ck = r.checkpoint().unwrap();
    let back = ActorCritic::from_checkpoint(&ck).unwrap();
    assert_eq!(back.obs_dim, r.ppo.policy.obs_dim);
    let o = r.env.env(0).unwrap().observation_space().sample(&mut rng);
    let (mut s1, mut s2) = (InferScratch::default(), InferScratch::default());
    assert_eq!(
        back.actor_infer(&o, 1, &mut [], &mut s1).unwrap(),
        r.ppo.policy.actor_infer(&o, 1, &mut [], &mut s2).unwrap(),
        "the checkpoint rebuilds the estimator"
    );
    assert!(crate::deploy::actor_to_onnx(&back, &[]).is_err(), "export says it cannot");

    // errors: an env without the history, a history of another length, a recurrent policy
    for h in [0, 2] {
        let w = WalkConfig { obs_history: h, ..WalkConfig::default() };
        let e = Runner::new(c.clone(), |_| WalkEnv::new(w.clone()).unwrap()).err().expect("no matching history").to_string();
        assert!(e.contains("ppo.estimator.history"), "{e}");
    }
    cfg.rnn_type = Some(RnnKind::Lstm);
    let e = cfg.validate(4).expect_err("estimator with an RNN").to_string();
    assert!(e.contains("ppo.estimator"), "{e}");
    // history 0 turns it off
    cfg.rnn_type = None;
    cfg.estimator = Some(EstimatorConfig { history: 0, ..est });
    let plain = ActorCritic::new(d, None, ActionKind::Continuous(2), &cfg, &mut rng).unwrap();
    assert!(plain.estimator.is_none() && plain.actor.in_dim() == d);
}

/// A `--config` file over a recipe: scalars replace, tables merge key by key, a table naming
/// another variant of a tagged enum replaces the recipe's whole, and a bad field is an error
/// that names the file and its line.
#[test]
fn a_config_file_overlays_the_recipe_only_where_it_speaks() {
    use crate::algos::distill::TeacherActProb;
    use crate::algos::{DistillConfig, overlay_toml};
    let p = std::path::Path::new("over.toml");
    let mut base = TrainConfig::default();
    base.ppo.learning_rate = 3e-4;
    base.ppo.num_mini_batches = 8;
    let c = overlay_toml(&base, "[ppo]\nlearning_rate = 1e-5\n[runner]\nseed = 7\n", p).unwrap();
    assert_eq!((c.ppo.learning_rate, c.ppo.num_mini_batches, c.runner.seed), (1e-5, 8, 7), "merged, not replaced");
    assert_eq!(c.runner.num_envs, base.runner.num_envs);
    // another variant of a tagged enum: no field of the recipe's variant is left behind
    let d = DistillConfig { teacher_act_prob: TeacherActProb::Constant { value: 0.5 }, ..DistillConfig::default() };
    let e = overlay_toml(&d, "teacher_act_prob = { type = \"exp\", scale = 100.0 }\n", p).unwrap();
    assert_eq!(e.teacher_act_prob, TeacherActProb::Exp { scale: 100.0 });
    assert_eq!(e.buffer_capacity, d.buffer_capacity);
    // the same variant merges
    let f = overlay_toml(&d, "[teacher_act_prob]\ntype = \"constant\"\nvalue = 0.25\n", p).unwrap();
    assert_eq!(f.teacher_act_prob, TeacherActProb::Constant { value: 0.25 });
    for (text, line) in [("[ppo]\n\nlearning_rat = 1.0\n", "line 3"), ("[ppo]\nlearning_rate = \"fast\"\n", "line 2"), ("[ppo\n", "line 1")]
    {
        let err = overlay_toml(&base, text, p).unwrap_err().to_string();
        assert!(err.contains("over.toml") && err.contains(line), "{text:?}: {err}");
    }
}

/// `ppo.frozen`: the named components keep their values through updates while the rest
/// learns; a prefix that names nothing is a config error that lists the names.
#[test]
fn frozen_parameters_take_no_step() {
    let mut c = small(4, 16);
    c.ppo.frozen = vec!["actor".into()];
    let mut r = Runner::new(c.clone(), |_| Pendulum::new()).unwrap();
    let before = r.ppo.policy.named_tensors();
    r.iterate(std::time::Instant::now()).unwrap();
    let after = r.ppo.policy.named_tensors();
    let (mut frozen, mut moved) = (0, 0);
    for ((n, a), (_, b)) in before.iter().zip(&after) {
        if n.starts_with("actor.") {
            assert_eq!(a.data(), b.data(), "{n} moved");
            frozen += 1;
        } else if a.data() != b.data() {
            moved += 1;
        }
    }
    assert!(frozen > 0 && moved > 0, "{frozen} frozen, {moved} moved");
    c.ppo.frozen = vec!["actr".into()];
    let e = Runner::new(c, |_| Pendulum::new()).err().expect("a prefix naming nothing").to_string();
    assert!(e.contains("ppo.frozen") && e.contains("actr") && e.contains("actor."), "{e}");
}

/// The rollout's batched inference in two row parts on two threads gives every row the bits
/// of one call over the whole batch: feed-forward with normalizers and an asymmetric critic,
/// LSTM and GRU cores (state carried over steps), the history estimator, and an image front.
#[test]
fn split_inference_is_bit_for_bit_one_call() {
    use super::policy::{InferScratch, split_rows};
    use crate::nets::ImageInput;
    use rand::{Rng, SeedableRng};
    assert_eq!(
        (split_rows(256), split_rows(37), split_rows(33), split_rows(17), split_rows(31)),
        (Some(128), Some(16), Some(16), None, None)
    );
    assert_eq!(split_rows(18), None, "the first part would be empty");
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    let est = EstimatorConfig { history: 3, embed_dim: 8, hidden_dims: vec![16], latent_dim: 4 };
    let images = ImageInput { count: 2, ..ImageInput::default() };
    let pixels = images.encoder.height * images.encoder.width;
    let base = PpoConfig { empirical_normalization: true, ..PpoConfig::default() };
    let cases: Vec<(&str, PpoConfig, usize)> = vec![
        ("mlp", base.clone(), 48),
        ("lstm", PpoConfig { rnn_type: Some(RnnKind::Lstm), rnn_hidden_dim: 64, ..base.clone() }, 48),
        ("gru", PpoConfig { rnn_type: Some(RnnKind::Gru), rnn_hidden_dim: 40, ..base.clone() }, 48),
        ("estimator", PpoConfig { estimator: Some(est), ..base.clone() }, 4 * 12),
        (
            "images",
            PpoConfig {
                empirical_normalization: false,
                actor_hidden_dims: vec![64, 32],
                rnn_type: Some(RnnKind::Lstm),
                rnn_hidden_dim: 32,
                actor_images: Some(images),
                ..PpoConfig::default()
            },
            10 + 2 * pixels,
        ),
    ];
    for (name, cfg, obs_dim) in cases {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut ac = ActorCritic::new(obs_dim, Some(60), ActionKind::Continuous(12), &cfg, &mut rng).unwrap();
        for rows in [256, 100, 37] {
            let obs: Vec<f32> = (0..rows * obs_dim).map(|_| rng.random_range(-2.0f32..2.0)).collect();
            let cobs: Vec<f32> = (0..rows * 60).map(|_| rng.random_range(-2.0f32..2.0)).collect();
            if cfg.empirical_normalization {
                ac.update_normalizers(&obs, Some(&cobs)).unwrap();
            }
            let (sa, sc) = ac.state_dims();
            let (mut a1, mut a2) = (vec![0.0; rows * sa], vec![0.0; rows * sa]);
            let (mut c1, mut c2) = (vec![0.0; rows * sc], vec![0.0; rows * sc]);
            let (mut one, mut two) = (InferScratch::default(), <[InferScratch; 2]>::default());
            let (mut y, mut v) = (Vec::new(), Vec::new());
            for step in 0..3 {
                let o = &obs[..];
                let whole = ac.actor_infer(o, rows, &mut a1, &mut one).unwrap().to_vec();
                ac.actor_infer_split(Some(&pool), o, rows, &mut a2, &mut two, &mut y).unwrap();
                let bits = |x: &[f32]| x.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&whole), bits(&y), "{name}: actor, {rows} rows, step {step}");
                assert_eq!(bits(&a1), bits(&a2), "{name}: actor state, {rows} rows, step {step}");
                let whole = ac.critic_infer(&cobs, rows, &mut c1, &mut one).unwrap().to_vec();
                ac.critic_infer_split(Some(&pool), &cobs, rows, &mut c2, &mut two, &mut v).unwrap();
                assert_eq!(bits(&whole), bits(&v), "{name}: critic, {rows} rows, step {step}");
                assert_eq!(bits(&c1), bits(&c2), "{name}: critic state, {rows} rows, step {step}");
            }
        }
    }
}

/// `weights_only` keeps what a policy needs (a fresh runner's `init_weights` and
/// `ActorCritic::from_checkpoint` rebuild the same actor and normalizers from it), drops the
/// optimizer, RNG and env states (resuming from it names the optimizer), and refuses a
/// checkpoint without policy weights.
#[test]
fn weights_only_checkpoint_carries_the_policy_and_nothing_to_resume() {
    use crate::nets::Checkpoint;
    let mut r = Runner::new(small(4, 8), |_| Pendulum::new()).unwrap();
    r.iterate(Instant::now()).unwrap();
    let ck = r.checkpoint().unwrap();
    let w = super::weights_only(&Checkpoint::from_bytes(&ck.to_bytes().unwrap()).unwrap()).unwrap();
    assert!(w.names_under("optim").next().is_none() && w.names_under("rollout_state").next().is_none());
    assert!(w.metadata.get("rng").is_none() && w.metadata.get("config").is_some());
    assert!(w.names_under("obs_normalizer").next().is_some(), "the normalizer rides along");
    let w = Checkpoint::from_bytes(&w.to_bytes().unwrap()).unwrap();
    let mut fresh = Runner::new(small(4, 8), |_| Pendulum::new()).unwrap();
    assert_ne!(params(&fresh), params(&r));
    fresh.init_weights(&w).unwrap();
    assert_eq!(params(&fresh), params(&r));
    let (a, b) = (ActorCritic::from_checkpoint(&w).unwrap(), &r.ppo.policy);
    let obs = [0.3f32, -0.2, 0.5];
    let (mut s1, mut s2) = (InferScratch::default(), InferScratch::default());
    assert_eq!(a.actor_infer(&obs, 1, &mut [], &mut s1).unwrap(), b.actor_infer(&obs, 1, &mut [], &mut s2).unwrap());
    let e = fresh.restore(&w).unwrap_err().to_string();
    assert!(e.contains("optim"), "{e}");
    let e = super::weights_only(&Checkpoint::new()).unwrap_err().to_string();
    assert!(e.contains("policy"), "{e}");
}
