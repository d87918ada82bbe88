//! The beam task's perception module (beam-walking-rl.md §3.1, fig. 2): three depth cameras
//! on the body (front, back, bottom) rendered by [`crate::sim::camera`], and a CNN (the
//! [`ConvEncoder`] of `nets`) trained supervised to map the three images to the 4-D beam
//! state `(θ_h, δ_ct, x_t, x_e)` of [`super::Course::state`].
//!
//! # Images
//! Each mount is rigid in the base frame; its world viewing direction is the base rotation
//! applied to the mount's direction. [`crate::sim::Camera`] has no roll (its image up is the
//! projection of world `+z`), so a body roll turns no image: the few degrees a walking robot
//! rolls are ignored. The three images, all `height × width`, are the CNN's three channels in
//! mount order, each pixel the ray distance divided by `far` (so in `[0, 1]`, 1 = nothing
//! within `far`), row-major per image as [`crate::sim::depth_image`] gives them.
//!
//! # Outputs
//! The state has two jumps: `x_t` reads `−d` as soon as `|x − tip| > d` (likewise `x_e`), so a
//! regression on it would smear the jump. The CNN's six outputs are therefore
//! `(θ_h / θ_scale, δ_ct / d, seen_t, (x − tip) / d, seen_e, (x − end) / d)`: the heading and
//! cross-track distance, and per beam end a "within range" flag (trained towards 1 or 0) and
//! the signed distance, trained only where it is in range. [`BeamPerception::predict`] turns
//! them back into the 4-D state with the paper's rule (`x_t = −d` unless `seen_t > ½`).
//!
//! # Training data
//! [`dataset`] puts the robot of the env config on the elevated course (the last terrain row)
//! at random poses — base x over the whole course, y, yaw, height, roll and pitch around the
//! nominal standing pose, joints around the default pose — renders the three images, adds
//! depth noise (multiplicative Gaussian and dropped pixels reading 0, as stereo and ToF
//! cameras lose them), and labels each sample with the exact state of its base pose. Sample
//! `i` draws from its own seed `derive_seed(seed, i)`, so a dataset is the same whatever the
//! thread count. [`train`] fits the CNN with Adam on a training set and reports the error per
//! component on a held-out set drawn from another seed ([`PerceptionReport`]).

use super::{BeamConfig, BeamEnv, Course};
use crate::envs::{Env, derive_seed};
use crate::nets::{Activation, Checkpoint, ConvEncoder, ConvEncoderConfig, OptimKind, Optimizer, ParamGroup, Tape, Tensor};
use crate::sim::{BaseState, Camera, QuadrupedSim, depth_image};
use crate::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rapier3d::prelude::{Rotation, Vector};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A depth camera fixed to the robot's base.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMount {
    pub name: String,
    /// Optical centre in the base frame (x forward, y left, z up), m. Must lie outside the
    /// robot's colliders (a ray starting inside one reads 0).
    pub offset: [f32; 3],
    /// Viewing direction in the base frame: yaw about +z from +x, rad.
    pub yaw: f32,
    /// Pitch below the base's x-y plane, rad (positive looks down; keep it short of π/2).
    pub pitch: f32,
}

impl CameraMount {
    /// The camera on `sim`'s base at its current pose (vertical field of view in degrees,
    /// image `width × height` pixels).
    pub fn camera(&self, sim: &QuadrupedSim, fov_y_deg: f32, width: usize, height: usize) -> Camera {
        let b = sim.base_state();
        let (cp, sp) = (self.pitch.cos(), self.pitch.sin());
        let dir = Vector::new(self.yaw.cos() * cp, self.yaw.sin() * cp, -sp);
        Camera {
            position: b.position + b.orientation * Vector::from(self.offset),
            forward: b.orientation * dir,
            fov_y: fov_y_deg.to_radians(),
            width,
            height,
        }
    }
}

