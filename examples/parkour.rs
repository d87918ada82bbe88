//! Parkour (parkour-multi-expert-distillation.md): expert skills on their own courses.
//!
//! ```text
//! # the walk expert, warm-started from the flat walk policy (runs/parkour_walk/<stamp>/)
//! cargo run --release --example parkour -- expert walk --init assets/policies/walk/policy.safetensors
//! # another skill's expert, warm-started from the walk expert (same observation layout)
//! cargo run --release --example parkour -- expert climb --init runs/parkour_walk/<stamp>/checkpoints/model_<it>.safetensors
//! # evaluate a saved expert on its own course (every difficulty row)
//! cargo run --release --example parkour -- expert climb --eval runs/parkour_climb/<stamp>/checkpoints/model_<it>.safetensors
//! ```
//! ```text
//! # DAgger distillation of the experts into the depth-camera student (runs/parkour_distill/<stamp>/)
//! cargo run --release --example parkour -- distill --expert walk=CK --expert climb=CK --minutes 30
//! # success of a student per skill (rows 5–9) and on the two parkour lines into eval_all.json, line.gif
//! cargo run --release --example parkour -- distill --eval runs/parkour_distill/<stamp>/checkpoints/model_<it>.safetensors
//! ```
//! ```text
//! # an expert (or a fine-tuned student) on every skill's course and the two parkour lines (one
//! # row of table 4) into eval_all.json, and line.gif
//! cargo run --release --example parkour -- eval-expert runs/parkour_walk/<stamp>/checkpoints/model_<it>.safetensors
//! # the same with actions sampled from the policy's Gaussian (eval_all_sampled.json)
//! cargo run --release --example parkour -- eval-expert CK --sampled
//! # PPO fine-tuning of a distilled student on all nine courses (runs/parkour_finetune/<stamp>/)
//! cargo run --release --example parkour -- finetune --init runs/parkour_distill/<stamp>/checkpoints/model_<it>.safetensors
//! # the hierarchical baseline: a selector that picks which expert acts, and its evaluation
//! cargo run --release --example parkour -- hierarchical --expert walk=CK --expert climb=CK --minutes 10
//! cargo run --release --example parkour -- hierarchical --expert walk=CK --expert climb=CK --eval SELECTOR_CK
//! # the table-4 matrix of several policies: matrix.json and matrix.png in DIR
//! cargo run --release --example parkour -- matrix pi_w=A/eval_all.json pi_D=B/eval_all.json --out DIR
//! ```
//! Skills: walk, climb, climb_down, jump, tables, rock_pile, low_wall, beams, stepping_stones.
//! Every flag after the skill is the usual training flag set (`--minutes`, `--seed`, `--config`,
//! …). An expert trains on a terrain of its course only (10 difficulty rows, curriculum on
//! success) with the task's default config; `eval.json` holds the success rate per row
//! (10 episodes each) and over the rows of difficulty ≥ 0.5; `rollout.gif` films row 5.
//! Experts are warm starts: the flat walk policy's actor (its inputs matched by name, the goal
//! and the elevation map new at zero weight) or another expert's; the recipe pre-trains the
//! critic for 20 iterations first. From scratch the recipe's fall penalty makes standing
//! still the best answer (docs/results.md, 2026-12-21).

mod common;

use clap::Parser;
use common::Defaults;
use common::legged::TaskExample;
use legged_rl::envs::legged::Task;
use legged_rl::envs::tasks::parkour::{self, Parkour, SkillEval, parkour_terrain};
use legged_rl::sim::Terrain;
use legged_rl::sim::terrain::Skill;
use legged_rl::viz::RolloutVideo;
use legged_rl::{Error, Result};
use std::sync::OnceLock;

/// The skill of this process (the example's hooks are plain functions).
static SKILL: OnceLock<Skill> = OnceLock::new();

fn skill() -> Skill {
    *SKILL.get().expect("set in main")
}

fn print(r: &SkillEval) {
    let per: Vec<String> = r.per_level.iter().map(|l| format!("{:.3} m {:.0} %", l.height, 100.0 * l.success_rate)).collect();
    println!("parkour eval ({}): success per row: {}", r.skill, per.join(", "));
    println!("parkour eval ({}): success {:.1} %, falls {:.1} % over rows 5-9", r.skill, 100.0 * r.success_rate, 100.0 * r.fall_rate);
}

