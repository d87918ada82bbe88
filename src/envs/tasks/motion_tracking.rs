//! Motion tracking: follow a reference clip frame by frame, rewarded by DeepMimic-style
//! `exp(−k·err²)` terms — VMP's stage 2 (algorithms.md §5) when the policy is conditioned on
//! the latent of the reference window, or plain tracking conditioned on the next reference
//! frame (the ablation without the motion prior).
//!
//! The reference ([`TrackingReference`]) is attached after the env is built
//! ([`MotionTrackingEnv::set_tracking_reference`]); without one the env tracks the default pose
//! standing still. Each episode starts at a random frame of a clip drawn by weight (reference
//! state initialization); the reference advances one frame per policy step, looping clips wrap,
//! others hold their last frame. The command slot of the observation carries the reference
//! base velocity `(v_x, v_y, ω_z)` of the target frame (so `lin_vel_error` in the episode
//! statistics is the velocity tracking error). Task observation: with `latent_dim > 0` the
//! reference latent of the target frame (`latent_dim` values), else the target frame's
//! features ([`crate::motion::Frame::features_into`], `13 + 2J + 3F` values; joint positions
//! relative to the default pose).
//!
//! Reward terms (each `exp(−k·e)` with `e` the squared error named, times its weight):
//! `track_joint_pos` (Σ over joints), `track_joint_vel` (Σ), `track_root_height`,
//! `track_root_orientation` (angle between the robot's and the reference's gravity direction
//! in the base frame, squared), `track_lin_vel`, `track_ang_vel` (base frame, ‖·‖²),
//! `track_foot_pos` (Σ over feet of ‖·‖², base frame, feet by forward kinematics), and the
//! regularizers `dof_torques_l2`, `dof_acc_l2`, `action_rate_l2` (weights from `[env.rewards]`).

use crate::envs::legged::{Commands, LeggedConfig, LeggedCore, LeggedEnv, RewardWeights, Task, run_episodes};
use crate::envs::{Env, derive_seed};
use crate::motion::{Frame, LoopMode, MotionLibrary, feature_dim};
use crate::{Error, Result};
use rand::Rng;
use rapier3d::prelude::{Rotation, Vector};
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Parameters of the tracking task (`[env.task]`): weight and scale `k` of every term,
/// conditioning, feed-forward and early termination. The default scales (2 on the joint sum,
/// 10 on the feet, 50 on the height) are broader than Peng et al. 2020's imitation terms (5,
/// 40, 20), so that the errors of an untrained policy still give a gradient.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionTrackingParams {
    /// Width of the reference latent in the observation; 0: condition on the target frame's
    /// features instead. Must match the attached reference. Default 0.
    pub latent_dim: usize,
    pub joint_pos_weight: f32,
    pub joint_pos_scale: f32,
    pub joint_vel_weight: f32,
    pub joint_vel_scale: f32,
    pub root_height_weight: f32,
    pub root_height_scale: f32,
    pub root_orientation_weight: f32,
    pub root_orientation_scale: f32,
    pub lin_vel_weight: f32,
    pub lin_vel_scale: f32,
    pub ang_vel_weight: f32,
    pub ang_vel_scale: f32,
    pub foot_pos_weight: f32,
    pub foot_pos_scale: f32,
    /// Early termination when the mean absolute joint error exceeds this, rad (DeepMimic's
    /// early termination beyond falls); ≤ 0 turns it off. Default 0.5.
    pub max_joint_error: f32,
    /// Centre the action on the target frame's joint positions (`q* = q̂ + action_scale·a`:
    /// the reference as feed-forward, the policy's action a correction) instead of the
    /// default pose. Default true.
    pub feedforward: bool,
}

