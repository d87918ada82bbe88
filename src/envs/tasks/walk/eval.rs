//! Evaluation of a walking policy: per-episode mechanical statistics, the cost of transport
//! and the fixed command sweep.

use super::{NUM_JOINTS, OBS_DIM, REWARD_TERMS, WalkConfig, WalkEnv};
use crate::Result;
use crate::envs::Env;
use serde::{Deserialize, Serialize};

/// Per-episode mechanical statistics (for the cost of transport).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct WalkStats {
    /// `∫ Σ_joints [τ·q̇]⁺ dt`, J.
    pub positive_work: f64,
    /// Horizontal distance travelled by the base, m.
    pub distance: f64,
    /// Simulated time, s.
    pub time: f64,
    /// Σ |v_xy − cmd_xy| over policy steps (for the mean tracking error), m/s.
    pub lin_vel_error_sum: f64,
    /// Σ |ω_z − cmd_yaw| over policy steps, rad/s.
    pub yaw_rate_error_sum: f64,
    /// Policy steps.
    pub steps: u64,
}

impl WalkStats {
    /// Mechanical cost of transport `Σ[τ·q̇]⁺ / (m·g·distance)` (dimensionless), NaN when the
    /// robot did not move.
    pub fn cost_of_transport(&self, mass: f64) -> f64 {
        self.positive_work / (mass * 9.81 * self.distance)
    }
}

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
}

/// Runs one episode per sweep command ([`sweep_commands`]) with `cfg` made deterministic for
/// evaluation (no randomization, no pushes, no observation noise, the command held fixed)
/// and returns the figures. `policy(obs [n × 48], actions [n × 12])` is called once per
/// policy step for the envs still running (`n` shrinks as episodes end).
pub fn evaluate_sweep(cfg: &WalkConfig, seed: u64, mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>) -> Result<SweepResult> {
    let mut cfg = cfg.clone();
    cfg.randomization.enabled = false;
    cfg.observation_noise = false;
    let cmds = sweep_commands();
    let mut envs = Vec::with_capacity(cmds.len());
    let mut obs = vec![0.0f32; cmds.len() * OBS_DIM];
    for (i, c) in cmds.iter().enumerate() {
        let mut e = WalkEnv::new(cfg.clone())?;
        e.set_fixed_command(Some(*c));
        e.reset_into(Some(crate::envs::derive_seed(seed, i as u64)), &mut obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
        envs.push(e);
    }
    let mut alive: Vec<usize> = (0..envs.len()).collect();
    let mut fell = vec![false; envs.len()];
    let mut batch = vec![0.0f32; envs.len() * OBS_DIM];
    let mut actions = vec![0.0f32; envs.len() * NUM_JOINTS];
    let mut terms = [0.0f32; REWARD_TERMS.len()];
    let mut finals: Vec<Option<WalkStats>> = vec![None; envs.len()];
    while !alive.is_empty() {
        let n = alive.len();
        for (k, &i) in alive.iter().enumerate() {
            batch[k * OBS_DIM..(k + 1) * OBS_DIM].copy_from_slice(&obs[i * OBS_DIM..(i + 1) * OBS_DIM]);
        }
        policy(&batch[..n * OBS_DIM], &mut actions[..n * NUM_JOINTS])?;
        let mut still = Vec::with_capacity(n);
        for (k, &i) in alive.iter().enumerate() {
            let o = &mut obs[i * OBS_DIM..(i + 1) * OBS_DIM];
            let st = envs[i].step_into(&actions[k * NUM_JOINTS..(k + 1) * NUM_JOINTS], o, &mut terms);
            if st.terminated || st.truncated {
                fell[i] = st.terminated;
                finals[i] = Some(envs[i].stats());
            } else {
                still.push(i);
            }
        }
        alive = still;
    }
    let mut r = SweepResult::default();
    let (mut cot_sum, mut cot_n) = (0.0, 0usize);
    for (i, c) in cmds.iter().enumerate() {
        let s = finals[i].unwrap_or_default();
        let steps = s.steps.max(1) as f64;
        let (le, ye) = (s.lin_vel_error_sum / steps, s.yaw_rate_error_sum / steps);
        r.lin_vel_error += le;
        r.yaw_rate_error += ye;
        r.fall_rate += fell[i] as u8 as f64;
        r.mean_episode_length += s.steps as f64;
        if c[0].hypot(c[1]) >= 0.5 && s.distance > 0.0 {
            cot_sum += s.cost_of_transport(envs[i].mass() as f64);
            cot_n += 1;
        }
        r.per_command.push((*c, le, ye, fell[i], s.steps));
    }
    let n = cmds.len() as f64;
    r.lin_vel_error /= n;
    r.yaw_rate_error /= n;
    r.fall_rate /= n;
    r.mean_episode_length /= n;
    r.cot = if cot_n > 0 { cot_sum / cot_n as f64 } else { f64::NAN };
    Ok(r)
}