/// Cameras, CNN shape, training data and optimisation of the perception module.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PerceptionConfig {
    /// The cameras, one CNN channel each. Default: front (above the Go2's head, 35° down),
    /// back (behind the trunk, looking back 35° down), bottom (under the trunk, 80° down,
    /// tilted forward).
    pub mounts: Vec<CameraMount>,
    /// Image columns and rows of every camera. Default 32 × 24.
    pub width: usize,
    pub height: usize,
    /// Vertical field of view, degrees. Default 70.
    pub fov_y_deg: f32,
    /// Depth range, m: farther (or no) surfaces read `far`. Default 2.5.
    pub far: f32,
    /// Conv layers of the encoder (its input shape and its 6 outputs are set from the
    /// cameras). Default conv 16@3×3 pad 1 → pool 2 → conv 32@3×3 pad 1 → pool 2 → FC 128.
    pub channels: Vec<usize>,
    pub hidden: Vec<usize>,
    /// Std of the multiplicative Gaussian depth noise of the training images. Default 0.02.
    pub depth_noise: f32,
    /// Share of training pixels dropped to 0 (no return). Default 0.01.
    pub dropout: f32,
    /// Pose ranges of the samples around the standing pose on the course centre line:
    /// ± m in y, ± rad in yaw, ± m in height, ± rad in roll and pitch, ± rad per joint.
    /// Default 0.35, 0.5, 0.04, 0.1, 0.25. Base x is uniform over the course; y and yaw are
    /// drawn as `±range·u²` (u uniform), so half the samples lie within a quarter of the
    /// range, where the beam is walked.
    pub range_y: f32,
    pub range_yaw: f32,
    pub range_z: f32,
    pub range_tilt: f32,
    pub range_joints: f32,
    /// Scale of the heading output, rad. Default 0.5.
    pub heading_scale: f32,
    /// Training and held-out samples. Default 65536 and 2048.
    pub train_samples: usize,
    pub test_samples: usize,
    /// Passes over the training set, minibatch size and Adam learning rate (halved at 60 %
    /// and 85 % of the epochs). Default 12, 64, 1e-3.
    pub epochs: usize,
    pub batch: usize,
    pub lr: f64,
}

impl Default for PerceptionConfig {
    fn default() -> Self {
        let mount = |name: &str, offset, yaw, pitch: f32| CameraMount { name: name.into(), offset, yaw, pitch: pitch.to_radians() };
        PerceptionConfig {
            mounts: vec![
                mount("front", [0.345, 0.0, 0.02], 0.0, 35.0),
                mount("back", [-0.2, 0.0, 0.02], std::f32::consts::PI, 35.0),
                mount("bottom", [0.1, 0.0, -0.065], 0.0, 80.0),
            ],
            width: 32,
            height: 24,
            fov_y_deg: 70.0,
            far: 2.5,
            channels: vec![16, 32],
            hidden: vec![128],
            depth_noise: 0.02,
            dropout: 0.01,
            range_y: 0.35,
            range_yaw: 0.5,
            range_z: 0.04,
            range_tilt: 0.1,
            range_joints: 0.25,
            heading_scale: 0.5,
            train_samples: 65536,
            test_samples: 2048,
            epochs: 12,
            batch: 64,
            lr: 1e-3,
        }
    }
}

fn bad(field: &str, msg: String) -> Error {
    Error::Config { field: format!("perception.{field}"), msg }
}

