//! The comparison of figure 4 of the paper video-to-locomotion-amp.md on flat walking: train
//! each variant, evaluate it, and draw one panel per metric with one bar per variant (its
//! range over seeds).
//!
//! ```text
//! cargo run --release --example compare -- --minutes 20 --seeds 1
//! cargo run --release --example compare -- --variants mocap,complex --minutes 30 --seeds 3
//! cargo run --release --example compare -- --variants video --video clips/   # AMP on your clips
//! ```
//! Variants (all on the walk task, the Isaac Lab PPO recipe, 256 envs):
//! - `simple`: the two velocity-tracking terms only (PPO);
//! - `complex`: tracking + thirteen regularizers (PPO; `RewardPreset::Complex`);
//! - `manual`: AMP on hand-designed gaits (`motion::manual_library`) + the simple task reward;
//! - `mocap`: AMP on the shipped dog motion capture, retargeted to the Go2;
//! - `video`: AMP on clips made from video: by default the manual gaits filmed by the synthetic
//!   casual video and recovered by the video pipeline (`--motions video`), or `--video DIR`.
//!
//! Metrics, on the 45-command sweep of the walk example: linear and yaw-rate tracking errors,
//! fall rate, mechanical cost of transport; and imitation: the mean RMS joint distance to the
//! nearest MoCap frame over 5 s rollouts of every sweep command (all variants are measured
//! against the same data), and, for AMP variants, the mean score of their own discriminator
//! (+1 = expert-like).
//!
//! Writes `<out>/compare/<stamp>/`: one run folder per variant and seed, `comparison.json`
//! (rewritten after every run, so a stopped comparison keeps what finished) and
//! `comparison.png`.

mod common;

use clap::Parser;
use common::legged::{load_motions, recipe, task_config, with_motion_prior};
use common::{Args, Defaults};
use legged_rl::algos::{AmpConfig, InferScratch, Runner};
use legged_rl::envs::Env;
use legged_rl::envs::tasks::walk::{self, RewardPreset, Walk, WalkConfig, WalkEnv, sweep_commands};
use legged_rl::motion::MotionLibrary;
use legged_rl::viz::plot::{BarChart, draw_bar_grid};
use legged_rl::{Error, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};

#[derive(Parser)]
struct CompareArgs {
    /// The scenario. Only `walk` so far: the climbing and stand-up comparisons need their
    /// video clips (next issue) and per-task evaluations in this example.
    #[arg(long, default_value = "walk")]
    scenario: String,
    /// Comma-separated variants: simple, complex, manual, mocap, video.
    #[arg(long, default_value = "simple,complex,manual,mocap")]
    variants: String,
    /// Training budget of each run, minutes.
    #[arg(long, default_value_t = 20.0)]
    minutes: f64,
    /// Env-step budget of each run (the minute budget usually ends it first).
    #[arg(long, default_value_t = 40_000_000)]
    steps: u64,
    /// Seeds per variant (first, first + 1, …).
    #[arg(long, default_value_t = 1)]
    seeds: u64,
    /// The first seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Clips for the `video` variant: an AMP motion file or a folder of them (default: the
    /// manual gaits through the synthetic video pipeline).
    #[arg(long)]
    video: Option<String>,
    /// Parallel envs per run.
    #[arg(long, default_value_t = 256)]
    envs: usize,
    /// Threads per run.
    #[arg(long, default_value_t = 2)]
    threads: usize,
    /// Root of the output.
    #[arg(long, default_value = "runs")]
    out: PathBuf,
}

/// One trained and evaluated run.
#[derive(Clone, Debug, Serialize)]
struct Row {
    variant: String,
    seed: u64,
    lin_vel_error: f64,
    yaw_rate_error: f64,
    fall_rate: f64,
    cot: f64,
    /// Mean RMS joint distance to the nearest MoCap frame, rad.
    pose_distance: f64,
    /// Mean discriminator score of the variant's own discriminator (AMP only).
    disc_score: Option<f64>,
    steps: u64,
    wall_seconds: f64,
    run_dir: Option<PathBuf>,
}

#[derive(Serialize)]
struct Comparison<'a> {
    scenario: &'a str,
    minutes_per_run: f64,
    envs: usize,
    threads: usize,
    rows: &'a [Row],
    /// Issue goals on flat walking, evaluated on the rows present.
    goals: Goals,
}

