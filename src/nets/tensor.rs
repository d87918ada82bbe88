//! Row-major, shape-checked n-dimensional arrays.

use super::real::Real;
use crate::{Error, Result};

/// A row-major array. `data.len()` always equals the product of `shape` (an empty shape is a
/// scalar holding one value). Operations that combine tensors check shapes and return
/// [`Error::Shape`] naming both.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor<T> {
    shape: Vec<usize>,
    data: Vec<T>,
}

impl<T: Real> Tensor<T> {
    /// A tensor from its shape and row-major data; errors if the sizes disagree.
    pub fn new(shape: &[usize], data: Vec<T>) -> Result<Self> {
        let n: usize = shape.iter().product();
        if n != data.len() {
            return Err(Error::Shape { op: "Tensor::new", lhs: shape.to_vec(), rhs: vec![data.len()] });
        }
        Ok(Tensor { shape: shape.to_vec(), data })
    }
    /// Like [`Tensor::new`] for internal callers that computed `data` from `shape`.
    pub(crate) fn from_parts(shape: Vec<usize>, data: Vec<T>) -> Self {
        debug_assert_eq!(shape.iter().product::<usize>(), data.len());
        Tensor { shape, data }
    }
    pub fn full(shape: &[usize], v: T) -> Self {
        let n = shape.iter().product();
        let mut data = super::pool::with_capacity(n);
        data.resize(n, v);
        Tensor { shape: shape.to_vec(), data }
    }
    pub fn zeros(shape: &[usize]) -> Self {
        Self::full(shape, T::ZERO)
    }
    pub fn ones(shape: &[usize]) -> Self {
        Self::full(shape, T::ONE)
    }
    /// A one-element tensor of shape `[1]`.
    pub fn scalar(v: T) -> Self {
        Tensor { shape: vec![1], data: vec![v] }
    }
    /// Element `i` (row-major flat index) is `f(i)`.
    pub fn from_fn(shape: &[usize], f: impl FnMut(usize) -> T) -> Self {
        let n = shape.iter().product();
        let mut data = super::pool::with_capacity(n);
        data.extend((0..n).map(f));
        Tensor { shape: shape.to_vec(), data }
    }
    /// A `[rows.len(), cols]` matrix from equally long rows.
    pub fn from_rows(rows: &[Vec<T>]) -> Result<Self> {
        let c = rows.first().map_or(0, |r| r.len());
        let mut data = Vec::with_capacity(rows.len() * c);
        for (i, r) in rows.iter().enumerate() {
            if r.len() != c {
                return Err(Error::invalid("Tensor::from_rows", format!("row {i} has {} values, row 0 has {c}", r.len())));
            }
            data.extend_from_slice(r);
        }
        Ok(Tensor { shape: vec![rows.len(), c], data })
    }
    /// A copy whose storage comes from this thread's buffer pool (what the tape records).
    pub(crate) fn pooled_copy(&self) -> Self {
        let mut data = super::pool::with_capacity(self.data.len());
        data.extend_from_slice(&self.data);
        Tensor { shape: self.shape.clone(), data }
    }
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }
    pub fn data(&self) -> &[T] {
        &self.data
    }
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }
    pub fn into_data(self) -> Vec<T> {
        self.data
    }
    pub fn len(&self) -> usize {
        self.data.len()
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    pub fn ndim(&self) -> usize {
        self.shape.len()
    }
    /// Size of the last axis (1 for a scalar).
    pub fn cols(&self) -> usize {
        self.shape.last().copied().unwrap_or(1)
    }
    /// Product of all axes but the last: the number of rows when viewed as a matrix.
    pub fn rows(&self) -> usize {
        if self.shape.is_empty() { 1 } else { self.shape[..self.shape.len() - 1].iter().product() }
    }
    /// Row `r` of the `[rows, cols]` view.
    pub fn row(&self, r: usize) -> &[T] {
        let c = self.cols();
        &self.data[r * c..(r + 1) * c]
    }
    pub fn row_mut(&mut self, r: usize) -> &mut [T] {
        let c = self.cols();
        &mut self.data[r * c..(r + 1) * c]
    }
    /// The single value of a one-element tensor.
    pub fn item(&self) -> Result<T> {
        if self.data.len() != 1 {
            return Err(Error::shape("Tensor::item", &self.shape, &[1]));
        }
        Ok(self.data[0])
    }
    /// The same data under a new shape with the same number of elements.
    pub fn reshape(mut self, shape: &[usize]) -> Result<Self> {
        if shape.iter().product::<usize>() != self.data.len() {
            return Err(Error::shape("reshape", &self.shape, shape));
        }
        self.shape = shape.to_vec();
        Ok(self)
    }
    /// Element-wise conversion to another precision.
    pub fn cast<U: Real>(&self) -> Tensor<U> {
        Tensor { shape: self.shape.clone(), data: self.data.iter().map(|v| U::from_f64(v.to_f64())).collect() }
    }
    /// `f` of every element ([`super::real::map1`]: a pooled buffer, vectorized).
    pub fn map(&self, f: impl Fn(T) -> T) -> Self {
        Tensor { shape: self.shape.clone(), data: super::real::map1(&self.data, f) }
    }
    /// Element-wise combination of two tensors of identical shape ([`super::real::map2`]).
    pub fn zip(&self, o: &Self, op: &'static str, f: impl Fn(T, T) -> T) -> Result<Self> {
        if self.shape != o.shape {
            return Err(Error::shape(op, &self.shape, &o.shape));
        }
        Ok(Tensor { shape: self.shape.clone(), data: super::real::map2(&self.data, &o.data, f) })
    }
    pub fn sum(&self) -> T {
        self.data.iter().copied().sum()
    }
    pub fn all_finite(&self) -> bool {
        self.data.iter().all(|v| v.is_finite())
    }
    /// Largest |a − b| over elements; errors on a shape mismatch.
    pub fn max_abs_diff(&self, o: &Self) -> Result<f64> {
        if self.shape != o.shape {
            return Err(Error::shape("max_abs_diff", &self.shape, &o.shape));
        }
        Ok(self.data.iter().zip(&o.data).map(|(a, b)| (a.to_f64() - b.to_f64()).abs()).fold(0.0, f64::max))
    }
    /// `[m, k] · [k, n] → [m, n]` (2-D operands; leading axes of `self` are folded into rows).
    pub fn matmul(&self, o: &Self) -> Result<Self> {
        matmul_t(self, false, o, false)
    }
    /// The transpose of a 2-D tensor.
    pub fn t(&self) -> Result<Self> {
        if self.ndim() != 2 {
            return Err(Error::invalid("transpose", format!("needs a 2-D tensor, got shape {:?}", self.shape)));
        }
        let (r, c) = (self.shape[0], self.shape[1]);
        let mut out = crate::nets::pool::zeros(r * c);
        for i in 0..r {
            for j in 0..c {
                out[j * r + i] = self.data[i * c + j];
            }
        }
        Ok(Tensor { shape: vec![c, r], data: out })
    }
}

