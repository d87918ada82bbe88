//! The configuration every legged task shares ([`LeggedConfig`]) and its parts. A task adds
//! its own parameters as `task` (the `[env.task]` table) and sets its own defaults through
//! [`super::Task::default_config`].

use crate::sim::SimConfig;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Weights of the shared reward terms (per second: each term is multiplied by the policy dt).
/// Names follow Isaac Lab's `velocity_env_cfg`; the defaults are its Go2-flat values. A task
/// reports the terms it lists in [`super::Task::reward_terms`]; weight 0 switches one off.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardWeights {
    /// `exp(−‖cmd_xy − v_xy‖²/σ²)`, σ² = [`RewardWeights::tracking_sigma`]. Default 1.5.
    pub track_lin_vel_xy_exp: f32,
    /// `exp(−(cmd_yaw − ω_z)²/σ²)`. Default 0.75.
    pub track_ang_vel_z_exp: f32,
    /// `v_z²` (base frame). Default −2.
    pub lin_vel_z_l2: f32,
    /// `ω_x² + ω_y²`. Default −0.05.
    pub ang_vel_xy_l2: f32,
    /// `Σ τ²` of the applied torques (last substep), N²·m². Default −2e-4.
    pub dof_torques_l2: f32,
    /// `Σ ((q̇ − q̇_prev)/dt)²`. Default −2.5e-7.
    pub dof_acc_l2: f32,
    /// `Σ (a − a_prev)²`. Default −0.01.
    pub action_rate_l2: f32,
    /// `Σ_feet (t_air − threshold)` at each touchdown, except under a standing command
    /// (`‖cmd_xy‖ ≤ 0.1` and `|cmd_yaw| ≤ 0.1`). Default 0.25.
    pub feet_air_time: f32,
    /// Air-time threshold, s. Default 0.5.
    pub feet_air_time_threshold: f32,
    /// Air-time threshold on turn-in-place commands (`‖cmd_xy‖ ≤ 0.1`, `|cmd_yaw| > 0.1`), s.
    /// Default 0.2. Against the walking threshold every step shorter than 0.5 s costs reward,
    /// and the first steps of a turn started from a standstill are short: with one threshold
    /// a half-rate turn paid less than standing still, the optimum some seeds settled in
    /// (docs/results.md, issue 16).
    pub feet_air_time_turn_threshold: f32,
    /// `g_x² + g_y²` of the projected gravity. Default −2.5.
    pub flat_orientation_l2: f32,
    /// 1 while a thigh or calf touches the ground. Default −1.
    pub undesired_contacts: f32,
    /// Number of feet that touched down this step within [`RewardWeights::step_edge_distance`]
    /// of a step edge (a height change of more than 3 cm). Default 0 (off; the climbing tasks
    /// turn it on).
    pub feet_step_edge: f32,
    /// Distance from a foot's touchdown point to an edge below which it counts, m. Default 0.05.
    pub step_edge_distance: f32,
    /// σ² of both tracking kernels. Default 0.25.
    pub tracking_sigma: f32,
    /// `(h − h_target)²` of the base height above the terrain under it, m². Default 0 (the
    /// regularizers from here on are the five the walk task adds to its ten standard terms
    /// when any of them is non-zero: the "Complex Reward" baseline).
    pub base_height_l2: f32,
    /// Target of [`RewardWeights::base_height_l2`], m; `None`: the standing height of the
    /// default pose. Default `None`.
    pub base_height_target: Option<f32>,
    /// `Σ` distance of the joint positions outside their URDF limits, rad. Default 0.
    pub dof_pos_limits: f32,
    /// `Σ q̇²`, rad²/s². Default 0.
    pub dof_vel_l2: f32,
    /// `Σ_feet in contact ‖v_foot,xy‖` (world frame), m/s. Default 0.
    pub feet_slide: f32,
    /// `Σ |q − q_default|`, rad. Default 0.
    pub joint_deviation_l1: f32,
}

