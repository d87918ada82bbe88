//! Running mean/variance normalization of observations (rsl_rl `EmpiricalNormalization`).
//!
//! `y = clip((x − mean) / (std + eps), −clip, clip)` per observation column, where `mean` and
//! `std = √var` (population variance) are running statistics over every sample merged so far.
//! Before the first update the statistics are mean 0, var 1, as in rsl_rl.
//!
//! Statistics are kept in `f64`; batches are merged with the parallel formula of Chan, Golub
//! and LeVeque, so the result equals the moments of all samples concatenated, whatever the
//! batch sizes. The state (mean, var, **count**) goes into a [`Checkpoint`] so that a resumed
//! run weighs new batches exactly as the original run would have (rsl_rl issue #17 lost the
//! count).

use super::checkpoint::{AnyTensor, Checkpoint};
use super::tensor::Tensor;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};

/// Hyper-parameters of a [`Normalizer`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NormalizerConfig {
    /// Added to the standard deviation (not to the variance) before dividing, so a column that
    /// never varies is divided by `eps` rather than by zero. rsl_rl default: `1e-2`.
    pub eps: f64,
    /// Outputs are clamped to `[−clip, clip]`; `None` disables clamping. Default `Some(10.0)`,
    /// the bound AMP's running normalizer uses; rsl_rl's `EmpiricalNormalization` does not clip
    /// (legged_gym clips raw observations at ±100 instead), so `None` reproduces it exactly.
    pub clip: Option<f64>,
    /// Stop updating once this many samples have been merged (checked before each batch; the
    /// batch that crosses the limit is merged whole, as in rsl_rl). `None`: never stop.
    pub until: Option<u64>,
}

impl Default for NormalizerConfig {
    fn default() -> Self {
        NormalizerConfig { eps: 1e-2, clip: Some(10.0), until: None }
    }
}

/// A running observation normalizer over rows of `dim` values.
#[derive(Clone, Debug)]
pub struct Normalizer {
    config: NormalizerConfig,
    mean: Vec<f64>,
    var: Vec<f64>,
    count: u64,
    /// `std + eps` per column, recomputed after every change of `var`.
    denom: Vec<f64>,
    /// The sums of an update, reused across updates.
    scratch: Vec<f64>,
}

impl Normalizer {
    /// A normalizer for rows of `dim` values; errors on `dim == 0` or a non-positive `eps` /
    /// `clip`.
    pub fn new(dim: usize, config: NormalizerConfig) -> Result<Self> {
        if dim == 0 {
            return Err(Error::Config { field: "normalizer.dim".into(), msg: "must be at least 1".into() });
        }
        if !(config.eps.is_finite() && config.eps > 0.0) {
            return Err(Error::Config { field: "normalizer.eps".into(), msg: format!("must be positive and finite, got {}", config.eps) });
        }
        if let Some(c) = config.clip.filter(|c| c.is_nan() || *c <= 0.0) {
            return Err(Error::Config { field: "normalizer.clip".into(), msg: format!("must be positive, got {c}") });
        }
        let mut n = Normalizer { config, mean: vec![0.0; dim], var: vec![1.0; dim], count: 0, denom: vec![0.0; dim], scratch: Vec::new() };
        n.refresh();
        Ok(n)
    }
    fn refresh(&mut self) {
        let eps = self.config.eps;
        for (d, v) in self.denom.iter_mut().zip(&self.var) {
            *d = v.sqrt() + eps;
        }
    }
    pub fn dim(&self) -> usize {
        self.mean.len()
    }
    pub fn config(&self) -> &NormalizerConfig {
        &self.config
    }
    /// Number of samples (rows) merged so far.
    pub fn count(&self) -> u64 {
        self.count
    }
    /// Running mean per column.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }
    /// Running population variance per column.
    pub fn var(&self) -> &[f64] {
        &self.var
    }
    /// True once `until` samples have been merged: [`Normalizer::update`] does nothing more.
    pub fn is_frozen(&self) -> bool {
        self.config.until.is_some_and(|u| self.count >= u)
    }

    /// Merges a row-major batch `[rows, dim]` into the statistics. Errors (changing nothing)
    /// if `batch.len() != rows · dim` or a value is not finite. Does nothing when frozen or
    /// when `rows == 0`.
    pub fn update(&mut self, batch: &[f32], rows: usize) -> Result<()> {
        self.update_reduced(batch, rows, &mut |_| Ok(()))
    }

