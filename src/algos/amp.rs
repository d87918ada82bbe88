//! AMP — adversarial motion priors (Peng et al. 2021), as AMP_for_hardware trains it on
//! quadrupeds: a discriminator `D(s, s')` learns to tell expert state transitions from the
//! policy's, and its score becomes a *style* reward mixed into the task reward.
//!
//! # What one iteration does (with [`crate::algos::Runner`])
//! - **Collection**: after every env step the runner passes the step's AMP transitions
//!   `(s, s')` (`[N × A]` each; `s'` is read before an auto-reset, so an episode's terminal
//!   state is used, not the next episode's first one) to [`Amp::rewards`], which writes
//!   `d = D(norm(s), norm(s'))`, the style reward
//!   `r_style = reward_coef · dt · max(0, 1 − ¼·(d − 1)²)`
//!   and the mixed reward `r = (1 − task_reward_lerp)·r_style + task_reward_lerp·r_task`,
//!   then stores the pairs in the replay buffer ([`Amp::record`]).
//! - **Update**: after each PPO minibatch's optimizer step, [`Amp::update_minibatch`] takes
//!   one discriminator step at the same learning rate (the adaptive-KL schedule moves both):
//!   `L = ½·(mean((D(expert) − 1)²) + mean((D(policy) + 1)²)) + λ·mean(‖∇ₓD(x_expert)‖²)`
//!   (LSGAN targets ±1; zero-centred gradient penalty on expert inputs, through the tape's
//!   second-order gradients), on `batch_size` policy pairs from the replay buffer and as
//!   many expert pairs from the preloaded dataset. Then the AMP normalizer merges the
//!   minibatch's policy and expert states.
//!
//! # Units
//! Env rewards in this crate are already multiplied by the control period `dt` (legged_gym's
//! convention), so `reward_coef` is per second: the per-step style reward is `reward_coef·dt`
//! at most. With the Go2's 0.02 s period and the default 2.0 this keeps AMP_for_hardware's
//! ratio of style to task reward (its task weights are divided by dt before the ×dt).
//!
//! # Optimizer
//! AMP_for_hardware uses one Adam over the actor-critic and the discriminator, with weight
//! decay 1e-3 on the discriminator trunk and 1e-1 on its head and no gradient clipping of the
//! discriminator. Adam's update is per parameter, so a second Adam over the discriminator at
//! the PPO learning rate is the same algorithm; that is what [`Amp`] holds.
//!
//! # Exact resume
//! A checkpoint holds the discriminator, its Adam moments and the AMP normalizer. The replay
//! buffer is not saved: [`Amp::reset_at_boundary`] empties it and re-seeds the sampling RNG
//! at every checkpoint boundary (the runner's env reset), in straight and resumed runs alike.

use crate::envs::derive_seed;
use crate::nets::linear::{Activation, Linear};
use crate::nets::mlp::{Mlp, MlpConfig, MlpScratch};
use crate::nets::module::{Module, Param, join};
use crate::nets::normalizer::{Normalizer, NormalizerConfig};
use crate::nets::optim::{OptimKind, Optimizer, ParamGroup};
use crate::nets::{Checkpoint, Tape, Tensor};
use crate::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// AMP settings (the `[amp]` table). Defaults follow AMP_for_hardware's A1 config except
/// where a field says otherwise.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AmpConfig {
    /// Discriminator hidden widths. Default `[256, 128]`, not AMP_for_hardware's
    /// `[1024, 512]`: on two CPU cores the larger one makes a walk iteration (256 envs × 24
    /// steps, 20 discriminator steps of 1536 pairs) 4.4× slower, the smaller one 1.36×
    /// (`cargo bench --bench ppo -- amp_iteration_overhead`; docs/results.md).
    pub disc_hidden: Vec<usize>,
    /// Activation of the discriminator trunk. Default LeakyReLU (slope 0.01).
    pub disc_activation: Activation,
    /// Style reward scale per second (see the module docs). Default 2.0.
    pub reward_coef: f64,
    /// Share of the task reward in the mixed reward (`amp_task_reward_lerp`). Default 0.3.
    pub task_reward_lerp: f64,
    /// Gradient-penalty weight λ. Default 10.
    pub grad_penalty: f64,
    /// Adam weight decay (L2) of the discriminator trunk. Default 1e-3.
    pub trunk_weight_decay: f64,
    /// Adam weight decay (L2) of the discriminator head. Default 1e-1.
    pub head_weight_decay: f64,
    /// Policy pairs kept in the replay buffer. Default 100 000 (AMP_for_hardware's class
    /// default; its A1 config uses 1 M with 5480 envs).
    pub replay_buffer_size: usize,
    /// Expert pairs preloaded from the motion library at the env's `dt`. Default 200 000
    /// (AMP_for_hardware preloads 2 M; a tenth is ample for 20 s of motion and keeps memory at
    /// ≈ 70 MB).
    pub num_preload_transitions: usize,
    /// Pairs of each kind per discriminator step; `None`: `num_envs·num_steps_per_env /
    /// num_mini_batches`, as AMP_for_hardware. Default `None`.
    pub batch_size: Option<usize>,
    /// Clip of the AMP normalizer's output. Default 10.
    pub normalizer_clip: f64,
    /// Probability that an episode starts from a random expert frame (reference state
    /// initialization). The runner only carries it: the env applies it once given the
    /// motions (`LeggedEnv::set_reference_motion`, which the examples call for every env).
    /// Default 0.85 (AMP_for_hardware's A1 config).
    pub reference_state_init: f64,
}

