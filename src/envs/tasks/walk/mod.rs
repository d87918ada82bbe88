//! The Walk task: a quadruped follows base-velocity commands on flat ground (the Isaac Lab
//! Go2-flat recipe, with legged_gym's observation scales).
//!
//! Observation (48, actor): `[v_base·2 (3), ω_base·0.25 (3), projected gravity (3),
//! command·(2, 2, 0.25) (3), q − q0 (12), q̇·0.05 (12), last action (12)]`, noisy when
//! [`WalkConfig::observation_noise`] is on, clipped to ±100. Privileged (critic) observation:
//! the same 48 without noise, then foot contact states (4), foot normal forces / (m·g) (4),
//! ground friction (1), trunk mass offset (1), base height (1) = 59.
//!
//! Rewards are named terms, each `weight · value · dt` (dt = the policy step, 0.02 s), logged
//! per term; their sum is the reward. Episodes end (terminated) on trunk contact, on a flip
//! (the base's up axis pointing below the horizon) or on a simulation failure, and are
//! truncated after [`WalkConfig::episode_length_s`].

mod config;
mod eval;
#[cfg(test)]
mod tests;

pub use config::{REWARD_TERMS, WalkCommands, WalkConfig, WalkNoise, WalkRandomization, WalkRewards};
pub use eval::{SweepResult, WalkStats, evaluate_sweep, sweep_commands};

use crate::envs::{Env, Space, Step};
use crate::sim::{BaseState, NUM_FEET, NUM_JOINTS, QuadrupedSim, SimStatus};
use crate::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{Rotation, Vector};

/// Actor observation size.
pub const OBS_DIM: usize = 48;
/// Privileged (critic) observation size.
pub const PRIVILEGED_DIM: usize = 59;

/// The Walk environment. One robot in one rapier world.
pub struct WalkEnv {
    cfg: WalkConfig,
    sim: QuadrupedSim,
    rng: ChaCha8Rng,
    policy_dt: f32,
    max_steps: usize,
    step_count: usize,
    command: [f32; 3],
    fixed_command: Option<[f32; 3]>,
    command_timer: f32,
    push_timer: f32,
    friction: f32,
    added_mass: f32,
    last_action: [f32; NUM_JOINTS],
    last_qd: [f32; NUM_JOINTS],
    feet_air_time: [f32; NUM_FEET],
    feet_in_contact: [bool; NUM_FEET],
    stats: WalkStats,
    default_pose: [f32; NUM_JOINTS],
    stand_height: f32,
    mass: f32,
    noise_scale: [f32; OBS_DIM],
}

impl WalkEnv {
    /// Builds the world; errors if the robot cannot be loaded or the config is invalid.
    pub fn new(cfg: WalkConfig) -> Result<Self> {
        validate(&cfg)?;
        let sim = QuadrupedSim::new(cfg.sim.clone(), 0)?;
        let policy_dt = cfg.sim.dt * cfg.sim.decimation as f32;
        let max_steps = (cfg.episode_length_s / policy_dt).round().max(1.0) as usize;
        let default_pose = sim.default_pose();
        let stand_height = sim.standing_height(&default_pose);
        let mass = sim.total_mass();
        let n = &cfg.noise;
        let mut noise_scale = [0.0; OBS_DIM];
        noise_scale[0..3].fill(n.lin_vel * 2.0);
        noise_scale[3..6].fill(n.ang_vel * 0.25);
        noise_scale[6..9].fill(n.gravity);
        noise_scale[12..24].fill(n.joint_pos);
        noise_scale[24..36].fill(n.joint_vel * 0.05);
        let mut env = WalkEnv {
            cfg,
            sim,
            rng: ChaCha8Rng::seed_from_u64(0),
            policy_dt,
            max_steps,
            step_count: 0,
            command: [0.0; 3],
            fixed_command: None,
            command_timer: 0.0,
            push_timer: 0.0,
            friction: 1.0,
            added_mass: 0.0,
            last_action: [0.0; NUM_JOINTS],
            last_qd: [0.0; NUM_JOINTS],
            feet_air_time: [0.0; NUM_FEET],
            feet_in_contact: [true; NUM_FEET],
            stats: WalkStats::default(),
            default_pose,
            stand_height,
            mass,
            noise_scale,
        };
        let mut obs = [0.0; OBS_DIM];
        env.reset_into(Some(0), &mut obs);
        Ok(env)
    }
    pub fn config(&self) -> &WalkConfig {
        &self.cfg
    }
    /// The simulation, for rendering and inspection.
    pub fn sim(&self) -> &QuadrupedSim {
        &self.sim
    }
    /// The current command `(vx, vy, yaw rate)`.
    pub fn command(&self) -> [f32; 3] {
        self.command
    }
    /// Holds the command fixed (evaluation sweeps); `None` returns to random resampling.
    pub fn set_fixed_command(&mut self, cmd: Option<[f32; 3]>) {
        self.fixed_command = cmd;
        if let Some(c) = cmd {
            self.command = c;
        }
    }
    /// Statistics of the current episode so far.
    pub fn stats(&self) -> WalkStats {
        self.stats
    }
    /// Total robot mass including the randomized trunk offset, kg.
    pub fn mass(&self) -> f32 {
        self.mass + self.added_mass
    }

