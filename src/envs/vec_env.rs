//! [`VecEnv`]: N environments of one type stepped together, on a thread pool the vector env
//! owns, into flat row-major buffers.
//!
//! Each step, for every env `i`:
//! 1. its action row is (optionally) clipped into the action box and passed to the env;
//! 2. the observation, reward, flags and reward terms are written into row `i` of the flat
//!    buffers;
//! 3. a *failed* step — `Step::failed`, or a non-finite observation, privileged observation,
//!    teacher observation, reward, term or AMP observation ([`Failure`] says which) — is turned into `terminated` with reward 0,
//!    terms 0 and a final observation of zeros, and counted in [`VecEnv::num_failed`];
//!    otherwise `truncated` is also set once the episode reaches the shared time limit,
//!    whether or not the env reported it;
//! 4. if the episode ended (`terminated || truncated`), the last observation is copied to
//!    [`VecEnv::final_obs`] (flag [`VecEnv::has_final`]), the episode's return, length and
//!    per-term sums go to the [`EpisodeLog`], and the env is reset with `reset(None)`, so
//!    [`VecEnv::obs`] holds the first observation of the next episode (non-finite entries of
//!    a reset observation are replaced by 0; `check_env` reports such envs).
//! 5. the teacher observation ([`Env::teacher_space`], when the envs have one) and the expert
//!    index ([`Env::expert_index`]) are read with the privileged observation: after the step,
//!    and again after an auto-reset, so [`VecEnv::teacher_obs`] and
//!    [`VecEnv::expert_indices`] always describe the rows of [`VecEnv::obs`];
//! 6. once [`VecEnv::enable_amp`] was called (envs with an AMP observation), the state before
//!    the step
//!    and the state it reached (read before any reset; non-finite entries make the step
//!    failed) are kept as [`VecEnv::amp_transitions`], so terminal transitions reach the
//!    motion prior intact.
//!
//! Every env owns its RNG and its rows; workers never share mutable state and the log is
//! filled in env order afterwards, so results are bit-identical for any thread count.

use std::borrow::Cow;

use rayon::ThreadPool;

use super::env::{Env, Space};
pub use super::episode_log::EpisodeLog;
use super::vec_step::{Ctx, NO_EXPERT, Part, Slot, reset_part, run_split, step_part};
use crate::error::{Error, Result};

/// Why a [`VecEnv`] ended an env's episode as failed (the first cause found, checked in
/// this order).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Failure {
    /// The env set [`Step::failed`](super::Step::failed).
    Flagged,
    /// The reward was not finite.
    Reward(f32),
    /// Observation entry `index` was not finite.
    Observation { index: usize, value: f32 },
    /// Privileged observation entry `index` was not finite.
    Privileged { index: usize, value: f32 },
    /// Teacher observation entry `index` was not finite.
    Teacher { index: usize, value: f32 },
    /// Reward term `index` was not finite.
    Term { index: usize, value: f32 },
    /// AMP observation entry `index` was not finite.
    Amp { index: usize, value: f32 },
}

impl std::fmt::Display for Failure {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Failure::Flagged => write!(f, "the env reported a failed step"),
            Failure::Reward(r) => write!(f, "reward = {r}"),
            Failure::Observation { index, value } => write!(f, "observation[{index}] = {value}"),
            Failure::Privileged { index, value } => write!(f, "privileged[{index}] = {value}"),
            Failure::Teacher { index, value } => write!(f, "teacher observation[{index}] = {value}"),
            Failure::Term { index, value } => write!(f, "reward term {index} = {value}"),
            Failure::Amp { index, value } => write!(f, "AMP observation element {index} = {value}"),
        }
    }
}

/// What [`VecEnv::save_state`] writes (borrowing the vector env) and `load_state` reads.
#[derive(serde::Serialize, serde::Deserialize)]
struct VecEnvState<'a> {
    envs: Vec<SlotState<'a>>,
    obs: Cow<'a, [f32]>,
    privileged: Cow<'a, [f32]>,
    amp_obs: Cow<'a, [f32]>,
    total_failed: u64,
    total_steps: u64,
    log: Cow<'a, EpisodeLog>,
}

