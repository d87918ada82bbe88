//! Tests of the shared legged env (task-independent behaviour, through the walk task).

use crate::envs::Env;
use crate::envs::tasks::walk::{WalkConfig, WalkEnv};

#[test]
fn action_history_holds_the_last_k_actions_most_recent_first() {
    let cfg = WalkConfig { action_history: 3, observation_noise: false, ..WalkConfig::default() };
    let mut env = WalkEnv::new(cfg).unwrap();
    assert_eq!(env.observation_space().dim(), 12 + 24 + 36);
    env.reset(Some(0));
    let mut last = Vec::new();
    for k in 0..4 {
        let a = vec![0.1 * (k + 1) as f32; 12];
        last = env.step(&a).obs;
    }
    let h = &last[36..72];
    assert!(h[..12].iter().all(|&x| (x - 0.4).abs() < 1e-6), "{h:?}");
    assert!(h[12..24].iter().all(|&x| (x - 0.3).abs() < 1e-6));
    assert!(h[24..].iter().all(|&x| (x - 0.2).abs() < 1e-6));
}

#[test]
fn a_zero_action_history_is_an_error_naming_the_field() {
    let cfg = WalkConfig { action_history: 0, ..WalkConfig::default() };
    let e = WalkEnv::new(cfg).err().expect("must be rejected").to_string();
    assert!(e.contains("action_history"), "{e}");
}

use crate::envs::legged::Task;
use crate::envs::tasks::box_climb::{BoxClimb, BoxConfig, BoxEnv};
use crate::envs::tasks::stairs::{Stairs, StairsConfig, StairsEnv};

/// The lowest point of every robot collider's bounding box minus the terrain under it, m.
fn clearance(sim: &crate::sim::QuadrupedSim) -> f32 {
    let mut min = f32::INFINITY;
    for (c, pose, _, _) in sim.robot_colliders() {
        let aabb = c.shape().compute_aabb(&pose);
        let (lo, hi) = (aabb.mins, aabb.maxs);
        let mut top: f32 = f32::NEG_INFINITY;
        for (x, y) in [(lo.x, lo.y), (lo.x, hi.y), (hi.x, lo.y), (hi.x, hi.y), (0.5 * (lo.x + hi.x), 0.5 * (lo.y + hi.y))] {
            top = top.max(sim.terrain().height(x, y));
        }
        min = min.min(lo.z - top);
    }
    min
}

#[test]
fn every_tile_spawns_the_robot_above_the_surface_and_it_stands() {
    // stairs (up and down columns, every level) and boxes (every height): after each reset no
    // collider is inside the terrain, and holding the default pose for 1 s neither falls nor fails
    fn check<T: Task>(cfg: crate::envs::legged::LeggedConfig<T::Params>, cols: usize, rows: usize) {
        for col in 0..cols {
            let mut env = crate::envs::legged::LeggedEnv::<T>::with_index(cfg.clone(), col).unwrap();
            for row in 0..rows {
                env.set_level(row);
                for seed in 0..3 {
                    env.reset(Some(seed));
                    let c = clearance(env.sim());
                    assert!(c > 0.0, "{} col {col} row {row} seed {seed}: a collider is {:.3} m inside the terrain", T::NAME, -c);
                    for k in 0..50 {
                        let st = env.step(&[0.0; 12]);
                        assert!(!st.terminated && !st.truncated, "{} col {col} row {row} seed {seed}: ended at step {k}", T::NAME);
                    }
                }
            }
        }
    }
    let mut s = Stairs::default_config();
    s.randomization.enabled = false;
    s.curriculum.enabled = false;
    check::<Stairs>(s, 3, 9);
    let mut b = BoxClimb::default_config();
    b.randomization.enabled = false;
    b.curriculum.enabled = false;
    check::<BoxClimb>(b, 1, 10);
}

