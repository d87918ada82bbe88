//! Parkour (parkour-multi-expert-distillation.md): reach a goal across one obstacle course.
//!
//! Terrain: a grid of [`Course`] tiles (`sim::terrain::parkour`): columns are skills, rows
//! difficulty levels. An episode starts on a course's start platform (1 m into the tile,
//! facing +x with up to `spawn_yaw_noise` of heading error and `spawn_y_noise` of lateral
//! offset) and its target is the goal point 1 m before the tile's end, heading +x
//! (`r*`, `ψ* = 0`), to be reached before the episode ends (`t*` = the time left).
//!
//! Observations (table 3 of the paper, expert column): the shared proprioception, then the
//! task's five values `[r*_x, r*_y (base frame, m, clipped to ±10), sin(ψ* − ψ), cos(ψ* − ψ),
//! t* / T]` (`T` the episode length), then the elevation map (the shared height scan,
//! 2 m × 1 m: 21 × 11 points 0.1 m apart, in the actor and the critic). The command slot of
//! the proprioception carries a velocity command toward the target (between
//! `approach_min_speed` and `approach_speed` outside the target radius, decaying to zero
//! inside it; the box task's scheme), so the standard tracking terms guide the
//! experts; the paper's experts have their own, unpublished rewards.
//!
//! Rewards: the ten standard terms, then the fourteen of the paper's table 2 by name
//! ([`ParkourRewards`], weights in `[env.task.rewards]`). [`Parkour::default_config`] is the
//! expert recipe: standard terms + `track_position`, `track_heading`, `dont_wait`,
//! `stand_at_target`, `collision`; [`ParkourRewards::fine_tune`] is table 2 as printed.
//!
//! Success (`$L` of table 1 held at the episode's end, or reached and held for
//! `hold_s`): base within 0.25 m of the target and heading within 0.5 rad. Curriculum: up a
//! row after a success, down after a fall (trunk contact, a flip or the pit) or after covering
//! less than half the course, else (a time-out past half way) stay, so a fall past half way
//! no longer holds a level the robot cannot cross.
//! `standing_episodes` of the episodes (training only) have the start as their target.

use super::beam::perception::CameraMount;
use crate::envs::legged::{
    Commands, Curriculum, LeggedConfig, LeggedCore, LeggedEnv, LevelChange, LevelResult, RewardWeights, Spawn, Task, level_envs,
    level_eval_config, standard_terms_and,
};
use crate::sim::terrain::{Course, Skill, TerrainGrid, TileGeometry, TileKind, TileSpec};
use crate::sim::{DepthDegradation, Terrain};
use crate::{Error, Result};
use rand::Rng;
use rapier3d::prelude::Vector;
use serde::{Deserialize, Serialize};
use std::cell::RefCell;

/// Weights of the paper's table 2 terms (each multiplied by dt like every term). Values are
/// per step before the weight:
/// - `track_position`: `1(t* < 1 s)·(1 − 0.5‖r_xy − r*_xy‖)`
/// - `track_heading`: `1(t* < 1 s)·(1 − 0.5|ψ − ψ*|)`
/// - `joint_vel`: `‖q̇‖²`; `torque`: `‖τ‖²`
/// - `joint_vel_limit`: `Σ max(|q̇_i| − q̇_lim,i, 0)`; `torque_limit`: `Σ max(|τ_i| − τ_lim,i, 0)`
///   (URDF limits × `soft_limit`)
/// - `base_acc`: `‖v̇‖² + 0.02‖ω̇‖²` (world frame, finite differences over the policy step)
/// - `feet_acc`: `Σ_f ‖v̇_f‖`; `action_rate`: `‖q*_t − q*_{t−1}‖²` (joint targets, rad)
/// - `feet_force`: `Σ_f max(F_f − 700·m/50 kg, 0)²` (the paper's 700 N is for a 50 kg ANYmal;
///   scaled by the robot's mass)
/// - `dont_wait`: `1(‖v_b‖ < 0.2)` while the target is not reached
/// - `stand_at_target`: `$L·‖q − q_d‖`; `collision`: 1 while a thigh or calf touches
/// - `termination`: 1 on a terminating step (flip, trunk contact, a fall into a pit)
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParkourRewards {
    pub track_position: f32,
    pub track_heading: f32,
    pub joint_vel: f32,
    pub torque: f32,
    pub joint_vel_limit: f32,
    pub torque_limit: f32,
    pub base_acc: f32,
    pub feet_acc: f32,
    pub action_rate: f32,
    pub feet_force: f32,
    pub dont_wait: f32,
    pub stand_at_target: f32,
    pub collision: f32,
    pub termination: f32,
    /// Share of the URDF limits at which the limit terms start. Default 0.9.
    pub soft_limit: f32,
}

