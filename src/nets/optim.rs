//! Optimizers: SGD (momentum, Nesterov), Adam and AdamW, with parameter groups, per-group
//! gradient-norm clipping and checkpointable state.
//!
//! The update rules are PyTorch's (`torch.optim.SGD`, `Adam`, `AdamW`, single-tensor path),
//! and clipping is `torch.nn.utils.clip_grad_norm_` applied per group. State is keyed by
//! parameter *name* (the dotted names of [`Module::visit`]), not by [`ParamId`], so it survives
//! a save and a load into a freshly built model.
//!
//! [`ParamId`]: super::module::ParamId

use super::checkpoint::{AnyTensor, Checkpoint};
use super::module::{Grads, Module};
use super::real::{Real, simd};
use super::tensor::Tensor;
use crate::{Error, Result};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashMap};

/// The update rule and its hyper-parameters shared by all groups.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum OptimKind {
    /// `buf ← μ·buf + (1 − dampening)·g` (`buf ← g` on the first step);
    /// `p ← p − lr·(g + μ·buf)` with Nesterov, else `p ← p − lr·buf`. `μ = 0`: plain SGD.
    /// Weight decay is L2 (`g ← g + wd·p`).
    Sgd { momentum: f64, dampening: f64, nesterov: bool },
    /// Adam with bias correction; weight decay is L2 (`g ← g + wd·p`).
    Adam { beta1: f64, beta2: f64, eps: f64 },
    /// Adam with decoupled weight decay: `p ← p·(1 − lr·wd)` before the Adam step.
    AdamW { beta1: f64, beta2: f64, eps: f64 },
}

impl OptimKind {
    /// SGD with heavy-ball momentum `momentum` (0 for none), no dampening.
    pub fn sgd(momentum: f64) -> Self {
        OptimKind::Sgd { momentum, dampening: 0.0, nesterov: false }
    }
    /// SGD with Nesterov momentum.
    pub fn nesterov(momentum: f64) -> Self {
        OptimKind::Sgd { momentum, dampening: 0.0, nesterov: true }
    }
    /// Adam with PyTorch's defaults β1 0.9, β2 0.999, eps 1e-8.
    pub fn adam() -> Self {
        OptimKind::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }
    /// AdamW with PyTorch's defaults β1 0.9, β2 0.999, eps 1e-8 (set the decay per group).
    pub fn adamw() -> Self {
        OptimKind::AdamW { beta1: 0.9, beta2: 0.999, eps: 1e-8 }
    }
    fn validate(&self) -> Result<()> {
        let bad = |field: &str, msg: String| Err(Error::Config { field: format!("optim.{field}"), msg });
        match *self {
            OptimKind::Sgd { momentum, dampening, nesterov } => {
                if !(0.0..1.0).contains(&momentum) {
                    return bad("momentum", format!("must be in [0, 1), got {momentum}"));
                }
                if !(0.0..=1.0).contains(&dampening) {
                    return bad("dampening", format!("must be in [0, 1], got {dampening}"));
                }
                if nesterov && (momentum == 0.0 || dampening != 0.0) {
                    return bad("nesterov", "needs momentum > 0 and dampening 0".into());
                }
            }
            OptimKind::Adam { beta1, beta2, eps } | OptimKind::AdamW { beta1, beta2, eps } => {
                for (f, b) in [("beta1", beta1), ("beta2", beta2)] {
                    if !(0.0..1.0).contains(&b) {
                        return bad(f, format!("must be in [0, 1), got {b}"));
                    }
                }
                if !(eps > 0.0 && eps.is_finite()) {
                    return bad("eps", format!("must be positive, got {eps}"));
                }
            }
        }
        Ok(())
    }
    fn is_adam(&self) -> bool {
        !matches!(self, OptimKind::Sgd { .. })
    }
}

