//! ONNX export of a trained actor, and the reader that takes such a file back into the native
//! inference path.
//!
//! The protobuf is written and read with `prost`; the message structs below declare the
//! subset of `onnx.proto` (IR version 8, opset 17) that an actor needs, with the field
//! numbers of the ONNX schema, so any ONNX runtime reads the file.
//!
//! # The graph
//! Inputs `obs [batch, obs_dim]` (float32, `batch` symbolic) and, for a recurrent actor,
//! `state_in [batch, S]`; outputs `actions [batch, A]` and `state_out [batch, S]`. Nodes:
//! - the observation normalizer, when the actor has one: `Sub(mean)`, `Div(std + eps)` and,
//!   if the normalizer clips, `Clip`;
//! - per recurrent layer an ONNX `LSTM` / `GRU` node (gate blocks reordered from PyTorch's
//!   `i f g o` / `r z n` to ONNX's `i o f c` / `z r h`; GRU with `linear_before_reset = 1`,
//!   which is PyTorch's cell), its initial state sliced from `state_in` with the library's flat
//!   layout (`[h | c]` per layer for LSTM, `[h]` for GRU), the final states concatenated into
//!   `state_out` in the same layout;
//! - per MLP layer `Gemm(transB = 1)` with the PyTorch-layout weight `[out, in]`, then the
//!   activation (ELU, ReLU, LeakyReLU, tanh, sigmoid, softplus; Mish as `x·tanh(softplus x)`);
//! - the deterministic action: the Gaussian mean as it is, or for a Categorical actor
//!   `ArgMax` of the logits cast to float (the index, as the env takes it).
//!
//! The architecture is also stored as JSON in the model's metadata (`legged_rl.actor`), and
//! every initializer keeps a stable name, so [`read_actor`] can rebuild the exact native
//! actor from a file this module wrote. Files from other exporters are not read natively:
//! run them with an ONNX runtime.

use crate::algos::{ActionKind, ActorCritic};
use crate::nets::rnn::{RnnKind, RnnLayer};
use crate::nets::{Activation, Tensor};
use crate::{Error, Result};
use prost::Message;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::Path;

/// ONNX opset the graph uses (supported by onnxruntime ≥ 1.12 and tract).
pub const OPSET: i64 = 17;
/// ONNX IR version matching [`OPSET`].
pub const IR_VERSION: i64 = 8;
/// Metadata key holding the [`ActorArch`] JSON.
pub const ARCH_KEY: &str = "legged_rl.actor";
/// Graph input and output names.
pub const OBS: &str = "obs";
pub const ACTIONS: &str = "actions";
pub const STATE_IN: &str = "state_in";
pub const STATE_OUT: &str = "state_out";

// ---- the onnx.proto subset (field numbers from the ONNX schema) ----

