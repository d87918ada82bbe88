//! The Walk task: a quadruped follows base-velocity commands on flat ground (the Isaac Lab
//! Go2-flat recipe, with legged_gym's observation scales) — the shared [`LeggedEnv`] with the
//! ten standard reward terms and nothing added.
//!
//! Observation (48 for the Go2, actor) and privileged observation (59): see
//! [`crate::envs::legged`]. Episodes end (terminated) on trunk contact, on a flip or on a
//! simulation failure, and are truncated after [`LeggedConfig::episode_length_s`].

mod eval;
#[cfg(test)]
mod tests;

pub use eval::{SweepResult, evaluate_sweep, sweep_commands};

use crate::Result;
use crate::envs::legged::{LeggedConfig, LeggedCore, LeggedEnv, NoParams, STANDARD_TERMS, Task};

/// Velocity tracking on flat ground.
pub struct Walk;

/// The walk environment.
pub type WalkEnv = LeggedEnv<Walk>;
/// Its configuration (the shared legged config; the task has no parameters of its own).
pub type WalkConfig = LeggedConfig<NoParams>;

impl Task for Walk {
    type Params = NoParams;
    const NAME: &'static str = "walk";

    fn default_config() -> WalkConfig {
        WalkConfig::default()
    }
    fn new(_core: &LeggedCore<NoParams>) -> Result<Self> {
        Ok(Walk)
    }
    fn reward_terms(&self) -> &'static [&'static str] {
        &STANDARD_TERMS
    }
    fn rewards(&mut self, core: &LeggedCore<NoParams>, values: &mut [f32]) {
        core.standard_terms(&core.cfg.rewards, values);
    }
}
