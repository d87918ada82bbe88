//! PPO as in rsl_rl: `act` → `process_env_step` (× `num_steps_per_env`) → `compute_returns`
//! → `update`.
//!
//! Choices, each where rsl_rl leaves room or is known to be wrong:
//! - **Time-out bootstrapping** on `truncated && !terminated`: `r_t ← r_t + γ·V(s_final)`
//!   with the critic on the episode's *final* observation (the privileged one for an
//!   asymmetric critic). rsl_rl adds `γ·V(s_t)`, the value of the state before the step;
//!   that is one step off. [`TimeoutBootstrap::CurrentState`] reproduces rsl_rl,
//!   [`TimeoutBootstrap::None`] treats time-outs as terminals (pitfall P11, for tests).
//! - **Normalizer timing** (pitfall P4): the empirical normalizers are frozen during
//!   collection and the update, and updated with the rollout's raw observations *after* the
//!   update. So the first ratio of every update is exactly 1 and the policy that collected
//!   is the policy whose log-probs are stored.
//! - **Adaptive learning rate** from `KL(old‖new)` measured on each minibatch with the
//!   current parameters, before that minibatch's gradient step; applied to every group.
//! - **Gradient clipping** per group (actor and critic separately, rsl_rl v5).
//! - **Recurrent** minibatches are groups of whole envs (`N / num_mini_batches` each, all
//!   `T` steps). The RNN runs from the recorded pre-rollout state of each env with its state
//!   zeroed after every done, which is exactly rsl_rl's trajectory split with padding (every
//!   trajectory starts from its recorded first state, which is zero after a done), without
//!   the padding.

use super::comm::{self, Shard};
use super::loss;
use super::policy::{ActionKind, ActorCritic, InferScratch};
use super::rollout::{self, RolloutStorage};
use crate::envs::Mirror;

/// Every minibatch is computed as this many fixed chunks (blocks of envs, see
/// `loss::split`) whose gradients are summed in order, so one and two update threads give
/// bit-identical results.
pub const GRAD_CHUNKS: usize = 2;
use crate::nets::dist::categorical_sample;
use crate::nets::module::is_under;
use crate::nets::rnn::RnnKind;
use crate::nets::{Activation, ImageInput, Module, OptimKind, Optimizer, ParamGroup, Tape, init};
use crate::{Error, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Learning-rate schedule.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// Scale the lr by 1.5 down/up when the KL leaves `[desired_kl/2, 2·desired_kl]`.
    Adaptive,
    /// Keep `learning_rate`.
    Fixed,
}

/// Which value is added to the reward of a time-out step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TimeoutBootstrap {
    /// `γ·V(final observation)` — the correct value of the state the episode was cut in.
    FinalObs,
    /// `γ·V(s_t)`, the state before the step (rsl_rl).
    CurrentState,
    /// Nothing: time-outs are treated as terminals (biased; pitfall P11).
    None,
}

/// PPO hyper-parameters, rsl_rl names. Defaults are rsl_rl's / legged_gym's.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PpoConfig {
    /// Rollout length T per env per iteration. Default 24.
    pub num_steps_per_env: usize,
    /// Passes over each rollout. Default 5.
    pub num_learning_epochs: usize,
    /// Minibatches per epoch. Default 4.
    pub num_mini_batches: usize,
    /// Clip range ε of the ratio and of the value change. Default 0.2.
    pub clip_param: f64,
    /// Discount γ. Default 0.99.
    pub gamma: f64,
    /// GAE λ. Default 0.95.
    pub lam: f64,
    /// Weight of the value loss. Default 1.0.
    pub value_loss_coef: f64,
    /// Weight of the entropy bonus. Default 0.01.
    pub entropy_coef: f64,
    /// Initial (and, with `schedule = "fixed"`, constant) learning rate. Default 1e-3.
    pub learning_rate: f64,
    /// `"adaptive"` or `"fixed"`. Default adaptive.
    pub schedule: Schedule,
    /// Target KL of the adaptive schedule. Default 0.01.
    pub desired_kl: f64,
    /// Bounds of the adaptive learning rate. Defaults 1e-5 and 1e-2.
    pub min_lr: f64,
    pub max_lr: f64,
    /// Gradient-norm clip, per group (actor, critic). Default 1.0.
    pub max_grad_norm: f64,
    /// Clipped value loss `max((V − R)², (V_clip − R)²)`. Default true.
    pub use_clipped_value_loss: bool,
    /// Normalize advantages per minibatch instead of over the whole rollout. Default false.
    pub normalize_advantage_per_mini_batch: bool,
    /// Initial action std of the Gaussian head. Default 1.0.
    pub init_noise_std: f64,
    /// Lower bound of the action std (the log-std is clamped). Default 1e-6 (rsl_rl's range).
    pub min_std: f64,
    /// Hidden widths of the actor MLP. Default [256, 256, 256].
    pub actor_hidden_dims: Vec<usize>,
    /// Hidden widths of the critic MLP. Default [256, 256, 256].
    pub critic_hidden_dims: Vec<usize>,
    /// Hidden activation. Default "elu".
    pub activation: Activation,
    /// Running mean/std normalization of actor and critic observations. Default false.
    pub empirical_normalization: bool,
    /// `"lstm"` or `"gru"` core before each MLP; absent: feed-forward. Default absent.
    pub rnn_type: Option<RnnKind>,
    /// RNN hidden size. Default 256.
    pub rnn_hidden_dim: usize,
    /// Stacked RNN layers. Default 1.
    pub rnn_num_layers: usize,
    /// Time-out bootstrap, see [`TimeoutBootstrap`]. Default "final_obs".
    pub timeout_bootstrap: TimeoutBootstrap,
    /// Threads computing the gradient chunks of a minibatch, and the two row parts of the
    /// rollout's batched inference (the result does not depend on it). Default 1.
    pub update_threads: usize,
    /// Left–right symmetry (rsl_rl's `symmetry_cfg`, the `[ppo.symmetry]` table); needs an env
    /// with a mirror ([`crate::envs::Env::mirror`]). Default absent: off.
    pub symmetry: Option<SymmetryConfig>,
    /// Online state estimator over the observation's past rows (the `[ppo.estimator]`
    /// table; the env must append `history` past rows, `env.obs_history`). Default absent.
    pub estimator: Option<EstimatorConfig>,
    /// Images at the end of the actor's observation rows (the `[ppo.actor_images]` table): a
    /// shared conv encoder turns each into a latent before the actor's RNN or MLP, as in the
    /// distilled parkour student. Needs `empirical_normalization = false` and no estimator.
    /// Default absent.
    pub actor_images: Option<ImageInput>,
    /// Iterations at the start of training in which only the critic learns (the actor, its
    /// std and the learning rate stay as they are): the critic's pre-training before a
    /// fine-tune of a distilled actor (parkour-multi-expert-distillation.md §3.4). Default 0.
    pub critic_warmup_iterations: usize,
    /// Parameter-name prefixes of the policy that take no optimizer step (a whole component
    /// of the dotted name: `"encoder"`, `"actor_rnn"`; `ActorCritic::named_tensors` lists the
    /// names), as when fine-tuning only the MLP head of a distilled student. Each must match
    /// a parameter. Default empty.
    pub frozen: Vec<String>,
}