/// `op(a)·op(b)` where `op` transposes when the flag is set. `a` is viewed as `[rows, cols]`
/// (leading axes folded), `b` must be 2-D.
pub fn matmul_t<T: Real>(a: &Tensor<T>, ta: bool, b: &Tensor<T>, tb: bool) -> Result<Tensor<T>> {
    if b.ndim() != 2 || (ta && a.ndim() != 2) {
        return Err(Error::shape("matmul (operands must be 2-D)", &a.shape, &b.shape));
    }
    let (m, k) = if ta { (a.cols(), a.rows()) } else { (a.rows(), a.cols()) };
    let (k2, n) = if tb { (b.shape[1], b.shape[0]) } else { (b.shape[0], b.shape[1]) };
    if k != k2 {
        return Err(Error::shape("matmul", &a.shape, &b.shape));
    }
    let mut out = crate::nets::pool::zeros(m * n);
    gemm_into(m, k, n, T::ONE, &a.data, ta, &b.data, tb, T::ZERO, &mut out);
    let mut shape = if ta || a.ndim() <= 2 { vec![m] } else { a.shape[..a.ndim() - 1].to_vec() };
    shape.push(n);
    Ok(Tensor { shape, data: out })
}

/// `c ← α·op(a)·op(b) + β·c` on row-major slices: `op(a)` is `[m, k]`, `op(b)` is `[k, n]`,
/// `c` is `[m, n]`. `a` is stored `[m, k]` (or `[k, m]` when `ta`), `b` `[k, n]` (or `[n, k]`).
/// A single-row product without transposed `a` takes a dedicated matrix–vector path.
#[allow(clippy::too_many_arguments)]
pub fn gemm_into<T: Real>(m: usize, k: usize, n: usize, alpha: T, a: &[T], ta: bool, b: &[T], tb: bool, beta: T, c: &mut [T]) {
    assert!(a.len() >= m * k && b.len() >= k * n && c.len() >= m * n, "gemm_into: operand sizes");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        for v in c[..m * n].iter_mut() {
            *v = if beta == T::ZERO { T::ZERO } else { *v * beta };
        }
        return;
    }
    if m == 1 && !ta {
        gemv(k, n, alpha, a, b, tb, beta, c);
        return;
    }
    let (rsa, csa) = if ta { (1, m as isize) } else { (k as isize, 1) };
    let (rsb, csb) = if tb { (1, k as isize) } else { (n as isize, 1) };
    // SAFETY: sizes were checked above; strides describe the row-major layouts stated.
    unsafe { T::gemm(m, k, n, alpha, a.as_ptr(), rsa, csa, b.as_ptr(), rsb, csb, beta, c.as_mut_ptr(), n as isize, 1) }
}

