//! The legged-robot environment every locomotion task runs on: [`LeggedEnv<T: Task>`].
//!
//! The shared env ([`LeggedCore`]) owns what all tasks have in common — the robot in its
//! rapier world with PD actuation, the terrain and the curriculum over its levels, velocity
//! commands, domain randomization, pushes, observation noise, the action history, episode
//! statistics, the standard terminations (trunk contact, flip, simulation failure, time-out)
//! and the privileged critic observation — and computes the common state once per step. A
//! [`Task`] supplies only what differs: its default config (terrain, commands, weights), the
//! spawn pose, its command or goal, extra observations, its named reward terms, extra
//! terminations and the curriculum outcome. Joint and foot counts come from the robot.
//!
//! Actor observation (`A` values), in this order:
//! `[v_base·2 (3), ω_base·0.25 (3), projected gravity (3), command·(2, 2, 0.25) (3),
//! q − q0 (nj), q̇·0.05 (nj), last K actions (K·nj, most recent first), task observations
//! (Task::obs_dim), height scan (nx·ny, when `height_scan.actor`)]`, noisy when
//! `observation_noise` is on, clipped to ±100. For the Go2 with K = 1 and no scan that is the
//! 48-value walk observation. With `obs_history = H` the actor observation is that row
//! followed by the `H` previous rows, most recent first. Privileged (critic) observation: the
//! same `A` values without noise (no history; of the task's values only the first `k` when
//! the task has a teacher observation, [`Task::teacher_task_obs`], so that a student's
//! critic reads no images), then foot contact states (nf), foot normal
//! forces / (m·g) (nf), ground friction (1),
//! trunk mass offset (1), base height above the terrain under it (1), the height scan when
//! `height_scan.critic` is on and the actor does not already see it, and last the wider
//! critic map when `height_scan.critic_map` is set.
//!
//! Rewards are named terms, each `weight · value · dt` (dt = the policy step), logged per
//! term; their sum is the reward.
//!
//! # Adding a task
//! One file: a struct implementing [`Task`] (with a `Params` struct for its `[env.task]`
//! table), a `type MyEnv = LeggedEnv<MyTask>;`, and an example. See `tasks/stand_up.rs` for a
//! task with its own rewards and no velocity commands, `tasks/stairs.rs` for one on terrain.

mod config;
mod eval;
mod hacking;
mod record;
mod rewards;
mod stats;
#[cfg(test)]
mod tests;

pub(crate) use config::check_ranges;
pub use config::{Commands, Curriculum, HeightScan, LeggedConfig, MapGrid, NoParams, Noise, Randomization, RewardWeights};
pub use eval::{EpisodeOutcome, LevelResult, evaluate_levels, level_envs, level_eval_config, max_height_with_success, run_episodes};
pub use hacking::{GaitTrace, HackingReport, HackingThresholds, TraceStep};
pub use record::{Samples, foot_names, gait_phase, record_states};
pub use rewards::{EXTRA_REGULARIZERS, STANDARD_TERMS, near_step_edge, standard_terms_and};
pub use stats::EpisodeStats;

use crate::envs::{Env, Mirror, ObsTerm, SignedPerm, Space, Step, state};
use crate::motion::MotionLibrary;
use crate::sim::terrain::TileGeometry;
use crate::sim::{BaseState, QuadrupedSim, SimStatus, Terrain};
use crate::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{Rotation, Vector};
use serde::Serialize;
use serde::de::DeserializeOwned;
use std::borrow::Cow;
use std::sync::Arc;

/// Where a task places the robot at a reset: base position on the ground plane (world frame,
/// m) and heading (rad). The base height follows from the terrain under the feet.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Spawn {
    /// World x of the base, m.
    pub x: f32,
    /// World y of the base, m.
    pub y: f32,
    /// Heading about world z, rad.
    pub yaw: f32,
}

/// How a finished episode moves the robot's terrain level.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LevelChange {
    /// One row harder (past the top: a random row).
    Up,
    /// Keep the row.
    Stay,
    /// One row easier (floored at 0).
    Down,
}

/// What a locomotion task adds to the shared [`LeggedCore`]. Every method but the reward
/// terms has a default that behaves like the walk task.
pub trait Task: Send + Sized {
    /// The task's own parameters (the `[env.task]` table).
    type Params: Clone + Default + PartialEq + std::fmt::Debug + Serialize + DeserializeOwned + Send + Sync;
    /// The task's name: run folders are `runs/<NAME>/…`.
    const NAME: &'static str;

    /// The full default config of the task (terrain, commands, reward weights, parameters).
    fn default_config() -> LeggedConfig<Self::Params>;
    /// Builds the task for a freshly built core; checks the parameters (errors name the field).
    fn new(core: &LeggedCore<Self::Params>) -> Result<Self>;
    /// Names of the reward terms, in the order [`Task::rewards`] writes them.
    fn reward_terms(&self) -> &'static [&'static str];
    /// Unweighted-by-dt values of the reward terms after a step (the env multiplies by dt).
    fn rewards(&mut self, core: &LeggedCore<Self::Params>, values: &mut [f32]);

    /// Number of task observations in the actor observation.
    fn obs_dim(&self) -> usize {
        0
    }
    /// Writes the task observations (noise-free).
    fn write_obs(&self, _core: &LeggedCore<Self::Params>, _out: &mut [f32]) {}
    /// Half-widths of the uniform noise added to the task observations when
    /// `observation_noise` is on (raw units, `out` has [`Task::obs_dim`] entries, all 0 by
    /// default).
    fn obs_noise_into(&self, _core: &LeggedCore<Self::Params>, _out: &mut [f32]) {}
    /// Name and meaning of the task observations (one [`ObsTerm`] in the env's layout).
    fn obs_note(&self) -> (&'static str, &'static str) {
        ("task_obs", "task-specific observations")
    }
    /// The left–right mirror of the task observations: entry `i` of the mirrored vector is
    /// `sign · obs[src]` for the `i`-th pair `(src, sign)`; `None` when the task has no mirror
    /// (then the env has none). The default covers tasks without observations of their own.
    fn mirror_obs(&self) -> Option<Vec<(usize, f32)>> {
        (self.obs_dim() == 0).then(Vec::new)
    }
    /// Starts an episode: resets the task's own state and says where the robot stands.
    fn reset(&mut self, core: &mut LeggedCore<Self::Params>) -> Spawn {
        core.default_spawn()
    }
    /// The reference frame the episode starts from, asked right after [`Task::reset`]: the
    /// robot takes its joint positions and velocities, base height, roll and pitch and base
    /// velocities under the spawn heading. `None` (the default): the attached AMP reference
    /// state initialization if any, else the default pose at rest.
    fn start_frame(&mut self, _core: &mut LeggedCore<Self::Params>) -> Option<crate::motion::Frame> {
        None
    }
    /// The joint positions this step's action is centred on (`q* = centre + action_scale·a`);
    /// `None` (the default): the default pose.
    fn action_centre(&self) -> Option<&[f32]> {
        None
    }
    /// The teacher (expert) observation for distillation: `Some(k)` makes the env's
    /// [`Env::teacher_obs_into`] the clean shared part, the first `k` task observations and
    /// then the height scan (the layout an expert trained on this task with the scan in its
    /// actor observation reads); `None` (the default): no teacher observation.
    fn teacher_task_obs(&self) -> Option<usize> {
        None
    }
    /// Which expert labels the env's current state (distillation; [`Env::expert_index`]).
    fn expert_index(&self, _core: &LeggedCore<Self::Params>) -> Option<usize> {
        None
    }
    /// Draws a new command (at reset and whenever the resampling timer runs out).
    fn resample_command(&mut self, core: &mut LeggedCore<Self::Params>) {
        core.sample_velocity_command();
    }
    /// Runs after the rewards of a step, before the termination checks (goals, timers).
    fn after_step(&mut self, _core: &mut LeggedCore<Self::Params>) {}
    /// Task terminations beyond trunk contact, flip and simulation failure.
    fn terminated(&self, _core: &LeggedCore<Self::Params>) -> bool {
        false
    }
    /// The curriculum's verdict on the episode that just ended.
    fn level_change(&self, core: &LeggedCore<Self::Params>) -> LevelChange {
        core.distance_level_change()
    }
    /// Names of the task's own metrics ([`Env::metric_names`], after `terrain_level`).
    fn metric_names(&self) -> &'static [&'static str] {
        &[]
    }
    /// Writes the current values of [`Task::metric_names`].
    fn metrics_into(&self, _core: &LeggedCore<Self::Params>, _out: &mut [f32]) {}
    /// The task's own dynamic state (whatever `reset`, `rewards` and `after_step` change),
    /// for [`Env::save_state`]; encode with [`crate::envs::state::encode`]. The default is
    /// no state: right only for tasks whose fields come from the config alone.
    fn save_state(&self) -> Result<Vec<u8>> {
        Ok(Vec::new())
    }
    /// Restores [`Task::save_state`]; on an error nothing may have changed.
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        if bytes.is_empty() {
            Ok(())
        } else {
            Err(Error::invalid("Task::load_state", format!("this task keeps no state, got {} bytes", bytes.len())))
        }
    }
}

