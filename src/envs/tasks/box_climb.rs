//! Box climb: walk to a box (a platform of height h) and climb onto it — all four feet on its
//! top, trunk upright, for `hold_s` (default 1 s) — the box-climbing scenario of
//! video-to-locomotion-amp.md with a hand-written reward and the height scan in both actor
//! and critic observations.
//!
//! Terrain: 10 difficulty rows of one 8 × 8 m tile each, a 1.2 m box at the tile centre,
//! 5 → 40 cm high. The robot starts 1.3–2 m from the box centre, roughly facing it. The
//! command slot carries a velocity command toward the box centre in the base frame (up to
//! `approach_speed`, zero once within 15 cm), so the standard tracking terms lead the robot
//! there; `feet_on_box` (share of feet standing on the top) rewards the climb. The curriculum
//! moves a robot up a row after a success, down after an episode without one.

use crate::envs::legged::{
    Commands, Curriculum, LeggedConfig, LeggedCore, LeggedEnv, LevelChange, LevelResult, RewardWeights, Spawn, Task, evaluate_levels,
    max_height_with_success, standard_terms_and,
};
use crate::sim::Terrain;
use crate::sim::terrain::{TerrainGrid, TileGeometry, TileKind, TileSpec};
use crate::{Error, Result};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Parameters of the box task (`[env.task]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BoxParams {
    /// Start distance from the box centre, m. Default (1.3, 2.0).
    pub spawn_distance: (f32, f32),
    /// Largest heading error at the start, rad. Default 0.3.
    pub spawn_yaw_noise: f32,
    /// Largest commanded speed toward the box, m/s. Default 0.8.
    pub approach_speed: f32,
    /// How long the robot must stand on the box, s. Default 1.
    pub hold_s: f32,
    /// Weight of `feet_on_box`: share of feet in contact with the box top. Default 1.
    pub feet_on_box: f32,
}

impl Default for BoxParams {
    fn default() -> Self {
        BoxParams { spawn_distance: (1.3, 2.0), spawn_yaw_noise: 0.3, approach_speed: 0.8, hold_s: 1.0, feet_on_box: 1.0 }
    }
}

/// The box-climb task.
pub struct BoxClimb {
    held: f32,
    succeeded: bool,
}

/// The box-climb environment.
pub type BoxEnv = LeggedEnv<BoxClimb>;
/// Its configuration.
pub type BoxConfig = LeggedConfig<BoxParams>;

/// Reward terms: the ten standard ones, the step-edge penalty, then `feet_on_box`.
pub const BOX_TERMS: [&str; 12] = standard_terms_and(["feet_step_edge", "feet_on_box"]);

/// Number of feet in contact with the top of the env's box.
pub fn feet_on_box(core: &LeggedCore<BoxParams>) -> usize {
    let Some(TileGeometry::Box { height, .. }) = core.tile_geometry().cloned() else { return 0 };
    let t = core.sim.terrain();
    core.feet_pos.iter().zip(&core.contacts).filter(|(p, c)| **c && t.height(p.x, p.y) >= height - 1e-3).count()
}

/// Whether the robot stands on its box: every foot on the top and the trunk upright (its up
/// axis within ~25° of vertical).
pub fn on_box(core: &LeggedCore<BoxParams>) -> bool {
    feet_on_box(core) == core.nf && core.gravity.z < -0.9
}

impl BoxClimb {
    /// Time the robot has stood on the box without interruption, s.
    pub fn held(&self) -> f32 {
        self.held
    }
    /// Whether this episode has had a success.
    pub fn succeeded(&self) -> bool {
        self.succeeded
    }

    fn update_command(&self, core: &mut LeggedCore<BoxParams>) {
        if core.fixed_command().is_some() {
            return;
        }
        let (cx, cy) = core.tile_centre();
        let s = core.sim.base_state();
        let d = s.orientation.inverse() * rapier3d::prelude::Vector::new(cx - s.position.x, cy - s.position.y, 0.0);
        let dist = d.x.hypot(d.y);
        let speed = core.cfg.task.approach_speed.min(dist);
        core.command = if dist < 0.15 {
            [0.0; 3]
        } else {
            let yaw = if dist > 0.3 { d.y.atan2(d.x).clamp(-1.0, 1.0) } else { 0.0 };
            [speed * d.x / dist, speed * d.y / dist, yaw]
        };
    }
}

/// The box terrain of the default config: `rows` box heights from `height.0` to `height.1`.
pub fn box_terrain(rows: usize, height: (f32, f32)) -> TerrainGrid {
    TerrainGrid {
        rows,
        cols: 1,
        tiles: vec![TileSpec { kind: TileKind::Box { height, size: 1.2 }, proportion: 1.0 }],
        ..TerrainGrid::default()
    }
}

impl Task for BoxClimb {
    type Params = BoxParams;
    const NAME: &'static str = "box";

    fn default_config() -> BoxConfig {
        let mut c = BoxConfig {
            episode_length_s: 10.0,
            commands: Commands { resampling_time_range: (0.5, 0.5), rel_corner_envs: 0.0, ..Commands::default() },
            rewards: RewardWeights { feet_air_time: 0.1, flat_orientation_l2: 0.0, feet_step_edge: -1.0, ..RewardWeights::default() },
            curriculum: Curriculum { enabled: true, max_init_level: 3 },
            ..BoxConfig::default()
        };
        c.sim.terrain = Terrain::Grid(box_terrain(10, (0.05, 0.40)));
        c.sim.max_penetration = 0.6;
        c.height_scan.actor = true;
        c.height_scan.critic = true;
        c
    }

    fn new(core: &LeggedCore<BoxParams>) -> Result<Self> {
        let p = &core.cfg.task;
        crate::envs::legged::check_ranges(&[("task.spawn_distance", p.spawn_distance)])?;
        let bad = |field: &str, msg: String| Err(Error::Config { field: field.into(), msg });
        if !(p.spawn_distance.0 > 0.0) {
            return bad("task.spawn_distance", "must be positive".into());
        }
        if !(p.hold_s > 0.0) {
            return bad("task.hold_s", format!("must be positive, got {}", p.hold_s));
        }
        if !(p.approach_speed >= 0.0) {
            return bad("task.approach_speed", format!("must be ≥ 0, got {}", p.approach_speed));
        }
        match &core.cfg.sim.terrain {
            Terrain::Grid(g) if g.tiles.iter().all(|t| matches!(t.kind, TileKind::Box { .. })) => {
                Ok(BoxClimb { held: 0.0, succeeded: false })
            }
            _ => bad("sim.terrain", "the box task needs a Grid terrain of Box tiles".into()),
        }
    }

    fn reward_terms(&self) -> &'static [&'static str] {
        &BOX_TERMS
    }

    fn save_state(&self) -> Result<Vec<u8>> {
        crate::envs::state::encode(&(self.held, self.succeeded))
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        (self.held, self.succeeded) = crate::envs::state::decode(bytes, "box_climb task")?;
        Ok(())
    }
    fn reset(&mut self, core: &mut LeggedCore<BoxParams>) -> Spawn {
        self.held = 0.0;
        self.succeeded = false;
        let p = core.cfg.task.clone();
        let (cx, cy) = core.tile_centre();
        let (lo, hi) = p.spawn_distance;
        let r = if hi > lo { core.rng.random_range(lo..hi) } else { lo };
        let a = core.rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
        let noise = if p.spawn_yaw_noise > 0.0 { core.rng.random_range(-p.spawn_yaw_noise..p.spawn_yaw_noise) } else { 0.0 };
        // facing the box: heading a + π (pointing back to the centre), plus noise
        Spawn { x: cx + r * a.cos(), y: cy + r * a.sin(), yaw: a + std::f32::consts::PI + noise }
    }

    fn resample_command(&mut self, core: &mut LeggedCore<BoxParams>) {
        core.sample_velocity_command(); // keeps the resampling timer running; the goal overrides it
        self.update_command(core);
    }

    fn rewards(&mut self, core: &LeggedCore<BoxParams>, values: &mut [f32]) {
        let r = &core.cfg.rewards;
        core.standard_terms(r, values);
        values[10] = r.feet_step_edge * core.feet_step_edge(r.step_edge_distance);
        values[11] = core.cfg.task.feet_on_box * feet_on_box(core) as f32 / core.nf as f32;
    }

    fn after_step(&mut self, core: &mut LeggedCore<BoxParams>) {
        self.held = if on_box(core) { self.held + core.policy_dt } else { 0.0 };
        if self.held >= core.cfg.task.hold_s {
            self.succeeded = true;
        }
        self.update_command(core);
    }

    fn level_change(&self, _core: &LeggedCore<BoxParams>) -> LevelChange {
        if self.succeeded { LevelChange::Up } else { LevelChange::Down }
    }
}

/// Evaluation figures of the box task (`eval.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BoxEval {
    /// Highest box climbed with ≥ 80 % success (0 when none).
    pub max_height_80: f32,
    /// Per box height, lowest first.
    pub per_height: Vec<LevelResult>,
}

/// Runs `episodes` episodes per box height (every row of the config's terrain) with
/// randomization, noise and pushes off; success = standing on the box for `hold_s`.
pub fn evaluate(cfg: &BoxConfig, episodes: usize, seed: u64, policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>) -> Result<BoxEval> {
    let hold = cfg.task.hold_s;
    let height = |g: &TileGeometry| if let TileGeometry::Box { height, .. } = g { *height } else { f32::NAN };
    let per_height = evaluate_levels::<BoxClimb>(cfg, 0, episodes, seed, policy, |_| {}, |e| e.task().held() >= hold, height)?;
    Ok(BoxEval { max_height_80: max_height_with_success(&per_height, 0.8), per_height })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::Env;
    use crate::sim::BaseState;
    use rapier3d::prelude::{Rotation, Vector};

    fn env_at_level(level: usize) -> BoxEnv {
        let mut c = BoxClimb::default_config();
        c.randomization.enabled = false;
        c.observation_noise = false;
        c.curriculum.enabled = false;
        let mut e = BoxEnv::new(c).unwrap();
        e.set_level(level);
        e.reset(Some(0));
        e
    }

    /// Places the robot at `(dx, dy)` from the box centre and holds the default pose for
    /// `steps` policy steps; returns the env.
    fn stand_at(level: usize, dx: f32, dy: f32, steps: usize) -> BoxEnv {
        let mut e = env_at_level(level);
        let (cx, cy) = e.core().tile_centre();
        let z = e.core().spawn_height(cx + dx, cy + dy, 0.0);
        e.core_mut().place(BaseState { orientation: Rotation::IDENTITY, ..BaseState::at(Vector::new(cx + dx, cy + dy, z)) });
        e.set_fixed_command(Some([0.0; 3]));
        let q = vec![0.0; 12];
        for _ in 0..steps {
            let st = e.step(&q);
            assert!(!st.terminated, "the robot fell");
        }
        e
    }

    #[test]
    fn a_robot_on_the_box_top_succeeds_and_one_beside_it_does_not() {
        let on = stand_at(5, 0.0, 0.0, 60);
        assert_eq!(feet_on_box(on.core()), 4);
        assert!(on.task().held() >= 1.0 && on.task().succeeded(), "held {}", on.task().held());
        let beside = stand_at(5, 1.1, 0.0, 60);
        assert_eq!(feet_on_box(beside.core()), 0);
        assert!(!beside.task().succeeded());
        // half on: the front feet on the edge of the box, the rear ones on the ground
        let half = stand_at(5, -0.75, 0.0, 1);
        assert!(feet_on_box(half.core()) < 4);
    }

    #[test]
    fn the_command_points_at_the_box_and_vanishes_on_top() {
        let mut e = env_at_level(2);
        let (cx, cy) = e.core().tile_centre();
        // 1.5 m behind the box (−x), facing +x: forward at the approach speed, no yaw
        let z = e.core().spawn_height(cx - 1.5, cy, 0.0);
        e.core_mut().place(BaseState::at(Vector::new(cx - 1.5, cy, z)));
        e.step(&[0.0; 12]);
        let c = e.command();
        assert!((c[0] - 0.8).abs() < 0.05 && c[1].abs() < 0.05 && c[2].abs() < 0.05, "{c:?}");
        let on = stand_at(2, 0.0, 0.0, 2);
        assert_eq!(on.command(), [0.0; 3]);
    }

    #[test]
    fn box_heights_follow_the_rows_and_bad_params_name_the_field() {
        let e = env_at_level(0);
        let t = e.sim().terrain();
        for (row, want) in [(0, 0.05), (9, 0.40)] {
            let tile = t.tile(row, 0).unwrap();
            assert!(matches!(tile.geometry, TileGeometry::Box { height, .. } if (height - want).abs() < 1e-6));
            assert!((t.height(tile.origin.x, tile.origin.y) - want).abs() < 1e-6);
        }
        let mut c = BoxClimb::default_config();
        c.task.spawn_distance = (2.0, 1.0);
        let err = BoxEnv::new(c).err().expect("inverted range").to_string();
        assert!(err.contains("task.spawn_distance"), "{err}");
    }
}
