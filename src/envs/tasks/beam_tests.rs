//! Tests of the beam task.

use super::*;
use crate::envs::{VecEnv, check_env};
use crate::sim::BaseState;
use rand::{Rng, SeedableRng};
use rapier3d::prelude::Rotation;

fn cfg() -> BeamConfig {
    let mut c = Beam::default_config();
    c.randomization.enabled = false;
    c.observation_noise = false;
    c
}

/// An env reset onto terrain level `level` (curriculum off).
fn env_at(level: usize) -> BeamEnv {
    let mut c = cfg();
    c.curriculum.enabled = false;
    let mut e = BeamEnv::new(c).unwrap();
    e.set_level(level);
    e.reset(Some(0));
    e
}

/// Places the robot at world `(x, y)` with heading `yaw`, in the default pose on the surface.
fn place(e: &mut BeamEnv, x: f32, y: f32, yaw: f32) {
    let z = e.core().spawn_height(x, y, yaw);
    e.core_mut().place(BaseState { orientation: Rotation::from_rotation_z(yaw), ..BaseState::at(Vector::new(x, y, z)) });
}

#[test]
fn the_beam_state_follows_the_papers_conventions() {
    let c = Course { centre_y: 4.0, start: 0.0, tip: 2.0, end: 4.0, stop: 8.0, width: 0.1, platform_width: 1.5, depth: 0.5 };
    let d = 0.7;
    let near = |a: [f32; 4], b: [f32; 4]| a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5);
    // on the start platform, far from the beam: neither end in range
    assert!(near(c.state(1.0, 4.1, 0.05, d), [0.05, 0.1, -d, -d]));
    // approaching the tip: it is 0.4 m ahead
    assert!(near(c.state(1.6, 3.9, -0.1, d), [-0.1, -0.1, -0.4, -d]));
    // half on the beam (base 0.25 m past the tip): 0 < x_t < d, the end out of range
    let s = c.state(2.25, 4.0, 0.0, d);
    assert!(near(s, [0.0, 0.0, 0.25, -d]) && s[2] > 0.0 && s[2] < d);
    // mid-beam: both ends out of range
    assert!(near(c.state(3.0, 4.02, 0.0, d), [0.0, 0.02, -d, -d]));
    // near the end (0.3 m before it) and past it
    assert!(near(c.state(3.7, 4.0, 0.0, d), [0.0, 0.0, -d, -0.3]));
    assert!(near(c.state(4.5, 4.0, 0.0, d), [0.0, 0.0, -d, 0.5]));
    // cross-track and heading: clipped and wrapped
    assert!(near(c.state(3.0, 6.0, 0.0, d), [0.0, d, -d, -d]));
    let turned = c.state(3.0, 4.0, 3.0 * std::f32::consts::PI / 2.0, d);
    assert!((turned[0] + std::f32::consts::FRAC_PI_2).abs() < 1e-5, "{turned:?}");

    // the env's observation holds the same state for a robot placed on the course
    let mut e = env_at(9);
    let course = *e.task().course();
    let (x, y) = (course.tip + 0.3, course.centre_y + 0.02);
    place(&mut e, x, y, 0.1);
    let want = course.state(x, y, 0.1, 0.7);
    let got = e.task().beam_state(e.core());
    assert!(near(got, want), "{got:?} vs {want:?}");
    let obs = e.step(&[0.0; 12]).obs;
    let layout = e.observation_terms();
    let t = layout.iter().find(|t| t.name == "beam_state").expect("the layout names the beam state");
    assert_eq!(t.len, 4);
    let seen: [f32; 4] = obs[t.start..t.start + 4].try_into().unwrap();
    assert!(near(seen, e.task().beam_state(e.core())));
}

