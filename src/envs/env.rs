//! The [`Env`] trait, the [`Space`] that describes observations and actions, and the types a
//! step hands back.
//!
//! The trait has two layers. Implementors write the *buffer* methods
//! ([`Env::reset_into`], [`Env::step_into`], [`Env::privileged_obs_into`]), which write into
//! slices the caller owns, so a vector env steps thousands of envs without touching the heap.
//! Users who want gymnasium-style values call the *allocating* methods ([`Env::reset`],
//! [`Env::step`], [`Env::privileged_obs`]), which are provided on top of the buffer methods.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// A named slice of an observation vector: entries `start .. start + len` hold
/// `(raw − offset) · scale` componentwise (`scale` and `offset` have `len` values), `raw` in
/// the units and frame that `note` states. The list an env returns from
/// [`Env::observation_terms`] covers the vector in order, without gaps; it is what a program
/// outside this library (a robot, another simulator) needs to rebuild the observation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObsTerm {
    pub name: String,
    pub start: usize,
    pub len: usize,
    pub scale: Vec<f32>,
    pub offset: Vec<f32>,
    /// What `raw` is: quantity, frame, unit.
    #[serde(default)]
    pub note: String,
    /// One label per value (`x`, a joint name, …), or empty: the values are then labelled by
    /// their index in the term.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub labels: Vec<String>,
}

impl ObsTerm {
    /// A term of `len` values with one scale for all, no offset and no labels.
    pub fn new(name: &str, start: usize, len: usize, scale: f32, note: &str) -> Self {
        ObsTerm { name: name.into(), start, len, scale: vec![scale; len], offset: vec![0.0; len], note: note.into(), labels: Vec::new() }
    }

    /// The term with one label per value (`labels` must have `len` entries).
    pub fn labelled<S: ToString>(self, labels: impl IntoIterator<Item = S>) -> Self {
        let labels: Vec<String> = labels.into_iter().map(|l| l.to_string()).collect();
        debug_assert_eq!(labels.len(), self.len, "term `{}`", self.name);
        ObsTerm { labels, ..self }
    }

    /// The name of value `k` of the term: `name.label`, or `name.k` without labels.
    pub fn feature_name(&self, k: usize) -> String {
        match self.labels.get(k) {
            Some(l) => format!("{}.{l}", self.name),
            None => format!("{}.{k}", self.name),
        }
    }
}

/// One name per observation value, in order, from an env's [`Env::observation_terms`]:
/// `term.label` (e.g. `joint_pos_rel.left_knee`, `base_ang_vel.z`) or `term.k`. Names are
/// unique when the terms' names are.
pub fn feature_names(terms: &[ObsTerm]) -> Vec<String> {
    terms.iter().flat_map(|t| (0..t.len).map(move |k| t.feature_name(k))).collect()
}

/// A signed permutation of a vector: `out[i] = sign[i] · x[src[i]]`. The left–right mirror of
/// an observation or an action is one (velocities and angles about the sagittal plane change
/// sign, left and right entries swap).
#[derive(Debug, Clone, PartialEq)]
pub struct SignedPerm {
    pub src: Vec<usize>,
    pub sign: Vec<f32>,
}

impl SignedPerm {
    /// The identity on `dim` values.
    pub fn identity(dim: usize) -> Self {
        SignedPerm { src: (0..dim).collect(), sign: vec![1.0; dim] }
    }

    pub fn dim(&self) -> usize {
        self.src.len()
    }

    /// Sets `out[at + i] = sign · x[at + src]` for a sub-block starting at `at` (positions
    /// relative to the block).
    pub fn set(&mut self, at: usize, block: &[(usize, f32)]) {
        for (i, &(src, sign)) in block.iter().enumerate() {
            self.src[at + i] = at + src;
            self.sign[at + i] = sign;
        }
    }

    /// Errors unless it maps `dim` values to `dim` values and applying it twice is the
    /// identity (a mirror is its own inverse); `what` names it.
    pub fn check(&self, dim: usize, what: &str) -> crate::Result<()> {
        let bad = |msg: String| Err(crate::Error::invalid("mirror", format!("{what}: {msg}")));
        if self.src.len() != dim || self.sign.len() != dim {
            return bad(format!("has {} entries and {} signs for a vector of {dim}", self.src.len(), self.sign.len()));
        }
        for i in 0..dim {
            let j = self.src[i];
            if j >= dim || self.src[j] != i || self.sign[i] * self.sign[j] != 1.0 {
                return bad(format!("entry {i} (from {j}) is not its own inverse"));
            }
        }
        Ok(())
    }

