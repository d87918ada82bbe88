//! Learning test of VMP (release: `cargo test --release --test vmp_learning`): a small motion
//! VAE is trained on one looping trot clip, its frozen encoder gives the latent of each
//! reference window, and a short PPO run conditioned on that latent must track the clip —
//! the evaluated joint error falls well below the untrained policy's and under a stated bound.

mod common;

use legged_rl::algos::vmp::{FeatureNorm, VaeConfig, WindowSet, train_vae};
use legged_rl::algos::{InferScratch, Runner};
use legged_rl::envs::legged::Task;
use legged_rl::envs::tasks::motion_tracking::{self, MotionTracking, MotionTrackingEnv, TrackingReference};
use legged_rl::motion::{LoopMode, MotionLibrary, manual_library};
use legged_rl::sim::Robot;
use std::sync::Arc;
use std::time::Instant;

/// 200 iterations × 64 envs × 24 steps = 307k policy steps.
const ITERATIONS: usize = 200;

#[test]
fn latent_conditioned_policy_learns_to_track_a_looping_trot() {
    let start = Instant::now();
    let mut cfg = MotionTracking::default_config();
    let dt = (cfg.sim.dt * cfg.sim.decimation as f32) as f64;
    let robot = Robot::load(&cfg.sim.robot).unwrap();
    let mut trot = manual_library(&robot).unwrap().clips()[1].clone(); // trot at 0.6 m/s, 2 s = 4 periods
    trot.loop_mode = LoopMode::Wrap;
    let lib = MotionLibrary::new(vec![trot]).unwrap();

    // stage 1: a small VAE on the clip's windows
    let vcfg = VaeConfig { window: 7, latent_dim: 16, channels: 32, res_blocks: 2, epochs: 40, batch_size: 32, ..VaeConfig::default() };
    let frames = lib.clips()[0].resample(dt).unwrap();
    let norm = FeatureNorm::of_frames(&frames).unwrap();
    let set = WindowSet::new(lib.clips(), dt, vcfg.window, &norm).unwrap();
    let (vae, hist) = train_vae(&vcfg, &norm, &set, &set, dt, 0, |_| {}).unwrap();
    let reference = Arc::new(vae.attach_latents(TrackingReference::new(&lib, dt).unwrap()).unwrap());
    eprintln!("VAE: recon {:.4} after {} epochs ({:.1} s)", hist.last().unwrap().val_recon, hist.len(), start.elapsed().as_secs_f64());

    // stage 2: PPO on the tracking task, conditioned on the latent
    cfg.task.latent_dim = 16;
    let mut c = common::short_run("motion_tracking");
    c.ppo.init_noise_std = 0.5;
    let mut r = Runner::new(c, |i| {
        let mut e = MotionTrackingEnv::with_index(cfg.clone(), i).unwrap();
        e.set_tracking_reference(reference.clone()).unwrap();
        e
    })
    .unwrap();
    let evaluate = |r: &Runner<MotionTrackingEnv>| {
        let mut scratch = InferScratch::default();
        let od = r.env.obs_dim();
        let policy = &r.ppo.policy;
        motion_tracking::evaluate(&cfg, &reference, &[0, 0, 0, 0], 4.0, 7, |obs, a| {
            policy.act_deterministic(obs, obs.len() / od, &mut [], &mut scratch, a)
        })
        .unwrap()
    };
    let before = evaluate(&r);
    let t0 = Instant::now();
    for _ in 0..ITERATIONS {
        r.iterate(t0).unwrap();
    }
    let after = evaluate(&r);
    eprintln!(
        "joint error {:.3} → {:.3} rad, feet {:.3} → {:.3} m, falls {:.2} → {:.2}, steps per episode {} → {} ({:.1} s in all)",
        before.mean.joint_pos,
        after.mean.joint_pos,
        before.mean.foot_pos,
        after.mean.foot_pos,
        before.fall_rate,
        after.fall_rate,
        before.mean.steps,
        after.mean.steps,
        start.elapsed().as_secs_f64()
    );
    assert!(after.mean.joint_pos < BOUND, "joint error {} ≥ {BOUND} rad after training", after.mean.joint_pos);
    assert!(after.mean.joint_pos < 0.7 * before.mean.joint_pos, "{} vs {} untrained", after.mean.joint_pos, before.mean.joint_pos);
}

/// Mean absolute joint error (rad) the trained policy must stay under. Measured on seed 0:
/// 0.152 untrained → 0.070 rad (feet 0.071 → 0.035 m, no falls), ≈ 55 s on 2 cores.
const BOUND: f64 = 0.1;
