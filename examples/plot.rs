//! Draw the training curves of a run: `metrics.csv` → `curves.png` (return, episode length,
//! learning rate, KL, policy std, throughput) and `episode_terms.png` (one chart per reward
//! term), written into the run folder. Training does this by itself at the end; this example
//! redraws them for any run, also one still in progress.
//!
//! ```text
//! cargo run --release --example plot -- runs/walk/<stamp>
//! ```

use clap::Parser;
use legged_rl::Result;
use std::path::PathBuf;

#[derive(Parser)]
struct Args {
    /// The run folder holding `metrics.csv`.
    run_dir: PathBuf,
}

fn main() -> Result<()> {
    let args = Args::parse();
    for p in legged_rl::viz::plot_run(&args.run_dir)? {
        println!("wrote {}", p.display());
    }
    Ok(())
}
