//! Tests of `check_env`: the references pass, and each deliberately broken env fails with a
//! message that names the broken rule and the step.

use super::*;
use crate::envs::classic::{CartPole, Pendulum};
use crate::envs::env::Step;
use std::sync::atomic::{AtomicU64, Ordering};

/// Ways to break the `Env` contract, each applied on top of a `Pendulum`.
#[derive(Clone, Copy, PartialEq, Debug)]
enum Bug {
    None,
    /// Declares 3 observation entries, writes only 2.
    ShortObs,
    /// Declares 2 observation entries, writes 3 (the slice copy panics).
    LongObs,
    /// Ignores the seed: every reset draws from a process-wide counter.
    GlobalRng,
    /// Reports a reward that is twice the sum of its terms.
    RewardNotSum,
    /// Truncates at step 10 while declaring a limit of 200.
    EarlyTruncation,
    /// Never truncates although it declares a limit.
    NoTruncation,
    /// Emits NaN in the observation at episode step 5.
    NanAt5,
    /// Observation velocity bound declared as ±0.5, far less than the dynamics reach.
    TightBounds,
    /// Sets `failed` at episode step 3.
    Failed,
}

static COUNTER: AtomicU64 = AtomicU64::new(1);

struct Broken {
    inner: Pendulum,
    bug: Bug,
    t: usize,
}

impl Broken {
    fn new(bug: Bug) -> Self {
        Broken { inner: Pendulum::new(), bug, t: 0 }
    }
}

impl Env for Broken {
    fn observation_space(&self) -> Space {
        match self.bug {
            Bug::LongObs => Space::uniform(2, -8.0, 8.0),
            Bug::TightBounds => Space::Box { low: vec![-1.0, -1.0, -0.5], high: vec![1.0, 1.0, 0.5] },
            _ => self.inner.observation_space(),
        }
    }
    fn action_space(&self) -> Space {
        self.inner.action_space()
    }
    fn reward_terms(&self) -> &[&'static str] {
        self.inner.reward_terms()
    }
    fn max_episode_steps(&self) -> Option<usize> {
        self.inner.max_episode_steps()
    }
    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        self.t = 0;
        let seed = match self.bug {
            Bug::GlobalRng => Some(COUNTER.fetch_add(1, Ordering::Relaxed)),
            _ => seed,
        };
        let mut o = [0.0; 3];
        self.inner.reset_into(seed, &mut o);
        self.write(&o, obs);
    }
    fn step_into(&mut self, action: &[f32], obs: &mut [f32], terms: &mut [f32]) -> Step {
        self.t += 1;
        let mut o = [0.0; 3];
        let mut s = self.inner.step_into(action, &mut o, terms);
        match self.bug {
            Bug::RewardNotSum => s.reward *= 2.0,
            Bug::EarlyTruncation => s.truncated = self.t == 10,
            Bug::NoTruncation => s.truncated = false,
            Bug::NanAt5 if self.t == 5 => o[0] = f32::NAN,
            Bug::Failed if self.t == 3 => s.failed = true,
            _ => {}
        }
        self.write(&o, obs);
        s
    }
}

impl Broken {
    fn write(&self, o: &[f32; 3], obs: &mut [f32]) {
        match self.bug {
            Bug::ShortObs => obs[..2].copy_from_slice(&o[..2]),
            _ => obs.copy_from_slice(o),
        }
    }
}

fn report(bug: Bug) -> CheckReport {
    check_env_with(&mut Broken::new(bug), &CheckOptions::default())
}

/// Asserts that the report has a failure of `kind` whose message contains every needle.
fn assert_fails(rep: &CheckReport, kind: &str, needles: &[&str]) {
    let tag = format!("[{kind}]");
    let hit = rep.failures.iter().find(|m| m.starts_with(&tag));
    let Some(msg) = hit else { panic!("no {tag} failure in: {rep}") };
    for n in needles {
        assert!(msg.contains(n), "`{n}` missing from: {msg}");
    }
}

#[test]
fn references_pass() {
    assert!(report(Bug::None).is_ok(), "{}", report(Bug::None));
    check_env(&mut CartPole::new()).unwrap();
    check_env(&mut Pendulum::new().with_max_episode_steps(None)).unwrap();
    let mut boxed: Box<dyn Env> = Box::new(CartPole::new());
    check_env(&mut boxed).unwrap();
}

#[test]
fn short_observation_is_reported() {
    let rep = report(Bug::ShortObs);
    assert_fails(&rep, "observation", &["reset(Some(12345))", "[2] = NaN", "not written"]);
    // The allocating session sees the zero-initialised entry, so the two sessions differ.
    assert_fails(&rep, "determinism", &["observation"]);
}

#[test]
fn long_observation_panic_is_caught() {
    let rep = report(Bug::LongObs);
    assert_fails(&rep, "panic", &["reset(Some(12345))", "panicked"]);
}

#[test]
fn unseeded_reset_is_reported() {
    let rep = report(Bug::GlobalRng);
    assert_fails(&rep, "determinism", &["reset(Some(12345))", "non-deterministic"]);
}

#[test]
fn reward_not_sum_of_terms_is_reported() {
    let rep = report(Bug::RewardNotSum);
    assert_fails(&rep, "reward-sum", &["step 1 ", "!= sum of terms", "angle="]);
}

#[test]
fn early_truncation_is_reported() {
    let rep = report(Bug::EarlyTruncation);
    assert_fails(&rep, "truncation", &["step 10 ", "truncated after 10 steps", "limit is 200"]);
}

#[test]
fn missing_truncation_is_reported() {
    let rep = report(Bug::NoTruncation);
    assert_fails(&rep, "truncation", &["step 200 ", "reached the time limit 200"]);
}

#[test]
fn nan_observation_is_reported() {
    let rep = report(Bug::NanAt5);
    assert_fails(&rep, "observation", &["step 5 ", "[0] = NaN"]);
    let err = check_env(&mut Broken::new(Bug::NanAt5)).unwrap_err().to_string();
    assert!(err.contains("check_env") && err.contains("[0] = NaN"), "{err}");
}

#[test]
fn out_of_bounds_observation_is_reported() {
    let rep = report(Bug::TightBounds);
    assert_fails(&rep, "observation", &["outside [-0.5, 0.5]"]);
}

#[test]
fn failed_flag_is_reported() {
    let rep = report(Bug::Failed);
    assert_fails(&rep, "failed", &["step 3 ", "`failed`"]);
}

#[test]
fn malformed_spaces_are_reported() {
    struct BadSpace;
    impl Env for BadSpace {
        fn observation_space(&self) -> Space {
            Space::Box { low: vec![1.0], high: vec![0.0] }
        }
        fn action_space(&self) -> Space {
            Space::Discrete(0)
        }
        fn reward_terms(&self) -> &[&'static str] {
            &["a", "a"]
        }
        fn max_episode_steps(&self) -> Option<usize> {
            Some(0)
        }
        fn reset_into(&mut self, _: Option<u64>, obs: &mut [f32]) {
            obs.fill(0.5);
        }
        fn step_into(&mut self, _: &[f32], obs: &mut [f32], t: &mut [f32]) -> Step {
            obs.fill(0.5);
            t.fill(0.0);
            Step::default()
        }
    }
    let rep = check_env_with(&mut BadSpace, &CheckOptions::default());
    assert_fails(&rep, "observation space", &["low 1 > high 0"]);
    assert_fails(&rep, "action space", &["Discrete(0)"]);
    assert_fails(&rep, "terms", &["`a` is listed twice"]);
    assert_fails(&rep, "limit", &["Some(0)"]);
}
