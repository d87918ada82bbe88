//! Tests of the walk task.

use super::*;
use crate::envs::legged::STANDARD_TERMS;
use crate::envs::{Env, VecEnv, check_env};
use crate::sim::BaseState;
use rand::{Rng, SeedableRng};
use rapier3d::prelude::{Rotation, Vector};

/// Go2 walk observation sizes: 9 base + 3 command + 3 × 12 joints (q, q̇, last action); the
/// privileged one adds 4 contacts, 4 forces, friction, mass offset, base height.
const OBS_DIM: usize = 48;
const PRIVILEGED_DIM: usize = 59;

fn short() -> WalkConfig {
    WalkConfig { episode_length_s: 2.0, ..WalkConfig::default() }
}

#[test]
fn walk_env_passes_check_env() {
    // spaces, finiteness, seeding, reward = Σ terms, truncation exactly at the limit
    let mut env = WalkEnv::new(short()).unwrap();
    check_env(&mut env).unwrap();
}

fn random_rollout(threads: usize, steps: usize) -> Vec<f32> {
    let envs: Vec<WalkEnv> = (0..4).map(|_| WalkEnv::new(short()).unwrap()).collect();
    let mut v = VecEnv::new(envs, 7, threads).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let mut trace = Vec::new();
    let mut actions = vec![0.0f32; 4 * 12];
    for _ in 0..steps {
        actions.iter_mut().for_each(|a| *a = rng.random_range(-1.5..1.5));
        v.step(&actions).unwrap();
        trace.extend_from_slice(v.obs());
        trace.extend_from_slice(v.rewards());
    }
    trace
}

#[test]
fn seeded_rollouts_are_identical_on_one_and_two_threads() {
    let (a, b) = (random_rollout(1, 150), random_rollout(2, 150));
    assert_eq!(a.len(), b.len());
    assert!(a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()), "1- and 2-thread rollouts differ");
}

#[test]
fn a_blown_up_env_is_ended_and_reset_while_the_others_continue() {
    let make = || VecEnv::new((0..3).map(|_| WalkEnv::new(short()).unwrap()).collect(), 11, 1).unwrap();
    let (mut clean, mut hit) = (make(), make());
    let actions = vec![0.1f32; 3 * 12];
    for t in 0..40 {
        if t == 10 {
            // a 5 km/s kick: the sim must report a failure, not panic or poison the others
            let e = hit.env_mut(1).unwrap();
            let s = e.sim().base_state();
            e.core_mut().sim.set_base_velocity(Vector::new(5000.0, 0.0, 0.0), s.ang_vel);
        }
        clean.step(&actions).unwrap();
        hit.step(&actions).unwrap();
        if t == 10 {
            assert!(hit.failed()[1] && hit.terminated()[1], "env 1 must end with the failure flag");
            assert!(hit.obs()[48..96].iter().all(|v| v.is_finite()), "env 1 must be reset to a finite state");
        }
        for i in [0, 2] {
            let (a, b) = (&clean.obs()[i * 48..(i + 1) * 48], &hit.obs()[i * 48..(i + 1) * 48]);
            assert_eq!(a, b, "env {i} changed at step {t}");
        }
    }
    assert_eq!(hit.total_failed(), 1);
}

#[test]
fn observation_layout_matches_the_sim_and_the_command() {
    let mut cfg = short();
    cfg.observation_noise = false;
    cfg.randomization.enabled = false;
    let mut env = WalkEnv::new(cfg).unwrap();
    env.set_fixed_command(Some([0.5, -0.25, 0.8]));
    let mut obs = vec![0.0; OBS_DIM];
    let mut terms = vec![0.0; STANDARD_TERMS.len()];
    env.reset_into(Some(1), &mut obs);
    let a = [0.2f32; 12];
    let st = env.step_into(&a, &mut obs, &mut terms);
    assert!(!st.terminated && !st.failed);
    let v = env.sim().base_lin_vel();
    let g = env.sim().projected_gravity();
    assert!((obs[0] - 2.0 * v.x).abs() < 1e-6 && (obs[6] - g.x).abs() < 1e-6);
    assert_eq!(&obs[9..12], &[1.0, -0.5, 0.2]);
    let q = env.sim().joint_pos();
    for j in 0..12 {
        assert!((obs[12 + j] - (q[j] - env.core().default_pose[j])).abs() < 1e-6);
        assert_eq!(obs[36 + j], 0.2, "last action");
    }
    let sum: f32 = terms.iter().sum();
    assert!((sum - st.reward).abs() < 1e-6);
    // the privileged observation starts with the same (noise-free) 48 values
    let mut p = vec![0.0; PRIVILEGED_DIM];
    env.privileged_obs_into(&mut p);
    assert_eq!(&p[..OBS_DIM], &obs[..]);
}

