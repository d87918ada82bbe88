//! DeepLabCut trajectory imitation (paper deeplabcut-trajectory-imitation.md): a head/tail
//! track of a demonstrator filmed from an overhead camera → p-cutoff → heading per frame →
//! behaviours every k frames → a command schedule → replayed by a trained walk policy in
//! simulation → the two paths compared (final position error, mean distance, heading error)
//! and plotted (the paper's fig. 5).
//!
//! ```text
//! cargo run --release --example dlc_trajectory                      # synthetic demonstrator loop
//! cargo run --release --example dlc_trajectory -- --input video.csv --head snout --tail tailbase --fps 23.98
//! ```
//! Without `--input`, a synthetic demonstrator (the same Go2 policy driven by a known
//! schedule) is filmed from above with DLC-like jitter and low-likelihood frames, written as
//! a DeepLabCut CSV, and read back like a user's file; the recovered behaviours are scored
//! against the known schedule. The camera: `--camera-height` above the ground, looking
//! straight down, `--focal` pixels, image x along world x and image up along world y; the
//! tracked points are `--point-height` above the ground (for the pixel → metre scale).
//! Replay is closed-loop in heading: the target turns until its heading matches the
//! demonstrator's measured heading, with the measured yaw rate as feed-forward.

use std::path::PathBuf;

use clap::Parser;
use legged_rl::deploy::Policy;
use legged_rl::envs::Env;
use legged_rl::envs::tasks::walk::{WalkConfig, WalkEnv};
use legged_rl::motion::behaviours::{Behaviour, PathComparison, Schedule, SegmentParams, compare_paths, heading, segment};
use legged_rl::motion::keypoints::{DlcCoords, KeypointTracks};
use legged_rl::viz::Image;
use legged_rl::viz::plot::{Chart, Series, draw_chart};
use legged_rl::{Error, Result};
use rand::{Rng, SeedableRng};

#[derive(Parser)]
struct Args {
    /// A DeepLabCut CSV of the demonstrator; without it the synthetic loop runs.
    #[arg(long)]
    input: Option<PathBuf>,
    /// Body part names of the head and the tail in the CSV.
    #[arg(long, default_value = "head")]
    head: String,
    #[arg(long, default_value = "tail")]
    tail: String,
    /// The walk policy replaying the schedule (`policy.onnx` from the export example, or a
    /// training checkpoint).
    #[arg(long, default_value = "assets/policies/go2_walk.onnx")]
    policy: PathBuf,
    /// Video frame rate (DeepLabCut CSVs do not carry it), frames/s.
    #[arg(long, default_value_t = 23.98)]
    fps: f32,
    /// Detections under this likelihood are dropped.
    #[arg(long, default_value_t = 0.8)]
    p_cutoff: f32,
    /// Frames between compared frames (k).
    #[arg(long, default_value_t = 6)]
    step: usize,
    /// Heading change over k frames that counts as a turn, degrees.
    #[arg(long, default_value_t = 6.0)]
    turn_buffer: f32,
    /// Midpoint motion over k frames that counts as walking, pixels.
    #[arg(long, default_value_t = 6.0)]
    walk_buffer: f32,
    /// Overhead camera height above the ground, m (the paper: 1.49).
    #[arg(long, default_value_t = 1.49)]
    camera_height: f32,
    /// Height of the tracked points above the ground, m.
    #[arg(long, default_value_t = 0.33)]
    point_height: f32,
    /// Focal length of the overhead camera, pixels (250: a 640 × 480 image sees 2.9 × 2.2 m of
    /// the floor).
    #[arg(long, default_value_t = 250.0)]
    focal: f32,
    /// Synthetic tracker jitter (px) and fraction of low-likelihood frames.
    #[arg(long, default_value_t = 1.5)]
    jitter: f32,
    #[arg(long, default_value_t = 0.05)]
    low_likelihood: f32,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    #[arg(long, default_value = "runs/dlc_trajectory")]
    out: PathBuf,
}

/// The synthetic demonstrator's schedule: (behaviour, seconds, vx m/s, yaw rate rad/s), an
/// "L" with a stop and a turn back.
const DEMO: [(Behaviour, f32, f32, f32); 6] = [
    (Behaviour::Forward, 3.0, 0.5, 0.0),
    (Behaviour::TurnLeft, 2.0, 0.0, 0.8),
    (Behaviour::Forward, 2.5, 0.5, 0.0),
    (Behaviour::Stop, 1.5, 0.0, 0.0),
    (Behaviour::TurnRight, 2.0, 0.0, -0.8),
    (Behaviour::Forward, 2.0, 0.4, 0.0),
];

