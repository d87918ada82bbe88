//! Joint-space PD actuation: `τ = clip(Kp·(q* − q) − Kd·q̇, ±τmax)`, evaluated at the physics
//! rate (every substep), so the torque actually applied is known at every substep.

use serde::{Deserialize, Serialize};

/// How the PD law reaches the simulator.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum MotorModel {
    /// The PD torque is computed here from the state at the start of the substep and applied
    /// as an explicit joint torque (equal and opposite on child and parent body). What is
    /// reported is exactly what was applied. This is legged_gym's model.
    Explicit,
    /// rapier's implicit joint motor (`MotorModel::ForceBased`, stiffness Kp, damping Kd, max
    /// force = torque limit): a backward-Euler PD solved with the constraints. The reported
    /// torque is the explicit PD formula evaluated at the start of the substep (rapier does not
    /// report multibody motor torques), an approximation of what the solver applied.
    ImplicitMotor,
}

/// Per-joint PD gains and limits, in joint order.
#[derive(Clone, Debug, Default)]
pub struct Pd {
    /// Proportional gains, N·m/rad.
    pub kp: Vec<f32>,
    /// Derivative gains, N·m·s/rad.
    pub kd: Vec<f32>,
    /// Torque limits (symmetric), N·m.
    pub tau_max: Vec<f32>,
}

impl Pd {
    /// Torques for targets `q_star`, positions `q` and velocities `qd` (all rad, rad/s, joint
    /// order) written into `tau` (N·m). Shapes: all slices of length `kp.len()`.
    pub fn torques(&self, q_star: &[f32], q: &[f32], qd: &[f32], tau: &mut [f32]) {
        for i in 0..tau.len() {
            // τ = Kp(q* − q) − Kd q̇, then saturate at the torque limit.
            let t = self.kp[i] * (q_star[i] - q[i]) - self.kd[i] * qd[i];
            tau[i] = t.clamp(-self.tau_max[i], self.tau_max[i]);
        }
    }
}

/// Joint targets from a policy action: `q* = q0 + scale·a`, rad. Shapes: all of one length.
pub fn action_to_targets(default_pose: &[f32], action: &[f32], scale: f32, out: &mut [f32]) {
    for i in 0..out.len() {
        out[i] = default_pose[i] + scale * action[i];
    }
}

/// Mechanical power that is positive (motor doing work), W: `Σ_i max(τ_i·q̇_i, 0)`.
/// The numerator of the mechanical cost of transport `Σ[τ·θ̇]⁺ / (m·g·‖v‖)`.
pub fn positive_power(tau: &[f32], qd: &[f32]) -> f32 {
    tau.iter().zip(qd).map(|(t, w)| (t * w).max(0.0)).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pd_saturates_and_signs() {
        let pd = Pd { kp: vec![25.0; 2], kd: vec![0.5; 2], tau_max: vec![23.7, 45.4] };
        let mut tau = [0.0; 2];
        pd.torques(&[1.0, -5.0], &[0.0, 0.0], &[2.0, 0.0], &mut tau);
        assert!((tau[0] - 23.7).abs() < 1e-6, "25·1 − 0.5·2 = 24 saturates at 23.7, got {}", tau[0]);
        assert!((tau[1] + 45.4).abs() < 1e-6);
        pd.torques(&[0.1, 0.0], &[0.0, 0.0], &[0.0, 1.0], &mut tau);
        assert!((tau[0] - 2.5).abs() < 1e-6 && (tau[1] + 0.5).abs() < 1e-6);
        assert_eq!(positive_power(&[2.0, -1.0], &[1.0, 1.0]), 2.0);
    }
}