impl Default for RewardWeights {
    fn default() -> Self {
        RewardWeights {
            track_lin_vel_xy_exp: 1.5,
            track_ang_vel_z_exp: 0.75,
            lin_vel_z_l2: -2.0,
            ang_vel_xy_l2: -0.05,
            dof_torques_l2: -2e-4,
            dof_acc_l2: -2.5e-7,
            action_rate_l2: -0.01,
            feet_air_time: 0.25,
            feet_air_time_threshold: 0.5,
            feet_air_time_turn_threshold: 0.2,
            flat_orientation_l2: -2.5,
            undesired_contacts: -1.0,
            feet_step_edge: 0.0,
            step_edge_distance: 0.05,
            tracking_sigma: 0.25,
            base_height_l2: 0.0,
            base_height_target: None,
            dof_pos_limits: 0.0,
            dof_vel_l2: 0.0,
            feet_slide: 0.0,
            joint_deviation_l1: 0.0,
        }
    }
}

/// Velocity commands and their resampling (Isaac Lab `UniformVelocityCommandCfg` names).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Commands {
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
    /// A drawn planar velocity slower than this is set to zero, m/s (legged_gym zeroes
    /// commands under 0.2 m/s); the yaw rate is kept, so these draws are turns in place
    /// (π·0.2²/2 ≈ 6 % of the default ranges' draws, against 2 % with no dead band).
    /// Default 0.2.
    pub min_lin_vel_xy: f32,
    /// Probability that a drawn (non-standing) command is an extreme of the command box:
    /// one of its eight corners (every component at one end of its range) or a turn in
    /// place at either end of the yaw range, (0, 0, lo) and (0, 0, hi) (planar velocity at
    /// the value of its range nearest zero when a range excludes zero); the ten equally
    /// likely. Uniform draws almost never give full speed on all three axes at once, and
    /// full-rate pure turns only through the dead band; those are the commands a policy
    /// falls on, or stands through, when it starts them from rest. 0 draws no extremes and
    /// leaves the random stream as it was without this field. Default 0.1 (1 % each).
    pub rel_corner_envs: f32,
}

impl Default for Commands {
    fn default() -> Self {
        Commands {
            lin_vel_x: (-1.0, 1.0),
            lin_vel_y: (-0.5, 0.5),
            ang_vel_z: (-1.0, 1.0),
            resampling_time_range: (3.0, 5.0),
            rel_standing_envs: 0.05,
            min_lin_vel_xy: 0.2,
            rel_corner_envs: 0.1,
        }
    }
}

/// Domain randomization, on by default as in the recipe.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Randomization {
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

