//! Gymnasium's `CartPole-v1`: keep a pole balanced on a cart by pushing it left or right.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::envs::env::{Env, Space, Step};

/// Seed the RNG of a new env uses until the first `reset(Some(seed))`.
const DEFAULT_SEED: u64 = 0;

/// `CartPole-v1` with gymnasium 1.x dynamics, reward, bounds and time limit.
///
/// - State `(x, ẋ, θ, θ̇)`; the observation is the state as f32, in
///   `[−4.8, 4.8] × ℝ × [−24°, 24°] × ℝ` (twice the termination thresholds).
/// - Action: `Discrete(2)`; 0 pushes left with 10 N, 1 pushes right
///   ([`CartPole::continuous`]: `Box[−1, 1]`, `10·a` N).
/// - Explicit Euler with τ = 0.02 s on the Barto–Sutton–Anderson equations (gravity 9.8,
///   cart 1.0 kg, pole 0.1 kg, half-length 0.5 m).
/// - Terminates when `|x| > 2.4` or `|θ| > 12°`; reward 1 on every step including the
///   terminating one (0 if stepped again after termination, as gymnasium does). One reward
///   term, `alive`. Truncates at 500 steps.
/// - Reset: every state variable ~ U[−0.05, 0.05).
///
/// Internally f64 (as numpy's float64), observations emitted as f32.
#[derive(Debug, Clone)]
pub struct CartPole {
    state: [f64; 4],
    steps: usize,
    max_steps: Option<usize>,
    /// Set once the episode has terminated; later steps pay no reward.
    done: bool,
    /// Continuous force (`Box[−1, 1]`, force `10·a` N) instead of the two pushes.
    continuous: bool,
    rng: ChaCha8Rng,
}