/// Names of the table-2 terms, in [`ParkourRewards`]' order.
pub const TABLE2_TERMS: [&str; 14] = [
    "track_position",
    "track_heading",
    "joint_vel",
    "torque",
    "joint_vel_limit",
    "torque_limit",
    "base_acc",
    "feet_acc",
    "action_rate",
    "feet_force",
    "dont_wait",
    "stand_at_target",
    "collision",
    "termination",
];

/// Reward terms: the ten standard ones, then [`TABLE2_TERMS`].
pub const PARKOUR_TERMS: [&str; 24] = standard_terms_and(TABLE2_TERMS);

impl ParkourRewards {
    /// Table 2 as printed.
    pub fn fine_tune() -> Self {
        ParkourRewards {
            track_position: 10.0,
            track_heading: 5.0,
            joint_vel: -1e-3,
            torque: -1e-5,
            joint_vel_limit: -1.0,
            torque_limit: -0.2,
            base_acc: -1e-3,
            feet_acc: -2e-3,
            action_rate: -1e-2,
            feet_force: -1e-5,
            dont_wait: -1.0,
            stand_at_target: -0.5,
            collision: -1.0,
            termination: -2e3,
            soft_limit: 0.9,
        }
    }
}

impl Default for ParkourRewards {
    /// The expert recipe's table-2 part: the goal terms at table 2's weights, `dont_wait` and
    /// `stand_at_target` and `collision` as printed; the regularizers off (the standard terms
    /// regularize) and the termination penalty at −100, 2 per fall at 50 Hz against ≈ 20 for
    /// a whole episode (table 2's −2e3, 40 per fall, makes a policy that learns from scratch
    /// refuse every obstacle; without any, the walk expert fell at most goals).
    fn default() -> Self {
        ParkourRewards {
            joint_vel: 0.0,
            torque: 0.0,
            joint_vel_limit: 0.0,
            torque_limit: 0.0,
            base_acc: 0.0,
            feet_acc: 0.0,
            action_rate: 0.0,
            feet_force: 0.0,
            termination: -100.0,
            ..ParkourRewards::fine_tune()
        }
    }
}

/// Parameters of the parkour task (`[env.task]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParkourParams {
    /// Largest commanded speed toward the target, m/s. Default 1.0.
    pub approach_speed: f32,
    /// Smallest commanded speed toward the target while outside `reach_radius`, m/s (inside
    /// it the command decays with the distance). Default 0.5: a policy trained on the usual
    /// command ranges stands still below ≈ 0.3 m/s, and the walk expert stalled 0.26–0.36 m
    /// short of the target under a command of `min(approach_speed, distance)`.
    pub approach_min_speed: f32,
    /// Largest lateral offset of the start from the course's centre line, m. Default 0.2.
    pub spawn_y_noise: f32,
    /// Largest heading error at the start, rad. Default 0.3.
    pub spawn_yaw_noise: f32,
    /// Target radius (table 1's `$L`), m. Default 0.25.
    pub reach_radius: f32,
    /// Heading tolerance at the target, rad. Default 0.5.
    pub heading_tolerance: f32,
    /// Time at the target that counts as a success before the episode ends, s. Default 1.
    pub hold_s: f32,
    /// A base this far below the ground level (0) on a course with a pit has fallen in and
    /// ends the episode, m. Default 0.2.
    pub pit_fall_depth: f32,
    /// Share of the episodes whose target is the start itself (heading +x): the robot learns
    /// to stand and turn in place, which it must do at every goal. These episodes leave the
    /// curriculum level as it is. Default 0.1; the evaluation uses none.
    pub standing_episodes: f32,
    /// The table-2 weights.
    pub rewards: ParkourRewards,
    /// The student's depth cameras (distillation): when set, the task observation is the
    /// goal followed by the cameras' images, the actor gets no height scan (the critic keeps
    /// it) and the env gives the expert's observation as its teacher observation. Default
    /// none (the expert observation).
    pub student: Option<StudentCameras>,
}

/// The student's depth cameras: `mounts` on the base, each rendering `width × height`
/// range images (m along the ray, up to `far`; no return reads 0 after degradation) through
/// `sim::camera`, degraded by `degradation`, refreshed every `update_every` policy steps (the
/// images in between are the last rendered ones; extreme-parkour refreshes at 10 Hz).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StudentCameras {
    pub mounts: Vec<CameraMount>,
    pub width: usize,
    pub height: usize,
    /// Vertical field of view, degrees (the RealSense D435's depth stream: ≈ 58).
    pub fov_y_deg: f32,
    pub far: f32,
    pub update_every: usize,
    pub degradation: DepthDegradation,
}

