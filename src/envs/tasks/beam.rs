//! Beam walking (beam-walking-rl.md): cross a 10 cm beam between two platforms, steered by
//! the 4-D beam state, trained by a three-phase curriculum in one run.
//!
//! # Terrain and curriculum
//! One grid column of [`TileKind::Beam`] tiles, `soft_levels + 2` rows. The terrain level is
//! the curriculum stage, per env (legged_gym style: saved in checkpoints, `Env/terrain_level`
//! in metrics.csv):
//! - level 0, **phase 1**: walk forward along the (flat, virtual) course, no beam terms;
//! - levels `1 ..= soft_levels`, **phase 2**: the same flat ground with a *soft beam*: stance
//!   feet are penalized for leaving a virtual beam whose width goes from `soft_width.0`
//!   (40 cm) to `soft_width.1` (3 cm) geometrically, one level per promotion; no termination;
//! - level `soft_levels + 1`, **phase 3**: the elevated course (a pit `depth` deep around the
//!   platforms and the beam); a foot `fall_margin` below the course top ends the episode. The
//!   beam terms keep the narrowest soft width.
//!
//! An episode promotes its env one level ([`Task::level_change`]) when it ran at least 90 % of
//! its length without a fall, its mean `track_x_vel` kernel reached `promote_tracking`, its
//! mean distance from the centre line stayed within `promote_cross_track` and (phase 2) at
//! least `promote_inside` of its stance-foot steps were inside the soft beam — at the last
//! soft level, whose promotion puts the env on the elevated beam, inside the real beam's
//! width (`promote_final_width`) instead: phase 3 needs the feet on the beam, and holding 90 %
//! of them within ±1.5 cm on flat ground took longer than the rest of the curriculum.
//! Nothing moves an env down and phase 3 is final, so the soft width only shrinks and never
//! goes below `soft_width.1`. `Env/phase` and `Env/soft_beam_width` are the env means.
//!
//! # The 4-D beam state (task observation)
//! `(θ_h, δ_ct, x_t, x_e)`, from the base position `(x, y)` and heading `ψ` in the world
//! frame, with the course along +x on the line `y = c` (beam from `x = tip` to `x = end`) and
//! the camera range `d = d_camera`:
//! - `θ_h = ψ` wrapped to (−π, π]: the heading relative to the beam axis, positive to the left;
//! - `δ_ct = clip(y − c, ±d)`: the base's signed distance from the beam centre line, positive
//!   to the left of the direction of travel;
//! - `x_t = x − tip` when `|x − tip| ≤ d`, else `−d`: negative while approaching the beam,
//!   positive once the base is past its start, `−d` when the tip is out of range;
//! - `x_e = x − end` when `|x − end| ≤ d`, else `−d`.
//!
//! So mid-beam (more than `d` from both ends) reads `x_t = x_e = −d`, and a robot with its
//! front legs on the beam and its rear ones on the start platform reads `0 < x_t < d`,
//! `x_e = −d`: the paper's conventions (§3.1).
//!
//! # Rewards
//! The terms of the paper's table 1, by name ([`BEAM_TERMS`], weights in [`BeamWeights`]),
//! and with `only_positive_rewards` (legged_gym's flag, on by default as in the legged_gym
//! code base the table's names come from) a last term `negative_reward_clip` =
//! `max(0, −Σ others)`, so that the step reward is the sum of the table's terms clipped at 0
//! and still the sum of the logged terms. Without it the penalties outweigh the tracking
//! reward of a young policy and ending the episode early pays (measured: episodes shrank).
//! The clip also removes the gradient of any penalty on a step that is clipped anyway, so the
//! feet terms are kept small against the tracking reward: `feet_inside_beam` is the *share* of
//! stance feet outside the beam and `feet_near_center` their *mean squared* distance to the
//! centre line (the table gives names and weights, not formulas; summed absolute distances
//! clipped every step of phase 2, where a Go2's feet stand about 14 cm off its centre line).

use crate::envs::legged::{Commands, EpisodeOutcome, LeggedConfig, LeggedCore, LeggedEnv, LevelChange, Spawn, Task, run_episodes};
use crate::envs::{Env, derive_seed};
use crate::sim::Terrain;
use crate::sim::terrain::{TerrainGrid, TileGeometry, TileKind, TileSpec};
use crate::{Error, Result};
use perception::BeamPerception;
use rand::Rng;
use rapier3d::prelude::Vector;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

#[path = "beam_perception.rs"]
pub mod perception;

