//! What the robot can sense: IMU-style base velocities and projected gravity (base frame),
//! joint encoders, foot contact forces and states from the narrow phase, feet positions,
//! and terrain heights on a grid around the base (from [`super::terrain::TerrainMap::height`]).
//! Optional uniform noise per sensor, drawn from the sim's seeded stream.

use rand::Rng;
use rapier3d::prelude::*;
use serde::{Deserialize, Serialize};

use super::world::{BaseState, QuadrupedSim};

/// Half-widths of uniform noise added to each reading (0 = exact). Units as the reading.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SensorNoise {
    /// Base linear velocity, m/s.
    pub lin_vel: f32,
    /// Base angular velocity, rad/s.
    pub ang_vel: f32,
    /// Projected gravity (unit vector components).
    pub gravity: f32,
    /// Joint positions, rad.
    pub joint_pos: f32,
    /// Joint velocities, rad/s.
    pub joint_vel: f32,
    /// Terrain heights, m.
    pub height: f32,
}

/// One reading of every sensor. Frames: "base" = the base link frame.
#[derive(Clone, Debug, PartialEq)]
pub struct SensorReadings {
    /// Base linear velocity in the base frame, m/s.
    pub lin_vel: [f32; 3],
    /// Base angular velocity in the base frame, rad/s.
    pub ang_vel: [f32; 3],
    /// Unit gravity direction in the base frame (`[0, 0, −1]` when level).
    pub projected_gravity: [f32; 3],
    /// Joint positions, rad (joint order).
    pub joint_pos: Vec<f32>,
    /// Joint velocities, rad/s.
    pub joint_vel: Vec<f32>,
    /// Normal contact force magnitude per foot, N (leg order).
    pub foot_forces: Vec<f32>,
    /// Foot in contact (force above [`super::SimConfig::contact_threshold`]).
    pub foot_contacts: Vec<bool>,
}

impl QuadrupedSim {
    /// Base state (world frame; velocity of the base link origin).
    pub fn base_state(&self) -> BaseState {
        let b = &self.state.bodies[self.base];
        let pos = b.translation();
        BaseState { position: pos, orientation: *b.rotation(), lin_vel: b.velocity_at_point(pos), ang_vel: b.angvel() }
    }

    /// Base linear velocity in the base frame, m/s.
    pub fn base_lin_vel(&self) -> Vector {
        let s = self.base_state();
        s.orientation.inverse() * s.lin_vel
    }

    /// Base angular velocity in the base frame, rad/s.
    pub fn base_ang_vel(&self) -> Vector {
        let s = self.base_state();
        s.orientation.inverse() * s.ang_vel
    }

    /// Gravity direction (unit) in the base frame.
    pub fn projected_gravity(&self) -> Vector {
        self.state.bodies[self.base].rotation().inverse() * Vector::new(0.0, 0.0, -1.0)
    }

    /// Joint positions, rad (as of the end of the last step).
    pub fn joint_pos(&self) -> &[f32] {
        &self.q
    }

    /// Joint velocities, rad/s.
    pub fn joint_vel(&self) -> &[f32] {
        &self.qd
    }

    /// Normal contact force magnitude per foot, N: the normal impulses of every contact pair of
    /// the foot collider in the last physics step, divided by dt.
    pub fn foot_forces(&self) -> Vec<f32> {
        let mut out = vec![0.0; self.foot_colliders.len()];
        self.foot_forces_into(&mut out);
        out
    }

    /// [`Self::foot_forces`] into `out` ([`QuadrupedSim::num_feet`] entries), no allocation.
    pub fn foot_forces_into(&self, out: &mut [f32]) {
        for (o, &c) in out.iter_mut().zip(&self.foot_colliders) {
            *o = self.collider_force(c);
        }
    }

    fn collider_force(&self, c: ColliderHandle) -> f32 {
        let mut imp = 0.0;
        for pair in self.state.narrow_phase.contact_pairs_with(c) {
            if pair.has_any_active_contact() {
                imp += pair.total_impulse_magnitude();
            }
        }
        imp / self.cfg.dt
    }

    /// Feet in contact (normal force above the threshold).
    pub fn foot_contacts(&self) -> Vec<bool> {
        self.foot_forces().into_iter().map(|f| f > self.cfg.contact_threshold).collect()
    }

    /// Whether any base (trunk) collider touches anything: a termination contact.
    pub fn base_contact(&self) -> bool {
        self.base_colliders.iter().any(|&c| self.collider_force(c) > self.cfg.contact_threshold)
    }

    /// Whether any non-foot collider of a link other than the base touches the ground (thighs,
    /// calves): the "undesired contacts" of legged_gym.
    pub fn leg_contact(&self) -> bool {
        self.bodies.iter().filter(|&&b| b != self.base).any(|&b| {
            self.state.bodies[b]
                .colliders()
                .iter()
                .filter(|c| !self.foot_colliders.contains(c))
                .any(|&c| self.collider_force(c) > self.cfg.contact_threshold)
        })
    }

