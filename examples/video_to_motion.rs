//! Video → robot motion: keypoint tracks, depth maps, intrinsics and a camera trajectory in;
//! a Go2 clip in the AMP motion JSON out, with a GIF of the robot playing it beside the
//! lifted keypoints.
//!
//! ```text
//! cargo run --release --example video_to_motion                       # synthetic video, end to end
//! cargo run --release --example video_to_motion -- --input DIR        # your files (layout below)
//! cargo run --release --example video_to_motion -- --table            # recovery error per noise level
//! ```
//! Input folder (`legged_rl::motion::video`): `tracks.csv` (DeepLabCut) or `tracks.npz` +
//! `tracks.npz.json`, `depth/*.png` (16-bit mm) or `depth/*.npy` (m), `intrinsics.json`,
//! `trajectory.txt` (TUM). Point names default to `front`, `back`, `FR_foot`, `FL_foot`,
//! `RR_foot`, `RL_foot`; `--names` maps yours. Without `--input` a synthetic casual video of
//! a known clip is written to `OUT/input/` first (the files the pipeline then reads) and the
//! recovered clip is compared with the truth.

use std::path::PathBuf;

use clap::Parser;
use legged_rl::motion::gaits::{GaitParams, foot_radius, generate};
use legged_rl::motion::retarget::BodyKeypoints;
use legged_rl::motion::retarget::retarget_keypoints;
use legged_rl::motion::synthetic::SyntheticVideo;
use legged_rl::motion::video::{
    RecoveryError, VideoInputs, VideoPipeline, VideoReport, recovery_error, video_to_clip, video_to_keypoints, write_dir,
};
use legged_rl::motion::{MotionClip, load_mocap_go2};
use legged_rl::sim::{QuadrupedSim, Robot, RobotConfig, SimConfig};
use legged_rl::viz::gif::delay_for_fps;
use legged_rl::viz::{GifWriter, Image, Overlay, RenderConfig, Renderer};
use legged_rl::{Error, Result};

#[derive(Parser)]
struct Args {
    /// A folder of video inputs; without it a synthetic video is generated and used.
    #[arg(long)]
    input: Option<PathBuf>,
    /// Output folder.
    #[arg(long, default_value = "runs/video_to_motion")]
    out: PathBuf,
    /// Your point names for front, back, FR, FL, RR, RL (comma-separated).
    #[arg(long)]
    names: Option<String>,
    /// A TOML file with fields of `VideoPipeline` (p_cutoff, clean, depth, retarget, …).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Synthetic source clip: `trot` (a generated turning trot) or the name of a shipped
    /// mocap clip (e.g. `pace0`).
    #[arg(long, default_value = "trot")]
    clip: String,
    /// Synthetic tracker pixel noise (px), dropout fraction and relative depth noise.
    #[arg(long, default_value_t = 1.0)]
    pixel_noise: f32,
    #[arg(long, default_value_t = 0.1)]
    dropout: f32,
    #[arg(long, default_value_t = 0.02)]
    depth_noise: f32,
    /// Seed of the synthetic video.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print the recovery table over noise levels (synthetic only) instead of one run.
    #[arg(long)]
    table: bool,
}

fn source_clip(name: &str, robot: &Robot) -> Result<MotionClip> {
    if name == "trot" {
        let stand = foot_radius(robot) - robot.feet_positions(&robot.default_pose()).iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
        return generate(robot, &GaitParams { yaw_rate: 0.4, duration: 4.0, base_height: stand, ..GaitParams::default() });
    }
    let lib = load_mocap_go2(robot)?;
    let names: Vec<String> = lib.clips().iter().map(|c| c.name.clone()).collect();
    lib.clips().iter().find(|c| c.name == name).cloned().ok_or_else(|| bad("--clip", format!("`{name}` is not `trot` or one of {names:?}")))
}

fn pipeline(args: &Args, robot: &Robot, synthetic: bool) -> Result<VideoPipeline> {
    let mut cfg = match &args.config {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| Error::Io { path: p.clone(), source: e })?;
            toml::from_str(&text).map_err(|e| Error::Format { path: p.clone(), location: "toml".into(), msg: e.to_string() })?
        }
        None => VideoPipeline::default(),
    };
    if let Some(n) = &args.names {
        let v: Vec<String> = n.split(',').map(|s| s.trim().to_string()).collect();
        if v.len() < 3 {
            return Err(bad("--names", "give front, back and one name per foot"));
        }
        cfg.names.front = v[0].clone();
        cfg.names.back = v[1].clone();
        cfg.names.feet = v[2..].to_vec();
    }
    // the synthetic scene's geometry (keypoint surface offsets, toe-centre height), unless
    // the config sets its own
    if synthetic && cfg.surface_offsets.is_empty() && cfg.clean.stance_height == 0.0 {
        let p = SyntheticVideo::pipeline(robot);
        (cfg.surface_offsets, cfg.clean.stance_height) = (p.surface_offsets, p.clean.stance_height);
    }
    Ok(cfg)
}