#[test]
fn the_curriculum_stages_and_a_soft_width_that_only_shrinks() {
    let p = BeamParams::default();
    assert_eq!(p.stage(0).phase, 1);
    assert_eq!(p.stage(1), Stage { phase: 2, soft_width: 0.40 });
    assert!((p.stage(8).soft_width - 0.03).abs() < 1e-6 && p.stage(8).phase == 2);
    assert_eq!(p.stage(9), Stage { phase: 3, soft_width: 0.03 });
    // scripted episodes: a good one promotes (phase 1 on tracking alone, phase 2 also needs
    // the feet inside), a bad one holds; phase 3 is final
    let mut c = cfg();
    c.curriculum.enabled = true;
    let mut e = BeamEnv::new(c).unwrap();
    let steps = (0.95 * e.config().episode_length_s / e.core().policy_dt) as usize;
    let script_cross = |e: &BeamEnv, tracking: f32, inside: f32, fell: bool, cross: f32| {
        let mut b = Beam::new(e.core()).unwrap();
        b.stage = e.config().task.stage(e.core().level.unwrap());
        b.steps = steps;
        b.sum_track = tracking * steps as f32;
        b.sum_cross = cross * steps as f32;
        b.stance_steps = 1000;
        b.inside_steps = (inside * 1000.0) as u32;
        b.fell = fell;
        b.level_change(e.core())
    };
    let script = |e: &BeamEnv, tracking: f32, inside: f32, fell: bool| script_cross(e, tracking, inside, fell, 0.05);
    let mut widths = vec![];
    let mut level = 0;
    for episode in 0..40 {
        e.set_level(level);
        e.reset(Some(episode));
        widths.push(e.task().stage().soft_width);
        assert_eq!(script(&e, 0.4, 1.0, false), LevelChange::Stay, "poor tracking holds the level");
        assert_eq!(script(&e, 0.9, 1.0, true), LevelChange::Stay, "a fall holds the level");
        assert_eq!(script_cross(&e, 0.9, 1.0, false, 0.3), LevelChange::Stay, "drifting off the centre line holds the level");
        let feet_out = script(&e, 0.9, 0.5, false);
        assert_eq!(feet_out, if level == 0 { LevelChange::Up } else { LevelChange::Stay }, "level {level}");
        if script(&e, 0.9, 0.95, false) == LevelChange::Up {
            level += 1;
        }
    }
    assert_eq!(level, 9, "the scripted run reaches phase 3 and stays there");
    assert!(widths.windows(2).all(|w| w[1] <= w[0]), "{widths:?}");
    assert!(widths.iter().all(|&w| w >= 0.03 - 1e-6), "{widths:?}");
    assert!((widths.last().unwrap() - 0.03).abs() < 1e-6);
    // the metrics follow the level
    let m = e.metric_names().to_vec();
    assert_eq!(m, ["terrain_level", "phase", "soft_beam_width"]);
    let mut out = [0.0f32; 3];
    e.metrics_into(&mut out);
    assert_eq!(out, [9.0, 3.0, 0.03]);
}

#[test]
fn stepping_off_the_elevated_beam_ends_the_episode_but_not_on_the_flat_course() {
    for (level, ends) in [(9, true), (4, false)] {
        let mut e = env_at(level);
        let c = *e.task().course();
        assert_eq!(c.depth > 0.0, ends);
        // mid-beam, 25 cm to the side: over the pit on the elevated course
        place(&mut e, 0.5 * (c.tip + c.end), c.centre_y + 0.25, 0.0);
        let mut ended = false;
        for _ in 0..50 {
            if e.step(&[0.0; 12]).terminated {
                ended = true;
                break;
            }
        }
        assert_eq!(ended, ends, "level {level}");
    }
    // standing on the end platform is a crossing; standing on the start platform is not
    let mut e = env_at(9);
    let c = *e.task().course();
    place(&mut e, c.end + 0.8, c.centre_y, 0.0);
    e.step(&[0.0; 12]);
    assert!(e.task().crossed(e.core()));
    place(&mut e, 0.5 * (c.start + c.tip), c.centre_y, 0.0);
    e.step(&[0.0; 12]);
    assert!(!e.task().crossed(e.core()));
}