impl Default for StudentCameras {
    /// Four cameras like the paper's four D435s: front and back looking 30° down, left and
    /// right looking 45° down; 24 × 16 pixels each, 2 m range, refreshed every 5 steps (10 Hz).
    fn default() -> Self {
        let m =
            |name: &str, offset: [f32; 3], yaw: f32, pitch: f32| CameraMount { name: name.into(), offset, yaw, pitch: pitch.to_radians() };
        let half_pi = std::f32::consts::FRAC_PI_2;
        StudentCameras {
            mounts: vec![
                m("front", [0.345, 0.0, 0.02], 0.0, 30.0),
                m("back", [-0.25, 0.0, 0.02], std::f32::consts::PI, 30.0),
                m("left", [0.05, 0.12, 0.03], half_pi, 45.0),
                m("right", [0.05, -0.12, 0.03], -half_pi, 45.0),
            ],
            width: 24,
            height: 16,
            fov_y_deg: 58.0,
            far: 2.0,
            update_every: 5,
            degradation: DepthDegradation::default(),
        }
    }
}

impl StudentCameras {
    /// Values of all images: `mounts · height · width`.
    pub fn len(&self) -> usize {
        self.mounts.len() * self.width * self.height
    }
    /// Whether there are no pixels.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    /// Renders and degrades every camera of `sim`'s current state into `out` (`len()` values,
    /// camera-major, each row-major); `seed` fixes the degradation.
    pub fn render_into(&self, sim: &crate::sim::QuadrupedSim, seed: u64, out: &mut [f32]) {
        let px = self.width * self.height;
        let scene = crate::sim::Scene::new(sim);
        let t = sim.time() as f32;
        for (k, m) in self.mounts.iter().enumerate() {
            let cam = m.camera(sim, self.fov_y_deg, self.width, self.height);
            let img = &mut out[k * px..(k + 1) * px];
            scene.shade_rows(&cam, self.far, img, |_, _, _, h| h.distance.min(self.far));
            self.degradation.apply(img, self.width, self.height, t, crate::envs::derive_seed(seed, k as u64));
            img.iter_mut().for_each(|d| *d = d.clamp(0.0, self.far));
        }
    }
}

impl Default for ParkourParams {
    fn default() -> Self {
        ParkourParams {
            approach_speed: 1.0,
            approach_min_speed: 0.5,
            spawn_y_noise: 0.2,
            spawn_yaw_noise: 0.3,
            reach_radius: 0.25,
            heading_tolerance: 0.5,
            hold_s: 1.0,
            pit_fall_depth: 0.2,
            standing_episodes: 0.1,
            rewards: ParkourRewards::default(),
            student: None,
        }
    }
}

/// The parkour environment.
pub type ParkourEnv = LeggedEnv<Parkour>;
/// Its configuration.
pub type ParkourConfig = LeggedConfig<ParkourParams>;

/// The task's dynamic state (saved with the env).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
struct State {
    /// The target (world x, y, m) and heading (rad).
    goal: [f32; 3],
    /// Where the course starts (world x, m) and its length to the goal, m.
    start_x: f32,
    course: f32,
    /// Time at the target without interruption, s.
    held: f32,
    succeeded: bool,
    /// Farthest progress along the course, m.
    progress: f32,
    /// Previous base velocities (world) and foot velocities (world), for the accelerations.
    prev_lin: [f32; 3],
    prev_ang: [f32; 3],
    prev_feet: Vec<[f32; 3]>,
    /// Previous joint targets, rad.
    prev_targets: Vec<f32>,
    /// Seed of this episode's depth degradation.
    image_seed: u64,
    /// A standing episode: the target is the start.
    standing: bool,
}

/// The last rendered student images and the policy step they show (`usize::MAX`: none).
#[derive(Clone, Debug, Serialize, Deserialize)]
struct Images {
    step: usize,
    seed: u64,
    pixels: Vec<f32>,
}

/// The parkour task.
pub struct Parkour {
    s: State,
    feet_vel: Vec<Vector>,
    /// Rendered in `write_obs` (which has `&self`) when due, so held in a cell; saved with
    /// the task state so that a resumed env shows the same images.
    images: RefCell<Images>,
}

