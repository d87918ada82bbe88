//! Evaluation of a walking policy: the fixed command sweep, its tracking errors, falls and
//! cost of transport.

use super::{WalkConfig, WalkEnv};
use crate::Result;
use crate::envs::Env;
use crate::envs::legged::run_episodes;
use serde::{Deserialize, Serialize};

/// The evaluation sweep: vx ∈ {−1, −0.5, 0, 0.5, 1} × vy ∈ {−0.5, 0, 0.5} × yaw ∈ {−1, 0, 1}.
pub fn sweep_commands() -> Vec<[f32; 3]> {
    let mut out = Vec::with_capacity(45);
    for vx in [-1.0, -0.5, 0.0, 0.5, 1.0] {
        for vy in [-0.5, 0.0, 0.5] {
            for yaw in [-1.0, 0.0, 1.0] {
                out.push([vx, vy, yaw]);
            }
        }
    }
    out
}

/// The figures of the evaluation sweep (`eval.json` of the walk example).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SweepResult {
    /// Mean over commands of the per-episode mean `‖v_xy − cmd_xy‖`, m/s.
    pub lin_vel_error: f64,
    /// Mean over commands of the per-episode mean `|ω_z − cmd_yaw|`, rad/s.
    pub yaw_rate_error: f64,
    /// Share of episodes that ended by a fall (termination) before the time limit.
    pub fall_rate: f64,
    /// Mean mechanical cost of transport over the episodes that moved (commanded `‖v_xy‖ ≥ 0.5`).
    pub cot: f64,
    /// Mean episode length, policy steps.
    pub mean_episode_length: f64,
    /// Per command `(vx, vy, yaw)`: lin error, yaw error, fell, steps.
    pub per_command: Vec<([f32; 3], f64, f64, bool, u64)>,
    /// The largest per-command linear error, m/s.
    #[serde(default)]
    pub worst_lin_vel_error: f64,
    /// The largest per-command yaw-rate error, rad/s.
    #[serde(default)]
    pub worst_yaw_rate_error: f64,
    /// The commands whose episode ended by a fall.
    #[serde(default)]
    pub fell_commands: Vec<[f32; 3]>,
    /// Commands solved: lin error ≤ [`SOLVED_LIN_VEL_ERROR`], yaw error ≤
    /// [`SOLVED_YAW_RATE_ERROR`] and no fall.
    #[serde(default)]
    pub solved: usize,
    #[serde(default)]
    pub num_commands: usize,
}

/// A sweep command counts as solved below this mean linear error, m/s.
pub const SOLVED_LIN_VEL_ERROR: f64 = 0.25;
/// ... and below this mean yaw-rate error, rad/s (and without a fall).
pub const SOLVED_YAW_RATE_ERROR: f64 = 0.35;

impl SweepResult {
    /// Fills the worst-case fields (worst errors, fallen commands, solved count) from
    /// `per_command`.
    pub fn fill_worst_case(&mut self) {
        let pc = &self.per_command;
        self.worst_lin_vel_error = pc.iter().map(|r| r.1).fold(0.0, f64::max);
        self.worst_yaw_rate_error = pc.iter().map(|r| r.2).fold(0.0, f64::max);
        self.fell_commands = pc.iter().filter(|r| r.3).map(|r| r.0).collect();
        self.solved = pc.iter().filter(|r| r.1 <= SOLVED_LIN_VEL_ERROR && r.2 <= SOLVED_YAW_RATE_ERROR && !r.3).count();
        self.num_commands = pc.len();
    }
}

/// Runs one episode per sweep command ([`sweep_commands`]) with `cfg` made deterministic for
/// evaluation (no randomization, no pushes, no observation noise, the command held fixed)
/// and returns the figures. `policy(obs [n × obs_dim], actions [n × act_dim])` is called once
/// per policy step for the envs still running (`n` shrinks as episodes end).
pub fn evaluate_sweep(cfg: &WalkConfig, seed: u64, policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>) -> Result<SweepResult> {
    let mut cfg = cfg.clone();
    cfg.randomization.enabled = false;
    cfg.observation_noise = false;
    let cmds = sweep_commands();
    let mut envs = Vec::with_capacity(cmds.len());
    let mut obs = Vec::new();
    for (i, c) in cmds.iter().enumerate() {
        let mut e = WalkEnv::new(cfg.clone())?;
        e.set_fixed_command(Some(*c));
        obs.extend(e.reset(Some(crate::envs::derive_seed(seed, i as u64))));
        envs.push(e);
    }
    let outcomes = run_episodes(&mut envs, obs, policy, |_, _| false)?;
    let mut r = SweepResult::default();
    let (mut cot_sum, mut cot_n) = (0.0, 0usize);
    for (c, o) in cmds.iter().zip(&outcomes) {
        let s = o.stats;
        let (le, ye) = (s.mean_lin_vel_error(), s.mean_yaw_rate_error());
        r.lin_vel_error += le;
        r.yaw_rate_error += ye;
        r.fall_rate += o.fell as u8 as f64;
        r.mean_episode_length += s.steps as f64;
        if c[0].hypot(c[1]) >= 0.5 && s.distance > 0.0 {
            cot_sum += s.cost_of_transport(o.mass as f64);
            cot_n += 1;
        }
        r.per_command.push((*c, le, ye, o.fell, s.steps));
    }
    let n = cmds.len() as f64;
    r.lin_vel_error /= n;
    r.yaw_rate_error /= n;
    r.fall_rate /= n;
    r.mean_episode_length /= n;
    r.cot = if cot_n > 0 { cot_sum / cot_n as f64 } else { f64::NAN };
    r.fill_worst_case();
    Ok(r)
}
