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

pub use eval::{SOLVED_LIN_VEL_ERROR, SOLVED_YAW_RATE_ERROR, SweepResult, evaluate_sweep, sweep_commands};

use crate::Result;
use crate::envs::legged::{EXTRA_REGULARIZERS, LeggedConfig, LeggedCore, LeggedEnv, NoParams, STANDARD_TERMS, Task, standard_terms_and};

/// The ten standard terms and the five extra regularizers (the "Complex Reward" baseline).
pub const COMPLEX_TERMS: [&str; 15] = standard_terms_and(EXTRA_REGULARIZERS);

/// Velocity tracking on flat ground.
pub struct Walk {
    /// Whether the five [`EXTRA_REGULARIZERS`] are on (any of their weights non-zero).
    extra: bool,
}

/// The walk environment.
pub type WalkEnv = LeggedEnv<Walk>;
/// Its configuration (the shared legged config; the task has no parameters of its own).
pub type WalkConfig = LeggedConfig<NoParams>;

/// The reward variants of the paper video-to-locomotion-amp.md's comparison, as weights on
/// the walk task.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RewardPreset {
    /// The default config: two tracking terms and eight regularizers (Isaac Lab's recipe).
    Standard,
    /// "Simple Reward": the two tracking terms only (what the AMP variants use as task
    /// reward).
    Simple,
    /// "Complex Reward": the tracking terms and thirteen regularizers — the eight standard
    /// ones plus base height, joint limits, joint velocity, feet slide and deviation from the
    /// default pose.
    Complex,
}

impl RewardPreset {
    /// Sets the weights of `cfg.rewards` for this preset (tracking weights and kernels are
    /// left as they are).
    pub fn apply(self, cfg: &mut WalkConfig) {
        let r = &mut cfg.rewards;
        let d = crate::envs::legged::RewardWeights::default();
        let keep = (r.track_lin_vel_xy_exp, r.track_ang_vel_z_exp, r.tracking_sigma);
        *r = match self {
            RewardPreset::Standard => d,
            RewardPreset::Simple => crate::envs::legged::RewardWeights {
                lin_vel_z_l2: 0.0,
                ang_vel_xy_l2: 0.0,
                dof_torques_l2: 0.0,
                dof_acc_l2: 0.0,
                action_rate_l2: 0.0,
                feet_air_time: 0.0,
                flat_orientation_l2: 0.0,
                undesired_contacts: 0.0,
                ..d
            },
            RewardPreset::Complex => crate::envs::legged::RewardWeights {
                base_height_l2: -10.0,
                dof_pos_limits: -10.0,
                dof_vel_l2: -1e-4,
                feet_slide: -0.1,
                joint_deviation_l1: -0.05,
                ..d
            },
        };
        (r.track_lin_vel_xy_exp, r.track_ang_vel_z_exp, r.tracking_sigma) = keep;
    }
}

impl Task for Walk {
    type Params = NoParams;
    const NAME: &'static str = "walk";

    fn default_config() -> WalkConfig {
        WalkConfig::default()
    }
    fn new(core: &LeggedCore<NoParams>) -> Result<Self> {
        Ok(Walk { extra: LeggedCore::<NoParams>::uses_extra_regularizers(&core.cfg.rewards) })
    }
    fn reward_terms(&self) -> &'static [&'static str] {
        if self.extra { &COMPLEX_TERMS } else { &STANDARD_TERMS }
    }
    fn rewards(&mut self, core: &LeggedCore<NoParams>, values: &mut [f32]) {
        core.standard_terms(&core.cfg.rewards, values);
        if self.extra {
            core.extra_regularizers(&core.cfg.rewards, &mut values[STANDARD_TERMS.len()..]);
        }
    }
}
