//! What a video-to-motion pipeline knows about the camera besides the keypoints: depth maps
//! ([`DepthMap`]), pinhole intrinsics ([`Intrinsics`]) and the camera trajectory in the TUM
//! format ([`CameraTrajectory`]).
//!
//! Conventions shared by all three (and by [`super::KeypointTracks`]):
//! - Pixels: origin at the top-left corner, `x` (column) to the right, `y` (row) down, pixel
//!   centres at whole numbers (OpenCV), so pixel `(u, v)` covers `[u − ½, u + ½) × [v − ½, v + ½)`.
//! - Camera frame: OpenCV's, `x` right, `y` down, `z` forward along the optical axis, metres.
//!   A pixel `(x, y)` at depth `z` is the camera-frame point
//!   `((x − cx)·z/fx, (y − cy)·z/fy, z)`; depth is this `z`, not the distance along the ray.
//! - Poses map camera-frame points to the world: `p_world = R(q)·p_cam + t`, with `q` the
//!   unit quaternion `x, y, z, w` (`w ≥ 0`, as in [`super::clip`]).

use std::io::Cursor;
use std::path::Path;

use serde_json::Value;

use super::clip::{normalize_quat, slerp};
use super::npy::{self, Dtype, Values};
use crate::error::{Error, Result};

fn format_err(path: &Path, location: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Format { path: path.to_path_buf(), location: location.into(), msg: msg.into() }
}

/// A depth image: `height` rows × `width` columns, row-major (`data[v·width + u]`), depth
/// `z` in metres along the optical axis; `NaN` where there is no depth. Every stored value
/// is `NaN` or finite and > 0.
#[derive(Clone, Debug, PartialEq)]
pub struct DepthMap {
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// `[height × width]` depths, m; `NaN` = no depth.
    pub data: Vec<f32>,
}

impl DepthMap {
    /// Units per metre of 16-bit depth PNGs in millimetres (most RGB-D sensors; the TUM
    /// RGB-D benchmark uses 5000).
    pub const MILLIMETRES: f32 = 1000.0;

    /// A `width × height` map with no depth anywhere.
    pub fn new(width: usize, height: usize) -> Self {
        DepthMap { width, height, data: vec![f32::NAN; width * height] }
    }

    /// Depth of pixel `(u, v)` (column, row); `NaN` outside the image or where there is none.
    pub fn at(&self, u: usize, v: usize) -> f32 {
        if u >= self.width || v >= self.height {
            return f32::NAN;
        }
        self.data.get(v * self.width + u).copied().unwrap_or(f32::NAN)
    }

    /// Whether `(x, y)` lies on the image: `[−½, width − ½) × [−½, height − ½)`.
    fn contains(&self, x: f32, y: f32) -> bool {
        x >= -0.5 && y >= -0.5 && x < self.width as f32 - 0.5 && y < self.height as f32 - 0.5
    }

    /// Depth of the pixel whose square holds `(x, y)`; `NaN` off the image or without depth.
    pub fn nearest(&self, x: f32, y: f32) -> f32 {
        if !self.contains(x, y) {
            return f32::NAN;
        }
        self.at(((x + 0.5).floor() as usize).min(self.width - 1), ((y + 0.5).floor() as usize).min(self.height - 1))
    }

    /// Bilinear blend of the (up to) four pixel centres around `(x, y)`; within half a pixel
    /// of the border the edge pixels are used. `NaN` off the image, or when any pixel with a
    /// non-zero weight has no depth (depth edges are not averaged across).
    pub fn bilinear(&self, x: f32, y: f32) -> f32 {
        if !self.contains(x, y) {
            return f32::NAN;
        }
        let xc = x.clamp(0.0, (self.width - 1) as f32);
        let yc = y.clamp(0.0, (self.height - 1) as f32);
        let (u0, v0) = (xc.floor() as usize, yc.floor() as usize);
        let (fx, fy) = (xc - u0 as f32, yc - v0 as f32);
        let (u1, v1) = ((u0 + 1).min(self.width - 1), (v0 + 1).min(self.height - 1));
        let mut sum = 0.0;
        for (u, v, w) in [(u0, v0, (1.0 - fx) * (1.0 - fy)), (u1, v0, fx * (1.0 - fy)), (u0, v1, (1.0 - fx) * fy), (u1, v1, fx * fy)] {
            if w > 0.0 {
                sum += w * self.at(u, v);
            }
        }
        sum
    }

