//! The rapier world of one quadruped: construction from URDF, stepping (PD at the physics
//! rate), reset by restoring a pristine clone, blow-up detection, domain-randomisation hooks.

use std::borrow::Cow;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rapier3d::glamx::DVec3;
use rapier3d::prelude::*;
use rapier3d_urdf::{UrdfLoaderOptions, UrdfMultibodyOptions, UrdfRobot};

use super::actuator::{MotorModel, Pd};
use super::robot::Robot;
use super::terrain::TerrainMap;
use super::{FailReason, JointModel, SimConfig, SimStatus};
use crate::error::{Error, Result};

/// Base (root link) state in the world frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BaseState {
    /// Position of the base link origin, m.
    pub position: Vector,
    /// Orientation (base → world).
    pub orientation: Rotation,
    /// Linear velocity of the base link origin, world frame, m/s.
    pub lin_vel: Vector,
    /// Angular velocity, world frame, rad/s.
    pub ang_vel: Vector,
}

impl BaseState {
    /// At rest at `position` with identity orientation.
    pub fn at(position: Vector) -> Self {
        BaseState { position, orientation: Rotation::IDENTITY, lin_vel: Vector::ZERO, ang_vel: Vector::ZERO }
    }
}

/// Every rapier set that makes up the state; `Clone` gives a snapshot, serde a saved state.
#[derive(Clone, serde::Serialize, serde::Deserialize)]
pub(crate) struct PhysState {
    pub islands: IslandManager,
    pub broad_phase: BroadPhaseBvh,
    pub narrow_phase: NarrowPhase,
    pub bodies: RigidBodySet,
    pub colliders: ColliderSet,
    pub impulse_joints: ImpulseJointSet,
    pub multibody_joints: MultibodyJointSet,
    pub soft_bodies: SoftBodySet,
    pub ccd: CCDSolver,
}

/// What [`QuadrupedSim::save_state`] writes (borrowing the world) and `load_state` reads
/// (owning it).
#[derive(serde::Serialize, serde::Deserialize)]
struct SimSnapshot<'a> {
    state: Cow<'a, PhysState>,
    targets: Cow<'a, [f32]>,
    q: Cow<'a, [f32]>,
    qd: Cow<'a, [f32]>,
    torques: Cow<'a, [f32]>,
    substep_qd: Cow<'a, [f32]>,
    failed: Option<FailReason>,
    time: f64,
    rng: Cow<'a, ChaCha8Rng>,
    seed: u64,
    friction: f32,
    mass_offset: f32,
}

/// A URDF link as inserted: its body and colliders.
type InsertedLink = (RigidBodyHandle, Vec<ColliderHandle>);
/// A URDF joint as inserted: impulse or multibody handle, parent and child bodies.
type InsertedJoint = (Option<ImpulseJointHandle>, Option<MultibodyJointHandle>, RigidBodyHandle, RigidBodyHandle);

/// One actuated joint as the simulator sees it.
#[derive(Clone, Copy, Debug)]
pub(crate) struct SimJoint {
    pub parent: RigidBodyHandle,
    pub child: RigidBodyHandle,
    /// Joint frame in the parent body frame (x = joint axis).
    pub frame1: Pose,
    /// Joint frame in the child body frame.
    pub frame2: Pose,
    pub impulse: Option<ImpulseJointHandle>,
    pub multibody: Option<MultibodyJointHandle>,
}

/// A quadruped in a rapier world. An env owns one; see the module docs of [`crate::sim`].
pub struct QuadrupedSim {
    pub(crate) cfg: SimConfig,
    pub(crate) robot: Robot,
    pub(crate) pd: Pd,
    pipeline: PhysicsPipeline,
    params: IntegrationParameters,
    gravity: Vector,
    pub(crate) state: PhysState,
    pristine: PhysState,
    /// Rapier body per URDF link (tree index), `None` for links the loader dropped.
    pub(crate) link_bodies: Vec<Option<RigidBodyHandle>>,
    pub(crate) bodies: Vec<RigidBodyHandle>,
    pub(crate) base: RigidBodyHandle,
    pub(crate) joints: Vec<SimJoint>,
    /// Foot sphere colliders, leg order.
    pub(crate) foot_colliders: Vec<ColliderHandle>,
    /// Colliders on the base body (termination contacts).
    pub(crate) base_colliders: Vec<ColliderHandle>,
    /// Terrain colliders.
    pub(crate) ground: Vec<ColliderHandle>,
    /// The generated terrain (height queries).
    pub(crate) terrain: TerrainMap,
    base_mprops: MassProperties,
    mass_offset: f32,
    /// Number of actuated joints (from the robot).
    pub(crate) nj: usize,
    pub(crate) targets: Vec<f32>,
    pub(crate) q: Vec<f32>,
    pub(crate) qd: Vec<f32>,
    /// Applied torques of every substep of the last `step`, N·m: `[decimation × nj]` flat.
    pub(crate) torques: Vec<f32>,
    /// Joint velocities at the start of every substep of the last `step`, rad/s, same layout.
    pub(crate) substep_qd: Vec<f32>,
    /// Default pose, joint order (cached from the robot).
    default_q: Vec<f32>,
    /// Scratch for [`Self::step_action`].
    action_targets: Vec<f32>,
    status: SimStatus,
    pub(crate) time: f64,
    pub(crate) rng: ChaCha8Rng,
    seed: u64,
}