    /// Foot positions in the world frame, m: centres of the foot colliders (spheres, or sole boxes) as simulated (the Go2
    /// sphere sits 2 mm behind the URDF foot frame).
    pub fn feet_pos_world(&self) -> Vec<Vector> {
        let mut out = vec![Vector::ZERO; self.foot_colliders.len()];
        self.feet_pos_world_into(&mut out);
        out
    }

    /// [`Self::feet_pos_world`] into `out` ([`QuadrupedSim::num_feet`] entries), no allocation.
    pub fn feet_pos_world_into(&self, out: &mut [Vector]) {
        // from the parent body's pose, which is right straight after a reset too (rapier
        // syncs collider positions only during a step)
        for (o, &c) in out.iter_mut().zip(&self.foot_colliders) {
            let col = &self.state.colliders[c];
            *o = match (col.parent(), col.position_wrt_parent()) {
                (Some(b), Some(local)) => self.state.bodies[b].position().transform_point(local.translation),
                _ => col.position().translation,
            };
        }
    }

    /// Foot (collider centre) velocities, world frame, m/s: the velocity of the point of the
    /// foot's parent body where the foot sits.
    pub fn feet_vel_world_into(&self, out: &mut [Vector]) {
        for (o, &c) in out.iter_mut().zip(&self.foot_colliders) {
            let col = &self.state.colliders[c];
            *o = match (col.parent(), col.position_wrt_parent()) {
                (Some(b), Some(local)) => {
                    let body = &self.state.bodies[b];
                    body.velocity_at_point(body.position().transform_point(local.translation))
                }
                _ => Vector::ZERO,
            };
        }
    }

    /// Foot positions in the base frame, m (forward kinematics of the measured joint angles).
    pub fn feet_pos_base(&self) -> Vec<Vector> {
        self.robot.feet_positions(&self.q).into_iter().map(Vector::from_array).collect()
    }

    /// Terrain heights (m, world z) at a grid of points around the base: `nx × ny` points with
    /// spacing `step` (m) centred on the base, the grid aligned with the base yaw; x-major
    /// order (index `i·ny + j`, `i` along the heading). Returned relative to the world, not
    /// the base; subtract the base height for a legged_gym-style scan.
    pub fn height_scan(&self, nx: usize, ny: usize, step: f32) -> Vec<f32> {
        let mut out = vec![0.0; nx * ny];
        self.height_scan_into(nx, ny, step, &mut out);
        out
    }

    /// [`Self::height_scan`] into `out` (`nx·ny` entries), no allocation.
    pub fn height_scan_into(&self, nx: usize, ny: usize, step: f32, out: &mut [f32]) {
        let s = self.base_state();
        let fwd = s.orientation * Vector::X;
        let yaw = fwd.y.atan2(fwd.x);
        let (sy, cy) = yaw.sin_cos();
        for i in 0..nx {
            for j in 0..ny {
                let x = (i as f32 - (nx as f32 - 1.0) / 2.0) * step;
                let y = (j as f32 - (ny as f32 - 1.0) / 2.0) * step;
                let wx = s.position.x + cy * x - sy * y;
                let wy = s.position.y + sy * x + cy * y;
                out[i * ny + j] = self.terrain.height(wx, wy);
            }
        }
    }

    /// Reads every proprioceptive sensor, adding the configured noise (advances the noise
    /// stream only when some noise is non-zero).
    pub fn read_sensors(&mut self) -> SensorReadings {
        let mut r = SensorReadings {
            lin_vel: self.base_lin_vel().to_array(),
            ang_vel: self.base_ang_vel().to_array(),
            projected_gravity: self.projected_gravity().to_array(),
            joint_pos: self.q.clone(),
            joint_vel: self.qd.clone(),
            foot_forces: self.foot_forces(),
            foot_contacts: self.foot_contacts(),
        };
        let n = self.cfg.noise.clone();
        let rng = &mut self.rng;
        let mut add = |v: &mut [f32], a: f32| {
            if a > 0.0 {
                for x in v.iter_mut() {
                    *x += rng.random_range(-a..a);
                }
            }
        };
        add(&mut r.lin_vel, n.lin_vel);
        add(&mut r.ang_vel, n.ang_vel);
        add(&mut r.projected_gravity, n.gravity);
        add(&mut r.joint_pos, n.joint_pos);
        add(&mut r.joint_vel, n.joint_vel);
        r
    }

    /// [`Self::height_scan`] with the configured height noise.
    pub fn read_height_scan(&mut self, nx: usize, ny: usize, step: f32) -> Vec<f32> {
        let mut h = self.height_scan(nx, ny, step);
        let a = self.cfg.noise.height;
        if a > 0.0 {
            for x in h.iter_mut() {
                *x += self.rng.random_range(-a..a);
            }
        }
        h
    }
}
