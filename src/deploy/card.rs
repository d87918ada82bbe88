//! The policy card: the JSON file beside an exported `policy.onnx` that says everything a
//! program outside this library needs to run the policy — how to build the observation, what
//! the action means, the robot's joints, default pose, PD gains and torque limits, and the
//! control timing. The same card describes every task; `robot`, `control`, `sim` and
//! `episode` are absent for envs that are not robots (classic control).

use super::onnx::{ACTIONS, ActorArch, OBS, STATE_IN, STATE_OUT};
use crate::algos::ActorCritic;
use crate::envs::legged::{LeggedEnv, Task};
use crate::envs::{Env, ObsTerm, Space};
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The `format` string of every card.
pub const CARD_FORMAT: &str = "legged-rl policy card";
/// The card version this library writes and reads.
pub const CARD_VERSION: u32 = 1;

/// See the module docs. Field names are the JSON keys.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PolicyCard {
    pub format: String,
    pub version: u32,
    /// Task name (`walk`, `stairs`, `cartpole`...).
    pub task: String,
    /// The ONNX file, relative to the card.
    pub onnx: String,
    pub io: CardIo,
    pub observation: CardObservation,
    pub action: CardAction,
    pub robot: Option<CardRobot>,
    pub control: Option<CardControl>,
    pub sim: Option<CardSim>,
    pub episode: Option<CardEpisode>,
}

/// Tensor names of the ONNX graph.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardIo {
    /// Input `[batch, observation.dim]`, float32, raw (the graph normalizes).
    pub obs: String,
    /// Output `[batch, action.dim]`: the deterministic action.
    pub actions: String,
    /// Recurrent state input `[batch, state_dim]` (zeros at an episode start), or none.
    pub state_in: Option<String>,
    /// The state to feed back at the next step.
    pub state_out: Option<String>,
    pub state_dim: usize,
}

/// How to build the observation vector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardObservation {
    pub dim: usize,
    /// The assembled vector is clipped to `±clip` before the policy sees it.
    pub clip: f32,
    /// Named slices in order, covering `0..dim` (see [`ObsTerm`]).
    pub terms: Vec<ObsTerm>,
}

/// What the action means.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardAction {
    pub dim: usize,
    /// Actions are clipped to `±clip` first.
    pub clip: f32,
    /// `joint_position_offset`: PD target `q* = default_joint_pos + scale · clip(a)`;
    /// `raw`: the env's action as it is; `discrete_index`: one value, the chosen index.
    pub kind: String,
    pub scale: f32,
}

/// The robot, with everything in joint order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardRobot {
    /// The URDF the policy was trained on (absolute at export).
    pub urdf: PathBuf,
    pub joint_names: Vec<String>,
    pub foot_names: Vec<String>,
    /// rad.
    pub default_joint_pos: Vec<f32>,
    /// PD law `τ = clip(kp·(q* − q) − kd·q̇, ±torque_limits)` at the physics rate; N·m/rad.
    pub kp: Vec<f32>,
    /// N·m·s/rad.
    pub kd: Vec<f32>,
    /// N·m.
    pub torque_limits: Vec<f32>,
    /// Total mass of the URDF's links, kg (without any training-time mass randomization).
    pub mass: f32,
    /// Base height on flat ground in the default pose with the feet resting, m.
    pub spawn_height: f32,
}

/// Control timing.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardControl {
    /// Physics (and PD) step, s.
    pub sim_dt: f32,
    /// Physics steps per policy step.
    pub decimation: usize,
    /// `sim_dt · decimation`, s.
    pub policy_dt: f32,
}

/// Simulation facts a second simulator should copy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardSim {
    /// Friction coefficient of robot and ground (rapier averages the two).
    pub friction: f32,
    /// Normal force above which a foot counts as in contact, N.
    pub contact_threshold: f32,
}

/// The training episode.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CardEpisode {
    pub length_s: f32,
}

