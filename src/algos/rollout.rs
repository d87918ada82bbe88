//! Rollout storage `[T steps × N envs]` and generalized advantage estimation.
//!
//! Every per-transition buffer is flat and row-major with row `t·N + i` for step `t` of env
//! `i`, so a time step is one contiguous `[N × dim]` block (what the vector env hands over)
//! and the rows of one env at consecutive steps are `N` rows apart.
//!
//! Rewards are stored *after* time-out bootstrapping (see [`super::ppo`]); `dones` marks
//! `terminated || truncated`, i.e. "the next row of this env starts a new episode". GAE then
//! cuts the bootstrap at every done, and the time-out correction already sits in the reward.

use rand::Rng;
use rand::seq::SliceRandom;

/// Buffers of one rollout. Sizes are fixed at construction; [`RolloutStorage::clear`] starts
/// the next rollout without reallocating.
#[derive(Clone, Debug)]
pub struct RolloutStorage {
    /// T, steps per env per rollout.
    pub num_steps: usize,
    /// N, envs.
    pub num_envs: usize,
    pub obs_dim: usize,
    /// Width of the critic observation rows (0: the critic reads `obs`).
    pub critic_dim: usize,
    /// Width of a stored action row (A for a Gaussian, 1 index for a Categorical).
    pub act_dim: usize,
    /// Width of the stored distribution parameters (Gaussian `[μ | σ]` = 2A, Categorical
    /// logits = n), used for the KL between the collecting and the current policy.
    pub dist_dim: usize,
    /// Width of the recurrent actor / critic state rows (0 for feed-forward).
    pub actor_state_dim: usize,
    pub critic_state_dim: usize,
    /// Raw (un-normalized) policy observations `[T·N × obs_dim]`.
    pub obs: Vec<f32>,
    /// Raw critic observations `[T·N × critic_dim]` (empty when `critic_dim == 0`).
    pub critic_obs: Vec<f32>,
    /// Actions as sampled, before any clipping by the env `[T·N × act_dim]`.
    pub actions: Vec<f32>,
    /// Rewards incl. the time-out bootstrap `[T·N]`.
    pub rewards: Vec<f32>,
    /// `terminated || truncated` after the step `[T·N]`.
    pub dones: Vec<bool>,
    /// `V(s_t)` at collection `[T·N]`.
    pub values: Vec<f32>,
    /// `log π_old(a_t | s_t)` `[T·N]`.
    pub log_probs: Vec<f32>,
    /// Distribution parameters at collection `[T·N × dist_dim]`.
    pub dist_params: Vec<f32>,
    /// GAE advantages `[T·N]` (normalized by [`normalize_advantages`] when configured).
    pub advantages: Vec<f32>,
    /// `R_t = A_t + V_t` (before advantage normalization) `[T·N]`.
    pub returns: Vec<f32>,
    /// Recurrent states *before* step t `[T·N × state_dim]`.
    pub actor_states: Vec<f32>,
    pub critic_states: Vec<f32>,
    /// Steps stored so far in this rollout.
    pub step: usize,
}

impl RolloutStorage {
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        num_steps: usize,
        num_envs: usize,
        obs_dim: usize,
        critic_dim: usize,
        act_dim: usize,
        dist_dim: usize,
        actor_state_dim: usize,
        critic_state_dim: usize,
    ) -> Self {
        let r = num_steps * num_envs;
        RolloutStorage {
            num_steps,
            num_envs,
            obs_dim,
            critic_dim,
            act_dim,
            dist_dim,
            actor_state_dim,
            critic_state_dim,
            obs: vec![0.0; r * obs_dim],
            critic_obs: vec![0.0; r * critic_dim],
            actions: vec![0.0; r * act_dim],
            rewards: vec![0.0; r],
            dones: vec![false; r],
            values: vec![0.0; r],
            log_probs: vec![0.0; r],
            dist_params: vec![0.0; r * dist_dim],
            advantages: vec![0.0; r],
            returns: vec![0.0; r],
            actor_states: vec![0.0; r * actor_state_dim],
            critic_states: vec![0.0; r * critic_state_dim],
            step: 0,
        }
    }
    /// Transitions per rollout, `T·N`.
    pub fn len(&self) -> usize {
        self.num_steps * self.num_envs
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn is_full(&self) -> bool {
        self.step >= self.num_steps
    }
    pub fn clear(&mut self) {
        self.step = 0;
    }
    /// The `[N × dim]` block of step `t` in a buffer of row width `dim`.
    pub fn block(buf: &mut [f32], t: usize, n: usize, dim: usize) -> &mut [f32] {
        &mut buf[t * n * dim..(t + 1) * n * dim]
    }
}

