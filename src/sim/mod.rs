//! Quadruped simulation on rapier3d: a URDF robot ([`Robot`]) with PD actuators
//! ([`actuator`]) on a [`Terrain`], stepped at the physics rate with the policy acting every
//! `decimation` substeps ([`QuadrupedSim`]), and the sensors a locomotion policy reads
//! ([`sensors`]).
//!
//! Conventions: world frame Z-up, x forward; base frame attached to the URDF root link;
//! joints in the order of [`RobotConfig::joints`] (Go2: FR, FL, RR, RL × hip, thigh, calf);
//! SI units, radians. The physics configuration behind the defaults was measured, not guessed:
//! see `docs/physics.md`.
//!
//! Guarantees: loading never panics on a bad URDF (an [`crate::Error`] names the file and the
//! element); a numerical blow-up ends the episode with [`SimStatus::Failed`] instead of a panic;
//! [`QuadrupedSim::reset`] restores a pristine clone of the world, so the same reset state and
//! the same targets give a bit-identical trajectory.

pub mod actuator;
pub mod camera;
pub mod kinematics;
pub mod robot;
pub mod sensors;
pub mod terrain;
pub mod urdf;
pub mod world;

#[cfg(test)]
mod tests;
#[cfg(test)]
mod urdf_tests;

use serde::{Deserialize, Serialize};

pub use actuator::{MotorModel, Pd};
pub use camera::{Camera, DepthDegradation, Hit, HitKind, Scene, depth_image};
pub use robot::{JointInfo, Robot, RobotConfig, RobotMirror};
pub use sensors::{SensorNoise, SensorReadings};
pub use terrain::{Terrain, TerrainGrid, TerrainMap, Tile, TileGeometry, TileKind, TileSpec};
pub use urdf::{MassProps, PhysicsModel};
pub use world::{BaseState, QuadrupedSim};

/// How rapier represents the robot's joints.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum JointModel {
    /// Constraint-based joints between free bodies (PGS): fast, can drift slightly.
    Impulse,
    /// Reduced-coordinate articulation: cannot drift, supports armature, ≈ 5–10× slower.
    Multibody,
}

/// Everything that configures a [`QuadrupedSim`]. Defaults are the measured configuration of
/// `docs/physics.md`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
#[serde(default)]
pub struct SimConfig {
    /// The robot: URDF, joint order, default pose, gains, torque limits.
    pub robot: RobotConfig,
    /// The ground.
    pub terrain: Terrain,
    /// Physics step, s (default 0.005: 200 Hz PD and physics).
    pub dt: f32,
    /// Physics steps per policy step (default 4: a 50 Hz policy at dt 5 ms).
    pub decimation: usize,
    /// Policy action → joint target: `q* = q0 + action_scale·a` (default 0.25).
    pub action_scale: f32,
    /// Joint representation (default [`JointModel::Impulse`]).
    pub joint_model: JointModel,
    /// How the PD law is applied (default [`MotorModel::Explicit`]).
    pub motor_model: MotorModel,
    /// rapier `num_solver_iterations` (its substeps per physics step).
    pub solver_iterations: usize,
    /// rapier `num_internal_pgs_iterations` per solver iteration (default 1).
    pub pgs_iterations: usize,
    /// rapier `warmstart_joints`: warm-start impulse joints from the previous step.
    pub warmstart_joints: bool,
    /// rapier `contact_recycling` (default true).
    pub contact_recycling: bool,
    /// Rotor armature added to every actuated joint, kg·m² (multibody only; default 0.01).
    pub armature: f32,
    /// Passive joint damping, N·m·s/rad (multibody only; rapier's default is 0.1, we use 0).
    pub joint_damping: f32,
    /// Friction coefficient of robot and ground colliders (combined by averaging; default 1.0).
    pub friction: f32,
    /// Let robot links collide with each other (default false: only robot–ground contacts).
    pub self_collision: bool,
    /// Any robot body faster than this (m/s) counts as a blow-up (default 100).
    pub max_speed: f32,
    /// A robot body this far (m) below the terrain surface counts as a blow-up (default 0.2).
    pub max_penetration: f32,
    /// Normal force (N) above which a foot counts as in contact (default 1).
    pub contact_threshold: f32,
    /// Optional sensor noise (default none).
    pub noise: SensorNoise,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            robot: RobotConfig::default(),
            terrain: Terrain::default(),
            dt: 0.005,
            decimation: 4,
            action_scale: 0.25,
            joint_model: JointModel::Impulse,
            motor_model: MotorModel::Explicit,
            solver_iterations: 2,
            pgs_iterations: 1,
            warmstart_joints: false,
            contact_recycling: true,
            armature: 0.01,
            joint_damping: 0.0,
            friction: 1.0,
            self_collision: false,
            max_speed: 100.0,
            max_penetration: 0.2,
            contact_threshold: 1.0,
            noise: SensorNoise::default(),
        }
    }
}

impl SimConfig {
    /// The small humanoid `assets/robots/zbot_like.toml` in its physics configuration:
    /// multibody joints with the servos' armature (0.04 kg·m²) and passive damping
    /// (1.3 N·m·s/rad, between the STS3250's 1.35 and the STS3215's 1.23), one solver
    /// iteration, dt 20 ms × decimation 1 (a 50 Hz policy; the PD law runs at the policy
    /// rate). Impulse joints cannot hold this robot up (its 40–130 g links hang off a 0.95 kg
    /// torso), armature needs the multibody, and with the armature's slow joint dynamics 20 ms
    /// tracks a 2.5 ms reference as closely as 5 ms does: see `docs/physics.md`.
    pub fn zbot_like() -> SimConfig {
        let mut robot: RobotConfig =
            toml::from_str(include_str!("../../assets/robots/zbot_like.toml")).expect("the shipped zbot_like.toml parses (a test checks)");
        robot.urdf = "assets/robots/zbot_like/zbot_like.urdf".into(); // the TOML's path is relative to its folder
        SimConfig {
            robot,
            joint_model: JointModel::Multibody,
            solver_iterations: 1,
            armature: 0.04,
            joint_damping: 1.3,
            dt: 0.02,
            decimation: 1,
            ..SimConfig::default()
        }
    }
}

/// Why a simulation stopped being trustworthy.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub enum FailReason {
    /// A body pose or velocity became NaN or infinite.
    NonFinite,
    /// A body moved faster than [`SimConfig::max_speed`]; the speed in m/s.
    Speed(f32),
    /// A body sank below the terrain by more than [`SimConfig::max_penetration`]; its depth, m.
    BelowGround(f32),
    /// rapier quarantined bodies or colliders (non-finite state) during the last step.
    Quarantine,
}

/// Health of the simulation. Once `Failed`, [`QuadrupedSim::step`] does nothing until
/// [`QuadrupedSim::reset`].
#[derive(Clone, Debug, PartialEq)]
pub enum SimStatus {
    /// Running normally.
    Ok,
    /// The episode must end; the state is not meaningful.
    Failed(FailReason),
}

pub use rapier3d::prelude::{Rotation as Quat, Vector as Vec3};

/// The world up axis, `+z`.
pub fn world_up() -> Vec3 {
    Vec3::Z
}
