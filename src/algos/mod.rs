//! Learning algorithms. [`Ppo`] (rsl_rl's PPO with recurrent and asymmetric actor–critics),
//! [`Amp`] (adversarial motion priors on top of it), data-parallel training over
//! ranks ([`comm`]: MPI with the `mpi` feature) and the [`Runner`] that owns the training loop: rollouts on a [`VecEnv`], updates,
//! metrics, checkpoints, exact resume and the non-finite guard.
//!
//! [`VecEnv`]: crate::envs::VecEnv

pub mod amp;
pub mod comm;
mod loss;
pub mod policy;
pub mod ppo;
pub mod rollout;
pub mod runner;

pub use amp::{Amp, AmpConfig, AmpStats, Discriminator};
#[cfg(feature = "mpi")]
pub use comm::MpiComm;
pub use comm::{Comm, Local, Shard};
pub use policy::{ActionKind, ActorCritic, InferScratch};
pub use ppo::{Ppo, PpoConfig, Schedule, SymmetryConfig, TimeoutBootstrap, UpdateStats};
pub use rollout::RolloutStorage;
pub use runner::{Runner, RunnerConfig, Summary, TrainConfig, evaluate, portable_checkpoint};

#[cfg(test)]
mod tests;