    /// Applies the permutation to every row of `x` (`[rows × dim]`), appending to `out`.
    pub fn extend_rows(&self, x: &[f32], out: &mut Vec<f32>) {
        let d = self.dim();
        out.reserve(x.len());
        for row in x.chunks_exact(d) {
            out.extend(self.src.iter().zip(&self.sign).map(|(&j, &s)| s * row[j]));
        }
    }
}

/// The left–right mirror of an env (reflection in the robot's sagittal plane): how it maps
/// the policy observation, the privileged observation (when the env has one) and the action.
/// A learner uses it for symmetry augmentation (`algos::SymmetryConfig`): when the env's
/// dynamics and rewards are mirror-symmetric, the mirrored transition is as likely and as
/// rewarded as the one collected.
#[derive(Debug, Clone, PartialEq)]
pub struct Mirror {
    pub obs: SignedPerm,
    pub privileged: Option<SignedPerm>,
    pub action: SignedPerm,
}

/// The set of valid observations or actions of an env.
///
/// Both kinds are carried as a flat `&[f32]`:
/// - `Box { low, high }`: a vector of `low.len()` reals, element `i` in `[low[i], high[i]]`.
///   Bounds may be infinite.
/// - `Discrete(n)`: one value holding an index in `0..n`, stored as an `f32` with no
///   fractional part (so `dim() == 1`; a policy head needs `n` logits, see [`Space::n`]).
#[derive(Debug, Clone, PartialEq)]
pub enum Space {
    /// A box of reals with per-element bounds; `low` and `high` have the same length.
    Box { low: Vec<f32>, high: Vec<f32> },
    /// An index in `0..n`, carried as one `f32`.
    Discrete(usize),
}

impl Space {
    /// A box whose elements all share the bounds `[low, high]`.
    pub fn uniform(dim: usize, low: f32, high: f32) -> Space {
        Space::Box { low: vec![low; dim], high: vec![high; dim] }
    }

    /// Length of the flat vector that holds one element of the space (1 for `Discrete`).
    pub fn dim(&self) -> usize {
        match self {
            Space::Box { low, .. } => low.len(),
            Space::Discrete(_) => 1,
        }
    }

    /// Shape of one element: `[dim]` for a box, `[]` for a discrete index (as in gymnasium).
    pub fn shape(&self) -> Vec<usize> {
        match self {
            Space::Box { low, .. } => vec![low.len()],
            Space::Discrete(_) => Vec::new(),
        }
    }

    /// Number of choices of a discrete space; `None` for a box.
    pub fn n(&self) -> Option<usize> {
        match self {
            Space::Discrete(n) => Some(*n),
            Space::Box { .. } => None,
        }
    }

    /// Whether `x` is an element: right length, every value inside its bounds (NaN never is),
    /// and for `Discrete` a whole number in `0..n`.
    pub fn contains(&self, x: &[f32]) -> bool {
        match self {
            Space::Box { low, high } => x.len() == low.len() && x.iter().zip(low.iter().zip(high)).all(|(&v, (&l, &h))| v >= l && v <= h),
            Space::Discrete(n) => x.len() == 1 && x[0] >= 0.0 && x[0].fract() == 0.0 && (x[0] as f64) < *n as f64,
        }
    }

    /// Reasons why the space itself is malformed (empty if it is fine): mismatched bound
    /// lengths, NaN bounds, `low > high`, `Discrete(0)`.
    pub fn problems(&self) -> Vec<String> {
        let mut out = Vec::new();
        match self {
            Space::Box { low, high } => {
                if low.len() != high.len() {
                    out.push(format!("low has {} entries but high has {}", low.len(), high.len()));
                }
                for (i, (&l, &h)) in low.iter().zip(high).enumerate() {
                    if l.is_nan() || h.is_nan() {
                        out.push(format!("bound {i} is NaN"));
                    } else if l > h {
                        out.push(format!("bound {i}: low {l} > high {h}"));
                    }
                }
            }
            Space::Discrete(0) => out.push("Discrete(0) has no elements".into()),
            Space::Discrete(_) => {}
        }
        out
    }