impl Default for AmpConfig {
    fn default() -> Self {
        AmpConfig {
            disc_hidden: vec![256, 128],
            disc_activation: Activation::LeakyRelu,
            reward_coef: 2.0,
            task_reward_lerp: 0.3,
            grad_penalty: 10.0,
            trunk_weight_decay: 1e-3,
            head_weight_decay: 1e-1,
            replay_buffer_size: 100_000,
            num_preload_transitions: 200_000,
            batch_size: None,
            normalizer_clip: 10.0,
            reference_state_init: 0.85,
        }
    }
}

impl AmpConfig {
    /// Checks every field, naming the first bad one (`amp.<field>`).
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, msg: String| Err(Error::Config { field: format!("amp.{f}"), msg });
        if self.disc_hidden.is_empty() || self.disc_hidden.contains(&0) {
            return bad("disc_hidden", format!("needs at least one non-zero width, got {:?}", self.disc_hidden));
        }
        for (f, v) in [
            ("reward_coef", self.reward_coef),
            ("grad_penalty", self.grad_penalty),
            ("trunk_weight_decay", self.trunk_weight_decay),
            ("head_weight_decay", self.head_weight_decay),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return bad(f, format!("must be finite and ≥ 0, got {v}"));
            }
        }
        for (f, v) in [("task_reward_lerp", self.task_reward_lerp), ("reference_state_init", self.reference_state_init)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(f, format!("must lie in [0, 1], got {v}"));
            }
        }
        if !(self.normalizer_clip > 0.0) {
            return bad("normalizer_clip", format!("must be positive, got {}", self.normalizer_clip));
        }
        for (f, v) in [("replay_buffer_size", self.replay_buffer_size), ("num_preload_transitions", self.num_preload_transitions)] {
            if v == 0 {
                return bad(f, "must be ≥ 1".into());
            }
        }
        if self.batch_size == Some(0) {
            return bad("batch_size", "must be ≥ 1".into());
        }
        Ok(())
    }
}

/// `D(s, s')`: an MLP trunk (activation after every layer) and a linear scalar head.
/// Parameter names `trunk.layers.{i}.weight|bias`, `head.weight|bias`.
#[derive(Clone, Debug)]
pub struct Discriminator {
    pub trunk: Mlp<f32>,
    pub head: Linear<f32>,
}

