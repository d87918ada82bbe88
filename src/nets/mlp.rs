//! The multi-layer perceptron every actor, critic and discriminator is made of.

use super::linear::{Activation, Linear};
use super::module::{Module, Param, join};
use super::norm::LayerNorm;
use super::real::Real;
use super::tape::{Tape, Var};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Shape of an [`Mlp`]. `sizes` lists every width from input to output
/// (`[48, 512, 256, 128, 12]` is three hidden layers).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MlpConfig {
    pub sizes: Vec<usize>,
    /// Activation after every hidden layer. Default ELU (rsl_rl, legged_gym).
    pub activation: Activation,
    /// LayerNorm after each hidden Linear, before its activation (TD-MPC2 style). Default off.
    pub layer_norm: bool,
    /// Activation after the last layer. Default identity.
    pub output_activation: Activation,
}

impl MlpConfig {
    pub fn new(sizes: &[usize]) -> Self {
        MlpConfig { sizes: sizes.to_vec(), activation: Activation::Elu, layer_norm: false, output_activation: Activation::Identity }
    }
}

/// Linear layers with activations between them. Parameter names: `layers.{i}.weight`,
/// `layers.{i}.bias`, and `norms.{i}.weight/bias` with LayerNorm.
#[derive(Clone, Debug)]
pub struct Mlp<T> {
    pub config: MlpConfig,
    pub layers: Vec<Linear<T>>,
    pub norms: Vec<LayerNorm<T>>,
}

/// Preallocated buffers for [`Mlp::infer`]; they grow on first use and are then reused, so
/// repeated calls with at most as many rows allocate nothing.
#[derive(Clone, Debug, Default)]
pub struct MlpScratch<T> {
    a: Vec<T>,
    b: Vec<T>,
}

impl<T: Real> Mlp<T> {
    /// PyTorch default initialisation of every layer.
    pub fn new(config: MlpConfig, rng: &mut impl rand::Rng) -> Result<Self> {
        if config.sizes.len() < 2 || config.sizes.contains(&0) {
            return Err(Error::Config {
                field: "sizes".into(),
                msg: format!("needs at least an input and an output width, all non-zero; got {:?}", config.sizes),
            });
        }
        let layers: Vec<Linear<T>> = config.sizes.windows(2).map(|w| Linear::new(w[0], w[1], true, rng)).collect();
        let norms = if config.layer_norm {
            config.sizes[1..config.sizes.len() - 1].iter().map(|&d| LayerNorm::new(d)).collect()
        } else {
            Vec::new()
        };
        Ok(Mlp { config, layers, norms })
    }
    pub fn in_dim(&self) -> usize {
        self.config.sizes[0]
    }
    pub fn out_dim(&self) -> usize {
        *self.config.sizes.last().unwrap()
    }
    /// `x [rows, in] → [rows, out]` recorded on the tape.
    pub fn forward(&self, tape: &mut Tape<T>, x: Var) -> Result<Var> {
        let mut h = x;
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            h = l.forward(tape, h)?;
            if i < last {
                if let Some(n) = self.norms.get(i) {
                    h = n.forward(tape, h)?;
                }
                h = self.config.activation.apply(tape, h);
            } else {
                h = self.config.output_activation.apply(tape, h);
            }
        }
        Ok(h)
    }
    /// Inference without a tape: `x [rows, in]` (row-major) → `[rows, out]`, same arithmetic
    /// as [`Mlp::forward`]. Errors if `x.len() != rows·in`.
    pub fn infer<'s>(&self, x: &[T], rows: usize, scratch: &'s mut MlpScratch<T>) -> Result<&'s [T]> {
        if x.len() != rows * self.in_dim() {
            return Err(Error::shape("Mlp::infer (input vs [rows, in])", &[x.len()], &[rows, self.in_dim()]));
        }
        let widest = self.config.sizes[1..].iter().copied().max().unwrap_or(0) * rows;
        if scratch.a.len() < widest {
            scratch.a.resize(widest, T::ZERO);
            scratch.b.resize(widest, T::ZERO);
        }
        let last = self.layers.len() - 1;
        let MlpScratch { a, b } = scratch;
        let (mut cur, mut nxt) = (a, b);
        for (i, l) in self.layers.iter().enumerate() {
            let n = l.out_features() * rows;
            if i == 0 {
                l.infer_into(x, rows, &mut cur[..n]);
            } else {
                l.infer_into(&nxt[..l.in_features() * rows], rows, &mut cur[..n]);
            }
            if i < last {
                if let Some(norm) = self.norms.get(i) {
                    norm.infer_inplace(&mut cur[..n]);
                }
                self.config.activation.apply_inplace(&mut cur[..n]);
            } else {
                self.config.output_activation.apply_inplace(&mut cur[..n]);
            }
            std::mem::swap(&mut cur, &mut nxt);
        }
        Ok(&nxt[..self.out_dim() * rows])
    }
}