#[test]
fn stairs_and_box_pass_check_env_and_are_reproducible_on_one_and_two_threads() {
    use crate::envs::{VecEnv, check_env};
    use rand::{Rng, SeedableRng};
    // the curriculum level is persistent state that a reset does not restore (check_env's
    // determinism check replays a session from the same seed): check with it held fixed
    let mut s: StairsConfig = Stairs::default_config();
    s.episode_length_s = 1.0;
    s.curriculum.enabled = false;
    check_env(&mut StairsEnv::new(s.clone()).unwrap()).unwrap();
    let mut b: BoxConfig = BoxClimb::default_config();
    b.episode_length_s = 1.0;
    b.curriculum.enabled = false;
    check_env(&mut BoxEnv::new(b).unwrap()).unwrap();
    s.curriculum.enabled = true;
    let trace = |threads: usize| {
        let envs: Vec<StairsEnv> = (0..4).map(|i| StairsEnv::with_index(s.clone(), i).unwrap()).collect();
        let mut v = VecEnv::new(envs, 3, threads).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut out = Vec::new();
        let mut a = vec![0.0f32; 4 * 12];
        for _ in 0..120 {
            a.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
            v.step(&a).unwrap();
            out.extend(v.obs().iter().chain(v.privileged().unwrap()).map(|x| x.to_bits()));
        }
        out
    };
    assert!(trace(1) == trace(2), "1- and 2-thread stairs rollouts differ");
}

use crate::envs::legged::{LevelChange, near_step_edge};
use crate::sim::BaseState;
use rapier3d::prelude::{Rotation, Vector};

fn stairs_env(curriculum: bool) -> StairsEnv {
    let mut c = Stairs::default_config();
    c.randomization.enabled = false;
    c.observation_noise = false;
    c.curriculum.enabled = curriculum;
    StairsEnv::with_index(c, 0).unwrap()
}

#[test]
fn height_scan_equals_the_terrain_height_at_the_scan_points() {
    let mut env = stairs_env(false);
    env.set_level(6);
    env.reset(Some(1));
    let (cx, cy) = env.core().tile_centre();
    let yaw = 0.4f32;
    let (x, y) = (cx + 2.2, cy + 0.3); // on the stairs, the grid crosses several risers
    let z = env.core().spawn_height(x, y, yaw);
    env.core_mut().place(BaseState {
        position: Vector::new(x, y, z),
        orientation: Rotation::from_rotation_z(yaw),
        ..BaseState::at(Vector::ZERO)
    });
    let obs = env.privileged_obs().unwrap();
    let hs = env.config().height_scan.clone();
    let scan = &obs[obs.len() - 2 * 4 - 3 - hs.len()..obs.len() - 2 * 4 - 3]; // the actor's scan ends the actor part
    let p = env.sim().base_state().position;
    let (s, c) = yaw.sin_cos();
    let mut distinct = std::collections::BTreeSet::new();
    for i in 0..hs.nx {
        for j in 0..hs.ny {
            let (lx, ly) = ((i as f32 - 8.0) * 0.1, (j as f32 - 5.0) * 0.1);
            let h = env.sim().terrain().height(p.x + c * lx - s * ly, p.y + s * lx + c * ly);
            let want = (p.z - 0.5 - h).clamp(-1.0, 1.0) * 5.0;
            assert!((scan[i * hs.ny + j] - want).abs() < 1e-4, "point ({i}, {j}): {} vs {want}", scan[i * hs.ny + j]);
            distinct.insert((h * 1000.0).round() as i64);
        }
    }
    assert!(distinct.len() >= 4, "the scan should cross several steps: {distinct:?}");
}

/// Pretends an episode ended with the base `moved` metres from its start after `seconds` at a
/// commanded speed of `speed`, then resets: returns the new level.
fn level_after(env: &mut StairsEnv, moved: f32, speed: f64, seconds: f64) -> usize {
    let c = env.core_mut();
    let o = c.origin;
    let z = c.spawn_height(o.x + moved, o.y, 0.0);
    c.place(BaseState::at(Vector::new(o.x + moved, o.y, z)));
    c.stats.time = seconds;
    c.stats.commanded_distance = speed * seconds;
    c.episode_ended = true;
    env.reset(None);
    env.core().level.unwrap()
}

