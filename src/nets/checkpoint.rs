//! Checkpoints: named tensors in a safetensors file plus one JSON metadata value.
//!
//! The file is plain safetensors, so PyTorch (`safetensors.torch.load_file`) and candle read it
//! as is. Tensor names are the dotted names of [`Module::visit`], usually under a prefix per
//! component (`"actor.0.weight"`, `"normalizer.mean"`, `"optim.state.actor.0.weight.exp_avg"`).
//!
//! Metadata: safetensors allows a `__metadata__` map of strings. [`Checkpoint::metadata`] (any
//! JSON value: iteration, RNG seeds and stream positions, config digest, …) is stored there as
//! one JSON string under the key [`METADATA_KEY`]; `"format": "pt"` is added so that Hugging Face
//! tools recognise the file. A file without the key loads with `metadata = null`.
//!
//! Integer state (step counts, sample counts) is kept exactly in `I64` tensors
//! ([`AnyTensor::I64`]); a `u64` RNG word that may exceed `i64::MAX` can be stored bit-cast or in
//! the metadata JSON as a string.
//!
//! Loading never panics on a bad file: a missing, empty, truncated or non-safetensors file, a
//! corrupt header or metadata, or an unsupported dtype is an [`Error`] naming the file.

use super::module::Module;
use super::real::Real;
use super::tensor::Tensor;
use crate::{Error, Result};
use safetensors::tensor::{Dtype, SafeTensors, View};
use std::any::Any;
use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap, HashSet};
use std::io::Write;
use std::path::{Path, PathBuf};

/// Key of the `__metadata__` entry that holds [`Checkpoint::metadata`] as a JSON string.
pub const METADATA_KEY: &str = "legged_rl";

/// A tensor of one of the element types a checkpoint holds.
#[derive(Clone, Debug, PartialEq)]
pub enum AnyTensor {
    F32(Tensor<f32>),
    F64(Tensor<f64>),
    /// Exact integers (step counts, sample counts). `data.len()` is the product of `shape`.
    I64 {
        shape: Vec<usize>,
        data: Vec<i64>,
    },
    /// Opaque bytes (a serialized env state, see [`Env::save_state`](crate::envs::Env::save_state)).
    U8 {
        shape: Vec<usize>,
        data: Vec<u8>,
    },
}

