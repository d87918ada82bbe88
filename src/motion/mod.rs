//! Reference motions: clips in the AMP motion-file layout ([`clip`]), weighted libraries
//! with the samplers AMP needs ([`library`]), retargeting onto a robot model ([`retarget`]),
//! and hand-designed gaits and keyframe clips ([`gaits`]); the video → motion pipeline: its
//! inputs — 2-D keypoint tracks from DeepLabCut CSVs ([`keypoints`]) and from point trackers'
//! numpy arrays ([`point_tracks`]), depth maps, camera intrinsics and TUM camera trajectories
//! ([`camera_data`]) — lifting to 3-D ([`lift`]), cleaning ([`filter`]), keypoint retargeting
//! ([`retarget::retarget_keypoints`]), the whole chain and its folder layout ([`video`]) and a
//! synthetic casual video to measure it ([`synthetic`]); and DeepLabCut trajectory imitation
//! (behaviours, command schedules, path comparison: [`behaviours`]).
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
//! - Keypoint tracks ([`KeypointTracks`]) are `[T × N]` pixel positions (origin top-left,
//!   pixel centres at whole numbers) with a confidence in `[0, 1]`; a missing point is `NaN`
//!   in `x` and `y` with confidence 0. Depth maps are metres along the optical axis, `NaN`
//!   where there is none; camera poses map the (OpenCV) camera frame to the world.
//! - Reading a keypoint, track-array, depth, intrinsics or trajectory file never panics:
//!   malformed input is [`crate::Error::Format`] naming the file and the line and column,
//!   key, or array at fault (fuzz-tested with random bytes and mutated files).
//! - Sampling uses only the caller's RNG: a seeded RNG gives the same samples.
//! - Clips built here from a robot (retargeted, generated) have `foot_pos` equal to the
//!   robot's forward kinematics of `joint_pos`, and velocities from finite differences.
//!
//! `motion` depends on [`crate::sim`] (robot kinematics) only.

pub mod behaviours;
pub mod camera_data;
pub mod clip;
pub mod filter;
pub mod gaits;
pub mod keypoints;
pub mod library;
pub mod lift;
mod npy;
pub mod point_tracks;
pub mod retarget;
pub mod synthetic;
pub mod video;

#[cfg(test)]
mod camera_data_tests;
#[cfg(test)]
mod keypoints_tests;
#[cfg(test)]
mod tests;

pub use camera_data::{CameraTrajectory, DepthMap, Intrinsics, Pose, PoseLookup};
pub use clip::{Frame, LoopMode, MotionClip, amp_obs_dim, feature_dim};
pub use gaits::{Gait, GaitParams, Scenario, generate, keyframe_clip, manual_library, start_stop};
pub use keypoints::{DlcCoords, KeypointTracks};
pub use library::MotionLibrary;
pub use point_tracks::{TrackLayout, TrackMeta, TrackStyle};
pub use retarget::{RetargetMethod, RetargetReport, load_mocap_go2, retarget_to_robot};