#[derive(Clone, PartialEq, Message)]
pub struct ModelProto {
    #[prost(int64, tag = "1")]
    pub ir_version: i64,
    #[prost(message, repeated, tag = "8")]
    pub opset_import: Vec<OperatorSetIdProto>,
    #[prost(string, tag = "2")]
    pub producer_name: String,
    #[prost(string, tag = "3")]
    pub producer_version: String,
    #[prost(string, tag = "6")]
    pub doc_string: String,
    #[prost(message, optional, tag = "7")]
    pub graph: Option<GraphProto>,
    #[prost(message, repeated, tag = "14")]
    pub metadata_props: Vec<StringStringEntryProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct OperatorSetIdProto {
    #[prost(string, tag = "1")]
    pub domain: String,
    #[prost(int64, tag = "2")]
    pub version: i64,
}

#[derive(Clone, PartialEq, Message)]
pub struct StringStringEntryProto {
    #[prost(string, tag = "1")]
    pub key: String,
    #[prost(string, tag = "2")]
    pub value: String,
}

#[derive(Clone, PartialEq, Message)]
pub struct GraphProto {
    #[prost(message, repeated, tag = "1")]
    pub node: Vec<NodeProto>,
    #[prost(string, tag = "2")]
    pub name: String,
    #[prost(message, repeated, tag = "5")]
    pub initializer: Vec<TensorProto>,
    #[prost(message, repeated, tag = "11")]
    pub input: Vec<ValueInfoProto>,
    #[prost(message, repeated, tag = "12")]
    pub output: Vec<ValueInfoProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct NodeProto {
    #[prost(string, repeated, tag = "1")]
    pub input: Vec<String>,
    #[prost(string, repeated, tag = "2")]
    pub output: Vec<String>,
    #[prost(string, tag = "3")]
    pub name: String,
    #[prost(string, tag = "4")]
    pub op_type: String,
    #[prost(message, repeated, tag = "5")]
    pub attribute: Vec<AttributeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct AttributeProto {
    #[prost(string, tag = "1")]
    pub name: String,
    #[prost(float, tag = "2")]
    pub f: f32,
    #[prost(int64, tag = "3")]
    pub i: i64,
    #[prost(int64, repeated, tag = "8")]
    pub ints: Vec<i64>,
    /// AttributeType: FLOAT = 1, INT = 2, INTS = 7.
    #[prost(int32, tag = "20")]
    pub r#type: i32,
}

#[derive(Clone, PartialEq, Message)]
pub struct TensorProto {
    #[prost(int64, repeated, tag = "1")]
    pub dims: Vec<i64>,
    /// DataType: FLOAT = 1, INT64 = 7.
    #[prost(int32, tag = "2")]
    pub data_type: i32,
    #[prost(string, tag = "8")]
    pub name: String,
    /// Little-endian values.
    #[prost(bytes = "vec", tag = "9")]
    pub raw_data: Vec<u8>,
    #[prost(float, repeated, tag = "4")]
    pub float_data: Vec<f32>,
    #[prost(int64, repeated, tag = "7")]
    pub int64_data: Vec<i64>,
}

#[derive(Clone, PartialEq, Message)]
pub struct ValueInfoProto {
    #[prost(string, tag = "1")]
    pub name: String,
    #[prost(message, optional, tag = "2")]
    pub r#type: Option<TypeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct TypeProto {
    #[prost(message, optional, tag = "1")]
    pub tensor_type: Option<TypeTensor>,
}

#[derive(Clone, PartialEq, Message)]
pub struct TypeTensor {
    #[prost(int32, tag = "1")]
    pub elem_type: i32,
    #[prost(message, optional, tag = "2")]
    pub shape: Option<TensorShapeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub struct TensorShapeProto {
    #[prost(message, repeated, tag = "1")]
    pub dim: Vec<Dimension>,
}

#[derive(Clone, PartialEq, Message)]
pub struct Dimension {
    #[prost(int64, optional, tag = "1")]
    pub dim_value: Option<i64>,
    #[prost(string, optional, tag = "2")]
    pub dim_param: Option<String>,
}

const FLOAT: i32 = 1;
const INT64: i32 = 7;

// ---- the architecture record ----

/// What the native reader needs besides the weights: stored as JSON under [`ARCH_KEY`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ActorArch {
    pub obs_dim: usize,
    /// `"continuous"` (Gaussian mean) or `"discrete"` (arg-max index).
    pub action_kind: String,
    /// Actor outputs: action dims, or logits of a discrete actor.
    pub action_dim: usize,
    /// Present when a normalizer is in the graph.
    pub normalizer: Option<NormArch>,
    pub rnn: Option<RnnArch>,
    /// Widths from the MLP input (obs or RNN hidden) to the output.
    pub mlp_sizes: Vec<usize>,
    pub activation: Activation,
    pub output_activation: Activation,
}

/// The observation normalizer of the graph.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NormArch {
    /// The normalized value is clipped to `±clip`; `None`: not clipped.
    pub clip: Option<f32>,
}

/// A recurrent core in front of the MLP.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RnnArch {
    pub kind: RnnKind,
    pub hidden: usize,
    pub layers: usize,
}

impl ActorArch {
    /// Width of the recurrent state row (0 when feed-forward).
    pub fn state_dim(&self) -> usize {
        self.rnn.as_ref().map_or(0, |r| r.layers * r.hidden * if r.kind == RnnKind::Lstm { 2 } else { 1 })
    }
    /// Width of the action row the env takes (A, or 1 index).
    pub fn env_action_dim(&self) -> usize {
        if self.action_kind == "discrete" { 1 } else { self.action_dim }
    }
}

// ---- writing ----

/// Gate-block order: ONNX block `k` is PyTorch block `perm[k]`.
fn onnx_gate_order(kind: RnnKind) -> &'static [usize] {
    match kind {
        RnnKind::Lstm => &[0, 3, 1, 2], // i o f c  ←  i f g o
        RnnKind::Gru => &[1, 0, 2],     // z r h  ←  r z n
    }
}

