//! DAgger distillation of several experts into one student policy (algorithms.md §3; Parkour
//! in the Wild, Algorithm 1): terrain-specific expert policies, each trained by PPO with its
//! own (often privileged) observation, label the states a single student visits; the student
//! learns, by supervised regression on the aggregate of all labelled states, to answer as the
//! expert of the current terrain would, from its own observation (for example depth images).
//!
//! # The loop (rsl_rl `Distillation` verbs)
//! Per iteration, `num_steps_per_env` times: [`Distillation::act`] (the student's mean plus
//! `N(0, action_noise_std²)` exploration noise, or the teacher's label in the envs whose
//! current episode the teacher drives), the env step, [`Distillation::process_env_step`];
//! then [`Distillation::update`], which appends the rollout to the [`AggregateBuffer`] and
//! fits the student to the labels over the whole buffer. [`learn`] runs this with budgets,
//! `metrics.csv` and checkpoints.
//!
//! - **Labels**: every state the student visits is labelled by the expert the env names
//!   ([`crate::envs::Env::expert_index`]), reading the teacher observation
//!   ([`crate::envs::VecEnv::teacher_obs`]). The envs are grouped by expert and each expert
//!   runs once per step on its rows ([`label_by_expert`]); labels are deterministic means.
//! - **β (who acts)**: at each episode reset, per env, the teacher drives the whole episode
//!   with probability `p(it)` of [`TeacherActProb`] (`it` = the iteration being collected);
//!   the default `constant 0` is rsl_rl's (the student always acts: pure DAgger).
//! - **Aggregation**: the buffer holds whole per-env rollout chunks (`num_steps_per_env`
//!   consecutive steps of one env); at most `buffer_capacity / num_steps_per_env` chunks are
//!   kept, the oldest dropped first.
//! - **Recurrent students** (truncated BPTT): each chunk is re-run in order from the student
//!   hidden state **stored when the chunk was collected** (the state the student acted with at
//!   its first step; zero when an episode started there), in windows of `gradient_length`
//!   steps: one gradient step per window, the next window continuing from the detached state
//!   the current parameters reached. States are zeroed at episode ends inside the chunk. Why
//!   stored states and not zero: a chunk usually starts in the middle of an episode, and a
//!   student started from zero there would be fitted to answer without the memory it will
//!   have when it acts; the stored state is exact for the newest rollout (as in rsl_rl) and
//!   only an approximation (the state an older student computed) for older chunks.
//! - **Normalization** (`student_obs_normalization`): the running normalizer of the
//!   proprioceptive part is frozen during collection and update, and merges the newest
//!   rollout's raw observations after the update (as [`super::Ppo`] does); the buffer keeps raw
//!   observations.
//!
//! # Reproducibility
//! Network init, exploration noise, β draws and minibatch shuffles derive from
//! `DistillConfig::seed`; the student's inference when acting runs in two row parts cut at
//! a multiple of 16 rows (each row bit for bit one call's, [`super::policy::split_rows`]),
//! the update's gradient steps in [`GRAD_PARTS`] fixed parts summed in order (both on
//! `update_threads` threads), the labelling on the calling thread, and the
//! [`crate::envs::VecEnv`] is bit-identical for any thread count, so a run is too.

use super::policy::{ActorCritic, InferScratch, Seq};
use super::runner::{RunnerConfig, Summary};
use crate::envs::{Env, VecEnv, derive_seed};
use crate::nets::rnn::{Rnn, RnnKind, RnnScratch};
use crate::nets::{
    Activation, Checkpoint, ImageFront, ImageInput, Mlp, MlpConfig, MlpScratch, Module, Normalizer, NormalizerConfig, OptimKind, Optimizer,
    Param, ParamGroup, Tape, Tensor, Var, init, join,
};
use crate::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// The supervised loss between the student's mean and the teacher's action, a mean over
/// action elements and transitions.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LossType {
    /// `mean((μ − a)²)` (rsl_rl's default).
    Mse,
    /// Huber with threshold 1: `½d²` for `|d| ≤ 1`, else `|d| − ½`.
    Huber,
    /// `mean|μ − a|` (Robot Parkour Learning's default).
    L1,
}

/// The β schedule (algorithms.md §3.2): the probability `p(it)` that the teacher drives an
/// episode started during iteration `it`, with scale `S`. In TOML:
/// `teacher_act_prob = { type = "exp", scale = 2000.0 }` or `{ type = "constant", value = 0.5 }`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum TeacherActProb {
    /// `max(0, 1 − it/S)`.
    Linear { scale: f64 },
    /// `(1 − 1/S)^it` (`S ≥ 1`).
    Exp { scale: f64 },
    /// `½·(1 − tanh((it − S)/S))`.
    Tanh { scale: f64 },
    /// A fixed probability in `[0, 1]`.
    Constant { value: f64 },
}

impl TeacherActProb {
    /// `p(it)`, in `[0, 1]`.
    pub fn at(&self, it: usize) -> f64 {
        let it = it as f64;
        let p = match *self {
            TeacherActProb::Linear { scale } => (1.0 - it / scale).max(0.0),
            TeacherActProb::Exp { scale } => (1.0 - 1.0 / scale).powf(it),
            TeacherActProb::Tanh { scale } => 0.5 * (1.0 - ((it - scale) / scale).tanh()),
            TeacherActProb::Constant { value } => value,
        };
        p.clamp(0.0, 1.0)
    }

    fn validate(&self) -> Result<()> {
        let bad = |msg: String| Err(Error::Config { field: "distill.teacher_act_prob".into(), msg });
        match *self {
            TeacherActProb::Linear { scale } | TeacherActProb::Tanh { scale } if !(scale > 0.0 && scale.is_finite()) => {
                bad(format!("scale must be positive and finite, got {scale}"))
            }
            TeacherActProb::Exp { scale } if !(scale >= 1.0 && scale.is_finite()) => {
                bad(format!("scale must be ≥ 1 and finite, got {scale}"))
            }
            TeacherActProb::Constant { value } if !(0.0..=1.0).contains(&value) => bad(format!("value must be in [0, 1], got {value}")),
            _ => Ok(()),
        }
    }
}

/// Shape of the [`Student`] (rsl_rl's student names where they exist).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StudentConfig {
    /// Hidden widths of the MLP head. Default [256, 256, 256].
    pub student_hidden_dims: Vec<usize>,
    /// Hidden activation of the MLP head. Default "elu".
    pub activation: Activation,
    /// `"lstm"` or `"gru"` between the features and the MLP head; absent: feed-forward.
    pub rnn_type: Option<RnnKind>,
    /// RNN hidden size. Default 256.
    pub rnn_hidden_dim: usize,
    /// Stacked RNN layers. Default 1.
    pub rnn_num_layers: usize,
    /// The image part of the observation (the `[distill.student.images]` table); absent: the
    /// observation is all proprioception.
    pub images: Option<ImageInput>,
    /// Running mean/std normalization of the proprioceptive part. Default false.
    pub student_obs_normalization: bool,
}

impl Default for StudentConfig {
    fn default() -> Self {
        StudentConfig {
            student_hidden_dims: vec![256, 256, 256],
            activation: Activation::Elu,
            rnn_type: None,
            rnn_hidden_dim: 256,
            rnn_num_layers: 1,
            images: None,
            student_obs_normalization: false,
        }
    }
}

/// Distillation hyper-parameters (the `[distill]` table), rsl_rl names and defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DistillConfig {
    /// Steps per env per iteration T. Default 24.
    pub num_steps_per_env: usize,
    /// Passes over the aggregate buffer per update. Default 1.
    pub num_learning_epochs: usize,
    /// Minibatches per pass, of whole chunks (shuffled). Default 1.
    pub num_mini_batches: usize,
    /// Truncated-BPTT window of a recurrent student, steps. Default 15.
    pub gradient_length: usize,
    /// Adam learning rate. Default 1e-3.
    pub learning_rate: f64,
    /// Gradient-norm clip; absent: none. Default none.
    pub max_grad_norm: Option<f64>,
    /// `"mse"`, `"huber"` or `"l1"`. Default mse.
    pub loss_type: LossType,
    /// Loss weight of the labels of each expert, indexed by expert (the env's
    /// [`crate::envs::Env::expert_index`]); empty (the default): all 1. A weighted minibatch's
    /// loss is `Σ_r w_e(r)·ℓ_r / Σ_r w_e(r)` over its transitions `r` (`ℓ_r` the loss averaged
    /// over the action elements), so the weights shift the fit toward some experts' states
    /// without changing the loss scale. Each weight finite and ≥ 0; the list as long as the
    /// expert count.
    pub expert_weights: Vec<f64>,
    /// Std σ of the Gaussian noise added to the student's mean when it acts (per action
    /// element, in action units). Default 0.1 (Isaac Lab's student `init_noise_std`).
    pub action_noise_std: f64,
    /// Who acts, per episode: see [`TeacherActProb`]. Default `constant 0` (the student).
    pub teacher_act_prob: TeacherActProb,
    /// Capacity of the aggregate dataset in transitions (env steps); it keeps
    /// `buffer_capacity / num_steps_per_env` whole chunks, at least one rollout's worth.
    /// Default 100 000.
    pub buffer_capacity: usize,
    /// Seed of the student init, noise, β draws and shuffles; the env reset at iteration 0
    /// uses `derive_seed(seed, 1)`. Default 0.
    pub seed: u64,
    /// The student network (the `[distill.student]` table).
    pub student: StudentConfig,
    /// Threads of the update and of the student's inference when acting (0 or 1: the
    /// calling thread). Every gradient step is computed in [`GRAD_PARTS`] fixed parts whose
    /// gradients are summed in order, the inference in two row parts of one call's bits, so
    /// the result does not depend on it. Default 1.
    pub update_threads: usize,
}

