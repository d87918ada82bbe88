//! The training loop: rollouts on a [`VecEnv`], PPO updates, metrics, checkpoints, resume
//! and the non-finite guard.
//!
//! # Run directory
//! With `out_dir` set, a run writes `out_dir/<task>/<timestamp>/`:
//! - `config.toml`: the full [`TrainConfig`];
//! - `metrics.csv`: one row per iteration (the [`UpdateStats`] health metrics, timing, mean
//!   return/length and one `Episode/<term>` column per reward term);
//! - `checkpoints/model_<it>.safetensors` every `save_interval` iterations and at the end;
//! - `summary.json`: final mean return, steps, wall seconds, steps/s;
//! - `curves.png`, `episode_terms.png`: training curves ([`crate::viz::plot::plot_run`]).
//!
//! # Exact resume
//! A checkpoint holds the parameters, the Adam moments, the normalizers (with counts), the
//! learning rate, the iteration, the step count and the sampling RNG's exact position, and
//! the **rollout state**: the vector env's whole state ([`VecEnv::save_state`]: every env's
//! world, RNG, episode counters and curriculum level, the current observations, the episode
//! log) and the recurrent policy states, one `U8` tensor `rollout_state.<rank>` per rank.
//! The envs are reset once, at iteration 0 (from `derive_seed(seed, 1)`), and then run on:
//! episodes end only by their own terminations and time limits. So training N + M
//! iterations straight gives bit-identical parameters, metrics and env states to N, save,
//! load, M, for any checkpoint.
//!
//! Envs that cannot save their state ([`Env::save_state`] is `Ok(None)`: users' own envs
//! that do not implement it) keep exactness the older way: they are reset from
//! `derive_seed(seed, iteration + 1)` at every checkpoint boundary (iterations that are
//! multiples of `save_interval`) and the recurrent states zeroed there, in a straight run
//! and a resumed one alike; then only the periodic checkpoints resume exactly. A checkpoint
//! without a rollout state (written before rollout states existed) resumes with such a reset.
//!
//! With an [`AmpConfig`] and expert data ([`Runner::with_amp_expert`]) the loop trains an
//! adversarial motion prior beside PPO ([`crate::algos::amp`]): rewards become the
//! task/style mix, the discriminator steps after every PPO minibatch, `metrics.csv` gains
//! the `AMP/*` columns, and checkpoints hold the discriminator, its optimizer and the AMP
//! normalizer (the replay buffer is emptied at every checkpoint boundary instead).
//!
//! # Data-parallel training
//! [`Runner::new_distributed`] makes one rank of a job ([`super::comm`]): every rank steps
//! `num_envs` envs (env indices and seeds global), gradients and statistics are summed over
//! ranks, and the ranks hold identical parameters, which every iteration checks by hash.
//! Steps and budgets count the whole job's steps; the metrics' means are over all ranks'
//! episodes; stopping on minutes or a return is rank 0's decision, taken by all. Only rank 0
//! writes the run directory; a checkpoint holds every rank's env states, and resuming needs
//! the same number of ranks.
//!
//! # Non-finite guard
//! Every iteration checks the parameters, the actions, the observations, the rewards, the
//! returns, the losses and (in the optimizer) the gradients; the first non-finite value
//! stops training with [`Error::NonFinite`] naming it, the iteration and the last good
//! checkpoint, which is left untouched.

use super::amp::{AMP_METRIC_COLUMNS, Amp, AmpConfig, AmpStats};
use super::comm::{self, Comm, Local, Shard};
use super::policy::ActionKind;
use super::ppo::{Ppo, PpoConfig, UpdateStats};
use crate::envs::{Env, VecEnv, derive_seed};
use crate::nets::{AnyTensor, Checkpoint};
use crate::{Error, Result};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

/// Loop settings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunnerConfig {
    /// Task name, the run directory's parent. Default "task".
    pub task: String,
    /// The one seed: network init, sampling, shuffling, env resets. Default 0.
    pub seed: u64,
    /// Parallel envs N. Default 64.
    pub num_envs: usize,
    /// Threads stepping the envs (results do not depend on it). Default 1.
    pub threads: usize,
    /// Stop after this many iterations in total (counted from 0, across resumes). Default none.
    pub max_iterations: Option<usize>,
    /// Stop once this many env steps have been taken in total. Default none.
    pub max_steps: Option<u64>,
    /// Wall-clock budget of this call of [`Runner::learn`], minutes. Default none.
    pub minutes: Option<f64>,
    /// Stop early once the mean return of the last 100 episodes reaches this. Default none.
    pub stop_at_return: Option<f64>,
    /// Checkpoint period in iterations (for envs that cannot save their state, also the
    /// period of the env resets that keep resume exact; see the module docs). Default 50.
    pub save_interval: usize,
    /// After the reset at iteration 0, move every env's episode counter to a random step
    /// below the time limit (rsl_rl's `init_at_random_ep_len`, which Isaac Lab's train.py
    /// turns on), so that the time-outs of envs that never fall are spread out. Default false.
    pub init_at_random_ep_len: bool,
    /// Root of the run directories; none: write nothing. Default none.
    pub out_dir: Option<PathBuf>,
    /// Show the progress bar (hidden anyway when stderr is not a terminal). Default true.
    pub progress: bool,
}

impl Default for RunnerConfig {
    fn default() -> Self {
        RunnerConfig {
            task: "task".into(),
            seed: 0,
            num_envs: 64,
            threads: 1,
            max_iterations: None,
            max_steps: None,
            minutes: None,
            stop_at_return: None,
            save_interval: 50,
            init_at_random_ep_len: false,
            out_dir: None,
            progress: true,
        }
    }
}