/// The state every legged task shares; tasks read it (and draw from its RNG).
pub struct LeggedCore<P> {
    /// The configuration (shared part and the task's parameters).
    pub cfg: LeggedConfig<P>,
    /// The robot and its world.
    pub sim: QuadrupedSim,
    /// The env's random stream (re-seeded by `reset(Some(seed))`).
    pub rng: ChaCha8Rng,
    /// The env's index in its vector env (chooses its terrain column).
    pub index: usize,
    /// Policy step, s.
    pub policy_dt: f32,
    max_steps: usize,
    /// Policy steps since the reset.
    pub step_count: usize,
    /// The command `(vx m/s, vy m/s, yaw rate rad/s)`, base frame.
    pub command: [f32; 3],
    fixed_command: Option<[f32; 3]>,
    command_timer: f32,
    push_timer: f32,
    /// Ground friction of this episode.
    pub friction: f32,
    /// Mass added to the trunk this episode, kg.
    pub added_mass: f32,
    /// Joint count and foot count of the robot.
    pub nj: usize,
    pub nf: usize,
    /// The clipped action of the current step.
    pub action: Vec<f32>,
    /// The last K actions before this step, most recent first (`K·nj`).
    pub history: Vec<f32>,
    /// Joint velocities of the previous step, rad/s.
    pub last_qd: Vec<f32>,
    /// Time each foot has been in the air, s.
    pub feet_air_time: Vec<f32>,
    feet_in_contact: Vec<bool>,
    /// Feet that touched down in this step.
    pub first_contact: Vec<bool>,
    /// Air time of each foot just before its latest touchdown, s.
    pub touchdown_air_time: Vec<f32>,
    /// Feet in contact after this step.
    pub contacts: Vec<bool>,
    /// Foot normal forces after this step, N.
    pub forces: Vec<f32>,
    /// Foot (collider centre) positions after this step, world frame, m.
    pub feet_pos: Vec<Vector>,
    /// Base velocities (base frame) and projected gravity after this step.
    pub lin_vel: Vector,
    pub ang_vel: Vector,
    pub gravity: Vector,
    /// Statistics of the current episode.
    pub stats: EpisodeStats,
    /// Default joint pose, rad.
    pub default_pose: Vec<f32>,
    /// Base height above flat ground when standing in the default pose, m.
    pub stand_height: f32,
    mass: f32,
    noise_scale: Vec<f32>,
    /// Terrain level (row) of this env, and its column; `None` on flat terrain.
    pub level: Option<usize>,
    pub column: usize,
    /// Where the current episode started (world frame).
    pub origin: Vector,
    /// Whether the last step ended the episode by the task's rules (terminated or
    /// truncated): the episode the curriculum judges at the next reset. False after a step
    /// whose simulation failed (that episode ends with the `failed` flag and moves no level:
    /// a blown-up state says nothing of the policy).
    pub episode_ended: bool,
    /// The scaled height scan of the current state (empty when no observation uses it),
    /// computed once per step for both observations.
    scan: Vec<f32>,
    /// The `obs_history` past actor observations, most recent first (`H·D` values).
    obs_past: Vec<f32>,
    /// Reference state initialization: the motions and the probability that a reset starts
    /// from one of their frames.
    reference: Option<(Arc<MotionLibrary>, f32)>,
}

impl<P> LeggedCore<P> {
    /// The default spawn: the centre of the env's terrain tile (the origin on flat ground),
    /// heading uniform in [−π, π).
    pub fn default_spawn(&mut self) -> Spawn {
        let yaw = self.rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        let (x, y) = self.tile_centre();
        Spawn { x, y, yaw }
    }

    /// Centre of the env's current tile (world xy), `(0, 0)` on flat terrain.
    pub fn tile_centre(&self) -> (f32, f32) {
        match self.level.and_then(|l| self.sim.terrain().tile(l, self.column)) {
            Some(t) => (t.origin.x, t.origin.y),
            None => (0.0, 0.0),
        }
    }

    /// The resolved geometry of the env's current tile (`None` on flat terrain).
    pub fn tile_geometry(&self) -> Option<&TileGeometry> {
        self.level.and_then(|l| self.sim.terrain().tile(l, self.column)).map(|t| &t.geometry)
    }

    /// Draws a velocity command from `cfg.commands` and the time until the next one.
    pub fn sample_velocity_command(&mut self) {
        let (lo, hi) = self.cfg.commands.resampling_time_range;
        self.command_timer = if hi > lo { self.rng.random_range(lo..hi) } else { lo };
        if let Some(c) = self.fixed_command {
            self.command = c;
            return;
        }
        let c = &self.cfg.commands;
        let draw = |rng: &mut ChaCha8Rng, (lo, hi): (f32, f32)| if hi > lo { rng.random_range(lo..hi) } else { lo };
        let mut cmd = [draw(&mut self.rng, c.lin_vel_x), draw(&mut self.rng, c.lin_vel_y), draw(&mut self.rng, c.ang_vel_z)];
        if cmd[0].hypot(cmd[1]) < c.min_lin_vel_xy {
            (cmd[0], cmd[1]) = (0.0, 0.0);
        }
        let stand = self.rng.random::<f32>() < c.rel_standing_envs;
        if !stand && c.rel_corner_envs > 0.0 && self.rng.random::<f32>() < c.rel_corner_envs {
            // one of ten extremes: the eight corners (bits of `k` pick the ends) or, for
            // k = 8, 9, a turn at either end of the yaw range with the planar velocity at its
            // value nearest zero (a turn in place when the ranges hold zero)
            let k = self.rng.random_range(0..10u32);
            let ranges = [c.lin_vel_x, c.lin_vel_y, c.ang_vel_z];
            let end = |(lo, hi): (f32, f32), high: bool| if high { hi } else { lo };
            let nearest_zero = |(lo, hi): (f32, f32)| 0.0f32.clamp(lo, hi);
            cmd = if k < 8 {
                std::array::from_fn(|i| end(ranges[i], k >> i & 1 == 1))
            } else {
                [nearest_zero(c.lin_vel_x), nearest_zero(c.lin_vel_y), end(c.ang_vel_z, k == 9)]
            };
        }
        self.command = if stand { [0.0; 3] } else { cmd };
    }

    /// Whether the command is held fixed (evaluation).
    pub fn fixed_command(&self) -> Option<[f32; 3]> {
        self.fixed_command
    }