impl Discriminator {
    /// For pairs of `amp_dim`-wide states (input `2·amp_dim`).
    pub fn new(amp_dim: usize, cfg: &AmpConfig, rng: &mut impl Rng) -> Result<Self> {
        let mut sizes = vec![2 * amp_dim];
        sizes.extend(&cfg.disc_hidden);
        let mc = MlpConfig { sizes, activation: cfg.disc_activation, layer_norm: false, output_activation: cfg.disc_activation };
        let trunk = Mlp::new(mc, rng)?;
        let head = Linear::new(*cfg.disc_hidden.last().unwrap_or(&1), 1, true, rng);
        Ok(Discriminator { trunk, head })
    }
    /// `x [rows, 2A] → d [rows, 1]` on the tape.
    pub fn forward(&self, tape: &mut Tape<f32>, x: crate::Var) -> Result<crate::Var> {
        let h = self.trunk.forward(tape, x)?;
        self.head.forward(tape, h)
    }
    /// Tape-free `x [rows × 2A] → d [rows]`.
    pub fn infer(&self, x: &[f32], rows: usize, scratch: &mut MlpScratch<f32>, out: &mut [f32]) -> Result<()> {
        let h = self.trunk.infer(x, rows, scratch)?;
        self.head.infer_into(h, rows, &mut out[..rows]);
        Ok(())
    }
}

impl Module<f32> for Discriminator {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<f32>)) {
        self.trunk.visit(&join(prefix, "trunk"), f);
        self.head.visit(&join(prefix, "head"), f);
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<f32>)) {
        self.trunk.visit_mut(&join(prefix, "trunk"), f);
        self.head.visit_mut(&join(prefix, "head"), f);
    }
}

/// The style reward of a discriminator score: `max(0, 1 − ¼·(d − 1)²)`, in [0, 1], 1 at the
/// expert target `d = 1`, 0 at and beyond the policy target `d = −1`.
pub fn style_reward(d: f32) -> f32 {
    (1.0 - 0.25 * (d - 1.0) * (d - 1.0)).max(0.0)
}

/// A circular buffer of `(s, s')` rows (`2A` wide); once full, new rows overwrite the oldest.
#[derive(Clone, Debug)]
pub struct ReplayBuffer {
    width: usize,
    capacity: usize,
    data: Vec<f32>,
    next: usize,
    len: usize,
}

impl ReplayBuffer {
    pub fn new(width: usize, capacity: usize) -> Self {
        ReplayBuffer { width, capacity, data: Vec::new(), next: 0, len: 0 }
    }
    /// Rows held (≤ capacity).
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    /// Drops every row.
    pub fn clear(&mut self) {
        self.next = 0;
        self.len = 0;
    }
    /// Appends `row` (`[width]`).
    pub fn push(&mut self, row: &[f32]) {
        let w = self.width;
        if self.data.len() < self.capacity * w && self.next * w == self.data.len() {
            self.data.extend_from_slice(row);
        } else {
            self.data[self.next * w..(self.next + 1) * w].copy_from_slice(row);
        }
        self.next = (self.next + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
    }
    /// Row `i` (`i < len`; oldest-first order is not kept once the buffer wrapped).
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.width..(i + 1) * self.width]
    }
    /// `n` rows drawn uniformly with replacement, appended to `out`.
    pub fn sample_into(&self, n: usize, rng: &mut impl Rng, out: &mut Vec<f32>) {
        for _ in 0..n {
            out.extend_from_slice(self.row(rng.random_range(0..self.len)));
        }
    }
}

/// Averages of one update's discriminator steps and one rollout's rewards.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AmpStats {
    /// LSGAN loss `½(…expert… + …policy…)`.
    pub loss: f64,
    /// `λ·mean(‖∇D‖²)`.
    pub grad_penalty: f64,
    /// Mean `D` on expert pairs (target +1) and on policy pairs (target −1).
    pub expert_d: f64,
    pub policy_d: f64,
    /// Mean per-step style reward `reward_coef·dt·max(…)` of the last rollout.
    pub style_reward: f64,
    /// Mean `D` of the last rollout's transitions.
    pub rollout_d: f64,
}

/// Column names of [`AmpStats`] in `metrics.csv`.
pub const AMP_METRIC_COLUMNS: [&str; 6] =
    ["AMP/disc_loss", "AMP/grad_penalty", "AMP/expert_d", "AMP/policy_d", "AMP/style_reward", "AMP/rollout_d"];

impl AmpStats {
    pub fn values(&self) -> [f64; 6] {
        [self.loss, self.grad_penalty, self.expert_d, self.policy_d, self.style_reward, self.rollout_d]
    }
}

