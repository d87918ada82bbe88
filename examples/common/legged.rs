//! The flow every locomotion example follows: train a task with the Isaac Lab PPO recipe,
//! then evaluate the final policy into `eval.json` and film it into `rollout.gif`; or, with
//! `--eval CHECKPOINT`, only the last two.

use super::{Args, Defaults, Job, maybe_resume, print_summary};
use legged_rl::algos::{Comm, InferScratch, Local, Runner, Summary, TimeoutBootstrap, TrainConfig};
use legged_rl::envs::legged::{LeggedConfig, LeggedEnv, Task};
use legged_rl::envs::{Env, derive_seed};
use legged_rl::motion::{MotionClip, MotionLibrary, Scenario, keyframe_clip, load_mocap_go2, manual_library};
use legged_rl::nets::{Activation, Checkpoint};
use legged_rl::sim::Robot;
use legged_rl::viz::{RolloutVideo, record_rollout};
use legged_rl::{Error, Result};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::path::Path;
use std::sync::Arc;

/// The Isaac Lab Go2 PPO recipe — [128, 128, 128] ELU actor and critic, 24 steps per env,
/// 5 epochs × 4 minibatches, adaptive lr, entropy 0.01, init std 1 — with the task's default
/// env config in `[env]`, and one change from it: desired KL 0.02 instead of 0.01 (issue 14's
/// sample-efficiency sweep: at 0.01 the adaptive rule holds the lr near 1e-4 and the walk
/// policy learns slower per sample; docs/performance.md, 2026-12-21).
pub fn recipe<T: Task>() -> TrainConfig {
    let mut c = TrainConfig::default();
    c.runner.task = T::NAME.into();
    c.runner.save_interval = 50;
    let p = &mut c.ppo;
    p.num_steps_per_env = 24;
    p.num_learning_epochs = 5;
    p.num_mini_batches = 4;
    p.learning_rate = 1e-3;
    p.desired_kl = 0.02;
    p.entropy_coef = 0.01;
    p.init_noise_std = 1.0;
    p.actor_hidden_dims = vec![128, 128, 128];
    p.critic_hidden_dims = vec![128, 128, 128];
    p.activation = Activation::Elu;
    p.empirical_normalization = false;
    p.timeout_bootstrap = TimeoutBootstrap::FinalObs;
    c.env = toml::Table::try_from(T::default_config()).expect("task configs serialize to TOML");
    c
}

/// The typed task config from the `[env]` table (missing fields keep the generic defaults;
/// the examples always start from the task's full default table).
pub fn task_config<T: Task>(c: &TrainConfig) -> Result<LeggedConfig<T::Params>> {
    c.env.clone().try_into().map_err(|e: toml::de::Error| Error::Config { field: "env".into(), msg: e.to_string() })
}

/// The expert motions named by `source` (see `--motions`) for task `T` and the robot of
/// `tcfg`: `manual` is the task's hand-designed data (the walking set for walk, the keyframe
/// clip of stairs, box and stand-up).
pub fn load_motions<T: Task>(source: &str, tcfg: &LeggedConfig<T::Params>) -> Result<MotionLibrary> {
    let robot = Robot::load(&tcfg.sim.robot)?;
    let keyframes = |s| MotionLibrary::new(vec![keyframe_clip(&robot, s)?]);
    match source {
        "mocap" => load_mocap_go2(&robot),
        "video" => {
            // the task's manual clips filmed by the synthetic casual video and recovered by the
            // video pipeline (flat-ground clips only: walk and stand-up)
            let manual = load_motions::<T>("manual", tcfg)?;
            let video = legged_rl::motion::synthetic::SyntheticVideo::default();
            let cfg = legged_rl::motion::synthetic::SyntheticVideo::pipeline(&robot);
            let (lib, errs) = legged_rl::motion::video::film_and_recover(manual.clips(), &robot, &video, &cfg)?;
            let n = errs.len().max(1) as f64;
            println!(
                "video motions: {} clips through the synthetic video pipeline, mean foot error {:.2} cm, joint RMSE {:.3} rad",
                errs.len(),
                errs.iter().map(|e| e.foot_error_cm).sum::<f64>() / n,
                errs.iter().map(|e| e.joint_rmse).sum::<f64>() / n
            );
            Ok(lib)
        }
        "manual" => match T::NAME {
            "stairs" => keyframes(Scenario::Stairs),
            "box" => keyframes(Scenario::Box),
            "stand_up" => keyframes(Scenario::StandUp),
            _ => manual_library(&robot),
        },
        path => {
            let p = Path::new(path);
            if p.is_dir() { MotionLibrary::load_dir(p) } else { MotionLibrary::new(vec![MotionClip::read_amp_json(p)?]) }
        }
    }
}