/// Parameters selected by name prefix, with their own learning rate, weight decay and
/// gradient clipping.
///
/// A parameter belongs to the group with the longest prefix that matches its name (a prefix
/// matches `p` itself and names starting with `p.`); ties go to the group added first. A
/// parameter that no prefix matches belongs to the optimizer's first (default) group.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ParamGroup {
    /// Unique name, used in [`StepStats`], [`Optimizer::set_lr`] and checkpoint keys.
    pub name: String,
    /// Name prefixes (`"actor"`, `"disc.head"`) selecting this group's parameters.
    pub prefixes: Vec<String>,
    /// Learning rate.
    pub lr: f64,
    /// Weight decay: L2 for SGD and Adam, decoupled for AdamW. Default 0.
    pub weight_decay: f64,
    /// Clip the group's global gradient norm to this value. Default `None`.
    pub max_grad_norm: Option<f64>,
}

impl ParamGroup {
    /// A group with no prefixes, no weight decay and no clipping.
    pub fn new(name: impl Into<String>, lr: f64) -> Self {
        ParamGroup { name: name.into(), prefixes: Vec::new(), lr, weight_decay: 0.0, max_grad_norm: None }
    }
    pub fn prefix(mut self, p: impl Into<String>) -> Self {
        self.prefixes.push(p.into());
        self
    }
    pub fn weight_decay(mut self, wd: f64) -> Self {
        self.weight_decay = wd;
        self
    }
    pub fn max_grad_norm(mut self, n: f64) -> Self {
        self.max_grad_norm = Some(n);
        self
    }
    fn validate(&self) -> Result<()> {
        let field = |f: &str| format!("optim.groups.{}.{f}", self.name);
        check_lr(&self.lr, || field("lr"))?;
        if !(self.weight_decay >= 0.0 && self.weight_decay.is_finite()) {
            return Err(Error::Config { field: field("weight_decay"), msg: format!("must be ≥ 0, got {}", self.weight_decay) });
        }
        if let Some(n) = self.max_grad_norm.filter(|n| n.is_nan() || *n <= 0.0) {
            return Err(Error::Config { field: field("max_grad_norm"), msg: format!("must be positive, got {n}") });
        }
        Ok(())
    }
}

fn check_lr(lr: &f64, field: impl FnOnce() -> String) -> Result<()> {
    if lr.is_finite() && *lr >= 0.0 {
        Ok(())
    } else {
        Err(Error::Config { field: field(), msg: format!("must be finite and ≥ 0, got {lr}") })
    }
}

/// What one step did in one group.
#[derive(Clone, Debug, PartialEq)]
pub struct GroupStats {
    pub name: String,
    /// Global L2 norm of the group's gradients before clipping.
    pub grad_norm: f64,
    /// Factor the gradients were multiplied by (1 when not clipped): the group's clip times
    /// the optimizer's total-norm clip.
    pub clip_scale: f64,
    /// Parameters of the group that had a gradient and were updated.
    pub num_params: usize,
}

/// Per-group statistics of one [`Optimizer::step`], in group order.
#[derive(Clone, Debug, PartialEq)]
pub struct StepStats {
    pub groups: Vec<GroupStats>,
}

impl StepStats {
    /// L2 norm over the pre-clip gradients of all groups.
    pub fn total_grad_norm(&self) -> f64 {
        self.groups.iter().map(|g| g.grad_norm * g.grad_norm).sum::<f64>().sqrt()
    }
}

/// Per-parameter state: step count and moment buffers (Adam: `m`, `v`; SGD: `m` is the
/// momentum buffer, empty until the first step with momentum).
#[derive(Clone, Debug, PartialEq)]
struct ParamState<T> {
    step: u64,
    shape: Vec<usize>,
    m: Vec<T>,
    v: Vec<T>,
}

/// An optimizer over the parameters of a [`Module<T>`].
#[derive(Clone, Debug)]
pub struct Optimizer<T> {
    kind: OptimKind,
    /// `groups[0]` is the default group.
    groups: Vec<ParamGroup>,
    state: HashMap<String, ParamState<T>>,
    /// Per-group sums of squared gradients and parameter counts, reused across steps.
    sumsq: Vec<f64>,
    counts: Vec<usize>,
    /// Clip of the joint gradient norm over all groups, on top of each group's own.
    max_total_grad_norm: Option<f64>,
}

/// Index of the group owning `name`: longest matching prefix, else the default group 0.
fn group_of(groups: &[ParamGroup], name: &str) -> usize {
    let mut best = (0, 0usize, false);
    for (i, g) in groups.iter().enumerate() {
        for p in &g.prefixes {
            let hit = super::module::is_under(name, p);
            if hit && (!best.2 || p.len() > best.1) {
                best = (i, p.len(), true);
            }
        }
    }
    best.0
}