/// A parkour terrain of `rows` levels with one column per skill (each skill's default course),
/// tiles `length × 4` m.
pub fn parkour_terrain(rows: usize, skills: &[Skill], length: f32) -> TerrainGrid {
    TerrainGrid {
        rows,
        cols: skills.len(),
        tile_length: length,
        tile_width: 4.0,
        tiles: skills.iter().map(|s| TileSpec { kind: TileKind::Parkour(s.default_course()), proportion: 1.0 }).collect(),
        border: 3.0,
        ..TerrainGrid::default()
    }
}

/// `c` as the student's config: `cams` on the base, the height scan in the critic only (the
/// teacher observation reads it too), nothing else changed.
pub fn with_student(mut c: ParkourConfig, cams: StudentCameras) -> ParkourConfig {
    c.task.student = Some(cams);
    c.height_scan.actor = false;
    c.height_scan.critic = true;
    c
}

/// The course geometry of the env's tile.
fn course_of(core: &LeggedCore<ParkourParams>) -> Option<(Skill, f32, Vector, Vector, f32)> {
    match core.tile_geometry() {
        Some(&TileGeometry::Course { skill, value, start, goal, depth }) => Some((skill, value, start, goal, depth)),
        _ => None,
    }
}

fn wrap(a: f32) -> f32 {
    let t = std::f32::consts::TAU;
    (a + std::f32::consts::PI).rem_euclid(t) - std::f32::consts::PI
}

impl Parkour {
    /// Whether this episode has had a success so far.
    pub fn succeeded(&self) -> bool {
        self.s.succeeded
    }
    /// Time the robot has been at the target without interruption, s.
    pub fn held(&self) -> f32 {
        self.s.held
    }
    /// Farthest progress along the course (x from the start toward the goal), m.
    pub fn progress(&self) -> f32 {
        self.s.progress
    }
    /// The target `(x, y, heading)`, world frame.
    pub fn goal(&self) -> [f32; 3] {
        self.s.goal
    }
    /// The skill of the env's current course.
    pub fn skill(core: &LeggedCore<ParkourParams>) -> Option<Skill> {
        course_of(core).map(|c| c.0)
    }

    /// Target offset in the base frame `(x, y)`, heading error `ψ* − ψ`, distance.
    fn relative(&self, core: &LeggedCore<ParkourParams>) -> (f32, f32, f32, f32) {
        let b = core.sim.base_state();
        let d = b.orientation.inverse() * Vector::new(self.s.goal[0] - b.position.x, self.s.goal[1] - b.position.y, 0.0);
        let fwd = b.orientation * Vector::X;
        let yaw = fwd.y.atan2(fwd.x);
        let dist = (self.s.goal[0] - b.position.x).hypot(self.s.goal[1] - b.position.y);
        (d.x, d.y, wrap(self.s.goal[2] - yaw), dist)
    }

    /// Table 1's `$L`: within the radius and the heading tolerance.
    fn at_target(&self, core: &LeggedCore<ParkourParams>) -> bool {
        let (_, _, dpsi, dist) = self.relative(core);
        dist < core.cfg.task.reach_radius && dpsi.abs() < core.cfg.task.heading_tolerance
    }

    fn time_left(core: &LeggedCore<ParkourParams>) -> f32 {
        (core.cfg.episode_length_s - core.step_count as f32 * core.policy_dt).max(0.0)
    }

    fn update_command(&self, core: &mut LeggedCore<ParkourParams>) {
        if core.fixed_command().is_some() {
            return;
        }
        let (dx, dy, dpsi, dist) = self.relative(core);
        let p = &core.cfg.task;
        let speed = if dist > p.reach_radius {
            dist.clamp(p.approach_min_speed.min(p.approach_speed), p.approach_speed)
        } else {
            dist.min(p.approach_speed)
        };
        core.command = if dist < 0.5 * core.cfg.task.reach_radius {
            [0.0, 0.0, dpsi.clamp(-1.0, 1.0)]
        } else {
            // steer toward the target while far, toward the target heading when near
            let yaw = if dist > 0.5 { dy.atan2(dx) } else { dpsi };
            [speed * dx / dist, speed * dy / dist, yaw.clamp(-1.0, 1.0)]
        };
    }

