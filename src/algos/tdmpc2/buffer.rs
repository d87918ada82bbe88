//! The replay buffer: one ring per env of consecutive transitions, sampled as
//! sub-trajectories of `H` transitions that stay inside one episode (the reference's strict
//! slice sampler).

use crate::nets::{AnyTensor, Checkpoint, Tensor};
use crate::{Error, Result};
use rand::Rng;

/// The transitions of one env, oldest first once full (a ring of `cap` entries).
#[derive(Clone, Debug, Default, PartialEq)]
struct Ring {
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    action: Vec<f32>,
    reward: Vec<f32>,
    /// Bit 0: terminated (no bootstrap); bit 1: the episode ended with this transition.
    flags: Vec<u8>,
    /// Entries written (≤ cap).
    len: usize,
    /// Next write position.
    head: usize,
}

/// A batch of `B` sub-trajectories of `H` transitions, time-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Batch {
    pub batch: usize,
    pub horizon: usize,
    /// `[H + 1, B, obs_dim]`: `obs[0]` the first observation, `obs[t + 1]` the one after
    /// action `t` (the final observation where an episode was cut by its time limit).
    pub obs: Vec<f32>,
    /// `[H, B, act_dim]`, in the agent's `[−1, 1]` units.
    pub action: Vec<f32>,
    /// `[H, B]`.
    pub reward: Vec<f32>,
    /// `[H, B]`, 1 where the transition reached a terminal state.
    pub terminated: Vec<f32>,
}

/// Transitions of `num_envs` envs, at most `capacity / num_envs` each.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    cap: usize,
    rings: Vec<Ring>,
}

impl ReplayBuffer {
    pub fn new(num_envs: usize, capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        let cap = (capacity / num_envs.max(1)).max(1);
        ReplayBuffer { obs_dim, act_dim, cap, rings: vec![Ring::default(); num_envs] }
    }