#[test]
fn curriculum_promotes_far_walkers_and_demotes_short_ones() {
    let mut env = stairs_env(true);
    env.set_level(3);
    env.reset(Some(0));
    assert_eq!(level_after(&mut env, 4.5, 0.5, 20.0), 4, "walked past half a tile: up");
    assert_eq!(level_after(&mut env, 1.0, 0.5, 20.0), 3, "1 m of the 10 m asked: down");
    assert_eq!(level_after(&mut env, 1.0, 0.5, 20.0), 2, "1 m of the 10 m asked: down");
    assert_eq!(level_after(&mut env, 3.5, 0.3, 20.0), 2, "3.5 m of 6 m asked, less than half a tile: stay");
    // a fall after 2 s at 0.5 m/s is judged against the full episode (10 m asked)
    assert_eq!(level_after(&mut env, 0.5, 0.5, 2.0), 1, "fell early: down");
    env.set_level(0);
    env.reset(None);
    assert_eq!(level_after(&mut env, 0.0, 1.0, 20.0), 0, "floored at 0");
    // passing the top level sends the robot to a random level
    env.set_level(8);
    env.reset(None);
    let l = level_after(&mut env, 4.5, 0.5, 20.0);
    assert!(l < 9, "level {l}");
    // a reset in mid-episode (not ended) changes nothing
    env.set_level(5);
    env.reset(None);
    let c = env.core_mut();
    c.stats.time = 20.0;
    c.stats.commanded_distance = 10.0;
    env.reset(None);
    assert_eq!(env.core().level, Some(5));
    assert_eq!(env.core().distance_level_change(), LevelChange::Stay, "nothing asked, nothing walked");
}

#[test]
fn step_edges_are_found_within_the_distance_and_not_mid_tread() {
    let env = stairs_env(false);
    let t = env.sim().terrain();
    let tile = t.tile(4, 0).unwrap().clone();
    let (cx, cy) = (tile.origin.x, tile.origin.y);
    // first riser of a stairs-up tile at 1.5 m (platform 3 m) from the centre, treads 0.3 m
    assert!(near_step_edge(t, cx + 1.5 - 0.03, cy, 0.05));
    assert!(near_step_edge(t, cx + 1.5 + 0.03, cy, 0.05));
    assert!(!near_step_edge(t, cx + 1.5 + 0.15, cy, 0.05), "mid-tread");
    assert!(!near_step_edge(t, cx, cy, 0.05), "centre platform");
}

#[test]
fn levels_survive_a_checkpoint_through_the_env_state() {
    let mut env = stairs_env(true);
    env.set_level(7);
    let st = env.save_state().unwrap().expect("legged envs save their state");
    let mut other = stairs_env(true);
    other.load_state(&st).unwrap();
    assert_eq!(other.core().level, Some(7));
    let mut walk = WalkEnv::new(WalkConfig::default()).unwrap();
    let e = walk.load_state(&st).expect_err("a stairs state does not fit a walk env").to_string();
    assert!(e.contains("walk") || e.contains("state"), "{e}");
}

/// Runs `a` for `before` random-action steps, copies its state into `b` (built from the
/// same config), then steps both `after` steps with the same actions: every observation,
/// reward and flag must agree bit for bit, resets included.
fn assert_state_round_trip<E: Env>(mut a: E, mut b: E, before: usize, after: usize) {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let dim = a.action_space().dim();
    let mut act = || (0..dim).map(|_| rng.random_range(-1.0f32..1.0)).collect::<Vec<f32>>();
    a.reset(Some(3));
    b.reset(Some(99)); // a different state, overwritten by the load
    for _ in 0..before {
        let r = a.step(&act());
        if r.terminated || r.truncated {
            a.reset(None);
        }
    }
    let bytes = a.save_state().unwrap().expect("saves its state");
    b.load_state(&bytes).unwrap();
    assert_eq!(b.save_state().unwrap().unwrap(), bytes, "load → save gives the same bytes");
    let mut resets = 0;
    for k in 0..after {
        let u = act();
        let (sa, sb) = (a.step(&u), b.step(&u));
        let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&sa.obs), bits(&sb.obs), "observation differs at step {k}");
        assert_eq!((sa.reward.to_bits(), sa.terminated, sa.truncated), (sb.reward.to_bits(), sb.terminated, sb.truncated), "step {k}");
        if sa.terminated || sa.truncated {
            resets += 1;
            assert_eq!(bits(&a.reset(None)), bits(&b.reset(None)), "reset after step {k}");
        }
    }
    assert!(resets > 0, "the check should cross an episode end");
}