/// The discriminator, its optimizer, the AMP normalizer, the replay buffer and the expert
/// dataset.
pub struct Amp {
    pub config: AmpConfig,
    pub disc: Discriminator,
    pub optimizer: Optimizer<f32>,
    /// Running mean/std of AMP states (`[A]`), applied to both halves of a pair.
    pub normalizer: Normalizer,
    pub replay: ReplayBuffer,
    /// Preloaded expert pairs `[M × 2A]`.
    expert: Vec<f32>,
    amp_dim: usize,
    dt: f64,
    seed: u64,
    rng: ChaCha8Rng,
    batch: usize,
    scratch: MlpScratch<f32>,
    tapes: Vec<Tape<f32>>,
    pool: Option<rayon::ThreadPool>,
    xbuf: Vec<f32>,
    dbuf: Vec<f32>,
    pol: Vec<f32>,
    exp: Vec<f32>,
    acc: AmpStats,
    steps: usize,
    reward_sum: f64,
    d_sum: f64,
    reward_count: usize,
    comm: std::sync::Arc<dyn super::Comm>,
    grad_buf: Vec<f32>,
}

impl Amp {
    /// A learner for `amp_dim`-wide states at control period `dt` (s), with expert pairs
    /// `expert [M × 2A]` (row = `s | s'`, `dt` apart) and discriminator steps of `batch`
    /// pairs (used when `config.batch_size` is `None`), computed on `threads` threads (the
    /// result does not depend on it). Init and sampling derive from `seed`.
    pub fn new(config: AmpConfig, amp_dim: usize, dt: f64, expert: Vec<f32>, batch: usize, threads: usize, seed: u64) -> Result<Self> {
        config.validate()?;
        let pool = super::ppo::update_pool(threads, "amp-update", "Amp::new")?;
        if amp_dim == 0 {
            return Err(Error::invalid("Amp::new", "the env has no AMP observation (Env::amp_obs_dim is 0)"));
        }
        if !(dt > 0.0 && dt.is_finite()) {
            return Err(Error::invalid("Amp::new", format!("control period must be positive, got {dt}")));
        }
        if expert.is_empty() || !expert.len().is_multiple_of(2 * amp_dim) {
            return Err(Error::shape("Amp::new (expert pairs vs [M, 2·amp_dim])", &[expert.len()], &[0, 2 * amp_dim]));
        }
        if let Some(k) = expert.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite { origin: format!("expert pair {}, element {}", k / (2 * amp_dim), k % (2 * amp_dim)) });
        }
        let mut init = ChaCha8Rng::seed_from_u64(derive_seed(seed, 0xA3F));
        let disc = Discriminator::new(amp_dim, &config, &mut init)?;
        let head = ParamGroup::new("amp_head", 1e-3).prefix("head").weight_decay(config.head_weight_decay);
        let trunk = ParamGroup::new("amp_trunk", 1e-3).prefix("trunk").weight_decay(config.trunk_weight_decay);
        let optimizer = Optimizer::new(OptimKind::adam(), trunk)?.with_group(head)?;
        let ncfg = NormalizerConfig { eps: 1e-2, clip: Some(config.normalizer_clip), until: None };
        // zero mean, unit variance until the first discriminator step merges data, as
        // AMP_for_hardware's RunningMeanStd (initial count 1e-4)
        let normalizer = Normalizer::new(amp_dim, ncfg)?;
        let replay = ReplayBuffer::new(2 * amp_dim, config.replay_buffer_size);
        let batch = config.batch_size.unwrap_or(batch).max(1);
        Ok(Amp {
            config,
            disc,
            optimizer,
            normalizer,
            replay,
            expert,
            amp_dim,
            dt,
            seed,
            rng: ChaCha8Rng::seed_from_u64(derive_seed(seed, 0xA3E)),
            batch,
            scratch: MlpScratch::default(),
            tapes: Vec::new(),
            pool,
            xbuf: Vec::new(),
            dbuf: Vec::new(),
            pol: Vec::new(),
            exp: Vec::new(),
            acc: AmpStats::default(),
            steps: 0,
            reward_sum: 0.0,
            d_sum: 0.0,
            reward_count: 0,
            comm: std::sync::Arc::new(super::Local),
            grad_buf: Vec::new(),
        })
    }

    /// Data-parallel AMP over `comm`: the discriminator's gradients are averaged over ranks
    /// before each step and the AMP normalizer merges every rank's states, so all ranks keep
    /// the same discriminator; each rank samples its own replay and expert rows (rank 0 the
    /// stream of a single process, the others streams derived from their rank).
    pub fn with_comm(mut self, comm: std::sync::Arc<dyn super::Comm>) -> Self {
        self.comm = comm;
        self.rng = ChaCha8Rng::seed_from_u64(self.for_rank(derive_seed(self.seed, 0xA3E)));
        self
    }

    /// A sampling seed made rank-specific (rank 0 keeps it).
    fn for_rank(&self, seed: u64) -> u64 {
        match self.comm.rank() as u64 {
            0 => seed,
            r => derive_seed(seed, 0x5EED_0000 + r),
        }
    }

    /// The discriminator (all ranks hold the same one).
    pub fn discriminator(&self) -> &Discriminator {
        &self.disc
    }

    pub fn amp_dim(&self) -> usize {
        self.amp_dim
    }
    /// Pairs of each kind per discriminator step.
    pub fn batch_size(&self) -> usize {
        self.batch
    }
    /// Number of preloaded expert pairs.
    pub fn num_expert_pairs(&self) -> usize {
        self.expert.len() / (2 * self.amp_dim)
    }

    /// Empties the replay buffer and re-seeds the sampling stream from `(seed, iteration)`
    /// (called at every checkpoint boundary; see the module docs).
    pub fn reset_at_boundary(&mut self, iteration: usize) {
        self.replay.clear();
        self.rng = ChaCha8Rng::seed_from_u64(self.for_rank(derive_seed(derive_seed(self.seed, 0xA3E), iteration as u64)));
    }

    /// Normalizes the pairs `s`, `s'` (`[n × A]` each) into `xbuf [n × 2A]`.
    fn normalized_pairs(&mut self, s: &[f32], s_next: &[f32]) -> Result<usize> {
        let a = self.amp_dim;
        let n = s.len() / a;
        self.xbuf.resize(n * 2 * a, 0.0);
        for i in 0..n {
            let row = &mut self.xbuf[i * 2 * a..(i + 1) * 2 * a];
            self.normalizer.normalize_into(&s[i * a..(i + 1) * a], &mut row[..a])?;
            self.normalizer.normalize_into(&s_next[i * a..(i + 1) * a], &mut row[a..])?;
        }
        Ok(n)
    }

    /// Discriminator scores of raw pairs `s`, `s'` (`[n × A]` each) into `d [n]`.
    pub fn scores(&mut self, s: &[f32], s_next: &[f32], d: &mut [f32]) -> Result<()> {
        if s.len() != s_next.len() || !s.len().is_multiple_of(self.amp_dim) || d.len() * self.amp_dim != s.len() {
            return Err(Error::shape("Amp::scores (s, s', d)", &[s.len(), s_next.len()], &[d.len(), self.amp_dim]));
        }
        let n = self.normalized_pairs(s, s_next)?;
        let x = std::mem::take(&mut self.xbuf);
        let r = self.disc.infer(&x, n, &mut self.scratch, d);
        self.xbuf = x;
        r
    }

    /// For one env step of `N` envs: the mixed rewards `rewards [N]` (overwritten in place;
    /// they hold the task rewards on entry) from the transitions `s`, `s'` (`[N × A]`).
    /// Rows where `valid[i]` is false (failed envs) keep their task reward (0) and are not
    /// counted in the statistics.
    pub fn rewards(&mut self, s: &[f32], s_next: &[f32], valid: &[bool], rewards: &mut [f32]) -> Result<()> {
        let n = rewards.len();
        let mut d = std::mem::take(&mut self.dbuf);
        d.resize(n, 0.0);
        let r = self.scores(s, s_next, &mut d);
        if r.is_ok() {
            let (coef, lerp) = ((self.config.reward_coef * self.dt) as f32, self.config.task_reward_lerp as f32);
            for i in 0..n {
                if !valid[i] {
                    continue;
                }
                let style = coef * style_reward(d[i]);
                rewards[i] = (1.0 - lerp) * style + lerp * rewards[i];
                self.reward_sum += style as f64;
                self.d_sum += d[i] as f64;
                self.reward_count += 1;
            }
        }
        self.dbuf = d;
        r
    }

    /// Stores the valid rows of `s`, `s'` (`[N × A]`) in the replay buffer.
    pub fn record(&mut self, s: &[f32], s_next: &[f32], valid: &[bool]) {
        let a = self.amp_dim;
        let mut row = vec![0.0; 2 * a];
        for (i, &ok) in valid.iter().enumerate() {
            if ok {
                row[..a].copy_from_slice(&s[i * a..(i + 1) * a]);
                row[a..].copy_from_slice(&s_next[i * a..(i + 1) * a]);
                self.replay.push(&row);
            }
        }
    }

    /// One discriminator step at learning rate `lr` (see the module docs); a no-op while
    /// the replay buffer is empty.
    pub fn update_minibatch(&mut self, lr: f64) -> Result<()> {
        if self.replay.is_empty() {
            return Ok(());
        }
        let (a, b) = (self.amp_dim, self.batch);
        let (mut pol, mut exp) = (std::mem::take(&mut self.pol), std::mem::take(&mut self.exp));
        pol.clear();
        exp.clear();
        self.replay.sample_into(b, &mut self.rng, &mut pol);
        let m = self.num_expert_pairs();
        for _ in 0..b {
            let k = self.rng.random_range(0..m);
            exp.extend_from_slice(&self.expert[k * 2 * a..(k + 1) * 2 * a]);
        }
        let result = self.step_on(&pol, &exp, lr);
        self.pol = pol;
        self.exp = exp;
        result
    }

    /// The discriminator step on raw policy and expert pairs (`[B × 2A]` each): the loss
    /// in [`AMP_CHUNKS`] fixed row chunks (on the update pool when there is one; gradients
    /// summed in chunk order, so one or two threads give the same bits), then one Adam step.
    fn step_on(&mut self, pol: &[f32], exp: &[f32], lr: f64) -> Result<()> {
        let (a, b) = (self.amp_dim, pol.len() / (2 * self.amp_dim));
        let w = 2 * a;
        let mut np = vec![0.0; pol.len()];
        let mut ne = vec![0.0; exp.len()];
        // rows of A: each pair row is two state rows
        self.normalizer.normalize_into(pol, &mut np)?;
        self.normalizer.normalize_into(exp, &mut ne)?;
        let k = AMP_CHUNKS.min(b);
        let bounds: Vec<(usize, usize)> = (0..k).map(|c| (c * b / k, (c + 1) * b / k)).collect();
        let lambda = self.config.grad_penalty as f32;
        let disc = &self.disc;
        let outs = super::ppo::run_on_tapes(self.pool.as_ref(), &bounds, &mut self.tapes, |_, &(r0, r1), tape| {
            chunk_loss(disc, &np[r0 * w..r1 * w], &ne[r0 * w..r1 * w], w, (r1 - r0) as f32 / b as f32, lambda, tape)
        });
        let (mut lv, mut gv, mut se, mut sp) = (0.0, 0.0, 0.0, 0.0);
        let mut grads: Option<crate::nets::Grads<f32>> = None;
        for o in outs {
            let o = o?;
            (lv, gv, se, sp) = (lv + o.lsgan, gv + o.gp, se + o.d_exp_sum, sp + o.d_pol_sum);
            match &mut grads {
                Some(g) => g.accumulate(o.grads),
                None => grads = Some(o.grads),
            }
        }
        if !(lv.is_finite() && gv.is_finite()) {
            return Err(Error::NonFinite { origin: format!("AMP discriminator loss ({lv}, gradient penalty {gv})") });
        }
        let mut grads = grads.unwrap_or_default();
        if self.comm.size() > 1 {
            super::comm::all_reduce_grads(self.comm.as_ref(), &self.disc, &mut grads, &mut self.grad_buf)?;
            grads.scale(1.0 / self.comm.size() as f32);
        }
        self.optimizer.set_lr_all(lr)?;
        self.optimizer.step(&mut self.disc, &grads)?;
        // normalizer: the states s of both kinds (AMP_for_hardware merges s, not s')
        let mut states = Vec::with_capacity(2 * b * a);
        for r in pol.chunks_exact(w).chain(exp.chunks_exact(w)) {
            states.extend_from_slice(&r[..a]);
        }
        let c = &self.comm;
        self.normalizer.update_reduced(&states, 2 * b, &mut |v| c.all_reduce_sum_f64(v))?;
        self.acc.loss += lv;
        self.acc.grad_penalty += gv;
        self.acc.expert_d += se / b as f64;
        self.acc.policy_d += sp / b as f64;
        self.steps += 1;
        Ok(())
    }

    /// The averages since the last call (discriminator steps and rollout rewards), then
    /// clears them.
    pub fn take_stats(&mut self) -> AmpStats {
        let k = self.steps.max(1) as f64;
        let r = self.reward_count.max(1) as f64;
        let s = AmpStats {
            loss: self.acc.loss / k,
            grad_penalty: self.acc.grad_penalty / k,
            expert_d: self.acc.expert_d / k,
            policy_d: self.acc.policy_d / k,
            style_reward: self.reward_sum / r,
            rollout_d: self.d_sum / r,
        };
        self.acc = AmpStats::default();
        self.steps = 0;
        self.reward_sum = 0.0;
        self.d_sum = 0.0;
        self.reward_count = 0;
        s
    }

    /// Writes the discriminator (`amp.disc.*`), its optimizer (`amp.optim`) and the AMP
    /// normalizer (`amp.normalizer`) into `ck`.
    pub fn save(&self, ck: &mut Checkpoint) {
        ck.insert_module("amp.disc", &self.disc);
        self.optimizer.save_state(ck, "amp.optim");
        self.normalizer.save_state(ck, "amp.normalizer");
    }

    /// Restores what [`Amp::save`] wrote.
    pub fn load(&mut self, ck: &Checkpoint) -> Result<()> {
        ck.load_module("amp.disc", &mut self.disc)?;
        self.optimizer.load_state(ck, "amp.optim")?;
        self.normalizer.load_state(ck, "amp.normalizer")
    }
}

