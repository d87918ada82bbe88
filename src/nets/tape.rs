//! An arena tape for reverse-mode automatic differentiation.
//!
//! Every op appends one node holding its output value and an `Op` (the enum of every operation) that names its inputs.
//! [`Tape::backward`] walks the nodes in reverse with each op's numeric backward (fused
//! kernels, nothing recorded). [`Tape::grad_graph`] instead records the backward pass as new
//! nodes made of differentiable ops, so that a loss built from a gradient (AMP's gradient
//! penalty `‖∇ₓD(x)‖²`) can itself be differentiated.
//!
//! Gradients accumulate with `+=` where a value fans out to several consumers.

use super::module::{Grads, Param, ParamId};
use super::ops::conv::ConvGeom;
use super::ops::elementwise::{BinaryKind, UnaryKind};
use super::real::Real;
use super::tensor::Tensor;
use crate::{Error, Result};
use std::collections::HashMap;

/// A handle to a value recorded on a [`Tape`]. Only meaningful for the tape that made it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Var(pub(crate) usize);

impl Var {
    pub fn index(self) -> usize {
        self.0
    }
}

/// One recorded operation: its inputs (as [`Var`]s) and whatever the backward pass needs
/// beyond the input and output values.
#[derive(Clone, Debug)]
pub(crate) enum Op<T> {
    /// A constant, a leaf or a parameter.
    Leaf,
    /// `op(a)·op(b)`, both 2-D (`a` may have leading axes folded into rows when not transposed).
    MatMul { a: Var, b: Var, ta: bool, tb: bool },
    /// `x·Wᵀ + b` with `x [.., in]`, `W [out, in]`, `b [out]` (fused bias).
    Linear { x: Var, w: Var, b: Option<Var> },
    /// Element-wise binary op with numpy broadcasting.
    Binary { kind: BinaryKind, a: Var, b: Var },
    /// Element-wise unary op.
    Unary { kind: UnaryKind<T>, a: Var },
    /// `clamp(a, lo, hi)`; the gradient passes where `lo ≤ a ≤ hi`.
    Clamp { a: Var, lo: T, hi: T },
    /// `mask ? a : b` with a constant mask of the output's shape.
    Select { mask: Vec<bool>, a: Var, b: Var },
    /// Sum of every element, shape `[1]`.
    SumAll { a: Var },
    /// Sum over one axis; the output drops that axis unless `keepdim`.
    SumAxis { a: Var, axis: usize },
    /// Sums `a` down to a smaller broadcast-compatible shape (the adjoint of broadcasting).
    SumTo { a: Var },
    /// Repeats `a` to a larger broadcast-compatible shape.
    BroadcastTo { a: Var },
    /// Softmax over the last axis (output kept for the backward).
    Softmax { a: Var },
    /// Log-softmax over the last axis.
    LogSoftmax { a: Var },
    /// Same data, new shape.
    Reshape { a: Var },
    /// 2-D transpose.
    Transpose { a: Var },
    /// Concatenation along `axis`.
    Concat { parts: Vec<Var>, axis: usize },
    /// `a[.., start..end, ..]` along `axis`.
    Slice { a: Var, axis: usize, start: usize },
    /// Rows `idx` of the `[rows, cols]` view of `a` (gather along axis 0).
    IndexRows { a: Var, idx: Vec<usize> },
    /// Per-row element `a[r, idx[r]]` of a 2-D `a`, output `[rows, 1]`.
    GatherCols { a: Var, idx: Vec<usize> },
    /// The fused LSTM cell ([`Tape::lstm_cell`]): output `[B, 2n] = [h' | c']`.
    LstmCell { gi: Var, gh: Var, c: Var, saved: super::ops::lstm::LstmSaved<T> },
    /// LayerNorm over the last axis with per-row mean and 1/σ kept for the backward.
    LayerNorm { x: Var, gamma: Var, beta: Var, mean: Vec<T>, rstd: Vec<T> },
    /// 2-D convolution, `x [N, C, H, W]`, `w [O, C, kh, kw]`, `b [O]`.
    Conv2d { x: Var, w: Var, b: Option<Var>, g: ConvGeom },
    /// Max pooling; `argmax` holds the input index chosen for each output element.
    MaxPool2d { x: Var, argmax: Vec<usize> },
    /// Average pooling over `k×k` windows with stride `s` (no padding).
    AvgPool2d { x: Var, k: usize, s: usize },
}