impl PolicyCard {
    /// The card of `policy` on any env: its observation terms, action space and the ONNX
    /// tensor names; no robot section.
    pub fn for_env(task: &str, env: &dyn Env, policy: &ActorCritic) -> Result<Self> {
        let arch = super::onnx::actor_arch(policy)?;
        let obs_dim = env.observation_space().dim();
        if obs_dim != policy.obs_dim {
            return Err(Error::invalid(
                "PolicyCard::for_env",
                format!("the env observes {obs_dim} values, the policy reads {}", policy.obs_dim),
            ));
        }
        let action = match env.action_space() {
            Space::Box { low, high } => {
                let clip = high.iter().chain(&low).fold(0.0f32, |m, v| m.max(v.abs()));
                CardAction { dim: low.len(), clip, kind: "raw".into(), scale: 1.0 }
            }
            Space::Discrete(_) => CardAction { dim: 1, clip: f32::MAX, kind: "discrete_index".into(), scale: 1.0 },
        };
        let clip = match env.observation_space() {
            Space::Box { high, .. } => high.iter().fold(0.0f32, |m, v| m.max(v.abs())),
            Space::Discrete(n) => n as f32,
        };
        let card = PolicyCard {
            format: CARD_FORMAT.into(),
            version: CARD_VERSION,
            task: task.into(),
            onnx: "policy.onnx".into(),
            io: io_for(&arch),
            observation: CardObservation {
                dim: obs_dim,
                clip: if clip.is_finite() { clip } else { f32::MAX },
                terms: env.observation_terms(),
            },
            action,
            robot: None,
            control: None,
            sim: None,
            episode: None,
        };
        card.validate(Path::new("<card>"))?;
        Ok(card)
    }

    /// The card of `policy` on a legged task: [`PolicyCard::for_env`] plus the robot, the
    /// timing, friction and episode length of `env`'s config.
    pub fn for_legged<T: Task>(env: &LeggedEnv<T>, policy: &ActorCritic) -> Result<Self> {
        let mut card = Self::for_env(T::NAME, env, policy)?;
        let cfg = env.config();
        let sim = env.sim();
        let robot = sim.robot();
        let urdf = std::fs::canonicalize(&robot.path).unwrap_or_else(|_| robot.path.clone());
        card.action = CardAction {
            dim: robot.num_joints(),
            clip: cfg.clip_actions,
            kind: "joint_position_offset".into(),
            scale: cfg.sim.action_scale,
        };
        card.robot = Some(CardRobot {
            urdf,
            joint_names: robot.joints.iter().map(|j| j.name.clone()).collect(),
            foot_names: cfg.sim.robot.feet.clone(),
            default_joint_pos: robot.default_pose(),
            kp: robot.joints.iter().map(|j| j.kp).collect(),
            kd: robot.joints.iter().map(|j| j.kd).collect(),
            torque_limits: robot.joints.iter().map(|j| j.torque_limit).collect(),
            mass: robot.total_mass as f32,
            spawn_height: env.core().stand_height - sim.terrain().height(0.0, 0.0),
        });
        card.control =
            Some(CardControl { sim_dt: cfg.sim.dt, decimation: cfg.sim.decimation, policy_dt: cfg.sim.dt * cfg.sim.decimation as f32 });
        card.sim = Some(CardSim { friction: cfg.sim.friction, contact_threshold: cfg.sim.contact_threshold });
        card.episode = env.max_episode_steps().map(|n| CardEpisode { length_s: n as f32 * cfg.sim.dt * cfg.sim.decimation as f32 });
        card.validate(Path::new("<card>"))?;
        Ok(card)
    }

