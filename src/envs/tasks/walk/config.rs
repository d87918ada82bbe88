//! The configuration of the walk task: commands, reward weights, randomization, noise.

use crate::sim::SimConfig;
use serde::{Deserialize, Serialize};

/// Reward weights (per second: each term is multiplied by the policy dt). Names follow Isaac
/// Lab's `velocity_env_cfg`; defaults are its Go2-flat values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WalkRewards {
    /// `exp(−‖cmd_xy − v_xy‖²/σ²)`, σ² = [`WalkRewards::tracking_sigma`]. Default 1.5.
    pub track_lin_vel_xy_exp: f32,
    /// `exp(−(cmd_yaw − ω_z)²/σ²)`. Default 0.75.
    pub track_ang_vel_z_exp: f32,
    /// `v_z²` (base frame). Default −2.
    pub lin_vel_z_l2: f32,
    /// `ω_x² + ω_y²`. Default −0.05.
    pub ang_vel_xy_l2: f32,
    /// `Σ τ²` of the applied torques (last substep). Default −2e-4.
    pub dof_torques_l2: f32,
    /// `Σ ((q̇ − q̇_prev)/dt)²`. Default −2.5e-7.
    pub dof_acc_l2: f32,
    /// `Σ (a − a_prev)²`. Default −0.01.
    pub action_rate_l2: f32,
    /// `Σ_feet (t_air − threshold)` at each touchdown, only when `‖cmd_xy‖ > 0.1`. Default 0.25.
    pub feet_air_time: f32,
    /// Air-time threshold, s. Default 0.5.
    pub feet_air_time_threshold: f32,
    /// `g_x² + g_y²` of the projected gravity. Default −2.5.
    pub flat_orientation_l2: f32,
    /// 1 while a thigh or calf touches the ground. Default −1.
    pub undesired_contacts: f32,
    /// σ² of both tracking kernels. Default 0.25.
    pub tracking_sigma: f32,
}

impl Default for WalkRewards {
    fn default() -> Self {
        WalkRewards {
            track_lin_vel_xy_exp: 1.5,
            track_ang_vel_z_exp: 0.75,
            lin_vel_z_l2: -2.0,
            ang_vel_xy_l2: -0.05,
            dof_torques_l2: -2e-4,
            dof_acc_l2: -2.5e-7,
            action_rate_l2: -0.01,
            feet_air_time: 0.25,
            feet_air_time_threshold: 0.5,
            flat_orientation_l2: -2.5,
            undesired_contacts: -1.0,
            tracking_sigma: 0.25,
        }
    }
}

/// The reward term names, in logging order (the order of [`Env::reward_terms`]).
pub const REWARD_TERMS: [&str; 10] = [
    "track_lin_vel_xy_exp",
    "track_ang_vel_z_exp",
    "lin_vel_z_l2",
    "ang_vel_xy_l2",
    "dof_torques_l2",
    "dof_acc_l2",
    "action_rate_l2",
    "feet_air_time",
    "flat_orientation_l2",
    "undesired_contacts",
];

/// Command ranges and resampling (Isaac Lab `UniformVelocityCommandCfg` names).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WalkCommands {
    /// Forward velocity range, m/s. Default (−1, 1).
    pub lin_vel_x: (f32, f32),
    /// Lateral velocity range, m/s. Default (−0.5, 0.5).
    pub lin_vel_y: (f32, f32),
    /// Yaw rate range, rad/s. Default (−1, 1).
    pub ang_vel_z: (f32, f32),
    /// A new command is drawn after a time uniform in this range, s. Default (3, 5).
    pub resampling_time_range: (f32, f32),
    /// Probability that a drawn command is zero (stand still). Default 0.05.
    pub rel_standing_envs: f32,
}

impl Default for WalkCommands {
    fn default() -> Self {
        WalkCommands {
            lin_vel_x: (-1.0, 1.0),
            lin_vel_y: (-0.5, 0.5),
            ang_vel_z: (-1.0, 1.0),
            resampling_time_range: (3.0, 5.0),
            rel_standing_envs: 0.05,
        }
    }
}

/// Domain randomization, on by default as in the recipe.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WalkRandomization {
    /// Master switch. Default true.
    pub enabled: bool,
    /// Ground friction drawn per episode. Default (0.4, 1.0).
    pub friction_range: (f32, f32),
    /// Mass added to the trunk per episode, kg. Default (−1, 1).
    pub added_mass_range: (f32, f32),
    /// Interval between pushes, s. Default (10, 15).
    pub push_interval_s: (f32, f32),
    /// A push sets the base xy velocity to its current value plus U(±this), m/s. Default 0.5.
    pub push_vel_xy: f32,
}

impl Default for WalkRandomization {
    fn default() -> Self {
        WalkRandomization {
            enabled: true,
            friction_range: (0.4, 1.0),
            added_mass_range: (-1.0, 1.0),
            push_interval_s: (10.0, 15.0),
            push_vel_xy: 0.5,
        }
    }
}

/// Uniform observation noise half-widths in the observation's raw units (Isaac Lab values).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WalkNoise {
    pub lin_vel: f32,
    pub ang_vel: f32,
    pub gravity: f32,
    pub joint_pos: f32,
    pub joint_vel: f32,
}

impl Default for WalkNoise {
    fn default() -> Self {
        WalkNoise { lin_vel: 0.1, ang_vel: 0.2, gravity: 0.05, joint_pos: 0.01, joint_vel: 1.5 }
    }
}

/// Everything that configures a [`WalkEnv`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WalkConfig {
    /// The simulation (robot, physics, decimation, action scale).
    pub sim: SimConfig,
    /// Episode length, s (default 20; 1000 policy steps at 50 Hz).
    pub episode_length_s: f32,
    pub commands: WalkCommands,
    pub rewards: WalkRewards,
    pub randomization: WalkRandomization,
    /// Add [`WalkConfig::noise`] to the actor observation (default true).
    pub observation_noise: bool,
    pub noise: WalkNoise,
    /// Actions are clipped to ±this before they reach the actuators (default 100, legged_gym).
    pub clip_actions: f32,
}

impl Default for WalkConfig {
    fn default() -> Self {
        WalkConfig {
            sim: SimConfig::default(),
            episode_length_s: 20.0,
            commands: WalkCommands::default(),
            rewards: WalkRewards::default(),
            randomization: WalkRandomization::default(),
            observation_noise: true,
            noise: WalkNoise::default(),
            clip_actions: 100.0,
        }
    }
}
