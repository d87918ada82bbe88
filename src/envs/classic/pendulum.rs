//! Gymnasium's `Pendulum-v1`: swing a torque-limited pendulum up and hold it upright.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::envs::env::{Env, Space, Step};

/// Seed the RNG of a new env uses until the first `reset(Some(seed))`.
const DEFAULT_SEED: u64 = 0;

/// `Pendulum-v1` with gymnasium 1.x dynamics, reward, bounds and time limit.
///
/// - State `(θ, θ̇)`, θ = 0 upright. Observation `[cos θ, sin θ, θ̇]` in
///   `[-1, 1] × [-1, 1] × [-8, 8]`.
/// - Action: torque `u`, Box `[-2, 2]` (clipped again inside `step`, as gymnasium does).
/// - Reward `−(norm(θ)² + 0.1 θ̇² + 0.001 u²)` of the state *before* the step, reported as
///   the terms `angle`, `velocity`, `torque` (each already negative).
/// - Semi-implicit Euler, dt 0.05:
///   `θ̇ ← clip(θ̇ + (3g/(2l) sin θ + 3/(m l²) u) dt, ±8)`, `θ ← θ + θ̇ dt`.
/// - Reset: θ ~ U[−π, π), θ̇ ~ U[−1, 1). Never terminates; truncates at 200 steps.
///
/// Internally f64 (as numpy's float64), observations emitted as f32.
#[derive(Debug, Clone)]
pub struct Pendulum {
    /// Gravity, m/s² (gymnasium's `g`, default 10.0).
    pub g: f64,
    theta: f64,
    theta_dot: f64,
    steps: usize,
    max_steps: Option<usize>,
    rng: ChaCha8Rng,
}

impl Pendulum {
    /// Maximum angular speed, rad/s.
    pub const MAX_SPEED: f64 = 8.0;
    /// Maximum torque, N·m.
    pub const MAX_TORQUE: f64 = 2.0;
    /// Integration step, s.
    pub const DT: f64 = 0.05;
    /// Pole mass, kg.
    pub const M: f64 = 1.0;
    /// Pole length, m.
    pub const L: f64 = 1.0;
    /// Gymnasium's time limit for `Pendulum-v1`.
    pub const MAX_EPISODE_STEPS: usize = 200;
    const TERMS: [&'static str; 3] = ["angle", "velocity", "torque"];

    /// A pendulum with gymnasium's defaults (g = 10, 200-step limit).
    pub fn new() -> Self {
        Pendulum {
            g: 10.0,
            theta: 0.0,
            theta_dot: 0.0,
            steps: 0,
            max_steps: Some(Self::MAX_EPISODE_STEPS),
            rng: ChaCha8Rng::seed_from_u64(DEFAULT_SEED),
        }
    }

    /// Replaces the time limit (`None`: episodes never end).
    pub fn with_max_episode_steps(mut self, limit: Option<usize>) -> Self {
        self.max_steps = limit;
        self
    }

    /// The current state `(θ, θ̇)`, θ not wrapped.
    pub fn state(&self) -> (f64, f64) {
        (self.theta, self.theta_dot)
    }

    /// Puts the pendulum into state `(θ, θ̇)` (for tests and demonstrations); the episode step
    /// counter is left alone.
    pub fn set_state(&mut self, theta: f64, theta_dot: f64) {
        self.theta = theta;
        self.theta_dot = theta_dot;
    }

    fn write_obs(&self, obs: &mut [f32]) {
        obs[0] = self.theta.cos() as f32;
        obs[1] = self.theta.sin() as f32;
        obs[2] = self.theta_dot as f32;
    }
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

/// Wraps an angle into `[−π, π)`, like Python's `((x + π) % 2π) − π`.
fn angle_normalize(x: f64) -> f64 {
    use std::f64::consts::PI;
    (x + PI).rem_euclid(2.0 * PI) - PI
}

impl Env for Pendulum {
    fn save_state(&self) -> crate::Result<Option<Vec<u8>>> {
        crate::envs::state::encode(&(self.theta, self.theta_dot, self.steps, &self.rng)).map(Some)
    }
    fn load_state(&mut self, bytes: &[u8]) -> crate::Result<()> {
        (self.theta, self.theta_dot, self.steps, self.rng) = crate::envs::state::decode(bytes, "Pendulum")?;
        Ok(())
    }
    fn observation_space(&self) -> Space {
        let v = Self::MAX_SPEED as f32;
        Space::Box { low: vec![-1.0, -1.0, -v], high: vec![1.0, 1.0, v] }
    }

    fn action_space(&self) -> Space {
        Space::uniform(1, -Self::MAX_TORQUE as f32, Self::MAX_TORQUE as f32)
    }

    fn reward_terms(&self) -> &[&'static str] {
        &Self::TERMS
    }

    /// `θ → −θ`, `u → −u`: the observation `(cos θ, sin θ, θ̇)` maps to `(cos θ, −sin θ, −θ̇)`
    /// and the torque changes sign; dynamics and reward are unchanged by it.
    fn mirror(&self) -> crate::Result<crate::envs::Mirror> {
        use crate::envs::SignedPerm;
        Ok(crate::envs::Mirror {
            obs: SignedPerm { src: vec![0, 1, 2], sign: vec![1.0, -1.0, -1.0] },
            privileged: None,
            action: SignedPerm { src: vec![0], sign: vec![-1.0] },
        })
    }

    fn max_episode_steps(&self) -> Option<usize> {
        self.max_steps
    }

    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        use std::f64::consts::PI;
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
        }
        self.theta = self.rng.random_range(-PI..PI);
        self.theta_dot = self.rng.random_range(-1.0..1.0);
        self.steps = 0;
        self.write_obs(obs);
    }

