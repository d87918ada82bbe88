//! The actor–critic PPO trains: an MLP actor with a Gaussian (learnable state-independent
//! std) or Categorical head, an MLP critic, optional recurrent cores in front of either MLP,
//! optional empirical observation normalizers, and separate actor / critic observations
//! (an asymmetric critic reads the env's privileged observation).
//!
//! Two paths compute the same function:
//! - `*_infer`: rollouts and evaluation, on plain slices for the whole `[N × obs]` batch,
//!   no tape, no allocation once the scratch buffers have grown;
//! - `*_tape`: the PPO update, recorded on a [`Tape`].
//!
//! With `actor_images` the actor's observation rows end with depth images, which one shared
//! [`ImageFront`] encodes before the actor's RNN or MLP (the distilled parkour student as a
//! PPO actor); the critic never reads images.
//!
//! Parameter names (checkpoint keys): `encoder.*`, `actor_rnn.*`, `estimator.embed.*`,
//! `estimator.body.*`, `actor.layers.{i}.*`, `dist.log_std`, `critic_rnn.*`,
//! `critic.layers.{i}.*`.

use super::ppo::{EstimatorConfig, PpoConfig};
use crate::envs::Space;
use crate::nets::dist::Gaussian;
use crate::nets::rnn::{Rnn, RnnScratch};
use crate::nets::{
    Checkpoint, ImageFront, Mlp, MlpConfig, MlpScratch, Module, Normalizer, NormalizerConfig, Param, Tape, Tensor, Var, join,
};
use crate::{Error, Result};

/// What the actor outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ActionKind {
    /// A real vector of this many dims: the actor outputs the Gaussian mean.
    Continuous(usize),
    /// One of this many choices: the actor outputs logits; the env gets the index as `f32`.
    Discrete(usize),
}

impl ActionKind {
    /// Width of the actor's output.
    pub fn out_dim(self) -> usize {
        match self {
            ActionKind::Continuous(a) | ActionKind::Discrete(a) => a,
        }
    }
    /// Width of an action row as the env sees it (A, or 1 index).
    pub fn env_dim(self) -> usize {
        match self {
            ActionKind::Continuous(a) => a,
            ActionKind::Discrete(_) => 1,
        }
    }
    /// Width of the distribution parameters stored per transition (`[μ | σ]` or logits).
    pub fn dist_dim(self) -> usize {
        match self {
            ActionKind::Continuous(a) => 2 * a,
            ActionKind::Discrete(n) => n,
        }
    }
    pub fn from_space(space: &Space) -> Result<Self> {
        match space {
            Space::Box { low, .. } => Ok(ActionKind::Continuous(low.len())),
            Space::Discrete(n) => Ok(ActionKind::Discrete(*n)),
        }
    }
}

/// Buffers for the no-tape path.
#[derive(Clone, Debug, Default)]
pub struct InferScratch {
    mlp: MlpScratch<f32>,
    rnn: RnnScratch<f32>,
    x: Vec<f32>,
    est: MlpScratch<f32>,
    est_body: MlpScratch<f32>,
    /// `[o_t | Z]` rows of an actor with an estimator.
    joined: Vec<f32>,
}

/// The online state estimator ([`EstimatorConfig`]): reads the `history` past rows of a
/// `(history + 1)·row_dim` observation, writes `Z` after the current row.
#[derive(Clone, Debug)]
pub struct Estimator {
    pub history: usize,
    /// Width `D` of one observation row.
    pub row_dim: usize,
    /// Row embedding `D → embed_dim`, the activation after it.
    pub embed: Mlp<f32>,
    /// `history · embed_dim → … → latent_dim`, linear output.
    pub body: Mlp<f32>,
}