fn run_synthetic(
    clip: &MotionClip,
    robot: &Robot,
    video: &SyntheticVideo,
    cfg: &VideoPipeline,
    dir: &std::path::Path,
) -> Result<(MotionClip, RecoveryError, VideoReport)> {
    let v = video.film(clip, robot, &cfg.retarget)?;
    write_dir(&v, dir)?;
    let (out, rep) = video_to_clip(&VideoInputs::read_dir(dir)?, robot, cfg)?;
    let err = recovery_error(clip, &out, rep.first_frame as f64 / video.fps as f64);
    Ok((out, err, rep))
}

/// A side view (x along the body's path, z up) of the clip's keypoints and the robot's toes.
fn keypoint_panel(w: usize, h: usize, k: &BodyKeypoints, toes: &[[f32; 3]], centre: [f32; 2]) -> Image {
    let mut im = Image::new(w, h, [250, 250, 250]);
    let s = h as f32 / 0.7;
    let px = |p: [f32; 3]| (0.5 * w as f32 + s * (p[0] - centre[0] + 0.4 * (p[1] - centre[1])), h as f32 - 12.0 - s * p[2]);
    im.line(0.0, h as f32 - 12.0, w as f32, h as f32 - 12.0, 1.0, [150, 150, 150]);
    let (f, b) = (px(k.front), px(k.back));
    im.line(f.0, f.1, b.0, b.1, 2.0, [31, 100, 180]);
    for p in [k.front, k.back].iter().chain(&k.feet) {
        let q = px(*p);
        im.disc(q.0, q.1, 3.0, [31, 100, 180]);
    }
    for t in toes {
        let q = px(*t);
        im.disc(q.0, q.1, 2.0, [220, 90, 20]);
    }
    im.text(4, 4, "keypoints (blue), robot toes (orange)", 1, [30, 30, 30]);
    im
}

fn write_gif(path: &std::path::Path, clip: &MotionClip, kps: Option<&[BodyKeypoints]>, kps_fps: f32) -> Result<usize> {
    let (w, h, fps) = (200usize, 150usize, 15.0f32);
    let mut sim = QuadrupedSim::new(SimConfig::default(), 0)?;
    let mut renderer = Renderer::new(RenderConfig { width: w, height: h, velocity_arrows: false, ..RenderConfig::default() });
    let panels = if kps.is_some() { 2 } else { 1 };
    let mut gif = GifWriter::create(path, panels * w, h, delay_for_fps(fps), false)?;
    let n = (clip.duration() * fps as f64).floor() as usize + 1;
    for i in 0..n {
        let t = i as f64 / fps as f64;
        let f = clip.frame_at(t);
        sim.reset(f.base_state(), &f.joint_pos, &f.joint_vel);
        let robot_im = renderer.render(&sim, &Overlay { command: None, caption: Some("retargeted Go2".into()) });
        let mut im = Image::new(panels * w, h, [255, 255, 255]);
        im.blit(&robot_im, 0, 0);
        if let Some(k) = kps {
            let j = ((t * kps_fps as f64).round() as usize).min(k.len() - 1);
            im.blit(&keypoint_panel(w, h, &k[j], &f.world_toes(), [f.base_pos[0], f.base_pos[1]]), w as i64, 0);
        }
        gif.push(&im)?;
    }
    gif.finish()?;
    Ok(n)
}

