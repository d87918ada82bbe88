//! What the training examples share: the command-line flags, the step from flags to a
//! [`TrainConfig`], and ([`legged`]) the train → evaluate → film flow of the locomotion
//! tasks. Each example keeps its own defaults, task and evaluation.

#![allow(dead_code)] // each example uses its own subset

pub mod legged;

use clap::Parser;
use legged_rl::Result;
use legged_rl::algos::{Comm, Local, Summary, TrainConfig};
use std::path::PathBuf;
use std::sync::Arc;

/// The flags every training example takes.
#[derive(Parser, Clone)]
pub struct Args {
    /// The one seed of the run.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Env-step budget (policy steps summed over envs); the example sets the default.
    #[arg(long)]
    pub steps: Option<u64>,
    /// Wall-clock budget, minutes; the example sets the default.
    #[arg(long)]
    pub minutes: Option<f64>,
    /// Parallel envs; the example sets the default.
    #[arg(long)]
    pub envs: Option<usize>,
    /// Threads stepping the envs and computing the update (results do not depend on it).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Root of the run directories.
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
    /// A TOML file with `[runner]`, `[ppo]` (and, for tasks, `[env]`) tables; every entry it
    /// does not give keeps the example's recipe (a file with only `[env.task]` changes only
    /// the task parameters). Its `[runner]` `max_steps`, `minutes`, `num_envs` and `threads`
    /// hold unless `--steps`, `--minutes`, `--envs` or `--threads` is given.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Evaluate this checkpoint instead of training.
    #[arg(long)]
    pub eval: Option<PathBuf>,
    /// Train with an adversarial motion prior (AMP) on these expert motions: `mocap` (the
    /// shipped dog motion capture, retargeted to the Go2), `manual` (the task's hand-designed
    /// clips: gaits for walk, a keyframe clip for stairs, box and stand-up), `video` (those
    /// manual clips filmed by the synthetic casual video and recovered by the video pipeline;
    /// walk and stand-up), or a motion file / folder of AMP JSON files. Turns on the `[amp]` defaults when the config
    /// has no `[amp]` table; an `[amp]` table without this flag uses `mocap`.
    #[arg(long)]
    pub motions: Option<String>,
    /// Continue training exactly where this checkpoint left it (weights, optimizer,
    /// normalizers, RNG, iteration, lr and every env's state: same `--envs` and rank count);
    /// the step budget counts from the start of the original run, the minute budget from now.
    #[arg(long)]
    pub resume: Option<PathBuf>,
    /// Start from this checkpoint's policy weights and normalizers (same architecture), with
    /// a fresh optimizer, iteration count and envs: a warm start, e.g. an expert from a walk
    /// policy of the same task.
    #[arg(long)]
    pub init: Option<PathBuf>,
    /// The robot (legged examples): a robot TOML (fields of `sim::RobotConfig`) or a `.urdf`
    /// file (joints and feet detected from the FR/FL/RR/RL naming). Default: our Go2.
    #[arg(long)]
    pub robot: Option<PathBuf>,
    /// Data-parallel training over MPI: run under `mpirun -np N`; every rank steps `--envs`
    /// envs and rank 0 writes the run. Needs a build with `--features mpi`.
    #[arg(long)]
    pub mpi: bool,
    /// Sweep mode: independent runs of these seeds (comma-separated), one after another, or
    /// shared out over the ranks under `mpirun` (with `--features mpi`); a table of every
    /// run's figures at the end and in `<out>/<task>/sweep.json`.
    #[arg(long, value_delimiter = ',')]
    pub sweep_seeds: Vec<u64>,
    /// Sweep mode over config files (comma-separated; crossed with `--sweep-seeds`).
    #[arg(long, value_delimiter = ',')]
    pub sweep_configs: Vec<PathBuf>,
    /// A reduced actor observation (legged examples; the critic keeps the full one):
    /// `top:K`, the K most important values of the `--importance` ranking; `mirror-top:K`,
    /// the same taken in left–right pairs so that symmetry augmentation still applies; or a
    /// comma-separated list of value names (`joint_vel.left_knee,base_ang_vel.z,…`, as
    /// `importance.json` and `policy.json` name them). Sets `[env] actor_obs`.
    #[arg(long)]
    pub actor_obs: Option<String>,
    /// The `importance.json` (written by the `feature_importance` example) that
    /// `--actor-obs top:K` ranks by.
    #[arg(long)]
    pub importance: Option<PathBuf>,
}