    fn table2(&mut self, core: &LeggedCore<ParkourParams>, out: &mut [f32]) {
        let w = &core.cfg.task.rewards;
        let t_left = Self::time_left(core);
        let (_, _, dpsi, dist) = self.relative(core);
        let last = if t_left < 1.0 { 1.0 } else { 0.0 };
        let robot = core.sim.robot();
        let qd = core.sim.joint_vel();
        let tau = core.sim.last_torques();
        let (mut qd2, mut tau2, mut qd_over, mut tau_over) = (0.0, 0.0, 0.0, 0.0);
        for (k, j) in robot.joints.iter().enumerate() {
            qd2 += qd[k] * qd[k];
            tau2 += tau[k] * tau[k];
            qd_over += (qd[k].abs() - w.soft_limit * j.velocity_limit).max(0.0);
            tau_over += (tau[k].abs() - w.soft_limit * j.torque_limit).max(0.0);
        }
        let b = core.sim.base_state();
        let (lin, ang) = (b.orientation * core.lin_vel, b.orientation * core.ang_vel);
        let dt = core.policy_dt;
        let acc = |now: Vector, prev: [f32; 3]| (now - Vector::from(prev)) / dt;
        let base_acc = acc(lin, self.s.prev_lin).length_squared() + 0.02 * acc(ang, self.s.prev_ang).length_squared();
        core.sim.feet_vel_world_into(&mut self.feet_vel);
        let feet_acc: f32 = self.feet_vel.iter().zip(&self.s.prev_feet).map(|(v, p)| acc(*v, *p).length()).sum();
        let targets = core.sim.targets();
        let rate: f32 = targets.iter().zip(&self.s.prev_targets).map(|(a, b)| (a - b) * (a - b)).sum();
        let f_max = 700.0 * core.mass() / 50.0;
        let force: f32 = core.forces.iter().map(|f| (f - f_max).max(0.0).powi(2)).sum();
        let at = self.at_target(core);
        let q = core.sim.joint_pos();
        let dev: f32 = q.iter().zip(&core.default_pose).map(|(a, b)| (a - b) * (a - b)).sum::<f32>().sqrt();
        let values = [
            w.track_position * last * (1.0 - 0.5 * dist),
            w.track_heading * last * (1.0 - 0.5 * dpsi.abs()),
            w.joint_vel * qd2,
            w.torque * tau2,
            w.joint_vel_limit * qd_over,
            w.torque_limit * tau_over,
            w.base_acc * base_acc,
            w.feet_acc * feet_acc,
            w.action_rate * rate,
            w.feet_force * force,
            w.dont_wait * if !at && core.lin_vel.length() < 0.2 { 1.0 } else { 0.0 },
            w.stand_at_target * if at { dev } else { 0.0 },
            w.collision * if core.sim.leg_contact() { 1.0 } else { 0.0 },
            w.termination * if self.falls(core) { 1.0 } else { 0.0 },
        ];
        out[..values.len()].copy_from_slice(&values);
        self.s.prev_lin = lin.into();
        self.s.prev_ang = ang.into();
        for (p, v) in self.s.prev_feet.iter_mut().zip(&self.feet_vel) {
            *p = (*v).into();
        }
        self.s.prev_targets.clear();
        self.s.prev_targets.extend_from_slice(targets);
    }

    /// The terminations this task pays for: the shared fall and a fall into a pit.
    fn falls(&self, core: &LeggedCore<ParkourParams>) -> bool {
        core.fell() || self.in_pit(core)
    }

    fn in_pit(&self, core: &LeggedCore<ParkourParams>) -> bool {
        match course_of(core) {
            Some((_, _, _, _, depth)) if depth > 0.0 => core.sim.base_state().position.z < -core.cfg.task.pit_fall_depth,
            _ => false,
        }
    }
}

impl Task for Parkour {
    type Params = ParkourParams;
    const NAME: &'static str = "parkour";

    fn default_config() -> ParkourConfig {
        let mut c = ParkourConfig {
            episode_length_s: 10.0,
            commands: Commands { resampling_time_range: (0.5, 0.5), rel_corner_envs: 0.0, ..Commands::default() },
            rewards: RewardWeights { feet_air_time: 0.1, flat_orientation_l2: 0.0, feet_step_edge: -1.0, ..RewardWeights::default() },
            curriculum: Curriculum { enabled: true, max_init_level: 3 },
            ..ParkourConfig::default()
        };
        c.sim.terrain = Terrain::Grid(parkour_terrain(10, &Skill::EXPERTS, 8.0));
        c.sim.max_penetration = 0.6;
        c.height_scan.actor = true;
        c.height_scan.critic = true;
        c.height_scan.nx = 21;
        c.height_scan.ny = 11;
        c
    }