/// Everything a run is configured by; written to `config.toml`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrainConfig {
    pub runner: RunnerConfig,
    pub ppo: PpoConfig,
    /// Adversarial motion prior (the `[amp]` table); absent: plain PPO. An AMP run also
    /// needs expert transitions ([`Runner::with_amp_expert`]). Default none.
    pub amp: Option<AmpConfig>,
    /// The task's own settings (the `[env]` table), kept verbatim so that `config.toml` and
    /// checkpoints hold the whole run; a task example deserializes it into its typed config
    /// (for example `WalkConfig`), which reports any bad field. Default empty.
    pub env: toml::Table,
}

impl TrainConfig {
    /// Reads a TOML file; missing fields keep their defaults.
    pub fn from_toml_file(path: impl AsRef<Path>) -> Result<Self> {
        let p = path.as_ref();
        let text = std::fs::read_to_string(p).map_err(|e| Error::io(p, e))?;
        Self::from_toml_str(&text, p)
    }

    /// Parses `text`, the contents of file `p`: errors name `p` and the line at fault.
    pub fn from_toml_str(text: &str, p: &Path) -> Result<Self> {
        toml::from_str(text).map_err(|e| toml_error(p, text, &e))
    }
}

/// Deep merge of TOML tables, how a `--config` file goes over an example's recipe: every
/// entry of `over` replaces `base`'s, except tables, which merge key by key — unless the two
/// name different variants of a tagged enum (`type = "…"`, as `teacher_act_prob = { type =
/// "exp", scale = 100.0 }` over a constant): then `over`'s table replaces `base`'s whole, so
/// no field of the other variant is left behind.
pub fn merge_toml(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) if o.get("type").is_none_or(|t| b.get("type") == Some(t)) => {
                merge_toml(b, o)
            }
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// `over` (the contents of file `p`, in TOML) merged over the serialized `base` by
/// [`merge_toml`], read back as a `T`: only what the file gives changes. Errors name `p` and,
/// where the file alone shows the fault (bad syntax, an unknown field, a wrong type), its line.
pub fn overlay_toml<T: Serialize + serde::de::DeserializeOwned>(base: &T, over: &str, p: &Path) -> Result<T> {
    let located = |e: &toml::de::Error| toml_error(p, over, e);
    let given: toml::Table = toml::from_str(over).map_err(|e| located(&e))?;
    let mut merged =
        toml::Table::try_from(base).map_err(|e| Error::Format { path: p.into(), location: "file".into(), msg: e.to_string() })?;
    merge_toml(&mut merged, given);
    merged.try_into().map_err(|e: toml::de::Error| match toml::from_str::<T>(over) {
        // the file read alone names the line at fault, when it is one
        Err(alone) if alone.span().is_some() => located(&alone),
        _ => Error::Format { path: p.into(), location: "file".into(), msg: e.message().to_string() },
    })
}

/// A TOML error in `text`, the contents of file `p`, naming the line of its span.
fn toml_error(p: &Path, text: &str, e: &toml::de::Error) -> Error {
    Error::Format {
        path: p.into(),
        location: e.span().map_or("file".into(), |s| format!("line {}", text[..s.start.min(text.len())].matches('\n').count() + 1)),
        msg: e.message().to_string(),
    }
}

/// Final figures of a run (`summary.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Summary {
    pub task: String,
    /// Mean return of the last 100 finished training episodes (NaN before the first).
    pub mean_return: f64,
    pub mean_episode_length: f64,
    pub iterations: usize,
    pub steps: u64,
    pub wall_seconds: f64,
    pub steps_per_s: f64,
    /// Wall seconds until `stop_at_return` was reached, if it was.
    pub seconds_to_target: Option<f64>,
    pub run_dir: Option<PathBuf>,
}

/// Owns the envs and the learner and runs the loop.
pub struct Runner<E: Env> {
    pub config: TrainConfig,
    pub env: VecEnv<E>,
    pub ppo: Ppo,
    /// Iterations completed.
    pub iteration: usize,
    /// Env steps taken in training.
    pub total_steps: u64,
    /// Health metrics of the last iteration.
    pub last_stats: Option<UpdateStats>,
    /// The motion prior, when `config.amp` is set and expert data was given.
    pub amp: Option<Amp>,
    /// Discriminator and style-reward averages of the last iteration (AMP runs).
    pub last_amp_stats: Option<AmpStats>,
    rewards: Vec<f32>,
    valid: Vec<bool>,
    run_dir: Option<PathBuf>,
    metrics: Option<std::io::BufWriter<std::fs::File>>,
    last_checkpoint: Option<PathBuf>,
    /// Iteration of the last numbered checkpoint, on every rank (only rank 0 writes it).
    saved_iteration: Option<usize>,
    /// Mean return over all ranks' recent episodes after the last iteration (NaN before).
    last_mean_return: f64,
    steps_this_call: u64,
    /// Whether the envs save their state (checkpoints then hold it and the envs are reset at
    /// iteration 0 only), see the module docs.
    saves_env_state: bool,
}

/// Errors unless the observation `terms` (of `obs_dim` values) end with the `obs_history`
/// block of exactly `history` past rows, which `[ppo.estimator]` reads.
fn check_history(terms: &[crate::envs::ObsTerm], obs_dim: usize, history: usize) -> Result<()> {
    let found = terms.last().filter(|t| t.name == "obs_history").map(|t| t.len * (history + 1) == obs_dim * history);
    match found {
        Some(true) => Ok(()),
        _ => Err(Error::Config {
            field: "ppo.estimator.history".into(),
            msg: format!(
                "the estimator reads {history} past observation rows, but the env's observation does not end with that many (set env.obs_history = {history})"
            ),
        }),
    }
}