/// GAE over a `[T × N]` rollout (row `t·N + i`), in place into `adv` and `ret`:
///
/// `δ_t = r_t + γ·(1 − done_t)·V_{t+1} − V_t`, `A_t = δ_t + γλ·(1 − done_t)·A_{t+1}`,
/// `R_t = A_t + V_t`, with `V_T = last_values` (the value of the observation after the
/// last step, which for a done env is already the first observation of its next episode and
/// is masked out by `done`).
#[allow(clippy::too_many_arguments)]
pub fn compute_gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    n: usize,
    gamma: f32,
    lam: f32,
    adv: &mut [f32],
    ret: &mut [f32],
) {
    let t_len = rewards.len() / n.max(1);
    for i in 0..n {
        let mut next_adv = 0.0f32;
        let mut next_value = last_values[i];
        for t in (0..t_len).rev() {
            let k = t * n + i;
            let not_done = if dones[k] { 0.0 } else { 1.0 };
            let delta = rewards[k] + gamma * not_done * next_value - values[k];
            next_adv = delta + gamma * lam * not_done * next_adv;
            adv[k] = next_adv;
            ret[k] = next_adv + values[k];
            next_value = values[k];
        }
    }
}

/// `(A − mean)/(std + 1e-8)` with the unbiased std (torch's `.std()`), in place.
pub fn normalize_advantages(adv: &mut [f32]) {
    // the identity reduction cannot fail
    let _ = normalize_advantages_reduced(adv, &mut |_| Ok(()));
}

/// [`normalize_advantages`] over the union of every process's advantages: `sum` replaces
/// f64 partial sums by their totals (an all-reduce); called twice by every process.
pub fn normalize_advantages_reduced(adv: &mut [f32], sum: &mut dyn FnMut(&mut [f64]) -> crate::Result<()>) -> crate::Result<()> {
    let mut acc = [adv.len() as f64, adv.iter().map(|&a| a as f64).sum::<f64>()];
    sum(&mut acc)?;
    let n = acc[0];
    if n < 2.0 {
        return Ok(());
    }
    let mean = acc[1] / n;
    let mut sq = [adv.iter().map(|&a| (a as f64 - mean).powi(2)).sum::<f64>()];
    sum(&mut sq)?;
    let var = sq[0] / (n - 1.0);
    let (m, s) = (mean as f32, (var.sqrt() + 1e-8) as f32);
    adv.iter_mut().for_each(|a| *a = (*a - m) / s);
    Ok(())
}

/// `1 − Var(R − V)/Var(R)` (CleanRL's explained variance); NaN when `Var(R) = 0`.
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f64 {
    let var = |x: &mut dyn Iterator<Item = f64>| {
        let v: Vec<f64> = x.collect();
        let m = v.iter().sum::<f64>() / v.len().max(1) as f64;
        v.iter().map(|a| (a - m).powi(2)).sum::<f64>() / v.len().max(1) as f64
    };
    let vr = var(&mut returns.iter().map(|&r| r as f64));
    let vd = var(&mut returns.iter().zip(values).map(|(&r, &v)| (r - v) as f64));
    if vr == 0.0 { f64::NAN } else { 1.0 - vd / vr }
}

/// Feed-forward minibatches: a fresh permutation of all `T·N` rows per epoch (seeded `rng`),
/// cut into `num_mini_batches` equal chunks (a remainder of `T·N mod num_mini_batches` rows
/// is left out of that epoch, as in rsl_rl). Returns `epochs × num_mini_batches` index sets.
pub fn shuffled_minibatches(len: usize, epochs: usize, num_mini_batches: usize, rng: &mut impl Rng) -> Vec<Vec<usize>> {
    let mb = len / num_mini_batches.max(1);
    let mut out = Vec::with_capacity(epochs * num_mini_batches);
    let mut perm: Vec<usize> = (0..len).collect();
    for _ in 0..epochs {
        perm.shuffle(rng);
        for k in 0..num_mini_batches {
            out.push(perm[k * mb..(k + 1) * mb].to_vec());
        }
    }
    out
}

/// Recurrent minibatch `k` of `num_mini_batches`: the envs `k·N/M .. (k+1)·N/M` with all
/// their `T` steps, as rows ordered `[T, B]` (time-major, the layout `Rnn::forward_seq`
/// reads). Returns `(row indices, env indices)`.
pub fn env_minibatch(num_steps: usize, num_envs: usize, num_mini_batches: usize, k: usize) -> (Vec<usize>, Vec<usize>) {
    let per = num_envs / num_mini_batches.max(1);
    let envs: Vec<usize> = (k * per..(k + 1) * per).collect();
    let rows = (0..num_steps).flat_map(|t| envs.iter().map(move |&i| t * num_envs + i)).collect();
    (rows, envs)
}