impl Default for DistillConfig {
    fn default() -> Self {
        DistillConfig {
            num_steps_per_env: 24,
            num_learning_epochs: 1,
            num_mini_batches: 1,
            gradient_length: 15,
            learning_rate: 1e-3,
            max_grad_norm: None,
            loss_type: LossType::Mse,
            expert_weights: Vec::new(),
            action_noise_std: 0.1,
            teacher_act_prob: TeacherActProb::Constant { value: 0.0 },
            buffer_capacity: 100_000,
            seed: 0,
            student: StudentConfig::default(),
            update_threads: 1,
        }
    }
}

impl DistillConfig {
    /// Parses a `[distill]` table's text (TOML); unknown fields and bad values are errors naming
    /// the field.
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let cfg: DistillConfig =
            toml::from_str(text).map_err(|e| Error::Config { field: "distill".into(), msg: e.message().to_string() })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Errors naming the first invalid field (`distill.<field>`).
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, msg: String| Err(Error::Config { field: format!("distill.{f}"), msg });
        for (f, v) in [
            ("num_steps_per_env", self.num_steps_per_env),
            ("num_learning_epochs", self.num_learning_epochs),
            ("num_mini_batches", self.num_mini_batches),
            ("gradient_length", self.gradient_length),
            ("buffer_capacity", self.buffer_capacity),
        ] {
            if v == 0 {
                return bad(f, "must be ≥ 1".into());
            }
        }
        if !(self.learning_rate > 0.0 && self.learning_rate.is_finite()) {
            return bad("learning_rate", format!("must be positive and finite, got {}", self.learning_rate));
        }
        if let Some(n) = self.max_grad_norm.filter(|n| !(*n > 0.0 && n.is_finite())) {
            return bad("max_grad_norm", format!("must be positive and finite, got {n}"));
        }
        if !(self.action_noise_std >= 0.0 && self.action_noise_std.is_finite()) {
            return bad("action_noise_std", format!("must be ≥ 0 and finite, got {}", self.action_noise_std));
        }
        if let Some((i, w)) = self.expert_weights.iter().enumerate().find(|(_, w)| !(**w >= 0.0 && w.is_finite())) {
            return bad(&format!("expert_weights[{i}]"), format!("must be ≥ 0 and finite, got {w}"));
        }
        self.teacher_act_prob.validate()?;
        let s = &self.student;
        if s.student_hidden_dims.contains(&0) {
            return bad("student.student_hidden_dims", "widths must be ≥ 1".into());
        }
        if s.rnn_type.is_some() && (s.rnn_hidden_dim == 0 || s.rnn_num_layers == 0) {
            return bad("student.rnn_hidden_dim", "rnn_hidden_dim and rnn_num_layers must be ≥ 1".into());
        }
        if let Some(im) = &s.images {
            im.validate("distill.student.images")?;
        }
        Ok(())
    }
}

/// Buffers of [`Student::infer`].
#[derive(Clone, Debug, Default)]
pub struct StudentScratch {
    x: Vec<f32>,
    mlp: MlpScratch<f32>,
    rnn: RnnScratch<f32>,
}

/// The student policy: `[proprio (P) | K images]` → (shared [`crate::nets::ConvEncoder`] per image,
/// latents concatenated after the normalized proprio values) → optional LSTM/GRU → MLP →
/// action mean `[A]`. Without images and RNN it is a plain MLP on the observation.
///
/// Parameter names (checkpoint keys under `policy.`), and what they map to in
/// [`ActorCritic`]: `actor.layers.{i}.weight/bias` (the MLP head) = `actor.layers.{i}.*`;
/// `actor_rnn.{weight,bias}_{ih,hh}_l{k}` = `actor_rnn.*`; `encoder.convs.{i}.*`,
/// `encoder.head.layers.{j}.*` = `encoder.*` (an actor–critic with `ppo.actor_images`). The
/// proprio normalizer is saved as `obs_normalizer` (the actor's normalizer when there are no
/// images). So a student loads as the actor of a PPO fine-tune with the same sizes
/// ([`Student::copy_into_actor`]).
#[derive(Clone, Debug)]
pub struct Student {
    pub config: StudentConfig,
    /// Width of the observation row.
    pub obs_dim: usize,
    /// Proprioceptive values P at the start of the row (`obs_dim` without images).
    pub proprio_dim: usize,
    pub action_dim: usize,
    /// The image encoder and the row split (when the observation has images).
    pub front: Option<ImageFront>,
    pub actor_rnn: Option<Rnn<f32>>,
    pub actor: Mlp<f32>,
    /// Normalizer of the proprio part (`student_obs_normalization`).
    pub obs_normalizer: Option<Normalizer>,
}

impl Student {
    /// Builds the network for observation rows of `obs_dim` and `action_dim` outputs; PyTorch
    /// default initialisation from `rng`. Errors (naming the field) when the images do not fit
    /// in the observation.
    pub fn new(config: StudentConfig, obs_dim: usize, action_dim: usize, rng: &mut impl Rng) -> Result<Self> {
        let front = config.images.as_ref().map(|im| ImageFront::new(im, obs_dim, "distill.student.images", rng)).transpose()?;
        let (proprio_dim, feat) = front.as_ref().map_or((obs_dim, obs_dim), |f| (f.proprio_dim, f.feature_dim()));
        if feat == 0 || action_dim == 0 {
            return Err(Error::Config {
                field: "distill.student".into(),
                msg: format!("empty input ({obs_dim}) or action ({action_dim})"),
            });
        }
        let actor_rnn = match config.rnn_type {
            Some(k) => Some(Rnn::with_layers(k, feat, config.rnn_hidden_dim, config.rnn_num_layers, rng)?),
            None => None,
        };
        let head_in = actor_rnn.as_ref().map_or(feat, |r| r.hidden_size());
        let mut sizes = vec![head_in];
        sizes.extend_from_slice(&config.student_hidden_dims);
        sizes.push(action_dim);
        let actor = Mlp::new(MlpConfig { activation: config.activation, ..MlpConfig::new(&sizes) }, rng)?;
        let obs_normalizer = (config.student_obs_normalization && proprio_dim > 0)
            .then(|| Normalizer::new(proprio_dim, NormalizerConfig { clip: None, ..NormalizerConfig::default() }))
            .transpose()?;
        Ok(Student { config, obs_dim, proprio_dim, action_dim, front, actor_rnn, actor, obs_normalizer })
    }

    /// Width of one row of the recurrent state (0 when feed-forward).
    pub fn state_size(&self) -> usize {
        self.actor_rnn.as_ref().map_or(0, |r| r.state_size())
    }

    /// The features the RNN or the MLP head reads, `[rows × (P + K·D)]`, without a tape
    /// (the arithmetic of [`Student::features_tape`]).
    fn features_infer(&self, raw: &[f32], rows: usize, out: &mut Vec<f32>) -> Result<()> {
        if let Some(f) = &self.front {
            return f.infer_into(raw, rows, self.obs_normalizer.as_ref(), out);
        }
        if raw.len() != rows * self.obs_dim {
            return Err(Error::shape("Student::infer (observation vs [rows, obs_dim])", &[raw.len()], &[rows, self.obs_dim]));
        }
        out.clear();
        out.extend_from_slice(raw);
        if let Some(n) = &self.obs_normalizer {
            n.normalize_inplace(out)?;
        }
        Ok(())
    }

    /// The same features on the tape `[rows, P + K·D]` (observations are constants).
    fn features_tape(&self, tape: &mut Tape<f32>, raw: &[f32], rows: usize) -> Result<Var> {
        if let Some(f) = &self.front {
            return f.forward(tape, raw, rows, self.obs_normalizer.as_ref());
        }
        let mut x = raw.to_vec();
        if let Some(n) = &self.obs_normalizer {
            n.normalize_inplace(&mut x)?;
        }
        Ok(tape.constant(Tensor::new(&[rows, self.obs_dim], x)?))
    }

