//! Tests of the shared legged env (task-independent behaviour, through the walk task).

use crate::envs::Env;
use crate::envs::tasks::walk::{WalkConfig, WalkEnv};

#[test]
fn action_history_holds_the_last_k_actions_most_recent_first() {
    let cfg = WalkConfig { action_history: 3, observation_noise: false, ..WalkConfig::default() };
    let mut env = WalkEnv::new(cfg).unwrap();
    assert_eq!(env.observation_space().dim(), 12 + 24 + 36);
    env.reset(Some(0));
    let mut last = Vec::new();
    for k in 0..4 {
        let a = vec![0.1 * (k + 1) as f32; 12];
        last = env.step(&a).obs;
    }
    let h = &last[36..72];
    assert!(h[..12].iter().all(|&x| (x - 0.4).abs() < 1e-6), "{h:?}");
    assert!(h[12..24].iter().all(|&x| (x - 0.3).abs() < 1e-6));
    assert!(h[24..].iter().all(|&x| (x - 0.2).abs() < 1e-6));
}

#[test]
fn a_zero_action_history_is_an_error_naming_the_field() {
    let cfg = WalkConfig { action_history: 0, ..WalkConfig::default() };
    let e = WalkEnv::new(cfg).err().expect("must be rejected").to_string();
    assert!(e.contains("action_history"), "{e}");
}