/// Weights of the table-1 terms (beam-walking-rl.md's scales; the env multiplies by dt).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BeamWeights {
    /// `exp(−(v_x − cmd_x)²/σ)`, `v_x` the base velocity along the beam (world x). 0.5.
    pub track_x_vel: f32,
    /// The same kernel on the base's x displacement over the step divided by dt. 0.5.
    pub move_forward_x: f32,
    /// `v_z²` (world). −0.02.
    pub lin_vel_z: f32,
    /// `ω_x² + ω_y²` (base frame). −0.001.
    pub ang_vel_xy: f32,
    /// `max(0, |h − h_stand| − 0.05)`, `h` the base height above the terrain under it. −0.01.
    pub body_height: f32,
    /// `g_x² + g_y²` of the projected gravity. −1.
    pub orientation: f32,
    /// `Σ (q − q0)²`. −1e-5.
    pub dof_pos: f32,
    /// `Σ τ²`. −5e-5.
    pub torques: f32,
    /// `Σ q̇²`. −1e-4.
    pub dof_vel: f32,
    /// `Σ q̈²`. −5e-8.
    pub dof_acc: f32,
    /// `Σ_stance ‖v_foot,xy‖²`. −0.05.
    pub foot_slip: f32,
    /// 1 while a trunk, thigh or calf touches anything. −1 (legged_gym's; the table's −100
    /// makes every knee contact cost a hundred full tracking rewards, and under
    /// `only_positive_rewards` a step that is clipped anyway costs nothing more: measured in
    /// `docs/results.md`, collisions grew during training).
    pub collision: f32,
    /// `Σ (a_t − a_{t−1})²`. −0.001.
    pub action_rate: f32,
    /// Joint-limit excess, rad, summed. −10.
    pub dof_pos_limits: f32,
    /// `Σ (q*_t − q*_{t−1})²` of the joint targets `q* = q0 + action_scale·a`, rad²; 0 on the
    /// first step of an episode. −0.05.
    pub action_smoothness_1: f32,
    /// `Σ (q*_t − 2q*_{t−1} + q*_{t−2})²`, rad²; 0 on the first two steps. −0.05.
    pub action_smoothness_2: f32,
    /// Share of the stance feet outside the (soft) beam width. −2.
    pub feet_inside_beam: f32,
    /// Mean over the stance feet of `(y_foot − c)²`, m². −8.
    pub feet_near_center: f32,
    /// Number of stance feet off the course: farther than half the platform width from the
    /// centre line, or (elevated course) below its top. −0.4.
    pub swing_contact: f32,
    /// `|y_base − c|`, m. −0.2.
    pub y_distance: f32,
}

impl Default for BeamWeights {
    fn default() -> Self {
        BeamWeights {
            track_x_vel: 0.5,
            move_forward_x: 0.5,
            lin_vel_z: -0.02,
            ang_vel_xy: -0.001,
            body_height: -0.01,
            orientation: -1.0,
            dof_pos: -1e-5,
            torques: -5e-5,
            dof_vel: -1e-4,
            dof_acc: -5e-8,
            foot_slip: -0.05,
            collision: -1.0,
            action_rate: -1e-3,
            dof_pos_limits: -10.0,
            action_smoothness_1: -0.05,
            action_smoothness_2: -0.05,
            feet_inside_beam: -2.0,
            feet_near_center: -8.0,
            swing_contact: -0.4,
            y_distance: -0.2,
        }
    }
}

/// Reward terms of the beam task, in the order of [`BeamWeights`], then
/// `negative_reward_clip`.
pub const BEAM_TERMS: [&str; 21] = [
    "track_x_vel",
    "move_forward_x",
    "lin_vel_z",
    "ang_vel_xy",
    "body_height",
    "orientation",
    "dof_pos",
    "torques",
    "dof_vel",
    "dof_acc",
    "foot_slip",
    "collision",
    "action_rate",
    "dof_pos_limits",
    "action_smoothness_1",
    "action_smoothness_2",
    "feet_inside_beam",
    "feet_near_center",
    "swing_contact",
    "y_distance",
    "negative_reward_clip",
];

/// Parameters of the beam task (`[env.task]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BeamParams {
    /// Camera coverage range `d_camera`, m: the clip of the 4-D state. Default 0.7.
    pub d_camera: f32,
    /// Soft beam width of the first and the last phase-2 level, m. Default (0.40, 0.03).
    pub soft_width: (f32, f32),
    /// Number of phase-2 levels (the terrain has `soft_levels + 2` rows). Default 8.
    pub soft_levels: usize,
    /// Mean `track_x_vel` kernel over an episode needed for a promotion. Default 0.6.
    pub promote_tracking: f32,
    /// Share of stance-foot steps inside the soft beam needed to shrink it. Default 0.9.
    pub promote_inside: f32,
    /// The width the inside share is measured against at the last soft level, whose
    /// promotion is the step onto the elevated beam (phase 2 → 3), m: the feet then need only
    /// stay on the real beam. Default 0.10, the beam's width (never below the soft width).
    pub promote_final_width: f32,
    /// Largest mean `|y_base − c|` over an episode that still promotes, m: the robot must
    /// hold the centre line before the feet terms start. Default 0.15.
    pub promote_cross_track: f32,
    /// Start position noise around the start platform's centre, ± m in x and y. Default 0.1.
    pub spawn_xy: f32,
    /// Start heading noise, ± rad. Default 0.1.
    pub spawn_yaw: f32,
    /// On the elevated course, a foot centre this far below the course top is a fall, m.
    /// Default 0.05.
    pub fall_margin: f32,
    /// Half-widths of the uniform noise on the 4-D state `(θ_h rad, δ_ct m, x_t m, x_e m)`
    /// when `observation_noise` is on: the perception CNN's error, so that a policy trained
    /// on the exact state meets it. Default: the shipped CNN's held-out RMSE times √3 (the
    /// uniform noise of the same standard deviation; `docs/results.md`).
    pub state_noise: [f32; 4],
    /// The perception model [`evaluate_both`] runs in the loop: a file saved by the
    /// `beam_perception` example, or `None` for the model shipped with the library.
    pub perception_model: Option<std::path::PathBuf>,
    /// The table-1 weights.
    pub weights: BeamWeights,
    /// Clip the step reward at 0 (see the module docs). Default true.
    pub only_positive_rewards: bool,
}

