//! Batched evaluation episodes: every task's evaluation runs one episode per env with the
//! policy called once per step on the envs still running.

use super::{EpisodeStats, LeggedEnv, Task};
use crate::Result;
use crate::envs::Env;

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
    let mut alive: Vec<usize> = (0..n).collect();
    let mut out = vec![EpisodeOutcome::default(); n];
    let mut batch = vec![0.0f32; n * od];
    let mut actions = vec![0.0f32; n * ad];
    let mut terms = vec![0.0f32; nt];
    while !alive.is_empty() {
        let m = alive.len();
        for (k, &i) in alive.iter().enumerate() {
            batch[k * od..(k + 1) * od].copy_from_slice(&obs[i * od..(i + 1) * od]);
        }
        policy(&batch[..m * od], &mut actions[..m * ad])?;
        let mut still = Vec::with_capacity(m);
        for (k, &i) in alive.iter().enumerate() {
            let o = &mut obs[i * od..(i + 1) * od];
            let st = envs[i].step_into(&actions[k * ad..(k + 1) * ad], o, &mut terms);
            let stopped = !st.terminated && stop(i, &envs[i]);
            if st.terminated || st.truncated || stopped {
                out[i] = EpisodeOutcome { stats: envs[i].stats(), fell: st.terminated, stopped, mass: envs[i].mass() };
            } else {
                still.push(i);
            }
        }
        alive = still;
    }
    Ok(out)
}
