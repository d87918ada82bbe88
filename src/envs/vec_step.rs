//! The per-env work of one [`VecEnv`](super::VecEnv) step, on contiguous parts of the env
//! range that can run on different threads. Only `vec_env.rs` uses this module.

use super::env::{Env, Space, derive_seed};
use super::vec_env::Failure;

/// Per-env bookkeeping that lives beside the env.
pub(crate) struct Slot<E> {
    pub(crate) env: E,
    /// Clipped copy of the action row, `[act_dim]`.
    pub(crate) action: Vec<f32>,
    pub(crate) ep_return: f64,
    pub(crate) ep_len: usize,
    pub(crate) ep_terms: Vec<f64>,
    /// Statistics of the episode that ended in the last step (valid where `has_final`).
    pub(crate) done_return: f64,
    pub(crate) done_len: usize,
    pub(crate) done_terms: Vec<f64>,
    /// Why the last step failed, if it did.
    pub(crate) failure: Option<Failure>,
}

/// Shapes and options shared by all workers during one step.
pub(crate) struct Ctx<'a> {
    pub(crate) obs: usize,
    pub(crate) act: usize,
    pub(crate) privileged: Option<usize>,
    /// Width of the teacher observation when the envs have their own (`Env::teacher_space`).
    pub(crate) teacher: Option<usize>,
    pub(crate) terms: usize,
    /// Width of the AMP observation (0: none).
    pub(crate) amp: usize,
    pub(crate) limit: Option<usize>,
    pub(crate) clip: Option<&'a Space>,
    pub(crate) seed: u64,
}

/// The rows of a contiguous range of envs, starting at env `offset`.
pub(crate) struct Part<'a, E> {
    pub(crate) offset: usize,
    pub(crate) slots: &'a mut [Slot<E>],
    pub(crate) actions: &'a [f32],
    pub(crate) obs: &'a mut [f32],
    pub(crate) privileged: &'a mut [f32],
    pub(crate) final_obs: &'a mut [f32],
    pub(crate) final_privileged: &'a mut [f32],
    pub(crate) teacher: &'a mut [f32],
    /// `Env::expert_index` of each env, `NO_EXPERT` for `None`.
    pub(crate) experts: &'a mut [usize],
    pub(crate) amp_obs: &'a mut [f32],
    pub(crate) amp_prev: &'a mut [f32],
    pub(crate) amp_next: &'a mut [f32],
    pub(crate) rewards: &'a mut [f32],
    pub(crate) terms: &'a mut [f32],
    pub(crate) terminated: &'a mut [bool],
    pub(crate) truncated: &'a mut [bool],
    pub(crate) failed: &'a mut [bool],
    pub(crate) has_final: &'a mut [bool],
}

impl<'a, E> Part<'a, E> {
    /// Splits after the first `k` envs.
    fn split(self, k: usize, c: &Ctx<'_>) -> (Self, Self) {
        let p = c.privileged.unwrap_or(0);
        let (s0, s1) = self.slots.split_at_mut(k);
        let (a0, a1) = self.actions.split_at(if self.actions.is_empty() { 0 } else { k * c.act });
        let (o0, o1) = self.obs.split_at_mut(k * c.obs);
        let (p0, p1) = self.privileged.split_at_mut(k * p);
        let (fo0, fo1) = self.final_obs.split_at_mut(k * c.obs);
        let (fp0, fp1) = self.final_privileged.split_at_mut(k * p);
        let (tc0, tc1) = self.teacher.split_at_mut(k * c.teacher.unwrap_or(0));
        let (x0, x1) = self.experts.split_at_mut(k);
        let (ao0, ao1) = self.amp_obs.split_at_mut(k * c.amp);
        let (ap0, ap1) = self.amp_prev.split_at_mut(k * c.amp);
        let (an0, an1) = self.amp_next.split_at_mut(k * c.amp);
        let (r0, r1) = self.rewards.split_at_mut(k);
        let (t0, t1) = self.terms.split_at_mut(k * c.terms);
        let (te0, te1) = self.terminated.split_at_mut(k);
        let (tr0, tr1) = self.truncated.split_at_mut(k);
        let (f0, f1) = self.failed.split_at_mut(k);
        let (h0, h1) = self.has_final.split_at_mut(k);
        let left = Part {
            offset: self.offset,
            slots: s0,
            actions: a0,
            obs: o0,
            privileged: p0,
            final_obs: fo0,
            final_privileged: fp0,
            teacher: tc0,
            experts: x0,
            amp_obs: ao0,
            amp_prev: ap0,
            amp_next: an0,
            rewards: r0,
            terms: t0,
            terminated: te0,
            truncated: tr0,
            failed: f0,
            has_final: h0,
        };
        let right = Part {
            offset: self.offset + k,
            slots: s1,
            actions: a1,
            obs: o1,
            privileged: p1,
            final_obs: fo1,
            final_privileged: fp1,
            teacher: tc1,
            experts: x1,
            amp_obs: ao1,
            amp_prev: ap1,
            amp_next: an1,
            rewards: r1,
            terms: t1,
            terminated: te1,
            truncated: tr1,
            failed: f1,
            has_final: h1,
        };
        (left, right)
    }
}