#[test]
fn a_saved_state_continues_bit_for_bit_on_every_task() {
    use crate::envs::tasks::beam::{Beam, BeamEnv};
    use crate::envs::tasks::stand_up::{StandUp, StandUpEnv};
    use crate::envs::tasks::walk::Walk;
    // short episodes so that the comparison crosses a reset; randomization and noise on
    let mut w = Walk::default_config();
    w.episode_length_s = 1.0;
    w.randomization.push_interval_s = (0.3, 0.5);
    assert_state_round_trip(WalkEnv::new(w.clone()).unwrap(), WalkEnv::new(w).unwrap(), 30, 80);
    let mut s = Stairs::default_config();
    s.episode_length_s = 1.0;
    assert_state_round_trip(StairsEnv::with_index(s.clone(), 1).unwrap(), StairsEnv::with_index(s, 1).unwrap(), 30, 80);
    let mut bx = BoxClimb::default_config();
    bx.episode_length_s = 1.0;
    assert_state_round_trip(BoxEnv::with_index(bx.clone(), 2).unwrap(), BoxEnv::with_index(bx, 2).unwrap(), 30, 80);
    let mut su = StandUp::default_config();
    su.episode_length_s = 1.0;
    assert_state_round_trip(StandUpEnv::new(su.clone()).unwrap(), StandUpEnv::new(su).unwrap(), 30, 80);
    let mut bm = Beam::default_config();
    bm.episode_length_s = 1.0;
    assert_state_round_trip(BeamEnv::with_index(bm.clone(), 0).unwrap(), BeamEnv::with_index(bm, 0).unwrap(), 30, 80);
}

#[test]
fn malformed_states_are_errors_and_change_nothing() {
    let mut env = WalkEnv::new(WalkConfig::default()).unwrap();
    env.reset(Some(1));
    let before = env.save_state().unwrap().unwrap();
    for bad in [&before[..before.len() / 2], &[][..], &[7u8; 40][..]] {
        assert!(env.load_state(bad).is_err(), "{} bytes accepted", bad.len());
        assert_eq!(env.save_state().unwrap().unwrap(), before, "a rejected state changed the env");
    }
    let mut extra = before.clone();
    extra.push(0);
    let e = env.load_state(&extra).expect_err("trailing bytes").to_string();
    assert!(e.contains("left over"), "{e}");
}

#[test]
fn a_runner_checkpoint_carries_the_terrain_levels() {
    use crate::algos::{Runner, TrainConfig};
    let mut c = TrainConfig::default();
    c.runner.num_envs = 3;
    c.runner.progress = false;
    c.ppo.num_steps_per_env = 4;
    c.ppo.actor_hidden_dims = vec![8];
    c.ppo.critic_hidden_dims = vec![8];
    let mut cfg = Stairs::default_config();
    cfg.curriculum.max_init_level = 8;
    let make = |i| StairsEnv::with_index(cfg.clone(), i).unwrap();
    let mut a = Runner::new(c.clone(), make).unwrap();
    for (i, l) in [(0, 6), (1, 2), (2, 8)] {
        a.env.env_mut(i).unwrap().set_level(l);
    }
    let ck = a.checkpoint().unwrap();
    let mut b = Runner::new(c, make).unwrap();
    b.restore(&ck).unwrap();
    let levels: Vec<Option<usize>> = (0..3).map(|i| b.env.env(i).unwrap().core().level).collect();
    assert_eq!(levels, vec![Some(6), Some(2), Some(8)]);
}

