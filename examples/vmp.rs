//! VMP on the Go2 and the shipped MoCap clips (algorithms.md §5): stage 1 trains the motion
//! VAE on windows of the clips (one clip held out), stage 2 trains a PPO policy that tracks
//! the clips conditioned on the frozen encoder's latent of the reference window, rewarded by
//! DeepMimic-style tracking terms (`envs::tasks::motion_tracking`); then the policy is
//! evaluated on every clip (the held-out one included) and filmed on the held-out clip.
//!
//! ```text
//! cargo run --release --example vmp                                   # both stages
//! cargo run --release --example vmp -- --vae runs/vmp/vae_<stamp>/vae.safetensors   # stage 2 only
//! cargo run --release --example vmp -- --frame                        # ablation: the next frame, no VAE
//! cargo run --release --example vmp -- --vae <vae> --eval runs/motion_tracking/<stamp>/checkpoints/model_<it>.safetensors
//! ```
//! Stage 1 writes `runs/vmp/vae_<stamp>/`: `vae.safetensors`, `vae_history.csv` (losses per
//! epoch), `vae_curves.png` and `vae.json` (held-out reconstruction against the mean-window
//! baseline). Stage 2 writes `runs/motion_tracking/<stamp>/` as every task example does;
//! `eval.json` holds the tracking errors per clip (`held_out` names the held-out clips).

mod common;

use clap::Parser;
use common::Defaults;
use common::legged::TaskExample;
use legged_rl::algos::vmp::{
    EpochStats, FeatureNorm, TrainedVae, VaeConfig, WindowSet, mean_window_error, reconstruction_error, tracking_references, train_vae,
};
use legged_rl::envs::legged::Task;
use legged_rl::envs::tasks::motion_tracking::{self, MotionTracking, MotionTrackingEnv, TrackingEval, TrackingReference};
use legged_rl::motion::load_mocap_go2;
use legged_rl::sim::Robot;
use legged_rl::viz::plot::{Chart, Series, draw_chart};
use legged_rl::viz::{Image, RolloutVideo};
use legged_rl::{Error, Result};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::sync::{Arc, OnceLock};

#[derive(Parser, Clone)]
struct VmpArgs {
    #[command(flatten)]
    common: common::Args,
    /// A VAE trained by stage 1 (skips it).
    #[arg(long)]
    vae: Option<PathBuf>,
    /// Condition the policy on the next reference frame instead of a VAE latent (no stage 1).
    #[arg(long)]
    frame: bool,
    /// Clips held out of both stages (evaluated only).
    #[arg(long, default_value = "trot2")]
    held_out: Vec<String>,
    /// VAE training epochs.
    #[arg(long, default_value_t = 200)]
    vae_epochs: usize,
    /// VAE half window W (2W + 1 frames).
    #[arg(long, default_value_t = 7)]
    window: usize,
    /// VAE KL weight β.
    #[arg(long, default_value_t = 0.002)]
    beta: f64,
}

/// What the task example's hooks need and cannot take as arguments.
struct Data {
    /// The training clips (and their mirrors), with latents.
    train: Arc<TrackingReference>,
    /// Every clip, mirrors left out, with latents: what is evaluated.
    eval: Arc<TrackingReference>,
    /// Indices of the held-out clips in `eval`.
    held_out: Vec<usize>,
    latent_dim: usize,
}

static DATA: OnceLock<Data> = OnceLock::new();

fn data() -> &'static Data {
    DATA.get().expect("set before the task example runs")
}

/// `eval.json`: the tracking figures and which clips were held out.
#[derive(Serialize)]
struct VmpEval {
    #[serde(flatten)]
    eval: TrackingEval,
    held_out: Vec<String>,
    /// Mean errors over the held-out clips.
    held_out_mean_joint_error: f64,
    conditioning: String,
}

fn print(r: &VmpEval) {
    for c in &r.eval.clips {
        let e = &c.errors;
        println!(
            "  {:<14} joint {:.3} rad, joint vel {:.2} rad/s, height {:.3} m, tilt {:.3} rad, lin vel {:.3} m/s, ang vel {:.3} rad/s, feet {:.3} m{}",
            c.clip,
            e.joint_pos,
            e.joint_vel,
            e.root_height,
            e.root_orientation,
            e.lin_vel,
            e.ang_vel,
            e.foot_pos,
            if c.fell { ", fell" } else { "" }
        );
    }
    println!(
        "vmp eval ({}): mean joint error {:.3} rad over {} clips, held out ({}) {:.3} rad, fall_rate {:.2}",
        r.conditioning,
        r.eval.mean.joint_pos,
        r.eval.clips.len(),
        r.held_out.join(", "),
        r.held_out_mean_joint_error,
        r.eval.fall_rate
    );
}

