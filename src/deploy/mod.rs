//! Running a trained policy outside the training loop: export of the actor to ONNX with a
//! policy card beside it ([`export`], [`PolicyCard`]), and [`Policy`], the robot-side
//! inference (allocation-free, batch 1) from that ONNX file or from a checkpoint.
//!
//! ```text
//! cargo run --release --example export -- runs/walk/<stamp>/checkpoints/model_<it>.safetensors
//! ```
//! writes `policy.onnx` and `policy.json` beside the run; `tools/sim2sim/` drives them in
//! MuJoCo, and `examples/deploy.rs` is a stand-in for a robot loop (observations on stdin,
//! actions on stdout).

pub mod card;
pub mod onnx;
pub mod policy;
#[cfg(test)]
mod tests;

pub use card::{CARD_FORMAT, CARD_VERSION, CardAction, CardControl, CardEpisode, CardIo, CardObservation, CardRobot, CardSim, PolicyCard};
pub use onnx::{ActorArch, actor_to_onnx, read_actor};
pub use policy::Policy;

use crate::algos::ActorCritic;
use crate::{Error, Result};
use std::path::{Path, PathBuf};

/// Metadata key of the card's JSON inside the ONNX file.
pub const CARD_KEY: &str = "legged_rl.card";

/// Writes `dir/policy.onnx` (the actor of `policy`, with the card also in its metadata) and
/// `dir/policy.json` (the card); returns both paths. The card must describe this actor.
pub fn export(policy: &ActorCritic, card: &PolicyCard, dir: &Path) -> Result<(PathBuf, PathBuf)> {
    card.check_arch(&onnx::actor_arch(policy)?, Path::new("<card>"))?;
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let card_json = serde_json::to_string(card).map_err(|e| Error::invalid("deploy::export", e.to_string()))?;
    let bytes = actor_to_onnx(policy, &[("legged_rl.task", card.task.clone()), (CARD_KEY, card_json)])?;
    let onnx_path = dir.join(&card.onnx);
    std::fs::write(&onnx_path, bytes).map_err(|e| Error::io(&onnx_path, e))?;
    let card_path = dir.join("policy.json");
    card.save(&card_path)?;
    Ok((onnx_path, card_path))
}