/// One env's part of a [`VecEnvState`]: its own saved state and its running episode sums.
#[derive(serde::Serialize, serde::Deserialize)]
struct SlotState<'a> {
    env: Vec<u8>,
    ep_return: f64,
    ep_len: usize,
    ep_terms: Cow<'a, [f64]>,
}

/// N environments of type `E` stepped in parallel. See the module docs for what one step
/// does; buffers are row-major with one row per env.
pub struct VecEnv<E: Env> {
    slots: Vec<Slot<E>>,
    pool: Option<ThreadPool>,
    threads: usize,
    /// Global index of env 0 (seeding), see [`VecEnv::new_at`].
    first_env: usize,
    seed: u64,
    clip_actions: bool,
    obs_space: Space,
    act_space: Space,
    priv_space: Option<Space>,
    teacher_space: Option<Space>,
    term_names: Vec<&'static str>,
    limit: Option<usize>,
    obs: Vec<f32>,
    privileged: Vec<f32>,
    final_obs: Vec<f32>,
    final_privileged: Vec<f32>,
    /// `[N × teacher_dim]` when the envs have a teacher observation, else empty.
    teacher: Vec<f32>,
    /// `[N]` expert index per env, `NO_EXPERT` where the env gives none.
    experts: Vec<usize>,
    amp_dim: usize,
    /// Whether the AMP transitions are kept ([`VecEnv::enable_amp`]); off, the envs' AMP
    /// observations are never computed.
    amp_on: bool,
    control_dt: Option<f64>,
    amp_obs: Vec<f32>,
    amp_prev: Vec<f32>,
    amp_next: Vec<f32>,
    rewards: Vec<f32>,
    terms: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    failed: Vec<bool>,
    has_final: Vec<bool>,
    num_failed: usize,
    total_failed: u64,
    total_steps: u64,
    log: EpisodeLog,
}

impl<E: Env> VecEnv<E> {
    /// Builds the vector env and resets env `i` with `derive_seed(seed, i)`.
    ///
    /// `threads` is the size of the owned rayon pool; 1 steps on the calling thread with no
    /// pool, 0 means one thread per available core. Fails if `envs` is empty, if the envs
    /// disagree on spaces, reward terms or time limit, or if a space is malformed.
    pub fn new(envs: Vec<E>, seed: u64, threads: usize) -> Result<Self> {
        Self::new_at(envs, seed, threads, 0)
    }

    /// [`VecEnv::new`] for envs that are `first_env ..` of a larger set (one rank's share in
    /// data-parallel training): env `i` here is seeded as env `first_env + i`, with
    /// `derive_seed(seed, first_env + i)`, at every reset.
    pub fn new_at(envs: Vec<E>, seed: u64, threads: usize, first_env: usize) -> Result<Self> {
        let op = "VecEnv::new";
        let first = envs.first().ok_or_else(|| Error::invalid(op, "no envs given"))?;
        let obs_space = first.observation_space();
        let act_space = first.action_space();
        let priv_space = first.privileged_space();
        let teacher_space = first.teacher_space();
        let term_names = first.reward_terms().to_vec();
        let limit = first.max_episode_steps();
        let (amp_dim, control_dt) = (first.amp_obs_dim(), first.control_dt());
        for (name, sp) in [("observation", Some(&obs_space)), ("action", Some(&act_space))]
            .into_iter()
            .chain([("privileged", priv_space.as_ref()), ("teacher", teacher_space.as_ref())])
        {
            if let Some(p) = sp.map(Space::problems).and_then(|p| p.into_iter().next()) {
                return Err(Error::invalid(op, format!("{name} space: {p}")));
            }
        }
        for (i, e) in envs.iter().enumerate().skip(1) {
            if e.observation_space() != obs_space
                || e.action_space() != act_space
                || e.privileged_space() != priv_space
                || e.teacher_space() != teacher_space
                || e.reward_terms() != term_names.as_slice()
                || e.max_episode_steps() != limit
                || e.amp_obs_dim() != amp_dim
                || e.control_dt() != control_dt
            {
                return Err(Error::invalid(
                    op,
                    format!("env {i} differs from env 0 in spaces, reward terms, time limit, AMP observation or control period"),
                ));
            }
        }
        let threads = match threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            t => t,
        };
        let pool = if threads > 1 {
            let p = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(|i| format!("vec-env-{i}"))
                .build()
                .map_err(|e| Error::invalid(op, format!("cannot build thread pool: {e}")))?;
            Some(p)
        } else {
            None
        };

