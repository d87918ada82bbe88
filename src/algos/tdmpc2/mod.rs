//! TD-MPC2 (Hansen et al., 2024; algorithms.md §6): a decoder-free latent world model —
//! encoder `h`, latent dynamics `d`, reward `R`, an ensemble of Q functions and a policy
//! prior `π`, all SimNorm/LayerNorm/Mish MLPs — trained on replayed sub-trajectories with
//! ρ-weighted consistency, reward and value losses, and used for MPPI planning.
//!
//! Guarantees and conventions:
//! - Actions are in the agent's `[−1, 1]^A`; [`Trainer`] maps them affinely onto a finite
//!   `Box` action space (unbounded dimensions pass through unscaled).
//! - Rewards and values are regressed as two-hot distributions over `num_bins` bins of
//!   `symlog` space ([`math::Bins`]); the losses are the reference code's, with its
//!   coefficients (consistency 20, reward 0.1, value 0.1, termination 1; not the paper's
//!   10/0.5/1, tdmpc2 #21), gradient norm clipped to 20 over the whole model, the encoder at
//!   0.3 × the learning rate.
//! - Planning is batched over all envs of a vector env: `N × num_samples` action sequences go
//!   through the dynamics MLP together (the reference plans for one env at a time).
//! - Dropout (0.01 on the Q functions' first layer) acts in the training forward only;
//!   planning and the TD targets use the deterministic networks.
//! - Everything random (seed actions, planning noise, batch draws, dropout masks, the Q heads
//!   drawn for min/avg) comes from the agent's one ChaCha8 stream, saved in checkpoints, so a
//!   run is reproducible and resumes exactly.

pub mod buffer;
pub mod math;
pub mod net;
#[cfg(test)]
mod tests;
mod train;

pub use buffer::{Batch, ReplayBuffer};
pub use math::{Bins, RunningScale, discount_heuristic, symexp, symlog};
pub use net::{Head, NormedMlp};
pub use train::{TdMpc2Summary, Trainer, batch_policy, checkpoint_meta, evaluate_tdmpc2};

use crate::nets::init::normal;
use crate::nets::{Checkpoint, Module, OptimKind, Optimizer, Param, ParamGroup, Tape, Tensor, Var, join};
use crate::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// TD-MPC2 settings; the defaults are the reference's 1 M-parameter model (latent 128, MLP
/// 384, encoder 256, two Q functions) with its optimization and planning settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TdMpc2Config {
    /// Latent state size; a multiple of `simnorm_dim`.
    pub latent_dim: usize,
    /// Width of the two hidden layers of dynamics, reward, termination, policy and Q.
    pub mlp_dim: usize,
    /// Width of the encoder's hidden layers.
    pub enc_dim: usize,
    /// Encoder layers: `max(num_enc_layers − 1, 1)` hidden layers of `enc_dim`.
    pub num_enc_layers: usize,
    /// Q functions in the ensemble (≥ 2).
    pub num_q: usize,
    /// SimNorm group size.
    pub simnorm_dim: usize,
    /// Two-hot bins and their symlog range.
    pub num_bins: usize,
    pub vmin: f32,
    pub vmax: f32,
    /// Dropout after the Q functions' first layer (training forward only).
    pub dropout: f64,
    /// Range of the policy prior's log-std.
    pub log_std_min: f32,
    pub log_std_max: f32,
    /// Adam learning rate of the world model and of the policy.
    pub lr: f64,
    /// The encoder's learning rate as a fraction of `lr`.
    pub enc_lr_scale: f64,
    /// Gradient-norm clip of the world model and of the policy.
    pub grad_clip_norm: f64,
    /// Sub-trajectories per update.
    pub batch_size: usize,
    /// Planning and training horizon `H` (actions per sub-trajectory).
    pub horizon: usize,
    /// Per-step weight decay of the losses along the horizon.
    pub rho: f32,
    pub consistency_coef: f32,
    pub reward_coef: f32,
    pub value_coef: f32,
    pub termination_coef: f32,
    /// Weight of the policy's scaled entropy.
    pub entropy_coef: f32,
    /// Polyak rate of the target Q functions and of the running Q scale.
    pub tau: f32,
    /// Learn a termination head and mask planned returns with it (for envs that terminate).
    pub episodic: bool,
    /// Discount; `None`: [`discount_heuristic`] of the env's episode limit (0.99 without one).
    pub discount: Option<f64>,
    /// Plan with MPPI; `false` acts with the policy prior alone.
    pub mpc: bool,
    /// MPPI iterations (+2 when the action has ≥ 20 dimensions).
    pub iterations: usize,
    pub num_samples: usize,
    pub num_elites: usize,
    /// Sequences of the policy prior among the samples.
    pub num_pi_trajs: usize,
    pub temperature: f32,
    pub min_std: f32,
    pub max_std: f32,
    /// Replay capacity (transitions over all envs).
    pub buffer_size: usize,
    /// Env steps (over all envs) of uniformly random actions before learning starts, after
    /// which `seed_steps` updates run at once; `None`: `max(1000, 5 × episode limit)`.
    pub seed_steps: Option<usize>,
    /// Updates per env transition after the seed phase (the reference's 1 for one env).
    pub utd_ratio: f64,
    /// The agent's `[−1, 1]` maps onto the env's action box intersected with `[−b, b]`;
    /// `None`: the box itself. Legged envs declare their clip (±100) as the box, far wider
    /// than any useful action, so they need a bound (the `tdmpc2` example uses 2 on `walk`:
    /// joint targets within ±0.5 rad of the default pose at action scale 0.25).
    pub action_bound: Option<f32>,
}