const GROUND_GROUP: Group = Group::GROUP_1;
const ROBOT_GROUP: Group = Group::GROUP_2;

impl QuadrupedSim {
    /// Builds the world: loads the URDF, inserts the robot standing in its default pose with
    /// its feet on the ground, and keeps a pristine snapshot. `seed` drives sensor noise.
    pub fn new(cfg: SimConfig, seed: u64) -> Result<Self> {
        let robot = Robot::load(&cfg.robot)?;
        if robot.num_joints() == 0 || robot.feet.is_empty() {
            return Err(Error::Config {
                field: "robot.joints".into(),
                msg: format!("a legged robot needs actuated joints and feet, got {} and {}", robot.num_joints(), robot.feet.len()),
            });
        }
        let nj = robot.num_joints();
        if !(cfg.dt > 0.0) || cfg.decimation == 0 || cfg.solver_iterations == 0 {
            return Err(Error::Config { field: "sim".into(), msg: "dt, decimation and solver_iterations must be > 0".into() });
        }
        let mut state = PhysState {
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            bodies: RigidBodySet::new(),
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints: MultibodyJointSet::new(),
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
        };
        let robot_filter = if cfg.self_collision { GROUND_GROUP | ROBOT_GROUP } else { GROUND_GROUP };
        let terrain = cfg.terrain.build()?;
        let mut ground = Vec::new();
        for c in terrain.colliders() {
            let c = c.friction(cfg.friction).collision_groups(InteractionGroups::new(GROUND_GROUP, ROBOT_GROUP, InteractionTestMode::And));
            ground.push(state.colliders.insert(c));
        }
        let options = UrdfLoaderOptions {
            rigid_body_blueprint: RigidBodyBuilder::dynamic().can_sleep(false),
            collider_blueprint: ColliderBuilder::default().density(0.0).friction(cfg.friction).collision_groups(InteractionGroups::new(
                ROBOT_GROUP,
                robot_filter,
                InteractionTestMode::And,
            )),
            // Fixed joints are already merged (`Robot::physics`): one URDF link is one body.
            squeeze_empty_fixed_links: false,
            // Collision meshes (paths already resolved) become convex hulls.
            mesh_converter: Some(MeshConverter::ConvexHull),
            ..Default::default()
        };
        let mesh_dir = robot.path.parent().map(|p| p.to_path_buf()).unwrap_or_default();
        let phys = &robot.physics;
        let urdf_robot = UrdfRobot::from_robot(&phys.robot, options, &mesh_dir);
        // Body k of the merged model heads tree link `body_links[k]`; joint k is tree joint
        // `body_joints[k]`.
        let link_index: Vec<usize> = urdf_robot.links.iter().map(|l| phys.body_links[l.urdf_link_index]).collect();
        let joint_index: Vec<usize> = urdf_robot.joints.iter().map(|j| phys.body_joints[j.urdf_joint_index]).collect();
        let joint_data: Vec<GenericJoint> = urdf_robot.joints.iter().map(|j| j.joint).collect();
        let (links, rjoints): (Vec<InsertedLink>, Vec<InsertedJoint>) = match cfg.joint_model {
            JointModel::Impulse => {
                let h = urdf_robot.insert_using_impulse_joints(&mut state.bodies, &mut state.colliders, &mut state.impulse_joints);
                (
                    h.links.iter().map(|l| (l.body, l.colliders.iter().map(|c| c.handle).collect())).collect(),
                    h.joints.iter().map(|j| (Some(j.joint), None, j.link1, j.link2)).collect(),
                )
            }
            JointModel::Multibody => {
                let h = urdf_robot.insert_using_multibody_joints(
                    &mut state.bodies,
                    &mut state.colliders,
                    &mut state.multibody_joints,
                    UrdfMultibodyOptions::DISABLE_SELF_CONTACTS,
                );
                (
                    h.links.iter().map(|l| (l.body, l.colliders.iter().map(|c| c.handle).collect())).collect(),
                    h.joints.iter().map(|j| (None, j.joint, j.link1, j.link2)).collect(),
                )
            }
        };
        let mut link_bodies = vec![None; robot.tree.links.len()];
        for (k, &li) in link_index.iter().enumerate() {
            link_bodies[li] = Some(links[k].0);
        }
        let root = robot.tree.order[0];
        let base = link_bodies[root].ok_or_else(|| Error::invalid("QuadrupedSim::new", "the root link has no body"))?;
        let mut joints = Vec::with_capacity(nj);
        for info in &robot.joints {
            let k = joint_index
                .iter()
                .position(|&j| j == info.tree_index)
                .ok_or_else(|| Error::invalid("QuadrupedSim::new", format!("joint `{}` was dropped by the URDF loader", info.name)))?;
            let (imp, mb, parent, child) = rjoints[k];
            joints.push(SimJoint {
                parent,
                child,
                frame1: joint_data[k].local_frame1,
                frame2: joint_data[k].local_frame2,
                impulse: imp,
                multibody: mb,
            });
        }
        // Feet: the sphere (point-like feet) or box (soles) collider nearest the foot frame on
        // the nearest ancestor body of the frame.
        let frames0 = robot.tree.link_frames(&vec![0.0; robot.tree.joints.len()]);
        let mut foot_colliders = vec![ColliderHandle::invalid(); robot.feet.len()];
        for (l, &foot) in robot.feet.iter().enumerate() {
            let mut link = foot;
            while link_bodies[link].is_none() {
                link = robot.tree.joints[robot.tree.parent_joint[link].unwrap_or(0)].parent;
            }
            let body = link_bodies[link].unwrap_or(base);
            let foot_in_body = (frames0[link].rot.inverse() * (frames0[foot].pos - frames0[link].pos)).as_vec3();
            let mut best: Option<(f32, ColliderHandle)> = None;
            for &ch in state.bodies[body].colliders() {
                let c = &state.colliders[ch];
                if c.shape().as_ball().is_some() || c.shape().as_cuboid().is_some() {
                    let local = c.position_wrt_parent().map(|p| p.translation).unwrap_or(Vector::ZERO);
                    let d = (local - foot_in_body).length();
                    if best.is_none_or(|(bd, _)| d < bd) {
                        best = Some((d, ch));
                    }
                }
            }
            foot_colliders[l] = best.map(|b| b.1).ok_or_else(|| Error::Format {
                path: robot.path.clone(),
                location: format!("link `{}`", robot.tree.links[link]),
                msg: format!("foot `{}` needs a sphere or box collision on this link", robot.tree.links[foot]),
            })?;
        }
        let base_colliders = state.bodies[base].colliders().to_vec();
        let bodies: Vec<RigidBodyHandle> = links.iter().map(|l| l.0).collect();
        // Multibody per-DoF extras: armature, passive damping.
        if cfg.joint_model == JointModel::Multibody {
            let link = state.multibody_joints.rigid_body_link(base).copied();
            if let Some(mb) = link.and_then(|l| state.multibody_joints.get_multibody_mut(l.multibody)) {
                for j in &joints {
                    if let Some(l) = state_mb_link(mb, j.child) {
                        let dof = mb.link(l).map(|x| x.assembly_id()).unwrap_or(0);
                        mb.armature_mut()[dof] = cfg.armature;
                        mb.damping_mut()[dof] = cfg.joint_damping;
                    }
                }
            }
        }
        let pd = Pd {
            kp: robot.joints.iter().map(|j| j.kp).collect(),
            kd: robot.joints.iter().map(|j| j.kd).collect(),
            tau_max: robot.joints.iter().map(|j| j.torque_limit).collect(),
        };
        let params = IntegrationParameters {
            dt: cfg.dt,
            num_solver_iterations: cfg.solver_iterations,
            num_internal_pgs_iterations: cfg.pgs_iterations.max(1),
            warmstart_joints: cfg.warmstart_joints,
            contact_recycling: cfg.contact_recycling,
            ..IntegrationParameters::default()
        };
        // The URDF inertial of the base, as the loader attached it (colliders have density 0).
        let base_mprops = match state.bodies[base].mass_properties().additional_local_mprops.as_deref() {
            Some(RigidBodyAdditionalMassProps::MassProps(mp)) => *mp,
            _ => state.bodies[base].mass_properties().local_mprops,
        };
        if !(base_mprops.inv_mass > 0.0) {
            return Err(Error::Format {
                path: robot.path.clone(),
                location: format!("link `{}`", robot.tree.links[root]),
                msg: "the base link needs a positive <inertial> mass".into(),
            });
        }
        let mut sim = QuadrupedSim {
            pd,
            pipeline: PhysicsPipeline::new(),
            params,
            gravity: Vector::new(0.0, 0.0, -9.81),
            pristine: state.clone(),
            state,
            link_bodies,
            bodies,
            base,
            joints,
            foot_colliders,
            base_colliders,
            ground,
            terrain,
            base_mprops,
            mass_offset: 0.0,
            nj,
            targets: vec![0.0; nj],
            q: vec![0.0; nj],
            qd: vec![0.0; nj],
            torques: vec![0.0; cfg.decimation * nj],
            substep_qd: vec![0.0; cfg.decimation * nj],
            default_q: robot.default_pose(),
            action_targets: vec![0.0; nj],
            status: SimStatus::Ok,
            time: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            seed,
            robot,
            cfg,
        };
        sim.setup_motors();
        sim.pristine = sim.state.clone();
        let q0 = sim.default_pose();
        let z = sim.standing_height(&q0);
        sim.reset(BaseState::at(Vector::new(0.0, 0.0, z)), &q0, &vec![0.0; nj]);
        Ok(sim)
    }