/// Reorders the gate blocks (rows of `h` values each, `cols` wide) from PyTorch's order to
/// ONNX's (`to_onnx`) or back.
fn permute_gates(data: &[f32], kind: RnnKind, h: usize, cols: usize, to_onnx: bool) -> Vec<f32> {
    let perm = onnx_gate_order(kind);
    let block = h * cols;
    let mut out = vec![0.0; data.len()];
    for (k, &p) in perm.iter().enumerate() {
        let (dst, src) = if to_onnx { (k, p) } else { (p, k) };
        out[dst * block..(dst + 1) * block].copy_from_slice(&data[src * block..(src + 1) * block]);
    }
    out
}

struct Graph {
    nodes: Vec<NodeProto>,
    inits: Vec<TensorProto>,
    count: usize,
}

fn attr_int(name: &str, i: i64) -> AttributeProto {
    AttributeProto { name: name.into(), i, r#type: 2, ..Default::default() }
}
fn attr_float(name: &str, f: f32) -> AttributeProto {
    AttributeProto { name: name.into(), f, r#type: 1, ..Default::default() }
}

impl Graph {
    fn init_f32(&mut self, name: &str, dims: &[usize], data: &[f32]) -> String {
        let raw_data = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.inits.push(TensorProto {
            dims: dims.iter().map(|&d| d as i64).collect(),
            data_type: FLOAT,
            name: name.into(),
            raw_data,
            ..Default::default()
        });
        name.into()
    }
    fn init_i64(&mut self, name: &str, data: &[i64]) -> String {
        let raw_data = data.iter().flat_map(|v| v.to_le_bytes()).collect();
        self.inits.push(TensorProto { dims: vec![data.len() as i64], data_type: INT64, name: name.into(), raw_data, ..Default::default() });
        name.into()
    }
    /// Adds a node with `outputs` fresh outputs and returns their names.
    fn node_n(&mut self, op: &str, inputs: &[&str], outputs: usize, attribute: Vec<AttributeProto>) -> Vec<String> {
        self.count += 1;
        let name = format!("{op}_{}", self.count);
        let output: Vec<String> = (0..outputs).map(|k| format!("{name}_out{k}")).collect();
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: output.clone(),
            name,
            op_type: op.into(),
            attribute,
        });
        output
    }
    fn node(&mut self, op: &str, inputs: &[&str], attribute: Vec<AttributeProto>) -> String {
        self.node_n(op, inputs, 1, attribute).remove(0)
    }
    /// Renames the output of the last node (so a graph output has its public name).
    fn rename_last(&mut self, from: &str, to: &str) {
        for n in self.nodes.iter_mut().rev() {
            if let Some(o) = n.output.iter_mut().find(|o| *o == from) {
                *o = to.into();
                return;
            }
        }
    }
    fn activation(&mut self, a: Activation, x: String) -> Result<String> {
        Ok(match a {
            Activation::Identity => x,
            Activation::Elu => self.node("Elu", &[&x], vec![attr_float("alpha", 1.0)]),
            Activation::Relu => self.node("Relu", &[&x], vec![]),
            Activation::LeakyRelu => self.node("LeakyRelu", &[&x], vec![attr_float("alpha", 0.01)]),
            Activation::Tanh => self.node("Tanh", &[&x], vec![]),
            Activation::Sigmoid => self.node("Sigmoid", &[&x], vec![]),
            Activation::Softplus => self.node("Softplus", &[&x], vec![]),
            Activation::Mish => {
                let sp = self.node("Softplus", &[&x], vec![]);
                let t = self.node("Tanh", &[&sp], vec![]);
                self.node("Mul", &[&x, &t], vec![])
            }
        })
    }
}

fn value_info(name: &str, width: usize) -> ValueInfoProto {
    let dim =
        vec![Dimension { dim_value: None, dim_param: Some("batch".into()) }, Dimension { dim_value: Some(width as i64), dim_param: None }];
    ValueInfoProto {
        name: name.into(),
        r#type: Some(TypeProto { tensor_type: Some(TypeTensor { elem_type: FLOAT, shape: Some(TensorShapeProto { dim }) }) }),
    }
}