impl AnyTensor {
    /// Wraps a tensor of any [`Real`] type: `f32` and `f64` keep their precision; another
    /// `Real` type (none exists in this crate) is widened to `F64`.
    pub fn from_real<T: Real>(t: Tensor<T>) -> AnyTensor {
        let mut slot = Some(t);
        let any: &mut dyn Any = &mut slot;
        if let Some(t) = any.downcast_mut::<Option<Tensor<f32>>>().and_then(Option::take) {
            return AnyTensor::F32(t);
        }
        let any: &mut dyn Any = &mut slot;
        if let Some(t) = any.downcast_mut::<Option<Tensor<f64>>>().and_then(Option::take) {
            return AnyTensor::F64(t);
        }
        match slot {
            Some(t) => AnyTensor::F64(t.cast()),
            None => AnyTensor::F64(Tensor::zeros(&[0])), // not reachable: no downcast took it
        }
    }
    /// A 1-D integer tensor.
    pub fn i64_vec(data: Vec<i64>) -> AnyTensor {
        AnyTensor::I64 { shape: vec![data.len()], data }
    }
    /// A 1-D byte tensor.
    pub fn u8_vec(data: Vec<u8>) -> AnyTensor {
        AnyTensor::U8 { shape: vec![data.len()], data }
    }
    /// The tensor as `Tensor<T>` if its dtype is `T`'s.
    pub fn as_real<T: Real>(&self) -> Option<&Tensor<T>> {
        match self {
            AnyTensor::F32(t) => (t as &dyn Any).downcast_ref::<Tensor<T>>(),
            AnyTensor::F64(t) => (t as &dyn Any).downcast_ref::<Tensor<T>>(),
            AnyTensor::I64 { .. } | AnyTensor::U8 { .. } => None,
        }
    }
    /// The bytes of a `U8` tensor.
    pub fn as_u8(&self) -> Option<&[u8]> {
        match self {
            AnyTensor::U8 { data, .. } => Some(data),
            _ => None,
        }
    }
    /// The integer data of an `I64` tensor.
    pub fn as_i64(&self) -> Option<&[i64]> {
        match self {
            AnyTensor::I64 { data, .. } => Some(data),
            _ => None,
        }
    }
    /// The safetensors dtype name: `"F32"`, `"F64"`, `"I64"` or `"U8"`.
    pub fn dtype(&self) -> &'static str {
        match self {
            AnyTensor::F32(_) => "F32",
            AnyTensor::F64(_) => "F64",
            AnyTensor::I64 { .. } => "I64",
            AnyTensor::U8 { .. } => "U8",
        }
    }
    pub fn shape(&self) -> &[usize] {
        match self {
            AnyTensor::F32(t) => t.shape(),
            AnyTensor::F64(t) => t.shape(),
            AnyTensor::I64 { shape, .. } => shape,
            AnyTensor::U8 { shape, .. } => shape,
        }
    }
    /// Number of elements.
    pub fn len(&self) -> usize {
        match self {
            AnyTensor::F32(t) => t.len(),
            AnyTensor::F64(t) => t.len(),
            AnyTensor::I64 { data, .. } => data.len(),
            AnyTensor::U8 { data, .. } => data.len(),
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn st_dtype(&self) -> Dtype {
        match self {
            AnyTensor::F32(_) => Dtype::F32,
            AnyTensor::F64(_) => Dtype::F64,
            AnyTensor::I64 { .. } => Dtype::I64,
            AnyTensor::U8 { .. } => Dtype::U8,
        }
    }
    fn le_bytes(&self) -> Vec<u8> {
        match self {
            AnyTensor::F32(t) => t.data().iter().flat_map(|v| v.to_le_bytes()).collect(),
            AnyTensor::F64(t) => t.data().iter().flat_map(|v| v.to_le_bytes()).collect(),
            AnyTensor::I64 { data, .. } => data.iter().flat_map(|v| v.to_le_bytes()).collect(),
            AnyTensor::U8 { data, .. } => data.clone(),
        }
    }
}

impl From<Tensor<f32>> for AnyTensor {
    fn from(t: Tensor<f32>) -> Self {
        AnyTensor::F32(t)
    }
}
impl From<Tensor<f64>> for AnyTensor {
    fn from(t: Tensor<f64>) -> Self {
        AnyTensor::F64(t)
    }
}

/// Named tensors (ordered by name) and a JSON metadata value; see the module docs for the
/// file layout. Two checkpoints are equal when their tensors and metadata are, wherever they
/// were loaded from.
#[derive(Clone, Debug, Default)]
pub struct Checkpoint {
    tensors: BTreeMap<String, AnyTensor>,
    /// Free-form run state (iteration, RNG state, …); `null` when absent.
    pub metadata: serde_json::Value,
    /// The file this checkpoint was loaded from, named in errors.
    source: Option<PathBuf>,
}

impl PartialEq for Checkpoint {
    fn eq(&self, o: &Self) -> bool {
        self.tensors == o.tensors && self.metadata == o.metadata
    }
}

/// One tensor's bytes in the form the safetensors serializer wants.
struct Raw<'a> {
    dtype: Dtype,
    shape: &'a [usize],
    bytes: Vec<u8>,
}

impl View for Raw<'_> {
    fn dtype(&self) -> Dtype {
        self.dtype
    }
    fn shape(&self) -> &[usize] {
        self.shape
    }
    fn data(&self) -> Cow<'_, [u8]> {
        Cow::Borrowed(&self.bytes)
    }
    fn data_len(&self) -> usize {
        self.bytes.len()
    }
}

