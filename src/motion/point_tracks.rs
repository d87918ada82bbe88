//! Point-tracker outputs saved as numpy arrays (`.npz` archives or sets of `.npy` files),
//! read into [`KeypointTracks`] (`reference/environments.md` §11).
//!
//! The trackers have no file format of their own; what is read is what their Python
//! outputs become after `np.savez(…)` / `np.save(…)`. Arrays are found by name (the entry
//! name in an `.npz`, the file stem of a `.npy`):
//! - positions: `tracks` or `pred_tracks`, float32/float64, `x, y` in input pixels, in the
//!   layout the caller names ([`TrackLayout`]): CoTracker `[T, N, 2]`, TAPIR `[N, T, 2]`,
//!   either with an optional leading batch axis of 1;
//! - visibility, one of: `visibility`, `pred_visibility`, `visibles` or `visible` — bool or
//!   integer flags (visible ≠ 0, confidence 1) or float probabilities in `[0, 1]` (visible
//!   when > 0.5, confidence = the probability); or else `occlusion` / `occluded` — integer or
//!   bool flags (visible = 0), or TAPIR's float logits, where the visible probability is
//!   `p = 1 − σ(occlusion)`, times `1 − σ(expected_dist)` when an `expected_dist` array is
//!   present, and the point is visible when `p > 0.5` (confidence `p`). Without any of these
//!   every point is visible with confidence 1. Visibility arrays are `[T, N]` / `[N, T]`
//!   as the positions, with an optional leading batch axis of 1 and trailing axis of 1.
//!
//! An invisible point, and one whose position is `NaN`, is missing. What the arrays do not
//! say — the layout, point names, frame rate — comes from a [`TrackMeta`], built in code or
//! read from a JSON sidecar beside the array file.

use std::path::{Path, PathBuf};

use serde_json::Value;

use super::keypoints::KeypointTracks;
use super::npy::{self, Array, Values};
use crate::error::{Error, Result};

/// Axis order of a point-track array.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackLayout {
    /// `[T, N, 2]` (CoTracker `pred_tracks`); sidecar name `"t_n_2"`.
    TimeFirst,
    /// `[N, T, 2]` (TAPIR `tracks`); sidecar name `"n_t_2"`.
    PointFirst,
}

impl TrackLayout {
    /// The sidecar spelling: `"t_n_2"` or `"n_t_2"`.
    pub fn as_str(self) -> &'static str {
        match self {
            TrackLayout::TimeFirst => "t_n_2",
            TrackLayout::PointFirst => "n_t_2",
        }
    }
}

/// Which tracker's arrays the writers produce.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TrackStyle {
    /// `pred_tracks` float32 `[1, T, N, 2]` and `pred_visibility` bool `[1, T, N]`.
    /// Confidences read back as 1.
    CoTracker,
    /// `tracks` float32 `[1, N, T, 2]`, `occlusion` and `expected_dist` float32 logits
    /// `[1, N, T]` chosen so that the visible probability equals the confidence (within
    /// 1e-6). Present points with confidence ≤ 0.5 read back as missing.
    Tapir,
}

impl TrackStyle {
    /// The layout of this tracker's position array.
    pub fn layout(self) -> TrackLayout {
        match self {
            TrackStyle::CoTracker => TrackLayout::TimeFirst,
            TrackStyle::Tapir => TrackLayout::PointFirst,
        }
    }
}

/// What the track arrays do not say. As a JSON sidecar (`<array file>.json`, e.g.
/// `tracks.npz.json`): `{"layout": "t_n_2" | "n_t_2", "names": ["nose", …], "fps": 30}`, with
/// `layout` required and no other keys.
#[derive(Clone, Debug, PartialEq)]
pub struct TrackMeta {
    /// Axis order of the position array.
    pub layout: TrackLayout,
    /// Point names `[N]`; `None` names them `p0, p1, …`.
    pub names: Option<Vec<String>>,
    /// Video frame rate, frames per second (finite, > 0).
    pub fps: Option<f32>,
}