impl Default for BeamParams {
    fn default() -> Self {
        BeamParams {
            d_camera: 0.7,
            soft_width: (0.40, 0.03),
            soft_levels: 8,
            promote_tracking: 0.6,
            promote_inside: 0.9,
            promote_final_width: 0.10,
            promote_cross_track: 0.15,
            spawn_xy: 0.1,
            spawn_yaw: 0.1,
            fall_margin: 0.05,
            state_noise: [0.04636419, 0.049176306, 0.012740113, 0.02310611],
            perception_model: None,
            weights: BeamWeights::default(),
            only_positive_rewards: true,
        }
    }
}

/// The course of the default config: `rows` tiles 8 m long and 4 m wide, a 2 m start
/// platform, a `width` × 2 m beam, platforms 1.5 m wide; only the last row has the pit
/// (`depth` deep).
pub fn beam_terrain(rows: usize, width: f32, depth: f32) -> TerrainGrid {
    let kind = TileKind::Beam { width, length: 2.0, platform_length: 2.0, platform_width: 1.5, depth, elevated_from: 1.0 };
    TerrainGrid {
        rows,
        cols: 1,
        tile_length: 8.0,
        tile_width: 4.0,
        tiles: vec![TileSpec { kind, proportion: 1.0 }],
        ..TerrainGrid::default()
    }
}

/// Where an env stands in the curriculum.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    /// 1, 2 or 3.
    pub phase: u8,
    /// Width of the beam the feet terms use, m (`soft_width.0` in phase 1, where they are off).
    pub soft_width: f32,
}

impl BeamParams {
    /// The stage of terrain level `level`.
    pub fn stage(&self, level: usize) -> Stage {
        let (w0, w1) = self.soft_width;
        let n = self.soft_levels;
        if level == 0 {
            Stage { phase: 1, soft_width: w0 }
        } else if level <= n {
            let t = if n > 1 { (level - 1) as f32 / (n - 1) as f32 } else { 1.0 };
            Stage { phase: 2, soft_width: w0 * (w1 / w0).powf(t) }
        } else {
            Stage { phase: 3, soft_width: w1 }
        }
    }
}

/// The course an env walks (world frame), read off its tile.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Course {
    /// Centre line `y = centre_y`, m.
    pub centre_y: f32,
    /// World x of the course start, the beam tip, the beam end and the course end, m.
    pub start: f32,
    pub tip: f32,
    pub end: f32,
    pub stop: f32,
    /// Physical beam and platform widths, m.
    pub width: f32,
    pub platform_width: f32,
    /// Pit depth (0: a flat, virtual course), m.
    pub depth: f32,
}

impl Course {
    fn of(g: &TileGeometry) -> Option<Course> {
        match *g {
            TileGeometry::Beam { centre_y, start, tip, end, stop, width, platform_width, depth } => {
                Some(Course { centre_y, start, tip, end, stop, width, platform_width, depth })
            }
            _ => None,
        }
    }

    /// The 4-D beam state `(θ_h, δ_ct, x_t, x_e)` of a base at world `(x, y)` with heading
    /// `yaw` (rad), camera range `d` (module docs).
    pub fn state(&self, x: f32, y: f32, yaw: f32, d: f32) -> [f32; 4] {
        let heading = (yaw + std::f32::consts::PI).rem_euclid(std::f32::consts::TAU) - std::f32::consts::PI;
        let heading = if heading <= -std::f32::consts::PI { std::f32::consts::PI } else { heading };
        let seen = |dx: f32| if dx.abs() <= d { dx } else { -d };
        [heading, (y - self.centre_y).clamp(-d, d), seen(x - self.tip), seen(x - self.end)]
    }

    /// Whether world x lies on the beam (not on a platform).
    pub fn on_beam(&self, x: f32) -> bool {
        x >= self.tip && x < self.end
    }
}

/// Running sums of a foot's distance to the centre line, m.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct FootStats {
    /// Samples (stance-foot steps).
    pub n: u64,
    /// Σ distance, m.
    pub sum: f64,
    /// Σ distance², m².
    pub sum_sq: f64,
}