    fn setup_motors(&mut self) {
        let implicit = self.cfg.motor_model == MotorModel::ImplicitMotor;
        for (i, j) in self.joints.iter().enumerate() {
            let (kp, kd, tmax) = (self.pd.kp[i], self.pd.kd[i], self.pd.tau_max[i]);
            let setup = |d: &mut GenericJoint| {
                if implicit {
                    d.set_motor_model(JointAxis::AngX, rapier3d::prelude::MotorModel::ForceBased);
                    d.set_motor_max_force(JointAxis::AngX, tmax);
                    d.set_motor_position(JointAxis::AngX, 0.0, kp, kd);
                }
            };
            if let Some(h) = j.impulse
                && let Some(ij) = self.state.impulse_joints.get_mut(h, false)
            {
                setup(&mut ij.data);
            }
            if let Some(h) = j.multibody
                && let Some((mb, l)) = self.state.multibody_joints.get_mut(h)
                && let Some(link) = mb.link_mut(l)
            {
                setup(&mut link.joint.data);
            }
        }
    }

    /// Base height (m) at which the robot in pose `q` touches flat ground at z = terrain(0, 0)
    /// with its lowest foot: a sphere's radius, or a sole box's half height (the box taken
    /// level, as a sole is at a standing pose), below the lowest foot frame.
    pub fn standing_height(&self, q: &[f32]) -> f32 {
        let feet = self.robot.feet_positions(q);
        let r = self.foot_colliders.iter().map(|&c| self.foot_clearance(c)).fold(0.0, f32::max);
        let lowest = feet.iter().map(|f| f[2]).fold(f32::INFINITY, f32::min);
        self.terrain.height(0.0, 0.0) - lowest + r
    }

