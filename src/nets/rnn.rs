//! Recurrent layers: LSTM and GRU, following PyTorch's equations, gate order and parameter
//! layout so that `nn.LSTM` / `nn.GRU` weights (and rsl_rl's `memory.rnn.*`) map one to one.
//!
//! With `G` gates (4 for LSTM, 3 for GRU), hidden size `H`, per layer `k`:
//! `weight_ih_l{k} [G·H, in]`, `weight_hh_l{k} [G·H, H]`, `bias_ih_l{k} [G·H]`,
//! `bias_hh_l{k} [G·H]`, all initialised `U(±1/√H)`.
//!
//! LSTM (gates i, f, g, o):
//! `i = σ(W_ii x + b_ii + W_hi h + b_hi)`, `f = σ(..)`, `g = tanh(..)`, `o = σ(..)`,
//! `c' = f ⊙ c + i ⊙ g`, `h' = o ⊙ tanh(c')`.
//!
//! GRU (gates r, z, n):
//! `r = σ(W_ir x + b_ir + W_hr h + b_hr)`, `z = σ(..)`,
//! `n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))`, `h' = (1 − z) ⊙ n + z ⊙ h`.
//!
//! The recurrent state travels as one flat tensor `[B, state_size]` so that rollout storage
//! can keep it like any other per-env vector. Each layer owns a block of the row, in layer
//! order: `[h | c]` (2H) for LSTM, `[h]` (H) for GRU.

use super::init;
use super::module::{Module, Param};
use super::ops::UnaryKind;
use super::real::Real;
use super::tape::{Tape, Var};
use super::tensor::{Tensor, gemm_into};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Which recurrent cell a [`Rnn`] uses.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RnnKind {
    Lstm,
    Gru,
}

impl RnnKind {
    /// Gate blocks per layer: 4 (i, f, g, o) or 3 (r, z, n).
    pub fn gates(self) -> usize {
        match self {
            RnnKind::Lstm => 4,
            RnnKind::Gru => 3,
        }
    }
    /// State vectors of length H per layer: 2 (h, c) or 1 (h).
    fn per_layer(self) -> usize {
        match self {
            RnnKind::Lstm => 2,
            RnnKind::Gru => 1,
        }
    }
}

/// Parameters of one recurrent layer (PyTorch layout, see the module docs).
#[derive(Clone, Debug)]
pub struct RnnLayer<T> {
    pub weight_ih: Param<T>,
    pub weight_hh: Param<T>,
    pub bias_ih: Param<T>,
    pub bias_hh: Param<T>,
}

/// A stack of LSTM or GRU layers. The output of a step is the top layer's `h`.
#[derive(Clone, Debug)]
pub struct Rnn<T> {
    pub kind: RnnKind,
    pub layers: Vec<RnnLayer<T>>,
    input: usize,
    hidden: usize,
}

/// Buffers for [`Rnn::infer_step`]; they grow on first use and are then reused.
#[derive(Clone, Debug, Default)]
pub struct RnnScratch<T> {
    gi: Vec<T>,
    gh: Vec<T>,
    h: Vec<T>,
    out: Vec<T>,
}

/// `out[rows, n] = x[rows, k]·Wᵀ + b` with `W [n, k]` (the arithmetic of the tape's `linear`).
fn linear_into<T: Real>(x: &[T], rows: usize, w: &Tensor<T>, b: &Tensor<T>, out: &mut [T]) {
    let (n, k) = (w.shape()[0], w.shape()[1]);
    for r in out[..rows * n].chunks_exact_mut(n) {
        r.copy_from_slice(b.data());
    }
    gemm_into(rows, k, n, T::ONE, x, false, w.data(), true, T::ONE, &mut out[..rows * n]);
}