impl PerceptionConfig {
    /// Checks the fields (errors name the field).
    pub fn validate(&self) -> Result<()> {
        if self.mounts.is_empty() {
            return Err(bad("mounts", "needs at least one camera".into()));
        }
        for (i, m) in self.mounts.iter().enumerate() {
            if !(m.offset.iter().all(|v| v.is_finite()) && m.yaw.is_finite() && m.pitch.abs() < 1.55) {
                return Err(bad(&format!("mounts[{i}]"), format!("needs a finite offset and |pitch| < 1.55 rad, got {m:?}")));
            }
        }
        if self.width < 8 || self.height < 8 {
            return Err(bad("width", format!("images need at least 8 × 8 pixels, got {} × {}", self.width, self.height)));
        }
        if !(self.fov_y_deg > 1.0 && self.fov_y_deg < 170.0) {
            return Err(bad("fov_y_deg", format!("must lie in (1, 170), got {}", self.fov_y_deg)));
        }
        for (f, v) in [("far", self.far), ("heading_scale", self.heading_scale)] {
            if !(v > 0.0 && v.is_finite()) {
                return Err(bad(f, format!("must be positive, got {v}")));
            }
        }
        for (f, v) in [
            ("depth_noise", self.depth_noise),
            ("range_y", self.range_y),
            ("range_yaw", self.range_yaw),
            ("range_z", self.range_z),
            ("range_tilt", self.range_tilt),
            ("range_joints", self.range_joints),
        ] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(bad(f, format!("must be ≥ 0, got {v}")));
            }
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return Err(bad("dropout", format!("must lie in [0, 1), got {}", self.dropout)));
        }
        if self.train_samples == 0 || self.test_samples == 0 || self.batch == 0 {
            return Err(bad("train_samples", "sample counts and the batch size must be ≥ 1".into()));
        }
        if !(self.lr > 0.0 && self.lr.is_finite()) {
            return Err(bad("lr", format!("must be positive, got {}", self.lr)));
        }
        ConvEncoder::<f32>::feature_shape(&self.encoder()).map(drop)
    }

    /// Floats of one sample: `mounts · height · width`.
    pub fn image_len(&self) -> usize {
        self.mounts.len() * self.height * self.width
    }

    /// The CNN's shape.
    pub fn encoder(&self) -> ConvEncoderConfig {
        let n = self.channels.len();
        ConvEncoderConfig {
            in_channels: self.mounts.len(),
            height: self.height,
            width: self.width,
            channels: self.channels.clone(),
            kernels: vec![3; n],
            strides: vec![1; n],
            paddings: vec![1; n],
            pools: vec![2; n],
            activation: Activation::Elu,
            hidden: self.hidden.clone(),
            latent: OUTPUTS,
            output_activation: Activation::Identity,
        }
    }

    /// The cameras at the current base pose of `sim`.
    pub fn cameras(&self, sim: &QuadrupedSim) -> Vec<Camera> {
        self.mounts.iter().map(|m| m.camera(sim, self.fov_y_deg, self.width, self.height)).collect()
    }

    /// Renders the images of `sim`'s current state into `out` (`image_len` floats, layout in
    /// the module docs), without noise.
    pub fn render_into(&self, sim: &QuadrupedSim, out: &mut [f32]) {
        let px = self.height * self.width;
        for (cam, o) in self.cameras(sim).iter().zip(out.chunks_exact_mut(px)) {
            for (d, v) in depth_image(sim, cam, self.far).into_iter().zip(o) {
                *v = d / self.far;
            }
        }
    }
}

/// Number of CNN outputs (module docs).
const OUTPUTS: usize = 6;

/// The training targets of a state (module docs): `(θ/θs, δ/d, seen_t, dx_t/d, seen_e, dx_e/d)`.
/// `dx` of an end out of range is 0 (and masked out of the loss).
fn targets(state: &[f32; 4], raw_dx: [f32; 2], d: f32, heading_scale: f32) -> [f32; OUTPUTS] {
    let seen = |dx: f32| (dx.abs() <= d) as u8 as f32;
    let (st, se) = (seen(raw_dx[0]), seen(raw_dx[1]));
    [state[0] / heading_scale, state[1] / d, st, st * state[2] / d, se, se * state[3] / d]
}

/// A labelled set of renders.
#[derive(Clone, Debug, Default)]
pub struct Dataset {
    /// `[n × image_len]`, module-docs layout.
    pub images: Vec<f32>,
    /// Exact 4-D states.
    pub states: Vec<[f32; 4]>,
    /// CNN targets, `[n × 6]`.
    pub targets: Vec<f32>,
}

impl Dataset {
    pub fn len(&self) -> usize {
        self.states.len()
    }
    pub fn is_empty(&self) -> bool {
        self.states.is_empty()
    }
}

/// An env on the elevated course (the last row) of `cfg`, randomization off.
fn course_env(cfg: &BeamConfig) -> Result<BeamEnv> {
    let mut cfg = cfg.clone();
    cfg.randomization.enabled = false;
    cfg.curriculum.enabled = false;
    let mut env = BeamEnv::with_index(cfg, 0)?;
    env.set_level(env.config().task.soft_levels + 1);
    env.reset(Some(0));
    Ok(env)
}