impl Default for MotionTrackingParams {
    fn default() -> Self {
        MotionTrackingParams {
            latent_dim: 0,
            joint_pos_weight: 0.6,
            joint_pos_scale: 2.0,
            joint_vel_weight: 0.1,
            joint_vel_scale: 0.05,
            root_height_weight: 0.1,
            root_height_scale: 50.0,
            root_orientation_weight: 0.1,
            root_orientation_scale: 5.0,
            lin_vel_weight: 0.15,
            lin_vel_scale: 4.0,
            ang_vel_weight: 0.05,
            ang_vel_scale: 0.5,
            foot_pos_weight: 0.2,
            foot_pos_scale: 10.0,
            max_joint_error: 0.5,
            feedforward: true,
        }
    }
}

/// One clip on the policy's time grid with its per-frame latents.
#[derive(Clone, Debug)]
pub struct ReferenceClip {
    pub name: String,
    /// Wraps at the end (else the last frame is held).
    pub looping: bool,
    /// Sampling weight (from the clip).
    pub weight: f64,
    /// Frames at `k·dt`.
    pub frames: Vec<Frame>,
    /// `[frames × latent_dim]`, empty without latents.
    pub latents: Vec<f32>,
    /// [`Frame::features_into`] of every frame, `[frames × (13 + 2J + 3F)]` (the frame
    /// conditioning, computed once).
    pub features: Vec<f32>,
}

impl ReferenceClip {
    fn new(name: String, looping: bool, weight: f64, frames: Vec<Frame>) -> ReferenceClip {
        let mut features = Vec::new();
        frames.iter().for_each(|f| f.features_into(&mut features));
        ReferenceClip { name, looping, weight, frames, latents: Vec::new(), features }
    }
}

/// The clips a tracking env follows, resampled at its policy period, with optional latents.
#[derive(Clone, Debug)]
pub struct TrackingReference {
    pub clips: Vec<ReferenceClip>,
    /// Policy period the frames are spaced at, s.
    pub dt: f64,
    /// Latent width (0 without latents).
    pub latent_dim: usize,
}

impl TrackingReference {
    /// The clips of `lib` resampled at `dt` (s), without latents.
    pub fn new(lib: &MotionLibrary, dt: f64) -> Result<TrackingReference> {
        let clips = lib
            .clips()
            .iter()
            .map(|c| Ok(ReferenceClip::new(c.name.clone(), c.loop_mode == LoopMode::Wrap, c.weight, c.resample(dt)?)))
            .collect::<Result<Vec<_>>>()?;
        Ok(TrackingReference { clips, dt, latent_dim: 0 })
    }
    /// The clips as `(name, looping, frames)`, the form latents are computed from
    /// (`algos::vmp::TrainedVae::reference_latents`).
    pub fn clip_frames(&self) -> Vec<(String, bool, Vec<Frame>)> {
        self.clips.iter().map(|c| (c.name.clone(), c.looping, c.frames.clone())).collect()
    }
    /// Attaches one `[frames × dim]` latent table per clip; errors on a count or shape that
    /// does not match.
    pub fn with_latents(mut self, dim: usize, latents: Vec<Vec<f32>>) -> Result<TrackingReference> {
        if latents.len() != self.clips.len() {
            return Err(Error::invalid(
                "TrackingReference::with_latents",
                format!("{} tables for {} clips", latents.len(), self.clips.len()),
            ));
        }
        for (c, l) in self.clips.iter_mut().zip(latents) {
            if l.len() != c.frames.len() * dim {
                return Err(Error::shape("TrackingReference::with_latents (clip latents)", &[l.len()], &[c.frames.len(), dim]));
            }
            c.latents = l;
        }
        self.latent_dim = dim;
        Ok(self)
    }
    /// Index of the clip named `name`.
    pub fn clip_index(&self, name: &str) -> Option<usize> {
        self.clips.iter().position(|c| c.name == name)
    }
}

