//! Recording the states a policy visits, labelled by gait phase: the data a feature
//! importance analysis runs on (`algos::importance`).
//!
//! [`record_states`] steps a batch of envs under a batched policy and keeps every observation
//! row the policy saw together with the gait phase of the state it was taken in
//! ([`gait_phase`]: stance, flight, a swing set, or a transition step). The result,
//! [`Samples`], is plain data and knows nothing of policies or analyses.

use super::{LeggedConfig, LeggedEnv, Task};
use crate::envs::{Env, derive_seed};
use crate::{Error, Result};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Observation rows with a phase label per row.
///
/// `obs` is row-major `[rows × dim]`; `phase[r]` indexes `phase_names` for row `r`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Samples {
    /// The observation rows, `[rows × dim]`.
    pub obs: Vec<f32>,
    /// Values per row.
    pub dim: usize,
    /// Phase index of every row (into `phase_names`).
    pub phase: Vec<usize>,
    /// Phase names, in the order they were first seen.
    pub phase_names: Vec<String>,
}

impl Samples {
    /// Empty samples of `dim` values per row.
    pub fn new(dim: usize) -> Self {
        Samples { dim, ..Samples::default() }
    }

    /// Number of rows (`phase.len()`).
    pub fn rows(&self) -> usize {
        self.phase.len()
    }

    /// Row `r` (`dim` values); panics when `r ≥ rows()`.
    pub fn row(&self, r: usize) -> &[f32] {
        &self.obs[r * self.dim..(r + 1) * self.dim]
    }

    /// Appends one row labelled `phase`; a phase name not yet seen gets the next index.
    /// `row` must hold `dim` values.
    pub fn push(&mut self, row: &[f32], phase: &str) {
        debug_assert_eq!(row.len(), self.dim);
        let k = match self.phase_names.iter().position(|p| p == phase) {
            Some(k) => k,
            None => {
                self.phase_names.push(phase.to_string());
                self.phase_names.len() - 1
            }
        };
        self.obs.extend_from_slice(row);
        self.phase.push(k);
    }

    /// Rows per phase, in `phase_names` order.
    pub fn phase_counts(&self) -> Vec<usize> {
        let mut n = vec![0; self.phase_names.len()];
        for &p in &self.phase {
            if let Some(c) = n.get_mut(p) {
                *c += 1;
            }
        }
        n
    }

    /// Checks that the shapes agree: `obs.len() = rows·dim`, every phase index names a phase.
    pub fn validate(&self) -> Result<()> {
        if self.obs.len() != self.rows() * self.dim {
            return Err(Error::invalid(
                "Samples",
                format!("{} observation values for {} rows of {} values", self.obs.len(), self.rows(), self.dim),
            ));
        }
        if let Some(r) = self.phase.iter().position(|&p| p >= self.phase_names.len()) {
            return Err(Error::invalid(
                "Samples",
                format!("row {r} has phase index {} but there are {} phase names", self.phase[r], self.phase_names.len()),
            ));
        }
        Ok(())
    }
}

/// The gait phase of a state from the foot contacts of the step before it (`prev`) and of the
/// state itself (`now`), one flag per foot, with the feet's names in `feet`:
/// - `"transition"`: some foot touched down or lifted off in this step (`prev ≠ now`);
/// - `"stance"`: every foot is down (also when the robot has no feet);
/// - `"flight"`: no foot is down;
/// - `"swing:<feet>"`: the feet in the air, in foot order, joined by `+`
///   (`swing:FR_foot+RL_foot`).
///
/// `prev`, `now` and `feet` have one entry per foot.
pub fn gait_phase(prev: &[bool], now: &[bool], feet: &[String]) -> String {
    if prev != now {
        return "transition".into();
    }
    if now.iter().all(|&c| c) {
        return "stance".into();
    }
    if now.iter().all(|&c| !c) {
        return "flight".into();
    }
    let air: Vec<&str> = now.iter().zip(feet).filter(|(c, _)| !**c).map(|(_, f)| f.as_str()).collect();
    format!("swing:{}", air.join("+"))
}

/// The robot's foot link names, in foot order (the order of `LeggedCore::contacts`).
pub fn foot_names<T: Task>(env: &LeggedEnv<T>) -> Vec<String> {
    let robot = env.sim().robot();
    robot.feet.iter().map(|&l| robot.tree.links[l].clone()).collect()
}

