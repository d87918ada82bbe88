//! [`Policy`]: the robot-side inference of a trained actor, one observation at a time.

use super::onnx::{ActorArch, ActorFile, RnnArch, actor_arch, gates_from_onnx, normalizer_f32, read_actor};
use crate::algos::ActorCritic;
use crate::nets::rnn::{Rnn, RnnKind, RnnScratch};
use crate::nets::{Checkpoint, Linear, Mlp, MlpConfig, MlpScratch, Param};
use crate::{Error, Result};
use std::path::Path;

/// A trained actor ready to drive a robot: `obs → action` at batch 1, deterministic (the
/// Gaussian mean or the arg-max index), the observation normalizer applied, the recurrent
/// state kept between calls.
///
/// [`Policy::act`] allocates nothing (its buffers are sized at load) and computes what the
/// exported ONNX graph computes: the native actor's arithmetic, with the normalizer in f32 as
/// `(x − mean) / (std + eps)`.
#[derive(Clone, Debug)]
pub struct Policy {
    arch: ActorArch,
    /// `(mean, std + eps, clip)` of the observation normalizer.
    norm: Option<(Vec<f32>, Vec<f32>, f32)>,
    rnn: Option<Rnn<f32>>,
    mlp: Mlp<f32>,
    state: Vec<f32>,
    x: Vec<f32>,
    mlp_scratch: MlpScratch<f32>,
    rnn_scratch: RnnScratch<f32>,
}

impl Policy {
    /// Loads an actor from an ONNX file written by [`super::export`] (`.onnx`) or from a
    /// runner checkpoint (`.safetensors`). Errors name the file and what is wrong with it.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        match path.extension().and_then(|e| e.to_str()) {
            Some("onnx") => {
                let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
                Self::from_onnx_bytes(&bytes, path)
            }
            Some("safetensors") => Self::from_actor_critic(&ActorCritic::from_checkpoint(&Checkpoint::load(path)?)?),
            _ => {
                Err(Error::Format { path: path.to_path_buf(), location: "extension".into(), msg: "expected .onnx or .safetensors".into() })
            }
        }
    }

    /// The actor of `ac` (weights copied).
    pub fn from_actor_critic(ac: &ActorCritic) -> Result<Self> {
        let arch = actor_arch(ac)?;
        let norm = ac.obs_normalizer.as_ref().map(|n| {
            let (mean, denom) = normalizer_f32(n);
            (mean, denom, n.config().clip.map_or(f32::INFINITY, |c| c as f32))
        });
        Self::assemble(arch, norm, ac.actor_rnn.clone(), ac.actor.clone())
    }

    /// Decodes an ONNX file written by [`super::export`] (`path` names it in errors).
    pub fn from_onnx_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let file = read_actor(bytes, path)?;
        let arch = file.arch.clone();
        let d = arch.obs_dim;
        let norm = match &arch.normalizer {
            Some(n) => Some((
                file.tensor(path, "obs_normalizer.mean", &[d])?.data().to_vec(),
                file.tensor(path, "obs_normalizer.denom", &[d])?.data().to_vec(),
                n.clip.unwrap_or(f32::INFINITY),
            )),
            None => None,
        };
        let rnn = match &arch.rnn {
            Some(r) => Some(rnn_from(&file, path, r, d)?),
            None => None,
        };
        let sizes = &arch.mlp_sizes;
        let expected_in = arch.rnn.as_ref().map_or(d, |r| r.hidden);
        if sizes.len() < 2 || sizes[0] != expected_in || *sizes.last().unwrap() != arch.action_dim {
            return Err(Error::Format {
                path: path.to_path_buf(),
                location: format!("metadata_props.{}", super::onnx::ARCH_KEY),
                msg: format!("MLP sizes {sizes:?} do not go from {expected_in} inputs to {} outputs", arch.action_dim),
            });
        }
        let mut layers = Vec::with_capacity(sizes.len() - 1);
        for (i, w) in sizes.windows(2).enumerate() {
            let weight = file.tensor(path, &format!("actor.layers.{i}.weight"), &[w[1], w[0]])?;
            let bias = file.tensor(path, &format!("actor.layers.{i}.bias"), &[w[1]])?;
            layers.push(Linear { weight: Param::new(weight), bias: Some(Param::new(bias)) });
        }
        let config =
            MlpConfig { sizes: sizes.clone(), activation: arch.activation, layer_norm: false, output_activation: arch.output_activation };
        Self::assemble(arch, norm, rnn, Mlp { config, layers, norms: Vec::new() })
    }

    fn assemble(arch: ActorArch, norm: Option<(Vec<f32>, Vec<f32>, f32)>, rnn: Option<Rnn<f32>>, mlp: Mlp<f32>) -> Result<Self> {
        let mut p = Policy {
            state: vec![0.0; arch.state_dim()],
            x: vec![0.0; arch.obs_dim],
            arch,
            norm,
            rnn,
            mlp,
            mlp_scratch: MlpScratch::default(),
            rnn_scratch: RnnScratch::default(),
        };
        // one call sizes every buffer, so that `act` never allocates
        let mut a = vec![0.0; p.action_dim()];
        let obs = vec![0.0; p.obs_dim()];
        p.act(&obs, &mut a)?;
        p.reset();
        Ok(p)
    }

    pub fn obs_dim(&self) -> usize {
        self.arch.obs_dim
    }
    /// Width of the action the env takes (joint actions, or 1 index).
    pub fn action_dim(&self) -> usize {
        self.arch.env_action_dim()
    }
    /// Width of the recurrent state (0 when feed-forward).
    pub fn state_dim(&self) -> usize {
        self.state.len()
    }
    pub fn arch(&self) -> &ActorArch {
        &self.arch
    }
    /// The recurrent state after the last [`Policy::act`] (`[state_dim]`, the library's flat
    /// layout: `[h | c]` per LSTM layer, `[h]` per GRU layer).
    pub fn state(&self) -> &[f32] {
        &self.state
    }

    /// Zeroes the recurrent state (call at an episode start); nothing for a feed-forward actor.
    pub fn reset(&mut self) {
        self.state.fill(0.0);
    }

    /// The deterministic action for one raw observation (`obs [obs_dim]`, as the env writes
    /// it) into `action [action_dim]`, advancing the recurrent state. Wrong slice lengths and
    /// a non-finite observation are errors; nothing is changed then.
    pub fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<()> {
        if obs.len() != self.obs_dim() {
            return Err(Error::shape("Policy::act (obs)", &[obs.len()], &[self.obs_dim()]));
        }
        if action.len() != self.action_dim() {
            return Err(Error::shape("Policy::act (action)", &[action.len()], &[self.action_dim()]));
        }
        if let Some(i) = obs.iter().position(|v| !v.is_finite()) {
            return Err(Error::NonFinite { origin: format!("Policy::act observation [{i}]") });
        }
        match &self.norm {
            Some((mean, denom, clip)) => {
                for (((x, &o), &m), &d) in self.x.iter_mut().zip(obs).zip(mean).zip(denom) {
                    *x = ((o - m) / d).clamp(-clip, *clip);
                }
            }
            None => self.x.copy_from_slice(obs),
        }
        let y = match &self.rnn {
            Some(r) => {
                let h = r.infer_step(&self.x, 1, &mut self.state, &mut self.rnn_scratch)?;
                self.mlp.infer(h, 1, &mut self.mlp_scratch)?
            }
            None => self.mlp.infer(&self.x, 1, &mut self.mlp_scratch)?,
        };
        if self.arch.action_kind == "discrete" {
            let best = y.iter().enumerate().fold(0, |b, (i, &v)| if v > y[b] { i } else { b });
            action[0] = best as f32;
        } else {
            action.copy_from_slice(y);
        }
        Ok(())
    }
}