impl Default for TdMpc2Config {
    fn default() -> Self {
        TdMpc2Config {
            latent_dim: 128,
            mlp_dim: 384,
            enc_dim: 256,
            num_enc_layers: 2,
            num_q: 2,
            simnorm_dim: 8,
            num_bins: 101,
            vmin: -10.0,
            vmax: 10.0,
            dropout: 0.01,
            log_std_min: -10.0,
            log_std_max: 2.0,
            lr: 3e-4,
            enc_lr_scale: 0.3,
            grad_clip_norm: 20.0,
            batch_size: 256,
            horizon: 3,
            rho: 0.5,
            consistency_coef: 20.0,
            reward_coef: 0.1,
            value_coef: 0.1,
            termination_coef: 1.0,
            entropy_coef: 1e-4,
            tau: 0.01,
            episodic: false,
            discount: None,
            mpc: true,
            iterations: 6,
            num_samples: 512,
            num_elites: 64,
            num_pi_trajs: 24,
            temperature: 0.5,
            min_std: 0.05,
            max_std: 2.0,
            buffer_size: 1_000_000,
            seed_steps: None,
            utd_ratio: 1.0,
            action_bound: None,
        }
    }
}

impl TdMpc2Config {
    /// The CPU-sized model of docs/results.md (57 k parameters on Pendulum): latent 32, MLP 64,
    /// encoder 64; 128 MPPI samples, 16 elites, 8 policy trajectories; batch 64, 1000 seed
    /// steps; the rest the defaults.
    pub fn small() -> Self {
        TdMpc2Config {
            latent_dim: 32,
            mlp_dim: 64,
            enc_dim: 64,
            num_samples: 128,
            num_elites: 16,
            num_pi_trajs: 8,
            batch_size: 64,
            seed_steps: Some(1000),
            ..TdMpc2Config::default()
        }
    }

    /// Errors name the field at fault.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, msg: String| Err(Error::Config { field: format!("tdmpc2.{f}"), msg });
        for (f, v) in [
            ("latent_dim", self.latent_dim),
            ("mlp_dim", self.mlp_dim),
            ("enc_dim", self.enc_dim),
            ("batch_size", self.batch_size),
            ("horizon", self.horizon),
            ("iterations", self.iterations),
            ("num_elites", self.num_elites),
            ("simnorm_dim", self.simnorm_dim),
            ("buffer_size", self.buffer_size),
        ] {
            if v == 0 {
                return bad(f, "must be at least 1".into());
            }
        }
        if !self.latent_dim.is_multiple_of(self.simnorm_dim) {
            return bad("latent_dim", format!("{} is not a multiple of simnorm_dim {}", self.latent_dim, self.simnorm_dim));
        }
        if self.num_q < 2 {
            return bad("num_q", format!("needs at least 2 Q functions, got {}", self.num_q));
        }
        if self.num_bins < 2 || !(self.vmin < self.vmax) {
            return bad("num_bins", format!("needs ≥ 2 bins over vmin < vmax, got {} over [{}, {}]", self.num_bins, self.vmin, self.vmax));
        }
        if self.num_samples < self.num_pi_trajs + 1 || self.num_elites > self.num_samples {
            return bad(
                "num_samples",
                format!(
                    "{} samples must exceed num_pi_trajs {} and hold num_elites {}",
                    self.num_samples, self.num_pi_trajs, self.num_elites
                ),
            );
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout", format!("must be in [0, 1), got {}", self.dropout));
        }
        if !(self.log_std_min < self.log_std_max && 0.0 < self.min_std && self.min_std <= self.max_std) {
            return bad("log_std_min", "needs log_std_min < log_std_max and 0 < min_std ≤ max_std".into());
        }
        for (f, v) in
            [("lr", self.lr), ("enc_lr_scale", self.enc_lr_scale), ("grad_clip_norm", self.grad_clip_norm), ("utd_ratio", self.utd_ratio)]
        {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, format!("must be finite and > 0, got {v}"));
            }
        }
        if !(self.rho > 0.0 && self.rho <= 1.0 && self.tau > 0.0 && self.tau <= 1.0) {
            return bad("rho", format!("rho {} and tau {} must be in (0, 1]", self.rho, self.tau));
        }
        if let Some(b) = self.action_bound.filter(|b| !(b.is_finite() && *b > 0.0)) {
            return bad("action_bound", format!("must be finite and > 0, got {b}"));
        }
        if let Some(g) = self.discount.filter(|g| !(0.0..1.0).contains(g)) {
            return bad("discount", format!("must be in [0, 1), got {g}"));
        }
        Ok(())
    }

    /// MPPI iterations for an action of `act_dim` values.
    pub fn plan_iterations(&self, act_dim: usize) -> usize {
        self.iterations + if act_dim >= 20 { 2 } else { 0 }
    }
}