    fn new(core: &LeggedCore<ParkourParams>) -> Result<Self> {
        let p = &core.cfg.task;
        let bad = |field: &str, msg: String| Err(Error::Config { field: field.into(), msg });
        for (field, v) in [
            ("task.approach_speed", p.approach_speed),
            ("task.approach_min_speed", p.approach_min_speed),
            ("task.spawn_y_noise", p.spawn_y_noise),
            ("task.spawn_yaw_noise", p.spawn_yaw_noise),
            ("task.pit_fall_depth", p.pit_fall_depth),
            ("task.standing_episodes", p.standing_episodes),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(field, format!("must be finite and ≥ 0, got {v}"));
            }
        }
        for (field, v) in
            [("task.reach_radius", p.reach_radius), ("task.heading_tolerance", p.heading_tolerance), ("task.hold_s", p.hold_s)]
        {
            if !(v.is_finite() && v > 0.0) {
                return bad(field, format!("must be finite and > 0, got {v}"));
            }
        }
        if p.standing_episodes > 1.0 {
            return bad("task.standing_episodes", format!("is a share, at most 1, got {}", p.standing_episodes));
        }
        if !(p.rewards.soft_limit > 0.0 && p.rewards.soft_limit <= 1.0) {
            return bad("task.rewards.soft_limit", format!("must lie in (0, 1], got {}", p.rewards.soft_limit));
        }
        match &core.cfg.sim.terrain {
            Terrain::Grid(g) if g.tiles.iter().all(|t| matches!(t.kind, TileKind::Parkour(_))) => {}
            _ => return bad("sim.terrain", "the parkour task needs a Grid terrain of Parkour tiles".into()),
        }
        if let Some(cams) = &p.student {
            if cams.is_empty() || cams.update_every == 0 || !(cams.far > 0.0 && cams.fov_y_deg > 0.0 && cams.fov_y_deg < 180.0) {
                return bad("task.student", "needs cameras, width, height and update_every ≥ 1, far > 0, fov_y_deg in (0, 180)".into());
            }
            if core.cfg.height_scan.actor || !core.cfg.height_scan.critic {
                return bad("height_scan", "a student config gives the scan to the critic only (actor = false, critic = true)".into());
            }
        }
        let nf = core.nf;
        let pixels = p.student.as_ref().map_or(0, StudentCameras::len);
        Ok(Parkour {
            s: State { prev_feet: vec![[0.0; 3]; nf], ..State::default() },
            feet_vel: vec![Vector::ZERO; nf],
            images: RefCell::new(Images { step: usize::MAX, seed: 0, pixels: vec![0.0; pixels] }),
        })
    }

    fn reward_terms(&self) -> &'static [&'static str] {
        &PARKOUR_TERMS
    }

    fn obs_dim(&self) -> usize {
        5 + self.images.borrow().pixels.len()
    }

    fn teacher_task_obs(&self) -> Option<usize> {
        (!self.images.borrow().pixels.is_empty()).then_some(5)
    }

    /// The position of the tile's skill in [`Skill::EXPERTS`] (the parkour line: none).
    fn expert_index(&self, core: &LeggedCore<ParkourParams>) -> Option<usize> {
        let skill = Self::skill(core)?;
        Skill::EXPERTS.iter().position(|s| *s == skill)
    }

    fn write_obs(&self, core: &LeggedCore<ParkourParams>, out: &mut [f32]) {
        if let Some(cams) = &core.cfg.task.student {
            let mut im = self.images.borrow_mut();
            let due = core.step_count - core.step_count % cams.update_every;
            if im.step != due || im.seed != self.s.image_seed {
                cams.render_into(&core.sim, crate::envs::derive_seed(self.s.image_seed, due as u64), &mut im.pixels);
                (im.step, im.seed) = (due, self.s.image_seed);
            }
            out[5..].copy_from_slice(&im.pixels);
        }
        let (dx, dy, dpsi, _) = self.relative(core);
        let (s, c) = dpsi.sin_cos();
        out[..5].copy_from_slice(&[dx.clamp(-10.0, 10.0), dy.clamp(-10.0, 10.0), s, c, Self::time_left(core) / core.cfg.episode_length_s]);
    }

    fn obs_note(&self) -> (&'static str, &'static str) {
        if self.images.borrow().pixels.is_empty() {
            ("goal", "target in the base frame x, y (m, ±10), sin and cos of the heading error, time left / episode length")
        } else {
            (
                "goal_and_depth",
                "the goal (5: target x, y in the base frame (m, ±10), sin and cos of the heading error, time left / episode length), then the depth images (m; camera-major, row-major)",
            )
        }
    }

    fn mirror_obs(&self) -> Option<Vec<(usize, f32)>> {
        // the images have no mirror here (left and right cameras would swap and flip)
        self.images.borrow().pixels.is_empty().then(|| vec![(0, 1.0), (1, -1.0), (2, -1.0), (3, 1.0), (4, 1.0)])
    }

    fn save_state(&self) -> Result<Vec<u8>> {
        crate::envs::state::encode(&(&self.s, &*self.images.borrow()))
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let (s, im): (State, Images) = crate::envs::state::decode(bytes, "parkour task")?;
        if im.pixels.len() != self.images.borrow().pixels.len() {
            return Err(Error::invalid(
                "parkour task state",
                format!("{} image values, the config has {}", im.pixels.len(), self.images.borrow().pixels.len()),
            ));
        }
        self.s = s;
        *self.images.borrow_mut() = im;
        Ok(())
    }

    fn reset(&mut self, core: &mut LeggedCore<ParkourParams>) -> Spawn {
        let p = core.cfg.task.clone();
        let (start, goal) = match course_of(core) {
            Some((_, _, s, g, _)) => (s, g),
            None => (Vector::ZERO, Vector::new(6.0, 0.0, 0.0)),
        };
        let u = |rng: &mut rand_chacha::ChaCha8Rng, a: f32| if a > 0.0 { rng.random_range(-a..=a) } else { 0.0 };
        let y = start.y + u(&mut core.rng, p.spawn_y_noise);
        let yaw = u(&mut core.rng, p.spawn_yaw_noise);
        // drawn only when standing episodes are on, so that the random stream without them stays the same
        let standing = p.standing_episodes > 0.0 && core.rng.random::<f32>() < p.standing_episodes;
        let goal = if standing { Vector::new(start.x, y, 0.0) } else { goal };
        let nf = core.nf;
        self.s = State {
            goal: [goal.x, goal.y, 0.0],
            start_x: start.x,
            course: goal.x - start.x,
            standing,
            prev_feet: vec![[0.0; 3]; nf],
            prev_targets: core.default_pose.clone(),
            // drawn only for a student, so that the expert's random stream is the same with or without the feature
            image_seed: if p.student.is_some() { core.rng.random() } else { 0 },
            ..State::default()
        };
        Spawn { x: start.x, y, yaw }
    }

    fn resample_command(&mut self, core: &mut LeggedCore<ParkourParams>) {
        core.sample_velocity_command(); // keeps the resampling timer running; the goal overrides it
        self.update_command(core);
    }

    fn rewards(&mut self, core: &LeggedCore<ParkourParams>, values: &mut [f32]) {
        let r = &core.cfg.rewards;
        core.standard_terms(r, values);
        self.table2(core, &mut values[10..]);
    }

    fn after_step(&mut self, core: &mut LeggedCore<ParkourParams>) {
        let at = self.at_target(core);
        self.s.held = if at { self.s.held + core.policy_dt } else { 0.0 };
        if self.s.held >= core.cfg.task.hold_s - 1e-6 || (at && Self::time_left(core) <= core.policy_dt * 0.5) {
            self.s.succeeded = true;
        }
        let x = core.sim.base_state().position.x - self.s.start_x;
        self.s.progress = self.s.progress.max(x);
        self.update_command(core);
    }

    fn terminated(&self, core: &LeggedCore<ParkourParams>) -> bool {
        self.in_pit(core)
    }

    fn level_change(&self, core: &LeggedCore<ParkourParams>) -> LevelChange {
        if self.s.standing {
            LevelChange::Stay
        } else if self.s.succeeded {
            LevelChange::Up
        } else if self.s.progress < 0.5 * self.s.course || core.fell() || self.terminated(core) {
            LevelChange::Down
        } else {
            LevelChange::Stay
        }
    }

    fn metric_names(&self) -> &'static [&'static str] {
        &["goal_reached", "course_progress"]
    }

    fn metrics_into(&self, _core: &LeggedCore<ParkourParams>, out: &mut [f32]) {
        out[0] = if self.s.succeeded { 1.0 } else { 0.0 };
        out[1] = if self.s.course > 0.0 { self.s.progress / self.s.course } else { 0.0 };
    }
}