/// Σ v² in f64 with independent accumulators (fixed order, so deterministic).
fn sum_sq<T: Real>(x: &[T]) -> f64 {
    let mut acc = [0.0f64; 8];
    let chunks = x.chunks_exact(8);
    let tail: f64 = chunks.remainder().iter().map(|v| v.to_f64() * v.to_f64()).sum();
    for c in chunks {
        for l in 0..8 {
            let v = c[l].to_f64();
            acc[l] += v * v;
        }
    }
    acc.iter().sum::<f64>() + tail
}

impl<T: Real> Optimizer<T> {
    /// An optimizer whose first group `default` takes every parameter no other group claims.
    pub fn new(kind: OptimKind, default: ParamGroup) -> Result<Self> {
        kind.validate()?;
        default.validate()?;
        Ok(Optimizer { kind, groups: vec![default], state: HashMap::new(), sumsq: vec![0.0], counts: vec![0], max_total_grad_norm: None })
    }
    /// Also clips the joint norm of all groups' gradients to `max` (`torch.nn.utils.
    /// clip_grad_norm_` over every parameter): every gradient is multiplied by
    /// `min(1, max / (total + 1e-6))`, `total` the pre-clip norm over all groups, after its
    /// group's own clip factor. Errors unless `max` is finite and positive.
    pub fn with_total_grad_norm_clip(mut self, max: f64) -> Result<Self> {
        if !(max.is_finite() && max > 0.0) {
            return Err(Error::Config { field: "optim.max_total_grad_norm".into(), msg: format!("must be finite and > 0, got {max}") });
        }
        self.max_total_grad_norm = Some(max);
        Ok(self)
    }
    /// Adds a group; errors if its name is taken or a hyper-parameter is invalid.
    pub fn with_group(mut self, group: ParamGroup) -> Result<Self> {
        group.validate()?;
        if self.groups.iter().any(|g| g.name == group.name) {
            return Err(Error::Config { field: format!("optim.groups.{}", group.name), msg: "duplicate group name".into() });
        }
        self.groups.push(group);
        self.sumsq.push(0.0);
        self.counts.push(0);
        Ok(self)
    }
    pub fn kind(&self) -> &OptimKind {
        &self.kind
    }
    pub fn groups(&self) -> &[ParamGroup] {
        &self.groups
    }
    /// Name of the group that owns parameter `name`.
    pub fn group_for(&self, name: &str) -> &str {
        &self.groups[group_of(&self.groups, name)].name
    }
    /// Learning rate of group `group`.
    pub fn lr(&self, group: &str) -> Option<f64> {
        self.groups.iter().find(|g| g.name == group).map(|g| g.lr)
    }
    /// Sets the learning rate of one group (takes effect at the next step).
    pub fn set_lr(&mut self, group: &str, lr: f64) -> Result<()> {
        check_lr(&lr, || format!("optim.groups.{group}.lr"))?;
        let known: Vec<&str> = self.groups.iter().map(|g| g.name.as_str()).collect();
        let msg = format!("no group `{group}` (groups: {known:?})");
        let g = self.groups.iter_mut().find(|g| g.name == group).ok_or_else(|| Error::invalid("Optimizer::set_lr", msg))?;
        g.lr = lr;
        Ok(())
    }
    /// Sets the learning rate of every group (an adaptive schedule does this).
    pub fn set_lr_all(&mut self, lr: f64) -> Result<()> {
        check_lr(&lr, || "optim.lr".to_string())?;
        self.groups.iter_mut().for_each(|g| g.lr = lr);
        Ok(())
    }
    /// Steps taken so far by parameter `name` (`None` before its first update).
    pub fn param_steps(&self, name: &str) -> Option<u64> {
        self.state.get(name).map(|s| s.step)
    }
    /// Forgets all moments and step counts (learning rates are kept).
    pub fn reset_state(&mut self) {
        self.state.clear();
    }