impl TrackMeta {
    /// A layout with no names and no frame rate.
    pub fn new(layout: TrackLayout) -> Self {
        TrackMeta { layout, names: None, fps: None }
    }

    /// Where the sidecar of `array_file` lives: the full file name plus `.json`.
    pub fn sidecar_path(array_file: &Path) -> PathBuf {
        let mut name = array_file.file_name().map(|s| s.to_os_string()).unwrap_or_default();
        name.push(".json");
        array_file.with_file_name(name)
    }

    /// Reads the sidecar of `array_file` ([`Self::sidecar_path`]).
    pub fn read_sidecar(array_file: &Path) -> Result<Self> {
        let path = Self::sidecar_path(array_file);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        Self::from_sidecar_str(&text, &path)
    }

    /// Parses sidecar JSON `text` (reported as `path`). Errors name the line and column of a
    /// syntax error, or the key at fault.
    pub fn from_sidecar_str(text: &str, path: &Path) -> Result<Self> {
        let err = |location: String, msg: String| Error::Format { path: path.to_path_buf(), location, msg };
        let v: Value = serde_json::from_str(text)
            .map_err(|e| err(format!("line {}, column {}", e.line(), e.column()), format!("not valid JSON: {e}")))?;
        let obj = v.as_object().ok_or_else(|| err("top level".into(), "expected a JSON object".into()))?;
        if let Some(k) = obj.keys().find(|k| !["layout", "names", "fps"].contains(&k.as_str())) {
            return Err(err(format!("key `{k}`"), "unknown key (expected layout, names, fps)".into()));
        }
        let layout = match obj.get("layout") {
            None => return Err(err("key `layout`".into(), "missing (\"t_n_2\" or \"n_t_2\")".into())),
            Some(Value::String(s)) if s == "t_n_2" => TrackLayout::TimeFirst,
            Some(Value::String(s)) if s == "n_t_2" => TrackLayout::PointFirst,
            Some(other) => return Err(err("key `layout`".into(), format!("expected \"t_n_2\" or \"n_t_2\", found {other}"))),
        };
        let names = match obj.get("names") {
            None | Some(Value::Null) => None,
            Some(Value::Array(a)) => Some(
                a.iter()
                    .enumerate()
                    .map(|(i, x)| match x {
                        Value::String(s) if !s.is_empty() => Ok(s.clone()),
                        _ => Err(err(format!("key `names`, item {i}"), format!("expected a non-empty string, found {x}"))),
                    })
                    .collect::<Result<Vec<_>>>()?,
            ),
            Some(other) => return Err(err("key `names`".into(), format!("expected a list of strings, found {other}"))),
        };
        let fps = match obj.get("fps") {
            None | Some(Value::Null) => None,
            Some(x) => match x.as_f64() {
                Some(f) if f > 0.0 && (f as f32).is_finite() => Some(f as f32),
                _ => return Err(err("key `fps`".into(), format!("expected a number > 0, found {x}"))),
            },
        };
        Ok(TrackMeta { layout, names, fps })
    }

    /// The sidecar JSON of this metadata.
    pub fn to_sidecar_json(&self) -> String {
        let mut obj = serde_json::Map::new();
        obj.insert("layout".into(), self.layout.as_str().into());
        if let Some(n) = &self.names {
            obj.insert("names".into(), n.clone().into());
        }
        if let Some(f) = self.fps {
            obj.insert("fps".into(), f64::from(f).into());
        }
        serde_json::to_string_pretty(&Value::Object(obj)).unwrap_or_default() + "\n"
    }

    /// Writes the sidecar of `array_file`.
    pub fn write_sidecar(&self, array_file: &Path) -> Result<()> {
        npy::write_file(&Self::sidecar_path(array_file), self.to_sidecar_json().as_bytes())
    }
}

