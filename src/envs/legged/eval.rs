//! Batched evaluation episodes: every task's evaluation runs one episode per env with the
//! policy called once per step on the envs still running ([`run_episodes`]); terrain tasks
//! run them per difficulty level ([`evaluate_levels`]).

use super::{EpisodeStats, LeggedConfig, LeggedEnv, Task};
use crate::envs::{Env, Step, derive_seed};
use crate::sim::{Terrain, TerrainMap, TileGeometry};
use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// How one evaluation episode ended.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EpisodeOutcome {
    /// Statistics of the episode.
    pub stats: EpisodeStats,
    /// Ended by a termination (a fall or a simulation failure).
    pub fell: bool,
    /// Ended early because the caller's `stop` said so (a success, usually).
    pub stopped: bool,
    /// Robot mass during the episode, kg.
    pub mass: f32,
    /// Sum of the episode's rewards (every term × dt, as in training).
    pub episode_return: f64,
}

/// Runs the episode each env of `envs` has been reset into (`obs` holds their first
/// observations, `[n × obs_dim]`) until it ends by termination, time-out or `stop(i, env)`
/// (checked after every step). `policy(obs [m × obs_dim], actions [m × act_dim])` is called
/// once per step for the `m` envs still running, in env order.
pub fn run_episodes<T: Task>(
    envs: &mut [LeggedEnv<T>],
    mut obs: Vec<f32>,
    mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
    mut stop: impl FnMut(usize, &LeggedEnv<T>) -> bool,
) -> Result<Vec<EpisodeOutcome>> {
    let n = envs.len();
    let Some(first) = envs.first() else { return Ok(Vec::new()) };
    let (od, ad, nt) = (first.observation_space().dim(), first.action_space().dim(), first.reward_terms().len());
    let mut alive = vec![true; n];
    let mut left = n;
    let mut out = vec![EpisodeOutcome::default(); n];
    let mut returns = vec![0.0f64; n];
    let mut batch = vec![0.0f32; n * od];
    let mut actions = vec![0.0f32; n * ad];
    while left > 0 {
        let mut m = 0;
        for i in (0..n).filter(|&i| alive[i]) {
            batch[m * od..(m + 1) * od].copy_from_slice(&obs[i * od..(i + 1) * od]);
            m += 1;
        }
        policy(&batch[..m * od], &mut actions[..m * ad])?;
        // the envs step in parallel, each alone (so the result is the same whatever the
        // thread count); `stop` then runs in env order
        let mut running: Vec<(usize, &mut LeggedEnv<T>, &mut [f32])> =
            envs.iter_mut().zip(obs.chunks_mut(od)).enumerate().filter(|(i, _)| alive[*i]).map(|(i, (e, o))| (i, e, o)).collect();
        let steps: Vec<(usize, Step)> = running
            .par_iter_mut()
            .enumerate()
            .map(|(k, (i, e, o))| {
                let mut terms = vec![0.0f32; nt];
                (*i, e.step_into(&actions[k * ad..(k + 1) * ad], o, &mut terms))
            })
            .collect();
        drop(running);
        for (i, st) in steps {
            returns[i] += st.reward as f64;
            let stopped = !st.terminated && stop(i, &envs[i]);
            if st.terminated || st.truncated || stopped {
                out[i] = EpisodeOutcome {
                    stats: envs[i].stats(),
                    fell: st.terminated,
                    stopped,
                    mass: envs[i].mass(),
                    episode_return: returns[i],
                };
                alive[i] = false;
                left -= 1;
            }
        }
    }
    Ok(out)
}

/// Success figures of the evaluation episodes on one terrain level.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct LevelResult {
    /// Terrain row.
    pub level: usize,
    /// The level's characteristic height (riser, box height), m.
    pub height: f32,
    pub episodes: usize,
    /// Share of episodes that ended by the task's success predicate.
    pub success_rate: f64,
    /// Share that fell.
    pub fall_rate: f64,
    /// Mean mechanical cost of transport of the episodes that moved more than 0.5 m (NaN when
    /// none did).
    pub cot: f64,
}

