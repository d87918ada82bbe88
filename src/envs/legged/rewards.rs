//! The shared reward terms: each a function of the state [`LeggedCore`] computed once per
//! step, returning its unweighted value. A task writes `weight · value` for each term it
//! lists (the env then multiplies by dt).

use super::{LeggedCore, RewardWeights};
use crate::sim::TerrainMap;
use rapier3d::prelude::Vector;

/// The standard locomotion terms in the order [`LeggedCore::standard_terms`] writes them
/// (the walk task's terms).
pub const STANDARD_TERMS: [&str; 10] = [
    "track_lin_vel_xy_exp",
    "track_ang_vel_z_exp",
    "lin_vel_z_l2",
    "ang_vel_xy_l2",
    "dof_torques_l2",
    "dof_acc_l2",
    "action_rate_l2",
    "feet_air_time",
    "flat_orientation_l2",
    "undesired_contacts",
];

/// The five regularizers [`LeggedCore::extra_regularizers`] writes, in order. With the eight
/// regularizers of [`STANDARD_TERMS`] they make the thirteen of the "Complex Reward"
/// baseline (paper video-to-locomotion-amp.md).
pub const EXTRA_REGULARIZERS: [&str; 5] = ["base_height_l2", "dof_pos_limits", "dof_vel_l2", "feet_slide", "joint_deviation_l1"];