/// Evaluation of one policy on one skill's course.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SkillEval {
    /// The skill's name.
    pub skill: String,
    /// Success rate over the evaluated levels.
    pub success_rate: f64,
    /// Fall rate over the evaluated levels.
    pub fall_rate: f64,
    /// Per level (the course parameter in `height`: the obstacle height, gap, beam width or
    /// stone gap, m).
    pub per_level: Vec<LevelResult>,
}

/// `cfg` for evaluating on the column of `skill` in its terrain, that column's map and its
/// index: [`level_eval_config`] (randomization, noise and curriculum off, one column) with
/// no standing episodes. Errors when the terrain is not a grid or has no such column.
pub fn skill_eval_config(cfg: &ParkourConfig, skill: Skill) -> Result<(ParkourConfig, crate::sim::TerrainMap, usize)> {
    let Terrain::Grid(g) = &cfg.sim.terrain else {
        return Err(Error::Config { field: "sim.terrain".into(), msg: "parkour is evaluated on a Grid terrain".into() });
    };
    let all = cfg.sim.terrain.build()?;
    let Some(column) = (0..g.cols).find(|&c| matches!(all.column_kind(c), Some(TileKind::Parkour(k)) if k.skill() == skill)) else {
        return Err(Error::Config { field: "sim.terrain".into(), msg: format!("no column holds the {} course", skill.name()) });
    };
    let (mut cfg, map) = level_eval_config::<Parkour>(cfg, column)?;
    cfg.task.standing_episodes = 0.0;
    Ok((cfg, map, column))
}