    /// One update of every parameter of `model` that has a gradient in `grads`; parameters
    /// without one are skipped and their state is untouched.
    ///
    /// First all gradients are checked: a gradient whose shape differs from its parameter's
    /// (or from stored state) is an [`Error::Invalid`], a non-finite one an
    /// [`Error::NonFinite`] naming the first such parameter in visiting order; in both cases
    /// nothing is changed. Then each group's gradients are scaled by
    /// `min(1, max_grad_norm / (norm + 1e-6))` (times the total-norm clip, see
    /// [`Optimizer::with_total_grad_norm_clip`]) and the update rule is applied.
    pub fn step(&mut self, model: &mut dyn Module<T>, grads: &Grads<T>) -> Result<StepStats> {
        self.sumsq.iter_mut().for_each(|s| *s = 0.0);
        self.counts.iter_mut().for_each(|c| *c = 0);
        let mut err = None;
        {
            let (groups, state, sumsq, counts) = (&self.groups, &self.state, &mut self.sumsq, &mut self.counts);
            model.visit("", &mut |name, p| {
                if err.is_some() {
                    return;
                }
                let Some(g) = grads.param(p) else { return };
                if g.shape() != p.value.shape() {
                    let msg = format!("gradient of `{name}` has shape {:?}, the parameter {:?}", g.shape(), p.value.shape());
                    err = Some(Error::invalid("Optimizer::step", msg));
                    return;
                }
                if let Some(st) = state.get(name).filter(|st| !st.m.is_empty() && st.shape != p.value.shape()) {
                    let msg = format!("optimizer state of `{name}` has shape {:?}, the parameter {:?}", st.shape, p.value.shape());
                    err = Some(Error::invalid("Optimizer::step", msg));
                    return;
                }
                let s = sum_sq(g.data());
                if !s.is_finite() {
                    err = Some(Error::NonFinite { origin: format!("gradient of `{name}`") });
                    return;
                }
                let gi = group_of(groups, name);
                sumsq[gi] += s;
                counts[gi] += 1;
            });
        }
        if let Some(e) = err {
            return Err(e);
        }
        let mut stats = StepStats {
            groups: self
                .groups
                .iter()
                .zip(self.sumsq.iter().zip(&self.counts))
                .map(|(g, (&s, &n))| {
                    let norm = s.sqrt();
                    let clip_scale = g.max_grad_norm.map_or(1.0, |m| (m / (norm + 1e-6)).min(1.0));
                    GroupStats { name: g.name.clone(), grad_norm: norm, clip_scale, num_params: n }
                })
                .collect(),
        };
        if let Some(m) = self.max_total_grad_norm {
            let total = (m / (stats.total_grad_norm() + 1e-6)).min(1.0);
            stats.groups.iter_mut().for_each(|g| g.clip_scale *= total);
        }
        let (kind, groups, state) = (self.kind, &self.groups, &mut self.state);
        model.visit_mut("", &mut |name, p| {
            let Some(g) = grads.param(p) else { return };
            let gi = group_of(groups, name);
            let (group, scale) = (&groups[gi], stats.groups[gi].clip_scale);
            if !state.contains_key(name) {
                let st = ParamState { step: 0, shape: p.value.shape().to_vec(), m: Vec::new(), v: Vec::new() };
                state.insert(name.to_string(), st);
            }
            let Some(st) = state.get_mut(name) else { return };
            st.step += 1;
            st.shape.clear();
            st.shape.extend_from_slice(p.value.shape());
            apply(kind, group, scale, st, p.value.data_mut(), g.data());
        });
        Ok(stats)
    }

    /// Stores learning rates as `{prefix}.lr.{group}` (F64 `[1]`) and per-parameter state as
    /// `{prefix}.state.{param}.step` (I64 `[1]`) plus `.exp_avg` and `.exp_avg_sq` (Adam,
    /// AdamW) or `.momentum_buffer` (SGD with momentum), in `T`'s dtype and the parameter's
    /// shape. Hyper-parameters other than the learning rate belong to the run config.
    pub fn save_state(&self, ck: &mut Checkpoint, prefix: &str) {
        for g in &self.groups {
            ck.insert(format!("{prefix}.lr.{}", g.name), Tensor::from_parts(vec![1], vec![g.lr]));
        }
        for (name, st) in &self.state {
            let key = |f: &str| format!("{prefix}.state.{name}.{f}");
            ck.insert(key("step"), AnyTensor::i64_vec(vec![i64::try_from(st.step).unwrap_or(i64::MAX)]));
            let (m_name, v_name) = if self.kind.is_adam() { ("exp_avg", Some("exp_avg_sq")) } else { ("momentum_buffer", None) };
            if !st.m.is_empty() {
                ck.insert_real(key(m_name), Tensor::from_parts(st.shape.clone(), st.m.clone()));
            }
            if let Some(v_name) = v_name.filter(|_| !st.v.is_empty()) {
                ck.insert_real(key(v_name), Tensor::from_parts(st.shape.clone(), st.v.clone()));
            }
        }
    }