#[test]
fn beam_env_passes_check_env_is_reproducible_and_rejects_bad_params() {
    let mut c = cfg();
    c.episode_length_s = 1.0;
    c.curriculum.enabled = false;
    check_env(&mut BeamEnv::new(c.clone()).unwrap()).unwrap();
    let trace = |threads: usize| {
        let mut c = Beam::default_config();
        c.episode_length_s = 1.0;
        let envs: Vec<BeamEnv> = (0..4).map(|i| BeamEnv::with_index(c.clone(), i).unwrap()).collect();
        let mut v = VecEnv::new(envs, 3, threads).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut out = Vec::new();
        let mut a = vec![0.0f32; 4 * 12];
        for _ in 0..120 {
            a.iter_mut().for_each(|x| *x = rng.random_range(-1.0..1.0));
            v.step(&a).unwrap();
            out.extend(v.obs().iter().chain(v.privileged().unwrap()).chain(v.rewards()).map(|x| x.to_bits()));
        }
        out
    };
    assert!(trace(1) == trace(2), "1- and 2-thread beam rollouts differ");
    // only_positive_rewards: random actions earn net penalties, the clip makes the reward 0
    let mut e = BeamEnv::new(cfg()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(2);
    let (mut clipped, mut min) = (0, f32::INFINITY);
    for _ in 0..100 {
        let a: Vec<f32> = (0..12).map(|_| rng.random_range(-1.0..1.0)).collect();
        let st = e.step(&a);
        min = min.min(st.reward);
        clipped += (st.info.terms[BEAM_TERMS.len() - 1] > 0.0) as usize;
        if st.terminated || st.truncated {
            e.reset(None);
        }
    }
    assert!(min > -1e-6 && clipped > 10, "min reward {min}, {clipped} clipped steps");
    type Edit = Box<dyn Fn(&mut BeamConfig)>;
    let cases: Vec<(Edit, &str)> = vec![
        (Box::new(|c| c.task.soft_width = (0.03, 0.4)), "task.soft_width"),
        (Box::new(|c| c.task.d_camera = 0.0), "task.d_camera"),
        (Box::new(|c| c.task.promote_inside = 1.5), "task.promote_inside"),
        (Box::new(|c| c.task.soft_levels = 3), "sim.terrain.rows"),
        (Box::new(|c| c.action_history = 1), "action_history"),
        (Box::new(|c| c.sim.terrain = Terrain::Flat { z: 0.0 }), "sim.terrain"),
    ];
    for (edit, field) in cases {
        let mut c = cfg();
        edit(&mut c);
        match BeamEnv::new(c) {
            Err(Error::Config { field: f, msg }) => assert_eq!(f, field, "{msg}"),
            Err(other) => panic!("{field}: {other}"),
            Ok(_) => panic!("{field}: accepted"),
        }
    }
}

#[test]
fn a_standing_policy_fails_the_evaluation_and_the_figures_are_consistent() {
    // zero actions hold the default pose at the start: no crossing, no fall
    let c = cfg();
    let r = evaluate(&c, 3, 0.25, 0.25, 5, None, |_, a| {
        a.fill(0.0);
        Ok(())
    })
    .unwrap();
    assert_eq!((r.episodes, r.runs.len()), (3, 3));
    assert_eq!(r.success_rate, 0.0);
    assert!(r.front_foot_to_centre_cm.0.is_nan(), "no successful run, no foot statistics");
    assert!(r.runs.iter().all(|run| run.start[0].abs() <= 0.25 && run.start[2].abs() <= 0.25));
    assert!(r.runs.windows(2).any(|w| w[0].start != w[1].start), "starts are drawn per episode");
    // every run (fewer than TRACED_RUNS) carries its trace: one row per step, standing still
    for run in &r.runs {
        let t = run.trace.as_ref().expect("traced");
        assert!(t.t.len() >= run.steps - 1 && t.t.len() == t.body.len() && t.t.len() == t.feet.len());
        let last = t.body[t.body.len() - 1];
        assert!(last[0].abs() < 0.2 && last[2] > 0.2 && (last[5] - run.start[2]).abs() < 0.1, "{last:?} from {:?}", run.start);
        assert!(t.feet[0][0][0] < 0.0, "the front feet start before the beam tip");
    }
}

#[test]
fn the_feet_terms_follow_the_soft_width_and_are_off_in_phase_1() {
    let term = |name: &str| BEAM_TERMS.iter().position(|t| *t == name).unwrap();
    let (inside, near) = (term("feet_inside_beam"), term("feet_near_center"));
    let mut values = vec![];
    for level in [0, 1, 8] {
        let mut e = env_at(level);
        let c = *e.task().course();
        place(&mut e, 0.5 * (c.start + c.tip), c.centre_y, 0.0);
        let mut st = e.step(&[0.0; 12]);
        for _ in 0..5 {
            st = e.step(&[0.0; 12]);
        }
        let dt = e.core().policy_dt;
        // the default stance: every foot on the ground, 10–20 cm beside the centre line
        let dys: Vec<f32> = e.core().feet_pos.iter().map(|p| (p.y - c.centre_y).abs()).collect();
        assert!(e.core().contacts.iter().all(|&b| b) && dys.iter().all(|&d| d > 0.08 && d < 0.2), "{dys:?}");
        let mean_sq = dys.iter().map(|d| d * d).sum::<f32>() / 4.0;
        values.push((level, st.info.terms[inside] / dt, st.info.terms[near] / dt, mean_sq));
    }
    let w = BeamWeights::default();
    let close = |a: f32, b: f32| (a - b).abs() < 1e-4 * (1.0 + b.abs());
    // phase 1: off; 40 cm: every foot inside, the centring pull only; 3 cm: every foot outside
    assert!(values[0].1 == 0.0 && values[0].2 == 0.0, "{values:?}");
    assert!(values[1].1 == 0.0 && close(values[1].2, w.feet_near_center * values[1].3), "{values:?}");
    assert!(close(values[2].1, w.feet_inside_beam) && close(values[2].2, w.feet_near_center * values[2].3), "{values:?}");
}

#[test]
fn beam_training_is_the_same_on_one_and_two_threads() {
    // three PPO iterations of 4 envs, curriculum and state noise on, 0.1 s episodes (so
    // every env resets several times per iteration and its level rule runs): every
    // parameter bit and every env's level agree
    use crate::algos::{Runner, TrainConfig};
    use crate::nets::Module;
    let run = |threads: usize| {
        let mut c = TrainConfig::default();
        c.runner.num_envs = 4;
        c.runner.progress = false;
        c.runner.threads = threads;
        c.runner.max_iterations = Some(3);
        c.ppo.update_threads = threads;
        c.ppo.num_steps_per_env = 8;
        c.ppo.actor_hidden_dims = vec![16];
        c.ppo.critic_hidden_dims = vec![16];
        let mut cfg = Beam::default_config();
        cfg.episode_length_s = 0.1;
        let mut r = Runner::new(c, |i| BeamEnv::with_index(cfg.clone(), i).unwrap()).unwrap();
        let bits = |r: &Runner<BeamEnv>| -> Vec<Vec<u32>> {
            r.ppo.policy.named_tensors().into_iter().map(|(_, t)| t.data().iter().map(|v| v.to_bits()).collect()).collect()
        };
        let init = bits(&r);
        r.learn().unwrap();
        let params = bits(&r);
        assert!(params != init, "the updates changed nothing");
        let levels: Vec<Option<usize>> = (0..4).map(|i| r.env.env(i).unwrap().core().level).collect();
        (params, levels)
    };
    let (a, b) = (run(1), run(2));
    assert!(a.0 == b.0, "1- and 2-thread beam training took different steps");
    assert_eq!(a.1, b.1);
}

/// The promotion out of the last soft level (onto the elevated beam) counts the stance feet
/// inside the real beam's width; the levels before it count them inside the soft beam.
#[test]
fn the_step_onto_the_elevated_beam_asks_for_the_feet_inside_the_real_beam() {
    let mut c = cfg();
    c.curriculum.enabled = true;
    let mut e = BeamEnv::new(c).unwrap();
    let last = e.config().task.soft_levels;
    for (level, inside) in [(last - 1, false), (last, true)] {
        e.set_level(level);
        e.reset(Some(0));
        let mut b = Beam::new(e.core()).unwrap();
        b.refresh_course(e.core());
        let centre = b.course().centre_y;
        // every stance foot 4 cm off the centre line: outside the 4.3 and 3 cm soft beams,
        // on the 10 cm beam
        let core = e.core_mut();
        for (k, p) in core.feet_pos.iter_mut().enumerate() {
            p.y = centre + if k % 2 == 0 { 0.04 } else { -0.04 };
        }
        core.contacts.fill(true);
        b.after_step(core);
        assert_eq!(b.stance_steps, 4);
        assert_eq!(b.inside_steps == 4, inside, "level {level}");
        assert_eq!(b.inside_steps, if inside { 4 } else { 0 }, "level {level}");
    }
    let mut bad = cfg();
    bad.task.promote_final_width = 0.0;
    let e = BeamEnv::new(bad).err().expect("a zero width").to_string();
    assert!(e.contains("promote_final_width"), "{e}");
}
