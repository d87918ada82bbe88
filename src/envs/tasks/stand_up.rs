//! Stand-up: rear up on the hind legs, both front feet at least `target_height` (default
//! 0.3 m) above the ground, and hold the pose for `hold_s` (default 2 s) without falling — the
//! stand-up scenario of video-to-locomotion-amp.md, with a hand-written reward (its "Simple
//! Reward" style: the task and the usual regularizers, no motion prior).
//!
//! No velocity commands (the command slot of the observation reads 0). Task observation (1):
//! the time the pose has been held so far, s, divided by `hold_s` and clipped to 1.5.
//! Success (evaluation): the pose held for `hold_s` without a fall.

use crate::envs::legged::{Commands, EpisodeOutcome, LeggedConfig, LeggedCore, LeggedEnv, RewardWeights, Task, run_episodes};
use crate::envs::{Env, derive_seed};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Parameters of the stand-up task (`[env.task]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StandUpParams {
    /// Height of both front feet above the terrain under them that counts as "up", m. Default 0.3.
    pub target_height: f32,
    /// How long the pose must be held, s. Default 2.
    pub hold_s: f32,
    /// Weight of `front_feet_height`: Σ_front min(z_foot / target, 1) / 2. Default 1.
    pub front_feet_height: f32,
    /// Weight of `stand_pose`: 1 while both front feet are up. Default 2.
    pub stand_pose: f32,
    /// Weight of `rear_feet_contact`: share of rear feet on the ground. Default 0.5.
    pub rear_feet_contact: f32,
    /// Weight of `base_lin_vel_xy_l2`: `v_x² + v_y²` (stay in place). Default −1.
    pub base_lin_vel_xy_l2: f32,
    /// Weight of `ang_vel_z_l2`: `ω_z²`. Default −0.1.
    pub ang_vel_z_l2: f32,
    /// Weight of `termination`: 1 on the step that ends the episode by a fall (Isaac Lab's
    /// termination penalty; without it, pitching up hard and falling pays). Default −200.
    pub termination: f32,
}

impl Default for StandUpParams {
    fn default() -> Self {
        StandUpParams {
            target_height: 0.3,
            hold_s: 2.0,
            front_feet_height: 1.0,
            stand_pose: 2.0,
            rear_feet_contact: 0.5,
            base_lin_vel_xy_l2: -1.0,
            ang_vel_z_l2: -0.1,
            termination: -200.0,
        }
    }
}

/// The stand-up task.
pub struct StandUp {
    /// Time both front feet have been up without interruption, s.
    held: f32,
    /// Longest uninterrupted hold of the episode, s.
    best_hold: f32,
    front: [usize; 2],
    rear: [usize; 2],
}

/// The stand-up environment.
pub type StandUpEnv = LeggedEnv<StandUp>;
/// Its configuration.
pub type StandUpConfig = LeggedConfig<StandUpParams>;

/// Reward terms of the stand-up task.
pub const STAND_UP_TERMS: [&str; 9] = [
    "front_feet_height",
    "stand_pose",
    "rear_feet_contact",
    "base_lin_vel_xy_l2",
    "ang_vel_z_l2",
    "dof_torques_l2",
    "dof_acc_l2",
    "action_rate_l2",
    "termination",
];

impl StandUp {
    /// Heights of the two front feet above the terrain under them, m.
    pub fn front_feet_heights(&self, core: &LeggedCore<StandUpParams>) -> [f32; 2] {
        let feet = &core.feet_pos;
        let t = core.sim.terrain();
        self.front.map(|f| feet[f].z - t.height(feet[f].x, feet[f].y))
    }
    /// Whether both front feet are above the target height.
    pub fn is_up(&self, core: &LeggedCore<StandUpParams>) -> bool {
        self.front_feet_heights(core).iter().all(|&h| h >= core.cfg.task.target_height)
    }
    /// Time the pose has been held without interruption, s.
    pub fn held(&self) -> f32 {
        self.held
    }
    /// Longest uninterrupted hold of the episode so far, s.
    pub fn best_hold(&self) -> f32 {
        self.best_hold
    }
}

impl Task for StandUp {
    type Params = StandUpParams;
    const NAME: &'static str = "stand_up";

    fn default_config() -> StandUpConfig {
        StandUpConfig {
            episode_length_s: 8.0,
            commands: Commands {
                lin_vel_x: (0.0, 0.0),
                lin_vel_y: (0.0, 0.0),
                ang_vel_z: (0.0, 0.0),
                resampling_time_range: (10.0, 10.0),
                rel_standing_envs: 0.0,
                min_lin_vel_xy: 0.0,
                rel_corner_envs: 0.0,
            },
            rewards: RewardWeights { dof_torques_l2: -1e-4, action_rate_l2: -0.01, dof_acc_l2: -2.5e-7, ..RewardWeights::default() },
            ..StandUpConfig::default()
        }
    }

    fn new(core: &LeggedCore<StandUpParams>) -> Result<Self> {
        let p = &core.cfg.task;
        if !(p.target_height > 0.0 && p.target_height < 2.0) {
            return Err(Error::Config { field: "task.target_height".into(), msg: format!("must be in (0, 2) m, got {}", p.target_height) });
        }
        if !(p.hold_s > 0.0) {
            return Err(Error::Config { field: "task.hold_s".into(), msg: format!("must be positive, got {}", p.hold_s) });
        }
        if core.nf != 4 {
            return Err(Error::Config {
                field: "sim.robot.feet".into(),
                msg: format!("stand-up needs a quadruped (4 feet), got {}", core.nf),
            });
        }
        // feet in leg order FR, FL, RR, RL: the front pair first
        Ok(StandUp { held: 0.0, best_hold: 0.0, front: [0, 1], rear: [2, 3] })
    }

    fn reward_terms(&self) -> &'static [&'static str] {
        &STAND_UP_TERMS
    }

    fn obs_dim(&self) -> usize {
        1
    }

    fn write_obs(&self, core: &LeggedCore<StandUpParams>, out: &mut [f32]) {
        out[0] = (self.held / core.cfg.task.hold_s).min(1.5);
    }
    fn mirror_obs(&self) -> Option<Vec<(usize, f32)>> {
        Some(vec![(0, 1.0)])
    }
    fn obs_note(&self) -> (&'static str, &'static str) {
        ("hold_progress", "time the pose has been held / hold_s, capped at 1.5")
    }

    fn save_state(&self) -> Result<Vec<u8>> {
        crate::envs::state::encode(&(self.held, self.best_hold))
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        (self.held, self.best_hold) = crate::envs::state::decode(bytes, "stand_up task")?;
        Ok(())
    }
    fn reset(&mut self, core: &mut LeggedCore<StandUpParams>) -> crate::envs::legged::Spawn {
        self.held = 0.0;
        self.best_hold = 0.0;
        core.default_spawn()
    }

    fn rewards(&mut self, core: &LeggedCore<StandUpParams>, values: &mut [f32]) {
        let p = &core.cfg.task;
        let r = &core.cfg.rewards;
        let h = self.front_feet_heights(core);
        let height = h.iter().map(|&z| (z / p.target_height).clamp(0.0, 1.0)).sum::<f32>() / 2.0;
        let up = h.iter().all(|&z| z >= p.target_height);
        let rear = self.rear.iter().filter(|&&f| core.contacts[f]).count() as f32 / 2.0;
        let v = core.lin_vel;
        values.copy_from_slice(&[
            p.front_feet_height * height,
            p.stand_pose * up as u8 as f32,
            p.rear_feet_contact * rear,
            p.base_lin_vel_xy_l2 * (v.x * v.x + v.y * v.y),
            p.ang_vel_z_l2 * core.ang_vel.z * core.ang_vel.z,
            r.dof_torques_l2 * core.dof_torques_l2(),
            r.dof_acc_l2 * core.dof_acc_l2(),
            r.action_rate_l2 * core.action_rate_l2(),
            p.termination * core.fell() as u8 as f32,
        ]);
    }

    fn after_step(&mut self, core: &mut LeggedCore<StandUpParams>) {
        self.held = if self.is_up(core) { self.held + core.policy_dt } else { 0.0 };
        self.best_hold = self.best_hold.max(self.held);
    }
}

/// Evaluation figures of the stand-up task (`eval.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StandUpEval {
    /// Episodes run.
    pub episodes: usize,
    /// Share of episodes that held the pose for `hold_s` without a fall.
    pub success_rate: f64,
    /// Mean over episodes of the longest uninterrupted hold, s (capped at `hold_s`: an
    /// episode stops at success).
    pub mean_hold_s: f64,
    /// Share of episodes that ended in a fall.
    pub fall_rate: f64,
}

/// Runs `episodes` evaluation episodes (no randomization, no noise, no pushes) and reports
/// success, hold time and falls. `policy` as in [`run_episodes`].
pub fn evaluate(
    cfg: &StandUpConfig,
    episodes: usize,
    seed: u64,
    policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
) -> Result<StandUpEval> {
    let mut cfg = cfg.clone();
    cfg.randomization.enabled = false;
    cfg.observation_noise = false;
    let mut envs = Vec::with_capacity(episodes);
    let mut obs = Vec::new();
    for i in 0..episodes {
        let mut e = StandUpEnv::with_index(cfg.clone(), i)?;
        obs.extend(e.reset(Some(derive_seed(seed, i as u64))));
        envs.push(e);
    }
    let hold = cfg.task.hold_s;
    let out: Vec<EpisodeOutcome> = run_episodes(&mut envs, obs, policy, |_, e| e.task().held() >= hold)?;
    let n = episodes.max(1) as f64;
    Ok(StandUpEval {
        episodes,
        success_rate: out.iter().filter(|o| o.stopped).count() as f64 / n,
        mean_hold_s: envs.iter().map(|e| e.task().best_hold().min(hold) as f64).sum::<f64>() / n,
        fall_rate: out.iter().filter(|o| o.fell).count() as f64 / n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::check_env;
    use crate::sim::BaseState;
    use rapier3d::prelude::{Rotation, Vector};

    fn env() -> StandUpEnv {
        let mut c = StandUp::default_config();
        c.randomization.enabled = false;
        c.observation_noise = false;
        StandUpEnv::new(c).unwrap()
    }

    #[test]
    fn stand_up_passes_check_env_and_rejects_bad_params() {
        let mut c = StandUp::default_config();
        c.episode_length_s = 1.0;
        check_env(&mut StandUpEnv::new(c.clone()).unwrap()).unwrap();
        c.task.target_height = -1.0;
        let e = StandUpEnv::new(c).err().expect("negative height").to_string();
        assert!(e.contains("task.target_height"), "{e}");
    }

    #[test]
    fn a_reared_robot_is_up_and_a_standing_one_is_not() {
        let mut e = env();
        e.reset(Some(0));
        assert!(!e.task().is_up(e.core()), "standing on four feet");
        // nose up by 60°, rear feet near the ground: the front feet are high in the air
        let pitch = Rotation::from_rotation_y(-60f32.to_radians());
        e.core_mut().place(BaseState { orientation: pitch, ..BaseState::at(Vector::new(0.0, 0.0, 0.45)) });
        let h = e.task().front_feet_heights(e.core());
        assert!(h.iter().all(|&z| z > 0.3), "front feet at {h:?}");
        assert!(e.task().is_up(e.core()));
    }

    #[test]
    fn the_hold_timer_counts_up_while_up_and_restarts_when_down() {
        let mut e = env();
        e.reset(Some(0));
        let a = [0.0f32; 12];
        e.step(&a);
        assert_eq!(e.task().held(), 0.0);
        let pitch = Rotation::from_rotation_y(-60f32.to_radians());
        e.core_mut().place(BaseState { orientation: pitch, ..BaseState::at(Vector::new(0.0, 0.0, 0.45)) });
        // the timer runs from the pose the step ends in: give it one step while the pose lasts
        e.step(&a);
        let up = e.task().is_up(e.core());
        assert_eq!(e.task().held() > 0.0, up);
        assert!(e.task().best_hold() >= e.task().held());
    }
}