    /// [`Normalizer::update`] over the union of several processes' batches: `sum` replaces a
    /// slice of f64 partial sums by their total over the processes (an all-reduce; the
    /// identity in one process). It is called twice (count and column sums, then the squared
    /// deviations from the joint mean), by every process, also one with `rows == 0`; all
    /// processes then hold the same statistics.
    pub fn update_reduced(&mut self, batch: &[f32], rows: usize, sum: &mut dyn FnMut(&mut [f64]) -> Result<()>) -> Result<()> {
        let dim = self.dim();
        if batch.len() != rows * dim {
            return Err(Error::invalid(
                "Normalizer::update",
                format!("batch has {} values, expected rows × dim = {rows} × {dim} = {}", batch.len(), rows * dim),
            ));
        }
        if self.is_frozen() {
            return Ok(());
        }
        // [count, column sums] then [column squared deviations]
        let mut acc = std::mem::take(&mut self.scratch);
        acc.clear();
        acc.resize(1 + dim, 0.0);
        acc[0] = rows as f64;
        for row in batch.chunks_exact(dim) {
            for (s, &x) in acc[1..].iter_mut().zip(row) {
                *s += x as f64;
            }
        }
        sum(&mut acc)?;
        let nb = acc[0];
        if nb == 0.0 {
            self.scratch = acc;
            return Ok(());
        }
        let bmean: Vec<f64> = acc[1..].iter().map(|s| s / nb).collect();
        let bm2 = &mut acc[..dim];
        bm2.fill(0.0);
        for row in batch.chunks_exact(dim) {
            for ((s, &m), &x) in bm2.iter_mut().zip(bmean.iter()).zip(row) {
                let d = x as f64 - m;
                *s += d * d;
            }
        }
        sum(bm2)?;
        let bad = (0..dim).find(|&j| !(bmean[j].is_finite() && acc[j].is_finite()));
        if let Some(j) = bad {
            self.scratch = acc;
            return Err(Error::NonFinite { origin: format!("observation normalizer input (column {j})") });
        }
        // Chan et al.: n = na + nb, δ = mean_b − mean_a, mean = mean_a + δ·nb/n,
        // M2 = M2_a + M2_b + δ²·na·nb/n, var = M2 / n (with M2_a = var_a·na).
        let na = self.count as f64;
        let n = na + nb;
        for j in 0..dim {
            let delta = bmean[j] - self.mean[j];
            self.mean[j] += delta * (nb / n);
            self.var[j] = (self.var[j] * na + acc[j] + delta * delta * (na * nb / n)) / n;
        }
        self.count += nb as u64;
        self.scratch = acc;
        self.refresh();
        Ok(())
    }

    /// `out ← clip((x − mean)/(std + eps))` for a row-major `[rows, dim]` batch; no
    /// allocation. Errors if `x.len()` is not a multiple of `dim` or `out.len() != x.len()`.
    pub fn normalize_into(&self, x: &[f32], out: &mut [f32]) -> Result<()> {
        self.check_len("Normalizer::normalize_into", x.len())?;
        if out.len() != x.len() {
            return Err(Error::invalid("Normalizer::normalize_into", format!("output has {} values, input has {}", out.len(), x.len())));
        }
        let clip = self.config.clip.unwrap_or(f64::INFINITY);
        for (xr, or) in x.chunks_exact(self.dim()).zip(out.chunks_exact_mut(self.dim())) {
            for (((o, &v), &m), &d) in or.iter_mut().zip(xr).zip(&self.mean).zip(&self.denom) {
                *o = ((v as f64 - m) / d).clamp(-clip, clip) as f32;
            }
        }
        Ok(())
    }

    /// Like [`Normalizer::normalize_into`], overwriting `x`.
    pub fn normalize_inplace(&self, x: &mut [f32]) -> Result<()> {
        self.check_len("Normalizer::normalize_inplace", x.len())?;
        let clip = self.config.clip.unwrap_or(f64::INFINITY);
        for row in x.chunks_exact_mut(self.dim()) {
            for ((v, &m), &d) in row.iter_mut().zip(&self.mean).zip(&self.denom) {
                *v = ((*v as f64 - m) / d).clamp(-clip, clip) as f32;
            }
        }
        Ok(())
    }

    fn check_len(&self, op: &'static str, len: usize) -> Result<()> {
        if !len.is_multiple_of(self.dim()) {
            return Err(Error::invalid(op, format!("input has {len} values, not a multiple of the normalizer dimension {}", self.dim())));
        }
        Ok(())
    }