/// The process's place in an MPI job (one process: rank 0 of 1). Holds MPI open while it
/// lives.
pub struct Job {
    pub comm: Arc<dyn Comm>,
    #[cfg(feature = "mpi")]
    _universe: Option<mpi::environment::Universe>,
}

impl Job {
    /// Starts MPI when `--mpi` or a sweep asks for it (a sweep outside `mpirun`, or built
    /// without the `mpi` feature, runs in this one process).
    pub fn start(args: &Args) -> Result<Job> {
        let sweep = !args.sweep_seeds.is_empty() || !args.sweep_configs.is_empty();
        if args.mpi && sweep {
            return Err(legged_rl::Error::Config { field: "--mpi".into(), msg: "a sweep shares runs over the ranks; drop --mpi".into() });
        }
        let under_mpirun = std::env::var_os("OMPI_COMM_WORLD_SIZE").or(std::env::var_os("PMI_SIZE")).is_some();
        if under_mpirun && !args.mpi && !sweep {
            return Err(legged_rl::Error::Config {
                field: "--mpi".into(),
                msg: "started by mpirun without --mpi: every rank would train the same run alone; pass --mpi (data-parallel) or a sweep"
                    .into(),
            });
        }
        #[cfg(not(feature = "mpi"))]
        if under_mpirun {
            return Err(legged_rl::Error::Config {
                field: "--mpi".into(),
                msg: "started by mpirun, but this build has no MPI; build with `--features mpi`".into(),
            });
        }
        #[cfg(feature = "mpi")]
        if args.mpi || (sweep && under_mpirun) {
            let (universe, comm) = legged_rl::algos::MpiComm::init()?;
            return Ok(Job { comm: Arc::new(comm), _universe: Some(universe) });
        }
        #[cfg(not(feature = "mpi"))]
        if args.mpi {
            return Err(legged_rl::Error::Config {
                field: "--mpi".into(),
                msg: "this build has no MPI; build with `--features mpi` (Debian: apt install libopenmpi-dev openmpi-bin libclang-dev)"
                    .into(),
            });
        }
        Ok(Job {
            comm: Arc::new(Local),
            #[cfg(feature = "mpi")]
            _universe: None,
        })
    }

    pub fn is_root(&self) -> bool {
        self.comm.rank() == 0
    }

    /// Passes `r` on; an error on one rank of several ends the whole job (the other ranks
    /// wait in a collective otherwise), with the error and the rank on stderr.
    pub fn finish(&self, r: Result<()>) -> Result<()> {
        if let Err(e) = &r
            && self.comm.size() > 1
        {
            eprintln!("error on rank {} of {}: {e}", self.comm.rank(), self.comm.size());
            self.comm.abort(1);
        }
        r
    }
}

/// What an example uses for the flags that were not given.
#[derive(Clone, Copy)]
pub struct Defaults {
    pub steps: u64,
    pub minutes: Option<f64>,
    pub envs: usize,
    pub threads: usize,
}