impl<E: Env> Runner<E> {
    /// Builds the vector env (`config.runner.num_envs` envs made by `make_env`) and the learner.
    pub fn new(config: TrainConfig, make_env: impl FnMut(usize) -> E) -> Result<Self> {
        Self::new_distributed(config, Arc::new(Local), make_env)
    }

    /// One rank of data-parallel training over `comm` (see the module docs): this rank's
    /// `config.runner.num_envs` envs are made by `make_env(g)` with their global indices
    /// `g = rank·num_envs ..`. Every rank must pass the same config.
    pub fn new_distributed(config: TrainConfig, comm: Arc<dyn Comm>, make_env: impl FnMut(usize) -> E) -> Result<Self> {
        let rc = &config.runner;
        if rc.save_interval == 0 {
            return Err(Error::Config { field: "runner.save_interval".into(), msg: "must be ≥ 1".into() });
        }
        let shard = Shard::even(comm, rc.num_envs);
        let first = shard.first_env;
        let env = VecEnv::new_at((first..first + rc.num_envs).map(make_env).collect(), rc.seed, rc.threads, first)?;
        let action = ActionKind::from_space(env.action_space())?;
        let critic_dim = env.privileged_space().map(|s| s.dim());
        if let Some(e) = config.ppo.active_estimator() {
            check_history(&env.observation_terms(), env.obs_dim(), e.history)?;
        }
        let mut ppo = Ppo::new_sharded(config.ppo.clone(), env.obs_dim(), critic_dim, action, rc.num_envs, rc.seed, shard)?;
        if config.ppo.symmetry.is_some() {
            let mirror =
                env.mirror().map_err(|e| Error::Config { field: "ppo.symmetry".into(), msg: format!("the env has no mirror: {e}") })?;
            ppo.set_mirror(mirror)?;
        }
        let saves_env_state = env.saves_state()?;
        Ok(Runner {
            config,
            env,
            ppo,
            iteration: 0,
            total_steps: 0,
            last_stats: None,
            amp: None,
            last_amp_stats: None,
            rewards: Vec::new(),
            valid: Vec::new(),
            run_dir: None,
            metrics: None,
            last_checkpoint: None,
            saved_iteration: None,
            last_mean_return: f64::NAN,
            steps_this_call: 0,
            saves_env_state,
        })
    }

    /// Turns on the motion prior configured by `config.amp` with expert transitions
    /// `expert_pairs [M × 2·A]` (row = `s | s'`, one control period apart, in the env's AMP
    /// observation layout; `motion::MotionLibrary::sample_amp_pairs` makes them). Errors when
    /// `config.amp` is absent or the env has no AMP observation.
    pub fn with_amp_expert(mut self, expert_pairs: Vec<f32>) -> Result<Self> {
        let cfg = self
            .config
            .amp
            .clone()
            .ok_or_else(|| Error::Config { field: "amp".into(), msg: "expert data given but the config has no [amp] table".into() })?;
        let dt = self.env.control_dt().ok_or_else(|| Error::invalid("Runner::with_amp_expert", "the env has no control period"))?;
        let p = &self.config.ppo;
        let batch = self.env.num_envs() * p.num_steps_per_env / p.num_mini_batches.max(1);
        self.env.enable_amp()?;
        let threads = self.config.ppo.update_threads;
        let amp = Amp::new(cfg, self.env.amp_obs_dim(), dt, expert_pairs, batch, threads, self.config.runner.seed)?;
        self.amp = Some(amp.with_comm(self.ppo.shard().comm.clone()));
        Ok(self)
    }

    fn comm(&self) -> &dyn Comm {
        self.ppo.shard().comm.as_ref()
    }

    /// Whether this process writes the run directory (rank 0).
    pub fn is_root(&self) -> bool {
        self.comm().rank() == 0
    }

    /// Env steps per iteration over all ranks.
    fn steps_per_iteration(&self) -> u64 {
        (self.ppo.shard().total_envs * self.config.ppo.num_steps_per_env) as u64
    }

    /// Mean return, mean length and per-term means of the recent episodes of all ranks
    /// (each rank's window of `EpisodeLog`), and the env metrics averaged over ranks.
    fn episode_means(&self) -> Result<(f64, f64, Vec<f64>, Vec<f64>)> {
        let ep = self.env.episodes();
        let nan = f64::NAN;
        let nt = self.env.reward_terms().len();
        if !self.ppo.shard().is_distributed() {
            let terms = ep.mean_terms().unwrap_or_else(|| vec![nan; nt]);
            return Ok((ep.mean_return().unwrap_or(nan), ep.mean_length().unwrap_or(nan), terms, self.env.mean_metrics()));
        }
        let k = ep.len() as f64;
        let mut acc = vec![k, ep.mean_return().map_or(0.0, |m| m * k), ep.mean_length().map_or(0.0, |m| m * k)];
        acc.extend(ep.mean_terms().unwrap_or_else(|| vec![0.0; nt]).iter().map(|m| m * k));
        let metrics = self.env.mean_metrics();
        acc.extend(&metrics);
        self.comm().all_reduce_sum_f64(&mut acc)?;
        let n = acc[0];
        let mean = |v: f64| if n > 0.0 { v / n } else { nan };
        let ranks = self.comm().size() as f64;
        Ok((
            mean(acc[1]),
            mean(acc[2]),
            acc[3..3 + nt].iter().map(|&v| mean(v)).collect(),
            acc[3 + nt..].iter().map(|v| v / ranks).collect(),
        ))
    }