    /// Total robot mass including the randomized trunk offset, kg.
    pub fn mass(&self) -> f32 {
        self.mass + self.added_mass
    }

    /// Base height above the terrain directly under it, m.
    pub fn base_height(&self) -> f32 {
        let p = self.sim.base_state().position;
        p.z - self.sim.terrain().height(p.x, p.y)
    }

    /// Horizontal distance of the base from where the episode started, m.
    pub fn distance_from_origin(&self) -> f32 {
        let p = self.sim.base_state().position;
        (p.x - self.origin.x).hypot(p.y - self.origin.y)
    }

    /// legged_gym's rule: up after walking farther than half a tile from the spawn point,
    /// down after covering less than half the distance the commands asked for over a full
    /// episode (the episode's mean commanded speed × its full length).
    pub fn distance_level_change(&self) -> LevelChange {
        let d = self.distance_from_origin();
        let half_tile = match self.sim.config().terrain {
            Terrain::Grid(ref g) => 0.5 * g.tile_length.min(g.tile_width),
            _ => f32::INFINITY,
        };
        let mean_speed = self.stats.commanded_distance / self.stats.time.max(1e-9);
        let asked = mean_speed as f32 * self.cfg.episode_length_s;
        if d > half_tile {
            LevelChange::Up
        } else if d < 0.5 * asked {
            LevelChange::Down
        } else {
            LevelChange::Stay
        }
    }

    /// Episode done flags for the standard terminations: trunk contact or a flip.
    pub fn fell(&self) -> bool {
        self.sim.base_contact() || self.gravity.z > 0.0
    }

    fn schedule_push(&mut self) {
        let (lo, hi) = self.cfg.randomization.push_interval_s;
        self.push_timer = if hi > lo { self.rng.random_range(lo..hi) } else { lo };
    }

    fn num_terrain_rows(&self) -> usize {
        self.sim.terrain().rows()
    }

    fn move_level(&mut self, change: LevelChange) {
        let rows = self.num_terrain_rows();
        let Some(level) = self.level else { return };
        if !self.cfg.curriculum.enabled || rows == 0 {
            return;
        }
        self.level = Some(match change {
            LevelChange::Up if level + 1 >= rows => self.rng.random_range(0..rows),
            LevelChange::Up => level + 1,
            LevelChange::Down => level.saturating_sub(1),
            LevelChange::Stay => level,
        });
    }

    /// Base height at which the robot in its default pose stands at `(x, y)` with yaw `yaw`:
    /// its feet 1 cm above the highest terrain point under any foot or the base.
    pub fn spawn_height(&self, x: f32, y: f32, yaw: f32) -> f32 {
        let (s, c) = yaw.sin_cos();
        let mut top = self.sim.terrain().height(x, y);
        for f in self.sim.robot().feet_positions(&self.default_pose) {
            let (fx, fy) = (x + c * f[0] - s * f[1], y + s * f[0] + c * f[1]);
            top = top.max(self.sim.terrain().height(fx, fy));
        }
        top + (self.stand_height - self.sim.terrain().height(0.0, 0.0)) + 0.01
    }

    /// Puts the robot at `base` in its default pose, joints at rest, without starting a new
    /// episode (scripted states for tests and demonstrations); the per-step state (contacts,
    /// velocities, gravity) is read afresh.
    pub fn place(&mut self, base: BaseState) {
        let q0 = self.default_pose.clone();
        self.sim.reset(base, &q0, &[]);
        self.refresh();
        self.update_scan();
    }

    /// Recomputes the scaled height scan of the current state (`clip(base_z − offset − h)·scale`).
    fn update_scan(&mut self) {
        if self.scan.is_empty() {
            return;
        }
        let hs = &self.cfg.height_scan;
        let mut scan = std::mem::take(&mut self.scan);
        self.scaled_map_into(hs.nx, hs.ny, hs.step, &mut scan);
        self.scan = scan;
    }

    /// The `nx × ny` grid of terrain heights `step` m apart around the base (index `i·ny + j`,
    /// `i` along the heading), scaled like the height scan: `clip(base_z − offset − h)·scale`.
    fn scaled_map_into(&self, nx: usize, ny: usize, step: f32, out: &mut [f32]) {
        let hs = &self.cfg.height_scan;
        self.sim.height_scan_into(nx, ny, step, out);
        let z = self.sim.base_state().position.z;
        for o in out.iter_mut() {
            *o = (z - hs.offset - *o).clamp(-hs.clip, hs.clip) * hs.scale;
        }
    }

    /// The AMP observation of the current state (AMP_for_hardware's layout, `2·nj + 3·nf + 7`
    /// values, 43 for the Go2): joint positions (rad) | foot frames in the base frame by
    /// forward kinematics (m, 3 per foot, leg order) | base linear velocity (base frame, m/s) | base angular velocity
    /// (base frame, rad/s) | joint velocities (rad/s) | base height above the ground at the
    /// episode's start (m; on flat ground the height above the ground, on stairs it rises as
    /// the robot climbs, as in a climbing clip whose ground starts at 0). Noise-free; equals
    /// `motion::Frame::amp_obs_into` of the same state.
    pub fn amp_obs_into(&self, out: &mut [f32]) {
        let (nj, nf) = (self.nj, self.nf);
        let base = self.sim.base_state();
        let q = self.sim.joint_pos();
        out[..nj].copy_from_slice(q);
        // the foot frames by forward kinematics, as the clips define them (the foot sphere
        // of a URDF may sit a few mm off its frame)
        for (f, p) in self.sim.robot().feet_positions(q).iter().enumerate() {
            out[nj + 3 * f..nj + 3 * f + 3].copy_from_slice(p);
        }
        let k = nj + 3 * nf;
        out[k..k + 3].copy_from_slice(&[self.lin_vel.x, self.lin_vel.y, self.lin_vel.z]);
        out[k + 3..k + 6].copy_from_slice(&[self.ang_vel.x, self.ang_vel.y, self.ang_vel.z]);
        out[k + 6..k + 6 + nj].copy_from_slice(self.sim.joint_vel());
        out[k + 6 + nj] = base.position.z - self.sim.terrain().height(self.origin.x, self.origin.y);
    }

    /// Reads contacts, forces, base velocities and gravity from the sim.
    fn refresh(&mut self) {
        self.sim.foot_forces_into(&mut self.forces);
        let thr = self.cfg.sim.contact_threshold;
        for (k, &f) in self.contacts.iter_mut().zip(&self.forces) {
            *k = f > thr;
        }
        self.lin_vel = self.sim.base_lin_vel();
        self.ang_vel = self.sim.base_ang_vel();
        self.gravity = self.sim.projected_gravity();
        self.sim.feet_pos_world_into(&mut self.feet_pos);
    }

    /// Writes the noise-free actor observation (see the module docs for the layout), except
    /// the task observations, which [`LeggedEnv`] writes into `obs[task_range]`.
    fn clean_obs(&self, obs: &mut [f32]) {
        let v = self.sim.base_lin_vel().to_array();
        let w = self.sim.base_ang_vel().to_array();
        let g = self.sim.projected_gravity().to_array();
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
        let nj = self.nj;
        let (q, qd) = (self.sim.joint_pos(), self.sim.joint_vel());
        for j in 0..nj {
            obs[12 + j] = q[j] - self.default_pose[j];
            obs[12 + nj + j] = qd[j] * 0.05;
        }
        let h = 12 + 2 * nj;
        obs[h..h + self.history.len()].copy_from_slice(&self.history);
        if self.cfg.height_scan.actor {
            let start = obs.len() - self.scan.len();
            obs[start..].copy_from_slice(&self.scan);
        }
    }
}