impl<T: Real> Rnn<T> {
    /// One layer of `kind` mapping `input` features to `hidden` units.
    pub fn new(kind: RnnKind, input: usize, hidden: usize, rng: &mut impl rand::Rng) -> Result<Self> {
        Self::with_layers(kind, input, hidden, 1, rng)
    }
    /// `num_layers` stacked layers; layer k > 0 reads the `h` of layer k − 1.
    pub fn with_layers(kind: RnnKind, input: usize, hidden: usize, num_layers: usize, rng: &mut impl rand::Rng) -> Result<Self> {
        if input == 0 || hidden == 0 || num_layers == 0 {
            return Err(Error::Config { field: "rnn".into(), msg: format!("input ({input}), hidden ({hidden}) and num_layers ({num_layers}) must be non-zero") });
        }
        let gh = kind.gates() * hidden;
        let layers = (0..num_layers)
            .map(|k| {
                let inp = if k == 0 { input } else { hidden };
                // PyTorch draws every RNN parameter from U(±1/√H).
                let mut p = |shape: &[usize]| Param::new(init::torch_default(shape, hidden, rng));
                RnnLayer { weight_ih: p(&[gh, inp]), weight_hh: p(&[gh, hidden]), bias_ih: p(&[gh]), bias_hh: p(&[gh]) }
            })
            .collect();
        Ok(Rnn { kind, layers, input, hidden })
    }
    pub fn input_size(&self) -> usize {
        self.input
    }
    pub fn hidden_size(&self) -> usize {
        self.hidden
    }
    pub fn num_layers(&self) -> usize {
        self.layers.len()
    }
    /// Width of one row of the flat state: `layers·2H` (LSTM) or `layers·H` (GRU).
    pub fn state_size(&self) -> usize {
        self.layers.len() * self.kind.per_layer() * self.hidden
    }
    /// The all-zero state for `rows` sequences, `[rows, state_size]`.
    pub fn zero_state(&self, rows: usize) -> Tensor<T> {
        Tensor::zeros(&[rows, self.state_size()])
    }

    /// `(h, c)` of layer `k` cut from the flat state `[B, S]` (`c` is `None` for GRU).
    fn split(&self, tape: &mut Tape<T>, state: Var, k: usize) -> Result<(Var, Option<Var>)> {
        let (h, per) = (self.hidden, self.kind.per_layer());
        let base = k * per * h;
        let hv = tape.slice(state, 1, base, base + h)?;
        let cv = match self.kind {
            RnnKind::Lstm => Some(tape.slice(state, 1, base + h, base + 2 * h)?),
            RnnKind::Gru => None,
        };
        Ok((hv, cv))
    }

    /// One cell update of layer `k` given its input projection `gi = x·W_ihᵀ + b_ih`.
    fn cell(&self, tape: &mut Tape<T>, k: usize, gi: Var, h: Var, c: Option<Var>) -> Result<(Var, Option<Var>)> {
        let l = &self.layers[k];
        let n = self.hidden;
        let (w_hh, b_hh) = (tape.param(&l.weight_hh), tape.param(&l.bias_hh));
        let gh = tape.linear(h, w_hh, Some(b_hh))?;
        match (self.kind, c) {
            (RnnKind::Lstm, Some(c)) => {
                let g = tape.add(gi, gh)?;
                let (ig, fg, gg, og) = (tape.slice(g, 1, 0, n)?, tape.slice(g, 1, n, 2 * n)?, tape.slice(g, 1, 2 * n, 3 * n)?, tape.slice(g, 1, 3 * n, 4 * n)?);
                let (i, f, g, o) = (tape.sigmoid(ig), tape.sigmoid(fg), tape.tanh(gg), tape.sigmoid(og));
                // c' = f ⊙ c + i ⊙ g
                let fc = tape.mul(f, c)?;
                let ig = tape.mul(i, g)?;
                let c2 = tape.add(fc, ig)?;
                // h' = o ⊙ tanh(c')
                let tc = tape.tanh(c2);
                Ok((tape.mul(o, tc)?, Some(c2)))
            }
            (RnnKind::Gru, None) => {
                let part = |tape: &mut Tape<T>, v: Var, j: usize| tape.slice(v, 1, j * n, (j + 1) * n);
                let (ir, hr, iz, hz, inn, hn) = (part(tape, gi, 0)?, part(tape, gh, 0)?, part(tape, gi, 1)?, part(tape, gh, 1)?, part(tape, gi, 2)?, part(tape, gh, 2)?);
                let pr = tape.add(ir, hr)?;
                let r = tape.sigmoid(pr);
                let pz = tape.add(iz, hz)?;
                let z = tape.sigmoid(pz);
                // n = tanh(W_in x + b_in + r ⊙ (W_hn h + b_hn))
                let rh = tape.mul(r, hn)?;
                let pn = tape.add(inn, rh)?;
                let nn = tape.tanh(pn);
                // h' = (1 − z) ⊙ n + z ⊙ h, computed as n + z ⊙ (h − n)
                let d = tape.sub(h, nn)?;
                let zd = tape.mul(z, d)?;
                Ok((tape.add(nn, zd)?, None))
            }
            _ => unreachable!("split() gives a cell state exactly for LSTM"),
        }
    }

    fn check_state(&self, shape: &[usize], rows: usize, op: &'static str) -> Result<()> {
        if shape != [rows, self.state_size()] {
            return Err(Error::shape(op, shape, &[rows, self.state_size()]));
        }
        Ok(())
    }