impl FootStats {
    fn add(&mut self, v: f64) {
        self.n += 1;
        self.sum += v;
        self.sum_sq += v * v;
    }
    fn merge(&mut self, o: &FootStats) {
        self.n += o.n;
        self.sum += o.sum;
        self.sum_sq += o.sum_sq;
    }
    /// Mean and population standard deviation (NaN when empty).
    pub fn mean_std(&self) -> (f64, f64) {
        if self.n == 0 {
            return (f64::NAN, f64::NAN);
        }
        let m = self.sum / self.n as f64;
        (m, (self.sum_sq / self.n as f64 - m * m).max(0.0).sqrt())
    }
}

/// The beam task.
pub struct Beam {
    course: Course,
    stage: Stage,
    /// Base x at the previous step (for `move_forward_x`).
    last_x: f32,
    /// Policy steps of this episode (the smoothness terms start at 1 and 2).
    steps: usize,
    /// Episode accumulators for the curriculum.
    sum_track: f32,
    sum_cross: f32,
    stance_steps: u32,
    inside_steps: u32,
    fell: bool,
    /// Distances to the centre line of the front and rear stance feet on the beam, this episode.
    front: FootStats,
    rear: FootStats,
    /// Start pose relative to the start platform's centre: `(dx, dy, yaw)`.
    start_pose: [f32; 3],
    /// When set, the task observation is this module's estimate from the rendered depth
    /// images instead of the exact state.
    perception: Option<Arc<BeamPerception>>,
}

/// The beam environment.
pub type BeamEnv = LeggedEnv<Beam>;
/// Its configuration.
pub type BeamConfig = LeggedConfig<BeamParams>;

impl Beam {
    /// The course of the env's current tile.
    pub fn course(&self) -> &Course {
        &self.course
    }
    /// The curriculum stage of the current episode.
    pub fn stage(&self) -> Stage {
        self.stage
    }
    /// Foot-to-centre statistics of this episode: front pair, rear pair (stance feet on the beam).
    pub fn foot_stats(&self) -> (FootStats, FootStats) {
        (self.front, self.rear)
    }
    /// The start pose of this episode relative to the start platform's centre `(dx, dy, yaw)`.
    pub fn start_pose(&self) -> [f32; 3] {
        self.start_pose
    }
    /// Whether every foot is past the beam end, on the end platform (the crossing succeeded).
    pub fn crossed(&self, core: &LeggedCore<BeamParams>) -> bool {
        let c = &self.course;
        core.feet_pos.iter().all(|p| p.x >= c.end && (p.y - c.centre_y).abs() < 0.5 * c.platform_width && p.z > -core.cfg.task.fall_margin)
    }
    /// Whether a foot has dropped below the top of an elevated course.
    pub fn off_course(&self, core: &LeggedCore<BeamParams>) -> bool {
        self.course.depth > 0.0 && core.feet_pos.iter().any(|p| p.z < -core.cfg.task.fall_margin)
    }
    /// Puts a perception module in the loop from the next observation on (`None`: the exact
    /// state). [`evaluate`] checks that its camera range is the task's `d_camera`.
    pub fn set_perception(&mut self, perception: Option<Arc<BeamPerception>>) {
        self.perception = perception;
    }
    /// The 4-D beam state of the current base pose.
    pub fn beam_state(&self, core: &LeggedCore<BeamParams>) -> [f32; 4] {
        let b = core.sim.base_state();
        let f = b.orientation * Vector::X;
        self.course.state(b.position.x, b.position.y, f.y.atan2(f.x), core.cfg.task.d_camera)
    }

    fn refresh_course(&mut self, core: &LeggedCore<BeamParams>) {
        if let Some(c) = core.tile_geometry().and_then(Course::of) {
            self.course = c;
        }
        self.stage = core.cfg.task.stage(core.level.unwrap_or(0));
    }
}

fn bad(field: &str, msg: String) -> Error {
    Error::Config { field: field.into(), msg }
}

impl Task for Beam {
    type Params = BeamParams;
    const NAME: &'static str = "beam";

    fn default_config() -> BeamConfig {
        let p = BeamParams::default();
        let mut c = BeamConfig {
            episode_length_s: 12.0,
            commands: Commands {
                lin_vel_x: (0.5, 0.5),
                lin_vel_y: (0.0, 0.0),
                ang_vel_z: (0.0, 0.0),
                resampling_time_range: (20.0, 20.0),
                rel_standing_envs: 0.0,
                min_lin_vel_xy: 0.0,
                rel_corner_envs: 0.0,
            },
            // the smoothness terms need a_{t−2}
            action_history: 2,
            // the 50 past observations (with their actions) the online state estimator reads
            obs_history: 50,
            ..BeamConfig::default()
        };
        c.sim.terrain = Terrain::Grid(beam_terrain(p.soft_levels + 2, 0.10, 0.5));
        c.curriculum.max_init_level = 0;
        c.task = p;
        c
    }