const TRACKS: [&str; 2] = ["tracks", "pred_tracks"];
const VISIBILITY: [&str; 4] = ["visibility", "pred_visibility", "visibles", "visible"];
const OCCLUSION: [&str; 2] = ["occlusion", "occluded"];
const EXPECTED_DIST: &str = "expected_dist";

impl KeypointTracks {
    /// Reads point tracks from an `.npz` archive (array names in the module doc).
    pub fn read_npz_tracks(path: &Path, meta: &TrackMeta) -> Result<Self> {
        from_arrays(&npy::read_npz(path)?, path, meta)
    }

    /// Parses the `.npz` image `bytes` (reported as `path`), as [`Self::read_npz_tracks`].
    pub fn from_npz_bytes(bytes: &[u8], path: &Path, meta: &TrackMeta) -> Result<Self> {
        from_arrays(&npy::parse_npz(bytes, path)?, path, meta)
    }

    /// Reads point tracks from `.npy` files, each array named by its file stem
    /// (`out/pred_tracks.npy`, `out/pred_visibility.npy`). An error inside one file names
    /// that file; one between arrays (shapes that disagree, a value that is not a
    /// probability) names the first file and the array.
    pub fn read_npy_tracks(files: &[&Path], meta: &TrackMeta) -> Result<Self> {
        let arrays = files.iter().map(|p| npy::read_npy(p)).collect::<Result<Vec<_>>>()?;
        from_arrays(&arrays, files.first().copied().unwrap_or(Path::new("")), meta)
    }

    /// The [`TrackMeta`] that describes this tracker's arrays of these tracks.
    pub fn track_meta(&self, style: TrackStyle) -> TrackMeta {
        TrackMeta { layout: style.layout(), names: Some(self.names.clone()), fps: self.fps }
    }

    /// The named `.npy` images of these tracks as `style` leaves them (see [`TrackStyle`]);
    /// missing points have `NaN` positions. Errors if [`Self::validate`] fails.
    pub fn track_arrays(&self, style: TrackStyle) -> Result<Vec<(&'static str, Vec<u8>)>> {
        self.validate()?;
        let (t, n) = (self.num_frames(), self.num_points());
        // Index into the [T × N] storage of the array position `a` of a [A, B] plane.
        let order: Vec<usize> = match style.layout() {
            TrackLayout::TimeFirst => (0..t * n).collect(),
            TrackLayout::PointFirst => (0..n).flat_map(|p| (0..t).map(move |f| f * n + p)).collect(),
        };
        let pos: Vec<f32> = order.iter().flat_map(|&i| self.xy[i]).collect();
        let present = |i: usize| !self.xy[i][0].is_nan();
        Ok(match style {
            TrackStyle::CoTracker => {
                let vis: Vec<bool> = order.iter().map(|&i| present(i)).collect();
                vec![
                    ("pred_tracks", npy::npy_bytes(&[1, t, n, 2], Values::F32(&pos))?),
                    ("pred_visibility", npy::npy_bytes(&[1, t, n], Values::Bool(&vis))?),
                ]
            }
            TrackStyle::Tapir => {
                // σ(−occlusion) = p exactly when occlusion = ln((1 − p)/p); expected_dist is
                // so negative that 1 − σ(expected_dist) rounds to 1.
                let occ: Vec<f32> = order
                    .iter()
                    .map(|&i| {
                        let p = f64::from(self.confidence[i]).clamp(1e-9, 1.0 - 1e-9);
                        if present(i) { ((1.0 - p) / p).ln() as f32 } else { 30.0 }
                    })
                    .collect();
                let dist = vec![-40.0f32; order.len()];
                vec![
                    ("tracks", npy::npy_bytes(&[1, n, t, 2], Values::F32(&pos))?),
                    ("occlusion", npy::npy_bytes(&[1, n, t], Values::F32(&occ))?),
                    ("expected_dist", npy::npy_bytes(&[1, n, t], Values::F32(&dist))?),
                ]
            }
        })
    }

