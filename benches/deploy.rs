//! `cargo bench --bench deploy`: robot-side inference, one JSON object per line. One thread,
//! batch 1: the time of one `deploy::Policy::act` (normalize, forward, deterministic action).

use legged_rl::algos::{ActionKind, ActorCritic, PpoConfig};
use legged_rl::deploy::Policy;
use legged_rl::nets::RnnKind;
use rand::SeedableRng;
use std::time::Instant;

/// Median of 15 batches of `n` calls, µs per call.
fn median_us(n: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..n {
        f();
    }
    let mut t: Vec<f64> = (0..15)
        .map(|_| {
            let s = Instant::now();
            for _ in 0..n {
                f();
            }
            s.elapsed().as_secs_f64() * 1e6 / n as f64
        })
        .collect();
    t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    t[7]
}

fn main() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    // the walk actor of the examples' recipe (48 → [128, 128, 128] ELU → 12), with and without
    // a normalizer; rsl_rl's default [512, 256, 128]; and a 256-unit LSTM in front of the recipe
    let cases: [(&str, Vec<usize>, bool, Option<RnnKind>); 4] = [
        ("walk [128,128,128] elu", vec![128, 128, 128], false, None),
        ("walk [128,128,128] elu + normalizer", vec![128, 128, 128], true, None),
        ("walk [512,256,128] elu + normalizer", vec![512, 256, 128], true, None),
        ("walk lstm 256 + [128,128,128] elu", vec![128, 128, 128], true, Some(RnnKind::Lstm)),
    ];
    for (name, hidden, norm, rnn) in cases {
        let cfg = PpoConfig {
            actor_hidden_dims: hidden,
            empirical_normalization: norm,
            rnn_type: rnn,
            rnn_hidden_dim: 256,
            ..PpoConfig::default()
        };
        let ac = ActorCritic::new(48, Some(60), ActionKind::Continuous(12), &cfg, &mut rng).unwrap();
        let mut p = Policy::from_actor_critic(&ac).unwrap();
        let obs: Vec<f32> = (0..48).map(|i| ((i * 37 % 19) as f32 / 19.0) - 0.5).collect();
        let mut a = vec![0.0f32; 12];
        let us = median_us(2000, || p.act(std::hint::black_box(&obs), &mut a).unwrap());
        println!(
            "{{\"bench\": \"deploy_act_us\", \"value\": {us:.3}, \"unit\": \"us\", \"batch\": 1, \"threads\": 1, \"model\": \"{name}\"}}"
        );
    }
}
