//! # legged-rl
//!
//! Train legged robots on an ordinary CPU, in pure Rust: a hand-written tape autodiff
//! ([`nets`]), environments behind one trait ([`envs`]), and the learning algorithms of the
//! locomotion literature ([`algos`]), reference motions for imitation ([`motion`]), pictures
//! of what the robot does ([`viz`]), and export of trained policies for robots and other
//! simulators ([`deploy`]).
//!
//! Guarantees that hold across the crate:
//! - Library code never panics on user input; it returns [`Error`], whose message names the
//!   file, line, field or shape at fault.
//! - Every random stream derives from one seed (ChaCha); the same seed gives the same result
//!   whatever the thread count.
//! - Tensors are row-major; shapes are stated in doc comments as `[rows, cols]` etc.
//! - SI units, radians, world frame Z-up with x forward.
//!
//! See `docs/ARCHITECTURE.md` for the map of the code.

pub mod algos;
pub mod deploy;
pub mod envs;
pub mod error;
pub mod motion;
pub mod nets;
pub mod sim;
pub mod viz;

pub use error::{Error, Result};
pub use nets::{Tape, Tensor, Var};