/// The architecture of `ac`'s actor; errors on what the exporter does not support (LayerNorm
/// inside the actor MLP, an online state estimator, an image encoder).
pub fn actor_arch(ac: &ActorCritic) -> Result<ActorArch> {
    let cfg = &ac.actor.config;
    if cfg.layer_norm {
        return Err(Error::Unsupported("ONNX export of an actor MLP with LayerNorm".into()));
    }
    if ac.estimator.is_some() {
        return Err(Error::Unsupported("ONNX export of an actor with an online state estimator ([ppo.estimator])".into()));
    }
    if ac.front.is_some() {
        return Err(Error::Unsupported("ONNX export of an actor with an image encoder ([ppo.actor_images])".into()));
    }
    let (action_kind, action_dim) = match ac.action {
        ActionKind::Continuous(a) => ("continuous", a),
        ActionKind::Discrete(n) => ("discrete", n),
    };
    Ok(ActorArch {
        obs_dim: ac.obs_dim,
        action_kind: action_kind.into(),
        action_dim,
        normalizer: ac.obs_normalizer.as_ref().map(|n| NormArch { clip: n.config().clip.map(|c| c as f32) }),
        rnn: ac.actor_rnn.as_ref().map(|r| RnnArch { kind: r.kind, hidden: r.hidden_size(), layers: r.num_layers() }),
        mlp_sizes: cfg.sizes.clone(),
        activation: cfg.activation,
        output_activation: cfg.output_activation,
    })
}

/// The normalizer as the graph and the native policy apply it: `(mean, std + eps)` per
/// column, rounded once from the f64 statistics to f32.
pub(crate) fn normalizer_f32(n: &crate::nets::Normalizer) -> (Vec<f32>, Vec<f32>) {
    let eps = n.config().eps;
    (n.mean().iter().map(|&m| m as f32).collect(), n.var().iter().map(|&v| (v.sqrt() + eps) as f32).collect())
}