/// The online state estimator of beam-walking-rl.md's fig. 1: the `history` past rows of
/// the actor observation (each an observation with its last actions, i.e. the
/// state–action history, as the env appends them with `obs_history`) → a latent `Z`, and
/// the actor MLP reads `[o_t | Z]`. Each past row goes through one shared embedding
/// (Linear `D → embed_dim` + the activation), the `history · embed_dim` embeddings through
/// an MLP (`hidden_dims`, then `latent_dim` outputs, linear). It is trained jointly with the
/// actor by the PPO loss (its parameters are in the actor's group), needing no privileged
/// targets. The critic reads the privileged observation, which has no history.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EstimatorConfig {
    /// Past rows `H` after the current one; 0 turns the estimator off (a `--config` file
    /// cannot remove a table the example's recipe has). Default 50.
    pub history: usize,
    /// Width of a row's embedding. Default 8.
    pub embed_dim: usize,
    /// Hidden widths of the MLP over the embeddings. Default `[64]`.
    pub hidden_dims: Vec<usize>,
    /// Width of `Z`. Default 16.
    pub latent_dim: usize,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig { history: 50, embed_dim: 8, hidden_dims: vec![64], latent_dim: 16 }
    }
}

/// How PPO uses the env's left–right mirror (Mittal et al. 2024, rsl_rl's symmetry
/// extension). With `use_data_augmentation` every minibatch is doubled by the mirrored
/// transitions — mirrored observations, critic observations and actions, with the
/// advantages, returns, old values and old log-probabilities of the originals — so the
/// policy learns each command and its mirror image from the same data. With
/// `use_mirror_loss` the loss gains `mirror_loss_coeff · mean((μ(m(o)) − m(μ(o)))²)`, the
/// actor's mean on mirrored observations against the mirrored mean (held constant).
/// With neither, the mirror loss is only measured (`UpdateStats::symmetry_loss`). The
/// adaptive learning rate, KL and ratio statistics read the original rows only.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SymmetryConfig {
    /// Add the mirrored transitions to every minibatch. Default true.
    pub use_data_augmentation: bool,
    /// Add the mirror loss. Default false.
    pub use_mirror_loss: bool,
    /// Weight of the mirror loss. Default 0.1.
    pub mirror_loss_coeff: f64,
}

impl Default for SymmetryConfig {
    fn default() -> Self {
        SymmetryConfig { use_data_augmentation: true, use_mirror_loss: false, mirror_loss_coeff: 0.1 }
    }
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            num_steps_per_env: 24,
            num_learning_epochs: 5,
            num_mini_batches: 4,
            clip_param: 0.2,
            gamma: 0.99,
            lam: 0.95,
            value_loss_coef: 1.0,
            entropy_coef: 0.01,
            learning_rate: 1e-3,
            schedule: Schedule::Adaptive,
            desired_kl: 0.01,
            min_lr: 1e-5,
            max_lr: 1e-2,
            max_grad_norm: 1.0,
            use_clipped_value_loss: true,
            normalize_advantage_per_mini_batch: false,
            init_noise_std: 1.0,
            min_std: 1e-6,
            actor_hidden_dims: vec![256, 256, 256],
            critic_hidden_dims: vec![256, 256, 256],
            activation: Activation::Elu,
            empirical_normalization: false,
            rnn_type: None,
            rnn_hidden_dim: 256,
            rnn_num_layers: 1,
            timeout_bootstrap: TimeoutBootstrap::FinalObs,
            update_threads: 1,
            symmetry: None,
            estimator: None,
            actor_images: None,
            critic_warmup_iterations: 0,
            frozen: Vec::new(),
        }
    }
}

