//! Which observation values a trained locomotion policy relies on: sensitivity-based feature
//! importance (minimal-humanoid-walking.md §3.6) from states the policy itself visits.
//!
//! ```text
//! cargo run --release --example feature_importance -- --checkpoint runs/walk/<stamp>/checkpoints/model_<it>.safetensors
//! cargo run --release --example feature_importance -- --checkpoint CK --envs 16 --steps 500 --points 64 --seed 0 --out DIR
//! ```
//! The policy is restored with the env config it was trained with (randomization as trained,
//! observation noise off), runs deterministically in `--envs` envs for `--steps` policy steps
//! while every observation is recorded with its gait phase (stance, flight, which feet swing,
//! or a touchdown/lift-off step), and `legged_rl::algos::importance::analyze` measures how much
//! the action moves per typical change of each value: at the mean observation, over `--points`
//! representative states (mean and min–max) and per gait phase.
//!
//! Writes into the checkpoint's run folder (or `--out`): `importance.json` (the report with
//! each value's mirror image, plus the checkpoint and recording settings), `importance.png` (ranked bars with min–max whiskers)
//! and `importance_phases.png` (phase × feature heatmap). Prints the phases, the top features
//! and the importance summed per observation term.
//!
//! The task is the checkpoint's (`runner.task`) unless `--task` names another; each task is
//! one arm of the `match` in `main_task`, calling `run::<T>`.

mod common;

use clap::Parser;
use common::legged::restore;
use legged_rl::algos::{ImportanceConfig, ImportanceReport, InferScratch, TrainConfig, analyze};
use legged_rl::envs::legged::{LeggedEnv, Task, record_states};
use legged_rl::envs::tasks::humanoid::HumanoidWalk;
use legged_rl::envs::tasks::walk::Walk;
use legged_rl::envs::{Env, ObsTerm, feature_names};
use legged_rl::nets::Checkpoint;
use legged_rl::viz::{draw_importance_bars, draw_phase_heatmap};
use legged_rl::{Error, Result};
use std::path::{Path, PathBuf};

#[derive(Parser)]
struct Args {
    /// A checkpoint written by a training example (`…/checkpoints/model_<it>.safetensors`).
    #[arg(long)]
    checkpoint: PathBuf,
    /// The task (default: the one the checkpoint was trained on).
    #[arg(long)]
    task: Option<String>,
    /// Envs recorded in parallel.
    #[arg(long, default_value_t = 16)]
    envs: usize,
    /// Policy steps recorded per env.
    #[arg(long, default_value_t = 500)]
    steps: usize,
    /// Representative states (and the most per gait phase).
    #[arg(long, default_value_t = 64)]
    points: usize,
    /// Seed of the recording and of the state draws.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder (default: the checkpoint's run folder).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Features printed.
    #[arg(long, default_value_t = 20)]
    top: usize,
    /// Features shown in the pictures.
    #[arg(long, default_value_t = 40)]
    plot_top: usize,
}

fn main() -> std::process::ExitCode {
    common::report(main_task(Args::parse()))
}

fn main_task(args: Args) -> Result<()> {
    let ck = Checkpoint::load(&args.checkpoint)?;
    let trained = TrainConfig::from_checkpoint(&ck)?.runner.task;
    let task = args.task.clone().unwrap_or_else(|| trained.clone());
    if task != trained {
        println!("note: the checkpoint was trained on `{trained}`, analysing it as `{task}`");
    }
    match task.as_str() {
        "walk" => run::<Walk>(&ck, &args),
        "humanoid_walk" => run::<HumanoidWalk>(&ck, &args),
        other => Err(Error::Config {
            field: "task".into(),
            msg: format!("feature_importance does not know task `{other}` (known: walk, humanoid_walk)"),
        }),
    }
}

fn write(path: &Path, text: String) -> Result<()> {
    std::fs::write(path, text).map_err(|e| Error::Io { path: path.into(), source: e })?;
    println!("wrote {}", path.display());
    Ok(())
}

