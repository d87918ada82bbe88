//! Matrix products: general matmul with transpose flags and the fused Linear layer op.

use crate::nets::real::Real;
use crate::nets::tape::{Op, Tape, Var};
use crate::nets::tensor::{Tensor, gemm_into, matmul_t};
use crate::{Error, Result};

/// `y = x·Wᵀ + b` for `x` viewed as `[rows, in]`, `w [out, in]`, `b [out]`; `y` keeps the
/// leading axes of `x` and ends in `out`.
pub(crate) fn linear_values<T: Real>(x: &Tensor<T>, w: &Tensor<T>, b: Option<&Tensor<T>>) -> Result<Tensor<T>> {
    if w.ndim() != 2 || x.cols() != w.shape()[1] {
        return Err(Error::shape("linear (input vs weight [out, in])", x.shape(), w.shape()));
    }
    let (rows, k, n) = (x.rows(), w.shape()[1], w.shape()[0]);
    let mut out = crate::nets::pool::zeros(rows * n);
    let beta = match b {
        Some(b) => {
            if b.len() != n {
                return Err(Error::shape("linear (bias vs weight [out, in])", b.shape(), w.shape()));
            }
            for r in out.chunks_exact_mut(n) {
                r.copy_from_slice(b.data());
            }
            T::ONE
        }
        None => T::ZERO,
    };
    gemm_into(rows, k, n, T::ONE, x.data(), false, w.data(), true, beta, &mut out);
    let mut shape = x.shape().to_vec();
    if shape.is_empty() {
        shape.push(1);
    }
    *shape.last_mut().unwrap() = n;
    Ok(Tensor::from_parts(shape, out))
}

impl<T: Real> Tape<T> {
    /// `a·b` for 2-D `b`; `a` may have leading axes, folded into rows.
    pub fn matmul(&mut self, a: Var, b: Var) -> Result<Var> {
        self.matmul_t(a, false, b, false)
    }
    /// `op(a)·op(b)` where `op` transposes when its flag is set (a transposed `a` must be 2-D).
    pub fn matmul_t(&mut self, a: Var, ta: bool, b: Var, tb: bool) -> Result<Var> {
        let t = matmul_t(self.value(a), ta, self.value(b), tb)?;
        Ok(self.push(t, Op::MatMul { a, b, ta, tb }, &[a, b]))
    }
    /// The fused affine map of a Linear layer: `x·Wᵀ + b`, `w [out, in]`, `b [out]`.
    pub fn linear(&mut self, x: Var, w: Var, b: Option<Var>) -> Result<Var> {
        let t = linear_values(self.value(x), self.value(w), b.map(|b| self.value(b)))?;
        let mut inputs = vec![x, w];
        inputs.extend(b);
        Ok(self.push(t, Op::Linear { x, w, b }, &inputs))
    }
}