/// The learned parts that the world-model optimizer updates: encoder, dynamics, reward,
/// termination (when episodic) and the Q ensemble. Parameter names `encoder.*`,
/// `dynamics.*`, `reward.*`, `termination.*`, `q.{i}.*`.
#[derive(Clone, Debug)]
pub struct WorldModel {
    pub encoder: NormedMlp,
    pub dynamics: NormedMlp,
    pub reward: NormedMlp,
    pub termination: Option<NormedMlp>,
    pub qs: Vec<NormedMlp>,
}

impl Module<f32> for WorldModel {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<f32>)) {
        self.encoder.visit(&join(prefix, "encoder"), f);
        self.dynamics.visit(&join(prefix, "dynamics"), f);
        self.reward.visit(&join(prefix, "reward"), f);
        if let Some(t) = &self.termination {
            t.visit(&join(prefix, "termination"), f);
        }
        for (i, q) in self.qs.iter().enumerate() {
            q.visit(&join(prefix, &format!("q.{i}")), f);
        }
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<f32>)) {
        self.encoder.visit_mut(&join(prefix, "encoder"), f);
        self.dynamics.visit_mut(&join(prefix, "dynamics"), f);
        self.reward.visit_mut(&join(prefix, "reward"), f);
        if let Some(t) = &mut self.termination {
            t.visit_mut(&join(prefix, "termination"), f);
        }
        for (i, q) in self.qs.iter_mut().enumerate() {
            q.visit_mut(&join(prefix, &format!("q.{i}")), f);
        }
    }
}

/// The losses and health figures of one update (`metrics.csv` columns, see
/// [`UpdateStats::COLUMNS`]).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct UpdateStats {
    pub consistency_loss: f64,
    pub reward_loss: f64,
    pub value_loss: f64,
    pub termination_loss: f64,
    pub total_loss: f64,
    pub grad_norm: f64,
    pub pi_loss: f64,
    pub pi_grad_norm: f64,
    /// Mean entropy of the policy prior's unsquashed Gaussian per action value.
    pub pi_entropy: f64,
    pub pi_scale: f64,
}

impl UpdateStats {
    pub const COLUMNS: [&'static str; 10] = [
        "consistency_loss",
        "reward_loss",
        "value_loss",
        "termination_loss",
        "total_loss",
        "grad_norm",
        "pi_loss",
        "pi_grad_norm",
        "pi_entropy",
        "pi_scale",
    ];

    /// The figures in [`UpdateStats::COLUMNS`] order, as [`UpdateStats::values`] gives them.
    pub fn from_values(v: [f64; 10]) -> Self {
        let [
            consistency_loss,
            reward_loss,
            value_loss,
            termination_loss,
            total_loss,
            grad_norm,
            pi_loss,
            pi_grad_norm,
            pi_entropy,
            pi_scale,
        ] = v;
        UpdateStats {
            consistency_loss,
            reward_loss,
            value_loss,
            termination_loss,
            total_loss,
            grad_norm,
            pi_loss,
            pi_grad_norm,
            pi_entropy,
            pi_scale,
        }
    }

    pub fn values(&self) -> [f64; 10] {
        [
            self.consistency_loss,
            self.reward_loss,
            self.value_loss,
            self.termination_loss,
            self.total_loss,
            self.grad_norm,
            self.pi_loss,
            self.pi_grad_norm,
            self.pi_entropy,
            self.pi_scale,
        ]
    }
}

/// A TD-MPC2 agent for observations of `obs_dim` values and actions of `act_dim`.
pub struct TdMpc2 {
    pub cfg: TdMpc2Config,
    pub obs_dim: usize,
    pub act_dim: usize,
    pub model: WorldModel,
    /// The policy prior `π(z) → [mean, raw log-std]`; its own optimizer.
    pub pi: NormedMlp,
    /// Polyak copies of `model.qs` for the TD targets.
    pub target_qs: Vec<NormedMlp>,
    pub bins: Bins,
    pub discount: f32,
    pub scale: RunningScale,
    optim: Optimizer<f32>,
    pi_optim: Optimizer<f32>,
    pub rng: ChaCha8Rng,
    /// The last MPPI mean per env (`[N, H, A]`), the warm start of the next plan.
    prev_mean: Vec<f32>,
    pub updates: u64,
}

/// `[a | b]` row by row: `a [rows, p]`, `b [rows, q]` → `[rows, p + q]` (`p > 0`).
fn cat_rows(a: &[f32], p: usize, b: &[f32], q: usize) -> Vec<f32> {
    let rows = a.len() / p;
    let mut out = Vec::with_capacity(rows * (p + q));
    for r in 0..rows {
        out.extend_from_slice(&a[r * p..(r + 1) * p]);
        out.extend_from_slice(&b[r * q..(r + 1) * q]);
    }
    out
}

