//! numpy arrays for the motion readers: single `.npy` files and `.npz` archives (a zip of
//! `<name>.npy` entries, as `np.savez` and `np.savez_compressed` write them). The `.npy`
//! format is decoded by `npyz`, the archive by `zip` (stored and deflated entries).
//!
//! What the code guarantees:
//! - Arrays come back in C order (a `fortran_order` file is transposed), with their values
//!   widened to `f64` (exact for every accepted dtype: float32, float64, bool, uint8, uint16,
//!   either byte order).
//! - No input panics or makes the process allocate more than the file's own size (plus
//!   the decompressed size of an `.npz` entry, capped at [`MAX_ENTRY_BYTES`]): the header is
//!   checked here before `npyz` sees it, because `npyz` multiplies the shape without overflow
//!   checks and allocates the header length it reads.
//! - Every error is [`Error::Format`] naming the file and the array.

use std::io::{Cursor, Read, Write};
use std::path::Path;

use npyz::WriterBuilder;

use crate::error::{Error, Result};

/// numpy's own default `max_header_size` for `np.load`.
const MAX_HEADER_BYTES: usize = 10_000;

/// Largest decompressed `.npz` entry read (2 GiB).
pub(crate) const MAX_ENTRY_BYTES: u64 = 1 << 31;

/// Element type of an array as stored in the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Dtype {
    F32,
    F64,
    Bool,
    U8,
    U16,
}

impl Dtype {
    pub(crate) fn is_float(self) -> bool {
        matches!(self, Dtype::F32 | Dtype::F64)
    }

    pub(crate) fn numpy_name(self) -> &'static str {
        match self {
            Dtype::F32 => "float32",
            Dtype::F64 => "float64",
            Dtype::Bool => "bool",
            Dtype::U8 => "uint8",
            Dtype::U16 => "uint16",
        }
    }
}

/// One array, C order: `data[i₀·s₀ + i₁·s₁ + …]` with `s_k` the product of the later axes.
#[derive(Clone, Debug)]
pub(crate) struct Array {
    /// The array's name: the entry name in an `.npz`, the file stem for a `.npy`.
    pub name: String,
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

impl Array {
    /// `array `name`` for error locations.
    pub(crate) fn location(&self) -> String {
        format!("array `{}`", self.name)
    }
}

fn format_err(path: &Path, location: String, msg: impl Into<String>) -> Error {
    Error::Format { path: path.to_path_buf(), location, msg: msg.into() }
}

/// Checks the pre-header and header text of a `.npy` image so that `npyz` can parse it
/// without panicking: magic and version, header length within the file and at most
/// numpy's limit, bracket nesting at most 4 deep, integers decimal and their product (over
/// every integer in the header, so over the shape too) below 2⁶². Returns the byte offset
/// where the data starts.
fn check_header(bytes: &[u8]) -> std::result::Result<usize, String> {
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err("not a .npy array (the magic `\\x93NUMPY` is missing)".into());
    }
    let (start, len) = match bytes[6] {
        1 => (10, u16::from_le_bytes([bytes[8], bytes[9]]) as usize),
        2 | 3 if bytes.len() >= 12 => (12, u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize),
        2 | 3 => return Err("file ends inside the pre-header".into()),
        v => return Err(format!("unknown .npy format version {v}")),
    };
    if len > MAX_HEADER_BYTES {
        return Err(format!("header of {len} bytes is longer than numpy's limit of {MAX_HEADER_BYTES}"));
    }
    let text = bytes.get(start..start + len).ok_or_else(|| format!("header of {len} bytes runs past the end of the file"))?;
    let (mut depth, mut product, mut i) = (0usize, 1u64, 0usize);
    while i < text.len() {
        let c = text[i];
        match c {
            b'(' | b'[' | b'{' => {
                depth += 1;
                if depth > 4 {
                    return Err("header nests brackets deeper than 4 levels".into());
                }
            }
            b')' | b']' | b'}' => depth = depth.saturating_sub(1),
            _ => {}
        }
        let word = |k: usize| text.get(k).is_some_and(|b| b.is_ascii_alphanumeric() || *b == b'_');
        if c.is_ascii_digit() {
            let begin = i;
            while i < text.len() && text[i].is_ascii_digit() {
                i += 1;
            }
            // A number token (not the tail of a word such as `f4`) must be plain decimal.
            let starts_token = begin == 0 || !word(begin - 1);
            if starts_token && word(i) {
                return Err("header: only plain decimal integers are accepted".into());
            }
            let digits = std::str::from_utf8(&text[begin..i]).unwrap_or("");
            let v: u64 = digits.parse().map_err(|_| format!("header: integer {digits} is too large"))?;
            if v > 0 {
                product = product.checked_mul(v).filter(|p| *p < 1 << 62).ok_or("header: the shape is too large")?;
            }
            continue;
        }
        i += 1;
    }
    Ok(start + len)
}