/// Reference state initialization puts the robot in an expert frame, and the env's AMP
/// observation of that state equals the frame's own (`motion::Frame::amp_obs_into`): the
/// discriminator compares like with like.
#[test]
fn reset_from_a_motion_frame_gives_that_frames_amp_observation() {
    use crate::motion::{MotionClip, MotionLibrary, load_mocap_go2};
    use crate::sim::Robot;
    use rand::SeedableRng;
    let cfg = WalkConfig { observation_noise: false, ..WalkConfig::default() };
    let robot = Robot::load(&cfg.sim.robot).unwrap();
    let lib = load_mocap_go2(&robot).unwrap();
    // one frame as a two-frame clip, so that the sampled frame is known
    let f = lib.clips()[0].frame_at(0.5);
    let clip = MotionClip {
        name: "one".into(),
        frame_duration: 1.0,
        weight: 1.0,
        loop_mode: crate::motion::LoopMode::Clamp,
        frames: vec![f.clone(), f.clone()],
    };
    let one = std::sync::Arc::new(MotionLibrary::new(vec![clip]).unwrap());
    let mut env = WalkEnv::new(cfg).unwrap();
    env.set_reference_motion(one, 1.0).unwrap();
    env.reset(Some(3));
    let mut got = vec![0.0; env.amp_obs_dim()];
    env.amp_obs_into(&mut got);
    let want = f.amp_obs();
    assert_eq!(got.len(), want.len());
    let (nj, nf) = (12, 4);
    let max_diff = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
    assert!(max_diff(&got[..nj], &want[..nj]) < 1e-5, "joint positions");
    assert!(
        max_diff(&got[nj..nj + 3 * nf], &want[nj..nj + 3 * nf]) < 2e-3,
        "feet in the base frame: {:?} vs {:?}",
        &got[nj..nj + 12],
        &want[nj..nj + 12]
    );
    let k = nj + 3 * nf;
    assert!(
        max_diff(&got[k..k + 6], &want[k..k + 6]) < 1e-3,
        "base velocities (base frame): {:?} vs {:?}",
        &got[k..k + 6],
        &want[k..k + 6]
    );
    assert!(max_diff(&got[k + 6..k + 6 + nj], &want[k + 6..k + 6 + nj]) < 1e-4, "joint velocities");
    assert!((got[k + 6 + nj] - want[k + 6 + nj]).abs() < 1e-3, "base height {} vs {}", got[k + 6 + nj], want[k + 6 + nj]);
    // and the motions must fit the robot
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let _ = lib.sample_frame(&mut rng);
    let three_joints = MotionLibrary::new(vec![MotionClip {
        name: "x".into(),
        frame_duration: 1.0,
        weight: 1.0,
        loop_mode: crate::motion::LoopMode::Clamp,
        frames: vec![crate::motion::Frame { joint_pos: vec![0.0; 3], joint_vel: vec![0.0; 3], ..f.clone() }; 2],
    }]);
    if let Ok(l) = three_joints {
        assert!(env.set_reference_motion(std::sync::Arc::new(l), 1.0).is_err(), "a clip of another robot is rejected");
    }
}