/// Per-step tracking errors, summed over an episode (see [`TrackingErrors::mean`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackingErrors {
    /// Steps summed.
    pub steps: usize,
    /// Mean absolute joint position error, rad.
    pub joint_pos: f64,
    /// Mean absolute joint velocity error, rad/s.
    pub joint_vel: f64,
    /// Absolute base height error, m.
    pub root_height: f64,
    /// Angle between the robot's and the reference's up direction, rad.
    pub root_orientation: f64,
    /// Base linear velocity error ‖·‖ (base frame), m/s.
    pub lin_vel: f64,
    /// Base angular velocity error ‖·‖, rad/s.
    pub ang_vel: f64,
    /// Mean foot position error ‖·‖ (base frame), m.
    pub foot_pos: f64,
}

impl TrackingErrors {
    /// Adds every error of `o` (not the step count).
    fn add(&mut self, o: &TrackingErrors) {
        self.joint_pos += o.joint_pos;
        self.joint_vel += o.joint_vel;
        self.root_height += o.root_height;
        self.root_orientation += o.root_orientation;
        self.lin_vel += o.lin_vel;
        self.ang_vel += o.ang_vel;
        self.foot_pos += o.foot_pos;
    }
    /// The sums divided by the step count (all zero without steps).
    pub fn mean(&self) -> TrackingErrors {
        let n = self.steps.max(1) as f64;
        TrackingErrors {
            steps: self.steps,
            joint_pos: self.joint_pos / n,
            joint_vel: self.joint_vel / n,
            root_height: self.root_height / n,
            root_orientation: self.root_orientation / n,
            lin_vel: self.lin_vel / n,
            ang_vel: self.ang_vel / n,
            foot_pos: self.foot_pos / n,
        }
    }
}

/// The tracking task.
pub struct MotionTracking {
    reference: Option<Arc<TrackingReference>>,
    /// Standing still in the default pose: the reference without one attached.
    stand: ReferenceClip,
    /// Clip and frame of the current state.
    clip: usize,
    frame: usize,
    /// Evaluation: the clip every episode plays and its first frame.
    pinned: Option<(usize, usize)>,
    errors: TrackingErrors,
    /// Mean absolute joint error of the last step, rad.
    last_joint_error: f32,
    /// `task.latent_dim`: fixes the observation width at construction.
    latent_width: usize,
    /// `task.feedforward`.
    feedforward: bool,
}

/// The tracking environment.
pub type MotionTrackingEnv = LeggedEnv<MotionTracking>;
/// Its configuration.
pub type MotionTrackingConfig = LeggedConfig<MotionTrackingParams>;

/// Reward terms of the tracking task.
pub const TRACKING_TERMS: [&str; 10] = [
    "track_joint_pos",
    "track_joint_vel",
    "track_root_height",
    "track_root_orientation",
    "track_lin_vel",
    "track_ang_vel",
    "track_foot_pos",
    "dof_torques_l2",
    "dof_acc_l2",
    "action_rate_l2",
];

/// The squared errors of the robot's state against `target`, in the order of the tracking
/// terms, and the absolute errors of [`TrackingErrors`].
struct StepErrors {
    sq: [f32; 7],
    abs: [f64; 7],
}

impl MotionTracking {
    fn clips_len(&self) -> usize {
        self.reference.as_ref().map_or(1, |r| r.clips.len())
    }
    fn clip(&self, clip: usize) -> &ReferenceClip {
        match &self.reference {
            Some(r) => &r.clips[clip],
            None => &self.stand,
        }
    }
    fn frames(&self, clip: usize) -> &[Frame] {
        &self.clip(clip).frames
    }
    /// Index of the frame after `k` in `clip` (wrapping or held at the end).
    fn next_index(&self, clip: usize, k: usize) -> usize {
        let n = self.frames(clip).len();
        let looping = self.clip(clip).looping;
        if k + 1 < n {
            k + 1
        } else if looping {
            0
        } else {
            n - 1
        }
    }
    /// The frame the robot should reach at the end of the coming step.
    pub fn target(&self) -> &Frame {
        &self.frames(self.clip)[self.next_index(self.clip, self.frame)]
    }
    /// Clip and frame index of the current state.
    pub fn phase(&self) -> (usize, usize) {
        (self.clip, self.frame)
    }
    /// The tracking errors summed over the current episode.
    pub fn errors(&self) -> TrackingErrors {
        self.errors
    }
    /// The attached reference.
    pub fn reference(&self) -> Option<&Arc<TrackingReference>> {
        self.reference.as_ref()
    }