#[test]
fn a_flipped_robot_terminates() {
    let mut env = WalkEnv::new(short()).unwrap();
    let mut obs = vec![0.0; OBS_DIM];
    let mut terms = vec![0.0; STANDARD_TERMS.len()];
    env.reset_into(Some(2), &mut obs);
    let base = BaseState {
        position: Vector::new(0.0, 0.0, 0.5),
        orientation: Rotation::from_rotation_x(std::f32::consts::PI),
        lin_vel: Vector::ZERO,
        ang_vel: Vector::ZERO,
    };
    let q0 = env.core().default_pose.clone();
    env.core_mut().sim.reset(base, &q0, &[]);
    let mut ended = false;
    for _ in 0..100 {
        let st = env.step_into(&[0.0; 12], &mut obs, &mut terms);
        if st.terminated {
            ended = true;
            break;
        }
    }
    assert!(ended, "an upside-down robot must terminate");
}

#[test]
fn bad_config_is_an_error_naming_the_field() {
    let mut cfg = WalkConfig::default();
    cfg.commands.lin_vel_x = (1.0, -1.0);
    let e = WalkEnv::new(cfg).err().expect("an inverted range must be rejected").to_string();
    assert!(e.contains("commands.lin_vel_x"), "{e}");
}

#[test]
fn robot_mass_is_known_before_the_first_step() {
    // the cost of transport divides by it
    let env = WalkEnv::new(short()).unwrap();
    assert!((env.mass() - 15.0).abs() < 1.5, "mass {}", env.mass());
}

/// FNV-1a over the bits of every observation, privileged observation, reward and flag of a
/// seeded random-action rollout of `envs` envs.
fn rollout_fingerprint(cfg: WalkConfig, envs: usize, steps: usize) -> u64 {
    let list: Vec<WalkEnv> = (0..envs).map(|_| WalkEnv::new(cfg.clone()).unwrap()).collect();
    let mut v = VecEnv::new(list, 5, 1).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut h: u64 = 0xcbf29ce484222325;
    let mut eat = |x: u32| {
        for b in x.to_le_bytes() {
            h = (h ^ b as u64).wrapping_mul(0x100000001b3);
        }
    };
    let mut actions = vec![0.0f32; envs * 12];
    for _ in 0..steps {
        actions.iter_mut().for_each(|a| *a = rng.random_range(-1.0..1.0));
        v.step(&actions).unwrap();
        v.obs().iter().chain(v.privileged().unwrap()).chain(v.final_obs()).chain(v.terms()).for_each(|x| eat(x.to_bits()));
        v.terminated().iter().chain(v.truncated()).for_each(|&b| eat(b as u32));
    }
    h
}

#[test]
fn walk_rollouts_match_the_recorded_fingerprint() {
    // First recorded from the walk env before the task framework existed (commit 0251c50),
    // which the framework reproduced bit for bit; re-recorded when the command dead band and
    // the turn-in-place air-time reward changed the walk task (issue 16), and again when the
    // corner commands (`commands.rel_corner_envs`) changed its command draws, and when those
    // draws took in the two full-rate turns in place, and when turns in place got their own
    // air-time threshold (`feet_air_time_turn_threshold`). A deliberate change
    // to the walk task's physics, observations, rewards or RNG use changes these; re-record
    // them then.
    let a = rollout_fingerprint(short(), 3, 300);
    let b = rollout_fingerprint(WalkConfig::default(), 2, 700);
    assert_eq!((a, b), (0x366fc416de37cdc, 0xa2e99617260b2cd3), "walk rollouts changed: {a:#x} {b:#x}");
}

#[test]
fn sweep_worst_case_fields() {
    let mut r = SweepResult {
        per_command: vec![
            ([0.0, 0.0, 1.0], 0.05, 0.96, false, 1000), // stands instead of turning: not solved
            ([0.5, 0.5, 0.0], 0.40, 0.10, true, 94),    // falls
            ([1.0, 0.0, 0.0], 0.10, 0.20, false, 1000), // solved
            ([0.5, 0.0, 0.0], 0.25, 0.35, false, 1000), // on both thresholds: solved
        ],
        ..SweepResult::default()
    };
    r.fill_worst_case();
    assert_eq!((r.solved, r.num_commands), (2, 4));
    assert_eq!(r.worst_lin_vel_error, 0.40);
    assert_eq!(r.worst_yaw_rate_error, 0.96);
    assert_eq!(r.fell_commands, vec![[0.5, 0.5, 0.0]]);
    // an eval.json written before these fields existed still reads
    let old = r#"{"lin_vel_error":0.1,"yaw_rate_error":0.2,"fall_rate":0.0,"cot":0.5,"mean_episode_length":1000,"per_command":[]}"#;
    let back: SweepResult = serde_json::from_str(old).unwrap();
    assert_eq!(back.solved, 0);
}

