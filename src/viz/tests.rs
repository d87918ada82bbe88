//! Tests of frames, GIFs and plots.

use std::path::PathBuf;

use super::gif::{GifWriter, RolloutVideo, record_rollout};
use super::image::Image;
use super::plot::{Metrics, plot_run};
use super::render::{Overlay, RenderConfig, Renderer};
use crate::envs::tasks::walk::{WalkConfig, WalkEnv};
use crate::error::Error;

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("legged_rl_viz_{name}_{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn small() -> RenderConfig {
    RenderConfig { width: 96, height: 72, ..RenderConfig::default() }
}

#[test]
fn frames_are_deterministic_and_show_robot_ground_and_sky() {
    let sim = crate::sim::camera::tests::standing();
    let overlay = Overlay { command: Some([0.5, 0.0, 0.0]), caption: Some("t 0.00s".into()) };
    let a = Renderer::new(small()).render(&sim, &overlay);
    let b = Renderer::new(small()).render(&sim, &overlay);
    assert_eq!((a.width, a.height, a.rgb.len()), (96, 72, 96 * 72 * 3));
    assert!(a == b, "two renders of one scene differ");
    let mut colours: Vec<[u8; 3]> = a.rgb.chunks(3).map(|c| [c[0], c[1], c[2]]).collect();
    colours.sort();
    colours.dedup();
    assert!(colours.len() > 50, "only {} colours", colours.len());
    // the top-right corner is sky (blue dominant)
    let sky = a.get(90, 2).unwrap();
    assert!(sky[2] > sky[0], "sky {sky:?}");
    if let Ok(dir) = std::env::var("LEGGED_RL_SAVE_FRAME") {
        Renderer::new(RenderConfig::default()).render(&sim, &overlay).save_png(dir).unwrap();
    }
}

#[test]
fn gif_decodes_back_to_its_frames() {
    let mut w = GifWriter::new(Vec::new(), 40, 30, 4, true).unwrap();
    for k in 0..5u8 {
        w.push(&Image::new(40, 30, [k * 50, 100, 200 - k * 40])).unwrap();
    }
    assert!(matches!(w.push(&Image::new(10, 10, [0; 3])), Err(Error::Shape { .. })));
    let bytes = w.finish().unwrap();
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::RGBA);
    let mut dec = opts.read_info(std::io::Cursor::new(bytes)).unwrap();
    assert_eq!((dec.width(), dec.height()), (40, 30));
    let mut n = 0;
    while let Some(f) = dec.read_next_frame().unwrap() {
        assert_eq!((f.width, f.height, f.delay), (40, 30, 4));
        n += 1;
    }
    assert_eq!(n, 5);
}

#[test]
fn rollout_gif_has_one_frame_per_second_step() {
    let mut cfg = WalkConfig::default();
    cfg.randomization.enabled = false;
    let mut env = WalkEnv::new(cfg).unwrap();
    let dir = temp_dir("rollout");
    let path = dir.join("rollout.gif");
    let still = dir.join("still.png");
    let video = RolloutVideo { seconds: 0.4, render: small(), still: Some((0.1, still.clone())), ..RolloutVideo::default() };
    let r = record_rollout(&mut env, &video, &path, |_, a| {
        a.fill(0.0);
        Ok(())
    })
    .unwrap();
    assert_eq!((r.steps, r.frames), (20, 10));
    assert!((r.frame_seconds - 0.04).abs() < 1e-6);
    let dec = gif::DecodeOptions::new().read_info(std::fs::File::open(&path).unwrap()).unwrap();
    assert_eq!((dec.width(), dec.height()), (96, 72));
    let mut dec = dec;
    let mut n = 0;
    while dec.read_next_frame().unwrap().is_some() {
        n += 1;
    }
    assert_eq!(n, 10);
    assert!(still.exists(), "the still frame was not written");
    std::fs::remove_dir_all(&dir).ok();
}

const METRICS: &str =
    "iteration,steps,steps_per_s,mean_return,mean_episode_length,approx_kl,kl,mean_std,learning_rate,Episode/track,Episode/torque
