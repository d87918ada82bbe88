//! Train TD-MPC2 (a latent world model with MPPI planning, algorithms.md §6) on a task, or
//! evaluate a saved agent.
//!
//! ```text
//! cargo run --release --example tdmpc2 -- --task pendulum                  # 20k steps, the 1 M-parameter model
//! cargo run --release --example tdmpc2 -- --task cartpole                  # continuous force, episodic
//! cargo run --release --example tdmpc2 -- --task walk --envs 16 --steps 200000
//! cargo run --release --example tdmpc2 -- --task vmp --vae runs/vmp/vae_<stamp>/vae.safetensors   # VMP + TD-MPC2
//! cargo run --release --example tdmpc2 -- --task pendulum --resume runs/tdmpc2_pendulum/<stamp>/checkpoints/model_<step>.safetensors
//! cargo run --release --example tdmpc2 -- --task pendulum --eval runs/tdmpc2_pendulum/<stamp>/checkpoints/model_<step>.safetensors
//! cargo run --release --example tdmpc2 -- --task pendulum --config my.toml   # a [tdmpc2] table overrides the defaults
//! ```
//! Writes `runs/tdmpc2_<task>/<stamp>/`: `config.toml` (the resolved `[tdmpc2]` table),
//! `metrics.csv` (one row per `--log-every` transitions: step, wall time, updates, episodes,
//! mean return and episode length of the last 100 episodes, steps/s, then the mean losses,
//! gradient norms, policy entropy and Q scale since the previous row), checkpoints every
//! `--save-every` transitions and at the end (agent, replay buffer, envs, counters: `--resume`
//! continues bit for bit with the checkpoint's config, the same `--envs` and `--seed`), and `eval.json` (returns of
//! `--eval-episodes` episodes with MPPI and no exploration noise; on `walk` also the 45-command
//! sweep's tracking errors and falls, the figures PPO's `walk` example reports; on `vmp` the
//! tracking errors per MoCap clip, as the `vmp` example reports them).
//!
//! Per-task defaults under the `--config` file: `walk` and `vmp` bound the actions to ±2
//! (joint targets within ±0.5 rad of the default pose or the reference; the env's box is its
//! ±100 clip).

mod common;

use clap::Parser;
use legged_rl::algos::tdmpc2::{Trainer, batch_policy, checkpoint_meta, evaluate_tdmpc2};
use legged_rl::algos::vmp::{TrainedVae, tracking_references};
use legged_rl::algos::{TdMpc2, TdMpc2Config};
use legged_rl::envs::Env;
use legged_rl::envs::classic::{CartPole, Pendulum};
use legged_rl::envs::legged::{LeggedEnv, Task};
use legged_rl::envs::tasks::motion_tracking::{self, MotionTracking, MotionTrackingConfig, MotionTrackingEnv, TrackingReference};
use legged_rl::envs::tasks::walk::{self, Walk};
use legged_rl::motion::load_mocap_go2;
use legged_rl::nets::Checkpoint;
use legged_rl::sim::Robot;
use legged_rl::{Error, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Parser)]
struct Args {
    /// `pendulum`, `cartpole` (CartPole-v1 with a continuous force, episodic), `walk` (the Go2 velocity-tracking task with its default config) or `vmp`
    /// (the MoCap tracking task of the `vmp` example, conditioned on the latent of `--vae`).
    #[arg(long, default_value = "pendulum")]
    task: String,
    /// Transitions to train for, over all envs (default: 20 000 on pendulum, 200 000 on walk).
    #[arg(long)]
    steps: Option<u64>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Envs stepped together (one batched plan for all of them).
    #[arg(long, default_value_t = 4)]
    envs: usize,
    /// Threads stepping the envs.
    #[arg(long, default_value_t = 1)]
    threads: usize,
    /// A TOML file whose `[tdmpc2]` table overrides the defaults (field names of `TdMpc2Config`).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Continue a run from one of its checkpoints (its config; the same `--envs` and `--seed`).
    #[arg(long)]
    resume: Option<PathBuf>,
    /// Evaluate a checkpoint instead of training.
    #[arg(long)]
    eval: Option<PathBuf>,
    #[arg(long, default_value_t = 10)]
    eval_episodes: usize,
    #[arg(long, default_value_t = 1000)]
    log_every: u64,
    #[arg(long, default_value_t = 10_000)]
    save_every: u64,
    #[arg(long, default_value = "runs")]
    out: PathBuf,
    /// `--task vmp`: the VAE of the `vmp` example's stage 1 (without it the policy sees the
    /// next reference frame).
    #[arg(long)]
    vae: Option<PathBuf>,
}

