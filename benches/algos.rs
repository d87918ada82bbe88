//! `cargo bench --bench algos`: throughput of the model-based and motion-prior learners, one
//! JSON object per line. `cargo bench --bench algos -- NAME` runs only the lines whose name
//! contains NAME.
//!
//! - `tdmpc2_env_steps_per_s`: TD-MPC2 training on Pendulum-v1 past its seed phase — a
//!   batched MPPI plan for 4 envs per env step plus one update per transition, the envs
//!   stepped on 2 threads — for the 1 M-parameter default and `TdMpc2Config::small()`.
//! - `vae_train_windows_per_s`: VMP's VAE training (default network: 64 channels, 4 residual
//!   blocks, latent 64, W = 7, batch 512) on the shipped MoCap windows, one epoch timed.

use legged_rl::algos::TdMpc2Config;
use legged_rl::algos::tdmpc2::Trainer;
use legged_rl::algos::vmp::{FeatureNorm, VaeConfig, WindowSet, train_vae};
use legged_rl::envs::classic::Pendulum;
use legged_rl::motion::load_mocap_go2;
use legged_rl::sim::{Robot, RobotConfig};
use std::time::Instant;

fn wanted(name: &str) -> bool {
    let args: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    args.is_empty() || args.iter().any(|a| name.contains(a.as_str()))
}

fn line(bench: &str, value: f64, unit: &str, extra: &str) {
    println!("{{\"bench\": \"{bench}\", \"value\": {value:.3}, \"unit\": \"{unit}\"{extra}}}");
}

fn main() {
    if wanted("tdmpc2_env_steps_per_s") {
        for (name, cfg, timed) in [("default_1m", TdMpc2Config::default(), 24u64), ("small", TdMpc2Config::small(), 400)] {
            let cfg = TdMpc2Config { seed_steps: Some(64), ..cfg };
            let envs = (0..4).map(|_| Pendulum::new()).collect();
            let mut tr = Trainer::new(cfg, envs, 0, 2).expect("trainer");
            tr.train(64 + 16, None, u64::MAX, u64::MAX).expect("warm-up"); // seed phase and its updates
            let t = Instant::now();
            let start = tr.steps;
            tr.train(start + timed, None, u64::MAX, u64::MAX).expect("train");
            let steps = (tr.steps - start) as f64;
            line(
                "tdmpc2_env_steps_per_s",
                steps / t.elapsed().as_secs_f64(),
                "env steps/s",
                &format!(
                    ", \"config\": \"{name}\", \"params\": {}, \"envs\": 4, \"threads\": 2, \"task\": \"pendulum\"",
                    tr.agent.num_params()
                ),
            );
        }
    }
    if wanted("vae_train_windows_per_s") {
        let robot = Robot::load(&RobotConfig::default()).expect("go2");
        let lib = load_mocap_go2(&robot).expect("mocap");
        let dt = 0.02;
        let frames: Vec<_> = lib.clips().iter().flat_map(|c| c.resample(dt).expect("resample")).collect();
        let norm = FeatureNorm::of_frames(&frames).expect("frames");
        let set = WindowSet::new(lib.clips(), dt, 7, &norm).expect("windows");
        // the per-epoch validation pass runs on one clip only
        let val = WindowSet::new(&lib.clips()[10..11], dt, 7, &norm).expect("windows");
        let cfg = VaeConfig { epochs: 1, ..VaeConfig::default() };
        train_vae(&cfg, &norm, &set, &val, dt, 0, |_| {}).expect("warm-up");
        let t = Instant::now();
        let epochs = 3;
        train_vae(&VaeConfig { epochs, ..cfg }, &norm, &set, &val, dt, 0, |_| {}).expect("train");
        line(
            "vae_train_windows_per_s",
            (set.len() * epochs) as f64 / t.elapsed().as_secs_f64(),
            "windows/s",
            &format!(", \"windows\": {}, \"window_frames\": 15, \"batch\": 512, \"threads\": 1", set.len()),
        );
    }
}