/// Runs `envs` envs of `cfg` for `steps` policy steps under `policy` and records what the
/// policy saw.
///
/// Env `i` is `LeggedEnv::<T>::with_index(cfg, i)`, reset with `derive_seed(seed, i)`. At every
/// step each env's current observation row is recorded with the gait phase of its state
/// ([`gait_phase`] of the contacts after the previous step and after the current one; the
/// first state of an episode is never a transition). Then `policy(obs [envs × obs_dim],
/// actions [envs × act_dim])` is called once on all envs and they step in parallel, each on
/// its own, so the samples do not depend on the thread count. An env whose episode ends
/// (termination, time-out or simulation failure) is reset with
/// `derive_seed(seed, envs·(t + 1) + i)` after step `t`.
///
/// The result holds `envs · steps` rows, step-major (`row = t·envs + i`); phase names are
/// numbered in the order they first appear in that row order.
pub fn record_states<T: Task>(
    cfg: &LeggedConfig<T::Params>,
    envs: usize,
    steps: usize,
    seed: u64,
    mut policy: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
) -> Result<Samples> {
    if envs == 0 {
        return Err(Error::invalid("record_states", "envs must be at least 1"));
    }
    let mut list = Vec::with_capacity(envs);
    let mut obs = Vec::new();
    for i in 0..envs {
        let mut e = LeggedEnv::<T>::with_index(cfg.clone(), i)?;
        obs.extend(e.reset(Some(derive_seed(seed, i as u64))));
        list.push(e);
    }
    let (od, ad, nt) = (list[0].observation_space().dim(), list[0].action_space().dim(), list[0].reward_terms().len());
    let feet = foot_names(&list[0]);
    let mut prev: Vec<Vec<bool>> = list.iter().map(|e| e.core().contacts.clone()).collect();
    let mut out = Samples::new(od);
    out.obs.reserve(envs * steps * od);
    out.phase.reserve(envs * steps);
    let mut actions = vec![0.0f32; envs * ad];
    for t in 0..steps {
        for (i, e) in list.iter().enumerate() {
            let now = &e.core().contacts;
            out.push(&obs[i * od..(i + 1) * od], &gait_phase(&prev[i], now, &feet));
            prev[i].clone_from(now);
        }
        policy(&obs, &mut actions)?;
        if let Some(k) = actions.iter().position(|a| !a.is_finite()) {
            return Err(Error::NonFinite { origin: format!("record_states: action {} of env {} at step {t}", k % ad, k / ad) });
        }
        let ended: Vec<bool> = list
            .par_iter_mut()
            .zip(obs.par_chunks_mut(od))
            .zip(actions.par_chunks(ad))
            .map(|((e, o), a)| {
                let mut terms = vec![0.0f32; nt];
                let st = e.step_into(a, o, &mut terms);
                st.terminated || st.truncated || st.failed
            })
            .collect();
        for (i, _) in ended.iter().enumerate().filter(|(_, d)| **d) {
            let e = &mut list[i];
            e.reset_into(Some(derive_seed(seed, (envs * (t + 1) + i) as u64)), &mut obs[i * od..(i + 1) * od]);
            prev[i].clone_from(&e.core().contacts);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::tasks::walk::Walk;

    fn names(n: &[&str]) -> Vec<String> {
        n.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn record_phase_names() {
        let feet = names(&["FR_foot", "FL_foot", "RR_foot", "RL_foot"]);
        let all = [true; 4];
        assert_eq!(gait_phase(&all, &all, &feet), "stance");
        assert_eq!(gait_phase(&[false; 4], &[false; 4], &feet), "flight");
        let trot = [false, true, true, false];
        assert_eq!(gait_phase(&trot, &trot, &feet), "swing:FR_foot+RL_foot");
        assert_eq!(gait_phase(&all, &trot, &feet), "transition");
        assert_eq!(gait_phase(&[], &[], &[]), "stance");
    }

    #[test]
    fn record_samples_push_and_validate() {
        let mut s = Samples::new(2);
        s.push(&[1.0, 2.0], "stance");
        s.push(&[3.0, 4.0], "flight");
        s.push(&[5.0, 6.0], "stance");
        assert_eq!(s.rows(), 3);
        assert_eq!(s.row(2), &[5.0, 6.0]);
        assert_eq!(s.phase, vec![0, 1, 0]);
        assert_eq!(s.phase_counts(), vec![2, 1]);
        assert!(s.validate().is_ok());
        s.phase.push(7);
        assert!(s.validate().is_err());
    }

    #[test]
    fn record_walk_zero_action_stands() {
        let cfg = Walk::default_config();
        let (envs, steps) = (3, 40);
        let probe = LeggedEnv::<Walk>::new(cfg.clone()).unwrap();
        let (od, ad) = (probe.observation_space().dim(), probe.action_space().dim());
        let mut calls = 0;
        let s = record_states::<Walk>(&cfg, envs, steps, 5, |obs, act| {
            calls += 1;
            assert_eq!((obs.len(), act.len()), (envs * od, envs * ad));
            act.fill(0.0);
            Ok(())
        })
        .unwrap();
        assert_eq!(calls, steps);
        assert_eq!(s.rows(), envs * steps);
        assert_eq!(s.dim, od);
        assert_eq!(s.obs.len(), envs * steps * od);
        s.validate().unwrap();
        let counts = s.phase_counts();
        let stance = s.phase_names.iter().position(|p| p == "stance").expect("a stance phase");
        assert!(
            counts[stance] * 10 >= s.rows() * 8,
            "standing still should be mostly stance: {:?}",
            s.phase_names.iter().zip(&counts).collect::<Vec<_>>()
        );
        // the same seed records the same rows
        let again = record_states::<Walk>(&cfg, envs, steps, 5, |_, act| {
            act.fill(0.0);
            Ok(())
        })
        .unwrap();
        assert_eq!(again, s);
    }
}
