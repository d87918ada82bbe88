//! `cargo bench --bench nets`: speed of the numeric core, one JSON object per line.
//! Single-threaded unless the line says otherwise.

use legged_rl::nets::tensor::gemm_into;
use legged_rl::nets::{
    ConvEncoder, ConvEncoderConfig, Mlp, MlpConfig, MlpScratch, Module, OptimKind, Optimizer, ParamGroup, Rnn, RnnKind, Tape, Tensor,
};
use rand::SeedableRng;
use std::time::Instant;

/// Median wall time of `f` in seconds over `reps` runs after `warm` warm-up runs.
fn median_secs(warm: usize, reps: usize, mut f: impl FnMut()) -> f64 {
    for _ in 0..warm {
        f();
    }
    let mut t: Vec<f64> = (0..reps)
        .map(|_| {
            let s = Instant::now();
            f();
            s.elapsed().as_secs_f64()
        })
        .collect();
    t.sort_by(|a, b| a.partial_cmp(b).unwrap());
    t[reps / 2]
}

fn line(bench: &str, value: f64, unit: &str, extra: &str) {
    println!("{{\"bench\": \"{bench}\", \"value\": {value:.3}, \"unit\": \"{unit}\"{extra}}}");
}

/// `cargo bench --bench nets -- NAME` runs only the figures whose name contains NAME.
fn wanted(name: &str) -> bool {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    args.is_empty() || args.iter().any(|a| name.contains(a.as_str()))
}

fn main() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let sizes = [48, 512, 256, 128, 12];

    // GEMM [4096×512]·[512×256]
    let a: Vec<f32> = (0..4096 * 512).map(|i| (i % 7) as f32 * 0.1).collect();
    let b: Vec<f32> = (0..512 * 256).map(|i| (i % 5) as f32 * 0.1).collect();
    let mut c = vec![0.0f32; 4096 * 256];
    if wanted("gemm_gflops") {
        let s = median_secs(2, 9, || gemm_into(4096, 512, 256, 1.0, &a, false, &b, false, 0.0, &mut c));
        line("gemm_gflops", 2.0 * 4096.0 * 512.0 * 256.0 / s / 1e9, "GFLOP/s", ", \"shape\": \"[4096x512]x[512x256]\"");
    }

    // MLP train step: forward + backward (+ optimizer update)
    let mut mlp: Mlp<f32> = Mlp::new(MlpConfig::new(&sizes), &mut rng).unwrap();
    let x: Tensor<f32> = Tensor::from_fn(&[4096, 48], |i| ((i * 31 % 97) as f32 / 97.0) - 0.5);
    let y: Tensor<f32> = Tensor::from_fn(&[4096, 12], |i| ((i * 17 % 89) as f32 / 89.0) - 0.5);
    if wanted("mlp_train_step_ms") {
        let mut tape = Tape::new();
        let mut opt = Optimizer::new(OptimKind::adam(), ParamGroup::new("all", 3e-4)).unwrap();
        let s = median_secs(2, 11, || {
            tape.clear();
            let xv = tape.constant(x.clone());
            let yv = tape.constant(y.clone());
            let out = mlp.forward(&mut tape, xv).unwrap();
            let loss = tape.mse(out, yv).unwrap();
            let g = tape.backward(loss).unwrap();
            opt.step(&mut mlp, &g).unwrap();
        });
        line(
            "mlp_train_step_ms",
            s * 1e3,
            "ms",
            ", \"mlp\": \"48-512-256-128-12 elu\", \"batch\": 4096, \"includes\": \"forward+backward+adam\"",
        );
    }

    // Batch-1 inference, no tape
    if wanted("mlp_infer_b1_us") {
        let mut scratch = MlpScratch::default();
        let xb: Vec<f32> = x.row(0).to_vec();
        let s = median_secs(200, 21, || {
            for _ in 0..1000 {
                std::hint::black_box(mlp.infer(std::hint::black_box(&xb), 1, &mut scratch).unwrap());
            }
        });
        line("mlp_infer_b1_us", s * 1e6 / 1000.0, "us", &format!(", \"params\": {}", mlp.num_params()));
    }

    if wanted("lstm_step_ms") {
        // one LSTM step, hidden 256, batch 4096, input 48: forward + backward
        let lstm: Rnn<f32> = Rnn::new(RnnKind::Lstm, 48, 256, &mut rng).unwrap();
        let state0 = lstm.zero_state(4096);
        let mut tape = Tape::new();
        let s = median_secs(2, 9, || {
            tape.clear();
            let xv = tape.constant(x.clone());
            let st = tape.constant(state0.clone());
            let (h, _) = lstm.step(&mut tape, xv, st).unwrap();
            let l = tape.mean(h);
            std::hint::black_box(tape.backward(l).unwrap());
        });
        line("lstm_step_ms", s * 1e3, "ms", ", \"hidden\": 256, \"batch\": 4096, \"input\": 48, \"includes\": \"forward+backward\"");
    }
    if wanted("conv_encoder_ms") {
        // forward + backward of `enc` on `imgs`, loss = mean of the latents
        let mut tape = Tape::new();
        let mut time = |enc: &ConvEncoder<f32>, imgs: &Tensor<f32>| {
            median_secs(2, 9, || {
                tape.clear();
                let xv = tape.constant(imgs.clone());
                let z = enc.forward(&mut tape, xv).unwrap();
                let l = tape.mean(z);
                std::hint::black_box(tape.backward(l).unwrap());
            })
        };
        // 64 depth images 64×48 → conv 5×5/2 → conv 3×3/2 → MLP → 32
        let enc: ConvEncoder<f32> = ConvEncoder::new(ConvEncoderConfig::default(), &mut rng).unwrap();
        let imgs: Tensor<f32> = Tensor::from_fn(&[64, 1, 48, 64], |i| ((i * 13 % 101) as f32) / 101.0);
        let s = time(&enc, &imgs);
        line("conv_encoder_ms", s * 1e3, "ms", ", \"images\": \"64x1x48x64\", \"includes\": \"forward+backward\"");
        // the parkour student's encoder (examples/parkour.rs) on 1024 transitions' four
        // 16×24 depth images: conv 8@5×5/2 → conv 16@3×3/1 → FC 64 → 32
        let cfg = ConvEncoderConfig {
            height: 16,
            width: 24,
            channels: vec![8, 16],
            strides: vec![2, 1],
            hidden: vec![64],
            ..ConvEncoderConfig::default()
        };
        let enc: ConvEncoder<f32> = ConvEncoder::new(cfg, &mut rng).unwrap();
        let imgs: Tensor<f32> = Tensor::from_fn(&[4096, 1, 16, 24], |i| ((i * 13 % 101) as f32) / 101.0);
        let s = time(&enc, &imgs);
        line(
            "conv_encoder_ms",
            s * 1e3,
            "ms",
            ", \"images\": \"4096x1x16x24\", \"config\": \"parkour_student\", \"includes\": \"forward+backward\"",
        );
    }
}