/// Highest `height` among the levels with a success rate of at least `rate` (0 when none).
pub fn max_height_with_success(levels: &[LevelResult], rate: f64) -> f32 {
    levels.iter().filter(|l| l.success_rate >= rate).map(|l| l.height).fold(0.0, f32::max)
}

/// The evaluation copy of `cfg` — randomization, observation noise and the curriculum off,
/// only grid column `column` built — and its terrain. Errors on a terrain that is not a grid.
pub fn level_eval_config<T: Task>(cfg: &LeggedConfig<T::Params>, column: usize) -> Result<(LeggedConfig<T::Params>, TerrainMap)> {
    let mut cfg = cfg.clone();
    cfg.randomization.enabled = false;
    cfg.observation_noise = false;
    cfg.curriculum.enabled = false;
    let Terrain::Grid(grid) = &mut cfg.sim.terrain else {
        return Err(Error::Config { field: "sim.terrain".into(), msg: format!("{} is evaluated per level of a Grid terrain", T::NAME) });
    };
    grid.column = Some(column);
    let map = cfg.sim.terrain.build()?;
    Ok((cfg, map))
}

/// The `episodes` envs of terrain row `row`: env `i` is built with index `i`, put on the
/// row, prepared by `setup` and reset with `derive_seed(seed, row·episodes + i)`; with their
/// first observations `[episodes × obs_dim]`.
pub fn level_envs<T: Task>(
    cfg: &LeggedConfig<T::Params>,
    row: usize,
    episodes: usize,
    seed: u64,
    setup: impl Fn(&mut LeggedEnv<T>),
) -> Result<(Vec<LeggedEnv<T>>, Vec<f32>)> {
    let mut envs = Vec::with_capacity(episodes);
    let mut obs = Vec::new();
    for i in 0..episodes {
        let mut e = LeggedEnv::<T>::with_index(cfg.clone(), i)?;
        e.set_level(row);
        setup(&mut e);
        obs.extend(e.reset(Some(derive_seed(seed, (row * episodes + i) as u64))));
        envs.push(e);
    }
    Ok((envs, obs))
}

/// Evaluates on every row of `cfg`'s grid terrain (column `column`), `episodes` episodes
/// each, with randomization, observation noise and the curriculum off: `setup` prepares each
/// env before its reset (a fixed command, say), `success(env)` ends an episode as a success,
/// `height(tile)` names the level. Env `i` of row `r` resets with `derive_seed(seed, r·episodes + i)`.
#[allow(clippy::too_many_arguments)] // what to run, where, how often, and three task hooks
pub fn evaluate_levels<T: Task>(
    cfg: &LeggedConfig<T::Params>,
    column: usize,
    episodes: usize,
    seed: u64,
    mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
    setup: impl Fn(&mut LeggedEnv<T>),
    success: impl Fn(&LeggedEnv<T>) -> bool,
    height: impl Fn(&TileGeometry) -> f32,
) -> Result<Vec<LevelResult>> {
    let (cfg, map) = level_eval_config::<T>(cfg, column)?;
    let mut out = Vec::with_capacity(map.rows());
    for row in 0..map.rows() {
        let (mut envs, obs) = level_envs(&cfg, row, episodes, seed, &setup)?;
        let res = run_episodes(&mut envs, obs, &mut policy, |_, e| success(e))?;
        let n = episodes.max(1) as f64;
        let cots: Vec<f64> = res.iter().filter(|o| o.stats.distance > 0.5).map(|o| o.stats.cost_of_transport(o.mass as f64)).collect();
        out.push(LevelResult {
            level: row,
            height: map.tile(row, column).map_or(f32::NAN, |t| height(&t.geometry)),
            episodes,
            success_rate: res.iter().filter(|o| o.stopped).count() as f64 / n,
            fall_rate: res.iter().filter(|o| o.fell).count() as f64 / n,
            cot: if cots.is_empty() { f64::NAN } else { cots.iter().sum::<f64>() / cots.len() as f64 },
        });
    }
    Ok(out)
}