    /// Stores the statistics as `{prefix}.mean` (F64 `[dim]`), `{prefix}.var` (F64 `[dim]`)
    /// and `{prefix}.count` (I64 `[1]`). The config is not stored: it belongs to the run config.
    pub fn save_state(&self, ck: &mut Checkpoint, prefix: &str) {
        let dim = self.dim();
        ck.insert(format!("{prefix}.mean"), Tensor::from_parts(vec![dim], self.mean.clone()));
        ck.insert(format!("{prefix}.var"), Tensor::from_parts(vec![dim], self.var.clone()));
        ck.insert(format!("{prefix}.count"), AnyTensor::i64_vec(vec![i64::try_from(self.count).unwrap_or(i64::MAX)]));
    }

    /// Restores the statistics saved by [`Normalizer::save_state`]. Every problem (missing,
    /// unexpected, wrong dtype or size, negative count or variance) is reported in one
    /// [`Error::Mismatch`], and then nothing is changed.
    pub fn load_state(&mut self, ck: &Checkpoint, prefix: &str) -> Result<()> {
        let dim = self.dim();
        let mut bad = Vec::new();
        let column = |field: &str, bad: &mut Vec<String>| -> Option<Vec<f64>> {
            let name = format!("{prefix}.{field}");
            match ck.get(&name) {
                None => bad.push(format!("missing tensor `{name}`")),
                Some(t) => match t.as_real::<f64>() {
                    None => bad.push(format!("tensor `{name}`: dtype {}, expected F64", t.dtype())),
                    Some(t) if t.shape() != [dim] => bad.push(format!("tensor `{name}`: shape {:?}, normalizer has [{dim}]", t.shape())),
                    Some(t) => return Some(t.data().to_vec()),
                },
            }
            None
        };
        let mean = column("mean", &mut bad);
        let var = column("var", &mut bad);
        let count_name = format!("{prefix}.count");
        let count = match ck.get(&count_name) {
            None => {
                bad.push(format!("missing tensor `{count_name}`"));
                None
            }
            Some(t) => match t.as_i64() {
                Some(&[c]) if c >= 0 => Some(c as u64),
                _ => {
                    bad.push(format!("tensor `{count_name}`: expected one non-negative I64, got {} {:?}", t.dtype(), t.shape()));
                    None
                }
            },
        };
        if let Some(v) = &var
            && let Some(j) = v.iter().position(|v| !(v.is_finite() && *v >= 0.0))
        {
            bad.push(format!("tensor `{prefix}.var`: element {j} is {}, must be finite and non-negative", v[j]));
        }
        if let Some(m) = &mean
            && let Some(j) = m.iter().position(|m| !m.is_finite())
        {
            bad.push(format!("tensor `{prefix}.mean`: element {j} is not finite"));
        }
        let known = ["mean", "var", "count"].map(|f| format!("{prefix}.{f}"));
        for name in ck.names_under(prefix) {
            if !known.iter().any(|k| k == name) {
                bad.push(format!("unexpected tensor `{name}` under normalizer prefix `{prefix}`"));
            }
        }
        match (mean, var, count) {
            (Some(mean), Some(var), Some(count)) if bad.is_empty() => {
                self.mean = mean;
                self.var = var;
                self.count = count;
                self.refresh();
                Ok(())
            }
            _ => Err(ck.mismatch(bad)),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn data(rows: usize, dim: usize, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        (0..rows * dim).map(|i| (rng.random::<f32>() - 0.3) * (1.0 + (i % dim) as f32 * 3.0) + (i % dim) as f32).collect()
    }

    fn moments(x: &[f32], dim: usize) -> (Vec<f64>, Vec<f64>) {
        let n = (x.len() / dim) as f64;
        let mean: Vec<f64> = (0..dim).map(|j| x.iter().skip(j).step_by(dim).map(|&v| v as f64).sum::<f64>() / n).collect();
        let var = (0..dim).map(|j| x.iter().skip(j).step_by(dim).map(|&v| (v as f64 - mean[j]).powi(2)).sum::<f64>() / n).collect();
        (mean, var)
    }

    #[test]
    fn uneven_batches_give_the_moments_of_all_data() {
        let dim = 4;
        let mut norm = Normalizer::new(dim, NormalizerConfig::default()).unwrap();
        let mut all = Vec::new();
        for (k, rows) in [1usize, 7, 100, 3].into_iter().enumerate() {
            let b = data(rows, dim, k as u64);
            norm.update(&b, rows).unwrap();
            all.extend_from_slice(&b);
        }
        let (mean, var) = moments(&all, dim);
        assert_eq!(norm.count(), 111);
        for j in 0..dim {
            assert!((norm.mean()[j] - mean[j]).abs() < 1e-9, "mean {j}");
            assert!((norm.var()[j] - var[j]).abs() < 1e-9, "var {j}");
        }
    }

    #[test]
    fn normalize_matches_formula_and_clips() {
        let dim = 3;
        let cfg = NormalizerConfig { clip: Some(2.0), ..Default::default() };
        let mut norm = Normalizer::new(dim, cfg).unwrap();
        // Before any update: mean 0, std 1 → x / (1 + eps).
        let mut y = [0.0f32; 3];
        norm.normalize_into(&[1.0, -1.0, 0.5], &mut y).unwrap();
        assert!((y[0] - 1.0 / 1.01).abs() < 1e-6 && (y[2] - 0.5 / 1.01).abs() < 1e-6);

        let b = data(50, dim, 9);
        norm.update(&b, 50).unwrap();
        let x = [norm.mean()[0] as f32 + 0.3, 1000.0, -1000.0];
        norm.normalize_into(&x, &mut y).unwrap();
        let expect0 = (x[0] as f64 - norm.mean()[0]) / (norm.var()[0].sqrt() + 1e-2);
        assert!((y[0] as f64 - expect0).abs() < 1e-6, "{} vs {expect0}", y[0]);
        assert_eq!((y[1], y[2]), (2.0, -2.0));
        let mut z = x;
        norm.normalize_inplace(&mut z).unwrap();
        assert_eq!(z, y);
        // no clipping
        let mut free = Normalizer::new(dim, NormalizerConfig { clip: None, ..Default::default() }).unwrap();
        free.update(&b, 50).unwrap();
        free.normalize_into(&x, &mut y).unwrap();
        assert!(y[1] > 100.0);
    }

    #[test]
    fn until_stops_updates() {
        let mut norm = Normalizer::new(2, NormalizerConfig { until: Some(10), ..Default::default() }).unwrap();
        norm.update(&data(6, 2, 1), 6).unwrap();
        assert!(!norm.is_frozen());
        norm.update(&data(6, 2, 2), 6).unwrap(); // crosses the limit: merged whole
        assert_eq!(norm.count(), 12);
        assert!(norm.is_frozen());
        let before = (norm.mean().to_vec(), norm.var().to_vec());
        norm.update(&data(5, 2, 3), 5).unwrap();
        assert_eq!(norm.count(), 12);
        assert_eq!((norm.mean().to_vec(), norm.var().to_vec()), before);
    }

    #[test]
    fn dimension_mismatch_names_both_sizes() {
        let mut norm = Normalizer::new(3, NormalizerConfig::default()).unwrap();
        let msg = norm.update(&[0.0; 7], 2).unwrap_err().to_string();
        assert!(msg.contains('7') && msg.contains("2 × 3 = 6"), "{msg}");
        let msg = norm.normalize_into(&[0.0; 5], &mut [0.0; 5]).unwrap_err().to_string();
        assert!(msg.contains('5') && msg.contains('3'), "{msg}");
        let msg = norm.normalize_into(&[0.0; 6], &mut [0.0; 3]).unwrap_err().to_string();
        assert!(msg.contains('6') && msg.contains('3'), "{msg}");
        assert!(norm.update(&[f32::NAN, 0.0, 0.0], 1).is_err());
        assert_eq!(norm.count(), 0);
        assert!(Normalizer::new(0, NormalizerConfig::default()).is_err());
    }

    #[test]
    fn state_round_trips_through_a_checkpoint_file() {
        let dim = 5;
        let mut a = Normalizer::new(dim, NormalizerConfig::default()).unwrap();
        a.update(&data(13, dim, 4), 13).unwrap();
        let mut ck = Checkpoint::new();
        a.save_state(&mut ck, "obs_norm");
        let p = std::env::temp_dir().join(format!("legged_rl_norm_{}.safetensors", std::process::id()));
        ck.save(&p).unwrap();
        let ck = Checkpoint::load(&p).unwrap();
        let mut b = Normalizer::new(dim, NormalizerConfig::default()).unwrap();
        b.load_state(&ck, "obs_norm").unwrap();
        assert_eq!((b.count(), b.mean(), b.var()), (a.count(), a.mean(), a.var()));
        // resumed updates continue exactly
        let next = data(21, dim, 5);
        a.update(&next, 21).unwrap();
        b.update(&next, 21).unwrap();
        assert_eq!((b.count(), b.mean(), b.var()), (a.count(), a.mean(), a.var()));
        // a normalizer of another size refuses the state and stays as it was
        let mut c = Normalizer::new(4, NormalizerConfig::default()).unwrap();
        let msg = c.load_state(&ck, "obs_norm").unwrap_err().to_string();
        assert!(msg.contains("obs_norm.mean") && msg.contains("obs_norm.var") && msg.contains("[4]"), "{msg}");
        assert_eq!(c.count(), 0);
        assert!(c.load_state(&ck, "other").unwrap_err().to_string().contains("missing tensor `other.count`"));
    }
}
