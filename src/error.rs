//! The crate's one error type. Every message names the file, line, field or shape at fault.

use std::path::PathBuf;

/// Every fallible operation in legged-rl returns this error.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Two tensors whose shapes do not fit together. `op` names the operation.
    #[error("shape mismatch in {op}: {lhs:?} vs {rhs:?}")]
    Shape { op: &'static str, lhs: Vec<usize>, rhs: Vec<usize> },

    /// An argument outside its valid range (axis, index, size, hyper-parameter).
    #[error("invalid argument to {op}: {msg}")]
    Invalid { op: &'static str, msg: String },

    /// A feature that exists but is not available for this combination (for example a
    /// second-order gradient through an op that has no differentiable backward).
    #[error("unsupported: {0}")]
    Unsupported(String),

    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },

    /// A file's contents are malformed. `location` is as precise as the format allows
    /// ("line 12", "tensor `actor.0.weight`", "header").
    #[error("{path}: {location}: {msg}")]
    Format { path: PathBuf, location: String, msg: String },

    /// A checkpoint does not match the model it is loaded into; one line per mismatch.
    #[error("{path}: checkpoint does not match the model:\n  {}", .mismatches.join("\n  "))]
    Mismatch { path: PathBuf, mismatches: Vec<String> },

    /// A configuration value is invalid. `field` is the dotted path of the field.
    #[error("config field `{field}`: {msg}")]
    Config { field: String, msg: String },

    /// A non-finite value appeared during training; `origin` says where (observation,
    /// reward, loss, gradient of `name`, parameter `name`).
    #[error("non-finite value in {origin}")]
    NonFinite { origin: String },
}

/// Shorthand for `std::result::Result<T, legged_rl::Error>`.
pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Error::Io { path: path.into(), source }
    }
    pub(crate) fn invalid(op: &'static str, msg: impl Into<String>) -> Self {
        Error::Invalid { op, msg: msg.into() }
    }
    pub(crate) fn shape(op: &'static str, lhs: &[usize], rhs: &[usize]) -> Self {
        Error::Shape { op, lhs: lhs.to_vec(), rhs: rhs.to_vec() }
    }
}