/// Drives the walk env for `seconds` with `command(t, yaw)`; returns `[x, y, yaw]` per policy
/// step (50 Hz), starting with the spawn pose. Errors if the robot falls.
fn drive(policy: &mut Policy, seconds: f32, seed: u64, mut command: impl FnMut(f32, f32) -> [f32; 3]) -> Result<Vec<[f32; 3]>> {
    let mut cfg = WalkConfig { episode_length_s: seconds + 5.0, observation_noise: false, ..WalkConfig::default() };
    cfg.randomization.enabled = false;
    let mut env = WalkEnv::new(cfg)?;
    env.set_fixed_command(Some([0.0; 3]));
    let mut obs = env.reset(Some(seed));
    policy.reset();
    let mut action = vec![0.0; policy.action_dim()];
    let pose = |e: &WalkEnv| {
        let s = e.sim().base_state();
        let f = s.orientation * legged_rl::sim::Vec3::X;
        [s.position.x, s.position.y, f.y.atan2(f.x)]
    };
    let mut path = vec![pose(&env)];
    let dt = env.core().policy_dt;
    let n = (seconds / dt).round() as usize;
    for i in 0..n {
        let p = *path.last().expect("starts with the spawn pose");
        env.set_fixed_command(Some(command(i as f32 * dt, p[2])));
        policy.act(&obs, &mut action)?;
        let r = env.step(&action);
        if r.terminated {
            return Err(bad("dlc_trajectory", format!("the robot fell {:.2} s into the replay", i as f32 * dt)));
        }
        obs = r.obs;
        path.push(pose(&env));
    }
    Ok(path)
}

/// The overhead camera: world `(x, y)` at height `point_height` → pixel.
struct Overhead {
    focal: f32,
    depth: f32,
    centre: [f32; 2],
}

impl Overhead {
    fn pixel(&self, x: f32, y: f32) -> [f32; 2] {
        [320.0 + self.focal * (x - self.centre[0]) / self.depth, 240.0 - self.focal * (y - self.centre[1]) / self.depth]
    }
    fn metres_per_pixel(&self) -> f32 {
        self.depth / self.focal
    }
    /// `[x, y, heading]` in metres (relative to the camera centre) from head/tail pixels.
    fn path(&self, head: &[[f32; 2]], tail: &[[f32; 2]]) -> Vec<[f32; 3]> {
        let s = self.metres_per_pixel();
        head.iter()
            .zip(tail)
            .filter(|(h, t)| h[0].is_finite() && t[0].is_finite())
            .map(|(h, t)| [0.5 * (h[0] + t[0] - 640.0) * s, -0.5 * (h[1] + t[1] - 480.0) * s, heading(*h, *t)])
            .collect()
    }
}

/// Head and tail pixels of a path (50 Hz `[x, y, yaw]`) filmed at `fps`, 0.2 m ahead of and
/// behind the base.
fn film(path: &[[f32; 3]], dt: f32, fps: f32, cam: &Overhead) -> (Vec<[f32; 2]>, Vec<[f32; 2]>) {
    let dur = (path.len() - 1) as f32 * dt;
    let n = (dur * fps).floor() as usize + 1;
    (0..n)
        .map(|k| {
            let x = (k as f32 / fps / dt).min((path.len() - 1) as f32);
            let i = (x.floor() as usize).min(path.len() - 2);
            let a = x - i as f32;
            let (p, q) = (path[i], path[i + 1]);
            let yaw = p[2] + a * legged_rl::motion::behaviours::angle_diff(q[2], p[2]);
            let (cx, cy) = (p[0] + a * (q[0] - p[0]), p[1] + a * (q[1] - p[1]));
            (cam.pixel(cx + 0.2 * yaw.cos(), cy + 0.2 * yaw.sin()), cam.pixel(cx - 0.2 * yaw.cos(), cy - 0.2 * yaw.sin()))
        })
        .unzip()
}

/// Savitzky–Golay smoothing (window 9, degree 2) of a path's x and y; the heading is kept.
fn smooth(p: &[[f32; 3]]) -> Result<Vec<[f32; 3]>> {
    let sg = legged_rl::motion::filter::SavitzkyGolay::new(9, 2)?;
    let (x, y) = (sg.smooth(&p.iter().map(|q| q[0]).collect::<Vec<_>>()), sg.smooth(&p.iter().map(|q| q[1]).collect::<Vec<_>>()));
    Ok(p.iter().zip(x.iter().zip(&y)).map(|(q, (x, y))| [*x, *y, q[2]]).collect())
}

