//! The PPO loss of one chunk of a minibatch, recorded on its own tape.
//!
//! A minibatch is cut into fixed chunks; each chunk's loss is its mean loss times its share
//! of the minibatch's rows, so the chunk gradients add up to the minibatch gradient.

use super::policy::{ActionKind, ActorCritic, Seq};
use super::ppo::{PpoConfig, SymmetryConfig, categorical_kl_values};
use super::rollout::{self, RolloutStorage};
use crate::envs::Mirror;
use crate::nets::dist::{categorical_entropy, categorical_log_prob, gaussian_entropy, gaussian_kl_values, gaussian_log_prob};
use crate::nets::{Grads, Tape, Tensor, Var};
use crate::{Error, Result};

/// Rows of one chunk (time-major `[T, B]` over `envs` for a recurrent policy) and their
/// advantages.
pub(crate) struct Chunk {
    pub rows: Vec<usize>,
    pub envs: Vec<usize>,
    pub adv: Vec<f32>,
}

/// The mirrored side of a rollout for symmetry (see [`super::ppo::SymmetryConfig`]): the
/// normalized mirrored observations `[T·N × obs_dim]` and critic observations (empty when the
/// critic reads `nobs`), row for row with the stored ones.
pub(crate) struct Mirrored {
    pub cfg: SymmetryConfig,
    pub mirror: Mirror,
    pub nobs: Vec<f32>,
    pub ncobs: Vec<f32>,
}

/// What a chunk hands back: its gradients and its share of the statistics (losses already
/// weighted by the chunk's share, KL / ratio figures as sums over its rows).
pub(crate) struct ChunkOut {
    pub grads: Grads<f32>,
    pub value_loss: f64,
    pub surrogate_loss: f64,
    pub entropy: f64,
    pub kl_sum: f64,
    pub approx_kl_sum: f64,
    pub clip_sum: f64,
    pub max_ratio_dev: f64,
    pub symmetry_loss: f64,
}

/// Cuts a minibatch into chunks. Feed-forward: by blocks of `block` local envs (row `t·N +
/// i` goes to chunk `i / block`, rows in minibatch order, empty blocks left out), so that a
/// chunk never spans two ranks and each rank of two holds exactly one chunk of a job split
/// in two (see [`super::comm`]). Recurrent: the minibatch's envs in `k` consecutive groups,
/// each chunk keeping whole env columns.
pub(crate) fn split(st: &RolloutStorage, rows: &[usize], envs: &[usize], adv: &[f32], k: usize, block: usize) -> Vec<Chunk> {
    if envs.is_empty() {
        let n = st.num_envs;
        let mut out: Vec<Chunk> =
            (0..n.div_ceil(block.max(1))).map(|_| Chunk { rows: Vec::new(), envs: Vec::new(), adv: Vec::new() }).collect();
        for (&r, &a) in rows.iter().zip(adv) {
            let c = &mut out[(r % n) / block.max(1)];
            c.rows.push(r);
            c.adv.push(a);
        }
        out.retain(|c| !c.rows.is_empty());
        return out;
    }
    let per = envs.len().div_ceil(k.max(1)).max(1);
    let b = envs.len();
    envs.chunks(per)
        .enumerate()
        .map(|(c, e)| {
            // position j of env e[j] within the minibatch is c·per + j
            let mut ch = Chunk { rows: Vec::new(), envs: e.to_vec(), adv: Vec::new() };
            for t in 0..st.num_steps {
                for (j, &i) in e.iter().enumerate() {
                    ch.rows.push(t * st.num_envs + i);
                    ch.adv.push(adv[t * b + c * per + j]);
                }
            }
            ch
        })
        .collect()
}

fn col(v: &[f32], rows: &[usize]) -> Vec<f32> {
    rows.iter().map(|&i| v[i]).collect()
}