impl PpoConfig {
    /// The estimator's config when it is on (a table with `history ≥ 1`).
    pub fn active_estimator(&self) -> Option<&EstimatorConfig> {
        self.estimator.as_ref().filter(|e| e.history > 0)
    }

    /// Errors naming the first invalid field.
    pub fn validate(&self, num_envs: usize) -> Result<()> {
        let bad = |f: &str, msg: String| Err(Error::Config { field: format!("ppo.{f}"), msg });
        if self.num_steps_per_env == 0 || self.num_learning_epochs == 0 || self.num_mini_batches == 0 {
            return bad("num_steps_per_env/num_learning_epochs/num_mini_batches", "must all be ≥ 1".into());
        }
        let (rows, mb) = (if self.rnn_type.is_some() { num_envs } else { num_envs * self.num_steps_per_env }, self.num_mini_batches);
        if rows < mb {
            return bad(
                "num_mini_batches",
                format!("{mb} minibatches need at least as many {} ({rows})", if self.rnn_type.is_some() { "envs" } else { "transitions" }),
            );
        }
        if let Some(sym) = &self.symmetry {
            if self.rnn_type.is_some() {
                return bad("symmetry", "is not supported with a recurrent policy (rnn_type)".into());
            }
            if !(sym.mirror_loss_coeff >= 0.0 && sym.mirror_loss_coeff.is_finite()) {
                return bad("symmetry.mirror_loss_coeff", format!("must be ≥ 0 and finite, got {}", sym.mirror_loss_coeff));
            }
        }
        if let Some(e) = self.active_estimator() {
            if self.rnn_type.is_some() {
                return bad("estimator", "is not supported with a recurrent policy (rnn_type): the RNN already has a memory".into());
            }
            if e.embed_dim == 0 || e.latent_dim == 0 || e.hidden_dims.contains(&0) {
                return bad("estimator", format!("embed_dim, latent_dim and hidden_dims must be ≥ 1, got {e:?}"));
            }
        }
        if let Some(im) = &self.actor_images {
            im.validate("ppo.actor_images")?;
            if self.empirical_normalization || self.active_estimator().is_some() || self.symmetry.is_some() {
                return bad("actor_images", "works without empirical_normalization, estimator and symmetry".into());
            }
        }
        for (f, v) in [("gamma", self.gamma), ("lam", self.lam)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(f, format!("must be in [0, 1], got {v}"));
            }
        }
        for (f, v) in [
            ("clip_param", self.clip_param),
            ("learning_rate", self.learning_rate),
            ("desired_kl", self.desired_kl),
            ("max_grad_norm", self.max_grad_norm),
            ("init_noise_std", self.init_noise_std),
            ("min_std", self.min_std),
        ] {
            if !(v > 0.0 && v.is_finite()) {
                return bad(f, format!("must be positive and finite, got {v}"));
            }
        }
        Ok(())
    }
}

/// Averages over all minibatch updates of one [`Ppo::update`] (the health metrics).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct UpdateStats {
    pub value_loss: f64,
    pub surrogate_loss: f64,
    pub entropy: f64,
    /// KL(old‖new) of the adaptive schedule, mean over minibatches.
    pub kl: f64,
    /// CleanRL's `mean((ρ − 1) − log ρ)`.
    pub approx_kl: f64,
    /// Fraction of ratios outside `[1 − ε, 1 + ε]`.
    pub clip_fraction: f64,
    /// `1 − Var(R − V)/Var(R)` over the rollout.
    pub explained_variance: f64,
    /// Mean action std after the update (0 for Categorical).
    pub mean_std: f64,
    /// Learning rate after the update.
    pub learning_rate: f64,
    /// Mean pre-clip gradient norm (all groups).
    pub grad_norm: f64,
    /// `mean((μ(m(o)) − m(μ(o)))²)` over the minibatches, with the env's mirror `m` (0
    /// without symmetry): how far the actor is from mirror-symmetric.
    pub symmetry_loss: f64,
    /// `max |ρ − 1|` on the first minibatch: 0 up to rounding when collection and update
    /// see the same policy (pitfalls P4, P5).
    pub first_ratio_dev: f64,
}

/// The PPO learner: actor–critic, optimizer, rollout storage and the RNG of action sampling
/// and minibatch shuffling.
pub struct Ppo {
    pub config: PpoConfig,
    pub policy: ActorCritic,
    pub optimizer: Optimizer<f32>,
    pub storage: RolloutStorage,
    pub rng: ChaCha8Rng,
    /// Current learning rate (adapted by the schedule; saved in checkpoints).
    pub learning_rate: f64,
    /// While set, updates leave the actor group alone (see
    /// [`PpoConfig::critic_warmup_iterations`], which the runner applies through it).
    pub freeze_actor: bool,
    /// Current recurrent states `[N × S]` (empty when feed-forward).
    pub actor_state: Vec<f32>,
    pub critic_state: Vec<f32>,
    scratch: InferScratch,
    /// The two row parts of the rollout's batched inference (on the update pool).
    split: [InferScratch; 2],
    /// Actor outputs `[N × out]` and values `[N]` of the last batched inference.
    act_out: Vec<f32>,
    value_out: Vec<f32>,
    tmp_obs: Vec<f32>,
    tmp_state: Vec<f32>,
    tapes: Vec<Tape<f32>>,
    pool: Option<rayon::ThreadPool>,
    last_ev: f64,
    shard: Shard,
    grad_buf: Vec<f32>,
    mirror: Option<Mirror>,
}

