//! Action distributions: diagonal Gaussian (state-independent learnable log-std, or
//! state-dependent log-std given as a Var), tanh-squashed Gaussian, Categorical.
//!
//! Tape functions return per-row values of shape `[B, 1]` (summed over action dimensions),
//! so that PPO can form ratios row by row. Plain-slice functions serve rollouts, which must
//! not record anything.

use super::module::{Module, Param, join};
use super::real::Real;
use super::tape::{Tape, Var};
use super::tensor::Tensor;
use crate::Result;
use rand::Rng;

const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// `log N(x; μ, σ)` summed over the last axis: `−Σ [(x − μ)²/(2σ²) + log σ + ½ log 2π]`.
/// `mean`, `x`: `[B, A]`; `log_std`: `[A]`, `[1, A]` or `[B, A]`. Output `[B, 1]`.
pub fn gaussian_log_prob<T: Real>(tape: &mut Tape<T>, mean: Var, log_std: Var, x: Var) -> Result<Var> {
    let d = tape.sub(x, mean)?;
    let neg2 = tape.mul_scalar(log_std, T::from_f64(-2.0));
    let inv_var = tape.exp(neg2);
    let d2 = tape.square(d);
    let q = tape.mul(d2, inv_var)?;
    let q = tape.mul_scalar(q, T::from_f64(0.5));
    let per = tape.add(q, log_std)?;
    let per = tape.add_scalar(per, T::from_f64(0.5 * LN_2PI));
    let s = tape.sum_axis(per, 1, true)?;
    Ok(tape.neg(s))
}

/// Entropy `Σ_dims (½ + ½ log 2π + log σ)`; `[A]` or `[1, A]` gives `[1, 1]`, `[B, A]` gives `[B, 1]`.
pub fn gaussian_entropy<T: Real>(tape: &mut Tape<T>, log_std: Var) -> Result<Var> {
    let a = *tape.shape(log_std).last().unwrap_or(&1);
    let rows = tape.value(log_std).rows();
    let ls = tape.reshape(log_std, &[rows, a])?;
    let e = tape.add_scalar(ls, T::from_f64(0.5 + 0.5 * LN_2PI));
    tape.sum_axis(e, 1, true)
}

/// `KL(p‖q)` of diagonal Gaussians, summed over dims:
/// `Σ [log σq − log σp + (σp² + (μp − μq)²)/(2σq²) − ½]`. Output `[B, 1]`.
pub fn gaussian_kl<T: Real>(tape: &mut Tape<T>, mean_p: Var, log_std_p: Var, mean_q: Var, log_std_q: Var) -> Result<Var> {
    let dl = tape.sub(log_std_q, log_std_p)?;
    let two_p = tape.mul_scalar(log_std_p, T::from_f64(2.0));
    let var_p = tape.exp(two_p);
    let dm = tape.sub(mean_p, mean_q)?;
    let dm2 = tape.square(dm);
    let num = tape.add(dm2, var_p)?;
    let neg2q = tape.mul_scalar(log_std_q, T::from_f64(-2.0));
    let inv_var_q = tape.exp(neg2q);
    let r = tape.mul(num, inv_var_q)?;
    let r = tape.mul_scalar(r, T::from_f64(0.5));
    let per = tape.add(dl, r)?;
    let per = tape.add_scalar(per, T::from_f64(-0.5));
    tape.sum_axis(per, 1, true)
}

/// Reparameterised sample `μ + σ·ε` for a given standard-normal `noise` of `mean`'s shape.
pub fn gaussian_rsample<T: Real>(tape: &mut Tape<T>, mean: Var, log_std: Var, noise: Tensor<T>) -> Result<Var> {
    let eps = tape.constant(noise);
    let std = tape.exp(log_std);
    let s = tape.mul(eps, std)?;
    tape.add(mean, s)
}