impl TdMpc2 {
    /// A freshly initialized agent; `discount` is the config's or the heuristic of
    /// `episode_limit`.
    pub fn new(cfg: TdMpc2Config, obs_dim: usize, act_dim: usize, episode_limit: Option<usize>, seed: u64) -> Result<Self> {
        cfg.validate()?;
        if obs_dim == 0 || act_dim == 0 {
            return Err(Error::invalid("TdMpc2::new", format!("needs observations and actions, got {obs_dim} and {act_dim} values")));
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (l, m, a) = (cfg.latent_dim, cfg.mlp_dim, act_dim);
        let enc_hidden = vec![cfg.enc_dim; cfg.num_enc_layers.saturating_sub(1).max(1)];
        let sim = Head::SimNorm(cfg.simnorm_dim);
        let encoder = NormedMlp::new(obs_dim, &enc_hidden, l, sim, false, &mut rng);
        let dynamics = NormedMlp::new(l + a, &[m, m], l, sim, false, &mut rng);
        let reward = NormedMlp::new(l + a, &[m, m], cfg.num_bins, Head::Linear, true, &mut rng);
        let termination = cfg.episodic.then(|| NormedMlp::new(l, &[m, m], 1, Head::Linear, false, &mut rng));
        let pi = NormedMlp::new(l, &[m, m], 2 * a, Head::Linear, false, &mut rng);
        let qs: Vec<NormedMlp> = (0..cfg.num_q)
            .map(|_| {
                let mut q = NormedMlp::new(l + a, &[m, m], cfg.num_bins, Head::Linear, true, &mut rng);
                q.dropout = cfg.dropout;
                q
            })
            .collect();
        let target_qs = qs.clone();
        let optim = Optimizer::new(OptimKind::adam(), ParamGroup::new("model", cfg.lr))?
            .with_group(ParamGroup::new("encoder", cfg.lr * cfg.enc_lr_scale).prefix("encoder"))?
            .with_total_grad_norm_clip(cfg.grad_clip_norm)?;
        let pi_optim = Optimizer::new(
            OptimKind::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-5 },
            ParamGroup::new("pi", cfg.lr).max_grad_norm(cfg.grad_clip_norm),
        )?;
        let discount = cfg.discount.unwrap_or_else(|| episode_limit.map_or(0.99, discount_heuristic)) as f32;
        Ok(TdMpc2 {
            bins: Bins { num_bins: cfg.num_bins, vmin: cfg.vmin, vmax: cfg.vmax },
            scale: RunningScale::new(cfg.tau),
            model: WorldModel { encoder, dynamics, reward, termination, qs },
            pi,
            target_qs,
            discount,
            optim,
            pi_optim,
            rng,
            prev_mean: Vec::new(),
            updates: 0,
            obs_dim,
            act_dim,
            cfg,
        })
    }

    /// Parameters of the world model, the policy and the target Qs.
    pub fn num_params(&self) -> usize {
        self.model.num_params() + self.pi.num_params()
    }

    /// Latent states of `obs [rows, obs_dim]`.
    pub fn encode(&self, obs: &[f32]) -> Vec<f32> {
        self.model.encoder.infer(obs, obs.len() / self.obs_dim)
    }

    /// The next latent states after actions `a [rows, A]` from `z [rows, L]`.
    pub fn next(&self, z: &[f32], a: &[f32]) -> Vec<f32> {
        let (l, ad) = (self.cfg.latent_dim, self.act_dim);
        self.model.dynamics.infer(&cat_rows(z, l, a, ad), z.len() / l)
    }

    /// Decoded predicted rewards of `(z, a)`.
    pub fn reward(&self, z: &[f32], a: &[f32]) -> Vec<f32> {
        let (l, ad) = (self.cfg.latent_dim, self.act_dim);
        let logits = self.model.reward.infer(&cat_rows(z, l, a, ad), z.len() / l);
        logits.chunks_exact(self.cfg.num_bins).map(|r| self.bins.decode(r)).collect()
    }

    /// Decoded Q values of `(z, a)` for the heads `heads` of the online or target ensemble,
    /// reduced by `min` or mean over them.
    fn q(&self, z: &[f32], a: &[f32], heads: &[usize], target: bool, min: bool) -> Vec<f32> {
        let (l, ad) = (self.cfg.latent_dim, self.act_dim);
        let za = cat_rows(z, l, a, ad);
        let rows = z.len() / l;
        let mut out = vec![if min { f32::INFINITY } else { 0.0 }; rows];
        for &h in heads {
            let net = if target { &self.target_qs[h] } else { &self.model.qs[h] };
            let logits = net.infer(&za, rows);
            for (o, r) in out.iter_mut().zip(logits.chunks_exact(self.cfg.num_bins)) {
                let v = self.bins.decode(r);
                if min { *o = o.min(v) } else { *o += v / heads.len() as f32 }
            }
        }
        out
    }

