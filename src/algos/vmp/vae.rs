//! The β-VAE of VMP's first stage (algorithms.md §5): a 1-D convolutional residual encoder of
//! a motion window to a Gaussian latent, and a decoder of the same shape back to the window.

use super::VaeConfig;
use crate::nets::{Conv1d, LayerNorm, Linear, Module, Param, Real, Tape, Tensor, Var, join};
use crate::{Error, Result};

/// `conv k3 → LayerNorm → ReLU → conv k3 → LayerNorm`, plus the input, then ReLU. The
/// LayerNorms normalize each window's whole `[C, L]` feature map (PyTorch's
/// `nn.LayerNorm([C, L])`), so a block is tied to the window length it was built for.
/// Parameter names `conv1.*`, `norm1.*`, `conv2.*`, `norm2.*`.
#[derive(Clone, Debug)]
pub struct ResBlock<T> {
    pub conv1: Conv1d<T>,
    pub norm1: LayerNorm<T>,
    pub conv2: Conv1d<T>,
    pub norm2: LayerNorm<T>,
}

impl<T: Real> ResBlock<T> {
    fn new(c: usize, l: usize, rng: &mut impl rand::Rng) -> Self {
        ResBlock {
            conv1: Conv1d::new(c, c, 3, 1, 1, rng),
            norm1: LayerNorm::new(c * l),
            conv2: Conv1d::new(c, c, 3, 1, 1, rng),
            norm2: LayerNorm::new(c * l),
        }
    }
    /// `x [N, C, L] → [N, C, L]`.
    fn forward(&self, tape: &mut Tape<T>, x: Var) -> Result<Var> {
        let h = self.conv1.forward(tape, x)?;
        let h = norm_map(tape, &self.norm1, h)?;
        let h = tape.relu(h);
        let h = self.conv2.forward(tape, h)?;
        let h = norm_map(tape, &self.norm2, h)?;
        let s = tape.add(h, x)?;
        Ok(tape.relu(s))
    }
}

/// LayerNorm over the flattened `[C, L]` map of each row of `x [N, C, L]`.
fn norm_map<T: Real>(tape: &mut Tape<T>, norm: &LayerNorm<T>, x: Var) -> Result<Var> {
    let s = tape.shape(x).to_vec();
    let flat = tape.reshape(x, &[s[0], s[1] * s[2]])?;
    let y = norm.forward(tape, flat)?;
    tape.reshape(y, &s)
}

/// The VAE. Encoder: `Conv1d(F → C, k3)` → ReLU → `res_blocks` × [`ResBlock`] → LayerNorm →
/// mean over the frames → `Linear(C → latent)` twice (μ and log σ²). Decoder:
/// `Linear(latent → C·L)` → ReLU → `res_blocks` × [`ResBlock`] → `Conv1d(C → F, k3)`.
/// Windows are `[N, F, L]`: F normalized frame features ([`super::FeatureNorm`]) by `L = 2W + 1`
/// frames, channel-major. Parameter names `enc_in.*`, `enc_blocks.{i}.*`, `enc_norm.*`, `mu.*`,
/// `log_var.*`, `dec_in.*`, `dec_blocks.{i}.*`, `dec_out.*`.
#[derive(Clone, Debug)]
pub struct MotionVae<T> {
    pub features: usize,
    pub length: usize,
    pub latent: usize,
    pub enc_in: Conv1d<T>,
    pub enc_blocks: Vec<ResBlock<T>>,
    pub enc_norm: LayerNorm<T>,
    pub mu: Linear<T>,
    pub log_var: Linear<T>,
    pub dec_in: Linear<T>,
    pub dec_blocks: Vec<ResBlock<T>>,
    pub dec_out: Conv1d<T>,
}

/// What one forward pass gives: reconstruction `[N, F, L]`, `μ` and `log σ²` `[N, latent]`.
pub struct VaeOutput {
    pub recon: Var,
    pub mu: Var,
    pub log_var: Var,
}

impl<T: Real> MotionVae<T> {
    /// A freshly initialized VAE for windows of `features` values per frame.
    pub fn new(cfg: &VaeConfig, features: usize, rng: &mut impl rand::Rng) -> Result<Self> {
        cfg.validate()?;
        if features == 0 {
            return Err(Error::Config { field: "vmp.features".into(), msg: "a frame needs at least one feature".into() });
        }
        let (c, l) = (cfg.channels, cfg.length());
        Ok(MotionVae {
            features,
            length: l,
            latent: cfg.latent_dim,
            enc_in: Conv1d::new(features, c, 3, 1, 1, rng),
            enc_blocks: (0..cfg.res_blocks).map(|_| ResBlock::new(c, l, rng)).collect(),
            enc_norm: LayerNorm::new(c * l),
            mu: Linear::new(c, cfg.latent_dim, true, rng),
            log_var: Linear::new(c, cfg.latent_dim, true, rng),
            dec_in: Linear::new(cfg.latent_dim, c * l, true, rng),
            dec_blocks: (0..cfg.res_blocks).map(|_| ResBlock::new(c, l, rng)).collect(),
            dec_out: Conv1d::new(c, features, 3, 1, 1, rng),
        })
    }

    fn channels(&self) -> usize {
        self.enc_in.out_channels()
    }