impl Estimator {
    fn new<R: rand::Rng>(obs_dim: usize, cfg: &EstimatorConfig, activation: crate::nets::Activation, rng: &mut R) -> Result<Self> {
        let h = cfg.history;
        if !obs_dim.is_multiple_of(h + 1) {
            return Err(Error::Config {
                field: "ppo.estimator.history".into(),
                msg: format!("{h} past rows need an observation of (history + 1)·D values, got {obs_dim}; set env.obs_history = {h}"),
            });
        }
        let row_dim = obs_dim / (h + 1);
        let embed = Mlp::new(MlpConfig { activation, output_activation: activation, ..MlpConfig::new(&[row_dim, cfg.embed_dim]) }, rng)?;
        let mut sizes = vec![h * cfg.embed_dim];
        sizes.extend_from_slice(&cfg.hidden_dims);
        sizes.push(cfg.latent_dim);
        let body = Mlp::new(MlpConfig { activation, ..MlpConfig::new(&sizes) }, rng)?;
        Ok(Estimator { history: h, row_dim, embed, body })
    }
    pub fn latent_dim(&self) -> usize {
        self.body.out_dim()
    }
    /// `[o_t | Z]` for normalized observations `x [rows × (H + 1)·D]`, into `out`.
    fn infer_into(&self, x: &[f32], rows: usize, s: &mut MlpScratch<f32>, sb: &mut MlpScratch<f32>, out: &mut Vec<f32>) -> Result<()> {
        let (d, h) = (self.row_dim, self.history);
        let width = d * (h + 1);
        // the past rows of every observation are contiguous: embed all of them in one batch
        // of rows·(H + 1) rows and keep the past ones (the current row's embedding is unused)
        let e = self.embed.infer(x, rows * (h + 1), s)?;
        let ed = self.embed.out_dim();
        let mut past = std::mem::take(out);
        past.clear();
        for r in 0..rows {
            past.extend_from_slice(&e[(r * (h + 1) + 1) * ed..(r + 1) * (h + 1) * ed]);
        }
        let z = self.body.infer(&past, rows, sb)?;
        let zd = self.latent_dim();
        past.clear();
        for r in 0..rows {
            past.extend_from_slice(&x[r * width..r * width + d]);
            past.extend_from_slice(&z[r * zd..(r + 1) * zd]);
        }
        *out = past;
        Ok(())
    }
    /// `[o_t | Z]` `[R, D + latent]` on the tape for normalized observations `obs [R × (H + 1)·D]`
    /// (constants: no gradient flows into the observations).
    fn forward(&self, tape: &mut Tape<f32>, obs: &[f32]) -> Result<Var> {
        let (d, h) = (self.row_dim, self.history);
        let rows = obs.len() / (d * (h + 1));
        // split once into the current rows and the past rows, one past row per tape row
        let (mut now, mut before) = (Vec::with_capacity(rows * d), Vec::with_capacity(rows * h * d));
        for o in obs.chunks_exact(d * (h + 1)) {
            now.extend_from_slice(&o[..d]);
            before.extend_from_slice(&o[d..]);
        }
        let current = tape.constant(Tensor::new(&[rows, d], now)?);
        let past = tape.constant(Tensor::new(&[rows * h, d], before)?);
        let e = self.embed.forward(tape, past)?;
        let e = tape.reshape(e, &[rows, h * self.embed.out_dim()])?;
        let z = self.body.forward(tape, e)?;
        tape.concat(&[current, z], 1)
    }
}

impl Module<f32> for Estimator {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<f32>)) {
        self.embed.visit(&join(prefix, "embed"), f);
        self.body.visit(&join(prefix, "body"), f);
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<f32>)) {
        self.embed.visit_mut(&join(prefix, "embed"), f);
        self.body.visit_mut(&join(prefix, "body"), f);
    }
}

/// A recurrent sequence for the tape path: rows are `[T, B]` time-major, the RNN starts from
/// `state0 [B, S]` and zeroes row b's state before step t where `resets[t·B + b]`.
pub struct Seq<'a> {
    pub steps: usize,
    pub batch: usize,
    pub state0: &'a [f32],
    pub resets: &'a [bool],
}

/// How [`ActorCritic::init_actor_by_name`] matched the inputs.
#[derive(Clone, Debug, PartialEq)]
pub struct InputMatch {
    /// This actor's inputs that took the checkpoint's weights of the same name.
    pub matched: usize,
    /// This actor's inputs the checkpoint did not have (zero weight).
    pub new: usize,
    /// The checkpoint's inputs this actor does not have, in the checkpoint's order (their
    /// contribution is gone, so the actor no longer acts exactly as the checkpoint's).
    pub unused: Vec<String>,
}

