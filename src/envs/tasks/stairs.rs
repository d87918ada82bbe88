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

use crate::envs::legged::{Commands, LeggedConfig, LeggedCore, LeggedEnv, NoParams, RewardWeights, STANDARD_TERMS, Task, run_episodes};
use crate::envs::{Env, derive_seed};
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
pub const STAIRS_TERMS: [&str; 11] = [
    STANDARD_TERMS[0],
    STANDARD_TERMS[1],
    STANDARD_TERMS[2],
    STANDARD_TERMS[3],
    STANDARD_TERMS[4],
    STANDARD_TERMS[5],
    STANDARD_TERMS[6],
    STANDARD_TERMS[7],
    STANDARD_TERMS[8],
    STANDARD_TERMS[9],
    "feet_step_edge",
];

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

/// Success at one riser height.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HeightResult {
    /// Riser (step) height, m.
    pub height: f32,
    /// Steps in the flight.
    pub steps: usize,
    pub episodes: usize,
    /// Share of episodes that reached the top landing without a fall.
    pub success_rate: f64,
    /// Share that fell.
    pub fall_rate: f64,
    /// Mean mechanical cost of transport of the episodes.
    pub cot: f64,
}

/// Evaluation figures of the stairs task (`eval.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StairsEval {
    /// Highest riser height climbed with ≥ 80 % success (0 when none).
    pub max_height_80: f32,
    /// Per riser height, lowest first.
    pub per_height: Vec<HeightResult>,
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
    mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
) -> Result<StairsEval> {
    let mut cfg = cfg.clone();
    cfg.randomization.enabled = false;
    cfg.observation_noise = false;
    cfg.curriculum.enabled = false;
    let Terrain::Grid(grid) = &mut cfg.sim.terrain else {
        return Err(Error::Config { field: "sim.terrain".into(), msg: "the stairs task needs a Grid terrain".into() });
    };
    grid.column = None;
    let map = Terrain::Grid(grid.clone()).build()?;
    let up_col = (0..map.cols())
        .find(|&c| matches!(map.column_kind(c), Some(TileKind::StairsUp { .. })))
        .ok_or_else(|| Error::Config { field: "sim.terrain.tiles".into(), msg: "no StairsUp column to evaluate on".into() })?;
    grid.column = Some(up_col);
    let rows = map.rows();
    let mut out = StairsEval::default();
    for row in 0..rows {
        let mut envs = Vec::with_capacity(episodes);
        let mut obs = Vec::new();
        for i in 0..episodes {
            let mut e = StairsEnv::with_index(cfg.clone(), i)?;
            e.set_level(row);
            e.set_fixed_command(Some([0.6, 0.0, 0.0]));
            obs.extend(e.reset(Some(derive_seed(seed, (row * episodes + i) as u64))));
            envs.push(e);
        }
        let (height, steps) = match map.tile(row, up_col).map(|t| &t.geometry) {
            Some(TileGeometry::Stairs { riser, steps, .. }) => (*riser, *steps),
            _ => (f32::NAN, 0),
        };
        let res = run_episodes(&mut envs, obs, &mut policy, |_, e| on_top_landing(e.core()))?;
        let n = episodes.max(1) as f64;
        let cots: Vec<f64> = res.iter().filter(|o| o.stats.distance > 0.5).map(|o| o.stats.cost_of_transport(o.mass as f64)).collect();
        let r = HeightResult {
            height,
            steps,
            episodes,
            success_rate: res.iter().filter(|o| o.stopped).count() as f64 / n,
            fall_rate: res.iter().filter(|o| o.fell).count() as f64 / n,
            cot: if cots.is_empty() { f64::NAN } else { cots.iter().sum::<f64>() / cots.len() as f64 },
        };
        if r.success_rate >= 0.8 && steps >= 5 {
            out.max_height_80 = out.max_height_80.max(height);
        }
        out.per_height.push(r);
    }
    Ok(out)
}
