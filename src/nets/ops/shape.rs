//! Ops that move data without arithmetic: reshape, transpose, concat, slice, gathers.

use crate::nets::real::Real;
use crate::nets::tape::{Op, Tape, Var};
use crate::nets::tensor::Tensor;
use crate::{Error, Result};

/// `(outer, axis_len, inner)` of a shape split at `axis`.
pub(crate) fn split_at_axis(shape: &[usize], axis: usize) -> (usize, usize, usize) {
    let outer = shape[..axis].iter().product();
    let inner = shape[axis + 1..].iter().product();
    (outer, shape[axis], inner)
}

pub(crate) fn concat_values<T: Real>(parts: &[&Tensor<T>], axis: usize) -> Result<Tensor<T>> {
    let first = parts.first().ok_or_else(|| Error::invalid("concat", "no tensors given"))?;
    if axis >= first.ndim() {
        return Err(Error::invalid("concat", format!("axis {axis} out of range for shape {:?}", first.shape())));
    }
    let mut shape = first.shape().to_vec();
    shape[axis] = 0;
    for p in parts {
        let ok = p.ndim() == first.ndim() && (0..first.ndim()).all(|d| d == axis || p.shape()[d] == first.shape()[d]);
        if !ok {
            return Err(Error::shape("concat", first.shape(), p.shape()));
        }
        shape[axis] += p.shape()[axis];
    }
    let (outer, _, inner) = split_at_axis(&shape, axis);
    let mut data = crate::nets::pool::with_capacity(shape.iter().product());
    for o in 0..outer {
        for p in parts {
            let block = p.shape()[axis] * inner;
            data.extend_from_slice(&p.data()[o * block..(o + 1) * block]);
        }
    }
    Ok(Tensor::from_parts(shape, data))
}

pub(crate) fn slice_values<T: Real>(a: &Tensor<T>, axis: usize, start: usize, end: usize) -> Result<Tensor<T>> {
    if axis >= a.ndim() || start > end || end > a.shape()[axis] {
        return Err(Error::invalid("slice", format!("axis {axis}, range {start}..{end} out of bounds for shape {:?}", a.shape())));
    }
    let (outer, len, inner) = split_at_axis(a.shape(), axis);
    let mut shape = a.shape().to_vec();
    shape[axis] = end - start;
    let mut data = crate::nets::pool::with_capacity(outer * (end - start) * inner);
    for o in 0..outer {
        let base = o * len * inner;
        data.extend_from_slice(&a.data()[base + start * inner..base + end * inner]);
    }
    Ok(Tensor::from_parts(shape, data))
}

impl<T: Real> Tape<T> {
    /// Same data under a new shape with the same element count.
    pub fn reshape(&mut self, a: Var, shape: &[usize]) -> Result<Var> {
        let t = self.value(a).pooled_copy().reshape(shape)?;
        Ok(self.push(t, Op::Reshape { a }, &[a]))
    }
    /// Transpose of a 2-D value.
    pub fn transpose(&mut self, a: Var) -> Result<Var> {
        let t = self.value(a).t()?;
        Ok(self.push(t, Op::Transpose { a }, &[a]))
    }
    /// Concatenation along `axis`; all other axes must agree.
    pub fn concat(&mut self, parts: &[Var], axis: usize) -> Result<Var> {
        let vals: Vec<&Tensor<T>> = parts.iter().map(|&p| self.value(p)).collect();
        let t = concat_values(&vals, axis)?;
        Ok(self.push(t, Op::Concat { parts: parts.to_vec(), axis }, parts))
    }
    /// `a[.., start..end, ..]` along `axis`.
    pub fn slice(&mut self, a: Var, axis: usize, start: usize, end: usize) -> Result<Var> {
        let t = slice_values(self.value(a), axis, start, end)?;
        Ok(self.push(t, Op::Slice { a, axis, start }, &[a]))
    }
    /// Rows `idx` of `a` viewed as `[rows, cols]` (an embedding lookup, or minibatch gather);
    /// output `[idx.len(), cols]`. Indices may repeat.
    pub fn index_rows(&mut self, a: Var, idx: &[usize]) -> Result<Var> {
        let v = self.value(a);
        let (rows, c) = (v.rows(), v.cols());
        if let Some(&bad) = idx.iter().find(|&&i| i >= rows) {
            return Err(Error::invalid("index_rows", format!("index {bad} out of range for {rows} rows (shape {:?})", v.shape())));
        }
        let mut data = crate::nets::pool::with_capacity(idx.len() * c);
        for &i in idx {
            data.extend_from_slice(v.row(i));
        }
        let t = Tensor::from_parts(vec![idx.len(), c], data);
        Ok(self.push(t, Op::IndexRows { a, idx: idx.to_vec() }, &[a]))
    }
    /// `out[r] = a[r, idx[r]]` for 2-D `a`; output `[rows, 1]` (log-prob of the taken action).
    pub fn gather_cols(&mut self, a: Var, idx: &[usize]) -> Result<Var> {
        let v = self.value(a);
        if v.ndim() != 2 || idx.len() != v.rows() {
            return Err(Error::shape("gather_cols (values vs indices)", v.shape(), &[idx.len()]));
        }
        let c = v.cols();
        if let Some(&bad) = idx.iter().find(|&&i| i >= c) {
            return Err(Error::invalid("gather_cols", format!("index {bad} out of range for {c} columns")));
        }
        let data = idx.iter().enumerate().map(|(r, &i)| v.data()[r * c + i]).collect();
        let t = Tensor::from_parts(vec![idx.len(), 1], data);
        Ok(self.push(t, Op::GatherCols { a, idx: idx.to_vec() }, &[a]))
    }
}