/// The PPO actor–critic.
#[derive(Clone, Debug)]
pub struct ActorCritic {
    pub action: ActionKind,
    pub obs_dim: usize,
    /// Width of the critic observation; equal to `obs_dim` and `asymmetric == false` when
    /// the critic reads the policy observation.
    pub critic_dim: usize,
    pub asymmetric: bool,
    /// The image encoder in front of the actor (`actor_images`).
    pub front: Option<ImageFront>,
    pub actor_rnn: Option<Rnn<f32>>,
    /// The online state estimator in front of the actor MLP (`[ppo.estimator]`).
    pub estimator: Option<Estimator>,
    pub actor: Mlp<f32>,
    /// Gaussian head (`None` for a Categorical policy).
    pub dist: Option<Gaussian<f32>>,
    pub critic_rnn: Option<Rnn<f32>>,
    pub critic: Mlp<f32>,
    /// Normalizer of the policy observation (and of the critic's, when symmetric).
    pub obs_normalizer: Option<Normalizer>,
    /// Normalizer of the privileged critic observation (asymmetric critic only).
    pub critic_normalizer: Option<Normalizer>,
}

impl ActorCritic {
    /// Builds the networks for `obs_dim` policy inputs, an optional privileged critic input
    /// of `critic_dim`, and `action`, with the sizes, activation, RNN and normalization of
    /// `cfg`. Initialisation is PyTorch's default (as rsl_rl).
    pub fn new<R: rand::Rng>(obs_dim: usize, critic_dim: Option<usize>, action: ActionKind, cfg: &PpoConfig, rng: &mut R) -> Result<Self> {
        let asymmetric = critic_dim.is_some();
        let critic_dim = critic_dim.unwrap_or(obs_dim);
        let mlp = |inp: usize, hidden: &[usize], out: usize, rng: &mut R| -> Result<Mlp<f32>> {
            let mut sizes = vec![inp];
            sizes.extend_from_slice(hidden);
            sizes.push(out);
            Mlp::new(MlpConfig { activation: cfg.activation, ..MlpConfig::new(&sizes) }, rng)
        };
        let front = cfg.actor_images.as_ref().map(|im| ImageFront::new(im, obs_dim, "ppo.actor_images", rng)).transpose()?;
        let features = front.as_ref().map_or(obs_dim, ImageFront::feature_dim);
        let (actor_rnn, critic_rnn) = match cfg.rnn_type {
            Some(kind) => (
                Some(Rnn::with_layers(kind, features, cfg.rnn_hidden_dim, cfg.rnn_num_layers, rng)?),
                Some(Rnn::with_layers(kind, critic_dim, cfg.rnn_hidden_dim, cfg.rnn_num_layers, rng)?),
            ),
            None => (None, None),
        };
        let estimator = cfg.active_estimator().map(|e| Estimator::new(obs_dim, e, cfg.activation, rng)).transpose()?;
        let a_in = match (&actor_rnn, &estimator) {
            (Some(r), _) => r.hidden_size(),
            (None, Some(e)) => e.row_dim + e.latent_dim(),
            (None, None) => features,
        };
        let c_in = critic_rnn.as_ref().map_or(critic_dim, |r| r.hidden_size());
        let actor = mlp(a_in, &cfg.actor_hidden_dims, action.out_dim(), rng)?;
        let critic = mlp(c_in, &cfg.critic_hidden_dims, 1, rng)?;
        let dist = match action {
            ActionKind::Continuous(a) => Some(Gaussian::new(a, cfg.init_noise_std, cfg.min_std)),
            ActionKind::Discrete(_) => None,
        };
        // rsl_rl's EmpiricalNormalization: eps 1e-2 on the std, no output clipping.
        let ncfg = NormalizerConfig { clip: None, ..NormalizerConfig::default() };
        let obs_normalizer = cfg.empirical_normalization.then(|| Normalizer::new(obs_dim, ncfg.clone())).transpose()?;
        let critic_normalizer = (cfg.empirical_normalization && asymmetric).then(|| Normalizer::new(critic_dim, ncfg)).transpose()?;
        Ok(ActorCritic {
            action,
            obs_dim,
            critic_dim,
            asymmetric,
            front,
            actor_rnn,
            estimator,
            actor,
            dist,
            critic_rnn,
            critic,
            obs_normalizer,
            critic_normalizer,
        })
    }