    /// Whether rank 0 says stop (every rank gets rank 0's answer).
    fn root_decides(&self, stop: bool) -> Result<bool> {
        if !self.ppo.shard().is_distributed() {
            return Ok(stop);
        }
        let mut v = [if self.is_root() && stop { 1.0 } else { 0.0 }];
        self.comm().all_reduce_sum_f64(&mut v)?;
        Ok(v[0] > 0.0)
    }

    /// The run directory, once [`Runner::learn`] has created it.
    pub fn run_dir(&self) -> Option<&Path> {
        self.run_dir.as_deref()
    }

    fn target_iterations(&self) -> usize {
        let rc = &self.config.runner;
        let per = self.steps_per_iteration();
        let from_steps = rc.max_steps.map(|s| s.div_ceil(per) as usize);
        match (rc.max_iterations, from_steps) {
            (Some(a), Some(b)) => a.min(b),
            (Some(a), None) | (None, Some(a)) => a,
            (None, None) => usize::MAX,
        }
    }

    fn open_run_dir(&mut self) -> Result<()> {
        let Some(root) = self.config.runner.out_dir.clone() else { return Ok(()) };
        if self.run_dir.is_some() || !self.is_root() {
            return Ok(());
        }
        let dir = create_run_dir(&root, &self.config.runner.task)?;
        let toml = toml::to_string_pretty(&self.config).map_err(|e| Error::invalid("Runner", format!("config to TOML: {e}")))?;
        let cpath = dir.join("config.toml");
        std::fs::write(&cpath, toml).map_err(|e| Error::io(&cpath, e))?;
        let mpath = dir.join("metrics.csv");
        let f = std::fs::File::create(&mpath).map_err(|e| Error::io(&mpath, e))?;
        let mut w = std::io::BufWriter::new(f);
        let mut header = METRIC_COLUMNS.join(",");
        for t in self.env.reward_terms() {
            header.push_str(&format!(",Episode/{t}"));
        }
        for m in self.env.metric_names() {
            header.push_str(&format!(",Env/{m}"));
        }
        if self.amp.is_some() {
            for c in AMP_METRIC_COLUMNS {
                header.push_str(&format!(",{c}"));
            }
        }
        writeln!(w, "{header}").map_err(|e| Error::io(&mpath, e))?;
        self.metrics = Some(w);
        self.run_dir = Some(dir);
        Ok(())
    }

    /// Trains until a budget of the config is reached (iterations, steps, minutes, target
    /// return), then writes the final checkpoint and `summary.json`.
    pub fn learn(&mut self) -> Result<Summary> {
        if self.config.amp.is_some() && self.amp.is_none() {
            return Err(Error::Config {
                field: "amp".into(),
                msg: "the config has an [amp] table but no expert data was given (Runner::with_amp_expert)".into(),
            });
        }
        self.open_run_dir()?;
        let start = Instant::now();
        let target = self.target_iterations();
        let rc = self.config.runner.clone();
        let bar = progress_bar(rc.progress && self.is_root(), target, self.iteration);
        let mut seconds_to_target = None;
        while self.iteration < target {
            if let Err(e) = self.iterate(start) {
                bar.abandon();
                return Err(self.annotate(e));
            }
            let ret = self.last_mean_return; // reduced over ranks once, in `iterate`
            let sps = self.total_steps_this_call(start);
            bar.set_position(self.iteration as u64);
            bar.set_message(format!("{sps:.0} steps/s, return {ret:.1}"));
            if self.iteration.is_multiple_of(rc.save_interval) {
                self.save_numbered()?;
            }
            if self.root_decides(rc.stop_at_return.is_some_and(|t| ret >= t))? {
                seconds_to_target = Some(start.elapsed().as_secs_f64());
                break;
            }
            if self.root_decides(rc.minutes.is_some_and(|m| start.elapsed().as_secs_f64() >= m * 60.0))? {
                break;
            }
        }
        bar.finish_and_clear();
        // the same decision on every rank: saving is collective
        if self.saved_iteration != Some(self.iteration) {
            self.save_numbered()?;
        }
        if let Some(w) = &mut self.metrics {
            w.flush().map_err(|e| Error::io("metrics.csv", e))?;
        }
        let wall = start.elapsed().as_secs_f64();
        let (mean_return, mean_episode_length, ..) = self.episode_means()?;
        let summary = Summary {
            task: rc.task.clone(),
            mean_return,
            mean_episode_length,
            iterations: self.iteration,
            steps: self.total_steps,
            wall_seconds: wall,
            steps_per_s: self.steps_this_call as f64 / wall.max(1e-9),
            seconds_to_target,
            run_dir: self.run_dir.clone(),
        };
        if let Some(dir) = &self.run_dir {
            let p = dir.join("summary.json");
            let s = serde_json::to_string_pretty(&summary).map_err(|e| Error::invalid("Runner", e.to_string()))?;
            std::fs::write(&p, s).map_err(|e| Error::io(&p, e))?;
            crate::viz::plot::plot_run(dir)?; // curves.png, episode_terms.png
        }
        self.steps_this_call = 0;
        Ok(summary)
    }

    fn total_steps_this_call(&self, start: Instant) -> f64 {
        self.steps_this_call as f64 / start.elapsed().as_secs_f64().max(1e-9)
    }