impl<T: Real> Module<T> for Mlp<T> {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<T>)) {
        for (i, l) in self.layers.iter().enumerate() {
            l.visit(&join(prefix, &format!("layers.{i}")), f);
        }
        for (i, n) in self.norms.iter().enumerate() {
            n.visit(&join(prefix, &format!("norms.{i}")), f);
        }
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<T>)) {
        for (i, l) in self.layers.iter_mut().enumerate() {
            l.visit_mut(&join(prefix, &format!("layers.{i}")), f);
        }
        for (i, n) in self.norms.iter_mut().enumerate() {
            n.visit_mut(&join(prefix, &format!("norms.{i}")), f);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::gradcheck::sample;
    use crate::nets::{Tensor, linear::Activation};
    use rand::SeedableRng;

    fn mlp(sizes: &[usize], act: Activation, ln: bool, seed: u64) -> Mlp<f64> {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        let cfg = MlpConfig { sizes: sizes.to_vec(), activation: act, layer_norm: ln, output_activation: Activation::Tanh };
        Mlp::new(cfg, &mut rng).unwrap()
    }

    fn check_module(m: &Mlp<f64>, x: Tensor<f64>) {
        if let Err(e) = crate::nets::gradcheck::check_module(m, &[x], |t, m, v| m.forward(t, v[0])) {
            panic!("{:?}: {e}", m.config);
        }
    }

    #[test]
    fn mlp_gradcheck_every_activation_and_layernorm() {
        for act in [
            Activation::Elu,
            Activation::Relu,
            Activation::LeakyRelu,
            Activation::Tanh,
            Activation::Sigmoid,
            Activation::Softplus,
            Activation::Mish,
        ] {
            check_module(&mlp(&[4, 6, 5, 3], act, false, 1), sample(&[3, 4], 2));
        }
        check_module(&mlp(&[4, 6, 5, 3], Activation::Mish, true, 3), sample(&[3, 4], 4));
    }

    #[test]
    fn infer_equals_tape_forward_at_batch_1_and_64() {
        for (ln, rows) in [(false, 1), (false, 64), (true, 1), (true, 64)] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
            let cfg = MlpConfig { layer_norm: ln, ..MlpConfig::new(&[48, 64, 32, 12]) };
            let m: Mlp<f32> = Mlp::new(cfg, &mut rng).unwrap();
            let x: Tensor<f32> = sample(&[rows, 48], 6).cast();
            let mut tape = Tape::new();
            let xv = tape.constant(x.clone());
            let y = m.forward(&mut tape, xv).unwrap();
            let mut scratch = MlpScratch::default();
            let yi = m.infer(x.data(), rows, &mut scratch).unwrap().to_vec();
            let diff = tape.value(y).data().iter().zip(&yi).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(diff < 1e-5, "rows {rows}, ln {ln}: {diff}");
            // a second call reuses the buffers and gives the same answer
            let ptr = scratch.a.as_ptr();
            let yi2 = m.infer(x.data(), rows, &mut scratch).unwrap().to_vec();
            assert_eq!(yi, yi2);
            assert_eq!(ptr, scratch.a.as_ptr());
        }
    }

    #[test]
    fn parameter_names_are_stable() {
        let m = mlp(&[3, 4, 2], Activation::Elu, true, 7);
        let names: Vec<String> = m.named_tensors().into_iter().map(|(n, _)| n).collect();
        assert_eq!(names, ["layers.0.weight", "layers.0.bias", "layers.1.weight", "layers.1.bias", "norms.0.weight", "norms.0.bias"]);
        assert!(Mlp::<f32>::new(MlpConfig::new(&[3]), &mut rand_chacha::ChaCha8Rng::seed_from_u64(0)).is_err());
    }
}