    /// `x [N, F·L]` (or `[N, F, L]`) → `(μ, log σ²)`, each `[N, latent]`.
    pub fn encode(&self, tape: &mut Tape<T>, x: Var) -> Result<(Var, Var)> {
        let s = tape.shape(x).to_vec();
        let (f, l) = (self.features, self.length);
        let x = match s.len() {
            3 if s[1..] == [f, l] => x,
            2 if s[1] == f * l => tape.reshape(x, &[s[0], f, l])?,
            _ => return Err(Error::shape("MotionVae::encode (windows vs [N, F, L])", &s, &[s[0], f, l])),
        };
        let h = self.enc_in.forward(tape, x)?;
        let mut h = tape.relu(h);
        for b in &self.enc_blocks {
            h = b.forward(tape, h)?;
        }
        let h = norm_map(tape, &self.enc_norm, h)?;
        let pooled = tape.mean_axis(h, 2, false)?; // [N, C]
        Ok((self.mu.forward(tape, pooled)?, self.log_var.forward(tape, pooled)?))
    }

    /// `z [N, latent]` → windows `[N, F, L]`.
    pub fn decode(&self, tape: &mut Tape<T>, z: Var) -> Result<Var> {
        let n = tape.shape(z)[0];
        let h = self.dec_in.forward(tape, z)?;
        let h = tape.relu(h);
        let mut h = tape.reshape(h, &[n, self.channels(), self.length])?;
        for b in &self.dec_blocks {
            h = b.forward(tape, h)?;
        }
        self.dec_out.forward(tape, h)
    }

    /// The full pass with the reparameterization `z = μ + exp(½ log σ²)·ε`; `eps [N, latent]`
    /// are the standard normal draws (all zero: the mean path).
    pub fn forward(&self, tape: &mut Tape<T>, x: Var, eps: Tensor<T>) -> Result<VaeOutput> {
        let (mu, log_var) = self.encode(tape, x)?;
        let half = tape.mul_scalar(log_var, T::from_f64(0.5));
        let std = tape.exp(half);
        let e = tape.constant(eps);
        let noise = tape.mul(std, e)?;
        let z = tape.add(mu, noise)?;
        let recon = self.decode(tape, z)?;
        Ok(VaeOutput { recon, mu, log_var })
    }

    /// The latent means `[N, latent]` of `windows` (`N` rows of `F·L` values), in batches of
    /// 256 (no gradients kept).
    pub fn encode_mean(&self, windows: &[T]) -> Result<Vec<T>> {
        let w = self.features * self.length;
        if !windows.len().is_multiple_of(w) {
            return Err(Error::shape("MotionVae::encode_mean (values vs rows of F·L)", &[windows.len()], &[w]));
        }
        let mut out = Vec::with_capacity(windows.len() / w * self.latent);
        for chunk in windows.chunks(256 * w) {
            let mut tape = Tape::new();
            let x = tape.constant(Tensor::new(&[chunk.len() / w, w], chunk.to_vec())?);
            let (mu, _) = self.encode(&mut tape, x)?;
            out.extend_from_slice(tape.value(mu).data());
        }
        Ok(out)
    }
}

/// Mean over the batch of `KL(N(μ, σ²) ‖ N(0, 1))` summed over the latent dimensions:
/// `½ Σ_j (μ_j² + σ_j² − 1 − log σ_j²)`, shape `[1]`.
pub fn kl_divergence<T: Real>(tape: &mut Tape<T>, mu: Var, log_var: Var) -> Result<Var> {
    let n = tape.shape(mu)[0];
    let m2 = tape.square(mu);
    let var = tape.exp(log_var);
    let a = tape.add(m2, var)?;
    let b = tape.sub(a, log_var)?;
    let c = tape.add_scalar(b, -T::ONE);
    let s = tape.sum(c);
    Ok(tape.mul_scalar(s, T::from_f64(0.5 / n.max(1) as f64)))
}

impl<T: Real> Module<T> for ResBlock<T> {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<T>)) {
        self.conv1.visit(&join(prefix, "conv1"), f);
        self.norm1.visit(&join(prefix, "norm1"), f);
        self.conv2.visit(&join(prefix, "conv2"), f);
        self.norm2.visit(&join(prefix, "norm2"), f);
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<T>)) {
        self.conv1.visit_mut(&join(prefix, "conv1"), f);
        self.norm1.visit_mut(&join(prefix, "norm1"), f);
        self.conv2.visit_mut(&join(prefix, "conv2"), f);
        self.norm2.visit_mut(&join(prefix, "norm2"), f);
    }
}

impl<T: Real> Module<T> for MotionVae<T> {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<T>)) {
        self.enc_in.visit(&join(prefix, "enc_in"), f);
        for (i, b) in self.enc_blocks.iter().enumerate() {
            b.visit(&join(prefix, &format!("enc_blocks.{i}")), f);
        }
        self.enc_norm.visit(&join(prefix, "enc_norm"), f);
        self.mu.visit(&join(prefix, "mu"), f);
        self.log_var.visit(&join(prefix, "log_var"), f);
        self.dec_in.visit(&join(prefix, "dec_in"), f);
        for (i, b) in self.dec_blocks.iter().enumerate() {
            b.visit(&join(prefix, &format!("dec_blocks.{i}")), f);
        }
        self.dec_out.visit(&join(prefix, "dec_out"), f);
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<T>)) {
        self.enc_in.visit_mut(&join(prefix, "enc_in"), f);
        for (i, b) in self.enc_blocks.iter_mut().enumerate() {
            b.visit_mut(&join(prefix, &format!("enc_blocks.{i}")), f);
        }
        self.enc_norm.visit_mut(&join(prefix, "enc_norm"), f);
        self.mu.visit_mut(&join(prefix, "mu"), f);
        self.log_var.visit_mut(&join(prefix, "log_var"), f);
        self.dec_in.visit_mut(&join(prefix, "dec_in"), f);
        for (i, b) in self.dec_blocks.iter_mut().enumerate() {
            b.visit_mut(&join(prefix, &format!("dec_blocks.{i}")), f);
        }
        self.dec_out.visit_mut(&join(prefix, "dec_out"), f);
    }
}
