//! The fused LSTM cell: one op for the gate activations, the cell update and the output,
//! instead of a dozen element-wise nodes with their slices and temporaries. The values and
//! gradients are those of the unfused chain (`sigmoid`/`tanh` of the gate slices of
//! `gi + gh`, `c' = f⊙c + i⊙g`, `h = o⊙tanh(c')`), the same operations in the same order,
//! except that its tanh is [`Real::fast_tanh`] (within 3 ulp of the exact value, and vectorized).

use super::elementwise::code::SIGMOID;
use super::elementwise::f_k;
use crate::nets::real::{Real, simd};
use crate::nets::tape::{Op, Tape, Var};
use crate::nets::tensor::Tensor;
use crate::{Error, Result};

/// What the backward of one cell needs beyond its inputs: the activated gates `[B, 4n]`
/// (i, f, g, o, PyTorch's order) and `tanh(c')` `[B, n]`.
#[derive(Clone, Debug)]
pub(crate) struct LstmSaved<T> {
    pub(crate) acts: Vec<T>,
    pub(crate) tanh_c: Vec<T>,
}

/// `y[j] = f(a[j] + b[j])`.
#[inline(always)]
fn add_map<T: Real>(y: &mut [T], a: &[T], b: &[T], f: impl Fn(T) -> T) {
    for ((y, &p), &q) in y.iter_mut().zip(a).zip(b) {
        *y = f(p + q);
    }
}

/// Forward of one cell: `gi`, `gh` `[B, 4n]`, `c` `[B, n]` → `([B, 2n] = [h | c'], saved)`.
fn forward<T: Real>(gi: &[T], gh: &[T], c: &[T], rows: usize, n: usize) -> (Vec<T>, LstmSaved<T>) {
    let mut out = crate::nets::pool::zeros(rows * 2 * n);
    let mut acts = crate::nets::pool::zeros(rows * 4 * n);
    let mut tanh_c = crate::nets::pool::zeros(rows * n);
    simd(
        #[inline(always)]
        || {
            for r in 0..rows {
                let (a, b) = (&gi[r * 4 * n..(r + 1) * 4 * n], &gh[r * 4 * n..(r + 1) * 4 * n]);
                let act = &mut acts[r * 4 * n..(r + 1) * 4 * n];
                // the g gate (columns 2n..3n) is a tanh, the others sigmoids
                let (ifg, og) = act.split_at_mut(3 * n);
                let (if_, gg) = ifg.split_at_mut(2 * n);
                add_map(
                    if_,
                    &a[..2 * n],
                    &b[..2 * n],
                    #[inline(always)]
                    |p| f_k::<T, SIGMOID>(T::ZERO, p),
                );
                add_map(
                    gg,
                    &a[2 * n..3 * n],
                    &b[2 * n..3 * n],
                    #[inline(always)]
                    |p| p.fast_tanh(),
                );
                add_map(
                    og,
                    &a[3 * n..],
                    &b[3 * n..],
                    #[inline(always)]
                    |p| f_k::<T, SIGMOID>(T::ZERO, p),
                );
                let (i, f, g) = (&if_[..n], &if_[n..], &*gg);
                let (h, c2) = out[r * 2 * n..(r + 1) * 2 * n].split_at_mut(n);
                let (cr, tc) = (&c[r * n..(r + 1) * n], &mut tanh_c[r * n..(r + 1) * n]);
                for j in 0..n {
                    c2[j] = f[j] * cr[j] + i[j] * g[j];
                    tc[j] = c2[j].fast_tanh();
                    h[j] = og[j] * tc[j];
                }
            }
        },
    );
    (out, LstmSaved { acts, tanh_c })
}

/// Backward of one cell given `dy [B, 2n] = [dh | dc']`: returns `(d(gi + gh) [B, 4n], dc [B, n])`.
pub(crate) fn backward<T: Real>(dy: &[T], c: &[T], s: &LstmSaved<T>, rows: usize, n: usize) -> (Vec<T>, Vec<T>) {
    let mut dpre = crate::nets::pool::zeros(rows * 4 * n);
    let mut dc = crate::nets::pool::zeros(rows * n);
    let one = T::ONE;
    simd(
        #[inline(always)]
        || {
            for r in 0..rows {
                let (dh, dc_out) = dy[r * 2 * n..(r + 1) * 2 * n].split_at(n);
                let act = &s.acts[r * 4 * n..(r + 1) * 4 * n];
                let tc = &s.tanh_c[r * n..(r + 1) * n];
                let cr = &c[r * n..(r + 1) * n];
                let dp = &mut dpre[r * 4 * n..(r + 1) * 4 * n];
                let dcr = &mut dc[r * n..(r + 1) * n];
                for j in 0..n {
                    let (i, f, g, o) = (act[j], act[n + j], act[2 * n + j], act[3 * n + j]);
                    // h = o·tanh(c'):  do = dh·tanh(c'),  d tanh(c') = dh·o
                    let d_o = dh[j] * tc[j];
                    let dtc = dh[j] * o;
                    // c' collects its own output gradient and that through tanh (1 − y²)
                    let dc2 = dc_out[j] + dtc * (one - tc[j] * tc[j]);
                    // c' = f·c + i·g
                    let (di, dg, df) = (dc2 * g, dc2 * i, dc2 * cr[j]);
                    dcr[j] = dc2 * f;
                    // through the activations: σ' = y(1 − y), tanh' = 1 − y²
                    dp[j] = di * (i * (one - i));
                    dp[n + j] = df * (f * (one - f));
                    dp[2 * n + j] = dg * (one - g * g);
                    dp[3 * n + j] = d_o * (o * (one - o));
                }
            }
        },
    );
    (dpre, dc)
}

impl<T: Real> Tape<T> {
    /// One LSTM cell update from the two gate projections `gi = x·W_ihᵀ + b_ih` and
    /// `gh = h·W_hhᵀ + b_hh` (`[B, 4n]`, gates in PyTorch's order i, f, g, o) and the cell
    /// state `c [B, n]`. Returns `[B, 2n]`: the new hidden state `h'` in columns `0..n`,
    /// the new cell state `c'` in `n..2n` (the layout of one layer of [`super::super::Rnn`]'s
    /// state). `c' = σ(f)⊙c + σ(i)⊙tanh(g)`, `h' = σ(o)⊙tanh(c')`.
    ///
    /// Second-order gradients ([`Tape::grad_graph`]) through it are unsupported.
    pub fn lstm_cell(&mut self, gi: Var, gh: Var, c: Var) -> Result<Var> {
        let (gs, hs, cs) = (self.shape(gi), self.shape(gh), self.shape(c));
        if gs.len() != 2 || gs[1] % 4 != 0 || hs != gs || cs.len() != 2 || cs[0] != gs[0] || cs[1] * 4 != gs[1] {
            return Err(Error::shape("lstm_cell (gates [B, 4n], [B, 4n] vs cell [B, n])", gs, cs));
        }
        let (rows, n) = (gs[0], cs[1]);
        let (out, saved) = forward(self.value(gi).data(), self.value(gh).data(), self.value(c).data(), rows, n);
        Ok(self.push(Tensor::from_parts(vec![rows, 2 * n], out), Op::LstmCell { gi, gh, c, saved }, &[gi, gh, c]))
    }
}