/// Log-probability of `a = tanh(u)` when `u ~ N(μ, σ)`: the Gaussian log-prob of `u` minus
/// the log-determinant `Σ log(1 − tanh²u)`, computed stably as `2(log 2 − u − softplus(−2u))`.
/// `u` is the pre-squash sample, `[B, A]`. Output `[B, 1]`.
pub fn tanh_gaussian_log_prob<T: Real>(tape: &mut Tape<T>, mean: Var, log_std: Var, u: Var) -> Result<Var> {
    let lp = gaussian_log_prob(tape, mean, log_std, u)?;
    let m2u = tape.mul_scalar(u, T::from_f64(-2.0));
    let sp = tape.softplus(m2u);
    let t = tape.add(u, sp)?;
    let t = tape.neg(t);
    let t = tape.add_scalar(t, T::from_f64(std::f64::consts::LN_2));
    let t = tape.mul_scalar(t, T::from_f64(2.0));
    let ld = tape.sum_axis(t, 1, true)?;
    tape.sub(lp, ld)
}

/// `log softmax(logits)[r, a_r]`, output `[B, 1]`.
pub fn categorical_log_prob<T: Real>(tape: &mut Tape<T>, logits: Var, actions: &[usize]) -> Result<Var> {
    let lp = tape.log_softmax(logits);
    tape.gather_cols(lp, actions)
}

/// `−Σ p log p` per row, output `[B, 1]`.
pub fn categorical_entropy<T: Real>(tape: &mut Tape<T>, logits: Var) -> Result<Var> {
    let lp = tape.log_softmax(logits);
    let p = tape.exp(lp);
    let plp = tape.mul(p, lp)?;
    let s = tape.sum_axis(plp, 1, true)?;
    Ok(tape.neg(s))
}

/// Draws an index from `softmax(logits)` of one row.
pub fn categorical_sample<T: Real>(logits: &[T], rng: &mut impl Rng) -> usize {
    let m = logits.iter().copied().fold(logits[0], T::max);
    let w: Vec<f64> = logits.iter().map(|&l| (l - m).to_f64().exp()).collect();
    let total: f64 = w.iter().sum();
    let mut u = rng.random::<f64>() * total;
    for (i, wi) in w.iter().enumerate() {
        if u < *wi {
            return i;
        }
        u -= wi;
    }
    logits.len() - 1
}

/// Mean over rows of `KL(old‖new)` summed over the `a_dim` dimensions (PPO's adaptive
/// learning rate), from plain `[rows, a_dim]` means and per-row-or-shared stds
/// (`std_*` of length `a_dim` or `rows·a_dim`).
pub fn gaussian_kl_values<T: Real>(mu_old: &[T], std_old: &[T], mu_new: &[T], std_new: &[T], a_dim: usize) -> f64 {
    let rows = mu_old.len() / a_dim.max(1);
    let at = |s: &[T], i: usize| s[if s.len() == a_dim { i % a_dim } else { i }].to_f64();
    let mut total = 0.0;
    for i in 0..rows * a_dim {
        let (so, sn) = (at(std_old, i), at(std_new, i));
        let dm = mu_old[i].to_f64() - mu_new[i].to_f64();
        total += (sn / so).ln() + (so * so + dm * dm) / (2.0 * sn * sn) - 0.5;
    }
    total / rows.max(1) as f64
}

/// A diagonal Gaussian with state-independent learnable log-std (parameter `log_std`, `[A]`).
/// The std used everywhere is `exp(max(log_std, ln min_std))`, so it can never reach zero,
/// go negative or turn NaN through the parameterisation.
#[derive(Clone, Debug)]
pub struct Gaussian<T> {
    pub log_std: Param<T>,
    pub min_std: T,
}