/// With an `[amp]` table in the runner's config: loads the expert motions (`source`, default
/// `mocap`), preloads `num_preload_transitions` expert pairs at the env's control period
/// (seeded from the run seed) and, when `reference_state_init > 0`, lets every env start
/// episodes from expert frames. Without `[amp]` the runner is returned unchanged.
pub fn with_motion_prior<T: Task>(
    runner: Runner<LeggedEnv<T>>,
    tcfg: &LeggedConfig<T::Params>,
    source: Option<&str>,
) -> Result<Runner<LeggedEnv<T>>> {
    let Some(amp) = runner.config.amp.clone() else { return Ok(runner) };
    let source = source.unwrap_or("mocap");
    let lib = load_motions::<T>(source, tcfg)?;
    let dt = runner.env.control_dt().unwrap_or(0.0); // Amp::new rejects a missing period
    let mut rng = ChaCha8Rng::seed_from_u64(derive_seed(runner.config.runner.seed, 0x4D07));
    let mut pairs = Vec::new();
    lib.sample_amp_pairs(amp.num_preload_transitions, dt, &mut rng, &mut pairs);
    println!(
        "AMP: {} expert pairs from {} clips ({source}, {:.1} s of motion), discriminator {:?}",
        amp.num_preload_transitions,
        lib.clips().len(),
        lib.clips().iter().map(|c| c.duration()).sum::<f64>(),
        amp.disc_hidden
    );
    let mut runner = runner.with_amp_expert(pairs)?;
    if amp.reference_state_init > 0.0 {
        let lib = Arc::new(lib);
        for i in 0..runner.env.num_envs() {
            if let Some(e) = runner.env.env_mut(i) {
                e.set_reference_motion(lib.clone(), amp.reference_state_init as f32)?;
            }
        }
        // the runner resets every env at iteration 0 (a checkpoint boundary), now with RSI
    }
    Ok(runner)
}

/// A one-env runner and the task config it was trained with.
pub type Restored<T> = (Runner<LeggedEnv<T>>, LeggedConfig<<T as Task>::Params>);
/// A batched policy: `(obs [n × obs_dim], actions [n × act_dim])`.
pub type Policy<'a> = &'a mut dyn FnMut(&[f32], &mut [f32]) -> Result<()>;

/// A one-env runner holding the policy of `ck` (a training checkpoint or a weights-only file),
/// and the task config it was trained with.
pub fn restore<T: Task>(ck: &Checkpoint) -> Result<Restored<T>> {
    let mut cfg = TrainConfig::from_checkpoint(ck)?;
    cfg.runner.num_envs = 1;
    cfg.runner.threads = 1;
    let tcfg = task_config::<T>(&cfg)?;
    let env = LeggedEnv::<T>::new(tcfg.clone())?;
    let mut env = Some(env);
    let mut runner = Runner::new(cfg, |_| env.take().expect("one env"))?;
    // the policy alone (not the training envs' states or rank count), so that a weights-only
    // file evaluates too
    runner.init_weights(ck)?;
    Ok((runner, tcfg))
}

/// How an example evaluates and films its task.
pub struct TaskExample<T: Task, R> {
    /// Train defaults for the flags.
    pub defaults: Defaults,
    /// Evaluates the deterministic policy: `(config, seed, policy) → figures`.
    pub evaluate: fn(&LeggedConfig<T::Params>, u64, Policy<'_>) -> Result<R>,
    /// Prints the figures on one or a few lines.
    pub print: fn(&R),
    /// The rollout: what to film (the command, length).
    pub video: RolloutVideo,
    /// Changes the task makes to [`recipe`] before the command line's config applies (walk:
    /// symmetry augmentation).
    pub tune: fn(&mut TrainConfig),
    /// Prepares the filmed env (e.g. puts it on a terrain level) before the rollout starts.
    pub prepare: fn(&mut LeggedEnv<T>),
    /// Gives every training env and the filmed env what the config cannot hold (the tracking
    /// task's reference), right after it is built.
    pub attach: fn(&mut LeggedEnv<T>) -> Result<()>,
    /// Draws pictures of the figures into the run folder, beside `eval.json`.
    pub pictures: fn(&R, &Path) -> Result<()>,
}

impl<T: Task, R: Serialize> TaskExample<T, R> {
    /// Trains (or with `--eval`, only evaluates), then writes `eval.json` and `rollout.gif`.
    /// With `--mpi`, one rank of a data-parallel run (rank 0 evaluates and films); with
    /// `--sweep-seeds` / `--sweep-configs`, a sweep of independent runs.
    pub fn run(&self, args: Args) -> Result<()> {
        if let Some(path) = &args.eval {
            let ck = Checkpoint::load(path)?;
            let dir = path.parent().and_then(Path::parent).unwrap_or(Path::new("."));
            return self.evaluate_and_film(&ck, dir, args.seed).map(drop);
        }
        let job = Job::start(&args)?;
        let r = if args.sweep_seeds.is_empty() && args.sweep_configs.is_empty() {
            self.train_one(&args, &job.comm).and_then(|(s, ck)| {
                if !job.is_root() {
                    return Ok(());
                }
                print_summary(&s);
                self.evaluate_and_film(&ck, &s.run_dir.clone().unwrap_or_default(), args.seed).map(drop)
            })
        } else {
            self.sweep(&args, &job)
        };
        job.finish(r)
    }

