//! Sensitivity-based feature importance of a trained policy (minimal-humanoid-walking.md
//! §3.6): how much the policy's action moves when one observation value moves by a typical
//! amount, measured by fixed central differences (no random perturbations), at the mean
//! observation, over a seeded set of representative recorded states, and per gait phase.
//!
//! # The measure
//! For recorded observations with per-feature standard deviation `σ_i` (population std over
//! all rows), let `s_i = max(σ_i, min_std)` and `h_i = delta · s_i`. At a base point `x` the
//! sensitivity of feature `i` is
//!
//! ```text
//! S_i(x) = (1/m) Σ_j |a_j(x + h_i e_i) − a_j(x − h_i e_i)| / (2 h_i)
//! ```
//!
//! over the `m` action values `a_j` (action units per feature unit), and its importance is
//! `I_i(x) = S_i(x) · s_i` — the mean action change per typical variation of the feature, in
//! action units, so that features with different units can be ranked together. For a linear
//! policy `a = W x`, `I_i = (1/m) Σ_j |W_ji| · s_i` at every point.
//!
//! [`analyze`] reports `I_i` at the mean observation, its mean, min and max over `points`
//! rows drawn without replacement (seeded) from all samples, and its mean over up to `points`
//! rows of each gait phase; features are ranked by the mean over the representative rows.

use crate::envs::derive_seed;
use crate::envs::legged::Samples;
use crate::viz::{FeatureScores, ImportanceTable};
use crate::{Error, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Settings of [`analyze`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ImportanceConfig {
    /// Central-difference half step as a fraction of each feature's (floored) std:
    /// `h_i = delta · max(σ_i, min_std)`. Must be finite and positive.
    pub delta: f32,
    /// Floor of a feature's std (observation units), so that a constant feature still gets a
    /// finite step. Must be finite and positive.
    pub min_std: f32,
    /// Representative states drawn from the samples (all rows when there are fewer), and the
    /// largest number drawn per gait phase. At least 1.
    pub points: usize,
    /// Seed of the draws.
    pub seed: u64,
}

impl Default for ImportanceConfig {
    fn default() -> Self {
        ImportanceConfig { delta: 0.1, min_std: 1e-3, points: 64, seed: 0 }
    }
}

impl ImportanceConfig {
    fn validate(&self) -> Result<()> {
        if !(self.delta.is_finite() && self.delta > 0.0) {
            return Err(Error::Config { field: "importance.delta".into(), msg: format!("must be finite and > 0, got {}", self.delta) });
        }
        if !(self.min_std.is_finite() && self.min_std > 0.0) {
            return Err(Error::Config { field: "importance.min_std".into(), msg: format!("must be finite and > 0, got {}", self.min_std) });
        }
        if self.points == 0 {
            return Err(Error::Config { field: "importance.points".into(), msg: "must be at least 1".into() });
        }
        Ok(())
    }
}

/// The importance of one observation value. All importances are in action units (see the
/// module docs).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FeatureImportance {
    pub name: String,
    /// Position in the observation vector.
    pub index: usize,
    /// Population std of the feature over all samples (observation units, before the floor).
    pub std: f64,
    /// Importance at the mean observation.
    pub at_mean: f64,
    /// Mean, min and max of the importance over the representative states.
    pub mean: f64,
    pub min: f64,
    pub max: f64,
    /// Mean importance over the states drawn from each phase (report's `phases` order);
    /// `None` for a phase without samples.
    pub per_phase: Vec<Option<f64>>,
    /// The name of the feature's left–right mirror image (itself for a value the mirror maps
    /// onto itself), set by [`ImportanceReport::set_mirror`]; `None` when the env's mirror was
    /// not given. Read by [`top_k_mirrored`].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mirror: Option<String>,
}

/// One gait phase of the samples.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PhaseInfo {
    pub name: String,
    /// Recorded rows in this phase.
    pub count: usize,
    /// Rows of the phase the per-phase means were computed on (`min(count, points)`).
    pub points: usize,
}

/// The result of [`analyze`]; serializes to the `importance.json` layout.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ImportanceReport {
    pub config: ImportanceConfig,
    /// Action values per policy output.
    pub act_dim: usize,
    /// Recorded rows the statistics came from.
    pub samples: usize,
    /// Representative states drawn (`min(samples, config.points)`).
    pub points: usize,
    /// One entry per observation value, in observation order.
    pub features: Vec<FeatureImportance>,
    /// Feature names by decreasing mean importance over the representative states (ties by
    /// observation index).
    pub ranking: Vec<String>,
    /// The phases, in the samples' order.
    pub phases: Vec<PhaseInfo>,
}