impl Ppo {
    /// A learner for `num_envs` envs. `critic_dim` is the privileged critic observation width
    /// (`None`: the critic reads the policy observation). Network init and sampling derive
    /// from `seed`.
    pub fn new(
        config: PpoConfig,
        obs_dim: usize,
        critic_dim: Option<usize>,
        action: ActionKind,
        num_envs: usize,
        seed: u64,
    ) -> Result<Self> {
        Self::new_sharded(config, obs_dim, critic_dim, action, num_envs, seed, Shard::single(num_envs))
    }

    /// [`Ppo::new`] for one rank of data-parallel training: `num_envs` local envs at
    /// `shard.first_env` of `shard.total_envs` (see [`super::comm`]). Every rank must be built
    /// with the same config and seed; they then start from identical parameters.
    pub fn new_sharded(
        config: PpoConfig,
        obs_dim: usize,
        critic_dim: Option<usize>,
        action: ActionKind,
        num_envs: usize,
        seed: u64,
        shard: Shard,
    ) -> Result<Self> {
        shard.check(num_envs)?;
        config.validate(shard.total_envs)?;
        let mut init_rng = ChaCha8Rng::seed_from_u64(seed);
        let policy = ActorCritic::new(obs_dim, critic_dim, action, &config, &mut init_rng)?;
        for f in &config.frozen {
            let mut hit = false;
            policy.visit("", &mut |n, _| hit |= is_under(n, f));
            if !hit {
                let names: Vec<String> = policy.named_tensors().into_iter().map(|(n, _)| n).collect();
                return Err(Error::Config {
                    field: "ppo.frozen".into(),
                    msg: format!("`{f}` names no parameter of the policy ({names:?})"),
                });
            }
        }
        let g = |name: &str, lr| ParamGroup::new(name, lr).max_grad_norm(config.max_grad_norm);
        let optimizer = Optimizer::new(
            OptimKind::adam(),
            g("actor", config.learning_rate).prefix("encoder").prefix("actor").prefix("actor_rnn").prefix("estimator").prefix("dist"),
        )?
        .with_group(g("critic", config.learning_rate).prefix("critic").prefix("critic_rnn"))?;
        let pool = update_pool(config.update_threads, "ppo-update", "Ppo::new")?;
        let (sa, sc) = policy.state_dims();
        let cd = if critic_dim.is_some() { policy.critic_dim } else { 0 };
        let storage = RolloutStorage::new(config.num_steps_per_env, num_envs, obs_dim, cd, action.env_dim(), action.dist_dim(), sa, sc);
        Ok(Ppo {
            learning_rate: config.learning_rate,
            config,
            policy,
            optimizer,
            storage,
            rng: ChaCha8Rng::seed_from_u64(crate::envs::derive_seed(seed, 1)),
            freeze_actor: false,
            actor_state: vec![0.0; num_envs * sa],
            critic_state: vec![0.0; num_envs * sc],
            scratch: InferScratch::default(),
            split: Default::default(),
            act_out: Vec::new(),
            value_out: Vec::new(),
            tmp_obs: Vec::new(),
            tmp_state: Vec::new(),
            tapes: Vec::new(),
            pool,
            last_ev: f64::NAN,
            shard,
            grad_buf: Vec::new(),
            mirror: None,
        })
    }

    /// Gives the learner the env's left–right mirror, which `config.symmetry` uses. Errors
    /// when its widths do not match the observation, critic observation or action, or when
    /// the actions are discrete.
    pub fn set_mirror(&mut self, mirror: Mirror) -> Result<()> {
        let st = &self.storage;
        let ActionKind::Continuous(a) = self.policy.action else {
            return Err(Error::Config { field: "ppo.symmetry".into(), msg: "needs continuous actions".into() });
        };
        mirror.obs.check(st.obs_dim, "observation mirror")?;
        mirror.action.check(a, "action mirror")?;
        if st.critic_dim > 0 {
            let p = mirror.privileged.as_ref().ok_or_else(|| {
                Error::invalid("Ppo::set_mirror", "the critic reads a privileged observation that the mirror does not map")
            })?;
            p.check(st.critic_dim, "privileged observation mirror")?;
        }
        self.mirror = Some(mirror);
        Ok(())
    }

    /// Where this learner's envs sit among the job's (one process: all of them).
    pub fn shard(&self) -> &Shard {
        &self.shard
    }

    pub fn num_envs(&self) -> usize {
        self.storage.num_envs
    }

    /// Zeroes every recurrent state (new episodes everywhere).
    pub fn reset_states(&mut self) {
        self.actor_state.iter_mut().for_each(|v| *v = 0.0);
        self.critic_state.iter_mut().for_each(|v| *v = 0.0);
    }