/// Copies rows `idx` of a `[rows × dim]` buffer into `out` (`[idx.len() × dim]`).
pub fn gather_rows(src: &[f32], dim: usize, idx: &[usize], out: &mut Vec<f32>) {
    out.clear();
    out.reserve(idx.len() * dim);
    for &r in idx {
        out.extend_from_slice(&src[r * dim..(r + 1) * dim]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Hand-computed: one env, T = 3, γ = 0.5, λ = 0.5.
    /// r = [1, 2, 3], V = [0.5, 1, 1.5], V_T = 2, no dones.
    /// δ2 = 3 + 0.5·2 − 1.5 = 2.5;        A2 = 2.5
    /// δ1 = 2 + 0.5·1.5 − 1 = 1.75;       A1 = 1.75 + 0.25·2.5 = 2.375
    /// δ0 = 1 + 0.5·1 − 0.5 = 1;          A0 = 1 + 0.25·2.375 = 1.59375
    #[test]
    fn gae_matches_hand_computed_example() {
        let (r, v) = ([1.0, 2.0, 3.0], [0.5, 1.0, 1.5]);
        let (mut a, mut ret) = ([0.0; 3], [0.0; 3]);
        compute_gae(&r, &v, &[false; 3], &[2.0], 1, 0.5, 0.5, &mut a, &mut ret);
        assert_eq!(a, [1.59375, 2.375, 2.5]);
        assert_eq!(ret, [2.09375, 3.375, 4.0]);
    }

    /// A done at t = 1 cuts both the value bootstrap and the advantage recursion there.
    #[test]
    fn gae_done_cuts_the_bootstrap() {
        let (r, v) = ([1.0, 2.0, 3.0], [0.5, 1.0, 1.5]);
        let (mut a, mut ret) = ([0.0; 3], [0.0; 3]);
        compute_gae(&r, &v, &[false, true, false], &[2.0], 1, 0.5, 0.5, &mut a, &mut ret);
        // A2 = 2.5 as before; δ1 = 2 − 1 = 1, A1 = 1 (nothing from t = 2);
        // δ0 = 1 + 0.5·1 − 0.5 = 1, A0 = 1 + 0.25·1 = 1.25
        assert_eq!(a, [1.25, 1.0, 2.5]);
    }

    /// Two envs interleaved row-major give the same answer as each alone.
    #[test]
    fn gae_envs_are_independent_columns() {
        let r = [1.0, 5.0, 2.0, 6.0, 3.0, 7.0];
        let v = [0.5, 0.1, 1.0, 0.2, 1.5, 0.3];
        let d = [false, false, false, true, false, false];
        let (mut a, mut ret) = ([0.0; 6], [0.0; 6]);
        compute_gae(&r, &v, &d, &[2.0, 9.0], 2, 0.9, 0.8, &mut a, &mut ret);
        for (i, last) in [(0usize, 2.0f32), (1, 9.0)] {
            let col = |x: &[f32]| [x[i], x[2 + i], x[4 + i]];
            let dc = [d[i], d[2 + i], d[4 + i]];
            let (mut a1, mut r1) = ([0.0; 3], [0.0; 3]);
            compute_gae(&col(&r), &col(&v), &dc, &[last], 1, 0.9, 0.8, &mut a1, &mut r1);
            assert_eq!(col(&a), a1);
            assert_eq!(col(&ret), r1);
        }
    }

    #[test]
    fn advantage_normalization_and_explained_variance() {
        let mut a = [1.0f32, 2.0, 3.0, 4.0];
        normalize_advantages(&mut a);
        let m: f32 = a.iter().sum::<f32>() / 4.0;
        let s = (a.iter().map(|x| (x - m).powi(2)).sum::<f32>() / 3.0).sqrt();
        assert!(m.abs() < 1e-6 && (s - 1.0).abs() < 1e-5);
        assert_eq!(explained_variance(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0]), 1.0);
        assert!(explained_variance(&[0.0; 3], &[1.0, 2.0, 3.0]).abs() < 1e-12);
    }

    #[test]
    fn minibatches_cover_rows_once_per_epoch_and_are_seeded() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mbs = shuffled_minibatches(12, 2, 3, &mut rng);
        assert_eq!(mbs.len(), 6);
        for e in 0..2 {
            let mut all: Vec<usize> = mbs[3 * e..3 * e + 3].concat();
            all.sort();
            assert_eq!(all, (0..12).collect::<Vec<_>>());
        }
        let again = shuffled_minibatches(12, 2, 3, &mut rand_chacha::ChaCha8Rng::seed_from_u64(3));
        assert_eq!(mbs, again);
        let (rows, envs) = env_minibatch(3, 4, 2, 1);
        assert_eq!(envs, [2, 3]);
        assert_eq!(rows, [2, 3, 6, 7, 10, 11]);
    }
}