impl ImportanceReport {
    /// The feature called `name`.
    pub fn feature(&self, name: &str) -> Option<&FeatureImportance> {
        self.features.iter().find(|f| f.name == name)
    }

    /// Records each feature's mirror image from the env's observation mirror (`mirror.src[i]`
    /// is the value that feature `i` becomes under the left–right mirror; signs are
    /// irrelevant here). Errors when `mirror` is not over the report's features.
    pub fn set_mirror(&mut self, mirror: &crate::envs::SignedPerm) -> Result<()> {
        mirror.check(self.features.len(), "observation mirror")?;
        let names: Vec<String> = self.features.iter().map(|f| f.name.clone()).collect();
        for f in &mut self.features {
            f.mirror = Some(names[mirror.src[f.index]].clone());
        }
        Ok(())
    }

    /// The report as the plain table that [`crate::viz`] draws: features in ranking order,
    /// phases by decreasing row count (ties in the report's order), labelled with their counts.
    pub fn table(&self, title: &str) -> ImportanceTable {
        let mut order: Vec<usize> = (0..self.phases.len()).collect();
        order.sort_by_key(|&k| std::cmp::Reverse(self.phases[k].count));
        let features = self
            .ranking
            .iter()
            .filter_map(|n| self.feature(n))
            .map(|f| FeatureScores {
                name: f.name.clone(),
                mean: f.mean,
                min: f.min,
                max: f.max,
                per_phase: order.iter().map(|&k| f.per_phase.get(k).copied().flatten()).collect(),
            })
            .collect();
        ImportanceTable {
            title: title.into(),
            features,
            phases: order.iter().map(|&k| (self.phases[k].name.clone(), self.phases[k].count)).collect(),
            note: format!(
                "mean |da| per std of the feature, {} states, delta {} std, {} actions",
                self.points, self.config.delta, self.act_dim
            ),
        }
    }
}

/// The `k` best features of `report` (by its ranking) in observation order, so that a reduced
/// observation built from them keeps the env's ordering. `k` past the feature count gives all.
pub fn top_k(report: &ImportanceReport, k: usize) -> Vec<String> {
    let mut best: Vec<&FeatureImportance> = report.ranking.iter().take(k).filter_map(|n| report.feature(n)).collect();
    best.sort_by_key(|f| f.index);
    best.into_iter().map(|f| f.name.clone()).collect()
}

/// The `k` best features of `report` taken with their mirror images, in observation order, so
/// that the reduced observation stays closed under the left–right mirror and symmetry
/// augmentation still applies to it. Walking down the ranking, each feature not yet taken
/// brings its mirror image along; a pair that would pass `k` is passed over for the next
/// feature, so the result has `k` values unless only pairs remain (then `k − 1`). `k` past the
/// feature count gives all. Errors when a feature has no recorded mirror (see
/// [`ImportanceReport::set_mirror`]).
pub fn top_k_mirrored(report: &ImportanceReport, k: usize) -> Result<Vec<String>> {
    let mut taken: Vec<&FeatureImportance> = Vec::new();
    for name in &report.ranking {
        if taken.len() >= k {
            break;
        }
        let f = report
            .feature(name)
            .ok_or_else(|| Error::Invalid { op: "top_k_mirrored", msg: format!("ranking names `{name}`, which is not a feature") })?;
        if taken.iter().any(|t| t.name == f.name) {
            continue;
        }
        let m = f.mirror.as_deref().ok_or_else(|| Error::Invalid {
            op: "top_k_mirrored",
            msg: format!("feature `{}` has no mirror image recorded (an importance.json written without the env's mirror)", f.name),
        })?;
        let image = report.feature(m).ok_or_else(|| Error::Invalid {
            op: "top_k_mirrored",
            msg: format!("the mirror image `{m}` of `{}` is not a feature", f.name),
        })?;
        let pair: Vec<&FeatureImportance> = if image.name == f.name { vec![f] } else { vec![f, image] };
        if taken.len() + pair.len() <= k {
            taken.extend(pair);
        }
    }
    taken.sort_by_key(|f| f.index);
    Ok(taken.into_iter().map(|f| f.name.clone()).collect())
}

/// Rows per policy call in [`sensitivities`] (bounds the perturbed batch to `CHUNK_ROWS × d`
/// values).
const CHUNK_ROWS: usize = 4096;

