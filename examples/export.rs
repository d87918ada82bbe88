//! Export a trained policy for a robot or a second simulator: `policy.onnx` (the actor with
//! its observation normalizer, deterministic action) and `policy.json` (the policy card:
//! observation layout, action scale, joints, default pose, PD gains, torque limits, timing).
//!
//! ```text
//! cargo run --release --example export -- runs/walk/<stamp>/checkpoints/model_<it>.safetensors
//! cargo run --release --example export -- CHECKPOINT --out deploy/go2_walk
//! tools/sim2sim/run.sh --card runs/walk/<stamp>/policy.json --compare runs/walk/<stamp>/eval.json
//! ```
//! `--weights-only` writes `policy.safetensors` instead: weights, normalizers, config and the
//! names of the actor's inputs, without the optimizer and env states (for `--init`, also of
//! another task's actor, `parkour distill --expert`, shipping a policy); of a distillation
//! checkpoint, the student alone (for `parkour distill --init`, `finetune --init`, `--eval`).
//! Without `--out` the files go into the checkpoint's run folder. The export is checked before
//! the example returns: the ONNX file is read back into [`legged_rl::deploy::Policy`] and
//! compared with the checkpoint's actor on 1000 random observations.

mod common;

use clap::Parser;
use common::legged::task_config;
use legged_rl::algos::distill::StudentScratch;
use legged_rl::algos::{ActorCritic, Student, TrainConfig, weights_only};
use legged_rl::deploy::{Policy, PolicyCard, export};
use legged_rl::envs::Env;
use legged_rl::envs::classic::{CartPole, Pendulum};
use legged_rl::envs::legged::{LeggedEnv, Task};
use legged_rl::envs::tasks::{box_climb::BoxClimb, stairs::Stairs, stand_up::StandUp, walk::Walk};
use legged_rl::nets::Checkpoint;
use legged_rl::{Error, Result};
use rand::{Rng, SeedableRng};
use std::path::{Path, PathBuf};

#[derive(Parser)]
struct Args {
    /// A checkpoint written by a training example (`…/checkpoints/model_<it>.safetensors`).
    checkpoint: PathBuf,
    /// Output folder (default: the run folder of the checkpoint).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Instead: write the policy's weights, normalizers and training config alone into
    /// `policy.safetensors` (what `--init`, `parkour distill --expert` and
    /// `deploy::Policy::load` read; no optimizer or env states), for any task.
    #[arg(long)]
    weights_only: bool,
}

/// `$body` with the type `$T` = the legged task that `runner.task` `$task` names (walk,
/// stairs, box, stand_up), else `$other`: the one list of the legged tasks the exporter knows.
macro_rules! legged_task {
    ($task:expr, $T:ident => $body:expr, _ => $other:expr) => {
        match $task {
            "walk" => {
                type $T = Walk;
                $body
            }
            "stairs" => {
                type $T = Stairs;
                $body
            }
            "box" => {
                type $T = BoxClimb;
                $body
            }
            "stand_up" => {
                type $T = StandUp;
                $body
            }
            _ => $other,
        }
    };
}

fn legged_card<T: Task>(cfg: &TrainConfig, ac: &ActorCritic) -> Result<PolicyCard> {
    PolicyCard::for_legged(&LeggedEnv::<T>::new(task_config::<T>(cfg)?)?, ac)
}

/// One name per actor input of task `T` as `cfg` builds it.
fn actor_obs<T: Task>(cfg: &TrainConfig) -> Result<Vec<String>> {
    Ok(legged_rl::envs::feature_names(&LeggedEnv::<T>::new(task_config::<T>(cfg)?)?.observation_terms()))
}

/// A distillation checkpoint's student (or hierarchical selector) alone into `dir/policy.safetensors`
/// (`Student::save`), read back and compared with the checkpoint's on 100 random observations.
fn student_weights(ck: &Checkpoint, dir: &Path) -> Result<PathBuf> {
    let student = Student::from_checkpoint(ck)?;
    let path = dir.join("policy.safetensors");
    student.save(&path)?;
    let back = Student::load(&path)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let obs: Vec<f32> = (0..100 * student.obs_dim).map(|_| rng.random_range(-3.0..3.0)).collect();
    let mut state = vec![0.0f32; 100 * student.state_size()];
    let mut scratch = StudentScratch::default();
    let a = student.infer(&obs, 100, &mut state.clone(), &mut scratch)?.to_vec();
    let b = back.infer(&obs, 100, &mut state, &mut scratch)?;
    if a.iter().zip(b).any(|(x, y)| x.to_bits() != y.to_bits()) {
        return Err(Error::Format {
            path,
            location: "policy.*".into(),
            msg: "the written weights do not reproduce the checkpoint's student".into(),
        });
    }
    Ok(path)
}