    fn resample_command(&mut self) {
        let (lo, hi) = self.cfg.commands.resampling_time_range;
        self.command_timer = if hi > lo { self.rng.random_range(lo..hi) } else { lo };
        if let Some(c) = self.fixed_command {
            self.command = c;
            return;
        }
        let c = &self.cfg.commands;
        let draw = |rng: &mut ChaCha8Rng, (lo, hi): (f32, f32)| if hi > lo { rng.random_range(lo..hi) } else { lo };
        let cmd = [draw(&mut self.rng, c.lin_vel_x), draw(&mut self.rng, c.lin_vel_y), draw(&mut self.rng, c.ang_vel_z)];
        let stand = self.rng.random::<f32>() < c.rel_standing_envs;
        self.command = if stand { [0.0; 3] } else { cmd };
    }

    fn schedule_push(&mut self) {
        let (lo, hi) = self.cfg.randomization.push_interval_s;
        self.push_timer = if hi > lo { self.rng.random_range(lo..hi) } else { lo };
    }

    /// Writes the noise-free 48-value observation (see the module docs for the layout).
    fn clean_obs(&self, obs: &mut [f32]) {
        let v = self.sim.base_lin_vel().to_array();
        let w = self.sim.base_ang_vel().to_array();
        let g = self.sim.projected_gravity().to_array();
        let (q, qd) = (self.sim_q(), self.sim_qd());
        let c = self.command;
        let parts: [&[f32]; 3] = [&v, &w, &g];
        let mut k = 0;
        for (p, scale) in parts.iter().zip([2.0, 0.25, 1.0]) {
            for &x in p.iter() {
                obs[k] = x * scale;
                k += 1;
            }
        }
        obs[9..12].copy_from_slice(&[c[0] * 2.0, c[1] * 2.0, c[2] * 0.25]);
        for j in 0..NUM_JOINTS {
            obs[12 + j] = q[j] - self.default_pose[j];
            obs[24 + j] = qd[j] * 0.05;
            obs[36 + j] = self.last_action[j];
        }
        obs[..OBS_DIM].iter_mut().for_each(|o| *o = o.clamp(-100.0, 100.0));
    }

    /// The actor observation: clean, plus uniform noise of half-width
    /// `noise_scale` (raw-unit noise times the observation scale) when enabled.
    fn write_obs(&mut self, obs: &mut [f32]) {
        self.clean_obs(obs);
        if self.cfg.observation_noise {
            for (o, &a) in obs[..OBS_DIM].iter_mut().zip(&self.noise_scale) {
                if a > 0.0 {
                    *o = (*o + self.rng.random_range(-a..a)).clamp(-100.0, 100.0);
                }
            }
        }
    }

    fn sim_q(&self) -> &[f32; NUM_JOINTS] {
        self.sim.joint_pos()
    }
    fn sim_qd(&self) -> &[f32; NUM_JOINTS] {
        self.sim.joint_vel()
    }
}