/// The actor of `ac` (normalizer, recurrent core, MLP, deterministic action) as an ONNX model,
/// serialized. `metadata` pairs are added to the model's metadata (the task name, say).
pub fn actor_to_onnx(ac: &ActorCritic, metadata: &[(&str, String)]) -> Result<Vec<u8>> {
    let arch = actor_arch(ac)?;
    let mut g = Graph { nodes: Vec::new(), inits: Vec::new(), count: 0 };
    let mut x = OBS.to_string();
    if let Some(n) = &ac.obs_normalizer {
        let (mean, denom) = normalizer_f32(n);
        let m = g.init_f32("obs_normalizer.mean", &[ac.obs_dim], &mean);
        let d = g.init_f32("obs_normalizer.denom", &[ac.obs_dim], &denom);
        x = g.node("Sub", &[&x, &m], vec![]);
        x = g.node("Div", &[&x, &d], vec![]);
        if let Some(c) = n.config().clip {
            let lo = g.init_f32("obs_normalizer.clip_min", &[], &[-c as f32]);
            let hi = g.init_f32("obs_normalizer.clip_max", &[], &[c as f32]);
            x = g.node("Clip", &[&x, &lo, &hi], vec![]);
        }
    }
    let mut state_outs = Vec::new();
    if let Some(rnn) = &ac.actor_rnn {
        let (h, kind) = (rnn.hidden_size(), rnn.kind);
        let per = if kind == RnnKind::Lstm { 2 } else { 1 };
        let gates = kind.gates();
        let ax0 = g.init_i64("axes_0", &[0]);
        let ax1 = g.init_i64("axes_1", &[1]);
        let mut seq = g.node("Unsqueeze", &[&x, &ax0], vec![]); // [1, B, in]
        for (k, RnnLayer { weight_ih, weight_hh, bias_ih, bias_hh }) in rnn.layers.iter().enumerate() {
            let inp = weight_ih.value.shape()[1];
            let w = permute_gates(weight_ih.value.data(), kind, h, inp, true);
            let r = permute_gates(weight_hh.value.data(), kind, h, h, true);
            let mut b = permute_gates(bias_ih.value.data(), kind, h, 1, true);
            b.extend(permute_gates(bias_hh.value.data(), kind, h, 1, true));
            let w = g.init_f32(&format!("actor_rnn.l{k}.W"), &[1, gates * h, inp], &w);
            let r = g.init_f32(&format!("actor_rnn.l{k}.R"), &[1, gates * h, h], &r);
            let b = g.init_f32(&format!("actor_rnn.l{k}.B"), &[1, 2 * gates * h], &b);
            let mut slice = |off: usize| {
                let s = g.init_i64(&format!("actor_rnn.l{k}.state_start{off}"), &[off as i64]);
                let e = g.init_i64(&format!("actor_rnn.l{k}.state_end{off}"), &[(off + h) as i64]);
                let part = g.node("Slice", &[STATE_IN, &s, &e, &ax1], vec![]);
                g.node("Unsqueeze", &[&part, &ax0], vec![]) // [1, B, H]
            };
            let base = k * per * h;
            let h0 = slice(base);
            let attrs = |extra: Option<AttributeProto>| {
                let mut a = vec![attr_int("hidden_size", h as i64)];
                a.extend(extra);
                a
            };
            let outs = if kind == RnnKind::Lstm {
                let c0 = slice(base + h);
                g.node_n("LSTM", &[&seq, &w, &r, &b, "", &h0, &c0], 3, attrs(None))
            } else {
                g.node_n("GRU", &[&seq, &w, &r, &b, "", &h0], 2, attrs(Some(attr_int("linear_before_reset", 1))))
            };
            // Y [1, 1, B, H] → [1, B, H] for the next layer; final states [1, B, H] → [B, H]
            seq = g.node("Squeeze", &[&outs[0], &ax1], vec![]);
            for o in &outs[1..] {
                state_outs.push(g.node("Squeeze", &[o, &ax0], vec![]));
            }
        }
        x = g.node("Squeeze", &[&seq, &ax0], vec![]); // [B, H]
    }
    let last = ac.actor.layers.len() - 1;
    for (i, l) in ac.actor.layers.iter().enumerate() {
        let (out, inp) = (l.out_features(), l.in_features());
        let w = g.init_f32(&format!("actor.layers.{i}.weight"), &[out, inp], l.weight.value.data());
        let zeros;
        let bias = match &l.bias {
            Some(b) => b.value.data(),
            None => {
                zeros = vec![0.0; out];
                &zeros
            }
        };
        let b = g.init_f32(&format!("actor.layers.{i}.bias"), &[out], bias);
        x = g.node("Gemm", &[&x, &w, &b], vec![attr_int("transB", 1)]);
        x = g.activation(if i < last { arch.activation } else { arch.output_activation }, x)?;
    }
    if let ActionKind::Discrete(_) = ac.action {
        let idx = g.node("ArgMax", &[&x], vec![attr_int("axis", 1), attr_int("keepdims", 1)]);
        x = g.node("Cast", &[&idx], vec![attr_int("to", FLOAT as i64)]);
    }
    // give the final tensors their public names
    if x == OBS {
        x = g.node("Identity", &[&x], vec![]);
    }
    g.rename_last(&x, ACTIONS);
    let mut inputs = vec![value_info(OBS, ac.obs_dim)];
    let mut outputs = vec![value_info(ACTIONS, ac.action.env_dim())];
    if !state_outs.is_empty() {
        let refs: Vec<&str> = state_outs.iter().map(String::as_str).collect();
        let s = g.node("Concat", &refs, vec![attr_int("axis", 1)]);
        g.rename_last(&s, STATE_OUT);
        inputs.push(value_info(STATE_IN, arch.state_dim()));
        outputs.push(value_info(STATE_OUT, arch.state_dim()));
    }
    // unused i64 constants would only be noise
    let used: std::collections::HashSet<&str> = g.nodes.iter().flat_map(|n| n.input.iter().map(String::as_str)).collect();
    let inits: Vec<TensorProto> = g.inits.iter().filter(|t| used.contains(t.name.as_str())).cloned().collect();
    let mut metadata_props = vec![StringStringEntryProto {
        key: ARCH_KEY.into(),
        value: serde_json::to_string(&arch).map_err(|e| Error::invalid("actor_to_onnx", e.to_string()))?,
    }];
    metadata_props.extend(metadata.iter().map(|(k, v)| StringStringEntryProto { key: (*k).into(), value: v.clone() }));
    let model = ModelProto {
        ir_version: IR_VERSION,
        opset_import: vec![OperatorSetIdProto { domain: String::new(), version: OPSET }],
        producer_name: "legged-rl".into(),
        producer_version: env!("CARGO_PKG_VERSION").into(),
        doc_string: "actor of a legged-rl policy: obs (raw, as the env writes it) -> deterministic action".into(),
        graph: Some(GraphProto { node: g.nodes, name: "actor".into(), initializer: inits, input: inputs, output: outputs }),
        metadata_props,
    };
    Ok(model.encode_to_vec())
}