    /// How far below its centre a foot collider reaches when level: a sphere's radius, a box's
    /// half height, m.
    fn foot_clearance(&self, c: ColliderHandle) -> f32 {
        let shape = self.state.colliders[c].shape();
        shape.as_ball().map(|b| b.radius).or_else(|| shape.as_cuboid().map(|b| b.half_extents.z)).unwrap_or(0.0)
    }

    /// The configuration this sim was built with.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The robot model (joint table, kinematics).
    pub fn robot(&self) -> &Robot {
        &self.robot
    }

    /// Default joint positions, rad.
    pub fn default_pose(&self) -> Vec<f32> {
        self.robot.default_pose()
    }

    /// Number of actuated joints (the length of every joint-indexed slice of this sim).
    pub fn num_joints(&self) -> usize {
        self.nj
    }

    /// Number of feet (the length of every foot-indexed slice).
    pub fn num_feet(&self) -> usize {
        self.foot_colliders.len()
    }

    /// Health of the simulation.
    pub fn status(&self) -> &SimStatus {
        &self.status
    }

    /// Simulated time since the last reset, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Restores the pristine world, then sets the base state and the joint positions (rad) and
    /// velocities (rad/s). Domain-randomisation settings (friction, mass offset) persist.
    /// Targets are set to `q`. `q` and `qd` have [`Self::num_joints`] entries (extra entries
    /// are ignored, missing ones read as 0).
    pub fn reset(&mut self, base: BaseState, q: &[f32], qd: &[f32]) {
        let (q, qd) = (fit(q, self.nj), fit(qd, self.nj));
        let (q, qd) = (&q[..], &qd[..]);
        self.state = self.pristine.clone();
        self.status = SimStatus::Ok;
        self.time = 0.0;
        self.rng = ChaCha8Rng::seed_from_u64(self.seed);
        self.apply_friction(self.cfg.friction);
        self.apply_mass_offset();
        match self.cfg.joint_model {
            JointModel::Impulse => self.set_state_impulse(&base, q, qd),
            JointModel::Multibody => self.set_state_multibody(&base, q, qd),
        }
        self.targets.copy_from_slice(q);
        self.q.copy_from_slice(q);
        self.qd.copy_from_slice(qd);
        self.torques.fill(0.0);
        self.set_motor_targets();
    }