    /// Transitions held, over all envs.
    pub fn len(&self) -> usize {
        self.rings.iter().map(|r| r.len).sum()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Appends env `env`'s transition `obs —action→ next_obs`; `done` marks the last
    /// transition of an episode (terminated or cut by the time limit).
    #[allow(clippy::too_many_arguments)]
    pub fn push(&mut self, env: usize, obs: &[f32], action: &[f32], reward: f32, terminated: bool, done: bool, next_obs: &[f32]) {
        let (od, ad, cap) = (self.obs_dim, self.act_dim, self.cap);
        let r = &mut self.rings[env];
        let flags = terminated as u8 | ((done || terminated) as u8) << 1;
        if r.len < cap {
            r.obs.extend_from_slice(obs);
            r.next_obs.extend_from_slice(next_obs);
            r.action.extend_from_slice(action);
            r.reward.push(reward);
            r.flags.push(flags);
            r.len += 1;
        } else {
            let h = r.head;
            r.obs[h * od..(h + 1) * od].copy_from_slice(obs);
            r.next_obs[h * od..(h + 1) * od].copy_from_slice(next_obs);
            r.action[h * ad..(h + 1) * ad].copy_from_slice(action);
            r.reward[h] = reward;
            r.flags[h] = flags;
        }
        r.head = (r.head + 1) % cap;
    }

    /// Marks env `env`'s last stored transition as the end of its episode (the env was reset
    /// without a transition to store, e.g. after its simulation failed).
    pub fn mark_done(&mut self, env: usize) {
        let r = &mut self.rings[env];
        if r.len > 0 {
            let last = (r.head + self.cap - 1) % self.cap;
            r.flags[last] |= 2;
        }
    }

    /// `batch` sub-trajectories of `horizon` consecutive transitions of one episode each
    /// (only the last may end it), drawn uniformly over envs and start positions. Errors when
    /// 1000 draws in a row find no such window (too few transitions, or episodes shorter than
    /// `horizon`).
    pub fn sample(&self, batch: usize, horizon: usize, rng: &mut impl Rng) -> Result<Batch> {
        let (od, ad, h) = (self.obs_dim, self.act_dim, horizon);
        let mut out = Batch {
            batch,
            horizon,
            obs: vec![0.0; (h + 1) * batch * od],
            action: vec![0.0; h * batch * ad],
            reward: vec![0.0; h * batch],
            terminated: vec![0.0; h * batch],
        };
        for b in 0..batch {
            let mut found = None;
            for _ in 0..1000 {
                let e = rng.random_range(0..self.rings.len());
                let r = &self.rings[e];
                if r.len < h {
                    continue;
                }
                let k = rng.random_range(0..=r.len - h);
                let oldest = if r.len < self.cap { 0 } else { r.head };
                let at = |i: usize| (oldest + k + i) % self.cap;
                if (0..h - 1).all(|i| r.flags[at(i)] & 2 == 0) {
                    found = Some((e, (0..h).map(at).collect::<Vec<usize>>()));
                    break;
                }
            }
            let (e, idx) = found.ok_or_else(|| {
                Error::invalid(
                    "ReplayBuffer::sample",
                    format!("no window of {h} transitions inside one episode in 1000 draws ({} held)", self.len()),
                )
            })?;
            let r = &self.rings[e];
            out.obs[b * od..(b + 1) * od].copy_from_slice(&r.obs[idx[0] * od..(idx[0] + 1) * od]);
            for (t, &i) in idx.iter().enumerate() {
                let o = ((t + 1) * batch + b) * od;
                out.obs[o..o + od].copy_from_slice(&r.next_obs[i * od..(i + 1) * od]);
                let a = (t * batch + b) * ad;
                out.action[a..a + ad].copy_from_slice(&r.action[i * ad..(i + 1) * ad]);
                out.reward[t * batch + b] = r.reward[i];
                out.terminated[t * batch + b] = (r.flags[i] & 1) as f32;
            }
        }
        Ok(out)
    }

    /// Stores the buffer under `{prefix}.{env}.*` (F32 rows, U8 flags, I64 `[len, head]`).
    pub fn save(&self, ck: &mut Checkpoint, prefix: &str) {
        for (e, r) in self.rings.iter().enumerate() {
            let p = format!("{prefix}.{e}");
            let f = |v: &[f32], w: usize| Tensor::from_parts(vec![r.len, w], v.to_vec());
            ck.insert_real(format!("{p}.obs"), f(&r.obs, self.obs_dim));
            ck.insert_real(format!("{p}.next_obs"), f(&r.next_obs, self.obs_dim));
            ck.insert_real(format!("{p}.action"), f(&r.action, self.act_dim));
            ck.insert_real(format!("{p}.reward"), f(&r.reward, 1));
            ck.insert(format!("{p}.flags"), AnyTensor::u8_vec(r.flags.clone()));
            ck.insert(format!("{p}.len_head"), AnyTensor::i64_vec(vec![r.len as i64, r.head as i64]));
        }
    }

    /// Loads what [`ReplayBuffer::save`] stored; errors name the tensor whose shape does not
    /// fit this buffer, and leave the buffer unchanged.
    pub fn load(&mut self, ck: &Checkpoint, prefix: &str) -> Result<()> {
        let mut rings = Vec::with_capacity(self.rings.len());
        for e in 0..self.rings.len() {
            let p = format!("{prefix}.{e}");
            let lh = ck.i64s(&format!("{p}.len_head"))?;
            let bad = |name: &str, msg: String| Error::invalid("ReplayBuffer::load", format!("`{p}.{name}`: {msg}"));
            let [len, head] = lh else { return Err(bad("len_head", format!("has {} values, expected 2", lh.len()))) };
            let (len, head) = (*len as usize, *head as usize);
            if len > self.cap || head >= self.cap || (len < self.cap && head != len % self.cap) {
                return Err(bad("len_head", format!("len {len}, head {head} do not fit a ring of {}", self.cap)));
            }
            let rows = |name: &str, w: usize| -> Result<Vec<f32>> {
                let t = ck.real::<f32>(&format!("{p}.{name}"))?;
                if t.len() != len * w {
                    return Err(bad(name, format!("has {} values, expected {len} × {w}", t.len())));
                }
                Ok(t.data().to_vec())
            };
            let ring = Ring {
                obs: rows("obs", self.obs_dim)?,
                next_obs: rows("next_obs", self.obs_dim)?,
                action: rows("action", self.act_dim)?,
                reward: rows("reward", 1)?,
                flags: ck.bytes(&format!("{p}.flags"))?.to_vec(),
                len,
                head,
            };
            if ring.flags.len() != len {
                return Err(bad("flags", format!("has {} values, expected {len}", ring.flags.len())));
            }
            rings.push(ring);
        }
        self.rings = rings;
        Ok(())
    }
}
