//! Tests of the hierarchical baseline: the switch applies the chosen expert's action, the
//! one-hot labels, and a selector that learns to pick each terrain's expert.

use super::*;
use crate::algos::distill::{Distillation, StudentScratch, learn};
use crate::algos::{ActionKind, DistillConfig, PpoConfig, RunnerConfig, StudentConfig};
use crate::envs::VecEnv;
use crate::nets::rnn::RnnKind;
// the distillation tests' toy terrain: observation [flag, x1, x2], teacher observation x
use crate::algos::distill::tests::Terrain as Toy;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn experts(rnn: Option<RnnKind>) -> Arc<Vec<ActorCritic>> {
    let cfg =
        PpoConfig { actor_hidden_dims: vec![8], critic_hidden_dims: vec![8], rnn_type: rnn, rnn_hidden_dim: 4, ..PpoConfig::default() };
    let make = |seed| ActorCritic::new(2, None, ActionKind::Continuous(1), &cfg, &mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
    Arc::new(vec![make(1), make(2)])
}

#[test]
fn the_switch_applies_the_highest_scored_experts_action() {
    let ex = experts(None);
    let mut env = ExpertSwitch::new(Toy::new(), ex.clone()).unwrap();
    assert_eq!(env.action_space().dim(), 2);
    let mut obs = vec![0.0; 3];
    env.reset_into(Some(4), &mut obs);
    for (scores, k) in [([0.2f32, -1.0], 0usize), ([-3.0, 0.5], 1), ([1.0, 1.0], 0)] {
        let x = env.env.x;
        let mut want = [0.0f32];
        ex[k].act_deterministic(&x, 1, &mut [], &mut InferScratch::default(), &mut want).unwrap();
        env.step_into(&scores, &mut obs, &mut []);
        assert_eq!((env.last_choice, env.env.last_action), (k, want[0]), "scores {scores:?}");
    }
    assert_ne!(
        ex[0].actor_infer(&[0.3, -0.2], 1, &mut [], &mut InferScratch::default()).unwrap(),
        ex[1].actor_infer(&[0.3, -0.2], 1, &mut [], &mut InferScratch::default()).unwrap()
    );
    // a recurrent expert, or an env without a teacher observation, is refused
    let e = ExpertSwitch::new(Toy::new(), experts(Some(RnnKind::Gru))).err().expect("recurrent refused").to_string();
    assert!(e.contains("feed-forward"), "{e}");
    let e = ExpertSwitch::new(crate::envs::classic::Pendulum::new(), ex).err().expect("no teacher").to_string();
    assert!(e.contains("teacher observation"), "{e}");
}

#[test]
fn one_hot_labels_name_the_envs_expert() {
    let mut t = OneHotTeacher::new(3, 2);
    let mut out = vec![9.0; 6];
    t.act(2, &[0, 4], &[0.0; 4], &mut out).unwrap();
    assert_eq!(out, [0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
    assert!(t.act(3, &[0], &[0.0; 2], &mut out).is_err());
}

#[test]
fn a_selector_learns_to_pick_each_terrains_expert() {
    let n = 16;
    let ex = experts(None);
    let envs = (0..n).map(|_| ExpertSwitch::new(Toy::new(), ex.clone()).unwrap()).collect();
    let mut venv = VecEnv::new(envs, 3, 1).unwrap();
    let cfg = DistillConfig {
        num_steps_per_env: 8,
        num_mini_batches: 4,
        learning_rate: 3e-3,
        buffer_capacity: 2048,
        seed: 5,
        student: StudentConfig { student_hidden_dims: vec![32], ..StudentConfig::default() },
        ..DistillConfig::default()
    };
    let mut d = Distillation::new(cfg, 3, 2, n, 2).unwrap();
    let mut teacher = OneHotTeacher::new(2, 2);
    let correct = |d: &Distillation| {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let rows: Vec<f32> = (0..200).flat_map(|i| [(i % 2) as f32, rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0)]).collect();
        let y = d.student.infer(&rows, 200, &mut [], &mut StudentScratch::default()).unwrap().to_vec();
        y.chunks_exact(2).enumerate().filter(|(i, s)| argmax(s) == i % 2).count()
    };
    let before = correct(&d);
    let rc = RunnerConfig { max_iterations: Some(40), progress: false, save_interval: 1000, ..RunnerConfig::default() };
    learn(&mut d, &mut venv, &mut teacher, &rc).unwrap();
    let after = correct(&d);
    assert!(after >= 196, "the selector picks the terrain's expert on {after} of 200 states (before training: {before})");
}
