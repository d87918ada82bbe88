//! Per-episode statistics every legged task keeps: mechanical work (for the cost of
//! transport), distance, tracking errors.

/// Per-episode statistics, updated every policy step by [`super::LeggedEnv`].
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeStats {
    /// `∫ Σ_joints [τ·q̇]⁺ dt`, J.
    pub positive_work: f64,
    /// Horizontal path length of the base, m.
    pub distance: f64,
    /// Simulated time, s.
    pub time: f64,
    /// Σ |v_xy − cmd_xy| over policy steps (for the mean tracking error), m/s.
    pub lin_vel_error_sum: f64,
    /// Σ |ω_z − cmd_yaw| over policy steps, rad/s.
    pub yaw_rate_error_sum: f64,
    /// `∫ ‖cmd_xy‖ dt`: the distance the commands asked for, m.
    pub commanded_distance: f64,
    /// Policy steps.
    pub steps: u64,
}

impl EpisodeStats {
    /// Mechanical cost of transport `Σ[τ·q̇]⁺ / (m·g·distance)` (dimensionless), NaN when the
    /// robot did not move.
    pub fn cost_of_transport(&self, mass: f64) -> f64 {
        self.positive_work / (mass * 9.81 * self.distance)
    }
    /// Mean `|v_xy − cmd_xy|` over the episode, m/s (0 before the first step).
    pub fn mean_lin_vel_error(&self) -> f64 {
        self.lin_vel_error_sum / self.steps.max(1) as f64
    }
    /// Mean `|ω_z − cmd_yaw|` over the episode, rad/s.
    pub fn mean_yaw_rate_error(&self) -> f64 {
        self.yaw_rate_error_sum / self.steps.max(1) as f64
    }
}