fn main() -> std::process::ExitCode {
    common::report(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    match args.task.as_str() {
        "pendulum" => task(&args, 20_000, TdMpc2Config::default(), Pendulum::new, None),
        // terminations: the episodic variant (termination head, no bootstrap past a fall)
        "cartpole" => task(&args, 20_000, TdMpc2Config { episodic: true, ..TdMpc2Config::default() }, CartPole::continuous, None),
        "walk" => {
            let cfg = Walk::default_config();
            LeggedEnv::<Walk>::new(cfg.clone())?; // the config error, before anything else
            let base = TdMpc2Config { action_bound: Some(2.0), ..TdMpc2Config::default() };
            let sweep = cfg.clone();
            let sweep: SweepFn = Box::new(move |agent, seed| {
                let space = LeggedEnv::<Walk>::new(sweep.clone())?.action_space();
                let saved = agent.rng.clone();
                let r = walk::evaluate_sweep(&sweep, seed, batch_policy(agent, &space)?);
                agent.rng = saved;
                let r = r?;
                println!(
                    "tdmpc2 walk sweep: lin_vel_error {:.3} m/s, yaw_rate_error {:.3} rad/s, fall_rate {:.1} %, solved {}/{}",
                    r.lin_vel_error,
                    r.yaw_rate_error,
                    100.0 * r.fall_rate,
                    r.solved,
                    r.num_commands
                );
                Ok(serde_json::to_value(&r).unwrap_or_default())
            });
            task(&args, 200_000, base, move || LeggedEnv::<Walk>::new(cfg.clone()).expect("checked above"), Some(sweep))
        }
        "vmp" => {
            // the VMP tracking task on the MoCap clips (trot2 held out), conditioned on the latent
            // of `--vae` (or on the next frame without one): TD-MPC2 in VMP's stage 2
            let mut cfg = MotionTracking::default_config();
            let dt = (cfg.sim.dt * cfg.sim.decimation as f32) as f64;
            let lib = load_mocap_go2(&Robot::load(&cfg.sim.robot)?)?;
            let vae = args.vae.as_deref().map(TrainedVae::load).transpose()?;
            let (mut train, mut eval, _) = tracking_references(&lib, &["trot2".to_string()], true, dt)?;
            if let Some(v) = &vae {
                (train, eval) = (v.attach_latents(train)?, v.attach_latents(eval)?);
            }
            cfg.task.latent_dim = train.latent_dim;
            let (train, eval) = (Arc::new(train), Arc::new(eval));
            let make_env = move |r: &Arc<TrackingReference>, cfg: &MotionTrackingConfig| -> Result<MotionTrackingEnv> {
                let mut e = MotionTrackingEnv::new(cfg.clone())?;
                e.set_tracking_reference(r.clone())?;
                Ok(e)
            };
            make_env(&train, &cfg)?; // the config error, before anything else
            let base = TdMpc2Config { action_bound: Some(2.0), ..TdMpc2Config::default() };
            let ecfg = cfg.clone();
            let sweep: SweepFn = Box::new(move |agent, seed| {
                let space = make_env(&eval, &ecfg)?.action_space();
                let saved = agent.rng.clone();
                let clips: Vec<usize> = (0..eval.clips.len()).collect();
                let r = motion_tracking::evaluate(&ecfg, &eval, &clips, 5.0, seed, batch_policy(agent, &space)?);
                agent.rng = saved;
                let r = r?;
                let ho = eval.clip_index("trot2").map_or(f64::NAN, |i| r.clips[i].errors.joint_pos);
                println!(
                    "tdmpc2 vmp tracking: mean joint error {:.3} rad over {} clips, held out (trot2) {ho:.3} rad, fall_rate {:.2}",
                    r.mean.joint_pos,
                    r.clips.len(),
                    r.fall_rate
                );
                Ok(serde_json::to_value(&r).unwrap_or_default())
            });
            task(&args, 200_000, base, move || make_env(&train, &cfg).expect("checked above"), Some(sweep))
        }
        other => {
            Err(Error::Config { field: "--task".into(), msg: format!("unknown task `{other}` (known: pendulum, cartpole, walk, vmp)") })
        }
    }
}

/// A task's extra evaluation (the walk sweep): its figures as JSON, for `eval.json`.
type SweepFn = Box<dyn Fn(&mut TdMpc2, u64) -> Result<serde_json::Value>>;

/// The task's default config with the `[tdmpc2]` table of `--config` merged over it.
fn config(path: Option<&Path>, base: TdMpc2Config) -> Result<TdMpc2Config> {
    let Some(p) = path else { return Ok(base) };
    let text = std::fs::read_to_string(p).map_err(|e| Error::Io { path: p.into(), source: e })?;
    let mut table: toml::Table = text.parse().map_err(|e: toml::de::Error| Error::Format {
        path: p.into(),
        location: format!("{:?}", e.span()),
        msg: e.message().to_string(),
    })?;
    let section = match table.remove("tdmpc2") {
        Some(toml::Value::Table(t)) => t,
        None => toml::Table::new(),
        Some(_) => return Err(Error::Format { path: p.into(), location: "tdmpc2".into(), msg: "must be a table".into() }),
    };
    if let Some(k) = table.keys().next() {
        return Err(Error::Format { path: p.into(), location: k.clone(), msg: "only a [tdmpc2] table is read".into() });
    }
    let mut merged = match toml::Value::try_from(&base) {
        Ok(toml::Value::Table(t)) => t,
        _ => toml::Table::new(),
    };
    merged.extend(section);
    let cfg: TdMpc2Config = toml::Value::Table(merged).try_into().map_err(|e: toml::de::Error| Error::Format {
        path: p.into(),
        location: "[tdmpc2]".into(),
        msg: e.message().to_string(),
    })?;
    cfg.validate()?;
    Ok(cfg)
}

fn task<E: Env + 'static>(args: &Args, default_steps: u64, base: TdMpc2Config, make: impl Fn() -> E, sweep: Option<SweepFn>) -> Result<()> {
    let eval_envs = || (0..args.eval_episodes.max(1)).map(|_| make()).collect::<Vec<E>>();
    if let Some(path) = &args.eval {
        let ck = Checkpoint::load(path)?;
        let (cfg, od, ad) = checkpoint_meta(&ck)?;
        let probe = make();
        if probe.observation_space().dim() != od || probe.action_space().dim() != ad {
            return Err(Error::Format {
                path: path.clone(),
                location: "tdmpc2.meta".into(),
                msg: format!(
                    "trained on {od} observations and {ad} actions, task `{}` has {} and {}",
                    args.task,
                    probe.observation_space().dim(),
                    probe.action_space().dim()
                ),
            });
        }
        let mut agent = TdMpc2::new(cfg, od, ad, probe.max_episode_steps(), 0)?;
        agent.load(&ck)?;
        let returns = evaluate_tdmpc2(&mut agent, eval_envs(), args.seed + 1000)?;
        let extra = sweep.as_ref().map(|f| f(&mut agent, args.seed + 2000)).transpose()?;
        report(&args.task, &returns, extra, path.parent().and_then(Path::parent))?;
        return Ok(());
    }
    // a resumed run keeps the config its checkpoint was trained with (unless `--config` says
    // otherwise, which the checkpoint then refuses if it differs)
    let cfg = match (&args.resume, &args.config) {
        (Some(p), None) => checkpoint_meta(&Checkpoint::load(p)?)?.0,
        _ => config(args.config.as_deref(), base)?,
    };
    let mut tr = Trainer::new(cfg, (0..args.envs.max(1)).map(|_| make()).collect(), args.seed, args.threads)?;
    println!(
        "tdmpc2 {}: {} parameters, {} envs, discount {:.3}, {} seed steps, {} MPPI samples × {} iterations, horizon {}",
        args.task,
        tr.agent.num_params(),
        tr.venv.num_envs(),
        tr.agent.discount,
        tr.seed_steps,
        tr.agent.cfg.num_samples,
        tr.agent.cfg.plan_iterations(tr.agent.act_dim),
        tr.agent.cfg.horizon
    );
    let dir = match &args.resume {
        Some(p) => {
            tr.load(p)?;
            println!("resumed from {} at step {}", p.display(), tr.steps);
            p.parent().and_then(Path::parent).map_or_else(|| PathBuf::from("."), Path::to_path_buf)
        }
        None => args.out.join(format!("tdmpc2_{}", args.task)).join(legged_rl::algos::runner::timestamp()),
    };
    std::fs::create_dir_all(&dir).map_err(|e| Error::Io { path: dir.clone(), source: e })?;
    let mut table = toml::Table::new();
    table.insert(
        "tdmpc2".into(),
        toml::Value::try_from(&tr.agent.cfg).map_err(|e| Error::Config { field: "tdmpc2".into(), msg: e.to_string() })?,
    );
    std::fs::write(dir.join("config.toml"), toml::to_string(&table).unwrap_or_default())
        .map_err(|e| Error::Io { path: dir.join("config.toml"), source: e })?;
    let s = tr.train(args.steps.unwrap_or(default_steps), Some(&dir), args.log_every, args.save_every)?;
    println!(
        "tdmpc2 {}: mean return {:.1} over the last episodes after {} steps ({} updates, {} episodes) in {:.1} s ({:.1} steps/s); run {}",
        args.task,
        s.mean_return,
        s.steps,
        s.updates,
        s.episodes,
        s.wall_seconds,
        s.steps_per_s,
        dir.display()
    );
    let returns = evaluate_tdmpc2(&mut tr.agent, eval_envs(), args.seed + 1000)?;
    let extra = sweep.as_ref().map(|f| f(&mut tr.agent, args.seed + 2000)).transpose()?;
    report(&args.task, &returns, extra, Some(&dir))
}

/// Prints the evaluation and writes `eval.json` into `dir` (the task's extra figures under
/// `sweep`).
fn report(task: &str, returns: &[f64], sweep: Option<serde_json::Value>, dir: Option<&Path>) -> Result<()> {
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n;
    let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    let (min, max) = returns.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &r| (a.min(r), b.max(r)));
    println!("tdmpc2 {task} eval over {} episodes: mean {mean:.1} ± {std:.1}, min {min:.1}, max {max:.1}", returns.len());
    if let Some(d) = dir {
        let p = d.join("eval.json");
        let j = serde_json::json!({ "task": task, "episodes": returns.len(), "mean_return": mean, "std_return": std, "min_return": min, "max_return": max, "returns": returns, "sweep": sweep });
        std::fs::write(&p, serde_json::to_string_pretty(&j).unwrap_or_default()).map_err(|e| Error::Io { path: p.clone(), source: e })?;
        println!("wrote {}", p.display());
    }
    Ok(())
}