    /// Samples actions for raw observations `obs [N × obs_dim]` (critic observations
    /// `critic_obs [N × critic_dim]` for an asymmetric critic), records the transition's
    /// inputs and returns the actions `[N × env_dim]` to pass to the env (Categorical: the
    /// index as `f32`). Errors with [`Error::NonFinite`] if an action is not finite, naming
    /// the first non-finite parameter if there is one.
    pub fn act(&mut self, obs: &[f32], critic_obs: Option<&[f32]>) -> Result<&[f32]> {
        let st = &mut self.storage;
        if st.is_full() {
            return Err(Error::invalid("Ppo::act", "the rollout storage is full; call compute_returns and update"));
        }
        let (t, n) = (st.step, st.num_envs);
        RolloutStorage::block(&mut st.obs, t, n, st.obs_dim).copy_from_slice(obs);
        if st.critic_dim > 0 {
            let c = critic_obs.ok_or_else(|| Error::invalid("Ppo::act", "asymmetric critic needs critic observations"))?;
            RolloutStorage::block(&mut st.critic_obs, t, n, st.critic_dim).copy_from_slice(c);
        }
        RolloutStorage::block(&mut st.actor_states, t, n, st.actor_state_dim).copy_from_slice(&self.actor_state);
        RolloutStorage::block(&mut st.critic_states, t, n, st.critic_state_dim).copy_from_slice(&self.critic_state);

        // the batch in two row parts on the update pool's threads, which idle while the
        // rollout runs (the same bits as one call)
        self.policy.actor_infer_split(self.pool.as_ref(), obs, n, &mut self.actor_state, &mut self.split, &mut self.act_out)?;
        let out = &self.act_out;
        // Env g's draws start at word g·w of this step's block of the sampling stream, on
        // every rank (a Gaussian action: 2 f64 per element = 4 words; Categorical: 1 f64).
        let w = match self.policy.action {
            ActionKind::Continuous(a) => 4 * a as u128,
            ActionKind::Discrete(_) => 2,
        };
        let (first, total) = (self.shard.first_env as u128, self.shard.total_envs as u128);
        let p0 = self.rng.get_word_pos();
        self.rng.set_word_pos(p0 + first * w);
        let actions = RolloutStorage::block(&mut st.actions, t, n, st.act_dim);
        let lps = &mut st.log_probs[t * n..(t + 1) * n];
        let params = RolloutStorage::block(&mut st.dist_params, t, n, st.dist_dim);
        match self.policy.action {
            ActionKind::Continuous(a) => {
                let std = self.policy.action_std();
                let log_norm: f64 = std.iter().map(|s| (*s as f64).ln() + 0.5 * (2.0 * std::f64::consts::PI).ln()).sum();
                for i in 0..n {
                    let (mu, act, par) =
                        (&out[i * a..(i + 1) * a], &mut actions[i * a..(i + 1) * a], &mut params[i * 2 * a..(i + 1) * 2 * a]);
                    // a = μ + σ·ε, log π(a) = −Σ (ε²/2 + log σ + ½ log 2π)
                    let mut q = 0.0;
                    for j in 0..a {
                        let eps = init::normal(&mut self.rng);
                        act[j] = mu[j] + std[j] * eps as f32;
                        q += 0.5 * eps * eps;
                    }
                    lps[i] = (-q - log_norm) as f32;
                    par[..a].copy_from_slice(mu);
                    par[a..].copy_from_slice(&std);
                }
            }
            ActionKind::Discrete(k) => {
                for i in 0..n {
                    let logits = &out[i * k..(i + 1) * k];
                    let idx = categorical_sample(logits, &mut self.rng);
                    actions[i] = idx as f32;
                    lps[i] = log_softmax_at(logits, idx);
                    params[i * k..(i + 1) * k].copy_from_slice(logits);
                }
            }
        }
        if self.rng.get_word_pos() != p0 + (first + n as u128) * w {
            return Err(Error::invalid("Ppo::act", "action sampling used an unexpected number of random words (rand changed?)"));
        }
        self.rng.set_word_pos(p0 + total * w);
        if let Some(k) = actions.iter().position(|v| !v.is_finite()) {
            let origin = match self.policy.first_non_finite_param() {
                Some(p) => format!("parameter `{p}`"),
                None => format!("action of env {} (policy output from finite parameters; observation normalizer?)", k / st.act_dim),
            };
            return Err(Error::NonFinite { origin });
        }
        let cobs = if st.critic_dim > 0 { &st.critic_obs[t * n * st.critic_dim..(t + 1) * n * st.critic_dim] } else { obs };
        self.policy.critic_infer_split(self.pool.as_ref(), cobs, n, &mut self.critic_state, &mut self.split, &mut self.value_out)?;
        st.values[t * n..(t + 1) * n].copy_from_slice(&self.value_out);
        Ok(&st.actions[t * n * st.act_dim..(t + 1) * n * st.act_dim])
    }

