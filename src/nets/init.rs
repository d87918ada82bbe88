//! Weight initializers. All draw from a caller-supplied RNG, so a seed fixes every weight.

use super::real::Real;
use super::tensor::Tensor;
use rand::Rng;

/// One standard-normal draw (Box–Muller; uses two uniforms).
pub fn normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

/// `U(−bound, bound)` of the given shape.
pub fn uniform<T: Real>(shape: &[usize], bound: f64, rng: &mut impl Rng) -> Tensor<T> {
    Tensor::from_fn(shape, |_| T::from_f64((rng.random::<f64>() * 2.0 - 1.0) * bound))
}

/// PyTorch's default for `nn.Linear` and `nn.Conv*d`: weight and bias both
/// `U(−1/√fan_in, 1/√fan_in)` (kaiming-uniform with a = √5 reduces to this bound).
pub fn torch_default<T: Real>(shape: &[usize], fan_in: usize, rng: &mut impl Rng) -> Tensor<T> {
    uniform(shape, 1.0 / (fan_in.max(1) as f64).sqrt(), rng)
}

/// Normal(0, std²) truncated to `[−2·std, 2·std]` by redrawing (TD-MPC2 and timm use this).
pub fn trunc_normal<T: Real>(shape: &[usize], std: f64, rng: &mut impl Rng) -> Tensor<T> {
    Tensor::from_fn(shape, |_| {
        loop {
            let z = normal(rng);
            if z.abs() <= 2.0 {
                break T::from_f64(z * std);
            }
        }
    })
}

/// A `[rows, cols]` matrix with orthonormal rows (if rows ≤ cols) or columns, times `gain`
/// (as `torch.nn.init.orthogonal_`): Gram–Schmidt on a Gaussian matrix, with signs fixed so
/// that the result is uniformly distributed. Higher-dimensional shapes are flattened to
/// `[shape[0], rest]`.
pub fn orthogonal<T: Real>(shape: &[usize], gain: f64, rng: &mut impl Rng) -> Tensor<T> {
    let rows = shape.first().copied().unwrap_or(1);
    let cols: usize = shape.iter().skip(1).product::<usize>().max(1);
    // Orthonormalize the longer side's vectors: work on k vectors of length d.
    let (k, d) = if rows <= cols { (rows, cols) } else { (cols, rows) };
    let mut q = vec![0.0f64; k * d];
    for i in 0..k {
        loop {
            let mut v: Vec<f64> = (0..d).map(|_| normal(rng)).collect();
            for _ in 0..2 {
                // two passes of modified Gram–Schmidt for numerical orthogonality
                for j in 0..i {
                    let qj = &q[j * d..(j + 1) * d];
                    let p: f64 = v.iter().zip(qj).map(|(a, b)| a * b).sum();
                    v.iter_mut().zip(qj).for_each(|(a, b)| *a -= p * b);
                }
            }
            let n = v.iter().map(|a| a * a).sum::<f64>().sqrt();
            if n > 1e-8 {
                q[i * d..(i + 1) * d].iter_mut().zip(&v).for_each(|(o, a)| *o = a / n);
                break;
            }
        }
    }
    let data = (0..rows * cols)
        .map(|idx| {
            let (r, c) = (idx / cols, idx % cols);
            let v = if rows <= cols { q[r * d + c] } else { q[c * d + r] };
            T::from_f64(gain * v)
        })
        .collect();
    Tensor::from_parts(shape.to_vec(), data)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    #[test]
    fn orthogonal_rows_and_columns_are_orthonormal() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for shape in [[4usize, 9], [9, 4], [6, 6]] {
            let w: Tensor<f64> = orthogonal(&shape, 2.0, &mut rng);
            let (r, c) = (shape[0], shape[1]);
            let g = if r <= c { w.matmul(&w.t().unwrap()).unwrap() } else { w.t().unwrap().matmul(&w).unwrap() };
            let k = r.min(c);
            for i in 0..k {
                for j in 0..k {
                    let want = if i == j { 4.0 } else { 0.0 };
                    assert!((g.data()[i * k + j] - want).abs() < 1e-9, "{shape:?} gram[{i},{j}] = {}", g.data()[i * k + j]);
                }
            }
        }
    }
    #[test]
    fn trunc_normal_and_uniform_respect_bounds_and_moments() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let t: Tensor<f64> = trunc_normal(&[20000], 0.5, &mut rng);
        assert!(t.data().iter().all(|v| v.abs() <= 1.0));
        let var = t.data().iter().map(|v| v * v).sum::<f64>() / t.len() as f64;
        // the variance of N(0,1) truncated at ±2 is 0.774
        assert!((var / 0.25 - 0.774).abs() < 0.03, "variance ratio {}", var / 0.25);
        let u: Tensor<f64> = torch_default(&[10000], 16, &mut rng);
        assert!(u.data().iter().all(|v| v.abs() <= 0.25));
        let mean = u.sum() / u.len() as f64;
        assert!(mean.abs() < 0.01);
    }
}