    fn annotate(&self, e: Error) -> Error {
        match e {
            Error::NonFinite { origin } => {
                let ck = self.last_checkpoint.as_ref().map_or("none".to_string(), |p| p.display().to_string());
                Error::NonFinite { origin: format!("{origin} (iteration {}; last good checkpoint: {ck})", self.iteration) }
            }
            e => e,
        }
    }

    /// Collects one rollout of `num_steps_per_env` steps into the learner's storage and
    /// computes returns and advantages (the first half of [`Runner::iterate`]). Resets the
    /// envs first at iteration 0, or at every checkpoint boundary for envs that cannot save
    /// their state (see the module docs).
    pub fn collect(&mut self) -> Result<()> {
        let boundary = self.iteration.is_multiple_of(self.config.runner.save_interval);
        if self.iteration == 0 || (boundary && !self.saves_env_state) {
            self.env.reset(derive_seed(self.config.runner.seed, self.iteration as u64 + 1));
            self.ppo.reset_states();
            if self.iteration == 0 && self.config.runner.init_at_random_ep_len {
                self.env.randomize_episode_lengths(derive_seed(self.config.runner.seed, 0xE9_1E));
            }
        }
        if boundary && let Some(a) = &mut self.amp {
            a.reset_at_boundary(self.iteration);
        }
        if let Some(p) = self.ppo.policy.first_non_finite_param() {
            return Err(Error::NonFinite { origin: format!("parameter `{p}`") });
        }
        let asym = self.env.privileged_space().is_some();
        for _ in 0..self.config.ppo.num_steps_per_env {
            if let Some(k) = self.env.obs().iter().position(|v| !v.is_finite()) {
                return Err(Error::NonFinite {
                    origin: format!("observation of env {}, element {}", k / self.env.obs_dim(), k % self.env.obs_dim()),
                });
            }
            let actions = self.ppo.act(self.env.obs(), self.env.privileged())?;
            self.env.step(actions)?;
            let fin = if asym { self.env.final_privileged().unwrap_or(&[]) } else { self.env.final_obs() };
            let rewards = match &mut self.amp {
                None => self.env.rewards(),
                Some(amp) => {
                    // task reward → mixed task/style reward; terminal transitions included
                    self.rewards.clear();
                    self.rewards.extend_from_slice(self.env.rewards());
                    self.valid.clear();
                    self.valid.extend(self.env.failed().iter().map(|f| !f));
                    let (s, s_next) = self.env.amp_transitions();
                    amp.rewards(s, s_next, &self.valid, &mut self.rewards)?;
                    amp.record(s, s_next, &self.valid);
                    &self.rewards
                }
            };
            self.ppo.process_env_step(rewards, self.env.terminated(), self.env.truncated(), fin)?;
        }
        let last = if asym { self.env.privileged().unwrap_or(&[]) } else { self.env.obs() };
        self.ppo.compute_returns(last)
    }

    /// One iteration: rollout, returns, update, metrics row. `start` is the time the
    /// current [`Runner::learn`] began (for the `wall_s` column).
    pub fn iterate(&mut self, start: Instant) -> Result<UpdateStats> {
        let t0 = Instant::now();
        self.collect()?;
        let t1 = Instant::now();
        self.ppo.freeze_actor = self.iteration < self.ppo.config.critic_warmup_iterations;
        let amp = &mut self.amp;
        let stats = self.ppo.update_with(&mut |lr| match amp {
            Some(a) => a.update_minibatch(lr),
            None => Ok(()),
        })?;
        let amp_stats = self.amp.as_mut().map(Amp::take_stats);
        if self.ppo.shard().is_distributed() {
            let h = comm::params_hash(&self.ppo.policy) ^ self.ppo.learning_rate.to_bits();
            comm::check_same(self.comm(), h, "policy parameters or learning rate")?;
            if let Some(a) = &self.amp {
                comm::check_same(self.comm(), comm::params_hash(a.discriminator()), "AMP discriminator parameters")?;
            }
        }
        let (mean_return, mean_length, terms, metrics) = self.episode_means()?;
        self.last_mean_return = mean_return;
        let t2 = Instant::now();
        let n = self.steps_per_iteration();
        self.iteration += 1;
        self.total_steps += n;
        self.steps_this_call += n;
        let (coll, learn) = ((t1 - t0).as_secs_f64(), (t2 - t1).as_secs_f64());
        if let Some(w) = &mut self.metrics {
            let mut row = [
                self.iteration as f64,
                self.total_steps as f64,
                start.elapsed().as_secs_f64(),
                coll,
                learn,
                n as f64 / (coll + learn),
                mean_return,
                mean_length,
                stats.value_loss,
                stats.surrogate_loss,
                stats.entropy,
                stats.kl,
                stats.approx_kl,
                stats.clip_fraction,
                stats.explained_variance,
                stats.mean_std,
                stats.learning_rate,
                stats.grad_norm,
                stats.symmetry_loss,
            ]
            .iter()
            .map(|v| format!("{v}"))
            .collect::<Vec<_>>()
            .join(",");
            for t in terms {
                row.push_str(&format!(",{t}"));
            }
            for m in metrics {
                row.push_str(&format!(",{m}"));
            }
            for v in amp_stats.iter().flat_map(|a| a.values()) {
                row.push_str(&format!(",{v}"));
            }
            writeln!(w, "{row}").map_err(|e| Error::io("metrics.csv", e))?;
            w.flush().map_err(|e| Error::io("metrics.csv", e))?; // so that a running job can be followed
        }
        self.last_stats = Some(stats.clone());
        self.last_amp_stats = amp_stats;
        Ok(stats)
    }

