//! Stairs: follow forward velocity commands over stair pyramids, up and down, on a terrain
//! curriculum — the stair-climbing scenario of video-to-locomotion-amp.md with a hand-written
//! reward (Isaac Lab's Go2 rough-terrain weights plus the step-edge penalty the paper adds
//! for deployment) and the height scan in both actor and critic observations.
//!
//! Terrain: 9 difficulty rows × 3 columns of 8 × 8 m tiles, two of stairs up (an inverted
//! pyramid: the robot starts on the lowest platform and climbs whichever way it walks) and one
//! of stairs down; risers 5 → 25 cm in 2.5 cm steps, treads 30 cm, 3 m centre platform, so a
//! flight has 8 steps. The curriculum moves each robot up a row after it walked off its tile,
//! down after it covered less than half its commanded distance.
//!
//! Evaluation ([`evaluate`]): for every riser height, episodes from the bottom platform of a
//! stairs-up tile walking forward at 0.6 m/s; success = reaching the top landing (past the
//! last riser) without a fall within the episode.

use crate::envs::legged::{
    Commands, LeggedConfig, LeggedCore, LeggedEnv, LevelResult, NoParams, RewardWeights, Task, evaluate_levels, max_height_with_success,
    standard_terms_and,
};
use crate::sim::Terrain;
use crate::sim::terrain::{TerrainGrid, TileGeometry, TileKind, TileSpec};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// The stairs task: the standard terms plus `feet_step_edge`.
pub struct Stairs;

/// The stairs environment.
pub type StairsEnv = LeggedEnv<Stairs>;
/// Its configuration.
pub type StairsConfig = LeggedConfig<NoParams>;

/// Reward terms: the ten standard ones, then the step-edge penalty.
pub const STAIRS_TERMS: [&str; 11] = standard_terms_and(["feet_step_edge"]);

/// The stair terrain of the default config: `rows` riser heights from `riser.0` to `riser.1`.
pub fn stairs_terrain(rows: usize, riser: (f32, f32)) -> TerrainGrid {
    let stairs = |up: bool| {
        let kind = if up {
            TileKind::StairsUp { riser, tread: 0.3, platform: 3.0 }
        } else {
            TileKind::StairsDown { riser, tread: 0.3, platform: 3.0 }
        };
        TileSpec { kind, proportion: if up { 2.0 } else { 1.0 } }
    };
    TerrainGrid { rows, cols: 3, tiles: vec![stairs(true), stairs(false)], ..TerrainGrid::default() }
}

impl Task for Stairs {
    type Params = NoParams;
    const NAME: &'static str = "stairs";

    fn default_config() -> StairsConfig {
        let mut c = StairsConfig {
            commands: Commands {
                lin_vel_x: (0.3, 1.0),
                lin_vel_y: (-0.2, 0.2),
                ang_vel_z: (-0.3, 0.3),
                resampling_time_range: (5.0, 8.0),
                rel_standing_envs: 0.0,
                min_lin_vel_xy: 0.0,
                rel_corner_envs: 0.0,
            },
            rewards: RewardWeights { feet_air_time: 0.01, flat_orientation_l2: 0.0, feet_step_edge: -1.0, ..RewardWeights::default() },
            ..StairsConfig::default()
        };
        c.sim.terrain = Terrain::Grid(stairs_terrain(9, (0.05, 0.25)));
        // a calf pressed against a riser sits below the next step's top: not a blow-up
        c.sim.max_penetration = 0.6;
        c.height_scan.actor = true;
        c.height_scan.critic = true;
        c
    }
    fn new(core: &LeggedCore<NoParams>) -> Result<Self> {
        if !matches!(core.cfg.sim.terrain, Terrain::Grid(_)) {
            return Err(Error::Config { field: "sim.terrain".into(), msg: "the stairs task needs a Grid terrain".into() });
        }
        Ok(Stairs)
    }
    fn reward_terms(&self) -> &'static [&'static str] {
        &STAIRS_TERMS
    }
    fn rewards(&mut self, core: &LeggedCore<NoParams>, values: &mut [f32]) {
        let r = &core.cfg.rewards;
        core.standard_terms(r, values);
        values[10] = r.feet_step_edge * core.feet_step_edge(r.step_edge_distance);
    }
}

/// Evaluation figures of the stairs task (`eval.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StairsEval {
    /// Highest riser height climbed with ≥ 80 % success (0 when none).
    pub max_height_80: f32,
    /// Steps per flight (the same on every level).
    pub steps: usize,
    /// Per riser height (`height` = the riser), lowest first.
    pub per_height: Vec<LevelResult>,
}

/// Whether the base stands on the top landing of the stairs-up tile it started on: past the
/// last riser (Chebyshev distance from the tile centre) and on the top surface.
pub fn on_top_landing(core: &LeggedCore<NoParams>) -> bool {
    let Some(TileGeometry::Stairs { tread, platform, steps, up: true, top, .. }) = core.tile_geometry().cloned() else { return false };
    let (cx, cy) = core.tile_centre();
    let p = core.sim.base_state().position;
    let s = (p.x - cx).abs().max((p.y - cy).abs());
    s >= 0.5 * platform + steps as f32 * tread && core.sim.terrain().height(p.x, p.y) >= top - 1e-3
}

/// Runs `episodes` episodes per riser height (every row of the config's terrain) from the
/// bottom platform of a stairs-up tile, commanded forward at 0.6 m/s, with randomization, noise
/// and pushes off; see the module docs for success.
pub fn evaluate(
    cfg: &StairsConfig,
    episodes: usize,
    seed: u64,
    policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
) -> Result<StairsEval> {
    let mut all = cfg.sim.terrain.clone();
    if let Terrain::Grid(g) = &mut all {
        g.column = None;
    }
    let map = all.build()?;
    let up_col = (0..map.cols())
        .find(|&c| matches!(map.column_kind(c), Some(TileKind::StairsUp { .. })))
        .ok_or_else(|| Error::Config { field: "sim.terrain.tiles".into(), msg: "no StairsUp column to evaluate on".into() })?;
    let steps = match map.tile(0, up_col).map(|t| &t.geometry) {
        Some(TileGeometry::Stairs { steps, .. }) => *steps,
        _ => 0,
    };
    let riser = |g: &TileGeometry| if let TileGeometry::Stairs { riser, .. } = g { *riser } else { f32::NAN };
    let per_height = evaluate_levels::<Stairs>(
        cfg,
        up_col,
        episodes,
        seed,
        policy,
        |e| e.set_fixed_command(Some([0.6, 0.0, 0.0])),
        |e| on_top_landing(e.core()),
        riser,
    )?;
    let max_height_80 = if steps >= 5 { max_height_with_success(&per_height, 0.8) } else { 0.0 };
    Ok(StairsEval { max_height_80, steps, per_height })
}