    /// Two distinct Q heads drawn from the ensemble.
    fn two_heads(&mut self) -> [usize; 2] {
        let n = self.cfg.num_q;
        let a = self.rng.random_range(0..n);
        let b = (a + 1 + self.rng.random_range(0..n - 1)) % n;
        [a, b]
    }

    /// Samples of the policy prior at `z [rows, L]`: tanh-squashed, in `[−1, 1]`.
    pub fn pi_sample(&mut self, z: &[f32]) -> Vec<f32> {
        let (l, ad) = (self.cfg.latent_dim, self.act_dim);
        let out = self.pi.infer(z, z.len() / l);
        let (lo, dif) = (self.cfg.log_std_min, self.cfg.log_std_max - self.cfg.log_std_min);
        let mut a = Vec::with_capacity(z.len() / l * ad);
        for r in out.chunks_exact(2 * ad) {
            for j in 0..ad {
                let log_std = lo + 0.5 * dif * (r[ad + j].tanh() + 1.0);
                a.push((r[j] + normal(&mut self.rng) as f32 * log_std.exp()).tanh());
            }
        }
        a
    }

    /// One gradient update of the world model and then of the policy prior on `b`, followed
    /// by the Polyak update of the target Qs.
    pub fn update(&mut self, b: &Batch) -> Result<UpdateStats> {
        let (bs, h, od, ad, l) = (b.batch, b.horizon, self.obs_dim, self.act_dim, self.cfg.latent_dim);
        let nb = self.cfg.num_bins;
        if b.obs.len() != (h + 1) * bs * od || b.action.len() != h * bs * ad {
            return Err(Error::shape("TdMpc2::update (batch obs)", &[b.obs.len()], &[(h + 1) * bs * od]));
        }
        // targets without gradients: next latents, TD targets
        let next_z = self.encode(&b.obs[bs * od..]); // [H·B, L]
        let a_next = self.pi_sample(&next_z);
        let heads = self.two_heads();
        let q_next = self.q(&next_z, &a_next, &heads, true, true);
        let g = self.discount;
        let td: Vec<f32> = (0..h * bs).map(|i| b.reward[i] + g * (1.0 - b.terminated[i]) * q_next[i]).collect();
        let rho_t: Vec<f32> = (0..=h).map(|t| self.cfg.rho.powi(t as i32)).collect();
        let two_hot = |vals: &[f32], bins: &Bins| {
            let mut out = vec![0.0f32; vals.len() * nb];
            for (i, &v) in vals.iter().enumerate() {
                bins.two_hot_into(v, &mut out[i * nb..(i + 1) * nb]);
                let w = rho_t[i / bs];
                out[i * nb..(i + 1) * nb].iter_mut().for_each(|x| *x *= w);
            }
            out
        };
        let reward_target = two_hot(&b.reward, &self.bins);
        let value_target = two_hot(&td, &self.bins);

        let mut tape: Tape<f32> = Tape::new();
        let t_ = |shape: &[usize], v: Vec<f32>| Tensor::new(shape, v);
        let obs0 = tape.constant(t_(&[bs, od], b.obs[..bs * od].to_vec())?);
        let mut z = self.model.encoder.forward(&mut tape, obs0, false, None)?;
        let mut zs: Vec<Var> = vec![z];
        for t in 0..h {
            let a = tape.constant(t_(&[bs, ad], b.action[t * bs * ad..(t + 1) * bs * ad].to_vec())?);
            let za = tape.concat(&[z, a], 1)?;
            z = self.model.dynamics.forward(&mut tape, za, false, None)?;
            zs.push(z);
        }
        // consistency: Σ_t ρ^t·mse(z_{t+1}, h(obs_{t+1})) / H, as one weighted mean
        let pred = tape.concat(&zs[1..], 0)?; // [H·B, L]
        let target = tape.constant(t_(&[h * bs, l], next_z.clone())?);
        let diff = tape.sub(pred, target)?;
        let sq = tape.square(diff);
        let w: Vec<f32> = (0..h * bs).map(|i| rho_t[i / bs]).collect();
        let wv = tape.constant(t_(&[h * bs, 1], w)?);
        let wsq = tape.mul(sq, wv)?;
        let consistency = tape.mean(wsq);
        // reward and value: ρ^t folded into the two-hot targets (soft CE is linear in them)
        let zcat = tape.concat(&zs[..h], 0)?;
        let acts = tape.constant(t_(&[h * bs, ad], b.action.clone())?);
        let za = tape.concat(&[zcat, acts], 1)?;
        let r_logits = self.model.reward.forward(&mut tape, za, false, None)?;
        let r_target = tape.constant(t_(&[h * bs, nb], reward_target)?);
        let reward_loss = tape.soft_cross_entropy(r_logits, r_target)?;
        let v_target = tape.constant(t_(&[h * bs, nb], value_target)?);
        let mut value_loss: Option<Var> = None;
        for qi in 0..self.cfg.num_q {
            let logits = self.model.qs[qi].forward(&mut tape, za, false, Some(&mut self.rng))?;
            let ce = tape.soft_cross_entropy(logits, v_target)?;
            value_loss = Some(match value_loss {
                Some(v) => tape.add(v, ce)?,
                None => ce,
            });
        }
        let value_loss = tape.mul_scalar(value_loss.expect("num_q ≥ 2"), 1.0 / self.cfg.num_q as f32);
        let mut total = {
            let c = tape.mul_scalar(consistency, self.cfg.consistency_coef);
            let r = tape.mul_scalar(reward_loss, self.cfg.reward_coef);
            let v = tape.mul_scalar(value_loss, self.cfg.value_coef);
            let cr = tape.add(c, r)?;
            tape.add(cr, v)?
        };
        let mut termination_loss = 0.0;
        if let Some(term) = &self.model.termination {
            // binary cross-entropy with logits: softplus(x) − y·x, mean over all steps
            let logits = term.forward(&mut tape, pred, false, None)?;
            let y = tape.constant(t_(&[h * bs, 1], b.terminated.clone())?);
            let sp = tape.softplus(logits);
            let yx = tape.mul(y, logits)?;
            let bce = tape.sub(sp, yx)?;
            let bce = tape.mean(bce);
            termination_loss = tape.value(bce).data()[0] as f64;
            let tb = tape.mul_scalar(bce, self.cfg.termination_coef);
            total = tape.add(total, tb)?;
        }
        let grads = tape.backward(total)?;
        let grad_norm = self.optim.step(&mut self.model, &grads)?.total_grad_norm();
        let mut stats = UpdateStats {
            consistency_loss: tape.value(consistency).data()[0] as f64,
            reward_loss: tape.value(reward_loss).data()[0] as f64,
            value_loss: tape.value(value_loss).data()[0] as f64,
            termination_loss,
            total_loss: tape.value(total).data()[0] as f64,
            grad_norm,
            ..UpdateStats::default()
        };
        // the policy prior, on the detached latents of every step
        let zs_values: Vec<f32> = zs.iter().flat_map(|&v| tape.value(v).data().to_vec()).collect();
        tape.clear();
        self.update_pi(&zs_values, bs, &rho_t, &mut stats)?;
        for (t, q) in self.target_qs.iter_mut().zip(&self.model.qs) {
            t.lerp_from(q, self.cfg.tau);
        }
        self.updates += 1;
        Ok(stats)
    }