fn expert(args: Vec<String>) -> Result<()> {
    let example = TaskExample::<Parkour, SkillEval> {
        defaults: Defaults { steps: 200_000_000, minutes: Some(30.0), envs: 256, threads: 2 },
        evaluate: |cfg, seed, policy| parkour::evaluate_skill(cfg, skill(), 5..10, 10, seed, |o, _, a| policy(o, a), || {}),
        print,
        video: RolloutVideo { seconds: 10.0, command: None, ..RolloutVideo::default() },
        pictures: |_, _| Ok(()),
        tune: |c| {
            c.runner.task = format!("parkour_{}", skill().name());
            // half the recipe's entropy bonus: at 0.01 the walk expert's std sat at 0.7 after 20 M steps
            c.ppo.entropy_coef = 0.005;
            // every expert starts from another policy's actor: pre-train the fresh or foreign critic
            c.ppo.critic_warmup_iterations = 20;
            let mut env = Parkour::default_config();
            env.sim.terrain = Terrain::Grid(parkour_terrain(10, &[skill()], 8.0));
            c.env = toml::Table::try_from(env).expect("task configs serialize to TOML");
        },
        attach: |_| Ok(()),
        prepare: |env| env.set_level(5),
    };
    example.run(common::Args::parse_from(args))
}

/// Flags of the distillation stage.
#[derive(clap::Parser, Debug)]
struct DistillArgs {
    /// An expert checkpoint per skill, `skill=path` (repeat the flag); a skill without one is
    /// labelled by the walk expert, which is required.
    #[arg(long = "expert", value_parser = parse_expert)]
    experts: Vec<(Skill, std::path::PathBuf)>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Parallel envs (each renders four depth cameras every 5 steps).
    #[arg(long, default_value_t = 64)]
    envs: usize,
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Wall-clock budget, minutes.
    #[arg(long, default_value_t = 30.0)]
    minutes: f64,
    /// Iteration budget (each `num_steps_per_env` steps of every env).
    #[arg(long)]
    iterations: Option<usize>,
    #[arg(long, default_value = "runs")]
    out: std::path::PathBuf,
    /// A TOML file with a `[distill]` table (fields of `algos::DistillConfig`; the ones it
    /// gives replace the example's defaults). Its `expert_weights` are in the skill order
    /// above (walk, climb, climb_down, jump, tables, rock_pile, low_wall, beams,
    /// stepping_stones).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Evaluate this student checkpoint instead of training.
    #[arg(long)]
    eval: Option<std::path::PathBuf>,
    /// Continue exactly where this checkpoint of the same stage left it (student, optimizer,
    /// aggregate buffer, RNGs, every env's state: same flags); the minute budget counts from
    /// now, `--iterations` from the original start.
    #[arg(long)]
    resume: Option<std::path::PathBuf>,
    /// Start the student (or selector) from this one's weights — a checkpoint of an earlier
    /// run or a weights-only file of `export --weights-only` — with an empty buffer and the
    /// β schedule from its start (`Distillation::init_student`); the architecture must match.
    #[arg(long, conflicts_with = "resume")]
    init: Option<std::path::PathBuf>,
    /// Evaluation episodes per row (rows 5–9 of every skill).
    #[arg(long, default_value_t = 10)]
    episodes: usize,
}

impl DistillArgs {
    /// The budgets, seed and run folder of a distillation-style run named `task`.
    fn runner_config(&self, task: &str) -> legged_rl::algos::RunnerConfig {
        legged_rl::algos::RunnerConfig {
            task: task.into(),
            seed: self.seed,
            num_envs: self.envs,
            threads: self.threads,
            max_iterations: self.iterations,
            minutes: Some(self.minutes),
            // each checkpoint holds the aggregate buffer (≈ 80 MB at the defaults)
            save_interval: 100,
            out_dir: Some(self.out.clone()),
            ..legged_rl::algos::RunnerConfig::default()
        }
    }
}

/// The one-line summary of a distillation-style run.
fn print_run(name: &str, s: &legged_rl::algos::Summary) {
    let dir = s.run_dir.as_ref().map_or(String::new(), |d| d.display().to_string());
    println!("{name}: {} iterations, {} steps in {:.1} s; run {dir}", s.iterations, s.steps, s.wall_seconds);
}

fn parse_expert(s: &str) -> std::result::Result<(Skill, std::path::PathBuf), String> {
    let (name, path) = s.split_once('=').ok_or_else(|| format!("`{s}`: expected skill=path"))?;
    let skill = Skill::from_name(name).filter(|s| !Skill::HELD_OUT.contains(s)).ok_or_else(|| format!("unknown skill `{name}`"))?;
    Ok((skill, path.into()))
}