/// Puts the robot of `env` at a random pose on the course (module docs) and returns its exact
/// state and the raw distances to the tip and end.
fn place_random(env: &mut BeamEnv, p: &PerceptionConfig, rng: &mut ChaCha8Rng) -> ([f32; 4], [f32; 2]) {
    let c: Course = *env.task().course();
    let d = env.config().task.d_camera;
    let core = env.core_mut();
    let q0 = core.sim.default_pose();
    let mut u = |a: f32| if a > 0.0 { rng.random_range(-a..a) } else { 0.0 };
    let x = c.start + 0.2 + (c.stop - c.start - 0.4) * (0.5 + 0.5 * u(1.0));
    // y and yaw as ±r·u² (u uniform in [0, 1)): half the samples within a quarter of the range
    let y = c.centre_y + u(1.0).signum() * p.range_y * u(1.0).powi(2);
    let yaw = u(1.0).signum() * p.range_yaw * u(1.0).powi(2);
    let (roll, pitch) = (u(p.range_tilt), u(p.range_tilt));
    let q: Vec<f32> = q0.iter().map(|&q| q + u(p.range_joints)).collect();
    let z = core.sim.standing_height(&q0) + u(p.range_z);
    let orientation = Rotation::from_rotation_z(yaw) * Rotation::from_rotation_y(pitch) * Rotation::from_rotation_x(roll);
    core.sim.reset(BaseState { position: Vector::new(x, y, z), orientation, lin_vel: Vector::ZERO, ang_vel: Vector::ZERO }, &q, &[]);
    (c.state(x, y, yaw, d), [x - c.tip, x - c.end])
}

/// `n` labelled renders on the elevated course of `cfg` (module docs), with the depth noise
/// of `p` when `noisy`. Sample `i` is drawn from `derive_seed(seed, i)`.
pub fn dataset(cfg: &BeamConfig, p: &PerceptionConfig, n: usize, seed: u64, noisy: bool) -> Result<Dataset> {
    p.validate()?;
    let len = p.image_len();
    let d = cfg.task.d_camera;
    const CHUNK: usize = 256;
    let chunks: Vec<Result<Dataset>> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|k| {
            let mut env = course_env(cfg)?;
            let range = k * CHUNK..((k + 1) * CHUNK).min(n);
            let mut out = Dataset { images: vec![0.0; range.len() * len], ..Dataset::default() };
            for (i, img) in range.zip(out.images.chunks_exact_mut(len)) {
                let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, i as u64));
                let (state, raw) = place_random(&mut env, p, &mut rng);
                p.render_into(&env.core().sim, img);
                if noisy {
                    for v in img.iter_mut() {
                        if rng.random::<f32>() < p.dropout {
                            *v = 0.0;
                        } else if *v < 1.0 {
                            *v = (*v * (1.0 + p.depth_noise * crate::sim::camera::normal_f32(&mut rng))).clamp(0.0, 1.0);
                        }
                    }
                }
                out.states.push(state);
                out.targets.extend(targets(&state, raw, d, p.heading_scale));
            }
            Ok(out)
        })
        .collect();
    let mut all = Dataset::default();
    for c in chunks {
        let c = c?;
        all.images.extend(c.images);
        all.states.extend(c.states);
        all.targets.extend(c.targets);
    }
    Ok(all)
}

/// Error of the perception module on a set of held-out renders, per state component
/// `(θ_h rad, δ_ct m, x_t m, x_e m)`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ErrorStats {
    pub samples: usize,
    pub mae: [f32; 4],
    pub rmse: [f32; 4],
}

/// Error of the perception module on held-out renders.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PerceptionReport {
    /// Over every held-out sample.
    pub all: ErrorStats,
    /// Over the samples of a robot walking the beam: `|δ_ct| ≤ 0.1 m`, `|θ_h| ≤ 0.3 rad`.
    pub near_centre: ErrorStats,
    /// Share of samples whose "tip in range" / "end in range" call was right.
    pub range_accuracy: [f32; 2],
    /// RMSE of `x_t` and `x_e` near the centre line over the samples whose range call was
    /// right (a wrong call costs up to 2·d and dominates the plain RMSE), m.
    pub near_centre_range_rmse: [f32; 2],
    /// Half-widths of the uniform noise with the standard deviation of the near-centre error
    /// (`√3 · rmse`; for `x_t`, `x_e` the error of the right range calls): what
    /// [`super::BeamParams::state_noise`] adds to the exact state in training so that the
    /// policy meets the CNN's error. The wrong range calls are not modelled.
    pub matched_uniform_noise: [f32; 4],
    /// Mean training loss of the last epoch.
    pub final_train_loss: f32,
}

/// The trained perception module: the cameras and the CNN.
#[derive(Clone, Debug)]
pub struct BeamPerception {
    pub config: PerceptionConfig,
    /// Camera range of the state it predicts, m.
    pub d_camera: f32,
    pub net: ConvEncoder<f32>,
    /// Its held-out error, when it was trained by [`train`] (saved with it).
    pub report: Option<PerceptionReport>,
}