    /// The policy step: maximize `Q_avg(z, π(z))/scale + entropy_coef·scaled_entropy`,
    /// ρ^t-weighted over the `H + 1` steps of `zs [(H + 1)·B, L]`, through Q functions whose
    /// parameters are constants.
    fn update_pi(&mut self, zs: &[f32], bs: usize, rho_t: &[f32], stats: &mut UpdateStats) -> Result<()> {
        let (l, ad, nb) = (self.cfg.latent_dim, self.act_dim, self.cfg.num_bins);
        let rows = zs.len() / l;
        let mut tape: Tape<f32> = Tape::new();
        let z = tape.constant(Tensor::new(&[rows, l], zs.to_vec())?);
        let out = self.pi.forward(&mut tape, z, false, None)?;
        let mean = tape.slice(out, 1, 0, ad)?;
        let raw = tape.slice(out, 1, ad, 2 * ad)?;
        let (lo, dif) = (self.cfg.log_std_min, self.cfg.log_std_max - self.cfg.log_std_min);
        let th = tape.tanh(raw);
        let th1 = tape.add_scalar(th, 1.0);
        let ls = tape.mul_scalar(th1, 0.5 * dif);
        let log_std = tape.add_scalar(ls, lo);
        let eps_v: Vec<f32> = (0..rows * ad).map(|_| normal(&mut self.rng) as f32).collect();
        let eps = tape.constant(Tensor::new(&[rows, ad], eps_v.clone())?);
        let std = tape.exp(log_std);
        let noise = tape.mul(eps, std)?;
        let u = tape.add(mean, noise)?;
        let a = tape.tanh(u);
        // Q_avg of two random heads, decoded on the tape: symexp(softmax(logits)·bins)
        let heads = self.two_heads();
        let za = tape.concat(&[z, a], 1)?;
        let bins_col = tape.constant(Tensor::new(&[nb, 1], (0..nb).map(|i| self.bins.vmin + i as f32 * self.bins.size()).collect())?);
        let mut q_sum: Option<Var> = None;
        for &hd in &heads {
            let logits = self.model.qs[hd].forward(&mut tape, za, true, None)?;
            let p = tape.softmax(logits);
            let s = tape.matmul(p, bins_col)?; // [rows, 1] in symlog space
            let sign: Vec<f32> = tape.value(s).data().iter().map(|v| v.signum()).collect();
            let sa = tape.abs(s);
            let e = tape.exp(sa);
            let em1 = tape.add_scalar(e, -1.0);
            let sg = tape.constant(Tensor::new(&[rows, 1], sign)?);
            let q = tape.mul(em1, sg)?;
            q_sum = Some(match q_sum {
                Some(acc) => tape.add(acc, q)?,
                None => q,
            });
        }
        let q = tape.mul_scalar(q_sum.expect("two heads"), 0.5);
        self.scale.update(&tape.value(q).data()[..bs]);
        let q_scaled = tape.mul_scalar(q, 1.0 / self.scale.value);
        // scaled entropy: A·(−log N(eps; 0, σ)) summed over the action values (the reference's
        // `scaled_entropy`); only log σ carries a gradient
        let half_log_2pi = 0.5 * (2.0 * std::f32::consts::PI).ln();
        let c: Vec<f32> = eps_v.iter().map(|e| 0.5 * e * e + half_log_2pi).collect();
        let cv = tape.constant(Tensor::new(&[rows, ad], c)?);
        let neg_lp = tape.add(log_std, cv)?;
        let ent = tape.sum_axis(neg_lp, 1, true)?; // [rows, 1]
        let scaled_ent = tape.mul_scalar(ent, ad as f32);
        let bonus = tape.mul_scalar(scaled_ent, self.cfg.entropy_coef);
        let obj = tape.add(bonus, q_scaled)?;
        let w: Vec<f32> = (0..rows).map(|i| -rho_t[i / bs]).collect();
        let wv = tape.constant(Tensor::new(&[rows, 1], w)?);
        let weighted = tape.mul(obj, wv)?;
        let loss = tape.mean(weighted);
        let grads = tape.backward(loss)?;
        let st = self.pi_optim.step(&mut self.pi, &grads)?;
        stats.pi_loss = tape.value(loss).data()[0] as f64;
        stats.pi_grad_norm = st.total_grad_norm();
        stats.pi_scale = self.scale.value as f64;
        stats.pi_entropy = tape.value(ent).data().iter().map(|&v| v as f64).sum::<f64>() / (rows * ad) as f64;
        Ok(())
    }

