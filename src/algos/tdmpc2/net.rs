//! TD-MPC2's MLP: hidden layers `Linear → (Dropout) → LayerNorm → Mish`, then either a plain
//! Linear head or a normed head `Linear → LayerNorm → SimNorm` (the encoder and the
//! dynamics). Weights trunc-normal (std 0.02), biases zero; a head marked `zero_head` starts
//! at zero (the reward and Q heads).

use crate::Result;
use crate::nets::init::trunc_normal;
use crate::nets::{Activation, LayerNorm, Linear, Module, Param, Tape, Tensor, Var, join};
use rand::Rng;

/// Groups of the SimNorm output (`simnorm_dim` values each).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Head {
    /// A plain Linear output.
    Linear,
    /// `Linear → LayerNorm → SimNorm(group)`: a latent state.
    SimNorm(usize),
}

/// One TD-MPC2 MLP, `[rows, inp] → [rows, out]`.
#[derive(Clone, Debug)]
pub struct NormedMlp {
    hidden: Vec<(Linear<f32>, LayerNorm<f32>)>,
    out: Linear<f32>,
    out_norm: Option<LayerNorm<f32>>,
    head: Head,
    /// Dropout probability after the first hidden Linear (training forward only).
    pub dropout: f64,
}

fn tn_linear(inp: usize, out: usize, zero: bool, rng: &mut impl Rng) -> Linear<f32> {
    let weight = if zero { Tensor::zeros(&[out, inp]) } else { trunc_normal(&[out, inp], 0.02, rng) };
    Linear { weight: Param::new(weight), bias: Some(Param::new(Tensor::zeros(&[out]))) }
}

/// The parameter on the tape: tracked, or a constant when `detach` (a copy that gets no
/// gradient: the policy objective reads the Q functions this way).
fn param(tape: &mut Tape<f32>, p: &Param<f32>, detach: bool) -> Var {
    if detach { tape.constant(p.value.clone()) } else { tape.param(p) }
}

impl NormedMlp {
    pub fn new(inp: usize, hidden: &[usize], out: usize, head: Head, zero_head: bool, rng: &mut impl Rng) -> Self {
        let mut layers = Vec::with_capacity(hidden.len());
        let mut d = inp;
        for &h in hidden {
            layers.push((tn_linear(d, h, false, rng), LayerNorm::new(h)));
            d = h;
        }
        let out_norm = matches!(head, Head::SimNorm(_)).then(|| LayerNorm::new(out));
        NormedMlp { hidden: layers, out: tn_linear(d, out, zero_head, rng), out_norm, head, dropout: 0.0 }
    }

    pub fn in_features(&self) -> usize {
        self.hidden.first().map_or(self.out.in_features(), |(l, _)| l.in_features())
    }

    pub fn out_features(&self) -> usize {
        self.out.out_features()
    }

    /// Records the forward pass of `x [rows, inp]`. `dropout_rng` switches dropout on (the
    /// training forward of the Q functions); `detach` reads every parameter as a constant.
    pub fn forward(&self, tape: &mut Tape<f32>, x: Var, detach: bool, dropout_rng: Option<&mut rand_chacha::ChaCha8Rng>) -> Result<Var> {
        let mut h = x;
        let mut drop = dropout_rng;
        for (i, (lin, ln)) in self.hidden.iter().enumerate() {
            let w = param(tape, &lin.weight, detach);
            let b = lin.bias.as_ref().map(|b| param(tape, b, detach));
            h = tape.linear(h, w, b)?;
            if let (0, true, Some(r)) = (i, self.dropout > 0.0, drop.as_deref_mut()) {
                h = tape.dropout(h, self.dropout, r)?;
            }
            let (g, bb) = (param(tape, &ln.weight, detach), param(tape, &ln.bias, detach));
            h = tape.layer_norm(h, g, bb, ln.eps)?;
            h = Activation::Mish.apply(tape, h);
        }
        let w = param(tape, &self.out.weight, detach);
        let b = self.out.bias.as_ref().map(|b| param(tape, b, detach));
        h = tape.linear(h, w, b)?;
        if let (Some(ln), Head::SimNorm(g)) = (&self.out_norm, self.head) {
            let (gm, bt) = (param(tape, &ln.weight, detach), param(tape, &ln.bias, detach));
            h = tape.layer_norm(h, gm, bt, ln.eps)?;
            h = tape.simnorm(h, g)?;
        }
        Ok(h)
    }

    /// Inference of `x [rows, inp]` (no dropout), the same arithmetic as [`NormedMlp::forward`].
    pub fn infer(&self, x: &[f32], rows: usize) -> Vec<f32> {
        let mut cur = x.to_vec();
        for (lin, ln) in &self.hidden {
            let mut next = vec![0.0; rows * lin.out_features()];
            lin.infer_into(&cur, rows, &mut next);
            ln.infer_inplace(&mut next);
            Activation::Mish.apply_inplace(&mut next);
            cur = next;
        }
        let mut out = vec![0.0; rows * self.out.out_features()];
        self.out.infer_into(&cur, rows, &mut out);
        if let (Some(ln), Head::SimNorm(g)) = (&self.out_norm, self.head) {
            ln.infer_inplace(&mut out);
            simnorm_inplace(&mut out, g);
        }
        out
    }

    /// `self ← self + tau·(other − self)`, parameter by parameter (Polyak averaging of the
    /// target Q functions).
    pub fn lerp_from(&mut self, other: &NormedMlp, tau: f32) {
        let src: Vec<Tensor<f32>> = {
            let mut v = Vec::new();
            other.visit("", &mut |_, p| v.push(p.value.clone()));
            v
        };
        let mut i = 0;
        self.visit_mut("", &mut |_, p| {
            p.value.data_mut().iter_mut().zip(src[i].data()).for_each(|(a, &b)| *a += tau * (b - *a));
            i += 1;
        });
    }
}

/// Softmax within each group of `g` consecutive values.
pub fn simnorm_inplace(x: &mut [f32], g: usize) {
    for grp in x.chunks_exact_mut(g) {
        let m = grp.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let mut s = 0.0;
        for v in grp.iter_mut() {
            *v = (*v - m).exp();
            s += *v;
        }
        grp.iter_mut().for_each(|v| *v /= s);
    }
}

impl Module<f32> for NormedMlp {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<f32>)) {
        for (i, (lin, ln)) in self.hidden.iter().enumerate() {
            lin.visit(&join(prefix, &format!("{i}.linear")), f);
            ln.visit(&join(prefix, &format!("{i}.norm")), f);
        }
        self.out.visit(&join(prefix, "out"), f);
        if let Some(ln) = &self.out_norm {
            ln.visit(&join(prefix, "out_norm"), f);
        }
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<f32>)) {
        for (i, (lin, ln)) in self.hidden.iter_mut().enumerate() {
            lin.visit_mut(&join(prefix, &format!("{i}.linear")), f);
            ln.visit_mut(&join(prefix, &format!("{i}.norm")), f);
        }
        self.out.visit_mut(&join(prefix, "out"), f);
        if let Some(ln) = &mut self.out_norm {
            ln.visit_mut(&join(prefix, "out_norm"), f);
        }
    }
}