    /// One step on the tape: `x [B, in]`, `state [B, S]` → `(output h [B, H], state [B, S])`.
    /// The state may be a [`Tape::constant`] (a stored, detached state) or a leaf.
    pub fn step(&self, tape: &mut Tape<T>, x: Var, state: Var) -> Result<(Var, Var)> {
        let xs = tape.shape(x).to_vec();
        if xs.len() != 2 || xs[1] != self.input {
            return Err(Error::shape("Rnn::step (input vs [B, in])", &xs, &[xs.first().copied().unwrap_or(0), self.input]));
        }
        self.check_state(tape.shape(state), xs[0], "Rnn::step (state vs [B, state_size])")?;
        let mut inp = x;
        let mut parts = Vec::with_capacity(2 * self.layers.len());
        for (k, l) in self.layers.iter().enumerate() {
            let (w, b) = (tape.param(&l.weight_ih), tape.param(&l.bias_ih));
            let gi = tape.linear(inp, w, Some(b))?;
            let (h, c) = self.split(tape, state, k)?;
            let (h2, c2) = self.cell(tape, k, gi, h, c)?;
            parts.push(h2);
            parts.extend(c2);
            inp = h2;
        }
        let new_state = if parts.len() == 1 { parts[0] } else { tape.concat(&parts, 1)? };
        Ok((inp, new_state))
    }

    /// Runs a whole sequence `x [T, B, in]` from `state [B, S]`, returning
    /// `(outputs [T, B, H], final state [B, S])`.
    ///
    /// - `resets [T·B]` (row-major `[T, B]`): where set at `(t, b)`, row b's state is zeroed
    ///   **before** step t reads it (its episode ended at t − 1). The zeroing multiplies by a
    ///   constant `1 − mask`, so no gradient flows back across a reset.
    /// - `valid [T·B]`: marks the real steps of padded trajectories. At a padded step the
    ///   output is zero and the state is carried through unchanged, so the final state is the
    ///   state after each row's last valid step. Padded outputs are still part of the result:
    ///   a loss should weight each step by the same mask, e.g.
    ///   `Σ valid ⊙ ℓ(outputs) / Σ valid`.
    ///
    /// The layers are evaluated one after another over the whole sequence, so the input
    /// projection of each layer is a single GEMM over all `T·B` rows.
    pub fn forward_seq(&self, tape: &mut Tape<T>, x: Var, state: Var, resets: Option<&[bool]>, valid: Option<&[bool]>) -> Result<(Var, Var)> {
        let xs = tape.shape(x).to_vec();
        if xs.len() != 3 || xs[2] != self.input {
            return Err(Error::shape("Rnn::forward_seq (input vs [T, B, in])", &xs, &[0, 0, self.input]));
        }
        let (steps, b, n) = (xs[0], xs[1], self.hidden);
        self.check_state(tape.shape(state), b, "Rnn::forward_seq (state vs [B, state_size])")?;
        for (name, m) in [("resets", resets), ("valid", valid)] {
            if let Some(m) = m {
                if m.len() != steps * b {
                    return Err(Error::invalid("Rnn::forward_seq", format!("`{name}` has {} entries, needs T·B = {steps}·{b}", m.len())));
                }
            }
        }
        let mut inp = tape.reshape(x, &[steps * b, self.input])?;
        let mut finals = Vec::with_capacity(2 * self.layers.len());
        for (k, l) in self.layers.iter().enumerate() {
            let (w, bi) = (tape.param(&l.weight_ih), tape.param(&l.bias_ih));
            let gi_all = tape.linear(inp, w, Some(bi))?;
            let (mut h, mut c) = self.split(tape, state, k)?;
            let mut outs = Vec::with_capacity(steps);
            for t in 0..steps {
                let rows = t * b..(t + 1) * b;
                if let Some(r) = resets.map(|r| &r[rows.clone()]).filter(|r| r.iter().any(|&v| v)) {
                    let keep = tape.constant(Tensor::from_fn(&[b, 1], |i| if r[i] { T::ZERO } else { T::ONE }));
                    h = tape.mul(h, keep)?;
                    if let Some(cv) = c {
                        c = Some(tape.mul(cv, keep)?);
                    }
                }
                let gi = tape.slice(gi_all, 0, rows.start, rows.end)?;
                let (h2, c2) = self.cell(tape, k, gi, h, c)?;
                match valid.map(|v| &v[rows]).filter(|v| !v.iter().all(|&x| x)) {
                    Some(v) => {
                        let wide: Vec<bool> = (0..b * n).map(|i| v[i / n]).collect();
                        h = tape.select(&wide, h2, h)?;
                        if let (Some(c2), Some(cv)) = (c2, c) {
                            c = Some(tape.select(&wide, c2, cv)?);
                        }
                        let on = tape.constant(Tensor::from_fn(&[b, 1], |i| if v[i] { T::ONE } else { T::ZERO }));
                        outs.push(tape.mul(h2, on)?);
                    }
                    None => {
                        (h, c) = (h2, c2);
                        outs.push(h2);
                    }
                }
            }
            finals.push(h);
            finals.extend(c);
            inp = if outs.len() == 1 { outs[0] } else { tape.concat(&outs, 0)? };
        }
        let out = tape.reshape(inp, &[steps, b, n])?;
        let fin = if finals.len() == 1 { finals[0] } else { tape.concat(&finals, 1)? };
        Ok((out, fin))
    }