/// The model shipped with the library: trained by `cargo run --release --example
/// beam_perception` (defaults, seed 0) on the default beam config; figures in
/// `docs/results.md`.
const SHIPPED: &[u8] = include_bytes!("../../../assets/perception/beam_depth_cnn.safetensors");

impl BeamPerception {
    /// An untrained module.
    pub fn new(config: PerceptionConfig, d_camera: f32, seed: u64) -> Result<Self> {
        config.validate()?;
        let net = ConvEncoder::new(config.encoder(), &mut ChaCha8Rng::seed_from_u64(seed))?;
        Ok(BeamPerception { config, d_camera, net, report: None })
    }

    /// The model shipped with the library (`assets/perception/beam_depth_cnn.safetensors`,
    /// compiled in): trained by `cargo run --release --example beam_perception` with the
    /// defaults (seed 0) on the default beam config; its figures are in `docs/results.md`.
    pub fn shipped() -> Result<Self> {
        Self::from_checkpoint(&Checkpoint::from_bytes(SHIPPED)?)
    }

    /// Loads a model saved by [`Self::save`]; errors name the file.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        Self::from_checkpoint(&Checkpoint::load(path)?)
    }

    fn from_checkpoint(ck: &Checkpoint) -> Result<Self> {
        let field = |k: &str| ck.metadata.get(k).cloned().ok_or_else(|| ck.mismatch(vec![format!("metadata has no `{k}`")]));
        let config: PerceptionConfig =
            serde_json::from_value(field("perception")?).map_err(|e| ck.mismatch(vec![format!("metadata `perception`: {e}")]))?;
        let d_camera = field("d_camera")?.as_f64().ok_or_else(|| ck.mismatch(vec!["metadata `d_camera` is not a number".into()]))? as f32;
        let mut m = Self::new(config, d_camera, 0)?;
        ck.load_module("net", &mut m.net)?;
        m.report = ck.metadata.get("report").and_then(|r| serde_json::from_value(r.clone()).ok());
        Ok(m)
    }

    /// Saves the weights with the config and the report as metadata.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let mut ck = Checkpoint::new();
        ck.insert_module("net", &self.net);
        ck.metadata = serde_json::json!({ "perception": self.config, "d_camera": self.d_camera, "report": self.report });
        ck.save(path)
    }

    /// The 4-D states of `n` samples of images (`[n × image_len]`).
    pub fn predict(&self, images: &[f32]) -> Result<Vec<[f32; 4]>> {
        let len = self.config.image_len();
        if !images.len().is_multiple_of(len) {
            return Err(Error::invalid(
                "BeamPerception::predict",
                format!("{} image floats is not a multiple of {len} (mounts × height × width)", images.len()),
            ));
        }
        let n = images.len() / len;
        let out = self.net.infer(&Tensor::new(&[n, len], images.to_vec())?)?;
        Ok(out.data().chunks_exact(OUTPUTS).map(|o| self.decode(o)).collect())
    }

    /// Renders `sim`'s cameras and predicts the state.
    pub fn perceive(&self, sim: &QuadrupedSim) -> Result<[f32; 4]> {
        let mut img = vec![0.0; self.config.image_len()];
        self.config.render_into(sim, &mut img);
        Ok(self.predict(&img)?[0])
    }

    fn decode(&self, o: &[f32]) -> [f32; 4] {
        let d = self.d_camera;
        let end = |seen: f32, dx: f32| if seen > 0.5 { (dx * d).clamp(-d, d) } else { -d };
        [o[0] * self.config.heading_scale, (o[1] * d).clamp(-d, d), end(o[2], o[3]), end(o[4], o[5])]
    }

    /// Error figures of the module on `test`.
    pub fn error_on(&self, test: &Dataset) -> Result<PerceptionReport> {
        let pred = self.predict(&test.images)?;
        let stats = |keep: &dyn Fn(&[f32; 4]) -> bool| {
            let (mut n, mut abs, mut sq) = (0usize, [0.0f32; 4], [0.0f32; 4]);
            for (p, s) in pred.iter().zip(&test.states).filter(|(_, s)| keep(s)) {
                n += 1;
                for k in 0..4 {
                    let e = p[k] - s[k];
                    abs[k] += e.abs();
                    sq[k] += e * e;
                }
            }
            let m = n.max(1) as f32;
            ErrorStats { samples: n, mae: abs.map(|v| v / m), rmse: sq.map(|v| (v / m).sqrt()) }
        };
        let all = stats(&|_| true);
        let near = |s: &[f32; 4]| s[1].abs() <= 0.1 && s[0].abs() <= 0.3;
        let near_centre = stats(&near);
        let (mut acc, mut right, mut sq) = ([0.0f32; 2], [0usize; 2], [0.0f32; 2]);
        for ((p, t), s) in pred.iter().zip(test.targets.chunks_exact(OUTPUTS)).zip(&test.states) {
            for k in 0..2 {
                let ok = (p[2 + k] > -self.d_camera) == (t[2 + 2 * k] > 0.5);
                acc[k] += ok as u8 as f32;
                if ok && near(s) {
                    right[k] += 1;
                    sq[k] += (p[2 + k] - s[2 + k]).powi(2);
                }
            }
        }
        let range_rmse = [0, 1].map(|k| (sq[k] / right[k].max(1) as f32).sqrt());
        let r = near_centre.rmse;
        let n = test.len().max(1) as f32;
        Ok(PerceptionReport {
            matched_uniform_noise: [r[0], r[1], range_rmse[0], range_rmse[1]].map(|v| 3f32.sqrt() * v),
            all,
            near_centre,
            range_accuracy: acc.map(|v| v / n),
            near_centre_range_rmse: range_rmse,
            final_train_loss: f32::NAN,
        })
    }
}