    /// Trains one run (this process's part of it over `comm`); the summary and the final
    /// checkpoint.
    fn train_one(&self, args: &Args, comm: &Arc<dyn Comm>) -> Result<(Summary, Checkpoint)> {
        let mut base = recipe::<T>();
        (self.tune)(&mut base);
        let mut cfg = args.train_config(base, Defaults { ..self.defaults })?;
        let tcfg = task_config::<T>(&cfg)?;
        let probe = LeggedEnv::<T>::new(tcfg.clone())?; // fail early, with the config error, before spawning envs
        if cfg.ppo.symmetry.is_some()
            && let Err(e) = probe.mirror()
        {
            // a user's robot need not be symmetric: train without the mirror, and say so
            println!("symmetry augmentation off: {e}");
            cfg.ppo.symmetry = None;
        }
        let runner = Runner::new_distributed(cfg, comm.clone(), |i| LeggedEnv::<T>::with_index(tcfg.clone(), i).expect("checked above"))?;
        let mut runner = with_motion_prior(runner, &tcfg, args.motions.as_deref())?;
        for i in 0..runner.env.num_envs() {
            if let Some(e) = runner.env.env_mut(i) {
                (self.attach)(e)?;
            }
        }
        maybe_resume(args, &mut runner)?;
        let s = runner.learn()?;
        Ok((s, runner.checkpoint_all()?))
    }

    /// Sweep mode: the grid `configs × seeds`, entry `k` run (trained, evaluated, filmed) by
    /// rank `k mod size` as a one-process run; every entry's summary and evaluation (or its
    /// error) gathered into one table on rank 0 and `<out>/<task>/sweep.json`.
    fn sweep(&self, args: &Args, job: &Job) -> Result<()> {
        let configs: Vec<Option<std::path::PathBuf>> =
            if args.sweep_configs.is_empty() { vec![args.config.clone()] } else { args.sweep_configs.iter().cloned().map(Some).collect() };
        let seeds = if args.sweep_seeds.is_empty() { vec![args.seed] } else { args.sweep_seeds.clone() };
        let grid: Vec<(Option<std::path::PathBuf>, u64)> =
            configs.iter().flat_map(|c| seeds.iter().map(move |&s| (c.clone(), s))).collect();
        let (rank, size) = (job.comm.rank(), job.comm.size());
        let local: Arc<dyn Comm> = Arc::new(Local);
        let mut mine = Vec::new();
        for (k, (config, seed)) in grid.iter().enumerate().filter(|(k, _)| k % size == rank) {
            let mut a = args.clone();
            (a.config, a.seed, a.sweep_seeds, a.sweep_configs) = (config.clone(), *seed, Vec::new(), Vec::new());
            println!(
                "sweep run {k} of {} (rank {rank}): seed {seed}, config {}",
                grid.len(),
                config.as_ref().map_or("default".into(), |c| c.display().to_string())
            );
            let outcome = self.train_one(&a, &local).and_then(|(s, ck)| {
                print_summary(&s);
                let eval = self.evaluate_and_film(&ck, &s.run_dir.clone().unwrap_or_default(), *seed)?;
                Ok((s, serde_json::to_value(&eval).unwrap_or_default()))
            });
            let mut row = serde_json::json!({ "run": k, "seed": seed, "config": config, "rank": rank });
            match outcome {
                Ok((s, eval)) => {
                    row["summary"] = serde_json::to_value(&s).unwrap_or_default();
                    row["eval"] = eval;
                }
                Err(e) => row["error"] = e.to_string().into(),
            }
            mine.push(row);
        }
        let bytes = serde_json::to_vec(&mine).map_err(|e| Error::Invalid { op: "sweep", msg: e.to_string() })?;
        let gathered = job.comm.all_gather_bytes(&bytes)?;
        if !job.is_root() {
            return Ok(());
        }
        let mut rows: Vec<serde_json::Value> = Vec::new();
        for b in gathered {
            let part: Vec<serde_json::Value> =
                serde_json::from_slice(&b).map_err(|e| Error::Invalid { op: "sweep", msg: e.to_string() })?;
            rows.extend(part);
        }
        rows.sort_by_key(|r| r["run"].as_u64());
        print_sweep_table(&rows);
        let task = TrainConfig::default();
        let name = rows.iter().find_map(|r| r["summary"]["task"].as_str().map(String::from)).unwrap_or(task.runner.task);
        let path = args.out.join(name).join("sweep.json");
        if let Some(d) = path.parent() {
            std::fs::create_dir_all(d).map_err(|e| Error::Io { path: d.into(), source: e })?;
        }
        let text = serde_json::to_string_pretty(&rows).map_err(|e| Error::Invalid { op: "sweep", msg: e.to_string() })?;
        std::fs::write(&path, text).map_err(|e| Error::Io { path: path.clone(), source: e })?;
        println!("wrote {}", path.display());
        Ok(())
    }