#[test]
fn slow_planar_commands_become_turns_in_place() {
    // default ranges: vx ∈ ±1, vy ∈ ±0.5, yaw ∈ ±1, dead band 0.2 m/s, 5 % standing,
    // 10 % of the other draws at an extreme (8 corners, 2 full-rate turns in place)
    let mut env = WalkEnv::new(WalkConfig::default()).unwrap();
    env.reset(Some(7));
    let (n, mut turns, mut stands, mut slow, mut corners, mut full_turns) = (20_000, 0, 0, 0, 0, 0);
    for _ in 0..n {
        env.core_mut().sample_velocity_command();
        let c = env.command();
        let v = c[0].hypot(c[1]);
        if v == 0.0 && c[2] != 0.0 {
            turns += 1;
            full_turns += (c[2].abs() == 1.0) as usize;
        } else if c == [0.0; 3] {
            stands += 1;
        } else if v < 0.2 {
            slow += 1;
        } else if c[0].abs() == 1.0 && c[1].abs() == 0.5 && c[2].abs() == 1.0 {
            corners += 1;
        }
    }
    assert_eq!(slow, 0, "no planar command below the dead band survives");
    // P(turn) = 0.95 · (0.9 · π·0.2²/2 + 0.1 · 0.2) ≈ 0.0727 of which full rate 0.95 · 0.1 · 0.2
    // = 0.019, P(stand) = 0.05, P(corner) = 0.95 · 0.1 · 0.8 = 0.076
    let f = |k: usize| k as f64 / n as f64;
    let (pt, pf, ps, pc) = (f(turns), f(full_turns), f(stands), f(corners));
    assert!((pt - 0.0727).abs() < 0.006, "turns in place: {pt}");
    assert!((pf - 0.019).abs() < 0.004, "full-rate turns in place: {pf}");
    assert!((ps - 0.05).abs() < 0.006, "standing: {ps}");
    assert!((pc - 0.076).abs() < 0.007, "corners: {pc}");
    // with the dead band off, slow commands come back and turns in place are gone
    let cfg = WalkConfig {
        commands: crate::envs::legged::Commands { min_lin_vel_xy: 0.0, rel_corner_envs: 0.0, ..Default::default() },
        ..WalkConfig::default()
    };
    let mut env = WalkEnv::new(cfg).unwrap();
    env.reset(Some(7));
    let slow = (0..n)
        .filter(|_| {
            env.core_mut().sample_velocity_command();
            let c = env.command();
            c[0].hypot(c[1]) < 0.2 && c != [0.0; 3]
        })
        .count();
    assert!((slow as f64 / n as f64 - 0.0597).abs() < 0.006, "{slow}");
}

#[test]
fn extreme_commands_visit_all_eight_corners_and_both_full_turns() {
    let mut env = WalkEnv::new(WalkConfig::default()).unwrap();
    env.reset(Some(3));
    let (mut seen, mut turns) = (std::collections::BTreeSet::new(), std::collections::BTreeSet::new());
    for _ in 0..5_000 {
        env.core_mut().sample_velocity_command();
        let c = env.command();
        if c[0].abs() == 1.0 && c[1].abs() == 0.5 && c[2].abs() == 1.0 {
            seen.insert((c[0] > 0.0, c[1] > 0.0, c[2] > 0.0));
        }
        if c[0] == 0.0 && c[1] == 0.0 && c[2].abs() == 1.0 {
            turns.insert(c[2] > 0.0);
        }
    }
    assert_eq!(seen.len(), 8, "{seen:?}");
    assert_eq!(turns.len(), 2, "{turns:?}");
    // a forward-only range has no turn in place: the "turn" extremes keep vx at its lowest
    let cfg = WalkConfig {
        commands: crate::envs::legged::Commands {
            lin_vel_x: (0.5, 1.0),
            rel_standing_envs: 0.0,
            rel_corner_envs: 1.0,
            ..Default::default()
        },
        ..WalkConfig::default()
    };
    let mut env = WalkEnv::new(cfg).unwrap();
    env.reset(Some(3));
    let mut turns = 0;
    for _ in 0..500 {
        env.core_mut().sample_velocity_command();
        let c = env.command();
        assert!((0.5..=1.0).contains(&c[0]), "{c:?} leaves the box");
        turns += (c[1] == 0.0) as usize;
    }
    assert!((60..140).contains(&turns), "{turns} of 500 draws are the two turns (expected 100)");
    let cfg =
        WalkConfig { commands: crate::envs::legged::Commands { rel_corner_envs: 1.5, ..Default::default() }, ..WalkConfig::default() };
    let e = WalkEnv::new(cfg).err().expect("must be rejected").to_string();
    assert!(e.contains("commands.rel_corner_envs"), "{e}");
}

#[test]
fn a_negative_dead_band_is_an_error_naming_the_field() {
    let cfg =
        WalkConfig { commands: crate::envs::legged::Commands { min_lin_vel_xy: -0.1, ..Default::default() }, ..WalkConfig::default() };
    let e = WalkEnv::new(cfg).err().expect("must be rejected").to_string();
    assert!(e.contains("commands.min_lin_vel_xy"), "{e}");
}