    /// Writes [`Self::track_arrays`] as one `.npz` archive.
    pub fn write_npz_tracks(&self, path: &Path, style: TrackStyle) -> Result<()> {
        let arrays = self.track_arrays(style)?;
        let entries: Vec<(&str, Vec<u8>)> = arrays.into_iter().collect();
        npy::write_file(path, &npy::npz_bytes(&entries)?)
    }

    /// Writes [`Self::track_arrays`] as `<dir>/<array>.npy` files; returns their paths.
    pub fn write_npy_tracks(&self, dir: &Path, style: TrackStyle) -> Result<Vec<PathBuf>> {
        let mut paths = Vec::new();
        for (name, bytes) in self.track_arrays(style)? {
            let p = dir.join(format!("{name}.npy"));
            npy::write_file(&p, &bytes)?;
            paths.push(p);
        }
        Ok(paths)
    }
}

/// The shape `[A, B]` of a visibility-like array once a leading and a trailing axis of 1
/// are dropped.
fn plane_shape(shape: &[usize]) -> &[usize] {
    let mut s = shape;
    if s.len() > 2 && s[0] == 1 {
        s = &s[1..];
    }
    if s.len() > 2 && s[s.len() - 1] == 1 {
        s = &s[..s.len() - 1];
    }
    s
}

fn find<'a>(arrays: &'a [Array], names: &[&str]) -> Option<&'a Array> {
    names.iter().find_map(|n| arrays.iter().find(|a| a.name == *n))
}

/// σ(−x) = 1 − σ(x), stable for large |x|.
fn one_minus_sigmoid(x: f64) -> f64 {
    1.0 / (1.0 + x.exp())
}