    /// The numbered checkpoint (collective: rank 0 gathers every rank's env states and writes).
    fn save_numbered(&mut self) -> Result<()> {
        self.saved_iteration = Some(self.iteration);
        if !self.ppo.shard().is_distributed() && self.run_dir.is_none() {
            return Ok(());
        }
        let ck = self.checkpoint_all()?;
        let Some(dir) = &self.run_dir else { return Ok(()) };
        let p = dir.join("checkpoints").join(format!("model_{}.safetensors", self.iteration));
        ck.save(&p)?;
        self.last_checkpoint = Some(p);
        Ok(())
    }

    /// [`Runner::checkpoint`] with the rollout states of all ranks (collective: every rank
    /// calls it).
    pub fn checkpoint_all(&self) -> Result<Checkpoint> {
        let mut ck = self.checkpoint_without_rollout();
        if let Some(mine) = self.rollout_state()? {
            for (r, b) in self.comm().all_gather_bytes(&mine)?.into_iter().enumerate() {
                ck.insert(format!("rollout_state.{r}"), AnyTensor::u8_vec(b));
            }
        }
        Ok(ck)
    }

    /// This rank's rollout state: the vector env's state and the recurrent policy states
    /// (`None` for envs that cannot save their state).
    fn rollout_state(&self) -> Result<Option<Vec<u8>>> {
        let Some(env) = self.env.save_state()? else { return Ok(None) };
        crate::envs::state::encode(&(env, &self.ppo.actor_state, &self.ppo.critic_state)).map(Some)
    }

    /// Everything needed to continue exactly (see the module docs), for a single-process
    /// runner; [`Runner::checkpoint_all`] is the collective form for data-parallel runs.
    pub fn checkpoint(&self) -> Result<Checkpoint> {
        if self.ppo.shard().is_distributed() {
            return Err(Error::invalid(
                "Runner::checkpoint",
                "a data-parallel runner checkpoints collectively: call checkpoint_all on every rank",
            ));
        }
        self.checkpoint_all()
    }

    fn checkpoint_without_rollout(&self) -> Checkpoint {
        let mut ck = Checkpoint::new();
        ck.insert_module("policy", &self.ppo.policy);
        self.ppo.optimizer.save_state(&mut ck, "optim");
        if let Some(n) = &self.ppo.policy.obs_normalizer {
            n.save_state(&mut ck, "obs_normalizer");
        }
        if let Some(n) = &self.ppo.policy.critic_normalizer {
            n.save_state(&mut ck, "critic_normalizer");
        }
        if let Some(a) = &self.amp {
            a.save(&mut ck);
        }
        let rng = &self.ppo.rng;
        ck.metadata = serde_json::json!({
            "iteration": self.iteration,
            "total_steps": self.total_steps,
            "learning_rate": self.ppo.learning_rate,
            "rng": { "seed": hex(&rng.get_seed()), "stream": rng.get_stream().to_string(), "word_pos": rng.get_word_pos().to_string() },
            "config": serde_json::to_value(&self.config).unwrap_or(serde_json::Value::Null),
            "world_size": self.comm().size(),
        });
        if self.ppo.policy.front.is_none() {
            // one name per actor input, for a warm start of another layout (init_weights)
            ck.metadata["actor_obs"] = serde_json::json!(crate::envs::feature_names(&self.env.observation_terms()));
        }
        ck
    }