/// Runs `episodes` episodes on each row in `levels` of the column of `skill` in `cfg`'s
/// terrain (randomization, noise and curriculum off; env `i` of row `r` resets with
/// `derive_seed(seed, r·episodes + i)`). Every step `policy(obs [episodes × obs_dim], envs,
/// actions)` sees all the row's envs in a fixed order, also those whose episode has ended
/// (their actions are ignored), so a recurrent policy may keep one state per row (and a
/// policy that reads more than the observation, the hierarchical baseline's experts, may ask
/// the envs);
/// `begin_level()` runs before each row's first step (reset such a state there). An episode
/// is a success when [`Parkour::succeeded`] turns true, a fall when it terminates first.
pub fn evaluate_skill(
    cfg: &ParkourConfig,
    skill: Skill,
    levels: std::ops::Range<usize>,
    episodes: usize,
    seed: u64,
    mut policy: impl FnMut(&[f32], &[ParkourEnv], &mut [f32]) -> Result<()>,
    mut begin_level: impl FnMut(),
) -> Result<SkillEval> {
    use crate::envs::Env;
    use rayon::prelude::*;
    let (cfg, map, column) = skill_eval_config(cfg, skill)?;
    let mut per_level = Vec::new();
    for row in levels.filter(|&r| r < map.rows()) {
        let (mut envs, mut obs) = level_envs::<Parkour>(&cfg, row, episodes, seed, |_| {})?;
        let (od, ad) = (obs.len() / episodes.max(1), envs.first().map_or(0, |e| e.action_space().dim()));
        let mut actions = vec![0.0f32; episodes * ad];
        let mut outcome: Vec<Option<bool>> = vec![None; episodes]; // Some(success)
        let mut fell = vec![false; episodes];
        begin_level();
        while outcome.iter().any(Option::is_none) {
            policy(&obs, &envs, &mut actions)?;
            let nt = PARKOUR_TERMS.len();
            let steps: Vec<_> = envs
                .par_iter_mut()
                .zip(obs.par_chunks_mut(od))
                .zip(actions.par_chunks(ad))
                .zip(outcome.par_iter())
                .map(|(((e, o), a), done)| {
                    if done.is_some() {
                        return None;
                    }
                    let mut terms = vec![0.0f32; nt];
                    Some(e.step_into(a, o, &mut terms))
                })
                .collect();
            for (i, st) in steps.into_iter().enumerate() {
                let Some(st) = st else { continue };
                if envs[i].task().succeeded() {
                    outcome[i] = Some(true);
                } else if st.terminated {
                    (outcome[i], fell[i]) = (Some(false), true);
                } else if st.truncated {
                    outcome[i] = Some(false);
                }
            }
        }
        let n = episodes.max(1) as f64;
        per_level.push(LevelResult {
            level: row,
            height: map
                .tile(row, column)
                .map_or(f32::NAN, |t| if let TileGeometry::Course { value, .. } = t.geometry { value } else { f32::NAN }),
            episodes,
            success_rate: outcome.iter().filter(|o| **o == Some(true)).count() as f64 / n,
            fall_rate: fell.iter().filter(|f| **f).count() as f64 / n,
            cot: f64::NAN,
        });
    }
    let n: usize = per_level.iter().map(|l| l.episodes).sum();
    let mean = |f: fn(&LevelResult) -> f64| per_level.iter().map(|l| f(l) * l.episodes as f64).sum::<f64>() / n.max(1) as f64;
    Ok(SkillEval { skill: skill.name().into(), success_rate: mean(|l| l.success_rate), fall_rate: mean(|l| l.fall_rate), per_level })
}

/// The course of `kind` if it is a parkour tile.
pub fn course(kind: &TileKind) -> Option<&Course> {
    if let TileKind::Parkour(c) = kind { Some(c) } else { None }
}

#[cfg(test)]
#[path = "parkour_tests.rs"]
mod tests;