/// A legged robot running task `T`. One robot in one rapier world.
pub struct LeggedEnv<T: Task> {
    core: LeggedCore<T::Params>,
    task: T,
    /// Size of the actor observation: the current row and its `obs_history` past rows.
    obs_dim: usize,
    /// Size of one row of the actor observation (the selected values of the full one).
    row_dim: usize,
    /// Size of the full actor observation (the layout of the module docs).
    full_dim: usize,
    priv_dim: usize,
    /// `cfg.actor_obs` as indices into the full observation, ascending; `None`: all of it.
    select: Option<Vec<usize>>,
    /// The full observation before the selection (used only with `select`).
    full_obs: Vec<f32>,
    /// The clean full observation behind the teacher's head ([`Self::teacher_head_into`]),
    /// kept to avoid an allocation per call (those calls have `&self`).
    head_buf: std::cell::RefCell<Vec<f32>>,
    /// Range of the task observations inside the actor observation.
    task_range: std::ops::Range<usize>,
    /// `terrain_level` (on grid terrain), then the task's metrics.
    metric_names: Vec<&'static str>,
}

impl<T: Task> LeggedEnv<T> {
    /// Builds env 0 of a vector env (see [`LeggedEnv::with_index`]).
    pub fn new(cfg: LeggedConfig<T::Params>) -> Result<Self> {
        Self::with_index(cfg, 0)
    }

    /// Builds the world of env `index` of a vector env: on grid terrain it holds column
    /// `index mod cols` (all its levels), and the env's starting level is drawn from a stream
    /// derived from the terrain seed and `index`. Errors name the config field at fault.
    pub fn with_index(mut cfg: LeggedConfig<T::Params>, index: usize) -> Result<Self> {
        config::validate(&cfg)?;
        let mut column = 0;
        let mut level = None;
        if let Terrain::Grid(g) = &mut cfg.sim.terrain {
            column = g.column.unwrap_or(index % g.cols.max(1));
            g.column = Some(column);
            let top = g.rows.saturating_sub(1).min(cfg.curriculum.max_init_level);
            let mut r = ChaCha8Rng::seed_from_u64(crate::envs::derive_seed(g.seed, index as u64));
            level = Some(if cfg.curriculum.enabled { r.random_range(0..=top) } else { top });
        }
        let sim = QuadrupedSim::new(cfg.sim.clone(), 0)?;
        let policy_dt = cfg.sim.dt * cfg.sim.decimation as f32;
        let max_steps = (cfg.episode_length_s / policy_dt).round().max(1.0) as usize;
        let default_pose = sim.default_pose();
        let stand_height = sim.standing_height(&default_pose);
        let mass = sim.total_mass();
        let (nj, nf) = (sim.num_joints(), sim.num_feet());
        let hist = cfg.action_history * nj;
        let scan_len = if cfg.height_scan.actor || cfg.height_scan.critic { cfg.height_scan.len() } else { 0 };
        let mut core = LeggedCore {
            sim,
            rng: ChaCha8Rng::seed_from_u64(0),
            index,
            policy_dt,
            max_steps,
            step_count: 0,
            command: [0.0; 3],
            fixed_command: None,
            command_timer: 0.0,
            push_timer: 0.0,
            friction: 1.0,
            added_mass: 0.0,
            nj,
            nf,
            action: vec![0.0; nj],
            history: vec![0.0; hist],
            last_qd: vec![0.0; nj],
            feet_air_time: vec![0.0; nf],
            feet_in_contact: vec![true; nf],
            first_contact: vec![false; nf],
            touchdown_air_time: vec![0.0; nf],
            contacts: vec![false; nf],
            forces: vec![0.0; nf],
            feet_pos: vec![Vector::ZERO; nf],
            lin_vel: Vector::ZERO,
            ang_vel: Vector::ZERO,
            gravity: Vector::new(0.0, 0.0, -1.0),
            stats: EpisodeStats::default(),
            default_pose,
            stand_height,
            mass,
            noise_scale: Vec::new(),
            level,
            column,
            origin: Vector::ZERO,
            reference: None,
            episode_ended: false,
            scan: vec![0.0; scan_len],
            obs_past: Vec::new(),
            cfg,
        };
        let task = T::new(&core)?;
        let base = 12 + 2 * nj + hist;
        let task_range = base..base + task.obs_dim();
        let obs_dim = task_range.end + if core.cfg.height_scan.actor { scan_len } else { 0 };
        let critic_scan = if core.cfg.height_scan.critic && !core.cfg.height_scan.actor { scan_len } else { 0 };
        // with a teacher observation (a student's config), the critic's head is the teacher's: no images
        let critic_map = core.cfg.height_scan.critic_map.map_or(0, |m| m.len());
        let priv_dim = task.teacher_task_obs().map_or(obs_dim, |k| task_range.start + k) + 2 * nf + 3 + critic_scan + critic_map;
        let full_dim = obs_dim;
        let n = &core.cfg.noise;
        let mut noise_scale = vec![0.0; obs_dim];
        noise_scale[0..3].fill(n.lin_vel * 2.0);
        noise_scale[3..6].fill(n.ang_vel * 0.25);
        noise_scale[6..9].fill(n.gravity);
        noise_scale[12..12 + nj].fill(n.joint_pos);
        noise_scale[12 + nj..12 + 2 * nj].fill(n.joint_vel * 0.05);
        if core.cfg.height_scan.actor {
            noise_scale[task_range.end..].fill(n.height_scan * core.cfg.height_scan.scale);
        }
        task.obs_noise_into(&core, &mut noise_scale[task_range.clone()]);
        core.noise_scale = noise_scale;
        let metric_names = core.level.map(|_| "terrain_level").into_iter().chain(task.metric_names().iter().copied()).collect();
        let mut env = LeggedEnv {
            core,
            task,
            obs_dim,
            row_dim: obs_dim,
            full_dim,
            priv_dim,
            select: None,
            full_obs: Vec::new(),
            head_buf: std::cell::RefCell::new(Vec::new()),
            task_range,
            metric_names,
        };
        if !env.core.cfg.actor_obs.is_empty() {
            let select = select_features(&env.full_terms(), &env.core.cfg.actor_obs)?;
            env.row_dim = select.len();
            env.full_obs = vec![0.0; full_dim];
            env.select = Some(select);
        }
        let past = env.core.cfg.obs_history;
        env.obs_dim = env.row_dim * (past + 1);
        env.core.obs_past = vec![0.0; env.row_dim * past];
        let mut obs = vec![0.0; env.obs_dim];
        env.reset_into(Some(0), &mut obs);
        Ok(env)
    }