impl<T: Real> Gaussian<T> {
    pub fn new(dim: usize, init_std: f64, min_std: f64) -> Self {
        Gaussian { log_std: Param::new(Tensor::full(&[dim], T::from_f64(init_std.ln()))), min_std: T::from_f64(min_std) }
    }
    pub fn dim(&self) -> usize {
        self.log_std.value.len()
    }
    /// The clamped log-std on the tape, `[A]`.
    pub fn log_std(&self, tape: &mut Tape<T>) -> Var {
        let p = tape.param(&self.log_std);
        tape.clamp(p, self.min_std.ln(), T::from_f64(1e6))
    }
    /// Current standard deviations, `[A]`.
    pub fn std(&self) -> Vec<T> {
        self.log_std.value.data().iter().map(|&l| l.max(self.min_std.ln()).exp()).collect()
    }
    /// `out = mean + σ·ε` row by row (`mean`, `out`: `[rows, A]`).
    pub fn sample_into(&self, mean: &[T], rng: &mut impl Rng, out: &mut [T]) {
        let std = self.std();
        let a = std.len();
        for (i, (o, &m)) in out.iter_mut().zip(mean).enumerate() {
            *o = m + std[i % a] * T::from_f64(super::init::normal(rng));
        }
    }
    /// `log π(x)` of one row, summed over dims.
    pub fn log_prob_values(&self, mean: &[T], x: &[T]) -> T {
        let mut lp = 0.0;
        for ((&m, &v), &s) in mean.iter().zip(x).zip(&self.std()) {
            let (s, d) = (s.to_f64(), v.to_f64() - m.to_f64());
            lp -= d * d / (2.0 * s * s) + s.ln() + 0.5 * LN_2PI;
        }
        T::from_f64(lp)
    }
}