/// The student's env: every skill's column, four depth cameras, the scan for the critic and
/// the teacher only.
fn student_config() -> legged_rl::envs::tasks::ParkourConfig {
    parkour::with_student(Parkour::default_config(), parkour::StudentCameras::default())
}

/// The student of the paper's shape at our size: one CNN over each of the four 16 × 24 depth
/// images (conv 8@5×5 s2 → conv 16@3×3 s1 → FC 64 → 32), with the proprioception into an
/// LSTM of 128, then an MLP [256, 128].
fn default_distill() -> legged_rl::algos::DistillConfig {
    use legged_rl::algos::{DistillConfig, StudentConfig};
    use legged_rl::nets::ImageInput;
    use legged_rl::nets::{ConvEncoderConfig, RnnKind};
    let cams = parkour::StudentCameras::default();
    let encoder = ConvEncoderConfig {
        in_channels: 1,
        height: cams.height,
        width: cams.width,
        channels: vec![8, 16],
        kernels: vec![5, 3],
        strides: vec![2, 1],
        hidden: vec![64],
        latent: 32,
        ..ConvEncoderConfig::default()
    };
    DistillConfig {
        student: StudentConfig {
            student_hidden_dims: vec![256, 128],
            rnn_type: Some(RnnKind::Lstm),
            rnn_hidden_dim: 128,
            images: Some(ImageInput { count: cams.mounts.len(), encoder }),
            ..StudentConfig::default()
        },
        max_grad_norm: Some(1.0),
        // 8 iterations of 64 envs × 24 steps: every update passes over the whole aggregate,
        // so its size sets the update time (≈ 0.16 ms per stored transition on 2 cores)
        buffer_capacity: 12_288,
        ..DistillConfig::default()
    }
}

fn distill(argv: Vec<String>) -> Result<()> {
    use legged_rl::algos::distill::{self, StudentScratch};
    use legged_rl::algos::{Distillation, ExpertSet, Student};
    use legged_rl::envs::tasks::ParkourEnv;
    use legged_rl::envs::{Env, VecEnv};
    let a = DistillArgs::parse_from(argv);
    let cfg = student_config();
    let probe = ParkourEnv::new(cfg.clone())?;
    let (obs_dim, act_dim) = (probe.observation_space().dim(), probe.action_space().dim());
    if let Some(path) = &a.eval {
        let student = Student::load(path)?;
        let mut state = vec![0.0f32; 0];
        let mut scratch = StudentScratch::default();
        let st = std::cell::RefCell::new(&mut state);
        let dir = path.parent().and_then(std::path::Path::parent).unwrap_or(std::path::Path::new("."));
        evaluate_all(
            &cfg,
            a.episodes,
            a.seed + 1_000,
            |obs, _, out| {
                let n = obs.len() / obs_dim;
                let mut s = st.borrow_mut();
                if s.len() != n * student.state_size() {
                    s.resize(n * student.state_size(), 0.0);
                }
                out.copy_from_slice(student.infer(obs, n, &mut s, &mut scratch)?);
                Ok(())
            },
            || st.borrow_mut().fill(0.0),
            &dir.join("eval_all.json"),
        )?;
        let one = std::cell::RefCell::new(vec![0.0f32; student.state_size()]);
        return film_line(
            &cfg,
            |o, a| {
                a.copy_from_slice(student.infer(o, 1, &mut one.borrow_mut(), &mut scratch)?);
                Ok(())
            },
            || one.borrow_mut().fill(0.0),
            dir,
        );
    }
    let dc = distill_config(&a)?;
    let paths = expert_paths(&a)?;
    let mut teacher = ExpertSet::from_checkpoints(&paths, a.envs)?;
    let envs: Vec<ParkourEnv> = (0..a.envs).map(|i| ParkourEnv::with_index(cfg.clone(), i)).collect::<Result<_>>()?;
    let mut venv = VecEnv::new(envs, a.seed, a.threads)?;
    let mut d = Distillation::new(dc, obs_dim, act_dim, a.envs, Skill::EXPERTS.len())?;
    if let Some(p) = &a.init {
        d.init_student(Student::load(p)?)?;
    }
    if let Some(p) = &a.resume {
        distill::resume(&mut d, &mut venv, &mut teacher, &legged_rl::nets::Checkpoint::load(p)?)?;
    }
    let rc = a.runner_config("parkour_distill");
    let s = distill::learn(&mut d, &mut venv, &mut teacher, &rc)?;
    print_run("distill", &s);
    Ok(())
}

