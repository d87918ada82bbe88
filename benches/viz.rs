//! Rendering throughput: frames per second of the walk scene at 320 × 240 (follow camera,
//! shadows, overlays), and the wall-clock seconds of a whole 10 s rollout GIF at 25 fps
//! (250 frames: simulation, a trotting open-loop policy, rendering and GIF encoding).
//!
//! `cargo bench --bench viz` prints one JSON object per line.

use std::time::Instant;

use legged_rl::envs::Env;
use legged_rl::envs::tasks::walk::{WalkConfig, WalkEnv};
use legged_rl::viz::{Overlay, RenderConfig, Renderer, RolloutVideo, record_rollout};

/// An open-loop trot so the legs move: diagonal pairs swing in antiphase at 2 Hz.
fn trot(t: f32, a: &mut [f32]) {
    for leg in 0..4 {
        let phase = if leg == 0 || leg == 3 { 0.0 } else { std::f32::consts::PI };
        let s = (std::f32::consts::TAU * 2.0 * t + phase).sin();
        a[3 * leg] = 0.0;
        a[3 * leg + 1] = 0.6 * s;
        a[3 * leg + 2] = -0.6 * s.max(0.0);
    }
}

fn main() {
    let mut cfg = WalkConfig::default();
    cfg.randomization.enabled = false;
    let mut env = WalkEnv::new(cfg.clone()).expect("walk env");
    let mut obs = vec![0.0f32; env.observation_space().dim()];
    let mut terms = vec![0.0f32; env.reward_terms().len()];
    let mut act = [0.0f32; 12];
    env.set_fixed_command(Some([0.5, 0.0, 0.0]));
    env.reset_into(Some(0), &mut obs);
    let render = RenderConfig::default();
    let (w, h) = (render.width, render.height);
    let mut renderer = Renderer::new(render);
    let overlay = Overlay { command: Some([0.5, 0.0, 0.0]), caption: Some("bench".into()) };
    // warm up, then time frames between physics steps (the physics is not timed)
    for _ in 0..5 {
        std::hint::black_box(renderer.render(env.sim(), &overlay));
    }
    let n = 100;
    let mut secs = 0.0;
    for k in 0..n {
        trot(k as f32 * 0.02, &mut act);
        env.step_into(&act, &mut obs, &mut terms);
        let t = Instant::now();
        std::hint::black_box(renderer.render(env.sim(), &overlay));
        secs += t.elapsed().as_secs_f64();
    }
    let threads = rayon::current_num_threads();
    println!(
        "{{\"bench\": \"render_frames_per_s\", \"value\": {:.1}, \"unit\": \"frames/s\", \"width\": {w}, \"height\": {h}, \"shadows\": true, \"frames\": {n}, \"threads\": {threads}}}",
        n as f64 / secs
    );

    let path = std::env::temp_dir().join(format!("legged_rl_bench_rollout_{}.gif", std::process::id()));
    let video = RolloutVideo { seconds: 10.0, fps: 25.0, seed: 1, command: Some([0.5, 0.0, 0.0]), ..RolloutVideo::default() };
    let mut env = WalkEnv::new(cfg).expect("walk env");
    let mut step = 0usize;
    let r = record_rollout(&mut env, &video, &path, |_, a| {
        trot(step as f32 * 0.02, a);
        step += 1;
        Ok(())
    })
    .expect("rollout");
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    std::fs::remove_file(&path).ok();
    println!(
        "{{\"bench\": \"rollout_gif_seconds\", \"value\": {:.2}, \"unit\": \"s\", \"sim_seconds\": 10, \"fps\": 25, \"frames\": {}, \"width\": {w}, \"height\": {h}, \"gif_bytes\": {bytes}, \"goal_s\": 15}}",
        r.wall_seconds, r.frames
    );
}