    pub fn config(&self) -> &LeggedConfig<T::Params> {
        &self.core.cfg
    }
    /// The shared state (for evaluation and inspection).
    pub fn core(&self) -> &LeggedCore<T::Params> {
        &self.core
    }
    /// Mutable shared state (tests, scripted evaluations).
    pub fn core_mut(&mut self) -> &mut LeggedCore<T::Params> {
        &mut self.core
    }
    pub fn task(&self) -> &T {
        &self.task
    }
    /// Mutable task (scripted evaluations: e.g. the beam task's perception in the loop).
    pub fn task_mut(&mut self) -> &mut T {
        &mut self.task
    }
    /// The simulation, for rendering and inspection.
    pub fn sim(&self) -> &QuadrupedSim {
        &self.core.sim
    }
    /// The current command `(vx, vy, yaw rate)`.
    pub fn command(&self) -> [f32; 3] {
        self.core.command
    }
    /// Reference state initialization (AMP): with probability `probability` a reset starts
    /// from a random frame of `motions` — its joint positions and velocities, its base height
    /// above the terrain, roll and pitch, and its base velocities (base frame) — at the task's
    /// spawn point and heading; otherwise from the default pose at rest. Errors when the
    /// motions' joint or foot counts differ from the robot's or the probability is outside
    /// [0, 1].
    pub fn set_reference_motion(&mut self, motions: Arc<MotionLibrary>, probability: f32) -> Result<()> {
        let c = &self.core;
        let clip = motions.clips().first().ok_or_else(|| Error::invalid("set_reference_motion", "no clips"))?;
        if clip.num_joints() != c.nj || clip.num_feet() != c.nf {
            return Err(Error::invalid(
                "set_reference_motion",
                format!("motions have {} joints and {} feet, the robot {} and {}", clip.num_joints(), clip.num_feet(), c.nj, c.nf),
            ));
        }
        if !(0.0..=1.0).contains(&probability) {
            return Err(Error::Config { field: "amp.reference_state_init".into(), msg: format!("must lie in [0, 1], got {probability}") });
        }
        self.core.reference = (probability > 0.0).then_some((motions, probability));
        Ok(())
    }
    /// Holds the command fixed (evaluation sweeps); `None` returns to the task's sampling.
    pub fn set_fixed_command(&mut self, cmd: Option<[f32; 3]>) {
        self.core.fixed_command = cmd;
        if let Some(c) = cmd {
            self.core.command = c;
        }
    }
    /// Puts the env on terrain level `level` (clamped to the rows) for the next reset; no-op
    /// on flat terrain.
    pub fn set_level(&mut self, level: usize) {
        let rows = self.core.num_terrain_rows();
        if self.core.level.is_some() && rows > 0 {
            self.core.level = Some(level.min(rows - 1));
        }
    }
    /// Statistics of the current episode so far.
    pub fn stats(&self) -> EpisodeStats {
        self.core.stats
    }
    /// Total robot mass including the randomized trunk offset, kg.
    pub fn mass(&self) -> f32 {
        self.core.mass()
    }

    /// The full observation's layout (see [`Env::observation_terms`]).
    fn full_terms(&self) -> Vec<ObsTerm> {
        let c = &self.core;
        let nj = c.nj;
        let xyz = ["x", "y", "z"];
        let joints: Vec<&str> = c.sim.robot().joints.iter().map(|j| j.name.as_str()).collect();
        let mut t = vec![
            ObsTerm::new("base_lin_vel", 0, 3, 2.0, "base linear velocity, base frame, m/s").labelled(xyz),
            ObsTerm::new("base_ang_vel", 3, 3, 0.25, "base angular velocity, base frame, rad/s").labelled(xyz),
            ObsTerm::new("projected_gravity", 6, 3, 1.0, "unit gravity direction (0, 0, -1) in the base frame").labelled(xyz),
            ObsTerm {
                scale: vec![2.0, 2.0, 0.25],
                ..ObsTerm::new("velocity_commands", 9, 3, 1.0, "command vx, vy (m/s, base frame), yaw rate (rad/s)")
                    .labelled(["vx", "vy", "wz"])
            },
            ObsTerm::new("joint_pos_rel", 12, nj, 1.0, "joint position minus the default pose, rad, joint order").labelled(&joints),
            ObsTerm::new("joint_vel", 12 + nj, nj, 0.05, "joint velocity, rad/s, joint order").labelled(&joints),
        ];
        if !c.history.is_empty() {
            let k = c.history.len() / nj;
            let labels: Vec<String> =
                (1..=k).flat_map(|b| joints.iter().map(move |j| if k == 1 { j.to_string() } else { format!("t-{b}:{j}") })).collect();
            t.push(
                ObsTerm::new("last_action", 12 + 2 * nj, c.history.len(), 1.0, "previous clipped actions, most recent first")
                    .labelled(labels),
            );
        }
        if !self.task_range.is_empty() {
            let (name, note) = self.task.obs_note();
            t.push(ObsTerm::new(name, self.task_range.start, self.task_range.len(), 1.0, note));
        }
        if c.cfg.height_scan.actor {
            let hs = &c.cfg.height_scan;
            let note = format!(
                "clip(base_z - {} - h, ±{}) over a {}×{} grid of terrain heights h, {} m apart, centred on the base, yaw-aligned, index i·{} + j with i along the heading",
                hs.offset, hs.clip, hs.nx, hs.ny, hs.step, hs.ny
            );
            t.push(ObsTerm { note, ..ObsTerm::new("height_scan", self.task_range.end, hs.len(), hs.scale, "") });
        }
        t
    }

    /// The actor observation: the selected values of [`Self::write_full_obs`], then the
    /// past rows (after a reset, `fresh`, every past row is this first one); the current row
    /// then becomes the most recent past row.
    fn write_obs(&mut self, obs: &mut [f32], fresh: bool) {
        let (row, rest) = obs.split_at_mut(self.row_dim);
        match self.select.take() {
            None => self.write_full_obs(row),
            Some(select) => {
                let mut full = std::mem::take(&mut self.full_obs);
                self.write_full_obs(&mut full);
                for (o, &i) in row.iter_mut().zip(&select) {
                    *o = full[i];
                }
                self.full_obs = full;
                self.select = Some(select);
            }
        }
        let past = &mut self.core.obs_past;
        if past.is_empty() {
            return;
        }
        if fresh {
            past.chunks_exact_mut(row.len()).for_each(|p| p.copy_from_slice(row));
        }
        rest.copy_from_slice(past);
        // the next step's past: this row and all but the oldest past row, i.e. obs[..H·D]
        let n = past.len();
        past.copy_from_slice(&obs[..n]);
    }

    /// The full actor observation: clean, plus uniform noise of half-width `noise_scale`
    /// (raw-unit noise times the observation scale) when enabled.
    /// The head of the teacher observation — the clean shared part and the task's first `k`
    /// values ([`Task::teacher_task_obs`]) — into `out[..head]`, clipped to ±100; returns
    /// `head`. The privileged observation of a student's config starts with it too.
    fn teacher_head_into(&self, k: usize, out: &mut [f32]) -> usize {
        let head = self.task_range.start + k;
        let mut full = self.head_buf.borrow_mut();
        full.resize(self.full_dim, 0.0);
        self.core.clean_obs(&mut full);
        self.task.write_obs(&self.core, &mut full[self.task_range.clone()]);
        out[..head].copy_from_slice(&full[..head]);
        out[..head].iter_mut().for_each(|o| *o = o.clamp(-100.0, 100.0));
        head
    }

    fn write_full_obs(&mut self, obs: &mut [f32]) {
        self.core.update_scan();
        self.core.clean_obs(obs);
        self.task.write_obs(&self.core, &mut obs[self.task_range.clone()]);
        obs.iter_mut().for_each(|o| *o = o.clamp(-100.0, 100.0));
        if self.core.cfg.observation_noise {
            let c = &mut self.core;
            for (o, &a) in obs.iter_mut().zip(&c.noise_scale) {
                if a > 0.0 {
                    *o = (*o + c.rng.random_range(-a..a)).clamp(-100.0, 100.0);
                }
            }
        }
    }
}

/// The dynamic part of a [`LeggedCore`], as [`Env::save_state`] writes it (borrowing the
/// core) and `load_state` reads it (owned); the rest comes from the config.
#[derive(Serialize, serde::Deserialize)]
struct CoreState<'a> {
    sim: Vec<u8>,
    rng: Cow<'a, ChaCha8Rng>,
    step_count: usize,
    command: [f32; 3],
    fixed_command: Option<[f32; 3]>,
    command_timer: f32,
    push_timer: f32,
    friction: f32,
    added_mass: f32,
    action: Cow<'a, [f32]>,
    history: Cow<'a, [f32]>,
    last_qd: Cow<'a, [f32]>,
    feet_air_time: Cow<'a, [f32]>,
    feet_in_contact: Cow<'a, [bool]>,
    first_contact: Cow<'a, [bool]>,
    touchdown_air_time: Cow<'a, [f32]>,
    contacts: Cow<'a, [bool]>,
    forces: Cow<'a, [f32]>,
    feet_pos: Cow<'a, [Vector]>,
    lin_vel: Vector,
    ang_vel: Vector,
    gravity: Vector,
    stats: EpisodeStats,
    level: Option<usize>,
    origin: Vector,
    episode_ended: bool,
    scan: Cow<'a, [f32]>,
    obs_past: Cow<'a, [f32]>,
}

