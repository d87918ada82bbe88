//! Train a Go2-class quadruped to cross a 10 cm beam between two platforms (beam-walking-rl.md)
//! with the three-phase curriculum in one run, or evaluate a saved policy.
//!
//! ```text
//! cargo run --release --example beam                          # train with the default config
//! cargo run --release --example beam -- --eval runs/beam/<stamp>/checkpoints/model_<it>.safetensors
//! ```
//! The policy reads the 4-D beam state, proprioception and, through the online state estimator
//! (`[ppo.estimator]`), the last 50 observations (`[env] obs_history`); a `--config` file with
//! `[ppo.estimator] history = 0` and `[env] obs_history = 0` trains without them.
//! Writes `runs/beam/<stamp>/` as the walk example does (`Env/phase`, `Env/soft_beam_width`
//! and `Env/terrain_level` in metrics.csv and on the curves); `eval.json` holds 1000 crossings
//! from out-of-distribution starts (±0.25 m, ±0.25 rad) on the elevated beam: the success rate,
//! the feet's distance to the beam centre on the successful runs and every start pose;
//! all of it twice, with the exact 4-D state and with the perception CNN in the loop (the
//! model of `task.perception_model`, or the shipped one), beside the CNN's held-out error;
//! `starts.png` / `starts_perception.png` draw the start poses as arrows coloured by success
//! (the paper's fig. 6); `body.png` the body state over time of the first 100 runs (fig. 5),
//! `feet.png` their feet over the course (fig. 7), each also `_perception`;
//! `rollout.gif` films a crossing.

mod common;

use clap::Parser;
use common::Defaults;
use common::legged::TaskExample;
use legged_rl::algos::EstimatorConfig;
use legged_rl::envs::tasks::beam::{self, Beam, BeamEval, BeamReport};
use legged_rl::viz::plot::{Chart, Series, draw_grid};
use legged_rl::viz::{RolloutVideo, draw_start_poses};

fn print_one(r: &BeamEval) {
    println!(
        "beam eval ({} state): {} crossings from starts within ±{} m, ±{} rad: success {:.1} %, falls {:.1} %",
        r.state,
        r.episodes,
        r.start_xy,
        r.start_yaw,
        100.0 * r.success_rate,
        100.0 * r.fall_rate
    );
    let (f, rr) = (r.front_foot_to_centre_cm, r.rear_foot_to_centre_cm);
    println!(
        "beam eval ({} state): foot to beam centre on successes: front {:.3} ± {:.3} cm, rear {:.3} ± {:.3} cm",
        r.state, f.0, f.1, rr.0, rr.1
    );
}

fn print(r: &BeamReport) {
    print_one(&r.exact_state);
    print_one(&r.perception_in_the_loop);
    if let Some(e) = &r.perception_error {
        println!(
            "beam eval: perception model {}: held-out RMSE near the centre line θ_h {:.4} rad, δ_ct {:.4} m, x_t {:.4} m, x_e {:.4} m",
            r.perception_model, e.near_centre.rmse[0], e.near_centre.rmse[1], e.near_centre.rmse[2], e.near_centre.rmse[3]
        );
    }
}

/// One series of many runs: each run's points, a NaN between runs (the chart breaks the line).
fn runs_series(name: &str, runs: impl Iterator<Item = Vec<(f64, f64)>>) -> Series {
    let mut points = Vec::new();
    for r in runs {
        points.extend(r);
        points.push((f64::NAN, f64::NAN));
    }
    Series { name: name.into(), points }
}

/// The paper's figs. 5 and 7 for the traced runs of `e`: body state over time, feet over the
/// beam (front and rear pairs).
fn trace_pictures(e: &BeamEval, suffix: &str, dir: &std::path::Path) -> legged_rl::Result<()> {
    let traces: Vec<&beam::BeamTrace> = e.runs.iter().filter_map(|r| r.trace.as_ref()).collect();
    let names = ["v_x (m/s)", "p_y from the centre line (m)", "p_z (m)", "roll (rad)", "pitch (rad)", "yaw (rad)"];
    let charts: Vec<Chart> = names
        .iter()
        .enumerate()
        .map(|(k, name)| Chart {
            title: format!("{name}, {} runs, {} state", traces.len(), e.state),
            x_label: "time (s)".into(),
            series: vec![runs_series(
                name,
                traces.iter().map(|t| t.t.iter().zip(&t.body).map(|(&t, b)| (t as f64, b[k] as f64)).collect()),
            )],
            auto_log_y: false,
        })
        .collect();
    let path = dir.join(format!("body{suffix}.png"));
    draw_grid(&charts, 3, 420, 260).save_png(&path)?;
    let feet = |legs: [usize; 2]| {
        traces.iter().flat_map(move |t| legs.map(|l| t.feet.iter().map(|f| (f[l][0] as f64, 100.0 * f[l][1] as f64)).collect()))
    };
    let chart = Chart {
        title: format!("feet over the course, {} runs, {} state (x from the beam tip; beam +/-5 cm)", traces.len(), e.state),
        x_label: "x - beam tip (m)".into(),
        series: vec![runs_series("front feet: y (cm)", feet([0, 1])), runs_series("rear feet: y (cm)", feet([2, 3]))],
        auto_log_y: false,
    };
    let fpath = dir.join(format!("feet{suffix}.png"));
    draw_grid(&[chart], 1, 900, 360).save_png(&fpath)?;
    println!("wrote {} and {}", path.display(), fpath.display());
    Ok(())
}

fn pictures(r: &BeamReport, dir: &std::path::Path) -> legged_rl::Result<()> {
    trace_pictures(&r.exact_state, "", dir)?;
    trace_pictures(&r.perception_in_the_loop, "_perception", dir)?;
    for (e, file) in [(&r.exact_state, "starts.png"), (&r.perception_in_the_loop, "starts_perception.png")] {
        let poses: Vec<([f32; 3], bool)> = e.runs.iter().map(|run| (run.start, run.success)).collect();
        let title = format!("start poses, {} state, {:.1} % success (green: crossed)", e.state, 100.0 * e.success_rate);
        let path = dir.join(file);
        draw_start_poses(&title, &poses, e.start_xy.max(0.05)).save_png(&path)?;
        println!("wrote {}", path.display());
    }
    Ok(())
}

fn main() -> std::process::ExitCode {
    let example = TaskExample::<Beam, BeamReport> {
        defaults: Defaults { steps: 200_000_000, minutes: Some(90.0), envs: 256, threads: 2 },
        evaluate: |cfg, seed, policy| beam::evaluate_both(cfg, 1000, 0.25, 0.25, seed, policy),
        print,
        video: RolloutVideo { seconds: 10.0, command: Some([0.5, 0.0, 0.0]), ..RolloutVideo::default() },
        pictures,
        // the elevated course (the last row)
        // the online state estimator over the env's 50 past observations (`obs_history`)
        tune: |c| c.ppo.estimator = Some(EstimatorConfig::default()),
        attach: |_| Ok(()),
        prepare: |env| {
            let top = env.config().task.soft_levels + 1;
            env.set_level(top);
        },
    };
    common::report(example.run(common::Args::parse()))
}
