//! Tests of the exporter, the card and the native [`Policy`] (the ONNX runtime check with
//! tract is `tests/onnx_export.rs`).

use super::*;
use crate::algos::{ActionKind, ActorCritic, InferScratch, PpoConfig, Runner, TrainConfig};
use crate::envs::Env;
use crate::envs::classic::CartPole;
use crate::envs::legged::Task;
use crate::envs::tasks::walk::{Walk, WalkEnv};
use crate::nets::Activation;
use crate::nets::rnn::RnnKind;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::path::Path;

/// An actor–critic of each supported shape, with normalizer statistics that are not the
/// identity (so that a normalizer left out of the export would show).
pub(crate) fn actor(rnn: Option<RnnKind>, normalizer: bool, action: ActionKind, seed: u64) -> ActorCritic {
    let cfg = PpoConfig {
        actor_hidden_dims: vec![32, 16],
        critic_hidden_dims: vec![8],
        activation: Activation::Elu,
        empirical_normalization: normalizer,
        rnn_type: rnn,
        rnn_hidden_dim: 12,
        rnn_num_layers: 2,
        ..PpoConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ac = ActorCritic::new(7, Some(9), action, &cfg, &mut rng).unwrap();
    let batch: Vec<f32> = (0..7 * 64).map(|i| rng.random_range(-2.0..2.0) * (1 + i % 7) as f32 + (i % 7) as f32).collect();
    ac.update_normalizers(&batch, None).unwrap();
    ac
}

fn random_obs(rng: &mut ChaCha8Rng, n: usize) -> Vec<f32> {
    (0..n).map(|i| rng.random_range(-3.0..3.0) * (1 + i % 7) as f32).collect()
}

const KINDS: [(Option<RnnKind>, bool, ActionKind); 6] = [
    (None, false, ActionKind::Continuous(3)),
    (None, true, ActionKind::Continuous(3)),
    (Some(RnnKind::Lstm), true, ActionKind::Continuous(3)),
    (Some(RnnKind::Gru), false, ActionKind::Continuous(3)),
    (Some(RnnKind::Gru), true, ActionKind::Continuous(3)),
    (None, true, ActionKind::Discrete(4)),
];

/// The native policy, from the actor–critic and from its ONNX bytes, acts exactly as the
/// training-side deterministic action, over 50 steps of carried recurrent state.
#[test]
fn native_policy_equals_the_actor_critic_and_its_onnx() {
    for (k, &(rnn, norm, action)) in KINDS.iter().enumerate() {
        let ac = actor(rnn, norm, action, k as u64);
        let bytes = actor_to_onnx(&ac, &[]).unwrap();
        let mut native = Policy::from_actor_critic(&ac).unwrap();
        let mut from_onnx = Policy::from_onnx_bytes(&bytes, Path::new("mem.onnx")).unwrap();
        assert_eq!(native.state_dim(), ac.state_dims().0);
        let mut state = vec![0.0; ac.state_dims().0];
        let mut s = InferScratch::default();
        let mut rng = ChaCha8Rng::seed_from_u64(99);
        let (mut a, mut b, mut c) = (vec![0.0; action.env_dim()], vec![0.0; action.env_dim()], vec![0.0; action.env_dim()]);
        for step in 0..50 {
            let obs = random_obs(&mut rng, 7);
            ac.act_deterministic(&obs, 1, &mut state, &mut s, &mut a).unwrap();
            native.act(&obs, &mut b).unwrap();
            from_onnx.act(&obs, &mut c).unwrap();
            for i in 0..a.len() {
                assert!((a[i] - b[i]).abs() <= 1e-5 * (1.0 + a[i].abs()), "case {k} step {step}: {a:?} vs native {b:?}");
                assert_eq!(b[i].to_bits(), c[i].to_bits(), "case {k} step {step}: ONNX weights read back differ");
            }
            for (x, y) in state.iter().zip(native.state()) {
                assert!((x - y).abs() <= 1e-5, "case {k} step {step}: state drifts");
            }
        }
        native.reset();
        assert!(native.state().iter().all(|&v| v == 0.0));
    }
}

#[test]
fn act_rejects_wrong_widths_and_non_finite_observations() {
    let mut p = Policy::from_actor_critic(&actor(None, true, ActionKind::Continuous(3), 0)).unwrap();
    let mut a = vec![0.0; 3];
    assert!(matches!(p.act(&[0.0; 6], &mut a), Err(Error::Shape { .. })));
    assert!(matches!(p.act(&[0.0; 7], &mut [0.0; 2]), Err(Error::Shape { .. })));
    let mut obs = [0.0; 7];
    obs[4] = f32::NAN;
    let e = p.act(&obs, &mut a).unwrap_err().to_string();
    assert!(e.contains("[4]"), "{e}");
}

/// A checkpoint written by the runner comes back as the same actor (weights, normalizer,
/// action kind), without an env.
#[test]
fn actor_critic_from_a_runner_checkpoint() {
    let mut c = TrainConfig::default();
    c.runner.num_envs = 4;
    c.runner.progress = false;
    c.ppo.num_steps_per_env = 8;
    c.ppo.actor_hidden_dims = vec![16];
    c.ppo.critic_hidden_dims = vec![16];
    c.ppo.empirical_normalization = true;
    let mut r = Runner::new(c, |_| CartPole::new()).unwrap();
    r.iterate(std::time::Instant::now()).unwrap();
    let dir = std::env::temp_dir().join(format!("lrl_deploy_ck_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("model.safetensors");
    r.save(&path).unwrap();
    let back = ActorCritic::from_checkpoint(&crate::nets::Checkpoint::load(&path).unwrap()).unwrap();
    assert_eq!(back.action, ActionKind::Discrete(2));
    let mut p = Policy::load(&path).unwrap();
    let mut q = Policy::from_actor_critic(&r.ppo.policy).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..20 {
        let obs = random_obs(&mut rng, 4);
        let (mut a, mut b) = ([0.0], [0.0]);
        p.act(&obs, &mut a).unwrap();
        q.act(&obs, &mut b).unwrap();
        assert_eq!(a, b);
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// The default walk env and an untrained Go2 walk actor–critic for it.
fn walk_env_and_actor() -> (WalkEnv, ActorCritic) {
    let env = WalkEnv::new(<Walk as Task>::default_config()).unwrap();
    let critic = env.privileged_space().unwrap().dim();
    let ac =
        ActorCritic::new(48, Some(critic), ActionKind::Continuous(12), &PpoConfig::default(), &mut ChaCha8Rng::seed_from_u64(0)).unwrap();
    (env, ac)
}

#[test]
fn walk_card_describes_the_observation_and_the_robot() {
    let (env, ac) = walk_env_and_actor();
    let card = PolicyCard::for_legged(&env, &ac).unwrap();
    let names: Vec<&str> = card.observation.terms.iter().map(|t| t.name.as_str()).collect();
    assert_eq!(
        names,
        ["base_lin_vel", "base_ang_vel", "projected_gravity", "velocity_commands", "joint_pos_rel", "joint_vel", "last_action"]
    );
    assert_eq!(card.observation.terms[3].scale, [2.0, 2.0, 0.25]);
    assert_eq!(card.observation.dim, 48);
    let r = card.robot.as_ref().unwrap();
    assert_eq!(r.joint_names.len(), 12);
    assert_eq!(r.joint_names[0], "FR_hip_joint");
    assert_eq!(r.default_joint_pos[1], 0.8);
    assert_eq!(r.torque_limits[2], 45.4);
    assert!((r.mass - 15.0).abs() < 1.0, "mass {}", r.mass);
    assert!(r.spawn_height > 0.2 && r.spawn_height < 0.45, "{}", r.spawn_height);
    assert_eq!(card.action.kind, "joint_position_offset");
    assert_eq!(card.action.scale, 0.25);
    let ctl = card.control.as_ref().unwrap();
    assert_eq!((ctl.sim_dt, ctl.decimation), (0.005, 4));
    assert_eq!(card.episode.as_ref().unwrap().length_s, 20.0);
    assert!(card.io.state_in.is_none());

    // round trip through a file, and through the ONNX export
    let dir = std::env::temp_dir().join(format!("lrl_deploy_card_{}", std::process::id()));
    let (onnx_path, card_path) = export(&ac, &card, &dir).unwrap();
    assert_eq!(PolicyCard::load(&card_path).unwrap(), card);
    let file = read_actor(&std::fs::read(&onnx_path).unwrap(), &onnx_path).unwrap();
    assert_eq!(PolicyCard::from_json(&file.metadata[CARD_KEY], &onnx_path).unwrap(), card);
    assert_eq!(file.metadata["legged_rl.task"], "walk");
    std::fs::remove_dir_all(&dir).ok();

    // the card of a recurrent actor names the state tensors
    let cfg = PpoConfig { rnn_type: Some(RnnKind::Lstm), rnn_hidden_dim: 8, ..PpoConfig::default() };
    let ac = ActorCritic::new(
        48,
        Some(env.privileged_space().unwrap().dim()),
        ActionKind::Continuous(12),
        &cfg,
        &mut ChaCha8Rng::seed_from_u64(0),
    )
    .unwrap();
    let card = PolicyCard::for_legged(&env, &ac).unwrap();
    assert_eq!((card.io.state_in.as_deref(), card.io.state_dim), (Some("state_in"), 16));
}

#[test]
fn classic_card_has_no_robot() {
    let env = CartPole::new();
    let ac = ActorCritic::new(4, None, ActionKind::Discrete(2), &PpoConfig::default(), &mut ChaCha8Rng::seed_from_u64(0)).unwrap();
    let card = PolicyCard::for_env("cartpole", &env, &ac).unwrap();
    assert!(card.robot.is_none() && card.control.is_none());
    assert_eq!((card.action.kind.as_str(), card.action.dim), ("discrete_index", 1));
    assert_eq!(card.observation.terms.len(), 1);
    let back = PolicyCard::from_json(&serde_json::to_string(&card).unwrap(), Path::new("c.json")).unwrap();
    assert_eq!(back, card);
    // a card that does not match the actor is refused at export
    let other = actor(None, false, ActionKind::Continuous(3), 0);
    let e = export(&other, &card, &std::env::temp_dir().join("lrl_never")).unwrap_err().to_string();
    assert!(e.contains("observation.dim"), "{e}");
}

#[test]
fn malformed_cards_are_errors_naming_the_field() {
    let (env, ac) = walk_env_and_actor();
    let card = PolicyCard::for_legged(&env, &ac).unwrap();
    let good: serde_json::Value = serde_json::to_value(&card).unwrap();
    let p = Path::new("bad.json");
    let check = |v: serde_json::Value, needle: &str| {
        let e = PolicyCard::from_json(&v.to_string(), p).unwrap_err().to_string();
        assert!(e.contains("bad.json") && e.contains(needle), "expected {needle:?} in: {e}");
    };
    let mut v = good.clone();
    v.as_object_mut().unwrap().remove("io");
    check(v, "io");
    let mut v = good.clone();
    v["version"] = 7.into();
    check(v, "version");
    let mut v = good.clone();
    v["observation"]["terms"][2]["start"] = 7.into();
    check(v, "observation.terms[2].start");
    let mut v = good.clone();
    v["observation"]["terms"][1]["scale"] = serde_json::json!([1.0]);
    check(v, "observation.terms[1]");
    let mut v = good.clone();
    v["robot"]["kp"] = serde_json::json!([25.0]);
    check(v, "robot.kp");
    let mut v = good.clone();
    v["action"]["kind"] = "torque".into();
    check(v, "action.kind");
    let mut v = good.clone();
    v["robot"]["mass"] = "heavy".into();
    check(v, "line 1");
    let e = PolicyCard::from_json("{\"format\": ", p).unwrap_err().to_string();
    assert!(e.contains("line 1"), "{e}");
}

#[test]
fn malformed_onnx_files_are_errors_not_panics() {
    let p = Path::new("bad.onnx");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for len in [0usize, 1, 7, 64, 1000] {
        let bytes: Vec<u8> = (0..len).map(|_| rng.random()).collect();
        let _ = Policy::from_onnx_bytes(&bytes, p); // never panics; an empty file decodes to an empty model
        if len == 0 {
            let e = Policy::from_onnx_bytes(&bytes, p).unwrap_err().to_string();
            assert!(e.contains("bad.onnx") && e.contains("graph"), "{e}");
        }
    }
    let ac = actor(Some(RnnKind::Lstm), true, ActionKind::Continuous(3), 0);
    let bytes = actor_to_onnx(&ac, &[]).unwrap();
    // truncated
    let e = Policy::from_onnx_bytes(&bytes[..bytes.len() / 2], p).unwrap_err().to_string();
    assert!(e.contains("bad.onnx"), "{e}");
    // another exporter's file: no architecture record
    use prost::Message;
    let mut m = onnx::ModelProto::decode(&bytes[..]).unwrap();
    let props = std::mem::take(&mut m.metadata_props);
    let e = Policy::from_onnx_bytes(&m.encode_to_vec(), p).unwrap_err().to_string();
    assert!(e.contains(onnx::ARCH_KEY), "{e}");
    // an initializer of the wrong shape, one that is missing
    m.metadata_props = props;
    let g = m.graph.as_mut().unwrap();
    let i = g.initializer.iter().position(|t| t.name == "actor.layers.1.weight").unwrap();
    g.initializer[i].dims = vec![3, 16];
    let e = Policy::from_onnx_bytes(&m.encode_to_vec(), p).unwrap_err().to_string();
    assert!(e.contains("actor.layers.1.weight") && e.contains("shape"), "{e}");
    m.graph.as_mut().unwrap().initializer.remove(i);
    let e = Policy::from_onnx_bytes(&m.encode_to_vec(), p).unwrap_err().to_string();
    assert!(e.contains("actor.layers.1.weight") && e.contains("missing"), "{e}");
    // a non-ONNX extension
    assert!(Policy::load("policy.txt").unwrap_err().to_string().contains("extension"));
}