    fn new(core: &LeggedCore<BeamParams>) -> Result<Self> {
        let p = &core.cfg.task;
        if !(p.d_camera > 0.0 && p.d_camera.is_finite()) {
            return Err(bad("task.d_camera", format!("must be positive, got {}", p.d_camera)));
        }
        let (w0, w1) = p.soft_width;
        if !(w1 > 0.0 && w0 >= w1 && w0.is_finite()) {
            return Err(bad("task.soft_width", format!("needs start ≥ end > 0, got {:?}", p.soft_width)));
        }
        if p.soft_levels == 0 {
            return Err(bad("task.soft_levels", "must be ≥ 1".into()));
        }
        for (f, v) in [("task.promote_tracking", p.promote_tracking), ("task.promote_inside", p.promote_inside)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(bad(f, format!("must lie in [0, 1], got {v}")));
            }
        }
        if !(p.promote_final_width > 0.0 && p.promote_final_width.is_finite()) {
            return Err(bad("task.promote_final_width", format!("must be positive, got {}", p.promote_final_width)));
        }
        if !(p.promote_cross_track > 0.0) {
            return Err(bad("task.promote_cross_track", format!("must be positive, got {}", p.promote_cross_track)));
        }
        let noise = p.state_noise.iter().map(|&v| ("task.state_noise", v));
        for (f, v) in
            [("task.spawn_xy", p.spawn_xy), ("task.spawn_yaw", p.spawn_yaw), ("task.fall_margin", p.fall_margin)].into_iter().chain(noise)
        {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(bad(f, format!("must be ≥ 0, got {v}")));
            }
        }
        if core.cfg.action_history < 2 {
            return Err(bad("action_history", format!("the smoothness terms need 2 past actions, got {}", core.cfg.action_history)));
        }
        let rows = core.sim.terrain().rows();
        let course = core.tile_geometry().and_then(Course::of);
        let Some(course) = course else {
            return Err(bad("sim.terrain", "the beam task needs a Grid terrain whose column is a Beam tile".into()));
        };
        if rows != p.soft_levels + 2 {
            return Err(bad("sim.terrain.rows", format!("{rows} rows; task.soft_levels = {} needs {}", p.soft_levels, p.soft_levels + 2)));
        }
        if core.nf != 4 {
            return Err(bad("sim.robot.feet", format!("beam walking needs a quadruped (4 feet), got {}", core.nf)));
        }
        Ok(Beam {
            course,
            stage: p.stage(core.level.unwrap_or(0)),
            last_x: 0.0,
            steps: 0,
            sum_track: 0.0,
            sum_cross: 0.0,
            stance_steps: 0,
            inside_steps: 0,
            fell: false,
            front: FootStats::default(),
            rear: FootStats::default(),
            start_pose: [0.0; 3],
            perception: None,
        })
    }

    fn reward_terms(&self) -> &'static [&'static str] {
        &BEAM_TERMS
    }

    fn obs_dim(&self) -> usize {
        4
    }
    fn write_obs(&self, core: &LeggedCore<BeamParams>, out: &mut [f32]) {
        let state = match &self.perception {
            // cannot fail: the renders have the model's own shape
            Some(p) => p.perceive(&core.sim).expect("perception renders match the model"),
            None => self.beam_state(core),
        };
        out.copy_from_slice(&state);
    }
    fn obs_noise_into(&self, core: &LeggedCore<BeamParams>, out: &mut [f32]) {
        out.copy_from_slice(&core.cfg.task.state_noise);
    }
    /// Heading and cross-track distance flip sign under the mirror; the distances along the
    /// beam do not.
    fn mirror_obs(&self) -> Option<Vec<(usize, f32)>> {
        Some(vec![(0, -1.0), (1, -1.0), (2, 1.0), (3, 1.0)])
    }
    fn obs_note(&self) -> (&'static str, &'static str) {
        ("beam_state", "θ_h rad, δ_ct m, x_t m, x_e m (beam-walking-rl.md §3.1, clipped to ±d_camera)")
    }

    fn save_state(&self) -> Result<Vec<u8>> {
        let (a, b) = (&self.course, &self.stage);
        let sums = (self.last_x, self.steps, self.sum_track, self.sum_cross, self.stance_steps, self.inside_steps, self.fell);
        crate::envs::state::encode(&(a, b, sums, self.front, self.rear, self.start_pose))
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let (course, stage, sums, front, rear, start_pose) = crate::envs::state::decode(bytes, "beam task")?;
        (self.course, self.stage, self.front, self.rear, self.start_pose) = (course, stage, front, rear, start_pose);
        (self.last_x, self.steps, self.sum_track, self.sum_cross, self.stance_steps, self.inside_steps, self.fell) = sums;
        Ok(())
    }
    fn reset(&mut self, core: &mut LeggedCore<BeamParams>) -> Spawn {
        self.refresh_course(core);
        let p = &core.cfg.task;
        let (sxy, syaw) = (p.spawn_xy, p.spawn_yaw);
        let u = |rng: &mut rand_chacha::ChaCha8Rng, a: f32| if a > 0.0 { rng.random_range(-a..a) } else { 0.0 };
        let (dx, dy, yaw) = (u(&mut core.rng, sxy), u(&mut core.rng, sxy), u(&mut core.rng, syaw));
        let c = &self.course;
        let x = 0.5 * (c.start + c.tip) + dx;
        self.start_pose = [dx, dy, yaw];
        self.last_x = x;
        self.steps = 0;
        (self.sum_track, self.sum_cross) = (0.0, 0.0);
        (self.stance_steps, self.inside_steps) = (0, 0);
        self.fell = false;
        (self.front, self.rear) = (FootStats::default(), FootStats::default());
        Spawn { x, y: c.centre_y + dy, yaw }
    }

    fn rewards(&mut self, core: &LeggedCore<BeamParams>, values: &mut [f32]) {
        let w = &core.cfg.task.weights;
        let sigma = core.cfg.rewards.tracking_sigma;
        let b = core.sim.base_state();
        let cmd = core.command[0];
        let kernel = |v: f32| (-(v - cmd).powi(2) / sigma).exp();
        let track = kernel(b.lin_vel.x);
        let moved = kernel((b.position.x - self.last_x) / core.policy_dt);
        let h = core.base_height() - (core.stand_height - core.sim.terrain().height(0.0, 0.0));
        let q = core.sim.joint_pos();
        let qd = core.sim.joint_vel();
        let dof_pos: f32 = q.iter().zip(&core.default_pose).map(|(a, b)| (a - b).powi(2)).sum();
        let limits: f32 =
            q.iter().zip(&core.sim.robot().joints).map(|(&q, j)| (j.limits[0] - q).max(0.0) + (q - j.limits[1]).max(0.0)).sum();
        let mut fv = [Vector::ZERO; 4];
        core.sim.feet_vel_world_into(&mut fv);
        let slip: f32 = fv.iter().zip(&core.contacts).filter(|(_, c)| **c).map(|(v, _)| v.x * v.x + v.y * v.y).sum();
        let nj = core.nj;
        let (a, a1, a2) = (&core.action, &core.history[..nj], &core.history[nj..2 * nj]);
        // on the joint targets q0 + scale·a (walk-these-ways' definition), not the raw actions
        let k2 = core.sim.config().action_scale.powi(2);
        let smooth1: f32 = if self.steps >= 1 { k2 * a.iter().zip(a1).map(|(x, y)| (x - y).powi(2)).sum::<f32>() } else { 0.0 };
        let smooth2: f32 =
            if self.steps >= 2 { k2 * a.iter().zip(a1).zip(a2).map(|((x, y), z)| (x - 2.0 * y + z).powi(2)).sum::<f32>() } else { 0.0 };
        let c = &self.course;
        let half_soft = 0.5 * self.stage.soft_width;
        let beam_on = self.stage.phase >= 2;
        let (mut outside, mut near, mut off, mut stance) = (0.0f32, 0.0f32, 0.0f32, 0.0f32);
        for (p, &contact) in core.feet_pos.iter().zip(&core.contacts) {
            if !contact {
                continue;
            }
            let dy = (p.y - c.centre_y).abs();
            stance += 1.0;
            outside += (dy > half_soft) as u8 as f32;
            near += dy * dy;
            off += (dy > 0.5 * c.platform_width || (c.depth > 0.0 && p.z < -core.cfg.task.fall_margin)) as u8 as f32;
        }
        // shares and means over the stance feet (0 with none on the ground)
        let per_foot = 1.0 / stance.max(1.0);
        let (outside, near) = (outside * per_foot, near * per_foot);
        let beam = if beam_on { 1.0 } else { 0.0 };
        values.copy_from_slice(&[
            w.track_x_vel * track,
            w.move_forward_x * moved,
            w.lin_vel_z * b.lin_vel.z * b.lin_vel.z,
            w.ang_vel_xy * (core.ang_vel.x * core.ang_vel.x + core.ang_vel.y * core.ang_vel.y),
            w.body_height * (h.abs() - 0.05).max(0.0),
            w.orientation * (core.gravity.x * core.gravity.x + core.gravity.y * core.gravity.y),
            w.dof_pos * dof_pos,
            w.torques * core.dof_torques_l2(),
            w.dof_vel * qd.iter().map(|v| v * v).sum::<f32>(),
            w.dof_acc * core.dof_acc_l2(),
            w.foot_slip * slip,
            w.collision * core.sim.leg_contact() as u8 as f32,
            w.action_rate * core.action_rate_l2(),
            w.dof_pos_limits * limits,
            w.action_smoothness_1 * smooth1,
            w.action_smoothness_2 * smooth2,
            w.feet_inside_beam * beam * outside,
            w.feet_near_center * beam * near,
            w.swing_contact * off,
            w.y_distance * (b.position.y - c.centre_y).abs(),
            0.0,
        ]);
        if core.cfg.task.only_positive_rewards {
            let total: f32 = values[..BEAM_TERMS.len() - 1].iter().sum();
            values[BEAM_TERMS.len() - 1] = (-total).max(0.0);
        }
        self.sum_track += track;
        self.sum_cross += (b.position.y - c.centre_y).abs();
    }

    fn after_step(&mut self, core: &mut LeggedCore<BeamParams>) {
        let c = self.course;
        let p = &core.cfg.task;
        let gate = if core.level == Some(p.soft_levels) { p.promote_final_width.max(self.stage.soft_width) } else { self.stage.soft_width };
        let half_gate = 0.5 * gate;
        for (f, (p, &contact)) in core.feet_pos.iter().zip(&core.contacts).enumerate() {
            if !contact {
                continue;
            }
            let dy = (p.y - c.centre_y).abs();
            self.stance_steps += 1;
            self.inside_steps += (dy <= half_gate) as u32;
            if c.on_beam(p.x) {
                // feet in leg order FR, FL, RR, RL: the front pair first
                if f < 2 { &mut self.front } else { &mut self.rear }.add(dy as f64);
            }
        }
        self.last_x = core.sim.base_state().position.x;
        self.steps += 1;
        self.fell |= core.fell() || self.off_course(core);
    }

    fn terminated(&self, core: &LeggedCore<BeamParams>) -> bool {
        self.off_course(core)
    }

    fn level_change(&self, core: &LeggedCore<BeamParams>) -> LevelChange {
        let p = &core.cfg.task;
        if self.stage.phase == 3 {
            return LevelChange::Stay;
        }
        let ran = self.steps as f32 * core.policy_dt >= 0.9 * core.cfg.episode_length_s;
        let tracking = self.sum_track / self.steps.max(1) as f32;
        let cross = self.sum_cross / self.steps.max(1) as f32;
        let inside = self.inside_steps as f32 / self.stance_steps.max(1) as f32;
        let ok = ran
            && !self.fell
            && tracking >= p.promote_tracking
            && cross <= p.promote_cross_track
            && (self.stage.phase == 1 || inside >= p.promote_inside);
        if ok { LevelChange::Up } else { LevelChange::Stay }
    }

    fn metric_names(&self) -> &'static [&'static str] {
        &["phase", "soft_beam_width"]
    }
    fn metrics_into(&self, core: &LeggedCore<BeamParams>, out: &mut [f32]) {
        let s = core.cfg.task.stage(core.level.unwrap_or(0));
        out[0] = s.phase as f32;
        out[1] = s.soft_width;
    }
}

