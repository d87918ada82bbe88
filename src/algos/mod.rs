//! Learning algorithms. [`Ppo`] (rsl_rl's PPO with recurrent and asymmetric actor–critics)
//! and the [`Runner`] that owns the training loop: rollouts on a [`VecEnv`], updates,
//! metrics, checkpoints, exact resume and the non-finite guard.
//!
//! [`VecEnv`]: crate::envs::VecEnv

mod loss;
pub mod policy;
pub mod ppo;
pub mod rollout;
pub mod runner;

pub use policy::{ActionKind, ActorCritic, InferScratch};
pub use ppo::{Ppo, PpoConfig, Schedule, TimeoutBootstrap, UpdateStats};
pub use rollout::RolloutStorage;
pub use runner::{Runner, RunnerConfig, Summary, TrainConfig, evaluate};

#[cfg(test)]
mod tests;
