//! Physics throughput of one quadruped on one thread, and the configuration comparison of
//! `docs/physics.md`.
//!
//! `cargo bench --bench sim` prints one JSON object per line (default configuration).
//! `cargo bench --bench sim -- --compare` prints the markdown table of configurations
//! (throughput and the 30 s stand test of each).

use std::time::Instant;

use legged_rl::sim::{JointModel, MotorModel, QuadrupedSim, SimConfig};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

struct Stand {
    z2: f32,
    dz: f32,
    min_up: f32,
    drift: f32,
    failed: bool,
}

/// Stand 30 s at the default pose: height range relative to t = 2 s, min up_z, and the joint
/// creep max |q(t) − q(5 s)| over 5–30 s (the static PD sag of ≈ 0.25 rad is not creep, and the
/// slow settling oscillation of Kp 25 / Kd 0.5 lasts until ≈ 4 s).
fn stand(cfg: &SimConfig, seconds: f32) -> Stand {
    let mut sim = QuadrupedSim::new(cfg.clone(), 0).expect("sim");
    let q0 = sim.default_pose();
    let steps = (seconds / (cfg.dt * cfg.decimation as f32)).round() as usize;
    let two = (2.0 / (cfg.dt * cfg.decimation as f32)).round() as usize;
    let five = (5.0 / (cfg.dt * cfg.decimation as f32)).round() as usize;
    let mut r = Stand { z2: 0.0, dz: 0.0, min_up: 1.0, drift: 0.0, failed: false };
    let mut q2 = q0.clone();
    for k in 0..steps {
        if sim.step(&q0) != &legged_rl::sim::SimStatus::Ok {
            r.failed = true;
            break;
        }
        let b = sim.base_state();
        if k + 1 == two {
            r.z2 = b.position.z;
        }
        if k + 1 == five {
            q2 = sim.joint_pos().to_vec();
        }
        if k + 1 >= two {
            r.dz = r.dz.max((b.position.z - r.z2).abs());
            r.min_up = r.min_up.min((b.orientation * legged_rl::sim::world_up()).z);
            let q = sim.joint_pos();
            for i in 0..(12 * (k + 1 >= five) as usize) {
                r.drift = r.drift.max((q[i] - q2[i]).abs());
            }
        }
    }
    r
}

/// Physics steps per wall second: `standing` holds the default pose, otherwise random targets.
fn throughput(cfg: &SimConfig, standing: bool, seconds: f32) -> (f64, usize, f32) {
    let mut sim = QuadrupedSim::new(cfg.clone(), 0).expect("sim");
    let q0 = sim.default_pose();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let policy_steps = (seconds / (cfg.dt * cfg.decimation as f32)) as usize;
    for _ in 0..50 {
        sim.step(&q0);
    }
    let mut n = 0usize;
    let mut fails = 0usize;
    let mut jerr: f32 = 0.0;
    let t = Instant::now();
    let mut target = q0.clone();
    for k in 0..policy_steps {
        target.copy_from_slice(&q0);
        if !standing {
            for q in target.iter_mut() {
                *q += 0.25 * rng.random_range(-1.0f32..1.0);
            }
        }
        let failed = sim.step(&target) != &legged_rl::sim::SimStatus::Ok;
        fails += failed as usize;
        if k % 25 == 0 {
            jerr = jerr.max(sim.joint_error());
        }
        if failed || (k % 500 == 499 && !standing) {
            let z = sim.standing_height(&q0);
            sim.reset(legged_rl::sim::BaseState::at(legged_rl::sim::Vec3::new(0.0, 0.0, z)), &q0, &[0.0; 12]);
        }
        n += cfg.decimation;
    }
    (n as f64 / t.elapsed().as_secs_f64(), fails, jerr)
}