    /// Action means `[rows × A]` for raw observation rows `[rows × obs_dim]`, without a tape;
    /// a recurrent student advances `state [rows × state_size]` in place (pass `&mut []` when
    /// feed-forward). Equals [`Student::forward_tape`] to 1e-5.
    pub fn infer<'s>(&self, raw_obs: &[f32], rows: usize, state: &mut [f32], s: &'s mut StudentScratch) -> Result<&'s [f32]> {
        let StudentScratch { x, mlp, rnn } = s;
        self.features_infer(raw_obs, rows, x)?;
        match &self.actor_rnn {
            Some(r) => {
                let h = r.infer_step(x, rows, state, rnn)?;
                self.actor.infer(h, rows, mlp)
            }
            None => self.actor.infer(x, rows, mlp),
        }
    }

    /// Action means `[R, A]` on the tape for raw rows `[R × obs_dim]` and, for a recurrent
    /// student, the final state `[B, S]` of the sequence `seq` (rows time-major `[T, B]`,
    /// resets as in [`Rnn::forward_seq`]; the start state enters as a constant, so gradients stop
    /// there). A feed-forward student ignores `seq` and returns no state.
    pub fn forward_tape(&self, tape: &mut Tape<f32>, raw_obs: &[f32], seq: Option<&Seq>) -> Result<(Var, Option<Var>)> {
        let rows = raw_obs.len() / self.obs_dim.max(1);
        let f = self.features_tape(tape, raw_obs, rows)?;
        match (&self.actor_rnn, seq) {
            (None, _) => Ok((self.actor.forward(tape, f)?, None)),
            (Some(r), Some(q)) => {
                if q.steps * q.batch != rows {
                    return Err(Error::shape("Student::forward_tape (rows vs [T, B])", &[rows], &[q.steps, q.batch]));
                }
                let width = tape.shape(f)[1];
                let x = tape.reshape(f, &[q.steps, q.batch, width])?;
                let h0 = tape.constant(Tensor::new(&[q.batch, r.state_size()], q.state0.to_vec())?);
                let (out, fin) = r.forward_seq(tape, x, h0, Some(q.resets), None)?;
                let flat = tape.reshape(out, &[rows, r.hidden_size()])?;
                Ok((self.actor.forward(tape, flat)?, Some(fin)))
            }
            (Some(_), None) => Err(Error::invalid("Student::forward_tape", "a recurrent student needs a sequence description")),
        }
    }

    /// Writes the parameters under `policy.`, the normalizer under `obs_normalizer` and the
    /// architecture under `metadata.student` (config, obs_dim, action_dim).
    pub fn insert_into(&self, ck: &mut Checkpoint) {
        ck.insert_module("policy", self);
        if let Some(n) = &self.obs_normalizer {
            n.save_state(ck, "obs_normalizer");
        }
        let arch = serde_json::json!({ "config": self.config, "obs_dim": self.obs_dim, "action_dim": self.action_dim });
        match ck.metadata.as_object_mut() {
            Some(m) => {
                m.insert("student".into(), arch);
            }
            None => ck.metadata = serde_json::json!({ "student": arch }),
        }
    }

    /// Rebuilds a student from a checkpoint written by [`Student::insert_into`] (or
    /// [`Distillation::checkpoint`]): the architecture from `metadata.student`, then the
    /// weights and the normalizer. Errors name the file and the missing or mismatched entry.
    pub fn from_checkpoint(ck: &Checkpoint) -> Result<Self> {
        let path = ck.source().map_or_else(|| PathBuf::from("<in-memory checkpoint>"), Path::to_path_buf);
        let arch = ck.metadata.get("student").ok_or_else(|| Error::Format {
            path: path.clone(),
            location: "metadata.student".into(),
            msg: "missing: not a student checkpoint".into(),
        })?;
        let field =
            |k: &str| Error::Format { path: path.clone(), location: format!("metadata.student.{k}"), msg: "missing or malformed".into() };
        let config: StudentConfig = serde_json::from_value(arch.get("config").cloned().ok_or_else(|| field("config"))?)
            .map_err(|e| Error::Format { path: path.clone(), location: "metadata.student.config".into(), msg: e.to_string() })?;
        let obs_dim = arch.get("obs_dim").and_then(|v| v.as_u64()).ok_or_else(|| field("obs_dim"))? as usize;
        let action_dim = arch.get("action_dim").and_then(|v| v.as_u64()).ok_or_else(|| field("action_dim"))? as usize;
        let mut s = Student::new(config, obs_dim, action_dim, &mut ChaCha8Rng::seed_from_u64(0))?;
        ck.load_module("policy", &mut s)?;
        if let Some(n) = &mut s.obs_normalizer {
            n.load_state(ck, "obs_normalizer")?;
        }
        Ok(s)
    }

    /// Saves the student alone (atomic safetensors file).
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let mut ck = Checkpoint::new();
        self.insert_into(&mut ck);
        ck.save(path)
    }

    /// Loads a student saved by [`Student::save`] or a distillation checkpoint.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        Self::from_checkpoint(&Checkpoint::load(path)?)
    }

    /// Makes `ac`'s actor this student, as the initial actor of a PPO fine-tune: copies the
    /// image encoder (`encoder.*`, into `ppo.actor_images`' front), the MLP head (`actor.*`),
    /// the RNN (`actor_rnn.*`) and the observation normalizer. Errors when `ac` is not built
    /// alike (observation or action width, hidden sizes, recurrent core; the mismatches are
    /// listed) or when only one of them normalizes. The critic and the action std are kept.
    pub fn copy_into_actor(&self, ac: &mut ActorCritic) -> Result<()> {
        if ac.estimator.is_some() || ac.obs_dim != self.obs_dim || ac.action.out_dim() != self.action_dim {
            return Err(Error::invalid(
                "Student::copy_into_actor",
                format!(
                    "the actor reads {} values and outputs {} (estimator: {}); the student {} and {}",
                    ac.obs_dim,
                    ac.action.out_dim(),
                    ac.estimator.is_some(),
                    self.obs_dim,
                    self.action_dim
                ),
            ));
        }
        if ac.obs_normalizer.is_some() != self.obs_normalizer.is_some() {
            return Err(Error::invalid("Student::copy_into_actor", "set empirical_normalization = student_obs_normalization"));
        }
        let mut ck = Checkpoint::new();
        ck.insert_module("actor", &self.actor);
        ck.load_module("actor", &mut ac.actor)?;
        match (&self.front, &mut ac.front) {
            (None, None) => {}
            (Some(s), Some(a)) => {
                let mut ck = Checkpoint::new();
                ck.insert_module("encoder", &s.encoder);
                ck.load_module("encoder", &mut a.encoder)?;
            }
            _ => {
                return Err(Error::invalid(
                    "Student::copy_into_actor",
                    "one of the student and the actor has images (ppo.actor_images), the other not",
                ));
            }
        }
        match (&self.actor_rnn, &mut ac.actor_rnn) {
            (None, None) => {}
            (Some(s), Some(a)) => {
                let mut ck = Checkpoint::new();
                ck.insert_module("actor_rnn", s);
                ck.load_module("actor_rnn", a)?;
            }
            _ => return Err(Error::invalid("Student::copy_into_actor", "one of the student and the actor is recurrent, the other not")),
        }
        if let Some(n) = &self.obs_normalizer {
            ac.obs_normalizer = Some(n.clone());
        }
        Ok(())
    }
}

impl Module<f32> for Student {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<f32>)) {
        if let Some(e) = &self.front {
            e.encoder.visit(&join(prefix, "encoder"), f);
        }
        if let Some(r) = &self.actor_rnn {
            r.visit(&join(prefix, "actor_rnn"), f);
        }
        self.actor.visit(&join(prefix, "actor"), f);
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<f32>)) {
        if let Some(e) = &mut self.front {
            e.encoder.visit_mut(&join(prefix, "encoder"), f);
        }
        if let Some(r) = &mut self.actor_rnn {
            r.visit_mut(&join(prefix, "actor_rnn"), f);
        }
        self.actor.visit_mut(&join(prefix, "actor"), f);
    }
}