fn main() -> std::process::ExitCode {
    common::report(run(VmpArgs::parse()))
}

fn run(args: VmpArgs) -> Result<()> {
    let tcfg = MotionTracking::default_config();
    let robot = Robot::load(&tcfg.sim.robot)?;
    let lib = load_mocap_go2(&robot)?;
    let dt = (tcfg.sim.dt * tcfg.sim.decimation as f32) as f64;
    if args.common.eval.is_some() && args.vae.is_none() && !args.frame {
        // a fresh stage 1 would give other latents than the policy was trained on
        return Err(Error::Config {
            field: "--eval".into(),
            msg: "needs the --vae the policy was trained with (or --frame for a frame-conditioned policy)".into(),
        });
    }
    let (train_ref, eval_ref, held_out) = tracking_references(&lib, &args.held_out, true, dt)?;
    let vae = match (&args.vae, args.frame) {
        (_, true) => None,
        (Some(p), false) => Some(TrainedVae::load(p)?),
        (None, false) => {
            // stage 1 on the training clips of stage 2, reported on the held-out ones
            let all = eval_ref.clip_frames();
            Some(stage1(&args, train_ref.clip_frames(), held_out.iter().map(|&i| all[i].clone()).collect(), dt)?)
        }
    };
    let (train_ref, eval_ref) = match &vae {
        Some(v) => (v.attach_latents(train_ref)?, v.attach_latents(eval_ref)?),
        None => (train_ref, eval_ref),
    };
    let latent_dim = train_ref.latent_dim;
    println!(
        "stage 2: tracking {} clips ({:.1} s of motion, mirrors included), conditioned on {}",
        train_ref.clips.len(),
        train_ref.clips.iter().map(|c| c.frames.len() as f64 * dt).sum::<f64>(),
        if latent_dim > 0 { format!("the {latent_dim}-value VAE latent") } else { "the next frame".into() }
    );
    let _ = DATA.set(Data { train: Arc::new(train_ref), eval: Arc::new(eval_ref), held_out, latent_dim });
    let example = TaskExample::<MotionTracking, VmpEval> {
        defaults: Defaults { steps: 60_000_000, minutes: Some(30.0), envs: 256, threads: 2 },
        evaluate: |cfg, seed, policy| {
            let d = data();
            let clips: Vec<usize> = (0..d.eval.clips.len()).collect();
            let eval = motion_tracking::evaluate(cfg, &d.eval, &clips, 5.0, seed, policy)?;
            let ho: Vec<f64> =
                eval.clips.iter().enumerate().filter(|(i, _)| d.held_out.contains(i)).map(|(_, c)| c.errors.joint_pos).collect();
            Ok(VmpEval {
                held_out: d.held_out.iter().map(|&i| d.eval.clips[i].name.clone()).collect(),
                held_out_mean_joint_error: ho.iter().sum::<f64>() / ho.len().max(1) as f64,
                conditioning: if d.latent_dim > 0 { "latent".into() } else { "frame".into() },
                eval,
            })
        },
        print,
        video: RolloutVideo { seconds: 6.0, command: None, ..RolloutVideo::default() },
        pictures: |_, _| Ok(()),
        tune: |c| {
            // exploration noise alone moves the joints off the reference (and into the early
            // termination): start at half the recipe's std
            c.ppo.init_noise_std = 0.5;
            if let Some(toml::Value::Table(t)) = c.env.get_mut("task") {
                t.insert("latent_dim".into(), toml::Value::Integer(data().latent_dim as i64));
            }
        },
        attach: |e| e.set_tracking_reference(data().train.clone()),
        prepare: |e: &mut MotionTrackingEnv| {
            let d = data();
            if e.set_tracking_reference(d.eval.clone()).is_ok() {
                e.pin_clip(d.held_out.first().map(|&c| (c, 0)));
            }
        },
    };
    example.run(args.common)
}

/// Clips on the policy's time grid: `(name, looping, frames)`.
type Clips = Vec<(String, bool, Vec<legged_rl::motion::Frame>)>;