fn run(args: Args) -> Result<()> {
    let ck = Checkpoint::load(&args.checkpoint)?;
    let dir = match &args.out {
        Some(d) => d.clone(),
        None => args.checkpoint.parent().and_then(Path::parent).map_or_else(|| PathBuf::from("."), Path::to_path_buf),
    };
    let kb = |p: &Path| std::fs::metadata(p).map(|m| m.len() / 1024).unwrap_or(0);
    if ck.metadata.get("student").is_some() {
        if !args.weights_only {
            return Err(Error::Config {
                field: "--weights-only".into(),
                msg: format!(
                    "{} is a distillation checkpoint: its student exports as weights only (ONNX takes PPO actors; fine-tune the student into one)",
                    args.checkpoint.display()
                ),
            });
        }
        std::fs::create_dir_all(&dir).map_err(|e| Error::Io { path: dir.clone(), source: e })?;
        let path = student_weights(&ck, &dir)?;
        println!(
            "student: wrote {} ({} kB; the checkpoint {} kB); it reproduces the checkpoint's student",
            path.display(),
            kb(&path),
            kb(&args.checkpoint)
        );
        return Ok(());
    }
    let cfg = TrainConfig::from_checkpoint(&ck)?;
    let ac = ActorCritic::from_checkpoint(&ck)?;
    let task = cfg.runner.task.as_str();
    if args.weights_only {
        std::fs::create_dir_all(&dir).map_err(|e| Error::Io { path: dir.clone(), source: e })?;
        let path = dir.join("policy.safetensors");
        let mut w = weights_only(&ck)?;
        if w.metadata.get("actor_obs").is_none() {
            // a checkpoint from before the runner wrote its actor's input names
            let names = legged_task!(task, T => Some(actor_obs::<T>(&cfg)?), _ => None);
            if let Some(n) = names.filter(|n| n.len() == ac.obs_dim) {
                w.metadata["actor_obs"] = serde_json::json!(n);
            }
        }
        w.save(&path)?;
        // read it back: the same actor, bit for bit
        let back = ActorCritic::from_checkpoint(&Checkpoint::load(&path)?)?;
        if worst_diff(&mut Policy::from_actor_critic(&ac)?, &mut Policy::from_actor_critic(&back)?, 100)? != 0.0 {
            return Err(Error::Format {
                path: path.clone(),
                location: "policy.*".into(),
                msg: "the written weights do not reproduce the checkpoint's actor".into(),
            });
        }
        println!(
            "{task}: wrote {} ({} kB; the checkpoint {} kB); its actor reproduces the checkpoint's",
            path.display(),
            kb(&path),
            kb(&args.checkpoint)
        );
        return Ok(());
    }
    let card = legged_task!(task, T => legged_card::<T>(&cfg, &ac)?, _ => match task {
        "cartpole" => PolicyCard::for_env(task, &CartPole::new(), &ac)?,
        "pendulum" => PolicyCard::for_env(task, &Pendulum::new(), &ac)?,
        other => return Err(Error::Config { field: "runner.task".into(), msg: format!("the exporter does not know task `{other}`") }),
    });
    let (onnx, json) = export(&ac, &card, &dir)?;
    // read the file back and compare with the checkpoint's actor
    let mut native = Policy::from_actor_critic(&ac)?;
    let worst = worst_diff(&mut native, &mut Policy::load(&onnx)?, 1000)?;
    println!("{task}: wrote {} and {}", onnx.display(), json.display());
    println!(
        "actor: {} observations → {} actions, recurrent state {}; read back from ONNX: max |diff| {worst:.2e} over 1000 random observations",
        native.obs_dim(),
        native.action_dim(),
        native.state_dim()
    );
    if card.robot.is_some() {
        println!("MuJoCo sim-to-sim: tools/sim2sim/run.sh --card {}", json.display());
    }
    Ok(())
}

/// Largest |a − b| of two policies' actions over `n` random observations in ±3 (seed 0);
/// infinite where one output is NaN and the other is not the same NaN.
fn worst_diff(a: &mut Policy, b: &mut Policy, n: usize) -> Result<f32> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let (mut x, mut y) = (vec![0.0; a.action_dim()], vec![0.0; a.action_dim()]);
    let mut worst = 0.0f32;
    for _ in 0..n {
        let obs: Vec<f32> = (0..a.obs_dim()).map(|_| rng.random_range(-3.0..3.0)).collect();
        a.act(&obs, &mut x)?;
        b.act(&obs, &mut y)?;
        for (p, q) in x.iter().zip(&y) {
            let d = if p.to_bits() == q.to_bits() { 0.0 } else { (p - q).abs() };
            worst = worst.max(if d.is_nan() { f32::INFINITY } else { d });
        }
    }
    Ok(worst)
}

fn main() -> std::process::ExitCode {
    common::report(run(Args::parse()))
}