pub(crate) struct Node<T> {
    pub(crate) value: Tensor<T>,
    pub(crate) op: Op<T>,
    /// True when some leaf or parameter upstream asks for a gradient.
    pub(crate) needs_grad: bool,
    pub(crate) param: Option<ParamId>,
    pub(crate) is_leaf: bool,
}

/// The arena. Build a forward pass with its op methods, then call [`Tape::backward`].
/// [`Tape::clear`] empties it for the next iteration.
pub struct Tape<T> {
    pub(crate) nodes: Vec<Node<T>>,
    params: HashMap<ParamId, Var>,
}

impl<T: Real> Default for Tape<T> {
    fn default() -> Self {
        Self::new()
    }
}

impl<T: Real> Tape<T> {
    pub fn new() -> Self {
        Tape { nodes: Vec::new(), params: HashMap::new() }
    }
    /// Forgets every recorded node.
    pub fn clear(&mut self) {
        // the buffers go back to this thread's pool for the next iteration's ops
        for node in self.nodes.drain(..) {
            super::pool::give(node.value.into_data());
            if let Op::LstmCell { saved, .. } = node.op {
                super::pool::give(saved.acts);
                super::pool::give(saved.tanh_c);
            }
        }
        self.params.clear();
    }
    pub fn len(&self) -> usize {
        self.nodes.len()
    }
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }
    /// A value that gets no gradient.
    pub fn constant(&mut self, t: Tensor<T>) -> Var {
        self.push_node(t, Op::Leaf, false, None, false)
    }
    /// A value whose gradient [`Tape::backward`] reports (read it with [`Grads::leaf_index`]).
    pub fn leaf(&mut self, t: Tensor<T>) -> Var {
        self.push_node(t, Op::Leaf, true, None, true)
    }
    /// A module parameter. Using the same [`Param`] twice on one tape returns the same
    /// [`Var`], so its gradient accumulates over every use (recurrent nets).
    pub fn param(&mut self, p: &Param<T>) -> Var {
        if let Some(&v) = self.params.get(&p.id()) {
            return v;
        }
        let v = self.push_node(p.value.pooled_copy(), Op::Leaf, true, Some(p.id()), false);
        self.params.insert(p.id(), v);
        v
    }
    pub fn value(&self, v: Var) -> &Tensor<T> {
        &self.nodes[v.0].value
    }
    pub fn shape(&self, v: Var) -> &[usize] {
        self.nodes[v.0].value.shape()
    }
    pub(crate) fn needs(&self, v: Var) -> bool {
        self.nodes[v.0].needs_grad
    }
    fn push_node(&mut self, value: Tensor<T>, op: Op<T>, needs_grad: bool, param: Option<ParamId>, is_leaf: bool) -> Var {
        self.nodes.push(Node { value, op, needs_grad, param, is_leaf });
        Var(self.nodes.len() - 1)
    }
    /// Records an op node; it needs a gradient when any of `inputs` does.
    pub(crate) fn push(&mut self, value: Tensor<T>, op: Op<T>, inputs: &[Var]) -> Var {
        let needs = inputs.iter().any(|&v| self.nodes[v.0].needs_grad);
        self.push_node(value, op, needs, None, false)
    }

    /// Gradients of the one-element `loss` with respect to every parameter and leaf it
    /// depends on. The tape is left as it was, so `backward` may run again (same result).
    pub fn backward(&self, loss: Var) -> Result<Grads<T>> {
        let n = self.nodes[loss.0].value.len();
        if n != 1 {
            return Err(Error::invalid("backward", format!("loss must have one element, has shape {:?}", self.shape(loss))));
        }
        let seed = Tensor::full(self.shape(loss), T::ONE);
        self.backward_with(loss, seed)
    }

    /// Vector–Jacobian product: gradients of `Σ seed ⊙ out` (seed of `out`'s shape).
    pub fn backward_with(&self, out: Var, seed: Tensor<T>) -> Result<Grads<T>> {
        if seed.shape() != self.shape(out) {
            return Err(Error::shape("backward_with (seed vs output)", seed.shape(), self.shape(out)));
        }
        let mut grads: Vec<Option<Tensor<T>>> = (0..=out.0).map(|_| None).collect();
        grads[out.0] = Some(seed);
        let mut result = Grads::default();
        for i in (0..=out.0).rev() {
            let Some(g) = grads[i].take() else { continue };
            let node = &self.nodes[i];
            if !node.needs_grad {
                super::pool::give(g.into_data());
                continue;
            }
            if let Op::Leaf = node.op {
                if let Some(pid) = node.param {
                    result.params.insert(pid, g);
                } else if node.is_leaf {
                    result.leaves.insert(i, g);
                }
                continue;
            }
            super::ops::backward::numeric(self, Var(i), g, &mut grads)?;
        }
        Ok(result)
    }

    /// Records the gradient of the one-element `y` with respect to each of `wrt` as new
    /// differentiable nodes (PyTorch's `create_graph=True`). Each returned Var has the shape
    /// of the matching `wrt`; a `wrt` that `y` does not depend on gets zeros.
    ///
    /// Errors with [`Error::Unsupported`] if the path from `wrt` to `y` crosses an op without
    /// a differentiable backward (LayerNorm, convolutions, pooling).
    pub fn grad_graph(&mut self, y: Var, wrt: &[Var]) -> Result<Vec<Var>> {
        if self.nodes[y.0].value.len() != 1 {
            return Err(Error::invalid("grad_graph", format!("output must have one element, has shape {:?}", self.shape(y))));
        }
        // Only nodes that lie on a path from some `wrt` to `y` need a gradient.
        let mut reach = vec![false; y.0 + 1];
        for w in wrt {
            if w.0 <= y.0 {
                reach[w.0] = true;
            }
        }
        for i in 0..=y.0 {
            if !reach[i] && super::ops::backward::inputs(&self.nodes[i].op).iter().any(|v| reach[v.0]) {
                reach[i] = true;
            }
        }
        let mut grads: Vec<Option<Var>> = vec![None; y.0 + 1];
        grads[y.0] = Some(self.constant(Tensor::full(self.shape(y), T::ONE)));
        for i in (0..=y.0).rev() {
            if !reach[i] {
                continue;
            }
            let Some(g) = grads[i] else { continue };
            if let Op::Leaf = self.nodes[i].op {
                continue;
            }
            super::ops::backward::symbolic(self, Var(i), g, &reach, &mut grads)?;
        }
        Ok(wrt
            .iter()
            .map(|&w| match grads.get(w.0).copied().flatten() {
                Some(g) => g,
                None => {
                    let s = self.shape(w).to_vec();
                    self.constant(Tensor::zeros(&s))
                }
            })
            .collect())
    }
}

/// Adds `g` into slot `v` of a numeric gradient table (moves it in when the slot is empty).
pub(crate) fn accumulate<T: Real>(grads: &mut [Option<Tensor<T>>], v: Var, g: Tensor<T>) {
    match &mut grads[v.0] {
        Some(e) => {
            debug_assert_eq!(e.shape(), g.shape());
            super::real::add_assign(e.data_mut(), g.data());
            super::pool::give(g.into_data());
        }
        slot @ None => *slot = Some(g),
    }
}
