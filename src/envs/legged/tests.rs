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

use crate::envs::tasks::box_climb::{BoxClimb, BoxConfig, BoxEnv};
use crate::envs::tasks::stairs::{Stairs, StairsConfig, StairsEnv};
use crate::envs::legged::Task;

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
    let mut s: StairsConfig = Stairs::default_config();
    s.episode_length_s = 1.0;
    check_env(&mut StairsEnv::new(s.clone()).unwrap()).unwrap();
    let mut b: BoxConfig = BoxClimb::default_config();
    b.episode_length_s = 1.0;
    check_env(&mut BoxEnv::new(b).unwrap()).unwrap();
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