    /// The world's dynamic state as bytes: the rapier sets (bodies, colliders, joints,
    /// contact manifolds with their warm-start impulses, islands, broad phase), PD targets,
    /// joint readings, applied torques, status, time, the noise RNG and the randomized
    /// friction and base mass. A world built from the same [`SimConfig`] and given
    /// [`QuadrupedSim::load_state`] steps on bit for bit like this one (the pristine
    /// snapshot and the robot come from the config).
    pub fn save_state(&self) -> Result<Vec<u8>> {
        let snap = SimSnapshot {
            state: Cow::Borrowed(&self.state),
            targets: Cow::Borrowed(&self.targets),
            q: Cow::Borrowed(&self.q),
            qd: Cow::Borrowed(&self.qd),
            torques: Cow::Borrowed(&self.torques),
            substep_qd: Cow::Borrowed(&self.substep_qd),
            failed: match &self.status {
                SimStatus::Ok => None,
                SimStatus::Failed(r) => Some(r.clone()),
            },
            time: self.time,
            rng: Cow::Borrowed(&self.rng),
            seed: self.seed,
            friction: self.cfg.friction,
            mass_offset: self.mass_offset,
        };
        crate::envs::state::encode(&snap)
    }

    /// Restores [`QuadrupedSim::save_state`]; bytes of another robot (joint count) or
    /// malformed bytes are an error, and `self` is left unchanged then.
    pub fn load_state(&mut self, bytes: &[u8]) -> Result<()> {
        let s: SimSnapshot = crate::envs::state::decode(bytes, "sim")?;
        let (n, per_step) = (self.nj, self.cfg.decimation * self.nj);
        let lens = [s.targets.len(), s.q.len(), s.qd.len()];
        if lens.iter().any(|&l| l != n)
            || s.torques.len() != per_step
            || s.substep_qd.len() != per_step
            || s.state.bodies.len() != self.state.bodies.len()
            || s.state.colliders.len() != self.state.colliders.len()
        {
            return Err(Error::invalid(
                "QuadrupedSim::load_state",
                format!(
                    "the state is of another world ({} bodies, {} colliders, {} joints; this one has {}, {}, {n})",
                    s.state.bodies.len(),
                    s.state.colliders.len(),
                    s.q.len(),
                    self.state.bodies.len(),
                    self.state.colliders.len()
                ),
            ));
        }
        self.state = s.state.into_owned();
        self.targets = s.targets.into_owned();
        self.q = s.q.into_owned();
        self.qd = s.qd.into_owned();
        self.torques = s.torques.into_owned();
        self.substep_qd = s.substep_qd.into_owned();
        self.status = s.failed.map_or(SimStatus::Ok, SimStatus::Failed);
        self.time = s.time;
        self.rng = s.rng.into_owned();
        self.seed = s.seed;
        self.cfg.friction = s.friction;
        self.mass_offset = s.mass_offset;
        Ok(())
    }

    /// Reseeds the noise stream (used by [`Self::reset`] afterwards too).
    pub fn set_seed(&mut self, seed: u64) {
        self.seed = seed;
        self.rng = ChaCha8Rng::seed_from_u64(seed);
    }

    fn set_state_impulse(&mut self, base: &BaseState, q: &[f32], qd: &[f32]) {
        let tree = &self.robot.tree;
        let frames = self.robot.link_frames(q);
        let qd_full = self.robot.tree_positions(qd);
        let bpos = base.position.as_dvec3();
        let brot = base.orientation.as_dquat();
        // Velocities of each link origin (v) and angular velocity (w), world frame.
        let mut v = vec![DVec3::ZERO; tree.links.len()];
        let mut w = vec![DVec3::ZERO; tree.links.len()];
        let mut o = vec![DVec3::ZERO; tree.links.len()];
        let root = tree.order[0];
        v[root] = base.lin_vel.as_dvec3();
        w[root] = base.ang_vel.as_dvec3();
        o[root] = bpos;
        for &l in &tree.order[1..] {
            let j = tree.parent_joint[l].unwrap_or(0);
            let p = tree.joints[j].parent;
            o[l] = bpos + brot * frames[l].pos;
            let axis_w = brot * frames[l].rot * tree.joints[j].axis;
            w[l] = w[p] + axis_w * qd_full[j];
            v[l] = v[p] + w[p].cross(o[l] - o[p]);
        }
        for (l, body) in self.link_bodies.iter().enumerate() {
            let Some(h) = *body else { continue };
            let rb = &mut self.state.bodies[h];
            let pose = Pose::from_parts(o[l].as_vec3(), (brot * frames[l].rot).as_quat().normalize());
            rb.set_position(pose, true);
            let com = pose.transform_point(rb.mass_properties().local_mprops.local_com).as_dvec3();
            rb.set_linvel((v[l] + w[l].cross(com - o[l])).as_vec3(), true);
            rb.set_angvel(w[l].as_vec3(), true);
        }
    }

