//! LayerNorm as a module (SimNorm has no parameters and is a tape op).

use super::module::{Module, Param, join};
use super::real::Real;
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::Result;

/// LayerNorm over the last axis with learnable scale `weight` (ones) and shift `bias`
/// (zeros), eps 1e-5 (PyTorch's default).
#[derive(Clone, Debug)]
pub struct LayerNorm<T> {
    pub weight: Param<T>,
    pub bias: Param<T>,
    pub eps: T,
}

impl<T: Real> LayerNorm<T> {
    pub fn new(dim: usize) -> Self {
        LayerNorm { weight: Param::new(Tensor::ones(&[dim])), bias: Param::new(Tensor::zeros(&[dim])), eps: T::from_f64(1e-5) }
    }
    pub fn forward(&self, tape: &mut Tape<T>, x: Var) -> Result<Var> {
        let g = tape.param(&self.weight);
        let b = tape.param(&self.bias);
        tape.layer_norm(x, g, b, self.eps)
    }
    /// In place on `x [rows, dim]`, same arithmetic as the tape op.
    pub fn infer_inplace(&self, x: &mut [T]) {
        let (g, b) = (self.weight.value.data(), self.bias.value.data());
        let c = g.len();
        let inv_c = T::ONE / T::from_f64(c as f64);
        for row in x.chunks_exact_mut(c) {
            let m = row.iter().copied().sum::<T>() * inv_c;
            let var = row.iter().map(|&v| (v - m) * (v - m)).sum::<T>() * inv_c;
            let rs = T::ONE / (var + self.eps).sqrt();
            for j in 0..c {
                row[j] = (row[j] - m) * rs * g[j] + b[j];
            }
        }
    }
}

impl<T: Real> Module<T> for LayerNorm<T> {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<T>)) {
        f(&join(prefix, "weight"), &self.weight);
        f(&join(prefix, "bias"), &self.bias);
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<T>)) {
        f(&join(prefix, "weight"), &mut self.weight);
        f(&join(prefix, "bias"), &mut self.bias);
    }
}