    /// Reads a depth map by extension: `.png` (16-bit, millimetres) or `.npy` (see
    /// [`Self::from_npy_bytes`]).
    pub fn read(path: &Path) -> Result<Self> {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("png") => Self::read_png(path, Self::MILLIMETRES),
            Some("npy") => Self::read_npy(path),
            _ => Err(format_err(path, "file name", "expected a .png or .npy depth map")),
        }
    }

    /// Reads a 16-bit grayscale PNG with `units_per_metre` (e.g. [`Self::MILLIMETRES`]).
    pub fn read_png(path: &Path, units_per_metre: f32) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_png_bytes(&bytes, path, units_per_metre)
    }

    /// Parses a 16-bit grayscale PNG image `bytes` (reported as `path`); value 0 is no depth,
    /// value `k` is `k / units_per_metre` metres. Other colour types and bit depths are errors.
    pub fn from_png_bytes(bytes: &[u8], path: &Path, units_per_metre: f32) -> Result<Self> {
        if !(units_per_metre > 0.0 && units_per_metre.is_finite()) {
            return Err(Error::invalid("DepthMap::from_png_bytes", format!("units per metre {units_per_metre} must be > 0")));
        }
        let bad = |e: png::DecodingError| format_err(path, "PNG", format!("not a readable PNG: {e}"));
        let mut decoder = png::Decoder::new(Cursor::new(bytes));
        decoder.set_transformations(png::Transformations::IDENTITY);
        let mut reader = decoder.read_info().map_err(bad)?;
        let (color, depth) = reader.output_color_type();
        if color != png::ColorType::Grayscale || depth != png::BitDepth::Sixteen {
            return Err(format_err(path, "PNG header", format!("{color:?} {depth:?}-bit: expected a 16-bit grayscale depth image")));
        }
        // Deflate expands at most ~1032×: a header that claims more pixels than the file can
        // hold is refused before the buffer is allocated.
        let size = reader
            .output_buffer_size()
            .filter(|&s| s <= bytes.len().saturating_mul(1100).max(1 << 20))
            .ok_or_else(|| format_err(path, "PNG header", "image size larger than the file can hold"))?;
        let mut buf = vec![0u8; size];
        let info = reader.next_frame(&mut buf).map_err(bad)?;
        let (w, h) = (info.width as usize, info.height as usize);
        let mut data = Vec::with_capacity(w * h);
        for v in 0..h {
            let row = buf.get(v * info.line_size..v * info.line_size + 2 * w).ok_or_else(|| format_err(path, "PNG data", "short image"))?;
            data.extend(row.chunks_exact(2).map(|b| match u16::from_be_bytes([b[0], b[1]]) {
                0 => f32::NAN,
                k => k as f32 / units_per_metre,
            }));
        }
        Ok(DepthMap { width: w, height: h, data })
    }

    /// Reads a `.npy` depth map ([`Self::from_npy_bytes`]).
    pub fn read_npy(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
        Self::from_npy_bytes(&bytes, path)
    }

    /// Parses a `.npy` image: shape `[H, W]` (or `[H, W, 1]`, `[1, H, W]`); float32/float64 in
    /// metres, where `NaN`, ±∞ and 0 are no depth, or uint16 in millimetres, 0 = no depth.
    /// A negative depth is an error naming its element.
    pub fn from_npy_bytes(bytes: &[u8], path: &Path) -> Result<Self> {
        let a = npy::parse_npy(bytes, path, &npy::stem(path))?;
        let (h, w) = match a.shape[..] {
            [h, w] | [h, w, 1] | [1, h, w] => (h, w),
            _ => return Err(format_err(path, a.location(), format!("shape {:?}: expected [H, W]", a.shape))),
        };
        let scale = match a.dtype {
            Dtype::F32 | Dtype::F64 => 1.0,
            Dtype::U16 => 1.0 / Self::MILLIMETRES as f64,
            d => return Err(format_err(path, a.location(), format!("dtype {}: expected float32, float64 or uint16", d.numpy_name()))),
        };
        let mut data = Vec::with_capacity(a.data.len());
        for (i, &x) in a.data.iter().enumerate() {
            if x < 0.0 {
                return Err(format_err(path, a.location(), format!("element [{}, {}]: negative depth {x}", i / w.max(1), i % w.max(1))));
            }
            let z = (x * scale) as f32;
            data.push(if z > 0.0 && z.is_finite() { z } else { f32::NAN });
        }
        Ok(DepthMap { width: w, height: h, data })
    }

    fn check(&self, op: &'static str) -> Result<()> {
        if self.data.len() != self.width * self.height || self.width == 0 || self.height == 0 {
            return Err(Error::invalid(op, format!("{} values for {} × {} pixels", self.data.len(), self.width, self.height)));
        }
        Ok(())
    }

    /// The 16-bit grayscale PNG image of this map: `round(z · units_per_metre)`, at least 1
    /// for any depth; no depth, and depths past the 16-bit range, are written as 0 (as a
    /// sensor does out of range). Reads back within half a unit (a depth below half a unit
    /// reads back as one unit).
    pub fn png_bytes(&self, units_per_metre: f32) -> Result<Vec<u8>> {
        self.check("DepthMap::png_bytes")?;
        let err = |e: png::EncodingError| Error::invalid("DepthMap::png_bytes", e.to_string());
        let mut raw = Vec::with_capacity(2 * self.data.len());
        for &z in &self.data {
            let k = (z as f64 * units_per_metre as f64).round();
            let k = if k.is_finite() && z > 0.0 && k <= 65535.0 { k.max(1.0) as u16 } else { 0 };
            raw.extend(k.to_be_bytes());
        }
        let mut out = Vec::new();
        {
            let mut enc = png::Encoder::new(&mut out, self.width as u32, self.height as u32);
            enc.set_color(png::ColorType::Grayscale);
            enc.set_depth(png::BitDepth::Sixteen);
            let mut w = enc.write_header().map_err(err)?;
            w.write_image_data(&raw).map_err(err)?;
            w.finish().map_err(err)?;
        }
        Ok(out)
    }

    /// Writes [`Self::png_bytes`] to `path`.
    pub fn write_png(&self, path: &Path, units_per_metre: f32) -> Result<()> {
        npy::write_file(path, &self.png_bytes(units_per_metre)?)
    }

    /// The float32 `[H, W]` `.npy` image of this map (metres, `NaN` = no depth); reads back
    /// exactly.
    pub fn npy_bytes(&self) -> Result<Vec<u8>> {
        self.check("DepthMap::npy_bytes")?;
        npy::npy_bytes(&[self.height, self.width], Values::F32(&self.data))
    }

    /// Writes [`Self::npy_bytes`] to `path`.
    pub fn write_npy(&self, path: &Path) -> Result<()> {
        npy::write_file(path, &self.npy_bytes()?)
    }
}