    fn set_state_multibody(&mut self, base: &BaseState, q: &[f32], qd: &[f32]) {
        let Some(link) = self.state.multibody_joints.rigid_body_link(self.base).copied() else {
            return;
        };
        {
            let rb = &mut self.state.bodies[self.base];
            rb.set_position(Pose::from_parts(base.position, base.orientation), true);
        }
        let Some(mb) = self.state.multibody_joints.get_multibody_mut(link.multibody) else {
            return;
        };
        let mut disp = vec![0.0; mb.ndofs()];
        let mut vel = vec![0.0; mb.ndofs()];
        for (i, j) in self.joints.iter().enumerate() {
            if let Some(l) = state_mb_link(mb, j.child) {
                let dof = mb.link(l).map(|x| x.assembly_id()).unwrap_or(0);
                disp[dof] = q[i];
                vel[dof] = qd[i];
            }
        }
        vel[..3].copy_from_slice(&base.lin_vel.to_array());
        vel[3..6].copy_from_slice(&base.ang_vel.to_array());
        mb.apply_displacements(&disp);
        mb.forward_kinematics(&self.state.bodies, true);
        mb.generalized_velocity_mut().copy_from_slice(&vel);
        mb.update_rigid_bodies(&mut self.state.bodies, true);
    }

    fn set_motor_targets(&mut self) {
        if self.cfg.motor_model != MotorModel::ImplicitMotor {
            return;
        }
        for (i, j) in self.joints.iter().enumerate() {
            let (t, kp, kd) = (self.targets[i], self.pd.kp[i], self.pd.kd[i]);
            if let Some(h) = j.impulse
                && let Some(ij) = self.state.impulse_joints.get_mut(h, false)
            {
                ij.data.set_motor_position(JointAxis::AngX, t, kp, kd);
            }
            if let Some(h) = j.multibody
                && let Some((mb, l)) = self.state.multibody_joints.get_mut(h)
                && let Some(link) = mb.link_mut(l)
            {
                link.joint.data.set_motor_position(JointAxis::AngX, t, kp, kd);
            }
        }
    }

    /// Reads joint positions and velocities from the body poses (both joint models).
    fn read_joints(&mut self) {
        for (i, j) in self.joints.iter().enumerate() {
            let b1 = &self.state.bodies[j.parent];
            let b2 = &self.state.bodies[j.child];
            let r1 = b1.rotation() * j.frame1.rotation;
            let r2 = b2.rotation() * j.frame2.rotation;
            let rel = r1.inverse() * r2;
            let angle = 2.0 * rel.x.atan2(rel.w);
            // Unwrap against the previous value: limits may span more than ±π.
            let prev = self.q[i];
            let mut d = (angle - prev) % std::f32::consts::TAU;
            if d > std::f32::consts::PI {
                d -= std::f32::consts::TAU;
            } else if d < -std::f32::consts::PI {
                d += std::f32::consts::TAU;
            }
            self.q[i] = prev + d;
            let axis = r1 * Vector::X;
            self.qd[i] = axis.dot(b2.angvel() - b1.angvel());
        }
    }

    /// One policy step: targets `q*` (rad, joint order) held for `decimation` physics steps,
    /// each running the PD law then the physics. Records the applied torque of every substep
    /// ([`Self::substep_torques`]). Does nothing once the status is `Failed`.
    /// `targets` has [`Self::num_joints`] entries (missing ones keep their previous target).
    pub fn step(&mut self, targets: &[f32]) -> &SimStatus {
        if self.status != SimStatus::Ok {
            return &self.status;
        }
        let n = targets.len().min(self.nj);
        self.targets[..n].copy_from_slice(&targets[..n]);
        self.set_motor_targets();
        for s in 0..self.cfg.decimation {
            self.read_joints();
            let nj = self.nj;
            let tau = &mut self.torques[s * nj..(s + 1) * nj];
            self.pd.torques(&self.targets, &self.q, &self.qd, tau);
            self.substep_qd[s * nj..(s + 1) * nj].copy_from_slice(&self.qd);
            let tau = &self.torques[s * nj..(s + 1) * nj];
            if self.cfg.motor_model == MotorModel::Explicit {
                for &h in &self.bodies {
                    self.state.bodies[h].reset_torques(false);
                }
                for (i, j) in self.joints.iter().enumerate() {
                    let axis = self.state.bodies[j.parent].rotation() * (j.frame1.rotation * Vector::X);
                    self.state.bodies[j.child].add_torque(axis * tau[i], false);
                    self.state.bodies[j.parent].add_torque(-axis * tau[i], false);
                }
            }
            self.physics_step();
            self.time += self.cfg.dt as f64;
            if let Some(reason) = self.check_health() {
                self.status = SimStatus::Failed(reason);
                return &self.status;
            }
        }
        self.read_joints();
        &self.status
    }

