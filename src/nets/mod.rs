//! The numeric core: tensors, a tape autodiff with second-order support, layers, optimizers,
//! distributions, an observation normalizer and safetensors checkpoints.
//!
//! Training code records a forward pass on a [`Tape`], calls [`Tape::backward`] and hands the
//! resulting [`Grads`] to an [`Optimizer`]. Inference code calls the `infer` methods of the
//! modules, which run on plain tensors with preallocated buffers and record nothing.

pub mod checkpoint;
pub mod conv;
pub mod dist;
pub mod gradcheck;
pub mod init;
pub mod linear;
pub mod mlp;
pub mod module;
pub mod norm;
pub mod normalizer;
pub mod ops;
pub mod optim;
#[doc(hidden)]
pub mod pool;
pub mod real;
pub mod rnn;
pub mod tape;
pub mod tensor;

pub use checkpoint::{AnyTensor, Checkpoint};
pub use conv::{Conv1d, Conv1dEncoder, Conv1dEncoderConfig, Conv2d, ConvEncoder, ConvEncoderConfig, ImageFront, ImageInput};
pub use dist::Gaussian;
pub use linear::{Activation, Linear};
pub use mlp::{Mlp, MlpConfig, MlpScratch};
pub use module::{Grads, Module, Param, ParamId, join};
pub use norm::LayerNorm;
pub use normalizer::{Normalizer, NormalizerConfig};
pub use optim::{GroupStats, OptimKind, Optimizer, ParamGroup, StepStats};
pub use real::Real;
pub use rnn::{Rnn, RnnKind, RnnLayer, RnnScratch};
pub use tape::{Tape, Var};
pub use tensor::Tensor;