    /// MPPI (algorithms.md §6.4) for the envs of `obs [N, obs_dim]`: returns `[N, A]`
    /// actions in `[−1, 1]`. `first[e]` marks an env whose episode just began (no warm start);
    /// `explore` adds the planner's first-step std as Gaussian noise (training).
    pub fn plan(&mut self, obs: &[f32], first: &[bool], explore: bool) -> Vec<f32> {
        let (h, ad, l) = (self.cfg.horizon, self.act_dim, self.cfg.latent_dim);
        let n = obs.len() / self.obs_dim;
        let z0 = self.encode(obs);
        if !self.cfg.mpc {
            return self.pi_sample(&z0);
        }
        let (s, np, ne) = (self.cfg.num_samples, self.cfg.num_pi_trajs, self.cfg.num_elites);
        let rep =
            |z: &[f32], k: usize| -> Vec<f32> { z.chunks_exact(l).flat_map(|r| std::iter::repeat_n(r, k).flatten().copied()).collect() };
        // policy sequences: [N, np, H, A], fixed over the iterations
        let mut pi_act = vec![0.0f32; n * np * h * ad];
        if np > 0 {
            let mut z = rep(&z0, np);
            for t in 0..h {
                let a = self.pi_sample(&z);
                for r in 0..n * np {
                    pi_act[(r * h + t) * ad..(r * h + t + 1) * ad].copy_from_slice(&a[r * ad..(r + 1) * ad]);
                }
                if t + 1 < h {
                    z = self.next(&z, &a);
                }
            }
        }
        let zs = rep(&z0, s); // [N·S, L]
        // the warm-started mean, std at max
        if self.prev_mean.len() != n * h * ad {
            self.prev_mean = vec![0.0; n * h * ad];
        }
        let mut mean = vec![0.0f32; n * h * ad];
        for e in 0..n {
            if !first[e] {
                let m = &self.prev_mean[e * h * ad..(e + 1) * h * ad];
                mean[e * h * ad..e * h * ad + (h - 1) * ad].copy_from_slice(&m[ad..]);
            }
        }
        let mut std = vec![self.cfg.max_std; n * h * ad];
        let mut actions = vec![0.0f32; n * s * h * ad]; // [N, S, H, A]
        let mut elite_idx = vec![0usize; n * ne];
        let mut score = vec![0.0f32; n * ne];
        for _ in 0..self.cfg.plan_iterations(ad) {
            for e in 0..n {
                for k in 0..s {
                    let dst = &mut actions[((e * s + k) * h) * ad..((e * s + k + 1) * h) * ad];
                    if k < np {
                        dst.copy_from_slice(&pi_act[((e * np + k) * h) * ad..((e * np + k + 1) * h) * ad]);
                    } else {
                        for (j, d) in dst.iter_mut().enumerate() {
                            let m = e * h * ad + j;
                            *d = (mean[m] + std[m] * normal(&mut self.rng) as f32).clamp(-1.0, 1.0);
                        }
                    }
                }
            }
            let value = self.estimate_value(&zs, &actions, n * s);
            for e in 0..n {
                // elites: the num_elites best of the env's samples (ties by index)
                let v = &value[e * s..(e + 1) * s];
                let mut order: Vec<usize> = (0..s).collect();
                order.sort_by(|&a, &b| v[b].total_cmp(&v[a]).then(a.cmp(&b)));
                let best = v[order[0]];
                let mut total = 0.0;
                for (i, &k) in order[..ne].iter().enumerate() {
                    let sc = (self.cfg.temperature * (v[k] - best)).exp();
                    elite_idx[e * ne + i] = k;
                    score[e * ne + i] = sc;
                    total += sc;
                }
                score[e * ne..(e + 1) * ne].iter_mut().for_each(|x| *x /= total);
                for j in 0..h * ad {
                    let (mut m, mut var) = (0.0f32, 0.0f32);
                    for i in 0..ne {
                        m += score[e * ne + i] * actions[(e * s + elite_idx[e * ne + i]) * h * ad + j];
                    }
                    for i in 0..ne {
                        let d = actions[(e * s + elite_idx[e * ne + i]) * h * ad + j] - m;
                        var += score[e * ne + i] * d * d;
                    }
                    mean[e * h * ad + j] = m;
                    std[e * h * ad + j] = var.sqrt().clamp(self.cfg.min_std, self.cfg.max_std);
                }
            }
        }
        // an elite sequence drawn by score, its first action
        let mut out = vec![0.0f32; n * ad];
        for e in 0..n {
            let logits: Vec<f32> = score[e * ne..(e + 1) * ne].iter().map(|&p| p.max(1e-30).ln()).collect();
            let pick = crate::nets::dist::categorical_sample(&logits, &mut self.rng);
            let k = elite_idx[e * ne + pick];
            for j in 0..ad {
                let mut a = actions[(e * s + k) * h * ad + j];
                if explore {
                    a += std[e * h * ad + j] * normal(&mut self.rng) as f32;
                }
                out[e * ad + j] = a.clamp(-1.0, 1.0);
            }
        }
        self.prev_mean = mean;
        out
    }

