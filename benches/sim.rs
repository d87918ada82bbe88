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
    // half the physics steps per policy step: collision detection and constraint building
    // run at 100 Hz, the solver keeps its 2.5 ms substeps with 4 iterations
    for it in [2usize, 4] {
        let mut c = imp(it);
        c.dt = 0.01;
        c.decimation = 2;
        out.push((format!("impulse, explicit PD, {it} it, dt 10 ms (decimation 2)"), c));
    }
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
        use legged_rl::envs::tasks::{BoxClimb, HumanoidWalk, Stairs, StandUp, Walk};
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
        line("humanoid_walk", 2, env_steps_per_s::<HumanoidWalk>(ENVS, 2, 6.0));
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
    if wanted(&args, "depth_camera") {
        // the parkour student's four degraded depth cameras: what bounds distillation speed
        use legged_rl::envs::legged::Task;
        use legged_rl::envs::tasks::parkour::{Parkour, ParkourEnv, StudentCameras, with_student};
        let cams = StudentCameras::default();
        let c = with_student(Parkour::default_config(), cams.clone());
        for (skill, col) in [("rock_pile", 5usize), ("stepping_stones", 8)] {
            let mut e = ParkourEnv::with_index(c.clone(), col).unwrap();
            e.set_level(9);
            legged_rl::envs::Env::reset(&mut e, Some(0));
            let mut out = vec![0.0f32; cams.len()];
            let n = 400;
            let t = Instant::now();
            for k in 0..n {
                cams.render_into(e.sim(), k as u64, &mut out);
            }
            let per = t.elapsed().as_secs_f64() / n as f64;
            println!(
                "{{\"bench\": \"depth_camera_frames_per_s\", \"value\": {:.0}, \"unit\": \"frames/s\", \"cameras\": {}, \"width\": {}, \"height\": {}, \"terrain\": \"{skill}\", \"threads\": {}, \"note\": \"one frame = all cameras rendered and degraded\"}}",
                1.0 / per,
                cams.mounts.len(),
                cams.width,
                cams.height,
                rayon::current_num_threads()
            );
        }
    }
    if wanted(&args, "minutes_to_threshold") {
        match std::env::var_os("LEGGED_RL_RUN") {
            Some(dir) => minutes_to_threshold(std::path::Path::new(&dir)),
            None => eprintln!("minutes_to_threshold: set LEGGED_RL_RUN to a walk run folder (runs/walk/<stamp>) to measure it"),
        }
    }
    if wanted(&args, "rollout") {
        // issue 14's overlap: the rollout's batched inference in two row parts on the update
        // pool's threads (which idle during the rollout) against one call on the main thread;
        // alternated, each figure the mean of its two runs
        let mut sum = [0.0; 2];
        for _ in 0..2 {
            for (k, ut) in [1, 2].into_iter().enumerate() {
                sum[k] += rollout_steps_per_s(256, 2, ut, 8.0) / 2.0;
            }
        }
        let [plain, split] = sum;
        println!(
            "{{\"bench\": \"rollout_overlap_steps_per_s\", \"value\": {split:.0}, \"unit\": \"policy steps/s\", \"task\": \"walk\", \"envs\": 256, \"threads\": 2, \"plain_steps_per_s\": {plain:.0}, \"vs_plain\": {:.3}, \"includes\": \"act + env step + returns, no update\"}}",
            split / plain
        );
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
    use legged_rl::envs::legged::LeggedEnv;
    use legged_rl::envs::{Env, VecEnv};
    use rand::{Rng, SeedableRng};
    let envs: Vec<LeggedEnv<T>> = (0..n).map(|i| LeggedEnv::with_index(T::default_config(), i).unwrap()).collect();
    let joints = envs[0].action_space().dim();
    let mut v = VecEnv::new(envs, 0, threads).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut actions = vec![0.0f32; n * joints];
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

type WalkRunner = legged_rl::algos::Runner<legged_rl::envs::tasks::WalkEnv>;

/// A runner of the walk example's recipe: `n` envs stepped on `threads`, the update (and the
/// rollout's batched inference) on `update_threads`, a budget of `seconds`.
fn walk_runner(n: usize, threads: usize, update_threads: usize, seconds: f64) -> WalkRunner {
    use legged_rl::algos::{Runner, TrainConfig};
    use legged_rl::envs::tasks::{WalkConfig, WalkEnv};
    let mut c = TrainConfig::default();
    c.runner.task = "walk".into();
    c.runner.num_envs = n;
    c.runner.threads = threads;
    c.runner.progress = false;
    c.runner.minutes = Some(seconds / 60.0);
    c.ppo.update_threads = update_threads;
    c.ppo.num_steps_per_env = 24;
    c.ppo.actor_hidden_dims = vec![128, 128, 128];
    c.ppo.critic_hidden_dims = vec![128, 128, 128];
    c.ppo.desired_kl = 0.02;
    Runner::new(c, |_| WalkEnv::new(WalkConfig::default()).unwrap()).unwrap()
}

/// End-to-end PPO training throughput on the walk task with the walk example's recipe.
fn walk_train_steps_per_s(n: usize, threads: usize, seconds: f64) -> (f64, usize) {
    let s = walk_runner(n, threads, threads, seconds).learn().unwrap();
    (s.steps_per_s, s.iterations)
}

/// Policy steps per second of the rollout alone (policy inference and sampling, env steps,
/// bookkeeping, returns; no update: the storage is emptied after each rollout) of the walk
/// recipe, with the batched inference on `update_threads` (1: one call on the main thread).
fn rollout_steps_per_s(n: usize, threads: usize, update_threads: usize, seconds: f64) -> f64 {
    let mut r = walk_runner(n, threads, update_threads, seconds);
    let rollout = |r: &mut WalkRunner| {
        r.collect().unwrap();
        r.ppo.storage.clear();
        r.iteration = 1; // no reset at the next rollout
    };
    rollout(&mut r);
    let start = std::time::Instant::now();
    let mut steps = 0;
    while start.elapsed().as_secs_f64() < seconds {
        rollout(&mut r);
        steps += n * r.config.ppo.num_steps_per_env;
    }
    steps as f64 / start.elapsed().as_secs_f64()
}

/// Wall-clock minutes a logged walk run took to meet issue 14's 12-minute goal (sweep
/// lin_vel_error ≤ 0.15 m/s, yaw_rate_error ≤ 0.3 rad/s, fall_rate ≤ 5 %): the run's
/// checkpoints are evaluated as `walk --eval` does (evaluation seed 1000), searching by
/// bisection for the first one that meets the goal — which assumes that once met it stays
/// met; the checkpoints it evaluated are printed to stderr. Minutes are the run's `wall_s`
/// at that checkpoint's iteration (metrics.csv), so they carry the machine's speed that day.
fn minutes_to_threshold(run: &std::path::Path) {
    use legged_rl::algos::{ActorCritic, InferScratch, TrainConfig};
    use legged_rl::envs::tasks::walk::{self, WalkConfig};
    use legged_rl::nets::Checkpoint;
    let fail = |msg: String| eprintln!("minutes_to_threshold: {}: {msg}", run.display());
    let mut its: Vec<usize> = match std::fs::read_dir(run.join("checkpoints")) {
        Ok(d) => {
            d.filter_map(|e| e.ok()?.file_name().to_str()?.strip_prefix("model_")?.strip_suffix(".safetensors")?.parse().ok()).collect()
        }
        Err(e) => return fail(format!("no checkpoints folder ({e})")),
    };
    its.sort_unstable();
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap_or_default();
    let mut lines = metrics.lines();
    let header: Vec<&str> = lines.next().unwrap_or("").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let (Some(ci), Some(cw), Some(cs)) = (col("iteration"), col("wall_s"), col("steps")) else {
        return fail("metrics.csv lacks iteration / wall_s / steps".into());
    };
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let at = |it: usize| rows.iter().find(|r| r.get(ci).and_then(|v| v.parse().ok()) == Some(it));
    let eval = |it: usize| -> Option<walk::SweepResult> {
        let ck = Checkpoint::load(run.join("checkpoints").join(format!("model_{it}.safetensors"))).ok()?;
        let cfg: WalkConfig = TrainConfig::from_checkpoint(&ck).ok()?.env.try_into().ok()?;
        let policy = ActorCritic::from_checkpoint(&ck).ok()?;
        let obs_dim = policy.obs_dim;
        let mut scratch = InferScratch::default();
        let r = walk::evaluate_sweep(&cfg, 1000, |obs: &[f32], a: &mut [f32]| {
            policy.act_deterministic(obs, obs.len() / obs_dim, &mut [], &mut scratch, a)
        })
        .ok()?;
        eprintln!("  model_{it}: lin {:.3} m/s, yaw {:.3} rad/s, falls {:.3}", r.lin_vel_error, r.yaw_rate_error, r.fall_rate);
        Some(r)
    };
    let meets = |r: &walk::SweepResult| r.lin_vel_error <= 0.15 && r.yaw_rate_error <= 0.3 && r.fall_rate <= 0.05;
    // bisection over the checkpoints: those before `a` miss the goal, `hi` meets it
    let mut hi = None::<(usize, walk::SweepResult)>;
    let (mut a, mut b) = (0usize, its.len());
    while a < b {
        let m = (a + b) / 2;
        match eval(its[m]) {
            Some(r) if meets(&r) => {
                hi = Some((m, r));
                b = m;
            }
            Some(_) => a = m + 1,
            None => return fail(format!("cannot evaluate model_{}", its[m])),
        }
    }
    match hi.and_then(|(m, r)| at(its[m]).map(|row| (its[m], row.clone(), r))) {
        Some((it, row, r)) => {
            let wall: f64 = row[cw].parse().unwrap_or(f64::NAN);
            println!(
                "{{\"bench\": \"walk_minutes_to_threshold\", \"value\": {:.1}, \"unit\": \"min\", \"iteration\": {it}, \"steps\": {}, \"lin_vel_error\": {:.3}, \"yaw_rate_error\": {:.3}, \"fall_rate\": {:.3}, \"run\": \"{}\"}}",
                wall / 60.0,
                row[cs],
                r.lin_vel_error,
                r.yaw_rate_error,
                r.fall_rate,
                run.display()
            );
        }
        None => println!(
            "{{\"bench\": \"walk_minutes_to_threshold\", \"value\": null, \"unit\": \"min\", \"note\": \"no checkpoint of the run meets the goal\", \"run\": \"{}\"}}",
            run.display()
        ),
    }
}
