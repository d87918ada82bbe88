//! The reduced-observation sweep's table and figure: performance against the number K of
//! actor observation values, from the `eval.json` of each run.
//!
//! ```text
//! cargo run --release --example obs_sweep -- --run 72=runs/humanoid_walk/<full>/eval.json \
//!     --run 34=runs/humanoid_walk/<top34>/eval.json --run 30=runs/humanoid_walk/<top30>/eval.json \
//!     --out docs/images/humanoid_obs_sweep.png
//! ```
//! Prints a markdown table of `--fields` (default: the humanoid's table-1 means, the forward
//! tracking error and the flagged rollouts; for walk runs pass
//! `--fields lin_vel_error,yaw_rate_error,fall_rate,solved`) and draws one chart per field
//! against K.

mod common;

use clap::Parser;
use legged_rl::viz::plot::{Chart, Series, draw_grid};
use legged_rl::{Error, Result};
use std::path::PathBuf;

#[derive(Parser)]
struct Args {
    /// `K=path/to/eval.json`, once per run.
    #[arg(long = "run", required = true)]
    runs: Vec<String>,
    /// Numeric fields of eval.json to tabulate and plot.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "mean_reward,mean_episode_length,forward_lin_vel_error,lin_vel_error,hacking_rollouts"
    )]
    fields: Vec<String>,
    /// The figure.
    #[arg(long, default_value = "obs_sweep.png")]
    out: PathBuf,
}

fn main() -> std::process::ExitCode {
    common::report(run(Args::parse()))
}

fn run(args: Args) -> Result<()> {
    let mut rows: Vec<(f64, serde_json::Value)> = Vec::new();
    for spec in &args.runs {
        let (k, path) = spec
            .split_once('=')
            .ok_or_else(|| Error::Config { field: "--run".into(), msg: format!("`{spec}`: expected K=path/to/eval.json") })?;
        let k: f64 = k.trim().parse().map_err(|_| Error::Config { field: "--run".into(), msg: format!("`{spec}`: K is not a number") })?;
        let path = PathBuf::from(path);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::Io { path: path.clone(), source: e })?;
        let json: serde_json::Value = serde_json::from_str(&text).map_err(|e| Error::Format {
            path: path.clone(),
            location: format!("line {}", e.line()),
            msg: e.to_string(),
        })?;
        for f in &args.fields {
            if json[f].as_f64().is_none() {
                return Err(Error::Format { path: path.clone(), location: f.clone(), msg: "no such numeric field".into() });
            }
        }
        rows.push((k, json));
    }
    rows.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!("| K | {} |", args.fields.join(" | "));
    println!("|---|{}", "---|".repeat(args.fields.len()));
    for (k, j) in &rows {
        let cells: Vec<String> = args.fields.iter().map(|f| format!("{:.3}", j[f].as_f64().unwrap_or(f64::NAN))).collect();
        println!("| {k} | {} |", cells.join(" | "));
    }
    let charts: Vec<Chart> = args
        .fields
        .iter()
        .map(|f| Chart {
            title: format!("{f} vs K"),
            x_label: "K (actor observation values)".into(),
            series: vec![Series { name: f.clone(), points: rows.iter().map(|(k, j)| (*k, j[f].as_f64().unwrap_or(f64::NAN))).collect() }],
            auto_log_y: false,
        })
        .collect();
    let cols = charts.len().min(3);
    draw_grid(&charts, cols, 360, 240).save_png(&args.out)?;
    println!("wrote {}", args.out.display());
    Ok(())
}