/// The sensitivity `S_i(x)` of every feature at every base point (module docs), `[P × d]`
/// row-major, for base points `x [P × d]` with `d = steps.len()` and half steps `steps[i] =
/// h_i > 0` (observation units). The divisor `2 h_i` is the distance between the two
/// perturbed values as rounded to f32, so that this rounding does not bias `S_i`. `policy(obs [n × d], actions [n × act_dim])` is called on
/// batches of at most 4096 perturbed rows (`x ± h_i e_i`, both signs of a feature in the
/// same batch). `names` (one per feature) name the feature in errors.
///
/// Errors: `d = 0`, `x.len()` not a multiple of `d`, `names.len() ≠ d`, a step that is not
/// finite and positive, a non-finite base point, or a non-finite action (naming the feature
/// and the point).
pub fn sensitivities(
    policy: &mut impl FnMut(&[f32], &mut [f32]) -> Result<()>,
    x: &[f32],
    steps: &[f32],
    act_dim: usize,
    names: &[String],
) -> Result<Vec<f64>> {
    let d = steps.len();
    if d == 0 {
        return Err(Error::invalid("importance", "the observation has no features (d = 0)"));
    }
    if act_dim == 0 {
        return Err(Error::invalid("importance", "the policy has no action values (act_dim = 0)"));
    }
    if names.len() != d {
        return Err(Error::invalid("importance", format!("{} feature names for {d} observation values", names.len())));
    }
    if !x.len().is_multiple_of(d) {
        return Err(Error::shape("importance base points", &[x.len()], &[d]));
    }
    if let Some(i) = steps.iter().position(|h| !(h.is_finite() && *h > 0.0)) {
        return Err(Error::invalid("importance", format!("step of `{}` is {}, must be finite and > 0", names[i], steps[i])));
    }
    if let Some(k) = x.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { origin: format!("importance base point {}, feature `{}`", k / d, names[k % d]) });
    }
    let p = x.len() / d;
    let mut out = vec![0.0f64; p * d];
    // perturbation r = point·d + feature: rows 2r (+h) and 2r + 1 (−h)
    let per_chunk = (CHUNK_ROWS / 2).max(1);
    let mut rows = Vec::with_capacity(2 * per_chunk * d);
    let mut acts = vec![0.0f32; 2 * per_chunk * act_dim];
    let total = p * d;
    let mut start = 0;
    while start < total {
        let end = (start + per_chunk).min(total);
        rows.clear();
        for r in start..end {
            let (pt, i) = (r / d, r % d);
            let base = &x[pt * d..(pt + 1) * d];
            for sign in [1.0f32, -1.0] {
                let at = rows.len() + i;
                rows.extend_from_slice(base);
                rows[at] += sign * steps[i];
            }
        }
        let n = 2 * (end - start);
        let a = &mut acts[..n * act_dim];
        a.fill(0.0);
        policy(&rows, a)?;
        for r in start..end {
            let k = 2 * (r - start);
            let (plus, minus) = (&a[k * act_dim..(k + 1) * act_dim], &a[(k + 1) * act_dim..(k + 2) * act_dim]);
            let (pt, i) = (r / d, r % d);
            if plus.iter().chain(minus).any(|v| !v.is_finite()) {
                return Err(Error::NonFinite { origin: format!("policy output with feature `{}` perturbed at base point {pt}", names[i]) });
            }
            let sum: f64 = plus.iter().zip(minus).map(|(u, v)| (*u as f64 - *v as f64).abs()).sum();
            // the step actually taken in f32, so that the rounding of x ± h does not bias S
            let (hi, lo) = (rows[k * d + i] as f64, rows[(k + 1) * d + i] as f64);
            if hi <= lo {
                return Err(Error::invalid(
                    "importance",
                    format!(
                        "the step of `{}` ({}) vanishes next to its value {} at base point {pt} in f32",
                        names[i],
                        steps[i],
                        x[pt * d + i]
                    ),
                ));
            }
            out[r] = sum / act_dim as f64 / (hi - lo);
        }
        start = end;
    }
    Ok(out)
}

/// Draws `min(k, n)` distinct indices of `0..n` with `seed`, sorted ascending.
fn draw(n: usize, k: usize, seed: u64) -> Vec<usize> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut idx = rand::seq::index::sample(&mut rng, n, k.min(n)).into_vec();
    idx.sort_unstable();
    idx
}