    /// The actor–critic of a runner checkpoint, rebuilt without an env: layer sizes,
    /// activation and recurrent core from the checkpoint's PPO config, the observation,
    /// critic and action widths from the saved tensors (`policy.*`; a `policy.dist.log_std`
    /// means a Gaussian actor), then the weights and the normalizer statistics. Errors name
    /// the file and the missing or mismatched tensor.
    pub fn from_checkpoint(ck: &Checkpoint) -> Result<Self> {
        use rand::SeedableRng;
        let cfg = super::TrainConfig::from_checkpoint(ck)?.ppo;
        let path = ck.source().map_or_else(|| std::path::PathBuf::from("<in-memory checkpoint>"), std::path::Path::to_path_buf);
        let shape = |name: &str| -> Result<Vec<usize>> {
            ck.get(name).map(|t| t.shape().to_vec()).filter(|s| s.len() == 2).ok_or_else(|| Error::Format {
                path: path.clone(),
                location: name.into(),
                msg: "missing, or not a matrix".into(),
            })
        };
        let input = |part: &str| -> Result<usize> {
            let name =
                if cfg.rnn_type.is_some() { format!("policy.{part}_rnn.weight_ih_l0") } else { format!("policy.{part}.layers.0.weight") };
            Ok(shape(&name)?[1])
        };
        let obs_dim = match (cfg.active_estimator(), &cfg.actor_images) {
            (Some(e), _) => shape("policy.estimator.embed.layers.0.weight")?[1] * (e.history + 1),
            // the actor reads P + K·D features of a P + K·C·H·W observation
            (None, Some(im)) => {
                let e = &im.encoder;
                (input("actor")? + im.count * e.in_channels * e.height * e.width).checked_sub(im.count * e.latent).ok_or_else(|| {
                    Error::Format {
                        path: path.clone(),
                        location: "policy.actor".into(),
                        msg: "narrower than the image latents of ppo.actor_images".into(),
                    }
                })?
            }
            (None, None) => input("actor")?,
        };
        let critic_dim = input("critic")?;
        let out = shape(&format!("policy.actor.layers.{}.weight", cfg.actor_hidden_dims.len()))?[0];
        let action = if ck.contains("policy.dist.log_std") { ActionKind::Continuous(out) } else { ActionKind::Discrete(out) };
        let asymmetric = critic_dim != obs_dim || ck.contains("critic_normalizer.mean");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut ac = ActorCritic::new(obs_dim, asymmetric.then_some(critic_dim), action, &cfg, &mut rng)?;
        ck.load_module("policy", &mut ac)?;
        if let Some(n) = &mut ac.obs_normalizer {
            n.load_state(ck, "obs_normalizer")?;
        }
        if let Some(n) = &mut ac.critic_normalizer {
            n.load_state(ck, "critic_normalizer")?;
        }
        Ok(ac)
    }

    pub fn is_recurrent(&self) -> bool {
        self.actor_rnn.is_some()
    }
    /// Widths of one row of the actor's and the critic's recurrent state (0 if feed-forward).
    pub fn state_dims(&self) -> (usize, usize) {
        (self.actor_rnn.as_ref().map_or(0, |r| r.state_size()), self.critic_rnn.as_ref().map_or(0, |r| r.state_size()))
    }
    fn critic_norm(&self) -> Option<&Normalizer> {
        if self.asymmetric { self.critic_normalizer.as_ref() } else { self.obs_normalizer.as_ref() }
    }
    /// Normalizes raw policy observations `[rows × obs_dim]` into `out` (a copy without a
    /// normalizer).
    pub fn normalize_obs(&self, raw: &[f32], out: &mut Vec<f32>) -> Result<()> {
        normalize(self.obs_normalizer.as_ref(), raw, out)
    }
    /// Like [`ActorCritic::normalize_obs`] for critic observations.
    pub fn normalize_critic_obs(&self, raw: &[f32], out: &mut Vec<f32>) -> Result<()> {
        normalize(self.critic_norm(), raw, out)
    }
    /// Merges a batch of raw observations into the normalizers' statistics.
    pub fn update_normalizers(&mut self, obs: &[f32], critic_obs: Option<&[f32]>) -> Result<()> {
        self.update_normalizers_reduced(obs, critic_obs, &mut |_| Ok(()))
    }

