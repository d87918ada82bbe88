//! A stand-in for a robot's control loop: reads one observation per line on stdin (numbers
//! separated by spaces or commas, as the policy card lays them out), writes the action on
//! stdout, one line per observation. A line `reset` zeroes the recurrent state (episode start).
//!
//! ```text
//! cargo run --release --example deploy -- runs/walk/<stamp>/policy.onnx < observations.txt
//! ```
//! The policy is a `policy.onnx` written by the `export` example, or a training checkpoint
//! (`.safetensors`). A malformed line is an error naming its number, and the loop stops.

use legged_rl::deploy::Policy;
use legged_rl::{Error, Result};
use std::io::{BufRead, Write};

fn run() -> Result<()> {
    let path = std::env::args()
        .nth(1)
        .ok_or_else(|| Error::Config { field: "argument".into(), msg: "usage: deploy POLICY.onnx|CHECKPOINT.safetensors".into() })?;
    let mut policy = Policy::load(&path)?;
    eprintln!("{path}: {} observations → {} actions; one observation per line", policy.obs_dim(), policy.action_dim());
    let (mut obs, mut action) = (Vec::with_capacity(policy.obs_dim()), vec![0.0f32; policy.action_dim()]);
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let mut text = String::new();
    for (n, line) in std::io::stdin().lock().lines().enumerate() {
        let line = line.map_err(|e| Error::Io { path: "<stdin>".into(), source: e })?;
        let bad = |msg: String| Error::Format { path: "<stdin>".into(), location: format!("line {}", n + 1), msg };
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        if line == "reset" {
            policy.reset();
            continue;
        }
        obs.clear();
        for tok in line.split(|c: char| c == ',' || c.is_whitespace()).filter(|t| !t.is_empty()) {
            obs.push(tok.parse::<f32>().map_err(|_| bad(format!("`{tok}` is not a number")))?);
        }
        if obs.len() != policy.obs_dim() {
            return Err(bad(format!("{} values, the policy reads {}", obs.len(), policy.obs_dim())));
        }
        policy.act(&obs, &mut action).map_err(|e| bad(e.to_string()))?;
        text.clear();
        for (i, a) in action.iter().enumerate() {
            use std::fmt::Write as _;
            let _ = write!(text, "{}{a}", if i > 0 { " " } else { "" });
        }
        writeln!(out, "{text}").and_then(|_| out.flush()).map_err(|e| Error::Io { path: "<stdout>".into(), source: e })?;
    }
    Ok(())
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