/// The experts that label the student's states.
pub trait Teacher {
    /// Number of experts; expert indices are `0..num_experts()`.
    fn num_experts(&self) -> usize;
    /// Width of one teacher observation row.
    fn obs_dim(&self) -> usize;
    /// Width of one action row.
    fn action_dim(&self) -> usize;
    /// Deterministic actions (means) of `expert` for the envs `envs` (ascending global env
    /// indices `0..N`, for per-env state), whose teacher observations are the rows of
    /// `teacher_obs [envs.len() × obs_dim]`, into `out [envs.len() × action_dim]`.
    fn act(&mut self, expert: usize, envs: &[usize], teacher_obs: &[f32], out: &mut [f32]) -> Result<()>;
    /// The episodes of the envs where `done[i]` ended (`done [N]`): a stateful teacher forgets
    /// them. Default: nothing.
    fn reset(&mut self, _done: &[bool]) {}
    /// The teacher's per-env state (recurrent experts), for an exact resume. Default: none.
    fn save_state(&self) -> Result<Vec<u8>> {
        Ok(Vec::new())
    }
    /// Restores [`Teacher::save_state`]. Default: accepts only an empty state.
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        if bytes.is_empty() { Ok(()) } else { Err(Error::invalid("Teacher::load_state", "this teacher keeps no state")) }
    }
}

/// Labels every env by its expert: groups the envs by `experts[i]`, runs each expert once on
/// its rows of `teacher_obs [N × teacher.obs_dim()]` and scatters the actions into
/// `out [N × teacher.action_dim()]`. Errors naming the env when an index is not an expert.
pub fn label_by_expert(teacher: &mut dyn Teacher, teacher_obs: &[f32], experts: &[usize], out: &mut [f32]) -> Result<()> {
    let (n, td, ad, k) = (experts.len(), teacher.obs_dim(), teacher.action_dim(), teacher.num_experts());
    if teacher_obs.len() != n * td || out.len() != n * ad {
        return Err(Error::shape(
            "label_by_expert (teacher observation, labels vs [N, dim])",
            &[teacher_obs.len(), out.len()],
            &[n * td, n * ad],
        ));
    }
    if let Some(i) = experts.iter().position(|&e| e >= k) {
        return Err(Error::invalid("label_by_expert", format!("env {i} names expert {}, but there are {k}", experts[i])));
    }
    let (mut envs, mut rows, mut acts) = (Vec::new(), Vec::new(), Vec::new());
    for e in 0..k {
        envs.clear();
        envs.extend((0..n).filter(|&i| experts[i] == e));
        if envs.is_empty() {
            continue;
        }
        rows.clear();
        for &i in &envs {
            rows.extend_from_slice(&teacher_obs[i * td..(i + 1) * td]);
        }
        acts.clear();
        acts.resize(envs.len() * ad, 0.0);
        teacher.act(e, &envs, &rows, &mut acts)?;
        for (j, &i) in envs.iter().enumerate() {
            out[i * ad..(i + 1) * ad].copy_from_slice(&acts[j * ad..(j + 1) * ad]);
        }
    }
    Ok(())
}

/// Trained PPO actors as the experts of a distillation, expert `k` = the `k`-th actor, each
/// with its own observation normalizer (from its checkpoint). A recurrent expert keeps a state
/// per env: zeroed when the env's episode ends, and when the env comes back to this expert
/// after another one labelled it (the expert starts its skill afresh).
pub struct ExpertSet {
    pub experts: Vec<ActorCritic>,
    /// Per expert, `[N × state_size]`.
    states: Vec<Vec<f32>>,
    /// The expert that labelled each env last (`usize::MAX`: none since the episode began).
    last: Vec<usize>,
    tmp_state: Vec<f32>,
    scratch: InferScratch,
}

impl ExpertSet {
    /// The experts for `num_envs` envs. Errors unless all read observations of one width and
    /// output continuous actions of one width.
    pub fn new(experts: Vec<ActorCritic>, num_envs: usize) -> Result<Self> {
        let first = experts.first().ok_or_else(|| Error::invalid("ExpertSet::new", "no experts given"))?;
        let (od, act) = (first.obs_dim, first.action);
        for (k, e) in experts.iter().enumerate() {
            if !matches!(e.action, super::ActionKind::Continuous(_)) || e.obs_dim != od || e.action != act {
                return Err(Error::invalid(
                    "ExpertSet::new",
                    format!(
                        "expert {k} reads {} values and outputs {:?}; expert 0 reads {od} and outputs {act:?} (continuous needed)",
                        e.obs_dim, e.action
                    ),
                ));
            }
        }
        let states = experts.iter().map(|e| vec![0.0; num_envs * e.state_dims().0]).collect();
        Ok(ExpertSet { experts, states, last: vec![usize::MAX; num_envs], tmp_state: Vec::new(), scratch: InferScratch::default() })
    }

    /// Expert `k` from the runner checkpoint `paths[k]` ([`ActorCritic::from_checkpoint`]).
    pub fn from_checkpoints<P: AsRef<Path>>(paths: &[P], num_envs: usize) -> Result<Self> {
        let experts =
            paths.iter().map(|p| Checkpoint::load(p).and_then(|ck| ActorCritic::from_checkpoint(&ck))).collect::<Result<Vec<_>>>()?;
        Self::new(experts, num_envs)
    }
}

impl Teacher for ExpertSet {
    fn num_experts(&self) -> usize {
        self.experts.len()
    }
    fn obs_dim(&self) -> usize {
        self.experts[0].obs_dim
    }
    fn action_dim(&self) -> usize {
        self.experts[0].action.out_dim()
    }
    fn act(&mut self, expert: usize, envs: &[usize], teacher_obs: &[f32], out: &mut [f32]) -> Result<()> {
        let e = self.experts.get(expert).ok_or_else(|| Error::invalid("ExpertSet::act", format!("no expert {expert}")))?;
        let s = e.state_dims().0;
        let states = &mut self.states[expert];
        self.tmp_state.clear();
        for &i in envs {
            if i >= self.last.len() {
                return Err(Error::invalid("ExpertSet::act", format!("env {i} of {}", self.last.len())));
            }
            let row = &mut states[i * s..(i + 1) * s];
            if self.last[i] != expert {
                row.iter_mut().for_each(|v| *v = 0.0);
            }
            self.tmp_state.extend_from_slice(row);
            self.last[i] = expert;
        }
        e.act_deterministic(teacher_obs, envs.len(), &mut self.tmp_state, &mut self.scratch, out)?;
        for (j, &i) in envs.iter().enumerate() {
            states[i * s..(i + 1) * s].copy_from_slice(&self.tmp_state[j * s..(j + 1) * s]);
        }
        Ok(())
    }
    fn reset(&mut self, done: &[bool]) {
        for (i, _) in done.iter().enumerate().filter(|(_, d)| **d) {
            if let Some(l) = self.last.get_mut(i) {
                *l = usize::MAX;
            }
        }
    }
    fn save_state(&self) -> Result<Vec<u8>> {
        crate::envs::state::encode(&(&self.states, &self.last))
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let (states, last): (Vec<Vec<f32>>, Vec<usize>) = crate::envs::state::decode(bytes, "ExpertSet")?;
        if last.len() != self.last.len()
            || states.len() != self.states.len()
            || states.iter().zip(&self.states).any(|(a, b)| a.len() != b.len())
        {
            return Err(Error::invalid("ExpertSet::load_state", "the state is of another expert set or env count"));
        }
        (self.states, self.last) = (states, last);
        Ok(())
    }
}

/// `num_steps_per_env` consecutive steps of one env, as collected.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Chunk {
    /// The iteration that collected it.
    pub iteration: usize,
    /// The env (index in the vector env).
    pub env: usize,
    /// Raw student observations `[T × obs_dim]`.
    pub obs: Vec<f32>,
    /// Teacher actions `[T × A]`.
    pub labels: Vec<f32>,
    /// `[T]`: the episode ended with this step (the next row starts a new one).
    pub dones: Vec<bool>,
    /// `[T]`: the expert that labelled the step.
    pub experts: Vec<usize>,
    /// The student's recurrent state when it acted at the first step `[S]` (empty when
    /// feed-forward).
    pub state0: Vec<f32>,
}

/// The aggregate dataset of DAgger: at most `capacity_chunks` chunks, the oldest dropped first.
#[derive(Clone, Debug)]
pub struct AggregateBuffer {
    chunks: VecDeque<Chunk>,
    capacity_chunks: usize,
    chunk_len: usize,
    dropped: u64,
}

impl AggregateBuffer {
    /// A buffer of `capacity` transitions in chunks of `chunk_len` steps (`capacity /
    /// chunk_len` chunks, at least 1).
    pub fn new(capacity: usize, chunk_len: usize) -> Self {
        let capacity_chunks = (capacity / chunk_len.max(1)).max(1);
        AggregateBuffer { chunks: VecDeque::with_capacity(capacity_chunks), capacity_chunks, chunk_len, dropped: 0 }
    }
    /// Appends a chunk, dropping the oldest when full.
    pub fn push(&mut self, c: Chunk) {
        if self.chunks.len() == self.capacity_chunks {
            self.chunks.pop_front();
            self.dropped += 1;
        }
        self.chunks.push_back(c);
    }
    pub fn len(&self) -> usize {
        self.chunks.len()
    }
    pub fn is_empty(&self) -> bool {
        self.chunks.is_empty()
    }
    /// Maximum number of chunks.
    pub fn capacity_chunks(&self) -> usize {
        self.capacity_chunks
    }
    /// Transitions held (`len · chunk_len`).
    pub fn transitions(&self) -> usize {
        self.chunks.len() * self.chunk_len
    }
    /// Chunks dropped so far.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
    /// The chunks, oldest first.
    pub fn chunks(&self) -> impl Iterator<Item = &Chunk> {
        self.chunks.iter()
    }
}