/// Pinhole intrinsics in pixels. As a file (`.json` or `.toml`), exactly these keys:
/// `fx`, `fy` (focal lengths, > 0), `cx`, `cy` (principal point, pixel-centre convention of
/// the module doc), `width`, `height` (image size, whole numbers ≥ 1). No lens distortion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Intrinsics {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub width: usize,
    pub height: usize,
}

const INTRINSIC_KEYS: [&str; 6] = ["fx", "fy", "cx", "cy", "width", "height"];

impl Intrinsics {
    /// The pixel of camera-frame point `p`; `None` behind or on the camera plane (`z ≤ 0`).
    pub fn project(&self, p: [f32; 3]) -> Option<[f32; 2]> {
        (p[2] > 0.0).then(|| [self.fx * p[0] / p[2] + self.cx, self.fy * p[1] / p[2] + self.cy])
    }

    /// The camera-frame point seen at pixel `(x, y)` with depth `z` (m).
    pub fn unproject(&self, pixel: [f32; 2], z: f32) -> [f32; 3] {
        [(pixel[0] - self.cx) * z / self.fx, (pixel[1] - self.cy) * z / self.fy, z]
    }

    /// Reads `.json` or `.toml` intrinsics by extension.
    pub fn read(path: &Path) -> Result<Self> {
        let ext = path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        if !matches!(ext.as_deref(), Some("json" | "toml")) {
            return Err(format_err(path, "file name", "expected a .json or .toml intrinsics file"));
        }
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        if ext.as_deref() == Some("json") { Self::from_json_str(&text, path) } else { Self::from_toml_str(&text, path) }
    }