    fn step_into(&mut self, action: &[f32], obs: &mut [f32], terms: &mut [f32]) -> Step {
        let max_u = Self::MAX_TORQUE as f32;
        // Gymnasium clips the float32 action, then mixes it with the float64 state. A NaN
        // torque is treated as zero so the state stays finite.
        let u_f32 = action.first().copied().unwrap_or(0.0).clamp(-max_u, max_u);
        let u = if u_f32.is_nan() { 0.0 } else { u_f32 as f64 };
        let (th, thdot) = (self.theta, self.theta_dot);

        // Cost of the state the action is applied in.
        let c_angle = angle_normalize(th).powi(2);
        let c_vel = 0.1 * thdot * thdot;
        let c_torque = 0.001 * u * u;
        let reward = -(c_angle + c_vel + c_torque);

        let (g, m, l, dt) = (self.g, Self::M, Self::L, Self::DT);
        let new_thdot = (thdot + (3.0 * g / (2.0 * l) * th.sin() + 3.0 / (m * l * l) * u) * dt).clamp(-Self::MAX_SPEED, Self::MAX_SPEED);
        self.theta = th + new_thdot * dt;
        self.theta_dot = new_thdot;
        self.steps += 1;

        self.write_obs(obs);
        terms[0] = -c_angle as f32;
        terms[1] = -c_vel as f32;
        terms[2] = -c_torque as f32;
        Step { reward: reward as f32, terminated: false, truncated: self.max_steps.is_some_and(|n| self.steps >= n), failed: false }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::check_env;

    #[test]
    fn pendulum_passes_check_env() {
        check_env(&mut Pendulum::new()).unwrap();
    }

    #[test]
    fn angle_normalize_matches_python_modulo() {
        use std::f64::consts::PI;
        assert!((angle_normalize(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((angle_normalize(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert_eq!(angle_normalize(0.25), 0.25);
        assert!((angle_normalize(PI) + PI).abs() < 1e-12); // π maps to −π
    }

    #[test]
    fn one_step_by_hand() {
        let mut env = Pendulum::new();
        env.reset(Some(3));
        env.set_state(1.0, 0.5);
        let r = env.step(&[1.5]);
        // θ̇' = 0.5 + (15 sin 1 + 3·1.5)·0.05, θ' = 1 + θ̇'·0.05
        let thdot = 0.5 + (15.0 * 1.0f64.sin() + 4.5) * 0.05;
        let th = 1.0 + thdot * 0.05;
        assert_eq!(env.state(), (th, thdot));
        assert_eq!(r.obs, vec![th.cos() as f32, th.sin() as f32, thdot as f32]);
        let cost = 1.0 + 0.1 * 0.25 + 0.001 * 2.25;
        assert_eq!(r.reward, -cost as f32);
        assert_eq!(r.info.terms, vec![-1.0, -0.025, -0.00225f64 as f32]);
        assert!(!r.terminated && !r.truncated);
    }

    #[test]
    fn torque_and_speed_are_clipped() {
        let mut env = Pendulum::new();
        env.reset(Some(0));
        env.set_state(std::f64::consts::FRAC_PI_2, 7.9);
        let r = env.step(&[100.0]);
        // The applied torque is 2, and θ̇ hits the 8 rad/s cap.
        assert_eq!(env.state().1, 8.0);
        let cost = (std::f64::consts::FRAC_PI_2).powi(2) + 0.1 * 7.9 * 7.9 + 0.001 * 4.0;
        assert!((r.reward as f64 + cost).abs() < 1e-5, "{} vs {}", r.reward, -cost);
    }

    #[test]
    fn truncates_at_200_and_never_terminates() {
        let mut env = Pendulum::new();
        env.reset(Some(1));
        for t in 1..=200 {
            let r = env.step(&[0.3]);
            assert!(!r.terminated);
            assert_eq!(r.truncated, t == 200, "step {t}");
        }
    }

    #[test]
    fn reset_distribution_within_bounds() {
        let mut env = Pendulum::new();
        env.reset(Some(9));
        for _ in 0..500 {
            env.reset(None);
            let (th, thd) = env.state();
            assert!((-std::f64::consts::PI..std::f64::consts::PI).contains(&th));
            assert!((-1.0..1.0).contains(&thd));
        }
    }
}