#[test]
fn feet_air_time_pays_on_walking_and_turning_commands_but_not_on_standing() {
    let mut env = WalkEnv::new(WalkConfig::default()).unwrap();
    env.reset(Some(0));
    let c = env.core_mut();
    c.first_contact.fill(false);
    (c.first_contact[0], c.first_contact[3]) = (true, true);
    (c.touchdown_air_time[0], c.touchdown_air_time[3]) = (0.7, 0.4);
    let walking = (0.7 - 0.5) + (0.4 - 0.5);
    let turning = (0.7 - 0.2) + (0.4 - 0.2);
    for (cmd, want) in [
        ([0.5, 0.0, 0.0], walking),
        ([0.5, 0.0, 1.0], walking),
        ([0.0, 0.0, 1.0], turning),
        ([0.05, 0.0, -0.2], turning),
        ([0.0, 0.0, 0.0], 0.0),
        ([0.05, 0.05, 0.05], 0.0),
    ] {
        c.command = cmd;
        let r = c.feet_air_time(0.5, 0.2);
        assert!((r - want).abs() < 1e-6, "command {cmd:?}: {r} against {want}");
    }
}

/// `actor_obs` hands the actor the named values of the full observation, in the full order
/// whatever the order asked, with their names; the critic's privileged observation is the
/// full one's.
#[test]
fn actor_obs_selects_named_values_in_observation_order_and_the_critic_keeps_all() {
    let full_cfg = WalkConfig { observation_noise: false, ..WalkConfig::default() };
    let mut full = WalkEnv::new(full_cfg.clone()).unwrap();
    let names = crate::envs::feature_names(&full.observation_terms());
    let wanted =
        ["joint_vel.FL_calf_joint", "base_ang_vel.z", "projected_gravity.x", "joint_vel.FR_calf_joint", "last_action.RL_hip_joint"];
    let cfg = WalkConfig { actor_obs: wanted.iter().map(|s| s.to_string()).collect(), ..full_cfg };
    let mut part = WalkEnv::new(cfg).unwrap();
    assert_eq!(part.observation_space().dim(), wanted.len());
    let mut idx: Vec<usize> = wanted.iter().map(|w| names.iter().position(|n| n == w).unwrap()).collect();
    idx.sort_unstable();
    let expect: Vec<String> = idx.iter().map(|&i| names[i].clone()).collect();
    assert_eq!(crate::envs::feature_names(&part.observation_terms()), expect, "names in the full order");
    assert_eq!(part.privileged_space(), full.privileged_space(), "the critic keeps the full observation");
    let (a, b) = (full.reset(Some(3)), part.reset(Some(3)));
    assert_eq!(b, idx.iter().map(|&i| a[i]).collect::<Vec<_>>());
    let act: Vec<f32> = (0..12).map(|k| 0.1 * k as f32 - 0.5).collect();
    for _ in 0..5 {
        let (x, y) = (full.step(&act), part.step(&act));
        assert_eq!(y.obs, idx.iter().map(|&i| x.obs[i]).collect::<Vec<_>>());
        assert_eq!(y.info.privileged, x.info.privileged);
        assert_eq!(y.reward, x.reward);
    }
    // the layout's scales are the full layout's
    let t = part.observation_terms();
    assert_eq!(t.iter().map(|t| t.len).sum::<usize>(), wanted.len());
    // the two calves are not adjacent in the full layout: two one-value terms
    let jv: Vec<_> = t.iter().filter(|t| t.name == "joint_vel").collect();
    assert!(jv.len() == 2 && jv.iter().all(|t| t.len == 1 && t.scale == vec![0.05]), "{t:?}");
    assert!(t.windows(2).all(|w| w[0].start + w[0].len == w[1].start), "the terms tile the observation: {t:?}");
}