impl CartPole {
    /// Gravity, m/s².
    pub const GRAVITY: f64 = 9.8;
    /// Cart mass, kg.
    pub const MASS_CART: f64 = 1.0;
    /// Pole mass, kg.
    pub const MASS_POLE: f64 = 0.1;
    /// Half the pole's length, m.
    pub const LENGTH: f64 = 0.5;
    /// Magnitude of the push, N.
    pub const FORCE_MAG: f64 = 10.0;
    /// Integration step, s.
    pub const TAU: f64 = 0.02;
    /// Pole angle beyond which the episode terminates: 12°, in radians.
    pub const THETA_THRESHOLD: f64 = 12.0 * 2.0 * std::f64::consts::PI / 360.0;
    /// Cart position beyond which the episode terminates, m.
    pub const X_THRESHOLD: f64 = 2.4;
    /// Gymnasium's time limit for `CartPole-v1`.
    pub const MAX_EPISODE_STEPS: usize = 500;
    const TERMS: [&'static str; 1] = ["alive"];

    /// A cart-pole with gymnasium's defaults (500-step limit).
    pub fn new() -> Self {
        CartPole {
            state: [0.0; 4],
            steps: 0,
            max_steps: Some(Self::MAX_EPISODE_STEPS),
            done: false,
            continuous: false,
            rng: ChaCha8Rng::seed_from_u64(DEFAULT_SEED),
        }
    }

    /// The same cart-pole with a continuous action `a ∈ Box[−1, 1]` pushing with `10·a` N
    /// (clipped to ±10 N): the variant continuous-control learners (TD-MPC2) run on; dynamics,
    /// reward, terminations and time limit unchanged.
    pub fn continuous() -> Self {
        CartPole { continuous: true, ..Self::new() }
    }

    /// Replaces the time limit (`None`: only termination ends an episode).
    pub fn with_max_episode_steps(mut self, limit: Option<usize>) -> Self {
        self.max_steps = limit;
        self
    }

    /// The current state `[x, ẋ, θ, θ̇]`.
    pub fn state(&self) -> [f64; 4] {
        self.state
    }

    /// Puts the cart-pole into `state` (for tests and demonstrations).
    pub fn set_state(&mut self, state: [f64; 4]) {
        self.state = state;
    }

    fn write_obs(&self, obs: &mut [f32]) {
        for (o, s) in obs.iter_mut().zip(self.state) {
            *o = s as f32;
        }
    }
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for CartPole {
    fn save_state(&self) -> crate::Result<Option<Vec<u8>>> {
        crate::envs::state::encode(&(self.state, self.steps, self.done, &self.rng)).map(Some)
    }
    fn load_state(&mut self, bytes: &[u8]) -> crate::Result<()> {
        (self.state, self.steps, self.done, self.rng) = crate::envs::state::decode(bytes, "CartPole")?;
        Ok(())
    }
    fn observation_space(&self) -> Space {
        let x = (Self::X_THRESHOLD * 2.0) as f32;
        let th = (Self::THETA_THRESHOLD * 2.0) as f32;
        let inf = f32::INFINITY;
        Space::Box { low: vec![-x, -inf, -th, -inf], high: vec![x, inf, th, inf] }
    }

    fn action_space(&self) -> Space {
        if self.continuous { Space::uniform(1, -1.0, 1.0) } else { Space::Discrete(2) }
    }

    fn reward_terms(&self) -> &[&'static str] {
        &Self::TERMS
    }

    fn max_episode_steps(&self) -> Option<usize> {
        self.max_steps
    }

    fn reset_into(&mut self, seed: Option<u64>, obs: &mut [f32]) {
        if let Some(s) = seed {
            self.rng = ChaCha8Rng::seed_from_u64(s);
        }
        for v in &mut self.state {
            *v = self.rng.random_range(-0.05..0.05);
        }
        self.steps = 0;
        self.done = false;
        self.write_obs(obs);
    }

    fn step_into(&mut self, action: &[f32], obs: &mut [f32], terms: &mut [f32]) -> Step {
        // Discrete: action 1 pushes right; anything else (0, or an invalid value) pushes left.
        // Continuous: 10·a N, a clipped to [−1, 1] (a non-finite a pushes with 0 N).
        let force = match (self.continuous, action.first()) {
            (true, Some(&a)) if a.is_finite() => Self::FORCE_MAG * (a as f64).clamp(-1.0, 1.0),
            (true, _) => 0.0,
            (false, Some(&1.0)) => Self::FORCE_MAG,
            (false, _) => -Self::FORCE_MAG,
        };
        let [mut x, mut x_dot, mut theta, mut theta_dot] = self.state;
        let total_mass = Self::MASS_POLE + Self::MASS_CART;
        let polemass_length = Self::MASS_POLE * Self::LENGTH;
        let (sin, cos) = theta.sin_cos();

        let temp = (force + polemass_length * theta_dot * theta_dot * sin) / total_mass;
        let theta_acc = (Self::GRAVITY * sin - cos * temp) / (Self::LENGTH * (4.0 / 3.0 - Self::MASS_POLE * cos * cos / total_mass));
        let x_acc = temp - polemass_length * theta_acc * cos / total_mass;

        // Explicit Euler: positions advance with the old velocities.
        x += Self::TAU * x_dot;
        x_dot += Self::TAU * x_acc;
        theta += Self::TAU * theta_dot;
        theta_dot += Self::TAU * theta_acc;
        self.state = [x, x_dot, theta, theta_dot];
        self.steps += 1;

        // Written as gymnasium writes it (a NaN state does not terminate here; a VecEnv
        // catches it as a failure).
        #[allow(clippy::manual_range_contains)]
        let terminated = x < -Self::X_THRESHOLD || x > Self::X_THRESHOLD || theta < -Self::THETA_THRESHOLD || theta > Self::THETA_THRESHOLD;
        let reward = if self.done { 0.0 } else { 1.0 };
        self.done |= terminated;

        self.write_obs(obs);
        terms[0] = reward;
        Step { reward, terminated, truncated: self.max_steps.is_some_and(|n| self.steps >= n), failed: false }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::envs::check_env;

    #[test]
    fn cartpole_passes_check_env() {
        check_env(&mut CartPole::new()).unwrap();
    }

    /// The continuous variant passes the checker; ±1 equals the discrete pushes, 0.5 half of
    /// one, a non-finite action no push.
    #[test]
    fn continuous_force_matches_the_discrete_pushes() {
        check_env(&mut CartPole::continuous()).unwrap();
        let after = |mut env: CartPole, a: f32| {
            env.reset(Some(0));
            env.set_state([0.0; 4]);
            env.step(&[a]);
            env.state()
        };
        assert_eq!(after(CartPole::continuous(), 1.0), after(CartPole::new(), 1.0));
        assert_eq!(after(CartPole::continuous(), -3.0), after(CartPole::new(), 0.0));
        let half = after(CartPole::continuous(), 0.5)[1];
        assert!((half - 0.5 * after(CartPole::continuous(), 1.0)[1]).abs() < 1e-12);
        assert_eq!(after(CartPole::continuous(), f32::NAN), [0.0; 4]);
    }

    #[test]
    fn threshold_is_twelve_degrees() {
        assert!((CartPole::THETA_THRESHOLD - 0.20943951023931953).abs() < 1e-15);
    }

    #[test]
    fn one_step_by_hand() {
        let mut env = CartPole::new();
        env.reset(Some(0));
        env.set_state([0.01, -0.02, 0.03, 0.04]);
        let r = env.step(&[1.0]);
        // temp = (10 + 0.05·0.04²·sin 0.03)/1.1
        let (s, c) = 0.03f64.sin_cos();
        let temp = (10.0 + 0.05 * 0.0016 * s) / 1.1;
        let th_acc = (9.8 * s - c * temp) / (0.5 * (4.0 / 3.0 - 0.1 * c * c / 1.1));
        let x_acc = temp - 0.05 * th_acc * c / 1.1;
        let want = [0.01 + 0.02 * -0.02, -0.02 + 0.02 * x_acc, 0.03 + 0.02 * 0.04, 0.04 + 0.02 * th_acc];
        assert_eq!(env.state(), want);
        assert_eq!(r.obs, want.map(|v| v as f32).to_vec());
        assert_eq!((r.reward, r.terminated, r.truncated), (1.0, false, false));
        assert_eq!(r.info.terms, vec![1.0]);
        // Pushing left gives the opposite cart acceleration sign from rest.
        env.set_state([0.0; 4]);
        env.step(&[0.0]);
        assert!(env.state()[1] < 0.0);
    }

    #[test]
    fn terminates_past_threshold_with_reward_one_then_zero() {
        let mut env = CartPole::new();
        env.reset(Some(0));
        env.set_state([2.399, 1.0, 0.0, 0.0]);
        let r = env.step(&[1.0]);
        assert!(r.terminated && !r.truncated);
        assert_eq!(r.reward, 1.0);
        let r = env.step(&[1.0]);
        assert_eq!(r.reward, 0.0);
        assert_eq!(r.info.terms, vec![0.0]);
    }

    #[test]
    fn truncates_at_500() {
        // Keep the pole up by pushing towards the side it leans to.
        let mut env = CartPole::new();
        let mut obs = env.reset(Some(5));
        for t in 1..=500 {
            let a = if obs[2] + 0.5 * obs[3] > 0.0 { 1.0 } else { 0.0 };
            let r = env.step(&[a]);
            obs = r.obs;
            assert!(!r.terminated, "fell at step {t}");
            assert_eq!(r.truncated, t == 500, "step {t}");
        }
    }

    #[test]
    fn reset_within_005() {
        let mut env = CartPole::new();
        let obs = env.reset(Some(2));
        assert!(obs.iter().all(|v| v.abs() < 0.05));
        assert_ne!(env.reset(None), obs);
        assert_eq!(env.reset(Some(2)), obs);
    }
}