    /// Records the outcome of the step started by [`Ppo::act`]: `rewards`, `terminated`,
    /// `truncated` `[N]`, and the final critic observations `[N × critic_dim]` (rows read
    /// only where `truncated && !terminated`). Applies the time-out bootstrap, marks dones
    /// and zeroes the recurrent states of done envs.
    pub fn process_env_step(&mut self, rewards: &[f32], terminated: &[bool], truncated: &[bool], final_critic_obs: &[f32]) -> Result<()> {
        let (t, n) = (self.storage.step, self.storage.num_envs);
        if let Some(i) = rewards.iter().position(|r| !r.is_finite()) {
            return Err(Error::NonFinite { origin: format!("reward of env {i} ({})", rewards[i]) });
        }
        let gamma = self.config.gamma as f32;
        let st = &mut self.storage;
        let row = t * n;
        st.rewards[row..row + n].copy_from_slice(rewards);
        for i in 0..n {
            st.dones[row + i] = terminated[i] || truncated[i];
        }
        let cut: Vec<usize> = (0..n).filter(|&i| truncated[i] && !terminated[i]).collect();
        if !cut.is_empty() {
            match self.config.timeout_bootstrap {
                TimeoutBootstrap::None => {}
                TimeoutBootstrap::CurrentState => cut.iter().for_each(|&i| st.rewards[row + i] += gamma * st.values[row + i]),
                TimeoutBootstrap::FinalObs => {
                    let cd = self.policy.critic_dim;
                    rollout::gather_rows(final_critic_obs, cd, &cut, &mut self.tmp_obs);
                    // The critic continues from its state after s_t, on a copy, so the
                    // bootstrap pass does not disturb the recurrent state (pitfall P3).
                    rollout::gather_rows(&self.critic_state, st.critic_state_dim, &cut, &mut self.tmp_state);
                    let v = self.policy.critic_infer(&self.tmp_obs, cut.len(), &mut self.tmp_state, &mut self.scratch)?;
                    for (&i, &vi) in cut.iter().zip(v) {
                        st.rewards[row + i] += gamma * vi;
                    }
                }
            }
        }
        let dones = &st.dones[row..row + n];
        for (states, w) in [(&mut self.actor_state, st.actor_state_dim), (&mut self.critic_state, st.critic_state_dim)] {
            if w > 0 {
                for (s, &d) in states.chunks_exact_mut(w).zip(dones) {
                    if d {
                        s.iter_mut().for_each(|v| *v = 0.0);
                    }
                }
            }
        }
        st.step += 1;
        Ok(())
    }

    /// GAE over the full rollout with `V(last_critic_obs)` `[N × critic_dim]` as the value
    /// after the last step, then (unless per-minibatch) advantage normalization.
    pub fn compute_returns(&mut self, last_critic_obs: &[f32]) -> Result<()> {
        let n = self.storage.num_envs;
        if !self.storage.is_full() {
            return Err(Error::invalid(
                "Ppo::compute_returns",
                format!("rollout has {} of {} steps", self.storage.step, self.storage.num_steps),
            ));
        }
        self.tmp_state.clear();
        self.tmp_state.extend_from_slice(&self.critic_state);
        self.policy.critic_infer_split(
            self.pool.as_ref(),
            last_critic_obs,
            n,
            &mut self.tmp_state,
            &mut self.split,
            &mut self.value_out,
        )?;
        let last = &self.value_out;
        let st = &mut self.storage;
        rollout::compute_gae(
            &st.rewards,
            &st.values,
            &st.dones,
            last,
            n,
            self.config.gamma as f32,
            self.config.lam as f32,
            &mut st.advantages,
            &mut st.returns,
        );
        if let Some(k) = st.returns.iter().position(|r| !r.is_finite()) {
            return Err(Error::NonFinite { origin: format!("return of env {} at step {} (reward scale or value overflow)", k % n, k / n) });
        }
        self.last_ev = rollout::explained_variance(&st.values, &st.returns);
        if !self.config.normalize_advantage_per_mini_batch {
            let c = &self.shard.comm;
            rollout::normalize_advantages_reduced(&mut st.advantages, &mut |b| c.all_reduce_sum_f64(b))?;
        }
        Ok(())
    }

    /// `num_learning_epochs × num_mini_batches` gradient steps on the stored rollout, then
    /// the normalizer update (P4) and a cleared storage.
    pub fn update(&mut self) -> Result<UpdateStats> {
        self.update_with(&mut |_| Ok(()))
    }

