//! Humanoid walk: the small 20-joint humanoid `assets/robots/zbot_like.toml` follows
//! base-velocity commands on flat ground — the task of minimal-humanoid-walking.md, with its
//! reward terms by name, the exponential-moving-average velocity tracking of its §4.2 as an
//! option, torso tilt and height terminations, and an evaluation of its table 1 (30 rollouts,
//! a random command each) plus tracking errors and the reward-hacking detectors of
//! [`crate::envs::legged::GaitTrace`].
//!
//! Observation: the shared legged layout ([`crate::envs::legged`]), 72 values for the 20
//! joints with one past action; no task observations. Episodes end (terminated) on torso
//! contact, a flip, a tilt beyond [`HumanoidParams::max_tilt`], a base lower than
//! [`HumanoidParams::min_base_height`] or a simulation failure, and are truncated after 20 s
//! (1000 policy steps at 50 Hz).

use crate::envs::legged::{
    Commands, EpisodeOutcome, GaitTrace, HackingReport, HackingThresholds, LeggedConfig, LeggedCore, LeggedEnv, Noise, Randomization, Task,
    run_episodes,
};
use crate::envs::{Env, derive_seed};
use crate::sim::SimConfig;
use crate::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Parameters of the humanoid walk (`[env.task]`): the weights of its reward terms (per
/// second, as every term's), their kernels, and the terminations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HumanoidParams {
    /// `exp(−‖cmd_xy − v_xy‖²/σ²)` (base frame; `v` the EMA with `tracking_ema_alpha`). Default 1.5.
    pub tracking_lin_vel: f32,
    /// `exp(−(cmd_yaw − ω_z)²/σ²)`. Default 0.5.
    pub tracking_ang_vel: f32,
    /// `v_z²`. Default −1.
    pub lin_vel_z: f32,
    /// `Σ (a − a_prev)²`. Default −0.01.
    pub action_rate: f32,
    /// `Σ |q − q_default|` over all joints, rad. Default −0.1.
    pub similar_to_default: f32,
    /// `(h − h_target)²` of the base height above the ground, m². Default −50.
    pub base_height: f32,
    /// `Σ_feet (t_air − threshold)` at each touchdown, 0 under a standing command (paid only
    /// at touchdowns, so a foot held up earns nothing). Default 1.
    pub feet_air_time: f32,
    /// Added to the paper's terms: `g_x² + g_y²` of the projected gravity. Default −1.
    pub flat_orientation: f32,
    /// Added to the paper's terms: 1 on the step that ends the episode by a fall. Default −50.
    pub termination: f32,
    /// σ² of both tracking kernels. Default 0.25.
    pub tracking_sigma: f32,
    /// Target of `base_height`, m; `None`: the standing height of the default pose.
    pub base_height_target: Option<f32>,
    /// Air-time threshold of `feet_air_time`, s. Default 0.25.
    pub feet_air_time_threshold: f32,
    /// EMA velocity tracking (§4.2 of the paper): the tracking terms compare the command with
    /// `v̄ ← α·v + (1 − α)·v̄` (planar velocity and yaw rate) instead of the instantaneous
    /// velocity. 0 (default): off; the paper tried 0.182 (≈ 10 steps) and 0.0392 (≈ 50).
    pub tracking_ema_alpha: f32,
    /// Tilt of the torso from upright that ends the episode, rad. Default 0.8.
    pub max_tilt: f32,
    /// Base height above the ground below which the episode ends, m. Default 0.2.
    pub min_base_height: f32,
}

impl Default for HumanoidParams {
    fn default() -> Self {
        HumanoidParams {
            tracking_lin_vel: 1.5,
            tracking_ang_vel: 0.5,
            lin_vel_z: -1.0,
            action_rate: -0.01,
            similar_to_default: -0.1,
            base_height: -50.0,
            feet_air_time: 1.0,
            flat_orientation: -1.0,
            termination: -50.0,
            tracking_sigma: 0.25,
            base_height_target: None,
            feet_air_time_threshold: 0.25,
            tracking_ema_alpha: 0.0,
            max_tilt: 0.8,
            min_base_height: 0.2,
        }
    }
}