fn configs() -> Vec<(String, SimConfig)> {
    let mut out = Vec::new();
    let base = SimConfig::default();
    for (jm, name) in [(JointModel::Impulse, "impulse"), (JointModel::Multibody, "multibody")] {
        for mm in [MotorModel::Explicit, MotorModel::ImplicitMotor] {
            for it in [1usize, 2, 4, 8] {
                if jm == JointModel::Multibody && it == 8 {
                    continue;
                }
                let mut c = base.clone();
                c.joint_model = jm;
                c.motor_model = mm;
                c.solver_iterations = it;
                let m = if mm == MotorModel::Explicit { "explicit PD" } else { "implicit motor" };
                out.push((format!("{name}, {m}, {it} it, dt 5 ms"), c));
            }
        }
    }
    let imp = |it: usize| {
        let mut c = base.clone();
        c.solver_iterations = it;
        c
    };
    let mut c = imp(1);
    c.warmstart_joints = true;
    out.push(("impulse, explicit PD, 1 it + warmstart_joints".into(), c));
    let mut c = imp(2);
    c.warmstart_joints = true;
    out.push(("impulse, explicit PD, 2 it + warmstart_joints".into(), c));
    let mut c = imp(1);
    c.pgs_iterations = 2;
    out.push(("impulse, explicit PD, 1 it × 2 PGS".into(), c));
    let mut c = imp(1);
    c.pgs_iterations = 2;
    c.warmstart_joints = true;
    out.push(("impulse, explicit PD, 1 it × 2 PGS + warmstart_joints".into(), c));
    let mut c = imp(1);
    c.dt = 0.0025;
    c.decimation = 8;
    out.push(("impulse, explicit PD, 1 it, dt 2.5 ms".into(), c));
    let mut c = imp(2);
    c.contact_recycling = false;
    out.push(("impulse, explicit PD, 2 it, no contact recycling".into(), c));
    let mut c = imp(2);
    c.self_collision = true;
    out.push(("impulse, explicit PD, 2 it, self-collision on".into(), c));
    out
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    if args.iter().any(|a| a == "--compare") {
        println!(
            "| configuration | physics steps/s (stand) | steps/s (random targets) | realtime × | stand 30 s | height drift | min up_z | joint drift | random targets: blow-ups, max joint error |"
        );
        println!("|---|---|---|---|---|---|---|---|---|");
        let filter = args.iter().position(|a| a == "--only").map(|i| args[i + 1].clone());
        for (name, cfg) in configs() {
            if let Some(f) = &filter
                && !f.split('|').any(|p| name.contains(p))
            {
                continue;
            }
            let (sps, _, _) = throughput(&cfg, true, 10.0);
            let (spr, fails, jerr) = throughput(&cfg, false, 10.0);
            let s = stand(&cfg, 30.0);
            let pass = !s.failed && s.dz < 0.02 && s.min_up > 0.9 && s.drift < 0.05;
            println!(
                "| {name} | {sps:.0} | {spr:.0} | {:.0} | {} | {:.1} mm | {:.4} | {:.3} rad | {fails}, {:.1} mm |",
                sps * cfg.dt as f64,
                if pass { "pass" } else { "FAIL" },
                s.dz * 1000.0,
                s.min_up,
                s.drift,
                jerr * 1000.0
            );
        }
        return;
    }
    let cfg = SimConfig::default();
    let desc = format!("{:?}/{:?}/{} it/dt {}", cfg.joint_model, cfg.motor_model, cfg.solver_iterations, cfg.dt);
    if wanted(&args, "physics") {
        let (sps, _, _) = throughput(&cfg, true, 10.0);
        let (spr, _, _) = throughput(&cfg, false, 10.0);
        for (scenario, v) in [("stand", sps), ("random_targets", spr)] {
            println!(
                "{{\"bench\": \"physics_steps_per_s\", \"value\": {v:.0}, \"unit\": \"steps/s\", \"scenario\": \"{scenario}\", \"threads\": 1, \"config\": \"{desc}\"}}"
            );
            println!(
                "{{\"bench\": \"realtime_factor\", \"value\": {:.1}, \"unit\": \"x\", \"scenario\": \"{scenario}\", \"threads\": 1, \"config\": \"{desc}\"}}",
                v * cfg.dt as f64
            );
        }
    }
    if wanted(&args, "env_steps") {
        use legged_rl::envs::tasks::{BoxClimb, Stairs, StandUp, Walk};
        let walk = [1, 2].map(|threads| env_steps_per_s::<Walk>(ENVS, threads, 6.0));
        let line = |task: &str, threads: usize, v: f64| {
            let rel = if task == "walk" { String::new() } else { format!(", \"vs_walk\": {:.3}", v / walk[threads - 1]) };
            println!(
                "{{\"bench\": \"env_steps_per_s\", \"value\": {v:.0}, \"unit\": \"policy steps/s\", \"task\": \"{task}\", \"envs\": {ENVS}, \"threads\": {threads}, \"actions\": \"uniform(-1, 1)\"{rel}}}"
            );
        };
        for (t, &v) in walk.iter().enumerate() {
            line("walk", t + 1, v);
        }
        // the scaling question of issue 14: do two threads keep their rate past 64 worlds?
        for n in [128, 256] {
            let v = env_steps_per_s::<Walk>(n, 2, 6.0);
            println!(
                "{{\"bench\": \"env_steps_per_s\", \"value\": {v:.0}, \"unit\": \"policy steps/s\", \"task\": \"walk\", \"envs\": {n}, \"threads\": 2, \"actions\": \"uniform(-1, 1)\", \"vs_64_envs\": {:.3}}}",
                v / walk[1]
            );
        }
        line("stairs", 2, env_steps_per_s::<Stairs>(ENVS, 2, 6.0));
        line("box", 2, env_steps_per_s::<BoxClimb>(ENVS, 2, 6.0));
        line("stand_up", 2, env_steps_per_s::<StandUp>(ENVS, 2, 6.0));
    }
    if wanted(&args, "state") {
        // what exact resume costs a checkpoint: saving and loading the whole vector env
        use legged_rl::envs::VecEnv;
        use legged_rl::envs::tasks::{Stairs, Walk};
        fn state_cost<T: legged_rl::envs::legged::Task>(task: &str) {
            use legged_rl::envs::legged::LeggedEnv;
            let n = 256;
            let make = || {
                let envs: Vec<LeggedEnv<T>> = (0..n).map(|i| LeggedEnv::with_index(T::default_config(), i).unwrap()).collect();
                VecEnv::new(envs, 0, 2).unwrap()
            };
            let (mut v, mut w) = (make(), make());
            let actions = vec![0.3f32; n * 12];
            for _ in 0..50 {
                v.step(&actions).unwrap();
            }
            let t = std::time::Instant::now();
            let bytes = v.save_state().unwrap().unwrap();
            let save = t.elapsed().as_secs_f64() * 1e3;
            let t = std::time::Instant::now();
            w.load_state(&bytes).unwrap();
            let load = t.elapsed().as_secs_f64() * 1e3;
            println!(
                "{{\"bench\": \"env_state_save_ms\", \"value\": {save:.1}, \"unit\": \"ms\", \"task\": \"{task}\", \"envs\": {n}, \"load_ms\": {load:.1}, \"bytes_per_env\": {}}}",
                bytes.len() / n
            );
        }
        state_cost::<Walk>("walk");
        state_cost::<Stairs>("stairs");
    }
    if wanted(&args, "train") {
        let (v, iters) = walk_train_steps_per_s(256, 2, 40.0);
        println!(
            "{{\"bench\": \"train_env_steps_per_s\", \"value\": {v:.0}, \"unit\": \"policy steps/s\", \"task\": \"walk\", \"envs\": 256, \"threads\": 2, \"iterations\": {iters}, \"includes\": \"rollout+ppo update\"}}"
        );
    }
}