    /// Writes [`Runner::checkpoint`] atomically to `path`.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        self.checkpoint()?.save(path)
    }

    /// Restores a checkpoint written by [`Runner::save`] (same architecture); training then
    /// continues at its iteration.
    pub fn load(&mut self, path: impl AsRef<Path>) -> Result<()> {
        let ck = Checkpoint::load(path)?;
        self.restore(&ck)
    }

    /// Warm start (rsl_rl's `load(path, load_optimizer=False)`): the policy's weights and
    /// normalizers from `ck` (same architecture: every tensor's name and shape must match,
    /// an error lists the mismatches); the optimizer, learning rate, iteration, step count,
    /// RNG and envs stay as they are, so training starts afresh from those weights. The
    /// policy's exploration std is the checkpoint's too. Returns `None` then.
    ///
    /// A plain MLP actor whose inputs are not this one's (another width, or other names in
    /// the checkpoint's `metadata.actor_obs`, which the checkpoints of a runner without actor
    /// images carry: a policy of another task, e.g. flat walking into a task that adds a goal
    /// and a height scan) is matched by input name
    /// ([`super::ActorCritic::init_actor_by_name`]): the actor and its std only, the critic
    /// stays as built; returns how the inputs matched. A distilled student's checkpoint
    /// (`metadata.student`, [`super::Distillation::checkpoint`]) becomes the actor only
    /// ([`super::Student::copy_into_actor`]): the critic and the std stay as built, the start
    /// of a fine-tune. Both want `ppo.critic_warmup_iterations` to pre-train that critic.
    pub fn init_weights(&mut self, ck: &Checkpoint) -> Result<Option<super::InputMatch>> {
        if ck.metadata.get("student").is_some() {
            super::Student::from_checkpoint(ck)?.copy_into_actor(&mut self.ppo.policy)?;
            return Ok(None);
        }
        let p = &mut self.ppo;
        let plain = p.policy.front.is_none() && p.policy.actor_rnn.is_none() && p.policy.estimator.is_none();
        let theirs = ck.get("policy.actor.layers.0.weight").map(|t| t.shape().to_vec()).filter(|s| s.len() == 2);
        let from: Option<Vec<String>> = ck.metadata.get("actor_obs").and_then(|v| serde_json::from_value(v.clone()).ok());
        let to = crate::envs::feature_names(&self.env.observation_terms());
        let other_width = theirs.as_ref().is_some_and(|s| s[1] != p.policy.obs_dim);
        if plain && (other_width || from.as_ref().is_some_and(|f| *f != to)) {
            let from = from.ok_or_else(|| Error::Format {
                path: ck.source().map_or_else(|| "<in-memory checkpoint>".into(), Path::to_path_buf),
                location: "metadata.actor_obs".into(),
                msg: format!(
                    "the checkpoint's actor reads {} inputs and this one {}: matching them by name needs the names of its \
                     inputs, which checkpoints written before 2026-12-21 lack (`export --weights-only` adds them for the \
                     tasks it knows)",
                    theirs.as_ref().map_or(0, |s| s[1]),
                    p.policy.obs_dim
                ),
            })?;
            return p.policy.init_actor_by_name(ck, &from, &to).map(Some);
        }
        ck.load_module("policy", &mut p.policy)?;
        if let Some(n) = &mut p.policy.obs_normalizer {
            n.load_state(ck, "obs_normalizer")?;
        }
        if let Some(n) = &mut p.policy.critic_normalizer {
            n.load_state(ck, "critic_normalizer")?;
        }
        Ok(None)
    }

    /// Like [`Runner::load`] from an in-memory checkpoint.
    pub fn restore(&mut self, ck: &Checkpoint) -> Result<()> {
        let world = ck.metadata.get("world_size").and_then(|v| v.as_u64()).unwrap_or(1) as usize;
        if world != self.comm().size() {
            return Err(Error::Format {
                path: ck.source().map_or_else(|| "<in-memory checkpoint>".into(), Path::to_path_buf),
                location: "metadata.world_size".into(),
                msg: format!("the checkpoint was written by {world} ranks; resume it with as many (this job has {})", self.comm().size()),
            });
        }
        let p = &mut self.ppo;
        ck.load_module("policy", &mut p.policy)?;
        p.optimizer.load_state(ck, "optim")?;
        if let Some(n) = &mut p.policy.obs_normalizer {
            n.load_state(ck, "obs_normalizer")?;
        }
        if let Some(n) = &mut p.policy.critic_normalizer {
            n.load_state(ck, "critic_normalizer")?;
        }
        let m = &ck.metadata;
        let field = |k: &str| Error::Format {
            path: ck.source().map_or_else(|| "<in-memory checkpoint>".into(), Path::to_path_buf),
            location: format!("metadata.{k}"),
            msg: "missing or malformed".into(),
        };
        let num =
            |v: &serde_json::Value, k: &str| v.get(k).and_then(|x| x.as_str()).and_then(|s| s.parse::<u128>().ok()).ok_or_else(|| field(k));
        self.iteration = m.get("iteration").and_then(|v| v.as_u64()).ok_or_else(|| field("iteration"))? as usize;
        self.total_steps = m.get("total_steps").and_then(|v| v.as_u64()).ok_or_else(|| field("total_steps"))?;
        p.learning_rate = m.get("learning_rate").and_then(|v| v.as_f64()).ok_or_else(|| field("learning_rate"))?;
        p.optimizer.set_lr_all(p.learning_rate)?;
        let r = m.get("rng").ok_or_else(|| field("rng"))?;
        let seed = r.get("seed").and_then(|s| s.as_str()).and_then(unhex).ok_or_else(|| field("rng.seed"))?;
        use rand::SeedableRng;
        let mut rng = ChaCha8Rng::from_seed(seed);
        rng.set_stream(num(r, "stream")? as u64);
        rng.set_word_pos(num(r, "word_pos")?);
        p.rng = rng;
        if let Some(a) = &mut self.amp {
            a.load(ck)?;
            a.reset_at_boundary(self.iteration);
        }
        self.ppo.storage.clear();
        let name = format!("rollout_state.{}", self.ppo.shard().rank());
        if self.saves_env_state && ck.contains(&name) {
            let located = |e: Error| Error::Format {
                path: ck.source().map_or_else(|| "<in-memory checkpoint>".into(), Path::to_path_buf),
                location: format!("tensor `{name}`"),
                msg: e.to_string(),
            };
            let (env, actor, critic): (Vec<u8>, Vec<f32>, Vec<f32>) =
                crate::envs::state::decode(ck.bytes(&name)?, "rollout").map_err(located)?;
            let p = &mut self.ppo;
            if actor.len() != p.actor_state.len() || critic.len() != p.critic_state.len() {
                return Err(located(Error::invalid("Runner::restore", "the recurrent states have another size than this policy's")));
            }
            self.env.load_state(&env).map_err(located)?;
            (p.actor_state, p.critic_state) = (actor, critic);
        } else {
            self.ppo.reset_states();
            self.env.reset(derive_seed(self.config.runner.seed, self.iteration as u64 + 1));
        }
        Ok(())
    }
}