1,100,900,NaN,NaN,0.01,0.012,1.0,0.001,NaN,NaN
2,200,950,-3.5,40,0.02,0.018,0.95,0.0005,0.1,-0.01
3,300,1000,-1.0,80,0.005,0.006,0.9,0.0001,0.3,-0.02
4,400,990,2.0,120,0.008,0.01,0.85,0.0002,0.6,-0.015
";

#[test]
fn plot_run_writes_readable_pngs() {
    let dir = temp_dir("plot");
    std::fs::write(dir.join("metrics.csv"), METRICS).unwrap();
    let paths = plot_run(&dir).unwrap();
    assert_eq!(paths.iter().map(|p| p.file_name().unwrap().to_str().unwrap()).collect::<Vec<_>>(), ["curves.png", "episode_terms.png"]);
    for p in &paths {
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
        let mut reader = dec.read_info().unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert!(info.width >= 300 && info.height >= 150, "{}: {}×{}", p.display(), info.width, info.height);
        let px = &buf[..info.buffer_size()];
        let dark = px.chunks(3).filter(|c| c.iter().all(|&v| v < 100)).count();
        let coloured = px.chunks(3).filter(|c| c[2] > 150 && c[0] < 80).count();
        assert!(dark > 500, "{}: {dark} text pixels", p.display());
        assert!(coloured > 50, "{}: {coloured} line pixels", p.display());
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn malformed_metrics_is_an_error_naming_the_line() {
    let p = std::path::Path::new("run/metrics.csv");
    let line_of = |text: &str| match Metrics::parse(text, p) {
        Err(Error::Format { path, location, msg }) => {
            assert_eq!(path, p);
            assert!(!msg.is_empty());
            location
        }
        other => panic!("expected a format error, got {other:?}"),
    };
    assert_eq!(line_of("a,b\n1,2\n3\n"), "line 3");
    assert_eq!(line_of("a,b\n1,2\n3,4\n5,oops\n"), "line 4");
    assert_eq!(line_of("1,2\n3,4\n"), "line 1");
    assert_eq!(line_of(""), "line 1");
    let m = Metrics::parse("a,b\n1,NaN\n\n2,\n", p).unwrap();
    assert_eq!(m.rows.len(), 2);
    assert!(m.rows[1][1].is_nan());
    // plot_run on a missing file is an I/O error naming it, not a panic
    assert!(matches!(plot_run("/nonexistent/legged_rl_run"), Err(Error::Io { .. })));
}

/// The robot standing at the bottom (the centre platform) of a StairsUp tile, seen by the follow
/// camera: the frame shows treads and risers (ground pixels with up and with horizontal
/// normals), the robot, and stays fast with the terrain's hundreds of cuboids behind the BVH.
#[test]
fn stairs_frame_shows_treads_risers_and_robot() {
    use crate::sim::camera::{HitKind, Scene};
    use crate::sim::terrain::{TerrainGrid, TileKind, TileSpec};
    use crate::sim::{BaseState, QuadrupedSim, SimConfig, Terrain};
    use rapier3d::prelude::Vector;
    let grid = TerrainGrid {
        rows: 5,
        cols: 1,
        column: Some(0),
        tiles: vec![TileSpec { kind: TileKind::StairsUp { riser: (0.05, 0.23), tread: 0.3, platform: 3.0 }, proportion: 1.0 }],
        ..TerrainGrid::default()
    };
    let cfg = SimConfig { terrain: Terrain::Grid(grid), ..SimConfig::default() };
    let mut sim = QuadrupedSim::new(cfg, 0).unwrap();
    let q0 = sim.default_pose();
    let tile = sim.terrain().tile(3, 0).unwrap().clone();
    // standing_height is measured against the ground at (0, 0), the grid corner at height 0
    let z = sim.standing_height(&q0) - sim.terrain().height(0.0, 0.0) + tile.origin.z;
    sim.reset(BaseState::at(Vector::new(tile.origin.x, tile.origin.y, z)), &q0, &[]);
    let cfg = RenderConfig { contacts: false, velocity_arrows: false, ..RenderConfig::default() };
    let mut r = Renderer::new(cfg);
    let cam = r.camera(&sim);
    let im = super::render::render_frame(&sim, &cam, &r.config, &Overlay::default());
    let time = |sim: &QuadrupedSim, cam| {
        (0..5)
            .map(|_| {
                let t0 = std::time::Instant::now();
                super::render::render_frame(sim, cam, &r.config, &Overlay::default());
                t0.elapsed().as_secs_f64() * 1e3
            })
            .fold(f64::MAX, f64::min)
    };
    let flat = crate::sim::camera::tests::standing();
    let flat_cam = Renderer::new(r.config.clone()).camera(&flat);
    eprintln!(
        "320x240 frame with shadows: stairs {:.1} ms ({} terrain colliders), flat {:.1} ms",
        time(&sim, &cam),
        sim.terrain_colliders().len(),
        time(&flat, &flat_cam)
    );
    let hits = Scene::new(&sim).hits(&cam, 60.0);
    let treads = hits.iter().filter(|h| h.kind == HitKind::Ground && h.normal.z > 0.99).count();
    let risers = hits.iter().filter(|h| h.kind == HitKind::Ground && h.normal.z.abs() < 0.01).count();
    let robot = hits.iter().filter(|h| matches!(h.kind, HitKind::Robot { .. })).count();
    assert!(treads > 5000 && risers > 1000 && robot > 1000, "treads {treads}, risers {risers}, robot {robot}");
    let path = std::env::var("LEGGED_RL_SAVE_FRAME").map(PathBuf::from).unwrap_or_else(|_| temp_dir("stairs").join("stairs.png"));
    im.save_png(&path).unwrap();
    eprintln!("wrote {}", path.display());
}

/// Bars stand at their means with their colours, taller for larger values; a group without
/// finite values is left empty ("n/a"); the grid places one panel per chart.
#[test]
fn bar_chart_draws_one_bar_per_group_at_its_mean() {
    use super::plot::{BarChart, SERIES_COLORS, draw_bar_grid};
    let chart =
        BarChart { title: "CoT".into(), bars: vec![("a".into(), vec![1.0, 3.0]), ("b".into(), vec![4.0]), ("c".into(), vec![f64::NAN])] };
    let im = draw_bar_grid(&[chart.clone(), chart], 2, 300, 200);
    assert_eq!((im.width, im.height), (600, 200));
    // count the pixels of each bar colour in the first panel
    let count = |c: [u8; 3]| (0..300).flat_map(|x| (0..200).map(move |y| (x, y))).filter(|&(x, y)| im.get(x, y) == Some(c)).count();
    let (a, b, c) = (count(SERIES_COLORS[0]), count(SERIES_COLORS[1]), count(SERIES_COLORS[2]));
    assert!(a > 100 && b > a, "bar b (mean 4) taller than bar a (mean 2): {a} vs {b}");
    assert!(b < a * 3, "heights scale with the means: {a} vs {b}");
    assert_eq!(c, 0, "no bar for a group without finite values");
}

/// The sweep heatmap on a synthetic sweep: a solved cell is green, a failed one red, a fallen
/// one crossed out in black, and a missing command leaves its cell grey.
#[test]
fn sweep_heatmap_shows_the_holes() {
    let mut cells = Vec::new();
    for vx in [-1.0f32, 0.0, 1.0] {
        for vy in [-0.5f32, 0.5] {
            for yaw in [-1.0f32, 1.0] {
                if (vx, vy, yaw) == (1.0, 0.5, 1.0) {
                    continue; // missing
                }
                let bad = vx == 0.0 && vy == 0.5;
                cells.push(([vx, vy, yaw], if bad { 0.9 } else { 0.05 }, 0.1, bad && yaw > 0.0));
            }
        }
    }
    let im = super::plot::draw_sweep_heatmap("test", &cells, 0.25, 0.35);
    // geometry of draw_sweep_heatmap: panels start at x = 56, y = 40; cells 44 × 26; vy rows
    // top to bottom = vy descending; panel stride = 3·44 + 24
    let cell_px = |panel: i64, i: i64, j_from_top: i64, dx: i64, dy: i64| {
        im.get((56 + panel * 156 + i * 44 + dx) as usize, (40 + j_from_top * 26 + dy) as usize).unwrap()
    };
    let green = cell_px(0, 0, 1, 4, 4);
    assert!(green[1] > green[0] && green[1] > green[2], "solved cell {green:?}");
    let red = cell_px(0, 1, 0, 4, 20); // (vx 0, vy 0.5, yaw -1): lin 0.9 > 2 × 0.25
    assert!(red[0] > 150 && red[1] < 100, "failed cell {red:?}");
    let grey = cell_px(1, 2, 0, 10, 10); // (1, 0.5, 1) missing
    assert_eq!(grey, [225, 225, 225]);
    // the fallen cell (0, 0.5, 1) has its diagonal drawn in ink
    let diag = cell_px(1, 1, 0, 13, 8);
    assert!(diag.iter().all(|&c| c < 90), "cross {diag:?}");
}

#[test]
fn success_matrix_colours_cells_by_rate_and_greys_the_missing() {
    let rows = vec!["pi_w".to_string(), "pi_D".to_string()];
    let cols = vec!["walk".to_string(), "climb".to_string(), "parkour_line".to_string()];
    let values = vec![vec![Some(1.0), Some(0.0), None], vec![Some(0.5), Some(0.96), Some(0.2)]];
    let im = super::plot::draw_success_matrix("success", &rows, &cols, &values);
    // geometry of the doc: L = 16 + (6·4 − 1), T = 30 + (6·12 − 1), cells 40 × 20
    let (left, top) = (16 + 6 * 4 - 1, 30 + 6 * 12 - 1);
    assert_eq!((im.width, im.height), (left + 40 * 3 + 10, top + 20 * 2 + 10));
    let px = |r: usize, c: usize| im.get(left + 40 * c + 3, top + 20 * r + 3).unwrap();
    let (green, red, grey, yellow) = (px(0, 0), px(0, 1), px(0, 2), px(1, 0));
    assert!(green[1] > 150 && green[0] < 100, "100 % {green:?}");
    assert!(red[0] > 180 && red[1] < 80, "0 % {red:?}");
    assert_eq!(grey, [210, 210, 210]);
    assert!(yellow[0] > 200 && yellow[1] > 180, "50 % {yellow:?}");
    assert_eq!(im.rgb, super::plot::draw_success_matrix("success", &rows, &cols, &values).rgb);
}

/// The start-pose arrows: a success is drawn green and a failure red, each from its start
/// point along its heading, on the (dx right, dy up) square.
#[test]
fn start_pose_arrows_sit_where_the_starts_are() {
    let poses = [([0.2f32, 0.2, 0.0], true), ([-0.2f32, -0.2, std::f32::consts::FRAC_PI_2], false)];
    let im = super::plot::draw_start_poses("t", &poses, 0.25);
    // geometry: square of 420 px from (40, 30); (dx, dy) → (40 + (dx + r)/(2r)·420, 30 + 420 − …)
    let at = |dx: f32, dy: f32, ax: f32, ay: f32| {
        let x = 40.0 + (dx + 0.25) / 0.5 * 420.0 + ax;
        let y = 30.0 + 420.0 - (dy + 0.25) / 0.5 * 420.0 + ay;
        im.get(x.round() as usize, y.round() as usize).unwrap()
    };
    // the success points right (+x): green 20 px to its right, nothing green to its left
    assert_eq!(at(0.2, 0.2, 20.0, 0.0), [40, 150, 60]);
    assert_ne!(at(0.2, 0.2, -20.0, 0.0), [40, 150, 60]);
    // the failure points up (+y, yaw π/2): red 20 px above it
    assert_eq!(at(-0.2, -0.2, 0.0, -20.0), [210, 50, 40]);
    assert_ne!(at(-0.2, -0.2, 20.0, 0.0), [210, 50, 40]);
}