/// `y[1×n] ← α·x[1×k]·op(B) + β·y`. With `tb` (B stored `[n, k]`, as a Linear weight is) each
/// output is a contiguous dot product; otherwise rows of B are accumulated (axpy).
#[allow(clippy::too_many_arguments)]
fn gemv<T: Real>(k: usize, n: usize, alpha: T, x: &[T], b: &[T], tb: bool, beta: T, y: &mut [T]) {
    if tb {
        if alpha == T::ONE && beta == T::ZERO {
            T::gemv_rows(x, b, n, k, y);
            return;
        }
        let mut tmp = crate::nets::pool::zeros(n);
        T::gemv_rows(x, b, n, k, &mut tmp);
        for j in 0..n {
            y[j] = alpha * tmp[j] + if beta == T::ZERO { T::ZERO } else { beta * y[j] };
        }
        return;
    }
    super::real::simd(
        #[inline(always)]
        || {
            for v in y[..n].iter_mut() {
                *v = if beta == T::ZERO { T::ZERO } else { *v * beta };
            }
            for i in 0..k {
                let s = alpha * x[i];
                let row = &b[i * n..(i + 1) * n];
                for (yv, &bv) in y[..n].iter_mut().zip(row) {
                    *yv += s * bv;
                }
            }
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    #[test]
    fn matmul_matches_naive_in_all_transpose_modes() {
        let a = Tensor::<f64>::from_fn(&[3, 4], |i| (i as f64 * 0.37).sin());
        let b = Tensor::<f64>::from_fn(&[4, 5], |i| (i as f64 * 0.11).cos());
        let naive = |a: &Tensor<f64>, b: &Tensor<f64>| {
            let (m, k, n) = (a.shape()[0], a.shape()[1], b.shape()[1]);
            Tensor::from_fn(&[m, n], |idx| (0..k).map(|p| a.data()[idx / n * k + p] * b.data()[p * n + idx % n]).sum())
        };
        let c = a.matmul(&b).unwrap();
        assert!(c.max_abs_diff(&naive(&a, &b)).unwrap() < 1e-12);
        let c2 = matmul_t(&a.t().unwrap(), true, &b.t().unwrap(), true).unwrap();
        assert!(c2.max_abs_diff(&c).unwrap() < 1e-12);
        // batch-1 paths (gemv) in both layouts
        let x = Tensor::<f64>::from_fn(&[1, 4], |i| i as f64 - 1.5);
        let y = x.matmul(&b).unwrap();
        let y2 = matmul_t(&x, false, &b.t().unwrap(), true).unwrap();
        assert!(y.max_abs_diff(&naive(&x, &b)).unwrap() < 1e-12);
        assert!(y2.max_abs_diff(&y).unwrap() < 1e-12);
    }
    #[test]
    fn shape_mismatch_names_both_shapes() {
        let a = Tensor::<f32>::zeros(&[2, 3]);
        let b = Tensor::<f32>::zeros(&[4, 5]);
        let msg = a.matmul(&b).unwrap_err().to_string();
        assert!(msg.contains("[2, 3]") && msg.contains("[4, 5]"), "{msg}");
        assert!(Tensor::<f32>::new(&[2, 2], vec![1.0; 3]).is_err());
    }
}
