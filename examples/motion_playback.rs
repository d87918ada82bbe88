//! Kinematic playback of reference motions on the Go2: every rendered frame sets the sim's
//! state to the clip's frame (`QuadrupedSim::reset`, no physics) and the viz renderer films
//! it, with the clip's name as caption.
//!
//! ```text
//! cargo run --release --example motion_playback -- --clips mocap --out runs/playback
//! cargo run --release --example motion_playback -- --clips manual --out runs/playback --per-clip
//! cargo run --release --example motion_playback -- --clips path/to/clip.txt --out runs/playback
//! ```
//! `--clips`: `mocap` (the shipped Go1 clips retargeted to the Go2), `manual` (the generated
//! walking set and the stairs / box / stand-up keyframe clips), or a motion file or a
//! directory of them (played as they are, joint angles onto the Go2).

use std::path::{Path, PathBuf};

use clap::Parser;
use legged_rl::Result;
use legged_rl::motion::{MotionClip, MotionLibrary, Scenario, keyframe_clip, load_mocap_go2, manual_library};
use legged_rl::sim::{QuadrupedSim, Robot, RobotConfig, SimConfig};
use legged_rl::viz::gif::delay_for_fps;
use legged_rl::viz::{GifWriter, Overlay, RenderConfig, Renderer};

#[derive(Parser)]
struct Args {
    /// `mocap`, `manual`, or a motion file / directory.
    #[arg(long, default_value = "mocap")]
    clips: String,
    /// Output directory.
    #[arg(long, default_value = "runs/playback")]
    out: PathBuf,
    /// One GIF per clip instead of one GIF of all clips in sequence.
    #[arg(long)]
    per_clip: bool,
    /// GIF frames per second.
    #[arg(long, default_value_t = 15.0)]
    fps: f32,
    /// Longest playback of one clip, s (Wrap clips shorter than 1.5 s play twice).
    #[arg(long, default_value_t = 3.0)]
    seconds: f64,
    /// Image width and height, pixels.
    #[arg(long, default_value_t = 160)]
    width: usize,
    #[arg(long, default_value_t = 120)]
    height: usize,
    /// Also save the middle frame of every clip as `<clip>.png`.
    #[arg(long)]
    stills: bool,
    /// File name of the sequence GIF.
    #[arg(long, default_value = "playback.gif")]
    name: String,
}

fn clips(spec: &str, robot: &Robot) -> Result<Vec<MotionClip>> {
    Ok(match spec {
        "mocap" => load_mocap_go2(robot)?.clips().to_vec(),
        "manual" => {
            let mut c = manual_library(robot)?.clips().to_vec();
            for s in [Scenario::Stairs, Scenario::Box, Scenario::StandUp] {
                c.push(keyframe_clip(robot, s)?);
            }
            c
        }
        p if Path::new(p).is_dir() => MotionLibrary::load_dir(Path::new(p))?.clips().to_vec(),
        p => vec![MotionClip::read_amp_json(Path::new(p))?],
    })
}

fn main() -> Result<()> {
    let args = Args::parse();
    std::fs::create_dir_all(&args.out).map_err(|e| legged_rl::Error::Io { path: args.out.clone(), source: e })?;
    let robot = Robot::load(&RobotConfig::default())?;
    let clips = clips(&args.clips, &robot)?;
    let mut sim = QuadrupedSim::new(SimConfig::default(), 0)?;
    let cfg = RenderConfig { width: args.width, height: args.height, velocity_arrows: false, ..RenderConfig::default() };
    let mut renderer = Renderer::new(cfg);
    let delay = delay_for_fps(args.fps);
    let new_gif = |name: &str| GifWriter::create(args.out.join(name), args.width, args.height, delay, false);
    let mut seq = if args.per_clip { None } else { Some(new_gif(&args.name)?) };
    for clip in &clips {
        let mut own = if args.per_clip { Some(new_gif(&format!("{}.gif", clip.name))?) } else { None };
        let d = clip.duration();
        let play = if d < 1.5 && clip.loop_mode == legged_rl::motion::LoopMode::Wrap { 2.0 * d } else { d.min(args.seconds) };
        let n = (play * args.fps as f64).floor() as usize + 1;
        renderer.reset_view();
        for k in 0..n {
            let f = clip.frame_at(k as f64 / args.fps as f64);
            sim.reset(f.base_state(), &f.joint_pos, &f.joint_vel);
            let im = renderer.render(&sim, &Overlay { command: None, caption: Some(clip.name.clone()) });
            if args.stills && k == n / 2 {
                im.save_png(args.out.join(format!("{}.png", clip.name)))?;
            }
            own.as_mut().or(seq.as_mut()).expect("one writer is open").push(&im)?;
        }
        if let Some(g) = own {
            g.finish()?;
        }
        println!("{:<14} {:>4} frames, {:.2} s played of {:.2} s", clip.name, n, play, d);
    }
    if let Some(g) = seq {
        let frames = g.frames();
        g.finish()?;
        println!("wrote {} ({frames} frames)", args.out.join(&args.name).display());
    }
    Ok(())
}