        let n = envs.len();
        let (od, ad, nt) = (obs_space.dim(), act_space.dim(), term_names.len());
        let pd = priv_space.as_ref().map_or(0, Space::dim);
        let td = teacher_space.as_ref().map_or(0, Space::dim);
        let slots = envs
            .into_iter()
            .map(|env| Slot {
                env,
                action: vec![0.0; ad],
                ep_return: 0.0,
                ep_len: 0,
                ep_terms: vec![0.0; nt],
                done_return: 0.0,
                done_len: 0,
                done_terms: vec![0.0; nt],
                failure: None,
            })
            .collect();
        let mut v = VecEnv {
            slots,
            pool,
            threads,
            first_env,
            seed,
            clip_actions: true,
            obs_space,
            act_space,
            priv_space,
            teacher_space,
            term_names,
            limit,
            obs: vec![0.0; n * od],
            privileged: vec![0.0; n * pd],
            final_obs: vec![0.0; n * od],
            final_privileged: vec![0.0; n * pd],
            teacher: vec![0.0; n * td],
            experts: vec![NO_EXPERT; n],
            amp_dim,
            amp_on: false,
            control_dt,
            amp_obs: Vec::new(),
            amp_prev: Vec::new(),
            amp_next: Vec::new(),
            rewards: vec![0.0; n],
            terms: vec![0.0; n * nt],
            terminated: vec![false; n],
            truncated: vec![false; n],
            failed: vec![false; n],
            has_final: vec![false; n],
            num_failed: 0,
            total_failed: 0,
            total_steps: 0,
            log: EpisodeLog::new(100, nt),
        };
        v.reset(seed);
        Ok(v)
    }

    /// Sets the episode-statistics window (default 100) and clears the log.
    pub fn with_stats_window(mut self, window: usize) -> Self {
        self.log = EpisodeLog::new(window, self.term_names.len());
        self
    }

    /// Whether Box actions are clamped into the action bounds before the env sees them
    /// (default on; pitfall P2). The caller's buffer is never modified.
    pub fn set_clip_actions(&mut self, on: bool) {
        self.clip_actions = on;
    }

    /// See [`VecEnv::set_clip_actions`].
    pub fn clip_actions(&self) -> bool {
        self.clip_actions
    }

    /// Splits all buffers into parts and runs `f` on them, in parallel when there is a pool.
    fn run<F>(&mut self, actions: &[f32], clip: bool, f: F)
    where
        F: Fn(Part<'_, E>, &Ctx<'_>) + Sync,
    {
        let n = self.slots.len();
        let ctx = Ctx {
            obs: self.obs_space.dim(),
            act: self.act_space.dim(),
            privileged: self.priv_space.as_ref().map(Space::dim),
            teacher: self.teacher_space.as_ref().map(Space::dim),
            terms: self.term_names.len(),
            amp: if self.amp_on { self.amp_dim } else { 0 },
            limit: self.limit,
            clip: (clip && matches!(self.act_space, Space::Box { .. })).then_some(&self.act_space),
            seed: self.seed,
        };
        let part = Part {
            offset: self.first_env,
            slots: &mut self.slots,
            actions,
            obs: &mut self.obs,
            privileged: &mut self.privileged,
            final_obs: &mut self.final_obs,
            final_privileged: &mut self.final_privileged,
            teacher: &mut self.teacher,
            experts: &mut self.experts,
            amp_obs: &mut self.amp_obs,
            amp_prev: &mut self.amp_prev,
            amp_next: &mut self.amp_next,
            rewards: &mut self.rewards,
            terms: &mut self.terms,
            terminated: &mut self.terminated,
            truncated: &mut self.truncated,
            failed: &mut self.failed,
            has_final: &mut self.has_final,
        };
        match &self.pool {
            None => f(part, &ctx),
            Some(pool) => {
                // Two parts per thread lets work stealing even out uneven step costs.
                let chunk = n.div_ceil(2 * self.threads).max(1);
                pool.install(|| run_split(part, chunk, &ctx, &f));
            }
        }
    }

    /// Re-seeds env `i` with `derive_seed(seed, i)` and starts new episodes everywhere.
    /// Unfinished episodes are dropped from the statistics; the log is kept.
    pub fn reset(&mut self, seed: u64) {
        self.seed = seed;
        self.run(&[], false, reset_part);
        self.num_failed = 0;
    }

    /// Moves every env's episode counter to a random step in `0..limit` (rsl_rl's
    /// `init_at_random_ep_len`), drawn from `derive_seed(seed, global env index)`, so that
    /// envs reset together do not all reach the time limit together. Only the shared time
    /// limit sees the offset (the first episodes are truncated early; their logged lengths
    /// include it); the envs themselves are unchanged. No-op without a time limit.
    pub fn randomize_episode_lengths(&mut self, seed: u64) {
        use rand::{Rng, SeedableRng};
        let Some(limit) = self.limit.filter(|&l| l > 0) else { return };
        for (i, s) in self.slots.iter_mut().enumerate() {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(super::derive_seed(seed, (self.first_env + i) as u64));
            s.ep_len = rng.random_range(0..limit);
        }
    }

    /// Steps every env with its row of `actions` (`[N × act_dim]`, row-major).
    ///
    /// Errors, before any env moves: wrong length ([`Error::Shape`]); a non-finite action
    /// ([`Error::NonFinite`], naming the env and element); for a `Discrete` action space a
    /// value that is not an index in `0..n` ([`Error::Invalid`]).
    pub fn step(&mut self, actions: &[f32]) -> Result<()> {
        let (n, ad) = (self.slots.len(), self.act_space.dim());
        if actions.len() != n * ad {
            return Err(Error::shape("VecEnv::step (actions)", &[actions.len()], &[n, ad]));
        }
        if let Some(k) = actions.iter().position(|a| !a.is_finite()) {
            return Err(Error::NonFinite { origin: format!("action of env {}, element {} ({})", k / ad, k % ad, actions[k]) });
        }
        if let Space::Discrete(m) = self.act_space
            && let Some(k) = actions.iter().position(|&a| !self.act_space.contains(&[a]))
        {
            return Err(Error::invalid("VecEnv::step", format!("action of env {k} is {}, not an index in 0..{m}", actions[k])));
        }
        self.run(actions, self.clip_actions, step_part);

        self.num_failed = 0;
        for (i, slot) in self.slots.iter().enumerate() {
            if self.has_final[i] {
                self.log.push(slot.done_return, slot.done_len, self.failed[i], &slot.done_terms);
            }
            self.num_failed += self.failed[i] as usize;
        }
        self.total_failed += self.num_failed as u64;
        self.total_steps += n as u64;
        Ok(())
    }

    /// Number of envs N.
    pub fn num_envs(&self) -> usize {
        self.slots.len()
    }
    /// Threads stepping the envs.
    pub fn threads(&self) -> usize {
        self.threads
    }
    /// The seed of the last reset.
    pub fn seed(&self) -> u64 {
        self.seed
    }
    /// Observation space of every env.
    pub fn observation_space(&self) -> &Space {
        &self.obs_space
    }
    /// Action space of every env.
    pub fn action_space(&self) -> &Space {
        &self.act_space
    }
    /// The envs' left–right mirror (that of env 0; every env of a vector is built alike).
    pub fn mirror(&self) -> crate::Result<crate::envs::Mirror> {
        self.slots[0].env.mirror()
    }
    /// The envs' observation layout (that of env 0).
    pub fn observation_terms(&self) -> Vec<crate::envs::ObsTerm> {
        self.slots[0].env.observation_terms()
    }
    /// Privileged observation space, if the envs have one.
    pub fn privileged_space(&self) -> Option<&Space> {
        self.priv_space.as_ref()
    }
    /// Length of one observation row.
    pub fn obs_dim(&self) -> usize {
        self.obs_space.dim()
    }
    /// Length of one action row (1 for `Discrete`).
    pub fn act_dim(&self) -> usize {
        self.act_space.dim()
    }
    /// Length of one privileged row (0 without privileged observations).
    pub fn priv_dim(&self) -> usize {
        self.priv_space.as_ref().map_or(0, Space::dim)
    }
    /// Names of the reward terms, the columns of [`VecEnv::terms`].
    pub fn reward_terms(&self) -> &[&'static str] {
        &self.term_names
    }
    /// Time limit shared by the envs.
    pub fn max_episode_steps(&self) -> Option<usize> {
        self.limit
    }

    /// Current observations `[N × obs_dim]`; for an env that just ended, the first
    /// observation of its new episode.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }
    /// Current privileged observations `[N × priv_dim]`, if the envs have them.
    pub fn privileged(&self) -> Option<&[f32]> {
        self.priv_space.as_ref().map(|_| self.privileged.as_slice())
    }
    /// Last observations of the episodes that ended in the last step `[N × obs_dim]`; row
    /// `i` is meaningful only where `has_final()[i]` (zeros for a failed env).
    pub fn final_obs(&self) -> &[f32] {
        &self.final_obs
    }
    /// Last privileged observations, like [`VecEnv::final_obs`].
    pub fn final_privileged(&self) -> Option<&[f32]> {
        self.priv_space.as_ref().map(|_| self.final_privileged.as_slice())
    }
    /// The envs' own teacher observation space ([`Env::teacher_space`]); `None`: the teachers
    /// read the policy observation.
    pub fn teacher_space(&self) -> Option<&Space> {
        self.teacher_space.as_ref()
    }
    /// Width of one row of [`VecEnv::teacher_obs`]: the teacher space's, else `obs_dim`.
    pub fn teacher_dim(&self) -> usize {
        self.teacher_space.as_ref().map_or(self.obs_space.dim(), Space::dim)
    }
    /// The teachers' observations of the current states `[N × teacher_dim]`, rows matching
    /// [`VecEnv::obs`] (after an auto-reset, of the new episode's first state; non-finite
    /// entries of a reset state replaced by 0, a non-finite entry after a step fails the env).
    /// Without a teacher space these are the policy observations themselves.
    pub fn teacher_obs(&self) -> &[f32] {
        if self.teacher_space.is_some() { &self.teacher } else { &self.obs }
    }
    /// `[N]`: [`Env::expert_index`] of every env's current state (read with
    /// [`VecEnv::teacher_obs`]). Errors, naming the env, when an env gives none.
    pub fn expert_indices(&self) -> Result<&[usize]> {
        match self.experts.iter().position(|&e| e == NO_EXPERT) {
            None => Ok(&self.experts),
            Some(i) => Err(Error::invalid("VecEnv::expert_indices", format!("env {i} names no expert (Env::expert_index is None)"))),
        }
    }
    /// Width of the envs' AMP observation (0: they have none).
    pub fn amp_obs_dim(&self) -> usize {
        self.amp_dim
    }
    /// Starts keeping the AMP observations and transitions (off by default, so that envs
    /// trained without a motion prior never compute them); reads the current states at once.
    /// Errors when the envs have no AMP observation.
    pub fn enable_amp(&mut self) -> Result<()> {
        if self.amp_dim == 0 {
            return Err(Error::invalid("VecEnv::enable_amp", "the envs have no AMP observation (Env::amp_obs_dim is 0)"));
        }
        if !self.amp_on {
            let (n, a) = (self.slots.len(), self.amp_dim);
            self.amp_on = true;
            self.amp_obs = vec![0.0; n * a];
            self.amp_prev = vec![0.0; n * a];
            self.amp_next = vec![0.0; n * a];
            for (s, row) in self.slots.iter().zip(self.amp_obs.chunks_exact_mut(a)) {
                s.env.amp_obs_into(row);
            }
        }
        Ok(())
    }
    /// Control period shared by the envs, s ([`Env::control_dt`]).
    pub fn control_dt(&self) -> Option<f64> {
        self.control_dt
    }
    /// Current AMP observations `[N × amp_dim]` (after a reset: of the new episode's first
    /// state); empty until [`VecEnv::enable_amp`].
    pub fn amp_obs(&self) -> &[f32] {
        &self.amp_obs
    }
    /// The AMP transitions of the last step: `(s, s')`, each `[N × amp_dim]`. `s` is the state
    /// the step started from; `s'` the state it reached, read **before** an auto-reset (the
    /// terminal state of an episode that ended; zeros for a failed env). Empty until
    /// [`VecEnv::enable_amp`].
    pub fn amp_transitions(&self) -> (&[f32], &[f32]) {
        (&self.amp_prev, &self.amp_next)
    }
    /// `[N]`: the env's episode ended in the last step and was reset (`terminated ||
    /// truncated`).
    pub fn has_final(&self) -> &[bool] {
        &self.has_final
    }
    /// Rewards of the last step `[N]` (0 for a failed env).
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }
    /// Weighted reward terms of the last step `[N × n_terms]`; each row sums to the reward.
    pub fn terms(&self) -> &[f32] {
        &self.terms
    }
    /// `[N]` MDP terminals of the last step (no bootstrap), including failed envs.
    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }
    /// `[N]` time-limit ends of the last step; bootstrap from `final_obs` where
    /// `truncated && !terminated`.
    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }
    /// `[N]` envs whose last step failed (see the module docs).
    pub fn failed(&self) -> &[bool] {
        &self.failed
    }
    /// Why env `i` failed in the last step; `None` if it did not (or `i` is out of range).
    pub fn failure(&self, i: usize) -> Option<Failure> {
        self.slots.get(i).and_then(|s| s.failure)
    }
    /// Number of envs that failed in the last step.
    pub fn num_failed(&self) -> usize {
        self.num_failed
    }
    /// Failed steps since construction.
    pub fn total_failed(&self) -> u64 {
        self.total_failed
    }
    /// Env steps taken since construction (N per call of `step`).
    pub fn total_steps(&self) -> u64 {
        self.total_steps
    }
    /// Statistics of recently finished episodes.
    pub fn episodes(&self) -> &EpisodeLog {
        &self.log
    }
    /// Steps taken so far in env `i`'s current episode.
    pub fn episode_len(&self, i: usize) -> Option<usize> {
        self.slots.get(i).map(|s| s.ep_len)
    }
    /// Env `i`.
    pub fn metric_names(&self) -> &[&'static str] {
        self.slots.first().map_or(&[], |s| s.env.metric_names())
    }

    /// Means over envs of [`Env::metric_names`] (in that order).
    pub fn mean_metrics(&self) -> Vec<f64> {
        let n = self.metric_names().len();
        let mut sum = vec![0.0f64; n];
        let mut buf = vec![0.0f32; n];
        for s in &self.slots {
            s.env.metrics_into(&mut buf);
            sum.iter_mut().zip(&buf).for_each(|(a, &b)| *a += b as f64);
        }
        sum.iter().map(|v| v / self.slots.len().max(1) as f64).collect()
    }

    /// The whole vector env's state for exact resume: every env's [`Env::save_state`], the
    /// current observation rows (actor, privileged, AMP), the running episode sums and the
    /// [`EpisodeLog`]. `Ok(None)` when the envs cannot save their state. A vector env built
    /// with the same envs, seed and env count and given [`VecEnv::load_state`] steps on bit
    /// for bit like this one (any thread count).
    pub fn save_state(&self) -> Result<Option<Vec<u8>>> {
        let mut envs = Vec::with_capacity(self.slots.len());
        for s in &self.slots {
            match s.env.save_state()? {
                Some(b) => envs.push(SlotState { env: b, ep_return: s.ep_return, ep_len: s.ep_len, ep_terms: Cow::Borrowed(&s.ep_terms) }),
                None => return Ok(None),
            }
        }
        let st = VecEnvState {
            envs,
            obs: Cow::Borrowed(&self.obs),
            privileged: Cow::Borrowed(&self.privileged),
            amp_obs: Cow::Borrowed(&self.amp_obs),
            total_failed: self.total_failed,
            total_steps: self.total_steps,
            log: Cow::Borrowed(&self.log),
        };
        super::state::encode(&st).map(Some)
    }

    /// Whether the envs save their state (asks env 0: all envs are of one type).
    pub fn saves_state(&self) -> Result<bool> {
        Ok(self.slots[0].env.save_state()?.is_some())
    }

    /// Restores [`VecEnv::save_state`]. A state of another env count or observation layout is
    /// an error, and so is one an env rejects (the envs before it are then restored, the rest
    /// not: rebuild the vector env after an error).
    pub fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let st: VecEnvState = super::state::decode(bytes, "VecEnv")?;
        let bad = |what: String| Err(Error::invalid("VecEnv::load_state", what));
        if st.envs.len() != self.slots.len() {
            return bad(format!("the state holds {} envs, this vector env {}", st.envs.len(), self.slots.len()));
        }
        if st.obs.len() != self.obs.len()
            || st.privileged.len() != self.privileged.len()
            || st.envs.iter().any(|e| e.ep_terms.len() != self.term_names.len())
        {
            return bad("the state's observation, privileged observation or reward-term widths differ from this vector env's".into());
        }
        if !(st.amp_obs.is_empty() || st.amp_obs.len() == self.slots.len() * self.amp_dim) || !st.log.fits(self.term_names.len()) {
            return bad("the state's AMP observation width or episode log does not fit this vector env".into());
        }
        for (s, e) in self.slots.iter_mut().zip(st.envs) {
            s.env.load_state(&e.env)?;
            (s.ep_return, s.ep_len, s.ep_terms) = (e.ep_return, e.ep_len, e.ep_terms.into_owned());
        }
        self.obs = st.obs.into_owned();
        self.privileged = st.privileged.into_owned();
        // the teacher rows and expert indices are functions of the restored env states (read
        // after every step and reset), so they are recomputed rather than stored
        let td = self.teacher_space.as_ref().map_or(0, Space::dim);
        for (i, s) in self.slots.iter().enumerate() {
            self.experts[i] = s.env.expert_index().unwrap_or(NO_EXPERT);
            if td > 0 {
                let row = &mut self.teacher[i * td..(i + 1) * td];
                s.env.teacher_obs_into(row);
                row.iter_mut().filter(|v| !v.is_finite()).for_each(|v| *v = 0.0);
            }
        }
        if self.amp_on {
            if st.amp_obs.is_empty() {
                let a = self.amp_dim;
                for (s, row) in self.slots.iter().zip(self.amp_obs.chunks_exact_mut(a)) {
                    s.env.amp_obs_into(row);
                }
            } else {
                self.amp_obs = st.amp_obs.into_owned();
            }
        }
        (self.total_failed, self.total_steps, self.log) = (st.total_failed, st.total_steps, st.log.into_owned());
        Ok(())
    }

    pub fn env(&self, i: usize) -> Option<&E> {
        self.slots.get(i).map(|s| &s.env)
    }
    /// Env `i`, mutably (curriculum updates and the like take effect at its next reset or
    /// step).
    pub fn env_mut(&mut self, i: usize) -> Option<&mut E> {
        self.slots.get_mut(i).map(|s| &mut s.env)
    }
}

#[cfg(test)]
#[path = "vec_env_tests.rs"]
mod tests;