    /// Policy step from a normalised action: `q* = q0 + action_scale·a`.
    pub fn step_action(&mut self, action: &[f32]) -> &SimStatus {
        let q0 = std::mem::take(&mut self.default_q);
        self.step_action_about(&q0, action);
        self.default_q = q0;
        &self.status
    }

    /// Policy step from a normalised action about the joint positions `centre` instead of
    /// the default pose: `q* = centre + action_scale·a` (a reference motion's pose as the
    /// feed-forward, the action a correction).
    pub fn step_action_about(&mut self, centre: &[f32], action: &[f32]) -> &SimStatus {
        let mut t = std::mem::take(&mut self.action_targets);
        t.resize(self.nj, 0.0);
        super::actuator::action_to_targets(centre, action, self.cfg.action_scale, &mut t);
        self.step(&t);
        self.action_targets = t;
        &self.status
    }

    fn physics_step(&mut self) {
        let s = &mut self.state;
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut s.islands,
            &mut s.broad_phase,
            &mut s.narrow_phase,
            &mut s.bodies,
            &mut s.colliders,
            &mut s.impulse_joints,
            &mut s.multibody_joints,
            &mut s.soft_bodies,
            &mut s.ccd,
            &(),
            &(),
        );
    }

    fn check_health(&self) -> Option<FailReason> {
        let q = self.pipeline.quarantine();
        if !q.bodies().is_empty() || !q.colliders().is_empty() {
            return Some(FailReason::Quarantine);
        }
        for &h in &self.bodies {
            let b = &self.state.bodies[h];
            let p = b.translation();
            if !(p.is_finite() && b.linvel().is_finite() && b.angvel().is_finite() && b.rotation().is_finite()) {
                return Some(FailReason::NonFinite);
            }
            let speed = b.linvel().length();
            if speed > self.cfg.max_speed {
                return Some(FailReason::Speed(speed));
            }
            let depth = self.terrain.height(p.x, p.y) - p.z;
            if depth > self.cfg.max_penetration {
                return Some(FailReason::BelowGround(depth));
            }
        }
        None
    }

    /// Applied joint torques of every substep of the last [`Self::step`], N·m: one slice of
    /// [`Self::num_joints`] values (joint order) per substep.
    pub fn substep_torques(&self) -> std::slice::ChunksExact<'_, f32> {
        self.torques.chunks_exact(self.nj)
    }

    /// Applied torques of the last substep of the last step, N·m (zeros after a reset).
    pub fn last_torques(&self) -> &[f32] {
        &self.torques[self.torques.len() - self.nj..]
    }

    /// Joint velocities at the start of every substep of the last step, rad/s: one slice per
    /// substep.
    pub fn substep_joint_vel(&self) -> std::slice::ChunksExact<'_, f32> {
        self.substep_qd.chunks_exact(self.nj)
    }

    /// Largest joint-constraint violation, m: the distance between the two anchors of any
    /// actuated joint (0 for a perfect joint; impulse joints drift a little under load).
    pub fn joint_error(&self) -> f32 {
        let mut e: f32 = 0.0;
        for j in &self.joints {
            let a1 = self.state.bodies[j.parent].position().transform_point(j.frame1.translation);
            let a2 = self.state.bodies[j.child].position().transform_point(j.frame2.translation);
            e = e.max((a1 - a2).length());
        }
        e
    }

    /// Current joint targets, rad.
    pub fn targets(&self) -> &[f32] {
        &self.targets
    }

    // ---- domain randomisation and perturbations ----

    /// Sets the friction coefficient of the ground and the robot (persists across resets).
    pub fn set_friction(&mut self, mu: f32) {
        self.cfg.friction = mu;
        self.apply_friction(mu);
    }

    fn apply_friction(&mut self, mu: f32) {
        for (_, c) in self.state.colliders.iter_mut() {
            c.set_friction(mu);
        }
    }

    /// Adds `dm` kg to the base (trunk) mass, inertia scaled alike (persists across resets).
    pub fn set_base_mass_offset(&mut self, dm: f32) {
        self.mass_offset = dm;
        self.apply_mass_offset();
    }

    fn apply_mass_offset(&mut self) {
        let mut mp = self.base_mprops;
        let m0 = 1.0 / mp.inv_mass;
        let m = (m0 + self.mass_offset).max(0.1 * m0);
        mp.inv_mass = 1.0 / m;
        mp.inv_principal_inertia *= m0 / m;
        self.state.bodies[self.base].set_additional_mass_properties(mp, true);
    }

    /// Sets the base velocity (world frame, m/s and rad/s): an external push.
    pub fn set_base_velocity(&mut self, lin: Vector, ang: Vector) {
        let link = self.state.multibody_joints.rigid_body_link(self.base).copied();
        if let Some(mb) = link.and_then(|l| self.state.multibody_joints.get_multibody_mut(l.multibody)) {
            // the root's free-joint velocities (world frame, linear then angular), the joints'
            // left as they are
            let mut v = mb.generalized_velocity_mut();
            for (k, x) in lin.to_array().into_iter().chain(ang.to_array()).enumerate() {
                v[k] = x;
            }
            mb.update_rigid_bodies(&mut self.state.bodies, true);
            return;
        }
        let b = &mut self.state.bodies[self.base];
        b.set_linvel(lin, true);
        b.set_angvel(ang, true);
    }

    /// The generated terrain: exact surface heights.
    pub fn terrain(&self) -> &TerrainMap {
        &self.terrain
    }

    /// The terrain's colliders (fixed, no parent body).
    pub fn terrain_colliders(&self) -> &[ColliderHandle] {
        &self.ground
    }

    /// Every robot collider with its current world pose (from its body's pose, so it is right
    /// straight after a reset, before rapier syncs collider positions in the next step), the
    /// URDF link (tree index into [`Robot::tree`]) of the body it is attached to, and the leg
    /// (in foot order: FR, FL, RR, RL for the Go2, left and right for the humanoid) that link
    /// belongs to, `None` for the trunk and the arms. For cameras and renderers.
    pub fn robot_colliders(&self) -> impl Iterator<Item = (&Collider, Pose, usize, Option<usize>)> + '_ {
        self.link_bodies.iter().enumerate().filter_map(|(link, b)| b.map(|b| (link, b))).flat_map(move |(link, body)| {
            let leg = self.leg_of_link(link);
            let rb = &self.state.bodies[body];
            rb.colliders().iter().map(move |&h| {
                let c = &self.state.colliders[h];
                let pose = c.position_wrt_parent().map_or(*rb.position(), |local| *rb.position() * *local);
                (c, pose, link, leg)
            })
        })
    }

    /// The terrain's colliders themselves (see [`QuadrupedSim::terrain_colliders`]).
    pub fn ground_colliders(&self) -> impl Iterator<Item = &Collider> + '_ {
        self.ground.iter().map(|&h| &self.state.colliders[h])
    }

    /// The leg `link` belongs to: the foot (in foot order) whose chain from the root passes
    /// through it; `None` for links on no foot's chain (arms) or on several (the trunk).
    fn leg_of_link(&self, link: usize) -> Option<usize> {
        let tree = &self.robot.tree;
        let on_chain = |foot: usize| {
            let mut l = foot;
            for _ in 0..tree.links.len() {
                if l == link {
                    return true;
                }
                let Some(j) = tree.parent_joint[l] else { return false };
                l = tree.joints[j].parent;
            }
            false
        };
        let mut legs = self.robot.feet.iter().enumerate().filter(|&(_, &f)| on_chain(f)).map(|(k, _)| k);
        match (legs.next(), legs.next()) {
            (Some(k), None) => Some(k),
            _ => None,
        }
    }

    /// Total robot mass including the mass offset, kg.
    pub fn total_mass(&self) -> f32 {
        // rapier merges additional mass properties into a body only during a step, so the
        // bodies' `mass()` is not reliable before the first one: use the URDF inertials.
        self.robot.total_mass as f32 + self.mass_offset
    }

    /// Direct access to a robot body, e.g. to inject a fault in a test.
    pub fn base_body_mut(&mut self) -> &mut RigidBody {
        &mut self.state.bodies[self.base]
    }
}

fn state_mb_link(mb: &Multibody, body: RigidBodyHandle) -> Option<usize> {
    mb.links().find(|l| l.rigid_body_handle() == body).map(|l| l.link_id())
}

/// `v` cut or zero-padded to `n` entries.
fn fit(v: &[f32], n: usize) -> Vec<f32> {
    let mut out = vec![0.0; n];
    let k = v.len().min(n);
    out[..k].copy_from_slice(&v[..k]);
    out
}