/// What one iteration measured.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct DistillStats {
    /// Mean supervised loss over the update's gradient steps.
    pub loss: f64,
    /// `p(it)` of the iteration just collected.
    pub beta: f64,
    /// Fraction of the collected steps the teacher drove.
    pub teacher_fraction: f64,
    /// Agreement: mean `|μ_student − a_teacher|` per action element over the collected steps
    /// (the student's mean before this update, on the states it visited).
    pub action_error: f64,
    /// The same per expert (NaN for an expert that labelled nothing).
    pub expert_action_error: Vec<f64>,
    /// Mean pre-clip gradient norm.
    pub grad_norm: f64,
    /// Transitions in the aggregate buffer after adding the rollout.
    pub buffer_transitions: usize,
    pub learning_rate: f64,
}

/// Every gradient step of [`Distillation::update`] is computed as this many parts (the
/// minibatch's chunks split in order) whose gradients are summed in order, so one and two
/// update threads give the same bits.
pub const GRAD_PARTS: usize = super::ppo::GRAD_CHUNKS;

/// What one part of a gradient step gives: its share of the loss, its gradients and (for a
/// recurrent student) the final states of its chunks `[part × S]`.
struct PartOut {
    loss: f64,
    grads: crate::nets::Grads<f32>,
    state: Vec<f32>,
}

/// The loss and gradients of the steps `window` of the chunks `part` (rows time-major), the
/// recurrent student starting from `state0 [part × S]`. The loss is this part's share of the
/// step's mean over `rows` transitions: `Σ_part w'·ℓ / rows`, `w'` the expert weight times
/// `wscale` (1 without `expert_weights`), `ℓ` a transition's loss averaged over the actions.
#[allow(clippy::too_many_arguments)] // the part, its window and start state, and the step's totals
fn part_pass(
    student: &Student,
    cfg: &DistillConfig,
    part: &[&Chunk],
    window: std::ops::Range<usize>,
    state0: &[f32],
    rows: usize,
    wscale: f64,
    tape: &mut Tape<f32>,
) -> Result<PartOut> {
    let (od, a, b, w) = (student.obs_dim, student.action_dim, part.len(), window.len());
    let (mut obs, mut labels, mut resets) = (Vec::with_capacity(w * b * od), Vec::with_capacity(w * b * a), Vec::with_capacity(w * b));
    let mut row_w: Vec<f32> = Vec::new();
    for k in window.clone() {
        for c in part {
            obs.extend_from_slice(&c.obs[k * od..(k + 1) * od]);
            labels.extend_from_slice(&c.labels[k * a..(k + 1) * a]);
            // the state is zeroed before step k when the episode ended at k − 1
            resets.push(k > 0 && c.dones[k - 1]);
            if let Some(&wk) = cfg.expert_weights.get(c.experts[k]) {
                row_w.extend(std::iter::repeat_n((wk * wscale) as f32, a));
            }
        }
    }
    tape.clear();
    let seq = Seq { steps: w, batch: b, state0, resets: &resets };
    let (mean, fin) = student.forward_tape(tape, &obs, student.actor_rnn.as_ref().map(|_| &seq))?;
    let target = tape.constant(Tensor::new(tape.shape(mean), labels)?);
    let d = tape.sub(mean, target)?;
    let e = match cfg.loss_type {
        LossType::Mse => tape.square(d),
        LossType::Huber => tape.unary(crate::nets::ops::UnaryKind::Huber(1.0), d),
        LossType::L1 => tape.abs(d),
    };
    let e = if row_w.is_empty() {
        e
    } else {
        let wv = tape.constant(Tensor::new(tape.shape(e), row_w)?);
        tape.mul(e, wv)?
    };
    let m = tape.mean(e);
    let loss = tape.mul_scalar(m, (w * b) as f32 / rows as f32);
    let value = tape.value(loss).data()[0] as f64;
    let grads = tape.backward(loss)?;
    let state = match fin {
        Some(f) => tape.value(f).data().to_vec(),
        None => Vec::new(),
    };
    Ok(PartOut { loss: value, grads, state })
}

/// The DAgger learner: student, Adam, the current rollout and the aggregate buffer.
pub struct Distillation {
    pub config: DistillConfig,
    pub student: Student,
    pub optimizer: Optimizer<f32>,
    pub buffer: AggregateBuffer,
    /// Updates done.
    pub iteration: usize,
    /// What the last [`Distillation::update`] measured.
    pub last_stats: Option<DistillStats>,
    /// Student recurrent states `[N × S]`.
    pub student_state: Vec<f32>,
    /// `[N]`: the teacher drives the env's current episode.
    pub teacher_drives: Vec<bool>,
    rng: ChaCha8Rng,
    shuffle_rng: ChaCha8Rng,
    num_envs: usize,
    num_experts: usize,
    step: usize,
    roll_obs: Vec<f32>,
    roll_labels: Vec<f32>,
    roll_dones: Vec<bool>,
    roll_experts: Vec<usize>,
    roll_state0: Vec<f32>,
    labels: Vec<f32>,
    actions: Vec<f32>,
    /// The two row parts of the student's batched inference (on the update pool), and its
    /// action means `[N × A]`.
    split: [StudentScratch; 2],
    mean: Vec<f32>,
    err_sum: Vec<f64>,
    err_count: Vec<u64>,
    teacher_steps: u64,
    pool: Option<rayon::ThreadPool>,
    /// One tape per gradient part, kept for their buffers.
    tapes: Vec<Tape<f32>>,
}