#[test]
fn actor_obs_errors_name_the_value_and_the_mirror_needs_both_sides() {
    let cfg = |names: &[&str]| WalkConfig { actor_obs: names.iter().map(|s| s.to_string()).collect(), ..WalkConfig::default() };
    let e = WalkEnv::new(cfg(&["joint_vel.no_such_joint"])).err().expect("unknown value").to_string();
    assert!(e.contains("actor_obs") && e.contains("no_such_joint"), "{e}");
    let e = WalkEnv::new(cfg(&["base_ang_vel.z", "base_ang_vel.z"])).err().expect("twice").to_string();
    assert!(e.contains("twice"), "{e}");
    // both calves and yaw rate: closed under the mirror, which maps FR ↔ FL and flips ω_z
    let env = WalkEnv::new(cfg(&["joint_vel.FR_calf_joint", "joint_vel.FL_calf_joint", "base_ang_vel.z"])).unwrap();
    let m = env.mirror().unwrap();
    assert_eq!(m.obs.src, vec![0, 2, 1]);
    assert_eq!(m.obs.sign, vec![-1.0, 1.0, 1.0]);
    let env = WalkEnv::new(cfg(&["joint_vel.FR_calf_joint", "base_ang_vel.z"])).unwrap();
    let Err(e) = env.mirror() else { panic!("the FL calf is missing from the selection") };
    let e = e.to_string();
    assert!(e.contains("joint_vel.FL_calf_joint"), "{e}");
}

/// `obs_history`: the actor observation is the current row and the previous rows, most
/// recent first, each exactly as the actor saw it (noise included); a reset fills the past
/// with the first row; the layout names the block, the mirror maps every row as the current
/// one, the critic does not see it, and the saved state carries it.
#[test]
fn obs_history_appends_the_past_rows_most_recent_first() {
    let h = 3;
    let plain = WalkEnv::new(WalkConfig::default()).unwrap();
    let d = plain.observation_space().dim();
    let mut env = WalkEnv::new(WalkConfig { obs_history: h, ..WalkConfig::default() }).unwrap();
    assert_eq!(env.observation_space().dim(), d * (h + 1));
    assert_eq!(env.privileged_space(), plain.privileged_space(), "the critic's observation has no history");
    let first = env.reset(Some(5));
    for k in 1..=h {
        assert_eq!(first[k * d..(k + 1) * d], first[..d], "after a reset every past row is the first one");
    }
    let mut rows = vec![first[..d].to_vec()];
    let act: Vec<f32> = (0..12).map(|k| 0.05 * k as f32 - 0.3).collect();
    for t in 1..8usize {
        let o = env.step(&act).obs;
        for k in 1..=h {
            assert_eq!(o[k * d..(k + 1) * d], rows[t.saturating_sub(k)][..], "step {t}, row t-{k}");
        }
        rows.push(o[..d].to_vec());
    }
    // the current row is the plain env's observation, noise and all
    let mut plain = WalkEnv::new(WalkConfig::default()).unwrap();
    let mut env2 = WalkEnv::new(WalkConfig { obs_history: h, ..WalkConfig::default() }).unwrap();
    assert_eq!(plain.reset(Some(9))[..], env2.reset(Some(9))[..d]);
    for _ in 0..5 {
        assert_eq!(plain.step(&act).obs[..], env2.step(&act).obs[..d]);
    }
    let terms = env.observation_terms();
    let last = terms.last().unwrap();
    assert_eq!((last.name.as_str(), last.start, last.len), ("obs_history", d, h * d));
    let names = crate::envs::feature_names(&terms);
    assert_eq!(names[d], "obs_history.t-1:base_lin_vel.x");
    assert_eq!(names.len(), d * (h + 1));
    let m = env.mirror().unwrap();
    let m0 = plain.mirror().unwrap();
    for k in 0..=h {
        for i in 0..d {
            assert_eq!((m.obs.src[k * d + i], m.obs.sign[k * d + i]), (m0.obs.src[i] + k * d, m0.obs.sign[i]));
        }
    }
    let mut cfg = WalkConfig { obs_history: h, ..WalkConfig::default() };
    cfg.episode_length_s = 1.0;
    assert_state_round_trip(WalkEnv::new(cfg.clone()).unwrap(), WalkEnv::new(cfg).unwrap(), 30, 80);
    // a state of an env without the history is refused
    let other = plain.save_state().unwrap().unwrap();
    let e = env.load_state(&other).expect_err("another config").to_string();
    assert!(e.contains("history"), "{e}");
    let e = WalkEnv::new(WalkConfig { obs_history: 5000, ..WalkConfig::default() }).err().expect("too long").to_string();
    assert!(e.contains("obs_history"), "{e}");
}
