//! Learning algorithms. [`Ppo`] (rsl_rl's PPO with recurrent and asymmetric actor–critics),
//! [`Amp`] (adversarial motion priors on top of it), data-parallel training over
//! ranks ([`comm`]: MPI with the `mpi` feature) and the [`Runner`] that owns the training loop: rollouts on a [`VecEnv`], updates,
//! metrics, checkpoints, exact resume and the non-finite guard; and the sensitivity-based
//! feature importance of a trained policy ([`importance`]); and [`TdMpc2`], a latent world model
//! with MPPI planning, trained off-policy by its own [`tdmpc2::Trainer`]; and [`vmp`], the
//! motion VAE whose latents condition a tracking policy; and [`distill`], DAgger distillation of
//! several expert policies into one student, and [`hierarchical`], the baseline that instead
//! picks which expert acts.
//!
//! [`VecEnv`]: crate::envs::VecEnv

pub mod amp;
pub mod comm;
pub mod distill;
pub mod hierarchical;
pub mod importance;
mod loss;
pub mod policy;
pub mod ppo;
pub mod rollout;
pub mod runner;
pub mod tdmpc2;
pub mod vmp;

pub use amp::{Amp, AmpConfig, AmpStats, Discriminator};
#[cfg(feature = "mpi")]
pub use comm::MpiComm;
pub use comm::{Comm, Local, Shard};
pub use distill::{DistillConfig, Distillation, ExpertSet, Student, StudentConfig, Teacher};
pub use importance::{FeatureImportance, ImportanceConfig, ImportanceReport, PhaseInfo, analyze, top_k, top_k_mirrored};
pub use policy::{ActionKind, ActorCritic, InferScratch, InputMatch};
pub use ppo::{EstimatorConfig, Ppo, PpoConfig, Schedule, SymmetryConfig, TimeoutBootstrap, UpdateStats};
pub use rollout::RolloutStorage;
pub use runner::{Runner, RunnerConfig, Summary, TrainConfig, evaluate, merge_toml, overlay_toml, weights_only};
pub use tdmpc2::{TdMpc2, TdMpc2Config};

#[cfg(test)]
mod tests;