    /// Restores what [`Optimizer::save_state`] stored. Every group must have its learning
    /// rate; every tensor under `prefix` must be a known field for this optimizer kind, of
    /// dtype `T`, with consistent shapes. All problems are reported in one
    /// [`Error::Mismatch`], and then nothing is changed.
    pub fn load_state(&mut self, ck: &Checkpoint, prefix: &str) -> Result<()> {
        let mut bad = Vec::new();
        let mut lrs = Vec::with_capacity(self.groups.len());
        for g in &self.groups {
            let name = format!("{prefix}.lr.{}", g.name);
            match ck.get(&name).map(|t| (t.dtype(), t.shape().to_vec(), t.as_real::<f64>().map(|t| t.data()))) {
                None => bad.push(format!("missing tensor `{name}` (learning rate of group `{}`)", g.name)),
                Some((_, _, Some(&[lr]))) if lr.is_finite() && lr >= 0.0 => lrs.push(lr),
                Some((dt, shape, _)) => bad.push(format!("tensor `{name}`: expected one finite F64 ≥ 0, got {dt} {shape:?}")),
            }
        }
        let lr_prefix = format!("{prefix}.lr.");
        let st_prefix = format!("{prefix}.state.");
        let fields: &[&str] = if self.kind.is_adam() { &["step", "exp_avg", "exp_avg_sq"] } else { &["step", "momentum_buffer"] };
        let mut found: BTreeMap<&str, [Option<&AnyTensor>; 3]> = BTreeMap::new();
        for name in ck.names_under(prefix) {
            if let Some(group) = name.strip_prefix(&lr_prefix) {
                if !self.groups.iter().any(|g| g.name == group) {
                    bad.push(format!("unexpected tensor `{name}`: the optimizer has no group `{group}`"));
                }
                continue;
            }
            let parsed = name
                .strip_prefix(&st_prefix)
                .and_then(|rest| fields.iter().enumerate().find_map(|(i, f)| Some((rest.strip_suffix(f)?.strip_suffix('.')?, i))));
            match parsed {
                Some((param, i)) if !param.is_empty() => found.entry(param).or_default()[i] = ck.get(name),
                _ => bad.push(format!("unexpected tensor `{name}` (not a field of this {} optimizer)", self.kind_name())),
            }
        }
        let mut state = HashMap::with_capacity(found.len());
        for (param, [step, m, v]) in found {
            let key = |f: &str| format!("{st_prefix}{param}.{f}");
            let step = match step.map(|t| t.as_i64()) {
                Some(Some(&[s])) if s >= 0 => s as u64,
                Some(_) => {
                    bad.push(format!("tensor `{}`: expected one non-negative I64", key("step")));
                    continue;
                }
                None => {
                    bad.push(format!("missing tensor `{}`", key("step")));
                    continue;
                }
            };
            let mut shape: Option<Vec<usize>> = None;
            let mut take = |t: Option<&AnyTensor>, field: &str, bad: &mut Vec<String>| -> Vec<T> {
                let Some(t) = t else { return Vec::new() };
                let Some(t) = t.as_real::<T>() else {
                    bad.push(format!("tensor `{}`: dtype {}, the optimizer uses {}", key(field), t.dtype(), T::DTYPE));
                    return Vec::new();
                };
                match &shape {
                    Some(s) if s.as_slice() != t.shape() => {
                        bad.push(format!("tensor `{}`: shape {:?} differs from {s:?}", key(field), t.shape()))
                    }
                    _ => shape = Some(t.shape().to_vec()),
                }
                t.data().to_vec()
            };
            let m_field = fields[1];
            let m = take(m, m_field, &mut bad);
            let v = if self.kind.is_adam() { take(v, "exp_avg_sq", &mut bad) } else { Vec::new() };
            if self.kind.is_adam() && (m.is_empty() || v.is_empty()) {
                bad.push(format!("state of `{param}`: exp_avg and exp_avg_sq must both be present"));
            }
            let Some(shape) = shape else {
                if self.kind.is_adam() {
                    continue; // already reported above
                }
                // SGD without momentum stores only the step; the shape is learnt at the next step.
                state.insert(param.to_string(), ParamState { step, shape: Vec::new(), m, v });
                continue;
            };
            state.insert(param.to_string(), ParamState { step, shape, m, v });
        }
        if !bad.is_empty() {
            return Err(ck.mismatch(bad));
        }
        for (g, lr) in self.groups.iter_mut().zip(lrs) {
            g.lr = lr;
        }
        self.state = state;
        Ok(())
    }