/// The recurrent core from its ONNX initializers (gate blocks back in PyTorch order).
fn rnn_from(file: &ActorFile, path: &Path, r: &RnnArch, input: usize) -> Result<Rnn<f32>> {
    use rand::SeedableRng;
    let mut rnn = Rnn::with_layers(r.kind, input, r.hidden, r.layers, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0))?;
    let (h, g) = (r.hidden, r.kind.gates());
    for (k, l) in rnn.layers.iter_mut().enumerate() {
        let inp = if k == 0 { input } else { h };
        let w = file.tensor(path, &format!("actor_rnn.l{k}.W"), &[1, g * h, inp])?;
        let rr = file.tensor(path, &format!("actor_rnn.l{k}.R"), &[1, g * h, h])?;
        let b = file.tensor(path, &format!("actor_rnn.l{k}.B"), &[1, 2 * g * h])?;
        let kind: RnnKind = r.kind;
        l.weight_ih.value = crate::nets::Tensor::new(&[g * h, inp], gates_from_onnx(w.data(), kind, h, inp))?;
        l.weight_hh.value = crate::nets::Tensor::new(&[g * h, h], gates_from_onnx(rr.data(), kind, h, h))?;
        let (bi, bh) = b.data().split_at(g * h);
        l.bias_ih.value = crate::nets::Tensor::new(&[g * h], gates_from_onnx(bi, kind, h, 1))?;
        l.bias_hh.value = crate::nets::Tensor::new(&[g * h], gates_from_onnx(bh, kind, h, 1))?;
    }
    Ok(rnn)
}