    fn evaluate_and_film(&self, ck: &Checkpoint, dir: &Path, seed: u64) -> Result<R> {
        let (runner, tcfg) = restore::<T>(ck)?;
        let policy = &runner.ppo.policy;
        let obs_dim = runner.env.obs_dim();
        let mut scratch = InferScratch::default();
        let mut act = |obs: &[f32], actions: &mut [f32]| policy.act_deterministic(obs, obs.len() / obs_dim, &mut [], &mut scratch, actions);
        let r = (self.evaluate)(&tcfg, seed + 1_000, &mut act)?;
        (self.print)(&r);
        let p = dir.join("eval.json");
        let s = serde_json::to_string_pretty(&r).map_err(|e| Error::Invalid { op: "eval.json", msg: e.to_string() })?;
        std::fs::write(&p, s).map_err(|e| Error::Io { path: p.clone(), source: e })?;
        println!("wrote {}", p.display());
        (self.pictures)(&r, dir)?;

        let mut vcfg = tcfg;
        vcfg.randomization.enabled = false;
        vcfg.observation_noise = false;
        vcfg.curriculum.enabled = false; // the filmed level stays the one `prepare` chose
        let mut env = LeggedEnv::<T>::new(vcfg)?;
        (self.attach)(&mut env)?;
        (self.prepare)(&mut env);
        let video =
            RolloutVideo { seed: seed + 2_000, still: Some((self.video.seconds / 2.0, dir.join("rollout.png"))), ..self.video.clone() };
        match video.command {
            Some([vx, vy, wz]) => println!("rollout: {} s at command vx {vx} m/s, vy {vy} m/s, yaw rate {wz} rad/s", video.seconds),
            None => println!("rollout: {} s", video.seconds),
        }
        let path = dir.join("rollout.gif");
        let v = record_rollout(&mut env, &video, &path, |obs, a| policy.act_deterministic(obs, 1, &mut [], &mut scratch, a))?;
        println!("wrote {} ({} frames, {} falls, {:.1} s)", path.display(), v.frames, v.terminations, v.wall_seconds);
        Ok(r)
    }
}

/// One line per sweep run: seed, config, mean training return, steps, wall time, and the
/// evaluation's top-level numbers (the columns of the first evaluated run).
fn print_sweep_table(rows: &[serde_json::Value]) {
    let cols: Vec<String> = rows
        .iter()
        .find_map(|r| r["eval"].as_object())
        .map(|o| o.iter().filter(|(_, v)| v.is_number()).map(|(k, _)| k.clone()).collect())
        .unwrap_or_default();
    println!("sweep: {} runs", rows.len());
    println!("run | seed | config | mean_return | steps | wall_s | {}", cols.join(" | "));
    for r in rows {
        let config = r["config"].as_str().unwrap_or("default");
        if let Some(e) = r["error"].as_str() {
            println!("{} | {} | {config} | error: {e}", r["run"], r["seed"]);
            continue;
        }
        let s = &r["summary"];
        let num = |v: &serde_json::Value| v.as_f64().map_or("-".into(), |x| format!("{x:.3}"));
        let evals: Vec<String> = cols.iter().map(|c| num(&r["eval"][c])).collect();
        println!(
            "{} | {} | {config} | {} | {} | {} | {}",
            r["run"],
            r["seed"],
            num(&s["mean_return"]),
            s["steps"],
            num(&s["wall_seconds"]),
            evals.join(" | ")
        );
    }
}