    /// [`ActorCritic::update_normalizers`] over every process's rows, `sum` being the
    /// all-reduce of partial sums ([`crate::nets::Normalizer::update_reduced`]).
    pub fn update_normalizers_reduced(
        &mut self,
        obs: &[f32],
        critic_obs: Option<&[f32]>,
        sum: &mut dyn FnMut(&mut [f64]) -> Result<()>,
    ) -> Result<()> {
        if let Some(n) = &mut self.obs_normalizer {
            n.update_reduced(obs, obs.len() / self.obs_dim, sum)?;
        }
        if let (Some(n), Some(c)) = (&mut self.critic_normalizer, critic_obs) {
            n.update_reduced(c, c.len() / self.critic_dim, sum)?;
        }
        Ok(())
    }

    /// Actor output (Gaussian mean or logits) `[rows × out]` for raw observations
    /// `[rows × obs_dim]`. A recurrent actor advances `state [rows × S]` in place (pass an
    /// empty slice when feed-forward).
    pub fn actor_infer<'s>(&self, raw_obs: &[f32], rows: usize, state: &mut [f32], s: &'s mut InferScratch) -> Result<&'s [f32]> {
        if let Some(f) = &self.front {
            // no normalizer with images (checked at construction)
            let InferScratch { mlp, rnn, x, .. } = s;
            f.infer_into(raw_obs, rows, None, x)?;
            return match &self.actor_rnn {
                Some(r) => {
                    let h = r.infer_step(x, rows, state, rnn)?;
                    self.actor.infer(h, rows, mlp)
                }
                None => self.actor.infer(x, rows, mlp),
            };
        }
        match &self.estimator {
            None => core_infer(self.obs_normalizer.as_ref(), self.actor_rnn.as_ref(), &self.actor, raw_obs, rows, state, s),
            Some(e) => {
                let InferScratch { mlp, x, est, est_body, joined, .. } = s;
                normalize(self.obs_normalizer.as_ref(), raw_obs, x)?;
                if x.len() != rows * self.obs_dim {
                    return Err(Error::shape("ActorCritic::actor_infer (obs vs [rows, obs_dim])", &[x.len()], &[rows, self.obs_dim]));
                }
                e.infer_into(x, rows, est, est_body, joined)?;
                self.actor.infer(joined, rows, mlp)
            }
        }
    }
    /// Critic values `[rows]` for raw critic observations `[rows × critic_dim]`.
    pub fn critic_infer<'s>(&self, raw_obs: &[f32], rows: usize, state: &mut [f32], s: &'s mut InferScratch) -> Result<&'s [f32]> {
        core_infer(self.critic_norm(), self.critic_rnn.as_ref(), &self.critic, raw_obs, rows, state, s)
    }

    /// Deterministic action for evaluation: the Gaussian mean, or the arg-max index, written
    /// into `out [rows × env_dim]`.
    pub fn act_deterministic(&self, raw_obs: &[f32], rows: usize, state: &mut [f32], s: &mut InferScratch, out: &mut [f32]) -> Result<()> {
        let y = self.actor_infer(raw_obs, rows, state, s)?;
        match self.action {
            ActionKind::Continuous(_) => out.copy_from_slice(y),
            ActionKind::Discrete(n) => {
                for (o, row) in out.iter_mut().zip(y.chunks_exact(n)) {
                    let best = row.iter().enumerate().fold(0, |b, (i, &v)| if v > row[b] { i } else { b });
                    *o = best as f32;
                }
            }
        }
        Ok(())
    }

    /// Actor output on the tape for already-normalized observations `obs [R × obs_dim]`
    /// (`R = T·B` time-major for a recurrent actor, with `seq` describing the sequence).
    pub fn actor_tape(&self, tape: &mut Tape<f32>, obs: Vec<f32>, seq: Option<&Seq>) -> Result<Var> {
        if let Some(f) = &self.front {
            let x = f.forward(tape, &obs, obs.len() / self.obs_dim, None)?;
            return var_tape(tape, self.actor_rnn.as_ref(), &self.actor, x, seq);
        }
        match &self.estimator {
            None => core_tape(tape, self.actor_rnn.as_ref(), &self.actor, obs, self.obs_dim, seq),
            Some(e) => {
                let joined = e.forward(tape, &obs)?;
                self.actor.forward(tape, joined)
            }
        }
    }
    /// Critic values `[R, 1]` on the tape for normalized critic observations.
    pub fn critic_tape(&self, tape: &mut Tape<f32>, obs: Vec<f32>, seq: Option<&Seq>) -> Result<Var> {
        core_tape(tape, self.critic_rnn.as_ref(), &self.critic, obs, self.critic_dim, seq)
    }

    /// [`ActorCritic::actor_infer`] into `out [rows × out]`, the rows in two parts on `pool`'s
    /// threads when the batch is large enough ([`split_rows`]); each row's output and state
    /// are bit for bit those of one call over the whole batch.
    pub fn actor_infer_split(
        &self,
        pool: Option<&rayon::ThreadPool>,
        raw_obs: &[f32],
        rows: usize,
        state: &mut [f32],
        scratch: &mut [InferScratch; 2],
        out: &mut Vec<f32>,
    ) -> Result<()> {
        let o = self.actor.out_dim();
        infer_split(pool, raw_obs, rows, state, scratch, o, out, &|x, r, st, s, y| {
            y.copy_from_slice(self.actor_infer(x, r, st, s)?);
            Ok(())
        })
    }
    /// [`ActorCritic::critic_infer`] into `out [rows]`, split like [`ActorCritic::actor_infer_split`].
    pub fn critic_infer_split(
        &self,
        pool: Option<&rayon::ThreadPool>,
        raw_obs: &[f32],
        rows: usize,
        state: &mut [f32],
        scratch: &mut [InferScratch; 2],
        out: &mut Vec<f32>,
    ) -> Result<()> {
        infer_split(pool, raw_obs, rows, state, scratch, 1, out, &|x, r, st, s, y| {
            y.copy_from_slice(self.critic_infer(x, r, st, s)?);
            Ok(())
        })
    }

    /// Current action std `[A]` (empty for a Categorical policy).
    pub fn action_std(&self) -> Vec<f32> {
        self.dist.as_ref().map_or_else(Vec::new, |d| d.std())
    }

    /// Warm start across observation layouts: the actor MLP and the action std of a policy
    /// checkpoint (`policy.actor.*`, `policy.dist.*`) whose actor reads the inputs named
    /// `from` (one name per input, [`crate::envs::feature_names`]), into this actor, whose
    /// inputs are named `to`. Column `j` of the first weight matrix is the checkpoint's column
    /// of the same name as `to[j]`, or zero for an input the checkpoint did not have: at the
    /// start this actor ignores the new inputs and, on the shared ones, acts exactly as the
    /// checkpoint's. Every other actor tensor must have the checkpoint's shape. The critic,
    /// the observation normalizers and everything else stay as built (pre-train that critic
    /// with `ppo.critic_warmup_iterations`). Errors: an actor with images, a recurrent layer or
    /// an estimator; an observation normalizer here or in the checkpoint (its statistics are
    /// per input); `from` or `to` of the wrong length or with a repeated name; no input in
    /// common.
    pub fn init_actor_by_name(&mut self, ck: &Checkpoint, from: &[String], to: &[String]) -> Result<InputMatch> {
        let bad = |msg: String| Error::invalid("ActorCritic::init_actor_by_name", msg);
        if self.front.is_some() || self.actor_rnn.is_some() || self.estimator.is_some() {
            return Err(bad(
                "only a plain MLP actor can be matched by input name (this one has images, a recurrent layer or an estimator)".into(),
            ));
        }
        if self.obs_normalizer.is_some() || ck.names_under("obs_normalizer").next().is_some() {
            return Err(bad(
                "the actor or the checkpoint's has an observation normalizer (empirical_normalization), whose statistics are per input"
                    .into(),
            ));
        }
        let first = "policy.actor.layers.0.weight";
        let w = ck.get(first).and_then(|t| t.as_real::<f32>()).filter(|t| t.shape().len() == 2).ok_or_else(|| Error::Format {
            path: ck.source().map_or_else(|| "<in-memory checkpoint>".into(), std::path::Path::to_path_buf),
            location: first.into(),
            msg: "missing, or not an f32 matrix".into(),
        })?;
        let (hidden, n_from) = (w.shape()[0], w.shape()[1]);
        if from.len() != n_from || to.len() != self.obs_dim {
            return Err(bad(format!(
                "{} names for the checkpoint's {n_from} inputs and {} for this actor's {}",
                from.len(),
                to.len(),
                self.obs_dim
            )));
        }
        let index = |names: &[String], whose: &str| -> Result<std::collections::HashMap<String, usize>> {
            let mut m = std::collections::HashMap::with_capacity(names.len());
            for (i, n) in names.iter().enumerate() {
                if m.insert(n.clone(), i).is_some() {
                    return Err(bad(format!("{whose} input name `{n}` appears twice")));
                }
            }
            Ok(m)
        };
        let src = index(from, "the checkpoint's")?;
        index(to, "this actor's")?;
        let cols: Vec<Option<usize>> = to.iter().map(|n| src.get(n).copied()).collect();
        let matched = cols.iter().flatten().count();
        if matched == 0 {
            return Err(bad(format!("none of this actor's {} inputs has a name the checkpoint's {n_from} inputs have", to.len())));
        }
        let mut wide = vec![0.0f32; hidden * to.len()];
        for (row, out) in w.data().chunks_exact(n_from).zip(wide.chunks_exact_mut(to.len())) {
            for (o, c) in out.iter_mut().zip(&cols) {
                if let Some(c) = *c {
                    *o = row[c];
                }
            }
        }
        let mut part = Checkpoint::new();
        for name in ck.names_under("policy.actor").chain(ck.names_under("policy.dist")) {
            part.insert(name, ck.get(name).expect("listed").clone());
        }
        part.insert_real(first, Tensor::new(&[hidden, to.len()], wide)?);
        // both checked before either changes, so a mismatch leaves the actor as it was
        let mut actor = self.actor.clone();
        part.load_module("policy.actor", &mut actor)?;
        // (load_module leaves the std as it was when it fails)
        if let Some(d) = &mut self.dist {
            part.load_module("policy.dist", d)?;
        }
        self.actor = actor;
        let used: std::collections::HashSet<&str> = to.iter().map(String::as_str).collect();
        Ok(InputMatch { matched, new: to.len() - matched, unused: from.iter().filter(|n| !used.contains(n.as_str())).cloned().collect() })
    }

    /// Name of the first parameter holding a non-finite value, in visiting order.
    pub fn first_non_finite_param(&self) -> Option<String> {
        let mut bad = None;
        self.visit("", &mut |n, p| {
            if bad.is_none() && !p.value.all_finite() {
                bad = Some(n.to_string());
            }
        });
        bad
    }
}