/// Parses the `.npy` image `bytes` as array `name` of file `path` (for messages).
pub(crate) fn parse_npy(bytes: &[u8], path: &Path, name: &str) -> Result<Array> {
    let loc = || format!("array `{name}`");
    let data_start = check_header(bytes).map_err(|m| format_err(path, loc(), m))?;
    let npy = npyz::NpyFile::new(bytes).map_err(|e| format_err(path, loc(), format!("header: {e}")))?;
    let shape: Vec<usize> = npy.shape().iter().map(|&d| usize::try_from(d).unwrap_or(usize::MAX)).collect();
    let order = npy.order();
    let count = npy.len();
    let item = npy.dtype().num_bytes().unwrap_or(usize::MAX) as u64;
    let available = (bytes.len() - data_start) as u64;
    if count.checked_mul(item).is_none_or(|need| need > available) {
        return Err(format_err(
            path,
            loc(),
            format!("shape {shape:?} needs {count} elements of {item} bytes, the file holds {available} bytes"),
        ));
    }
    let descr = npy.dtype().descr().trim_matches('\'').to_string();
    let bad_data = |e: std::io::Error| format_err(path, loc(), format!("data: {e}"));
    let widen = |v: Vec<f32>| v.into_iter().map(f64::from).collect::<Vec<f64>>();
    let (dtype, data) = match npy.try_data::<f32>() {
        Ok(r) => (Dtype::F32, widen(r.collect::<std::io::Result<Vec<f32>>>().map_err(bad_data)?)),
        Err(npy) => match npy.try_data::<f64>() {
            Ok(r) => (Dtype::F64, r.collect::<std::io::Result<Vec<f64>>>().map_err(bad_data)?),
            Err(npy) => match npy.try_data::<bool>() {
                Ok(r) => (Dtype::Bool, r.map(|b| b.map(|b| b as u8 as f64)).collect::<std::io::Result<_>>().map_err(bad_data)?),
                Err(npy) => match npy.try_data::<u8>() {
                    Ok(r) => (Dtype::U8, r.map(|b| b.map(f64::from)).collect::<std::io::Result<_>>().map_err(bad_data)?),
                    Err(npy) => match npy.try_data::<u16>() {
                        Ok(r) => (Dtype::U16, r.map(|b| b.map(f64::from)).collect::<std::io::Result<_>>().map_err(bad_data)?),
                        Err(_) => {
                            return Err(format_err(
                                path,
                                loc(),
                                format!("dtype {descr}: expected float32, float64, bool, uint8 or uint16"),
                            ));
                        }
                    },
                },
            },
        },
    };
    let data = match order {
        npyz::Order::C => data,
        npyz::Order::Fortran => fortran_to_c(&data, &shape),
    };
    Ok(Array { name: name.to_string(), dtype, shape, data })
}

/// Reorders Fortran-order (first axis fastest) `data` of `shape` into C order.
fn fortran_to_c(data: &[f64], shape: &[usize]) -> Vec<f64> {
    let mut out = Vec::with_capacity(data.len());
    let mut idx = vec![0usize; shape.len()];
    for _ in 0..data.len() {
        // Fortran offset of the C-order multi-index `idx`.
        let (mut off, mut stride) = (0usize, 1usize);
        for (k, &i) in idx.iter().enumerate() {
            off += i * stride;
            stride *= shape[k];
        }
        out.push(data.get(off).copied().unwrap_or(f64::NAN));
        for k in (0..shape.len()).rev() {
            idx[k] += 1;
            if idx[k] < shape[k] {
                break;
            }
            idx[k] = 0;
        }
    }
    out
}