/// The sweep of a policy whose answers are known: zero actions hold the default pose, so the
/// robot stands still. Each command's linear error is then ≈ ‖(vx, vy)‖ and its yaw error
/// ≈ |yaw| (within the settling sway): only (0, 0, 0) is solved, the worst errors are those of (±1, ±0.5, ±1), and
/// nothing falls.
#[test]
#[cfg_attr(debug_assertions, ignore = "45 episodes of physics: run with --release")]
fn sweep_of_a_standing_policy() {
    let mut cfg = Walk::default_config();
    cfg.episode_length_s = 1.0;
    let r = evaluate_sweep(&cfg, 0, |_, a| {
        a.fill(0.0);
        Ok(())
    })
    .unwrap();
    assert_eq!((r.solved, r.num_commands), (1, 45));
    assert!(r.fell_commands.is_empty(), "{:?}", r.fell_commands);
    assert!((r.worst_lin_vel_error - 1.25f64.sqrt()).abs() < 0.05, "{}", r.worst_lin_vel_error);
    assert!((r.worst_yaw_rate_error - 1.0).abs() < 0.05, "{}", r.worst_yaw_rate_error);
    for &(c, lin, yaw, fell, steps) in &r.per_command {
        assert!(!fell && steps == 50, "{c:?}");
        // the base sways while the legs settle under the load: up to ~0.1 m/s in the first second
        assert!((lin - (c[0] as f64).hypot(c[1] as f64)).abs() < 0.12, "{c:?}: lin {lin}");
        assert!((yaw - (c[2] as f64).abs()).abs() < 0.05, "{c:?}: yaw {yaw}");
    }
}

/// Largest difference between the mirror image of a rollout (actions and observations
/// mapped by `m`) and the rollout of the mirrored actions under the mirrored command, over
/// `steps` steps from the default pose.
fn mirror_mismatch(m: &crate::envs::Mirror, steps: usize) -> f32 {
    let mut cfg = short();
    cfg.observation_noise = false;
    cfg.randomization.enabled = false;
    let mut a = WalkEnv::new(cfg.clone()).unwrap();
    let mut b = WalkEnv::new(cfg).unwrap();
    a.set_fixed_command(Some([0.5, 0.3, 0.4]));
    b.set_fixed_command(Some([0.5, -0.3, -0.4]));
    let (mut oa, mut ob) = (vec![0.0; OBS_DIM], vec![0.0; OBS_DIM]);
    let (mut pa, mut pb) = (vec![0.0; PRIVILEGED_DIM], vec![0.0; PRIVILEGED_DIM]);
    let mut terms = vec![0.0; STANDARD_TERMS.len()];
    a.reset_into(Some(5), &mut oa);
    b.reset_into(Some(5), &mut ob);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let p = m.privileged.as_ref().unwrap();
    let mut worst = 0.0f32;
    for _ in 0..steps {
        let act: Vec<f32> = (0..12).map(|_| rng.random_range(-0.8..0.8)).collect();
        let mut mirrored = Vec::new();
        m.action.extend_rows(&act, &mut mirrored);
        let ra = a.step_into(&act, &mut oa, &mut terms).reward;
        let rb = b.step_into(&mirrored, &mut ob, &mut terms).reward;
        a.privileged_obs_into(&mut pa);
        b.privileged_obs_into(&mut pb);
        let (mut mo, mut mp) = (Vec::new(), Vec::new());
        m.obs.extend_rows(&oa, &mut mo);
        p.extend_rows(&pa, &mut mp);
        // the continuous values (contact flags, 0 or 1, are compared through the forces)
        let cont = mp.iter().zip(&pb).take(OBS_DIM).chain(mp.iter().zip(&pb).skip(OBS_DIM + 4));
        for (x, y) in mo.iter().zip(&ob).chain(cont) {
            worst = worst.max((x - y).abs());
        }
        worst = worst.max((ra - rb).abs() / ra.abs().max(0.01));
    }
    worst
}

#[test]
fn the_mirror_maps_a_rollout_onto_the_mirrored_rollout() {
    // The mirror is a symmetry of the dynamics: from the (symmetric) default pose, a robot
    // driven by the mirrored actions under the mirrored command sees the mirrored
    // observations, up to the solver's own asymmetry (it visits joints and contacts in one
    // order): a few hundredths over ten steps (0.038 measured). A wrong sign (hip
    // abduction kept) is off by more than 1.
    let env = WalkEnv::new(short()).unwrap();
    let m = env.mirror().unwrap();
    assert_eq!(m.action.src, [3, 4, 5, 0, 1, 2, 9, 10, 11, 6, 7, 8], "FR ↔ FL, RR ↔ RL");
    assert_eq!(m.action.sign, [-1.0, 1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0, 1.0], "hip abduction flips");
    let p = m.privileged.as_ref().unwrap();
    assert_eq!(&p.src[OBS_DIM..OBS_DIM + 4], &[OBS_DIM + 1, OBS_DIM, OBS_DIM + 3, OBS_DIM + 2], "foot contacts swap");
    let good = mirror_mismatch(&m, 10);
    assert!(good < 0.05, "mirror vs mirrored rollout: {good}");
    let mut wrong = m.clone();
    for i in [0, 3, 6, 9] {
        wrong.action.sign[i] = 1.0;
        for b in 0..3 {
            wrong.obs.sign[12 + 12 * b + i] = 1.0;
        }
    }
    wrong.privileged.as_mut().unwrap().sign[..OBS_DIM].copy_from_slice(&wrong.obs.sign);
    let bad = mirror_mismatch(&wrong, 10);
    assert!(bad > 10.0 * good && bad > 0.1, "a mirror that keeps the hip sign: {bad} (true mirror {good})");
}