/// Row chunks of a discriminator step (fixed, so that the result does not depend on the
/// thread count).
pub const AMP_CHUNKS: usize = 2;

/// What one chunk of a discriminator step gives: the gradients of `w·(LSGAN + GP)` on its
/// rows (`w` = its share of the batch), `w·LSGAN` and `w·GP`, and the sums of `D` on its
/// expert and policy rows.
struct ChunkOut {
    grads: crate::nets::Grads<f32>,
    lsgan: f64,
    gp: f64,
    d_exp_sum: f64,
    d_pol_sum: f64,
}

/// `np`, `ne`: normalized policy and expert pairs `[rows × width]`.
fn chunk_loss(disc: &Discriminator, np: &[f32], ne: &[f32], width: usize, w: f32, lambda: f32, tape: &mut Tape<f32>) -> Result<ChunkOut> {
    tape.clear();
    let rows = np.len() / width;
    let xp = tape.constant(Tensor::new(&[rows, width], np.to_vec())?);
    let xe = tape.leaf(Tensor::new(&[rows, width], ne.to_vec())?);
    let dp = disc.forward(tape, xp)?;
    let de = disc.forward(tape, xe)?;
    let plus = tape.constant(Tensor::full(&[rows, 1], 1.0));
    let minus = tape.constant(Tensor::full(&[rows, 1], -1.0));
    let le = tape.mse(de, plus)?;
    let lp = tape.mse(dp, minus)?;
    let sum = tape.add(le, lp)?;
    let lsgan = tape.mul_scalar(sum, 0.5 * w);
    // gradient penalty: λ·mean_rows ‖∂D/∂x‖² on the expert inputs
    let sde = tape.sum(de);
    let g = tape.grad_graph(sde, &[xe])?[0];
    let g2 = tape.square(g);
    let per_row = tape.sum_axis(g2, 1, false)?;
    let gp_mean = tape.mean(per_row);
    let gp = tape.mul_scalar(gp_mean, lambda * w);
    let loss = tape.add(lsgan, gp)?;
    let sum_of = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>();
    Ok(ChunkOut {
        lsgan: tape.value(lsgan).data()[0] as f64,
        gp: tape.value(gp).data()[0] as f64,
        d_exp_sum: sum_of(tape.value(de).data()),
        d_pol_sum: sum_of(tape.value(dp).data()),
        grads: tape.backward(loss)?,
    })
}

#[cfg(test)]
#[path = "amp_tests.rs"]
mod tests;