/// The example's `[distill]` defaults with the `--config` file's `[distill]` entries over
/// them, the seed of `--seed` and the update threads of `--threads`, validated.
fn distill_config(a: &DistillArgs) -> Result<legged_rl::algos::DistillConfig> {
    /// The `[distill]` table of a `--config` file (other tables are for other stages).
    #[derive(serde::Serialize, serde::Deserialize)]
    struct File {
        distill: legged_rl::algos::DistillConfig,
    }
    let mut dc = default_distill();
    if let Some(p) = &a.config {
        let text = std::fs::read_to_string(p).map_err(|e| Error::Io { path: p.clone(), source: e })?;
        // the file's entries over the example's defaults (the student shape included)
        dc = legged_rl::algos::overlay_toml(&File { distill: dc }, &text, p)?.distill;
    }
    dc.seed = a.seed;
    // the update's two gradient parts on the env threads (the result does not depend on it)
    dc.update_threads = a.threads;
    dc.validate()?;
    Ok(dc)
}

/// The expert checkpoint of every skill in `Skill::EXPERTS` order (the walk expert for a
/// skill without one), printed.
fn expert_paths(a: &DistillArgs) -> Result<Vec<std::path::PathBuf>> {
    let walk = a.experts.iter().find(|(s, _)| *s == Skill::Walk).map(|(_, p)| p.clone());
    let walk = walk.ok_or_else(|| Error::Config { field: "--expert".into(), msg: "the walk expert is required (walk=PATH)".into() })?;
    let paths: Vec<std::path::PathBuf> =
        Skill::EXPERTS.iter().map(|k| a.experts.iter().find(|(s, _)| s == k).map_or(walk.clone(), |(_, p)| p.clone())).collect();
    for (k, p) in Skill::EXPERTS.iter().zip(&paths) {
        println!("expert {}: {}", k.name(), p.display());
    }
    Ok(paths)
}

/// The hierarchical baseline (`algos::hierarchical`): a selector of the student's shape with
/// one score per expert, trained by DAgger on one-hot labels of each env's expert while the
/// experts it picks act; or, with `--eval SELECTOR`, its success on every course.
fn hierarchical(argv: Vec<String>) -> Result<()> {
    use legged_rl::algos::hierarchical::{ExpertSwitch, OneHotTeacher, argmax};
    use legged_rl::algos::{ActorCritic, Distillation, InferScratch, Student, distill};
    use legged_rl::envs::tasks::ParkourEnv;
    use legged_rl::envs::{Env, VecEnv};
    use legged_rl::nets::Checkpoint;
    let a = DistillArgs::parse_from(argv);
    let cfg = student_config();
    let probe = ParkourEnv::new(cfg.clone())?;
    let (obs_dim, act_dim) = (probe.observation_space().dim(), probe.action_space().dim());
    let teacher_dim = probe.teacher_space().map_or(0, |s| s.dim());
    let paths = expert_paths(&a)?;
    let experts: Vec<ActorCritic> =
        paths.iter().map(|p| Checkpoint::load(p).and_then(|ck| ActorCritic::from_checkpoint(&ck))).collect::<Result<_>>()?;
    let experts = std::sync::Arc::new(experts);
    let k = experts.len();
    if let Some(path) = &a.eval {
        let selector = Student::load(path)?;
        let dir = path.parent().and_then(std::path::Path::parent).unwrap_or(std::path::Path::new("."));
        let mut state = Vec::new();
        let (mut ss, mut es) = (distill::StudentScratch::default(), InferScratch::default());
        let mut t = vec![0.0f32; teacher_dim];
        let st = std::cell::RefCell::new(&mut state);
        return evaluate_all(
            &cfg,
            a.episodes,
            a.seed + 1_000,
            |obs, envs, out| {
                let n = envs.len();
                let mut s = st.borrow_mut();
                s.resize(n * selector.state_size(), 0.0);
                let scores = selector.infer(obs, n, &mut s, &mut ss)?;
                for (i, e) in envs.iter().enumerate() {
                    e.teacher_obs_into(&mut t);
                    let c = argmax(&scores[i * k..(i + 1) * k]);
                    experts[c].act_deterministic(&t, 1, &mut [], &mut es, &mut out[i * act_dim..(i + 1) * act_dim])?;
                }
                Ok(())
            },
            || st.borrow_mut().fill(0.0),
            &dir.join("eval_all.json"),
        );
    }
    let dc = distill_config(&a)?;
    let envs: Vec<ExpertSwitch<ParkourEnv>> = (0..a.envs)
        .map(|i| ParkourEnv::with_index(cfg.clone(), i).and_then(|e| ExpertSwitch::new(e, experts.clone())))
        .collect::<Result<_>>()?;
    let mut venv = VecEnv::new(envs, a.seed, a.threads)?;
    let mut d = Distillation::new(dc, obs_dim, k, a.envs, k)?;
    let mut teacher = OneHotTeacher::new(k, teacher_dim);
    if let Some(p) = &a.init {
        d.init_student(Student::load(p)?)?;
    }
    if let Some(p) = &a.resume {
        distill::resume(&mut d, &mut venv, &mut teacher, &legged_rl::nets::Checkpoint::load(p)?)?;
    }
    let rc = a.runner_config("parkour_hierarchical");
    let s = distill::learn(&mut d, &mut venv, &mut teacher, &rc)?;
    print_run("hierarchical", &s);
    Ok(())
}