    /// Draws a random element. A box element is uniform where both bounds are finite; where a
    /// bound is infinite it is uniform within 1 of the finite bound (or of 0 when both are
    /// infinite), clamped into the box.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<f32> {
        match self {
            Space::Box { low, high } => low
                .iter()
                .zip(high)
                .map(|(&l, &h)| {
                    if l.is_finite() && h.is_finite() {
                        l + (h - l) * rng.random::<f32>()
                    } else {
                        let centre = if l.is_finite() {
                            l
                        } else if h.is_finite() {
                            h
                        } else {
                            0.0
                        };
                        (centre + rng.random_range(-1.0f32..=1.0)).clamp(l, h)
                    }
                })
                .collect(),
            Space::Discrete(n) => vec![rng.random_range(0..(*n).max(1)) as f32],
        }
    }

    /// Clamps `x` in place into the box; a no-op for `Discrete` and for infinite bounds.
    /// NaN stays NaN.
    pub fn clip(&self, x: &mut [f32]) {
        if let Space::Box { low, high } = self {
            for (v, (&l, &h)) in x.iter_mut().zip(low.iter().zip(high)) {
                *v = v.max(l).min(h);
            }
        }
    }
}

/// What one [`Env::step_into`] call reports besides the observation and reward terms.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Step {
    /// Total reward of the transition; equals the sum of the reward terms when the env
    /// declares any.
    pub reward: f32,
    /// The MDP reached a terminal state: the value of the next state is zero (no bootstrap).
    pub terminated: bool,
    /// The episode was cut by the time limit, and only by it: bootstrap from the final
    /// observation. Can be set together with `terminated`; then `terminated` wins.
    pub truncated: bool,
    /// The simulation blew up (non-finite state, solver failure). A [`VecEnv`] ends such an
    /// episode as terminated, zeroes its reward and resets the env.
    ///
    /// [`VecEnv`]: super::VecEnv
    pub failed: bool,
}

/// Extra per-step information of the allocating [`Env::step`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Info {
    /// Weighted reward terms, in the order of [`Env::reward_terms`]; they sum to the reward.
    pub terms: Vec<f32>,
    /// The critic's privileged observation after the step, when the env has one.
    pub privileged: Option<Vec<f32>>,
    /// Copy of [`Step::failed`].
    pub failed: bool,
}

/// Gymnasium-style result of the allocating [`Env::step`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StepResult {
    /// Observation after the step, `[obs_dim]`.
    pub obs: Vec<f32>,
    /// See [`Step::reward`].
    pub reward: f32,
    /// See [`Step::terminated`].
    pub terminated: bool,
    /// See [`Step::truncated`].
    pub truncated: bool,
    /// Reward terms, privileged observation and failure flag.
    pub info: Info,
}

/// One environment with gymnasium semantics.
///
/// Contract (verified by [`check_env`](super::check_env)):
/// - `reset_into(Some(seed), ..)` re-seeds the env's own ChaCha RNG; `reset_into(None, ..)`
///   keeps drawing from the current stream. A freshly constructed env behaves as if seeded
///   with a fixed default seed, so nothing depends on the OS or the clock.
/// - Every observation written has `observation_space().dim()` finite entries inside the
///   space. The buffer methods must write every entry of the slices they are given.
/// - `truncated` is set exactly when the episode reaches `max_episode_steps()` steps (counted
///   since the last reset) and never for any other reason; `terminated` marks true MDP
///   terminals.
/// - When `reward_terms()` is non-empty, the `terms` written by `step_into` are the weighted
///   terms in that order and sum to `reward` (relative tolerance 1e-5).
/// - No method panics on a valid action. Stepping after the end of an episode without a reset
///   is allowed and must stay finite, but its results are unspecified.
///
/// The trait is object safe: `&mut dyn Env` and `Box<dyn Env>` both work.
pub trait Env: Send {
    /// Space of the policy observation.
    fn observation_space(&self) -> Space;

    /// Space of the action passed to [`Env::step_into`].
    fn action_space(&self) -> Space;

    /// Space of the critic-only (privileged) observation, if the env has one.
    fn privileged_space(&self) -> Option<Space> {
        None
    }

    /// Names of the weighted reward terms, fixed for the env's lifetime. Empty means the env
    /// logs no breakdown and the reward is its own single term.
    fn reward_terms(&self) -> &[&'static str] {
        &[]
    }

    /// Time limit in steps; the step that reaches it reports `truncated`. `None`: no limit.
    fn max_episode_steps(&self) -> Option<usize>;