    /// Checks the card's internal consistency; errors name `path` and the field at fault.
    pub fn validate(&self, path: &Path) -> Result<()> {
        let bad = |location: String, msg: String| Err(Error::Format { path: path.to_path_buf(), location, msg });
        if self.format != CARD_FORMAT {
            return bad("format".into(), format!("is {:?}, a card says {CARD_FORMAT:?}", self.format));
        }
        if self.version != CARD_VERSION {
            return bad("version".into(), format!("is {}, this library reads version {CARD_VERSION}", self.version));
        }
        let o = &self.observation;
        let mut next = 0;
        for (i, t) in o.terms.iter().enumerate() {
            if t.start != next {
                return bad(format!("observation.terms[{i}].start"), format!("is {}, the previous term ends at {next}", t.start));
            }
            if t.scale.len() != t.len || t.offset.len() != t.len {
                return bad(
                    format!("observation.terms[{i}] ({})", t.name),
                    format!("len {} with {} scales and {} offsets", t.len, t.scale.len(), t.offset.len()),
                );
            }
            next += t.len;
        }
        if next != o.dim {
            return bad("observation.terms".into(), format!("cover {next} values, observation.dim is {}", o.dim));
        }
        if !(o.clip > 0.0) {
            return bad("observation.clip".into(), format!("must be positive, got {}", o.clip));
        }
        if !matches!(self.action.kind.as_str(), "joint_position_offset" | "raw" | "discrete_index") {
            return bad("action.kind".into(), format!("unknown kind {:?}", self.action.kind));
        }
        if self.io.state_in.is_some() != self.io.state_out.is_some() || self.io.state_in.is_some() != (self.io.state_dim > 0) {
            return bad("io".into(), "state_in, state_out and state_dim > 0 go together".into());
        }
        if let Some(r) = &self.robot {
            let n = r.joint_names.len();
            for (field, len) in [
                ("default_joint_pos", r.default_joint_pos.len()),
                ("kp", r.kp.len()),
                ("kd", r.kd.len()),
                ("torque_limits", r.torque_limits.len()),
            ] {
                if len != n {
                    return bad(format!("robot.{field}"), format!("has {len} values for {n} joints"));
                }
            }
            if self.action.kind == "joint_position_offset" && self.action.dim != n {
                return bad("action.dim".into(), format!("is {}, the robot has {n} joints", self.action.dim));
            }
        }
        if let Some(c) = &self.control
            && !(c.sim_dt > 0.0 && c.decimation > 0)
        {
            return bad("control".into(), format!("sim_dt {} and decimation {} must be positive", c.sim_dt, c.decimation));
        }
        Ok(())
    }

    /// Checks that the ONNX actor described by `arch` is the one this card describes.
    pub fn check_arch(&self, arch: &ActorArch, path: &Path) -> Result<()> {
        let bad = |location: &str, msg: String| Err(Error::Format { path: path.to_path_buf(), location: location.into(), msg });
        if arch.obs_dim != self.observation.dim {
            return bad("observation.dim", format!("is {}, the ONNX actor reads {}", self.observation.dim, arch.obs_dim));
        }
        if arch.env_action_dim() != self.action.dim {
            return bad("action.dim", format!("is {}, the ONNX actor writes {}", self.action.dim, arch.env_action_dim()));
        }
        if arch.state_dim() != self.io.state_dim {
            return bad("io.state_dim", format!("is {}, the ONNX actor's state is {}", self.io.state_dim, arch.state_dim()));
        }
        Ok(())
    }

    /// Writes the card as pretty JSON.
    pub fn save(&self, path: &Path) -> Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(|e| Error::invalid("PolicyCard::save", e.to_string()))?;
        std::fs::write(path, text + "\n").map_err(|e| Error::io(path, e))
    }

    /// Reads and validates a card; a JSON error names the line and column, a missing or
    /// mistyped field its name.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_json(&text, path)
    }

    /// [`PolicyCard::load`] from text (reported as coming from `path`).
    pub fn from_json(text: &str, path: &Path) -> Result<Self> {
        let card: PolicyCard = serde_json::from_str(text).map_err(|e| Error::Format {
            path: path.to_path_buf(),
            location: format!("line {}, column {}", e.line(), e.column()),
            msg: e.to_string(),
        })?;
        card.validate(path)?;
        Ok(card)
    }
}

fn io_for(arch: &ActorArch) -> CardIo {
    let s = arch.state_dim();
    CardIo {
        obs: OBS.into(),
        actions: ACTIONS.into(),
        state_in: (s > 0).then(|| STATE_IN.into()),
        state_out: (s > 0).then(|| STATE_OUT.into()),
        state_dim: s,
    }
}
