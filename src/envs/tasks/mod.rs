//! Locomotion tasks: a simulated robot ([`crate::sim`]) plus commands, observations, named
//! reward terms, terminations and randomization, behind the [`crate::envs::Env`] trait.

pub mod walk;

pub use walk::{WalkConfig, WalkEnv};