/// Reads a `.npy` file; the array is named after the file stem.
pub(crate) fn read_npy(path: &Path) -> Result<Array> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_npy(&bytes, path, &stem(path))
}

/// The file stem of `path` (`pred_tracks` for `out/pred_tracks.npy`).
pub(crate) fn stem(path: &Path) -> String {
    path.file_stem().map_or_else(String::new, |s| s.to_string_lossy().into_owned())
}

/// Parses every `<name>.npy` entry of the `.npz` image `bytes` (other entries are skipped).
pub(crate) fn parse_npz(bytes: &[u8], path: &Path) -> Result<Vec<Array>> {
    let zip_err = |e: zip::result::ZipError| format_err(path, "zip archive".into(), format!("not a readable .npz archive: {e}"));
    let mut zip = zip::ZipArchive::new(Cursor::new(bytes)).map_err(zip_err)?;
    let mut arrays = Vec::new();
    for i in 0..zip.len() {
        let mut entry = zip.by_index(i).map_err(zip_err)?;
        let file_name = entry.name().map_err(zip_err)?.into_owned();
        let Some(name) = npyz::npz::array_name_from_file_name(&file_name).map(str::to_string) else { continue };
        let loc = || format!("array `{name}`");
        if entry.size() > MAX_ENTRY_BYTES {
            return Err(format_err(path, loc(), format!("entry of {} bytes is larger than the 2 GiB limit", entry.size())));
        }
        let mut buf = Vec::new();
        (&mut entry)
            .take(MAX_ENTRY_BYTES + 1)
            .read_to_end(&mut buf)
            .map_err(|e| format_err(path, loc(), format!("zip entry `{file_name}`: {e}")))?;
        drop(entry);
        arrays.push(parse_npy(&buf, path, &name)?);
    }
    Ok(arrays)
}

/// Reads a `.npz` file.
pub(crate) fn read_npz(path: &Path) -> Result<Vec<Array>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_npz(&bytes, path)
}

/// Values to write, with their numpy dtype.
pub(crate) enum Values<'a> {
    F32(&'a [f32]),
    Bool(&'a [bool]),
}

/// The `.npy` image (format 1.0, little-endian, C order) of `values` with `shape`.
pub(crate) fn npy_bytes(shape: &[usize], values: Values<'_>) -> Result<Vec<u8>> {
    fn write<T: npyz::AutoSerialize + Copy>(shape: &[u64], v: &[T]) -> std::io::Result<Vec<u8>> {
        let mut out = Vec::new();
        let mut w = npyz::WriteOptions::new().default_dtype().shape(shape).writer(&mut out).begin_nd()?;
        w.extend(v.iter().copied())?;
        w.finish()?;
        Ok(out)
    }
    let n = match values {
        Values::F32(v) => v.len(),
        Values::Bool(v) => v.len(),
    };
    if shape.iter().product::<usize>() != n {
        return Err(Error::invalid("npy_bytes", format!("{n} values for shape {shape:?}")));
    }
    let dims: Vec<u64> = shape.iter().map(|&d| d as u64).collect();
    match values {
        Values::F32(v) => write(&dims, v),
        Values::Bool(v) => write(&dims, v),
    }
    .map_err(|e| Error::invalid("npy_bytes", e.to_string()))
}

/// The `.npz` image (deflated, like `np.savez_compressed`) holding `(name, .npy image)` pairs.
pub(crate) fn npz_bytes(entries: &[(&str, Vec<u8>)]) -> Result<Vec<u8>> {
    let err = |e: zip::result::ZipError| Error::invalid("npz_bytes", e.to_string());
    let mut zip = zip::ZipWriter::new(Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Deflated);
    for (name, bytes) in entries {
        zip.start_file(npyz::npz::file_name_from_array_name(name), options).map_err(err)?;
        zip.write_all(bytes).map_err(|e| Error::invalid("npz_bytes", e.to_string()))?;
    }
    Ok(zip.finish().map_err(err)?.into_inner())
}

/// Writes `bytes` to `path`.
pub(crate) fn write_file(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}
