//! Environments: the [`Env`] trait every task implements, the parallel [`VecEnv`] that feeds
//! training, the [`check_env`] contract checker, the legged-robot env every locomotion task
//! runs on ([`legged::LeggedEnv`] with a [`legged::Task`]), the tasks themselves
//! ([`tasks`]), and classic-control references ([`classic::Pendulum`], [`classic::CartPole`]).
//!
//! # Semantics (gymnasium 1.x)
//! - `reset(Some(seed))` re-seeds the env's own ChaCha RNG, `reset(None)` continues its stream.
//! - `terminated` marks an MDP terminal (value 0); `truncated` marks the time limit and nothing
//!   else (bootstrap from the final observation). They are never merged (pitfall P11).
//! - Observations and actions are flat `f32` vectors of fixed length; a `Discrete(n)` action is
//!   one `f32` holding the index.
//! - Rewards may be split into named, already-weighted terms ([`Env::reward_terms`]) that sum
//!   to the reward; they are logged per step and per episode.
//!
//! # No allocation per step
//! Envs write into caller-owned slices ([`Env::step_into`]); [`VecEnv`] keeps every buffer
//! flat and row-major (`[N × dim]`) and steps without touching the heap. The allocating
//! [`Env::reset`]/[`Env::step`] exist for tests, evaluation and exploration at the prompt.
//!
//! # Failures
//! A [`VecEnv`] ends any env whose step reports [`Step::failed`] or yields a non-finite value:
//! terminated, reward 0, final observation zeros, reset on its own, counted in
//! [`VecEnv::num_failed`]. Non-finite *actions* are the caller's bug and make
//! [`VecEnv::step`] return [`Error::NonFinite`](crate::Error::NonFinite) before any env moves.
//!
//! ```
//! use legged_rl::envs::{classic::CartPole, check_env, VecEnv};
//!
//! check_env(&mut CartPole::new()).unwrap();
//! let mut v = VecEnv::new((0..4).map(|_| CartPole::new()).collect(), 7, 1).unwrap();
//! for _ in 0..100 {
//!     let actions: Vec<f32> = v.obs().chunks(4).map(|o| (o[2] > 0.0) as u8 as f32).collect();
//!     v.step(&actions).unwrap();
//! }
//! assert!(v.obs().iter().all(|x| x.is_finite()));
//! ```

pub mod check;
pub mod classic;
pub mod env;
mod episode_log;
pub mod legged;
pub mod state;
pub mod tasks;
pub mod vec_env;
mod vec_step;

pub use check::{CheckOptions, CheckReport, check_env, check_env_with};
pub use env::{Env, Info, Mirror, ObsTerm, SignedPerm, Space, Step, StepResult, derive_seed, feature_names};
pub use vec_env::{EpisodeLog, Failure, VecEnv};
