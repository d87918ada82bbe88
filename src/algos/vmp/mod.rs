//! VMP, stage 1 (algorithms.md §5; Serifi et al., SCA 2024): a β-VAE trained on short windows
//! of reference motion, whose frozen encoder gives the latent that conditions the tracking
//! policy of stage 2 (`envs::tasks::motion_tracking`, attached by [`TrainedVae::reference_latents`] and [`tracking_references`]).
//!
//! A frame's features are [`Frame::features_into`] (heading-invariant, `13 + 2J + 3F` values,
//! 49 on the Go2). A window is the `2W + 1` frames centred on a frame of a clip resampled at the policy period,
//! wrapped (looping clips) or clamped at the ends, each feature normalized by the training
//! set's mean and standard deviation ([`FeatureNorm`]).

mod vae;

pub use vae::{MotionVae, ResBlock, VaeOutput, kl_divergence};

use crate::envs::derive_seed;
use crate::envs::tasks::motion_tracking::TrackingReference;
pub use crate::motion::feature_dim;
use crate::motion::{Frame, LoopMode, MotionClip, MotionLibrary};
use crate::nets::{AnyTensor, Checkpoint, OptimKind, Optimizer, ParamGroup, Tape, Tensor};
use crate::{Error, Result};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// Settings of the VAE and its training (`[vmp]`). Defaults: the paper's W = 7 (15 frames),
/// the reference implementation's network (64 channels, 4 residual blocks, latent 64),
/// β 0.002, lr 3e-3 with cosine warm restarts every 10 epochs, gradient clip 1, batch 512,
/// 200 epochs (Adam in place of RAdam).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct VaeConfig {
    /// Half window W: a window holds `2W + 1` frames.
    pub window: usize,
    /// Latent size.
    pub latent_dim: usize,
    /// Channels of the convolutions.
    pub channels: usize,
    /// Residual blocks in the encoder and in the decoder.
    pub res_blocks: usize,
    /// Weight of the KL term.
    pub beta: f64,
    /// Peak learning rate of each cosine cycle.
    pub lr: f64,
    /// Epochs per cosine cycle (T0 of warm restarts; the lr falls to 0 and restarts).
    pub restart_epochs: usize,
    pub epochs: usize,
    pub batch_size: usize,
    /// Clip on the total gradient norm.
    pub grad_clip_norm: f64,
}

impl Default for VaeConfig {
    fn default() -> Self {
        VaeConfig {
            window: 7,
            latent_dim: 64,
            channels: 64,
            res_blocks: 4,
            beta: 0.002,
            lr: 3e-3,
            restart_epochs: 10,
            epochs: 200,
            batch_size: 512,
            grad_clip_norm: 1.0,
        }
    }
}

impl VaeConfig {
    /// Frames per window, `2W + 1`.
    pub fn length(&self) -> usize {
        2 * self.window + 1
    }
    /// Errors name the field at fault.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, msg: String| Err(Error::Config { field: format!("vmp.{f}"), msg });
        for (f, v) in [
            ("latent_dim", self.latent_dim),
            ("channels", self.channels),
            ("restart_epochs", self.restart_epochs),
            ("batch_size", self.batch_size),
        ] {
            if v == 0 {
                return bad(f, "must be at least 1".into());
            }
        }
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return bad("beta", format!("must be finite and ≥ 0, got {}", self.beta));
        }
        for (f, v) in [("lr", self.lr), ("grad_clip_norm", self.grad_clip_norm)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(f, format!("must be finite and > 0, got {v}"));
            }
        }
        Ok(())
    }
}