    /// Planned returns of `rows` action sequences `actions [rows, H, A]` from `z [rows, L]`:
    /// `Σ_t γ^t R(z_t, a_t) + γ^H Q_avg(z_H, π(z_H))`, masked after a predicted termination
    /// when episodic.
    fn estimate_value(&mut self, z: &[f32], actions: &[f32], rows: usize) -> Vec<f32> {
        let (h, ad) = (self.cfg.horizon, self.act_dim);
        let mut z = z.to_vec();
        let mut g = vec![0.0f32; rows];
        let mut alive = vec![1.0f32; rows];
        let mut disc = 1.0f32;
        let mut a_t = vec![0.0f32; rows * ad];
        for t in 0..h {
            for r in 0..rows {
                a_t[r * ad..(r + 1) * ad].copy_from_slice(&actions[(r * h + t) * ad..(r * h + t + 1) * ad]);
            }
            let rew = self.reward(&z, &a_t);
            z = self.next(&z, &a_t);
            for r in 0..rows {
                g[r] += disc * alive[r] * rew[r];
            }
            if let Some(term) = &self.model.termination {
                let p = term.infer(&z, rows);
                for r in 0..rows {
                    if p[r] > 0.0 {
                        alive[r] = 0.0; // sigmoid > 0.5
                    }
                }
            }
            disc *= self.discount;
        }
        let a = self.pi_sample(&z);
        let heads = self.two_heads();
        let q = self.q(&z, &a, &heads, false, false);
        for r in 0..rows {
            g[r] += disc * alive[r] * q[r];
        }
        g
    }

    /// Stores parameters, target Qs, both optimizers, the running scale, the planner's warm
    /// start, the update count and the RNG under `tdmpc2.*`.
    pub fn save(&self, ck: &mut Checkpoint) -> Result<()> {
        ck.insert_module("tdmpc2.model", &self.model);
        ck.insert_module("tdmpc2.pi", &self.pi);
        for (i, q) in self.target_qs.iter().enumerate() {
            ck.insert_module(&format!("tdmpc2.target_q.{i}"), q);
        }
        self.optim.save_state(ck, "tdmpc2.optim");
        self.pi_optim.save_state(ck, "tdmpc2.pi_optim");
        let state = (self.scale.value, self.updates, &self.prev_mean, &self.rng);
        ck.insert("tdmpc2.state", crate::nets::AnyTensor::u8_vec(crate::envs::state::encode(&state)?));
        Ok(())
    }

    /// Loads what [`TdMpc2::save`] stored into an agent built with the same config.
    pub fn load(&mut self, ck: &Checkpoint) -> Result<()> {
        ck.load_module("tdmpc2.model", &mut self.model)?;
        ck.load_module("tdmpc2.pi", &mut self.pi)?;
        for (i, q) in self.target_qs.iter_mut().enumerate() {
            ck.load_module(&format!("tdmpc2.target_q.{i}"), q)?;
        }
        self.optim.load_state(ck, "tdmpc2.optim")?;
        self.pi_optim.load_state(ck, "tdmpc2.pi_optim")?;
        let (scale, updates, prev_mean, rng): (f32, u64, Vec<f32>, ChaCha8Rng) =
            crate::envs::state::decode(ck.bytes("tdmpc2.state")?, "tdmpc2.state")?;
        (self.scale.value, self.updates, self.prev_mean, self.rng) = (scale, updates, prev_mean, rng);
        Ok(())
    }
}
