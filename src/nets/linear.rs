//! The Linear layer and the activation functions that modules name.

use super::init;
use super::module::Param;
use super::ops::UnaryKind;
use super::real::{Real, simd};
use super::tape::{Tape, Var};
use super::tensor::{Tensor, gemm_into};
use crate::Result;
use serde::{Deserialize, Serialize};

/// Activations a module can be configured with (serde names in snake_case, as in configs:
/// `"elu"`, `"leaky_relu"`...). Parameterised ones use PyTorch's defaults where a config
/// gives no value: ELU α = 1, LeakyReLU slope 0.01.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Activation {
    Identity,
    Elu,
    Relu,
    LeakyRelu,
    Tanh,
    Sigmoid,
    Softplus,
    Mish,
}

impl Activation {
    fn kind<T: Real>(self) -> Option<UnaryKind<T>> {
        Some(match self {
            Activation::Identity => return None,
            Activation::Elu => UnaryKind::Elu(T::ONE),
            Activation::Relu => UnaryKind::Relu,
            Activation::LeakyRelu => UnaryKind::LeakyRelu(T::from_f64(0.01)),
            Activation::Tanh => UnaryKind::Tanh,
            Activation::Sigmoid => UnaryKind::Sigmoid,
            Activation::Softplus => UnaryKind::Softplus,
            Activation::Mish => UnaryKind::Mish,
        })
    }
    /// Records the activation on a tape (identity records nothing).
    pub fn apply<T: Real>(self, tape: &mut Tape<T>, x: Var) -> Var {
        match self.kind() {
            Some(k) => tape.unary(k, x),
            None => x,
        }
    }
    /// Applies the activation in place, with the same arithmetic as the tape op.
    pub fn apply_inplace<T: Real>(self, x: &mut [T]) {
        if let Some(k) = self.kind::<T>() {
            crate::nets::ops::elementwise::with_kind!(k, K, p => simd(
                #[inline(always)]
                move || {
                    for i in 0..x.len() {
                        x[i] = crate::nets::ops::elementwise::f_k::<T, K>(p, x[i]);
                    }
                },
            ))
        }
    }
}

/// `y = x·Wᵀ + b` with `W [out, in]` and `b [out]` (PyTorch's layout, so checkpoints carry
/// over). Parameter names: `weight`, `bias`.
#[derive(Clone, Debug)]
pub struct Linear<T> {
    pub weight: Param<T>,
    pub bias: Option<Param<T>>,
}

impl<T: Real> Linear<T> {
    /// PyTorch's default initialisation (`U(±1/√in)` for weight and bias).
    pub fn new(inp: usize, out: usize, bias: bool, rng: &mut impl rand::Rng) -> Self {
        let weight = Param::new(init::torch_default(&[out, inp], inp, rng));
        let bias = bias.then(|| Param::new(init::torch_default(&[out], inp, rng)));
        Linear { weight, bias }
    }
    /// Orthogonal weight with `gain` and zero bias (the CleanRL / SB3 convention).
    pub fn orthogonal(inp: usize, out: usize, gain: f64, rng: &mut impl rand::Rng) -> Self {
        Linear { weight: Param::new(init::orthogonal(&[out, inp], gain, rng)), bias: Some(Param::new(Tensor::zeros(&[out]))) }
    }
    pub fn in_features(&self) -> usize {
        self.weight.value.shape()[1]
    }
    pub fn out_features(&self) -> usize {
        self.weight.value.shape()[0]
    }
    /// `x [.., in] → [.., out]`.
    pub fn forward(&self, tape: &mut Tape<T>, x: Var) -> Result<Var> {
        let w = tape.param(&self.weight);
        let b = self.bias.as_ref().map(|b| tape.param(b));
        tape.linear(x, w, b)
    }
    /// Inference on plain storage: `x [rows, in]` into `out [rows, out]`; no allocation.
    pub fn infer_into(&self, x: &[T], rows: usize, out: &mut [T]) {
        let (k, n) = (self.in_features(), self.out_features());
        if rows == 1 {
            // matrix–vector product, then the bias (no temporary)
            T::gemv_rows(x, self.weight.value.data(), n, k, out);
            if let Some(b) = &self.bias {
                out[..n].iter_mut().zip(b.value.data()).for_each(|(o, &b)| *o += b);
            }
            return;
        }
        let beta = match &self.bias {
            Some(b) => {
                for r in out[..rows * n].chunks_exact_mut(n) {
                    r.copy_from_slice(b.value.data());
                }
                T::ONE
            }
            None => T::ZERO,
        };
        gemm_into(rows, k, n, T::ONE, x, false, self.weight.value.data(), true, beta, out);
    }
}

super::module::weight_bias_module!(Linear);