/// Forward, loss, non-finite check and backward of one chunk. `weight` = chunk rows /
/// minibatch rows; `k` names the minibatch in errors. With `sym` and data augmentation the
/// chunk's rows are followed by their mirror images (`2r` rows on the tape, every loss a
/// mean over both halves).
#[allow(clippy::too_many_arguments)]
pub(crate) fn chunk_pass(
    policy: &ActorCritic,
    st: &RolloutStorage,
    cfg: &PpoConfig,
    nobs: &[f32],
    ncobs: &[f32],
    sym: Option<&Mirrored>,
    c: &Chunk,
    weight: f32,
    tape: &mut Tape<f32>,
    k: usize,
) -> Result<ChunkOut> {
    let (rows, r, eps) = (&c.rows[..], c.rows.len(), cfg.clip_param as f32);
    let n = st.num_envs;
    let mut buf = Vec::new();
    let (resets, a0, c0) = if policy.is_recurrent() {
        // state zeroed before step t where the env was done after step t − 1
        let resets: Vec<bool> = (0..st.num_steps).flat_map(|t| c.envs.iter().map(move |&i| t > 0 && st.dones[(t - 1) * n + i])).collect();
        let (mut a0, mut c0) = (Vec::new(), Vec::new());
        rollout::gather_rows(&st.actor_states, st.actor_state_dim, &c.envs, &mut a0);
        rollout::gather_rows(&st.critic_states, st.critic_state_dim, &c.envs, &mut c0);
        (resets, a0, c0)
    } else {
        (Vec::new(), Vec::new(), Vec::new())
    };
    let seq = |state0| Seq { steps: st.num_steps, batch: c.envs.len(), state0, resets: &resets };
    let (aseq, cseq) = if policy.is_recurrent() { (Some(seq(&a0)), Some(seq(&c0))) } else { (None, None) };

    tape.clear();
    let aug = sym.filter(|m| m.cfg.use_data_augmentation);
    // rows on the tape: the chunk's, then (augmented) their mirror images
    let ra = if aug.is_some() { 2 * r } else { r };
    let gather2 = |src: &[f32], m: Option<&[f32]>, w: usize, buf: &mut Vec<f32>| {
        rollout::gather_rows(src, w, rows, buf);
        if let Some(m) = m {
            rows.iter().for_each(|&i| buf.extend_from_slice(&m[i * w..(i + 1) * w]));
        }
    };
    gather2(nobs, aug.map(|m| &m.nobs[..]), st.obs_dim, &mut buf);
    let out = policy.actor_tape(tape, std::mem::take(&mut buf), aseq.as_ref())?;
    let (lp, ent) = match policy.action {
        ActionKind::Continuous(a) => {
            let ls = policy.dist.as_ref().ok_or_else(|| Error::invalid("ppo", "continuous policy without a Gaussian head"))?.log_std(tape);
            rollout::gather_rows(&st.actions, a, rows, &mut buf);
            if let Some(m) = aug {
                let orig = buf.clone();
                m.mirror.action.extend_rows(&orig, &mut buf);
            }
            let x = tape.constant(Tensor::new(&[ra, a], buf.clone())?);
            (gaussian_log_prob(tape, out, ls, x)?, gaussian_entropy(tape, ls)?)
        }
        ActionKind::Discrete(_) => {
            let idx: Vec<usize> = rows.iter().map(|&i| st.actions[i] as usize).collect();
            (categorical_log_prob(tape, out, &idx)?, categorical_entropy(tape, out)?)
        }
    };
    let (cobs_src, cobs_m) = match st.critic_dim > 0 {
        true => (ncobs, aug.map(|m| &m.ncobs[..])),
        false => (nobs, aug.map(|m| &m.nobs[..])),
    };
    gather2(cobs_src, cobs_m, policy.critic_dim, &mut buf);
    let values = policy.critic_tape(tape, buf.clone(), cseq.as_ref())?;

    // KL(old‖new) of this chunk, summed over its (original) rows.
    let out_dim = tape.value(out).shape()[1];
    let new_out = &tape.value(out).data()[..r * out_dim];
    let kl = match policy.action {
        ActionKind::Continuous(a) => {
            rollout::gather_rows(&st.dist_params, 2 * a, rows, &mut buf);
            let (mut mu_old, mut sd_old) = (Vec::with_capacity(r * a), Vec::with_capacity(r * a));
            for row in buf.chunks_exact(2 * a) {
                mu_old.extend_from_slice(&row[..a]);
                sd_old.extend_from_slice(&row[a..]);
            }
            gaussian_kl_values(&mu_old, &sd_old, new_out, &policy.action_std(), a)
        }
        ActionKind::Discrete(m) => {
            rollout::gather_rows(&st.dist_params, m, rows, &mut buf);
            categorical_kl_values(&buf, new_out, m)
        }
    };

    let sym_target = sym.map(|m| {
        let mut t = Vec::new();
        m.mirror.action.extend_rows(new_out, &mut t);
        t
    });
    // the mirrored rows carry the originals' targets
    let twice = |v: Vec<f32>| if aug.is_some() { [v.clone(), v].concat() } else { v };
    let cst = |tape: &mut Tape<f32>, v: Vec<f32>| -> Result<Var> { Ok(tape.constant(Tensor::new(&[ra, 1], twice(v))?)) };
    let old_lp = cst(tape, col(&st.log_probs, rows))?;
    let adv = cst(tape, c.adv.clone())?;
    let old_v = cst(tape, col(&st.values, rows))?;
    let ret = cst(tape, col(&st.returns, rows))?;
    // the mirror loss mean((μ(m(o)) − m(μ(o)))²), target held constant
    let mut symmetry = None;
    if let (Some(m), Some(target)) = (sym, sym_target) {
        let mirrored = match aug {
            Some(_) => tape.slice(out, 0, r, 2 * r)?,
            None => {
                rollout::gather_rows(&m.nobs, st.obs_dim, rows, &mut buf);
                policy.actor_tape(tape, buf.clone(), None)?
            }
        };
        let t = tape.constant(Tensor::new(&[r, out_dim], target)?);
        let d = tape.sub(mirrored, t)?;
        let sq = tape.square(d);
        symmetry = Some(tape.mean(sq));
    }
    // ρ = exp(log π − log π_old); L_s = mean(max(−Aρ, −A·clip(ρ, 1 ± ε)))
    let d = tape.sub(lp, old_lp)?;
    let ratio = tape.exp(d);
    let s1 = tape.mul(ratio, adv)?;
    let rc = tape.clamp(ratio, 1.0 - eps, 1.0 + eps);
    let s2 = tape.mul(rc, adv)?;
    let smin = tape.minimum(s1, s2)?;
    let sm = tape.mean(smin);
    let surrogate = tape.neg(sm);
    // L_v = mean(max((V − R)², (V_old + clip(V − V_old, ±ε) − R)²))
    let dv = tape.sub(values, ret)?;
    let l1 = tape.square(dv);
    let vl = if cfg.use_clipped_value_loss {
        let dvo = tape.sub(values, old_v)?;
        let dvc = tape.clamp(dvo, -eps, eps);
        let vc = tape.add(old_v, dvc)?;
        let dc = tape.sub(vc, ret)?;
        let l2 = tape.square(dc);
        let m = tape.maximum(l1, l2)?;
        tape.mean(m)
    } else {
        tape.mean(l1)
    };
    let entropy = tape.mean(ent);
    // L = L_s + c_v·L_v − c_e·H, times the chunk's share of the minibatch
    let wv = tape.mul_scalar(vl, cfg.value_loss_coef as f32);
    let we = tape.mul_scalar(entropy, -cfg.entropy_coef as f32);
    let loss = tape.add(surrogate, wv)?;
    let mut loss = tape.add(loss, we)?;
    if let (Some(m), Some(l)) = (sym, symmetry)
        && m.cfg.use_mirror_loss
    {
        let wl = tape.mul_scalar(l, m.cfg.mirror_loss_coeff as f32);
        loss = tape.add(loss, wl)?;
    }
    let loss = tape.mul_scalar(loss, weight);
    let scalar = |tape: &Tape<f32>, v: Var| tape.value(v).data()[0];
    if !scalar(tape, loss).is_finite() {
        let part = [("surrogate", surrogate), ("value", vl), ("entropy", entropy)]
            .into_iter()
            .find(|(_, v)| !scalar(tape, *v).is_finite())
            .map_or("total", |p| p.0);
        return Err(Error::NonFinite { origin: format!("loss ({part} term) at minibatch {k}") });
    }
    let w = weight as f64;
    let mut o = ChunkOut {
        grads: tape.backward(loss)?,
        value_loss: scalar(tape, vl) as f64 * w,
        surrogate_loss: scalar(tape, surrogate) as f64 * w,
        entropy: scalar(tape, entropy) as f64 * w,
        kl_sum: kl * r as f64,
        approx_kl_sum: 0.0,
        clip_sum: 0.0,
        max_ratio_dev: 0.0,
        symmetry_loss: symmetry.map_or(0.0, |l| scalar(tape, l) as f64 * w),
    };
    for &q in &tape.value(ratio).data()[..r] {
        let q = q as f64;
        o.approx_kl_sum += (q - 1.0) - q.ln();
        o.clip_sum += ((q - 1.0).abs() > cfg.clip_param) as u8 as f64;
        o.max_ratio_dev = o.max_ratio_dev.max((q - 1.0).abs());
    }
    Ok(o)
}