    /// One step without a tape, for the rollout: `x [rows, in]`, `state [rows, S]` updated in
    /// place; returns the output `h [rows, H]`. Same arithmetic as [`Rnn::step`]; allocates
    /// nothing once `scratch` has grown to `rows`.
    pub fn infer_step<'s>(&self, x: &[T], rows: usize, state: &mut [T], scratch: &'s mut RnnScratch<T>) -> Result<&'s [T]> {
        if x.len() != rows * self.input {
            return Err(Error::shape("Rnn::infer_step (input vs [rows, in])", &[x.len()], &[rows, self.input]));
        }
        if state.len() != rows * self.state_size() {
            return Err(Error::shape("Rnn::infer_step (state vs [rows, state_size])", &[state.len()], &[rows, self.state_size()]));
        }
        let (n, s) = (self.hidden, self.state_size());
        let g = self.kind.gates() * n;
        for (buf, len) in [(&mut scratch.gi, rows * g), (&mut scratch.gh, rows * g), (&mut scratch.h, rows * n), (&mut scratch.out, rows * n)] {
            if buf.len() < len {
                buf.resize(len, T::ZERO);
            }
        }
        let sig = UnaryKind::<T>::Sigmoid;
        for (k, l) in self.layers.iter().enumerate() {
            let RnnScratch { gi, gh, h, out } = &mut *scratch;
            let inp: &[T] = if k == 0 { x } else { &out[..rows * n] };
            linear_into(inp, rows, &l.weight_ih.value, &l.bias_ih.value, gi);
            let off = k * self.kind.per_layer() * n;
            for r in 0..rows {
                h[r * n..(r + 1) * n].copy_from_slice(&state[r * s + off..r * s + off + n]);
            }
            linear_into(h, rows, &l.weight_hh.value, &l.bias_hh.value, gh);
            for r in 0..rows {
                let (a, bh) = (&gi[r * g..(r + 1) * g], &gh[r * g..(r + 1) * g]);
                let st = &mut state[r * s + off..r * s + off + self.kind.per_layer() * n];
                let o = &mut out[r * n..(r + 1) * n];
                for j in 0..n {
                    let hj = match self.kind {
                        RnnKind::Lstm => {
                            let i = sig.f(a[j] + bh[j]);
                            let f = sig.f(a[n + j] + bh[n + j]);
                            let gg = (a[2 * n + j] + bh[2 * n + j]).tanh();
                            let og = sig.f(a[3 * n + j] + bh[3 * n + j]);
                            let c = f * st[n + j] + i * gg;
                            st[n + j] = c;
                            og * c.tanh()
                        }
                        RnnKind::Gru => {
                            let rg = sig.f(a[j] + bh[j]);
                            let z = sig.f(a[n + j] + bh[n + j]);
                            let nn = (a[2 * n + j] + rg * bh[2 * n + j]).tanh();
                            nn + z * (st[j] - nn)
                        }
                    };
                    st[j] = hj;
                    o[j] = hj;
                }
            }
        }
        Ok(&scratch.out[..rows * n])
    }

    /// Zeroes the state rows whose `mask` entry is set (envs whose episode just ended);
    /// `state [mask.len(), S]`.
    pub fn reset_rows(&self, state: &mut [T], mask: &[bool]) -> Result<()> {
        let s = self.state_size();
        if state.len() != mask.len() * s {
            return Err(Error::shape("Rnn::reset_rows (state vs [mask.len(), state_size])", &[state.len()], &[mask.len(), s]));
        }
        for (row, &m) in state.chunks_exact_mut(s).zip(mask) {
            if m {
                row.iter_mut().for_each(|v| *v = T::ZERO);
            }
        }
        Ok(())
    }
}