// ---- reading ----

/// An ONNX file written by [`actor_to_onnx`], decoded: its architecture, its float
/// initializers by name (`(shape, values)`), and the other metadata entries.
#[derive(Clone, Debug)]
pub struct ActorFile {
    pub arch: ActorArch,
    pub tensors: HashMap<String, (Vec<usize>, Vec<f32>)>,
    pub metadata: HashMap<String, String>,
}

impl ActorFile {
    /// The float initializer `name` as a tensor of `shape`; an error names the file and the
    /// initializer when it is missing or has another shape.
    pub fn tensor(&self, path: &Path, name: &str, shape: &[usize]) -> Result<Tensor<f32>> {
        let bad = |msg: String| Error::Format { path: path.to_path_buf(), location: format!("initializer `{name}`"), msg };
        let (s, v) = self.tensors.get(name).ok_or_else(|| bad("missing".into()))?;
        if s.as_slice() != shape {
            return Err(bad(format!("has shape {s:?}, the architecture needs {shape:?}")));
        }
        Tensor::new(shape, v.clone())
    }
}

/// Decodes `bytes` (reported as `path`) as an actor written by [`actor_to_onnx`]. Errors name
/// the file and what is wrong: not protobuf, no graph, no `legged_rl.actor` metadata (an ONNX
/// file from another exporter), a malformed initializer.
pub fn read_actor(bytes: &[u8], path: &Path) -> Result<ActorFile> {
    let bad = |location: &str, msg: String| Error::Format { path: path.to_path_buf(), location: location.into(), msg };
    let model = ModelProto::decode(bytes).map_err(|e| bad("protobuf", format!("not an ONNX model: {e}")))?;
    let graph = model.graph.as_ref().ok_or_else(|| bad("graph", "the model has no graph".into()))?;
    let mut metadata: HashMap<String, String> = model.metadata_props.iter().map(|p| (p.key.clone(), p.value.clone())).collect();
    let arch_json = metadata.remove(ARCH_KEY).ok_or_else(|| {
        bad(&format!("metadata_props.{ARCH_KEY}"), "missing: only ONNX files written by legged-rl's exporter load natively".into())
    })?;
    let arch: ActorArch = serde_json::from_str(&arch_json).map_err(|e| bad(&format!("metadata_props.{ARCH_KEY}"), e.to_string()))?;
    let mut tensors = HashMap::new();
    for t in &graph.initializer {
        if t.data_type != FLOAT {
            continue;
        }
        let loc = format!("initializer `{}`", t.name);
        let shape: Vec<usize> =
            t.dims.iter().map(|&d| usize::try_from(d).map_err(|_| bad(&loc, format!("negative dimension {d}")))).collect::<Result<_>>()?;
        let n: usize = shape.iter().product();
        let values: Vec<f32> = if !t.raw_data.is_empty() {
            if t.raw_data.len() != 4 * n {
                return Err(bad(&loc, format!("raw_data has {} bytes, shape {shape:?} needs {}", t.raw_data.len(), 4 * n)));
            }
            t.raw_data.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
        } else {
            if t.float_data.len() != n {
                return Err(bad(&loc, format!("float_data has {} values, shape {shape:?} needs {n}", t.float_data.len())));
            }
            t.float_data.clone()
        };
        if values.iter().any(|v| !v.is_finite()) {
            return Err(bad(&loc, "holds a non-finite value".into()));
        }
        tensors.insert(t.name.clone(), (shape, values));
    }
    Ok(ActorFile { arch, tensors, metadata })
}

/// The PyTorch-order gate blocks of a recurrent weight read back from ONNX order.
pub(crate) fn gates_from_onnx(data: &[f32], kind: RnnKind, h: usize, cols: usize) -> Vec<f32> {
    permute_gates(data, kind, h, cols, false)
}
