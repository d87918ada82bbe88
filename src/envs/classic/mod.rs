//! Classic-control references with gymnasium-identical dynamics, rewards, bounds and time
//! limits. They are cheap enough to test the whole training stack in seconds, and their
//! published learning curves tell whether an algorithm works at all.

pub mod cartpole;
pub mod pendulum;

pub use cartpole::CartPole;
pub use pendulum::Pendulum;