impl Distillation {
    /// A learner for `num_envs` envs with student observations of `obs_dim`, `action_dim`
    /// actions and `num_experts` experts. Errors naming the field of a bad config, or when
    /// `buffer_capacity` cannot hold one rollout (`num_envs · num_steps_per_env`).
    pub fn new(config: DistillConfig, obs_dim: usize, action_dim: usize, num_envs: usize, num_experts: usize) -> Result<Self> {
        config.validate()?;
        let t = config.num_steps_per_env;
        if config.buffer_capacity < num_envs * t {
            return Err(Error::Config {
                field: "distill.buffer_capacity".into(),
                msg: format!("{} transitions cannot hold one rollout of {num_envs} envs × {t} steps", config.buffer_capacity),
            });
        }
        if num_envs == 0 || num_experts == 0 {
            return Err(Error::invalid("Distillation::new", "needs at least one env and one expert"));
        }
        if !config.expert_weights.is_empty() && config.expert_weights.len() != num_experts {
            return Err(Error::Config {
                field: "distill.expert_weights".into(),
                msg: format!("{} weights for {num_experts} experts", config.expert_weights.len()),
            });
        }
        let student = Student::new(config.student.clone(), obs_dim, action_dim, &mut ChaCha8Rng::seed_from_u64(config.seed))?;
        let mut group = ParamGroup::new("student", config.learning_rate);
        if let Some(n) = config.max_grad_norm {
            group = group.max_grad_norm(n);
        }
        let optimizer = Optimizer::new(OptimKind::adam(), group)?;
        let pool = super::ppo::update_pool(config.update_threads, "distill-update", "Distillation::new")?;
        let s = student.state_size();
        let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(config.seed, 2));
        let p0 = config.teacher_act_prob.at(0);
        let teacher_drives = (0..num_envs).map(|_| rng.random::<f64>() < p0).collect();
        Ok(Distillation {
            buffer: AggregateBuffer::new(config.buffer_capacity, t),
            shuffle_rng: ChaCha8Rng::seed_from_u64(derive_seed(config.seed, 3)),
            rng,
            student,
            optimizer,
            iteration: 0,
            last_stats: None,
            student_state: vec![0.0; num_envs * s],
            teacher_drives,
            num_envs,
            num_experts,
            step: 0,
            roll_obs: vec![0.0; t * num_envs * obs_dim],
            roll_labels: vec![0.0; t * num_envs * action_dim],
            roll_dones: vec![false; t * num_envs],
            roll_experts: vec![0; t * num_envs],
            roll_state0: vec![0.0; num_envs * s],
            labels: vec![0.0; num_envs * action_dim],
            actions: vec![0.0; num_envs * action_dim],
            split: Default::default(),
            mean: Vec::new(),
            err_sum: vec![0.0; num_experts],
            err_count: vec![0; num_experts],
            teacher_steps: 0,
            pool,
            tapes: Vec::new(),
            config,
        })
    }

    /// Starts from `student` (a [`Student::save`] file or another distillation's checkpoint,
    /// read by [`Student::load`]): its weights and observation normalizer replace the fresh
    /// ones; the optimizer, the empty buffer, the iteration count and the β schedule stay at
    /// their start. Only before the first update; errors when the student is not of this
    /// config's architecture (the differing parts named).
    pub fn init_student(&mut self, student: Student) -> Result<()> {
        let bad = |msg: String| Err(Error::invalid("Distillation::init_student", msg));
        if self.iteration != 0 {
            return bad(format!("the learner has done {} updates; a warm start comes before the first", self.iteration));
        }
        let mine = &self.student;
        if (student.obs_dim, student.action_dim) != (mine.obs_dim, mine.action_dim) {
            return bad(format!(
                "the student reads {} values and outputs {}; this learner's {} and {}",
                student.obs_dim, student.action_dim, mine.obs_dim, mine.action_dim
            ));
        }
        if student.config != mine.config {
            return bad(format!("the student is built as {:?}; distill.student is {:?}", student.config, mine.config));
        }
        self.student = student;
        Ok(())
    }

    pub fn num_envs(&self) -> usize {
        self.num_envs
    }

    /// New episodes everywhere: zero student states, the teacher told, β drawn anew for every
    /// env with `p(iteration)`.
    pub fn reset_episodes(&mut self, teacher: &mut dyn Teacher) {
        self.student_state.iter_mut().for_each(|v| *v = 0.0);
        teacher.reset(&vec![true; self.num_envs]);
        let p = self.config.teacher_act_prob.at(self.iteration);
        for d in &mut self.teacher_drives {
            *d = self.rng.random::<f64>() < p;
        }
    }

    /// Labels the current states (`teacher_obs [N × teacher_dim]`, `experts [N]`), records the
    /// step and returns the actions `[N × A]` to step the envs with: the teacher's label where
    /// it drives the episode, else the student's mean (from raw `obs [N × obs_dim]`, advancing
    /// its state) plus `N(0, σ²)` noise. Errors when the rollout is full, on bad shapes or
    /// expert indices, and on non-finite actions.
    pub fn act(&mut self, obs: &[f32], teacher_obs: &[f32], experts: &[usize], teacher: &mut dyn Teacher) -> Result<&[f32]> {
        let (n, t, a, od) = (self.num_envs, self.step, self.student.action_dim, self.student.obs_dim);
        if t == self.config.num_steps_per_env {
            return Err(Error::invalid("Distillation::act", "the rollout is full; call update"));
        }
        if obs.len() != n * od || experts.len() != n {
            return Err(Error::shape("Distillation::act (obs, experts vs [N, obs_dim], [N])", &[obs.len(), experts.len()], &[n * od, n]));
        }
        if teacher.num_experts() != self.num_experts || teacher.action_dim() != a {
            return Err(Error::invalid("Distillation::act", "the teacher's expert count or action width differs from the learner's"));
        }
        label_by_expert(teacher, teacher_obs, experts, &mut self.labels)?;
        if t == 0 {
            self.roll_state0.copy_from_slice(&self.student_state);
        }
        self.roll_obs[t * n * od..(t + 1) * n * od].copy_from_slice(obs);
        self.roll_labels[t * n * a..(t + 1) * n * a].copy_from_slice(&self.labels);
        self.roll_experts[t * n..(t + 1) * n].copy_from_slice(experts);
        // in two row parts on the update pool's threads, idle during the rollout (the bits of one call)
        let student = &self.student;
        super::policy::infer_split(
            self.pool.as_ref(),
            obs,
            n,
            &mut self.student_state,
            &mut self.split,
            a,
            &mut self.mean,
            &|x, r, st, s, y| {
                y.copy_from_slice(student.infer(x, r, st, s)?);
                Ok(())
            },
        )?;
        let mean = &self.mean;
        let sigma = self.config.action_noise_std;
        for i in 0..n {
            let (mu, lab) = (&mean[i * a..(i + 1) * a], &self.labels[i * a..(i + 1) * a]);
            let err: f64 = mu.iter().zip(lab).map(|(m, l)| (m - l).abs() as f64).sum::<f64>() / a as f64;
            self.err_sum[experts[i]] += err;
            self.err_count[experts[i]] += 1;
            let out = &mut self.actions[i * a..(i + 1) * a];
            // the noise is drawn for every env, so the stream does not depend on β
            for (j, o) in out.iter_mut().enumerate() {
                let eps = if sigma > 0.0 { init::normal(&mut self.rng) } else { 0.0 };
                *o = if self.teacher_drives[i] { lab[j] } else { mu[j] + (sigma * eps) as f32 };
            }
            self.teacher_steps += self.teacher_drives[i] as u64;
        }
        if let Some(k) = self.actions.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite { origin: format!("distillation action of env {} (student or teacher output)", k / a) });
        }
        Ok(&self.actions)
    }

    /// Records which episodes ended in the step (`dones [N]`: terminated or truncated), zeroes
    /// the student states there, tells the teacher, and draws for each new episode whether the
    /// teacher drives it (probability `p(iteration)`).
    pub fn process_env_step(&mut self, dones: &[bool], teacher: &mut dyn Teacher) -> Result<()> {
        let n = self.num_envs;
        if dones.len() != n {
            return Err(Error::shape("Distillation::process_env_step (dones vs [N])", &[dones.len()], &[n]));
        }
        if self.step == self.config.num_steps_per_env {
            return Err(Error::invalid("Distillation::process_env_step", "the rollout is full; call update"));
        }
        self.roll_dones[self.step * n..(self.step + 1) * n].copy_from_slice(dones);
        if let Some(r) = &self.student.actor_rnn {
            r.reset_rows(&mut self.student_state, dones)?;
        }
        teacher.reset(dones);
        let p = self.config.teacher_act_prob.at(self.iteration);
        for (d, &done) in self.teacher_drives.iter_mut().zip(dones) {
            if done {
                *d = self.rng.random::<f64>() < p;
            }
        }
        self.step += 1;
        Ok(())
    }

    /// Adds the full rollout to the aggregate buffer and fits the student to the buffer's
    /// labels (`num_learning_epochs` passes of `num_mini_batches` shuffled minibatches of whole
    /// chunks; a recurrent student in truncated-BPTT windows, see the module docs), then merges
    /// the rollout into the normalizer. Errors when the rollout is not full.
    pub fn update(&mut self) -> Result<DistillStats> {
        let (n, t, a, od) = (self.num_envs, self.config.num_steps_per_env, self.student.action_dim, self.student.obs_dim);
        if self.step != t {
            return Err(Error::invalid("Distillation::update", format!("the rollout has {} of {t} steps", self.step)));
        }
        let s = self.student.state_size();
        for i in 0..n {
            let mut c = Chunk {
                iteration: self.iteration,
                env: i,
                obs: Vec::with_capacity(t * od),
                labels: Vec::with_capacity(t * a),
                dones: Vec::with_capacity(t),
                experts: Vec::with_capacity(t),
                state0: self.roll_state0[i * s..(i + 1) * s].to_vec(),
            };
            for k in 0..t {
                let r = k * n + i;
                c.obs.extend_from_slice(&self.roll_obs[r * od..(r + 1) * od]);
                c.labels.extend_from_slice(&self.roll_labels[r * a..(r + 1) * a]);
                c.dones.push(self.roll_dones[r]);
                c.experts.push(self.roll_experts[r]);
            }
            self.buffer.push(c);
        }
        let (mut loss_sum, mut grad_sum, mut steps) = (0.0f64, 0.0f64, 0usize);
        let m = self.buffer.len();
        let mut order: Vec<usize> = (0..m).collect();
        for _ in 0..self.config.num_learning_epochs {
            // Fisher–Yates with the learner's own stream
            for i in (1..m).rev() {
                order.swap(i, self.shuffle_rng.random_range(0..=i));
            }
            let per = m.div_ceil(self.config.num_mini_batches.min(m));
            for mb in order.chunks(per) {
                let (l, g, k) = self.fit_minibatch(mb)?;
                (loss_sum, grad_sum, steps) = (loss_sum + l, grad_sum + g, steps + k);
            }
        }
        if let Some(norm) = &mut self.student.obs_normalizer {
            let p = self.student.proprio_dim;
            let proprio: Vec<f32> = self.roll_obs.chunks_exact(od).flat_map(|r| r[..p].iter().copied()).collect();
            norm.update(&proprio, n * t)?;
        }
        let stats = DistillStats {
            loss: loss_sum / steps.max(1) as f64,
            beta: self.config.teacher_act_prob.at(self.iteration),
            teacher_fraction: self.teacher_steps as f64 / (n * t) as f64,
            action_error: self.err_sum.iter().sum::<f64>() / self.err_count.iter().sum::<u64>().max(1) as f64,
            expert_action_error: self
                .err_sum
                .iter()
                .zip(&self.err_count)
                .map(|(&e, &c)| if c > 0 { e / c as f64 } else { f64::NAN })
                .collect(),
            grad_norm: grad_sum / steps.max(1) as f64,
            buffer_transitions: self.buffer.transitions(),
            learning_rate: self.config.learning_rate,
        };
        self.err_sum.iter_mut().for_each(|v| *v = 0.0);
        self.err_count.iter_mut().for_each(|v| *v = 0);
        self.teacher_steps = 0;
        self.step = 0;
        self.iteration += 1;
        self.last_stats = Some(stats.clone());
        Ok(stats)
    }

    /// Gradient steps on the chunks `idx` of the buffer; returns (Σ loss, Σ grad norm, steps).
    /// A feed-forward student takes one step on all their transitions, a recurrent one a step
    /// per truncated-BPTT window. Each step's loss and gradient are computed in
    /// [`GRAD_PARTS`] parts (the chunks split in order), on the update pool when there is
    /// one, and summed in part order.
    fn fit_minibatch(&mut self, idx: &[usize]) -> Result<(f64, f64, usize)> {
        let t = self.config.num_steps_per_env;
        let chunks: Vec<&Chunk> = idx.iter().map(|&i| &self.buffer.chunks[i]).collect();
        let (b, s) = (chunks.len(), self.student.state_size());
        let per = b.div_ceil(GRAD_PARTS).max(1);
        let parts: Vec<&[&Chunk]> = chunks.chunks(per).collect();
        let window = if self.student.actor_rnn.is_some() { self.config.gradient_length } else { t };
        let mut state: Vec<f32> = chunks.iter().flat_map(|c| c.state0.iter().copied()).collect();
        let (mut loss_sum, mut grad_sum, mut steps) = (0.0, 0.0, 0);
        let mut t0 = 0;
        while t0 < t {
            let t1 = (t0 + window).min(t);
            let rows = (t1 - t0) * b;
            // expert_weights: each row's weight over the mean weight of the whole step's rows
            let w = &self.config.expert_weights;
            let wscale = if w.is_empty() {
                1.0
            } else {
                let total: f64 = chunks.iter().flat_map(|c| &c.experts[t0..t1]).map(|&k| w[k]).sum();
                if total > 0.0 { rows as f64 / total } else { 0.0 }
            };
            let (student, cfg, st) = (&self.student, &self.config, &state);
            let outs = super::ppo::run_on_tapes(self.pool.as_ref(), &parts, &mut self.tapes, |j, part, tape| {
                let start = &st[j * per * s..(j * per + part.len()) * s];
                part_pass(student, cfg, part, t0..t1, start, rows, wscale, tape)
            });
            let mut grads: Option<crate::nets::Grads<f32>> = None;
            let mut next = Vec::with_capacity(b * s);
            for o in outs {
                let o = o?;
                loss_sum += o.loss;
                next.extend_from_slice(&o.state);
                match &mut grads {
                    Some(g) => g.accumulate(o.grads),
                    None => grads = Some(o.grads),
                }
            }
            let st = self.optimizer.step(&mut self.student, &grads.unwrap_or_default())?;
            grad_sum += st.total_grad_norm();
            steps += 1;
            // detached: the next window starts from the state these parameters reached
            state = next;
            t0 = t1;
        }
        Ok((loss_sum, grad_sum, steps))
    }

    /// The learner's state beyond [`Distillation::checkpoint`], at an update boundary: the
    /// RNG streams (exploration noise and β draws, minibatch shuffles), the per-env student
    /// states and β draws, and the aggregate buffer. With the envs' and the teacher's state it
    /// makes a resume exact ([`learn`] stores all three in its checkpoints as `rollout_state`;
    /// [`resume`] reads them). Errors in the middle of a rollout.
    pub fn rollout_state(&self) -> Result<Vec<u8>> {
        if self.step != 0 {
            return Err(Error::invalid("Distillation::rollout_state", "only at an update boundary (the rollout is not empty)"));
        }
        let b = &self.buffer;
        crate::envs::state::encode(&(&self.rng, &self.shuffle_rng, &self.student_state, &self.teacher_drives, &b.chunks, b.dropped))
    }

    /// Restores [`Distillation::rollout_state`]; errors (restoring nothing) when it is of
    /// another learner's shape (env count, widths, buffer capacity).
    pub fn load_rollout_state(&mut self, bytes: &[u8]) -> Result<()> {
        type State = (ChaCha8Rng, ChaCha8Rng, Vec<f32>, Vec<bool>, VecDeque<Chunk>, u64);
        let (rng, shuffle_rng, student_state, teacher_drives, chunks, dropped): State = crate::envs::state::decode(bytes, "Distillation")?;
        let (t, od, a, s) = (self.config.num_steps_per_env, self.student.obs_dim, self.student.action_dim, self.student.state_size());
        let chunk_ok = |c: &Chunk| {
            c.env < self.num_envs
                && c.obs.len() == t * od
                && c.labels.len() == t * a
                && c.dones.len() == t
                && c.experts.len() == t
                && c.experts.iter().all(|&e| e < self.num_experts)
                && c.state0.len() == s
        };
        if student_state.len() != self.student_state.len()
            || teacher_drives.len() != self.num_envs
            || chunks.len() > self.buffer.capacity_chunks
            || !chunks.iter().all(chunk_ok)
        {
            return Err(Error::invalid(
                "Distillation::load_rollout_state",
                "the state is of another learner (env count, observation, action or state width, rollout length or buffer capacity)",
            ));
        }
        (self.rng, self.shuffle_rng, self.student_state, self.teacher_drives) = (rng, shuffle_rng, student_state, teacher_drives);
        (self.buffer.chunks, self.buffer.dropped) = (chunks, dropped);
        self.step = 0;
        Ok(())
    }

    /// The student, the optimizer state and the iteration (metadata `iteration`, `distill`:
    /// the config, `student`: the architecture). [`Student::from_checkpoint`] reads the student
    /// back; [`Distillation::restore`] the whole learner.
    pub fn checkpoint(&self) -> Checkpoint {
        let mut ck = Checkpoint::new();
        ck.metadata = serde_json::json!({
            "iteration": self.iteration,
            "distill": serde_json::to_value(&self.config).unwrap_or(serde_json::Value::Null),
        });
        self.student.insert_into(&mut ck);
        self.optimizer.save_state(&mut ck, "optim");
        ck
    }

    /// Restores [`Distillation::checkpoint`] (same architecture): the student, its normalizer,
    /// the optimizer state and the iteration. The aggregate buffer starts empty; [`resume`]
    /// also restores it, the RNGs and the envs from a [`learn`] checkpoint.
    pub fn restore(&mut self, ck: &Checkpoint) -> Result<()> {
        ck.load_module("policy", &mut self.student)?;
        if let Some(n) = &mut self.student.obs_normalizer {
            n.load_state(ck, "obs_normalizer")?;
        }
        self.optimizer.load_state(ck, "optim")?;
        self.iteration = ck.metadata.get("iteration").and_then(|v| v.as_u64()).ok_or_else(|| Error::Format {
            path: ck.source().map_or_else(|| PathBuf::from("<in-memory checkpoint>"), Path::to_path_buf),
            location: "metadata.iteration".into(),
            msg: "missing or malformed".into(),
        })? as usize;
        self.buffer = AggregateBuffer::new(self.config.buffer_capacity, self.config.num_steps_per_env);
        self.step = 0;
        Ok(())
    }
}