/// Rows of a GEMM tile are taken in blocks of at most this many (matrixmultiply's f32
/// kernels: 8 or 16); a split of the batch at a multiple of it leaves every tile with the
/// rows it holds in the whole batch.
const SPLIT_ALIGN: usize = 16;

/// Where [`ActorCritic::actor_infer_split`] cuts a batch of `rows`: near the middle, at a
/// multiple of `SPLIT_ALIGN` (16), with at least two rows after the cut (a one-row product takes
/// the matrix–vector path, whose sums run in another order). `None`: not split.
pub fn split_rows(rows: usize) -> Option<usize> {
    let s = rows / 2 / SPLIT_ALIGN * SPLIT_ALIGN;
    (s > 0 && rows - s >= 2).then_some(s)
}

/// `(x, rows, state, scratch, out)`: one batched inference writing its rows into `out`.
pub(crate) type InferFn<'a, S> = dyn Fn(&[f32], usize, &mut [f32], &mut S, &mut [f32]) -> Result<()> + Sync + 'a;

/// One inference `f(x, rows, state, scratch, out)` over all rows, or over the two parts of
/// [`split_rows`] joined on `pool`. The state rows are `state.len() / rows` wide, the input
/// rows `x.len() / rows`, the output rows `out_dim`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn infer_split<S: Send>(
    pool: Option<&rayon::ThreadPool>,
    x: &[f32],
    rows: usize,
    state: &mut [f32],
    scratch: &mut [S; 2],
    out_dim: usize,
    out: &mut Vec<f32>,
    f: &InferFn<S>,
) -> Result<()> {
    out.resize(rows * out_dim, 0.0);
    if rows == 0 {
        return Ok(());
    }
    let (xd, sd) = (x.len() / rows, state.len() / rows);
    match (pool, split_rows(rows)) {
        (Some(pool), Some(s)) if x.len() == rows * xd && state.len() == rows * sd => {
            let (x0, x1) = x.split_at(s * xd);
            let (s0, s1) = state.split_at_mut(s * sd);
            let (y0, y1) = out.split_at_mut(s * out_dim);
            let [c0, c1] = scratch;
            let (a, b) = pool.join(|| f(x0, s, s0, c0, y0), || f(x1, rows - s, s1, c1, y1));
            a.and(b)
        }
        _ => f(x, rows, state, &mut scratch[0], out),
    }
}