/// Reward terms of the humanoid walk: the paper's seven, then the two it lacked.
pub const HUMANOID_TERMS: [&str; 9] = [
    "tracking_lin_vel",
    "tracking_ang_vel",
    "lin_vel_z",
    "action_rate",
    "similar_to_default",
    "base_height",
    "feet_air_time",
    "flat_orientation",
    "termination",
];

/// The humanoid walk task.
pub struct HumanoidWalk {
    /// EMA of the base-frame planar velocity and yaw rate (`tracking_ema_alpha > 0`).
    ema: [f32; 3],
    target_height: f32,
}

/// The humanoid walk environment.
pub type HumanoidEnv = LeggedEnv<HumanoidWalk>;
/// Its configuration.
pub type HumanoidConfig = LeggedConfig<HumanoidParams>;

impl HumanoidWalk {
    /// Whether the torso is tilted past `max_tilt` or too low.
    pub fn fallen(core: &LeggedCore<HumanoidParams>) -> bool {
        let p = &core.cfg.task;
        -core.gravity.z < p.max_tilt.cos() || core.base_height() < p.min_base_height
    }
    /// The velocity the tracking terms compare with the command: `(v_x, v_y, ω_z)`, base frame.
    pub fn tracked_velocity(&self, core: &LeggedCore<HumanoidParams>) -> [f32; 3] {
        if core.cfg.task.tracking_ema_alpha > 0.0 { self.ema } else { [core.lin_vel.x, core.lin_vel.y, core.ang_vel.z] }
    }
}

impl Task for HumanoidWalk {
    type Params = HumanoidParams;
    const NAME: &'static str = "humanoid_walk";

    fn default_config() -> HumanoidConfig {
        HumanoidConfig {
            sim: SimConfig::zbot_like(),
            episode_length_s: 20.0,
            commands: Commands {
                lin_vel_x: (-0.2, 0.4),
                lin_vel_y: (-0.15, 0.15),
                ang_vel_z: (-0.5, 0.5),
                resampling_time_range: (8.0, 12.0),
                rel_standing_envs: 0.05,
                min_lin_vel_xy: 0.05,
                rel_corner_envs: 0.0,
            },
            randomization: Randomization {
                enabled: true,
                friction_range: (0.5, 1.25),
                added_mass_range: (-0.1, 0.2),
                push_interval_s: (10.0, 15.0),
                push_vel_xy: 0.2,
            },
            noise: Noise::default(),
            ..HumanoidConfig::default()
        }
    }

    fn new(core: &LeggedCore<HumanoidParams>) -> Result<Self> {
        let p = &core.cfg.task;
        let bad = |field: &str, msg: String| Err(Error::Config { field: format!("task.{field}"), msg });
        if !(0.0..=1.0).contains(&p.tracking_ema_alpha) {
            return bad("tracking_ema_alpha", format!("must lie in [0, 1], got {}", p.tracking_ema_alpha));
        }
        if !(p.tracking_sigma > 0.0) {
            return bad("tracking_sigma", format!("must be positive, got {}", p.tracking_sigma));
        }
        if !(p.max_tilt > 0.0 && p.max_tilt < std::f32::consts::PI) {
            return bad("max_tilt", format!("must lie in (0, π) rad, got {}", p.max_tilt));
        }
        if !(p.min_base_height >= 0.0) {
            return bad("min_base_height", format!("must be ≥ 0 m, got {}", p.min_base_height));
        }
        let ground = core.sim.terrain().height(0.0, 0.0);
        let target_height = p.base_height_target.unwrap_or(core.stand_height - ground);
        Ok(HumanoidWalk { ema: [0.0; 3], target_height })
    }