impl Default for Randomization {
    fn default() -> Self {
        Randomization {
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
#[serde(default, deny_unknown_fields)]
pub struct Noise {
    /// Base linear velocity, m/s. Default 0.1.
    pub lin_vel: f32,
    /// Base angular velocity, rad/s. Default 0.2.
    pub ang_vel: f32,
    /// Projected gravity. Default 0.05.
    pub gravity: f32,
    /// Joint positions, rad. Default 0.01.
    pub joint_pos: f32,
    /// Joint velocities, rad/s. Default 1.5.
    pub joint_vel: f32,
    /// Height-scan heights, m (actor scan only). Default 0.02.
    pub height_scan: f32,
}

impl Default for Noise {
    fn default() -> Self {
        Noise { lin_vel: 0.1, ang_vel: 0.2, gravity: 0.05, joint_pos: 0.01, joint_vel: 1.5, height_scan: 0.02 }
    }
}

/// The legged_gym height scan: `nx × ny` points `step` apart centred on the base, aligned
/// with its yaw; each value is `clip(base_z − offset − h, −clip, clip)·scale`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HeightScan {
    /// Give the scan to the actor (the end of its observation). Default false.
    pub actor: bool,
    /// Give the scan to the critic (its privileged observation; implied by `actor`). Default false.
    pub critic: bool,
    /// Points along the heading. Default 17 (x ∈ −0.8 … 0.8 m).
    pub nx: usize,
    /// Points across. Default 11 (y ∈ −0.5 … 0.5 m).
    pub ny: usize,
    /// Grid spacing, m. Default 0.1.
    pub step: f32,
    /// Offset subtracted from the base height, m. Default 0.5.
    pub offset: f32,
    /// Clip of the unscaled value, m. Default 1.
    pub clip: f32,
    /// Observation scale. Default 5.
    pub scale: f32,
    /// A second, wider grid for the critic only (`[env.height_scan.critic_map]`; the
    /// parkour paper's 6 m × 3 m critic map), at the end of the privileged observation, with
    /// the same offset, clip and scale. Default none.
    pub critic_map: Option<MapGrid>,
}

/// A grid of terrain heights centred on the base, yaw-aligned: `nx` points along the heading,
/// `ny` across, `step` m apart.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MapGrid {
    pub nx: usize,
    pub ny: usize,
    pub step: f32,
}

impl MapGrid {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }
    /// Whether the grid has no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

impl Default for HeightScan {
    fn default() -> Self {
        HeightScan { actor: false, critic: false, nx: 17, ny: 11, step: 0.1, offset: 0.5, clip: 1.0, scale: 5.0, critic_map: None }
    }
}

impl HeightScan {
    /// Number of scan points.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }
    /// Whether the scan has no points.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// The game-inspired terrain curriculum (legged_gym `terrain_levels_vel`), active on grid
/// terrain: at each reset a robot that walked farther than half a tile from its spawn point
/// moves one level (row) up, one that covered less than half of its commanded distance moves
/// one down (floored at 0); one that passes the top level goes to a random level.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Curriculum {
    /// Master switch (ignored on flat terrain). Default true.
    pub enabled: bool,
    /// Initial levels are uniform in `0..=max_init_level` (clamped to the rows); with the
    /// curriculum off every env stays at `max_init_level` unless set otherwise. Default 4.
    pub max_init_level: usize,
}

impl Default for Curriculum {
    fn default() -> Self {
        Curriculum { enabled: true, max_init_level: 4 }
    }
}

/// The parameters of a task that has none of its own (an empty `[env.task]` table).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

/// Everything that configures a [`super::LeggedEnv`]: the simulation, episode, commands,
/// rewards, randomization, noise and observation options shared by every task, plus the
/// task's own parameters `P`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LeggedConfig<P> {
    /// The simulation (robot, terrain, physics, decimation, action scale).
    pub sim: SimConfig,
    /// Episode length, s (default 20; 1000 policy steps at 50 Hz).
    pub episode_length_s: f32,
    pub commands: Commands,
    pub rewards: RewardWeights,
    pub randomization: Randomization,
    /// Add [`LeggedConfig::noise`] to the actor observation (default true).
    pub observation_noise: bool,
    pub noise: Noise,
    /// Actions are clipped to ±this before they reach the actuators (default 100, legged_gym).
    pub clip_actions: f32,
    /// How many past actions the actor observes (most recent first). Default 1.
    pub action_history: usize,
    /// How many past actor observations `H` follow the current one (most recent first):
    /// the actor observation becomes `[o_t | o_{t−1} | … | o_{t−H}]`, `D·(H + 1)` values for
    /// a `D`-value observation, each past row exactly as the actor saw it (noise included);
    /// after a reset every past row is the first observation. Each row holds the last
    /// actions, so the block is the (state, action) history an online state estimator reads
    /// (`[ppo.estimator]`). The critic's privileged observation does not include it.
    /// Default 0: none.
    pub obs_history: usize,
    pub height_scan: HeightScan,
    pub curriculum: Curriculum,
    /// The actor sees only these observation values, named as [`crate::envs::feature_names`]
    /// names them (`joint_vel.left_knee`, `base_ang_vel.z`, …): a reduced observation (the
    /// values are removed, not masked), in the full observation's order whatever the order
    /// here; the critic keeps the full one in its privileged observation. Empty (default):
    /// the full observation.
    pub actor_obs: Vec<String>,
    /// The task's own parameters.
    pub task: P,
}

