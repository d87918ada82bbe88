//! The ops a [`Tape`](super::Tape) records. Each op is one variant of the tape's `Op` enum;
//! its forward lives in the file of its family, its backward in `backward.rs`.

pub(crate) mod backward;
pub mod conv;
pub mod elementwise;
pub mod linalg;
pub(crate) mod lstm;
pub mod reduce;
pub mod shape;

pub use elementwise::{BinaryKind, UnaryKind};

#[cfg(test)]
mod tests;