fn from_arrays(arrays: &[Array], path: &Path, meta: &TrackMeta) -> Result<KeypointTracks> {
    let err = |location: String, msg: String| Error::Format { path: path.to_path_buf(), location, msg };
    let tracks = find(arrays, &TRACKS).ok_or_else(|| {
        let found: Vec<&str> = arrays.iter().map(|a| a.name.as_str()).collect();
        err("arrays".into(), format!("no position array `tracks` or `pred_tracks` (found: {})", found.join(", ")))
    })?;
    let want = match meta.layout {
        TrackLayout::TimeFirst => "[T, N, 2] or [1, T, N, 2] (TrackLayout::TimeFirst)",
        TrackLayout::PointFirst => "[N, T, 2] or [1, N, T, 2] (TrackLayout::PointFirst)",
    };
    let dims = match &tracks.shape[..] {
        [1, a, b, 2] | [a, b, 2] => [*a, *b],
        [k, _, _, 2] => {
            return Err(err(tracks.location(), format!("shape {:?}: a batch of {k} videos (only batch 1 is read)", tracks.shape)));
        }
        _ => return Err(err(tracks.location(), format!("shape {:?}: expected {want}", tracks.shape))),
    };
    if !tracks.dtype.is_float() {
        return Err(err(tracks.location(), format!("dtype {}: expected float32 or float64 pixels", tracks.dtype.numpy_name())));
    }
    let (t, n) = match meta.layout {
        TrackLayout::TimeFirst => (dims[0], dims[1]),
        TrackLayout::PointFirst => (dims[1], dims[0]),
    };
    // Position of (frame f, point p) in a plane [A, B] of this layout.
    let plane = |f: usize, p: usize| match meta.layout {
        TrackLayout::TimeFirst => f * n + p,
        TrackLayout::PointFirst => p * t + f,
    };
    let index_text = |f: usize, p: usize| match meta.layout {
        TrackLayout::TimeFirst => format!("[{f}, {p}]"),
        TrackLayout::PointFirst => format!("[{p}, {f}]"),
    };
    let check_plane = |a: &Array| -> Result<()> {
        if plane_shape(&a.shape) != dims {
            return Err(err(a.location(), format!("shape {:?} does not match the positions' {:?} ({})", a.shape, dims, tracks.name)));
        }
        Ok(())
    };
    let visibility = find(arrays, &VISIBILITY);
    let occlusion = find(arrays, &OCCLUSION);
    let dist = arrays.iter().find(|a| a.name == EXPECTED_DIST);
    for a in [visibility, occlusion, dist].into_iter().flatten() {
        check_plane(a)?;
    }
    if let Some(d) = dist
        && occlusion.is_none()
        && visibility.is_none()
    {
        return Err(err(d.location(), "`expected_dist` without an `occlusion` array".into()));
    }
    if let Some(d) = dist
        && !d.dtype.is_float()
    {
        return Err(err(d.location(), format!("dtype {}: expected float logits", d.dtype.numpy_name())));
    }
    // Visible probability of (frame f, point p), or the reason it is malformed.
    let probability = |f: usize, p: usize| -> Result<f64> {
        let i = plane(f, p);
        let value = |a: &Array| -> Result<f64> {
            let v = a.data.get(i).copied().unwrap_or(f64::NAN);
            if v.is_nan() {
                return Err(err(a.location(), format!("element {}: NaN", index_text(f, p))));
            }
            Ok(v)
        };
        if let Some(v) = visibility {
            let x = value(v)?;
            if !v.dtype.is_float() {
                return Ok(if x != 0.0 { 1.0 } else { 0.0 });
            }
            if !(0.0..=1.0).contains(&x) {
                return Err(err(v.location(), format!("element {}: probability {x} outside [0, 1]", index_text(f, p))));
            }
            return Ok(x);
        }
        if let Some(o) = occlusion {
            let x = value(o)?;
            if !o.dtype.is_float() {
                return Ok(if x == 0.0 { 1.0 } else { 0.0 });
            }
            let d = match dist {
                Some(d) => one_minus_sigmoid(value(d)?),
                None => 1.0,
            };
            return Ok(one_minus_sigmoid(x) * d);
        }
        Ok(1.0)
    };
    let names = match &meta.names {
        Some(names) if names.len() != n => {
            return Err(err("names (TrackMeta or sidecar)".into(), format!("{} names for {n} points in {}", names.len(), tracks.name)));
        }
        Some(names) => names.clone(),
        None => (0..n).map(|p| format!("p{p}")).collect(),
    };
    if meta.fps.is_some_and(|f| !(f > 0.0 && f.is_finite())) {
        return Err(err("fps (TrackMeta or sidecar)".into(), format!("{:?} is not a frame rate > 0", meta.fps)));
    }
    let mut out = KeypointTracks::new(names, t);
    out.fps = meta.fps;
    for f in 0..t {
        for p in 0..n {
            let k = 2 * plane(f, p);
            let (x, y) = (tracks.data.get(k).copied(), tracks.data.get(k + 1).copied());
            let (Some(x), Some(y)) = (x, y) else { continue };
            if x.is_infinite() || y.is_infinite() || (x as f32).is_infinite() || (y as f32).is_infinite() {
                return Err(err(tracks.location(), format!("element {}: position ({x}, {y}) is not finite", index_text(f, p))));
            }
            let prob = probability(f, p)?;
            // A visible point without a position (NaN) is missing all the same.
            if !x.is_nan() && !y.is_nan() && prob > 0.5 {
                out.set(f, p, [x as f32, y as f32], prob as f32);
            }
        }
    }
    if let Err(Error::Invalid { msg, .. }) = out.validate() {
        return Err(err("names (TrackMeta or sidecar)".into(), msg));
    }
    Ok(out)
}

/// Reads the track arrays of `.npy` images given as `(array name, bytes)`, as
/// [`KeypointTracks::read_npy_tracks`] reads files (for tests that need no files).
#[cfg(test)]
pub(crate) fn from_npy_images(images: &[(&str, &[u8])], path: &Path, meta: &TrackMeta) -> Result<KeypointTracks> {
    let arrays = images.iter().map(|(name, b)| npy::parse_npy(b, path, name)).collect::<Result<Vec<_>>>()?;
    from_arrays(&arrays, path, meta)
}