/// Records, analyses, writes and prints for task `T`.
fn run<T: Task>(ck: &Checkpoint, args: &Args) -> Result<()> {
    let (runner, mut cfg) = restore::<T>(ck)?;
    cfg.observation_noise = false; // importance of what the robot sees, not of the noise
    let probe = LeggedEnv::<T>::new(cfg.clone())?;
    let terms = probe.observation_terms();
    let names = feature_names(&terms);
    let (obs_dim, act_dim) = (probe.observation_space().dim(), probe.action_space().dim());
    let policy = &runner.ppo.policy;
    if policy.is_recurrent() {
        // the action of a recurrent actor depends on its hidden state as well: a perturbation
        // of one observation row does not define its sensitivity
        return Err(Error::Unsupported("feature importance of a recurrent actor (LSTM/GRU): feed-forward actors only".into()));
    }
    let mut scratch = InferScratch::default();
    let mut act = |obs: &[f32], out: &mut [f32]| policy.act_deterministic(obs, obs.len() / obs_dim, &mut [], &mut scratch, out);

    let t0 = std::time::Instant::now();
    let samples = record_states::<T>(&cfg, args.envs, args.steps, args.seed, &mut act)?;
    println!(
        "{}: recorded {} states ({} envs x {} steps) in {:.1} s; {} observation values, {} actions",
        T::NAME,
        samples.rows(),
        args.envs,
        args.steps,
        t0.elapsed().as_secs_f64(),
        obs_dim,
        act_dim
    );
    let counts = samples.phase_counts();
    let mut by_count: Vec<(usize, &String)> = counts.iter().copied().zip(&samples.phase_names).collect();
    by_count.sort_by_key(|b| std::cmp::Reverse(b.0));
    let phases: Vec<String> =
        by_count.iter().map(|(n, p)| format!("{p} {n} ({:.1}%)", 100.0 * *n as f64 / samples.rows().max(1) as f64)).collect();
    println!("gait phases: {}", phases.join(", "));

    let icfg = ImportanceConfig { points: args.points, seed: args.seed, ..ImportanceConfig::default() };
    let t0 = std::time::Instant::now();
    let mut report = analyze(&mut act, &samples, &names, act_dim, &icfg)?;
    // the mirror images let `--actor-obs mirror-top:K` pick left–right pairs
    match probe.mirror() {
        Ok(m) => report.set_mirror(&m.obs)?,
        Err(e) => println!("no mirror images in importance.json ({e}): `mirror-top:K` will not apply"),
    }
    println!("analysed {} representative states and {} phases in {:.1} s", report.points, report.phases.len(), t0.elapsed().as_secs_f64());

    let dir = match &args.out {
        Some(d) => d.clone(),
        None => args.checkpoint.parent().and_then(Path::parent).map_or_else(|| PathBuf::from("."), Path::to_path_buf),
    };
    std::fs::create_dir_all(&dir).map_err(|e| Error::Io { path: dir.clone(), source: e })?;
    let mut json = serde_json::to_value(&report).map_err(|e| Error::Invalid { op: "importance.json", msg: e.to_string() })?;
    json["checkpoint"] = args.checkpoint.display().to_string().into();
    json["task"] = T::NAME.into();
    json["record"] = serde_json::json!({ "envs": args.envs, "steps": args.steps, "seed": args.seed, "observation_noise": false });
    json["terms"] = serde_json::to_value(term_sums(&report, &terms)).unwrap_or_default();
    let text = serde_json::to_string_pretty(&json).map_err(|e| Error::Invalid { op: "importance.json", msg: e.to_string() })?;
    write(&dir.join("importance.json"), text)?;
    let stem = args.checkpoint.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let table = report.table(&format!("feature importance: {} {stem}, {} states recorded", T::NAME, samples.rows()));
    for (name, im) in [
        ("importance.png", draw_importance_bars(&table, args.plot_top)),
        ("importance_phases.png", draw_phase_heatmap(&table, args.plot_top)),
    ] {
        let p = dir.join(name);
        im.save_png(&p)?;
        println!("wrote {}", p.display());
    }

    print_top(&report, args.top);
    println!("importance per observation term (sum over its values; share of the total):");
    let sums = term_sums(&report, &terms);
    let total: f64 = sums.iter().map(|t| t.sum).sum();
    for t in &sums {
        println!(
            "  {:<20} {:>3} values  sum {:.4}  mean {:.4}  {:>5.1}%",
            t.term,
            t.values,
            t.sum,
            t.sum / t.values.max(1) as f64,
            100.0 * t.sum / total.max(1e-300)
        );
    }
    Ok(())
}

fn print_top(report: &ImportanceReport, k: usize) {
    println!("top {} features (mean over {} states [min, max]; at the mean observation):", k.min(report.ranking.len()), report.points);
    for (rank, name) in report.ranking.iter().take(k).enumerate() {
        let Some(f) = report.feature(name) else { continue };
        println!("  {:>2}. {:<32} {:.4}  [{:.4}, {:.4}]  at mean {:.4}", rank + 1, f.name, f.mean, f.min, f.max, f.at_mean);
    }
}

/// The summed mean importance of one observation term.
#[derive(serde::Serialize)]
struct TermSum {
    term: String,
    values: usize,
    sum: f64,
}

/// Mean importance summed over each observation term's values, largest first.
fn term_sums(report: &ImportanceReport, terms: &[ObsTerm]) -> Vec<TermSum> {
    let mut out: Vec<TermSum> = terms
        .iter()
        .map(|t| TermSum {
            term: t.name.clone(),
            values: t.len,
            sum: report.features.iter().filter(|f| (t.start..t.start + t.len).contains(&f.index)).map(|f| f.mean).sum(),
        })
        .collect();
    out.sort_by(|a, b| b.sum.total_cmp(&a.sum));
    out
}
