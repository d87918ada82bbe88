//! The numeric core: tensors, a tape autodiff with second-order support, layers, optimizers,
//! distributions, an observation normalizer and safetensors checkpoints.
//!
//! Training code records a forward pass on a [`Tape`], calls [`Tape::backward`] and hands the
//! resulting [`Grads`] to an optimizer. Inference code calls the `infer` methods of the modules,
//! which run on plain tensors with preallocated buffers and record nothing.

pub mod gradcheck;
pub mod module;
pub mod real;
pub mod tensor;

pub use module::{Grads, Module, Param, ParamId, join};
pub use real::Real;
pub use tensor::Tensor;
pub mod ops;
pub mod tape;
pub use tape::{Tape, Var};
pub mod init;
pub mod linear;
pub mod mlp;
pub mod norm;
pub use linear::{Activation, Linear};
pub use mlp::{Mlp, MlpConfig, MlpScratch};
pub use norm::LayerNorm;
pub mod conv;
pub mod rnn;
pub use rnn::{Rnn, RnnKind, RnnLayer, RnnScratch};
pub use conv::{Conv1d, Conv1dEncoder, Conv1dEncoderConfig, Conv2d, ConvEncoder, ConvEncoderConfig};