/// Success of a PPO policy (an expert, or a fine-tuned student) on every skill's course,
/// rows 5–9, 10 episodes each: one row of the paper's table 4, printed and written to
/// `eval_all.json` beside the run. The env is the checkpoint's own (an expert's observation,
/// or the student's cameras) on the nine-course terrain; a recurrent policy keeps one state
/// per evaluated env, zeroed at each row's start.
///
/// With `--sampled` the actions are drawn from the policy's Gaussian (its mean plus its std
/// times normal noise, seeded) instead of the mean, into `eval_all_sampled.json` and no film:
/// the success the training episodes see, for a policy whose mean does worse than its samples.
fn eval_ppo(argv: Vec<String>) -> Result<()> {
    use legged_rl::nets::Checkpoint;
    let usage = || Error::Config { field: "parkour".into(), msg: "usage: parkour eval-expert CHECKPOINT [--sampled]".into() };
    let path = std::path::PathBuf::from(argv.get(2).ok_or_else(usage)?);
    let sampled = match argv.get(3).map(String::as_str) {
        None => false,
        Some("--sampled") => true,
        Some(_) => return Err(usage()),
    };
    let ck = Checkpoint::load(&path)?;
    let mut cfg = common::legged::task_config::<Parkour>(&legged_rl::algos::TrainConfig::from_checkpoint(&ck)?)?;
    cfg.sim.terrain = Parkour::default_config().sim.terrain;
    let dir = path.parent().and_then(std::path::Path::parent).unwrap_or(std::path::Path::new("."));
    let mut actor = PpoActor::new(&ck, &cfg)?;
    if sampled {
        use rand::SeedableRng;
        actor.noise = Some(rand_chacha::ChaCha8Rng::seed_from_u64(1_000));
    }
    actor.evaluate_and_film(&cfg, 1_000, dir)
}

/// A PPO checkpoint's actor with a recurrent state per row (for any row count): the
/// deterministic action, or a sample of its Gaussian when `noise` holds an RNG.
struct PpoActor {
    ac: legged_rl::algos::ActorCritic,
    obs_dim: usize,
    state: Vec<f32>,
    scratch: legged_rl::algos::InferScratch,
    noise: Option<rand_chacha::ChaCha8Rng>,
}

impl PpoActor {
    fn new(ck: &legged_rl::nets::Checkpoint, cfg: &legged_rl::envs::tasks::ParkourConfig) -> Result<Self> {
        use legged_rl::envs::Env;
        let ac = legged_rl::algos::ActorCritic::from_checkpoint(ck)?;
        let obs_dim = legged_rl::envs::tasks::ParkourEnv::new(cfg.clone())?.observation_space().dim();
        if obs_dim != ac.obs_dim {
            return Err(Error::Invalid {
                op: "parkour eval",
                msg: format!("the policy reads {} values, its env gives {obs_dim}", ac.obs_dim),
            });
        }
        Ok(PpoActor { ac, obs_dim, state: Vec::new(), scratch: Default::default(), noise: None })
    }
    fn act(&mut self, obs: &[f32], out: &mut [f32]) -> Result<()> {
        let rows = obs.len() / self.obs_dim;
        self.state.resize(rows * self.ac.state_dims().0, 0.0);
        self.ac.act_deterministic(obs, rows, &mut self.state, &mut self.scratch, out)?;
        if let (Some(rng), Some(g)) = (&mut self.noise, &self.ac.dist) {
            let mean = out.to_vec();
            g.sample_into(&mean, rng, out);
        }
        Ok(())
    }
    fn reset(&mut self) {
        self.state.fill(0.0);
    }
    /// [`evaluate_all`] into `dir/eval_all.json`, then [`film_line`]; with sampled actions
    /// (`noise`) into `dir/eval_all_sampled.json` and no film.
    fn evaluate_and_film(self, cfg: &legged_rl::envs::tasks::ParkourConfig, seed: u64, dir: &std::path::Path) -> Result<()> {
        let sampled = self.noise.is_some();
        let me = std::cell::RefCell::new(self);
        let file = dir.join(if sampled { "eval_all_sampled.json" } else { "eval_all.json" });
        evaluate_all(cfg, 10, seed, |o, _, a| me.borrow_mut().act(o, a), || me.borrow_mut().reset(), &file)?;
        if sampled {
            return Ok(());
        }
        film_line(cfg, |o, a| me.borrow_mut().act(o, a), || me.borrow_mut().reset(), dir)
    }
}