/// [`STANDARD_TERMS`] followed by a task's own terms (`N` = 10 + `extra.len()`), for a
/// task's term list: `const MY_TERMS: [&str; 11] = standard_terms_and(["my_term"]);`.
pub const fn standard_terms_and<const M: usize, const N: usize>(extra: [&'static str; M]) -> [&'static str; N] {
    assert!(N == STANDARD_TERMS.len() + M, "N must be 10 + the number of extra terms");
    let mut out = [""; N];
    let mut i = 0;
    while i < N {
        out[i] = if i < STANDARD_TERMS.len() { STANDARD_TERMS[i] } else { extra[i - STANDARD_TERMS.len()] };
        i += 1;
    }
    out
}

impl<P> LeggedCore<P> {
    /// `weight · value` of the ten [`STANDARD_TERMS`] into `out[..10]`.
    pub fn standard_terms(&self, r: &RewardWeights, out: &mut [f32]) {
        let values = [
            r.track_lin_vel_xy_exp * self.track_lin_vel_xy_exp(r.tracking_sigma),
            r.track_ang_vel_z_exp * self.track_ang_vel_z_exp(r.tracking_sigma),
            r.lin_vel_z_l2 * self.lin_vel.z * self.lin_vel.z,
            r.ang_vel_xy_l2 * (self.ang_vel.x * self.ang_vel.x + self.ang_vel.y * self.ang_vel.y),
            r.dof_torques_l2 * self.dof_torques_l2(),
            r.dof_acc_l2 * self.dof_acc_l2(),
            r.action_rate_l2 * self.action_rate_l2(),
            r.feet_air_time * self.feet_air_time(r.feet_air_time_threshold, r.feet_air_time_turn_threshold),
            r.flat_orientation_l2 * (self.gravity.x * self.gravity.x + self.gravity.y * self.gravity.y),
            r.undesired_contacts * if self.sim.leg_contact() { 1.0 } else { 0.0 },
        ];
        out[..values.len()].copy_from_slice(&values);
    }

    /// `weight · value` of the five [`EXTRA_REGULARIZERS`] into `out[..5]`.
    pub fn extra_regularizers(&self, r: &RewardWeights, out: &mut [f32]) {
        let base = self.sim.base_state().position;
        let target = r.base_height_target.unwrap_or(self.stand_height - self.sim.terrain().height(0.0, 0.0));
        let h = base.z - self.sim.terrain().height(base.x, base.y) - target;
        let q = self.sim.joint_pos();
        let limits: f32 =
            q.iter().zip(&self.sim.robot().joints).map(|(&q, j)| (j.limits[0] - q).max(0.0) + (q - j.limits[1]).max(0.0)).sum();
        let qd2: f32 = self.sim.joint_vel().iter().map(|v| v * v).sum();
        let slide = if r.feet_slide != 0.0 {
            let mut v = vec![Vector::ZERO; self.nf];
            self.sim.feet_vel_world_into(&mut v);
            v.iter().zip(&self.contacts).filter(|(_, c)| **c).map(|(v, _)| v.x.hypot(v.y)).sum::<f32>()
        } else {
            0.0
        };
        let values = [
            r.base_height_l2 * h * h,
            r.dof_pos_limits * limits,
            r.dof_vel_l2 * qd2,
            r.feet_slide * slide,
            r.joint_deviation_l1 * self.joint_deviation_l1(),
        ];
        out[..values.len()].copy_from_slice(&values);
    }

    /// Whether any of the [`EXTRA_REGULARIZERS`] has a non-zero weight.
    pub fn uses_extra_regularizers(r: &RewardWeights) -> bool {
        [r.base_height_l2, r.dof_pos_limits, r.dof_vel_l2, r.feet_slide, r.joint_deviation_l1].iter().any(|w| *w != 0.0)
    }

    /// `exp(−‖cmd_xy − v_xy‖²/σ²)` (base frame).
    pub fn track_lin_vel_xy_exp(&self, sigma: f32) -> f32 {
        self.track_lin_vel_xy_exp_of(self.lin_vel.x, self.lin_vel.y, sigma)
    }

    /// [`Self::track_lin_vel_xy_exp`] of a given planar velocity `(vx, vy)` (base frame, m/s):
    /// a filtered one, say.
    pub fn track_lin_vel_xy_exp_of(&self, vx: f32, vy: f32, sigma: f32) -> f32 {
        let c = self.command;
        let err = (c[0] - vx).powi(2) + (c[1] - vy).powi(2);
        (-err / sigma).exp()
    }

    /// `exp(−(cmd_yaw − ω_z)²/σ²)`.
    pub fn track_ang_vel_z_exp(&self, sigma: f32) -> f32 {
        self.track_ang_vel_z_exp_of(self.ang_vel.z, sigma)
    }

    /// [`Self::track_ang_vel_z_exp`] of a given yaw rate `wz` (rad/s).
    pub fn track_ang_vel_z_exp_of(&self, wz: f32, sigma: f32) -> f32 {
        let err = (self.command[2] - wz).powi(2);
        (-err / sigma).exp()
    }

    /// `Σ |q − q_default|` over the joints, rad.
    pub fn joint_deviation_l1(&self) -> f32 {
        self.sim.joint_pos().iter().zip(&self.default_pose).map(|(a, b)| (a - b).abs()).sum()
    }

    /// `Σ τ²` of the last substep's applied torques, N²·m².
    pub fn dof_torques_l2(&self) -> f32 {
        self.sim.last_torques().iter().map(|t| t * t).sum::<f32>()
    }

    /// `Σ ((q̇ − q̇_prev)/dt)²`.
    pub fn dof_acc_l2(&self) -> f32 {
        let dt = self.policy_dt;
        self.sim.joint_vel().iter().zip(&self.last_qd).map(|(a, b)| ((a - b) / dt).powi(2)).sum::<f32>()
    }

    /// `Σ (a − a_prev)²`.
    pub fn action_rate_l2(&self) -> f32 {
        let prev = &self.history[..self.nj];
        self.action.iter().zip(prev).map(|(x, y)| (x - y) * (x - y)).sum::<f32>()
    }

    /// `Σ_feet (t_air − threshold)` over the feet that touched down this step (s); 0 when the
    /// command asks to stand (planar speed and |yaw rate| both at most 0.1). A turn in place
    /// (planar speed at most 0.1, |yaw rate| above) is paid like walking, since it needs
    /// steps too, but against `turn_threshold`: see [`RewardWeights::feet_air_time_turn_threshold`].
    pub fn feet_air_time(&self, threshold: f32, turn_threshold: f32) -> f32 {
        let c = self.command;
        let planar_still = c[0].hypot(c[1]) <= 0.1;
        if planar_still && c[2].abs() <= 0.1 {
            return 0.0;
        }
        let threshold = if planar_still { turn_threshold } else { threshold };
        (0..self.nf).filter(|&f| self.first_contact[f]).map(|f| self.touchdown_air_time[f] - threshold).sum()
    }

    /// Number of feet that touched down this step within `distance` (m) of a step edge (see
    /// [`near_step_edge`]).
    pub fn feet_step_edge(&self, distance: f32) -> f32 {
        if !self.first_contact.iter().any(|&b| b) {
            return 0.0;
        }
        let t = self.sim.terrain();
        self.feet_pos.iter().zip(&self.first_contact).filter(|(p, first)| **first && near_step_edge(t, p.x, p.y, distance)).count() as f32
    }
}

/// Whether `(x, y)` lies within `distance` (m) of a step edge: a height change of more than
/// 3 cm between the point and one of eight points at that distance around it.
pub fn near_step_edge(t: &TerrainMap, x: f32, y: f32, distance: f32) -> bool {
    let h0 = t.height(x, y);
    let (d, e) = (distance, distance * std::f32::consts::FRAC_1_SQRT_2);
    [(d, 0.0), (-d, 0.0), (0.0, d), (0.0, -d), (e, e), (-e, e), (e, -e), (-e, -e)]
        .iter()
        .any(|&(dx, dy)| (t.height(x + dx, y + dy) - h0).abs() > 0.03)
}
