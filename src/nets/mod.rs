//! The numeric core: tensors, a tape autodiff with second-order support, layers, optimizers,
//! distributions, an observation normalizer and safetensors checkpoints.
//!
//! Training code records a forward pass on a [`Tape`], calls [`Tape::backward`] and hands the
//! resulting [`Grads`] to an optimizer. Inference code calls the `infer` methods of the modules,
//! which run on plain tensors with preallocated buffers and record nothing.

pub mod checkpoint;
pub mod module;
pub mod normalizer;
pub mod optim;
pub mod real;
pub mod tensor;

pub use checkpoint::{AnyTensor, Checkpoint};
pub use module::{Grads, Module, Param, ParamId, join};
pub use normalizer::{Normalizer, NormalizerConfig};
pub use optim::{GroupStats, OptimKind, Optimizer, ParamGroup, StepStats};
pub use real::Real;
pub use tensor::Tensor;