    /// Parses JSON intrinsics `text` (reported as `path`).
    pub fn from_json_str(text: &str, path: &Path) -> Result<Self> {
        let v: Value = serde_json::from_str(text)
            .map_err(|e| format_err(path, format!("line {}, column {}", e.line(), e.column()), format!("not valid JSON: {e}")))?;
        Self::from_value(&v, path)
    }

    /// Parses TOML intrinsics `text` (reported as `path`).
    pub fn from_toml_str(text: &str, path: &Path) -> Result<Self> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| {
            let at = e.span().map_or(0, |s| s.start).min(text.len());
            let before = text.get(..at).unwrap_or("");
            let line = before.matches('\n').count() + 1;
            let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
            format_err(path, format!("line {line}, column {col}"), format!("not valid TOML: {}", e.message()))
        })?;
        let v = serde_json::to_value(&table).map_err(|e| format_err(path, "top level", e.to_string()))?;
        Self::from_value(&v, path)
    }

    fn from_value(v: &Value, path: &Path) -> Result<Self> {
        let obj = v.as_object().ok_or_else(|| format_err(path, "top level", "expected a table of fx, fy, cx, cy, width, height"))?;
        if let Some(k) = obj.keys().find(|k| !INTRINSIC_KEYS.contains(&k.as_str())) {
            return Err(format_err(path, format!("field `{k}`"), "unknown field (expected fx, fy, cx, cy, width, height)"));
        }
        let get = |k: &str, what: &str| obj.get(k).ok_or_else(|| format_err(path, format!("field `{k}`"), format!("missing ({what})")));
        let real = |k: &str, what: &str, positive: bool| -> Result<f32> {
            let x = get(k, what)?;
            match x.as_f64().map(|f| f as f32) {
                Some(f) if f.is_finite() && (!positive || f > 0.0) => Ok(f),
                _ => Err(format_err(
                    path,
                    format!("field `{k}`"),
                    format!("expected a finite number{}, found {x}", if positive { " > 0" } else { "" }),
                )),
            }
        };
        let size = |k: &str, what: &str| -> Result<usize> {
            let x = get(k, what)?;
            match x.as_u64() {
                Some(n) if n >= 1 && n <= u32::MAX as u64 => Ok(n as usize),
                _ => Err(format_err(path, format!("field `{k}`"), format!("expected a whole number ≥ 1, found {x}"))),
            }
        };
        Ok(Intrinsics {
            fx: real("fx", "focal length in x, pixels", true)?,
            fy: real("fy", "focal length in y, pixels", true)?,
            cx: real("cx", "principal point x, pixels", false)?,
            cy: real("cy", "principal point y, pixels", false)?,
            width: size("width", "image width, pixels")?,
            height: size("height", "image height, pixels")?,
        })
    }

    /// JSON text of these intrinsics (numbers in the shortest form that reads back equal).
    pub fn to_json(&self) -> String {
        format!(
            "{{\"fx\": {}, \"fy\": {}, \"cx\": {}, \"cy\": {}, \"width\": {}, \"height\": {}}}\n",
            self.fx, self.fy, self.cx, self.cy, self.width, self.height
        )
    }

    /// TOML text of these intrinsics.
    pub fn to_toml(&self) -> String {
        let f = |v: f32| if v.fract() == 0.0 { format!("{v:.1}") } else { format!("{v}") };
        format!(
            "fx = {}\nfy = {}\ncx = {}\ncy = {}\nwidth = {}\nheight = {}\n",
            f(self.fx),
            f(self.fy),
            f(self.cx),
            f(self.cy),
            self.width,
            self.height
        )
    }

    /// Writes `.json` or `.toml` by extension.
    pub fn write(&self, path: &Path) -> Result<()> {
        let text = match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("json") => self.to_json(),
            Some("toml") => self.to_toml(),
            _ => return Err(Error::invalid("Intrinsics::write", format!("{}: expected a .json or .toml path", path.display()))),
        };
        npy::write_file(path, text.as_bytes())
    }
}