/// One evaluation episode of [`evaluate`].
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BeamRun {
    /// Start pose relative to the start platform's centre `(dx m, dy m, yaw rad)`.
    pub start: [f32; 3],
    /// All four feet reached the end platform without a fall.
    pub success: bool,
    pub fell: bool,
    /// Policy steps run.
    pub steps: usize,
    /// Per-step trace, for the first [`TRACED_RUNS`] runs (not written to eval.json).
    #[serde(skip)]
    pub trace: Option<BeamTrace>,
}

/// Runs of [`evaluate`] that carry a [`BeamTrace`] (the paper's figs. 5 and 7 draw 100).
pub const TRACED_RUNS: usize = 100;

/// What an evaluation run did, step by step (after each policy step; the step that ends an
/// episode by a fall is not recorded).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BeamTrace {
    /// Episode time, s.
    pub t: Vec<f32>,
    /// Body state `(v_x m/s, p_y m, p_z m, roll rad, pitch rad, yaw rad)`: world-frame forward
    /// velocity, base offset from the beam centre line, base height above the course top, and
    /// the ZYX Euler angles of the base.
    pub body: Vec<[f32; 6]>,
    /// Feet `(x − tip, y − centre_y)`, m, in leg order FR, FL, RR, RL.
    pub feet: Vec<[[f32; 2]; 4]>,
}