/// Runs `f` on parts of at most `chunk` envs, splitting in halves with `rayon::join`.
pub(crate) fn run_split<E, F>(part: Part<'_, E>, chunk: usize, c: &Ctx<'_>, f: &F)
where
    E: Env,
    F: Fn(Part<'_, E>, &Ctx<'_>) + Sync,
{
    let n = part.slots.len();
    if n <= chunk {
        f(part, c);
    } else {
        let (a, b) = part.split(n / 2, c);
        rayon::join(|| run_split(a, chunk, c, f), || run_split(b, chunk, c, f));
    }
}

/// What `Part::experts` holds for an env whose `expert_index` is `None`.
pub(crate) const NO_EXPERT: usize = usize::MAX;

/// Reads env `i`'s teacher row (when the envs have their own teacher observation; the row
/// is empty otherwise) and its expert index.
fn read_teacher<E: Env>(env: &E, c: &Ctx<'_>, teacher: &mut [f32], expert: &mut usize) {
    *expert = env.expert_index().unwrap_or(NO_EXPERT);
    if c.teacher.is_some() {
        env.teacher_obs_into(teacher);
    }
}

/// Replaces non-finite entries by 0; returns whether any were found.
fn sanitize(x: &mut [f32]) -> bool {
    let mut bad = false;
    for v in x.iter_mut().filter(|v| !v.is_finite()) {
        *v = 0.0;
        bad = true;
    }
    bad
}

/// Resets every env of the part with its derived seed.
pub(crate) fn reset_part<E: Env>(p: Part<'_, E>, c: &Ctx<'_>) {
    for (i, slot) in p.slots.iter_mut().enumerate() {
        let obs = &mut p.obs[i * c.obs..(i + 1) * c.obs];
        slot.env.reset_into(Some(derive_seed(c.seed, (p.offset + i) as u64)), obs);
        sanitize(obs);
        if let Some(d) = c.privileged {
            let row = &mut p.privileged[i * d..(i + 1) * d];
            slot.env.privileged_obs_into(row);
            sanitize(row);
        }
        let td = c.teacher.unwrap_or(0);
        let teacher = &mut p.teacher[i * td..(i + 1) * td];
        read_teacher(&slot.env, c, teacher, &mut p.experts[i]);
        sanitize(teacher);
        if c.amp > 0 {
            let row = &mut p.amp_obs[i * c.amp..(i + 1) * c.amp];
            slot.env.amp_obs_into(row);
            sanitize(row);
        }
        slot.ep_return = 0.0;
        slot.ep_len = 0;
        slot.ep_terms.fill(0.0);
        slot.failure = None;
        p.has_final[i] = false;
        p.terminated[i] = false;
        p.truncated[i] = false;
        p.failed[i] = false;
        p.rewards[i] = 0.0;
    }
    p.terms.fill(0.0);
}