/// The fine-tune's recipe (§3.4): the distilled student as a PPO actor (its CNN, LSTM and
/// MLP through `ppo.actor_images`, loaded by `--init STUDENT`), a fresh critic on the
/// privileged observation (the expert's, with contacts, friction, mass and base height; no
/// images) pre-trained for 50 iterations while the actor waits; conservative steps (init
/// std 0.2, lr 1e-4 adaptive, entropy 0.001); table 2's weights over the experts' standard
/// terms, on all nine courses, 64 envs.
fn finetune_recipe() -> legged_rl::algos::TrainConfig {
    let mut c = common::legged::recipe::<Parkour>();
    c.runner.task = "parkour_finetune".into();
    let mut env = student_config();
    env.task.rewards = parkour::ParkourRewards::fine_tune();
    // table 3's critic map: 6 m × 3 m, 0.2 m apart, besides the 2 m × 1 m scan
    env.height_scan.critic_map = Some(legged_rl::envs::legged::MapGrid { nx: 31, ny: 16, step: 0.2 });
    c.env = toml::Table::try_from(env).expect("task configs serialize to TOML");
    let s = default_distill().student;
    let p = &mut c.ppo;
    p.rnn_type = s.rnn_type;
    p.rnn_hidden_dim = s.rnn_hidden_dim;
    p.rnn_num_layers = s.rnn_num_layers;
    p.actor_hidden_dims = s.student_hidden_dims;
    p.activation = s.activation;
    p.actor_images = s.images;
    p.critic_hidden_dims = vec![512, 256, 128];
    p.init_noise_std = 0.2;
    p.learning_rate = 1e-4;
    p.entropy_coef = 0.001;
    p.critic_warmup_iterations = 50;
    c
}

/// PPO fine-tuning of a distilled student (`--init STUDENT`), then its evaluation on every
/// course (`eval_all.json`) and on the held-out parkour lines.
fn finetune(argv: Vec<String>) -> Result<()> {
    use legged_rl::algos::Runner;
    use legged_rl::envs::tasks::ParkourEnv;
    let args = common::Args::parse_from(argv);
    if let Some(p) = &args.eval {
        return eval_ppo(vec![String::new(), String::new(), p.display().to_string()]);
    }
    if args.init.is_none() && args.resume.is_none() {
        return Err(Error::Config { field: "--init".into(), msg: "fine-tuning starts from a distilled student: --init STUDENT_CK".into() });
    }
    let cfg = args.train_config(finetune_recipe(), Defaults { steps: 200_000_000, minutes: Some(30.0), envs: 64, threads: 2 })?;
    let tcfg = common::legged::task_config::<Parkour>(&cfg)?;
    ParkourEnv::new(tcfg.clone())?; // the config's error before spawning envs
    let mut runner = Runner::new(cfg, |i| ParkourEnv::with_index(tcfg.clone(), i).expect("checked above"))?;
    common::maybe_resume(&args, &mut runner)?;
    let s = runner.learn()?;
    common::print_summary(&s);
    let dir = s.run_dir.clone().unwrap_or_default();
    PpoActor::new(&runner.checkpoint()?, &tcfg)?.evaluate_and_film(&tcfg, args.seed + 1_000, &dir)
}