fn normalize(n: Option<&Normalizer>, raw: &[f32], out: &mut Vec<f32>) -> Result<()> {
    out.clear();
    out.extend_from_slice(raw);
    match n {
        Some(n) => n.normalize_inplace(out),
        None => Ok(()),
    }
}

fn core_infer<'s>(
    norm: Option<&Normalizer>,
    rnn: Option<&Rnn<f32>>,
    mlp: &Mlp<f32>,
    raw: &[f32],
    rows: usize,
    state: &mut [f32],
    s: &'s mut InferScratch,
) -> Result<&'s [f32]> {
    let InferScratch { mlp: ms, rnn: rs, x, .. } = s;
    x.resize(raw.len(), 0.0);
    match norm {
        Some(n) => n.normalize_into(raw, x)?,
        None => x.copy_from_slice(raw),
    }
    match rnn {
        Some(r) => {
            let h = r.infer_step(x, rows, state, rs)?;
            mlp.infer(h, rows, ms)
        }
        None => mlp.infer(x, rows, ms),
    }
}

fn core_tape(tape: &mut Tape<f32>, rnn: Option<&Rnn<f32>>, mlp: &Mlp<f32>, obs: Vec<f32>, dim: usize, seq: Option<&Seq>) -> Result<Var> {
    let x = tape.constant(Tensor::new(&[obs.len() / dim, dim], obs)?);
    var_tape(tape, rnn, mlp, x, seq)
}