/// Steps every env of the part: the per-env algorithm of the module docs.
pub(crate) fn step_part<E: Env>(p: Part<'_, E>, c: &Ctx<'_>) {
    let (od, ad, nt) = (c.obs, c.act, c.terms);
    let pd = c.privileged.unwrap_or(0);
    let td = c.teacher.unwrap_or(0);
    for (i, slot) in p.slots.iter_mut().enumerate() {
        let Slot { env, action, .. } = slot;
        let a_row = &p.actions[i * ad..(i + 1) * ad];
        let act: &[f32] = match c.clip {
            Some(space) => {
                action.copy_from_slice(a_row);
                space.clip(action);
                action
            }
            None => a_row,
        };
        let obs = &mut p.obs[i * od..(i + 1) * od];
        let terms = &mut p.terms[i * nt..(i + 1) * nt];
        let privileged = &mut p.privileged[i * pd..(i + 1) * pd];
        terms.fill(0.0);
        let s = env.step_into(act, obs, terms);
        if c.privileged.is_some() {
            env.privileged_obs_into(privileged);
        }
        let teacher = &mut p.teacher[i * td..(i + 1) * td];
        read_teacher(env, c, teacher, &mut p.experts[i]);
        let amp = c.amp;
        let (amp_obs, amp_prev, amp_next) =
            (&mut p.amp_obs[i * amp..(i + 1) * amp], &mut p.amp_prev[i * amp..(i + 1) * amp], &mut p.amp_next[i * amp..(i + 1) * amp]);
        if amp > 0 {
            amp_prev.copy_from_slice(amp_obs);
            env.amp_obs_into(amp_next);
        }
        slot.ep_len += 1;

        let bad = |x: &[f32]| x.iter().position(|v| !v.is_finite());
        slot.failure = if s.failed {
            Some(Failure::Flagged)
        } else if !s.reward.is_finite() {
            Some(Failure::Reward(s.reward))
        } else if let Some(k) = bad(obs) {
            Some(Failure::Observation { index: k, value: obs[k] })
        } else if let Some(k) = bad(privileged) {
            Some(Failure::Privileged { index: k, value: privileged[k] })
        } else if let Some(k) = bad(teacher) {
            Some(Failure::Teacher { index: k, value: teacher[k] })
        } else if let Some(k) = bad(terms) {
            Some(Failure::Term { index: k, value: terms[k] })
        } else {
            bad(amp_next).map(|k| Failure::Amp { index: k, value: amp_next[k] })
        };
        let failed = slot.failure.is_some();
        let (reward, terminated, truncated) = if failed {
            terms.fill(0.0);
            (0.0, true, false)
        } else {
            let at_limit = c.limit.is_some_and(|l| slot.ep_len >= l);
            (s.reward, s.terminated, s.truncated || at_limit)
        };
        p.rewards[i] = reward;
        p.terminated[i] = terminated;
        p.truncated[i] = truncated;
        p.failed[i] = failed;
        slot.ep_return += reward as f64;
        for (acc, &t) in slot.ep_terms.iter_mut().zip(terms.iter()) {
            *acc += t as f64;
        }

        if failed {
            amp_next.fill(0.0);
        }
        amp_obs.copy_from_slice(amp_next);
        let ended = terminated || truncated;
        p.has_final[i] = ended;
        if ended {
            let final_obs = &mut p.final_obs[i * od..(i + 1) * od];
            let final_priv = &mut p.final_privileged[i * pd..(i + 1) * pd];
            if failed {
                final_obs.fill(0.0);
                final_priv.fill(0.0);
            } else {
                final_obs.copy_from_slice(obs);
                final_priv.copy_from_slice(privileged);
            }
            slot.done_return = std::mem::take(&mut slot.ep_return);
            slot.done_len = std::mem::take(&mut slot.ep_len);
            std::mem::swap(&mut slot.done_terms, &mut slot.ep_terms);
            slot.ep_terms.fill(0.0);

            slot.env.reset_into(None, obs);
            sanitize(obs);
            if c.privileged.is_some() {
                slot.env.privileged_obs_into(privileged);
                sanitize(privileged);
            }
            read_teacher(&slot.env, c, teacher, &mut p.experts[i]);
            sanitize(teacher);
            if amp > 0 {
                slot.env.amp_obs_into(amp_obs);
                sanitize(amp_obs);
            }
        }
    }
}