impl Args {
    /// The run's config: `--config` if given (else `default`), then the flags on top.
    pub fn train_config(&self, default: TrainConfig, d: Defaults) -> Result<TrainConfig> {
        // the `[runner]` keys the file gives (they then beat the example's defaults, not the flags)
        let mut given = std::collections::BTreeSet::new();
        let mut cfg = match &self.config {
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|e| legged_rl::Error::Io { path: p.clone(), source: e })?;
                // only what the file gives overrides the example's recipe, table by table
                let cfg = legged_rl::algos::overlay_toml(&default, &text, p)?;
                if let Ok(t) = text.parse::<toml::Table>()
                    && let Some(r) = t.get("runner").and_then(toml::Value::as_table)
                {
                    given.extend(r.keys().cloned());
                }
                cfg
            }
            None => default,
        };
        let file = |k: &str| given.contains(k);
        if let Some(r) = &self.robot {
            let robot = legged_rl::sim::RobotConfig::from_file(r)?;
            let value = toml::Value::try_from(robot).map_err(|e| legged_rl::Error::Config { field: "robot".into(), msg: e.to_string() })?;
            match cfg.env.get_mut("sim").and_then(|s| s.as_table_mut()) {
                Some(sim) => drop(sim.insert("robot".into(), value)),
                None => {
                    return Err(legged_rl::Error::Config { field: "robot".into(), msg: "--robot applies to the legged examples".into() });
                }
            }
        }
        if let Some(spec) = &self.actor_obs {
            let names = self.actor_obs_names(spec)?;
            let value = toml::Value::Array(names.into_iter().map(toml::Value::String).collect());
            if !cfg.env.contains_key("sim") {
                return Err(legged_rl::Error::Config { field: "--actor-obs".into(), msg: "applies to the legged examples".into() });
            }
            cfg.env.insert("actor_obs".into(), value);
        }
        let threads = self.threads.unwrap_or(if file("threads") { cfg.runner.threads } else { d.threads });
        cfg.runner.seed = self.seed;
        if self.steps.is_some() || !file("max_steps") {
            cfg.runner.max_steps = Some(self.steps.unwrap_or(d.steps));
        }
        if self.minutes.is_some() || !file("minutes") {
            cfg.runner.minutes = self.minutes.or(d.minutes);
        }
        cfg.runner.num_envs = self.envs.unwrap_or(if file("num_envs") { cfg.runner.num_envs } else { d.envs });
        cfg.runner.threads = threads;
        cfg.ppo.update_threads = threads;
        cfg.runner.out_dir = Some(self.out.clone());
        if self.motions.is_some() && cfg.amp.is_none() {
            cfg.amp = Some(legged_rl::algos::AmpConfig::default());
        }
        Ok(cfg)
    }
}

impl Args {
    /// The value names of `--actor-obs`: the K best of the `--importance` ranking for
    /// `top:K`, the K best taken in mirror pairs for `mirror-top:K`
    /// (`legged_rl::algos::top_k_mirrored`), else the comma-separated list.
    fn actor_obs_names(&self, spec: &str) -> Result<Vec<String>> {
        let bad = |msg: String| legged_rl::Error::Config { field: "--actor-obs".into(), msg };
        let (k, mirrored) = match (spec.strip_prefix("top:"), spec.strip_prefix("mirror-top:")) {
            (Some(k), _) => (k, false),
            (_, Some(k)) => (k, true),
            _ => return Ok(spec.split(',').map(|n| n.trim().to_string()).filter(|n| !n.is_empty()).collect()),
        };
        let k: usize = k.parse().map_err(|_| bad(format!("`{spec}`: K must be a whole number")))?;
        let path = self.importance.as_ref().ok_or_else(|| bad(format!("`{spec}` needs --importance <importance.json>")))?;
        let text = std::fs::read_to_string(path).map_err(|e| legged_rl::Error::Io { path: path.clone(), source: e })?;
        let report: legged_rl::algos::ImportanceReport = serde_json::from_str(&text).map_err(|e| legged_rl::Error::Format {
            path: path.clone(),
            location: format!("line {} column {}", e.line(), e.column()),
            msg: e.to_string(),
        })?;
        if k == 0 || k > report.ranking.len() {
            return Err(bad(format!("`{spec}` of a ranking of {} values", report.ranking.len())));
        }
        if mirrored {
            legged_rl::algos::top_k_mirrored(&report, k).map_err(|e| bad(format!("`{spec}` with {}: {e}", path.display())))
        } else {
            Ok(legged_rl::algos::top_k(&report, k))
        }
    }
}