/// `cfg` on a held-out parkour line (`Skill::HELD_OUT`): one column of 12 m tiles (10 m from
/// start to goal), so 16 s episodes.
fn line_config(cfg: &legged_rl::envs::tasks::ParkourConfig, line_skill: Skill) -> legged_rl::envs::tasks::ParkourConfig {
    let mut line = cfg.clone();
    line.sim.terrain = Terrain::Grid(parkour_terrain(10, &[line_skill], 12.0));
    line.episode_length_s = 16.0;
    line
}

/// A rollout of one policy (single-row `act`) on the held-out parkour line (row 7, 16 s),
/// filmed into `line.gif` in `dir`. `reset` runs at each episode's first step (the time-left
/// observation reads 1 only there), so a recurrent policy starts every episode afresh.
fn film_line(
    cfg: &legged_rl::envs::tasks::ParkourConfig,
    mut act: impl FnMut(&[f32], &mut [f32]) -> Result<()>,
    mut reset: impl FnMut(),
    dir: &std::path::Path,
) -> Result<()> {
    use legged_rl::envs::Env;
    let (line, _, _) = parkour::skill_eval_config(&line_config(cfg, Skill::Line), Skill::Line)?;
    let mut env = legged_rl::envs::tasks::ParkourEnv::new(line)?;
    env.set_level(7);
    let terms = env.observation_terms();
    let goal =
        terms.iter().find(|t| t.name.starts_with("goal")).ok_or_else(|| Error::Invalid { op: "film_line", msg: "no goal term".into() })?;
    let t_left = goal.start + 4;
    let video = RolloutVideo { seconds: 16.0, command: None, seed: 2_000, ..RolloutVideo::default() };
    let path = dir.join("line.gif");
    let v = legged_rl::viz::record_rollout(&mut env, &video, &path, |o, a| {
        if o[t_left] >= 1.0 - 1e-6 {
            reset();
        }
        act(o, a)
    })?;
    println!("wrote {} ({} frames, {} falls, {:.1} s)", path.display(), v.frames, v.terminations, v.wall_seconds);
    Ok(())
}

/// `parkour::evaluate_skill` on every expert skill (rows 5–9), then on the two held-out parkour
/// lines ([`line_config`]), printed and written to `out`.
fn evaluate_all(
    cfg: &legged_rl::envs::tasks::ParkourConfig,
    episodes: usize,
    seed: u64,
    mut policy: impl FnMut(&[f32], &[legged_rl::envs::tasks::ParkourEnv], &mut [f32]) -> Result<()>,
    mut begin_level: impl FnMut(),
    out: &std::path::Path,
) -> Result<()> {
    let mut rows = Vec::new();
    for skill in Skill::EXPERTS {
        let r = parkour::evaluate_skill(cfg, skill, 5..10, episodes, seed, &mut policy, &mut begin_level)?;
        print(&r);
        rows.push(r);
    }
    for line in Skill::HELD_OUT {
        let r = parkour::evaluate_skill(&line_config(cfg, line), line, 5..10, episodes, seed, &mut policy, &mut begin_level)?;
        print(&r);
        rows.push(r);
    }
    let text = serde_json::to_string_pretty(&rows).map_err(|e| Error::Invalid { op: "parkour eval", msg: e.to_string() })?;
    std::fs::write(out, text).map_err(|e| Error::Io { path: out.to_path_buf(), source: e })?;
    println!("wrote {}", out.display());
    Ok(())
}