    fn step_errors(&self, core: &LeggedCore<MotionTrackingParams>) -> StepErrors {
        let t = self.target();
        let q = core.sim.joint_pos();
        let qd = core.sim.joint_vel();
        let nj = core.nj as f64;
        let (mut sq_q, mut abs_q, mut sq_qd, mut abs_qd) = (0.0f32, 0.0f64, 0.0f32, 0.0f64);
        for j in 0..core.nj {
            let e = q[j] - t.joint_pos[j];
            sq_q += e * e;
            abs_q += e.abs() as f64;
            let e = qd[j] - t.joint_vel[j];
            sq_qd += e * e;
            abs_qd += e.abs() as f64;
        }
        let base = core.sim.base_state();
        let h = base.position.z - core.sim.terrain().height(base.position.x, base.position.y);
        let eh = h - t.base_pos[2];
        // up direction in the base frame: the robot's from its projected gravity, the
        // reference's from its quaternion (yaw does not matter)
        let [x, y, z, w] = t.base_quat;
        let up_ref = Rotation::from_xyzw(x, y, z, w).normalize().inverse() * Vector::Z;
        let up = -core.gravity;
        let angle = up.dot(up_ref).clamp(-1.0, 1.0).acos();
        let ev = core.lin_vel - Vector::from(t.base_lin_vel);
        let ew = core.ang_vel - Vector::from(t.base_ang_vel);
        let feet = core.sim.robot().feet_positions(q);
        let (mut sq_f, mut abs_f) = (0.0f32, 0.0f64);
        for (f, p) in feet.iter().enumerate() {
            let d = Vector::new(p[0] - t.foot_pos[3 * f], p[1] - t.foot_pos[3 * f + 1], p[2] - t.foot_pos[3 * f + 2]);
            sq_f += d.length_squared();
            abs_f += d.length() as f64;
        }
        StepErrors {
            sq: [sq_q, sq_qd, eh * eh, angle * angle, ev.length_squared(), ew.length_squared(), sq_f],
            abs: [
                abs_q / nj,
                abs_qd / nj,
                eh.abs() as f64,
                angle as f64,
                ev.length() as f64,
                ew.length() as f64,
                abs_f / feet.len().max(1) as f64,
            ],
        }
    }

    fn set_command(&self, core: &mut LeggedCore<MotionTrackingParams>) {
        let t = self.target();
        core.command = [t.base_lin_vel[0], t.base_lin_vel[1], t.base_ang_vel[2]];
    }
}

impl MotionTrackingEnv {
    /// Attaches the reference clips (shared by all envs); the next reset starts from them.
    /// Errors when the joint or foot counts differ from the robot's, or the latent width from
    /// `task.latent_dim`.
    pub fn set_tracking_reference(&mut self, reference: Arc<TrackingReference>) -> Result<()> {
        let c = self.core();
        let want = c.cfg.task.latent_dim;
        if reference.latent_dim != want {
            return Err(Error::Config {
                field: "task.latent_dim".into(),
                msg: format!("is {want}, the reference carries latents of {}", reference.latent_dim),
            });
        }
        let Some(first) = reference.clips.first() else { return Err(Error::invalid("set_tracking_reference", "no clips")) };
        if first.frames.first().is_none_or(|f| f.joint_pos.len() != c.nj || f.foot_pos.len() != 3 * c.nf) {
            return Err(Error::invalid(
                "set_tracking_reference",
                format!("clips are not for a robot of {} joints and {} feet", c.nj, c.nf),
            ));
        }
        if (reference.dt - c.policy_dt as f64).abs() > 1e-6 {
            return Err(Error::invalid(
                "set_tracking_reference",
                format!("frames every {} s, the policy steps every {} s", reference.dt, c.policy_dt),
            ));
        }
        self.task_mut().reference = Some(reference);
        self.task_mut().clip = 0;
        self.task_mut().frame = 0;
        Ok(())
    }
    /// Evaluation: every episode plays clip `c` from frame `k` for `Some((c, k))` (clamped
    /// to the reference); `None`: random starts again.
    pub fn pin_clip(&mut self, clip: Option<(usize, usize)>) {
        self.task_mut().pinned = clip;
    }
}