/// Runs an example's body and reports an error by its message (which names the file, line or
/// field at fault) with exit code 1.
pub fn report(r: Result<()>) -> std::process::ExitCode {
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// One training run of a non-locomotion example: data-parallel with `--mpi` (rank 0
/// prints), resumed with `--resume`; sweep mode belongs to the locomotion examples.
pub fn train<E: legged_rl::envs::Env>(args: &Args, cfg: TrainConfig, make: impl Fn() -> E) -> Result<()> {
    if !args.sweep_seeds.is_empty() || !args.sweep_configs.is_empty() {
        return Err(legged_rl::Error::Config { field: "--sweep-seeds".into(), msg: "sweep mode is for the locomotion examples".into() });
    }
    let job = Job::start(args)?;
    let r = legged_rl::algos::Runner::new_distributed(cfg, job.comm.clone(), |_| make()).and_then(|mut runner| {
        maybe_resume(args, &mut runner)?;
        let s = runner.learn()?;
        if job.is_root() {
            print_summary(&s);
        }
        Ok(())
    });
    job.finish(r)
}

/// Loads `--resume` into the runner, if given.
pub fn maybe_resume<E: legged_rl::envs::Env>(args: &Args, runner: &mut legged_rl::algos::Runner<E>) -> Result<()> {
    if let Some(p) = &args.init {
        match runner.init_weights(&legged_rl::nets::Checkpoint::load(p)?)? {
            None => println!("policy weights from {}", p.display()),
            Some(m) => println!(
                "actor weights from {}, inputs matched by name: {} shared, {} new at zero weight, {} of the checkpoint's unused{}; the critic starts afresh",
                p.display(),
                m.matched,
                m.new,
                m.unused.len(),
                if m.unused.is_empty() { String::new() } else { format!(" ({})", m.unused.join(", ")) }
            ),
        }
    }
    if let Some(p) = &args.resume {
        runner.load(p)?;
        println!("resumed from {} at iteration {}", p.display(), runner.iteration);
    }
    Ok(())
}

/// The one-line summary of a finished run.
pub fn print_summary(s: &Summary) {
    let dir = s.run_dir.as_ref().map_or(String::new(), |d| d.display().to_string());
    println!(
        "{}: mean return {:.2}, mean episode length {:.0} after {} steps ({} iterations) in {:.1} s ({:.0} steps/s); run {dir}",
        s.task, s.mean_return, s.mean_episode_length, s.steps, s.iterations, s.wall_seconds, s.steps_per_s
    );
}

/// Evaluates the deterministic policy of the checkpoint at `path` over 100 episodes of
/// envs made by `make` and prints mean / min / max return.
pub fn evaluate_checkpoint<E: legged_rl::envs::Env>(path: &std::path::Path, seed: u64, make: impl Fn() -> E) -> Result<()> {
    // evaluation is one env in one process, whatever trained the policy; the policy alone is
    // read, so a weights-only file evaluates too
    let ck = legged_rl::nets::Checkpoint::load(path)?;
    let mut cfg = TrainConfig::from_checkpoint(&ck)?;
    cfg.runner.num_envs = 1;
    let task = cfg.runner.task.clone();
    let mut runner = legged_rl::algos::Runner::new(cfg, |_| make())?;
    runner.init_weights(&ck)?;
    let returns = legged_rl::algos::evaluate(&runner.ppo.policy, (0..100).map(|_| make()).collect(), seed)?;
    print_returns(&task, &returns);
    Ok(())
}

/// Prints mean / min / max of evaluation returns.
pub fn print_returns(task: &str, returns: &[f64]) {
    let mean = returns.iter().sum::<f64>() / returns.len().max(1) as f64;
    let (min, max) = returns.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &r| (a.min(r), b.max(r)));
    println!("{task} eval over {} episodes: mean {mean:.1}, min {min:.1}, max {max:.1}", returns.len());
}