/// Expresses a path relative to its first pose (start at the origin, heading 0).
fn from_start(p: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let [x0, y0, h0] = p[0];
    let (c, s) = (h0.cos(), h0.sin());
    p.iter().map(|q| [c * (q[0] - x0) + s * (q[1] - y0), -s * (q[0] - x0) + c * (q[1] - y0), q[2] - h0]).collect()
}

fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> Result<()> {
    let args = Args::parse();
    std::fs::create_dir_all(&args.out).map_err(|e| Error::Io { path: args.out.clone(), source: e })?;
    let mut policy = Policy::load(legged_rl::sim::robot::resolve_path(&args.policy))?;
    let mut cam = Overhead { focal: args.focal, depth: args.camera_height - args.point_height, centre: [0.0, 0.0] };
    let dt = 0.02;
    // 1. the demonstrator's track: a user's CSV, or the synthetic demonstrator filmed
    let (csv, truth) = match &args.input {
        Some(p) => (p.clone(), None),
        None => {
            let total: f32 = DEMO.iter().map(|d| d.1).sum();
            let path = drive(&mut policy, total, args.seed, |t, _| {
                let mut end = 0.0;
                for d in DEMO {
                    end += d.1;
                    if t < end {
                        return [d.2, 0.0, d.3];
                    }
                }
                [0.0; 3]
            })?;
            // the camera hangs over the middle of the demonstrator's path
            let (lo, hi) = path.iter().fold(([f32::MAX; 2], [f32::MIN; 2]), |(lo, hi), p| {
                ([lo[0].min(p[0]), lo[1].min(p[1])], [hi[0].max(p[0]), hi[1].max(p[1])])
            });
            cam.centre = [0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1])];
            let (head, tail) = film(&path, dt, args.fps, &cam);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
            let mut tracks = KeypointTracks::new(vec![args.head.clone(), args.tail.clone()], head.len());
            tracks.scorer = Some("synthetic".into());
            for (t, (h, tl)) in head.iter().zip(&tail).enumerate() {
                for (n, p) in [h, tl].into_iter().enumerate() {
                    // jitter: a sum of three uniforms, standard deviation `--jitter` px
                    let mut j = |v: f32| v + args.jitter * (rng.random::<f32>() + rng.random::<f32>() + rng.random::<f32>() - 1.5) * 2.0;
                    let xy = [j(p[0]), j(p[1])];
                    if rng.random::<f32>() < args.low_likelihood {
                        // a detection on the wrong spot, with the low likelihood DLC gives it
                        tracks.set(t, n, [xy[0] + 40.0, xy[1] - 25.0], rng.random_range(0.1..0.6));
                    } else {
                        tracks.set(t, n, xy, rng.random_range(0.9..1.0));
                    }
                }
            }
            let p = args.out.join("demonstrator.csv");
            tracks.write_dlc_csv(&p, DlcCoords::XyLikelihood)?;
            println!("synthetic demonstrator: {:.1} s, {} frames at {} fps → {}", total, head.len(), args.fps, p.display());
            (p, Some(path))
        }
    };
    // 2. read, cut, segment
    let mut tracks = KeypointTracks::read_dlc_csv(&csv)?;
    let cut = tracks.apply_p_cutoff(args.p_cutoff);
    let find = |name: &str| {
        tracks
            .point_index(None, name)
            .ok_or_else(|| bad("--head/--tail", format!("{}: no body part `{name}` among {:?}", csv.display(), tracks.names)))
    };
    let (hi, ti) = (find(&args.head)?, find(&args.tail)?);
    let xy = |n: usize| (0..tracks.num_frames()).map(|t| tracks.get(t, n).map_or([f32::NAN; 2], |g| g.0)).collect::<Vec<_>>();
    let (head, tail) = (xy(hi), xy(ti));
    let params =
        SegmentParams { step: args.step, turn_buffer: args.turn_buffer, walk_buffer: args.walk_buffer, ..SegmentParams::default() };
    let schedule: Schedule = segment(&head, &tail, args.fps, &params, Some(cam.metres_per_pixel()))?;
    println!("{} frames, {cut} detections under p-cutoff {}; {} behaviours:", tracks.num_frames(), args.p_cutoff, schedule.segments.len());
    for s in &schedule.segments {
        println!(
            "  {:<10} from frame {:>4}, {:>5.2} s, vx {:.2} m/s, yaw rate {:+.2} rad/s",
            format!("{:?}", s.behaviour),
            s.start_frame,
            s.duration,
            s.vx,
            s.yaw_rate
        );
    }
    let sp = args.out.join("schedule.json");
    std::fs::write(&sp, serde_json::to_string_pretty(&schedule).map_err(|e| bad("schedule.json", e.to_string()))?)
        .map_err(|e| Error::Io { path: sp, source: e })?;
    // behaviours against the known schedule: every frame, and frames more than 0.5 s after a
    // command change (the robot needs that long to follow a new command)
    if args.input.is_none() {
        let (mut right, mut steady_right, mut steady) = (0, 0, 0);
        for f in 0..tracks.num_frames() {
            let t = f as f32 / args.fps;
            let (mut end, mut want, mut since) = (0.0, DEMO[DEMO.len() - 1].0, 0.0);
            for d in DEMO {
                if t < end + d.1 {
                    want = d.0;
                    since = t - end;
                    break;
                }
                end += d.1;
            }
            let ok = schedule.behaviour_at_frame(f, args.step) == Some(want);
            right += ok as usize;
            if since >= 0.5 {
                steady += 1;
                steady_right += ok as usize;
            }
        }
        println!(
            "behaviours right: {:.1} % of {} frames; {:.1} % of the {} frames ≥ 0.5 s after a command change (goal ≥ 95 %)",
            100.0 * right as f64 / tracks.num_frames() as f64,
            tracks.num_frames(),
            100.0 * steady_right as f64 / steady.max(1) as f64,
            steady
        );
    }
    // 3. replay, closed-loop in heading
    let mut h0 = None;
    let target = drive(&mut policy, schedule.duration(), args.seed + 1, |t, yaw| {
        let start = *h0.get_or_insert(yaw);
        let c = schedule.command_at(t);
        let err = legged_rl::motion::behaviours::angle_diff(start + schedule.heading_at(t), yaw);
        [c[0], 0.0, (c[2] + 1.5 * err).clamp(-1.0, 1.0)]
    })?;
    // 4. both paths through the same camera, smoothed (tracker jitter would otherwise add
    // length and noise to the end point), compared from their own start poses
    let demo_path = from_start(&smooth(&cam.path(&head, &tail))?);
    let (th, tt) = film(&target, dt, args.fps, &cam);
    let target_path = from_start(&smooth(&cam.path(&th, &tt))?);
    let c: PathComparison = compare_paths(&demo_path, &target_path)?;
    println!(
        "paths: demonstrator {:.2} m long; final position error {:.3} m ({:.1} % of the path, goal ≤ 10 %), mean distance {:.3} m, mean heading error {:.3} rad",
        c.reference_length,
        c.final_position_error,
        100.0 * c.final_error_fraction,
        c.mean_distance,
        c.mean_heading_error
    );
    if let Some(truth) = &truth {
        let t = compare_paths(&from_start(truth), &demo_path)?;
        println!("  (the demonstrator's DLC path against its true path: mean distance {:.3} m)", t.mean_distance);
    }
    let cp = args.out.join("comparison.json");
    std::fs::write(&cp, serde_json::to_string_pretty(&c).map_err(|e| bad("comparison.json", e.to_string()))?)
        .map_err(|e| Error::Io { path: cp, source: e })?;
    // 5. the x/y plot
    let series = |name: &str, p: &[[f32; 3]]| Series { name: name.into(), points: p.iter().map(|q| (q[0] as f64, q[1] as f64)).collect() };
    let chart = Chart {
        title: "path from the start pose (m)".into(),
        x_label: "x, m (start heading)".into(),
        series: vec![series("demonstrator (DLC)", &demo_path), series("replay", &target_path)],
        auto_log_y: false,
    };
    let mut im = Image::new(520, 420, [255, 255, 255]);
    draw_chart(&mut im, 0, 0, 520, 420, &chart);
    let pp = args.out.join("paths.png");
    im.save_png(&pp)?;
    println!("wrote {}, {}, {}", pp.display(), args.out.join("schedule.json").display(), args.out.join("comparison.json").display());
    Ok(())
}

/// An error about a flag, an input or an output of this example.
fn bad(what: &str, msg: impl Into<String>) -> Error {
    Error::Config { field: what.into(), msg: msg.into() }
}
