//! The exported ONNX graph, run by an independent runtime (tract, pure Rust), computes what
//! the native actor computes: MLP, LSTM and GRU actors, with and without the observation
//! normalizer, Gaussian and Categorical heads; max |diff| ≤ 1e-5 on random observations, the
//! recurrent state carried through the graph's `state_in` / `state_out` over 50 steps.

use legged_rl::algos::{ActionKind, ActorCritic, InferScratch, PpoConfig};
use legged_rl::deploy::actor_to_onnx;
use legged_rl::nets::Activation;
use legged_rl::nets::rnn::RnnKind;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tract_onnx::prelude::*;

fn actor(rnn: Option<RnnKind>, layers: usize, normalizer: bool, activation: Activation, action: ActionKind, seed: u64) -> ActorCritic {
    let cfg = PpoConfig {
        actor_hidden_dims: vec![64, 32],
        critic_hidden_dims: vec![8],
        activation,
        empirical_normalization: normalizer,
        rnn_type: rnn,
        rnn_hidden_dim: 24,
        rnn_num_layers: layers,
        ..PpoConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut ac = ActorCritic::new(10, None, action, &cfg, &mut rng).unwrap();
    let batch: Vec<f32> = (0..10 * 128).map(|i| rng.random_range(-1.0..1.0) * (1 + i % 10) as f32 + (i % 10) as f32).collect();
    ac.update_normalizers(&batch, None).unwrap();
    ac
}

type Plan = std::sync::Arc<TypedRunnableModel>;

fn load(bytes: &[u8], batch: usize, obs: usize, state: usize) -> Plan {
    let mut m = tract_onnx::onnx().model_for_read(&mut &bytes[..]).expect("tract reads the export");
    m = m.with_input_fact(0, f32::fact([batch, obs]).into()).unwrap();
    if state > 0 {
        m = m.with_input_fact(1, f32::fact([batch, state]).into()).unwrap();
    }
    m.into_optimized().expect("tract optimizes the export").into_runnable().unwrap()
}

fn run(plan: &Plan, obs: &[f32], batch: usize, state: &[f32]) -> (Vec<f32>, Vec<f32>) {
    let mut inputs: TVec<TValue> = tvec!(Tensor::from_shape(&[batch, obs.len() / batch], obs).unwrap().into());
    if !state.is_empty() {
        inputs.push(Tensor::from_shape(&[batch, state.len() / batch], state).unwrap().into());
    }
    let out = plan.run(inputs).unwrap();
    let a = out[0].to_plain_array_view::<f32>().unwrap().iter().copied().collect();
    let s = if out.len() > 1 { out[1].to_plain_array_view::<f32>().unwrap().iter().copied().collect() } else { Vec::new() };
    (a, s)
}

fn max_diff(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn tract_runs_every_exported_actor_like_the_native_one() {
    let cases = [
        ("mlp", None, 1, false, Activation::Elu, ActionKind::Continuous(4)),
        ("mlp+norm", None, 1, true, Activation::Elu, ActionKind::Continuous(4)),
        ("mlp+norm tanh", None, 1, true, Activation::Tanh, ActionKind::Continuous(4)),
        ("mlp+norm mish", None, 1, true, Activation::Mish, ActionKind::Continuous(4)),
        ("mlp discrete", None, 1, true, Activation::Relu, ActionKind::Discrete(5)),
        ("lstm", Some(RnnKind::Lstm), 1, false, Activation::Elu, ActionKind::Continuous(4)),
        ("lstm×2+norm", Some(RnnKind::Lstm), 2, true, Activation::Elu, ActionKind::Continuous(4)),
        ("gru", Some(RnnKind::Gru), 1, false, Activation::Elu, ActionKind::Continuous(4)),
        ("gru×2+norm", Some(RnnKind::Gru), 2, true, Activation::Elu, ActionKind::Continuous(4)),
    ];
    for (k, (name, rnn, layers, norm, act, action)) in cases.into_iter().enumerate() {
        let ac = actor(rnn, layers, norm, act, action, k as u64);
        let bytes = actor_to_onnx(&ac, &[]).unwrap();
        let sdim = ac.state_dims().0;
        let mut rng = ChaCha8Rng::seed_from_u64(100 + k as u64);
        let mut s = InferScratch::default();
        // a batch of 16 random observations, feed-forward and first recurrent step
        let batch = 16;
        let obs: Vec<f32> = (0..batch * 10).map(|_| rng.random_range(-4.0..4.0)).collect();
        let plan = load(&bytes, batch, 10, sdim);
        let mut native = vec![0.0; batch * action.env_dim()];
        let mut state = vec![0.0; batch * sdim];
        ac.act_deterministic(&obs, batch, &mut state, &mut s, &mut native).unwrap();
        let (onnx, onnx_state) = run(&plan, &obs, batch, &vec![0.0; batch * sdim]);
        assert!(max_diff(&native, &onnx) <= 1e-5, "{name}: batch max |diff| {}", max_diff(&native, &onnx));
        assert!(max_diff(&state, &onnx_state) <= 1e-5, "{name}: state max |diff| {}", max_diff(&state, &onnx_state));
        // 50 steps at batch 1, the state carried by each side on its own
        if sdim > 0 {
            let plan = load(&bytes, 1, 10, sdim);
            let (mut st_native, mut st_onnx) = (vec![0.0; sdim], vec![0.0; sdim]);
            let mut worst = 0.0f32;
            for _ in 0..50 {
                let o: Vec<f32> = (0..10).map(|_| rng.random_range(-4.0..4.0)).collect();
                let mut a = vec![0.0; action.env_dim()];
                ac.act_deterministic(&o, 1, &mut st_native, &mut s, &mut a).unwrap();
                let (b, next) = run(&plan, &o, 1, &st_onnx);
                st_onnx = next;
                worst = worst.max(max_diff(&a, &b)).max(max_diff(&st_native, &st_onnx));
            }
            assert!(worst <= 1e-5, "{name}: over 50 recurrent steps max |diff| {worst}");
        }
    }
}