impl<P: Default> Default for LeggedConfig<P> {
    fn default() -> Self {
        LeggedConfig {
            sim: SimConfig::default(),
            episode_length_s: 20.0,
            commands: Commands::default(),
            rewards: RewardWeights::default(),
            randomization: Randomization::default(),
            observation_noise: true,
            noise: Noise::default(),
            clip_actions: 100.0,
            action_history: 1,
            obs_history: 0,
            height_scan: HeightScan::default(),
            curriculum: Curriculum::default(),
            actor_obs: Vec::new(),
            task: P::default(),
        }
    }
}

/// Checks the shared fields; errors name the field.
pub(crate) fn validate<P>(cfg: &LeggedConfig<P>) -> Result<()> {
    let bad = |field: &str, msg: String| Err(Error::Config { field: field.into(), msg });
    if !(cfg.episode_length_s > 0.0) {
        return bad("episode_length_s", format!("must be positive, got {}", cfg.episode_length_s));
    }
    check_ranges(&[
        ("commands.lin_vel_x", cfg.commands.lin_vel_x),
        ("commands.lin_vel_y", cfg.commands.lin_vel_y),
        ("commands.ang_vel_z", cfg.commands.ang_vel_z),
        ("commands.resampling_time_range", cfg.commands.resampling_time_range),
        ("randomization.friction_range", cfg.randomization.friction_range),
        ("randomization.added_mass_range", cfg.randomization.added_mass_range),
        ("randomization.push_interval_s", cfg.randomization.push_interval_s),
    ])?;
    if !(cfg.commands.min_lin_vel_xy >= 0.0) {
        return bad("commands.min_lin_vel_xy", format!("must be ≥ 0, got {}", cfg.commands.min_lin_vel_xy));
    }
    for (field, p) in
        [("commands.rel_standing_envs", cfg.commands.rel_standing_envs), ("commands.rel_corner_envs", cfg.commands.rel_corner_envs)]
    {
        if !(0.0..=1.0).contains(&p) {
            return bad(field, format!("must be a probability in [0, 1], got {p}"));
        }
    }
    if cfg.commands.resampling_time_range.0 <= 0.0 {
        return bad("commands.resampling_time_range", "must be positive".into());
    }
    if cfg.randomization.push_interval_s.0 <= 0.0 {
        return bad("randomization.push_interval_s", "must be positive".into());
    }
    if cfg.randomization.friction_range.0 <= 0.0 {
        return bad("randomization.friction_range", "friction must be positive".into());
    }
    if !(cfg.clip_actions > 0.0) {
        return bad("clip_actions", format!("must be positive, got {}", cfg.clip_actions));
    }
    if cfg.action_history == 0 || cfg.action_history > 50 {
        return bad("action_history", format!("must be in 1..=50, got {}", cfg.action_history));
    }
    if cfg.obs_history > 1000 {
        return bad("obs_history", format!("must be at most 1000 steps, got {}", cfg.obs_history));
    }
    let hs = &cfg.height_scan;
    if (hs.actor || hs.critic) && (hs.is_empty() || !(hs.step > 0.0) || !(hs.clip > 0.0) || !hs.scale.is_finite()) {
        return bad("height_scan", "needs nx, ny ≥ 1 and positive step and clip".into());
    }
    if let Some(m) = hs.critic_map
        && !(!m.is_empty() && m.step > 0.0 && m.step.is_finite() && hs.clip > 0.0 && hs.scale.is_finite())
    {
        return bad("height_scan.critic_map", format!("needs nx, ny ≥ 1, a positive step and the scan's positive clip, got {m:?}"));
    }
    Ok(())
}

/// Checks named `(low, high)` ranges: finite with low ≤ high; the error names the range.
pub(crate) fn check_ranges(ranges: &[(&str, (f32, f32))]) -> Result<()> {
    for &(name, (lo, hi)) in ranges {
        if !(lo <= hi) || !lo.is_finite() || !hi.is_finite() {
            return Err(Error::Config { field: name.into(), msg: format!("range ({lo}, {hi}) must be finite with low ≤ high") });
        }
    }
    Ok(())
}