/// Per-feature normalization `(x − mean) / std`, std floored at 1e-2 (features that barely
/// move, e.g. a tilt component on flat ground, are not blown up).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FeatureNorm {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl FeatureNorm {
    /// The statistics of [`Frame::features_into`] over `frames`; errors without frames.
    pub fn of_frames<'a>(frames: impl IntoIterator<Item = &'a Frame>) -> Result<FeatureNorm> {
        let mut it = frames.into_iter();
        let first = it.next().ok_or_else(|| Error::invalid("FeatureNorm::of_frames", "no frames"))?;
        let mut feats = Vec::new();
        first.features_into(&mut feats);
        let dim = feats.len();
        it.for_each(|f| f.features_into(&mut feats));
        Ok(Self::fit(&feats, dim))
    }

    /// The statistics of the rows of `feats` (`[n × dim]`).
    pub fn fit(feats: &[f32], dim: usize) -> FeatureNorm {
        let n = (feats.len() / dim.max(1)).max(1) as f64;
        let mut mean = vec![0.0f64; dim];
        let mut var = vec![0.0f64; dim];
        for r in feats.chunks_exact(dim) {
            r.iter().zip(&mut mean).for_each(|(&v, m)| *m += v as f64 / n);
        }
        for r in feats.chunks_exact(dim) {
            r.iter().zip(&mean).zip(&mut var).for_each(|((&v, &m), s)| *s += (v as f64 - m).powi(2) / n);
        }
        FeatureNorm { mean: mean.iter().map(|&m| m as f32).collect(), std: var.iter().map(|&v| (v.sqrt() as f32).max(1e-2)).collect() }
    }
    fn apply(&self, row: &mut [f32]) {
        for ((v, m), s) in row.iter_mut().zip(&self.mean).zip(&self.std) {
            *v = (*v - m) / s;
        }
    }
}

/// Clips on the policy's time grid and their normalized frame features, from which windows
/// are cut. Window `i` is centred on frame `centres[i] = (clip, frame)`.
#[derive(Clone, Debug)]
pub struct WindowSet {
    /// Half window W.
    pub window: usize,
    /// Features per frame.
    pub dim: usize,
    /// Clip names, in order.
    pub names: Vec<String>,
    /// Normalized features of each clip's frames, `[frames × dim]`.
    pub clips: Vec<Vec<f32>>,
    looping: Vec<bool>,
    /// Every window of every clip: `(clip, centre frame)`.
    pub centres: Vec<(usize, usize)>,
}

impl WindowSet {
    /// Resamples `clips` at `dt` (s), computes their features and normalizes them with `norm`.
    pub fn new(clips: &[MotionClip], dt: f64, window: usize, norm: &FeatureNorm) -> Result<WindowSet> {
        let per_clip =
            clips.iter().map(|c| Ok((c.name.clone(), c.loop_mode == LoopMode::Wrap, c.resample(dt)?))).collect::<Result<Vec<_>>>()?;
        Self::from_frames(per_clip, window, norm)
    }

    /// As [`WindowSet::new`] from frames already on the time grid: `(name, looping, frames)`.
    pub fn from_frames(clips: Vec<(String, bool, Vec<Frame>)>, window: usize, norm: &FeatureNorm) -> Result<WindowSet> {
        let dim = norm.mean.len();
        let mut set = WindowSet { window, dim, names: Vec::new(), clips: Vec::new(), looping: Vec::new(), centres: Vec::new() };
        for (name, looping, frames) in clips {
            let mut feats = Vec::with_capacity(frames.len() * dim);
            for f in &frames {
                let start = feats.len();
                f.features_into(&mut feats);
                if feats.len() - start != dim {
                    return Err(Error::invalid(
                        "vmp::WindowSet",
                        format!("clip `{name}` gives {} features per frame, the normalization has {dim}", feats.len() - start),
                    ));
                }
                norm.apply(&mut feats[start..]);
            }
            let c = set.clips.len();
            set.centres.extend((0..frames.len()).map(|k| (c, k)));
            set.names.push(name);
            set.clips.push(feats);
            set.looping.push(looping);
        }
        if set.centres.is_empty() {
            return Err(Error::invalid("vmp::WindowSet", "no frames"));
        }
        Ok(set)
    }