/// Renders a training set and a held-out set (seeds `seed` and `seed + 1`), trains a fresh
/// module on the first (minibatch order from `seed`), and reports on the second.
/// `progress(epoch, mean loss)` is called after every epoch.
pub fn train(
    cfg: &BeamConfig,
    p: &PerceptionConfig,
    seed: u64,
    mut progress: impl FnMut(usize, f32),
) -> Result<(BeamPerception, PerceptionReport)> {
    let train_set = dataset(cfg, p, p.train_samples, seed, true)?;
    let test_set = dataset(cfg, p, p.test_samples, seed.wrapping_add(1), false)?;
    let mut m = BeamPerception::new(p.clone(), cfg.task.d_camera, seed)?;
    let mut opt = Optimizer::new(OptimKind::adam(), ParamGroup::new("default", p.lr))?;
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 7));
    let (len, n) = (p.image_len(), train_set.len());
    let mut order: Vec<usize> = (0..n).collect();
    let mut last = f32::NAN;
    for epoch in 0..p.epochs {
        if epoch == p.epochs * 6 / 10 || epoch == p.epochs * 85 / 100 {
            let lr = opt.lr("default").unwrap_or(p.lr) * 0.5;
            opt.set_lr_all(lr)?;
        }
        // Fisher–Yates with the run's generator
        for i in (1..n).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        let (mut sum, mut batches) = (0.0f32, 0usize);
        for idx in order.chunks(p.batch) {
            let b = idx.len();
            let mut x = Vec::with_capacity(b * len);
            let (mut y, mut mask) = (Vec::with_capacity(b * OUTPUTS), Vec::with_capacity(b * OUTPUTS));
            for &i in idx {
                x.extend_from_slice(&train_set.images[i * len..(i + 1) * len]);
                let t = &train_set.targets[i * OUTPUTS..(i + 1) * OUTPUTS];
                y.extend_from_slice(t);
                // the distances count only where their end is in range
                mask.extend([1.0, 1.0, 1.0, t[2], 1.0, t[4]]);
            }
            let mut tape = Tape::new();
            let xv = tape.constant(Tensor::new(&[b, len], x)?);
            let out = m.net.forward(&mut tape, xv)?;
            let yv = tape.constant(Tensor::new(&[b, OUTPUTS], y)?);
            let mv = tape.constant(Tensor::new(&[b, OUTPUTS], mask)?);
            let diff = tape.sub(out, yv)?;
            let masked = tape.mul(diff, mv)?;
            let sq = tape.square(masked);
            let loss = tape.mean(sq);
            sum += tape.value(loss).data()[0];
            batches += 1;
            let grads = tape.backward(loss)?;
            opt.step(&mut m.net, &grads)?;
        }
        last = sum / batches.max(1) as f32;
        progress(epoch, last);
    }
    let mut report = m.error_on(&test_set)?;
    report.final_train_loss = last;
    m.report = Some(report.clone());
    Ok((m, report))
}

#[cfg(test)]
#[path = "beam_perception_tests.rs"]
mod tests;