const ENVS: usize = 64;

/// `cargo bench --bench sim -- NAME` runs only the groups whose name contains NAME.
fn wanted(args: &[String], group: &str) -> bool {
    let names: Vec<&String> = args.iter().skip(1).filter(|a| !a.starts_with('-')).collect();
    names.is_empty() || names.iter().any(|n| group.contains(n.as_str()))
}

/// Policy steps per second of a VecEnv of task `T` (its default config, env `i` built with
/// index `i` so terrain tasks spread over their columns) under random actions, resets included.
fn env_steps_per_s<T: legged_rl::envs::legged::Task>(n: usize, threads: usize, seconds: f64) -> f64 {
    use legged_rl::envs::VecEnv;
    use legged_rl::envs::legged::LeggedEnv;
    use rand::{Rng, SeedableRng};
    let envs: Vec<LeggedEnv<T>> = (0..n).map(|i| LeggedEnv::with_index(T::default_config(), i).unwrap()).collect();
    let mut v = VecEnv::new(envs, 0, threads).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut actions = vec![0.0f32; n * 12];
    let mut step = |v: &mut VecEnv<LeggedEnv<T>>| {
        actions.iter_mut().for_each(|a| *a = rng.random_range(-1.0..1.0));
        v.step(&actions).unwrap();
    };
    for _ in 0..20 {
        step(&mut v);
    }
    let start = std::time::Instant::now();
    let mut steps = 0;
    while start.elapsed().as_secs_f64() < seconds {
        step(&mut v);
        steps += n;
    }
    steps as f64 / start.elapsed().as_secs_f64()
}

/// End-to-end PPO training throughput on the walk task with the walk example's recipe.
fn walk_train_steps_per_s(n: usize, threads: usize, seconds: f64) -> (f64, usize) {
    use legged_rl::algos::{Runner, TrainConfig};
    use legged_rl::envs::tasks::{WalkConfig, WalkEnv};
    let mut c = TrainConfig::default();
    c.runner.task = "walk".into();
    c.runner.num_envs = n;
    c.runner.threads = threads;
    c.runner.progress = false;
    c.runner.minutes = Some(seconds / 60.0);
    c.ppo.update_threads = threads;
    c.ppo.num_steps_per_env = 24;
    c.ppo.actor_hidden_dims = vec![128, 128, 128];
    c.ppo.critic_hidden_dims = vec![128, 128, 128];
    let mut r = Runner::new(c, |_| WalkEnv::new(WalkConfig::default()).unwrap()).unwrap();
    let s = r.learn().unwrap();
    (s.steps_per_s, s.iterations)
}