fn main() -> std::process::ExitCode {
    let r = (|| -> Result<()> {
        let args = Args::parse();
        std::fs::create_dir_all(&args.out).map_err(|e| Error::Io { path: args.out.clone(), source: e })?;
        let robot = Robot::load(&RobotConfig::default())?;
        let cfg = pipeline(&args, &robot, args.input.is_none())?;
        if args.table {
            let clip = source_clip(&args.clip, &robot)?;
            println!("| pixel noise px | dropouts | depth noise | joint RMSE rad | foot error cm | base error cm | frames |");
            println!("|---|---|---|---|---|---|---|");
            for (px, drop, depth) in [(0.0, 0.0, 0.0), (0.5, 0.05, 0.01), (1.0, 0.1, 0.02), (2.0, 0.2, 0.03), (4.0, 0.3, 0.05)] {
                let video =
                    SyntheticVideo { pixel_noise: px, dropout: drop, depth_noise: depth, seed: args.seed, ..SyntheticVideo::default() };
                let dir = args.out.join(format!("table_{px}_{drop}_{depth}"));
                match run_synthetic(&clip, &robot, &video, &cfg, &dir) {
                    Ok((_, e, _)) => println!(
                        "| {px} | {:.0} % | {:.0} % | {:.4} | {:.2} | {:.2} | {} |",
                        100.0 * drop,
                        100.0 * depth,
                        e.joint_rmse,
                        e.foot_error_cm,
                        e.base_error_cm,
                        e.frames
                    ),
                    Err(e) => println!("| {px} | {:.0} % | {:.0} % | fails: {e} | | | |", 100.0 * drop, 100.0 * depth),
                }
            }
            return Ok(());
        }
        let (inputs, truth) = match &args.input {
            Some(dir) => (VideoInputs::read_dir(dir)?, None),
            None => {
                let truth = source_clip(&args.clip, &robot)?;
                let video = SyntheticVideo {
                    pixel_noise: args.pixel_noise,
                    dropout: args.dropout,
                    depth_noise: args.depth_noise,
                    seed: args.seed,
                    ..SyntheticVideo::default()
                };
                let dir = args.out.join("input");
                let v = video.film(&truth, &robot, &cfg.retarget)?;
                write_dir(&v, &dir)?;
                println!(
                    "wrote a synthetic video of `{}` to {} ({} frames at {} fps)",
                    args.clip,
                    dir.display(),
                    v.tracks.num_frames(),
                    video.fps
                );
                (VideoInputs::read_dir(&dir)?, Some((truth, v.truth)))
            }
        };
        let fps = inputs.tracks.fps.unwrap_or(cfg.fps);
        let (lifted, mut report): (_, VideoReport) = video_to_keypoints(&inputs, &cfg)?;
        let (mut clip, r) = retarget_keypoints(&lifted, fps, &robot, &cfg.retarget)?;
        clip.name = "video".into();
        report.retarget = r;
        if let Some((truth, kp_truth)) = &truth {
            // stage by stage: the cleaned keypoints against the filmed ones (world frame; the
            // camera drift and the fitted ground shift both), then the clip against the clip
            let mean_dist = |get: &dyn Fn(&BodyKeypoints) -> [f32; 3]| {
                let d: Vec<f32> = lifted
                    .iter()
                    .zip(&kp_truth[report.first_frame..])
                    .map(|(a, b)| {
                        let (p, q) = (get(a), get(b));
                        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
                    })
                    .collect();
                100.0 * d.iter().sum::<f32>() / d.len().max(1) as f32
            };
            let feet: Vec<String> = (0..4).map(|l| format!("{:.2}", mean_dist(&|k: &BodyKeypoints| k.feet[l]))).collect();
            println!(
                "cleaned keypoints against the filmed ones (world, cm): front {:.2}, back {:.2}, feet {}",
                mean_dist(&|k: &BodyKeypoints| k.front),
                mean_dist(&|k: &BodyKeypoints| k.back),
                feet.join(" / ")
            );
            let err = recovery_error(truth, &clip, report.first_frame as f64 / fps as f64);
            println!(
                "recovery against the filmed clip: joint RMSE {:.4} rad, foot error {:.2} cm (base frame), base error {:.2} cm (world), {} frames",
                err.joint_rmse, err.foot_error_cm, err.base_error_cm, err.frames
            );
            let json = serde_json::to_string_pretty(&err).map_err(|e| bad("recovery.json", e.to_string()))?;
            let p = args.out.join("recovery.json");
            std::fs::write(&p, json).map_err(|e| Error::Io { path: p, source: e })?;
        }
        println!(
            "pipeline: {} frames, {} detections under the p-cutoff, {} without depth, {} outliers rejected, {} values filled, {} foot frames locked, {} toe-frames lifted out of the ground (deepest {:.1} mm), {} IK failures, scale {:.3}",
            report.frames,
            report.below_p_cutoff,
            report.no_depth,
            report.clean.outliers,
            report.clean.filled,
            report.clean.locked,
            report.retarget.ground_clamped,
            1000.0 * report.retarget.max_penetration,
            report.retarget.ik_failures,
            report.retarget.scale
        );
        let cp = args.out.join("clip.json");
        clip.write_amp_json(&cp)?;
        let rp = args.out.join("report.json");
        std::fs::write(&rp, serde_json::to_string_pretty(&report).map_err(|e| bad("report.json", e.to_string()))?)
            .map_err(|e| Error::Io { path: rp, source: e })?;
        // the side panel shows the keypoints the pipeline lifted and cleaned
        let gp = args.out.join("video_to_motion.gif");
        let n = write_gif(&gp, &clip, Some(&lifted), fps)?;
        println!("wrote {} ({} frames), {}, {}", gp.display(), n, cp.display(), args.out.join("report.json").display());
        Ok(())
    })();
    match r {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// An error about a flag, an input or an output of this example.
fn bad(what: &str, msg: impl Into<String>) -> Error {
    Error::Config { field: what.into(), msg: msg.into() }
}