#[derive(Serialize)]
struct Goals {
    /// MoCap AMP meets the sweep thresholds (lin ≤ 0.15 m/s, yaw ≤ 0.3 rad/s, falls ≤ 5 %)
    /// on every seed.
    mocap_meets_sweep_thresholds: Option<bool>,
    /// Mean CoT of MoCap AMP below that of Complex Reward.
    mocap_cot_below_complex: Option<bool>,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

fn goals(rows: &[Row]) -> Goals {
    let of = |name: &str| rows.iter().filter(|r| r.variant == name).collect::<Vec<_>>();
    let (mocap, complex) = (of("mocap"), of("complex"));
    let meets =
        (!mocap.is_empty()).then(|| mocap.iter().all(|r| r.lin_vel_error <= 0.15 && r.yaw_rate_error <= 0.3 && r.fall_rate <= 0.05));
    let cot = |rs: &[&Row]| mean(&rs.iter().map(|r| r.cot).collect::<Vec<_>>());
    let below = (!mocap.is_empty() && !complex.is_empty()).then(|| cot(&mocap) < cot(&complex));
    Goals { mocap_meets_sweep_thresholds: meets, mocap_cot_below_complex: below }
}

/// The imitation figures of a trained runner: 5 s on every sweep command, deterministic
/// policy; returns (mean pose distance to `reference`, mean own-discriminator score).
fn imitation(runner: &mut Runner<WalkEnv>, cfg: &WalkConfig, reference: &MotionLibrary, seed: u64) -> Result<(f64, Option<f64>)> {
    let mut cfg = cfg.clone();
    cfg.randomization.enabled = false;
    cfg.observation_noise = false;
    let cmds = sweep_commands();
    let mut envs: Vec<WalkEnv> = Vec::new();
    let mut obs = Vec::new();
    for (i, c) in cmds.iter().enumerate() {
        let mut e = WalkEnv::new(cfg.clone())?;
        e.set_fixed_command(Some(*c));
        obs.push(e.reset(Some(legged_rl::envs::derive_seed(seed, i as u64))));
        envs.push(e);
    }
    let (od, ad, na) = (envs[0].observation_space().dim(), envs[0].action_space().dim(), envs[0].amp_obs_dim());
    let nj = ad;
    let mut scratch = InferScratch::default();
    let mut alive = vec![true; envs.len()];
    let (mut pose_sum, mut pose_n, mut d_sum, mut d_n) = (0.0, 0usize, 0.0, 0usize);
    let mut s = vec![0.0; na];
    let mut s2 = vec![0.0; na];
    let mut act = vec![0.0; ad];
    let mut d = [0.0f32];
    for _ in 0..250 {
        for (i, e) in envs.iter_mut().enumerate() {
            if !alive[i] {
                continue;
            }
            e.amp_obs_into(&mut s);
            runner.ppo.policy.act_deterministic(&obs[i][..od], 1, &mut [], &mut scratch, &mut act)?;
            let r = e.step(&act);
            obs[i] = r.obs;
            e.amp_obs_into(&mut s2);
            pose_sum += reference.nearest_pose_distance(&s2[..nj]) as f64;
            pose_n += 1;
            if let Some(a) = runner.amp.as_mut() {
                a.scores(&s, &s2, &mut d)?;
                d_sum += d[0] as f64;
                d_n += 1;
            }
            alive[i] = !(r.terminated || r.truncated);
        }
    }
    Ok((pose_sum / pose_n.max(1) as f64, (d_n > 0).then(|| d_sum / d_n as f64)))
}

fn run_one(a: &CompareArgs, variant: &str, seed: u64, dir: &Path, reference: &MotionLibrary) -> Result<Row> {
    let (preset, motions) = match variant {
        "simple" => (RewardPreset::Simple, None),
        "complex" => (RewardPreset::Complex, None),
        "manual" => (RewardPreset::Simple, Some("manual".to_string())),
        "mocap" => (RewardPreset::Simple, Some("mocap".to_string())),
        "video" => (RewardPreset::Simple, Some(a.video.clone().unwrap_or_else(|| "video".to_string()))),
        v => {
            return Err(Error::Config {
                field: "--variants".into(),
                msg: format!("unknown variant `{v}` (simple, complex, manual, mocap, video)"),
            });
        }
    };
    let args = Args {
        seed,
        steps: Some(a.steps),
        minutes: Some(a.minutes),
        envs: Some(a.envs),
        threads: Some(a.threads),
        out: dir.to_path_buf(),
        config: None,
        eval: None,
        resume: None,
        init: None,
        motions: motions.clone(),
        robot: None,
        mpi: false,
        sweep_seeds: Vec::new(),
        sweep_configs: Vec::new(),
        actor_obs: None,
        importance: None,
    };
    let mut cfg =
        args.train_config(recipe::<Walk>(), Defaults { steps: a.steps, minutes: Some(a.minutes), envs: a.envs, threads: a.threads })?;
    cfg.runner.task = format!("{variant}_seed{seed}");
    let mut tcfg = task_config::<Walk>(&cfg)?;
    preset.apply(&mut tcfg);
    cfg.env = toml::Table::try_from(&tcfg).map_err(|e| Error::Config { field: "env".into(), msg: e.to_string() })?;
    if motions.is_some() {
        cfg.amp = Some(AmpConfig::default());
    }
    println!("== {variant}, seed {seed}: {} min", a.minutes);
    let runner = Runner::new(cfg, |i| WalkEnv::with_index(tcfg.clone(), i).expect("walk config checked"))?;
    let mut runner = with_motion_prior(runner, &tcfg, motions.as_deref())?;
    let s = runner.learn()?;
    common::print_summary(&s);
    let policy = &runner.ppo.policy;
    let od = runner.env.obs_dim();
    let mut scratch = InferScratch::default();
    let sweep = walk::evaluate_sweep(&tcfg, seed + 1_000, |o: &[f32], act: &mut [f32]| {
        policy.act_deterministic(o, o.len() / od, &mut [], &mut scratch, act)
    })?;
    let (pose_distance, disc_score) = imitation(&mut runner, &tcfg, reference, seed + 3_000)?;
    let row = Row {
        variant: variant.into(),
        seed,
        lin_vel_error: sweep.lin_vel_error,
        yaw_rate_error: sweep.yaw_rate_error,
        fall_rate: sweep.fall_rate,
        cot: sweep.cot,
        pose_distance,
        disc_score,
        steps: s.steps,
        wall_seconds: s.wall_seconds,
        run_dir: s.run_dir.clone(),
    };
    println!(
        "{variant} seed {seed}: lin {:.3} m/s, yaw {:.3} rad/s, falls {:.3}, CoT {:.3}, pose distance {:.3} rad, D {}",
        row.lin_vel_error,
        row.yaw_rate_error,
        row.fall_rate,
        row.cot,
        row.pose_distance,
        row.disc_score.map_or("n/a".into(), |d| format!("{d:.3}"))
    );
    Ok(row)
}

fn figure(rows: &[Row], variants: &[&str], path: &Path) -> Result<()> {
    let panel = |title: &str, f: &dyn Fn(&Row) -> f64| BarChart {
        title: title.into(),
        bars: variants.iter().map(|v| (v.to_string(), rows.iter().filter(|r| r.variant == *v).map(f).collect())).collect(),
    };
    let charts = [
        panel("lin vel error (m/s)", &|r| r.lin_vel_error),
        panel("yaw rate error (rad/s)", &|r| r.yaw_rate_error),
        panel("fall rate", &|r| r.fall_rate),
        panel("cost of transport", &|r| r.cot),
        panel("pose distance to MoCap (rad)", &|r| r.pose_distance),
        panel("own discriminator score", &|r| r.disc_score.unwrap_or(f64::NAN)),
    ];
    draw_bar_grid(&charts, 3, 360, 240).save_png(path)
}

fn run(a: CompareArgs) -> Result<()> {
    if a.scenario != "walk" {
        return Err(Error::Config {
            field: "--scenario".into(),
            msg: format!(
                "`{}`: only `walk` is compared so far (stairs, box and stand-up train with `--motions` in their own examples)",
                a.scenario
            ),
        });
    }
    let variants: Vec<&str> = a.variants.split(',').map(str::trim).filter(|v| !v.is_empty()).collect();
    let stamp = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let dir = a.out.join("compare").join(format!("walk_{stamp}"));
    std::fs::create_dir_all(&dir).map_err(|e| Error::Io { path: dir.clone(), source: e })?;
    let reference = load_motions::<Walk>("mocap", &WalkConfig::default())?;
    let mut rows = Vec::new();
    for seed in a.seed..a.seed + a.seeds {
        for v in &variants {
            rows.push(run_one(&a, v, seed, &dir, &reference)?);
            let c = Comparison {
                scenario: &a.scenario,
                minutes_per_run: a.minutes,
                envs: a.envs,
                threads: a.threads,
                rows: &rows,
                goals: goals(&rows),
            };
            let p = dir.join("comparison.json");
            let s = serde_json::to_string_pretty(&c).map_err(|e| Error::Invalid { op: "comparison.json", msg: e.to_string() })?;
            std::fs::write(&p, s).map_err(|e| Error::Io { path: p.clone(), source: e })?;
            figure(&rows, &variants, &dir.join("comparison.png"))?;
        }
    }
    println!("\n| variant | seed | lin m/s | yaw rad/s | falls | CoT | pose dist rad | D |");
    println!("|---|---|---|---|---|---|---|---|");
    for r in &rows {
        println!(
            "| {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {} |",
            r.variant,
            r.seed,
            r.lin_vel_error,
            r.yaw_rate_error,
            r.fall_rate,
            r.cot,
            r.pose_distance,
            r.disc_score.map_or("–".into(), |d| format!("{d:.3}"))
        );
    }
    let g = goals(&rows);
    println!(
        "goals: mocap meets sweep thresholds {:?}, mocap CoT below complex {:?}",
        g.mocap_meets_sweep_thresholds, g.mocap_cot_below_complex
    );
    println!("wrote {} and comparison.png", dir.join("comparison.json").display());
    Ok(())
}

fn main() -> std::process::ExitCode {
    common::report(run(CompareArgs::parse()))
}