    /// Frames per window.
    pub fn length(&self) -> usize {
        2 * self.window + 1
    }
    /// Values per window, `dim · (2W + 1)`.
    pub fn window_len(&self) -> usize {
        self.dim * self.length()
    }
    pub fn len(&self) -> usize {
        self.centres.len()
    }
    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    /// Appends the window centred on frame `k` of clip `c`, channel-major `[dim, 2W + 1]`
    /// (feature `j` of window frame `t` at `j·(2W + 1) + t`).
    pub fn window_into(&self, c: usize, k: usize, out: &mut Vec<f32>) {
        let feats = &self.clips[c];
        let n = feats.len() / self.dim;
        let l = self.length();
        let start = out.len();
        out.resize(start + self.window_len(), 0.0);
        for t in 0..l {
            let i = k as isize + t as isize - self.window as isize;
            let i = if self.looping[c] { i.rem_euclid(n as isize) as usize } else { i.clamp(0, n as isize - 1) as usize };
            for j in 0..self.dim {
                out[start + j * l + t] = feats[i * self.dim + j];
            }
        }
    }

    /// Windows `idx` (indices into `centres`), `[idx.len() × window_len]`.
    pub fn batch(&self, idx: &[usize]) -> Vec<f32> {
        let mut out = Vec::with_capacity(idx.len() * self.window_len());
        for &i in idx {
            let (c, k) = self.centres[i];
            self.window_into(c, k, &mut out);
        }
        out
    }
}

/// One epoch's losses: the training means over its batches (with the sampled latent), the
/// validation figures on the latent mean. `recon` is the mean squared error per normalized
/// value, `kl` as in [`kl_divergence`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    pub epoch: usize,
    pub lr: f64,
    pub train_loss: f64,
    pub train_recon: f64,
    pub train_kl: f64,
    pub val_recon: f64,
    pub val_kl: f64,
}

/// A trained VAE with the normalization and the settings it was trained with.
#[derive(Clone, Debug)]
pub struct TrainedVae {
    pub cfg: VaeConfig,
    pub norm: FeatureNorm,
    pub vae: MotionVae<f32>,
    /// Policy period the windows were cut at, s.
    pub dt: f64,
}

/// Mean squared error per normalized value of reconstructing `set`'s windows by their latent
/// mean, and the mean KL, in batches of 256.
pub fn reconstruction_error(vae: &MotionVae<f32>, set: &WindowSet) -> Result<(f64, f64)> {
    let (mut se, mut kl, mut n) = (0.0f64, 0.0f64, 0usize);
    let idx: Vec<usize> = (0..set.len()).collect();
    for chunk in idx.chunks(256) {
        let x = set.batch(chunk);
        let b = chunk.len();
        let mut tape = Tape::new();
        let xv = tape.constant(Tensor::new(&[b, set.window_len()], x.clone())?);
        let out = vae.forward(&mut tape, xv, Tensor::zeros(&[b, vae.latent]))?;
        let k = kl_divergence(&mut tape, out.mu, out.log_var)?;
        kl += tape.value(k).data()[0] as f64 * b as f64;
        se += tape.value(out.recon).data().iter().zip(&x).map(|(&r, &v)| ((r - v) as f64).powi(2)).sum::<f64>();
        n += b;
    }
    Ok((se / (n * set.window_len()) as f64, kl / n as f64))
}

/// The error of the baseline that predicts every window of `val` as the mean window of
/// `train` (per normalized value, as [`reconstruction_error`]).
pub fn mean_window_error(train: &WindowSet, val: &WindowSet) -> f64 {
    let w = train.window_len();
    let mut mean = vec![0.0f64; w];
    for i in 0..train.len() {
        let x = train.batch(&[i]);
        mean.iter_mut().zip(&x).for_each(|(m, &v)| *m += v as f64 / train.len() as f64);
    }
    let mut se = 0.0;
    for i in 0..val.len() {
        se += val.batch(&[i]).iter().zip(&mean).map(|(&v, &m)| (v as f64 - m).powi(2)).sum::<f64>();
    }
    se / (val.len() * w) as f64
}