/// Columns of the distillation `metrics.csv` before the `Expert/<k>/action_error` ones.
pub const DISTILL_METRIC_COLUMNS: [&str; 14] = [
    "iteration",
    "steps",
    "wall_s",
    "collection_s",
    "learning_s",
    "steps_per_s",
    "mean_return",
    "mean_episode_length",
    "loss",
    "beta",
    "teacher_fraction",
    "action_error",
    "grad_norm",
    "buffer_transitions",
];

/// Runs distillation on `env` with `teacher` until a budget of `rc` is reached
/// (`max_iterations`, `max_steps`, `minutes`; `stop_at_return` too), counting iterations
/// across calls. Of `rc` it also uses `save_interval`, `out_dir`, `task` and `progress`; the
/// env count, threads and seed belong to whoever built `env`. At iteration 0 the envs are
/// reset from `derive_seed(d.config.seed, 1)`.
///
/// With `out_dir`, writes `out_dir/<task>/<timestamp>/`: `config.toml` (`[runner]` and
/// `[distill]`), `metrics.csv` (one row per iteration: [`DISTILL_METRIC_COLUMNS`] and one
/// `Expert/<k>/action_error` per expert), `checkpoints/model_<it>.safetensors` every
/// `save_interval` iterations and at the end ([`learn_checkpoint`]: [`resume`] continues
/// from one exactly), `summary.json`.
/// The envs name the expert of each state ([`crate::envs::Env::expert_index`]); with a single
/// expert they may name none.
pub fn learn<E: Env>(d: &mut Distillation, env: &mut VecEnv<E>, teacher: &mut dyn Teacher, rc: &RunnerConfig) -> Result<Summary> {
    if env.num_envs() != d.num_envs() || env.obs_dim() != d.student.obs_dim || env.act_dim() != d.student.action_dim {
        return Err(Error::invalid("distill::learn", "the vector env's size, observation or action width differs from the learner's"));
    }
    if env.teacher_dim() != teacher.obs_dim() {
        return Err(Error::invalid(
            "distill::learn",
            format!("the teacher reads {} values, the envs' teacher observation has {}", teacher.obs_dim(), env.teacher_dim()),
        ));
    }
    if rc.save_interval == 0 {
        return Err(Error::Config { field: "runner.save_interval".into(), msg: "must be ≥ 1".into() });
    }
    let start = Instant::now();
    let (n, t) = (env.num_envs(), d.config.num_steps_per_env);
    let per = (n * t) as u64;
    let target = match (rc.max_iterations, rc.max_steps.map(|s| s.div_ceil(per) as usize)) {
        (Some(a), Some(b)) => a.min(b),
        (Some(a), None) | (None, Some(a)) => a,
        (None, None) => usize::MAX,
    };
    let mut run_dir = None;
    let mut metrics = None;
    if let Some(root) = &rc.out_dir {
        let dir = super::runner::create_run_dir(root, &rc.task)?;
        #[derive(Serialize)]
        struct Both<'a> {
            runner: &'a RunnerConfig,
            distill: &'a DistillConfig,
        }
        let toml = toml::to_string_pretty(&Both { runner: rc, distill: &d.config })
            .map_err(|e| Error::invalid("distill::learn", format!("config to TOML: {e}")))?;
        let cpath = dir.join("config.toml");
        std::fs::write(&cpath, toml).map_err(|e| Error::io(&cpath, e))?;
        let mpath = dir.join("metrics.csv");
        let mut w = std::io::BufWriter::new(std::fs::File::create(&mpath).map_err(|e| Error::io(&mpath, e))?);
        let mut header = DISTILL_METRIC_COLUMNS.join(",");
        for k in 0..teacher.num_experts() {
            header.push_str(&format!(",Expert/{k}/action_error"));
        }
        writeln!(w, "{header}").map_err(|e| Error::io(&mpath, e))?;
        metrics = Some(w);
        run_dir = Some(dir);
    }
    let save = |d: &Distillation, env: &VecEnv<E>, teacher: &dyn Teacher, dir: &Option<PathBuf>| -> Result<()> {
        match dir {
            Some(dir) => {
                let path = dir.join("checkpoints").join(format!("model_{}.safetensors", d.iteration));
                learn_checkpoint(d, env, teacher)?.save(path)
            }
            None => Ok(()),
        }
    };
    let bar = super::runner::progress_bar(rc.progress, target, d.iteration);
    let zeros = vec![0usize; n];
    let (mut steps_this_call, mut seconds_to_target) = (0u64, None);
    if d.iteration == 0 {
        env.reset(derive_seed(d.config.seed, 1));
        d.reset_episodes(teacher);
    }
    let mut saved = None;
    let mut dones = vec![false; n];
    while d.iteration < target {
        let t0 = Instant::now();
        for _ in 0..t {
            let experts = match env.expert_indices() {
                Ok(e) => e,
                Err(_) if teacher.num_experts() == 1 => &zeros,
                Err(e) => return Err(e),
            };
            let actions = d.act(env.obs(), env.teacher_obs(), experts, teacher)?;
            env.step(actions)?;
            for (o, (&a, &b)) in dones.iter_mut().zip(env.terminated().iter().zip(env.truncated())) {
                *o = a || b;
            }
            d.process_env_step(&dones, teacher)?;
        }
        let t1 = Instant::now();
        let stats = d.update()?;
        let t2 = Instant::now();
        steps_this_call += per;
        let ep = env.episodes();
        let (ret, len) = (ep.mean_return().unwrap_or(f64::NAN), ep.mean_length().unwrap_or(f64::NAN));
        if let Some(w) = &mut metrics {
            let (coll, learn) = ((t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64());
            let row: Vec<String> = [
                d.iteration as f64,
                (d.iteration as u64 * per) as f64,
                start.elapsed().as_secs_f64(),
                coll,
                learn,
                per as f64 / (coll + learn).max(1e-9),
                ret,
                len,
                stats.loss,
                stats.beta,
                stats.teacher_fraction,
                stats.action_error,
                stats.grad_norm,
                stats.buffer_transitions as f64,
            ]
            .iter()
            .chain(&stats.expert_action_error)
            .map(|v| format!("{v}"))
            .collect();
            writeln!(w, "{}", row.join(",")).map_err(|e| Error::io("metrics.csv", e))?;
            w.flush().map_err(|e| Error::io("metrics.csv", e))?;
        }
        bar.set_position(d.iteration as u64);
        bar.set_message(format!("loss {:.4}, action error {:.4}, β {:.2}", stats.loss, stats.action_error, stats.beta));
        if d.iteration.is_multiple_of(rc.save_interval) {
            save(d, env, teacher, &run_dir)?;
            saved = Some(d.iteration);
        }
        if rc.stop_at_return.is_some_and(|r| ret >= r) {
            seconds_to_target = Some(start.elapsed().as_secs_f64());
            break;
        }
        if rc.minutes.is_some_and(|m| start.elapsed().as_secs_f64() >= m * 60.0) {
            break;
        }
    }
    bar.finish_and_clear();
    if saved != Some(d.iteration) {
        save(d, env, teacher, &run_dir)?;
    }
    let wall = start.elapsed().as_secs_f64();
    let ep = env.episodes();
    let summary = Summary {
        task: rc.task.clone(),
        mean_return: ep.mean_return().unwrap_or(f64::NAN),
        mean_episode_length: ep.mean_length().unwrap_or(f64::NAN),
        iterations: d.iteration,
        steps: d.iteration as u64 * per,
        wall_seconds: wall,
        steps_per_s: steps_this_call as f64 / wall.max(1e-9),
        seconds_to_target,
        run_dir: run_dir.clone(),
    };
    if let Some(dir) = &run_dir {
        let p = dir.join("summary.json");
        let s = serde_json::to_string_pretty(&summary).map_err(|e| Error::invalid("distill::learn", e.to_string()))?;
        std::fs::write(&p, s).map_err(|e| Error::io(&p, e))?;
    }
    Ok(summary)
}