    fn reward_terms(&self) -> &'static [&'static str] {
        &HUMANOID_TERMS
    }

    fn reset(&mut self, core: &mut LeggedCore<HumanoidParams>) -> crate::envs::legged::Spawn {
        self.ema = [0.0; 3];
        core.default_spawn()
    }

    fn rewards(&mut self, core: &LeggedCore<HumanoidParams>, values: &mut [f32]) {
        let p = &core.cfg.task;
        let a = p.tracking_ema_alpha;
        if a > 0.0 {
            let v = [core.lin_vel.x, core.lin_vel.y, core.ang_vel.z];
            for (e, x) in self.ema.iter_mut().zip(v) {
                *e = a * x + (1.0 - a) * *e;
            }
        }
        let [vx, vy, wz] = self.tracked_velocity(core);
        let lin = core.track_lin_vel_xy_exp_of(vx, vy, p.tracking_sigma);
        let ang = core.track_ang_vel_z_exp_of(wz, p.tracking_sigma);
        let h = core.base_height() - self.target_height;
        let g = core.gravity;
        let fell = core.fell() || Self::fallen(core);
        values.copy_from_slice(&[
            p.tracking_lin_vel * lin,
            p.tracking_ang_vel * ang,
            p.lin_vel_z * core.lin_vel.z * core.lin_vel.z,
            p.action_rate * core.action_rate_l2(),
            p.similar_to_default * core.joint_deviation_l1(),
            p.base_height * h * h,
            p.feet_air_time * core.feet_air_time(p.feet_air_time_threshold, p.feet_air_time_threshold),
            p.flat_orientation * (g.x * g.x + g.y * g.y),
            p.termination * fell as u8 as f32,
        ]);
    }

    fn terminated(&self, core: &LeggedCore<HumanoidParams>) -> bool {
        Self::fallen(core)
    }

    fn save_state(&self) -> Result<Vec<u8>> {
        crate::envs::state::encode(&self.ema)
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        self.ema = crate::envs::state::decode(bytes, "humanoid_walk task")?;
        Ok(())
    }
}

/// One evaluation rollout.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Rollout {
    /// The command `(vx, vy, yaw rate)` held for the episode.
    pub command: [f32; 3],
    /// Episode return (every term × dt, as in training).
    pub reward: f64,
    /// Policy steps until the episode ended.
    pub episode_length: u64,
    pub fell: bool,
    /// Mean `|v_xy − cmd_xy|`, m/s, and mean `|ω_z − cmd_yaw|`, rad/s.
    pub lin_vel_error: f64,
    pub yaw_rate_error: f64,
    pub hacking: HackingReport,
}

/// Table 1 of minimal-humanoid-walking.md, tracking errors and the hacking detectors
/// (`eval.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct HumanoidEval {
    /// Rollouts with a random command each (the table's protocol).
    pub rollouts: usize,
    pub mean_reward: f64,
    pub std_reward: f64,
    pub min_reward: f64,
    pub max_reward: f64,
    pub median_reward: f64,
    pub mean_episode_length: f64,
    pub std_episode_length: f64,
    pub min_episode_length: u64,
    pub max_episode_length: u64,
    pub median_episode_length: f64,
    /// The episode length limit, policy steps.
    pub max_steps: usize,
    pub fall_rate: f64,
    /// Mean tracking errors over the random-command rollouts.
    pub lin_vel_error: f64,
    pub yaw_rate_error: f64,
    /// Mean planar tracking error over the forward commands `vx ∈ {0.1, 0.2, 0.3, 0.4}` m/s.
    pub forward_lin_vel_error: f64,
    /// Rollouts (random and forward) flagged per hack, and those flagged at all.
    pub hacking_counts: std::collections::BTreeMap<String, usize>,
    pub hacking_rollouts: usize,
    /// The verdict: no rollout flagged, mean episode length ≥ 90 % of the limit,
    /// forward tracking error ≤ 0.15 m/s.
    pub walks: bool,
    pub random: Vec<Rollout>,
    pub forward: Vec<Rollout>,
}