impl Checkpoint {
    pub fn new() -> Self {
        Self::default()
    }
    /// Adds or replaces a tensor.
    pub fn insert(&mut self, name: impl Into<String>, t: impl Into<AnyTensor>) {
        self.tensors.insert(name.into(), t.into());
    }
    /// Adds or replaces a tensor of any [`Real`] type.
    pub fn insert_real<T: Real>(&mut self, name: impl Into<String>, t: Tensor<T>) {
        self.tensors.insert(name.into(), AnyTensor::from_real(t));
    }
    pub fn get(&self, name: &str) -> Option<&AnyTensor> {
        self.tensors.get(name)
    }
    pub fn remove(&mut self, name: &str) -> Option<AnyTensor> {
        self.tensors.remove(name)
    }
    pub fn contains(&self, name: &str) -> bool {
        self.tensors.contains_key(name)
    }
    pub fn len(&self) -> usize {
        self.tensors.len()
    }
    pub fn is_empty(&self) -> bool {
        self.tensors.is_empty()
    }
    /// All `(name, tensor)` pairs in name order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &AnyTensor)> {
        self.tensors.iter().map(|(k, v)| (k.as_str(), v))
    }
    /// Names equal to `prefix` or starting with `prefix.`, in name order.
    pub fn names_under<'a>(&'a self, prefix: &'a str) -> impl Iterator<Item = &'a str> + 'a {
        self.tensors.keys().map(String::as_str).filter(move |n| prefix.is_empty() || super::module::is_under(n, prefix))
    }
    /// The file this checkpoint came from, if it was loaded from one.
    pub fn source(&self) -> Option<&Path> {
        self.source.as_deref()
    }
    /// The path named in errors: the source file, or `<in-memory checkpoint>`.
    pub(crate) fn err_path(&self) -> PathBuf {
        self.source.clone().unwrap_or_else(|| PathBuf::from("<in-memory checkpoint>"))
    }
    /// A mismatch error naming this checkpoint's file.
    pub(crate) fn mismatch(&self, mismatches: Vec<String>) -> Error {
        Error::Mismatch { path: self.err_path(), mismatches }
    }

    /// The tensor `name` as `Tensor<T>`; an [`Error::Mismatch`] if it is missing or of
    /// another dtype.
    pub fn real<T: Real>(&self, name: &str) -> Result<&Tensor<T>> {
        match self.tensors.get(name) {
            None => Err(self.mismatch(vec![format!("missing tensor `{name}`")])),
            Some(t) => t
                .as_real::<T>()
                .ok_or_else(|| self.mismatch(vec![format!("tensor `{name}`: dtype {} in checkpoint, expected {}", t.dtype(), T::DTYPE)])),
        }
    }
    /// The bytes of tensor `name`; an [`Error::Mismatch`] if it is missing or not `U8`.
    pub fn bytes(&self, name: &str) -> Result<&[u8]> {
        match self.tensors.get(name) {
            None => Err(self.mismatch(vec![format!("missing tensor `{name}`")])),
            Some(t) => {
                t.as_u8().ok_or_else(|| self.mismatch(vec![format!("tensor `{name}`: dtype {} in checkpoint, expected U8", t.dtype())]))
            }
        }
    }
    /// The integer data of tensor `name`; an [`Error::Mismatch`] if it is missing or not `I64`.
    pub fn i64s(&self, name: &str) -> Result<&[i64]> {
        match self.tensors.get(name) {
            None => Err(self.mismatch(vec![format!("missing tensor `{name}`")])),
            Some(t) => {
                t.as_i64().ok_or_else(|| self.mismatch(vec![format!("tensor `{name}`: dtype {} in checkpoint, expected I64", t.dtype())]))
            }
        }
    }

    /// Copies every parameter of `module` in under `prefix` (names as [`Module::visit`] gives
    /// them with that prefix).
    pub fn insert_module<T: Real>(&mut self, prefix: &str, module: &dyn Module<T>) {
        module.visit(prefix, &mut |name, p| {
            self.tensors.insert(name.to_string(), AnyTensor::from_real(p.value.clone()));
        });
    }

    /// Loads the parameters of `module` from the tensors under `prefix`.
    ///
    /// Every parameter must be present with the module's dtype and shape, and every tensor
    /// under `prefix` must belong to a parameter. All violations (missing, unexpected, wrong
    /// dtype, wrong shape) are reported together in one [`Error::Mismatch`], and then the module
    /// is left unchanged. With an empty prefix every tensor of the checkpoint must belong to
    /// the module, so give each component its own prefix.
    pub fn load_module<T: Real>(&self, prefix: &str, module: &mut dyn Module<T>) -> Result<()> {
        let mut mismatches = Vec::new();
        let mut expected = HashSet::new();
        module.visit(prefix, &mut |name, p| {
            expected.insert(name.to_string());
            let want = p.value.shape();
            match self.tensors.get(name) {
                None => mismatches.push(format!("missing tensor `{name}` (model has {} {want:?})", T::DTYPE)),
                Some(t) => {
                    let dtype_ok = t.as_real::<T>().is_some();
                    let shape_ok = t.shape() == want;
                    if !dtype_ok || !shape_ok {
                        let what = match (dtype_ok, shape_ok) {
                            (false, true) => "wrong dtype",
                            (true, false) => "wrong shape",
                            _ => "wrong dtype and shape",
                        };
                        mismatches.push(format!(
                            "tensor `{name}`: {what}: checkpoint has {} {:?}, model expects {} {want:?}",
                            t.dtype(),
                            t.shape(),
                            T::DTYPE
                        ));
                    }
                }
            }
        });
        for name in self.names_under(prefix) {
            if !expected.contains(name) {
                let t = &self.tensors[name];
                mismatches.push(format!("unexpected tensor `{name}` ({} {:?}): the model has no such parameter", t.dtype(), t.shape()));
            }
        }
        if !mismatches.is_empty() {
            return Err(self.mismatch(mismatches));
        }
        module.visit_mut(prefix, &mut |name, p| {
            if let Some(t) = self.tensors.get(name).and_then(|t| t.as_real::<T>())
                && t.shape() == p.value.shape()
            {
                p.value.data_mut().copy_from_slice(t.data());
            }
        });
        Ok(())
    }

    /// The checkpoint as safetensors bytes.
    pub fn to_bytes(&self) -> Result<Vec<u8>> {
        let fail = |msg: String| Error::Format { path: self.err_path(), location: "serialize".into(), msg };
        if self.tensors.contains_key("__metadata__") {
            return Err(fail("a tensor may not be named `__metadata__` (reserved by safetensors)".into()));
        }
        let json = serde_json::to_string(&self.metadata).map_err(|e| fail(format!("metadata: {e}")))?;
        let meta = HashMap::from([(METADATA_KEY.to_string(), json), ("format".to_string(), "pt".to_string())]);
        let views: Vec<(&str, Raw)> =
            self.tensors.iter().map(|(n, t)| (n.as_str(), Raw { dtype: t.st_dtype(), shape: t.shape(), bytes: t.le_bytes() })).collect();
        safetensors::serialize(views, Some(meta)).map_err(|e| fail(e.to_string()))
    }

    /// Writes the checkpoint to `path` atomically: the bytes go to `<path>.tmp`, are flushed
    /// to disk, and the temporary file is then renamed over `path`. An interrupted save
    /// leaves any previous file at `path` intact. The parent directory must exist.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let bytes = self.to_bytes().map_err(|e| match e {
            Error::Format { location, msg, .. } => Error::Format { path: path.to_path_buf(), location, msg },
            e => e,
        })?;
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        let tmp = PathBuf::from(tmp);
        let written = (|| {
            let mut f = std::fs::File::create(&tmp)?;
            f.write_all(&bytes)?;
            f.sync_all()
        })();
        if let Err(e) = written {
            let _ = std::fs::remove_file(&tmp);
            return Err(Error::io(&tmp, e));
        }
        if let Err(e) = std::fs::rename(&tmp, path) {
            let _ = std::fs::remove_file(&tmp);
            return Err(Error::io(path, e));
        }
        Ok(())
    }

    /// Reads a checkpoint written by [`Checkpoint::save`] or by any safetensors writer whose
    /// tensors are F32, F64, I64 or U8.
    pub fn load(path: impl AsRef<Path>) -> Result<Checkpoint> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::parse(&bytes, path.to_path_buf())
    }

    /// Parses safetensors bytes; errors name `<bytes>` as the file.
    pub fn from_bytes(bytes: &[u8]) -> Result<Checkpoint> {
        let mut ck = Self::parse(bytes, PathBuf::from("<bytes>"))?;
        ck.source = None;
        Ok(ck)
    }

    fn parse(bytes: &[u8], path: PathBuf) -> Result<Checkpoint> {
        let format = |location: String, msg: String| Error::Format { path: path.clone(), location, msg };
        if bytes.is_empty() {
            return Err(format("file".into(), "empty file, not a safetensors checkpoint".into()));
        }
        let st = SafeTensors::deserialize(bytes)
            .map_err(|e| format("header".into(), format!("not a valid safetensors file ({e}); truncated or corrupt?")))?;
        let mut tensors = BTreeMap::new();
        for (name, view) in st.tensors() {
            let shape = view.shape().to_vec();
            let data = view.data();
            let t = match view.dtype() {
                Dtype::F32 => AnyTensor::F32(Tensor::from_parts(shape, le_values(data, f32::from_le_bytes))),
                Dtype::F64 => AnyTensor::F64(Tensor::from_parts(shape, le_values(data, f64::from_le_bytes))),
                Dtype::I64 => AnyTensor::I64 { shape, data: le_values(data, i64::from_le_bytes) },
                Dtype::U8 => AnyTensor::U8 { shape, data: data.to_vec() },
                other => {
                    return Err(format(format!("tensor `{name}`"), format!("dtype {other} is not supported (F32, F64, I64, U8 are)")));
                }
            };
            tensors.insert(name, t);
        }
        let metadata = match st_metadata(bytes).and_then(|m| m.get(METADATA_KEY).cloned()) {
            None => serde_json::Value::Null,
            Some(s) => serde_json::from_str(&s).map_err(|e| format(format!("metadata `{METADATA_KEY}`"), format!("invalid JSON: {e}")))?,
        };
        Ok(Checkpoint { tensors, metadata, source: Some(path) })
    }
}

/// The `__metadata__` map of an already validated safetensors buffer.
fn st_metadata(bytes: &[u8]) -> Option<HashMap<String, String>> {
    SafeTensors::read_metadata(bytes).ok().and_then(|(_, m)| m.metadata().clone())
}

/// Decodes little-endian values of `N` bytes each (the length was validated by safetensors;
/// a ragged tail, which cannot occur, would be dropped rather than panic).
fn le_values<V, const N: usize>(bytes: &[u8], f: fn([u8; N]) -> V) -> Vec<V> {
    bytes.chunks_exact(N).map(|c| f(c.try_into().unwrap_or([0; N]))).collect()
}

#[cfg(test)]
mod tests;