/// The part of a training checkpoint that a policy needs: the `policy.*` weights, the
/// observation normalizers and the metadata (config, iteration, steps) without the
/// optimizer, the RNG position and the env states — what [`Runner::init_weights`],
/// [`super::ActorCritic::from_checkpoint`] (experts, deployment) read, about a third of the
/// weights-plus-Adam size and a small part of a checkpoint with the env states. Resuming
/// from it is an error that names the missing optimizer state. Errors when `ck` holds no
/// `policy.*` tensor (a distillation checkpoint keeps its student under other names).
pub fn weights_only(ck: &Checkpoint) -> Result<Checkpoint> {
    if ck.names_under("policy").next().is_none() {
        return Err(Error::Format {
            path: ck.source().map_or_else(|| "<in-memory checkpoint>".into(), Path::to_path_buf),
            location: "policy.*".into(),
            msg: "no policy weights (a PPO training checkpoint holds them)".into(),
        });
    }
    let mut out = Checkpoint::new();
    for part in ["policy", "obs_normalizer", "critic_normalizer"] {
        for name in ck.names_under(part) {
            if let Some(t) = ck.get(name) {
                out.insert(name, t.clone());
            }
        }
    }
    out.metadata = ck.metadata.clone();
    if let Some(m) = out.metadata.as_object_mut() {
        m.remove("rng");
    }
    Ok(out)
}

/// Columns of `metrics.csv` before the `Episode/<term>` ones.
pub const METRIC_COLUMNS: [&str; 19] = [
    "iteration",
    "steps",
    "wall_s",
    "collection_s",
    "learning_s",
    "steps_per_s",
    "mean_return",
    "mean_episode_length",
    "value_loss",
    "surrogate_loss",
    "entropy",
    "kl",
    "approx_kl",
    "clip_fraction",
    "explained_variance",
    "mean_std",
    "learning_rate",
    "grad_norm",
    "symmetry_loss",
];

/// Creates a new run directory `root/<task>/<timestamp>/` (with a `-k` suffix when that
/// exists: runs started in the same second, the ranks of a sweep, each get their own) and its
/// `checkpoints/` folder.
pub(crate) fn create_run_dir(root: &Path, task: &str) -> Result<PathBuf> {
    let stamp = timestamp();
    let parent = root.join(task);
    std::fs::create_dir_all(&parent).map_err(|e| Error::io(&parent, e))?;
    // `create_dir` fails on an existing folder
    let mut k = 0;
    let dir = loop {
        let d = if k == 0 { parent.join(&stamp) } else { parent.join(format!("{stamp}-{k}")) };
        match std::fs::create_dir(&d) {
            Ok(()) => break d,
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => k += 1,
            Err(e) => return Err(Error::io(&d, e)),
        }
    };
    std::fs::create_dir_all(dir.join("checkpoints")).map_err(|e| Error::io(&dir, e))?;
    Ok(dir)
}

pub(crate) fn progress_bar(show: bool, target: usize, at: usize) -> indicatif::ProgressBar {
    if !show {
        return indicatif::ProgressBar::hidden();
    }
    let len = if target == usize::MAX { 0 } else { target as u64 };
    let bar = indicatif::ProgressBar::new(len);
    let style = indicatif::ProgressStyle::with_template("{spinner} it {pos}/{len} [{bar:30}] {msg} ETA {eta}")
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar());
    bar.set_style(style.progress_chars("=> "));
    bar.set_position(at as u64);
    bar
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Option<[u8; 32]> {
    let mut out = [0u8; 32];
    if s.len() != 64 {
        return None;
    }
    for (i, o) in out.iter_mut().enumerate() {
        *o = u8::from_str_radix(s.get(2 * i..2 * i + 2)?, 16).ok()?;
    }
    Some(out)
}

/// `YYYY-MM-DD_HH-MM-SS` (UTC) from the system clock, for run directory names only.
pub fn timestamp() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // civil-from-days (Howard Hinnant)
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!("{y:04}-{m:02}-{d:02}_{:02}-{:02}-{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// Runs one episode in each of `envs` with the deterministic policy (Gaussian mean or
/// arg-max, recurrent state reset per episode), starting from `derive_seed(seed, i)`, and
/// returns the undiscounted returns in env order.
pub fn evaluate<E: Env>(policy: &super::ActorCritic, envs: Vec<E>, seed: u64) -> Result<Vec<f64>> {
    let n = envs.len();
    let mut v = VecEnv::new(envs, seed, 1)?;
    let (sa, _) = policy.state_dims();
    let mut state = vec![0.0f32; n * sa];
    let mut scratch = super::InferScratch::default();
    let mut actions = vec![0.0f32; n * v.act_dim()];
    let (mut returns, mut done) = (vec![0.0f64; n], vec![false; n]);
    let limit = v.max_episode_steps().unwrap_or(100_000);
    for _ in 0..limit {
        policy.act_deterministic(v.obs(), n, &mut state, &mut scratch, &mut actions)?;
        v.step(&actions)?;
        for i in 0..n {
            if !done[i] {
                returns[i] += v.rewards()[i] as f64;
                done[i] = v.has_final()[i];
            }
        }
        if sa > 0 {
            for (s, &d) in state.chunks_exact_mut(sa).zip(v.has_final()) {
                if d {
                    s.iter_mut().for_each(|x| *x = 0.0);
                }
            }
        }
        if done.iter().all(|&d| d) {
            break;
        }
    }
    Ok(returns)
}

impl TrainConfig {
    /// The config stored in a checkpoint's metadata by [`Runner::save`].
    pub fn from_checkpoint(ck: &Checkpoint) -> Result<Self> {
        let v = ck.metadata.get("config").cloned().unwrap_or(serde_json::Value::Null);
        serde_json::from_value(v).map_err(|e| Error::Format {
            path: ck.source().map_or_else(|| "<in-memory checkpoint>".into(), Path::to_path_buf),
            location: "metadata.config".into(),
            msg: e.to_string(),
        })
    }
}