/// The forward commands of [`HumanoidEval::forward_lin_vel_error`].
pub const FORWARD_COMMANDS: [[f32; 3]; 4] = [[0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0], [0.4, 0.0, 0.0]];

/// Runs the episodes of `commands` (no randomization, no noise), each with its command
/// held, and records every rollout with its hacking report; also the episode length limit.
fn rollouts(
    cfg: &HumanoidConfig,
    commands: &[[f32; 3]],
    seed: u64,
    policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
) -> Result<(Vec<Rollout>, usize)> {
    let mut envs = Vec::with_capacity(commands.len());
    let mut obs = Vec::new();
    for (i, c) in commands.iter().enumerate() {
        let mut e = HumanoidEnv::with_index(cfg.clone(), i)?;
        e.set_fixed_command(Some(*c));
        obs.extend(e.reset(Some(derive_seed(seed, i as u64))));
        envs.push(e);
    }
    let mut traces = vec![GaitTrace::default(); commands.len()];
    let out: Vec<EpisodeOutcome> = run_episodes(&mut envs, obs, policy, |i, e| {
        traces[i].push_core(e.core());
        false
    })?;
    let th = HackingThresholds::default();
    let max_steps = envs.first().and_then(|e| e.max_episode_steps()).unwrap_or(0);
    let runs = commands
        .iter()
        .zip(out)
        .zip(&traces)
        .map(|((c, o), tr)| Rollout {
            command: *c,
            reward: o.episode_return,
            episode_length: o.stats.steps,
            fell: o.fell,
            lin_vel_error: o.stats.mean_lin_vel_error(),
            yaw_rate_error: o.stats.mean_yaw_rate_error(),
            hacking: tr.report(&th),
        })
        .collect();
    Ok((runs, max_steps))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

fn mean_std(v: &[f64]) -> (f64, f64) {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    (m, (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt())
}

/// The paper's evaluation: `episodes` rollouts (30 in the paper), each with a command drawn
/// uniformly from the config's command ranges (seeded by `seed`), plus the forward commands
/// [`FORWARD_COMMANDS`]; randomization and observation noise off.
pub fn evaluate(
    cfg: &HumanoidConfig,
    episodes: usize,
    seed: u64,
    mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
) -> Result<HumanoidEval> {
    let mut cfg = cfg.clone();
    cfg.randomization.enabled = false;
    cfg.observation_noise = false;
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 0xC0DE));
    let c = &cfg.commands;
    let draw = |rng: &mut ChaCha8Rng, (lo, hi): (f32, f32)| if hi > lo { rng.random_range(lo..hi) } else { lo };
    let commands: Vec<[f32; 3]> =
        (0..episodes).map(|_| [draw(&mut rng, c.lin_vel_x), draw(&mut rng, c.lin_vel_y), draw(&mut rng, c.ang_vel_z)]).collect();
    let (random, _) = rollouts(&cfg, &commands, seed, &mut policy)?;
    let (forward, max_steps) = rollouts(&cfg, &FORWARD_COMMANDS, derive_seed(seed, 1), &mut policy)?;
    let rewards: Vec<f64> = random.iter().map(|r| r.reward).collect();
    let lengths: Vec<f64> = random.iter().map(|r| r.episode_length as f64).collect();
    let (mean_reward, std_reward) = mean_std(&rewards);
    let (mean_episode_length, std_episode_length) = mean_std(&lengths);
    let n = random.len().max(1) as f64;
    let mut hacking_counts = std::collections::BTreeMap::new();
    for r in random.iter().chain(&forward) {
        for f in &r.hacking.flags {
            *hacking_counts.entry(f.clone()).or_insert(0) += 1;
        }
    }
    let hacking_rollouts = random.iter().chain(&forward).filter(|r| r.hacking.hacking()).count();
    let forward_lin_vel_error = forward.iter().map(|r| r.lin_vel_error).sum::<f64>() / forward.len().max(1) as f64;
    Ok(HumanoidEval {
        rollouts: random.len(),
        mean_reward,
        std_reward,
        min_reward: rewards.iter().copied().fold(f64::INFINITY, f64::min),
        max_reward: rewards.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        median_reward: median(rewards.clone()),
        mean_episode_length,
        std_episode_length,
        min_episode_length: random.iter().map(|r| r.episode_length).min().unwrap_or(0),
        max_episode_length: random.iter().map(|r| r.episode_length).max().unwrap_or(0),
        median_episode_length: median(lengths),
        max_steps,
        fall_rate: random.iter().filter(|r| r.fell).count() as f64 / n,
        lin_vel_error: random.iter().map(|r| r.lin_vel_error).sum::<f64>() / n,
        yaw_rate_error: random.iter().map(|r| r.yaw_rate_error).sum::<f64>() / n,
        forward_lin_vel_error,
        walks: hacking_rollouts == 0 && mean_episode_length >= 0.9 * max_steps as f64 && forward_lin_vel_error <= 0.15,
        hacking_counts,
        hacking_rollouts,
        random,
        forward,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::check_env;

    fn env() -> HumanoidEnv {
        let mut c = HumanoidWalk::default_config();
        c.randomization.enabled = false;
        c.observation_noise = false;
        HumanoidEnv::new(c).unwrap()
    }

    #[test]
    fn humanoid_passes_check_env_and_rejects_bad_params() {
        let mut c = HumanoidWalk::default_config();
        c.episode_length_s = 1.0;
        check_env(&mut HumanoidEnv::new(c.clone()).unwrap()).unwrap();
        c.task.tracking_ema_alpha = 1.5;
        let e = HumanoidEnv::new(c).err().expect("alpha above 1").to_string();
        assert!(e.contains("task.tracking_ema_alpha"), "{e}");
    }

    #[test]
    fn humanoid_observation_is_the_shared_layout_with_named_joints() {
        let e = env();
        assert_eq!(e.observation_space().dim(), 72);
        let names = crate::envs::feature_names(&e.observation_terms());
        assert_eq!(names.len(), 72);
        assert_eq!(names[12 + 3], "joint_pos_rel.left_knee");
        assert_eq!(names[12 + 20 + 9], "joint_vel.right_knee");
        assert!(e.mirror().is_ok(), "the humanoid is symmetric");
    }

    /// Under zero actions (the PD holds the default pose) the humanoid stands the whole
    /// episode: it is not terminated by its own tilt or height rules.
    #[test]
    #[cfg_attr(debug_assertions, ignore = "physics: run with --release")]
    fn standing_still_survives_and_earns_no_air_time() {
        let mut e = env();
        e.set_fixed_command(Some([0.0, 0.0, 0.0]));
        e.reset(Some(1));
        let a = vec![0.0; 20];
        let k = e.reward_terms().iter().position(|t| *t == "feet_air_time").unwrap();
        for _ in 0..250 {
            let r = e.step(&a);
            assert!(!r.terminated, "fell while holding the default pose");
            assert_eq!(r.info.terms[k], 0.0);
        }
        assert!(e.core().contacts.iter().all(|&c| c), "both soles down");
    }

    #[test]
    fn ema_tracking_lags_the_instantaneous_velocity() {
        let mut c = HumanoidWalk::default_config();
        c.randomization.enabled = false;
        c.observation_noise = false;
        c.task.tracking_ema_alpha = 0.0392;
        let mut e = HumanoidEnv::new(c).unwrap();
        e.reset(Some(0));
        let fwd = e.sim().base_state().orientation * rapier3d::prelude::Vector::X;
        e.core_mut().sim.set_base_velocity(fwd * 0.5, rapier3d::prelude::Vector::ZERO);
        e.step(&[0.0; 20]);
        let v = e.core().lin_vel.x;
        let tracked = e.task().tracked_velocity(e.core())[0];
        assert!(v.abs() > 0.05 && (tracked - 0.0392 * v).abs() < 1e-5, "v {v}, EMA {tracked}");
    }
}
