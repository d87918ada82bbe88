use super::*;
use crate::envs::check_env;
use crate::motion::manual_library;

fn trot_reference(cfg: &MotionTrackingConfig) -> Arc<TrackingReference> {
    let env = MotionTrackingEnv::new(cfg.clone()).unwrap();
    let lib = manual_library(env.sim().robot()).unwrap();
    let trot = MotionLibrary::new(vec![lib.clips()[1].clone()]).unwrap(); // trot 0.6 m/s
    Arc::new(TrackingReference::new(&trot, env.core().policy_dt as f64).unwrap())
}

fn env_with(cfg: &MotionTrackingConfig, r: &Arc<TrackingReference>) -> MotionTrackingEnv {
    let mut e = MotionTrackingEnv::new(cfg.clone()).unwrap();
    e.set_tracking_reference(r.clone()).unwrap();
    e
}

#[test]
fn passes_the_env_checker_with_and_without_a_reference() {
    let cfg = MotionTracking::default_config();
    let r = trot_reference(&cfg);
    check_env(&mut env_with(&cfg, &r)).unwrap();
    check_env(&mut MotionTrackingEnv::new(cfg).unwrap()).unwrap();
}

/// After a reset the robot stands in the start frame's state (reference state
/// initialization): measured against that frame every error is ~0, against a frame a fifth of
/// a second later they are not.
#[test]
fn errors_vanish_against_the_frame_the_robot_was_placed_in() {
    let mut cfg = MotionTracking::default_config();
    cfg.randomization.enabled = false;
    let r = trot_reference(&cfg);
    let mut e = env_with(&cfg, &r);
    let k = 17;
    e.pin_clip(Some((0, k)));
    e.reset(Some(3));
    assert_eq!(e.task().phase(), (0, k));
    // point the target at the frame the robot stands in
    e.task_mut().frame = k - 1;
    let same = e.task().step_errors(e.core());
    e.task_mut().frame = k + 9;
    let later = e.task().step_errors(e.core());
    eprintln!("same {:?}\nlater {:?}", same.abs, later.abs);
    for (i, v) in same.abs.iter().enumerate() {
        assert!(*v < 2e-3, "error {i} = {v} against the frame the robot stands in");
    }
    assert!(later.abs[0] > 0.05 && later.abs[6] > 0.01, "{:?}", later.abs);
}

#[test]
fn latent_conditioning_reads_the_target_frames_row() {
    let mut cfg = MotionTracking::default_config();
    cfg.observation_noise = false;
    let base = trot_reference(&cfg);
    // a latent table whose rows say their frame index
    let n = base.clips[0].frames.len();
    let lat: Vec<f32> = (0..n).flat_map(|k| [k as f32, -(k as f32), 1.0]).collect();
    let with = Arc::new((*base).clone().with_latents(3, vec![lat]).unwrap());
    // the width must match the config
    let mut e = MotionTrackingEnv::new(cfg.clone()).unwrap();
    let err = e.set_tracking_reference(with.clone()).unwrap_err().to_string();
    assert!(err.contains("task.latent_dim"), "{err}");
    cfg.task.latent_dim = 3;
    let mut e = env_with(&cfg, &with);
    assert_eq!(e.observation_space().dim(), 48 + 3);
    let obs = e.reset(Some(1));
    let (_, k) = e.task().phase();
    let next = (k + 1) % n;
    assert_eq!(&obs[48..], &[next as f32, -(next as f32), 1.0]);
    let s = e.step(&[0.0; 12]);
    assert_eq!(s.obs[48], ((next + 1) % n) as f32);
    // the command slot carries the reference base velocity of the target frame
    let t = e.task().target().clone();
    assert_eq!(e.command(), [t.base_lin_vel[0], t.base_lin_vel[1], t.base_ang_vel[2]]);
    // a wrong table shape is refused
    assert!((*base).clone().with_latents(3, vec![vec![0.0; 5]]).is_err());
}

#[test]
fn saved_state_continues_the_reference_exactly() {
    let cfg = MotionTracking::default_config();
    let r = trot_reference(&cfg);
    let mut e = env_with(&cfg, &r);
    e.reset(Some(5));
    for _ in 0..7 {
        e.step(&[0.1; 12]);
    }
    let saved = e.save_state().unwrap().unwrap();
    let a: Vec<Vec<f32>> = (0..5).map(|_| e.step(&[0.2; 12]).obs).collect();
    let mut f = env_with(&cfg, &r);
    f.load_state(&saved).unwrap();
    let b: Vec<Vec<f32>> = (0..5).map(|_| f.step(&[0.2; 12]).obs).collect();
    assert_eq!(a, b);
    assert_eq!(e.task().phase(), f.task().phase());
}

#[test]
fn evaluation_reports_per_clip_errors() {
    let mut cfg = MotionTracking::default_config();
    cfg.task.max_joint_error = 0.0;
    let r = trot_reference(&cfg);
    let ev = evaluate(&cfg, &r, &[0], 1.0, 0, |_, a| {
        a.fill(0.0);
        Ok(())
    })
    .unwrap();
    assert_eq!(ev.clips.len(), 1);
    let c = &r.clips[0];
    assert_eq!(ev.clips[0].errors.steps, if c.looping { 50 } else { c.frames.len() - 1 });
    assert!(ev.mean.joint_pos > 0.0 && ev.mean.joint_pos == ev.clips[0].errors.joint_pos);
    assert!(evaluate(&cfg, &r, &[3], 1.0, 0, |_, _| Ok(())).is_err());
}

#[test]
fn frame_conditioning_reads_the_target_frames_features() {
    let mut cfg = MotionTracking::default_config();
    cfg.observation_noise = false;
    let r = trot_reference(&cfg);
    let mut e = env_with(&cfg, &r);
    assert_eq!(e.observation_space().dim(), 48 + 49);
    let obs = e.reset(Some(2));
    let mut want = Vec::new();
    e.task().target().features_into(&mut want);
    for (w, q0) in want[13..25].iter_mut().zip(&e.core().default_pose) {
        *w -= q0;
    }
    assert_eq!(&obs[48..], &want[..]);
}