impl<T: Task> Env for LeggedEnv<T> {
    fn observation_space(&self) -> Space {
        Space::uniform(self.obs_dim, -100.0, 100.0)
    }
    /// The layout of the module docs, term by term (the velocity command's scale is
    /// `(2, 2, 0.25)`; `last_action` holds the clipped actions, most recent first); with
    /// `actor_obs`, the selected values, a term per run of consecutive values of one full
    /// term, labelled as in the full layout (so their feature names are the selected ones).
    fn observation_terms(&self) -> Vec<ObsTerm> {
        let full = self.full_terms();
        let mut terms = match &self.select {
            None => full,
            Some(select) => restrict_terms(&full, select),
        };
        let past = self.core.cfg.obs_history;
        if past > 0 {
            let names = crate::envs::feature_names(&terms);
            let labels: Vec<String> = (1..=past).flat_map(|k| names.iter().map(move |n| format!("t-{k}:{n}"))).collect();
            let scale: Vec<f32> = (0..past).flat_map(|_| terms.iter().flat_map(|t| t.scale.iter().copied())).collect();
            let offset: Vec<f32> = (0..past).flat_map(|_| terms.iter().flat_map(|t| t.offset.iter().copied())).collect();
            terms.push(ObsTerm {
                scale,
                offset,
                ..ObsTerm::new(
                    "obs_history",
                    self.row_dim,
                    past * self.row_dim,
                    1.0,
                    "the actor observation of the previous steps, most recent first, as the actor saw it (after a reset: the first one)",
                )
                .labelled(labels)
            });
        }
        terms
    }
    fn action_space(&self) -> Space {
        Space::uniform(self.core.nj, -self.core.cfg.clip_actions, self.core.cfg.clip_actions)
    }
    fn privileged_space(&self) -> Option<Space> {
        Some(Space::uniform(self.priv_dim, -f32::INFINITY, f32::INFINITY))
    }
    fn teacher_space(&self) -> Option<Space> {
        let k = self.task.teacher_task_obs()?;
        Some(Space::uniform(self.task_range.start + k + self.core.scan.len(), -100.0, 100.0))
    }
    /// The clean shared part, the task's first `k` values and the height scan (see
    /// [`Task::teacher_task_obs`]), clipped to ±100 like the actor's.
    fn teacher_obs_into(&self, out: &mut [f32]) {
        let Some(k) = self.task.teacher_task_obs() else { return };
        let head = self.teacher_head_into(k, out);
        out[head..].copy_from_slice(&self.core.scan);
        out[head..].iter_mut().for_each(|o| *o = o.clamp(-100.0, 100.0));
    }
    fn expert_index(&self) -> Option<usize> {
        self.task.expert_index(&self.core)
    }
    /// Reflection in the base's x–z plane: `v_y`, `ω_x`, `ω_z`, `g_y`, the commanded `v_y`
    /// and yaw rate change sign; joints (positions, velocities, past actions, the action)
    /// map to their mirror joints with [`crate::sim::Robot::mirror`]'s signs; feet (contacts
    /// and forces) to their mirror feet; scan rows `j ↦ ny − 1 − j`; the task's entries by
    /// [`Task::mirror_obs`]. Errors when the robot is not symmetric or the task has no mirror.
    fn mirror(&self) -> Result<Mirror> {
        let c = &self.core;
        let (nj, nf) = (c.nj, c.nf);
        let rm = c.sim.robot().mirror()?;
        let joints: Vec<(usize, f32)> = rm.joint_partner.iter().zip(&rm.joint_sign).map(|(&k, &s)| (k, s)).collect();
        let hs = &c.cfg.height_scan;
        // a grid of len points, ny across: row j ↦ ny − 1 − j
        let flip = |len: usize, ny: usize| -> Vec<(usize, f32)> { (0..len).map(|k| (k / ny * ny + ny - 1 - k % ny, 1.0)).collect() };
        let scan = flip(hs.len(), hs.ny);
        let task = self
            .task
            .mirror_obs()
            .ok_or_else(|| Error::Unsupported(format!("task `{}` defines no mirror of its observations", T::NAME)))?;
        if task.len() != self.task_range.len() {
            return Err(Error::invalid(
                "mirror",
                format!("task `{}` mirrors {} of its {} observations", T::NAME, task.len(), self.task_range.len()),
            ));
        }
        let mut obs = SignedPerm::identity(self.full_dim);
        let polar = [(0, 1.0), (1, -1.0), (2, 1.0)]; // a vector: y flips
        obs.set(0, &polar); // base linear velocity
        obs.set(3, &[(0, -1.0), (1, 1.0), (2, -1.0)]); // angular velocity: x and z flip
        obs.set(6, &polar); // projected gravity
        obs.set(9, &[(0, 1.0), (1, -1.0), (2, -1.0)]); // command vx, vy, yaw rate
        for b in 0..(2 * nj + c.history.len()) / nj {
            obs.set(12 + b * nj, &joints);
        }
        obs.set(self.task_range.start, &task);
        if hs.actor {
            obs.set(self.task_range.end, &scan);
        }
        let a = self.full_dim;
        let mut privileged = SignedPerm::identity(self.priv_dim);
        privileged.src[..a].copy_from_slice(&obs.src);
        privileged.sign[..a].copy_from_slice(&obs.sign);
        let feet: Vec<(usize, f32)> = rm.foot_partner.iter().map(|&f| (f, 1.0)).collect();
        privileged.set(a, &feet);
        privileged.set(a + nf, &feet);
        let critic_scan = if hs.critic && !hs.actor { hs.len() } else { 0 };
        if critic_scan > 0 {
            privileged.set(a + 2 * nf + 3, &scan);
        }
        if let Some(m) = hs.critic_map {
            privileged.set(a + 2 * nf + 3 + critic_scan, &flip(m.len(), m.ny));
        }
        let mut action = SignedPerm::identity(nj);
        action.set(0, &joints);
        obs.check(a, "observation mirror")?;
        if let Some(select) = &self.select {
            obs = restrict_mirror(&obs, select, &self.full_terms())?;
        }
        // past rows mirror as the current one
        let d = self.row_dim;
        for k in 1..=self.core.cfg.obs_history {
            let shifted: Vec<usize> = obs.src[..d].iter().map(|&i| i + k * d).collect();
            obs.src.extend(shifted);
            obs.sign.extend_from_within(..d);
        }
        obs.check(self.obs_dim, "observation mirror")?;
        privileged.check(self.priv_dim, "privileged observation mirror")?;
        action.check(nj, "action mirror")?;
        Ok(Mirror { obs, privileged: Some(privileged), action })
    }
    fn reward_terms(&self) -> &[&'static str] {
        self.task.reward_terms()
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.core.max_steps)
    }
    fn metric_names(&self) -> &[&'static str] {
        &self.metric_names
    }
    fn metrics_into(&self, out: &mut [f32]) {
        let k = match (self.core.level, out.first_mut()) {
            (Some(l), Some(o)) => {
                *o = l as f32;
                1
            }
            _ => 0,
        };
        self.task.metrics_into(&self.core, &mut out[k..]);
    }
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        let c = &self.core;
        let core = CoreState {
            sim: c.sim.save_state()?,
            rng: Cow::Borrowed(&c.rng),
            step_count: c.step_count,
            command: c.command,
            fixed_command: c.fixed_command,
            command_timer: c.command_timer,
            push_timer: c.push_timer,
            friction: c.friction,
            added_mass: c.added_mass,
            action: Cow::Borrowed(&c.action),
            history: Cow::Borrowed(&c.history),
            last_qd: Cow::Borrowed(&c.last_qd),
            feet_air_time: Cow::Borrowed(&c.feet_air_time),
            feet_in_contact: Cow::Borrowed(&c.feet_in_contact),
            first_contact: Cow::Borrowed(&c.first_contact),
            touchdown_air_time: Cow::Borrowed(&c.touchdown_air_time),
            contacts: Cow::Borrowed(&c.contacts),
            forces: Cow::Borrowed(&c.forces),
            feet_pos: Cow::Borrowed(&c.feet_pos),
            lin_vel: c.lin_vel,
            ang_vel: c.ang_vel,
            gravity: c.gravity,
            stats: c.stats,
            level: c.level,
            origin: c.origin,
            episode_ended: c.episode_ended,
            scan: Cow::Borrowed(&c.scan),
            obs_past: Cow::Borrowed(&c.obs_past),
        };
        state::encode(&(core, self.task.save_state()?)).map(Some)
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let (s, task): (CoreState, Vec<u8>) = state::decode(bytes, T::NAME)?;
        let c = &self.core;
        let (nj, nf) = (c.nj, c.nf);
        let lens_ok = s.action.len() == nj
            && s.history.len() == c.history.len()
            && s.last_qd.len() == nj
            && [s.feet_air_time.len(), s.touchdown_air_time.len(), s.forces.len(), s.feet_pos.len()].iter().all(|&l| l == nf)
            && [s.feet_in_contact.len(), s.first_contact.len(), s.contacts.len()].iter().all(|&l| l == nf)
            && s.scan.len() == c.scan.len()
            && s.obs_past.len() == c.obs_past.len()
            && s.level.is_some() == c.level.is_some()
            && s.level.is_none_or(|l| l < c.num_terrain_rows());
        if !lens_ok {
            return Err(Error::invalid(
                "LeggedEnv::load_state",
                format!(
                    "the state is of another {} config (joints, feet, action or observation history, height scan or terrain rows differ)",
                    T::NAME
                ),
            ));
        }
        // nothing changes on an error: the task checks its bytes first, and is put back if
        // the world's state is rejected
        let task_before = self.task.save_state()?;
        self.task.load_state(&task)?;
        let c = &mut self.core;
        if let Err(e) = c.sim.load_state(&s.sim) {
            self.task.load_state(&task_before)?;
            return Err(e);
        }
        c.rng = s.rng.into_owned();
        c.step_count = s.step_count;
        c.command = s.command;
        c.fixed_command = s.fixed_command;
        c.command_timer = s.command_timer;
        c.push_timer = s.push_timer;
        c.friction = s.friction;
        c.added_mass = s.added_mass;
        c.action = s.action.into_owned();
        c.history = s.history.into_owned();
        c.last_qd = s.last_qd.into_owned();
        c.feet_air_time = s.feet_air_time.into_owned();
        c.feet_in_contact = s.feet_in_contact.into_owned();
        c.first_contact = s.first_contact.into_owned();
        c.touchdown_air_time = s.touchdown_air_time.into_owned();
        c.contacts = s.contacts.into_owned();
        c.forces = s.forces.into_owned();
        c.feet_pos = s.feet_pos.into_owned();
        c.lin_vel = s.lin_vel;
        c.ang_vel = s.ang_vel;
        c.gravity = s.gravity;
        c.stats = s.stats;
        c.level = s.level;
        c.origin = s.origin;
        c.episode_ended = s.episode_ended;
        c.scan = s.scan.into_owned();
        c.obs_past = s.obs_past.into_owned();
        Ok(())
    }
    fn amp_obs_dim(&self) -> usize {
        crate::motion::amp_obs_dim(self.core.nj, self.core.nf)
    }
    fn amp_obs_into(&self, out: &mut [f32]) {
        self.core.amp_obs_into(out);
    }
    fn control_dt(&self) -> Option<f64> {
        Some(self.core.policy_dt as f64)
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        let c = &mut self.core;
        if let Some(s) = seed {
            c.rng = ChaCha8Rng::seed_from_u64(s);
        }
        if c.episode_ended && c.level.is_some() {
            let change = self.task.level_change(c);
            c.move_level(change);
        }
        c.episode_ended = false;
        let dr = &c.cfg.randomization;
        if dr.enabled {
            let (lo, hi) = dr.friction_range;
            c.friction = if hi > lo { c.rng.random_range(lo..hi) } else { lo };
            let (lo, hi) = dr.added_mass_range;
            c.added_mass = if hi > lo { c.rng.random_range(lo..hi) } else { lo };
        } else {
            c.friction = c.cfg.sim.friction;
            c.added_mass = 0.0;
        }
        c.sim.set_friction(c.friction);
        c.sim.set_base_mass_offset(c.added_mass);
        let spawn = self.task.reset(c);
        let z = c.spawn_height(spawn.x, spawn.y, spawn.yaw);
        let base = BaseState {
            position: Vector::new(spawn.x, spawn.y, z),
            orientation: Rotation::from_rotation_z(spawn.yaw),
            lin_vel: Vector::ZERO,
            ang_vel: Vector::ZERO,
        };
        c.origin = base.position;
        let reference = match self.task.start_frame(c) {
            Some(f) => Some(f),
            None => match &c.reference {
                Some((lib, p)) if c.rng.random::<f32>() < *p => Some(lib.sample_frame(&mut c.rng)),
                _ => None,
            },
        };
        match reference {
            None => {
                let q0 = c.default_pose.clone();
                c.sim.reset(base, &q0, &[]);
            }
            Some(f) => {
                // the frame's roll and pitch under the spawn heading
                let [x, y, z, w] = f.base_quat;
                let q = Rotation::from_xyzw(x, y, z, w).normalize();
                let fwd = q * Vector::X;
                let frame_yaw = fwd.y.atan2(fwd.x);
                let rot = Rotation::from_rotation_z(spawn.yaw - frame_yaw) * q;
                let ground = c.sim.terrain().height(spawn.x, spawn.y);
                let lin = Vector::from(f.base_lin_vel);
                let ang = Vector::from(f.base_ang_vel);
                let b = BaseState {
                    position: Vector::new(spawn.x, spawn.y, ground + f.base_pos[2]),
                    orientation: rot,
                    lin_vel: rot * lin,
                    ang_vel: rot * ang,
                };
                c.origin = b.position;
                c.sim.reset(b, &f.joint_pos, &f.joint_vel);
            }
        }
        c.step_count = 0;
        c.action.fill(0.0);
        c.history.fill(0.0);
        let qd = c.sim.joint_vel().to_vec();
        c.last_qd.copy_from_slice(&qd);
        c.feet_air_time.fill(0.0);
        c.feet_in_contact.fill(true);
        c.first_contact.fill(false);
        c.touchdown_air_time.fill(0.0);
        c.refresh();
        c.stats = EpisodeStats::default();
        self.task.resample_command(c);
        c.schedule_push();
        self.write_obs(obs, true);
    }

    fn step_into(&mut self, action: &[f32], obs: &mut [f32], terms: &mut [f32]) -> Step {
        let c = &mut self.core;
        let clip = c.cfg.clip_actions;
        for (d, &s) in c.action.iter_mut().zip(action) {
            *d = s.clamp(-clip, clip);
        }
        let before = c.sim.base_state().position;
        let status = match self.task.action_centre() {
            Some(centre) => c.sim.step_action_about(centre, &c.action),
            None => c.sim.step_action(&c.action),
        }
        .clone();
        c.step_count += 1;
        if let SimStatus::Failed(_) = status {
            obs.iter_mut().for_each(|o| *o = 0.0);
            terms.iter_mut().for_each(|t| *t = 0.0);
            c.episode_ended = false; // no level change from a blown-up state
            return Step { reward: 0.0, terminated: true, truncated: false, failed: true };
        }
        let dt = c.policy_dt;
        c.refresh(); // contacts, forces, feet, velocities, gravity after the step
        let (v, w, cmd) = (c.lin_vel, c.ang_vel, c.command);
        // mechanical work over the substeps, distance, tracking errors
        let sub_dt = c.cfg.sim.dt as f64;
        for (tau, qd_s) in c.sim.substep_torques().zip(c.sim.substep_joint_vel()) {
            c.stats.positive_work += tau.iter().zip(qd_s).map(|(t, q)| ((t * q) as f64).max(0.0)).sum::<f64>() * sub_dt;
        }
        let after = c.sim.base_state().position;
        c.stats.distance += ((after.x - before.x) as f64).hypot((after.y - before.y) as f64);
        c.stats.time += dt as f64;
        c.stats.steps += 1;
        c.stats.lin_vel_error_sum += ((v.x - cmd[0]) as f64).hypot((v.y - cmd[1]) as f64);
        c.stats.yaw_rate_error_sum += ((w.z - cmd[2]) as f64).abs();
        c.stats.commanded_distance += (cmd[0].hypot(cmd[1]) * dt) as f64;
        // feet air time (time since lift-off, read at the touchdown)
        for f in 0..c.nf {
            let on = c.contacts[f];
            c.first_contact[f] = on && !c.feet_in_contact[f];
            if c.first_contact[f] {
                c.touchdown_air_time[f] = c.feet_air_time[f];
            }
            c.feet_air_time[f] = if on { 0.0 } else { c.feet_air_time[f] + dt };
            c.feet_in_contact[f] = on;
        }
        self.task.rewards(&self.core, terms);
        let c = &mut self.core;
        let mut reward = 0.0;
        for t in terms.iter_mut() {
            *t *= dt;
            reward += *t;
        }
        let nj = c.nj;
        let keep = c.history.len() - nj;
        c.history.copy_within(0..keep, nj);
        c.history[..nj].copy_from_slice(&c.action);
        c.last_qd.copy_from_slice(c.sim.joint_vel());
        self.task.after_step(&mut self.core);
        let c = &mut self.core;
        let terminated = c.fell() || self.task.terminated(c);
        let truncated = !terminated && c.step_count >= c.max_steps;
        c.episode_ended = terminated || truncated;

        // commands and pushes
        c.command_timer -= dt;
        if c.command_timer <= 0.0 {
            self.task.resample_command(c);
        }
        if c.cfg.randomization.enabled && c.cfg.randomization.push_vel_xy > 0.0 {
            c.push_timer -= dt;
            if c.push_timer <= 0.0 {
                let p = c.cfg.randomization.push_vel_xy;
                let s = c.sim.base_state();
                let dv = Vector::new(c.rng.random_range(-p..p), c.rng.random_range(-p..p), 0.0);
                c.sim.set_base_velocity(s.lin_vel + dv, s.ang_vel);
                c.schedule_push();
            }
        }
        self.write_obs(obs, false);
        Step { reward, terminated, truncated, failed: false }
    }

    fn privileged_obs_into(&self, out: &mut [f32]) {
        let c = &self.core;
        let a = match self.task.teacher_task_obs() {
            None => {
                c.clean_obs(&mut out[..self.full_dim]);
                self.task.write_obs(c, &mut out[self.task_range.clone()]);
                out[..self.full_dim].iter_mut().for_each(|o| *o = o.clamp(-100.0, 100.0));
                self.full_dim
            }
            // the student's images stay out
            Some(k) => self.teacher_head_into(k, out),
        };
        let weight = c.mass() * 9.81;
        let nf = c.nf;
        for f in 0..nf {
            out[a + f] = if c.forces[f] > c.cfg.sim.contact_threshold { 1.0 } else { 0.0 };
            out[a + nf + f] = c.forces[f] / weight;
        }
        out[a + 2 * nf] = c.friction;
        out[a + 2 * nf + 1] = c.added_mass;
        out[a + 2 * nf + 2] = c.base_height();
        let mut end = a + 2 * nf + 3;
        if c.cfg.height_scan.critic && !c.cfg.height_scan.actor {
            out[end..end + c.scan.len()].copy_from_slice(&c.scan);
            end += c.scan.len();
        }
        if let Some(m) = c.cfg.height_scan.critic_map {
            c.scaled_map_into(m.nx, m.ny, m.step, &mut out[end..end + m.len()]);
        }
    }
}