    /// Starts a new episode and writes its first observation into `obs` (`[obs_dim]`).
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]);

    /// Advances one step under `action` (`[act_dim]`, inside the action space), writes the
    /// next observation into `obs` (`[obs_dim]`) and the weighted reward terms into `terms`
    /// (`[reward_terms().len()]`).
    fn step_into(&mut self, action: &[f32], obs: &mut [f32], terms: &mut [f32]) -> Step;

    /// Writes the privileged observation of the current state into `out` (`[priv_dim]`).
    /// Called only when [`Env::privileged_space`] is `Some`; the default writes nothing, which
    /// is right for envs without one.
    fn privileged_obs_into(&self, _out: &mut [f32]) {}

    /// Space of the observation the expert (teacher) policies of a distillation read, when it
    /// differs from the policy observation (for example proprioception and an elevation map,
    /// while the student's observation holds depth images). `None`, the default: the teachers
    /// read the policy observation. See [`crate::algos::distill`].
    fn teacher_space(&self) -> Option<Space> {
        None
    }

    /// Writes the teacher observation of the current state into `out` (`[teacher_dim]`), with
    /// the timing of [`Env::privileged_obs_into`] (after a step, and after a reset). Called only
    /// when [`Env::teacher_space`] is `Some`.
    fn teacher_obs_into(&self, _out: &mut [f32]) {}

    /// Which expert labels the current state (for example the skill of the terrain tile the
    /// robot stands on), read with the timing of [`Env::teacher_obs_into`]. `None`, the
    /// default: the env names no expert (a single-expert distillation then uses expert 0).
    fn expert_index(&self) -> Option<usize> {
        None
    }

    /// Names of env-level scalars worth logging (e.g. a terrain curriculum level), fixed for
    /// the env's lifetime. [`crate::envs::VecEnv::mean_metrics`] averages them over envs.
    fn metric_names(&self) -> &[&'static str] {
        &[]
    }

    /// Writes the current values of [`Env::metric_names`] into `out`.
    fn metrics_into(&self, _out: &mut [f32]) {}

    /// Width of the motion-prior observation written by [`Env::amp_obs_into`]; 0 (the
    /// default) means the env has none and cannot be trained with AMP.
    fn amp_obs_dim(&self) -> usize {
        0
    }

    /// Writes the motion-prior (AMP) observation of the current state into `out`
    /// (`[amp_obs_dim]`): the state an adversarial motion prior compares with expert motion
    /// (legged envs: the layout of `motion::Frame::amp_obs_into`). Called only when
    /// [`Env::amp_obs_dim`] is non-zero.
    fn amp_obs_into(&self, _out: &mut [f32]) {}

    /// The observation's layout as named terms (see [`ObsTerm`]), covering
    /// `0..observation_space().dim()` in order. The default is one term `obs`, scale 1.
    fn observation_terms(&self) -> Vec<ObsTerm> {
        vec![ObsTerm::new("obs", 0, self.observation_space().dim(), 1.0, "the env's observation vector")]
    }

    /// The env's left–right mirror (see [`Mirror`]), for symmetry augmentation. The default is
    /// an error: an env has none unless it says so.
    fn mirror(&self) -> crate::Result<Mirror> {
        Err(crate::Error::Unsupported("this env defines no left–right mirror".into()))
    }

    /// Time between two actions (the control period), s; `None` for envs without physical
    /// time. Expert transitions for AMP are sampled at this spacing.
    fn control_dt(&self) -> Option<f64> {
        None
    }

    /// The env's whole dynamic state — everything `step_into` and `reset_into(None)` read that
    /// changed since construction (simulation, RNG, episode counters and timers, curriculum
    /// level) — so that an env built from the same config and given [`Env::load_state`] of
    /// these bytes steps on bit for bit like this one. Encode with [`crate::envs::state`].
    /// `Ok(None)`, the default, means the env cannot save its state; a learner then resets
    /// it at checkpoint boundaries instead (see [`crate::algos::Runner`]).
    fn save_state(&self) -> crate::Result<Option<Vec<u8>>> {
        Ok(None)
    }

    /// Restores what [`Env::save_state`] returned. Malformed bytes, or a state of another
    /// config, are an error.
    fn load_state(&mut self, _state: &[u8]) -> crate::Result<()> {
        Err(crate::Error::Unsupported("this env cannot restore a saved state".into()))
    }

    /// Allocating form of [`Env::reset_into`].
    fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
        let mut obs = vec![0.0; self.observation_space().dim()];
        self.reset_into(seed, &mut obs);
        obs
    }

    /// Allocating form of [`Env::step_into`], with the privileged observation in the info.
    fn step(&mut self, action: &[f32]) -> StepResult {
        let mut obs = vec![0.0; self.observation_space().dim()];
        let mut terms = vec![0.0; self.reward_terms().len()];
        let s = self.step_into(action, &mut obs, &mut terms);
        StepResult {
            obs,
            reward: s.reward,
            terminated: s.terminated,
            truncated: s.truncated,
            info: Info { terms, privileged: self.privileged_obs(), failed: s.failed },
        }
    }

    /// Allocating form of [`Env::privileged_obs_into`]; `None` when the env has no privileged
    /// observation.
    fn privileged_obs(&self) -> Option<Vec<f32>> {
        let space = self.privileged_space()?;
        let mut out = vec![0.0; space.dim()];
        self.privileged_obs_into(&mut out);
        Some(out)
    }
}