impl Task for MotionTracking {
    type Params = MotionTrackingParams;
    const NAME: &'static str = "motion_tracking";

    fn default_config() -> MotionTrackingConfig {
        MotionTrackingConfig {
            episode_length_s: 10.0,
            commands: Commands {
                lin_vel_x: (0.0, 0.0),
                lin_vel_y: (0.0, 0.0),
                ang_vel_z: (0.0, 0.0),
                resampling_time_range: (1e6, 1e6),
                rel_standing_envs: 0.0,
                min_lin_vel_xy: 0.0,
                rel_corner_envs: 0.0,
            },
            rewards: RewardWeights { dof_torques_l2: -1e-4, action_rate_l2: -0.01, dof_acc_l2: -2.5e-7, ..RewardWeights::default() },
            ..MotionTrackingConfig::default()
        }
    }

    fn new(core: &LeggedCore<MotionTrackingParams>) -> Result<Self> {
        let p = &core.cfg.task;
        for (f, v) in [
            ("joint_pos_scale", p.joint_pos_scale),
            ("joint_vel_scale", p.joint_vel_scale),
            ("root_height_scale", p.root_height_scale),
            ("root_orientation_scale", p.root_orientation_scale),
            ("lin_vel_scale", p.lin_vel_scale),
            ("ang_vel_scale", p.ang_vel_scale),
            ("foot_pos_scale", p.foot_pos_scale),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(Error::Config { field: format!("task.{f}"), msg: format!("must be finite and ≥ 0, got {v}") });
            }
        }
        let q0 = core.default_pose.clone();
        let feet: Vec<f32> = core.sim.robot().feet_positions(&q0).iter().flatten().copied().collect();
        let stand = Frame {
            base_pos: [0.0, 0.0, core.stand_height],
            base_quat: [0.0, 0.0, 0.0, 1.0],
            joint_vel: vec![0.0; core.nj],
            joint_pos: q0,
            foot_vel: vec![0.0; 3 * core.nf],
            foot_pos: feet,
            base_lin_vel: [0.0; 3],
            base_ang_vel: [0.0; 3],
        };
        Ok(MotionTracking {
            reference: None,
            stand: ReferenceClip::new("stand".into(), true, 1.0, vec![stand]),
            clip: 0,
            frame: 0,
            pinned: None,
            errors: TrackingErrors::default(),
            last_joint_error: 0.0,
            latent_width: p.latent_dim,
            feedforward: p.feedforward,
        })
    }

    fn reward_terms(&self) -> &'static [&'static str] {
        &TRACKING_TERMS
    }

    fn obs_dim(&self) -> usize {
        match self.latent_width {
            0 => feature_dim(self.stand.frames[0].joint_pos.len(), self.stand.frames[0].foot_pos.len() / 3),
            d => d,
        }
    }

    fn write_obs(&self, core: &LeggedCore<MotionTrackingParams>, out: &mut [f32]) {
        let k = self.next_index(self.clip, self.frame);
        if self.latent_width > 0 {
            match &self.reference {
                Some(r) => {
                    let d = r.latent_dim;
                    out.copy_from_slice(&r.clips[self.clip].latents[k * d..(k + 1) * d]);
                }
                None => out.fill(0.0),
            }
            return;
        }
        let d = out.len();
        out.copy_from_slice(&self.clip(self.clip).features[k * d..(k + 1) * d]);
        for (o, q0) in out[13..].iter_mut().zip(&core.default_pose) {
            *o -= q0;
        }
    }

    fn obs_note(&self) -> (&'static str, &'static str) {
        if self.latent_width > 0 {
            ("reference_latent", "VAE latent mean of the reference window centred on the target frame")
        } else {
            ("reference_frame", "the target frame's features (joint positions relative to the default pose)")
        }
    }

    fn mirror_obs(&self) -> Option<Vec<(usize, f32)>> {
        None // a latent has no left–right mirror
    }

    fn reset(&mut self, core: &mut LeggedCore<MotionTrackingParams>) -> crate::envs::legged::Spawn {
        self.errors = TrackingErrors::default();
        self.last_joint_error = 0.0;
        match self.pinned {
            Some((c, k)) => {
                self.clip = c.min(self.clips_len() - 1);
                self.frame = k.min(self.frames(self.clip).len() - 1);
            }
            None => {
                self.clip = match &self.reference {
                    Some(r) => {
                        let total: f64 = r.clips.iter().map(|c| c.weight).sum();
                        let mut u = core.rng.random::<f64>() * total;
                        r.clips
                            .iter()
                            .position(|c| {
                                u -= c.weight;
                                u < 0.0
                            })
                            .unwrap_or(r.clips.len() - 1)
                    }
                    None => 0,
                };
                self.frame = core.rng.random_range(0..self.frames(self.clip).len());
            }
        }
        core.default_spawn()
    }

    fn start_frame(&mut self, _core: &mut LeggedCore<MotionTrackingParams>) -> Option<Frame> {
        Some(self.frames(self.clip)[self.frame].clone())
    }

    fn action_centre(&self) -> Option<&[f32]> {
        self.feedforward.then(|| self.target().joint_pos.as_slice())
    }

    fn resample_command(&mut self, core: &mut LeggedCore<MotionTrackingParams>) {
        self.set_command(core);
    }

    fn rewards(&mut self, core: &LeggedCore<MotionTrackingParams>, values: &mut [f32]) {
        let p = &core.cfg.task;
        let r = &core.cfg.rewards;
        let e = self.step_errors(core);
        let terms = [
            (p.joint_pos_weight, p.joint_pos_scale),
            (p.joint_vel_weight, p.joint_vel_scale),
            (p.root_height_weight, p.root_height_scale),
            (p.root_orientation_weight, p.root_orientation_scale),
            (p.lin_vel_weight, p.lin_vel_scale),
            (p.ang_vel_weight, p.ang_vel_scale),
            (p.foot_pos_weight, p.foot_pos_scale),
        ];
        for (i, ((w, k), sq)) in terms.iter().zip(e.sq).enumerate() {
            values[i] = w * (-k * sq).exp();
        }
        values[7] = r.dof_torques_l2 * core.dof_torques_l2();
        values[8] = r.dof_acc_l2 * core.dof_acc_l2();
        values[9] = r.action_rate_l2 * core.action_rate_l2();
        let s = &mut self.errors;
        s.steps += 1;
        s.joint_pos += e.abs[0];
        s.joint_vel += e.abs[1];
        s.root_height += e.abs[2];
        s.root_orientation += e.abs[3];
        s.lin_vel += e.abs[4];
        s.ang_vel += e.abs[5];
        s.foot_pos += e.abs[6];
        self.last_joint_error = e.abs[0] as f32;
    }

    fn after_step(&mut self, core: &mut LeggedCore<MotionTrackingParams>) {
        self.frame = self.next_index(self.clip, self.frame);
        self.set_command(core);
    }

    fn terminated(&self, core: &LeggedCore<MotionTrackingParams>) -> bool {
        let m = core.cfg.task.max_joint_error;
        m > 0.0 && self.last_joint_error > m
    }

    fn metric_names(&self) -> &'static [&'static str] {
        &["joint_pos_error"]
    }
    fn metrics_into(&self, _core: &LeggedCore<MotionTrackingParams>, out: &mut [f32]) {
        out[0] = self.last_joint_error;
    }

    fn save_state(&self) -> Result<Vec<u8>> {
        crate::envs::state::encode(&(self.clip, self.frame, self.errors, self.last_joint_error))
    }
    fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let (clip, frame, errors, last): (usize, usize, TrackingErrors, f32) = crate::envs::state::decode(bytes, "motion_tracking task")?;
        if clip >= self.clips_len() || frame >= self.frames(clip).len() {
            return Err(Error::invalid(
                "motion_tracking task state",
                format!("clip {clip} frame {frame} is not in the attached reference"),
            ));
        }
        (self.clip, self.frame, self.errors, self.last_joint_error) = (clip, frame, errors, last);
        Ok(())
    }
}

