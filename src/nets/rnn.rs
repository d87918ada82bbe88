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

/// A stack of LSTM or GRU layers. The output of a step is the top layer's `h`; the state is
/// one row of `state_size` values per sequence (layout in the module docs).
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
            return Err(Error::Config {
                field: "rnn".into(),
                msg: format!("input ({input}), hidden ({hidden}) and num_layers ({num_layers}) must be non-zero"),
            });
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
    /// Returns `(h', c', the layer's new state [B, per_layer·n])`.
    fn cell(&self, tape: &mut Tape<T>, k: usize, gi: Var, h: Var, c: Option<Var>) -> Result<(Var, Option<Var>, Var)> {
        let l = &self.layers[k];
        let n = self.hidden;
        let (w_hh, b_hh) = (tape.param(&l.weight_hh), tape.param(&l.bias_hh));
        let gh = tape.linear(h, w_hh, Some(b_hh))?;
        // `split` gives a cell state exactly when the kind is LSTM.
        match c {
            Some(c) => {
                // [h' | c'], the layout of the layer's state
                let hc = tape.lstm_cell(gi, gh, c)?;
                Ok((tape.slice(hc, 1, 0, n)?, Some(tape.slice(hc, 1, n, 2 * n)?), hc))
            }
            None => {
                let part = |tape: &mut Tape<T>, v: Var, j: usize| tape.slice(v, 1, j * n, (j + 1) * n);
                let (ir, hr, iz, hz, inn, hn) = (
                    part(tape, gi, 0)?,
                    part(tape, gh, 0)?,
                    part(tape, gi, 1)?,
                    part(tape, gh, 1)?,
                    part(tape, gi, 2)?,
                    part(tape, gh, 2)?,
                );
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
                let h2 = tape.add(nn, zd)?;
                Ok((h2, None, h2))
            }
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
        let mut parts = Vec::with_capacity(self.layers.len());
        for (k, l) in self.layers.iter().enumerate() {
            let (w, b) = (tape.param(&l.weight_ih), tape.param(&l.bias_ih));
            let gi = tape.linear(inp, w, Some(b))?;
            let (h, c) = self.split(tape, state, k)?;
            let (h2, _, layer_state) = self.cell(tape, k, gi, h, c)?;
            parts.push(layer_state);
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
    ///   state after each row's last valid step. Padded outputs are still part of the result,
    ///   so the caller excludes them from the loss: either weight each step by the same mask,
    ///   `Σ valid ⊙ ℓ / Σ valid`, or gather the valid rows of `outputs` viewed as `[T·B, H]`
    ///   with [`Tape::index_rows`] before the MLP head (rsl_rl's "unpad").
    ///
    /// For truncated BPTT from a stored hidden state, pass `state` as a [`Tape::constant`]:
    /// gradients then stop at the start of the sequence.
    ///
    /// The layers are evaluated one after another over the whole sequence, so the input
    /// projection of each layer is a single GEMM over all `T·B` rows.
    pub fn forward_seq(
        &self,
        tape: &mut Tape<T>,
        x: Var,
        state: Var,
        resets: Option<&[bool]>,
        valid: Option<&[bool]>,
    ) -> Result<(Var, Var)> {
        let xs = tape.shape(x).to_vec();
        if xs.len() != 3 || xs[2] != self.input {
            return Err(Error::shape("Rnn::forward_seq (input vs [T, B, in])", &xs, &[0, 0, self.input]));
        }
        let (steps, b, n) = (xs[0], xs[1], self.hidden);
        self.check_state(tape.shape(state), b, "Rnn::forward_seq (state vs [B, state_size])")?;
        for (name, m) in [("resets", resets), ("valid", valid)] {
            if let Some(m) = m.filter(|m| m.len() != steps * b) {
                return Err(Error::invalid("Rnn::forward_seq", format!("`{name}` has {} entries, needs T·B = {steps}·{b}", m.len())));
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
                let (h2, c2, _) = self.cell(tape, k, gi, h, c)?;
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
        for (buf, len) in
            [(&mut scratch.gi, rows * g), (&mut scratch.gh, rows * g), (&mut scratch.h, rows * n), (&mut scratch.out, rows * n)]
        {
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
                            // the fused cell's tanh (`Tape::lstm_cell`), so that rollout and update agree
                            let gg = (a[2 * n + j] + bh[2 * n + j]).fast_tanh();
                            let og = sig.f(a[3 * n + j] + bh[3 * n + j]);
                            let c = f * st[n + j] + i * gg;
                            st[n + j] = c;
                            og * c.fast_tanh()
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
            for (name, p) in
                [("weight_ih", &mut l.weight_ih), ("weight_hh", &mut l.weight_hh), ("bias_ih", &mut l.bias_ih), ("bias_hh", &mut l.bias_hh)]
            {
                f(&super::join(prefix, &format!("{name}_l{k}")), p);
            }
        }
    }
}

#[cfg(test)]
mod tests;