impl<T: Real> Module<T> for Rnn<T> {
    /// PyTorch's names: `weight_ih_l{k}`, `weight_hh_l{k}`, `bias_ih_l{k}`, `bias_hh_l{k}`.
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<T>)) {
        for (k, l) in self.layers.iter().enumerate() {
            for (name, p) in [("weight_ih", &l.weight_ih), ("weight_hh", &l.weight_hh), ("bias_ih", &l.bias_ih), ("bias_hh", &l.bias_hh)] {
                f(&super::join(prefix, &format!("{name}_l{k}")), p);
            }
        }
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<T>)) {
        for (k, l) in self.layers.iter_mut().enumerate() {
            for (name, p) in [("weight_ih", &mut l.weight_ih), ("weight_hh", &mut l.weight_hh), ("bias_ih", &mut l.bias_ih), ("bias_hh", &mut l.bias_hh)] {
                f(&super::join(prefix, &format!("{name}_l{k}")), p);
            }
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::nets::gradcheck::{check_module, sample};
    use crate::nets::module::{Grads, ParamId};
    use crate::nets::{Linear, Tensor};
    use rand::{Rng, SeedableRng};
    use std::collections::HashMap;

    /// A plain Adam for the learning tests (no optimizer module exists at this layer yet).
    pub(crate) struct Adam {
        lr: f64,
        t: i32,
        moments: HashMap<ParamId, (Vec<f64>, Vec<f64>)>,
    }

    impl Adam {
        pub(crate) fn new(lr: f64) -> Self {
            Adam { lr, t: 0, moments: HashMap::new() }
        }
        /// Starts a new iteration (advances the bias-correction counter).
        pub(crate) fn tick(&mut self) {
            self.t += 1;
        }
        pub(crate) fn update<T: Real, M: Module<T>>(&mut self, m: &mut M, grads: &Grads<T>) {
            let (b1, b2, t) = (0.9f64, 0.999f64, self.t);
            m.visit_mut("", &mut |_, p| {
                let Some(g) = grads.param(p) else { return };
                let (mo, v) = self.moments.entry(p.id()).or_insert_with(|| (vec![0.0; g.len()], vec![0.0; g.len()]));
                for (i, w) in p.value.data_mut().iter_mut().enumerate() {
                    let gi = g.data()[i].to_f64();
                    mo[i] = b1 * mo[i] + (1.0 - b1) * gi;
                    v[i] = b2 * v[i] + (1.0 - b2) * gi * gi;
                    let (mh, vh) = (mo[i] / (1.0 - b1.powi(t)), v[i] / (1.0 - b2.powi(t)));
                    *w -= T::from_f64(self.lr * mh / (vh.sqrt() + 1e-8));
                }
            });
        }
    }

    fn rnn<T: Real>(kind: RnnKind, input: usize, hidden: usize, layers: usize, seed: u64) -> Rnn<T> {
        Rnn::with_layers(kind, input, hidden, layers, &mut rand_chacha::ChaCha8Rng::seed_from_u64(seed)).unwrap()
    }

    /// `[T, B]` mask with the given `(t, b)` entries set.
    fn mask(steps: usize, b: usize, set: &[(usize, usize)]) -> Vec<bool> {
        let mut m = vec![false; steps * b];
        set.iter().for_each(|&(t, r)| m[t * b + r] = true);
        m
    }

    /// Outputs and final state flattened into one vector, so one check covers both.
    fn seq_all(tape: &mut Tape<f64>, m: &Rnn<f64>, v: &[Var], resets: Option<&[bool]>, valid: Option<&[bool]>) -> Result<Var> {
        let (out, fin) = m.forward_seq(tape, v[0], v[1], resets, valid)?;
        let n_out = tape.value(out).len();
        let n_fin = tape.value(fin).len();
        let a = tape.reshape(out, &[n_out])?;
        let b = tape.reshape(fin, &[n_fin])?;
        tape.concat(&[a, b], 0)
    }

    #[test]
    fn gradcheck_six_steps_with_reset_and_padding() {
        let (steps, b) = (6, 3);
        let resets = mask(steps, b, &[(3, 1)]);
        // row 2 is a padded trajectory of length 4
        let valid: Vec<bool> = (0..steps * b).map(|i| !(i % b == 2 && i / b >= 4)).collect();
        for (kind, layers) in [(RnnKind::Lstm, 1), (RnnKind::Gru, 1), (RnnKind::Lstm, 2), (RnnKind::Gru, 2)] {
            let m = rnn::<f64>(kind, 3, 4, layers, 11);
            let x = sample(&[steps, b, 3], 1);
            let h0 = sample(&[b, m.state_size()], 2);
            check_module(&m, &[x.clone(), h0.clone()], |t, m, v| seq_all(t, m, v, Some(&resets), None)).unwrap_or_else(|e| panic!("{kind:?} x{layers}, resets: {e}"));
            if layers == 1 {
                check_module(&m, &[x, h0], |t, m, v| seq_all(t, m, v, Some(&resets), Some(&valid))).unwrap_or_else(|e| panic!("{kind:?}, resets + valid: {e}"));
            }
        }
    }

    #[test]
    fn gradcheck_tape_step() {
        for kind in [RnnKind::Lstm, RnnKind::Gru] {
            let m = rnn::<f64>(kind, 3, 4, 2, 12);
            let (x, h0) = (sample(&[2, 3], 3), sample(&[2, m.state_size()], 4));
            check_module(&m, &[x, h0], |t, m, v| {
                let (_, s1) = m.step(t, v[0], v[1])?;
                let (_, s2) = m.step(t, v[0], s1)?;
                Ok(s2)
            })
            .unwrap_or_else(|e| panic!("{kind:?}: {e}"));
        }
    }

    #[test]
    fn reset_cuts_the_dependence_on_earlier_steps() {
        let (steps, b, reset_at) = (6, 3, 3);
        let resets = mask(steps, b, &[(reset_at, 1)]);
        for kind in [RnnKind::Lstm, RnnKind::Gru] {
            let m = rnn::<f64>(kind, 3, 4, 1, 13);
            // d Σ out[t ≥ reset_at, row, :] / d inputs
            let grads_for_row = |row: usize| {
                let mut tape = Tape::new();
                let x = tape.leaf(sample(&[steps, b, 3], 5));
                let h0 = tape.leaf(sample(&[b, m.state_size()], 6));
                let (out, _) = m.forward_seq(&mut tape, x, h0, Some(&resets), None).unwrap();
                let seed = Tensor::from_fn(&[steps, b, 4], |i| if i / (b * 4) >= reset_at && (i / 4) % b == row { 1.0 } else { 0.0 });
                let g = tape.backward_with(out, seed).unwrap();
                (g.leaf_index(x.index()).unwrap().clone(), g.leaf_index(h0.index()).cloned().unwrap_or_else(|| Tensor::zeros(&[b, m.state_size()])))
            };
            let at = |g: &Tensor<f64>, t: usize, r: usize| g.data()[(t * b + r) * 3..(t * b + r + 1) * 3].to_vec();
            let (gx, gh) = grads_for_row(1);
            for t in 0..reset_at {
                assert!(at(&gx, t, 1).iter().all(|&v| v == 0.0), "{kind:?}: step {t} leaks through the reset: {:?}", at(&gx, t, 1));
            }
            assert!(gh.row(1).iter().all(|&v| v == 0.0), "{kind:?}: initial state leaks through the reset");
            assert!(at(&gx, reset_at, 1).iter().any(|&v| v.abs() > 1e-6), "{kind:?}: no gradient after the reset");
            let (gx, gh) = grads_for_row(0);
            for t in 0..reset_at {
                assert!(at(&gx, t, 0).iter().any(|&v| v.abs() > 1e-6), "{kind:?}: row without reset lost its gradient at step {t}");
            }
            assert!(gh.row(0).iter().any(|&v| v.abs() > 1e-6));
        }
    }

    #[test]
    fn padded_steps_output_zero_and_keep_the_state() {
        let (steps, b) = (6, 3);
        let valid: Vec<bool> = (0..steps * b).map(|i| !(i % b == 2 && i / b >= 4)).collect();
        for kind in [RnnKind::Lstm, RnnKind::Gru] {
            let m = rnn::<f64>(kind, 3, 4, 2, 14);
            let x = sample(&[steps, b, 3], 7);
            let h0 = sample(&[b, m.state_size()], 8);
            let mut tape = Tape::new();
            let (xv, hv) = (tape.constant(x.clone()), tape.constant(h0.clone()));
            let (out, fin) = m.forward_seq(&mut tape, xv, hv, None, Some(&valid)).unwrap();
            for t in 4..steps {
                let o = &tape.value(out).data()[(t * b + 2) * 4..(t * b + 3) * 4];
                assert!(o.iter().all(|&v| v == 0.0), "{kind:?}: padded output at step {t}: {o:?}");
            }
            // the same row run for its 4 valid steps only
            let x4 = tape.constant(Tensor::new(&[4, b, 3], x.data()[..4 * b * 3].to_vec()).unwrap());
            let (_, fin4) = m.forward_seq(&mut tape, x4, hv, None, None).unwrap();
            assert_eq!(tape.value(fin).row(2), tape.value(fin4).row(2), "{kind:?}");
            assert_ne!(tape.value(fin).row(0), tape.value(fin4).row(0));
        }
    }

    #[test]
    fn infer_step_equals_tape_with_resets() {
        for (kind, layers, rows) in [(RnnKind::Lstm, 1, 1), (RnnKind::Gru, 1, 1), (RnnKind::Lstm, 2, 5), (RnnKind::Gru, 2, 5)] {
            let m = rnn::<f32>(kind, 6, 8, layers, 15);
            let steps = 5;
            let x: Tensor<f32> = sample(&[steps, rows, 6], 9).cast();
            let h0: Tensor<f32> = sample(&[rows, m.state_size()], 10).cast();
            let resets = mask(steps, rows, &[(2, rows - 1), (4, 0)]);
            let mut tape = Tape::new();
            let (xv, hv) = (tape.constant(x.clone()), tape.constant(h0.clone()));
            let (out, fin) = m.forward_seq(&mut tape, xv, hv, Some(&resets), None).unwrap();
            // the first step, through `step`
            let x0 = tape.constant(Tensor::new(&[rows, 6], x.data()[..rows * 6].to_vec()).unwrap());
            let (y0, _) = m.step(&mut tape, x0, hv).unwrap();

            let mut state = h0.data().to_vec();
            let mut scratch = RnnScratch::default();
            for t in 0..steps {
                m.reset_rows(&mut state, &resets[t * rows..(t + 1) * rows]).unwrap();
                let y = m.infer_step(&x.data()[t * rows * 6..(t + 1) * rows * 6], rows, &mut state, &mut scratch).unwrap();
                let want = &tape.value(out).data()[t * rows * 8..(t + 1) * rows * 8];
                let diff = y.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
                assert!(diff < 1e-5, "{kind:?} x{layers}, rows {rows}, step {t}: {diff}");
                if t == 0 {
                    assert!(y.iter().zip(tape.value(y0).data()).all(|(a, b)| (a - b).abs() < 1e-5));
                }
            }
            let diff = state.iter().zip(tape.value(fin).data()).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
            assert!(diff < 1e-5, "{kind:?} final state: {diff}");
        }
    }

    #[test]
    fn reset_rows_zeroes_only_marked_rows_and_shapes_are_checked() {
        let m = rnn::<f32>(RnnKind::Lstm, 2, 3, 1, 16);
        let mut state = vec![1.0f32; 3 * 6];
        m.reset_rows(&mut state, &[false, true, false]).unwrap();
        assert!(state[..6].iter().chain(&state[12..]).all(|&v| v == 1.0) && state[6..12].iter().all(|&v| v == 0.0));
        assert!(m.reset_rows(&mut state, &[true]).is_err());
        // one env (rsl_rl PR #35 broke on num_envs = 1)
        let mut one = vec![1.0f32; 6];
        m.reset_rows(&mut one, &[true]).unwrap();
        assert!(one.iter().all(|&v| v == 0.0));
        let mut scratch = RnnScratch::default();
        assert!(m.infer_step(&[0.0; 3], 1, &mut one, &mut scratch).is_err());
        assert!(m.infer_step(&[0.0; 2], 1, &mut [0.0; 5], &mut scratch).is_err());
        let mut tape = Tape::new();
        let x = tape.constant(Tensor::zeros(&[2, 2]));
        let bad = tape.constant(Tensor::zeros(&[2, 5]));
        assert!(m.step(&mut tape, x, bad).is_err());
        assert!(Rnn::<f32>::new(RnnKind::Gru, 0, 3, &mut rand_chacha::ChaCha8Rng::seed_from_u64(0)).is_err());
    }

    #[test]
    fn parameter_names_shapes_and_init_follow_pytorch() {
        let m = rnn::<f64>(RnnKind::Lstm, 5, 8, 2, 17);
        let named = m.named_tensors();
        let names: Vec<&str> = named.iter().map(|(n, _)| n.as_str()).collect();
        assert_eq!(names, ["weight_ih_l0", "weight_hh_l0", "bias_ih_l0", "bias_hh_l0", "weight_ih_l1", "weight_hh_l1", "bias_ih_l1", "bias_hh_l1"]);
        let shapes: Vec<&[usize]> = named.iter().map(|(_, t)| t.shape()).collect();
        assert_eq!(shapes, [&[32, 5][..], &[32, 8], &[32], &[32], &[32, 8], &[32, 8], &[32], &[32]]);
        let bound = 1.0 / 8f64.sqrt();
        assert!(named.iter().all(|(_, t)| t.data().iter().all(|v| v.abs() <= bound)));
        assert_eq!((m.state_size(), m.hidden_size(), m.num_layers()), (32, 8, 2));
        let g = rnn::<f64>(RnnKind::Gru, 5, 8, 1, 18);
        assert_eq!(g.named_tensors()[1].1.shape(), &[24, 8]);
        assert_eq!(g.state_size(), 8);
    }

    /// With H = 1 every gate is one number, so the gate order can be checked by hand.
    #[test]
    fn gate_order_matches_pytorch_by_hand() {
        let sig = |v: f64| 1.0 / (1.0 + (-v).exp());
        let (x, h, c) = (0.7, -0.4, 0.9);
        for kind in [RnnKind::Lstm, RnnKind::Gru] {
            let mut m = rnn::<f64>(kind, 1, 1, 1, 19);
            let g = kind.gates();
            let wi: Vec<f64> = (0..g).map(|j| 0.3 + 0.2 * j as f64).collect();
            let wh: Vec<f64> = (0..g).map(|j| -0.5 + 0.3 * j as f64).collect();
            let bi: Vec<f64> = (0..g).map(|j| 0.1 * j as f64 - 0.1).collect();
            let bh: Vec<f64> = (0..g).map(|j| 0.05 - 0.07 * j as f64).collect();
            let l = &mut m.layers[0];
            l.weight_ih.value = Tensor::new(&[g, 1], wi.clone()).unwrap();
            l.weight_hh.value = Tensor::new(&[g, 1], wh.clone()).unwrap();
            l.bias_ih.value = Tensor::new(&[g], bi.clone()).unwrap();
            l.bias_hh.value = Tensor::new(&[g], bh.clone()).unwrap();
            let pre = |j: usize| wi[j] * x + bi[j] + wh[j] * h + bh[j];
            let want = match kind {
                RnnKind::Lstm => {
                    let c2 = sig(pre(1)) * c + sig(pre(0)) * pre(2).tanh();
                    vec![sig(pre(3)) * c2.tanh(), c2]
                }
                RnnKind::Gru => {
                    let (r, z) = (sig(pre(0)), sig(pre(1)));
                    let n = (wi[2] * x + bi[2] + r * (wh[2] * h + bh[2])).tanh();
                    vec![(1.0 - z) * n + z * h]
                }
            };
            let mut state = if kind == RnnKind::Lstm { vec![h, c] } else { vec![h] };
            m.infer_step(&[x], 1, &mut state, &mut RnnScratch::default()).unwrap();
            let mut tape = Tape::new();
            let xv = tape.constant(Tensor::new(&[1, 1], vec![x]).unwrap());
            let sv = tape.constant(Tensor::new(&[1, want.len()], if kind == RnnKind::Lstm { vec![h, c] } else { vec![h] }).unwrap());
            let (_, s2) = m.step(&mut tape, xv, sv).unwrap();
            for (k, w) in want.iter().enumerate() {
                assert!((state[k] - w).abs() < 1e-12 && (tape.value(s2).data()[k] - w).abs() < 1e-12, "{kind:?}[{k}]: {} / {} vs {w}", state[k], tape.value(s2).data()[k]);
            }
        }
    }

    /// Each recurrent cell learns to output its input from two steps earlier.
    #[test]
    fn learns_a_two_step_delay() {
        let (steps, b, delay, hidden) = (10, 32, 2, 16);
        for kind in [RnnKind::Lstm, RnnKind::Gru] {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(21);
            let mut m: Rnn<f32> = Rnn::new(kind, 1, hidden, &mut rng).unwrap();
            let mut head: Linear<f32> = Linear::new(hidden, 1, true, &mut rng);
            let mut adam = Adam::new(1e-2);
            let loss_of = |m: &Rnn<f32>, head: &Linear<f32>, rng: &mut rand_chacha::ChaCha8Rng| {
                let x: Vec<f32> = (0..steps * b).map(|_| rng.random::<f32>() * 2.0 - 1.0).collect();
                let target = Tensor::new(&[(steps - delay) * b, 1], x[..(steps - delay) * b].to_vec()).unwrap();
                let mut tape = Tape::new();
                let xv = tape.constant(Tensor::new(&[steps, b, 1], x).unwrap());
                let h0 = tape.constant(m.zero_state(b));
                let (out, _) = m.forward_seq(&mut tape, xv, h0, None, None).unwrap();
                let flat = tape.reshape(out, &[steps * b, hidden]).unwrap();
                let late = tape.slice(flat, 0, delay * b, steps * b).unwrap();
                let y = head.forward(&mut tape, late).unwrap();
                let tv = tape.constant(target);
                let loss = tape.mse(y, tv).unwrap();
                (tape.value(loss).item().unwrap(), tape.backward(loss).unwrap())
            };
            let mut last = f32::INFINITY;
            for it in 0..400 {
                let (loss, grads) = loss_of(&m, &head, &mut rng);
                adam.tick();
                adam.update(&mut m, &grads);
                adam.update(&mut head, &grads);
                if it >= 390 {
                    last = last.min(loss);
                }
            }
            // predicting zero scores 1/3 (the variance of U(−1, 1))
            let (eval, _) = loss_of(&m, &head, &mut rng);
            assert!(eval < 0.005, "{kind:?}: loss after training {eval} (best of last steps {last})");
        }
    }
}