    /// [`Ppo::update`] that calls `after_step(lr)` after every minibatch's optimizer step,
    /// with the learning rate that step used (AMP steps its discriminator there, so that the
    /// adaptive schedule moves both).
    pub fn update_with(&mut self, after_step: &mut dyn FnMut(f64) -> Result<()>) -> Result<UpdateStats> {
        let cfg = self.config.clone();
        let st = &self.storage;
        let (n, tsteps) = (st.num_envs, st.num_steps);
        let mut nobs = Vec::new();
        self.policy.normalize_obs(&st.obs, &mut nobs)?;
        let mut ncobs = Vec::new();
        if st.critic_dim > 0 {
            self.policy.normalize_critic_obs(&st.critic_obs, &mut ncobs)?;
        }
        let sym = match (&cfg.symmetry, &self.mirror) {
            (None, _) => None,
            (Some(_), None) => {
                return Err(Error::Config {
                    field: "ppo.symmetry".into(),
                    msg: "is set but the learner was given no mirror (Ppo::set_mirror)".into(),
                });
            }
            (Some(c), Some(m)) => {
                let (mut raw, mut obs, mut cobs) = (Vec::new(), Vec::new(), Vec::new());
                m.obs.extend_rows(&st.obs, &mut raw);
                self.policy.normalize_obs(&raw, &mut obs)?;
                if let (true, Some(p)) = (st.critic_dim > 0, &m.privileged) {
                    raw.clear();
                    p.extend_rows(&st.critic_obs, &mut raw);
                    self.policy.normalize_critic_obs(&raw, &mut cobs)?;
                }
                Some(loss::Mirrored { cfg: c.clone(), mirror: m.clone(), nobs: obs, ncobs: cobs })
            }
        };
        let recurrent = self.policy.is_recurrent();
        let world = self.shard.comm.size();
        // (local rows, local envs of a recurrent minibatch, rows of the minibatch on all ranks)
        let batches: Vec<(Vec<usize>, Vec<usize>, usize)> = if recurrent {
            (0..cfg.num_learning_epochs)
                .flat_map(|_| {
                    (0..cfg.num_mini_batches).map(|k| {
                        let (r, e) = rollout::env_minibatch(tsteps, n, cfg.num_mini_batches, k);
                        let all = r.len() * world;
                        (r, e, all)
                    })
                })
                .collect()
        } else {
            let (first, total) = (self.shard.first_env, self.shard.total_envs);
            rollout::shuffled_minibatches(tsteps * total, cfg.num_learning_epochs, cfg.num_mini_batches, &mut self.rng)
                .into_iter()
                .map(|g| {
                    let all = g.len();
                    let local = if total == n {
                        g
                    } else {
                        // global row t·total + e → local row t·n + (e − first), permutation order kept
                        g.into_iter()
                            .filter(|&r| (first..first + n).contains(&(r % total)))
                            .map(|r| r / total * n + r % total - first)
                            .collect()
                    };
                    (local, Vec::new(), all)
                })
                .collect()
        };
        let mut stats = UpdateStats::default();
        for (k, (rows, envs, all)) in batches.iter().enumerate() {
            let mb = self.minibatch_step(&cfg, rows, envs, *all, &nobs, &ncobs, sym.as_ref(), k)?;
            after_step(self.learning_rate)?;
            if k == 0 {
                stats.first_ratio_dev = mb.first_ratio_dev;
            }
            stats.value_loss += mb.value_loss;
            stats.surrogate_loss += mb.surrogate_loss;
            stats.entropy += mb.entropy;
            stats.kl += mb.kl;
            stats.approx_kl += mb.approx_kl;
            stats.clip_fraction += mb.clip_fraction;
            stats.grad_norm += mb.grad_norm;
            stats.symmetry_loss += mb.symmetry_loss;
        }
        let m = batches.len() as f64;
        for v in [
            &mut stats.value_loss,
            &mut stats.surrogate_loss,
            &mut stats.entropy,
            &mut stats.kl,
            &mut stats.approx_kl,
            &mut stats.clip_fraction,
            &mut stats.grad_norm,
            &mut stats.symmetry_loss,
        ] {
            *v /= m;
        }
        if let Some(p) = self.policy.first_non_finite_param() {
            return Err(Error::NonFinite { origin: format!("parameter `{p}` after the update") });
        }
        let critic_obs = (self.storage.critic_dim > 0).then_some(self.storage.critic_obs.as_slice());
        let c = &self.shard.comm;
        self.policy.update_normalizers_reduced(&self.storage.obs, critic_obs, &mut |b| c.all_reduce_sum_f64(b))?;
        self.storage.clear();
        stats.explained_variance = self.last_ev;
        let std = self.policy.action_std();
        stats.mean_std = if std.is_empty() { 0.0 } else { std.iter().map(|&s| s as f64).sum::<f64>() / std.len() as f64 };
        stats.learning_rate = self.learning_rate;
        Ok(stats)
    }

    /// One minibatch: forward, losses and gradients in `GRAD_CHUNKS` fixed chunks (on the
    /// update pool when there is one; the sum is taken in chunk order, so the result does
    /// not depend on the thread count), summed over ranks, then KL → adaptive lr → clipped
    /// Adam step. `all_rows` is the minibatch's size over all ranks.
    #[allow(clippy::too_many_arguments)]
    fn minibatch_step(
        &mut self,
        cfg: &PpoConfig,
        rows: &[usize],
        envs: &[usize],
        all_rows: usize,
        nobs: &[f32],
        ncobs: &[f32],
        sym: Option<&loss::Mirrored>,
        k: usize,
    ) -> Result<UpdateStats> {
        let st = &self.storage;
        let mut adv: Vec<f32> = rows.iter().map(|&i| st.advantages[i]).collect();
        if cfg.normalize_advantage_per_mini_batch {
            let c = &self.shard.comm;
            rollout::normalize_advantages_reduced(&mut adv, &mut |b| c.all_reduce_sum_f64(b))?;
        }
        let block = st.num_envs.min(self.shard.total_envs.div_ceil(GRAD_CHUNKS)).max(1);
        let chunks = loss::split(st, rows, envs, &adv, GRAD_CHUNKS, block);
        let total = all_rows as f32;
        let policy = &self.policy;
        let outs = run_on_tapes(self.pool.as_ref(), &chunks, &mut self.tapes, |_, c, tape| {
            loss::chunk_pass(policy, st, cfg, nobs, ncobs, sym, c, c.rows.len() as f32 / total, tape, k)
        });
        let mut mb = UpdateStats::default();
        let mut grads: Option<crate::nets::Grads<f32>> = None;
        for o in outs {
            let o = o?;
            mb.value_loss += o.value_loss;
            mb.surrogate_loss += o.surrogate_loss;
            mb.entropy += o.entropy;
            mb.kl += o.kl_sum;
            mb.approx_kl += o.approx_kl_sum;
            mb.clip_fraction += o.clip_sum;
            mb.symmetry_loss += o.symmetry_loss;
            mb.first_ratio_dev = mb.first_ratio_dev.max(o.max_ratio_dev);
            match &mut grads {
                Some(g) => g.accumulate(o.grads),
                None => grads = Some(o.grads),
            }
        }
        let mut grads = grads.unwrap_or_default();
        if self.shard.is_distributed() {
            let comm = self.shard.comm.as_ref();
            comm::all_reduce_grads(comm, &self.policy, &mut grads, &mut self.grad_buf)?;
            let mut s = [mb.value_loss, mb.surrogate_loss, mb.entropy, mb.kl, mb.approx_kl, mb.clip_fraction, mb.symmetry_loss];
            comm.all_reduce_sum_f64(&mut s)?;
            [mb.value_loss, mb.surrogate_loss, mb.entropy, mb.kl, mb.approx_kl, mb.clip_fraction, mb.symmetry_loss] = s;
        }
        let r = all_rows as f64;
        mb.kl /= r;
        mb.approx_kl /= r;
        mb.clip_fraction /= r;
        // KL(old‖new) with the parameters before this minibatch's step → adaptive lr.
        if self.freeze_actor {
            // the critic's pre-training: the actor group takes no step, the schedule waits
            self.optimizer.set_lr("actor", 0.0)?;
        } else if cfg.schedule == Schedule::Adaptive {
            self.learning_rate = adapt_lr(self.learning_rate, mb.kl, cfg);
            self.optimizer.set_lr_all(self.learning_rate)?;
        }
        // frozen parameters: no gradient, so no step and no moment update
        if !cfg.frozen.is_empty() {
            self.policy.visit("", &mut |n, p| {
                if cfg.frozen.iter().any(|f| is_under(n, f)) {
                    grads.remove_param(p);
                }
            });
        }
        let step = self.optimizer.step(&mut self.policy, &grads)?;
        if self.freeze_actor {
            self.optimizer.set_lr("actor", self.learning_rate)?;
        }
        mb.grad_norm = step.total_grad_norm();
        Ok(mb)
    }
}

