//! Locomotion tasks on the shared [`crate::envs::legged::LeggedEnv`]: each a
//! [`crate::envs::legged::Task`] with its config, reward terms and evaluation.

pub mod beam;
pub mod box_climb;
pub mod humanoid;
pub mod motion_tracking;
pub mod parkour;
pub mod stairs;
pub mod stand_up;
pub mod walk;

pub use beam::{Beam, BeamConfig, BeamEnv};
pub use box_climb::{BoxClimb, BoxConfig, BoxEnv};
pub use humanoid::{HumanoidConfig, HumanoidEnv, HumanoidWalk};
pub use motion_tracking::{MotionTracking, MotionTrackingConfig, MotionTrackingEnv, TrackingReference};
pub use parkour::{Parkour, ParkourConfig, ParkourEnv};
pub use stairs::{Stairs, StairsConfig, StairsEnv};
pub use stand_up::{StandUp, StandUpConfig, StandUpEnv};
pub use walk::{RewardPreset, Walk, WalkConfig, WalkEnv};
