//! Reductions and row-wise normalisations: sums and means, softmax / log-softmax, SimNorm,
//! LayerNorm, and the losses built from them.

use super::shape::split_at_axis;
use crate::nets::real::Real;
use crate::nets::tape::{Op, Tape, Var};
use crate::nets::tensor::Tensor;
use crate::{Error, Result};

pub(crate) fn sum_axis_values<T: Real>(a: &Tensor<T>, axis: usize, keepdim: bool) -> Result<Tensor<T>> {
    if axis >= a.ndim() {
        return Err(Error::invalid("sum_axis", format!("axis {axis} out of range for shape {:?}", a.shape())));
    }
    let (outer, len, inner) = split_at_axis(a.shape(), axis);
    let mut out = crate::nets::pool::zeros(outer * inner);
    for o in 0..outer {
        for l in 0..len {
            let src = &a.data()[(o * len + l) * inner..(o * len + l + 1) * inner];
            out[o * inner..(o + 1) * inner].iter_mut().zip(src).for_each(|(d, &s)| *d += s);
        }
    }
    let mut shape = a.shape().to_vec();
    if keepdim {
        shape[axis] = 1;
    } else {
        shape.remove(axis);
        if shape.is_empty() {
            shape.push(1);
        }
    }
    Ok(Tensor::from_parts(shape, out))
}

/// Softmax (or log-softmax) of each row of the `[rows, cols]` view, max-shifted for stability.
pub(crate) fn softmax_values<T: Real>(a: &Tensor<T>, log: bool) -> Tensor<T> {
    let c = a.cols();
    let mut out = a.data().to_vec();
    for row in out.chunks_exact_mut(c.max(1)) {
        let m = row.iter().copied().fold(row[0], T::max);
        let mut s = T::ZERO;
        for v in row.iter_mut() {
            *v -= m;
            s += v.exp();
        }
        if log {
            let ls = s.ln();
            row.iter_mut().for_each(|v| *v -= ls);
        } else {
            row.iter_mut().for_each(|v| *v = v.exp() / s);
        }
    }
    Tensor::from_parts(a.shape().to_vec(), out)
}

impl<T: Real> Tape<T> {
    /// Sum of all elements, shape `[1]`.
    pub fn sum(&mut self, a: Var) -> Var {
        let t = Tensor::scalar(self.value(a).sum());
        self.push(t, Op::SumAll { a }, &[a])
    }
    /// Mean of all elements, shape `[1]`.
    pub fn mean(&mut self, a: Var) -> Var {
        let n = self.value(a).len().max(1);
        let s = self.sum(a);
        self.mul_scalar(s, T::ONE / T::from_f64(n as f64))
    }
    /// Sum over `axis`; the axis is dropped unless `keepdim`.
    pub fn sum_axis(&mut self, a: Var, axis: usize, keepdim: bool) -> Result<Var> {
        let t = sum_axis_values(self.value(a), axis, keepdim)?;
        Ok(self.push(t, Op::SumAxis { a, axis }, &[a]))
    }
    /// Mean over `axis`; the axis is dropped unless `keepdim`.
    pub fn mean_axis(&mut self, a: Var, axis: usize, keepdim: bool) -> Result<Var> {
        let n = *self.shape(a).get(axis).unwrap_or(&1);
        let s = self.sum_axis(a, axis, keepdim)?;
        Ok(self.mul_scalar(s, T::ONE / T::from_f64(n.max(1) as f64)))
    }
    /// Softmax over the last axis.
    pub fn softmax(&mut self, a: Var) -> Var {
        let t = softmax_values(self.value(a), false);
        self.push(t, Op::Softmax { a }, &[a])
    }
    /// Log-softmax over the last axis.
    pub fn log_softmax(&mut self, a: Var) -> Var {
        let t = softmax_values(self.value(a), true);
        self.push(t, Op::LogSoftmax { a }, &[a])
    }
    /// SimNorm (TD-MPC2): the last axis is split into groups of `group` values and each
    /// group goes through a softmax. The last axis must be a multiple of `group`.
    pub fn simnorm(&mut self, a: Var, group: usize) -> Result<Var> {
        let shape = self.shape(a).to_vec();
        let c = *shape.last().unwrap_or(&1);
        if group == 0 || !c.is_multiple_of(group) {
            return Err(Error::invalid("simnorm", format!("last axis {c} of shape {shape:?} is not a multiple of group size {group}")));
        }
        let n = self.value(a).len();
        let g = self.reshape(a, &[n / group, group])?;
        let s = self.softmax(g);
        self.reshape(s, &shape)
    }
    /// LayerNorm over the last axis: `(x − μ)/√(σ² + eps)·γ + β`, `γ`, `β` of shape `[cols]`.
    pub fn layer_norm(&mut self, x: Var, gamma: Var, beta: Var, eps: T) -> Result<Var> {
        let xv = self.value(x);
        let c = xv.cols();
        if self.value(gamma).len() != c || self.value(beta).len() != c {
            return Err(Error::shape("layer_norm (input vs gamma)", xv.shape(), self.shape(gamma)));
        }
        let (gv, bv) = (self.value(gamma).data(), self.value(beta).data());
        let rows = xv.rows();
        let mut out = crate::nets::pool::zeros(xv.len());
        let mut mean = Vec::with_capacity(rows);
        let mut rstd = Vec::with_capacity(rows);
        let inv_c = T::ONE / T::from_f64(c as f64);
        for (r, o) in out.chunks_exact_mut(c).enumerate() {
            let row = xv.row(r);
            let m = row.iter().copied().sum::<T>() * inv_c;
            let var = row.iter().map(|&v| (v - m) * (v - m)).sum::<T>() * inv_c;
            let rs = T::ONE / (var + eps).sqrt();
            for j in 0..c {
                o[j] = (row[j] - m) * rs * gv[j] + bv[j];
            }
            mean.push(m);
            rstd.push(rs);
        }
        let t = Tensor::from_parts(xv.shape().to_vec(), out);
        Ok(self.push(t, Op::LayerNorm { x, gamma, beta, mean, rstd }, &[x, gamma, beta]))
    }

    /// Mean squared error `mean((a − b)²)`, shape `[1]`.
    pub fn mse(&mut self, a: Var, b: Var) -> Result<Var> {
        let d = self.sub(a, b)?;
        let s = self.square(d);
        Ok(self.mean(s))
    }
    /// Mean Huber loss of `a − b` with threshold `delta`, shape `[1]`.
    pub fn huber(&mut self, a: Var, b: Var, delta: T) -> Result<Var> {
        let d = self.sub(a, b)?;
        let h = self.unary(super::elementwise::UnaryKind::Huber(delta), d);
        Ok(self.mean(h))
    }
    /// Cross-entropy of `[rows, classes]` logits against class indices, mean over rows.
    pub fn cross_entropy(&mut self, logits: Var, targets: &[usize]) -> Result<Var> {
        let lp = self.log_softmax(logits);
        let picked = self.gather_cols(lp, targets)?;
        let m = self.mean(picked);
        Ok(self.neg(m))
    }
    /// Cross-entropy against target distributions `[rows, classes]` (soft labels), mean over
    /// rows: `−mean_r Σ_c p[r,c]·log softmax(logits)[r,c]`.
    pub fn soft_cross_entropy(&mut self, logits: Var, target_probs: Var) -> Result<Var> {
        let rows = self.value(logits).rows();
        let lp = self.log_softmax(logits);
        let prod = self.mul(lp, target_probs)?;
        let s = self.sum(prod);
        Ok(self.mul_scalar(s, -T::ONE / T::from_f64(rows.max(1) as f64)))
    }
}