/// Trains the VAE on the windows of `train`, reports it on those of `val`, writes the run
/// folder and returns the model.
fn stage1(args: &VmpArgs, train: Clips, val: Clips, dt: f64) -> Result<TrainedVae> {
    let cfg = VaeConfig { window: args.window, beta: args.beta, epochs: args.vae_epochs, ..VaeConfig::default() };
    let norm = FeatureNorm::of_frames(train.iter().flat_map(|c| &c.2))?;
    let n_clips = train.len();
    let tset = WindowSet::from_frames(train, cfg.window, &norm)?;
    let vset = WindowSet::from_frames(val, cfg.window, &norm)?;
    let baseline = mean_window_error(&tset, &vset);
    println!(
        "stage 1: VAE on {} windows of {} frames ({} clips), {} held-out windows; mean-window baseline {baseline:.4}",
        tset.len(),
        cfg.length(),
        n_clips,
        vset.len()
    );
    let start = std::time::Instant::now();
    let (vae, hist) = train_vae(&cfg, &norm, &tset, &vset, dt, args.common.seed, |s: &EpochStats| {
        if s.epoch % 10 == 9 || s.epoch == 0 {
            println!(
                "  epoch {:>3}: train recon {:.4} KL {:.2} | held-out recon {:.4} KL {:.2} | lr {:.1e}",
                s.epoch + 1,
                s.train_recon,
                s.train_kl,
                s.val_recon,
                s.val_kl,
                s.lr
            );
        }
    })?;
    let secs = start.elapsed().as_secs_f64();
    let (val_recon, val_kl) = reconstruction_error(&vae.vae, &vset)?;
    let (train_recon, _) = reconstruction_error(&vae.vae, &tset)?;
    let dir = args.common.out.join("vmp").join(format!("vae_{}", legged_rl::algos::runner::timestamp()));
    std::fs::create_dir_all(&dir).map_err(|e| Error::Io { path: dir.clone(), source: e })?;
    vae.save(&dir.join("vae.safetensors"))?;
    let mut csv = String::from("epoch,lr,train_loss,train_recon,train_kl,val_recon,val_kl\n");
    for s in &hist {
        csv += &format!("{},{},{},{},{},{},{}\n", s.epoch, s.lr, s.train_loss, s.train_recon, s.train_kl, s.val_recon, s.val_kl);
    }
    write(&dir.join("vae_history.csv"), csv.as_bytes())?;
    curves(&hist, &dir.join("vae_curves.png"))?;
    let windows_per_s = (tset.len() * cfg.epochs) as f64 / secs;
    let j = serde_json::json!({
        "config": cfg, "train_windows": tset.len(), "held_out_windows": vset.len(), "held_out": args.held_out,
        "mean_window_error": baseline, "held_out_recon": val_recon, "held_out_kl": val_kl, "train_recon": train_recon,
        "baseline_over_recon": baseline / val_recon, "seconds": secs, "windows_per_s": windows_per_s,
    });
    write(&dir.join("vae.json"), serde_json::to_string_pretty(&j).unwrap_or_default().as_bytes())?;
    println!(
        "stage 1: held-out recon {val_recon:.4} ({:.2}× better than the mean window), train recon {train_recon:.4}, {secs:.0} s ({windows_per_s:.0} windows/s); wrote {}",
        baseline / val_recon,
        dir.display()
    );
    Ok(vae)
}

fn write(p: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(p, bytes).map_err(|e| Error::Io { path: p.into(), source: e })
}

/// Reconstruction (train and held out) and KL per epoch, side by side.
fn curves(hist: &[EpochStats], path: &Path) -> Result<()> {
    let pts = |f: fn(&EpochStats) -> f64| hist.iter().map(|s| (s.epoch as f64 + 1.0, f(s))).collect::<Vec<_>>();
    let mut im = Image::new(960, 360, [255, 255, 255]);
    let rec = Chart {
        title: "reconstruction MSE (normalized)".into(),
        x_label: "epoch".into(),
        series: vec![
            Series { name: "train".into(), points: pts(|s| s.train_recon) },
            Series { name: "held out".into(), points: pts(|s| s.val_recon) },
        ],
        auto_log_y: true,
    };
    let kl = Chart {
        title: "KL".into(),
        x_label: "epoch".into(),
        series: vec![
            Series { name: "train".into(), points: pts(|s| s.train_kl) },
            Series { name: "held out".into(), points: pts(|s| s.val_kl) },
        ],
        auto_log_y: false,
    };
    draw_chart(&mut im, 0, 0, 480, 360, &rec);
    draw_chart(&mut im, 480, 0, 480, 360, &kl);
    im.save_png(path)
}