/// The rayon pool of an update on `threads` threads (`None` for 0 or 1: the caller's
/// thread), its threads named `{name}-{i}`; `op` names the caller in the error.
pub(crate) fn update_pool(threads: usize, name: &'static str, op: &'static str) -> Result<Option<rayon::ThreadPool>> {
    match threads {
        0 | 1 => Ok(None),
        t => rayon::ThreadPoolBuilder::new()
            .num_threads(t)
            .thread_name(move |i| format!("{name}-{i}"))
            .build()
            .map(Some)
            .map_err(|e| Error::invalid(op, format!("cannot build the update pool: {e}"))),
    }
}

/// `f(i, &items[i], tape)` for every item, each on its own tape of `tapes` (grown to
/// `items.len()` and kept for their buffers), the results in item order: on `pool`'s
/// workers when there is one, else in turn on the calling thread. The update's gradient
/// chunks run through it, so their results do not depend on the pool.
pub(crate) fn run_on_tapes<I: Sync, R: Send>(
    pool: Option<&rayon::ThreadPool>,
    items: &[I],
    tapes: &mut Vec<Tape<f32>>,
    f: impl Fn(usize, &I, &mut Tape<f32>) -> R + Sync,
) -> Vec<R> {
    if tapes.len() < items.len() {
        tapes.resize_with(items.len(), Tape::new);
    }
    let tapes = &mut tapes[..items.len()];
    match pool {
        Some(pool) => {
            use rayon::prelude::*;
            pool.install(|| items.par_iter().zip(tapes.par_iter_mut()).enumerate().map(|(i, (x, t))| f(i, x, t)).collect())
        }
        None => items.iter().zip(tapes.iter_mut()).enumerate().map(|(i, (x, t))| f(i, x, t)).collect(),
    }
}

/// rsl_rl's adaptive rule: `lr/1.5` (≥ `min_lr`) when `KL > 2·desired_kl`, `lr·1.5`
/// (≤ `max_lr`) when `0 < KL < desired_kl/2`, else unchanged (also for a non-finite KL).
pub fn adapt_lr(lr: f64, kl: f64, cfg: &PpoConfig) -> f64 {
    if !kl.is_finite() {
        lr
    } else if kl > 2.0 * cfg.desired_kl {
        (lr / 1.5).max(cfg.min_lr)
    } else if kl > 0.0 && kl < cfg.desired_kl / 2.0 {
        (lr * 1.5).min(cfg.max_lr)
    } else {
        lr
    }
}

/// `log softmax(logits)[idx]` of one row.
pub(crate) fn log_softmax_at(logits: &[f32], idx: usize) -> f32 {
    let m = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let lse = logits.iter().map(|&l| ((l - m) as f64).exp()).sum::<f64>().ln() as f32 + m;
    logits[idx] - lse
}

/// Mean over rows of `KL(old‖new) = Σ p_old (log p_old − log p_new)` from logits `[rows × c]`.
pub(crate) fn categorical_kl_values(old: &[f32], new: &[f32], c: usize) -> f64 {
    let rows = old.len() / c;
    let mut total = 0.0;
    for (o, nw) in old.chunks_exact(c).zip(new.chunks_exact(c)) {
        for j in 0..c {
            let lo = log_softmax_at(o, j) as f64;
            total += lo.exp() * (lo - log_softmax_at(nw, j) as f64);
        }
    }
    total / rows.max(1) as f64
}