/// A rigid camera pose, camera → world: `p_world = R(rotation)·p_cam + translation`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    /// Camera centre in the world, m.
    pub translation: [f32; 3],
    /// Unit quaternion `x, y, z, w` with `w ≥ 0`.
    pub rotation: [f32; 4],
}

impl Pose {
    /// The world point of camera-frame point `p`.
    pub fn transform_point(&self, p: [f32; 3]) -> [f32; 3] {
        let [x, y, z, w] = self.rotation;
        let u = [x, y, z];
        let cross = |a: [f32; 3], b: [f32; 3]| [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
        // v' = v + 2w(u × v) + 2 u × (u × v)
        let c1 = cross(u, p);
        let c2 = cross(u, c1);
        [0, 1, 2].map(|i| p[i] + 2.0 * w * c1[i] + 2.0 * c2[i] + self.translation[i])
    }
}

/// How [`CameraTrajectory::pose_at`] picks a pose between samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PoseLookup {
    /// The sample nearest in time (the earlier one on a tie); any time has one.
    Nearest,
    /// Linear interpolation of the translation and slerp of the rotation between the two
    /// samples around the time; `None` outside `[first, last]` stamp.
    Interpolate,
}

/// Camera poses over time (TUM RGB-D trajectory format): strictly increasing timestamps (s)
/// and a camera → world [`Pose`] for each; at least one pose.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraTrajectory {
    /// Timestamps `[K]`, s, strictly increasing.
    pub stamps: Vec<f64>,
    /// Poses `[K]`.
    pub poses: Vec<Pose>,
}

impl CameraTrajectory {
    /// Reads a TUM trajectory file.
    pub fn read_tum(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
        Self::from_tum_str(&text, path)
    }