impl<T: Real> Module<T> for Gaussian<T> {
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<T>)) {
        f(&join(prefix, "log_std"), &self.log_std);
    }
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<T>)) {
        f(&join(prefix, "log_std"), &mut self.log_std);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nets::gradcheck::{check, sample};
    use rand::SeedableRng;

    fn ok(r: std::result::Result<(), String>) {
        if let Err(e) = r {
            panic!("{e}");
        }
    }

    #[test]
    fn gaussian_matches_closed_forms() {
        // one row, two dims: μ = (0.5, −1), σ = (0.3, 2), x = (0.2, 1)
        let mut t = Tape::<f64>::new();
        let mu = t.constant(Tensor::new(&[1, 2], vec![0.5, -1.0]).unwrap());
        let ls = t.constant(Tensor::new(&[2], vec![0.3f64.ln(), 2f64.ln()]).unwrap());
        let x = t.constant(Tensor::new(&[1, 2], vec![0.2, 1.0]).unwrap());
        let lp = gaussian_log_prob(&mut t, mu, ls, x).unwrap();
        let want = -(0.09 / (2.0 * 0.09) + 0.3f64.ln() + 4.0 / 8.0 + 2f64.ln() + LN_2PI);
        assert!((t.value(lp).data()[0] - want).abs() < 1e-12);
        let h = gaussian_entropy(&mut t, ls).unwrap();
        let want_h = 1.0 + LN_2PI + 0.3f64.ln() + 2f64.ln();
        assert!((t.value(h).data()[0] - want_h).abs() < 1e-12);
        // KL(p‖q) with p = N(0.5, 0.3), q = N(0.1, 0.6) in dim 1 and p = q in dim 2
        let muq = t.constant(Tensor::new(&[1, 2], vec![0.1, -1.0]).unwrap());
        let lsq = t.constant(Tensor::new(&[2], vec![0.6f64.ln(), 2f64.ln()]).unwrap());
        let kl = gaussian_kl(&mut t, mu, ls, muq, lsq).unwrap();
        let want_kl = (0.6f64 / 0.3).ln() + (0.09 + 0.16) / (2.0 * 0.36) - 0.5;
        assert!((t.value(kl).data()[0] - want_kl).abs() < 1e-12);
        let kv = gaussian_kl_values(&[0.5, -1.0], &[0.3, 2.0], &[0.1, -1.0], &[0.6, 2.0], 2);
        assert!((kv - want_kl).abs() < 1e-12);
        // the plain-slice log-prob agrees with the tape
        let g = Gaussian::<f64> { log_std: Param::new(Tensor::new(&[2], vec![0.3f64.ln(), 2f64.ln()]).unwrap()), min_std: 1e-6 };
        assert!((g.log_prob_values(&[0.5, -1.0], &[0.2, 1.0]) - want).abs() < 1e-12);
    }

    #[test]
    fn entropy_is_minus_mean_log_prob_by_sampling() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let g = Gaussian::<f64>::new(3, 0.7, 1e-6);
        let mean = [0.3, -0.2, 1.0];
        let n = 100_000;
        let mut out = [0.0; 3];
        let mut acc = 0.0;
        for _ in 0..n {
            g.sample_into(&mean, &mut rng, &mut out);
            acc -= g.log_prob_values(&mean, &out);
        }
        let mut t = Tape::<f64>::new();
        let ls = g.log_std(&mut t);
        let h = gaussian_entropy(&mut t, ls).unwrap();
        let mc = acc / n as f64;
        assert!((mc - t.value(h).data()[0]).abs() < 0.02, "MC {mc} vs closed form {}", t.value(h).data()[0]);
        // categorical: the same identity
        let logits = [0.2f64, -1.0, 1.5, 0.0];
        let mut t = Tape::<f64>::new();
        let l = t.constant(Tensor::new(&[1, 4], logits.to_vec()).unwrap());
        let h = categorical_entropy(&mut t, l).unwrap();
        let lp = t.log_softmax(l);
        let lpv = t.value(lp).data().to_vec();
        let mc: f64 = (0..n).map(|_| -lpv[categorical_sample(&logits, &mut rng)]).sum::<f64>() / n as f64;
        assert!((mc - t.value(h).data()[0]).abs() < 0.02);
    }

    #[test]
    fn std_never_goes_below_its_minimum() {
        let mut g = Gaussian::<f32>::new(2, 1.0, 1e-3);
        g.log_std.value.data_mut()[0] = -1e4;
        g.log_std.value.data_mut()[1] = f32::NEG_INFINITY;
        assert!(g.std().iter().all(|&s| (s - 1e-3).abs() < 1e-9));
        let mut t = Tape::<f32>::new();
        let ls = g.log_std(&mut t);
        assert!(t.value(ls).all_finite());
    }

    #[test]
    fn distributions_gradcheck() {
        ok(check(&[sample(&[3, 2], 1), sample(&[2], 2), sample(&[3, 2], 3)], |t, v| gaussian_log_prob(t, v[0], v[1], v[2])));
        ok(check(&[sample(&[3, 2], 4), sample(&[3, 2], 5), sample(&[3, 2], 6)], |t, v| gaussian_log_prob(t, v[0], v[1], v[2])));
        ok(check(&[sample(&[2], 7)], |t, v| gaussian_entropy(t, v[0])));
        ok(check(&[sample(&[3, 2], 8), sample(&[2], 9), sample(&[3, 2], 10), sample(&[2], 11)], |t, v| {
            gaussian_kl(t, v[0], v[1], v[2], v[3])
        }));
        ok(check(&[sample(&[3, 2], 12), sample(&[3, 2], 13), sample(&[3, 2], 14)], |t, v| tanh_gaussian_log_prob(t, v[0], v[1], v[2])));
        ok(check(&[sample(&[3, 4], 15)], |t, v| categorical_log_prob(t, v[0], &[0, 3, 2])));
        ok(check(&[sample(&[3, 4], 16)], |t, v| categorical_entropy(t, v[0])));
        let noise = sample(&[3, 2], 17);
        ok(check(&[sample(&[3, 2], 18), sample(&[2], 19)], |t, v| gaussian_rsample(t, v[0], v[1], noise.clone())));
    }

    #[test]
    fn tanh_squash_log_det_matches_change_of_variables() {
        // density of a = tanh(u): p_a(a) = p_u(u) / (1 − a²)
        let mut t = Tape::<f64>::new();
        let mu = t.constant(Tensor::new(&[1, 1], vec![0.2]).unwrap());
        let ls = t.constant(Tensor::new(&[1], vec![0.5f64.ln()]).unwrap());
        let u = t.constant(Tensor::new(&[1, 1], vec![1.3]).unwrap());
        let lp = tanh_gaussian_log_prob(&mut t, mu, ls, u).unwrap();
        let lpu = gaussian_log_prob(&mut t, mu, ls, u).unwrap();
        let a = 1.3f64.tanh();
        let want = t.value(lpu).data()[0] - (1.0 - a * a).ln();
        assert!((t.value(lp).data()[0] - want).abs() < 1e-10);
    }
}