/// Trains the VAE on the windows of `train` (its normalization `norm`), reporting each
/// epoch's figures on `val` to `progress` and returning all of them. Deterministic for a seed:
/// initialization, shuffling and the reparameterization draws all come from it.
pub fn train_vae(
    cfg: &VaeConfig,
    norm: &FeatureNorm,
    train: &WindowSet,
    val: &WindowSet,
    dt: f64,
    seed: u64,
    mut progress: impl FnMut(&EpochStats),
) -> Result<(TrainedVae, Vec<EpochStats>)> {
    cfg.validate()?;
    if train.window != cfg.window || val.window != cfg.window {
        return Err(Error::Config {
            field: "vmp.window".into(),
            msg: format!("windows of W = {} / {}, the config has {}", train.window, val.window, cfg.window),
        });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(seed, 0x7A3));
    let mut vae = MotionVae::<f32>::new(cfg, train.dim, &mut rng)?;
    let mut opt = Optimizer::new(OptimKind::adam(), ParamGroup::new("default", cfg.lr))?.with_total_grad_norm_clip(cfg.grad_clip_norm)?;
    let mut order: Vec<usize> = (0..train.len()).collect();
    let mut history = Vec::with_capacity(cfg.epochs);
    let beta = cfg.beta as f32;
    for epoch in 0..cfg.epochs {
        for i in (1..order.len()).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        let nb = order.len().div_ceil(cfg.batch_size);
        let (mut loss_sum, mut rec_sum, mut kl_sum) = (0.0f64, 0.0f64, 0.0f64);
        let mut lr = cfg.lr;
        for (bi, idx) in order.chunks(cfg.batch_size).enumerate() {
            // cosine annealing with warm restarts, stepped per batch (PyTorch's epoch + i/nb)
            let phase = ((epoch % cfg.restart_epochs) as f64 + bi as f64 / nb as f64) / cfg.restart_epochs as f64;
            lr = 0.5 * cfg.lr * (1.0 + (std::f64::consts::PI * phase).cos());
            opt.set_lr_all(lr)?;
            let b = idx.len();
            let mut tape = Tape::new();
            let xv = tape.constant(Tensor::new(&[b, train.window_len()], train.batch(idx))?);
            let eps: Vec<f32> = (0..b * cfg.latent_dim).map(|_| crate::nets::init::normal(&mut rng) as f32).collect();
            let out = vae.forward(&mut tape, xv, Tensor::new(&[b, cfg.latent_dim], eps)?)?;
            let target = tape.reshape(xv, &[b, train.dim, train.length()])?;
            let rec = tape.mse(out.recon, target)?;
            let kl = kl_divergence(&mut tape, out.mu, out.log_var)?;
            let bkl = tape.mul_scalar(kl, beta);
            let loss = tape.add(rec, bkl)?;
            let (l, r, k) = (tape.value(loss).data()[0], tape.value(rec).data()[0], tape.value(kl).data()[0]);
            if !l.is_finite() {
                return Err(Error::invalid("vmp::train_vae", format!("non-finite loss at epoch {epoch}, batch {bi}")));
            }
            loss_sum += l as f64;
            rec_sum += r as f64;
            kl_sum += k as f64;
            let grads = tape.backward(loss)?;
            opt.step(&mut vae, &grads)?;
        }
        let (val_recon, val_kl) = reconstruction_error(&vae, val)?;
        let s = EpochStats {
            epoch,
            lr,
            train_loss: loss_sum / nb as f64,
            train_recon: rec_sum / nb as f64,
            train_kl: kl_sum / nb as f64,
            val_recon,
            val_kl,
        };
        progress(&s);
        history.push(s);
    }
    Ok((TrainedVae { cfg: cfg.clone(), norm: norm.clone(), vae, dt }, history))
}