/// The table-4 matrix: `parkour matrix NAME=eval_all.json … [--out DIR]` reads each policy's
/// `eval_all.json` (written by `eval-expert`, `distill --eval`, `finetune`, `hierarchical
/// --eval`), prints one markdown row per policy (success % per course), and writes
/// `matrix.json` and `matrix.png` into DIR (default: the current folder).
fn matrix(argv: &[String]) -> Result<()> {
    let mut out = std::path::PathBuf::from(".");
    let mut rows: Vec<(String, Vec<(String, f64)>)> = Vec::new();
    let mut it = argv.iter();
    while let Some(a) = it.next() {
        if a == "--out" {
            out = it.next().ok_or_else(|| Error::Config { field: "--out".into(), msg: "needs a folder".into() })?.into();
            continue;
        }
        let (name, path) = a
            .split_once('=')
            .ok_or_else(|| Error::Config { field: "parkour matrix".into(), msg: format!("`{a}`: expected NAME=eval_all.json") })?;
        let p = std::path::PathBuf::from(path);
        let text = std::fs::read_to_string(&p).map_err(|e| Error::Io { path: p.clone(), source: e })?;
        // read as plain JSON: the per-level `cot` is NaN, written as null
        let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::Format {
            path: p.clone(),
            location: "eval_all.json".into(),
            msg: e.to_string(),
        })?;
        let bad = |at: String| Error::Format { path: p.clone(), location: at, msg: "expected a list of {skill, success_rate, …}".into() };
        let list = v.as_array().ok_or_else(|| bad("top level".into()))?;
        let mut evals = Vec::new();
        for (i, e) in list.iter().enumerate() {
            let skill = e["skill"].as_str().ok_or_else(|| bad(format!("[{i}].skill")))?;
            let rate = e["success_rate"].as_f64().ok_or_else(|| bad(format!("[{i}].success_rate")))?;
            evals.push((skill.to_string(), rate));
        }
        rows.push((name.to_string(), evals));
    }
    if rows.is_empty() {
        return Err(Error::Config {
            field: "parkour matrix".into(), msg: "usage: parkour matrix NAME=eval_all.json … [--out DIR]".into()
        });
    }
    let cols: Vec<String> = Skill::EXPERTS.iter().chain(&Skill::HELD_OUT).map(|s| s.name().to_string()).collect();
    let values: Vec<Vec<Option<f64>>> =
        rows.iter().map(|(_, ev)| cols.iter().map(|c| ev.iter().find(|e| &e.0 == c).map(|e| e.1)).collect()).collect();
    println!("| policy | {} |", cols.join(" | "));
    println!("|---|{}", "---|".repeat(cols.len()));
    for ((name, _), v) in rows.iter().zip(&values) {
        let cells: Vec<String> = v.iter().map(|x| x.map_or("–".into(), |r| format!("{:.0}", 100.0 * r))).collect();
        println!("| {name} | {} |", cells.join(" | "));
    }
    std::fs::create_dir_all(&out).map_err(|e| Error::Io { path: out.clone(), source: e })?;
    let names: Vec<String> = rows.iter().map(|r| r.0.clone()).collect();
    let json = serde_json::json!({ "terrains": cols, "policies": names, "success_rate": values });
    let jp = out.join("matrix.json");
    std::fs::write(&jp, serde_json::to_string_pretty(&json).unwrap_or_default()).map_err(|e| Error::Io { path: jp.clone(), source: e })?;
    let pp = out.join("matrix.png");
    legged_rl::viz::draw_success_matrix("parkour success rate, % (rows 5-9 of each course)", &names, &cols, &values).save_png(&pp)?;
    println!("wrote {} and {}", jp.display(), pp.display());
    Ok(())
}

fn run() -> Result<()> {
    let argv: Vec<String> = std::env::args().collect();
    let usage = "usage: parkour expert <skill> [training flags] | parkour distill --expert walk=CK [--expert climb=CK …] [--minutes M] | parkour distill --eval STUDENT | parkour finetune --init STUDENT [training flags] | parkour hierarchical --expert walk=CK […] [--eval SELECTOR] | parkour eval-expert CK [--sampled] | parkour matrix NAME=eval_all.json …  (skills: walk, climb, climb_down, jump, tables, rock_pile, low_wall, beams, stepping_stones)";
    let bad = |msg: String| Error::Config { field: "parkour".into(), msg: format!("{msg}; {usage}") };
    match argv.get(1).map(String::as_str) {
        Some("eval-expert") => eval_ppo(argv.clone()),
        Some("hierarchical") => {
            hierarchical(std::iter::once("parkour hierarchical".to_string()).chain(argv[2..].iter().cloned()).collect())
        }
        Some("matrix") => matrix(&argv[2..]),
        Some("finetune") => finetune(std::iter::once("parkour finetune".to_string()).chain(argv[2..].iter().cloned()).collect()),
        Some("distill") => distill(std::iter::once("parkour distill".to_string()).chain(argv[2..].iter().cloned()).collect()),
        Some("expert") => {
            let name = argv.get(2).ok_or_else(|| bad("no skill given".into()))?;
            let s =
                Skill::from_name(name).filter(|s| !Skill::HELD_OUT.contains(s)).ok_or_else(|| bad(format!("unknown skill `{name}`")))?;
            SKILL.set(s).expect("set once");
            let rest: Vec<String> = std::iter::once(format!("parkour expert {name}")).chain(argv[3..].iter().cloned()).collect();
            expert(rest)
        }
        Some(other) => Err(bad(format!("unknown stage `{other}`"))),
        None => Err(bad("no stage given".into())),
    }
}

fn main() -> std::process::ExitCode {
    common::report(run())
}
