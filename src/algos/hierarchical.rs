//! The hierarchical baseline of parkour-multi-expert-distillation.md (its fig. 6): instead of
//! one student that imitates every expert, a **selector** reads the student's observation and
//! picks, at every step, which expert acts; the chosen expert acts from its own (privileged)
//! observation. The paper pre-trains such a selector "in the setup used for distillation by
//! adapting the desired output (one hot encoding)"; so does this module, with the pieces of
//! [`super::distill`]:
//!
//! - [`ExpertSwitch`] wraps an env: its actions are one score per expert, the highest score's
//!   expert acts (its deterministic action from the env's teacher observation);
//! - [`OneHotTeacher`] labels every state with the one-hot code of the env's expert
//!   ([`crate::envs::Env::expert_index`]);
//! - a [`super::Student`] with one output per expert, trained by [`super::Distillation`] on
//!   `ExpertSwitch` envs with that teacher, is the selector: DAgger on the states the
//!   hierarchical policy itself visits (the student acts through the switch, with the
//!   distillation's exploration noise on its scores).
//!
//! The experts must be feed-forward (a recurrent expert's memory would be lost whenever the
//! selector switches away from it).

use super::distill::Teacher;
use super::policy::{ActorCritic, InferScratch};
use crate::envs::{Env, Mirror, ObsTerm, Space, Step};
use crate::{Error, Result};
use std::sync::Arc;

/// The index of the highest score (the first among equals).
pub fn argmax(scores: &[f32]) -> usize {
    scores.iter().enumerate().fold(0, |b, (i, &v)| if v > scores[b] { i } else { b })
}

/// An env whose action is a score per expert: the expert with the highest score acts.
pub struct ExpertSwitch<E: Env> {
    pub env: E,
    experts: Arc<Vec<ActorCritic>>,
    teacher_obs: Vec<f32>,
    action: Vec<f32>,
    scratch: InferScratch,
    /// The expert chosen at the last step (`usize::MAX` before the first).
    pub last_choice: usize,
}

impl<E: Env> ExpertSwitch<E> {
    /// Errors unless `env` has a teacher observation of the experts' width, the experts are
    /// feed-forward with continuous actions of the env's width, and there is at least one.
    pub fn new(env: E, experts: Arc<Vec<ActorCritic>>) -> Result<Self> {
        let t = env.teacher_space().ok_or_else(|| Error::invalid("ExpertSwitch::new", "the env has no teacher observation"))?.dim();
        let a = env.action_space().dim();
        if experts.is_empty() {
            return Err(Error::invalid("ExpertSwitch::new", "no experts given"));
        }
        for (k, e) in experts.iter().enumerate() {
            if e.obs_dim != t || e.action != super::ActionKind::Continuous(a) || e.is_recurrent() {
                return Err(Error::invalid(
                    "ExpertSwitch::new",
                    format!(
                        "expert {k} reads {} values and outputs {:?} (recurrent: {}); the env's teacher observation has {t} values, its action {a} (feed-forward needed)",
                        e.obs_dim,
                        e.action,
                        e.is_recurrent()
                    ),
                ));
            }
        }
        Ok(ExpertSwitch {
            env,
            experts,
            teacher_obs: vec![0.0; t],
            action: vec![0.0; a],
            scratch: InferScratch::default(),
            last_choice: usize::MAX,
        })
    }

    /// The action expert `k` takes in the env's current state, into `out` (the env's width).
    pub fn expert_action(&mut self, k: usize, out: &mut [f32]) -> Result<()> {
        self.env.teacher_obs_into(&mut self.teacher_obs);
        let e = self.experts.get(k).ok_or_else(|| Error::invalid("ExpertSwitch", format!("no expert {k}")))?;
        e.act_deterministic(&self.teacher_obs, 1, &mut [], &mut self.scratch, out)
    }
}

impl<E: Env> Env for ExpertSwitch<E> {
    fn observation_space(&self) -> Space {
        self.env.observation_space()
    }
    /// One unbounded score per expert.
    fn action_space(&self) -> Space {
        Space::uniform(self.experts.len(), -f32::INFINITY, f32::INFINITY)
    }
    fn privileged_space(&self) -> Option<Space> {
        self.env.privileged_space()
    }
    fn reward_terms(&self) -> &[&'static str] {
        self.env.reward_terms()
    }
    fn max_episode_steps(&self) -> Option<usize> {
        self.env.max_episode_steps()
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.last_choice = usize::MAX;
        self.env.reset_into(seed, obs)
    }
    /// The chosen expert's action on the wrapped env. Should the expert fail (it cannot once
    /// built, short of a non-finite input), the step is reported `failed`, which ends the
    /// episode like a blown-up simulation.
    fn step_into(&mut self, action: &[f32], obs: &mut [f32], terms: &mut [f32]) -> Step {
        let k = argmax(action);
        self.last_choice = k;
        let mut a = std::mem::take(&mut self.action);
        let r = self.expert_action(k, &mut a);
        let s = match r {
            Ok(()) => self.env.step_into(&a, obs, terms),
            Err(_) => Step { reward: 0.0, terminated: true, truncated: false, failed: true },
        };
        self.action = a;
        s
    }
    fn privileged_obs_into(&self, out: &mut [f32]) {
        self.env.privileged_obs_into(out)
    }
    fn teacher_space(&self) -> Option<Space> {
        self.env.teacher_space()
    }
    fn teacher_obs_into(&self, out: &mut [f32]) {
        self.env.teacher_obs_into(out)
    }
    fn expert_index(&self) -> Option<usize> {
        self.env.expert_index()
    }
    fn metric_names(&self) -> &[&'static str] {
        self.env.metric_names()
    }
    fn metrics_into(&self, out: &mut [f32]) {
        self.env.metrics_into(out)
    }
    fn observation_terms(&self) -> Vec<ObsTerm> {
        self.env.observation_terms()
    }
    fn mirror(&self) -> Result<Mirror> {
        Err(Error::Unsupported("an expert switch has no mirror of its scores".into()))
    }
    fn control_dt(&self) -> Option<f64> {
        self.env.control_dt()
    }
    fn save_state(&self) -> Result<Option<Vec<u8>>> {
        self.env.save_state()
    }
    fn load_state(&mut self, state: &[u8]) -> Result<()> {
        self.env.load_state(state)
    }
}

/// The selector's labels: row `i` is the one-hot code of env `i`'s expert.
pub struct OneHotTeacher {
    experts: usize,
    obs_dim: usize,
}

impl OneHotTeacher {
    /// For `experts` experts and teacher observations of `obs_dim` values (read by nobody).
    pub fn new(experts: usize, obs_dim: usize) -> Self {
        OneHotTeacher { experts, obs_dim }
    }
}

impl Teacher for OneHotTeacher {
    fn num_experts(&self) -> usize {
        self.experts
    }
    fn obs_dim(&self) -> usize {
        self.obs_dim
    }
    fn action_dim(&self) -> usize {
        self.experts
    }
    fn act(&mut self, expert: usize, envs: &[usize], _teacher_obs: &[f32], out: &mut [f32]) -> Result<()> {
        if expert >= self.experts {
            return Err(Error::invalid("OneHotTeacher::act", format!("no expert {expert} of {}", self.experts)));
        }
        for row in out.chunks_exact_mut(self.experts).take(envs.len()) {
            row.fill(0.0);
            row[expert] = 1.0;
        }
        Ok(())
    }
}

#[cfg(test)]
#[path = "hierarchical_tests.rs"]
mod tests;