    fn kind_name(&self) -> &'static str {
        match self.kind {
            OptimKind::Sgd { .. } => "SGD",
            OptimKind::Adam { .. } => "Adam",
            OptimKind::AdamW { .. } => "AdamW",
        }
    }
}

/// One parameter tensor's update, a single pass over its elements.
fn apply<T: Real>(kind: OptimKind, group: &ParamGroup, scale: f64, st: &mut ParamState<T>, p: &mut [T], g: &[T]) {
    let (lr, wd) = (group.lr, group.weight_decay);
    let scale = T::from_f64(scale);
    match kind {
        OptimKind::Adam { beta1, beta2, eps } | OptimKind::AdamW { beta1, beta2, eps } => {
            if st.m.len() != p.len() {
                st.m = vec![T::ZERO; p.len()];
                st.v = vec![T::ZERO; p.len()];
            }
            let decoupled = matches!(kind, OptimKind::AdamW { .. });
            // Adam adds wd·p to the gradient; AdamW multiplies p by (1 − lr·wd) first.
            let l2 = T::from_f64(if decoupled { 0.0 } else { wd });
            let decay = T::from_f64(if decoupled { 1.0 - lr * wd } else { 1.0 });
            let t = st.step as f64;
            let bc1 = 1.0 - beta1.powf(t);
            let bc2_sqrt = (1.0 - beta2.powf(t)).sqrt();
            let step_size = T::from_f64(lr / bc1);
            let (one_m_b1, b2, one_m_b2) = (T::from_f64(1.0 - beta1), T::from_f64(beta2), T::from_f64(1.0 - beta2));
            let (bc2_sqrt, eps) = (T::from_f64(bc2_sqrt), T::from_f64(eps));
            let (m, v) = (&mut st.m[..], &mut st.v[..]);
            simd(
                #[inline(always)]
                || {
                    for (((p, &g), m), v) in p.iter_mut().zip(g).zip(m.iter_mut()).zip(v.iter_mut()) {
                        let g = g * scale + l2 * *p;
                        *p *= decay;
                        *m += (g - *m) * one_m_b1; // m ← lerp(m, g, 1 − β1)
                        *v = *v * b2 + one_m_b2 * g * g; // v ← β2·v + (1 − β2)·g²
                        let denom = v.sqrt() / bc2_sqrt + eps; // √v̂ + eps
                        *p -= step_size * (*m / denom); // p ← p − lr/(1 − β1ᵗ) · m/denom
                    }
                },
            );
        }
        OptimKind::Sgd { momentum, dampening, nesterov } => {
            let (lr, wd) = (T::from_f64(lr), T::from_f64(wd));
            if momentum == 0.0 {
                for (p, &g) in p.iter_mut().zip(g) {
                    let g = g * scale + wd * *p;
                    *p -= lr * g;
                }
                return;
            }
            let (mu, damp) = (T::from_f64(momentum), T::from_f64(1.0 - dampening));
            let first = st.m.len() != p.len();
            if first {
                st.m = vec![T::ZERO; p.len()];
            }
            for ((p, &g), b) in p.iter_mut().zip(g).zip(st.m.iter_mut()) {
                let g = g * scale + wd * *p;
                *b = if first { g } else { *b * mu + damp * g };
                let d = if nesterov { g + mu * *b } else { *b };
                *p -= lr * d;
            }
        }
    }
}

#[cfg(test)]
mod tests;