/// Tracking figures of one clip played from its first frame (`eval.json`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ClipTracking {
    pub clip: String,
    /// Mean errors over the steps played.
    pub errors: TrackingErrors,
    /// Whether the episode ended early (a fall or the joint-error termination).
    pub fell: bool,
}

/// Evaluation of a tracking policy: every clip of `clips` (indices into the reference) played
/// once from its first frame for `seconds` (looping clips) or its length, no randomization or
/// noise.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TrackingEval {
    pub clips: Vec<ClipTracking>,
    /// Mean over the clips of each clip's mean error (`steps`: the steps of all clips).
    pub mean: TrackingErrors,
    pub fall_rate: f64,
}

/// Plays each clip of `clips` once under `policy` (as in [`run_episodes`]) and reports the
/// tracking errors per clip and their mean.
pub fn evaluate(
    cfg: &MotionTrackingConfig,
    reference: &Arc<TrackingReference>,
    clips: &[usize],
    seconds: f64,
    seed: u64,
    policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
) -> Result<TrackingEval> {
    let mut cfg = cfg.clone();
    cfg.randomization.enabled = false;
    cfg.observation_noise = false;
    let mut envs = Vec::with_capacity(clips.len());
    let mut obs = Vec::new();
    let mut steps = Vec::with_capacity(clips.len());
    for (i, &c) in clips.iter().enumerate() {
        let clip = reference.clips.get(c).ok_or_else(|| Error::invalid("motion_tracking::evaluate", format!("no clip {c}")))?;
        let mut e = MotionTrackingEnv::with_index(cfg.clone(), i)?;
        e.set_tracking_reference(reference.clone())?;
        e.pin_clip(Some((c, 0)));
        obs.extend(e.reset(Some(derive_seed(seed, i as u64))));
        let n = if clip.looping { (seconds / reference.dt).round() as usize } else { clip.frames.len() - 1 };
        steps.push(n.max(1));
        envs.push(e);
    }
    let out = run_episodes(&mut envs, obs, policy, |i, e| e.task().errors().steps >= steps[i])?;
    let mut r = TrackingEval::default();
    let mut sum = TrackingErrors::default();
    for ((e, o), &c) in envs.iter().zip(&out).zip(clips) {
        let m = e.task().errors().mean();
        sum.add(&m);
        r.fall_rate += o.fell as u8 as f64;
        r.clips.push(ClipTracking { clip: reference.clips[c].name.clone(), errors: m, fell: o.fell });
    }
    // the mean over clips: each clip's mean error counts once, whatever its length
    sum.steps = clips.len();
    r.mean = sum.mean();
    r.mean.steps = r.clips.iter().map(|c| c.errors.steps).sum();
    r.fall_rate /= clips.len().max(1) as f64;
    Ok(r)
}

#[cfg(test)]
#[path = "motion_tracking_tests.rs"]
mod tests;