/// The feature importance of `policy` over `samples` (module docs for the measure).
///
/// `policy(obs [n × d], actions [n × act_dim])` is the batched deterministic actor on raw
/// observations; `names` has one name per observation value. The representative states are
/// `min(points, rows)` rows drawn with `derive_seed(cfg.seed, 0)`; phase `k`'s states are up to
/// `points` of its rows drawn with `derive_seed(cfg.seed, k + 1)`. The same inputs and seed
/// give the same report.
///
/// Errors: an invalid config, `d = 0`, `names.len() ≠ d`, no samples, malformed samples,
/// non-finite observations, non-finite policy output (naming the feature).
pub fn analyze(
    mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
    samples: &Samples,
    names: &[String],
    act_dim: usize,
    cfg: &ImportanceConfig,
) -> Result<ImportanceReport> {
    cfg.validate()?;
    let d = samples.dim;
    if d == 0 {
        return Err(Error::invalid("importance", "the observation has no features (d = 0)"));
    }
    if names.len() != d {
        return Err(Error::invalid("importance", format!("{} feature names for {d} observation values", names.len())));
    }
    samples.validate()?;
    let n = samples.rows();
    if n == 0 {
        return Err(Error::invalid("importance", "no samples: record some states first"));
    }
    if let Some(k) = samples.obs.iter().position(|v| !v.is_finite()) {
        return Err(Error::NonFinite { origin: format!("importance samples: row {}, feature `{}`", k / d, names[k % d]) });
    }
    // mean and population std per feature, in f64
    let mut mean = vec![0.0f64; d];
    for r in 0..n {
        for (m, &v) in mean.iter_mut().zip(samples.row(r)) {
            *m += v as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= n as f64);
    let mut var = vec![0.0f64; d];
    for r in 0..n {
        for ((s, &v), m) in var.iter_mut().zip(samples.row(r)).zip(&mean) {
            *s += (v as f64 - m).powi(2);
        }
    }
    let std: Vec<f64> = var.iter().map(|s| (s / n as f64).sqrt()).collect();
    let scale: Vec<f64> = std.iter().map(|&s| s.max(cfg.min_std as f64)).collect();
    let steps: Vec<f32> = scale.iter().map(|&s| (cfg.delta as f64 * s) as f32).collect();

    // importance rows [P × d] at the given sample rows
    let mut importance_at = |x: &[f32]| -> Result<Vec<f64>> {
        let mut s = sensitivities(&mut policy, x, &steps, act_dim, names)?;
        for row in s.chunks_mut(d) {
            row.iter_mut().zip(&scale).for_each(|(v, s)| *v *= s);
        }
        Ok(s)
    };
    let gather = |idx: &[usize]| -> Vec<f32> { idx.iter().flat_map(|&r| samples.row(r).iter().copied()).collect() };

    let mean_x: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
    let at_mean = importance_at(&mean_x)?;
    let reps = draw(n, cfg.points, derive_seed(cfg.seed, 0));
    let rep = importance_at(&gather(&reps))?;

    let counts = samples.phase_counts();
    let mut phases = Vec::with_capacity(counts.len());
    let mut per_phase: Vec<Option<Vec<f64>>> = Vec::with_capacity(counts.len());
    for (k, (name, &count)) in samples.phase_names.iter().zip(&counts).enumerate() {
        let rows: Vec<usize> = (0..n).filter(|&r| samples.phase[r] == k).collect();
        let pick: Vec<usize> = draw(rows.len(), cfg.points, derive_seed(cfg.seed, k as u64 + 1)).into_iter().map(|j| rows[j]).collect();
        phases.push(PhaseInfo { name: name.clone(), count, points: pick.len() });
        if pick.is_empty() {
            per_phase.push(None);
            continue;
        }
        let imp = importance_at(&gather(&pick))?;
        let mut m = vec![0.0f64; d];
        for row in imp.chunks(d) {
            m.iter_mut().zip(row).for_each(|(a, v)| *a += v);
        }
        m.iter_mut().for_each(|a| *a /= pick.len() as f64);
        per_phase.push(Some(m));
    }

    let p = reps.len();
    let features: Vec<FeatureImportance> = (0..d)
        .map(|i| {
            let col = rep.chunks(d).map(|row| row[i]);
            let (lo, hi) = col.clone().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
            FeatureImportance {
                name: names[i].clone(),
                index: i,
                std: std[i],
                at_mean: at_mean[i],
                mean: col.sum::<f64>() / p as f64,
                min: lo,
                max: hi,
                per_phase: per_phase.iter().map(|m| m.as_ref().map(|m| m[i])).collect(),
                mirror: None,
            }
        })
        .collect();
    let mut order: Vec<usize> = (0..d).collect();
    order.sort_by(|&a, &b| features[b].mean.total_cmp(&features[a].mean).then(a.cmp(&b)));
    Ok(ImportanceReport {
        config: cfg.clone(),
        act_dim,
        samples: n,
        points: p,
        ranking: order.iter().map(|&i| features[i].name.clone()).collect(),
        features,
        phases,
    })
}

#[cfg(test)]
#[path = "importance_tests.rs"]
mod tests;