/// [`Distillation::checkpoint`] plus, when the envs can save their state, the tensor
/// `rollout_state`: the vector env's state, [`Distillation::rollout_state`] and the teacher's
/// state, so that [`resume`] continues bit for bit (same env count and config).
pub fn learn_checkpoint<E: Env>(d: &Distillation, env: &VecEnv<E>, teacher: &dyn Teacher) -> Result<Checkpoint> {
    let mut ck = d.checkpoint();
    if let Some(e) = env.save_state()? {
        let bytes = crate::envs::state::encode(&(e, d.rollout_state()?, teacher.save_state()?))?;
        ck.insert("rollout_state".to_string(), crate::nets::AnyTensor::u8_vec(bytes));
    }
    Ok(ck)
}

/// Restores a [`learn`] checkpoint into `d`, the envs and the teacher, for [`learn`] to
/// continue: exactly when it holds `rollout_state` (written by envs that save their state),
/// else the student, optimizer and iteration only, with an empty buffer and the envs reset
/// from `derive_seed(seed, iteration + 1)`. Errors name the checkpoint's tensor at fault.
pub fn resume<E: Env>(d: &mut Distillation, env: &mut VecEnv<E>, teacher: &mut dyn Teacher, ck: &Checkpoint) -> Result<()> {
    d.restore(ck)?;
    if !ck.contains("rollout_state") {
        env.reset(derive_seed(d.config.seed, d.iteration as u64 + 1));
        d.reset_episodes(teacher);
        return Ok(());
    }
    let located = |e: Error| Error::Format {
        path: ck.source().map_or_else(|| PathBuf::from("<in-memory checkpoint>"), Path::to_path_buf),
        location: "tensor `rollout_state`".into(),
        msg: e.to_string(),
    };
    let (e, learner, t): (Vec<u8>, Vec<u8>, Vec<u8>) =
        crate::envs::state::decode(ck.bytes("rollout_state")?, "rollout").map_err(located)?;
    d.load_rollout_state(&learner).map_err(located)?;
    teacher.load_state(&t).map_err(located)?;
    env.load_state(&e).map_err(located)
}

#[cfg(test)]
#[path = "distill_tests.rs"]
pub(crate) mod tests;