fn validate(cfg: &WalkConfig) -> Result<()> {
    let bad = |field: &str, msg: String| Err(Error::Config { field: field.into(), msg });
    if !(cfg.episode_length_s > 0.0) {
        return bad("episode_length_s", format!("must be positive, got {}", cfg.episode_length_s));
    }
    for (name, (lo, hi)) in [
        ("commands.lin_vel_x", cfg.commands.lin_vel_x),
        ("commands.lin_vel_y", cfg.commands.lin_vel_y),
        ("commands.ang_vel_z", cfg.commands.ang_vel_z),
        ("commands.resampling_time_range", cfg.commands.resampling_time_range),
        ("randomization.friction_range", cfg.randomization.friction_range),
        ("randomization.added_mass_range", cfg.randomization.added_mass_range),
        ("randomization.push_interval_s", cfg.randomization.push_interval_s),
    ] {
        if !(lo <= hi) || !lo.is_finite() || !hi.is_finite() {
            return bad(name, format!("range ({lo}, {hi}) must be finite with low ≤ high"));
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
    Ok(())
}

impl Env for WalkEnv {
    fn observation_space(&self) -> Space {
        Space::uniform(OBS_DIM, -100.0, 100.0)
    }
    fn action_space(&self) -> Space {
        Space::uniform(NUM_JOINTS, -self.cfg.clip_actions, self.cfg.clip_actions)
    }
    fn privileged_space(&self) -> Option<Space> {
        Some(Space::uniform(PRIVILEGED_DIM, -f32::INFINITY, f32::INFINITY))
    }
    fn reward_terms(&self) -> &[&'static str] {
        &REWARD_TERMS
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.max_steps)
    }

    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
        }
        let dr = &self.cfg.randomization;
        if dr.enabled {
            let (lo, hi) = dr.friction_range;
            self.friction = if hi > lo { self.rng.random_range(lo..hi) } else { lo };
            let (lo, hi) = dr.added_mass_range;
            self.added_mass = if hi > lo { self.rng.random_range(lo..hi) } else { lo };
        } else {
            self.friction = self.cfg.sim.friction;
            self.added_mass = 0.0;
        }
        self.sim.set_friction(self.friction);
        self.sim.set_base_mass_offset(self.added_mass);
        let yaw = self.rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        let base = BaseState {
            position: Vector::new(0.0, 0.0, self.stand_height + 0.01),
            orientation: Rotation::from_rotation_z(yaw),
            lin_vel: Vector::ZERO,
            ang_vel: Vector::ZERO,
        };
        self.sim.reset(base, &self.default_pose, &[0.0; NUM_JOINTS]);
        self.step_count = 0;
        self.last_action = [0.0; NUM_JOINTS];
        self.last_qd = [0.0; NUM_JOINTS];
        self.feet_air_time = [0.0; NUM_FEET];
        self.feet_in_contact = [true; NUM_FEET];
        self.stats = WalkStats::default();
        self.resample_command();
        self.schedule_push();
        self.write_obs(obs);
    }

    fn step_into(&mut self, action: &[f32], obs: &mut [f32], terms: &mut [f32]) -> Step {
        let mut a = [0.0f32; NUM_JOINTS];
        for (d, &s) in a.iter_mut().zip(action) {
            *d = s.clamp(-self.cfg.clip_actions, self.cfg.clip_actions);
        }
        let before = self.sim.base_state().position;
        let status = self.sim.step_action(&a).clone();
        self.step_count += 1;
        if let SimStatus::Failed(_) = status {
            obs.iter_mut().for_each(|o| *o = 0.0);
            terms.iter_mut().for_each(|t| *t = 0.0);
            return Step { reward: 0.0, terminated: true, truncated: false, failed: true };
        }
        let dt = self.policy_dt;
        let r = self.cfg.rewards.clone();
        let v = self.sim.base_lin_vel();
        let w = self.sim.base_ang_vel();
        let g = self.sim.projected_gravity();
        let qd = *self.sim_qd();
        let cmd = self.command;
        // mechanical work over the substeps, distance, tracking errors
        let sub_dt = self.cfg.sim.dt as f64;
        for (tau, qd_s) in self.sim.substep_torques().iter().zip(self.sim.substep_joint_vel()) {
            self.stats.positive_work += tau.iter().zip(qd_s).map(|(t, q)| ((t * q) as f64).max(0.0)).sum::<f64>() * sub_dt;
        }
        let after = self.sim.base_state().position;
        self.stats.distance += ((after.x - before.x) as f64).hypot((after.y - before.y) as f64);
        self.stats.time += dt as f64;
        self.stats.steps += 1;
        self.stats.lin_vel_error_sum += ((v.x - cmd[0]) as f64).hypot((v.y - cmd[1]) as f64);
        self.stats.yaw_rate_error_sum += ((w.z - cmd[2]) as f64).abs();

        // feet air time: time since lift-off; counted at the touchdown
        let contacts = self.sim.foot_contacts();
        let mut air_reward = 0.0;
        for f in 0..NUM_FEET {
            let first_contact = contacts[f] && !self.feet_in_contact[f];
            if first_contact {
                air_reward += self.feet_air_time[f] - r.feet_air_time_threshold;
            }
            self.feet_air_time[f] = if contacts[f] { 0.0 } else { self.feet_air_time[f] + dt };
            self.feet_in_contact[f] = contacts[f];
        }
        if cmd[0].hypot(cmd[1]) <= 0.1 {
            air_reward = 0.0;
        }
        let tau = self.sim.substep_torques().last().copied().unwrap_or([0.0; NUM_JOINTS]);
        let lin_err = (cmd[0] - v.x).powi(2) + (cmd[1] - v.y).powi(2);
        let yaw_err = (cmd[2] - w.z).powi(2);
        let values = [
            r.track_lin_vel_xy_exp * (-lin_err / r.tracking_sigma).exp(),
            r.track_ang_vel_z_exp * (-yaw_err / r.tracking_sigma).exp(),
            r.lin_vel_z_l2 * v.z * v.z,
            r.ang_vel_xy_l2 * (w.x * w.x + w.y * w.y),
            r.dof_torques_l2 * tau.iter().map(|t| t * t).sum::<f32>(),
            r.dof_acc_l2 * qd.iter().zip(&self.last_qd).map(|(a, b)| ((a - b) / dt).powi(2)).sum::<f32>(),
            r.action_rate_l2 * a.iter().zip(&self.last_action).map(|(x, y)| (x - y) * (x - y)).sum::<f32>(),
            r.feet_air_time * air_reward,
            r.flat_orientation_l2 * (g.x * g.x + g.y * g.y),
            r.undesired_contacts * if self.sim.leg_contact() { 1.0 } else { 0.0 },
        ];
        let mut reward = 0.0;
        for (t, v) in terms.iter_mut().zip(values) {
            *t = v * dt;
            reward += *t;
        }
        self.last_action = a;
        self.last_qd = qd;

        let terminated = self.sim.base_contact() || g.z > 0.0;
        let truncated = !terminated && self.step_count >= self.max_steps;

        // commands and pushes
        self.command_timer -= dt;
        if self.command_timer <= 0.0 {
            self.resample_command();
        }
        if self.cfg.randomization.enabled && self.cfg.randomization.push_vel_xy > 0.0 {
            self.push_timer -= dt;
            if self.push_timer <= 0.0 {
                let p = self.cfg.randomization.push_vel_xy;
                let s = self.sim.base_state();
                let dv = Vector::new(self.rng.random_range(-p..p), self.rng.random_range(-p..p), 0.0);
                self.sim.set_base_velocity(s.lin_vel + dv, s.ang_vel);
                self.schedule_push();
            }
        }
        self.write_obs(obs);
        Step { reward, terminated, truncated, failed: false }
    }

    fn privileged_obs_into(&self, out: &mut [f32]) {
        self.clean_obs(&mut out[..OBS_DIM]);
        let forces = self.sim.foot_forces();
        let weight = self.mass() * 9.81;
        for f in 0..NUM_FEET {
            out[OBS_DIM + f] = if forces[f] > self.cfg.sim.contact_threshold { 1.0 } else { 0.0 };
            out[OBS_DIM + NUM_FEET + f] = forces[f] / weight;
        }
        out[OBS_DIM + 8] = self.friction;
        out[OBS_DIM + 9] = self.added_mass;
        out[OBS_DIM + 10] = self.sim.base_state().position.z;
    }
}