/// The indices (into the full observation of `terms`) of the feature names `wanted`,
/// ascending; errors name an unknown or repeated name.
fn select_features(terms: &[ObsTerm], wanted: &[String]) -> Result<Vec<usize>> {
    let names = crate::envs::feature_names(terms);
    let mut out = Vec::with_capacity(wanted.len());
    for w in wanted {
        let i = names.iter().position(|n| n == w).ok_or_else(|| {
            // examples from the same term when it exists, else from the start of the layout
            let term = format!("{}.", w.split('.').next().unwrap_or(w));
            let same: Vec<&String> = names.iter().filter(|n| n.starts_with(&term)).take(4).collect();
            let near = if same.is_empty() { names.iter().take(4).collect() } else { same };
            Error::Config { field: "actor_obs".into(), msg: format!("no observation value `{w}` (names are `term.label`, e.g. {near:?})") }
        })?;
        if out.contains(&i) {
            return Err(Error::Config { field: "actor_obs".into(), msg: format!("`{w}` is listed twice") });
        }
        out.push(i);
    }
    out.sort_unstable();
    Ok(out)
}

/// The layout of the values `select` (ascending indices) of the full layout `terms`: one
/// term per run of consecutive values of one full term, with the full term's labels (its
/// indices when it has none), scales and offsets.
fn restrict_terms(terms: &[ObsTerm], select: &[usize]) -> Vec<ObsTerm> {
    let mut out: Vec<ObsTerm> = Vec::new();
    let mut last: Option<(usize, usize)> = None; // (term, full index) of the previous value
    for (pos, &i) in select.iter().enumerate() {
        let Some(ti) = terms.iter().position(|t| (t.start..t.start + t.len).contains(&i)) else { continue };
        let t = &terms[ti];
        let k = i - t.start;
        let label = t.labels.get(k).cloned().unwrap_or_else(|| k.to_string());
        match (last, out.last_mut()) {
            (Some((lt, li)), Some(o)) if lt == ti && li + 1 == i => {
                o.len += 1;
                o.scale.push(t.scale[k]);
                o.offset.push(t.offset[k]);
                o.labels.push(label);
            }
            _ => out.push(ObsTerm {
                name: t.name.clone(),
                start: pos,
                len: 1,
                scale: vec![t.scale[k]],
                offset: vec![t.offset[k]],
                note: t.note.clone(),
                labels: vec![label],
            }),
        }
        last = Some((ti, i));
    }
    out
}

/// The mirror `full` of the full observation restricted to the values `select`: errors when
/// a selected value's mirror image is not selected (naming both).
fn restrict_mirror(full: &SignedPerm, select: &[usize], terms: &[ObsTerm]) -> Result<SignedPerm> {
    let names = crate::envs::feature_names(terms);
    let mut out = SignedPerm::identity(select.len());
    for (pos, &i) in select.iter().enumerate() {
        let src = full.src[i];
        let at = select.binary_search(&src).map_err(|_| {
            Error::Unsupported(format!(
                "actor_obs is not closed under the mirror: `{}` is selected, its mirror image `{}` is not",
                names[i], names[src]
            ))
        })?;
        out.src[pos] = at;
        out.sign[pos] = full.sign[i];
    }
    out.check(select.len(), "observation mirror")?;
    Ok(out)
}
