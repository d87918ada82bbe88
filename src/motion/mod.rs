//! Reference motions: clips in the AMP motion-file layout ([`clip`]), weighted libraries
//! with the samplers AMP needs ([`library`]), retargeting onto a robot model ([`retarget`]),
//! and hand-designed gaits and keyframe clips ([`gaits`]).
//!
//! What the code guarantees:
//! - Every [`Frame`] is `f32`, SI units, radians: base position in the world frame, base
//!   orientation as a unit `x, y, z, w` quaternion with `w ≥ 0` (base → world), joints in
//!   robot order (Go2: FR, FL, RR, RL × hip, thigh, calf), toe positions and all velocities in
//!   the base frame. Shapes: `joint_pos`, `joint_vel` `[J]`; `foot_pos`, `foot_vel` `[3F]`.
//! - The AMP observation of a frame is `J + 3F + 7` wide (43 for the Go2):
//!   `joint_pos | foot_pos | base_lin_vel | base_ang_vel | joint_vel | base z`.
//! - Reading a motion file never panics: malformed input is [`crate::Error::Format`] naming
//!   the file and the key, or the frame and column (both from 0).
//! - Sampling uses only the caller's RNG: a seeded RNG gives the same samples.
//! - Clips built here from a robot (retargeted, generated) have `foot_pos` equal to the
//!   robot's forward kinematics of `joint_pos`, and velocities from finite differences.
//!
//! `motion` depends on [`crate::sim`] (robot kinematics) only.

pub mod clip;
pub mod gaits;
pub mod library;
pub mod retarget;

#[cfg(test)]
mod tests;

pub use clip::{Frame, LoopMode, MotionClip, amp_obs_dim};
pub use gaits::{Gait, GaitParams, Scenario, generate, keyframe_clip, manual_library, start_stop};
pub use library::MotionLibrary;
pub use retarget::{RetargetMethod, RetargetReport, load_mocap_go2, retarget_to_robot};