impl<E: Env + ?Sized> Env for Box<E> {
    fn observation_space(&self) -> Space {
        (**self).observation_space()
    }
    fn observation_terms(&self) -> Vec<ObsTerm> {
        (**self).observation_terms()
    }
    fn action_space(&self) -> Space {
        (**self).action_space()
    }
    fn privileged_space(&self) -> Option<Space> {
        (**self).privileged_space()
    }
    fn mirror(&self) -> crate::Result<Mirror> {
        (**self).mirror()
    }
    fn reward_terms(&self) -> &[&'static str] {
        (**self).reward_terms()
    }
    fn max_episode_steps(&self) -> Option<usize> {
        (**self).max_episode_steps()
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        (**self).reset_into(seed, obs)
    }
    fn step_into(&mut self, action: &[f32], obs: &mut [f32], terms: &mut [f32]) -> Step {
        (**self).step_into(action, obs, terms)
    }
    fn privileged_obs_into(&self, out: &mut [f32]) {
        (**self).privileged_obs_into(out)
    }
    fn teacher_space(&self) -> Option<Space> {
        (**self).teacher_space()
    }
    fn teacher_obs_into(&self, out: &mut [f32]) {
        (**self).teacher_obs_into(out)
    }
    fn expert_index(&self) -> Option<usize> {
        (**self).expert_index()
    }
    fn reset(&mut self, seed: Option<u64>) -> Vec<f32> {
        (**self).reset(seed)
    }
    fn step(&mut self, action: &[f32]) -> StepResult {
        (**self).step(action)
    }
    fn privileged_obs(&self) -> Option<Vec<f32>> {
        (**self).privileged_obs()
    }
}

/// Mixes `seed` and an index into a new, well-spread 64-bit seed (SplitMix64 finaliser).
/// [`VecEnv`](super::VecEnv) seeds env `i` with `derive_seed(seed, i)`.
pub fn derive_seed(seed: u64, index: u64) -> u64 {
    let mut z = seed.wrapping_add(index.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15)).wrapping_add(0x6A09_E667_F3BC_C909);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn box_contains_and_clip() {
        let s = Space::Box { low: vec![-1.0, 0.0], high: vec![1.0, f32::INFINITY] };
        assert_eq!(s.dim(), 2);
        assert_eq!(s.shape(), vec![2]);
        assert!(s.contains(&[0.5, 1e30]));
        assert!(!s.contains(&[1.5, 0.0]));
        assert!(!s.contains(&[f32::NAN, 0.0]));
        assert!(!s.contains(&[0.0]));
        let mut a = [3.0, -2.0];
        s.clip(&mut a);
        assert_eq!(a, [1.0, 0.0]);
        assert!(s.problems().is_empty());
        let bad = Space::Box { low: vec![1.0, 0.0], high: vec![0.0] };
        assert_eq!(bad.problems().len(), 2);
    }

    #[test]
    fn discrete_contains_and_sample() {
        let s = Space::Discrete(3);
        assert_eq!((s.dim(), s.n()), (1, Some(3)));
        assert!(s.contains(&[0.0]) && s.contains(&[2.0]));
        assert!(!s.contains(&[3.0]) && !s.contains(&[0.5]) && !s.contains(&[-1.0]));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        for _ in 0..100 {
            assert!(s.contains(&s.sample(&mut rng)));
        }
        let b = Space::Box { low: vec![-2.0, f32::NEG_INFINITY], high: vec![2.0, 5.0] };
        for _ in 0..100 {
            assert!(b.contains(&b.sample(&mut rng)));
        }
    }

    #[test]
    fn derived_seeds_are_distinct_and_stable() {
        let seeds: Vec<u64> = (0..1000).map(|i| derive_seed(7, i)).collect();
        let mut sorted = seeds.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), seeds.len());
        assert_eq!(derive_seed(7, 3), seeds[3]);
        assert_ne!(derive_seed(8, 3), seeds[3]);
    }
}
