//! Draw the training curves of a run: `metrics.csv` → `curves.png` (return, episode length,
//! learning rate, KL, policy std, throughput) and `episode_terms.png` (one chart per reward
//! term), written into the run folder. Training does this by itself at the end; this example
//! redraws them for any run, also one still in progress.
//!
//! ```text
//! cargo run --release --example plot -- runs/walk/<stamp>
//! ```

use clap::Parser;
use std::path::PathBuf;

#[derive(Parser)]
struct Args {
    /// The run folder holding `metrics.csv`.
    run_dir: PathBuf,
}

fn main() -> std::process::ExitCode {
    let args = Args::parse();
    match legged_rl::viz::plot_run(&args.run_dir) {
        Ok(paths) => {
            paths.iter().for_each(|p| println!("wrote {}", p.display()));
            std::process::ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e}");
            std::process::ExitCode::FAILURE
        }
    }
}
