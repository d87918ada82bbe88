//! Parameters, modules and the gradients a backward pass produces.

use super::real::Real;
use super::tensor::Tensor;
use std::collections::HashMap;
use std::sync::atomic::{AtomicU64, Ordering};

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// Identity of one parameter tensor. A clone of a [`Param`] gets a fresh id, so a cloned
/// network (a target network, a frozen teacher) never shares gradients with its original.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct ParamId(u64);

impl ParamId {
    fn fresh() -> Self {
        ParamId(NEXT_ID.fetch_add(1, Ordering::Relaxed))
    }
}

/// A learnable tensor owned by a module.
#[derive(Debug)]
pub struct Param<T> {
    pub value: Tensor<T>,
    id: ParamId,
}

impl<T: Real> Param<T> {
    pub fn new(value: Tensor<T>) -> Self {
        Param { value, id: ParamId::fresh() }
    }
    pub fn id(&self) -> ParamId {
        self.id
    }
}

impl<T: Clone> Clone for Param<T> {
    fn clone(&self) -> Self {
        Param { value: self.value.clone(), id: ParamId::fresh() }
    }
}

/// Anything with named parameters. Names are stable dotted paths (`"0.weight"`,
/// `"lstm.w_ih"`); they are the keys of checkpoints and of optimizer state, so changing one
/// breaks old checkpoints.
pub trait Module<T: Real> {
    /// Calls `f` on every parameter with its full name (`prefix` joined with the local name
    /// by [`join`]), in a fixed order.
    fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &Param<T>));
    /// Like [`Module::visit`], with mutable access (optimizers, loading).
    fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut Param<T>));

    /// `(name, value)` of every parameter, cloned, in visiting order.
    fn named_tensors(&self) -> Vec<(String, Tensor<T>)> {
        let mut out = Vec::new();
        self.visit("", &mut |n, p| out.push((n.to_string(), p.value.clone())));
        out
    }
    /// Total number of scalar parameters.
    fn num_params(&self) -> usize {
        let mut n = 0;
        self.visit("", &mut |_, p| n += p.value.len());
        n
    }
}

/// `impl Module` for layers made of a `weight: Param<T>` and a `bias: Option<Param<T>>`
/// (Linear, Conv2d, Conv1d): parameter names `weight`, `bias`.
macro_rules! weight_bias_module {
    ($($ty:ident),*) => {$(
        impl<T: $crate::nets::Real> $crate::nets::Module<T> for $ty<T> {
            fn visit(&self, prefix: &str, f: &mut dyn FnMut(&str, &$crate::nets::Param<T>)) {
                f(&$crate::nets::join(prefix, "weight"), &self.weight);
                if let Some(b) = &self.bias {
                    f(&$crate::nets::join(prefix, "bias"), b);
                }
            }
            fn visit_mut(&mut self, prefix: &str, f: &mut dyn FnMut(&str, &mut $crate::nets::Param<T>)) {
                f(&$crate::nets::join(prefix, "weight"), &mut self.weight);
                if let Some(b) = &mut self.bias {
                    f(&$crate::nets::join(prefix, "bias"), b);
                }
            }
        }
    )*};
}
pub(crate) use weight_bias_module;

/// `prefix.name`, or `name` when the prefix is empty.
pub fn join(prefix: &str, name: &str) -> String {
    if prefix.is_empty() { name.to_string() } else { format!("{prefix}.{name}") }
}

/// Whether parameter `name` lies under the dotted prefix `prefix` (`encoder` holds
/// `encoder.conv0.weight`, not `encoder2.w`).
pub(crate) fn is_under(name: &str, prefix: &str) -> bool {
    name.strip_prefix(prefix).is_some_and(|r| r.is_empty() || r.starts_with('.'))
}

/// Gradients of one scalar loss with respect to parameters (by [`ParamId`]) and to leaf
/// variables created with `Tape::leaf`. A missing entry means the loss does not depend on it.
#[derive(Debug, Default)]
pub struct Grads<T> {
    pub(crate) params: HashMap<ParamId, Tensor<T>>,
    pub(crate) leaves: HashMap<usize, Tensor<T>>,
}

impl<T: Real> Grads<T> {
    /// d loss / d param, if the loss depends on it.
    pub fn param(&self, p: &Param<T>) -> Option<&Tensor<T>> {
        self.params.get(&p.id())
    }
    /// d loss / d leaf, if the loss depends on it.
    pub fn leaf_index(&self, v: usize) -> Option<&Tensor<T>> {
        self.leaves.get(&v)
    }
    /// Adds another set of gradients into this one (accumulation over minibatch chunks).
    pub fn accumulate(&mut self, other: Grads<T>) {
        for (k, g) in other.params {
            match self.params.get_mut(&k) {
                Some(e) => e.data_mut().iter_mut().zip(g.data()).for_each(|(a, &b)| *a += b),
                None => {
                    self.params.insert(k, g);
                }
            }
        }
    }
    /// Multiplies every parameter gradient by `s`.
    pub fn scale(&mut self, s: T) {
        for g in self.params.values_mut() {
            g.data_mut().iter_mut().for_each(|v| *v *= s);
        }
    }
    /// Drops the gradient of `p`: an optimizer step then leaves `p` and its state untouched.
    pub fn remove_param(&mut self, p: &Param<T>) {
        self.params.remove(&p.id());
    }
    /// Replaces the gradient of `p` (used by tests and by code that computes a gradient
    /// outside the tape).
    pub fn set_param(&mut self, p: &Param<T>, g: Tensor<T>) {
        self.params.insert(p.id(), g);
    }
}