impl BeamTrace {
    fn record(&mut self, e: &BeamEnv) {
        let (core, c) = (e.core(), e.task().course());
        let b = core.sim.base_state();
        let q = b.orientation;
        let roll = (2.0 * (q.w * q.x + q.y * q.z)).atan2(1.0 - 2.0 * (q.x * q.x + q.y * q.y));
        let pitch = (2.0 * (q.w * q.y - q.z * q.x)).clamp(-1.0, 1.0).asin();
        let yaw = (2.0 * (q.w * q.z + q.x * q.y)).atan2(1.0 - 2.0 * (q.y * q.y + q.z * q.z));
        self.t.push(core.step_count as f32 * core.policy_dt);
        self.body.push([b.lin_vel.x, b.position.y - c.centre_y, b.position.z, roll, pitch, yaw]);
        let mut feet = [[0.0; 2]; 4];
        for (f, p) in feet.iter_mut().zip(&core.feet_pos) {
            *f = [p.x - c.tip, p.y - c.centre_y];
        }
        self.feet.push(feet);
    }
}

/// Evaluation figures of the beam task with one source of the 4-D state.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BeamEval {
    /// Where the policy's 4-D state came from: `exact` (the geometry) or `perception` (the
    /// CNN on the rendered depth images).
    pub state: String,
    /// Episodes run (out-of-distribution starts on the elevated course).
    pub episodes: usize,
    /// Start ranges: ± m in x and y, ± rad in yaw.
    pub start_xy: f32,
    pub start_yaw: f32,
    pub success_rate: f64,
    pub fall_rate: f64,
    /// Mean and standard deviation of the stance front / rear feet's distance to the beam
    /// centre on the beam, over the successful runs, cm.
    pub front_foot_to_centre_cm: (f64, f64),
    pub rear_foot_to_centre_cm: (f64, f64),
    /// Every episode.
    pub runs: Vec<BeamRun>,
}