/// The RNN (over the sequence `seq`, rows time-major) and the MLP on inputs `x [R, D]`.
fn var_tape(tape: &mut Tape<f32>, rnn: Option<&Rnn<f32>>, mlp: &Mlp<f32>, x: Var, seq: Option<&Seq>) -> Result<Var> {
    match (rnn, seq) {
        (None, _) => mlp.forward(tape, x),
        (Some(r), Some(q)) => {
            let dim = tape.shape(x)[1];
            let x = tape.reshape(x, &[q.steps, q.batch, dim])?;
            let h0 = tape.constant(Tensor::new(&[q.batch, r.state_size()], q.state0.to_vec())?);
            let (out, _) = r.forward_seq(tape, x, h0, Some(q.resets), None)?;
            let flat = tape.reshape(out, &[q.steps * q.batch, r.hidden_size()])?;
            mlp.forward(tape, flat)
        }
        (Some(_), None) => Err(Error::invalid("ActorCritic::*_tape", "a recurrent model needs a sequence description")),
    }
}

impl Module<f32> for ActorCritic {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<f32>)) {
        if let Some(e) = &self.front {
            e.encoder.visit(&join(prefix, "encoder"), f);
        }
        if let Some(r) = &self.actor_rnn {
            r.visit(&join(prefix, "actor_rnn"), f);
        }
        if let Some(e) = &self.estimator {
            e.visit(&join(prefix, "estimator"), f);
        }
        self.actor.visit(&join(prefix, "actor"), f);
        if let Some(d) = &self.dist {
            d.visit(&join(prefix, "dist"), f);
        }
        if let Some(r) = &self.critic_rnn {
            r.visit(&join(prefix, "critic_rnn"), f);
        }
        self.critic.visit(&join(prefix, "critic"), f);
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<f32>)) {
        if let Some(e) = &mut self.front {
            e.encoder.visit_mut(&join(prefix, "encoder"), f);
        }
        if let Some(r) = &mut self.actor_rnn {
            r.visit_mut(&join(prefix, "actor_rnn"), f);
        }
        if let Some(e) = &mut self.estimator {
            e.visit_mut(&join(prefix, "estimator"), f);
        }
        self.actor.visit_mut(&join(prefix, "actor"), f);
        if let Some(d) = &mut self.dist {
            d.visit_mut(&join(prefix, "dist"), f);
        }
        if let Some(r) = &mut self.critic_rnn {
            r.visit_mut(&join(prefix, "critic_rnn"), f);
        }
        self.critic.visit_mut(&join(prefix, "critic"), f);
    }
}