    /// Parses TUM trajectory `text` (reported as `path`): one pose a line,
    /// `timestamp tx ty tz qx qy qz qw` separated by white space; lines starting with `#`
    /// and blank lines are skipped. Quaternions are normalized and flipped to `w ≥ 0`.
    /// Errors name the line (from 1) and the field at fault.
    pub fn from_tum_str(text: &str, path: &Path) -> Result<Self> {
        const FIELDS: [&str; 8] = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];
        let mut out = CameraTrajectory { stamps: Vec::new(), poses: Vec::new() };
        for (i, line) in text.lines().enumerate() {
            let at = |field: Option<usize>| match field {
                Some(f) => format!("line {}, field {} ({})", i + 1, f + 1, FIELDS[f]),
                None => format!("line {}", i + 1),
            };
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cells: Vec<&str> = line.split_whitespace().collect();
            if cells.len() != 8 {
                return Err(format_err(path, at(None), format!("{} fields, expected 8: timestamp tx ty tz qx qy qz qw", cells.len())));
            }
            let mut v = [0f64; 8];
            for (f, cell) in cells.iter().enumerate() {
                v[f] = match cell.parse::<f64>() {
                    Ok(x) if x.is_finite() && (f == 0 || (x as f32).is_finite()) => x,
                    Ok(_) => return Err(format_err(path, at(Some(f)), format!("`{cell}` is not a finite number"))),
                    Err(_) => return Err(format_err(path, at(Some(f)), format!("expected a number, found `{cell}`"))),
                };
            }
            if let Some(&prev) = out.stamps.last()
                && !(v[0] > prev)
            {
                return Err(format_err(path, at(Some(0)), format!("timestamp {} is not after the previous one, {prev}", v[0])));
            }
            let q = normalize_quat([v[4] as f32, v[5] as f32, v[6] as f32, v[7] as f32])
                .ok_or_else(|| format_err(path, format!("line {}, fields 5-8 (qx qy qz qw)", i + 1), "zero quaternion"))?;
            out.stamps.push(v[0]);
            out.poses.push(Pose { translation: [v[1] as f32, v[2] as f32, v[3] as f32], rotation: q });
        }
        if out.poses.is_empty() {
            return Err(format_err(path, "end of file", "no poses (expected lines `timestamp tx ty tz qx qy qz qw`)"));
        }
        Ok(out)
    }

    /// The trajectory as TUM text (a `#` header line, then one pose a line; numbers in the
    /// shortest form that reads back equal).
    pub fn to_tum(&self) -> String {
        use std::fmt::Write;
        let mut s = String::from("# timestamp tx ty tz qx qy qz qw\n");
        for (t, p) in self.stamps.iter().zip(&self.poses) {
            let [x, y, z] = p.translation;
            let [qx, qy, qz, qw] = p.rotation;
            let _ = writeln!(s, "{t} {x} {y} {z} {qx} {qy} {qz} {qw}");
        }
        s
    }

    /// Writes [`Self::to_tum`] to `path`.
    pub fn write_tum(&self, path: &Path) -> Result<()> {
        npy::write_file(path, self.to_tum().as_bytes())
    }

    /// The camera pose at time `t` (s); see [`PoseLookup`]. `None` for an empty trajectory,
    /// a non-finite `t`, or (interpolating) a `t` outside the stamps.
    pub fn pose_at(&self, t: f64, lookup: PoseLookup) -> Option<Pose> {
        let n = self.stamps.len().min(self.poses.len());
        if n == 0 || !t.is_finite() {
            return None;
        }
        // First sample after t.
        let k = self.stamps[..n].partition_point(|&s| s <= t);
        match lookup {
            PoseLookup::Nearest => {
                let i = match k {
                    0 => 0,
                    k if k == n => n - 1,
                    k if t - self.stamps[k - 1] <= self.stamps[k] - t => k - 1,
                    k => k,
                };
                Some(self.poses[i])
            }
            PoseLookup::Interpolate => {
                if t < self.stamps[0] || t > self.stamps[n - 1] {
                    return None;
                }
                if k == n {
                    return Some(self.poses[n - 1]);
                }
                let (i, j) = (k - 1, k);
                let a = ((t - self.stamps[i]) / (self.stamps[j] - self.stamps[i])) as f32;
                let (p, q) = (&self.poses[i], &self.poses[j]);
                Some(Pose {
                    translation: [0, 1, 2].map(|c| p.translation[c] + a * (q.translation[c] - p.translation[c])),
                    rotation: slerp(p.rotation, q.rotation, a),
                })
            }
        }
    }
}