impl TrainedVae {
    /// Writes the VAE (`vae.*` tensors) and its settings, normalization, feature count and
    /// period (`vmp.meta`, JSON) to one safetensors file.
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut ck = Checkpoint::new();
        ck.insert_module("vae", &self.vae);
        let meta = serde_json::json!({ "config": self.cfg, "norm": self.norm, "features": self.vae.features, "dt": self.dt });
        ck.insert("vmp.meta", AnyTensor::u8_vec(meta.to_string().into_bytes()));
        ck.save(path)
    }

    /// Reads a file written by [`TrainedVae::save`]; errors name the file and the field.
    pub fn load(path: &Path) -> Result<TrainedVae> {
        let ck = Checkpoint::load(path)?;
        let bad = |msg: String| Error::Format { path: path.into(), location: "vmp.meta".into(), msg };
        let v: serde_json::Value = serde_json::from_slice(ck.bytes("vmp.meta")?).map_err(|e| bad(e.to_string()))?;
        let cfg: VaeConfig = serde_json::from_value(v["config"].clone()).map_err(|e| bad(format!("config: {e}")))?;
        let norm: FeatureNorm = serde_json::from_value(v["norm"].clone()).map_err(|e| bad(format!("norm: {e}")))?;
        let features = v["features"].as_u64().ok_or_else(|| bad("no `features`".into()))? as usize;
        let dt = v["dt"].as_f64().ok_or_else(|| bad("no `dt`".into()))?;
        if norm.mean.len() != features || norm.std.len() != features {
            return Err(bad(format!("normalization of {} / {} values for {features} features", norm.mean.len(), norm.std.len())));
        }
        let mut vae = MotionVae::new(&cfg, features, &mut ChaCha8Rng::seed_from_u64(0))?;
        ck.load_module("vae", &mut vae)?;
        Ok(TrainedVae { cfg, norm, vae, dt })
    }

    /// `reference` with the latent of every frame attached ([`TrainedVae::reference_latents`]);
    /// errors when the reference's frames are not spaced at the period the VAE was trained at.
    pub fn attach_latents(&self, reference: TrackingReference) -> Result<TrackingReference> {
        if (self.dt - reference.dt).abs() > 1e-9 {
            return Err(Error::Config {
                field: "vae".into(),
                msg: format!("trained on windows every {} s, the reference steps every {} s", self.dt, reference.dt),
            });
        }
        let latents = self.reference_latents(reference.clip_frames())?;
        reference.with_latents(self.cfg.latent_dim, latents)
    }

    /// The latent mean of the window centred on every frame of each clip of `clips`
    /// (`(name, looping, frames on the policy grid)`): one `[frames × latent]` table per clip.
    /// These are what the tracking policy of stage 2 reads (the encoder frozen).
    pub fn reference_latents(&self, clips: Vec<(String, bool, Vec<Frame>)>) -> Result<Vec<Vec<f32>>> {
        let set = WindowSet::from_frames(clips, self.cfg.window, &self.norm)?;
        let mut out = Vec::with_capacity(set.clips.len());
        for c in 0..set.clips.len() {
            let idx: Vec<usize> = (0..set.len()).filter(|&i| set.centres[i].0 == c).collect();
            out.push(self.vae.encode_mean(&set.batch(&idx))?);
        }
        Ok(out)
    }
}

/// The tracking references of a VMP run: the training clips (those not held out, with their
/// left–right mirrors when `mirror`), every clip of the library for evaluation (no mirrors),
/// and the held-out clips' indices in the latter; no latents yet (frame conditioning, or
/// [`TrainedVae::attach_latents`]). Errors name a held-out clip the library lacks.
pub fn tracking_references(
    lib: &MotionLibrary,
    held_out: &[String],
    mirror: bool,
    dt: f64,
) -> Result<(TrackingReference, TrackingReference, Vec<usize>)> {
    for h in held_out {
        if !lib.clips().iter().any(|c| &c.name == h) {
            return Err(Error::Config { field: "held_out".into(), msg: format!("no clip `{h}` in the motions") });
        }
    }
    let kept = lib.clips().iter().filter(|c| !held_out.contains(&c.name));
    let train: Vec<MotionClip> = if mirror { kept.flat_map(|c| [c.clone(), c.mirrored()]).collect() } else { kept.cloned().collect() };
    let (t, e) = (TrackingReference::new(&MotionLibrary::new(train)?, dt)?, TrackingReference::new(lib, dt)?);
    let idx = held_out.iter().filter_map(|h| e.clip_index(h)).collect();
    Ok((t, e, idx))
}

#[cfg(test)]
mod tests;