/// Runs `episodes` crossings of the elevated course (the last row) from starts uniform in
/// ±`start_xy` m and ±`start_yaw` rad around the start platform's centre (the paper's
/// out-of-distribution test: 0.25, 0.25), with randomization, noise and the curriculum off;
/// an episode succeeds when all four feet stand on the end platform. Env `i` resets with
/// `derive_seed(seed, i)`; envs are run in batches of 64. With `perception`, the policy sees
/// that module's estimate from the rendered depth images instead of the exact state.
pub fn evaluate(
    cfg: &BeamConfig,
    episodes: usize,
    start_xy: f32,
    start_yaw: f32,
    seed: u64,
    perception: Option<Arc<BeamPerception>>,
    mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
) -> Result<BeamEval> {
    if let Some(p) = &perception
        && p.d_camera != cfg.task.d_camera
    {
        return Err(bad("task.d_camera", format!("{} m, but the perception model was trained for {} m", cfg.task.d_camera, p.d_camera)));
    }
    let mut cfg = cfg.clone();
    cfg.randomization.enabled = false;
    cfg.observation_noise = false;
    cfg.curriculum.enabled = false;
    cfg.task.spawn_xy = start_xy;
    cfg.task.spawn_yaw = start_yaw;
    let top = cfg.task.soft_levels + 1;
    let state = if perception.is_some() { "perception" } else { "exact" };
    let mut out = BeamEval { state: state.into(), episodes, start_xy, start_yaw, ..BeamEval::default() };
    let (mut front, mut rear) = (FootStats::default(), FootStats::default());
    let mut first = 0;
    while first < episodes {
        let n = (episodes - first).min(64);
        let mut envs = Vec::with_capacity(n);
        let mut obs = Vec::new();
        for i in first..first + n {
            let mut e = BeamEnv::with_index(cfg.clone(), 0)?;
            e.set_level(top);
            e.task_mut().set_perception(perception.clone());
            obs.extend(e.reset(Some(derive_seed(seed, i as u64))));
            envs.push(e);
        }
        let mut traces: Vec<Option<BeamTrace>> = (first..first + n).map(|i| (i < TRACED_RUNS).then(BeamTrace::default)).collect();
        let res: Vec<EpisodeOutcome> = run_episodes(&mut envs, obs, &mut policy, |i, e| {
            if let Some(t) = traces[i].as_mut() {
                t.record(e);
            }
            e.task().crossed(e.core())
        })?;
        for ((e, o), trace) in envs.iter().zip(&res).zip(traces) {
            let success = o.stopped;
            if success {
                let (f, r) = e.task().foot_stats();
                front.merge(&f);
                rear.merge(&r);
            }
            out.runs.push(BeamRun { start: e.task().start_pose(), success, fell: o.fell, steps: e.core().step_count, trace });
        }
        first += n;
    }
    let n = episodes.max(1) as f64;
    out.success_rate = out.runs.iter().filter(|r| r.success).count() as f64 / n;
    out.fall_rate = out.runs.iter().filter(|r| r.fell).count() as f64 / n;
    let cm = |s: &FootStats| {
        let (m, sd) = s.mean_std();
        (100.0 * m, 100.0 * sd)
    };
    out.front_foot_to_centre_cm = cm(&front);
    out.rear_foot_to_centre_cm = cm(&rear);
    Ok(out)
}

/// The evaluation of `eval.json`: the same starts (seed `seed`) with the exact state and with
/// the perception CNN in the loop (`task.perception_model`, or the shipped model), and the
/// CNN's own error figures.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BeamReport {
    pub exact_state: BeamEval,
    pub perception_in_the_loop: BeamEval,
    /// The model's file (`shipped` for the library's) and its held-out error.
    pub perception_model: String,
    pub perception_error: Option<perception::PerceptionReport>,
}

/// Runs [`evaluate`] twice (exact state, then perception in the loop) from the same starts.
pub fn evaluate_both(
    cfg: &BeamConfig,
    episodes: usize,
    start_xy: f32,
    start_yaw: f32,
    seed: u64,
    mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
) -> Result<BeamReport> {
    let (model, name) = match &cfg.task.perception_model {
        Some(path) => (BeamPerception::load(path)?, path.display().to_string()),
        None => (BeamPerception::shipped()?, "shipped".to_string()),
    };
    let perception_error = model.report.clone();
    let exact_state = evaluate(cfg, episodes, start_xy, start_yaw, seed, None, &mut policy)?;
    let perception_in_the_loop = evaluate(cfg, episodes, start_xy, start_yaw, seed, Some(Arc::new(model)), &mut policy)?;
    Ok(BeamReport { exact_state, perception_in_the_loop, perception_model: name, perception_error })
}

#[cfg(test)]
#[path = "beam_tests.rs"]
mod tests;
